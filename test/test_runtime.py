"""The node's ROS-free parts: answer policy, dispatcher (mailbox, deadlines, worker), stats.

A fake solver (its full solves block until the test releases them) and a fake
clock drive the dispatcher; no ROS, no numba. The same rules are checked through
real topics in ``test_node_inprocess.py``.
"""

import math
import threading
import time

import numpy as np
import pytest

from ground_height_corrector import checks
from ground_height_corrector.model.params import ConfigError, load_config
from ground_height_corrector.runtime.dispatch import Dispatcher, Refinement
from ground_height_corrector.runtime.faults import FaultInjection, InjectedFault
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.policy import Answer, AnswerPolicy, risk_of
from ground_height_corrector.sensor_model import Correction
from ground_height_corrector.runtime.stats import Stats
from ground_height_corrector.optimize import Optimum
from ground_height_corrector.solver import KCurve, Solution, walking_key

CONFIG = load_config()
WALK = CONFIG.walking
OTHER = CONFIG.replace(walking={'step_length': 0.3}).walking
OFFSET = 0.001          # [m] what the fake solver adds to μ
WAIT = 5.0              # [s] bound of every wait on the worker thread


class FakeClock:
    """Time that moves only when the test says so."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def curve(k):
    z = np.linspace(-0.01, 0.01, 5)
    return KCurve(walking_key(WALK), z, np.full_like(z, k), {}, {})


class FakeSolver:
    """The Solver calls the dispatcher and policy use; full solves wait for ``release``."""

    def __init__(self, cached=(), falls=(), fallback_raises=False, cached_k=0.1, table=()):
        self.config = CONFIG
        self.cache_size = 2
        self.cached = {walking_key(w) for w in cached}
        self.table = {walking_key(w) for w in table}        # gaits inside the fake K table
        self.falls = {walking_key(w) for w in falls}
        self.fallback_raises = fallback_raises
        self.cached_k = cached_k
        self.release = threading.Semaphore(0)
        self.started = threading.Semaphore(0)
        self.solves = []
        self.distributions = []
        self.scenarios = []

    def _solution(self, mu, sigma, source, k=0.1):
        return Solution(mu, sigma, mu + OFFSET, OFFSET, source, 5 if source == 'simulated' else 0,
                        0.5, curve(k))

    def prepare(self):
        pass

    def scenario(self, walking):
        self.scenarios.append(walking_key(walking))
        if walking_key(walking) in self.falls:
            raise RuntimeError('no periodic gait')

    def solve(self, mu, sigma, walking, distribution=None):
        self.solves.append(mu)
        self.distributions.append(distribution)
        self.started.release()
        assert self.release.acquire(timeout=WAIT), 'the test never released the solve'
        self.cached.add(walking_key(walking))
        return self._solution(mu, sigma, 'simulated')

    def solve_cached(self, mu, sigma, walking, distribution=None):
        if walking_key(walking) in self.cached:
            self.distributions.append(distribution)
            return self._solution(mu, sigma, 'cache', self.cached_k)
        return None

    def solve_table(self, mu, sigma, walking):
        if walking_key(walking) in self.table:
            return Solution(mu, sigma, mu + 2 * OFFSET, 2 * OFFSET, 'table', 0, 0.05, curve(0.1))
        return None

    def fallback(self, mu, sigma, walking, distribution=None):
        if self.fallback_raises:
            raise ValueError('broken fallback')
        return (self.solve_cached(mu, sigma, walking, distribution)
                or Solution(mu, sigma, mu, 0.0, 'mu', 0, 0.01))


class Harness:
    """A dispatcher over a fake solver; records what it emits and schedules."""

    def __init__(self, solver=None, deadline=0.4, **kwargs):
        self.solver = FakeSolver() if solver is None else solver
        self.clock = FakeClock()
        self.deadline = deadline
        self.emitted = []              # (mu, z_exp, source)
        self.scheduled = []
        self.warnings = []
        self.stats = Stats()
        log = Log(warning=self.warnings.append, error=self.warnings.append,
                  count=self.stats.add, clock=self.clock)
        self.dispatcher = Dispatcher(self.solver, self.emit, clock=self.clock,
                                     stats=self.stats, log=log,
                                     schedule=self.scheduled.append, **kwargs)
        self.dispatcher.start(lambda: None)
        assert self.dispatcher.wait_ready(WAIT)
        self.cond = threading.Condition()

    def emit(self, request, answer):
        with self.cond:
            self.emitted.append((request.mu, answer.z_exp, answer.source))
            self.cond.notify_all()
        return True

    def submit(self, mu, walking=WALK, sigma=0.01, passthrough=False):
        arrival = self.clock()
        return self.dispatcher.submit(None, mu, sigma, walking, arrival,
                                      arrival + self.deadline, passthrough)

    def wait_emitted(self, n):
        end = time.monotonic() + WAIT
        with self.cond:
            while len(self.emitted) < n:
                assert self.cond.wait(max(0.0, end - time.monotonic())), self.emitted
        return list(self.emitted)

    def counts(self):
        return self.stats.snapshot()


# -- answer policy ----------------------------------------------------------------------------
def test_policy_order_cached_then_falls_then_worker():
    solver = FakeSolver(cached=[WALK], falls=[OTHER])
    policy = AnswerPolicy(solver)
    cached = policy.immediate(0.1, 0.01, WALK)
    assert cached == Answer(0.1 + OFFSET, OFFSET, 'cache', 0.5)
    assert policy.immediate(0.1, 0.01, OTHER) is None         # not known to fall yet
    assert 'no periodic gait' in policy.gait_falls(OTHER)
    known = policy.immediate(0.1, 0.01, OTHER)                # remembered: μ at once
    assert (known.z_exp, known.source, known.gait_falls) == (0.1, 'gait_falls', True)
    assert 'falls on flat ground' in known.warning[1]
    assert solver.scenarios == [walking_key(OTHER)]           # not built again


def test_policy_remembers_as_many_falling_gaits_as_curves():
    gaits = [CONFIG.replace(walking={'step_length': s}).walking for s in (0.2, 0.25, 0.3)]
    policy = AnswerPolicy(FakeSolver(falls=gaits))
    for walking in gaits:
        assert policy.gait_falls(walking) is not None
    assert policy.known_falls(gaits[0]) is None and policy.known_falls(gaits[2]) is not None


def test_policy_all_falls_curve_answers_mu():
    policy = AnswerPolicy(FakeSolver(cached=[WALK], cached_k=CONFIG.indicator.fall_penalty))
    answer = policy.immediate(0.1, 0.01, WALK)
    assert (answer.z_exp, answer.offset, answer.source) == (0.1, 0.0, 'all_falls')
    assert answer.gait_falls and 'every simulated run falls' in answer.warning[1]
    fallback = policy.fallback(0.1, 0.01, WALK, 'deadline missed')
    assert (fallback.z_exp, fallback.source, fallback.fallback) == (0.1, 'fallback_mu', 'mu')


def test_policy_fallback_chain_and_non_finite_guard():
    policy = AnswerPolicy(FakeSolver(cached=[WALK]))
    cached = policy.fallback(0.1, 0.01, WALK, 'deadline missed')
    assert (cached.source, cached.fallback, cached.z_exp) == ('fallback_cache', 'cache',
                                                              0.1 + OFFSET)
    assert cached.warning[0] == 'fallback.deadline missed'
    nothing = policy.fallback(0.1, 0.01, OTHER, 'worker fault')
    assert (nothing.source, nothing.z_exp) == ('fallback_mu', 0.1)
    for bad in (math.nan, math.inf):
        guarded, why = policy.guard(0.1, Answer(bad, 0.0, 'cache', 1.0))
        assert (guarded.z_exp, guarded.offset, guarded.source) == (0.1, 0.0, 'mu') and why
    assert policy.guard(0.1, cached) == (cached, None)


# -- dispatcher: mailbox and ordering ---------------------------------------------------------
def test_cached_and_passthrough_are_answered_without_the_worker(harness):
    h = harness(solver=FakeSolver(cached=[WALK]))
    h.submit(0.1)
    h.submit(0.2, passthrough=True)
    assert h.emitted == [(0.1, 0.1 + OFFSET, 'cache'), (0.2, 0.2, 'passthrough')]
    assert h.solver.solves == [] and h.dispatcher.next_deadline() is None
    counts = h.counts()
    assert counts['published'] == 2 and counts['answers.cache'] == 1


def test_latest_wins_a_newer_estimate_replaces_the_queued_one(harness):
    h = harness()
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)            # the worker solves the first
    h.submit(0.2, OTHER)                                      # queued
    h.submit(0.3, OTHER)                                      # replaces the queued one
    assert h.counts()['superseded'] == 1
    h.solver.release.release()
    assert h.solver.started.acquire(timeout=WAIT)
    h.solver.release.release()
    assert [e[0] for e in h.wait_emitted(2)] == [0.1, 0.3]
    assert h.solver.solves == [0.1, 0.3]


def test_an_answer_supersedes_older_estimates_still_waiting(harness):
    h = harness(solver=FakeSolver(cached=[WALK]))
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)
    h.submit(0.2, WALK)                                       # cached: answered at once
    assert h.emitted == [(0.2, 0.2 + OFFSET, 'cache')]
    h.solver.release.release()                                # the older result comes late
    time.sleep(0.05)
    assert h.emitted == [(0.2, 0.2 + OFFSET, 'cache')] and h.counts()['superseded'] == 1


def test_a_correction_is_planned_with_and_the_offset_is_reported_from_the_perceived_mu(
        harness):
    """The sensor model's (μ + b, c σ, p) reach the solver; the offset is z_exp − μ."""
    h = harness(solver=FakeSolver(cached=[WALK]))
    shape = object()                      # stands for a learned Empirical p
    arrival = h.clock()
    h.dispatcher.submit(None, 0.1, 0.01, WALK, arrival, arrival + 0.4,
                        correction=Correction(0.103, 0.02, shape, 'empirical'))
    assert h.emitted == [(0.103, 0.103 + OFFSET, 'cache')]
    assert h.solver.distributions == [shape]
    z_exp, offset, _ = h.stats.last_answer
    assert math.isclose(offset, z_exp - 0.1) and math.isclose(offset, 0.003 + OFFSET)
    # A model still waiting for touchdowns changes nothing.
    h.dispatcher.submit(None, 0.2, 0.01, WALK, arrival, arrival + 0.4,
                        correction=Correction(0.2, 0.01, None, 'waiting'))
    assert h.emitted[-1] == (0.2, 0.2 + OFFSET, 'cache')
    assert math.isclose(h.stats.last_answer[1], OFFSET)


