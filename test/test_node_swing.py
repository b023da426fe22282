"""Swing heights through real topics: the footstep_risk output, its pairing and its parameters.

With ``solver.swing_heights`` on, every answered estimate gets one
``sensor_msgs/JointState`` on ``footstep_risk`` with the estimate's header; off (the
default) the topic is not even advertised and ``corrected_surface`` is as before.
"""

import dataclasses
import math

import numpy as np
import pytest

from ground_height_corrector.optimize import quantile_nodes
from ground_height_corrector.ros.outputs import RISK_NAMES
from ground_height_corrector.solver import Solver, walking_key
from support.inprocess import graph
from support.messages import MU, estimate, robot_state

pytestmark = [pytest.mark.ros]

CANDIDATES = [0.03, 0.04, 0.05, 0.06]


def test_footstep_risk_paired_by_header_and_consistent():
    with graph(overrides={'solver.swing_heights': CANDIDATES}) as g:
        assert g.node.count_publishers('footstep_risk') == 1
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        stamp = g.send(estimate(variance=0.025 ** 2, stamp=(77, 5), frame='map'))
        out = g.probe.output_for(stamp)
        risk = g.probe.risk_for(stamp)
        assert risk.header.frame_id == 'map' == out.header.frame_id
        assert (risk.header.stamp.sec, risk.header.stamp.nanosec) == (77, 5)
        assert tuple(risk.name) == RISK_NAMES
        values = dict(zip(risk.name, risk.position))
        assert all(math.isfinite(v) for v in values.values()), values
        assert values['swing_height'] in CANDIDATES
        # σ = 25 mm: a toe stub is likely at the nominal swing, so the swing goes up and
        # the predicted risk at (z_exp, h) is below that of trusting μ at the nominal h.
        assert values['swing_height'] > 0.03
        assert values['fall_probability'] < values['fall_probability_at_mu_nominal']
        assert values['expected_cost'] <= values['expected_cost_at_mu_nominal']
        assert out.pose.pose.position.z > MU
        d = g.diag()
        assert d['last_fall_probability'] == pytest.approx(values['fall_probability'])
        # A small σ keeps the nominal swing height.
        stamp = g.send(estimate(variance=0.003 ** 2, stamp=(78, 0), frame='map'))
        assert dict(zip(*(lambda m: (m.name, m.position))(g.probe.risk_for(stamp))))[
            'swing_height'] == 0.03


def pair_choice(solver, state, sigma, walking) -> float:
    """Return the apex h of the look-ahead's best pair (δ, h), walked on the predictor here.

    Every offset of ``solver.plan_offsets`` at every apex (the candidates and h₀), least
    J + price (ties: h₀, then the smallest |δ|), as ``LookAhead`` chooses the pair.
    """
    sol = solver.config.solver
    h0 = walking.swing_height
    apexes = sorted(set(sol.swing_heights) | {h0})
    deltas = [float(d) for d in sol.plan_offsets]
    e, w = quantile_nodes(solver.distribution(sigma), max(2, sol.plan_nodes))
    costs = solver.state_predictor(walking).expected_costs(
        state, MU, deltas * len(apexes), e, w,
        swing_heights=[h for h in apexes for _ in deltas]).reshape(len(apexes), len(deltas))
    total = costs + np.array([sol.swing_cost * abs(h - h0) / 0.01 for h in apexes])[:, None]
    best = total.min()
    ties = [(apexes[a] != h0, abs(deltas[d]), a) for a in range(len(apexes))
            for d in range(len(deltas)) if total[a, d] <= best + 1e-12 * max(1.0, abs(best))]
    return apexes[min(ties)[2]]


def test_look_ahead_answers_carry_the_higher_of_the_pairs_and_the_periodic_swing_height():
    """node.prediction: state_plan with swing heights: ẑ from the state, h chosen for it.

    h is the higher of the look-ahead pair's apex and the periodic surface's choice at
    the look-ahead's ẑ.
    """
    sigma = 0.025
    with graph(overrides={'solver.swing_heights': CANDIDATES, 'node.prediction': 'state_plan',
                          'solver.plan_min_risk': 0.0,
                          'node.robot_state_max_age': 5.0}) as g:
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        config = g.node.config
        state = dataclasses.replace(
            g.node.dispatcher.solver.state_predictor(config.walking).orbit_state(0.0),
            stance_plan=MU, other_plan=MU)
        before = g.diag()['robot_states']
        g.probe.robot_states.publish(
            robot_state(state, stamp=1e-9 * g.node.get_clock().now().nanoseconds))
        g.wait_counter('robot_states', before + 1)
        stamp = g.send(estimate(variance=sigma ** 2, stamp=(90, 0)))
        out = g.probe.output_for(stamp)
        values = dict(zip(*(lambda m: (m.name, m.position))(g.probe.risk_for(stamp))))
        assert g.diag()['answers.state_plan'] == 1
        solver = Solver(config)
        expected = solver.solve_from_state_plan(MU, sigma, config.walking, state)
        assert expected.source == 'state_plan' and expected.swing_height in CANDIDATES
        assert out.pose.pose.position.z == pytest.approx(expected.z_exp, abs=1e-9)
        assert values['swing_height'] == expected.swing_height
        assert values['fall_probability'] == pytest.approx(expected.fall_probability)
        assert all(math.isfinite(v) for v in values.values()), values
        # h: the higher of the pair's and the periodic surface's choice at this ẑ.
        curve = solver.peek_curve(walking_key(config.walking))
        periodic, _, _ = solver.choose_swing_at(solver.distribution(sigma), expected.offset,
                                                solver.swing_surface(curve), curve)
        pair = pair_choice(solver, state, sigma, config.walking)
        assert expected.swing_height >= pair and expected.swing_height >= periodic - 1e-12
        assert expected.swing_height == pytest.approx(max(pair, periodic), abs=1e-12)
        assert expected.swing_height > 0.03       # the periodic surface raises it at σ = 25 mm


def test_footstep_risk_off_by_default():
    with graph() as g:
        stamp = g.send(estimate(stamp=(3, 0)))
        g.probe.output_for(stamp)
        assert g.node.count_publishers('footstep_risk') == 0
        assert g.probe.risks == []


@pytest.mark.parametrize('value, match', [([0.03, 0.7], 'must be <= 0.5'),
                                          ([0.03, 0.0], 'must be > 0'),
                                          (['high'], 'expected a number')])
def test_swing_heights_validated_at_start(value, match):
    from ground_height_corrector.node import StartupError
    with pytest.raises(StartupError, match=match):
        with graph(overrides={'solver.swing_heights': value}):
            pass
