"""The table answer: eq. 5 on K interpolated from a precomputed K table, at once.

A ``KTable`` (``table.py``, built offline by ``table build``) holds K over a box of
gaits; a gait inside it is answered without simulating (source 'table'), so a new
footstep plan costs an interpolation instead of a solve. Outside it, or for a σ it
does not serve, None: the caller answers periodically.
"""

from __future__ import annotations

import time

from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.solver.curves import KCurve, walking_key
from ground_height_corrector.solver.periodic import passthrough, PeriodicAnswer
from ground_height_corrector.solver.solution import Solution


class TableAnswer:
    """Answers from a K table built for this model (``table.KTable``)."""

    def __init__(self, periodic: PeriodicAnswer, table, cliffs: bool | None = None):
        self.periodic = periodic
        self.config = periodic.config
        self.table = table
        # With cliffs, the table's fall cliffs are interpolated as positions
        # (KTable.curve). Default: cliffs for the risk-aware objective, whose optimum the
        # cliff positions set (measured: doc/table/interpolation.md), plain values for eq. 5.
        if cliffs is None:
            cliffs = self.config.indicator.objective == 'fall_probability'
        self.cliffs = cliffs

    def solve(self, mu: float, sigma: float, walking=None) -> Solution | None:
        """Answer from the K table's interpolated curve (source 'table'), or None.

        None when there is no table, the gait is outside it (or has another
        double-support ratio) or σ is outside the σ range it serves. Never
        simulates; safe from any thread.
        """
        start = time.perf_counter()
        table = self.table
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return passthrough(mu, sigma, start)
        key = walking_key(walking)
        values = dict(zip(WALKING_FIELDS, key))
        if table is None or not table.serves(sigma) or not table.contains(values):
            return None
        # The table's full z̃ resolution (at least the exact solve's): the fall cliffs
        # sit to within its spacing, not the coarser one of a wide-σ exact grid.
        cache = self.periodic.cache
        half_width = cache.half_width(sigma)
        part = table.subgrid(half_width, table.spacing)
        if part is None:
            return None
        k, fell = table.answer_curve(values, self.config.indicator.objective, self.cliffs)
        curve = KCurve(key, table.z[part], k[part], {}, {}, fell[part])
        # Searched and integrated at the exact solve's own spacing for σ: four times
        # fewer K evaluations at σ = 10 mm than the fine grid's, the cliffs still fine.
        return self.periodic.optimise(mu, sigma, curve, 0, 'table', start,
                                      search_step=cache.spacing(half_width))
