"""Touchdown feedback through real topics: the node learns its sensor's error and plans with it.

In-process (``support.inprocess``): the probe publishes estimates and touchdowns
(geometry_msgs/PointStamped, the estimate's header), calls ``~/reset_sensor_model``,
and reads ``/diagnostics``. The restart from the state file by a real process is in
``test_node_process.py``; the estimator itself in ``test_sensor_model.py``.
"""

import json
import math

import numpy as np
import pytest
from std_srvs.srv import Trigger

from ground_height_corrector.runtime.feedback import SAVE_EVERY
from ground_height_corrector.sensor_model import SensorModel
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import walking_key
from support.inprocess import call_service, graph
from support.messages import MU, SIGMA, estimate, touchdown

pytestmark = [pytest.mark.ros]

BIAS = 0.006                 # [m] the ground is this much above what the sensor says
RESET = '/ground_height_corrector/reset_sensor_model'


def teach(g, n, first=10, bias=BIAS, frame='odom', seed=0):
    """Walk ``n`` footholds: estimate, its answer, then its touchdown; return the answers."""
    noise = SIGMA * np.random.default_rng(seed).standard_normal(n)
    answers = []
    for i in range(n):
        stamp = (first + i, 0)
        answers.append(g.probe.output_for(g.send(estimate(stamp=stamp, frame=frame)))
                       .pose.pose.position.z)
        before = g.diag()['touchdowns']
        g.probe.touchdowns.publish(touchdown(MU + bias + noise[i], stamp=stamp, frame=frame))
        g.wait_counter('touchdowns', before + 1)
    return answers


def expected_answer(g, mu, sigma):
    """z_exp of the node's own cached curve for (mu, sigma) (what the node should publish)."""
    solver = g.node.dispatcher.solver
    curve = solver.peek_curve(walking_key(g.node.config.walking))
    return solver.solve_with(mu, sigma, curve, remember=False).z_exp


def test_touchdowns_teach_b_and_c_and_later_estimates_are_planned_with_them():
    with graph(overrides={'sensor_model.min_samples': 8}) as g:
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        answers = teach(g, 12)
        d = g.diag()
        assert d['touchdowns'] == d['touchdowns_paired'] == 12
        assert d['touchdowns_unpaired'] == 0 and d['rejected_total'] == 0
        assert d['sensor_model_in_use'] == 'bias_scale' and d['sensor_model_samples'] == 12
        assert d['sensor_model_frame'] == 'odom'
        b, c = d['sensor_model_bias_m'], d['sensor_model_scale']
        assert abs(b - BIAS) < 3 * d['sensor_model_bias_sd_m'] and 0.4 < c < 2.5
        assert d['sensor_model_scale_sd'] > 0 and d['sensor_model_effective_samples'] > 8
        # The first 8 answers trust the claimed (μ, σ); the model is in use from the 9th.
        assert answers[0] == pytest.approx(expected_answer(g, MU, SIGMA), abs=1e-9)
        out = g.probe.output_for(g.send(estimate(stamp=(100, 0)))).pose.pose.position.z
        assert out == pytest.approx(expected_answer(g, MU + b, c * SIGMA), abs=1e-9)
        assert g.diag()['last_offset_m'] == pytest.approx(out - MU, abs=1e-12)   # from μ


def test_mode_off_learns_but_plans_with_the_claimed_p_and_a_bare_off_is_read_as_off():
    """``-p sensor_model.mode:=off`` arrives as the YAML boolean false: it means 'off'."""
    with graph(overrides={'sensor_model.mode': False, 'sensor_model.min_samples': 8}) as g:
        assert g.node.get_parameter('sensor_model.mode').value == 'off'
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        teach(g, 12)
        d = g.diag()
        assert d['touchdowns_paired'] == 12 and d['sensor_model_samples'] == 12
        assert d['sensor_model_in_use'] == 'off'
        out = g.probe.output_for(g.send(estimate(stamp=(100, 0)))).pose.pose.position.z
        assert out == pytest.approx(expected_answer(g, MU, SIGMA), abs=1e-9)


