"""``ground-height-corrector validate``: the multibody check of the three-mass model.

Writes DIR/validation.csv (both models' indicators on the multibody grid),
DIR/validation.png (Fig. 9 style), DIR/agreement.json, and prints the figures of
agreement. Run standalone with ``python -m ground_height_corrector.validation.cli``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector validate`` (the global --config is the caller's)."""
    parser.add_argument('--step-length', type=float, default=None,
                        help='walking step length s [m] (default: the config, 0.35)')
    parser.add_argument('--z-min', type=float, default=-0.04, help='lowest z_real [m]')
    parser.add_argument('--z-max', type=float, default=0.02, help='highest z_real [m]')
    parser.add_argument('--z-step', type=float, default=0.005,
                        help='multibody grid step [m] (the reduced model runs at 0.5 mm)')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--multibody-config', default=None,
                        help='YAML merged over config/multibody.yaml')
    parser.add_argument('--sigmas', default='0.005,0.01,0.02',
                        help='σ of the eq. 5 comparison, comma separated [m]')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='multibody runs in parallel processes (default: all cores)')
    parser.add_argument('--no-extend', action='store_true',
                        help='do not extend the multibody grid until it falls on both sides')
    parser.add_argument('--core-range', type=float, default=0.015,
                        help='also compare on |z_real| <= this, away from the balance '
                             'limits [m] (default %(default)s)')
    parser.add_argument('--no-plot', action='store_true')


def _fmt(value, digits=3):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}f}'


def _loss(pair):
    if pair is None:
        return 'does not fall in the simulated range'
    first, stable = pair
    return f'falls at {first * 1000:+.1f} mm (stable at {stable * 1000:+.1f} mm)'


def _figures(agree: dict) -> list:
    return [
        f'points compared (neither fell): {agree["points_compared"]}',
        f'Pearson r  phi_max: {_fmt(agree["corr_phi_max"])}   '
        f'phi_min: {_fmt(agree["corr_phi_min"])}',
        'slopes [rad/m] (least squares)   reduced   multibody   ratio mb/red',
        f'  phi_min, EC side (z >= 0)    {_fmt(agree["slope_ec_phi_min_reduced"], 2):>9}'
        f'   {_fmt(agree["slope_ec_phi_min_multibody"], 2):>9}'
        f'   {_fmt(agree["slope_ratio_ec_phi_min"], 2):>6}',
        f'  phi_max, LC side (z <= 0)    {_fmt(agree["slope_lc_phi_max_reduced"], 2):>9}'
        f'   {_fmt(agree["slope_lc_phi_max_multibody"], 2):>9}'
        f'   {_fmt(agree["slope_ratio_lc_phi_max"], 2):>6}',
        f'  whole range: phi_max ratio {_fmt(agree["slope_ratio_phi_max_full_range"], 2)}, '
        f'phi_min ratio {_fmt(agree["slope_ratio_phi_min_full_range"], 2)}',
        f'proportionality (fit multibody = a * reduced + b): a(phi_max) = '
        f'{_fmt(agree["proportionality_phi_max"], 2)}, a(phi_min) = '
        f'{_fmt(agree["proportionality_phi_min"], 2)}',
    ]


def report(agree: dict, optima: dict, extended_to, core: dict | None = None,
           core_range: float | None = None) -> str:
    """Format the agreement figures as text."""
    lines = ['agreement over the requested range:'] + ['  ' + x for x in _figures(agree)]
    if core is not None:
        lines.append(f'agreement on |z_real| <= {core_range * 1000:g} mm:')
        lines += ['  ' + x for x in _figures(core)]
    lines.append('balance lost:')
    for label, key in (('reduced (0.5 mm grid)', 'balance_loss_reduced'),
                       ('reduced (multibody grid)', 'balance_loss_reduced_on_mb_grid'),
                       ('multibody', 'balance_loss_multibody')):
        lines.append(f'  {label:26s} LC: {_loss(agree[key]["lc"])}; '
                     f'EC: {_loss(agree[key]["ec"])}')
    lines.append(f'multibody grid simulated: {extended_to[0] * 1000:+.1f} .. '
                 f'{extended_to[1] * 1000:+.1f} mm')
    lines.append('z_exp,opt - mu [mm], K = abs_phi_max, truncated Gaussian:')
    lines.append('  sigma [mm]   reduced   reduced(mb grid)   multibody')
    for sigma, row in optima.items():
        note = '' if row['multibody_support_simulated'] else '  (K beyond the grid assumed)'
        lines.append(f'  {sigma * 1000:10.0f}   {row["reduced"] * 1000:+7.2f}   '
                     f'{row["reduced_on_mb_grid"] * 1000:+16.2f}   '
                     f'{row["multibody"] * 1000:+9.2f}{note}')
    return '\n'.join(lines)


