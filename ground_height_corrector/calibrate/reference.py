"""The reference robot the model is fitted to, per step length over z_real.

Read and checked from a CSV, simulated with the multibody biped, or written back out.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os

import numpy as np

from ground_height_corrector.model.params import ConfigError

REQUIRED_COLUMNS = ('step_length', 'z_real', 'phi_max', 'phi_min', 'fell')
MIN_SIDE_POINTS = 3    # stable reference points needed on each side of z_real = 0


class CalibrationError(ConfigError):
    """A reference or a fit that cannot be used (the message names the problem)."""


@dataclasses.dataclass
class Branch:
    """The reference over z_real at one step length (sorted by z_real)."""

    step_length: float
    z: np.ndarray
    phi_max: np.ndarray
    phi_min: np.ndarray
    fell: np.ndarray       # bool

    def raw(self) -> dict:
        """Raw-indicator dict as the model's batch returns it (for the shared comparison)."""
        return {'phi_max': self.phi_max, 'phi_min': self.phi_min,
                'abs_phi_max': np.maximum(self.phi_max, -self.phi_min),
                'fell': self.fell.astype(float)}

    def cliffs(self) -> dict:
        """Per side ('lc', 'ec'): the z_real where balance is lost, or None if it never is.

        Midway between the fallen point closest to z_real = 0 and the stable one
        next to it, so a cliff found on grid step Δ is known to ±Δ/2.
        """
        return cliffs(self.z, self.fell)

    def stable_range(self) -> tuple:
        """(lowest, highest) z_real from which the reference walks back to 0 without a fall."""
        c = self.cliffs()
        lo = self.z[0] if c['lc'] is None else min(
            (z for z, f in zip(self.z, self.fell) if z > c['lc'] and not f), default=0.0)
        hi = self.z[-1] if c['ec'] is None else max(
            (z for z, f in zip(self.z, self.fell) if z < c['ec'] and not f), default=0.0)
        return float(lo), float(hi)


@dataclasses.dataclass
class Reference:
    """Reference branches per step length, where they came from, and what was wrong."""

    branches: dict
    source: str
    warnings: list


def cliffs(z, fell) -> dict:
    """Balance-loss point per side of a sorted z grid (see ``Branch.cliffs``)."""
    z = np.asarray(z, dtype=float)
    fell = np.asarray(fell, dtype=bool)
    out = {}
    for name, side in (('lc', -1.0), ('ec', 1.0)):
        idx = np.nonzero(side * z > 0)[0]
        idx = idx[np.argsort(np.abs(z[idx]))]
        fallen = np.nonzero(fell[idx])[0]
        if fallen.size == 0:
            out[name] = None
            continue
        first = idx[fallen[0]]
        inner = float(z[idx[fallen[0] - 1]]) if fallen[0] > 0 else 0.0
        out[name] = 0.5 * (float(z[first]) + inner)
    return out


def _number(text, name, line):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise CalibrationError(f'line {line}: {name} = {text!r} is not a number') from None
    return value


def read_reference_csv(path: str) -> Reference:
    """Read a reference CSV (``analyze``'s columns; at least REQUIRED_COLUMNS)."""
    try:
        with open(path, newline='', encoding='utf-8') as stream:
            reader = csv.DictReader(stream)
            header = reader.fieldnames or []
            missing = [c for c in REQUIRED_COLUMNS if c not in header]
            if missing:
                raise CalibrationError(
                    f'{path}: missing column(s) {", ".join(missing)} (need '
                    f'{", ".join(REQUIRED_COLUMNS)}; found {", ".join(header) or "none"})')
            rows = list(reader)
    except OSError as exc:
        raise CalibrationError(f'cannot read reference {path}: {exc.strerror}') from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise CalibrationError(f'{path}: not a readable CSV file: {exc}') from None
    warnings, per_s, dropped = [], {}, []
    for line, row in enumerate(rows, start=2):
        s = _number(row['step_length'], 'step_length', line)
        z = _number(row['z_real'], 'z_real', line)
        fell_text = (row['fell'] or '').strip()
        if fell_text not in ('0', '1', '0.0', '1.0', 'True', 'False', 'true', 'false'):
            raise CalibrationError(f'{path} line {line}: fell = {fell_text!r} must be 0 or 1')
        fell = fell_text in ('1', '1.0', 'True', 'true')
        values = [float('nan') if (row[c] or '').strip() == '' else
                  _number(row[c], c, line) for c in ('phi_max', 'phi_min')]
        if not (math.isfinite(s) and math.isfinite(z)):
            dropped.append(line)
            continue
        if not fell and not all(math.isfinite(v) for v in values):
            dropped.append(line)
            continue
        per_s.setdefault(round(s, 6), []).append((z, values[0], values[1], fell, line))
    if dropped:
        more = ', ...' if len(dropped) > 10 else ''
        warnings.append(f'{len(dropped)} row(s) with NaN or empty values ignored (line(s) '
                        f'{", ".join(map(str, dropped[:10]))}{more})')
    if not per_s:
        raise CalibrationError(f'{path}: no usable rows')
    branches = {}
    for s, items in sorted(per_s.items()):
        items.sort()
        z = np.array([i[0] for i in items])
        if np.any(np.diff(z) <= 0.0):
            dup = z[1:][np.diff(z) <= 0.0][0]
            raise CalibrationError(f'{path}: step_length {s:g}: z_real {dup:g} appears twice')
        branches[s] = Branch(s, z, np.array([i[1] for i in items]),
                             np.array([i[2] for i in items]), np.array([i[3] for i in items]))
    ref = Reference(branches, os.path.basename(path), warnings)
    check_reference(ref)
    return ref


