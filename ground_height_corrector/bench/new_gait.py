"""Benchmarks of a new gait: where a full solve's time goes, and gaits that vary every step.

    python -m ground_height_corrector.bench.new_gait breakdown [--base REV] [--reps N]
    python -m ground_height_corrector.bench.new_gait varying [--table FILE] [--estimates N]

``breakdown`` times a 161-point ``Solver.solve`` for walking parameters not seen
before, part by part (pattern, periodic-state Newton, shared prefix, batch, eq. 5,
the rest = Python overhead), plus the process CPU time per solve. With ``--base``
the same measurement runs in a second worker process on the package as it was at
git revision REV, repetition by repetition interleaved with this tree, so the
before/after ratios see the same machine load. Both also time the straightforward
numba reference: the same solve with the batch run one lane at a time (no
cross-lane SIMD) and every lane from t = 0 (no shared prefix), the two ablations of
the batch benchmark together.

``varying`` is the robot's common case: every estimate comes with walking
parameters a small random step away from the previous ones; it times the exact
solve and the table answer side by side and reports their z_exp difference.

``bench_breakdown`` is item 6 of ``python -m ground_height_corrector.bench``: the
breakdown of this tree in one worker process (the part timers replace module
functions, which must not touch the other items).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn

SIGMA = 0.01                 # [m] σ of the timed estimates (K on ±0.06 m)
# The parts in the order a solve runs them, and how the table names them.
PART_ORDER = ('config', 'pattern', 'periodic_state', 'serial kernel (prefix)', 'batch',
              'K from indicators', 'eq. 5', 'rest (Python)')
PART_TITLES = {'config': 'config (validation)', 'periodic_state': 'periodic state (Newton)',
               'serial kernel (prefix)': 'shared prefix (serial kernel)'}
GOLDEN = 0.6180339887498949


def walking_sequence(i: int, base: dict) -> dict:
    """Return the i-th of a never-repeating sequence of gaits (step length 0.30-0.40 m)."""
    values = dict(base)
    values['step_length'] = round(0.30 + 0.10 * ((i * GOLDEN) % 1.0), 9)
    return values


class PartTimer:
    """Wall time spent inside chosen functions during one call (wrappers, no edits)."""

    def __init__(self):
        self.parts: dict[str, float] = {}
        self._depth = 0

    def wrap(self, owner, attr: str, part: str, only_outer: bool = True):
        """Replace ``owner.attr`` by a timed wrapper adding to ``part``."""
        inner = getattr(owner, attr)

        def timed(*args, **kwargs):
            if only_outer and self._depth:
                return inner(*args, **kwargs)
            self._depth += 1
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.parts[part] = self.parts.get(part, 0.0) + time.perf_counter() - start
                self._depth -= 1
        setattr(owner, attr, timed)


@numba.njit(parallel=True, **dyn.KERNEL)
def one_lane_at_a_time(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets):
    """Run the batch kernel's code in chunks of one lane, spread by prange (no SIMD)."""
    no_trace = np.empty((0, dyn.N_TRACE))
    for j in numba.prange(offsets.size):
        dyn._simulate_chunk(table, ground, changed, arm, n0, n1, dt, prm, state, acc,
                            offsets, j, j + 1, no_trace)


def straightforward_solve(config, walking, kernel, sigma=SIGMA):
    """Solve as the reference does: every lane from t = 0, one lane per prange step."""
    from ground_height_corrector.model import indicators as ind
    from ground_height_corrector.model.scenario import Scenario
    from ground_height_corrector.optimize import make_distribution, optimal_height
    cfg = config.replace(walking=walking)
    scenario = Scenario(cfg)
    dist = make_distribution(cfg.solver.distribution, sigma, cfg.solver.n_sigma)
    half = float(np.clip(dist.width, cfg.solver.min_half_width, cfg.solver.max_half_width))
    z = np.append(np.linspace(-half, half, cfg.solver.grid_points), 0.0)
    state = np.repeat(scenario.initial_state[:, None], z.size, axis=1)
    acc = dyn.new_accumulators(z.size)
    kernel(scenario.pattern.table, scenario.ground, scenario.changed, scenario.arm, 0,
           scenario.n_steps, scenario.dt, scenario.prm, state, acc, z)
    raw = ind.raw_indicators(acc)
    reference = {k: v[-1:] for k, v in raw.items()}
    raw = {k: v[:-1] for k, v in raw.items()}
    k = ind.cost(raw, reference, cfg.indicator, 0.5 * cfg.robot.sole_length)
    return optimal_height(0.0, dist, z[:-1], k).z_exp


