"""K table: build, file checks, model fingerprint, interpolation; warm-started Newton."""

import os

import numpy as np
import pytest

from ground_height_corrector import table as ktable
from ground_height_corrector.cli import main as cli_main
from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.solver import Solver

AXES = {'step_length': np.array([0.33, 0.35, 0.37]), 'step_duration': np.array([0.8]),
        'swing_height': np.array([0.028, 0.032])}


def gait(s, T=0.8, h=0.03, dsr=0.2):
    return dict(zip(WALKING_FIELDS, (s, T, h, dsr)))


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def small(config):
    """Six gaits, σ 10 mm only (z̃ on ±60 mm at 0.75 mm), built in this process."""
    return ktable.build(config, AXES, (0.01, 0.01), processes=1)


@pytest.fixture()
def saved(small, tmp_path):
    path = str(tmp_path / 'k.npz')
    small.save(path)
    return path


def test_nodes_are_the_exact_cold_solves_bit_for_bit(config, small):
    assert small.z.size == 161 and small.z[80] == 0.0
    for i, s in enumerate(AXES['step_length']):
        for m, h in enumerate(AXES['swing_height']):
            scenario = Scenario(config.with_walking(gait(s, h=h)))
            k, fell, _ = scenario.cost_and_falls(small.z)
            assert np.array_equal(small.curve(gait(s, h=h)), k)
            assert np.array_equal(small.k[i, 0, m], k)
            assert np.array_equal(small.falls[i, 0, m], fell.astype(float))
            assert np.array_equal(small.fall_fraction(gait(s, h=h)), fell.astype(float))
            assert np.array_equal(small.periodic[i, 0, m], scenario.initial_state)


def test_interpolation_is_multilinear_between_nodes(small):
    mid = small.curve(gait(0.34, h=0.03))
    corners = small.k[0:2, 0, 0:2]
    # K reaches the fall penalty (30): round-off of a four-term mean, relative.
    np.testing.assert_allclose(mid, corners.mean(axis=(0, 1)), rtol=1e-14, atol=1e-15)
    fraction = small.fall_fraction(gait(0.34, h=0.03))
    np.testing.assert_allclose(fraction, small.falls[0:2, 0, 0:2].mean(axis=(0, 1)),
                               rtol=1e-14, atol=1e-15)
    assert np.all((fraction >= 0.0) & (fraction <= 1.0))
    assert np.any((fraction > 0.0) & (fraction < 1.0))     # a cliff between the nodes


def synthetic_table(k_nodes, falls_nodes, penalty=30.0):
    """Two gait nodes in s (0.3, 0.4 m), one in T and h, on a 5-point z̃ grid."""
    k = np.array(k_nodes, dtype=float).reshape(2, 1, 1, 5)
    falls = np.array(falls_nodes, dtype=float).reshape(2, 1, 1, 5)
    return ktable.KTable((np.array([0.3, 0.4]), np.array([0.8]), np.array([0.03])),
                         np.linspace(-0.002, 0.002, 5), k, falls, np.zeros((2, 1, 1, 4)),
                         0.2, (0.001, 0.001), 'x', {'indicator': {'fall_penalty': penalty}})


def test_answer_curve_reads_the_falls_as_the_objective_needs():
    """Falls where ≥ half the corners fall; risk-aware K is the mean of the walking corners."""
    table = synthetic_table([[30, 0.2, 0.1, 0.2, 30], [30, 30, 0.3, 0.4, 0.5]],
                            [[1, 0, 0, 0, 1], [1, 1, 0, 0, 0]])
    quarter = gait(0.325)                   # weight 3/4 on the first node, 1/4 on the second
    np.testing.assert_allclose(table.fall_fraction(quarter), [1, 0.25, 0, 0, 0.75])
    k, fell = table.answer_curve(quarter, 'fall_probability')
    assert fell.tolist() == [True, False, False, False, True]
    # z̃ index 1: only the first node walks there, so K is its value, not 0.75·0.2 + 0.25·30.
    np.testing.assert_allclose(k[1:4], [0.2, 0.15, 0.25], rtol=1e-12)
    k_plain, fell_plain = table.answer_curve(quarter, 'expected_cost')
    assert fell_plain.tolist() == fell.tolist()
    np.testing.assert_allclose(k_plain, table.curve(quarter), rtol=0, atol=0)
    np.testing.assert_allclose(k_plain[1], 0.75 * 0.2 + 0.25 * 30, rtol=1e-12)


