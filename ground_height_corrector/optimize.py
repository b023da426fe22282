"""Height-error distributions and the optimal expected ground height (paper eq. 5).

    z_exp,opt = argmin_{ẑ ∈ [z_min, z_max]} ∫ p(z) K(z − ẑ) dz

Work in errors relative to the perceived height μ: e = z − μ, offset δ = ẑ − μ.
Then J(δ) = ∫ p(μ + e) K(e − δ) de, with e and δ on the support [e_lo, e_hi] of
p, so K is needed on z̃ = e − δ ∈ [−l, l], l = e_hi − e_lo. J is evaluated by
quadrature over the support with K interpolated (cubic Hermite, limited at the
jumps to the fall penalty) from its simulated grid, minimised globally on a δ
grid as fine as the K grid (K need not be convex), and refined by golden-section
search in the bracket of the best grid point.

Two objectives share that machinery (``indicator.objective``):

* ``expected_cost`` (the paper's eq. 5): J(δ) = E_p[K(e − δ)], a fall costing
  ``fall_penalty`` inside K.
* ``fall_probability`` (risk-aware): J(δ) = w · P_fall(δ) + E_p[K(e − δ) | no fall],
  with w = ``fall_penalty``. The fall set F of z̃ is read off the simulated grid
  (maximal runs of fallen grid points, their edges — the fall cliffs — half way to
  the neighbouring standing point, open to ±∞ where the grid ends fallen), and
  P_fall(δ) = P(e − δ ∈ F) = Σ_i [P(e ≤ b_i + δ) − P(e ≤ a_i + δ)] comes from p's
  CDF exactly: planning higher (δ > 0) shifts every error e − δ downwards, towards
  the late-contact cliff. E[K | no fall] = E[K·1_{not F}] / (1 − P_fall), the
  numerator by the same quadrature as eq. 5 with K set to 0 on the fall points.

Every answer also carries P_fall at the optimum and at δ = 0 (trusting μ).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from ground_height_corrector.model.dynamics import KERNEL


CDF_TRUNCATED_GAUSSIAN, CDF_UNIFORM, CDF_SAMPLES = 0, 1, 2
OBJECTIVES = ('expected_cost', 'fall_probability')


class Distribution:
    """p of the height error e = z − μ, as normalised quadrature nodes and weights."""

    def support(self) -> tuple[float, float]:
        """(e_lo, e_hi): the interval holding the probability mass [m]."""
        raise NotImplementedError

    def quadrature(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Nodes e_k on the support no further apart than ``spacing``, weights summing to 1."""
        raise NotImplementedError

    def cdf_parameters(self) -> tuple[int, float, float]:
        """(kind, p0, p1) describing the CDF for the numba kernels (see ``_cdf``)."""
        raise NotImplementedError

    @property
    def width(self) -> float:
        """Return l = e_hi − e_lo, the half-width of the z̃ interval K is needed on."""
        lo, hi = self.support()
        return hi - lo


def _simpson_nodes(lo: float, hi: float, spacing: float):
    n = max(2, int(math.ceil((hi - lo) / max(spacing, 1e-12))))
    n += n % 2                                   # Simpson needs an even interval count
    nodes = np.linspace(lo, hi, n + 1)
    weights = np.ones(n + 1)
    weights[1:-1:2] = 4.0
    weights[2:-1:2] = 2.0
    return nodes, weights


@dataclasses.dataclass(frozen=True)
class TruncatedGaussian(Distribution):
    """N(0, σ²) truncated to ±n σ and renormalised (eq. 1)."""

    sigma: float
    n_sigma: float = 3.0

    def support(self):
        """±n σ."""
        half = self.n_sigma * self.sigma
        return -half, half

    def quadrature(self, spacing):
        """Simpson nodes weighted by the Gaussian density."""
        nodes, weights = _simpson_nodes(*self.support(), spacing)
        weights = weights * np.exp(-0.5 * (nodes / self.sigma) ** 2)
        return nodes, weights / weights.sum()

    def cdf_parameters(self):
        """Kind 0: the truncated Gaussian CDF, exact."""
        return CDF_TRUNCATED_GAUSSIAN, float(self.sigma), float(self.n_sigma)


