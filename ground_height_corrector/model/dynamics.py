r"""Three-mass model dynamics: two passive DOFs (z_FoR, φ_FoR), numba kernels.

Model (paper Sec. III, Fig. 2). Point masses m_i (upper body m_b, two feet m_f) follow
prescribed trajectories r_i(t) = (x_i, z_i) in the robot's frame of reference (FoR); the upper
body also has pitch inertia Θ and stays upright in the FoR. The FoR moves relative to the world
through two passive DOFs: a vertical displacement z (= z_FoR) and a pitch φ (= φ_FoR) about its
origin P; P's horizontal motion is the constant walking speed (pattern.py), which adds nothing
to the equations (Galilean frame). φ > 0 pitches the robot forward (+x), the sign the paper
uses (EC tilts backwards and lowers φ_min).

Kinematics. With c = cos φ, s = sin φ, mass i sits, relative to the ground point
under P, at
    X_i = a_i = x_i c + z_i s,          Z_i = z + b_i,  b_i = −x_i s + z_i c,
so ∂X_i/∂φ = b_i, ∂Z_i/∂φ = −a_i, ∂Z_i/∂z = 1, and (dot = total time derivative,
subscript t = explicit time derivative at fixed φ)
    Ẋ_i = a_t,i + b_i φ̇,                Ż_i = ż + b_t,i − a_i φ̇,
    a_t,i = ẋ_i c + ż_i s,               b_t,i = −ẋ_i s + ż_i c.

Lagrange. L = Σ ½ m_i (Ẋ_i² + Ż_i²) + ½ Θ φ̇² − Σ m_i g Z_i. Because the position
of every mass is linear in (X, Z) with Jacobian columns ∂/∂z = (0, 1) and
∂/∂φ = (b_i, −a_i), d/dt ∂L/∂q̇ − ∂L/∂q = Q_q is the same as projecting Newton's
law m_i (Ẍ_i, Z̈_i) = F_i onto those columns:
    z:  Σ m_i Z̈_i                     = −M g + F_0 + F_1
    φ:  Σ m_i (b_i Ẍ_i − a_i Z̈_i) + Θ φ̈ = g Σ m_i a_i − Σ_feet F_j a_j + T_stab
(gravity −m_i g and the vertical contact forces F_j enter through ∂Z/∂q; T_stab is
a generalised torque on φ). Differentiating once more,
    Ẍ_i = (ẍ_i c + z̈_i s) + 2 φ̇ b_t,i − a_i φ̇² + b_i φ̈
    Z̈_i = z̈ + (−ẍ_i s + z̈_i c) − 2 φ̇ a_t,i − b_i φ̇² − a_i φ̈.
Inserting, the φ̇² terms cancel in the φ row and what remains is rotation
invariant (b(ẍc+z̈s) − a(−ẍs+z̈c) = zẍ − xz̈, b b_t + a a_t = xẋ + zż):
    [ M   −A ] [z̈]   [ −M g + F_0 + F_1 − (−s S_ax + c S_az) + 2 φ̇ A_t + B φ̇² ]
    [ −A   J ] [φ̈] = [ g A − F_0 a_0 − F_1 a_1 + T_stab − S_h − 2 φ̇ S_xv       ]
with the pattern sums (pattern.py)  S_x = Σ m x, S_z = Σ m z, S_vx, S_vz, S_ax, S_az
(velocities, accelerations), J = Σ m (x²+z²) + Θ, S_xv = Σ m (x ẋ + z ż),
S_h = Σ m (z ẍ − x z̈), S_l = Σ m (z ẋ − x ż), and
    A = c S_x + s S_z = Σ m a,   B = −s S_x + c S_z = Σ m b,   A_t = c S_vx + s S_vz.
det = M J − A² > 0 by Cauchy–Schwarz (M Σ m a² ≥ (Σ m a)²) and Θ > 0.

Contacts. Foot j (point contact, the paper's vertical spring-damper): height Z_j, penetration
δ_j = ground_j − Z_j, F_j = max(0, k_c δ_j − d_c Ż_j) if δ_j > 0 else 0 — unilateral, it never
pulls.

Stabiliser. T_stab = sat(−K_p φ − K_d φ̇), limit κ (sole/2)(m_b+2m_f)g while any foot touches
and 0 in flight ("weight" mode, Table I), or κ (sole/2)·ΣF ("force" mode: the CoP stays under
the sole). κ = ``calibration.torque_limit_scale`` (1 in the paper): a real foot delivers less
than the whole half sole — the ankle sits h_a above the sole, so a horizontal ground force F_x
shifts the CoP window by −h_a F_x / F_z, and a foot tips over its edge before the CoP reaches
it. κ < 1 lowers the moment the stabiliser can apply, so φ grows faster outside the linear
range and balance is lost at a smaller |z̃| (a test checks this direction).

Calibration terms (``calibration.*``; the packaged values switch them off and the
kernels are then bit for bit the paper's model, which a test asserts):

* Touchdown friction. A touching foot j whose world horizontal velocity
  u_j = v + Ẋ_j = v + a_t,j + b_j φ̇ (v the walking speed; the pattern keeps a
  foot on the ground at u_j = 0) is not zero slides, and Coulomb friction acts on
  it: H_j = −μ F_j sat(u_j / v_ε) (regularised over v_ε = ``slip_speed``). Its
  generalised force in this model is H_j ∂X_j/∂φ = H_j b_j ≈ 0 — the foot is at
  ground level and the prescribed horizontal motion absorbs H_j. In a robot with
  compliant legs the impulse of H_j on a foot landing early, still moving forward,
  pushes the upper body back from its pattern place, which lowers the gravity
  moment g A and pitches the robot backwards. That is lumped into an equivalent
  pitch moment  Q_φ,j = ℓ H_j = −c_s F_j sat(u_j / v_ε),  c_s = μ ℓ =
  ``slip_moment_arm`` [m]. Sign: c_s > 0 and a foot sliding forward (u_j > 0)
  give φ̈ < 0, the direction of the early contact itself (a test checks it).
  Only a foot the pattern lowers or holds (ż_j <= 0 in the FoR) counts: the term
  stands for the touchdown impulse; a foot the pattern lifts off is unloading, and
  its friction would otherwise brace the robot against a late contact.
  It adds nothing to the z row (∂X_j/∂z = 0) and enters L0's balance as one
  more external moment.
* Toe clearance. The point foot stubs its toe if it is below the new plate when it crosses the
  edge (mid swing). A real foot's toe reaches the edge earlier, where the swing is lower, and
  its sole has a thickness: the stub test becomes δ_j + c_t > 0 with c_t = ``toe_clearance``
  [m] (c_t > 0: stubs at a smaller early contact).
* Foot roll-over. While T_stab is saturated the stabiliser asks for T_raw =
  −K_p φ − K_d φ̇ and the point feet deliver only the limit, however long that
  lasts. A real foot cannot keep that up: the part of the moment its sole cannot
  carry, |T_raw| − |T_stab|, turns it about its loaded edge, and the longer and
  harder that goes on, the further it has rolled. As a lumped criterion the roll
  is measured by the impulse of the unmet moment (the angular momentum the foot
  would have taken up about its edge with nothing else to stop it),
      Λ(t) = ∫ (|T_raw| − |T_stab|) [saturated] dt   [N m s],
  and the stance is lost (the robot pivots over the rolled foot, with no moment
  left to recover) once Λ exceeds Λ_r = ``roll_over_impulse``: a fall with reason
  'roll_over'. Without it the model's late-contact margin can only be shortened
  by a lower limit κ, which steepens the whole LC branch as well. The test changes
  no dynamics, only when a run counts as fallen. Λ accumulates over the whole run
  (one ground change is one disturbance) and grows only while the stabiliser is
  saturated, so normal walking adds nothing. Λ_r = 0 switches it off (the kernel
  compares with +inf). Sign: a smaller Λ_r can only end a run earlier, so it moves
  the late-contact cliff towards z̃ = 0 (a test checks it).
* Load cap. A sole of half length l can only push, so about the foot point it carries at most
  the moment of its load at the sole edge, l F_j; a foot controller that keeps the CoP inside a
  share λ of the half sole (a CoP margin, the shift −h_a F_x / F_z of a horizontal force) caps
  the soles' total at λ l ΣF. The "weight" limit κ l (m_b + 2 m_f) g is that cap only while the
  soles carry the weight: it overrates a stance foot that unloads (the late contact, while the
  pattern hands the load to a foot not yet down) and underrates an impact (ΣF > M g). With λ =
  ``load_limit`` > 0 the limit is the lower of the two, min(κ T_w, λ l ΣF) (λ = 0: off, bit for
  bit the limit without it). Sign: a smaller λ can only lower the limit, so after a late
  contact φ grows further and the LC cliff moves towards z̃ = 0 (a test checks it). The
  multibody biped's controller caps each foot's share this way.

Angular momentum about the ground point under P (fixed in the co-moving inertial
frame):  L0 = Σ m (Z Ẋ − X Ż) + Θ φ̇ = z (A_t + φ̇ B) + S_l + φ̇ J − ż A, and
dL0/dt = g A − Σ F_j a_j + T_stab + Σ Q_φ,j + z H with H = Σ m Ẍ the horizontal force the
prescribed horizontal motion needs (a test checks this balance).

Integration: classic RK4 at fixed dt (Table I: 1.5 ms), ground heights held over a step.
Kernels are ``nogil`` and cached; ``simulate_lanes_serial`` integrates many ground offsets
("lanes") side by side so the compiler vectorises across them, and ``lanes.LanePool`` spreads
those chunks over threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ground_height_corrector.model import pattern as pt
from ground_height_corrector.model.params import GRAVITY

# Parameter vector (float64) handed to every kernel.
(P_MASS, P_G, P_K, P_D, P_KP, P_KD, P_TLIM, P_FORCE_MODE, P_HALF_SOLE, P_PHI_LIM,
 P_ZMAX, P_PHDMAX, P_LIMIT_SOLE, P_SLIP_ARM, P_SLIP_GAIN, P_SPEED, P_TOE_CLEARANCE,
 P_ROLL_OVER, P_LOAD_REACH) = range(19)
N_PARAMS = 19

# Per-lane accumulators (rows of the (N_ACC, lanes) array), the raw indicators.
(A_PHI_MAX, A_PHI_MIN, A_CON1, A_CON2, A_L0_MIN, A_L0_MAX, A_TSAT, A_COP_MIN, A_T_MIN,
 A_T_MAX, A_FELL, A_REASON, A_FALL_TIME, A_EVENTS, A_ARMED0, A_ARMED1, A_UNMET) = range(17)
N_ACC = 17

# Fall reasons stored in A_REASON.
FALL_NONE, FALL_TILT, FALL_TOE_STUB, FALL_DIVERGED, FALL_ROLL_OVER = 0, 1, 2, 3, 4
FALL_REASONS = ('none', 'tilt', 'toe_stub', 'diverged', 'roll_over')

# Columns of a trace (one row per integrator sample).
(TR_T, TR_Z, TR_ZD, TR_PHI, TR_PHID, TR_F0, TR_F1, TR_T_STAB, TR_L0, TR_FOOT0_Z,
 TR_FOOT1_Z, TR_GROUND0, TR_GROUND1, TR_SAT) = range(14)
N_TRACE = 14

# Kernel options: release the GIL, cache the machine code, and NumPy's error model
# (x/0 gives inf instead of raising) so no exception branch stops vectorisation.
KERNEL = dict(nogil=True, cache=True, error_model='numpy')
# Helpers are inlined into the kernels at numba-IR level: numba compiles every
# function into its own LLVM module, so a call would reach the loop vectoriser as
# an opaque call and keep the lane loop scalar.
INLINE = dict(inline='always', **KERNEL)

# Columns of externally produced samples fed to ``record_samples`` (e.g. by the
# multibody validation): time, step, state, contact forces, T_stab, saturation flag,
# L0, penetrations and plate-switch flags of both feet.
(S_T, S_DT, S_Z, S_ZD, S_PHI, S_PHID, S_F0, S_F1, S_TSTAB, S_SAT, S_L0, S_PEN0, S_PEN1,
 S_ARM0, S_ARM1) = range(15)
N_SAMPLE = 15

# Lanes integrated together by one thread; a compile-time constant so that the
# chunk buffer's row stride is known and the lane loop needs no alias checks.
CHUNK = 16
# Lanes per iteration of the vectorised lane loop. LLVM vectorises ``_lanes_step``'s
# loop 8 lanes at a time on the machine this is measured on and runs the remainder
# one lane at a time, about 4× slower per lane: a chunk of 5 lanes took 0.68 ms, one
# of 8 took 0.27 ms (doc/state_aware/chunk_widths.py). So a chunk whose remainder has
# at least PAD_FROM lanes is padded up to the next multiple of VECTOR_LANES with
# copies of its last lane, computed and thrown away. Vector and scalar iterations are
# the same IEEE operations (no fastmath), so a lane is bit for bit the same in any
# chunk width (tested); a copy dies with its lane, so the chunk stops at the same
# sample.
VECTOR_LANES = 8
PAD_FROM = 2
# Rows of a chunk buffer (flat, row r of lane j at r * CHUNK + j): state, offset, the
# quantities evaluated at the current sample (for the trace), then the accumulators.
(B_Z, B_ZD, B_PHI, B_PHID, B_OFFSET, B_F0, B_F1, B_T_STAB, B_SAT, B_L0, B_FOOT0_Z,
 B_FOOT1_Z, B_GROUND0, B_GROUND1) = range(14)
B_ACC = 14
B_ROWS = B_ACC + N_ACC


def parameter_vector(config) -> np.ndarray:
    """Build the kernel parameter vector of a Config."""
    prm = np.zeros(N_PARAMS)
    prm[P_MASS] = config.total_mass
    prm[P_G] = GRAVITY
    prm[P_K] = config.contact.stiffness
    prm[P_D] = config.contact.damping
    prm[P_KP] = config.stabilizer.kp
    prm[P_KD] = config.stabilizer.kd
    scale = config.calibration.torque_limit_scale
    prm[P_TLIM] = scale * config.torque_limit          # 1.0 * x == x: default unchanged
    prm[P_FORCE_MODE] = 1.0 if config.stabilizer.limit_mode == 'force' else 0.0
    prm[P_HALF_SOLE] = 0.5 * config.robot.sole_length
    prm[P_PHI_LIM] = config.falls.phi_limit
    prm[P_ZMAX] = config.falls.max_vertical_offset
    prm[P_PHDMAX] = config.falls.max_pitch_rate
    prm[P_LIMIT_SOLE] = scale * prm[P_HALF_SOLE]       # force-mode limit per newton
    prm[P_SLIP_ARM] = config.calibration.slip_moment_arm
    prm[P_SLIP_GAIN] = 1.0 / config.calibration.slip_speed
    prm[P_SPEED] = config.walking.step_length / config.walking.step_duration
    prm[P_TOE_CLEARANCE] = config.calibration.toe_clearance
    roll_over = config.calibration.roll_over_impulse     # 0 switches the test off
    prm[P_ROLL_OVER] = roll_over if roll_over > 0.0 else np.inf
    # CoP reach per newton of load (0 switches the load cap off).
    prm[P_LOAD_REACH] = config.calibration.load_limit * prm[P_HALF_SOLE]
    return prm


def new_accumulators(n_lanes: int) -> np.ndarray:
    """Accumulators before the first sample: empty extrema, no events, no fall."""
    acc = np.zeros((N_ACC, n_lanes))
    acc[[A_PHI_MAX, A_L0_MAX, A_T_MAX]] = -np.inf
    acc[[A_PHI_MIN, A_L0_MIN, A_COP_MIN, A_T_MIN]] = np.inf
    acc[[A_CON1, A_CON2, A_FALL_TIME]] = np.nan
    return acc


@njit(**INLINE)
def stabiliser_demand(ph, phd, p):
    """T_raw = −K_p φ − K_d φ̇: the PD moment before saturation (evaluate and record)."""
    return -p[P_KP] * ph - p[P_KD] * phd


@njit(**INLINE)
def sincos(x):
    """Return sin x and cos x from Taylor polynomials (< 3e-16 error for |x| <= 1 rad).

    Every state the model keeps integrating has |φ| below the fall limit (<= 1 rad),
    so this is exact to round-off where it is used, and unlike libm calls it lets
    the compiler vectorise the lane loop.
    """
    x2 = x * x
    # Horner form of Σ (−1)^k x^(2k+1)/(2k+1)! (k <= 8) and Σ (−1)^k x^(2k)/(2k)! (k <= 9).
    s = 1.0 / 355687428096000.0
    s = s * x2 - 1.0 / 1307674368000.0
    s = s * x2 + 1.0 / 6227020800.0
    s = s * x2 - 1.0 / 39916800.0
    s = s * x2 + 1.0 / 362880.0
    s = s * x2 - 1.0 / 5040.0
    s = s * x2 + 1.0 / 120.0
    s = s * x2 - 1.0 / 6.0
    s = (s * x2 + 1.0) * x
    c = -1.0 / 6402373705728000.0
    c = c * x2 + 1.0 / 20922789888000.0
    c = c * x2 - 1.0 / 87178291200.0
    c = c * x2 + 1.0 / 479001600.0
    c = c * x2 - 1.0 / 3628800.0
    c = c * x2 + 1.0 / 40320.0
    c = c * x2 - 1.0 / 720.0
    c = c * x2 + 1.0 / 24.0
    c = c * x2 - 0.5
    c = c * x2 + 1.0
    return s, c


@njit(**INLINE)
def pattern_row(table, i):
    """Row i of the pattern table as a tuple (a value: no aliasing, stays in registers)."""
    t = table[i]
    return (t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], t[11],
            t[12], t[13], t[14], t[15], t[16], t[17])


@njit(**INLINE)
def param_tuple(prm):
    """Return the parameter vector as a tuple."""
    return (prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9],
            prm[10], prm[11], prm[12], prm[13], prm[14], prm[15], prm[16], prm[17], prm[18])


@njit(**INLINE)
def _contact(z, zd, phd, s, c, fx, fz, fvx, fvz, ground, p):
    """Force, lever a_j, penetration, height and friction moment Q_φ,j of one point contact."""
    a = fx * c + fz * s
    height = z - fx * s + fz * c      # z + b_j, in the paper model's order of operations
    rate = zd - fvx * s + fvz * c - a * phd
    pen = ground - height
    # Two plain selects: LLVM if-converts these, but not max() inside a
    # conditional expression, which would keep the lane loop scalar.
    force = p[P_K] * pen - p[P_D] * rate
    force = force if force > 0.0 else 0.0
    force = force if pen > 0.0 else 0.0
    # Touchdown friction moment −c_s F sat(u / v_ε), u the foot's world horizontal
    # velocity (module docstring). c_s = 0 gives −0.0, and x + (−0.0) == x.
    slip = (p[P_SPEED] + fvx * c + fvz * s + (fz * c - fx * s) * phd) * p[P_SLIP_GAIN]
    slip = slip if slip < 1.0 else 1.0
    slip = slip if slip > -1.0 else -1.0
    slip = slip if fvz <= 0.0 else 0.0     # a landing or standing foot, not one lifting off
    moment = -p[P_SLIP_ARM] * force * slip
    return force, a, pen, height, moment


@njit(**INLINE)
def evaluate(z, zd, ph, phd, r, g0, g1, p):
    """Accelerations and contact quantities at one state and pattern row tuple ``r``.

    Returns (z̈, φ̈, F0, F1, T_stab, saturated, L0, pen0, pen1, height0, height1).
    """
    s, c = sincos(ph)
    a_sum = c * r[pt.SX] + s * r[pt.SZ]
    b_sum = -s * r[pt.SX] + c * r[pt.SZ]
    at_sum = c * r[pt.SVX] + s * r[pt.SVZ]
    f0, a0, pen0, h0, q0 = _contact(z, zd, phd, s, c, r[pt.F0X], r[pt.F0Z], r[pt.F0VX],
                                    r[pt.F0VZ], g0, p)
    f1, a1, pen1, h1, q1 = _contact(z, zd, phd, s, c, r[pt.F1X], r[pt.F1Z], r[pt.F1VX],
                                    r[pt.F1VZ], g1, p)
    f_sum = f0 + f1
    t_raw = stabiliser_demand(ph, phd, p)
    weight_limit = p[P_TLIM] if f_sum > 0.0 else 0.0
    limit = p[P_LIMIT_SOLE] * f_sum if p[P_FORCE_MODE] > 0.0 else weight_limit
    # Load cap: the soles carry at most λ (sole/2) ΣF (module docstring). Off (λ = 0) the
    # select keeps ``limit`` as it was, bit for bit.
    load_cap = p[P_LOAD_REACH] * f_sum
    limit = load_cap if ((p[P_LOAD_REACH] > 0.0) & (load_cap < limit)) else limit
    t_stab = t_raw if t_raw < limit else limit
    t_stab = t_stab if t_stab > -limit else -limit
    saturated = 1.0 if ((f_sum > 0.0) & (abs(t_raw) > limit)) else 0.0
    mass = p[P_MASS]
    grav = p[P_G]
    inertia = r[pt.INERTIA]
    rz = (-mass * grav + f_sum - (-s * r[pt.SAX] + c * r[pt.SAZ])
          + 2.0 * phd * at_sum + b_sum * phd * phd)
    rp = (grav * a_sum - f0 * a0 - f1 * a1 + t_stab - r[pt.SH] - 2.0 * phd * r[pt.SXV]
          + (q0 + q1))
    inv_det = 1.0 / (mass * inertia - a_sum * a_sum)
    zdd = (inertia * rz + a_sum * rp) * inv_det
    phdd = (a_sum * rz + mass * rp) * inv_det
    l0 = z * (at_sum + phd * b_sum) + r[pt.SL] + phd * inertia - zd * a_sum
    return zdd, phdd, f0, f1, t_stab, saturated, l0, pen0, pen1, h0, h1


@njit(**INLINE)
def rk4_step(z, zd, ph, phd, r0, r1, r2, g0, g1, dt, p):
    """One RK4 step (pattern rows at t, t + dt/2, t + dt); also returns k1's quantities."""
    h = 0.5 * dt
    k1 = evaluate(z, zd, ph, phd, r0, g0, g1, p)
    zd2 = zd + h * k1[0]
    phd2 = phd + h * k1[1]
    k2 = evaluate(z + h * zd, zd2, ph + h * phd, phd2, r1, g0, g1, p)
    zd3 = zd + h * k2[0]
    phd3 = phd + h * k2[1]
    k3 = evaluate(z + h * zd2, zd3, ph + h * phd2, phd3, r1, g0, g1, p)
    zd4 = zd + dt * k3[0]
    phd4 = phd + dt * k3[1]
    k4 = evaluate(z + dt * zd3, zd4, ph + dt * phd3, phd4, r2, g0, g1, p)
    z_new = z + dt / 6.0 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4)
    ph_new = ph + dt / 6.0 * (phd + 2.0 * phd2 + 2.0 * phd3 + phd4)
    zd_new = zd + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    phd_new = phd + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    return z_new, zd_new, ph_new, phd_new, k1


