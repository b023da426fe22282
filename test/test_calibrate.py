"""``calibrate``: reference input checks, the fit, its outputs and their load paths."""

import csv
import json
import os
import time

import numpy as np
import pytest

from ground_height_corrector import calibrate as cal
from ground_height_corrector.cli import main
from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario

TRUE_VALUES = {'torque_limit_scale': 0.7, 'slip_moment_arm': 0.08, 'toe_clearance': 0.003}
Z = np.round(np.arange(-0.04, 0.0301, 0.001), 5)


def _model_rows(values, z=Z, step_lengths=(0.35,)):
    """Make reference rows with the reduced model itself, at known calibration values."""
    config = load_config().replace(calibration=values)
    rows = []
    for s in step_lengths:
        raw = Scenario(config.replace(walking={'step_length': s})).batch(z)
        for i, zi in enumerate(z):
            rows.append({'step_length': s, 'z_real': zi, 'phi_max': raw['phi_max'][i],
                         'phi_min': raw['phi_min'][i], 'fell': int(raw['fell'][i])})
    return rows


def _write(path, rows, columns=cal.REQUIRED_COLUMNS):
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=columns, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(rows)
    return str(path)


@pytest.fixture(scope='module')
def synthetic_rows():
    return _model_rows(TRUE_VALUES)


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert 'Traceback' not in err
    return code, out, err


def test_missing_columns_are_named(tmp_path, capsys, synthetic_rows):
    path = _write(tmp_path / 'ref.csv', synthetic_rows, ('step_length', 'z_real', 'phi_max'))
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(tmp_path / 'o'))
    assert code == 2 and 'phi_min' in err and 'fell' in err
    assert not (tmp_path / 'o').exists()


def test_single_z_real_and_missing_file_are_errors(tmp_path, capsys, synthetic_rows):
    path = _write(tmp_path / 'one.csv', synthetic_rows[:1])
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(tmp_path / 'o'))
    assert code == 2 and '1 z_real value' in err
    code, _, err = _run(capsys, 'calibrate', '--reference', str(tmp_path / 'none.csv'),
                        '--out', str(tmp_path / 'o'))
    assert code == 2 and 'cannot read reference' in err


def test_unknown_terms_are_named(tmp_path, capsys, synthetic_rows):
    path = _write(tmp_path / 'ref.csv', synthetic_rows)
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--terms', 'kappa',
                        '--out', str(tmp_path / 'o'))
    assert code == 2 and '--terms kappa' in err and 'roll_over_impulse' in err
    assert not (tmp_path / 'o').exists()


def test_a_subset_of_terms_leaves_the_others_at_the_config_values(tmp_path, synthetic_rows):
    ref = cal.read_reference_csv(_write(tmp_path / 'ref.csv', synthetic_rows))
    base = load_config().replace(calibration={'slip_speed': 0.07, 'roll_over_impulse': 0.0})
    result = cal.fit(cal.Model(base, ref), 120, terms=('torque_limit_scale', 'toe_clearance'))
    assert result.terms == ('torque_limit_scale', 'toe_clearance')
    assert result.values['slip_moment_arm'] == 0.0 and result.values['slip_speed'] == 0.07
    assert result.values['roll_over_impulse'] == 0.0
    assert result.values['torque_limit_scale'] != 1.0


def test_the_load_cap_is_fitted_only_when_asked_for(tmp_path, synthetic_rows):
    assert 'load_limit' in cal.FITTABLE and 'load_limit' in cal.OPT_IN
    assert 'load_limit' not in cal.FITTED
    ref = cal.read_reference_csv(_write(tmp_path / 'ref.csv', synthetic_rows))
    model = cal.Model(load_config(), ref)
    result = cal.fit(model, 60, terms=('load_limit', 'torque_limit_scale'))
    assert result.terms == ('torque_limit_scale', 'load_limit')
    lo, hi = cal.BOUNDS['load_limit']
    assert lo <= result.values['load_limit'] <= hi
    assert result.values['slip_moment_arm'] == 0.0
    assert cal.fit(model, 30, terms=('torque_limit_scale',)).values['load_limit'] == 0.0


def test_bad_values_are_named_with_their_line(tmp_path, capsys, synthetic_rows):
    rows = [dict(r) for r in synthetic_rows]
    rows[4]['fell'] = 'maybe'
    path = _write(tmp_path / 'bad.csv', rows)
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(tmp_path / 'o'))
    assert code == 2 and 'line 6' in err and 'fell' in err


def test_nan_rows_are_dropped_with_a_warning(tmp_path, synthetic_rows):
    rows = [dict(r) for r in synthetic_rows]
    rows[35]['phi_max'] = 'nan'
    rows[36]['phi_min'] = ''
    ref = cal.read_reference_csv(_write(tmp_path / 'nan.csv', rows))
    branch = ref.branches[0.35]
    assert branch.z.size == len(rows) - 2
    assert any('2 row(s)' in w and '37, 38' in w for w in ref.warnings)


def test_no_falls_is_a_warning_and_only_bounds_the_cliffs(tmp_path, synthetic_rows):
    rows = [r for r in synthetic_rows if -0.01 <= r['z_real'] <= 0.01]
    ref = cal.read_reference_csv(_write(tmp_path / 'nofall.csv', rows))
    assert sum('does not fall' in w for w in ref.warnings) == 2
    # A model falling inside the reference's stable range is penalised, one beyond it not.
    model = cal.Model(load_config(), ref)
    res = cal.residuals(ref, model.curves(dict(TRUE_VALUES)))
    assert all(err == 0.0 for err in res['cliff'].values())
    res = cal.residuals(ref, model.curves(dict(TRUE_VALUES, toe_clearance=0.02)))
    assert res['cliff'][(0.35, 'ec')] < -0.003


