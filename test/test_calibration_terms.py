"""The reduced model's calibration terms: neutral by default, each in its physical direction."""

import json
import os

import numpy as np
import pytest

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.indicators import PAPER_COST
from ground_height_corrector.model.params import load_config, uncalibrated
from ground_height_corrector.model.scenario import Scenario

from support.model import static_table

GOLDEN = os.path.join(os.path.dirname(__file__), 'data', 'default_k_curve.json')


def _unhex(values):
    return np.array([float.fromhex(v) for v in values])


def test_default_k_curve_matches_the_kernel_before_calibration_terms():
    # The file holds K, φ_max, φ_min, t_sat and fell over 161 offsets for three step
    # lengths, written (as float.hex) by the kernel of the commit it names, before the
    # calibration terms existed, on a CPU with AVX-512; on that CPU every bit agreed with
    # the packaged (neutral) calibration. numba compiles for the host CPU, and LLVM
    # vectorises and contracts into FMAs differently from one CPU to another, with or
    # without AVX-512: the same kernel then differs from the file by a few units in the
    # last place (measured: at most 4.5e-15 relative on an AVX2 CPU, 5.6e-15 on a Zen 5
    # with AVX-512), while t_sat and fell agree exactly. Anything a calibration term would
    # leak into the default is many orders of magnitude larger than the tolerance.
    with open(GOLDEN, encoding='utf-8') as stream:
        golden = json.load(stream)
    z = _unhex(golden['z_real'])
    # The golden K is the paper's cost (the packaged default then); the shipped default now
    # prices falls higher, which changes K only where a run falls.
    config = load_config().replace(indicator=PAPER_COST)
    for s, curves in golden['curves'].items():
        k, raw = Scenario(config.replace(walking={'step_length': float(s)})).cost(z, False)
        got = {'K': k, 'phi_max': raw['phi_max'], 'phi_min': raw['phi_min'],
               't_sat': raw['t_sat'], 'fell': raw['fell']}
        for name, values in curves.items():
            expected = _unhex(values)
            if name in ('t_sat', 'fell'):
                assert np.array_equal(got[name], expected), (s, name)
            else:
                np.testing.assert_allclose(got[name], expected, rtol=1e-13, atol=1e-16,
                                           err_msg=f'{s} {name}')


def _evaluate(config, state, ground=(0.0, 0.0)):
    """evaluate() on a static pattern (feet fixed in the FoR, so they slide at v)."""
    table, _ = static_table(config, 1)
    z, zd, ph, phd = state
    return dyn.evaluate(z, zd, ph, phd, tuple(float(v) for v in table[0]), ground[0],
                        ground[1], tuple(dyn.parameter_vector(config)))


def test_slip_moment_of_a_foot_sliding_forward_pitches_backwards():
    base = load_config()
    arm = 0.1
    calibrated = base.replace(calibration={'slip_moment_arm': arm})
    state = (-0.004, 0.0, 0.0, 0.0)            # both feet 4 mm in the ground, sliding at v
    plain, slip = _evaluate(base, state), _evaluate(calibrated, state)
    f_sum = plain[2] + plain[3]
    assert f_sum > 0.0 and slip[2] == plain[2] and slip[3] == plain[3]
    # Δ(rhs of the φ row) = −c_s ΣF sat(u/v_ε), sat = 1 at u = v = 0.44 m/s >> 0.05 m/s.
    table, _ = static_table(base, 1)
    mass, inertia, a_sum = base.total_mass, table[0, 6], table[0, 0]
    det = mass * inertia - a_sum * a_sum
    assert slip[1] - plain[1] == pytest.approx(-mass * arm * f_sum / det, rel=1e-9)
    assert slip[1] < plain[1]                                       # backwards
    assert slip[0] - plain[0] == pytest.approx(-a_sum * arm * f_sum / det, rel=1e-6, abs=1e-9)
    # In flight there is no friction.
    up = (0.05, 0.0, 0.0, 0.0)
    assert _evaluate(calibrated, up)[1] == _evaluate(base, up)[1]


