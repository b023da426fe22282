"""The ground-height-corrector command line (no ROS)."""

import csv
import json
import math
import subprocess
import sys
import time

import pytest

from ground_height_corrector.cli import main


def test_optimize_prints_one_json_object(capsys):
    assert main(['optimize', '--height', '0.1', '--sigma', '0.01', '--step-length', '0.35',
                 '--repeat', '3']) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ('z_exp', 'offset', 'indicator', 'grid', 'compute_ms'):
        assert key in out
    assert out['z_exp'] > 0.1 and out['offset'] == pytest.approx(out['z_exp'] - 0.1)
    assert out['grid'] == 161 and out['indicator'] == 'abs_phi_max'
    assert out['repeat'] == 3 and out['compute_ms'] > 0.0


def test_optimize_options_change_the_solve(capsys):
    assert main(['optimize', '--height', '0.0', '--sigma', '0.005', '--step-length', '0.3',
                 '--grid', '41', '--indicator', 'phi_range']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['grid'] == 41 and out['indicator'] == 'phi_range'


def test_bad_values_are_a_clear_error_not_a_traceback(capsys):
    assert main(['optimize', '--height', '0.0', '--sigma', '0.01', '--step-length', '-1']) == 2
    assert 'walking.step_length' in capsys.readouterr().err
    assert main(['optimize', '--height', '0', '--sigma', '0.01', '--step-length', '0.3',
                 '--indicator', 'nonsense']) == 2


def test_analyze_writes_the_csv_and_figures(tmp_path, capsys):
    out = tmp_path / 'study'
    assert main(['analyze', '--step-lengths', '0.3,0.35', '--z-min', '-0.02', '--z-max', '0.02',
                 '--z-step', '0.01', '--out', str(out)]) == 0
    with open(out / 'indicators.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 2 * 5
    required = ('step_length,z_real,phi_max,phi_min,abs_phi_max,phi_con1,phi_con2,L0_min,'
                'L0_max,t_sat,fell').split(',')
    assert set(required) <= set(rows[0])
    assert {r['fell'] for r in rows} <= {'0', '1'}
    ic = [r for r in rows if float(r['z_real']) == 0.0 and float(r['step_length']) == 0.35][0]
    assert float(ic['t_sat']) == 0.0 and -0.02 < float(ic['phi_min']) < 0.0
    for name in ('fig3_early_contact', 'fig4_late_contact', 'fig6_L0_min_max', 'fig7_t_sat',
                 'fig8_indicators', 'fig9_phi_extrema', 'eq5_expected_cost'):
        png = out / f'{name}.png'
        assert png.stat().st_size > 10000, name
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


OPTIMIZE = ['optimize', '--step-length', '0.35']


@pytest.mark.parametrize('argv, needle', [
    (OPTIMIZE + ['--height', '0.1', '--sigma', '-0.01'], '--sigma = -0.01 m must be >= 0'),
    (OPTIMIZE + ['--height', 'nan', '--sigma', '0.01'], '--height is nan'),
    (OPTIMIZE + ['--height', '1e308', '--sigma', '0.01'], '--height = 1e+308 m is beyond'),
    (OPTIMIZE + ['--height', '0.1', '--sigma', '10'], 'exceeds node.max_variance = 0.01'),
    (OPTIMIZE + ['--height', '0.1', '--sigma', 'inf'], '--sigma is inf'),
    (['analyze', '--z-step', '0', '--out', 'unused'], '--z-step = 0 m must be > 0'),
    (['analyze', '--z-min', '0.03', '--z-max', '-0.05', '--out', 'unused'],
     '--z-min = 0.03 m is above --z-max = -0.05 m'),
    (['analyze', '--step-lengths', '0.3,x', '--out', 'unused'], "'x' is not a number"),
    (['analyze', '--step-lengths', '2.0', '--out', 'unused'], 'walking.step_length = 2.0'),
    (['demo', '--seed', 'abc'], "--seed: 'abc' is not an integer"),
])
def test_a_bad_argument_is_one_error_line_and_exit_2(argv, needle, capsys, tmp_path,
                                                     monkeypatch):
    """Every command checks its arguments as the node checks its inputs; nothing runs."""
    monkeypatch.chdir(tmp_path)
    t0 = time.monotonic()
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ''                     # optimize prints JSON or nothing
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ground-height-corrector: error: '), lines
    assert needle in lines[0], lines
    assert time.monotonic() - t0 < 2.0            # rejected before any solve
    assert not list(tmp_path.iterdir())           # no output written


def test_optimize_answers_at_the_largest_accepted_sigma(capsys):
    assert main(OPTIMIZE + ['--height', '0.1', '--sigma', '0.1', '--grid', '41']) == 0
    out = json.loads(capsys.readouterr().out)
    assert math.isfinite(out['z_exp']) and out['sigma'] == 0.1


def test_the_console_script_prints_no_traceback():
    result = subprocess.run([sys.executable, '-m', 'ground_height_corrector.cli', 'optimize',
                             '--height', 'nan', '--sigma', '0.01', '--step-length', '0.35'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stdout == ''
    assert result.stderr.strip() == 'ground-height-corrector: error: --height is nan'


def test_optimize_objective_and_fall_penalty_options(capsys):
    base = ['optimize', '--height', '0.0', '--sigma', '0.02', '--step-length', '0.35']
    assert main(base + ['--objective', 'expected_cost', '--fall-penalty', '1']) == 0
    paper = json.loads(capsys.readouterr().out)
    assert main(base) == 0
    shipped = json.loads(capsys.readouterr().out)
    # The paper's cost barely moves (+0.6 mm at σ = 20 mm); pricing falls plans higher,
    # with a lower predicted fall probability.
    assert 0.0 < paper['offset'] < shipped['offset']
    assert shipped['fall_probability'] < paper['fall_probability'] < shipped[
        'fall_probability_at_mu'] + 1e-12


def test_the_top_level_help_lists_every_subcommand(capsys):
    # argparse formats help texts with %: a bare '%' in one of them breaks --help.
    with pytest.raises(SystemExit) as exit_info:
        main(['--help'])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in ('optimize', 'analyze', 'table', 'demo', 'evaluate', 'replay', 'validate',
                 'calibrate', 'bench'):
        assert name in out
    assert '95 % intervals' in out
