"""The RobotState bridge (ros/state_bridge.py): Odometry + Imu + step timing -> RobotState."""

import dataclasses
import math

from hypothesis import given, settings, strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from sensor_msgs.msg import Imu

from ground_height_corrector.checks import Rejection
from ground_height_corrector.model import params
from ground_height_corrector.model.pattern import Gait, body_x
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.model.walker import WalkingPlant
from ground_height_corrector.ros import state_bridge as sb
from ground_height_corrector.sim import sensors

GAIT = Gait(step_length=0.35, step_duration=0.8, swing_height=0.03, double_support_ratio=0.2,
            body_height=0.9)
NOW = 100.0
T_SS, T_DS = 0.64, 0.16


def set_stamp(header, t):
    ns = int(round(t * 1e9))
    header.stamp.sec, header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def about_y(angle):
    return (0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2))


def odometry(z=0.9, quat=(0.0, 0.0, 0.0, 1.0), linear=(0.0, 0.0, 0.0),
             angular=(0.0, 0.0, 0.0), stamp=NOW, frame='odom', child='base_link'):
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame, child
    set_stamp(msg.header, stamp)
    msg.pose.pose.position.x, msg.pose.pose.position.z = 3.0, z
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = quat
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z = linear
    t.angular.x, t.angular.y, t.angular.z = angular
    return msg


def imu(quat=(0.0, 0.0, 0.0, 1.0), gyro=(0.0, 0.0, 0.0), stamp=NOW, frame='imu_link'):
    msg = Imu()
    msg.header.frame_id = frame
    set_stamp(msg.header, stamp)
    o = msg.orientation
    o.x, o.y, o.z, o.w = quat
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = gyro
    return msg


def footholds(elapsed=0.3, **kwargs):
    values = dict(touchdown_time=NOW - elapsed, touchdown_foot='left', landed_plan=0.0,
                  previous_plan=0.0)
    values.update(kwargs)
    return sb.Footholds(**values)


def bridge(odom=None, imu_msg=None, feet=None, config=sb.BridgeConfig(), **kwargs):
    return sb.robot_state_from(odom if odom is not None else odometry(),
                               imu_msg if imu_msg is not None else imu(),
                               GAIT, feet if feet is not None else footholds(), NOW, config,
                               **kwargs)


# -- signs and derivations -----------------------------------------------------------------
def test_forward_pitch_gives_positive_phi():
    state = bridge(imu_msg=imu(quat=about_y(0.05), gyro=(0.0, 0.3, 0.0)))
    assert isinstance(state, RobotState), state
    assert state.phi == pytest.approx(0.05)
    assert state.phi_rate == pytest.approx(0.3)
    # That rotation really is "forward": the trunk's up axis leans towards +x (walking).
    x, y, z, w = about_y(0.05)
    up_x = 2 * (x * z + w * y)
    assert up_x > 0


def test_backward_pitch_and_yaw_independence():
    yaw = (0.0, 0.0, math.sin(0.6), math.cos(0.6))       # walking towards 69° in the map
    pitch = about_y(-0.04)
    # q = q_yaw ⊗ q_pitch (ZYX): the pitch is still -0.04 whatever the heading.
    ax, ay, az, aw = yaw
    bx, by, bz, bw = pitch
    q = (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)
    state = bridge(imu_msg=imu(quat=q))
    assert state.phi == pytest.approx(-0.04)


def test_planned_pitch_is_subtracted():
    config = sb.BridgeConfig(planned_pitch=0.02)
    assert bridge(imu_msg=imu(quat=about_y(0.05)), config=config).phi == pytest.approx(0.03)


def test_phase_from_touchdown():
    # Single support of the next step: phase = elapsed − T_ds, the landed foot stands.
    ss = bridge(feet=footholds(elapsed=0.30, landed_plan=0.05, previous_plan=0.01,
                               landed_height=0.055, previous_height=0.0))
    assert ss.phase == pytest.approx(0.30 - T_DS)
    assert (ss.stance_foot, ss.stance_plan, ss.other_plan) == ('left', 0.05, 0.01)
    assert ss.stance_height == pytest.approx(0.005) and ss.other_height == pytest.approx(-0.01)
    # Double support right after the touchdown: phase T_ss + elapsed, the other foot stands.
    ds = bridge(feet=footholds(elapsed=0.05, landed_plan=0.05, previous_plan=0.01))
    assert ds.phase == pytest.approx(T_SS + 0.05)
    assert (ds.stance_foot, ds.stance_plan, ds.other_plan) == ('right', 0.01, 0.05)
    # The boundary: at elapsed = T_ds the step begins (phase 0).
    assert bridge(feet=footholds(elapsed=T_DS)).phase == pytest.approx(0.0, abs=1e-9)


