"""The robot_state input through real topics: which K the node's answers come from.

In-process (``support.inprocess``): the probe publishes walking parameters, robot
states (std_msgs/Float64MultiArray, labelled) and estimates, and reads the answers
and the node's diagnostics. The message check and the dispatcher's choice without
ROS: ``test_robot_state_input.py``.
"""

import dataclasses

import pytest

from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.solver import Solver, walking_key
from support.inprocess import graph
from support.messages import MU, SIGMA, estimate, robot_state

pytestmark = [pytest.mark.ros]

GAIT = dict(step_length=0.35, step_duration=0.8, swing_height=0.03)


def off_gait(g) -> RobotState:
    """Return a state well off the periodic gait (pitched forward, rotating) at phase 0."""
    orbit = g.node.dispatcher.solver.state_predictor(g.node.config.walking).orbit_state(0.0)
    return dataclasses.replace(orbit, phi=orbit.phi + 0.03, phi_rate=orbit.phi_rate + 0.2)


def now_s(g) -> float:
    """Return the node's ROS time [s] (what a robot_state stamp is compared with)."""
    return 1e-9 * g.node.get_clock().now().nanoseconds


def send_state(g, state, stamp=None, **fields):
    """Publish a robot state; wait until the node has read it."""
    before = g.diag()['robot_states']
    g.probe.robot_states.publish(robot_state(state, stamp=stamp, **fields))
    g.wait_counter('robot_states', before + 1)


def answer(g, stamp) -> float:
    return g.probe.output_for(g.send(estimate(stamp=stamp))).pose.pose.position.z


def periodic_answer(g) -> float:
    """z_exp of the node's cached periodic curve for (MU, SIGMA)."""
    solver = g.node.dispatcher.solver
    curve = solver.peek_curve(walking_key(g.node.config.walking))
    return solver.solve_with(MU, SIGMA, curve, remember=False).z_exp


def test_a_valid_state_changes_the_answer_to_the_one_from_that_state():
    with graph(overrides={'node.prediction': 'state', 'node.robot_state_max_age': 5.0}) as g:
        g.set_walking(**GAIT)
        state = off_gait(g)
        send_state(g, state, stamp=now_s(g))
        z = answer(g, (10, 0))
        d = g.diag()
        assert d['prediction'] == 'state' and d['answers.state'] == 1
        assert d['last_source'] == 'state'
        assert not any(v for k, v in d.items() if k.startswith('state_fallback.'))
        expected = Solver(g.node.config).solve_from_state(MU, SIGMA, g.node.config.walking,
                                                          state)
        assert expected.source == 'state'
        assert z == pytest.approx(expected.z_exp, abs=1e-9)
        assert abs(z - periodic_answer(g)) > 1e-4         # not the periodic answer


def test_state_plan_answers_with_the_look_ahead_from_a_state_with_its_plan():
    # Without the risk gate, which may answer this state periodically (its own test below).
    with graph(overrides={'node.prediction': 'state_plan', 'solver.plan_min_risk': 0.0,
                          'node.robot_state_max_age': 5.0}) as g:
        assert g.node.count_subscribers('robot_state') == 1
        g.set_walking(**GAIT)
        state = dataclasses.replace(off_gait(g), stance_plan=MU - 0.01, other_plan=MU - 0.02)
        send_state(g, state, stamp=now_s(g))
        z = answer(g, (10, 0))
        d = g.diag()
        assert d['prediction'] == 'state_plan' and d['answers.state_plan'] == 1
        expected = Solver(g.node.config).solve_from_state_plan(MU, SIGMA,
                                                               g.node.config.walking, state)
        assert expected.source == 'state_plan'
        assert z == pytest.approx(expected.z_exp, abs=1e-9)


def test_state_plan_answers_a_calm_state_periodically_and_counts_it():
    """solver.plan_min_risk: no error node falls at μ from the orbit → the periodic answer."""
    with graph(overrides={'node.prediction': 'state_plan', 'node.robot_state_max_age': 5.0,
                          'solver.plan_min_sigma': 0.0, 'solver.plan_min_risk': 0.1}) as g:
        g.set_walking(**GAIT)
        orbit = g.node.dispatcher.solver.state_predictor(
            g.node.config.walking, g.node.config.solver.plan_further_steps).orbit_state(0.0)
        state = dataclasses.replace(orbit, stance_plan=0.0, other_plan=0.0)
        before = g.diag()['plan_calm']          # the warm-up's look-ahead may be one
        send_state(g, state, stamp=now_s(g))
        z = answer(g, (10, 0))
        expected = Solver(g.node.config).solve_from_state_plan(MU, SIGMA,
                                                               g.node.config.walking, state)
        assert expected.source != 'state_plan'
        assert z == pytest.approx(expected.z_exp, abs=1e-9)
        assert z == pytest.approx(periodic_answer(g), abs=1e-12)
        assert g.diag()['plan_calm'] == before + 1
        # Pitched and rotating forward: μ falls on the nodes, so the look-ahead answers.
        tipping = dataclasses.replace(state, phi=orbit.phi + 0.08, phi_rate=orbit.phi_rate + 0.5)
        send_state(g, tipping, stamp=now_s(g))
        answer(g, (11, 0))
        d = g.diag()
        assert d['plan_calm'] == before + 1 and d['answers.state_plan'] == 1


