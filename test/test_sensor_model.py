"""Sensor-error model learned from touchdowns: estimator, pairing, persistence (no ROS)."""

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ground_height_corrector.model.params import ConfigError, SCHEMA, load_config
from ground_height_corrector.optimize import (Empirical, TruncatedGaussian, interpolate,
                                              hermite_slopes, optimal_height)
from ground_height_corrector.sensor_model import (ESTIMATES_PER_FRAME, LOAD_REASONS, READ_ONLY,
                                                  REJECT_REASONS, SensorModel, consistency,
                                                  fit, history_length, inlier_weight)

CONFIG = load_config()
DEFAULT = CONFIG.sensor_model
WINDOW = DEFAULT.window


class FakeClock:
    """A settable clock [s]."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def params(**changes):
    return CONFIG.replace(sensor_model=changes).sensor_model


def feed(model, rng, n, bias, scale, sigma_range=(0.002, 0.008), stones=0.0, start=0,
         frame='map', skip_stones=False):
    """Feed n touchdowns on flat ground from a sensor with ``bias`` and real noise scale·σ.

    A fraction ``stones`` of them lands 5 cm high; ``skip_stones`` leaves those out (the
    same stream with the stones rejected by an oracle).
    """
    for i in range(start, start + n):
        sigma = rng.uniform(*sigma_range)
        mu = bias + scale * sigma * rng.standard_normal()
        z = DEFAULT.touchdown_sigma * rng.standard_normal()
        if rng.random() < stones:
            if skip_stones:
                continue
            z += 0.05                                     # the foot landed on a stone
        model.record_estimate(frame, i, mu, sigma)
        assert model.touchdown(frame, i, z) == 'accepted'
    return model


def learned(seed, n=100, bias=0.0, scale=1.0, **kw):
    model = feed(SensorModel(DEFAULT, FakeClock()), np.random.default_rng(seed), n, bias,
                 scale, **kw)
    return model.stats()


# -- the estimator's equations -----------------------------------------------------------------
def test_without_outlier_weights_the_fit_is_the_weighted_gaussian_maximum_likelihood():
    from scipy.optimize import minimize
    rng = np.random.default_rng(3)
    sigma = rng.uniform(0.002, 0.01, 80)
    e = 0.004 + 1.7 * sigma * rng.standard_normal(80)
    sigma_t, window = 0.001, 30
    result = fit(e, sigma, window, sigma_t, 30.0, 1e-3, 1e3, consistency(30.0))
    a = (1 - 1 / window) ** np.arange(79, -1, -1)

    def negative_log_likelihood(x):
        b, log_c = x
        v = np.exp(2 * log_c) * sigma**2 + sigma_t**2
        return np.sum(a * (0.5 * np.log(v) + (e - b) ** 2 / (2 * v)))

    best = minimize(negative_log_likelihood, [0.0, 0.0], method='Nelder-Mead',
                    options={'xatol': 1e-10, 'fatol': 1e-14, 'maxiter': 4000})
    assert result.bias == pytest.approx(best.x[0], abs=2e-7)
    assert result.scale == pytest.approx(math.exp(best.x[1]), rel=1e-5)
    # Effective sample size of the forgetting weights alone.
    assert result.effective_samples == pytest.approx(a.sum() ** 2 / (a**2).sum(), rel=1e-9)


def test_a_sensor_reading_high_is_corrected_downwards():
    model = feed(SensorModel(DEFAULT, FakeClock()), np.random.default_rng(0), 60, 0.005, 1.0)
    b, c = model.bias_scale('map')
    assert b == pytest.approx(-0.005, abs=1e-3)       # the ground is 5 mm below μ
    corrected = model.corrected(0.10, 0.004, 'map')
    assert corrected.mu == pytest.approx(0.10 + b) and corrected.mu < 0.10
    assert corrected.sigma == pytest.approx(c * 0.004)
    assert corrected.distribution is None and corrected.mode == 'bias_scale'


def test_inlier_weight_and_consistency():
    assert inlier_weight(np.array([0.0]), 3.0)[0] == pytest.approx(1.0, abs=2e-2)
    assert inlier_weight(np.array([9.0]), 3.0)[0] == pytest.approx(0.5)
    assert inlier_weight(np.array([36.0]), 3.0)[0] < 2e-6
    assert 0.0 <= inlier_weight(np.array([1e300]), 3.0)[0] < 1e-300
    # κ: the robust scale equation is unbiased for N(0, 1) data; κ → 1 without weights.
    from scipy.integrate import quad
    from scipy.stats import norm

    def moment(power):
        return quad(lambda u: u**power * inlier_weight(u * u, 3.0) * norm.pdf(u), -12, 12)[0]

    assert consistency(3.0) == pytest.approx(moment(2) / moment(0), rel=1e-6)
    assert consistency(20.0) == pytest.approx(1.0, abs=1e-9)
    # With κ the robust c of a large N(0, σ²) sample is σ (a sign or factor error is not).
    rng = np.random.default_rng(1)
    sigma = np.full(20000, 0.004)
    e = sigma * rng.standard_normal(sigma.size)
    result = fit(e, sigma, 10**6, 1e-5, 3.0, 0.1, 10.0, consistency(3.0))
    assert result.scale == pytest.approx(1.0, abs=0.02)


# -- known truth ---------------------------------------------------------------------------------
@pytest.mark.parametrize('bias, scale, sigma_range', [
    (0.005, 1.0, (0.002, 0.008)),        # reads 5 mm high
    (0.0, 2.0, (0.001, 0.004)),          # real noise twice the σ it claims (under-reporting)
])
def test_learned_within_1_mm_and_15_percent_after_100_touchdowns(bias, scale, sigma_range):
    stats = [learned(seed, 100, bias, scale, sigma_range=sigma_range) for seed in range(40)]
    bias_error = np.array([s['fit_bias_m'] + bias for s in stats])
    scale_error = np.array([s['fit_scale'] / scale - 1.0 for s in stats])
    # With n_eff ≈ 75 after 100 touchdowns of a 50-touchdown window, sd(c)/c ≈ 8 %: the
    # 15 % goal is 1.8 sd, so a few seeds in 40 miss it by chance (measured: 4 of 40).
    assert np.mean(np.abs(bias_error) < 1e-3) >= 0.95
    assert np.mean(np.abs(scale_error) < 0.15) >= 0.85
    assert abs(np.median(bias_error)) < 2e-4 and abs(np.median(scale_error)) < 0.03
    # The reported uncertainties are calibrated: errors / sd have unit spread.
    assert np.std(bias_error / [s['bias_sd_m'] for s in stats]) == pytest.approx(1.0, abs=0.3)
    assert np.std(scale_error * scale / [s['scale_sd'] for s in stats]) == pytest.approx(
        1.0, abs=0.35)


@pytest.mark.parametrize('sigma_range, scale_change', [
    ((0.002, 0.008), 0.04), ((0.002, 0.015), 0.25)])
def test_stones_do_not_move_the_model(sigma_range, scale_change):
    # 10 % of the touchdowns 5 cm high, against the same stream with the stones left out.
    # Measured over these seeds: b moves by at most 0.12 mm (σ ≤ 8 mm) and 0.37 mm
    # (σ ≤ 15 mm); c by −2.8 … +1.3 % (the stones still age the other touchdowns). Where σ
    # reaches 15 mm a stone is only 3.3 σ out, not told apart from noise, and widens c (up
    # to +24 %).
    for seed in range(12):
        clean = learned(seed, 120, 0.0, 1.0, sigma_range=sigma_range, stones=0.10,
                        skip_stones=True)
        stony = learned(seed, 120, 0.0, 1.0, sigma_range=sigma_range, stones=0.10)
        assert abs(stony['fit_bias_m'] - clean['fit_bias_m']) < 1e-3
        assert stony['fit_scale'] == pytest.approx(clean['fit_scale'], rel=scale_change)


def touchdowns_to_follow(seed, jump, window=WINDOW):
    """Touchdowns after a bias change until b is and stays (20 touchdowns) within 1 mm."""
    model = SensorModel(params(window=window), FakeClock())
    rng = np.random.default_rng(seed)
    feed(model, rng, 4 * window, 0.0, 1.0)            # a steady state first
    inside = []
    for i in range(4 * window, 8 * window):
        feed(model, rng, 1, jump, 1.0, start=i)
        inside.append(abs(model.stats()['fit_bias_m'] + jump) < 1e-3)
    for n in range(len(inside) - 20):
        if all(inside[n:n + 20]):
            return n + 1
    return math.inf


@pytest.mark.parametrize('jump', [0.005, 0.03])
def test_a_change_of_the_bias_is_followed_within_about_two_windows(jump):
    # Measured with the default window of 50: median 72 (5 mm) and 73 (30 mm) touchdowns;
    # the outlier weights do not lock out a large change (the median start moves over).
    counts = [touchdowns_to_follow(seed, jump) for seed in range(8)]
    assert np.median(counts) <= 2 * WINDOW
    assert max(counts) <= 3 * WINDOW


def test_history_holds_the_weights_above_one_thousandth():
    for window in (2, 50, 1000):
        n = history_length(window)
        lam = 1 - 1 / window
        assert lam ** (n - 1) >= 1e-3 > lam ** n


# -- use -----------------------------------------------------------------------------------------
def test_modes_min_samples_and_bounds():
    rng = np.random.default_rng(5)
    model = SensorModel(params(min_samples=30, bias_bound=0.002, scale_max=1.5), FakeClock())
    feed(model, rng, 29, 0.005, 2.0)
    assert model.corrected(0.1, 0.004, 'map') == (0.1, 0.004, None, 'waiting')
    feed(model, rng, 1, 0.005, 2.0, start=29)
    mu, sigma, distribution, mode = model.corrected(0.1, 0.004, 'map')
    assert mode == 'bias_scale' and distribution is None
    assert mu == pytest.approx(0.1 - 0.002) and sigma == pytest.approx(1.5 * 0.004)
    assert model.corrected(0.1, 0.004, 'other_frame').mode == 'waiting'
    model.configure(params(min_samples=30, bias_bound=0.002, scale_max=1.5, mode='off'))
    assert model.corrected(0.1, 0.004, 'map') == (0.1, 0.004, None, 'off')
    assert model.stats()['mode_in_use'] == 'off'


def test_run_time_parameters_refit_and_read_only_ones_refuse():
    model = feed(SensorModel(DEFAULT, FakeClock()), np.random.default_rng(2), 40, 0.005, 1.0)
    model.configure(params(bias_bound=0.001))
    assert model.bias_scale('map')[0] == -0.001
    for name in READ_ONLY:
        value = {'window': 20, 'touchdown_sigma': 0.002, 'max_residual': 0.2,
                 'state_file': 'x.json'}[name]
        with pytest.raises(ValueError, match=name):
            model.configure(params(**{name: value}))
    runtime = {name for name, spec in SCHEMA['sensor_model'].items() if spec.runtime}
    assert runtime == set(SCHEMA['sensor_model']) - set(READ_ONLY)


def test_parameters_are_validated():
    with pytest.raises(ConfigError, match='sensor_model.window'):
        CONFIG.replace(sensor_model={'window': 1})
    with pytest.raises(ConfigError, match='empirical_min_samples'):
        CONFIG.replace(sensor_model={'window': 10, 'empirical_min_samples': 100})
    with pytest.raises(ConfigError, match='not one of'):
        CONFIG.replace(sensor_model={'mode': 'magic'})


def naive_offset(mu, sigma, samples, k_grid, k_values):
    """Eq. 5 by brute force: errors b + cσ r_i computed by hand, J on a fine δ grid."""
    b, c, residuals, weights = samples
    errors = np.array([c * sigma * r for r in residuals])
    weights = np.asarray(weights) / np.sum(weights)
    slopes = hermite_slopes(k_values, k_grid[1] - k_grid[0])
    deltas = np.linspace(errors.min(), errors.max(), 4001)
    costs = [sum(w * interpolate(k_grid[0], k_grid[1] - k_grid[0], k_values, slopes, x - d)
                 for x, w in zip(errors, weights)) for d in deltas]
    return mu + b + deltas[int(np.argmin(costs))]


def test_empirical_distribution_fed_to_the_solver_matches_a_naive_reference():
    rng = np.random.default_rng(7)
    model = SensorModel(params(mode='empirical', empirical_min_samples=120), FakeClock())
    for i in range(200):                  # a skewed sensor: errors from a shifted gamma
        sigma = rng.uniform(0.002, 0.008)
        mu = -sigma * (rng.gamma(2.0, 1 / math.sqrt(2.0)) - math.sqrt(2.0))
        model.record_estimate('map', i, mu, sigma)
        model.touchdown('map', i, 0.0)
        expected = ('waiting' if i + 1 < DEFAULT.min_samples else
                    'bias_scale' if i + 1 < 120 else 'empirical')
        assert model.corrected(0.2, 0.005, 'map').mode == expected
    mu, sigma, distribution, mode = model.corrected(0.2, 0.005, 'map')
    assert isinstance(distribution, Empirical) and mode == 'empirical'
    # By hand from the stored touchdowns: the inliers' r_i = (e_i − b) / √(c²σ_i² + σ_t²).
    b, c = model.bias_scale('map')
    result = model._models['map'].fit
    samples = list(model._models['map'].samples)
    residuals, weights = [], []
    for age, (e, s) in enumerate(reversed(samples)):
        sd = math.sqrt(result.scale**2 * s**2 + DEFAULT.touchdown_sigma**2)
        if abs(e - result.bias) < DEFAULT.outlier_threshold * sd:
            residuals.append((e - result.bias) / sd)
            weights.append((1 - 1 / WINDOW) ** age)
    assert 0.9 * len(samples) < len(residuals) < len(samples)      # the long tail is cut
    np.testing.assert_allclose(sorted(distribution.samples),
                               sorted(c * 0.005 * r for r in residuals), rtol=1e-9)
    half = max(distribution.width, TruncatedGaussian(c * 0.005, 3.0).width)
    z = np.linspace(-half, half, 241)
    k = np.where(z > 0, 3.0 * z, -z) + 40 * z**2      # early contacts costlier
    got = optimal_height(mu, distribution, z, k).z_exp
    assert got == pytest.approx(naive_offset(0.2, 0.005, (b, c, residuals, weights), z, k),
                                abs=2e-5)
    # The shape matters: the skewed p plans elsewhere than the Gaussian of the same c σ.
    gaussian = optimal_height(mu, TruncatedGaussian(c * 0.005, 3.0), z, k).z_exp
    assert abs(got - gaussian) > 2e-4


# -- pairing -------------------------------------------------------------------------------------
def test_every_rejected_touchdown_has_its_reason():
    clock = FakeClock()
    model = SensorModel(DEFAULT, clock)
    assert model.record_estimate('map', 100, 0.05, 0.004)
    assert model.touchdown('map', 100, math.nan) == 'non_finite'
    assert model.touchdown('map', 100, math.inf) == 'non_finite'
    assert model.touchdown('map', 100, None) == 'non_finite'
    assert model.touchdown('map', 101, 0.05) == 'unpaired'            # no such stamp
    assert model.touchdown('odom', 100, 0.05) == 'unpaired'           # no such frame
    assert model.touchdown('map', [100], 0.05) == 'unpaired'          # not a stamp
    assert model.touchdown('map', 100, 0.05 + 0.2) == 'absurd'
    assert model.touchdown('map', 100, 0.05) == 'duplicate'           # already used up
    model.record_estimate('map', 200, 0.05, 0.004)
    clock.now = DEFAULT.pairing_max_age + 0.1
    assert model.touchdown('map', 200, 0.05) == 'late'
    model.record_estimate('map', 300, 0.05, 0.004)
    assert model.touchdown('map', 300, 0.051) == 'accepted'
    assert model.touchdown('map', 300, 0.051) == 'duplicate'
    stats = model.stats()
    assert stats['paired'] == 1 and stats['touchdowns'] == 11
    assert {r: stats[f'rejected.{r}'] for r in REJECT_REASONS} == {
        'non_finite': 3, 'absurd': 1, 'unpaired': 3, 'duplicate': 2, 'late': 1}
    assert stats['rejected_total'] == 10


def test_unusable_estimates_are_refused_and_the_book_is_bounded():
    model = SensorModel(DEFAULT, FakeClock())
    for mu, sigma in ((math.nan, 0.01), (0.0, math.inf), (0.0, 0.0), (0.0, -1.0), (0.0, 1e3)):
        assert not model.record_estimate('map', 1, mu, sigma)
    assert not model.record_estimate('map', 1.5, 0.0, 0.01)           # stamps are integer ns
    for stamp in range(ESTIMATES_PER_FRAME + 1):
        assert model.record_estimate('map', stamp, 0.0, 0.01)
    assert model.touchdown('map', 0, 0.0) == 'unpaired'               # evicted
    assert model.touchdown('map', ESTIMATES_PER_FRAME, 0.0) == 'accepted'
    assert not model.record_estimate('map', ESTIMATES_PER_FRAME, 0.0, 0.01)  # already paired
    assert model.stats()['estimates_refused'] == 7


def test_frames_are_kept_apart():
    model = SensorModel(DEFAULT, FakeClock())
    feed(model, np.random.default_rng(0), 40, 0.005, 1.0, frame='map')
    feed(model, np.random.default_rng(1), 40, -0.005, 1.0, frame='odom', start=1000)
    assert model.bias_scale('map')[0] == pytest.approx(-0.005, abs=1.5e-3)
    assert model.bias_scale('odom')[0] == pytest.approx(0.005, abs=1.5e-3)
    assert model.stats()['frame'] == 'odom' and model.stats()['frames'] == 2
    model.reset('odom')
    assert model.stats('odom')['samples'] == 0 and model.stats('map')['samples'] == 40
    model.reset()
    assert model.stats('map')['samples'] == 0 and model.stats()['paired'] == 80


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e-2, 1e-2), st.sampled_from([1e308, -1e308, 5e-324]))
plausible_sigma = st.one_of(st.floats(1e-4, 0.05), finite_or_not)
operation = st.one_of(
    st.tuples(st.just('estimate'), st.sampled_from(['map', 'odom', '']),
              st.integers(0, 6), finite_or_not, plausible_sigma),
    st.tuples(st.just('touchdown'), st.sampled_from(['map', 'odom', '']),
              st.integers(0, 6), finite_or_not),
    st.tuples(st.just('tick'), st.floats(0.0, 20.0)))


@settings(max_examples=300, deadline=None)
@given(st.lists(operation, max_size=80), st.sampled_from(['bias_scale', 'empirical']))
def test_the_model_never_becomes_non_finite(operations, mode):
    clock = FakeClock()
    model = SensorModel(params(mode=mode, min_samples=1, empirical_min_samples=2), clock)
    for op in operations:
        if op[0] == 'estimate':
            model.record_estimate(*op[1:])
        elif op[0] == 'touchdown':
            assert model.touchdown(*op[1:]) in ('accepted',) + REJECT_REASONS
        else:
            clock.now += op[1]
        for frame in ('map', 'odom', ''):
            stats = model.stats(frame)
            for key, value in stats.items():
                if isinstance(value, float):
                    assert math.isfinite(value), key
            mu, sigma, distribution, _ = model.corrected(0.1, 0.01, frame)
            assert math.isfinite(mu) and math.isfinite(sigma) and sigma > 0
            if distribution is not None:
                assert np.all(np.isfinite(distribution.quadrature(1.0)[0]))


# -- persistence ---------------------------------------------------------------------------------
def trained(n=60):
    return feed(SensorModel(DEFAULT, FakeClock()), np.random.default_rng(4), n, 0.005, 2.0)


def test_save_and_load_round_trip(tmp_path):
    path = str(tmp_path / 'sensor.json')
    model = trained()
    model.save(path)
    fresh = SensorModel(DEFAULT, FakeClock())
    assert fresh.load(path) is None
    assert fresh.bias_scale('map') == model.bias_scale('map')
    assert fresh.stats('map')['bias_sd_m'] == model.stats('map')['bias_sd_m']
    assert fresh.stats()['frame'] == 'map'
    # Learning goes on from the loaded state as if there had been no restart.
    rng = np.random.default_rng(9)
    feed(model, rng, 5, 0.005, 2.0, start=500)
    feed(fresh, np.random.default_rng(9), 5, 0.005, 2.0, start=500)
    assert fresh.bias_scale('map') == model.bias_scale('map')
    assert [p.name for p in tmp_path.iterdir()] == ['sensor.json']      # no temp file left


def _write(path, data):
    with open(path, 'wb') as stream:
        stream.write(data)


def _state_text(**changes):
    doc = trained(30).state()
    doc.update(changes)
    return json.dumps(doc).encode()


@pytest.mark.parametrize('content, reason', [
    (None, 'missing'),
    (b'', 'corrupt'),
    (_state_text()[:-40], 'corrupt'),                                   # truncated
    (b'\x00\xff\xfe garbage', 'unreadable'),                           # not UTF-8
    (b'[1, 2, 3]', 'corrupt'),
    (b'{"frames": {"map": [[0.0, 0.01]]}}', 'incompatible'),            # no format/version
    (_state_text(version=99), 'incompatible'),
    (_state_text(fingerprint='0123456789abcdef'), 'incompatible'),
    (_state_text(frames={'map': [[float('nan'), 0.01]]}), 'corrupt'),
    (_state_text(frames={'map': [[0.0, -0.01]]}), 'corrupt'),
    (_state_text(frames={'map': [[5.0, 0.01]]}), 'corrupt'),            # beyond max_residual
    (_state_text(frames={'map': 'nope'}), 'corrupt'),
    (_state_text(frames={str(i): [] for i in range(17)}), 'corrupt'),
])
def test_a_bad_state_file_gives_a_fresh_model_and_a_reason(tmp_path, content, reason):
    path = str(tmp_path / 'sensor.json')
    if content is not None:
        _write(path, content)
    model = trained()
    problem = model.load(path)
    assert problem is not None and problem.reason == reason and problem.reason in LOAD_REASONS
    assert path in problem.message
    assert model.stats('map')['samples'] == 0 and model.bias_scale('map') == (0.0, 1.0)


def test_a_state_saved_under_another_touchdown_sigma_is_incompatible(tmp_path):
    path = str(tmp_path / 'sensor.json')
    trained().save(path)
    other = SensorModel(params(touchdown_sigma=0.002), FakeClock())
    assert other.load(path).reason == 'incompatible'
    # The estimator's tuning is re-applied to the stored touchdowns: still compatible.
    assert SensorModel(params(window=80, outlier_threshold=4.0), FakeClock()).load(path) is None


def test_a_directory_is_unreadable(tmp_path):
    assert SensorModel(DEFAULT).load(str(tmp_path)).reason == 'unreadable'


def test_a_failed_save_keeps_the_previous_file(tmp_path, monkeypatch):
    path = str(tmp_path / 'sensor.json')
    trained(30).save(path)
    before = open(path, 'rb').read()

    def fail(*args):
        raise OSError(28, 'No space left on device')

    monkeypatch.setattr(os, 'replace', fail)
    with pytest.raises(OSError):
        trained(60).save(path)
    assert open(path, 'rb').read() == before
    assert [p.name for p in tmp_path.iterdir()] == ['sensor.json']
