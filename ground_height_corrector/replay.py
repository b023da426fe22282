"""Offline replay of a recorded bag through the solver, with the node's decisions, no DDS.

``ground-height-corrector replay FILE.mcap`` feeds the recorded surface estimates and
walking parameters, in log-time order, through :class:`NodeReplica`: the same input
checks (``ros.inputs``), the same parameter validation, the same warm-up curve and the
same order of cache look-up, full solve and grid extension as the node. The solver is
deterministic given the order in which solves start and finish; that order depends on
timing (the node's worker runs beside its executor), which a bag shows only through
the recorded answers, so :class:`NodeReplica` infers it from them. An answer the node
published at its deadline (the fallback: the cached curve, else μ plus the last
offset, else μ) is recognised by comparing the recorded answer with that fallback.
Recorded answers are paired with estimates by header stamp and frame id (the node
copies the estimate's header).

Touchdowns (``geometry_msgs/PointStamped``, ``point.z`` = measured ground height,
``header.stamp`` and ``frame_id`` = those of the estimate the foothold was planned
from) give the sensor's error as the log shows it: e = z_touch − μ, its bias, and the
scale of the normalised residuals (e − bias)/σ (1 for a sensor whose σ is right).
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import json
import math
import os
import sys
import time

import numpy as np

from ground_height_corrector.bags.reader import BagError, BagReader, absolute
from ground_height_corrector.bags.recorder import PARAMETERS_METADATA
from ground_height_corrector.model import params
from ground_height_corrector.ros import diagnostics as diag_names
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.runtime.feedback import SensorFeedback
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.policy import AnswerPolicy
from ground_height_corrector.solver import Solver, walking_key

ESTIMATE_TYPE = 'geometry_msgs/msg/PoseWithCovarianceStamped'
WALKING_TYPE = 'std_msgs/msg/Float64MultiArray'
TOUCHDOWN_TYPE = 'geometry_msgs/msg/PointStamped'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
EVENTS_TOPIC = '/ground_height_corrector/solver_events'   # the node's ~/solver_events
TOLERANCE = 1e-9            # [m] a recorded answer this close to the replayed one matches
HISTORY = 32               # K curves per walking-parameter set kept for re-synchronising
STALE = 4                  # replaced curves per walking-parameter set a look-up may have seen
EXIT_TRUNCATED = 1          # replayed what could be read of a damaged or unfinished bag
CSV_COLUMNS = ('stamp', 'frame_id', 'mu', 'sigma', 'recorded_z', 'replayed_z', 'offset',
               'difference', 'source', 'status', 'touchdown_z', 'residual',
               'normalised_residual', 'planned_mu', 'planned_sigma', 'recorded_source')


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector replay``."""
    parser.add_argument('bag', help='MCAP file (rosbag2 MCAP storage, or demo --record)')
    parser.add_argument('--config', dest='replay_config', default=None,
                        help='parameter file of the node that was recorded (default: the '
                             'parameters stored in the bag by demo --record, else the '
                             'packaged defaults)')
    parser.add_argument('--out', default='out/replay', help='output directory (CSV, PNG)')
    parser.add_argument('--estimate-topic', default=None,
                        help='surface estimates (default: the config\'s node.surface_topic)')
    parser.add_argument('--walking-topic', default=None,
                        help='walking parameters (default: node.walking_topic)')
    parser.add_argument('--corrected-topic', default=None,
                        help='the corrector\'s recorded answers (default: node.output_topic)')
    parser.add_argument('--touchdown-topic', default=None,
                        help='measured touchdowns, PointStamped (default: '
                             'node.touchdown_topic)')
    parser.add_argument('--events-topic', default=None,
                        help='the corrector\'s solver events, DiagnosticArray (default: '
                             f'{EVENTS_TOPIC}); without them the order of its solves is '
                             'inferred from the answers')
    parser.add_argument('--ignore-events', action='store_true',
                        help='infer the order of the solves from the answers even if the bag '
                             'has solver events')
    parser.add_argument('--diagnostics-topic', default=None,
                        help='the corrector\'s status, DiagnosticArray (default: /diagnostics)')
    parser.add_argument('--no-plot', action='store_true')


