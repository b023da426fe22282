"""Equations of motion, contacts, stabiliser and integrator of the three-mass model.

Each test is built to fail on a sign error or a missing inertial term.
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.indicators import raw_indicators
from ground_height_corrector.model.params import GRAVITY, load_config
from ground_height_corrector.model.pattern import bodies_at, pattern_table
from ground_height_corrector.model.reference import ReferenceModel
from ground_height_corrector.model.scenario import Scenario

from support.model import run_static, static_energy, static_table


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def scenario(config):
    return Scenario(config)


def _row(table, i=0):
    return tuple(float(v) for v in table[i])


def _evaluate(config, table, state, ground=(0.0, 0.0), row=0):
    z, zd, ph, phd = state
    return dyn.evaluate(z, zd, ph, phd, _row(table, row), ground[0], ground[1],
                        tuple(dyn.parameter_vector(config)))


def test_sincos_matches_libm_where_used():
    x = np.linspace(-1.0, 1.0, 20001)
    s = np.array([dyn.sincos(v)[0] for v in x[::40]])
    c = np.array([dyn.sincos(v)[1] for v in x[::40]])
    assert np.max(np.abs(s - np.sin(x[::40]))) < 4e-16
    assert np.max(np.abs(c - np.cos(x[::40]))) < 4e-16


def test_free_fall_without_contact(config):
    table, _ = static_table(config, 1)
    for ph in (-0.1, 0.0, 0.05):
        out = _evaluate(config, table, (0.0, -0.3, ph, 0.0), ground=(-1.0, -1.0))
        assert out[0] == pytest.approx(-GRAVITY, abs=1e-12)   # z̈ = −g
        assert out[1] == pytest.approx(0.0, abs=1e-12)        # no torque on φ
        assert out[2] == out[3] == out[4] == 0.0               # no force, no T_stab in flight


def test_static_standing_carries_the_weight_and_settles(config):
    dt = 0.0015
    trace, acc, _ = run_static(config, (-0.001, 0.0, 0.02, 0.0), 2000, dt)
    assert acc[dyn.A_FELL, 0] == 0
    total = trace[-1, dyn.TR_F0] + trace[-1, dyn.TR_F1]
    assert total == pytest.approx(config.total_mass * GRAVITY, rel=1e-6)
    assert abs(trace[-1, dyn.TR_PHI]) < 1e-6
    # Two springs in parallel carry M g: z = −M g / (2 k).
    assert trace[-1, dyn.TR_Z] == pytest.approx(
        -config.total_mass * GRAVITY / (2 * config.contact.stiffness), rel=1e-4)


def test_weight_in_front_of_the_pivot_tips_forward(config):
    """φ > 0 is forward pitch: a body ahead of the pivot must accelerate φ positively."""
    ahead, _ = static_table(config, 1, body=(0.05, 0.9))
    behind, _ = static_table(config, 1, body=(-0.05, 0.9))
    state = (-0.003, 0.0, 0.0, 0.0)
    fwd = _evaluate(config, ahead, state)
    back = _evaluate(config, behind, state)
    assert fwd[1] > 0.0
    assert back[1] == pytest.approx(-fwd[1], rel=1e-12)   # mirror symmetry in x
    assert back[0] == pytest.approx(fwd[0], rel=1e-12)


def test_front_foot_contact_tilts_backwards(config):
    """An early contact under the front foot must push φ negative (EC tilts backwards)."""
    table, _ = static_table(config, 1)
    out = _evaluate(config, table, (0.0, 0.0, 0.0, 0.0), ground=(-1.0, 0.002))
    assert out[3] > 0.0 and out[2] == 0.0
    assert out[1] < 0.0


def test_stabiliser_sign_saturation_and_flight(config):
    table, _ = static_table(config, 1)
    limit = config.torque_limit
    assert limit == pytest.approx(0.5 * 0.272 * 60 * GRAVITY)   # ≈ 80 N m, Table I
    small = _evaluate(config, table, (-0.003, 0.0, 0.001, 0.0))
    assert small[4] == pytest.approx(-config.stabilizer.kp * 0.001)
    assert small[5] == 0.0
    big = _evaluate(config, table, (-0.003, 0.0, -0.1, 0.0))
    assert big[4] == pytest.approx(limit) and big[5] == 1.0
    flying = _evaluate(config, table, (0.05, 0.0, -0.1, 0.0))
    assert flying[4] == 0.0 and flying[5] == 0.0


def test_force_scaled_limit(config):
    cfg = config.replace(stabilizer={'limit_mode': 'force'})
    table, _ = static_table(cfg, 1)
    out = _evaluate(cfg, table, (-0.003, 0.0, -0.05, -1.0))   # one foot loaded, T_raw 400 N m
    assert out[5] == 1.0
    assert out[4] == pytest.approx(0.5 * cfg.robot.sole_length * (out[2] + out[3]))


@settings(max_examples=300, deadline=None)
@given(z=st.floats(-0.02, 0.02), zd=st.floats(-3, 3), ph=st.floats(-0.3, 0.3),
       phd=st.floats(-3, 3), g0=st.floats(-0.03, 0.03), g1=st.floats(-0.03, 0.03))
def test_contacts_never_pull(z, zd, ph, phd, g0, g1):
    config = load_config()
    table, _ = static_table(config, 1)
    out = _evaluate(config, table, (z, zd, ph, phd), ground=(g0, g1))
    for force, pen in ((out[2], out[7]), (out[3], out[8])):
        assert force >= 0.0
        if pen <= 0.0:
            assert force == 0.0


def _lagrangian_accelerations(config, gait, t, q, qd, forces, torque):
    """q̈ from L(q, q̇, t) differentiated numerically (independent of the kernels)."""
    r = config.robot
    masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])

    def positions(qq, tt):
        bodies, _ = bodies_at(gait, tt)
        x, zr = bodies[:, 0], bodies[:, 1]
        c, s = np.cos(qq[1]), np.sin(qq[1])
        return x * c + zr * s, qq[0] - x * s + zr * c

    def lagrangian(qq, qqd, tt):
        # Velocities by differentiating positions along (q + q̇ τ, t + τ).
        h = 1e-6
        xp, zp = positions(qq + h * qqd, tt + h)
        xm, zm = positions(qq - h * qqd, tt - h)
        vx, vz = (xp - xm) / (2 * h), (zp - zm) / (2 * h)
        _, zpos = positions(qq, tt)
        kinetic = 0.5 * np.sum(masses * (vx**2 + vz**2)) + 0.5 * r.body_pitch_inertia * qqd[1]**2
        return kinetic - np.sum(masses * GRAVITY * zpos)

    def momentum(qq, qqd, tt):   # ∂L/∂q̇ (L is quadratic in q̇: central differences are exact)
        e = np.eye(2)
        return np.array([(lagrangian(qq, qqd + e[i], tt) - lagrangian(qq, qqd - e[i], tt)) / 2
                         for i in range(2)])

    e = np.eye(2)
    h = 1e-5
    mass = np.array([(momentum(q, qd + e[i], t) - momentum(q, qd - e[i], t)) / 2
                     for i in range(2)]).T
    dp_dq = np.array([(momentum(q + h * e[i], qd, t) - momentum(q - h * e[i], qd, t)) / (2 * h)
                      for i in range(2)]).T
    dp_dt = (momentum(q, qd, t + h) - momentum(q, qd, t - h)) / (2 * h)
    dl_dq = np.array([(lagrangian(q + h * e[i], qd, t) - lagrangian(q - h * e[i], qd, t))
                      / (2 * h) for i in range(2)])
    # Generalised forces: vertical contact forces at the feet and T_stab on φ.
    bodies, _ = bodies_at(gait, t)
    c, s = np.cos(q[1]), np.sin(q[1])
    gen = np.array([0.0, torque])
    for foot, force in enumerate(forces):
        x, zr = bodies[1 + foot, 0], bodies[1 + foot, 1]
        gen += force * np.array([1.0, -(x * c + zr * s)])
    return np.linalg.solve(mass, dl_dq + gen - dp_dq @ qd - dp_dt)


@pytest.mark.parametrize('t, state', [
    (0.13, (-0.004, 0.02, 0.01, -0.1)),
    (0.55, (-0.002, -0.05, -0.02, 0.3)),
    (0.70, (0.001, 0.1, 0.05, 0.2)),
])
def test_equations_of_motion_match_the_lagrangian(config, scenario, t, state):
    gait = scenario.gait
    bodies, _ = bodies_at(gait, np.array([t]))
    r = config.robot
    table = pattern_table(bodies, np.array([r.body_mass, r.foot_mass, r.foot_mass]),
                          r.body_pitch_inertia)
    out = _evaluate(config, table, state, ground=(0.0, 0.0))
    expected = _lagrangian_accelerations(config, gait, t, np.array(state[0::2]),
                                         np.array(state[1::2]), (out[2], out[3]), out[4])
    assert out[0] == pytest.approx(expected[0], rel=1e-5, abs=1e-5)
    assert out[1] == pytest.approx(expected[1], rel=1e-5, abs=1e-5)


def test_energy_is_conserved_without_dissipation(config):
    cfg = config.replace(contact={'damping': 0.0}, stabilizer={'kp': 0.0, 'kd': 0.0})
    dt = 0.0005
    trace, acc, bodies = run_static(cfg, (0.004, 0.0, 0.01, 0.0), 4000, dt)
    assert acc[dyn.A_FELL, 0] == 0
    energy = static_energy(cfg, trace, bodies)
    # The robot bounces on its springs (contacts open and close) for 2 s.
    assert np.any(trace[:, dyn.TR_F0] == 0.0) and np.any(trace[:, dyn.TR_F0] > 0.0)
    swing = np.ptp(energy)
    assert swing / abs(energy[0]) < 1e-4


def test_damping_only_removes_energy(config):
    cfg = config.replace(stabilizer={'kp': 0.0, 'kd': 0.0})
    trace, _, bodies = run_static(cfg, (0.004, 0.0, 0.01, 0.0), 4000, 0.0005)
    energy = static_energy(cfg, trace, bodies)
    assert energy[-1] < energy[0]
    assert np.all(np.diff(energy) < 1e-6 * abs(energy[0]))


def test_angular_momentum_balance(config, scenario):
    """dL0/dt = g A − Σ F_j a_j + T_stab + z H (moments about the co-moving ground point)."""
    ref = ReferenceModel(config)
    gait = scenario.gait
    r = config.robot
    masses = np.array([r.body_mass, r.foot_mass, r.foot_mass])
    rng = np.random.default_rng(3)
    for _ in range(5):
        t = rng.uniform(0.05, 0.75)
        y = np.array([-0.004, 0.01, 0.008, -0.05])
        f = ref.rhs(gait, np.zeros(10), 99)
        h = 1e-5

        def l0(yy, tt):
            bodies, _ = bodies_at(gait, tt)
            return ref.accelerations(yy[[0, 2]], yy[[1, 3]], bodies, np.zeros(2))[6]
        y_plus = y + h * f(t, y)
        y_minus = y - h * f(t, y)
        rate = (l0(y_plus, t + h) - l0(y_minus, t - h)) / (2 * h)
        bodies, _ = bodies_at(gait, t)
        out = ref.accelerations(y[[0, 2]], y[[1, 3]], bodies, np.zeros(2))
        zdd, phdd = out[0], out[1]
        x, zr, xd, zrd, xdd, zrdd = bodies.T
        c, s = np.cos(y[2]), np.sin(y[2])
        a, b = x * c + zr * s, -x * s + zr * c
        b_t = -xd * s + zrd * c
        horizontal = np.sum(masses * (xdd * c + zrdd * s + 2 * y[3] * b_t - a * y[3]**2
                                      + b * phdd))
        moments = (GRAVITY * np.sum(masses * a) - out[2] * a[1] - out[3] * a[2] + out[4]
                   + y[0] * horizontal)
        assert rate == pytest.approx(moments, rel=2e-5, abs=1e-4)
        assert np.isfinite(zdd)


def test_kernel_matches_numpy_reference_to_round_off(config, scenario):
    ref = ReferenceModel(config)
    for offset in (0.012, -0.02):
        run = scenario.run(offset)
        trace, acc = ref.simulate(scenario.pattern, scenario.ground, scenario.changed,
                                  scenario.arm, scenario.initial_state, offset)
        assert trace.shape == run.trace.shape
        assert np.max(np.abs(trace[:, dyn.TR_PHI] - run.trace[:, dyn.TR_PHI])) < 1e-12
        assert np.max(np.abs(trace[:, dyn.TR_Z] - run.trace[:, dyn.TR_Z])) < 1e-12
        ours = raw_indicators(acc)
        for name, value in run.indicators.items():
            assert ours[name][0] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True)


@pytest.mark.slow
@pytest.mark.parametrize('offset', [0.0, 0.01, -0.015])
def test_rk4_at_table_i_step_matches_a_tight_dop853_reference(config, scenario, offset):
    """The fixed 1.5 ms RK4 step against scipy's DOP853 at rtol 1e-10 (continuous pattern)."""
    ref = ReferenceModel(config)
    t_end = 3.4
    n = int(round(t_end / scenario.dt))
    f = ref.rhs(scenario.gait, np.zeros(20), config.simulation.change_footstep, offset)
    times = np.arange(n) * scenario.dt
    sol = solve_ivp(f, (0.0, times[-1]), scenario.initial_state, method='DOP853', rtol=1e-10,
                    atol=1e-12, t_eval=times, max_step=2e-3)
    assert sol.success
    run = scenario.run(offset)
    phi_rk4 = run.trace[:n, dyn.TR_PHI]
    err = np.max(np.abs(sol.y[2] - phi_rk4))
    # The damper makes the contact force jump at touchdown, so RK4's error shrinks only
    # about linearly with dt across contacts (measured: 1.0e-5 .. 2.5e-5 rad at 1.5 ms,
    # 2e-6 .. 7e-6 at 0.375 ms). 5e-5 rad is 0.5 % of the normal-walking φ range and
    # < 0.5 % of the EC/LC effects the indicators measure (1e-2 .. 1e-1 rad).
    assert err < 5e-5
    assert np.max(np.abs(sol.y[0] - run.trace[:n, dyn.TR_Z])) < 3e-5
    assert np.max(sol.y[2]) == pytest.approx(np.max(phi_rk4), abs=5e-5)
    assert np.min(sol.y[2]) == pytest.approx(np.min(phi_rk4), abs=5e-5)


