"""Solver: K-curve cache, grid extension, fallbacks (no ROS)."""

import math

import numpy as np
import pytest

from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.runtime.stats import LatencyStats
from ground_height_corrector.solver import KCurve, Solver, walking_key


@pytest.fixture()
def solver():
    return Solver(load_config())


WALK = {'step_length': 0.3, 'step_duration': 0.8, 'swing_height': 0.03,
        'double_support_ratio': 0.2}


def test_zero_sigma_returns_mu_without_simulating(solver):
    solution = solver.solve(0.2, 0.0)
    assert solution.z_exp == 0.2 and solution.simulated == 0 and solution.source == 'mu'
    assert solver.cache_misses == 0


def test_unchanged_walking_parameters_hit_the_cache(solver):
    first = solver.solve(0.1, 0.01, WALK)
    assert first.source == 'simulated' and first.simulated == solver.grid_points
    second = solver.solve(0.5, 0.008, WALK)
    assert second.source == 'cache' and second.simulated == 0
    assert solver.cache_hits == 1
    # Same curve, same p: the offset does not depend on μ.
    third = solver.solve(0.7, 0.01, WALK)
    assert third.offset == pytest.approx(first.offset, abs=1e-12)


def test_larger_sigma_extends_the_grid_with_the_same_curve(solver):
    solver.solve(0.0, 0.005, WALK)
    curve = solver._cached_curve(walking_key(WALK))
    extended = solver.solve(0.0, 0.006, WALK)
    assert extended.source == 'extended'
    assert 0 < extended.simulated < solver.grid_points
    new = extended.curve
    assert new.half_width >= solver.half_width(0.006) - 1e-12
    np.testing.assert_allclose(np.diff(new.z), curve.spacing, rtol=1e-9)
    # The extension equals simulating the whole union grid afresh.
    scenario = Scenario(load_config().replace(walking=WALK))
    k, _ = scenario.cost(new.z)
    np.testing.assert_allclose(new.k, k, rtol=1e-12, atol=1e-15)


def test_much_larger_sigma_resimulates_instead_of_extending(solver):
    solver.solve(0.0, 0.005, WALK)
    wide = solver.solve(0.0, 0.02, WALK)
    assert wide.source == 'simulated' and wide.simulated == solver.grid_points


def test_sigma_beyond_the_largest_grid_is_still_answered(solver):
    """Answer a p wider than ±max_half_width: K is the fall cost beyond the grid."""
    sigma = 0.05                               # needs ±0.3 m, the grid stops at ±0.15 m
    solution = solver.solve(0.1, sigma, WALK)
    assert solution.curve.half_width == pytest.approx(solver.config.solver.max_half_width)
    assert solution.curve.k[0] == solution.curve.k[-1] == solver.config.indicator.fall_penalty
    assert np.isfinite(solution.z_exp) and abs(solution.offset) <= 3 * sigma
    assert solver.solve_cached(0.1, sigma, WALK).z_exp == pytest.approx(solution.z_exp)


def test_fallback_order(solver):
    other = dict(WALK, step_length=0.41)
    assert solver.fallback(0.1, 0.01, other).source == 'mu'
    solver.solve(0.1, 0.005, other)
    cached = solver.fallback(0.2, 0.005, other)
    assert cached.source == 'cache' and cached.offset > 0.0
    # σ beyond the cached span: no curve answer, μ plus the last offset instead.
    wide = solver.fallback(0.2, 0.05, other)
    assert wide.source == 'last_offset' and wide.offset == pytest.approx(cached.offset)
    assert solver.solve_cached(0.2, 0.05, other) is None


def test_cache_is_bounded():
    config = load_config().replace(node={'cache_size': 2})
    solver = Solver(config)
    for s in (0.3, 0.32, 0.34):
        solver.solve(0.0, 0.004, dict(WALK, step_length=s))
    assert len(solver.cache.curves) == 2
    assert solver._cached_curve(walking_key(dict(WALK, step_length=0.3))) is None


