"""Bad input, the walking_parameters topic and the parameter services, on one shared node.

The tests here only add to counters, so they share one node (and its warm-up);
the harness is ``support.inprocess``. Stamps increase across tests.
"""

import math

import pytest
from rclpy.parameter import Parameter
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

from support.inprocess import call_service, graph
from support.messages import MU, assert_finite, estimate, walking

pytestmark = [pytest.mark.ros]


class Stamps:
    """Strictly increasing header stamps."""

    def __init__(self, start=100):
        self.sec = start

    def __call__(self):
        self.sec += 1
        return (self.sec, 500)


@pytest.fixture(scope='module')
def shared():
    """One node for the tests that only add to counters (bad input, walking topic)."""
    with graph() as g:
        g.stamps = Stamps()
        yield g


# -- bad input ------------------------------------------------------------------------------
def bad_cases():
    nan, inf = math.nan, math.inf
    zeros = [0.0] * 36
    unknown = [0.0] * 36
    unknown[0] = -1.0
    cov_nan = [0.001] * 36
    cov_nan[3] = nan
    return {
        'nan_height': (dict(mu=nan), 'rejected.non_finite_height', None),
        'inf_height': (dict(mu=inf), 'rejected.non_finite_height', None),
        'nan_variance': (dict(variance=nan), 'rejected.non_finite_variance', None),
        'inf_variance': (dict(variance=inf), 'rejected.non_finite_variance', None),
        'negative_variance': (dict(variance=-1e-4), 'rejected.negative_variance', None),
        'variance_too_large': (dict(variance=0.02), 'rejected.variance_too_large', None),
        'nan_x': (dict(x=nan), 'rejected.non_finite_pose', None),
        'nan_other_covariance': (dict(covariance=cov_nan), 'rejected.non_finite_covariance',
                                 None),
        'unknown_covariance': (dict(covariance=unknown), 'rejected.unknown_covariance', None),
        'empty_frame_id': (dict(frame=''), 'rejected.empty_frame_id', None),
        'zero_variance': (dict(variance=0.0), 'passthrough.zero_variance', 'mu'),
        'all_zero_covariance': (dict(covariance=zeros), 'passthrough.covariance_all_zero',
                                'mu'),
    }


@pytest.mark.parametrize('case', sorted(bad_cases()))
def test_bad_estimate(shared, case):
    kwargs, counter, output = bad_cases()[case]
    before = shared.diag()
    bad = shared.send(estimate(stamp=shared.stamps(), **kwargs))
    shared.wait_counter(counter, before[counter] + 1)
    sentinel = shared.send(estimate(stamp=shared.stamps()))
    assert shared.probe.output_for(sentinel).pose.pose.position.z > MU   # still serving
    after = shared.diag()
    if output is None:
        assert bad not in shared.probe.stamps()
        assert after['rejected_total'] == before['rejected_total'] + 1
        assert after['published'] == before['published'] + 1
    else:
        out = shared.probe.output_for(bad)
        assert out.pose.pose.position.z == MU
        assert_finite(out)
        assert after['published'] == before['published'] + 2
    for _, msg in shared.probe.outputs:
        assert_finite(msg)


def test_stamp_going_backwards_is_rejected(shared):
    newer = shared.stamps()
    shared.probe.output_for(shared.send(estimate(stamp=newer)))
    before = shared.diag()
    older = (newer[0] - 10, 0)
    shared.send(estimate(stamp=older))
    shared.wait_counter('rejected.stamp_backwards', before['rejected.stamp_backwards'] + 1)
    assert older not in shared.probe.stamps()
    again = shared.send(estimate(stamp=newer))           # equal stamps are accepted
    shared.probe.wait_for(lambda: shared.probe.stamps().count(again) == 2)


