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
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.policy import AnswerPolicy
from ground_height_corrector.solver import Solver, walking_key

ESTIMATE_TYPE = 'geometry_msgs/msg/PoseWithCovarianceStamped'
WALKING_TYPE = 'std_msgs/msg/Float64MultiArray'
TOUCHDOWN_TYPE = 'geometry_msgs/msg/PointStamped'
TOLERANCE = 1e-9            # [m] a recorded answer this close to the replayed one matches
HISTORY = 32               # K curves per walking-parameter set kept for re-synchronising
EXIT_TRUNCATED = 1          # replayed what could be read of a damaged or unfinished bag
CSV_COLUMNS = ('stamp', 'frame_id', 'mu', 'sigma', 'recorded_z', 'replayed_z', 'offset',
               'difference', 'source', 'status', 'touchdown_z', 'residual',
               'normalised_residual')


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
                        help='measured touchdowns, PointStamped (default: touchdown)')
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
    # 'match', 'fallback' (the recorded answer is the deadline fallback), 'differs',
    # 'superseded' (answered by the node, superseded in the replay), 'unanswered'
    status: str = 'unanswered'

    @property
    def key(self) -> tuple[int, str]:
        """Pairing key: header stamp [ns] and frame id."""
        return self.stamp_ns, self.frame_id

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


@dataclasses.dataclass(eq=False)
class _Request:
    """An accepted estimate in the replica: its row, walking parameters and evidence."""

    row: Row
    walking: object
    answer_time: int | None            # log time of its recorded answer [ns], if any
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

    def __init__(self, config: params.Config, timing: bool = True):
        # Without recorded answers there is no evidence of timing: each solve is taken
        # to finish before the next input arrives.
        self.timing = timing
        self.config = config
        self.solver = Solver(config)
        self.policy = AnswerPolicy(self.solver)
        self.counts = collections.Counter()
        # The node's own input checks, counting into ``counts`` (warnings dropped).
        self.inputs = inputs.Inputs(self, Log(), self._submit, self._set_walking)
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
    def on_walking(self, msg, log_time: int) -> None:
        """Apply a walking_parameters message like the node (or count why not)."""
        self.advance(log_time)
        self.inputs.walking(msg, self.config)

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
        self.advance(log_time)
        self._row, self._recorded = None, recorded
        self.inputs.estimate(msg, log_time, self.config)
        return self._row

    def _submit(self, msg, mu, sigma, walking, arrival, deadline, passthrough,
                correction=None, robot_state=None) -> None:
        """Take an estimate the input checks accepted (the node's ``Dispatcher.submit``).

        The replica has no sensor model (``correction`` is always None here): answers the
        node planned with a learned μ + b, c σ are reported as differing. It predicts
        periodically (``robot_state`` is ignored; the bags hold no robot_state topic), so
        answers of a node run with ``node.prediction`` state or ensemble differ too.
        """
        recorded = self._recorded
        self._settle_queue()
        row = Row(inputs.stamp_ns(msg.header.stamp), msg.header.frame_id, mu, sigma,
                  math.nan, math.nan, 'superseded', math.nan)
        self._row = row
        if recorded is not None:
            row.recorded = recorded[0]
        request = _Request(row, walking, None if recorded is None else recorded[1])
        self._pending.append(request)
        if passthrough:
            self._answer(request, mu, 0.0, 'passthrough')
        elif self.policy.known_falls(request.walking) is not None:
            self._answer(request, mu, 0.0, 'gait_falls')
        else:
            self._settle_active(request)
            self._settle_late(request)
            cached = self.solver.solve_cached(mu, sigma, request.walking)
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
            solution = self.solver.solve_with(row.mu, row.sigma, curve, remember=False)
            if _reproduces(solution, row.recorded):
                self.solver.store(curve)
                self.counts['resynchronised'] += 1
                return self.solver.solve_cached(row.mu, row.sigma, request.walking)
        return None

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
        now = self.solver.solve_with(row.mu, row.sigma, self.solver.peek_curve(curve.walking),
                                     remember=False)
        later = self.solver.solve_with(row.mu, row.sigma, curve, remember=False)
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
        before = self.solver.solve_with(row.mu, row.sigma,
                                        self.solver.peek_curve(curve.walking), remember=False)
        after = self.solver.solve_with(row.mu, row.sigma, curve, remember=False)
        if _later_state_explains(before, after, row.recorded):
            self._finish_active()

    def _enqueue(self, request: _Request) -> None:
        row = request.row
        fallback = self.solver.fallback(row.mu, row.sigma, request.walking)
        row.fallback = row.mu if self.policy.all_falls(fallback) else fallback.z_exp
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
        row = request.row
        if self.policy.gait_falls(request.walking) is not None:
            request.solution = None
            return
        request.solution = self.solver.solve(row.mu, row.sigma, request.walking,
                                             commit=False)

    def _finish_active(self) -> None:
        request, self._active = self._active, None
        solution = request.solution
        if solution is not None:
            self.solver.commit(solution)
            self._remember(solution.curve)
        if request.state == 'pending':
            if solution is None:
                self._answer(request, request.row.mu, 0.0, 'gait_falls')
            else:
                self._answer_solution(request, solution)
        elif solution is not None:
            request.row.z_exp, request.row.offset = solution.z_exp, solution.offset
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
            self._answer(request, request.row.mu, 0.0, 'all_falls')
        else:
            self._answer(request, solution.z_exp, solution.offset, solution.source)

    def _answer(self, request: _Request, z_exp: float, offset: float, source: str) -> None:
        row = request.row
        row.z_exp, row.offset, row.source = z_exp, offset, source
        if math.isnan(row.fallback):
            row.fallback = z_exp
        request.state = 'answered'
        # An answer supersedes every older estimate still waiting (outputs stay in order).
        for other in self._pending[:self._pending.index(request)]:
            if other.state == 'pending':
                self._supersede(other)
        self._pending = [r for r in self._pending if r.state == 'pending']

    def _supersede(self, request: _Request) -> None:
        request.state = 'superseded'
        self.counts['superseded'] += 1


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


def _key(header) -> tuple[int, str]:
    return inputs.stamp_ns(header.stamp), header.frame_id


def _optional_topic(reader: BagReader, name: str, type_name: str, explicit: bool):
    """Return the topic if the bag has it; missing is an error only if the user named it."""
    if not explicit and absolute(name) not in reader.topics:
        return None
    return reader.topic(name, type_name).name


def replay(reader: BagReader, config: params.Config, *, estimate_topic=None,
           walking_topic=None, corrected_topic=None, touchdown_topic=None,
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
        'touchdowns': _optional_topic(reader, touchdown_topic or 'touchdown', TOUCHDOWN_TYPE,
                                      touchdown_topic is not None),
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
    replica = NodeReplica(config, timing=topics['corrected'] is not None)
    log('warming up the solver (compiling the kernels on a first run) ...')
    warm_up_s = replica.warm_up()
    rows = []
    inputs_topics = [t for t in (estimates, topics['walking']) if t is not None]
    for bag_message in reader.messages(inputs_topics):
        msg = bag_message.message
        if bag_message.topic != estimates:
            replica.on_walking(msg, bag_message.log_time)
            continue
        queue = answers.get(_key(msg.header))
        row = replica.on_estimate(msg, bag_message.log_time, queue.popleft() if queue else None)
        if row is not None:
            if touchdowns.get(row.key):
                row.touchdown = touchdowns[row.key].popleft()[0]
            rows.append(row)
    replica.finish()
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
                             _cell(r.touchdown), _cell(r.residual), _cell(normalised)])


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
                    touchdown_topic=args.touchdown_topic)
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
