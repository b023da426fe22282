"""Items 4 and 7: the ROS node end to end over loopback DDS.

Item 4: both executors, unchanged walking parameters (cache) and walking parameters
changed before every estimate (a never-repeating step-length sequence). Item 7: the
robot's common case, walking parameters a small random step away from the previous
ones before every estimate, inside a K table, the node with and without
``solver.table_file``, in alternating blocks of estimates (each block a fresh node,
the same gaits for both), so that both see the same machine load.
"""

import math
import os
import tempfile
import threading
import time

import numpy as np

from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.bench.common import SIGMA, log, summary, walking_set

# Item 7, --quick: a small table around the default gait (12 gaits, a few seconds to build).
QUICK_TABLE_AXES = {'step_length': (0.30, 0.40, 3), 'step_duration': (0.75, 0.85, 2),
                    'swing_height': (0.028, 0.032, 2)}
VARYING_BLOCKS = 4           # alternating blocks per variant (quick: 2)
Z_ERROR_GOAL = 2e-4          # [m] a table answer's z_exp within this of the exact solve's


def bench_node(config, opts) -> dict:
    """Item 4: estimate published -> corrected_surface received, over loopback DDS."""
    combos = []
    with NodeBench(config, opts) as bench:
        walk_base = 100000
        for kind in opts.executors:
            for mode in ('cached', 'changing'):
                log(f'  node: {kind}-threaded executor, {mode} walking parameters')
                gaits = None if mode == 'cached' else [
                    walking_set(walk_base + i, config.walking)
                    for i in range(opts.estimates + opts.node_warmup)]
                combos.append(bench.run(kind, mode, gaits))
                walk_base += 10000
    return {'combos': combos, 'period_ms': 1e3 * config.walking.step_duration,
            'estimates': opts.estimates, 'gap_ms': 1e3 * opts.node_gap}


def varying_table(config, opts, directory):
    """Load ``--table FILE`` or build the K table of item 7 (default grid; quick: small)."""
    from ground_height_corrector import table as ktable
    if getattr(opts, 'table', None):
        return ktable.load(opts.table, config), opts.table
    axes = None
    if opts.quick:
        axes = {name: np.linspace(*QUICK_TABLE_AXES[name]) for name in ktable.AXES}
    table = ktable.build(config, axes)
    path = os.path.join(directory, 'k_table.npz')
    table.save(path)
    return table, path


