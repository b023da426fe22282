"""``ground-height-corrector calibrate``: fit the reduced model to the robot it stands for.

The corrector plans with the three-mass model's K curve; this fits that model's
calibration terms (``calibration.*`` in the params file, derivations in
model/dynamics.py) so that its φ_max(z_real), φ_min(z_real) and both fall cliffs
match a reference robot: the package's multibody biped (``--reference mujoco``,
the ``validate`` scenario) or a user's own CSV (the columns ``analyze`` writes).

Fitted, and why (the multibody validation measured each gap):

* ``torque_limit_scale`` κ: a real foot delivers less stabiliser moment than the
  point-foot model's full half sole (ankle height × shear, tipping over the edge);
  it sets the late-contact margin (the LC tilt cliff) and both slopes.
* ``slip_moment_arm`` c_s: the friction of a foot that lands while still moving
  forward, missing from the vertical point contacts; it steepens the early-contact
  branch (and lowers φ_min of normal walking, where every foot lands a little early).
* ``toe_clearance`` c_t: the real toe reaches the plate edge lower than the point
  foot's mid swing; it places the EC toe-stub cliff.
* ``roll_over_impulse`` Λ_r: a real foot rolls over its edge once the stabiliser
  has asked for more moment than the sole carries for long enough; the point foot
  never does, so without it a lower κ is the only way to bring the LC cliff in,
  and κ bends the whole LC branch with it. With Λ_r the cliff and the slope are
  fitted apart.
* ``load_limit`` λ (only with ``--terms``): the soles carry at most λ (sole/2) ΣF,
  less than the weight limit while a stance foot unloads in a late contact; the
  multibody's foot controller caps each foot's share this way.

Robot properties (masses, inertia, sole, contact, stabiliser gains) are not
fitted: they are what the multibody validation shares with the reduced model.

The objective, in normalised units, sums (a) the φ_max and φ_min residuals at the
reference points where neither model falls (scale 5 mrad, the group weighted as
one term per point over the root of the point count), (b) the cliff errors
(scale 1 mm; where the reference does not fall on a side, only a model cliff
inside its stable range is penalised), (c) the log of the EC and LC slope ratios
(scale 5 %) and (d) the eq.-5 offsets against the reference's own, σ = 5/10/20 mm
(scale 0.25 mm). (a) alone is dominated by the few points next to the cliffs,
where no three-mass curve follows the multibody's; (c) and (d) weigh what the
corrector uses: how fast K grows on each side, and the answer eq. 5 gives. A
coarse grid start, then Nelder–Mead (scipy.optimize) in coordinates scaled to the
bounds; every evaluation is one numba batch per step length.

Outputs, written to a temporary directory and moved into place only when the fit
converged: calibrated.yaml (a complete params file, ROS params-file format),
report.md, calibration.png, reference.csv (the reference used) and fit.json.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from ground_height_corrector import checks
from ground_height_corrector.analysis import Progress
from ground_height_corrector.model.params import ConfigError, NODE_NAME, load_config
from ground_height_corrector.model.scenario import Scenario

REQUIRED_COLUMNS = ('step_length', 'z_real', 'phi_max', 'phi_min', 'fell')
# Terms the fit can use and their search bounds (inside the schema's ranges).
BOUNDS = {
    'torque_limit_scale': (0.3, 1.5),
    'slip_moment_arm': (-0.1, 0.3),
    'toe_clearance': (-0.02, 0.03),
    'roll_over_impulse': (20.0, 500.0),
    'load_limit': (0.3, 1.2),
}
FITTABLE = tuple(BOUNDS)
# Fitted only when --terms names them. The load cap: against the multibody it lowers the
# φ residual of a fit over several step lengths but does not make the s = 0.35 m fit
# carry over to other step lengths (doc/calibration/load_limit.txt).
OPT_IN = ('load_limit',)
FITTED = tuple(k for k in FITTABLE if k not in OPT_IN)     # the default --terms
PHI_SCALE = 0.005      # [rad] one unit of φ residual
CLIFF_SCALE = 0.001    # [m] one unit of cliff error
CLIFF_STEP = 0.00025   # [m] reduced-model grid that locates its cliffs
CLIFF_MARGIN = 0.015   # [m] that grid extends this far beyond the reference's range
MIN_SIDE_POINTS = 3    # stable reference points needed on each side of z_real = 0
SIGMAS = (0.005, 0.01, 0.02)
SLOPE_SCALE = 0.05     # [-] one unit of log slope-ratio error (5 %)
OFFSET_SCALE = 0.00025  # [m] one unit of eq.-5 offset error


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


# -- the reference ---------------------------------------------------------------------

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


# -- the model and the fit --------------------------------------------------------------

@dataclasses.dataclass
class ModelCurves:
    """The reduced model for one parameter set at one step length."""

    at_ref: dict          # raw indicators on the reference's z_real
    z_fine: np.ndarray
    fine: dict            # raw indicators on the fine grid (cliffs, eq. 5)
    cliffs: dict


class Model:
    """The reduced model with calibration values, on the grids one reference needs."""

    def __init__(self, config, reference: Reference):
        self.config = config
        self.reference = reference
        self.fine = {}
        for s, b in reference.branches.items():
            lo = min(b.z[0] - CLIFF_MARGIN, -0.065)
            hi = max(b.z[-1] + CLIFF_MARGIN, 0.065)
            n = int(round((hi - lo) / CLIFF_STEP))
            self.fine[s] = np.round(lo + CLIFF_STEP * np.arange(n + 1), 9)

    def with_values(self, values: dict):
        """Return the Config with these calibration values (validated by the schema)."""
        return self.config.replace(calibration=values)

    def curves(self, values: dict) -> dict:
        """Step length -> ModelCurves; None where the flat gait itself falls."""
        config = self.with_values(values)
        out = {}
        for s, b in self.reference.branches.items():
            try:
                scenario = Scenario(config.replace(walking={'step_length': s}))
            except RuntimeError:       # no periodic gait with these values
                return None
            n_ref = b.z.size
            raw = scenario.batch(np.concatenate([b.z, self.fine[s]]))
            at_ref = {k: v[:n_ref] for k, v in raw.items()}
            fine = {k: v[n_ref:] for k, v in raw.items()}
            out[s] = ModelCurves(at_ref, self.fine[s], fine,
                                 cliffs(self.fine[s], fine['fell'] > 0))
        return out


def residuals(reference: Reference, curves) -> dict:
    """Named residual groups (normalised) and plain error figures for a model's curves."""
    if curves is None:
        return {'cost': 1e6, 'phi': np.array([]), 'cliff': {}}
    phi, cliff_err, cost = [], {}, 0.0
    for s, b in reference.branches.items():
        m = curves[s]
        lo, hi = b.stable_range()
        ok = ~b.fell & (b.z >= lo) & (b.z <= hi)
        # A reference point where the model falls costs like φ at the fall limit on the
        # reference's larger extreme (the one heading for the limit); its other extreme
        # says nothing about a run that ended early, so it costs nothing.
        limit = 0.2
        fell = m.at_ref['fell'][ok] > 0
        forward = b.phi_max[ok] >= -b.phi_min[ok]
        r = []
        for name, sign, leading in (('phi_max', 1.0, forward), ('phi_min', -1.0, ~forward)):
            ref = getattr(b, name)[ok]
            model = np.where(fell, np.where(leading, sign * limit, ref), m.at_ref[name][ok])
            r.append((model - ref) / PHI_SCALE)
        r = np.concatenate(r)
        phi.append(r)
        cost += float(np.sum(r * r)) / math.sqrt(max(1, r.size))
        for name in ('lc', 'ec'):
            ref_c, mod_c = b.cliffs()[name], m.cliffs[name]
            side = -1.0 if name == 'lc' else 1.0
            if mod_c is None:
                mod_c = m.z_fine[0] if name == 'lc' else m.z_fine[-1]
            if ref_c is None:      # only bounded: the model must not fall inside the range
                edge = lo if name == 'lc' else hi
                err = min(0.0, side * (mod_c - edge))
            else:
                err = mod_c - ref_c
            cliff_err[(s, name)] = err
            cost += (err / CLIFF_SCALE) ** 2
    return {'cost': cost, 'phi': np.concatenate(phi), 'cliff': cliff_err}


