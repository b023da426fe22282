"""The markers' CDR bytes, written into a template: publishing one answer's costs ~10 µs.

rclpy converts a message to its C form field by field when it publishes it: for the
three or four ``visualization_msgs/Marker`` of an answer that is 15–20 µs per marker,
and building the message objects costs as much again. The markers of
``markers.marker_specs`` always have the same layout for a given frame and set of
markers (the namespaces, types, actions and the apex arrow's two points are fixed; only
numbers change), so their CDR bytes are those of a template with the numbers written at
fixed offsets, straight from the specs' plain numbers.

:class:`MarkerWire` makes the template of each layout once: every number it writes gets
a distinct sentinel, the template is serialised (``rclpy.serialization``), and each
sentinel's offset is where it occurs, exactly once (with a second set of sentinels
there too: rclpy's buffer keeps old bytes in the alignment padding). Before a layout is
used, the bytes it produces for the markers at hand are read back
(``deserialize_message``) and compared with the same markers built as messages and
serialised by rclpy (colours are float32); a layout whose sentinels are not unique, or
whose bytes read back as anything else, is never used (None: the caller publishes the
message). They are compared as messages, not
byte for byte: rclpy leaves CDR's alignment padding as it finds it in memory. Adjacent
numbers are written with one ``struct`` call. ``publisher.publish(bytes)`` sends the
bytes as they are (``publish_raw``).
"""

from __future__ import annotations

import struct

from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from ground_height_corrector.ros import markers as mk

# The CDR format of each number a marker's spec holds: the header stamp, then
# markers.VALUE_FIELDS, then the points' coordinates.
_STAMP_FORMATS = ('<i', '<I')
_VALUE_FORMATS = ('<i',) + ('<d',) * 10 + ('<f',) * 4 + ('<i', '<I')
MAX_LAYOUTS = 16       # frames × marker sets kept; beyond them the message path is used


def _sentinel(fmt: str, serial: int):
    """Return a value of the field's type that no other number of the template holds."""
    if fmt == '<d':
        return 7.0e5 + serial + 0.123456789
    if fmt == '<f':
        return float(3000 + serial)             # exact in float32
    return (900_000_000 if fmt == '<I' else 800_000_000) + 7919 * serial


def _numbers(stamp, specs):
    """Every number the template takes, in the order of its patches."""
    out = []
    for spec in specs:
        out.extend(stamp)
        out.extend(spec.values)
        for point in spec.points:
            out.extend(point)
    return out


def _formats(specs):
    out = []
    for spec in specs:
        out.extend(_STAMP_FORMATS + _VALUE_FORMATS)
        out.extend(['<d'] * (3 * len(spec.points)))
    return out


def _runs(patches) -> list:
    """Merge (offset, format, number index) at adjacent offsets into (offset, Struct, indices)."""
    runs, start, fmt, indices, end = [], None, '', [], None
    for offset, field, index in sorted(patches):
        if offset != end:
            if indices:
                runs.append((start, struct.Struct('<' + fmt), indices))
            start, fmt, indices = offset, '', []
        fmt += field[1:]
        indices.append(index)
        end = offset + struct.calcsize(field)
    if indices:
        runs.append((start, struct.Struct('<' + fmt), indices))
    return runs


class MarkerWire:
    """Serialise the marker specs of one answer by writing their numbers into a template."""

    def __init__(self):
        self._layouts: dict[tuple, tuple | None] = {}    # layout -> (template, runs) or None
        self._checked: set[tuple] = set()

    def serialize(self, header, specs) -> bytes | None:
        """Return the CDR bytes of ``markers.build(header, specs)`` (None: use the message)."""
        key = (header.frame_id, tuple((s.ns, s.type, s.action, len(s.points)) for s in specs))
        layout = self._layouts.get(key, False)
        if layout is False:
            if len(self._layouts) >= MAX_LAYOUTS:
                return None
            layout = self._layouts[key] = self._template(header.frame_id, specs)
        if layout is None:
            return None
        template, runs = layout
        data = bytearray(template)
        numbers = _numbers((header.stamp.sec, header.stamp.nanosec), specs)
        for offset, packer, indices in runs:
            packer.pack_into(data, offset, *[numbers[i] for i in indices])
        out = bytes(data)
        if key not in self._checked:          # once per layout: it reads back as the markers
            expected = deserialize_message(serialize_message(mk.build(header, specs)),
                                           MarkerArray)
            try:
                agrees = deserialize_message(out, MarkerArray) == expected
            except Exception:  # noqa: BLE001 - bytes rclpy cannot read: not this layout
                agrees = False
            if not agrees:
                self._layouts[key] = None
                return None
            self._checked.add(key)
        return out

    @staticmethod
    def _template(frame: str, specs) -> tuple | None:
        formats = _formats(specs)
        # Two sets of sentinels: rclpy's buffer keeps old bytes in the alignment padding,
        # so an earlier template's sentinels can be there too; a field is only where the
        # first set's value stands in one serialisation and the second's in the other.
        first, second = ([_sentinel(fmt, serial + shift) for serial, fmt in enumerate(formats)]
                         for shift in (0, len(formats)))
        templates = [serialize_message(_filled(frame, specs, values))
                     for values in (first, second)]
        if len(templates[0]) != len(templates[1]):
            return None
        patches = []
        for index, fmt in enumerate(formats):
            a, b = struct.pack(fmt, first[index]), struct.pack(fmt, second[index])
            at = [p for p in _occurrences(templates[0], a) if templates[1][p:p + len(b)] == b]
            if len(at) != 1:
                return None
            patches.append((at[0], fmt, index))
        return templates[0], _runs(patches)


def _occurrences(data: bytes, pattern: bytes) -> list[int]:
    out, at = [], data.find(pattern)
    while at >= 0:
        out.append(at)
        at = data.find(pattern, at + 1)
    return out


def _filled(frame: str, specs, sentinels) -> MarkerArray:
    """Return markers of the layout of ``specs`` holding ``sentinels`` instead of numbers."""
    filled, stamps, at = [], [], 0
    for spec in specs:
        stamps.append(sentinels[at:at + 2])
        values = tuple(sentinels[at + 2:at + 2 + len(spec.values)])
        at += 2 + len(spec.values)
        points = tuple(tuple(sentinels[at + 3 * j:at + 3 * j + 3])
                       for j in range(len(spec.points)))
        at += 3 * len(spec.points)
        filled.append(spec._replace(values=values, points=points))
    array = mk.build(Header(frame_id=frame), filled)
    for marker, (sec, nanosec) in zip(array.markers, stamps):   # each its own stamp
        own = Header(frame_id=frame)
        own.stamp.sec, own.stamp.nanosec = sec, nanosec
        marker.header = own
    return array


def cpu_per_call(calls: int = 5000) -> float:
    """Measure the thread CPU [s] of one answer's specs and bytes, as the node makes them."""
    import time
    header = Header(frame_id='map')
    header.stamp.sec = 12
    wire = MarkerWire()
    calls = max(int(calls), 1)
    wire.serialize(header, mk.marker_specs(1.0, 0.1, 0.1, 0.01, 0.105, 0.04, 0.02))
    start = time.thread_time()
    for i in range(calls):
        wire.serialize(header, mk.marker_specs(0.35 * i, 0.1, 0.1, 0.01, 0.105 + 1e-6 * i,
                                               0.04, 0.02, lifetime=1.6))
    return (time.thread_time() - start) / calls
