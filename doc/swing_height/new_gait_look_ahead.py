"""The look-ahead for a gait not seen before, with and without swing heights, interleaved.

Walking parameters change before every answer (step length 0.300, 0.301, ... m), so the
look-ahead builds its tables each time and, with ``solver.swing_heights``, the periodic
K(z̃; h) surface its swing choice reads is simulated too (a joint solve). The same state
(the periodic gait at phase 0, level plans) and σ = 20 mm for both; wall and process CPU
time per answer, 2 threads.

    python doc/swing_height/new_gait_look_ahead.py [--answers 60]
"""

import argparse
import dataclasses
import time

import numpy as np

from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver


def main(argv=None):
    """Print median and p99 wall time and median CPU per answer of both solvers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--answers', type=int, default=60)
    args = parser.parse_args(argv)
    config = load_config()
    solvers = {'without swing heights': Solver(config, num_threads=2),
               'with swing heights': Solver(config.replace(
                   solver={'swing_heights': [0.03, 0.04, 0.05, 0.06]}), num_threads=2)}
    for solver in solvers.values():
        solver.warm_up()
    any_solver = next(iter(solvers.values()))
    state = dataclasses.replace(any_solver.state_predictor().orbit_state(0.0), stance_plan=0.0,
                                other_plan=0.0)
    wall = {name: [] for name in solvers}
    cpu = {name: [] for name in solvers}
    for i in range(args.answers):
        walking = dataclasses.replace(config.walking, step_length=0.30 + 0.001 * i)
        order = list(solvers.items())
        for name, solver in (order if i % 2 == 0 else order[::-1]):
            c, t = time.process_time(), time.perf_counter()
            answer = solver.solve_from_state_plan(0.0, 0.02, walking, state)
            wall[name].append(1e3 * (time.perf_counter() - t))
            cpu[name].append(1e3 * (time.process_time() - c))
            assert answer.source == 'state_plan', answer.source
    for name in solvers:
        print(f'{name}: median {np.median(wall[name]):.2f} ms, p99 '
              f'{np.percentile(wall[name], 99):.2f} ms, CPU {np.median(cpu[name]):.2f} ms')


if __name__ == '__main__':
    main()
