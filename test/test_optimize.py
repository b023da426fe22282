"""Eq. 5 optimiser and distributions, on analytic K curves."""

import numpy as np
import pytest

from ground_height_corrector.optimize import (Empirical, TruncatedGaussian, Uniform,
                                              make_distribution, optimal_height,
                                              quantile_nodes)


def _grid(half, n=161):
    return np.linspace(-half, half, n)


@pytest.mark.parametrize('dist', [TruncatedGaussian(0.01, 3.0), Uniform(-0.02, 0.02),
                                  Empirical(tuple(np.linspace(-0.015, 0.015, 31)))])
def test_symmetric_cost_and_distribution_trust_mu(dist):
    z = _grid(dist.width)
    result = optimal_height(0.3, dist, z, z**2)
    assert result.z_exp == pytest.approx(0.3, abs=1e-9)
    assert result.offset == pytest.approx(0.0, abs=1e-9)


def test_shifted_cost_shifts_the_optimum():
    dist = TruncatedGaussian(0.01, 3.0)
    z = _grid(dist.width, 321)
    for shift in (-0.004, 0.002, 0.007):
        result = optimal_height(0.0, dist, z, (z - shift) ** 2)
        # J(δ) = ∫ p(e) K(e − δ): a K minimal at z̃ = c is best with δ = −c.
        assert result.offset == pytest.approx(-shift, abs=1e-5)


def test_costlier_early_contact_means_overestimation():
    dist = TruncatedGaussian(0.01, 3.0)
    z = _grid(dist.width)
    k = np.where(z > 0, 3.0 * z, -z)          # EC (z̃ > 0) three times as bad as LC
    result = optimal_height(0.0, dist, z, k)
    assert result.offset > 0.0
    assert result.cost < result.cost_at_mu
    # For |z̃| costs with slopes 3 and 1 the optimum is the 75 % quantile of p.
    from scipy.stats import truncnorm
    assert result.offset == pytest.approx(truncnorm.ppf(0.75, -3, 3, scale=0.01), abs=2e-4)


def test_global_minimum_of_a_non_convex_cost():
    dist = Uniform(-0.001, 0.001)
    z = _grid(0.05, 401)
    k = np.minimum((z - 0.0015) ** 2 + 1e-6, (z + 0.0012) ** 2)   # two wells, second deeper
    result = optimal_height(0.0, dist, z, k)
    assert result.offset == pytest.approx(-0.0012 * -1, abs=2e-4)


def test_grid_must_cover_the_support_unless_constant_outside():
    dist = TruncatedGaussian(0.01, 3.0)
    with pytest.raises(ValueError, match='does not cover'):
        optimal_height(0.0, dist, _grid(0.03), _grid(0.03) ** 2)
    z = _grid(0.03)
    k = np.minimum(np.abs(z) / 0.02, 1.0)       # saturates at the grid ends, like falls do
    narrow = optimal_height(0.0, dist, z, k, constant_outside=True)
    wide_z = _grid(0.06, 321)
    wide = optimal_height(0.0, dist, wide_z, np.minimum(np.abs(wide_z) / 0.02, 1.0))
    assert narrow.offset == pytest.approx(wide.offset, abs=1e-4)
    assert narrow.cost == pytest.approx(wide.cost, rel=1e-3)


def test_degenerate_distribution_returns_mu():
    dist = Uniform(0.0, 0.0)
    result = optimal_height(1.0, dist, _grid(0.01), _grid(0.01) ** 2)
    assert result.z_exp == 1.0 and result.offset == 0.0


def test_quadrature_weights_are_normalised_and_gaussian():
    nodes, weights = TruncatedGaussian(0.01, 3.0).quadrature(0.0005)
    assert weights.sum() == pytest.approx(1.0)
    assert np.sum(weights * nodes) == pytest.approx(0.0, abs=1e-12)
    # Variance of a ±3σ truncated normal: σ² (1 − 6 φ(3) / (2Φ(3) − 1)).
    from scipy.stats import norm
    var = 1e-4 * (1 - 6 * norm.pdf(3) / (2 * norm.cdf(3) - 1))
    assert np.sum(weights * nodes**2) == pytest.approx(var, rel=1e-4)


