"""The ROS-free closed-loop evaluation: arguments, policies, paired runs, workers, CLI, JSON."""

import argparse
import dataclasses
import json
import math

import numpy as np
import pytest

from ground_height_corrector.cli import main
from ground_height_corrector.model.params import ConfigError, load_config
from ground_height_corrector.sim import evaluate as ev
from ground_height_corrector.sim import stats
from ground_height_corrector.sim.plant import WalkingPlant
from ground_height_corrector.sim.policies import Policy, PolicySpec, parse_policies


@pytest.fixture(scope='module')
def config():
    return load_config()


def _args(**given):
    names = ('setting', 'sigma_range', 'bias', 'noise_scale', 'mismatch', 'max_step', 'plant')
    return argparse.Namespace(**{n: given.get(n) for n in names})


def test_seeds_are_lists_and_half_open_ranges():
    assert ev.parse_seeds('1,2,3') == [1, 2, 3]
    assert ev.parse_seeds('2000:2003,7') == [2000, 2001, 2002, 7]
    for bad in ('5:3', 'a', '1,1', '', '-1', '1:2:3'):
        with pytest.raises(ConfigError):
            ev.parse_seeds(bad)
    # Each error says what is wrong: an empty range is not a typo of an integer.
    with pytest.raises(ConfigError, match='empty range'):
        ev.parse_seeds('5:2')
    with pytest.raises(ConfigError, match='not an integer'):
        ev.parse_seeds('5:x')


def test_presets_and_explicit_options():
    assert ev.settings_from_args(_args()) == [ev.PRESETS['default']]
    hard, bias = ev.settings_from_args(_args(setting='hard,bias+5'))
    assert hard.sigma_range == (0.01, 0.03) and bias.bias == 0.005
    (custom,) = ev.settings_from_args(_args(setting='hard', noise_scale=2.0))
    assert custom.name == 'hard*' and custom.noise_scale == 2.0 and custom.sigma_range[1] == 0.03
    assert ev.settings_from_args(_args(bias=0.001))[0].name == 'custom'
    assert ev.PRESETS['mismatch'].mismatch == 'mass=1.25,stiffness=0.6'
    for bad in (dict(setting='nope'), dict(sigma_range='0.03,0.01'), dict(mismatch='mass=x'),
                dict(bias=float('nan'))):
        with pytest.raises(ConfigError):
            ev.settings_from_args(_args(**bad))


def _variant(tmp_path, stem, group, line):
    """Write a params file setting one ``line`` (``name: value``) of ``group``; its path."""
    path = tmp_path / f'{stem}.yaml'
    path.write_text(f'ground_height_corrector:\n  ros__parameters:\n    {group}:\n'
                    f'      {line}\n')
    return path


def test_policy_specs(tmp_path, config):
    variant = _variant(tmp_path, 'heavy', 'indicator', 'fall_penalty: 30.0')
    specs = parse_policies(f'baseline,fixed,fixed=0.004,corrected,corrected={variant}', 0.008,
                           config)
    assert [s.label for s in specs] == ['baseline', 'fixed', 'fixed+4mm', 'corrected',
                                        'corrected:heavy']
    assert specs[1].offset == 0.008 and specs[2].offset == 0.004
    assert specs[4].corrector_config(config).indicator.fall_penalty == 30.0
    assert specs[3].corrector_config(config) == config
    bad_variant = _variant(tmp_path, 'bad', 'indicator', 'objective: "nonsense"')
    for bad in ('nonsense', 'baseline=1', 'fixed=abc', 'fixed=0.5', 'baseline,baseline', '',
                f'corrected={tmp_path}/missing.yaml', f'corrected={bad_variant}'):
        with pytest.raises(ConfigError):
            parse_policies(bad, 0.008, config)


