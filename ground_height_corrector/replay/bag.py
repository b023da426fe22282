"""How the replay finds its topics in a bag and reads the node's events and status.

Topic types, the (stamp, frame) key that pairs answers with estimates, the node's
``~/solver_events`` and the status values of its diagnostics.
"""

from __future__ import annotations

from ground_height_corrector.bags.reader import BagReader, absolute
from ground_height_corrector.model import params
from ground_height_corrector.ros import diagnostics as diag_names
from ground_height_corrector.ros import inputs

ESTIMATE_TYPE = 'geometry_msgs/msg/PoseWithCovarianceStamped'
WALKING_TYPE = 'std_msgs/msg/Float64MultiArray'
TOUCHDOWN_TYPE = 'geometry_msgs/msg/PointStamped'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
EVENTS_TOPIC = '/ground_height_corrector/solver_events'   # the node's ~/solver_events


def header_key(header) -> tuple[int, str]:
    return inputs.stamp_ns(header.stamp), header.frame_id


def optional_topic(reader: BagReader, name: str, type_name: str, explicit: bool):
    """Return the topic if the bag has it; missing is an error only if the user named it."""
    if not explicit and absolute(name) not in reader.topics:
        return None
    return reader.topic(name, type_name).name


def status_values(msg) -> dict[str, str] | None:
    """Return the corrector's key-values in a DiagnosticArray (None: not its status)."""
    for status in msg.status:
        if status.name == diag_names.STATUS_NAME:
            return {kv.key: kv.value for kv in status.values}
    return None


def status_count(values: dict, key: str) -> int | None:
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return None


def solver_events(reader: BagReader, topic: str) -> list:
    """Read the node's ``~/solver_events`` in order: (kind, source, key, μ, σ, walking)."""
    events = []
    for bag_message in reader.messages([topic]):
        msg = bag_message.message
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name not in ('answer', 'solve'):
                continue
            try:
                mu, sigma = float(values['mu']), float(values['sigma'])
                walking = (tuple(float(values[f]) for f in params.WALKING_FIELDS)
                           if all(f in values for f in params.WALKING_FIELDS) else None)
            except (KeyError, ValueError):
                continue
            events.append((status.name, status.message, header_key(msg.header), mu, sigma,
                           walking))
    return events
