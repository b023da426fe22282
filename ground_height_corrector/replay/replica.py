"""The corrector node's decisions for a recorded input stream (:class:`NodeReplica`).

Without the node's solver events the order of its solves is inferred here from the
recorded answers; with them, ``events.SolverEvents`` answers the requests it builds.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time

from ground_height_corrector.bags.reader import BagError
from ground_height_corrector.model import params
from ground_height_corrector.replay.rows import reproduces, Row
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.runtime.feedback import SensorFeedback
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.policy import AnswerPolicy
from ground_height_corrector.solver import Solver, walking_key

HISTORY = 32               # K curves per walking-parameter set kept for re-synchronising


def _later_state_explains(before, after, recorded: float) -> bool:
    """Tell whether the cache with a finished solve explains the record, and without not.

    ``before``/``after`` are the cached answers (None: a miss) without and with the
    solve's curve; ``recorded`` the node's answer (NaN: none). A hit answers at once
    (and would have been recorded); a miss goes to the worker, which can give any value.
    """
    if math.isnan(recorded):
        return before is not None and after is None
    if reproduces(before, recorded):
        return False
    return reproduces(after, recorded) or (before is not None and after is None)


def _table(config: params.Config):
    """Load the K table the recorded node used (``solver.table_file``), as the node does."""
    from ground_height_corrector import table as ktable
    try:
        return ktable.use_configured(config)
    except ktable.TableError as exc:
        raise BagError(f'the recorded node answered from the K table '
                       f'{config.solver.table_file}, which cannot be used here ({exc}); '
                       'pass --config with another solver.table_file') from None


@dataclasses.dataclass(eq=False)
class Request:
    """An accepted estimate in the replica: its row, walking parameters and evidence.

    ``mu``, ``sigma`` and ``distribution`` are what the solver plans with, as in the
    node's ``Dispatcher.submit``: the perceived (μ, σ), or the sensor model's correction.
    """

    row: Row
    walking: object
    answer_time: int | None            # log time of its recorded answer [ns], if any
    mu: float = math.nan
    sigma: float = math.nan
    distribution: object = None
    state: str = 'pending'             # 'pending', 'answered', 'superseded'
    solution: object = None            # the worker's result, applied when it finishes


class NodeReplica:
    """The corrector node's decisions for a recorded input stream, without ROS or threads.

    Mirrors ``GroundHeightCorrector``: the warm-up, ``_on_walking`` (topic -> parameter
    validation), ``_handle_estimate`` (checks, passthrough, cached answer, else the
    worker's one-slot mailbox where a newer miss replaces a queued one) and the worker
    (one solve at a time; its curve enters the cache when it finishes; an answer
    supersedes every older pending estimate). What a bag does not say is timing; it
    is inferred from the recorded answers: an answered solve finished when its answer
    went out; an unanswered (superseded) one, or an executor callback that ran late,
    is placed where the next recorded answer is reproduced; if the cache then still
    disagrees with a recorded answer, an earlier curve that reproduces it is taken to
    be what the node held (counted as ``resynchronised``). Without recorded answers
    every solve finishes before the next input.
    """

    def __init__(self, config: params.Config, timing: bool = True, events: bool = False):
        # Without recorded answers there is no evidence of timing: each solve is taken
        # to finish before the next input arrives.
        self.timing = timing
        # With the node's solver events the inputs only build the requests (with the
        # sensor model's p); ``events.SolverEvents`` then answers them in the node's order.
        self.events = events
        self.requests: dict[tuple, collections.deque] = collections.defaultdict(
            collections.deque)
        self.config = config
        self.solver = Solver(config, table=_table(config))
        self.policy = AnswerPolicy(self.solver)
        self.counts = collections.Counter()
        self.now = 0.0                        # [s] log time of the input being handled
        # The node's sensor model, with the bag's log time as its clock: fed the accepted
        # estimates and the touchdowns in recorded order, it gives each estimate the p the
        # node planned it with. Resets come from the recorded diagnostics (``reset``).
        self.feedback = SensorFeedback(config, self, Log(), clock=lambda: self.now)
        # The node's own input checks, counting into ``counts`` (warnings dropped).
        self.inputs = inputs.Inputs(self, Log(), self._submit, self._set_walking,
                                    self.feedback)
        self._row: Row | None = None          # of the estimate being handled
        self._recorded: tuple[float, int] | None = None
        self._active: Request | None = None
        self._queued: Request | None = None
        self._pending: list[Request] = []    # answerable, oldest first
        self._history: dict[tuple, list] = {}  # walking key -> curves computed, oldest first

    def warm_up(self) -> float:
        """Compile or load the kernels and cache the warm-up curve, as the node does."""
        start = time.perf_counter()
        self.solver.warm_up()
        sigma = self.config.node.warm_up_sigma
        if sigma > 0.0:
            self._remember(self.solver.solve(0.0, sigma, self.config.walking).curve)
        return time.perf_counter() - start

    def add(self, name: str, n: int = 1) -> None:
        """Count ``n`` events ``name`` (what the node's stats count, for ``inputs``)."""
        self.counts[name] += n

    # -- inputs ---------------------------------------------------------------------------
    def _clock(self, log_time: int) -> None:
        self.now = log_time * 1e-9
        self.advance(log_time)

    def on_walking(self, msg, log_time: int) -> None:
        """Apply a walking_parameters message like the node (or count why not)."""
        self._clock(log_time)
        self.inputs.walking(msg, self.config)

    def on_touchdown(self, msg, log_time: int) -> None:
        """Pair a touchdown with its estimate in the sensor model, as the node does."""
        self._clock(log_time)
        self.inputs.touchdown(msg)

    def reset_sensor_model(self, log_time: int) -> None:
        """Forget what the sensor model learned (the node's ``~/reset_sensor_model``)."""
        self._clock(log_time)
        self.feedback.reset()
        self.counts['sensor_model_resets_replayed'] += 1

    def _set_walking(self, updates) -> tuple[bool, str]:
        """Apply walking updates as the node's parameter path does (``Inputs`` calls it)."""
        try:
            self.config = rosparams.validate_update(self.config, updates)
        except params.ConfigError as exc:
            return False, str(exc)
        self.counts['walking_updates'] += 1
        self.inputs.walking_received = True
        return True, ''

    def on_estimate(self, msg, log_time: int, recorded: tuple[float, int] | None
                    ) -> Row | None:
        """Handle a surface estimate; its row (answered later, maybe), or None if rejected.

        ``recorded`` is the node's recorded answer (height, log time) for it, if any.
        """
        self._clock(log_time)
        self._row, self._recorded = None, recorded
        self.inputs.estimate(msg, log_time, self.config)
        return self._row

    def _submit(self, msg, mu, sigma, walking, arrival, deadline, passthrough,
                correction=None, robot_state=None) -> None:
        """Take an estimate the input checks accepted (the node's ``Dispatcher.submit``).

        ``correction`` is the sensor model's p for it: planned with while its mode is in
        use (the row keeps the perceived μ, σ; the offset is reported against μ).
        It predicts periodically (``robot_state`` is ignored; the bags hold no
        robot_state topic), so look-ahead answers of a node fed a robot state differ.
        """
        recorded = self._recorded
        self._settle_queue()
        row = Row(inputs.stamp_ns(msg.header.stamp), msg.header.frame_id, mu, sigma,
                  math.nan, math.nan, 'superseded', math.nan)
        self._row = row
        if recorded is not None:
            row.recorded = recorded[0]
        request = Request(row, walking, None if recorded is None else recorded[1], mu, sigma)
        if correction is not None and correction.mode in ('bias_scale', 'empirical'):
            request.mu, request.sigma = correction.mu, correction.sigma
            request.distribution = correction.distribution
            row.planned_mu, row.planned_sigma = correction.mu, correction.sigma
        if self.events:
            if passthrough:
                request.sigma = 0.0
            self.requests[row.key].append(request)
            return
        self._pending.append(request)
        if passthrough:
            self.answer(request, mu, 0.0, 'passthrough')
        elif self.policy.known_falls(request.walking) is not None:
            self.answer(request, request.mu, 0.0, 'gait_falls')
        else:
            self._settle_active(request)
            self._settle_late(request)
            cached = self._solve_cached(request)
            if not reproduces(cached, row.recorded):
                cached = self._resynchronise(request) or cached
            if cached is not None:
                self._answer_solution(request, cached)
            else:
                self._enqueue(request)

    def _resynchronise(self, request: Request):
        """Adopt an earlier K curve that explains a recorded answer the cache does not.

        When the inferred order of solves went wrong, the node's cache held another
        curve of these walking parameters than the replica's; if one the replica has
        computed before answers exactly as recorded, the node had that one (the
        recorded answer came from the executor's cache look-up). Counted.
        """
        row = request.row
        if math.isnan(row.recorded):
            return None
        key = walking_key(request.walking)
        for curve in reversed(self._history.get(key, ())):
            solution = self.solve_with(request, curve)
            if reproduces(solution, row.recorded):
                self.solver.store(curve)
                self.counts['resynchronised'] += 1
                return self._solve_cached(request)
        return None

    def _solve_cached(self, request: Request):
        return self.solver.solve_cached(request.mu, request.sigma, request.walking,
                                        distribution=request.distribution)

    def solve_with(self, request: Request, curve):
        return self.solver.solve_with(request.mu, request.sigma, curve, remember=False,
                                      distribution=request.distribution)

    # -- the worker -----------------------------------------------------------------------
    def _remember(self, curve) -> None:
        if curve is None:
            return
        history = self._history.setdefault(curve.walking, [])
        if not any(c is curve for c in history):
            history.append(curve)
            del history[:-HISTORY]

    def _settle_queue(self) -> None:
        """Start a queued estimate the node answered before an accepted one arrives.

        Any accepted estimate would supersede it (an answer does, a miss replaces it in
        the mailbox), so the solve still running before it must have finished already.
        """
        queued, active = self._queued, self._active
        if (queued is not None and queued.state == 'pending' and queued.answer_time is not None
                and active is not None and active.answer_time is None):
            self._finish_active()

    def _settle_late(self, request: Request) -> None:
        """Let the running solve finish first if the node's executor handled ``request`` late.

        An executor callback can run well after the message arrived (a busy machine):
        if the request's recorded answer is what the cache gives with the running
        solve's curve, and that solve's answer went out before this one's, the
        executor took the request only after that solve had finished.
        """
        active, row = self._active, request.row
        if (active is None or active.answer_time is None or request.answer_time is None
                or active.answer_time >= request.answer_time):
            return
        curve = getattr(active.solution, 'curve', None)
        if curve is None or walking_key(request.walking) != curve.walking:
            return
        now = self.solve_with(request, self.solver.peek_curve(curve.walking))
        later = self.solve_with(request, curve)
        if _later_state_explains(now, later, row.recorded):
            self.advance(active.answer_time + 1)

    def _settle_active(self, request: Request) -> None:
        """Decide whether an unanswered active solve finished before ``request`` arrived.

        The cache state (with or without that solve's curve) that reproduces the
        request's recorded answer wins; without evidence the solve is still running.
        """
        active = self._active
        if active is None or active.answer_time is not None or active.state == 'pending':
            return
        row = request.row
        curve = getattr(active.solution, 'curve', None)
        if curve is None or walking_key(request.walking) != curve.walking:
            return
        before = self.solve_with(request, self.solver.peek_curve(curve.walking))
        after = self.solve_with(request, curve)
        if _later_state_explains(before, after, row.recorded):
            self._finish_active()

    def _enqueue(self, request: Request) -> None:
        row = request.row
        fallback = self.solver.fallback(request.mu, request.sigma, request.walking,
                                        distribution=request.distribution)
        row.fallback = request.mu if self.policy.all_falls(fallback) else fallback.z_exp
        if self._queued is not None and self._queued.state == 'pending':
            self._supersede(self._queued)
        self._queued = request
        if self._active is None:
            self._start_next()
        if not self.timing and self._active is not None:
            self._finish_active()

    def _start_next(self) -> None:
        request, self._queued = self._queued, None
        if request is None or request.state != 'pending':
            return
        self._active = request
        if self.policy.gait_falls(request.walking) is not None:
            request.solution = None
            return
        request.solution = self.solver.solve(request.mu, request.sigma, request.walking,
                                             commit=False, distribution=request.distribution)

    def _finish_active(self) -> None:
        request, self._active = self._active, None
        solution = request.solution
        if solution is not None:
            self.solver.commit(solution)
            self._remember(solution.curve)
        if request.state == 'pending':
            if solution is None:
                self.answer(request, request.mu, 0.0, 'gait_falls')
            else:
                self._answer_solution(request, solution)
        elif solution is not None:
            request.row.z_exp = solution.z_exp
            request.row.offset = solution.z_exp - request.row.mu
            request.row.source = f'late_{solution.source}'
        self._start_next()

    def advance(self, now: int) -> None:
        """Finish every solve whose recorded answer came before ``now`` [ns]."""
        while self._active is not None:
            active, queued = self._active, self._queued
            if active.answer_time is not None and active.answer_time < now:
                self._finish_active()
            elif (active.answer_time is None and queued is not None
                  and queued.answer_time is not None and queued.answer_time < now):
                self._finish_active()        # it finished before the queued one started
            else:
                return

    def finish(self) -> None:
        """End of the recording: let the worker finish what it has."""
        while self._active is not None:
            self._finish_active()

    # -- answers --------------------------------------------------------------------------
    def _answer_solution(self, request: Request, solution) -> None:
        if self.policy.all_falls(solution):
            self.answer(request, request.mu, 0.0, 'all_falls')
        else:
            self.answer(request, solution.z_exp, solution.offset, solution.source)

    def answer(self, request: Request, z_exp: float, offset: float, source: str) -> None:
        row = request.row
        if not math.isfinite(z_exp):          # the node's guard: never a non-finite height
            z_exp, source = row.mu, 'mu'
        # The offset the planner sees is from the perceived μ (the node's dispatcher).
        row.z_exp, row.offset, row.source = z_exp, z_exp - row.mu, source
        if math.isnan(row.fallback):
            row.fallback = z_exp
        request.state = 'answered'
        if request not in self._pending:      # answered from the node's events
            return
        # An answer supersedes every older estimate still waiting (outputs stay in order).
        for other in self._pending[:self._pending.index(request)]:
            if other.state == 'pending':
                self._supersede(other)
        self._pending = [r for r in self._pending if r.state == 'pending']

    def _supersede(self, request: Request) -> None:
        request.state = 'superseded'
        self.counts['superseded'] += 1
