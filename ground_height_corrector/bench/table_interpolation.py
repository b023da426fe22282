"""How fine must a K table be? Interpolation error against exact solves, by resolution.

    python -m ground_height_corrector.bench.table_interpolation [--out doc/table/interpolation.md]
        [--gaits 60] [--seed 1] [--step-lengths 0.25:0.45:17] [--step-durations 0.7:0.9:5]
        [--swing-heights 0.025:0.035:5]

Builds one fine table over the range, derives every coarser table from it by
keeping every k-th node of each axis (so all are built from the same exact
curves), draws random gaits uniformly inside the range and compares, for
σ = 5/10/20 mm, the table's z_exp with the exact solve's (``Solver.solve``, cold
start), and the interpolated K curve with the exact one on the exact solve's
grid. Writes a Markdown results file with the command that produced it.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

import numpy as np

from ground_height_corrector import table as ktable
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver

SIGMAS = (0.005, 0.01, 0.02)
LIMIT_M = 2e-4                       # [m] the z_exp error the table must keep


def subsample(table: ktable.KTable, strides: tuple) -> ktable.KTable:
    """Return the table with every k-th node of each axis (the ends kept: strides must divide)."""
    sel = tuple(slice(None, None, s) for s in strides)
    axes = tuple(a[s] for a, s in zip(table.axes, sel))
    return ktable.KTable(axes, table.z, table.k[sel], table.falls[sel], table.periodic[sel],
                         table.double_support_ratio, table.sigma_range, table.fingerprint,
                         table.model, table.build_seconds * np.prod([a.size for a in axes])
                         / table.gaits)


def strides_of(size: int) -> list[int]:
    """Strides that keep both ends of an axis of ``size`` nodes."""
    return [s for s in (1, 2, 4, 8, 16) if s < size and (size - 1) % s == 0] or [1]


def random_gaits(table: ktable.KTable, n: int, seed: int) -> list[dict]:
    """Gaits drawn uniformly inside the table's range (the ratio as built)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        values = {name: float(rng.uniform(a[0], a[-1]))
                  for name, a in zip(ktable.AXES, table.axes)}
        values['double_support_ratio'] = table.double_support_ratio
        out.append(values)
    return out


def exact_answers(config, gaits, spacing=None) -> list[dict]:
    """Exact z_exp and K curve per gait and σ (cold start: independent of the order).

    ``spacing``: simulate every σ's grid at this z̃ spacing instead of with the
    configured number of points (the reference at the table's own resolution).
    """
    answers = []
    solvers = {}
    for sigma in SIGMAS:
        cfg = config
        if spacing is not None:
            half = Solver(config).half_width(sigma)
            cfg = config.replace(solver={'grid_points': int(round(2 * half / spacing)) + 1})
        solvers[sigma] = Solver(cfg, warm_start=False)
    for walking in gaits:
        row = {}
        for sigma, solver in solvers.items():
            solution = solver.solve(0.0, sigma, walking, use_cache=False)
            row[sigma] = (solution.z_exp, solution.curve.z, solution.curve.k, solution.optimum)
        answers.append(row)
    return answers


def errors(config, table, gaits, answers, cliffs=None) -> dict:
    """z_exp errors per σ and K-curve errors of ``table`` against the exact answers.

    ``cliffs``: interpolate the fall cliffs as positions (None: the solver's default).
    """
    solver = Solver(config, table=table, table_cliffs=cliffs)
    cliffs = solver.table_cliffs
    z_err = {sigma: [] for sigma in SIGMAS}
    regret = {sigma: [] for sigma in SIGMAS}
    k_max, k_mean, k_far = [], [], []
    for walking, row in zip(gaits, answers):
        curve = table.curve(walking, cliffs)
        for sigma in SIGMAS:
            z_exact, z, k, optimum = row[sigma]
            z_table = solver.solve_table(0.0, sigma, walking).z_exp
            z_err[sigma].append(abs(z_table - z_exact))
            # What planning at the table's height costs on the exact curve, over the
            # optimum (J interpolated on the exact solve's global search grid).
            regret[sigma].append(max(0.0, float(np.interp(z_table, optimum.deltas,
                                                          optimum.costs)) - optimum.cost))
            # K on the exact grid: the table's curve at the same z̃ (nodes coincide).
            idx = np.rint((z - table.z[0]) / table.spacing).astype(int)
            diff = np.abs(curve[idx] - k)
            if sigma == SIGMAS[1]:
                k_max.append(diff.max())
                k_mean.append(diff.mean())
                k_far.append(np.mean(diff > 0.01))
    return {'z': {s: (float(np.max(v)), float(np.percentile(v, 95))) for s, v in z_err.items()},
            'regret': {s: (float(np.max(v)), float(np.percentile(v, 95)))
                       for s, v in regret.items()},
            'k_max': float(np.max(k_max)), 'k_mean': float(np.mean(k_mean)),
            'k_far': float(np.mean(k_far))}


