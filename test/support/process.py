"""The node as a separate process, and the test side over DDS: what the process tests share.

``NodeProcess`` runs ``python -m ground_height_corrector.node`` (or the installed
executable) with its output collected; ``Client`` is the in-process probe's
endpoints in a Context of its own; ``Observer`` records corrections with receive
times; helper processes (``test/helper_process.py``: load generators, CPU burners)
are started bounded and killed in teardown. Every wait is bounded.
"""

import contextlib
import math
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ground_height_corrector.ros.diagnostics import STATUS_NAME
from ground_height_corrector.runtime.faults import FAULTS_ENV
from support.inprocess import Probe, wait_until
from support.messages import MU, SIGMA, stamp_seq

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
PACKAGE = 'ground_height_corrector'
EXECUTABLE = 'ground_height_corrector_node'
CONFIG = REPO_ROOT / 'config' / 'ground_height_corrector.yaml'
# Start-up takes ~1 s with numba's on-disk cache; after a change to the numerical
# core the first start compiles every kernel (about a minute on 2 cores).
READY_TIMEOUT = 150.0
TIMEOUT = 10.0
SHUTDOWN_LIMIT = 2.0


HELPER_SCRIPT = REPO_ROOT / 'test' / 'helper_process.py'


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
    """Command line that runs ``test/helper_process.py`` as the helper process ``role``."""
    return [sys.executable, str(HELPER_SCRIPT), role, *map(str, args)]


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


class SpinningNode:
    """A test-side rclpy node in a Context of its own, spun by a daemon thread.

    Subclasses create their publishers and subscriptions, then call ``spin()``;
    callbacks record under ``self.cond`` and notify it, ``wait_for`` waits on it.
    """

    def __init__(self, name):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.cond = threading.Condition()

    def spin(self):
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for(self, predicate, timeout=10.0):
        """Wait until ``predicate()`` (called under the lock) is truthy; return it."""
        return wait_until(self.cond, predicate, timeout)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(2.0)


class Observer(SpinningNode):
    """Records the node's corrections (with receive time and seq) and its diagnostics."""

    def __init__(self, name='ghc_stress_observer'):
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


