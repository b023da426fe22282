"""ROS parameters from the one schema: declarations, descriptors, validation of updates.

Every entry of ``params.SCHEMA`` becomes a ROS parameter ``group.name`` whose
default is the packaged YAML's value (no second copy of a number here) and whose
descriptor carries the range, unit and meaning. Run-time updates — from the
parameter services and from the ``walking_parameters`` topic alike — are checked
by :func:`validate_update`, i.e. by the same ``Spec.check`` and consistency rules
the ROS-free core applies when it loads a file.
"""

from __future__ import annotations

import array
from typing import Any, Iterable, Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from ground_height_corrector.model import params

# Parameters that may change while the node runs; everything else is read-only
# (model, simulation and solver parameters define the cached K curves; topics and
# QoS are fixed once the node has subscribed).
RUNTIME_GROUPS = ('walking',)
RUNTIME_NODE_PARAMETERS = ('node.deadline_fraction', 'node.max_variance',
                           'node.unknown_covariance', 'node.warn_rate_limit')


def is_runtime(name: str) -> bool:
    """Tell whether the parameter ``name`` may be set while the node runs."""
    group, _, field = name.partition('.')
    spec = params.SCHEMA.get(group, {}).get(field)
    return (group in RUNTIME_GROUPS or name in RUNTIME_NODE_PARAMETERS
            or (spec is not None and spec.runtime))


def describe(name: str, spec: params.Spec) -> ParameterDescriptor:
    """Build the ParameterDescriptor of one schema entry."""
    unit = f'[{spec.unit}] ' if spec.unit else ''
    constraints = []
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    if spec.low is not None:
        constraints.append(f'{">" if spec.low_open else ">="} {spec.low:g}')
    if spec.high is not None:
        constraints.append(f'<= {spec.high:g}')
    descriptor = ParameterDescriptor(
        name=name,
        description=f'{unit}{spec.doc}'.strip(),
        additional_constraints='; '.join(constraints),
        read_only=not is_runtime(name))
    # The ROS ranges are closed; an open lower bound (> low) is enforced by the
    # schema check in the set-parameters callback.
    if spec.kind is float and spec.low is not None and spec.high is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.kind is int and spec.low is not None and spec.high is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return descriptor


def to_ros(value: Any) -> Any:
    """Convert a config value to a ROS parameter value (tuples become lists)."""
    if isinstance(value, tuple):
        return list(value)
    return value


def from_ros(value: Any) -> Any:
    """Convert a ROS parameter value to what the schema expects (arrays become lists)."""
    if isinstance(value, (array.array, tuple)) or type(value).__name__ == 'ndarray':
        return list(value)
    return value


def declarations(config: params.Config) -> list[tuple[str, Any, ParameterDescriptor]]:
    """``(name, default, descriptor)`` for every schema entry, defaults from ``config``.

    An empty list default (``solver.swing_heights: []``) has no ROS type (rclpy would
    take it for a byte array and refuse a list of doubles later): it is declared unset
    with dynamic typing, and an unset value reads back as [] (``nested``).
    """
    flat = config.flat_items()
    out = []
    for group, specs in params.SCHEMA.items():
        for field, spec in specs.items():
            name = f'{group}.{field}'
            descriptor = describe(name, spec)
            value = to_ros(flat[name])
            if spec.kind is list and not value:
                value = None
                descriptor.dynamic_typing = True
            out.append((name, value, descriptor))
    return out


def read_off_as_off(overrides: dict) -> list[str]:
    """Turn a bare ``off`` that YAML read as false back into 'off'; return the names fixed.

    ROS parameter files and ``-p name:=off`` are YAML 1.1, where off is a boolean, so
    ``sensor_model.mode: off`` would arrive as false and be refused as the wrong type.
    ``overrides`` is the node's name -> rclpy Parameter mapping, changed in place.
    """
    from rclpy.parameter import Parameter
    fixed = []
    for name, parameter in list(overrides.items()):
        group, _, field = name.partition('.')
        spec = params.SCHEMA.get(group, {}).get(field)
        if (spec is not None and spec.kind is str and 'off' in spec.choices
                and parameter.value is False):
            overrides[name] = Parameter(name, Parameter.Type.STRING, 'off')
            fixed.append(name)
    return fixed


