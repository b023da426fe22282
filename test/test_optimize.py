"""Eq. 5 optimiser and distributions, on analytic K curves."""

import numpy as np
import pytest

from ground_height_corrector.optimize import (Empirical, TruncatedGaussian, Uniform,
                                              make_distribution, optimal_height)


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
