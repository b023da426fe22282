"""The node's inputs: checks of each message, and what is counted and warned about them.

Each problem has a reason key and a clear message; the reason keys are the names
of the ``rejected.*`` and ``passthrough.*`` counters in the node's diagnostics. The
value checks are the ones the command line applies too (``checks``). No rclpy: a
message is read by its fields, the node hands accepted inputs on to its parts.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

from ground_height_corrector import checks
from ground_height_corrector.checks import Rejection
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.model.robot_state import FEET, REASONS as STATE_REASONS, RobotState

# An estimate that is dropped: nothing is published for it.
REJECT_REASONS = (
    'empty_frame_id', 'invalid_stamp', 'stamp_backwards', 'non_finite_height', 'non_finite_pose',
    'non_finite_variance', 'non_finite_covariance', 'unknown_covariance', 'negative_variance',
    'variance_too_large',
)
# An estimate answered with μ unchanged (no simulation).
PASSTHROUGH_REASONS = ('zero_variance', 'covariance_all_zero', 'unknown_covariance')
# A walking_parameters message that is ignored (the previous walking parameters stay).
WALKING_REASONS = (
    'walking_wrong_size', 'walking_missing_label', 'walking_unknown_label',
    'walking_duplicate_label', 'walking_out_of_range',
)
REQUIRED_WALKING = ('step_length', 'step_duration', 'swing_height')
# A robot_state message that is ignored (the previous state stays).
ROBOT_STATE_REASONS = (
    'robot_state_wrong_size', 'robot_state_missing_label', 'robot_state_unknown_label',
    'robot_state_duplicate_label', 'robot_state_stance_foot',
)
# The labels of the robot_state topic (std_msgs/Float64MultiArray, one dim per value).
REQUIRED_STATE = ('z', 'z_rate', 'phi', 'phi_rate', 'phase')
OPTIONAL_STATE = ('stance_foot', 'stance_height', 'other_height', 'stance_plan', 'other_plan',
                  'stamp')
STATE_LABELS = REQUIRED_STATE + OPTIONAL_STATE

Z_Z = 14          # index of the z–z variance in the row-major 6×6 pose covariance


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A usable estimate: μ, σ and, if μ is to be passed through, why."""

    mu: float
    sigma: float
    stamp_ns: int
    passthrough: str | None = None       # a PASSTHROUGH_REASONS key, or None: solve
    clock_reset: bool = False            # accepted although stamped before the last one


def stamp_ns(stamp) -> int:
    """Convert a builtin_interfaces/Time to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def check_estimate(msg, *, max_variance: float, unknown_covariance: str,
                   last_stamp_ns: int | None, backwards_before: int = 0,
                   stamp_reset_after: int = 0) -> Estimate | Rejection:
    """Validate a PoseWithCovarianceStamped surface estimate.

    An estimate stamped before the last accepted one is rejected, unless it is the
    ``stamp_reset_after``-th such estimate in a row (``backwards_before`` counts the
    ones already rejected): then the publisher's clock has been reset (a restarted
    sensor, a replayed log, or one stamp far in the future that would otherwise
    block every later estimate), and it is accepted with ``clock_reset`` set.
    """
    frame = msg.header.frame_id
    if not frame:
        return Rejection('empty_frame_id', 'surface estimate with an empty header.frame_id')
    if msg.header.stamp.nanosec >= 1_000_000_000:
        return Rejection('invalid_stamp',
                         f'surface estimate header.stamp.nanosec = {msg.header.stamp.nanosec} '
                         'is not below 10^9')
    stamp = stamp_ns(msg.header.stamp)
    clock_reset = last_stamp_ns is not None and stamp < last_stamp_ns
    if clock_reset and not (stamp_reset_after and backwards_before + 1 >= stamp_reset_after):
        return Rejection('stamp_backwards',
                         f'surface estimate stamped {stamp * 1e-9:.9f} s, before the previous '
                         f'one ({last_stamp_ns * 1e-9:.9f} s)')
    pose = msg.pose.pose
    mu = pose.position.z
    problem = checks.height(mu)
    if problem is not None:
        return problem
    others = (pose.position.x, pose.position.y, pose.orientation.x, pose.orientation.y,
              pose.orientation.z, pose.orientation.w)
    if not all(math.isfinite(v) for v in others):
        return Rejection('non_finite_pose',
                         'surface estimate has a non-finite position.x/y or orientation')
    cov = [float(v) for v in msg.pose.covariance]
    variance = cov[Z_Z]
    problem = checks.finite_variance(variance)
    if problem is not None:
        return problem
    if not all(math.isfinite(v) for v in cov):
        return Rejection('non_finite_covariance',
                         'surface estimate covariance has non-finite entries')
    if cov[0] == -1.0:
        if unknown_covariance == 'passthrough':
            return Estimate(mu, 0.0, stamp, 'unknown_covariance', clock_reset)
        return Rejection('unknown_covariance',
                         'surface estimate covariance unknown (covariance[0] == -1); '
                         'set node.unknown_covariance to "passthrough" to forward μ unchanged')
    if not any(cov):
        return Estimate(mu, 0.0, stamp, 'covariance_all_zero', clock_reset)
    problem = checks.variance(variance, max_variance)
    if problem is not None:
        return problem
    if variance == 0.0:
        return Estimate(mu, 0.0, stamp, 'zero_variance', clock_reset)
    return Estimate(mu, math.sqrt(variance), stamp, None, clock_reset)


@dataclasses.dataclass(frozen=True)
class Touchdown:
    """A touchdown message that can be paired: the estimate's frame and stamp, measured z."""

    frame: str
    stamp_ns: int
    z: float            # may be non-finite: the sensor model counts that as its reason


