"""Reliability of the node process: load, CPU contention, faults, signals, with figures.

The node runs as ``python -m ground_height_corrector.node`` (the harness of
``support.process``); inputs come from other processes over real DDS on the
loopback interface. Each scenario has a short profile in ``make test`` and a long
one under the ``stress`` marker (``make stress``); every loop is bounded in count
and time, every helper process is killed in teardown. The measured numbers go to
the figures table printed at the end of the run (``support.figures``).

- Load: sequence-coded estimates at 1 kHz from a second process, walking
  parameters changing every 10th message (20 sets, more than the 16 cached K
  curves, so the worker keeps simulating). Checked: a /diagnostics message in
  every period; latest wins (corrections strictly in estimate order, at most one
  per estimate, every estimate the node received answered or superseded by a newer
  one, each correction computed from its own estimate: same x, and z − μ one of the
  offsets of the commanded walking sets, or 0 for μ); nothing lost on the way out;
  RSS growth after the caches have filled.
- CPU contention: two busy processes pinned to the two cores, estimates every
  0.1 s with a 100 ms deadline, each with new walking parameters (a full solve):
  every estimate answered once, within the deadline plus timer/DDS slack.
- Faults: the worker raising (test hook), numba cache directory unusable or
  corrupt, params file missing or invalid, walking parameters the model falls with.
- Shutdown: SIGINT/SIGTERM while a real solve (several seconds) runs.
"""

import json
import math
import signal
import time

import pytest

from ground_height_corrector.model import params
from support.figures import FIGURES, register_figures
from support.messages import SIGMA, coded_estimate, mu_of, stamp_seq, walking, walking_pool
from support.process import (
    BAD_FILES, FAULTS_ENV, MU, READY_TIMEOUT, SHUTDOWN_LIMIT, Client, RssSampler,
    assert_start_fails, gaps, helper_cmd, helper_processes, module_cmd, observer, percentile,
    running, seed_numba_cache, source_env)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MB = 1024 * 1024


@pytest.fixture(scope='module', autouse=True)
def _figures(request):
    register_figures(request.config)


def _int(values, key):
    return int(values.get(key, '0'))


def _status_after(obs, t, timeout=10.0):
    """Return the key-values of the first diagnostics status received after time ``t``."""
    return obs.wait_for(lambda: next((v for rt, _, _, v in obs.diagnostics if rt > t), None),
                        timeout)


# -- load ------------------------------------------------------------------------------------
LOAD_RATE = 1000.0
LOAD_POOL = 20
LOAD_SEED = 6


def allowed_offsets(pool):
    """Offsets z − μ a correction can have: each walking set's (and the defaults'), or 0."""
    from ground_height_corrector.solver import Solver
    config = params.load_config()
    solver = Solver(config)
    sets = [dict(w, double_support_ratio=config.walking.double_support_ratio) for w in pool]
    sets.append({f: getattr(config.walking, f) for f in
                 ('step_length', 'step_duration', 'swing_height', 'double_support_ratio')})
    return [0.0] + [solver.solve(0.0, SIGMA, w).offset for w in sets]


