"""Real-time C MuJoCo sim bridge: the robot's motor side for dry runs.

Runs the Go1 scene at 400 Hz (timestep 2.5 ms) in real time on monotonic deadlines. Each step it
takes the latest JointCommand from Zenoh and applies the joint PD law through the model's position
actuators, which express it exactly:

    gain = kp,  bias = [kd dq_des + tau_ff, -kp, -kd],  ctrl = q_des
    tau  = kp (q_des - q) + kd (dq_des - dq) + tau_ff, clamped to the actuator forcerange

With no command, or none for `command_timeout_s`, it damps (tau = -kd_damp dq). It publishes a
RobotState (what the real robot's low-level state carries) and a SimTruth of the same step, and
holds the trunk on a stand (a weld to the world at the home pose) until a command carries
RELEASE_STAND. On a ramp the legs start straight down (along gravity) rather than in the default
pose, which is no stable stance there. Optional randomisation: ground and foot friction, trunk
added mass, command latency.
"""

from __future__ import annotations

import collections
import json
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from deploy.messages import CommandFlag, CommandMode, JointCommand, RobotState, SimTruth, StateFlag, TruthContact
from deploy.timing import latency_summary_ms, next_deadline, request_realtime, sleep_until
from deploy.transport import DEFAULT_PORT, DEFAULT_ROBOT_ID, Keys, Receiver, Sender, endpoint, open_session
from go1_stl.contract.errors import UserError
from go1_stl.contract.posture import posture_above_plane
from robots.go1 import constants as robot
from robots.go1.errors import RobotModelError
from robots.go1.scenes import home_state, scene_spec

PHYSICS_DT_S = 1.0 / robot.PD_RATE_HZ
STAND_NAME = "stand"


class BridgeError(UserError):
    """Bad bridge configuration; one line for the user."""


@dataclass
class BridgeConfig:
    port: int = DEFAULT_PORT
    robot_id: str = DEFAULT_ROBOT_ID
    scene: str = "flat"
    """Built-in scene: flat or ramp."""
    slope_deg: float = 30.0
    """Ramp angle (ramp scene only)."""
    xml_path: str | None = None
    stand: bool = True
    """Start on the stand; False starts standing free on the ground in the home pose (on a ramp:
    the home trunk pose with the legs straight down)."""
    friction_range: tuple[float, float] | None = None
    """Sampled ground and foot sliding friction (uniform), else the model's."""
    added_mass_range_kg: tuple[float, float] | None = None
    """Sampled mass added to the trunk (uniform)."""
    latency_range_ms: tuple[float, float] | None = None
    """Sampled command latency (uniform, fixed for the run), applied before a command takes effect."""
    seed: int = 0
    command_timeout_s: float = 0.1
    damping_kd_nms_rad: float = 2.0
    contact_force_threshold_n: float = 1.0
    duration_s: float | None = None
    """Stop by itself after this long (None: until Ctrl-C / SIGTERM)."""
    spin_margin_s: float = 0.0003
    rt_priority: int | None = None
    """SCHED_FIFO priority for the bridge's threads (None: normal scheduling)."""

    def __post_init__(self) -> None:
        for name in ("friction_range", "added_mass_range_kg", "latency_range_ms"):
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = value
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise BridgeError(f"{name} {value} is invalid: give LO HI with LO <= HI")
        if self.friction_range is not None and self.friction_range[0] <= 0:
            raise BridgeError(f"friction_range {self.friction_range} must be positive")
        if self.latency_range_ms is not None and self.latency_range_ms[0] < 0:
            raise BridgeError(f"latency_range_ms {self.latency_range_ms} must be >= 0")


@dataclass
class BridgeStats:
    steps: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    overruns: int = 0
    """Steps that ended after the next step's deadline."""
    commands: int = 0
    rejected_commands: int = 0
    damping_steps: int = 0
    randomisation: dict = field(default_factory=dict)
    round_trip_ms: dict = field(default_factory=dict)
    """RobotState published -> the JointCommand computed from it received (p50, p99, max)."""

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    def as_dict(self) -> dict:
        return asdict(self) | {"real_time_factor": self.real_time_factor}


