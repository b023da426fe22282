"""The node in-process: a probe node and the node under test, each in its own executor.

One rclpy Context, executors in threads, real DDS on loopback (``Graph``); every
wait has a timeout.
"""

import contextlib
import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ground_height_corrector.model.params import STATE_PREDICTIONS
from ground_height_corrector.node import GroundHeightCorrector
from ground_height_corrector.ros.diagnostics import STATUS_NAME
from ground_height_corrector.runtime.faults import FaultInjection
from support.messages import walking

TIMEOUT = 10.0
# A full deadline step (800 ms) unless a test is about deadlines: a solve on a
# loaded 2-core machine must not turn into a fallback where the test wants a solve.
DEFAULT_OVERRIDES = {'node.deadline_fraction': 1.0}


def wait_until(cond, predicate, timeout):
    """Wait on ``cond`` until ``predicate()`` (called under it) is truthy; return that value."""
    end = time.monotonic() + timeout
    with cond:
        while True:
            value = predicate()
            if value:
                return value
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f'timed out after {timeout} s')
            cond.wait(left)


class Probe:
    """Test-side node: publishers for the inputs, recorders for the outputs."""

    def __init__(self, context):
        self.node = rclpy.create_node('ghc_probe', context=context)
        self.cond = threading.Condition()
        self.add_endpoints()

    def add_endpoints(self):
        """Create the input publishers and output recorders on ``self.node``."""
        self._clients = {}         # (service type, name) -> client; see client()
        self.estimates = self.node.create_publisher(PoseWithCovarianceStamped,
                                                    'surface_estimate', 10)
        self.walking = self.node.create_publisher(Float64MultiArray, 'walking_parameters', 10)
        self.touchdowns = self.node.create_publisher(PointStamped, 'touchdown', 10)
        self.robot_states = self.node.create_publisher(Float64MultiArray, 'robot_state', 10)
        self.outputs = []          # (receive time, msg)
        self.statuses = []
        self.output_sub = self.node.create_subscription(
            PoseWithCovarianceStamped, 'corrected_surface', self._on_output, 10)
        self.risks = []            # footstep_risk messages (swing heights on)
        self.node.create_subscription(JointState, 'footstep_risk', self._on_risk, 10)
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on_output(self, msg):
        with self.cond:
            self.outputs.append((time.monotonic(), msg))
            self.cond.notify_all()

    def _on_risk(self, msg):
        with self.cond:
            self.risks.append(msg)
            self.cond.notify_all()

    def risk_for(self, stamp, timeout=TIMEOUT):
        """Wait for the footstep_risk message with this header stamp."""
        def find():
            for msg in self.risks:
                if (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp:
                    return msg
        return self.wait_for(find, timeout)

    def _on_diag(self, msg):
        with self.cond:
            self.statuses.extend(s for s in msg.status if s.name == STATUS_NAME)
            self.cond.notify_all()

    def wait_for(self, predicate, timeout=TIMEOUT):
        """Wait until ``predicate()`` (called under the lock) is truthy; return it."""
        return wait_until(self.cond, predicate, timeout)

    def output_for(self, stamp, timeout=TIMEOUT):
        """Wait for the corrected surface with this header stamp."""
        def find():
            for _, msg in self.outputs:
                if (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp:
                    return msg
        return self.wait_for(find, timeout)

    def client(self, srv_type, name, attempts=2):
        """Return the probe's one client for the service ``name``, once it is discovered.

        One client per service for the graph's life: every new client is a new DDS
        match, and a client created while the probe spins was once not matched within
        10 s on a loaded CI machine. A client that is not matched in time is replaced
        once before the test fails.
        """
        key = (srv_type, name)
        if key in self._clients:
            return self._clients[key]
        for _ in range(attempts):
            client = self.node.create_client(srv_type, name)
            if client.wait_for_service(timeout_sec=TIMEOUT):
                self._clients[key] = client
                return client
            self.node.destroy_client(client)
        seen = sorted(n for n, _ in self.node.get_service_names_and_types())
        raise AssertionError(f'{name} not discovered in {attempts} x {TIMEOUT} s; seen: {seen}')

    def stamps(self):
        with self.cond:
            return [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in self.outputs]


class Graph:
    """The node under test in its own executor, a probe in another, one Context."""

    def __init__(self, faults=None, overrides=None, wait_matched=True, node_class=None):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = None
        self.threads = []
        try:
            extra = {} if node_class else {'faults': faults or FaultInjection()}
            self.node = (node_class or GroundHeightCorrector)(
                context=self.context, **extra,
                parameter_overrides=[Parameter(k, value=v) for k, v in
                                     {**DEFAULT_OVERRIDES, **(overrides or {})}.items()])
            self.probe = Probe(self.context)
            self.node_executor = SingleThreadedExecutor(context=self.context)
            self.node_executor.add_node(self.node)
            self.probe_executor = SingleThreadedExecutor(context=self.context)
            self.probe_executor.add_node(self.probe.node)
            for executor in (self.node_executor, self.probe_executor):
                thread = threading.Thread(target=executor.spin, daemon=True)
                thread.start()
                self.threads.append(thread)
            if wait_matched:
                self._wait_matched()
        except BaseException:
            self.close()
            raise

    def _wait_matched(self):
        end = time.monotonic() + TIMEOUT
        while time.monotonic() < end:
            if (self.probe.estimates.get_subscription_count() >= 1
                    and self.probe.walking.get_subscription_count() >= 1
                    and self.probe.touchdowns.get_subscription_count() >= 1
                    and (self.probe.robot_states.get_subscription_count() >= 1
                         or self.node.config.node.prediction not in STATE_PREDICTIONS
                         or getattr(self.node, 'state_source', None) is not None)
                    and self.node.count_subscribers(self.node.config.node.output_topic) >= 1):
                return
            time.sleep(0.02)
        raise AssertionError('probe and node did not discover each other')

    def send(self, msg, stamp=None):
        """Publish an estimate (or walking parameters) and return its stamp."""
        if isinstance(msg, Float64MultiArray):
            self.probe.walking.publish(msg)
            return None
        self.probe.estimates.publish(msg)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def set_walking(self, **values):
        """Publish walking parameters; wait until the node has handled them."""
        handled = self.diag()['walking_messages']
        self.send(walking(**values))
        self.wait_counter('walking_messages', handled + 1)
        w = self.node.config.walking
        assert all(math.isclose(getattr(w, k), v) for k, v in values.items()), (w, values)

    def diag(self):
        """Return the node's diagnostics once no answer is half sent.

        The dispatcher publishes an answer and then counts it, both under its lock: a
        probe can hear the answer before it is counted. Taking the lock first makes every
        answer heard so far counted.
        """
        dispatcher = getattr(self.node, 'dispatcher', None)
        if dispatcher is not None:
            with dispatcher._lock:
                pass
        return self.node.diagnostic_values()

    def record_warnings(self):
        """Return a list that gets (key, message) of every warning the node logs from now on.

        Only what goes out: a warning the node's rate limit (``node.warn_rate_limit``)
        suppresses is not recorded.
        """
        logged = []
        warn = self.node.log.warn

        def recording(key, message):
            sent = warn(key, message)
            if sent:
                logged.append((key, message))
            return sent
        self.node.log.warn = recording
        return logged

    def wait_counter(self, key, at_least, timeout=TIMEOUT):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.diag()[key] >= at_least:
                return self.diag()[key]
            time.sleep(0.005)
        raise AssertionError(f'{key} stayed at {self.diag()[key]} < {at_least}')

    def close(self):
        for executor in (getattr(self, 'node_executor', None),
                         getattr(self, 'probe_executor', None)):
            if executor is not None:
                executor.shutdown(timeout_sec=2.0)
        if self.node is not None:
            assert self.node.close(), 'worker did not stop'
            self.node.destroy_node()
        if hasattr(self, 'probe'):
            self.probe.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        for thread in self.threads:
            thread.join(2.0)
            assert not thread.is_alive(), 'executor thread did not stop'


def call_service(g, srv_type, name, request, timeout=TIMEOUT):
    """Call a service of the node from the probe; wait at most ``timeout`` for the answer."""
    future = g.probe.client(srv_type, name).call_async(request)
    end = time.monotonic() + timeout
    while not future.done() and time.monotonic() < end:
        time.sleep(0.005)
    assert future.done(), f'{name} did not answer'
    return future.result()


class LifecycleClient:
    """The node's lifecycle services (``~/change_state``, ``~/get_state``) from a test node.

    One client per service for the whole test, so that repeated transitions create
    nothing new on the test side.
    """

    def __init__(self, node, node_name='/ground_height_corrector', discovery=TIMEOUT):
        self._node = node
        self._change = self._node.create_client(ChangeState, f'{node_name}/change_state')
        self._get = self._node.create_client(GetState, f'{node_name}/get_state')
        for client in (self._change, self._get):
            assert client.wait_for_service(timeout_sec=discovery)

    @staticmethod
    def _result(future, timeout):
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.002)
        assert future.done(), 'lifecycle service did not answer'
        return future.result()

    def change(self, transition: str, timeout=60.0) -> bool:
        """Request a transition by label (``configure``, ``activate``, ...); its success."""
        request = ChangeState.Request(transition=Transition(label=transition))
        return self._result(self._change.call_async(request), timeout).success

    def state(self, attempt=2.0) -> str:
        """Return the node's current state label (``unconfigured``, ``inactive``, ...).

        GetState is idempotent, so it is asked again every ``attempt`` s: just after
        discovery a service's response can be lost before the node's response writer
        has matched this client (what ``wait_for_service`` does not wait for).
        """
        end = time.monotonic() + TIMEOUT
        while True:
            future = self._get.call_async(GetState.Request())
            try:
                return self._result(future, min(attempt, end - time.monotonic())
                                    ).current_state.label
            except AssertionError:
                self._get.remove_pending_request(future)
                if time.monotonic() >= end:
                    raise


@contextlib.contextmanager
def graph(**kwargs):
    g = Graph(**kwargs)
    try:
        yield g
    finally:
        g.close()