def test_stamp_far_in_the_future_blocks_only_until_a_clock_reset(shared):
    reset_after = shared.node.config.node.stamp_reset_after
    assert reset_after == 5
    shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))
    future = (2 ** 31 - 1, 0)
    shared.probe.output_for(shared.send(estimate(stamp=future)))   # accepted: it is newer
    before = shared.diag()
    blocked = []
    for i in range(reset_after - 1):
        blocked.append(shared.send(estimate(stamp=shared.stamps())))
        shared.wait_counter('rejected.stamp_backwards',
                            before['rejected.stamp_backwards'] + i + 1)
    reset = shared.send(estimate(stamp=shared.stamps()))
    shared.probe.output_for(reset)
    after = shared.diag()
    assert after['stamp_resets'] == before['stamp_resets'] + 1
    assert after['rejected.stamp_backwards'] == before['rejected.stamp_backwards'] + 4
    assert not set(blocked) & set(shared.probe.stamps())
    shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))   # normal again
    assert shared.diag()['stamp_resets'] == after['stamp_resets']


def test_stamp_with_nanoseconds_beyond_a_second_is_rejected(shared):
    before = shared.diag()
    bad = (shared.stamps()[0], 1_000_000_000)
    shared.send(estimate(stamp=bad))
    shared.wait_counter('rejected.invalid_stamp', before['rejected.invalid_stamp'] + 1)
    shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))
    assert bad not in shared.probe.stamps()


def test_unknown_covariance_passthrough_mode(shared):
    unknown = [0.0] * 36
    unknown[0] = -1.0
    result = shared.node.set_parameters(
        [Parameter('node.unknown_covariance', value='passthrough')])[0]
    assert result.successful, result.reason
    try:
        before = shared.diag()['passthrough.unknown_covariance']
        out = shared.probe.output_for(shared.send(estimate(stamp=shared.stamps(),
                                                           covariance=unknown)))
        assert out.pose.pose.position.z == MU and out.pose.covariance[0] == -1.0
        assert shared.diag()['passthrough.unknown_covariance'] == before + 1
    finally:
        shared.node.set_parameters([Parameter('node.unknown_covariance', value='reject')])


# -- walking parameters topic ---------------------------------------------------------------
WALKING_BAD = {
    'missing_label': (dict(labels=['step_length', 'step_duration'], data=[0.3, 0.8]),
                      'rejected.walking_missing_label'),
    'unknown_label': (dict(labels=['step_length', 'step_duration', 'swing_height', 'speed'],
                           data=[0.3, 0.8, 0.03, 1.0]), 'rejected.walking_unknown_label'),
    'empty_label': (dict(labels=['step_length', '', 'swing_height'], data=[0.3, 0.8, 0.03]),
                    'rejected.walking_unknown_label'),
    'duplicate_label': (dict(labels=['step_length', 'step_length', 'step_duration',
                                     'swing_height'], data=[0.3, 0.3, 0.8, 0.03]),
                        'rejected.walking_duplicate_label'),
    'more_values_than_labels': (dict(labels=['step_length', 'step_duration', 'swing_height'],
                                     data=[0.3, 0.8, 0.03, 0.2]),
                                'rejected.walking_wrong_size'),
    'fewer_values_than_labels': (dict(labels=['step_length', 'step_duration', 'swing_height'],
                                      data=[0.3, 0.8]), 'rejected.walking_wrong_size'),
    'zero_step_duration': (dict(step_duration=0.0), 'rejected.walking_out_of_range'),
    'negative_step_duration': (dict(step_duration=-0.8), 'rejected.walking_out_of_range'),
    'negative_step_length': (dict(step_length=-0.1), 'rejected.walking_out_of_range'),
    'zero_swing_height': (dict(swing_height=0.0), 'rejected.walking_out_of_range'),
    'nan_step_length': (dict(step_length=math.nan), 'rejected.walking_out_of_range'),
    'horizon_too_short': (dict(step_duration=2.0), 'rejected.walking_out_of_range'),
    'dsr_out_of_range': (dict(double_support_ratio=0.9), 'rejected.walking_out_of_range'),
}


