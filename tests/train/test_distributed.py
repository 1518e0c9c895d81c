"""Multi-process training on the CPU: two gloo processes stand in for two GPUs.

- The budget rule: shares of the feedback budget and of every round sum to the configured values.
- The shared reward model on synthetic data (no simulator): teacher labels and SL batches are gathered
  from both ranks (each rank's inputs carry its rank in their last feature), the RM and its normaliser
  stay identical, the global feedback count is the sum of both ranks' and equals the budget.
- The real Trainer (tiny preset) in two ranks: RM and PPO identical after training, rank 0 alone
  writes, the checkpoint holds both ranks' STL state, and a two-process resume restores each rank.
- The CLI: a plain torchrun launch trains and exports; --gpus / resume mistakes are one-line errors.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from go1_stl.pbrl import (
    LABEL_SKIP,
    BufferCfg,
    QueryCfg,
    RewardModelCfg,
    ScheduleCfg,
    SelfLearningCfg,
    STLPbRLCfg,
    TeacherCfg,
)
from go1_stl.train.checkpoint import CheckpointError, load_checkpoint
from go1_stl.train.config import TrainCfg, TrainConfigError, resolve_config
from go1_stl.train.distributed import (
    NVLINK_MULTICAST_OFF,
    DistributedSTLPbRL,
    World,
    rank_stl_cfg,
    relaunch,
    split_feedback,
    torchrun_command,
)
from go1_stl.train.trainer import Trainer, resume_config
from tests.pbrl.synthetic import INPUT_DIM, SyntheticTask

RANKS = 2
TAG = INPUT_DIM  # index of the feature that holds the rank


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def join_world(rank: int, port: int) -> World:
    """What torchrun does for a rank, then a gloo group with a short timeout (a hang fails fast)."""
    os.environ.update(
        {
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
            "RANK": str(rank),
            "LOCAL_RANK": str(rank),
            "WORLD_SIZE": str(RANKS),
        }
    )
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=RANKS, timeout=datetime.timedelta(seconds=120))
    world = World.from_env()
    world.start(torch.device("cpu"))
    return world


def spawn(worker, *args) -> None:
    mp.spawn(worker, args=(free_port(), *args), nprocs=RANKS, join=True)


# ----------------------------------------------------------------------------- budget rule
class TestBudgetRule:
    @pytest.mark.parametrize(
        "budget, per_round, processes", [(1000, 50, 8), (200, 25, 3), (8, 4, 2), (10, 5, 2), (23, 7, 2)]
    )
    def test_shares_sum_to_the_configured_values_and_end_together(self, budget, per_round, processes):
        shares = split_feedback(budget, per_round, processes)
        assert sum(b for b, _ in shares) == budget
        assert sum(q for _, q in shares) == per_round
        rounds = {-(-b // q) for b, q in shares}  # every rank's last query falls in the same round
        assert rounds == {-(-budget // per_round)}
        for round_index in range(rounds.pop()):
            asked = sum(min(q, b - round_index * q) for b, q in shares)
            assert asked == min(per_round, budget - round_index * per_round), "each round asks what one process would"

    @pytest.mark.parametrize(
        "budget, per_round, message",
        [
            (8, 1, "queries_per_round = 1 with 2 training processes"),
            (9, 4, "leaves 1 queries for the last round"),
        ],
    )
    def test_unsplittable_budgets_are_rejected(self, budget, per_round, message):
        with pytest.raises(TrainConfigError, match=message):
            split_feedback(budget, per_round, 2)

    def test_rank_config_takes_a_share_and_keeps_room_for_all_pairs(self):
        cfg = STLPbRLCfg(
            teacher=TeacherCfg(feedback_budget=10),
            query=QueryCfg(batch_size=5),
            self_learning=SelfLearningCfg(batch_size=7),
            seed=3,
        )
        ranks = [rank_stl_cfg(cfg, rank, 2) for rank in range(2)]
        assert [r.teacher.feedback_budget for r in ranks] == [6, 4]
        assert [r.query.batch_size for r in ranks] == [3, 2]
        assert [r.self_learning.batch_size for r in ranks] == [4, 3]
        assert {r.buffer.labelled_capacity for r in ranks} == {10}
        assert ranks[0].seed == 3 and ranks[1].seed != 3
        with pytest.raises(TrainConfigError, match="sl_batch_size = 1 with 2"):
            rank_stl_cfg(STLPbRLCfg(self_learning=SelfLearningCfg(batch_size=1)), 0, 2)

    def test_relaunch_command(self):
        argv = ["train", "--gpus", "4", "--preset", "gpu", "--gpus=4", "--gpu", "4", "--set", "seed=1"]
        assert torchrun_command(argv, 4) == [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--standalone",
            "--nproc_per_node",
            "4",
            "-m",
            "go1_stl",
            "train",
            "--preset",
            "gpu",
            "--set",
            "seed=1",
        ]
        assert NVLINK_MULTICAST_OFF == {
            "NCCL_NVLS_ENABLE": "0",
            "TORCH_SYMM_MEM_DISABLE_MULTICAST": "1",
            "NVSHMEM_DISABLE_NVLS": "1",
        }


# ------------------------------------------------------------- shared reward model, synthetic
SYNTHETIC_BUDGET, SYNTHETIC_QUERIES, SYNTHETIC_SL_BATCH = 30, 5, 7


def synthetic_cfg(mode: str = "stl", sl_variant: str = "paper") -> STLPbRLCfg:
    reference = dict(pair_selection="disagreement", share_with_teacher=True, candidate_multiplier=3)
    return STLPbRLCfg(
        mode=mode,
        reward_model=RewardModelCfg(ensemble_size=2, hidden_dims=(16,), tl_epochs=3, normalization="standardize"),
        teacher=TeacherCfg(feedback_budget=SYNTHETIC_BUDGET, skip_threshold=-1.0),  # some skips: uneven gathers
        query=QueryCfg(scheme="disagreement", batch_size=SYNTHETIC_QUERIES, candidate_multiplier=3),
        buffer=BufferCfg(segment_length=5, max_episode_steps=60),
        self_learning=SelfLearningCfg(
            fitness_reduction="mean",
            min_success_segments=6,
            segments_per_trajectory=2,
            batch_size=SYNTHETIC_SL_BATCH,
            gradient_steps=2,
            harvest_interval_steps=10,
            **(reference if sl_variant == "reference" else {}),
        ),
        schedule=ScheduleCfg(tl_interval_steps=20, tl_start_step=10, sl_interval_steps=10),
    )


def synthetic_worker(rank: int, port: int, out_dir: Path, mode: str = "stl", sl_variant: str = "paper") -> None:
    world = join_world(rank, port)
    num_envs = 4 + rank  # the ranks need not even have the same number of worlds
    stl = DistributedSTLPbRL(synthetic_cfg(mode, sl_variant), INPUT_DIM + 1, num_envs, "cpu", world)
    initial_rm = {k: v.clone() for k, v in stl.reward_model.network.state_dict().items()}
    gathered_sl: list[tuple[int, torch.Tensor]] = []
    gather = stl.gather

    def recording_gather(tensor: torch.Tensor) -> torch.Tensor:
        """The real gather; SL segment batches (B_rank, E, H, D) are noted: local rows, gathered rows' tags."""
        out = gather(tensor)
        if tensor.ndim == 4:
            gathered_sl.append((tensor.shape[0], out[:, :, :, TAG].clone()))
        return out

    stl.gather = recording_gather
    task = SyntheticTask(num_envs, seed=100 + rank)
    raw_rewards = []
    for step in range(220):
        rm_input, teacher_reward, fitness, done = task.step()
        tagged = torch.cat([rm_input, torch.full((num_envs, 1), float(rank))], dim=1)
        stl.record(tagged, teacher_reward, fitness, done)
        raw_rewards.append(stl.reward_model.predict(tagged))
        stl.reward(tagged)
        stl.maybe_update(step)
    seg0, _, labels = stl.labelled.view()
    torch.save(
        {
            "initial_rm": initial_rm,
            "rm": stl.reward_model.state_dict(),
            "labelled_tags": seg0[:, 0, TAG].clone(),
            "labels": labels.clone(),
            "feedback_used": stl.teacher.feedback_used,
            "feedback_budget": stl.teacher.cfg.feedback_budget,
            "skipped": stl.teacher.label_counts["skip"],
            "phase_history": stl.phase_history,
            "sl_batches": gathered_sl,
            "raw_rewards": torch.cat(raw_rewards),
            "sl_pair_tags": None
            if stl.self_learning.pairs is None
            else stl.self_learning.pairs.view()[0][:, 0, TAG].clone(),
        },
        out_dir / f"rank{rank}.pt",
    )
    world.close()


