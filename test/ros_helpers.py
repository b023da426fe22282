"""Helpers of the reliability suite: helper processes, sequence-coded estimates, figures.

The node under test runs as its own process (``test_node_process``) or in-process
(``test_node_inprocess``); this module adds what the load, contention, fault and
hostile-input scenarios need on top of those harnesses:

- sequence-coded estimates: estimate number ``seq`` carries ``seq`` in its header
  stamp and in ``position.x`` and a height μ that depends on ``seq``, so every
  correction can be traced back to the one estimate it answers;
- helper processes, started by running this file as a script (bounded in time and
  count, they stop by themselves; the tests kill them in teardown as well)::

      python test/ros_helpers.py load --rate 1000 --duration 30 --walking-every 10
      python test/ros_helpers.py busy --seconds 20

- an observer of ``corrected_surface`` and ``/diagnostics`` that keeps receive times;
- the figures table that ``make stress`` (and ``make test``) print at the end.
"""

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # conftest sets these too
os.environ.setdefault('ROS_DOMAIN_ID', '58')

import argparse  # noqa: E402
import collections  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import random  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
REPO_ROOT = HERE.parent
SCRIPT = pathlib.Path(__file__).resolve()

# -- sequence-coded estimates ----------------------------------------------------------------
BASE_SEC = 1000                # header stamp of estimate 0; 1000 estimates per second of stamp
SIGMA = 0.01
MU_BASE, MU_STEP, MU_CYCLE = 0.10, 0.05, 7


def seq_stamp(seq):
    """Header stamp (sec, nanosec) of estimate ``seq``: strictly increasing in ``seq``."""
    return BASE_SEC + seq // 1000, (seq % 1000) * 1_000_000


def stamp_seq(stamp):
    """Inverse of :func:`seq_stamp` for a builtin_interfaces/Time."""
    return (stamp.sec - BASE_SEC) * 1000 + stamp.nanosec // 1_000_000


def mu_of(seq):
    """Perceived height of estimate ``seq``: estimates next to each other differ by 5 cm.

    A correction ``z`` belongs to estimate ``seq`` if ``z - mu_of(seq)`` is a possible
    offset (|offset| is a few mm); an answer to another estimate is off by 5 cm or more.
    """
    return MU_BASE + MU_STEP * (seq % MU_CYCLE)


def coded_estimate(seq, sigma=SIGMA):
    """Build estimate number ``seq`` (stamp, x and μ coded by ``seq``)."""
    from test_node_inprocess import estimate
    return estimate(mu_of(seq), sigma ** 2, stamp=seq_stamp(seq), frame='map', x=float(seq),
                    y=-1.0)


def walking_pool(size):
    """Walking-parameter sets the load cycles through: stable gaits near the defaults."""
    return [dict(step_length=round(0.30 + 0.005 * i, 4), step_duration=0.8, swing_height=0.03)
            for i in range(size)]


def walking_schedule(count, pool_size, seed):
    """Pick pool indices for ``count`` walking messages (reproducible from ``seed``)."""
    rng = random.Random(seed)
    return [rng.randrange(pool_size) for _ in range(count)]


# -- helper processes ------------------------------------------------------------------------
def _parent_death_signal():
    """Return a preexec_fn that has the child killed when this process dies (Linux only).

    A test process killed from outside (an interrupted run, a CI timeout) must not
    leave a node or a load generator running on the test DDS domain, where it would
    answer the next run's estimates. Resolved before any fork, so the child only
    makes one system call.
    """
    if not sys.platform.startswith('linux'):
        return None
    import ctypes
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    pr_set_pdeathsig = 1

    def set_signal():
        prctl(pr_set_pdeathsig, signal.SIGKILL)
    return set_signal


# Pass as preexec_fn; the signal comes when the thread that started the child ends,
# so children are started from the test's main thread.
DIE_WITH_PARENT = _parent_death_signal()


def helper_cmd(role, *args):
    """Command line that runs this file as the helper process ``role``."""
    return [sys.executable, str(SCRIPT), role, *map(str, args)]


