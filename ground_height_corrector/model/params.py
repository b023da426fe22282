"""Parameters: one YAML file (ROS params-file format) into frozen, validated objects.

The packaged ``config/ground_height_corrector.yaml`` is the single source of the
default values; this module holds only the *schema* (type, range, unit, meaning)
of every parameter. A user file is merged over the packaged defaults, so a team
with another robot writes only the entries it changes. The ROS node declares its
parameters from the same schema (ranges become parameter descriptors), so the
node and the ROS-free core can never disagree about a name or a bound.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Mapping

import yaml

NODE_NAME = 'ground_height_corrector'
GRAVITY = 9.81  # [m/s^2]
# The cost indicators ``indicator.names`` may list; ``indicators.COST_INDICATORS`` defines
# each (a test keeps the two in step). Named here so that this module, the bottom of
# ``model/``, imports nothing from the rest of the package.
COST_INDICATOR_NAMES = ('abs_phi_max', 'phi_range', 'neg_phi_min', 'pos_phi_max',
                        'abs_phi_con1', 'abs_phi_con2', 'L0_min_drop', 't_sat',
                        'cop_margin_loss')

_HERE = os.path.dirname(os.path.abspath(__file__))


class ConfigError(ValueError):
    """A parameter file or value that cannot be used (missing, wrong type, out of range)."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """Schema of one parameter: type, closed range or choices, unit and meaning."""

    kind: type
    low: float | None = None
    high: float | None = None
    unit: str = ''
    doc: str = ''
    choices: tuple[str, ...] = ()
    low_open: bool = False   # True: the value must be strictly above `low`
    runtime: bool = False    # may change while the node runs (see ros/parameters.is_runtime)

    def check(self, name: str, value: Any) -> Any:
        """Return ``value`` converted to the spec's type, or raise ConfigError."""
        if self.kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f'{name}: expected a number, got {value!r}')
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f'{name}: must be finite, got {value!r}')
        elif self.kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f'{name}: expected an integer, got {value!r}')
        elif self.kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f'{name}: expected true or false, got {value!r}')
            return value
        elif self.kind is str:
            if value is False and 'off' in self.choices:
                value = 'off'        # YAML 1.1 (ROS parameter files, -p x:=off): off is false
            if not isinstance(value, str):
                raise ConfigError(f'{name}: expected a string, got {value!r}')
            if self.choices and value not in self.choices:
                raise ConfigError(f'{name}: {value!r} is not one of {list(self.choices)}')
            return value
        elif self.kind is list:
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f'{name}: expected a list, got {value!r}')
            return tuple(value)
        if self.low is not None:
            if self.low_open and not value > self.low:
                raise ConfigError(f'{name} = {value} must be > {self.low} {self.unit}'.rstrip())
            if not self.low_open and value < self.low:
                raise ConfigError(f'{name} = {value} must be >= {self.low} {self.unit}'.rstrip())
        if self.high is not None and value > self.high:
            raise ConfigError(f'{name} = {value} must be <= {self.high} {self.unit}'.rstrip())
        return value


# The schema. Group -> field -> Spec. Field order is the dataclass field order.
# Where K comes from (node.prediction); the node, the dispatcher and the demo share it.
# auto: the look-ahead from a fresh, valid robot state, the periodic answer otherwise.
PREDICTIONS = ('auto', 'periodic', 'state_plan')
# The predictions that read the robot_state topic.
STATE_PREDICTIONS = ('auto', 'state_plan')
# Where the node's robot state comes from (node.robot_state_source).
STATE_SOURCES = ('topic', 'odometry_imu')