def test_batch_lanes_equal_traced_runs_and_are_deterministic(scenario):
    offsets = np.array([-0.03, -0.01, 0.0, 0.004, 0.015, 0.026])
    first = scenario.batch(offsets)
    second = scenario.batch(offsets)
    serial = scenario.batch(offsets, parallel=False)
    for name in first:
        np.testing.assert_array_equal(first[name], second[name])
        np.testing.assert_array_equal(first[name], serial[name])
    for i, off in enumerate(offsets):
        run = scenario.run(off)
        for name, value in run.indicators.items():
            assert first[name][i] == pytest.approx(value, rel=1e-12, abs=1e-15, nan_ok=True)


def test_periodic_state_is_a_fixed_point(scenario):
    assert scenario.periodic_residual < 1e-9
    run = scenario.run(0.0)
    per = scenario.samples_per_step
    starts = run.trace[::per][:6]
    # Every step starts in the same state: no start-up transient for the indicators.
    assert np.max(np.abs(starts[:, dyn.TR_PHI] - starts[0, dyn.TR_PHI])) < 1e-10
    assert np.max(np.abs(starts[:, dyn.TR_Z] - starts[0, dyn.TR_Z])) < 1e-10


def test_toe_stub_and_tilt_falls_are_classified(scenario):
    stub = scenario.run(0.028)
    assert stub.fell and stub.fall_reason == 'toe_stub'
    assert stub.indicators['fall_time'] == pytest.approx(
        scenario.pattern.switch_time(scenario.change_footstep), abs=2 * scenario.dt)
    tilt = scenario.run(-0.05)
    assert tilt.fell and tilt.fall_reason == 'tilt'
    assert tilt.indicators['fall_time'] > scenario.pattern.touchdown_time(
        scenario.change_footstep)


def test_divergence_is_a_fall_not_a_nan(config):
    cfg = config.replace(falls={'max_vertical_offset': 0.05})
    trace, acc, _ = run_static(cfg, (0.0, 0.0, 0.0, 0.0), 400, 0.0015, ground=-0.5)
    assert acc[dyn.A_FELL, 0] == 1 and acc[dyn.A_REASON, 0] == dyn.FALL_DIVERGED
    assert np.all(np.isfinite(trace))
