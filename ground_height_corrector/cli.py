"""Command line: ``ground-height-corrector SUBCOMMAND``.

Subcommands: optimize, analyze, table, demo, evaluate, replay, validate, calibrate, bench.
Each checks its arguments like the node checks its inputs.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import statistics
import sys

import numpy as np

from ground_height_corrector import checks
from ground_height_corrector.bags.reader import BagError
from ground_height_corrector.model.params import ConfigError, load_config
from ground_height_corrector.optimize import OBJECTIVES


def _config(args, **groups):
    config = load_config(args.config)
    return config.replace(**groups) if groups else config


def cmd_optimize(args) -> int:
    """Eq. 5 for one perceived height: print one JSON object."""
    from ground_height_corrector.model.indicators import COST_INDICATORS
    from ground_height_corrector.solver import Solver
    walking = {'step_length': args.step_length}
    for name in ('step_duration', 'swing_height', 'double_support_ratio'):
        if getattr(args, name) is not None:
            walking[name] = getattr(args, name)
    groups = {'walking': walking}
    if args.indicator:
        if args.indicator not in COST_INDICATORS:
            raise ConfigError(f'--indicator {args.indicator!r}: choose from '
                              f'{sorted(COST_INDICATORS)}')
        base = load_config(args.config).indicator
        scale = {'t_sat': 0.5, 'L0_min_drop': 20.0, 'cop_margin_loss': 0.136}.get(
            args.indicator, base.scales[0])
        groups['indicator'] = {'names': [args.indicator], 'weights': [1.0], 'scales': [scale]}
    for name in ('objective', 'fall_penalty'):
        if getattr(args, name) is not None:
            groups.setdefault('indicator', {})[name] = getattr(args, name)
    if args.grid is not None:
        groups['solver'] = {'grid_points': args.grid}
    if args.distribution:
        groups.setdefault('solver', {})['distribution'] = args.distribution
    swing = args.swing_heights is not None
    if swing:
        from ground_height_corrector.sim.evaluate import parse_swing_heights
        groups.setdefault('solver', {})['swing_heights'] = parse_swing_heights(args.swing_heights)
    if args.swing_cost is not None:
        groups.setdefault('solver', {})['swing_cost'] = args.swing_cost
    config = _config(args, **groups)
    # The node's checks of an estimate; a typed height is also bounded (see checks).
    checks.require(checks.height(args.height, '--height', checks.TYPED_HEIGHT_LIMIT),
                   checks.sigma(args.sigma, config.node.max_variance))
    if args.repeat < 1:
        raise ConfigError(f'--repeat = {args.repeat} must be >= 1')
    table = None
    if args.table:
        from ground_height_corrector import table as ktable
        table = ktable.load(args.table, config)
    solver = Solver(config, table=table)
    startup_s = solver.warm_up()      # JIT / cache loading is never part of compute_ms
    times, solution = [], None
    for _ in range(args.repeat):
        # Walking parameters treated as new every time: no cached K curve. With a
        # table, a gait inside it is answered from the table (source 'table').
        solution = solver.solve_table(args.height, args.sigma, config.walking)
        if solution is None and config.solver.swing_heights:
            # The swing surface lives in the cache: a fresh solver per repeat keeps the
            # walking parameters new every time.
            solution = Solver(config, table=table).solve(args.height, args.sigma,
                                                         config.walking)
        elif solution is None:
            solution = solver.solve(args.height, args.sigma, config.walking, use_cache=False)
        times.append(solution.compute_ms)
    out = solution.as_dict()
    if config.solver.swing_heights:
        sol = config.solver
        h = solution.swing_height
        out.update({'swing_height': h if math.isfinite(h) else None,
                    'swing_heights': list(sol.swing_heights),
                    'swing_cost': sol.swing_cost})
    out.update({'indicator': solver.indicator_label(), 'step_length': config.walking.step_length,
                'distribution': config.solver.distribution,
                'compute_ms': statistics.median(times), 'repeat': len(times),
                'startup_s': startup_s})
    print(json.dumps(out, allow_nan=False))      # strict JSON, or an error
    return 0


def cmd_analyze(args) -> int:
    """Run the paper's Sec. IV study: CSV and figures (J with the paper's cost)."""
    from ground_height_corrector import analysis
    from ground_height_corrector.model.indicators import PAPER_COST
    from ground_height_corrector.solver import Solver
    config = _config(args, indicator=PAPER_COST)
    step_lengths = checks.numbers(args.step_lengths, '--step-lengths')
    for step_length in step_lengths:            # the walking schema, as the node checks it
        config.replace(walking={'step_length': step_length})
    z_real = analysis.z_grid(args.z_min, args.z_max, args.z_step)
    if args.swing_heights is not None:
        return _analyze_swing(args, config, step_lengths, z_real)
    progress = analysis.Progress(len(step_lengths), 'simulating')
    study = analysis.run_study(config, step_lengths, z_real, progress)
    os.makedirs(args.out, exist_ok=True)
    csv_path = os.path.join(args.out, 'indicators.csv')
    analysis.write_csv(study, csv_path)
    runs = len(step_lengths) * z_real.size
    print(f'{runs} runs of {config.simulation.horizon} s in {study.seconds:.2f} s '
          f'-> {csv_path}')
    if not args.no_figures:
        from ground_height_corrector import figures
        names, solutions = figures.all_figures(study, Solver(config), args.out)
        print('figures: ' + ', '.join(names))
        for sol in solutions:
            print(f'  sigma = {sol.sigma * 1000:4.1f} mm: z_exp,opt - mu = '
                  f'{sol.offset * 1000:+.2f} mm ({sol.optimum.cost:.4f} vs '
                  f'{sol.optimum.cost_at_mu:.4f} at mu)')
    return 0


def _analyze_swing(args, config, step_lengths, z_real) -> int:
    """``analyze --swing-heights``: the fall cliffs per swing height of the changed step."""
    import csv
    from ground_height_corrector import analysis
    from ground_height_corrector.sim.evaluate import parse_swing_heights
    heights = parse_swing_heights(args.swing_heights)
    rows = analysis.swing_sweep(config, step_lengths, heights, z_real)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, 'swing_sweep.csv')
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(analysis.SWING_CSV_COLUMNS)
        for row in rows:
            writer.writerows(row['rows'])
    print(f'{"s [m]":>6} {"h [m]":>6} {"EC fall from":>13} {"reason":>9} {"LC fall from":>13} '
          f'{"max|φ| +20 mm":>14}')
    for row in rows:
        def mm(v):
            return '-' if v is None else f'{1e3 * v:+.1f} mm'
        phi = row['abs_phi_max_at_20mm']
        print(f'{row["step_length"]:>6.3f} {row["swing_height"]:>6.3f} '
              f'{mm(row["ec_fall_from_m"]):>13} {row["ec_fall_reason"] or "-":>9} '
              f'{mm(row["lc_fall_from_m"]):>13} {"fell" if phi is None else f"{phi:.3f} rad":>14}')
    print(f'-> {path}')
    return 0


def cmd_table_build(args) -> int:
    """Build a K table over a grid of gaits and write it to a file."""
    from ground_height_corrector import analysis
    from ground_height_corrector import table as ktable
    config = _config(args)
    axes = {name: ktable.parse_axis(getattr(args, option), name)
            for name, option in (('step_length', 'step_lengths'),
                                 ('step_duration', 'step_durations'),
                                 ('swing_height', 'swing_heights'))
            if getattr(args, option) is not None}
    sigmas = ktable.parse_axis(args.sigmas, 'sigmas')
    count = int(np.prod([axes.get(n, np.linspace(*ktable.DEFAULT_AXES[n])).size
                         for n in ktable.AXES]))
    progress = analysis.Progress(count, 'table')
    table = ktable.build(config, axes, (sigmas[0], sigmas[-1]), args.processes, progress)
    table.save(args.out)
    print(json.dumps({'out': args.out, 'gaits': table.gaits, 'z_points': int(table.z.size),
                      'z_spacing_m': table.spacing, 'sigma_range_m': list(table.sigma_range),
                      'bytes_on_disk': os.path.getsize(args.out), 'bytes_in_memory': table.nbytes,
                      'build_s': round(table.build_seconds, 2),
                      'fingerprint': table.fingerprint}))
    return 0


def cmd_demo(args) -> int:
    """Closed-loop demo over ROS topics."""
    from ground_height_corrector.sim import demo
    return demo.main(args)


def cmd_replay(args) -> int:
    """Replay a recorded bag through the solver, without DDS."""
    from ground_height_corrector import replay
    return replay.main(args)


def cmd_evaluate(args) -> int:
    """ROS-free closed-loop evaluation of planning policies."""
    from ground_height_corrector.sim import evaluate
    return evaluate.main(args)


def cmd_validate(args) -> int:
    """Multibody (MuJoCo) validation of the reduced model."""
    from ground_height_corrector.validation import cli as validation_cli
    return validation_cli.main(args)


def cmd_calibrate(args) -> int:
    """Fit the reduced model's calibration terms to a reference robot."""
    from ground_height_corrector import calibrate
    return calibrate.main(args)


