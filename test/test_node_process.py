"""The node as a separate process over real DDS (loopback only), as a user starts it.

``python -m ground_height_corrector.node`` from the source tree, and the
colcon-installed ``lib/ground_height_corrector/ground_height_corrector_node``
found through ``ament_index_python.get_package_prefix`` like ``ros2 run`` does.
The test process talks to it with its own rclpy Context. Every wait is bounded.
"""

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # conftest sets these too
os.environ.setdefault('ROS_DOMAIN_ID', '58')

import contextlib  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseWithCovarianceStamped  # noqa: E402
import pytest  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from ros_helpers import DIE_WITH_PARENT, SpinningNode  # noqa: E402
from test_node_inprocess import Probe  # noqa: E402

pytestmark = [pytest.mark.ros]

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = 'ground_height_corrector'
EXECUTABLE = 'ground_height_corrector_node'
CONFIG = REPO_ROOT / 'config' / 'ground_height_corrector.yaml'
STATUS_NAME = 'ground_height_corrector: solver'
FAULTS_ENV = 'GROUND_HEIGHT_CORRECTOR_TEST_FAULTS'
# Start-up takes ~1 s with numba's on-disk cache; after a change to the numerical
# core the first start compiles every kernel (about a minute on 2 cores).
READY_TIMEOUT = 150.0
TIMEOUT = 10.0
SHUTDOWN_LIMIT = 2.0
MU, SIGMA = 0.10, 0.01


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


def check_contract(client, node):
    """Run the issue's acceptance case: μ = 0.10 m, σ = 0.01 m, s = 0.35 -> z > μ, in time."""
    client.wait_matched()
    client.send_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
    out, latency = client.roundtrip((10, 0))
    assert out.header.frame_id == 'map'
    assert (out.pose.pose.position.x, out.pose.pose.position.y) == (2.0, -1.0)
    assert out.pose.covariance[14] == SIGMA ** 2 and out.pose.covariance[0] == 0.0004
    assert MU < out.pose.pose.position.z < MU + 3 * SIGMA
    assert latency < 0.4, latency                  # within the deadline (0.5 × 0.8 s)
    status = client.wait_for(lambda: next(
        (s for s in reversed(client.statuses)
         if int({kv.key: kv.value for kv in s.values}.get('published', '0')) >= 1), None),
        5.0)
    values = {kv.key: kv.value for kv in status.values}
    assert math.isfinite(float(values['solve_ms_last']))
    assert values['deadline_misses'] == '0' and values['fallbacks'] == '0'
    assert status.level == DiagnosticStatus.OK
    return out


def assert_clean_exit(node, sig=signal.SIGINT):
    code, elapsed = node.stop(sig)
    assert code == 0, node.text
    assert elapsed < SHUTDOWN_LIMIT
    assert 'Traceback' not in node.text, node.text


# -- python -m, from the source tree -------------------------------------------------------
def test_module_contract_diagnostics_and_sigint(client):
    with running(module_cmd('--params-file', str(CONFIG)), source_env()) as node:
        ready = node.wait_line('ready', READY_TIMEOUT)
        assert 'warmed up in' in ready
        check_contract(client, node)
        assert_clean_exit(node, signal.SIGINT)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_clean_shutdown_while_the_worker_is_busy(client, sig):
    env = source_env(**{FAULTS_ENV: 'delay=5.0'})       # every full solve "takes" 5 s
    with running(module_cmd(), env) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(step_length=0.3)          # not cached: goes to the worker
        out, latency = client.roundtrip((1, 0))       # the deadline fallback, in time
        assert out.pose.pose.position.z == MU and latency < 0.4 + 0.3
        assert_clean_exit(node, sig)


def test_worker_fault_hook_over_dds(client):
    env = source_env(**{FAULTS_ENV: 'fault=1'})
    with running(module_cmd(), env) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(step_length=0.3)
        out, _ = client.roundtrip((1, 0))
        assert out.pose.pose.position.z == MU                 # the fallback
        node.wait_line('solver worker failed', TIMEOUT)
        client.send_walking(step_length=0.35)                 # cached: no worker needed
        out, _ = client.roundtrip((2, 0))
        assert out.pose.pose.position.z > MU
        assert node.proc.poll() is None
        assert_clean_exit(node)