@njit(**INLINE)
def _raise(current, value, enabled):
    """max(current, value) where enabled, as selects (vectorisable)."""
    higher = value if value > current else current
    return higher if enabled else current


@njit(**INLINE)
def _lower(current, value, enabled):
    """min(current, value) where enabled, as selects (vectorisable)."""
    lower = value if value < current else current
    return lower if enabled else current


@njit(**INLINE)
def record(buf, j, t, dt, z, zd, ph, phd, k1, arm0, arm1, p):
    """Update lane j's indicators in chunk buffer ``buf`` with the sample at time t.

    Returns True while the lane goes on. Branch-free (every store is a select) so
    the lane loop vectorises; the batch and the trace kernels both use it, so every
    indicator is defined once. A lane that fell earlier is left untouched.
    """
    def at(row):
        return (B_ACC + row) * CHUNK + j

    active = buf[at(A_FELL)] == 0.0
    f0 = k1[2]
    f1 = k1[3]
    t_stab = k1[4]
    finite = np.isfinite(z) & np.isfinite(zd) & np.isfinite(ph) & np.isfinite(phd)
    diverged = (~finite) | (abs(z) > p[P_ZMAX]) | (abs(phd) > p[P_PHDMAX])
    # Toe stub: the swing foot is below the plate it is passing onto (less than the
    # toe clearance above it; + 0.0 leaves every penetration's sign as it was).
    clear = p[P_TOE_CLEARANCE]
    stub = (arm0 & (k1[7] + clear > 0.0)) | (arm1 & (k1[8] + clear > 0.0))
    tilt = abs(ph) > p[P_PHI_LIM]
    # Roll-over: the impulse of the moment the stabiliser asked for and the sole could
    # not give, |T_raw| − |T_stab| while saturated (module docstring). It only grows,
    # so the comparison with the threshold (inf when off) is a fall from then on.
    t_raw = stabiliser_demand(ph, phd, p)
    unmet = abs(t_raw) - abs(t_stab)
    unmet = unmet if k1[5] > 0.0 else 0.0
    rolled = buf[at(A_UNMET)] > p[P_ROLL_OVER]
    reason = FALL_TILT if tilt else FALL_NONE
    reason = FALL_ROLL_OVER if rolled else reason
    reason = FALL_TOE_STUB if stub else reason
    reason = FALL_DIVERGED if diverged else reason
    falls = active & (reason != FALL_NONE)
    keep = active & (reason == FALL_NONE)
    buf[at(A_FELL)] = 1.0 if falls else buf[at(A_FELL)]
    buf[at(A_REASON)] = float(reason) if falls else buf[at(A_REASON)]
    buf[at(A_FALL_TIME)] = t if falls else buf[at(A_FALL_TIME)]
    buf[at(A_PHI_MAX)] = _raise(buf[at(A_PHI_MAX)], ph, keep)
    buf[at(A_PHI_MIN)] = _lower(buf[at(A_PHI_MIN)], ph, keep)
    buf[at(A_L0_MAX)] = _raise(buf[at(A_L0_MAX)], k1[6], keep)
    buf[at(A_L0_MIN)] = _lower(buf[at(A_L0_MIN)], k1[6], keep)
    buf[at(A_T_MAX)] = _raise(buf[at(A_T_MAX)], t_stab, keep)
    buf[at(A_T_MIN)] = _lower(buf[at(A_T_MIN)], t_stab, keep)
    buf[at(A_TSAT)] += k1[5] * dt if keep else 0.0
    buf[at(A_UNMET)] += unmet * dt if keep else 0.0
    f_sum = f0 + f1
    margin = p[P_HALF_SOLE] - abs(t_stab) / (f_sum if f_sum > 1e-300 else 1e-300)
    buf[at(A_COP_MIN)] = _lower(buf[at(A_COP_MIN)], margin, keep & (f_sum > 0.0))
    # Contact events on the changed ground: armed at the plate switch, fired by the
    # first contact force after it; the 1st and 2nd events give φ_con1, φ_con2.
    armed0 = (buf[at(A_ARMED0)] > 0.0) | arm0
    armed1 = (buf[at(A_ARMED1)] > 0.0) | arm1
    fire0 = keep & armed0 & (f0 > 0.0)
    fire1 = keep & armed1 & (f1 > 0.0)
    fired = (1.0 if fire0 else 0.0) + (1.0 if fire1 else 0.0)
    events = buf[at(A_EVENTS)]
    first = (events == 0.0) & (fired >= 1.0)
    second = ((events == 1.0) & (fired >= 1.0)) | ((events == 0.0) & (fired >= 2.0))
    buf[at(A_CON1)] = ph if first else buf[at(A_CON1)]
    buf[at(A_CON2)] = ph if second else buf[at(A_CON2)]
    buf[at(A_EVENTS)] = events + fired
    buf[at(A_ARMED0)] = (1.0 if (armed0 & ~fire0) else 0.0) if keep else buf[at(A_ARMED0)]
    buf[at(A_ARMED1)] = (1.0 if (armed1 & ~fire1) else 0.0) if keep else buf[at(A_ARMED1)]
    return keep


