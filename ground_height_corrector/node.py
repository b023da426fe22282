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
- ``touchdown`` (in, geometry_msgs/PointStamped, same QoS as the inputs):
  ``point.z`` = measured height of the foothold, header = the header of the
  estimate it was planned from; teaches the sensor model (``runtime/feedback.py``).
- ``robot_state`` (in, std_msgs/Float64MultiArray, same QoS): the robot's state,
  labelled like ``walking_parameters`` (``z``, ``z_rate``, ``phi``, ``phi_rate``,
  ``phase``; optional ``stance_foot``, ``stance_height``, ``other_height``,
  ``stance_plan``, ``other_plan``, ``stamp``; ``ros/inputs.parse_robot_state``).
  Subscribed with ``node.prediction: auto`` (the default) or ``state_plan``: each estimate
  is answered by the look-ahead from the newest valid state (the candidate offsets, each
  walking its own plan); older than ``node.robot_state_max_age`` or implausible -> the
  periodic answer, counted as ``state_fallback.<reason>`` and warned; never received
  under ``auto`` -> the periodic answer, counted as ``state_absent``, not warned.
- ``odometry`` + ``imu`` (in, nav_msgs/Odometry + sensor_msgs/Imu, same QoS; the
  ``node.odometry_topic``, ``node.imu_topic``): with ``node.robot_state_source:
  odometry_imu`` the robot state of each estimate is built from them, the walking
  parameters and the touchdowns instead of read from ``robot_state``
  (``ros/state_source.py``, ``ros/state_bridge.py``); refused ones counted as
  ``rejected.state_bridge.<reason>`` and warned.
- ``~/markers`` (out, visualization_msgs/MarkerArray, reliable, keep last 10; on unless
  ``node.markers: false``, at most ``node.markers_max_rate`` per second): RViz markers
  of each answer (μ ± 2σ, z_exp, swing apex; coloured by P_fall; ``ros/marker_output.py``).
- ``/diagnostics`` (out, diagnostic_msgs/DiagnosticArray, every
  ``node.diagnostics_period``, and at once after a reset of the sensor model).
- ``~/solver_events`` (out, diagnostic_msgs/DiagnosticArray, reliable, keep last 100):
  how each answer came about and which estimates the worker solved (``ros/outputs.py``),
  for recordings and their replay.
- ``~/reset_sensor_model`` (service, std_srvs/Trigger): forget what was learned.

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

Lifecycle. A managed node (``rclpy.lifecycle``): configure reads and validates the
parameters, compiles or loads the kernels and caches the warm-up curve (then logs
``ready``); activate starts answering; deactivate stops answering and keeps the
caches; cleanup and shutdown release everything, the worker joined. With
``node.autostart`` (the default) the constructor configures and activates.
Transition results and the entities cleanup releases: ``ros/lifecycle.py``.