@dataclasses.dataclass
class Row:
    """One accepted estimate: what the node answered, what the replay answers."""

    stamp_ns: int
    frame_id: str
    mu: float
    sigma: float
    z_exp: float                       # replayed answer
    offset: float
    source: str                        # how the replay obtained it (the node's source names)
    fallback: float                    # what the deadline fallback would have published
    recorded: float = math.nan         # the node's recorded answer, if any
    touchdown: float = math.nan
    planned_mu: float = math.nan       # μ + b the node planned with (NaN: μ itself)
    planned_sigma: float = math.nan    # c σ
    planned_checked: bool = False      # compared with the node's (μ, σ) in its events
    recorded_source: str = ''          # the source of the node's answer (its events)
    # 'match', 'fallback' (the recorded answer is the deadline fallback), 'differs',
    # 'superseded' (answered by the node, superseded in the replay), 'unanswered'
    status: str = 'unanswered'

    @property
    def key(self) -> tuple[int, str]:
        """Pairing key: header stamp [ns] and frame id."""
        return self.stamp_ns, self.frame_id

    @property
    def timing_dependent(self) -> bool:
        """Tell whether the recorded answer was a deadline fallback (by its source or value)."""
        return self.recorded_source.startswith('fallback_') or self.status == 'fallback'

    @property
    def residual(self) -> float:
        """Sensor error at this foothold, z_touch − μ [m] (NaN without a touchdown)."""
        return self.touchdown - self.mu

    def classify(self) -> None:
        """Compare the recorded answer with the replayed one and the fallback."""
        if math.isnan(self.recorded):
            self.status = 'unanswered'
        elif math.isnan(self.z_exp):
            self.status = 'superseded'
        elif abs(self.recorded - self.z_exp) <= TOLERANCE:
            self.status = 'match'
        elif abs(self.recorded - self.fallback) <= TOLERANCE:
            self.status = 'fallback'
        else:
            self.status = 'differs'


def _reproduces(solution, recorded: float) -> bool:
    return solution is not None and abs(solution.z_exp - recorded) <= TOLERANCE


