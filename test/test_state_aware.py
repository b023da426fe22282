"""State-aware prediction: the robot-state contract, K from a state, solver entries."""

import dataclasses
import math

import numpy as np
import pytest

from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.robot_state import REASONS, RobotState, validate
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.model.state_aware import (
    StatePredictor)
from ground_height_corrector.sim.plant import Mismatch, WalkingPlant
from ground_height_corrector.optimize import quantile_nodes
from ground_height_corrector.solver import Solver, walking_key

pytestmark = pytest.mark.slow

Z = np.round(np.arange(-40, 41, 2) * 1e-3, 6)     # z̃ grid [m], 2 mm apart


@pytest.fixture(scope='module')
def config():
    # The look-ahead's own answers without its risk gate, which would hand the calm orbit
    # states used here to the periodic answer (the gate has a test of its own).
    return load_config().replace(indicator={'fall_penalty': 1000.0},
                                 solver={'plan_min_risk': 0.0})


@pytest.fixture(scope='module')
def scenario(config):
    return Scenario(config)


@pytest.fixture(scope='module')
def predictor(scenario):
    return StatePredictor(scenario)


@pytest.fixture(scope='module')
def periodic_k(predictor):
    return predictor.cost(predictor.orbit_state(0.0), Z, parallel=False)[0]


def test_periodic_state_reproduces_todays_curve(scenario, predictor, config):
    """From the periodic state at phase 0 the K curve is the Scenario's (the convention check)."""
    k_today, raw_today = scenario.cost(Z, parallel=False)
    for further in (2, 3):
        p = StatePredictor(scenario, further)
        k, raw = p.cost(p.orbit_state(0.0), Z, parallel=True)
        np.testing.assert_allclose(k, k_today, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(raw['fell'], raw_today['fell'])


@pytest.mark.parametrize('phase', [0.1, 0.3, 0.66, 0.75])
def test_orbit_states_at_any_phase_predict_the_same(predictor, periodic_k, phase):
    # On the periodic orbit the phase only moves the start: before the plate switch and in
    # double support (then the foothold after the next one is the changed one) K is the same.
    state = predictor.orbit_state(phase)
    assert state.phase == pytest.approx(phase, abs=predictor.dt)
    k, _ = predictor.cost(state, Z, parallel=False)
    np.testing.assert_allclose(k, periodic_k, rtol=0, atol=1e-12)


def test_past_the_plate_switch_the_lowered_swing_foot_stubs_earlier(predictor, periodic_k):
    """After mid-swing the foot descends: a high foothold stubs it from a smaller z̃."""
    k, raw = predictor.cost(predictor.orbit_state(0.55), Z, parallel=False)
    ec = Z > 0
    first_stub_now = Z[ec][np.argmax(raw['fell'][ec] > 0)]
    first_stub_periodic = Z[ec][np.argmax(periodic_k[ec] >= 1000.0)]
    assert first_stub_now < first_stub_periodic
    assert raw['fall_reason'][Z == first_stub_now][0] == 2        # toe stub


def test_a_raised_robot_on_raised_ground_is_the_same_robot(predictor, periodic_k):
    # Vertical shift: z_FoR, both contact heights and the changed ground all +5 mm is the
    # periodic gait again, so K(z̃ + 5 mm) = K_periodic(z̃) — a flipped sign of z or of the
    # heights would shift the curve by 10 mm instead.
    shift = 0.005
    state = predictor.orbit_state(0.0)
    raised = dataclasses.replace(state, z=state.z + shift, stance_height=shift,
                                 other_height=shift)
    k, _ = predictor.cost(raised, Z + shift, parallel=False)
    np.testing.assert_allclose(k, periodic_k, rtol=0, atol=1e-12)
    k_raised_only_z, _ = predictor.cost(dataclasses.replace(state, z=state.z + shift), Z,
                                        parallel=False)
    assert not np.allclose(k_raised_only_z, periodic_k)


def test_pitched_forward_makes_late_contacts_costlier(predictor, periodic_k):
    # φ > 0 is forward: a late contact pitches the robot further forward, an early one
    # tilts it back, so a forward-pitched start raises K on the LC side and lowers it on the
    # EC side, and a backward-pitched start does the opposite.
    state = predictor.orbit_state(0.0)
    lc = (Z < -0.008) & (periodic_k < 1000)
    ec = (Z > 0.008) & (periodic_k < 1000)
    forward, _ = predictor.cost(dataclasses.replace(state, phi=state.phi + 0.02), Z,
                                parallel=False)
    backward, _ = predictor.cost(dataclasses.replace(state, phi=state.phi - 0.02), Z,
                                 parallel=False)
    assert np.all(forward[lc] > periodic_k[lc]) and np.all(backward[lc] < periodic_k[lc])
    assert np.all(forward[ec] < periodic_k[ec]) and np.all(backward[ec] > periodic_k[ec])


def test_a_state_about_to_fall_costs_the_fall_everywhere(predictor):
    state = dataclasses.replace(predictor.orbit_state(0.0), phi=0.15, phi_rate=1.5)
    k, raw = predictor.cost(state, Z, parallel=False)
    assert np.all(raw['fell'] > 0) and np.all(k == 1000.0)


def test_a_foothold_planned_low_is_not_a_toe_stub(predictor):
    # Walking the plan: the swing apex is h above the higher planned foothold, so a
    # foothold planned 20 mm below the stance foot but really level with it (z̃ = +20 mm)
    # is passed at the full swing height, while on the flat plan z̃ = +26 mm stubs the toe.
    state = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)
    z = np.array([0.026])
    _, flat = predictor.cost(state, z, parallel=False)
    _, low = predictor.cost(state, z, parallel=False, next_plan=-0.02)
    assert flat['fell'][0] and flat['fall_reason'][0] == 2
    assert low['fall_reason'][0] != 2
    # A level plan is the flat plan exactly.
    k_level, _ = predictor.cost(state, Z, parallel=False, next_plan=0.0)
    k_flat, _ = predictor.cost(dataclasses.replace(state, stance_plan=None, other_plan=None),
                               Z, parallel=False)
    np.testing.assert_array_equal(k_level, k_flat)


