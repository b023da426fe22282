"""The node as a separate process over real DDS (loopback only), as a user starts it.

``python -m ground_height_corrector.node`` from the source tree, and the
colcon-installed ``lib/ground_height_corrector/ground_height_corrector_node``
found through ``ament_index_python.get_package_prefix`` like ``ros2 run`` does.
The test process talks to it with its own rclpy Context (``support.process``).
"""

import dataclasses
import math
import os
import pathlib
import shutil
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticStatus
import pytest
from std_msgs.msg import Float64MultiArray

from support.inprocess import LifecycleClient
from support.messages import MU, SIGMA, robot_state
from support.process import (
    BAD_FILES, CONFIG, EXECUTABLE, FAULTS_ENV, PACKAGE, READY_TIMEOUT, REPO_ROOT, TIMEOUT,
    assert_clean_exit, assert_start_fails, module_cmd, running, source_env)

pytestmark = [pytest.mark.ros]


def check_contract(client, node):
    """Run the acceptance case: μ = 0.10 m, σ = 0.01 m, s = 0.35 -> z > μ, in time."""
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


# -- python -m, from the source tree -------------------------------------------------------
def test_module_contract_diagnostics_and_sigint(client):
    with running(module_cmd('--params-file', str(CONFIG)), source_env()) as node:
        ready = node.wait_line('ready', READY_TIMEOUT)
        assert 'warmed up in' in ready
        check_contract(client, node)
        assert_clean_exit(node, signal.SIGINT)


