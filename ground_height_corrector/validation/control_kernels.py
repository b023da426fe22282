"""Compiled per-control-period work of the multibody walk (numba, no Python objects).

The physics stays MuJoCo's: ``run.Simulation.advance`` calls ``mujoco.mj_step``
twice per control period (the first physics step, whose contact forces are the
sample's, then the rest of the period in one call). Everything between those
calls is here: the joint controller (``controller.JointController``'s law),
the foot forces read from MuJoCo's contact list, and the sample / trace rows.

Each kernel repeats the Python expressions it replaced in the same order of
operations, so the walk is bit for bit the walk of the Python loop (the test
compares them). Sums over contacts follow numpy's ``np.sum`` (sequential below 8
terms, eight-way pairwise above) for the same reason.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ground_height_corrector.model import dynamics as dyn

# Extra trace columns of the multibody model (after the dynamics.TR_* ones): horizontal
# offset of the trunk from its ideal place in the FoR, pitch of each sole to the world,
# largest hip/knee tracking error.
X_DRIFT, X_FOOT0_PITCH, X_FOOT1_PITCH, X_TRACK = range(dyn.N_TRACE, dyn.N_TRACE + 4)
N_MB_TRACE = dyn.N_TRACE + 4

# Controller parameter vector (``controller_parameters``).
(P_KP, P_KD) = (0, 6)                         # six servo stiffnesses, six dampings
(P_LOAD_THRESHOLD, P_COP_LIMIT, P_HALF_SOLE, P_FORCE_FILTER, P_ANKLE_HEIGHT, P_FLAT_KP,
 P_FLAT_KD, P_STAB_KP, P_STAB_KD, P_TORQUE_LIMIT, P_STAB_HALF_SOLE,
 P_FORCE_MODE) = range(12, 24)
N_PARAMS = 24

# Controller state vector: the filtered foot loads and shears.
C_LOAD0, C_LOAD1, C_SHEAR0, C_SHEAR1 = range(4)
N_STATE = 4


def controller_parameters(ctl) -> np.ndarray:
    """Pack a ``controller.JointController``'s gains and limits for ``control_update``."""
    st = ctl.stabilizer
    p = np.zeros(N_PARAMS)
    p[P_KP:P_KP + 6] = ctl.kp
    p[P_KD:P_KD + 6] = ctl.kd
    p[P_LOAD_THRESHOLD] = ctl.load_threshold
    p[P_COP_LIMIT] = ctl.cop_limit
    p[P_HALF_SOLE] = ctl.half_sole
    p[P_FORCE_FILTER] = ctl.force_filter
    p[P_ANKLE_HEIGHT] = ctl.ankle_height
    p[P_FLAT_KP] = ctl.flat_kp
    p[P_FLAT_KD] = ctl.flat_kd
    p[P_STAB_KP] = st.kp
    p[P_STAB_KD] = st.kd
    p[P_TORQUE_LIMIT] = st.torque_limit
    p[P_STAB_HALF_SOLE] = st.half_sole
    p[P_FORCE_MODE] = 1.0 if st.force_mode else 0.0
    return p


@nb.njit(nogil=True, cache=True)
def _pymin(a, b):
    # Python's min(a, b): the first argument unless the second is smaller (signed zeros).
    return b if b < a else a


@nb.njit(nogil=True, cache=True)
def _pymax(a, b):
    # Python's max(a, b): the first argument unless the second is larger.
    return b if b > a else a


@nb.njit(nogil=True, cache=True)
def _clamp(x, lo, hi):
    # min(max(x, lo), hi) of Python floats.
    return _pymin(_pymax(x, lo), hi)


@nb.njit(nogil=True, cache=True)
def _capacity(p, load, shear):
    # Interval of T_stab shares a foot with this load and shear can take [N m]; zero
    # torque stays allowed (a foot whose shear alone tips it gets no share).
    if load <= 0.0:
        return 0.0, 0.0
    reach = p[P_COP_LIMIT] * p[P_HALF_SOLE] * load
    offset = -p[P_ANKLE_HEIGHT] * shear
    return _pymin(0.0, offset - reach), _pymax(0.0, offset + reach)


