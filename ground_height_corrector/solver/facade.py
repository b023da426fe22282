"""The solver: from a perceived height (μ, σ) to the height to plan with. No ROS.

A small facade over the K-curve cache (``curves``) and one room per answer path:
``periodic`` (eq. 5 on the flat-ground gait's cached K), ``look_ahead`` (from the
robot's state) and ``table_answer`` (from a precomputed K table). The node's
answer policy and the closed-loop evaluation talk to this class only.

Threading: ``solve`` and ``solve_from_state_plan`` simulate on the calling thread
plus the lane pool's helpers (one batch at a time), so the node calls them from its
worker thread only. ``fallback``, ``solve_cached`` and ``solve_table`` never
simulate and are safe from any thread.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import swing as swing_model
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.optimize import optimal_height
from ground_height_corrector.solver import swing_choice
from ground_height_corrector.solver.curves import CurveCache, KCurve, walking_key
from ground_height_corrector.solver.look_ahead import LookAhead
from ground_height_corrector.solver.periodic import PeriodicAnswer
from ground_height_corrector.solver.solution import Solution
from ground_height_corrector.solver.table_answer import TableAnswer


class Solver:
    """Eq. 5 and the look-ahead for a stream of estimates, over one K-curve cache."""

    def __init__(self, config, num_threads: int | None = None, warm_start: bool = True,
                 table=None, table_cliffs: bool | None = None):
        self.config = config
        threads = config.solver.num_threads if num_threads is None else num_threads
        self.num_threads = threads if threads > 0 else numba.config.NUMBA_NUM_THREADS
        self.cache = CurveCache(config, self.num_threads, table, warm_start)
        self.periodic = PeriodicAnswer(self.cache)
        self.look_ahead = LookAhead(self.periodic)
        self.tabled = TableAnswer(self.periodic, table, table_cliffs)

    # -- what the node, its diagnostics and the tools read ------------------------------
    table = property(lambda self: self.tabled.table, doc='The K table (None: none).')
    table_cliffs = property(lambda self: self.tabled.cliffs,
                            doc='Whether table answers interpolate the fall cliffs.')
    swing_heights = property(lambda self: self.cache.swing_heights,
                             doc='Candidate swing apexes [m] (empty: off).')
    grid_points = property(lambda self: self.cache.grid_points, doc='z̃ samples per curve.')
    cache_size = property(lambda self: self.cache.cache_size, doc='Curves kept per kind.')
    cache_hits = property(lambda self: self.cache.hits, doc='Answers from a cached curve.')
    cache_misses = property(lambda self: self.cache.misses, doc='Curves simulated.')
    extensions = property(lambda self: self.cache.extensions, doc='Curves grown outward.')
    state_rejections = property(lambda self: self.look_ahead.state_rejections,
                                doc='Why robot states were not used, counted.')
    plan_calm = property(lambda self: self.look_ahead.plan_calm,
                         doc='Look-aheads the risk gate answered periodically.')

    @property
    def _last_offset(self) -> dict:
        """The last offset answered per gait (an offline replay saves and restores it)."""
        return self.cache.last_offset

    @_last_offset.setter
    def _last_offset(self, value: dict) -> None:
        self.cache.last_offset = dict(value)

    def distribution(self, sigma: float):
        """Make the configured p for a perceived σ."""
        return self.cache.distribution(sigma)

    def half_width(self, sigma: float, distribution=None) -> float:
        """Return l for σ (or a given p): the width of p's support, clamped to the range."""
        return self.cache.half_width(sigma, distribution)

    def spacing(self, half_width: float) -> float:
        """Grid spacing giving ``grid_points`` samples on [−l, l]."""
        return self.cache.spacing(half_width)

    # -- start-up -----------------------------------------------------------------------
    def warm_up(self) -> float:
        """Compile (or load from cache) every kernel the periodic answer uses; seconds taken."""
        start = time.perf_counter()
        numba.set_num_threads(self.num_threads)
        scenario = Scenario(self.config)
        offsets = np.linspace(-0.01, 0.01, dyn.CHUNK + 1)
        scenario.batch(offsets, parallel=True)
        scenario.batch(offsets[:2], parallel=False)
        scenario.run(0.0)
        curve = self.cache.simulate(scenario, walking_key(self.config.walking),
                                    np.linspace(-0.01, 0.01, 5))
        optimal_height(0.0, self.distribution(0.001), curve.z, curve.k)
        if self.swing_heights:
            # On the warm-up Scenario, cached nowhere: the gaits the solver knows (and so
            # the Newton warm starts of new ones) stay those of the single-height solver.
            swing_model.SwingSurface(scenario, self.swing_heights).surface(
                np.linspace(-0.01, 0.01, 5), parallel=True, n_threads=self.num_threads)
        return time.perf_counter() - start

    def prepare(self) -> None:
        """Wake the batch's helper threads: a simulation follows soon (cheap, any thread)."""
        self.cache.prepare()

    # -- the cache ----------------------------------------------------------------------
    def scenario(self, walking) -> Scenario:
        """Return the (cached) Scenario of a walking-parameter set."""
        return self.cache.scenario(walking)

    def curve(self, walking, half_width: float, use_cache: bool = True, store: bool = True
              ) -> tuple[KCurve, int, str]:
        """K on ±half_width for ``walking``: (curve, points simulated now, source)."""
        return self.cache.curve(walking, half_width, use_cache, store)

    def store(self, curve: KCurve) -> None:
        """Cache ``curve`` for its walking parameters (the least recently used goes)."""
        self.cache.store(curve)

    def forget(self, key: tuple) -> None:
        """Drop the cached curve of a walking-parameter key (an offline replay's undo)."""
        self.cache.forget(key)

    def peek_curve(self, key: tuple) -> KCurve | None:
        """Return the cached curve of a walking-parameter key, leaving the LRU order alone."""
        return self.cache.peek(key)

    def _cached_curve(self, key: tuple) -> KCurve | None:
        return self.cache.cached(key)

    def commit(self, solution: Solution) -> None:
        """Store what ``solve(..., commit=False)`` computed: its curve and its offset.

        Lets an offline replay apply a solve's effect on the cache later than its start,
        where the node's worker finished it.
        """
        if solution.curve is not None:
            self.cache.store(solution.curve)
            self.cache.last_offset[solution.curve.walking] = solution.offset

    def swing_surface(self, curve: KCurve) -> swing_model.Surface | None:
        """Return the cached K surface on ``curve``'s grid, or None (never simulates)."""
        return self.cache.swing_surface(curve)

    def ensure_swing_surface(self, curve: KCurve) -> tuple[swing_model.Surface, int]:
        """Return the K surface on ``curve``'s grid and the lanes simulated now. Worker only."""
        return self.cache.ensure_swing_surface(curve)

    def choose_swing_at(self, distribution, offset: float, surface: swing_model.Surface,
                        curve: KCurve) -> tuple[float, float, float]:
        """(h, J, P_fall) minimising J(ẑ; h) + price with ẑ = μ + ``offset`` held fixed."""
        return swing_choice.choose_at(self.config, distribution, offset, surface, curve)

    # -- answers --------------------------------------------------------------------------
    def solve(self, mu: float, sigma: float, walking=None, use_cache: bool = True,
              commit: bool = True, distribution=None) -> Solution:
        """Answer periodically, simulating what the cache lacks (``PeriodicAnswer.solve``)."""
        return self.periodic.solve(mu, sigma, walking, use_cache, commit, distribution)

    def solve_cached(self, mu: float, sigma: float, walking=None,
                     distribution=None) -> Solution | None:
        """Answer periodically from a cached curve that covers p, or None. Never simulates."""
        return self.periodic.solve_cached(mu, sigma, walking, distribution)

    def solve_with(self, mu: float, sigma: float, curve: KCurve | None,
                   remember: bool = True, distribution=None) -> Solution | None:
        """Answer periodically from ``curve`` if it covers p, else None."""
        return self.periodic.solve_with(mu, sigma, curve, remember, distribution)

    def solve_table(self, mu: float, sigma: float, walking=None) -> Solution | None:
        """Answer from the K table (source 'table'), or None. Never simulates."""
        return self.tabled.solve(mu, sigma, walking)

    def fallback(self, mu: float, sigma: float, walking=None, distribution=None) -> Solution:
        """Best answer without simulating: cached curve, else μ + last offset, else μ."""
        return self.periodic.fallback(mu, sigma, walking, distribution)

    def state_predictor(self, walking=None, further_steps: int | None = None):
        """Return the (cached) state-aware predictor of a walking-parameter set."""
        return self.look_ahead.predictor(walking, further_steps)

    def validate_state(self, state: RobotState | None, walking=None, now: float | None = None,
                       max_age: float | None = None) -> str | None:
        """Why the look-ahead cannot start from ``state``, or None."""
        return self.look_ahead.validate_state(state, walking, now, max_age)

    def solve_from_state_plan(self, mu: float, sigma: float, walking=None,
                              state: RobotState | None = None, candidates=None,
                              nodes: int | None = None, now: float | None = None,
                              max_age: float | None = None, distribution=None,
                              gate: bool = True) -> Solution:
        """Answer with the look-ahead from ``state`` (``LookAhead.solve``). Worker thread only."""
        return self.look_ahead.solve(mu, sigma, walking, state, candidates, nodes, now,
                                     max_age, distribution, gate)

    def indicator_label(self) -> str:
        """Human-readable name of the configured K."""
        names = self.config.indicator.names
        if len(names) == 1:
            return names[0]
        return '+'.join(f'{w:g}*{n}' for n, w in zip(names, self.config.indicator.weights))


def cost_curve(config, offsets: np.ndarray, walking=None) -> tuple[np.ndarray, dict, dict]:
    """K, raw indicators and the ideal-contact reference over ``offsets`` (no cache)."""
    if walking is not None:
        config = config.replace(walking=walking)
    scenario = Scenario(config)
    raw = scenario.batch(offsets)
    k = ind.cost(raw, scenario.reference, config.indicator, 0.5 * config.robot.sole_length)
    return k, raw, scenario.reference