def test_corrected_is_the_nodes_default_fed_the_plants_state_and_touchdowns(config):
    """``corrected``: the configured prediction (auto) from the plant's state, learned p.

    As the node's worker: the sensor model's corrected (μ, σ) go to the look-ahead from
    the plant's reported state; a plant without a state gets the periodic answer, the
    reason counted; ``periodic`` is eq. 5 on the periodic K, whatever the plant reports.
    """
    from ground_height_corrector.sensor_model import SensorModel
    from ground_height_corrector.sim.policies import PlantView, StepRequest
    from ground_height_corrector.solver import Solver
    assert config.node.prediction == 'auto'
    corrected, periodic = parse_policies('corrected,periodic', 0.008, config)
    assert (corrected.kind, periodic.kind) == ('corrected', 'periodic')
    assert corrected.corrector_config(config) == config      # the default, nothing switched
    risky = config.replace(solver={'plan_min_risk': 0.0})     # the look-ahead at every state
    plant = WalkingPlant(risky, np.zeros(20))
    plant.walk(0.004)                       # off the periodic gait
    request = StepRequest(plant.next_foothold, 0.0, 0.02, config.walking, PlantView(plant))
    policy = corrected.build(risky, num_threads=1)
    z = policy.plan(request)
    assert policy.last.source == 'state_plan'
    # One lane per candidate and equal-probability error node.
    assert policy.last.simulated == len(risky.solver.plan_offsets) * risky.solver.plan_nodes
    p = SensorModel.from_config(risky, clock=lambda: 0.0).corrected(0.0, 0.02, 'map')
    reference = Solver(risky, num_threads=1)
    assert z == reference.solve_from_state_plan(p.mu, p.sigma, config.walking,
                                                plant.robot_state(),
                                                distribution=p.distribution).z_exp
    plain = periodic.build(risky, num_threads=1)
    assert plain.plan(request) == reference.solve(0.0, 0.02).z_exp
    assert plain.last.source in ('simulated', 'cache')

    class Stateless:                        # a plant that reports no state
        step = 0
        state = None

        def robot_state(self):
            return None
    request = dataclasses.replace(request, plant=PlantView(Stateless()))
    assert policy.plan(request) == reference.solve(p.mu, p.sigma,
                                                   distribution=p.distribution).z_exp
    assert policy.rejections['missing'] == 1
    for bad in ('corrected_state', 'corrected_ensemble', 'corrected_walked',
                'corrected_feedback'):
        with pytest.raises(ConfigError, match='unknown policy'):
            parse_policies(bad, 0.008, config)


def test_swing_heights_reach_the_policies_that_walk_them_only(config, tmp_path):
    """--swing-heights adds the apex choice to the corrected policies, to no other."""
    variant = _variant(tmp_path, 'swing', 'solver', 'swing_heights: [0.03, 0.05]')
    specs = parse_policies(f'corrected,corrected_swing,periodic={variant}', 0.0, config)
    scoped = ev.with_swing_heights(specs, (0.03, 0.045))
    assert [s.corrector_config(config).solver.swing_heights for s in scoped] == [
        (0.03, 0.045), (0.03, 0.045), (0.03, 0.05)]
    with pytest.raises(ConfigError, match='no corrected policy'):
        ev.with_swing_heights([specs[2]], (0.03, 0.045))
    # Merging keeps the group's other overrides.
    both = specs[2].with_overrides('solver', plan_nodes=4).corrector_config(config).solver
    assert both.swing_heights == (0.03, 0.05) and both.plan_nodes == 4
    # A policy with swing heights in its file walks them; without, the nominal apex.
    from ground_height_corrector.sim.policies import PlantView, StepRequest
    plant = WalkingPlant(config, np.zeros(20))
    plant.walk(0.0)
    request = StepRequest(plant.next_foothold, 0.0, 0.03, config.walking, PlantView(plant))
    walks_h = specs[1].build(config, num_threads=1)          # default candidates, σ 3 cm
    walks_h.plan(request)
    assert walks_h.swing_height() > config.walking.swing_height
    nominal = specs[0].build(config, num_threads=1)
    nominal.plan(request)
    assert math.isnan(nominal.swing_height())
    # The walk applies it: the plant's record of the step says which apex it swung at.
    for policy, apex in ((walks_h, walks_h.swing_height()),
                         (nominal, config.walking.swing_height)):
        plant = WalkingPlant(config, np.zeros(20))
        plant.walk(0.0)
        ev.walk(plant, policy, np.zeros(20), np.full(20, 0.03), 1, config.walking)
        assert plant.records[-1].swing_height == pytest.approx(apex)


