"""`go1-stl fake-robot`: a C MuJoCo Go1 that speaks the Go1's low-level UDP protocol on
`127.0.0.1:<port>`, so that the robot bridge can be run end to end without a robot.

It speaks one wire format (`go1`, the frames a stock Go1 is reported to exchange, or `struct`,
`comm.h`'s structs) with one CRC variant, the way a firmware would: it accepts only LowCmds of that
format whose CRC is of that variant, and answers with the same.

The physics is the sim bridge's (same scenes, start, stand and randomisation: `SimBridge`), stepped
in real time at 400 Hz. Each step it applies the newest valid LowCmd with the law of the Go1's motor
drivers, per motor:

    servo mode (0x0A): tau = tau_ff + Kp (q_des - q) + Kd (dq_des - dq), clamped to the torque limit,
                       without the Kp term when q_des is PosStopF (|q_des| >= 1e9) and without the
                       Kd term when dq_des is VelStopF (|dq_des| >= 16000);
    any other mode:    no torque.

It then answers with a LowState to the client: the address of the first valid LowCmd, kept until it
has been silent for `client_timeout_s` (datagrams from anyone else are counted and ignored). With
no LowCmd at all the motors give no torque; when LowCmds stop, the last one keeps acting (what the
robot's drivers do when commands stop is not documented: this is the worse case, so the robot
bridge's own timeouts are what protect it). The stand is released by the first LowCmd that asks
any motor for position control.

The LowState's `tick` is this host's CLOCK_MONOTONIC in microseconds at sending. A robot bridge run
with `--echo-tick` writes the tick of the state each command answers into the LowCmd's `reserve`
word, and the first LowCmd carrying a new value gives one sample of the round trip
(state sent -> command back at the motor side).

Ground truth (`--zenoh-connect PORT...`): the fake robot subscribes to the bridge's RobotStates and
publishes, for each, the SimTruth of the physics step it came from (found by the state's float32
content) with the RobotState's seq, on `go1/<id>/truth`, as the sim bridge does.
"""

from __future__ import annotations

import collections
import gc
import json
import math
import select
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from deploy.go1_udp.crc import CRC_VARIANTS
from deploy.go1_udp.layout import MOTOR_MODE_SERVO, POS_STOP_THRESHOLD_RAD, VEL_STOP_THRESHOLD_RAD_S
from deploy.go1_udp.packets import (
    DEFAULT_WIRE_FORMAT,
    WIRE_FORMATS,
    LowCmd,
    LowState,
    PacketCounters,
    PacketError,
    WireFormat,
    default_crc,
)
from deploy.messages import CommandMode, JointCommand, RobotState, SimTruth
from deploy.sim_bridge import PHYSICS_DT_S, BridgeConfig, SimBridge
from deploy.timing import latency_summary_ms, next_deadline, request_realtime, sleep_until
from deploy.transport import DEFAULT_ROBOT_ID, LOOPBACK_HOST, Keys, Receiver, Sender, TransportError, open_session
from go1_stl.contract.errors import UserError
from robots.go1 import constants as robot

READY_LINE = "fake-robot: serving"
DEFAULT_UDP_PORT = 8007
"""The SDK's UDP_SERVER_PORT (the robot's low-level port)."""
_RING = 800


class FakeRobotError(UserError):
    """A fake-robot option out of range; one line for the user."""