@njit(**INLINE)
def _load_chunk(buf, state, acc, offsets, lo, hi, width):
    """Copy lanes lo..hi (at most CHUNK) into a chunk buffer, padded to ``width`` lanes.

    Padding lanes (hi − lo .. width) are copies of lane hi − 1.
    """
    for j in range(width):
        k = min(lo + j, hi - 1)
        buf[B_Z * CHUNK + j] = state[0, k]
        buf[B_ZD * CHUNK + j] = state[1, k]
        buf[B_PHI * CHUNK + j] = state[2, k]
        buf[B_PHID * CHUNK + j] = state[3, k]
        buf[B_OFFSET * CHUNK + j] = offsets[k]
        for r in range(N_ACC):
            buf[(B_ACC + r) * CHUNK + j] = acc[r, k]


@njit(**INLINE)
def padded_width(lanes):
    """Lanes a chunk of ``lanes`` (1..CHUNK) integrates: padded as VECTOR_LANES explains."""
    rest = lanes % VECTOR_LANES
    if rest < PAD_FROM:
        return lanes
    return min(lanes - rest + VECTOR_LANES, CHUNK)


@njit(**INLINE)
def _store_chunk(buf, state, acc, lo, hi):
    for j in range(hi - lo):
        state[0, lo + j] = buf[B_Z * CHUNK + j]
        state[1, lo + j] = buf[B_ZD * CHUNK + j]
        state[2, lo + j] = buf[B_PHI * CHUNK + j]
        state[3, lo + j] = buf[B_PHID * CHUNK + j]
        for r in range(N_ACC):
            acc[r, lo + j] = buf[(B_ACC + r) * CHUNK + j]


