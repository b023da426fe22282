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
from ground_height_corrector.validation import control_kernels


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
    """T_stab = sat(-Kp φ - Kd φ̇), saturated exactly as the three-mass kernel does.

    The gains and the limit; ``control_kernels.control_update`` evaluates it.
    """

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
    # Filtered loads and shears (control_kernels.C_*), carried from period to period.
    state: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(control_kernels.N_STATE))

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
        self.state[:] = 0.0
        self.state[control_kernels.C_LOAD0:control_kernels.C_LOAD1 + 1] = loads

    def __post_init__(self):
        self.parameters = control_kernels.controller_parameters(self)

    def apply(self, ctrl, q_ref, qd_ref, support, phi, phid, forces, shear, step,
              foot_pitch=(0.0, 0.0), foot_rate=(0.0, 0.0)):
        """Write the eight controls into ``ctrl`` (MjData.ctrl); return (T_stab, saturated).

        ``support`` is the planned share of each foot (``planned_support``), ``forces``
        and ``shear`` the measured vertical and horizontal ground force on each foot
        [N], ``foot_pitch`` / ``foot_rate`` each foot's pitch to the world and its rate.
        Saturated means the PD demand was not met: by the three-mass model's
        (sole/2)(m_b + 2 m_f) g limit or by the CoP capacity of the loaded feet. The
        law is ``control_kernels.control_update`` (compiled; derivation there).
        """
        return control_kernels.control_update(
            self.parameters, self.state, q_ref, qd_ref, support, phi, phid,
            np.asarray(forces, dtype=float), np.asarray(shear, dtype=float),
            np.asarray(foot_pitch, dtype=float), np.asarray(foot_rate, dtype=float),
            step, ctrl)