def nested(flat: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``{'group.name': v}`` into ``{'group': {'name': v}}`` (values converted from ROS)."""
    out: dict[str, dict[str, Any]] = {}
    for name, value in flat.items():
        group, field = name.split('.', 1)
        out.setdefault(group, {})[field] = _unset_list(name, from_ros(value))
    return out


def _unset_list(name: str, value: Any) -> Any:
    """Read an unset (None) list parameter as the empty list (see ``declarations``)."""
    group, _, field = name.partition('.')
    spec = params.SCHEMA.get(group, {}).get(field)
    if value is None and spec is not None and spec.kind is list:
        return []
    return value


def validate_update(config: params.Config, updates: Iterable[tuple[str, Any]]
                    ) -> params.Config:
    """Return the config with ``updates`` applied; raise ConfigError with the reason.

    Each value passes its ``Spec.check``; the result passes the same consistency
    checks as a loaded file (e.g. the simulated horizon must hold enough steps of
    the new ``step_duration``).
    """
    groups: dict[str, dict[str, Any]] = {}
    for name, value in updates:
        group, _, field = name.partition('.')
        spec = params.SCHEMA.get(group, {}).get(field)
        if spec is None:
            raise params.ConfigError(f'{name}: unknown parameter')
        groups.setdefault(group, {})[field] = spec.check(name, _unset_list(name, from_ros(value)))
    return config.replace(**groups)


def schema_updates(parameters) -> list[tuple[str, Any]]:
    """``(name, value)`` of the rclpy Parameters that belong to a schema group."""
    return [(p.name, p.value) for p in parameters if p.name.split('.', 1)[0] in params.SCHEMA]


def unknown_overrides(overrides: Iterable[str], declared: Iterable[str]) -> tuple[list, list]:
    """Split parameter overrides nobody declared: (in a schema group, elsewhere)."""
    declared = set(declared)
    ours, others = [], []
    for name in sorted(set(overrides) - declared):
        if name.startswith('qos_overrides.'):
            continue
        (ours if name.split('.', 1)[0] in params.SCHEMA else others).append(name)
    return ours, others


def explain_rejection(name: str, default: Any, given: Any, exc: Exception) -> str:
    """One line on why declaring ``name`` with the value ``given`` failed.

    rclpy checks the descriptor (type and closed range) when it applies a
    parameter override; the schema says the same in the package's words.
    """
    group, _, field = name.partition('.')
    spec = params.SCHEMA[group][field]
    if given is not None:
        if type(given) is not type(to_ros(default)) and not (
                isinstance(given, (list, tuple)) and isinstance(default, (list, tuple))):
            hint = ''
            if spec.kind is float and isinstance(given, int) and not isinstance(given, bool):
                hint = f' (write {given}.0)'
            return (f'{name} = {given!r}: expected a {_KIND_NAMES.get(spec.kind, "value")}, '
                    f'got {type(given).__name__}{hint}')
        try:
            spec.check(name, from_ros(given))
        except params.ConfigError as reason:
            return str(reason)
    return f'{name}: {exc}'


_KIND_NAMES = {float: 'floating-point number', int: 'integer', str: 'string', list: 'list',
               bool: 'boolean'}


def markdown_table(config: params.Config | None = None) -> str:
    """Render every node parameter as a Markdown table (for the README).

    Default, unit, range and meaning come from the packaged YAML and the schema,
    so the table cannot drift from what the node declares.
    """
    config = params.load_config() if config is None else config
    rows = ['| parameter | default | unit | allowed | set at run time | meaning |',
            '|---|---|---|---|---|---|']
    for name, value, descriptor in declarations(config):
        group, field = name.split('.', 1)
        spec = params.SCHEMA[group][field]
        if value is None and spec.kind is list:
            value = []
        shown = (', '.join(map(str, value)) or '[]') if isinstance(value, list) else repr(value)
        rows.append(f'| `{name}` | `{shown}` | {spec.unit or "-"} '
                    f'| {descriptor.additional_constraints or "-"} '
                    f'| {"no" if descriptor.read_only else "yes"} '
                    f'| {spec.doc.replace("|", chr(92) + "|")} |')
    return '\n'.join(rows) + '\n'
