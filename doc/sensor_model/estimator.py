"""Unit-level figures of the sensor model, without a plant.

Accuracy after 100 touchdowns, how fast a bias change is followed, the cost of one refit.

    python doc/sensor_model/estimator.py
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ground_height_corrector.model.params import load_config
from ground_height_corrector.sensor_model import SensorModel

CONFIG = load_config()


def stream(seed, n, bias_at, scale, sigma_range, stones=0.0, model=None):
    """Feed n touchdowns on flat ground; returns the model and b after each touchdown."""
    rng = np.random.default_rng(seed)
    model = model or SensorModel(CONFIG.sensor_model, clock=lambda: 0.0)
    history = []
    for i in range(n):
        sigma = rng.uniform(*sigma_range)
        mu = bias_at(i) + scale * sigma * rng.standard_normal()
        z = CONFIG.sensor_model.touchdown_sigma * rng.standard_normal()
        if rng.random() < stones:
            z += 0.05
        model.record_estimate('map', i, mu, sigma)
        model.touchdown('map', i, z)
        history.append(model.stats()['fit_bias_m'])
    return model, np.array(history)


def main() -> int:
    """Print the tables."""
    seeds = range(100)
    print(f'window {CONFIG.sensor_model.window}, outlier threshold '
          f'{CONFIG.sensor_model.outlier_threshold} σ; {len(seeds)} seeds each')
    print('\nafter 100 touchdowns: share of seeds with |b error| > 1 mm, |c error| > 15 %')
    for name, bias, scale, rng_ in (('reads 5 mm high', 0.005, 1.0, (0.002, 0.008)),
                                    ('reads 5 mm high', 0.005, 1.0, (0.002, 0.015)),
                                    ('noise ×2', 0.0, 2.0, (0.001, 0.004)),
                                    ('noise ×2', 0.0, 2.0, (0.002, 0.015)),
                                    ('noise ×0.5', 0.0, 0.5, (0.002, 0.015))):
        errors = []
        for seed in seeds:
            stats = stream(seed, 100, lambda i: bias, scale, rng_)[0].stats()
            errors.append((stats['fit_bias_m'] + bias, stats['fit_scale'] / scale - 1,
                           stats['bias_sd_m'], stats['scale_sd'] / scale))
        e = np.array(errors)
        miss_b, miss_c = np.mean(np.abs(e[:, 0]) > 1e-3), np.mean(np.abs(e[:, 1]) > 0.15)
        print(f'  {name:16s} σ {1e3 * rng_[0]:g}–{1e3 * rng_[1]:g} mm: b > 1 mm {miss_b:5.0%}, '
              f'c > 15 % {miss_c:5.0%}; reported sd b {1e3 * np.mean(e[:, 2]):.2f} mm (actual '
              f'{1e3 * np.std(e[:, 0]):.2f}), sd c {np.mean(e[:, 3]):.3f} (actual '
              f'{np.std(e[:, 1]):.3f})')
    print('\nbias change of the sensor after 300 touchdowns: touchdowns until b is within '
          '1 mm and stays so for 20')
    for jump in (0.005, 0.01, 0.03):
        for rng_ in ((0.002, 0.008), (0.002, 0.015)):
            counts = []
            for seed in range(30):
                _, b = stream(seed, 700, lambda i: 0.0 if i < 300 else jump, 1.0, rng_)
                inside = np.abs(b[300:] + jump) < 1e-3
                counts.append(next((k + 1 for k in range(inside.size - 20)
                                    if inside[k:k + 20].all()), np.inf))
            print(f'  {1e3 * jump:+4.0f} mm, σ {1e3 * rng_[0]:g}–{1e3 * rng_[1]:g} mm: median '
                  f'{np.median(counts):.0f}, 90th percentile {np.percentile(counts, 90):.0f}')
    model, _ = stream(0, 400, lambda i: 0.005, 1.0, (0.002, 0.015))
    frame = model._models['map']
    start = time.perf_counter()
    for _ in range(200):
        model._refit(frame)
    print(f'\none refit over a full history of {len(frame.samples)} touchdowns: '
          f'{(time.perf_counter() - start) / 200 * 1e3:.2f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
