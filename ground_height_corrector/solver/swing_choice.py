"""The swing apex chosen with the planned height: least J(ẑ; h) + its price, on a K surface.

The price is what the model cannot see (energy, joint speed, time, kinematic limits):
``solver.swing_cost`` in J's units per centimetre of apex away from the nominal
``walking.swing_height`` h₀, chosen in the swing-height study (doc/swing_height). The
height ẑ stays eq. 5's (or the look-ahead's): choosing (ẑ, h) jointly lost that study.
"""

from __future__ import annotations

from ground_height_corrector.model import swing as swing_model
from ground_height_corrector.optimize import objective_at, Optimum, prepare_curve
from ground_height_corrector.solver.curves import KCurve


def surface_row(surface: swing_model.Surface, row: int, objective: str):
    """``prepare_curve`` of one candidate row of ``surface`` (made once, kept on it)."""
    key = (row, objective)
    prepared = surface.prepared.get(key)
    if prepared is None:
        prepared = prepare_curve(surface.z, surface.k[row], surface.fell[row], objective)
        surface.prepared[key] = prepared
    return prepared


def cheapest(surface: swing_model.Surface, swing_cost: float, row) -> tuple:
    """(h, J, P_fall, offset) of the candidate of least J + price; ties keep h₀.

    ``row(i)`` gives (J, P_fall, offset) of candidate row i.
    """
    h0 = surface.heights[surface.nominal]
    best = None
    for i, h in enumerate(surface.heights):
        cost, p_fall, offset = row(i)
        total = cost + swing_cost * abs(h - h0) / 0.01
        rank = (total, i != surface.nominal, h)
        if best is None or rank < best[0]:
            best = (rank, float(h), cost, p_fall, offset)
    return best[1:]


def choose_at_optimum(config, distribution, optimum: Optimum, surface: swing_model.Surface
                      ) -> tuple:
    """(h, J, P_fall, offset): the apex for eq. 5's ẑ, which stays the nominal curve's."""
    indicator = config.indicator

    def row(i):
        if i == surface.nominal:
            return optimum.cost, optimum.fall_probability, optimum.offset
        prepared = surface_row(surface, i, indicator.objective)
        return (*objective_at(distribution, prepared, optimum.offset,
                              indicator.fall_penalty), optimum.offset)
    return cheapest(surface, config.solver.swing_cost, row)


def choose_at(config, distribution, offset: float, surface: swing_model.Surface,
              curve: KCurve) -> tuple[float, float, float]:
    """(h, J, P_fall) minimising J(ẑ; h) + price with ẑ = μ + ``offset`` held fixed.

    For an ẑ that eq. 5 on ``curve`` did not choose (the look-ahead's): every row, the
    nominal one included, is evaluated at that offset. Ties keep h₀.
    """
    indicator = config.indicator

    def row(i):
        prepared = (curve.prepared(indicator.objective) if i == surface.nominal
                    else surface_row(surface, i, indicator.objective))
        return (*objective_at(distribution, prepared, offset, indicator.fall_penalty), offset)
    return cheapest(surface, config.solver.swing_cost, row)[:3]
