"""Shared test set-up: ROS 2 isolation, markers, and a colcon-built install space."""

import os
import pathlib
import subprocess
import sys

import pytest

from support import domain

# ROS 2 isolation. This runs before any test module is imported, so before rclpy can
# read these: discovery stays on the loopback interface, on a DDS domain this run has
# to itself (claimed in pytest_configure: ROS_DOMAIN_ID=auto, the default, picks one).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Settings that would make DDS contact peers beyond the loopback range.
for _name in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_LOCALHOST_ONLY'):
    os.environ.pop(_name, None)

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'ground_height_corrector'

MARKERS = {
    'slow': 'takes more than a few seconds (numba compilation, many simulations)',
    'ros': 'starts rclpy and talks over DDS on the loopback interface',
    'stress': 'long load test; excluded from `make test`, run by `make stress`',
    'linter': 'code style check (flake8, docstrings)',
}


def pytest_configure(config):
    for name, description in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {description}')
    # Before collection imports rclpy: the domain of this run (see support/domain.py).
    try:
        domain.CURRENT = domain.claim(os.environ.get('ROS_DOMAIN_ID', domain.AUTO))
    except domain.DomainBusy as exc:
        raise pytest.UsageError(str(exc)) from None
    os.environ['ROS_DOMAIN_ID'] = str(domain.CURRENT.domain)


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID {domain.describe()}'


def _tail(path, max_chars=20000):
    try:
        text = pathlib.Path(path).read_text(errors='replace')
    except OSError as exc:
        return f'<cannot read {path}: {exc}>'
    return text[-max_chars:]


@pytest.fixture
def harness():
    """Make ``test_runtime.Harness`` dispatchers; each is released and closed afterwards.

    Shared by the dispatcher tests of every module, so that no worker thread outlives
    its test (the lifecycle tests count the threads left).
    """
    from test_runtime import Harness
    made = []

    def make(**kwargs):
        made.append(Harness(**kwargs))
        return made[-1]
    yield make
    for h in made:
        for _ in range(4):
            h.solver.release.release()
        assert h.dispatcher.close(), 'worker did not stop'


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory):
    """Build this repository with `colcon build` and return the package's install prefix.

    The workspace lives in a temporary directory (build/, install/, log/ and an empty
    COLCON_HOME, so no user configuration applies) and is built with this test run's
    Python, i.e. the project venv. The returned path is
    `<workspace>/install/ground_height_corrector`, the prefix `ros2 run` finds through
    AMENT_PREFIX_PATH: executables in `lib/ground_height_corrector/`, data in
    `share/ground_height_corrector/`, modules in `lib/python3.X/site-packages/`.
    A failed build fails the fixture with colcon's output and logs.
    """
    workspace = tmp_path_factory.mktemp('colcon_ws')
    build_base = workspace / 'build'
    install_base = workspace / 'install'
    log_base = workspace / 'log'
    colcon_home = workspace / 'colcon_home'
    colcon_home.mkdir()
    env = dict(os.environ)
    env['COLCON_HOME'] = str(colcon_home)
    for name in ('COLCON_DEFAULTS_FILE', 'COLCON_EXTENSION_BLOCKLIST', 'COLCON_LOG_PATH'):
        env.pop(name, None)
    cmd = [
        sys.executable, '-c', 'import sys; from colcon_core.command import main; sys.exit(main())',
        '--log-base', str(log_base),
        'build',
        '--base-paths', str(REPO_ROOT),
        '--packages-select', PACKAGE_NAME,
        '--build-base', str(build_base),
        '--install-base', str(install_base),
        '--event-handlers', 'console_direct-',
    ]
    result = subprocess.run(
        cmd, cwd=str(workspace), env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    prefix = install_base / PACKAGE_NAME
    if result.returncode != 0 or not prefix.is_dir():
        package_log = log_base / 'latest_build' / PACKAGE_NAME / 'stdout_stderr.log'
        pytest.fail(
            f'colcon build failed (exit {result.returncode}): {" ".join(cmd)}\n'
            f'--- colcon output ---\n{result.stdout}\n'
            f'--- {package_log} ---\n{_tail(package_log)}',
            pytrace=False)
    return prefix


@pytest.fixture(scope='session')
def colcon_env(colcon_install):
    """Return the environment a user has after sourcing the workspace's `local_setup.bash`.

    Built by sourcing the generated script in bash, the way a user prepares `ros2 run`,
    so it holds AMENT_PREFIX_PATH, PYTHONPATH and PATH for the installed package, on
    top of this process's environment (ROS isolation variables included).
    """
    setup = colcon_install.parent / 'local_setup.bash'
    result = subprocess.run(
        ['bash', '-c', 'source "$1" && env -0', 'bash', str(setup)],
        env=dict(os.environ), stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=120)
    if result.returncode != 0:
        pytest.fail(
            f'sourcing {setup} failed (exit {result.returncode}):\n'
            f'{result.stderr.decode(errors="replace")}', pytrace=False)
    env = {}
    for entry in result.stdout.decode(errors='replace').split('\0'):
        name, sep, value = entry.partition('=')
        if sep and name:
            env[name] = value
    return env


@pytest.fixture
def client():
    """Give the test side over DDS of a node process (``support.process.Client``)."""
    from support.process import Client     # rclpy only for the tests that use it
    c = Client()
    try:
        yield c
    finally:
        c.close()
