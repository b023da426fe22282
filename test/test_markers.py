"""RViz markers of an answer (ros/markers.py): content, colours, ids, and never a NaN."""

import math

from hypothesis import given, settings, strategies as st
import pytest
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from ground_height_corrector.ros import markers as mk


def header(frame='map', sec=12, nanosec=345):
    h = Header(frame_id=frame)
    h.stamp.sec, h.stamp.nanosec = sec, nanosec
    return h


def by_ns(array):
    return {m.ns: m for m in array.markers}


def numbers(marker):
    """Every float a marker carries (pose, scale, colour, points)."""
    p, o, s, c = marker.pose.position, marker.pose.orientation, marker.scale, marker.color
    values = [p.x, p.y, p.z, o.x, o.y, o.z, o.w, s.x, s.y, s.z, c.r, c.g, c.b, c.a,
              marker.lifetime.sec, marker.lifetime.nanosec]
    for q in marker.points:
        values += [q.x, q.y, q.z]
    return values


def test_content_of_one_answer():
    out = mk.estimate_markers(header(), 1.4, -0.1, mu=0.10, sigma=0.01, z_exp=0.108,
                              swing_apex=0.05, p_fall=0.0, lifetime=1.6)
    m = by_ns(out)
    assert set(m) == set(mk.NAMESPACES)
    for marker in out.markers:
        assert marker.header.frame_id == 'map'
        assert (marker.header.stamp.sec, marker.header.stamp.nanosec) == (12, 345)
        assert marker.action == Marker.ADD
        assert (marker.lifetime.sec, marker.lifetime.nanosec) == (1, 600_000_000)
        assert marker.id == mk.footstep_id(1.4, -0.1)
    mu, band, plan, apex = (m[ns] for ns in mk.NAMESPACES)
    assert (mu.pose.position.x, mu.pose.position.y, mu.pose.position.z) == (1.4, -0.1, 0.10)
    assert mu.type == Marker.CYLINDER and mu.scale.z == mk.DISC_THICKNESS
    # The band spans μ − 2σ .. μ + 2σ: a cylinder centred at μ, 4σ high.
    assert band.pose.position.z == 0.10
    assert band.scale.z == pytest.approx(0.04)
    assert band.pose.position.z - band.scale.z / 2 == pytest.approx(0.10 - 0.02)
    assert band.scale.x < mu.scale.x                  # thin
    assert plan.pose.position.z == 0.108 and plan.type == Marker.CYLINDER
    assert apex.type == Marker.ARROW
    tips = [(q.x, q.y, q.z) for q in apex.points]
    assert tips == [(1.4, -0.1, 0.108), (1.4, -0.1, pytest.approx(0.158))]
    # p_fall = 0: green.
    assert (plan.color.r, plan.color.g, plan.color.b) == (0.0, 1.0, 0.0)


@pytest.mark.parametrize('p, rgb', [
    (0.0, (0.0, 1.0, 0.0)), (0.25, (1.0, 1.0, 0.0)), (0.5, (1.0, 0.0, 0.0)),
    (0.9, (1.0, 0.0, 0.0)), (-0.1, (0.0, 1.0, 0.0)), (math.nan, mk.GREY), (None, mk.GREY)])
def test_risk_colour(p, rgb):
    c = mk.risk_color(p)
    assert (c.r, c.g, c.b) == pytest.approx(rgb)
    assert c.a == 1.0


def test_redder_with_risk():
    reds = [mk.risk_color(p).r - mk.risk_color(p).g for p in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)]
    assert reds == sorted(reds) and reds[0] < reds[-1]


def test_unknown_risk_is_grey_and_no_apex_is_deleted():
    out = mk.estimate_markers(header(), 0.0, 0.0, 0.1, 0.01, 0.1, math.nan, math.nan)
    m = by_ns(out)
    assert (m[mk.NS_PLAN].color.r, m[mk.NS_PLAN].color.g, m[mk.NS_PLAN].color.b) == mk.GREY
    # No apex: a DELETE of this footstep's apex arrow (an earlier estimate may have drawn one).
    assert m[mk.NS_APEX].action == Marker.DELETE and not m[mk.NS_APEX].points


@pytest.mark.parametrize('bad', [
    dict(mu=math.nan), dict(mu=math.inf), dict(sigma=math.nan), dict(sigma=-0.01),
    dict(z_exp=math.nan), dict(z_exp=-math.inf), dict(x=math.nan), dict(y=math.inf),
    dict(mu=1e308, sigma=1e308)])
def test_non_finite_inputs_give_none(bad):
    args = dict(x=1.0, y=0.0, mu=0.1, sigma=0.01, z_exp=0.11)
    args.update(bad)
    assert mk.estimate_markers(header(), **args) is None


