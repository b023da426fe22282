"""Touchdown feedback in the node: the learned sensor model, its counters and its state file.

The executor records every accepted estimate and pairs every touchdown here; the p an
estimate is planned with (``SensorModel.corrected``) is computed at its arrival and
travels with its request to the worker, so the worker never reads the model. One lock
guards the model against a multi-threaded executor (touchdown and estimate callbacks
in different groups).

Persistence (``sensor_model.state_file``, empty: none): loaded at start (a missing,
unreadable, corrupt or incompatible file is a warning and a fresh model); written
atomically (``sensor_model.write_state``) after every ``SAVE_EVERY`` accepted
touchdowns, after a reset and at shutdown. The file is written by a writer thread of
its own from a snapshot taken under the lock, so a slow disk never holds up an
estimate; the last snapshot is written before ``close`` returns.

No ROS: counts go to ``stats.add``, warnings to the ``log`` (rate-limited per key).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

from ground_height_corrector.sensor_model import (
    Correction, REJECT_REASONS, SensorModel, write_state)

SAVE_EVERY = 10              # accepted touchdowns between two saves of the state file
# Reasons of touchdowns the message check rejects before the model sees them.
MESSAGE_REASONS = ('empty_frame_id', 'invalid_stamp')
# rejected.<key> of every touchdown rejection ('unpaired' is counted apart: not an error of
# the message, the estimate may just have been rejected or forgotten).
REJECTED = tuple(f'touchdown_{r}' for r in MESSAGE_REASONS
                 + tuple(r for r in REJECT_REASONS if r != 'unpaired'))
# Counters the diagnostics list under their own names (the rejections go with rejected.*).
EVENTS = ('touchdowns', 'touchdowns_paired', 'touchdowns_unpaired', 'sensor_model_saves',
          'sensor_model_save_failures', 'sensor_model_resets')
COUNTERS = EVENTS + tuple(f'rejected.{r}' for r in REJECTED)
WARNINGS = {
    'non_finite': 'touchdown with a non-finite height: ignored',
    'absurd': 'touchdown farther from its estimate than sensor_model.max_residual: ignored',
    'duplicate': 'second touchdown for one estimate: ignored',
    'late': 'touchdown for an estimate received more than sensor_model.pairing_max_age ago: '
            'ignored',
    'unpaired': 'touchdown whose frame and stamp match no recent accepted estimate: ignored '
                '(header.stamp must be the stamp of the estimate the foothold was planned '
                'from)',
}
# Diagnostics keys of the model (values None before a touchdown: reported as 'none').
MODEL_KEYS = {'mode': 'sensor_model_mode', 'mode_in_use': 'sensor_model_in_use',
              'frame': 'sensor_model_frame', 'samples': 'sensor_model_samples',
              'effective_samples': 'sensor_model_effective_samples',
              'bias_m': 'sensor_model_bias_m', 'bias_sd_m': 'sensor_model_bias_sd_m',
              'scale': 'sensor_model_scale', 'scale_sd': 'sensor_model_scale_sd'}


class _StateWriter:
    """One thread writing the newest state snapshot to the file (older ones are skipped)."""

    def __init__(self, path: str, done: Callable[[Exception | None], None]):
        self.path = path
        self._done = done
        self._cond = threading.Condition()
        self._pending: dict | None = None
        self._writing = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, name='ghc-state-writer',
                                        daemon=True)
        self._thread.start()

    def put(self, state: dict) -> None:
        with self._cond:
            self._pending = state
            self._cond.notify_all()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._pending is None:
                    return
                state, self._pending = self._pending, None
                self._writing = True
            try:
                write_state(self.path, state)
                error = None
            except (OSError, ValueError) as exc:
                error = exc
            with self._cond:
                self._writing = False
                self._cond.notify_all()
            self._done(error)

    def close(self, timeout: float) -> bool:
        """Write what is pending, stop; True if it finished within ``timeout``."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout)
        return not self._thread.is_alive()


