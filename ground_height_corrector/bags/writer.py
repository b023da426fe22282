"""Write a ROS 2 bag in rosbag2's MCAP storage layout, without rosbag2 (thread-safe).

What a file from :class:`BagWriter` holds, as rosbag2's MCAP storage plugin writes it:

- header profile ``ros2``; the library string names this package and the MCAP library;
- one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the
  installed definition text with its dependencies (``definitions.full_definition``);
- one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles``
  (rosbag2's YAML list, one entry per publisher, policies as strings) and
  ``topic_type_hash`` (``RIHS01_...``);
- messages: CDR bytes exactly as received (or ``rclpy.serialization.serialize_message``
  of a message object), ``log_time`` = receive time and ``publish_time`` = the
  publisher's source time [ns], ``sequence`` = the publisher's sequence number;
- a metadata record ``rosbag2`` with ``ROS_DISTRO``, and chunk, message and summary
  indexes, so ``ros2 bag info`` / ``ros2 bag play`` with MCAP storage read it.

Not reproduced: rosbag2 writes a directory with ``metadata.yaml`` next to the ``.mcap``;
this writes the single ``.mcap`` file (rosbag2 reads one without ``metadata.yaml`` and
``ros2 bag reindex`` can write that file). Chunks are uncompressed like rosbag2's
default, but carry CRCs (rosbag2 turns chunk CRCs off for speed).
"""

from __future__ import annotations

import threading
import time
from typing import Iterable, Mapping

import yaml

from ground_height_corrector import __version__
from ground_height_corrector.bags import definitions

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
ROS_DISTRO = 'jazzy'
# rosbag2's default MCAP chunk size (768 KiB): a recorder killed without closing loses at
# most the chunk being filled.
CHUNK_SIZE = 768 * 1024
_NS = 1_000_000_000


def _duration(value) -> dict:
    """rmw_time_t as rosbag2 stores it: {sec, nsec} (infinite = 9223372036 s 854775807 ns)."""
    ns = int(getattr(value, 'nanoseconds', value))
    return {'sec': ns // _NS, 'nsec': ns % _NS}


def _policy(value) -> str:
    # rclpy's short keys are the rmw strings rosbag2 writes ('reliable', 'keep_last', ...);
    # a publisher's history is not sent over DDS, so it reads 'unknown' as in rosbag2.
    return str(value.short_key)


def qos_profile_dict(qos) -> dict:
    """Convert an rclpy QoSProfile to rosbag2's ``offered_qos_profiles`` entry (version 9)."""
    return {
        'history': _policy(qos.history),
        'depth': int(qos.depth),
        'reliability': _policy(qos.reliability),
        'durability': _policy(qos.durability),
        'deadline': _duration(qos.deadline),
        'lifespan': _duration(qos.lifespan),
        'liveliness': _policy(qos.liveliness),
        'liveliness_lease_duration': _duration(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def offered_qos_profiles(profiles: Iterable) -> str:
    """Return the channel metadata string: a YAML list of the publishers' QoS (or '')."""
    entries = [qos_profile_dict(q) for q in profiles]
    if not entries:
        return ''
    return yaml.safe_dump(entries, sort_keys=False, default_flow_style=False)


class BagWriter:
    """An MCAP file in rosbag2's layout; ``write`` may be called from any thread.

    Topics are registered with :meth:`add_topic` (or on their first :meth:`write`
    from the message's class). Every record goes to the file as its chunk fills;
    :meth:`close` (also on ``with`` exit) writes the last chunk and the summary.
    Writes after ``close`` are dropped and counted in ``dropped``.
    """

    def __init__(self, path, *, chunk_size: int = CHUNK_SIZE, ros_distro: str = ROS_DISTRO,
                 metadata: Mapping[str, Mapping[str, str]] | None = None):
        from mcap import __version__ as mcap_version
        from mcap.writer import CompressionType, Writer
        self.path = str(path)
        self._lock = threading.Lock()
        self._stream = open(self.path, 'wb')
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library=(
            f'ground_height_corrector {__version__} (python mcap {mcap_version})'))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}       # topic -> (channel id, type)
        self._counts: dict[str, int] = {}
        self._closed = False
        self.dropped = 0
        self._writer.add_metadata('rosbag2', {'ROS_DISTRO': ros_distro})
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    # -- topics ---------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos_profiles: Iterable = (),
                  type_hash: str | None = None) -> None:
        """Register a topic (its schema once per type); DefinitionError if not installed."""
        with self._lock:
            self._add_topic_locked(topic, type_name, qos_profiles, type_hash)

    def _add_topic_locked(self, topic, type_name, qos_profiles, type_hash) -> None:
        if topic in self._channels:
            return
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definitions.full_definition(type_name)
            schema_id = self._writer.register_schema(type_name, SCHEMA_ENCODING,
                                                     text.encode('utf-8'))
            self._schemas[type_name] = schema_id
        metadata = {
            'offered_qos_profiles': offered_qos_profiles(qos_profiles),
            'topic_type_hash': type_hash or definitions.type_hash(type_name),
        }
        channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id, metadata)
        self._channels[topic] = (channel_id, type_name)
        self._counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        """Tell whether ``topic`` has a channel already."""
        with self._lock:
            return topic in self._channels

    # -- messages -------------------------------------------------------------------------
    def write(self, topic: str, message, *, log_time: int | None = None,
              publish_time: int | None = None, sequence: int | None = None) -> bool:
        """Append one message (a ROS message object, or its CDR bytes); False if closed.

        Times are ns since the epoch (``log_time`` defaults to now, ``publish_time`` to
        ``log_time``); ``sequence`` defaults to a per-topic counter from 1.
        """
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            from rclpy.serialization import serialize_message
            data = serialize_message(message)
        log_time = time.time_ns() if log_time is None else int(log_time)
        publish_time = log_time if publish_time is None else int(publish_time)
        with self._lock:
            if self._closed:
                self.dropped += 1
                return False
            if topic not in self._channels:
                if isinstance(message, (bytes, bytearray, memoryview)):
                    raise KeyError(f'topic {topic!r}: add_topic first for raw CDR messages')
                self._add_topic_locked(topic, definitions.type_name_of(message), (), None)
            channel_id, _ = self._channels[topic]
            self._counts[topic] += 1
            seq = self._counts[topic] if sequence is None else int(sequence)
            self._writer.add_message(channel_id, log_time=log_time, data=data,
                                     publish_time=publish_time, sequence=seq & 0xFFFFFFFF)
        return True

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        with self._lock:
            return dict(self._counts)

    # -- end ------------------------------------------------------------------------------
    def close(self) -> None:
        """Write the last chunk and the summary, flush and close the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
                self._stream.flush()
            finally:
                self._stream.close()

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