@pytest.mark.parametrize("mode, phases", [("pbrl", ["tl", "frozen"]), ("sl", ["sl"])])
def test_other_modes_keep_the_ranks_in_step(tmp_path, mode, phases):
    """Teacher only (SL never gathers) and SL only (no teacher): no rank waits for another in vain."""
    spawn(synthetic_worker, tmp_path, mode)
    first, second = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(RANKS)]
    for key, value in first["rm"]["network"].items():
        assert torch.equal(value, second["rm"]["network"][key]) and not torch.equal(value, first["initial_rm"][key])
    assert [name for _, name in first["phase_history"]] == phases and first["phase_history"] == second["phase_history"]
    assert first["feedback_used"] + second["feedback_used"] == (SYNTHETIC_BUDGET if mode == "pbrl" else 0)
    assert bool(first["sl_batches"]) == (mode == "sl")


def test_shared_reward_model_gathers_labels_and_sl_pairs_from_both_ranks(tmp_path):
    spawn(synthetic_worker, tmp_path)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(RANKS)]
    first, second = ranks
    assert first["initial_rm"].keys() == second["initial_rm"].keys()
    for key in first["initial_rm"]:
        assert torch.equal(first["initial_rm"][key], second["initial_rm"][key]), "identical initial RM"
        assert not torch.equal(first["initial_rm"][key], first["rm"]["network"][key]), "the RM was trained"
    for key, value in first["rm"]["network"].items():
        assert torch.equal(value, second["rm"]["network"][key]), f"RM parameter {key} differs between ranks"
    for key, value in first["rm"]["normalizer"].items():
        assert torch.equal(value, second["rm"]["normalizer"][key]), f"normaliser {key} differs between ranks"
    every_reward = torch.cat([r["raw_rewards"] for r in ranks]).double()
    normalizer = first["rm"]["normalizer"]
    assert normalizer["count"] == every_reward.numel() == 220 * (4 + 5), "the normaliser counts every rank's r̂"
    assert torch.allclose(normalizer["mean"], every_reward.mean(), rtol=0, atol=1e-9)
    assert torch.allclose(normalizer["m2"] / normalizer["count"], every_reward.var(correction=0), rtol=1e-9, atol=0)

    # Budget: per-rank shares 18 + 12; together exactly the configured budget, never more.
    assert [r["feedback_budget"] for r in ranks] == [18, 12]
    assert [r["feedback_used"] for r in ranks] == [18, 12]
    assert sum(r["feedback_used"] for r in ranks) == SYNTHETIC_BUDGET
    assert first["phase_history"] == second["phase_history"], "the ranks change phase together"
    assert [name for _, name in first["phase_history"]][-1] == "sl"

    # Labels: the same labelled set on both ranks, every answered pair of both ranks in it.
    assert torch.equal(first["labels"], second["labels"])
    assert torch.equal(first["labelled_tags"], second["labelled_tags"])
    answered = SYNTHETIC_BUDGET - sum(r["skipped"] for r in ranks)
    assert len(first["labels"]) == answered and not (first["labels"] == LABEL_SKIP).any()
    tags = first["labelled_tags"]
    assert (tags == 0).sum() == 18 - first["skipped"] and (tags == 1).sum() == 12 - second["skipped"]

    # SL: every SL batch holds the two ranks' shares (4 + 3 pairs per member), rank 0's first.
    assert first["sl_batches"] and len(first["sl_batches"]) == len(second["sl_batches"]), "SL updates ran on both"
    expected_tags = torch.tensor([0.0] * 4 + [1.0] * 3).view(-1, 1, 1)
    for rank, local_rows in ((first, 4), (second, 3)):
        for rows, tags in rank["sl_batches"]:
            assert rows == local_rows and tags.shape[0] == SYNTHETIC_SL_BATCH
            assert torch.equal(tags, expected_tags.expand_as(tags))


