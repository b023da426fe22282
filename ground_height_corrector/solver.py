"""From a perceived height (μ, σ) to z_exp,opt: K-curve cache, batching, fallbacks. No ROS.

A solve needs K(z̃) on [−l, l] for the current walking and model parameters.
Simulating it (``Scenario`` + one batch) is the expensive part; the curve only
depends on the walking/model parameters and the grid, not on μ or σ, so it is
cached per walking-parameter set: an estimate with unchanged walking parameters
costs one eq.-5 optimisation. A larger σ than any cached curve covers extends the
grid outward at the same spacing (only the new points are simulated).

From a robot state (``solve_from_state``) the K curve is simulated for every
estimate (the state changes every step, so it is never cached); an invalid or
missing state gets the periodic answer, with the reason counted. Without a state,
``solve_ensemble`` uses K averaged over start-of-step states the model is in when
walking with a sensor of that σ, cached per walking-parameter set and σ band.
``solve_walked`` needs no K: the walked offsets (``model.walked``, built offline)
give μ + the offset that cost least when the model walked every step with it.

Threading: ``solve`` simulates on the calling thread plus the lane pool's
helpers (one batch at a time; a second caller waits for the first), so the node
calls it from its worker thread only. ``fallback`` and ``solve_cached`` never
simulate and are safe from any thread.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
from typing import Any

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import lanes
from ground_height_corrector.model import robot_state
from ground_height_corrector.model import state_aware
from ground_height_corrector.model import swing as swing_model
from ground_height_corrector.model import walked
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.optimize import (Optimum, PreparedCurve, make_distribution,
                                              objective_at, optimal_height, prepare_curve,
                                              quantile_nodes, refined_offset)

# A known gait warm-starts the periodic-state Newton of a new one if every walking field
# is within this distance (same order as WALKING_FIELDS): close enough for 1-2 Newton steps.
WARM_START_RANGE = (0.05, 0.1, 0.01, 0.05)
PERIODIC_STATES_KEPT = 64
WARM_START_FIT = 8           # known gaits of the affine fit of the periodic state

# Ensemble K: σ bands of this ratio, states per band, chain length that samples them.
ENSEMBLE_BAND_RATIO = 1.25
ENSEMBLE_STATES = 16
ENSEMBLE_CHAIN_STEPS = 400
# A z̃ of the ensemble K counts as a fall (the fall mask of eq. 5's P_fall) if more than this
# share of its states fall there. Half, not "any": with any, one tail state of the 16 marks
# nearly the whole grid, the predicted P_fall is ~0.8 and the answer ~μ (tuning seeds
# 1000-1029, shipped objective: hard +4.2 % falls vs baseline with any, -8.6 % with half;
# default -17 % both, mean max|φ| -1.5 % vs -0.5 %).
ENSEMBLE_FALL_SHARE = 0.5


def walking_key(walking) -> tuple:
    """Hashable identity of a walking-parameter set (a WalkingParams or a mapping)."""
    if isinstance(walking, dict):
        return tuple(float(walking[f]) for f in WALKING_FIELDS)
    return tuple(float(getattr(walking, f)) for f in WALKING_FIELDS)


@dataclasses.dataclass(frozen=True)
class KCurve:
    """K(z̃) on a uniform grid for one walking-parameter set (immutable)."""

    walking: tuple
    z: np.ndarray                       # uniform z̃ grid [m], ascending
    k: np.ndarray                       # K(z̃)
    raw: dict                           # raw indicators per grid point
    reference: dict                     # raw indicators of the ideal-contact run
    fell: np.ndarray | None = None      # fall mask per grid point (None: from raw['fell'])
    # prepare_curve() per objective, made on first use (every cached answer reuses it).
    _prepared: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                        compare=False)

    def prepared(self, objective: str) -> PreparedCurve:
        """Return what eq. 5 needs of this curve under ``objective`` (memoised)."""
        prepared = self._prepared.get(objective)
        if prepared is None:
            prepared = prepare_curve(self.z, self.k, self.falls, objective)
            self._prepared[objective] = prepared
        return prepared

    @property
    def falls(self) -> np.ndarray:
        """Fall mask per grid point: the one K was built with, else the kernel's falls."""
        if self.fell is not None:
            return self.fell
        if 'fell' in self.raw:
            return np.asarray(self.raw['fell']) > 0
        return np.zeros(self.z.size, dtype=bool)

    @property
    def spacing(self) -> float:
        """Grid spacing [m]."""
        return float(self.z[1] - self.z[0])

    @property
    def half_width(self) -> float:
        """Smallest |end| of the grid [m]: K is known on [−half_width, half_width]."""
        return float(min(-self.z[0], self.z[-1]))

    def covers(self, half_width: float, spacing: float) -> bool:
        """Tell whether this curve spans ±half_width at least as finely as 2 × spacing."""
        return (self.half_width >= half_width * (1.0 - 1e-9)
                and self.spacing <= 2.0 * spacing * (1.0 + 1e-9))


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
    #                        'state', 'ensemble', 'walked'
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


