"""Eq. 5 on a table answer's curve: searched on the fine grid vs at the exact solve's spacing.

Side by side in one run, alternating per gait: the same interpolated K curves (the default
table, random gaits inside it, σ = 10 mm), ``optimal_height`` with the δ grid and
quadrature of the table's fine z̃ grid (before) and at the exact solve's own spacing for σ
(``search_step``, what ``Solver.solve_table`` does now). Prints medians, their ratio and
the largest z_exp difference.

    python doc/table/search_step.py > doc/table/search_step.txt
"""

import os
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import numpy as np  # noqa: E402

from ground_height_corrector import table as ktable  # noqa: E402
from ground_height_corrector.bench.new_gait import random_walk  # noqa: E402
from ground_height_corrector.model.params import WALKING_FIELDS, load_config  # noqa: E402
from ground_height_corrector.optimize import optimal_height, prepare_curve  # noqa: E402
from ground_height_corrector.solver import Solver  # noqa: E402

SIGMA = 0.01
GAITS = 400


def main():
    config = load_config(None)
    table = ktable.build(config, None)
    solver = Solver(config, table=table)
    solver.warm_up()
    objective = config.indicator.objective
    half = solver.half_width(SIGMA)
    part = table.subgrid(half, table.spacing)
    spacing = solver.spacing(half)
    dist = solver.distribution(SIGMA)
    times = {'fine': [], 'exact spacing': []}
    worst = 0.0
    for i, gait in enumerate(random_walk(table, GAITS, seed=5)):
        values = {name: gait[name] for name in WALKING_FIELDS}
        k, fell = table.answer_curve(values, objective, solver.table_cliffs)
        prepared = prepare_curve(table.z[part], k[part], fell[part], objective)
        answers = {}
        order = ('fine', 'exact spacing') if i % 2 == 0 else ('exact spacing', 'fine')
        for name in order:
            step = None if name == 'fine' else spacing
            start = time.perf_counter()
            answers[name] = optimal_height(0.0, dist, None, None,
                                           fall_weight=config.indicator.fall_penalty,
                                           prepared=prepared, search_step=step)
            times[name].append(time.perf_counter() - start)
        worst = max(worst, abs(answers['fine'].z_exp - answers['exact spacing'].z_exp))
    fine, coarse = (1e3 * np.median(times[n]) for n in ('fine', 'exact spacing'))
    print(f'{GAITS} gaits inside the default table ({table.gaits} gaits), '
          f'sigma {SIGMA * 1e3:g} mm, K on {prepared.values.size} points '
          f'{table.spacing * 1e3:.3f} mm apart')
    print(f'eq. 5 searched on the fine grid:        median {fine:.3f} ms')
    print(f'eq. 5 at the exact spacing ({spacing * 1e3:.3f} mm): median {coarse:.3f} ms')
    print(f'ratio {coarse / fine:.2f}; largest z_exp difference {worst * 1e3:.3f} mm')


if __name__ == '__main__':
    main()