def test_ids_stable_per_footstep():
    a = mk.estimate_markers(header(), 1.400, 0.1, 0.1, 0.01, 0.11)
    b = mk.estimate_markers(header(sec=13), 1.401, 0.1, 0.12, 0.02, 0.13)   # re-estimate
    c = mk.estimate_markers(header(), 1.750, 0.1, 0.1, 0.01, 0.11)          # next foothold
    assert [m.id for m in a.markers] == [m.id for m in b.markers]
    assert {m.id for m in a.markers}.isdisjoint({m.id for m in c.markers})
    assert [m.ns for m in a.markers] == [m.ns for m in b.markers]
    assert 0 <= mk.footstep_id(1.4, 0.1) < 2 ** 31
    assert mk.estimate_markers(header(), 1.4, 0.1, 0.1, 0.01, 0.11, marker_id=7).markers[0].id \
        == 7


def test_lifetime():
    assert mk.default_lifetime(0.8) == 1.6
    assert mk.default_lifetime(math.nan) == 0.0
    zero = mk.estimate_markers(header(), 0, 0, 0.1, 0.01, 0.1, lifetime=0.0).markers[0]
    assert (zero.lifetime.sec, zero.lifetime.nanosec) == (0, 0)
    long = mk.estimate_markers(header(), 0, 0, 0.1, 0.01, 0.1, lifetime=2.5).markers[0]
    assert (long.lifetime.sec, long.lifetime.nanosec) == (2, 500_000_000)
    huge = mk.estimate_markers(header(), 0, 0, 0.1, 0.01, 0.1, lifetime=1e300).markers[0]
    assert huge.lifetime.sec == 2 ** 31 - 1


def test_zero_sigma_band_still_visible():
    band = by_ns(mk.estimate_markers(header(), 0, 0, 0.1, 0.0, 0.1))[mk.NS_BAND]
    assert band.scale.z == mk.MIN_BAND_HEIGHT


floats = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None)
@given(x=floats, y=floats, mu=floats, sigma=floats, z_exp=floats, apex=floats, p=floats,
       lifetime=floats)
def test_fuzz_never_a_non_finite_field(x, y, mu, sigma, z_exp, apex, p, lifetime):
    out = mk.estimate_markers(header(), x, y, mu, sigma, z_exp, apex, p, lifetime=lifetime)
    inputs_ok = all(math.isfinite(v) for v in (x, y, mu, sigma, z_exp)) and sigma >= 0
    if out is None:
        assert not inputs_ok or not math.isfinite(4 * sigma + abs(mu))
        return
    assert inputs_ok
    for marker in out.markers:
        assert all(math.isfinite(v) for v in numbers(marker)), marker
        assert 0.0 <= marker.color.r <= 1.0 and 0.0 <= marker.color.g <= 1.0
    assert len(out.markers) == 4


def test_cpu_cost_within_budget():
    """Requirement: at most 0.2 ms of CPU per estimate (process CPU time, all four markers)."""
    cost = min(mk.cpu_per_call(2000) for _ in range(3))
    assert cost <= 0.2e-3, f'{cost * 1e3:.3f} ms per call'


def test_rate_bound():
    bound = mk.RateBound(10.0)                       # at most one every 0.1 s
    sent = [t for t in (0.0, 0.05, 0.099, 0.1, 0.15, 0.25, 0.3) if bound.allow(t)]
    assert sent == [0.0, 0.1, 0.25]
    assert bound.skipped == 4
    assert bound.allow(0.2)                          # the clock went back: not blocked
    unbounded = mk.RateBound(0.0)
    assert all(unbounded.allow(0.0) for _ in range(5))
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            mk.RateBound(bad)


def test_a_reused_pool_draws_what_new_markers_draw():
    """The node refills four Marker objects per answer: nothing of the previous one stays."""
    pool = [Marker() for _ in range(4)]
    calls = [(header(), 1.4, -0.1, 0.10, 0.01, 0.108, 0.05, 0.3),
             (header(sec=13), 0.7, 0.1, -0.02, 0.004, -0.019, math.nan, math.nan),
             (header(sec=14), 2.1, 0.0, 0.2, 0.0, 0.2, 0.04, 0.0)]
    for args in calls:
        fresh = mk.estimate_markers(*args)
        reused = mk.estimate_markers(*args, pool=pool)
        assert reused.markers == fresh.markers
        assert all(m is p for m, p in zip(reused.markers, pool))


def test_without_swing_heights_no_apex_is_deleted():
    out = mk.estimate_markers(header(), 0.0, 0.0, 0.1, 0.01, 0.1, delete_apex=False)
    assert [m.ns for m in out.markers] == [mk.NS_MU, mk.NS_BAND, mk.NS_PLAN]
    drawn = mk.estimate_markers(header(), 0.0, 0.0, 0.1, 0.01, 0.1, 0.04, delete_apex=False)
    assert drawn.markers[-1].ns == mk.NS_APEX and drawn.markers[-1].action == Marker.ADD
