"""Feed a bag's recorded inputs through a NodeReplica, in log-time order: ``replay``."""

from __future__ import annotations

import collections
import time

from ground_height_corrector.bags.reader import BagError, BagReader
from ground_height_corrector.model import params
from ground_height_corrector.replay.bag import (
    DIAGNOSTICS_TYPE, ESTIMATE_TYPE, EVENTS_TOPIC, header_key, optional_topic, solver_events,
    status_count, status_values, TOUCHDOWN_TYPE, WALKING_TYPE)
from ground_height_corrector.replay.events import SolverEvents
from ground_height_corrector.replay.replica import NodeReplica
from ground_height_corrector.replay.rows import ReplayResult


def replay(reader: BagReader, config: params.Config, *, estimate_topic=None,
           walking_topic=None, corrected_topic=None, touchdown_topic=None,
           diagnostics_topic=None, events_topic=None, use_events=True,
           log=print) -> ReplayResult:
    """Run the recorded inputs through a NodeReplica; BagError if the bag cannot be used."""
    start = time.perf_counter()
    node = config.node
    estimates = reader.topic(estimate_topic or node.surface_topic, ESTIMATE_TYPE).name
    topics = {
        'estimates': estimates,
        'walking': optional_topic(reader, walking_topic or node.walking_topic, WALKING_TYPE,
                                  walking_topic is not None),
        'corrected': optional_topic(reader, corrected_topic or node.output_topic,
                                    ESTIMATE_TYPE, corrected_topic is not None),
        'touchdowns': optional_topic(reader, touchdown_topic or node.touchdown_topic,
                                     TOUCHDOWN_TYPE, touchdown_topic is not None),
        'diagnostics': optional_topic(reader, diagnostics_topic or '/diagnostics',
                                      DIAGNOSTICS_TYPE, diagnostics_topic is not None),
        'events': optional_topic(reader, events_topic or EVENTS_TOPIC, DIAGNOSTICS_TYPE,
                                 events_topic is not None),
    }
    if reader.topics[estimates].message_count == 0:
        raise BagError(f'{reader.path} has no surface estimates on {estimates}: nothing to '
                       f'replay (its topics: {reader.describe_topics()})')
    answers = collections.defaultdict(collections.deque)
    touchdowns = collections.defaultdict(collections.deque)
    side = {topics['corrected']: answers, topics['touchdowns']: touchdowns}
    side.pop(None, None)
    for bag_message in reader.messages(side):
        msg = bag_message.message
        z = msg.pose.pose.position.z if bag_message.topic == topics['corrected'] else msg.point.z
        side[bag_message.topic][header_key(msg.header)].append((float(z), bag_message.log_time))
    events = (solver_events(reader, topics['events']) if topics['events'] and use_events
              else [])
    if not events:
        topics['events'] = None
    replica = NodeReplica(config, timing=topics['corrected'] is not None, events=bool(events))
    log('warming up the solver (compiling the kernels on a first run) ...')
    warm_up_s = replica.warm_up()
    rows = []
    inputs_topics = [t for t in (estimates, topics['walking'], topics['touchdowns'],
                                 topics['diagnostics']) if t is not None]
    resets = 0
    for bag_message in reader.messages(inputs_topics):
        msg = bag_message.message
        if bag_message.topic == topics['walking']:
            replica.on_walking(msg, bag_message.log_time)
            continue
        if bag_message.topic == topics['touchdowns']:
            replica.on_touchdown(msg, bag_message.log_time)
            continue
        if bag_message.topic == topics['diagnostics']:
            # The node publishes its status right after a reset of the sensor model: the
            # first status with a higher count marks where the reset happened.
            values = status_values(msg)
            count = None if values is None else status_count(values, 'sensor_model_resets')
            if count is not None and count > resets:
                replica.reset_sensor_model(bag_message.log_time)
                resets = count
            continue
        queue = answers.get(header_key(msg.header))
        row = replica.on_estimate(msg, bag_message.log_time, queue.popleft() if queue else None)
        if row is not None:
            if touchdowns.get(row.key):
                row.touchdown = touchdowns[row.key].popleft()[0]
            rows.append(row)
    replica.finish()
    if events:
        SolverEvents(replica).apply(events)
    for row in rows:
        row.classify()
    if replica.counts['estimates'] == 0:
        count, reason = reader.undecodable.get(estimates, (0, ''))
        raise BagError(f'none of the {count} messages on {estimates} in {reader.path} could '
                       f'be decoded as {ESTIMATE_TYPE} (first: {reason})')
    return ReplayResult(rows, replica.counts, topics,
                        sum(len(q) for q in answers.values()),
                        sum(len(q) for q in touchdowns.values()), warm_up_s,
                        time.perf_counter() - start)
