"""node.robot_state_source: odometry_imu through real topics (ros/state_source.py).

The probe publishes walking parameters, estimates, touchdowns and nav_msgs/Odometry +
sensor_msgs/Imu; the node builds each estimate's RobotState from them (the bridge
itself, field by field: ``test_state_bridge.py``). Bad messages are refused, counted,
warned and answered periodically; a fuzz of both messages never costs an answer.
"""

import math

from hypothesis import given, HealthCheck, settings, strategies as st
from nav_msgs.msg import Odometry
import pytest
from sensor_msgs.msg import Imu

from ground_height_corrector.model.pattern import Gait
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.ros import state_bridge as sb
from ground_height_corrector.solver import Solver
from support.inprocess import graph
from support.messages import estimate, MU, SIGMA, touchdown

pytestmark = [pytest.mark.ros]

GAIT = dict(step_length=0.35, step_duration=0.8, swing_height=0.03)
BRIDGE = {'node.robot_state_source': 'odometry_imu', 'solver.plan_min_risk': 0.0,
          'node.robot_state_max_age': 5.0}


def now_s(g) -> float:
    return 1e-9 * g.node.get_clock().now().nanoseconds


def set_stamp(header, t):
    ns = int(round(t * 1e9))
    header.stamp.sec, header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def sensors(stamp, *, z=MU + 0.9, pitch=0.03, pitch_rate=0.2, frame='odom', quat=None,
            gyro_y=None):
    """Odometry + Imu of a base pitched forward by ``pitch``, ``z`` high, at ``stamp``."""
    q = quat or (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = frame, 'base_link'
    set_stamp(odom.header, stamp)
    odom.pose.pose.position.z = z
    o = odom.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    odom.twist.twist.angular.y = pitch_rate
    imu = Imu()
    imu.header.frame_id = 'imu_link'
    set_stamp(imu.header, stamp)
    o = imu.orientation
    o.x, o.y, o.z, o.w = q
    imu.angular_velocity.y = pitch_rate if gyro_y is None else gyro_y
    return odom, imu


def publishers(g):
    return (g.probe.node.create_publisher(Odometry, 'odometry', 10),
            g.probe.node.create_publisher(Imu, 'imu', 10))


def send_sensors(g, pubs, odom, imu):
    """Publish both; wait until the node received them."""
    counts = [g.diag()[f'state_bridge.{kind}_messages'] for kind in ('odometry', 'imu')]
    pubs[0].publish(odom)
    pubs[1].publish(imu)
    g.wait_counter('state_bridge.odometry_messages', counts[0] + 1)
    g.wait_counter('state_bridge.imu_messages', counts[1] + 1)


def step(g, stamp, z_touch):
    """Answer an estimate, then send its touchdown; wait until the step timer took it."""
    g.probe.output_for(g.send(estimate(stamp=stamp)))
    before = g.node.state_source.tracker.footholds().touchdown_time
    g.probe.touchdowns.publish(touchdown(z_touch, stamp=stamp))
    g.probe.wait_for(lambda: g.node.state_source.tracker.footholds().touchdown_time != before)


def test_subscribes_odometry_and_imu_instead_of_robot_state():
    with graph(overrides=BRIDGE) as g:
        assert g.node.count_subscribers('robot_state') == 0
        assert g.node.count_subscribers('odometry') == 1
        assert g.node.count_subscribers('imu') == 1
    with graph(overrides={'node.robot_state_source': 'odometry_imu',
                          'node.prediction': 'periodic'}) as g:      # no state read at all
        assert g.node.state_source is None and g.node.count_subscribers('odometry') == 0


def test_the_state_from_odometry_and_imu_drives_the_look_ahead():
    with graph(overrides=BRIDGE) as g:
        pubs = publishers(g)
        g.set_walking(**GAIT)
        warnings = g.record_warnings()
        # Nothing yet, then messages but no touchdown: periodic answers, counted, unwarned.
        g.probe.output_for(g.send(estimate(stamp=(10, 0))))
        send_sensors(g, pubs, *sensors(now_s(g)))
        g.probe.output_for(g.send(estimate(stamp=(11, 0))))
        d = g.diag()
        assert d['state_bridge.waiting.no_messages'] == 1
        assert d['state_bridge.waiting.no_touchdown'] == 1
        assert g.node.stats.snapshot().get('state_absent', 0) == 2
        assert d.get('answers.state_plan', 0) == 0 and warnings == []
        # A touchdown on the foothold answered for (11, 0); odometry a little later.
        step(g, (12, 0), MU + 0.004)
        feet = g.node.state_source.tracker.footholds()
        stamp = feet.touchdown_time + 0.3                # single support, 0.14 s in
        odom, imu = sensors(stamp)
        send_sensors(g, pubs, odom, imu)
        z = g.probe.output_for(g.send(estimate(stamp=(13, 0)))).pose.pose.position.z
        d = g.diag()
        assert d['state_bridge.states'] == 1 and d['answers.state_plan'] == 1
        assert d['rejected_total'] == 0 and warnings == []
        config = g.node.config
        state = sb.robot_state_from(odom, imu, Gait.from_config(config), feet, stamp,
                                    sb.BridgeConfig(odometry_frame='odom',
                                                    contact_compression=None),
                                    model_config=config)
        assert isinstance(state, RobotState)
        assert state.phase == pytest.approx(0.3 - 0.16, abs=1e-6)      # ns stamps at 1.8e9 s
        assert state.phi == pytest.approx(0.03) and state.phi_rate == pytest.approx(0.2)
        assert state.stance_plan == pytest.approx(feet.landed_plan)
        assert state.stance_height == pytest.approx(MU + 0.004 - feet.landed_plan)
        expected = Solver(config).solve_from_state_plan(MU, SIGMA, config.walking, state)
        assert expected.source == 'state_plan'
        assert z == pytest.approx(expected.z_exp, abs=1e-9)


@pytest.mark.parametrize('reason, kwargs', [
    ('non_finite_odometry', dict(z=math.nan)),
    ('bad_quaternion', dict(quat=(0.0, 0.0, 0.0, 0.0))),
    ('stale', dict(age=6.0)),
    ('odometry_frame', dict(frame='map')),
    ('gyro_saturated', dict(gyro_y=40.0)),
])
def test_bad_odometry_or_imu_is_refused_counted_warned_and_answered(reason, kwargs):
    with graph(overrides=BRIDGE) as g:
        pubs = publishers(g)
        g.set_walking(**GAIT)
        step(g, (12, 0), MU)
        warnings = g.record_warnings()
        age = kwargs.pop('age', 0.0)
        send_sensors(g, pubs, *sensors(now_s(g) - age, **kwargs))
        z = g.probe.output_for(g.send(estimate(stamp=(13, 0)))).pose.pose.position.z
        assert math.isfinite(z)
        d = g.diag()
        assert d[f'rejected.state_bridge.{reason}'] == 1
        assert d['state_bridge.states'] == 0 and d.get('answers.state_plan', 0) == 0
        assert [key for key, _ in warnings] == [f'state_bridge.{reason}']
        # The same again within node.warn_rate_limit: counted, not warned again.
        send_sensors(g, pubs, *sensors(now_s(g) - age, **kwargs))
        g.probe.output_for(g.send(estimate(stamp=(14, 0))))
        assert g.diag()[f'rejected.state_bridge.{reason}'] == 2 and len(warnings) == 1


finite = st.floats(-1e3, 1e3)
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), finite)


