"""The calibration's written outputs: the params file, report.md and fit.json's values."""

from __future__ import annotations

import math

from ground_height_corrector.calibrate.fitting import FitResult
from ground_height_corrector.calibrate.model import rms, SIGMAS
from ground_height_corrector.calibrate.reference import Reference
from ground_height_corrector.calibrate.terms import BOUNDS
from ground_height_corrector.model.params import NODE_NAME


def _plain(value):
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def write_params(config, path: str, header: str) -> None:
    """Write ``config`` as a complete params file (ROS params-file format)."""
    import yaml
    groups = {g: {k: _plain(v) for k, v in d.items()} for g, d in config.as_dict().items()}
    text = yaml.safe_dump({NODE_NAME: {'ros__parameters': groups}}, sort_keys=False,
                          allow_unicode=True, default_flow_style=None)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines()))
        stream.write(text)


def _mm(value):
    return 'none' if value is None else f'{value * 1000:+.1f}'


def _f(value, digits=2):
    return 'n/a' if value is None or not math.isfinite(value) else f'{value:.{digits}f}'


def report_table(before: dict, after: dict) -> list:
    """Markdown rows: the before/after table per step length."""
    lines = ['| s [m] | | reference | uncalibrated | calibrated |', '|---|---|---|---|---|']
    for s in after:
        b, a = before[s], after[s]
        rows = [
            ('slope φ_min, EC side [rad/m]', _f(a['slope_ec_reference']),
             _f(b['slope_ec_model']), _f(a['slope_ec_model'])),
            ('ratio reference / model, EC', '1', _f(b['slope_ratio_ec']),
             _f(a['slope_ratio_ec'])),
            ('slope φ_max, LC side [rad/m]', _f(a['slope_lc_reference']),
             _f(b['slope_lc_model']), _f(a['slope_lc_model'])),
            ('ratio reference / model, LC', '1', _f(b['slope_ratio_lc']),
             _f(a['slope_ratio_lc'])),
            ('Pearson r φ_max / φ_min', '', f'{_f(b["corr_phi_max"], 3)} / '
             f'{_f(b["corr_phi_min"], 3)}', f'{_f(a["corr_phi_max"], 3)} / '
             f'{_f(a["corr_phi_min"], 3)}'),
            ('LC: balance lost from [mm]', _mm(a['cliff_lc_reference']),
             _mm(b['cliff_lc_model']), _mm(a['cliff_lc_model'])),
            ('EC: balance lost from [mm]', _mm(a['cliff_ec_reference']),
             _mm(b['cliff_ec_model']), _mm(a['cliff_ec_model'])),
        ]
        for sig in SIGMAS:
            rows.append((f'z_exp,opt − μ, σ = {sig * 1000:g} mm [mm]',
                         f'{a["offsets"][sig]["multibody"] * 1000:+.2f}',
                         f'{b["offsets"][sig]["reduced"] * 1000:+.2f}',
                         f'{a["offsets"][sig]["reduced"] * 1000:+.2f}'))
        for i, (label, ref, unc, cal) in enumerate(rows):
            lines.append(f'| {f"{s:g}" if i == 0 else ""} | {label} | {ref} | {unc} | {cal} |')
    return lines


# What each term stands for, in the report's words.
TERM_MEANINGS = {
    'torque_limit_scale': 'share of the stabiliser limit the real feet deliver '
                          '(late-contact margin)',
    'slip_moment_arm': 'friction moment of a foot landing while still moving forward '
                       '(early-contact slope)',
    'toe_clearance': 'clearance the real toe loses at a plate edge (toe-stub cliff)',
    'roll_over_impulse': 'unmet stabiliser impulse at which a real foot rolls over its edge '
                         '(late-contact cliff)',
    'load_limit': 'stabiliser moment per newton of foot load, in half soles (a stance foot '
                  'that unloads)',
}


def write_report(path, result: FitResult, reference: Reference, before, after, res_before,
                 res_after, command: str) -> None:
    """report.md: what was fitted, the before/after table, residuals, eq.-5 offsets."""
    lines = ['# Calibration of the three-mass model', '',
             f'Reference: {reference.source}; step lengths '
             f'{", ".join(f"{s:g}" for s in reference.branches)} m.', '',
             f'Command: `{command}`', '',
             f'Fit: {result.evaluations} model evaluations in {result.seconds:.1f} s, '
             f'{"converged" if result.converged else "NOT converged"} ({result.message}); '
             f'objective {result.cost_before:.3g} → {result.cost:.3g}.', '']
    if reference.warnings:
        lines += ['Warnings:', ''] + [f'- {w}' for w in reference.warnings] + ['']
    lines += ['## Fitted values', '', '| parameter | before | fitted | search bounds |',
              '|---|---|---|---|']
    for k in result.terms:
        lines.append(f'| `calibration.{k}` | {result.before[k]:.4g} | {result.values[k]:.4g} | '
                     f'{BOUNDS[k][0]:g} … {BOUNDS[k][1]:g} |')
    legend = '; '.join(f'{k}: {TERM_MEANINGS[k]}' for k in result.terms)
    lines += ['', f'{legend}. Robot properties are unchanged.', '', '## Before / after',
              ''] + report_table(before, after)
    lines += ['', 'Slopes by least squares over the z_real where both walk on (EC: z ≥ 0, '
              'LC: z ≤ 0), as `validate` computes them; z_exp,opt − μ for K = max|φ| with a '
              'truncated Gaussian, the reference from its own K curve.', '',
              '## Residuals', '', '| | uncalibrated | calibrated |', '|---|---|---|']
    lines.append(f'| RMS φ residual [mrad] | {rms(res_before):.2f} | {rms(res_after):.2f} |')
    for key in res_after['cliff']:
        s, side = key
        lines.append(f'| cliff error {side.upper()}, s = {s:g} m [mm] | '
                     f'{res_before["cliff"][key] * 1000:+.2f} | '
                     f'{res_after["cliff"][key] * 1000:+.2f} |')
    lines += ['', '![calibration](calibration.png)', '',
              'Use: `ground-height-corrector --config calibrated.yaml <command>`, or the node '
              'with `--ros-args --params-file calibrated.yaml`.', '']
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines))