class Worker:
    """One measurement process: reads a repetition index per line, answers JSON."""

    def __init__(self, threads: int):
        from ground_height_corrector import solver as solver_module
        from ground_height_corrector.model import lanes, scenario
        from ground_height_corrector.model import params
        from ground_height_corrector.model.params import load_config
        self.config = load_config()
        self.threads = threads
        numba.set_num_threads(threads)
        self.solver = solver_module.Solver(self.config, num_threads=threads)
        self.solver.warm_up()
        self.base = {f: float(getattr(self.config.walking, f))
                     for f in solver_module.WALKING_FIELDS}
        self.kernel = one_lane_at_a_time
        straightforward_solve(self.config, walking_sequence(0, self.base), self.kernel)
        self.timer = PartTimer()
        wrap = self.timer.wrap
        # Config validation and the Newton under their names in either version of the code.
        wrap(params.Config, 'replace', 'config')
        if hasattr(params.Config, 'with_walking'):
            wrap(params.Config, 'with_walking', 'config')
        wrap(scenario, 'build_pattern', 'pattern')
        if hasattr(scenario, 'PeriodicOrbit'):
            wrap(scenario.PeriodicOrbit, 'solve', 'periodic_state')
        else:
            wrap(scenario, 'periodic_state', 'periodic_state')
        wrap(dyn, 'simulate_lanes_serial', 'serial kernel (prefix)')
        wrap(lanes.LanePool, 'run', 'batch')
        wrap(solver_module, 'optimal_height', 'eq. 5')
        wrap(scenario.ind, 'cost', 'K from indicators')
        if hasattr(scenario.ind, 'cost_and_falls'):       # what the solver calls now
            wrap(scenario.ind, 'cost_and_falls', 'K from indicators')

    def measure(self, rep: int) -> dict:
        """Time one new-gait solve part by part, then the straightforward reference."""
        walking = walking_sequence(rep + 1, self.base)
        self.timer.parts = {}
        cpu = time.process_time()
        start = time.perf_counter()
        solution = self.solver.solve(0.0, SIGMA, walking)
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu
        parts = dict(self.timer.parts)
        parts['rest (Python)'] = wall - sum(parts.values())
        start = time.perf_counter()
        z_ref = straightforward_solve(self.config, walking, self.kernel)
        reference = time.perf_counter() - start
        return {'wall': wall, 'cpu': cpu, 'parts': parts, 'reference': reference,
                'newton_maps': getattr(self.solver.scenario(walking), 'periodic_iterations', 0),
                'z_exp': solution.z_exp, 'z_ref': z_ref, 'source': solution.source}


def _worker_main(threads: int) -> int:
    worker = Worker(threads)
    print(json.dumps({'ready': True}), flush=True)
    for line in sys.stdin:
        print(json.dumps(worker.measure(int(line))), flush=True)
    return 0


def _start_worker(pythonpath: str | None, threads: int, cache_dir: str | None
                  ) -> subprocess.Popen:
    env = dict(os.environ)
    if cache_dir is not None:          # None: the caller's numba cache (warm)
        env['NUMBA_CACHE_DIR'] = cache_dir
    if pythonpath:
        env['PYTHONPATH'] = pythonpath + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--worker',
                             str(threads)], env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    return proc


def _ask(proc, line: str) -> dict:
    proc.stdin.write(line + '\n')
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def _export(rev: str, into: str) -> str:
    root = subprocess.run(['git', 'rev-parse', '--show-toplevel'], capture_output=True,
                          text=True, check=True, cwd=os.path.dirname(__file__)).stdout.strip()
    archive = subprocess.run(['git', 'archive', rev, 'ground_height_corrector', 'config'],
                             capture_output=True, check=True, cwd=root).stdout
    os.makedirs(into, exist_ok=True)
    subprocess.run(['tar', '-x', '-C', into], input=archive, check=True)
    return into


def _summary(values) -> dict:
    ms = 1e3 * np.asarray(values, float)
    return {'median': float(np.median(ms)), 'p99': float(np.percentile(ms, 99))}