SCHEMA: dict[str, dict[str, Spec]] = {
    'robot': {
        'body_mass': Spec(float, 0.0, 1000.0, 'kg', 'upper-body point mass m_b', low_open=True),
        'foot_mass': Spec(float, 0.0, 200.0, 'kg', 'point mass of each leg at the foot',
                          low_open=True),
        'body_pitch_inertia': Spec(float, 0.0, 500.0, 'kg m^2', 'upper-body pitch inertia',
                                   low_open=True),
        'body_height': Spec(float, 0.0, 3.0, 'm', 'body mass height above the ground plane',
                            low_open=True),
        'sole_length': Spec(float, 0.0, 1.0, 'm', 'foot sole length', low_open=True),
    },
    'contact': {
        'stiffness': Spec(float, 0.0, 1e8, 'N/m', 'vertical contact spring per foot',
                          low_open=True),
        'damping': Spec(float, 0.0, 1e6, 'N s/m', 'vertical contact damper per foot'),
    },
    'stabilizer': {
        'kp': Spec(float, 0.0, 1e6, 'N m/rad', 'PD stiffness of T_stab'),
        'kd': Spec(float, 0.0, 1e5, 'N m s/rad', 'PD damping of T_stab'),
        'limit_mode': Spec(str, unit='', doc='T_stab saturation: weight or contact force',
                           choices=('weight', 'force')),
    },
    # Corrections of the reduced model towards the robot it stands for (fitted by
    # ``ground-height-corrector calibrate``; derivations in model/dynamics.py). Not robot
    # properties: the multibody validation never sees them. The defaults switch them off.
    'calibration': {
        'torque_limit_scale': Spec(float, 0.0, 2.0, '-',
                                   'share of the T_stab limit the real feet deliver',
                                   low_open=True),
        'slip_moment_arm': Spec(float, -0.5, 0.5, 'm',
                                'pitch moment per newton on a foot sliding forward'),
        'slip_speed': Spec(float, 0.0, 10.0, 'm/s', 'sliding speed of full friction',
                           low_open=True),
        'toe_clearance': Spec(float, -0.1, 0.1, 'm',
                              'swing-foot clearance lost to the real toe at the plate edge'),
        'roll_over_impulse': Spec(float, 0.0, 1e4, 'N m s',
                                  'unmet T_stab impulse that rolls a real foot over its '
                                  'edge (0: off)'),
        'load_limit': Spec(float, 0.0, 2.0, '-',
                           'T_stab cap per newton of foot load, in half soles (0: off)'),
    },
    'walking': {
        'step_length': Spec(float, 0.0, 1.5, 'm', 'step length s'),
        'step_duration': Spec(float, 0.2, 5.0, 's', 'footstep period T'),
        'swing_height': Spec(float, 0.0, 0.5, 'm', 'swing-foot apex height h', low_open=True),
        'double_support_ratio': Spec(float, 0.02, 0.6, '-', 'double-support time / T'),
    },
    'simulation': {
        'dt': Spec(float, 1e-5, 0.01, 's', 'fixed RK4 time step'),
        'horizon': Spec(float, 0.5, 60.0, 's', 'simulated time per run'),
        'change_footstep': Spec(int, 2, 50, '-', 'first touchdown on the changed ground'),
        'periodic_tolerance': Spec(float, 1e-14, 1e-3, '-', 'periodic-state residual'),
        'periodic_max_iterations': Spec(int, 1, 100, '-', 'Newton iterations, periodic state'),
    },
    'falls': {
        'phi_limit': Spec(float, 0.01, 1.0, 'rad', '|φ| beyond this is a fall'),
        'max_vertical_offset': Spec(float, 0.01, 10.0, 'm', '|z_FoR| beyond this diverged'),
        'max_pitch_rate': Spec(float, 0.1, 1000.0, 'rad/s', '|φ̇| beyond this diverged'),
    },
    'indicator': {
        'names': Spec(list, doc='indicators combined into K'),
        'weights': Spec(list, doc='weight of each indicator'),
        'scales': Spec(list, doc='normalising scale of each indicator'),
        'fall_penalty': Spec(float, 0.0, 1e6, '-',
                             'K of a run that falls (expected_cost); weight of P_fall '
                             '(fall_probability)'),
        'objective': Spec(str, doc='expected_cost: eq. 5; fall_probability: '
                                   'fall_penalty·P_fall + E[K | no fall]',
                          choices=('expected_cost', 'fall_probability')),
    },
    'solver': {
        'distribution': Spec(str, doc='height-error distribution',
                             choices=('truncated_gaussian', 'uniform')),
        'n_sigma': Spec(float, 0.5, 6.0, '-', 'truncated Gaussian support in σ'),
        'grid_points': Spec(int, 5, 4001, '-', 'simulated z̃ samples on [-l, l]'),
        'min_half_width': Spec(float, 1e-4, 1.0, 'm', 'smallest grid half-width l'),
        'max_half_width': Spec(float, 1e-3, 2.0, 'm', 'largest grid half-width l'),
        'min_sigma': Spec(float, 0.0, 0.1, 'm', 'σ below this returns μ'),
        'num_threads': Spec(int, 0, 256, '-', 'numba threads (0 = all cores)'),
        'table_file': Spec(str, doc='K table (table build) answering gaits inside it at '
                                    'once; empty: none'),
        'table_required': Spec(bool, doc='a table_file that cannot be used stops the start '
                                         '(false: warn, run without it)'),
        'table_refine': Spec(str, doc='exact solve after a table answer, for the cache: '
                                      'repeated (a gait answered from the table before), '
                                      'always, never',
                             choices=('repeated', 'always', 'never')),
        'swing_heights': Spec(list, unit='m', doc='candidate swing-foot apex heights of the '
                              'step onto the estimated foothold; empty: off'),
        'swing_cost': Spec(float, 0.0, 1e6, '-', 'price in J per cm of swing height away '
                           'from walking.swing_height'),
        'plan_offsets': Spec(list, unit='m', doc='candidate offsets δ of the look-ahead '
                             '(node.prediction: state_plan), each walked on its own plan'),
        'plan_nodes': Spec(int, 2, 64, '-', 'equal-probability error nodes per look-ahead '
                           'candidate'),
        'plan_further_steps': Spec(int, 1, 4, 'steps', 'steps the look-ahead simulates after '
                                   'the touchdown'),
        'plan_min_risk': Spec(float, 0.0, 1.0, '-', 'the look-ahead\'s answer only where it '
                              'predicts that planning at μ falls with at least this '
                              'probability; below, the periodic answer (0: always)'),
    },
    'node': {
        'surface_topic': Spec(str, doc='surface estimate input topic'),
        'walking_topic': Spec(str, doc='walking parameter input topic'),
        'output_topic': Spec(str, doc='corrected surface output topic'),
        'risk_topic': Spec(str, doc='per-estimate swing height and risk output topic '
                           '(published only with solver.swing_heights)'),
        'input_qos_depth': Spec(int, 5, 1000, '-', 'keep-last depth of the subscriptions'),
        'deadline_fraction': Spec(float, 0.01, 1.0, '-', 'deadline as fraction of T'),
        'max_variance': Spec(float, 0.0, 100.0, 'm^2', 'largest accepted σ²', low_open=True),
        'unknown_covariance': Spec(str, doc='covariance[0] == -1 handling',
                                   choices=('reject', 'passthrough')),
        'stamp_reset_after': Spec(int, 0, 1000, '-',
                                  'estimates stamped backwards in a row taken as a clock '
                                  'reset (0: never)'),
        'diagnostics_period': Spec(float, 0.05, 60.0, 's', '/diagnostics period'),
        'warn_rate_limit': Spec(float, 0.0, 600.0, 's', 'repeat period of one warning'),
        'cache_size': Spec(int, 1, 1024, '-', 'K curves kept'),
        'warm_up_sigma': Spec(float, 0.0, 1.0, 'm',
                              'σ whose K curve for the configured walking is cached at start'),
        'touchdown_topic': Spec(str, doc='touchdown (measured foothold height) input topic'),
        'autostart': Spec(bool, doc='configure and activate at start (false: unconfigured '
                                    'until a lifecycle manager configures it)'),
        'robot_state_topic': Spec(str, doc='robot state input topic (for prediction: auto, '
                                           'state_plan)'),
        'prediction': Spec(str, doc='auto: the look-ahead from a fresh, valid robot_state, '
                                    'the periodic answer without one (no warning while no '
                                    'state was ever received); periodic: eq. 5 on the '
                                    'cached flat-ground K curve, robot_state unread; '
                                    'state_plan: the look-ahead, a missing state warned',
                           choices=PREDICTIONS),
        'robot_state_max_age': Spec(float, 0.001, 10.0, 's',
                                    'an older robot state gets the periodic answer'),
        'markers': Spec(bool, doc='publish RViz markers of every answer on ~/markers '
                                  '(visualization_msgs/MarkerArray)'),
        'markers_max_rate': Spec(float, 0.0, 1000.0, 'Hz', 'at most this many marker arrays '
                                 'per second; answers beyond it draw none (0: no bound)'),
        'robot_state_source': Spec(str, doc='topic: the labelled robot_state topic; '
                                   'odometry_imu: built from odometry_topic, imu_topic, the '
                                   'walking parameters and the touchdowns',
                                   choices=STATE_SOURCES),
        'odometry_topic': Spec(str, doc='nav_msgs/Odometry input (robot_state_source: '
                                        'odometry_imu)'),
        'imu_topic': Spec(str, doc='sensor_msgs/Imu input (robot_state_source: odometry_imu)'),
        'odometry_frame': Spec(str, doc='required header.frame_id of the odometry (empty: the '
                                        "frame of the estimate it is used for)"),
        'base_frame': Spec(str, doc='required child_frame_id of the odometry (empty: any)'),
        'imu_frame': Spec(str, doc='required header.frame_id of the IMU (empty: any)'),
        'gyro_limit': Spec(float, 0.1, 1000.0, 'rad/s', "the gyro's range: a reading at it is "
                           'saturated and the IMU message rejected'),
        'body_offset': Spec(float, -2.0, 2.0, 'm', "the model's body mass above the odometry "
                            "base frame's origin, along its z axis"),
        'reanchor_plan': Spec(bool, doc='the controller moves its plan of both footholds it '
                              'stands on by the error measured at each touchdown (the demo '
                              'robot does); false: footholds stay planned as answered'),
        'subtract_compression': Spec(bool, doc="subtract the model's contact compression "
                                     '(m g / k_c per loaded foot) from the odometry height '
                                     "(false: the odometry is of the model's own body)"),
    },
    # The sensor-error model learned from touchdowns (sensor_model.py). Run-time settable:
    # what only changes how the stored touchdowns are weighted or used (they are refitted);
    # read-only: what sizes the history or defines what a stored touchdown means (the state
    # file's fingerprint), and the file itself.
    'sensor_model': {
        'mode': Spec(str, doc='off, bias_scale (plan with μ + b, c σ) or empirical '
                     '(learned shape too)', choices=('off', 'bias_scale', 'empirical'),
                     runtime=True),
        'window': Spec(int, 2, 1000, 'touchdowns', 'forgetting window W (weight 1 − 1/W per '
                       'touchdown)'),
        'min_samples': Spec(int, 1, 10000, 'touchdowns', 'touchdowns before b, c are used',
                            runtime=True),
        'touchdown_sigma': Spec(float, 1e-5, 0.1, 'm', 'noise of the touchdown height itself'),
        'outlier_threshold': Spec(float, 1.5, 20.0, 'σ', 'normalised residual where a '
                                  'touchdown counts half (stone, slip)', runtime=True),
        'bias_bound': Spec(float, 0.0, 1.0, 'm', 'largest |b| used', runtime=True),
        'scale_min': Spec(float, 0.0, 1.0, '-', 'smallest c used', low_open=True,
                          runtime=True),
        'scale_max': Spec(float, 1.0, 100.0, '-', 'largest c used', runtime=True),
        'max_residual': Spec(float, 0.0, 10.0, 'm', '|z_touch − μ| beyond this is rejected '
                             'as absurd', low_open=True),
        'empirical_min_samples': Spec(int, 1, 100000, 'touchdowns',
                                      'touchdowns before the empirical p is used',
                                      runtime=True),
        'pairing_max_age': Spec(float, 0.01, 3600.0, 's', 'a touchdown for an estimate '
                                'received longer ago is late', runtime=True),
        'state_file': Spec(str, doc='JSON file the learned model persists in (empty: none)'),
    },
}


