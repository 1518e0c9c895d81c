"""`go1-stl robot-bridge`: the motor side for a real Go1.

Towards the deploy node it is the sim bridge's twin: it listens on `tcp/127.0.0.1:<port>`, publishes
a RobotState on `go1/<id>/state` for each LowState and takes JointCommands from `go1/<id>/cmd`.
Towards the robot it speaks the Go1's low-level UDP protocol (deploy.go1_udp), in the frames a stock
Go1 exchanges (`go1`, the default) or as `comm.h`'s structs (`struct`, for a relay built on the SDK),
to the one address the user named (`--robot-addr HOST:PORT`, no default), from a connected socket
that accepts datagrams from that address only. It sends a LowCmd at 400 Hz and, at once, when a new
JointCommand arrives; every packet goes through the bridge's own safety layer
(deploy.robot_bridge_safety). Any sample on `go1/<id>/estop` latches damping until restart.

The loop blocks in select() on the socket and on a pipe that the Zenoh callbacks (commands,
e-stop; 50 Hz at most) write to, so that a LowState is forwarded and a command sent on as soon
as it arrives, without spinning.
"""

from __future__ import annotations

import collections
import gc
import ipaddress
import json
import os
import select
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deploy.go1_udp.crc import CRC_VARIANTS
from deploy.go1_udp.packets import (
    DEFAULT_WIRE_FORMAT,
    WIRE_FORMATS,
    LowState,
    PacketCounters,
    PacketError,
    WireFormat,
    default_crc,
)
from deploy.mcap_log import LOG_INFO, LOG_WARNING
from deploy.messages import CommandMode, JointCommand, MessageError, RobotState, StateFlag
from deploy.robot_bridge_log import RobotBridgeLogger, packet_topics
from deploy.robot_bridge_safety import BridgeMode, BridgeSafety, Clamp, Decision, SafetyConfig, Trip
from deploy.timing import latency_summary_ms, request_realtime
from deploy.transport import DEFAULT_PORT, DEFAULT_ROBOT_ID, Keys, Sender, TransportError, endpoint, open_session
from go1_stl.contract.errors import UserError
from robots.go1 import constants as robot

READY_LINE = "robot-bridge: serving"
_LIMITED_BROADCAST = 2**32 - 1
_MODE_NAMES = {mode: mode.name.lower() for mode in BridgeMode}
_STATE_PERIOD_NS = round(1e9 / robot.PD_RATE_HZ)
_RECV_BYTES = 4096
"""Larger than any packet: a longer datagram is read whole and rejected by its length."""


class RobotBridgeError(UserError):
    """Bad robot-bridge configuration; one line for the user."""


def parse_robot_addr(text: str) -> tuple[str, int]:
    """`HOST:PORT` with HOST an IPv4 address of one host (no name lookup, no broadcast or
    multicast address)."""
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text.isdigit():
        raise RobotBridgeError(
            f"robot address '{text}' is invalid: give HOST:PORT, an IPv4 address and a UDP port (--robot-addr)"
        )
    try:
        addr = ipaddress.IPv4Address(host)
    except ipaddress.AddressValueError:
        raise RobotBridgeError(
            f"robot address '{text}': '{host}' is not an IPv4 address (names are not looked up)"
        ) from None
    if addr.is_multicast or addr.is_unspecified or addr == ipaddress.IPv4Address(_LIMITED_BROADCAST):
        raise RobotBridgeError(
            f"robot address '{text}' is not the address of one host (multicast, broadcast or unspecified)"
        )
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise RobotBridgeError(f"robot port {port} is invalid: accepted values are 1 to 65535 (--robot-addr)")
    return str(addr), port


