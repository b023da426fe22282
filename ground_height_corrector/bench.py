"""Benchmarks (issue 5): throughput, solve latency, scaling and start-up, side by side.

    python -m ground_height_corrector.bench [--quick] [--out bench] [--items 1,2,3,4,5]

(also ``make bench`` and ``ground-height-corrector bench ...``). Everything runs
in one process and one run, and compared variants are interleaved repetition by
repetition, so that their ratios mean something on a noisy machine:

1. one 4.8 s simulation: the numba kernel vs the same model in plain NumPy/Python
   (``ReferenceModel.simulate``, the tests' reference) vs ``scipy.integrate.solve_ivp``
   (RK45, rtol 1e-6) on the continuous-time right-hand side;
2. the full per-footstep solve (``Solver.solve`` with walking parameters not seen
   before: Scenario + K-grid batch from the shared prefix + eq.-5 optimisation) for
   grids of 41/81/161/321 points on 1 and 2 threads, growth with the horizon, the
   cached path, and where the time of a 161-point solve goes;
3. the lane batch written as NumPy arrays with a Python time loop
   (``model/vectorized.py``) against the kernel, with two ablations of the kernel
   (one lane at a time: no cross-lane SIMD; every lane from t = 0: no shared prefix);
4. the ROS node end to end over real topics (loopback, own Context): estimate
   published -> ``corrected_surface`` received, with unchanged walking parameters
   (cache) and with walking parameters changed before every estimate;
5. cold start: import + JIT with an empty numba cache and with a warm one.

Every comparison also checks that the variants compute the same thing (to the
tolerance stated next to it), and targets are reported as met or missed. Results
go to ``<out>/results.md`` (with the command that produced them), ``results.json``
and PNG plots.
"""

import os

# ROS 2 isolation before anything can import rclpy: discovery on the loopback
# interface only, on this project's domain unless the caller chose one.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')
for _name in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_LOCALHOST_ONLY'):
    os.environ.pop(_name, None)

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from ground_height_corrector.model import dynamics as dyn  # noqa: E402
from ground_height_corrector.model import indicators as ind  # noqa: E402
from ground_height_corrector.model import lanes  # noqa: E402
from ground_height_corrector.model import vectorized  # noqa: E402
from ground_height_corrector.model.params import load_config  # noqa: E402
from ground_height_corrector.model.pattern import Gait, build_pattern  # noqa: E402
from ground_height_corrector.model.reference import ReferenceModel  # noqa: E402
from ground_height_corrector.model.scenario import (Scenario, ground_schedule,  # noqa: E402
                                                    integer_step_dt, periodic_state)
from ground_height_corrector.optimize import optimal_height  # noqa: E402
from ground_height_corrector.solver import Solver, WALKING_FIELDS  # noqa: E402

SIGMA = 0.01                 # [m] perceived σ of every benchmarked estimate (l = 6σ = 0.06 m)
SINGLE_RUN_OFFSET = 0.01     # [m] z̃ of the single-run comparison (an EC that does not fall)
GRIDS = (41, 81, 161, 321)
HORIZONS = (3.2, 4.8, 7.2, 9.6)
ITEMS = ('1', '2', '3', '4', '5')
# Tolerances of the agreement checks (what "the same outputs" means here).
TOL_ROUND_OFF = 1e-12        # [m, rad] kernel vs NumPy reference, same RK4 on the same samples
TOL_CONTINUOUS = 5e-5        # [m, rad] fixed 1.5 ms RK4 vs solve_ivp on the continuous pattern
TOL_INDICATOR_REL = 1e-9     # relative, raw indicators and K of a batch vs another
TOL_INDICATOR_ABS = 1e-12    # absolute floor of the same check (SI units)
TARGETS = {
    'full_solve_ms': 10.0, 'cached_ms': 1.0, 'e2e_p99_fraction': 0.02,
    'vs_solve_ivp': 100.0, 'vs_numpy_batch': 20.0,
}


def log(message: str) -> None:
    """Print a progress line to stderr."""
    print(f'[bench {time.strftime("%H:%M:%S")}] {message}', file=sys.stderr, flush=True)