def cmd_bench(args) -> int:
    """Benchmarks, side by side in one process."""
    from ground_height_corrector.bench.run import main as bench_main
    return bench_main(args.bench_args)


def _add_subcommand(sub, name: str, help_text: str, func, module: str,
                    optional: bool = False):
    """Add subcommand ``name`` whose options come from ``module``'s ``add_arguments``.

    ``optional``: the module needs optional dependencies (rclpy, mcap, mujoco); if they
    are missing it adds no options, and the subcommand says what is missing when it runs.
    """
    parser = sub.add_parser(name, help=help_text)
    try:
        add = importlib.import_module(module).add_arguments
    except ImportError:
        if not optional:
            raise
    else:
        add(parser)
    parser.set_defaults(func=func)
    return parser


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of all subcommands."""
    parser = argparse.ArgumentParser(
        prog='ground-height-corrector',
        description='Optimal expected ground height for biped walking under perception '
                    'uncertainty (three-mass model, eq. 5).')
    parser.add_argument('--config', default=None,
                        help='parameter file (ROS params-file format) merged over the defaults')
    sub = parser.add_subparsers(dest='command', required=True)

    opt = sub.add_parser('optimize', help='z_exp,opt for one perceived height (JSON)')
    opt.add_argument('--height', type=float, required=True, help='perceived height mu [m]')
    opt.add_argument('--sigma', type=float, required=True, help='its standard deviation [m]')
    opt.add_argument('--step-length', type=float, required=True, help='step length s [m]')
    opt.add_argument('--step-duration', type=float, default=None, help='T [s]')
    opt.add_argument('--swing-height', type=float, default=None, help='h [m]')
    opt.add_argument('--double-support-ratio', type=float, default=None)
    opt.add_argument('--indicator', default=None, help='cost indicator K (default: config)')
    opt.add_argument('--objective', choices=OBJECTIVES, default=None,
                     help='expected_cost (eq. 5) or fall_probability (default: config)')
    opt.add_argument('--fall-penalty', type=float, default=None,
                     help='K of a fall (expected_cost) or weight of P_fall (default: config)')
    opt.add_argument('--distribution', choices=('truncated_gaussian', 'uniform'), default=None)
    opt.add_argument('--grid', type=int, default=None, help='z-tilde points simulated')
    opt.add_argument('--repeat', type=int, default=1,
                     help='report the median compute_ms of R solves (JIT always excluded)')
    opt.add_argument('--table', default=None,
                     help='K table file (table build): answer a gait inside it from the table')
    opt.add_argument('--swing-heights', default=None, metavar='H1,H2,...',
                     help='candidate swing heights [m] (solver.swing_heights): also choose h; '
                          'the JSON gets swing_height, fall_probability at (z_exp, h)')
    opt.add_argument('--swing-cost', type=float, default=None,
                     help='price of swing height per cm away from nominal (solver.swing_cost)')
    opt.set_defaults(func=cmd_optimize)

    tab = sub.add_parser('table', help='K tables over the walking-parameter space')
    tab_sub = tab.add_subparsers(dest='table_command', required=True)
    tb = tab_sub.add_parser('build', help='simulate K on a grid of gaits into a .npz file')
    tb.add_argument('--out', required=True, help='output file (.npz)')
    tb.add_argument('--step-lengths', default=None, metavar='A:B:N',
                    help='step-length axis [m] (default 0.25:0.45:5)')
    tb.add_argument('--step-durations', default=None, metavar='A:B:N',
                    help='step-duration axis [s] (default 0.7:0.9:3)')
    tb.add_argument('--swing-heights', default=None, metavar='A:B:N',
                    help='swing-height axis [m] (default 0.025:0.035:5)')
    tb.add_argument('--sigmas', default='0.005:0.01:2', metavar='A:B:N',
                    help='σ range served [m]: z̃ spans the solver grid of the largest at the '
                         'spacing of the smallest (default 0.005:0.01:2)')
    tb.add_argument('--processes', type=int, default=0, help='worker processes (0: all cores)')
    tb.set_defaults(func=cmd_table_build)

    ana = sub.add_parser('analyze', help="the paper's Section IV study: CSV and figures")
    ana.add_argument('--step-lengths', default='0.25,0.3,0.35,0.4,0.45')
    ana.add_argument('--z-min', type=float, default=-0.05)
    ana.add_argument('--z-max', type=float, default=0.03)
    ana.add_argument('--z-step', type=float, default=0.001)
    ana.add_argument('--out', required=True, help='output directory')
    ana.add_argument('--no-figures', action='store_true')
    ana.add_argument('--swing-heights', default=None, metavar='H1,H2,...',
                     help='instead: sweep the swing height of the step onto the changed '
                          'foothold [m]; prints the fall cliffs per h, writes swing_sweep.csv')
    ana.set_defaults(func=cmd_analyze)

    _add_subcommand(sub, 'demo', 'closed-loop walking demo over ROS topics', cmd_demo,
                    'ground_height_corrector.sim.demo', optional=True)
    _add_subcommand(sub, 'replay', 'feed a recorded bag (MCAP) through the solver: CSV, plot, '
                    'recorded vs replayed answers', cmd_replay,
                    'ground_height_corrector.replay', optional=True)
    _add_subcommand(sub, 'evaluate', 'closed-loop evaluation without ROS: policies, paired '
                    'statistics with 95 %% intervals', cmd_evaluate,
                    'ground_height_corrector.sim.evaluate')
    _add_subcommand(sub, 'validate', 'compare with a MuJoCo multibody biped (Fig. 9)',
                    cmd_validate, 'ground_height_corrector.validation.cli', optional=True)
    _add_subcommand(sub, 'calibrate', 'fit the reduced model to a reference robot (the '
                    'multibody biped or a CSV)', cmd_calibrate,
                    'ground_height_corrector.calibrate')

    bench = sub.add_parser('bench', help='benchmarks, side by side in one process')
    bench.add_argument('bench_args', nargs=argparse.REMAINDER)
    bench.set_defaults(func=cmd_bench)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``ground-height-corrector`` console script."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if getattr(args, 'command', None) == 'bench':
        # Everything after `bench` is the benchmark's own command line (its options too).
        raw = sys.argv[1:] if argv is None else list(argv)
        args.bench_args = raw[raw.index('bench') + 1:]
    elif extra:
        parser.error(f'unrecognized arguments: {" ".join(extra)}')
    try:
        return args.func(args)
    except (ConfigError, BagError, ValueError) as exc:   # a bad argument: one line, no traceback
        print(f'ground-height-corrector: error: {exc}', file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f'ground-height-corrector: {args.command} is not available: {exc}',
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
