"""The s = 0.35 m calibration at other step lengths, without a refit.

Walks the multibody biped's reference at s = 0.25 and 0.40 m (the ``validate``
scenario, as ``calibrate --reference mujoco`` does; 0.45 m is beyond the biped's
reach) and prints, for the packaged (uncalibrated) model and for the values in
doc/calibration/mujoco/calibrated.yaml, the slope ratios, Pearson r, both cliffs
and the eq.-5 offsets against the multibody's own.

    .venv/bin/python doc/calibration/other_step_lengths.py > doc/calibration/other_step_lengths.txt
"""

import os
import sys

from ground_height_corrector import calibrate as cal
from ground_height_corrector.model.params import load_config

HERE = os.path.dirname(os.path.abspath(__file__))
STEP_LENGTHS = (0.25, 0.40)


def main() -> int:
    config = load_config(None)
    fitted = load_config(os.path.join(HERE, 'mujoco', 'calibrated.yaml')).calibration
    ref = cal.mujoco_reference(config, STEP_LENGTHS, workers=os.cpu_count() or 1,
                               say=lambda text: print(text, file=sys.stderr, flush=True))
    model = cal.Model(config, ref)
    print('| s [m] | model | EC / LC slope ratio | Pearson r φ_max / φ_min | LC cliff [mm] '
          '(multibody) | EC cliff [mm] (multibody) | z_exp,opt − μ, σ 5/10/20 mm [mm] '
          '(multibody) |')
    print('|---|---|---|---|---|---|---|')
    for label, values in (('uncalibrated', config.calibration.__dict__),
                          ('calibrated at 0.35 m', fitted.__dict__)):
        for s, f in cal.figures_of_merit(model, values, model.curves(values)).items():
            offsets = ' / '.join(f'{o["reduced"] * 1e3:+.2f}' for o in f['offsets'].values())
            ref_offsets = ' / '.join(f'{o["multibody"] * 1e3:+.2f}'
                                     for o in f['offsets'].values())
            print(f'| {s:g} | {label} | {f["slope_ratio_ec"]:.2f} / {f["slope_ratio_lc"]:.2f} '
                  f'| {f["corr_phi_max"]:.3f} / {f["corr_phi_min"]:.3f} '
                  f'| {f["cliff_lc_model"] * 1e3:+.1f} ({f["cliff_lc_reference"] * 1e3:+.1f}) '
                  f'| {f["cliff_ec_model"] * 1e3:+.1f} ({f["cliff_ec_reference"] * 1e3:+.1f}) '
                  f'| {offsets} ({ref_offsets}) |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
