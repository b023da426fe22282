"""The node in-process: its own rclpy Context, executors in threads, real DDS on loopback.

A probe node publishes surface estimates and walking parameters and records
``corrected_surface`` and ``/diagnostics``; the node under test spins in its own
single-threaded executor, as ``main`` runs it (``support.inprocess``). Each test
here starts a fresh node (``test_node_inputs`` shares one); only one node runs at
a time. The dispatcher's ordering rules are tested without ROS in
``test_runtime.py``; these tests check them through real topics.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
import pytest
from rclpy.event_handler import EventHandler, QoSSubscriptionEventType
from rcl_interfaces.srv import GetParameters

from ground_height_corrector.runtime.faults import FaultInjection
from ground_height_corrector.solver import walking_key
from support.inprocess import call_service, graph
from support.messages import MU, SIGMA, assert_finite, estimate

pytestmark = [pytest.mark.ros]


# -- contract ------------------------------------------------------------------------------
def test_contract_z_above_mu_and_fields_copied():
    with graph() as g:
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        sent = estimate(stamp=(42, 123456789))
        out = g.probe.output_for(g.send(sent))
        assert out.header.frame_id == 'odom'
        assert (out.header.stamp.sec, out.header.stamp.nanosec) == (42, 123456789)
        assert out.pose.pose.position.x == sent.pose.pose.position.x
        assert out.pose.pose.position.y == sent.pose.pose.position.y
        assert out.pose.pose.orientation == sent.pose.pose.orientation
        assert list(out.pose.covariance) == list(sent.pose.covariance)
        z = out.pose.pose.position.z
        assert MU < z < MU + 3 * SIGMA, z          # plan a little higher than perceived
        d = g.diag()
        assert d['published'] == 1 and d['deadline_misses'] == 0 and d['fallbacks'] == 0
        assert d['last_z_exp_m'] == z and math.isclose(d['last_offset_m'], z - MU)
        # The warm-up cached K for the configured walking parameters: no simulation here.
        assert d['last_source'] == 'cache'


def test_by_default_a_robot_without_robot_state_is_answered_periodically_unwarned():
    """node.prediction auto (the default), no robot_state ever: the periodic answer.

    Each estimate is counted as state_absent; no fallback is counted and nothing is
    warned (a robot that publishes no state is served as configured, not in fault).
    """
    with graph() as g:
        assert g.node.config.node.prediction == 'auto'
        assert g.node.count_subscribers('robot_state') == 1
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        warnings = g.record_warnings()
        solver = g.node.dispatcher.solver
        periodic = solver.solve_with(MU, SIGMA, solver.peek_curve(walking_key(
            g.node.config.walking)), remember=False).z_exp
        for i in range(3):
            out = g.probe.output_for(g.send(estimate(stamp=(50, i))))
            assert out.pose.pose.position.z == pytest.approx(periodic, abs=1e-12)
        d = g.diag()
        assert d['prediction'] == 'auto' and d['robot_states'] == 0
        assert d['answers.cache'] == 3 and d.get('answers.state_plan', 0) == 0
        assert d['last_source'] == 'cache' and d['fallbacks'] == 0
        assert g.node.stats.snapshot()['state_absent'] == 3
        assert not any(v for k, v in d.items() if k.startswith('state_fallback.'))
        assert d['state_fallback.missing'] == 0
        assert warnings == []


def test_changed_walking_parameters_are_simulated_by_the_worker():
    with graph() as g:
        g.set_walking(step_length=0.3, step_duration=0.8, swing_height=0.03)
        out = g.probe.output_for(g.send(estimate(stamp=(5, 0))))
        assert out.pose.pose.position.z > MU
        d = g.diag()
        assert d['last_source'] == 'simulated' and d['deadline_misses'] == 0
        assert d['simulation_ms_last'] > 0 and d['cache_misses'] >= 1
        # Same walking parameters again: answered from the cache.
        out2 = g.probe.output_for(g.send(estimate(stamp=(6, 0))))
        assert out2.pose.pose.position.z == pytest.approx(out.pose.pose.position.z, abs=1e-9)
        assert g.diag()['last_source'] == 'cache'


def test_diagnostics_content_and_levels():
    with graph(overrides={'node.diagnostics_period': 0.1}) as g:
        g.probe.output_for(g.send(estimate(stamp=(1, 0))))
        status = g.probe.wait_for(
            lambda: next((s for s in reversed(g.probe.statuses)
                          if dict((kv.key, kv.value) for kv in s.values)['published'] == '1'),
                         None))
        values = {kv.key: kv.value for kv in status.values}
        for key in ('solve_ms_last', 'solve_ms_p99', 'simulation_ms_p99', 'latency_ms_p99',
                    'deadline_misses', 'fallbacks', 'superseded', 'rejected_total',
                    'rejected.non_finite_height', 'rejected.walking_unknown_label',
                    'cache_hits', 'last_offset_m', 'threads', 'warm_up_s', 'deadline_ms'):
            assert key in values, key
        assert float(values['solve_ms_last']) < 50.0
        assert int(values['threads']) >= 1 and float(values['warm_up_s']) > 0
        assert float(values['deadline_ms']) == pytest.approx(800.0)
        assert status.level == DiagnosticStatus.OK, status.message
        # A rejected input makes the next report WARN, and it recovers to OK.
        g.send(estimate(mu=math.nan, stamp=(2, 0)))
        g.wait_counter('rejected.non_finite_height', 1)
        n = len(g.probe.statuses)
        warn = g.probe.wait_for(lambda: next((s for s in g.probe.statuses[n:]
                                              if s.level == DiagnosticStatus.WARN), None))
        assert 'rejected' in warn.message
        n = len(g.probe.statuses)
        g.probe.wait_for(lambda: any(s.level == DiagnosticStatus.OK
                                     for s in g.probe.statuses[n:]))


# -- deadline, latest wins, faults ----------------------------------------------------------
def test_deadline_fallback_is_published_in_time_and_late_result_dropped():
    slow = FaultInjection(solve_delay=1.5)
    with graph(faults=slow, overrides={'node.deadline_fraction': 0.05}) as g:   # 40 ms
        g.set_walking(step_length=0.3)                 # not cached: needs the (slow) worker
        t0 = time.monotonic()
        stamp = g.send(estimate(stamp=(7, 0)))
        out = g.probe.output_for(stamp)
        elapsed = time.monotonic() - t0
        assert elapsed < 0.5, elapsed                # the 40 ms deadline, not the 1.5 s solve
        # Nothing cached and no offset for these walking parameters yet: μ.
        assert out.pose.pose.position.z == MU
        d = g.diag()
        assert d['deadline_misses'] == 1 and d['fallbacks'] == 1 and d['fallback.mu'] == 1
        g.wait_counter('late_results', 1, timeout=5.0)
        time.sleep(0.2)
        assert g.probe.stamps().count(stamp) == 1     # the late full result never went out
        # Its curve is cached, so the next estimate is answered at once, corrected.
        out = g.probe.output_for(g.send(estimate(stamp=(8, 0))))
        assert out.pose.pose.position.z > MU
        assert g.diag()['deadline_misses'] == 1


def test_tiny_deadline_with_real_solves_gives_fallbacks():
    """2 ms: no full solve with new walking parameters fits; every estimate still answered.

    The solves are real, held back 50 ms each: a 0.2 s gait's full solve alone can take
    less than 2 ms on an idle machine.
    """
    with graph(faults=FaultInjection(solve_delay=0.05),
               overrides={'node.deadline_fraction': 0.01, 'walking.step_duration': 0.2,
                          'node.warm_up_sigma': 0.0}) as g:
        for i, step in enumerate((0.30, 0.31, 0.32)):
            g.set_walking(step_length=step, step_duration=0.2)
            out = g.probe.output_for(g.send(estimate(stamp=(20 + i, 0))))
            assert_finite(out)
            assert out.pose.pose.position.z == MU
        d = g.diag()
        assert d['deadline_misses'] == 3 and d['fallbacks'] == 3 and d['published'] == 3
        # A late result is discarded; an answered estimate still queued may be replaced
        # by a newer one before the worker gets to it.
        g.wait_counter('late_results', 1)
        time.sleep(0.1)
        assert len(g.probe.stamps()) == 3


def test_latest_input_wins_and_superseded_is_counted():
    slow = FaultInjection(solve_delay=0.2)
    with graph(faults=slow, overrides={'node.deadline_fraction': 1.0}) as g:   # 800 ms
        g.set_walking(step_length=0.3)
        first = g.send(estimate(stamp=(1, 0)))
        time.sleep(0.05)                        # the worker is now busy with the first
        second = g.send(estimate(stamp=(2, 0)))
        g.wait_counter('estimates', 2)
        third = g.send(estimate(stamp=(3, 0)))  # replaces the queued second
        g.wait_counter('superseded', 1)
        out1 = g.probe.output_for(first)
        out3 = g.probe.output_for(third)
        assert out1.pose.pose.position.z > MU and out3.pose.pose.position.z > MU
        time.sleep(0.4)
        assert g.probe.stamps() == [first, third]
        assert second not in g.probe.stamps()
        d = g.diag()
        assert d['superseded'] == 1 and d['deadline_misses'] == 0 and d['published'] == 2


def test_cache_answer_supersedes_a_slower_older_estimate():
    """An older estimate still being simulated must not be published after a newer one."""
    slow = FaultInjection(solve_delay=0.3)
    with graph(faults=slow, overrides={'node.deadline_fraction': 1.0}) as g:
        g.set_walking(step_length=0.3)
        old = g.send(estimate(stamp=(1, 0)))
        g.wait_counter('estimates', 1)
        g.set_walking(step_length=0.35)         # back to the cached defaults
        new = g.send(estimate(stamp=(2, 0)))
        g.probe.output_for(new)
        g.wait_counter('superseded', 1)
        time.sleep(0.5)
        assert g.probe.stamps() == [new]
        assert old not in g.probe.stamps()


def test_worker_fault_publishes_fallback_and_restarts_worker():
    faulty = FaultInjection(fault_every=2)       # the 2nd full solve raises
    with graph(faults=faulty, overrides={'node.diagnostics_period': 0.1}) as g:
        g.set_walking(step_length=0.30)
        out = g.probe.output_for(g.send(estimate(stamp=(1, 0))))
        assert out.pose.pose.position.z > MU
        worker = g.node.dispatcher.worker
        g.set_walking(step_length=0.31)
        n = len(g.probe.statuses)     # before the fault: its report may come at any time
        t0 = time.monotonic()
        out = g.probe.output_for(g.send(estimate(stamp=(2, 0))))
        assert time.monotonic() - t0 < 0.6            # at the fault, not at the deadline
        assert out.pose.pose.position.z == MU         # fallback: nothing known for 0.31
        d = g.diag()
        assert d['worker_faults'] == 1 and d['worker_restarts'] == 1
        assert d['fallbacks'] == 1 and 'InjectedFault' in d['last_fault']
        error = g.probe.wait_for(lambda: next((s for s in g.probe.statuses[n:]
                                               if s.level == DiagnosticStatus.ERROR), None))
        assert 'fault' in error.message
        # The restarted worker serves the next full solve.
        g.set_walking(step_length=0.32)
        out = g.probe.output_for(g.send(estimate(stamp=(3, 0))))
        assert out.pose.pose.position.z > MU
        assert g.node.dispatcher.worker is not worker and g.node.dispatcher.worker_alive
        assert g.diag()['worker_alive'] is True


# -- executor responsiveness ----------------------------------------------------------------
def _rate_and_gaps(ticks, t0, t1):
    window = [t for t in ticks if t0 <= t <= t1]
    gaps = [b - a for a, b in zip(window, window[1:])]
    return len(gaps) / (t1 - t0), max(gaps)


def _start_ticking(g, period):
    ticks = []
    timer = g.node.create_timer(period, lambda: ticks.append(time.monotonic()))
    g.node_executor.wake()
    time.sleep(0.6)
    now = time.monotonic()
    idle_rate, _ = _rate_and_gaps(ticks, now - 0.5, now)
    return ticks, timer, idle_rate


def test_timer_in_the_same_executor_keeps_its_rate_during_solves():
    """Real simulations on the worker; a 100 Hz timer of the node's executor keeps up.

    If executor callbacks waited for the solves, the timer would lose the ticks
    of the whole simulated time (a third or more of the window); it loses at most
    a quarter. Compared with its own idle rate, so that load from other processes
    on the machine does not decide the outcome.
    """
    period = 0.01
    # A fine grid makes every solve long (tens of ms), so simulations fill the window
    # however fast the kernels get.
    with graph(overrides={'solver.grid_points': 1281}) as g:
        ticks, timer, idle_rate = _start_ticking(g, period)
        start = g.diag()
        t_start = time.monotonic()
        for i in range(16):                      # each new step length: a full simulation
            g.set_walking(step_length=round(0.252 + 0.01 * i, 4))
            g.probe.output_for(g.send(estimate(stamp=(100 + i, 0))))
        t_end = time.monotonic()
        timer.cancel()
        end = g.diag()
        assert end['simulations'] - start['simulations'] == 16
        assert end['deadline_misses'] == start['deadline_misses']
        busy = end['simulation_s_total'] - start['simulation_s_total']
        rate, max_gap = _rate_and_gaps(ticks, t_start, t_end)
        assert busy > 0.3 * (t_end - t_start), (busy, t_end - t_start)
        assert rate > 0.75 * idle_rate, (rate, idle_rate)
        assert max_gap < 0.1, max_gap


def test_executor_is_not_blocked_while_the_worker_is_busy():
    """A solve that takes a second (test hook): the executor's timer does not stall."""
    period = 0.01
    request = GetParameters.Request(names=['walking.step_length'])
    service = '/ground_height_corrector/get_parameters'
    with graph(faults=FaultInjection(solve_delay=1.0)) as g:
        ticks, timer, idle_rate = _start_ticking(g, period)
        g.set_walking(step_length=0.3)
        call_service(g, GetParameters, service, request)        # discovered beforehand
        g.send(estimate(stamp=(1, 0)))
        g.wait_counter('estimates', 1)
        t_start = time.monotonic()
        # The parameter services are executor callbacks too: answered during the solve.
        got = call_service(g, GetParameters, service, request, timeout=0.3)
        assert got.values[0].double_value == 0.3
        time.sleep(max(0.0, t_start + 0.7 - time.monotonic()))
        t_end = time.monotonic()
        assert g.node.dispatcher.busy             # still solving the estimate
        timer.cancel()
        rate, max_gap = _rate_and_gaps(ticks, t_start, t_end)
        assert rate > 0.75 * idle_rate and max_gap < 0.1, (rate, idle_rate, max_gap)


