"""The node's outputs: every answer leaves through :class:`Outputs`.

``corrected_surface`` carries the input's header, x/y, orientation and covariance
with ``position.z`` = z_exp,opt. A further per-estimate output (a second topic)
gets its publisher here (a lifecycle publisher, ``create_lifecycle_publisher``, so
that it is silent while the node is inactive) and is sent from :meth:`Outputs.emit`,
next to the first.

``footstep_risk`` (``node.risk_topic``, only when ``solver.swing_heights`` is on): one
``sensor_msgs/JointState`` per answered estimate, with the estimate's header (stamp
and frame pair it with the ``corrected_surface`` answer) and the name/position pairs
``RISK_NAMES``: the recommended swing height [m] (the nominal walking.swing_height
when none was chosen), the predicted fall probability and expected cost J (without
the swing price) at (z_exp, swing_height) and at (μ, nominal swing height); NaN where
the model gave no prediction (σ below solver.min_sigma, a fallback to μ or the last
offset). velocity and effort stay empty.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OUTPUT_QOS_DEPTH = 10
RISK_NAMES = ('swing_height', 'fall_probability', 'fall_probability_at_mu_nominal',
              'expected_cost', 'expected_cost_at_mu_nominal')


def output_qos() -> QoSProfile:
    """Reliable, volatile, keep last 10."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=OUTPUT_QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def corrected_surface(estimate: PoseWithCovarianceStamped, z_exp: float
                      ) -> PoseWithCovarianceStamped:
    """Copy the estimate with ``position.z`` = ``z_exp`` (header, x/y, orientation, covariance)."""
    out = PoseWithCovarianceStamped()
    out.header = estimate.header
    out.pose.pose.position.x = estimate.pose.pose.position.x
    out.pose.pose.position.y = estimate.pose.pose.position.y
    out.pose.pose.position.z = float(z_exp)
    out.pose.pose.orientation = estimate.pose.pose.orientation
    out.pose.covariance = estimate.pose.covariance
    return out


def footstep_risk(estimate: PoseWithCovarianceStamped, answer, nominal_swing_height: float):
    """Build the ``footstep_risk`` message of one answer (see the module docstring)."""
    from sensor_msgs.msg import JointState
    risk = answer.risk if answer.risk is not None else (math.nan,) * 4
    expected_cost, expected_cost_at_mu, fall_probability, fall_probability_at_mu = risk
    swing = answer.swing_height
    out = JointState()
    out.header = estimate.header
    out.name = list(RISK_NAMES)
    out.position = [float(swing if math.isfinite(swing) else nominal_swing_height),
                    float(fall_probability), float(fall_probability_at_mu),
                    float(expected_cost), float(expected_cost_at_mu)]
    return out


class Outputs:
    """The publishers of the answers; ``emit`` is the dispatcher's emit callback."""

    def __init__(self, node, topic: str, report_error, risk_topic: str | None = None):
        self._node = node
        self._report_error = report_error      # (key, message), rate-limited
        # Lifecycle publishers: silent while the node is inactive.
        self.corrected = node.create_lifecycle_publisher(PoseWithCovarianceStamped, topic,
                                                         output_qos())
        self.risk = None
        if risk_topic is not None:
            from sensor_msgs.msg import JointState
            self.risk = node.create_lifecycle_publisher(JointState, risk_topic, output_qos())

    def emit(self, request, answer) -> bool:
        """Publish the answer of ``request``; False if it could not be sent (or inactive)."""
        if not self.corrected.is_activated:
            return False
        try:
            self.corrected.publish(corrected_surface(request.payload, answer.z_exp))
        except Exception as exc:  # noqa: BLE001 - e.g. the context is shutting down
            if self._node.context.ok():
                self._report_error('publish', f'publishing the corrected surface failed: {exc}')
            return False
        if self.risk is not None:
            try:
                self.risk.publish(footstep_risk(request.payload, answer,
                                                float(request.walking.swing_height)))
            except Exception as exc:  # noqa: BLE001 - as above
                if self._node.context.ok():
                    self._report_error('publish', f'publishing the footstep risk failed: {exc}')
        return True
