"""The DDS domain of a test run is its own: locked against concurrent runs, probed for nodes."""

import subprocess
import sys

import pytest

from support import domain
from support.process import READY_TIMEOUT, REPO_ROOT, module_cmd, running, source_env

pytestmark = [pytest.mark.ros]


class FirstThen:
    """A stand-in for random.Random whose shuffle puts ``first`` at the front."""

    def __init__(self, first):
        self.first = first

    def shuffle(self, values):
        values.sort(key=lambda d: d != self.first)


def test_a_domain_held_by_this_run_is_refused_to_another_run():
    current = domain.CURRENT.domain
    with pytest.raises(domain.DomainBusy, match='another test run'):
        domain.claim(str(current))
    other = domain.claim(domain.AUTO, rng=FirstThen(current))     # skips the held one
    try:
        assert other.domain != current and other.domain in domain.CANDIDATES
        assert domain.try_lock(other.domain) is None
    finally:
        other.lock.close()


def test_a_domain_with_foreign_nodes_is_refused():
    """A node left on the domain (say, of another program) stops an explicit claim."""
    probe = domain.claim(domain.AUTO)
    probe.lock.close()                     # a free domain, for the node below
    env = dict(source_env(), ROS_DOMAIN_ID=str(probe.domain))
    with running(module_cmd('-p', 'node.warm_up_sigma:=0.0'), env) as node:
        node.wait_line('ready', READY_TIMEOUT)
        with pytest.raises(domain.DomainBusy, match='ground_height_corrector'):
            domain.claim(str(probe.domain))


def test_a_concurrent_run_gets_another_domain_and_says_which():
    result = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only',
                             'test/test_runtime.py'], capture_output=True, text=True,
                            timeout=120, cwd=str(REPO_ROOT),
                            env=dict(source_env(), ROS_DOMAIN_ID='auto'))
    assert result.returncode == 0, result.stdout + result.stderr
    header = next(line for line in result.stdout.splitlines()
                  if line.startswith('ROS_DOMAIN_ID '))
    assert int(header.split()[1]) != domain.CURRENT.domain and 'locked' in header, header