def test_the_predicted_risk_of_each_answer_is_in_the_diagnostics():
    with graph(overrides={'node.diagnostics_period': 0.1}) as g:
        d = g.diag()
        assert all(d[k] is None for k in ('last_expected_cost', 'last_expected_cost_at_mu',
                                          'last_fall_probability',
                                          'last_fall_probability_at_mu'))
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        z = g.probe.output_for(g.send(estimate(stamp=(3, 0)))).pose.pose.position.z
        solver = g.node.dispatcher.solver
        solution = solver.solve_with(MU, SIGMA, solver.peek_curve(
            walking_key(g.node.config.walking)), remember=False)
        assert solution.z_exp == pytest.approx(z, abs=1e-9)
        d = g.diag()
        assert d['last_expected_cost'] == pytest.approx(solution.expected_cost)
        assert d['last_expected_cost_at_mu'] == pytest.approx(solution.expected_cost_at_mu)
        assert d['last_fall_probability'] == pytest.approx(solution.fall_probability)
        assert d['last_fall_probability_at_mu'] == pytest.approx(
            solution.fall_probability_at_mu)
        assert d['last_expected_cost'] <= d['last_expected_cost_at_mu']   # z_exp minimises J
        assert 0.0 <= d['last_fall_probability'] <= 1.0
        # A passthrough has no K curve: the keys say none, never nan.
        g.send(estimate(variance=0.0, stamp=(4, 0)))
        g.probe.output_for((4, 0))
        status = g.probe.wait_for(lambda: next(
            (s for s in reversed(g.probe.statuses)
             if {kv.key: kv.value for kv in s.values}.get('last_source') == 'passthrough'),
            None))
        values = {kv.key: kv.value for kv in status.values}
        assert values['last_fall_probability'] == 'none'
        assert values['sensor_model_bias_sd_m'] == 'none'       # no touchdown yet
        assert 'nan' not in {v for k, v in values.items()
                             if k.startswith(('last_expected', 'last_fall', 'sensor_model'))}


def test_bad_touchdowns_are_counted_by_reason_and_the_model_stays_finite():
    with graph(overrides={'sensor_model.min_samples': 2}) as g:
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        teach(g, 3)
        bad = [touchdown(math.nan, stamp=(50, 0)), touchdown(math.inf, stamp=(51, 0)),
               touchdown(MU + 1.0, stamp=(12, 0)),              # its estimate: already used
               touchdown(MU, stamp=(999, 0)),                   # no such estimate
               touchdown(MU, stamp=(10, 0)),                    # second one for estimate 10
               touchdown(MU, stamp=(10, 0), frame=''),
               touchdown(MU, stamp=(10, 1_500_000_000))]
        g.send(estimate(stamp=(50, 0)))
        g.send(estimate(stamp=(51, 0)))
        g.send(estimate(stamp=(52, 0)))
        g.probe.output_for((52, 0))
        bad.append(touchdown(MU + 0.5, stamp=(52, 0)))           # 0.5 m from its μ: absurd
        before = g.diag()['touchdowns']
        for msg in bad:
            g.probe.touchdowns.publish(msg)
        g.wait_counter('touchdowns', before + len(bad))
        d = g.diag()
        assert d['rejected.touchdown_non_finite'] == 2
        assert d['rejected.touchdown_duplicate'] == 2
        assert d['touchdowns_unpaired'] == 1
        assert d['rejected.touchdown_empty_frame_id'] == 1
        assert d['rejected.touchdown_invalid_stamp'] == 1
        assert d['rejected.touchdown_absurd'] == 1
        assert d['touchdowns_paired'] == 3 and d['sensor_model_samples'] == 3
        assert all(math.isfinite(d[k]) for k in ('sensor_model_bias_m', 'sensor_model_scale',
                                                 'sensor_model_bias_sd_m'))


def test_reset_service_forgets_what_was_learned():
    # A long diagnostics period: the status right after the reset is the one the reset sends.
    with graph(overrides={'sensor_model.min_samples': 3, 'node.diagnostics_period': 60.0}) as g:
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        teach(g, 4)
        assert g.diag()['sensor_model_in_use'] == 'bias_scale'
        response = call_service(g, Trigger, RESET, Trigger.Request())
        assert response.success and '4 touchdowns' in response.message
        d = g.diag()
        assert d['sensor_model_resets'] == 1 and d['sensor_model_samples'] == 0

        def reset_status():
            for status in g.probe.statuses:
                values = {kv.key: kv.value for kv in status.values}
                if values.get('sensor_model_resets') == '1':
                    return values
        values = g.probe.wait_for(reset_status, timeout=5.0)
        assert values['sensor_model_samples'] == '0'
        out = g.probe.output_for(g.send(estimate(stamp=(200, 0)))).pose.pose.position.z
        assert out == pytest.approx(expected_answer(g, MU, SIGMA), abs=1e-9)


def test_state_file_is_written_every_few_touchdowns_and_at_shutdown(tmp_path):
    path = tmp_path / 'sensor.json'
    path.write_text('{"format": "something else"')            # corrupt: a fresh model
    overrides = {'sensor_model.state_file': str(path)}
    with graph(overrides=overrides) as g:
        assert g.diag()['sensor_model_samples'] == 0
        g.set_walking(step_length=0.35, step_duration=0.8, swing_height=0.03)
        teach(g, SAVE_EVERY)
        g.wait_counter('sensor_model_saves', 1)
        assert len(json.loads(path.read_text())['frames']['odom']) == SAVE_EVERY
        teach(g, 3, first=100)
        learned = g.diag()
    # Closing the node wrote the 3 touchdowns since the last save.
    model = SensorModel.from_config(load_config().replace(
        sensor_model={'state_file': str(path)}))
    assert model.load(str(path)) is None
    stats = model.stats('odom')
    assert stats['samples'] == SAVE_EVERY + 3
    assert stats['bias_m'] == pytest.approx(learned['sensor_model_bias_m'], abs=1e-12)
