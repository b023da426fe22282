"""Swing heights chosen with the ground height: physics, the z̃ < 0 reuse, off = as before."""

import dataclasses
import json

import numpy as np
import pytest

from ground_height_corrector.cli import main
from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.params import GRAVITY, ConfigError, load_config
from ground_height_corrector.model.pattern import _at_times, pattern_table
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.model.swing import SwingSurface, SwingTables, swing_table
from ground_height_corrector.solver import Solver

HEIGHTS = (0.03, 0.04, 0.05, 0.06)
Z = np.linspace(-0.06, 0.06, 241)       # 0.5 mm apart


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def builder(config):
    return SwingSurface(Scenario(config), HEIGHTS)


def _ec_cliff(fell, reason, z):
    falls = (z > 0) & fell
    first = int(np.argmax(falls))
    return z[first], dyn.FALL_REASONS[int(reason[first])]


def test_a_higher_swing_moves_the_toe_stub_cliff_to_larger_errors(builder):
    # Every z̃ simulated for every h (no reuse): the EC cliff is a toe stub for
    # h <= 5 cm and moves up by about the change of h (the toe passes the plate edge
    # at the apex h); the LC cliff does not move (the foot meets no ground in the swing).
    cliffs, lc = [], []
    for row in range(builder.heights.size):
        k, fell, raw = builder.full_row(row, Z)
        cliffs.append(_ec_cliff(fell, raw['fall_reason'], Z))
        lc.append(Z[(Z < 0) & fell].max())
    (c3, r3), (c4, r4), (c5, r5), _ = cliffs
    assert r3 == r4 == r5 == 'toe_stub'
    assert 0.020 < c3 < 0.030 and c4 == pytest.approx(c3 + 0.01, abs=0.0015)
    assert c5 == pytest.approx(c3 + 0.02, abs=0.0015)
    assert all(b > a for (a, _), (b, _) in zip(cliffs, cliffs[1:]))
    assert len(set(lc)) == 1


def _naive_swing_table(scenario, height):
    """Return the array version: the swing rows sampled again with the apex replaced."""
    pattern = scenario.pattern
    gait = dataclasses.replace(pattern.gait, swing_height=float(height))
    start = (scenario.change_footstep - 1) * gait.step_duration
    half_dt = 0.5 * scenario.dt
    first = int(np.floor(start / half_dt))
    last = min(int(np.ceil((start + gait.t_ss) / half_dt)), pattern.table.shape[0] - 1)
    table = pattern.table.copy()
    rows = np.arange(first, last + 1)
    bodies, _ = _at_times(gait, rows * half_dt, pattern.planned, GRAVITY)
    r = scenario.config.robot
    table[rows] = pattern_table(bodies, np.array([r.body_mass, r.foot_mass, r.foot_mass]),
                                r.body_pitch_inertia)
    return table


@pytest.mark.parametrize('height', [0.02, 0.03, 0.045, 0.06])
def test_swing_tables_match_the_array_version(builder, height):
    sc = builder.scenario
    tables = SwingTables(sc)
    got, want = tables.table(height), _naive_swing_table(sc, height)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    outside = np.r_[0:tables.first, tables.last + 1:got.shape[0]]
    assert np.array_equal(got[outside], sc.pattern.table[outside])
    # The candidate tables of one SwingTables do not leak into each other.
    np.testing.assert_array_equal(tables.table(0.05), SwingTables(sc).table(0.05))


def test_only_the_swing_onto_the_changed_foothold_is_raised(config, builder):
    sc = builder.scenario
    table = swing_table(sc, 0.05)
    differs = np.nonzero(np.any(table != sc.pattern.table, axis=1))[0]
    t = differs * 0.5 * sc.dt
    start = (config.simulation.change_footstep - 1) * config.walking.step_duration
    assert differs.size > 0
    assert t.min() >= start and t.max() <= start + sc.gait.t_ss + sc.dt
    foot = config.simulation.change_footstep % 2
    from ground_height_corrector.model import pattern as pt
    col = pt.F0Z if foot == 0 else pt.F1Z
    mid = np.argmin(np.abs(t - (start + 0.5 * sc.gait.t_ss)))
    assert table[differs[mid], col] == pytest.approx(0.05, abs=1e-6)
    assert sc.pattern.table[differs[mid], col] == pytest.approx(0.03, abs=1e-6)


def test_late_contacts_reuse_the_nominal_curve_within_the_inertial_effect(builder):
    # z̃ < 0 is not simulated for h ≠ h₀ (model/swing.py): simulated anyway, K differs
    # by less than 0.01 (2 mrad of max|φ|; 0.008 next to the LC cliff, 0.002 typical) and no
    # fall appears or vanishes.
    surface, _ = builder.surface(Z)
    negative = Z < 0
    for row in range(builder.heights.size):
        if row == surface.nominal:
            continue
        k, fell, _ = builder.full_row(row, Z)
        assert np.array_equal(fell[negative], surface.fell[row, negative])
        standing = negative & ~fell
        assert np.max(np.abs(k[standing] - surface.k[row, standing])) < 0.01
        assert np.array_equal(k[~negative], surface.k[row, ~negative])


