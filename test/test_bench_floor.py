"""The bench's rclpy floor: the corrector's ROS surface with nothing behind it.

Item 7 reads the node's CPU per estimate against this node, so it must keep the
corrector's contract (the same entities, parameters and answers) and nothing more.
"""

import math

import pytest

from ground_height_corrector.bench.rclpy_floor import RclpyFloorNode
from support.inprocess import graph
from support.messages import MU, estimate, walking

pytestmark = [pytest.mark.ros]


def _surface(node):
    """Return what a node shows in the wait set and the parameter services."""
    return {'subscriptions': sorted(s.topic_name for s in node.subscriptions),
            'publishers': sorted(p.topic_name for p in node.publishers),
            'services': sorted(s.srv_name for s in node.services),
            'timers': len(list(node.timers)),
            'parameters': sorted(node.list_parameters([], 0).names)}


def test_the_floor_has_the_correctors_entities_and_parameters():
    with graph() as g:
        corrector = _surface(g.node)
    with graph(node_class=RclpyFloorNode) as g:
        floor = _surface(g.node)
    assert floor == corrector


def test_the_floor_mirrors_walking_and_answers_mu_at_once():
    with graph(node_class=RclpyFloorNode) as g:
        g.send(walking(step_length=0.31, step_duration=0.75, swing_height=0.028))
        g.wait_counter('walking_messages', 1)
        assert math.isclose(g.node.get_parameter('walking.step_length').value, 0.31)
        assert math.isclose(g.node.get_parameter('walking.swing_height').value, 0.028)
        stamp = g.send(estimate(stamp=(7, 5)))
        out = g.probe.output_for(stamp)
        assert out is not None and out.pose.pose.position.z == MU
