"""The brute-force look-ahead upper bound, on enough seeds to tell (a study script).

At every footstep, from the plant's own state, each of six offsets δ (0, 6, …, 30 mm)
is tried against eight equal-probability quantiles of the foothold's error
distribution: a copy of the plant walks the step planned at μ + δ onto ground at
μ + σ q, then one more step on ground planned right; the step is planned with the
δ of least expected cost P(fall in the two steps) + 0.2 · mean max|φ| (a fall in
the first step counts its max|φ| alone). ``--dynamics plant`` (default) walks the
copies with the plant's true dynamics, mismatch included: an upper bound on what
a look-ahead from the robot's state can reach. ``--dynamics model`` walks them
with the corrector's model instead (the plant's state, pattern and masses, the
model's contact, stabiliser and calibration parameters).

Every policy walks the same terrain and sensor noise per seed (paired), falls are
compared against planning at μ with a 95 % bootstrap interval over seeds.

    python doc/state_aware/brute_force.py --seeds 1000-1029 --mismatch default
    python doc/state_aware/brute_force.py --seeds 1000-1029 --mismatch none
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time

import numpy as np
from scipy.stats import norm

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.params import load_config
from ground_height_corrector.sim.plant import Mismatch, WalkingPlant

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from measure import bootstrap, parse_seeds, walk_seed  # noqa: E402  (the study's helpers)

OFFSETS = np.arange(6) * 0.006                    # δ candidates [m]
QUANTILES = norm.ppf((np.arange(8) + 0.5) / 8)    # error nodes, equal weights
PHI_WEIGHT = 0.2                                  # per rad of mean max|φ|, against P_fall


def _clone(plant: WalkingPlant, ground_next: float, model_prm=None, model_config=None):
    """Copy the plant, its next foothold and every later one moved to ``ground_next``."""
    copy = WalkingPlant.__new__(WalkingPlant)
    copy.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v)
                          for k, v in plant.__dict__.items()})
    copy.records, copy.trace_chunks = [], []
    copy.real[plant.step + 2:] = ground_next
    if model_prm is not None:
        copy.prm, copy.config = model_prm, model_config
    return copy


def expected_costs(plant, mu, sigma, model_prm=None, model_config=None) -> np.ndarray:
    """J(δ) for every candidate: P(fall in two steps) + 0.2 · mean max|φ|."""
    out = np.empty(OFFSETS.size)
    for i, delta in enumerate(OFFSETS):
        costs = []
        for q in QUANTILES:
            ground = mu + sigma * q
            copy = _clone(plant, ground, model_prm, model_config)
            first = copy.walk(mu + delta)
            if first.fell:
                costs.append(1.0 + PHI_WEIGHT * first.abs_phi_max)
                continue
            second = copy.walk(ground)       # the step after: planned right
            costs.append(float(second.fell)
                         + PHI_WEIGHT * 0.5 * (first.abs_phi_max + second.abs_phi_max))
        out[i] = np.mean(costs)
    return out


def run_one(task):
    """Walk one (setting, seed, policy); return its summary."""
    setting, seed, policy, steps, mismatch, dynamics = task
    base = load_config()
    model = (dyn.parameter_vector(base), base) if dynamics == 'model' else (None, None)

    def look_ahead(plant, m, s):
        costs = expected_costs(plant, m, s, *model)
        return m + float(OFFSETS[int(np.argmin(costs))])   # ties: the smallest δ

    plant, offsets = walk_seed(setting, seed, steps,
                               Mismatch().apply(base) if mismatch == 'default' else base,
                               look_ahead if policy == 'brute' else policy)
    recs = plant.records
    return {'setting': setting, 'seed': seed, 'policy': policy, 'steps': len(recs),
            'falls': sum(r.fell for r in recs),
            'mean_phi': float(np.mean([r.abs_phi_max for r in recs if not r.fell])),
            'mean_offset_mm': 1e3 * float(np.mean(offsets))}


def main(argv=None):
    """Run the study and print falls and mean max|φ| against the baseline."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', default='1000-1029')
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--settings', default='hard')
    parser.add_argument('--policies', default='baseline,fixed13,fixed20,brute')
    parser.add_argument('--mismatch', choices=('default', 'none'), default='default')
    parser.add_argument('--dynamics', choices=('plant', 'model'), default='plant')
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--out', default=None, help='JSON lines of every run')
    args = parser.parse_args(argv)
    tasks = [(setting, seed, policy, args.steps, args.mismatch, args.dynamics)
             for setting in args.settings.split(',') for seed in parse_seeds(args.seeds)
             for policy in args.policies.split(',')]
    start = time.time()
    with multiprocessing.get_context('fork').Pool(args.workers) as pool:
        rows = pool.map(run_one, tasks)
    if args.out:
        with open(args.out, 'w') as f:
            f.writelines(json.dumps(r) + '\n' for r in rows)
    rng = np.random.default_rng(7)
    for setting in args.settings.split(','):
        by = {(r['policy'], r['seed']): r for r in rows if r['setting'] == setting}
        seeds = sorted({s for _, s in by})
        print(f'\n{setting}, mismatch {args.mismatch}, look-ahead on {args.dynamics} dynamics: '
              f'{len(seeds)} seeds x {args.steps} steps ({time.time() - start:.0f} s)')
        base_f = [by['baseline', s]['falls'] for s in seeds]
        base_p = [by['baseline', s]['mean_phi'] for s in seeds]
        for policy in args.policies.split(','):
            f = [by[policy, s]['falls'] for s in seeds]
            p = [by[policy, s]['mean_phi'] for s in seeds]
            df, flo, fhi = bootstrap(base_f, f, rng)
            dp, plo, phi = bootstrap(base_p, p, rng)
            off = np.mean([by[policy, s]['mean_offset_mm'] for s in seeds])
            print(f'{policy:10} {sum(f):5d} falls {100 * df:+6.1f} % [{100 * flo:+6.1f}, '
                  f'{100 * fhi:+6.1f}]   mean max|phi| {100 * dp:+5.1f} % [{100 * plo:+5.1f}, '
                  f'{100 * phi:+5.1f}]   offset {off:+5.1f} mm')
    return 0


if __name__ == '__main__':
    sys.exit(main())