def test_z_is_body_height_minus_plan():
    # Flat plan on a foothold at 0.05 m: the body is planned 0.9 m above it, x_b ahead.
    phase = 0.3 - T_DS
    xb, xbd, _ = (float(v[0]) for v in body_x(GAIT, np.array([phase])))
    state = bridge(odometry(z=0.05 + 0.9 + 0.004, linear=(0.0, 0.0, 0.02)),
                   feet=footholds(landed_plan=0.05, previous_plan=0.05))
    assert state.z == pytest.approx(0.004)
    assert state.z_rate == pytest.approx(0.02)
    assert abs(xb) > 1e-3 and abs(xbd) > 1e-3      # so the pitched case below tests x_b


def test_twist_is_in_the_base_frame():
    # Pitched by φ, moving straight up at 0.1 m/s in the odometry frame: in the base frame
    # that velocity has an x part; the bridge must turn it back (ż_world = 0.1).
    phi = 0.05
    v_base = (-math.sin(phi) * 0.1, 0.0, math.cos(phi) * 0.1)      # Rᵀ (0, 0, 0.1)
    pitched = bridge(odometry(quat=about_y(phi), linear=v_base), imu(quat=about_y(phi)))
    level = bridge(odometry(quat=about_y(phi), linear=(0.0, 0.0, 0.1)), imu(quat=about_y(phi)))
    assert pitched.z_rate != pytest.approx(level.z_rate)
    phase = pitched.phase
    xb, xbd, _ = (float(v[0]) for v in body_x(GAIT, np.array([phase])))
    assert pitched.z_rate == pytest.approx(0.1 + xbd * math.sin(phi))


def test_body_offset_and_compression():
    config = sb.BridgeConfig(body_offset=0.2, contact_compression=0.006)
    state = bridge(odometry(z=0.7), config=config)
    assert state.z == pytest.approx(-0.006)
    cfg = params.load_config()
    assert sb.model_compression(cfg, 0.1, GAIT) == pytest.approx(9.81 * 60.0 / 1e5, rel=1e-3)
    assert sb.model_compression(cfg, 0.7, GAIT) == pytest.approx(9.81 * 30.0 / 1e5, rel=1e-3)


def test_model_compression_from_config():
    cfg = params.load_config()
    config = sb.BridgeConfig(contact_compression=None)
    state = bridge(config=config, model_config=cfg)        # single support, body at plan
    assert state.z == pytest.approx(-sb.model_compression(cfg, state.phase, GAIT))


def test_stamp_on_the_callers_clock():
    state = bridge(odometry(stamp=NOW - 0.02), imu(stamp=NOW - 0.01), arrival=5.0)
    assert state.stamp == pytest.approx(5.0 - 0.02)
    assert bridge().stamp == pytest.approx(NOW)


# -- rejections ----------------------------------------------------------------------------
@pytest.mark.parametrize('reason, kwargs', [
    ('non_finite_odometry', dict(odom=odometry(z=math.nan))),
    ('non_finite_odometry', dict(odom=odometry(linear=(0.0, math.inf, 0.0)))),
    ('non_finite_imu', dict(imu_msg=imu(gyro=(math.nan, 0.0, 0.0)))),
    ('bad_quaternion', dict(odom=odometry(quat=(0.0, 0.0, 0.0, 0.0)))),
    ('bad_quaternion', dict(imu_msg=imu(quat=(0.0, 0.0, 0.0, 0.0)))),
    ('bad_quaternion', dict(imu_msg=imu(quat=(0.0, 0.5, 0.0, 0.5)))),
    ('stale', dict(odom=odometry(stamp=NOW - 0.5))),
    ('stale', dict(imu_msg=imu(stamp=NOW - 0.5))),
    ('future_stamp', dict(imu_msg=imu(stamp=NOW + 0.5))),
    ('odometry_frame', dict(odom=odometry(frame='map'))),
    ('base_frame', dict(odom=odometry(child='wheel'),
                        config=sb.BridgeConfig(base_frame='base_link'))),
    ('imu_frame', dict(config=sb.BridgeConfig(imu_frame='trunk_imu'))),
    ('gyro_saturated', dict(imu_msg=imu(gyro=(0.0, 35.0, 0.0)))),
    ('gyro_saturated', dict(imu_msg=imu(gyro=(0.0, 0.0, -5.0)),
                            config=sb.BridgeConfig(gyro_limit=5.0))),
    ('no_touchdown', dict(feet=footholds(touchdown_time=None))),
    ('touchdown_missed', dict(feet=footholds(elapsed=T_DS + 0.81))),
    ('touchdown_future', dict(feet=footholds(elapsed=-0.5))),
    ('stance_foot', dict(feet=footholds(touchdown_foot='middle'))),
    ('non_finite_plan', dict(feet=footholds(landed_plan=math.nan))),
    ('non_finite_plan', dict(feet=footholds(next_plan=math.inf))),
])
def test_rejections(reason, kwargs):
    result = bridge(**kwargs)
    assert isinstance(result, Rejection), result
    assert result.reason == reason and result.reason in sb.REASONS
    assert result.message


