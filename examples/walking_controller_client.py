"""The smallest walking controller that uses ground_height_corrector.

For each footstep it publishes its walking parameters and its state, then the
perceived height of the next foothold; it plans the step with the corrected height
the node answers, swings at the recommended apex when the node sends one (the risk
output, ``footstep_risk``: on with ``solver.swing_heights``), and reports the
touchdown. Start the node first (``ros2 launch ground_height_corrector
ground_height_corrector.launch.py``), then ``python3 walking_controller_client.py``.
"""

import argparse
import math
import sys

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

STEP_LENGTH, STEP_DURATION, SWING_HEIGHT = 0.35, 0.8, 0.03     # [m], [s], [m]


def labelled(**values):
    """Return a Float64MultiArray with one labelled dim per value (the node's format)."""
    msg = Float64MultiArray(data=[float(v) for v in values.values()])
    msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k in values]
    return msg


class WalkingControllerClient(Node):

    def __init__(self, footsteps):
        super().__init__('walking_controller_client')
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.walking = self.create_publisher(Float64MultiArray, 'walking_parameters', qos)
        self.state = self.create_publisher(Float64MultiArray, 'robot_state', qos)
        self.surface = self.create_publisher(PoseWithCovarianceStamped, 'surface_estimate', qos)
        self.touchdown = self.create_publisher(PointStamped, 'touchdown', qos)
        self.create_subscription(PoseWithCovarianceStamped, 'corrected_surface',
                                 self.on_corrected, qos)
        self.risk_sub = self.create_subscription(JointState, 'footstep_risk', self.on_risk, qos)
        self.footsteps, self.step, self.pending = footsteps, 0, None
        self.answer, self.risk = None, None  # of the pending estimate
        self.create_timer(0.5, self.tick)    # also resends an estimate that got no answer

    def tick(self):
        if self.surface.get_subscription_count() == 0 or self.step >= self.footsteps:
            return                           # the node is not there (yet), or we are done
        self.walking.publish(labelled(step_length=STEP_LENGTH, step_duration=STEP_DURATION,
                                      swing_height=SWING_HEIGHT))
        # The controller's own estimate of where it is (model/robot_state.py for the meaning).
        self.state.publish(labelled(z=0.0, z_rate=0.0, phi=0.0, phi_rate=0.0, phase=0.0))
        if self.pending is None:
            msg = PoseWithCovarianceStamped()
            msg.header.frame_id = 'odom'
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.pose.pose.position.x = (self.step + 1) * STEP_LENGTH
            msg.pose.pose.position.z = 0.02 * math.sin(self.step)     # perceived μ [m]
            msg.pose.pose.orientation.w = 1.0
            msg.pose.covariance[14] = 0.01 ** 2                        # σ² [m²]
            self.pending = msg
        self.surface.publish(self.pending)

    def answers_to_pending(self, msg):
        return self.pending is not None and msg.header.stamp == self.pending.header.stamp

    def on_risk(self, msg):
        if self.answers_to_pending(msg):
            self.risk = dict(zip(msg.name, msg.position))
            self.walk()

    def on_corrected(self, msg):
        if self.answers_to_pending(msg):     # else: an answer to someone else's estimate
            self.answer = msg
            self.walk()

    def walk(self):
        """Plan the step with the answer (and its risk, if the node sends one), touch down."""
        risk_on = self.risk_sub.get_publisher_count() > 0
        if self.answer is None or (risk_on and self.risk is None):
            return                           # the other half of the answer is still coming
        risk = self.risk or {}
        mu, z = self.pending.pose.pose.position.z, self.answer.pose.pose.position.z
        swing = risk.get('swing_height', SWING_HEIGHT)
        p_fall = risk.get('fall_probability', math.nan)
        print(f'footstep {self.step}: perceived {mu:+.4f} m -> plan {z:+.4f} m, '
              f'swing {swing:.3f} m, predicted P_fall {p_fall:.3f}', flush=True)
        touchdown = PointStamped(header=self.answer.header)   # the estimate's header
        touchdown.point.x, touchdown.point.z = self.answer.pose.pose.position.x, mu  # measured
        self.touchdown.publish(touchdown)
        self.step, self.pending, self.answer, self.risk = self.step + 1, None, None, None


def main(argv=None):
    args = rclpy.utilities.remove_ros_args(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--footsteps', type=int, default=5)
    parser.add_argument('--timeout', type=float, default=60.0, help='[s] give up after')
    options = parser.parse_args(args[1:])
    rclpy.init(args=argv)
    node = WalkingControllerClient(options.footsteps)
    end = node.get_clock().now().nanoseconds + int(options.timeout * 1e9)
    while node.step < options.footsteps and node.get_clock().now().nanoseconds < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f'answers: {node.step}/{options.footsteps}', flush=True)
    done = node.step >= options.footsteps
    node.destroy_node()
    rclpy.shutdown()
    return 0 if done else 1


if __name__ == '__main__':
    sys.exit(main())
