"""Item 8: the joint solve (ẑ and the swing height) side by side with the single-height solve.

Both solvers get the same never-repeating walking parameters (a new gait every
repetition, so every solve simulates), interleaved repetition by repetition on
2 threads: the single-height ``Solver.solve`` (161 z̃ points) and the same solve
with ``solver.swing_heights`` = 0.03, 0.04, 0.05, 0.06 m (the nominal 161 lanes and,
for each other candidate, the z̃ >= 0 half, in one batch). Also the cached path
(the same walking parameters again) of both, and a check that the nominal K curve
of the joint solve is bit for bit the single-height one.
"""

import numba
import numpy as np

from ground_height_corrector.bench.common import SIGMA, log, summary, timed, walking_set
from ground_height_corrector.solver import Solver

HEIGHTS = (0.03, 0.04, 0.05, 0.06)
THREADS = 2
TARGET_RATIO = 2.5
TARGET_MS = 16.0


def bench_swing(config, opts) -> dict:
    """Medians of both solves, their ratio, the cached paths and the agreement check."""
    threads = min(THREADS, numba.config.NUMBA_NUM_THREADS)
    single = Solver(config, num_threads=threads)
    joint = Solver(config.replace(solver={'swing_heights': HEIGHTS}), num_threads=threads)
    single.warm_up()
    joint.warm_up()
    times = {'single': [], 'joint': [], 'single_cached': [], 'joint_cached': []}
    lanes, identical, heights = [], True, []
    for rep in range(opts.reps):
        walking = walking_set(1000 + rep, config.walking)
        order = (('single', single), ('joint', joint))
        for name, solver in (order if rep % 2 == 0 else order[::-1]):
            seconds, solution = timed(solver.solve, 0.0, SIGMA, walking)
            times[name].append(seconds)
            seconds, again = timed(solver.solve, 0.003, SIGMA, walking)
            times[name + '_cached'].append(seconds)
            if name == 'joint':
                lanes.append(solution.simulated)
                heights.append(solution.swing_height)
                joint_k = solution.curve.k
            else:
                single_k = solution.curve.k
        identical &= bool(np.array_equal(single_k, joint_k))
        if (rep + 1) % 20 == 0:
            log(f'  swing repetition {rep + 1}/{opts.reps}')
    out = {name: summary(values) for name, values in times.items()}
    out.update({'ratio': out['joint']['median'] / out['single']['median'],
                'heights': list(HEIGHTS), 'threads': threads, 'reps': opts.reps,
                'sigma': SIGMA, 'lanes_joint': int(np.median(lanes)),
                'lanes_single': config.solver.grid_points,
                'nominal_identical': identical,
                'swing_heights_chosen': sorted(set(float(h) for h in heights))})
    return out


def markdown(r) -> list:
    """Render the report section of item 8."""
    rows = [('single height', 'single', 'single_cached'),
            ('4 swing heights', 'joint', 'joint_cached')]
    out = ['## 8. Joint solve: ẑ and the swing height', '',
           f"σ = {r['sigma']} m, {r['threads']} threads, a new gait every repetition "
           f"({r['reps']} repetitions, both interleaved). The joint solve simulates "
           f"{r['lanes_joint']} lanes in one batch (the single one {r['lanes_single']}); its "
           f"nominal K curve is {'bit for bit' if r['nominal_identical'] else '**not**'} the "
           'single-height one.', '',
           '| solve | median [ms] | p99 [ms] | cached median [ms] | cached p99 [ms] |',
           '|---|---|---|---|---|']
    for label, full, cached in rows:
        f, c = r[full], r[cached]
        out.append(f"| {label} | {f['median']:.2f} | {f['p99']:.2f} | {c['median']:.3f} | "
                   f"{c['p99']:.3f} |")
    out += ['', f"Ratio joint / single (medians): {r['ratio']:.2f}.", '']
    return out