def test_the_reference_sl_keeps_the_ranks_in_step(tmp_path):
    """The authors' SL (disagreement-chosen SL pairs, kept and shared with the teacher's set): each rank
    selects its share, the gathered pairs are the same on both ranks, and so are the RM and the labels."""
    spawn(synthetic_worker, tmp_path, "stl", "reference")
    first, second = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(RANKS)]
    for key, value in first["rm"]["network"].items():
        assert torch.equal(value, second["rm"]["network"][key]), f"RM parameter {key} differs between ranks"
    assert first["phase_history"] == second["phase_history"]
    tags = first["sl_pair_tags"]
    assert tags is not None and torch.equal(tags, second["sl_pair_tags"])
    assert len(tags) % SYNTHETIC_SL_BATCH == 0 and {0.0, 1.0} <= set(tags.tolist())  # both ranks' shares
    assert torch.equal(first["labels"], second["labels"])
    assert len(first["labels"]) == SYNTHETIC_BUDGET - first["skipped"] - second["skipped"] + len(tags)


# ---------------------------------------------------------------------- the real trainer
def tiny_cfg(**extra) -> TrainCfg:
    return resolve_config(TrainCfg(), {"preset": "tiny", "mode": "stl", "device": "cpu", **extra}, cuda_available=False)


