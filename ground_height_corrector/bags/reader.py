"""Read a ROS 2 MCAP bag (rosbag2's or :class:`~.writer.BagWriter`'s) into ROS messages.

The file is scanned from the start, record by record, so a bag whose recorder died
(no summary at the end) or that was cut off inside a chunk is read as far as it is
intact: :attr:`BagReader.truncation` says where it stopped and what was read. Every
problem that makes a bag unusable raises :class:`BagError` with one clear message.
Messages of the requested topics are kept as CDR bytes and deserialised with
``rclpy.serialization.deserialize_message`` into the installed message classes
(no DDS, no ``rclpy.init``).
"""

from __future__ import annotations

import collections
import dataclasses
import os
from typing import Iterable, Iterator

from ground_height_corrector.bags import definitions

_NS = 1e-9


class BagError(Exception):
    """A bag that cannot be used as asked; the message says why (and what could be read)."""


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One channel of the bag."""

    name: str
    type: str                       # schema name, e.g. geometry_msgs/msg/PoseStamped
    message_count: int              # messages read (all of them unless truncated)
    schema_encoding: str
    message_encoding: str
    offered_qos_profiles: str
    type_hash: str


@dataclasses.dataclass(frozen=True)
class BagMessage:
    """One deserialised message, with its record's times [ns since the epoch]."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    message: object


@dataclasses.dataclass(frozen=True)
class Truncation:
    """Where a damaged or unfinished file stopped being readable."""

    readable_bytes: int             # the file is intact up to here
    size: int
    messages: int                   # messages read before that point (all topics)
    last_log_time: int | None
    reason: str

    def describe(self, path: str) -> str:
        """One sentence for the user."""
        until = ('no message' if self.last_log_time is None else
                 f'{self.messages} messages up to log time {self.last_log_time * _NS:.3f} s')
        return (f'{path} is truncated or damaged after byte {self.readable_bytes} of '
                f'{self.size} ({self.reason}): read {until}; the rest of the file is lost')


@dataclasses.dataclass(frozen=True)
class _Raw:
    order: int
    channel_id: int
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


def absolute(topic: str) -> str:
    """Return a ROS topic name as bags store it (with the leading slash)."""
    return topic if topic.startswith('/') else '/' + topic


class BagReader:
    """The topics, metadata and messages of one MCAP file (read once, at construction)."""

    def __init__(self, path):
        self.path = str(path)
        self.profile = ''
        self.library = ''
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncation: Truncation | None = None
        self._schemas = {}
        self._channels = {}
        self._raw: dict[int, list[_Raw]] = collections.defaultdict(list)
        self._scan()
        self.undecodable: dict[str, tuple[int, str]] = {}    # topic -> (count, first reason)

    # -- scanning -------------------------------------------------------------------------
    def _scan(self) -> None:
        from mcap.exceptions import InvalidMagic
        from mcap.records import Channel, Header, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader
        try:
            size = os.path.getsize(self.path)
            stream = open(self.path, 'rb')
        except OSError as exc:
            raise BagError(f'cannot open {self.path}: {exc.strerror or exc}') from None
        count, last_log, good = 0, None, 0
        with stream:
            records = StreamReader(stream, validate_crcs=True).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except InvalidMagic:
                    stream.seek(0)
                    start = stream.read(8)
                    raise BagError(f'{self.path} is not an MCAP file (it starts with '
                                   f'{start!r}, not the MCAP magic)') from None
                except Exception as exc:  # noqa: BLE001 - mcap's, struct's, a decompressor's
                    if good == 0:
                        raise BagError(f'{self.path} is not a readable MCAP file '
                                       f'({_reason(exc)})') from None
                    self.truncation = Truncation(good, size, count, last_log, _reason(exc))
                    break
                good = stream.tell()
                if isinstance(record, Header):
                    self.profile, self.library = record.profile, record.library
                elif isinstance(record, Schema):
                    self._schemas[record.id] = record
                elif isinstance(record, Channel):
                    self._channels[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    self._raw[record.channel_id].append(_Raw(
                        count, record.channel_id, record.log_time, record.publish_time,
                        record.sequence, bytes(record.data)))
                    count += 1
                    last_log = record.log_time if last_log is None else max(last_log,
                                                                            record.log_time)
        self.message_count = count

    # -- topics ---------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every channel by topic name."""
        out = {}
        for channel in self._channels.values():
            schema = self._schemas.get(channel.schema_id)
            out[channel.topic] = TopicInfo(
                channel.topic, schema.name if schema is not None else '',
                len(self._raw.get(channel.id, ())),
                schema.encoding if schema is not None else '', channel.message_encoding,
                channel.metadata.get('offered_qos_profiles', ''),
                channel.metadata.get('topic_type_hash', ''))
        return out

    def describe_topics(self) -> str:
        """Describe the topics as ``/a (pkg/msg/A, 3 messages), ...``."""
        topics = self.topics
        if not topics:
            return 'none'
        return ', '.join(f'{t.name} ({t.type or "no schema"}, {t.message_count} messages)'
                         for t in sorted(topics.values(), key=lambda t: t.name))

    def topic(self, name: str, type_name: str | None = None) -> TopicInfo:
        """Return the topic ``name``; BagError if the bag lacks it or it has another type."""
        info = self.topics.get(absolute(name))
        if info is None:
            raise BagError(f'{self.path} has no topic {absolute(name)}; its topics: '
                           f'{self.describe_topics()}')
        if type_name is not None and info.type != type_name:
            raise BagError(f'topic {info.name} in {self.path} has the type '
                           f'{info.type or "(no schema)"}, expected {type_name}')
        if info.message_encoding != 'cdr':
            raise BagError(f'topic {info.name} in {self.path} is encoded as '
                           f'{info.message_encoding!r}, not CDR: not a ROS 2 bag topic')
        return info

    # -- messages -------------------------------------------------------------------------
    def messages(self, topics: Iterable[str]) -> Iterator[BagMessage]:
        """Messages of ``topics`` in log-time order (file order for equal times), deserialised.

        A message that does not deserialise into its installed class is skipped and
        counted in :attr:`undecodable`.
        """
        from rclpy.serialization import deserialize_message
        wanted = {absolute(t) for t in topics}
        raws, classes, types = [], {}, {}
        for channel in self._channels.values():
            if channel.topic not in wanted:
                continue
            schema = self._schemas.get(channel.schema_id)
            if schema is None:
                raise BagError(f'topic {channel.topic} in {self.path} has no schema')
            classes[channel.id] = definitions.message_class(schema.name)
            types[channel.id] = schema.name
            raws.extend(self._raw.get(channel.id, ()))
        raws.sort(key=lambda r: (r.log_time, r.order))
        for raw in raws:
            topic = self._channels[raw.channel_id].topic
            try:
                message = deserialize_message(raw.data, classes[raw.channel_id])
            except Exception as exc:  # noqa: BLE001 - any decoding failure of foreign data
                count, reason = self.undecodable.get(topic, (0, _reason(exc)))
                self.undecodable[topic] = (count + 1, reason)
                continue
            yield BagMessage(topic, types[raw.channel_id], raw.log_time, raw.publish_time,
                             raw.sequence, message)


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    name = type(exc).__name__
    return f'{name}: {text}' if text else name
