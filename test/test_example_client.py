"""examples/walking_controller_client.py against the real node, both in processes of their own."""

import re
import subprocess
import sys

import pytest

from support.process import (CONFIG, READY_TIMEOUT, REPO_ROOT, assert_clean_exit, module_cmd,
                             running, source_env)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EXAMPLE = REPO_ROOT / 'examples' / 'walking_controller_client.py'
LINE = re.compile(r'footstep (\d+): perceived ([-+.\d]+) m -> plan ([-+.\d]+) m, '
                  r'swing ([.\d]+) m, predicted P_fall (\S+)')
FOOTSTEPS = 4
SIGMA = 0.01       # the example's σ [m]


def test_example_gets_answers_and_risk():
    cmd = module_cmd('--params-file', str(CONFIG), '-p', 'solver.swing_heights:=[0.03,0.04,0.05]')
    with running(cmd, source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        result = subprocess.run(
            [sys.executable, str(EXAMPLE), '--footsteps', str(FOOTSTEPS), '--timeout', '60'],
            env=source_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True,
            timeout=120)
        assert result.returncode == 0, f'{result.stdout}\n{result.stderr}\n{node.text}'
        assert_clean_exit(node)
    lines = [LINE.search(line) for line in result.stdout.splitlines()]
    answers = [m for m in lines if m]
    assert [int(m.group(1)) for m in answers] == list(range(FOOTSTEPS)), result.stdout
    assert f'answers: {FOOTSTEPS}/{FOOTSTEPS}' in result.stdout
    for m in answers:
        mu, z, swing, p_fall = (float(m.group(i)) for i in range(2, 6))
        assert mu < z < mu + 3 * SIGMA               # the corrected height, not μ echoed
        assert swing in (0.03, 0.04, 0.05)           # the recommended apex, from the risk output
        assert 0.0 <= p_fall <= 1.0                  # the risk output arrived (NaN without)
