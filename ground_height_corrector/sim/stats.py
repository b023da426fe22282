"""Closed-loop statistics: per run, per policy, and paired comparisons with bootstrap intervals.

Pure functions over ``RunResult`` (one walk of one policy over one seed's terrain
and noise); the ROS demo and the ROS-free evaluation both summarise with them.

Definitions (max|φ| is a step's largest |φ_FoR|; "standing steps" are the steps
that did not end in a fall):

* falls per 1,000 steps = 1000 · Σ falls / Σ steps over the runs of a policy;
* mean max|φ| = mean over all standing steps of all its runs (pooled), p95 the
  95th percentile of the same pool;
* a comparison pairs a policy's runs with the baseline's by seed (same terrain
  and noise). Its intervals are percentile intervals of a paired bootstrap over
  seeds: ``BOOTSTRAP_RESAMPLES`` resamples of the seeds with replacement (one
  index draw shared by both policies), each statistic recomputed from the
  resampled sums, a seeded generator (``BOOTSTRAP_SEED``), so the same runs give
  the same interval. A relative difference whose baseline is 0 is NaN.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ground_height_corrector.model.dynamics import FALL_REASONS

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 20_240_601
CONFIDENCE = 0.95
REASONS = tuple(r for r in FALL_REASONS if r != 'none')
SUMMARY_FORMAT = 'ground_height_corrector.evaluation/1'


# The ``--json`` document, level by level: key -> meaning (rad, m, s; NaN written as null).
JSON_KEYS = {
    'document': {
        'format': f'"{SUMMARY_FORMAT}"',
        'command': 'the command line that wrote the file',
        'bootstrap': '{resamples, seed, confidence, unit}: how the intervals were computed '
                     '(unit "seed": resampling whole paired runs)',
        'settings': 'one entry per setting (below)',
        'search': 'only with --search-fixed: per setting {setting, candidates: [{offset_m, '
                  'falls, falls_per_1000, mean_abs_phi}], best_offset_m}',
    },
    'setting': {
        'name': 'preset name (a trailing * when options changed it)',
        'description': 'σ range, bias, noise scale, terrain, plant',
        'parameters': '{name, sigma_range, bias, noise_scale, mismatch, max_step, plant}',
        'seeds': 'the seeds walked', 'steps_per_run': 'footsteps per run',
        'policies': 'policy label -> pooled figures (below)',
        'comparisons': 'one per policy other than the baseline (below)',
        'runs': 'one per (policy, seed) (below)',
    },
    'policy': {
        'runs': 'runs pooled', 'steps': 'footsteps', 'falls': 'footsteps ending in a fall',
        'falls_per_1000': '1000 · falls / steps',
        'falls_by_reason': '{tilt, toe_stub, diverged}: fall counts',
        'mean_abs_phi': 'mean max|φ| over the standing steps [rad]',
        'p95_abs_phi': '95th percentile of the same [rad]',
        'mean_offset_m': 'mean planned − μ [m]', 'mean_t_sat_s': 'mean t_sat per step [s]',
        'predicted_falls_per_1000': "the corrector's own P_fall summed, per 1,000 steps "
                                    '(null for policies without a model)',
        'mean_swing_height_m': 'mean swing apex the plant walked [m] (null: not recorded)',
    },
    'comparison': {
        'mode': 'the policy', 'baseline': 'the policy it is paired with',
        'falls_per_1000_diff': 'policy − baseline, falls per 1,000 steps',
        'falls_rel_pct': '100 · (policy / baseline − 1) of the fall rates (null: baseline 0)',
        'mean_abs_phi_diff': 'policy − baseline, mean max|φ| [rad]',
        'mean_abs_phi_rel_pct': '100 · (policy / baseline − 1) of mean max|φ|',
        'toe_stub_rel_pct': '100 · (policy / baseline − 1) of the toe-stub fall rates '
                            '(null: baseline 0)',
        '<statistic>_ci': '[low, high] 95 % paired bootstrap interval of each of the above',
    },
    'run': {
        'setting': 'setting name', 'mode': 'policy label', 'seed': 'terrain/noise seed',
        'steps': 'footsteps', 'falls': 'falls', 'falls_by_reason': 'as above',
        'mean_abs_phi': 'mean max|φ| over standing steps [rad]',
        'p95_abs_phi': '95th percentile [rad]', 'mean_offset_m': 'mean planned − μ [m]',
        'mean_t_sat_s': 'mean t_sat per step [s]',
        'predicted_falls': "Σ of the corrector's P_fall (null without a model)",
        'mean_swing_height_m': 'mean swing apex walked [m] (null: not recorded)',
        'seconds': 'wall time of the run',
    },
}


def json_keys_table() -> str:
    """Markdown table of ``JSON_KEYS`` (doc/json.md is generated from it)."""
    lines = ['| level | key | meaning |', '|---|---|---|']
    for level, keys in JSON_KEYS.items():
        for key, meaning in keys.items():
            lines.append(f'| {level} | `{key}` | {meaning.replace("|", chr(92) + "|")} |')
    return '\n'.join(lines) + '\n'


@dataclasses.dataclass
class RunResult:
    """One walk: per-step arrays of one policy over one seed's terrain."""

    setting: str
    mode: str                   # policy label
    seed: int
    abs_phi: np.ndarray         # max|φ| per step [rad]
    fell: np.ndarray            # bool per step
    reasons: tuple              # fall reason per step ('none' when standing)
    t_sat: np.ndarray           # [s] per step
    offsets: np.ndarray         # planned − μ per step [m]
    predicted_fall: np.ndarray  # the policy's predicted P_fall per step (NaN: no model)
    seconds: float = 0.0
    swing: np.ndarray | None = None   # swing apex walked per step [m] (NaN: not recorded)

    @classmethod
    def from_records(cls, setting, mode, seed, records, mu, predicted=None, seconds=0.0):
        """Build from the plant's ``StepRecord`` list and the μ array (index j + 1)."""
        n = len(records)
        return cls(setting, mode, int(seed),
                   np.array([r.abs_phi_max for r in records], dtype=float),
                   np.array([r.fell for r in records], dtype=bool),
                   tuple(r.fall_reason if r.fell else 'none' for r in records),
                   np.array([r.t_sat for r in records], dtype=float),
                   np.array([r.planned - mu[r.foothold + 1] for r in records], dtype=float),
                   np.full(n, np.nan) if predicted is None else np.asarray(predicted, float),
                   float(seconds),
                   np.array([getattr(r, 'swing_height', math.nan) for r in records], dtype=float))

    @property
    def steps(self) -> int:
        """Footsteps walked."""
        return int(self.abs_phi.size)

    @property
    def falls(self) -> int:
        """Footsteps that ended in a fall."""
        return int(self.fell.sum())

    @property
    def standing_abs_phi(self) -> np.ndarray:
        """max|φ| of the steps that did not fall."""
        return self.abs_phi[~self.fell]


