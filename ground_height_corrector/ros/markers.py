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

import collections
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


def risk_rgb(p_fall: float) -> tuple[float, float, float]:
    """Green (0) -> yellow (0.25) -> red (>= ``RED_AT``); grey for an unknown (NaN) value."""
    try:
        p = float(p_fall)
    except (TypeError, ValueError):
        p = math.nan
    if not math.isfinite(p):
        return GREY
    u = min(max(p / RED_AT, 0.0), 1.0)
    return min(1.0, 2.0 * u), min(1.0, 2.0 * (1.0 - u)), 0.0


def risk_color(p_fall: float, alpha: float = 1.0) -> ColorRGBA:
    """Return :func:`risk_rgb` as a ColorRGBA with ``alpha``."""
    r, g, b = risk_rgb(p_fall)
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


def _duration(seconds: float) -> tuple[int, int]:
    """(sec, nanosec) of a lifetime; (0, 0): the marker stays until replaced."""
    if not (math.isfinite(seconds) and seconds > 0.0):
        return 0, 0
    ns = int(round(min(seconds, MAX_LIFETIME) * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def _finite(*values) -> bool:
    try:
        return all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        return False


# One marker as plain numbers: ``values`` in the order of VALUE_FIELDS, ``points`` the
# arrow's (x, y, z) start and tip (empty for the others).
MarkerSpec = collections.namedtuple('MarkerSpec', 'ns type action values points')
VALUE_FIELDS = ('id', 'pose.position.x', 'pose.position.y', 'pose.position.z',
                'pose.orientation.x', 'pose.orientation.y', 'pose.orientation.z',
                'pose.orientation.w', 'scale.x', 'scale.y', 'scale.z', 'color.r', 'color.g',
                'color.b', 'color.a', 'lifetime.sec', 'lifetime.nanosec')
_MU_RGBA = (0.2, 0.4, 1.0, 0.9)
_BAND_RGBA = (0.2, 0.4, 1.0, 0.35)


def marker_specs(x: float, y: float, mu: float, sigma: float, z_exp: float,
                 swing_apex: float = math.nan, p_fall: float = math.nan, *,
                 lifetime: float = 1.6, marker_id: int | None = None,
                 delete_apex: bool = True) -> list[MarkerSpec] | None:
    """Return the markers of one answer as plain numbers (see :func:`estimate_markers`)."""
    if not _finite(x, y, mu, sigma, z_exp) or float(sigma) < 0.0:
        return None
    x, y, mu, sigma, z_exp = float(x), float(y), float(mu), float(sigma), float(z_exp)
    if not _finite(mu - 2.0 * sigma, mu + 2.0 * sigma, 4.0 * sigma):
        return None
    if marker_id is None:
        marker_id = footstep_id(x, y)
    life = _duration(float(lifetime) if _finite(lifetime) else 0.0)
    risk = risk_rgb(p_fall) + (1.0,)
    upright = (0.0, 0.0, 0.0, 1.0)

    def cylinder(ns, z, diameter, height, rgba):
        return MarkerSpec(ns, Marker.CYLINDER, Marker.ADD,
                          (marker_id, x, y, z) + upright + (diameter, diameter, height)
                          + tuple(rgba) + life, ())
    specs = [cylinder(NS_MU, mu, DISC_DIAMETER, DISC_THICKNESS, _MU_RGBA),
             # The cylinder is centred: μ ± 2σ.
             cylinder(NS_BAND, mu, BAND_DIAMETER, max(4.0 * sigma, MIN_BAND_HEIGHT),
                      _BAND_RGBA),
             cylinder(NS_PLAN, z_exp, DISC_DIAMETER, DISC_THICKNESS, risk)]
    arrow = (marker_id, 0.0, 0.0, 0.0) + upright
    if _finite(swing_apex) and float(swing_apex) > 0.0 and _finite(z_exp + float(swing_apex)):
        # An arrow by two points: start and tip in the header frame; pose stays identity.
        specs.append(MarkerSpec(NS_APEX, Marker.ARROW, Marker.ADD,
                                arrow + (ARROW_SHAFT, ARROW_HEAD, 0.0) + risk + life,
                                ((x, y, z_exp), (x, y, z_exp + float(swing_apex)))))
    elif delete_apex:
        # Take down an apex arrow an earlier estimate of this footstep may have drawn.
        specs.append(MarkerSpec(NS_APEX, Marker.ARROW, Marker.DELETE,
                                arrow + (0.0, 0.0, 0.0) + risk + life, ()))
    return specs


def build(header, specs, pool: list | None = None) -> MarkerArray:
    """Return the MarkerArray of ``specs`` in ``header`` (``pool``: Marker objects to fill)."""
    markers = []
    for index, spec in enumerate(specs):
        m = pool[index] if pool is not None and index < len(pool) else Marker()
        m.header = header
        m.ns, m.type, m.action = spec.ns, spec.type, spec.action
        (m.id, px, py, pz, ox, oy, oz, ow, sx, sy, sz, r, g, b, a, life_sec,
         life_nanosec) = spec.values
        position, orientation, scale = m.pose.position, m.pose.orientation, m.scale
        position.x, position.y, position.z = px, py, pz
        orientation.x, orientation.y, orientation.z, orientation.w = ox, oy, oz, ow
        scale.x, scale.y, scale.z = sx, sy, sz
        m.color = ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))
        m.lifetime = Duration(sec=life_sec, nanosec=life_nanosec)
        m.points = [Point(x=px_, y=py_, z=pz_) for px_, py_, pz_ in spec.points]
        markers.append(m)
    return MarkerArray(markers=markers)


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
    ``pool``: Marker objects to fill instead of making new ones.
    """
    specs = marker_specs(x, y, mu, sigma, z_exp, swing_apex, p_fall, lifetime=lifetime,
                         marker_id=marker_id, delete_apex=delete_apex)
    return None if specs is None else build(header, specs, pool)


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
