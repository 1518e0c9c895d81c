"""Encode and decode the Go1's LowCmd / LowState packets in either wire format.

`struct` is `comm.h`'s packed structs (`layout`: 734 / 937 bytes, float32 everywhere), for a relay
built on the SDK; `go1` is the frame a stock Go1 exchanges (`wire_layout`: 614 / 807 bytes, tau, Kp,
Kd and tauEst in 16-bit fixed point), reverse engineered and not verified on a robot here.
`wire_format(name, crc)` gives a `WireFormat` that encodes with one CRC variant (plain or
encrypted, `crc`) and accepts the variants it is told to.

Only the 12 used motor slots are exposed, in `robots.go1.constants.JOINT_NAMES` order (through
`layout.MOTOR_SLOT`); the other 8 slots are written as zeros and ignored on decode. Decoding checks
the size, the CRC, the level flag and that the used floats are finite, and raises `PacketError`
(one line; `bad_crc` tells a checksum failure from a malformed packet). Encoding a fixed-point field
truncates towards zero (the magnitude never grows) and saturates at the integer's range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from operator import itemgetter

import numpy as np

from deploy.dtype_struct import struct_of
from deploy.go1_udp import layout, wire_layout
from deploy.go1_udp.crc import CRC_VARIANTS, encrypt_crc, packet_crc
from deploy.go1_udp.layout import HEAD, LOWLEVEL, MOTOR_MODE_SERVO, MOTOR_SLOT
from robots.go1 import constants as robot

NJ = robot.NUM_JOINTS
WIRE_FORMATS = ("struct", "go1")
DEFAULT_WIRE_FORMAT = "go1"


class PacketError(ValueError):
    """A datagram that is not a valid packet of the expected kind; one line."""

    def __init__(self, message: str, bad_crc: bool = False) -> None:
        super().__init__(message)
        self.bad_crc = bad_crc


@dataclass
class LowCmd:
    """The motor commands of one LowCmd; arrays (12,) in JOINT_NAMES order.

    Per motor in servo mode: tau = tau_nm + kp (q_rad - q) + kd (dq_rad_s - dq), where
    q_rad = PosStopF drops the kp term and dq_rad_s = VelStopF the kd term."""

    mode: np.ndarray = field(default_factory=lambda: np.full(NJ, MOTOR_MODE_SERVO, dtype=np.uint8))
    q_rad: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    dq_rad_s: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    tau_nm: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    kp_nm_rad: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    kd_nms_rad: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    reserve: int = 0
    """The packet's top-level `reserve` word (a dry run's robot bridge echoes the answered
    LowState's `tick` in it; 0 otherwise)."""


@dataclass
class LowState:
    """What one LowState reports; arrays (12,) in JOINT_NAMES order."""

    motor_mode: np.ndarray = field(default_factory=partial(np.zeros, NJ, dtype="u1"))
    q_rad: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    dq_rad_s: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    ddq_rad_s2: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    """rad/s^2 in the `struct` format; the raw integer in the `go1` format (its scale is unknown)."""
    tau_est_nm: np.ndarray = field(default_factory=partial(np.zeros, NJ))
    motor_temperature_c: np.ndarray = field(default_factory=partial(np.zeros, NJ, dtype="i1"))
    imu_quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    gyro_rad_s: np.ndarray = field(default_factory=partial(np.zeros, 3))
    accel_m_s2: np.ndarray = field(default_factory=partial(np.zeros, 3))
    rpy_rad: np.ndarray = field(default_factory=partial(np.zeros, 3))
    foot_force: np.ndarray = field(default_factory=partial(np.zeros, 4, dtype="<i2"))
    """Raw foot sensor values (FR, FL, RR, RL); their unit is the robot's (see docs/real_robot.md)."""
    foot_force_est: np.ndarray = field(default_factory=partial(np.zeros, 4, dtype="<i2"))
    tick_us: int = 0
    """The motion controller's clock (us, wraps at 2^32)."""
    battery_soc_pct: int = 0
    wireless_remote: bytes = bytes(40)


_INT_RANGE = {"<i2": (-(2**15), 2**15 - 1), "<u2": (0, 2**16 - 1)}