def test_kcurve_coverage_rule():
    z = np.linspace(-0.02, 0.02, 41)
    curve = KCurve((0.35, 0.8, 0.03, 0.2), z, z**2, {}, {})
    assert curve.covers(0.02, 0.001)
    assert not curve.covers(0.021, 0.001)
    assert not curve.covers(0.01, 0.0004)        # too coarse for the smaller σ


def test_latency_stats():
    stats = LatencyStats(window=10)
    assert np.isnan(stats.percentile(99))
    for v in range(20):
        stats.add(float(v))
    assert stats.last == 19 and stats.count == 20
    assert stats.percentile(50) == pytest.approx(14.5)


def test_warm_up_compiles_everything(solver):
    seconds = solver.warm_up()
    assert seconds > 0.0
    assert solver.solve(0.0, 0.01).z_exp > 0.0


def test_solutions_carry_their_predicted_risk(solver):
    risky = solver.solve(0.0, 0.02)
    assert 0.0 < risky.fall_probability <= risky.fall_probability_at_mu < 1.0
    assert risky.expected_cost <= risky.expected_cost_at_mu
    assert risky.expected_cost == risky.optimum.cost
    out = risky.as_dict()
    assert out['fall_probability'] == risky.fall_probability
    assert out['expected_cost_at_mu'] == risky.optimum.cost_at_mu
    safe = solver.solve(0.0, 0.002)
    assert safe.fall_probability == 0.0
    passthrough = solver.solve(0.0, 0.0)
    assert math.isnan(passthrough.fall_probability)
    assert passthrough.as_dict()['fall_probability'] is None


def test_fall_mask_of_an_extended_curve_is_the_fresh_one(solver):
    """The grid's falls follow K's cliffs: beyond ±3 cm every run falls, inside ±1 cm none."""
    curve = solver.solve(0.0, 0.03).curve
    assert curve.falls.dtype == bool and curve.falls.shape == curve.z.shape
    assert np.all(curve.falls[np.abs(curve.z) > 0.045])
    assert not np.any(curve.falls[np.abs(curve.z) < 0.01])
    np.testing.assert_array_equal(curve.falls, curve.k >= solver.config.indicator.fall_penalty)


def test_the_risk_objective_is_selectable_and_keeps_the_k_curve():
    config = load_config()
    risk = Solver(config.replace(indicator={'objective': 'fall_probability',
                                            'fall_penalty': 30.0}))
    paper = Solver(config.replace(indicator={'objective': 'expected_cost',
                                             'fall_penalty': 1.0}))
    a, b = risk.solve(0.0, 0.015), paper.solve(0.0, 0.015)
    np.testing.assert_array_equal(a.curve.falls, b.curve.falls)
    standing = ~a.curve.falls
    np.testing.assert_array_equal(a.curve.k[standing], b.curve.k[standing])   # bit for bit
    assert a.optimum.objective == 'fall_probability'
    assert a.fall_probability < b.fall_probability       # it prices falls, the paper's K less


def test_a_given_distribution_replaces_the_configured_one(solver):
    from ground_height_corrector.optimize import Empirical
    plain = solver.solve(0.1, 0.004, WALK)
    same = solver.solve(0.1, 0.004, WALK, distribution=solver.distribution(0.004))
    assert same.z_exp == plain.z_exp and same.source == 'cache'
    # Nearly all of p's mass 3 mm above μ (K is least at z̃ = 0): plan about 3 mm higher.
    lifted = Empirical((-0.009, 0.003, 0.015), (1.0, 1e6, 1.0))
    moved = solver.solve_cached(0.1, 0.004, WALK, distribution=lifted)
    assert moved.offset == pytest.approx(0.003, abs=5e-4)
    # Coverage is decided by the given p's width: a wide one is not in the cache.
    wide = Empirical((-0.03, 0.0, 0.03))
    assert solver.solve_cached(0.1, 0.004, WALK, distribution=wide) is None
    assert solver.fallback(0.1, 0.004, WALK, distribution=wide).source == 'last_offset'
