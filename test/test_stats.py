"""Closed-loop statistics: pooled figures, paired bootstrap intervals (no ROS, no plant)."""

import itertools
import math

import numpy as np
import pytest

from ground_height_corrector.sim import stats


def _run(mode, seed, phi, fell, reasons=None, setting='s'):
    phi = np.asarray(phi, dtype=float)
    fell = np.asarray(fell, dtype=bool)
    if reasons is None:
        reasons = tuple('tilt' if f else 'none' for f in fell)
    n = phi.size
    return stats.RunResult(setting, mode, seed, phi, fell, tuple(reasons), np.full(n, 0.1),
                           np.full(n, 0.002 if mode != 'baseline' else 0.0), np.full(n, np.nan))


def _runs(mode, per_seed):
    return [_run(mode, seed, phi, fell) for seed, (phi, fell) in per_seed.items()]


def test_run_and_policy_summaries_pool_standing_steps():
    a = _run('p', 1, [0.1, 0.3, 0.2, 0.05], [0, 1, 0, 0], ('none', 'toe_stub', 'none', 'none'))
    b = _run('p', 2, [0.02, 0.04], [0, 0])
    row = stats.run_summary(a)
    assert row['steps'] == 4 and row['falls'] == 1
    assert row['falls_by_reason'] == {'tilt': 0, 'toe_stub': 1, 'diverged': 0, 'roll_over': 0}
    assert row['mean_abs_phi'] == pytest.approx((0.1 + 0.2 + 0.05) / 3)   # the fall is left out
    assert row['mean_offset_m'] == pytest.approx(0.002)
    pooled = stats.policy_summary([a, b])
    assert pooled['steps'] == 6 and pooled['falls'] == 1
    assert pooled['falls_per_1000'] == pytest.approx(1000 / 6)
    assert pooled['mean_abs_phi'] == pytest.approx((0.1 + 0.2 + 0.05 + 0.02 + 0.04) / 5)
    assert pooled['p95_abs_phi'] == pytest.approx(np.percentile([0.1, 0.2, 0.05, 0.02, 0.04], 95))


def test_hand_computed_paired_estimates():
    # Seed 1: 10 steps, baseline 2 falls, policy 1; seed 2: 10 steps, 4 vs 2.
    base = _runs('baseline', {1: ([0.1] * 10, [1, 1] + [0] * 8),
                              2: ([0.2] * 10, [1] * 4 + [0] * 6)})
    other = _runs('p', {1: ([0.05] * 10, [1] + [0] * 9), 2: ([0.2] * 10, [1] * 2 + [0] * 8)})
    c = stats.paired_bootstrap(base, other, resamples=2000)
    assert c['falls_per_1000_diff'] == pytest.approx(1000 * (3 - 6) / 20)
    assert c['falls_rel_pct'] == pytest.approx(-50.0)
    mean_b = (8 * 0.1 + 6 * 0.2) / 14
    mean_o = (9 * 0.05 + 8 * 0.2) / 17
    assert c['mean_abs_phi_diff'] == pytest.approx(mean_o - mean_b)
    assert c['mean_abs_phi_rel_pct'] == pytest.approx(100 * (mean_o / mean_b - 1))
    # Both seeds improve falls by 50 %: every resample does, the interval is that point.
    assert c['falls_rel_pct_ci'] == pytest.approx([-50.0, -50.0])
    lo, hi = c['falls_per_1000_diff_ci']
    assert -200 - 1e-9 <= lo <= c['falls_per_1000_diff'] <= hi <= -100 + 1e-9


def test_an_identical_pair_has_a_zero_interval():
    per_seed = {s: (np.random.default_rng(s).uniform(0, 0.2, 50),
                    np.random.default_rng(s + 9).random(50) < 0.1) for s in range(6)}
    base, other = _runs('baseline', per_seed), _runs('p', per_seed)
    c = stats.paired_bootstrap(base, other)
    for name in ('falls_per_1000_diff', 'falls_rel_pct', 'mean_abs_phi_diff',
                 'mean_abs_phi_rel_pct'):
        assert c[name] == 0.0 and c[name + '_ci'] == [0.0, 0.0], name