def _frozen(group: str):
    fields = [(name, Any) for name in SCHEMA[group]]
    title = ''.join(part.capitalize() for part in group.split('_'))
    return dataclasses.make_dataclass(title + 'Params', fields, frozen=True)


RobotParams = _frozen('robot')
ContactParams = _frozen('contact')
StabilizerParams = _frozen('stabilizer')
CalibrationParams = _frozen('calibration')
WalkingParams = _frozen('walking')
# The walking-parameter fields in schema order: the labels of the walking_parameters
# topic and the identity of a K curve (``solver.walking_key``).
WALKING_FIELDS = tuple(SCHEMA['walking'])
SimulationParams = _frozen('simulation')
FallParams = _frozen('falls')
IndicatorParams = _frozen('indicator')
SolverParams = _frozen('solver')
NodeParams = _frozen('node')
SensorModelParams = _frozen('sensor_model')

_GROUP_TYPES = {
    'robot': RobotParams, 'contact': ContactParams, 'stabilizer': StabilizerParams,
    'calibration': CalibrationParams,
    'walking': WalkingParams, 'simulation': SimulationParams, 'falls': FallParams,
    'indicator': IndicatorParams, 'solver': SolverParams, 'node': NodeParams,
    'sensor_model': SensorModelParams,
}