def test_the_plants_state_predicts_its_next_step(config):
    # With plant = model, the prediction from ``WalkingPlant.robot_state`` at the realised
    # z̃ (walking its plan) falls exactly when the plant falls, step by step.
    base = load_config()
    rng = np.random.default_rng(3)
    heights = np.zeros(60)
    plant = WalkingPlant(Mismatch.parse('none').apply(base), heights)
    predictor = StatePredictor(Scenario(base), further_steps=0)
    agree, falls = 0, 0
    for _ in range(50):
        planned = float(rng.normal(0.0, 0.02))
        state = plant.robot_state()
        _, raw = predictor.cost(state, np.array([-planned]), parallel=False, next_plan=planned)
        record = plant.walk(planned)
        falls += record.fell
        agree += bool(raw['fell'][0]) == record.fell
    assert falls >= 2 and agree == 50


def _limits():
    return load_config().falls


@pytest.mark.parametrize('change, reason', [
    (dict(phi=math.nan), 'non_finite'),
    (dict(z_rate=math.inf), 'non_finite'),
    (dict(stance_plan=0.0), 'plan_incomplete'),
    (dict(phi=-0.25), 'tilt'),
    (dict(z=0.6), 'diverged'),
    (dict(phi_rate=25.0), 'diverged'),
    (dict(phase=0.8), 'phase_out_of_range'),
    (dict(phase=-0.01), 'phase_out_of_range'),
    (dict(other_height=0.2), 'height_out_of_range'),
    (dict(stance_plan=0.0, other_plan=0.3), 'height_out_of_range'),
    (dict(stance_foot='middle'), 'stance_foot'),
    (dict(stamp=9.0), 'stale'),
    (dict(stamp=11.0), 'future_stamp'),
])
def test_validation_reasons(change, reason):
    good = RobotState(-0.006, 0.0, 0.01, 0.0, 0.1, 'right', 0.0, 0.0, stamp=9.95)
    assert validate(good, 0.8, _limits(), 0.15, now=10.0, max_age=0.5) is None
    bad = dataclasses.replace(good, **change)
    assert validate(bad, 0.8, _limits(), 0.15, now=10.0, max_age=0.5) == reason
    assert reason in REASONS
    assert validate(None, 0.8, _limits(), 0.15) == 'missing'


def test_invalid_state_gets_the_periodic_answer_counted(config):
    solver = Solver(config, num_threads=1)
    periodic = solver.solve(0.05, 0.01)
    # A state without its footholds' plans is valid, but the look-ahead walks the plan.
    for state, reason in ((None, 'missing'),
                          (RobotState(0.0, 0.0, 0.3, 0.0, 0.0), 'tilt'),
                          (RobotState(0.0, 0.0, 0.0, 0.0, 0.0), 'no_plan')):
        answer = solver.solve_from_state_plan(0.05, 0.01, state=state)
        assert answer.state_rejected == reason
        assert answer.z_exp == periodic.z_exp and answer.source == 'cache'
    assert solver.state_rejections == {'missing': 1, 'tilt': 1, 'no_plan': 1}
    with_plan = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, stance_plan=0.0, other_plan=0.0)
    assert solver.validate_state(with_plan) is None


