"""Training end to end on the tiny preset: every mode trains, checkpoints, resumes and exports; the
ONNX export equals the torch actor; eval writes its metrics; bad input gives one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import onnxruntime as ort
import pytest
import torch
from tensordict import TensorDict

from go1_stl.commands.train import recent_fall_rate
from go1_stl.evaluate import falls_by_heading
from go1_stl.train.checkpoint import CheckpointError, load_checkpoint
from go1_stl.train.config import MODES, TrainCfg, TrainConfigError, resolve_config
from go1_stl.train.trainer import Trainer, actor_from_checkpoint, resume_config


def tiny_cfg(mode: str, **extra) -> TrainCfg:
    return resolve_config(TrainCfg(), {"preset": "tiny", "mode": mode, "device": "cpu", **extra}, cuda_available=False)


@pytest.mark.parametrize("mode", [m for m in MODES if m != "stl"])
def test_each_mode_trains_and_checkpoints(mode, tmp_path):
    trainer = Trainer(tiny_cfg(mode), tmp_path, verbose=False)
    clock = trainer.learn()
    assert clock.iteration == 2
    state = load_checkpoint(tmp_path)
    assert state["iteration"] == 2 and state["config"]["mode"] == mode
    assert (state["stl"] is None) == (mode == "oracle")
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(np.isfinite(r["corner_error_cm"]) for r in rows)


def test_stl_run_spends_feedback_and_resumes(stl_run):
    state = load_checkpoint(stl_run)
    stl_state = state["stl"]
    assert stl_state["teacher"]["feedback_used"] == 8, "the tiny preset's whole budget is spent in 2 iterations"
    cfg, state, run_dir = resume_config(stl_run, {"iterations": 3})
    trainer = Trainer(cfg, run_dir, resume_state=state, verbose=False)
    assert trainer.clock.iteration == 2
    assert trainer.stl.teacher.feedback_used == 8
    before = {k: v.clone() for k, v in trainer.alg.get_policy().state_dict().items()}
    trainer.learn()
    assert trainer.clock.iteration == 3
    assert trainer.stl.teacher.feedback_used == 8, "the budget is global over the resumed run"
    after = trainer.alg.get_policy().state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before), "PPO kept learning after the resume"
    assert load_checkpoint(stl_run)["iteration"] == 3


def test_stl_records_a_fall_as_a_failed_trajectory_and_a_time_out_not(tmp_path):
    trainer = Trainer(tiny_cfg("stl", **{"feedback.sl_falls_are_failures": True}), tmp_path, verbose=False)
    env, ring = trainer.env, trainer.stl.ring
    env.terminated.zero_(), env.time_outs.zero_()
    env.terminated[0], env.time_outs[1] = True, True
    torch.logical_or(env.terminated, env.time_outs, out=env.reset_buf)
    trainer._style_reward(torch.zeros(env.num_envs, env.num_actions))
    row = (ring.total_steps - 1) % ring.steps_per_env
    assert ring.done[row, :2].tolist() == [True, True]
    assert ring.failed[row].tolist() == [True] + [False] * (env.num_envs - 1)


def test_onnx_export_matches_torch_actor(stl_run):
    state = load_checkpoint(stl_run / "model_2.pt")  # the export was made at iteration 2
    actor = actor_from_checkpoint(state)
    session = ort.InferenceSession(str(stl_run / "export" / "policy.onnx"), providers=["CPUExecutionProvider"])
    obs = torch.randn(100, 45, generator=torch.Generator().manual_seed(0))

    with torch.no_grad():
        expected = actor(TensorDict({"policy": obs}, batch_size=[100])).numpy()
    got = np.concatenate([session.run(["actions"], {"obs": o[None].numpy()})[0] for o in obs])
    assert np.abs(got - expected).max() <= 1e-5
    sidecar = json.loads((stl_run / "export" / "policy.json").read_text())
    assert sidecar["target"]["name"] == "slope30" and sidecar["run"]["mode"] == "stl"


def _go1_stl(*args: str, timeout_s: int = 600) -> subprocess.CompletedProcess:
    """`go1-stl ARGS` in a subprocess; asserts it succeeded."""
    done = subprocess.run(
        [sys.executable, "-m", "go1_stl", *args], capture_output=True, text=True, timeout=timeout_s, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def test_cli_train_export_eval(tmp_path):
    """The commands a user runs, in subprocesses: train (tiny), export, eval."""
    _go1_stl(
        "train", "--target", "height20", "--preset", "tiny", "--device", "cpu", "--log-root", str(tmp_path),
        "--run-name", "cli", "--quiet", "--no-export",
    )  # fmt: skip
    run_dir = next((tmp_path / "height20").glob("*_cli"))
    _go1_stl("export", str(run_dir), timeout_s=300)
    short_eval = ("--episodes", "2", "--episode-length-s", "0.5", "--device", "cpu")
    _go1_stl("eval", str(run_dir), *short_eval, "--mujoco")
    result = json.loads((run_dir / "eval" / "eval.json").read_text())
    for section in ("batched_env", "c_mujoco"):
        for key in ("corner_error_cm", "height_error_cm", "pitch_error_deg", "lin_vel_error_m_s"):
            assert np.isfinite(result[section][key])
    assert (run_dir / "eval" / "posture.png").stat().st_size > 10_000
    _go1_stl("eval", str(run_dir), *short_eval, "--mirror")
    result = json.loads((run_dir / "eval-mirror" / "eval.json").read_text())
    assert result["config"]["mirror"] is True and np.isfinite(result["batched_env"]["corner_error_cm"])


class TestBadInput:
    @pytest.mark.parametrize(
        "args, message",
        [
            (["--target", "moon"], "accepted targets are height20, slope30, custom"),
            (["--mode", "magic"], "accepted modes are stl, pbrl, sl, oracle"),
            (["--target", "custom", "--height-m", "0.6"], "out of the Go1's reach"),
            # hips within leg length, but no static stance inside the joint ranges (deploy stands up into it)
            (["--target", "custom", "--height-m", "0.3", "--pitch-deg", "-20", "--slope-deg", "30"], "RR_calf_joint"),
            (["--set", "ppo.learnin_rate=1"], "unknown config key 'ppo.learnin_rate'"),
            (["--resume", "/nonexistent/run"], "checkpoint not found"),
        ],
    )
    def test_one_line_errors(self, args, message):
        proc = subprocess.run(
            [sys.executable, "-m", "go1_stl", "train", *args], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr

    def test_corrupted_checkpoint(self, tmp_path):
        bad = tmp_path / "model_5.pt"
        bad.write_bytes(b"not a checkpoint")
        with pytest.raises(CheckpointError, match="corrupted"):
            load_checkpoint(tmp_path)

    def test_incompatible_config_version(self, stl_run, tmp_path):
        state = torch.load(sorted(stl_run.glob("model_*.pt"))[0], weights_only=True)
        state["config"]["version"] = 99
        torch.save(state, tmp_path / "model_1.pt")
        with pytest.raises(TrainConfigError, match="incompatible"):
            resume_config(tmp_path, {})


def test_falls_are_counted_by_the_heading_each_episode_started_with():
    yaw = torch.tensor([0.0, 30.0, -44.0, 90.0, -90.0, 180.0, -170.0, 140.0])
    fell = torch.tensor([False, True, False, True, False, True, True, False])
    sectors = falls_by_heading(yaw, fell)
    assert {k: v["episodes"] for k, v in sectors.items()} == {
        "uphill": 3,
        "across, uphill on the right": 1,
        "across, uphill on the left": 1,
        "downhill": 3,
    }
    assert sectors["uphill"]["fall_rate"] == pytest.approx(1 / 3) and sectors["downhill"]["fall_rate"] == pytest.approx(
        2 / 3
    )


def test_the_closing_line_reports_the_fall_rate_of_recent_episodes():
    none_ended = {"episodes": 0.0, "fall_rate": float("nan")}
    assert recent_fall_rate([none_ended] * 12) == "no episode ended in the last 10 iterations"
    rows = [{"episodes": 4.0, "fall_rate": 0.25}] + [none_ended] * 8 + [{"episodes": 6.0, "fall_rate": 0.5}, none_ended]
    assert recent_fall_rate(rows) == "fall rate 0.50 over the last 10 iterations' 6 episodes", (
        "the first row is 11 back"
    )
    assert recent_fall_rate(rows[:-1]) == "fall rate 0.40 over the last 10 iterations' 10 episodes"
