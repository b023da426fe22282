"""Does the swing foot's pitch explain the multibody's steep late-contact branch? No.

The multibody biped servoes a swing foot parallel to the trunk, so a robot pitched
forward by φ lands with its toe (sole/2) sin φ below the sole centre, where the
three-mass model's point foot touches. This walks the ``validate`` scenario with the
swing feet held level to the world instead (ankle reference −φ, rate −φ̇; loaded feet
are torque controlled either way) and prints φ_max, φ_min and falls beside the
packaged biped's (the stored reference, doc/calibration/mujoco_step_lengths).

    .venv/bin/python doc/calibration/level_swing_feet.py > doc/calibration/level_swing_feet.txt
"""

import os
import sys

import numpy as np

from ground_height_corrector import calibrate as cal
from ground_height_corrector.model.params import load_config
from ground_height_corrector.validation import controller
from ground_height_corrector.validation.run import MultibodyScenario

HERE = os.path.dirname(os.path.abspath(__file__))
STEP_LENGTHS = (0.25, 0.35)
Z = np.round(np.arange(-0.025, 0.0251, 0.0025), 5)
ANKLES = [2, 5]                 # ankle joints of foot 0 and foot 1 in the reference


def _level_swing_feet():
    """Patch the joint controller (this process only): ankle references level to the world."""
    apply = controller.JointController.apply

    def level(self, data, q_ref, qd_ref, support, phi, phid, *args, **kwargs):
        q, qd = np.array(q_ref), np.array(qd_ref)
        q[ANKLES] -= phi
        qd[ANKLES] -= phid
        return apply(self, data, q, qd, support, phi, phid, *args, **kwargs)

    controller.JointController.apply = level


def main() -> int:
    reference = cal.read_reference_csv(os.path.join(HERE, 'mujoco_step_lengths',
                                                    'reference.csv'))
    _level_swing_feet()
    print('| s [m] | z_real [mm] | φ_max [mrad] parallel / level | φ_min [mrad] parallel / level '
          '| fell parallel / level |')
    print('|---|---|---|---|---|')
    worst = 0.0
    for s in STEP_LENGTHS:
        branch = reference.branches[s]
        raw = MultibodyScenario(load_config(None).replace(walking={'step_length': s})).batch(Z)
        for i, z in enumerate(Z):
            k = int(np.argmin(np.abs(branch.z - z)))
            assert abs(branch.z[k] - z) < 1e-6
            both_walk = not branch.fell[k] and raw['fell'][i] == 0
            if both_walk:
                worst = max(worst, abs(branch.phi_max[k] - raw['phi_max'][i]),
                            abs(branch.phi_min[k] - raw['phi_min'][i]))
            print(f'| {s:g} | {z * 1e3:+.1f} | {branch.phi_max[k] * 1e3:.1f} / '
                  f'{raw["phi_max"][i] * 1e3:.1f} | {branch.phi_min[k] * 1e3:.1f} / '
                  f'{raw["phi_min"][i] * 1e3:.1f} | {int(branch.fell[k])} / '
                  f'{int(raw["fell"][i])} |')
    print(f'\nLargest φ difference where both walk: {worst * 1e3:.1f} mrad.')
    return 0


if __name__ == '__main__':
    sys.exit(main())
