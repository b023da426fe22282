"""Run the selected items and write the report (``python -m ground_height_corrector.bench``)."""

import argparse
import datetime
import json
import os
import sys
import time
import traceback

import numba

from ground_height_corrector.bench.batch import bench_numpy_batch
from ground_height_corrector.bench.cold_start import bench_cold_start
from ground_height_corrector.bench import markers as marker_bench
from ground_height_corrector.bench.common import ITEM_NAMES, ITEMS, log
from ground_height_corrector.bench.look_ahead import bench_look_ahead
from ground_height_corrector.bench.new_gait import bench_breakdown
from ground_height_corrector.bench.node_e2e import bench_node, bench_varying
from ground_height_corrector.bench.report import (
    _load, code_revision, cpu_snapshot, machine_info, other_load, plot, render_markdown,
    targets)
from ground_height_corrector.bench.single_run import bench_single_run
from ground_height_corrector.bench.solve import bench_solve
from ground_height_corrector.bench.swing import bench_swing
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser."""
    parser = argparse.ArgumentParser(
        prog='python -m ground_height_corrector.bench',
        description='Benchmarks, side by side in one process; writes '
                    '<out>/results.md, results.json and PNG plots.')
    parser.add_argument('--quick', action='store_true',
                        help='fewer repetitions (a smoke run; numbers are noisier)')
    parser.add_argument('--out', default='bench', help='output directory (default: bench)')
    parser.add_argument('--items', default=','.join(ITEMS),
                        help=f'comma-separated subset of {",".join(ITEMS)} (default: all)')
    parser.add_argument('--only', default=None, metavar='ITEMS',
                        help=f'the same as --items, by number or name ({", ".join(ITEM_NAMES)})')
    parser.add_argument('--json', default=None, metavar='FILE',
                        help="also write the run's headline figures (and every result) to FILE")
    parser.add_argument('--config', default=None, help='parameter file merged over the defaults')
    parser.add_argument('--reps', type=int, default=None,
                        help='repetitions of every full-solve variant (default 100, quick 30)')
    parser.add_argument('--estimates', type=int, default=None,
                        help='measured estimates per node run (default 300, quick 60)')
    parser.add_argument('--executors', default='multi,single',
                        help='node executors to measure: multi, single or both')
    parser.add_argument('--table', default=None,
                        help='K table file for item 7 (default: build one; quick: a small one)')
    parser.add_argument('--cold-reps', type=int, default=None,
                        help='cold starts with an empty numba cache (default 2, quick 1)')
    return parser


def main(argv=None) -> int:
    """Run the selected benchmarks and write the report; 0 if every item ran."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['--']:      # `ground-height-corrector bench -- --quick ...`
        argv = argv[1:]
    opts = build_parser().parse_args(argv)
    quick = opts.quick
    opts.reps = opts.reps or (30 if quick else 100)
    opts.kernel_reps = 30 if quick else 100
    opts.slow_reps = 1 if quick else 3
    opts.numpy_reps = 2 if quick else 5
    opts.estimates = opts.estimates or (60 if quick else 300)
    opts.node_warmup = 10
    opts.node_gap = 0.01
    opts.cold_reps = 1 if quick and opts.cold_reps is None else (opts.cold_reps or 2)
    opts.warm_reps = 1 if quick else 3
    opts.executors = [e.strip() for e in opts.executors.split(',') if e.strip()]
    if any(e not in ('multi', 'single') for e in opts.executors):
        build_parser().error('--executors takes multi, single or multi,single')
    selected = opts.items if opts.only is None else opts.only
    items = [ITEM_NAMES.get(i.strip(), i.strip()) for i in selected.split(',') if i.strip()]
    if any(i not in ITEMS for i in items):
        build_parser().error(f'--items takes a subset of {",".join(ITEMS)} '
                             f'(--only also {",".join(ITEM_NAMES)})')
    os.makedirs(opts.out, exist_ok=True)
    config = load_config(opts.config)
    command = 'python -m ground_height_corrector.bench' + ''.join(f' {a}' for a in argv)
    start = time.perf_counter()
    info = machine_info()
    info['date'] = datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')
    info['load_start'] = _load()
    info['code'] = code_revision()
    info['via_make'] = bool(os.environ.get('MAKELEVEL'))
    info['ros'] = (f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID')}, discovery "
                   f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")
    log(f'warming up the kernels ({numba.config.NUMBA_NUM_THREADS} threads)')
    Solver(config).warm_up()
    functions = {'1': bench_single_run, '2': bench_solve, '3': bench_numpy_batch,
                 '4': bench_node, '5': bench_cold_start, '6': bench_breakdown,
                 '7': bench_varying, '8': bench_swing, '9': bench_look_ahead,
                 '10': marker_bench.bench_markers}
    titles = {'1': 'one simulation: kernel vs NumPy reference vs solve_ivp',
              '2': 'full solve: grids x threads x horizons', '3': 'NumPy-vectorised batch',
              '4': 'node end to end', '5': 'cold start',
              '6': 'new-gait solve part by part',
              '7': 'node end to end, walking parameters varying every step, with/without table',
              '8': 'joint solve (4 swing heights) vs single-height solve',
              '9': 'look-ahead answer against its lane floor, and through the node',
              '10': 'RViz markers on vs off: node CPU per estimate'}
    results = {}
    loads = {}
    info['loads'] = loads
    failed = False
    for item in sorted(items):
        log(f'item {item}: {titles[item]}')
        before = cpu_snapshot()
        try:
            results[item] = functions[item](config, opts)
        except Exception as exc:  # noqa: BLE001 - report the failure, keep the others
            failed = True
            results[item] = {'error': f'{type(exc).__name__}: {exc}\n{traceback.format_exc()}'}
            log(f'item {item} failed: {exc}')
        loads[item] = other_load(before, cpu_snapshot())
        log(f'  other processes used {loads[item]["others"]:.2f} cores meanwhile')
    info['threading_layer'] = machine_info().get('threading_layer')
    elapsed = time.perf_counter() - start
    plots = plot(results, opts.out)
    text = render_markdown(results, info, command, elapsed, opts)
    text += '\n'.join(marker_bench.markdown(results.get('10'))) + '\n'
    with open(os.path.join(opts.out, 'results.md'), 'w', encoding='utf-8') as stream:
        stream.write(text)
    with open(os.path.join(opts.out, 'results.json'), 'w', encoding='utf-8') as stream:
        json.dump({'command': command, 'machine': info, 'elapsed_s': elapsed,
                   'results': results, 'plots': plots}, stream, indent=1, default=str)
    if opts.json:
        headline = {}
        for value in results.values():
            if isinstance(value, dict):
                headline.update(value.get('headline', {}))
        with open(opts.json, 'w', encoding='utf-8') as stream:
            json.dump({**headline, 'command': command, 'machine': info, 'results': results},
                      stream, indent=1, default=str)
    for name, measured, ok in targets(results) + marker_bench.targets(results.get('10')):
        log(f'{"MET   " if ok else "MISSED"} {name}: {measured}')
    log(f'wrote {os.path.join(opts.out, "results.md")} in {elapsed:.0f} s')
    return 1 if failed else 0
