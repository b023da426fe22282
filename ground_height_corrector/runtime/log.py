"""Rate-limited warnings and errors, and the count of unexpected errors in callbacks."""

from __future__ import annotations

import threading
import time
from typing import Callable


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


def _silent(message: str) -> None:
    """Drop a message (the default sink)."""


class Log:
    """The node's two rate-limited sinks, and unexpected errors counted as callback_errors.

    ``warning`` and ``error`` take one line each; ``count`` is told about each
    unexpected error (the stats' ``add``).
    """

    def __init__(self, warning: Callable[[str], None] = _silent,
                 error: Callable[[str], None] = _silent,
                 period: Callable[[], float] = lambda: 0.0,
                 count: Callable[[str], None] = _silent,
                 clock: Callable[[], float] = time.monotonic):
        self.warn = RateLimitedWarner(warning, period, clock)
        self.error = RateLimitedWarner(error, period, clock)
        self._count = count

    def unexpected(self, where: str, exc: BaseException) -> None:
        """Count and report an error the code did not expect; the caller carries on."""
        self._count('callback_errors')
        self.error(f'callback.{where}', f'unexpected error in {where}: '
                   f'{type(exc).__name__}: {exc}')