def objective(model: Model, values: dict, curves) -> float:
    """Return the fit's objective: ``residuals`` plus the slope-ratio and eq.-5 offset terms."""
    res = residuals(model.reference, curves)
    if curves is None:
        return res['cost']
    cost = res['cost']
    for s, f in figures_of_merit(model, values, curves).items():
        for name in ('slope_ratio_ec', 'slope_ratio_lc'):
            ratio = f[name]
            cost += ((math.log(ratio) / SLOPE_SCALE) ** 2 if math.isfinite(ratio) and ratio > 0
                     else 1e4)
        for row in f['offsets'].values():
            if row['multibody_support_simulated']:
                cost += ((row['reduced'] - row['multibody']) / OFFSET_SCALE) ** 2
    return cost


def _to_unit(values, terms):
    return np.array([(values[k] - BOUNDS[k][0]) / (BOUNDS[k][1] - BOUNDS[k][0]) for k in terms])


def _from_unit(x, base, terms):
    out = dict(base)
    for k, u in zip(terms, x):
        lo, hi = BOUNDS[k]
        out[k] = float(lo + (hi - lo) * min(max(u, 0.0), 1.0))
    return out


@dataclasses.dataclass
class FitResult:
    """Outcome of the optimisation."""

    values: dict
    before: dict
    cost: float
    cost_before: float
    evaluations: int
    converged: bool
    message: str
    seconds: float
    terms: tuple = FITTED


