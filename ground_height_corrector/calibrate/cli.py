"""``ground-height-corrector calibrate``: options, the run, and moving its outputs into place."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from ground_height_corrector import checks
from ground_height_corrector.analysis import Progress
from ground_height_corrector.calibrate.fitting import fit
from ground_height_corrector.calibrate.model import figures_of_merit, Model, residuals, rms
from ground_height_corrector.calibrate.plotting import plot
from ground_height_corrector.calibrate.reference import (
    CalibrationError, mujoco_reference, read_reference_csv, write_reference_csv)
from ground_height_corrector.calibrate.report import report_table, write_params, write_report
from ground_height_corrector.calibrate.terms import FITTABLE, FITTED, OPT_IN
from ground_height_corrector.model.params import load_config


def _publish(tmp: str, out: str) -> None:
    """Move the finished files from ``tmp`` into ``out`` (created if missing)."""
    if not os.path.exists(out):
        os.rename(tmp, out)
        return
    if not os.path.isdir(out):
        raise CalibrationError(f'--out {out} exists and is not a directory')
    for name in os.listdir(tmp):
        os.replace(os.path.join(tmp, name), os.path.join(out, name))
    shutil.rmtree(tmp, ignore_errors=True)


# -- command line ----------------------------------------------------------------------

def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector calibrate``."""
    parser.add_argument('--reference', required=True,
                        help="'mujoco' (the package's multibody biped) or a CSV file with "
                             'the columns step_length, z_real, phi_max, phi_min, fell')
    parser.add_argument('--step-lengths', default=None,
                        help='step lengths [m], comma separated (mujoco: default the '
                             "config's; CSV: default every one in the file)")
    parser.add_argument('--z-min', type=float, default=-0.04, help='mujoco grid start [m]')
    parser.add_argument('--z-max', type=float, default=0.03, help='mujoco grid end [m]')
    parser.add_argument('--z-step', type=float, default=0.0025, help='mujoco grid step [m]')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='multibody runs in parallel processes')
    parser.add_argument('--max-evaluations', type=int, default=250,
                        help='model evaluations the fit may use')
    parser.add_argument('--terms', default=','.join(FITTED),
                        help='calibration terms to fit, comma separated (the others keep '
                             f"--config's values); default: {', '.join(FITTED)}; also: "
                             f"{', '.join(OPT_IN)}")
    parser.add_argument('--out', required=True, help='output directory')


def main(args) -> int:
    """Run the calibration; 0 on success, 1 if the fit failed, 2 on bad input."""
    start = time.perf_counter()

    def say(text):
        print(f'[calibrate] {text}', file=sys.stderr, flush=True)

    config = load_config(getattr(args, 'config', None))
    if args.max_evaluations < 20:
        raise CalibrationError('--max-evaluations must be at least 20')
    terms = tuple(t.strip().removeprefix('calibration.') for t in args.terms.split(',')
                  if t.strip())
    unknown = [t for t in terms if t not in FITTABLE]
    if unknown or not terms:
        raise CalibrationError(f'--terms {args.terms}: choose from {", ".join(FITTABLE)}')
    step_lengths = (checks.numbers(args.step_lengths, '--step-lengths')
                    if args.step_lengths else None)
    if args.reference == 'mujoco':
        try:
            import mujoco  # noqa: F401 - only to fail early with a clear message
        except ImportError:
            raise CalibrationError('--reference mujoco needs the optional MuJoCo extra: '
                                   'pip install ".[validation]"') from None
        if not args.z_min < 0.0 < args.z_max or args.z_step <= 0.0:
            raise CalibrationError('need --z-min < 0 < --z-max and --z-step > 0')
        reference = mujoco_reference(config, step_lengths or (config.walking.step_length,),
                                     args.z_min, args.z_max, args.z_step,
                                     max(1, args.workers), say=say)
    else:
        reference = read_reference_csv(args.reference)
        if step_lengths:
            chosen = {s: b for s, b in reference.branches.items()
                      if any(abs(s - x) < 1e-6 for x in step_lengths)}
            if len(chosen) != len(step_lengths):
                raise CalibrationError(f'--step-lengths {args.step_lengths}: the reference '
                                       f'has {", ".join(f"{s:g}" for s in reference.branches)}')
            reference.branches = chosen
    for w in reference.warnings:
        say(f'warning: {w}')
    model = Model(config, reference)
    progress = Progress(args.max_evaluations, 'fitting')
    result = fit(model, args.max_evaluations, progress, terms)
    if not result.converged:
        say(f'the fit did not converge after {result.evaluations} evaluations '
            f'({result.message}); nothing written. Raise --max-evaluations or check the '
            'reference.')
        return 1
    before_curves = model.curves(result.before)
    after_curves = model.curves(result.values)
    res_before = residuals(reference, before_curves)
    res_after = residuals(reference, after_curves)
    before = figures_of_merit(model, result.before, before_curves)
    after = figures_of_merit(model, result.values, after_curves)
    poor = [f'{side.upper()} cliff off by {err * 1000:+.1f} mm at s = {s:g} m'
            for (s, side), err in res_after['cliff'].items() if abs(err) > 0.005]
    if rms(res_after) > 10.0:
        poor.append(f'RMS φ residual {rms(res_after):.1f} mrad')
    if poor:
        reference.warnings.append('the model cannot fit this reference closely: '
                                  + '; '.join(poor))
        say('warning: ' + reference.warnings[-1])
    calibrated = model.with_values(result.values)
    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix='.calibrate-', dir=parent)
    try:
        command = 'ground-height-corrector calibrate ' + ' '.join(
            a for a in sys.argv[2:] if a) if sys.argv[1:2] == ['calibrate'] else \
            f'ground-height-corrector calibrate --reference {args.reference}'
        write_params(calibrated, os.path.join(tmp, 'calibrated.yaml'),
                     'ground_height_corrector parameters, calibrated to: '
                     f'{reference.source}\n(step lengths '
                     f'{", ".join(f"{s:g}" for s in reference.branches)} m). Written by\n'
                     'ground-height-corrector calibrate; report.md says how well it fits.\n'
                     'Use with --params-file (node) or --config (command line).')
        write_reference_csv(reference, os.path.join(tmp, 'reference.csv'))
        write_report(os.path.join(tmp, 'report.md'), result, reference, before, after,
                     res_before, res_after, command)
        plot(os.path.join(tmp, 'calibration.png'), reference, before_curves, after_curves,
             result, after)
        with open(os.path.join(tmp, 'fit.json'), 'w', encoding='utf-8') as stream:
            json.dump(_jsonable({'values': result.values, 'before': result.before,
                                 'terms': list(result.terms),
                                 'evaluations': result.evaluations,
                                 'fit_seconds': result.seconds,
                                 'total_seconds': time.perf_counter() - start,
                                 'cost': result.cost, 'cost_before': result.cost_before,
                                 'warnings': reference.warnings,
                                 'uncalibrated': before, 'calibrated': after}),
                      stream, indent=2)
        _publish(tmp, args.out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for line in report_table(before, after):
        print(line)
    print('fitted: ' + ', '.join(f'calibration.{k} = {result.values[k]:.4g}'
                                 for k in result.terms))
    print(f'wrote {os.path.join(args.out, "calibrated.yaml")}, report.md, calibration.png in '
          f'{time.perf_counter() - start:.1f} s')
    return 0


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