def test_unavailable_imu_fields():
    no_orientation = imu()
    no_orientation.orientation_covariance[0] = -1.0
    assert bridge(imu_msg=no_orientation).reason == 'orientation_unavailable'
    no_gyro = imu()
    no_gyro.angular_velocity_covariance[0] = -1.0
    assert bridge(imu_msg=no_gyro).reason == 'gyro_unavailable'


def test_bad_gait_rejected():
    gait = dataclasses.replace(GAIT, step_duration=0.0)
    result = sb.robot_state_from(odometry(), imu(), gait, footholds(), NOW)
    assert result.reason == 'bad_gait'


# -- fuzz: never raises, never a non-finite state ------------------------------------------
floats = st.floats(allow_nan=True, allow_infinity=True)
small = st.floats(-2.0, 2.0)
quats = st.one_of(st.tuples(floats, floats, floats, floats),
                  st.tuples(small, small, small, small))


@settings(max_examples=300, deadline=None)
@given(z=floats, q_odom=quats, q_imu=quats, linear=st.tuples(floats, floats, floats),
       angular=st.tuples(small, small, small), gyro=st.tuples(floats, small, small),
       odom_age=st.floats(-1.0, 1.0), imu_age=st.floats(-1.0, 1.0),
       elapsed=st.one_of(floats, st.floats(-0.2, 1.2)), plans=st.tuples(floats, small, small),
       foot=st.sampled_from(['left', 'right', '']))
def test_fuzz(z, q_odom, q_imu, linear, angular, gyro, odom_age, imu_age, elapsed, plans,
              foot):
    odom = odometry(z=z, quat=q_odom, linear=linear, angular=angular, stamp=NOW - odom_age)
    imu_msg = imu(quat=q_imu, gyro=gyro, stamp=NOW - imu_age)
    feet = sb.Footholds(NOW - elapsed if math.isfinite(elapsed) else elapsed, foot,
                        plans[0], plans[1], plans[2])
    result = sb.robot_state_from(odom, imu_msg, GAIT, feet, NOW)
    if isinstance(result, Rejection):
        assert result.reason in sb.REASONS
        return
    assert isinstance(result, RobotState)
    values = (result.z, result.z_rate, result.phi, result.phi_rate, result.phase,
              result.stance_height, result.other_height, result.stance_plan,
              result.other_plan, result.stamp)
    assert all(math.isfinite(v) for v in values), result
    assert 0.0 <= result.phase < GAIT.step_duration
    assert abs(result.phi) <= math.pi / 2 + 1e-12


# -- against the demo robot's own report -----------------------------------------------------
def plant_messages(plant, now):
    """Odometry and Imu the demo robot sends before its next step, and its footholds.

    The messages are the demo robot's own (``sim/sensors.py`` from the plant's
    ``body_motion``); the footholds are the plant's re-anchored plans (the convention of
    the state it reports) with the touchdown T_ds before the step starts.
    """
    k = plant.step
    motion = plant.body_motion()
    odom, imu_msg = sensors.odometry_imu(motion, now, 'map')
    delta = plant._anchor_delta()
    landed_plan = float(plant.planned[k + 1] + delta)        # the re-anchored plans
    previous_plan = float(plant.planned[k] + delta)
    feet = sb.Footholds(touchdown_time=now - plant.gait.t_ds,
                        touchdown_foot=('left', 'right')[k % 2],
                        landed_plan=landed_plan, previous_plan=previous_plan,
                        landed_height=float(plant.real[k + 1]),
                        previous_height=float(plant.real[k]))
    return odom, imu_msg, feet, motion.pattern_shift


