"""Stability indicators of a run and the cost K(z̃) built from them (paper Sec. IV).

Raw indicators come straight from the kernel accumulators (dynamics.record), so
the batch, the single traced run and the multibody validation all share one
definition. Cost indicators are the non-negative, "convex with a minimum at
z̃ = 0" forms the paper proposes; K is their weighted, normalised sum, and a run
that falls costs ``fall_penalty``.
"""

from __future__ import annotations

import numpy as np

from ground_height_corrector.model import dynamics as dyn

# Raw per-run indicators (SI units) and the accumulator row each one is read from.
RAW_INDICATORS = {
    'phi_max': dyn.A_PHI_MAX,          # [rad] max φ_FoR over the run (forward tilt)
    'phi_min': dyn.A_PHI_MIN,          # [rad] min φ_FoR (backward tilt)
    'phi_con1': dyn.A_CON1,            # [rad] φ at the first contact on the changed ground
    'phi_con2': dyn.A_CON2,            # [rad] φ at the second contact on the changed ground
    'L0_min': dyn.A_L0_MIN,            # [kg m^2/s] min angular momentum about the ground point
    'L0_max': dyn.A_L0_MAX,            # [kg m^2/s] max angular momentum
    't_sat': dyn.A_TSAT,               # [s] time T_stab is saturated
    'cop_margin_min': dyn.A_COP_MIN,   # [m] min distance of the CoP to the sole edge
    'tstab_min': dyn.A_T_MIN,          # [N m] min T_stab (rejected by the paper)
    'tstab_max': dyn.A_T_MAX,          # [N m] max T_stab (rejected by the paper)
    'fell': dyn.A_FELL,                # [0/1]
    'fall_reason': dyn.A_REASON,       # code into dynamics.FALL_REASONS
    'fall_time': dyn.A_FALL_TIME,      # [s] NaN when the run did not fall
}


# The paper's cost (Sec. V): K = max|φ| / 0.2 rad, a fall costing 1, minimised by eq. 5.
# The paper reproduction (``analyze``) and the multibody comparison use it whatever the
# configured cost is; the shipped default prices falls higher (doc/evaluation/README.md,
# "Choosing the cost").
PAPER_COST = {'objective': 'expected_cost', 'names': ('abs_phi_max',), 'weights': (1.0,),
              'scales': (0.2,), 'fall_penalty': 1.0}


class FallOutcome:
    """Mixin for a run result with an ``indicators`` dict: did it fall, and why."""

    indicators: dict

    @property
    def fell(self) -> bool:
        """True if the run ended in a fall."""
        return bool(self.indicators['fell'])

    @property
    def fall_reason(self) -> str:
        """'none', 'tilt', 'toe_stub' or 'diverged'."""
        return dyn.FALL_REASONS[int(self.indicators['fall_reason'])]


def raw_indicators(acc: np.ndarray) -> dict[str, np.ndarray]:
    """Named raw indicators (arrays over lanes) of an accumulator array, plus abs_phi_max."""
    out = {name: acc[row].copy() for name, row in RAW_INDICATORS.items()}
    out['abs_phi_max'] = np.maximum(out['phi_max'], -out['phi_min'])
    return out


def _deviation(values, ref):
    return np.abs(values - ref)


# Cost indicators: name -> (function(raw, reference_raw, half_sole) -> array, unit).
COST_INDICATORS = {
    'abs_phi_max': (lambda r, ref, hs: r['abs_phi_max'], 'rad'),
    'phi_range': (lambda r, ref, hs: r['phi_max'] - r['phi_min'], 'rad'),
    'neg_phi_min': (lambda r, ref, hs: -r['phi_min'], 'rad'),
    'pos_phi_max': (lambda r, ref, hs: r['phi_max'], 'rad'),
    'abs_phi_con1': (lambda r, ref, hs: np.abs(r['phi_con1']), 'rad'),
    'abs_phi_con2': (lambda r, ref, hs: np.abs(r['phi_con2']), 'rad'),
    'L0_min_drop': (lambda r, ref, hs: _deviation(r['L0_min'], ref['L0_min']), 'kg m^2/s'),
    't_sat': (lambda r, ref, hs: r['t_sat'], 's'),
    'cop_margin_loss': (lambda r, ref, hs: np.maximum(
        0.0, ref['cop_margin_min'] - r['cop_margin_min']), 'm'),
}


def cost_and_falls(raw: dict[str, np.ndarray], reference: dict[str, np.ndarray],
                   indicator_params, half_sole: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, fell) over lanes: K = Σ w_i I_i / scale_i, ``fall_penalty`` where the run fell.

    ``reference`` is the raw indicator set of the ideal-contact run (z̃ = 0).
    Non-finite values (an event that never happened) count as a fall; ``fell`` is
    that mask, the one the fall probability of the risk-aware objective integrates.
    """
    total = np.zeros_like(raw['fell'])
    for name, weight, scale in zip(indicator_params.names, indicator_params.weights,
                                   indicator_params.scales):
        fn, _unit = COST_INDICATORS[name]
        total = total + float(weight) * fn(raw, reference, half_sole) / float(scale)
    fell = (raw['fell'] > 0) | ~np.isfinite(total)
    return np.where(fell, indicator_params.fall_penalty, total), fell


def cost(raw: dict[str, np.ndarray], reference: dict[str, np.ndarray], indicator_params,
         half_sole: float) -> np.ndarray:
    """K over lanes (see ``cost_and_falls``)."""
    return cost_and_falls(raw, reference, indicator_params, half_sole)[0]