def test_the_answer_carries_its_predicted_risk_or_none():
    curve_k = curve(0.1)
    optimum = Optimum(0.1012, 0.0012, 0.4, 0.5, np.zeros(1), np.zeros(1), 0.01, 0.03)
    solution = Solution(0.1, 0.01, 0.1012, 0.0012, 'cache', 0, 0.3, curve_k, optimum)
    answer = AnswerPolicy(FakeSolver()).from_solution(0.1, WALK, solution)
    assert answer.risk == (0.4, 0.5, 0.01, 0.03)
    assert risk_of(Solution(0.1, 0.01, 0.1, 0.0, 'mu', 0, 0.0)) is None


# -- dispatcher: the K table ------------------------------------------------------------------
def test_table_answers_at_once_and_the_free_worker_refines_for_the_cache(harness):
    h = harness(solver=FakeSolver(table=[OTHER]), refinement=Refinement('always'))
    h.submit(0.1, OTHER)
    assert h.emitted == [(0.1, 0.1 + 2 * OFFSET, 'table')]     # at once, from the table
    assert h.solver.started.acquire(timeout=WAIT)              # the worker refines it
    assert h.dispatcher.next_deadline() is None                # answered: no deadline open
    h.submit(0.2, OTHER)                                       # busy: table again, no refine
    h.solver.release.release()
    end = time.monotonic() + WAIT
    while h.counts()['table_refines'] == 0 and time.monotonic() < end:
        time.sleep(0.005)
    h.submit(0.3, OTHER)                                       # refined: from the cache
    assert [e[2] for e in h.emitted] == ['table', 'table', 'cache']
    assert h.solver.solves == [0.1]                            # the refinement, never published
    counts = h.counts()
    assert counts['answers.table'] == 2 and counts['answers.cache'] == 1
    assert counts['table_refines'] == 1 and counts['published'] == 3
    assert counts['superseded'] == 0 and counts['deadline_misses'] == 0


