"""Every message on Strata's bus: its type, key expression, encoding and schema.

Payloads are protobuf. Images use Foxglove's well-known ``foxglove.RawImage`` so a
log opens in Foxglove as pictures; everything else is a compact ``strata.*``
message built here from a short field table (no ``protoc`` step). The schema a
recorder writes is the serialized ``FileDescriptorSet`` of the payload's type, and
the recorder writes the payload bytes exactly as they crossed the wire.

Every put also carries an *envelope* as its Zenoh attachment: the sequence number
and the capture (or command) time in ns (16 bytes), the payload's type tag (4 bytes)
and, on a secured robot, a signature of the command (:mod:`controller.signing`), so staleness, drops and latency can
be measured anywhere downstream, and a recorder can fill MCAP's ``sequence`` and
``publish_time`` without decoding the payload. Lockstep publishers use the world's
tick as the sequence number.

Key expressions are ``strata/<robot>/<topic>``; :data:`TOPICS` lists the topics.
"""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError, Message
from mcap_protobuf.schema import build_file_descriptor_set

from hal.errors import StrataError

# -- strata.* message types -------------------------------------------------------------
# name -> [(field, type)], type a scalar name, "repeated <type>", or another message here.
_FIELDS: dict[str, list[tuple[str, str]]] = {
    # One colour blob in one camera. u, v normalised to [0, 1] (u right, v down).
    "Blob": [("visible", "bool"), ("u", "double"), ("v", "double"), ("area_px", "double")],
    # The vision peer's output for one tick: the goal (and the ball) in both cameras.
    "VisionGoal": [
        ("tick", "uint64"),
        ("stamp_ns", "uint64"),
        ("goal_wide", "Blob"),
        ("goal_omni", "Blob"),
        ("ball_wide", "Blob"),
        ("ball_omni", "Blob"),
        ("process_ms", "double"),
    ],
    # Wheel command: normalised torques in [-1, 1] (fraction of the drive's limit),
    # positive forward. ``tick`` is the tick it answers (lockstep).
    "WheelCommand": [
        ("tick", "uint64"),
        ("stamp_ns", "uint64"),
        ("left", "double"),
        ("right", "double"),
        ("source", "string"),
    ],
    # The motor driver's telemetry (CAN backend; absent = not measured): bus V and A,
    # motor / FET deg C, torque estimate N m at the wheel.
    "Wheel": [
        ("angle_rad", "double"),
        ("velocity_rad_s", "double"),
        ("torque_nm", "double"),
        ("bus_voltage_v", "double"),
        ("bus_current_a", "double"),
        ("motor_temp_c", "double"),
        ("fet_temp_c", "double"),
        ("torque_estimate_nm", "double"),
    ],
    # Drive state after a tick's command was applied.
    "WheelState": [
        ("tick", "uint64"),
        ("stamp_ns", "uint64"),
        ("left", "Wheel"),
        ("right", "Wheel"),
        ("health", "string"),
        ("fault", "string"),
        ("engaged", "bool"),
        ("bus", "string"),
        ("torque_limit_nm", "double"),
        ("command_age_ms", "double"),
        ("commands", "uint64"),
        ("timeouts", "uint64"),
        ("rejected", "uint64"),
    ],
    "Pose2D": [("x", "double"), ("y", "double"), ("yaw", "double")],
    # Ground truth from the simulator (analysis and tests only). Metres, radians,
    # field frame: x towards the goal, y left, yaw from +x counter-clockwise.
    "SimPose": [
        ("tick", "uint64"),
        ("sim_time_ns", "uint64"),
        ("robot", "Pose2D"),
        ("ball", "Pose2D"),
        ("goal", "Pose2D"),
    ],
    "Clock": [
        ("tick", "uint64"),
        ("sim_time_ns", "uint64"),
        ("period_ns", "uint64"),
        ("stamp_ns", "uint64"),
        ("lockstep", "bool"),
    ],
    # One layer of the learner at one step.
    "LayerActivation": [
        ("layer", "uint32"),
        ("goal_activation", "repeated double"),
        ("active_module", "int32"),
        ("q_active", "double"),
        ("target_module", "int32"),
    ],
    "Activations": [
        ("tick", "uint64"),
        ("stamp_ns", "uint64"),
        ("mode", "string"),
        ("layers", "repeated LayerActivation"),
    ],
    # A change of the hierarchy: add / move / delete of a module, or a layer built.
    "LearnerEvent": [
        ("tick", "uint64"),
        ("stamp_ns", "uint64"),
        ("kind", "string"),
        ("layer", "uint32"),
        ("module", "int32"),
        ("state", "int32"),
        ("detail_json", "string"),
    ],
}

