"""Item 9 (``look_ahead``): the look-ahead's answer against its lane floor, and through the node.

Side by side in one process, interleaved repetition by repetition (the order rotated)
on 2 threads, the node's configuration (risk gate on):

* the periodic lane batch (``Scenario.batch`` of the 161-point grid, 4.8 s per lane),
  whose time per lane-second simulated is the throughput the floor is measured with;
* ``Solver.solve_from_state_plan`` without and with ``solver.swing_heights``
  0.03, 0.04, 0.05, 0.06 m, on a *calm* state (σ = 10 mm: the risk gate's probe
  answers periodically) and a *risky* one (σ = 20 mm: the whole look-ahead), the
  same robot state for every variant of a repetition (the orbit's at phase 0 pitched
  by N(0, 0.03) rad, pitch rate N(0, 0.2) rad/s, level plans).

Per variant the answer's p50/p99 wall time and its median CPU time (the process's:
the worker and the lane pool's helper). The *lane floor* of the risky answer with
swing heights is its lane-seconds (pairs × nodes lanes, each from the state's sample
to the horizon's end) × the periodic batch's median time per lane-second, and
``floor_ratio`` its p50 over that floor.

Then the node in-process over loopback DDS with swing heights on and
``node.prediction`` auto: before every estimate the probe publishes a fresh robot
state (as above) and waits until the node has it; calm (σ = 10 mm) and risky
(σ = 20 mm) estimates in alternating blocks, a fresh node per block. Reported: the
end-to-end latency (estimate published -> corrected_surface received) and the CPU
per estimate of the node's threads (``NodeBench``).
"""

import dataclasses
import time

import numba
import numpy as np

from ground_height_corrector.bench.common import log, summary
from ground_height_corrector.optimize import quantile_nodes
from ground_height_corrector.solver import Solver

HEIGHTS = (0.03, 0.04, 0.05, 0.06)
THREADS = 2
MU = 0.1                         # [m] the estimates' μ (the state's own plan is level)
SIGMAS = {'calm': 0.01, 'risky': 0.02}
GRID_SIGMA = 0.01                # [m] σ whose grid the periodic batch simulates (161 points)
GOAL_FLOOR_RATIO = 1.5
GOAL_NODE_P99_MS = 10.0
GOAL_NODE_CPU_MS = 10.0
NODE_BLOCKS = 4                  # alternating node blocks per variant (quick: 2)


def robot_states(predictor, count: int, seed: int = 0) -> list:
    """Return the repetitions' robot states: the orbit's at phase 0, tilted at random."""
    base = dataclasses.replace(predictor.orbit_state(0.0), stance_plan=0.0, other_plan=0.0)
    rng = np.random.default_rng(seed)
    return [dataclasses.replace(base, phi=base.phi + rng.normal(0.0, 0.03),
                                phi_rate=base.phi_rate + rng.normal(0.0, 0.2))
            for _ in range(count)]


def lane_seconds(solver, state, lanes: int) -> float:
    """Lane-seconds of a look-ahead of ``lanes`` lanes from ``state``: lanes × horizon."""
    predictor = solver.state_predictor()
    n0 = predictor.phase_sample(state.phase)
    return lanes * (predictor.end[predictor.changed_foothold(n0)] - n0) * predictor.dt


def simulated_seconds(fall_time: np.ndarray, start: float, stop: float) -> float:
    """Lane-seconds actually simulated: each lane from ``start`` to its fall or ``stop``."""
    ends = np.where(np.isfinite(fall_time), np.minimum(fall_time, stop), stop)
    return float(np.sum(ends - start))


def look_ahead_to_fall(solver, state, sigma: float) -> float:
    """Lane-seconds the swing look-ahead from ``state`` simulates up to each lane's fall."""
    sol = solver.config.solver
    h0 = solver.config.walking.swing_height
    apexes = sorted(set(solver.swing_heights) | {h0})
    deltas = [float(d) for d in sol.plan_offsets]
    e, _w = quantile_nodes(solver.distribution(sigma), max(2, sol.plan_nodes))
    predictor = solver.state_predictor()
    raws = predictor.plan_batch(state, MU, deltas * len(apexes), e, n_threads=1,
                                swing_heights=[h for h in apexes for _ in deltas])
    n0 = predictor.phase_sample(state.phase)
    end = predictor.end[predictor.changed_foothold(n0)]
    return sum(simulated_seconds(raw['fall_time'], n0 * predictor.dt, end * predictor.dt)
               for raw in raws)


