"""The managed node: its transitions through the real lifecycle_msgs services.

In-process (``support.inprocess``): the node and a probe in one rclpy Context,
the probe calling ``~/change_state`` and ``~/get_state``. The transition results
themselves (FAILURE, ERROR, what is logged) are tested without ROS at the end.
"""

import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
import psutil
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from ground_height_corrector.node import GroundHeightCorrector, StartupError
from ground_height_corrector.ros import lifecycle
from ground_height_corrector.ros.diagnostics import INACTIVE_MESSAGE
from ground_height_corrector.runtime.faults import FaultInjection
from support.inprocess import LifecycleClient, graph
from support.messages import MU, estimate

pytestmark = [pytest.mark.ros]

QUIET = 0.5         # [s] longer than any answer of the cached path takes here


def solver_threads():
    return [t for t in threading.enumerate() if t.name == 'ghc-solver' and t.is_alive()]


def wait_subscribed(g):
    end = time.monotonic() + 10.0
    while g.probe.estimates.get_subscription_count() < 1:
        assert time.monotonic() < end, 'the node did not subscribe'
        time.sleep(0.02)


def own_topics(g):
    return {p.topic_name for p in g.node.publishers}


def assert_no_answer(g, stamp):
    time.sleep(QUIET)
    assert stamp not in g.probe.stamps()


def test_every_transition_through_the_services():
    with graph(overrides={'node.autostart': False, 'node.diagnostics_period': 0.1},
               wait_matched=False) as g:
        life = LifecycleClient(g.probe.node)
        assert life.state() == 'unconfigured'
        # Unconfigured: no solver, no worker, no topics of its own.
        assert g.node.dispatcher is None and solver_threads() == []
        assert list(g.node.subscriptions) == [] and g.probe.estimates.get_subscription_count() == 0
        assert not life.change('activate')            # not a transition of this state
        assert life.state() == 'unconfigured'

        assert life.change('configure')
        assert life.state() == 'inactive'
        assert g.node.dispatcher.warm_up_s > 0 and len(solver_threads()) == 1
        wait_subscribed(g)
        # Inactive: an estimate gets no answer and is counted; diagnostics still come.
        stamp = g.send(estimate(stamp=(1, 0)))
        g.wait_counter('inactive_estimates', 1)
        assert_no_answer(g, stamp)
        status = g.probe.wait_for(lambda: next(
            (s for s in reversed(g.probe.statuses)
             if {kv.key: kv.value for kv in s.values}.get('inactive_estimates') == '1'), None))
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == DiagnosticStatus.OK and status.message == INACTIVE_MESSAGE
        assert values['lifecycle_state'] == 'inactive' and values['published'] == '0'

        assert life.change('activate')
        assert life.state() == 'active'
        out = g.probe.output_for(g.send(estimate(stamp=(2, 0))))
        assert out.pose.pose.position.z > MU
        assert g.diag()['last_source'] == 'cache'          # the warm-up curve of configure

        assert life.change('deactivate')
        assert life.state() == 'inactive'
        assert_no_answer(g, g.send(estimate(stamp=(3, 0))))
        assert g.diag()['inactive_estimates'] == 2 and g.diag()['published'] == 1

        # Caches survive deactivate: a new gait solved once stays cached.
        assert life.change('activate')
        g.set_walking(step_length=0.3)
        first = g.probe.output_for(g.send(estimate(stamp=(4, 0))))
        simulations = g.diag()['simulations']
        assert life.change('deactivate') and life.change('activate')
        again = g.probe.output_for(g.send(estimate(stamp=(5, 0))))
        assert again.pose.pose.position.z == first.pose.pose.position.z
        assert g.diag()['simulations'] == simulations and g.diag()['last_source'] == 'cache'

        # Cleanup releases everything: entities, the worker (joined), the caches.
        assert life.change('deactivate') and life.change('cleanup')
        assert life.state() == 'unconfigured'
        assert g.node.dispatcher is None and solver_threads() == []
        assert list(g.node.subscriptions) == [] and list(g.node.timers) == []
        assert not own_topics(g) & {'/corrected_surface', '/diagnostics'}

        # Configured again from the parameters as they are now (step_length 0.3).
        assert life.change('configure') and life.change('activate')
        assert len(solver_threads()) == 1
        wait_subscribed(g)
        out = g.probe.output_for(g.send(estimate(stamp=(6, 0))))
        assert out.pose.pose.position.z == pytest.approx(first.pose.pose.position.z, abs=1e-9)
        assert g.diag()['last_source'] == 'cache'     # warm-up curve of the current gait

        assert life.change('shutdown')
        assert life.state() == 'finalized'
        assert g.node.dispatcher is None and solver_threads() == []
        assert list(g.node.subscriptions) == []


def test_a_failed_configure_returns_failure_and_leaves_nothing_behind():
    with graph(overrides={'node.autostart': False, 'node.output_topic': 'no spaces allowed'},
               wait_matched=False) as g:
        life = LifecycleClient(g.probe.node)
        assert not life.change('configure')
        assert life.state() == 'unconfigured'
        assert 'invalid topic name' in str(g.node.lifecycle.error)
        assert g.node.dispatcher is None and solver_threads() == []
        assert list(g.node.subscriptions) == [] and list(g.node.timers) == []
        assert '/diagnostics' not in own_topics(g)


def test_autostart_raises_the_configure_failure_in_the_constructor():
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(StartupError, match='invalid topic name'):
            GroundHeightCorrector(context=context, parameter_overrides=[
                Parameter('node.output_topic', value='no spaces allowed')])
        assert solver_threads() == []
    finally:
        rclpy.try_shutdown(context=context)