@pytest.mark.slow
def test_fuzzed_odometry_and_imu_never_cost_an_answer():
    with graph(overrides=dict(BRIDGE, **{'node.robot_state_max_age': 1.0})) as g:
        g.set_walking(**GAIT)
        step(g, (12, 0), MU)
        source = g.node.state_source
        seq = [100]

        @settings(max_examples=40, deadline=None,
                  suppress_health_check=[HealthCheck.function_scoped_fixture])
        @given(z=anything, quat=st.tuples(anything, anything, anything, anything),
               rates=st.tuples(anything, anything, anything), age=st.floats(-2.0, 2.0),
               frame=st.sampled_from(['odom', 'map', '']), bad_stamp=st.booleans())
        def fuzz(z, quat, rates, age, frame, bad_stamp):
            odom, imu = sensors(now_s(g) - age, z=z, quat=quat, frame=frame)
            odom.twist.twist.linear.x, odom.twist.twist.linear.z, imu.angular_velocity.y = rates
            if bad_stamp:
                imu.header.stamp.nanosec = 1_500_000_000       # not below 10^9
            source._on_odometry(odom)        # what the subscription callbacks do
            source._on_imu(imu)
            seq[0] += 1
            out = g.probe.output_for(g.send(estimate(stamp=(seq[0], 0))))
            assert math.isfinite(out.pose.pose.position.z)
            assert abs(out.pose.pose.position.z - MU) < 0.2
        fuzz()
        counts = g.node.stats.snapshot()
        assert counts.get('callback_errors', 0) == 0
        assert g.diag()['published'] == seq[0] - 100 + 1          # every estimate answered
        assert counts['state_bridge.states'] + sum(
            v for k, v in counts.items() if k.startswith('rejected.state_bridge.')) == seq[0] - 100
