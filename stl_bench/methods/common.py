"""Pieces shared by the methods: a core whose teacher round trains the reward model the method's way,
per-member mini-batch indices, temporal crop masks, and the most recent labelled pairs.

`MethodCore` is the STL-PbRL core's facade (`go1_stl.pbrl.STLPbRL`) with the teacher round replaced:
queries are chosen and labelled as the core does (its ring, selection scheme, teacher and budget),
optionally on segments longer than H (SURF keeps a margin around each), and the reward model is then
trained by the method. Everything else — the B_S / B_F harvest, SL updates, phases, schedule, metrics
and checkpoints — stays the core's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from go1_stl.pbrl import LABEL_SKIP, LabelledPairs, STLPbRL, STLPbRLCfg, SegmentBatch, select_queries


@dataclass
class AnsweredQueries:
    """The pairs the teacher answered in one round, on the stored segment length."""

    seg0: torch.Tensor  # (P, L, D)
    seg1: torch.Tensor  # (P, L, D)
    labels: torch.Tensor  # (P,) in {0, 1, 0.5}
    asked: int  # queries spent (answered or skipped)


class MethodCore(STLPbRL):
    """STLPbRL whose teacher round asks the core's queries and trains the reward model by `train_reward_model`.

    `query_margin_steps` m > 0 stores each queried segment with m extra steps on both sides (length H + 2m);
    the teacher and the selection see the central H steps, which also go to the core's labelled pairs
    (accuracy metrics, MRN's outer loss)."""

    query_margin_steps = 0

    def __init__(self, cfg: STLPbRLCfg, input_dim: int, device: torch.device | str) -> None:
        super().__init__(cfg, input_dim=input_dim, num_envs=1, device=device)

    @property
    def stored_steps(self) -> int:
        return self.cfg.buffer.segment_length + 2 * self.query_margin_steps

    def _central(self, segments: torch.Tensor) -> torch.Tensor:
        """The central H steps of stored segments (..., L, ...) along axis 1."""
        margin = self.query_margin_steps
        return segments[:, margin : margin + self.cfg.buffer.segment_length]

    def _teacher_round(self) -> dict[str, float]:
        answered = self.ask_teacher()
        if answered is None:
            return {}
        self.labelled.add(self._central(answered.seg0), self._central(answered.seg1), answered.labels)
        self.store_answered(answered)
        out = {"tl_queries": float(answered.asked), "tl_answered": float(answered.labels.shape[0])}
        if len(self.labelled) > 0:
            out.update(self.train_reward_model())
            self._rm_accuracy = self._labelled_accuracy()
        return out

    def ask_teacher(self) -> AnsweredQueries | None:
        """Sample candidate pairs of stored length from the ring, select by the configured scheme on
        their central H steps, label them (spending budget); None when nothing can be asked yet."""
        length = self.stored_steps
        num_queries = min(self.cfg.query.batch_size, self.teacher.feedback_remaining)
        if num_queries == 0 or self.ring.filled_steps < length:
            return None
        valid = self.ring.valid_segment_ends(length)
        if valid[0].numel() == 0:
            return None
        candidates = self.cfg.query.num_candidates(num_queries)
        seg0, seg1 = self.ring.sample_segment_pairs(candidates, length, self.query_generator, valid)
        chosen = select_queries(
            self.cfg.query.scheme, self.reward_model, self._central(seg0.inputs), self._central(seg1.inputs), num_queries
        )
        seg0, seg1 = seg0[chosen], seg1[chosen]
        labels = self.teacher.label(self._central(seg0.teacher_reward), self._central(seg1.teacher_reward))
        kept = labels != LABEL_SKIP
        return AnsweredQueries(seg0.inputs[kept], seg1.inputs[kept], labels[kept], num_queries)

    def store_answered(self, answered: AnsweredQueries) -> None:
        """Keep what the method needs beyond the core's labelled pairs (nothing by default)."""

    def train_reward_model(self) -> dict[str, float]:
        """Train on the labelled pairs after a round; returns tl_* metrics (the core's TL round by default)."""
        return self.reward_model.train_tl(*self.labelled.view())

    def sample_unlabelled_pairs(self, count: int) -> tuple[SegmentBatch, SegmentBatch]:
        """`count` uniformly drawn pairs of stored length from the ring (no selection, no budget)."""
        valid = self.ring.valid_segment_ends(self.stored_steps)
        return self.ring.sample_segment_pairs(count, self.stored_steps, self.query_generator, valid)


def member_batch_indices(
    count: int, batch_size: int, steps: int, members: int, generator: torch.Generator, device: torch.device
) -> torch.Tensor:
    """Mini-batch indices (steps, members, b), b = min(batch_size, count): every member walks through its
    own stream of random permutations of range(count), so consecutive steps cover the data in epochs."""
    per_step = min(batch_size, count)
    permutations = math.ceil(steps * per_step / count)
    keys = torch.rand(members, permutations, count, generator=generator)
    stream = keys.argsort(dim=-1).reshape(members, -1)[:, : steps * per_step]
    return stream.reshape(members, steps, per_step).transpose(0, 1).to(device)


def crop_masks(
    shape: tuple[int, ...], steps: int, min_length: int, max_length: int, generator: torch.Generator, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """Temporal crops of a segment pair: float masks (*shape, steps), one window per segment, both of
    the same random length in [min_length, max_length] (clipped to `steps`), at independent random starts."""
    max_length = min(max_length, steps)
    length = torch.randint(min_length, max_length + 1, shape, generator=generator)
    starts = [(torch.rand(shape, generator=generator, dtype=torch.float64) * (steps - length + 1)).long() for _ in range(2)]
    time = torch.arange(steps)
    masks = []
    for start in starts:
        inside = (time >= start[..., None]) & (time < (start + length)[..., None])
        masks.append(inside.to(device=device, dtype=torch.float32))
    return masks[0], masks[1]


def recent_pairs(pairs: LabelledPairs, count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The `count` most recently added labelled pairs (seg0, seg1 (count, H, D), labels (count,))."""
    if not 0 < count <= len(pairs):
        raise ValueError(f"count must be in [1, {len(pairs)}] (the stored pairs), got {count}")
    index = (pairs.next_slot - 1 - torch.arange(count, device=pairs.labels.device)) % pairs.capacity
    return pairs.seg0[index], pairs.seg1[index], pairs.labels[index]
