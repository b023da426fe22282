"""Input messages the tests send: estimates, walking parameters, sequence-coded estimates.

Sequence-coded estimates: estimate number ``seq`` carries ``seq`` in its header
stamp and in ``position.x`` and a height μ that depends on ``seq``, so every
correction can be traced back to the one estimate it answers.
"""

import math
import random

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

MU, SIGMA = 0.10, 0.01


def estimate(mu=MU, variance=SIGMA ** 2, *, stamp=(1, 0), frame='odom', x=1.25, y=-0.5,
             covariance=None):
    """Build a surface estimate with a distinctive header, pose and covariance."""
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.pose.pose.position.x = x
    msg.pose.pose.position.y = y
    msg.pose.pose.position.z = mu
    msg.pose.pose.orientation.z = 0.6
    msg.pose.pose.orientation.w = 0.8
    if covariance is None:
        covariance = [0.001 * (i + 1) for i in range(36)]
        covariance[14] = variance
    msg.pose.covariance = [float(v) for v in covariance]
    return msg


def touchdown(z, *, stamp=(1, 0), frame='odom', x=1.25):
    """Build a touchdown: measured height ``z`` of the foothold planned from estimate ``stamp``."""
    msg = PointStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.point.x = x
    msg.point.z = z
    return msg


def walking(step_length=0.35, step_duration=0.8, swing_height=0.03, double_support_ratio=None,
            *, labels=None, data=None):
    """Build a labelled Float64MultiArray of walking parameters (or from labels/data)."""
    if labels is None:
        labels = ['step_length', 'step_duration', 'swing_height']
        data = [step_length, step_duration, swing_height]
        if double_support_ratio is not None:
            labels.append('double_support_ratio')
            data.append(double_support_ratio)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    msg.data = [float(v) for v in data]
    return msg


def robot_state(state=None, *, stamp=None, labels=None, data=None):
    """Build a labelled Float64MultiArray robot state message (from a RobotState or labels)."""
    if labels is None:
        from ground_height_corrector.ros.inputs import state_fields
        pairs = state_fields(state, stamp)
        labels, data = [p[0] for p in pairs], [p[1] for p in pairs]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    msg.data = [float(v) for v in data]
    return msg


def assert_finite(msg):
    pose = msg.pose.pose
    values = [pose.position.x, pose.position.y, pose.position.z, pose.orientation.x,
              pose.orientation.y, pose.orientation.z, pose.orientation.w, *msg.pose.covariance]
    assert all(math.isfinite(v) for v in values), msg


# -- sequence-coded estimates ----------------------------------------------------------------
BASE_SEC = 1000                # header stamp of estimate 0; 1000 estimates per second of stamp
MU_BASE, MU_STEP, MU_CYCLE = 0.10, 0.05, 7


def seq_stamp(seq):
    """Header stamp (sec, nanosec) of estimate ``seq``: strictly increasing in ``seq``."""
    return BASE_SEC + seq // 1000, (seq % 1000) * 1_000_000


def stamp_seq(stamp):
    """Inverse of :func:`seq_stamp` for a builtin_interfaces/Time."""
    return (stamp.sec - BASE_SEC) * 1000 + stamp.nanosec // 1_000_000


def mu_of(seq):
    """Perceived height of estimate ``seq``: estimates next to each other differ by 5 cm.

    A correction ``z`` belongs to estimate ``seq`` if ``z - mu_of(seq)`` is a possible
    offset (|offset| is a few mm); an answer to another estimate is off by 5 cm or more.
    """
    return MU_BASE + MU_STEP * (seq % MU_CYCLE)


def coded_estimate(seq, sigma=SIGMA):
    """Build estimate number ``seq`` (stamp, x and μ coded by ``seq``)."""
    return estimate(mu_of(seq), sigma ** 2, stamp=seq_stamp(seq), frame='map', x=float(seq),
                    y=-1.0)


def walking_pool(size):
    """Walking-parameter sets the load cycles through: stable gaits near the defaults."""
    return [dict(step_length=round(0.30 + 0.005 * i, 4), step_duration=0.8, swing_height=0.03)
            for i in range(size)]


def walking_schedule(count, pool_size, seed):
    """Pick pool indices for ``count`` walking messages (reproducible from ``seed``)."""
    rng = random.Random(seed)
    return [rng.randrange(pool_size) for _ in range(count)]