# Coarse start values of the terms with no better first guess (the toe clearance is
# placed from the EC cliff instead, ``_shift_toe``).
COARSE = {'torque_limit_scale': (0.6, 0.8, 1.0), 'slip_moment_arm': (0.0, 0.06, 0.12),
          'roll_over_impulse': (60.0, 120.0, 500.0), 'load_limit': (0.8, 1.0)}


def fit(model: Model, max_evaluations=250, progress=None, terms=FITTED) -> FitResult:
    """Fit the calibration ``terms`` to the model's reference (coarse grid, Nelder–Mead).

    Terms not fitted keep the model config's values.
    """
    from scipy.optimize import minimize
    terms = tuple(t for t in FITTABLE if t in terms)
    start = time.perf_counter()
    base = dataclasses.asdict(model.config.calibration)
    cache, best = {}, {'cost': math.inf, 'values': base}

    def cost_of(x):
        key = tuple(np.round(np.clip(x, 0.0, 1.0), 6))
        if key not in cache:
            values = _from_unit(key, base, terms)
            c = objective(model, values, model.curves(values))
            cache[key] = c
            if c < best['cost']:
                best.update(cost=c, values=values)
            if progress is not None:
                progress.advance(1, f'cost {best["cost"]:.3g}')
        return cache[key]

    cost_before = objective(model, base, model.curves(base))
    # Coarse start over the fitted terms of COARSE; the toe clearance from the EC cliff.
    # A term outside its bounds in the base (a switched-off roll-over) starts inside.
    start_values = {k: min(max(base[k], BOUNDS[k][0]), BOUNDS[k][1]) for k in terms}
    names = [k for k in terms if k in COARSE]
    starts = []
    for combo in itertools.product(*(COARSE[k] for k in names)):
        x = _to_unit({**base, **start_values, **dict(zip(names, combo))}, terms)
        starts.append((cost_of(x), x))
    x0 = min(starts, key=lambda item: item[0])[1]
    if 'toe_clearance' in terms:
        x0 = _shift_toe(model, x0, base, terms)
    step = 0.08
    eye = np.eye(len(terms))
    simplex = np.vstack([x0] + [np.clip(x0 + step * eye[i], 0.0, 1.0)
                                if x0[i] + step <= 1.0 else x0 - step * eye[i]
                                for i in range(len(terms))])
    budget = max(10, max_evaluations - len(cache))
    result = minimize(cost_of, x0, method='Nelder-Mead',
                      options={'initial_simplex': simplex, 'maxfev': budget,
                               'xatol': 2e-3, 'fatol': 1e-3 * max(1.0, best['cost'])})
    converged = bool(result.success)
    message = str(result.message)
    return FitResult(best['values'], base, best['cost'], cost_before, len(cache) + 1,
                     converged, message, time.perf_counter() - start, terms)


