"""Walked offsets (model/walked.py): the offset rule measured by walking the model."""

import dataclasses
import json
import math

import numpy as np
import pytest

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import walked
from ground_height_corrector.model.params import ConfigError, load_config
from ground_height_corrector.model.scenario import Scenario
from ground_height_corrector.sim.policies import parse_policies
from ground_height_corrector.solver import Solver


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def reference(config):
    scenario = Scenario(config)
    return scenario.reference, float(scenario.prm[dyn.P_HALF_SOLE])


def _table(sigmas=(0.01, 0.02), best=(0.002, 0.010), walking=None, config=None):
    """Studies whose J (fall_probability objective, w = 30) is a parabola with vertex ``best``."""
    studies = []
    for sigma, b in zip(sigmas, best):
        offsets = walked.study_offsets(sigma)
        standing = 0.2 + 50.0 * (offsets - b) ** 2          # no falls: J = E[K | stood]
        studies.append(walked.OffsetStudy(sigma, offsets, np.zeros_like(offsets), standing, 100))
    config = load_config() if config is None else config
    w = walking or {'step_length': config.walking.step_length,
                    'step_duration': config.walking.step_duration,
                    'swing_height': config.walking.swing_height,
                    'double_support_ratio': config.walking.double_support_ratio}
    return walked.WalkedTable(tuple(studies), w, walked.fingerprint(config), 1, 100, 0.0)


# -- the minimiser and the objective -------------------------------------------------------
def test_best_offset_finds_a_parabolas_vertex_between_samples():
    x = np.linspace(-0.01, 0.03, 15)
    assert walked.best_offset(x, (x - 0.0123) ** 2 + 1.0) == pytest.approx(0.0123, abs=1e-9)


def test_best_offset_averages_noise_and_stays_on_the_grid():
    x = np.linspace(-0.01, 0.03, 15)
    rng = np.random.default_rng(3)
    noisy = 1e4 * (x - 0.008) ** 2 + rng.normal(0, 0.02, x.size)
    assert abs(walked.best_offset(x, noisy) - 0.008) < 0.002
    # Least at an end of the grid: the end; a flat (non-convex) fit: the least sample.
    assert walked.best_offset(x, -x) == x[-1]
    dip = np.ones(15)
    dip[4:11] = [0.5, 0.9, 1.0, 0.0, 1.0, 0.9, 0.5]     # a lone low sample, concave fit
    assert walked.best_offset(x, dip) == x[7]


def test_objectives_price_falls_as_configured():
    s = walked.OffsetStudy(0.01, np.array([0.0, 0.01]), np.array([0.1, 0.0]),
                           np.array([0.3, 0.5]), 10)
    np.testing.assert_allclose(s.objective('fall_probability', 30.0), [3.3, 0.5])
    np.testing.assert_allclose(s.objective('expected_cost', 30.0), [3.0 + 0.27, 0.5])


def test_terrain_leaves_its_bound_at_once_like_the_demos():
    """The walk saturates at the bound; clipping the running sum would stick there."""
    from ground_height_corrector.model.walker import stepped_terrain
    from ground_height_corrector.sim.terrain import Terrain
    np.testing.assert_allclose(stepped_terrain(np.array([0.1, -0.01, -0.01]), 0.05),
                               [0.05, 0.04, 0.03])
    # The walked terrain and the demo's are one law: on a long walk both leave the bound
    # (level footholds only where a step is clipped), unlike a clipped running sum.
    for heights in (walked.terrain(400, (3, 0, 1), 0.03),
                    Terrain.generate(400, 0, 0.03).heights):
        assert np.mean(np.diff(heights[3:]) == 0.0) < 0.2


def test_terrain_starts_level_and_keeps_its_bounds():
    h = walked.terrain(400, (1, 2), 0.03)
    assert np.all(h[:3] == 0.0)
    assert np.all(np.abs(np.diff(h)) <= 0.03 + 1e-12)
    assert np.all(np.abs(h) <= walked.MAX_TERRAIN_HEIGHT)
    assert np.all(walked.terrain(50, 1, 0.0) == 0.0)


