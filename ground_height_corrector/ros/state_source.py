"""The robot state from odometry and IMU (``node.robot_state_source: odometry_imu``).

For a robot that publishes no labelled ``robot_state`` but ``nav_msgs/Odometry``
(``node.odometry_topic``) and ``sensor_msgs/Imu`` (``node.imu_topic``). The newest
message of each is kept (replaced whole, nothing computed in their callbacks); each
estimate's state is built from them when the estimate arrives
(``state_bridge.robot_state_from``: the derivation of every field is there), with

* the step timing from the current walking parameters (``walking.*``, updated by the
  ``walking_parameters`` topic) and the last touchdown the node received (its arrival
  on the node's ROS clock is taken as the touchdown time);
* the footholds' plans from the node's own answers (``FootholdTracker``: the z_exp each
  estimate was answered with, keyed by its header like the touchdown that names it) and
  their measured heights from the touchdowns; with ``node.reanchor_plan`` moved as a
  controller that re-anchors its plan at each touchdown moves them;
* the checks of ``BridgeConfig`` from ``node.*``: the odometry's frame must be
  ``node.odometry_frame`` (empty: the estimate's frame, in which the plans are),
  ``node.base_frame`` and ``node.imu_frame`` if set, both messages younger than
  ``node.robot_state_max_age``, the gyro below ``node.gyro_limit``, unit quaternions,
  finite values.

A message the bridge refuses gives no state (the estimate gets the periodic answer, as
for a stale ``robot_state``): counted as ``rejected.state_bridge.<reason>``
(``state_bridge.REASONS``) and warned, rate-limited; before the first touchdown (the
phase is unknown) and before both messages arrived it is counted only
(``state_bridge.waiting.no_touchdown``, ``…no_messages``), like a robot that never
published a state. A touchdown whose estimate this node did not answer is
counted (``state_bridge.touchdown_unplanned``) and does not move the step timer.
"""

from __future__ import annotations

import dataclasses
import threading

from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import Imu

from ground_height_corrector.checks import Rejection
from ground_height_corrector.model.params import STATE_PREDICTIONS
from ground_height_corrector.model.pattern import Gait
from ground_height_corrector.ros import state_bridge as sb
from ground_height_corrector.ros.events import no_event_handlers
from ground_height_corrector.ros.inputs import stamp_ns

# Reasons counted without a warning: the robot has not started walking (or sending) yet.
QUIET = ('no_touchdown', 'no_messages')
COUNTERS = (('state_bridge.states', 'state_bridge.odometry_messages', 'state_bridge.imu_messages',
             'state_bridge.touchdown_unplanned', 'state_bridge.touchdown_non_finite')
            + tuple(f'state_bridge.waiting.{reason}' for reason in QUIET)
            + tuple(f'rejected.state_bridge.{reason}' for reason in sb.REASONS
                    if reason not in QUIET))


def bridge_config(node) -> sb.BridgeConfig:
    """Return the bridge's checks and geometry from ``node.*`` (an empty frame kept)."""
    return sb.BridgeConfig(odometry_frame=node.odometry_frame, base_frame=node.base_frame,
                           imu_frame=node.imu_frame, max_age=node.robot_state_max_age,
                           gyro_limit=node.gyro_limit, body_offset=node.body_offset,
                           contact_compression=None if node.subtract_compression else 0.0)


class OdometryImuSource:
    """Odometry + Imu + touchdowns -> the RobotState of each estimate (see the module doc)."""

    def __init__(self, node, stats, log):
        self._node = node
        self.stats = stats
        self.log = log
        self._lock = threading.Lock()      # the tracker: answers come from the worker too
        self.tracker = sb.FootholdTracker()
        self.odometry: Odometry | None = None
        self.imu: Imu | None = None

    @classmethod
    def create(cls, node, config, stats, log) -> 'OdometryImuSource | None':
        """Return the source for ``config`` (None: the labelled topic, or no state read)."""
        if (config.node.robot_state_source != 'odometry_imu'
                or config.node.prediction not in STATE_PREDICTIONS):
            return None
        return cls(node, stats, log)

    def subscribe(self, config, qos) -> None:
        """Subscribe the odometry and IMU topics (callbacks only keep the newest message)."""
        for kind, topic, callback in ((Odometry, config.node.odometry_topic, self._on_odometry),
                                      (Imu, config.node.imu_topic, self._on_imu)):
            self._node.create_subscription(kind, topic, callback, qos,
                                           callback_group=MutuallyExclusiveCallbackGroup(),
                                           event_callbacks=no_event_handlers())

    def _on_odometry(self, msg: Odometry) -> None:
        self.stats.add('state_bridge.odometry_messages')
        self.odometry = msg

    def _on_imu(self, msg: Imu) -> None:
        self.stats.add('state_bridge.imu_messages')
        self.imu = msg

    def _ros_now(self) -> float:
        return 1e-9 * self._node.get_clock().now().nanoseconds

    # -- the footholds ------------------------------------------------------------------------
    def answered(self, request, answer) -> None:
        """Remember the height an estimate was answered with (an ``Outputs`` listener)."""
        header = request.payload.header
        with self._lock:
            self.tracker.planned(header.frame_id, stamp_ns(header.stamp), answer.z_exp)

    def touchdown(self, touchdown, step_duration: float) -> None:
        """Restart the step timer at a checked ``inputs.Touchdown`` (T: ``step_duration``)."""
        with self._lock:
            why = self.tracker.touchdown(touchdown.frame, touchdown.stamp_ns, touchdown.z,
                                         self._ros_now(), step_duration)
        if why is not None:
            self.stats.add(f'state_bridge.touchdown_{why}')

    # -- the state of one estimate ------------------------------------------------------------
    def state(self, frame: str, arrival: float, config):
        """Return the RobotState for an estimate in ``frame`` arriving at ``arrival`` (or None)."""
        odometry, imu = self.odometry, self.imu
        if odometry is None or imu is None:
            return self._rejected(Rejection('no_messages', 'no odometry or no IMU received yet'))
        checks = bridge_config(config.node)
        if not checks.odometry_frame:
            checks = dataclasses.replace(checks, odometry_frame=frame)
        with self._lock:
            footholds = self.tracker.footholds(reanchor=config.node.reanchor_plan)
        result = sb.robot_state_from(odometry, imu, Gait.from_config(config), footholds,
                                     self._ros_now(), checks, arrival=arrival,
                                     model_config=config)
        if isinstance(result, Rejection):
            return self._rejected(result)
        self.stats.add('state_bridge.states')
        return result

    def _rejected(self, rejection: Rejection) -> None:
        if rejection.reason in QUIET:       # not walking (or sending) yet: no warning
            self.stats.add(f'state_bridge.waiting.{rejection.reason}')
        else:
            self.stats.add(f'rejected.state_bridge.{rejection.reason}')
            self.log.warn(f'state_bridge.{rejection.reason}',
                          f'{rejection.message}; no robot state from odometry and IMU, '
                          'answering from the periodic gait')
        return None
