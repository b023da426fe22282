"""Bags: rosbag2's MCAP layout, recording real topics, the reader's errors, offline replay.

The recording tests run the node in-process (the support package's Graph: real DDS on
loopback) with a BagRecorder next to it; the file is then decoded with the MCAP ROS 2
package's own decoder, not only with ours. Bad bags go through the command line.
"""

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # conftest sets these too
os.environ.setdefault('ROS_DOMAIN_ID', '58')

import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
import yaml  # noqa: E402

from ground_height_corrector import cli, replay  # noqa: E402
from ground_height_corrector.bags import definitions  # noqa: E402
from ground_height_corrector.bags.reader import BagReader  # noqa: E402
from ground_height_corrector.bags.recorder import (  # noqa: E402
    BagRecorder, PARAMETERS_METADATA, RecordedTopic, parameters_metadata)
from ground_height_corrector.bags.writer import BagWriter  # noqa: E402
from ground_height_corrector.model import params  # noqa: E402
from ground_height_corrector.runtime.faults import FaultInjection  # noqa: E402
from support.inprocess import Graph, TIMEOUT  # noqa: E402
from support.messages import estimate, walking  # noqa: E402

ESTIMATE = 'geometry_msgs/msg/PoseWithCovarianceStamped'
TOPICS = (RecordedTopic('surface_estimate', PoseWithCovarianceStamped),
          RecordedTopic('walking_parameters', Float64MultiArray),
          RecordedTopic('corrected_surface', PoseWithCovarianceStamped),
          RecordedTopic('/diagnostics', DiagnosticArray))


# -- message definitions (no ROS) ------------------------------------------------------------
def test_definition_is_the_installed_msg_text_with_each_dependency_once():
    text = definitions.full_definition(ESTIMATE)
    own = definitions.share_directory('geometry_msgs') / 'msg' / 'PoseWithCovarianceStamped.msg'
    assert text.startswith(own.read_text())
    separator = '\n' + '=' * 80 + '\nMSG: '
    deps = [part.split('\n', 1)[0] for part in text.split(separator)[1:]]
    # Depth first, sorted per level, each once: what rosbag2's definition cache writes.
    assert deps == ['geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose',
                    'geometry_msgs/Point', 'geometry_msgs/Quaternion', 'std_msgs/Header',
                    'builtin_interfaces/Time']
    assert definitions.type_hash(ESTIMATE).startswith('RIHS01_')
    with pytest.raises(definitions.DefinitionError, match='no_such_msgs'):
        definitions.full_definition('no_such_msgs/msg/Thing')


# -- recording real topics -------------------------------------------------------------------
class Recording:
    """The node under test, a probe and a BagRecorder in one Context (real DDS)."""

    def __init__(self, path, overrides=None, faults=None, topics=TOPICS):
        self.graph = Graph(overrides=overrides, faults=faults)
        self.recorder = BagRecorder(path, topics, context=self.graph.context,
                                    metadata={PARAMETERS_METADATA:
                                              parameters_metadata(self.graph.node)})
        self.executor = SingleThreadedExecutor(context=self.graph.context)
        self.executor.add_node(self.recorder)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        end = time.monotonic() + TIMEOUT
        while self.graph.node.outputs.corrected.get_subscription_count() < 2:
            assert time.monotonic() < end, 'the recorder did not match the node'
            time.sleep(0.02)
        time.sleep(0.3)      # the probe's publishers reach the recorder too

    def wait_recorded(self, topic, count):
        end = time.monotonic() + TIMEOUT
        while self.recorder.writer.counts.get(topic, 0) < count:
            assert time.monotonic() < end, f'{topic}: {self.recorder.writer.counts}'
            time.sleep(0.01)

    def close(self):
        counts = self.recorder.close()
        self.executor.shutdown(timeout_sec=2.0)
        self.recorder.destroy_node()
        self.graph.close()
        self.thread.join(2.0)
        return counts


def _sequential_session(rec):
    """Estimates one at a time (each waits for its answer), a walking change in between."""
    sent, stamp = [], 0
    sigmas = (0.01, 0.002, 0.014, 0.006, 0.0, 0.03, 0.004)
    for phase, step_length in enumerate((None, 0.30)):
        if step_length is not None:
            rec.graph.set_walking(step_length=step_length)
        for i, sigma in enumerate(sigmas):
            stamp += 1
            msg = estimate(mu=0.02 * i - 0.05, variance=sigma ** 2, stamp=(100 + stamp, 7))
            rec.graph.send(msg)
            rec.graph.probe.output_for((100 + stamp, 7), timeout=30.0)
            sent.append(msg)
    return sent


