"""Deploy-loop benchmark: dry runs of `--duration` seconds through each motor side, one after the
other in one call — `sim` (node + sim bridge over Zenoh) and `udp` (node + robot bridge + the Go1 UDP
protocol + fake robot) — with the same policy and scene; writes
benchmarks/results/deploy_loop-<machine>-<yyyymmdd>.json.

    .venv/bin/python benchmarks/deploy_loop.py --duration 60            # the committed height20 stl policy
    .venv/bin/python benchmarks/deploy_loop.py \
        --policy benchmarks/results/policies/slope30-oracle-symmetry-seed2-vm-2cpu --scene ramp

Per path: the node's jitter, state->command latency and deadline misses, inference time, the physics
side's real-time factor, the motor side's round trip (a state leaves the motor side -> the command
computed from it arrives there) and the truth posture. The extra hop is what the robot bridge adds
to a round trip, measured per command in the bridge (its `bridge_hop_ms`: the state from the fake
robot's send to the RobotState's publication, the command from its arrival to its LowCmd's send);
the difference of the two paths' round trips is recorded too, but it also holds the run-to-run
spread of the node's phase. Goals: jitter p99 < 1 ms, latency p99 < 2 ms, zero missed deadlines, RTF >= 1.0
at 400 Hz; the extra hop < 0.3 ms at p99.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from provenance import REPO_ROOT, cpu_model, git_commit

DEFAULT_POLICY = REPO_ROOT / "benchmarks" / "results" / "policies" / "height20-stl-seed0-vm-2cpu"
"""A height20 stl policy trained on the CPU by benchmarks/train_results.py, committed with its results."""
MOTOR_SIDES = ("sim", "udp")


def machine_name() -> str:
    """`<host>-<cpu>-<n>cpu`, file-name safe."""
    raw = f"{platform.node()}-{cpu_model()}-{os.cpu_count()}cpu"
    return re.sub(r"[^A-Za-z0-9]+", "-", raw).strip("-").lower()


def cpu_steal_s() -> float | None:
    """CPU time the hypervisor took from this VM so far (all CPUs), from /proc/stat."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def run_path(policy: str, motor_side: str, args: argparse.Namespace, tmp: Path) -> tuple[list[str], dict]:
    summary_path = tmp / f"{motor_side}.json"
    command = [
        "go1-stl", "deploy", policy, "--dry-run", "--motor-side", motor_side, "--duration", f"{args.duration:g}",
        "--log", str(tmp / f"{motor_side}.mcap"), "--summary-json", str(summary_path),
    ]  # fmt: skip
    if args.scene:
        command += ["--scene", args.scene]
    if motor_side == "udp":
        command += ["--wire-format", args.wire_format]
    if args.rt_priority:
        command += ["--rt-priority", str(args.rt_priority)]
    runner = [sys.executable, "-c", "import sys; from go1_stl.cli import main; sys.exit(main())"]
    load_before = os.getloadavg()[0]
    steal_before = cpu_steal_s()
    result = subprocess.run([*runner, *command[1:]], check=False, cwd=REPO_ROOT, text=True, capture_output=True)
    steal_after = cpu_steal_s()
    print(result.stdout)
    if result.returncode != 0:
        print(result.stderr, file=sys.stderr)
        raise SystemExit(result.returncode)
    s = json.loads(summary_path.read_text())
    physics = s.get("bridge_stats") or {}
    record = {
        "ticks": s["ticks"],
        "deadline_misses": s["deadline_misses"],
        "jitter_ms": {k: s["jitter_ms"][k] for k in ("p50", "p99", "max")},
        "latency_ms": {k: s["latency_ms"][k] for k in ("p50", "p99", "max")},
        "inference_ms": {k: s["inference_ms"][k] for k in ("p50", "p99")},
        "round_trip_ms": physics.get("round_trip_ms"),
        "bridge_rtf": s["bridge_rtf"],
        "physics_overruns": physics.get("overruns"),
        "posture_truth": s["posture"]["truth"],
        "load_average_1m_before": round(load_before, 2),
        "cpu_steal_s_during_run": round(steal_after - steal_before, 2)
        if steal_before is not None and steal_after is not None
        else None,
    }
    rb = s.get("robot_bridge_stats")
    if rb:
        record["robot_bridge"] = {
            k: rb[k]
            for k in (
                "wire_format",
                "crc",
                "low_states",
                "bad_crc",
                "malformed",
                "low_cmds",
                "packets_by_mode",
                "clamped_packets",
                "trips",
                "max_power_w",
                "max_state_gap_ms",
                "command_to_packet_ms",
                "bridge_hop_ms",
                "bridge_hop_parts_ms",
            )
        }
    return command, record


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of dry run per motor side (default: 60)")
    parser.add_argument(
        "--policy",
        default=str(DEFAULT_POLICY),
        help=f"exported policy (default: {DEFAULT_POLICY.relative_to(REPO_ROOT)})",
    )
    parser.add_argument("--scene", default=None, help="flat or ramp (default: the policy target's terrain)")
    parser.add_argument(
        "--wire-format", choices=("struct", "go1"), default="go1", help="the UDP path's wire format (default: go1)"
    )
    parser.add_argument(
        "--motor-sides",
        nargs="+",
        choices=MOTOR_SIDES,
        default=list(MOTOR_SIDES),
        help="paths to run, in order (default: sim udp)",
    )
    parser.add_argument(
        "--rt-priority", type=int, default=60, help="SCHED_FIFO priority of the node, 0 = off (default: 60)"
    )
    parser.add_argument(
        "--out", default=None, help="result JSON (default: benchmarks/results/deploy_loop-<machine>-<date>.json)"
    )
    parser.add_argument("--notes", default="", help="free text stored in the result")
    args = parser.parse_args()

    paths, commands = {}, {}
    with tempfile.TemporaryDirectory(prefix="deploy-loop-") as tmp:
        # The dry run starts in the repository root: a path inside it is shown relative to it.
        policy_path = Path(args.policy).resolve()
        policy = str(policy_path.relative_to(REPO_ROOT) if policy_path.is_relative_to(REPO_ROOT) else policy_path)
        for side in args.motor_sides:
            command, paths[side] = run_path(policy, side, args, Path(tmp))
            commands[side] = " ".join(re.sub(r"/tmp/deploy-loop-[^/]+/", "<tmp>/", part) for part in command)

    machine = machine_name()
    today = dt.date.today()
    record = {
        "machine": machine,
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        "date": today.isoformat(),
        "commit": git_commit(),
        "benchmark_command": " ".join(["benchmarks/deploy_loop.py", *sys.argv[1:]]),
        "commands": commands,
        "duration_s": args.duration,
        "wire_format": args.wire_format if "udp" in paths else None,
        "paths": paths,
        "load_average_1m_after": round(os.getloadavg()[0], 2),
        "notes": args.notes,
    }
    if "udp" in paths:
        hop = paths["udp"]["robot_bridge"]["bridge_hop_ms"]
        record["extra_hop_ms"] = {k: hop[k] for k in ("p50", "p99", "max")} if hop else None
    if "sim" in paths and "udp" in paths and paths["sim"]["round_trip_ms"] and paths["udp"]["round_trip_ms"]:
        sim_rt, udp_rt = paths["sim"]["round_trip_ms"], paths["udp"]["round_trip_ms"]
        record["round_trip_udp_minus_sim_ms"] = {k: round(udp_rt[k] - sim_rt[k], 4) for k in ("p50", "p99")}
        record["posture_udp_minus_sim"] = {
            k: round(paths["udp"]["posture_truth"][k] - paths["sim"]["posture_truth"][k], 4)
            for k in ("corner_error_cm", "height_m", "pitch_deg")
            if paths["udp"]["posture_truth"][k] is not None and paths["sim"]["posture_truth"][k] is not None
        }
    out = (
        Path(args.out)
        if args.out
        else REPO_ROOT / "benchmarks" / "results" / f"deploy_loop-{machine}-{today:%Y%m%d}.json"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
