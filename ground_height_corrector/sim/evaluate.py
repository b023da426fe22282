"""ROS-free closed-loop evaluation: policies walk the demo's plant over seeded terrain.

For every setting, seed and policy one run: the seed's terrain and sensor noise
(``Terrain``, ``Sensor``), a fresh plant (the three-mass model with a
``Mismatch``, or the MuJoCo biped) and a fresh policy (a corrected run gets its
own Solver, so no run depends on another). The policies of one seed walk the
same terrain and noise, which pairs them. Runs are independent and spread over
worker processes (``--jobs``); the summary is the same for any number of jobs.

``ground-height-corrector evaluate`` prints one table per setting (see
``stats.format_setting``) and writes the summary as JSON (``--json``);
``--search-fixed START:STOP:COUNT`` instead looks for the constant offset with the
fewest falls on the given (tuning) seeds.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import math
import multiprocessing
import os
import sys
import time

import numpy as np

from ground_height_corrector import checks
from ground_height_corrector.analysis import Progress
from ground_height_corrector.model.params import ConfigError, from_dict, load_config
from ground_height_corrector.sim import stats
from ground_height_corrector.sim.plant import Mismatch, WalkingPlant
from ground_height_corrector.sim.policies import PlantView, PolicySpec, StepRequest, \
    parse_policies
from ground_height_corrector.sim.terrain import Sensor, Terrain


@dataclasses.dataclass(frozen=True)
class Setting:
    """Where the robot walks and how wrong its sensor and model are."""

    name: str = 'default'
    sigma_range: tuple = (0.002, 0.015)   # claimed σ per foothold, uniform in [lo, hi] [m]
    bias: float = 0.0                     # sensor bias [m]
    noise_scale: float = 1.0              # real noise / claimed σ
    mismatch: str = 'default'             # plant vs the corrector's model (Mismatch.parse)
    max_step: float = 0.03                # largest height change between footholds [m]
    plant: str = 'three-mass'             # or 'mujoco'

    def check(self) -> 'Setting':
        """Return self, or raise ConfigError for values no run can use."""
        lo, hi = self.sigma_range
        if not (len(self.sigma_range) == 2 and 0.0 <= lo <= hi <= 0.1):
            raise ConfigError('--sigma-range must be lo,hi with 0 <= lo <= hi <= 0.1 m')
        if not (math.isfinite(self.bias) and abs(self.bias) <= 0.1):
            raise ConfigError('--bias must be within ±0.1 m')
        if not (math.isfinite(self.noise_scale) and 0.0 <= self.noise_scale <= 10.0):
            raise ConfigError('--noise-scale must be in [0, 10]')
        if not (math.isfinite(self.max_step) and 0.0 <= self.max_step <= 0.1):
            raise ConfigError('--max-step must be in [0, 0.1] m')
        if self.plant not in PLANTS:
            raise ConfigError(f'--plant must be one of {", ".join(PLANTS)}')
        if self.plant == 'three-mass':
            Mismatch.parse(self.mismatch)
        return self

    def parameters(self) -> dict:
        """Return the setting's values, JSON-friendly."""
        out = dataclasses.asdict(self)
        out['sigma_range'] = list(self.sigma_range)
        return out

    def describe(self) -> str:
        """One line for the table header."""
        lo, hi = self.sigma_range
        plant = ('MuJoCo multibody biped' if self.plant == 'mujoco'
                 else 'three-mass, mismatch ' + Mismatch.parse(self.mismatch).describe())
        return (f'σ {lo * 1e3:g}–{hi * 1e3:g} mm, bias {self.bias * 1e3:+g} mm, noise '
                f'×{self.noise_scale:g}, terrain steps ±{self.max_step * 1e3:g} mm; {plant}')


