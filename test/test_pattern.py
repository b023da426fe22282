"""Walking pattern: LIPM consistency, periodicity, smooth swing, plate schedule."""

import dataclasses

import numpy as np
import pytest

from ground_height_corrector.model.params import GRAVITY, load_config
from ground_height_corrector.model.pattern import (SZ, Gait, PlanSampler, _samples, body_x,
                                                   bodies_at, build_pattern, bump,
                                                   pattern_table, quintic)
from ground_height_corrector.model.scenario import integer_step_dt


@pytest.fixture(scope='module')
def gait():
    return Gait.from_config(load_config())


def _zmp(gait, t):
    """ZMP reference relative to the FoR origin (stance foot in SS, linear in DS)."""
    tau = np.mod(t, gait.step_duration)
    v, half = gait.speed, 0.5 * gait.speed * gait.t_ss
    return np.where(tau < gait.t_ss, half - v * tau,
                    -half + v * gait.t_ss / gait.t_ds * (tau - gait.t_ss))


def test_body_follows_the_lipm_with_the_zmp_at_the_stance_foot(gait):
    t = np.linspace(0.0, 3 * gait.step_duration, 5001)
    x, xd, xdd = body_x(gait, t)
    omega2 = GRAVITY / gait.body_height
    np.testing.assert_allclose(xdd, omega2 * (x - _zmp(gait, t)), atol=1e-12)


