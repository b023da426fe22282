"""Item 1: one 4.8 s simulation, the kernel vs the NumPy reference vs ``solve_ivp``."""

import time

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.reference import ReferenceModel
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.bench.common import (
    SINGLE_RUN_OFFSET, TOL_CONTINUOUS, TOL_ROUND_OFF, agreement, summary, timed)


def bench_single_run(config, opts) -> dict:
    """Item 1: kernel vs NumPy reference vs solve_ivp for one 4.8 s run."""
    from scipy.integrate import solve_ivp
    scenario = Scenario(config)
    ref = ReferenceModel(config)
    offset = SINGLE_RUN_OFFSET
    run = scenario.run(offset)                      # compiled and cached by now
    rows = run.trace.shape[0]
    times = np.arange(rows) * scenario.dt
    rhs = ref.rhs(scenario.gait, np.zeros(1), config.simulation.change_footstep, offset)
    kernel_s, ref_s, ivp_s = [], [], []
    ref_out = sol = None
    for _ in range(opts.slow_reps):
        for _ in range(opts.kernel_reps):
            seconds, run = timed(scenario.run, offset)
            kernel_s.append(seconds)
        seconds, ref_out = timed(ref.simulate, scenario.pattern, scenario.ground,
                                 scenario.changed, scenario.arm, scenario.initial_state, offset)
        ref_s.append(seconds)
        seconds, sol = timed(solve_ivp, rhs, (0.0, times[-1]), scenario.initial_state,
                             method='RK45', rtol=1e-6, t_eval=times)
        ivp_s.append(seconds)
    trace, acc = ref_out
    ref_raw = ind.raw_indicators(acc)
    kernel_raw = {k: np.array([v]) for k, v in run.indicators.items()}
    ref_dev = max(float(np.max(np.abs(trace[:, c] - run.trace[:, c])))
                  for c in (dyn.TR_Z, dyn.TR_PHI))
    ivp_dev = max(float(np.max(np.abs(sol.y[0] - run.trace[:, dyn.TR_Z]))),
                  float(np.max(np.abs(sol.y[2] - run.trace[:, dyn.TR_PHI]))))
    ivp_extrema = max(abs(float(sol.y[2].max()) - run.indicators['phi_max']),
                      abs(float(sol.y[2].min()) - run.indicators['phi_min']))
    # What the solve_ivp time is made of: calls of the NumPy right-hand side.
    probe_t = np.linspace(0.0, times[-1], 400)
    probe_y = sol.y[:, np.linspace(0, rows - 1, 400).astype(int)]
    start = time.perf_counter()
    for t, y in zip(probe_t, probe_y.T):
        rhs(t, y)
    rhs_call = (time.perf_counter() - start) / probe_t.size
    k, r, v = summary(kernel_s), summary(ref_s), summary(ivp_s)
    return {
        'offset': offset, 'steps': rows, 'dt': scenario.dt,
        'kernel': k, 'reference': r, 'solve_ivp': v,
        'ratio_reference': r['median'] / k['median'], 'ratio_solve_ivp': v['median'] / k['median'],
        'reference_max_dev': ref_dev, 'reference_same_shape': trace.shape == run.trace.shape,
        'reference_indicators': agreement(kernel_raw, ref_raw),
        'solve_ivp_max_dev': ivp_dev, 'solve_ivp_phi_extrema_dev': ivp_extrema,
        'solve_ivp_nfev': int(sol.nfev), 'solve_ivp_steps': int(sol.t.size),
        'solve_ivp_success': bool(sol.success), 'rhs_call_us': 1e6 * rhs_call,
        'solve_ivp_rhs_share': min(1.0, sol.nfev * rhs_call / (1e-3 * v['median'])),
        'ok_reference': bool(ref_dev <= TOL_ROUND_OFF),
        'ok_solve_ivp': bool(sol.success and ivp_dev <= TOL_CONTINUOUS),
    }