def test_empirical_counts_and_validation():
    d = Empirical((-0.01, 0.0, 0.01), (1.0, 2.0, 1.0))
    nodes, weights = d.quadrature(1.0)
    assert weights.tolist() == [0.25, 0.5, 0.25]
    with pytest.raises(ValueError):
        Empirical((0.0, 0.1), (-1.0, 0.0)).quadrature(1.0)


def test_make_distribution():
    assert make_distribution('uniform', 0.01).width == pytest.approx(2 * np.sqrt(3) * 0.01)
    assert make_distribution('truncated_gaussian', 0.01, 2.0).width == pytest.approx(0.04)
    with pytest.raises(ValueError):
        make_distribution('cauchy', 0.01)


# -- the risk-aware objective: fall probability from the fall cliffs -----------------------

from ground_height_corrector.optimize import fall_intervals  # noqa: E402

# The model's fall cliffs [m], half way between 1 mm grid points: runs fall beyond them.
EC_CLIFF, LC_CLIFF = 0.0255, -0.0335


def _cliff_curve(half=0.09, n=181):
    z = _grid(half, n)
    fell = (z > EC_CLIFF) | (z < LC_CLIFF)
    k = np.where(fell, 1.0, np.abs(z) / 0.2)
    return z, k, fell


def _naive_fall_probability(dist_sigma, n_sigma, z, fell, delta, points=400001):
    """∫ p(e) 1{e − δ falls} de by brute force: a fine e grid, the nearest K-grid point."""
    e = np.linspace(-n_sigma * dist_sigma, n_sigma * dist_sigma, points)
    density = np.exp(-0.5 * (e / dist_sigma) ** 2)
    nearest = np.clip(np.rint((e - delta - z[0]) / (z[1] - z[0])).astype(int), 0, z.size - 1)
    return float(np.sum(density * fell[nearest]) / np.sum(density))


def test_fall_intervals_put_the_cliffs_half_way_and_open_the_ends():
    z = np.linspace(-0.004, 0.004, 9)                   # 1 mm spacing
    fell = np.array([1, 1, 0, 0, 1, 0, 0, 0, 1], dtype=bool)
    lo, hi = fall_intervals(z, fell)
    np.testing.assert_allclose(lo, [-np.inf, -0.0005, 0.0035])
    np.testing.assert_allclose(hi, [-0.0025, 0.0005, np.inf])
    assert fall_intervals(z, np.zeros(9, bool))[0].size == 0


@pytest.mark.parametrize('delta', [-0.012, -0.004, 0.0, 0.006, 0.015])
def test_fall_probability_matches_a_naive_integration(delta):
    """P_fall(δ) = P(e − δ beyond a cliff): planning higher moves errors towards LC."""
    sigma = 0.012
    z, k, fell = _cliff_curve()
    dist = TruncatedGaussian(sigma, 3.0)
    # Pin the optimum search to δ by a K that is minimal there; P_fall at μ is always given.
    result = optimal_height(0.0, dist, z, k, fell=fell)
    naive_mu = _naive_fall_probability(sigma, 3.0, z, fell, 0.0)
    assert result.fall_probability_at_mu == pytest.approx(naive_mu, abs=2e-4)
    from ground_height_corrector.optimize import fall_probabilities
    nodes, weights = dist.quadrature(0.001)
    lo, hi = fall_intervals(z, fell)
    (p,) = fall_probabilities(*dist.cdf_parameters(), nodes, weights, lo, hi,
                              np.array([delta]))
    assert p == pytest.approx(_naive_fall_probability(sigma, 3.0, z, fell, delta), abs=2e-4)


