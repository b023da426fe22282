"""The MuJoCo multibody check of the three-mass model.

Tolerances (measured at s = 0.35 m with the packaged config/multibody.yaml, then
given a margin): flat walking φ ∈ [-0.0131, 0.0114] rad vs the reduced model's
[-0.0111, 0.0112]; on z_real ∈ [-15, 15] mm the Pearson correlation with the
reduced model is 0.999 (φ_max) and 0.985 (φ_min), and the multibody branch slopes
are 1.18x (LC, φ_max) and 1.5x (EC, φ_min) the reduced model's. The tests ask for
r >= 0.95 and slope ratios in [0.8, 2.0]: the same trend, nearly proportional.
"""

import csv
import math
import os

import numpy as np
import pytest

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.params import ConfigError, load_config
from ground_height_corrector.model.scenario import Scenario

mujoco = pytest.importorskip('mujoco')

from ground_height_corrector.validation import compare  # noqa: E402
from ground_height_corrector.validation import run as mbrun  # noqa: E402
from ground_height_corrector.validation.controller import (  # noqa: E402
    joint_reference, leg_fk, leg_ik, planned_support)
from ground_height_corrector.validation.multibody import (  # noqa: E402
    CompiledBiped, load_multibody_config)

GRID = (-0.015, -0.01, -0.005, 0.0, 0.005, 0.01, 0.015)


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def scenario(config):
    return mbrun.MultibodyScenario(config)


@pytest.fixture(scope='module')
def grid_runs(scenario):
    """Run the multibody scenario on a coarse z_real grid (the slow part, once)."""
    return {z: scenario.run(z) for z in GRID}


@pytest.fixture(scope='module')
def reduced(config):
    return Scenario(config)


def test_multibody_masses_match_the_three_mass_model(config):
    mb = load_multibody_config(config)
    assert mb.trunk.mass == config.robot.body_mass
    assert math.isclose(mb.leg_mass, config.robot.foot_mass)
    assert math.isclose(mb.total_mass, config.total_mass)
    assert mb.trunk.pitch_inertia == config.robot.body_pitch_inertia
    assert mb.foot.length == config.robot.sole_length
    biped = CompiledBiped.build(mb, config, 1e-4, 8)
    assert math.isclose(float(np.sum(biped.model.body_mass)), config.total_mass)


@pytest.mark.parametrize('overrides', [
    {'thigh': {'mass': 3.0}},                  # leg no longer 5 kg
    {'trunk': {'mass': 49.0}},
    {'foot': {'length': 0.3}},                  # sole differs from robot.sole_length
    {'simulation': {'warmup_steps': 3}},        # odd warm-up swaps the feet
    {'foot': {'sole_mass': 2.0}},               # more than the foot
    {'servo': {'hip_kp': -1.0}},
    {'nonsense': {'x': 1.0}},
])
def test_inconsistent_multibody_parameters_are_refused(config, overrides):
    with pytest.raises(ConfigError):
        load_multibody_config(config, overrides=overrides)


def test_leg_ik_inverts_the_forward_kinematics():
    rng = np.random.default_rng(3)
    dx = rng.uniform(-0.2, 0.2, 200)
    dz = rng.uniform(-0.76, -0.70, 200)
    hip, knee = leg_ik(dx, dz, 0.4, 0.4)
    x, z = leg_fk(hip, knee, 0.4, 0.4)
    np.testing.assert_allclose(x, dx, atol=1e-12)
    np.testing.assert_allclose(z, dz, atol=1e-12)
    assert np.all(knee > 0.0)                      # the knee bends forwards


def test_joint_rates_are_the_derivative_of_the_joint_angles(config, scenario):
    _, bodies, ref = scenario._plan(None)
    h = scenario.h
    numeric = np.gradient(ref.q, h, axis=0)
    # Away from the phase switches (where the pattern's accelerations jump).
    np.testing.assert_allclose(ref.qd[5:-5], numeric[5:-5], atol=2e-3)
    again = joint_reference(bodies, scenario.mb, h)
    np.testing.assert_array_equal(again.q, ref.q)
    assert ref.reach < scenario.mb.simulation.max_reach


def test_planned_support_follows_the_zmp(config):
    from ground_height_corrector.model.pattern import Gait
    gait = Gait.from_config(config)
    t = np.array([0.1, gait.t_ss + 0.5 * gait.t_ds, gait.step_duration + 0.1])
    share = planned_support(t, gait)
    np.testing.assert_allclose(share, [[1, 0], [0.5, 0.5], [0, 1]], atol=1e-12)


