"""Time a walked answer against the cached periodic answer, side by side in one run.

Usage: .venv/bin/python doc/walked/speed.py [N]

Both answer the same N estimates (σ uniform in 15–30 mm, interleaved in one loop, so load
from elsewhere hits both alike) for the packaged gait: ``solve_walked_cached`` from the
packaged walked offsets, ``solve_cached`` from the periodic K curve cached by a first solve.
Prints the median, p99 and CPU time per answer of each, and their ratio.
"""

import sys
import time

import numpy as np

from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.walked import packaged_path
from ground_height_corrector.solver import Solver


def main(n: int = 2000) -> None:
    config = load_config()
    config = config.replace(solver={'walked_file': packaged_path()})
    solver = Solver(config, num_threads=1)
    solver.warm_up()
    # The periodic curve solved for the largest σ answers every σ down to half of it from
    # the cache (a finer p needs a finer grid: a new solve, not what is timed here).
    solver.solve(0.1, 0.03)
    rng = np.random.default_rng(0)
    sigmas = rng.uniform(0.015, 0.03, n)
    times = {'walked': [], 'periodic (cached K)': []}
    cpu = dict.fromkeys(times, 0.0)
    calls = {'walked': solver.solve_walked_cached, 'periodic (cached K)': solver.solve_cached}
    for sigma in sigmas:
        for name, call in calls.items():
            c0, t0 = time.process_time(), time.perf_counter()
            answer = call(0.1, float(sigma))
            times[name].append(time.perf_counter() - t0)
            cpu[name] += time.process_time() - c0
            assert answer is not None
    medians = {}
    for name, values in times.items():
        ms = 1e3 * np.asarray(values)
        medians[name] = float(np.median(ms))
        print(f'{name:>20}: median {medians[name]:.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, '
              f'CPU {1e3 * cpu[name] / n:.3f} ms per answer')
    ratio = medians['walked'] / medians['periodic (cached K)']
    print(f'ratio walked / periodic (median): {ratio:.2f} ({n} answers each)')


if __name__ == '__main__':
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2000)