@dataclass
class RobotBridgeConfig:
    robot_addr: tuple[str, int]
    """(IPv4 host, UDP port) of the robot's low-level controller."""
    local_port: int | None = None
    """Bind the UDP socket to this port (None: an ephemeral one)."""
    wire_format: str = DEFAULT_WIRE_FORMAT
    """`go1`: the frames a stock Go1 exchanges (614 / 807 bytes, reverse engineered); `struct`:
    `comm.h`'s structs (734 / 937 bytes), for a relay built on the SDK."""
    crc: str | None = None
    """CRC variant of the LowCmds sent, plain or encrypted (None: `default_crc(wire_format)`);
    LowStates are accepted with either."""
    port: int = DEFAULT_PORT
    robot_id: str = DEFAULT_ROBOT_ID
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    foot_force_scale_n: float = 1.0
    """RobotState.foot_force_n = LowState.footForce x this."""
    contact_threshold_n: float = 1.0
    """A foot is in contact above this force (after scaling)."""
    echo_tick: bool = False
    """Write the `tick` of the LowState a command answers into the LowCmd's `reserve` word (dry
    runs: the fake robot measures the round trip with it; leave off on a robot)."""
    log_path: Path | None = None
    duration_s: float | None = None
    shutdown_damping_s: float = 0.1
    rt_priority: int | None = None
    flush_interval_s: float = 0.5
    watch_interval_s: float | None = None
    """Print the newest LowState (joints, IMU, feet, tick) this often: the first check on a robot."""

    def __post_init__(self) -> None:
        if self.wire_format not in WIRE_FORMATS:
            raise RobotBridgeError(
                f"unknown wire format '{self.wire_format}': accepted are {', '.join(WIRE_FORMATS)} (--wire-format)"
            )
        if self.crc is not None and self.crc not in CRC_VARIANTS:
            raise RobotBridgeError(f"unknown CRC variant '{self.crc}': accepted are {', '.join(CRC_VARIANTS)} (--crc)")
        if self.watch_interval_s is not None and not self.watch_interval_s > 0:
            raise RobotBridgeError(f"--watch must be > 0 seconds, got {self.watch_interval_s}")

    def wire(self) -> WireFormat:
        return WireFormat(self.wire_format, self.crc or default_crc(self.wire_format))


@dataclass
class RobotBridgeStats:
    wire_format: str = ""
    crc: str = ""
    """The CRC variant of the LowCmds sent."""
    low_states: int = 0
    bad_crc: int = 0
    malformed: int = 0
    last_rejection: str = ""
    unreachable: int = 0
    """Sends or receives the OS refused (ICMP port unreachable: nothing listens there)."""
    low_cmds: int = 0
    commands: int = 0
    rejected_commands: int = 0
    packets_by_mode: dict[str, int] = field(default_factory=lambda: {m.name.lower(): 0 for m in BridgeMode})
    clamped_packets: dict[str, int] = field(default_factory=lambda: {c.name.lower(): 0 for c in Clamp})
    trips: list[str] = field(default_factory=list)
    max_power_w: float = 0.0
    max_state_gap_ms: float | None = None
    overruns: int = 0
    """Periodic sends that left more than a period late."""
    wall_s: float = 0.0
    command_to_packet_ms: dict[str, float] = field(default_factory=dict)
    """JointCommand publish (the node's stamp) -> the first LowCmd carrying it (one host's clock)."""
    bridge_hop_ms: dict[str, float] = field(default_factory=dict)
    """With `echo_tick` (the fake robot's tick is this host's clock): per forwarded command, the
    time its state spent from the robot's send to the RobotState's publication plus the time the
    command spent from its arrival to its LowCmd's send: what the bridge adds to a round trip,
    less the loopback UDP transit of the LowCmd."""
    bridge_hop_parts_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    """The two parts of `bridge_hop_ms` on their own: "state" and "command"."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def robot_state(
    low: LowState, mode: BridgeMode, motor_mode: CommandMode, applied_seq: int, config: RobotBridgeConfig
) -> RobotState:
    """The RobotState of a LowState, with the bridge's own status."""
    forces = low.foot_force.astype(np.float64) * config.foot_force_scale_n
    return RobotState(
        q_rad=low.q_rad,
        dq_rad_s=low.dq_rad_s,
        tau_est_nm=low.tau_est_nm,
        imu_quat_wxyz=low.imu_quat_wxyz,
        gyro_rad_s=low.gyro_rad_s,
        accel_m_s2=low.accel_m_s2,
        foot_force_n=forces,
        foot_contact=(forces > config.contact_threshold_n).astype(np.uint8),
        flags=int(StateFlag.COMMAND_STALE) if mode != BridgeMode.FOLLOW else 0,
        motor_mode=int(motor_mode),
        applied_command_seq=applied_seq,
    )


