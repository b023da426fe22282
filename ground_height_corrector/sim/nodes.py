"""rclpy nodes of the demo: simulated perception and the walking robot.

They talk to each other and to the corrector only over topics:

    walking_robot_sim --footstep_request (PointStamped, x = foothold x)--> terrain_perception_sim
    terrain_perception_sim --surface_estimate--> ground_height_corrector (and the robot, baseline)
    ground_height_corrector --corrected_surface--> walking_robot_sim (corrected run)
    walking_robot_sim --walking_parameters--> ground_height_corrector
    walking_robot_sim --touchdown (PointStamped, z = measured foothold height)--> corrector
    walking_robot_sim --robot_state (Float64MultiArray, labelled; publish_state)--> corrector
    walking_robot_sim --odometry (nav_msgs/Odometry), imu (sensor_msgs/Imu); publish_state-->
        corrector (read with node.robot_state_source: odometry_imu)
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ground_height_corrector.ros.events import no_event_handlers
from ground_height_corrector.ros.inputs import state_fields
from ground_height_corrector.sim.policies import FRAME, TOUCHDOWN_NOISE
from ground_height_corrector.sim.sensors import odometry_imu

RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10)
BEST_EFFORT = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST, depth=10)
FOOT_Y = 0.1      # [m] lateral offset of each foot's lane (planar model, for the message only)


def walking_message(gait) -> Float64MultiArray:
    """Pack walking parameters into a labelled Float64MultiArray (one dim per entry)."""
    msg = Float64MultiArray()
    values = {'step_length': gait.step_length, 'step_duration': gait.step_duration,
              'swing_height': gait.swing_height,
              'double_support_ratio': gait.double_support_ratio}
    for label in values:
        msg.layout.dim.append(MultiArrayDimension(label=label, size=1, stride=1))
    msg.data = [float(v) for v in values.values()]
    return msg


def state_message(state, stamp: float | None = None) -> Float64MultiArray:
    """Pack a RobotState into the labelled Float64MultiArray of the robot_state topic."""
    msg = Float64MultiArray()
    pairs = state_fields(state, stamp)
    for label, _ in pairs:
        msg.layout.dim.append(MultiArrayDimension(label=label, size=1, stride=1))
    msg.data = [value for _, value in pairs]
    return msg


class TerrainPerceptionSim(Node):
    """Answers each footstep request with a noisy height estimate and the σ it claims."""

    def __init__(self, mu, sigma, step_length, **kwargs):
        super().__init__('terrain_perception_sim', **kwargs)
        self._mu, self._sigma, self._step = mu, sigma, step_length
        self._pub = self.create_publisher(PoseWithCovarianceStamped, 'surface_estimate',
                                          RELIABLE)
        self.create_subscription(PointStamped, 'footstep_request', self._on_request, RELIABLE,
                                 event_callbacks=no_event_handlers())
        self.published = 0

    def _on_request(self, request: PointStamped) -> None:
        foothold = int(round(request.point.x / self._step))
        if not 0 <= foothold + 1 < self._mu.size:
            self.get_logger().warning(f'no terrain under x = {request.point.x:.3f} m')
            return
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = request.header.stamp
        msg.header.frame_id = FRAME
        msg.pose.pose.position.x = request.point.x
        msg.pose.pose.position.y = FOOT_Y if foothold % 2 else -FOOT_Y
        msg.pose.pose.position.z = float(self._mu[foothold + 1])
        msg.pose.pose.orientation.w = 1.0
        cov = [0.0] * 36
        cov[0] = cov[7] = 1e-6                       # x, y well known
        cov[14] = float(self._sigma[foothold + 1]) ** 2
        cov[21] = cov[28] = cov[35] = 1e-4
        msg.pose.covariance = cov
        self._pub.publish(msg)
        self.published += 1


class WalkingRobotSim(Node):
    """The plant: requests the next foothold, plans it at the height it receives, walks.

    ``mode`` 'baseline' plans with the perceived μ (``surface_estimate``),
    'corrected' with the corrector's ``corrected_surface``. With ``touchdown_rng``
    (a numpy Generator) every step that did not fall ends with a ``touchdown``: the
    plant's real height of the foothold + N(0, ``TOUCHDOWN_NOISE``), with the header
    (frame, stamp) of the estimate it was planned from. With ``swing`` (corrected
    mode, the corrector's ``solver.swing_heights`` on) the robot also waits for the
    ``footstep_risk`` message with the same stamp and swings onto the foothold at its
    ``swing_height``. With ``publish_state`` (and a plant that reports one,
    ``robot_state()``) the robot publishes its state before every footstep request,
    stamped with its clock, and what its base sensors read then (``odometry``, ``imu``:
    ``sim/sensors.py``, for a plant with a ``body_motion``). The plant walks a step at
    once; with ``double_support`` [s] the robot waits that long after each touchdown
    before it sends its sensors and the next request, so that the time since the
    touchdown on the ROS clock is the double support the step really had (what the
    corrector's step timer takes the phase from, ``node.robot_state_source:
    odometry_imu``); 0: at once.
    """

    def __init__(self, plant, steps, mode, on_step=None, retry_after=1.0,
                 touchdown_rng: np.random.Generator | None = None, swing: bool = False,
                 publish_state=False, double_support: float = 0.0,
                 **kwargs):
        super().__init__('walking_robot_sim', **kwargs)
        if mode not in ('baseline', 'corrected'):
            raise ValueError(mode)
        self.plant = plant
        self.steps = steps
        self.mode = mode
        self.on_step = on_step
        self.retry_after = retry_after
        self.done = threading.Event()
        self.retries = 0
        self.heights = {}            # foothold -> height planned with
        self._lock = threading.Lock()
        self._request_pub = self.create_publisher(PointStamped, 'footstep_request', RELIABLE)
        self._walking_pub = self.create_publisher(Float64MultiArray, 'walking_parameters',
                                                  RELIABLE)
        self._touchdown_rng = touchdown_rng
        self._touchdown_pub = self.create_publisher(PointStamped, 'touchdown', RELIABLE)
        self.touchdowns = 0
        self._state_pub = None
        if publish_state and hasattr(plant, 'robot_state'):
            self._state_pub = self.create_publisher(Float64MultiArray, 'robot_state', RELIABLE)
        self.states_published = 0
        self._sensor_pubs = None
        if publish_state and hasattr(plant, 'body_motion'):
            from nav_msgs.msg import Odometry
            from sensor_msgs.msg import Imu
            self._sensor_pubs = (self.create_publisher(Odometry, 'odometry', RELIABLE),
                                 self.create_publisher(Imu, 'imu', RELIABLE))
        self.double_support = float(double_support)
        self._delayed = None
        topic = 'surface_estimate' if mode == 'baseline' else 'corrected_surface'
        # No QoS event handlers: they stall a multi-threaded executor (ros/events.py).
        self.create_subscription(PoseWithCovarianceStamped, topic, self._on_height, RELIABLE,
                                 event_callbacks=no_event_handlers())
        self.swing = swing and mode == 'corrected'
        self._answers = {}           # stamp -> (corrected height message, swing height)
        if self.swing:
            from sensor_msgs.msg import JointState
            self.create_subscription(JointState, 'footstep_risk', self._on_risk, RELIABLE,
                                     event_callbacks=no_event_handlers())
        self._requested_at = 0.0
        self._pending = None
        self.ignored = 0
        self.create_timer(0.05, self._watchdog)
        self._start = self.create_timer(0.2, self._first_request)

    def _first_request(self) -> None:
        self._start.cancel()
        self._request()

    def _request(self) -> None:
        self._walking_pub.publish(walking_message(self.plant.gait))
        state = self.plant.robot_state() if self._state_pub is not None else None
        if state is not None:   # None: not measured (the MuJoCo robot's restart after a fall)
            self._state_pub.publish(state_message(
                state, 1e-9 * self.get_clock().now().nanoseconds))
            self.states_published += 1
        if self._sensor_pubs is not None:
            foot_y = FOOT_Y if self.plant.step % 2 else -FOOT_Y
            odom, imu = odometry_imu(self.plant.body_motion(),
                                     1e-9 * self.get_clock().now().nanoseconds, FRAME,
                                     y=0.5 * foot_y)
            self._sensor_pubs[0].publish(odom)
            self._sensor_pubs[1].publish(imu)
        msg = PointStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = FRAME
        msg.point.x = self.plant.foothold_x(self.plant.next_foothold)
        self._requested_at = time.monotonic()
        self._pending = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self._request_pub.publish(msg)

    def _watchdog(self) -> None:
        if self.done.is_set() or self._requested_at == 0.0:
            return
        if time.monotonic() - self._requested_at > self.retry_after:
            self.retries += 1
            self._request()

    def _on_risk(self, msg) -> None:
        with self._lock:
            stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if self.done.is_set() or stamp != self._pending:
                return
            values = dict(zip(msg.name, msg.position))
            height_msg, _ = self._answers.get(stamp, (None, None))
            self._answers[stamp] = (height_msg, float(values.get('swing_height', math.nan)))
            if height_msg is not None:
                self._walk(height_msg, self._answers.pop(stamp)[1])

    def _on_height(self, msg: PoseWithCovarianceStamped) -> None:
        with self._lock:
            if self.done.is_set():
                return
            foothold = self.plant.next_foothold
            # Perception and the corrector copy the request's header: the stamp says which
            # request this answers (an old one, or someone else's traffic on the domain).
            stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if stamp != self._pending or abs(
                    msg.pose.pose.position.x - self.plant.foothold_x(foothold)) > 1e-6:
                self.ignored += 1
                return
            if not self.swing:
                self._walk(msg, None)
                return
            _, swing = self._answers.get(stamp, (None, None))
            self._answers[stamp] = (msg, swing)
            if swing is not None:
                self._walk(msg, self._answers.pop(stamp)[1])

    def _walk(self, msg: PoseWithCovarianceStamped, swing_height) -> None:
        """Walk the pending foothold (lock held): planned at msg's z, with this swing."""
        foothold = self.plant.next_foothold
        self._answers.clear()
        z = msg.pose.pose.position.z
        if not math.isfinite(z):
            self.get_logger().error('received a non-finite height; planning with 0')
            z = 0.0
        self.heights[foothold] = z
        if swing_height is not None and math.isfinite(swing_height):
            record = self.plant.walk(z, swing_height)
        else:
            record = self.plant.walk(z)
        if self._touchdown_rng is not None and not record.fell:
            self._touchdown(msg.header, record)
        if self.on_step is not None:
            self.on_step(record)
        if self.plant.step >= self.steps:
            self.done.set()
            return
        if self.double_support > 0.0 and self._touchdown_rng is not None and not record.fell:
            self._requested_at = 0.0        # the watchdog waits too
            self._delayed = self.create_timer(self.double_support, self._after_double_support)
            return
        self._request()

    def _after_double_support(self) -> None:
        with self._lock:
            if self._delayed is not None:
                self.destroy_timer(self._delayed)
                self._delayed = None
            if not self.done.is_set():
                self._request()

    def _touchdown(self, header, record) -> None:
        touchdown = PointStamped()
        touchdown.header = header
        touchdown.point.x = self.plant.foothold_x(record.foothold)
        touchdown.point.z = float(record.real
                                  + TOUCHDOWN_NOISE * self._touchdown_rng.standard_normal())
        self._touchdown_pub.publish(touchdown)
        self.touchdowns += 1