def test_subscriptions_have_no_qos_event_handlers():
    """No subscription event handlers: they stall a multi-threaded executor (ros/events.py).

    With one, rcl_wait returns at once while a message waits for a pool thread, and
    the spin thread's loop keeps that thread from the GIL (bench item 4: publish ->
    estimate callback p99 1.5 s instead of 1 ms).
    """
    with graph() as g:
        handlers = [w for w in g.node.waitables if isinstance(w, EventHandler)
                    and isinstance(w.event_type, QoSSubscriptionEventType)]
        assert handlers == []
        # estimates, walking, touchdowns, robot_state (prediction auto)
        assert len(list(g.node.subscriptions)) == 4


def test_estimate_before_any_walking_parameters_uses_the_defaults():
    with graph() as g:
        out = g.probe.output_for(g.send(estimate(stamp=(3, 0))))
        assert out.pose.pose.position.z > MU
        d = g.diag()
        assert d['default_walking'] == 1
        assert 'step_length=0.35' in d['walking']
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        g.probe.output_for(g.send(estimate(stamp=(4, 0))))
        assert g.diag()['default_walking'] == 1


# -- K table ----------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def table_file(tmp_path_factory):
    """Build a two-gait K table (s 0.33 and 0.37 m) for the default model, σ 10 mm."""
    import numpy as np

    from ground_height_corrector import table as ktable
    from ground_height_corrector.model.params import load_config
    path = str(tmp_path_factory.mktemp('table') / 'k.npz')
    ktable.build(load_config(), {'step_length': np.array([0.33, 0.37]),
                                 'step_duration': np.array([0.8]),
                                 'swing_height': np.array([0.03])}, (0.01, 0.01),
                 processes=1).save(path)
    return path


