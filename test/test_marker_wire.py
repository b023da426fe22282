"""MarkerWire: the markers' CDR bytes written into a template read back as rclpy's own."""

import math

from hypothesis import given, settings, strategies as st
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from ground_height_corrector.ros import markers as mk
from ground_height_corrector.ros import marker_wire as mw

WIRE = mw.MarkerWire()          # one for the module: its layouts are reused across examples


def header(frame='map', sec=12, nanosec=345):
    h = Header(frame_id=frame)
    h.stamp.sec, h.stamp.nanosec = sec, nanosec
    return h


def rclpy_view(h, specs):
    """Return the markers as rclpy serialises and reads them back (float32 colours)."""
    return deserialize_message(serialize_message(mk.build(h, specs)), MarkerArray)


coordinate = st.floats(-1e4, 1e4)
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 1.0))


@settings(max_examples=300, deadline=None)
@given(x=coordinate, y=coordinate, mu=st.floats(-10.0, 10.0), sigma=st.floats(0.0, 1.0),
       z_exp=st.floats(-10.0, 10.0), apex=anything, p_fall=anything,
       lifetime=st.floats(0.0, 1e4), delete=st.booleans(),
       frame=st.sampled_from(['map', 'odom', 'a_much_longer_frame_name']),
       sec=st.integers(0, 2**31 - 1), nanosec=st.integers(0, 999_999_999))
def test_the_bytes_read_back_as_the_markers(x, y, mu, sigma, z_exp, apex, p_fall, lifetime,
                                            delete, frame, sec, nanosec):
    specs = mk.marker_specs(x, y, mu, sigma, z_exp, apex, p_fall, lifetime=lifetime,
                            delete_apex=delete)
    assert specs is not None
    h = header(frame, sec, nanosec)
    data = WIRE.serialize(h, specs)
    assert data is not None
    assert deserialize_message(data, MarkerArray) == rclpy_view(h, specs)


def test_every_layout_the_node_draws_is_written():
    wire = mw.MarkerWire()
    layouts = [mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, 0.04, 0.0),            # apex
               mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, math.nan, 0.0),        # DELETE
               mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, delete_apex=False)]    # 3 markers
    for specs in layouts:
        assert wire.serialize(header(), specs) is not None
    assert len(wire._layouts) == 3 and all(wire._layouts.values())


def test_beyond_the_layouts_kept_the_message_is_used():
    wire = mw.MarkerWire()
    specs = mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, delete_apex=False)
    for i in range(mw.MAX_LAYOUTS):
        assert wire.serialize(header(f'frame_{i}'), specs) is not None
    assert wire.serialize(header('one_too_many'), specs) is None
    assert wire.serialize(header('frame_0'), specs) is not None        # known ones still


def test_a_layout_that_does_not_read_back_is_never_used(monkeypatch):
    wire = mw.MarkerWire()
    specs = mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, delete_apex=False)
    real = mw.MarkerWire._template

    def shifted(frame, specs):              # a template whose offsets are off by 8 bytes
        template, runs = real(frame, specs)
        return template, [(offset + 8, packer, indices) for offset, packer, indices in runs]
    monkeypatch.setattr(mw.MarkerWire, '_template', staticmethod(shifted))
    assert wire.serialize(header(), specs) is None
    assert wire.serialize(header(), specs) is None          # remembered: not tried again
    assert wire._layouts[next(iter(wire._layouts))] is None


@pytest.mark.parametrize('frame', ['', 'map'])
def test_an_empty_or_short_frame(frame):
    specs = mk.marker_specs(0.0, 0.0, 0.0, 0.0, 0.0, 0.03, math.nan)
    data = mw.MarkerWire().serialize(header(frame), specs)
    assert deserialize_message(data, MarkerArray) == rclpy_view(header(frame), specs)


def test_templates_made_after_others_are_still_found():
    """The padding holds an earlier serialisation's bytes (rclpy's buffer keeps them)."""
    specs = mk.marker_specs(1.0, 0.0, 0.1, 0.01, 0.1, 0.04, 0.0)
    for _ in range(20):
        assert mw.MarkerWire().serialize(header(), specs) is not None