def falls_by_reason(runs) -> dict[str, int]:
    """Fall counts per reason (every reason listed, zeros included)."""
    counts = dict.fromkeys(REASONS, 0)
    for run in runs:
        for reason, fell in zip(run.reasons, run.fell):
            if fell:
                counts[reason] = counts.get(reason, 0) + 1
    return counts


def _mean_or_nan(values) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _p95_or_nan(values) -> float:
    return float(np.percentile(values, 95)) if len(values) else math.nan


def _mean_swing(runs):
    values = [r.swing for r in runs if r.swing is not None]
    values = np.concatenate(values) if values else np.zeros(0)
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else None


def run_summary(run: RunResult) -> dict:
    """Return the JSON row of one run (keys documented in doc/json.md)."""
    predicted = run.predicted_fall[np.isfinite(run.predicted_fall)]
    return {'setting': run.setting, 'mode': run.mode, 'seed': run.seed, 'steps': run.steps,
            'falls': run.falls, 'falls_by_reason': falls_by_reason([run]),
            'mean_abs_phi': _mean_or_nan(run.standing_abs_phi),
            'p95_abs_phi': _p95_or_nan(run.standing_abs_phi),
            'mean_offset_m': _mean_or_nan(run.offsets),
            'mean_t_sat_s': _mean_or_nan(run.t_sat),
            'predicted_falls': float(predicted.sum()) if predicted.size else None,
            'mean_swing_height_m': _mean_swing([run]),
            'seconds': run.seconds}


def policy_summary(runs) -> dict:
    """Pooled figures of one policy over its runs (one setting)."""
    runs = list(runs)
    steps = sum(r.steps for r in runs)
    falls = sum(r.falls for r in runs)
    pool = np.concatenate([r.standing_abs_phi for r in runs]) if runs else np.zeros(0)
    predicted = np.concatenate([r.predicted_fall for r in runs]) if runs else np.zeros(0)
    predicted = predicted[np.isfinite(predicted)]
    return {'runs': len(runs), 'steps': steps, 'falls': falls,
            'falls_per_1000': 1000.0 * falls / steps if steps else math.nan,
            'falls_by_reason': falls_by_reason(runs),
            'mean_abs_phi': _mean_or_nan(pool), 'p95_abs_phi': _p95_or_nan(pool),
            'mean_offset_m': _mean_or_nan(np.concatenate([r.offsets for r in runs]))
            if runs else math.nan,
            'mean_t_sat_s': _mean_or_nan(np.concatenate([r.t_sat for r in runs]))
            if runs else math.nan,
            'predicted_falls_per_1000': 1000.0 * float(predicted.sum()) / steps
            if predicted.size and steps else None,
            'mean_swing_height_m': _mean_swing(runs)}