def source_env(**extra):
    """Return this process's environment with the source tree importable."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(REPO_ROOT), env.get('PYTHONPATH')]))
    env.pop(FAULTS_ENV, None)
    env.update(extra)
    return env


class NodeProcess:
    """The node as a child process; stderr collected by a reader thread."""

    def __init__(self, cmd, env, cwd=None):
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     preexec_fn=DIE_WITH_PARENT)
        self.lines = []
        self.cond = threading.Condition()
        self.readers = [threading.Thread(target=self._read, args=(stream,), daemon=True)
                        for stream in (self.proc.stdout, self.proc.stderr)]
        for reader in self.readers:
            reader.start()

    def _read(self, stream):
        for line in stream:
            with self.cond:
                self.lines.append(line.rstrip('\n'))
                self.cond.notify_all()

    @property
    def text(self):
        with self.cond:
            return '\n'.join(self.lines)

    def wait_line(self, needle, timeout):
        """Wait for an output line containing ``needle``; fail if the process exits."""
        end = time.monotonic() + timeout
        with self.cond:
            while True:
                for line in self.lines:
                    if needle in line:
                        return line
                if self.proc.poll() is not None:
                    self.cond.wait(0.2)         # let the readers drain
                    if any(needle in line for line in self.lines):
                        continue
                    raise AssertionError(f'node exited ({self.proc.returncode}) before '
                                         f'{needle!r}:\n{self.text}')
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(f'no {needle!r} within {timeout} s:\n{self.text}')
                self.cond.wait(min(left, 0.2))

    def stop(self, sig=signal.SIGINT, limit=SHUTDOWN_LIMIT):
        """Send ``sig``; return (exit code, seconds until exit)."""
        start = time.monotonic()
        self.proc.send_signal(sig)
        try:
            code = self.proc.wait(limit)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f'no exit within {limit} s of {sig!r}:\n{self.text}')
        elapsed = time.monotonic() - start
        for reader in self.readers:
            reader.join(2.0)
        return code, elapsed

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


@contextlib.contextmanager
def running(cmd, env, cwd=None):
    node = NodeProcess(cmd, env, cwd)
    try:
        yield node
    finally:
        node.kill()


class Client(SpinningNode, Probe):
    """The test side over DDS: the in-process probe's endpoints, in a Context of its own."""

    def __init__(self):
        SpinningNode.__init__(self, 'ghc_process_probe')
        self.add_endpoints()
        self.parameters = self.node.create_client(GetParameters,
                                                  '/ground_height_corrector/get_parameters')
        self.spin()

    def wait_matched(self, timeout=TIMEOUT):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (self.estimates.get_subscription_count() >= 1
                    and self.walking.get_subscription_count() >= 1
                    and self.output_sub.get_publisher_count() >= 1
                    and self.parameters.service_is_ready()):
                return
            time.sleep(0.02)
        raise AssertionError('the node process was not discovered')

    def send_walking(self, step_length=0.35, step_duration=0.8, swing_height=0.03):
        """Publish walking parameters until the node reports them as its parameters.

        The subscription is best effort and the first samples after discovery can be
        lost, so the message is repeated; the node's get_parameters service (reliable)
        tells when it has been applied.
        """
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1)
                          for label in ('step_length', 'step_duration', 'swing_height')]
        msg.data = [step_length, step_duration, swing_height]
        request = GetParameters.Request(names=['walking.step_length', 'walking.step_duration',
                                               'walking.swing_height'])
        # A request sent before the service is discovered is lost; wait for it first.
        if not self.parameters.wait_for_service(timeout_sec=TIMEOUT):
            raise AssertionError('the node\'s get_parameters service was not discovered')
        end = time.monotonic() + TIMEOUT
        while time.monotonic() < end:
            self.walking.publish(msg)
            future = self.parameters.call_async(request)
            limit = time.monotonic() + 1.0
            while not future.done() and time.monotonic() < limit:
                time.sleep(0.005)
            values = [v.double_value for v in future.result().values] if future.done() else []
            if values == list(msg.data):
                return
            time.sleep(0.05)
        raise AssertionError(f'walking parameters {list(msg.data)} not applied')

    def roundtrip(self, stamp, mu=MU, variance=SIGMA ** 2, timeout=TIMEOUT, resend=1.0):
        """Publish an estimate; return (answer, seconds from the last publish to receipt).

        Best effort may drop the first samples after discovery: without an answer
        the same estimate is published again every ``resend`` seconds.
        """
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = 'map'
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.pose.pose.position.x, msg.pose.pose.position.y = 2.0, -1.0
        msg.pose.pose.position.z = mu
        msg.pose.pose.orientation.w = 1.0
        msg.pose.covariance[14] = variance
        msg.pose.covariance[0] = msg.pose.covariance[7] = 0.0004

        def found():
            for received, out in self.outputs:
                if (out.header.stamp.sec, out.header.stamp.nanosec) == stamp:
                    return received, out

        end = time.monotonic() + timeout
        while True:
            start = time.monotonic()
            self.estimates.publish(msg)
            try:
                received, out = self.wait_for(found, min(resend, end - start))
                return out, received - start
            except AssertionError:
                if time.monotonic() >= end:
                    raise


def module_cmd(*ros_args):
    return [sys.executable, '-m', 'ground_height_corrector.node', '--ros-args', *ros_args]


def assert_clean_exit(node, sig=signal.SIGINT):
    code, elapsed = node.stop(sig)
    assert code == 0, node.text
    assert elapsed < SHUTDOWN_LIMIT
    assert 'Traceback' not in node.text, node.text


BAD_FILES = {
    'invalid_yaml': ('ground_height_corrector:\n  ros__parameters: [\n', 'invalid YAML'),
    'out_of_range': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                     '      step_length: 2.0\n', 'walking.step_length = 2.0 must be <= 1.5'),
    'wrong_type': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                   '      step_length: 1\n', 'expected a floating-point number'),
    'unknown_name': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                     '      step_lenght: 0.3\n', 'unknown parameter'),
    'open_bound': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                   '      swing_height: 0.0\n', 'must be > 0'),
    'inconsistent': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                     '      step_duration: 2.0\n', 'horizon'),
}


def assert_start_fails(cmd, env, expected):
    """Run ``cmd``: it must fail with one FATAL line containing ``expected``, no traceback."""
    result = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, timeout=60)
    text = result.stdout + result.stderr
    assert result.returncode != 0, text
    assert 'Traceback' not in text, text
    fatal = [line for line in text.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and expected in fatal[0], text