@dataclasses.dataclass(frozen=True)
class Config:
    """Every parameter of the package, validated and immutable."""

    robot: Any
    contact: Any
    stabilizer: Any
    calibration: Any
    walking: Any
    simulation: Any
    falls: Any
    indicator: Any
    solver: Any
    node: Any
    sensor_model: Any

    @property
    def total_mass(self) -> float:
        """m_b + 2 m_f [kg]."""
        return self.robot.body_mass + 2.0 * self.robot.foot_mass

    @property
    def torque_limit(self) -> float:
        """Weight-based T_stab saturation (sole/2)(m_b + 2 m_f) g [N m]."""
        return 0.5 * self.robot.sole_length * self.total_mass * GRAVITY

    def replace(self, **groups: Mapping[str, Any]) -> 'Config':
        """Return a copy with some fields of some groups changed, re-validated.

        The changed groups are checked field by field and the whole passes the
        cross-group checks, as ``from_dict`` would; the unchanged groups are valid
        already and shared (a walking update per estimate must stay cheap).
        """
        changed = {}
        for group, values in groups.items():
            if group not in SCHEMA:
                raise ConfigError(f'unknown parameter group {group!r}')
            specs = SCHEMA[group]
            current = getattr(self, group)
            merged = {**{name: getattr(current, name) for name in specs}, **dict(values)}
            extra = set(merged) - set(specs)
            if extra:
                raise ConfigError(f'unknown parameter(s) in {group}: {sorted(extra)}')
            changed[group] = _GROUP_TYPES[group](**{
                name: spec.check(f'{group}.{name}', merged[name])
                for name, spec in specs.items()})
        config = dataclasses.replace(self, **changed)
        _check_consistency(config)
        return config

    def with_walking(self, values: Mapping[str, Any]) -> 'Config':
        """``replace(walking=values)`` re-validating only what a new gait can break.

        The other groups are unchanged and valid; the walking group and the
        cross-group checks are validated as ``replace`` does (a fifth of its cost,
        which matters on the per-gait path of the solver).
        """
        specs = SCHEMA['walking']
        merged = {**dataclasses.asdict(self.walking), **dict(values)}
        extra = set(merged) - set(specs)
        if extra:
            raise ConfigError(f'unknown parameter(s) in walking: {sorted(extra)}')
        walking = WalkingParams(**{name: spec.check(f'walking.{name}', merged[name])
                                   for name, spec in specs.items()})
        config = dataclasses.replace(self, walking=walking)
        _check_consistency(config)
        return config

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict, the shape of the YAML's ``ros__parameters``."""
        return {g: dataclasses.asdict(getattr(self, g)) for g in SCHEMA}

    def flat_items(self) -> dict[str, Any]:
        """``{'group.name': value}``, the ROS parameter names."""
        return {f'{g}.{k}': v for g, d in self.as_dict().items() for k, v in d.items()}