def test_refinement_does_not_delay_an_estimate_answered_from_the_table(harness):
    """The worker refines one gait; the next table gait is answered at once meanwhile."""
    inside = CONFIG.replace(walking={'step_length': 0.36}).walking
    outside = CONFIG.replace(walking={'step_length': 0.4}).walking
    h = harness(solver=FakeSolver(table=[OTHER, inside]), refinement=Refinement('always'))
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)              # refining OTHER
    h.submit(0.2, outside)                                     # queued for the worker
    h.submit(0.3, inside)                                      # table, at once; worker busy
    assert h.emitted == [(0.1, 0.1 + 2 * OFFSET, 'table'), (0.3, 0.3 + 2 * OFFSET, 'table')]
    assert h.counts()['superseded'] == 1                       # 0.2: a newer answer went out
    h.solver.release.release()
    assert h.solver.started.acquire(timeout=WAIT)              # then the queued one (cached)
    h.solver.release.release()
    end = time.monotonic() + WAIT
    while len(h.solver.solves) < 2 and time.monotonic() < end:
        time.sleep(0.005)
    assert h.solver.solves == [0.1, 0.2] and len(h.emitted) == 2


def test_mailbox_a_refinement_gives_way_to_newer_estimates():
    """Without a worker taking them: what the one-slot mailbox holds after each submit."""
    gaits = [CONFIG.replace(walking={'step_length': s}).walking for s in (0.31, 0.32, 0.33)]
    outside = CONFIG.replace(walking={'step_length': 0.4}).walking
    emitted = []
    dispatcher = Dispatcher(FakeSolver(table=gaits), lambda r, a: emitted.append(a.source)
                            or True, clock=FakeClock(),            # never started
                            refinement=Refinement('always'))
    first = dispatcher.submit(None, 0.1, 0.01, gaits[0], 100.0, 100.4)
    assert dispatcher._queued is first and first.refine and first.state == 'answered'
    second = dispatcher.submit(None, 0.2, 0.01, gaits[1], 100.0, 100.4)
    assert dispatcher._queued is second                        # the newer gait is refined
    real = dispatcher.submit(None, 0.3, 0.01, outside, 100.0, 100.4)
    assert dispatcher._queued is real and not real.refine     # a real estimate takes the slot
    dispatcher.submit(None, 0.4, 0.01, gaits[2], 100.0, 100.4)
    assert dispatcher._queued is real                          # ... and is not replaced by one
    assert emitted == ['table', 'table', 'table']
    assert dispatcher.stats.snapshot()['superseded'] == 1      # 'real', by the last answer
    assert dispatcher.next_deadline() is None


