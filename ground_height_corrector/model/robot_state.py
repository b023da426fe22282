"""Where the robot is: the state the three-mass model starts a prediction from.

The periodic prediction assumes the robot is in its flat-ground gait when the next
foot comes down. A ``RobotState`` says where it really is, in the coordinates of
``dynamics.py`` and the timeline of ``pattern.py``:

* ``z``, ``z_rate`` — z_FoR [m], ż_FoR [m/s]: vertical displacement of the robot's
  frame of reference from the plan. Upward positive. It includes the model's contact
  compression: standing still on its plan the model has z = −(m g)/k_c per loaded
  foot (about −6 mm with the default contact).
* ``phi``, ``phi_rate`` — φ_FoR [rad], φ̇_FoR [rad/s]: pitch of the whole robot away
  from its plan, positive forward (+x, the walking direction).
* ``phase`` [s], 0 <= phase < T: time since the current step began. A step begins
  when the rear foot lifts off (start of single support on the stance foot); the
  swing foot touches down at (1 − double_support_ratio) T, double support follows.
* ``stance_foot`` — 'left' or 'right', the foot that stands through this step's
  single support (bookkeeping only: the sagittal model treats both feet alike).
* ``stance_height`` [m]: real height of the stance foothold relative to where the
  plan has it (0 for a controller that re-anchors its plan on the stance foot).
* ``other_height`` [m]: the same for the other foot's foothold — before touchdown the
  one the swing foot lifted off from, in double support the one it just landed on.
* ``stance_plan``, ``other_plan`` [m] (optional): the planned heights of those two
  footholds in the frame of the height estimates (μ). With them the prediction
  walks the plan the robot really follows — the swing foot's apex is h above the
  higher planned foothold and the body height follows the plan, so an early contact
  caused by a foothold planned too low is not a toe stub — instead of a flat plan.
* ``stamp`` [s] (optional): the time the state was measured, for an age check.

The estimate the state is used with always concerns the next foothold that has not
been touched yet: the current swing foot's before touchdown, the one after it in
double support.

How a real controller fills it:

* φ, φ̇ — the IMU's trunk pitch minus the planned trunk pitch, and the gyro's pitch
  rate (trunk pitch stands for the whole robot's tilt, as in the model, where the
  upper body stays upright in the tilting frame).
* z — from leg kinematics: the height of the stance sole relative to its planned
  height, Δ_sole (foot on the ground: ``stance_height``), gives
  z = Δ_sole + x_f sin φ + z_f (1 − cos φ) − δ_c, with (x_f, z_f) the stance foot's
  planned position in the frame (the sole sits x_f ahead of the frame origin, which
  is under the mean ZMP) and δ_c the model's contact compression (m g / k_c in single
  support, half of it per foot in double support). For small φ and a foot near the
  origin, z ≈ Δ_sole − δ_c; ż is the base's vertical velocity minus the planned one.
* phase — the controller's step timer (time since the last lift-off).
* stance_height, other_height — the touchdown heights the controller measured when
  those feet landed, minus the heights it had planned for them.
"""

from __future__ import annotations

import dataclasses
import math

FEET = ('left', 'right')

# Reasons ``validate`` returns (stable identifiers, for counters and warnings).
REASONS = ('missing', 'non_finite', 'plan_incomplete', 'tilt', 'diverged',
           'phase_out_of_range', 'height_out_of_range', 'stance_foot', 'stale', 'future_stamp')


@dataclasses.dataclass(frozen=True)
class RobotState:
    """The robot's state for a prediction (fields and units: see the module docstring)."""

    z: float
    z_rate: float
    phi: float
    phi_rate: float
    phase: float
    stance_foot: str = 'left'
    stance_height: float = 0.0
    other_height: float = 0.0
    stance_plan: float | None = None
    other_plan: float | None = None
    stamp: float | None = None

    @property
    def vector(self) -> tuple[float, float, float, float]:
        """(z, ż, φ, φ̇), the kernels' state order."""
        return (self.z, self.z_rate, self.phi, self.phi_rate)

    @classmethod
    def from_vector(cls, vector, phase: float = 0.0, **fields) -> 'RobotState':
        """Make a state from a kernel state vector (z, ż, φ, φ̇)."""
        z, zd, ph, phd = (float(v) for v in vector)
        return cls(z, zd, ph, phd, float(phase), **fields)


def validate(state: RobotState | None, step_duration: float, falls, max_height: float,
             now: float | None = None, max_age: float | None = None) -> str | None:
    """Return why ``state`` cannot be predicted from, or None if it can.

    ``falls`` holds the fall limits (``config.falls``: phi_limit, max_vertical_offset,
    max_pitch_rate): a state beyond them has fallen already. ``max_height`` bounds
    |stance_height| and |other_height| [m]. With ``now`` and ``max_age`` [s] a state
    older than ``max_age`` is 'stale', one stamped more than ``max_age`` ahead of
    ``now`` 'future_stamp'. A missing state (None) is 'missing'.
    """
    if state is None:
        return 'missing'
    numbers = (state.z, state.z_rate, state.phi, state.phi_rate, state.phase,
               state.stance_height, state.other_height)
    plans = (state.stance_plan, state.other_plan)
    if (plans[0] is None) != (plans[1] is None):
        return 'plan_incomplete'
    if plans[0] is not None:
        numbers = numbers + plans
    try:
        if not all(math.isfinite(float(v)) for v in numbers):
            return 'non_finite'
    except (TypeError, ValueError):
        return 'non_finite'
    if abs(state.phi) >= falls.phi_limit:
        return 'tilt'
    if abs(state.z) >= falls.max_vertical_offset or abs(state.phi_rate) >= falls.max_pitch_rate:
        return 'diverged'
    if not 0.0 <= state.phase < step_duration:
        return 'phase_out_of_range'
    if abs(state.stance_height) > max_height or abs(state.other_height) > max_height:
        return 'height_out_of_range'
    if plans[0] is not None and abs(plans[1] - plans[0]) > max_height:
        return 'height_out_of_range'
    if state.stance_foot not in FEET:
        return 'stance_foot'
    if now is not None and max_age is not None and state.stamp is not None:
        try:
            age = float(now) - float(state.stamp)
        except (TypeError, ValueError):
            return 'non_finite'
        if not math.isfinite(age):
            return 'non_finite'
        if age > max_age:
            return 'stale'
        if age < -max_age:
            return 'future_stamp'
    return None