def main(argv=None) -> int:
    """Run the study and write the results file."""
    parser = argparse.ArgumentParser(
        prog='python -m ground_height_corrector.bench.table_interpolation',
        description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='doc/table/interpolation.md')
    parser.add_argument('--gaits', type=int, default=60)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--step-lengths', default='0.25:0.45:17')
    parser.add_argument('--step-durations', default='0.7:0.9:5')
    parser.add_argument('--swing-heights', default='0.025:0.035:5')
    parser.add_argument('--config', default=None)
    args = parser.parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    config = load_config(args.config)
    axes = {name: ktable.parse_axis(getattr(args, option), name)
            for name, option in zip(ktable.AXES, ('step_lengths', 'step_durations',
                                                  'swing_heights'))}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    start = time.perf_counter()
    default_cliffs = Solver(config).table_cliffs
    fine = ktable.build(config, axes, (0.005, 0.02))
    print(f'fine table: {fine.gaits} gaits in {fine.build_seconds:.1f} s', file=sys.stderr)
    gaits = random_gaits(fine, args.gaits, args.seed)
    answers = exact_answers(config, gaits)
    fine_answers = exact_answers(config, gaits, fine.spacing)
    print(f'{len(gaits)} exact gaits × {len(SIGMAS)} σ done', file=sys.stderr)
    own = {s: [abs(a[s][0] - b[s][0]) for a, b in zip(answers, fine_answers)] for s in SIGMAS}
    rows = []
    for strides in itertools.product(*(strides_of(a.size) for a in fine.axes)):
        table = subsample(fine, strides)
        tmp = f'{args.out}.tmp.npz'
        table.save(tmp)
        disk = os.path.getsize(tmp)
        os.unlink(tmp)
        rows.append((table, disk, errors(config, table, gaits, answers),
                     errors(config, table, gaits, fine_answers),
                     errors(config, table, gaits, fine_answers, cliffs=not default_cliffs)))
    rows.sort(key=lambda r: r[0].gaits)
    text = render(rows, fine, gaits, argv, time.perf_counter() - start, own, default_cliffs)
    with open(args.out, 'w', encoding='utf-8') as stream:
        stream.write(text)
    print(text)
    return 0


def _nodes(table) -> str:
    return ' × '.join(str(a.size) for a in table.axes)


