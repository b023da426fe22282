"""The multibody walk's control loop as it was in Python, the reference of the compiled one.

``PythonLoopSimulation`` is ``run.Simulation`` with the per-period work (controller,
contact forces, sample rows) in plain Python and numpy, exactly as before the loop
was compiled; the tests walk both and compare the trajectories bit for bit.
"""

import math

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.validation.controller import JointController
from ground_height_corrector.validation.run import Simulation, STUB_FORCE, STUB_NORMAL_Z
from ground_height_corrector.validation.control_kernels import (X_DRIFT, X_FOOT0_PITCH,
                                                                X_TRACK)

(S_T, S_DT, S_Z, S_ZD, S_PHI, S_PHID, S_F0, S_F1, S_TSTAB, S_SAT, S_L0, S_PEN0, S_PEN1,
 S_ARM0, S_ARM1) = (dyn.S_T, dyn.S_DT, dyn.S_Z, dyn.S_ZD, dyn.S_PHI, dyn.S_PHID, dyn.S_F0,
                    dyn.S_F1, dyn.S_TSTAB, dyn.S_SAT, dyn.S_L0, dyn.S_PEN0, dyn.S_PEN1,
                    dyn.S_ARM0, dyn.S_ARM1)


def _stabilizer(self, phi: float, phid: float, force_sum: float):
    """(T_stab, saturated) for pitch φ, rate φ̇ and total normal force ΣF."""
    raw = -self.kp * phi - self.kd * phid
    if self.force_mode:
        limit = self.half_sole * force_sum
    else:
        limit = self.torque_limit if force_sum > 0.0 else 0.0   # none in flight
    t_stab = min(max(raw, -limit), limit)
    return t_stab, (force_sum > 0.0 and abs(raw) > limit)


class PythonController:
    """``controller.JointController``'s law in Python (its parameters, its own state)."""

    def __init__(self, ctl: JointController):
        self.p = ctl
        self.loads = np.zeros(2)
        self.shears = np.zeros(2)
        self.ctrl = np.zeros(8)

    def reset(self, loads=(0.0, 0.0)) -> None:
        """Start the load filter at ``loads`` [N] (and no horizontal force)."""
        self.loads = np.array(loads, dtype=float)
        self.shears = np.zeros(2)

    def _capacity(self, load: float, shear: float):
        """Interval of T_stab shares a foot with this load and shear can take [N m]."""
        if load <= 0.0:
            return 0.0, 0.0
        reach = self.p.cop_limit * self.p.half_sole * load
        offset = -self.p.ankle_height * shear
        # Zero torque stays allowed (a foot whose shear alone tips it gets no share).
        return min(0.0, offset - reach), max(0.0, offset + reach)

    def apply(self, data, q_ref, qd_ref, support, phi, phid, forces, shear, step,
              foot_pitch=(0.0, 0.0), foot_rate=(0.0, 0.0)):
        """Write ``data.ctrl``; return (T_stab applied, saturated).

        ``support`` is the planned share of each foot (``planned_support``), ``forces``
        and ``shear`` the measured vertical and horizontal ground force on each foot
        [N], ``foot_pitch`` / ``foot_rate`` each foot's pitch to the world and its rate.
        Saturated means the PD demand was not met: by the three-mass model's
        (sole/2)(m_b + 2 m_f) g limit or by the CoP capacity of the loaded feet.
        """
        a = step / (self.p.force_filter + step) if self.p.force_filter > 0.0 else 1.0
        loads = self.loads
        loads += a * (np.maximum(forces, 0.0) - loads)
        self.shears += a * (np.asarray(shear) - self.shears)
        f0, f1 = float(loads[0]), float(loads[1])
        t_stab, sat = _stabilizer(self.p.stabilizer, phi, phid, f0 + f1)
        grip0 = min(f0 / self.p.load_threshold, 1.0)
        grip1 = min(f1 / self.p.load_threshold, 1.0)
        w0, w1 = support[0] * grip0, support[1] * grip1
        if w0 + w1 <= 0.0:                  # no planned foot loaded: whichever is
            w0, w1 = grip0, grip1           # (e.g. the swing foot landing early in an LC)
        total = w0 + w1
        # Foot statics: ground force (F_x, F_z) at the CoP x_c (from the ankle's projection,
        # h_a below the ankle) balances the ankle torque -share on the foot:
        # x_c = (-share - h_a F_x) / F_z, kept within ±cop_limit (sole/2).
        lo0, hi0 = self._capacity(f0, float(self.shears[0]))
        lo1, hi1 = self._capacity(f1, float(self.shears[1]))
        share0 = share1 = 0.0
        if total > 0.0:
            share0 = min(max(t_stab * w0 / total, lo0), hi0)
            share1 = min(max(t_stab - share0, lo1), hi1)
            share0 = min(max(t_stab - share1, lo0), hi0)   # give back what foot 1 can't
        applied = share0 + share1
        if abs(applied - t_stab) > 1e-9 * max(1.0, abs(t_stab)):
            sat = True
        ctrl = self.ctrl
        ctrl[:6] = self.p.kp * q_ref + self.p.kd * qd_ref    # MuJoCo adds -kp q - kd q̇
        for i, grip, share in ((0, grip0, share0), (1, grip1, share1)):
            k = 3 * i + 2
            servo = 1.0 - grip
            # Ankle: the servo weighted by α = servo (actuator k: α (-kp q - kd q̇), the motor:
            # α (kp q_ref + kd q̇_ref)) plus the T_stab share. Joint torque acts +τ on the foot
            # and -τ on the shank: -share on a foot on the ground makes the ground push the
            # robot with +share about y, the sign T_stab has on φ in the three-mass model.
            # A loaded foot is also held flat on the ground (pitch 0 to the world): zero
            # while it lies flat, this only acts when a foot starts to tip over an edge,
            # and then caps the moment at what the ground can take, as a real foot
            # controller does. The three-mass model's point feet need nothing like it.
            flat = grip * (-self.p.flat_kp * foot_pitch[i] - self.p.flat_kd * foot_rate[i])
            ctrl[k] = servo
            ctrl[6 + i] = (servo * (self.p.kp[k] * q_ref[k] + self.p.kd[k] * qd_ref[k]) - share
                           + flat)
        data.ctrl[:] = ctrl
        return applied, sat