def check_touchdown(msg) -> Touchdown | Rejection:
    """Check a PointStamped touchdown: ``point.z`` measured, header = its estimate's.

    Only the header is checked here (reasons ``empty_frame_id``, ``invalid_stamp``);
    the height is judged by the sensor model against its estimate (non-finite,
    absurd, unpaired, duplicate, late).
    """
    frame = msg.header.frame_id
    if not frame:
        return Rejection('empty_frame_id', 'touchdown with an empty header.frame_id')
    if msg.header.stamp.nanosec >= 1_000_000_000:
        return Rejection('invalid_stamp', f'touchdown header.stamp.nanosec = '
                         f'{msg.header.stamp.nanosec} is not below 10^9')
    return Touchdown(frame, stamp_ns(msg.header.stamp), float(msg.point.z))


def _labelled(msg, topic: str, prefix: str, known) -> list[tuple[str, float]] | Rejection:
    """(label, value) pairs of a labelled Float64MultiArray, or why it cannot be read.

    One ``layout.dim`` per value (size 1, data_offset 0), label = name, in the
    order of ``data``; every label one of ``known`` and none repeated. Reasons are
    ``<prefix>_wrong_size``, ``_unknown_label`` and ``_duplicate_label``.
    """
    dims = list(msg.layout.dim)
    data = [float(v) for v in msg.data]
    if len(dims) != len(data):
        return Rejection(f'{prefix}_wrong_size',
                         f'{topic}: {len(dims)} labels (layout.dim) but '
                         f'{len(data)} values (data); expected one dim per value')
    if msg.layout.data_offset != 0 or any(d.size > 1 for d in dims):
        return Rejection(f'{prefix}_wrong_size',
                         f'{topic}: expected data_offset 0 and one dim of size 1 '
                         'per value')
    labels = [d.label for d in dims]
    unknown = [label for label in labels if label not in known]
    if unknown:
        return Rejection(f'{prefix}_unknown_label',
                         f'{topic}: unknown label(s) {unknown}; expected {list(known)}')
    if len(set(labels)) != len(labels):
        return Rejection(f'{prefix}_duplicate_label',
                         f'{topic}: repeated label(s) in {labels}')
    return list(zip(labels, data))


def parse_robot_state(msg, arrival: float, ros_now: float) -> RobotState | Rejection:
    """Read a robot state from a labelled Float64MultiArray (the ``robot_state`` topic).

    Labels (``model/robot_state.py`` for the meaning): ``z`` [m], ``z_rate`` [m/s],
    ``phi`` [rad], ``phi_rate`` [rad/s], ``phase`` [s] required; ``stance_foot``
    (0 = left, 1 = right; default left), ``stance_height``, ``other_height`` [m]
    (default 0), ``stance_plan``, ``other_plan`` [m] (both or neither) and ``stamp``
    [s] (the time the state was measured, on the node's ROS clock) optional. The
    returned state's ``stamp`` is on the steady clock of ``arrival``: the measuring
    time (``arrival − (ros_now − stamp)``), else the arrival. Values are not judged
    here (non-finite, tilt, phase, age): ``robot_state.validate`` does that when an
    estimate uses the state.
    """
    pairs = _labelled(msg, 'robot_state', 'robot_state', STATE_LABELS)
    if isinstance(pairs, Rejection):
        return pairs
    values = dict(pairs)
    missing = [name for name in REQUIRED_STATE if name not in values]
    if missing:
        return Rejection('robot_state_missing_label', f'robot_state: missing label(s) {missing}')
    foot = values.pop('stance_foot', 0.0)
    if foot not in (0.0, 1.0):
        return Rejection('robot_state_stance_foot',
                         f'robot_state: stance_foot = {foot} (expected 0 = left or 1 = right)')
    stamp = values.pop('stamp', None)
    measured = float(arrival) if stamp is None else float(arrival) - (float(ros_now) - stamp)
    return RobotState(stance_foot=FEET[int(foot)], stamp=measured, **values)