def test_bootstrap_matches_the_exact_enumeration_of_resamples():
    """Naive reference: with 3 seeds all 27 resamples are equally likely; enumerate them."""
    rng = np.random.default_rng(3)
    per_base = {s: (rng.uniform(0.02, 0.1, 40), rng.random(40) < 0.15) for s in (7, 8, 9)}
    per_other = {s: (rng.uniform(0.02, 0.1, 40), rng.random(40) < 0.08) for s in (7, 8, 9)}
    base, other = _runs('baseline', per_base), _runs('p', per_other)

    def totals(run):
        ok = ~run.fell
        return np.array([run.steps, run.falls, run.abs_phi[ok].sum(), ok.sum()])

    tb = [totals(r) for r in sorted(base, key=lambda r: r.seed)]
    to = [totals(r) for r in sorted(other, key=lambda r: r.seed)]
    exact = {'falls_per_1000_diff': [], 'mean_abs_phi_rel_pct': []}
    for pick in itertools.product(range(3), repeat=3):
        b = sum(tb[i] for i in pick)
        o = sum(to[i] for i in pick)
        exact['falls_per_1000_diff'].append(1000 * o[1] / o[0] - 1000 * b[1] / b[0])
        exact['mean_abs_phi_rel_pct'].append(100 * ((o[2] / o[3]) / (b[2] / b[3]) - 1))
    c = stats.paired_bootstrap(base, other, resamples=20000)
    for name, values in exact.items():
        lo, hi = c[name + '_ci']
        # 27 equally likely resamples: the 2.5 / 97.5 % points of 20,000 draws lie between
        # the exact distribution's 2 and 3 % (97 and 98 %) quantiles.
        q = np.quantile(values, [0.02, 0.03, 0.97, 0.98], method='inverted_cdf')
        assert q[0] - 1e-9 <= lo <= q[1] + 1e-9, name
        assert q[2] - 1e-9 <= hi <= q[3] + 1e-9, name
    full = [sum(tb), sum(to)]
    assert c['falls_per_1000_diff'] == pytest.approx(
        1000 * full[1][1] / full[1][0] - 1000 * full[0][1] / full[0][0])


def test_bootstrap_is_reproducible_and_needs_paired_seeds():
    per_seed = {s: (np.full(20, 0.05 + 0.01 * s), np.arange(20) < s) for s in range(1, 5)}
    shifted = {s: (v[0] * 0.9, v[1]) for s, v in per_seed.items()}
    base, other = _runs('baseline', per_seed), _runs('p', shifted)
    first, again = stats.paired_bootstrap(base, other), stats.paired_bootstrap(base, other)
    # NaN-aware: no run has a toe stub, so the toe-stub statistics are undefined (NaN).
    assert first.keys() == again.keys() and all(
        np.array_equal(first[k], again[k], equal_nan=True) for k in first)
    assert np.isnan(first['toe_stub_rel_pct'])
    assert stats.paired_bootstrap(base, other)['mean_abs_phi_rel_pct'] == pytest.approx(-10.0)
    with pytest.raises(ValueError):
        stats.paired_bootstrap(base, other[:-1])


def test_relative_falls_without_baseline_falls_is_undefined():
    base = _runs('baseline', {1: ([0.05] * 5, [0] * 5), 2: ([0.05] * 5, [0] * 5)})
    other = _runs('p', {1: ([0.05] * 5, [1, 0, 0, 0, 0]), 2: ([0.05] * 5, [0] * 5)})
    c = stats.paired_bootstrap(base, other, resamples=500)
    assert math.isnan(c['falls_rel_pct']) and c['falls_per_1000_diff'] == pytest.approx(100.0)


def test_setting_summary_and_table_list_falls_by_reason():
    base = [_run('baseline', 1, [0.1, 0.3], [0, 1], ('none', 'toe_stub')),
            _run('baseline', 2, [0.1, 0.1], [0, 0])]
    other = [_run('corrected', 1, [0.1, 0.1], [0, 0]), _run('corrected', 2, [0.1, 0.1], [0, 0])]
    summary = stats.summarize_setting('demo', base + other, description='test')
    assert set(summary) == set(stats.JSON_KEYS['setting'])
    assert summary['policies']['baseline']['falls_by_reason']['toe_stub'] == 1
    assert [c['mode'] for c in summary['comparisons']] == ['corrected']
    text = stats.format_setting(summary)
    assert 'toe_stub 1' in text and 'corrected' in text and '[95 % CI]' in text
