"""Item 2: the full per-footstep solve: grids x threads x horizons, cached path, breakdown."""

import time

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.pattern import Gait, build_pattern
from ground_height_corrector.model.scenario import (Scenario, ground_schedule,
                                                    integer_step_dt, periodic_state)
from ground_height_corrector.optimize import optimal_height
from ground_height_corrector.solver import Solver
from ground_height_corrector.bench.common import (
    GRIDS, HORIZONS, SIGMA, log, summary, timed, walking_set)


def _lane_steps(scenario, raw, lanes) -> tuple[int, int]:
    """(nominal, needed) lane-steps of a batch: lanes × steps after the prefix; to falls."""
    span = scenario.n_steps - scenario.split
    fell = raw['fell'] > 0
    ends = np.where(fell, np.rint(np.nan_to_num(raw['fall_time']) / scenario.dt) + 1,
                    scenario.n_steps)
    return lanes * span, int(np.sum(np.clip(ends - scenario.split, 0, span)))


def _breakdown(config, walking, z, threads) -> dict:
    """Seconds of each part of a full solve, timed one by one (same work as Solver.solve)."""
    parts = {}
    start = time.perf_counter()
    cfg = config.replace(walking=walking)
    parts['config'] = time.perf_counter() - start
    gait = Gait.from_config(cfg)
    dt = integer_step_dt(cfg.simulation.dt, gait.step_duration)
    parts['pattern'], pattern = timed(build_pattern, gait, cfg.robot, dt, cfg.simulation.horizon)
    samples = int(round(gait.step_duration / dt))
    prm = dyn.parameter_vector(cfg)
    parts['periodic_state'], _ = timed(periodic_state, pattern, prm, dt, samples,
                                       cfg.simulation.periodic_tolerance,
                                       cfg.simulation.periodic_max_iterations)
    parts['scenario_total'], scenario = timed(Scenario, cfg)
    ground, changed, arm = ground_schedule(scenario.pattern, scenario.pattern.planned,
                                           cfg.simulation.change_footstep)
    state = scenario.initial_state.reshape(4, 1).copy()
    acc = dyn.new_accumulators(1)
    parts['prefix'], _ = timed(dyn.simulate_lanes_serial, scenario.pattern.table, ground,
                               changed, arm, 0, scenario.split, scenario.dt, scenario.prm,
                               state, acc, np.zeros(1))
    numba.set_num_threads(threads)
    parts['batch'], raw = timed(scenario.batch, z)
    parts['reference_run'], reference = timed(lambda: scenario.reference)
    solver_half_sole = 0.5 * cfg.robot.sole_length
    start = time.perf_counter()
    k = ind.cost(raw, reference, cfg.indicator, solver_half_sole)
    parts['cost'] = time.perf_counter() - start
    solver = Solver(cfg, num_threads=threads)
    parts['optimise'], _ = timed(optimal_height, 0.0, solver.distribution(SIGMA), z, k)
    parts['scenario_other'] = max(0.0, parts['scenario_total'] - parts['pattern']
                                  - parts['periodic_state'] - parts['prefix'])
    return parts


def bench_solve(config, opts) -> dict:
    """Item 2: Solver.solve with new walking parameters, grids × threads × horizons."""
    thread_counts = [t for t in (1, 2) if t <= numba.config.NUMBA_NUM_THREADS]
    variants = []                                   # (label, grid, threads, horizon)
    for grid in GRIDS:
        for threads in thread_counts:
            variants.append((f'grid {grid}, {threads} thr', grid, threads,
                             config.simulation.horizon))
    for horizon in HORIZONS:
        if abs(horizon - config.simulation.horizon) < 1e-9:
            continue
        for threads in thread_counts:
            variants.append((f'horizon {horizon} s, {threads} thr', 161, threads, horizon))
    solvers = {}
    for label, grid, threads, horizon in variants:
        cfg = config.replace(solver={'grid_points': grid}, simulation={'horizon': horizon})
        solver = Solver(cfg, num_threads=threads)
        solver.warm_up()
        solvers[label] = solver
    full = {label: [] for label, *_ in variants}
    cached = {label: [] for label, *_ in variants}
    steps = {label: [] for label, *_ in variants}
    sources = {label: set() for label, *_ in variants}
    parts = []
    z161 = np.linspace(-6 * SIGMA, 6 * SIGMA, 161)
    for rep in range(opts.reps):
        walking = walking_set(rep + 1, config.walking)
        order = variants[rep % len(variants):] + variants[:rep % len(variants)]
        for label, grid, threads, horizon in order:
            solver = solvers[label]
            seconds, solution = timed(solver.solve, 0.0, SIGMA, walking)
            full[label].append(seconds)
            sources[label].add((solution.source, solution.simulated))
            steps[label].append(_lane_steps(solver.scenario(walking), solution.curve.raw,
                                            solution.simulated))
            seconds, again = timed(solver.solve, 0.02, SIGMA, walking)
            cached[label].append(seconds)
            sources[label].add((again.source, again.simulated))
        parts.append(_breakdown(config, walking, z161, max(thread_counts)))
        if (rep + 1) % 10 == 0:
            log(f'  solve repetition {rep + 1}/{opts.reps}')
    rows = []
    for label, grid, threads, horizon in variants:
        s = summary(full[label])
        nominal = np.array([n for n, _ in steps[label]], float)
        needed = np.array([u for _, u in steps[label]], float)
        rows.append({
            'label': label, 'grid': grid, 'threads': threads, 'horizon': horizon,
            'full': s, 'cached': summary(cached[label]),
            'us_per_lane_step': 1e3 * s['median'] / float(np.median(nominal)),
            'us_per_needed_lane_step': 1e3 * s['median'] / float(np.median(needed)),
            'needed_fraction': float(np.median(needed / nominal)),
            'lane_steps': int(np.median(nominal)),
            'sources': sorted(f'{a}:{b}' for a, b in sources[label]),
        })
    breakdown = {name: summary([p[name] for p in parts]) for name in parts[0]} if parts else {}
    return {'rows': rows, 'breakdown': breakdown, 'breakdown_threads': max(thread_counts),
            'reps': opts.reps, 'sigma': SIGMA, 'threads': thread_counts}