class SimBridge:
    """The physics side: model, PD application, state and truth extraction (no transport)."""

    def __init__(self, config: BridgeConfig) -> None:
        self.config = config
        slope = config.slope_deg if config.scene == "ramp" and config.xml_path is None else 0.0
        spec = scene_spec(config.scene, config.slope_deg, config.xml_path)
        spec.option.timestep = PHYSICS_DT_S
        # The default joints tip over backwards off the stand on a ramp (a 1.5 s stand-up falls).
        self._home_qpos, home_ctrl = home_state(slope, legs_down_on_slope=True)
        if config.stand:
            # data = anchor (3), relative pose of body2 in body1 (pos 3, quat 4), torque scale, ...
            weld = np.zeros(12)
            weld[3:10] = self._home_qpos[:7]
            weld[10] = 1.0
            spec.add_equality(
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1="world",
                name2=robot.TRUNK_BODY_NAME,
                data=weld,
            ).name = STAND_NAME
        try:
            self.model = spec.compile()
        except Exception as err:
            raise RobotModelError(
                f"cannot compile scene '{config.scene}': {str(err).strip().splitlines()[0]}"
            ) from None
        names = tuple(self.model.actuator(i).name for i in range(self.model.nu))
        if names != robot.ACTUATOR_NAMES:
            raise RobotModelError(f"robot actuators {names} do not match the Go1 order {robot.ACTUATOR_NAMES}")
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = self._home_qpos
        self.data.ctrl[:] = home_ctrl
        self._trunk = self.model.body(robot.TRUNK_BODY_NAME).id
        self._ground = self.model.geom(robot.GROUND_GEOM_NAME).id
        self._feet = np.array([self.model.geom(n).id for n in robot.FOOT_GEOM_NAMES])
        robot_geoms = np.nonzero(self.model.body_rootid[self.model.geom_bodyid] == self._trunk)[0]
        self._non_foot = np.setdiff1d(robot_geoms, self._feet)
        self._trunk_geom = self.model.geom(robot.TRUNK_GEOM_NAME).id
        self._qpos_adr = np.array([self.model.joint(n).qposadr[0] for n in robot.JOINT_NAMES])
        self._dof_adr = np.array([self.model.joint(n).dofadr[0] for n in robot.JOINT_NAMES])
        self._sensor = {
            n: slice(self.model.sensor(n).adr[0], self.model.sensor(n).adr[0] + self.model.sensor(n).dim[0])
            for n in ("imu_quat", "gyro", "accelerometer")
        }
        self._force = np.zeros(6)
        self.command_latency_ns = 0
        self.randomisation = self._randomise(np.random.default_rng(config.seed))
        self.motor_mode = CommandMode.DAMPING
        self.command_stale = True
        self.applied_command_seq = 0
        self.apply_damping()
        mujoco.mj_forward(self.model, self.data)

    def _randomise(self, rng: np.random.Generator) -> dict:
        cfg, out = self.config, {}
        if cfg.friction_range is not None:
            mu = float(rng.uniform(*cfg.friction_range))
            # Foot geoms have contact priority, so both sides get the sampled value.
            for gid in (self._ground, *self._feet):
                self.model.geom_friction[gid, 0] = mu
            out["friction"] = mu
        if cfg.added_mass_range_kg is not None:
            extra = float(rng.uniform(*cfg.added_mass_range_kg))
            mass = self.model.body_mass[self._trunk]
            self.model.body_inertia[self._trunk] *= (mass + extra) / mass
            self.model.body_mass[self._trunk] = mass + extra
            out["added_mass_kg"] = extra
        if cfg.latency_range_ms is not None:
            latency_ms = float(rng.uniform(*cfg.latency_range_ms))
            self.command_latency_ns = int(latency_ms * 1e6)
            out["command_latency_ms"] = latency_ms
        return out

    @property
    def on_stand(self) -> bool:
        return bool(self.model.neq) and bool(self.data.eq_active[0])

    def release_stand(self) -> None:
        if self.model.neq:
            self.data.eq_active[0] = 0

    def apply_damping(self) -> None:
        m = self.model
        m.actuator_gainprm[:, 0] = 0.0
        m.actuator_biasprm[:, 0:3] = 0.0
        m.actuator_biasprm[:, 2] = -self.config.damping_kd_nms_rad
        self.data.ctrl[:] = 0.0
        self.motor_mode = CommandMode.DAMPING

    def apply_command(self, cmd: JointCommand) -> None:
        if cmd.flags & CommandFlag.RELEASE_STAND:
            self.release_stand()
        self.applied_command_seq = cmd.seq
        if cmd.mode == CommandMode.DAMPING:
            m = self.model
            m.actuator_gainprm[:, 0] = 0.0
            m.actuator_biasprm[:, 0:2] = 0.0
            m.actuator_biasprm[:, 2] = -cmd.kd_nms_rad
            self.data.ctrl[:] = 0.0
            self.motor_mode = CommandMode.DAMPING
            return
        m = self.model
        m.actuator_gainprm[:, 0] = cmd.kp_nm_rad
        m.actuator_biasprm[:, 0] = cmd.kd_nms_rad * cmd.dq_des_rad_s + cmd.tau_ff_nm
        m.actuator_biasprm[:, 1] = -cmd.kp_nm_rad
        m.actuator_biasprm[:, 2] = -cmd.kd_nms_rad
        self.data.ctrl[:] = cmd.q_des_rad
        self.motor_mode = CommandMode.PD

    def step(self) -> None:
        """One physics step, then the derived quantities (sensors, contacts, actuator forces) at
        the new state, so that a RobotState and a SimTruth describe one instant."""
        mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def foot_forces(self) -> np.ndarray:
        """Normal contact force (N) on each foot from the ground."""
        forces = np.zeros(4)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            pair = (contact.geom1, contact.geom2)
            if self._ground not in pair:
                continue
            other = pair[1] if pair[0] == self._ground else pair[0]
            hit = np.nonzero(self._feet == other)[0]
            if hit.size:
                mujoco.mj_contactForce(self.model, self.data, i, self._force)
                forces[hit[0]] += self._force[0]
        return forces

    def ground_contact_flags(self) -> int:
        """TruthContact bits of the robot's geoms (other than the feet) touching the ground."""
        flags = 0
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            pair = (contact.geom1, contact.geom2)
            if self._ground not in pair or contact.dist > 0.0:
                continue
            other = pair[1] if pair[0] == self._ground else pair[0]
            if other in self._non_foot:
                flags |= TruthContact.NON_FOOT | (TruthContact.TRUNK if other == self._trunk_geom else 0)
        return int(flags)

    def robot_state(self) -> RobotState:
        d = self.data
        forces = self.foot_forces()
        flags = (StateFlag.ON_STAND if self.on_stand else 0) | (StateFlag.COMMAND_STALE if self.command_stale else 0)
        return RobotState(
            q_rad=d.qpos[self._qpos_adr].copy(),
            dq_rad_s=d.qvel[self._dof_adr].copy(),
            tau_est_nm=d.actuator_force.copy(),
            imu_quat_wxyz=d.sensordata[self._sensor["imu_quat"]].copy(),
            gyro_rad_s=d.sensordata[self._sensor["gyro"]].copy(),
            accel_m_s2=d.sensordata[self._sensor["accelerometer"]].copy(),
            foot_force_n=forces,
            foot_contact=(forces > self.config.contact_force_threshold_n).astype(np.uint8),
            flags=int(flags),
            motor_mode=int(self.motor_mode),
            applied_command_seq=self.applied_command_seq,
        )

    def truth(self) -> SimTruth:
        d = self.data
        rot = d.xmat[self._trunk].reshape(3, 3)
        normal = d.geom_xmat[self._ground].reshape(3, 3)[:, 2].copy()
        posture = posture_above_plane(d.xpos[self._trunk], rot, normal, float(normal @ d.geom_xpos[self._ground]))
        return SimTruth(
            sim_time_ns=int(round(d.time * 1e9)),
            base_pos_m=d.qpos[0:3].copy(),
            base_quat_wxyz=d.qpos[3:7].copy(),
            base_lin_vel_m_s=d.qvel[0:3].copy(),
            base_height_m=posture.base_height_m,
            corner_heights_m=posture.corner_heights_m,
            pitch_rad=posture.pitch_rad,
            roll_rad=posture.roll_rad,
            ground_normal=normal,
            contact_flags=self.ground_contact_flags(),
        )


