"""The DDS domain of a test run is its own: locked against concurrent runs, probed for nodes.

Only this run's own domain is used here (no probes of other domains).
"""

import os
import subprocess
import sys

import pytest

from support import domain
from support.process import READY_TIMEOUT, REPO_ROOT, module_cmd, running, source_env

pytestmark = [pytest.mark.ros]


def test_a_domain_held_by_this_run_is_refused_to_another_claim():
    current = domain.CURRENT.domain
    with pytest.raises(domain.DomainBusy, match='another test run'):
        domain.claim(str(current))
    with pytest.raises(domain.DomainBusy, match='no free ROS domain'):
        domain.claim(domain.AUTO, candidates=(current,))       # auto skips held domains
    assert domain.try_lock(current) is None


def test_a_concurrent_run_on_the_same_domain_stops_with_one_line():
    result = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only', '-q',
                             'test/test_runtime.py'], capture_output=True, text=True,
                            timeout=120, cwd=str(REPO_ROOT),
                            env=dict(source_env(), ROS_DOMAIN_ID=str(domain.CURRENT.domain)))
    assert result.returncode != 0
    assert f'ROS_DOMAIN_ID {domain.CURRENT.domain} is used by another test run' in (
        result.stdout + result.stderr)


def test_the_probe_finds_a_node_on_the_domain():
    """What makes a claim refuse a domain: a node there (of another program, say)."""
    current = domain.CURRENT.domain
    # A name of its own: a node an earlier test stopped can stay in the DDS graph a while.
    name = f'domain_probe_target_{os.getpid()}'
    assert f'/{name}' not in domain.foreign_nodes(current)
    cmd = module_cmd('-p', 'node.warm_up_sigma:=0.0', '-r', f'__node:={name}')
    with running(cmd, source_env()) as node:
        node.wait_line('ready', READY_TIMEOUT)
        seen = []
        for _ in range(10):                          # discovery is slow on a loaded machine
            seen.append(domain.foreign_nodes(current))
            if f'/{name}' in seen[-1]:
                break
        assert f'/{name}' in seen[-1], seen
    assert domain.describe().startswith(f'{current} (')
