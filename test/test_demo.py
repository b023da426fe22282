"""The closed-loop demo over real ROS topics (a short run in a subprocess), and its bag."""

import json
import os
import subprocess
import sys

import pytest

from ground_height_corrector import replay
from ground_height_corrector.bags.reader import BagReader
from ground_height_corrector.model import params


@pytest.mark.ros
def test_short_demo_runs_both_modes_writes_the_figure_and_a_replayable_bag(tmp_path):
    env = dict(os.environ)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'   # set by conftest
    out = tmp_path / 'demo'
    bag = out / 'demo.mcap'
    # The sensor model in use after 5 touchdowns (not 20): the short corrected runs plan
    # with the learned p for most of their footholds.
    text = open(params.default_config_path()).read()
    assert text.count('min_samples: 20 ') == 1
    config = tmp_path / 'config.yaml'
    config.write_text(text.replace('min_samples: 20 ', 'min_samples: 5 '))
    proc = subprocess.run(
        [sys.executable, '-m', 'ground_height_corrector.cli', '--config', str(config), 'demo',
         '--steps', '15', '--seed', '4,5', '--out', str(out), '--record', str(bag),
         '--json', str(tmp_path / 'demo.json')],
        env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr and 'never retrieved' not in proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()
            if line.split()[:1] in (['4'], ['5'])]
    assert [(r[0], r[1], r[2]) for r in rows] == [
        ('4', 'baseline', '15'), ('4', 'periodic', '15'), ('4', 'corrected', '15'),
        ('5', 'baseline', '15'), ('5', 'periodic', '15'), ('5', 'corrected', '15')]
    # Baseline plans at μ (zero offset); the corrector overestimates (offset > 0).
    assert float(rows[0][7]) == 0.0 and float(rows[1][7]) > 0.0 and float(rows[2][7]) > 0.0
    # The periodic runs' corrector never saw a state and warned of none; the corrected
    # runs' robot published its state before every footstep request.
    lines = proc.stdout.splitlines()
    (periodic_line,) = [x for x in lines if x.startswith('corrector of the baseline and '
                                                         'periodic runs')]
    assert 'robot states received 0' in periodic_line and 'state_fallback' not in proc.stderr
    (corrected_line,) = [x for x in lines if x.startswith('corrector of the corrected runs')]
    assert 'robot states received 0' not in corrected_line
    # The evaluation's summary: per policy, the paired comparison with its interval.
    assert 'setting default:' in proc.stdout and 'falls by reason' in proc.stdout
    assert '[95 % CI]' in proc.stdout
    (setting,) = json.loads((tmp_path / 'demo.json').read_text())['settings']
    assert list(setting['policies']) == ['baseline', 'periodic', 'corrected']
    assert setting['seeds'] == [4, 5]
    assert [c['mode'] for c in setting['comparisons']] == ['periodic', 'corrected']
    assert (out / 'demo.png').stat().st_size > 20000

    # The bag holds every demo topic; replaying it reproduces the corrector's answers.
    reader = BagReader(bag)
    assert reader.truncation is None
    counts = {name: t.message_count for name, t in reader.topics.items()}
    # The bag records the baseline and periodic runs (2 seeds × 2 runs × 15 steps).
    assert counts['/surface_estimate'] == 60 and counts['/footstep_request'] >= 60
    assert counts['/walking_parameters'] >= 60 and counts['/diagnostics'] >= 1
    assert counts[replay.EVENTS_TOPIC] >= counts['/corrected_surface']
    assert f'recorded {sum(counts.values())} messages into {bag}' in proc.stdout
    result = replay.replay(reader, replay.recorded_config(reader), log=lambda *_: None)
    answered = [r for r in result.rows if r.status != 'unanswered']
    assert len(answered) == counts['/corrected_surface'] and result.unpaired_answers == 0
    # The sensor model is reset before each run (which the node's status shows at once);
    # the baseline runs send estimates faster than the corrector solves. With the node's
    # solver events the replay rebuilds the order of its solves: every answer that was
    # not a deadline fallback (those depend on the machine's load) is reproduced.
    assert result.counts['sensor_model_resets_replayed'] == 4
    assert counts.get('/touchdown', 0) == 0          # the periodic runs report none
    figures = result.reproduction()
    assert figures['considered'] > 0.8 * len(answered), replay.summary_lines(result)
    assert figures['reproduced'] == figures['considered'], replay.summary_lines(result)
    assert all(abs(r.recorded - r.z_exp) <= replay.TOLERANCE for r in answered
               if not r.timing_dependent)
    assert result.counts['planned_checked'] >= len(answered)

    # The RViz markers: one array per answer the rate bound let through, each drawn at its
    # answer (z_exp) in the estimate's frame and place.
    markers_topic = '/ground_height_corrector/markers'
    assert 1 <= counts[markers_topic] <= counts['/corrected_surface']
    answers = {(m.message.header.stamp.sec, m.message.header.stamp.nanosec):
               m.message.pose.pose.position for m in reader.messages(['/corrected_surface'])}
    drawn = 0
    for m in reader.messages([markers_topic]):
        plan = {marker.ns: marker for marker in m.message.markers}['ground_height_corrector/z_exp']
        answer = answers[(plan.header.stamp.sec, plan.header.stamp.nanosec)]
        assert plan.header.frame_id == 'map' and plan.lifetime.sec + plan.lifetime.nanosec > 0
        assert (plan.pose.position.x, plan.pose.position.y, plan.pose.position.z) == (
            answer.x, answer.y, answer.z)
        drawn += 1
    assert drawn == counts[markers_topic]
    # The README's picture is drawn from such a recording by doc/figures/markers.py.
    png = tmp_path / 'markers.png'
    script = os.path.join(os.path.dirname(__file__), '..', 'doc', 'figures', 'markers.py')
    drew = subprocess.run([sys.executable, script, str(bag), str(png)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert drew.returncode == 0, drew.stderr[-2000:]
    assert 'marker arrays of run -1 of 4' in drew.stdout and png.stat().st_size > 10000


@pytest.mark.ros
def test_short_demo_with_the_state_from_odometry_and_imu(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'ground_height_corrector.cli', 'demo', '--steps', '8',
         '--seed', '4', '--no-plot', '--bridge'],
        env=dict(os.environ), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line.split() for line in proc.stdout.splitlines() if line.split()[:1] == ['4']]
    assert [r[1] for r in rows] == ['baseline', 'periodic', 'corrected', 'corrected_bridge']
    (line,) = [x for x in proc.stdout.splitlines()
               if x.startswith('corrector of the corrected_bridge runs')]
    # Every step after the first touchdown: a state from the robot's odometry and IMU.
    states = int(line.split('states from odometry and IMU ')[1].split()[0])
    assert states >= 6, line
    assert 'robot states received 0' in line          # the labelled topic is not read