def test_body_motion_is_periodic_and_smooth_at_phase_boundaries(gait):
    t = np.linspace(0.0, gait.step_duration, 400)
    for a, b in zip(body_x(gait, t), body_x(gait, t + gait.step_duration)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    eps = 1e-9
    for boundary in (gait.t_ss, gait.step_duration):
        left = body_x(gait, np.array([boundary - eps]))
        right = body_x(gait, np.array([boundary + eps]))
        assert left[0] == pytest.approx(right[0], abs=1e-8)   # x continuous
        assert left[1] == pytest.approx(right[1], abs=1e-7)   # ẋ continuous
        assert left[2] == pytest.approx(right[2], abs=1e-6)   # ẍ continuous (ZMP is)


def test_body_moves_forward_on_average_at_the_walking_speed(gait):
    t = np.linspace(0.0, gait.step_duration, 20001)[:-1]
    _, xd, _ = body_x(gait, t)
    # Relative to the FoR (moving at s/T) the mean velocity vanishes.
    assert np.mean(xd) == pytest.approx(0.0, abs=1e-6)


def test_polynomials_and_their_derivatives():
    q = np.linspace(0.0, 1.0, 2001)
    h = 1e-6
    for fn in (quintic, bump):
        val, d1, d2 = fn(q)
        np.testing.assert_allclose(d1[1:-1], (fn(q[1:-1] + h)[0] - fn(q[1:-1] - h)[0]) / (2 * h),
                                   atol=1e-6)
        np.testing.assert_allclose(d2[1:-1], (fn(q[1:-1] + h)[1] - fn(q[1:-1] - h)[1]) / (2 * h),
                                   atol=1e-5)
        assert d1[0] == d1[-1] == 0.0 and d2[0] == pytest.approx(0.0) and d2[-1] == pytest.approx(
            0.0)
    assert quintic(np.array([0.0, 1.0]))[0].tolist() == [0.0, 1.0]
    assert bump(np.array([0.5]))[0][0] == pytest.approx(1.0)


def test_feet_derivatives_match_finite_differences(gait):
    t = np.linspace(0.01, 2.0, 977)
    h = 1e-6
    b, _ = bodies_at(gait, t)
    bp, _ = bodies_at(gait, t + h)
    bm, _ = bodies_at(gait, t - h)
    for mass in range(3):
        for pos, vel in ((0, 2), (1, 3), (2, 4), (3, 5)):
            np.testing.assert_allclose(b[:, mass, vel],
                                       (bp[:, mass, pos] - bm[:, mass, pos]) / (2 * h),
                                       atol=2e-5)


def test_swing_foot_lifts_and_lands_gently_and_clears_h(gait):
    v = gait.speed
    for j in (1, 2, 3):
        foot = j % 2
        start, land = (j - 1) * gait.step_duration, (j - 1) * gait.step_duration + gait.t_ss
        b, plate = bodies_at(gait, np.array([start + 1e-9, land - 1e-9, 0.5 * (start + land)]))
        lift, touch, apex = b[:, 1 + foot]
        for sample in (lift, touch):
            assert sample[2] == pytest.approx(-v, abs=1e-6)    # no world-frame ẋ
            assert sample[3] == pytest.approx(0.0, abs=1e-6)   # no ż
            assert sample[5] == pytest.approx(0.0, abs=1e-4)   # no z̈
            assert sample[1] == pytest.approx(0.0, abs=1e-12)  # on the ground
        assert apex[1] == pytest.approx(gait.swing_height)
        assert plate[-1, foot] == j                           # over the new plate at the apex
        assert plate[0, foot] == j - 2


def test_stance_foot_stays_on_its_foothold(gait):
    t = np.linspace(0.0, 4.0, 3001)
    b, plate = bodies_at(gait, t)
    world_x = b[:, 1:, 0] + gait.speed * t[:, None] - 0.5 * gait.speed * gait.t_ss
    stance = b[:, 1:, 1] == 0.0
    expected = plate * gait.step_length
    np.testing.assert_allclose(world_x[stance], expected[stance], atol=1e-12)


def test_sampled_flat_pattern_equals_direct_evaluation():
    config = load_config()
    gait = Gait.from_config(config)
    dt = integer_step_dt(config.simulation.dt, gait.step_duration)
    tiled = build_pattern(gait, config.robot, dt, 4.8)
    direct, plate = bodies_at(gait, np.arange(tiled.table.shape[0]) * 0.5 * dt)
    np.testing.assert_allclose(tiled.bodies, direct, atol=1e-12)
    np.testing.assert_array_equal(tiled.plate, plate[::2])


def test_swing_clears_the_higher_foothold_by_h(gait):
    planned = np.zeros(12)
    planned[4:] = 0.05                          # a 5 cm step up onto foothold 3
    b, plate = bodies_at(gait, np.array([2 * gait.step_duration + 0.5 * gait.t_ss]), planned)
    assert plate[0, 1] == 3
    assert b[0, 2, 1] == pytest.approx(0.05 + gait.swing_height)


def test_planned_heights_move_feet_and_body(gait):
    config = load_config()
    planned = np.zeros(12)
    planned[4:] = 0.02                         # foothold 3 onward 2 cm higher (index j + 1)
    p = build_pattern(gait, config.robot, 0.8 / 533, 4.8, planned)
    t_touch = p.touchdown_time(3)
    i = int(round(t_touch / (0.5 * p.dt)))
    foot = 3 % 2
    assert p.bodies[i, 1 + foot, 1] == pytest.approx(0.02, abs=1e-9)
    assert p.bodies[-1, 0, 1] == pytest.approx(gait.body_height + 0.02, abs=1e-9)


def _reference_rows(gait, dt, n_half, heights, start):
    """Return the array version: bodies at the half-sample times, then their sums."""
    config = load_config()
    r = config.robot
    bodies, _ = _samples(gait, dt, np.arange(start, n_half), heights, GRAVITY)
    return pattern_table(bodies, np.array([r.body_mass, r.foot_mass, r.foot_mass]),
                         r.body_pitch_inertia)


@pytest.mark.parametrize('swing_height', [0.03, 0.05])
def test_plan_sampler_matches_the_array_pattern_for_steps_up_and_down(gait, swing_height):
    """The fused kernel against the naive arrays, stepping up, down and level (|Δz| both ways)."""
    g = dataclasses.replace(gait, swing_height=swing_height)
    r = load_config().robot
    dt, n_half = 0.8 / 533, 2 * 4 * 533 + 1
    sampler = PlanSampler(g, dt, n_half, np.array([r.body_mass, r.foot_mass, r.foot_mass]),
                          r.body_pitch_inertia)
    rng = np.random.default_rng(4)
    plans = [np.zeros(9), np.r_[0.0, 0.0, np.full(7, 0.03)], np.r_[0.0, 0.0, np.full(7, -0.03)],
             rng.normal(0.0, 0.02, 9)]
    for heights in plans:
        for start in (0, 2 * 177, 2 * 533, n_half - 1):
            got = sampler.table(heights, start)
            want = _reference_rows(g, dt, n_half, heights, start)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    # A height moved by 1 cm moves every z column of the rows it reaches, with the sign
    # of the move (body z follows the stance foothold up).
    up = sampler.table(plans[1])[-1]
    level = sampler.table(plans[0])[-1]
    assert up[SZ] - level[SZ] == pytest.approx(0.03 * (r.body_mass + 2 * r.foot_mass))


def test_plan_sampler_refuses_rows_or_heights_it_does_not_cover(gait):
    sampler = PlanSampler(gait, 0.8 / 533, 2 * 533 + 1, np.ones(3), 1.0)
    with pytest.raises(ValueError, match='start'):
        sampler.table(np.zeros(9), sampler.n_half)
    with pytest.raises(ValueError, match='heights'):
        sampler.table(np.zeros(2))
    with pytest.raises(ValueError, match='out must be'):
        sampler.fill(np.empty((3, 18)), np.zeros(9))
    with pytest.raises(ValueError, match='C-contiguous'):
        sampler.fill(np.empty((18, sampler.n_half)).T, np.zeros(9))
    with pytest.raises(ValueError, match='stop'):
        sampler.fill(np.empty((sampler.n_half, 18)), np.zeros(9), 10, 10)
    with pytest.raises(ValueError, match='stop'):
        sampler.fill(np.empty((sampler.n_half, 18)), np.zeros(9), 0, sampler.n_half + 1)


def test_plan_sampler_over_later_rows_and_another_apex_equals_the_whole_one(gait):
    """``first`` shifts the clock by whole rows, ``swing_height`` replaces the apex: exactly."""
    masses = np.array([40.0, 3.0, 3.0])
    dt, n_half, first = 0.8 / 533, 3 * 533 + 1, 700
    heights = np.array([0.0, 0.0, 0.02, -0.01, 0.03, 0.0, 0.0, 0.0, 0.0])
    whole = PlanSampler(gait, dt, n_half, masses, 1.0).table(heights)
    part = PlanSampler(gait, dt, n_half - first, masses, 1.0, first=first)
    np.testing.assert_array_equal(part.table(heights), whole[first:])
    high = dataclasses.replace(gait, swing_height=gait.swing_height + 0.02)
    want = PlanSampler(high, dt, n_half, masses, 1.0).table(heights)[first:]
    out = np.empty((part.n_half, 18))
    part.fill(out, heights, swing_height=high.swing_height)
    np.testing.assert_array_equal(out, want)
    assert not np.array_equal(out, whole[first:])      # the apex does reach the table
    part.fill(out, heights)                            # and is not kept for the next call
    np.testing.assert_array_equal(out, whole[first:])


def test_plan_sampler_fills_only_the_rows_asked_for(gait):
    sampler = PlanSampler(gait, 0.8 / 533, 2 * 533 + 1, np.array([40.0, 3.0, 3.0]), 1.0)
    heights = np.array([0.0, 0.0, 0.02, -0.01, 0.03, 0.0, 0.0, 0.0, 0.0])
    out = np.full((sampler.n_half, 18), -7.0)
    sampler.fill(out, heights, 100, 700)
    np.testing.assert_array_equal(out[100:700], sampler.table(heights)[100:700])
    assert np.all(out[:100] == -7.0) and np.all(out[700:] == -7.0)
