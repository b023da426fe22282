"""Time one chunk of the lane kernel per chunk width: what padding a remainder saves.

One look-ahead lane set (the periodic state at phase 0, planned 10 mm up) integrated
from the prefix to the horizon's end, one thread, each width 30 times (median).

    python doc/state_aware/chunk_widths.py
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np


def main() -> int:
    """Print the median time per chunk width and per lane."""
    from ground_height_corrector.model import dynamics as dyn
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config()
    solver = Solver(config, num_threads=1)
    solver.warm_up()
    predictor = solver.state_predictor(config.walking, config.solver.plan_further_steps)
    state = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)
    c, split, ground, vec, acc, table = predictor.prefix(state, 0.01)
    print(f'{"lanes":>5} {"padded to":>9} {"median ms":>9} {"ms per lane":>11}')
    for width in (1, 2, 3, 4, 5, 6, 8, 10, 12, 16):
        offsets = np.linspace(-0.01, 0.01, width)
        times = []
        for _ in range(30):
            lanes_state = np.repeat(vec[:, None], width, axis=1)
            lanes_acc = np.repeat(acc[:, None], width, axis=1)
            start = time.perf_counter()
            dyn.simulate_lanes_serial(table, ground, predictor.changed[c], predictor.arm, split,
                                      predictor.end[c], predictor.dt, predictor.prm,
                                      lanes_state, lanes_acc, offsets)
            times.append(1e3 * (time.perf_counter() - start))
        median = float(np.median(times))
        print(f'{width:5d} {dyn.padded_width(width):9d} {median:9.3f} {median / width:11.3f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