def bench_varying(config, opts) -> dict:
    """Item 7: walking parameters varying a little every estimate, with and without a table."""
    from ground_height_corrector.bench.new_gait import random_walk
    from ground_height_corrector.bench.rclpy_floor import RclpyFloorNode
    blocks = 2 if opts.quick else VARYING_BLOCKS
    per_block = max(1, opts.estimates // blocks)
    with tempfile.TemporaryDirectory(prefix='ghc-bench-table-') as directory:
        log('  building the K table' if not getattr(opts, 'table', None) else
            '  loading the K table')
        start = time.perf_counter()
        table, path = varying_table(config, opts, directory)
        build_s = time.perf_counter() - start
        gaits = random_walk(table, blocks * (per_block + opts.node_warmup), seed=11)
        # 'floor': the same contract in rclpy alone (bench/rclpy_floor.py), so that the
        # node's CPU per estimate can be read against what rclpy costs without it.
        variants = {'exact': {}, 'table': {'solver.table_file': path}, 'floor': {}}
        with NodeBench(config, opts) as bench:
            merged = run_alternating(bench, variants, blocks, per_block, opts, 'varying',
                                     gaits, node_classes={'floor': RclpyFloorNode})
    # Both variants answered the same estimates (gaits and μ) in the same order.
    error = np.abs(np.asarray(merged['table']['z_exp']) - np.asarray(merged['exact']['z_exp']))
    error = error[np.isfinite(error)]
    z_error = {'n': int(error.size)}
    if error.size:
        z_error.update(max=float(error.max()), p95=float(np.percentile(error, 95)),
                       median=float(np.median(error)),
                       within=float(np.mean(error <= Z_ERROR_GOAL)))
    return {'z_error': z_error,
            'table': {'gaits': table.gaits, 'nodes': [int(a.size) for a in table.axes],
                      'range': [[float(a[0]), float(a[-1])] for a in table.axes],
                      'build_s': build_s if not getattr(opts, 'table', None) else None},
            'blocks': blocks, 'estimates': blocks * per_block, 'gap_ms': 1e3 * opts.node_gap,
            'period_ms': 1e3 * config.walking.step_duration, 'variants': merged}


def run_alternating(bench, variants: dict, blocks: int, per_block: int, opts, mode: str,
                    gaits=None, label: str = 'node', node_classes=None) -> dict:
    """Each variant (name -> parameter overrides) in ``blocks`` alternating blocks.

    Every block is a fresh node (``NodeBench.run``, single-threaded executor) measuring
    ``per_block`` estimates, the variants' order reversed every other block so that
    both see the same machine load; ``gaits``: the walking parameters, block after
    block (warm-up included), or None for unchanged ones; ``node_classes``: name -> the
    node class of that variant (default: the corrector). Returns name -> merged figures.
    """
    node_classes = node_classes or {}
    runs = {name: [] for name in variants}
    span = per_block + opts.node_warmup
    for block in range(blocks):
        chunk = None if gaits is None else gaits[block * span:(block + 1) * span]
        for name in list(variants)[::1 if block % 2 == 0 else -1]:
            log(f'  {label}: block {block + 1}/{blocks}, {name}')
            runs[name].append(bench.run('single', mode, chunk, variants[name],
                                        Blocked(opts, per_block), node_classes.get(name)))
    return {name: merge_blocks(parts) for name, parts in runs.items()}


def merge_blocks(parts) -> dict:
    """One variant's figures from its blocks (``NodeBench.run`` results)."""
    latencies = [v for part in parts for v in part['latencies_ms']]
    counters = {}
    for part in parts:
        for key, value in part['counters'].items():
            counters[key] = counters.get(key, 0) + value
    measured = sum(part['latency']['n'] for part in parts)
    return {'latency': summary(1e-3 * np.asarray(latencies)),
            'cpu_per_estimate_ms': 1e3 * sum(p['cpu_s'] for p in parts) / max(1, measured),
            'node_cpu_per_estimate_ms':
                1e3 * sum(p['node_cpu_s'] for p in parts) / max(1, measured),
            'lost': sum(p['lost'] for p in parts), 'counters': counters,
            'node_solve_p50': float(np.median([p['node_solve_p50'] for p in parts])),
            'node_latency_p50': float(np.median([p['node_latency_p50'] for p in parts])),
            'latencies_ms': latencies,
            'z_exp': [z for part in parts for z in part['z_exp']]}


class Blocked:
    """``opts`` with another number of measured estimates (one block of ``run_alternating``)."""

    def __init__(self, opts, estimates):
        self._opts = opts
        self.estimates = estimates

    def __getattr__(self, name):
        return getattr(self._opts, name)


class NodeBench:
    """A probe node and, per run, a fresh node under test, on one own rclpy Context."""

    def __init__(self, config, opts):
        self.config = config
        self.opts = opts

    def __enter__(self):
        import rclpy
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64MultiArray
        topics = self.config.node
        # A namespace of its own: other runs of this project on the same machine and domain
        # (tests, demos) use the same relative topic names and must not answer our estimates.
        self.namespace = f'ghc_bench_{os.getpid()}'
        self.context = context = rclpy.Context()
        rclpy.init(args=[], context=context)
        self.probe = rclpy.create_node('ghc_bench_probe', context=context,
                                       namespace=self.namespace)
        self.cond = threading.Condition()
        self.received = {}
        self.heights = {}          # stamp -> the corrected height published for it [m]
        self.est_pub = self.probe.create_publisher(PoseWithCovarianceStamped,
                                                   topics.surface_topic, QoSProfile(depth=10))
        self.walk_pub = self.probe.create_publisher(Float64MultiArray, topics.walking_topic,
                                                    QoSProfile(depth=10))
        self.probe.create_subscription(PoseWithCovarianceStamped, topics.output_topic,
                                       self._on_output, QoSProfile(depth=10))
        self.probe_executor = SingleThreadedExecutor(context=context)
        self.probe_executor.add_node(self.probe)
        self.probe_thread = threading.Thread(target=self.probe_executor.spin, daemon=True)
        self.probe_thread.start()
        self.stamp_counter = 0
        return self

    def __exit__(self, *exc):
        import rclpy
        self.probe_executor.shutdown(timeout_sec=2.0)
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.probe_thread.join(2.0)
        return False

    def _probe_cpu(self) -> float:
        """CPU time [s] of the probe's threads: the calling one and the probe's executor."""
        return sum(time.clock_gettime(time.pthread_getcpuclockid(ident))
                   for ident in (threading.get_ident(), self.probe_thread.ident))

    def _on_output(self, msg):
        now = time.monotonic()
        with self.cond:
            stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            self.received[stamp] = now
            self.heights[stamp] = msg.pose.pose.position.z
            self.cond.notify_all()

    def run(self, kind, mode, gaits=None, overrides=None, opts=None, node_class=None,
            sigma=SIGMA, before_estimate=None) -> dict:
        """Measure one node: ``gaits`` (one per estimate, warm-up included) or unchanged.

        ``node_class``: the node under test (default: the corrector); ``sigma``: the
        estimates' σ [m]; ``before_estimate(i, node)``: called on this thread before
        estimate i is published (a robot state, say; not counted to the node's CPU).
        """
        import rclpy
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension

        from ground_height_corrector import node as node_module
        config, opts = self.config, opts or self.opts
        topics = config.node
        est_pub, walk_pub, probe, context = self.est_pub, self.walk_pub, self.probe, self.context
        node_class = node_class or node_module.GroundHeightCorrector

        def estimate(mu):
            self.stamp_counter += 1
            msg = PoseWithCovarianceStamped()
            msg.header.frame_id = 'odom'
            msg.header.stamp.sec = 1000 + self.stamp_counter
            msg.pose.pose.position.z = float(mu)
            msg.pose.pose.orientation.w = 1.0
            covariance = [0.0] * 36
            covariance[14] = sigma ** 2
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
            with self.cond:
                while stamp not in self.received:
                    left = end - time.monotonic()
                    if left <= 0:
                        return None
                    self.cond.wait(left)
                return self.received[stamp]

        extra = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        node = node_class(context=context, namespace=self.namespace, parameter_overrides=extra)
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
            latencies, lost, to_callback, from_callback, heights = [], 0, [], [], []
            before = node.diagnostic_values()
            cpu, probe_cpu = time.process_time(), self._probe_cpu()
            total = opts.estimates + opts.node_warmup
            for i in range(total):
                if gaits is not None:
                    send_walking(gaits[i])
                if before_estimate is not None:
                    before_estimate(i, node)
                msg = estimate(0.02 * math.sin(0.7 * i))
                stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
                sent = time.monotonic()
                est_pub.publish(msg)
                got = wait_received(stamp, 2.0)
                if i >= opts.node_warmup:
                    heights.append(self.heights.get(stamp, math.nan))
                    if got is None:
                        lost += 1
                    else:
                        latencies.append(got - sent)
                        if stamp in arrivals:
                            to_callback.append(arrivals[stamp] - sent)
                            from_callback.append(got - arrivals[stamp])
                if i == opts.node_warmup - 1:
                    before = node.diagnostic_values()
                    cpu, probe_cpu = time.process_time(), self._probe_cpu()
                time.sleep(opts.node_gap)
            # Every thread of this process: the node, its worker and helper, DDS, the probe;
            # the node's share is all but the probe's own two threads (this one, which
            # publishes and waits, and the probe's executor). DDS threads serve both ends
            # and are counted to the node: an upper bound on its CPU.
            cpu = time.process_time() - cpu
            node_cpu = cpu - (self._probe_cpu() - probe_cpu)
            after = node.diagnostic_values()
        finally:
            executor.shutdown(timeout_sec=2.0)
            node.close()
            node.destroy_node()
            thread.join(2.0)
        counters = {k: after[k] - before.get(k, 0) for k in after
                    if k.startswith(('answers.', 'fallback', 'markers_')) or k in (
                        'estimates', 'published', 'deadline_misses', 'superseded',
                        'worker_faults', 'simulations', 'table_refines')}
        return {'executor': kind, 'mode': mode, 'latency': summary(latencies), 'lost': lost,
                'to_callback': summary(to_callback), 'from_callback': summary(from_callback),
                'counters': {k: v for k, v in counters.items() if v},
                'node_latency_p50': after.get('latency_ms_p50', math.nan),
                'node_latency_p99': after.get('latency_ms_p99', math.nan),
                'node_solve_p50': after.get('solve_ms_p50', math.nan),
                'node_solve_p99': after.get('solve_ms_p99', math.nan),
                'cpu_s': cpu, 'cpu_per_estimate_ms': 1e3 * cpu / max(1, len(latencies)),
                'node_cpu_s': node_cpu,
                'node_cpu_per_estimate_ms': 1e3 * node_cpu / max(1, len(latencies)),
                'latencies_ms': [1e3 * v for v in latencies],
                'z_exp': heights}