# -- the walks: signs --------------------------------------------------------------------
def test_an_early_contact_falls_sooner_than_a_late_one(config, reference):
    """A sign error in planned = h + e + δ would swap which side falls.

    With (almost) no noise every touchdown meets z̃ = −δ, and the robot walks the
    plan it was given (the body follows it, the swing clears the higher foothold):
    ground 45 mm above the plan (early contact) falls, 45 mm below does not; only
    a much later contact does.
    """
    ref, half_sole = reference

    def rate(offset):
        return walked.walk_offset(config, 1e-6, offset, ref, half_sole, replicas=1,
                                  steps=12)[0]
    assert rate(0.0) == 0.0
    assert rate(-0.045) > 0.2         # ground 45 mm above the plan
    assert rate(0.045) == 0.0         # 45 mm below it
    assert rate(0.07) > 0.2           # 70 mm below it


def test_walks_are_reproducible_and_share_errors_across_offsets(config, reference):
    ref, half_sole = reference
    a = walked.walk_offset(config, 0.02, 0.01, ref, half_sole, 2, 40, seed=5,
                           terrain_step=0.03)
    b = walked.walk_offset(config, 0.02, 0.01, ref, half_sole, 2, 40, seed=5,
                           terrain_step=0.03)
    assert a == b
    e1 = walked._errors(0.02, (5, 0), 100, 3.0)
    assert np.all(np.abs(e1) <= 0.06) and np.array_equal(e1, walked._errors(0.02, (5, 0), 100,
                                                                            3.0))


# -- the table -----------------------------------------------------------------------------
def test_answer_blends_the_bracketing_studies_in_log_sigma():
    table = _table()
    objective = ('fall_probability', 30.0)
    assert table.answer(0.01, *objective)['offset'] == pytest.approx(0.002, abs=1e-9)
    assert table.answer(0.02, *objective)['offset'] == pytest.approx(0.010, abs=1e-9)
    middle = math.sqrt(0.01 * 0.02)                       # half way in log σ
    assert table.answer(middle, *objective)['offset'] == pytest.approx(0.006, abs=1e-9)
    # Outside the range: the nearest study.
    assert table.answer(0.001, *objective)['offset'] == pytest.approx(0.002, abs=1e-9)
    assert table.answer(0.09, *objective)['offset'] == pytest.approx(0.010, abs=1e-9)
    a = table.answer(0.02, *objective)
    assert a['cost'] < a['cost_at_mu'] and a['fall_probability'] == 0.0