@pytest.mark.slow
def test_matches_the_demo_robots_report():
    """Tolerances: 1e-9 rad, rad/s for φ, φ̇ (the same numbers, a quaternion apart).

    z, ż: the bridge does not know the plant's horizontal pattern shift ξ (the
    re-pivoting's bookkeeping, model/walker.py: a sum of sub-millimetre shifts, 0.05 mm
    after these steps), which puts the body ξ further forward than the bridge's x_b:
    z differs by ξ sin φ, ż by ξ cos φ φ̇ (about 1e-6 m and 3e-5 m/s here); the
    tolerances are those bounds (+1 %), and 1e-12 for the foothold bookkeeping.
    """
    cfg = params.load_config()
    rng = np.random.default_rng(3)
    heights = np.concatenate([[0.0, 0.0], np.cumsum(rng.uniform(-0.02, 0.02, 10))])
    plant = WalkingPlant(cfg, heights)
    gait = plant.gait
    # The plant's odometry is its body; the demo's frame.
    config = sb.BridgeConfig(odometry_frame='map', contact_compression=0.0)
    compared = 0
    for k in range(8):
        if k:
            plant.walk(float(heights[k + 1]) + rng.uniform(-0.005, 0.005))
        report = plant.robot_state()
        odom, imu_msg, feet, xi = plant_messages(plant, NOW)
        state = sb.robot_state_from(odom, imu_msg, gait, feet, NOW, config)
        assert isinstance(state, RobotState), state
        assert state.phase == pytest.approx(report.phase, abs=1e-9)
        assert state.stance_foot == report.stance_foot
        assert state.phi == pytest.approx(report.phi, abs=1e-9)
        assert state.phi_rate == pytest.approx(report.phi_rate, abs=1e-9)
        assert abs(xi) < 1e-3
        assert state.z == pytest.approx(report.z, abs=1.01 * abs(xi * math.sin(report.phi))
                                        + 1e-12)
        assert state.z_rate == pytest.approx(report.z_rate,
                                             abs=1.01 * abs(xi * report.phi_rate) + 1e-12)
        assert state.stance_plan == pytest.approx(report.stance_plan, abs=1e-12)
        assert state.other_plan == pytest.approx(report.other_plan, abs=1e-12)
        assert state.stance_height == pytest.approx(report.stance_height, abs=1e-12)
        assert state.other_height == pytest.approx(report.other_height, abs=1e-12)
        compared += 1
    assert compared == 8


# -- the foothold bookkeeping the node keeps ----------------------------------------------
def test_foothold_tracker():
    tracker = sb.FootholdTracker(first_foot='right', keep=3)
    assert tracker.footholds().touchdown_time is None
    assert bridge(feet=tracker.footholds()).reason == 'no_touchdown'
    tracker.planned('odom', 1, 0.02)
    tracker.planned('odom', 2, 0.05)
    assert tracker.touchdown('odom', 7, 0.0, NOW) == 'unplanned'
    assert tracker.touchdown('map', 1, 0.0, NOW) == 'unplanned'     # another frame's stamp
    assert tracker.touchdown('odom', 1, 0.021, NOW - 1.0) is None
    first = tracker.footholds()
    assert (first.touchdown_foot, first.landed_plan, first.previous_plan) == ('right', 0.02, 0.02)
    assert first.landed_height == 0.021 and first.previous_height == 0.021
    assert tracker.touchdown('odom', 2, 0.047, NOW - 0.3) is None
    feet = tracker.footholds(next_plan=0.06)
    assert feet == sb.Footholds(NOW - 0.3, 'left', 0.05, 0.02, 0.06, 0.047, 0.021)
    state = bridge(feet=feet)
    assert (state.stance_foot, state.stance_plan, state.other_plan) == ('left', 0.05, 0.02)
    assert state.stance_height == pytest.approx(-0.003)
    assert tracker.touchdown('odom', 2, 0.047, NOW) == 'unplanned'  # used up
    tracker.planned('odom', 3, math.nan)
    assert tracker.touchdown('odom', 3, 0.0, NOW) == 'non_finite'
    for stamp in range(10, 15):                                      # bounded memory
        tracker.planned('odom', stamp, 0.0)
    assert tracker.touchdown('odom', 10, 0.0, NOW) == 'unplanned'
    assert tracker.touchdown('odom', 14, 0.0, NOW) is None
    with pytest.raises(ValueError):
        sb.FootholdTracker(first_foot='middle')


