"""The model's ``RobotState`` from a robot's standard messages: Odometry, Imu and its step timer.

A walking controller that does not publish the labelled ``robot_state`` topic usually
has ``nav_msgs/Odometry`` (its base pose and twist), ``sensor_msgs/Imu`` (trunk
orientation and gyro) and its walking pattern: step timing (the walking parameters)
and the touchdowns. :func:`robot_state_from` turns those into the
``model.robot_state.RobotState`` the prediction starts from, or a
:class:`~ground_height_corrector.checks.Rejection` (a reason of ``REASONS`` for the
caller's counter, and a message). Pure functions of the messages' fields: no rclpy
calls, no clock reads (the caller passes ``now``).

Conventions (``model/robot_state.py``, ``model/pattern.py``, ``model/dynamics.py``):

* ROS frames are x forward, y left, z up (REP 103). The model's pitch φ turns a mass
  at pattern place (x, z_p) to X = x cos φ + z_p sin φ, Z = −x sin φ + z_p cos φ:
  the rotation about +y by φ, which tips the trunk's top forward (nose down). So
  φ is the ROS pitch about +y, positive forward, with no sign change.
* Step k occupies [kT, (k + 1)T): it begins when the rear foot lifts off (single
  support on foothold k); the swing foot touches down on foothold k + 1 at
  T_ss = (1 − double_support_ratio) T; double support fills the rest of the step.
  So at time t after the last touchdown (elapsed e = t − t_td):
  e < T_ds: double support of the step that ended with that touchdown, phase
  T_ss + e, the stance foothold is the one before the touchdown's;
  e >= T_ds: the next step's single support, phase e − T_ds (time since the rear
  foot's lift-off), the touchdown's foothold is the stance foothold.
  No touchdown for a whole step more (e >= T_ds + T) means one was missed:
  rejected, not guessed.
* The pattern's heights are measured from the pitch pivot P, which the plant moves
  onto the stance foothold's plan at the start of every step (``model/walker.py``);
  the body mass is planned body_height above the stance foothold, blended over the
  step towards the next foothold with Q(phase / T) (``pattern._vertical``), and
  x_b(phase) ahead of the frame's origin (``pattern.body_x``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.checks import Rejection
from ground_height_corrector.model.params import GRAVITY
from ground_height_corrector.model.pattern import Gait, body_x, quintic
from ground_height_corrector.model.robot_state import FEET, RobotState

# Reasons a bridge returns (stable identifiers, for counters: e.g. state_bridge.<reason>).
REASONS = (
    'no_touchdown', 'touchdown_missed', 'touchdown_future', 'odometry_frame', 'base_frame',
    'imu_frame', 'invalid_stamp', 'stale', 'future_stamp', 'non_finite_odometry',
    'non_finite_imu', 'bad_quaternion', 'orientation_unavailable', 'gyro_unavailable',
    'gyro_saturated', 'non_finite_plan', 'bad_gait', 'stance_foot', 'non_finite_state',
)
# [s] A state this close after the end of double support is taken as the next step's start
# (a touchdown time computed as now − T_ds must not round into the previous step's end).
PHASE_TOLERANCE = 1e-9


@dataclasses.dataclass(frozen=True)
class BridgeConfig:
    """What the bridge checks the messages against, and the robot's geometry.

    * ``odometry_frame``: required ``Odometry.header.frame_id``, the frame of the
      plans and of the height estimates ('' accepts any);
    * ``base_frame``: required ``child_frame_id`` ('' accepts any);
    * ``imu_frame``: required ``Imu.header.frame_id`` ('' accepts any); the IMU axes
      are taken as the trunk's (x forward, y left);
    * ``max_age`` [s]: a message older than this at ``now`` is 'stale', one stamped
      more than this ahead of ``now`` 'future_stamp';
    * ``gyro_limit`` [rad/s]: the gyro's range; |ω| at or beyond it on an axis is
      'gyro_saturated' (its reading is a clipped value, not a rate);
    * ``quaternion_tolerance``: |‖q‖ − 1| above it is 'bad_quaternion';
    * ``body_offset`` [m]: the body mass (the model's upper body) above the base frame
      origin, along the base's z axis;
    * ``planned_pitch`` [rad]: the trunk pitch the walking pattern plans (0: upright,
      as in the model);
    * ``contact_compression`` [m]: the model's contact compression δ_c subtracted from
      z (``model/robot_state.py``: for a real robot, odometry at its plan is the model
      compressed by δ_c; see :func:`model_compression`). None: computed from
      ``robot``/``contact`` per phase; 0 for a plant whose odometry is the model's own
      body (the demo's).
    """

    odometry_frame: str = 'odom'
    base_frame: str = ''
    imu_frame: str = ''
    max_age: float = 0.1
    gyro_limit: float = math.radians(2000.0)
    quaternion_tolerance: float = 0.01
    body_offset: float = 0.0
    planned_pitch: float = 0.0
    contact_compression: float | None = 0.0


@dataclasses.dataclass(frozen=True)
class Footholds:
    """The walking pattern around the last touchdown, in the odometry frame.

    ``touchdown_time`` [s, ROS clock]: when the last touchdown happened (None: none
    yet); ``touchdown_foot``: 'left' or 'right', the foot that came down;
    ``landed_plan`` [m]: the planned height of the foothold it came down on;
    ``previous_plan`` [m]: the planned height of the foothold the other foot stands on;
    ``next_plan`` [m]: the planned height of the foothold after ``landed`` (the one the
    next swing goes to; None: as ``landed_plan``, i.e. no body blend);
    ``landed_height``, ``previous_height`` [m]: measured heights of those footholds
    (touchdowns; None: as planned).
    """

    touchdown_time: float | None
    touchdown_foot: str
    landed_plan: float
    previous_plan: float
    next_plan: float | None = None
    landed_height: float | None = None
    previous_height: float | None = None


def model_compression(config, phase: float, gait: Gait) -> float:
    """δ_c [m]: m g / k_c in single support, half of it in double support.

    m = body_mass + 2 foot_mass; each foot's unilateral spring k_c carries the whole
    weight in single support and half of it in double support.
    """
    r = config.robot
    weight = GRAVITY * (r.body_mass + 2.0 * r.foot_mass)
    single = weight / config.contact.stiffness
    return single if phase < gait.t_ss else 0.5 * single


def _stamp(header) -> float | None:
    if not 0 <= int(header.stamp.nanosec) < 1_000_000_000:
        return None
    return int(header.stamp.sec) + 1e-9 * int(header.stamp.nanosec)


def _finite(*values) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def _unit(q, tolerance: float):
    """(x, y, z, w) normalised, or None if it is no rotation (zero, far from unit)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm == 0.0 or abs(norm - 1.0) > tolerance:
        return None
    return x / norm, y / norm, z / norm, w / norm


def _rotation(q):
    """Rotation matrix (rows) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def pitch_roll(q) -> tuple[float, float]:
    """(pitch, roll) [rad] of a unit quaternion in the ZYX (yaw, pitch, roll) convention.

    pitch = asin(2(w y − z x)), positive about +y (nose down: forward, see the module
    docstring); roll = atan2(2(w x + y z), 1 − 2(x² + y²)). The yaw (the walking
    direction) drops out: the pitch is the tilt in the robot's sagittal plane.
    """
    x, y, z, w = q
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    return math.asin(s), math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def _check_stamp(header, now: float, max_age: float, what: str):
    stamp = _stamp(header)
    if stamp is None:
        return None, Rejection('invalid_stamp', f'{what} header.stamp.nanosec is not below 10^9')
    age = now - stamp
    if not math.isfinite(age):
        return None, Rejection('invalid_stamp', f'{what} stamp {stamp} cannot be compared')
    if age > max_age:
        return None, Rejection('stale', f'{what} is {age:.3f} s old (more than {max_age} s)')
    if age < -max_age:
        return None, Rejection('future_stamp', f'{what} is stamped {-age:.3f} s in the future')
    return stamp, None


def robot_state_from(odometry, imu, gait: Gait, footholds: Footholds, now: float,
                     config: BridgeConfig = BridgeConfig(), *, arrival: float | None = None,
                     model_config=None) -> RobotState | Rejection:
    """Build the model's RobotState from Odometry, Imu and the pattern (see the module doc).

    ``now`` [s]: the ROS time the state is built at (the clock of the messages' stamps
    and of ``footholds.touchdown_time``), which their age is checked against. The state
    is the one the messages measured: its phase is the older message's stamp minus the
    touchdown time, and its ``stamp`` is that stamp, moved onto the clock of ``arrival``
    (the caller's steady clock, as ``ros.inputs.parse_robot_state`` does:
    arrival − (now − stamp)); without ``arrival`` it stays on the ROS clock.
    ``model_config`` (a Config) is needed only when ``config.contact_compression`` is
    None. Never raises on message contents.
    """
    try:
        return _robot_state_from(odometry, imu, gait, footholds, float(now), config,
                                 arrival, model_config)
    except (TypeError, ValueError, OverflowError, ZeroDivisionError, FloatingPointError) as exc:
        return Rejection('non_finite_state', f'robot state not computable: {exc}')


def _robot_state_from(odometry, imu, gait, footholds, now, config, arrival, model_config):
    T = float(gait.step_duration)
    if not (_finite(T, gait.double_support_ratio, gait.body_height) and T > 0.0
            and 0.0 < gait.double_support_ratio < 1.0 and gait.body_height > 0.0):
        return Rejection('bad_gait', f'walking pattern cannot be timed: {gait}')
    t_ss, t_ds = gait.t_ss, gait.t_ds

    # -- frames and stamps -------------------------------------------------------------------
    if config.odometry_frame and odometry.header.frame_id != config.odometry_frame:
        return Rejection('odometry_frame', f'odometry in frame {odometry.header.frame_id!r}, '
                         f'expected {config.odometry_frame!r}')
    if config.base_frame and odometry.child_frame_id != config.base_frame:
        return Rejection('base_frame', f'odometry of {odometry.child_frame_id!r}, '
                         f'expected {config.base_frame!r}')
    if config.imu_frame and imu.header.frame_id != config.imu_frame:
        return Rejection('imu_frame', f'imu in frame {imu.header.frame_id!r}, '
                         f'expected {config.imu_frame!r}')
    odom_stamp, problem = _check_stamp(odometry.header, now, config.max_age, 'odometry')
    if problem is not None:
        return problem
    imu_stamp, problem = _check_stamp(imu.header, now, config.max_age, 'imu')
    if problem is not None:
        return problem

    # -- message values ------------------------------------------------------------------------
    pose, twist = odometry.pose.pose, odometry.twist.twist
    odom_values = (pose.position.z, pose.orientation.x, pose.orientation.y,
                   pose.orientation.z, pose.orientation.w, twist.linear.x, twist.linear.y,
                   twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z)
    if not _finite(*odom_values):
        return Rejection('non_finite_odometry', 'odometry pose or twist is not finite')
    if float(imu.orientation_covariance[0]) == -1.0:
        return Rejection('orientation_unavailable',
                         'imu has no orientation (orientation_covariance[0] == -1)')
    if float(imu.angular_velocity_covariance[0]) == -1.0:
        return Rejection('gyro_unavailable',
                         'imu has no gyro (angular_velocity_covariance[0] == -1)')
    gyro = (float(imu.angular_velocity.x), float(imu.angular_velocity.y),
            float(imu.angular_velocity.z))
    o = imu.orientation
    if not _finite(o.x, o.y, o.z, o.w, *gyro):
        return Rejection('non_finite_imu', 'imu orientation or angular velocity is not finite')
    if max(abs(v) for v in gyro) >= config.gyro_limit:
        return Rejection('gyro_saturated', f'gyro reads {gyro} rad/s, at its range '
                         f'±{config.gyro_limit:g} rad/s')
    q_base = _unit(pose.orientation, config.quaternion_tolerance)
    q_trunk = _unit(o, config.quaternion_tolerance)
    if q_base is None or q_trunk is None:
        which = 'odometry' if q_base is None else 'imu'
        return Rejection('bad_quaternion', f'{which} orientation is not a unit quaternion')

    # -- where in the step -------------------------------------------------------------------
    if footholds.touchdown_time is None:
        return Rejection('no_touchdown', 'no touchdown yet: the step phase is unknown')
    if footholds.touchdown_foot not in FEET:
        return Rejection('stance_foot', f'touchdown foot {footholds.touchdown_foot!r}, '
                         f'expected one of {FEET}')
    plans = [footholds.landed_plan, footholds.previous_plan]
    plans += [v for v in (footholds.next_plan, footholds.landed_height,
                          footholds.previous_height) if v is not None]
    if not _finite(*plans, footholds.touchdown_time):
        return Rejection('non_finite_plan', 'a planned or measured foothold height (or the '
                         'touchdown time) is not finite')
    # The state is the one the messages measured: its phase at their (older) stamp.
    measured = min(odom_stamp, imu_stamp)
    elapsed = measured - float(footholds.touchdown_time)
    if elapsed < -config.max_age:
        return Rejection('touchdown_future', f'last touchdown {-elapsed:.3f} s in the future')
    elapsed = max(elapsed, 0.0)
    if elapsed >= t_ds + T - PHASE_TOLERANCE:
        return Rejection('touchdown_missed', f'no touchdown for {elapsed:.3f} s, more than a '
                         f'step ({T} s) after the last double support')
    landed = float(footholds.landed_plan)
    previous = float(footholds.previous_plan)
    nxt = landed if footholds.next_plan is None else float(footholds.next_plan)
    landed_off = 0.0 if footholds.landed_height is None else footholds.landed_height - landed
    previous_off = (0.0 if footholds.previous_height is None
                    else footholds.previous_height - previous)
    other_foot = FEET[1 - FEET.index(footholds.touchdown_foot)]
    if elapsed < t_ds - PHASE_TOLERANCE:
        # Double support of the step that the touchdown ended: the stance foothold is the
        # one before; the body blends from it onto the one just landed on.
        phase = t_ss + elapsed
        stance_foot, stance_plan, other_plan = other_foot, previous, landed
        stance_height, other_height, blend_to = previous_off, landed_off, landed
    else:
        # Single support of the next step: time since the rear foot's lift-off.
        phase = elapsed - t_ds
        stance_foot, stance_plan, other_plan = footholds.touchdown_foot, landed, previous
        stance_height, other_height, blend_to = landed_off, previous_off, nxt
    phase = min(max(phase, 0.0), math.nextafter(T, 0.0))     # rounding only

    # -- pitch: φ = trunk pitch about +y minus the planned one ----------------------------------
    pitch, roll = pitch_roll(q_trunk)
    phi = pitch - config.planned_pitch
    # φ̇: the ZYX pitch rate from body rates, θ̇ = ω_y cos(roll) − ω_z sin(roll) (the gyro's
    # y reading for an upright roll; the planned pitch is constant).
    phi_rate = gyro[1] * math.cos(roll) - gyro[2] * math.sin(roll)

    # -- z, ż: the body's height and vertical speed minus the planned ones --------------------
    rot = _rotation(q_base)
    d = config.body_offset
    # Body point = base + R (0, 0, d); its world velocity v + ω × (R d e_z), with the
    # Odometry twist in child_frame_id (the base frame) turned into the odometry frame.
    lin = [sum(rot[i][j] * v for j, v in enumerate((twist.linear.x, twist.linear.y,
                                                    twist.linear.z))) for i in range(3)]
    ang = [sum(rot[i][j] * v for j, v in enumerate((twist.angular.x, twist.angular.y,
                                                    twist.angular.z))) for i in range(3)]
    arm = (d * rot[0][2], d * rot[1][2], d * rot[2][2])
    body_z = float(pose.position.z) + arm[2]
    body_zd = lin[2] + ang[0] * arm[1] - ang[1] * arm[0]
    # The pattern at this phase, heights over the pivot P (on the stance foothold's plan):
    # z_p = body_height + (z1 − z0) Q(q), ż_p = (z1 − z0) Q'(q) / T, q = phase / T.
    q, q1, _ = quintic(phase / T)
    rise = blend_to - stance_plan
    z_p = gait.body_height + rise * float(q)
    zd_p = rise * float(q1) / T
    xb, xbd, _ = (float(v[0]) for v in body_x(gait, np.array([phase]), GRAVITY))
    # Z = P + z + (−x_b sin φ + z_p cos φ),  Ż = ż + (−ẋ_b sin φ + ż_p cos φ) − X φ̇,
    # X = x_b cos φ + z_p sin φ (model/walker.py), solved for z and ż.
    c, s = math.cos(phi), math.sin(phi)
    if config.contact_compression is None:
        compression = model_compression(model_config, phase, gait)
    else:
        compression = float(config.contact_compression)
    z = body_z - stance_plan - (z_p * c - xb * s) - compression
    z_rate = body_zd + xbd * s - zd_p * c + (xb * c + z_p * s) * phi_rate

    stamp = measured if arrival is None else float(arrival) - (now - measured)
    state = RobotState(z=float(z), z_rate=float(z_rate), phi=float(phi),
                       phi_rate=float(phi_rate), phase=float(phase), stance_foot=stance_foot,
                       stance_height=float(stance_height), other_height=float(other_height),
                       stance_plan=float(stance_plan), other_plan=float(other_plan),
                       stamp=float(stamp))
    if not _finite(state.z, state.z_rate, state.phi, state.phi_rate, state.phase,
                   state.stance_height, state.other_height, state.stamp):
        return Rejection('non_finite_state', 'the robot state is not finite')
    return state


class FootholdTracker:
    """The footholds around the last touchdown, from the node's own answers and touchdowns.

    The node knows what it told the controller to plan each foothold at (the answer
    z_exp of each estimate, :meth:`planned`) and hears each touchdown (``touchdown``
    topic: the header of the estimate it was planned from, the measured height).
    :meth:`touchdown` takes the touchdown's arrival time on the ROS clock as the time
    of the touchdown (its header stamp is the estimate's, not the touchdown's) and
    alternates the feet from ``first_foot``. Before the second touchdown the other
    foot is taken to stand like the first (the robot starts on flat, level ground).
    """

    def __init__(self, first_foot: str = 'left', keep: int = 64):
        if first_foot not in FEET:
            raise ValueError(f'first_foot must be one of {FEET}')
        self._next_foot = first_foot
        self._keep = max(int(keep), 1)
        self._plans: dict[tuple[str, int], float] = {}
        self._landed: tuple[float, str, float, float] | None = None   # time, foot, plan, z
        self._previous: tuple[float, float] | None = None              # plan, z

    def planned(self, frame: str, stamp_ns: int, z_exp: float) -> None:
        """Record the height the estimate (frame, stamp) was answered with [m]."""
        self._plans[(frame, int(stamp_ns))] = float(z_exp)
        while len(self._plans) > self._keep:
            self._plans.pop(next(iter(self._plans)))

    def touchdown(self, frame: str, stamp_ns: int, measured: float, time: float,
                  step_duration: float | None = None) -> str | None:
        """Take a touchdown at ``time`` [s, ROS clock]; return why not (None: taken).

        'unplanned': no answer of this node is known for its estimate (the controller
        planned the foothold elsewhere); 'non_finite': a non-finite height (planned or
        measured) or time. With ``step_duration`` T [s]: a touchdown more than 1.5 T
        after the last one follows a missed one (a fall, a stop); the foothold the other
        foot stands on is then unknown, and it is taken to stand like this one (as at
        the start).
        """
        plan = self._plans.pop((frame, int(stamp_ns)), None)
        if plan is None:
            return 'unplanned'
        if not _finite(plan, measured, time):
            return 'non_finite'
        if self._landed is not None:
            gap = step_duration is not None and time - self._landed[0] > 1.5 * step_duration
            self._previous = None if gap else (self._landed[2], self._landed[3])
        foot = self._next_foot
        self._landed = (float(time), foot, plan, float(measured))
        self._next_foot = FEET[1 - FEET.index(foot)]
        return None

    def footholds(self, next_plan: float | None = None, reanchor: bool = False) -> Footholds:
        """Return the Footholds for :func:`robot_state_from` (touchdown_time None: none yet).

        ``reanchor``: the controller moves its plan at each touchdown by the error it
        measured there, Δ = measured − planned, for both footholds it stands on (as the
        demo robot does, ``model/walker.py``): the landed foothold is then planned where
        it was measured and the other one Δ off its measured height.
        """
        if self._landed is None:
            return Footholds(None, self._next_foot, 0.0, 0.0, next_plan)
        time, foot, plan, measured = self._landed
        previous_plan, previous_z = self._previous or (plan, measured)
        if reanchor:
            # The other foothold's plan: where it was measured (re-anchored when it landed).
            previous_plan = previous_z + (measured - plan)
            plan = measured
        return Footholds(time, foot, plan, previous_plan, next_plan, measured, previous_z)