def state_fields(state: RobotState, stamp: float | None = None) -> list[tuple[str, float]]:
    """(label, value) pairs of the robot_state message for ``state`` (the inverse of parsing).

    ``stamp`` [s, the receiver's ROS clock] is sent if given; the plans only if the
    state has them.
    """
    pairs = [(name, float(getattr(state, name))) for name in REQUIRED_STATE]
    pairs.append(('stance_foot', float(FEET.index(state.stance_foot))))
    pairs += [('stance_height', float(state.stance_height)),
              ('other_height', float(state.other_height))]
    if state.stance_plan is not None and state.other_plan is not None:
        pairs += [('stance_plan', float(state.stance_plan)),
                  ('other_plan', float(state.other_plan))]
    if stamp is not None:
        pairs.append(('stamp', float(stamp)))
    return pairs


def parse_walking(msg, current: dict) -> dict | Rejection:
    """Read walking parameters from a labelled Float64MultiArray, merged over ``current``.

    One ``layout.dim`` per value, label = name, in the same order as ``data``.
    ``step_length``, ``step_duration`` and ``swing_height`` are required;
    ``double_support_ratio`` keeps its current value when absent. Ranges are not
    checked here: the result goes through the parameter validation.
    """
    pairs = _labelled(msg, 'walking_parameters', 'walking', WALKING_FIELDS)
    if isinstance(pairs, Rejection):
        return pairs
    labels = [label for label, _ in pairs]
    missing = [name for name in REQUIRED_WALKING if name not in labels]
    if missing:
        return Rejection('walking_missing_label',
                         f'walking_parameters: missing label(s) {missing}')
    values = dict(current)
    values.update(pairs)
    return values


PASSTHROUGH_WARNINGS = {
    'zero_variance': 'surface estimate with zero variance: publishing μ unchanged',
    'covariance_all_zero': 'surface estimate covariance is all zeros (not filled in?): '
                           'publishing μ unchanged',
    'unknown_covariance': 'surface estimate covariance unknown (covariance[0] == -1): '
                          'publishing μ unchanged (node.unknown_covariance = passthrough)',
}
# Counters the inputs own, listed in the diagnostics from the start.
COUNTERS = tuple([f'rejected.{r}' for r in REJECT_REASONS + WALKING_REASONS
                  + ROBOT_STATE_REASONS + ('parameter_update',)]
                 + [f'passthrough.{r}' for r in PASSTHROUGH_REASONS]
                 + ['robot_states'] + [f'state_fallback.{r}' for r in STATE_REASONS])


def deadline_s(config) -> float:
    """Time an estimate has for its answer: ``step_duration`` × ``deadline_fraction``."""
    return config.walking.step_duration * config.node.deadline_fraction