def test_indicators_come_from_the_reduced_models_own_accumulator(config, reduced):
    """The reduced model's own samples through validation.run.accumulate give its indicators.

    The multibody run feeds its samples through this same function, so every raw
    indicator (extrema, contact events, t_sat, CoP margin, falls) has one definition.
    """
    for offset in (0.015, -0.02, 0.03):                # EC, LC and a toe stub
        result = reduced.run(offset)
        tr = result.trace
        n = tr.shape[0]
        arm = (reduced.arm[:n] * reduced.changed[:n]) > 0
        samples = np.zeros((n, mbrun.N_SAMPLE))
        samples[:, mbrun.S_T] = tr[:, dyn.TR_T]
        samples[:, mbrun.S_DT] = reduced.dt
        samples[:, mbrun.S_Z] = tr[:, dyn.TR_Z]
        samples[:, mbrun.S_ZD] = tr[:, dyn.TR_ZD]
        samples[:, mbrun.S_PHI] = tr[:, dyn.TR_PHI]
        samples[:, mbrun.S_PHID] = tr[:, dyn.TR_PHID]
        samples[:, mbrun.S_F0] = tr[:, dyn.TR_F0]
        samples[:, mbrun.S_F1] = tr[:, dyn.TR_F1]
        samples[:, mbrun.S_TSTAB] = tr[:, dyn.TR_T_STAB]
        samples[:, mbrun.S_SAT] = tr[:, dyn.TR_SAT]
        samples[:, mbrun.S_L0] = tr[:, dyn.TR_L0]
        samples[:, mbrun.S_PEN0] = tr[:, dyn.TR_GROUND0] - tr[:, dyn.TR_FOOT0_Z]
        samples[:, mbrun.S_PEN1] = tr[:, dyn.TR_GROUND1] - tr[:, dyn.TR_FOOT1_Z]
        samples[:, mbrun.S_ARM0] = arm[:, 0]
        samples[:, mbrun.S_ARM1] = arm[:, 1]
        raw, _ = mbrun.indicators_of(samples, reduced.prm)
        for name, value in result.indicators.items():
            if math.isnan(value):
                assert math.isnan(raw[name]), name
            else:
                assert raw[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


@pytest.mark.slow
def test_multibody_walks_ten_flat_steps_like_the_reduced_model(config):
    long = config.replace(simulation={'horizon': 8.0})      # 10 steps after the warm-up
    sc = mbrun.MultibodyScenario(long)
    result = sc.run(0.0)
    assert not result.fell, result.fall_reason
    assert result.trace[-1, dyn.TR_T] >= 8.0 - 2 * sc.h
    steps = sc.steps_per_footstep
    phi = result.trace[:, dyn.TR_PHI]
    per_step = np.array([[phi[k * steps:(k + 1) * steps].min(), phi[k * steps:(k + 1) * steps]
                          .max()] for k in range(10)])
    # Periodic from the first counted step (the warm-up took the start-up transient).
    assert np.ptp(per_step, axis=0).max() < 1e-3
    red = Scenario(long).run(0.0).indicators
    assert result.indicators['phi_max'] == pytest.approx(red['phi_max'], abs=0.003)
    assert result.indicators['phi_min'] == pytest.approx(red['phi_min'], abs=0.003)
    assert result.indicators['t_sat'] < 0.01
    assert sc.warmup * steps > 0 and result.warmup_phi[0] == pytest.approx(
        per_step[0, 0], abs=1e-3)


@pytest.mark.slow
def test_sign_convention_ec_lowers_phi_min_lc_raises_phi_max(grid_runs):
    flat = grid_runs[0.0].indicators
    ec = grid_runs[0.01].indicators
    lc = grid_runs[-0.01].indicators
    assert not (ec['fell'] or lc['fell'])
    assert ec['phi_min'] < flat['phi_min'] - 0.02         # EC tilts backwards
    assert ec['phi_max'] == pytest.approx(flat['phi_max'], abs=0.005)
    assert lc['phi_max'] > flat['phi_max'] + 0.015        # LC tilts forwards
    assert lc['phi_min'] == pytest.approx(flat['phi_min'], abs=0.005)


@pytest.mark.slow
def test_trend_agrees_with_the_reduced_model(grid_runs, reduced):
    z = np.array(GRID)
    mb = {k: np.array([grid_runs[v].indicators[k] for v in GRID])
          for k in ('phi_max', 'phi_min', 'fell')}
    red = reduced.batch(z)
    assert not mb['fell'].any() and not red['fell'].any()
    for name in ('phi_max', 'phi_min'):
        assert np.corrcoef(red[name], mb[name])[0, 1] >= 0.95, name
    ec = z >= 0.0
    lc = z <= 0.0
    ratio_ec = np.polyfit(z[ec], mb['phi_min'][ec], 1)[0] / np.polyfit(
        z[ec], red['phi_min'][ec], 1)[0]
    ratio_lc = np.polyfit(z[lc], mb['phi_max'][lc], 1)[0] / np.polyfit(
        z[lc], red['phi_max'][lc], 1)[0]
    assert 0.8 <= ratio_ec <= 2.0
    assert 0.8 <= ratio_lc <= 2.0


@pytest.mark.slow
def test_validate_command_writes_csv_png_and_agreement(tmp_path, capsys):
    from ground_height_corrector.validation import cli
    parser = cli._standalone_parser()
    args = parser.parse_args(['--out', str(tmp_path), '--z-min', '-0.005', '--z-max', '0.005',
                              '--z-step', '0.005', '--no-extend', '--workers', '1',
                              '--sigmas', '0.005'])
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert 'Pearson r' in out and 'z_exp,opt - mu' in out
    with open(tmp_path / 'validation.csv', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    assert [float(r['z_real']) for r in rows] == [-0.005, 0.0, 0.005]
    for key in ('reduced_phi_max', 'reduced_phi_min', 'reduced_fell', 'multibody_phi_max',
                'multibody_phi_min', 'multibody_fell'):
        assert key in rows[0]
    assert os.path.getsize(tmp_path / 'validation.png') > 10000
    assert (tmp_path / 'agreement.json').is_file()


def test_comparison_helpers():
    np.testing.assert_allclose(compare.grid(-0.01, 0.01, 0.005), [-0.01, -0.005, 0, 0.005, 0.01])
    loss = compare.balance_loss([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02],
                                [1, 1, 0, 0, 0, 1])
    assert loss == {'lc': (-0.02, -0.01), 'ec': (0.02, 0.01)}
    assert compare.balance_loss([-0.01, 0.0, 0.01], [0, 0, 0]) == {'lc': None, 'ec': None}


@pytest.mark.slow
def test_mujoco_plant_walks_step_by_step_like_the_three_mass_plant(config):
    """The step-wise plant API (demo's --plant mujoco) on flat and on stepped terrain."""
    from ground_height_corrector.sim.plant import WalkingPlant
    from ground_height_corrector.validation.plant import MujocoWalkingPlant
    heights = np.zeros(16)
    heights[6:] = 0.01                        # one 1 cm step up, planned exactly
    heights[11:] = 0.0                        # and down again
    mj = MujocoWalkingPlant(config, heights)
    red = WalkingPlant(config, heights)
    for k in range(heights.size - 3):
        plan = heights[k + 2] + (0.005 if k == 9 else 0.0)     # one 5 mm EC-side error
        a, b = mj.walk(plan), red.walk(plan)
        assert a.index == b.index == k and a.foothold == k + 1
        assert not a.fell and not b.fell
        assert a.phi_max == pytest.approx(b.phi_max, abs=0.006)
        assert a.phi_min == pytest.approx(b.phi_min, abs=0.015)
    assert mj.falls == 0 and mj.next_foothold == heights.size - 2
    assert not mj.walk(0.0).fell                 # the last foothold of the terrain
    with pytest.raises(IndexError):
        mj.walk(0.0)


def test_mujoco_plant_walks_a_recommended_swing_apex(config):
    """A raised apex lifts the multibody's swing foot and clears an unplanned step up.

    The terrain steps up 26 mm onto foothold 5, planned at 0: an early contact beyond the
    multibody's EC cliff (+21.6 mm), a toe stub at the nominal 3 cm apex. At 6 cm the foot
    passes over the plate edge (sign check: a lowered apex would stub as well).
    """
    from ground_height_corrector.validation.plant import MujocoWalkingPlant
    heights = np.zeros(10)
    heights[6:] = 0.026
    runs = {}
    for apex in (None, 0.06):
        mj = MujocoWalkingPlant(config, heights, keep_trace_every=1)
        runs[apex] = [mj.walk(0.0, apex if k == 4 else None) for k in range(5)]
        # The swing foot's highest sole point: the flat step 3, the step onto the edge.
        runs[apex, 'lift'] = [float(chunk[:, dyn.TR_FOOT0_Z:dyn.TR_FOOT0_Z + 2].max())
                              for chunk in mj.trace_chunks[-2:]]
    nominal, raised = runs[None], runs[0.06]
    assert nominal[:4] == raised[:4]                  # the steps before: bit for bit
    assert nominal[4].swing_height == config.walking.swing_height
    assert raised[4].swing_height == 0.06
    flat_lift = runs[None, 'lift'][0]
    assert runs[0.06, 'lift'][0] == flat_lift
    assert runs[0.06, 'lift'][1] - flat_lift == pytest.approx(0.03, abs=0.002)
    assert runs[None, 'lift'][1] < flat_lift + 0.002   # stopped at the edge, never higher
    assert nominal[4].fell and nominal[4].fall_reason == 'toe_stub'
    assert not raised[4].fell
    with pytest.raises(ValueError, match='swing height'):
        mj.walk(0.0, 0.0)
    with pytest.raises(ValueError, match='swing height'):
        mj.walk(0.0, 0.6)


@pytest.mark.slow
def test_mujoco_plant_reports_its_gait_and_the_state_it_was_put_in(config):
    """robot_state: the multibody's trunk pitch and base height in the model's coordinates."""
    from ground_height_corrector.model.params import GRAVITY
    from ground_height_corrector.validation.plant import MujocoWalkingPlant
    heights = np.full(12, 0.02)               # level ground 2 cm up: world heights matter
    mj = MujocoWalkingPlant(config, heights)
    periodic = Scenario(config).initial_state   # the model's own gait at phase 0
    for k in range(4):
        state = mj.robot_state()
        assert state.phase == 0.0 and state.stance_plan == pytest.approx(0.02)
        assert state.other_plan == pytest.approx(0.02) and state.other_height == 0.0
        # Walking its plan, the multibody is where the model's periodic gait is.
        assert state.z == pytest.approx(periodic[0], abs=5e-4)
        assert state.z_rate == pytest.approx(periodic[1], abs=0.01)
        assert state.phi == pytest.approx(periodic[2], abs=0.003)
        assert state.phi_rate == pytest.approx(periodic[3], abs=0.05)
        assert not mj.walk(0.02).fell
    # Put the robot on its pattern pitched by φ with rate φ̇ (Simulation.start: ż_FoR = 0,
    # the lower sole on its plate): the state reads back exactly that placement.
    big_k = mj.step + mj.warmup
    bodies, ref = mj._reference(big_k, np.nan_to_num(mj.planned_mb, nan=0.02))
    n0 = big_k * mj.per_step
    phi, phid = 0.04, -0.3
    mj.sim.start(bodies[0], ref.q[0], ref.qd[0], phi, phid, time_index=n0)
    s, c = math.sin(phi), math.cos(phi)
    squeeze = 0.5 * mj.mb.total_mass * GRAVITY / mj.mb.contact.sole_stiffness
    placed = min(mj.sim.ground[n0, i] - (-bodies[0, 1 + i, 0] * s + bodies[0, 1 + i, 1] * c)
                 for i in (0, 1)) - squeeze
    state = mj.robot_state()
    assert state.phi == phi and state.phi_rate == pytest.approx(phid, abs=1e-12)
    assert state.z == pytest.approx(placed + 0.02 * (1.0 / c - 1.0), abs=1e-9)
    assert state.z_rate == pytest.approx(0.0, abs=1e-9)
    # After a fall the next step restarts unmeasured: no state (the periodic answer).
    mj._restart = True
    assert mj.robot_state() is None


def test_the_node_never_imports_the_validation_package():
    """Importing the node pulls in neither mujoco (an optional extra) nor this package."""
    import subprocess
    import sys
    pytest.importorskip('rclpy')
    code = ('import sys, ground_height_corrector.node, ground_height_corrector.cli; '
            'bad = [m for m in sys.modules if m == "mujoco" or m.startswith('
            '"ground_height_corrector.validation")]; print(bad); sys.exit(1 if bad else 0)')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