def test_repeated_refines_a_gait_only_when_the_table_answers_it_again(harness):
    """The default: a footstep plan that changes every step costs no exact solve at all."""
    gaits = [CONFIG.replace(walking={'step_length': s}).walking for s in (0.31, 0.32, 0.33)]
    h = harness(solver=FakeSolver(table=gaits))
    for mu, gait in zip((0.1, 0.2, 0.3), gaits):               # every gait new: no refine
        h.submit(mu, gait)
    assert [e[2] for e in h.emitted] == ['table'] * 3
    assert not h.solver.started.acquire(timeout=0.2) and h.solver.solves == []
    h.submit(0.4, gaits[1])                                     # seen before: refined
    assert h.solver.started.acquire(timeout=WAIT)
    h.solver.release.release()
    end = time.monotonic() + WAIT
    while h.counts()['table_refines'] == 0 and time.monotonic() < end:
        time.sleep(0.005)
    h.submit(0.5, gaits[1])
    assert [e[2] for e in h.emitted] == ['table'] * 4 + ['cache']
    assert h.solver.solves == [0.4] and h.counts()['table_refines'] == 1


def test_refinement_modes_and_memory():
    gaits = [CONFIG.replace(walking={'step_length': s}).walking for s in (0.31, 0.32, 0.33)]
    never, always = Refinement('never'), Refinement('always')
    assert [never.wants(g) for g in gaits * 2] == [False] * 6
    assert [always.wants(g) for g in gaits * 2] == [True] * 6
    short = Refinement('repeated', memory=2)                     # remembers the last two gaits
    assert [short.wants(g) for g in (gaits[0], gaits[1], gaits[2], gaits[0], gaits[2])] == [
        False, False, False, False, True]
    with pytest.raises(ValueError, match='not one of'):
        Refinement('sometimes')