def test_the_nominal_row_is_the_single_height_curve_bit_for_bit(config, builder):
    k, fell, _ = Scenario(config).cost_and_falls(Z)
    surface, _ = SwingSurface(Scenario(config), HEIGHTS).surface(Z)
    assert np.array_equal(surface.k[surface.nominal], k)
    assert np.array_equal(surface.fell[surface.nominal], fell)


def test_off_is_the_solver_of_before_bit_for_bit(config):
    off, on = Solver(config), Solver(config.replace(solver={'swing_heights': HEIGHTS}))
    assert config.solver.swing_heights == ()
    for sigma in (0.005, 0.01, 0.02):
        a, b = off.solve(0.1, sigma), on.solve(0.1, sigma)
        assert np.array_equal(a.curve.k, b.curve.k) and np.array_equal(a.curve.z, b.curve.z)
        assert a.optimum.cost == b.optimum.cost
        assert np.isnan(a.swing_height) and 'swing_height' not in a.as_dict()
    assert on.solve_cached(0.1, 0.02).swing_height == b.swing_height


@pytest.mark.parametrize('sigma', [0.001, 0.003, 0.005])
def test_nominal_swing_kept_for_small_sigma(config, sigma):
    solver = Solver(config.replace(solver={'swing_heights': HEIGHTS}))
    for mu in (0.0, 0.05):
        assert solver.solve(mu, sigma).swing_height == config.walking.swing_height


def test_large_sigma_raises_the_swing_and_lowers_the_predicted_falls(config):
    solver = Solver(config.replace(solver={'swing_heights': HEIGHTS}))
    s = solver.solve(0.0, 0.025)
    assert s.swing_height > 0.03
    assert s.fall_probability < s.optimum.fall_probability      # same ẑ, nominal h
    assert s.offset == s.optimum.offset                         # plan mode keeps ẑ
    free = Solver(config.replace(solver={'swing_heights': HEIGHTS, 'swing_cost': 0.0}))
    costly = Solver(config.replace(solver={'swing_heights': HEIGHTS, 'swing_cost': 100.0}))
    assert free.solve(0.0, 0.025).swing_height >= s.swing_height
    assert costly.solve(0.0, 0.025).swing_height == 0.03


@pytest.mark.parametrize('value, match', [([0.03, 0.6], 'must be <= 0.5'),
                                          ([0.0], 'must be > 0'),
                                          ([0.03] * 17, 'at most 16'),
                                          (['x'], 'expected a number')])
def test_swing_heights_are_validated(value, match):
    with pytest.raises(ConfigError, match=match):
        load_config(overrides={'solver': {'swing_heights': value}})
    with pytest.raises(ConfigError):
        load_config(overrides={'solver': {'swing_cost': -1.0}})


def test_optimize_prints_the_swing_height_and_fall_probability(capsys):
    assert main(['optimize', '--height', '0.1', '--sigma', '0.02', '--step-length', '0.35',
                 '--swing-heights', '0.03,0.04,0.05,0.06']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['swing_height'] in HEIGHTS and 0.0 <= out['fall_probability'] <= 1.0
    assert out['fall_probability'] <= out['fall_probability_at_mu']
    assert out['swing_heights'] == list(HEIGHTS)
    assert main(['optimize', '--height', '0.1', '--sigma', '0.02', '--step-length', '0.35'
                 ]) == 0
    assert 'swing_height' not in json.loads(capsys.readouterr().out)
    assert main(['optimize', '--height', '0.1', '--sigma', '0.02', '--step-length', '0.35',
                 '--swing-heights', '0.03,0.9']) == 2


def test_analyze_sweeps_the_swing_height(tmp_path, capsys):
    assert main(['analyze', '--out', str(tmp_path), '--step-lengths', '0.35',
                 '--swing-heights', '0.03,0.05', '--z-min', '-0.05', '--z-max', '0.05',
                 '--z-step', '0.001']) == 0
    text = capsys.readouterr().out
    assert 'toe_stub' in text and (tmp_path / 'swing_sweep.csv').exists()
    lines = (tmp_path / 'swing_sweep.csv').read_text().splitlines()
    assert lines[0].startswith('step_length,swing_height,z_real') and len(lines) == 1 + 2 * 101


def test_new_gaits_give_the_single_height_curve_bit_for_bit(config):
    # The swing solver must not learn gaits the single-height one does not (its warm-up
    # included): the Newton warm starts, hence the periodic states, stay the same.
    off = Solver(config, num_threads=2)
    on = Solver(config.replace(solver={'swing_heights': HEIGHTS}), num_threads=2)
    off.warm_up()
    on.warm_up()
    for step_length in (0.31, 0.335, 0.36):
        walking = {**config.walking.__dict__, 'step_length': step_length}
        a, b = off.solve(0.0, 0.01, walking), on.solve(0.0, 0.01, walking)
        assert a.source == b.source == 'simulated'
        assert np.array_equal(a.curve.k, b.curve.k)