def run_bridge(config: BridgeConfig, log=print) -> BridgeStats:
    """Serve the sim over Zenoh in real time until Ctrl-C, SIGTERM or `duration_s`."""
    bridge = SimBridge(config)
    keys = Keys(config.robot_id)
    scheduling = request_realtime(config.rt_priority)
    session = open_session(listen=[config.port])
    # SIGINT too: a process started in the background by a non-interactive shell (or nohup) inherits
    # SIGINT ignored, and Python then never raises KeyboardInterrupt for it.
    previous = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    stats = BridgeStats(randomisation=bridge.randomisation)
    try:
        state_out = Sender(session, keys.state, block=False)
        truth_out = Sender(session, keys.truth, block=False)
        commands = Receiver(session, keys.cmd, JointCommand, capacity=16)
        # Arrival times only (50 Hz): the round trip is timed when a command arrives, not at the step.
        arrivals: collections.deque[tuple[bytes, int]] = collections.deque(maxlen=64)
        arrival_times = session.declare_subscriber(
            keys.cmd, lambda sample: arrivals.append((sample.payload.to_bytes(), time.monotonic_ns()))
        )
        log(
            f"bridge: serving robot '{config.robot_id}' on {endpoint(config.port)} at {robot.PD_RATE_HZ:g} Hz, "
            f"scene {config.xml_path or config.scene}, {'on the stand' if config.stand else 'free'}, {scheduling}"
            + (f", randomisation {json.dumps(bridge.randomisation)}" if bridge.randomisation else "")
        )
        _serve(bridge, state_out, truth_out, commands, stats, arrivals)
        arrival_times.undeclare()
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    log(
        f"bridge: {stats.steps} steps in {stats.wall_s:.2f} s, real-time factor {stats.real_time_factor:.3f}, "
        f"{stats.overruns} overruns, {stats.commands} commands ({stats.rejected_commands} rejected), "
        f"{stats.damping_steps} damping steps"
    )
    return stats


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _serve(
    bridge: SimBridge,
    state_out: Sender,
    truth_out: Sender,
    commands: Receiver,
    stats: BridgeStats,
    arrivals: collections.deque,
) -> None:
    cfg = bridge.config
    period_ns = int(round(PHYSICS_DT_S * 1e9))
    spin_ns = int(cfg.spin_margin_s * 1e9)
    timeout_ns = int(cfg.command_timeout_s * 1e9)
    pending: collections.deque[tuple[int, JointCommand]] = collections.deque()
    state_stamps: collections.OrderedDict[int, int] = collections.OrderedDict()
    arrived: dict[bytes, int] = {}
    round_trips_ns: list[int] = []
    active_since_ns: int | None = None
    start_ns = next_ns = time.monotonic_ns()
    stop_ns = start_ns + int(cfg.duration_s * 1e9) if cfg.duration_s is not None else None
    try:
        while stop_ns is None or next_ns < stop_ns:
            now = sleep_until(next_ns, spin_ns)
            accepted, _ = commands.poll()
            while arrivals:
                payload, arrival_ns = arrivals.popleft()
                arrived[payload] = arrival_ns
            for received in accepted:
                pending.append((received.recv_ns + bridge.command_latency_ns, received.msg))
                arrival_ns = arrived.pop(received.payload, None)
                if received.msg.state_seq in state_stamps and arrival_ns is not None:
                    round_trips_ns.append(arrival_ns - state_stamps[received.msg.state_seq])
            if len(arrived) > 64:
                arrived.clear()
            stats.commands += len(accepted)
            stats.rejected_commands = commands.rejected_count
            newest: JointCommand | None = None
            while pending and pending[0][0] <= now:
                active_since_ns, newest = pending.popleft()
            if newest is not None:
                bridge.apply_command(newest)
            bridge.command_stale = active_since_ns is None or now - active_since_ns > timeout_ns
            if bridge.command_stale:
                bridge.apply_damping()
            if bridge.motor_mode == CommandMode.DAMPING:
                stats.damping_steps += 1
            bridge.step()
            state = bridge.robot_state()
            state_stamps[state.seq] = state_out.send(state)[1]
            if len(state_stamps) > 256:
                state_stamps.popitem(last=False)
            # The truth of a step carries the seq of that step's RobotState.
            truth_out.send(bridge.truth(), seq=state.seq)
            stats.steps += 1
            next_ns, overrun = next_deadline(next_ns, period_ns)
            stats.overruns += overrun
    finally:
        stats.wall_s = (time.monotonic_ns() - start_ns) * 1e-9
        stats.sim_s = bridge.data.time
        stats.round_trip_ms = latency_summary_ms(round_trips_ns)


def write_stats(stats: BridgeStats, path: str | Path) -> None:
    Path(path).write_text(json.dumps(stats.as_dict(), indent=2) + "\n")
