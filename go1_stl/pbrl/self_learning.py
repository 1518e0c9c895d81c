"""The self-learning module (section 3.1, Algorithm 1, Eq. 9).

Finished trajectories are scored by their fitness F(τ) = Σ_t f(s_t, a_t) ("sum", Eq. 6) or its
per-step mean ("mean"); those with F(τ) ≥ δ (> δ for "quantile") give segments to the advantageous
store B_S, the others to the disadvantageous store B_F. δ is either
- "fixed": cfg.delta, or
- "quantile": the cfg.delta_quantile quantile of the F of the last cfg.fitness_history trajectories
  that finished before the ones being classified (so a trajectory is advantageous when it is in about
  the top 1 − q of the recent ones, whatever the fitness scale; it is never compared with itself).
  Advantageous here means strictly above δ: on Meta-world most early episodes never move the object, so
  their F ties at one value, which is then δ itself; "F ≥ δ" would put that tie, most of the history,
  into B_S, and SL would teach that leaving the object alone beats moving it. Until one trajectory has
  finished there is nothing to compare with: the first ones go to neither store (their F starts the
  history).
A trajectory recorded as failed (a fall: `record(..., failed=)`) goes to B_F whatever its F — our
addition for tasks that can end early: a mean fitness would otherwise rank a good stance that ended
in a fall with the ones that held.
Two more split rules are those of the authors' public code: "success" (whole trajectories by the
task's success flag, `record(..., succeeded=)`: B_S when some step succeeded; their Meta-world code) and
"segment" (every segment on its own by its mean per-step fitness against two thresholds; their
DMControl code).

The SL update minimises Eq. 9 on pairs σ⁰ ~ B_S, σ¹ ~ B_F. `pair_selection` "random" (ours): every
gradient step draws fresh pairs, each member its own batch. "disagreement" (the authors' code): every
update draws candidate pairs, keeps those the members disagree on most, adds them to a growing set of
SL pairs (FIFO) and trains on the whole set as a teacher round trains on the labelled pairs (epochs
with early stop); with `share_with_teacher` the facade adds them to the teacher's labelled pairs too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from go1_stl.pbrl.buffers import LabelledPairs, SegmentStore, TrajectoryRing
from go1_stl.pbrl.query import select_queries
from go1_stl.pbrl.reward_model import LABEL_SIGMA0, ExtraLoss, RewardModel, preference_loss

FITNESS_REDUCTIONS = ("sum", "mean")
DELTA_MODES = ("fixed", "quantile", "success", "segment")
PAIR_SELECTIONS = ("random", "disagreement")

Gather = Callable[[torch.Tensor], torch.Tensor]
"""Concatenates a tensor along dim 0 over all ranks (identity on one process)."""


@dataclass(frozen=True)
class SelfLearningCfg:
    fitness_reduction: str = "sum"
    """F(τ) from f: "sum" (Eq. 6) or "mean" (per step; use it when early termination would make a
    short trajectory's sum of negative f look good)."""
    delta_mode: str = "quantile"
    """One of DELTA_MODES: "fixed" and "quantile" compare F(τ) with δ; "success" splits trajectories by
    the recorded success flag; "segment" splits segments by their mean per-step f."""
    delta: float = 0.0
    """δ for delta_mode "fixed"."""
    delta_quantile: float = 0.8
    """q for delta_mode "quantile"."""
    fitness_history: int = 1000
    """Recent trajectories whose F the quantile is taken over."""
    segment_success_fitness: float = 0.95
    """delta_mode "segment": a segment whose mean per-step f is above this goes to B_S."""
    segment_failure_fitness: float = 0.80
    """delta_mode "segment": a segment whose mean per-step f is at most this goes to B_F (neither store
    between the two)."""
    success_capacity: int = 5000
    """Segments kept in B_S (FIFO)."""
    failure_capacity: int = 5000
    """Segments kept in B_F (FIFO)."""
    segments_per_trajectory: int = 4
    """Random H-step segments taken from each finished trajectory."""
    min_success_segments: int = 256
    """B_S must hold this many segments before SL starts (the TL → TL+SL switch)."""
    batch_size: int = 128
    """SL pairs per member per gradient step ("random"), or pairs selected per update ("disagreement")."""
    gradient_steps: int = 1
    """Gradient steps per SL update ("random"; "disagreement" trains like a teacher round)."""
    pair_selection: str = "random"
    """One of PAIR_SELECTIONS (see the module docstring)."""
    candidate_multiplier: int = 10
    """"disagreement": candidate pairs drawn per update = this × batch_size."""
    pair_capacity: int = 5000
    """"disagreement": SL pairs kept in the set it trains on (FIFO)."""
    share_with_teacher: bool = False
    """"disagreement": the selected SL pairs join the teacher's labelled pairs as well, so later teacher
    rounds train on them too."""
    teacher_anchor_weight: float = 0.0
    """Adds this times Eq. 2 on batch_size of the teacher-labelled pairs to every SL step (not in the
    paper: 0 is its SL, which leaves the labelled pairs alone once the budget is spent)."""
    harvest_interval_steps: int = 50
    """Recorded steps between classifications of finished trajectories (done inside maybe_update)."""

    def __post_init__(self) -> None:
        if self.fitness_reduction not in FITNESS_REDUCTIONS:
            raise ValueError(
                f"fitness_reduction must be one of {list(FITNESS_REDUCTIONS)}, got {self.fitness_reduction!r}"
            )
        if self.delta_mode not in DELTA_MODES:
            raise ValueError(f"delta_mode must be one of {list(DELTA_MODES)}, got {self.delta_mode!r}")
        if self.pair_selection not in PAIR_SELECTIONS:
            raise ValueError(f"pair_selection must be one of {list(PAIR_SELECTIONS)}, got {self.pair_selection!r}")
        if self.share_with_teacher and self.pair_selection != "disagreement":
            raise ValueError('share_with_teacher needs pair_selection "disagreement" (the pairs it keeps)')
        if self.segment_failure_fitness > self.segment_success_fitness:
            raise ValueError(
                f"segment_failure_fitness ({self.segment_failure_fitness}) must be <= segment_success_fitness "
                f"({self.segment_success_fitness})"
            )
        if self.teacher_anchor_weight < 0.0:
            raise ValueError(f"teacher_anchor_weight must be >= 0, got {self.teacher_anchor_weight}")
        if not 0.0 <= self.delta_quantile <= 1.0:
            raise ValueError(f"delta_quantile must be in [0, 1], got {self.delta_quantile}")
        for name in (
            "fitness_history", "success_capacity", "failure_capacity", "segments_per_trajectory",
            "min_success_segments", "batch_size", "gradient_steps", "harvest_interval_steps", "candidate_multiplier",
            "pair_capacity",
        ):  # fmt: skip
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.min_success_segments > self.success_capacity:
            raise ValueError(
                f"min_success_segments ({self.min_success_segments}) must be <= success_capacity "
                f"({self.success_capacity})"
            )


def trajectory_fitness(fitness_sum: torch.Tensor, length: torch.Tensor, reduction: str) -> torch.Tensor:
    """F(τ) (K,) from Σf (K,) and trajectory lengths (K,)."""
    if reduction == "sum":
        return fitness_sum
    if reduction == "mean":
        return fitness_sum / length.clamp(min=1).to(fitness_sum.dtype)
    raise ValueError(f"reduction must be one of {list(FITNESS_REDUCTIONS)}, got {reduction!r}")


_NO_COUNTS = {"trajectories": 0, "success_trajectories": 0, "failed_trajectories": 0, "too_short_trajectories": 0}


class SelfLearning:
    """B_S / B_F, the δ rule, and the SL update of a RewardModel."""

    def __init__(self, cfg: SelfLearningCfg, horizon: int, input_dim: int, device: torch.device, seed: int = 0) -> None:
        self.cfg = cfg
        self.horizon = horizon
        self.success = SegmentStore(cfg.success_capacity, horizon, input_dim, device)
        self.failure = SegmentStore(cfg.failure_capacity, horizon, input_dim, device)
        self.generator = torch.Generator().manual_seed(seed)
        self.recent_fitness = torch.zeros(cfg.fitness_history, device=device)
        self.recent_count = 0
        self.delta = float(cfg.delta) if cfg.delta_mode == "fixed" else float("nan")
        """The δ of the last classification."""
        self.harvested_until = 0
        """Global step index up to which finished trajectories have been classified."""
        self.counts = dict(_NO_COUNTS)
        self.pairs = (
            LabelledPairs(cfg.pair_capacity, horizon, input_dim, device)
            if cfg.pair_selection == "disagreement"
            else None
        )
        """The "disagreement" rule's SL pairs (σ⁰ from B_S, σ¹ from B_F, label σ⁰ ≻ σ¹); None for "random"."""
        self._new_agreement = torch.tensor(float("nan"))

    @property
    def ready(self) -> bool:
        """B_S holds min_success_segments (the phase rule) and B_F is not empty."""
        return len(self.success) >= self.cfg.min_success_segments and len(self.failure) > 0

    def threshold(self, new_fitness: torch.Tensor) -> float:
        """δ for classifying trajectories with fitness `new_fitness` (K,): cfg.delta, or the quantile of the
        history before them (NaN while it is empty); then records them in the history."""
        window = self.cfg.fitness_history
        if self.cfg.delta_mode == "fixed":
            delta = float(self.cfg.delta)
        elif self.recent_count == 0:
            delta = float("nan")
        else:
            history = self.recent_fitness[: min(self.recent_count, window)]
            delta = float(torch.quantile(history, self.cfg.delta_quantile))
        kept = new_fitness[-window:]
        slots = (self.recent_count + torch.arange(kept.numel(), device=kept.device)) % window
        self.recent_fitness[slots] = kept.to(self.recent_fitness.dtype)
        self.recent_count += kept.numel()
        return delta

    def harvest(self, ring: TrajectoryRing) -> None:
        """Classify the trajectories that finished since the last harvest into B_S / B_F."""
        finished = ring.finished_trajectories(self.harvested_until)
        self.harvested_until = ring.total_steps
        if len(finished) == 0:
            return
        fitness = trajectory_fitness(finished.fitness_sum, finished.length, self.cfg.fitness_reduction)
        self.delta = self.threshold(fitness)
        segments, owner = ring.trajectory_segments(
            finished, self.horizon, self.cfg.segments_per_trajectory, self.generator
        )
        failed = finished.failed[owner]
        if self.cfg.delta_mode == "segment":
            mean_fitness = segments.fitness.mean(dim=-1)
            advantageous = (mean_fitness > self.cfg.segment_success_fitness) & ~failed
            disadvantageous = (mean_fitness <= self.cfg.segment_failure_fitness) | failed
            succeeded = torch.zeros_like(finished.failed).index_fill_(0, owner[advantageous], True)
        else:
            if self.cfg.delta_mode == "success":
                succeeded = finished.succeeded & ~finished.failed
            elif self.cfg.delta_mode == "quantile":
                succeeded = (fitness > self.delta) & ~finished.failed  # False while δ is NaN
            else:
                succeeded = (fitness >= self.delta) & ~finished.failed
            # Without a δ only a failed trajectory can be classified (B_F); the others go to neither store.
            classified = finished.failed | (self.cfg.delta_mode == "success" or not math.isnan(self.delta))
            advantageous = succeeded[owner]
            disadvantageous = classified[owner] & ~advantageous
        segment_fitness = fitness[owner]
        self.success.add(segments[advantageous], segment_fitness[advantageous])
        self.failure.add(segments[disadvantageous], segment_fitness[disadvantageous])
        usable = torch.unique(owner).numel()
        successes, failures = torch.stack([succeeded.sum(), finished.failed.sum()]).tolist()  # one sync
        self.counts["trajectories"] += len(finished)
        self.counts["success_trajectories"] += successes
        self.counts["failed_trajectories"] += failures
        self.counts["too_short_trajectories"] += len(finished) - usable

    def add_selected_pairs(
        self, model: RewardModel, gather: Gather | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The "disagreement" rule's new pairs: candidate_multiplier × batch_size pairs (σ⁰ ~ B_S, σ¹ ~ B_F),
        the batch_size with the largest disagreement of the members, gathered over ranks, added to `pairs`.
        Returns them: seg0, seg1 (n, H, D), labels (n,) all σ⁰ ≻ σ¹."""
        if self.pairs is None:
            raise ValueError('add_selected_pairs is the pair_selection "disagreement" rule')
        self._require_both_stores()
        count = self.cfg.batch_size
        candidates = count * self.cfg.candidate_multiplier
        index_s = self.success.random_index((candidates,), self.generator)
        index_f = self.failure.random_index((candidates,), self.generator)
        seg_s, seg_f = self.success.inputs[index_s], self.failure.inputs[index_f]
        chosen = select_queries("disagreement", model, seg_s, seg_f, count)
        teacher_s = self.success.teacher_reward[index_s[chosen]].sum(dim=-1)
        teacher_f = self.failure.teacher_reward[index_f[chosen]].sum(dim=-1)
        self._new_agreement = (teacher_s > teacher_f).float().mean()
        pairs = (seg_s[chosen], seg_f[chosen], torch.full((count,), LABEL_SIGMA0, device=seg_s.device))
        if gather is not None:
            pairs = tuple(gather(t) for t in pairs)
        self.pairs.add(*pairs)
        return pairs

    def _require_both_stores(self) -> None:
        if len(self.success) == 0 or len(self.failure) == 0:
            raise ValueError(
                f"SL needs segments in both stores, B_S has {len(self.success)} and B_F {len(self.failure)}"
            )

    def update(
        self, model: RewardModel, gather: Gather | None = None, anchor: ExtraLoss | None = None
    ) -> dict[str, float]:
        """One SL update (plus `anchor(model)` in every gradient step when given): "random", cfg.gradient_steps
        steps of Eq. 9 on fresh pairs; "disagreement", a teacher round's training on the SL pairs (call
        `add_selected_pairs` first). Returns sl_loss (Eq. 9 alone), sl_accuracy (fraction of the pairs the
        members ranked σ⁰ ≻ σ¹: before each step; for "disagreement" in the last epoch) and
        sl_teacher_agreement (fraction of the pairs, new ones for "disagreement", with teacher return of σ⁰
        above σ¹: how much the fitness agrees with the teacher)."""
        self._require_both_stores()
        if self.pairs is not None:
            trained = model.train_tl(*self.pairs.view(), extra_loss=anchor)
            return {
                "sl_loss": trained["tl_loss"],
                "sl_accuracy": trained["tl_train_accuracy"],
                "sl_teacher_agreement": float(self._new_agreement),
                "sl_epochs": trained["tl_epochs"],
                "sl_pairs": float(len(self.pairs)),
            }
        shape = (model.ensemble_size, self.cfg.batch_size)
        totals = torch.zeros(3, device=self.success.inputs.device)  # loss, accuracy, agreement
        for _ in range(self.cfg.gradient_steps):
            index_s = self.success.random_index(shape, self.generator)
            index_f = self.failure.random_index(shape, self.generator)
            seg_s, seg_f = self.success.inputs[index_s], self.failure.inputs[index_f]  # (E, B, H, D)
            teacher_s = self.success.teacher_reward[index_s].sum(dim=-1)
            teacher_f = self.failure.teacher_reward[index_f].sum(dim=-1)
            if gather is not None:
                seg_s, seg_f, teacher_s, teacher_f = (
                    gather(t.transpose(0, 1)).transpose(0, 1) for t in (seg_s, seg_f, teacher_s, teacher_f)
                )
            logits = model.preference_logits(seg_s, seg_f, per_member=True)
            loss = preference_loss(logits, torch.zeros(logits.shape[:-1], device=logits.device), "mean")
            model.step(loss if anchor is None else loss + anchor(model))
            totals += torch.stack([
                loss.detach(),
                (logits[..., 0] > logits[..., 1]).float().mean(),
                (teacher_s > teacher_f).float().mean(),
            ])  # fmt: skip
        loss_mean, accuracy, agreement = (totals / self.cfg.gradient_steps).tolist()
        return {"sl_loss": loss_mean, "sl_accuracy": accuracy, "sl_teacher_agreement": agreement}

    def stats(self) -> dict[str, float]:
        return {
            "success_segments": float(len(self.success)),
            "failure_segments": float(len(self.failure)),
            "delta": self.delta,
            **{f"sl_{name}": float(count) for name, count in self.counts.items()},
        }

    def state_dict(self) -> dict:
        return {
            "success": self.success.state_dict(),
            "failure": self.failure.state_dict(),
            "generator": self.generator.get_state(),
            "recent_fitness": self.recent_fitness.clone(),
            "recent_count": self.recent_count,
            "delta": self.delta,
            "harvested_until": self.harvested_until,
            "counts": dict(self.counts),
            **({"pairs": self.pairs.state_dict()} if self.pairs is not None else {}),
        }

    def load_state_dict(self, state: dict) -> None:
        self.success.load_state_dict(state["success"])
        self.failure.load_state_dict(state["failure"])
        self.generator.set_state(state["generator"])
        if state["recent_fitness"].shape != self.recent_fitness.shape:
            raise ValueError(
                f"checkpoint fitness_history {state['recent_fitness'].shape[0]} != configured "
                f"{self.cfg.fitness_history}"
            )
        self.recent_fitness.copy_(state["recent_fitness"])
        self.recent_count = int(state["recent_count"])
        self.delta = float(state["delta"])
        self.harvested_until = int(state["harvested_until"])
        self.counts = {**_NO_COUNTS, **state["counts"]}
        if self.pairs is not None and "pairs" in state:
            self.pairs.load_state_dict(state["pairs"])
