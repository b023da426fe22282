"""The ROS 2 node: a perceived foothold height (μ, σ) in, the height to plan with out.

Topics (names are the ``node.*_topic`` parameters, remappable):

- ``surface_estimate`` (in, geometry_msgs/PoseWithCovarianceStamped, best effort,
  keep last ``node.input_qos_depth``): μ = ``pose.pose.position.z``,
  σ² = ``pose.covariance[14]``.
- ``walking_parameters`` (in, std_msgs/Float64MultiArray, same QoS): values
  labelled by ``layout.dim[i].label``; applied through the ``walking.*``
  parameters, so the topic and the parameter services share one validation.
- ``corrected_surface`` (out, PoseWithCovarianceStamped, reliable, keep last 10):
  the estimate with ``position.z`` = z_exp,opt.
- ``/diagnostics`` (out, diagnostic_msgs/DiagnosticArray, every
  ``node.diagnostics_period``).

Threading. The executor only validates, answers from the K-curve cache (one
convolution + argmin, well under a millisecond) and publishes. A cache miss is
handed to one worker thread (the only thread that simulates)
through a one-slot mailbox: a newer estimate replaces a queued one (counted as
superseded). Each estimate gets at most one answer: the worker's, if it comes
before the deadline (arrival + ``walking.step_duration`` ×
``node.deadline_fraction``), otherwise the solver's fallback (cached curve, else
μ + last offset, else μ), published by a steady-clock timer of the executor at
the deadline; the late full result is then discarded, its curve stays cached.
Walking parameters the model cannot walk at all (no flat-ground periodic gait, or
every simulated run falls) are answered with μ and a warning, not as a fault.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Float64MultiArray

from ground_height_corrector.model import params
from ground_height_corrector.ros import diagnostics as diag
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import jit_cache
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.ros.events import no_event_handlers
from ground_height_corrector.solver import (
    LatencyStats, Solution, Solver, WALKING_FIELDS, walking_key)

NODE_NAME = params.NODE_NAME
FAULTS_ENV = 'GROUND_HEIGHT_CORRECTOR_TEST_FAULTS'
OUTPUT_QOS_DEPTH = 10
JOIN_TIMEOUT = 1.5          # [s] longest wait for the worker in close(), all calls together
# [s] main's wait for a worker still inside a kernel after SIGINT/SIGTERM: a kernel cannot be
# interrupted, and its result would not be published any more; the process exits in < 2 s.
SHUTDOWN_JOIN_TIMEOUT = 0.5
# What building a Scenario (the pattern and the flat-ground periodic gait) raises when the
# model cannot walk the walking parameters at all; see GroundHeightCorrector._gait_falls.
GAIT_ERRORS = (RuntimeError, ArithmeticError, np.linalg.LinAlgError)


class StartupError(Exception):
    """The node cannot start (bad parameter file or value); the message says why."""


class InjectedFault(RuntimeError):
    """Raised in the worker by the fault-injection test hook."""


@dataclasses.dataclass(frozen=True)
class FaultInjection:
    """Test hook (off by default): slow down or break the worker's full solves.

    ``solve_delay`` [s] is waited before each full solve (not before cached
    answers); ``fault_every`` = n > 0 makes every n-th full solve raise
    :class:`InjectedFault` after that wait. From the environment:
    ``GROUND_HEIGHT_CORRECTOR_TEST_FAULTS="delay=0.3,fault=1"``.
    """

    solve_delay: float = 0.0
    fault_every: int = 0

    @property
    def active(self) -> bool:
        """True if the hook changes anything."""
        return self.solve_delay > 0.0 or self.fault_every > 0

    @classmethod
    def from_env(cls, environ=None) -> 'FaultInjection':
        """Parse ``GROUND_HEIGHT_CORRECTOR_TEST_FAULTS`` (absent or empty: no faults)."""
        text = (os.environ if environ is None else environ).get(FAULTS_ENV, '').strip()
        values = {}
        for item in filter(None, (part.strip() for part in text.split(','))):
            key, _, value = item.partition('=')
            try:
                if key == 'delay':
                    values['solve_delay'] = max(0.0, float(value))
                elif key == 'fault':
                    values['fault_every'] = max(0, int(value))
                else:
                    raise ValueError(key)
            except ValueError:
                raise StartupError(f'{FAULTS_ENV}: cannot parse {item!r} '
                                   '(expected delay=<seconds>,fault=<n>)') from None
        return cls(**values)


@dataclasses.dataclass(eq=False)
class Request:
    """One accepted estimate on its way to an answer."""

    seq: int
    msg: PoseWithCovarianceStamped
    mu: float
    sigma: float
    walking: object                 # params.WalkingParams current at arrival
    arrival: float                  # time.monotonic() at the subscription callback
    deadline: float                 # time.monotonic() by which an answer must be out
    state: str = 'pending'          # 'pending', 'answered', 'fallback', 'superseded'


def _qos_in(depth: int) -> QoSProfile:
    # Best effort + volatile: matches reliable and best-effort publishers alike. The
    # schema keeps node.input_qos_depth >= 5.
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def _qos_out() -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=OUTPUT_QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class GroundHeightCorrector(Node):
    """Ground-height correction node; see the module docstring for the contract."""

    def __init__(self, *, faults: FaultInjection | None = None, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._faults = FaultInjection.from_env() if faults is None else faults
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._worker: threading.Thread | None = None
        self._startup_error: BaseException | None = None
        self._queued: Request | None = None
        self._active: Request | None = None
        self._seq = 0
        self._full_solves = 0
        self._simulation_total_ms = 0.0
        self._last_stamp_ns: int | None = None
        self._backwards_run = 0                  # stamp_backwards rejections in a row
        self._walking_received = False
        self._applying_topic = False
        self._last_answer = (math.nan, math.nan, 'none')     # z_exp, offset, source
        self._last_fault = ''
        self._solver: Solver | None = None
        self._warm_up_s = math.nan
        self._deadline_timer = None
        self._close_end: float | None = None
        self._falling: collections.OrderedDict[tuple, str] = collections.OrderedDict()
        self._jit_failures_start = len(jit_cache.FAILURES)
        self._counters = diag.Counters(
            ['estimates', 'published', 'deadline_misses', 'fallbacks', 'superseded',
             'late_results', 'worker_faults', 'worker_restarts', 'default_walking',
             'walking_messages', 'walking_updates', 'callback_errors', 'non_finite_results',
             'simulations', 'gait_falls', 'stamp_resets']
            + [f'rejected.{r}' for r in inputs.REJECT_REASONS + inputs.WALKING_REASONS
               + ('parameter_update',)]
            + [f'passthrough.{r}' for r in inputs.PASSTHROUGH_REASONS])
        self._reported = self._counters.snapshot()
        self._solve_ms = LatencyStats()          # every answer's computation
        self._simulation_ms = LatencyStats()     # worker solves that simulated
        self._latency_ms = LatencyStats()        # estimate arrival -> publish
        self._config: params.Config | None = None
        # One logger object per warner: rclpy fixes the severity of a call site (here the
        # warner's one log call) per logger object and raises ValueError if it changes.
        name = self.get_logger().name
        self._warn = diag.RateLimitedWarner(rclpy.logging.get_logger(name).warning,
                                            self._warn_period)
        self._error = diag.RateLimitedWarner(rclpy.logging.get_logger(name).error,
                                             self._warn_period)
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def _warn_period(self) -> float:
        return self._config.node.warn_rate_limit if self._config is not None else 0.0

    # -- start-up -------------------------------------------------------------------------
    def _start(self) -> None:
        self._config = self._declare_parameters()
        node = self._config.node
        if self._faults.active:
            self.get_logger().warning(f'TEST FAULT INJECTION ACTIVE: {self._faults}')
        try:
            self._output = self.create_publisher(PoseWithCovarianceStamped, node.output_topic,
                                                 _qos_out())
            for topic in (node.surface_topic, node.walking_topic):
                self.resolve_topic_name(topic)
        except Exception as exc:  # noqa: BLE001 - NameValidationException or RCLError
            raise StartupError(f'invalid topic name: {str(exc).split(", at ")[0]}') from None
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._solver = Solver(self._config)
        self._guard_jit_cache()
        self._start_worker(warm_up=True)
        while not self._ready.wait(0.05):
            if not self.context.ok():
                raise ExternalShutdownException()
        if self._startup_error is not None:
            raise StartupError(f'warm-up failed: {type(self._startup_error).__name__}: '
                               f'{self._startup_error}')
        failures = jit_cache.FAILURES.since(self._jit_failures_start)
        if failures:
            self.get_logger().warning(jit_cache.describe(failures))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # One callback group each, so that in a multi-threaded executor a walking update
        # and an estimate can run side by side. Shared state is under self._lock or
        # replaced whole; each callback still never runs concurrently with itself.
        self._deadline_timer = self.create_timer(1.0, self._on_deadline, clock=steady,
                                                 autostart=False,
                                                 callback_group=MutuallyExclusiveCallbackGroup())
        self._diagnostics_timer = self.create_timer(
            node.diagnostics_period, self._publish_diagnostics, clock=steady,
            callback_group=MutuallyExclusiveCallbackGroup())
        # Subscribe last: the first estimate finds the kernels compiled. No QoS event
        # handlers (see ros/events.py): in a multi-threaded executor they delay every
        # message by up to several hundred ms. The requested QoS (best effort, volatile)
        # is compatible with every publisher anyway.
        self.create_subscription(PoseWithCovarianceStamped, node.surface_topic,
                                 self._on_estimate, _qos_in(node.input_qos_depth),
                                 callback_group=MutuallyExclusiveCallbackGroup(),
                                 event_callbacks=no_event_handlers())
        self.create_subscription(Float64MultiArray, node.walking_topic, self._on_walking,
                                 _qos_in(node.input_qos_depth),
                                 callback_group=MutuallyExclusiveCallbackGroup(),
                                 event_callbacks=no_event_handlers())
        self.get_logger().info(
            f'ready: numba kernels warmed up in {self._warm_up_s:.2f} s on '
            f'{self._solver.num_threads} threads; {self.resolve_topic_name(node.surface_topic)}'
            f' -> {self.resolve_topic_name(node.output_topic)}, walking parameters on '
            f'{self.resolve_topic_name(node.walking_topic)}, deadline '
            f'{1e3 * self._deadline_s(self._config):.0f} ms')

    def _guard_jit_cache(self) -> None:
        """Say where numba caches the kernels if not where asked; survive a broken cache."""
        dispatchers = jit_cache.package_dispatchers()
        jit_cache.guard(dispatchers)
        self._jit_failures_start = len(jit_cache.FAILURES)
        for problem in jit_cache.location_problems(dispatchers):
            self.get_logger().warning(problem)

    def _declare_parameters(self) -> params.Config:
        try:
            defaults = params.load_config()
        except params.ConfigError as exc:
            raise StartupError(str(exc)) from None
        overrides = getattr(self, '_parameter_overrides', {})
        for name, value, descriptor in rosparams.declarations(defaults):
            try:
                self.declare_parameter(name, value, descriptor)
            except (ParameterException, TypeError, ValueError) as exc:
                given = overrides.get(name)
                reason = rosparams.explain_rejection(
                    name, value, None if given is None else given.value, exc)
                raise StartupError(f'invalid parameter {reason}') from None
        declared = self.list_parameters([], 0).names
        ours, others = rosparams.unknown_overrides(overrides, declared)
        if ours:
            raise StartupError(f'unknown parameter(s) {ours}; check the spelling in the '
                               'parameter file')
        if others:
            self.get_logger().warning(f'ignoring parameter override(s) {others}')
        values = {name: self.get_parameter(name).value
                  for name, _, _ in rosparams.declarations(defaults)}
        try:
            config = params.from_dict(rosparams.nested(values))
        except params.ConfigError as exc:
            raise StartupError(f'invalid parameters: {exc}') from None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        return config

    def _warm_up(self) -> None:
        """Compile or load the kernels, then cache K for the configured walking parameters."""
        start = time.perf_counter()
        self._solver.warm_up()
        sigma = self._config.node.warm_up_sigma
        if sigma > 0.0:
            self._solver.solve(0.0, sigma, self._config.walking)
        self._warm_up_s = time.perf_counter() - start

    # -- parameters -----------------------------------------------------------------------
    def _validate_parameters(self, parameters) -> SetParametersResult:
        updates = [(p.name, p.value) for p in parameters if p.name.split('.', 1)[0]
                   in params.SCHEMA]
        try:
            rosparams.validate_update(self._config, updates)
        except params.ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        updates = [(p.name, p.value) for p in parameters if p.name.split('.', 1)[0]
                   in params.SCHEMA]
        if not updates:
            return
        with self._lock:
            self._config = rosparams.validate_update(self._config, updates)
        if any(name.startswith('walking.') for name, _ in updates):
            self._walking_received = True
            self._counters.add('walking_updates')
        text = 'parameters set: ' + ', '.join(f'{name} = {value}' for name, value in updates)
        if self._applying_topic:         # two call sites: rclpy fixes the severity of each
            self.get_logger().debug(text)
        else:
            self.get_logger().info(text)

    def _count_rejected_update(self, result: SetParametersResult) -> None:
        if not result.successful:
            self._counters.add('rejected.parameter_update')
            self._warn('parameter_update', f'parameter update rejected: {result.reason}')

    def set_parameters(self, parameter_list):
        """Set parameters one by one (see rclpy); rejected updates are counted and logged."""
        results = super().set_parameters(parameter_list)
        for result in results:
            self._count_rejected_update(result)
        return results

    def set_parameters_atomically(self, parameter_list):
        """Set parameters atomically (see rclpy); a rejected update is counted and logged."""
        result = super().set_parameters_atomically(parameter_list)
        self._count_rejected_update(result)
        return result

    # -- inputs ---------------------------------------------------------------------------
    def _reject(self, rejection: inputs.Rejection, consequence: str) -> None:
        self._counters.add(f'rejected.{rejection.reason}')
        self._warn(rejection.reason, f'{rejection.message}; {consequence}')

    def _on_walking(self, msg: Float64MultiArray) -> None:
        try:
            current = {f: getattr(self._config.walking, f) for f in WALKING_FIELDS}
            parsed = inputs.parse_walking(msg, current)
            if isinstance(parsed, inputs.Rejection):
                self._reject(parsed, 'message ignored, walking parameters unchanged')
                return
            changed = [Parameter(f'walking.{name}', Parameter.Type.DOUBLE, value)
                       for name, value in parsed.items() if not value == current[name]]
            if not changed:
                self._walking_received = True
                return
            # The parameter path: the same validation as the parameter services.
            self._applying_topic = True
            try:
                result = super().set_parameters_atomically(changed)
            finally:
                self._applying_topic = False
            if not result.successful:
                self._reject(inputs.Rejection('walking_out_of_range',
                                              f'walking_parameters rejected: {result.reason}'),
                             'walking parameters unchanged')
        except Exception as exc:  # noqa: BLE001 - the node must survive any message
            self._callback_error('walking_parameters', exc)
        finally:
            self._counters.add('walking_messages')       # handled (applied or rejected)

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        arrival = time.monotonic()
        try:
            self._handle_estimate(msg, arrival)
        except Exception as exc:  # noqa: BLE001 - the node must survive any message
            self._callback_error('surface_estimate', exc)

    def _handle_estimate(self, msg, arrival: float) -> None:
        self._counters.add('estimates')
        config = self._config
        checked = inputs.check_estimate(
            msg, max_variance=config.node.max_variance,
            unknown_covariance=config.node.unknown_covariance,
            last_stamp_ns=self._last_stamp_ns, backwards_before=self._backwards_run,
            stamp_reset_after=config.node.stamp_reset_after)
        if isinstance(checked, inputs.Rejection):
            if checked.reason == 'stamp_backwards':
                self._backwards_run += 1
            self._reject(checked, 'nothing published for it')
            return
        if checked.clock_reset:
            self._counters.add('stamp_resets')
            self._warn('stamp_reset',
                       f'{self._backwards_run + 1} surface estimates in a row stamped before '
                       f'{self._last_stamp_ns * 1e-9:.9f} s: taking it as a reset of the '
                       f'publisher clock, stamps are now checked from '
                       f'{checked.stamp_ns * 1e-9:.9f} s')
        self._backwards_run = 0
        self._last_stamp_ns = checked.stamp_ns
        walking = config.walking
        if not self._walking_received:
            self._counters.add('default_walking')
            self._warn('default_walking',
                       'no walking parameters received yet: using the configured ones '
                       f'(step_length {walking.step_length} m, step_duration '
                       f'{walking.step_duration} s, swing_height {walking.swing_height} m)')
        with self._lock:
            # A starved executor may run this before the deadline timer: an estimate whose
            # deadline has passed gets its fallback first, instead of being superseded.
            self._answer_overdue_locked(arrival)
            self._seq += 1
            request = Request(self._seq, msg, checked.mu, checked.sigma, walking, arrival,
                              arrival + self._deadline_s(config))
        if checked.passthrough is not None:
            self._counters.add(f'passthrough.{checked.passthrough}')
            self._warn(f'passthrough.{checked.passthrough}', {
                'zero_variance': 'surface estimate with zero variance: publishing μ unchanged',
                'covariance_all_zero': 'surface estimate covariance is all zeros (not filled '
                                       'in?): publishing μ unchanged',
                'unknown_covariance': 'surface estimate covariance unknown (covariance[0] == '
                                      '-1): publishing μ unchanged (node.unknown_covariance '
                                      '= passthrough)',
            }[checked.passthrough])
            with self._lock:
                self._publish_locked(request, request.mu, 0.0, 'passthrough', None)
            return
        with self._lock:
            falls = self._falling.get(walking_key(walking))
            if falls is not None:        # known: the model cannot walk these parameters
                self._publish_gait_falls_locked(request, falls, 0.0)
                return
        try:
            cached = self._solver.solve_cached(request.mu, request.sigma, walking)
        except Exception as exc:  # noqa: BLE001 - let the worker (and its fault path) answer
            self._callback_error('cached answer', exc)
            cached = None
        with self._lock:
            if cached is not None and self._all_falls(cached):
                self._publish_all_falls_locked(request, cached)
                return
            if cached is not None:
                self._publish_locked(request, cached.z_exp, cached.offset, cached.source,
                                     cached.compute_ms)
                return
            if self._queued is not None and self._queued.state == 'pending':
                self._queued.state = 'superseded'
                self._counters.add('superseded')
            self._queued = request
            self._wake.notify()
        self._arm_deadline()

    # -- answers --------------------------------------------------------------------------
    @staticmethod
    def _deadline_s(config) -> float:
        return config.walking.step_duration * config.node.deadline_fraction

    def _publish_locked(self, request: Request, z_exp: float, offset: float, source: str,
                        compute_ms: float | None, fallback: bool = False) -> None:
        """Publish the one answer of ``request`` (caller holds the lock)."""
        if not math.isfinite(z_exp):
            self._counters.add('non_finite_results')
            self._error('non_finite_result', f'non-finite corrected height from {source}; '
                        'publishing μ unchanged')
            z_exp, offset, source = request.mu, 0.0, 'mu'
        request.state = 'fallback' if fallback else 'answered'
        # An answer supersedes every older estimate still waiting: outputs stay in order.
        for other in (self._active, self._queued):
            if other is not None and other.seq < request.seq and other.state == 'pending':
                other.state = 'superseded'
                self._counters.add('superseded')
        source_msg = request.msg
        out = PoseWithCovarianceStamped()
        out.header = source_msg.header
        out.pose.pose.position.x = source_msg.pose.pose.position.x
        out.pose.pose.position.y = source_msg.pose.pose.position.y
        out.pose.pose.position.z = float(z_exp)
        out.pose.pose.orientation = source_msg.pose.pose.orientation
        out.pose.covariance = source_msg.pose.covariance
        try:
            self._output.publish(out)
        except Exception as exc:  # noqa: BLE001 - e.g. the context is shutting down
            if not self._stop.is_set() and self.context.ok():
                self._error('publish', f'publishing the corrected surface failed: {exc}')
            return
        self._counters.add('published')
        self._counters.add(f'answers.{source}')
        if compute_ms is not None:
            self._solve_ms.add(compute_ms)
        self._latency_ms.add(1e3 * (time.monotonic() - request.arrival))
        self._last_answer = (float(z_exp), float(offset), source)

    def _all_falls(self, solution) -> bool:
        """Tell whether every simulated run of the answer's K curve fell."""
        curve = getattr(solution, 'curve', None)
        return curve is not None and bool(
            np.all(curve.k >= self._config.indicator.fall_penalty))

    def _walking_text(self, walking) -> str:
        return ', '.join(f'{f} {getattr(walking, f)}' for f in WALKING_FIELDS)

    def _publish_gait_falls_locked(self, request: Request, reason: str,
                                   compute_ms: float | None) -> None:
        """Answer μ: the flat-ground gait itself falls for these walking parameters."""
        self._counters.add('gait_falls')
        self._publish_locked(request, request.mu, 0.0, 'gait_falls', compute_ms)
        self._warn('gait_falls', f'the model falls on flat ground with the walking parameters '
                   f'({self._walking_text(request.walking)}): {reason}; publishing μ '
                   'unchanged')

    def _publish_all_falls_locked(self, request: Request, solution) -> None:
        """Answer μ: every simulated run falls, K is the fall penalty everywhere."""
        self._counters.add('gait_falls')
        self._publish_locked(request, request.mu, 0.0, 'all_falls', solution.compute_ms)
        self._warn('all_falls', 'every simulated run falls with the walking parameters '
                   f'({self._walking_text(request.walking)}; K is the fall penalty on the '
                   'whole grid): publishing μ unchanged')

    def _publish_fallback_locked(self, request: Request, why: str) -> None:
        try:
            solution = self._solver.fallback(request.mu, request.sigma, request.walking)
            z_exp, offset, source = solution.z_exp, solution.offset, solution.source
            compute_ms = solution.compute_ms
            if self._all_falls(solution):
                z_exp, offset, source = request.mu, 0.0, 'mu'
        except Exception as exc:  # noqa: BLE001 - the last resort is μ itself
            self._callback_error('fallback', exc)
            z_exp, offset, source, compute_ms = request.mu, 0.0, 'mu', None
        self._counters.add('fallbacks')
        self._counters.add(f'fallback.{source}')
        self._publish_locked(request, z_exp, offset, f'fallback_{source}', compute_ms,
                             fallback=True)
        self._warn(f'fallback.{why}', f'{why}: published the fallback ({source}) for '
                   f'the estimate μ = {request.mu:.4f} m, σ = {request.sigma:.4f} m')

    def _arm_deadline(self) -> None:
        """Point the deadline timer at the earliest open deadline (executor only)."""
        with self._lock:
            pending = [r.deadline for r in (self._active, self._queued)
                       if r is not None and r.state == 'pending']
            timer = self._deadline_timer
            if timer is None:
                return
            if not pending:
                timer.cancel()
                return
            remaining = max(1e-4, min(pending) - time.monotonic())
            timer.timer_period_ns = int(remaining * 1e9)
            timer.reset()
        executor = self.executor
        if executor is not None:
            executor.wake()      # a multi-threaded executor may be waiting on the old timeout

    def _answer_overdue_locked(self, now: float) -> None:
        """Publish the fallback of every pending estimate whose deadline has passed."""
        for request in sorted((r for r in (self._active, self._queued)
                               if r is not None and r.state == 'pending'
                               and now >= r.deadline - 1e-4), key=lambda r: r.seq):
            if request.state != 'pending':
                continue
            self._counters.add('deadline_misses')
            self._publish_fallback_locked(request, 'deadline missed')

    def _on_deadline(self) -> None:
        try:
            with self._lock:
                self._answer_overdue_locked(time.monotonic())
            self._arm_deadline()
        except Exception as exc:  # noqa: BLE001 - the node must survive
            self._callback_error('deadline', exc)

    # -- worker ---------------------------------------------------------------------------
    def _start_worker(self, warm_up: bool = False) -> None:
        thread = threading.Thread(target=self._worker_main, args=(warm_up,),
                                  name='ghc-solver', daemon=True)
        self._worker = thread
        thread.start()

    def _worker_main(self, warm_up: bool) -> None:
        if warm_up:
            try:
                self._warm_up()
            except BaseException as exc:  # noqa: BLE001 - reported by the constructor
                self._startup_error = exc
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
                self._callback_error('worker', exc)

    def _solve(self, request: Request):
        self._full_solves += 1
        faults = self._faults
        if faults.solve_delay > 0.0 and self._stop.wait(faults.solve_delay):
            return None
        if faults.fault_every > 0 and self._full_solves % faults.fault_every == 0:
            raise InjectedFault(f'injected fault in full solve #{self._full_solves}')
        start = time.perf_counter()
        self._solver.prepare()      # the batch's helpers wake while the Scenario is built
        reason = self._gait_falls(request.walking)
        if reason is not None:
            return Solution(request.mu, request.sigma, request.mu, 0.0, 'gait_falls', 0,
                            1e3 * (time.perf_counter() - start))
        return self._solver.solve(request.mu, request.sigma, request.walking)

    def _gait_falls(self, walking) -> str | None:
        """Why the model cannot walk ``walking`` at all, or None (worker thread).

        Building the Scenario finds the flat-ground periodic gait; if there is none, every
        run falls and no K curve exists. That is a property of the parameters, not a
        fault of the worker: remembered (as many as the K-curve cache holds) and answered
        with μ at once from then on.
        """
        key = walking_key(walking)
        if key in self._falling:
            return self._falling[key]
        try:
            self._solver.scenario(walking)        # cached: the solve below reuses it
        except GAIT_ERRORS as exc:
            reason = f'{type(exc).__name__}: {exc}'
            with self._lock:
                self._falling[key] = reason
                while len(self._falling) > self._config.node.cache_size:
                    self._falling.popitem(last=False)
            return reason
        return None

    def _deliver(self, request: Request, solution) -> None:
        if solution.simulated:
            self._simulation_ms.add(solution.compute_ms)
            self._counters.add('simulations')
            self._simulation_total_ms += solution.compute_ms
        with self._lock:
            self._active = None
            if self._stop.is_set():
                return
            if request.state == 'pending':
                if time.monotonic() <= request.deadline and solution.source == 'gait_falls':
                    self._publish_gait_falls_locked(
                        request, self._falling.get(walking_key(request.walking), 'falls'),
                        solution.compute_ms)
                elif time.monotonic() <= request.deadline and self._all_falls(solution):
                    self._publish_all_falls_locked(request, solution)
                elif time.monotonic() <= request.deadline:
                    self._publish_locked(request, solution.z_exp, solution.offset,
                                         solution.source, solution.compute_ms)
                else:            # the deadline timer is late: answer now, as a miss
                    self._counters.add('deadline_misses')
                    self._publish_fallback_locked(request, 'deadline missed')
            elif request.state == 'fallback':
                self._counters.add('late_results')   # never published; the curve is cached

    def _worker_fault(self, request: Request, exc: Exception) -> None:
        self._counters.add('worker_faults')
        self._last_fault = f'{type(exc).__name__}: {exc}'
        self._error('worker_fault', f'solver worker failed ({self._last_fault}); publishing '
                    'the fallback and restarting the worker')
        with self._lock:
            self._active = None
            if self._stop.is_set():
                return
            self._counters.add('worker_restarts')
            self._start_worker()         # waits for the lock, then serves the next estimate
            if request.state == 'pending':
                try:
                    self._publish_fallback_locked(request, 'worker fault')
                except Exception as inner:  # noqa: BLE001 - the restart is what matters
                    self._last_fault += f'; fallback failed: {inner}'

    # -- diagnostics ----------------------------------------------------------------------
    def diagnostic_values(self) -> dict:
        """Return the key-values of the diagnostics status (also handy for tests)."""
        counts = self._counters.snapshot()
        solver = self._solver
        z_exp, offset, source = self._last_answer
        walking = self._config.walking
        worker = self._worker
        values = {
            'solve_ms_last': self._solve_ms.last,
            'solve_ms_p50': self._solve_ms.percentile(50),
            'solve_ms_p99': self._solve_ms.percentile(99),
            'simulation_ms_last': self._simulation_ms.last,
            'simulation_ms_p99': self._simulation_ms.percentile(99),
            'simulations': counts['simulations'],
            'simulation_s_total': 1e-3 * self._simulation_total_ms,
            'latency_ms_p50': self._latency_ms.percentile(50),
            'latency_ms_p99': self._latency_ms.percentile(99),
            'deadline_ms': 1e3 * self._deadline_s(self._config),
            'estimates': counts['estimates'],
            'published': counts['published'],
            'deadline_misses': counts['deadline_misses'],
            'fallbacks': counts['fallbacks'],
            'superseded': counts['superseded'],
            'late_results': counts['late_results'],
            'stamp_resets': counts['stamp_resets'],
            'rejected_total': sum(v for k, v in counts.items() if k.startswith('rejected.')),
        }
        values.update({k: v for k, v in counts.items() if k.startswith('rejected.')})
        values.update({k: v for k, v in counts.items() if k.startswith('passthrough.')})
        values.update({k: v for k, v in counts.items() if k.startswith(('fallback.',
                                                                        'answers.'))})
        values.update({
            'default_walking': counts['default_walking'],
            'walking_messages': counts['walking_messages'],
            'walking_updates': counts['walking_updates'],
            'walking': (f'step_length={walking.step_length} step_duration='
                        f'{walking.step_duration} swing_height={walking.swing_height} '
                        f'double_support_ratio={walking.double_support_ratio}'),
            'cache_hits': solver.cache_hits if solver else 0,
            'cache_misses': solver.cache_misses if solver else 0,
            'cache_extensions': solver.extensions if solver else 0,
            'last_z_exp_m': z_exp,
            'last_offset_m': offset,
            'last_source': source,
            'threads': solver.num_threads if solver else 0,
            'warm_up_s': self._warm_up_s,
            'worker_alive': bool(worker is not None and worker.is_alive()),
            'worker_faults': counts['worker_faults'],
            'worker_restarts': counts['worker_restarts'],
            'last_fault': self._last_fault or 'none',
            'callback_errors': counts['callback_errors'],
            'non_finite_results': counts['non_finite_results'],
            'gait_falls': counts['gait_falls'],
            'numba_cache_failures': len(jit_cache.FAILURES) - self._jit_failures_start,
        })
        return values

    def _publish_diagnostics(self) -> None:
        try:
            counts = self._counters.snapshot()
            delta = {k: v - self._reported.get(k, 0) for k, v in counts.items()}
            self._reported = counts
            worker = self._worker
            level, message = diag.level_of(
                worker_ok=worker is not None and worker.is_alive(),
                faults=delta['worker_faults'] + delta['callback_errors'],
                deadline_misses=delta['deadline_misses'],
                rejected=sum(v for k, v in delta.items() if k.startswith('rejected.')),
                fallbacks=delta['fallbacks'], gait_falls=delta['gait_falls'])
            self._diagnostics.publish(diag.status_array(
                self.get_clock().now().to_msg(), level, message, self.diagnostic_values(),
                hardware_id=self.get_fully_qualified_name()))
        except Exception as exc:  # noqa: BLE001 - the node must survive
            self._callback_error('diagnostics', exc)

    def _callback_error(self, where: str, exc: Exception) -> None:
        self._counters.add('callback_errors')
        self._error(f'callback.{where}', f'unexpected error in {where}: '
                    f'{type(exc).__name__}: {exc}')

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

    def destroy_node(self):
        """Join the worker, then destroy the node."""
        self.close()
        return super().destroy_node()


