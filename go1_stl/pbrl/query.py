"""Query selection: which candidate segment pairs the teacher is asked about.

Candidates are k × batch uniformly sampled pairs; a scheme scores them and keeps the top `batch`:
- uniform: no scoring, the first `batch` candidates (already uniform; only `batch` are sampled);
- disagreement: the std over ensemble members of P[σ¹ ≻ σ⁰] (PEBBLE);
- entropy: the members' mean binary entropy of P[σ¹ ≻ σ⁰] (most uncertain pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from go1_stl.pbrl.reward_model import RewardModel

SCHEMES = ("uniform", "disagreement", "entropy")


@dataclass(frozen=True)
class QueryCfg:
    scheme: str = "disagreement"
    """One of SCHEMES."""
    batch_size: int = 128
    """Queries asked per TL round (fewer when the remaining budget is smaller)."""
    candidate_multiplier: int = 10
    """k: candidates = k × batch_size for the scoring schemes."""
    first_round_scheme: str | None = None
    """The scheme of the rounds before any pair is labelled (PEBBLE: "uniform", the untrained ensemble's
    disagreement being noise); None: `scheme` throughout."""

    def __post_init__(self) -> None:
        for name in ("scheme", "first_round_scheme"):
            value = getattr(self, name)
            if value not in SCHEMES and not (name == "first_round_scheme" and value is None):
                raise ValueError(f"{name} must be one of {list(SCHEMES)}, got {value!r}")
        for name in ("batch_size", "candidate_multiplier"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")

    def num_candidates(self, num_queries: int, scheme: str | None = None) -> int:
        """Candidate pairs to sample for `num_queries` queries under `scheme` (default: `self.scheme`)."""
        return num_queries if (scheme or self.scheme) == "uniform" else num_queries * self.candidate_multiplier


def disagreement_scores(model: RewardModel, seg0: torch.Tensor, seg1: torch.Tensor) -> torch.Tensor:
    """Std over members of P[σ¹ ≻ σ⁰] for pairs (B, H, D) -> (B,)."""
    return model.preference_probability(seg0, seg1).std(dim=0, correction=0)


def entropy_scores(model: RewardModel, seg0: torch.Tensor, seg1: torch.Tensor) -> torch.Tensor:
    """Members' mean entropy (nats) of the Bradley-Terry prediction for pairs (B, H, D) -> (B,)."""
    with torch.no_grad():
        log_p = torch.log_softmax(model.preference_logits(seg0, seg1), dim=-1)
    return -(log_p.exp() * log_p).sum(dim=-1).mean(dim=0)


def select_queries(
    scheme: str, model: RewardModel, seg0: torch.Tensor, seg1: torch.Tensor, num_queries: int
) -> torch.Tensor:
    """Indices (num_queries,) of the candidate pairs seg0/seg1 (C, H, D) to ask, best first."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {list(SCHEMES)}, got {scheme!r}")
    num_candidates = seg0.shape[0]
    if not 0 < num_queries <= num_candidates:
        raise ValueError(f"num_queries must be in [1, {num_candidates}] (the candidates), got {num_queries}")
    if scheme == "uniform":
        return torch.arange(num_queries, device=seg0.device)
    scores = (disagreement_scores if scheme == "disagreement" else entropy_scores)(model, seg0, seg1)
    return torch.topk(scores, num_queries).indices