@dataclasses.dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform between bounds (the lower/upper-bound form of elevation maps), relative to μ."""

    lower: float
    upper: float

    @classmethod
    def from_sigma(cls, sigma: float) -> 'Uniform':
        """Make the uniform distribution of standard deviation σ centred on μ (±√3 σ)."""
        half = math.sqrt(3.0) * sigma
        return cls(-half, half)

    def support(self):
        """[lower, upper]."""
        return self.lower, self.upper

    def quadrature(self, spacing):
        """Simpson nodes with a flat density."""
        nodes, weights = _simpson_nodes(self.lower, self.upper, spacing)
        return nodes, weights / weights.sum()

    def cdf_parameters(self):
        """Kind 1: the uniform CDF, exact."""
        return CDF_UNIFORM, float(self.lower), float(self.upper)


@dataclasses.dataclass(frozen=True)
class Empirical(Distribution):
    """Samples of the error (or histogram bin centres with counts as weights)."""

    samples: tuple
    counts: tuple | None = None

    def support(self):
        """[min, max] of the samples."""
        return float(min(self.samples)), float(max(self.samples))

    def quadrature(self, spacing):
        """Use the samples themselves as nodes, weighted by their counts."""
        nodes = np.asarray(self.samples, dtype=float)
        weights = np.ones_like(nodes) if self.counts is None else np.asarray(self.counts, float)
        if np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError('empirical counts must be non-negative with a positive sum')
        return nodes, weights / weights.sum()

    def cdf_parameters(self):
        """Kind 2: the samples' own weights (the quadrature nodes are the samples)."""
        return CDF_SAMPLES, 0.0, 0.0


@njit(**KERNEL)
def hermite_slopes(values, step):
    """Node slopes for a cubic Hermite interpolant of K on a uniform grid.

    Central differences make the interpolant exact for quadratics (so the
    sub-grid optimum is not pulled towards grid points, as linear interpolation
    would); where a neighbouring secant is much flatter — next to the jump to the
    fall penalty — the slope is limited to three times that secant (the
    Fritsch–Carlson bound), which keeps the curve from overshooting the jump.
    """
    n = values.size
    slopes = np.empty(n)
    if n < 2:
        slopes[:] = 0.0
        return slopes
    slopes[0] = (values[1] - values[0]) / step
    slopes[n - 1] = (values[n - 1] - values[n - 2]) / step
    for i in range(1, n - 1):
        left = (values[i] - values[i - 1]) / step
        right = (values[i + 1] - values[i]) / step
        m = 0.5 * (left + right)
        if left * right > 0.0:
            bound = 3.0 * min(abs(left), abs(right))
            m = min(max(m, -bound), bound)
        slopes[i] = m
    return slopes


@njit(**KERNEL)
def interpolate(grid_lo, grid_step, values, slopes, x):
    """Cubic Hermite interpolation on a uniform grid, clamped at the ends."""
    u = (x - grid_lo) / grid_step
    n = values.size
    if u <= 0.0:
        return values[0]
    if u >= n - 1:
        return values[n - 1]
    i = int(u)
    t = u - i
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * values[i] + (t3 - 2.0 * t2 + t) * grid_step * slopes[i]
            + (-2.0 * t3 + 3.0 * t2) * values[i + 1] + (t3 - t2) * grid_step * slopes[i + 1])


@njit(**KERNEL)
def _cost_at(lo, step, values, slopes, nodes, weights, delta):
    total = 0.0
    for k in range(nodes.size):
        total += weights[k] * interpolate(lo, step, values, slopes, nodes[k] - delta)
    return total