def _check_params_files(args) -> None:
    """Fail early, with one clear line, on a --params-file that cannot be read."""
    for flag, path in zip(args, args[1:]):
        if flag != '--params-file':
            continue
        try:
            params.read_yaml(path)
        except params.ConfigError as exc:
            if 'ros__parameters' in str(exc):
                continue       # maybe parameters of other nodes only; rcl decides
            raise StartupError(str(exc)) from None


def _one_line(message) -> str:
    return ' '.join(str(message).split())


def main(argv=None, *, hard_exit: bool = True) -> int:
    """Run the node until SIGINT/SIGTERM; 0 on a clean shutdown, 1 on a start-up error.

    A signal during a long solve: the worker is waited for at most
    ``SHUTDOWN_JOIN_TIMEOUT``; if it is still inside a kernel then (which cannot be
    interrupted, and whose result would not be published any more), the process ends
    with ``os._exit`` after the ROS shutdown instead of running interpreter
    finalisation next to a kernel that keeps both cores busy (``hard_exit=False``
    returns instead, for callers that keep the process).
    """
    args = list(sys.argv if argv is None else argv)
    logger = rclpy.logging.get_logger(NODE_NAME)
    try:
        _check_params_files(args)
        rclpy.init(args=args)
    except StartupError as exc:
        logger.fatal(_one_line(exc))
        return 1
    except Exception as exc:  # noqa: BLE001 - rcl argument errors
        logger.fatal(_one_line(str(exc).split(', at ')[0]))
        return 1
    node = None
    code = 0
    stuck = False
    try:
        node = GroundHeightCorrector()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        logger.fatal(_one_line(exc))
        code = 1
    except Exception as exc:  # noqa: BLE001 - one line, the traceback at debug level
        if not rclpy.ok():
            pass        # SIGINT/SIGTERM shut the context down under the executor: clean
        else:
            logger.fatal(_one_line(f'unexpected error: {type(exc).__name__}: {exc}'))
            logger.debug(traceback.format_exc())
            code = 1
    finally:
        if node is not None:
            stuck = not node.close(SHUTDOWN_JOIN_TIMEOUT)
            node.destroy_node()
        rclpy.try_shutdown()
    if stuck and hard_exit:
        logger.info('solver worker still inside a kernel at shutdown: exiting without '
                    'waiting for it')
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == '__main__':
    sys.exit(main())