PLANTS = ('three-mass', 'mujoco')
PRESETS = {
    'default': Setting('default'),
    'hard': Setting('hard', sigma_range=(0.01, 0.03)),
    'bias+5': Setting('bias+5', bias=0.005),
    'bias-5': Setting('bias-5', bias=-0.005),
    'noise2': Setting('noise2', noise_scale=2.0),
    'noise0.5': Setting('noise0.5', noise_scale=0.5),
    'mismatch': Setting('mismatch', mismatch='mass=1.25,stiffness=0.6'),
    'mujoco': Setting('mujoco', plant='mujoco'),
}
# Option -> Setting field; an option given on the command line overrides the preset.
_SETTING_OPTIONS = {'sigma_range': 'sigma_range', 'bias': 'bias', 'noise_scale': 'noise_scale',
                    'mismatch': 'mismatch', 'max_step': 'max_step', 'plant': 'plant'}


def add_setting_arguments(parser, default_seeds: str) -> None:
    """Options shared by ``demo`` and ``evaluate``: steps, seeds, setting, plant, JSON."""
    d = Setting()
    parser.add_argument('--steps', type=int, default=300, help='footsteps per run')
    parser.add_argument('--seed', default=default_seeds,
                        help='terrain/noise seeds: a list and/or ranges A:B (A … B−1), '
                             'e.g. 1,2,3 or 2000:2030 (default %(default)s)')
    parser.add_argument('--setting', default=None,
                        help='named preset(s), comma separated: ' + ', '.join(PRESETS)
                        + ' (the options below override them)')
    parser.add_argument('--sigma-range', default=None,
                        help='claimed sensor σ per foothold, uniform in [lo,hi] m '
                             f'(default {d.sigma_range[0]:g},{d.sigma_range[1]:g})')
    parser.add_argument('--mismatch', default=None,
                        help="plant vs internal model: 'default' (masses ×1.1, contact "
                             "stiffness ×1.5, dt ×0.5), 'none', or mass=,stiffness=,dt=")
    parser.add_argument('--bias', type=float, default=None, help='sensor bias [m] (default 0)')
    parser.add_argument('--noise-scale', type=float, default=None,
                        help='real noise / claimed σ, a mis-calibrated sensor (default 1)')
    parser.add_argument('--max-step', type=float, default=None,
                        help='largest height change between footholds [m] (default 0.03)')
    parser.add_argument('--step-length', type=float, default=None, help='s [m] (config)')
    parser.add_argument('--plant', choices=PLANTS, default=None,
                        help='the walking robot: the three-mass model with --mismatch, or the '
                             'MuJoCo multibody biped (needs pip install .[validation]; '
                             '~0.3 s per step)')
    parser.add_argument('--json', default=None, metavar='FILE',
                        help='also write the summary as JSON (keys in doc/json.md)')


def parse_seeds(text: str) -> list[int]:
    """'1,2,3', '2000:2030' (2000 … 2029) or a mix; duplicates are an error."""
    seeds = []
    for item in (x.strip() for x in str(text).split(',')):
        if not item:
            continue
        try:
            bounds = [int(v) for v in item.split(':')] if ':' in item else [int(item)]
        except ValueError:
            raise ConfigError(f'--seed: {item!r} is not an integer') from None
        if len(bounds) == 1:
            seeds.append(bounds[0])
            continue
        if len(bounds) != 2:
            raise ConfigError(f'--seed: {item!r} is not a range A:B')
        # Checked outside the try: ConfigError is a ValueError, and an empty range is not
        # a typo of an integer.
        if bounds[1] <= bounds[0]:
            raise ConfigError(f'--seed: empty range {item!r} (A:B means A … B−1)')
        seeds.extend(range(bounds[0], bounds[1]))
    if not seeds:
        raise ConfigError('--seed: give at least one seed')
    if len(set(seeds)) != len(seeds):
        raise ConfigError('--seed: a seed is given twice')
    if min(seeds) < 0:
        raise ConfigError('--seed: seeds must be non-negative')
    return seeds


