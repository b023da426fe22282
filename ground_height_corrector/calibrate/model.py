"""The reduced model on a reference's grids, and how far it is from the reference.

Its curves, the residuals, the fit's objective and the figures of merit the fit and
the report share with ``validate``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.calibrate.reference import cliffs, Reference
from ground_height_corrector.model.scenario import Scenario

PHI_SCALE = 0.005      # [rad] one unit of φ residual
CLIFF_SCALE = 0.001    # [m] one unit of cliff error
CLIFF_STEP = 0.00025   # [m] reduced-model grid that locates its cliffs
CLIFF_MARGIN = 0.015   # [m] that grid extends this far beyond the reference's range
SIGMAS = (0.005, 0.01, 0.02)
SLOPE_SCALE = 0.05     # [-] one unit of log slope-ratio error (5 %)
OFFSET_SCALE = 0.00025  # [m] one unit of eq.-5 offset error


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


def rms(res):
    """RMS φ residual [mrad] of a ``residuals`` result (NaN without reference points)."""
    phi = res['phi']
    return float(np.sqrt(np.mean(phi * phi))) * PHI_SCALE * 1000 if phi.size else math.nan