def test_state_plan_answers(config):
    solver = Solver(config, num_threads=2)
    state = dataclasses.replace(solver.state_predictor().orbit_state(0.0), stance_plan=0.0,
                                other_plan=0.0)
    answer = solver.solve_from_state_plan(0.05, 0.02, state=state)
    # Planning a foothold higher lifts the swing apex with it (the EC toe-stub cliff
    # moves along), so on its own plan the model favours a clear overestimate.
    assert answer.source == 'state_plan' and answer.offset in config.solver.plan_offsets
    assert answer.offset > 0.0
    # Weighing the tails more (eight nodes reach ±1.5 σ, five ±1.3 σ) asks for more.
    eight = Solver(config.replace(solver={'plan_nodes': 8}), num_threads=2)
    assert eight.solve_from_state_plan(0.05, 0.02, state=state).offset > answer.offset
    # The candidates and nodes are the configuration's.
    narrow = Solver(config.replace(solver={'plan_offsets': [0.0, 0.003], 'plan_nodes': 4}),
                    num_threads=2).solve_from_state_plan(0.05, 0.02, state=state)
    assert narrow.offset in (0.0, 0.003) and narrow.simulated == 2 * 4
    # The look-ahead's horizon is solver.plan_further_steps.
    for further in (1, 3):
        own = Solver(config.replace(solver={'plan_further_steps': further}), num_threads=2)
        own.solve_from_state_plan(0.05, 0.02, state=state)
        assert own.state_predictor(further_steps=further).further_steps == further
        assert [key[1] for key in own.look_ahead._predictors] == [further]


@pytest.mark.parametrize('swing', [False, True])
def test_the_look_ahead_answers_only_where_it_sees_a_risk_at_mu(config, swing):
    """``solver.plan_min_risk``: the look-ahead answers only where it sees a risk at μ.

    A calm state (planning at μ falls on no node) gets the periodic answer; one where μ
    falls on a node gets the look-ahead's, as without the gate.
    """
    extra = {'swing_heights': [0.03, 0.04, 0.05, 0.06]} if swing else {}
    open_ = Solver(config.replace(solver={'plan_min_risk': 0.0, **extra}), num_threads=2)
    gated = Solver(config.replace(solver={'plan_min_risk': 0.1, **extra}), num_threads=2)
    predictor = open_.state_predictor(further_steps=config.solver.plan_further_steps)
    state = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)

    def risk_at_mu(sigma):
        e, w = quantile_nodes(open_.distribution(sigma), config.solver.plan_nodes)
        return predictor.expected_costs(state, 0.05, [0.0], e, w, with_falls=True)[1][0]

    calm, risky = 0.012, 0.02          # σ at which μ falls on none / one of the five nodes
    assert risk_at_mu(calm) == 0.0 and risk_at_mu(risky) == pytest.approx(0.2)
    periodic = gated.solve(0.05, calm)
    answer = gated.solve_from_state_plan(0.05, calm, state=state)
    assert answer.source == 'cache' and answer.z_exp == periodic.z_exp
    assert answer.swing_height == periodic.swing_height or not swing
    # A calm state costs one candidate's lanes (δ = 0) and the cached periodic answer.
    assert answer.simulated == config.solver.plan_nodes
    assert gated.plan_calm == 1
    looked = gated.solve_from_state_plan(0.05, risky, state=state)
    expected = open_.solve_from_state_plan(0.05, risky, state=state)
    assert looked.source == 'state_plan' and looked.z_exp == expected.z_exp
    assert looked.swing_height == expected.swing_height or not swing
    # The probe's lanes are spliced into the batch, not walked again: the same risks, and
    # as many lanes as the ungated look-ahead (with swing heights the count also holds the
    # periodic surface, simulated once per solver: not comparable here).
    for name in ('expected_cost', 'fall_probability', 'expected_cost_at_mu',
                 'fall_probability_at_mu'):
        a, b = getattr(looked, name), getattr(expected, name)
        assert a == b or (math.isnan(a) and math.isnan(b)), name
    assert looked.simulated == expected.simulated or swing
    # "At least": a threshold equal to the risk still looks ahead, one above it does not.
    at = Solver(config.replace(solver={'plan_min_risk': 0.2, **extra}), num_threads=2)
    assert at.solve_from_state_plan(0.05, risky, state=state).source == 'state_plan'
    above = Solver(config.replace(solver={'plan_min_risk': 0.21, **extra}), num_threads=2)
    assert above.solve_from_state_plan(0.05, risky, state=state).source != 'state_plan'
    assert open_.plan_calm == 0