def watch_line(low: LowState, low_states: int, counters: PacketCounters) -> str:
    """One line about a LowState for a person checking the robot: joint angles (deg, legs FR FL RR
    RL, hip thigh calf), IMU roll / pitch / yaw (deg) and quaternion, foot forces (raw), tick."""
    legs = " | ".join(
        " ".join(f"{v:6.1f}" for v in np.degrees(low.q_rad[3 * k : 3 * k + 3])) for k in range(robot.NUM_JOINTS // 3)
    )
    quat = " ".join(f"{v:+.3f}" for v in low.imu_quat_wxyz)
    rpy = " ".join(f"{v:+6.1f}" for v in np.degrees(low.rpy_rad))
    return (
        f"robot-bridge: state {low_states} (bad CRC {counters.bad_crc}, malformed {counters.malformed}) "
        f"q deg FR FL RR RL [{legs}] rpy deg [{rpy}] quat wxyz [{quat}] foot {low.foot_force.tolist()} "
        f"tick {low.tick_us}"
    )


class _Inbox:
    """Zenoh callback subscriber: payloads queue up, and a byte on a pipe wakes the loop."""

    def __init__(self, session, key: str, wake_fd: int) -> None:
        self.items: collections.deque[tuple[bytes, int]] = collections.deque()
        self._wake_fd = wake_fd
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        self.items.append((sample.payload.to_bytes(), time.monotonic_ns()))
        try:
            os.write(self._wake_fd, b"\0")
        except BlockingIOError:
            pass  # the pipe is full: the loop is awake anyway

    def take(self) -> list[tuple[bytes, int]]:
        out = []
        while self.items:
            out.append(self.items.popleft())
        return out

    def close(self) -> None:
        self._subscriber.undeclare()


def _interface_towards(host: str, port: int) -> str:
    """The local address the OS routes to `host` from (connecting a UDP socket sends nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.connect((host, port))
        return probe.getsockname()[0]


class RobotBridge:
    """The I/O loop around BridgeSafety."""

    def __init__(self, config: RobotBridgeConfig, log: Callable[[str], None] = print) -> None:
        self.config = config
        self.keys = Keys(config.robot_id)
        self.safety = BridgeSafety(config.safety)
        self.stats = RobotBridgeStats()
        self.counters = PacketCounters()
        self.wire = config.wire()
        self.stats.wire_format, self.stats.crc = self.wire.name, self.wire.crc
        self._log = log
        self._applied_seq = 0
        self._last_mode: BridgeMode | None = None
        self._last_clamps = 0
        self._state_ticks: collections.OrderedDict[int, tuple[int, int]] = collections.OrderedDict()
        """RobotState seq -> (its LowState's tick, its stamp)."""
        self._command_delays_ns: list[int] = []
        self._hop_parts_ns: dict[str, list[int]] = {"state": [], "command": []}
        """Per forwarded command (with `echo_tick`), the two parts of the bridge hop."""
        self._last_state_ns: int | None = None
        self._watch_ns: int | None = None
        self._later: list[tuple[str, tuple]] = []
        self._logger: RobotBridgeLogger | None = None
        self._udp_topic = packet_topics(self.keys)[0]
        self._stop_requested = False
        self._wake_w: int | None = None

    def _on_signal(self, signum, frame) -> None:
        # A flag, not an exception: an exception could land between a packet's send and its
        # count or log record, and the log would then disagree with what went on the wire.
        self._stop_requested = True
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b"\0")
            except BlockingIOError:
                pass

    def run(self) -> RobotBridgeStats:
        cfg = self.config
        scheduling = request_realtime(cfg.rt_priority)
        sock = self._open_socket()
        try:
            session = open_session(listen=[cfg.port])
        except TransportError:
            sock.close()
            raise
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        self._wake_w = wake_w
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        logger = None
        start_ns = time.monotonic_ns()
        try:
            self._state_out = Sender(session, self.keys.state, block=False)
            commands = _Inbox(session, self.keys.cmd, wake_w)
            estops = _Inbox(session, self.keys.estop, wake_w)
            if cfg.log_path is not None:
                logger = RobotBridgeLogger(cfg.log_path, self.keys, self.wire, self._metadata(), cfg.flush_interval_s)
            self._logger = logger
            host, port = cfg.robot_addr
            self._log(
                f"{READY_LINE} robot '{cfg.robot_id}' on {endpoint(cfg.port)}, robot at udp {host}:{port} "
                f"(local port {sock.getsockname()[1]}), wire format {self.wire.name} (LowCmd "
                f"{self.wire.low_cmd_size} B, {self.wire.crc} CRC; LowState {self.wire.low_state_size} B), "
                f"{robot.PD_RATE_HZ:g} Hz, power level {cfg.safety.power_level} ({cfg.safety.power_limit_w:g} W), "
                f"{scheduling}"
            )
            # Long-lived set-up objects leave the collector's view: collections stay short.
            gc.collect()
            gc.freeze()
            self._loop(sock, wake_r, commands, estops, start_ns)
        finally:
            self._shutdown(sock)
            self._write_log(time.monotonic_ns())
            for s, handler in previous.items():
                signal.signal(s, handler)
            self.stats.wall_s = round((time.monotonic_ns() - start_ns) * 1e-9, 3)
            self._finish_stats()
            if logger is not None:
                logger.close()
            session.close()
            sock.close()
            self._wake_w = None
            os.close(wake_r)
            os.close(wake_w)
        s = self.stats
        self._log(
            f"robot-bridge: {s.low_states} LowStates ({s.bad_crc} bad CRC, {s.malformed} malformed), "
            f"{s.low_cmds} LowCmds ({', '.join(f'{k} {v}' for k, v in s.packets_by_mode.items())}), "
            f"{s.commands} commands ({s.rejected_commands} rejected), trips: {', '.join(s.trips) or 'none'}"
        )
        return s

    def _metadata(self) -> dict[str, str]:
        cfg = self.config
        return {
            "robot_addr": f"{cfg.robot_addr[0]}:{cfg.robot_addr[1]}",
            "wire_format": self.wire.name,
            "crc": self.wire.crc,
            "robot_id": cfg.robot_id,
            "rate_hz": f"{robot.PD_RATE_HZ:g}",
            "safety": json.dumps(asdict(cfg.safety) | {"power_limit_w": cfg.safety.power_limit_w}),
            "foot_force_scale_n": f"{cfg.foot_force_scale_n:g}",
            "contact_threshold_n": f"{cfg.contact_threshold_n:g}",
            "echo_tick": str(cfg.echo_tick),
        }

    def _open_socket(self) -> socket.socket:
        cfg = self.config
        host, port = cfg.robot_addr
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if cfg.local_port is not None:
                sock.bind((_interface_towards(host, port), cfg.local_port))
            # Connected: send() goes to the robot only and recv() only returns its datagrams.
            sock.connect((host, port))
        except OSError as err:
            sock.close()
            raise TransportError(f"cannot open the UDP socket to {host}:{port}: {err.strerror or err}") from None
        sock.setblocking(False)
        return sock

    def _loop(self, sock: socket.socket, wake_r: int, commands: _Inbox, estops: _Inbox, start_ns: int) -> None:
        cfg = self.config
        period_ns = _STATE_PERIOD_NS
        probe_ns = int(cfg.safety.probe_interval_s * 1e9)
        stop_ns = start_ns + int(cfg.duration_s * 1e9) if cfg.duration_s is not None else None
        next_send_ns = start_ns
        while not self._stop_requested and (stop_ns is None or time.monotonic_ns() < stop_ns):
            timeout_s = max(0.0, (next_send_ns - time.monotonic_ns()) * 1e-9)
            ready, _, _ = select.select([sock, wake_r], [], [], timeout_s)
            if wake_r in ready:
                try:
                    os.read(wake_r, 4096)
                except BlockingIOError:
                    pass
            if sock in ready:
                self._receive(sock)
            for _payload, recv_ns in estops.take():
                self._trip_event(self.safety.e_stop(), recv_ns)
            new_command = self._take_commands(commands)
            now = time.monotonic_ns()
            mode = self.safety.mode(now)
            if mode == BridgeMode.WAITING:
                if now >= next_send_ns:
                    self._send(sock, now)
                    next_send_ns = now + probe_ns
            elif new_command or now >= next_send_ns:
                late = not new_command and now - next_send_ns > period_ns
                self._send(sock, now)
                self.stats.overruns += late
                # A command sent at once re-phases the 400 Hz schedule on it.
                next_send_ns = now + period_ns if new_command or late else next_send_ns + period_ns
            self._write_log(now)

    def _receive(self, sock: socket.socket) -> None:
        received: list[tuple[LowState, bytes, int]] = []
        while True:
            try:
                payload = sock.recv(_RECV_BYTES)
            except BlockingIOError:
                break
            except ConnectionRefusedError:
                self.stats.unreachable += 1
                break
            recv_ns = time.monotonic_ns()
            try:
                received.append((self.wire.decode_low_state(payload), payload, recv_ns))
            except PacketError as err:
                self.counters.reject(err)
                self.stats.bad_crc, self.stats.malformed = self.counters.bad_crc, self.counters.malformed
                self.stats.last_rejection = self.counters.last_rejection
                self._log_later("rejected", self._udp_topic, payload, recv_ns, str(err))
        if not received:
            return
        # The newest state goes to the node first; the checks of every state follow (before the
        # next packet is decided).
        low, _, recv_ns = received[-1]
        mode, motor_mode = self.safety.status(recv_ns)
        state = robot_state(low, mode, motor_mode, self._applied_seq, self.config)
        state_payload, _ = self._state_out.send(state)
        for low_i, payload_i, recv_i in received:
            self.stats.low_states += 1
            if self._last_state_ns is not None:
                gap_ms = (recv_i - self._last_state_ns) * 1e-6
                self.stats.max_state_gap_ms = round(max(self.stats.max_state_gap_ms or 0.0, gap_ms), 3)
            self._last_state_ns = recv_i
            self._trip_event(self.safety.on_state(low_i, recv_i), recv_i)
            self._log_later("low_state", payload_i, recv_i)
        self._state_ticks[state.seq] = (low.tick_us, state.stamp_ns)
        while len(self._state_ticks) > 256:
            self._state_ticks.popitem(last=False)
        self._log_later("robot_state", state, state_payload, recv_ns)
        watch_s = self.config.watch_interval_s
        if watch_s is not None and (self._watch_ns is None or recv_ns - self._watch_ns >= watch_s * 1e9):
            self._watch_ns = recv_ns
            self._log(watch_line(low, self.stats.low_states, self.counters))

    def _take_commands(self, commands: _Inbox) -> bool:
        newest: JointCommand | None = None
        for payload, recv_ns in commands.take():
            try:
                cmd = JointCommand.decode(payload)
            except MessageError as err:
                self.stats.rejected_commands += 1
                self._log_later("rejected", self.keys.cmd, payload, recv_ns, str(err))
                continue
            self.stats.commands += 1
            self._log_later("command", cmd, payload, recv_ns)
            self.safety.on_command(cmd, recv_ns)
            newest = cmd
        return newest is not None

    def _send(self, sock: socket.socket, now_ns: int) -> None:
        decision = self.safety.decide(now_ns)
        packet = decision.packet
        if self.config.echo_tick and decision.command_state_seq in self._state_ticks:
            packet.reserve = self._state_ticks[decision.command_state_seq][0]
        payload = self.wire.encode_low_cmd(packet)
        try:
            sock.send(payload)
        except ConnectionRefusedError:
            self.stats.unreachable += 1
            return
        except PermissionError:
            raise TransportError(
                f"the OS refused to send to {self.config.robot_addr[0]} (a broadcast address?)"
            ) from None
        sent_ns = time.monotonic_ns()
        stats = self.stats
        stats.low_cmds += 1
        stats.packets_by_mode[_MODE_NAMES[decision.mode]] += 1
        if decision.clamps:
            for clamp in Clamp:
                if decision.clamps & clamp:
                    stats.clamped_packets[clamp.name.lower()] += 1
        stats.max_power_w = round(max(stats.max_power_w, decision.power_w), 3)
        if decision.mode == BridgeMode.FOLLOW and decision.command_seq != self._applied_seq:
            self._applied_seq = decision.command_seq
            cmd = self.safety.command
            if cmd is not None and cmd.seq == decision.command_seq:
                self._command_delays_ns.append(sent_ns - cmd.stamp_ns)
                answered = self._state_ticks.get(cmd.state_seq)
                if self.config.echo_tick and answered is not None:
                    # The fake robot's tick is this host's monotonic clock in us.
                    tick_us, stamp_ns = answered
                    state_hop_ns = ((stamp_ns // 1000 - tick_us) % 2**32) * 1000
                    self._hop_parts_ns["state"].append(state_hop_ns)
                    self._hop_parts_ns["command"].append(sent_ns - self.safety.command_ns)
        self._log_later("low_cmd", payload, sent_ns)
        if self._logger is not None:
            self._mode_events(decision, sent_ns)

    def _log_later(self, method: str, *args) -> None:
        """Queue a log record: the records of a wake-up are written after its packets are out."""
        if self._logger is not None:
            self._later.append((method, args))

    def _write_log(self, now_ns: int) -> None:
        if self._logger is None:
            return
        for method, args in self._later:
            getattr(self._logger, method)(*args)
        self._later.clear()
        self._logger.maybe_flush(now_ns)

    def _mode_events(self, decision: Decision, now_ns: int) -> None:
        logger = self._logger
        if decision.mode != self._last_mode:
            before = "start" if self._last_mode is None else self._last_mode.name.lower()
            level = LOG_WARNING if decision.mode == BridgeMode.TRIPPED else LOG_INFO
            logger.event(now_ns, f"{before} -> {decision.mode.name.lower()}", level)
            self._last_mode = decision.mode
        rising = decision.clamps & ~self._last_clamps
        if rising:
            logger.event(now_ns, "clamped: " + ",".join(c.name.lower() for c in Clamp if rising & c), LOG_WARNING)
        self._last_clamps = decision.clamps

    def _trip_event(self, new_trips: int, now_ns: int) -> None:
        if not new_trips:
            return
        names = [t.name.lower() for t in Trip if new_trips & t]
        self.stats.trips.extend(names)
        self._log(f"robot-bridge: damping latched ({', '.join(names)})")
        if self._logger is not None:
            self._logger.event(now_ns, f"tripped: {','.join(names)}", LOG_WARNING)

    def _shutdown(self, sock: socket.socket) -> None:
        """Damping for `shutdown_damping_s` (the robot keeps the last command it got)."""
        if self.safety.first_state_ns is None:
            return
        end_ns = time.monotonic_ns() + int(self.config.shutdown_damping_s * 1e9)
        self.safety.command = None
        while time.monotonic_ns() < end_ns:
            self._send(sock, time.monotonic_ns())
            time.sleep(_STATE_PERIOD_NS * 1e-9)

    def _finish_stats(self) -> None:
        self.stats.trips = sorted(set(self.stats.trips))
        self.stats.command_to_packet_ms = latency_summary_ms(self._command_delays_ns)
        parts = self._hop_parts_ns
        self.stats.bridge_hop_ms = latency_summary_ms([s + c for s, c in zip(parts["state"], parts["command"])])
        self.stats.bridge_hop_parts_ms = {part: latency_summary_ms(ns) for part, ns in self._hop_parts_ns.items()}


def run_robot_bridge(config: RobotBridgeConfig, log: Callable[[str], None] = print) -> RobotBridgeStats:
    return RobotBridge(config, log).run()


def write_stats(stats: RobotBridgeStats, path: str | Path) -> None:
    Path(path).write_text(json.dumps(stats.as_dict(), indent=2) + "\n")
