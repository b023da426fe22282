"""~/markers through real topics: one MarkerArray per answer, its content, off, rate bound.

In-process (``support.inprocess``); the drawing itself from plain floats:
``test_markers.py``.
"""

import math

import pytest
from visualization_msgs.msg import Marker, MarkerArray

from ground_height_corrector.ros import markers as mk
from support.inprocess import graph
from support.messages import estimate, MU, SIGMA

pytestmark = [pytest.mark.ros]

TOPIC = '/ground_height_corrector/markers'
GAIT = dict(step_length=0.35, step_duration=0.8, swing_height=0.03)


def listen(g):
    """Record every MarkerArray the probe receives on ~/markers; return the list."""
    received = []

    def on_markers(msg):
        with g.probe.cond:
            received.append(msg)
            g.probe.cond.notify_all()
    g.probe.node.create_subscription(MarkerArray, TOPIC, on_markers, 10)
    g.probe.wait_for(lambda: g.probe.node.count_publishers(TOPIC) >= 1)
    return received


def markers_for(g, received, stamp):
    def find():
        for msg in received:
            if (msg.markers[0].header.stamp.sec, msg.markers[0].header.stamp.nanosec) == stamp:
                return {m.ns: m for m in msg.markers}
    return g.probe.wait_for(find)


def test_each_answer_is_drawn_in_its_frame_at_its_place():
    with graph(overrides={'solver.swing_heights': [0.03, 0.05]}) as g:
        received = listen(g)
        g.set_walking(**GAIT)
        stamp = g.send(estimate(stamp=(20, 5)))
        answer = g.probe.output_for(stamp)
        risk = dict(zip(g.probe.risk_for(stamp).name, g.probe.risk_for(stamp).position))
        drawn = markers_for(g, received, stamp)
        assert set(drawn) == set(mk.NAMESPACES)
        z_exp = answer.pose.pose.position.z
        for marker in drawn.values():
            assert marker.header.frame_id == 'odom'
            assert marker.action == Marker.ADD
            assert marker.id == mk.footstep_id(1.25, -0.5)
            assert marker.lifetime.sec + 1e-9 * marker.lifetime.nanosec == pytest.approx(1.6)
        mu, band, plan, apex = (drawn[ns] for ns in mk.NAMESPACES)
        assert (mu.pose.position.x, mu.pose.position.y) == (1.25, -0.5)
        assert mu.pose.position.z == pytest.approx(MU)
        assert band.pose.position.z == pytest.approx(MU)
        assert band.scale.z == pytest.approx(4.0 * SIGMA)               # μ ± 2σ
        assert plan.pose.position.z == pytest.approx(z_exp, abs=1e-12)
        assert apex.points[0].z == pytest.approx(z_exp, abs=1e-12)
        assert apex.points[1].z - apex.points[0].z == pytest.approx(risk['swing_height'])
        expected = mk.risk_color(risk['fall_probability'])
        assert (plan.color.r, plan.color.g, plan.color.b) == pytest.approx(
            (expected.r, expected.g, expected.b))
        assert math.isfinite(risk['fall_probability'])
        assert g.diag()['markers_published'] == 1


def test_markers_off_creates_no_publisher_and_draws_nothing():
    with graph(overrides={'node.markers': False}) as g:
        assert g.node.count_publishers(TOPIC) == 0
        g.set_walking(**GAIT)
        g.probe.output_for(g.send(estimate(stamp=(21, 0))))
        assert g.diag()['markers_published'] == 0 and g.diag()['markers_skipped'] == 0


def test_the_rate_bound_skips_drawing_not_answering():
    with graph(overrides={'node.markers_max_rate': 0.2}) as g:      # one per 5 s
        received = listen(g)
        g.set_walking(**GAIT)
        stamps = [g.send(estimate(stamp=(30 + i, 0))) for i in range(3)]
        for stamp in stamps:
            g.probe.output_for(stamp)                  # every estimate is answered
        markers_for(g, received, stamps[0])
        d = g.diag()
        assert d['markers_published'] == 1 and d['markers_skipped'] == 2
        assert len(received) == 1


def test_a_passthrough_is_drawn_grey_without_apex():
    """σ = 0: μ published unchanged, no K curve: the markers say so (grey, no apex).

    Without solver.swing_heights no apex is ever drawn, so none is deleted either.
    """
    with graph() as g:
        received = listen(g)
        g.set_walking(**GAIT)
        stamp = g.send(estimate(variance=0.0, stamp=(40, 0)))
        g.probe.output_for(stamp)
        drawn = markers_for(g, received, stamp)
        plan = drawn[mk.NS_PLAN]
        assert plan.pose.position.z == pytest.approx(MU)
        assert (plan.color.r, plan.color.g, plan.color.b) == pytest.approx(mk.GREY)
        assert set(drawn) == {mk.NS_MU, mk.NS_BAND, mk.NS_PLAN}


def test_with_swing_heights_an_answer_without_apex_deletes_the_old_arrow():
    with graph(overrides={'solver.swing_heights': [0.03, 0.05]}) as g:
        received = listen(g)
        g.set_walking(**GAIT)
        stamp = g.send(estimate(variance=0.0, stamp=(41, 0)))
        g.probe.output_for(stamp)
        assert markers_for(g, received, stamp)[mk.NS_APEX].action == Marker.DELETE
