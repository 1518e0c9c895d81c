"""Advance a grid of stl-bench runs (tasks x methods, several seeds each) within one time budget,
resumable: every call continues each run from its checkpoint, so the paper's 1M-step protocol can be
reached in a series of short GPU calls. The runs go in parallel processes sharing the machine (one
GPU serves them all); afterwards the report (tables, curves, Welch's t-test) is rebuilt.

    python benchmarks/bench_protocol.py --budget-min 8 --device cuda            # repeat until done
    python benchmarks/bench_protocol.py --tasks metaworld:window-open --algos pebble,stl-pebble \\
        --feedback 100 --budget-min 8

Writes OUT/<suite>-<task>/<method>/ (the runs), OUT/logs/*.log (their output), OUT/report/.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

DEFAULT_TASKS = "metaworld:door-open,metaworld:window-open,dmc:walker"
DEFAULT_ALGOS = "sac,pebble,stl-pebble"


def _run_dir(out: Path, suite: str, task: str, algo: str, feedback: int | None, mistake: float) -> Path:
    from stl_bench.cli import default_run_dir
    from stl_bench.config import RunConfig

    cfg = RunConfig(suite=suite, task=task, algo=algo, feedback=-1 if feedback is None else feedback, mistake=mistake).resolved()
    return default_run_dir(out, cfg)


def _steps_done(run_dir: Path) -> int:
    from stl_bench.runlog import read_records

    config = run_dir / "config.json"
    if not config.exists():
        return 0
    seeds = json.loads(config.read_text())["seeds"]
    return min((max((r["step"] for r in read_records(run_dir, seed)), default=0) for seed in seeds), default=0)


def _has_evaluation(run_dir: Path) -> bool:
    from stl_bench.runlog import read_records

    config = run_dir / "config.json"
    return config.exists() and all(read_records(run_dir, s, "eval") for s in json.loads(config.read_text())["seeds"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=DEFAULT_TASKS, help=f"suite:task,... (default {DEFAULT_TASKS})")
    parser.add_argument("--algos", default=DEFAULT_ALGOS, help=f"methods (default {DEFAULT_ALGOS})")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--steps", default="1e6")
    parser.add_argument("--feedback", type=int, default=None, help="label budget (default: each task's)")
    parser.add_argument("--mistake", type=float, default=0.0)
    parser.add_argument("--budget-min", type=float, required=True, help="wall-clock minutes for this call's training")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--env-workers", type=int, default=0, help="passed to every run")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "logs" / "stl_bench_protocol")
    args = parser.parse_args()

    runs = []
    for item in args.tasks.split(","):
        suite, _, task = item.partition(":")
        for algo in args.algos.split(","):
            feedback = [] if args.feedback is None or algo == "sac" else ["--feedback", str(args.feedback)]
            command = [
                sys.executable, "-m", "stl_bench.cli", "run", "--suite", suite, "--task", task, "--algo", algo,
                "--seeds", args.seeds, "--steps", args.steps, "--mistake", str(args.mistake), *feedback,
                "--out", str(args.out), "--resume", "--time-budget-min", str(args.budget_min),
                "--device", args.device, "--env-workers", str(args.env_workers), "--no-progress",
            ]  # fmt: skip
            run_dir = _run_dir(args.out, suite, task, algo, None if algo == "sac" else args.feedback, args.mistake)
            runs.append((f"{suite}-{task}-{algo}", command, run_dir))
    (args.out / "logs").mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    processes = []
    for name, command, _ in runs:
        log = (args.out / "logs" / f"{name}.log").open("a")
        processes.append((name, subprocess.Popen(command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT), log))
    failed = []
    for name, process, log in processes:
        if process.wait() != 0:
            failed.append(name)
        log.close()
    print(f"{len(runs)} runs advanced in {(time.monotonic() - started) / 60:.1f} min")
    for name, _, run_dir in runs:
        print(f"  {name:40s} {_steps_done(run_dir):8d} steps")
    if failed:
        print(f"failed (see {args.out}/logs): {failed}")
        return 1
    evaluated = [str(d) for _, _, d in runs if _has_evaluation(d)]
    if not evaluated:
        print("no run has an evaluation yet; no report")
        return 0
    report = [sys.executable, "-m", "stl_bench.cli", "report", *evaluated, "--out", str(args.out / "report")]
    algos = args.algos.split(",")
    if "stl-pebble" in algos and "pebble" in algos and len(args.seeds.split(",")) >= 2:
        report += ["--welch", "stl-pebble", "pebble"]
    done = subprocess.run(report, cwd=REPO_ROOT, capture_output=True, text=True)
    print(done.stdout[-3000:] if done.returncode == 0 else done.stderr)
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
