"""Message types: round trips, checks, schemas an MCAP reader can use."""

from __future__ import annotations

import numpy as np
import pytest
from google.protobuf import descriptor_pb2

from controller import messages as m


def test_every_topic_round_trips_and_has_a_schema() -> None:
    for topic, typ in m.TOPICS.items():
        if not topic.startswith("camera/"):  # an empty image fails its checks, rightly
            msg = typ()
            assert m.decode(topic, m.encode(msg)) == msg
        s = m.schema_of(typ)
        fds = descriptor_pb2.FileDescriptorSet.FromString(s.data)
        names = {f"{f.package}.{t.name}" for f in fds.file for t in f.message_type}
        assert s.name in names and s.encoding == "protobuf"


def test_image_round_trip_is_exact() -> None:
    img = np.random.default_rng(0).integers(0, 255, (7, 5, 3), dtype=np.uint8)
    msg = m.image_message(img, 123_456_789_012, "wide")
    back = m.decode("camera/wide/image", m.encode(msg))
    assert back.frame_id == "wide" and back.timestamp.ToNanoseconds() == 123_456_789_012
    np.testing.assert_array_equal(m.image_array(back), img)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_torque_is_rejected(bad: float) -> None:
    with pytest.raises(m.MessageError) as e:
        m.decode("wheels/command", m.encode(m.WheelCommand(tick=1, left=bad, right=0.0)))
    assert e.value.reason == "non_finite"


def test_vision_centroid_outside_unit_square_is_rejected() -> None:
    v = m.VisionGoal(tick=1)
    v.goal_wide.visible, v.goal_wide.u, v.goal_wide.v = True, 1.5, 0.5
    with pytest.raises(m.MessageError, match="outside"):
        m.decode("vision/goal", m.encode(v))


def test_image_with_wrong_size_is_rejected() -> None:
    msg = m.image_message(np.zeros((4, 4, 3), np.uint8), 0, "omni")
    msg.data = msg.data[:-1]
    with pytest.raises(m.MessageError) as e:
        m.decode("camera/omni/image", m.encode(msg))
    assert e.value.reason == "bad_image"


def test_garbage_is_undecodable_not_a_crash() -> None:
    with pytest.raises(m.MessageError) as e:
        m.decode("wheels/command", b"\xff\xff\xff\xff\xff")
    assert e.value.reason == "undecodable"


def test_envelope() -> None:
    assert m.unpack_envelope(m.pack_envelope(7, 2**62)) == (7, 2**62)
    for bad in (None, b"", b"123"):
        with pytest.raises(m.MessageError):
            m.unpack_envelope(bad)


def test_keys() -> None:
    assert m.key("r0", "wheels/command") == "strata/r0/wheels/command"
    assert m.split_key("strata/r7/vision/goal") == ("r7", "vision/goal")
    assert m.split_key("strata/r7/unknown") is None
    assert m.split_key("other/r7/clock") is None