def test_fall_probability_direction_on_a_one_sided_cliff():
    """Only early contacts fall: planning higher (δ > 0) must lower P_fall, lower raise it."""
    from ground_height_corrector.optimize import fall_probabilities
    z = _grid(0.06, 121)
    fell = z > 0.0105                                   # first fall at 11 mm
    dist = TruncatedGaussian(0.01, 3.0)
    nodes, weights = dist.quadrature(0.001)
    lo, hi = fall_intervals(z, fell)
    p = fall_probabilities(*dist.cdf_parameters(), nodes, weights, lo, hi,
                           np.array([-0.005, 0.0, 0.005]))
    assert p[0] > p[1] > p[2] > 0.0
    # With the cliff at +10.5 mm (half way to the last standing point) and no LC cliff:
    # P(e − δ > 10.5 mm) for the truncated N(0, 1 cm²).
    from math import erf, sqrt
    phi = lambda x: 0.5 * (1 + erf(x / sqrt(2)))          # noqa: E731
    exact = (phi(3.0) - phi(1.05)) / (phi(3.0) - phi(-3.0))
    assert p[1] == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize('dist', [Uniform(-0.02, 0.02),
                                  Empirical(tuple(np.linspace(-0.02, 0.02, 41)))])
def test_fall_probability_of_the_other_distributions(dist):
    z, k, fell = _cliff_curve(0.05, 101)
    result = optimal_height(0.0, dist, z, k, fell=fell)
    assert result.fall_probability_at_mu == 0.0         # the support stays inside the cliffs
    from ground_height_corrector.optimize import fall_probabilities
    nodes, weights = dist.quadrature(0.0005)
    lo, hi = fall_intervals(z, fell)
    (p,) = fall_probabilities(*dist.cdf_parameters(), nodes, weights, lo, hi,
                              np.array([-0.0107]))
    # e − δ > 25.5 mm ⇔ e > 14.8 mm: 5.2 of U(−20, 20) mm's 40, 6 of the 41 samples.
    expected = 0.13 if isinstance(dist, Uniform) else 6 / 41
    assert p == pytest.approx(expected, abs=1e-9)


def test_risk_objective_equals_its_definition():
    """J(δ) = w P_fall(δ) + E[K·1_nofall] / (1 − P_fall) against a naive integration."""
    sigma, w = 0.012, 10.0
    z, k, fell = _cliff_curve()
    dist = TruncatedGaussian(sigma, 3.0)
    result = optimal_height(0.0, dist, z, k, fell=fell, objective='fall_probability',
                            fall_weight=w)
    e = np.linspace(-3 * sigma, 3 * sigma, 200001)
    density = np.exp(-0.5 * (e / sigma) ** 2)
    density /= density.sum()
    for delta, cost in list(zip(result.deltas, result.costs))[::15]:
        x = e - delta
        falls = (x > EC_CLIFF) | (x < LC_CLIFF)
        p_fall = float(np.sum(density * falls))
        conditional = float(np.sum(density * ~falls * np.abs(x) / 0.2)) / (1 - p_fall)
        assert cost == pytest.approx(w * p_fall + conditional, abs=2e-3), delta


def test_risk_objective_moves_away_from_the_nearer_cliff():
    """EC cliff nearer than the LC one: the fall-probability optimum plans higher.

    More so the heavier a fall weighs, and never with a P_fall above trusting μ's.
    """
    z, k, fell = _cliff_curve()
    dist = TruncatedGaussian(0.015, 3.0)
    offsets = []
    for w in (1.0, 10.0, 100.0):
        r = optimal_height(0.0, dist, z, k, fell=fell, objective='fall_probability',
                           fall_weight=w)
        offsets.append(r.offset)
        assert r.fall_probability <= r.fall_probability_at_mu + 1e-12
    assert 0.0 < offsets[0] < offsets[1] <= offsets[2]
    # Centred between the cliffs (−33.5 … +25.5 mm) is δ = +4 mm.
    assert offsets[2] == pytest.approx(0.004, abs=7e-4)
    with pytest.raises(ValueError):
        optimal_height(0.0, dist, z, k, objective='fall_probability')
    with pytest.raises(ValueError):
        optimal_height(0.0, dist, z, k, objective='nonsense')


