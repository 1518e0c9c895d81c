"""Versioned, fixed-layout binary messages exchanged over Zenoh and written to MCAP.

Every message is a little-endian packed record: a 16-byte header followed by the message's fields.

    header: version u16 | msg_type u16 | seq u32 | stamp_ns u64 (CLOCK_MONOTONIC of the sender)

`decode` validates the size, the version, the type, the enum fields, that every float is finite and
the message's own physical checks (`Message.check`: a RobotState must be a state a Go1 can be in), and
raises `MessageError` (one line) otherwise. Layouts are numpy structured dtypes (`describe_layout`
documents them for the MCAP schema records); each message packs and unpacks through a
`struct.Struct` derived from its dtype.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, TypeVar

import numpy as np

from deploy.dtype_struct import struct_of
from go1_stl.contract.errors import UserError
from robots.go1 import constants as robot

PROTOCOL_VERSION = 2
"""2: Telemetry `events` u32 (new NodeEvent bits), SimTruth `contact_flags`; RobotState decoding
rejects physically impossible states."""
NJ = robot.NUM_JOINTS
_OBS_DIM = 45
"""go1_stl.contract.observation.POLICY_OBS_DIM; checked by the tests (deploy does not import the trainer)."""

HEADER_DTYPE = np.dtype([("version", "<u2"), ("msg_type", "<u2"), ("seq", "<u4"), ("stamp_ns", "<u8")])


class MessageError(UserError):
    """A payload that is not a valid message of the expected type; one line."""


class MessageType(IntEnum):
    ROBOT_STATE = 1
    JOINT_COMMAND = 2
    HIGH_LEVEL_COMMAND = 3
    SIM_TRUTH = 4
    TELEMETRY = 5


class CommandMode(IntEnum):
    """How the motor side runs the joints."""

    DAMPING = 0
    """tau = -kd (dq) only: q_des and kp are ignored."""
    PD = 1
    """tau = kp (q_des - q) + kd (dq_des - dq) + tau_ff, clamped to the torque limit."""


class CommandFlag(IntFlag):
    RELEASE_STAND = 1
    """Sim bridge only: take the robot off its stand (the real robot ignores it)."""


class StateFlag(IntFlag):
    ON_STAND = 1
    """Sim bridge only: the trunk is held by the stand."""
    COMMAND_STALE = 2
    """The motor side had no fresh command and damps."""


class HighLevelFlag(IntFlag):
    E_STOP = 1
    HAS_TARGET = 2
    """target_height_m / target_pitch_deg are set (else the policy's sidecar target is used)."""
    REARM = 4
    """Leave a latched DAMPING for PASSIVE (then stand-up and policy again) once no fault persists."""


class TruthContact(IntFlag):
    """SimTruth `contact_flags`: what of the robot touches the ground besides its feet."""

    NON_FOOT = 1
    """Anything but the feet: trunk, hips, thighs or calves."""
    TRUNK = 2


class NodeMode(IntEnum):
    PASSIVE = 0
    STAND_UP = 1
    POLICY = 2
    DAMPING = 3


class NodeEvent(IntFlag):
    """Why the node did what it did at a tick (telemetry `events`)."""

    STALE_STATE = 1
    NONFINITE = 2
    E_STOP = 4
    TARGET_CLAMPED = 8
    TORQUE_CLAMPED = 16
    INTERRUPTED = 32
    DURATION_REACHED = 64
    LATE = 128
    """This tick published its command after deadline + the late threshold."""
    TICK_ERROR = 256
    """An exception in decode, estimator, observation, policy or clamp: the tick damps."""
    INVALID_STATES = 512
    """`SafetyConfig.invalid_state_limit` RobotStates in a row were rejected (impossible or malformed)."""
    OVERRUN = 1024
    """The node itself ran more than `SafetyConfig.max_overrun_periods` control periods late."""
    TILT = 2048
    """The estimated attitude or height left the envelope around the target (`SafetyConfig.tilt_*`)."""
    COMMAND_LIMITED = 4096
    """A HighLevelCommand outside its bounds: velocity saturated, or its posture target ignored."""
    REARMED = 8192
    """An operator re-armed the node: DAMPING -> PASSIVE."""
    MOTOR_SIDE_EXITED = 16384
    """Dry run: a motor-side process the node started with has exited (the run ends)."""


FAULT_EVENTS = (
    NodeEvent.STALE_STATE
    | NodeEvent.NONFINITE
    | NodeEvent.E_STOP
    | NodeEvent.TICK_ERROR
    | NodeEvent.INVALID_STATES
    | NodeEvent.OVERRUN
    | NodeEvent.TILT
)
"""Events that latch DAMPING until an operator re-arms (HighLevelFlag.REARM)."""
STOP_EVENTS = NodeEvent.INTERRUPTED | NodeEvent.DURATION_REACHED | NodeEvent.MOTOR_SIDE_EXITED
"""Events that end the run (DAMPING, then exit; no re-arm)."""

JOINT_RANGE_MARGIN_RAD = 0.2
"""A RobotState whose q is further than this outside the joint range is impossible (mechanical stops)."""
MAX_JOINT_SPEED_RAD_S = 100.0
"""|dq| above this is impossible for a Go1 joint (velocity limits 20-30 rad/s)."""
QUAT_NORM_TOLERANCE = 0.01
"""| |q_imu| - 1 | above this: not an orientation."""


_VEC = ("<f8", (NJ,))
_JOINT_LOWER = np.array(robot.JOINT_LOWER_RAD)
_JOINT_UPPER = np.array(robot.JOINT_UPPER_RAD)
_M = TypeVar("_M", bound="Message")


def _zeros(n: int, dtype: str = "<f8") -> Any:
    return field(default_factory=lambda: np.zeros(n, dtype=dtype))


class Message:
    """Base of every message: `seq`, `stamp_ns` and the fields of `FIELDS` (same names as the
    dataclass fields). Subclasses are dataclasses.

    A message is packed and unpacked with one `struct.Struct` derived from its numpy dtype (so the
    layout has one definition): per message, one C call and plain Python on the values, instead of
    a numpy call per field, which on a motor side's cold caches costs several times as much."""

    TYPE: ClassVar[MessageType]
    FIELDS: ClassVar[list[tuple]]
    ENUMS: ClassVar[dict[str, type]] = {}
    dtype: ClassVar[np.dtype]
    size: ClassVar[int]
    _struct: ClassVar[struct.Struct]
    _fields: ClassVar[list[tuple[str, int, int | None, str]]]
    """(name, first position in the unpacked tuple, number of values or None for a scalar, dtype)."""
    _array_runs: ClassVar[list[list]]
    """Consecutive array fields of one dtype: (first position, end, dtype, [(name, start, end) in the run])."""
    _float_fields: ClassVar[list[tuple[str, int, int]]]
    _float32_fields: ClassVar[frozenset[str]]
    _float_positions: ClassVar[list[int]]

    seq: int
    stamp_ns: int

    def __init_subclass__(cls) -> None:
        super().__init_subclass__()
        cls.dtype = np.dtype(HEADER_DTYPE.descr + list(cls.FIELDS))
        cls.size = cls.dtype.itemsize
        cls._struct, index, _ = struct_of(cls.dtype)
        cls._fields = fields = [
            (spec[0], index[spec[0]][0], index[spec[0]][1] if len(spec) > 2 else None, np.dtype(spec[1]).str)
            for spec in cls.FIELDS
        ]
        runs: list[list] = []
        for name, first, count, fmt in fields:
            if count is None:
                continue
            if not (runs and runs[-1][2] == fmt and runs[-1][1] == first):
                runs.append([first, first, fmt, []])
            run = runs[-1]
            run[1] = first + count
            run[3].append((name, first - run[0], first - run[0] + count))
        cls._array_runs = runs
        cls._float_fields = [(n, f, f + (c or 1)) for n, f, c, fmt in fields if fmt in ("<f4", "<f8")]
        cls._float32_fields = frozenset(n for n, _, _, fmt in fields if fmt == "<f4")
        cls._float_positions = [i for _, first, end in cls._float_fields for i in range(first, end)]

    def encode(self) -> bytes:
        values: list = [PROTOCOL_VERSION, int(self.TYPE), self.seq, self.stamp_ns]
        for name, _, count, _ in self._fields:
            value = getattr(self, name)
            if name in self._float32_fields:
                # Through float32 as numpy casts it (out of range -> inf), which struct refuses to do.
                value = np.asarray(value, dtype=np.float32).tolist()
            if count is None:
                values.append(value.item() if isinstance(value, np.generic) else value)
            else:
                values.extend(value.tolist() if isinstance(value, np.ndarray) else value)
        return self._struct.pack(*values)

    @classmethod
    def decode(cls: type[_M], payload: bytes | bytearray | memoryview) -> _M:
        name = cls.__name__
        if len(payload) != cls.size:
            raise MessageError(f"{name}: payload is {len(payload)} bytes, expected {cls.size}")
        v = cls._struct.unpack_from(payload)
        version, msg_type, seq, stamp_ns = v[:4]
        if version != PROTOCOL_VERSION:
            raise MessageError(f"{name}: protocol version {version}, expected {PROTOCOL_VERSION}")
        if msg_type != cls.TYPE:
            raise MessageError(f"{name}: message type {msg_type}, expected {int(cls.TYPE)}")
        # A sum of finite floats is finite unless it overflows; only then is each value looked at.
        if not math.isfinite(sum([v[i] for i in cls._float_positions])):
            for key, first, end in cls._float_fields:
                if not all(map(math.isfinite, v[first:end])):
                    raise MessageError(f"{name}: field '{key}' is not finite")
        values: dict[str, Any] = {"seq": seq, "stamp_ns": stamp_ns}
        for key, first, count, _ in cls._fields:
            if count is None:
                values[key] = v[first]
        for first, end, fmt, members in cls._array_runs:
            run = np.array(v[first:end], dtype=fmt)
            for key, start, stop in members:
                values[key] = run[start:stop]
        for key, enum in cls.ENUMS.items():
            if values[key] not in enum._value2member_map_:
                raise MessageError(f"{name}: field '{key}' = {values[key]} is not a valid {enum.__name__}")
        msg = cls(**values)
        msg.check()
        return msg

    def check(self) -> None:
        """Physical plausibility beyond the layout; raises MessageError (decode calls it)."""


@dataclass
class RobotState(Message):
    """Motor side -> node: what the robot's low-level state reports (key `go1/<id>/state`)."""

    TYPE: ClassVar[MessageType] = MessageType.ROBOT_STATE
    FIELDS: ClassVar[list[tuple]] = [
        ("q_rad", *_VEC),
        ("dq_rad_s", *_VEC),
        ("tau_est_nm", *_VEC),
        ("imu_quat_wxyz", "<f8", (4,)),
        ("gyro_rad_s", "<f8", (3,)),
        ("accel_m_s2", "<f8", (3,)),
        ("foot_force_n", "<f8", (4,)),
        ("foot_contact", "u1", (4,)),
        ("flags", "u1"),
        ("motor_mode", "u1"),
        ("applied_command_seq", "<u4"),
    ]
    ENUMS: ClassVar[dict[str, type]] = {"motor_mode": CommandMode}

    seq: int = 0
    stamp_ns: int = 0
    q_rad: np.ndarray = _zeros(NJ)
    dq_rad_s: np.ndarray = _zeros(NJ)
    tau_est_nm: np.ndarray = _zeros(NJ)
    imu_quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    gyro_rad_s: np.ndarray = _zeros(3)
    accel_m_s2: np.ndarray = _zeros(3)
    foot_force_n: np.ndarray = _zeros(4)
    foot_contact: np.ndarray = _zeros(4, "u1")
    flags: int = 0
    motor_mode: int = CommandMode.DAMPING
    applied_command_seq: int = 0

    def check(self) -> None:
        norm = float(np.linalg.norm(self.imu_quat_wxyz))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise MessageError(f"RobotState: imu_quat_wxyz has norm {norm:.4g}, not a unit quaternion")
        outside = np.maximum(_JOINT_LOWER - self.q_rad, self.q_rad - _JOINT_UPPER)
        if outside.max() > JOINT_RANGE_MARGIN_RAD:
            j = int(outside.argmax())
            raise MessageError(
                f"RobotState: q of {robot.JOINT_NAMES[j]} = {self.q_rad[j]:.4g} rad is "
                f"{outside[j]:.3g} rad outside the joint range (more than {JOINT_RANGE_MARGIN_RAD:g})"
            )
        speed = np.abs(self.dq_rad_s)
        if speed.max() > MAX_JOINT_SPEED_RAD_S:
            j = int(speed.argmax())
            raise MessageError(
                f"RobotState: |dq| of {robot.JOINT_NAMES[j]} = {speed[j]:.4g} rad/s is above {MAX_JOINT_SPEED_RAD_S:g}"
            )
        if self.foot_contact.max() > 1:
            raise MessageError(f"RobotState: foot_contact {self.foot_contact.tolist()} must be 0 or 1 per foot")


@dataclass
class JointCommand(Message):
    """Node -> motor side: per-joint PD targets (key `go1/<id>/cmd`)."""

    TYPE: ClassVar[MessageType] = MessageType.JOINT_COMMAND
    FIELDS: ClassVar[list[tuple]] = [
        ("mode", "u1"),
        ("flags", "u1"),
        ("state_seq", "<u4"),
        ("state_stamp_ns", "<u8"),
        ("q_des_rad", *_VEC),
        ("dq_des_rad_s", *_VEC),
        ("kp_nm_rad", *_VEC),
        ("kd_nms_rad", *_VEC),
        ("tau_ff_nm", *_VEC),
    ]
    ENUMS: ClassVar[dict[str, type]] = {"mode": CommandMode}

    seq: int = 0
    stamp_ns: int = 0
    mode: int = CommandMode.DAMPING
    flags: int = 0
    state_seq: int = 0
    """seq of the RobotState this command was computed from."""
    state_stamp_ns: int = 0
    q_des_rad: np.ndarray = _zeros(NJ)
    dq_des_rad_s: np.ndarray = _zeros(NJ)
    kp_nm_rad: np.ndarray = _zeros(NJ)
    kd_nms_rad: np.ndarray = _zeros(NJ)
    tau_ff_nm: np.ndarray = _zeros(NJ)


@dataclass
class HighLevelCommand(Message):
    """Operator -> node: velocity command, posture target, e-stop (key `go1/<id>/highcmd`)."""

    TYPE: ClassVar[MessageType] = MessageType.HIGH_LEVEL_COMMAND
    FIELDS: ClassVar[list[tuple]] = [
        ("velocity_command", "<f8", (3,)),
        ("target_height_m", "<f8"),
        ("target_pitch_deg", "<f8"),
        ("flags", "u1"),
    ]

    seq: int = 0
    stamp_ns: int = 0
    velocity_command: np.ndarray = _zeros(3)
    """vx (m/s), vy (m/s), yaw rate (rad/s), body frame."""
    target_height_m: float = 0.0
    target_pitch_deg: float = 0.0
    flags: int = 0


@dataclass
class SimTruth(Message):
    """Sim bridge -> anyone: ground truth of the same physics step as the RobotState with the same
    seq (key `go1/<id>/truth`; sim only). Heights are along the ground normal, pitch and roll are
    relative to the ground plane (nose up / left side up positive)."""

    TYPE: ClassVar[MessageType] = MessageType.SIM_TRUTH
    FIELDS: ClassVar[list[tuple]] = [
        ("sim_time_ns", "<u8"),
        ("base_pos_m", "<f8", (3,)),
        ("base_quat_wxyz", "<f8", (4,)),
        ("base_lin_vel_m_s", "<f8", (3,)),
        ("base_height_m", "<f8"),
        ("corner_heights_m", "<f8", (4,)),
        ("pitch_rad", "<f8"),
        ("roll_rad", "<f8"),
        ("ground_normal", "<f8", (3,)),
        ("contact_flags", "u1"),
    ]

    seq: int = 0
    stamp_ns: int = 0
    sim_time_ns: int = 0
    base_pos_m: np.ndarray = _zeros(3)
    base_quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    base_lin_vel_m_s: np.ndarray = _zeros(3)
    base_height_m: float = 0.0
    corner_heights_m: np.ndarray = _zeros(4)
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    ground_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    contact_flags: int = 0
    """TruthContact bits: non-foot (trunk, hip, thigh, calf) and trunk contact with the ground."""


@dataclass
class Telemetry(Message):
    """Node -> anyone, one per control tick (key `go1/<id>/telemetry`): timing, the observation
    fed to the policy and its raw output, and the estimator's posture."""

    TYPE: ClassVar[MessageType] = MessageType.TELEMETRY
    FIELDS: ClassVar[list[tuple]] = [
        ("tick", "<u4"),
        ("mode", "u1"),
        ("contact_count", "u1"),
        ("events", "<u4"),
        ("deadline_ns", "<u8"),
        ("wake_ns", "<u8"),
        ("publish_ns", "<u8"),
        ("state_seq", "<u4"),
        ("state_stamp_ns", "<u8"),
        ("inference_ns", "<u8"),
        ("skipped_deadlines", "<u4"),
        ("rejected_messages", "<u4"),
        ("obs", "<f4", (_OBS_DIM,)),
        ("action", "<f4", (NJ,)),
        ("est_base_height_m", "<f8"),
        ("est_corner_heights_m", "<f8", (4,)),
        ("est_pitch_rad", "<f8"),
        ("est_roll_rad", "<f8"),
        ("target_height_m", "<f8"),
        ("target_pitch_deg", "<f8"),
    ]
    ENUMS: ClassVar[dict[str, type]] = {"mode": NodeMode}

    seq: int = 0
    stamp_ns: int = 0
    tick: int = 0
    mode: int = NodeMode.PASSIVE
    contact_count: int = 0
    events: int = 0
    deadline_ns: int = 0
    wake_ns: int = 0
    publish_ns: int = 0
    """When this tick's JointCommand was handed to Zenoh."""
    state_seq: int = 0
    state_stamp_ns: int = 0
    inference_ns: int = 0
    """Policy inference time (0 outside POLICY mode)."""
    skipped_deadlines: int = 0
    """Cumulative deadlines the loop skipped because it was more than a period late."""
    rejected_messages: int = 0
    """Cumulative payloads the node's receivers rejected."""
    obs: np.ndarray = _zeros(_OBS_DIM, "<f4")
    action: np.ndarray = _zeros(NJ, "<f4")
    est_base_height_m: float = 0.0
    est_corner_heights_m: np.ndarray = _zeros(4)
    est_pitch_rad: float = 0.0
    est_roll_rad: float = 0.0
    target_height_m: float = 0.0
    """Posture target in effect (the sidecar's, or the latest HighLevelCommand's)."""
    target_pitch_deg: float = 0.0


MESSAGE_TYPES: dict[MessageType, type[Message]] = {
    cls.TYPE: cls for cls in (RobotState, JointCommand, HighLevelCommand, SimTruth, Telemetry)
}


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decode a payload of any known type (dispatch on the header's msg_type)."""
    if len(payload) < HEADER_DTYPE.itemsize:
        raise MessageError(f"payload is {len(payload)} bytes, shorter than the {HEADER_DTYPE.itemsize}-byte header")
    msg_type = int(np.frombuffer(payload, dtype=HEADER_DTYPE, count=1)[0]["msg_type"])
    if msg_type not in MESSAGE_TYPES:
        raise MessageError(f"unknown message type {msg_type}: known are {[int(t) for t in MESSAGE_TYPES]}")
    return MESSAGE_TYPES[MessageType(msg_type)].decode(payload)


def describe_layout(cls: type[Message]) -> dict[str, Any]:
    """The byte layout of a message type (for the MCAP schema of its raw channel)."""
    return {
        "name": cls.__name__,
        "protocol_version": PROTOCOL_VERSION,
        "msg_type": int(cls.TYPE),
        "size_bytes": cls.size,
        "byte_order": "little",
        "fields": [
            {
                "name": name,
                "dtype": cls.dtype.fields[name][0].base.str,
                "shape": list(cls.dtype.fields[name][0].shape),
                "offset": cls.dtype.fields[name][1],
            }
            for name in cls.dtype.names
        ],
    }