def _later_state_explains(before, after, recorded: float) -> bool:
    """Tell whether the cache with a finished solve explains the record, and without not.

    ``before``/``after`` are the cached answers (None: a miss) without and with the
    solve's curve; ``recorded`` the node's answer (NaN: none). A hit answers at once
    (and would have been recorded); a miss goes to the worker, which can give any value.
    """
    if math.isnan(recorded):
        return before is not None and after is None
    if _reproduces(before, recorded):
        return False
    return _reproduces(after, recorded) or (before is not None and after is None)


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
class _Request:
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
        # sensor model's p); ``apply_events`` then answers them in the node's order.
        self.events = events
        self.requests: dict[tuple, collections.deque] = collections.defaultdict(
            collections.deque)
        self._replaced: dict[tuple, list] = {}  # walking key -> curves solves replaced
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
        self._active: _Request | None = None
        self._queued: _Request | None = None
        self._pending: list[_Request] = []    # answerable, oldest first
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
        robot_state topic), so answers of a node run with ``node.prediction`` state
        or ensemble differ.
        """
        recorded = self._recorded
        self._settle_queue()
        row = Row(inputs.stamp_ns(msg.header.stamp), msg.header.frame_id, mu, sigma,
                  math.nan, math.nan, 'superseded', math.nan)
        self._row = row
        if recorded is not None:
            row.recorded = recorded[0]
        request = _Request(row, walking, None if recorded is None else recorded[1], mu, sigma)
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
            self._answer(request, mu, 0.0, 'passthrough')
        elif self.policy.known_falls(request.walking) is not None:
            self._answer(request, request.mu, 0.0, 'gait_falls')
        else:
            self._settle_active(request)
            self._settle_late(request)
            cached = self._solve_cached(request)
            if not _reproduces(cached, row.recorded):
                cached = self._resynchronise(request) or cached
            if cached is not None:
                self._answer_solution(request, cached)
            else:
                self._enqueue(request)

    def _resynchronise(self, request: _Request):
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
            solution = self._solve_with(request, curve)
            if _reproduces(solution, row.recorded):
                self.solver.store(curve)
                self.counts['resynchronised'] += 1
                return self._solve_cached(request)
        return None

    def _solve_cached(self, request: _Request):
        return self.solver.solve_cached(request.mu, request.sigma, request.walking,
                                        distribution=request.distribution)

    def _solve_with(self, request: _Request, curve):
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

    def _settle_late(self, request: _Request) -> None:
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
        now = self._solve_with(request, self.solver.peek_curve(curve.walking))
        later = self._solve_with(request, curve)
        if _later_state_explains(now, later, row.recorded):
            self.advance(active.answer_time + 1)

    def _settle_active(self, request: _Request) -> None:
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
        before = self._solve_with(request, self.solver.peek_curve(curve.walking))
        after = self._solve_with(request, curve)
        if _later_state_explains(before, after, row.recorded):
            self._finish_active()

    def _enqueue(self, request: _Request) -> None:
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
                self._answer(request, request.mu, 0.0, 'gait_falls')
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
    def _answer_solution(self, request: _Request, solution) -> None:
        if self.policy.all_falls(solution):
            self._answer(request, request.mu, 0.0, 'all_falls')
        else:
            self._answer(request, solution.z_exp, solution.offset, solution.source)

    def _answer(self, request: _Request, z_exp: float, offset: float, source: str) -> None:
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

    def _supersede(self, request: _Request) -> None:
        request.state = 'superseded'
        self.counts['superseded'] += 1

    # -- the node's solver events -----------------------------------------------------------
    def apply_events(self, events: list) -> None:
        """Answer the requests in the order of the node's ``~/solver_events``.

        ``events``: (kind, source, key, μ, σ, walking key or None) in publication order.
        A ``solve`` event runs the worker's solve of that estimate and puts its curve in
        the cache (the worker solves one estimate at a time, so the cache it starts from
        is the one all earlier solves left); an ``answer`` event gives the estimate the
        answer of its source: the worker's solution, a cache look-up, the deadline
        fallback or μ. The worker stores its curve just before it reports the solve, so a look-up
        that ran in between may already have seen it: if the cache does not give the
        recorded answer and the next solve's curve does, that solve is applied first
        (counted as ``early_commits``). The (μ, σ) the node planned with is in each
        event; where the replayed sensor model gives another p (a touchdown the node
        handled after the estimate, or before it, unlike the bag's order), the node's
        is used and the estimate counted in ``sensor_model_differs``; so are the walking
        parameters (``walking_differs``).
        """
        solves = collections.deque(i for i, e in enumerate(events) if e[0] == 'solve')
        ahead: dict[int, object] = {}      # event index -> solution applied early
        for index, (kind, source, key, mu, sigma, walking) in enumerate(events):
            request = self._event_request(key, kind, mu, sigma, walking)
            if request is None:
                self.counts['events_unpaired'] += 1
                continue
            if kind == 'solve':
                while solves and solves[0] <= index:
                    solves.popleft()
                solution = ahead.pop(index, None)
                if solution is None:
                    solution = self._worker_solve(request)
                request.solution = solution if solution is not None else 'gait_falls'
                continue
            if request.state != 'pending':
                continue
            worker = request.solution is not None and not source.startswith(
                ('fallback_', 'cache', 'table', 'passthrough'))
            if source == 'passthrough':
                self._answer(request, request.row.mu, 0.0, 'passthrough')
            elif worker:
                self._answer_from(request, request.solution, source)
            else:
                if not self._explains(request, source) and solves:
                    self._commit_early(request, source, events, solves[0], ahead)
                if not self._answer_stale(request, source):
                    self._answer_immediate(request, source)
            request.row.recorded_source = source

    def _commit_early(self, request, source, events, following, ahead) -> None:
        """Apply the next solve before ``request``'s look-up if that explains its answer."""
        _, _, key, mu, sigma, walking = events[following]
        pending = self._event_request(key, 'solve', mu, sigma, walking)
        solution = None if pending is None else self._worker_solve(pending, commit=False)
        if solution is None or solution.curve is None:
            return
        held = self.solver.peek_curve(solution.curve.walking)
        self.solver.store(solution.curve)
        if self._explains(request, source):
            self._commit(solution, held)
            ahead[following] = solution
            self.counts['early_commits'] += 1
        elif held is not None:
            self.solver.store(held)
        else:
            self.solver.forget(solution.curve.walking)

    def _event_request(self, key, kind, mu, sigma, walking=None) -> _Request | None:
        """Find the request an event is about; its (μ, σ) become the node's.

        The first estimate of that stamp and frame not solved (``solve``) or not
        answered (``answer``) yet.
        """
        request = None
        for candidate in self.requests.get(key, ()):
            if (candidate.solution is None if kind == 'solve'
                    else candidate.state == 'pending'):
                request = candidate
                break
        if request is None:
            return None
        if not request.row.planned_checked:
            request.row.planned_checked = True
            self.counts['planned_checked'] += 1
            if (mu, sigma) != (request.mu, request.sigma):
                self.counts['sensor_model_differs'] += 1
            if walking is not None and walking != walking_key(request.walking):
                # The node handled a walking_parameters message on the other side of
                # this estimate than the bag's log times say.
                self.counts['walking_differs'] += 1
        request.mu, request.sigma = mu, sigma
        if walking is not None and walking != walking_key(request.walking):
            request.walking = dataclasses.replace(
                request.walking, **dict(zip(params.WALKING_FIELDS, walking)))
        return request

    def _worker_solve(self, request: _Request, commit: bool = True):
        """Run the worker's solve (None: the model falls with the gait, no curve)."""
        if self.policy.gait_falls(request.walking) is not None:
            return None
        solution = self.solver.solve(request.mu, request.sigma, request.walking,
                                     commit=False, distribution=request.distribution)
        if commit:
            self._commit(solution)
        return solution

    def _commit(self, solution, held=None) -> None:
        """Put a solve's curve in the cache, keeping the ones it replaces (``_answer_stale``)."""
        if solution.curve is not None:
            key = solution.curve.walking
            held = self.solver.peek_curve(key) if held is None else held
            if held is not None:
                replaced = self._replaced.setdefault(key, [])
                replaced.append(held)
                del replaced[:-STALE]
        self.solver.commit(solution)

    def _answer_stale(self, request: _Request, source: str) -> bool:
        """Answer from a curve the cache held before the last solves, if that explains it.

        The executor looks a cached answer up before it takes the dispatcher's lock to
        send it; a solve the worker reported meanwhile comes first in the events although
        the look-up still saw the curve it replaced. Only a look-up that the cache as it
        is does not explain is tried against the replaced curves (newest first); the
        last offset stays the later solve's, as in the node. Counted as ``stale_lookups``.
        """
        row = request.row
        if source != 'cache' or math.isnan(row.recorded) or self._explains(request, source):
            return False
        for curve in reversed(self._replaced.get(walking_key(request.walking), ())):
            solution = self._solve_with(request, curve)
            if _reproduces(solution, row.recorded):
                self.counts['stale_lookups'] += 1
                self._answer_from(request, solution, source)
                return True
        return False

    def _explains(self, request: _Request, source: str) -> bool:
        """Tell whether the cache as it is now gives the recorded answer (no change to it)."""
        recorded = request.row.recorded
        if math.isnan(recorded):
            return True
        if source.startswith('fallback_'):
            saved = dict(self.solver._last_offset)
            try:
                answer = self.policy.fallback(request.mu, request.sigma, request.walking,
                                              'deadline missed', request.distribution)
            finally:
                self.solver._last_offset = saved
            return abs(answer.z_exp - recorded) <= TOLERANCE
        solution = self._solve_with(request, self.solver.peek_curve(walking_key(request.walking)))
        if solution is None:
            return False
        if self.policy.all_falls(solution):
            return abs(request.mu - recorded) <= TOLERANCE
        return _reproduces(solution, recorded)

    def _answer_immediate(self, request: _Request, source: str) -> None:
        """Answer from the cache (the executor's look-up) or with the deadline fallback."""
        if source.startswith('fallback_'):
            answer = self.policy.fallback(request.mu, request.sigma, request.walking,
                                          'deadline missed', request.distribution)
            request.row.fallback = answer.z_exp
            self._answer(request, answer.z_exp, 0.0, answer.source)
            return
        answer = self.policy.immediate(request.mu, request.sigma, request.walking,
                                       request.distribution)
        if answer is None:            # the node's cache held a curve the replica's lacks
            self.counts['events_unexplained'] += 1
            self._answer(request, math.nan, 0.0, 'none')
            return
        self._answer(request, answer.z_exp, 0.0, answer.source)

    def _answer_from(self, request: _Request, solution, source: str) -> None:
        if solution == 'gait_falls':
            self._answer(request, request.mu, 0.0, 'gait_falls')
            return
        answer = self.policy.from_solution(request.mu, request.walking, solution)
        self._answer(request, answer.z_exp, 0.0, answer.source)


@dataclasses.dataclass
class ReplayResult:
    """Everything the summary, the CSV and the plot show."""

    rows: list
    counts: collections.Counter
    topics: dict                       # role -> topic name, or None if not in the bag
    unpaired_answers: int
    unpaired_touchdowns: int
    warm_up_s: float
    seconds: float

    def by_status(self) -> collections.Counter:
        """Rows per status."""
        return collections.Counter(r.status for r in self.rows)

    def reproduction(self) -> dict:
        """Return the reproduction figures: answers, deadline fallbacks, the rest, matches.

        A deadline fallback is timing-dependent (the deadline passed before the solve
        ended, which depends on the machine's load, not on the inputs): with the node's
        solver events its value is replayed too, but it is left out of the ratio, as are
        the fallbacks recognised by their value in a bag without events.
        """
        answered = [r for r in self.rows if r.status != 'unanswered']
        fallbacks = [r for r in answered if r.timing_dependent]
        others = [r for r in answered if not r.timing_dependent]
        reproduced = [r for r in others if r.status == 'match']
        return {'answered': len(answered), 'fallbacks': len(fallbacks),
                'fallbacks_reproduced': sum(r.status == 'match' for r in fallbacks),
                'considered': len(others), 'reproduced': len(reproduced),
                'ratio': len(reproduced) / len(others) if others else math.nan}


def _key(header) -> tuple[int, str]:
    return inputs.stamp_ns(header.stamp), header.frame_id


def _optional_topic(reader: BagReader, name: str, type_name: str, explicit: bool):
    """Return the topic if the bag has it; missing is an error only if the user named it."""
    if not explicit and absolute(name) not in reader.topics:
        return None
    return reader.topic(name, type_name).name


def _status_values(msg) -> dict[str, str] | None:
    """Return the corrector's key-values in a DiagnosticArray (None: not its status)."""
    for status in msg.status:
        if status.name == diag_names.STATUS_NAME:
            return {kv.key: kv.value for kv in status.values}
    return None


def _count(values: dict, key: str) -> int | None:
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return None


def _solver_events(reader: BagReader, topic: str) -> list:
    """Read the node's ``~/solver_events`` in order: (kind, source, key, μ, σ, walking)."""
    events = []
    for bag_message in reader.messages([topic]):
        msg = bag_message.message
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name not in ('answer', 'solve'):
                continue
            try:
                mu, sigma = float(values['mu']), float(values['sigma'])
                walking = (tuple(float(values[f]) for f in params.WALKING_FIELDS)
                           if all(f in values for f in params.WALKING_FIELDS) else None)
            except (KeyError, ValueError):
                continue
            events.append((status.name, status.message, _key(msg.header), mu, sigma, walking))
    return events


def replay(reader: BagReader, config: params.Config, *, estimate_topic=None,
           walking_topic=None, corrected_topic=None, touchdown_topic=None,
           diagnostics_topic=None, events_topic=None, use_events=True,
           log=print) -> ReplayResult:
    """Run the recorded inputs through a NodeReplica; BagError if the bag cannot be used."""
    start = time.perf_counter()
    node = config.node
    estimates = reader.topic(estimate_topic or node.surface_topic, ESTIMATE_TYPE).name
    topics = {
        'estimates': estimates,
        'walking': _optional_topic(reader, walking_topic or node.walking_topic, WALKING_TYPE,
                                   walking_topic is not None),
        'corrected': _optional_topic(reader, corrected_topic or node.output_topic,
                                     ESTIMATE_TYPE, corrected_topic is not None),
        'touchdowns': _optional_topic(reader, touchdown_topic or node.touchdown_topic,
                                      TOUCHDOWN_TYPE, touchdown_topic is not None),
        'diagnostics': _optional_topic(reader, diagnostics_topic or '/diagnostics',
                                       DIAGNOSTICS_TYPE, diagnostics_topic is not None),
        'events': _optional_topic(reader, events_topic or EVENTS_TOPIC, DIAGNOSTICS_TYPE,
                                  events_topic is not None),
    }
    if reader.topics[estimates].message_count == 0:
        raise BagError(f'{reader.path} has no surface estimates on {estimates}: nothing to '
                       f'replay (its topics: {reader.describe_topics()})')
    answers = collections.defaultdict(collections.deque)
    touchdowns = collections.defaultdict(collections.deque)
    side = {topics['corrected']: answers, topics['touchdowns']: touchdowns}
    side.pop(None, None)
    for bag_message in reader.messages(side):
        msg = bag_message.message
        z = msg.pose.pose.position.z if bag_message.topic == topics['corrected'] else msg.point.z
        side[bag_message.topic][_key(msg.header)].append((float(z), bag_message.log_time))
    events = (_solver_events(reader, topics['events']) if topics['events'] and use_events
              else [])
    if not events:
        topics['events'] = None
    replica = NodeReplica(config, timing=topics['corrected'] is not None, events=bool(events))
    log('warming up the solver (compiling the kernels on a first run) ...')
    warm_up_s = replica.warm_up()
    rows = []
    inputs_topics = [t for t in (estimates, topics['walking'], topics['touchdowns'],
                                 topics['diagnostics']) if t is not None]
    resets = 0
    for bag_message in reader.messages(inputs_topics):
        msg = bag_message.message
        if bag_message.topic == topics['walking']:
            replica.on_walking(msg, bag_message.log_time)
            continue
        if bag_message.topic == topics['touchdowns']:
            replica.on_touchdown(msg, bag_message.log_time)
            continue
        if bag_message.topic == topics['diagnostics']:
            # The node publishes its status right after a reset of the sensor model: the
            # first status with a higher count marks where the reset happened.
            values = _status_values(msg)
            count = None if values is None else _count(values, 'sensor_model_resets')
            if count is not None and count > resets:
                replica.reset_sensor_model(bag_message.log_time)
                resets = count
            continue
        queue = answers.get(_key(msg.header))
        row = replica.on_estimate(msg, bag_message.log_time, queue.popleft() if queue else None)
        if row is not None:
            if touchdowns.get(row.key):
                row.touchdown = touchdowns[row.key].popleft()[0]
            rows.append(row)
    replica.finish()
    if events:
        replica.apply_events(events)
    for row in rows:
        row.classify()
    if replica.counts['estimates'] == 0:
        count, reason = reader.undecodable.get(estimates, (0, ''))
        raise BagError(f'none of the {count} messages on {estimates} in {reader.path} could '
                       f'be decoded as {ESTIMATE_TYPE} (first: {reason})')
    return ReplayResult(rows, replica.counts, topics,
                        sum(len(q) for q in answers.values()),
                        sum(len(q) for q in touchdowns.values()), warm_up_s,
                        time.perf_counter() - start)


# -- configuration ---------------------------------------------------------------------------
def recorded_config(reader: BagReader) -> params.Config | None:
    """Return the corrector's parameters stored by ``demo --record`` (None if absent)."""
    record = reader.metadata.get(PARAMETERS_METADATA)
    if not record or 'parameters' not in record:
        return None
    try:
        flat = json.loads(record['parameters'])
        ours = {k: v for k, v in flat.items() if k.split('.', 1)[0] in params.SCHEMA}
        return params.from_dict(rosparams.nested(ours))
    except (ValueError, TypeError, AttributeError, params.ConfigError) as exc:
        raise BagError(f'the parameters stored in {reader.path} cannot be read: {exc}') from None


def config_differences(a: params.Config, b: params.Config) -> list[str]:
    """Parameter names whose values differ between two configs."""
    fa, fb = a.flat_items(), b.flat_items()
    return [name for name in fa if fa[name] != fb.get(name)]


def choose_config(reader: BagReader, path: str | None) -> tuple[params.Config, str]:
    """Return the config to replay with and a sentence saying where it came from."""
    recorded = recorded_config(reader)
    if path is None:
        if recorded is not None:
            return recorded, 'the corrector parameters stored in the bag'
        return params.load_config(None), ('the packaged default parameters (the bag stores '
                                          'none; pass the node\'s file with --config)')
    config = params.load_config(path)
    text = f'parameters from {path}'
    if recorded is not None:
        diff = config_differences(config, recorded)
        if diff:
            shown = ', '.join(diff[:5]) + (' ...' if len(diff) > 5 else '')
            text += (f' (differ from the recorded node in {len(diff)}: {shown}; its answers '
                     'are not expected to match)')
    return config, text


# -- outputs ---------------------------------------------------------------------------------
def _cell(value: float) -> str:
    return '' if value is None or math.isnan(value) else repr(float(value))


def write_csv(result: ReplayResult, path: str) -> None:
    """One line per accepted estimate (columns: CSV_COLUMNS; heights in m, stamp in s)."""
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for r in result.rows:
            sec, nsec = divmod(r.stamp_ns, 1_000_000_000)
            normalised = r.residual / r.sigma if r.sigma > 0 else math.nan
            writer.writerow([f'{sec}.{nsec:09d}', r.frame_id, _cell(r.mu), _cell(r.sigma),
                             _cell(r.recorded), _cell(r.z_exp), _cell(r.offset),
                             _cell(r.recorded - r.z_exp), r.source, r.status,
                             _cell(r.touchdown), _cell(r.residual), _cell(normalised),
                             _cell(r.planned_mu), _cell(r.planned_sigma), r.recorded_source])


def sensor_error(rows) -> dict | None:
    """Bias and scale of the sensor error from touchdowns (None without any)."""
    paired = [r for r in rows if not math.isnan(r.touchdown) and r.sigma > 0]
    if not paired:
        return None
    e = np.array([r.residual for r in paired])
    sigma = np.array([r.sigma for r in paired])
    n = e.size
    bias = float(np.mean(e))
    normalised = (e - bias) / sigma
    robust = (e - np.median(e)) / sigma
    return {
        'n': n,
        'bias': bias,
        'bias_ci95': 1.96 * float(np.std(e, ddof=1)) / math.sqrt(n) if n > 1 else math.nan,
        'median': float(np.median(e)),
        'scale': float(np.std(normalised, ddof=1)) if n > 1 else math.nan,
        'scale_robust': 1.4826 * float(np.median(np.abs(robust - np.median(robust)))),
    }


def summary_lines(result: ReplayResult, limit: int = 10) -> list[str]:
    """Return the printed summary: counts, reproduction, differences, sensor error."""
    c = result.counts
    rows = result.rows
    status = result.by_status()
    rejected = {k.split('.', 1)[1]: v for k, v in c.items() if k.startswith('rejected.')}
    lines = [f'estimates: {c["estimates"]} on {result.topics["estimates"]}, {len(rows)} '
             f'accepted' + (f', rejected {dict(sorted(rejected.items()))}' if rejected else '')
             + (f', {c["stamp_resets"]} stamp resets' if c['stamp_resets'] else '')]
    if result.topics['walking'] is None:
        lines.append('walking parameters: none recorded; the configured ones were used')
    else:
        lines.append(f'walking parameters: {c["walking_messages"]} messages on '
                     f'{result.topics["walking"]}, {c["walking_updates"]} changes applied')
    sources = collections.Counter(r.source for r in rows)
    lines.append('replayed answers by source: ' + ', '.join(
        f'{k} {v}' for k, v in sources.most_common()))
    if result.topics['corrected'] is None:
        lines.append('recorded answers: none in the bag; nothing to compare')
    else:
        answered = len(rows) - status['unanswered']
        matched = [abs(r.recorded - r.z_exp) for r in rows if r.status == 'match']
        lines.append(
            f'recorded answers on {result.topics["corrected"]}: {answered} paired with an '
            f'estimate (by header stamp and frame), {result.unpaired_answers} unpaired; '
            f'{status["match"]} reproduced within {TOLERANCE:g} m'
            + (f' (max |difference| {max(matched):.2g} m)' if matched else '')
            + (f' ({c["resynchronised"]} after taking the node\'s cache to have held an '
               'earlier curve)' if c['resynchronised'] else '')
            + f', {status["fallback"]} equal the deadline fallback instead of the full '
            f'answer, {status["differs"]} differ, {status["superseded"]} superseded in the '
            f'replay; {status["unanswered"]} estimates without a recorded answer')
        if result.topics.get('events'):
            lines.append(
                f'order of the solves: from the node\'s solver events on '
                f'{result.topics["events"]}'
                + (f' ({c["early_commits"]} look-ups that saw a curve before its solve was '
                   'reported, ' if c['early_commits'] else ' (')
                + f'{c["stale_lookups"]} that saw the curve a solve reported just before '
                f'replaced); the sensor model\'s replayed p equals the node\'s for '
                f'{c["planned_checked"] - c["sensor_model_differs"]} of '
                f'{c["planned_checked"]} estimates'
                + (f', {c["events_unexplained"]} answers the replayed cache cannot give'
                   if c['events_unexplained'] else ''))
        else:
            lines.append('order of the solves: inferred from the recorded answers (no solver '
                         'events in the bag, or --ignore-events)')
        figures = result.reproduction()
        lines.append(
            f'reproduced: {figures["reproduced"]} of {figures["considered"]} answers that were '
            f'not deadline fallbacks ({100 * figures["ratio"]:.1f} %) within {TOLERANCE:g} m; '
            f'{figures["fallbacks"]} timing-dependent (fallback at a deadline), '
            f'{figures["fallbacks_reproduced"]} of them reproduced too, not counted')
        differing = [r for r in rows if r.status == 'differs']
        for r in differing[:limit]:
            lines.append(f'  differs: stamp {r.stamp_ns * 1e-9:.9f} s, μ {r.mu:+.6f} m, '
                         f'σ {r.sigma:.6f} m: recorded {r.recorded:+.9f} m, replayed '
                         f'{r.z_exp:+.9f} m ({r.source}), difference '
                         f'{r.recorded - r.z_exp:+.3g} m')
        if len(differing) > limit:
            lines.append(f'  ... and {len(differing) - limit} more (see the CSV)')
    error = sensor_error(rows)
    if error is None:
        where = result.topics['touchdowns'] or 'touchdown (not in the bag)'
        lines.append(f'touchdowns: none paired on {where}; no sensor error statistics')
    else:
        lines.append(
            f'sensor error from {error["n"]} touchdowns (z_touch − μ): bias '
            f'{1e3 * error["bias"]:+.2f} mm (95 % CI ±{1e3 * error["bias_ci95"]:.2f}), median '
            f'{1e3 * error["median"]:+.2f} mm; scale of normalised residuals (e − bias)/σ '
            f'{error["scale"]:.3f} (robust {error["scale_robust"]:.3f}; 1 = σ as claimed)'
            + (f'; {result.unpaired_touchdowns} touchdowns unpaired'
               if result.unpaired_touchdowns else ''))
    return lines


def plot(result: ReplayResult, path: str, title: str) -> None:
    """Heights, offsets (recorded and replayed, mismatches marked) and touchdown residuals."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rows = result.rows
    index = np.arange(len(rows))
    mu = np.array([r.mu for r in rows])
    replayed = np.array([r.z_exp for r in rows])
    recorded = np.array([r.recorded for r in rows])
    fig, (ax0, ax1, ax2) = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True,
                                        height_ratios=[1.2, 1.0, 0.8])
    ax0.plot(index, 1e3 * mu, '.', ms=2, color='tab:blue', label='perceived μ')
    ax0.plot(index, 1e3 * replayed, 'x', ms=3, color='tab:orange', label='replayed z_exp')
    ax0.set_ylabel('height [mm]')
    ax0.legend(fontsize=8)
    ax0.set_title(title, fontsize=9)
    ax1.plot(index, 1e3 * (replayed - mu), '-', lw=0.8, color='tab:orange',
             label='replayed z_exp − μ')
    ax1.plot(index, 1e3 * (recorded - mu), '.', ms=2, color='k', label='recorded answer − μ')
    for status, color in (('fallback', 'tab:purple'), ('differs', 'tab:red')):
        sel = np.array([r.status == status for r in rows], dtype=bool)
        if sel.any():
            ax1.plot(index[sel], 1e3 * (recorded[sel] - mu[sel]), 'o', mfc='none',
                     color=color, label=f'recorded: {status} ({int(sel.sum())})')
    ax1.set_ylabel('offset [mm]')
    ax1.legend(fontsize=8)
    residual = np.array([r.residual for r in rows])
    if np.isfinite(residual).any():
        ax2.plot(index, 1e3 * residual, '.', ms=3, color='tab:green',
                 label='touchdown − μ')
        ax2.legend(fontsize=8)
    else:
        ax2.text(0.5, 0.5, 'no touchdowns in the bag', ha='center', va='center',
                 transform=ax2.transAxes, color='0.4')
    ax2.set_ylabel('sensor error [mm]')
    ax2.set_xlabel('accepted estimate #')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args) -> int:
    """``replay``: 0 done, 1 done on the readable part of a damaged bag; BagError -> 2."""
    reader = BagReader(args.bag)
    if reader.profile and reader.profile != 'ros2':
        raise BagError(f'{args.bag} has the MCAP profile {reader.profile!r}, not a ROS 2 bag')
    config, config_text = choose_config(reader, args.replay_config or args.config)
    print(f'replay of {args.bag} ({reader.message_count} messages; written by '
          f'{reader.library or "an unnamed library"}) with {config_text}', flush=True)
    if reader.truncation is not None:
        print(f'warning: {reader.truncation.describe(args.bag)}', file=sys.stderr, flush=True)
    result = replay(reader, config, estimate_topic=args.estimate_topic,
                    walking_topic=args.walking_topic, corrected_topic=args.corrected_topic,
                    touchdown_topic=args.touchdown_topic,
                    diagnostics_topic=args.diagnostics_topic,
                    events_topic=args.events_topic, use_events=not args.ignore_events)
    for topic, (count, reason) in sorted(reader.undecodable.items()):
        print(f'warning: {count} messages on {topic} could not be decoded (first: {reason})',
              file=sys.stderr)
    for line in summary_lines(result):
        print(line)
    os.makedirs(args.out, exist_ok=True)
    csv_path = os.path.join(args.out, 'replay.csv')
    write_csv(result, csv_path)
    written = [csv_path]
    if not args.no_plot:
        png = os.path.join(args.out, 'replay.png')
        plot(result, png, f'replay of {os.path.basename(args.bag)} ({config_text})')
        written.append(png)
    print(f'wrote {", ".join(written)} ({result.seconds:.1f} s, warm-up '
          f'{result.warm_up_s:.1f} s)')
    return EXIT_TRUNCATED if reader.truncation is not None else 0