_SCALARS = {
    "double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
    "float": descriptor_pb2.FieldDescriptorProto.TYPE_FLOAT,
    "bool": descriptor_pb2.FieldDescriptorProto.TYPE_BOOL,
    "uint64": descriptor_pb2.FieldDescriptorProto.TYPE_UINT64,
    "uint32": descriptor_pb2.FieldDescriptorProto.TYPE_UINT32,
    "int32": descriptor_pb2.FieldDescriptorProto.TYPE_INT32,
    "string": descriptor_pb2.FieldDescriptorProto.TYPE_STRING,
    "bytes": descriptor_pb2.FieldDescriptorProto.TYPE_BYTES,
}


def _build_classes() -> dict[str, type[Message]]:
    fdp = descriptor_pb2.FileDescriptorProto(
        name="strata/messages.proto", package="strata", syntax="proto3"
    )
    for name, fields in _FIELDS.items():
        msg = fdp.message_type.add(name=name)
        for number, (fname, ftype) in enumerate(fields, start=1):
            label = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
            if ftype.startswith("repeated "):
                label = descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
                ftype = ftype.removeprefix("repeated ")
            f = msg.field.add(name=fname, number=number, label=label)
            if ftype in _SCALARS:
                f.type = _SCALARS[ftype]
            else:
                f.type = descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE
                f.type_name = f".strata.{ftype}"
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"strata.{name}"))
        for name in _FIELDS
    }


_CLASSES = _build_classes()
Blob = _CLASSES["Blob"]
VisionGoal = _CLASSES["VisionGoal"]
WheelCommand = _CLASSES["WheelCommand"]
WheelStateMsg = _CLASSES["WheelState"]
Pose2D = _CLASSES["Pose2D"]
SimPose = _CLASSES["SimPose"]
Clock = _CLASSES["Clock"]
Activations = _CLASSES["Activations"]
LayerActivation = _CLASSES["LayerActivation"]
LearnerEvent = _CLASSES["LearnerEvent"]

# -- topics ----------------------------------------------------------------------------
#: topic (key expression after ``strata/<robot>/``) -> payload type
TOPICS: dict[str, type[Message]] = {
    "camera/wide/image": RawImage,
    "camera/omni/image": RawImage,
    "vision/goal": VisionGoal,
    "wheels/command": WheelCommand,
    "wheels/state": WheelStateMsg,
    "sim/pose": SimPose,
    "clock": Clock,
    "learner/activations": Activations,
    "learner/events": LearnerEvent,
}

CAMERAS = ("wide", "omni")


def key(robot: str, topic: str) -> str:
    """The key expression of ``topic`` for ``robot``."""
    return f"strata/{robot}/{topic}"


def alive_key(robot: str, node: str) -> str:
    """Liveliness token of a peer."""
    return f"strata/{robot}/alive/{node}"


def split_key(key_expr: str) -> tuple[str, str] | None:
    """(robot, topic) of a Strata key expression, or None if it is not one of ours."""
    parts = str(key_expr).split("/", 2)
    if len(parts) != 3 or parts[0] != "strata" or parts[2] not in TOPICS:
        return None
    return parts[1], parts[2]