def _wait_busy(g, timeout=2.0):
    # The estimate is counted on arrival; the worker takes it from the mailbox just after.
    end = time.monotonic() + timeout
    while not g.node.dispatcher.busy:
        assert time.monotonic() < end, 'the worker did not start the solve'
        time.sleep(0.005)


def test_transitions_during_a_long_solve_are_bounded():
    """Deactivate and cleanup while the worker is inside a multi-second solve (test hook)."""
    with graph(faults=FaultInjection(solve_delay=1.5)) as g:
        life = LifecycleClient(g.probe.node)
        g.set_walking(step_length=0.3)                 # not cached: the worker solves it
        stamp = g.send(estimate(stamp=(1, 0)))
        g.wait_counter('estimates', 1)
        _wait_busy(g)
        t0 = time.monotonic()
        assert life.change('deactivate')
        assert time.monotonic() - t0 < 0.5             # does not wait for the solve
        # Neither the solve's answer nor the fallback at its deadline (800 ms) goes out.
        time.sleep(2.5)
        assert stamp not in g.probe.stamps()
        d = g.diag()
        assert d['dropped_at_deactivate'] == 1 and d['deadline_misses'] == 0
        assert d['published'] == 0 and d['simulations'] == 1
        # Its curve was cached: after activate the gait is answered at once.
        assert life.change('activate')
        out = g.probe.output_for(g.send(estimate(stamp=(2, 0))))
        assert out.pose.pose.position.z > MU and g.diag()['last_source'] == 'cache'
        # Cleanup during the next long solve joins the worker within its bound.
        g.set_walking(step_length=0.31)
        g.send(estimate(stamp=(3, 0)))
        g.wait_counter('estimates', 3)
        _wait_busy(g)
        t0 = time.monotonic()
        assert life.change('deactivate') and life.change('cleanup')
        assert time.monotonic() - t0 < 1.5
        assert life.state() == 'unconfigured' and solver_threads() == []


def test_repeated_activate_deactivate_cycles_do_not_leak():
    """50 activate/deactivate cycles, each answering an estimate: RSS and threads bounded."""
    process = psutil.Process()
    with graph() as g:
        life = LifecycleClient(g.probe.node)

        def cycle(i):
            assert life.change('deactivate') and life.change('activate')
            g.probe.output_for(g.send(estimate(stamp=(1000 + i, 0))))

        for i in range(10):                           # allocators and DDS warm up first
            cycle(i)
        threads, rss = threading.active_count(), process.memory_info().rss
        for i in range(10, 60):
            cycle(i)
        grown = (process.memory_info().rss - rss) / 2 ** 20
        assert threading.active_count() == threads
        assert grown < 8.0, f'RSS grew by {grown:.1f} MB over 50 cycles'
        d = g.diag()
        assert d['published'] == 60 and d['deadline_misses'] == 0
        assert '/corrected_surface' in own_topics(g)
        # estimates, walking, touchdowns and robot_state (prediction auto); deadline, diagnostics
        assert len(list(g.node.subscriptions)) == 4 and len(list(g.node.timers)) == 2


def test_cleanup_configure_cycles_join_every_worker():
    with graph(overrides={'node.warm_up_sigma': 0.0}) as g:
        life = LifecycleClient(g.probe.node)
        threads = threading.active_count()
        for _ in range(5):
            assert life.change('deactivate') and life.change('cleanup')
            assert solver_threads() == []
            assert life.change('configure') and life.change('activate')
            assert len(solver_threads()) == 1
        assert threading.active_count() == threads
        wait_subscribed(g)
        assert g.probe.output_for(g.send(estimate(stamp=(1, 0)))).pose.pose.position.z > MU


# -- transition results, without ROS ------------------------------------------------------
class FakeNode:
    """Only what Lifecycle.run and autostart use: triggers with given results."""

    def __init__(self, results=()):
        self.results = list(results)

    def trigger_configure(self):
        return self.results.pop(0)

    trigger_activate = trigger_configure


def run_step(exc, autostarting=False):
    logged, undone = [], []
    life = lifecycle.Lifecycle(FakeNode(), logged.append)
    life.autostarting = autostarting

    def step():
        if exc is not None:
            raise exc
    result = life.run('configure', step, undo=lambda: undone.append(True))
    return result, logged, undone, life.error


def test_transition_results_and_logged_reasons():
    result, logged, undone, error = run_step(None)
    assert result == TransitionCallbackReturn.SUCCESS and logged == [] and undone == []
    result, logged, undone, error = run_step(lifecycle.TransitionFailure('bad topic'))
    assert result == TransitionCallbackReturn.FAILURE
    assert logged == ['configure failed: bad topic'] and undone == [True]
    result, logged, undone, error = run_step(KeyError('x'))
    assert result == TransitionCallbackReturn.ERROR
    assert logged == ["configure failed: KeyError: 'x'"] and isinstance(error, KeyError)
    # Autostart: not logged here (the constructor raises it and main logs it once).
    result, logged, _, error = run_step(lifecycle.TransitionFailure('bad'), autostarting=True)
    assert result == TransitionCallbackReturn.FAILURE and logged == []


def test_autostart_raises_the_failing_transitions_error():
    life = lifecycle.Lifecycle(FakeNode([TransitionCallbackReturn.SUCCESS,
                                         TransitionCallbackReturn.FAILURE]), print)
    life.error = None
    with pytest.raises(lifecycle.TransitionFailure, match='activate failed'):
        life.autostart()
    assert not life.autostarting
