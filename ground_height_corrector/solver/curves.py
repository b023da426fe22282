"""The K-curve cache: K(z̃) per walking-parameter set, simulated only where it is missing.

A solve needs K(z̃) on [−l, l] for the current walking and model parameters.
Simulating it (``Scenario`` + one batch) is the expensive part; the curve only
depends on the walking/model parameters and the grid, not on μ or σ, so it is
cached per walking-parameter set: an estimate with unchanged walking parameters
costs one eq.-5 optimisation. A larger σ than any cached curve covers extends the
grid outward at the same spacing (only the new points are simulated). With swing
heights on, the K surface K(z̃; h) of the candidate apexes is cached beside it.

Threading: ``curve`` and ``ensure_swing_surface`` simulate on the calling thread plus
the lane pool's helpers, so only the node's worker calls them; every read of the
cache (``cached``, ``peek``, ``swing_surface``) is safe from any thread.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

import numba
import numpy as np

from ground_height_corrector.model import lanes
from ground_height_corrector.model import swing as swing_model
from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.optimize import make_distribution, PreparedCurve, prepare_curve

# A known gait warm-starts the periodic-state Newton of a new one if every walking field
# is within this distance (same order as WALKING_FIELDS): close enough for 1-2 Newton steps.
WARM_START_RANGE = (0.05, 0.1, 0.01, 0.05)
PERIODIC_STATES_KEPT = 64
WARM_START_FIT = 8           # known gaits of the affine fit of the periodic state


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


class CurveCache:
    """Scenarios, K curves, K surfaces and last offsets per walking-parameter set (LRU)."""

    def __init__(self, config, num_threads: int, table=None, warm_start: bool = True):
        self.config = config
        sol = config.solver
        self.grid_points = sol.grid_points
        self.num_threads = num_threads
        self.cache_size = config.node.cache_size
        self.swing_heights = tuple(float(h) for h in sol.swing_heights)
        self.table = table              # a KTable, for the Newton start of a gait inside it
        # Periodic states of the gaits seen (small, kept longer than the Scenarios): a
        # new gait's Newton starts from the nearest one's (see PeriodicOrbit).
        self.warm_start = warm_start
        self.periodic: collections.OrderedDict[tuple, np.ndarray] = collections.OrderedDict()
        self.curves: collections.OrderedDict[tuple, KCurve] = collections.OrderedDict()
        self.scenarios: collections.OrderedDict[tuple, Scenario] = collections.OrderedDict()
        self.swing_builders: collections.OrderedDict[tuple, swing_model.SwingSurface] = (
            collections.OrderedDict())
        self.surfaces: collections.OrderedDict[tuple, swing_model.Surface] = (
            collections.OrderedDict())
        self.last_offset: dict[tuple, float] = {}
        self.lock = threading.Lock()
        self.hits = 0
        self.misses = 0
        self.extensions = 0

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

    # -- LRU bookkeeping ----------------------------------------------------------------
    def remember(self, cache: collections.OrderedDict, key, value) -> None:
        """Put ``value`` in ``cache`` as the newest entry (the least recently used goes)."""
        with self.lock:
            cache[key] = value
            cache.move_to_end(key)
            while len(cache) > self.cache_size:
                cache.popitem(last=False)

    def prepare(self) -> None:
        """Wake the batch's helper threads: a simulation follows soon (cheap, any thread)."""
        lanes.pool().prepare(self.num_threads)

    def release(self) -> None:
        """Let helpers that ``prepare`` woke sleep again: no simulation follows (cheap)."""
        lanes.pool().release()

    # -- scenarios ----------------------------------------------------------------------
    def scenario(self, walking) -> Scenario:
        """Return the (cached) Scenario of a walking-parameter set."""
        key = walking_key(walking)
        with self.lock:
            scenario = self.scenarios.get(key)
            if scenario is not None:
                self.scenarios.move_to_end(key)
                return scenario
        scenario = self.new_scenario(key)
        self.remember(self.scenarios, key, scenario)
        return scenario

    def new_scenario(self, key: tuple) -> Scenario:
        """Build the Scenario of a gait, its Newton warm-started from the nearest gait seen."""
        config = self.config.with_walking(dict(zip(WALKING_FIELDS, key)))
        scenario = Scenario(config, warm_start=self.nearest_periodic_state(key))
        with self.lock:
            self.periodic[key] = scenario.initial_state
            self.periodic.move_to_end(key)
            while len(self.periodic) > PERIODIC_STATES_KEPT:
                self.periodic.popitem(last=False)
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
        with self.lock:
            if not self.periodic:
                known_keys = states = np.empty((0, 4))
            else:
                known_keys = np.array(list(self.periodic.keys()))
                states = np.array(list(self.periodic.values()))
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

    # -- K curves -----------------------------------------------------------------------
    def simulate(self, scenario: Scenario, key: tuple, z: np.ndarray) -> KCurve:
        """K on grid ``z`` from one batch of ``scenario`` (cached nowhere)."""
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
        part = self.simulate(scenario, curve.walking, new_z)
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
        cached = self.cached(key) if use_cache else None
        if cached is not None and cached.covers(half_width, spacing):
            with self.lock:
                self.hits += 1
            return cached, 0, 'cache'
        with self.lock:
            self.misses += 1
        self.prepare()              # the helpers wake while the Scenario is built
        scenario = self.scenario(walking) if use_cache else self.new_scenario(key)
        if cached is not None and self._extension_size(cached, half_width) < self.grid_points:
            curve, simulated = self._extend(scenario, cached, half_width)
            source = 'extended'
            self.extensions += 1
        else:
            z = np.linspace(-half_width, half_width, self.grid_points)
            if self.swing_heights and use_cache and store:
                curve, simulated = self._simulate_with_swing(scenario, key, z)
            else:
                curve, simulated = self.simulate(scenario, key, z), z.size
            source = 'simulated'
        if use_cache and store:
            self.store(curve)
        return curve, simulated, source

    def store(self, curve: KCurve) -> None:
        """Cache ``curve`` for its walking parameters (the least recently used goes)."""
        self.remember(self.curves, curve.walking, curve)

    def forget(self, key: tuple) -> None:
        """Drop the cached curve of a walking-parameter key (an offline replay's undo)."""
        with self.lock:
            self.curves.pop(key, None)

    def peek(self, key: tuple) -> KCurve | None:
        """Return the cached curve of a walking-parameter key, leaving the LRU order alone."""
        with self.lock:
            return self.curves.get(key)

    def cached(self, key: tuple) -> KCurve | None:
        """Return the cached curve of a walking-parameter key as its newest use, or None."""
        with self.lock:
            curve = self.curves.get(key)
            if curve is not None:
                self.curves.move_to_end(key)
            return curve

    # -- K surfaces of the swing-height candidates ----------------------------------------
    def swing_builder(self, key: tuple) -> swing_model.SwingSurface:
        """Return the (cached) candidate tables and prefixes of a gait."""
        with self.lock:
            builder = self.swing_builders.get(key)
        if builder is None:
            builder = swing_model.SwingSurface(self.scenario(dict(zip(WALKING_FIELDS, key))),
                                               self.swing_heights)
            self.remember(self.swing_builders, key, builder)
        return builder

    def _simulate_with_swing(self, scenario: Scenario, key: tuple, z: np.ndarray
                             ) -> tuple[KCurve, int]:
        """Simulate the nominal curve and the K surface of the candidates, in one batch."""
        numba.set_num_threads(self.num_threads)
        surface, raw = self.swing_builder(key).surface(z, n_threads=self.num_threads)
        i = surface.nominal
        curve = KCurve(key, z, surface.k[i], raw, scenario.reference, surface.fell[i])
        self.remember(self.surfaces, key, dataclasses.replace(surface, z=curve.z))
        return curve, surface.simulated

    def swing_surface(self, curve: KCurve) -> swing_model.Surface | None:
        """Return the cached K surface on ``curve``'s grid, or None (never simulates)."""
        with self.lock:
            surface = self.surfaces.get(curve.walking)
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
        self.remember(self.surfaces, curve.walking, surface)
        return surface, surface.simulated
