"""The node end to end with a state-aware ``node.prediction``: state + estimate in, answer out.

One process: the node under test in its own executor, a probe node in another, real
DDS on loopback. Before every estimate the probe publishes a robot state (the
periodic gait's at phase 0, pitched by N(0, 0.03) rad, pitch rate N(0, 0.2) rad/s),
so every answer is a state-aware solve (``state``: 161 points; ``state_plan``: the
state carries level plans, plan_offsets x plan_nodes lanes). Reports the end-to-end
latency (estimate published -> corrected_surface received), the node's own
``solve_ms`` and the process CPU time per estimate (node, its lane-pool helper and
the small probe), for ``periodic`` (cached curve), ``state`` and ``state_plan``, side by
side. ``--swing-heights H1,H2,...`` adds periodic and state_plan rows with those
solver.swing_heights (the look-ahead then also chooses the swing height), and a
state_plan row with ``solver.plan_swing: both`` (the look-ahead over offset and swing pairs).

    python doc/state_aware/node_speed.py --estimates 200 [--swing-heights 0.03,0.04,0.05,0.06]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import threading
import time

# ROS 2 isolation before rclpy is imported, as in the bench: loopback discovery only, on
# this project's domain unless the caller chose one.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')
for _name in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_LOCALHOST_ONLY'):
    os.environ.pop(_name, None)

import numpy as np  # noqa: E402 - after the ROS environment above


def run(prediction: str, estimates: int, threads: int, period: float,
        swing_heights=(), plan_swing: bool = False) -> dict:
    """Time ``estimates`` answers of a node with ``node.prediction = prediction``."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ground_height_corrector.node import GroundHeightCorrector
    from ground_height_corrector.ros.inputs import state_fields

    context = rclpy.Context()
    rclpy.init(context=context)
    node = GroundHeightCorrector(context=context, parameter_overrides=[
        Parameter('node.prediction', value=prediction),
        Parameter('solver.num_threads', value=threads),
        Parameter('node.robot_state_max_age', value=1.0),
        *([Parameter('solver.swing_heights', value=list(swing_heights))]
          if swing_heights else []),
        *([Parameter('solver.plan_swing', value='both')] if plan_swing else [])])
    probe = rclpy.create_node('state_speed_probe', context=context)
    states = probe.create_publisher(Float64MultiArray, 'robot_state', 10)
    estimates_pub = probe.create_publisher(PoseWithCovarianceStamped, 'surface_estimate', 10)
    received, cond = {}, threading.Condition()

    def on_output(msg):
        with cond:
            received[msg.header.stamp.sec] = time.perf_counter()
            cond.notify_all()
    probe.create_subscription(PoseWithCovarianceStamped, 'corrected_surface', on_output, 10)
    executors = [SingleThreadedExecutor(context=context) for _ in range(2)]
    executors[0].add_node(node)
    executors[1].add_node(probe)
    spinners = [threading.Thread(target=e.spin, daemon=True) for e in executors]
    for t in spinners:
        t.start()
    # A periodic node has no robot_state subscription (it would not use it).
    wanted = 0 if prediction == 'periodic' else 1
    while estimates_pub.get_subscription_count() < 1 or states.get_subscription_count() < wanted:
        time.sleep(0.01)
    time.sleep(0.5)
    orbit = node.dispatcher.solver.state_predictor(node.config.walking).orbit_state(0.0)
    if prediction == 'state_plan':         # the look-ahead needs the footholds' plans
        orbit = dataclasses.replace(orbit, stance_plan=0.0, other_plan=0.0)
    rng = np.random.default_rng(0)
    latency, cpu = [], []
    warm = 5
    for i in range(estimates + warm):
        state = dataclasses.replace(orbit, phi=orbit.phi + rng.normal(0, 0.03),
                                    phi_rate=orbit.phi_rate + rng.normal(0, 0.2))
        msg = Float64MultiArray()
        pairs = state_fields(state, 1e-9 * node.get_clock().now().nanoseconds)
        msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k, _ in pairs]
        msg.data = [v for _, v in pairs]
        states.publish(msg)
        time.sleep(0.005)                  # the state is in before the estimate
        est = PoseWithCovarianceStamped()
        est.header.frame_id = 'odom'
        est.header.stamp.sec = 10 + i
        est.pose.pose.position.z = 0.1
        est.pose.pose.orientation.w = 1.0
        cov = [0.0] * 36
        cov[0] = cov[7] = 1e-6
        cov[14] = 0.01 ** 2
        est.pose.covariance = cov
        c0, t0 = time.process_time(), time.perf_counter()
        estimates_pub.publish(est)
        with cond:
            if not cond.wait_for(lambda: 10 + i in received, timeout=5.0):
                raise RuntimeError(f'no answer to estimate {i}')
        if i >= warm:
            latency.append(1e3 * (received[10 + i] - t0))
            cpu.append(1e3 * (time.process_time() - c0))
        time.sleep(period)
    values = node.diagnostic_values()
    for e in executors:
        e.shutdown(timeout_sec=2.0)
    node.close()
    node.destroy_node()
    probe.destroy_node()
    rclpy.try_shutdown(context=context)
    label = prediction + (' + swing' if swing_heights else '') + (' pairs' if plan_swing else '')
    return {'prediction': label, 'latency_p50': np.median(latency),
            'latency_p99': np.percentile(latency, 99), 'solve_p50': values['solve_ms_p50'],
            'solve_p99': values['solve_ms_p99'], 'cpu_p50': np.median(cpu),
            'answers': {k: v for k, v in values.items() if k.startswith('answers.')},
            'fallbacks': {k: v for k, v in values.items()
                          if k.startswith('state_fallback.') and v}}


def main(argv=None):
    """Run each prediction (and with swing heights if asked), print one row each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--estimates', type=int, default=200)
    parser.add_argument('--threads', type=int, default=2)
    parser.add_argument('--period', type=float, default=0.02,
                        help='pause between estimates [s]')
    parser.add_argument('--swing-heights', default='', metavar='H1,H2,...',
                        help='also run periodic and state_plan with these swing heights [m]')
    args = parser.parse_args(argv)
    swing = tuple(float(h) for h in args.swing_heights.split(',') if h.strip())
    print(f'{"prediction":18} {"e2e p50":>8} {"e2e p99":>8} {"solve p50":>9} '
          f'{"solve p99":>9} {"CPU/est":>8}  [ms]')
    rows = [(p, (), False) for p in ('periodic', 'state', 'state_plan')]
    if swing:
        rows += [('periodic', swing, False), ('state_plan', swing, False),
                 ('state_plan', swing, True)]
    for prediction, heights, *pairs in rows:
        r = run(prediction, args.estimates, args.threads, args.period, heights, *pairs)
        print(f'{r["prediction"]:18} {r["latency_p50"]:8.2f} {r["latency_p99"]:8.2f} '
              f'{r["solve_p50"]:9.2f} {r["solve_p99"]:9.2f} {r["cpu_p50"]:8.2f}  '
              f'{r["answers"]} {r["fallbacks"]}', flush=True)


if __name__ == '__main__':
    main()