# Parameters added after files fingerprinted with the configuration were shipped (the
# walked offsets). At these values they change nothing, so fingerprints leave them out
# and such files still match; at any other value they are part of the fingerprint.
LATE_NEUTRAL = {('calibration', 'roll_over_impulse'): 0.0,
                ('calibration', 'load_limit'): 0.0}


def fingerprint_values(groups: dict) -> dict:
    """Return ``groups`` (group -> {name: value}) minus the LATE_NEUTRAL terms left neutral."""
    return {group: {k: v for k, v in values.items()
                    if LATE_NEUTRAL.get((group, k), object()) != v}
            for group, values in groups.items()}


def uncalibrated(config: Config) -> Config:
    """``config`` with the packaged (neutral) calibration terms: the robot alone.

    What a model of the physical robot (the multibody validation, a plant) must be
    built from, so that calibrating the reduced model never changes the robot it is
    compared with.
    """
    return config.replace(calibration=read_yaml(default_config_path())['calibration'])


def default_config_path() -> str:
    """Path of the packaged YAML (source tree or installed share directory)."""
    candidates = [os.path.join(_HERE, '..', '..', 'config', 'ground_height_corrector.yaml')]
    try:  # installed by colcon / ament: share/ground_height_corrector/config
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory(NODE_NAME), 'config',
                                       'ground_height_corrector.yaml'))
    except Exception:  # noqa: BLE001 - no ament index, or package not installed there
        pass
    import sys
    candidates.append(os.path.join(sys.prefix, 'share', NODE_NAME, 'config',
                                   'ground_height_corrector.yaml'))
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise ConfigError('packaged config/ground_height_corrector.yaml not found')