@pytest.mark.slow
def test_recorded_real_topics_decode_with_the_mcap_ros2_decoder(tmp_path):
    path = tmp_path / 'session.mcap'
    rec = Recording(str(path))
    try:
        start_ns = time.time_ns()
        sent = _sequential_session(rec)
        rec.wait_recorded('/corrected_surface', len(sent))
        rec.wait_recorded('/diagnostics', 1)
        answers = [m for _, m in rec.graph.probe.outputs]
    finally:
        counts = rec.close()
    end_ns = time.time_ns()
    assert counts['/surface_estimate'] == len(sent) and counts['/walking_parameters'] == 1

    decoded = {}
    with open(path, 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message, value in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((message, value))
    # rosbag2's layout: profile, schemas pkg/msg/Type in ros2msg, CDR channels with QoS.
    assert header.profile == 'ros2' and 'ground_height_corrector' in header.library
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {ESTIMATE, 'std_msgs/msg/Float64MultiArray',
                            'diagnostic_msgs/msg/DiagnosticArray'}
    assert all(s.encoding == 'ros2msg' for s in schemas.values())
    assert schemas[ESTIMATE].data.decode() == definitions.full_definition(ESTIMATE)
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert qos and set(qos[0]) == {
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}
    qos = yaml.safe_load(next(c for c in summary.channels.values()
                              if c.topic == '/corrected_surface').metadata[
        'offered_qos_profiles'])
    assert qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
    assert qos[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}     # infinite
    metadata = {m.name: m.metadata for m in make_reader(open(path, 'rb')).iter_metadata()}
    assert metadata['rosbag2'] == {'ROS_DISTRO': 'jazzy'}

    # Every field of what was published, as the independent decoder reads it.
    got = decoded['/surface_estimate']
    assert len(got) == len(sent)
    for msg, (record, value) in zip(sent, got):
        assert value.header.frame_id == msg.header.frame_id
        assert (value.header.stamp.sec, value.header.stamp.nanosec) == (
            msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert value.pose.pose.position.z == msg.pose.pose.position.z
        assert value.pose.pose.orientation.z == msg.pose.pose.orientation.z
        assert list(value.pose.covariance) == list(msg.pose.covariance)
        assert start_ns <= record.publish_time <= record.log_time <= end_ns
    assert [r.sequence for r, _ in got] == list(range(1, len(sent) + 1))
    assert [v.pose.pose.position.z for _, v in decoded['/corrected_surface']] == [
        m.pose.pose.position.z for m in answers]
    walking_value = decoded['/walking_parameters'][0][1]
    assert [d.label for d in walking_value.layout.dim] == [
        'step_length', 'step_duration', 'swing_height']
    assert list(walking_value.data) == [0.30, 0.8, 0.03]
    diagnostic = decoded['/diagnostics'][-1][1].status[0]
    assert {kv.key for kv in diagnostic.values} >= {'estimates', 'published'}

    # The replay reproduces every recorded answer exactly (one at a time: no timing).
    result = replay.replay(BagReader(path), replay.recorded_config(BagReader(path)),
                           log=lambda *_: None)
    statuses = [r.status for r in result.rows]
    assert statuses == ['match'] * len(sent), [(r.sigma, r.status) for r in result.rows]
    assert max(abs(r.recorded - r.z_exp) for r in result.rows) <= replay.TOLERANCE
    assert {r.source for r in result.rows} >= {'cache', 'simulated', 'passthrough'}
    assert result.counts['walking_updates'] == 1


EVENTS = RecordedTopic(replay.EVENTS_TOPIC, DiagnosticArray)


@pytest.mark.slow
def test_solver_events_make_a_session_with_deadline_fallbacks_replay_exactly(tmp_path):
    # Every full solve takes longer than the deadline: the worker's estimates get their
    # fallback, the late curves enter the cache afterwards, at a time the answers do not
    # show. The solver events say it; the replay then reproduces every answer, and counts
    # the fallbacks as timing-dependent.
    path = tmp_path / 'fallbacks.mcap'
    rec = Recording(str(path), overrides={'node.deadline_fraction': 0.25},
                    faults=FaultInjection(solve_delay=0.5), topics=TOPICS + (EVENTS,))
    sigmas = (0.01, 0.002, 0.002, 0.014, 0.0, 0.02, 0.006, 0.03, 0.01)
    try:
        node = rec.graph.node
        for i, sigma in enumerate(sigmas):
            stamp = (200 + i, 3)
            rec.graph.send(estimate(mu=0.01 * i - 0.03, variance=sigma ** 2, stamp=stamp))
            rec.graph.probe.output_for(stamp, timeout=30.0)
            if i == 5:      # the next estimate arrives while the worker still solves this one
                continue
            time.sleep(0.05)
            end = time.monotonic() + TIMEOUT
            while node.dispatcher.busy:
                assert time.monotonic() < end, 'the worker did not finish'
                time.sleep(0.01)
        d = rec.graph.diag()
        rec.wait_recorded('/corrected_surface', len(sigmas))
        rec.wait_recorded(EVENTS.name, d['published'] + d['simulations'])
    finally:
        rec.close()
    assert d['deadline_misses'] >= 3 and d['late_results'] >= 3 and d['published'] == len(sigmas)
    reader = BagReader(path)
    result = replay.replay(reader, replay.recorded_config(reader), log=lambda *_: None)
    figures = result.reproduction()
    assert result.topics['events'] == replay.EVENTS_TOPIC
    assert figures['answered'] == len(sigmas) and figures['fallbacks'] == d['fallbacks']
    assert figures['reproduced'] == figures['considered'] > 0, replay.summary_lines(result)
    assert figures['fallbacks_reproduced'] == figures['fallbacks']
    assert {r.recorded_source for r in result.rows} >= {'cache', 'passthrough',
                                                        'fallback_last_offset'}
    lines = replay.summary_lines(result)
    assert any('timing-dependent (fallback at a deadline)' in line for line in lines), lines
    # Without the events the same bag is replayed by inference; the fallbacks are
    # recognised by their value.
    inferred = replay.replay(reader, replay.recorded_config(reader), use_events=False,
                             log=lambda *_: None)
    assert inferred.topics['events'] is None
    assert inferred.reproduction()['fallbacks'] >= 1


# -- replay: the sensor error a log shows ----------------------------------------------------
def _synthetic_bag(path, n, bias, scale, seed=3):
    """Estimates and touchdowns (truth = μ + bias + scale·σ·noise), no recorded answers."""
    rng = np.random.default_rng(seed)
    with BagWriter(path) as writer:
        for i in range(n):
            sigma = 0.004 + 0.004 * (i % 3)
            msg = estimate(mu=0.01 * (i % 5), variance=sigma ** 2, stamp=(10 + i, 0),
                           frame='map')
            writer.write('/surface_estimate', msg, log_time=10 ** 18 + i * 10 ** 6)
            touch = PointStamped()
            touch.header = msg.header
            touch.point.z = msg.pose.pose.position.z + bias + scale * sigma * rng.normal()
            writer.write('/touchdown', touch, log_time=10 ** 18 + i * 10 ** 6 + 5000)


@pytest.mark.slow
def test_replay_reports_the_sensor_bias_and_scale_from_touchdowns(tmp_path, capsys):
    path = tmp_path / 'touchdowns.mcap'
    _synthetic_bag(path, 200, bias=0.004, scale=2.0)
    code = cli.main(['replay', str(path), '--out', str(tmp_path / 'out'), '--no-plot'])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = list(csv.DictReader(open(tmp_path / 'out' / 'replay.csv')))
    assert len(rows) == 200 and list(rows[0]) == list(replay.CSV_COLUMNS)
    error = replay.sensor_error([_row(r) for r in rows])
    assert abs(error['bias'] - 0.004) < 0.0015 and abs(error['scale'] - 2.0) < 0.3
    assert 'sensor error from 200 touchdowns' in out and 'recorded answers: none' in out
    assert all(float(r['replayed_z']) > float(r['mu']) for r in rows)   # the correction


def _row(r):
    return replay.Row(0, '', float(r['mu']), float(r['sigma']), float(r['replayed_z']), 0.0,
                      r['source'], math.nan, touchdown=float(r['touchdown_z']))


# -- bad bags: one clear message, exit 2 (1 for a truncated bag), no traceback ----------------
def _estimates_bag(path, n=30, chunk_size=None):
    kwargs = {} if chunk_size is None else {'chunk_size': chunk_size}
    with BagWriter(path, **kwargs) as writer:
        for i in range(n):
            writer.write('/surface_estimate', estimate(stamp=(1 + i, 0)),
                         log_time=10 ** 18 + i * 10 ** 7)


def _replay_cli(capsys, *argv):
    code = cli.main(['replay', *map(str, argv), '--no-plot'])
    captured = capsys.readouterr()
    assert 'Traceback' not in captured.err
    return code, captured.out, captured.err


def test_not_an_mcap_file_and_a_missing_file(tmp_path, capsys):
    text = tmp_path / 'notes.mcap'
    text.write_text('hello, this is not a bag\n' * 10)
    code, _, err = _replay_cli(capsys, text, '--out', tmp_path)
    assert code == 2 and 'is not an MCAP file' in err and err.count('\n') == 1
    code, _, err = _replay_cli(capsys, tmp_path / 'missing.mcap', '--out', tmp_path)
    assert code == 2 and 'cannot open' in err and err.count('\n') == 1


def test_unknown_topics_and_a_wrong_schema(tmp_path, capsys):
    path = tmp_path / 'bag.mcap'
    with BagWriter(path) as writer:
        writer.write('/surface_estimate', String(data='not a pose'), log_time=10 ** 18)
        writer.write('/elsewhere', estimate(), log_time=10 ** 18 + 1)
    code, _, err = _replay_cli(capsys, path, '--out', tmp_path)
    assert code == 2 and err.count('\n') == 1
    assert ('topic /surface_estimate in' in err and 'has the type std_msgs/msg/String, '
            'expected geometry_msgs/msg/PoseWithCovarianceStamped' in err)
    code, _, err = _replay_cli(capsys, path, '--out', tmp_path, '--estimate-topic', '/perception')
    assert code == 2 and 'has no topic /perception; its topics: /elsewhere' in err
    code, _, err = _replay_cli(capsys, path, '--out', tmp_path, '--estimate-topic', 'elsewhere',
                               '--walking-topic', 'gait')
    assert code == 2 and 'has no topic /gait' in err


def test_a_bag_without_estimates(tmp_path, capsys):
    path = tmp_path / 'empty.mcap'
    with BagWriter(path) as writer:
        writer.add_topic('/surface_estimate', ESTIMATE)
        writer.write('/walking_parameters', walking(), log_time=10 ** 18)
    code, _, err = _replay_cli(capsys, path, '--out', tmp_path)
    assert code == 2 and err.count('\n') == 1
    assert 'has no surface estimates on /surface_estimate' in err
    assert '/walking_parameters (std_msgs/msg/Float64MultiArray, 1 messages)' in err


def test_undecodable_estimates(tmp_path, capsys):
    path = tmp_path / 'garbage.mcap'
    with BagWriter(path) as writer:
        writer.add_topic('/surface_estimate', ESTIMATE)
        writer.write('/surface_estimate', b'\x00\x01\x00\x00garbage', log_time=10 ** 18)
    code, _, err = _replay_cli(capsys, path, '--out', tmp_path)
    assert code == 2 and 'could be decoded as' in err and 'Traceback' not in err


@pytest.mark.slow
def test_a_truncated_bag_is_replayed_as_far_as_it_is_readable(tmp_path, capsys):
    path = tmp_path / 'full.mcap'
    _estimates_bag(path, n=60, chunk_size=2048)
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    reader = BagReader(cut)
    assert reader.truncation is not None and 0 < reader.message_count < 60
    code, out, err = _replay_cli(capsys, cut, '--out', tmp_path / 'out')
    assert code == replay.EXIT_TRUNCATED
    assert 'is truncated or damaged after byte' in err
    assert f'read {reader.message_count} messages up to log time' in err
    rows = list(csv.DictReader(open(tmp_path / 'out' / 'replay.csv')))
    assert len(rows) == reader.message_count


def test_bag_errors_are_not_tracebacks_from_the_console_script(tmp_path):
    text = tmp_path / 'x.mcap'
    text.write_bytes(b'\x89MCAP0\r\n' + b'\xff' * 40)      # the magic, then garbage
    proc = subprocess.run([sys.executable, '-m', 'ground_height_corrector.cli', 'replay',
                           str(text), '--out', str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr and proc.stderr.count('\n') == 1
    assert 'not a readable MCAP file' in proc.stderr


def test_writer_closes_once_and_drops_late_writes(tmp_path):
    writer = BagWriter(tmp_path / 'w.mcap')
    writer.write('/surface_estimate', estimate(), log_time=10 ** 18)
    writer.close()
    writer.close()
    assert writer.write('/surface_estimate', estimate()) is False and writer.dropped == 1
    assert BagReader(tmp_path / 'w.mcap').topics['/surface_estimate'].message_count == 1


def test_recorded_parameters_become_the_replay_config(tmp_path):
    defaults = params.load_config()
    path = tmp_path / 'p.mcap'
    flat = dict(defaults.flat_items(), **{'solver.grid_points': 81, 'use_sim_time': False})
    flat = {k: list(v) if isinstance(v, tuple) else v for k, v in flat.items()}
    with BagWriter(path, metadata={PARAMETERS_METADATA: {'parameters': json.dumps(flat)}}):
        pass
    config, text = replay.choose_config(BagReader(path), None)
    assert config.solver.grid_points == 81 and 'stored in the bag' in text
    config, text = replay.choose_config(BagReader(path), params.default_config_path())
    assert config.solver.grid_points == defaults.solver.grid_points
    assert 'differ from the recorded node in 1: solver.grid_points' in text
