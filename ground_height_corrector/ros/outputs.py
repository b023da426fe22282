"""The node's outputs: every answer leaves through :class:`Outputs`.

``corrected_surface`` carries the input's header, x/y, orientation and covariance
with ``position.z`` = z_exp,opt. A further per-estimate output (a second topic)
gets its publisher here (a lifecycle publisher, ``create_lifecycle_publisher``, so
that it is silent while the node is inactive) and is sent from :meth:`Outputs.emit`,
next to the first.
"""

from __future__ import annotations

from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OUTPUT_QOS_DEPTH = 10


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


class Outputs:
    """The publishers of the answers; ``emit`` is the dispatcher's emit callback."""

    def __init__(self, node, topic: str, report_error):
        self._node = node
        self._report_error = report_error      # (key, message), rate-limited
        # Lifecycle publishers: silent while the node is inactive.
        self.corrected = node.create_lifecycle_publisher(PoseWithCovarianceStamped, topic,
                                                         output_qos())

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
        return True
