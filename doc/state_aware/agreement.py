"""Does the state-aware prediction see what the plant does? Lane by lane (a study script).

Walks the demo's plant without mismatch (plant = model) over a seeded hard terrain,
planning at μ. Before every step, for each candidate offset δ and error node of
``brute_force.py``, the corrector's ``StatePredictor`` runs the lane from the plant's
reported state on the candidate's plan, and a copy of the plant walks the same step
and the one after it. Prints how many lanes disagree on a fall and the mean and
largest difference of max|φ| on the lanes where both stand.

    python doc/state_aware/agreement.py --seed 1001 --steps 120
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from ground_height_corrector.model.params import load_config
from ground_height_corrector.sim.plant import WalkingPlant
from ground_height_corrector.sim.terrain import Sensor, Terrain
from ground_height_corrector.solver import Solver

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from brute_force import _clone, OFFSETS, QUANTILES  # noqa: E402  (the study's own helpers)


def main(argv=None):
    """Count the lanes where the prediction and the plant disagree."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seed', type=int, default=1001)
    parser.add_argument('--steps', type=int, default=120)
    args = parser.parse_args(argv)
    config = load_config()
    predictor = Solver(config, num_threads=1).state_predictor()
    terrain = Terrain.generate(args.steps + 8, args.seed, max_step=0.03)
    mu, sigma = Sensor((0.010, 0.030)).estimates(terrain, args.seed)
    plant = WalkingPlant(config, terrain.heights)
    lanes = disagree = 0
    differences = []
    for _ in range(args.steps):
        j = plant.next_foothold
        m, s = float(mu[j + 1]), float(sigma[j + 1])
        state = plant.robot_state()
        for delta in OFFSETS:
            _, raw = predictor.cost(state, s * QUANTILES - delta, parallel=False,
                                    next_plan=m + delta)
            for i, q in enumerate(QUANTILES):
                copy = _clone(plant, m + s * q)
                first = copy.walk(m + delta)
                fell, phi = first.fell, first.abs_phi_max
                if not fell:
                    second = copy.walk(m + s * q)
                    fell, phi = second.fell, max(phi, second.abs_phi_max)
                predicted = bool(raw['fell'][i] > 0)
                lanes += 1
                disagree += predicted != fell
                if not fell and not predicted:
                    differences.append(float(raw['abs_phi_max'][i]) - phi)
        plant.walk(m)
    d = np.asarray(differences)
    print(f'seed {args.seed}, {args.steps} steps: {disagree} of {lanes} lanes disagree on a '
          f'fall ({100 * disagree / lanes:.1f} %); max|φ| predicted − walked on the lanes that '
          f'stand: mean {d.mean():+.2e} rad, largest |·| {np.abs(d).max():.2e} rad')
    return 0


if __name__ == '__main__':
    sys.exit(main())
