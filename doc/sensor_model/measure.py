"""Closed-loop benefit of the touchdown-learned sensor model, without ROS.

The demo's plant (three-mass model with the default mismatch) walks seeded terrains with a
mis-calibrated sensor, three times per seed on the same terrain and the same sensor noise:

    baseline   plans every foothold at the perceived μ,
    corrected  at the solver's z_exp,opt for the claimed (μ, σ),
    feedback   at z_exp,opt for the sensor model's (μ + b, c σ [, empirical p]), the model
               fed after every touchdown with the real foothold height + N(0, 1 mm), paired
               with the μ that foothold was perceived at (a fresh model per run).

Falls per 1,000 steps and the mean over seeds of the per-seed mean max|φ| (steps that did
not fall), with 95 % paired bootstrap intervals over seeds (same seeds in every run).

    python doc/sensor_model/measure.py --seeds 2000-2029 --out doc/sensor_model/results
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ground_height_corrector.model.params import load_config
from ground_height_corrector.sensor_model import SensorModel
from ground_height_corrector.sim.plant import Mismatch, WalkingPlant
from ground_height_corrector.sim.terrain import Sensor, Terrain
from ground_height_corrector.solver import Solver

SETTINGS = {                     # name -> (bias [m], noise scale)
    'default': (0.0, 1.0),
    'bias +0.005': (0.005, 1.0),
    'bias -0.005': (-0.005, 1.0),
    'noise-scale 2': (0.0, 2.0),
    'noise-scale 0.5': (0.0, 0.5),
}
TOUCHDOWN_NOISE = 0.001          # [m]
FRAME = 'map'


def seeds_from(text: str) -> list[int]:
    """'2000-2029' or '1,2,3'."""
    if '-' in text:
        lo, hi = text.split('-')
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(',')]


def walk(run, config, plant_config, solver, terrain, mu, sigma, noise, steps, mode):
    """One run; returns (falls, mean max|φ| of the steps that did not fall, model stats)."""
    plant = WalkingPlant(plant_config, terrain.heights)
    model = None
    if run == 'feedback':
        model = SensorModel(config.replace(sensor_model={'mode': mode}).sensor_model,
                            clock=lambda: 0.0)
    for _ in range(steps):
        j = plant.next_foothold
        m, s = float(mu[j + 1]), float(sigma[j + 1])
        if run == 'baseline':
            planned = m
        elif model is None:
            planned = solver.solve(m, s).z_exp
        else:
            model.record_estimate(FRAME, j, m, s)
            p = model.corrected(m, s, FRAME)
            planned = solver.solve(p.mu, p.sigma, distribution=p.distribution).z_exp
        record = plant.walk(planned)
        if model is not None and not record.fell:     # a fallen robot reports no touchdown
            model.touchdown(FRAME, j, record.real + noise[j + 1])
    falls = sum(r.fell for r in plant.records)
    phi = [r.abs_phi_max for r in plant.records if not r.fell]
    return falls, float(np.mean(phi)), (model.stats() if model is not None else None)


def bootstrap(values: np.ndarray, statistic, n: int = 10000, seed: int = 0):
    """95 % percentile interval of ``statistic`` over seeds resampled with replacement."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, values.shape[0], (n, values.shape[0]))
    samples = np.array([statistic(values[i]) for i in idx])
    return float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))


def summarise(per_seed: dict, steps: int) -> dict:
    """Falls per 1,000 steps and mean max|φ| per run, and paired differences, with CIs."""
    out = {}
    runs = list(per_seed)
    falls = np.array([[f for f, _ in per_seed[r]] for r in runs]).T      # seeds × runs
    phi = np.array([[p for _, p in per_seed[r]] for r in runs]).T
    per_k = 1000.0 / steps
    for i, run in enumerate(runs):
        out[run] = {'falls_per_1000': per_k * falls[:, i].mean(),
                    'falls_ci': [per_k * v for v in bootstrap(falls[:, i], np.mean)],
                    'mean_max_phi': phi[:, i].mean(),
                    'mean_max_phi_ci': list(bootstrap(phi[:, i], np.mean))}
    for a, b in (('feedback', 'baseline'), ('feedback', 'corrected'),
                 ('corrected', 'baseline')):
        i, j = runs.index(a), runs.index(b)
        out[f'{a} - {b}'] = {
            'falls_per_1000': per_k * (falls[:, i] - falls[:, j]).mean(),
            'falls_ci': [per_k * v for v in bootstrap(falls[:, i] - falls[:, j], np.mean)],
            'mean_max_phi': (phi[:, i] - phi[:, j]).mean(),
            'mean_max_phi_ci': list(bootstrap(phi[:, i] - phi[:, j], np.mean))}
    return out


