"""The node's outputs: every answer leaves through :class:`Outputs`.

``corrected_surface`` carries the input's header, x/y, orientation and covariance
with ``position.z`` = z_exp,opt. A further per-estimate output (a second topic)
gets its publisher here (a lifecycle publisher, ``create_lifecycle_publisher``, so
that it is silent while the node is inactive) and is sent from :meth:`Outputs.emit`,
next to the first. Listeners (``listeners``) hear of every answer after it left: the
RViz markers (``ros/marker_output.py``) and the state bridge's foothold plans
(``ros/state_source.py``).

``~/solver_events`` (diagnostic_msgs/DiagnosticArray, reliable, keep last 100) says how
each answer came about, for recordings: one status per message, the header that of the
estimate. ``answer``: sent with every answer, ``message`` = its source (``cache``,
``simulated``, ``extended``, ``passthrough``, ``fallback_<source>``, …); ``solve``: the
worker finished a solve (its K curve entered the cache), ``message`` = the solver's source,
also for an estimate that was superseded or got its fallback meanwhile. Both carry the
dispatcher's ``seq``, the (μ, σ) planned with and the walking parameters in use
(``repr``, exact). They leave in the
dispatcher's order (under its lock), so an offline replay rebuilds the worker's solves and
the cache history from them instead of guessing it from timing.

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

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ground_height_corrector.model.params import WALKING_FIELDS

OUTPUT_QOS_DEPTH = 10
EVENTS_TOPIC = '~/solver_events'
EVENTS_QOS_DEPTH = 100
RISK_NAMES = ('swing_height', 'fall_probability', 'fall_probability_at_mu_nominal',
              'expected_cost', 'expected_cost_at_mu_nominal')


def output_qos(depth: int = OUTPUT_QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``.

    10 for the answers; the solver events keep 100, so that a burst is not lost.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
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


def solver_event(estimate: PoseWithCovarianceStamped, kind: str, source: str, seq: int,
                 mu: float, sigma: float, walking=None) -> DiagnosticArray:
    """Build one ``~/solver_events`` message (``kind``: 'answer' or 'solve')."""
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name=kind, message=str(source))
    status.values = [KeyValue(key='seq', value=str(seq)), KeyValue(key='mu', value=repr(mu)),
                     KeyValue(key='sigma', value=repr(sigma))]
    if walking is not None:
        status.values.extend(KeyValue(key=name, value=repr(float(getattr(walking, name))))
                             for name in WALKING_FIELDS)
    array = DiagnosticArray(status=[status])
    array.header = estimate.header
    return array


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

    def __init__(self, node, topic: str, report_error, risk_topic: str | None = None,
                 listeners=()):
        self._node = node
        self._report_error = report_error      # (key, message), rate-limited
        # Told of every answer sent, after it left and was counted (``answered``, the
        # dispatcher's callback): ``listener(request, answer)`` (the markers, the state
        # bridge's foothold plans); None entries are skipped.
        self.listeners = tuple(listener for listener in listeners if listener is not None)
        # Lifecycle publishers: silent while the node is inactive.
        self.corrected = node.create_lifecycle_publisher(PoseWithCovarianceStamped, topic,
                                                         output_qos())
        self.events = node.create_lifecycle_publisher(DiagnosticArray, EVENTS_TOPIC,
                                                      output_qos(EVENTS_QOS_DEPTH))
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
        self._event(request, 'answer', answer.source)
        return True

    def answered(self, request, answer) -> None:
        """Tell the listeners of an answer that left (the dispatcher's ``answered``)."""
        for listener in self.listeners:
            try:
                listener(request, answer)
            except Exception as exc:  # noqa: BLE001 - the answer is out; report, go on
                self._report_error('answer_listener', f'after an answer: {exc}')

    def solved(self, request, solution) -> None:
        """Tell ``~/solver_events`` that the worker finished the solve of ``request``."""
        if self.events.is_activated:
            self._event(request, 'solve', solution.source)

    def _event(self, request, kind: str, source: str) -> None:
        try:
            self.events.publish(solver_event(request.payload, kind, source, request.seq,
                                             request.mu, request.sigma, request.walking))
        except Exception as exc:  # noqa: BLE001 - e.g. the context is shutting down
            if self._node.context.ok():
                self._report_error('publish_events', f'publishing a solver event failed: {exc}')