def snapshot(trainer: Trainer) -> dict:
    return {
        "actor": {k: v.clone() for k, v in trainer.alg.actor.state_dict().items()},
        "critic": {k: v.clone() for k, v in trainer.alg.critic.state_dict().items()},
        "learning_rate": trainer.alg.learning_rate,
        "stl": trainer.stl.state_dict(include_recent_steps=False),
        "torch_rng": torch.get_rng_state(),
        "clock": dataclasses.asdict(trainer.clock),
    }


def trainer_worker(rank: int, port: int, run_dir: Path, out_dir: Path) -> None:
    world = join_world(rank, port)
    trainer = Trainer(tiny_cfg(), run_dir / f"asked-by-rank{rank}", verbose=False)
    start = snapshot(trainer)
    trainer.learn()
    trained = snapshot(trainer)
    dist.barrier()  # rank 0 has written the checkpoint
    cfg, state, _ = resume_config(trainer.run_dir, {"iterations": 3})
    resumed = Trainer(cfg, trainer.run_dir, resume_state=state, verbose=False)
    restored = snapshot(resumed)
    resumed.learn()
    torch.save(
        {
            "start": start,
            "trained": trained,
            "restored": restored,
            "final": snapshot(resumed),
            "run_dir": str(trainer.run_dir),
        },
        out_dir / f"rank{rank}.pt",
    )
    world.close()


@pytest.fixture(scope="module")
def two_rank_run(tmp_path_factory) -> tuple[list[dict], Path]:
    root = tmp_path_factory.mktemp("two_ranks")
    spawn(trainer_worker, root / "runs", root)
    ranks = [torch.load(root / f"rank{r}.pt", weights_only=True) for r in range(RANKS)]
    return ranks, Path(ranks[0]["run_dir"])


def assert_same_modules(a: dict, b: dict, what: str) -> None:
    for part in ("actor", "critic"):
        for key, value in a[part].items():
            assert torch.equal(value, b[part][key]), f"{what}: PPO {part} {key} differs between ranks"
    for key, value in a["stl"]["reward_model"]["network"].items():
        assert torch.equal(value, b["stl"]["reward_model"]["network"][key]), f"{what}: RM {key} differs between ranks"