def _seed_totals(runs) -> np.ndarray:
    """Per run (sorted by seed): steps, falls, Σ standing max|φ|, standing steps, toe stubs."""
    return np.array([[r.steps, r.falls, float(r.standing_abs_phi.sum()),
                      r.standing_abs_phi.size,
                      sum(1 for x, f in zip(r.reasons, r.fell) if f and x == 'toe_stub')]
                     for r in sorted(runs, key=lambda r: r.seed)], dtype=float)


def totals_from_json_runs(runs) -> np.ndarray:
    """``_seed_totals`` of the ``runs`` entries of a JSON summary (one policy, sorted by seed).

    Exact where the per-step data is gone: a run's mean max|φ| is over its standing steps.
    """
    rows = []
    for r in sorted(runs, key=lambda r: r['seed']):
        standing = r['steps'] - r['falls']
        phi = r['mean_abs_phi'] * standing if standing else 0.0
        rows.append([r['steps'], r['falls'], phi, standing,
                     r['falls_by_reason'].get('toe_stub', 0)])
    return np.array(rows, dtype=float)


def _comparison_statistics(base: np.ndarray, other: np.ndarray) -> dict[str, np.ndarray]:
    """Compute the compared statistics from summed totals (last axis: the four totals)."""
    with np.errstate(divide='ignore', invalid='ignore'):
        rate_b = 1000.0 * base[..., 1] / base[..., 0]
        rate_o = 1000.0 * other[..., 1] / other[..., 0]
        mean_b = base[..., 2] / base[..., 3]
        mean_o = other[..., 2] / other[..., 3]
        return {'falls_per_1000_diff': rate_o - rate_b,
                'falls_rel_pct': np.where(base[..., 1] > 0, 100.0 * (rate_o / rate_b - 1.0),
                                          np.nan),
                'mean_abs_phi_diff': mean_o - mean_b,
                'mean_abs_phi_rel_pct': 100.0 * (mean_o / mean_b - 1.0),
                'toe_stub_rel_pct': np.where(
                    base[..., 4] > 0, 100.0 * (other[..., 4] / other[..., 0]
                                               / (base[..., 4] / base[..., 0]) - 1.0), np.nan)}


def paired_bootstrap(base_runs, other_runs, resamples: int = BOOTSTRAP_RESAMPLES,
                     seed: int = BOOTSTRAP_SEED) -> dict:
    """Paired differences of ``other`` vs ``base`` with 95 % bootstrap intervals over seeds.

    Returns, for each statistic S in falls_per_1000_diff, falls_rel_pct,
    mean_abs_phi_diff, mean_abs_phi_rel_pct: ``S`` (the estimate from all seeds)
    and ``S_ci`` ([low, high], NaN where every resample is undefined).
    """
    base_seeds = sorted(r.seed for r in base_runs)
    other_seeds = sorted(r.seed for r in other_runs)
    if base_seeds != other_seeds or len(set(base_seeds)) != len(base_seeds):
        raise ValueError('paired runs need the same seeds, each once')
    if not base_seeds:
        raise ValueError('no runs to compare')
    return paired_bootstrap_totals(_seed_totals(base_runs), _seed_totals(other_runs),
                                   resamples, seed)


def paired_bootstrap_totals(base: np.ndarray, other: np.ndarray,
                            resamples: int = BOOTSTRAP_RESAMPLES,
                            seed: int = BOOTSTRAP_SEED) -> dict:
    """Compute ``paired_bootstrap`` from per-seed totals.

    Rows: seeds, in the same order for both; columns: steps, falls, Σ standing max|φ|,
    standing steps, toe stubs (e.g. rebuilt from a JSON summary: ``totals_from_json_runs``).
    """
    estimate = _comparison_statistics(base.sum(axis=0), other.sum(axis=0))
    rng = np.random.default_rng(seed)
    index = rng.integers(0, base.shape[0], size=(resamples, base.shape[0]))
    boot = _comparison_statistics(base[index].sum(axis=1), other[index].sum(axis=1))
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    out = {}
    for name, value in estimate.items():
        samples = boot[name][np.isfinite(boot[name])]
        interval = (np.percentile(samples, [tail, 100.0 - tail]) if samples.size
                    else np.array([math.nan, math.nan]))
        out[name] = float(value)
        out[name + '_ci'] = [float(interval[0]), float(interval[1])]
    return out