def test_table_answer_is_within_the_error_bound_on_a_small_grid(config, small):
    """Between nodes 20 mm apart in s and 4 mm in h, z_exp stays within 0.2 mm."""
    table_solver = Solver(config, table=small)
    exact = Solver(config, warm_start=False)
    for walking in (gait(0.345, h=0.031), gait(0.362, h=0.0285)):
        answer = table_solver.solve_table(0.1, 0.01, walking)
        assert answer.source == 'table' and answer.simulated == 0
        reference = exact.solve(0.1, 0.01, walking, use_cache=False)
        assert abs(answer.z_exp - reference.z_exp) <= 2e-4
        # K on the table's fine grid, searched at the exact solve's own spacing for σ.
        spacing = table_solver.spacing(table_solver.half_width(0.01))
        assert np.diff(answer.optimum.deltas).max() == pytest.approx(spacing, rel=0.05)
        assert np.diff(answer.curve.z).max() == pytest.approx(small.spacing, rel=1e-9)


def test_a_gait_outside_the_table_is_the_exact_solve_bit_for_bit(config, small):
    with_table, without = Solver(config, table=small), Solver(config)
    for walking in (gait(0.40), gait(0.35, T=0.85)):
        a = with_table.solve(0.1, 0.01, walking)
        b = without.solve(0.1, 0.01, walking)
        assert a.source == b.source == 'simulated'
        assert np.array_equal(a.curve.k, b.curve.k) and a.z_exp == b.z_exp


def test_table_answers_only_inside_its_gaits_and_sigmas(config, small):
    solver = Solver(config, table=small)
    assert solver.solve_table(0.0, 0.01, gait(0.35)) is not None
    assert solver.solve_table(0.0, 0.01, gait(0.40)) is None           # s outside
    assert solver.solve_table(0.0, 0.01, gait(0.35, T=0.85)) is None   # T outside
    assert solver.solve_table(0.0, 0.01, gait(0.35, dsr=0.25)) is None
    assert solver.solve_table(0.0, 0.02, gait(0.35)) is None           # σ not served
    assert Solver(config).solve_table(0.0, 0.01, gait(0.35)) is None   # no table


def test_saved_table_loads_back_equal(config, small, saved):
    loaded = ktable.load(saved, config)
    assert loaded.fingerprint == small.fingerprint == ktable.fingerprint(config)
    assert np.array_equal(loaded.k, small.k) and np.array_equal(loaded.z, small.z)
    for a, b in zip(loaded.axes, small.axes):
        assert np.array_equal(a, b)


def test_table_for_another_model_is_refused_naming_the_difference(config, saved):
    other = config.replace(contact={'stiffness': 90000.0})
    with pytest.raises(ktable.TableError, match='contact.stiffness'):
        ktable.load(saved, other)
    # The calibration terms change K, so they are part of the model too.
    calibrated = config.replace(calibration={'torque_limit_scale': 0.9})
    with pytest.raises(ktable.TableError, match='calibration.torque_limit_scale'):
        ktable.load(saved, calibrated)

    cost = config.replace(indicator={'fall_penalty': 2.0})
    with pytest.raises(ktable.TableError, match='indicator.fall_penalty'):
        ktable.load(saved, cost)
    objective = config.replace(indicator={'objective': 'expected_cost'})
    with pytest.raises(ktable.TableError, match='indicator.objective'):
        ktable.load(saved, objective)
    ratio = config.replace(walking={'double_support_ratio': 0.25})
    with pytest.raises(ktable.TableError, match='double_support_ratio'):
        ktable.load(saved, ratio)
    # What K does not depend on does not matter.
    ktable.load(saved, config.replace(solver={'grid_points': 81}, node={'cache_size': 4}))


@pytest.mark.parametrize('damage', ['missing', 'empty', 'truncated', 'garbage', 'not_a_table',
                                    'version', 'shape', 'nan', 'falls', 'old_format'])