@njit(**INLINE)
def _lanes_step(buf, width, t, dt, r0, r1, r2, gb0, gb1, c0, c1, arm0, arm1, p):
    """One time step of lanes 0..width of ``buf``; returns how many are still walking.

    Also leaves the quantities evaluated at this sample in ``buf`` (for traces).
    """
    alive = 0
    for j in range(width):   # the vectorised loop: only buf is touched
        z = buf[B_Z * CHUNK + j]
        zd = buf[B_ZD * CHUNK + j]
        ph = buf[B_PHI * CHUNK + j]
        phd = buf[B_PHID * CHUNK + j]
        off = buf[B_OFFSET * CHUNK + j]
        g0 = gb0 + c0 * off
        g1 = gb1 + c1 * off
        zn, zdn, phn, phdn, k1 = rk4_step(z, zd, ph, phd, r0, r1, r2, g0, g1, dt, p)
        keep = record(buf, j, t, dt, z, zd, ph, phd, k1, arm0, arm1, p)
        buf[B_F0 * CHUNK + j] = k1[2]
        buf[B_F1 * CHUNK + j] = k1[3]
        buf[B_T_STAB * CHUNK + j] = k1[4]
        buf[B_SAT * CHUNK + j] = k1[5]
        buf[B_L0 * CHUNK + j] = k1[6]
        buf[B_FOOT0_Z * CHUNK + j] = k1[9]
        buf[B_FOOT1_Z * CHUNK + j] = k1[10]
        buf[B_GROUND0 * CHUNK + j] = g0
        buf[B_GROUND1 * CHUNK + j] = g1
        buf[B_Z * CHUNK + j] = zn if keep else z
        buf[B_ZD * CHUNK + j] = zdn if keep else zd
        buf[B_PHI * CHUNK + j] = phn if keep else ph
        buf[B_PHID * CHUNK + j] = phdn if keep else phd
        alive += 1 if keep else 0
    return alive