def _ros_parameters(doc: Any, path: str) -> dict:
    """Extract the ``ros__parameters`` mapping for this node from a params file."""
    if not isinstance(doc, dict):
        raise ConfigError(f'{path}: not a YAML mapping')
    for key in (NODE_NAME, '/' + NODE_NAME, '/**'):
        section = doc.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            return section['ros__parameters']
    raise ConfigError(f'{path}: no "{NODE_NAME}: ros__parameters:" section')


def load_yaml_file(path: str, what: str) -> Any:
    """Parse a YAML file; a missing file or bad YAML is a ConfigError naming ``what``."""
    try:
        with open(path, encoding='utf-8') as stream:
            return yaml.safe_load(stream)
    except OSError as exc:
        raise ConfigError(f'cannot read {what} {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: invalid YAML: {exc}') from None


def read_yaml(path: str) -> dict:
    """Read a params file and return its parameter mapping (nested groups)."""
    params = _ros_parameters(load_yaml_file(path, 'parameter file'), path)
    # ROS also accepts dotted keys ("walking.step_length: 0.3"); fold them into groups.
    nested: dict[str, dict] = {}
    for key, value in params.items():
        if isinstance(value, dict):
            nested.setdefault(key, {}).update(value)
        elif '.' in key:
            group, name = key.split('.', 1)
            nested.setdefault(group, {})[name] = value
        else:
            raise ConfigError(f'{path}: parameter {key!r} is outside any group')
    return nested


def from_dict(values: Mapping[str, Mapping[str, Any]]) -> Config:
    """Validate a complete nested mapping into a Config (no defaults filled in)."""
    unknown = set(values) - set(SCHEMA)
    if unknown:
        raise ConfigError(f'unknown parameter group(s): {sorted(unknown)}')
    groups = {}
    for group, specs in SCHEMA.items():
        given = dict(values.get(group, {}))
        extra = set(given) - set(specs)
        if extra:
            raise ConfigError(f'unknown parameter(s) in {group}: {sorted(extra)}')
        missing = set(specs) - set(given)
        if missing:
            raise ConfigError(f'missing parameter(s) in {group}: {sorted(missing)}')
        checked = {name: spec.check(f'{group}.{name}', given[name])
                   for name, spec in specs.items()}
        groups[group] = _GROUP_TYPES[group](**checked)
    config = Config(**groups)
    _check_consistency(config)
    return config


