"""``~/markers``: the RViz markers of every answered estimate (``node.markers``).

One ``visualization_msgs/MarkerArray`` per answer (``ros/markers.py`` draws it): in the
estimate's frame at its x/y, the perceived μ with its ±2σ band (σ from the estimate's
``covariance[14]``), the planned z_exp, the recommended swing apex where one was chosen,
coloured by the answer's predicted fall probability (grey without a K curve), with a
lifetime of two step durations. At most ``node.markers_max_rate`` arrays per second:
an answer beyond the bound draws nothing (counted as ``markers_skipped``), so a burst of
estimates never spends the answering thread's time on pictures. A lifecycle publisher:
silent while the node is inactive. Without ``solver.swing_heights`` no apex is ever drawn,
so none is deleted either (three markers per answer, not four). A marker that cannot be
built or sent is counted and logged (rate-limited); the answer it belongs to has left
already.
"""

from __future__ import annotations

import math
import time

from visualization_msgs.msg import Marker, MarkerArray

from ground_height_corrector.ros import markers as mk
from ground_height_corrector.ros.marker_wire import MarkerWire
from ground_height_corrector.ros.outputs import output_qos

TOPIC = '~/markers'
COUNTERS = ('markers_published', 'markers_skipped', 'markers_failed', 'markers_cpu_us')


def estimate_sigma(estimate) -> float:
    """σ [m] of a PoseWithCovarianceStamped (covariance[14] = σ²; NaN if unusable)."""
    try:
        variance = float(estimate.pose.covariance[14])
    except (IndexError, TypeError, ValueError):
        return math.nan
    return math.sqrt(variance) if math.isfinite(variance) and variance >= 0.0 else math.nan


def answer_specs(request, answer, *, delete_apex: bool = True):
    """Return the marker specs of one answer (a dispatcher Request, its Answer), or None.

    ``delete_apex``: as ``markers.estimate_markers``.
    """
    estimate = request.payload
    position = estimate.pose.pose.position
    p_fall = answer.risk[2] if answer.risk is not None else math.nan   # RISK_FIELDS order
    return mk.marker_specs(
        position.x, position.y, request.mu_perceived, estimate_sigma(estimate), answer.z_exp,
        answer.swing_height, p_fall,
        lifetime=mk.default_lifetime(float(request.walking.step_duration)),
        delete_apex=delete_apex)


def answer_markers(request, answer, *, delete_apex: bool = True, pool=None
                   ) -> MarkerArray | None:
    """Return the MarkerArray of one answer (None: nothing to draw); ``pool``: see ``build``."""
    specs = answer_specs(request, answer, delete_apex=delete_apex)
    return None if specs is None else mk.build(request.payload.header, specs, pool)


class MarkerOutput:
    """The ``~/markers`` publisher; :meth:`answered` is an answer listener of ``Outputs``."""

    def __init__(self, node, max_rate: float, stats, report_error, swing: bool = True):
        self._node = node
        self._stats = stats
        self._report_error = report_error       # (key, message), rate-limited
        self._rate = mk.RateBound(max_rate)
        self._swing = swing                     # an apex may be drawn (solver.swing_heights)
        # Filled anew for an answer whose layout MarkerWire cannot write: publish
        # serialises before the next one is drawn (answers leave one at a time, under the
        # dispatcher's lock).
        self._pool = [Marker() for _ in range(4)]
        self._wire = MarkerWire()               # the bytes, without rclpy's conversion
        self._cpu_s = 0.0                       # thread CPU spent drawing and sending
        self.publisher = node.create_lifecycle_publisher(MarkerArray, TOPIC, output_qos())

    @classmethod
    def create(cls, node, config, stats, report_error) -> 'MarkerOutput | None':
        """Return the marker output of ``config.node`` (None with ``node.markers: false``)."""
        if not config.node.markers:
            return None
        return cls(node, config.node.markers_max_rate, stats, report_error,
                   swing=bool(config.solver.swing_heights))

    def answered(self, request, answer) -> None:
        """Draw the answer of ``request`` if the rate bound allows it now."""
        if not self.publisher.is_activated:
            return
        if not self._rate.allow(time.monotonic()):
            self._stats.add('markers_skipped')
            return
        start = time.thread_time()
        try:
            specs = answer_specs(request, answer, delete_apex=self._swing)
            if specs is not None:
                header = request.payload.header
                data = self._wire.serialize(header, specs)
                self.publisher.publish(data if data is not None
                                       else mk.build(header, specs, self._pool))
                self._stats.add('markers_published')
        except Exception as exc:  # noqa: BLE001 - a picture must never cost an answer
            self._stats.add('markers_failed')
            if self._node.context.ok():
                self._report_error('publish_markers', f'publishing the markers failed: {exc}')
        finally:
            # markers_cpu_us: the thread CPU [µs] spent here (drawing and publishing).
            before = int(1e6 * self._cpu_s)
            self._cpu_s += time.thread_time() - start
            self._stats.add('markers_cpu_us', int(1e6 * self._cpu_s) - before)