def run_load(warmup, duration, profile):
    total = warmup + duration
    env = source_env()
    # A touchdown after every estimate: the sensor model pairs and refits at 1 kHz too, but
    # is not applied (mode off still learns), so every answer keeps an offset the check
    # below knows.
    node_cmd = module_cmd('-p', 'sensor_model.mode:=off')
    with running(node_cmd, env) as node, observer() as obs:
        node.wait_line('ready', READY_TIMEOUT)
        obs.wait_matched()
        rss_ready = None
        cmd = helper_cmd('load', '--rate', LOAD_RATE, '--duration', total, '--walking-every',
                         10, '--pool', LOAD_POOL, '--seed', LOAD_SEED, '--touchdowns')
        with RssSampler(node.proc.pid) as rss, helper_processes([cmd], env) as (load,):
            time.sleep(0.3)
            rss_ready = rss.samples[0][1]
            out, err = load.communicate(timeout=total + 120)
            assert load.returncode == 0, (out, err)
            summary = json.loads(out.strip().splitlines()[-1])
            t_end = time.monotonic()
            final = _status_after(obs, t_end)
        assert node.proc.poll() is None, node.text
        code, stop_s = node.stop(signal.SIGINT)
        assert code == 0 and 'Traceback' not in node.text, node.text
    outputs = list(obs.outputs)
    assert summary['sent'] == summary['requested'], summary
    assert outputs, 'no correction received'
    t_first, t_last = outputs[0][0], outputs[-1][0]

    # Nothing lost, every estimate accounted for, nothing broken.
    estimates, published = _int(final, 'estimates'), _int(final, 'published')
    rejected_td = {k: int(v) for k, v in final.items() if k.startswith('rejected.touchdown_')}
    superseded = _int(final, 'superseded')
    rejected = _int(final, 'rejected_total') - sum(rejected_td.values())    # estimates only
    assert estimates == published + superseded + rejected, final
    assert rejected == 0 and published == len(outputs), (final, len(outputs))
    for key in ('worker_faults', 'callback_errors', 'non_finite_results', 'late_results'):
        assert _int(final, key) == 0, (key, final)
    assert estimates <= summary['sent']

    # Touchdowns: every one that arrived is accounted for, the model stays finite.
    arrived = _int(final, 'touchdowns')
    paired = _int(final, 'touchdowns_paired')
    assert 0 < arrived <= summary['touchdowns_sent'], (arrived, summary)
    assert arrived == paired + _int(final, 'touchdowns_unpaired') + sum(rejected_td.values()), (
        final)
    # A touchdown pairs only if its estimate reached the node (best effort drops some).
    assert 0 < paired <= estimates and rejected_td.get('rejected.touchdown_non_finite', 0) > 0, (
        final)
    assert math.isfinite(float(final['sensor_model_bias_m'])), final
    assert math.isfinite(float(final['sensor_model_scale'])), final

    # Latest wins: strictly increasing estimate numbers, each answer from its own estimate.
    seqs = [seq for _, seq, *_ in outputs]
    assert all(b > a for a, b in zip(seqs, seqs[1:])), 'a correction out of order'
    offsets = allowed_offsets(walking_pool(LOAD_POOL))
    mismatched = []
    for _, seq, x, z, msg in outputs:
        offset = z - mu_of(seq)
        if (x != float(seq) or msg.header.frame_id != 'map'
                or msg.pose.covariance[14] != SIGMA ** 2
                or min(abs(offset - o) for o in offsets) > 1e-9):
            mismatched.append((seq, x, z, offset))
    assert not mismatched, mismatched[:10]
    assert seqs[-1] <= summary['sent'] - 1

    # Responsive: a diagnostics message in every period while the load ran.
    period = 1.0
    times = [rt for rt, *_ in obs.diagnostics if t_first - period <= rt <= t_last + period]
    max_gap = gaps(times)
    assert len(times) >= int(t_last - t_first) - 1 and max_gap < 2 * period, (len(times),
                                                                              max_gap)

    # Memory: bounded once the K-curve and scenario caches are full.
    t_warm = t_first + warmup
    before = rss.between(t_warm - 1.0, t_warm) or [rss_ready]
    after = rss.between(t_warm, t_last) or before
    steady_mb = (max(after) - max(before)) / MB
    total_mb = (max(r for _, r in rss.samples) - rss_ready) / MB
    assert total_mb < 100, total_mb
    if duration >= 20:
        assert steady_mb < 20, steady_mb
    FIGURES.record(
        f'load: 1 kHz for {duration:g} s (+{warmup:g} s warm-up), walking every 10th, '
        'a touchdown after every estimate, '
        f'{profile}', True,
        rate_hz=round(summary['rate_hz']), sent=summary['sent'],
        reached_node=estimates, answered=published, superseded=superseded,
        fallbacks=_int(final, 'fallbacks'), deadline_misses=_int(final, 'deadline_misses'),
        simulations=_int(final, 'simulations'), cache_hits=_int(final, 'cache_hits'),
        touchdowns_sent=summary['touchdowns_sent'], touchdowns_arrived=arrived,
        touchdowns_paired=paired, touchdowns_unpaired=_int(final, 'touchdowns_unpaired'),
        touchdowns_rejected=sum(rejected_td.values()),
        out_of_order=0, mis_published=0, lost_on_output=published - len(outputs),
        latency_ms_p99=float(final.get('latency_ms_p99', 'nan')),
        diagnostics_max_gap_s=round(max_gap, 2),
        rss_growth_mb_after_warmup=round(steady_mb, 1),
        rss_growth_mb_total=round(total_mb, 1), sigint_exit_s=round(stop_s, 2))


def test_load_1khz_short():
    run_load(warmup=1.0, duration=3.0, profile='make test')