def test_the_look_ahead_in_the_worker_then_sigint_exits_cleanly(client):
    """Run the look-ahead batch in the worker (a state with a risk), then SIGINT: exit 0.

    The process tests otherwise run the periodic prediction only. (The abort at exit seen
    in doc/state_aware/node_speed.py, node and probe in one process, when the warm-up ran
    only the gate's probe does not show here either way: this guards the exit, it does
    not reproduce that abort.)
    """
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config()
    orbit = Solver(config, num_threads=1).state_predictor(
        config.walking, config.solver.plan_further_steps).orbit_state(0.0)
    # Pitched and rotating forward: planning at μ falls, so the gate lets the batch run.
    tipping = dataclasses.replace(orbit, phi=orbit.phi + 0.08, phi_rate=orbit.phi_rate + 0.5,
                                  stance_plan=0.0, other_plan=0.0)
    states = client.node.create_publisher(Float64MultiArray, 'robot_state', 10)
    cmd = module_cmd('-p', 'node.prediction:=state_plan', '-p', 'node.robot_state_max_age:=5.0')
    with running(cmd, source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()

        def looked_ahead():
            return next((s for s in reversed(client.statuses)
                         if int({kv.key: kv.value for kv in s.values}.get(
                             'answers.state_plan', '0')) >= 1), None)

        for second in range(1, 20):
            states.publish(robot_state(tipping))
            time.sleep(0.2)
            client.roundtrip((second, 0))
            try:
                client.wait_for(looked_ahead, 1.5)
                break
            except AssertionError:
                continue
        assert looked_ahead() is not None, node.text
        assert_clean_exit(node, signal.SIGINT)


def test_default_auto_warns_a_stale_state_stream_but_not_a_robot_without_one(client):
    """The packaged default (prediction auto), as a process: no state, no warning.

    Estimates without any robot_state are answered periodically with nothing logged about
    the state; once a state arrives that is already stale, the node warns (one line in
    the rate-limit period, however many estimates follow) and counts each fallback.
    """
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config()
    orbit = Solver(config, num_threads=1).state_predictor(config.walking).orbit_state(0.0)
    state = dataclasses.replace(orbit, stance_plan=0.0, other_plan=0.0)
    states = client.node.create_publisher(Float64MultiArray, 'robot_state', 10)
    with running(module_cmd('--params-file', str(CONFIG)), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        for i in range(4):
            client.roundtrip((20, i))
        status = client.wait_for(lambda: next(
            (s for s in reversed(client.statuses)
             if int({kv.key: kv.value for kv in s.values}.get('published', '0')) >= 4), None),
            5.0)
        values = {kv.key: kv.value for kv in status.values}
        assert values['prediction'] == 'auto' and values['robot_states'] == '0'
        assert not [line for line in node.lines if '[WARN]' in line
                    and ('robot state' in line or 'robot_state' in line)], node.text
        # A state stamped 10 s ago (older than node.robot_state_max_age): warned once.
        stale = client.node.get_clock().now().nanoseconds * 1e-9 - 10.0
        for i in range(4):
            states.publish(robot_state(state, stamp=stale))
            time.sleep(0.1)
            client.roundtrip((21, i))

        def stale_counted():
            return next((s for s in reversed(client.statuses)
                         if int({kv.key: kv.value for kv in s.values}.get(
                             'state_fallback.stale', '0')) >= 3), None)
        client.wait_for(stale_counted, 5.0)
        node.wait_line('older than node.robot_state_max_age', 5.0)
        warned = [line for line in node.lines if 'older than node.robot_state_max_age' in line]
        assert len(warned) == 1 and '[WARN]' in warned[0], node.text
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


def test_without_autostart_it_answers_only_after_configure_and_activate(client):
    with running(module_cmd('-p', 'node.autostart:=false'), source_env()) as node:
        life = LifecycleClient(client.node, discovery=READY_TIMEOUT)
        assert life.state() == 'unconfigured'
        assert 'ready' not in node.text and client.estimates.get_subscription_count() == 0
        assert life.change('configure')
        assert 'warmed up in' in node.wait_line('ready', READY_TIMEOUT)
        assert life.state() == 'inactive'
        with pytest.raises(AssertionError):            # subscribed, but not answering
            client.roundtrip((1, 0), timeout=1.0, resend=0.3)
        assert life.change('activate')
        node.wait_line('active: answering estimates', TIMEOUT)
        out = check_contract(client, node)
        assert out.pose.pose.position.z > MU
        assert_clean_exit(node, signal.SIGINT)


# -- start-up errors -----------------------------------------------------------------------
def test_missing_params_file_fails_with_one_line(tmp_path):
    missing = tmp_path / 'nope.yaml'
    assert_start_fails(module_cmd('--params-file', str(missing)), source_env(), str(missing))


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_invalid_params_file_fails_with_one_line(tmp_path, case):
    text, expected = BAD_FILES[case]
    path = tmp_path / f'{case}.yaml'
    path.write_text(text)
    assert_start_fails(module_cmd('--params-file', str(path)), source_env(), expected)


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


# -- the learned sensor model survives a restart ---------------------------------------------
def _latest(client, predicate, timeout=TIMEOUT):
    """Values of the newest status that satisfies ``predicate(values)``."""
    def find():
        for status in reversed(client.statuses):
            values = {kv.key: kv.value for kv in status.values}
            if predicate(values):
                return values
    return client.wait_for(find, timeout)


def _stop_for_state(node):
    # What matters here is the state written at the SIGINT; the shutdown time has its
    # own tests (a loaded machine can take longer here than their limit).
    code, _ = node.stop(signal.SIGINT, limit=20.0)
    assert code == 0 and 'Traceback' not in node.text, node.text


def test_restart_with_a_state_file_resumes_the_learned_bias_and_scale(client, tmp_path):
    import numpy as np
    from support.messages import touchdown
    state = tmp_path / 'sensor_model.json'
    # A loaded machine can take longer than the default pairing age between the first
    # estimate and its touchdown; such a touchdown would be used up as late.
    args = ('-p', f'sensor_model.state_file:={state}', '-p', 'sensor_model.min_samples:=5',
            '-p', 'sensor_model.pairing_max_age:=600.0', '-p', 'node.diagnostics_period:=0.1')
    n = 12
    # The node's touchdown subscription is best effort, keep last node.input_qos_depth (10).
    # Twelve touchdowns published back to back overflow it whenever the executor is busy with
    # the first: the second was overwritten in every repeat (seen in the node's counters:
    # 11 paired, the rest duplicates, none unpaired). A robot sends one per step, so they are
    # paced here, still 50 times faster than a gait.
    noise = 0.5 * SIGMA * np.random.default_rng(3).standard_normal(n)
    with running(module_cmd(*args), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.wait_for(lambda: client.touchdowns.get_subscription_count() >= 1)
        client.send_walking()
        for i in range(n):
            client.roundtrip((100 + i, 0))
        # Best effort may drop a touchdown: repeat them all until every one was paired
        # (a repeat of a paired one is counted as a duplicate and changes nothing).
        learned = None
        for _ in range(20):
            for i in range(n):
                client.touchdowns.publish(touchdown(MU + 0.004 + noise[i], stamp=(100 + i, 0),
                                                    frame='map'))
                time.sleep(0.02)
            try:
                learned = _latest(client, lambda v: v.get('touchdowns_paired') == str(n), 1.0)
                break
            except AssertionError:
                continue
        last = {kv.key: kv.value for s in client.statuses[-1:] for kv in s.values}
        nodes = client.node.get_node_names_and_namespaces()
        assert learned is not None, f'nodes {nodes}; log {node.text[-3000:]}: ' + ', '.join(
            f'{k}={v}' for k, v in last.items() if v not in ('0', 'none') and (
                k.startswith(('touchdown', 'rejected', 'sensor_model')) or k in (
                    'estimates', 'published', 'superseded', 'fallbacks')))
        assert learned['sensor_model_in_use'] == 'bias_scale'
        assert abs(float(learned['sensor_model_bias_m']) - 0.004) < 0.003
        _stop_for_state(node)
    assert state.exists()
    with running(module_cmd(*args), source_env()) as node:
        ready = node.wait_line('ready', READY_TIMEOUT)
        assert 'resumed from' in node.text, node.text
        client.statuses.clear()
        resumed = _latest(client, lambda v: 'sensor_model_samples' in v)
        for key in ('sensor_model_samples', 'sensor_model_bias_m', 'sensor_model_scale',
                    'sensor_model_bias_sd_m', 'sensor_model_scale_sd', 'sensor_model_in_use',
                    'sensor_model_frame'):
            assert resumed[key] == learned[key], (key, resumed[key], learned[key], ready)
        assert resumed['touchdowns'] == '0'          # the counters are this process's own
        _stop_for_state(node)