class _Codec:
    """One packet layout as a precompiled `struct` format of all its scalars (derived from the numpy
    dtype, so the layout has one definition), and where each field's values sit in the unpacked
    tuple: a packet is one unpack_from / pack_into away, without per-field numpy work.

    `numbers` are the per-motor fields a decode returns as one float64 array, (len(numbers), 12)
    in JOINT_NAMES order, scaled by 1 / `fixed[name]` where the field is an integer; `extra_floats`
    are more float32 fields (the IMU) appended to that array."""

    def __init__(
        self,
        name: str,
        dtype: np.dtype,
        motors: str,
        numbers: tuple[str, ...],
        fixed: dict[str, float],
        template: dict[str, object],
        extra_floats: tuple[str, ...] = (),
    ) -> None:
        self.name = name
        self.dtype = dtype
        self.size = dtype.itemsize
        self.struct, self.index, n_values = struct_of(dtype)
        self._motors = motors
        self.template = [0] * n_values
        for key, value in template.items():
            if isinstance(value, tuple):
                self.template[self.span(key)] = value
            else:
                self.template[self.index[key][0]] = value
        self.fixed = fixed
        motor_dtype = dtype.fields[motors][0].base
        self._int_range = {n: _INT_RANGE[motor_dtype.fields[n][0].str] for n in fixed}
        positions = [i for n in numbers for i in self.motor(n)]
        self.number_names = [n for n in numbers for _ in range(NJ)]
        for key in extra_floats:
            positions += list(range(self.span(key).start, self.span(key).stop))
            self.number_names += [key] * self.index[key][1]
        self.get_numbers = itemgetter(*positions)
        scale = np.ones(len(positions))
        for k, n in enumerate(numbers):
            scale[k * NJ : (k + 1) * NJ] = 1.0 / fixed.get(n, 1.0)
        self.inverse_scale = scale if fixed else None

    def motor(self, name: str) -> list[int]:
        """Tuple positions of a per-motor field for the 12 joints, in JOINT_NAMES order."""
        return [self.index[f"{self._motors}[{slot}].{name}"][0] for slot in MOTOR_SLOT]

    def slots(self, name: str) -> slice:
        """Tuple positions of a per-motor field in slots 0 to 11 (fill with `_BY_SLOT_LIST` order)."""
        first, second = (self.index[f"{self._motors}[{slot}].{name}"][0] for slot in (0, 1))
        return slice(first, first + NJ * (second - first), second - first)

    def span(self, name: str) -> slice:
        start, count = self.index[name]
        return slice(start, start + count)

    def motor_values(self, name: str, values: np.ndarray) -> list:
        """(12,) values of a per-motor field in JOINT_NAMES order as the slot-ordered list to pack."""
        # Plain Python on 12 numbers: a third of the time of numpy's truncate / clip / cast calls.
        listed = np.asarray(values).tolist()
        ordered = [listed[j] for j in _BY_SLOT_LIST]
        scale = self.fixed.get(name)
        if scale is None:
            return ordered
        lo, hi = self._int_range[name]
        out = []
        try:
            for value in ordered:
                n = int(value * scale)  # towards zero
                out.append(lo if n < lo else hi if n > hi else n)
        except (ValueError, OverflowError):
            raise PacketError(f"{self.name}: field '{name}' is not finite") from None
        return out

    def scaled_numbers(self, values: tuple) -> np.ndarray:
        numbers = np.array(self.get_numbers(values), dtype=np.float64)
        if self.inverse_scale is not None:
            numbers *= self.inverse_scale
        return numbers


assert sorted(MOTOR_SLOT) == list(range(NJ)), "the 12 joints fill slots 0 to 11"
_BY_SLOT_LIST = np.argsort(MOTOR_SLOT).tolist()
"""Joint index of each slot 0-11: a list in JOINT_NAMES order, indexed by it, is in slot order."""
_CMD_NUMBERS = ("q", "dq", "tau", "Kp", "Kd")
_STATE_NUMBERS = ("q", "dq", "ddq", "tauEst")
_IMU = ("quaternion", "gyroscope", "accelerometer", "rpy")
_HEADER_TEMPLATE = {"head": HEAD, "levelFlag": LOWLEVEL}


def _codecs(name: str) -> tuple[_Codec, _Codec, str]:
    """(LowCmd codec, LowState codec, source line) of a wire format."""
    imu = tuple(f"imu.{n}" for n in _IMU)
    if name == "struct":
        return (
            _Codec("LowCmd", layout.LOW_CMD, "motorCmd", _CMD_NUMBERS, {}, _HEADER_TEMPLATE),
            _Codec("LowState", layout.LOW_STATE, "motorState", _STATE_NUMBERS, {}, _HEADER_TEMPLATE, imu),
            "unitree_legged_sdk v3.8 comm.h (Go1), #pragma pack(1)",
        )
    cmd_template = _HEADER_TEMPLATE | {"bandWidth": wire_layout.BAND_WIDTH}
    return (
        _Codec("LowCmd", wire_layout.LOW_CMD, "motorCmd", _CMD_NUMBERS, wire_layout.CMD_FIXED_POINT, cmd_template),
        _Codec(
            "LowState",
            wire_layout.LOW_STATE,
            "motorState",
            _STATE_NUMBERS,
            wire_layout.STATE_FIXED_POINT,
            _HEADER_TEMPLATE,
            imu,
        ),
        "the Go1's 614 / 807-byte frames, reverse engineered (deploy/go1_udp/wire_layout.py): unverified",
    )