@contextlib.contextmanager
def helper_processes(cmds, env=None):
    """Start helper processes; kill whatever is still running at exit (by pid)."""
    procs = []
    try:
        for cmd in cmds:
            procs.append(subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          text=True, preexec_fn=DIE_WITH_PARENT))
        yield procs
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        for proc in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.communicate(timeout=5)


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
    """Publish sequence-coded estimates at ``rate`` Hz, walking parameters every n-th one."""
    import rclpy
    from test_node_inprocess import walking
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from std_msgs.msg import Float64MultiArray

    count = min(int(args.rate * args.duration), 200_000)
    pool = walking_pool(args.pool)
    schedule = walking_schedule(count // args.walking_every + 1, args.pool, args.seed)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('ghc_load', context=context)
    estimates = node.create_publisher(PoseWithCovarianceStamped, 'surface_estimate', 10)
    walking_pub = node.create_publisher(Float64MultiArray, 'walking_parameters', 10)
    summary = {'requested': count, 'sent': 0, 'walking_sent': 0}
    try:
        end = time.monotonic() + args.match_timeout
        while (estimates.get_subscription_count() < 1
               or walking_pub.get_subscription_count() < 1):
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
        elapsed = time.monotonic() - t0
        summary.update(elapsed_s=elapsed, rate_hz=count / elapsed if elapsed > 0 else 0.0,
                       max_lag_ms=1e3 * max(lags, default=0.0))
        time.sleep(args.linger)                  # keep the writers until the last samples left
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    print(json.dumps(summary), flush=True)
    return 0


def main(argv=None):
    """Entry point of the helper processes (see the module docstring)."""
    sys.path.insert(0, str(HERE))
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
    load.set_defaults(func=_load)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    return args.func(args)


# -- test-side nodes ---------------------------------------------------------------------------
def wait_until(cond, predicate, timeout):
    """Wait on ``cond`` until ``predicate()`` (called under it) is truthy; return that value."""
    end = time.monotonic() + timeout
    with cond:
        while True:
            value = predicate()
            if value:
                return value
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f'timed out after {timeout} s')
            cond.wait(left)


class SpinningNode:
    """A test-side rclpy node in a Context of its own, spun by a daemon thread.

    Subclasses create their publishers and subscriptions, then call ``spin()``;
    callbacks record under ``self.cond`` and notify it, ``wait_for`` waits on it.
    rclpy is imported here, not at module level: the helper roles of this file
    (busy processes) run without it.
    """

    def __init__(self, name):
        import rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.cond = threading.Condition()

    def spin(self):
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for(self, predicate, timeout=10.0):
        """Wait until ``predicate()`` (called under the lock) is truthy; return it."""
        return wait_until(self.cond, predicate, timeout)

    def close(self):
        import rclpy
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(2.0)


class Observer(SpinningNode):
    """Records the node's corrections (with receive time and seq) and its diagnostics."""

    def __init__(self, name='ghc_stress_observer'):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from ground_height_corrector.ros.diagnostics import STATUS_NAME

        super().__init__(name)
        self._status_name = STATUS_NAME
        self.outputs = []            # (receive time, seq, x, z, msg)
        self.diagnostics = []        # (receive time, level, message, values)
        self.output_sub = self.node.create_subscription(
            PoseWithCovarianceStamped, 'corrected_surface', self._on_output,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag,
            QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.spin()

    def _on_output(self, msg):
        now = time.monotonic()
        with self.cond:
            self.outputs.append((now, stamp_seq(msg.header.stamp), msg.pose.pose.position.x,
                                 msg.pose.pose.position.z, msg))
            self.cond.notify_all()

    def _on_diag(self, msg):
        now = time.monotonic()
        with self.cond:
            for status in msg.status:
                if status.name == self._status_name:
                    self.diagnostics.append((now, status.level, status.message,
                                             {kv.key: kv.value for kv in status.values}))
            self.cond.notify_all()

    def wait_matched(self, timeout=30.0):
        end = time.monotonic() + timeout
        while self.output_sub.get_publisher_count() < 1:
            if time.monotonic() > end:
                raise AssertionError('the node was not discovered')
            time.sleep(0.02)

    def latest_values(self):
        """Key-values of the newest diagnostics status (empty before the first)."""
        with self.cond:
            return dict(self.diagnostics[-1][3]) if self.diagnostics else {}


@contextlib.contextmanager
def observer():
    obs = Observer()
    try:
        yield obs
    finally:
        obs.close()


# -- checks ----------------------------------------------------------------------------------
def latest_wins_violations(outputs):
    """List the outputs out of order: (newest seq so far, seq) where seq did not increase."""
    bad = []
    last = None
    for _, seq, *_ in outputs:
        if last is not None and seq <= last:
            bad.append((last, seq))
        last = seq if last is None else max(last, seq)
    return bad


def percentile(values, q):
    """q-th percentile of ``values`` (nan if empty), nearest rank."""
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100 * len(ordered)) - 1))]


def gaps(times):
    """Largest gap between consecutive times (0 for fewer than two)."""
    return max((b - a for a, b in zip(times, times[1:])), default=0.0)


class RssSampler:
    """Samples the resident set size of a process (psutil) in a thread until stopped."""

    def __init__(self, pid, period=0.25):
        import psutil
        self._proc = psutil.Process(pid)
        self._period = period
        self.samples = []            # (monotonic time, rss bytes)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil
        while not self._stop.is_set():
            try:
                self.samples.append((time.monotonic(), self._proc.memory_info().rss))
            except psutil.Error:
                return
            self._stop.wait(self._period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)

    def between(self, t0, t1):
        return [rss for t, rss in self.samples if t0 <= t <= t1]


# -- numba's on-disk cache -------------------------------------------------------------------
GARBAGE = b'not a numba cache file\n' * 8


