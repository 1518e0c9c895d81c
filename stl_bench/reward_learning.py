"""One seed's reward learner: the STL-PbRL core's facade (`go1_stl.pbrl.STLPbRL`) configured from a
benchmark run. This is the only module that knows the core's configuration fields."""

from __future__ import annotations

from typing import Any

import torch

from stl_bench.config import RunConfig


class SeedRewardLearner:
    """Reward model, scripted teacher and self-learning module of one seed (one environment)."""

    def __init__(self, cfg: RunConfig, input_dim: int, seed: int, device: torch.device) -> None:
        from go1_stl.pbrl import STLPbRL

        self.core = STLPbRL(core_config(cfg, seed), input_dim=input_dim, num_envs=1, device=device)

    def record(self, rm_input: torch.Tensor, teacher_reward: torch.Tensor, fitness: torch.Tensor, done: torch.Tensor) -> None:
        self.core.record(rm_input, teacher_reward, fitness, done)

    def maybe_update(self, step: int) -> bool:
        """Run the core's updates due at `step`; True when the reward model changed."""
        info = self.core.maybe_update(step)
        return bool(info)

    def reward(self, rm_input: torch.Tensor) -> torch.Tensor:
        return self.core.reward(rm_input)

    @property
    def feedback_used(self) -> int:
        return int(self.core.metrics()["feedback_used"])

    def metrics(self) -> dict[str, Any]:
        return dict(self.core.metrics())

    def state_dict(self) -> dict:
        return self.core.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.core.load_state_dict(state)


def core_config(cfg: RunConfig, seed: int) -> Any:
    raise NotImplementedError("written once go1_stl.pbrl exports STLPbRLCfg")
