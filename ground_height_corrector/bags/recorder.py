"""A node that records topics into a :class:`~.writer.BagWriter` as their messages arrive.

Like ``ros2 bag record`` it subscribes with raw (serialised) callbacks, so the CDR
bytes go to the file untouched, with the receive time as log time, the publisher's
source time as publish time and the publisher's sequence number. A topic's channel
is created at its first message, with the QoS its publishers offer at that moment.
All callbacks of the recorder share one mutually exclusive callback group, so a
multi-threaded executor delivers them one at a time; the writer is locked anyway.
"""

from __future__ import annotations

import dataclasses
import functools
import json

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ground_height_corrector.bags import definitions
from ground_height_corrector.bags.writer import BagWriter
from ground_height_corrector.ros.events import no_event_handlers
from ground_height_corrector.ros.parameters import from_ros

PARAMETERS_METADATA = 'ground_height_corrector'


@dataclasses.dataclass(frozen=True)
class RecordedTopic:
    """A topic to record: name (relative names resolve in the recorder's namespace), class."""

    name: str
    message_class: type
    reliable: bool = True        # reliable subscriptions match reliable publishers only
    depth: int = 100


def _qos(topic: RecordedTopic) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.depth,
                      reliability=(ReliabilityPolicy.RELIABLE if topic.reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=DurabilityPolicy.VOLATILE)


def parameters_metadata(node) -> dict[str, str]:
    """Return a node's parameters as an MCAP metadata record (``parameters``: JSON).

    The corrector's parameters at the start of a recording are what a replay needs to
    start from the same model, grid and warm-up curve.
    """
    values = {name: from_ros(node.get_parameter(name).value)
              for name in sorted(node.list_parameters([], 0).names)}
    return {'node': node.get_fully_qualified_name(), 'parameters': json.dumps(values)}


class BagRecorder(Node):
    """Subscribes to ``topics`` and writes every message to ``path`` until :meth:`close`."""

    def __init__(self, path, topics, *, metadata=None, node_name='ghc_bag_recorder',
                 **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
        self.writer = BagWriter(path, metadata=metadata)
        group = MutuallyExclusiveCallbackGroup()
        self._types = {}
        for topic in topics:
            resolved = self.resolve_topic_name(topic.name)
            self._types[resolved] = definitions.type_name_of(topic.message_class)
            self.create_subscription(
                topic.message_class, topic.name,
                functools.partial(self._on_message, resolved),
                _qos(topic), callback_group=group, raw=True,
                event_callbacks=no_event_handlers())
        self.errors = 0

    def _on_message(self, topic: str, data: bytes, info: dict) -> None:
        try:
            if not self.writer.has_topic(topic):
                publishers = self.get_publishers_info_by_topic(topic)
                hashes = {str(p.topic_type_hash) for p in publishers} - {''}
                self.writer.add_topic(topic, self._types[topic],
                                      [p.qos_profile for p in publishers],
                                      hashes.pop() if len(hashes) == 1 else None)
            self.writer.write(topic, data, log_time=info['received_timestamp'],
                              publish_time=info['source_timestamp'] or None,
                              sequence=info.get('publication_sequence_number'))
        except Exception as exc:  # noqa: BLE001 - a recorder must not take the demo down
            self.errors += 1
            if self.errors == 1:
                self.get_logger().error(f'recording {topic} failed: {type(exc).__name__}: '
                                        f'{exc}')

    @property
    def path(self) -> str:
        """The file written."""
        return self.writer.path

    def close(self) -> dict[str, int]:
        """Finish the file (safe while callbacks still run: later ones are dropped)."""
        self.writer.close()
        return self.writer.counts

    def destroy_node(self):
        """Close the file, then destroy the node."""
        self.close()
        return super().destroy_node()