# -- dispatcher: deadlines --------------------------------------------------------------------
def test_deadline_fallback_then_the_late_result_is_dropped(harness):
    h = harness()
    request = h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)
    assert h.dispatcher.next_deadline() == request.deadline == h.scheduled[-1]
    h.clock.now += 0.3
    h.dispatcher.answer_overdue()                             # not due yet
    assert h.emitted == []
    h.clock.now += 0.1
    h.dispatcher.answer_overdue()
    assert h.emitted == [(0.1, 0.1, 'fallback_mu')]
    assert h.dispatcher.next_deadline() is None and h.scheduled[-1] is None
    h.solver.release.release()
    end = time.monotonic() + WAIT
    while h.counts()['late_results'] == 0 and time.monotonic() < end:
        time.sleep(0.005)
    counts = h.counts()
    assert counts['late_results'] == 1 and counts['deadline_misses'] == 1
    assert counts['fallbacks'] == 1 and counts['fallback.mu'] == 1 and len(h.emitted) == 1
    assert any('deadline missed: published the fallback' in w for w in h.warnings)


def test_every_finished_solve_is_reported_before_its_answer_also_a_late_one(harness):
    solved = []
    h = harness(solved=lambda request, solution: solved.append(
        (request.mu, solution.source, len(h.emitted))))
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)
    h.solver.release.release()
    h.wait_emitted(1)
    assert solved == [(0.1, h.emitted[0][2], 0)]       # reported, then answered
    h.submit(0.2, CONFIG.replace(walking={'step_length': 0.25}).walking)
    assert h.solver.started.acquire(timeout=WAIT)
    h.clock.now += 0.5
    h.dispatcher.answer_overdue()                       # the fallback goes out first
    assert h.wait_emitted(2)[1][2].startswith('fallback_')
    h.solver.release.release()
    end = time.monotonic() + WAIT
    while len(solved) < 2 and time.monotonic() < end:
        time.sleep(0.005)
    assert [(mu, n) for mu, _, n in solved] == [(0.1, 0), (0.2, 2)]   # the late one too
    assert len(h.emitted) == 2


def test_an_overdue_estimate_gets_its_fallback_before_a_newer_one_is_queued(harness):
    """A starved executor may submit estimate n + 1 before the deadline timer of n runs.

    Estimate n, already overdue, then gets its fallback (a counted miss) instead of being
    superseded without any answer: submit answers the overdue ones first.
    """
    h = harness(deadline=0.04)
    for i in range(3):                                  # 100 ms apart: each overdue at the next
        h.submit(0.1 * (i + 1), OTHER)
        h.clock.now += 0.1
    counts = h.counts()
    assert counts['superseded'] == 0, counts
    assert counts['deadline_misses'] == 2 and counts['published'] == 2, counts
    assert [e[0] for e in h.emitted] == [0.1, 0.2]


def test_a_result_after_the_deadline_is_answered_as_a_miss(harness):
    """The deadline timer ran late: the late result is not published, the fallback is.

    The solve cached its curve, so the fallback comes from that curve.
    """
    h = harness()
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)
    h.clock.now += 1.0
    h.solver.release.release()
    assert h.wait_emitted(1) == [(0.1, 0.1 + OFFSET, 'fallback_cache')]
    assert h.counts()['deadline_misses'] == 1


# -- dispatcher: worker faults and shutdown ---------------------------------------------------
def test_worker_fault_fallback_and_restart(harness):
    h = harness(before_solve=FaultInjection(fault_every=1))
    first = h.dispatcher.worker
    h.submit(0.1, OTHER)
    assert h.wait_emitted(1) == [(0.1, 0.1, 'fallback_mu')]
    end = time.monotonic() + WAIT
    while h.dispatcher.worker is first and time.monotonic() < end:
        time.sleep(0.005)
    assert h.dispatcher.worker is not first and h.dispatcher.worker_alive
    counts = h.counts()
    assert counts['worker_faults'] == 1 and counts['worker_restarts'] == 1
    assert InjectedFault.__name__ in h.stats.last_fault
    assert any('solver worker failed' in w for w in h.warnings)


