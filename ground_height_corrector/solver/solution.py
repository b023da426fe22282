"""One answer of the solver: the height to plan with, how it was obtained, its risk."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from ground_height_corrector.optimize import Optimum
from ground_height_corrector.solver.curves import KCurve


@dataclasses.dataclass(frozen=True)
class Solution:
    """One answer: the expected ground height to plan with, how it was obtained, its risk.

    The risk fields are what the model predicts for this answer (NaN when no K
    curve was used: σ below ``solver.min_sigma``, a fallback to μ or the last
    offset): ``expected_cost`` J at z_exp and ``expected_cost_at_mu`` J at μ, in
    the configured objective's units (``indicator.objective``), and
    ``fall_probability`` / ``fall_probability_at_mu``, the fraction of p whose
    error z̃ lands beyond the model's fall cliffs when planning at z_exp / at μ.
    """

    mu: float
    sigma: float
    z_exp: float
    offset: float
    source: str            # 'simulated', 'extended', 'cache', 'table', 'last_offset', 'mu',
    #                        'state_plan' (the look-ahead), 'gait_falls'
    simulated: int         # z̃ points simulated for this answer
    compute_ms: float      # wall time of this answer (simulation + optimisation)
    curve: KCurve | None = None
    optimum: Optimum | None = None
    state_rejected: str | None = None   # why a given robot state was not used (validate)
    # The swing height chosen with z_exp (solver.swing_heights; NaN when off or unknown)
    # and the model's J and P_fall at (z_exp, swing_height).
    swing_height: float = math.nan
    swing_expected_cost: float = math.nan
    swing_fall_probability: float = math.nan

    @property
    def expected_cost(self) -> float:
        """J at z_exp (and at swing_height when one was chosen; NaN without a K curve)."""
        if math.isfinite(self.swing_height):
            return self.swing_expected_cost
        return self.optimum.cost if self.optimum is not None else math.nan

    @property
    def expected_cost_at_mu(self) -> float:
        """J at μ: the expected cost of trusting the perception (NaN without a K curve)."""
        return self.optimum.cost_at_mu if self.optimum is not None else math.nan

    @property
    def fall_probability(self) -> float:
        """Predicted P_fall planning at z_exp (and swing_height if chosen; NaN without K)."""
        if math.isfinite(self.swing_height):
            return self.swing_fall_probability
        return self.optimum.fall_probability if self.optimum is not None else math.nan

    @property
    def fall_probability_at_mu(self) -> float:
        """Predicted probability of a fall when planning at μ (NaN without a K curve)."""
        return self.optimum.fall_probability_at_mu if self.optimum is not None else math.nan

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (risk fields null without a K curve).

        With swing heights on, also ``swing_height`` [m] (null if none was chosen).
        """
        risk = {name: getattr(self, name) for name in RISK_FIELDS}
        if math.isfinite(self.swing_height):
            risk['swing_height'] = self.swing_height
        return {'mu': self.mu, 'sigma': self.sigma, 'z_exp': self.z_exp, 'offset': self.offset,
                'source': self.source, 'grid': self.simulated,
                'compute_ms': self.compute_ms,
                **{k: (v if math.isfinite(v) else None) for k, v in risk.items()}}


RISK_FIELDS = ('expected_cost', 'expected_cost_at_mu', 'fall_probability',
               'fall_probability_at_mu')
