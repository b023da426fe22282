"""Fault injection for the test suite: slow down or break the worker's full solves.

Off unless ``GROUND_HEIGHT_CORRECTOR_TEST_FAULTS`` is set (the process tests start
the node with it); the node logs a warning whenever it is active.
"""

from __future__ import annotations

import dataclasses
import os
import threading

from ground_height_corrector.model.params import ConfigError

FAULTS_ENV = 'GROUND_HEIGHT_CORRECTOR_TEST_FAULTS'


class InjectedFault(RuntimeError):
    """Raised in the worker by the fault-injection test hook."""


@dataclasses.dataclass(frozen=True)
class FaultInjection:
    """Test hook (off by default), called before each full solve of the worker.

    ``solve_delay`` [s] is waited before each full solve (not before cached
    answers); ``fault_every`` = n > 0 makes every n-th full solve raise
    :class:`InjectedFault` after that wait. From the environment:
    ``GROUND_HEIGHT_CORRECTOR_TEST_FAULTS="delay=0.3,fault=1"``.
    """

    solve_delay: float = 0.0
    fault_every: int = 0

    @property
    def active(self) -> bool:
        """True if the hook changes anything."""
        return self.solve_delay > 0.0 or self.fault_every > 0

    def __call__(self, solve_number: int, stop: threading.Event) -> bool:
        """Delay or fail full solve number ``solve_number``; False if stopped meanwhile."""
        if self.solve_delay > 0.0 and stop.wait(self.solve_delay):
            return False
        if self.fault_every > 0 and solve_number % self.fault_every == 0:
            raise InjectedFault(f'injected fault in full solve #{solve_number}')
        return True

    @classmethod
    def from_env(cls, environ=None) -> 'FaultInjection':
        """Parse ``GROUND_HEIGHT_CORRECTOR_TEST_FAULTS`` (absent or empty: no faults)."""
        text = (os.environ if environ is None else environ).get(FAULTS_ENV, '').strip()
        values = {}
        for item in filter(None, (part.strip() for part in text.split(','))):
            key, _, value = item.partition('=')
            try:
                if key == 'delay':
                    values['solve_delay'] = max(0.0, float(value))
                elif key == 'fault':
                    values['fault_every'] = max(0, int(value))
                else:
                    raise ValueError(key)
            except ValueError:
                raise ConfigError(f'{FAULTS_ENV}: cannot parse {item!r} '
                                  '(expected delay=<seconds>,fault=<n>)') from None
        return cls(**values)