@pytest.mark.parametrize('objective', ['expected_cost', 'fall_probability'])
def test_a_prepared_curve_answers_exactly_as_the_curve_itself(objective):
    """The per-curve set-up reused by cached answers changes no digit of any answer."""
    from ground_height_corrector.optimize import prepare_curve
    z, k, fell = _cliff_curve()
    prepared = prepare_curve(z, k, fell, objective)
    for mu, sigma in ((0.0, 0.012), (0.3, 0.004), (-0.1, 0.009), (0.0, 0.012)):
        dist = TruncatedGaussian(sigma, 3.0)
        direct = optimal_height(mu, dist, z, k, fell=fell, objective=objective,
                                fall_weight=30.0)
        reused = optimal_height(mu, dist, None, None, fall_weight=30.0, prepared=prepared)
        assert (reused.z_exp, reused.cost, reused.cost_at_mu, reused.fall_probability,
                reused.fall_probability_at_mu) == (direct.z_exp, direct.cost, direct.cost_at_mu,
                                                   direct.fall_probability,
                                                   direct.fall_probability_at_mu)
        np.testing.assert_array_equal(reused.costs, direct.costs)
    # Shared by every estimate of the curve, so nobody may change it in place.
    with pytest.raises(ValueError):
        prepared.values[0] = 1.0
    with pytest.raises(ValueError):
        prepared.slopes[0] = 1.0


def test_quantile_nodes_split_p_into_equal_masses():
    from scipy.stats import truncnorm
    levels = (np.arange(8) + 0.5) / 8
    nodes, weights = quantile_nodes(TruncatedGaussian(0.01, 3.0), 8)
    np.testing.assert_allclose(nodes, truncnorm.ppf(levels, -3, 3, scale=0.01), atol=1e-6)
    np.testing.assert_allclose(weights, np.full(8, 0.125))
    nodes, _ = quantile_nodes(Uniform(-0.02, 0.01), 3)       # equal thirds: their midpoints
    np.testing.assert_allclose(nodes, [-0.015, -0.005, 0.005], atol=1e-6)
    samples = Empirical((0.0, 0.01), (1.0, 3.0))
    nodes, weights = quantile_nodes(samples, 8)               # its own samples, as weighted
    np.testing.assert_allclose(nodes, [0.0, 0.01])
    np.testing.assert_allclose(weights, [0.25, 0.75])
    with pytest.raises(ValueError):
        quantile_nodes(Uniform(-0.02, 0.01), 0)


def test_a_coarser_search_on_a_fine_curve_keeps_the_answer_and_the_cliffs():
    """``search_step``: δ grid and quadrature coarser than K's grid (a K table's fine one).

    The optimum stays within the coarse spacing's sub-grid accuracy of the fine search,
    P_fall still comes from the cliffs at their fine positions (the CDF, not the nodes),
    and the search is no finer than asked (half the δ grid points for twice the step);
    a search step below the curve's own is the curve's own.
    """
    z, k, fell = _cliff_curve()
    fine = np.linspace(z[0], z[-1], 2 * (z.size - 1) + 1)     # K on twice the resolution
    k_fine = np.interp(fine, z, k)
    fell_fine = (fine > EC_CLIFF) | (fine < LC_CLIFF)
    k_fine[fell_fine] = k.max()
    step = fine[1] - fine[0]
    dist = TruncatedGaussian(0.012, 3.0)
    full = optimal_height(0.0, dist, fine, k_fine, fell=fell_fine, objective='fall_probability',
                          fall_weight=30.0)
    coarse = optimal_height(0.0, dist, fine, k_fine, fell=fell_fine,
                            objective='fall_probability', fall_weight=30.0,
                            search_step=2 * step)
    assert coarse.deltas.size <= full.deltas.size // 2 + 2
    assert coarse.offset == pytest.approx(full.offset, abs=0.5 * step)
    assert coarse.fall_probability == pytest.approx(full.fall_probability, abs=1e-3)
    assert coarse.fall_probability_at_mu == full.fall_probability_at_mu
    same = optimal_height(0.0, dist, fine, k_fine, fell=fell_fine,
                          objective='fall_probability', fall_weight=30.0,
                          search_step=0.5 * step)
    assert (same.z_exp, same.cost) == (full.z_exp, full.cost)
