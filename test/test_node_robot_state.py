"""The robot_state input through real topics: which K the node's answers come from.

In-process (``support.inprocess``): the probe publishes walking parameters, robot
states (std_msgs/Float64MultiArray, labelled) and estimates, and reads the answers
and the node's diagnostics. The message check and the dispatcher's choice without
ROS: ``test_robot_state_input.py``.
"""

import dataclasses
import time

import pytest

from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.solver import Solver, walking_key
from support.inprocess import graph
from support.messages import MU, SIGMA, estimate, robot_state

pytestmark = [pytest.mark.ros]

GAIT = dict(step_length=0.35, step_duration=0.8, swing_height=0.03)


def off_gait(g, **fields) -> RobotState:
    """Return a state well off the periodic gait (pitched forward, rotating) at phase 0.

    With its footholds' plans (what the look-ahead walks) unless ``fields`` say otherwise.
    """
    orbit = g.node.dispatcher.solver.state_predictor(g.node.config.walking).orbit_state(0.0)
    fields = {'stance_plan': MU - 0.01, 'other_plan': MU - 0.02, **fields}
    return dataclasses.replace(orbit, phi=orbit.phi + 0.03, phi_rate=orbit.phi_rate + 0.2,
                               **fields)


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


def fallbacks(g) -> dict:
    return {k: v for k, v in g.diag().items() if k.startswith('state_fallback.') and v}


def state_absent(g) -> int:
    return g.node.stats.snapshot().get('state_absent', 0)


@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_a_valid_state_is_answered_with_the_look_ahead_from_it(prediction):
    # Without the risk gate, which may answer this state periodically (its own test below).
    with graph(overrides={'node.prediction': prediction, 'solver.plan_min_risk': 0.0,
                          'node.robot_state_max_age': 5.0}) as g:
        assert g.node.count_subscribers('robot_state') == 1
        g.set_walking(**GAIT)
        warnings = g.record_warnings()
        state = off_gait(g)
        send_state(g, state, stamp=now_s(g))
        z = answer(g, (10, 0))
        d = g.diag()
        assert d['prediction'] == prediction and d['answers.state_plan'] == 1
        assert d['last_source'] == 'state_plan' and d.get('answers.cache', 0) == 0
        assert fallbacks(g) == {} and state_absent(g) == 0 and warnings == []
        expected = Solver(g.node.config).solve_from_state_plan(MU, SIGMA,
                                                               g.node.config.walking, state)
        assert expected.source == 'state_plan'
        assert z == pytest.approx(expected.z_exp, abs=1e-9)
        assert abs(z - periodic_answer(g)) > 1e-4         # not the periodic answer


def test_state_plan_answers_a_calm_state_periodically_and_counts_it():
    """solver.plan_min_risk: no error node falls at μ from the orbit → the periodic answer."""
    with graph(overrides={'node.prediction': 'state_plan', 'node.robot_state_max_age': 5.0,
                          'solver.plan_min_risk': 0.1}) as g:
        g.set_walking(**GAIT)
        orbit = g.node.dispatcher.solver.state_predictor(
            g.node.config.walking, g.node.config.solver.plan_further_steps).orbit_state(0.0)
        state = dataclasses.replace(orbit, stance_plan=0.0, other_plan=0.0)
        before = g.diag()['plan_calm']          # the warm-up's look-ahead may be one
        send_state(g, state, stamp=now_s(g))
        z = answer(g, (10, 0))
        expected = Solver(g.node.config).solve_from_state_plan(MU, SIGMA,
                                                               g.node.config.walking, state)
        assert expected.source in ('cache', 'simulated')
        assert z == pytest.approx(expected.z_exp, abs=1e-9)
        assert z == pytest.approx(periodic_answer(g), abs=1e-12)
        d = g.diag()
        assert d['plan_calm'] == before + 1 and d.get('answers.state_plan', 0) == 0
        assert fallbacks(g) == {}              # a usable state, answered periodically
        # Pitched and rotating forward: μ falls on the nodes, so the look-ahead answers.
        tipping = dataclasses.replace(state, phi=orbit.phi + 0.08, phi_rate=orbit.phi_rate + 0.5)
        send_state(g, tipping, stamp=now_s(g))
        answer(g, (11, 0))
        d = g.diag()
        assert d['plan_calm'] == before + 1 and d['answers.state_plan'] == 1
        assert d['last_source'] == 'state_plan'


