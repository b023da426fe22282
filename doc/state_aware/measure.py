"""Closed-loop falls of planning policies on the demo's plant, ROS-free (a study script).

Recorded at revision 84b213f, before the prediction modes and knobs that lost their
studies were removed; it runs in a checkout of that revision (git worktree add
../at-84b213f 84b213f).

Walks ``WalkingPlant`` (default mismatch) over seeded terrains with the demo's
sensor, once per policy on the same terrain and noise, and prints per setting the
falls and mean max|φ| of every policy with the paired change against the baseline
and a 95 % bootstrap interval over seeds. Runs are spread over worker processes.

    python doc/state_aware/measure.py --seeds 2000-2029 --out doc/state_aware/report.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import sys
import time

import numpy as np

SETTINGS = {
    'hard': dict(sigma_range=(0.010, 0.030), max_step=0.03),
    'flat': dict(sigma_range=(0.010, 0.030), max_step=0.0),
    'default': dict(sigma_range=(0.002, 0.015), max_step=0.03),
}
POLICIES = ('baseline', 'fixed4', 'fixed8', 'fixed13', 'fixed20', 'periodic_shipped',
            'periodic', 'state', 'state_flat', 'state_plan', 'ensemble')

_SOLVERS = {}


def _solvers(fall_penalty, further_steps):
    key = (fall_penalty, further_steps)
    if key not in _SOLVERS:
        from ground_height_corrector.model.params import load_config
        from ground_height_corrector.solver import Solver
        base = load_config()
        risky = Solver(base.replace(indicator={'fall_penalty': fall_penalty}), num_threads=1)
        risky.further_steps = further_steps
        _SOLVERS[key] = (Solver(base, num_threads=1), risky)
    return _SOLVERS[key]


def walk_seed(setting, seed, steps, plant_config, plan):
    """Walk a seeded terrain and sensor; ``plan(plant, μ, σ)`` gives each height [m].

    Policies ``baseline`` and ``fixedN`` (μ + N mm) need no ``plan``: pass the policy
    name instead. Returns (the plant, the planned offsets [m]).
    """
    from ground_height_corrector.sim.plant import WalkingPlant
    from ground_height_corrector.sim.terrain import Sensor, Terrain
    if isinstance(plan, str):
        policy = plan
        plan = (lambda plant, m, s: m) if policy == 'baseline' else (
            lambda plant, m, s: m + 1e-3 * float(policy[5:]))
    spec = SETTINGS[setting]
    terrain = Terrain.generate(steps + 8, seed, max_step=spec['max_step'])
    mu, sigma = Sensor(spec['sigma_range']).estimates(terrain, seed)
    plant = WalkingPlant(plant_config, terrain.heights)
    offsets = []
    for _ in range(steps):
        j = plant.next_foothold
        m, s = float(mu[j + 1]), float(sigma[j + 1])
        z = plan(plant, m, s)
        offsets.append(z - m)
        plant.walk(z)
    return plant, offsets


def run_one(task):
    """Walk one (setting, seed, policy); return its summary."""
    setting, seed, policy, steps, fall_penalty, further_steps = task
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.sim.plant import Mismatch
    shipped, risky = _solvers(fall_penalty, further_steps)
    solve_ms, solve_cpu_ms = [], []

    def plan(plant, m, s):
        wall, cpu = time.perf_counter(), time.thread_time()
        if policy == 'periodic_shipped':
            z = shipped.solve(m, s).z_exp
        elif policy == 'periodic':
            z = risky.solve(m, s).z_exp
        elif policy == 'state':
            z = risky.solve_from_state(m, s, state=plant.robot_state()).z_exp
        elif policy == 'state_flat':
            st = dataclasses.replace(plant.robot_state(), stance_plan=None, other_plan=None)
            z = risky.solve_from_state(m, s, state=st).z_exp
        elif policy == 'state_plan':
            z = risky.solve_from_state_plan(m, s, state=plant.robot_state()).z_exp
        elif policy == 'ensemble':
            z = risky.solve_ensemble(m, s).z_exp
        else:
            raise ValueError(policy)
        solve_ms.append(1e3 * (time.perf_counter() - wall))
        solve_cpu_ms.append(1e3 * (time.thread_time() - cpu))
        return z

    simple = policy == 'baseline' or policy.startswith('fixed')
    plant, offsets = walk_seed(setting, seed, steps, Mismatch().apply(load_config()),
                               policy if simple else plan)
    recs = plant.records
    ok = [r.abs_phi_max for r in recs if not r.fell]
    reasons = {}
    for r in recs:
        if r.fell:
            reasons[r.fall_reason] = reasons.get(r.fall_reason, 0) + 1
    return {'setting': setting, 'seed': seed, 'policy': policy, 'steps': len(recs),
            'falls': sum(r.fell for r in recs), 'reasons': reasons,
            'mean_phi': float(np.mean(ok)), 'mean_offset_mm': 1e3 * float(np.mean(offsets)),
            'solve_ms_p50': float(np.median(solve_ms)) if solve_ms else 0.0,
            'solve_cpu_ms_p50': float(np.median(solve_cpu_ms)) if solve_cpu_ms else 0.0}


def bootstrap(base, other, rng, n=4000):
    """Relative change of the sum (other − base)/base, with a 95 % interval over seeds."""
    base, other = np.asarray(base, float), np.asarray(other, float)
    idx = rng.integers(0, base.size, (n, base.size))
    b, o = base[idx].sum(axis=1), other[idx].sum(axis=1)
    rel = (o - b) / np.where(b > 0, b, np.nan)
    return ((other.sum() - base.sum()) / base.sum() if base.sum() else np.nan,
            np.nanpercentile(rel, 2.5), np.nanpercentile(rel, 97.5))


def report(rows):
    """Print one table per setting."""
    rng = np.random.default_rng(7)
    for setting in SETTINGS:
        sel = [r for r in rows if r['setting'] == setting]
        if not sel:
            continue
        seeds = sorted({r['seed'] for r in sel})
        by = {(r['policy'], r['seed']): r for r in sel}
        steps = sum(by['baseline', s]['steps'] for s in seeds)
        print(f'\n{setting}: {len(seeds)} seeds x {steps // len(seeds)} steps '
              f'({SETTINGS[setting]})')
        print(f'{"policy":18} {"falls":>6} {"Δfalls":>8} {"95% interval":>18} '
              f'{"mean max|φ|":>12} {"Δφ":>7} {"95% interval":>18} {"offset mm":>9} '
              f'{"solve ms":>8}')
        base_f = [by['baseline', s]['falls'] for s in seeds]
        base_p = [by['baseline', s]['mean_phi'] for s in seeds]
        for policy in POLICIES:
            if any((policy, s) not in by for s in seeds):
                continue                       # not run (or not finished) for every seed
            f = [by[policy, s]['falls'] for s in seeds]
            p = [by[policy, s]['mean_phi'] for s in seeds]
            df, flo, fhi = bootstrap(base_f, f, rng)
            dp, plo, phi = bootstrap(base_p, p, rng)
            off = np.mean([by[policy, s]['mean_offset_mm'] for s in seeds])
            ms = np.median([by[policy, s]['solve_ms_p50'] for s in seeds])
            print(f'{policy:18} {sum(f):6d} {100 * df:+7.1f}% [{100 * flo:+6.1f}, '
                  f'{100 * fhi:+6.1f}]% {np.mean(p):12.4f} {100 * dp:+6.1f}% '
                  f'[{100 * plo:+6.1f}, {100 * phi:+6.1f}]% {off:+9.2f} {ms:8.2f}')


def parse_seeds(text):
    """'2000-2029' or '1,2,3'."""
    if '-' in text:
        lo, hi = text.split('-')
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(',')]


def main(argv=None):
    """Run the study (or only print a saved one with --report)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', default='2000-2029')
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--settings', default=','.join(SETTINGS))
    parser.add_argument('--policies', default=','.join(POLICIES))
    parser.add_argument('--fall-penalty', type=float, default=1000.0)
    parser.add_argument('--further-steps', type=int, default=2)
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--out', default=None, help='JSON lines of every run')
    parser.add_argument('--report', default=None, help='only print this saved JSON file')
    args = parser.parse_args(argv)
    if args.report:
        with open(args.report) as f:
            report([json.loads(line) for line in f])
        return 0
    tasks = [(setting, seed, policy, args.steps, args.fall_penalty, args.further_steps)
             for setting in args.settings.split(',') for seed in parse_seeds(args.seeds)
             for policy in args.policies.split(',')]
    os.environ.setdefault('NUMBA_NUM_THREADS', '1')
    rows = []
    start = time.time()
    out = open(args.out, 'w') if args.out else None
    with multiprocessing.get_context('fork').Pool(args.workers) as pool:
        for i, row in enumerate(pool.imap_unordered(run_one, tasks), 1):
            rows.append(row)
            if out:
                out.write(json.dumps(row) + '\n')
                out.flush()
            if i % 20 == 0 or i == len(tasks):
                print(f'{i}/{len(tasks)} runs, {time.time() - start:.0f} s', file=sys.stderr,
                      flush=True)
    report(rows)
    return 0


if __name__ == '__main__':
    sys.exit(main())