@pytest.mark.stress
def test_load_1khz_30s():
    run_load(warmup=5.0, duration=30.0, profile='stress')


# -- CPU contention --------------------------------------------------------------------------
STEP = 0.8
PERIOD = 0.1                 # [s] an estimate every 0.1 s (the step rate, sped up 8x)
DEADLINE = 0.02              # [s] about one idle full solve: a contended one often misses it
SLACK = 0.1                  # [s] the deadline timer's wake-up and DDS delivery, under load


def stream(client, first_seq, seconds, step_lengths):
    """Publish walking parameters + an estimate every PERIOD; return {seq: latency or None}."""
    sent = {}
    n = int(round(seconds / PERIOD))
    t0 = time.monotonic()
    for i in range(n):
        due = t0 + i * PERIOD
        time.sleep(max(0.0, due - time.monotonic()))
        client.walking.publish(walking(step_length=next(step_lengths)))
        seq = first_seq + i
        client.estimates.publish(coded_estimate(seq))
        sent[seq] = time.monotonic()
    time.sleep(1.0)
    answers = {}
    with client.cond:
        outputs = list(client.outputs)
    for received, out in outputs:
        seq = stamp_seq(out.header.stamp)
        if seq in sent:
            answers.setdefault(seq, []).append(received - sent[seq])
    duplicates = [seq for seq, v in answers.items() if len(v) > 1]
    assert not duplicates, duplicates
    return {seq: answers[seq][0] if seq in answers else None for seq in sent}