# Trace columns filled from the chunk buffer rows of lane 0 (the state before the step).
_TRACE_ROWS = ((TR_F0, B_F0), (TR_F1, B_F1), (TR_T_STAB, B_T_STAB), (TR_SAT, B_SAT),
               (TR_L0, B_L0), (TR_FOOT0_Z, B_FOOT0_Z), (TR_FOOT1_Z, B_FOOT1_Z),
               (TR_GROUND0, B_GROUND0), (TR_GROUND1, B_GROUND1))


@njit(**KERNEL)
def _simulate_chunk(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets, lo, hi,
                    trace):
    """Lanes lo..hi (at most CHUNK) from sample n0 to n1, in place; stops when all fell.

    If ``trace`` has rows, lane lo is logged into it (one row per sample). Returns
    the number of samples integrated. The one compiled function behind the batch,
    the serial and the trace kernels.
    """
    buf = np.empty(B_ROWS * CHUNK)
    width = padded_width(hi - lo)
    _load_chunk(buf, state, acc, offsets, lo, hi, width)
    p = param_tuple(prm)
    logging = trace.shape[0] > 0
    rows = n1 - n0
    for n in range(n0, n1):
        r0 = pattern_row(table, 2 * n)
        r1 = pattern_row(table, 2 * n + 1)
        r2 = pattern_row(table, 2 * n + 2)
        c0 = changed[n, 0]
        c1 = changed[n, 1]
        t = n * dt
        if logging:
            i = n - n0
            trace[i, TR_T] = t
            trace[i, TR_Z] = buf[B_Z * CHUNK]
            trace[i, TR_ZD] = buf[B_ZD * CHUNK]
            trace[i, TR_PHI] = buf[B_PHI * CHUNK]
            trace[i, TR_PHID] = buf[B_PHID * CHUNK]
        alive = _lanes_step(buf, width, t, dt, r0, r1, r2, ground[n, 0], ground[n, 1], c0, c1,
                            arm[n, 0] * c0 > 0.0, arm[n, 1] * c1 > 0.0, p)
        if logging:
            for col, row in _TRACE_ROWS:
                trace[i, col] = buf[row * CHUNK]
        if alive == 0:
            rows = n - n0 + 1
            break
    _store_chunk(buf, state, acc, lo, hi)
    return rows