@pytest.mark.parametrize('prediction', ['state', 'state_plan'])
def test_stale_implausible_missing_or_unreadable_states_get_the_periodic_answer(prediction):
    with graph(overrides={'node.prediction': prediction,
                          'node.robot_state_max_age': 2.0}) as g:
        g.set_walking(**GAIT)
        periodic = periodic_answer(g)
        assert answer(g, (10, 0)) == pytest.approx(periodic, abs=1e-12)    # none sent yet
        assert g.diag()['state_fallback.missing'] == 1
        state = off_gait(g)
        send_state(g, state, stamp=now_s(g) - 10.0)                  # measured 10 s ago
        assert answer(g, (11, 0)) == pytest.approx(periodic, abs=1e-12)
        assert g.diag()['state_fallback.stale'] == 1
        send_state(g, dataclasses.replace(state, phi=0.5), stamp=now_s(g))      # fallen
        assert answer(g, (12, 0)) == pytest.approx(periodic, abs=1e-12)
        assert g.diag()['state_fallback.tilt'] == 1
        send_state(g, dataclasses.replace(state, phase=5.0), stamp=now_s(g))
        assert answer(g, (13, 0)) == pytest.approx(periodic, abs=1e-12)
        assert g.diag()['state_fallback.phase_out_of_range'] == 1
        # An unreadable message is counted and ignored: the last readable state (phase out
        # of range) stays the newest.
        send_state(g, None, labels=['z', 'phi'], data=[0.0, 0.0])
        send_state(g, None, labels=['z'], data=[0.0, 1.0])
        d = g.diag()
        assert d['rejected.robot_state_missing_label'] == 1
        assert d['rejected.robot_state_wrong_size'] == 1
        assert answer(g, (14, 0)) == pytest.approx(periodic, abs=1e-12)
        d = g.diag()
        assert d['state_fallback.phase_out_of_range'] == 2
        assert d['answers.cache'] == 5 and d.get(f'answers.{prediction}', 0) == 0
        assert d['worker_alive'] and d['callback_errors'] == 0


@pytest.mark.parametrize('prediction', ['periodic', 'ensemble'])
def test_without_state_prediction_the_node_does_not_subscribe_to_robot_state(prediction):
    with graph(overrides={'node.prediction': prediction}) as g:
        assert g.node.count_subscribers('robot_state') == 0
        assert len(list(g.node.subscriptions)) == 3      # estimates, walking, touchdowns
        g.set_walking(**GAIT)
        g.probe.robot_states.publish(robot_state(off_gait(g), stamp=now_s(g)))
        z = answer(g, (10, 0))
        d = g.diag()
        assert d['prediction'] == prediction and d['robot_states'] == 0
        assert not any(k.startswith('state_fallback.') and v for k, v in d.items())
        if prediction == 'periodic':
            assert z == pytest.approx(periodic_answer(g), abs=1e-12)
            assert d['answers.cache'] == 1


def test_state_prediction_subscribes_to_the_configured_topic():
    with graph(overrides={'node.prediction': 'state',
                          'node.robot_state_topic': 'controller/state'},
               wait_matched=False) as g:
        assert g.node.count_subscribers('controller/state') == 1
        assert g.node.count_subscribers('robot_state') == 0
        assert len(list(g.node.subscriptions)) == 4


def test_ensemble_prediction_answers_from_the_ensemble_curve():
    with graph(overrides={'node.prediction': 'ensemble'}) as g:
        g.set_walking(**GAIT)
        z = answer(g, (10, 0))          # the warm-up cached this band's curve
        assert g.diag()['last_source'] == 'ensemble'
        expected = Solver(g.node.config).solve_ensemble(MU, SIGMA, g.node.config.walking)
        assert z == pytest.approx(expected.z_exp, abs=1e-9)


def test_a_state_plan_node_warms_the_look_ahead_below_its_sigma_threshold():
    # A warm-up σ below solver.plan_min_sigma gets the periodic answer; the node warms the
    # look-ahead at the threshold instead, so its first state_plan answer builds nothing.
    with graph(overrides={'node.prediction': 'state_plan', 'node.warm_up_sigma': 0.004,
                          'solver.plan_min_sigma': 0.008}) as g:
        config = g.node.config
        assert config.node.warm_up_sigma < config.solver.plan_min_sigma
        predictor = g.node.dispatcher.solver.state_predictor(
            config.walking, config.solver.plan_further_steps)
        assert '_plan_tables' in vars(predictor)     # the look-ahead's tables were built