@dataclass
class FakeRobotConfig:
    port: int = DEFAULT_UDP_PORT
    """UDP port on 127.0.0.1."""
    wire_format: str = DEFAULT_WIRE_FORMAT
    crc: str | None = None
    """The CRC variant it accepts and sends (None: `default_crc(wire_format)`)."""
    scene: str = "flat"
    slope_deg: float = 30.0
    xml_path: str | None = None
    stand: bool = True
    friction_range: tuple[float, float] | None = None
    added_mass_range_kg: tuple[float, float] | None = None
    latency_range_ms: tuple[float, float] | None = None
    seed: int = 0
    robot_id: str = DEFAULT_ROBOT_ID
    zenoh_connect: tuple[int, ...] = ()
    """Loopback Zenoh ports to connect to for the ground truth (the robot bridge's and the node's)."""
    client_timeout_s: float = 1.0
    duration_s: float | None = None
    spin_margin_s: float = 0.0003
    rt_priority: int | None = None

    def __post_init__(self) -> None:
        if self.wire_format not in WIRE_FORMATS:
            raise FakeRobotError(
                f"unknown wire format '{self.wire_format}': accepted are {', '.join(WIRE_FORMATS)} (--wire-format)"
            )
        if self.crc is not None and self.crc not in CRC_VARIANTS:
            raise FakeRobotError(f"unknown CRC variant '{self.crc}': accepted are {', '.join(CRC_VARIANTS)} (--crc)")

    def wire(self) -> WireFormat:
        crc = self.crc or default_crc(self.wire_format)
        return WireFormat(self.wire_format, crc, accept_crc=(crc,))

    def physics_config(self) -> BridgeConfig:
        return BridgeConfig(
            scene=self.scene,
            slope_deg=self.slope_deg,
            xml_path=self.xml_path,
            stand=self.stand,
            friction_range=self.friction_range,
            added_mass_range_kg=self.added_mass_range_kg,
            latency_range_ms=self.latency_range_ms,
            seed=self.seed,
        )


@dataclass
class FakeRobotStats:
    steps: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    overruns: int = 0
    low_cmds: int = 0
    bad_crc: int = 0
    malformed: int = 0
    foreign_datagrams: int = 0
    """Datagrams from an address other than the client's."""
    low_states: int = 0
    stand_released_at_s: float | None = None
    truths: int = 0
    unmatched_states: int = 0
    round_trip_ms: dict[str, float | None] = field(default_factory=dict)
    """LowState sent -> the first LowCmd answering it received (needs the bridge's --echo-tick)."""
    randomisation: dict = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    def as_dict(self) -> dict:
        return asdict(self) | {"real_time_factor": self.real_time_factor}


def motor_law(cmd: LowCmd) -> JointCommand:
    """The per-motor law of a LowCmd as the sim bridge's PD command (whose actuators apply it
    every physics step and clamp it at the torque limit)."""
    servo = cmd.mode == MOTOR_MODE_SERVO
    position = servo & (np.abs(cmd.q_rad) < POS_STOP_THRESHOLD_RAD)
    velocity = servo & (np.abs(cmd.dq_rad_s) < VEL_STOP_THRESHOLD_RAD_S)
    return JointCommand(
        mode=CommandMode.PD,
        q_des_rad=np.where(position, cmd.q_rad, 0.0),
        dq_des_rad_s=np.where(velocity, cmd.dq_rad_s, 0.0),
        kp_nm_rad=np.where(position, cmd.kp_nm_rad, 0.0),
        kd_nms_rad=np.where(velocity, cmd.kd_nms_rad, 0.0),
        tau_ff_nm=np.where(servo, cmd.tau_nm, 0.0),
    )


def asks_position_control(cmd: LowCmd) -> bool:
    servo = cmd.mode == MOTOR_MODE_SERVO
    return bool(np.any(servo & (np.abs(cmd.q_rad) < POS_STOP_THRESHOLD_RAD) & (cmd.kp_nm_rad > 0)))