@njit(**KERNEL)
def simulate_lanes_serial(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets):
    """Integrate every lane from sample n0 to n1, in place on ``state`` and ``acc``.

    Lane j walks on ground[n, foot] + changed[n, foot] * offsets[j]. ``state`` is
    (4, lanes): z, ż, φ, φ̇; ``acc`` is (N_ACC, lanes). Chunks of CHUNK lanes, each
    vectorised across its lanes, one after the other on the calling thread (safe
    from any thread); ``lanes.LanePool`` runs the same chunks on several threads.
    """
    no_trace = np.empty((0, N_TRACE))
    for lo in range(0, offsets.size, CHUNK):
        _simulate_chunk(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets,
                        lo, min(lo + CHUNK, offsets.size), no_trace)


@njit(**KERNEL)
def simulate_trace(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offset, trace):
    """One lane from n0 to n1 logging every sample into ``trace`` (n1 − n0, N_TRACE).

    ``state`` (4,) and ``acc`` (N_ACC, 1) are updated in place. Returns the number
    of rows written (fewer than n1 − n0 after a fall). Same compiled code as the batch.
    """
    lo = n0 - n0    # a run-time 0: a literal would make numba compile a second chunk kernel
    return _simulate_chunk(table, ground, changed, arm, n0, n1, dt, prm, state.reshape((4, 1)),
                           acc, np.full(1, offset), lo, lo + 1, trace)


@njit(**KERNEL)
def record_samples(acc, samples, prm):
    """Feed ``samples`` (rows, N_SAMPLE) into one accumulator column ``acc`` (N_ACC,).

    The same ``record`` as the kernels, for samples produced by another model, so
    every indicator keeps one definition. Returns the rows consumed (fewer after a fall).
    """
    buf = np.empty(B_ROWS * CHUNK)
    for r in range(N_ACC):
        buf[(B_ACC + r) * CHUNK] = acc[r]
    p = param_tuple(prm)
    rows = samples.shape[0]
    for i in range(samples.shape[0]):
        s = samples[i]
        # record reads the k1 entries 2..8 of evaluate's result.
        k1 = (0.0, 0.0, s[S_F0], s[S_F1], s[S_TSTAB], s[S_SAT], s[S_L0], s[S_PEN0], s[S_PEN1],
              0.0, 0.0)
        if not record(buf, 0, s[S_T], s[S_DT], s[S_Z], s[S_ZD], s[S_PHI], s[S_PHID], k1,
                      s[S_ARM0] > 0.0, s[S_ARM1] > 0.0, p):
            rows = i + 1
            break
    for r in range(N_ACC):
        acc[r] = buf[(B_ACC + r) * CHUNK]
    return rows