@nb.njit(nogil=True, cache=True)
def control_update(p, state, q_ref, qd_ref, support, phi, phid, forces, shear, pitch, rate,
                   step, ctrl):
    """Write the eight MuJoCo controls into ``ctrl``; return (T_stab applied, saturated).

    The law of ``controller.JointController`` (its docstring has the derivation):
    the foot loads are low-pass filtered, T_stab = sat(-Kp φ - Kd φ̇) is split
    between the loaded feet by the planned support and limited to each sole's CoP
    capacity, hips and knees get kp q_ref + kd q̇_ref (MuJoCo adds -kp q - kd q̇),
    each ankle the servo weight α = 1 - grip and its motor α (kp q_ref + kd q̇_ref)
    - share + foot-flat feedback.
    """
    f_filter = p[P_FORCE_FILTER]
    a = step / (f_filter + step) if f_filter > 0.0 else 1.0
    for i in range(2):
        state[C_LOAD0 + i] += a * (_pymax(forces[i], 0.0) - state[C_LOAD0 + i])
    for i in range(2):
        state[C_SHEAR0 + i] += a * (shear[i] - state[C_SHEAR0 + i])
    f0, f1 = state[C_LOAD0], state[C_LOAD1]
    # Stabiliser: T_stab = sat(-Kp φ - Kd φ̇), the three-mass kernel's saturation.
    force_sum = f0 + f1
    raw = -p[P_STAB_KP] * phi - p[P_STAB_KD] * phid
    if p[P_FORCE_MODE] != 0.0:
        limit = p[P_STAB_HALF_SOLE] * force_sum
    else:
        limit = p[P_TORQUE_LIMIT] if force_sum > 0.0 else 0.0   # none in flight
    t_stab = _clamp(raw, -limit, limit)
    sat = force_sum > 0.0 and abs(raw) > limit
    grip0 = _pymin(f0 / p[P_LOAD_THRESHOLD], 1.0)
    grip1 = _pymin(f1 / p[P_LOAD_THRESHOLD], 1.0)
    w0, w1 = support[0] * grip0, support[1] * grip1
    if w0 + w1 <= 0.0:              # no planned foot loaded: whichever is
        w0, w1 = grip0, grip1       # (e.g. the swing foot landing early in an LC)
    total = w0 + w1
    # Foot statics: ground force (F_x, F_z) at the CoP x_c (from the ankle's projection,
    # h_a below the ankle) balances the ankle torque -share on the foot:
    # x_c = (-share - h_a F_x) / F_z, kept within ±cop_limit (sole/2).
    lo0, hi0 = _capacity(p, f0, state[C_SHEAR0])
    lo1, hi1 = _capacity(p, f1, state[C_SHEAR1])
    share0 = 0.0
    share1 = 0.0
    if total > 0.0:
        share0 = _clamp(t_stab * w0 / total, lo0, hi0)
        share1 = _clamp(t_stab - share0, lo1, hi1)
        share0 = _clamp(t_stab - share1, lo0, hi0)   # give back what foot 1 can't
    applied = share0 + share1
    if abs(applied - t_stab) > 1e-9 * _pymax(1.0, abs(t_stab)):
        sat = True
    for k in range(6):              # hips, knees: MuJoCo adds -kp q - kd q̇
        ctrl[k] = p[P_KP + k] * q_ref[k] + p[P_KD + k] * qd_ref[k]
    for i in range(2):
        k = 3 * i + 2
        grip = grip0 if i == 0 else grip1
        share = share0 if i == 0 else share1
        servo = 1.0 - grip
        # Ankle: the servo weighted by α = servo (actuator k: α (-kp q - kd q̇), the motor:
        # α (kp q_ref + kd q̇_ref)) plus the T_stab share. Joint torque acts +τ on the foot
        # and -τ on the shank: -share on a foot on the ground makes the ground push the
        # robot with +share about y, the sign T_stab has on φ in the three-mass model.
        # The foot-flat feedback -kp pitch - kd rate is zero while a loaded sole lies flat.
        flat = grip * (-p[P_FLAT_KP] * pitch[i] - p[P_FLAT_KD] * rate[i])
        ctrl[k] = servo
        ctrl[6 + i] = (servo * (p[P_KP + k] * q_ref[k] + p[P_KD + k] * qd_ref[k]) - share
                       + flat)
    return applied, sat


