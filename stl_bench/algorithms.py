"""The methods this package runs, as data: what reward SAC sees and how the reward is learnt.

| name         | SAC's reward            | reward model trained by      | unsupervised pre-training |
| ------------ | ----------------------- | ---------------------------- | ------------------------- |
| `sac`        | ground truth            | —                            | no                        |
| `pebble`     | learned r̂ψ (relabelled) | teacher labels (TL)          | k-NN state entropy        |
| `stl-pebble` | learned r̂ψ (relabelled) | TL, then TL + SL, then SL    | k-NN state entropy        |
| `sl-sac`     | learned r̂ψ (relabelled) | self-learning only (SL)      | no                        |

`stl_mode` is the mode of `go1_stl.pbrl.STLPbRLCfg`. New methods (SURF, MRN, RIME, QPA and their STL
variants) add an entry here and, where they change the agent or the reward learning, subclass
`stl_bench.trainer.Trainer` (its `_update` and `_learn_reward` are the per-step seams).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AlgorithmSpec:
    name: str
    description: str
    learned_reward: bool  # False: SAC on the ground-truth reward
    stl_mode: str | None  # "pbrl" | "stl" | "sl" (go1_stl.pbrl), None without a reward model
    unsupervised_steps: int  # PEBBLE's k-NN state-entropy pre-training after the seed steps
    seed_steps: int  # uniformly random actions at the start (B-Pref: 5000 for SAC, 1000 with PbRL)
    reset_critic_updates: int  # gradient steps right after the critic reset that ends pre-training


ALGORITHMS: dict[str, AlgorithmSpec] = {
    "sac": AlgorithmSpec(
        name="sac",
        description="SAC on the ground-truth reward (upper bound)",
        learned_reward=False,
        stl_mode=None,
        unsupervised_steps=0,
        seed_steps=5000,
        reset_critic_updates=0,
    ),
    "pebble": AlgorithmSpec(
        name="pebble",
        description="PEBBLE: k-NN entropy pre-training, teacher preferences, relabelled replay",
        learned_reward=True,
        stl_mode="pbrl",
        unsupervised_steps=9000,
        seed_steps=1000,
        reset_critic_updates=100,
    ),
    "stl-pebble": AlgorithmSpec(
        name="stl-pebble",
        description="PEBBLE + self-learning from fitness (TL -> TL+SL -> SL)",
        learned_reward=True,
        stl_mode="stl",
        unsupervised_steps=9000,
        seed_steps=1000,
        reset_critic_updates=100,
    ),
    "sl-sac": AlgorithmSpec(
        name="sl-sac",
        description="SAC on a reward model trained by self-learning only (no teacher)",
        learned_reward=True,
        stl_mode="sl",
        unsupervised_steps=0,
        seed_steps=1000,
        reset_critic_updates=0,
    ),
}


def algorithm_spec(name: str) -> AlgorithmSpec:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; valid algorithms are {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]