def summary(seconds) -> dict:
    """n, median, p99, min and max of durations given in seconds, in milliseconds."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return {'n': 0, 'median': math.nan, 'p99': math.nan, 'min': math.nan, 'max': math.nan}
    return {'n': int(ms.size), 'median': float(np.median(ms)),
            'p99': float(np.percentile(ms, 99)), 'min': float(ms.min()),
            'max': float(ms.max())}


def timed(fn, *args, **kwargs):
    """(seconds, result) of one call."""
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - start, out


def walking_set(i: int, base) -> dict:
    """Return the i-th walking-parameter set of a sequence that never repeats.

    Step lengths 0.30 .. 0.40 m (golden-ratio sequence), the other fields as
    configured: what a walking controller adapting the step length every step sends.
    """
    frac = (i * 0.6180339887498949) % 1.0
    values = {name: float(getattr(base, name)) for name in WALKING_FIELDS}
    values['step_length'] = round(0.30 + 0.10 * frac, 9)
    return values


def agreement(a: dict, b: dict, names=None) -> dict:
    """Compare two raw-indicator dicts: equal fall pattern and max differences.

    Returns {'max_abs', 'max_rel', 'same_falls', 'ok'}; ``ok`` applies
    |a − b| <= TOL_INDICATOR_REL |a| + TOL_INDICATOR_ABS to every finite entry.
    """
    names = list(a) if names is None else names
    max_abs = max_rel = 0.0
    ok = True
    same = bool(np.array_equal(a['fell'], b['fell'])
                and np.array_equal(a['fall_reason'], b['fall_reason']))
    for name in names:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        finite = np.isfinite(x)
        if not np.array_equal(finite, np.isfinite(y)):
            ok = False
            continue
        diff = np.abs(x[finite] - y[finite])
        if diff.size:
            max_abs = max(max_abs, float(diff.max()))
            scale = np.abs(x[finite])
            max_rel = max(max_rel, float(np.max(diff / np.maximum(scale, 1e-300))))
            ok &= bool(np.all(diff <= TOL_INDICATOR_REL * scale + TOL_INDICATOR_ABS))
    return {'max_abs': max_abs, 'max_rel': max_rel, 'same_falls': same, 'ok': bool(ok and same)}


# -- 1. one simulation ------------------------------------------------------------------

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


# -- 2. the full solve ------------------------------------------------------------------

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


# -- 3. NumPy-vectorised batch and ablations ----------------------------------------------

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


# -- 4. the node end to end ---------------------------------------------------------------

def bench_node(config, opts) -> dict:
    """Item 4: estimate published -> corrected_surface received, over loopback DDS."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ground_height_corrector import node as node_module
    node_class = getattr(node_module, 'GroundHeightCorrector', None) or getattr(
        node_module, 'GroundHeightCorrectorNode')
    topics = config.node
    # A namespace of its own: other runs of this project on the same machine and domain
    # (tests, demos) use the same relative topic names and must not answer our estimates.
    namespace = f'ghc_bench_{os.getpid()}'
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    probe = rclpy.create_node('ghc_bench_probe', context=context, namespace=namespace)
    cond = threading.Condition()
    received = {}

    def on_output(msg):
        now = time.monotonic()
        with cond:
            received[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = now
            cond.notify_all()
    est_pub = probe.create_publisher(PoseWithCovarianceStamped, topics.surface_topic,
                                     QoSProfile(depth=10))
    walk_pub = probe.create_publisher(Float64MultiArray, topics.walking_topic,
                                      QoSProfile(depth=10))
    probe.create_subscription(PoseWithCovarianceStamped, topics.output_topic, on_output,
                              QoSProfile(depth=10))
    probe_executor = SingleThreadedExecutor(context=context)
    probe_executor.add_node(probe)
    probe_thread = threading.Thread(target=probe_executor.spin, daemon=True)
    probe_thread.start()
    stamp_counter = [0]

    def estimate(mu):
        stamp_counter[0] += 1
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = 'odom'
        msg.header.stamp.sec = 1000 + stamp_counter[0]
        msg.pose.pose.position.z = float(mu)
        msg.pose.pose.orientation.w = 1.0
        covariance = [0.0] * 36
        covariance[14] = SIGMA ** 2
        msg.pose.covariance = covariance
        return msg

    def walking_msg(values):
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=name, size=1, stride=1)
                          for name in WALKING_FIELDS]
        msg.data = [float(values[name]) for name in WALKING_FIELDS]
        return msg

    def wait_received(stamp, timeout):
        end = time.monotonic() + timeout
        with cond:
            while stamp not in received:
                left = end - time.monotonic()
                if left <= 0:
                    return None
                cond.wait(left)
            return received[stamp]

    def run_combo(kind, mode, walk_base):
        node = node_class(context=context, namespace=namespace)
        # The node logs every walking-parameter update at INFO; that happens before each
        # measured estimate, and at 300+ updates per run would only flood the output.
        node.get_logger().set_level(rclpy.logging.LoggingSeverity.WARN)
        # Observation only: note when the node's estimate callback starts, to split the
        # latency into delivery + dispatch (publish -> callback) and the node's own part.
        arrivals = {}
        for sub in node.subscriptions:
            if sub.msg_type is PoseWithCovarianceStamped:
                def noted(msg, inner=sub.callback):
                    arrivals[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.monotonic()
                    inner(msg)
                sub.callback = noted
        executor = (MultiThreadedExecutor(context=context) if kind == 'multi'
                    else SingleThreadedExecutor(context=context))
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        try:
            end = time.monotonic() + 10.0
            while time.monotonic() < end and not (
                    est_pub.get_subscription_count() >= 1
                    and walk_pub.get_subscription_count() >= 1
                    and probe.count_publishers(topics.output_topic) >= 1):
                time.sleep(0.01)

            def handled():
                return node.diagnostic_values()['walking_messages']

            def send_walking(values, timeout=2.0):
                before = handled()
                walk_pub.publish(walking_msg(values))
                end = time.monotonic() + timeout
                while handled() <= before and time.monotonic() < end:
                    time.sleep(0.001)
            send_walking({name: getattr(config.walking, name) for name in WALKING_FIELDS})
            latencies, lost, to_callback, from_callback = [], 0, [], []
            before = node.diagnostic_values()
            total = opts.estimates + opts.node_warmup
            for i in range(total):
                if mode == 'changing':
                    send_walking(walking_set(walk_base + i, config.walking))
                msg = estimate(0.02 * math.sin(0.7 * i))
                stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
                sent = time.monotonic()
                est_pub.publish(msg)
                got = wait_received(stamp, 2.0)
                if i >= opts.node_warmup:
                    if got is None:
                        lost += 1
                    else:
                        latencies.append(got - sent)
                        if stamp in arrivals:
                            to_callback.append(arrivals[stamp] - sent)
                            from_callback.append(got - arrivals[stamp])
                if i == opts.node_warmup - 1:
                    before = node.diagnostic_values()
                time.sleep(opts.node_gap)
            after = node.diagnostic_values()
        finally:
            executor.shutdown(timeout_sec=2.0)
            node.close()
            node.destroy_node()
            thread.join(2.0)
        counters = {k: after[k] - before.get(k, 0) for k in after
                    if k.startswith(('answers.', 'fallback')) or k in (
                        'estimates', 'published', 'deadline_misses', 'superseded',
                        'worker_faults')}
        return {'executor': kind, 'mode': mode, 'latency': summary(latencies), 'lost': lost,
                'to_callback': summary(to_callback), 'from_callback': summary(from_callback),
                'counters': {k: v for k, v in counters.items() if v},
                'node_latency_p50': after.get('latency_ms_p50', math.nan),
                'node_latency_p99': after.get('latency_ms_p99', math.nan),
                'node_solve_p50': after.get('solve_ms_p50', math.nan),
                'node_solve_p99': after.get('solve_ms_p99', math.nan),
                'latencies_ms': [1e3 * v for v in latencies]}
    combos = []
    try:
        walk_base = 100000
        for kind in opts.executors:
            for mode in ('cached', 'changing'):
                log(f'  node: {kind}-threaded executor, {mode} walking parameters')
                combos.append(run_combo(kind, mode, walk_base))
                walk_base += 10000
    finally:
        probe_executor.shutdown(timeout_sec=2.0)
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        probe_thread.join(2.0)
    return {'combos': combos, 'period_ms': 1e3 * config.walking.step_duration,
            'estimates': opts.estimates, 'gap_ms': 1e3 * opts.node_gap}


# -- 5. cold start ------------------------------------------------------------------------

_START_SCRIPT = r'''
import json, time
t0 = time.perf_counter()
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver
t1 = time.perf_counter()
solver = Solver(load_config())
solver.warm_up()
t2 = time.perf_counter()
solver.solve(0.0, 0.01)
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "jit": t2 - t1, "first_solve": t3 - t2}))
'''


def _start_once(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    start = time.perf_counter()
    result = subprocess.run([sys.executable, '-c', _START_SCRIPT], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, timeout=900)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f'start-up subprocess failed: {result.stderr[-2000:]}')
    out = json.loads(result.stdout.strip().splitlines()[-1])
    out['process'] = wall
    return out


def bench_cold_start(config, opts) -> dict:
    """Item 5: fresh interpreter, import + warm-up with an empty and a warm numba cache."""
    cold, warm = [], []
    for i in range(opts.cold_reps):
        with tempfile.TemporaryDirectory(prefix='ghc-numba-cache-') as cache_dir:
            log(f'  cold start {i + 1}/{opts.cold_reps} (empty numba cache, about a minute)')
            cold.append(_start_once(cache_dir))
            for _ in range(opts.warm_reps if i == 0 else 0):
                warm.append(_start_once(cache_dir))

    def agg(runs):
        return {key: float(np.median([r[key] for r in runs])) for key in runs[0]} if runs else {}
    return {'cold': agg(cold), 'warm': agg(warm), 'cold_n': len(cold), 'warm_n': len(warm)}


# -- report -------------------------------------------------------------------------------

def machine_info() -> dict:
    """CPU model, core count, OS and the versions the numbers depend on."""
    import llvmlite
    import scipy
    info = {'cpu': platform.processor() or platform.machine(), 'cores': os.cpu_count(),
            'os': platform.platform(), 'python': platform.python_version(),
            'numpy': np.__version__, 'numba': numba.__version__,
            'llvmlite': llvmlite.__version__, 'scipy': scipy.__version__,
            'numba_threads': numba.config.NUMBA_NUM_THREADS}
    try:
        lscpu = subprocess.run(['lscpu'], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True, timeout=10).stdout
        fields = dict(line.split(':', 1) for line in lscpu.splitlines() if ':' in line)
        fields = {k.strip(): v.strip() for k, v in fields.items()}
        info['cpu'] = fields.get('Model name', info['cpu'])
        info['cores'] = f"{fields.get('CPU(s)', info['cores'])} CPUs " \
                        f"({fields.get('Core(s) per socket', '?')} cores/socket, " \
                        f"{fields.get('Thread(s) per core', '?')} threads/core)"
        flags = fields.get('Flags', '').split()
        info['simd'] = ' '.join(f for f in ('avx2', 'fma', 'avx512f') if f in flags)
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        with open('/etc/os-release', encoding='utf-8') as stream:
            release = dict(line.rstrip().split('=', 1) for line in stream if '=' in line)
        info['os'] = release.get('PRETTY_NAME', info['os']).strip('"')
    except OSError:
        pass
    try:
        info['threading_layer'] = numba.threading_layer()
    except ValueError:
        info['threading_layer'] = 'not yet initialised'
    return info


def code_revision() -> str:
    """Return the git revision of the package and which of its files differ from it."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        def git(*args):
            return subprocess.run(['git', *args], cwd=here, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True, timeout=10).stdout
        head = git('rev-parse', '--short', 'HEAD').strip()
        changed = [line[3:] for line in git('status', '--porcelain', '--', '.').splitlines()]
    except (OSError, subprocess.SubprocessError):
        return 'n/a'
    if not head:
        return 'n/a'
    return head + (f" + uncommitted changes in {', '.join(changed)}" if changed else '')


def cpu_snapshot() -> tuple:
    """(wall, busy CPU seconds of the machine, steal seconds, CPU seconds of this process)."""
    wall = time.perf_counter()
    t = os.times()
    own = t.user + t.system + t.children_user + t.children_system
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            v = [int(x) for x in stream.readline().split()[1:]]
        tick = os.sysconf('SC_CLK_TCK')
        # user nice system idle iowait irq softirq steal (guest time is inside user/nice)
        return wall, (v[0] + v[1] + v[2] + v[5] + v[6]) / tick, v[7] / tick, own
    except (OSError, ValueError, IndexError):
        return wall, math.nan, math.nan, own


def other_load(before, after) -> dict:
    """Average CPU cores used by other processes (and stolen by the host) in between."""
    wall = after[0] - before[0]
    others = (after[1] - before[1]) - (after[3] - before[3])
    return {'wall_s': wall, 'others': max(0.0, others) / wall,
            'steal': (after[2] - before[2]) / wall}


def _load() -> str:
    try:
        return ' / '.join(f'{v:.2f}' for v in os.getloadavg())
    except OSError:
        return 'n/a'


def _f(value, digits=2):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}f}'


def _verdict(ok):
    return 'met' if ok else '**missed**'


def targets(results) -> list:
    """(target, measured, met) rows of the issue's targets."""
    rows = []
    solve = results.get('2')
    if isinstance(solve, dict) and 'rows' in solve:
        for row in solve['rows']:
            if row['grid'] == 161 and row['threads'] == 2 and row['label'].startswith('grid'):
                med = row['full']['median']
                rows.append(('Full solve, 161 points, new walking parameters, 2 threads: '
                             'median <= 10 ms', f"{_f(med)} ms (p99 {_f(row['full']['p99'])} ms)",
                             med <= TARGETS['full_solve_ms']))
    node = results.get('4')
    if isinstance(node, dict) and 'combos' in node:
        period = node['period_ms']
        for combo in node['combos']:
            name = f"{combo['executor']}-threaded executor"
            if combo['mode'] == 'cached':
                inside = combo['node_latency_p50']
                rows.append((f'Cached path inside the node ({name}): median <= 1 ms',
                             f"{_f(inside, 3)} ms arrival->publish; "
                             f"{_f(combo['latency']['median'], 3)} ms incl. DDS both ways",
                             inside <= TARGETS['cached_ms']))
            else:
                p99 = combo['latency']['p99']
                rows.append((f'End to end, walking parameters changing ({name}): '
                             'p99 <= 2 % of T (16 ms)',
                             f"{_f(p99)} ms = {_f(100 * p99 / period)} % of T",
                             p99 <= TARGETS['e2e_p99_fraction'] * period))
    single = results.get('1')
    if isinstance(single, dict) and 'ratio_solve_ivp' in single:
        rows.append(('One run: >= 100x faster than solve_ivp',
                     f"{_f(single['ratio_solve_ivp'], 0)}x",
                     single['ratio_solve_ivp'] >= TARGETS['vs_solve_ivp']))
    batch = results.get('3')
    if isinstance(batch, dict) and 'ratio_numpy_vs_top' in batch:
        rows.append(('Batch: >= 20x faster than the NumPy-vectorised batch',
                     f"{_f(batch['ratio_numpy_vs_top'], 0)}x (2 threads), "
                     f"{_f(batch['ratio_numpy_vs_1thr'], 0)}x (1 thread)",
                     batch['ratio_numpy_vs_1thr'] >= TARGETS['vs_numpy_batch']))
    return rows


def render_markdown(results, info, command, elapsed, opts) -> str:
    """Render the results.md text."""
    out = ['# Benchmarks', '',
           'Produced by `ground_height_corrector/bench.py` (issue 5) in one process and one run; '
           'compared variants are interleaved repetition by repetition, so ratios are measured '
           'under the same machine load. Times are wall-clock (`time.perf_counter`).', '',
           '## Command', '', '```', command, '```', '',
           ('Run by `make bench`, which runs exactly this with the project venv\'s Python. '
            if info.get('via_make') else '') + f"ROS: {info.get('ros')}.", '',
           f"Run {info['date']}, {elapsed:.0f} s in total"
           + (' (`--quick`: fewer repetitions)' if opts.quick else '') + '.', '',
           '## Machine and versions', '',
           '| | |', '|---|---|',
           f"| CPU | {info.get('cpu')} ({info.get('simd', '')}) |",
           f"| cores | {info.get('cores')} |",
           f"| OS | {info.get('os')} |",
           f"| code | git {info.get('code')} |",
           f"| Python | {info['python']} |",
           f"| NumPy / SciPy | {info['numpy']} / {info['scipy']} |",
           f"| numba / llvmlite | {info['numba']} / {info['llvmlite']} "
           f"(threading layer {info.get('threading_layer')}, "
           f"{info['numba_threads']} threads max) |",
           f"| load average (1 / 5 / 15 min) at the start | {info.get('load_start')} |", '']
    loads = info.get('loads') or {}
    if loads:
        out += ['The machine is shared. CPU used by other processes while each item ran '
                '(from /proc/stat, minus this process and its children), and CPU time the '
                'hypervisor stole, in cores on average (of 2):', '',
                '| item | duration [s] | other processes [cores] | steal [cores] |',
                '|---|---|---|---|']
        out += [f"| {item} | {_f(v['wall_s'], 0)} | {_f(v['others'])} | {_f(v['steal'])} |"
                for item, v in sorted(loads.items())]
        out.append('')
    rows = targets(results)
    if rows:
        out += ['## Targets', '', '| target | measured | |', '|---|---|---|']
        out += [f'| {name} | {measured} | {_verdict(ok)} |' for name, measured, ok in rows]
        out.append('')
    for item in ITEMS:
        value = results.get(item)
        if isinstance(value, dict) and 'error' in value:
            out += [f'## Item {item}: failed', '', '```', value['error'], '```', '']
    out += _md_single(results.get('1'))
    out += _md_solve(results.get('2'))
    out += _md_batch(results.get('3'))
    out += _md_node(results.get('4'))
    out += _md_start(results.get('5'))
    return '\n'.join(out) + '\n'


def _ok(value):
    return _present(value) and 'error' not in value


def _present(value):
    return isinstance(value, dict)


def _md_single(r):
    if not _ok(r):
        return []
    k = r['kernel']
    return [
        '## 1. One 4.8 s simulation', '',
        f"One traced run at z̃ = {r['offset']} m (EC, no fall): {r['steps']} RK4 steps of "
        f"{1e3 * r['dt']:.5f} ms, every sample logged.", '',
        '| implementation | runs | median [ms] | p99 [ms] | × kernel | agreement with the '
        'kernel |', '|---|---|---|---|---|---|',
        f"| numba kernel (`Scenario.run`) | {k['n']} | {_f(k['median'], 3)} | "
        f"{_f(k['p99'], 3)} | 1 | — |",
        f"| NumPy/Python reference (`ReferenceModel.simulate`, same RK4, same samples) | "
        f"{r['reference']['n']} | {_f(r['reference']['median'], 0)} | "
        f"{_f(r['reference']['p99'], 0)} | {_f(r['ratio_reference'], 0)} | max |Δz|, |Δφ| = "
        f"{r['reference_max_dev']:.1e} (tolerance {TOL_ROUND_OFF:g}); indicators "
        f"{'equal' if r['reference_indicators']['ok'] else '**differ**'} to "
        f"{r['reference_indicators']['max_rel']:.1e} rel. |",
        f"| `solve_ivp` RK45, rtol 1e-6 (atol default 1e-6), continuous-time NumPy rhs | "
        f"{r['solve_ivp']['n']} | {_f(r['solve_ivp']['median'], 0)} | "
        f"{_f(r['solve_ivp']['p99'], 0)} | {_f(r['ratio_solve_ivp'], 0)} | max |Δz|, |Δφ| = "
        f"{r['solve_ivp_max_dev']:.1e} (tolerance {TOL_CONTINUOUS:g}: RK4's own error at the "
        f"Table-I step); φ extrema {r['solve_ivp_phi_extrema_dev']:.1e} rad |", '',
        f"Checks: reference {_verdict(r['ok_reference'])}, solve_ivp "
        f"{_verdict(r['ok_solve_ivp'])}. solve_ivp took {r['solve_ivp_steps']} output samples "
        f"and {r['solve_ivp_nfev']} right-hand-side calls of {_f(r['rhs_call_us'], 0)} µs each "
        f"(≈ {_f(100 * r['solve_ivp_rhs_share'], 0)} % of its time): its cost is mostly the "
        'NumPy model evaluation, the same as the reference\'s.', '']


def _md_solve(r):
    if not _ok(r):
        return []
    out = ['## 2. Full solve per footstep (`Solver.solve`, walking parameters not seen before)',
           '',
           f"σ = {r['sigma']} m, so K(z̃) on ±0.06 m; each repetition uses a new step length "
           f"(0.30–0.40 m), i.e. a full Scenario (pattern, periodic-state Newton, shared "
           f"prefix) + the grid batch + the ideal-contact run + eq. 5. {r['reps']} "
           'repetitions, all variants interleaved. "Cached" = the same walking parameters '
           'again (one eq.-5 optimisation). µs per lane-step = median / (grid points × RK4 '
           'steps after the shared prefix); "needed" counts only steps before a lane falls.',
           '', '| variant | median [ms] | p99 [ms] | max [ms] | cached median [ms] | cached '
           'p99 [ms] | µs / lane-step | µs / needed lane-step |',
           '|---|---|---|---|---|---|---|---|']
    for row in r['rows']:
        f, c = row['full'], row['cached']
        out.append(f"| {row['label']} | {_f(f['median'])} | {_f(f['p99'])} | {_f(f['max'])} | "
                   f"{_f(c['median'], 3)} | {_f(c['p99'], 3)} | {_f(row['us_per_lane_step'], 4)}"
                   f" | {_f(row['us_per_needed_lane_step'], 4)} |")
    out.append('')
    by = {(row['grid'], row['threads'], row['horizon']): row for row in r['rows']}
    horizon0 = next(row['horizon'] for row in r['rows'] if row['label'].startswith('grid'))
    out += ['Growth with the grid (median, relative to 41 points) and thread speed-up:', '',
            '| grid | lane-steps | 1 thread | 2 threads | speed-up 2 vs 1 thread |',
            '|---|---|---|---|---|']
    for grid in GRIDS:
        one, two = by.get((grid, 1, horizon0)), by.get((grid, 2, horizon0))
        base1, base2 = by.get((GRIDS[0], 1, horizon0)), by.get((GRIDS[0], 2, horizon0))
        if one is None:
            continue
        growth = one['full']['median'] / base1['full']['median']
        cells = [f"{_f(one['full']['median'])} ms ({_f(growth)}×)"]
        if two is not None:
            cells.append(f"{_f(two['full']['median'])} ms "
                         f"({_f(two['full']['median'] / base2['full']['median'])}×)")
            cells.append(_f(one['full']['median'] / two['full']['median']))
        else:
            cells += ['n/a', 'n/a']
        out.append(f"| {grid} | {one['lane_steps']} | " + ' | '.join(cells) + ' |')
    out += ['', 'Growth with the horizon (161 points):', '',
            '| horizon [s] | lane-steps | 1 thread [ms] | 2 threads [ms] |', '|---|---|---|---|']
    for horizon in HORIZONS:
        one, two = by.get((161, 1, horizon)), by.get((161, 2, horizon))
        if one is None:
            continue
        out.append(f"| {horizon} | {one['lane_steps']} | {_f(one['full']['median'])} | "
                   f"{_f(two['full']['median']) if two else 'n/a'} |")
    if r['breakdown']:
        b = r['breakdown']
        names = [('config', 'Config.replace (validation)'), ('pattern', 'pattern (build_pattern)'),
                 ('periodic_state', 'periodic state (Newton)'),
                 ('prefix', 'shared flat prefix (1 lane)'),
                 ('scenario_other', 'rest of Scenario()'),
                 ('batch', f"batch, 161 lanes, {r['breakdown_threads']} threads"),
                 ('reference_run', 'ideal-contact run (1 lane)'), ('cost', 'K from indicators'),
                 ('optimise', 'eq.-5 optimisation')]
        total = sum(b[name]['median'] for name, _ in names)
        out += ['', 'Where a 161-point solve goes (each part timed on its own, same '
                'repetitions; medians need not add up to the median of the whole):', '',
                '| part | median [ms] | p99 [ms] | share |', '|---|---|---|---|']
        for name, title in names:
            out.append(f"| {title} | {_f(b[name]['median'], 3)} | {_f(b[name]['p99'], 3)} | "
                       f"{_f(100 * b[name]['median'] / total, 0)} % |")
        out.append(f'| sum of medians | {_f(total, 3)} | | |')
    out += ['', '![scaling](scaling.png)', '']
    return out


def _md_batch(r):
    if not _ok(r):
        return []
    out = ['## 3. The batch alone: NumPy-vectorised vs the kernel', '',
           f"{r['lanes']} lanes (z̃ on ±0.06 m), {r['steps']} RK4 steps each after the shared "
           f"prefix ({r['falls']} lanes fall on the way). The NumPy version "
           '(`model/vectorized.py`) has the lanes as an array axis and the time loop in Python, '
           'the same model, integrator, samples and indicator rules.', '',
           '| implementation | runs | median [ms] | p99 [ms] | × numba batch (all threads) |',
           '|---|---|---|---|---|']
    for row in r['rows']:
        t = row['time']
        out.append(f"| {row['label']} | {t['n']} | {_f(t['median'])} | {_f(t['p99'])} | "
                   f"{_f(row['ratio'])} |")
    out += ['', 'Agreement with the numba batch (raw indicators, tolerance '
            f'{TOL_INDICATOR_REL:g} relative + {TOL_INDICATOR_ABS:g}; falls must match '
            'exactly):', '', '| variant | same falls | max abs diff | max rel diff | |',
            '|---|---|---|---|---|']
    for label, check in r['checks'].items():
        out.append(f"| {label} | {check['same_falls']} | {check['max_abs']:.1e} | "
                   f"{check['max_rel']:.1e} | {_verdict(check['ok'])} |")
    out += ['', f"K(z̃) of the NumPy batch differs from the kernel's by at most "
            f"{r['k_max_dev']:.1e}.", '']
    return out


def _md_node(r):
    if not _ok(r):
        return []
    period = r['period_ms']
    out = ['## 4. The node end to end', '',
           'One process, its own rclpy Context, DDS on loopback: a probe node publishes a '
           'surface estimate (σ = 0.01 m) and waits for the `corrected_surface` with the same '
           f"stamp (closed loop, {_f(r['gap_ms'], 0)} ms pause between estimates), "
           f"{r['estimates']} measured estimates per row after a few unmeasured ones. "
           '"changing": new walking parameters (step length) are published and applied '
           'before every estimate, so every estimate needs a full solve; "cached": '
           'unchanged walking parameters. The node (as `main` builds it, in a namespace of '
           'the run\'s own; its INFO log of each walking update, which precedes the '
           'estimate, silenced) runs in its own executor, the probe in another. Latency = '
           'probe publish -> probe callback (DDS both ways included), split at the start of '
           'the node\'s estimate callback into "to callback" (DDS delivery + executor '
           'dispatch) and "callback -> received" (validation, solve, publish, DDS back); '
           '"inside" = the node\'s own arrival -> publish (its diagnostics, first unmeasured '
           'estimates included).', '',
           '| executor | walking | p50 [ms] | p99 [ms] | max [ms] | p99 / T | to callback p50 / '
           'p99 / max [ms] | callback -> received p50 / p99 / max [ms] | inside p50 / p99 [ms] '
           '| answers |', '|---|---|---|---|---|---|---|---|---|---|']
    for c in r['combos']:
        lat = c['latency']
        answers = ', '.join(f'{k} {v}' for k, v in sorted(c['counters'].items())
                            if k.startswith(('answers.', 'fallback', 'deadline')))
        lost = f"; **{c['lost']} lost**" if c['lost'] else ''
        out.append(f"| {c['executor']} | {c['mode']} | {_f(lat['median'], 3)} | "
                   f"{_f(lat['p99'], 3)} | {_f(lat['max'], 3)} | "
                   f"{_f(100 * lat['p99'] / period)} % | {_split(c.get('to_callback'))} | "
                   f"{_split(c.get('from_callback'))} | {_f(c['node_latency_p50'], 3)} / "
                   f"{_f(c['node_latency_p99'], 3)} | {answers}{lost} |")
    out += ['', f'Step period T = {period:.0f} ms.', '', '![latency](latency.png)', '']
    return out


def _split(s):
    if not s or not s.get('n'):
        return 'n/a'
    return f"{_f(s['median'], 2)} / {_f(s['p99'], 2)} / {_f(s['max'], 1)}"


def _md_start(r):
    if not _ok(r):
        return []
    cold, warm = r['cold'], r['warm']
    out = ['## 5. Cold start', '',
           'A fresh interpreter imports the package and runs `Solver.warm_up()` (compiles or '
           'loads every kernel the solver and the node use), then one full solve; '
           '`NUMBA_CACHE_DIR` points at an empty temporary directory (cold), then at the same '
           'directory again (warm cache).', '',
           '| numba cache | runs | import [s] | JIT / cache load [s] | first solve [ms] | whole '
           'process [s] |', '|---|---|---|---|---|---|']
    for name, values, n in (('empty', cold, r['cold_n']), ('warm', warm, r['warm_n'])):
        if values:
            out.append(f"| {name} | {n} | {_f(values['import'])} | {_f(values['jit'])} | "
                       f"{_f(1e3 * values['first_solve'], 1)} | {_f(values['process'])} |")
    if cold and warm:
        out += ['', f"A warm cache starts {_f(cold['process'] / warm['process'], 0)}× faster."]
    out.append('')
    return out


def plot(results, out_dir) -> list:
    """Write scaling.png and latency.png; return the file names written."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    written = []
    solve = results.get('2')
    if _ok(solve):
        rows = solve['rows']
        horizon0 = next(row['horizon'] for row in rows if row['label'].startswith('grid'))
        fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
        for threads, marker in ((1, 'o'), (2, 's')):
            sel = [row for row in rows if row['threads'] == threads
                   and row['horizon'] == horizon0 and row['label'].startswith('grid')]
            if not sel:
                continue
            grid = [row['grid'] for row in sel]
            axes[0].errorbar(grid, [row['full']['median'] for row in sel],
                             yerr=[[0] * len(sel), [row['full']['p99'] - row['full']['median']
                                                    for row in sel]],
                             marker=marker, capsize=3, label=f'{threads} thread(s), median, p99')
            axes[2].plot(grid, [row['us_per_lane_step'] for row in sel], marker=marker,
                         label=f'{threads} thread(s)')
            hsel = sorted((row for row in rows if row['threads'] == threads
                           and row['grid'] == 161), key=lambda row: row['horizon'])
            axes[1].errorbar([row['horizon'] for row in hsel],
                             [row['full']['median'] for row in hsel],
                             yerr=[[0] * len(hsel), [row['full']['p99'] - row['full']['median']
                                                     for row in hsel]],
                             marker=marker, capsize=3, label=f'{threads} thread(s)')
        axes[0].axhline(TARGETS['full_solve_ms'], color='k', ls=':', lw=1,
                        label='target at 161 points')
        axes[0].set(xlabel='K grid points', ylabel='full solve [ms]', xticks=list(GRIDS),
                    title='Full solve vs grid size (horizon 4.8 s)')
        axes[1].set(xlabel='horizon [s]', ylabel='full solve [ms]',
                    title='Full solve vs horizon (161 points)')
        axes[2].set(xlabel='K grid points', ylabel='µs per lane-step', xticks=list(GRIDS),
                    title='Full solve per simulated lane-step')
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_ylim(bottom=0)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, 'scaling.png'), dpi=110)
        plt.close(fig)
        written.append('scaling.png')
    node = results.get('4')
    if _ok(node):
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for combo in node['combos']:
            values = np.sort(combo['latencies_ms'])
            if values.size:
                ax.step(values, np.arange(1, values.size + 1) / values.size, where='post',
                        label=f"{combo['executor']}-threaded, {combo['mode']}")
        ax.axvline(TARGETS['e2e_p99_fraction'] * node['period_ms'], color='k', ls=':', lw=1,
                   label='2 % of T')
        ax.set(xscale='log', xlabel='estimate -> corrected_surface [ms]',
               ylabel='fraction of estimates', title='Node end-to-end latency (CDF)')
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, 'latency.png'), dpi=110)
        plt.close(fig)
        written.append('latency.png')
    return written


# -- main ---------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser."""
    parser = argparse.ArgumentParser(
        prog='python -m ground_height_corrector.bench',
        description='Benchmarks of issue 5, side by side in one process; writes '
                    '<out>/results.md, results.json and PNG plots.')
    parser.add_argument('--quick', action='store_true',
                        help='fewer repetitions (a smoke run; numbers are noisier)')
    parser.add_argument('--out', default='bench', help='output directory (default: bench)')
    parser.add_argument('--items', default=','.join(ITEMS),
                        help='comma-separated subset of 1,2,3,4,5 (default: all)')
    parser.add_argument('--config', default=None, help='parameter file merged over the defaults')
    parser.add_argument('--reps', type=int, default=None,
                        help='repetitions of every full-solve variant (default 100, quick 30)')
    parser.add_argument('--estimates', type=int, default=None,
                        help='measured estimates per node run (default 300, quick 60)')
    parser.add_argument('--executors', default='multi,single',
                        help='node executors to measure: multi, single or both')
    parser.add_argument('--cold-reps', type=int, default=None,
                        help='cold starts with an empty numba cache (default 2, quick 1)')
    return parser


def main(argv=None) -> int:
    """Run the selected benchmarks and write the report; 0 if every item ran."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['--']:      # `ground-height-corrector bench -- --quick ...`
        argv = argv[1:]
    opts = build_parser().parse_args(argv)
    quick = opts.quick
    opts.reps = opts.reps or (30 if quick else 100)
    opts.kernel_reps = 30 if quick else 100
    opts.slow_reps = 1 if quick else 3
    opts.numpy_reps = 2 if quick else 5
    opts.estimates = opts.estimates or (60 if quick else 300)
    opts.node_warmup = 10
    opts.node_gap = 0.01
    opts.cold_reps = 1 if quick and opts.cold_reps is None else (opts.cold_reps or 2)
    opts.warm_reps = 1 if quick else 3
    opts.executors = [e.strip() for e in opts.executors.split(',') if e.strip()]
    if any(e not in ('multi', 'single') for e in opts.executors):
        build_parser().error('--executors takes multi, single or multi,single')
    items = [i.strip() for i in opts.items.split(',') if i.strip()]
    if any(i not in ITEMS for i in items):
        build_parser().error(f'--items takes a subset of {",".join(ITEMS)}')
    os.makedirs(opts.out, exist_ok=True)
    config = load_config(opts.config)
    command = 'python -m ground_height_corrector.bench' + ''.join(f' {a}' for a in argv)
    start = time.perf_counter()
    info = machine_info()
    info['date'] = datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')
    info['load_start'] = _load()
    info['code'] = code_revision()
    info['via_make'] = bool(os.environ.get('MAKELEVEL'))
    info['ros'] = (f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID')}, discovery "
                   f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")
    log(f'warming up the kernels ({numba.config.NUMBA_NUM_THREADS} threads)')
    Solver(config).warm_up()
    functions = {'1': bench_single_run, '2': bench_solve, '3': bench_numpy_batch,
                 '4': bench_node, '5': bench_cold_start}
    titles = {'1': 'one simulation: kernel vs NumPy reference vs solve_ivp',
              '2': 'full solve: grids x threads x horizons', '3': 'NumPy-vectorised batch',
              '4': 'node end to end', '5': 'cold start'}
    results = {}
    loads = {}
    info['loads'] = loads
    failed = False
    for item in sorted(items):
        log(f'item {item}: {titles[item]}')
        before = cpu_snapshot()
        try:
            results[item] = functions[item](config, opts)
        except Exception as exc:  # noqa: BLE001 - report the failure, keep the others
            failed = True
            results[item] = {'error': f'{type(exc).__name__}: {exc}\n{traceback.format_exc()}'}
            log(f'item {item} failed: {exc}')
        loads[item] = other_load(before, cpu_snapshot())
        log(f'  other processes used {loads[item]["others"]:.2f} cores meanwhile')
    info['threading_layer'] = machine_info().get('threading_layer')
    elapsed = time.perf_counter() - start
    plots = plot(results, opts.out)
    text = render_markdown(results, info, command, elapsed, opts)
    with open(os.path.join(opts.out, 'results.md'), 'w', encoding='utf-8') as stream:
        stream.write(text)
    with open(os.path.join(opts.out, 'results.json'), 'w', encoding='utf-8') as stream:
        json.dump({'command': command, 'machine': info, 'elapsed_s': elapsed,
                   'results': results, 'plots': plots}, stream, indent=1, default=str)
    for name, measured, ok in targets(results):
        log(f'{"MET   " if ok else "MISSED"} {name}: {measured}')
    log(f'wrote {os.path.join(opts.out, "results.md")} in {elapsed:.0f} s')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