def render(rows, fine, gaits, argv, seconds, own, cliffs) -> str:
    """Markdown of the study."""
    def spacing(a):
        return f'{a[1] - a[0]:.4g}' if a.size > 1 else '-'

    def mode(on):
        return ('fall cliffs interpolated as positions' if on
                else 'K and the fall indicator interpolated node value by node value')

    def worst(e):
        return max(v[0] for v in e['z'].values())
    ok = [r for r in rows if worst(r[3]) <= LIMIT_M]
    best = min(ok, key=lambda r: r[0].gaits) if ok else None
    own_text = ', '.join(f'σ = {1e3 * s:g} mm: {1e3 * max(v):.3f} mm max '
                         f'({1e3 * np.percentile(v, 95):.3f} p95)' for s, v in own.items())
    lines = ['# K table: interpolation error against exact solves', '',
             'Command:', '', '```',
             'python -m ground_height_corrector.bench.table_interpolation'
             + ''.join(f' {a}' for a in argv),
             '```', '',
             f'Range: s {fine.axes[0][0]}–{fine.axes[0][-1]} m, T {fine.axes[1][0]}–'
             f'{fine.axes[1][-1]} s, h {fine.axes[2][0]}–{fine.axes[2][-1]} m, '
             f'double-support ratio {fine.double_support_ratio}; default model and K '
             f'({", ".join(fine.model["indicator"]["names"])}, objective '
             f'{fine.model["indicator"]["objective"]}, fall penalty '
             f'{fine.model["indicator"]["fall_penalty"]:g}). z̃ grid: {fine.z.size} points, '
             f'{1e3 * fine.spacing:.3f} mm apart, ±{1e3 * fine.z[-1]:.0f} mm (σ served '
             f'{1e3 * fine.sigma_range[0]:g}–{1e3 * fine.sigma_range[1]:g} mm). '
             f'{len(gaits)} random gaits uniform in the range. Every table is the fine one '
             f'({_nodes(fine)} nodes, built in {fine.build_seconds:.0f} s on 2 processes on '
             'a shared, loaded machine) with every k-th node kept. Study run time '
             f'{seconds:.0f} s.', '',
             'Two exact references per gait and σ (`Solver.solve`, cold start): **fine** = '
             f'simulated at the table\'s z̃ spacing ({1e3 * fine.spacing:.3f} mm), and '
             '**161** = the configured 161 points on ±6σ (0.375 / 0.75 / 1.5 mm apart for '
             'σ = 5 / 10 / 20 mm). The 161-point solve itself differs from the fine one by '
             f'{own_text}: a fall cliff is only located to within its grid spacing, and '
             'at σ = 20 mm the cliffs (−33 to −41 mm and +25 mm) carry the optimum. The '
             'table answers on its full z̃ resolution, so the fine reference is the one it '
             'converges to.', '',
             'z_exp error = |z_exp(table) − z_exp(exact)| [mm], max (p95) over the gaits. '
             'K error against the fine reference for σ = 10 mm: max, mean, and the share of '
             'grid points off by more than 0.01 (a fall cliff between the gait nodes). '
             'Regret = J(exact curve) at the table\'s z_exp minus the exact optimum J, '
             'against the fine reference, max (p95): what a z_exp error costs where the '
             'optimum is flat. '
             f'The solver\'s default for this objective: {mode(cliffs)}; the "other" columns '
             f'are {mode(not cliffs)}, against the fine reference.', '',
             '| nodes s × T × h | Δs [m] | ΔT [s] | Δh [m] | gaits | vs fine σ=5 | σ=10 | '
             'σ=20 | vs 161 σ=5 | σ=10 | σ=20 | other σ=5 | σ=10 | σ=20 | regret σ=5 | σ=10 '
             '| σ=20 | K err max | K err mean | K pts > 0.01 | file [kB] | memory [kB] | '
             'build (est.) [s] | ≤ 0.2 mm vs fine |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|'
             '---|---|---|---|']
    for table, disk, e161, efine, eother in rows:
        def zs(e):
            return ' | '.join(f'{1e3 * e["z"][s][0]:.3f} ({1e3 * e["z"][s][1]:.3f})'
                              for s in SIGMAS)

        def regrets(e):
            return ' | '.join(f'{e["regret"][s][0]:.4f} ({e["regret"][s][1]:.4f})'
                              for s in SIGMAS)
        mark = ' **←**' if best is not None and table is best[0] else ''
        lines.append(f'| {_nodes(table)} | {spacing(table.axes[0])} | {spacing(table.axes[1])}'
                     f' | {spacing(table.axes[2])} | {table.gaits} | {zs(efine)} | {zs(e161)} | '
                     f'{zs(eother)} | {regrets(efine)} | '
                     f'{efine["k_max"]:.3f} | {efine["k_mean"]:.4f} | '
                     f'{100 * efine["k_far"]:.1f} % | {disk / 1e3:.0f} | '
                     f'{table.nbytes / 1e3:.0f} | {table.build_seconds:.1f} | '
                     f'{"yes" if worst(efine) <= LIMIT_M else "no"}{mark} |')
    lines.append('')
    if best is not None:
        table, disk, e161, efine, _ = best
        lines += [f'Smallest table with every z_exp error ≤ {1e3 * LIMIT_M:g} mm against the '
                  f'fine exact solve: {_nodes(table)} nodes ({table.gaits} gaits), '
                  f'{disk / 1e3:.0f} kB on disk, {table.nbytes / 1e3:.0f} kB in memory, about '
                  f'{table.build_seconds:.0f} s to build on 2 processes (build time scales '
                  'with the gait count).', '']
    else:
        lines += [f'No table of this study keeps every z_exp error ≤ {1e3 * LIMIT_M:g} mm '
                  'against the fine exact solve.', '']
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
