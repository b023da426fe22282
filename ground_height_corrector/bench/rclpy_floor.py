"""Item 7's reference: the corrector's ROS surface with no corrector behind it.

What a node with this contract costs in rclpy alone, measured beside the corrector in
the same run (``bench_varying``): the same parameters (every schema entry, the same
descriptors), subscriptions (QoS, a callback group each, no QoS event handlers),
lifecycle publishers and services, timers and ``~/reset_sensor_model``; a walking
message is mirrored into the ``walking.*`` parameters through
``set_parameters_atomically`` as the corrector does, and an estimate is answered at once
with the corrector's two output messages (z = μ). Nothing is validated, solved or
counted: the difference to the corrector is the corrector's own work, the floor is
rclpy's executor, the parameter path and DDS.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ground_height_corrector.model import params
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.node import input_qos
from ground_height_corrector.ros import outputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.ros.events import no_event_handlers


class RclpyFloorNode(LifecycleNode):
    """A bare node with the corrector's topics, services, timers and messages.

    It takes the corrector's constructor arguments (``context``, ``namespace``,
    ``parameter_overrides``), configures and activates itself, and answers
    ``diagnostic_values()['walking_messages']`` and ``close()`` as the bench asks of a
    node under test.
    """

    def __init__(self, **node_kwargs):
        super().__init__('ground_height_corrector', **node_kwargs)
        self._config = params.load_config()
        for name, value, descriptor in rosparams.declarations(self._config):
            self.declare_parameter(name, value, descriptor)
        self._walking_messages = 0
        self._seq = 0
        self.trigger_configure()
        self.trigger_activate()

    @property
    def config(self) -> params.Config:
        """The packaged configuration its topics come from (as the corrector's ``config``)."""
        return self._config

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Create what the corrector creates when it configures."""
        node = self._config.node
        self._corrected = self.create_lifecycle_publisher(
            PoseWithCovarianceStamped, node.output_topic, outputs.output_qos())
        self._events = self.create_lifecycle_publisher(
            DiagnosticArray, outputs.EVENTS_TOPIC,
            outputs.output_qos(outputs.EVENTS_QOS_DEPTH))
        if node.markers:
            from visualization_msgs.msg import MarkerArray
            from ground_height_corrector.ros.marker_output import TOPIC
            self.create_lifecycle_publisher(MarkerArray, TOPIC, outputs.output_qos())
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, lambda: None, clock=steady, autostart=False,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(node.diagnostics_period,
                          lambda: self._diagnostics.publish(DiagnosticArray()),
                          clock=steady, callback_group=MutuallyExclusiveCallbackGroup())
        qos = input_qos(node.input_qos_depth)
        inputs = [(PoseWithCovarianceStamped, node.surface_topic, self._on_estimate),
                  (Float64MultiArray, node.walking_topic, self._on_walking),
                  (PointStamped, node.touchdown_topic, lambda msg: None)]
        if node.prediction in params.STATE_PREDICTIONS:     # as the corrector: auto listens
            inputs.append((Float64MultiArray, node.robot_state_topic, lambda msg: None))
        for msg_type, topic, callback in inputs:
            self.create_subscription(msg_type, topic, callback, qos,
                                     callback_group=MutuallyExclusiveCallbackGroup(),
                                     event_callbacks=no_event_handlers())
        self.create_service(Trigger, '~/reset_sensor_model', lambda request, response: response,
                            callback_group=MutuallyExclusiveCallbackGroup())
        return super().on_configure(state)

    def _on_walking(self, msg) -> None:
        values = {dim.label: value for dim, value in zip(msg.layout.dim, msg.data)}
        self.set_parameters_atomically(
            [Parameter(f'walking.{name}', Parameter.Type.DOUBLE, float(values[name]))
             for name in WALKING_FIELDS if name in values])
        self._walking_messages += 1

    def _on_estimate(self, msg) -> None:
        mu = msg.pose.pose.position.z
        sigma = math.sqrt(max(0.0, msg.pose.covariance[14]))
        self._seq += 1
        self._corrected.publish(outputs.corrected_surface(msg, mu))
        self._events.publish(outputs.solver_event(msg, 'answer', 'floor', self._seq, mu,
                                                  sigma, self._config.walking))

    def diagnostic_values(self) -> dict:
        """Return the one count the bench waits on: walking messages handled."""
        return {'walking_messages': self._walking_messages}

    def close(self, timeout: float = 0.0) -> bool:
        """Nothing to stop: no worker."""
        return True
