"""The fit: a coarse grid start, then Nelder–Mead over the chosen calibration terms."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np

from ground_height_corrector.calibrate.model import Model, objective
from ground_height_corrector.calibrate.terms import BOUNDS, FITTABLE, FITTED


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