def test_a_failing_fallback_still_answers_mu(harness):
    h = harness(solver=FakeSolver(fallback_raises=True))
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)
    h.clock.now += 1.0
    h.dispatcher.answer_overdue()
    assert h.emitted == [(0.1, 0.1, 'fallback_mu')]
    assert h.counts()['callback_errors'] == 1


def test_known_falling_gait_is_answered_by_the_worker_then_at_once(harness):
    h = harness(solver=FakeSolver(falls=[OTHER]))
    h.submit(0.1, OTHER)
    assert h.wait_emitted(1) == [(0.1, 0.1, 'gait_falls')]
    h.submit(0.2, OTHER)
    assert h.emitted[-1] == (0.2, 0.2, 'gait_falls') and h.solver.solves == []
    assert h.counts()['gait_falls'] == 2


def test_close_is_bounded_during_a_solve_and_repeated_calls_do_not_wait_again(harness):
    h = harness()
    h.submit(0.1, OTHER)
    assert h.solver.started.acquire(timeout=WAIT)              # the worker is stuck in it
    t0 = time.monotonic()
    assert not h.dispatcher.close(0.2)
    assert not h.dispatcher.close(5.0)                          # within the first budget
    assert time.monotonic() - t0 < 1.0
    h.solver.release.release()
    h.dispatcher.worker.join(WAIT)
    assert h.dispatcher.close() and h.emitted == []              # stopped: nothing published


def test_stats_report_deltas_and_windows():
    stats = Stats(['rejected.x'])
    stats.add('estimates', 3)
    assert stats.since_report()['estimates'] == 3 and stats.since_report()['estimates'] == 0
    assert stats.snapshot()['rejected.x'] == 0
    stats.answered(0.1, 0.001, 'cache', 2.0, 5.0)
    stats.answered(0.2, 0.002, 'cache', None, 7.0)
    assert stats.solve_ms.count == 1 and stats.latency_ms.percentile(50) == pytest.approx(6.0)
    assert stats.last_answer == (0.2, 0.002, 'cache')
    assert stats.snapshot()['answers.cache'] == 2


# -- the shared value checks ------------------------------------------------------------------
def test_value_checks_shared_by_the_node_and_the_command_line():
    assert checks.height(0.1) is None and checks.height(1e308) is None   # the node: finite
    assert checks.height(math.nan).reason == 'non_finite_height'
    assert checks.height(1e308, '--height', checks.TYPED_HEIGHT_LIMIT).reason == (
        'height_out_of_range')
    assert checks.sigma(-0.01, 0.01).reason == 'negative_variance'
    assert checks.sigma(math.inf, 0.01).reason == 'non_finite_variance'
    assert 'exceeds node.max_variance' in checks.sigma(10.0, 0.01).message
    assert checks.sigma(0.1, 0.01) is None                         # σ² = max_variance
    assert checks.numbers('1, 2', '--seed', int) == (1, 2)
    with pytest.raises(ConfigError, match="'abc' is not an integer"):
        checks.numbers('abc', '--seed', int)
    with pytest.raises(ConfigError, match='must be > 0'):
        checks.grid(-0.05, 0.03, 0.0)
    with pytest.raises(ConfigError, match='is above'):
        checks.grid(0.03, -0.05, 0.001)
    assert checks.grid(-0.05, 0.03, 0.001) == 81


def test_fake_solver_speaks_the_solver_interface():
    """The stand-in takes the arguments the real Solver's methods take, in that order."""
    import inspect
    from ground_height_corrector.solver import Solver
    for name in ('prepare', 'scenario', 'solve', 'solve_cached', 'solve_table', 'fallback'):
        real = list(inspect.signature(getattr(Solver, name)).parameters)
        fake = list(inspect.signature(getattr(FakeSolver, name)).parameters)
        keyword = [p for p in fake if p == 'distribution']     # always passed by name
        fake = [p for p in fake if p not in keyword]
        assert real[:len(fake)] == fake and set(keyword) <= set(real), (name, real, fake)
    assert {'cache_size', 'config'} <= set(vars(FakeSolver()))