def test_slip_moment_follows_the_sliding_direction():
    base = load_config()
    backwards = base.replace(walking={'step_length': 0.0},
                             calibration={'slip_moment_arm': 0.1})
    # At v = 0 the static feet do not slide: no friction moment at all.
    state = (-0.004, 0.0, 0.0, 0.0)
    assert _evaluate(backwards, state)[1] == pytest.approx(
        _evaluate(base.replace(walking={'step_length': 0.0}), state)[1], abs=1e-12)


def test_torque_limit_scale_lowers_the_stabiliser_limit():
    base = load_config()
    state = (-0.004, 0.0, 0.1, 0.0)            # standing, pitched far forward: saturated
    full = _evaluate(base, state)
    scaled = _evaluate(base.replace(calibration={'torque_limit_scale': 0.6}), state)
    assert full[4] == pytest.approx(-base.torque_limit)
    assert scaled[4] == pytest.approx(-0.6 * base.torque_limit)     # opposes φ > 0
    force = base.replace(stabilizer={'limit_mode': 'force'},
                         calibration={'torque_limit_scale': 0.6})
    out = _evaluate(force, state)
    assert out[4] == pytest.approx(-0.6 * 0.5 * base.robot.sole_length * (out[2] + out[3]))


def test_load_limit_caps_the_stabiliser_at_the_soles_load_and_never_raises_it():
    base = load_config()
    half_sole = 0.5 * base.robot.sole_length
    capped = base.replace(calibration={'load_limit': 0.8})
    # Standing (ΣF = M g) and pitched far forward: saturated at the lower of the two caps.
    state = (-0.004, 0.0, 0.1, 0.0)
    out = _evaluate(capped, state)
    load = out[2] + out[3]
    assert load > 0.0 and out[5] == 1.0
    assert out[4] == pytest.approx(-min(base.torque_limit, 0.8 * half_sole * load))
    # A stance foot that unloads (lifted 16 mm out of its squeeze): the weight limit
    # stays, the load cap falls with the load, and it opposes φ > 0.
    light = _evaluate(capped, (0.012, 0.0, 0.1, 0.0))
    assert 0.0 < light[2] + light[3] < 0.5 * load
    assert light[4] == pytest.approx(-0.8 * half_sole * (light[2] + light[3]))
    assert _evaluate(base, (0.012, 0.0, 0.1, 0.0))[4] == pytest.approx(-base.torque_limit)
    # A cap above the weight limit changes nothing, bit for bit.
    loose = base.replace(calibration={'load_limit': 2.0})
    assert _evaluate(loose, state) == _evaluate(base, state)
    # In flight there is no moment either way.
    assert _evaluate(capped, (0.05, 0.0, 0.1, 0.0))[4] == 0.0


def test_load_limit_moves_the_late_contact_cliff_in():
    # λ = 0 (the packaged value) is off, not a zero cap: the golden K-curve test and the
    # unloading-foot case above check that.
    base = load_config()
    z = np.round(np.arange(-0.045, 0.035, 0.0005), 5)
    lc0, _, raw0 = _cliffs(base, z)
    previous, phi = lc0, raw0['phi_max']
    for share in (0.95, 0.85):          # less moment per newton: φ grows faster, falls sooner
        lc, _, raw = _cliffs(base.replace(calibration={'load_limit': share}), z)
        assert lc > previous, share
        walks = (raw['fell'] == 0) & (z < -0.01)
        assert np.all(raw['phi_max'][walks] > phi[walks]), share
        previous, phi = lc, raw['phi_max']


def _cliffs(config, z):
    raw = Scenario(config).batch(z)
    fell = raw['fell'] > 0
    return z[(z < 0) & fell].max(), z[(z > 0) & fell].min(), raw


def test_terms_move_the_cliffs_and_slopes_the_physical_way():
    base = load_config()
    z = np.round(np.arange(-0.045, 0.035, 0.0005), 5)
    lc0, ec0, raw0 = _cliffs(base, z)
    # Less stabiliser moment: balance lost at a smaller late contact.
    lc1, _, _ = _cliffs(base.replace(calibration={'torque_limit_scale': 0.7}), z)
    assert lc1 > lc0 + 0.005
    # Toe clearance c_t: the toe stubs c_t earlier (within one grid step).
    _, ec2, _ = _cliffs(base.replace(calibration={'toe_clearance': 0.003}), z)
    assert ec2 == pytest.approx(ec0 - 0.003, abs=0.0006)
    # Touchdown friction: more backward tilt under early contact.
    _, _, raw3 = _cliffs(base.replace(calibration={'slip_moment_arm': 0.08}), z)
    ec = (z > 0.002) & (z < 0.02)
    assert np.all(raw3['phi_min'][ec] < raw0['phi_min'][ec])


