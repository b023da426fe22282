"""What the node counts and times: one object the diagnostics read, safe from any thread."""

from __future__ import annotations

import collections
import math
import threading
from typing import Iterable

import numpy as np

# Counters every report lists (others, such as answers.<source>, appear once counted).
EVENTS = ('estimates', 'published', 'deadline_misses', 'fallbacks', 'superseded',
          'late_results', 'worker_faults', 'worker_restarts', 'default_walking',
          'walking_messages', 'walking_updates', 'callback_errors', 'non_finite_results',
          'simulations', 'gait_falls', 'stamp_resets', 'table_refines')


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


class LatencyStats:
    """Rolling window of durations [ms] with percentiles (thread-safe)."""

    def __init__(self, window: int = 500):
        self._values = collections.deque(maxlen=window)
        self._lock = threading.Lock()
        self.last = math.nan
        self.count = 0

    def add(self, ms: float) -> None:
        """Record one duration."""
        with self._lock:
            self._values.append(ms)
            self.last = ms
            self.count += 1

    def percentile(self, q: float) -> float:
        """q-th percentile of the window (NaN if empty)."""
        with self._lock:
            if not self._values:
                return math.nan
            return float(np.percentile(np.fromiter(self._values, float), q))


class Stats:
    """Counters, latency windows and the last answer and fault of the node.

    ``counter_names`` are listed from the start (zero until counted); the reason
    keys of rejected inputs are passed in by the input checks that own them.
    """

    def __init__(self, counter_names: Iterable[str] = ()):
        self.counters = Counters(list(EVENTS) + list(counter_names))
        self.solve_ms = LatencyStats()           # every answer's computation
        self.simulation_ms = LatencyStats()      # worker solves that simulated
        self.latency_ms = LatencyStats()         # estimate arrival -> answer out
        self._lock = threading.Lock()
        self.simulation_total_ms = 0.0
        self.last_answer = (math.nan, math.nan, 'none')     # z_exp, offset, source
        self.last_risk = None         # the last answer's predicted risk (RISK_FIELDS) or None
        self.last_fault = ''
        self._reported = self.counters.snapshot()

    def add(self, name: str, n: int = 1) -> None:
        """Count ``n`` more events ``name``."""
        self.counters.add(name, n)

    def snapshot(self) -> dict[str, int]:
        """Return a copy of every count."""
        return self.counters.snapshot()

    def since_report(self) -> dict[str, int]:
        """Return the counts added since the previous call (the first: since the start)."""
        counts = self.counters.snapshot()
        with self._lock:
            delta = {k: v - self._reported.get(k, 0) for k, v in counts.items()}
            self._reported = counts
        return delta

    def simulated(self, compute_ms: float) -> None:
        """Record one worker solve that simulated."""
        self.simulation_ms.add(compute_ms)
        self.counters.add('simulations')
        with self._lock:
            self.simulation_total_ms += compute_ms

    def answered(self, z_exp: float, offset: float, source: str, compute_ms: float | None,
                 latency_ms: float, risk: tuple | None = None) -> None:
        """Record one answer that went out (``risk``: its predicted risk, or None)."""
        self.counters.add('published')
        self.counters.add(f'answers.{source}')
        if compute_ms is not None:
            self.solve_ms.add(compute_ms)
        self.latency_ms.add(latency_ms)
        self.last_answer = (float(z_exp), float(offset), source)
        self.last_risk = risk

    def fault(self, text: str) -> None:
        """Record a fault of the worker (the text is the last fault reported)."""
        self.counters.add('worker_faults')
        self.last_fault = text
