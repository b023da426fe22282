"""Walked offsets: the planning offset that costs least when the robot walks with it.

Eq. 5 prices one touchdown from the periodic gait on a flat plan. A robot that plans
every foothold at μ + δ meets each error in the state the earlier ones left it in,
and walks the plan it was given: the body follows the planned heights and the swing
apex is h above the higher planned foothold (``model.pattern``). Neither is in K, and
both favour a higher plan: a late contact leaves a milder state than an early one,
and a higher plan lifts the swing over the real ground. This module measures the
offset rule itself with the corrector's own model: for each σ and each candidate δ,
``replicas`` walks of ``steps`` footsteps of ``model.walker.WalkingPlant`` (the
model, no mismatch) over a terrain stepping by up to ±``terrain_step`` between
footholds (default ±30 mm, the demo's; a deployment chooses its own), every foothold
perceived as its height + e_k, e_k ~ N(0, σ²) truncated to ±n_sigma σ, and planned at
μ_k + δ. All candidates see the same errors and terrain (common random numbers), so
their differences are not sampling noise. A fall counts and the walk stands up again
(as the plant does). The terrain roughness is stored in the file, not fingerprinted:
it describes where the robot walks, not the model.

Per (σ, δ): the fall rate per step and the mean K over the steps that stood (K the
configured cost of the step's indicators); J(δ) of the configured objective from
them (``OffsetStudy.objective``), its minimiser by a local least-squares parabola
(``best_offset``). The studies take about a millisecond per walked step, so they
are built offline (``ground-height-corrector walked build``) into a file for one
model and gait (``WalkedTable``; the fingerprint of every parameter the walks depend
on is checked at load) and answered at once by interpolation in log σ.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import tempfile

import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model.params import ConfigError, fingerprint_values, from_dict
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.model.walker import WalkingPlant, stepped_terrain

FORMAT = 'ground_height_corrector walked offsets'
VERSION = 1
# Candidate offsets per σ, as multiples of σ: the late-contact side is the mild one,
# so the grid reaches further up than down.
OFFSETS_PER_SIGMA = tuple(float(x) for x in np.linspace(-0.25, 1.5, 15))
DEFAULT_REPLICAS = 6
DEFAULT_STEPS = 300
BURN_IN = 10
FIT_HALF_WIDTH = 3          # candidates on each side of the minimum in the parabola fit
# Walking parameters answered from a table built for another gait: within these
# distances (step length [m], step duration [s]); swing height and double-support
# ratio must match.
GAIT_RANGE = (0.01, 0.02)
IGNORED_GROUPS = ('node', 'sensor_model', 'solver')
MAX_TERRAIN_HEIGHT = 0.12     # [m] the terrain's bound (as the demo's)
DEFAULT_TERRAIN_STEP = 0.03   # [m] the roughness walked by default (the demo's terrain)
PACKAGED_FILE = 'walked_offsets.json'      # beside the packaged configuration


def packaged_path() -> str:
    """Path of the packaged walked offsets (for the packaged configuration's model and gait)."""
    from ground_height_corrector.model.params import default_config_path
    return os.path.join(os.path.dirname(default_config_path()), PACKAGED_FILE)


def file_or_packaged(path: str) -> str:
    """Return ``path``, or the packaged walked offsets' path when it is empty.

    The demo's and the evaluation's default for walked answers.
    """
    return path or packaged_path()


class WalkedError(ConfigError):
    """A walked-offsets file that cannot be used: missing, corrupt or for another model."""


@dataclasses.dataclass(frozen=True)
class OffsetStudy:
    """One σ: per candidate offset δ [m], the fall rate per step and mean K of steps stood."""

    sigma: float
    offsets: np.ndarray
    fall_rate: np.ndarray
    standing_cost: np.ndarray
    steps: int                  # walked steps per candidate

    def objective(self, objective: str, fall_penalty: float) -> np.ndarray:
        """J(δ) of ``indicator.objective`` (per step of the walk).

        fall_probability: w P_fall + E[K | stood]; expected_cost (eq. 5's reading): the
        mean K with a fall costing ``fall_penalty``, P_fall w + (1 − P_fall) E[K | stood].
        """
        p = self.fall_rate
        if objective == 'expected_cost':
            return p * fall_penalty + (1.0 - p) * self.standing_cost
        return fall_penalty * p + self.standing_cost


def best_offset(offsets: np.ndarray, cost: np.ndarray) -> float:
    """Minimiser of a sampled, noisy J: a least-squares parabola around the least sample.

    Fits J on the ``FIT_HALF_WIDTH`` candidates each side of the least one (fewer at
    the grid's ends) and takes the vertex, kept within the fitted candidates; a fit
    that is not convex gives the least sample itself. A parabola over seven samples
    averages the sampling noise a three-point vertex would follow.
    """
    offsets = np.asarray(offsets, dtype=float)
    cost = np.asarray(cost, dtype=float)
    i = int(np.argmin(cost))
    lo, hi = max(0, i - FIT_HALF_WIDTH), min(offsets.size, i + FIT_HALF_WIDTH + 1)
    if hi - lo < 3:
        return float(offsets[i])
    a, b, _ = np.polyfit(offsets[lo:hi], cost[lo:hi], 2)
    if not a > 0.0:
        return float(offsets[i])
    return float(min(max(-b / (2.0 * a), offsets[lo]), offsets[hi - 1]))


def parse_sigmas(text: str) -> tuple[float, float, int]:
    """'A:B:N' -> (A, B, N): N values of σ [m] from A to B, geometric (0 < A <= B <= 0.1)."""
    try:
        a, b, n = text.split(':')
        lo, hi, count = float(a), float(b), int(n)
    except ValueError:
        raise ConfigError(f'--sigmas {text!r}: use A:B:N (m, m, count)') from None
    if not (0.0 < lo <= hi <= 0.1 and 1 <= count <= 64 and (count == 1) == (lo == hi)):
        raise ConfigError(f'--sigmas {text!r}: need 0 < A <= B <= 0.1 m, 1 <= N <= 64, '
                          'and N = 1 exactly when A = B')
    return lo, hi, count


def _errors(sigma: float, seed, count: int, n_sigma: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(count)
    bad = np.abs(e) > n_sigma
    while bad.any():
        e[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(e) > n_sigma
    return sigma * e


def terrain(count: int, seed, max_step: float, max_height: float = MAX_TERRAIN_HEIGHT
            ) -> np.ndarray:
    """Foothold heights (index j + 1 from foothold −1): steps uniform in ±max_step, bounded.

    The demo's terrain law (``stepped_terrain``, as ``sim.terrain.Terrain``); the first
    three footholds are level, so a walk starts in the periodic gait.
    """
    steps = np.random.default_rng(seed).uniform(-max_step, max_step, count)
    steps[:3] = 0.0
    return stepped_terrain(steps, max_height)


def walk_offset(config, sigma: float, offset: float, reference: dict, half_sole: float,
                replicas: int, steps: int, seed: int = 0, terrain_step: float = 0.0
                ) -> tuple[float, float]:
    """(fall rate per step, mean K of the steps stood) planning every foothold at μ + δ.

    Replica r walks the errors and terrain of seed (seed, r) — the same for every δ —
    from the periodic state; the first ``BURN_IN`` steps are not counted. The terrain
    steps by up to ±``terrain_step`` between footholds (0: flat).
    """
    falls, cost_sum, stood = 0, 0.0, 0
    for r in range(replicas):
        e = _errors(sigma, (seed, r), BURN_IN + steps, config.solver.n_sigma)
        heights = terrain(BURN_IN + steps + 8, (seed, r, 1), terrain_step)
        plant = WalkingPlant(config, heights)
        for k in range(BURN_IN + steps):
            # Perceived h + e_k, planned h + e_k + δ: the touchdown meets z̃ = −e_k − δ.
            record = plant.walk(float(heights[k + 2] + e[k]) + offset)
            if k < BURN_IN:
                continue
            if record.fell:
                falls += 1
                continue
            raw = {name: np.array([v]) for name, v in plant.last_indicators.items()}
            k_step, fell = ind.cost_and_falls(raw, reference, config.indicator, half_sole)
            if fell[0]:
                falls += 1
            else:
                cost_sum += float(k_step[0])
                stood += 1
    walked = replicas * steps
    return falls / walked, cost_sum / max(stood, 1)


def study_offsets(sigma: float) -> np.ndarray:
    """Return the candidate offsets [m] of one σ."""
    return sigma * np.asarray(OFFSETS_PER_SIGMA)


# -- the table ------------------------------------------------------------------------
def walked_parameters(config) -> dict:
    """Everything the walks depend on (the fingerprint's input): model, cost, gait, σ law.

    Every group of the configuration except the node's, the sensor model's and the
    solver's (of which only ``n_sigma``, the truncation of the errors, matters).
    """
    values = fingerprint_values({group: v for group, v in config.as_dict().items()
                                 if group not in IGNORED_GROUPS})
    values['n_sigma'] = config.solver.n_sigma
    return json.loads(json.dumps(values))


def fingerprint(config) -> str:
    """SHA-256 of ``walked_parameters`` (canonical JSON)."""
    text = json.dumps(walked_parameters(config), sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(f'{VERSION}:{text}'.encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class WalkedTable:
    """Offset studies for a range of σ, for one model and gait."""

    studies: tuple              # OffsetStudy per σ, increasing σ
    walking: dict               # the gait walked
    fingerprint: str
    replicas: int
    steps: int
    terrain_step: float = 0.0   # [m] roughness of the terrain walked
    # Per (objective, fall penalty): each study's best offset and its risk (``_parts``).
    _memo: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                    compare=False)

    @property
    def sigmas(self) -> np.ndarray:
        """σ of the studies [m]."""
        return np.array([s.sigma for s in self.studies])

    def covers(self, walking: dict) -> bool:
        """Whether ``walking`` (walking field -> value) is answered by this table's gait."""
        w = self.walking
        return (abs(walking['step_length'] - w['step_length']) <= GAIT_RANGE[0]
                and abs(walking['step_duration'] - w['step_duration']) <= GAIT_RANGE[1]
                and abs(walking['swing_height'] - w['swing_height']) <= 1e-9
                and abs(walking['double_support_ratio'] - w['double_support_ratio']) <= 1e-9)

    def answer(self, sigma: float, objective: str, fall_penalty: float) -> dict:
        """Offset and its risk at σ: the two bracketing studies blended linearly in log σ.

        Returns offset [m], cost and cost_at_mu (J at δ and at 0), fall_probability and
        fall_probability_at_mu (per step). Outside the σ range the nearest study's.
        """
        sigmas, logs, all_parts = self._parts(objective, fall_penalty)
        x = math.log(min(max(sigma, sigmas[0]), sigmas[-1]))
        j = int(min(max(np.searchsorted(logs, x) - 1, 0), len(logs) - 2)) \
            if len(logs) > 1 else 0
        parts = all_parts[j:j + 2]
        if len(parts) == 1:
            blend = parts[0]
        else:
            w = (x - logs[j]) / (logs[j + 1] - logs[j])
            blend = (1.0 - w) * parts[0] + w * parts[1]
        keys = ('offset', 'cost', 'cost_at_mu', 'fall_probability', 'fall_probability_at_mu')
        return {k: float(v) for k, v in zip(keys, blend)}

    def _parts(self, objective: str, fall_penalty: float) -> tuple:
        """(σ, log σ, per study [best δ, J(δ), J(0), P_fall(δ), P_fall(0)]), once per cost.

        The fits depend on the cost only, not on the estimate: an answer then blends two
        rows instead of fitting two parabolas.
        """
        key = (objective, float(fall_penalty))
        memo = self._memo.get(key)
        if memo is None:
            rows = []
            for study in self.studies:
                cost = study.objective(objective, fall_penalty)
                best = best_offset(study.offsets, cost)
                rows.append([best, np.interp(best, study.offsets, cost),
                             np.interp(0.0, study.offsets, cost),
                             np.interp(best, study.offsets, study.fall_rate),
                             np.interp(0.0, study.offsets, study.fall_rate)])
            sigmas = self.sigmas
            memo = self._memo[key] = (sigmas, np.log(sigmas), np.array(rows))
        return memo

    def save(self, path: str) -> None:
        """Write the table as JSON, atomically (a temporary file renamed over ``path``)."""
        doc = {'format': FORMAT, 'version': VERSION, 'fingerprint': self.fingerprint,
               'walking': self.walking, 'replicas': self.replicas, 'steps': self.steps,
               'terrain_step': self.terrain_step,
               'studies': [{'sigma': s.sigma, 'offsets': s.offsets.tolist(),
                            'fall_rate': s.fall_rate.tolist(),
                            'standing_cost': s.standing_cost.tolist(), 'steps': s.steps}
                           for s in self.studies]}
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(dir=folder, prefix='.walked-', suffix='.json')
        try:
            with os.fdopen(fd, 'w') as f:
                json.dump(doc, f, indent=1)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o644)                # mkstemp's 0600 would hide it from others
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def load(path: str, config=None) -> WalkedTable:
    """Read a walked-offsets file; with ``config``, refuse one built for another model/gait."""
    try:
        with open(path) as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise WalkedError(f'walked offsets {path!r}: no such file') from None
    except (OSError, ValueError) as exc:
        raise WalkedError(f'walked offsets {path!r}: cannot read it ({exc})') from None
    try:
        if doc.get('format') != FORMAT or doc.get('version') != VERSION:
            raise ValueError(f'not a version-{VERSION} walked-offsets file')
        studies = []
        for s in doc['studies']:
            arrays = [np.asarray(s[k], dtype=float) for k in
                      ('offsets', 'fall_rate', 'standing_cost')]
            if (len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1
                    or arrays[0].size < 3 or not all(np.all(np.isfinite(a)) for a in arrays)
                    or np.any(np.diff(arrays[0]) <= 0)):
                raise ValueError('a study has bad offsets or values')
            studies.append(OffsetStudy(float(s['sigma']), *arrays, int(s['steps'])))
        sigmas = [s.sigma for s in studies]
        if not studies or not all(math.isfinite(x) and x > 0 for x in sigmas) or any(
                b <= a for a, b in zip(sigmas, sigmas[1:])):
            raise ValueError('σ of the studies must be positive and increasing')
        table = WalkedTable(tuple(studies), dict(doc['walking']), str(doc['fingerprint']),
                            int(doc['replicas']), int(doc['steps']),
                            float(doc['terrain_step']))
    except (KeyError, TypeError, ValueError) as exc:
        raise WalkedError(f'walked offsets {path!r}: corrupt ({exc})') from None
    if config is not None and table.fingerprint != fingerprint(config):
        raise WalkedError(f'walked offsets {path!r} were built for another model, cost or '
                          'gait (fingerprint differs); rebuild them with '
                          '`ground-height-corrector walked build`')
    return table


# -- building -------------------------------------------------------------------------
_BUILD: dict = {}


def _build_init(values: dict) -> None:
    """Worker set-up, once per process: the config and the cost's reference run."""
    config = from_dict(values)
    scenario = Scenario(config)
    _BUILD.update(config=config, reference=scenario.reference,
                  half_sole=float(scenario.prm[dyn.P_HALF_SOLE]))


def _build_one(job: tuple) -> tuple:
    sigma, offset, replicas, steps, seed, terrain_step = job
    return (sigma, offset) + walk_offset(_BUILD['config'], sigma, offset, _BUILD['reference'],
                                         _BUILD['half_sole'], replicas, steps, seed,
                                         terrain_step)


def build(config, sigmas, replicas: int = DEFAULT_REPLICAS, steps: int = DEFAULT_STEPS,
          processes: int = 0, progress=None, terrain_step: float = DEFAULT_TERRAIN_STEP
          ) -> WalkedTable:
    """Walk every (σ, δ) of the studies, on ``processes`` worker processes (0: all cores)."""
    sigmas = [float(s) for s in sigmas]
    jobs = [(s, float(d), replicas, steps, i, float(terrain_step))
            for i, s in enumerate(sigmas) for d in study_offsets(s)]
    processes = processes or os.cpu_count() or 1
    results = {}

    def collect(outcomes):
        for r in outcomes:
            results[r[:2]] = r[2:]
            if progress is not None:
                progress.advance(replicas * steps, f'σ {r[0] * 1e3:.1f} mm')
    if processes <= 1:
        _build_init(config.as_dict())
        collect(map(_build_one, jobs))
    else:
        context = multiprocessing.get_context('spawn')
        with concurrent.futures.ProcessPoolExecutor(processes, mp_context=context,
                                                    initializer=_build_init,
                                                    initargs=(config.as_dict(),)) as pool:
            collect(pool.map(_build_one, jobs))
    studies = []
    for s in sigmas:
        offsets = study_offsets(s)
        values = np.array([results[(s, float(d))] for d in offsets])
        studies.append(OffsetStudy(s, offsets, values[:, 0], values[:, 1], replicas * steps))
    return WalkedTable(tuple(studies), dataclasses.asdict(config.walking), fingerprint(config),
                       replicas, steps, float(terrain_step))