def test_roll_over_ends_late_contacts_earlier_and_changes_nothing_before():
    base = load_config()
    z = np.round(np.arange(-0.045, 0.035, 0.0005), 5)
    lc0, ec0, raw0 = _cliffs(base, z)
    assert not np.any(raw0['fall_reason'] == dyn.FALL_ROLL_OVER)
    previous = lc0
    for impulse in (150.0, 100.0, 60.0):      # a smaller threshold rolls the foot sooner
        config = base.replace(calibration={'roll_over_impulse': impulse})
        lc, ec, raw = _cliffs(config, z)
        assert lc > previous, impulse
        previous = lc
        rolled = raw['fall_reason'] == dyn.FALL_ROLL_OVER
        assert rolled.any() and np.all(z[rolled] < 0.0)
        # Until a run rolls over, it is the same run: identical indicators where both stand.
        stand = raw['fell'] == 0
        for name in ('phi_max', 'phi_min', 't_sat'):
            assert np.array_equal(raw[name][stand], raw0[name][stand]), (impulse, name)
    # Early contacts saturate less and for shorter; a threshold this high leaves them alone.
    assert ec == ec0


def _logged_run(config, offset):
    sc = Scenario(config)
    state, acc = sc.initial_state.copy(), dyn.new_accumulators(1)
    trace = np.empty((sc.n_steps, dyn.N_TRACE))
    rows = dyn.simulate_trace(sc.pattern.table, sc.ground, sc.changed, sc.arm, 0, sc.n_steps,
                              sc.dt, sc.prm, state, acc, offset, trace)
    return trace[:rows], acc[:, 0], sc.dt


def test_roll_over_impulse_is_the_integral_of_the_unmet_stabiliser_moment():
    config = load_config()
    trace, acc, dt = _logged_run(config, -0.02)
    assert acc[dyn.A_FELL] == 0.0
    # Independently of the kernel: the PD demand from the logged state, minus what the
    # saturated stabiliser gave, while it was saturated.
    demand = -config.stabilizer.kp * trace[:, dyn.TR_PHI] \
        - config.stabilizer.kd * trace[:, dyn.TR_PHID]
    unmet = np.where(trace[:, dyn.TR_SAT] > 0.0,
                     np.abs(demand) - np.abs(trace[:, dyn.TR_T_STAB]), 0.0)
    assert np.all(unmet >= 0.0) and unmet.max() > 0.0
    impulse = np.cumsum(unmet * dt)
    assert acc[dyn.A_UNMET] == pytest.approx(impulse[-1], rel=1e-12)
    # With the threshold at half of it, the run ends as a roll-over on the sample after
    # the one whose impulse passed it.
    threshold = 0.5 * impulse[-1]
    trace2, acc2, _ = _logged_run(
        config.replace(calibration={'roll_over_impulse': threshold}), -0.02)
    assert acc2[dyn.A_FELL] == 1.0 and acc2[dyn.A_REASON] == dyn.FALL_ROLL_OVER
    passed = int(np.argmax(impulse > threshold))
    assert trace2.shape[0] == passed + 2
    assert np.array_equal(trace2[:passed + 1], trace[:passed + 1])


def test_multibody_is_built_from_the_robot_without_calibration_terms():
    pytest.importorskip('mujoco')
    from ground_height_corrector.validation.plant import MujocoWalkingPlant
    from ground_height_corrector.validation.run import MultibodyScenario
    base = load_config()
    calibrated = base.replace(calibration={'torque_limit_scale': 0.6, 'slip_moment_arm': 0.1,
                                           'toe_clearance': 0.004})
    assert uncalibrated(calibrated) == base
    a, b = MultibodyScenario(base), MultibodyScenario(calibrated)
    assert a.config == b.config == base and a.mb == b.mb
    assert np.array_equal(a.prm, b.prm)
    heights = np.zeros(12)
    assert MujocoWalkingPlant(calibrated, heights).config == base