@njit(**KERNEL)
def _cdf(kind, p0, p1, nodes, weights, x):
    """P(e <= x) for the distribution described by ``cdf_parameters``."""
    if kind == CDF_TRUNCATED_GAUSSIAN:          # p0 = σ, p1 = n: N(0, σ²) on ±n σ
        half = p0 * p1
        if x <= -half:
            return 0.0
        if x >= half:
            return 1.0
        # (Φ(x/σ) − Φ(−n)) / (Φ(n) − Φ(−n)), with Φ(t) = (1 + erf(t/√2)) / 2.
        edge = math.erf(p1 / math.sqrt(2.0))
        return (math.erf(x / (p0 * math.sqrt(2.0))) + edge) / (2.0 * edge)
    if kind == CDF_UNIFORM:                     # p0, p1 = lower, upper
        if x <= p0:
            return 0.0
        if x >= p1:
            return 1.0
        return (x - p0) / (p1 - p0)
    total = 0.0                                 # samples: their weights
    for k in range(nodes.size):
        if nodes[k] <= x:
            total += weights[k]
    return total


@njit(**KERNEL)
def _fall_mass(kind, p0, p1, nodes, weights, fall_lo, fall_hi, delta):
    """P_fall(δ) = P(e − δ ∈ ∪_i [a_i, b_i]) = Σ_i CDF(b_i + δ) − CDF(a_i + δ)."""
    total = 0.0
    for i in range(fall_lo.size):
        total += (_cdf(kind, p0, p1, nodes, weights, fall_hi[i] + delta)
                  - _cdf(kind, p0, p1, nodes, weights, fall_lo[i] + delta))
    return min(max(total, 0.0), 1.0)


@njit(**KERNEL)
def _objective_at(objective, lo, step, values, slopes, nodes, weights, delta, kind, p0, p1,
                  fall_lo, fall_hi, fall_weight, k_max):
    """J(δ) of the chosen objective (module docstring); ``values`` as the objective needs."""
    if objective == 0:                          # eq. 5: values = K
        return _cost_at(lo, step, values, slopes, nodes, weights, delta)
    # Risk-aware: values = K with 0 on the fall points, so the sum is E[K·1_{no fall}].
    p_fall = _fall_mass(kind, p0, p1, nodes, weights, fall_lo, fall_hi, delta)
    standing = 1.0 - p_fall
    if standing <= 1e-12:
        conditional = k_max
    else:
        conditional = _cost_at(lo, step, values, slopes, nodes, weights, delta) / standing
        conditional = min(max(conditional, 0.0), k_max)
    return fall_weight * p_fall + conditional


@njit(**KERNEL)
def _objective_grid(objective, lo, step, values, slopes, nodes, weights, deltas, kind, p0, p1,
                    fall_lo, fall_hi, fall_weight, k_max):
    out = np.empty(deltas.size)
    for i in range(deltas.size):
        out[i] = _objective_at(objective, lo, step, values, slopes, nodes, weights, deltas[i],
                               kind, p0, p1, fall_lo, fall_hi, fall_weight, k_max)
    return out


@njit(**KERNEL)
def fall_probabilities(kind, p0, p1, nodes, weights, fall_lo, fall_hi, deltas):
    """P_fall(δ) for every δ in ``deltas``."""
    out = np.empty(deltas.size)
    for i in range(deltas.size):
        out[i] = _fall_mass(kind, p0, p1, nodes, weights, fall_lo, fall_hi, deltas[i])
    return out


@njit(**KERNEL)
def _golden_section(objective, lo, step, values, slopes, nodes, weights, a, b, iterations,
                    kind, p0, p1, fall_lo, fall_hi, fall_weight, k_max):
    """Minimise J on [a, b] (the bracket of the best grid point, where J is unimodal)."""
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    c = b - ratio * (b - a)
    d = a + ratio * (b - a)
    fc = _objective_at(objective, lo, step, values, slopes, nodes, weights, c, kind, p0, p1,
                       fall_lo, fall_hi, fall_weight, k_max)
    fd = _objective_at(objective, lo, step, values, slopes, nodes, weights, d, kind, p0, p1,
                       fall_lo, fall_hi, fall_weight, k_max)
    for _ in range(iterations):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = _objective_at(objective, lo, step, values, slopes, nodes, weights, c, kind,
                               p0, p1, fall_lo, fall_hi, fall_weight, k_max)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = _objective_at(objective, lo, step, values, slopes, nodes, weights, d, kind,
                               p0, p1, fall_lo, fall_hi, fall_weight, k_max)
    if fc <= fd:
        return c, fc
    return d, fd


