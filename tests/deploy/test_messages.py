"""Binary messages: every type round-trips, malformed payloads are rejected and counted."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from deploy.messages import (
    HEADER_DTYPE,
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    CommandMode,
    JointCommand,
    MessageError,
    RobotState,
    Telemetry,
    decode_any,
    describe_layout,
)
from deploy.transport import Receiver, open_session
from go1_stl.contract.observation import ACTION_DIM, POLICY_OBS_DIM
from robots.go1 import constants as robot


def random_message(cls, rng: np.random.Generator):
    """A message of `cls` with every field set to a random (valid) value."""
    values = {"seq": int(rng.integers(1, 2**32)), "stamp_ns": int(rng.integers(1, 2**63))}
    for name, *spec in cls.FIELDS:
        dtype = np.dtype(spec[0])
        shape = spec[1] if len(spec) > 1 else ()
        if name in cls.ENUMS:
            values[name] = int(rng.choice([int(v) for v in cls.ENUMS[name]]))
        elif dtype.kind == "f":
            value = rng.standard_normal(shape).astype(dtype)
            values[name] = value if shape else float(value)
        else:
            value = rng.integers(0, min(np.iinfo(dtype).max, 2**31), size=shape or None).astype(dtype)
            values[name] = value if shape else int(value)
    if cls is RobotState:  # a state a Go1 can be in (decode rejects the others)
        values["q_rad"] = rng.uniform(robot.JOINT_LOWER_RAD, robot.JOINT_UPPER_RAD)
        values["imu_quat_wxyz"] /= np.linalg.norm(values["imu_quat_wxyz"])
        values["foot_contact"] = rng.integers(0, 2, size=4).astype(np.uint8)
    return cls(**values)


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=lambda c: c.__name__)
def test_round_trip(cls):
    rng = np.random.default_rng(7)
    msg = random_message(cls, rng)
    payload = msg.encode()
    assert len(payload) == cls.size == describe_layout(cls)["size_bytes"]
    back = cls.decode(payload)
    for f in dataclasses.fields(msg):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(msg, f.name), err_msg=f.name)
    assert type(decode_any(payload)) is cls


def numpy_record_bytes(msg) -> bytes:
    """The reference encoding: the message's numpy dtype, filled field by field."""
    record = np.zeros((), dtype=msg.dtype)
    record["version"], record["msg_type"] = PROTOCOL_VERSION, int(msg.TYPE)
    record["seq"], record["stamp_ns"] = msg.seq, msg.stamp_ns
    for name, *_ in msg.FIELDS:
        record[name] = getattr(msg, name)
    return record.tobytes()


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=lambda c: c.__name__)
def test_encoding_matches_the_numpy_layout(cls):
    rng = np.random.default_rng(11)
    for _ in range(20):
        msg = random_message(cls, rng)
        assert msg.encode() == numpy_record_bytes(msg)


def test_numpy_scalars_encode_like_python_ones():
    msg = random_message(Telemetry, np.random.default_rng(2))
    msg.tick, msg.mode, msg.est_base_height_m = np.uint32(7), np.bool_(True), np.float32(0.25)
    assert msg.encode() == numpy_record_bytes(msg)


def test_huge_finite_values_are_accepted():
    # Their sum overflows to inf: the decoder must then look at each value, not reject the message.
    msg = random_message(JointCommand, np.random.default_rng(3))
    msg.q_des_rad[:2] = 1.7e308
    back = JointCommand.decode(msg.encode())
    np.testing.assert_array_equal(back.q_des_rad, msg.q_des_rad)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_float32_fields_saturate_like_numpy():
    msg = random_message(Telemetry, np.random.default_rng(5))
    msg.obs = msg.obs.astype(np.float64)
    msg.obs[0] = 1e39
    payload = msg.encode()
    assert payload == numpy_record_bytes(msg)
    with pytest.raises(MessageError, match="field 'obs' is not finite"):
        Telemetry.decode(payload)


def test_layout_matches_the_policy_contract():
    assert Telemetry.dtype["obs"].shape == (POLICY_OBS_DIM,)
    assert Telemetry.dtype["action"].shape == (ACTION_DIM,)
    layout = describe_layout(RobotState)
    offsets = [f["offset"] for f in layout["fields"]]
    assert offsets == sorted(offsets) and layout["fields"][0]["name"] == "version"


