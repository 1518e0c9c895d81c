"""The benchmark tasks: suite, fitness function and the per-task hyper-parameters of the papers' code.

SAC sizes and learning rates, query intervals and reward-update epochs follow the MRN / B-Pref
run scripts for each task (Meta-world door-open and sweep-into, DMC walker, cheetah, quadruped); the
self-learning interval N_self is the STL-PbRL paper's (1000 Meta-world, 5000 DMControl).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from stl_bench.envs.dmc_env import DMC_TASKS
from stl_bench.envs.metaworld_env import METAWORLD_TASKS
from stl_bench.sac import SACConfig

SUITES = ("metaworld", "dmc")


@dataclass(frozen=True)
class RewardLearningConfig:
    """Preference-learning schedule (B-Pref names in comments)."""

    segment_steps: int = 50  # segment
    query_every_steps: int = 5000  # num_interact (K)
    queries_per_round: int = 10  # reward_batch
    reward_epochs: int = 10  # reward_update
    ensemble_size: int = 3  # ensemble_size
    reward_lr: float = 3e-4  # reward_lr
    reward_hidden_dim: int = 256  # B-Pref's reward model: 3 hidden layers of 256, tanh output
    reward_hidden_depth: int = 3
    selection: str = "disagreement"  # feed_type 1; the first round is uniform
    candidate_factor: int = 10  # large_batch
    self_learning_every_steps: int = 1000  # N_self (STL-PbRL)


@dataclass(frozen=True)
class TaskSpec:
    suite: str
    name: str
    description: str
    fitness: str  # the per-step fitness f(s, a), as a formula
    success: str  # what counts as success (evaluation)
    default_feedback: int
    sac: SACConfig = field(default_factory=SACConfig)
    reward_learning: RewardLearningConfig = field(default_factory=RewardLearningConfig)


_METAWORLD_DESCRIPTIONS = {
    "hammer": "drive a screw into the wall with the hammer",
    "door-open": "open a door hinged on a revolving joint",
    "button-press": "press a button",
    "sweep-into": "sweep a ball into the hole",
    "drawer-open": "open a drawer",
    "window-open": "slide a window open",
}
_METAWORLD_OBJECT = {
    "hammer": "hammer head",
    "door-open": "door handle",
    "button-press": "button",
    "sweep-into": "ball",
    "drawer-open": "drawer handle",
    "window-open": "window handle",
}
_DMC_DESCRIPTIONS = {
    "walker": "planar walker walks forward at 1 m/s",
    "cheetah": "planar cheetah runs forward at 10 m/s",
    "quadruped": "quadruped runs forward at 5 m/s",
    "quadruped-walk": "quadruped walks forward at 0.5 m/s",
}
_DMC_SAC = {
    "walker": SACConfig(hidden_dim=1024, hidden_depth=2, batch_size=1024, actor_lr=5e-4, critic_lr=5e-4),
    "cheetah": SACConfig(hidden_dim=1024, hidden_depth=2, batch_size=1024, actor_lr=5e-4, critic_lr=5e-4),
    "quadruped": SACConfig(hidden_dim=1024, hidden_depth=2, batch_size=1024, actor_lr=1e-4, critic_lr=1e-4),
    "quadruped-walk": SACConfig(hidden_dim=1024, hidden_depth=2, batch_size=1024, actor_lr=1e-4, critic_lr=1e-4),
}
_DMC_REWARD_LEARNING = {
    "walker": RewardLearningConfig(query_every_steps=20000, queries_per_round=10, reward_epochs=50, self_learning_every_steps=5000),
    "cheetah": RewardLearningConfig(query_every_steps=20000, queries_per_round=10, reward_epochs=50, self_learning_every_steps=5000),
    "quadruped": RewardLearningConfig(query_every_steps=30000, queries_per_round=100, reward_epochs=50, self_learning_every_steps=5000),
    "quadruped-walk": RewardLearningConfig(query_every_steps=30000, queries_per_round=100, reward_epochs=50, self_learning_every_steps=5000),
}
_DMC_FEEDBACK = {"walker": 100, "cheetah": 100, "quadruped": 1000, "quadruped-walk": 1000}


def _build() -> dict[tuple[str, str], TaskSpec]:
    tasks: dict[tuple[str, str], TaskSpec] = {}
    for name in METAWORLD_TASKS:
        tasks[("metaworld", name)] = TaskSpec(
            suite="metaworld",
            name=name,
            description=_METAWORLD_DESCRIPTIONS[name],
            fitness=f"1[success] - |p_{_METAWORLD_OBJECT[name].replace(' ', '_')} - p_goal|_2 (m)",
            success='any step of the episode with info["success"]',
            default_feedback=1000,
            sac=SACConfig(hidden_dim=256, hidden_depth=3, batch_size=512, actor_lr=3e-4, critic_lr=3e-4),
            reward_learning=RewardLearningConfig(
                query_every_steps=5000, queries_per_round=10, reward_epochs=10, self_learning_every_steps=1000
            ),
        )
    for name, spec in DMC_TASKS.items():
        tasks[("dmc", name)] = TaskSpec(
            suite="dmc",
            name=name,
            description=_DMC_DESCRIPTIONS[name],
            fitness=f"clip(v_x / {spec.target_speed_mps:g} m/s, 0, 1)",
            success=f"at least half of the episode's steps at forward speed >= {spec.target_speed_mps:g} m/s",
            default_feedback=_DMC_FEEDBACK[name],
            sac=_DMC_SAC[name],
            reward_learning=_DMC_REWARD_LEARNING[name],
        )
    return tasks


TASKS: dict[tuple[str, str], TaskSpec] = _build()


def task_spec(suite: str, name: str) -> TaskSpec:
    """The spec of `name` in `suite`, or a ValueError listing the valid choices."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; valid suites are {list(SUITES)}")
    if (suite, name) not in TASKS:
        valid = sorted(t for s, t in TASKS if s == suite)
        raise ValueError(f"unknown {suite} task {name!r}; valid tasks are {valid}")
    return TASKS[(suite, name)]