class PythonLoopSimulation(Simulation):
    """``run.Simulation`` with the control loop in Python (the reference)."""

    def start(self, *args, **kwargs):
        """Start as ``Simulation.start`` does, with the Python controller reset too."""
        self.py_controller = PythonController(self.controller)
        super().start(*args, **kwargs)
        self.forces = np.zeros(2)
        self.shear = np.zeros(2)
        self.py_controller.reset()

    def contacts(self):
        """Ground force on each foot (vertical, horizontal) and side-face touches."""
        d = self.data
        forces = np.zeros(2)
        shear = np.zeros(2)
        stub = [False, False]
        if d.ncon == 0:
            return forces, shear, stub
        con = d.contact
        adr = con.efc_address
        frame = con.frame
        fn = d.efc_force[adr]                  # elliptic cones: first row = normal force
        ft1 = d.efc_force[adr + 1]
        ft2 = d.efc_force[adr + 2]
        # Force on geom2 in world coordinates (frame rows: normal, tangent 1, tangent 2).
        fx = fn * frame[:, 0] + ft1 * frame[:, 3] + ft2 * frame[:, 6]
        fz = fn * frame[:, 2] + ft1 * frame[:, 5] + ft2 * frame[:, 8]
        g1 = con.geom1
        g2 = con.geom2
        for i, sole in enumerate(self.biped.sole_geoms):
            on2 = g2 == sole
            on1 = g1 == sole
            forces[i] = float(np.sum(fz[on2]) - np.sum(fz[on1]))
            shear[i] = float(np.sum(fx[on2]) - np.sum(fx[on1]))
            side = (np.abs(frame[:, 2]) < STUB_NORMAL_Z) & (fn > STUB_FORCE) & (on1 | on2)
            stub[i] = bool(np.any(side))
        return forces, shear, stub

    def advance(self, n_start: int, n_stop: int, record_from: int = 0,
                time_origin: int | None = None) -> bool:
        """Run control samples n_start .. n_stop - 1; False once the robot fell.

        Samples n >= ``record_from`` are logged (``samples``, ``trace``, row
        n - record_from, time (n - time_origin) h with time_origin = record_from by
        default); a fall before ``record_from`` is a failed warm-up.
        """
        mujoco = self.mujoco
        m, d = self.model, self.data
        ctl = self.py_controller
        biped = self.biped
        h = self.h
        v = self.gait.speed
        origin0 = -0.5 * v * self.gait.t_ss
        falls = self.config.falls
        trunk = biped.trunk_body
        mass = self.mb.total_mass
        half_height = 0.5 * self.mb.foot.height
        extra_steps = self.physics_substeps - 1
        jq, jd = biped.joint_qpos, biped.joint_dof
        time_origin = record_from if time_origin is None else time_origin
        self.record_from = record_from
        for n in range(n_start, n_stop):
            phi = float(d.qpos[2])
            phid = float(d.qvel[2])
            X, Z, Zd = float(d.qpos[0]), float(d.qpos[1]), float(d.qvel[1])
            qa = d.qpos[jq]
            va = d.qvel[jd]
            q_ref = self.q_ref[n]
            track = max(abs(qa[0] - q_ref[0]), abs(qa[1] - q_ref[1]),
                        abs(qa[3] - q_ref[3]), abs(qa[4] - q_ref[4]))
            # Foot pitch to the world: planar chain, the hinge angles add up.
            pitch = (phi + qa[0] + qa[1] + qa[2], phi + qa[3] + qa[4] + qa[5])
            rate = (phid + va[0] + va[1] + va[2], phid + va[3] + va[4] + va[5])
            t_stab, sat = ctl.apply(d, q_ref, self.qd_ref[n], self.support[n], phi, phid,
                                    self.forces, self.shear, h, pitch, rate)
            mujoco.mj_step(m, d)
            # Forces of the first physics step, i.e. of the state at t_n: the sample's, and
            # the controller's "force sensor" for the next update.
            forces, shear, stub = self.contacts()
            self.forces = forces
            self.shear = shear
            self.phi[n] = phi
            # Vertical offset of the FoR: trunk height minus the pattern body height in
            # a frame pitched by φ (the three-mass model's z).
            sp, cp = math.sin(phi), math.cos(phi)
            b = self.bodies[n, 0]
            a_b = b[0] * cp + b[1] * sp
            z = Z - (-b[0] * sp + b[1] * cp)
            zd = Zd - (-b[2] * sp + b[3] * cp - a_b * phid)
            tilt = abs(phi) > falls.phi_limit
            diverged = (abs(z) > falls.max_vertical_offset
                        or abs(phid) > falls.max_pitch_rate or not math.isfinite(z + phi))
            if n < record_from:
                if tilt or diverged or any(stub):
                    self.warmup_failure = (f'the multibody biped fell during the flat warm-up '
                                           f'at t = {n * h:.3f} s (phi = {phi:.3f} rad)')
                    self.fell = True
                    return False
                for _ in range(extra_steps):
                    mujoco.mj_step(m, d)
                continue
            mujoco.mj_subtreeVel(m, d)   # momenta of the state at t_n (forward of this step)
            com = d.subtree_com[trunk]
            vel = d.subtree_linvel[trunk]
            origin = origin0 + v * n * h
            # L about the ground point under the FoR origin, in the frame moving at v.
            l0 = (d.subtree_angmom[trunk, 1]
                  + mass * (com[2] * (vel[0] - v) - (com[0] - origin) * vel[2]))
            i = n - record_from
            t = (n - time_origin) * h
            s = self.samples[i]
            s[S_T] = t
            s[S_DT] = h
            s[S_Z] = z
            s[S_ZD] = zd
            s[S_PHI] = phi
            s[S_PHID] = phid
            s[S_F0], s[S_F1] = forces
            s[S_TSTAB] = t_stab
            s[S_SAT] = 1.0 if sat else 0.0
            s[S_L0] = l0
            # A side-face touch is handed to record() as an armed penetration: a toe stub.
            s[S_PEN0] = 1.0 if stub[0] else 0.0
            s[S_PEN1] = 1.0 if stub[1] else 0.0
            s[S_ARM0] = 1.0 if (self.arm[n, 0] or stub[0]) else 0.0
            s[S_ARM1] = 1.0 if (self.arm[n, 1] or stub[1]) else 0.0
            tr = self.trace[i]
            tr[dyn.TR_T] = t
            tr[dyn.TR_Z] = z
            tr[dyn.TR_ZD] = zd
            tr[dyn.TR_PHI] = phi
            tr[dyn.TR_PHID] = phid
            tr[dyn.TR_F0], tr[dyn.TR_F1] = forces
            tr[dyn.TR_T_STAB] = t_stab
            tr[dyn.TR_SAT] = s[S_SAT]
            tr[dyn.TR_L0] = l0
            for k, geom in enumerate(biped.sole_geoms):
                # Centre of the sole's underside (the pattern's foot point).
                xmat = d.geom_xmat[geom]
                tr[dyn.TR_FOOT0_Z + k] = d.geom_xpos[geom, 2] - half_height * xmat[8]
                tr[X_FOOT0_PITCH + k] = math.atan2(xmat[2], xmat[8])
                tr[dyn.TR_GROUND0 + k] = self.ground[n, k]
            tr[X_DRIFT] = X - (origin + a_b)
            tr[X_TRACK] = track
            self.rows = i + 1
            for _ in range(extra_steps):     # the rest of the control period
                mujoco.mj_step(m, d)
            if tilt or diverged or any(stub):
                self.fell = True
                return False
        return True


def build_plant(config, simulation_class, real, plate_slots):
    """Return a ``MujocoWalkingPlant`` over ``real`` whose loop is ``simulation_class``.

    Keeps a trace of every control period; ``plate_slots`` None: one plate per foothold
    (the loop as it was), else the sliding window of that many plates.
    """
    from ground_height_corrector.validation import plant as plant_module
    original = plant_module.Simulation
    plant_module.Simulation = simulation_class
    try:
        return plant_module.MujocoWalkingPlant(config, real, keep_trace_every=1,
                                               plate_slots=plate_slots)
    finally:
        plant_module.Simulation = original
