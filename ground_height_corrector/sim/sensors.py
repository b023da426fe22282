"""What the demo robot's base sensors send: nav_msgs/Odometry and sensor_msgs/Imu.

Both from ``WalkingPlant.body_motion`` (the body mass before the next step, where the
state the robot reports is): the odometry of ``BASE_FRAME`` at the body mass in the
estimates' frame (pose: position, the pitch as a rotation about +y; twist in the base
frame, as REP 105 and nav_msgs/Odometry have it: Rᵀ v and the pitch rate about y), the
IMU in ``IMU_FRAME`` (axes those of the base) with the same orientation and the gyro's
pitch rate. The covariances are left zero (known) except where a field is not measured.
The corrector's ``state_bridge`` turns exactly these into a RobotState (with
``node.subtract_compression: false``: the plant's body already sits on its contact
springs) — the demo's check of the bridge.
"""

from __future__ import annotations

import math

from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

BASE_FRAME = 'base_link'
IMU_FRAME = 'imu_link'


def _stamp(header, seconds: float) -> None:
    ns = int(round(seconds * 1e9))
    header.stamp.sec, header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def odometry_imu(motion, stamp: float, frame: str, y: float = 0.0) -> tuple[Odometry, Imu]:
    """Return the (Odometry, Imu) of a ``model.walker.BodyMotion`` at ``stamp`` [s, ROS time].

    ``frame``: the odometry's (the estimates') frame; ``y`` [m]: the lateral position
    (the planar model has none; for the record only).
    """
    c, s = math.cos(motion.pitch), math.sin(motion.pitch)
    half = 0.5 * motion.pitch
    quaternion = (0.0, math.sin(half), 0.0, math.cos(half))     # about +y by φ (x, y, z, w)
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = frame, BASE_FRAME
    _stamp(odom.header, stamp)
    pose = odom.pose.pose
    pose.position.x, pose.position.y, pose.position.z = motion.x, y, motion.z
    q = pose.orientation
    q.x, q.y, q.z, q.w = quaternion
    # The twist in the base frame: Rᵀ v, R the rotation about +y by φ.
    twist = odom.twist.twist
    twist.linear.x = c * motion.x_rate - s * motion.z_rate
    twist.linear.z = s * motion.x_rate + c * motion.z_rate
    twist.angular.y = motion.pitch_rate
    imu = Imu()
    imu.header.frame_id = IMU_FRAME
    imu.header.stamp = odom.header.stamp
    q = imu.orientation
    q.x, q.y, q.z, q.w = quaternion
    imu.angular_velocity.y = motion.pitch_rate
    imu.linear_acceleration_covariance[0] = -1.0      # not simulated: marked unknown
    return odom, imu
