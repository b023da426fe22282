"""The paper's Section IV study: indicators over z_real for several step lengths (no ROS)."""

from __future__ import annotations

import csv
import dataclasses
import os
import sys
import time

import numpy as np

from ground_height_corrector import checks
from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.scenario import Scenario

CSV_COLUMNS = ('step_length', 'z_real', 'phi_max', 'phi_min', 'abs_phi_max', 'phi_con1',
               'phi_con2', 'L0_min', 'L0_max', 't_sat', 'cop_margin_min', 'tstab_min',
               'tstab_max', 'fell', 'fall_reason', 'fall_time')


@dataclasses.dataclass
class Study:
    """Raw indicators per step length over a common z_real grid."""

    z_real: np.ndarray
    step_lengths: tuple
    raw: dict            # step_length -> {indicator: array over z_real}
    reference: dict      # step_length -> raw indicators of the ideal-contact run
    scenarios: dict      # step_length -> Scenario (for traced example runs)
    seconds: float


class Progress:
    """A text progress bar on stderr: redrawn in place on a terminal, else a line per 10 %."""

    def __init__(self, total: int, label: str, stream=None, width: int = 30):
        self.total = max(1, total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.done = 0
        self._tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._last_draw = 0.0
        self._last_decile = -1

    def advance(self, n: int = 1, note: str = '') -> None:
        """Count n more units of work and redraw (at most 10 times a second)."""
        self.done = min(self.total, self.done + n)
        finished = self.done == self.total
        percent = 100 * self.done // self.total
        filled = int(self.width * self.done / self.total)
        text = f'{self.label} [{"#" * filled}{"." * (self.width - filled)}] {percent:3d}% {note}'
        if self._tty:
            now = time.monotonic()
            if finished or now - self._last_draw >= 0.1:
                self._last_draw = now
                self.stream.write('\r' + text + ('\n' if finished else ''))
                self.stream.flush()
        elif percent // 10 != self._last_decile:
            self._last_decile = percent // 10
            self.stream.write(text + '\n')
            self.stream.flush()


def run_study(config, step_lengths, z_real, progress: Progress | None = None) -> Study:
    """Simulate every (step_length, z_real) pair; the batch kernel runs one s at a time."""
    start = time.perf_counter()
    raw, reference, scenarios = {}, {}, {}
    for s in step_lengths:
        scenario = Scenario(config.replace(walking={'step_length': float(s)}))
        raw[s] = scenario.batch(np.asarray(z_real, dtype=float))
        reference[s] = scenario.reference
        scenarios[s] = scenario
        if progress is not None:
            progress.advance(1, f's = {s:.2f} m')
    return Study(np.asarray(z_real, dtype=float), tuple(step_lengths), raw, reference, scenarios,
                 time.perf_counter() - start)


SWING_CSV_COLUMNS = ('step_length', 'swing_height', 'z_real', 'abs_phi_max', 'fell',
                     'fall_reason')


def swing_sweep(config, step_lengths, heights, z_real) -> list[dict]:
    """K's raw indicators with the swing onto the changed foothold at each h, every z̃ simulated.

    Returns one dict per (s, h): the EC fall cliff (smallest z̃ > 0 that falls, with
    its reason), the LC cliff (largest z̃ < 0 that falls), max|φ| at z̃ = +20 mm and
    the per-z̃ rows for the CSV (``SWING_CSV_COLUMNS``).
    """
    from ground_height_corrector.model.swing import SwingSurface
    z = np.asarray(z_real, dtype=float)
    out = []
    for s in step_lengths:
        scenario = Scenario(config.replace(walking={'step_length': float(s)}))
        builder = SwingSurface(scenario, heights)
        for row, h in enumerate(builder.heights):
            raw = builder.raw([(row, z)])[0]
            fell = raw['fell'] > 0
            ec = z[(z > 0) & fell]
            lc = z[(z < 0) & fell]
            at20 = np.nonzero(np.isclose(z, 0.02))[0]
            out.append({
                'step_length': float(s), 'swing_height': float(h),
                'ec_fall_from_m': float(ec.min()) if ec.size else None,
                'ec_fall_reason': (dyn.FALL_REASONS[int(raw['fall_reason'][z == ec.min()][0])]
                                   if ec.size else None),
                'lc_fall_from_m': float(lc.max()) if lc.size else None,
                'abs_phi_max_at_20mm': (float(raw['abs_phi_max'][at20[0]])
                                        if at20.size and not fell[at20[0]] else None),
                'rows': [(float(s), float(h), float(zi), float(raw['abs_phi_max'][i]),
                          int(fell[i]), int(raw['fall_reason'][i])) for i, zi in enumerate(z)]})
    return out


def write_csv(study: Study, path: str) -> None:
    """One row per (step_length, z_real), SI units, ``fell`` as 0/1."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for s in study.step_lengths:
            raw = study.raw[s]
            for i, z in enumerate(study.z_real):
                row = [f'{s:.4f}', f'{z:.5f}']
                for name in CSV_COLUMNS[2:]:
                    value = raw[name][i]
                    if name in ('fell', 'fall_reason'):
                        row.append(str(int(value)))
                    else:
                        row.append('' if not np.isfinite(value) else f'{value:.6g}')
                writer.writerow(row)


def read_csv(path: str) -> list[dict]:
    """Rows of an indicators.csv as dicts of floats (empty cells become NaN)."""
    with open(path, newline='', encoding='utf-8') as stream:
        return [{k: (float(v) if v != '' else float('nan')) for k, v in row.items()}
                for row in csv.DictReader(stream)]


def z_grid(z_min: float, z_max: float, z_step: float) -> np.ndarray:
    """Inclusive grid from z_min to z_max with spacing z_step (rounded to 1e-9 m)."""
    n = checks.grid(z_min, z_max, z_step)
    return np.round(z_min + z_step * np.arange(n), 9)
