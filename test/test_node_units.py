"""The node's ROS glue without DDS: message checks, parameter schema, warnings, status."""

import math

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ground_height_corrector.model import params
from ground_height_corrector.ros import diagnostics as diag
from ground_height_corrector.ros import inputs
from ground_height_corrector.ros import parameters as rosparams
from ground_height_corrector.runtime.faults import FAULTS_ENV, FaultInjection
from ground_height_corrector.runtime.log import RateLimitedWarner

CHECK = dict(max_variance=0.01, unknown_covariance='reject', last_stamp_ns=None)


def pose(z=0.1, variance=1e-4, frame='map', stamp=(3, 7), covariance=None, x=0.0):
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.pose.pose.position.x = x
    msg.pose.pose.position.z = z
    msg.pose.pose.orientation.w = 1.0
    if covariance is None:
        covariance = [0.0] * 36
        covariance[0] = covariance[7] = 1e-3
        covariance[14] = variance
    msg.pose.covariance = covariance
    return msg


def multiarray(labels, data, data_offset=0, size=1):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)
                      for label in labels]
    msg.layout.data_offset = data_offset
    msg.data = [float(v) for v in data]
    return msg


# -- estimates -------------------------------------------------------------------------------
def test_valid_estimate():
    est = inputs.check_estimate(pose(), **CHECK)
    assert isinstance(est, inputs.Estimate)
    assert est.mu == 0.1 and est.sigma == pytest.approx(0.01) and est.passthrough is None
    assert est.stamp_ns == 3_000_000_007


@pytest.mark.parametrize('kwargs, reason', [
    (dict(z=math.nan), 'non_finite_height'),
    (dict(z=-math.inf), 'non_finite_height'),
    (dict(variance=math.nan), 'non_finite_variance'),
    (dict(variance=math.inf), 'non_finite_variance'),
    (dict(variance=-1e-6), 'negative_variance'),
    (dict(variance=0.0101), 'variance_too_large'),
    (dict(frame=''), 'empty_frame_id'),
    (dict(x=math.inf), 'non_finite_pose'),
    (dict(covariance=[-1.0] + [0.0] * 35), 'unknown_covariance'),
    (dict(covariance=[1e-3] * 13 + [math.nan] + [1e-4] + [0.0] * 21), 'non_finite_covariance'),
])
def test_rejected_estimates(kwargs, reason):
    result = inputs.check_estimate(pose(**kwargs), **CHECK)
    assert isinstance(result, inputs.Rejection) and result.reason == reason
    assert reason in inputs.REJECT_REASONS
    assert result.message


@pytest.mark.parametrize('kwargs, reason', [
    (dict(variance=0.0), 'zero_variance'),
    (dict(covariance=[0.0] * 36), 'covariance_all_zero'),
])
def test_passthrough_estimates(kwargs, reason):
    est = inputs.check_estimate(pose(**kwargs), **CHECK)
    assert isinstance(est, inputs.Estimate) and est.passthrough == reason and est.sigma == 0.0


def test_unknown_covariance_passthrough_mode():
    est = inputs.check_estimate(pose(covariance=[-1.0] + [0.0] * 35),
                                **{**CHECK, 'unknown_covariance': 'passthrough'})
    assert isinstance(est, inputs.Estimate) and est.passthrough == 'unknown_covariance'


def test_stamps_must_not_go_backwards():
    check = {**CHECK, 'last_stamp_ns': 3_000_000_007}
    assert isinstance(inputs.check_estimate(pose(stamp=(3, 7)), **check), inputs.Estimate)
    result = inputs.check_estimate(pose(stamp=(3, 6)), **check)
    assert isinstance(result, inputs.Rejection) and result.reason == 'stamp_backwards'


def test_variance_at_the_maximum_is_accepted():
    assert isinstance(inputs.check_estimate(pose(variance=0.01), **CHECK), inputs.Estimate)