@pytest.mark.parametrize('phase, stance_plan, mu', [(0.0, 0.0, 0.03), (0.3, 0.02, 0.03),
                                                    (0.7, -0.01, 0.03), (0.2, 0.0, 0.0)])
def test_the_look_ahead_batch_is_the_candidates_runs_bit_for_bit(
        predictor, phase, stance_plan, mu):
    """One batch for all candidates (own table, prefix and lanes per unit) = one run each."""
    # mu = 0 on a level stance plan: candidate 0 walks the flat plan (the flat table's rows).
    state = dataclasses.replace(predictor.orbit_state(phase), phi_rate=0.1,
                                stance_plan=stance_plan, other_plan=0.0)
    candidates = (0.0, 0.009, 0.03)
    nodes = np.linspace(-0.02, 0.02, 11)        # 11 lanes: one padded chunk per candidate
    batch = predictor.plan_batch(state, mu, candidates, nodes, parallel=True, n_threads=2)
    for delta, raw in zip(candidates, batch):
        _, alone = predictor.cost(state, nodes - delta, parallel=False, next_plan=mu + delta)
        for name in alone:
            np.testing.assert_array_equal(raw[name], alone[name], err_msg=name)
    weights = np.full(nodes.size, 1.0 / nodes.size)
    costs = predictor.expected_costs(state, mu, candidates, nodes, weights)
    for delta, j in zip(candidates, costs):
        k, _ = predictor.cost(state, nodes - delta, next_plan=mu + delta)
        assert j == float(np.dot(weights, k))


@pytest.mark.parametrize('phase, stance_plan', [(0.0, 0.0), (0.3, 0.02), (0.7, -0.01)])
def test_the_look_ahead_walks_each_candidates_own_swing_apex_bit_for_bit(
        predictor, phase, stance_plan):
    """plan_batch with swing heights = one run per (δ, h); h₀ everywhere = without them."""
    state = dataclasses.replace(predictor.orbit_state(phase), phi_rate=0.1,
                                stance_plan=stance_plan, other_plan=0.0)
    candidates = (0.0, 0.009, 0.03, 0.0, 0.009)
    apexes = (0.03, 0.03, 0.05, 0.05, 0.04)
    nodes = np.linspace(-0.03, 0.04, 11)
    batch = predictor.plan_batch(state, 0.03, candidates, nodes, n_threads=2,
                                 swing_heights=apexes)
    for delta, h, raw in zip(candidates, apexes, batch):
        _, alone = predictor.cost(state, nodes - delta, parallel=False, next_plan=0.03 + delta,
                                  swing_height=h)
        for name in alone:
            np.testing.assert_array_equal(raw[name], alone[name], err_msg=name)
    nominal = predictor.plan_batch(state, 0.03, candidates, nodes, n_threads=2,
                                   swing_heights=(0.03,) * len(candidates))
    plain = predictor.plan_batch(state, 0.03, candidates, nodes, n_threads=2)
    for a, b in zip(nominal, plain):
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    with pytest.raises(ValueError, match='one swing height per candidate'):
        predictor.plan_batch(state, 0.03, candidates, nodes, swing_heights=(0.03,))


def test_a_higher_swing_apex_lifts_only_that_swing_and_clears_the_plate(predictor):
    """Signs: a raised apex lifts only that swing, and clears a plate it stubbed at 3 cm.

    The swing foot is higher in that swing's rows (2 cm at the apex for 5 cm against
    3 cm), no row outside them changes, and an early contact of +30 mm that stubs the
    toe at the nominal 3 cm walks on at 5 cm.
    """
    from ground_height_corrector.model.pattern import F0Z, F1Z
    state = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)
    n0 = predictor.phase_sample(state.phase)
    c = predictor.changed_foothold(n0)
    lo, hi = predictor.rows_read(n0, c)
    nominal = predictor.table_for(None, n0, c)
    raised = predictor.table_for(None, n0, c, swing_height=0.05)
    assert predictor.table_for(None, n0, c, swing_height=0.03) is predictor.table
    swing_lo, swing_hi = predictor.swing_rows(c)
    outside = np.r_[lo:max(lo, swing_lo), min(hi, swing_hi):hi]
    np.testing.assert_array_equal(raised[outside], nominal[outside])
    feet = raised[swing_lo:swing_hi, [F0Z, F1Z]] - nominal[swing_lo:swing_hi, [F0Z, F1Z]]
    assert feet.min() >= -1e-12          # no foot goes lower
    mid = (swing_lo + swing_hi) // 2     # the apex: h − h₀ = 2 cm higher at mid swing
    assert feet[mid - swing_lo].max() == pytest.approx(0.02, abs=1e-3)
    # The toe-stub cliff is about +25 mm at 3 cm and about +45 mm at 5 cm.
    _, low = predictor.cost(state, np.array([0.03]), parallel=False)
    _, high = predictor.cost(state, np.array([0.03]), parallel=False, swing_height=0.05)
    assert low['fell'][0] and int(low['fall_reason'][0]) == 2        # toe_stub
    assert not high['fell'][0]