def bench_look_ahead(config, opts) -> dict:
    """Time the look-ahead's answers side by side with the periodic batch; then the node."""
    threads = min(THREADS, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(threads)                  # the periodic batch's threads
    solvers = {'plain': Solver(config, num_threads=threads),
               'swing': Solver(config.replace(solver={'swing_heights': list(HEIGHTS)}),
                               num_threads=threads)}
    for solver in solvers.values():
        solver.warm_up()
    scenario = solvers['plain'].scenario(config.walking)
    half = solvers['plain'].half_width(GRID_SIGMA)
    grid = np.linspace(-half, half, config.solver.grid_points)
    states = robot_states(solvers['swing'].state_predictor(), opts.reps + 5)

    def batch(_state):
        return scenario.batch(grid, parallel=True)

    # One thread too: the work itself, which a machine shared with other load changes
    # less than it changes wall times and the two threads' hand-offs.
    one = Solver(config.replace(solver={'swing_heights': list(HEIGHTS)}), num_threads=1)
    one.warm_up()
    variants = {'periodic_batch': batch,
                'periodic_batch_1thread': lambda _s: scenario.batch(grid, parallel=False)}
    for name, solver in (*solvers.items(), ('swing1', one)):
        for kind, sigma in SIGMAS.items():
            variants[f'{name}_{kind}'] = (lambda s, _solver=solver, _sigma=sigma:
                                          _solver.solve_from_state_plan(MU, _sigma, state=s))
    variants['swing_risky_1thread'] = variants.pop('swing1_risky')
    variants.pop('swing1_calm')
    for state in states[:5]:                        # compile, fill the periodic caches
        for fn in variants.values():
            fn(state)
    wall = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    sources = {k: {} for k in variants if not k.startswith('periodic_batch')}
    lanes = {k: [] for k in sources}
    names = list(variants)
    for rep, state in enumerate(states[5:]):
        for name in names[rep % len(names):] + names[:rep % len(names)]:
            w, c = time.perf_counter(), time.process_time()
            answer = variants[name](state)
            wall[name].append(time.perf_counter() - w)
            cpu[name].append(time.process_time() - c)
            if name in sources:
                sources[name][answer.source] = sources[name].get(answer.source, 0) + 1
                lanes[name].append(answer.simulated)
        if (rep + 1) % 25 == 0:
            log(f'  look-ahead repetition {rep + 1}/{opts.reps}')
    out = {name: dict(summary(wall[name]), cpu_median=1e3 * float(np.median(cpu[name])))
           for name in variants}
    for name in sources:
        out[name].update(sources=sources[name], lanes=int(np.median(lanes[name])))
    periodic_lane_s = grid.size * config.simulation.horizon
    risky = out['swing_risky']
    risky_lane_s = lane_seconds(solvers['swing'], states[0], risky['lanes'])
    per_lane_s = out['periodic_batch']['median'] / periodic_lane_s
    per_lane_s_cpu = out['periodic_batch']['cpu_median'] / periodic_lane_s
    floor = risky_lane_s * per_lane_s
    # The same, counting each lane only up to its fall (the periodic grid's outer lanes
    # fall early; the look-ahead's nodes mostly walk the whole horizon).
    periodic_to_fall = simulated_seconds(batch(None)['fall_time'], 0.0,
                                         config.simulation.horizon)
    risky_to_fall = float(np.median([look_ahead_to_fall(solvers['swing'], s,
                                                        SIGMAS['risky']) for s in states[:5]]))
    floor_to_fall = risky_to_fall * out['periodic_batch']['median'] / periodic_to_fall
    one_floor = risky_lane_s * out['periodic_batch_1thread']['cpu_median'] / periodic_lane_s
    out.update({'lane_floor_cpu_1thread_ms': one_floor,
                'floor_ratio_cpu_1thread': out['swing_risky_1thread']['cpu_median'] / one_floor})
    out.update({'periodic_lane_seconds_to_fall': periodic_to_fall,
                'lane_seconds_to_fall': risky_to_fall, 'lane_floor_to_fall_ms': floor_to_fall,
                'floor_ratio_to_fall': risky['median'] / floor_to_fall,
                'floor_ratio_to_fall_cpu': risky['cpu_median'] / (
                    risky_to_fall * out['periodic_batch']['cpu_median'] / periodic_to_fall)})
    out.update({'threads': threads, 'reps': opts.reps, 'heights': list(HEIGHTS),
                'sigmas': dict(SIGMAS), 'mu': MU, 'periodic_lanes': int(grid.size),
                'periodic_lane_seconds': periodic_lane_s, 'lane_seconds': risky_lane_s,
                'ms_per_lane_second': per_lane_s, 'cpu_ms_per_lane_second': per_lane_s_cpu,
                'lane_floor_ms': floor, 'lane_floor_cpu_ms': risky_lane_s * per_lane_s_cpu,
                'floor_ratio': risky['median'] / floor,
                'floor_ratio_cpu': risky['cpu_median'] / (risky_lane_s * per_lane_s_cpu)})
    out['node'] = bench_look_ahead_node(config, opts, solvers['swing'])
    out['headline'] = headline(out)
    return out


def headline(r) -> dict:
    """Return the item's headline figures (``--json``): the risky answer with swing heights."""
    node = r.get('node', {}).get('variants', {}).get('risky', {})
    every = {}
    for name in ('plain_calm', 'plain_risky', 'swing_calm', 'swing_risky'):
        every.update({f'look_ahead_{name}_p50_ms': r[name]['median'],
                      f'look_ahead_{name}_p99_ms': r[name]['p99'],
                      f'look_ahead_{name}_cpu_ms': r[name]['cpu_median']})
    calm = r.get('node', {}).get('variants', {}).get('calm', {})
    every.update({'node_calm_e2e_p99_ms': calm.get('latency', {}).get('p99'),
                  'node_calm_cpu_per_estimate_ms': calm.get('node_cpu_per_estimate_ms')})
    return {**every, 'look_ahead_swing_p50_ms': r['swing_risky']['median'],
            'look_ahead_swing_p99_ms': r['swing_risky']['p99'],
            'look_ahead_swing_cpu_ms': r['swing_risky']['cpu_median'],
            'lane_floor_ms': r['lane_floor_ms'], 'floor_ratio': r['floor_ratio'],
            'lane_floor_cpu_ms': r['lane_floor_cpu_ms'], 'floor_ratio_cpu': r['floor_ratio_cpu'],
            'lane_floor_cpu_1thread_ms': r['lane_floor_cpu_1thread_ms'],
            'floor_ratio_cpu_1thread': r['floor_ratio_cpu_1thread'],
            'lane_floor_to_fall_ms': r['lane_floor_to_fall_ms'],
            'floor_ratio_to_fall': r['floor_ratio_to_fall'],
            'node_e2e_p50_ms': node.get('latency', {}).get('median'),
            'node_e2e_p99_ms': node.get('latency', {}).get('p99'),
            'node_cpu_per_estimate_ms': node.get('node_cpu_per_estimate_ms')}


def bench_look_ahead_node(config, opts, solver) -> dict:
    """Estimate published -> corrected_surface received, a robot state before each."""
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ground_height_corrector.bench.node_e2e import Blocked, merge_blocks, NodeBench
    from ground_height_corrector.ros.inputs import state_fields
    blocks = 2 if opts.quick else NODE_BLOCKS
    per_block = max(1, opts.estimates // blocks)
    states = robot_states(solver.state_predictor(), blocks * (per_block + opts.node_warmup), 1)
    overrides = {'solver.swing_heights': list(HEIGHTS), 'node.prediction': 'auto',
                 'solver.num_threads': THREADS}
    runs = {kind: [] for kind in SIGMAS}
    with NodeBench(config, opts) as bench:
        publisher = bench.probe.create_publisher(
            Float64MultiArray, config.node.robot_state_topic, QoSProfile(depth=10))

        def publish_state(i, node):
            """Publish the i-th state, stamped now on the node's clock; wait until it is in."""
            end = time.monotonic() + 5.0
            while publisher.get_subscription_count() < 1 and time.monotonic() < end:
                time.sleep(0.01)
            before = node.diagnostic_values()['robot_states']
            msg = Float64MultiArray()
            pairs = state_fields(states[i % len(states)],
                                 1e-9 * node.get_clock().now().nanoseconds)
            msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k, _ in pairs]
            msg.data = [v for _, v in pairs]
            publisher.publish(msg)
            end = time.monotonic() + 2.0
            while node.diagnostic_values()['robot_states'] <= before and time.monotonic() < end:
                time.sleep(0.0005)

        for block in range(blocks):
            for kind in list(SIGMAS)[::1 if block % 2 == 0 else -1]:
                log(f'  look-ahead node: block {block + 1}/{blocks}, {kind}')
                runs[kind].append(bench.run('single', 'cached', None, overrides,
                                            Blocked(opts, per_block), sigma=SIGMAS[kind],
                                            before_estimate=publish_state))
        bench.probe.destroy_publisher(publisher)
    variants = {kind: merge_blocks(parts) for kind, parts in runs.items()}
    for v in variants.values():
        v.pop('z_exp', None)
    return {'blocks': blocks, 'estimates': blocks * per_block, 'sigmas': dict(SIGMAS),
            'heights': list(HEIGHTS), 'variants': variants}


def targets(r) -> list:
    """(target, measured, met) rows of item 9."""
    rows = [('Look-ahead with swing heights, risky state: p50 <= 1.5x its lane floor',
             f"{r['swing_risky']['median']:.2f} ms = {r['floor_ratio']:.2f}x the floor "
             f"{r['lane_floor_ms']:.2f} ms (CPU {r['swing_risky']['cpu_median']:.2f} ms)",
             r['floor_ratio'] <= GOAL_FLOOR_RATIO)]
    risky = r.get('node', {}).get('variants', {}).get('risky')
    if risky:
        rows.append(('Through the node with swing heights on, risky states: e2e p99 <= 10 ms '
                     'and CPU per estimate <= 10 ms',
                     f"p99 {risky['latency']['p99']:.2f} ms, CPU "
                     f"{risky['node_cpu_per_estimate_ms']:.2f} ms per estimate",
                     risky['latency']['p99'] <= GOAL_NODE_P99_MS
                     and risky['node_cpu_per_estimate_ms'] <= GOAL_NODE_CPU_MS))
    return rows


def markdown(r) -> list:
    """Render the report section of item 9."""
    out = ['## 9. The look-ahead against its lane floor', '',
           f"{r['threads']} threads, {r['reps']} repetitions, every variant interleaved; μ = "
           f"{r['mu']} m, calm σ = {r['sigmas']['calm']} m, risky σ = {r['sigmas']['risky']} m; "
           f"swing heights {r['heights']} m. CPU: the process's (worker and helper).", '',
           '| variant | p50 [ms] | p99 [ms] | CPU p50 [ms] | lanes | answers |',
           '|---|---|---|---|---|---|']
    for name in ('periodic_batch', 'plain_calm', 'plain_risky', 'swing_calm', 'swing_risky',
                 'periodic_batch_1thread', 'swing_risky_1thread'):
        v = r[name]
        lanes = v.get('lanes', r['periodic_lanes'])
        out.append(f"| {name} | {v['median']:.2f} | {v['p99']:.2f} | {v['cpu_median']:.2f} | "
                   f"{lanes} | {v.get('sources', '')} |")
    out += ['', f"The periodic batch: {r['periodic_lanes']} lanes x "
            f"{r['periodic_lane_seconds'] / r['periodic_lanes']:.1f} s = "
            f"{r['periodic_lane_seconds']:.0f} lane-s, {1e3 * r['ms_per_lane_second']:.2f} µs "
            f"per lane-s (CPU {1e3 * r['cpu_ms_per_lane_second']:.2f} µs). The risky look-ahead "
            f"with swing heights simulates {r['lane_seconds']:.0f} lane-s: lane floor "
            f"{r['lane_floor_ms']:.2f} ms (CPU {r['lane_floor_cpu_ms']:.2f} ms); its p50 is "
            f"{r['floor_ratio']:.2f}x the floor (CPU {r['floor_ratio_cpu']:.2f}x).",
            '', f"On one thread (the work alone): floor {r['lane_floor_cpu_1thread_ms']:.2f} ms "
            f"of CPU, the risky answer with swing heights "
            f"{r['swing_risky_1thread']['cpu_median']:.2f} ms = "
            f"{r['floor_ratio_cpu_1thread']:.2f}x.",
            '', f"Counting each lane only up to its fall: the periodic batch simulates "
            f"{r['periodic_lane_seconds_to_fall']:.0f} lane-s, the look-ahead "
            f"{r['lane_seconds_to_fall']:.0f} lane-s; floor {r['lane_floor_to_fall_ms']:.2f} ms, "
            f"ratio {r['floor_ratio_to_fall']:.2f}x (CPU {r['floor_ratio_to_fall_cpu']:.2f}x).",
            '']
    node = r.get('node')
    if node:
        out += [f"Through the node, swing heights on, node.prediction auto, a robot state "
                f"before every estimate, {node['estimates']} estimates per variant in "
                f"{node['blocks']} alternating blocks:", '',
                '| estimates | e2e p50 [ms] | e2e p99 [ms] | CPU per estimate [ms] | answers |',
                '|---|---|---|---|---|']
        for name, v in node['variants'].items():
            answers = {k: n for k, n in v['counters'].items() if k.startswith('answers.')}
            out.append(f"| {name} (σ = {node['sigmas'][name]} m) | "
                       f"{v['latency']['median']:.2f} | {v['latency']['p99']:.2f} | "
                       f"{v['node_cpu_per_estimate_ms']:.2f} | {answers} |")
        out.append('')
    return out