def settings_from_args(args) -> list[Setting]:
    """Return the presets named by --setting (default: 'default'), explicit options applied."""
    names = [n.strip() for n in (args.setting or '').split(',') if n.strip()]
    unknown = [n for n in names if n not in PRESETS]
    if unknown:
        raise ConfigError(f'--setting: unknown {", ".join(unknown)} (choose from '
                          f'{", ".join(PRESETS)})')
    given = {}
    for option, field in _SETTING_OPTIONS.items():
        value = getattr(args, option, None)
        if value is not None:
            given[field] = value
    if 'sigma_range' in given:
        try:
            given['sigma_range'] = checks.numbers(given['sigma_range'], '--sigma-range')
        except ValueError:
            raise ConfigError('--sigma-range must be lo,hi in m') from None
    if not names:
        base = Setting('default' if not given else 'custom')
        return [dataclasses.replace(base, **given).check()]
    out = []
    for name in names:
        label = name if not given else name + '*'     # '*': the preset was modified
        out.append(dataclasses.replace(PRESETS[name], name=label, **given).check())
    return out


def make_plant(kind, plant_config, heights):
    """Make the robot that walks the terrain: the three-mass model or the MuJoCo biped."""
    if kind == 'mujoco':
        from ground_height_corrector.validation.plant import MujocoWalkingPlant
        return MujocoWalkingPlant(plant_config, heights)
    return WalkingPlant(plant_config, heights)


def plant_config(setting: Setting, config):
    """Return the plant's Config: the corrector's with the setting's mismatch (MuJoCo: its own)."""
    if setting.plant == 'mujoco':
        return config                 # the multibody biped is its own mismatch
    return Mismatch.parse(setting.mismatch).apply(config)


def seed_world(setting: Setting, seed: int, steps: int):
    """(terrain, μ, σ) of one seed: what every policy of that seed walks and perceives."""
    terrain = Terrain.generate(steps + 8, seed, max_step=setting.max_step)
    mu, sigma = Sensor(tuple(setting.sigma_range), setting.bias,
                       setting.noise_scale).estimates(terrain, seed)
    return terrain, mu, sigma


def walk(plant, policy, mu, sigma, steps, walking, on_step=None) -> np.ndarray:
    """Walk ``steps`` footsteps with ``policy`` planning; returns its predicted P_fall per step."""
    view = PlantView(plant)
    predicted = np.full(steps, np.nan)
    for i in range(steps):
        foothold = plant.next_foothold
        request = StepRequest(foothold, float(mu[foothold + 1]), float(sigma[foothold + 1]),
                              walking, view)
        planned = float(policy.plan(request))
        predicted[i] = policy.predicted_fall_probability()
        swing = policy.swing_height()
        record = plant.walk(planned) if not math.isfinite(swing) else plant.walk(planned, swing)
        policy.observe(record)
        if on_step is not None:
            on_step(record)
    return predicted


@dataclasses.dataclass(frozen=True)
class RunJob:
    """One run, by value (sent to a worker process)."""

    setting: Setting
    policy: PolicySpec
    seed: int
    steps: int
    config: dict                # Config.as_dict() of the corrector's base configuration
    solver_threads: int | None = None


def run_job(job: RunJob) -> stats.RunResult:
    """Walk one run; the result holds every per-step figure the statistics need."""
    start = time.perf_counter()
    config = from_dict(job.config)
    terrain, mu, sigma = seed_world(job.setting, job.seed, job.steps)
    plant = make_plant(job.setting.plant, plant_config(job.setting, config), terrain.heights)
    policy = job.policy.build(config, num_threads=job.solver_threads, seed=job.seed)
    predicted = walk(plant, policy, mu, sigma, job.steps, config.walking)
    return stats.RunResult.from_records(job.setting.name, job.policy.label, job.seed,
                                        plant.records, mu, predicted,
                                        time.perf_counter() - start)


def _worker_init() -> None:
    # Two workers on two cores: each solves on its own thread only.
    import numba
    numba.set_num_threads(1)


