"""The DDS domain of a test run: its own, so that runs beside it cannot answer its estimates.

Every node of the suite uses the same relative topic names. Two runs on one DDS
domain (two clones, or ``make test`` beside ``make stress``) talk to each other:
one run's node answers the other's estimates, its load generator feeds the other's
node. So a run claims a domain before rclpy is imported:

- ``ROS_DOMAIN_ID=auto`` (``make test``/``make stress`` by default): a domain in
  1..101 (the range whose DDS ports are safe on Linux) other than the project's
  demo/bench domain, picked at random, locked for the run (a lock file per domain
  in the temp directory: a concurrent run of this suite skips it) and probed for
  foreign ROS nodes (a run of another program, or of an older copy of this suite
  without the lock, makes it pick another);
- an explicit ``ROS_DOMAIN_ID=N``: used as given, after the same lock and probe;
  the run stops with one clear line if another run holds it or nodes are on it.
"""

import dataclasses
import fcntl
import json
import os
import pathlib
import random
import subprocess
import sys
import tempfile

AUTO = 'auto'
CANDIDATES = tuple(d for d in range(1, 102) if d != 57)      # 57: demo and bench
PROBE_SECONDS = 2.0         # [s] discovery on loopback takes well under this, even loaded
MAX_PROBES = 6

# Lists the ROS nodes another process sees on the domain of its environment.
_PROBE = r'''
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node('ghc_domain_probe')
time.sleep(float(sys.argv[1]))
names = sorted(f'{ns.rstrip("/")}/{n}' for n, ns in node.get_node_names_and_namespaces()
               if n != 'ghc_domain_probe')
node.destroy_node()
rclpy.try_shutdown()
print(json.dumps(names))
'''


class DomainBusy(RuntimeError):
    """The requested domain is in use; the message says by whom."""


@dataclasses.dataclass
class Claim:
    """A domain held for this run (the lock lasts as long as the process)."""

    domain: int
    how: str
    lock: object = None


CURRENT: Claim | None = None        # this run's claim (set by conftest)


def describe() -> str:
    """Describe this run's domain and how it was chosen, for the reports."""
    if CURRENT is None:
        return str(os.environ.get('ROS_DOMAIN_ID'))
    return f'{CURRENT.domain} ({CURRENT.how})'


def lock_path(domain: int) -> pathlib.Path:
    """Return the lock file of one domain, shared by every clone of the project here."""
    name = f'ground_height_corrector-ros-domain-{domain}.lock'
    return pathlib.Path(tempfile.gettempdir()) / name


def try_lock(domain: int):
    """Lock ``domain`` for this process; return the open lock file, or None if it is held."""
    stream = open(lock_path(domain), 'a+')
    try:
        fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        stream.close()
        return None
    stream.seek(0)
    stream.truncate()
    stream.write(f'{os.getpid()}\n')
    stream.flush()
    return stream


def holder(domain: int) -> str:
    """Return the pid written by the run that holds ``domain`` ('?' if unknown)."""
    try:
        return lock_path(domain).read_text().strip() or '?'
    except OSError:
        return '?'


def foreign_nodes(domain: int, seconds: float = PROBE_SECONDS) -> list:
    """ROS nodes present on ``domain`` (loopback discovery), found by a short probe process."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    result = subprocess.run([sys.executable, '-c', _PROBE, str(seconds)], env=env,
                            stdin=subprocess.DEVNULL, capture_output=True, text=True,
                            timeout=60)
    if result.returncode != 0:
        raise RuntimeError(f'probing ROS_DOMAIN_ID {domain} failed: {result.stderr[-500:]}')
    return json.loads(result.stdout.strip().splitlines()[-1])


def claim(requested: str, rng: random.Random | None = None,
          candidates: tuple = CANDIDATES) -> Claim:
    """Claim the domain of this run (see the module docstring); raise DomainBusy if taken."""
    if requested and requested != AUTO:
        domain = int(requested)
        lock = try_lock(domain)
        if lock is None:
            raise DomainBusy(f'ROS_DOMAIN_ID {domain} is used by another test run of this '
                             f'project (pid {holder(domain)}); wait for it, or use '
                             'ROS_DOMAIN_ID=auto')
        nodes = foreign_nodes(domain)
        if nodes:
            lock.close()
            raise DomainBusy(f'ROS_DOMAIN_ID {domain} already has ROS nodes {nodes[:5]}; '
                             'they would answer this run\'s estimates. Stop them, or use '
                             'ROS_DOMAIN_ID=auto')
        return Claim(domain, 'as requested, locked, no other nodes on it', lock)
    rng = rng or random.Random()
    order = list(candidates)
    rng.shuffle(order)
    probed = []
    for domain in order:
        lock = try_lock(domain)
        if lock is None:
            continue                                  # another run of this suite has it
        nodes = foreign_nodes(domain)
        if not nodes:
            skipped = f'; skipped {probed} (other nodes on them)' if probed else ''
            return Claim(domain, f'chosen at random, locked, no other nodes on it{skipped}',
                         lock)
        lock.close()
        probed.append(domain)
        if len(probed) >= MAX_PROBES:
            break
    raise DomainBusy(f'no free ROS domain found (ROS nodes on {probed}); set ROS_DOMAIN_ID')