def fall_intervals(k_grid: np.ndarray, fell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the fall set of z̃ as intervals [a_i, b_i] from a uniform grid's fall mask.

    Each maximal run of fallen grid points is one interval; its edges (the fall
    cliffs) lie half way to the neighbouring standing points, and an interval that
    reaches an end of the grid is open to ±∞ there (beyond the grid K is its end
    value, so every run there falls too).
    """
    z = np.asarray(k_grid, dtype=float)
    fell = np.asarray(fell, dtype=bool)
    half = 0.5 * (z[1] - z[0]) if z.size > 1 else 0.0
    padded = np.concatenate([[False], fell, [False]]).astype(np.int8)
    edges = np.diff(padded)
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    lo = np.where(starts == 0, -np.inf, z[starts] - half)
    hi = np.where(stops == z.size - 1, np.inf, z[stops] + half)
    return np.ascontiguousarray(lo, dtype=float), np.ascontiguousarray(hi, dtype=float)


@njit(**KERNEL)
def _optimum(objective, lo, step, values, slopes, nodes, weights, deltas, iterations, kind,
             p0, p1, fall_lo, fall_hi, fall_weight, k_max, with_falls):
    """Run the whole eq.-5 search in one call: J on ``deltas``, refined argmin, J(0), P_fall.

    Returns (costs, δ*, J(δ*), J(0), P_fall(δ*), P_fall(0)); one kernel call instead of
    several keeps the per-estimate Python overhead small.
    Among equal grid minima the δ closest to 0 (trusting μ) brackets the refinement.
    """
    costs = _objective_grid(objective, lo, step, values, slopes, nodes, weights, deltas, kind,
                            p0, p1, fall_lo, fall_hi, fall_weight, k_max)
    best = costs.min()
    tie = best + 1e-12 * max(1.0, abs(best))
    i = -1
    for j in range(deltas.size):
        if costs[j] <= tie and (i < 0 or abs(deltas[j]) < abs(deltas[i])):
            i = j
    a = deltas[max(i - 1, 0)]
    b = deltas[min(i + 1, deltas.size - 1)]
    delta, cost = _golden_section(objective, lo, step, values, slopes, nodes, weights, a, b,
                                  iterations, kind, p0, p1, fall_lo, fall_hi, fall_weight, k_max)
    if cost > costs[i]:                         # keep the grid point if refinement lost
        delta, cost = deltas[i], costs[i]
    at_mu = _objective_at(objective, lo, step, values, slopes, nodes, weights, 0.0, kind, p0,
                          p1, fall_lo, fall_hi, fall_weight, k_max)
    p_opt = p_mu = np.nan
    if with_falls:
        p_opt = _fall_mass(kind, p0, p1, nodes, weights, fall_lo, fall_hi, delta)
        p_mu = _fall_mass(kind, p0, p1, nodes, weights, fall_lo, fall_hi, 0.0)
    return costs, delta, cost, at_mu, p_opt, p_mu


@dataclasses.dataclass(frozen=True)
class Optimum:
    """Result of eq. 5 (or the risk-aware objective) for one distribution and one K curve."""

    z_exp: float            # [m] optimal expected ground height
    offset: float           # [m] z_exp − μ
    cost: float             # J at the optimum
    cost_at_mu: float       # J(0): the expected cost of trusting μ
    deltas: np.ndarray      # δ grid of the global search [m]
    costs: np.ndarray       # J on that grid
    fall_probability: float = math.nan          # predicted P_fall at the optimum
    fall_probability_at_mu: float = math.nan    # predicted P_fall at δ = 0
    objective: str = 'expected_cost'


@dataclasses.dataclass(frozen=True)
class PreparedCurve:
    """What eq. 5 needs of one K curve under one objective, independent of μ and p.

    Built once per curve (``prepare_curve``) and reused by every estimate answered from
    it: the Hermite slopes, the fall intervals and, for ``fall_probability``, K with 0 on
    the fall points.
    """

    objective: str
    code: int
    grid_lo: float
    grid_hi: float
    step: float
    values: np.ndarray
    slopes: np.ndarray
    fall_lo: np.ndarray
    fall_hi: np.ndarray
    k_max: float
    with_falls: bool
    k_at_zero: float


def prepare_curve(k_grid: np.ndarray, k_values: np.ndarray, fell: np.ndarray | None = None,
                  objective: str = 'expected_cost') -> PreparedCurve:
    """Prepare a uniform-grid K curve for ``optimal_height`` (see PreparedCurve)."""
    if objective not in OBJECTIVES:
        raise ValueError(f'unknown objective {objective!r}; choose from {OBJECTIVES}')
    k_grid = np.asarray(k_grid, dtype=float)
    k_values = np.ascontiguousarray(k_values, dtype=float)
    risk = objective == 'fall_probability'
    if risk and fell is None:
        raise ValueError('the fall_probability objective needs the fall mask of the grid')
    step = float(k_grid[1] - k_grid[0])
    if fell is None:
        fall_lo = fall_hi = np.zeros(0)
    else:
        fall_lo, fall_hi = fall_intervals(k_grid, fell)
    values = np.where(np.asarray(fell, dtype=bool), 0.0, k_values) if risk else k_values
    values = np.ascontiguousarray(values)
    for array in (values, fall_lo, fall_hi):
        array.flags.writeable = False            # shared by every estimate of the curve
    slopes = hermite_slopes(values, step)
    slopes.flags.writeable = False
    return PreparedCurve(objective, OBJECTIVES.index(objective), float(k_grid[0]),
                         float(k_grid[-1]), step, values, slopes, fall_lo, fall_hi,
                         float(values.max()), fell is not None,
                         float(k_values[np.argmin(np.abs(k_grid))]))


def _quadrature(distribution: Distribution, spacing: float):
    """Return the nodes and weights of p, memoised for the few p an estimate stream has.

    Read-only arrays either way, so that the kernels see one array type (numba compiles
    read-only and writable arrays separately).
    """
    key = (distribution, spacing)
    try:
        return _QUADRATURE[key]
    except KeyError:
        hashable = True
    except TypeError:                            # an unhashable stand-in distribution
        hashable = False
    nodes, weights = distribution.quadrature(spacing)
    nodes = np.array(nodes, dtype=float)
    weights = np.array(weights, dtype=float)
    nodes.flags.writeable = weights.flags.writeable = False
    if hashable:
        if len(_QUADRATURE) >= QUADRATURE_MEMO:
            _QUADRATURE.pop(next(iter(_QUADRATURE)), None)   # oldest first
        _QUADRATURE[key] = (nodes, weights)
    return nodes, weights


QUADRATURE_MEMO = 64
_QUADRATURE: dict = {}


def optimal_height(mu: float, distribution: Distribution, k_grid: np.ndarray | None,
                   k_values: np.ndarray | None, refine_iterations: int = 40,
                   constant_outside: bool = False, fell: np.ndarray | None = None,
                   objective: str = 'expected_cost', fall_weight: float = 1.0,
                   prepared: PreparedCurve | None = None,
                   search_step: float | None = None) -> Optimum:
    """Minimise J over the support of ``distribution``, given K on a uniform grid.

    ``k_grid`` must be uniform and cover [−l, l] (l = distribution width), unless
    ``constant_outside``: then K beyond the grid is its end value (used where the
    grid stops at a width beyond which every run falls). Among equal minima the
    offset closest to 0 (trusting μ) wins. ``fell`` (the grid's fall mask) gives
    the predicted fall probabilities; the ``fall_probability`` objective needs it
    and weighs P_fall by ``fall_weight``. ``prepared`` (``prepare_curve`` of the same
    grid, values, mask and objective) replaces those four and saves their set-up.
    ``search_step``: the δ grid's spacing, the quadrature's twice as fine (default: the K
    grid's step). A K curve finer than the search needs (a K table's, whose fine grid
    places the fall cliffs) is then read at that coarser spacing; under the risk-aware
    objective the cliffs still enter P_fall exactly, through the CDF at their fine
    positions (under eq. 5 they are sampled by the coarser quadrature).
    """
    if prepared is None:
        prepared = prepare_curve(k_grid, k_values, fell, objective)
    c = prepared
    lo, hi = distribution.support()
    if hi - lo <= 0.0:
        return Optimum(mu, 0.0, c.k_at_zero, np.nan, np.zeros(1), np.zeros(1),
                       objective=c.objective)
    width = hi - lo
    if not constant_outside and (c.grid_lo > -width + 1e-12 * max(1.0, width)
                                 or c.grid_hi < width - 1e-12 * max(1.0, width)):
        raise ValueError(f'K grid [{c.grid_lo:.4g}, {c.grid_hi:.4g}] does not cover '
                         f'±{width:.4g}')
    step = c.step if search_step is None else max(float(search_step), c.step)
    nodes, weights = _quadrature(distribution, 0.5 * step)
    kind, p0, p1 = distribution.cdf_parameters()
    n_delta = max(3, int(math.ceil(width / step)) + 1)
    deltas = np.linspace(lo, hi, n_delta)
    if lo < 0.0 < hi and not np.any(deltas == 0.0):
        deltas = np.sort(np.append(deltas, 0.0))
    costs, delta, cost, at_mu, p_opt, p_mu = _optimum(
        c.code, c.grid_lo, c.step, c.values, c.slopes, nodes, weights, deltas,
        refine_iterations, kind, p0, p1, c.fall_lo, c.fall_hi, float(fall_weight), c.k_max,
        c.with_falls)
    return Optimum(mu + delta, float(delta), float(cost), float(at_mu), deltas, costs,
                   float(p_opt), float(p_mu), c.objective)


def objective_at(distribution: Distribution, prepared: PreparedCurve, delta: float,
                 fall_weight: float = 1.0) -> tuple[float, float]:
    """(J(δ), P_fall(δ)) of one prepared curve at a given offset δ (no search).

    P_fall is NaN for a curve prepared without its fall mask.
    """
    c = prepared
    nodes, weights = _quadrature(distribution, 0.5 * c.step)
    kind, p0, p1 = distribution.cdf_parameters()
    cost = _objective_at(c.code, c.grid_lo, c.step, c.values, c.slopes, nodes, weights,
                         float(delta), kind, p0, p1, c.fall_lo, c.fall_hi, float(fall_weight),
                         c.k_max)
    p_fall = math.nan
    if c.with_falls:
        p_fall = _fall_mass(kind, p0, p1, nodes, weights, c.fall_lo, c.fall_hi, float(delta))
    return float(cost), float(p_fall)


def quantile_nodes(distribution: Distribution, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` nodes of equal probability: p's quantiles at (i + ½)/count, weights 1/count.

    For a few costly evaluations of an integrand with steps (a fall or not), equal
    mass per node weighs every part of p alike; a Simpson rule on as few nodes
    alternates weights 4 : 2, so a fall cliff between two nodes counts double or half
    depending on where it lies. The quantiles come from p's own fine quadrature (the
    midpoint CDF, interpolated). Empirical p: its own samples and weights.
    """
    if count < 1:
        raise ValueError('count must be >= 1')
    if isinstance(distribution, Empirical):
        return distribution.quadrature(0.0)
    nodes, weights = distribution.quadrature(distribution.width / 2000)
    cdf = np.cumsum(weights) - 0.5 * weights
    levels = (np.arange(count) + 0.5) / count
    return np.interp(levels, cdf, nodes), np.full(count, 1.0 / count)


def make_distribution(kind: str, sigma: float, n_sigma: float = 3.0) -> Distribution:
    """Make the configured distribution family for a perceived σ."""
    if kind == 'truncated_gaussian':
        return TruncatedGaussian(sigma, n_sigma)
    if kind == 'uniform':
        return Uniform.from_sigma(sigma)
    raise ValueError(f'unknown distribution {kind!r}')