def _shift_toe(model, x, base, terms):
    """Move the toe clearance so the model's EC cliff sits on the reference's (mean offset)."""
    values = _from_unit(x, base, terms)
    curves = model.curves(values)
    if curves is None:
        return x
    offsets = [curves[s].cliffs['ec'] - b.cliffs()['ec'] for s, b in
               model.reference.branches.items()
               if b.cliffs()['ec'] is not None and curves[s].cliffs['ec'] is not None]
    if offsets:
        values['toe_clearance'] = float(np.clip(values['toe_clearance'] + np.mean(offsets),
                                                *BOUNDS['toe_clearance']))
    return _to_unit(values, terms)


# -- evaluation against the reference (shared with ``validate``) -------------------------

def comparison(model: Model, values: dict, curves, s: float):
    """Build a validation.compare.Comparison of the reference (as 'multibody') and the model."""
    from ground_height_corrector.validation.compare import Comparison
    b = model.reference.branches[s]
    m = curves[s]
    config = model.with_values(values).replace(walking={'step_length': s})
    return Comparison(config, b.z, b.raw(), m.z_fine, m.fine, m.at_ref,
                      (float(b.z[0]), float(b.z[-1])), (float(b.z[0]), float(b.z[-1])))


def figures_of_merit(model: Model, values: dict, curves) -> dict:
    """Per step length: slopes, ratios, Pearson r, cliffs and eq.-5 offsets."""
    from ground_height_corrector.validation import compare
    out = {}
    for s, b in model.reference.branches.items():
        cmp = comparison(model, values, curves, s)
        lo, hi = b.stable_range()
        cmp.z_range = (lo, hi)
        agree = compare.agreement(cmp)
        optima = compare.optimal_offsets(cmp, SIGMAS)
        out[s] = {
            'points': agree['points_compared'],
            'corr_phi_max': agree['corr_phi_max'], 'corr_phi_min': agree['corr_phi_min'],
            'slope_ec_model': agree['slope_ec_phi_min_reduced'],
            'slope_ec_reference': agree['slope_ec_phi_min_multibody'],
            'slope_ratio_ec': agree['slope_ratio_ec_phi_min'],
            'slope_lc_model': agree['slope_lc_phi_max_reduced'],
            'slope_lc_reference': agree['slope_lc_phi_max_multibody'],
            'slope_ratio_lc': agree['slope_ratio_lc_phi_max'],
            'cliff_lc_model': curves[s].cliffs['lc'], 'cliff_ec_model': curves[s].cliffs['ec'],
            'cliff_lc_reference': b.cliffs()['lc'], 'cliff_ec_reference': b.cliffs()['ec'],
            'offsets': {sig: optima[sig] for sig in SIGMAS},
        }
    return out


# -- outputs ---------------------------------------------------------------------------

def _plain(value):
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def write_params(config, path: str, header: str) -> None:
    """Write ``config`` as a complete params file (ROS params-file format)."""
    import yaml
    groups = {g: {k: _plain(v) for k, v in d.items()} for g, d in config.as_dict().items()}
    text = yaml.safe_dump({NODE_NAME: {'ros__parameters': groups}}, sort_keys=False,
                          allow_unicode=True, default_flow_style=None)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines()))
        stream.write(text)