# Each candidate of solver.swing_heights: the range of walking.swing_height.
SWING_HEIGHT_SPEC = SCHEMA['walking']['swing_height']
MAX_SWING_HEIGHTS = 16
# Each candidate of solver.plan_offsets: within ±0.1 m of μ, like a fixed offset.
PLAN_OFFSET_SPEC = Spec(float, -0.1, 0.1, 'm', 'look-ahead candidate offset')
MAX_PLAN_OFFSETS = 32


def _check_consistency(config: Config) -> None:
    ind = config.indicator
    if not (len(ind.names) == len(ind.weights) == len(ind.scales)) or not ind.names:
        raise ConfigError('indicator.names, weights and scales must be non-empty and equally long')
    for name, weight, scale in zip(ind.names, ind.weights, ind.scales):
        if name not in COST_INDICATOR_NAMES:
            raise ConfigError(f'indicator {name!r} unknown; choose from '
                              f'{sorted(COST_INDICATOR_NAMES)}')
        for label, v in (('weight', weight), ('scale', scale)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f'indicator {label} of {name!r} must be a finite number')
        if weight < 0 or scale <= 0:
            raise ConfigError(f'indicator {name!r}: weight must be >= 0 and scale > 0')
    sim = config.simulation
    walk = config.walking
    n_steps = sim.horizon / walk.step_duration
    if n_steps < sim.change_footstep + 1:
        raise ConfigError(
            f'simulation.horizon = {sim.horizon} s holds {n_steps:.1f} steps; the change at '
            f'footstep {sim.change_footstep} needs at least {sim.change_footstep + 1}')
    if walk.step_duration / sim.dt < 40:
        raise ConfigError('simulation.dt must resolve a step with at least 40 samples')
    sol = config.solver
    if sol.min_half_width > sol.max_half_width:
        raise ConfigError('solver.min_half_width must not exceed solver.max_half_width')
    offsets = sol.plan_offsets
    if not 1 <= len(offsets) <= MAX_PLAN_OFFSETS:
        raise ConfigError(f'solver.plan_offsets: 1 to {MAX_PLAN_OFFSETS} candidates')
    for offset in offsets:
        PLAN_OFFSET_SPEC.check('solver.plan_offsets entry', offset)
    if len(set(offsets)) != len(offsets):
        raise ConfigError('solver.plan_offsets: each candidate once')
    if len(sol.swing_heights) > MAX_SWING_HEIGHTS:
        raise ConfigError(f'solver.swing_heights: at most {MAX_SWING_HEIGHTS} candidates')
    for h in sol.swing_heights:
        SWING_HEIGHT_SPEC.check('solver.swing_heights entry', h)
    sensor = config.sensor_model
    history = sensor_history_length(sensor.window)
    for name in ('min_samples', 'empirical_min_samples'):
        if getattr(sensor, name) > history:
            raise ConfigError(f'sensor_model.{name} = {getattr(sensor, name)} exceeds the '
                              f'{history} touchdowns a window of {sensor.window} keeps')


def sensor_history_length(window: int, kept_weight: float = 1e-3) -> int:
    """Touchdowns a sensor model with window W keeps: forgetting weight (1 − 1/W)^age ≥ 10⁻³."""
    return int(math.floor(math.log(kept_weight) / math.log(1.0 - 1.0 / window))) + 1


def load_config(path: str | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None
                ) -> Config:
    """Load the packaged defaults, merge ``path`` (if given) and ``overrides`` over them."""
    layers = [read_yaml(path)] if path is not None else []
    return from_dict(merge_layers(read_yaml(default_config_path()), layers, overrides))


def merge_layers(base: Mapping, layers, overrides: Mapping | None = None,
                 what: str = 'parameter') -> dict[str, dict]:
    """Merge group mappings over ``base``, later layers winning field by field."""
    merged = {group: dict(values) for group, values in base.items()}
    for layer in list(layers) + ([overrides] if overrides else []):
        for group, values in layer.items():
            if not isinstance(values, Mapping):
                raise ConfigError(f'{what} group {group!r} must be a mapping')
            merged.setdefault(group, {}).update(values)
    return merged