def test_save_load_round_trip_and_bad_files(tmp_path, config):
    table = _table()
    path = str(tmp_path / 'w.json')
    table.save(path)
    back = walked.load(path, config)
    assert back.fingerprint == table.fingerprint and len(back.studies) == 2
    np.testing.assert_array_equal(back.studies[1].standing_cost, table.studies[1].standing_cost)
    with pytest.raises(walked.WalkedError, match='no such file'):
        walked.load(str(tmp_path / 'missing.json'))
    text = open(path).read()
    (tmp_path / 'cut.json').write_text(text[:len(text) // 2])
    with pytest.raises(walked.WalkedError, match='cannot read'):
        walked.load(str(tmp_path / 'cut.json'))
    doc = json.loads(text)
    doc['studies'][0]['fall_rate'] = [float('nan')] * len(doc['studies'][0]['offsets'])
    (tmp_path / 'nan.json').write_text(json.dumps(doc))
    with pytest.raises(walked.WalkedError, match='corrupt'):
        walked.load(str(tmp_path / 'nan.json'))
    doc = json.loads(text)
    doc['studies'].reverse()
    (tmp_path / 'order.json').write_text(json.dumps(doc))
    with pytest.raises(walked.WalkedError, match='increasing'):
        walked.load(str(tmp_path / 'order.json'))
    other = config.replace(contact={'stiffness': config.contact.stiffness * 2})
    with pytest.raises(walked.WalkedError, match='another model'):
        walked.load(path, other)
    assert issubclass(walked.WalkedError, ConfigError)


def test_build_writes_a_table_the_solver_answers_from(tmp_path, config):
    table = walked.build(config, [0.01, 0.02], replicas=1, steps=3, processes=1,
                         terrain_step=0.0)
    assert [s.offsets.size for s in table.studies] == [len(walked.OFFSETS_PER_SIGMA)] * 2
    path = str(tmp_path / 'built.json')
    table.save(path)
    solver = Solver(config.replace(solver={'walked_file': path}))
    answer = solver.solve_walked(0.1, 0.015)
    expected = table.answer(0.015, config.indicator.objective, config.indicator.fall_penalty)
    assert answer.source == 'walked' and answer.simulated == 0
    assert answer.z_exp == pytest.approx(0.1 + expected['offset'], abs=1e-12)
    assert answer.fall_probability == pytest.approx(expected['fall_probability'])


def test_solver_answers_only_the_gait_of_the_table(config):
    solver = Solver(config, walked_table=_table())
    assert solver.solve_walked(0.1, 0.02).offset == pytest.approx(0.010, abs=1e-9)
    assert solver.solve_walked_cached(0.1, 0.0).source == 'mu'          # σ below min_sigma
    other = config.walking.__class__(**{**config.walking.__dict__,
                                        'step_length': config.walking.step_length + 0.05})
    assert solver.solve_walked_cached(0.1, 0.02, other) is None
    assert solver.solve_walked(0.1, 0.02, other).source != 'walked'     # periodic answer
    assert Solver(config).solve_walked_cached(0.1, 0.02) is None        # no table


def test_the_packaged_offsets_belong_to_the_packaged_configuration(config):
    """A change to the packaged model, cost or gait needs `walked build` again."""
    table = walked.load(walked.packaged_path(), config)
    assert table.covers(dataclasses.asdict(config.walking)) and table.sigmas[0] <= 0.002
    offsets = [table.answer(s, config.indicator.objective,
                            config.indicator.fall_penalty)['offset'] for s in table.sigmas]
    assert all(-0.25 * s <= o <= 1.5 * s for o, s in zip(offsets, table.sigmas))


def test_prediction_walked_needs_a_file_and_policies_parse(config):
    with pytest.raises(ConfigError, match='walked_file'):
        config.replace(node={'prediction': 'walked'})
    spec, = parse_policies('corrected_walked', 0.0, config)
    assert spec.label == 'corrected_walked' and spec.overrides == ()
    spec, = parse_policies(f'corrected_walked={walked.packaged_path()}', 0.0, config)
    assert spec.label == 'corrected_walked:walked_offsets'
    assert spec.corrector_config(config).solver.walked_file == walked.packaged_path()


def test_cli_build_writes_offsets_and_checks_its_arguments(tmp_path, capsys):
    from ground_height_corrector.cli import main as cli_main
    out = str(tmp_path / 'cli.json')
    assert cli_main(['walked', 'build', '--out', out, '--sigmas', '0.01:0.02:2',
                     '--replicas', '1', '--steps', '2', '--processes', '1']) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed['out'] == out and len(printed['offsets_m']) == 2
    assert walked.load(out, load_config()).terrain_step == 0.03
    assert cli_main(['walked', 'build', '--out', out, '--sigmas', '0.02:0.01:2']) == 2
    assert '--sigmas' in capsys.readouterr().err
    assert cli_main(['walked', 'build', '--out', out, '--replicas', '0']) == 2


def test_feedback_policy_answers_from_the_walked_offsets_like_the_node(config):
    from ground_height_corrector.sim.policies import PolicySpec, StepRequest
    walked_config = config.replace(node={'prediction': 'walked'},
                                   solver={'walked_file': walked.packaged_path()})
    policy = PolicySpec('corrected_feedback', 'corrected_feedback').build(walked_config)
    planned = policy.plan(StepRequest(1, 0.1, 0.02, walked_config.walking, None))
    assert policy.last.source == 'walked'
    table = walked.load(walked.packaged_path(), config)
    offset = table.answer(0.02, config.indicator.objective, config.indicator.fall_penalty)
    assert planned == pytest.approx(0.1 + offset['offset'], abs=1e-12)   # nothing learned yet
    periodic = PolicySpec('corrected_feedback', 'corrected_feedback').build(config)
    periodic.plan(StepRequest(1, 0.1, 0.02, config.walking, None))
    assert periodic.last.source != 'walked'