_CODECS = {name: _codecs(name) for name in WIRE_FORMATS}
LENGTHS: dict[int, tuple[str, str]] = {
    codec.size: (name, codec.name) for name, (cmd, state, _) in _CODECS.items() for codec in (cmd, state)
}
"""Datagram length -> (wire format, packet kind)."""


class WireFormat:
    """Encoders and validating decoders of one wire format. Encoders write the `crc` variant;
    decoders accept the variants in `accept_crc`."""

    def __init__(self, name: str, crc: str = "plain", accept_crc: tuple[str, ...] = CRC_VARIANTS) -> None:
        if name not in WIRE_FORMATS:
            raise ValueError(f"unknown wire format '{name}': accepted are {', '.join(WIRE_FORMATS)}")
        if crc not in CRC_VARIANTS or not set(accept_crc) <= set(CRC_VARIANTS) or not accept_crc:
            raise ValueError(f"CRC variants are {', '.join(CRC_VARIANTS)}")
        self.name, self.crc, self.accept_crc = name, crc, tuple(accept_crc)
        self._cmd, self._state, self.source = _CODECS[name]
        self.low_cmd_size, self.low_state_size = self._cmd.size, self._state.size
        c, s = self._cmd, self._state
        self._cmd_slots = [(n, c.slots(n)) for n in ("mode", "q", "dq", "tau", "Kp", "Kd")]
        self._state_slots = [(n, s.slots(n)) for n in ("mode", "q", "dq", "ddq", "tauEst", "temperature")]
        self._get_cmd_mode = itemgetter(*c.motor("mode"))
        self._get_state_mode = itemgetter(*s.motor("mode"))
        self._get_state_temperature = itemgetter(*s.motor("temperature"))
        self._cmd_reserve = c.index["reserve"][0]
        self._tick, self._soc = s.index["tick"][0], s.index["bms.SOC"][0]
        self._tick_offset = s.dtype.fields["tick"][1]
        self._foot_force, self._foot_force_est = s.span("footForce"), s.span("footForceEst")
        self._wireless = s.span("wirelessRemote")
        self._imu = [(n, s.span(f"imu.{n}")) for n in _IMU]

    def describe(self, kind: str) -> dict:
        """The layout of `kind` ("LowCmd" or "LowState") as JSON, for a log's schema."""
        codec = self._cmd if kind == "LowCmd" else self._state
        crc = f"crc32_core over the first size // 4 - 1 little-endian words, in the last 4 bytes; sent {self.crc}" + (
            f"; fixed point: field x {codec.fixed}" if codec.fixed else ""
        )
        return layout.describe(codec.dtype, kind, self.source, crc)

    def _seal(self, codec: _Codec, values: list) -> bytes:
        buffer = bytearray(codec.size)
        codec.struct.pack_into(buffer, 0, *values)
        return self._write_crc(buffer)

    def _write_crc(self, buffer: bytearray) -> bytes:
        crc = packet_crc(buffer)
        buffer[-4:] = (encrypt_crc(crc) if self.crc == "encrypted" else crc).to_bytes(4, "little")
        return bytes(buffer)

    def with_tick(self, low_state: bytes, tick_us: int) -> bytes:
        """An encoded LowState with its `tick` replaced (and its CRC redone): a sender can encode
        first and read its clock last."""
        buffer = bytearray(low_state)
        buffer[self._tick_offset : self._tick_offset + 4] = (tick_us & 0xFFFFFFFF).to_bytes(4, "little")
        return self._write_crc(buffer)

    def encode_low_cmd(self, cmd: LowCmd) -> bytes:
        c = self._cmd
        values = list(c.template)
        arrays = (cmd.mode, cmd.q_rad, cmd.dq_rad_s, cmd.tau_nm, cmd.kp_nm_rad, cmd.kd_nms_rad)
        for (name, sl), array in zip(self._cmd_slots, arrays):
            values[sl] = c.motor_values(name, array)
        values[self._cmd_reserve] = cmd.reserve
        return self._seal(c, values)

    def encode_low_state(self, state: LowState) -> bytes:
        s = self._state
        values = list(s.template)
        arrays = (
            state.motor_mode,
            state.q_rad,
            state.dq_rad_s,
            state.ddq_rad_s2,
            state.tau_est_nm,
            state.motor_temperature_c,
        )
        for (name, sl), array in zip(self._state_slots, arrays):
            values[sl] = s.motor_values(name, array)
        for (_, sl), array in zip(self._imu, (state.imu_quat_wxyz, state.gyro_rad_s, state.accel_m_s2, state.rpy_rad)):
            values[sl] = np.asarray(array, dtype=np.float64).tolist()
        values[self._foot_force] = np.asarray(state.foot_force).tolist()
        values[self._foot_force_est] = np.asarray(state.foot_force_est).tolist()
        values[self._tick] = state.tick_us & 0xFFFFFFFF
        values[self._soc] = state.battery_soc_pct
        values[self._wireless] = list(state.wireless_remote)
        return self._seal(s, values)

    def _check(self, payload: bytes | bytearray | memoryview, codec: _Codec) -> tuple:
        if len(payload) != codec.size:
            hint = ""
            if len(payload) in LENGTHS and LENGTHS[len(payload)][0] != self.name:
                other, kind = LENGTHS[len(payload)]
                hint = f" ({len(payload)} bytes is a {kind} of the '{other}' wire format: --wire-format {other}?)"
            raise PacketError(f"{codec.name}: datagram is {len(payload)} bytes, expected {codec.size}{hint}")
        carried = int.from_bytes(payload[-4:], "little")
        computed = packet_crc(payload)
        if not (
            ("plain" in self.accept_crc and carried == computed)
            or ("encrypted" in self.accept_crc and carried == encrypt_crc(computed))
        ):
            raise PacketError(
                f"{codec.name}: CRC 0x{carried:08x} matches neither variant accepted "
                f"({', '.join(self.accept_crc)}) of the packet's 0x{computed:08x}",
                bad_crc=True,
            )
        if payload[2] != LOWLEVEL:
            raise PacketError(f"{codec.name}: level flag 0x{payload[2]:02x}, expected 0x{LOWLEVEL:02x} (low level)")
        return codec.struct.unpack_from(payload)

    @staticmethod
    def _finite(codec: _Codec, numbers: np.ndarray) -> None:
        finite = np.isfinite(numbers)
        if not finite.all():
            raise PacketError(f"{codec.name}: field '{codec.number_names[int(np.argmin(finite))]}' is not finite")

    def decode_low_cmd(self, payload: bytes | bytearray | memoryview) -> LowCmd:
        c = self._cmd
        v = self._check(payload, c)
        f = c.scaled_numbers(v)
        self._finite(c, f)
        return LowCmd(
            mode=np.array(self._get_cmd_mode(v), dtype=np.uint8),
            q_rad=f[0:12],
            dq_rad_s=f[12:24],
            tau_nm=f[24:36],
            kp_nm_rad=f[36:48],
            kd_nms_rad=f[48:60],
            reserve=v[self._cmd_reserve],
        )

    def decode_low_state(self, payload: bytes | bytearray | memoryview) -> LowState:
        s = self._state
        v = self._check(payload, s)
        f = s.scaled_numbers(v)
        self._finite(s, f)
        return LowState(
            motor_mode=np.array(self._get_state_mode(v), dtype=np.uint8),
            q_rad=f[0:12],
            dq_rad_s=f[12:24],
            ddq_rad_s2=f[24:36],
            tau_est_nm=f[36:48],
            motor_temperature_c=np.array(self._get_state_temperature(v), dtype=np.int8),
            imu_quat_wxyz=f[48:52],
            gyro_rad_s=f[52:55],
            accel_m_s2=f[55:58],
            rpy_rad=f[58:61],
            foot_force=np.array(v[self._foot_force], dtype="<i2"),
            foot_force_est=np.array(v[self._foot_force_est], dtype="<i2"),
            tick_us=v[self._tick],
            battery_soc_pct=v[self._soc],
            wireless_remote=bytes(v[self._wireless]),
        )


def default_crc(wire_format: str) -> str:
    """The CRC variant a sender writes unless told: encrypted for the Go1's frames (what the
    reverse-engineered clients send), plain for the `struct` format (a relay of our own)."""
    return "encrypted" if wire_format == "go1" else "plain"


@dataclass
class PacketCounters:
    """Datagrams a receiver rejected, by kind."""

    accepted: int = 0
    bad_crc: int = 0
    malformed: int = 0
    last_rejection: str = ""

    def reject(self, err: PacketError) -> None:
        if err.bad_crc:
            self.bad_crc += 1
        else:
            self.malformed += 1
        self.last_rejection = str(err)
