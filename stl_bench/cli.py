"""`stl-bench`: run a benchmark (`run`), run a resumable grid of runs (`sweep`), list tasks and methods
(`list`), summarise runs (`report`)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch
from tqdm import tqdm

from go1_stl.overrides import config_rows, format_rows
from stl_bench.algorithms import ALGORITHMS
from stl_bench.config import resolve_run_config
from stl_bench.errors import UserError
from stl_bench.methods import make_trainer
from stl_bench.report import build_report
from stl_bench.rundir import default_run_dir, prepare_run_dir
from stl_bench.sweep import load_sweep, run_sweep
from stl_bench.tasks import SUITES, TASKS
from stl_bench.trainer import Trainer

DEFAULT_OUT = Path("logs") / "stl_bench"


def _parse_seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds must be comma-separated integers (e.g. 0,1,2), got {text!r}"
        ) from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"--seeds must list distinct integers, got {text!r}")
    return seeds


def _parse_steps(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--steps must be a number of steps (e.g. 1e6), got {text!r}") from None
    if value <= 0 or value != int(value):
        raise argparse.ArgumentTypeError(f"--steps must be a positive whole number, got {text!r}")
    return int(value)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stl-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="train one method on one task for one or more seeds")
    run.add_argument("--suite", required=True, choices=SUITES, help="benchmark suite (dmc: DMControl)")
    run.add_argument("--task", required=True, help="task name (see `stl-bench list`)")
    run.add_argument(
        "--algo", required=True, choices=sorted(ALGORITHMS), help="method (`stl-bench list` describes them)"
    )
    run.add_argument("--feedback", type=int, default=-1, help="teacher label budget (default: the task's)")
    run.add_argument("--seeds", type=_parse_seeds, default=(0,), help="comma-separated seeds (default 0)")
    run.add_argument("--steps", type=_parse_steps, default=1_000_000, help="environment steps per seed (default 1e6)")
    run.add_argument("--mistake", type=float, default=0.0, help="teacher label-flip probability (default 0)")
    run.add_argument("--eval-every", type=int, default=10_000, help="steps between evaluations (default 10000)")
    run.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation (default 10)")
    run.add_argument(
        "--checkpoint-every",
        type=int,
        default=50_000,
        help="steps between checkpoints (default 50000; a stop on --time-budget-min always saves one)",
    )
    run.add_argument(
        "--seed-mode",
        choices=("batched", "sequential"),
        default="batched",
        help="batched: all seeds in one process as stacked networks; sequential: one after another",
    )
    run.add_argument("--device", default="auto", help="torch device: auto (CUDA when present), cpu, cuda:0 …")
    run.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"root of run directories (default {DEFAULT_OUT})")
    run.add_argument(
        "--run-dir", type=Path, default=None, help="exact run directory (default: derived from the options)"
    )
    run.add_argument("--resume", action="store_true", help="continue from the run directory's checkpoints")
    run.add_argument(
        "--time-budget-min",
        type=float,
        default=None,
        help="stop (with a checkpoint) at the first episode end after this many minutes",
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config field, e.g. --set sac.batch_size=256 --set reward_learning.segment_steps=25",
    )
    run.add_argument(
        "--env-workers",
        type=int,
        default=0,
        help="step the environments in this many worker processes (default 0: in-process)",
    )
    run.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="CPU threads for torch (default 1: the networks' many small ops lose to thread hand-offs)",
    )
    run.add_argument("--no-tensorboard", action="store_true", help="write JSONL logs only")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--label", default=None, help="the method's name in reports (default: derived from the options)")
    run.add_argument(
        "--print-config",
        action="store_true",
        help="print every setting of the run (after the options and --set) with its value, type and "
        "one-line doc, and exit",
    )

    sweep = sub.add_parser("sweep", help="run a grid of (task, method, seed, option) runs from a TOML file, resumably")
    sweep.add_argument(
        "config", type=Path, help="sweep file (format: docs/stl_bench.md, examples in stl_bench/sweeps/)"
    )
    sweep.add_argument("--workers", type=int, default=None, help="runs in parallel (default: the file's `workers`)")
    sweep.add_argument(
        "--time-budget-min",
        type=float,
        default=None,
        help="stop after this many minutes (runs checkpoint; call again to continue)",
    )
    sweep.add_argument("--device", default=None, help="torch device for every run (default: the file's, else auto)")
    sweep.add_argument("--out", type=Path, default=None, help="output directory (default: the file's `out`)")
    sweep.add_argument(
        "--env-workers", type=int, default=None, help="env worker processes of every run (default: the file's)"
    )
    sweep.add_argument("--dry-run", action="store_true", help="list the runs and their state, run nothing")

    sub.add_parser("list", help="list suites, tasks (with their fitness functions) and methods")

    report = sub.add_parser("report", help="tables, curves and Welch's t-test from run directories")
    report.add_argument("runs", nargs="+", type=Path, help="run directories (those holding config.json)")
    report.add_argument("--out", type=Path, default=Path("report"), help="output directory (default ./report)")
    report.add_argument("--metric", default="auto", help="auto | success_rate | fitness | true_return")
    report.add_argument(
        "--welch",
        nargs=2,
        action="append",
        metavar=("METHOD_A", "METHOD_B"),
        default=None,
        help="Welch's t-test of the final values of two methods on every task (repeat for more pairs)",
    )
    return parser


def _run(args: argparse.Namespace) -> int:
    if args.torch_threads <= 0:
        raise UserError(f"--torch-threads must be >= 1, got {args.torch_threads}")
    torch.set_num_threads(args.torch_threads)
    cfg = resolve_run_config(
        args.suite, args.task, args.algo, args.steps, args.feedback, args.mistake, args.eval_every,
        args.eval_episodes, args.checkpoint_every, args.overrides,
    )  # fmt: skip
    if args.print_config:
        print(format_rows(config_rows(cfg)))
        return 0
    run_dir = args.run_dir or default_run_dir(args.out, cfg)
    prepare_run_dir(run_dir, cfg, args.seeds, args.resume, args.label)
    groups = [args.seeds] if args.seed_mode == "batched" else [(s,) for s in args.seeds]
    budget_s = None if args.time_budget_min is None else 60.0 * args.time_budget_min
    started = time.monotonic()
    for seeds in groups:
        left_s = None if budget_s is None else budget_s - (time.monotonic() - started)
        try:
            trainer = make_trainer(
                cfg, seeds, run_dir, device=args.device, tensorboard=not args.no_tensorboard,
                resume=args.resume, env_workers=args.env_workers,
            )  # fmt: skip
        except ValueError as err:  # e.g. a checkpoint made with other options, a device that is not here
            raise UserError(str(err)) from err
        if trainer.step >= cfg.total_steps:
            print(f"seeds {list(seeds)}: already at {trainer.step} steps")
            trainer.close()
            continue
        finished = _train_with_progress(trainer, left_s, show=not args.no_progress)
        trainer.close()
        evaluations = zip(seeds, trainer.last_eval, strict=False)  # empty before the first evaluation
        summary = ", ".join(f"seed {s}: {e}" for s, e in evaluations) or "no evaluation yet"
        print(f"seeds {list(seeds)}: step {trainer.step}; last evaluation: {summary}")
        if not finished:
            print(f"time budget reached: checkpoint saved in {run_dir}; continue with the same command and --resume")
            return 0
    print(f"run directory: {run_dir}")
    return 0


def _train_with_progress(trainer: Trainer, wall_budget_s: float | None, show: bool) -> bool:
    if not show:
        return trainer.train(wall_budget_s=wall_budget_s)
    desc = f"{trainer.cfg.algo} {trainer.cfg.task} seeds {','.join(map(str, trainer.seeds))}"
    with tqdm(
        total=trainer.cfg.total_steps, initial=trainer.step, desc=desc, unit="step", mininterval=2.0, smoothing=0.05
    ) as bar:
        last_eval = None

        def progress(step: int) -> None:
            nonlocal last_eval
            bar.update(step - bar.n)
            if trainer.last_eval and trainer.last_eval is not last_eval:
                last_eval = trainer.last_eval
                key = "success_rate" if trainer.cfg.suite == "metaworld" else "fitness"
                bar.set_postfix({key: "/".join(f"{e[key]:.2f}" for e in last_eval)}, refresh=False)

        return trainer.train(wall_budget_s=wall_budget_s, progress=progress)


def _list() -> int:
    print("tasks (suite task: description | fitness f(s, a) | default feedback)")
    for (suite, name), spec in TASKS.items():
        print(f"  {suite:9s} {name:14s} {spec.description} | f = {spec.fitness} | {spec.default_feedback}")
    print("methods")
    for name, algo in ALGORITHMS.items():
        print(f"  {name:11s} {algo.description}")
    return 0


def _report(args: argparse.Namespace) -> int:
    pairs = [tuple(pair) for pair in args.welch] if args.welch else None
    markdown = build_report(args.runs, args.out, args.metric, pairs)
    print(markdown)
    print(f"\nwritten to {args.out}/report.md")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.config)
    if args.out is not None:
        sweep = dataclasses.replace(sweep, out=args.out)
    if args.env_workers is not None:
        if args.env_workers < 0:
            raise UserError(f"--env-workers must be >= 0, got {args.env_workers}")
        sweep = dataclasses.replace(sweep, run={**sweep.run, "env_workers": args.env_workers})
    return run_sweep(sweep, workers=args.workers, time_budget_min=args.time_budget_min, device=args.device,
                     dry_run=args.dry_run)  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "list":
            return _list()
        return _report(args)
    except UserError as err:
        print(f"stl-bench {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stl-bench {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