class SensorFeedback:
    """The node's sensor-model part: record, correct, pair, reset, persist, report."""

    def __init__(self, config, stats, log, clock: Callable[[], float] = time.monotonic):
        self.stats = stats
        self.log = log
        self.model = SensorModel.from_config(config, clock)
        self._lock = threading.Lock()
        self._since_save = 0
        self._writer: _StateWriter | None = None
        self.path = config.sensor_model.state_file

    # -- start and stop ---------------------------------------------------------------------
    def start(self) -> str:
        """Load the state file (if configured) and start its writer; return a line for the log."""
        if not self.path:
            return 'sensor model: no state file (sensor_model.state_file empty)'
        with self._lock:
            problem = self.model.load(self.path)
            frames = self.model.stats()
        self._writer = _StateWriter(self.path, self._saved)
        if problem is not None:
            self.log.warn(f'sensor_model_load.{problem.reason}', problem.message)
            return f'sensor model: fresh ({problem.reason} state file)'
        return (f'sensor model: resumed from {self.path} (frame {frames["frame"]!r}, '
                f'{frames["samples"]} touchdowns, b = {1e3 * frames["bias_m"]:+.2f} mm, '
                f'c = {frames["scale"]:.3f})')

    def close(self, timeout: float = 2.0) -> bool:
        """Write the learned state one last time; True if it was written within ``timeout``."""
        if self._writer is None:
            return True
        self._save()
        writer, self._writer = self._writer, None
        return writer.close(timeout)

    # -- the executor's side ------------------------------------------------------------------
    def correct(self, frame: str, stamp_ns: int, mu: float, sigma: float) -> Correction:
        """Record an accepted estimate and return the p to plan it with."""
        with self._lock:
            self.model.record_estimate(frame, stamp_ns, mu, sigma)
            return self.model.corrected(mu, sigma, frame)

    def touchdown(self, frame: str, stamp_ns: int, z: float) -> str:
        """Pair a checked touchdown with its estimate; count and warn; return the reason.

        ``touchdowns`` is counted last: once it moved, the reason's counter has too.
        """
        with self._lock:
            reason = self.model.touchdown(frame, stamp_ns, z)
            self._since_save += reason == 'accepted'
            due = self._since_save >= SAVE_EVERY
        if reason == 'accepted':
            self.stats.add('touchdowns_paired')
            self.stats.add('touchdowns')
            if due:
                self._save()
            return reason
        self.stats.add('touchdowns_unpaired' if reason == 'unpaired'
                       else f'rejected.touchdown_{reason}')
        self.stats.add('touchdowns')
        self.log.warn(f'touchdown.{reason}', f'{WARNINGS[reason]} (frame {frame!r}, stamp '
                      f'{stamp_ns * 1e-9:.9f} s, z = {z!r} m)')
        return reason

    def rejected(self, reason: str, message: str) -> None:
        """Count and warn a touchdown message the check refused (a MESSAGE_REASONS key)."""
        self.stats.add(f'rejected.touchdown_{reason}')
        self.stats.add('touchdowns')
        self.log.warn(f'touchdown.{reason}', f'{message}; ignored')

    def reset(self) -> str:
        """Forget everything learned (every frame); the state file follows. Returns a message."""
        with self._lock:
            before = self.model.stats()['samples']
            self.model.reset()
        self.stats.add('sensor_model_resets')
        self._save()
        return f'sensor model reset ({before} touchdowns of the last frame forgotten)'

    def configure(self, sensor_params) -> None:
        """Apply run-time ``sensor_model.*`` changes (refits every frame)."""
        with self._lock:
            self.model.configure(sensor_params)

    # -- persistence --------------------------------------------------------------------------
    def _save(self) -> None:
        writer = self._writer
        if writer is None:
            return
        with self._lock:
            state = self.model.state()
            self._since_save = 0
        writer.put(state)

    def _saved(self, error: Exception | None) -> None:
        if error is None:
            self.stats.add('sensor_model_saves')
            return
        self.stats.add('sensor_model_save_failures')
        self.log.error('sensor_model_save', f'cannot write the sensor-model state file '
                       f'{self.path}: {error}; the learned state stays in memory')

    # -- diagnostics --------------------------------------------------------------------------
    def values(self) -> dict:
        """Return the model's diagnostics keys (MODEL_KEYS); undefined values are None."""
        with self._lock:
            model = self.model.stats()
        out = {}
        for key, name in MODEL_KEYS.items():
            value = model[key]
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            out[name] = value
        return out