def check_reference(ref: Reference) -> None:
    """Refuse a reference the fit cannot use; add warnings for what it can only bound."""
    for s, b in ref.branches.items():
        if b.z.size < 2 * MIN_SIDE_POINTS:
            raise CalibrationError(
                f'step_length {s:g}: {b.z.size} z_real value(s); the fit needs a grid over '
                f'z_real (at least {MIN_SIDE_POINTS} stable points each side of 0)')
        if not b.z[0] < 0.0 < b.z[-1]:
            raise CalibrationError(f'step_length {s:g}: z_real must span both sides of 0 '
                                   f'(early and late contacts), got {b.z[0]:g} .. {b.z[-1]:g}')
        lo, hi = b.stable_range()
        stable = ~b.fell & (b.z >= lo) & (b.z <= hi)
        for label, side in (('late-contact (z_real < 0)', b.z <= 0.0),
                            ('early-contact (z_real > 0)', b.z >= 0.0)):
            if np.count_nonzero(stable & side) < MIN_SIDE_POINTS:
                raise CalibrationError(f'step_length {s:g}: fewer than {MIN_SIDE_POINTS} '
                                       f'stable {label} points')
        c = b.cliffs()
        for name, label in (('lc', 'late-contact'), ('ec', 'early-contact')):
            if c[name] is None:
                end = b.z[0] if name == 'lc' else b.z[-1]
                ref.warnings.append(
                    f'step_length {s:g}: the reference does not fall on the {label} side '
                    f'(up to z_real = {end * 1000:+.1f} mm); that cliff is only bounded, '
                    f'not fitted')


def mujoco_reference(config, step_lengths, z_min=-0.04, z_max=0.03, z_step=0.0025,
                     workers=2, refine=2, say=None) -> Reference:
    """Simulate the multibody biped over z_real (the ``validate`` scenario): a Reference.

    The grid is extended outwards by z_step until a run falls on each side, then
    each cliff is bisected ``refine`` times (both sides in one parallel batch).
    """
    from ground_height_corrector.validation import compare
    from ground_height_corrector.validation.run import MultibodyScenario
    say = say or (lambda text: None)
    branches = {}
    scenarios = {}
    for s in step_lengths:      # every gait checked before the first run
        scenarios[s] = MultibodyScenario(config.replace(walking={'step_length': float(s)}))
        scenarios[s].check_reach()
    for s, scenario in scenarios.items():
        cmp_say = (lambda text, s=s: say(f's = {s:g} m: {text}'))
        z = compare.grid(z_min, z_max, z_step)
        cmp_say(f'multibody: {z.size} runs at z_real = {z[0]:+.4f} .. {z[-1]:+.4f} m')
        raw = scenario.batch(z, workers=workers)
        z, raw = _extend(scenario, z, raw, z_step, cmp_say)
        fell = raw['fell'] > 0
        for round_ in range(refine):
            points = []
            for name in ('lc', 'ec'):
                c = cliffs(z, fell)[name]
                if c is None:
                    continue
                i = int(np.argmin(np.abs(z - c)))
                j = i + (1 if z[i] < c else -1)
                points.append(round(0.5 * (z[i] + z[j]), 9))
            if not points:
                break
            where = ', '.join(f'{p:+.5f}' for p in points)
            cmp_say(f'multibody: refining the cliffs at {where} m')
            extra = scenario.batch(points, workers=min(workers, len(points)))
            z, raw = _insert(z, raw, points, extra)
            fell = raw['fell'] > 0
        branches[float(s)] = Branch(float(s), z, raw['phi_max'], raw['phi_min'], fell)
    ref = Reference(branches, 'multibody biped (MuJoCo)', [])
    check_reference(ref)
    return ref


def _insert(z, raw, points, extra):
    z_all = np.concatenate([z, points])
    order = np.argsort(z_all)
    return z_all[order], {k: np.concatenate([raw[k], extra[k]])[order] for k in raw}


def _extend(scenario, z, raw, z_step, say, max_extension=0.03):
    for side in (-1, 1):
        start = z[0] if side < 0 else z[-1]
        while not (raw['fell'][0] if side < 0 else raw['fell'][-1]):
            nxt = round((z[0] if side < 0 else z[-1]) + side * z_step, 9)
            if abs(nxt - start) > max_extension + 1e-12:
                break
            say(f'multibody: extending to z_real = {nxt:+.4f} m')
            z, raw = _insert(z, raw, [nxt], scenario.batch([nxt], workers=1))
    return z, raw


def write_reference_csv(ref: Reference, path: str) -> None:
    """Write the reference in ``analyze``'s column names (the fields the fit uses)."""
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(('step_length', 'z_real', 'phi_max', 'phi_min', 'abs_phi_max', 'fell'))
        for s, b in ref.branches.items():
            for i, z in enumerate(b.z):
                writer.writerow((f'{s:.4f}', f'{z:.5f}', f'{b.phi_max[i]:.6g}',
                                 f'{b.phi_min[i]:.6g}',
                                 f'{max(b.phi_max[i], -b.phi_min[i]):.6g}', int(b.fell[i])))
