"""Footsteps per second of the MuJoCo walking plant: the Python loop beside the compiled one.

One process, one core, the same walks interleaved: the control loop as it was
(``test/support/multibody_reference.py``, every foothold its own plate body) and the
compiled loop with the sliding plate window. Each walk is blind (flat plan) on
rough ground (steps of up to ±30 mm), so it contains falls and restarts; the traces
of the two are compared bit for bit. The plant is built for a terrain of 20 and of
300 footsteps (the plate count grows with the terrain), and walks ``--steps`` of it.

    .venv/bin/python doc/validation/bench_multibody.py --steps 20 --repeats 2 \
        > doc/validation/bench_multibody.txt
"""

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', '..', 'test'))

from support.multibody_reference import PythonLoopSimulation, build_plant  # noqa: E402

from ground_height_corrector.model.params import load_config  # noqa: E402
from ground_height_corrector.validation import plant as plant_module  # noqa: E402


def cpu_model() -> str:
    try:
        out = subprocess.run(['lscpu'], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith('Model name'):
                return line.split(':', 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or 'unknown'


def walk(config, simulation_class, plate_slots, real, planned, steps):
    """(seconds, falls, trace, plates) of ``steps`` footsteps (build and warm-up not timed)."""
    plant = build_plant(config, simulation_class, real, plate_slots)
    start = time.perf_counter()
    for k in range(steps):
        plant.walk(float(planned[k]))
    seconds = time.perf_counter() - start
    return (seconds, plant.falls, np.concatenate(plant.trace_chunks),
            plant.biped.plate_mocap.size)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=20, help='footsteps timed per walk')
    parser.add_argument('--repeats', type=int, default=2, help='walks per variant')
    args = parser.parse_args()
    config = load_config()
    print(f'CPU: {cpu_model()}; python {platform.python_version()}')
    print(f'{args.steps} footsteps per walk (8533 MuJoCo steps each), best of {args.repeats}')
    print()
    print('| terrain [steps] | plates (old / new) | old [steps/s] | new [steps/s] | speed-up '
          '| falls old / new | trace identical |')
    print('|---|---|---|---|---|---|---|')
    rng = np.random.default_rng(2024)
    # Warm the numba kernels (compilation, or loading the cache) outside the timing.
    walk(config, plant_module.Simulation, plant_module.PLATE_SLOTS, np.zeros(6),
         np.zeros(1), 1)
    for terrain in (20, 300):
        real = np.concatenate([[0.0, 0.0],
                               np.cumsum(rng.uniform(-0.03, 0.03, terrain + 4))])
        planned = np.zeros(args.steps)
        best = {}
        for _ in range(args.repeats):
            for name, cls, slots in (('old', PythonLoopSimulation, None),
                                     ('new', plant_module.Simulation,
                                      plant_module.PLATE_SLOTS)):
                result = walk(config, cls, slots, real, planned, args.steps)
                if name not in best or result[0] < best[name][0]:
                    best[name] = result
        old, new = best['old'], best['new']
        same = np.array_equal(old[2], new[2], equal_nan=True)
        print(f'| {terrain} | {old[3]} / {new[3]} '
              f'| {args.steps / old[0]:.2f} | {args.steps / new[0]:.2f} '
              f'| {old[0] / new[0]:.2f}x | {old[1]} / {new[1]} | {same} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