def test_bad_inputs_do_not_crash_the_process(client):
    with running(module_cmd(), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(step_length=0.35)            # both input topics are matched now
        client.roundtrip((1, 0))
        client.walking.publish(Float64MultiArray(data=[1.0, 2.0]))     # no labels at all
        for stamp, mu, var in [((2, 0), math.nan, 1e-4), ((3, 0), MU, math.inf),
                               ((4, 0), MU, -1.0), ((5, 0), MU, 10.0)]:
            with pytest.raises(AssertionError):
                client.roundtrip(stamp, mu=mu, variance=var, timeout=0.3, resend=0.3)
        out, _ = client.roundtrip((6, 0))
        assert out.pose.pose.position.z > MU
        for needle in ('0 labels (layout.dim) but 2 values', '(position.z) is nan',
                       '(covariance[14]) is inf', 'is negative', 'exceeds node.max_variance'):
            node.wait_line(needle, 2.0)
        assert_clean_exit(node)


# -- start-up errors -----------------------------------------------------------------------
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


def _assert_start_fails(cmd, env, expected):
    result = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, timeout=60)
    text = result.stdout + result.stderr
    assert result.returncode != 0, text
    assert 'Traceback' not in text, text
    fatal = [line for line in text.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and expected in fatal[0], text


def test_missing_params_file_fails_with_one_line(tmp_path):
    missing = tmp_path / 'nope.yaml'
    _assert_start_fails(module_cmd('--params-file', str(missing)), source_env(), str(missing))


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_invalid_params_file_fails_with_one_line(tmp_path, case):
    text, expected = BAD_FILES[case]
    path = tmp_path / f'{case}.yaml'
    path.write_text(text)
    _assert_start_fails(module_cmd('--params-file', str(path)), source_env(), expected)


# -- the colcon-installed executable, found like `ros2 run` finds it ---------------------------
def seed_numba_cache(site_packages):
    """Give the installed copy the source tree's numba cache; return the files copied.

    numba keys its on-disk cache by the source file's path and (mtime, size). The
    installed copy has another path and an mtime truncated to whole seconds, so its
    first start compiles every kernel (about a minute on two cores; a user pays this
    once, the cache is then written next to the installed modules). To stay within
    its time budget, this test copies the cache files and aligns the mtimes of the
    installed modules that are byte-identical to the sources.
    """
    source_pkg = REPO_ROOT / PACKAGE
    installed_pkg = pathlib.Path(site_packages) / PACKAGE
    copied = 0
    for source in source_pkg.rglob('*.py'):
        target = installed_pkg / source.relative_to(source_pkg)
        if not target.is_file() or target.read_bytes() != source.read_bytes():
            continue
        stat = source.stat()
        os.utime(target, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        cache_dir = source.parent / '__pycache__'
        for cache in cache_dir.glob(f'{source.stem}.*.nb[ic]'):
            (target.parent / '__pycache__').mkdir(exist_ok=True)
            shutil.copy2(cache, target.parent / '__pycache__' / cache.name)
            copied += 1
    return copied


def sourced_env(prefix):
    """Return the environment of a sourced workspace, as far as this package is concerned.

    The package's hooks (share/<package>/hook/*.dsv) prepend its prefix to
    AMENT_PREFIX_PATH and its site-packages to PYTHONPATH; built here directly so the
    test needs no shell integration of colcon.
    """
    env = dict(os.environ)
    env.pop(FAULTS_ENV, None)
    env.pop('PYTHONPATH', None)            # not the source tree: the installed modules
    site_packages = next(pathlib.Path(prefix).glob('lib/python3*/site-packages'))
    env['PYTHONPATH'] = str(site_packages)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        filter(None, [str(prefix), os.environ.get('AMENT_PREFIX_PATH')]))
    return env


def test_installed_executable_like_ros2_run(colcon_install, client, monkeypatch):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    env = sourced_env(colcon_install)
    monkeypatch.setenv('AMENT_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    prefix = pathlib.Path(get_package_prefix(PACKAGE))
    assert prefix == pathlib.Path(colcon_install)
    executable = prefix / 'lib' / PACKAGE / EXECUTABLE
    assert executable.is_file() and os.access(executable, os.X_OK)
    config = pathlib.Path(get_package_share_directory(PACKAGE)) / 'config' / CONFIG.name
    assert config.is_file()
    site_packages = next(prefix.glob('lib/python3*/site-packages'))
    seed_numba_cache(site_packages)
    # The executable imports the installed modules, not the source tree.
    shebang = executable.read_text().splitlines()[0]
    assert shebang.startswith('#!'), shebang
    found = subprocess.run(
        [shebang[2:].strip(), '-c', f'import {PACKAGE}.node as m; print(m.__file__)'],
        env=env, cwd=str(colcon_install), stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=60)
    assert found.stdout.strip().startswith(str(site_packages)), found
    cmd = [str(executable), '--ros-args', '--params-file', str(config)]
    with running(cmd, env, cwd=str(colcon_install.parent.parent)) as node:
        node.wait_line('ready', READY_TIMEOUT)
        check_contract(client, node)
        assert_clean_exit(node, signal.SIGTERM)