def _rpy(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quat_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def state_key(q, dq, quat) -> bytes:
    """What identifies a state after its trip through a LowState: the fields that are float32 in
    both wire formats (tauEst is fixed point in one)."""
    return np.concatenate([q, dq, quat]).astype(np.float32).tobytes()


class FakeRobot:
    """The physics side (no sockets): LowCmd in, LowState out."""

    def __init__(self, config: FakeRobotConfig) -> None:
        self.config = config
        self.wire = config.wire()
        self.physics = SimBridge(config.physics_config())
        self.physics.apply_command(motor_law(LowCmd(mode=np.zeros(robot.NUM_JOINTS, dtype=np.uint8))))

    def apply(self, cmd: LowCmd) -> bool:
        """Apply a LowCmd; True when it released the stand."""
        released = False
        if self.physics.on_stand and asks_position_control(cmd):
            self.physics.release_stand()
            released = True
        self.physics.apply_command(motor_law(cmd))
        return released

    def low_state(self, tick_us: int) -> LowState:
        s = self.physics.robot_state()
        forces = np.clip(np.round(s.foot_force_n), -32768, 32767).astype("<i2")
        return LowState(
            motor_mode=np.full(robot.NUM_JOINTS, MOTOR_MODE_SERVO, dtype=np.uint8),
            q_rad=s.q_rad,
            dq_rad_s=s.dq_rad_s,
            tau_est_nm=s.tau_est_nm,
            imu_quat_wxyz=s.imu_quat_wxyz,
            gyro_rad_s=s.gyro_rad_s,
            accel_m_s2=s.accel_m_s2,
            rpy_rad=_rpy(s.imu_quat_wxyz),
            foot_force=forces,
            foot_force_est=forces,
            tick_us=tick_us,
            battery_soc_pct=100,
        )


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


class _Truths:
    """Publishes the truth of each step the robot bridge forwarded, under its RobotState's seq."""

    def __init__(self, session, keys: Keys) -> None:
        self._states = Receiver(session, keys.state, RobotState, capacity=256)
        self._out = Sender(session, keys.truth, block=False)
        self._by_key: collections.OrderedDict[bytes, SimTruth] = collections.OrderedDict()

    def remember(self, low: LowState, truth: SimTruth) -> None:
        key = state_key(low.q_rad, low.dq_rad_s, low.imu_quat_wxyz)
        self._by_key[key] = truth
        self._by_key.move_to_end(key)
        while len(self._by_key) > _RING:
            self._by_key.popitem(last=False)

    def publish(self, stats: FakeRobotStats) -> None:
        accepted, _ = self._states.poll()
        for received in accepted:
            s = received.msg
            truth = self._by_key.get(state_key(s.q_rad, s.dq_rad_s, s.imu_quat_wxyz))
            if truth is None:
                stats.unmatched_states += 1
                continue
            self._out.send(truth, seq=s.seq)
            stats.truths += 1


def run_fake_robot(config: FakeRobotConfig, log: Callable[[str], None] = print) -> FakeRobotStats:
    """Serve the fake robot in real time until Ctrl-C, SIGTERM or `duration_s`."""
    fake = FakeRobot(config)
    scheduling = request_realtime(config.rt_priority)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((LOOPBACK_HOST, config.port))
    except OSError as err:
        sock.close()
        raise TransportError(
            f"UDP port {config.port} on {LOOPBACK_HOST} is not available: {err.strerror or err} (--port)"
        ) from None
    sock.setblocking(False)
    session = open_session(connect=list(config.zenoh_connect)) if config.zenoh_connect else None
    previous = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    stats = FakeRobotStats(randomisation=fake.physics.randomisation)
    try:
        truths = _Truths(session, Keys(config.robot_id)) if session is not None else None
        log(
            f"{READY_LINE} udp {LOOPBACK_HOST}:{config.port} at {robot.PD_RATE_HZ:g} Hz, wire format "
            f"{fake.wire.name} ({fake.wire.crc} CRC), "
            f"scene {config.xml_path or config.scene}, {'on the stand' if config.stand else 'free'}, {scheduling}"
            + (f", ground truth to Zenoh ports {list(config.zenoh_connect)}" if truths else "")
        )
        gc.collect()
        gc.freeze()
        _serve(fake, sock, truths, stats)
    except KeyboardInterrupt:
        pass
    finally:
        if session is not None:
            session.close()
        sock.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    log(
        f"fake-robot: {stats.steps} steps in {stats.wall_s:.2f} s, real-time factor {stats.real_time_factor:.3f}, "
        f"{stats.overruns} overruns, {stats.low_cmds} LowCmds ({stats.bad_crc} bad CRC, {stats.malformed} malformed, "
        f"{stats.foreign_datagrams} foreign), {stats.low_states} LowStates"
    )
    return stats


def _serve(fake: FakeRobot, sock: socket.socket, truths: _Truths | None, stats: FakeRobotStats) -> None:
    cfg = fake.config
    physics = fake.physics
    wire = fake.wire
    period_ns = round(PHYSICS_DT_S * 1e9)
    spin_ns = int(cfg.spin_margin_s * 1e9)
    client_timeout_ns = int(cfg.client_timeout_s * 1e9)
    counters = PacketCounters()
    pending: collections.deque[tuple[int, LowCmd]] = collections.deque()
    client: tuple[str, int] | None = None
    client_seen_ns = 0
    sent_by_tick: collections.OrderedDict[int, int] = collections.OrderedDict()
    round_trips_ns: list[int] = []
    start_ns = next_ns = time.monotonic_ns()
    stop_ns = start_ns + int(cfg.duration_s * 1e9) if cfg.duration_s is not None else None

    def receive() -> None:
        nonlocal client, client_seen_ns
        while True:
            try:
                payload, addr = sock.recvfrom(4096)
            except BlockingIOError:
                return
            recv_ns = time.monotonic_ns()
            if client is not None and addr != client and recv_ns - client_seen_ns < client_timeout_ns:
                stats.foreign_datagrams += 1
                continue
            try:
                cmd = wire.decode_low_cmd(payload)
            except PacketError as err:
                counters.reject(err)
                continue
            client, client_seen_ns = addr, recv_ns
            stats.low_cmds += 1
            pending.append((recv_ns + physics.command_latency_ns, cmd))
            if cmd.reserve and cmd.reserve in sent_by_tick:
                round_trips_ns.append(recv_ns - sent_by_tick.pop(cmd.reserve))

    try:
        while stop_ns is None or next_ns < stop_ns:
            # Wait for the step in select(), so that a LowCmd is taken (and timed) when it arrives,
            # as motor drivers do; commands still act from the next step on.
            while (remaining_ns := next_ns - spin_ns - time.monotonic_ns()) > 0:
                if select.select([sock], [], [], remaining_ns * 1e-9)[0]:
                    receive()
            now = sleep_until(next_ns, spin_ns)
            receive()
            stats.bad_crc, stats.malformed = counters.bad_crc, counters.malformed
            newest: LowCmd | None = None
            while pending and pending[0][0] <= now:
                newest = pending.popleft()[1]
            if newest is not None and fake.apply(newest):
                stats.stand_released_at_s = round(physics.data.time, 4)
            physics.step()
            if client is not None:
                low = fake.low_state(0)
                encoded = wire.encode_low_state(low)
                # The round trip starts here, at the tick, read as late as the packet allows (after
                # the encoding, which is the robot's work, not the bridge's): a clock read after
                # sendto() can come late, once the bridge has preempted us.
                now_ns = time.monotonic_ns()
                low.tick_us = tick_us = (now_ns // 1000) & 0xFFFFFFFF
                sock.sendto(wire.with_tick(encoded, tick_us), client)
                sent_by_tick[tick_us] = now_ns
                if truths is not None:
                    truths.remember(low, physics.truth())
                while len(sent_by_tick) > _RING:
                    sent_by_tick.popitem(last=False)
                stats.low_states += 1
            if truths is not None:
                truths.publish(stats)
            stats.steps += 1
            next_ns, overrun = next_deadline(next_ns, period_ns)
            stats.overruns += overrun
    finally:
        stats.wall_s = (time.monotonic_ns() - start_ns) * 1e-9
        stats.sim_s = physics.data.time
        stats.round_trip_ms = latency_summary_ms(round_trips_ns)


def write_stats(stats: FakeRobotStats, path: str | Path) -> None:
    Path(path).write_text(json.dumps(stats.as_dict(), indent=2) + "\n")