def run_jobs(jobs: list[RunJob], n_workers: int, progress: Progress | None = None
             ) -> list[stats.RunResult]:
    """Run every job, in ``n_workers`` processes (1: in this process); results in job order."""
    results: list[stats.RunResult | None] = [None] * len(jobs)
    if n_workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            results[i] = run_job(job)
            if progress is not None:
                progress.advance(job.steps, f'{job.setting.name} {job.policy.label} {job.seed}')
        return results
    jobs = [dataclasses.replace(j, solver_threads=1) for j in jobs]
    context = multiprocessing.get_context('spawn')   # no forked numba/lane-pool threads
    with concurrent.futures.ProcessPoolExecutor(n_workers, mp_context=context,
                                                initializer=_worker_init) as pool:
        futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
        for future in concurrent.futures.as_completed(futures):
            i = futures[future]
            results[i] = future.result()
            if progress is not None:
                job = jobs[i]
                progress.advance(job.steps, f'{job.setting.name} {job.policy.label} {job.seed}')
    return results


def evaluate(config, settings, policies, seeds, steps, n_workers=2, progress=True,
             baseline='baseline') -> list[dict]:
    """Run every (setting, policy, seed) and summarise each setting (``stats``)."""
    jobs = [RunJob(s, p, seed, steps, config.as_dict())
            for s in settings for p in policies for seed in seeds]
    bar = Progress(sum(j.steps for j in jobs), 'evaluating') if progress else None
    results = run_jobs(jobs, n_workers, bar)
    return [stats.summarize_setting(s.name, [r for r in results if r.setting == s.name],
                                    baseline, s.describe(), s.parameters())
            for s in settings]


SWING_KINDS = ('corrected', 'corrected_swing')


def with_swing_heights(policies, heights) -> list:
    """Give ``heights`` to the corrected policies (--swing-heights): they choose the apex too."""
    if not any(p.kind in SWING_KINDS for p in policies):
        raise ConfigError('--swing-heights: no corrected policy to take them')
    return [p.with_overrides('solver', swing_heights=tuple(heights))
            if p.kind in SWING_KINDS else p for p in policies]


def parse_swing_heights(text: str) -> tuple[float, ...]:
    """'0.03,0.04,0.05' [m] -> the candidates, each checked like walking.swing_height."""
    heights = tuple(checks.numbers(text, '--swing-heights'))
    from ground_height_corrector.model.params import MAX_SWING_HEIGHTS, SWING_HEIGHT_SPEC
    if len(heights) > MAX_SWING_HEIGHTS:
        raise ConfigError(f'--swing-heights: at most {MAX_SWING_HEIGHTS} candidates')
    for h in heights:
        SWING_HEIGHT_SPEC.check('--swing-heights entry', h)
    return heights


def parse_search(text: str) -> np.ndarray:
    """'START:STOP:COUNT' [m] -> COUNT offsets from START to STOP inclusive."""
    parts = str(text).split(':')
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError('--search-fixed must be START:STOP:COUNT, e.g. 0:0.02:11') from None
    if not (2 <= count <= 101 and math.isfinite(start) and math.isfinite(stop)
            and stop > start and max(abs(start), abs(stop)) <= 0.1):
        raise ConfigError('--search-fixed: need START < STOP within ±0.1 m and 2 <= COUNT <= 101')
    return np.round(np.linspace(start, stop, count), 9)


def best_fixed(summary: dict, offsets) -> dict:
    """Pick the fixed offset with the fewest falls (ties: lower mean max|φ|) of a search."""
    rows = []
    for offset in offsets:
        p = summary['policies'][_fixed_label(offset)]
        rows.append({'offset_m': float(offset), 'falls': p['falls'],
                     'falls_per_1000': p['falls_per_1000'], 'mean_abs_phi': p['mean_abs_phi']})
    best = min(rows, key=lambda r: (r['falls'], r['mean_abs_phi']))
    return {'setting': summary['name'], 'candidates': rows, 'best_offset_m': best['offset_m']}


