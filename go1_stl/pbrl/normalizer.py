"""Running statistics of the reward model's output, for the policy's use of r̂."""

from __future__ import annotations

import torch

NORMALIZATIONS = ("none", "scale", "standardize")
"""none: r̂ as is; scale: r̂ / std (keeps the sign, so a survival incentive is not flipped);
standardize: (r̂ - mean) / std."""


class RunningMeanStd:
    """Mean and variance over every value seen so far (parallel Welford merge, float64).

    All state lives on `device`; `update` and `normalize` never synchronise with the host.
    """

    def __init__(self, device: torch.device, epsilon: float) -> None:
        self.epsilon = epsilon
        self.count = torch.zeros((), dtype=torch.float64, device=device)
        self.mean = torch.zeros((), dtype=torch.float64, device=device)
        self.m2 = torch.zeros((), dtype=torch.float64, device=device)

    @property
    def var(self) -> torch.Tensor:
        """Population variance; 1 before any value was seen."""
        return torch.where(self.count > 0, self.m2 / self.count.clamp(min=1.0), torch.ones_like(self.m2))

    def update(self, values: torch.Tensor) -> None:
        """Merge a batch of values (any shape) into the statistics."""
        batch = values.detach().to(torch.float64).reshape(-1)
        batch_count = float(batch.numel())  # a Python scalar: no host-to-device copy
        batch_mean = batch.mean()
        batch_m2 = (batch - batch_mean).square().sum()
        total = self.count + batch_count
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * batch_count / total
        self.m2 = self.m2 + batch_m2 + delta.square() * self.count * batch_count / total
        self.count = total

    def normalize(self, values: torch.Tensor, normalization: str) -> torch.Tensor:
        """`values` normalised as `normalization` (one of NORMALIZATIONS) says, in their dtype."""
        if normalization == "none":
            return values
        std = torch.sqrt(self.var + self.epsilon).to(values.dtype)
        if normalization == "scale":
            return values / std
        return (values - self.mean.to(values.dtype)) / std

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"count": self.count.clone(), "mean": self.mean.clone(), "m2": self.m2.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        device = self.count.device
        self.count = state["count"].to(device=device, dtype=torch.float64).clone()
        self.mean = state["mean"].to(device=device, dtype=torch.float64).clone()
        self.m2 = state["m2"].to(device=device, dtype=torch.float64).clone()