def seed_numba_cache(cache_dir, corrupt=(), garbage=GARBAGE):
    """Fill a NUMBA_CACHE_DIR with copies of the source tree's cache; corrupt some files.

    numba keeps the cache of a module ``<dir>/<mod>.py`` in ``<dir>/__pycache__``, or,
    with NUMBA_CACHE_DIR set, in ``$NUMBA_CACHE_DIR/<dirname>_<sha1 of dir>``; the files
    are the same, so copies of a warm in-tree cache make a warm NUMBA_CACHE_DIR. Files
    whose name starts with one of ``corrupt`` (e.g. ``'optimize.'``) get ``garbage``
    as content. Returns (files copied, files corrupted).
    """
    from numba.core.caching import _CacheLocator
    package = REPO_ROOT / 'ground_height_corrector'
    copied, corrupted = 0, []
    for source_dir in sorted({p.parent for p in package.rglob('*.py')}):
        cache = source_dir / '__pycache__'
        files = sorted(cache.glob('*.nb[ic]')) if cache.is_dir() else []
        if not files:
            continue
        sub = _CacheLocator.get_suitable_cache_subpath(str(source_dir / 'x.py'))
        target = pathlib.Path(cache_dir) / sub
        target.mkdir(parents=True, exist_ok=True)
        for path in files:
            if path.name.startswith(tuple(corrupt)):
                (target / path.name).write_bytes(garbage)
                corrupted.append(path.name)
            else:
                (target / path.name).write_bytes(path.read_bytes())
            copied += 1
    return copied, corrupted


# -- figures ---------------------------------------------------------------------------------
class Figures:
    """Numbers the scenarios measured, printed as a table at the end of the run."""

    def __init__(self):
        self.rows = collections.OrderedDict()     # scenario -> (held, figures text)
        self.lock = threading.Lock()

    def record(self, scenario, held, **numbers):
        """Record one scenario's result and figures (a later record replaces it)."""
        text = ', '.join(f'{k.replace("_", " ")} {_fmt(v)}' for k, v in numbers.items())
        with self.lock:
            self.rows[scenario] = (held, text, numbers)

    def markdown(self):
        lines = ['| scenario | result | figures |', '|---|---|---|']
        with self.lock:
            for scenario, (held, text, _) in self.rows.items():
                lines.append(f'| {scenario} | {"held" if held else "FAILED"} | {text} |')
        return '\n'.join(lines) + '\n'

    def as_json(self):
        with self.lock:
            return {k: {'held': held, **numbers} for k, (held, _, numbers) in self.rows.items()}


def _fmt(value):
    if isinstance(value, float):
        return f'{value:.3g}' if abs(value) < 1e4 else f'{value:.0f}'
    return str(value)


FIGURES = Figures()
REPORT_ENV = 'GHC_STRESS_REPORT'


class FiguresPlugin:
    """Pytest plugin: print the figures table in the terminal summary (and save it)."""

    def pytest_terminal_summary(self, terminalreporter):
        if not FIGURES.rows:
            return
        terminalreporter.section('reliability figures')
        for line in FIGURES.markdown().splitlines():
            terminalreporter.write_line(line)
        path = os.environ.get(REPORT_ENV)
        if path:
            write_report(pathlib.Path(path), terminalreporter.config)
            terminalreporter.write_line(f'(saved to {path})')


def _revision():
    """Short commit of the source tree, marked if files differ from it (or '?')."""
    def git(*args):
        return subprocess.run(['git', *args], cwd=REPO_ROOT, capture_output=True, text=True,
                              timeout=30).stdout.strip()
    try:
        commit = git('rev-parse', '--short', 'HEAD')
        dirty = git('status', '--porcelain', '--untracked-files=no', '--',
                    'ground_height_corrector')
    except (OSError, subprocess.SubprocessError):
        return '?'
    return f'{commit} (package sources modified in the working tree)' if dirty else commit


def write_report(path, config):
    """Write the table, the command that produced it and the raw numbers to ``path``."""
    args = ' '.join(config.invocation_params.args)
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg()) if hasattr(os, 'getloadavg') else '?'
    text = ['# Reliability figures', '',
            'Measured by the reliability suite (`test/test_reliability.py`,',
            '`test/test_reliability_inputs.py`) with', '',
            '```', f'{REPORT_ENV}={path} make stress', '```', '',
            f'(`make stress` runs `python -m pytest {args}`; `{REPORT_ENV}` names this file;',
            f'ROS_DOMAIN_ID {os.environ.get("ROS_DOMAIN_ID")}, discovery '
            f'{os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")})',
            f'on {os.cpu_count()} cores shared with other processes (load average at the end '
            f'{load}), {time.strftime("%Y-%m-%d")}, code revision {_revision()}. `make test` '
            'runs the short profile of each scenario.', '',
            FIGURES.markdown(), '',
            '<details><summary>raw numbers (JSON)</summary>', '', '```json',
            json.dumps(FIGURES.as_json(), indent=1, sort_keys=True), '```', '</details>', '']
    path.write_text('\n'.join(text))


def register_figures(config):
    """Register :class:`FiguresPlugin` once per pytest run."""
    if not config.pluginmanager.has_plugin('ghc-reliability-figures'):
        config.pluginmanager.register(FiguresPlugin(), 'ghc-reliability-figures')


if __name__ == '__main__':
    sys.exit(main())