class Inputs:
    """The input topics: checks, stamp order, counts and warnings; accepted inputs go on.

    ``submit(msg, mu, sigma, walking, arrival, deadline, passthrough)`` takes an
    accepted estimate (the dispatcher's ``submit``); ``set_walking(updates)`` applies
    ``[('walking.<name>', value), ...]`` through the parameter validation and returns
    ``(successful, reason)``. ``stats.add`` and the ``log`` warner get what is
    counted and warned. ``feedback`` (a ``runtime.feedback.SensorFeedback``) records
    every accepted estimate with a σ, gives the p it is planned with, and pairs the
    touchdowns.
    """

    def __init__(self, stats, log, submit: Callable[..., object],
                 set_walking: Callable[[list], tuple[bool, str]], feedback=None,
                 state_source=None):
        self.stats = stats
        self.log = log
        self._submit = submit
        self._set_walking = set_walking
        self.feedback = feedback
        self.last_stamp_ns: int | None = None
        self.backwards_run = 0            # stamp_backwards rejections in a row
        self.walking_received = False     # False: estimates use the configured walking
        self.robot_state: RobotState | None = None    # the newest readable robot_state
        # node.robot_state_source odometry_imu: builds each estimate's state instead
        # (ros/state_source.py) and hears the touchdowns.
        self.state_source = state_source

    def reject(self, rejection: Rejection, consequence: str) -> None:
        """Count a rejected input by its reason and warn (rate-limited)."""
        self.stats.add(f'rejected.{rejection.reason}')
        self.log.warn(rejection.reason, f'{rejection.message}; {consequence}')

    def estimate(self, msg, arrival: float, config) -> None:
        """Check a surface estimate; submit it if accepted."""
        self.stats.add('estimates')
        node = config.node
        checked = check_estimate(
            msg, max_variance=node.max_variance, unknown_covariance=node.unknown_covariance,
            last_stamp_ns=self.last_stamp_ns, backwards_before=self.backwards_run,
            stamp_reset_after=node.stamp_reset_after)
        if isinstance(checked, Rejection):
            if checked.reason == 'stamp_backwards':
                self.backwards_run += 1
            self.reject(checked, 'nothing published for it')
            return
        if checked.clock_reset:
            self.stats.add('stamp_resets')
            self.log.warn('stamp_reset',
                          f'{self.backwards_run + 1} surface estimates in a row stamped before '
                          f'{self.last_stamp_ns * 1e-9:.9f} s: taking it as a reset of the '
                          f'publisher clock, stamps are now checked from '
                          f'{checked.stamp_ns * 1e-9:.9f} s')
        self.backwards_run = 0
        self.last_stamp_ns = checked.stamp_ns
        walking = config.walking
        if not self.walking_received:
            self.stats.add('default_walking')
            self.log.warn('default_walking',
                          'no walking parameters received yet: using the configured ones '
                          f'(step_length {walking.step_length} m, step_duration '
                          f'{walking.step_duration} s, swing_height {walking.swing_height} m)')
        if checked.passthrough is not None:
            self.stats.add(f'passthrough.{checked.passthrough}')
            self.log.warn(f'passthrough.{checked.passthrough}',
                          PASSTHROUGH_WARNINGS[checked.passthrough])
        correction = None
        if checked.passthrough is None and self.feedback is not None:
            correction = self.feedback.correct(msg.header.frame_id, checked.stamp_ns,
                                               checked.mu, checked.sigma)
        robot_state = self.robot_state
        if self.state_source is not None and checked.passthrough is None:
            robot_state = self.state_source.state(msg.header.frame_id, arrival, config)
        self._submit(msg, checked.mu, checked.sigma, walking, arrival,
                     arrival + deadline_s(config), checked.passthrough is not None,
                     correction, robot_state=robot_state)

    def robot_state_message(self, msg, arrival: float, ros_now: float) -> None:
        """Keep a readable robot_state message as the newest state (judged when used)."""
        self.stats.add('robot_states')
        parsed = parse_robot_state(msg, arrival, ros_now)
        if isinstance(parsed, Rejection):
            self.reject(parsed, 'message ignored, the previous robot state stays')
            return
        self.robot_state = parsed

    def touchdown(self, msg, step_duration: float | None = None) -> None:
        """Check a touchdown and hand it to the sensor model (which counts and warns)."""
        checked = check_touchdown(msg)
        if isinstance(checked, Rejection):
            self.feedback.rejected(checked.reason, checked.message)
            return
        self.feedback.touchdown(checked.frame, checked.stamp_ns, checked.z)
        if self.state_source is not None:
            self.state_source.touchdown(checked, step_duration)

    def walking(self, msg, config) -> None:
        """Apply a walking_parameters message through the parameter validation."""
        try:
            current = {f: getattr(config.walking, f) for f in WALKING_FIELDS}
            parsed = parse_walking(msg, current)
            if isinstance(parsed, Rejection):
                self.reject(parsed, 'message ignored, walking parameters unchanged')
                return
            changed = [(f'walking.{name}', value) for name, value in parsed.items()
                       if not value == current[name]]
            if not changed:
                self.walking_received = True
                return
            successful, reason = self._set_walking(changed)
            if not successful:
                self.reject(Rejection('walking_out_of_range',
                                      f'walking_parameters rejected: {reason}'),
                            'walking parameters unchanged')
        finally:
            self.stats.add('walking_messages')       # handled (applied or rejected)