def test_the_look_ahead_over_offsets_and_swing_heights(config):
    """The pair (δ, h) of least J + price by brute force; h raised to the periodic choice."""
    heights = [0.03, 0.04, 0.05, 0.06]
    pairs = Solver(config.replace(solver={'swing_heights': heights, 'plan_min_risk': 0.0}),
                   num_threads=2)
    plain = Solver(config.replace(solver={'plan_min_risk': 0.0}), num_threads=2)
    predictor = pairs.state_predictor(further_steps=config.solver.plan_further_steps)
    state = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)
    candidates = config.solver.plan_offsets
    raised = 0
    for sigma in (0.01, 0.02, 0.03):
        answer = pairs.solve_from_state_plan(0.05, sigma, state=state)
        assert answer.source == 'state_plan' and answer.swing_height in heights
        assert answer.simulated >= len(heights) * len(candidates) * config.solver.plan_nodes
        e, w = quantile_nodes(pairs.distribution(sigma), config.solver.plan_nodes)
        best, table = None, {}
        for h in heights:
            j, p = predictor.expected_costs(state, 0.05, candidates, e, w, with_falls=True,
                                            swing_heights=[h] * len(candidates))
            if h == 0.03:
                at_mu = (j[0], p[0])
            for delta, jd, pd in zip(candidates, j, p):
                table[delta, h] = (jd, pd)
                rank = (jd + config.solver.swing_cost * abs(h - 0.03) / 0.01, h != 0.03,
                        abs(delta))
                if best is None or rank < best[0]:
                    best = (rank, delta, h)
        # ẑ is the best pair's; h is at least the pair's, and exactly the higher of it and
        # the periodic surface's choice at that ẑ (the tails the five nodes do not see).
        assert answer.offset == best[1] and answer.swing_height >= best[2]
        curve = pairs.peek_curve(walking_key(config.walking))
        h_tails = pairs.choose_swing_at(pairs.distribution(sigma), answer.offset,
                                        pairs.swing_surface(curve), curve)[0]
        assert answer.swing_height == max(best[2], h_tails)
        raised += answer.swing_height > best[2]
        # The risks are the look-ahead's own, at (δ, h) and at (μ, h₀).
        assert (answer.expected_cost, answer.fall_probability) == table[answer.offset,
                                                                        answer.swing_height]
        assert (answer.expected_cost_at_mu, answer.fall_probability_at_mu) == at_mu
    # A prohibitive price: the nominal apex and the plain look-ahead's offset.
    dear = Solver(config.replace(solver={'swing_heights': heights, 'swing_cost': 1e6,
                                         'plan_min_risk': 0.0}), num_threads=2)
    for sigma in (0.01, 0.03):
        answer = dear.solve_from_state_plan(0.05, sigma, state=state)
        assert answer.swing_height == 0.03
        assert answer.offset == plain.solve_from_state_plan(0.05, sigma, state=state).offset


def test_choose_swing_at_the_eq5_offset_is_plan_mode(config):
    """At eq. 5's own ẑ, choose_swing_at and plan-mode choose_swing agree."""
    solver = Solver(config.replace(solver={'swing_heights': [0.03, 0.04, 0.05, 0.06]}),
                    num_threads=2)
    for sigma in (0.01, 0.025):
        answer = solver.solve(0.0, sigma)
        surface = solver.swing_surface(answer.curve)
        h, cost, p_fall = solver.choose_swing_at(solver.distribution(sigma), answer.offset,
                                                 surface, answer.curve)
        assert h == answer.swing_height
        assert cost == pytest.approx(answer.swing_expected_cost, rel=1e-9, abs=1e-12)
        assert p_fall == pytest.approx(answer.swing_fall_probability, abs=1e-12)