def _mm(value):
    return 'none' if value is None else f'{value * 1000:+.1f}'


def _f(value, digits=2):
    return 'n/a' if value is None or not math.isfinite(value) else f'{value:.{digits}f}'


def report_table(before: dict, after: dict) -> list:
    """Markdown rows: the before/after table per step length."""
    lines = ['| s [m] | | reference | uncalibrated | calibrated |', '|---|---|---|---|---|']
    for s in after:
        b, a = before[s], after[s]
        rows = [
            ('slope φ_min, EC side [rad/m]', _f(a['slope_ec_reference']),
             _f(b['slope_ec_model']), _f(a['slope_ec_model'])),
            ('ratio reference / model, EC', '1', _f(b['slope_ratio_ec']),
             _f(a['slope_ratio_ec'])),
            ('slope φ_max, LC side [rad/m]', _f(a['slope_lc_reference']),
             _f(b['slope_lc_model']), _f(a['slope_lc_model'])),
            ('ratio reference / model, LC', '1', _f(b['slope_ratio_lc']),
             _f(a['slope_ratio_lc'])),
            ('Pearson r φ_max / φ_min', '', f'{_f(b["corr_phi_max"], 3)} / '
             f'{_f(b["corr_phi_min"], 3)}', f'{_f(a["corr_phi_max"], 3)} / '
             f'{_f(a["corr_phi_min"], 3)}'),
            ('LC: balance lost from [mm]', _mm(a['cliff_lc_reference']),
             _mm(b['cliff_lc_model']), _mm(a['cliff_lc_model'])),
            ('EC: balance lost from [mm]', _mm(a['cliff_ec_reference']),
             _mm(b['cliff_ec_model']), _mm(a['cliff_ec_model'])),
        ]
        for sig in SIGMAS:
            rows.append((f'z_exp,opt − μ, σ = {sig * 1000:g} mm [mm]',
                         f'{a["offsets"][sig]["multibody"] * 1000:+.2f}',
                         f'{b["offsets"][sig]["reduced"] * 1000:+.2f}',
                         f'{a["offsets"][sig]["reduced"] * 1000:+.2f}'))
        for i, (label, ref, unc, cal) in enumerate(rows):
            lines.append(f'| {f"{s:g}" if i == 0 else ""} | {label} | {ref} | {unc} | {cal} |')
    return lines


# What each term stands for, in the report's words.
TERM_MEANINGS = {
    'torque_limit_scale': 'share of the stabiliser limit the real feet deliver '
                          '(late-contact margin)',
    'slip_moment_arm': 'friction moment of a foot landing while still moving forward '
                       '(early-contact slope)',
    'toe_clearance': 'clearance the real toe loses at a plate edge (toe-stub cliff)',
    'roll_over_impulse': 'unmet stabiliser impulse at which a real foot rolls over its edge '
                         '(late-contact cliff)',
    'load_limit': 'stabiliser moment per newton of foot load, in half soles (a stance foot '
                  'that unloads)',
}