class TestRejects:
    def payload(self) -> bytearray:
        return bytearray(random_message(JointCommand, np.random.default_rng(1)).encode())

    def test_short_and_long(self):
        p = self.payload()
        with pytest.raises(MessageError, match="bytes, expected"):
            JointCommand.decode(bytes(p[:-1]))
        with pytest.raises(MessageError, match="bytes, expected"):
            JointCommand.decode(bytes(p) + b"\0")
        with pytest.raises(MessageError, match="shorter than"):
            decode_any(b"\1\0")

    def test_wrong_version_and_type(self):
        p = self.payload()
        p[0:2] = (PROTOCOL_VERSION + 1).to_bytes(2, "little")
        with pytest.raises(MessageError, match=f"protocol version {PROTOCOL_VERSION + 1}"):
            JointCommand.decode(bytes(p))
        with pytest.raises(MessageError, match="message type 2, expected 1"):
            RobotState.decode(bytes(self.payload()[: RobotState.size]))
        p = self.payload()
        p[2:4] = (99).to_bytes(2, "little")
        with pytest.raises(MessageError, match="unknown message type 99"):
            decode_any(bytes(p))

    @pytest.mark.parametrize("field", ["q_des_rad", "kp_nm_rad", "tau_ff_nm"])
    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_not_finite(self, field, bad):
        p = self.payload()
        offset = JointCommand.dtype.fields[field][1] + 8 * 5
        p[offset : offset + 8] = np.array([bad]).tobytes()
        with pytest.raises(MessageError, match=f"field '{field}' is not finite"):
            JointCommand.decode(bytes(p))

    def test_bad_enum(self):
        p = self.payload()
        p[JointCommand.dtype.fields["mode"][1]] = 9
        with pytest.raises(MessageError, match="'mode' = 9 is not a valid CommandMode"):
            JointCommand.decode(bytes(p))


class TestImpossibleStates:
    """Valid-format RobotStates that no Go1 can be in are rejected by decode (the node never sees them)."""

    def state(self) -> RobotState:
        return random_message(RobotState, np.random.default_rng(3))

    def test_plausible_state_decodes(self):
        RobotState.decode(self.state().encode())

    @pytest.mark.parametrize("quat", [(0.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), (0.9, 0.0, 0.0, 0.0)])
    def test_non_unit_quaternion(self, quat):
        s = self.state()
        s.imu_quat_wxyz = np.array(quat)
        with pytest.raises(MessageError, match="not a unit quaternion"):
            RobotState.decode(s.encode())

    def test_joint_far_outside_its_range(self):
        s = self.state()
        s.q_rad[1] = 10.0
        with pytest.raises(MessageError, match="FR_thigh_joint = 10 rad is 5.5 rad outside the joint range"):
            RobotState.decode(s.encode())
        s.q_rad[1] = robot.JOINT_UPPER_RAD[1] + 0.1  # within the margin: a joint pressed against its stop
        RobotState.decode(s.encode())

    def test_joint_speed(self):
        s = self.state()
        s.dq_rad_s[5] = -250.0
        with pytest.raises(MessageError, match="FL_calf_joint = 250 rad/s is above 100"):
            RobotState.decode(s.encode())

    def test_foot_contact_is_a_flag(self):
        s = self.state()
        s.foot_contact[2] = 7
        with pytest.raises(MessageError, match="foot_contact"):
            RobotState.decode(s.encode())


def test_receiver_counts_rejections_over_zenoh(port):
    """A real publisher sends good and malformed payloads; the receiver keeps the good ones in order
    and counts the others."""
    server = open_session(listen=[port])
    client = open_session(connect=[port])
    try:
        receiver = Receiver(client, "go1/test/cmd", JointCommand, capacity=32)
        publisher = server.declare_publisher("go1/test/cmd")
        deadline = time.monotonic() + 5.0
        while not server.info.peers_zid() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # the subscriber's declaration reaches the publisher's side
        good = [JointCommand(seq=i, mode=CommandMode.PD).encode() for i in range(1, 4)]
        nan = bytearray(good[0])
        offset = JointCommand.dtype.fields["q_des_rad"][1]
        nan[offset : offset + 8] = np.array([np.nan]).tobytes()
        bad = [good[0][:-3], bytes(nan), b"\0" * HEADER_DTYPE.itemsize]
        for payload in (good[0], bad[0], good[1], bad[1], bad[2], good[2]):
            publisher.put(payload)
        accepted, rejected = [], []
        while len(accepted) + len(rejected) < 6 and time.monotonic() < deadline:
            a, r = receiver.poll()
            accepted += a
            rejected += r
            time.sleep(0.01)
        assert [a.msg.seq for a in accepted] == [1, 2, 3]
        assert receiver.rejected_count == 3 and len(rejected) == 3
        assert "not finite" in rejected[1].reason
    finally:
        client.close()
        server.close()