# -- walking parameters ----------------------------------------------------------------------
CURRENT = {'step_length': 0.35, 'step_duration': 0.8, 'swing_height': 0.03,
           'double_support_ratio': 0.2}


def test_walking_message_merges_over_current():
    got = inputs.parse_walking(multiarray(['swing_height', 'step_length', 'step_duration'],
                                          [0.04, 0.3, 0.7]), CURRENT)
    assert got == {'step_length': 0.3, 'step_duration': 0.7, 'swing_height': 0.04,
                   'double_support_ratio': 0.2}


@pytest.mark.parametrize('msg, reason', [
    (multiarray(['step_length', 'step_duration'], [0.3, 0.8]), 'walking_missing_label'),
    (multiarray(['step_length', 'step_duration', 'swing_height', 'x'], [0.3, 0.8, 0.03, 1]),
     'walking_unknown_label'),
    (multiarray(['step_length', 'step_duration', 'step_duration', 'swing_height'],
                [0.3, 0.8, 0.8, 0.03]), 'walking_duplicate_label'),
    (multiarray(['step_length', 'step_duration', 'swing_height'], [0.3, 0.8]),
     'walking_wrong_size'),
    (multiarray([], [0.3, 0.8, 0.03]), 'walking_wrong_size'),
    (multiarray(['step_length', 'step_duration', 'swing_height'], [0.3, 0.8, 0.03], size=3),
     'walking_wrong_size'),
    (multiarray(['step_length', 'step_duration', 'swing_height'], [0.3, 0.8, 0.03],
                data_offset=1), 'walking_wrong_size'),
])
def test_bad_walking_messages(msg, reason):
    result = inputs.parse_walking(msg, CURRENT)
    assert isinstance(result, inputs.Rejection) and result.reason == reason
    assert reason in inputs.WALKING_REASONS


# -- parameters ------------------------------------------------------------------------------
def test_declarations_cover_the_schema_with_the_yaml_defaults():
    config = params.load_config()
    decl = rosparams.declarations(config)
    names = [name for name, _, _ in decl]
    assert names == list(config.flat_items())
    for name, value, descriptor in decl:
        expected = config.flat_items()[name]
        if expected == ():
            # An empty list has no ROS type: declared unset with dynamic typing, read as [].
            assert value is None and descriptor.dynamic_typing, name
            assert rosparams.nested({name: None}) == {name.split('.')[0]: {
                name.split('.')[1]: []}}
        else:
            assert value == (list(expected) if isinstance(expected, tuple) else expected)
        assert descriptor.read_only == (not rosparams.is_runtime(name))
        assert descriptor.description


def test_descriptor_ranges_and_read_only():
    spec = params.SCHEMA['walking']['swing_height']
    d = rosparams.describe('walking.swing_height', spec)
    assert not d.read_only
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0, 0.5)
    assert '> 0' in d.additional_constraints and d.description.startswith('[m]')
    d = rosparams.describe('solver.grid_points', params.SCHEMA['solver']['grid_points'])
    assert d.read_only and d.integer_range[0].to_value == 4001
    d = rosparams.describe('node.unknown_covariance', params.SCHEMA['node']['unknown_covariance'])
    assert not d.read_only and 'reject' in d.additional_constraints


def test_validate_update_uses_the_schema_and_consistency_checks():
    config = params.load_config()
    new = rosparams.validate_update(config, [('walking.step_length', 0.3)])
    assert new.walking.step_length == 0.3 and config.walking.step_length == 0.35
    for name, value, needle in [
            ('walking.swing_height', 0.0, 'must be > 0'),
            ('walking.step_length', -0.1, 'must be >= 0'),
            ('walking.step_duration', 0.0, 'must be >= 0.2'),
            ('walking.step_duration', 2.0, 'horizon'),
            ('walking.step_length', math.nan, 'finite'),
            ('walking.nope', 1.0, 'unknown parameter'),
            ('node.unknown_covariance', 'maybe', 'not one of')]:
        with pytest.raises(params.ConfigError, match=needle):
            rosparams.validate_update(config, [(name, value)])