def test_a_new_gait_inside_the_table_is_answered_from_it_then_from_the_cache(table_file):
    with graph(overrides={'solver.table_file': table_file}) as g:
        g.set_walking(step_length=0.345, step_duration=0.8, swing_height=0.03)
        first = g.probe.output_for(g.send(estimate(stamp=(30, 0))))
        d = g.diag()
        assert d['last_source'] == 'table' and d['answers.table'] == 1
        assert d['solve_ms_last'] < 50.0, d['solve_ms_last']   # no simulation before it
        assert d['deadline_misses'] == 0 and d['table_refines'] == 0
        assert MU < first.pose.pose.position.z < MU + 3 * SIGMA
        # The gait again: from the table, and now (a gait the robot keeps) refined.
        again = g.probe.output_for(g.send(estimate(stamp=(31, 0))))
        assert g.diag()['answers.table'] == 2
        g.wait_counter('table_refines', 1)            # the worker solved it exactly meanwhile
        second = g.probe.output_for(g.send(estimate(stamp=(32, 0))))
        d = g.diag()
        assert d['last_source'] == 'cache' and d['answers.table'] == 2
        assert g.probe.stamps().count((31, 0)) == 1   # the refinement was not published
        assert again.pose.pose.position.z == first.pose.pose.position.z
        assert second.pose.pose.position.z == pytest.approx(first.pose.pose.position.z,
                                                            abs=5e-4)
        # Outside the table: the worker's exact solve, as without a table.
        g.set_walking(step_length=0.40)
        g.probe.output_for(g.send(estimate(stamp=(33, 0))))
        assert g.diag()['last_source'] == 'simulated'


def test_an_unusable_table_stops_the_start_or_only_warns(tmp_path):
    from ground_height_corrector.node import StartupError
    missing = str(tmp_path / 'none.npz')
    with pytest.raises(StartupError, match='no such file'):
        with graph(overrides={'solver.table_file': missing}):
            pass
    with graph(overrides={'solver.table_file': missing, 'solver.table_required': False}) as g:
        assert g.node.dispatcher.solver.table is None
        g.set_walking(step_length=0.345)
        g.probe.output_for(g.send(estimate(stamp=(40, 0))))
        assert g.diag()['last_source'] == 'simulated'
