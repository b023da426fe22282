"""How wrong the height sensor really is, learned from touchdowns (no ROS).

After every touchdown the walking controller knows where the ground really was, z_touch
(measured with a noise σ_t of its own). Paired with the estimate (μ, σ) that foothold was
planned from, each touchdown gives a residual e = z_touch − μ. The sensor-error model is

    e_i = b + c σ_i ε_i + σ_t η_i,     ε_i, η_i ~ N(0, 1)   ⇒   e_i ~ N(b, v_i),
    v_i = c² σ_i² + σ_t²,

b the sensor's bias (with the sign of a correction: the ground is at μ + b on average) and c
the ratio of its real noise to the σ it claims. The solver then plans with p = N(μ + b,
(c σ)²) — the touchdown noise σ_t is in the residuals, not in the sensor, so it is left out.

Estimator (weighted maximum likelihood). Touchdown i of the n kept in a frame has the
forgetting weight a_i = λ^(n−1−i), λ = 1 − 1/W (W = ``window``), times a robustness weight
w_i; with α_i = a_i w_i the weighted log-likelihood is

    L(b, c²) = Σ α_i [−½ log v_i − (e_i − b)² / (2 v_i)].

∂L/∂b = 0 gives the weighted mean  b = Σ (α_i / v_i) e_i / Σ (α_i / v_i).
∂L/∂c² = Σ α_i σ_i² ((e_i − b)² − v_i) / (2 v_i²) = 0 reads, with u_i² = (e_i − b)² / v_i
and g_i = σ_i² / v_i,  Σ α_i g_i (u_i² − 1) = 0, solved by the fixed point
c² ← c² Σ α_i g_i u_i² / Σ α_i g_i (exact in one step when σ_t = 0: c² is then the weighted
mean of ((e_i − b)/σ_i)²). b and c are iterated together; c is held in [scale_min,
scale_max] during the iteration (the likelihood is unimodal in c² for fixed b and w, so that
is the bounded maximum), b is clamped to ±bias_bound afterwards.

Robustness. A foot on a stone gives one huge residual. w_i is the posterior probability
that touchdown i is an inlier under a contamination model whose outlier density equals the
inlier density at |u| = k (k = ``outlier_threshold``):

    w(u) = 1 / (1 + exp((u² − k²) / 2)),

1 for |u| ≪ k, ½ at k, and vanishing beyond (6σ: 1e−6), so a stone has no influence on b
or c (a Huber weight would still move b by ~k σ ε for an outlier fraction ε). Redescending
weights need a start inside the inliers' basin, so every fit starts from a high-breakdown
estimate — the weighted median of e (weights a_i / √(σ_i² + σ_t²)) and the weighted median
of |e − b| / σ over Φ⁻¹(¾) for c — and then iterates the weights with b and c (EM: w is the
E step, the two equations above the M step). That also makes a real change of the bias
followed, not rejected: once the new level holds half the forgetting weight, the median is
there. Under pure Gaussian data the weights cut the tails, so the scale equation uses
u² − κ with κ = E[w u²] / E[w] (u ~ N(0, 1)), which makes c consistent.

Uncertainty (sandwich of the estimating equations, weights held fixed):

    Var b = Σ α_i² / v_i / (Σ α_i / v_i)²,
    Var c² = 2 Σ α_i² g_i² / (Σ α_i g_i²)²,    sd c = sd c² / (2 c),

i.e. with equal σ_i and σ_t = 0: v / n_eff and c / √(2 n_eff), n_eff = (Σ α)² / Σ α² the
effective sample size (≈ 2W − 1 for a long stream). Touchdowns whose forgetting weight fell
below 10⁻³ are dropped (``model.params.sensor_history_length``).

The empirical mode also learns the shape: the normalised inlier residuals r_i = (e_i − b) /
√v_i (unit variance under the model; dividing by √v_i rather than c σ_i deflates the
touchdown noise) give p of the sensor error for a new σ as the samples c σ r_i around μ + b,
weighted by a_i — used once a frame has ``empirical_min_samples`` touchdowns.

Keys. One model per ``header.frame_id`` of the estimates: a bias is a height offset between
the sensor's map and the frame the feet measure in, so it belongs to that frame (two maps
drift differently), and the touchdown height is reported in the estimate's frame anyway.
At most ``MAX_FRAMES`` frames are kept (least recently used dropped, counted).

Pairing. ``record_estimate`` keeps the last ``ESTIMATES_PER_FRAME`` estimates per frame;
``touchdown`` pairs by exact frame and stamp (the stamp of the estimate the foothold was
planned from) and returns one of ``TOUCHDOWN_REASONS``.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import math
import os
import tempfile
import time
from typing import Any, Callable, NamedTuple

import numpy as np

from ground_height_corrector.model.params import sensor_history_length as history_length
from ground_height_corrector.optimize import Empirical

MODES = ('off', 'bias_scale', 'empirical')
MODES_IN_USE = ('off', 'waiting', 'bias_scale', 'empirical')
TOUCHDOWN_REASONS = ('accepted', 'non_finite', 'absurd', 'unpaired', 'duplicate', 'late')
REJECT_REASONS = TOUCHDOWN_REASONS[1:]
LOAD_REASONS = ('missing', 'unreadable', 'corrupt', 'incompatible')
MAX_FRAMES = 16
ESTIMATES_PER_FRAME = 64
SIGMA_LIMIT = 10.0            # [m] a σ above this carries nothing to learn from
STATE_FORMAT = 'ground_height_corrector.sensor_model'
STATE_VERSION = 1
MAD_TO_SD = 0.6744897501960817  # Φ⁻¹(3/4): median |u| of N(0, 1)
# Parameters that cannot change while the model runs: the history's size and the meaning
# of a stored touchdown (the state file's fingerprint), and the file itself.
READ_ONLY = ('window', 'touchdown_sigma', 'max_residual', 'state_file')


def inlier_weight(u2: np.ndarray, threshold: float) -> np.ndarray:
    """w(u) = 1 / (1 + exp((u² − k²) / 2)): the posterior inlier probability (module doc)."""
    return 1.0 / (1.0 + np.exp(np.minimum(0.5 * (u2 - threshold * threshold), 700.0)))


def consistency(threshold: float) -> float:
    """κ = E[w u²] / E[w] for u ~ N(0, 1): makes the robust c consistent at Gaussian data."""
    u = np.linspace(0.0, 12.0, 24001)
    density = np.exp(-0.5 * u * u)
    w = inlier_weight(u * u, threshold) * density
    return float(np.trapezoid(w * u * u, u) / np.trapezoid(w, u))


def weighted_median(x: np.ndarray, weights: np.ndarray) -> float:
    """Smallest x whose cumulative weight reaches half the total."""
    order = np.argsort(x, kind='stable')
    cumulative = np.cumsum(weights[order])
    return float(x[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


@dataclasses.dataclass(frozen=True)
class Fit:
    """The learned model of one frame (b, c unclamped by ``bias_bound``)."""

    bias: float               # b [m]
    scale: float              # c [-]
    bias_sd: float            # [m]
    scale_sd: float           # [-]
    effective_samples: float  # n_eff = (Σ α)² / Σ α²
    residuals: np.ndarray     # r_i of the inliers (|u| < k), oldest first
    residual_weights: np.ndarray  # their forgetting weights a_i
    iterations: int


def fit(e: np.ndarray, sigma: np.ndarray, window: int, touchdown_sigma: float,
        threshold: float, scale_min: float, scale_max: float, kappa: float,
        max_iterations: int = 60, tolerance: float = 1e-10) -> Fit:
    """Robust weighted ML of b, c from residuals e and claimed σ, oldest first (module doc)."""
    n = e.size
    a = (1.0 - 1.0 / window) ** np.arange(n - 1, -1, -1, dtype=float)
    st2 = touchdown_sigma * touchdown_sigma
    s2 = sigma * sigma
    b = weighted_median(e, a / np.sqrt(s2 + st2))
    c = weighted_median(np.abs(e - b) / sigma, a) / MAD_TO_SD
    c2 = min(max(c, scale_min), scale_max) ** 2
    lo2, hi2 = scale_min * scale_min, scale_max * scale_max
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        v = c2 * s2 + st2
        alpha = a * inlier_weight((e - b) ** 2 / v, threshold)
        precision = np.sum(alpha / v)
        b_new = float(np.sum(alpha * e / v) / precision) if precision > 0.0 else b
        u2 = (e - b_new) ** 2 / v
        g = s2 / v
        denominator = kappa * np.sum(alpha * g)
        c2_new = c2 * float(np.sum(alpha * g * u2)) / denominator if denominator > 0 else c2
        c2_new = min(max(c2_new, lo2), hi2)
        done = abs(b_new - b) <= tolerance and abs(c2_new - c2) <= tolerance * c2
        b, c2 = b_new, c2_new
        if done:
            break
    v = c2 * s2 + st2
    u2 = (e - b) ** 2 / v
    alpha = a * inlier_weight(u2, threshold)
    g = s2 / v
    sum_alpha = float(np.sum(alpha))
    precision = float(np.sum(alpha / v))
    bias_sd = math.sqrt(float(np.sum(alpha * alpha / v))) / precision if precision > 0 else 0.0
    info = float(np.sum(alpha * g * g))
    c = math.sqrt(c2)
    scale_sd = (math.sqrt(2.0 * float(np.sum((alpha * g) ** 2))) / info / (2.0 * c)
                if info > 0 else 0.0)
    n_eff = sum_alpha * sum_alpha / float(np.sum(alpha * alpha)) if sum_alpha > 0 else 0.0
    inliers = u2 < threshold * threshold
    return Fit(b, c, bias_sd, scale_sd, n_eff, (e[inliers] - b) / np.sqrt(v[inliers]),
               a[inliers], iterations)


class Correction(NamedTuple):
    """What to plan with: p of the ground height is ``distribution`` around ``mu``.

    ``distribution`` is None for the configured family with ``sigma``.
    """

    mu: float
    sigma: float
    distribution: Empirical | None
    mode: str                 # one of MODES_IN_USE


@dataclasses.dataclass(frozen=True)
class LoadProblem:
    """Why a state file was not loaded (the model starts fresh): a LOAD_REASONS key."""

    reason: str
    message: str


@dataclasses.dataclass
class _Pending:
    mu: float
    sigma: float
    received: float           # clock time it was recorded [s]
    paired: bool = False


class _FrameModel:
    """The touchdowns of one frame and their fit."""

    def __init__(self, history: int):
        self.samples: collections.deque = collections.deque(maxlen=history)
        self.fit: Fit | None = None


def _finite(*values) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


class SensorModel:
    """Pairs estimates with touchdowns, learns b, c (and the shape) per frame; see module doc.

    Not thread-safe: call it from one thread (the node's executor callbacks). Every method
    is cheap except ``touchdown``, which refits its frame (O(history) numpy work).
    """

    def __init__(self, params, clock: Callable[[], float] = time.monotonic):
        self.params = params
        self.clock = clock
        self._kappa = consistency(params.outlier_threshold)
        self._history = history_length(params.window)
        self._book: collections.OrderedDict[str, collections.OrderedDict] = \
            collections.OrderedDict()
        self._models: collections.OrderedDict[str, _FrameModel] = collections.OrderedDict()
        self._last_frame: str | None = None
        self.counts = dict.fromkeys(TOUCHDOWN_REASONS, 0)
        self.estimates_recorded = 0
        self.estimates_refused = 0
        self.frames_dropped = 0

    @classmethod
    def from_config(cls, config, clock: Callable[[], float] = time.monotonic) -> 'SensorModel':
        """Build from a Config's ``sensor_model`` group."""
        return cls(config.sensor_model, clock)

    # -- parameters ------------------------------------------------------------------------
    def configure(self, params) -> None:
        """Apply changed run-time parameters and refit; ValueError if a READ_ONLY one changed."""
        changed = [name for name in READ_ONLY
                   if getattr(params, name) != getattr(self.params, name)]
        if changed:
            raise ValueError(f'sensor_model.{changed[0]} cannot change while the model runs')
        self.params = params
        self._kappa = consistency(params.outlier_threshold)
        for model in self._models.values():
            self._refit(model)

    def fingerprint(self) -> str:
        """Hash of what a stored touchdown means: the state file is only valid under it."""
        p = self.params
        text = json.dumps({'version': STATE_VERSION, 'touchdown_sigma': p.touchdown_sigma,
                           'max_residual': p.max_residual}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # -- pairing -------------------------------------------------------------------------------
    def record_estimate(self, frame: str, stamp: int, mu: float, sigma: float) -> bool:
        """Keep an estimate (μ, σ) a touchdown may pair with; False if it cannot be used.

        ``stamp`` is the estimate's header stamp in integer nanoseconds. Needs a finite μ
        and 0 < σ ≤ SIGMA_LIMIT. A stamp recorded again replaces the earlier estimate unless
        a touchdown already paired with it.
        """
        if not (isinstance(stamp, int) and _finite(mu, sigma) and 0.0 < sigma <= SIGMA_LIMIT):
            self.estimates_refused += 1
            return False
        frame = str(frame)
        pending = self._book.pop(frame, None)
        if pending is None:
            pending = collections.OrderedDict()
            if len(self._book) >= MAX_FRAMES:
                self._book.popitem(last=False)
        self._book[frame] = pending
        old = pending.get(stamp)
        if old is not None and old.paired:
            self.estimates_refused += 1
            return False
        pending[stamp] = _Pending(float(mu), float(sigma), self.clock())
        pending.move_to_end(stamp)
        while len(pending) > ESTIMATES_PER_FRAME:
            pending.popitem(last=False)
        self.estimates_recorded += 1
        return True

    def touchdown(self, frame: str, stamp: int, z: float) -> str:
        """Pair a measured foothold height with its estimate and learn; a TOUCHDOWN_REASONS key.

        ``stamp`` is the stamp of the estimate the foothold was planned from. The first
        touchdown that finds its estimate uses it up (a second one is a duplicate), even
        if it is then rejected as late or absurd.
        """
        reason = self._pair(str(frame), stamp, z)
        self.counts[reason] += 1
        return reason

    def _pair(self, frame: str, stamp, z) -> str:
        if not _finite(z):
            return 'non_finite'
        entry = self._book.get(frame, {}).get(stamp) if isinstance(stamp, int) else None
        if entry is None:
            return 'unpaired'
        if entry.paired:
            return 'duplicate'
        entry.paired = True
        if self.clock() - entry.received > self.params.pairing_max_age:
            return 'late'
        e = float(z) - entry.mu
        if not (abs(e) <= self.params.max_residual):
            return 'absurd'
        model = self._models.pop(frame, None)
        if model is None:
            model = _FrameModel(self._history)
            if len(self._models) >= MAX_FRAMES:
                self._models.popitem(last=False)
                self.frames_dropped += 1
        self._models[frame] = model
        model.samples.append((e, entry.sigma))
        self._refit(model)
        self._last_frame = frame
        return 'accepted'

    def _refit(self, model: _FrameModel) -> None:
        if not model.samples:
            model.fit = None
            return
        data = np.array(model.samples, dtype=float)
        p = self.params
        result = fit(data[:, 0], data[:, 1], p.window, p.touchdown_sigma, p.outlier_threshold,
                     p.scale_min, p.scale_max, self._kappa)
        if _finite(result.bias, result.scale, result.bias_sd, result.scale_sd):
            model.fit = result          # else the previous fit stays (never non-finite)

    # -- use ---------------------------------------------------------------------------------
    def _usable(self, frame) -> tuple[Fit | None, int, str]:
        """(fit, samples, mode in use) of a frame."""
        model = self._models.get(str(frame)) if frame is not None else None
        n = len(model.samples) if model is not None else 0
        p = self.params
        if p.mode == 'off':
            return (model.fit if model else None), n, 'off'
        if model is None or model.fit is None or n < p.min_samples:
            return (model.fit if model else None), n, 'waiting'
        residuals = model.fit.residuals
        if p.mode == 'empirical' and n >= p.empirical_min_samples and residuals.size >= 2 \
                and residuals.max() > residuals.min():
            return model.fit, n, 'empirical'
        return model.fit, n, 'bias_scale'

    def bias_scale(self, frame) -> tuple[float, float]:
        """(b, c) as used: clamped to the bounds; (0, 1) while not in use."""
        result, _, mode = self._usable(frame)
        if mode in ('off', 'waiting'):
            return 0.0, 1.0
        p = self.params
        return (min(max(result.bias, -p.bias_bound), p.bias_bound),
                min(max(result.scale, p.scale_min), p.scale_max))

    def corrected(self, mu: float, sigma: float, frame: str) -> Correction:
        """Return what the solver should plan with for an estimate (μ, σ) in ``frame``.

        (μ + b, c σ, None, mode) in bias_scale mode; in empirical mode the distribution of
        the errors around μ + b for this σ (samples c σ r_i). (μ, σ, None, 'off'|'waiting')
        while the model is off or has too few touchdowns, or for a non-finite input.
        """
        if not _finite(mu, sigma):
            return Correction(mu, sigma, None, 'off')
        result, _, mode = self._usable(frame)
        if mode in ('off', 'waiting'):
            return Correction(mu, sigma, None, mode)
        b, c = self.bias_scale(frame)
        distribution = None
        if mode == 'empirical' and sigma > 0.0:
            distribution = Empirical(tuple((c * sigma) * result.residuals),
                                     tuple(result.residual_weights))
        return Correction(mu + b, c * sigma, distribution, mode)

    def stats(self, frame: str | None = None) -> dict[str, Any]:
        """Diagnostics: counters over all frames, and the model of one frame.

        ``frame`` defaults to the last frame a touchdown was accepted in. Undefined
        uncertainties (no touchdowns yet) are None.
        """
        frame = self._last_frame if frame is None else str(frame)
        result, n, mode = self._usable(frame)
        b, c = self.bias_scale(frame)
        out = {'mode': self.params.mode, 'mode_in_use': mode, 'frame': frame or '',
               'frames': len(self._models), 'frames_dropped': self.frames_dropped,
               'estimates_recorded': self.estimates_recorded,
               'estimates_refused': self.estimates_refused,
               'touchdowns': sum(self.counts.values()), 'paired': self.counts['accepted'],
               'rejected_total': sum(self.counts[r] for r in REJECT_REASONS)}
        out.update({f'rejected.{r}': self.counts[r] for r in REJECT_REASONS})
        out.update({'samples': n, 'bias_m': b, 'scale': c,
                    'fit_bias_m': result.bias if result else None,
                    'fit_scale': result.scale if result else None,
                    'bias_sd_m': result.bias_sd if result else None,
                    'scale_sd': result.scale_sd if result else None,
                    'effective_samples': result.effective_samples if result else 0.0})
        return out

    def reset(self, frame: str | None = None) -> None:
        """Forget what was learned (in one frame, or all); counters and pending estimates stay."""
        if frame is None:
            self._models.clear()
            self._last_frame = None
        else:
            self._models.pop(str(frame), None)

    # -- persistence ---------------------------------------------------------------------------
    def state(self) -> dict:
        """Return the learned state as a JSON-ready dict (the raw touchdowns; fits follow)."""
        return {'format': STATE_FORMAT, 'version': STATE_VERSION,
                'fingerprint': self.fingerprint(),
                'frames': {frame: [list(s) for s in model.samples]
                           for frame, model in self._models.items()}}

    def save(self, path: str) -> None:
        """Write the state atomically (see :func:`write_state`); raises OSError."""
        write_state(path, self.state())

    def load(self, path: str) -> LoadProblem | None:
        """Replace the learned state by the file's; None, or why it starts fresh instead.

        Never raises for a bad file: missing, unreadable, corrupt (not JSON, truncated, wrong
        shape, values a saved model cannot hold) or incompatible (other format, version or
        fingerprint) all give a fresh model and a LoadProblem.
        """
        self.reset()
        try:
            with open(path, encoding='utf-8') as stream:
                text = stream.read()
        except FileNotFoundError:
            return LoadProblem('missing', f'no sensor-model state file {path}; starting fresh')
        except (OSError, UnicodeDecodeError) as exc:
            return LoadProblem('unreadable', f'cannot read sensor-model state {path}: {exc}')
        try:
            frames = self._parse_state(json.loads(text))
        except ValueError as exc:         # json.JSONDecodeError is a ValueError
            return LoadProblem('corrupt', f'sensor-model state {path} is corrupt ({exc}); '
                               'starting fresh')
        except _Incompatible as exc:
            return LoadProblem('incompatible', f'sensor-model state {path}: {exc}; '
                               'starting fresh')
        for frame, samples in frames.items():
            model = _FrameModel(self._history)
            model.samples.extend(samples)
            self._refit(model)
            self._models[frame] = model
            self._last_frame = frame
        return None

    def _parse_state(self, doc) -> dict[str, list]:
        if not isinstance(doc, dict) or not isinstance(doc.get('frames'), dict):
            raise ValueError('not a sensor-model state')
        if doc.get('format') != STATE_FORMAT or doc.get('version') != STATE_VERSION:
            raise _Incompatible(f'format {doc.get("format")!r} version {doc.get("version")!r}, '
                                f'expected {STATE_FORMAT!r} version {STATE_VERSION}')
        if doc.get('fingerprint') != self.fingerprint():
            raise _Incompatible('saved under another touchdown_sigma or max_residual')
        if len(doc['frames']) > MAX_FRAMES:
            raise ValueError(f'more than {MAX_FRAMES} frames')
        frames = {}
        for frame, samples in doc['frames'].items():
            if not isinstance(samples, list):
                raise ValueError(f'frame {frame!r}: samples are not a list')
            for sample in samples:
                if not (isinstance(sample, list) and len(sample) == 2
                        and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                for v in sample)
                        and _finite(*sample) and abs(sample[0]) <= self.params.max_residual
                        and 0.0 < sample[1] <= SIGMA_LIMIT):
                    raise ValueError(f'frame {frame!r}: invalid sample {sample!r}')
            frames[frame] = [(float(e), float(s)) for e, s in samples[-self._history:]]
        return frames


def write_state(path: str, state: dict) -> None:
    """Write a ``SensorModel.state()`` atomically: temp file in the same directory, fsync, rename.

    Safe from any thread (the state is a plain dict). Raises OSError (the previous file
    is then untouched).
    """
    directory = os.path.dirname(os.path.abspath(path))
    text = json.dumps(state, allow_nan=False)
    handle, temp = tempfile.mkstemp(prefix='.' + os.path.basename(path) + '.',
                                    suffix='.tmp', dir=directory)
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temp, path)
    except BaseException:
        try:
            os.unlink(temp)
        except OSError:
            pass
        raise
    try:                       # make the rename itself durable (not possible everywhere)
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


class _Incompatible(Exception):
    """A well-formed state file written under another format or parameters."""