def bench_breakdown(config, opts) -> dict:
    """Item 6: a new-gait solve part by part, in a worker process with the warm cache."""
    reps = 15 if opts.quick else 60
    proc = _start_worker(None, 2, None)
    try:
        json.loads(proc.stdout.readline())
        runs = [_ask(proc, str(rep)) for rep in range(reps)]
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)
    return {'report': summarise({'this tree': runs})['this tree'], 'reps': reps, 'threads': 2,
            'sigma': SIGMA}


def summarise(results: dict) -> dict:
    """Medians and p99 of every part, the whole solve, CPU and the reference, per variant."""
    report = {}
    for name, runs in results.items():
        parts = sorted({p for r in runs for p in r['parts']})
        report[name] = {
            'solve': _summary([r['wall'] for r in runs]),
            'cpu': _summary([r['cpu'] for r in runs]),
            'reference': _summary([r['reference'] for r in runs]),
            'ratio': float(np.median([r['wall'] / r['reference'] for r in runs])),
            'parts': {p: _summary([r['parts'].get(p, 0.0) for r in runs]) for p in parts},
            'z_exp_vs_reference_max': float(max(abs(r['z_exp'] - r['z_ref']) for r in runs)),
            'newton_maps': float(np.median([r.get('newton_maps', 0) for r in runs])),
        }
    return report


def breakdown(args) -> int:
    """Run the part-by-part timing of this tree (and of ``--base``), interleaved."""
    with tempfile.TemporaryDirectory(prefix='ghc-gait-bench-', dir=args.work_dir) as tmp:
        variants = {'this tree': _start_worker(None, args.threads, os.path.join(tmp, 'c1'))}
        if args.base:
            old = _export(args.base, os.path.join(tmp, 'src'))
            variants[f'git {args.base}'] = _start_worker(old, args.threads,
                                                         os.path.join(tmp, 'c2'))
        for proc in variants.values():
            json.loads(proc.stdout.readline())
        results = {name: [] for name in variants}
        for rep in range(args.reps):
            names = list(variants)[::1 if rep % 2 == 0 else -1]
            for name in names:
                results[name].append(_ask(variants[name], str(rep)))
        for proc in variants.values():
            proc.stdin.close()
            proc.wait(timeout=30)
    report = summarise(results)
    print(render(report, args.threads, args.reps), end='')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump({'report': report, 'runs': results}, stream, indent=1)
    return 0


def render(report: dict, threads: int, reps: int) -> str:
    """Markdown of a breakdown report."""
    names = list(report)
    lines = [f'New-gait `Solver.solve`, 161 points, σ = {SIGMA} m, {threads} threads, '
             f'{reps} repetitions per variant, interleaved (medians, p99 in brackets) [ms]',
             '', '| part | ' + ' | '.join(names) + ' |', '|---|' + '---|' * len(names)]
    found = {p for r in report.values() for p in r['parts']}
    parts = [p for p in PART_ORDER if p in found] + sorted(found - set(PART_ORDER))
    for part in parts:
        cells = [f"{r['parts'][part]['median']:.3f}" if part in r['parts'] else '-'
                 for r in report.values()]
        lines.append(f'| {PART_TITLES.get(part, part)} | ' + ' | '.join(cells) + ' |')
    for key, title in (('solve', 'whole solve'), ('cpu', 'CPU time per solve (process)'),
                       ('reference', 'straightforward numba reference')):
        lines.append(f'| **{title}** | ' + ' | '.join(
            f"**{r[key]['median']:.3f}** ({r[key]['p99']:.2f})" for r in report.values())
            + ' |')
    lines.append('| one-step maps of the Newton (median; the old code does not count them) | '
                 + ' | '.join(f"{r['newton_maps']:g}" for r in report.values()) + ' |')
    lines.append('| solve / reference (median of per-repetition ratios) | ' + ' | '.join(
        f"{r['ratio']:.3f}" for r in report.values()) + ' |')
    return '\n'.join(lines) + '\n'


