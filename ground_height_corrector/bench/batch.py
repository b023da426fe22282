"""Item 3: the lane batch vs a NumPy-vectorised batch, and two ablations of the kernel."""

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import lanes
from ground_height_corrector.model import vectorized
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.bench.common import SIGMA, agreement, summary, timed


@numba.njit(parallel=True, **dyn.KERNEL)
def _one_lane_at_a_time(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets):
    """Run the batch kernel's code in chunks of one lane: scalar, no SIMD across lanes."""
    no_trace = np.empty((0, dyn.N_TRACE))
    for j in numba.prange(offsets.size):
        dyn._simulate_chunk(table, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets,
                            j, j + 1, no_trace)


def _scalar_batch(scenario, offsets):
    n_lanes = offsets.size
    state = np.repeat(scenario.prefix_state[:, None], n_lanes, axis=1)
    acc = np.repeat(scenario.prefix_acc[:, None], n_lanes, axis=1)
    _one_lane_at_a_time(scenario.pattern.table, scenario.ground, scenario.changed, scenario.arm,
                        scenario.split, scenario.n_steps, scenario.dt, scenario.prm, state, acc,
                        offsets)
    return ind.raw_indicators(acc)


def _batch_from_start(scenario, offsets):
    n_lanes = offsets.size
    state = np.repeat(scenario.initial_state[:, None], n_lanes, axis=1)
    acc = dyn.new_accumulators(n_lanes)
    lanes.pool().run((scenario.pattern.table, scenario.ground, scenario.changed,
                      scenario.arm, 0, scenario.n_steps, scenario.dt, scenario.prm, state, acc,
                      offsets), numba.get_num_threads())
    return ind.raw_indicators(acc)


def bench_numpy_batch(config, opts) -> dict:
    """Item 3: the 161-lane batch in NumPy vs the kernel (and two kernel ablations)."""
    scenario = Scenario(config)
    z = np.linspace(-6 * SIGMA, 6 * SIGMA, 161)
    top = max(t for t in (1, 2) if t <= numba.config.NUMBA_NUM_THREADS)
    variants = [
        (f'numba batch, {top} thr', top, scenario.batch),
        ('numba batch, 1 thr', 1, scenario.batch),
        (f'numba, one lane at a time, {top} thr', top, lambda o: _scalar_batch(scenario, o)),
        (f'numba, no shared prefix, {top} thr', top, lambda o: _batch_from_start(scenario, o)),
    ]
    variants = list({label: v for label, *v in variants}.items())
    for _, (threads, fn) in variants:
        numba.set_num_threads(threads)
        fn(z)
    times = {label: [] for label, _ in variants}
    numpy_s = []
    numpy_raw = None
    for _ in range(opts.numpy_reps):
        for i in range(opts.kernel_reps // 2):
            shift = i % len(variants)
            for label, (threads, fn) in variants[shift:] + variants[:shift]:
                numba.set_num_threads(threads)
                seconds, _ = timed(fn, z)
                times[label].append(seconds)
        seconds, numpy_raw = timed(vectorized.batch, scenario, z)
        numpy_s.append(seconds)
    numba.set_num_threads(top)
    kernel_raw = scenario.batch(z)
    half_sole = 0.5 * config.robot.sole_length

    def k_of(raw):
        return ind.cost(raw, scenario.reference, config.indicator, half_sole)
    checks = {'numpy batch': agreement(kernel_raw, numpy_raw)}
    for label, (threads, fn) in variants[2:]:
        checks[label] = agreement(kernel_raw, fn(z))
    k_dev = float(np.max(np.abs(k_of(kernel_raw) - k_of(numpy_raw))))
    base = summary(times[variants[0][0]])
    rows = [{'label': label, 'time': summary(times[label]),
             'ratio': summary(times[label])['median'] / base['median']}
            for label, _ in variants]
    n = summary(numpy_s)
    rows.append({'label': 'NumPy-vectorised batch (model/vectorized.py)', 'time': n,
                 'ratio': n['median'] / base['median']})
    one = summary(times['numba batch, 1 thr']) if 'numba batch, 1 thr' in times else base
    return {'rows': rows, 'checks': checks, 'k_max_dev': k_dev, 'lanes': z.size,
            'steps': scenario.n_steps - scenario.split, 'falls': int(kernel_raw['fell'].sum()),
            'ratio_numpy_vs_top': n['median'] / base['median'],
            'ratio_numpy_vs_1thr': n['median'] / one['median']}