Parts. Input checks: ``ros/inputs.py``; which answer: ``runtime/policy.py``;
mailbox, deadlines and worker: ``runtime/dispatch.py``; counters and latencies:
``runtime/stats.py``; publishing: ``ros/outputs.py``; the status:
``ros/diagnostics.py``; the learned sensor model: ``runtime/feedback.py``.
The node itself declares the parameters, creates the
entities and hands every callback to one of them.
"""

from __future__ import annotations

import os
import sys
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ground_height_corrector import jit_cache
from ground_height_corrector import table as ktable
from ground_height_corrector.model import params
from ground_height_corrector.ros import diagnostics as diag
from ground_height_corrector.ros.deadline import DeadlineTimer
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import lifecycle
from ground_height_corrector.ros.marker_output import COUNTERS as MARKER_COUNTERS, MarkerOutput
from ground_height_corrector.ros.events import no_event_handlers
from ground_height_corrector.ros.node_parameters import NodeParameters, StartupError
from ground_height_corrector.ros.outputs import Outputs
from ground_height_corrector.ros import state_source
from ground_height_corrector.runtime.dispatch import Dispatcher, JOIN_TIMEOUT, Refinement
from ground_height_corrector.runtime import feedback as sensor_feedback
from ground_height_corrector.runtime.faults import FaultInjection
from ground_height_corrector.runtime.log import Log
from ground_height_corrector.runtime.stats import Stats
from ground_height_corrector.runtime.warm_up import warm_up
from ground_height_corrector.solver import Solver

NODE_NAME = params.NODE_NAME
# [s] main's wait for a worker still inside a kernel after SIGINT/SIGTERM: a kernel cannot be
# interrupted, and its result would not be published any more; the process exits in < 2 s.
SHUTDOWN_JOIN_TIMEOUT = 0.5


def input_qos(depth: int) -> QoSProfile:
    # Best effort + volatile: matches reliable and best-effort publishers alike. The
    # schema keeps node.input_qos_depth >= 5.
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


class GroundHeightCorrector(LifecycleNode):
    """Ground-height correction node; see the module docstring for the contract.

    The node declares the parameters, creates the ROS entities and hands every
    callback to a part: ``inputs`` (checks), ``dispatcher`` (answers, worker,
    deadlines), ``outputs`` (publishers), ``stats`` and ``log``.
    """

    def __init__(self, *, faults: FaultInjection | None = None, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._config: params.Config | None = None
        self.deadline = DeadlineTimer(self)
        self._jit_failures_start = len(jit_cache.FAILURES)
        self.dispatcher: Dispatcher | None = None
        self.inputs = self.outputs = self.state_source = None
        self._faults = faults
        self.feedback: sensor_feedback.SensorFeedback | None = None
        self.stats = Stats(inputs.COUNTERS + lifecycle.COUNTERS + sensor_feedback.COUNTERS
                           + state_source.COUNTERS + MARKER_COUNTERS)
        # One logger object per warner: rclpy fixes the severity of a call site (here the
        # warner's one log call) per logger object and raises ValueError if it changes.
        name = self.get_logger().name
        self.log = Log(rclpy.logging.get_logger(name).warning,
                       rclpy.logging.get_logger(name).error, self._warn_period, self.stats.add)
        self.lifecycle = lifecycle.Lifecycle(self, self.get_logger().error)
        self.parameters = NodeParameters(self)
        try:
            self._config = self.parameters.declare()
            if self._config.node.autostart:
                self.lifecycle.autostart()
        except BaseException:
            self.close()
            raise

    @property
    def config(self) -> params.Config:
        """The current parameters (replaced whole by every accepted update)."""
        return self._config

    def _warn_period(self) -> float:
        return self._config.node.warn_rate_limit if self._config is not None else 0.0

    # -- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state):
        """Read the parameters, warm up the solver, create the entities (see ros/lifecycle)."""
        return self.lifecycle.run('configure', self._start, undo=self._release)

    def on_activate(self, state):
        """Start answering estimates: lifecycle publishers enabled."""
        return self.lifecycle.run('activate', lambda: self._set_active(state, True))

    def on_deactivate(self, state):
        """Stop answering; waiting estimates get no answer; caches are kept."""
        return self.lifecycle.run('deactivate', lambda: self._set_active(state, False))

    def on_cleanup(self, state):
        """Release everything configure created; the worker is joined."""
        return self.lifecycle.run('cleanup', self._release)

    def on_shutdown(self, state):
        """Release everything (from any state)."""
        return self.lifecycle.run('shutdown', self._release)

    def on_error(self, state):
        """After a failed transition: release everything, back to unconfigured."""
        return self.lifecycle.run('error processing', self._release)

    def _set_active(self, state, active: bool) -> None:
        if not active:
            self.lifecycle.active = False
        entities = super().on_activate(state) if active else super().on_deactivate(state)
        if entities != lifecycle.TransitionCallbackReturn.SUCCESS:
            raise lifecycle.TransitionFailure('a managed entity refused the transition')
        if active:
            self.lifecycle.active = True
        else:
            self.stats.add('dropped_at_deactivate', self.dispatcher.drop_pending())
        if not self.lifecycle.autostarting:
            self.get_logger().info('active: answering estimates' if active else
                                   'inactive: estimates are not answered, caches kept')

    def _release(self) -> None:
        self.lifecycle.active = False
        if not self.close():
            self.get_logger().warning('solver worker still inside a kernel: it ends with it')
        self.lifecycle.release_entities()
        self.dispatcher = self.inputs = self.outputs = self.feedback = self.state_source = None
        self.deadline.timer = None

    # -- start-up -------------------------------------------------------------------------
    def _start(self) -> None:
        self._config = self.parameters.read()
        node = self._config.node
        faults = self._faults
        try:
            faults = FaultInjection.from_env() if faults is None else faults
        except params.ConfigError as exc:
            raise StartupError(str(exc)) from None
        self.lifecycle.mark()
        if faults.active:
            self.get_logger().warning(f'TEST FAULT INJECTION ACTIVE: {faults}')
        self.state_source = state_source.OdometryImuSource.create(self, self._config, self.stats,
                                                                  self.log)
        markers = MarkerOutput.create(self, self._config, self.stats, self.log.error)
        try:
            self.outputs = Outputs(self, node.output_topic, self.log.error,
                                   node.risk_topic if self._config.solver.swing_heights else None,
                                   listeners=(markers and markers.answered,
                                              self.state_source and self.state_source.answered))
            for topic in (node.surface_topic, node.walking_topic, node.touchdown_topic,
                          node.robot_state_topic, node.odometry_topic, node.imu_topic):
                self.resolve_topic_name(topic)
        except Exception as exc:  # noqa: BLE001 - NameValidationException or RCLError
            raise StartupError(f'invalid topic name: {str(exc).split(", at ")[0]}') from None
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        try:
            table = ktable.use_configured(self._config, self.get_logger().warning)
        except ktable.TableError as exc:
            raise StartupError(str(exc)) from None
        solver = Solver(self._config, table=table)
        self.dispatcher = Dispatcher(solver, self.outputs.emit, stats=self.stats, log=self.log,
                                     schedule=self.deadline.schedule,
                                     before_solve=faults if faults.active else None,
                                     refinement=Refinement(self._config.solver.table_refine),
                                     solved=self.outputs.solved, answered=self.outputs.answered,
                                     prediction=node.prediction,
                                     state_max_age=node.robot_state_max_age)
        self.feedback = sensor_feedback.SensorFeedback(self._config, self.stats, self.log)
        self.get_logger().info(self.feedback.start())
        self.inputs = inputs.Inputs(self.stats, self.log, self.dispatcher.submit,
                                    self.parameters.set_walking, self.feedback, self.state_source)
        jit_start = self._guard_jit_cache()
        self.dispatcher.start(self._warm_up)
        while not self.dispatcher.wait_ready(0.05):
            if not self.context.ok():
                raise ExternalShutdownException()
        error = self.dispatcher.startup_error
        if error is not None:
            raise StartupError(f'warm-up failed: {type(error).__name__}: {error}')
        failures = jit_cache.FAILURES.since(jit_start)
        if failures:
            self.get_logger().warning(jit_cache.describe(failures))
        self._create_entities(node)
        self.get_logger().info(
            f'ready: numba kernels warmed up in {self.dispatcher.warm_up_s:.2f} s on '
            f'{solver.num_threads} threads; {self.resolve_topic_name(node.surface_topic)}'
            f' -> {self.resolve_topic_name(node.output_topic)}, walking parameters on '
            f'{self.resolve_topic_name(node.walking_topic)}, deadline '
            f'{1e3 * inputs.deadline_s(self._config):.0f} ms')

    def _create_entities(self, node) -> None:
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # One callback group each, so that in a multi-threaded executor a walking update
        # and an estimate can run side by side. Shared state is under the dispatcher's
        # lock or replaced whole; each callback still never runs concurrently with itself.
        self.deadline.create(self._on_deadline, steady)
        self._diagnostics_timer = self.create_timer(
            node.diagnostics_period, self._publish_diagnostics, clock=steady,
            callback_group=MutuallyExclusiveCallbackGroup())
        # Subscribe last: the first estimate finds the kernels compiled. No QoS event
        # handlers (see ros/events.py): in a multi-threaded executor they delay every
        # message by up to several hundred ms. The requested QoS (best effort, volatile)
        # is compatible with every publisher anyway.
        self.create_subscription(PoseWithCovarianceStamped, node.surface_topic,
                                 self._on_estimate, input_qos(node.input_qos_depth),
                                 callback_group=MutuallyExclusiveCallbackGroup(),
                                 event_callbacks=no_event_handlers())
        self.create_subscription(Float64MultiArray, node.walking_topic, self._on_walking,
                                 input_qos(node.input_qos_depth),
                                 callback_group=MutuallyExclusiveCallbackGroup(),
                                 event_callbacks=no_event_handlers())
        self.create_subscription(PointStamped, node.touchdown_topic, self._on_touchdown,
                                 input_qos(node.input_qos_depth),
                                 callback_group=MutuallyExclusiveCallbackGroup(),
                                 event_callbacks=no_event_handlers())
        if self.state_source is not None:       # node.robot_state_source: odometry_imu
            self.state_source.subscribe(self._config, input_qos(node.input_qos_depth))
        elif node.prediction in params.STATE_PREDICTIONS:    # otherwise no subscription, no cost
            self.create_subscription(Float64MultiArray, node.robot_state_topic,
                                     self._on_robot_state, input_qos(node.input_qos_depth),
                                     callback_group=MutuallyExclusiveCallbackGroup(),
                                     event_callbacks=no_event_handlers())
        self.create_service(Trigger, '~/reset_sensor_model', self._on_reset_sensor_model,
                            callback_group=MutuallyExclusiveCallbackGroup())

    def _guard_jit_cache(self) -> int:
        """Say where numba caches the kernels if not where asked; survive a broken cache.

        Returns the count of cache failures before the warm-up.
        """
        dispatchers = jit_cache.package_dispatchers()
        jit_cache.guard(dispatchers)
        self._jit_failures_start = len(jit_cache.FAILURES)
        for problem in jit_cache.location_problems(dispatchers):
            self.get_logger().warning(problem)
        return self._jit_failures_start

    def _warm_up(self) -> None:
        """Compile or load the kernels, then cache K for the configured walking parameters."""
        warm_up(self.dispatcher.solver, self._config)

    def set_parameters(self, parameter_list):
        """Set parameters one by one (see rclpy); rejected updates are counted and logged."""
        results = super().set_parameters(parameter_list)
        for result in results:
            self.parameters.count_rejected(result)
        return results

    def set_parameters_atomically(self, parameter_list):
        """Set parameters atomically (see rclpy); a rejected update is counted and logged."""
        result = super().set_parameters_atomically(parameter_list)
        self.parameters.count_rejected(result)
        return result

    def set_parameters_from_topic(self, parameter_list):
        """Set parameters atomically, bypassing this class's counting (walking_parameters)."""
        return super().set_parameters_atomically(parameter_list)

    # -- callbacks ------------------------------------------------------------------------
    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        if not self.lifecycle.active:
            self.stats.add('inactive_estimates')
            return
        self._guarded('surface_estimate', self.inputs.estimate, msg, self.dispatcher.clock(),
                      self._config)

    def _on_walking(self, msg: Float64MultiArray) -> None:
        self._guarded('walking_parameters', self.inputs.walking, msg, self._config)

    def _on_touchdown(self, msg: PointStamped) -> None:
        self._guarded('touchdown', self.inputs.touchdown, msg, self._config.walking.step_duration)

    def _on_robot_state(self, msg: Float64MultiArray) -> None:
        self._guarded('robot_state', self.inputs.robot_state_message, msg,
                      self.dispatcher.clock(), 1e-9 * self.get_clock().now().nanoseconds)

    def _on_reset_sensor_model(self, request, response):
        try:
            response.message = self.feedback.reset()
            response.success = True
            # The status goes out at once: a recording then shows when the model was reset
            # (its sensor_model_resets count), which a replay of the touchdowns needs.
            self._publish_diagnostics()
        except Exception as exc:  # noqa: BLE001 - answer the caller, keep running
            self.log.unexpected('reset_sensor_model', exc)
            response.success, response.message = False, f'{type(exc).__name__}: {exc}'
        return response

    def _on_deadline(self) -> None:
        self._guarded('deadline', self.dispatcher.answer_overdue)

    def _publish_diagnostics(self) -> None:
        self._guarded('diagnostics', self._send_diagnostics)

    def _guarded(self, where: str, callback, *args) -> None:
        try:
            callback(*args)
        except Exception as exc:  # noqa: BLE001 - the node must survive any message
            self.log.unexpected(where, exc)

    # -- diagnostics ----------------------------------------------------------------------
    def diagnostic_values(self) -> dict:
        """Return the key-values of the diagnostics status (also handy for tests)."""
        dispatcher = self.dispatcher
        values = diag.key_values(self.stats, dispatcher.solver if dispatcher else None,
                                 dispatcher, self._config,
                                 len(jit_cache.FAILURES) - self._jit_failures_start,
                                 self.feedback)
        values['lifecycle_state'] = self._state_machine.current_state[1]
        return values

    def _send_diagnostics(self) -> None:
        level, message = diag.level_since(self.stats.since_report(),
                                          self.dispatcher.worker_alive)
        if not self.lifecycle.active and level == 'OK':
            message = diag.INACTIVE_MESSAGE
        self._diagnostics.publish(diag.status_array(
            self.get_clock().now().to_msg(), level, message, self.diagnostic_values(),
            hardware_id=self.get_fully_qualified_name()))

    # -- shutdown -------------------------------------------------------------------------
    def close(self, timeout: float = JOIN_TIMEOUT) -> bool:
        """Stop and join the worker within ``timeout``; True if it ended (``Dispatcher.close``).

        The sensor model's state file is written one last time first.
        """
        if self.feedback is not None:
            self.feedback.close()
        return self.dispatcher is None or self.dispatcher.close(timeout)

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
    interrupted, and whose result would not be published any more), the process does
    not wait for it. After the node is closed (the learned state written) and ROS shut
    down, the process ends with ``os._exit``: interpreter finalisation would only free
    memory, and it is slow next to a kernel that keeps both cores busy, or with kernels
    compiled in memory (a broken numba cache: tearing their LLVM modules down took
    1.4 s idle, over 2 s under load). ``hard_exit=False`` returns instead, for callers
    that keep the process.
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
    if stuck:
        logger.info('solver worker still inside a kernel at shutdown: exiting without '
                    'waiting for it')
    if hard_exit:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == '__main__':
    sys.exit(main())