class Recorder(Policy):
    """Plans at μ + 1 mm and keeps what it was shown."""

    name = 'recorder'

    def __init__(self):
        self.requests, self.states, self.records = [], [], []

    def plan(self, request):
        self.requests.append(request)
        self.states.append(request.plant.state)
        return request.mu + 0.001

    def observe(self, record):
        self.records.append(record)


def test_policy_sees_the_state_at_the_start_of_each_step_and_every_record(config):
    setting = ev.PRESETS['hard']
    terrain, mu, sigma = ev.seed_world(setting, 3, 25)
    plant = WalkingPlant(ev.plant_config(setting, config), terrain.heights)
    policy = Recorder()
    states_before = []
    ev.walk(plant, policy, mu, sigma, 25, config.walking,
            on_step=lambda r: states_before.append(None))
    assert len(policy.requests) == len(policy.records) == 25
    assert policy.records == plant.records
    first = policy.requests[0]
    assert first.foothold == 1 and first.mu == mu[2] and first.sigma == sigma[2]
    np.testing.assert_array_equal(policy.states[0], plant.periodic)
    assert not policy.states[0].flags.writeable
    # The view is live: the state handed over at step k is the plant's state after step k − 1
    # (re-anchoring shifts z_FoR at the start of the step, inside walk()).
    assert not np.array_equal(policy.states[1], policy.states[0])
    contact = policy.requests[-1].plant.contact_heights()
    assert [c[0] for c in contact] == [24, 25]
    assert contact[1][2] == terrain.heights[26]
    for record, request in zip(plant.records, policy.requests):
        assert record.planned == pytest.approx(request.mu + 0.001)


def test_paired_runs_walk_the_same_world_and_workers_change_nothing(config):
    setting = ev.PRESETS['hard']
    policies = [PolicySpec('baseline', 'baseline'), PolicySpec('fixed', 'fixed', 0.01),
                PolicySpec('periodic', 'periodic')]
    jobs = [ev.RunJob(setting, p, seed, 30, config.as_dict()) for p in policies
            for seed in (11, 12)]
    serial = ev.run_jobs(jobs, 1)
    parallel = ev.run_jobs(jobs, 2)
    for a, b in zip(serial, parallel):
        assert (a.mode, a.seed) == (b.mode, b.seed)
        np.testing.assert_array_equal(a.abs_phi, b.abs_phi)
        np.testing.assert_array_equal(a.offsets, b.offsets)
    base, fixed, periodic = serial[0], serial[2], serial[4]
    assert base.seed == fixed.seed == periodic.seed == 11
    np.testing.assert_array_equal(base.offsets, 0.0)
    np.testing.assert_allclose(fixed.offsets, 0.01, atol=1e-12)
    assert np.all(periodic.offsets > 0.0)            # eq. 5 plans above μ (the paper's finding)
    assert np.all((periodic.predicted_fall >= 0) & (periodic.predicted_fall <= 1))
    # The harness's baseline is a plain walk at μ of the plant over the seed's terrain.
    terrain, mu, sigma = ev.seed_world(setting, 11, 30)
    plant = WalkingPlant(ev.plant_config(setting, config), terrain.heights)
    for j in range(30):
        plant.walk(mu[j + 2])
    np.testing.assert_array_equal(base.abs_phi, [r.abs_phi_max for r in plant.records])


def _error_lines(capsys):
    err = capsys.readouterr().err
    return [line for line in err.splitlines() if 'error:' in line]


@pytest.mark.parametrize('argv', [
    ['evaluate', '--seed', '5:3'], ['evaluate', '--policies', 'magic'],
    ['evaluate', '--setting', 'nope'], ['evaluate', '--sigma-range', '0.03,0.01'],
    ['evaluate', '--steps', '2'], ['evaluate', '--jobs', '0'],
    ['evaluate', '--search-fixed', '0:0.02'], ['evaluate', '--jobs', 'two'],
    ['evaluate', '--plant', 'robot'], ['evaluate', '--mismatch', 'mass=-1'],
])
def test_bad_arguments_are_one_error_line_and_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        code = main(argv)
        raise SystemExit(code)
    assert exit_info.value.code == 2
    lines = _error_lines(capsys)
    assert len(lines) == 1, lines


