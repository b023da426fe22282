"""Joint references from the ideal pattern (analytic two-link IK) and the control law.

Control, as in the paper's setting (fixed step timing, no footstep adaptation):

* Hips and knees: stiff PD position servos with velocity feed-forward tracking the
  IK of the ideal trajectories. The pattern gives the trunk CoM r_b and the sole
  points r_f (on the sole, under the ankle) in the frame of reference (FoR). The
  trunk is upright in the FoR (the three-mass body "stays upright in the FoR"), so
  the FoR is the trunk frame and the IK needs no state: hip-to-ankle vector
  d = (r_f + ankle_height e_z) - (r_b - com_above_hip e_z), all in the trunk frame.
  Hence, with rigid servos, the whole robot is the three-mass model's rigid
  pattern configuration, pitched by the trunk pitch φ.
* Ankles: a swing foot is servoed parallel to the trunk (ankle = -(hip + knee)):
  the pattern's foot is a point, so its orientation is a free choice; parallel to
  the FoR is what tracking the ideal trajectory in the FoR means. A loaded foot's
  ankle is torque controlled: it applies its share of T_stab = sat(-Kp φ - Kd φ̇),
  i.e. shifts that foot's CoP, the three-mass model's "stabilisation torque" on
  φ. The share follows the planned ZMP (single support: the stance foot; double
  support: linear hand-over), restricted to loaded feet and to each sole's CoP
  capacity (``JointController``). The servo part fades out as the normal force
  rises to ``load_threshold`` (a stiff ankle on a flat-footed stance would add a
  ground moment the reduced model does not have); a foot-flat feedback, zero
  while the sole lies flat, keeps a pushed foot from staying tipped on its edge.
* φ and φ̇ come from the trunk (an ideal IMU); the foot forces are those of the
  previous control period's first physics step (a force sensor 0.75 ms old),
  low-pass filtered.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ground_height_corrector.model.params import ConfigError


def leg_ik(dx, dz, thigh: float, shank: float):
    """Hip and knee angles putting the ankle at (dx, dz) from the hip (trunk frame).

    Angles about +y (positive = the distal link swings backwards); the knee bends
    forwards (q_knee >= 0). Link direction at angle q is (-sin q, -cos q).
    """
    dx = np.asarray(dx, dtype=float)
    dz = np.asarray(dz, dtype=float)
    dist2 = dx * dx + dz * dz
    cos_knee = (dist2 - thigh * thigh - shank * shank) / (2.0 * thigh * shank)
    if np.any(np.abs(cos_knee) > 1.0):
        raise ConfigError('IK target out of reach of the leg')
    knee = np.arccos(cos_knee)
    toward = np.arctan2(-dx, -dz)                 # direction of the hip-to-ankle vector
    inner = np.arctan2(shank * np.sin(knee), thigh + shank * np.cos(knee))
    return toward - inner, knee


def leg_fk(hip, knee, thigh: float, shank: float):
    """Ankle position relative to the hip (trunk frame) for given hip and knee angles."""
    x = -thigh * np.sin(hip) - shank * np.sin(hip + knee)
    z = -thigh * np.cos(hip) - shank * np.cos(hip + knee)
    return x, z


@dataclasses.dataclass(frozen=True)
class JointReference:
    """Joint angles and rates, one row per MuJoCo step, in ``multibody.JOINTS`` order."""

    q: np.ndarray            # (n, 6) [rad]
    qd: np.ndarray           # (n, 6) [rad/s]
    reach: float             # largest hip-to-ankle distance / leg length along the run
    clipped: int = 0         # rows whose target was pulled back to max_reach (clip=True)


def joint_reference(bodies: np.ndarray, mb, step: float, clip: bool = False) -> JointReference:
    """IK of the pattern's ``bodies`` rows (x, z, ẋ, ż, ẍ, z̈ of body, foot 0, foot 1).

    ``step`` is the time between rows; q̇ is the exact derivative of the IK map
    (chain rule through the 2x2 leg Jacobian), not a finite difference. A target
    beyond ``max_reach`` of the leg is an error, or with ``clip`` (the walking plant
    on rough terrain: a constant-height pattern stepping up stretches the trailing
    leg) pulled back along the hip-ankle line, so the foot then stays short of it.
    """
    th, sh = mb.thigh.length, mb.shank.length
    hip_x, hip_z = bodies[:, 0, 0], bodies[:, 0, 1] - mb.trunk.com_above_hip
    hip_xd, hip_zd = bodies[:, 0, 2], bodies[:, 0, 3]
    n = bodies.shape[0]
    q = np.empty((n, 6))
    qd = np.empty((n, 6))
    reach = 0.0
    clipped = 0
    limit = mb.simulation.max_reach * (th + sh)
    for i in (0, 1):
        f = bodies[:, 1 + i]
        dx = f[:, 0] - hip_x
        dz = f[:, 1] + mb.foot.ankle_height - hip_z
        dxd = f[:, 2] - hip_xd
        dzd = f[:, 3] - hip_zd
        dist = np.hypot(dx, dz)
        reach = max(reach, float(np.max(dist)) / (th + sh))
        far = dist > limit
        if far.any():
            if not clip:
                raise ConfigError(
                    f'the pattern needs {reach:.3f} of the leg length (max_reach = '
                    f'{mb.simulation.max_reach}); shorten the step or lengthen the legs')
            scale = np.where(far, limit / dist, 1.0)
            dx, dz, dxd, dzd = dx * scale, dz * scale, dxd * scale, dzd * scale
            clipped += int(far.sum())
        hip, knee = leg_ik(dx, dz, th, sh)
        # Jacobian of (x, z) = leg_fk(hip, knee) and its inverse applied to (ẋ, ż).
        s1, c1 = np.sin(hip), np.cos(hip)
        s12, c12 = np.sin(hip + knee), np.cos(hip + knee)
        j11 = -th * c1 - sh * c12
        j12 = -sh * c12
        j21 = th * s1 + sh * s12
        j22 = sh * s12
        det = j11 * j22 - j12 * j21
        hip_d = (j22 * dxd - j12 * dzd) / det
        knee_d = (-j21 * dxd + j11 * dzd) / det
        q[:, 3 * i] = hip
        q[:, 3 * i + 1] = knee
        q[:, 3 * i + 2] = -(hip + knee)           # swing foot parallel to the trunk
        qd[:, 3 * i] = hip_d
        qd[:, 3 * i + 1] = knee_d
        qd[:, 3 * i + 2] = -(hip_d + knee_d)
    del step
    return JointReference(q, qd, reach, clipped)


@dataclasses.dataclass
class Stabilizer:
    """T_stab = sat(-Kp φ - Kd φ̇), saturated exactly as the three-mass kernel does."""

    kp: float
    kd: float
    torque_limit: float       # (sole/2)(m_b + 2 m_f) g, "weight" mode
    half_sole: float
    force_mode: bool

    @classmethod
    def from_config(cls, config) -> 'Stabilizer':
        """Build the stabiliser of a three-mass Config (same gains, same limit)."""
        st = config.stabilizer
        return cls(st.kp, st.kd, config.torque_limit, 0.5 * config.robot.sole_length,
                   st.limit_mode == 'force')

    def __call__(self, phi: float, phid: float, force_sum: float):
        """(T_stab, saturated) for pitch φ, rate φ̇ and total normal force ΣF."""
        raw = -self.kp * phi - self.kd * phid
        if self.force_mode:
            limit = self.half_sole * force_sum
        else:
            limit = self.torque_limit if force_sum > 0.0 else 0.0   # none in flight
        t_stab = min(max(raw, -limit), limit)
        return t_stab, (force_sum > 0.0 and abs(raw) > limit)


def planned_support(t, gait) -> np.ndarray:
    """Planned load share of each foot at times ``t``, from the pattern's ZMP.

    Step k: single support on foothold k (foot k mod 2) gets everything; in double
    support the ZMP moves linearly to foothold k + 1, and the share with it. This is
    how a ZMP-based force distribution splits the stabiliser moment between the feet.
    """
    t = np.asarray(t, dtype=float)
    T, tss = gait.step_duration, gait.t_ss
    k = np.floor(t / T + 1e-12).astype(np.int64)
    sigma = np.clip((t - k * T - tss) / gait.t_ds, 0.0, 1.0)
    share = np.empty(t.shape + (2,))
    stance = k % 2
    share[..., 0] = np.where(stance == 0, 1.0 - sigma, sigma)
    share[..., 1] = 1.0 - share[..., 0]
    return share


@dataclasses.dataclass
class JointController:
    """Maps references, φ, φ̇ and the foot loads to MuJoCo controls.

    T_stab is split between the feet by the planned support (``planned_support``),
    restricted to feet that actually carry load: a foot touching down early (EC)
    has no planned share and stays torque-free, a point contact as in the reduced
    model; a foot still loaded while the pattern lifts it gives its share up. Each
    foot's share is limited to its CoP capacity cop_limit · (sole/2) · F_i (beyond it
    a real foot tips over its edge; the three-mass model's point feet cannot), and
    what one foot cannot take goes to the other. The measured loads are low-pass
    filtered (time constant ``force_filter``), like a force sensor's signal.
    """

    kp: np.ndarray            # (6,) servo stiffness per actuator
    kd: np.ndarray            # (6,)
    load_threshold: float
    cop_limit: float          # fraction of the half sole the commanded CoP may use
    half_sole: float
    force_filter: float       # [s]
    stabilizer: Stabilizer
    ankle_height: float = 0.0
    flat_kp: float = 0.0      # [N m/rad] foot-flat feedback of a loaded foot
    flat_kd: float = 0.0      # [N m s/rad]
    loads: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    shears: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    ctrl: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(8))

    @classmethod
    def from_config(cls, mb, config) -> 'JointController':
        """Gains from the multibody YAML, stabiliser from the three-mass Config."""
        s = mb.servo
        kp = np.array([s.hip_kp, s.knee_kp, s.ankle_kp] * 2)
        kd = np.array([s.hip_kd, s.knee_kd, s.ankle_kd] * 2)
        return cls(kp, kd, mb.stance.load_threshold, mb.stance.cop_limit,
                   0.5 * config.robot.sole_length, mb.stance.force_filter,
                   Stabilizer.from_config(config), mb.foot.ankle_height,
                   mb.stance.flat_kp, mb.stance.flat_kd)

    def reset(self, loads=(0.0, 0.0)) -> None:
        """Start the load filter at ``loads`` [N] (and no horizontal force)."""
        self.loads = np.array(loads, dtype=float)
        self.shears = np.zeros(2)

    def _capacity(self, load: float, shear: float):
        """Interval of T_stab shares a foot with this load and shear can take [N m]."""
        if load <= 0.0:
            return 0.0, 0.0
        reach = self.cop_limit * self.half_sole * load
        offset = -self.ankle_height * shear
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
        a = step / (self.force_filter + step) if self.force_filter > 0.0 else 1.0
        loads = self.loads
        loads += a * (np.maximum(forces, 0.0) - loads)
        self.shears += a * (np.asarray(shear) - self.shears)
        f0, f1 = float(loads[0]), float(loads[1])
        t_stab, sat = self.stabilizer(phi, phid, f0 + f1)
        grip0 = min(f0 / self.load_threshold, 1.0)
        grip1 = min(f1 / self.load_threshold, 1.0)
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
        ctrl[:6] = self.kp * q_ref + self.kd * qd_ref    # hips, knees: MuJoCo adds -kp q - kd q̇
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
            flat = grip * (-self.flat_kp * foot_pitch[i] - self.flat_kd * foot_rate[i])
            ctrl[k] = servo
            ctrl[6 + i] = (servo * (self.kp[k] * q_ref[k] + self.kd[k] * qd_ref[k]) - share
                           + flat)
        data.ctrl[:] = ctrl
        return applied, sat