def test_cliffs_are_midway_between_the_last_stable_and_first_fallen_point():
    z = np.array([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02])
    fell = np.array([1, 1, 0, 0, 0, 1], dtype=bool)
    assert cal.cliffs(z, fell) == {'lc': pytest.approx(-0.015), 'ec': pytest.approx(0.015)}
    assert cal.cliffs(z, np.zeros(6, dtype=bool)) == {'lc': None, 'ec': None}


def test_fit_recovers_known_calibration_values_and_writes_usable_params(
        tmp_path, capsys, synthetic_rows):
    path = _write(tmp_path / 'ref.csv', synthetic_rows)
    out = tmp_path / 'out'
    code, text, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(out))
    assert code == 0, err
    assert 'fitting [' in err                                          # progress shown
    for name in ('calibrated.yaml', 'report.md', 'calibration.png', 'reference.csv',
                 'fit.json'):
        assert (out / name).is_file(), name
    assert not [p for p in os.listdir(tmp_path) if p.startswith('.calibrate-')]
    config = load_config(str(out / 'calibrated.yaml'))                 # the --config path
    fitted = config.calibration
    assert fitted.torque_limit_scale == pytest.approx(0.7, abs=0.03)
    assert fitted.slip_moment_arm == pytest.approx(0.08, abs=0.015)
    # The reference's cliffs are known to ±0.5 mm (1 mm grid), the toe clearance with them.
    assert fitted.toe_clearance == pytest.approx(0.003, abs=0.0012)
    fit = json.loads((out / 'fit.json').read_text(encoding='utf-8'))
    for side in ('lc', 'ec'):
        got = fit['calibrated']['0.35'][f'cliff_{side}_model']
        assert got == pytest.approx(fit['calibrated']['0.35'][f'cliff_{side}_reference'],
                                    abs=0.001)
    # Everything else is the base config.
    base = load_config()
    assert config.replace(calibration=base.calibration.__dict__) == base
    report = (out / 'report.md').read_text(encoding='utf-8')
    assert 'calibration.torque_limit_scale' in report and 'σ = 20 mm' in report
    # The same file through the command line's --config.
    code, text, err = _run(capsys, '--config', str(out / 'calibrated.yaml'), 'optimize',
                           '--height', '0.1', '--sigma', '0.01', '--step-length', '0.35')
    assert code == 0 and '"z_exp"' in text


def test_fit_that_does_not_converge_writes_nothing(tmp_path, capsys, synthetic_rows):
    path = _write(tmp_path / 'ref.csv', synthetic_rows)
    out = tmp_path / 'out'
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(out),
                        '--max-evaluations', '20')
    assert code == 1 and 'did not converge' in err and 'nothing written' in err
    assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith('.calibrate-')]


def test_reference_the_model_cannot_fit_is_reported(tmp_path, capsys, synthetic_rows):
    rows = [dict(r) for r in synthetic_rows]
    for r in rows:                       # a robot ten times as sensitive, falling nowhere
        r['phi_max'] *= 10.0
        r['phi_min'] *= 10.0
        r['fell'] = 0
    path = _write(tmp_path / 'odd.csv', rows)
    code, _, err = _run(capsys, 'calibrate', '--reference', path, '--out', str(tmp_path / 'o'),
                        '--max-evaluations', '400')
    assert 'cannot fit this reference closely' in err or 'did not converge' in err
    if code == 0:
        assert 'cannot fit' in (tmp_path / 'o' / 'report.md').read_text(encoding='utf-8')


@pytest.mark.ros
def test_node_starts_with_a_calibrated_params_file(tmp_path, client):
    from rcl_interfaces.srv import GetParameters
    from test_node_process import READY_TIMEOUT, module_cmd, running, source_env
    values = {'torque_limit_scale': 0.8, 'slip_moment_arm': 0.02, 'toe_clearance': 0.001}
    path = tmp_path / 'calibrated.yaml'
    cal.write_params(load_config().replace(calibration=values), str(path), 'test file')
    with running(module_cmd('--params-file', str(path)), source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        request = GetParameters.Request(names=[f'calibration.{k}' for k in values])
        assert client.parameters.wait_for_service(timeout_sec=10.0)
        future = client.parameters.call_async(request)
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        got = [v.double_value for v in future.result().values]
        assert got == pytest.approx(list(values.values()))


def test_fit_recovers_a_known_roll_over_threshold(tmp_path):
    # A reference whose late-contact cliff comes from the foot rolling over its edge,
    # not from κ: the fit has to find the threshold, and the cliff with it.
    truth = {'torque_limit_scale': 0.9, 'slip_moment_arm': 0.1, 'toe_clearance': 0.003,
             'roll_over_impulse': 90.0}
    ref = cal.read_reference_csv(_write(tmp_path / 'ref.csv', _model_rows(truth)))
    model = cal.Model(load_config(), ref)
    result = cal.fit(model, 250)
    assert result.converged, result.message
    got = result.values
    assert got['roll_over_impulse'] == pytest.approx(90.0, rel=0.1)
    assert got['torque_limit_scale'] == pytest.approx(0.9, abs=0.04)
    curves = model.curves(got)
    assert curves[0.35].cliffs['lc'] == pytest.approx(ref.branches[0.35].cliffs()['lc'],
                                                      abs=0.001)
