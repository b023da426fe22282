"""Helper processes of the reliability suite, started by the tests (bounded in time and count).

    python test/helper_process.py load --rate 1000 --duration 30 --walking-every 10
    python test/helper_process.py busy --seconds 20

They stop by themselves; the tests kill them in teardown as well
(``support.process.helper_processes``).
"""

import argparse
import contextlib
import json
import os
import pathlib
import signal
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent


def _busy(args):
    """Burn one core (``--cpu``: that one) until the time is up (bounded: at most 120 s)."""
    if args.cpu is not None and hasattr(os, 'sched_setaffinity'):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {args.cpu % (os.cpu_count() or 1)})
    end = time.monotonic() + min(args.seconds, 120.0)
    n = 0
    while time.monotonic() < end:
        n += 1
    print(json.dumps({'loops': n}))
    return 0


def _load(args):
    """Publish sequence-coded estimates at ``rate`` Hz, walking parameters every n-th one.

    With ``--touchdowns``, after each estimate a touchdown for the one before it, every
    ``TOUCHDOWN_BAD``-th of them unusable in turn (non-finite, for no estimate, a duplicate).
    """
    import rclpy
    from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
    from std_msgs.msg import Float64MultiArray
    from support.messages import (coded_estimate, mu_of, seq_stamp, touchdown, walking,
                                  walking_pool, walking_schedule)

    count = min(int(args.rate * args.duration), 200_000)
    pool = walking_pool(args.pool)
    schedule = walking_schedule(count // args.walking_every + 1, args.pool, args.seed)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('ghc_load', context=context)
    estimates = node.create_publisher(PoseWithCovarianceStamped, 'surface_estimate', 10)
    walking_pub = node.create_publisher(Float64MultiArray, 'walking_parameters', 10)
    touchdowns = node.create_publisher(PointStamped, 'touchdown', 10)
    summary = {'requested': count, 'sent': 0, 'walking_sent': 0, 'touchdowns_sent': 0}
    try:
        end = time.monotonic() + args.match_timeout
        while (estimates.get_subscription_count() < 1
               or walking_pub.get_subscription_count() < 1
               or (args.touchdowns and touchdowns.get_subscription_count() < 1)):
            if time.monotonic() > end:
                summary['error'] = 'node not discovered'
                print(json.dumps(summary), flush=True)
                return 2
            time.sleep(0.02)
        time.sleep(args.settle)                 # let the node's side match us too
        messages = [coded_estimate(seq) for seq in range(min(count, 1000))]
        period = 1.0 / args.rate
        lags = []
        t0 = time.monotonic()
        for seq in range(count):
            if seq % args.walking_every == 0:
                walking_pub.publish(walking(**pool[schedule[seq // args.walking_every]]))
                summary['walking_sent'] += 1
            msg = messages[seq] if seq < len(messages) else coded_estimate(seq)
            due = t0 + seq * period
            now = time.monotonic()
            if due > now:
                time.sleep(due - now)
            else:
                lags.append(now - due)
            estimates.publish(msg)
            summary['sent'] += 1
            if args.touchdowns and seq > 0:
                touchdowns.publish(_load_touchdown(seq - 1, mu_of, seq_stamp, touchdown))
                summary['touchdowns_sent'] += 1
        elapsed = time.monotonic() - t0
        summary.update(elapsed_s=elapsed, rate_hz=count / elapsed if elapsed > 0 else 0.0,
                       max_lag_ms=1e3 * max(lags, default=0.0))
        time.sleep(args.linger)                  # keep the writers until the last samples left
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    print(json.dumps(summary), flush=True)
    return 0


TOUCHDOWN_BAD = 25


def _load_touchdown(seq, mu_of, seq_stamp, touchdown):
    """Touchdown of estimate ``seq``: a few mm from its μ, or one of the unusable kinds."""
    z = mu_of(seq) + 0.002 * ((seq * 7919) % 11 - 5) / 5.0
    kind = (seq // TOUCHDOWN_BAD) % 3 if seq % TOUCHDOWN_BAD == 0 else None
    if kind == 0:
        z = float('nan')
    stamp = seq_stamp(seq)
    if kind == 1:
        stamp = (stamp[0] + 100_000, stamp[1])            # no estimate has this stamp
    if kind == 2:
        stamp = seq_stamp(seq - 1)                        # its predecessor's, again
    return touchdown(z, stamp=stamp, frame='map')


def main(argv=None):
    """Entry point of the helper processes (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='role', required=True)
    busy = sub.add_parser('busy', help='burn one core for a bounded time')
    busy.add_argument('--seconds', type=float, default=10.0)
    busy.add_argument('--cpu', type=int, default=None)
    busy.set_defaults(func=_busy)
    load = sub.add_parser('load', help='publish sequence-coded estimates at a rate')
    load.add_argument('--rate', type=float, default=1000.0)
    load.add_argument('--duration', type=float, default=3.0)
    load.add_argument('--walking-every', type=int, default=10)
    load.add_argument('--pool', type=int, default=20)
    load.add_argument('--seed', type=int, default=6)
    load.add_argument('--match-timeout', type=float, default=30.0)
    load.add_argument('--settle', type=float, default=1.0)
    load.add_argument('--linger', type=float, default=1.0)
    load.add_argument('--touchdowns', action='store_true',
                      help='a touchdown after every estimate (for the one before it)')
    load.set_defaults(func=_load)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    return args.func(args)


if __name__ == '__main__':
    sys.path.insert(0, str(HERE))
    sys.exit(main())
