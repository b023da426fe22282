"""The node's parameters: declared from the schema, validated as a whole, applied.

Validation and application are separate callbacks (rclpy's set-parameters pattern):
an update is checked against the whole configuration before it is accepted, and an
accepted one replaces the node's configuration whole. The ``walking_parameters``
topic goes through the same path as a parameter service call.
"""

from __future__ import annotations

from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult

from ground_height_corrector.model import params
from ground_height_corrector.ros import lifecycle
from ground_height_corrector.ros import parameters as rosparams


class StartupError(lifecycle.TransitionFailure):
    """The node cannot start (bad parameter file or value); the message says why."""


class NodeParameters:
    """Declare, read, validate and apply the node's parameters (the node is wiring)."""

    def __init__(self, node):
        self.node = node
        self._applying_topic = False

    def declare(self) -> params.Config:
        """Declare every schema parameter (overrides checked); return the configuration."""
        node = self.node
        try:
            defaults = params.load_config()
        except params.ConfigError as exc:
            raise StartupError(str(exc)) from None
        overrides = getattr(node, '_parameter_overrides', {})
        rosparams.read_off_as_off(overrides)
        for name, value, descriptor in rosparams.declarations(defaults):
            try:
                node.declare_parameter(name, value, descriptor)
            except (ParameterException, TypeError, ValueError) as exc:
                given = overrides.get(name)
                reason = rosparams.explain_rejection(
                    name, value, None if given is None else given.value, exc)
                raise StartupError(f'invalid parameter {reason}') from None
        declared = node.list_parameters([], 0).names
        ours, others = rosparams.unknown_overrides(overrides, declared)
        if ours:
            raise StartupError(f'unknown parameter(s) {ours}; check the spelling in the '
                               'parameter file')
        if others:
            node.get_logger().warning(f'ignoring parameter override(s) {others}')
        config = self.read()
        node.add_on_set_parameters_callback(self.validate)
        node.add_post_set_parameters_callback(self.apply)
        return config

    def read(self) -> params.Config:
        """Return the current parameter values, validated as a whole (configure reads them)."""
        values = {f'{group}.{name}': self.node.get_parameter(f'{group}.{name}').value
                  for group, specs in params.SCHEMA.items() for name in specs}
        try:
            return params.from_dict(rosparams.nested(values))
        except params.ConfigError as exc:
            raise StartupError(f'invalid parameters: {exc}') from None

    def validate(self, parameters) -> SetParametersResult:
        """Accept an update only if the whole configuration stays valid."""
        try:
            rosparams.validate_update(self.node.config, rosparams.schema_updates(parameters))
        except params.ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply(self, parameters) -> None:
        """Replace the node's configuration by the accepted update; tell the parts concerned."""
        node = self.node
        updates = rosparams.schema_updates(parameters)
        if not updates:
            return
        node._config = rosparams.validate_update(node.config, updates)
        if any(name.startswith('walking.') for name, _ in updates):
            if node.inputs is not None:      # None while unconfigured
                node.inputs.walking_received = True
            node.stats.add('walking_updates')
        if any(name.startswith('sensor_model.') for name, _ in updates) and node.feedback:
            node.feedback.configure(node.config.sensor_model)
        text = 'parameters set: ' + ', '.join(f'{name} = {value}' for name, value in updates)
        if self._applying_topic:         # two call sites: rclpy fixes the severity of each
            node.get_logger().debug(text)
        else:
            node.get_logger().info(text)

    def set_walking(self, updates) -> tuple[bool, str]:
        """Apply walking_parameters through the parameter path (the services' validation)."""
        self._applying_topic = True
        try:
            result = self.node.set_parameters_from_topic(
                [Parameter(name, Parameter.Type.DOUBLE, value) for name, value in updates])
        finally:
            self._applying_topic = False
        return result.successful, result.reason

    def count_rejected(self, result: SetParametersResult) -> None:
        """Count and warn (rate-limited) an update the validation refused."""
        if not result.successful:
            self.node.stats.add('rejected.parameter_update')
            self.node.log.warn('parameter_update', f'parameter update rejected: {result.reason}')
