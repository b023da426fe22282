"""The load cap of the stabiliser as a fifth calibration term: what it gives.

The multibody biped's foot controller keeps each foot's share of T_stab within its
CoP capacity, cop_limit · (sole/2) · F_i, under the paper's weight limit; the
three-mass model's weight limit keeps the whole (sole/2) M g while a stance foot
unloads. ``calibration.load_limit`` caps the reduced model the same way. This fits
the s = 0.35 m reference and the three-step-length reference (the multibody runs
stored next to this file, so no MuJoCo run is needed) with the default four terms
and with the load cap added, and prints for each fit the figures of merit at every
step length of the three-step reference (the s = 0.35 m fits carried over unfitted).

    .venv/bin/python doc/calibration/load_limit.py > doc/calibration/load_limit.txt
"""

import os
import sys

from ground_height_corrector import calibrate as cal
from ground_height_corrector.model.params import load_config

HERE = os.path.dirname(os.path.abspath(__file__))
ONE = os.path.join(HERE, 'mujoco', 'reference.csv')
THREE = os.path.join(HERE, 'mujoco_step_lengths', 'reference.csv')
WITH_CAP = cal.FITTED + ('load_limit',)


def _mm(value):
    return 'none' if value is None else f'{value * 1e3:+.1f}'


def main() -> int:
    config = load_config(None)
    three = cal.Model(config, cal.read_reference_csv(THREE))
    print('| fitted on | terms | s [m] | EC / LC slope ratio | Pearson r φ_max / φ_min '
          '| LC cliff [mm] (multibody) | EC cliff [mm] (multibody) '
          '| z_exp,opt − μ, σ 5/10/20 mm [mm] (multibody) | RMS φ residual, 3 s [mrad] |')
    print('|---|---|---|---|---|---|---|---|---|')
    fits = [('uncalibrated', 'none', dict(config.calibration.__dict__), ())]
    for label, path in (('s = 0.35 m', ONE), ('s = 0.25, 0.35, 0.40 m', THREE)):
        model = cal.Model(config, cal.read_reference_csv(path))
        for terms, name in ((cal.FITTED, 'four'), (WITH_CAP, 'four + load_limit')):
            result = cal.fit(model, 250, terms=terms)
            print(f'{label}, {name}: {result.evaluations} evaluations, converged '
                  f'{result.converged}, ' + ', '.join(f'{k} = {result.values[k]:.4g}'
                                                      for k in terms), file=sys.stderr)
            fits.append((label, name, result.values, terms))
    for label, name, values, _ in fits:
        curves = three.curves(values)
        rms = cal.rms(cal.residuals(three.reference, curves))
        for s, f in cal.figures_of_merit(three, values, curves).items():
            offsets = ' / '.join(f'{o["reduced"] * 1e3:+.2f}' for o in f['offsets'].values())
            ref = ' / '.join(f'{o["multibody"] * 1e3:+.2f}' for o in f['offsets'].values())
            print(f'| {label} | {name} | {s:g} '
                  f'| {f["slope_ratio_ec"]:.2f} / {f["slope_ratio_lc"]:.2f} '
                  f'| {f["corr_phi_max"]:.3f} / {f["corr_phi_min"]:.3f} '
                  f'| {_mm(f["cliff_lc_model"])} ({_mm(f["cliff_lc_reference"])}) '
                  f'| {_mm(f["cliff_ec_model"])} ({_mm(f["cliff_ec_reference"])}) '
                  f'| {offsets} ({ref}) | {rms:.2f} |')
    print()
    for label, name, values, terms in fits[1:]:
        print(f'- {label}, {name}: ' + ', '.join(f'{k} = {values[k]:.4g}' for k in terms))
    return 0


if __name__ == '__main__':
    sys.exit(main())
