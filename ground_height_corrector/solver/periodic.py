"""The periodic answer: eq. 5 on the cached K curve of the robot's flat-ground gait.

z_exp,opt = argmin_ẑ ∫ p(z) K(z − ẑ) dz (the paper's eq. 5), K simulated from the
periodic gait two steps before the changed ground (``Scenario``) and cached per
walking-parameter set (``CurveCache``). With swing heights on, the apex is chosen at
eq. 5's ẑ on the K surface (``swing_choice``). The answer every other path falls back
to: no robot state, a calm state (the look-ahead's gate), a table miss.
"""

from __future__ import annotations

import time

from ground_height_corrector.optimize import Optimum, optimal_height
from ground_height_corrector.solver import swing_choice
from ground_height_corrector.solver.curves import CurveCache, KCurve, walking_key
from ground_height_corrector.solver.solution import Solution


def passthrough(mu, sigma, start, source='mu', offset=0.0) -> Solution:
    """μ (+ ``offset``) with no K behind it: risk fields NaN."""
    return Solution(mu, sigma, mu + offset, offset, source, 0,
                    1e3 * (time.perf_counter() - start))


class PeriodicAnswer:
    """Eq. 5 for a stream of estimates on the cache's periodic K curves."""

    def __init__(self, cache: CurveCache):
        self.cache = cache
        self.config = cache.config

    def solve(self, mu: float, sigma: float, walking=None, use_cache: bool = True,
              commit: bool = True, distribution=None) -> Solution:
        """Full answer: simulate what the cache lacks, then eq. 5. Worker thread only.

        ``commit=False`` leaves the cache and the last offset unchanged (see
        ``Solver.commit``). ``distribution``: p of the error around μ to use instead of
        the configured family for σ (a learned sensor model's; σ then only decides a
        passthrough).
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return passthrough(mu, sigma, start)
        half_width = self.cache.half_width(sigma, distribution)
        curve, simulated, source = self.cache.curve(walking, half_width, use_cache,
                                                    store=commit)
        if self.cache.swing_heights and use_cache and commit:
            _surface, more = self.cache.ensure_swing_surface(curve)
            simulated += more
        return self.optimise(mu, sigma, curve, simulated, source, start, remember=commit,
                             distribution=distribution)

    def solve_cached(self, mu: float, sigma: float, walking=None,
                     distribution=None) -> Solution | None:
        """Answer from a cached curve that covers p, or None. Never simulates."""
        walking = self.config.walking if walking is None else walking
        solution = self.solve_with(mu, sigma, self.cache.cached(walking_key(walking)),
                                   distribution=distribution)
        if solution is not None and solution.source == 'cache':
            with self.cache.lock:
                self.cache.hits += 1
        return solution

    def solve_with(self, mu: float, sigma: float, curve: KCurve | None,
                   remember: bool = True, distribution=None) -> Solution | None:
        """Answer from ``curve`` if it covers p, else None (a passthrough below min_sigma)."""
        start = time.perf_counter()
        if not (sigma >= self.config.solver.min_sigma):
            return passthrough(mu, sigma, start)
        half_width = self.cache.half_width(sigma, distribution)
        if curve is None or not curve.covers(half_width, self.cache.spacing(half_width)):
            return None
        return self.optimise(mu, sigma, curve, 0, 'cache', start, remember=remember,
                             distribution=distribution)

    def fallback(self, mu: float, sigma: float, walking=None, distribution=None) -> Solution:
        """Best answer without simulating: cached curve, else μ + last offset, else μ."""
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        cached = self.solve_cached(mu, sigma, walking, distribution)
        if cached is not None:
            return cached
        last = self.cache.last_offset.get(walking_key(walking))
        if last is not None:
            return passthrough(mu, sigma, start, 'last_offset', last)
        return passthrough(mu, sigma, start)

    def optimise(self, mu, sigma, curve, simulated, source, start, remember=True,
                 distribution=None, search_step=None) -> Solution:
        """Eq. 5 on ``curve`` (and the swing apex at its ẑ, with swing heights on)."""
        distribution = self.cache.distribution(sigma) if distribution is None else distribution
        optimum = self.eq5(mu, distribution, curve, search_step)
        swing = {}
        z_exp, offset = optimum.z_exp, optimum.offset
        surface = self.cache.swing_surface(curve) if self.cache.swing_heights else None
        if surface is not None:
            h, cost, p_fall, offset = swing_choice.choose_at_optimum(
                self.config, distribution, optimum, surface)
            z_exp = mu + offset
            swing = {'swing_height': h, 'swing_expected_cost': cost,
                     'swing_fall_probability': p_fall}
        if remember:
            self.cache.last_offset[curve.walking] = offset
        return Solution(mu, sigma, z_exp, offset, source, simulated,
                        1e3 * (time.perf_counter() - start), curve, optimum, **swing)

    def eq5(self, mu: float, distribution, curve: KCurve, search_step=None) -> Optimum:
        """Eq. 5 on ``curve`` for p around μ.

        ``search_step``: see ``optimal_height`` (None: the curve's own step).
        """
        # A σ so large that p needs K beyond solver.max_half_width: the grid stops there,
        # where every run falls, and K is the fall cost further out too.
        clipped = distribution.width > self.config.solver.max_half_width
        indicator = self.config.indicator
        return optimal_height(mu, distribution, None, None, constant_outside=clipped,
                              fall_weight=indicator.fall_penalty,
                              prepared=curve.prepared(indicator.objective),
                              search_step=search_step)
