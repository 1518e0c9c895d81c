"""PEBBLE's unsupervised pre-training reward: k-NN state entropy, normalised by a running std.

r_int(s) = ||s - s_k||_2, the distance from s to its k-th nearest neighbour among all stored states
(Liu & Abbeel's particle estimator, as PEBBLE uses it with k = 5), divided by the running standard
deviation of the values seen so far (one estimator per seed).
"""

from __future__ import annotations

import torch


def knn_distance(obs: torch.Tensor, stored_obs: torch.Tensor, k: int) -> torch.Tensor:
    """Distance to the k-th nearest stored state. Shapes: obs (S, B, D), stored_obs (S, N, D) -> (S, B).

    `obs` is drawn from `stored_obs`, so its zero self-distance is skipped (the (k+1)-th smallest).
    """
    if stored_obs.shape[1] < k + 1:
        raise ValueError(f"need at least k + 1 = {k + 1} stored states, have {stored_obs.shape[1]}")
    dists = torch.cdist(obs, stored_obs)
    return torch.topk(dists, k + 1, dim=-1, largest=False).values[..., -1]


class RunningMeanStd:
    """Per-seed running mean / variance (parallel-update formula of Chan et al.). Shapes: (S,)."""

    def __init__(self, num_seeds: int, device: torch.device) -> None:
        self.mean = torch.zeros(num_seeds, device=device)
        self.var = torch.ones(num_seeds, device=device)
        self.count = torch.full((num_seeds,), 1e-4, device=device)

    def update(self, values: torch.Tensor) -> None:
        """values: (S, B)."""
        batch_mean = values.mean(dim=1)
        batch_var = values.var(dim=1, unbiased=False)
        batch_count = values.shape[1]
        delta = batch_mean - self.mean
        total = self.count + batch_count
        self.mean = self.mean + delta * batch_count / total
        m2 = self.var * self.count + batch_var * batch_count + delta.square() * self.count * batch_count / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> torch.Tensor:
        return self.var.sqrt()

    def state_dict(self) -> dict:
        return {"mean": self.mean.cpu(), "var": self.var.cpu(), "count": self.count.cpu()}

    def load_state_dict(self, state: dict) -> None:
        device = self.mean.device
        self.mean, self.var, self.count = (state[k].to(device) for k in ("mean", "var", "count"))