def run_contention(duration, profile):
    import psutil
    deadline = DEADLINE
    env = source_env()
    lengths = iter([round(0.25 + 0.0005 * k, 5) for k in range(400)])
    cmd = module_cmd('-p', f'node.deadline_fraction:={deadline / STEP}')
    with running(cmd, env) as node:
        node.wait_line('ready', READY_TIMEOUT)
        c = Client()
        try:
            c.wait_matched()
            c.send_walking(step_length=0.35)
            c.roundtrip((1, 0))
            idle = stream(c, 100, 2.0, lengths)
            t_idle = time.monotonic()
            before = c.wait_for(lambda: c.statuses and time.monotonic() > t_idle + 1.1
                                and c.statuses[-1], 5.0)
            busy_cmds = [helper_cmd('busy', '--seconds', duration + 15, '--cpu', cpu)
                         for cpu in range(2)]
            with helper_processes(busy_cmds, env) as busy:
                time.sleep(0.5)
                assert all(p.poll() is None for p in busy)
                cpu0 = [psutil.Process(p.pid).cpu_times().user for p in busy]
                t0 = time.monotonic()
                loaded = stream(c, 1000, duration, lengths)
                assert all(p.poll() is None for p in busy), 'a busy process ended early'
                share = [(psutil.Process(p.pid).cpu_times().user - c0)
                         / (time.monotonic() - t0) for p, c0 in zip(busy, cpu0)]
            t_end = time.monotonic()
            status = c.wait_for(lambda: c.statuses and time.monotonic() > t_end + 1.1
                                and c.statuses[-1], 5.0)
        finally:
            c.close()
        code, _ = node.stop(signal.SIGINT)
        assert code == 0 and 'Traceback' not in node.text, node.text
    values = {kv.key: kv.value for kv in status.values}
    first = {kv.key: kv.value for kv in before.values}

    def during(key):
        return _int(values, key) - _int(first, key)

    # Every estimate the node received is answered, or superseded by a newer one that is
    # (latest wins when a starved executor gets two within one deadline); the input is
    # best effort by design, so a sample the middleware dropped never reached the node.
    answered = {seq: lat for seq, lat in loaded.items() if lat is not None}
    missing = sorted(set(loaded) - set(answered))
    received, superseded = during('estimates'), during('superseded')
    assert during('published') == len(answered) == received - superseded, (
        missing, received, during('published'), superseded, node.text[-3000:])
    assert all(any(seq > m for seq in answered) for m in missing), missing
    lost = len(loaded) - received
    assert lost <= max(1, len(loaded) // 100), (lost, missing)
    # Idle: the same contract (the counters up to the end of the idle phase include the
    # one round trip before it). Best-effort input may lose a sample in the middleware, at
    # most one here, and then the node never counted it; two estimates the test process
    # published back to back (its loop stalled) reach the node within one deadline, and
    # the newer one supersedes the older.
    idle_lost = len(idle) + 1 - _int(first, 'estimates')
    idle_superseded = _int(first, 'superseded')
    assert _int(first, 'published') == _int(first, 'estimates') - idle_superseded, (
        idle, first)
    idle_unanswered = sorted(seq for seq, lat in idle.items() if lat is None)
    assert idle_lost <= 1 and len(idle_unanswered) <= idle_lost + idle_superseded, (
        idle_lost, idle_unanswered, {k: first.get(k) for k in (
            'estimates', 'published', 'superseded', 'fallbacks', 'deadline_misses',
            'late_results', 'simulations')}, node.text[-3000:])
    assert all(any(seq > m and idle[seq] is not None for seq in idle)
               for m in idle_unanswered), idle_unanswered
    idle_max = max(lat for lat in idle.values() if lat is not None)
    bound = deadline + SLACK + idle_max
    late = {seq: lat for seq, lat in answered.items() if lat > bound}
    assert not late, (bound, late)
    lat = sorted(answered.values())
    assert _int(values, 'worker_faults') == 0 and _int(values, 'callback_errors') == 0
    FIGURES.record(
        f'CPU contention: 2 busy processes on 2 cores, an estimate every 0.1 s, deadline '
        f'{1e3 * deadline:.0f} ms, {duration:g} s, {profile}', True,
        busy_cpu_share=' + '.join(f'{x:.2f}' for x in share),
        estimates=len(loaded), reached_node=received, answered=len(answered),
        superseded=superseded, late_beyond_slack=0,
        latency_ms_p50=round(1e3 * percentile(lat, 50), 1),
        latency_ms_p99=round(1e3 * percentile(lat, 99), 1),
        latency_ms_max=round(1e3 * lat[-1], 1),
        idle_latency_ms_max=round(1e3 * idle_max, 1),
        bound_ms=round(1e3 * bound, 1),
        fallbacks=during('fallbacks'), deadline_misses=during('deadline_misses'),
        late_results_dropped=during('late_results'), simulations=during('simulations'),
        node_latency_ms_p99=float(values.get('latency_ms_p99', 'nan')),
        simulation_ms_p99=float(values.get('simulation_ms_p99', 'nan')))


def test_cpu_contention_short():
    run_contention(5.0, 'make test')


@pytest.mark.stress
def test_cpu_contention_25s():
    run_contention(25.0, 'stress')


# -- faults ----------------------------------------------------------------------------------
def test_worker_fault_every_second_solve(client):
    n = 8
    env = source_env(**{FAULTS_ENV: 'fault=2'})
    with running(module_cmd('-p', 'node.warn_rate_limit:=0.0'), env) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        t0 = time.monotonic()
        zs = []
        for i in range(n):                   # new walking parameters: a full solve each
            client.send_walking(step_length=round(0.30 + 0.004 * i, 4))
            out, _ = client.roundtrip((10 + i, 0))
            zs.append(out.pose.pose.position.z)
        client.send_walking(step_length=0.30)                 # solved (1st), cached
        out, _ = client.roundtrip((100, 0))
        assert out.pose.pose.position.z > MU
        elapsed = time.monotonic() - t0
        status = client.wait_for(lambda: next(
            (s for s in reversed(client.statuses)
             if _int({kv.key: kv.value for kv in s.values}, 'published') >= n + 1), None), 5.0)
        values = {kv.key: kv.value for kv in status.values}
        assert node.proc.poll() is None
        code, _ = node.stop(signal.SIGINT)
        assert code == 0 and 'Traceback' not in node.text, node.text
    faults = n // 2
    logged = node.text.count('solver worker failed (InjectedFault')
    assert all(math.isfinite(z) for z in zs)
    assert sum(z == MU for z in zs) >= faults                  # the faulted ones: μ
    assert _int(values, 'worker_faults') == faults == logged, (values, logged)
    assert _int(values, 'worker_restarts') == faults
    assert _int(values, 'fallbacks') >= faults
    assert values['worker_alive'] == 'true'
    FIGURES.record('fault: worker raises in every 2nd full solve (test hook)', True,
                   estimates=n + 1, answered=n + 1, faults=faults, logged=logged,
                   worker_restarts=faults, fallbacks=_int(values, 'fallbacks'),
                   seconds=round(elapsed, 1))


def _check_serves(client, node):
    client.wait_matched()
    client.send_walking(step_length=0.35)
    out, latency = client.roundtrip((1, 0))
    assert out.pose.pose.position.z > MU
    client.send_walking(step_length=0.31)                     # a full solve
    out, _ = client.roundtrip((2, 0))
    assert out.pose.pose.position.z > MU
    code, stop_s = node.stop(signal.SIGINT)
    assert code == 0 and 'Traceback' not in node.text, node.text
    return latency


def test_numba_cache_dir_unusable(client, tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory\n')      # also for root, unlike a chmod'ed directory
    cache = blocker / 'numba_cache'
    env = source_env(NUMBA_CACHE_DIR=str(cache))
    with running(module_cmd(), env) as node:
        t0 = time.monotonic()
        node.wait_line('ready', READY_TIMEOUT)
        ready_s = time.monotonic() - t0
        warning = node.wait_line('NUMBA_CACHE_DIR', 1.0)
        assert 'WARN' in warning and 'cannot be used' in warning and 'instead' in warning
        _check_serves(client, node)
    FIGURES.record('fault: NUMBA_CACHE_DIR unusable (under a regular file)', True,
                   started=True, warning_logged=True, ready_s=round(ready_s, 1))


def run_corrupt_cache(client, tmp_path, corrupt, profile, ready_timeout=READY_TIMEOUT):
    cache = tmp_path / 'numba_cache'
    copied, corrupted = seed_numba_cache(cache, corrupt=corrupt)
    assert corrupted, 'nothing to corrupt: the source tree has no numba cache yet'
    env = source_env(NUMBA_CACHE_DIR=str(cache))
    with running(module_cmd(), env) as node:
        t0 = time.monotonic()
        node.wait_line('ready', ready_timeout)
        ready_s = time.monotonic() - t0
        warning = node.wait_line('numba cache:', 1.0)
        assert 'WARN' in warning and 'compiled them in memory' in warning, warning
        _check_serves(client, node)
    FIGURES.record(f'fault: numba cache files corrupt ({profile})', True,
                   garbage_files=len(corrupted), of_files=copied, started=True,
                   warning_logged=True, ready_s=round(ready_s, 1))


def test_numba_cache_corrupt_some_files(client, tmp_path):
    run_corrupt_cache(client, tmp_path, ('optimize.',), 'the optimiser kernels, make test')


@pytest.mark.stress
def test_numba_cache_corrupt_every_file(client, tmp_path):
    # Every kernel the default's answers use, the look-ahead batch included, compiled in
    # memory: on a loaded two-core machine that took longer than a normal start may.
    run_corrupt_cache(client, tmp_path, ('',), 'every file: all kernels compiled in memory',
                      ready_timeout=3 * READY_TIMEOUT)


START_FAILURES = {
    'invalid_yaml': BAD_FILES['invalid_yaml'],
    'out_of_range': BAD_FILES['out_of_range'],
    'falling_gait': ('ground_height_corrector:\n  ros__parameters:\n    walking:\n'
                     '      step_length: 1.5\n      swing_height: 0.5\n',
                     'the flat-ground gait falls'),
}


def test_params_file_missing_or_invalid(tmp_path):
    times = []
    t0 = time.monotonic()
    missing = tmp_path / 'missing.yaml'
    assert_start_fails(module_cmd('--params-file', str(missing)), source_env(), str(missing))
    times.append(time.monotonic() - t0)
    for case, (text, expected) in START_FAILURES.items():
        path = tmp_path / f'{case}.yaml'
        path.write_text(text)
        t0 = time.monotonic()
        assert_start_fails(module_cmd('--params-file', str(path)), source_env(), expected)
        times.append(time.monotonic() - t0)
    FIGURES.record('fault: params file missing, invalid YAML, out of range, falling gait', True,
                   cases=len(times), exit_non_zero=len(times), one_fatal_line=len(times),
                   tracebacks=0, max_s=round(max(times), 1))


def test_walking_parameters_the_model_falls_with(client):
    falling = dict(step_length=1.5, step_duration=0.8, swing_height=0.5)
    with running(module_cmd('-p', 'node.warn_rate_limit:=0.0'), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(**falling)
        first, _ = client.roundtrip((1, 0))
        again, latency = client.roundtrip((2, 0))            # remembered: no worker
        warning = node.wait_line('falls on flat ground', 2.0)
        assert 'WARN' in warning and 'publishing μ unchanged' in warning
        client.send_walking(step_length=0.35)
        good, _ = client.roundtrip((3, 0))
        status = client.wait_for(lambda: next(
            (s for s in reversed(client.statuses)
             if _int({kv.key: kv.value for kv in s.values}, 'published') >= 3), None), 5.0)
        values = {kv.key: kv.value for kv in status.values}
        code, _ = node.stop(signal.SIGINT)
        assert code == 0 and 'Traceback' not in node.text, node.text
    assert first.pose.pose.position.z == MU and again.pose.pose.position.z == MU
    assert good.pose.pose.position.z > MU
    assert _int(values, 'gait_falls') == 2 and _int(values, 'worker_faults') == 0, values
    assert _int(values, 'callback_errors') == 0
    assert 'solver worker failed' not in node.text
    FIGURES.record('fault: walking parameters the model falls with (s = 1.5 m, h = 0.5 m)',
                   True, answered=2, output='μ', warned=True, worker_faults=0,
                   repeat_latency_ms=round(1e3 * latency, 1))


# -- shutdown during a real solve ------------------------------------------------------------
# 4001 runs of 60 s at 0.3 ms: a solve of several seconds (about 6 s on 2 idle cores).
LONG_SOLVE = ('-p', 'simulation.horizon:=60.0', '-p', 'simulation.dt:=0.0003',
              '-p', 'solver.grid_points:=4001', '-p', 'node.warm_up_sigma:=0.0',
              '-p', 'node.deadline_fraction:=1.0')


def shutdown_during_solve(client, sig, i):
    """Start the node, get a multi-second solve running, signal; return the exit time."""
    with running(module_cmd(*LONG_SOLVE), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        client.wait_matched()
        client.send_walking(step_length=round(0.30 + 0.002 * i, 4))   # not cached: a solve
        out, latency = client.roundtrip((1 + i, 0), resend=2.0)
        # The deadline fallback (0.8 s): the solve itself, several seconds, still runs.
        assert out.pose.pose.position.z == MU and latency > 0.6, latency
        code, elapsed = node.stop(sig, limit=SHUTDOWN_LIMIT)
        assert code == 0, node.text
        assert 'Traceback' not in node.text, node.text
        assert 'still inside a kernel' in node.text, node.text
    assert elapsed < SHUTDOWN_LIMIT
    return elapsed


def run_shutdowns(client, repeats, profile):
    results = {}
    for k, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
        results[sig.name] = [shutdown_during_solve(client, sig, k * repeats + i)
                             for i in range(repeats)]
    FIGURES.record(f'shutdown: signal during a multi-second solve, {repeats}x each, {profile}',
                   True, **{f'{name}_exit_s_max': round(max(v), 2)
                            for name, v in results.items()},
                   **{f'{name}_exit_s_mean': round(sum(v) / len(v), 2)
                      for name, v in results.items()},
                   exit_code_0=2 * repeats, tracebacks=0)


def test_shutdown_during_a_solve(client):
    run_shutdowns(client, 1, 'make test')


@pytest.mark.stress
def test_shutdown_during_a_solve_repeated(client):
    run_shutdowns(client, 5, 'stress')


# -- the numba cache guard, without a process ------------------------------------------------
def test_tolerant_cache_compiles_in_memory_when_the_cache_is_broken(tmp_path):
    from ground_height_corrector import jit_cache

    class Broken:
        cache_path = str(tmp_path)

        def load_overload(self, sig, target_context):
            raise EOFError('truncated index')

        def save_overload(self, sig, data):
            raise PermissionError(13, 'Permission denied')

    failures = jit_cache.Failures()
    cache = jit_cache.TolerantCache(Broken(), 'kernel', failures)
    assert cache.load_overload(None, None) is None         # None: numba compiles it
    cache.save_overload(None, None)
    assert [(f.kernel, f.action) for f in failures.since(0)] == [('kernel', 'load'),
                                                                 ('kernel', 'save')]
    assert cache.cache_path == str(tmp_path)                # everything else: the inner cache
    text = jit_cache.describe(failures.since(0))
    assert 'compiled them in memory' in text and str(tmp_path) in text


def test_cache_location_problems_name_the_fallback(tmp_path):
    from ground_height_corrector import jit_cache
    blocker = tmp_path / 'file'
    blocker.write_text('')
    kernels = jit_cache.package_dispatchers()
    assert kernels and jit_cache.guard(kernels) >= 1
    problems = jit_cache.location_problems(kernels, configured=str(blocker / 'cache'))
    assert len(problems) == 1 and 'cannot be used' in problems[0], problems
    assert jit_cache.location_problems(kernels, configured=str(tmp_path / 'ok')) == []