def main(args) -> int:
    """Run the validation; 0 on success, 2 on a parameter error."""
    from ground_height_corrector import checks
    from ground_height_corrector.model.params import ConfigError, load_config
    try:
        import mujoco  # noqa: F401 - only to fail early with a clear message
    except ImportError:
        print('validate needs the optional MuJoCo extra: pip install ".[validation]"',
              file=sys.stderr)
        return 2
    from ground_height_corrector.validation import compare
    from ground_height_corrector.validation.multibody import load_multibody_config
    from ground_height_corrector.validation.run import FlatGaitFailed, MultibodyScenario

    def say(text):
        print(f'[validate] {text}', file=sys.stderr, flush=True)

    try:
        overrides = {}
        if args.step_length is not None:
            overrides['walking'] = {'step_length': args.step_length}
        config = load_config(getattr(args, 'config', None), overrides or None)
        mb = load_multibody_config(config, args.multibody_config)
        sigmas = checks.numbers(args.sigmas, '--sigmas')
        checks.grid(args.z_min, args.z_max, args.z_step)
        if not args.z_min < 0.0 < args.z_max:
            raise ConfigError('need z_min < 0 < z_max')
        if any(not s > 0 for s in sigmas):
            raise ConfigError('every sigma must be positive')
        scenario = MultibodyScenario(config, mb)
    except (ConfigError, ValueError) as exc:
        print(f'validate: error: {exc}', file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    start = time.perf_counter()
    try:
        cmp = compare.run_comparison(config, scenario, args.z_min, args.z_max, args.z_step,
                                     workers=max(1, args.workers), extend=not args.no_extend,
                                     progress=say)
    except FlatGaitFailed as exc:
        print(f'validate: {exc}', file=sys.stderr)
        return 1
    agree = compare.agreement(cmp)
    core = compare.agreement(cmp, args.core_range) if args.core_range else None
    optima = compare.optimal_offsets(cmp, sigmas)
    elapsed = time.perf_counter() - start
    csv_path = os.path.join(args.out, 'validation.csv')
    compare.write_csv(cmp, csv_path)
    compare.write_json({'step_length': config.walking.step_length,
                        'z_range': list(cmp.z_range), 'multibody_grid': cmp.z_mb.tolist(),
                        'agreement': agree, 'core_range': args.core_range,
                        'agreement_core': core, 'z_exp_opt_minus_mu': optima,
                        'seconds': elapsed}, os.path.join(args.out, 'agreement.json'))
    if not args.no_plot:
        compare.plot(cmp, os.path.join(args.out, 'validation.png'),
                     f'Three-mass model vs multibody biped, s = '
                     f'{config.walking.step_length:g} m (cf. paper Fig. 9)')
    print(f'step length s = {config.walking.step_length:g} m, '
          f'z_real {args.z_min:+g} .. {args.z_max:+g} m')
    print(report(agree, optima, cmp.extended_to, core, args.core_range))
    print(f'wrote {csv_path}' + ('' if args.no_plot else ' and validation.png')
          + f' in {elapsed:.1f} s')
    return 0


def _standalone_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='python -m ground_height_corrector.validation.cli',
        description='Multibody (MuJoCo) check of the three-mass model (paper Fig. 9).')
    parser.add_argument('--config', default=None,
                        help='parameter file (ROS params-file format) merged over the defaults')
    add_arguments(parser)
    return parser


if __name__ == '__main__':
    sys.exit(main(_standalone_parser().parse_args()))