class Solver:
    """Eq. 5 for a stream of estimates, with a K-curve cache per walking-parameter set."""

    def __init__(self, config, num_threads: int | None = None, warm_start: bool = True,
                 table=None, table_cliffs: bool | None = None, walked_table=None):
        self.config = config
        # Walked offsets (model/walked.py) for solve_walked: given, or solver.walked_file
        # (a file that cannot be used raises WalkedError here, at start).
        if walked_table is None and config.solver.walked_file:
            walked_table = walked.load(config.solver.walked_file, config)
        self.walked_table = walked_table
        # A KTable (table.py) built for this model, answering gaits inside it at once
        # (with table_cliffs, its fall cliffs interpolated as positions: KTable.curve).
        # Default: cliffs for the risk-aware objective, whose optimum the cliff positions
        # set (measured: doc/table/interpolation.md), plain values for eq. 5.
        self.table = table
        if table_cliffs is None:
            table_cliffs = config.indicator.objective == 'fall_probability'
        self.table_cliffs = table_cliffs
        # Periodic states of the gaits seen (small, kept longer than the Scenarios): a
        # new gait's Newton starts from the nearest one's (see PeriodicOrbit).
        self.warm_start = warm_start
        self._periodic: collections.OrderedDict[tuple, np.ndarray] = collections.OrderedDict()
        sol = config.solver
        self.grid_points = sol.grid_points
        threads = sol.num_threads if num_threads is None else num_threads
        self.num_threads = threads if threads > 0 else numba.config.NUMBA_NUM_THREADS
        self._curves: collections.OrderedDict[tuple, KCurve] = collections.OrderedDict()
        self._scenarios: collections.OrderedDict[tuple, Scenario] = collections.OrderedDict()
        self._last_offset: dict[tuple, float] = {}
        self._lock = threading.Lock()
        self.cache_size = config.node.cache_size
        self.cache_hits = 0
        self.cache_misses = 0
        self.extensions = 0
        self.half_sole = 0.5 * config.robot.sole_length
        self.further_steps = state_aware.DEFAULT_FURTHER_STEPS
        self._predictors: collections.OrderedDict[tuple, state_aware.StatePredictor] = (
            collections.OrderedDict())
        self._ensembles: collections.OrderedDict[tuple, KCurve] = collections.OrderedDict()
        self.state_rejections: collections.Counter = collections.Counter()
        self.plan_calm = 0      # look-aheads answered periodically (solver.plan_min_risk)
        # Swing heights chosen with the ground height (model/swing.py): the candidates,
        # a SwingSurface (tables, prefixes) per gait and a K surface per gait.
        self.swing_heights = tuple(float(h) for h in sol.swing_heights)
        self._swing_builders: collections.OrderedDict[tuple, swing_model.SwingSurface] = (
            collections.OrderedDict())
        self._surfaces: collections.OrderedDict[tuple, swing_model.Surface] = (
            collections.OrderedDict())

    # -- sizing -----------------------------------------------------------------------
    def distribution(self, sigma: float):
        """Make the configured p for a perceived σ."""
        return make_distribution(self.config.solver.distribution, sigma,
                                 self.config.solver.n_sigma)

    def half_width(self, sigma: float, distribution=None) -> float:
        """Return l for σ (or a given p): the width of p's support, clamped to the range."""
        sol = self.config.solver
        distribution = self.distribution(sigma) if distribution is None else distribution
        return float(np.clip(distribution.width, sol.min_half_width, sol.max_half_width))

    def spacing(self, half_width: float) -> float:
        """Grid spacing giving ``grid_points`` samples on [−l, l]."""
        return 2.0 * half_width / (self.grid_points - 1)

    # -- simulation ---------------------------------------------------------------------
    def warm_up(self) -> float:
        """Compile (or load from cache) every kernel the solver and node use; seconds taken."""
        start = time.perf_counter()
        numba.set_num_threads(self.num_threads)
        scenario = Scenario(self.config)
        offsets = np.linspace(-0.01, 0.01, dyn.CHUNK + 1)
        scenario.batch(offsets, parallel=True)
        scenario.batch(offsets[:2], parallel=False)
        scenario.run(0.0)
        curve = self._simulate(scenario, walking_key(self.config.walking),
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
        lanes.pool().prepare(self.num_threads)

    def scenario(self, walking) -> Scenario:
        """Return the (cached) Scenario of a walking-parameter set."""
        key = walking_key(walking)
        with self._lock:
            scenario = self._scenarios.get(key)
            if scenario is not None:
                self._scenarios.move_to_end(key)
                return scenario
        scenario = self._new_scenario(key)
        with self._lock:
            self._scenarios[key] = scenario
            while len(self._scenarios) > self.cache_size:
                self._scenarios.popitem(last=False)
        return scenario

    def _new_scenario(self, key: tuple) -> Scenario:
        """Build the Scenario of a gait, its Newton warm-started from the nearest gait seen."""
        config = self.config.with_walking(dict(zip(WALKING_FIELDS, key)))
        scenario = Scenario(config, warm_start=self.nearest_periodic_state(key))
        with self._lock:
            self._periodic[key] = scenario.initial_state
            self._periodic.move_to_end(key)
            while len(self._periodic) > PERIODIC_STATES_KEPT:
                self._periodic.popitem(last=False)
        return scenario

    def nearest_periodic_state(self, key: tuple) -> np.ndarray | None:
        """Best guess of a new gait's periodic state from the gaits seen, or None.

        Only gaits within WARM_START_RANGE count. With enough of them, an affine fit of
        the periodic state over the walking fields (least squares on the nearest
        ones) predicts it to second order, so the Newton usually needs one step;
        otherwise the nearest gait's state (first order, two steps).
        """
        if not self.warm_start:
            return None
        with self._lock:
            if not self._periodic:
                known_keys = states = np.empty((0, 4))
            else:
                known_keys = np.array(list(self._periodic.keys()))
                states = np.array(list(self._periodic.values()))
        scale = np.asarray(WARM_START_RANGE)
        offsets = (known_keys - np.asarray(key)) / scale
        distance = np.max(np.abs(offsets), axis=1) if len(offsets) else np.empty(0)
        order = np.argsort(distance, kind='stable')
        near = order[distance[order] <= 1.0][:WARM_START_FIT]
        if near.size == 0:
            table = self.table
            walking = dict(zip(WALKING_FIELDS, key))
            return table.periodic_state(walking) if table and table.contains(walking) else None
        if near.size < WARM_START_FIT:
            return states[near[0]]
        varying = offsets[near][:, np.ptp(offsets[near], axis=0) > 0.0]   # drop fixed fields
        design = np.hstack([np.ones((near.size, 1)), varying])
        coef, _, rank, _ = np.linalg.lstsq(design, states[near], rcond=None)
        return coef[0] if rank == design.shape[1] else states[near[0]]

    def _simulate(self, scenario: Scenario, key: tuple, z: np.ndarray) -> KCurve:
        numba.set_num_threads(self.num_threads)
        k, fell, raw = scenario.cost_and_falls(z, parallel=True)
        return KCurve(key, z, k, raw, scenario.reference, fell)

    @staticmethod
    def _extension_counts(curve: KCurve, half_width: float) -> tuple[int, int]:
        h = curve.spacing
        return (max(0, int(math.ceil((half_width + curve.z[0]) / h - 1e-9))),
                max(0, int(math.ceil((half_width - curve.z[-1]) / h - 1e-9))))

    def _extension_size(self, curve: KCurve, half_width: float) -> int:
        """Points an extension to ±half_width simulates (inf if the grid is too coarse)."""
        if curve.spacing > 2.0 * self.spacing(half_width) * (1.0 + 1e-9):
            return np.iinfo(np.int64).max
        return sum(self._extension_counts(curve, half_width))

    def _extend(self, scenario: Scenario, curve: KCurve, half_width: float) -> tuple[KCurve, int]:
        """Grow ``curve`` outward at its spacing until it spans ±half_width.

        Used when that simulates fewer points than a fresh grid would.
        """
        h = curve.spacing
        n_left, n_right = self._extension_counts(curve, half_width)
        left = curve.z[0] - h * np.arange(n_left, 0, -1)
        right = curve.z[-1] + h * np.arange(1, n_right + 1)
        new_z = np.concatenate([left, right])
        part = self._simulate(scenario, curve.walking, new_z)
        z = np.concatenate([left, curve.z, right])
        k = np.concatenate([part.k[:n_left], curve.k, part.k[n_left:]])
        raw = {name: np.concatenate([part.raw[name][:n_left], curve.raw[name],
                                     part.raw[name][n_left:]]) for name in curve.raw}
        fell = np.concatenate([part.falls[:n_left], curve.falls, part.falls[n_left:]])
        return KCurve(curve.walking, z, k, raw, curve.reference, fell), new_z.size

    def curve(self, walking, half_width: float, use_cache: bool = True, store: bool = True
              ) -> tuple[KCurve, int, str]:
        """K on ±half_width for ``walking``: (curve, points simulated now, source).

        ``store=False`` reads the cache but leaves it as it was (see :meth:`commit`).
        """
        key = walking_key(walking)
        spacing = self.spacing(half_width)
        cached = self._cached_curve(key) if use_cache else None
        if cached is not None and cached.covers(half_width, spacing):
            with self._lock:
                self.cache_hits += 1
            return cached, 0, 'cache'
        with self._lock:
            self.cache_misses += 1
        self.prepare()              # the helpers wake while the Scenario is built
        scenario = self.scenario(walking) if use_cache else self._new_scenario(key)
        if cached is not None and self._extension_size(cached, half_width) < self.grid_points:
            curve, simulated = self._extend(scenario, cached, half_width)
            source = 'extended'
            self.extensions += 1
        else:
            z = np.linspace(-half_width, half_width, self.grid_points)
            if self.swing_heights and use_cache and store:
                curve, simulated = self._simulate_with_swing(scenario, key, z)
            else:
                curve, simulated = self._simulate(scenario, key, z), z.size
            source = 'simulated'
        if use_cache and store:
            self.store(curve)
        return curve, simulated, source

    # -- swing heights --------------------------------------------------------------------
    def swing_builder(self, key: tuple) -> swing_model.SwingSurface:
        """Return the (cached) candidate tables and prefixes of a gait."""
        with self._lock:
            builder = self._swing_builders.get(key)
        if builder is None:
            builder = swing_model.SwingSurface(self.scenario(dict(zip(WALKING_FIELDS, key))),
                                               self.swing_heights)
            self._remember(self._swing_builders, key, builder)
        return builder

    def _simulate_with_swing(self, scenario: Scenario, key: tuple, z: np.ndarray
                             ) -> tuple[KCurve, int]:
        """Simulate the nominal curve and the K surface of the candidates, in one batch."""
        numba.set_num_threads(self.num_threads)
        surface, raw = self.swing_builder(key).surface(z, n_threads=self.num_threads)
        i = surface.nominal
        curve = KCurve(key, z, surface.k[i], raw, scenario.reference, surface.fell[i])
        self._remember(self._surfaces, key, dataclasses.replace(surface, z=curve.z))
        return curve, surface.simulated

    def swing_surface(self, curve: KCurve) -> swing_model.Surface | None:
        """Return the cached K surface on ``curve``'s grid, or None (never simulates)."""
        with self._lock:
            surface = self._surfaces.get(curve.walking)
        if surface is None or surface.z is not curve.z:
            return None
        return surface

    def ensure_swing_surface(self, curve: KCurve) -> tuple[swing_model.Surface, int]:
        """Return the K surface on ``curve``'s grid and the lanes simulated now. Worker only."""
        surface = self.swing_surface(curve)
        if surface is not None:
            return surface, 0
        numba.set_num_threads(self.num_threads)
        self.prepare()
        nominal = (curve.k, curve.falls, np.asarray(curve.raw.get(
            'fall_reason', np.zeros(curve.z.size))))
        surface, _ = self.swing_builder(curve.walking).surface(
            curve.z, nominal_curve=nominal, n_threads=self.num_threads)
        surface = dataclasses.replace(surface, z=curve.z)
        self._remember(self._surfaces, curve.walking, surface)
        return surface, surface.simulated

    def choose_swing(self, distribution, optimum: Optimum, surface: swing_model.Surface,
                     curve: KCurve, clipped: bool):
        """(h, J, P_fall, offset) minimising J + cost(h) (``solver.swing_height_mode``).

        plan: ẑ stays the nominal eq.-5 answer and only h is chosen; joint: the argmin
        over (ẑ, h). cost(h) = swing_cost · |h − h₀| / 1 cm (J's units). Ties keep h₀.
        """
        indicator = self.config.indicator
        joint = self.config.solver.swing_height_mode == 'joint'

        def row(i):
            if i == surface.nominal:
                return optimum.cost, optimum.fall_probability, optimum.offset
            prepared = self._surface_row(surface, i, indicator.objective)
            if joint:
                o = optimal_height(0.0, distribution, None, None, constant_outside=clipped,
                                   fall_weight=indicator.fall_penalty, prepared=prepared)
                return o.cost, o.fall_probability, o.offset
            return (*objective_at(distribution, prepared, optimum.offset,
                                  indicator.fall_penalty), optimum.offset)
        return self._cheapest_swing(surface, row)

    def choose_swing_at(self, distribution, offset: float, surface: swing_model.Surface,
                        curve: KCurve) -> tuple[float, float, float]:
        """(h, J, P_fall) minimising J(ẑ; h) + cost(h) with ẑ = μ + ``offset`` held fixed.

        Plan mode at an ẑ that eq. 5 on ``curve`` did not choose (the look-ahead's): every
        row, the nominal one included, is evaluated at that offset. Ties keep h₀.
        """
        indicator = self.config.indicator

        def row(i):
            prepared = (curve.prepared(indicator.objective) if i == surface.nominal
                        else self._surface_row(surface, i, indicator.objective))
            return (*objective_at(distribution, prepared, offset, indicator.fall_penalty),
                    offset)
        return self._cheapest_swing(surface, row)[:3]

    def _cheapest_swing(self, surface: swing_model.Surface, row) -> tuple:
        """(h, J, P_fall, offset) of the candidate of least J + price; ties keep h₀.

        ``row(i)`` gives (J, P_fall, offset) of candidate row i.
        """
        h0 = surface.heights[surface.nominal]
        best = None
        for i, h in enumerate(surface.heights):
            cost, p_fall, offset = row(i)
            total = cost + self.config.solver.swing_cost * abs(h - h0) / 0.01
            rank = (total, i != surface.nominal, h)
            if best is None or rank < best[0]:
                best = (rank, float(h), cost, p_fall, offset)
        return best[1:]

    @staticmethod
    def _surface_row(surface: swing_model.Surface, row: int, objective: str):
        """``prepare_curve`` of one candidate row of ``surface`` (made once, kept on it)."""
        key = (row, objective)
        prepared = surface.prepared.get(key)
        if prepared is None:
            prepared = prepare_curve(surface.z, surface.k[row], surface.fell[row], objective)
            surface.prepared[key] = prepared
        return prepared

    def store(self, curve: KCurve) -> None:
        """Cache ``curve`` for its walking parameters (the least recently used goes)."""
        with self._lock:
            self._curves[curve.walking] = curve
            self._curves.move_to_end(curve.walking)
            while len(self._curves) > self.cache_size:
                self._curves.popitem(last=False)

    def forget(self, key: tuple) -> None:
        """Drop the cached curve of a walking-parameter key (an offline replay's undo)."""
        with self._lock:
            self._curves.pop(key, None)

    def commit(self, solution: Solution) -> None:
        """Store what ``solve(..., commit=False)`` computed: its curve and its offset.

        Lets an offline replay apply a solve's effect on the cache later than its start,
        where the node's worker finished it.
        """
        if solution.curve is not None:
            self.store(solution.curve)
            self._last_offset[solution.curve.walking] = solution.offset

    def peek_curve(self, key: tuple) -> KCurve | None:
        """Return the cached curve of a walking-parameter key, leaving the LRU order alone."""
        with self._lock:
            return self._curves.get(key)

    def _cached_curve(self, key: tuple) -> KCurve | None:
        with self._lock:
            curve = self._curves.get(key)
            if curve is not None:
                self._curves.move_to_end(key)
            return curve

    # -- answers --------------------------------------------------------------------------
    def _passthrough(self, mu, sigma, start, source='mu', offset=0.0):
        return Solution(mu, sigma, mu + offset, offset, source, 0,
                        1e3 * (time.perf_counter() - start))

    def solve(self, mu: float, sigma: float, walking=None, use_cache: bool = True,
              commit: bool = True, distribution=None) -> Solution:
        """Full answer: simulate what the cache lacks, then eq. 5. Worker thread only.

        ``commit=False`` leaves the cache and the last offset unchanged (see :meth:`commit`).
        ``distribution``: p of the error around μ to use instead of the configured family
        for σ (a learned sensor model's; σ then only decides a passthrough).
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        half_width = self.half_width(sigma, distribution)
        curve, simulated, source = self.curve(walking, half_width, use_cache, store=commit)
        if self.swing_heights and use_cache and commit:
            _surface, more = self.ensure_swing_surface(curve)
            simulated += more
        return self._optimise(mu, sigma, curve, simulated, source, start, remember=commit,
                              distribution=distribution)

    def solve_cached(self, mu: float, sigma: float, walking=None,
                     distribution=None) -> Solution | None:
        """Answer from a cached curve that covers p, or None. Never simulates."""
        walking = self.config.walking if walking is None else walking
        solution = self.solve_with(mu, sigma, self._cached_curve(walking_key(walking)),
                                   distribution=distribution)
        if solution is not None and solution.source == 'cache':
            with self._lock:
                self.cache_hits += 1
        return solution

    def solve_with(self, mu: float, sigma: float, curve: KCurve | None,
                   remember: bool = True, distribution=None) -> Solution | None:
        """Answer from ``curve`` if it covers p, else None (a passthrough below min_sigma)."""
        start = time.perf_counter()
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        half_width = self.half_width(sigma, distribution)
        if curve is None or not curve.covers(half_width, self.spacing(half_width)):
            return None
        return self._optimise(mu, sigma, curve, 0, 'cache', start, remember=remember,
                              distribution=distribution)

    def solve_table(self, mu: float, sigma: float, walking=None) -> Solution | None:
        """Answer from the K table's interpolated curve (source 'table'), or None.

        None when there is no table, the gait is outside it (or has another
        double-support ratio) or σ is outside the σ range it serves. Never
        simulates; safe from any thread.
        """
        start = time.perf_counter()
        table = self.table
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        key = walking_key(walking)
        values = dict(zip(WALKING_FIELDS, key))
        if table is None or not table.serves(sigma) or not table.contains(values):
            return None
        # The table's full z̃ resolution (at least the exact solve's): the fall cliffs
        # sit to within its spacing, not the coarser one of a wide-σ exact grid.
        half_width = self.half_width(sigma)
        part = table.subgrid(half_width, table.spacing)
        if part is None:
            return None
        k, fell = table.answer_curve(values, self.config.indicator.objective, self.table_cliffs)
        curve = KCurve(key, table.z[part], k[part], {}, {}, fell[part])
        # Searched and integrated at the exact solve's own spacing for σ: four times
        # fewer K evaluations at σ = 10 mm than the fine grid's, the cliffs still fine.
        return self._optimise(mu, sigma, curve, 0, 'table', start,
                              search_step=self.spacing(half_width))

    def fallback(self, mu: float, sigma: float, walking=None, distribution=None) -> Solution:
        """Best answer without simulating: cached curve, else μ + last offset, else μ."""
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        cached = self.solve_cached(mu, sigma, walking, distribution)
        if cached is not None:
            return cached
        last = self._last_offset.get(walking_key(walking))
        if last is not None:
            return self._passthrough(mu, sigma, start, 'last_offset', last)
        return self._passthrough(mu, sigma, start)

    def _optimise(self, mu, sigma, curve, simulated, source, start, remember=True,
                  distribution=None, search_step=None) -> Solution:
        distribution = self.distribution(sigma) if distribution is None else distribution
        optimum, clipped = self._eq5(mu, distribution, curve, search_step)
        swing = {}
        z_exp, offset = optimum.z_exp, optimum.offset
        surface = self.swing_surface(curve) if self.swing_heights else None
        if surface is not None:
            h, cost, p_fall, offset = self.choose_swing(distribution, optimum, surface, curve,
                                                        clipped)
            z_exp = mu + offset
            swing = {'swing_height': h, 'swing_expected_cost': cost,
                     'swing_fall_probability': p_fall}
        if remember:
            self._last_offset[curve.walking] = offset
        return Solution(mu, sigma, z_exp, offset, source, simulated,
                        1e3 * (time.perf_counter() - start), curve, optimum, **swing)

    def _eq5(self, mu: float, distribution, curve: KCurve, search_step=None
             ) -> tuple[Optimum, bool]:
        """Eq. 5 on ``curve`` for p around μ: (optimum, whether p reaches past the grid).

        ``search_step``: see ``optimal_height`` (None: the curve's own step).
        """
        # A σ so large that p needs K beyond solver.max_half_width: the grid stops there,
        # where every run falls, and K is the fall cost further out too.
        clipped = distribution.width > self.config.solver.max_half_width
        indicator = self.config.indicator
        optimum = optimal_height(mu, distribution, None, None, constant_outside=clipped,
                                 fall_weight=indicator.fall_penalty,
                                 prepared=curve.prepared(indicator.objective),
                                 search_step=search_step)
        return optimum, clipped

    # -- from the robot's state -----------------------------------------------------------
    def _remember(self, cache: collections.OrderedDict, key, value) -> None:
        with self._lock:
            cache[key] = value
            cache.move_to_end(key)
            while len(cache) > self.cache_size:
                cache.popitem(last=False)

    def state_predictor(self, walking=None, further_steps: int | None = None
                        ) -> state_aware.StatePredictor:
        """Return the (cached) state-aware predictor of a walking-parameter set.

        ``further_steps``: steps simulated after the touchdown (default: the state and
        ensemble answers' own; the look-ahead passes ``solver.plan_further_steps``).
        """
        walking = self.config.walking if walking is None else walking
        further = self.further_steps if further_steps is None else int(further_steps)
        key = (walking_key(walking), further)
        with self._lock:
            predictor = self._predictors.get(key)
            if predictor is not None:
                self._predictors.move_to_end(key)
                return predictor
        predictor = state_aware.StatePredictor(self.scenario(walking), further)
        self._remember(self._predictors, key, predictor)
        return predictor

    def validate_state(self, state: RobotState | None, walking=None, now: float | None = None,
                       max_age: float | None = None) -> str | None:
        """Why ``state`` cannot be predicted from (``robot_state.validate``), or None."""
        walking = self.config.walking if walking is None else walking
        return robot_state.validate(state, walking_key(walking)[1], self.config.falls,
                                    self.config.solver.max_half_width, now, max_age)

    def solve_from_state(self, mu: float, sigma: float, walking=None,
                         state: RobotState | None = None, now: float | None = None,
                         max_age: float | None = None, distribution=None) -> Solution:
        """Eq. 5 on K simulated from ``state`` (source 'state'). Worker thread only.

        The runs walk a flat plan (K depends on z̃ alone, as eq. 5 assumes; the
        state's footholds' plans, if any, are used by ``solve_from_state_plan``).
        A missing, stale or implausible state gets ``solve``'s periodic answer, with
        the reason in ``Solution.state_rejected`` and counted in ``state_rejections``.
        ``distribution``: p to plan with instead of the configured family for σ.
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        reason = self.validate_state(state, walking, now, max_age)
        if reason is not None:
            with self._lock:
                self.state_rejections[reason] += 1
            return dataclasses.replace(self.solve(mu, sigma, walking, distribution=distribution),
                                       state_rejected=reason)
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        half_width = self.half_width(sigma, distribution)
        z = np.linspace(-half_width, half_width, self.grid_points)
        self.prepare()
        predictor = self.state_predictor(walking)
        numba.set_num_threads(self.num_threads)
        k, raw = predictor.cost(state, z, n_threads=self.num_threads)
        curve = KCurve(walking_key(walking), z, k, raw, predictor.reference)
        return self._optimise(mu, sigma, curve, z.size, 'state', start,
                              distribution=distribution)

    def solve_from_state_plan(self, mu: float, sigma: float, walking=None,
                              state: RobotState | None = None, candidates=None,
                              nodes: int | None = None, now: float | None = None,
                              max_age: float | None = None, distribution=None,
                              gate: bool = True) -> Solution:
        """Best of ``candidates`` offsets [m], each walking its own plan (source 'state_plan').

        ``candidates``, ``nodes``: default ``solver.plan_offsets``, ``solver.plan_nodes``.
        For a state that carries its footholds' plans: J(δ) over ``nodes`` error nodes of
        equal probability (``quantile_nodes``; a Simpson rule on as few nodes weighs a fall
        cliff 4 : 2 by where it falls), all candidates in one batch
        (``StatePredictor.expected_costs``).
        Otherwise, or for an invalid state, ``solve_from_state``; for σ below
        ``solver.plan_min_sigma``, the periodic ``solve``. ``distribution``: p to
        plan with instead of the configured family for σ. ``gate``: False skips the risk
        gate (``solver.plan_min_risk``): the whole batch runs (the node's warm-up).
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if (state is None or state.stance_plan is None or not (
                sigma >= self.config.solver.min_sigma)
                or self.validate_state(state, walking, now, max_age) is not None):
            return self.solve_from_state(mu, sigma, walking, state, now, max_age,
                                         distribution=distribution)
        sol = self.config.solver
        if sigma < sol.plan_min_sigma:
            # Small σ: falls are rare, and there the look-ahead raised mean max|φ| in the
            # closed-loop study while the periodic answer (usually cached) lowers it.
            return self.solve(mu, sigma, walking, distribution=distribution)
        candidates = sol.plan_offsets if candidates is None else candidates
        nodes = sol.plan_nodes if nodes is None else nodes
        distribution = self.distribution(sigma) if distribution is None else distribution
        e, w = quantile_nodes(distribution, max(2, nodes))
        predictor = self.state_predictor(walking, sol.plan_further_steps)
        self.prepare()
        numba.set_num_threads(self.num_threads)
        probe = None
        if gate and sol.plan_min_risk > 0.0 and 0.0 in candidates:
            # The gate reads P_fall at δ = 0 (the nominal apex) from one unit first, bit for
            # bit its run in the batch: a calm state then costs that unit and the (usually
            # cached) periodic answer instead of the whole look-ahead; a risky one keeps
            # the unit's result, so the batch does not walk it again.
            probe = predictor.expected_costs(state, mu, [0.0], e, w,
                                             n_threads=self.num_threads, with_falls=True)
            if probe[1][0] < sol.plan_min_risk:
                return self._calm_answer(mu, sigma, walking, distribution, e.size, start)
        if self.swing_heights and sol.plan_swing != 'periodic':
            return self._look_ahead_with_swing(predictor, state, mu, sigma, walking,
                                               candidates, e, w, start, distribution, probe)
        known = None if probe is None else (list(candidates).index(0.0), probe)
        costs, falls = self._expected_costs(predictor, state, mu, candidates, e, w, known)
        best = costs.min()
        ties = [i for i, c in enumerate(costs) if c <= best + 1e-12 * max(1.0, abs(best))]
        i = min(ties, key=lambda i: abs(candidates[i]))
        offset = float(candidates[i])
        if sol.plan_refine:
            offset = refined_offset(candidates, costs, falls, i)
        answer = Solution(mu, sigma, mu + offset, offset, 'state_plan', len(candidates) * e.size,
                          1e3 * (time.perf_counter() - start))
        if self.swing_heights:
            answer = self._with_swing_height(answer, walking, distribution, start)
        return answer

    def _expected_costs(self, predictor, state: RobotState, mu: float, deltas, e, w,
                        known=None, swing_heights=None) -> tuple[np.ndarray, np.ndarray]:
        """(J, P_fall) of each candidate δ (at its swing apex), all in one batch.

        ``known``: (index, (J, P_fall) arrays of one entry) of a candidate already walked
        (the risk gate's probe), spliced in instead of walked again: each candidate's
        lanes are bit for bit its own run (``StatePredictor.plan_batch``).
        """
        if known is None:
            return predictor.expected_costs(state, mu, deltas, e, w, n_threads=self.num_threads,
                                            with_falls=True, swing_heights=swing_heights)
        index, (cost, fall) = known
        rest = [k for k in range(len(deltas)) if k != index]
        if not rest:
            return cost, fall
        costs, falls = predictor.expected_costs(
            state, mu, [deltas[k] for k in rest], e, w, n_threads=self.num_threads,
            with_falls=True,
            swing_heights=None if swing_heights is None else [swing_heights[k] for k in rest])
        return np.insert(costs, index, cost[0]), np.insert(falls, index, fall[0])

    def _calm_answer(self, mu: float, sigma: float, walking, distribution, simulated: int,
                     start: float) -> Solution:
        """Answer periodically where the look-ahead saw too little risk at μ to override it.

        ``solver.plan_min_risk``: below it the state is taken as calm, and the periodic
        curve, which integrates all of p, answers (as below ``solver.plan_min_sigma``, but
        decided by the state's risk, not by σ alone): five error nodes cannot see a tail
        risk where none of them falls. ``simulated``: the look-ahead's lanes run for it.
        """
        with self._lock:
            self.plan_calm += 1
        answer = self.solve(mu, sigma, walking, distribution=distribution)
        return dataclasses.replace(answer, simulated=answer.simulated + simulated,
                                   compute_ms=1e3 * (time.perf_counter() - start))

    def _look_ahead_with_swing(self, predictor, state: RobotState, mu: float, sigma: float,
                               walking, candidates, e: np.ndarray, w: np.ndarray,
                               start: float, distribution, probe=None) -> Solution:
        """Answer from the look-ahead over pairs (δ, h): every offset at every swing apex.

        ``solver.plan_swing`` look_ahead: each candidate δ of ``solver.plan_offsets`` is
        walked from the state with the swing onto the changed foothold at each apex h of
        ``solver.swing_heights`` and the nominal ``walking.swing_height`` h₀, all pairs
        in one batch, against the same error nodes. The pair of least
        J(δ, h) + ``solver.swing_cost`` · |h − h₀| / 1 cm wins; ties keep h₀, then the
        smallest |δ|. both: the same δ, and h the higher of the pair's and the periodic
        choice at that δ (``choose_swing_at``): the few error nodes see the state, the
        periodic surface integrates all of p, its tails too. The risks are the
        look-ahead's own: J and P_fall at (δ, h), and at (μ, h₀) the pair (0, h₀)
        (δ = 0 is a candidate) or, without one, NaN. ``probe``: the risk gate's (J, P_fall)
        of that pair, not walked again.
        """
        sol = self.config.solver
        h0 = float(walking.swing_height)
        apexes = sorted(set(self.swing_heights) | {h0})
        deltas = [float(d) for d in candidates]
        pair_d = deltas * len(apexes)
        pair_h = [h for h in apexes for _ in deltas]
        nominal = apexes.index(h0)
        zero = deltas.index(0.0) if 0.0 in deltas else None
        known = None if probe is None else (nominal * len(deltas) + zero, probe)
        costs, falls = self._expected_costs(predictor, state, mu, pair_d, e, w, known, pair_h)
        costs = costs.reshape(len(apexes), len(deltas))
        falls = falls.reshape(len(apexes), len(deltas))
        price = np.array([sol.swing_cost * abs(h - h0) / 0.01 for h in apexes])
        total = costs + price[:, None]
        best = total.min()
        tol = 1e-12 * max(1.0, abs(best))
        ties = [(apexes[a] != h0, abs(deltas[d]), a, d) for a in range(len(apexes))
                for d in range(len(deltas)) if total[a, d] <= best + tol]
        _, _, a, d = min(ties)
        offset = deltas[d]
        simulated = len(pair_d) * e.size
        if sol.plan_swing == 'both':
            h_tails, _cost, _p_fall, _curve, more = self._periodic_swing_at(
                walking, sigma, distribution, offset)
            a = max(a, int(np.argmin([abs(h - h_tails) for h in apexes])))
            simulated += more
        if sol.plan_refine:
            offset = refined_offset(deltas, costs[a], falls[a], d)
        at_mu = (math.nan, math.nan) if zero is None else (
            float(costs[nominal, zero]), float(falls[nominal, zero]))
        optimum = Optimum(mu + offset, offset, float(costs[a, d]), at_mu[0],
                          np.asarray(deltas), costs[nominal].copy(), float(falls[a, d]),
                          at_mu[1], self.config.indicator.objective)
        return Solution(mu, sigma, mu + offset, offset, 'state_plan', simulated,
                        1e3 * (time.perf_counter() - start), optimum=optimum,
                        swing_height=float(apexes[a]),
                        swing_expected_cost=float(costs[a, d]),
                        swing_fall_probability=float(falls[a, d]))

    def _with_swing_height(self, answer: Solution, walking, distribution, start: float
                           ) -> Solution:
        """Return the look-ahead's answer with the swing height chosen for its ẑ.

        The look-ahead walks its plans at the nominal apex only, so h is chosen on the
        periodic K(z̃; h) (model/swing.py) at the look-ahead's ẑ, as plan mode does at
        eq. 5's (``choose_swing_at``; in joint mode too: ẑ stays the look-ahead's). The
        periodic curve and surface are cached per walking-parameter set like every K
        curve; its eq.-5 optimum gives the risk at (μ, nominal h).
        """
        h, cost, p_fall, curve, simulated = self._periodic_swing_at(
            walking, answer.sigma, distribution, answer.offset)
        # The eq.-5 optimum on the periodic curve only for the risk at (μ, h₀); the answer
        # keeps no curve (the look-ahead's is not that one) and the last offset is untouched.
        optimum, _clipped = self._eq5(answer.mu, distribution, curve)
        return dataclasses.replace(
            answer, simulated=answer.simulated + simulated,
            compute_ms=1e3 * (time.perf_counter() - start), optimum=optimum,
            swing_height=h, swing_expected_cost=cost, swing_fall_probability=p_fall)

    def _periodic_swing_at(self, walking, sigma: float, distribution, offset: float):
        """(h, J, P_fall, curve, simulated): the periodic K(z̃; h)'s swing choice at ``offset``.

        ``choose_swing_at`` on the cached periodic curve and swing surface of this gait.
        For a gait not seen before this simulates the periodic surface (a joint solve) on
        top of the look-ahead: about twice the answer's cost (doc/swing_height).
        """
        curve, simulated, _source = self.curve(walking, self.half_width(sigma, distribution))
        surface, more = self.ensure_swing_surface(curve)
        h, cost, p_fall = self.choose_swing_at(distribution, offset, surface, curve)
        return h, cost, p_fall, curve, simulated + more

    def ensemble_band(self, sigma: float) -> tuple[int, float, float]:
        """(band index, centre σ, upper σ) of the ensemble band holding σ."""
        unit = self.config.solver.min_half_width
        band = int(round(math.log(sigma / unit) / math.log(ENSEMBLE_BAND_RATIO)))
        return (band, unit * ENSEMBLE_BAND_RATIO ** band,
                unit * ENSEMBLE_BAND_RATIO ** (band + 0.5))

    def ensemble_curve(self, walking, sigma: float) -> tuple[KCurve, int, str]:
        """K averaged over the states a σ sensor leaves the model in: (curve, simulated, source).

        The states: a chain of start-of-step states of the model walking flat ground,
        planning with the periodic answer for the band's σ (on a curve simulated for it,
        so that the ensemble is the same whatever was cached before; ``sample_start_states``),
        ``ENSEMBLE_STATES`` of them picked by φ strata; K is their mean.
        """
        band, centre, upper = self.ensemble_band(sigma)
        key = (walking_key(walking), self.further_steps, band)
        with self._lock:
            cached = self._ensembles.get(key)
        if cached is not None:
            return cached, 0, 'cache'
        predictor = self.state_predictor(walking)
        # The chain plans with the periodic answer for the band's centre, from a curve of
        # its own (not whatever the cache holds): the ensemble does not depend on history.
        centre_width = self.half_width(centre)
        z = np.linspace(-centre_width, centre_width, self.grid_points)
        periodic = self._simulate(self.scenario(walking), walking_key(walking), z)
        offset = self._optimise(0.0, centre, periodic, z.size, 'simulated', time.perf_counter(),
                                remember=False).offset
        chain = state_aware.sample_start_states(predictor, centre, offset, ENSEMBLE_CHAIN_STEPS,
                                                n_sigma=self.config.solver.n_sigma)
        states = state_aware.representative_states(chain, ENSEMBLE_STATES)
        half_width = self.half_width(upper)
        z = np.linspace(-half_width, half_width, self.grid_points)
        self.prepare()
        numba.set_num_threads(self.num_threads)
        k, raw = predictor.cost_many(states, z, n_threads=self.num_threads)
        mean_raw = {name: np.mean(v, axis=0) for name, v in raw.items()}
        fell = np.mean(np.asarray(raw['fell']) > 0, axis=0) > ENSEMBLE_FALL_SHARE
        curve = KCurve(key[0], z, k.mean(axis=0), mean_raw, predictor.reference, fell)
        self._remember(self._ensembles, key, curve)
        return curve, k.size, 'simulated'

    def solve_ensemble(self, mu: float, sigma: float, walking=None,
                       distribution=None) -> Solution:
        """Eq. 5 on the ensemble K of σ's band (source 'ensemble'). Worker thread only.

        ``distribution``: p to plan with instead of the configured family for σ.
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        curve, simulated, _ = self.ensemble_curve(walking, sigma)
        return self._optimise(mu, sigma, curve, simulated, 'ensemble', start,
                              distribution=distribution)

    def solve_ensemble_cached(self, mu: float, sigma: float, walking=None,
                              distribution=None) -> Solution | None:
        """Answer from the cached ensemble K of σ's band (source 'ensemble'), or None.

        None when the band's curve is not cached yet or does not cover p. Never
        simulates; safe from any thread.
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        key = (walking_key(walking), self.further_steps, self.ensemble_band(sigma)[0])
        with self._lock:
            curve = self._ensembles.get(key)
        half_width = self.half_width(sigma, distribution)
        if curve is None or not curve.covers(half_width, self.spacing(half_width)):
            return None
        return self._optimise(mu, sigma, curve, 0, 'ensemble', start, distribution=distribution)

    # -- walked offsets --------------------------------------------------------------------
    def solve_walked_cached(self, mu: float, sigma: float, walking=None) -> Solution | None:
        """μ + the walked offset for σ (source 'walked'), or None: no table for this gait.

        The offset that cost least when the model walked every step with it
        (``model.walked``), interpolated in log σ; the risk fields are per step of that
        walk. Never simulates; safe from any thread.
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        if not (sigma >= self.config.solver.min_sigma):
            return self._passthrough(mu, sigma, start)
        table = self.walked_table
        if table is None or not table.covers(dict(zip(WALKING_FIELDS, walking_key(walking)))):
            return None
        indicator = self.config.indicator
        a = table.answer(sigma, indicator.objective, indicator.fall_penalty)
        optimum = Optimum(mu + a['offset'], a['offset'], a['cost'], a['cost_at_mu'],
                          np.empty(0), np.empty(0), a['fall_probability'],
                          a['fall_probability_at_mu'], indicator.objective)
        return Solution(mu, sigma, optimum.z_exp, optimum.offset, 'walked', 0,
                        1e3 * (time.perf_counter() - start), None, optimum)

    def solve_walked(self, mu: float, sigma: float, walking=None) -> Solution:
        """``solve_walked_cached``, or the periodic answer (``solve``) for a gait it lacks."""
        answer = self.solve_walked_cached(mu, sigma, walking)
        return answer if answer is not None else self.solve(mu, sigma, walking)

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
