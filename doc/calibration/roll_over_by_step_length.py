"""The roll-over threshold that puts the model's LC cliff on the multibody's, per step length.

κ, c_s and c_t stay at the s = 0.35 m fit (doc/calibration/mujoco/calibrated.yaml);
Λ_r is bisected at each step length of the three-step-length reference
(doc/calibration/mujoco_step_lengths/reference.csv) until the reduced model loses
balance where the multibody does on the late-contact side.

    .venv/bin/python doc/calibration/roll_over_by_step_length.py \
        > doc/calibration/roll_over_by_step_length.txt
"""

import os
import sys

from ground_height_corrector import calibrate as cal
from ground_height_corrector.model.params import load_config

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> int:
    config = load_config(None)
    fitted = dict(load_config(os.path.join(HERE, 'mujoco', 'calibrated.yaml'))
                  .calibration.__dict__)
    ref = cal.read_reference_csv(os.path.join(HERE, 'mujoco_step_lengths', 'reference.csv'))
    print('| s [m] | multibody LC cliff [mm] | Λ_r placing it [N m s] | Λ_r / s [N s] '
          '| model LC cliff [mm] | EC / LC slope ratio |')
    print('|---|---|---|---|---|---|')
    for s, branch in ref.branches.items():
        target = branch.cliffs()['lc']
        model = cal.Model(config, cal.Reference({s: branch}, ref.source, []))
        lo, hi = 10.0, 500.0
        for _ in range(14):          # a larger threshold moves the cliff outwards
            mid = 0.5 * (lo + hi)
            cliff = model.curves(dict(fitted, roll_over_impulse=mid))[s].cliffs['lc']
            lo, hi = (mid, hi) if cliff > target else (lo, mid)
        values = dict(fitted, roll_over_impulse=mid)
        curves = model.curves(values)
        f = cal.figures_of_merit(model, values, curves)[s]
        print(f'| {s:g} | {target * 1e3:+.1f} | {mid:.1f} | {mid / s:.0f} '
              f'| {curves[s].cliffs["lc"] * 1e3:+.1f} '
              f'| {f["slope_ratio_ec"]:.2f} / {f["slope_ratio_lc"]:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