@dataclass(frozen=True)
class Schema:
    """What an MCAP channel needs to describe a payload type."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str = "protobuf"


_SCHEMAS: dict[type[Message], Schema] = {}


def schema_of(msg_type: type[Message]) -> Schema:
    """The MCAP schema (protobuf FileDescriptorSet) of a payload type."""
    s = _SCHEMAS.get(msg_type)
    if s is None:
        fds = build_file_descriptor_set(msg_type)
        s = Schema(msg_type.DESCRIPTOR.full_name, "protobuf", fds.SerializeToString())
        _SCHEMAS[msg_type] = s
    return s


# -- envelope (Zenoh attachment) -------------------------------------------------------
_ENVELOPE = struct.Struct("<QQ")
ENVELOPE_SIZE = _ENVELOPE.size
#: the envelope with the payload's type tag (what every Strata publisher sends)
TYPED_SIZE = ENVELOPE_SIZE + 4
#: the typed envelope with a signature: role byte and a 16-byte HMAC (controller.signing)
SIGNED_SIZE = TYPED_SIZE + 1 + 16


def type_tag(msg_type: type[Message]) -> bytes:
    """4 bytes naming a message type (of its full protobuf name's SHA-256), so bytes of
    one type put on another type's key are refused instead of parsing as defaults."""
    tag = _TAGS.get(msg_type)
    if tag is None:
        tag = _TAGS[msg_type] = hashlib.sha256(msg_type.DESCRIPTOR.full_name.encode()).digest()[:4]
    return tag


_TAGS: dict[type[Message], bytes] = {}


@dataclass(frozen=True)
class Envelope:
    """A parsed attachment: ``tag`` is None in a bare 16-byte envelope (a replayed log),
    ``role`` / ``mac`` are None when unsigned."""

    seq: int
    stamp_ns: int
    tag: bytes | None = None
    role: int | None = None
    mac: bytes | None = None

    @property
    def signed_part(self) -> bytes:
        """The bytes of the envelope a signature covers (all but the MAC)."""
        return _ENVELOPE.pack(self.seq, self.stamp_ns) + (self.tag or b"") + bytes([self.role or 0])


def pack_envelope(seq: int, stamp_ns: int, tag: bytes = b"") -> bytes:
    """The attachment: sequence number and capture/command time (ns), LE (16 bytes),
    then the payload's :func:`type_tag` if given (20 bytes)."""
    return _ENVELOPE.pack(seq, stamp_ns) + tag


def parse_envelope(data: bytes | None) -> Envelope:
    """The whole attachment (16, 20 or 52 bytes); :class:`MessageError` if absent or of
    another length."""
    if data is None:
        raise MessageError("no_envelope", "the put carries no envelope attachment")
    n = len(data)
    if n not in (ENVELOPE_SIZE, TYPED_SIZE, SIGNED_SIZE):
        raise MessageError(
            "bad_envelope",
            f"envelope is {n} bytes, expected {ENVELOPE_SIZE}, {TYPED_SIZE} or {SIGNED_SIZE}",
        )
    seq, stamp = _ENVELOPE.unpack_from(data)
    if n == ENVELOPE_SIZE:
        return Envelope(seq, stamp)
    tag = bytes(data[ENVELOPE_SIZE:TYPED_SIZE])
    if n == TYPED_SIZE:
        return Envelope(seq, stamp, tag)
    return Envelope(seq, stamp, tag, data[TYPED_SIZE], bytes(data[TYPED_SIZE + 1 :]))


def unpack_envelope(data: bytes | None) -> tuple[int, int]:
    """(seq, stamp_ns) of an attachment; :class:`MessageError` if absent or malformed."""
    env = parse_envelope(data)
    return env.seq, env.stamp_ns


# -- decoding with checks ---------------------------------------------------------------
class MessageError(StrataError, ValueError):
    """A payload that cannot be used. ``reason`` is a short name for drop counters."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _check_blob(b: Any, name: str) -> None:
    if not _finite(b.u, b.v, b.area_px):
        raise MessageError("non_finite", f"{name} has a non-finite value")
    if b.visible and not (0.0 <= b.u <= 1.0 and 0.0 <= b.v <= 1.0 and b.area_px >= 0):
        raise MessageError("out_of_range", f"{name} centroid ({b.u}, {b.v}) outside [0, 1]")


def _check(topic: str, msg: Any) -> None:
    if isinstance(msg, RawImage):
        if msg.encoding != "rgb8":
            raise MessageError("bad_image", f"image encoding {msg.encoding!r}, expected 'rgb8'")
        if (
            msg.width == 0
            or msg.height == 0
            or msg.step != msg.width * 3
            or len(msg.data) != msg.step * msg.height
        ):
            raise MessageError(
                "bad_image",
                f"image {msg.width}x{msg.height} step {msg.step} "
                f"does not match {len(msg.data)} data bytes",
            )
    elif topic == "vision/goal":
        for name in ("goal_wide", "goal_omni", "ball_wide", "ball_omni"):
            _check_blob(getattr(msg, name), name)
    elif topic == "wheels/command":
        if not _finite(msg.left, msg.right):
            raise MessageError("non_finite", f"torque command ({msg.left}, {msg.right}) not finite")
    elif topic == "wheels/state":
        if not _finite(
            msg.left.torque_nm,
            msg.right.torque_nm,
            msg.left.velocity_rad_s,
            msg.right.velocity_rad_s,
        ):
            raise MessageError("non_finite", "wheel state has a non-finite value")
    elif topic == "sim/pose":
        if not _finite(msg.robot.x, msg.robot.y, msg.robot.yaw):
            raise MessageError("non_finite", "pose has a non-finite value")


def decode(topic: str, payload: bytes) -> Any:
    """Parse and check a payload of ``topic``; :class:`MessageError` says why not."""
    try:
        msg_type = TOPICS[topic]
    except KeyError:
        raise MessageError("unknown_topic", f"no message type for topic {topic!r}") from None
    msg = msg_type()
    try:
        msg.ParseFromString(payload)
    except (DecodeError, RuntimeError, ValueError) as exc:
        raise MessageError("undecodable", f"{topic}: {exc}") from None
    _check(topic, msg)
    return msg


def encode(msg: Message) -> bytes:
    return msg.SerializeToString()


# -- images ------------------------------------------------------------------------------
def image_message(image: np.ndarray, stamp_ns: int, camera: str) -> RawImage:
    """A ``foxglove.RawImage`` (rgb8) of an H x W x 3 uint8 RGB image."""
    h, w = image.shape[:2]
    msg = RawImage(
        frame_id=camera,
        width=w,
        height=h,
        encoding="rgb8",
        step=w * 3,
        data=np.ascontiguousarray(image, dtype=np.uint8).tobytes(),
    )
    msg.timestamp.FromNanoseconds(int(stamp_ns))
    return msg


def image_array(msg: RawImage) -> np.ndarray:
    """The H x W x 3 uint8 view of a checked ``RawImage``."""
    return np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.width, 3)