@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_stale_implausible_missing_or_unreadable_states_get_the_periodic_answer(prediction):
    with graph(overrides={'node.prediction': prediction, 'solver.plan_min_risk': 0.0,
                          'node.robot_state_max_age': 2.0}) as g:
        g.set_walking(**GAIT)
        periodic = periodic_answer(g)
        assert answer(g, (10, 0)) == pytest.approx(periodic, abs=1e-12)    # none sent yet
        if prediction == 'auto':          # a robot that publishes no state: not a fault
            assert state_absent(g) == 1 and fallbacks(g) == {}
        else:
            assert state_absent(g) == 0 and fallbacks(g) == {'state_fallback.missing': 1}
        counted = fallbacks(g)
        state = off_gait(g)
        for stamp, sent, reason in [
                ((11, 0), (state, now_s(g) - 10.0), 'stale'),             # measured 10 s ago
                ((12, 0), (dataclasses.replace(state, phi=0.5), now_s(g)), 'tilt'),   # fallen
                ((13, 0), (off_gait(g, stance_plan=None, other_plan=None), now_s(g)),
                 'no_plan'),                              # nothing to look ahead on
                ((14, 0), (dataclasses.replace(state, phase=5.0), now_s(g)),
                 'phase_out_of_range')]:
            send_state(g, sent[0], stamp=sent[1])
            assert answer(g, stamp) == pytest.approx(periodic, abs=1e-12), reason
            counted[f'state_fallback.{reason}'] = 1
            assert fallbacks(g) == counted
        # An unreadable message is counted and ignored: the last readable state (phase out
        # of range) stays the newest.
        send_state(g, None, labels=['z', 'phi'], data=[0.0, 0.0])
        send_state(g, None, labels=['z'], data=[0.0, 1.0])
        d = g.diag()
        assert d['rejected.robot_state_missing_label'] == 1
        assert d['rejected.robot_state_wrong_size'] == 1
        assert answer(g, (15, 0)) == pytest.approx(periodic, abs=1e-12)
        d = g.diag()
        assert d['state_fallback.phase_out_of_range'] == 2
        assert d['answers.cache'] == 6 and d.get('answers.state_plan', 0) == 0
        assert d['worker_alive'] and d['callback_errors'] == 0
        assert state_absent(g) == (1 if prediction == 'auto' else 0)
        # A valid state again: the look-ahead answers.
        send_state(g, state, stamp=now_s(g))
        answer(g, (16, 0))
        assert g.diag()['answers.state_plan'] == 1


def test_auto_looks_ahead_until_the_state_goes_stale_or_tilts_then_warns_once_per_period():
    with graph(overrides={'solver.plan_min_risk': 0.0, 'node.robot_state_max_age': 1.0,
                          'node.warn_rate_limit': 60.0}) as g:
        assert g.node.config.node.prediction == 'auto'           # the default
        g.set_walking(**GAIT)
        warnings = g.record_warnings()
        periodic = periodic_answer(g)
        state = off_gait(g)
        send_state(g, state, stamp=now_s(g))
        looked_ahead = answer(g, (10, 0))
        assert g.diag()['last_source'] == 'state_plan' and warnings == []
        assert abs(looked_ahead - periodic) > 1e-4
        time.sleep(1.2)                              # no newer state: older than 1 s now
        for i in range(3):
            assert answer(g, (11, i)) == pytest.approx(periodic, abs=1e-12)
        d = g.diag()
        assert fallbacks(g) == {'state_fallback.stale': 3} and d['answers.state_plan'] == 1
        assert [key for key, _ in warnings] == ['state_fallback.stale']      # once in 60 s
        assert 'node.robot_state_max_age' in warnings[0][1]
        tilted = dataclasses.replace(state, phi=g.node.config.falls.phi_limit + 0.01)
        send_state(g, tilted, stamp=now_s(g))
        for i in range(3):
            assert answer(g, (12, i)) == pytest.approx(periodic, abs=1e-12)
        assert fallbacks(g) == {'state_fallback.stale': 3, 'state_fallback.tilt': 3}
        assert [key for key, _ in warnings] == ['state_fallback.stale', 'state_fallback.tilt']
        assert 'falls.phi_limit' in warnings[1][1]
        assert g.diag()['answers.cache'] == 6 and state_absent(g) == 0
        # Fresh and upright again: the look-ahead answers, nothing more is warned.
        send_state(g, state, stamp=now_s(g))
        assert answer(g, (13, 0)) == pytest.approx(looked_ahead, abs=1e-9)
        assert g.diag()['answers.state_plan'] == 2 and len(warnings) == 2


def test_periodic_prediction_does_not_subscribe_to_robot_state():
    with graph(overrides={'node.prediction': 'periodic'}) as g:
        assert g.node.count_subscribers('robot_state') == 0
        assert len(list(g.node.subscriptions)) == 3      # estimates, walking, touchdowns
        # The look-ahead was not warmed: no state predictor was built.
        assert not g.node.dispatcher.solver.look_ahead._predictors
        g.set_walking(**GAIT)
        warnings = g.record_warnings()
        g.probe.robot_states.publish(robot_state(off_gait(g), stamp=now_s(g)))
        z = answer(g, (10, 0))
        d = g.diag()
        assert d['prediction'] == 'periodic' and d['robot_states'] == 0
        assert fallbacks(g) == {} and state_absent(g) == 0 and warnings == []
        assert z == pytest.approx(periodic_answer(g), abs=1e-12)
        assert d['answers.cache'] == 1 and d['last_source'] == 'cache'


@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_state_predictions_subscribe_to_the_configured_topic(prediction):
    with graph(overrides={'node.prediction': prediction,
                          'node.robot_state_topic': 'controller/state'},
               wait_matched=False) as g:
        assert g.node.count_subscribers('controller/state') == 1
        assert g.node.count_subscribers('robot_state') == 0
        assert len(list(g.node.subscriptions)) == 4


@pytest.mark.parametrize('prediction', ['auto', 'state_plan'])
def test_a_state_prediction_node_warms_the_whole_look_ahead_batch(prediction):
    # The risk gate would answer the warm-up's orbit state periodically; the warm-up
    # walks the batch past it, so the first look-ahead answer builds nothing.
    with graph(overrides={'node.prediction': prediction}) as g:
        config = g.node.config
        assert config.solver.plan_min_risk > 0.0
        predictor = g.node.dispatcher.solver.state_predictor(
            config.walking, config.solver.plan_further_steps)
        assert '_plan_tables' in vars(predictor)     # the look-ahead's tables were built
        assert g.diag()['plan_calm'] == 0           # not stopped at the gate