def test_bad_table_files_are_clear_errors(config, saved, tmp_path, damage):
    path = str(tmp_path / 'bad.npz')
    data = open(saved, 'rb').read()
    if damage == 'empty':
        open(path, 'wb').close()
    elif damage == 'truncated':
        open(path, 'wb').write(data[:len(data) // 2])
    elif damage == 'garbage':
        open(path, 'wb').write(os.urandom(2000))
    elif damage == 'not_a_table':
        np.savez(path, meta=np.array('{"format": "something else"}'), z=np.zeros(3),
                 k=np.zeros(3), periodic=np.zeros(3), step_length=np.zeros(1),
                 step_duration=np.zeros(1), swing_height=np.zeros(1))
    elif damage in ('version', 'shape', 'nan', 'falls', 'old_format'):
        with np.load(saved) as stored:
            arrays = {name: stored[name] for name in stored.files}
        if damage == 'version':
            arrays['meta'] = np.array(str(arrays['meta']).replace(
                f'"version": {ktable.VERSION}', '"version": 99'))
        elif damage == 'old_format':        # a table of the first format: no fall indicator
            del arrays['falls']
        elif damage == 'falls':
            arrays['falls'] = arrays['falls'].astype(float) * 0.5
        elif damage == 'shape':
            arrays['k'] = arrays['k'][:, :, :1]
        else:
            arrays['k'] = arrays['k'].copy()
            arrays['k'][0, 0, 0, 5] = np.nan
        np.savez(path, **arrays)
    with pytest.raises(ktable.TableError) as info:
        ktable.load(path, config)
    assert 'K table' in str(info.value) or 'not a K table' in str(info.value)


def test_a_switched_off_late_term_leaves_the_fingerprints_alone(config):
    rolled = config.replace(calibration={'roll_over_impulse': 100.0})
    assert ktable.fingerprint(rolled) != ktable.fingerprint(config)
    assert 'roll_over_impulse' not in ktable.model_parameters(config)['calibration']
    assert ktable.model_parameters(rolled)['calibration']['roll_over_impulse'] == 100.0


def test_configured_table_required_or_warned(config, saved, tmp_path):
    assert ktable.use_configured(config) is None            # table_file empty: off
    ok = config.replace(solver={'table_file': saved})
    assert ktable.use_configured(ok).gaits == 6
    missing = str(tmp_path / 'none.npz')
    with pytest.raises(ktable.TableError, match='no such file'):
        ktable.use_configured(config.replace(solver={'table_file': missing}))
    warnings = []
    lax = config.replace(solver={'table_file': missing, 'table_required': False})
    assert ktable.use_configured(lax, warnings.append) is None
    assert len(warnings) == 1 and 'running without a table' in warnings[0]


def test_cli_build_and_optimize_with_the_table(tmp_path, capsys):
    out = str(tmp_path / 'cli.npz')
    assert cli_main(['table', 'build', '--out', out, '--step-lengths', '0.34:0.36:2',
                     '--step-durations', '0.8', '--swing-heights', '0.03',
                     '--sigmas', '0.01', '--processes', '2']) == 0
    assert '"gaits": 2' in capsys.readouterr().out
    assert cli_main(['optimize', '--height', '0.1', '--sigma', '0.01', '--step-length', '0.345',
                     '--table', out]) == 0
    assert '"source": "table"' in capsys.readouterr().out
    assert cli_main(['table', 'build', '--out', out, '--step-lengths', '0.4:0.3:2']) == 2
    assert 'increasing' in capsys.readouterr().err


# -- warm-started periodic state ---------------------------------------------------------

def test_warm_started_newton_meets_the_tolerance_and_matches_the_cold_start(config):
    z = np.linspace(-0.06, 0.06, 161)
    near = Scenario(config)
    for walking in (gait(0.352), gait(0.36, T=0.82, h=0.031), gait(0.30, T=0.75)):
        cfg = config.with_walking(walking)
        cold = Scenario(cfg)
        warm = Scenario(cfg, warm_start=near.initial_state)
        assert warm.periodic_residual < cfg.simulation.periodic_tolerance
        assert warm.periodic_iterations <= cold.periodic_iterations
        np.testing.assert_allclose(warm.cost(z)[0], cold.cost(z)[0], rtol=0, atol=1e-9)


def test_a_useless_warm_start_falls_back_to_the_cold_start(config):
    cold = Scenario(config)
    bad = Scenario(config, warm_start=np.array([1.0, 50.0, 0.5, 50.0]))   # falls at once
    assert np.array_equal(bad.initial_state, cold.initial_state)


def test_solver_warm_starts_from_known_gaits_within_1e9_of_cold(config):
    warm, cold = Solver(config), Solver(config, warm_start=False)
    first = True
    for s in (0.35, 0.351, 0.353, 0.349, 0.352, 0.354, 0.348, 0.3505, 0.3525, 0.347):
        a = warm.solve(0.0, 0.01, gait(s))
        b = cold.solve(0.0, 0.01, gait(s))
        if first:       # nothing to start from: bit for bit the cold solve
            assert np.array_equal(a.curve.k, b.curve.k) and a.z_exp == b.z_exp
            first = False
        np.testing.assert_allclose(a.curve.k, b.curve.k, rtol=0, atol=1e-9)
    iterations = warm.scenario(gait(0.3515)).periodic_iterations
    assert iterations < cold.scenario(gait(0.3515)).periodic_iterations


def test_solver_without_warm_start_is_the_plain_scenario_bit_for_bit(config):
    solver = Solver(config, warm_start=False)
    for s in (0.31, 0.312):
        curve = solver.solve(0.0, 0.01, gait(s)).curve
        k, _ = Scenario(config.replace(walking=gait(s))).cost(curve.z)
        assert np.array_equal(curve.k, k)