@nb.njit(nogil=True, cache=True)
def numpy_sum(a, n):
    """``np.sum`` of a[0 .. n-1], in numpy's order (bit-identical result)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r = np.empty(8)
        for j in range(8):
            r[j] = a[j]
        i = 8
        while i < n - (n % 8):
            for j in range(8):
                r[j] += a[i + j]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return numpy_sum(a[:n2], n2) + numpy_sum(a[n2:], n - n2)


@nb.njit(nogil=True, cache=True)
def foot_contacts(ncon, geom1, geom2, frame, efc_address, efc_force, sole0, sole1,
                  stub_normal_z, stub_force, forces, shear, stub):
    """Ground force on each foot (vertical into ``forces``, horizontal into ``shear``).

    ``stub[i]`` is set when foot i touches a face more than 45° from horizontal with
    more than ``stub_force`` (a toe stub). MuJoCo's elliptic cones: the first efc row
    of a contact is the normal force, then the two tangential ones; the frame rows
    are (normal, tangent 1, tangent 2), the force acts on geom2. Foot force = the sum
    over contacts with the sole as geom2 minus the sum with it as geom1.
    """
    buf2z = np.empty(max(ncon, 1))
    buf1z = np.empty(max(ncon, 1))
    buf2x = np.empty(max(ncon, 1))
    buf1x = np.empty(max(ncon, 1))
    for i in range(2):
        sole = sole0 if i == 0 else sole1
        n2 = 0
        n1 = 0
        side = False
        for c in range(ncon):
            on2 = geom2[c] == sole
            on1 = geom1[c] == sole
            if not (on1 or on2):
                continue
            adr = efc_address[c]
            fn = efc_force[adr]
            ft1 = efc_force[adr + 1]
            ft2 = efc_force[adr + 2]
            fx = fn * frame[c, 0] + ft1 * frame[c, 3] + ft2 * frame[c, 6]
            fz = fn * frame[c, 2] + ft1 * frame[c, 5] + ft2 * frame[c, 8]
            if on2:
                buf2z[n2] = fz
                buf2x[n2] = fx
                n2 += 1
            if on1:
                buf1z[n1] = fz
                buf1x[n1] = fx
                n1 += 1
            if abs(frame[c, 2]) < stub_normal_z and fn > stub_force:
                side = True
        forces[i] = numpy_sum(buf2z, n2) - numpy_sum(buf1z, n1)
        shear[i] = numpy_sum(buf2x, n2) - numpy_sum(buf1x, n1)
        stub[i] = side


@nb.njit(nogil=True, cache=True)
def joint_feedback(phi, phid, qpos, qvel, joint_qpos, joint_dof, q_ref, pitch, rate):
    """Foot pitch and rate to the world into ``pitch``, ``rate``; return the track error.

    Planar chain: the hinge angles add up (trunk pitch + hip + knee + ankle). The
    track error is the largest hip / knee deviation from its reference.
    """
    q0, q1, q2 = qpos[joint_qpos[0]], qpos[joint_qpos[1]], qpos[joint_qpos[2]]
    q3, q4, q5 = qpos[joint_qpos[3]], qpos[joint_qpos[4]], qpos[joint_qpos[5]]
    v0, v1, v2 = qvel[joint_dof[0]], qvel[joint_dof[1]], qvel[joint_dof[2]]
    v3, v4, v5 = qvel[joint_dof[3]], qvel[joint_dof[4]], qvel[joint_dof[5]]
    pitch[0] = phi + q0 + q1 + q2
    pitch[1] = phi + q3 + q4 + q5
    rate[0] = phid + v0 + v1 + v2
    rate[1] = phid + v3 + v4 + v5
    track = _pymax(abs(q0 - q_ref[0]), abs(q1 - q_ref[1]))
    return _pymax(_pymax(track, abs(q3 - q_ref[3])), abs(q4 - q_ref[4]))


@nb.njit(nogil=True, cache=True)
def for_offset(Z, Zd, phi, phid, body):
    """(z, ż, a_b) of the FoR: trunk height minus the pattern body height pitched by φ.

    The pattern body (x, z, ẋ, ż) in a FoR pitched by φ sits at height -x sin φ + z cos φ,
    so z = Z - (-x sin φ + z cos φ) and ż = Ż - (-ẋ sin φ + ż cos φ - (x cos φ + z sin φ) φ̇);
    a_b = x cos φ + z sin φ is the body's horizontal place in the world.
    """
    sp, cp = math.sin(phi), math.cos(phi)
    a_b = body[0] * cp + body[1] * sp
    z = Z - (-body[0] * sp + body[1] * cp)
    zd = Zd - (-body[2] * sp + body[3] * cp - a_b * phid)
    return z, zd, a_b


@nb.njit(nogil=True, cache=True)
def record_sample(s, tr, t, h, z, zd, phi, phid, forces, t_stab, sat, l0, stub, arm,
                  ground, foot_z, foot_pitch, drift, track):
    """Fill one row of the accumulator input ``s`` (dynamics.S_*) and of the trace ``tr``.

    A side-face touch is handed to the accumulator as an armed penetration (a toe
    stub), as the three-mass model's foot below a new plate at mid swing.
    """
    s[dyn.S_T] = t
    s[dyn.S_DT] = h
    s[dyn.S_Z] = z
    s[dyn.S_ZD] = zd
    s[dyn.S_PHI] = phi
    s[dyn.S_PHID] = phid
    s[dyn.S_F0] = forces[0]
    s[dyn.S_F1] = forces[1]
    s[dyn.S_TSTAB] = t_stab
    s[dyn.S_SAT] = 1.0 if sat else 0.0
    s[dyn.S_L0] = l0
    s[dyn.S_PEN0] = 1.0 if stub[0] else 0.0
    s[dyn.S_PEN1] = 1.0 if stub[1] else 0.0
    s[dyn.S_ARM0] = 1.0 if (arm[0] or stub[0]) else 0.0
    s[dyn.S_ARM1] = 1.0 if (arm[1] or stub[1]) else 0.0
    tr[dyn.TR_T] = t
    tr[dyn.TR_Z] = z
    tr[dyn.TR_ZD] = zd
    tr[dyn.TR_PHI] = phi
    tr[dyn.TR_PHID] = phid
    tr[dyn.TR_F0] = forces[0]
    tr[dyn.TR_F1] = forces[1]
    tr[dyn.TR_T_STAB] = t_stab
    tr[dyn.TR_SAT] = s[dyn.S_SAT]
    tr[dyn.TR_L0] = l0
    for k in range(2):
        tr[dyn.TR_FOOT0_Z + k] = foot_z[k]
        tr[X_FOOT0_PITCH + k] = foot_pitch[k]
        tr[dyn.TR_GROUND0 + k] = ground[k]
    tr[X_DRIFT] = drift
    tr[X_TRACK] = track


@nb.njit(nogil=True, cache=True)
def sole_pose(geom_xpos, geom_xmat, sole0, sole1, half_height, foot_z, foot_pitch):
    """Height of the centre of each sole's underside and its pitch to the world."""
    for k in range(2):
        geom = sole0 if k == 0 else sole1
        foot_z[k] = geom_xpos[geom, 2] - half_height * geom_xmat[geom, 8]
        foot_pitch[k] = math.atan2(geom_xmat[geom, 2], geom_xmat[geom, 8])


@nb.njit(nogil=True, cache=True)
def momentum_about_origin(angmom, com, vel, trunk, mass, origin, v):
    """Angular momentum L0 about the ground point under the FoR origin, frame moving at v.

    L0 = L_com,y + M (z_c (ẋ_c - v) - (x_c - x_o) ż_c): the whole robot's momentum
    about its CoM plus that of the CoM's motion relative to the moving origin.
    """
    return (angmom[trunk, 1]
            + mass * (com[trunk, 2] * (vel[trunk, 0] - v) - (com[trunk, 0] - origin)
                      * vel[trunk, 2]))
