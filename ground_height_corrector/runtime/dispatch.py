"""The estimate dispatcher: one answer per estimate, by its deadline, from a worker thread.

The executor thread submits estimates; what the answer policy can answer without
simulating is answered at once, the rest goes to one worker thread (the only thread
that simulates) through a one-slot mailbox: a newer estimate replaces a queued one
(counted as superseded). Each estimate gets at most one answer: the worker's, if it
comes before the deadline, otherwise the fallback, published by
:meth:`Dispatcher.answer_overdue` (the node's deadline timer calls it at
:meth:`Dispatcher.next_deadline`); a late full result is then discarded, its curve
stays cached. An answer supersedes every older estimate still waiting, so answers
go out in estimate order. A worker that raises is replaced by a new one after its
estimate got the fallback.

Prediction (``node.prediction``): 'periodic' is the above. With 'auto' (the default)
and 'state_plan' an estimate with a fresh, valid robot state always goes to the
worker, which runs the look-ahead from that state (no cache can hold its answers;
deadlines and fallbacks as above); one without gets the periodic answer, the reason
counted (``state_fallback.<reason>``) and warned. Under 'auto' a robot that has never
published a state is not warned: its estimates are counted as ``state_absent`` only.

K table: an estimate the policy answers from the table (source ``table``, a gait
inside the solver's table and not cached) may also be queued as a refinement, if the
worker is free (not solving, nothing queued but another refinement) and the
:class:`Refinement` policy wants it: the worker runs the exact solve, whose curve goes
to the cache for the next estimate of that gait; it is never published for this
estimate (counted as ``table_refines``). A newer estimate replaces a queued refinement
without counting it as superseded.

``compute_ms`` of a worker answer is the whole worker solve: the gait check (which
builds the Scenario) included.

No ROS: answers leave through the ``emit`` callback, time comes from ``clock``.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Callable

from ground_height_corrector.model.params import PREDICTIONS, STATE_PREDICTIONS
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.policy import Answer, AnswerPolicy
from ground_height_corrector.runtime.stats import Stats
from ground_height_corrector.solver import Solution, walking_key

JOIN_TIMEOUT = 1.5          # [s] longest wait for the worker in close(), all calls together
DEADLINE_SLACK = 1e-4       # [s] a deadline this close counts as due (timer granularity)
# Why a robot state is not predicted from (robot_state.validate's reasons), for the warning.
STATE_WARNINGS = {
    'missing': 'no robot_state received yet',
    'no_plan': 'robot state without stance_plan and other_plan (the look-ahead walks the plan)',
    'non_finite': 'robot state with a non-finite value',
    'plan_incomplete': 'robot state with only one of stance_plan, other_plan',
    'tilt': 'robot state tilted beyond falls.phi_limit (fallen)',
    'diverged': 'robot state beyond falls.max_vertical_offset or falls.max_pitch_rate',
    'phase_out_of_range': 'robot state phase outside [0, step_duration)',
    'height_out_of_range': 'robot state foothold height beyond solver.max_half_width',
    'stance_foot': 'robot state with an unknown stance foot',
    'stale': 'robot state older than node.robot_state_max_age',
    'future_stamp': 'robot state stamped more than node.robot_state_max_age ahead',
}


@dataclasses.dataclass(eq=False)
class Request:
    """One accepted estimate on its way to an answer.

    ``mu``, ``sigma`` and ``distribution`` are what the solver plans with: the perceived
    (μ, σ), or the sensor model's correction of them (then ``perceived`` is the μ the
    offset is reported against and a non-finite answer falls back to).
    """

    seq: int
    payload: object                 # what ``emit`` needs to build the output (the message)
    mu: float
    sigma: float
    walking: object                 # params.WalkingParams current at arrival
    arrival: float                  # clock() at the subscription callback
    deadline: float                 # clock() by which an answer must be out
    state: str = 'pending'          # 'pending', 'answered', 'fallback', 'superseded', 'dropped'
    refine: bool = False            # answered from the K table; the worker solves it exactly
    distribution: object = None     # a learned p of the error (None: the configured family)
    perceived: float | None = None  # μ as perceived, if ``mu`` is corrected
    robot_state: object = None      # the valid RobotState the look-ahead starts from

    @property
    def mu_perceived(self) -> float:
        """μ as perceived (the height a passthrough or a non-finite answer publishes)."""
        return self.mu if self.perceived is None else self.perceived


class Refinement:
    """Which table answers are worth an exact solve for the cache (``solver.table_refine``).

    ``repeated`` (the default): a gait answered from the table before, among the last
    ``memory`` gaits so answered. A robot that keeps a gait gets the exact curve from its
    third estimate on; one whose footstep plan changes every step (where the exact solve
    would be used by no later estimate) costs no simulation at all. ``always``: every
    table answer (the exact curve from the second estimate of a gait on, a full solve of
    CPU per estimate when gaits never repeat). ``never``: the table alone.
    """

    MODES = ('repeated', 'always', 'never')

    def __init__(self, mode: str = 'repeated', memory: int = 64):
        if mode not in self.MODES:
            raise ValueError(f'table refinement {mode!r} is not one of {list(self.MODES)}')
        self.mode = mode
        self.memory = memory
        self._seen: dict[tuple, None] = {}         # insertion-ordered: oldest first

    def wants(self, walking) -> bool:
        """Note a table answer for ``walking``; True if it should be refined."""
        if self.mode != 'repeated':
            return self.mode == 'always'
        key = walking_key(walking)
        if key in self._seen:
            return True
        self._seen[key] = None
        if len(self._seen) > self.memory:
            del self._seen[next(iter(self._seen))]
        return False


class Dispatcher:
    """Mailbox, deadlines and the worker thread between the executor and the solver.

    ``emit(request, answer) -> bool`` sends an answer out (False: it could not be
    sent) and is called with the dispatcher's lock held, so answers leave in order.
    ``schedule(deadline or None)`` is told, also under the lock, when the earliest
    open deadline may have changed. ``before_solve(n, stop) -> bool`` (a test hook)
    runs before the n-th full solve; False means stopped. ``refinement`` decides which
    table answers the free worker refines (default: :class:`Refinement` ``repeated``).
    ``solved(request, solution)`` is told, under the lock and before the request is
    answered, of every solve the worker finished (its curve is in the cache then): with
    the answers it gives the order of the worker's solves, which an offline replay needs
    to rebuild the cache history.
    """

    def __init__(self, solver, emit: Callable[[Request, Answer], bool], *,
                 clock: Callable[[], float] = time.monotonic, stats: Stats | None = None,
                 log: Log | None = None,
                 schedule: Callable[[float | None], None] | None = None,
                 before_solve: Callable[[int, threading.Event], bool] | None = None,
                 refinement: Refinement | None = None,
                 solved: Callable[[Request, Solution], None] | None = None,
                 prediction: str = 'periodic', state_max_age: float | None = None,
                 answered: Callable[[Request, Answer], None] | None = None):
        if prediction not in PREDICTIONS:
            raise ValueError(f'prediction must be one of {PREDICTIONS}')
        self.solver = solver
        self.refinement = Refinement() if refinement is None else refinement
        self.prediction = prediction
        self.state_max_age = state_max_age
        self.policy = AnswerPolicy(solver)
        self.clock = clock
        self.stats = Stats() if stats is None else stats
        self.log = Log(count=self.stats.add) if log is None else log
        self._emit = emit
        self._schedule = schedule
        self._before_solve = before_solve
        self._solved = solved
        self._answered = answered       # after an answer left and was counted
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._worker: threading.Thread | None = None
        self._queued: Request | None = None
        self._active: Request | None = None
        self._seq = 0
        self._full_solves = 0
        self._close_end: float | None = None
        self.startup_error: BaseException | None = None
        self.warm_up_s = float('nan')

    # -- state, for the node and the diagnostics ------------------------------------------
    @property
    def worker(self) -> threading.Thread | None:
        """The current worker thread (a new one after each fault)."""
        return self._worker

    @property
    def worker_alive(self) -> bool:
        """True while a worker thread runs."""
        worker = self._worker
        return worker is not None and worker.is_alive()

    @property
    def busy(self) -> bool:
        """True while the worker is solving an estimate."""
        return self._active is not None

    @property
    def stopped(self) -> bool:
        """True once :meth:`close` was called."""
        return self._stop.is_set()

    def next_deadline(self) -> float | None:
        """Return the earliest deadline of an estimate still waiting for its answer."""
        with self._lock:
            return self._next_deadline_locked()

    def _next_deadline_locked(self) -> float | None:
        pending = [r.deadline for r in (self._active, self._queued)
                   if r is not None and r.state == 'pending']
        return min(pending) if pending else None

    # -- start-up -------------------------------------------------------------------------
    def start(self, warm_up: Callable[[], None]) -> None:
        """Start the worker; it runs ``warm_up`` first (see :meth:`wait_ready`)."""
        self._start_worker(warm_up)

    def wait_ready(self, timeout: float) -> bool:
        """Wait for the warm-up to end (``startup_error`` is set if it failed)."""
        return self._ready.wait(timeout)

    def _start_worker(self, warm_up: Callable[[], None] | None = None) -> None:
        thread = threading.Thread(target=self._worker_main, args=(warm_up,),
                                  name='ghc-solver', daemon=True)
        self._worker = thread
        thread.start()

    # -- the executor's side --------------------------------------------------------------
    def submit(self, payload, mu: float, sigma: float, walking, arrival: float,
               deadline: float, passthrough: bool = False, correction=None,
               robot_state=None) -> Request:
        """Answer an accepted estimate now, or queue it for the worker; return its request.

        ``passthrough``: answer μ unchanged (the input check found no usable σ).
        ``correction``: the sensor model's p for it (``sensor_model.Correction``: μ, σ,
        distribution, mode), planned with instead of (μ, σ) while its mode is in use.
        ``robot_state``: the newest robot state (predictions 'auto', 'state_plan'): a
        valid one sends the estimate to the worker, which looks ahead from it; a missing,
        stale or implausible one gets the periodic answer, counted as
        ``state_fallback.<reason>``.
        """
        with self._lock:
            # A starved executor may run this before the deadline timer: an estimate whose
            # deadline has passed gets its fallback first, instead of being superseded.
            self._answer_overdue_locked(arrival)
            self._seq += 1
            request = Request(self._seq, payload, mu, sigma, walking, arrival, deadline)
            if passthrough:
                self._answer_locked(request, self.policy.passthrough(mu))
                return request
            if correction is not None and correction.mode in ('bias_scale', 'empirical'):
                request.perceived = mu
                request.mu, request.sigma = correction.mu, correction.sigma
                request.distribution = correction.distribution
        if self.prediction in STATE_PREDICTIONS:
            request.robot_state = self._usable_state(robot_state, request, arrival)
        try:
            answer = None if request.robot_state is not None else self.policy.immediate(
                request.mu, request.sigma, walking, request.distribution)
        except Exception as exc:  # noqa: BLE001 - let the worker (and its fault path) answer
            self.log.unexpected('cached answer', exc)
            answer = None
        with self._lock:
            if answer is not None:
                self._answer_locked(request, answer)
                if answer.source == 'table':
                    self._refine_locked(request)
                return request
            if self._queued is not None and self._queued.state == 'pending':
                self._queued.state = 'superseded'
                self.stats.add('superseded')
            self._queued = request
            self._wake.notify()
            self._rearm_locked()
        return request

    def _usable_state(self, state, request: Request, now: float):
        """Return ``state`` if K can start from it for ``request``, else None (counted, warned)."""
        try:
            reason = self.solver.validate_state(state, request.walking, now, self.state_max_age)
        except Exception as exc:  # noqa: BLE001 - a state must never stop an answer
            self.log.unexpected('robot state check', exc)
            reason = 'non_finite'
        if reason is None:
            return state
        if reason == 'missing' and self.prediction == 'auto':
            # A robot that publishes no state is served periodically, as configured.
            self.stats.add('state_absent')
            return None
        self.stats.add(f'state_fallback.{reason}')
        self.log.warn(f'state_fallback.{reason}', STATE_WARNINGS.get(
            reason, f'robot state not usable ({reason})') + '; answering from the periodic gait')
        return None

    def _refine_locked(self, request: Request) -> None:
        """Queue an estimate answered from the table for the exact solve, if the worker is free."""
        queued = self._queued
        if not self.refinement.wants(request.walking):
            return
        if self._active is None and (queued is None or queued.refine):
            request.refine = True
            self._queued = request
            self._wake.notify()

    def answer_overdue(self, now: float | None = None) -> None:
        """Publish the fallback of every waiting estimate whose deadline has passed."""
        with self._lock:
            self._answer_overdue_locked(self.clock() if now is None else now)
            self._rearm_locked()

    def _answer_overdue_locked(self, now: float) -> None:
        for request in sorted((r for r in (self._active, self._queued)
                               if r is not None and r.state == 'pending'
                               and now >= r.deadline - DEADLINE_SLACK), key=lambda r: r.seq):
            if request.state != 'pending':
                continue
            self.stats.add('deadline_misses')
            self._answer_fallback_locked(request, 'deadline missed')

    def drop_pending(self) -> int:
        """Give up every estimate still waiting (the node stops answering); return how many.

        A solve in progress runs to its end and its curve is cached, but nothing is
        published for it; the deadline timer is cancelled.
        """
        with self._lock:
            dropped = 0
            for request in (self._active, self._queued):
                if request is not None and request.state == 'pending':
                    request.state = 'dropped'
                    dropped += 1
            self._queued = None
            self._rearm_locked()
        return dropped

    def _rearm_locked(self) -> None:
        if self._schedule is not None:
            self._schedule(self._next_deadline_locked())

    # -- answers --------------------------------------------------------------------------
    def _answer_locked(self, request: Request, answer: Answer, fallback: bool = False) -> None:
        """Send the one answer of ``request`` (caller holds the lock)."""
        if answer.gait_falls:
            self.stats.add('gait_falls')
        if answer.fallback is not None:
            self.stats.add('fallbacks')
            self.stats.add(f'fallback.{answer.fallback}')
        if request.perceived is not None:       # the offset the planner sees: from μ
            answer = dataclasses.replace(answer, offset=answer.z_exp - request.perceived)
        answer, problem = self.policy.guard(request.mu_perceived, answer)
        if problem is not None:
            self.stats.add('non_finite_results')
            self.log.error('non_finite_result', problem)
        request.state = 'fallback' if fallback else 'answered'
        # An answer supersedes every older estimate still waiting: outputs stay in order.
        for other in (self._active, self._queued):
            if other is not None and other.seq < request.seq and other.state == 'pending':
                other.state = 'superseded'
                self.stats.add('superseded')
        if self._emit(request, answer):
            self.stats.answered(answer.z_exp, answer.offset, answer.source, answer.compute_ms,
                                1e3 * (self.clock() - request.arrival), answer.risk)
            if self._answered is not None:
                self._answered(request, answer)
        if answer.warning is not None:
            self.log.warn(*answer.warning)

    def _answer_fallback_locked(self, request: Request, why: str) -> None:
        try:
            answer = self.policy.fallback(request.mu, request.sigma, request.walking, why,
                                          request.distribution)
        except Exception as exc:  # noqa: BLE001 - the last resort is μ itself
            self.log.unexpected('fallback', exc)
            answer = self.policy.last_resort(request.mu, request.sigma, why)
        self._answer_locked(request, answer, fallback=True)

    # -- the worker -----------------------------------------------------------------------
    def _worker_main(self, warm_up: Callable[[], None] | None) -> None:
        if warm_up is not None:
            try:
                start = time.perf_counter()
                warm_up()
                self.warm_up_s = time.perf_counter() - start
            except BaseException as exc:  # noqa: BLE001 - reported by the node at start-up
                self.startup_error = exc
                return
            finally:
                self._ready.set()
        while True:
            with self._wake:
                while self._queued is None and not self._stop.is_set():
                    self._wake.wait()
                if self._stop.is_set():
                    return
                request, self._queued = self._queued, None
                self._active = request
            try:
                solution = self._solve(request)
            except Exception as exc:  # noqa: BLE001 - fault path: fallback and restart
                self._worker_fault(request, exc)
                return
            if solution is None:         # stopped during the test hook's delay
                return
            try:
                self._deliver(request, solution)
            except Exception as exc:  # noqa: BLE001 - keep serving
                self.log.unexpected('worker', exc)

    def _solve(self, request: Request) -> Solution | None:
        self._full_solves += 1
        if self._before_solve is not None and not self._before_solve(self._full_solves,
                                                                     self._stop):
            return None
        start = time.perf_counter()
        if request.robot_state is None:
            # The batch's helpers wake while the Scenario is built. Not for the look-ahead:
            # its risk gate answers most states without lane work, and a helper woken for
            # nothing competes with this thread for the GIL (LookAhead.solve).
            self.solver.prepare()
        if self.policy.gait_falls(request.walking) is not None:    # builds the Scenario
            return Solution(request.mu, request.sigma, request.mu, 0.0, 'gait_falls', 0,
                            1e3 * (time.perf_counter() - start))
        if request.robot_state is not None:
            solution = self.solver.solve_from_state_plan(
                request.mu, request.sigma, request.walking, request.robot_state,
                distribution=request.distribution)
        else:
            solution = self.solver.solve(request.mu, request.sigma, request.walking,
                                         distribution=request.distribution)
        return dataclasses.replace(solution, compute_ms=1e3 * (time.perf_counter() - start))

    def _deliver(self, request: Request, solution: Solution) -> None:
        if solution.simulated:
            self.stats.simulated(solution.compute_ms)
        with self._lock:
            self._active = None
            if self._stop.is_set():
                return
            if self._solved is not None:
                self._solved(request, solution)
            if request.state == 'pending':
                if self.clock() <= request.deadline:
                    self._answer_locked(request, self.policy.from_solution(
                        request.mu, request.walking, solution))
                else:            # the deadline timer is late: answer now, as a miss
                    self.stats.add('deadline_misses')
                    self._answer_fallback_locked(request, 'deadline missed')
            elif request.refine:
                self.stats.add('table_refines')  # answered from the table; the curve is cached
            elif request.state == 'fallback':
                self.stats.add('late_results')   # never published; the curve is cached

    def _worker_fault(self, request: Request, exc: Exception) -> None:
        self.stats.fault(f'{type(exc).__name__}: {exc}')
        self.log.error('worker_fault', f'solver worker failed ({self.stats.last_fault}); '
                       'publishing the fallback and restarting the worker')
        with self._lock:
            self._active = None
            if self._stop.is_set():
                return
            self.stats.add('worker_restarts')
            self._start_worker()         # waits for the lock, then serves the next estimate
            if request.state == 'pending':
                try:
                    self._answer_fallback_locked(request, 'worker fault')
                except Exception as inner:  # noqa: BLE001 - the restart is what matters
                    self.stats.last_fault += f'; fallback failed: {inner}'

    # -- shutdown -------------------------------------------------------------------------
    def close(self, timeout: float = JOIN_TIMEOUT) -> bool:
        """Stop and join the worker (also a restarted one); True if it ended in time.

        A kernel that is running cannot be interrupted: the wait is bounded, and a
        repeated call (``destroy_node`` after ``close``) does not wait again beyond the
        end of the first one, so shutdown during a long solve stays within its budget.
        """
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        if not self._ready.is_set():
            timeout = min(timeout, 0.2)     # a compiling warm-up cannot be interrupted
        end = time.monotonic() + timeout
        if self._close_end is None:
            self._close_end = end
        end = min(end, self._close_end)
        while True:
            worker = self._worker
            if worker is None or worker is threading.current_thread():
                return True
            worker.join(max(0.0, end - time.monotonic()))
            if worker.is_alive():
                return False
            if self._worker is worker:
                return True
