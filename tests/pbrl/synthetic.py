"""A synthetic task with a known per-step reward, for the pbrl tests (torch only, CPU-generated so
every device sees the same data).

Each trajectory has a latent mean state μ ~ N(0, I); its steps are x_t = μ + noise · ε_t. The true
per-step reward is r(x) = tanh(0.5 w · x) with a fixed unit vector w, so segment returns differ mostly
between trajectories, as they do between policies of different quality.
"""

from __future__ import annotations

import torch

INPUT_DIM = 6


def true_reward(inputs: torch.Tensor) -> torch.Tensor:
    """r(x) (...) for inputs (..., INPUT_DIM)."""
    weights = torch.tensor([0.6, -0.5, 0.4, 0.3, -0.3, 0.2], dtype=inputs.dtype, device=inputs.device)
    return torch.tanh(0.5 * inputs @ (weights / weights.norm()))


def random_segments(count: int, horizon: int, seed: int, noise: float = 0.3) -> torch.Tensor:
    """`count` independent segments (count, H, INPUT_DIM), one latent trajectory each."""
    generator = torch.Generator().manual_seed(seed)
    means = torch.randn(count, 1, INPUT_DIM, generator=generator)
    return means + noise * torch.randn(count, horizon, INPUT_DIM, generator=generator)


class SyntheticTask:
    """N envs stepping together; each trajectory lasts a random length in [min_length, max_length]."""

    def __init__(
        self,
        num_envs: int,
        seed: int,
        device: torch.device | str = "cpu",
        min_length: int = 20,
        max_length: int = 60,
        noise: float = 0.3,
    ) -> None:
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.min_length, self.max_length, self.noise = min_length, max_length, noise
        self.generator = torch.Generator().manual_seed(seed)
        self.means = torch.randn(num_envs, INPUT_DIM, generator=self.generator)
        self.remaining = self._lengths(num_envs)

    def _lengths(self, count: int) -> torch.Tensor:
        return torch.randint(self.min_length, self.max_length + 1, (count,), generator=self.generator)

    def step(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(rm_input (N, D), teacher_reward (N,), fitness (N,), done (N,)) on the task's device; the
        teacher reward and the fitness are both the true reward."""
        inputs = self.means + self.noise * torch.randn(self.num_envs, INPUT_DIM, generator=self.generator)
        reward = true_reward(inputs)
        self.remaining -= 1
        done = self.remaining == 0
        new_means = torch.randn(self.num_envs, INPUT_DIM, generator=self.generator)
        self.means = torch.where(done.unsqueeze(1), new_means, self.means)
        self.remaining = torch.where(done, self._lengths(self.num_envs), self.remaining)
        return tuple(t.to(self.device) for t in (inputs, reward, reward.clone(), done))


def ranking_accuracy(model, seg0: torch.Tensor, seg1: torch.Tensor) -> float:
    """Fraction of pairs whose order by the model's ensemble-mean return matches the true return order."""
    true_order = true_reward(seg1).sum(-1) > true_reward(seg0).sum(-1)
    predicted = model.predict(seg1).sum(-1) > model.predict(seg0).sum(-1)
    return float((true_order == predicted).float().mean())
