"""RViz markers of one answered estimate: what was perceived, its band, what to plan with.

:func:`estimate_markers` builds a ``visualization_msgs/MarkerArray`` from plain floats
(no solver types), in the estimate's header frame at its x/y:

* ``NS_MU`` — a flat cylinder at the perceived height μ (``position.z`` of the input);
* ``NS_BAND`` — a thin cylinder from μ − 2σ to μ + 2σ (translucent);
* ``NS_PLAN`` — a flat disc at z_exp, the height the answer says to plan with;
* ``NS_APEX`` — an arrow from z_exp up to z_exp + swing apex (the recommended swing
  height, ``footstep_risk``'s ``swing_height``), only where one is given.

Every marker is coloured by the predicted fall probability of the answer: green at 0,
through yellow, red at 0.5 and above; grey where it is unknown (NaN, no K curve). Each
marker has a ``lifetime`` (default :func:`default_lifetime`, two step durations), so
old footsteps fade out of RViz by themselves. Namespaces are fixed and the id is the
footstep's (:func:`footstep_id`, a hash of the rounded x/y), so a re-estimate of the
same foothold replaces its markers instead of piling up.

No marker ever holds a non-finite number: a non-finite μ, σ (or a negative σ), z_exp,
x or y gives None (nothing to draw), a non-finite apex draws no apex arrow, a NaN fall
probability draws grey.
"""

from __future__ import annotations

import math
import time
import zlib

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

NS_MU = 'ground_height_corrector/mu'
NS_BAND = 'ground_height_corrector/band_2sigma'
NS_PLAN = 'ground_height_corrector/z_exp'
NS_APEX = 'ground_height_corrector/swing_apex'
NAMESPACES = (NS_MU, NS_BAND, NS_PLAN, NS_APEX)

DISC_DIAMETER = 0.12       # [m] μ and z_exp discs (about a sole's width)
DISC_THICKNESS = 0.004     # [m]
BAND_DIAMETER = 0.03       # [m] the ±2σ cylinder
MIN_BAND_HEIGHT = 0.001    # [m] a band thinner than this is drawn this thick (σ = 0)
ARROW_SHAFT = 0.01         # [m] shaft diameter of the apex arrow
ARROW_HEAD = 0.02          # [m] head diameter
RED_AT = 0.5               # [-] fall probability drawn fully red
GREY = (0.5, 0.5, 0.5)
MAX_LIFETIME = 2.0 ** 31 - 1.0  # [s] Duration.sec is an int32: longer lifetimes are cut
FOOTSTEP_RESOLUTION = 0.05  # [m] x/y closer than this share a footstep id (same foothold)


def default_lifetime(step_duration: float) -> float:
    """Return the default marker lifetime [s]: two step durations (0 = forever if invalid)."""
    if not (math.isfinite(step_duration) and step_duration > 0.0):
        return 0.0
    return 2.0 * float(step_duration)


def risk_color(p_fall: float, alpha: float = 1.0) -> ColorRGBA:
    """Green (0) -> yellow (0.25) -> red (>= ``RED_AT``); grey for an unknown (NaN) value."""
    try:
        p = float(p_fall)
    except (TypeError, ValueError):
        p = math.nan
    if not math.isfinite(p):
        r, g, b = GREY
    else:
        u = min(max(p / RED_AT, 0.0), 1.0)
        r, g, b = min(1.0, 2.0 * u), min(1.0, 2.0 * (1.0 - u)), 0.0
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(alpha))


def footstep_id(x: float, y: float, resolution: float = FOOTSTEP_RESOLUTION) -> int:
    """Return a stable non-negative int32 id for the foothold at (x, y) [m].

    The position rounded to ``resolution``, hashed (CRC-32, the same in every
    process): two estimates of one foothold get the same id, so RViz replaces the
    older markers. Non-finite coordinates get id 0.
    """
    try:
        cell_x, cell_y = float(x) / resolution, float(y) / resolution
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return 0
    if not (math.isfinite(cell_x) and math.isfinite(cell_y)):
        return 0
    key = f'{math.floor(cell_x + 0.5)}:{math.floor(cell_y + 0.5)}'.encode()
    return zlib.crc32(key) & 0x7FFFFFFF