def random_walk(table, n: int, seed: int, step=(0.003, 0.005, 0.0005)) -> list[dict]:
    """Gaits a small random step apart, reflected at the table's bounds."""
    from ground_height_corrector import table as ktable
    rng = np.random.default_rng(seed)
    lo = np.array([a[0] for a in table.axes])
    hi = np.array([a[-1] for a in table.axes])
    g = 0.5 * (lo + hi)
    out = []
    for _ in range(n):
        g = g + rng.normal(0.0, step)
        g = np.where(g < lo, 2 * lo - g, np.where(g > hi, 2 * hi - g, g))
        walking = {name: round(float(v), 6) for name, v in zip(ktable.AXES, g)}
        walking['double_support_ratio'] = table.double_support_ratio
        out.append(walking)
    return out


def varying(args) -> int:
    """Exact solve vs table answer, walking parameters changing a little every estimate."""
    import numba

    from ground_height_corrector import table as ktable
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config(args.config)
    table = ktable.load(args.table, config)
    numba.set_num_threads(args.threads)
    exact = Solver(config, num_threads=args.threads)
    tabled = Solver(config, num_threads=args.threads, table=table)
    exact.warm_up()
    tabled.warm_up()
    gaits = random_walk(table, args.estimates, args.seed)
    rng = np.random.default_rng(args.seed + 1)
    times = {'exact': [], 'table': []}
    cpu = {'exact': [], 'table': []}
    diffs = {}
    for i, walking in enumerate(gaits):
        sigma = float(rng.choice(args.sigmas))
        mu = float(rng.uniform(-0.05, 0.05))
        z = {}
        order = ('exact', 'table') if i % 2 == 0 else ('table', 'exact')
        for name in order:
            c0, w0 = time.process_time(), time.perf_counter()
            if name == 'exact':
                solution = exact.solve(mu, sigma, walking)
            else:
                solution = tabled.solve_table(mu, sigma, walking)
            times[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
            z[name] = solution.z_exp
        diffs.setdefault(sigma, []).append(abs(z['table'] - z['exact']))
    lines = [f'{len(gaits)} estimates, each with new walking parameters (random walk, steps '
             'of 3 mm in s, 5 ms in T, 0.5 mm in h, inside the table), σ drawn from '
             f'{", ".join(f"{1e3 * s:g}" for s in args.sigmas)} mm, {args.threads} threads, '
             'exact and table interleaved.', '',
             '| path | median [ms] | p99 [ms] | CPU median [ms] | CPU p99 [ms] |',
             '|---|---|---|---|---|']
    for name in times:
        t, c = _summary(times[name]), _summary(cpu[name])
        lines.append(f"| {name} | {t['median']:.3f} | {t['p99']:.3f} | {c['median']:.3f} | "
                     f"{c['p99']:.3f} |")
    lines += ['', '| σ [mm] | estimates | z_exp table − exact: max [mm] | p95 [mm] |',
              '|---|---|---|---|']
    for sigma in sorted(diffs):
        v = 1e3 * np.asarray(diffs[sigma])
        lines.append(f'| {1e3 * sigma:g} | {v.size} | {v.max():.3f} | '
                     f'{np.percentile(v, 95):.3f} |')
    print('\n'.join(lines))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser."""
    parser = argparse.ArgumentParser(prog='python -m ground_height_corrector.bench.new_gait',
                                     description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    brk = sub.add_parser('breakdown', help='a new-gait solve part by part')
    brk.add_argument('--base', default=None, help='git revision to compare with')
    brk.add_argument('--reps', type=int, default=60)
    brk.add_argument('--threads', type=int, default=2)
    brk.add_argument('--json', default=None, help='also write the raw numbers here')
    brk.add_argument('--work-dir', default=None, help='where the temporary code copy and '
                     'numba caches go (default: the system temporary directory)')
    brk.set_defaults(func=breakdown)
    var = sub.add_parser('varying', help='walking parameters changing every estimate')
    var.add_argument('--table', required=True, help='K table file (table build)')
    var.add_argument('--estimates', type=int, default=200)
    var.add_argument('--threads', type=int, default=2)
    var.add_argument('--seed', type=int, default=7)
    var.add_argument('--sigmas', type=float, nargs='+', default=[0.005, 0.01, 0.02])
    var.add_argument('--config', default=None)
    var.set_defaults(func=varying)
    return parser


def main(argv=None) -> int:
    """Entry point."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['--worker']:
        return _worker_main(int(argv[1]))
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