def write_report(path, result: FitResult, reference: Reference, before, after, res_before,
                 res_after, command: str) -> None:
    """report.md: what was fitted, the before/after table, residuals, eq.-5 offsets."""
    lines = ['# Calibration of the three-mass model', '',
             f'Reference: {reference.source}; step lengths '
             f'{", ".join(f"{s:g}" for s in reference.branches)} m.', '',
             f'Command: `{command}`', '',
             f'Fit: {result.evaluations} model evaluations in {result.seconds:.1f} s, '
             f'{"converged" if result.converged else "NOT converged"} ({result.message}); '
             f'objective {result.cost_before:.3g} → {result.cost:.3g}.', '']
    if reference.warnings:
        lines += ['Warnings:', ''] + [f'- {w}' for w in reference.warnings] + ['']
    lines += ['## Fitted values', '', '| parameter | before | fitted | search bounds |',
              '|---|---|---|---|']
    for k in result.terms:
        lines.append(f'| `calibration.{k}` | {result.before[k]:.4g} | {result.values[k]:.4g} | '
                     f'{BOUNDS[k][0]:g} … {BOUNDS[k][1]:g} |')
    legend = '; '.join(f'{k}: {TERM_MEANINGS[k]}' for k in result.terms)
    lines += ['', f'{legend}. Robot properties are unchanged.', '', '## Before / after',
              ''] + report_table(before, after)
    lines += ['', 'Slopes by least squares over the z_real where both walk on (EC: z ≥ 0, '
              'LC: z ≤ 0), as `validate` computes them; z_exp,opt − μ for K = max|φ| with a '
              'truncated Gaussian, the reference from its own K curve.', '',
              '## Residuals', '', '| | uncalibrated | calibrated |', '|---|---|---|']
    lines.append(f'| RMS φ residual [mrad] | {_rms(res_before):.2f} | {_rms(res_after):.2f} |')
    for key in res_after['cliff']:
        s, side = key
        lines.append(f'| cliff error {side.upper()}, s = {s:g} m [mm] | '
                     f'{res_before["cliff"][key] * 1000:+.2f} | '
                     f'{res_after["cliff"][key] * 1000:+.2f} |')
    lines += ['', '![calibration](calibration.png)', '',
              'Use: `ground-height-corrector --config calibrated.yaml <command>`, or the node '
              'with `--ros-args --params-file calibrated.yaml`.', '']
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines))


def _rms(res):
    phi = res['phi']
    return float(np.sqrt(np.mean(phi * phi))) * PHI_SCALE * 1000 if phi.size else math.nan


