"""Parameter file loading and validation."""

import dataclasses
import textwrap

import pytest

from ground_height_corrector.model import params
from ground_height_corrector.model.params import (SCHEMA, ConfigError, default_config_path,
                                                  load_config, read_yaml)


def _write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_packaged_file_defines_every_parameter_once():
    values = read_yaml(default_config_path())
    assert set(values) == set(SCHEMA)
    for group, specs in SCHEMA.items():
        assert set(values[group]) == set(specs), group


def test_defaults_are_frozen():
    config = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.robot.body_mass = 1.0


def test_user_file_overrides_only_what_it_names(tmp_path):
    path = _write(tmp_path, """
        ground_height_corrector:
          ros__parameters:
            robot:
              body_mass: 40.0
            walking.step_length: 0.3
        """)
    config = load_config(path)
    assert config.robot.body_mass == 40.0
    assert config.walking.step_length == 0.3
    assert config.robot.foot_mass == load_config().robot.foot_mass


@pytest.mark.parametrize('text, message', [
    ('robot: {body_mass: -1.0}', 'robot.body_mass = -1.0 must be > 0.0'),
    ('robot: {body_mass: .nan}', 'must be finite'),
    ('robot: {body_mass: "heavy"}', 'expected a number'),
    ('walking: {step_duration: 0.0}', 'walking.step_duration'),
    ('robot: {wings: 2}', 'unknown parameter'),
    ('stabilizer: {limit_mode: "magic"}', 'not one of'),
    ('simulation: {horizon: 1.0}', 'needs at least'),
    ('indicator: {names: ["abs_phi_max"], weights: [1.0, 2.0], scales: [0.2]}', 'equally long'),
    ('indicator: {names: ["vibes"], weights: [1.0], scales: [0.2]}', 'unknown'),
    ('solver: {plan_offsets: []}', '1 to 32 candidates'),
    ('solver: {plan_offsets: [0.0, 0.5]}', 'solver.plan_offsets entry = 0.5 must be <= 0.1'),
    ('solver: {plan_offsets: [0.0, .nan]}', 'must be finite'),
    ('solver: {plan_offsets: [0.01, 0.01]}', 'each candidate once'),
    ('solver: {plan_nodes: 1}', 'solver.plan_nodes = 1 must be >= 2'),
    ('solver: {plan_further_steps: 0}', 'solver.plan_further_steps = 0 must be >= 1'),
    ('solver: {plan_min_sigma: 0.008}', 'unknown parameter'),
    ('node: {prediction: ensemble}', 'node.prediction'),
    ('solver: {plan_min_risk: -0.1}', 'solver.plan_min_risk = -0.1 must be >= 0'),
    ('solver: {plan_min_risk: 1.5}', 'solver.plan_min_risk = 1.5 must be <= 1'),
    ('solver: {plan_min_risk: .nan}', 'must be finite'),
])
def test_invalid_values_are_rejected_with_the_reason(tmp_path, text, message):
    path = _write(tmp_path, 'ground_height_corrector:\n  ros__parameters:\n    ' + text + '\n')
    with pytest.raises(ConfigError, match=message.replace('.', r'\.').replace('(', r'\(')):
        load_config(path)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match='cannot read'):
        load_config(str(tmp_path / 'nope.yaml'))
    with pytest.raises(ConfigError, match='invalid YAML'):
        load_config(_write(tmp_path, 'a: [1, 2'))
    with pytest.raises(ConfigError, match='ros__parameters'):
        load_config(_write(tmp_path, 'something_else: {}'))


def test_replace_revalidates():
    config = load_config()
    assert config.replace(walking={'step_length': 0.4}).walking.step_length == 0.4
    with pytest.raises(ConfigError):
        config.replace(walking={'swing_height': 0.0})


def test_cost_indicator_names_of_the_schema_are_the_defined_cost_indicators():
    from ground_height_corrector.model.indicators import COST_INDICATORS
    assert tuple(COST_INDICATORS) == params.COST_INDICATOR_NAMES
    with pytest.raises(ConfigError, match='unknown; choose from'):
        load_config(overrides={'indicator': {'names': ['no_such'], 'weights': [1.0],
                                             'scales': [1.0]}})


def test_walking_fields_follow_the_walking_schema():
    assert params.WALKING_FIELDS == ('step_length', 'step_duration', 'swing_height',
                                     'double_support_ratio')
    assert params.WALKING_FIELDS == tuple(f.name for f in
                                          dataclasses.fields(params.WalkingParams))


def test_a_bare_off_in_a_parameter_file_means_off(tmp_path):
    """YAML 1.1 (ROS parameter files, ``-p sensor_model.mode:=off``) reads off as false."""
    path = _write(tmp_path, 'ground_height_corrector:\n  ros__parameters:\n'
                            '    sensor_model: {mode: off}\n')
    assert load_config(path).sensor_model.mode == 'off'
    with pytest.raises(ConfigError, match='expected a string'):   # true is no choice
        load_config(_write(tmp_path, 'ground_height_corrector:\n  ros__parameters:\n'
                                     '    sensor_model: {mode: on}\n'))
    with pytest.raises(ConfigError, match='expected a string'):   # no 'off' among the choices
        load_config(_write(tmp_path, 'ground_height_corrector:\n  ros__parameters:\n'
                                     '    stabilizer: {limit_mode: off}\n'))