def _fixed_label(offset: float) -> str:
    return f'fixed{offset * 1e3:+g}mm'


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector evaluate``."""
    add_setting_arguments(parser, default_seeds='2000:2030')
    parser.add_argument('--policies', default='baseline,periodic,corrected',
                        help='comma separated: baseline (plan at μ), fixed, fixed=M [m], '
                             'periodic (eq. 5 on the periodic K, no state, no touchdowns), '
                             'corrected (the node\'s configuration fed the plant\'s state and '
                             'touchdowns: by default the gated look-ahead with touchdown '
                             'feedback), corrected_swing (corrected choosing the swing apex '
                             'too), corrected_bridge (corrected with the state the node '
                             'builds from the plant\'s odometry and IMU, '
                             'node.robot_state_source odometry_imu), ceiling (offline, MuJoCo '
                             'only: corrected with the look-ahead walking copies of the plant '
                             'itself); periodic, corrected, corrected_swing and ceiling also as '
                             'KIND=FILE: '
                             'that corrector with the params file FILE merged over the '
                             'configuration, label KIND:<stem>')
    parser.add_argument('--swing-heights', default=None, metavar='H1,H2,...',
                        help='the corrected policies choose the swing apex among these [m] '
                             '(recommended 0.03,0.04,0.05,0.06; corrected_swing without it: '
                             'solver.swing_heights, else those); the plant walks the '
                             'recommended one')
    parser.add_argument('--fixed-offset', type=float, default=0.004,
                        help='the offset of policy fixed [m] (default %(default)s, the best '
                             'fixed offset of the default setting on the tuning seeds)')
    parser.add_argument('--search-fixed', default=None, metavar='START:STOP:COUNT',
                        help='instead: walk fixed offsets START … STOP (COUNT values, m) and '
                             'report the one with the fewest falls on these seeds')
    parser.add_argument('--baseline', default='baseline', metavar='LABEL',
                        help='the policy the others are compared with, seed by seed '
                             '(default %(default)s; e.g. corrected beside corrected_bridge)')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes (default 2)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def command_line() -> str:
    """Return the command as typed, for the JSON's ``command``."""
    return ' '.join(['ground-height-corrector'] + sys.argv[1:])


def write_json(path: str, document: dict) -> None:
    """Write the summary (NaN as null) atomically enough for a results file."""
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            return clean(value.item())
        return value
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as stream:
        json.dump(clean(document), stream, indent=1, allow_nan=False)
        stream.write('\n')
    os.replace(tmp, path)


def main(args) -> int:
    """``evaluate``: the tables (or the fixed-offset search), and --json."""
    config = load_config(getattr(args, 'config', None))
    if args.step_length is not None:
        config = config.replace(walking={'step_length': args.step_length})
    if args.steps < 5:
        raise ConfigError('--steps must be at least 5')
    if not 1 <= args.jobs <= 64:
        raise ConfigError('--jobs must be in 1 … 64')
    seeds = parse_seeds(args.seed)
    settings = settings_from_args(args)
    start = time.perf_counter()
    extra = {}
    if args.search_fixed is not None:
        offsets = parse_search(args.search_fixed)
        policies = [PolicySpec('baseline', 'baseline')] + [
            PolicySpec('fixed', _fixed_label(o), float(o)) for o in offsets]
    else:
        policies = parse_policies(args.policies, args.fixed_offset, config)
    if getattr(args, 'swing_heights', None):
        policies = with_swing_heights(policies, parse_swing_heights(args.swing_heights))
    print(f'ground_height_corrector evaluate: {len(settings)} setting(s) × {len(policies)} '
          f'policies × {len(seeds)} seeds × {args.steps} steps, s = '
          f'{config.walking.step_length} m, {args.jobs} job(s)', flush=True)
    baseline = getattr(args, 'baseline', 'baseline')
    if baseline != 'baseline' and baseline not in [p.label for p in policies]:
        raise ConfigError(f'--baseline: {baseline!r} is not one of the policies run')
    summaries = evaluate(config, settings, policies, seeds, args.steps, args.jobs,
                         progress=not args.quiet, baseline=baseline)
    for summary in summaries:
        print(stats.format_setting(summary))
    if args.search_fixed is not None:
        extra['search'] = [best_fixed(s, offsets) for s in summaries]
        for found in extra['search']:
            print(f'best fixed offset on these seeds, setting {found["setting"]}: '
                  f'{found["best_offset_m"] * 1e3:+g} mm')
    print(f'{time.perf_counter() - start:.1f} s', flush=True)
    if args.json:
        write_json(args.json, stats.summary_document(summaries, command_line(), extra))
        print(f'summary: {args.json}')
    return 0
