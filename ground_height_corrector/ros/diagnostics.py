"""Counters, rate-limited warnings and the /diagnostics status of the node."""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

STATUS_NAME = 'ground_height_corrector: solver'
LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR}


class Counters:
    """Named event counts, safe to bump from the executor and the worker thread."""

    def __init__(self, names=()):
        self._lock = threading.Lock()
        self._counts = {name: 0 for name in names}

    def add(self, name: str, n: int = 1) -> None:
        """Count ``n`` more events ``name``."""
        with self._lock:
            self._counts[name] = self._counts.get(name, 0) + n

    def get(self, name: str) -> int:
        """Count of ``name`` so far (0 if never counted)."""
        with self._lock:
            return self._counts.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        """Return a copy of every count."""
        with self._lock:
            return dict(self._counts)


class RateLimitedWarner:
    """At most one log line per key per period; the suppressed repeats are counted.

    ``period`` is a callable so that a run-time change of ``node.warn_rate_limit``
    takes effect at once. Give each warner the method of its own rclpy logger object
    (``rclpy.logging.get_logger(name)``): rclpy remembers the severity of every call
    site per logger object, and this class logs from one call site, so two warners of
    different severity on one logger object make the second raise ValueError.
    """

    def __init__(self, log: Callable[[str], None], period: Callable[[], float],
                 clock: Callable[[], float] = time.monotonic):
        self._log = log
        self._period = period
        self._clock = clock
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, message: str) -> bool:
        """Log ``message`` unless ``key`` was logged less than one period ago."""
        now = self._clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self._period():
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
                return False
            self._last[key] = now
            suppressed = self._suppressed.pop(key, 0)
        if suppressed:
            message += f' ({suppressed} more since the last report)'
        self._log(message)
        return True


def fmt(value) -> str:
    """Format a diagnostics value: integers plain, floats with 6 significant digits."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    return str(value)


def status_array(stamp, level: str, message: str, values: Mapping[str, object],
                 hardware_id: str = '') -> DiagnosticArray:
    """Build the DiagnosticArray holding the node's one status."""
    status = DiagnosticStatus(level=LEVELS[level], name=STATUS_NAME, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=key, value=fmt(value)) for key, value in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def level_of(*, worker_ok: bool, faults: int, deadline_misses: int, rejected: int,
             fallbacks: int, gait_falls: int = 0) -> tuple[str, str]:
    """Level and message from what changed since the previous report.

    ERROR: the worker faulted or is not running. WARN: a deadline was missed, a
    fallback published, an input rejected, or μ published because the model falls
    with the walking parameters. OK otherwise.
    """
    if not worker_ok:
        return 'ERROR', 'solver worker not running'
    if faults:
        return 'ERROR', f'{faults} solver worker fault(s) since the last report'
    problems = []
    if deadline_misses:
        problems.append(f'{deadline_misses} deadline miss(es)')
    if fallbacks > deadline_misses:
        problems.append(f'{fallbacks} fallback(s)')
    if rejected:
        problems.append(f'{rejected} rejected input(s)')
    if gait_falls:
        problems.append(f'{gait_falls} answer(s) μ: the model falls with the walking '
                        'parameters')
    if problems:
        return 'WARN', ', '.join(problems) + ' since the last report'
    return 'OK', 'ok'