def summarize_setting(name: str, runs, baseline: str = 'baseline', description: str = '',
                      parameters: dict | None = None) -> dict:
    """One setting's summary: per policy, per comparison with the baseline, per run."""
    modes = list(dict.fromkeys(r.mode for r in runs))       # in the order given
    runs = sorted(runs, key=lambda r: (modes.index(r.mode), r.seed))
    by_mode = {m: [r for r in runs if r.mode == m] for m in modes}
    comparisons = []
    if baseline in by_mode:
        for mode in modes:
            if mode != baseline:
                comparisons.append({'mode': mode, 'baseline': baseline,
                                    **paired_bootstrap(by_mode[baseline], by_mode[mode])})
    seeds = sorted({r.seed for r in runs})
    return {'name': name, 'description': description, 'parameters': parameters or {},
            'seeds': seeds, 'steps_per_run': max((r.steps for r in runs), default=0),
            'policies': {m: policy_summary(by_mode[m]) for m in modes},
            'comparisons': comparisons, 'runs': [run_summary(r) for r in runs]}


def summary_document(settings: list[dict], command: str = '', extra: dict | None = None) -> dict:
    """Return the ``--json`` document: the settings' summaries and how they were computed."""
    return {'format': SUMMARY_FORMAT, 'command': command,
            'bootstrap': {'resamples': BOOTSTRAP_RESAMPLES, 'seed': BOOTSTRAP_SEED,
                          'confidence': CONFIDENCE, 'unit': 'seed'},
            'settings': settings, **(extra or {})}


def _reasons_text(counts: dict) -> str:
    text = ', '.join(f'{k} {v}' for k, v in counts.items() if v)
    return text or '-'


def _pct(value, interval) -> str:
    if not math.isfinite(value):
        return 'n/a'
    return f'{value:+.1f} % [{interval[0]:+.1f}, {interval[1]:+.1f}]'


def format_setting(summary: dict) -> str:
    """Text table of one setting: policies, paired comparisons, falls by reason."""
    seeds = summary['seeds']
    seed_text = (f'{len(seeds)} seed(s) {seeds[0]}…{seeds[-1]}' if len(seeds) > 3
                 else 'seed(s) ' + ','.join(map(str, seeds)))
    swing = {m: p.get('mean_swing_height_m') for m, p in summary['policies'].items()}
    lines = [f'setting {summary["name"]}: {summary["description"]}',
             f'  {seed_text} × {summary["steps_per_run"]} steps']
    head = (f'  {"policy":22} {"steps":>6} {"falls":>5} {"/1000":>6} {"mean max|φ|":>11} '
            f'{"p95 max|φ|":>10} {"offset mm":>9} {"t_sat/step":>10} {"pred./1000":>10}  '
            f'falls by reason')
    lines += [head, '  ' + '-' * (len(head) - 2)]
    for mode, p in summary['policies'].items():
        pred = p['predicted_falls_per_1000']
        lines.append(f'  {mode:22} {p["steps"]:>6} {p["falls"]:>5} {p["falls_per_1000"]:>6.1f} '
                     f'{p["mean_abs_phi"]:>11.4f} {p["p95_abs_phi"]:>10.4f} '
                     f'{1e3 * p["mean_offset_m"]:>+9.2f} {p["mean_t_sat_s"]:>10.3f} '
                     f'{"-" if pred is None else f"{pred:.1f}":>10}  '
                     f'{_reasons_text(p["falls_by_reason"])}')
    if any(v is not None for v in swing.values()):
        lines.append('  mean swing height walked [mm]: ' + ', '.join(
            f'{m} {1e3 * v:.1f}' for m, v in swing.items() if v is not None))
    if summary['comparisons']:
        lines.append(f'  {"vs " + summary["comparisons"][0]["baseline"]:22} '
                     f'{"Δ falls/1000 [95 % CI]":>24}  {"falls [95 % CI]":>26}  '
                     f'{"mean max|φ| [95 % CI]":>26}')
        for c in summary['comparisons']:
            d, ci = c['falls_per_1000_diff'], c['falls_per_1000_diff_ci']
            lines.append(f'  {c["mode"]:22} {f"{d:+.1f} [{ci[0]:+.1f}, {ci[1]:+.1f}]":>24}  '
                         f'{_pct(c["falls_rel_pct"], c["falls_rel_pct_ci"]):>26}  '
                         f'{_pct(c["mean_abs_phi_rel_pct"], c["mean_abs_phi_rel_pct_ci"]):>26}')
        lines.append('  toe-stub falls vs baseline [95 % CI]: ' + ', '.join(
            f'{c["mode"]} {_pct(c["toe_stub_rel_pct"], c["toe_stub_rel_pct_ci"])}'
            for c in summary['comparisons']))
    return '\n'.join(lines)