def test_unknown_overrides_are_split_by_group():
    ours, others = rosparams.unknown_overrides(
        ['walking.step_lenght', 'walking.step_length', 'use_sim_time', 'foo.bar',
         'qos_overrides./x.publisher.depth'], ['walking.step_length', 'use_sim_time'])
    assert ours == ['walking.step_lenght'] and others == ['foo.bar']


def test_explain_rejection_in_the_schema_words():
    err = ValueError('rclpy text')
    assert rosparams.explain_rejection('walking.step_length', 0.35, 2.0, err) == (
        'walking.step_length = 2.0 must be <= 1.5 m')
    text = rosparams.explain_rejection('walking.step_length', 0.35, 1, err)
    assert 'floating-point' in text and '1.0' in text
    assert 'rclpy text' in rosparams.explain_rejection('walking.step_length', 0.35, None, err)


def test_markdown_parameter_table_lists_every_parameter():
    table = rosparams.markdown_table()
    lines = table.splitlines()
    assert len(lines) == 2 + sum(len(specs) for specs in params.SCHEMA.values())
    assert "| `walking.step_length` | `0.35` | m | >= 0; <= 1.5 | yes |" in table
    assert "| `robot.body_mass` |" in table and "| no |" in table
    assert all(line.count('|') - line.count('\\|') == 7 for line in lines)   # escaped pipes


# -- diagnostics helpers ---------------------------------------------------------------------
def test_rate_limited_warner_counts_suppressed_repeats():
    now = [0.0]
    lines = []
    warn = RateLimitedWarner(lines.append, lambda: 2.0, clock=lambda: now[0])
    assert warn('a', 'first')
    assert not warn('a', 'again')
    assert warn('b', 'other key')
    now[0] = 2.5
    assert warn('a', 'later')
    assert lines == ['first', 'other key', 'later (1 more since the last report)']


def test_levels():
    assert diag.level_of(worker_ok=True, faults=0, deadline_misses=0, rejected=0,
                         fallbacks=0) == ('OK', 'ok')
    level, message = diag.level_of(worker_ok=True, faults=0, deadline_misses=2, rejected=1,
                                   fallbacks=2)
    assert level == 'WARN' and 'deadline' in message and 'rejected' in message
    assert diag.level_of(worker_ok=True, faults=1, deadline_misses=0, rejected=0,
                         fallbacks=1)[0] == 'ERROR'
    assert diag.level_of(worker_ok=False, faults=0, deadline_misses=0, rejected=0,
                         fallbacks=0) == ('ERROR', 'solver worker not running')
    # A report between a fault and the restart names the fault too.
    level, message = diag.level_of(worker_ok=False, faults=1, deadline_misses=0,
                                   rejected=0, fallbacks=1)
    assert level == 'ERROR' and 'not running' in message and '1 solver worker fault' in message


def test_status_array_formats_values():
    array = diag.status_array(PoseWithCovarianceStamped().header.stamp, 'WARN', 'm',
                              {'a': 1, 'b': 0.123456789, 'c': math.nan, 'd': True})
    (status,) = array.status
    assert status.name == diag.STATUS_NAME and status.level == DiagnosticStatus.WARN
    assert [(kv.key, kv.value) for kv in status.values] == [
        ('a', '1'), ('b', '0.123457'), ('c', 'nan'), ('d', 'true')]


# -- fault injection hook --------------------------------------------------------------------
def test_fault_injection_is_off_by_default_and_parsed_from_the_environment():
    assert not FaultInjection.from_env({}).active
    hook = FaultInjection.from_env({FAULTS_ENV: 'delay=0.25, fault=3'})
    assert hook == FaultInjection(solve_delay=0.25, fault_every=3) and hook.active
    with pytest.raises(params.ConfigError, match=FAULTS_ENV):
        FaultInjection.from_env({FAULTS_ENV: 'explode=1'})