def main(argv=None) -> int:
    """Run every setting on the seeds; write JSON and a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', default='2000-2029')
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--settings', default=','.join(SETTINGS))
    parser.add_argument('--mode', default='bias_scale', choices=('bias_scale', 'empirical'))
    parser.add_argument('--out', default=None, help='write OUT.json and OUT.md')
    args = parser.parse_args(argv)
    config = load_config()
    plant_config = Mismatch().apply(config)
    solver = Solver(config, num_threads=1)
    seeds = seeds_from(args.seeds)
    results, start = {}, time.perf_counter()
    for name in args.settings.split(','):
        bias, scale = SETTINGS[name]
        per_seed = {'baseline': [], 'corrected': [], 'feedback': []}
        learned = []
        for seed in seeds:
            terrain = Terrain.generate(args.steps + 8, seed, max_step=0.03)
            mu, sigma = Sensor((0.002, 0.015), bias, scale).estimates(terrain, seed)
            noise = TOUCHDOWN_NOISE * np.random.default_rng([seed, 2]).standard_normal(mu.size)
            for run in per_seed:
                falls, phi, stats = walk(run, config, plant_config, solver, terrain, mu,
                                         sigma, noise, args.steps, args.mode)
                per_seed[run].append((falls, phi))
                if stats is not None:
                    learned.append((stats['bias_m'], stats['scale']))
        summary = summarise(per_seed, args.steps)
        learned = np.array(learned)
        summary['learned'] = {'bias_m_mean': float(learned[:, 0].mean()),
                              'bias_m_sd': float(learned[:, 0].std(ddof=1)),
                              'scale_mean': float(learned[:, 1].mean()),
                              'scale_sd': float(learned[:, 1].std(ddof=1)),
                              'true_bias_m': -bias, 'true_scale': scale}
        summary['per_seed'] = per_seed
        results[name] = summary
        print(f'{name}: ' + '; '.join(
            f'{r} {summary[r]["falls_per_1000"]:.2f}/1000 '
            f'{summary[r]["mean_max_phi"]:.4f} rad' for r in ('baseline', 'corrected',
                                                              'feedback'))
              + f'; learned b {1e3 * summary["learned"]["bias_m_mean"]:+.2f} mm, c '
              f'{summary["learned"]["scale_mean"]:.2f} ({time.perf_counter() - start:.0f} s)',
              flush=True)
    if args.out:
        meta = {'seeds': args.seeds, 'steps': args.steps, 'mode': args.mode,
                'touchdown_noise_m': TOUCHDOWN_NOISE, 'command': ' '.join(sys.argv)}
        with open(args.out + '.json', 'w', encoding='utf-8') as stream:
            json.dump({'meta': meta, 'results': results}, stream, indent=1)
        with open(args.out + '.md', 'w', encoding='utf-8') as stream:
            stream.write(markdown(results, meta))
    return 0


def _ci(entry, key, scale=1.0, fmt='{:.2f}'):
    lo, hi = entry[key + '_ci'] if key + '_ci' in entry else entry['falls_ci']
    value = entry[key]
    return f'{fmt.format(scale * value)} [{fmt.format(scale * lo)}, {fmt.format(scale * hi)}]'


def markdown(results: dict, meta: dict) -> str:
    """Render the result tables: per run, and the paired differences."""
    lines = [f'Seeds {meta["seeds"]}, {meta["steps"]} steps per run, sensor model mode '
             f'`{meta["mode"]}`; 95 % paired bootstrap intervals over seeds.', '',
             '| setting | run | falls / 1000 steps | mean max\\|φ\\| [mrad] |',
             '|---|---|---|---|']
    for name, summary in results.items():
        for run in ('baseline', 'corrected', 'feedback', 'feedback - baseline',
                    'feedback - corrected', 'corrected - baseline'):
            entry = summary[run]
            fmt = '{:+.2f}' if ' - ' in run else '{:.2f}'
            lines.append(f'| {name} | {run} | {_ci(entry, "falls_per_1000", fmt=fmt)} | '
                         f'{_ci(entry, "mean_max_phi", 1000.0, fmt)} |')
    lines += ['', '| setting | true b [mm] | learned b [mm] (mean ± sd over seeds) | true c '
              '| learned c |', '|---|---|---|---|---|']
    for name, summary in results.items():
        s = summary['learned']
        lines.append(f'| {name} | {1e3 * s["true_bias_m"]:+.1f} | {1e3 * s["bias_m_mean"]:+.2f}'
                     f' ± {1e3 * s["bias_m_sd"]:.2f} | {s["true_scale"]:g} | '
                     f'{s["scale_mean"]:.3f} ± {s["scale_sd"]:.3f} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    sys.exit(main())
