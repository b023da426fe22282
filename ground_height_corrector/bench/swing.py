"""Item 8: the joint solve (ẑ and the swing height) side by side with the single-height solve.

Both solvers get the same never-repeating walking parameters (a new gait every
repetition, so every solve simulates), interleaved repetition by repetition on
2 threads: the single-height ``Solver.solve`` (161 z̃ points) and the same solve
with ``solver.swing_heights`` = 0.03, 0.04, 0.05, 0.06 m (the nominal 161 lanes and,
for each other candidate, the z̃ >= 0 half, in one batch). Also the cached path
(the same walking parameters again) of both, and a check that the nominal K curve
of the joint solve is bit for bit the single-height one.

Then the node end to end over loopback DDS with swing heights off and on, cached
walking parameters (the robot's common case), in alternating blocks of estimates
(a fresh node per block), so that both see the same machine load.
"""

import numba
import numpy as np

from ground_height_corrector.bench.common import SIGMA, log, summary, timed, walking_set
from ground_height_corrector.solver import Solver

HEIGHTS = (0.03, 0.04, 0.05, 0.06)
THREADS = 2
TARGET_RATIO = 2.5
TARGET_MS = 16.0
TARGET_E2E_FRACTION = 0.02      # cached answers with swing heights on: p99 <= 2 % of T
NODE_BLOCKS = 4                 # alternating blocks per variant (quick: 2)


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
    out['node'] = bench_swing_node(config, opts)
    return out


def bench_swing_node(config, opts) -> dict:
    """Publish -> corrected_surface through the node, swing heights off and on, cached gait."""
    from ground_height_corrector.bench.node_e2e import NodeBench, run_alternating
    blocks = 2 if opts.quick else NODE_BLOCKS
    per_block = max(1, opts.estimates // blocks)
    variants = {'off': {}, 'on': {'solver.swing_heights': list(HEIGHTS)}}
    with NodeBench(config, opts) as bench:
        merged = run_alternating(bench, variants, blocks, per_block, opts, 'cached',
                                 label='swing node, swing heights')
    return {'blocks': blocks, 'estimates': blocks * per_block,
            'period_ms': 1e3 * config.walking.step_duration, 'variants': merged}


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
    node = r.get('node')
    if node:
        out += [f"Through the node, cached walking parameters, single-threaded executor, "
                f"{node['estimates']} estimates per variant in {node['blocks']} alternating "
                'blocks (publish -> corrected_surface over loopback DDS):', '',
                '| swing heights | median [ms] | p99 [ms] | p99 / T | inside the node p50 [ms] '
                '| CPU per estimate [ms] | lost |',
                '|---|---|---|---|---|---|---|']
        for name, v in node['variants'].items():
            lat = v['latency']
            out.append(f"| {name} | {lat['median']:.2f} | {lat['p99']:.2f} | "
                       f"{100 * lat['p99'] / node['period_ms']:.2f} % | "
                       f"{v['node_latency_p50']:.3f} | {v['cpu_per_estimate_ms']:.2f} | "
                       f"{v['lost']} |")
        out.append('')
    return out


def targets(r) -> list:
    """(target, measured, met) rows of item 8."""
    med = r['joint']['median']
    rows = [('Joint solve, 4 swing heights x 161 points, new walking parameters, '
             '2 threads: median <= 16 ms and <= 2.5x the single-height solve',
             f"{med:.2f} ms = {r['ratio']:.2f}x the single-height "
             f"{r['single']['median']:.2f} ms; cached {r['joint_cached']['median']:.3f} ms",
             med <= TARGET_MS and r['ratio'] <= TARGET_RATIO)]
    node = r.get('node')
    if node:
        on, off = node['variants']['on']['latency'], node['variants']['off']['latency']
        rows.append(('End to end with swing heights on, cached walking parameters: '
                     'p99 <= 2 % of T (16 ms)',
                     f"{on['p99']:.2f} ms = {100 * on['p99'] / node['period_ms']:.2f} % of "
                     f"T (swing heights off: {off['p99']:.2f} ms)",
                     on['p99'] <= TARGET_E2E_FRACTION * node['period_ms']))
    return rows