def test_reanchored_footholds_are_the_plants_convention():
    """reanchor: both footholds move by the landed one's measured error Δ (model/walker.py)."""
    tracker = sb.FootholdTracker()
    tracker.planned('map', 1, 0.02)
    tracker.planned('map', 2, 0.05)
    tracker.touchdown('map', 1, 0.024, NOW - 1.0)
    tracker.touchdown('map', 2, 0.047, NOW - 0.2)
    feet = tracker.footholds(reanchor=True)
    assert feet.landed_plan == 0.047                     # planned where it was measured
    assert feet.previous_plan == pytest.approx(0.024 + (0.047 - 0.05))
    state = bridge(feet=feet)
    assert state.stance_height == pytest.approx(0.0)
    assert state.other_height == pytest.approx(0.003)   # −Δ
    # The world height of the body is the same in both conventions (z + stance plan).
    plain = bridge(feet=tracker.footholds())
    assert plain.z + plain.stance_plan == pytest.approx(state.z + state.stance_plan, abs=1e-12)


def test_exactly_one_missed_touchdown_is_missed():
    """A fall reports no touchdown: one step later elapsed is T_ds + T to the rounding."""
    elapsed = (7 + 1) * 0.8 - (6 + 1 - 0.2) * 0.8          # as the walk's clock computes it
    assert bridge(feet=footholds(elapsed=elapsed)).reason == 'touchdown_missed'


@pytest.mark.slow
def test_closed_loop_state_matches_the_reported_one():
    """The bridge's state in the closed loop (policy corrected_bridge) beside the report.

    Same walk, every step: phase and pitch exact; z + stance plan (the body's height in
    the world) within 1 mm, ż within 5 mm/s (the pattern shift ξ the bridge does not
    know, ξ sin φ and ξ φ̇); the plans within 5-6 mm (the touchdowns' measurement noise, 1 mm
    sd, which the plant's own re-anchoring does not have).
    """
    from ground_height_corrector.sim import evaluate as ev
    from ground_height_corrector.sim.policies import PolicySpec
    cfg = params.load_config()
    setting = ev.PRESETS['hard']
    steps = 60
    terrain, mu, sigma = ev.seed_world(setting, 7000, steps)
    plant = ev.make_plant(setting.plant, ev.plant_config(setting, cfg), terrain.heights)
    policy = PolicySpec('corrected_bridge', 'corrected_bridge').build(cfg, seed=7000)
    ev.walk(plant, policy, mu, sigma, steps, cfg.walking)
    # The first state after a refused one (after a fall) is compared without its rear
    # foothold: the plant stands up on the real heights, which no touchdown reported.
    pairs = [(b, r, previous is None) for (b, r), (previous, _) in
             zip(policy.states[1:], policy.states) if b is not None]
    falls = sum(r.fell for r in plant.records)
    # Refused: the first step (no touchdown yet) and the step after each fall.
    assert len(pairs) == steps - 1 - falls
    assert policy.bridge_rejections == {'no_touchdown': 1, **(
        {'touchdown_missed': falls} if falls else {})}
    for b, r, after_refusal in pairs:
        assert b.phase == pytest.approx(r.phase, abs=1e-9)
        assert b.phi == pytest.approx(r.phi, abs=1e-12)
        assert b.phi_rate == pytest.approx(r.phi_rate, abs=1e-12)
        assert b.z + b.stance_plan == pytest.approx(r.z + r.stance_plan, abs=1e-3)
        assert b.z_rate == pytest.approx(r.z_rate, abs=5e-3)
        assert b.stance_plan == pytest.approx(r.stance_plan, abs=5e-3)
        assert b.stance_height == pytest.approx(r.stance_height, abs=1e-12)
        if not after_refusal:
            assert b.other_plan == pytest.approx(r.other_plan, abs=1e-2)
            assert b.other_height == pytest.approx(r.other_height, abs=5e-3)
    assert falls and sum(after for *_, after in pairs) == falls + 1     # the case was walked
