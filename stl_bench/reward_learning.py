"""One seed's reward learner: the STL-PbRL core's facade (`go1_stl.pbrl.STLPbRL`, or a method's subclass
of it from `stl_bench.methods`) configured from a benchmark run. This is the only module that knows the
core's configuration fields."""

from __future__ import annotations

from typing import Any

import torch

from stl_bench.algorithms import algorithm_spec
from stl_bench.config import RunConfig


def core_config(cfg: RunConfig, seed: int) -> Any:
    """The `STLPbRLCfg` of one seed of a resolved run (B-Pref's reward-model settings)."""
    from go1_stl.pbrl import (
        BufferCfg,
        QueryCfg,
        RewardModelCfg,
        ScheduleCfg,
        SelfLearningCfg,
        STLPbRLCfg,
        TeacherCfg,
    )

    algo = algorithm_spec(cfg.algo)
    rl, stl, method = cfg.reward_learning, cfg.stl, cfg.method
    start = cfg.seed_steps + cfg.unsupervised_steps
    segments = stl.segments_per_trajectory if stl.segments_per_trajectory > 0 else cfg.episode_steps // rl.segment_steps
    # QPA: one reward model, uniform queries from only the most recent episodes, its own epoch count.
    qpa = algo.family == "qpa"
    return STLPbRLCfg(
        mode=algo.stl_mode,
        reward_model=RewardModelCfg(
            ensemble_size=method.qpa_ensemble_size if qpa else rl.ensemble_size,
            hidden_dims=(rl.reward_hidden_dim,) * rl.reward_hidden_depth,
            learning_rate=rl.reward_lr,
            train_batch_size=128,
            tl_epochs=method.qpa_epochs if qpa else rl.reward_epochs,
            early_stop_accuracy=0.97,
        ),
        teacher=TeacherCfg(
            feedback_budget=cfg.feedback if algo.stl_mode != "sl" else 0,
            beta=stl.teacher_beta,
            gamma=stl.teacher_gamma,
            mistake_probability=cfg.mistake,
            skip_threshold=None if stl.teacher_skip_threshold < 0 else stl.teacher_skip_threshold,
            equal_threshold=stl.teacher_equal_threshold,
        ),
        # B-Pref's PEBBLE code (and SURF, MRN, RIME on it) asks its first round uniformly: before any
        # label the ensemble's disagreement is noise.
        query=QueryCfg(
            scheme="uniform" if qpa else rl.selection, batch_size=rl.queries_per_round, candidate_multiplier=rl.candidate_factor,
            first_round_scheme="uniform",
        ),
        buffer=BufferCfg(
            segment_length=rl.segment_steps,
            trajectories_per_env=method.qpa_recent_episodes if qpa else stl.recent_trajectories,
            max_episode_steps=cfg.episode_steps,
        ),
        self_learning=SelfLearningCfg(
            fitness_reduction=stl.fitness_reduction,
            delta_mode=stl.delta_mode,
            delta=stl.delta,
            delta_quantile=stl.delta_quantile,
            fitness_history=stl.fitness_history,
            success_capacity=max(5000, stl.min_success_segments),
            failure_capacity=5000,
            segments_per_trajectory=segments,
            min_success_segments=stl.min_success_segments,
            batch_size=stl.sl_batch_size,
            gradient_steps=stl.sl_gradient_steps if stl.sl_gradient_steps > 0 else rl.reward_epochs,
        ),
        schedule=ScheduleCfg(
            tl_interval_steps=rl.query_every_steps,
            tl_start_step=start,
            sl_interval_steps=rl.self_learning_every_steps,
            sl_start_step=start,
        ),
        seed=seed,
    )


class SeedRewardLearner:
    """Reward model, scripted teacher and self-learning module of one seed (one environment)."""

    def __init__(self, cfg: RunConfig, input_dim: int, seed: int, device: torch.device) -> None:
        from stl_bench.methods import build_core

        self.core = build_core(cfg, core_config(cfg, seed), input_dim, device)

    def record(self, rm_input: torch.Tensor, teacher_reward: torch.Tensor, fitness: torch.Tensor, done: torch.Tensor) -> None:
        """One step: rm_input (1, D), teacher_reward (1,), fitness (1,), done (1,) bool."""
        self.core.record(rm_input, teacher_reward, fitness, done)

    def maybe_update(self, step: int) -> bool:
        """Run the core's TL round / SL update due at `step`; True when one ran (the model may have changed)."""
        self.last_update = self.core.maybe_update(step)
        return bool(self.last_update)

    def reward(self, rm_input: torch.Tensor) -> torch.Tensor:
        """r̂ (...) of rm_input (..., D), for storing a new transition."""
        return self.core.reward(rm_input)

    def relabel(self, rm_input: torch.Tensor) -> torch.Tensor:
        """r̂ (...) of stored inputs, after a reward-model update."""
        return self.core.relabel(rm_input)

    @property
    def phase(self) -> str:
        return self.core.phase

    @property
    def phase_history(self) -> list[tuple[int, str]]:
        return list(self.core.phase_history)

    @property
    def feedback_used(self) -> int:
        return int(self.core.teacher.feedback_used)

    @property
    def feedback_remaining(self) -> int:
        return int(self.core.teacher.feedback_remaining)

    def metrics(self) -> dict[str, Any]:
        return {**self.core.metrics(), "phase_name": self.core.phase}

    def state_dict(self) -> dict:
        return self.core.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.core.load_state_dict(state)