def plot(path, reference: Reference, before_curves, after_curves, result, after) -> None:
    """Curves against the reference, the residuals, fitted values and eq.-5 offsets."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    n = len(reference.branches)
    fig, axes = plt.subplots(2, n, figsize=(max(7.5, 4.6 * n), 6.6), dpi=130, squeeze=False,
                             gridspec_kw={'height_ratios': [3, 1.4]})
    for col, (s, b) in enumerate(reference.branches.items()):
        ax, axr = axes[0, col], axes[1, col]
        lo, hi = b.z[0] - 0.005, b.z[-1] + 0.005
        for curves, style, label in ((before_curves, '--', 'uncalibrated'),
                                     (after_curves, '-', 'calibrated')):
            m = curves[s]
            sel = (m.z_fine >= lo) & (m.z_fine <= hi)
            stand = m.fine['fell'][sel] == 0
            for name, colour in (('phi_max', 'tab:red'), ('phi_min', 'tab:blue')):
                ax.plot(m.z_fine[sel] * 1000, np.where(stand, m.fine[name][sel], np.nan), style,
                        color=colour, lw=1.3, label=f'{name} {label}')
        ok = ~b.fell
        ax.plot(b.z[ok] * 1000, b.phi_max[ok], 'o', color='tab:red', ms=4, label='reference')
        ax.plot(b.z[ok] * 1000, b.phi_min[ok], 'o', color='tab:blue', ms=4)
        ax.plot(b.z[b.fell] * 1000, np.zeros(b.fell.sum()), 'x', color='k', ms=6,
                label='reference fell')
        for name in ('lc', 'ec'):
            if b.cliffs()[name] is not None:
                ax.axvline(b.cliffs()[name] * 1000, color='k', lw=0.6, ls=':')
        offs = after[s]['offsets']
        ax.set_title(f's = {s:g} m; z_exp,opt − μ [mm] ref / cal:\n' + ', '.join(
            f'σ {sig * 1000:g}: {offs[sig]["multibody"] * 1000:+.2f} / '
            f'{offs[sig]["reduced"] * 1000:+.2f}' for sig in SIGMAS), fontsize=8)
        ax.set_ylabel('φ [rad]')
        ax.grid(True, lw=0.3)
        if col == 0:
            ax.legend(fontsize=6, loc='lower left')
        for curves, marker, label in ((before_curves, 's', 'uncalibrated'),
                                      (after_curves, 'o', 'calibrated')):
            m = curves[s]
            both = ok & (m.at_ref['fell'] == 0)
            for name, colour in (('phi_max', 'tab:red'), ('phi_min', 'tab:blue')):
                axr.plot(b.z[both] * 1000,
                         (m.at_ref[name][both] - getattr(b, name)[both]) * 1000, marker,
                         color=colour, ms=3.5, mfc='none' if label == 'uncalibrated' else colour,
                         label=f'{name} {label}')
        axr.axhline(0.0, color='0.5', lw=0.5)
        axr.set_xlabel('z_real [mm]  (EC > 0, LC < 0)')
        axr.set_ylabel('model − ref [mrad]')
        axr.grid(True, lw=0.3)
        if col == 0:
            axr.legend(fontsize=6, ncol=2)
    fig.suptitle('Calibrated three-mass model vs reference\n' + ', '.join(
        f'{k} = {result.values[k]:.4g}' for k in result.terms), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _publish(tmp: str, out: str) -> None:
    """Move the finished files from ``tmp`` into ``out`` (created if missing)."""
    if not os.path.exists(out):
        os.rename(tmp, out)
        return
    if not os.path.isdir(out):
        raise CalibrationError(f'--out {out} exists and is not a directory')
    for name in os.listdir(tmp):
        os.replace(os.path.join(tmp, name), os.path.join(out, name))
    shutil.rmtree(tmp, ignore_errors=True)


# -- command line ----------------------------------------------------------------------

def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector calibrate``."""
    parser.add_argument('--reference', required=True,
                        help="'mujoco' (the package's multibody biped) or a CSV file with "
                             'the columns step_length, z_real, phi_max, phi_min, fell')
    parser.add_argument('--step-lengths', default=None,
                        help='step lengths [m], comma separated (mujoco: default the '
                             "config's; CSV: default every one in the file)")
    parser.add_argument('--z-min', type=float, default=-0.04, help='mujoco grid start [m]')
    parser.add_argument('--z-max', type=float, default=0.03, help='mujoco grid end [m]')
    parser.add_argument('--z-step', type=float, default=0.0025, help='mujoco grid step [m]')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='multibody runs in parallel processes')
    parser.add_argument('--max-evaluations', type=int, default=250,
                        help='model evaluations the fit may use')
    parser.add_argument('--terms', default=','.join(FITTED),
                        help='calibration terms to fit, comma separated (the others keep '
                             f"--config's values); default: {', '.join(FITTED)}; also: "
                             f"{', '.join(OPT_IN)}")
    parser.add_argument('--out', required=True, help='output directory')


