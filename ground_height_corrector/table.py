"""K table: K(z̃) precomputed on a grid of gaits, interpolated during walking. No ROS.

The paper (Sec. V-B) proposes computing K offline and interpolating it online.
A table holds, for every node of a (step length s, step duration T, swing
height h) grid at one double-support ratio, the configured cost K(z̃) and the
fall indicator (1: the run falls) on one z̃ grid, and the gait's periodic state
(a warm start for exact solves). A gait inside the grid is answered from the
multilinear interpolation of the eight surrounding curves, node value by node
value (no simulation): interpolated, the fall indicator is the fraction f ∈ [0, 1]
of the surrounding gaits (by weight) that fall at z̃; z̃ counts as a fall where
f ≥ 1/2 (the cliff moves linearly between the nodes' cliffs). For the risk-aware
objective (``indicator.objective`` fall_probability, which needs K only where
the run walks), K at a walking z̃ is the weighted mean over the corners that walk
there — the plain mean would mix the fall penalty into E[K | no fall]. That
objective's optimum is set by where the cliffs are, so the solver answers it by
default with the cliff positions interpolated instead (``KTable.curve`` with
``cliffs``; measured in doc/table/interpolation.md).

z̃ grid: the solver simulates ±l(σ) with ``grid_points`` samples. The table's
grid spans ±l(σ_max), the widest σ it serves, at the spacing the solver uses
for σ_min, the narrowest: every σ in [σ_min, σ_max] is answered on a sub-grid
(every k-th node, z̃ = 0 included) at least as fine as the exact solve's.

A table is only valid for the model that built it: the file stores a
fingerprint (SHA-256) of every parameter K depends on — robot, contact,
stabiliser, simulation, falls, indicator (K is the configured cost, and the
objective says how it is read) and the double-support ratio — and ``load``
refuses a table whose fingerprint differs, naming the parameters that differ.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import time
import zipfile

import numpy as np

from ground_height_corrector.model.params import ConfigError, fingerprint_values

FORMAT = 'ground_height_corrector K table'
VERSION = 2                        # 2: the fall indicator beside K
AXES = ('step_length', 'step_duration', 'swing_height')
# Parameter groups K depends on (walking is a table axis, except the ratio).
MODEL_GROUPS = ('robot', 'contact', 'stabilizer', 'calibration', 'simulation', 'falls',
                'indicator')
# The default grid: the smallest of the interpolation study that keeps z_exp within
# 0.2 mm of the exact 161-point solve for σ = 5 and 10 mm over Table I's range.
DEFAULT_AXES = {'step_length': (0.25, 0.45, 5), 'step_duration': (0.7, 0.9, 3),
                'swing_height': (0.025, 0.035, 5)}
DEFAULT_SIGMAS = (0.005, 0.01)     # [m] σ range served
_NODE_TOLERANCE = 1e-9             # relative: a gait this close to a bound is inside


class TableError(ConfigError):
    """A K table that cannot be used: missing, truncated, corrupt or for another model."""


def model_parameters(config) -> dict:
    """Every parameter K depends on, as plain JSON-able values (the fingerprint's input)."""
    values = {group: dataclasses.asdict(getattr(config, group)) for group in MODEL_GROUPS}
    values['indicator'] = {k: list(v) if isinstance(v, tuple) else v
                           for k, v in values['indicator'].items()}
    values['walking'] = {'double_support_ratio': config.walking.double_support_ratio}
    return fingerprint_values(values)


def fingerprint(config) -> str:
    """SHA-256 of ``model_parameters`` (canonical JSON, floats in full precision)."""
    text = json.dumps(model_parameters(config), sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(f'{VERSION}:{text}'.encode()).hexdigest()


def parse_axis(text: str, name: str) -> np.ndarray:
    """``a:b:n`` -> n equally spaced values from a to b (``a`` alone: one value)."""
    parts = text.split(':')
    try:
        if len(parts) == 1:
            values = np.array([float(parts[0])])
        elif len(parts) == 3:
            values = np.linspace(float(parts[0]), float(parts[1]), int(parts[2]))
        else:
            raise ValueError
    except ValueError:
        raise ConfigError(f'--{name.replace("_", "-")} {text!r}: expected a:b:n or a '
                          'single value') from None
    if values.size < 1 or not np.all(np.isfinite(values)) or np.any(np.diff(values) <= 0):
        raise ConfigError(f'--{name.replace("_", "-")} {text!r}: need n >= 1 increasing '
                          'finite values')
    return values


def z_grid(config, sigma_min: float, sigma_max: float) -> np.ndarray:
    """Return the table's z̃ grid: ±l(σ_max) at the solver's spacing for σ_min (see above)."""
    from ground_height_corrector.solver import Solver
    solver = Solver(config)
    widest = solver.half_width(sigma_max)
    spacing = solver.spacing(solver.half_width(sigma_min))
    half_nodes = int(math.ceil(widest / spacing - 1e-9))
    return spacing * np.arange(-half_nodes, half_nodes + 1)


@dataclasses.dataclass(frozen=True)
class KTable:
    """K(z̃) on a gait grid; see the module docstring. Immutable, safe from any thread."""

    axes: tuple            # three ascending 1-D arrays: s [m], T [s], h [m]
    z: np.ndarray          # uniform z̃ grid [m], symmetric, z̃ = 0 at the centre
    k: np.ndarray          # (len s, len T, len h, len z) K values
    falls: np.ndarray      # (len s, len T, len h, len z) fall indicator, 1.0 = falls
    periodic: np.ndarray   # (len s, len T, len h, 4) periodic states
    double_support_ratio: float
    sigma_range: tuple     # (σ_min, σ_max) [m] served
    fingerprint: str
    model: dict            # model_parameters of the config that built it
    build_seconds: float = math.nan
    # Per node curve, what the cliff interpolation needs of it (see _node_cliffs).
    _cliff_memo: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                          compare=False)

    @property
    def spacing(self) -> float:
        """z̃ spacing [m]."""
        return float(self.z[1] - self.z[0])

    @property
    def gaits(self) -> int:
        """Number of gait nodes."""
        return int(np.prod(self.k.shape[:3]))

    def contains(self, walking: dict) -> bool:
        """Tell whether a gait lies inside the grid (and has the table's ratio)."""
        if not math.isclose(walking['double_support_ratio'], self.double_support_ratio,
                            rel_tol=1e-12, abs_tol=1e-15):
            return False
        for axis, name in zip(self.axes, AXES):
            v, slack = walking[name], _NODE_TOLERANCE * max(1.0, abs(axis[-1]))
            if not (axis[0] - slack <= v <= axis[-1] + slack):
                return False
        return True

    def _corners(self, walking: dict):
        """Yield indices and weights of the 2^3 surrounding nodes (multilinear)."""
        per_axis = []
        for axis, name in zip(self.axes, AXES):
            if axis.size == 1:
                per_axis.append(((0, 1.0),))
                continue
            v = min(max(walking[name], axis[0]), axis[-1])
            i = int(min(np.searchsorted(axis, v, side='right') - 1, axis.size - 2))
            w = (v - axis[i]) / (axis[i + 1] - axis[i])
            per_axis.append(((i, 1.0 - w), (i + 1, w)))
        for (i, wi) in per_axis[0]:
            for (j, wj) in per_axis[1]:
                for (m, wm) in per_axis[2]:
                    weight = wi * wj * wm
                    if weight != 0.0:
                        yield (i, j, m), weight

    def _interpolate(self, values: np.ndarray, walking: dict) -> np.ndarray:
        out = None
        for index, weight in self._corners(walking):
            term = weight * values[index]
            out = term if out is None else out + term
        return out

    def curve(self, walking: dict, cliffs: bool = False) -> np.ndarray:
        """K on ``z`` for a gait inside the table (multilinear in s, T, h).

        Plain multilinear interpolation of two curves whose fall cliffs lie at
        different z̃ makes a staircase: a z̃ where one node falls and the other
        does not gets a K between the fall penalty and the walking value. With
        ``cliffs``, the cliff positions (the last falling node on each side of
        z̃ = 0) are interpolated instead, every node curve is extended flat past its
        own cliff for the walking part, and K beyond the interpolated cliffs is the
        fall penalty: one sharp cliff moving with the gait, as the exact curves
        have. Node curves with a walking run beyond a cliff use the plain form.
        Which is better depends on the objective (doc/table/interpolation.md);
        the solver picks it (``Solver(table_cliffs=...)``).
        """
        out = self._cliff_curve(walking) if cliffs else None
        return sum(w * self.k[index] for index, w in self._corners(walking)) \
            if out is None else out

    def _cliff_curve(self, walking: dict) -> np.ndarray | None:
        """K with the cliff positions interpolated (see ``curve``), or None if not applicable."""
        penalty = float(self.model['indicator']['fall_penalty'])
        nodes = np.arange(self.z.size)
        inner = np.zeros(self.z.size)
        left = right = 0.0
        for index, w in self._corners(walking):
            cliffs = self._node_cliffs(index)
            if cliffs is None:
                return None
            lo, hi, extended = cliffs
            inner += w * extended
            left += w * lo
            right += w * hi
        out = inner
        out[nodes <= math.floor(left + 0.5)] = penalty
        out[nodes >= math.floor(right + 0.5)] = penalty
        return out

    def _node_cliffs(self, index: tuple):
        """(lo, hi, K extended flat past them) of one node curve, or None; memoised.

        lo / hi: the last falling grid index left of z̃ = 0 / the first right of it
        (−1 / n where none falls). None where a walking run lies beyond a cliff or
        nothing walks between them: the plain interpolation applies then.
        """
        memo = self._cliff_memo
        if index in memo:
            return memo[index]
        k = self.k[index]
        fell = self.falls[index] > 0.5
        n, centre = self.z.size, self.z.size // 2
        lo = int(np.max(np.nonzero(fell[:centre])[0], initial=-1))
        hi = centre + int(np.min(np.nonzero(fell[centre:])[0], initial=n - centre))
        if not (np.all(fell[:lo + 1]) and np.all(fell[hi:])) or hi - lo < 2:
            result = None
        else:
            extended = k[np.clip(np.arange(n), lo + 1, hi - 1)]
            extended.flags.writeable = False
            result = (lo, hi, extended)
        memo[index] = result
        return result

    def fall_fraction(self, walking: dict) -> np.ndarray:
        """Interpolated fall indicator on ``z``: the weighted share of corner gaits falling."""
        return self._interpolate(self.falls, walking)

    def answer_curve(self, walking: dict, objective: str, cliffs: bool = False
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(K, fall mask) on ``z`` for a gait inside the table, as ``objective`` reads them.

        A z̃ falls where the interpolated fall indicator is ≥ 1/2 (with ``cliffs``:
        beyond the interpolated cliffs, where the corner curves have one cliff on
        each side). ``expected_cost`` (eq. 5) averages K with the
        fall penalty in it, so K is the plain interpolation; ``fall_probability`` uses
        K only where the run walks, so K there is the mean over the corners that walk
        (see the module docstring).
        """
        k = self._cliff_curve(walking) if cliffs else None
        if k is not None:
            return k, k >= float(self.model['indicator']['fall_penalty'])
        k = self.curve(walking)
        walks = 1.0 - self.fall_fraction(walking)
        fell = walks <= 0.5
        if objective == 'fall_probability':
            walking_k = sum(w * self.k[index] * (1.0 - self.falls[index])
                            for index, w in self._corners(walking))
            k = np.where(fell, k, walking_k / np.where(fell, 1.0, walks))
        return k, fell

    def periodic_state(self, walking: dict) -> np.ndarray:
        """Interpolated periodic state (a Newton warm start, not an answer)."""
        return self._interpolate(self.periodic, walking)

    def serves(self, sigma: float) -> bool:
        """Tell whether σ lies in the served range."""
        lo, hi = self.sigma_range
        return lo * (1.0 - 1e-9) <= sigma <= hi * (1.0 + 1e-9)

    def subgrid(self, half_width: float, spacing: float) -> slice:
        """Slice of ``z`` spanning ±half_width no coarser than ``spacing`` (None: too wide)."""
        stride = max(1, int(math.floor(spacing / self.spacing + 1e-9)))
        centre = self.z.size // 2
        n = int(math.ceil(half_width / (stride * self.spacing) - 1e-9))
        if centre - n * stride < 0:
            return None
        return slice(centre - n * stride, centre + n * stride + 1, stride)

    @property
    def nbytes(self) -> int:
        """Memory of the arrays [bytes]."""
        return int(self.k.nbytes + self.falls.nbytes + self.periodic.nbytes + self.z.nbytes
                   + sum(a.nbytes for a in self.axes))

    # -- files ------------------------------------------------------------------------
    def save(self, path: str) -> None:
        """Write the table atomically (a temporary file renamed over ``path``)."""
        meta = {'format': FORMAT, 'version': VERSION, 'fingerprint': self.fingerprint,
                'model': self.model, 'double_support_ratio': self.double_support_ratio,
                'sigma_range': list(self.sigma_range), 'axes': list(AXES),
                'build_seconds': self.build_seconds}
        directory = os.path.dirname(os.path.abspath(path))
        tmp = os.path.join(directory, f'.{os.path.basename(path)}.{os.getpid()}.tmp')
        try:
            with open(tmp, 'wb') as stream:
                np.savez_compressed(stream, meta=np.array(json.dumps(meta)), z=self.z, k=self.k,
                                    falls=self.falls.astype(np.uint8), periodic=self.periodic,
                                    step_length=self.axes[0],
                                    step_duration=self.axes[1], swing_height=self.axes[2])
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


def load(path: str, config=None) -> KTable:
    """Read a table; with ``config``, refuse one built for another model. Raises TableError."""
    if not os.path.isfile(path):
        raise TableError(f'K table {path}: no such file')
    try:
        with np.load(path, allow_pickle=False) as data:
            names = ('meta', 'z', 'k', 'falls', 'periodic', *AXES)
            arrays = {name: data[name] for name in names}
        meta = json.loads(str(arrays['meta']))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            json.JSONDecodeError) as exc:
        raise TableError(f'K table {path} is truncated or corrupt ({type(exc).__name__}: '
                         f'{exc}); build it again with `table build`') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise TableError(f'{path} is not a K table of this package')
    if meta.get('version') != VERSION:
        raise TableError(f'K table {path} has format version {meta.get("version")}, this '
                         f'version reads {VERSION}; build it again with `table build`')
    table = _checked(path, meta, arrays)
    if config is not None and table.fingerprint != fingerprint(config):
        raise TableError(f'K table {path} was built for another model: '
                         f'{_differences(table.model, model_parameters(config))}; build it '
                         'again for this configuration with `table build`')
    return table


def _checked(path, meta, arrays) -> KTable:
    """Build the KTable of a file's contents, checking shapes and values."""
    axes = tuple(np.asarray(arrays[name], dtype=float) for name in AXES)
    z, k, falls, periodic = (np.asarray(arrays[n], dtype=float)
                             for n in ('z', 'k', 'falls', 'periodic'))
    shape = tuple(a.size for a in axes)
    problems = []
    if any(a.ndim != 1 or a.size < 1 or np.any(np.diff(a) <= 0) for a in axes):
        problems.append('gait axes not ascending')
    if z.ndim != 1 or z.size < 3 or z.size % 2 == 0 or not np.allclose(
            np.diff(z), z[1] - z[0], rtol=1e-9, atol=0.0) or abs(z[z.size // 2]) > 1e-12:
        problems.append('z grid not uniform, odd and centred on 0')
    if (k.shape != shape + (z.size,) or falls.shape != k.shape
            or periodic.shape != shape + (4,)):
        problems.append(f'curve array shape {k.shape} does not match the axes {shape}')
    elif not (np.all(np.isfinite(k)) and np.all(np.isfinite(periodic))):
        problems.append('non-finite values')
    elif not np.all((falls == 0.0) | (falls == 1.0)):
        problems.append('fall indicator not 0 or 1')
    try:
        sigma_range = tuple(float(v) for v in meta['sigma_range'])
        ratio = float(meta['double_support_ratio'])
        digest, model = str(meta['fingerprint']), dict(meta['model'])
    except (KeyError, TypeError, ValueError):
        problems.append('incomplete header')
    if problems:
        raise TableError(f'K table {path} is corrupt: {"; ".join(problems)}')
    return KTable(axes, z, k, falls, periodic, ratio, sigma_range, digest, model,
                  float(meta.get('build_seconds', math.nan)))


def _differences(built: dict, current: dict) -> str:
    """Say which model parameters differ between two ``model_parameters``."""
    diffs = []
    for group in sorted(set(built) | set(current)):
        a, b = built.get(group, {}), current.get(group, {})
        for name in sorted(set(a) | set(b)):
            if a.get(name) != b.get(name):
                diffs.append(f'{group}.{name} {a.get(name)!r} in the table, '
                             f'{b.get(name)!r} configured')
    return '; '.join(diffs[:6]) + (' …' if len(diffs) > 6 else '') or 'fingerprint differs'


def use_configured(config, log_warning=None) -> KTable | None:
    """Return the table ``solver.table_file`` names, or None (empty; or unusable and not required).

    An unusable file raises TableError when ``solver.table_required``; otherwise the
    reason goes to ``log_warning`` and the solver runs without a table.
    """
    path = config.solver.table_file
    if not path:
        return None
    try:
        return load(os.path.expanduser(path), config)
    except TableError as exc:
        if config.solver.table_required:
            raise
        if log_warning is not None:
            log_warning(f'{exc}; running without a table (solver.table_required is false)')
        return None


# -- building ---------------------------------------------------------------------------

_BUILD: dict = {}


def _build_init(values: dict, z) -> None:
    """Worker set-up: one numba thread (the processes are the parallelism), the config."""
    import numba

    from ground_height_corrector.model.params import from_dict
    numba.set_num_threads(1)
    _BUILD.update(config=from_dict(values), z=z)


def _build_one(gait: tuple) -> tuple:
    """K on the table grid and the periodic state of one gait (a worker process)."""
    from ground_height_corrector.model.scenario import Scenario
    config = _BUILD['config'].with_walking(dict(zip(AXES, gait)))
    try:
        scenario = Scenario(config)
    except RuntimeError as exc:
        return gait, None, None, str(exc)
    k, fell, _ = scenario.cost_and_falls(_BUILD['z'], parallel=False)
    return gait, (k, fell), scenario.initial_state, None


def build(config, axes: dict | None = None, sigma_range=DEFAULT_SIGMAS, processes: int = 0,
          progress=None) -> KTable:
    """Simulate K for every gait of the grid, in ``processes`` processes (0: one per core).

    Every node is an exact, cold-started solve (bit for bit what a Solver without
    warm start computes on the same z̃: K and the fall mask). A gait whose flat walk
    falls is an error.
    """
    axes = {**{n: np.linspace(*DEFAULT_AXES[n]) for n in AXES}, **(axes or {})}
    axis_values = tuple(np.asarray(axes[n], dtype=float) for n in AXES)
    sigma_min, sigma_max = (float(v) for v in sigma_range)
    if not 0.0 < sigma_min <= sigma_max:
        raise ConfigError(f'σ range {sigma_range}: need 0 < σ_min <= σ_max')
    for name, values in zip(AXES, axis_values):
        config.with_walking({name: float(values[0])})      # range checks, clear errors
        config.with_walking({name: float(values[-1])})
    z = z_grid(config, sigma_min, sigma_max)
    shape = tuple(a.size for a in axis_values)
    gaits = [tuple(float(a[i]) for a, i in zip(axis_values, index))
             for index in np.ndindex(*shape)]
    k = np.empty(shape + (z.size,))
    falls = np.empty(shape + (z.size,))
    periodic = np.empty(shape + (4,))
    processes = processes or os.cpu_count() or 1
    start = time.perf_counter()
    results = {}
    if processes > 1:
        ctx = multiprocessing.get_context('spawn')
        with ctx.Pool(processes, initializer=_build_init, initargs=(config.as_dict(), z)) as pool:
            for result in pool.imap_unordered(_build_one, gaits, chunksize=1):
                results[result[0]] = result
                if progress is not None:
                    progress.advance()
    else:
        _build_init(config.as_dict(), z)
        for gait in gaits:
            results[gait] = _build_one(gait)
            if progress is not None:
                progress.advance()
    for index, gait in zip(np.ndindex(*shape), gaits):
        _, curve, state, error = results[gait]
        if error is not None:
            raise ConfigError(f'the model falls on flat ground at '
                              f'{dict(zip(AXES, gait))}: {error}; shrink the table range')
        (k[index], falls[index]), periodic[index] = curve, state
    return KTable(axis_values, z, k, falls, periodic,
                  float(config.walking.double_support_ratio),
                  (sigma_min, sigma_max), fingerprint(config), model_parameters(config),
                  time.perf_counter() - start)
