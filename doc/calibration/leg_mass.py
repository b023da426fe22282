"""The multibody's steep late-contact branch comes with its leg mass distribution.

The three-mass model puts each leg's whole mass (5 kg) at its foot point; the multibody
biped carries 2.3 kg in the thigh and 1.5 kg in the shank, near hip and knee. This
walks the ``validate`` scenario on the multibody with the packaged legs (the stored
reference, doc/calibration/mujoco_step_lengths) and with the leg mass moved to the
feet (thigh 0.2, shank 0.2, foot 4.6 kg: the same totals), and prints φ_max and
falls on the late-contact side beside the uncalibrated three-mass model's.

    .venv/bin/python doc/calibration/leg_mass.py > doc/calibration/leg_mass.txt
"""

import os
import sys

import numpy as np

from ground_height_corrector import calibrate as cal
from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.validation.multibody import load_multibody_config
from ground_height_corrector.validation.run import MultibodyScenario

HERE = os.path.dirname(os.path.abspath(__file__))
STEP_LENGTHS = (0.25, 0.35)
Z = np.round(np.arange(-0.0275, -0.0124, 0.0025), 5)
MASS_AT_FEET = {'thigh': {'mass': 0.2}, 'shank': {'mass': 0.2}, 'foot': {'mass': 4.6}}


def _mark(fell):
    return ' (fell)' if fell else ''


def main() -> int:
    reference = cal.read_reference_csv(os.path.join(HERE, 'mujoco_step_lengths',
                                                    'reference.csv'))
    print('| s [m] | z_real [mm] | φ_max multibody, packaged legs [mrad] | φ_max multibody, '
          'leg mass at the feet [mrad] | φ_max three-mass [mrad] |')
    print('|---|---|---|---|---|')
    for s in STEP_LENGTHS:
        config = load_config(None).replace(walking={'step_length': s})
        mb = load_multibody_config(config).replace(config, **MASS_AT_FEET)
        feet = MultibodyScenario(config, mb).batch(Z, workers=os.cpu_count() or 1)
        model = Scenario(config).batch(Z)
        branch = reference.branches[s]
        for i, z in enumerate(Z):
            k = int(np.argmin(np.abs(branch.z - z)))
            assert abs(branch.z[k] - z) < 1e-6
            print(f'| {s:g} | {z * 1e3:+.1f} | {branch.phi_max[k] * 1e3:.1f}'
                  f'{_mark(branch.fell[k])} | {feet["phi_max"][i] * 1e3:.1f}'
                  f'{_mark(feet["fell"][i] > 0)} | {model["phi_max"][i] * 1e3:.1f}'
                  f'{_mark(model["fell"][i] > 0)} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