def main(args) -> int:
    """Run the calibration; 0 on success, 1 if the fit failed, 2 on bad input."""
    start = time.perf_counter()

    def say(text):
        print(f'[calibrate] {text}', file=sys.stderr, flush=True)

    config = load_config(getattr(args, 'config', None))
    if args.max_evaluations < 20:
        raise CalibrationError('--max-evaluations must be at least 20')
    terms = tuple(t.strip().removeprefix('calibration.') for t in args.terms.split(',')
                  if t.strip())
    unknown = [t for t in terms if t not in FITTABLE]
    if unknown or not terms:
        raise CalibrationError(f'--terms {args.terms}: choose from {", ".join(FITTABLE)}')
    step_lengths = (checks.numbers(args.step_lengths, '--step-lengths')
                    if args.step_lengths else None)
    if args.reference == 'mujoco':
        try:
            import mujoco  # noqa: F401 - only to fail early with a clear message
        except ImportError:
            raise CalibrationError('--reference mujoco needs the optional MuJoCo extra: '
                                   'pip install ".[validation]"') from None
        if not args.z_min < 0.0 < args.z_max or args.z_step <= 0.0:
            raise CalibrationError('need --z-min < 0 < --z-max and --z-step > 0')
        reference = mujoco_reference(config, step_lengths or (config.walking.step_length,),
                                     args.z_min, args.z_max, args.z_step,
                                     max(1, args.workers), say=say)
    else:
        reference = read_reference_csv(args.reference)
        if step_lengths:
            chosen = {s: b for s, b in reference.branches.items()
                      if any(abs(s - x) < 1e-6 for x in step_lengths)}
            if len(chosen) != len(step_lengths):
                raise CalibrationError(f'--step-lengths {args.step_lengths}: the reference '
                                       f'has {", ".join(f"{s:g}" for s in reference.branches)}')
            reference.branches = chosen
    for w in reference.warnings:
        say(f'warning: {w}')
    model = Model(config, reference)
    progress = Progress(args.max_evaluations, 'fitting')
    result = fit(model, args.max_evaluations, progress, terms)
    if not result.converged:
        say(f'the fit did not converge after {result.evaluations} evaluations '
            f'({result.message}); nothing written. Raise --max-evaluations or check the '
            'reference.')
        return 1
    before_curves = model.curves(result.before)
    after_curves = model.curves(result.values)
    res_before = residuals(reference, before_curves)
    res_after = residuals(reference, after_curves)
    before = figures_of_merit(model, result.before, before_curves)
    after = figures_of_merit(model, result.values, after_curves)
    poor = [f'{side.upper()} cliff off by {err * 1000:+.1f} mm at s = {s:g} m'
            for (s, side), err in res_after['cliff'].items() if abs(err) > 0.005]
    if _rms(res_after) > 10.0:
        poor.append(f'RMS φ residual {_rms(res_after):.1f} mrad')
    if poor:
        reference.warnings.append('the model cannot fit this reference closely: '
                                  + '; '.join(poor))
        say('warning: ' + reference.warnings[-1])
    calibrated = model.with_values(result.values)
    parent = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix='.calibrate-', dir=parent)
    try:
        command = 'ground-height-corrector calibrate ' + ' '.join(
            a for a in sys.argv[2:] if a) if sys.argv[1:2] == ['calibrate'] else \
            f'ground-height-corrector calibrate --reference {args.reference}'
        write_params(calibrated, os.path.join(tmp, 'calibrated.yaml'),
                     'ground_height_corrector parameters, calibrated to: '
                     f'{reference.source}\n(step lengths '
                     f'{", ".join(f"{s:g}" for s in reference.branches)} m). Written by\n'
                     'ground-height-corrector calibrate; report.md says how well it fits.\n'
                     'Use with --params-file (node) or --config (command line).')
        write_reference_csv(reference, os.path.join(tmp, 'reference.csv'))
        write_report(os.path.join(tmp, 'report.md'), result, reference, before, after,
                     res_before, res_after, command)
        plot(os.path.join(tmp, 'calibration.png'), reference, before_curves, after_curves,
             result, after)
        with open(os.path.join(tmp, 'fit.json'), 'w', encoding='utf-8') as stream:
            json.dump(_jsonable({'values': result.values, 'before': result.before,
                                 'terms': list(result.terms),
                                 'evaluations': result.evaluations,
                                 'fit_seconds': result.seconds,
                                 'total_seconds': time.perf_counter() - start,
                                 'cost': result.cost, 'cost_before': result.cost_before,
                                 'warnings': reference.warnings,
                                 'uncalibrated': before, 'calibrated': after}),
                      stream, indent=2)
        _publish(tmp, args.out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for line in report_table(before, after):
        print(line)
    print('fitted: ' + ', '.join(f'calibration.{k} = {result.values[k]:.4g}'
                                 for k in result.terms))
    print(f'wrote {os.path.join(args.out, "calibrated.yaml")}, report.md, calibration.png in '
          f'{time.perf_counter() - start:.1f} s')
    return 0


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