class TestTwoRankTrainer:
    def test_ppo_and_reward_model_stay_identical(self, two_rank_run):
        (first, second), _ = two_rank_run
        for when in ("start", "trained", "final"):
            assert_same_modules(first[when], second[when], when)
        assert first["trained"]["learning_rate"] == second["trained"]["learning_rate"]
        changed = [k for k, v in first["start"]["actor"].items() if not torch.equal(v, first["trained"]["actor"][k])]
        assert changed, "PPO learned"
        assert not torch.equal(first["trained"]["torch_rng"], second["trained"]["torch_rng"]), "own randomness per rank"

    def test_feedback_budget_is_global(self, two_rank_run):
        (first, second), run_dir = two_rank_run
        used = [r["trained"]["stl"]["teacher"]["feedback_used"] for r in (first, second)]
        assert used == [4, 4], "the tiny preset's 8 labels, split over two ranks"
        labels = first["trained"]["stl"]["labelled"]["labels"]
        assert len(labels) == 8 and torch.equal(labels, second["trained"]["stl"]["labelled"]["labels"])
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        assert [r["iteration"] for r in rows] == [0, 1, 2], "rank 0 alone writes one line per iteration"
        assert rows[-1]["stl/feedback_used"] == 8 and rows[-1]["stl/feedback_budget"] == 8
        assert rows[-1]["env_steps"] == 3 * 8 * 8 * RANKS, "env steps of both ranks"

    def test_rank0_writes_a_checkpoint_holding_both_ranks(self, two_rank_run):
        (first, second), run_dir = two_rank_run
        assert sorted(p.name for p in run_dir.parent.iterdir()) == [run_dir.name], "one run folder, rank 0's"
        state = load_checkpoint(run_dir / "model_2.pt")
        assert state["processes"] == RANKS and len(state["other_ranks"]) == 1
        saved_success = state["other_ranks"][0]["stl"]["self_learning"]["success"]
        kept = second["trained"]["stl"]["self_learning"]["success"]
        assert torch.equal(saved_success["inputs"], kept["inputs"]), "rank 1's B_S is in the checkpoint"
        assert torch.equal(state["torch_rng"], first["trained"]["torch_rng"])

    def test_resume_restores_every_rank(self, two_rank_run):
        ranks, run_dir = two_rank_run
        for rank in ranks:
            trained, restored = rank["trained"], rank["restored"]
            assert restored["clock"]["iteration"] == 2
            assert torch.equal(restored["torch_rng"], trained["torch_rng"])
            for part in ("teacher", "labelled", "self_learning"):
                assert_equal_states(restored["stl"][part], trained["stl"][part], part)
            assert_equal_states(restored["stl"]["reward_model"], trained["stl"]["reward_model"], "reward_model")
            assert rank["final"]["clock"]["iteration"] == 3
            assert rank["final"]["stl"]["teacher"]["feedback_used"] == 4, "no new labels after the budget"
        with pytest.raises(CheckpointError, match="written by a run of 2 process"):
            Trainer(tiny_cfg(), run_dir, resume_state=load_checkpoint(run_dir), verbose=False)


def assert_equal_states(a, b, where: str) -> None:
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_equal_states(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for index, (x, y) in enumerate(zip(a, b)):
            assert_equal_states(x, y, f"{where}[{index}]")
    else:
        assert a == b or (a != a and b != b), where  # NaN == NaN here


# ------------------------------------------------------------------------------------ CLI
def go1_stl(*args: str, env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "go1_stl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def test_torchrun_launch_trains_and_exports(tmp_path, capfd):
    """`relaunch` = what `--gpus 2` runs (the plain torchrun command line), here with CPU processes."""
    argv = [
        "train",
        "--preset",
        "tiny",
        "--device",
        "cpu",
        "--target",
        "height20",
        "--log-root",
        str(tmp_path),
        "--run-name",
        "torchrun",
        "--quiet",
    ]
    assert relaunch(argv, RANKS) == 0, capfd.readouterr().err[-3000:]
    out = capfd.readouterr().out
    assert out.count("done: 2 iterations") == 1 and out.count("exported policy") == 1, out
    run_dir = next((tmp_path / "height20").glob("*_torchrun"))
    sidecar = json.loads((run_dir / "export" / "policy.json").read_text())
    assert sidecar["target"]["name"] == "height20" and (run_dir / "export" / "policy.onnx").stat().st_size > 0
    assert json.loads((run_dir / "config.json").read_text())["processes"] == RANKS


class TestBadInput:
    def test_gpus_without_gpus(self):
        proc = go1_stl("train", "--preset", "tiny", "--gpus", "2", env={"CUDA_VISIBLE_DEVICES": ""})
        assert proc.returncode == 2 and "--gpus 2: no CUDA GPU is visible here" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0, proc.stderr

    def test_gpus_under_torchrun(self):
        proc = go1_stl("train", "--gpus", "2", env={"WORLD_SIZE": "2"})
        assert proc.returncode == 2 and "leave it out when launching with torchrun" in proc.stderr, proc.stderr

    def test_resume_needs_the_same_number_of_processes(self, two_rank_run):
        _, run_dir = two_rank_run
        proc = go1_stl("train", "--resume", str(run_dir), "--iterations", "4")
        assert proc.returncode == 2, proc.stderr
        assert "written by a run of 2 process(es), this run has 1: resume it with --gpus 2" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0, proc.stderr

    def test_budget_that_cannot_split_over_the_processes(self):
        """As rank 0 of a 2-process torchrun launch sees it: refused before any process group starts."""
        proc = go1_stl(
            "train",
            "--preset",
            "tiny",
            "--device",
            "cpu",
            "--set",
            "feedback.queries_per_round=1",
            env={"WORLD_SIZE": "2", "RANK": "0", "LOCAL_RANK": "0"},
        )
        assert proc.returncode == 2, proc.stderr
        assert "feedback.queries_per_round = 1 with 2 training processes" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0, proc.stderr
