"""Item 4: the ROS node end to end over loopback DDS, both executors."""

import math
import os
import threading
import time


from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.bench.common import SIGMA, log, summary, walking_set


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