def _duration(seconds: float) -> Duration:
    if not (math.isfinite(seconds) and seconds > 0.0):
        return Duration(sec=0, nanosec=0)          # 0: the marker stays until replaced
    ns = int(round(min(seconds, MAX_LIFETIME) * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _marker(reuse, header, ns: str, marker_id: int, kind: int, lifetime: Duration,
            color) -> Marker:
    """Return a marker with every field this module uses set (``reuse``: an old one or None)."""
    m = Marker() if reuse is None else reuse
    m.header = header
    m.ns = ns
    m.id = marker_id
    m.type = kind
    m.action = Marker.ADD
    position, orientation = m.pose.position, m.pose.orientation
    position.x = position.y = position.z = 0.0
    orientation.x = orientation.y = orientation.z = 0.0
    orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 0.0
    m.lifetime = lifetime
    m.color = color
    if reuse is not None:
        m.points = []
    return m


def _finite(*values) -> bool:
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False


def estimate_markers(header, x: float, y: float, mu: float, sigma: float, z_exp: float,
                     swing_apex: float = math.nan, p_fall: float = math.nan, *,
                     lifetime: float = 1.6, marker_id: int | None = None,
                     delete_apex: bool = True, pool: list | None = None
                     ) -> MarkerArray | None:
    """Return the markers of one answered estimate, or None when there is nothing to draw.

    ``header``: the estimate's (its frame_id and stamp); ``x``, ``y`` [m]: its
    position; ``mu``, ``sigma`` [m]: the perceived height and its standard deviation;
    ``z_exp`` [m]: the answer; ``swing_apex`` [m]: the recommended swing height above
    the foothold (NaN: none); ``p_fall`` [-]: the predicted fall probability at z_exp
    (NaN: unknown, grey). ``lifetime`` [s] (0: until replaced); ``marker_id``: the id
    of the footstep (default :func:`footstep_id` of x, y). ``delete_apex`` False: no
    DELETE of an apex arrow when there is none (for a node that never draws one).
    ``pool``: a list of four Marker objects to fill instead of making new ones (a
    publisher that serialises each array before the next call; constructing the
    messages is most of the drawing's cost).
    """
    if not _finite(x, y, mu, sigma, z_exp) or float(sigma) < 0.0:
        return None
    x, y, mu, sigma, z_exp = float(x), float(y), float(mu), float(sigma), float(z_exp)
    if not _finite(mu - 2.0 * sigma, mu + 2.0 * sigma, 4.0 * sigma):
        return None
    if marker_id is None:
        marker_id = footstep_id(x, y)
    life = _duration(float(lifetime) if _finite(lifetime) else 0.0)
    color = risk_color(p_fall)
    old = list(pool) if pool is not None and len(pool) == 4 else [None] * 4

    perceived = _marker(old[0], header, NS_MU, marker_id, Marker.CYLINDER, life,
                        ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.9))
    perceived.pose.position.x, perceived.pose.position.y = x, y
    perceived.pose.position.z = mu
    perceived.scale.x = perceived.scale.y = DISC_DIAMETER
    perceived.scale.z = DISC_THICKNESS

    band = _marker(old[1], header, NS_BAND, marker_id, Marker.CYLINDER, life,
                   ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.35))
    band.pose.position.x, band.pose.position.y = x, y
    band.pose.position.z = mu                       # the cylinder is centred: μ ± 2σ
    band.scale.x = band.scale.y = BAND_DIAMETER
    band.scale.z = max(4.0 * sigma, MIN_BAND_HEIGHT)

    plan = _marker(old[2], header, NS_PLAN, marker_id, Marker.CYLINDER, life, color)
    plan.pose.position.x, plan.pose.position.y = x, y
    plan.pose.position.z = z_exp
    plan.scale.x = plan.scale.y = DISC_DIAMETER
    plan.scale.z = DISC_THICKNESS

    markers = [perceived, band, plan]
    if _finite(swing_apex) and float(swing_apex) > 0.0 and _finite(z_exp + float(swing_apex)):
        apex = _marker(old[3], header, NS_APEX, marker_id, Marker.ARROW, life, color)
        # An arrow by two points: start and tip in the header frame; pose stays identity.
        apex.points = [Point(x=x, y=y, z=z_exp), Point(x=x, y=y, z=z_exp + float(swing_apex))]
        apex.scale.x, apex.scale.y, apex.scale.z = ARROW_SHAFT, ARROW_HEAD, 0.0
        markers.append(apex)
    elif delete_apex:
        # Take down an apex arrow an earlier estimate of this footstep may have drawn.
        gone = _marker(old[3], header, NS_APEX, marker_id, Marker.ARROW, life, color)
        gone.action = Marker.DELETE
        markers.append(gone)
    return MarkerArray(markers=markers)


def cpu_per_call(calls: int = 5000, pool: bool = False) -> float:
    """Measure the CPU time [s] of one :func:`estimate_markers` call (every marker drawn).

    Thread CPU time (``time.thread_time``) over ``calls`` calls with varying inputs, so
    that waiting for the CPU behind other processes does not count; ``pool``: filling
    four reused Marker objects, as the node does.
    """
    from std_msgs.msg import Header
    header = Header(frame_id='map')
    header.stamp.sec = 12
    calls = max(int(calls), 1)
    reuse = [Marker() for _ in range(4)] if pool else None
    estimate_markers(header, 1.0, 0.1, 0.1, 0.01, 0.105, 0.04, 0.02)    # imports, caches
    start = time.thread_time()
    for i in range(calls):
        estimate_markers(header, 0.35 * i, 0.1, 0.1, 0.01, 0.105 + 1e-6 * i, 0.04, 0.02,
                         lifetime=1.6, pool=reuse)
    return (time.thread_time() - start) / calls


class RateBound:
    """At most ``max_rate`` [Hz] marker arrays (0: no bound); :meth:`allow` says whether now.

    Markers are for a person watching RViz: under a burst of estimates (a replay, a
    perception running faster than the steps) the node skips drawing rather than spend
    the executor's time on it. Time is the caller's (a steady clock, seconds).
    """

    def __init__(self, max_rate: float):
        if not (math.isfinite(max_rate) and max_rate >= 0.0):
            raise ValueError(f'marker rate bound must be finite and >= 0 Hz, not {max_rate}')
        self.period = 1.0 / max_rate if max_rate > 0.0 else 0.0
        self._last: float | None = None
        self.skipped = 0

    def allow(self, now: float) -> bool:
        """Return True (and count the time) if a marker array may be sent at ``now`` [s]."""
        if self._last is not None and now - self._last < self.period and now >= self._last:
            self.skipped += 1
            return False
        self._last = now
        return True