@pytest.mark.parametrize('case', sorted(WALKING_BAD))
def test_bad_walking_parameters_are_ignored(shared, case):
    kwargs, counter = WALKING_BAD[case]
    before_walking = shared.node.config.walking
    before = shared.diag()
    shared.send(walking(**kwargs))
    shared.wait_counter(counter, before[counter] + 1)
    assert shared.node.config.walking == before_walking
    assert shared.node.get_parameter('walking.step_length').value == before_walking.step_length
    # Estimates are still answered with the previous walking parameters.
    out = shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))
    assert out.pose.pose.position.z > MU


def test_walking_topic_updates_the_parameters(shared):
    before = shared.diag()['walking_updates']
    try:
        shared.set_walking(step_length=0.32, step_duration=0.8, swing_height=0.03,
                           double_support_ratio=0.25)
        assert shared.node.get_parameter('walking.step_length').value == 0.32
        assert shared.node.get_parameter('walking.double_support_ratio').value == 0.25
        # double_support_ratio is optional: it keeps its value.
        shared.set_walking(step_length=0.33, step_duration=0.8, swing_height=0.03)
        assert shared.node.get_parameter('walking.double_support_ratio').value == 0.25
        assert shared.diag()['walking_updates'] == before + 2
        out = shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))
        assert out.pose.pose.position.z > MU
    finally:
        shared.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03,
                           double_support_ratio=0.2)


# -- parameters through the parameter services ----------------------------------------------
def _value(v):
    if isinstance(v, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)


def set_remote(g, **values):
    request = SetParameters.Request(parameters=[
        ParameterMsg(name=name.replace('__', '.'), value=_value(v)) for name, v in values.items()])
    return call_service(g, SetParameters, '/ground_height_corrector/set_parameters',
                        request).results


@pytest.mark.parametrize('name, value, reason', [
    ('walking__step_length', -0.1, 'step_length'),
    ('walking__step_duration', 0.0, 'step_duration'),
    ('walking__swing_height', 0.0, 'must be > 0'),
    ('walking__step_duration', 2.0, 'horizon'),
    ('walking__step_length', 'long', 'type'),
    ('walking__step_length', 1, 'type'),
    ('node__deadline_fraction', 0.0, 'deadline_fraction'),
    ('node__unknown_covariance', 'maybe', 'one of'),
    ('robot__body_mass', 60.0, 'read-only'),
    ('solver__grid_points', 81, 'read-only'),
])
def test_parameter_service_rejects_invalid_updates(shared, name, value, reason):
    before = shared.diag()['rejected.parameter_update']
    dotted = name.replace('__', '.')
    old = shared.node.get_parameter(dotted).value
    (result,) = set_remote(shared, **{name: value})
    assert not result.successful
    assert reason in result.reason, result.reason
    assert shared.node.get_parameter(dotted).value == old
    assert shared.diag()['rejected.parameter_update'] == before + 1


def test_parameter_service_accepts_valid_updates(shared):
    fraction = shared.node.get_parameter('node.deadline_fraction').value
    try:
        results = set_remote(shared, walking__step_length=0.33, node__deadline_fraction=0.25)
        assert all(r.successful for r in results), [r.reason for r in results]
        assert shared.node.config.walking.step_length == 0.33
        assert shared.diag()['deadline_ms'] == pytest.approx(200.0)
        got = call_service(shared, GetParameters, '/ground_height_corrector/get_parameters',
                           GetParameters.Request(names=['walking.step_length']))
        assert got.values[0].double_value == 0.33
        out = shared.probe.output_for(shared.send(estimate(stamp=shared.stamps())))
        assert out.pose.pose.position.z > MU
    finally:
        set_remote(shared, walking__step_length=0.35, node__deadline_fraction=fraction)


def test_parameters_are_declared_with_descriptors(shared):
    node = shared.node
    d = node.describe_parameter('walking.step_length')
    assert not d.read_only and d.floating_point_range[0].to_value == 1.5
    assert 'm' in d.description
    assert node.describe_parameter('robot.body_mass').read_only
    assert node.describe_parameter('solver.grid_points').integer_range[0].from_value == 5
    assert not node.describe_parameter('node.deadline_fraction').read_only
    assert node.get_parameter('walking.step_duration').value == 0.8