def test_mujoco_plant_walks_the_swing_heights_a_policy_recommends(tmp_path, capsys):
    """With σ = 3 cm corrected_swing raises the apex; the multibody walks it."""
    pytest.importorskip('mujoco')
    path = tmp_path / 'summary.json'
    assert main(['evaluate', '--setting', 'mujoco', '--sigma-range', '0.03,0.03', '--seed',
                 '1', '--steps', '5', '--policies', 'baseline,corrected_swing', '--jobs', '1',
                 '--quiet', '--json', str(path)]) == 0
    policies = json.loads(path.read_text())['settings'][0]['policies']
    assert policies['baseline']['mean_swing_height_m'] == pytest.approx(0.03)
    assert policies['corrected_swing']['mean_swing_height_m'] > 0.035


def test_json_has_the_documented_keys(tmp_path, capsys):
    path = tmp_path / 'out' / 'summary.json'
    assert main(['evaluate', '--steps', '12', '--seed', '1,2', '--setting', 'hard',
                 '--policies', 'baseline,fixed=0.01,corrected', '--jobs', '1', '--quiet',
                 '--json', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'setting hard' in out and 'fixed+10mm' in out and 'falls by reason' in out
    doc = json.loads(path.read_text())
    assert set(doc) == set(stats.JSON_KEYS['document']) - {'search'}
    assert doc['format'] == stats.SUMMARY_FORMAT
    assert doc['bootstrap']['resamples'] == stats.BOOTSTRAP_RESAMPLES
    (setting,) = doc['settings']
    assert set(setting) == set(stats.JSON_KEYS['setting'])
    assert list(setting['policies']) == ['baseline', 'fixed+10mm', 'corrected']
    for policy in setting['policies'].values():
        assert set(policy) == set(stats.JSON_KEYS['policy'])
    comparison_keys = {k for k in stats.JSON_KEYS['comparison'] if not k.startswith('<')}
    for comparison in setting['comparisons']:
        assert set(comparison) == comparison_keys | {
            k + '_ci' for k in comparison_keys if k not in ('mode', 'baseline')}
    assert len(setting['runs']) == 6
    for run in setting['runs']:
        assert set(run) == set(stats.JSON_KEYS['run']) and run['steps'] == 12
    # The summary's runs are enough to redo any paired comparison: against baseline it is
    # the summary's own, to round-off.
    runs = {}
    for run in setting['runs']:
        runs.setdefault(run['mode'], []).append(run)
    for comparison in setting['comparisons']:
        again = stats.paired_bootstrap_totals(stats.totals_from_json_runs(runs['baseline']),
                                              stats.totals_from_json_runs(
                                                  runs[comparison['mode']]))
        for key in ('falls_rel_pct', 'mean_abs_phi_rel_pct'):
            for a, b in ((again[key], comparison[key]),
                         *zip(again[key + '_ci'], comparison[key + '_ci'])):
                assert math.isnan(a) if b is None else a == pytest.approx(b, rel=1e-9,
                                                                          abs=1e-12)


def test_fixed_search_reports_the_best_offset(tmp_path, capsys):
    path = tmp_path / 'search.json'
    assert main(['evaluate', '--steps', '10', '--seed', '1', '--setting', 'hard',
                 '--search-fixed', '0:0.01:2', '--jobs', '1', '--quiet',
                 '--json', str(path)]) == 0
    assert 'best fixed offset' in capsys.readouterr().out
    (found,) = json.loads(path.read_text())['search']
    assert [c['offset_m'] for c in found['candidates']] == [0.0, 0.01]
    best = min(found['candidates'], key=lambda c: (c['falls'], c['mean_abs_phi']))
    assert found['best_offset_m'] == best['offset_m']


def test_a_state_plan_variant_file_sets_its_look_ahead(config, tmp_path):
    variant = tmp_path / 'nodes5.yaml'
    variant.write_text('ground_height_corrector:\n  ros__parameters:\n    solver:\n'
                       '      plan_nodes: 5\n      plan_offsets: [0.0, 0.01]\n')
    plain, tuned = parse_policies(f'corrected,corrected={variant}', 0.008, config)
    assert (plain.label, tuned.label) == ('corrected', 'corrected:nodes5')
    solver = tuned.build(config, num_threads=1).solver
    assert solver.config.solver.plan_nodes == 5
    assert solver.config.solver.plan_offsets == (0.0, 0.01)
    assert plain.build(config, num_threads=1).solver.config.solver == config.solver
