"""The closed-loop demo over real ROS topics (a short run in a subprocess)."""

import json
import os
import subprocess
import sys

import pytest


@pytest.mark.ros
def test_short_demo_runs_both_modes_and_writes_the_figure(tmp_path):
    env = dict(os.environ)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'   # set by conftest
    out = tmp_path / 'demo'
    proc = subprocess.run(
        [sys.executable, '-m', 'ground_height_corrector.cli', 'demo', '--steps', '15',
         '--seed', '4,5', '--out', str(out), '--json', str(tmp_path / 'demo.json')],
        env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr and 'never retrieved' not in proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()
            if line.split()[:1] in (['4'], ['5'])]
    assert [(r[0], r[1], r[2]) for r in rows] == [
        ('4', 'baseline', '15'), ('4', 'corrected', '15'),
        ('5', 'baseline', '15'), ('5', 'corrected', '15')]
    # Baseline plans at μ (zero offset); the corrector overestimates (offset > 0).
    assert float(rows[0][7]) == 0.0 and float(rows[1][7]) > 0.0
    # The evaluation's summary: per policy, the paired comparison with its interval.
    assert 'setting default:' in proc.stdout and 'falls by reason' in proc.stdout
    assert '[95 % CI]' in proc.stdout
    (setting,) = json.loads((tmp_path / 'demo.json').read_text())['settings']
    assert list(setting['policies']) == ['baseline', 'corrected'] and setting['seeds'] == [4, 5]
    assert [c['mode'] for c in setting['comparisons']] == ['corrected']
    assert (out / 'demo.png').stat().st_size > 20000
