"""The configuration of one benchmark run: a frozen dataclass, resolved against the task and method
defaults, overridable by dotted keys (`sac.batch_size=64`); a misspelt key is an error, not ignored."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, Sequence

from stl_bench.algorithms import algorithm_spec
from stl_bench.sac import SACConfig
from stl_bench.tasks import MethodConfig, RewardLearningConfig, task_spec


@dataclass(frozen=True)
class STLConfig:
    """Teacher details and self-learning settings passed to the STL-PbRL core (sections 2, 3.1)."""

    teacher_beta: float = -1.0  # rationality; <= 0: perfectly rational (B-Pref)
    teacher_gamma: float = 1.0  # myopic discount
    teacher_skip_threshold: float = -1.0  # skip when both segment returns are below; < 0: never skip
    teacher_equal_threshold: float = 0.0  # equal when returns differ by less; 0: never
    recent_trajectories: int = 100  # queries are drawn from the last M episodes (B-Pref max_size)
    fitness_reduction: str = "mean"  # F(tau) = mean_t f(s_t, a_t) ("sum" also possible)
    delta_mode: str = "quantile"  # B_S gets trajectories with F >= delta: "quantile" of recent F, or "fixed"
    delta: float = 0.0  # delta for delta_mode "fixed"
    delta_quantile: float = 0.8  # q for delta_mode "quantile": the top 20% of recent trajectories
    fitness_history: int = 100  # recent trajectories the quantile is taken over
    segments_per_trajectory: int = -1  # segments each finished trajectory gives; -1: episode / segment
    min_success_segments: int = 256  # B_S size that switches TL -> TL+SL
    sl_batch_size: int = 128  # SL pairs per member per gradient step
    sl_gradient_steps: int = -1  # gradient steps per SL update (every N_self); -1: reward_epochs


@dataclass(frozen=True)
class RunConfig:
    suite: str
    task: str
    algo: str
    total_steps: int = 1_000_000
    feedback: int = -1  # teacher label budget; -1: the task's default
    mistake: float = 0.0  # teacher label-flip probability
    eval_every: int = 10_000
    eval_episodes: int = 10
    checkpoint_every: int = 50_000  # also at the end and when a time budget stops the run
    seed_steps: int = -1  # -1: the method's default
    unsupervised_steps: int = -1  # -1: the method's default
    reset_critic_updates: int = -1  # -1: the method's default
    entropy_k: int = 5  # PEBBLE topK
    replay_capacity: int = -1  # -1: total_steps (B-Pref keeps every transition)
    sac: SACConfig | None = None  # None: the task's
    reward_learning: RewardLearningConfig | None = None  # None: the task's
    stl: STLConfig = field(default_factory=STLConfig)
    method: MethodConfig | None = None  # SURF / MRN / RIME / QPA and ablation settings; None: the task's

    def resolved(self) -> "RunConfig":
        """This config with every default (-1 / None) replaced by the task's or the method's value."""
        task = task_spec(self.suite, self.task)
        algo = algorithm_spec(self.algo)
        cfg = dataclasses.replace(
            self,
            feedback=task.default_feedback if self.feedback < 0 else self.feedback,
            seed_steps=algo.seed_steps if self.seed_steps < 0 else self.seed_steps,
            unsupervised_steps=algo.unsupervised_steps if self.unsupervised_steps < 0 else self.unsupervised_steps,
            reset_critic_updates=algo.reset_critic_updates if self.reset_critic_updates < 0 else self.reset_critic_updates,
            replay_capacity=self.total_steps if self.replay_capacity < 0 else self.replay_capacity,
            sac=self.sac or task.sac,
            reward_learning=self.reward_learning or task.reward_learning,
            method=self.method or task.method,
        )
        cfg.validate()
        return cfg

    @staticmethod
    def from_saved(data: dict[str, Any]) -> "RunConfig":
        """A resolved config from a saved `to_dict()`; sections added since it was saved get their defaults,
        so a run made before a new section existed still compares equal to the same options today."""
        return RunConfig.from_dict(data).resolved()

    def validate(self) -> None:
        task = task_spec(self.suite, self.task)
        episode_steps = 500 if task.suite == "metaworld" else 1000
        if self.total_steps <= 0:
            raise ValueError(f"steps must be > 0, got {self.total_steps}")
        if not 0.0 <= self.mistake <= 1.0:
            raise ValueError(f"mistake must be in [0, 1], got {self.mistake}")
        if self.feedback < 0:
            raise ValueError(f"feedback must be >= 0, got {self.feedback}")
        for name in ("eval_every", "checkpoint_every"):
            value = getattr(self, name)
            if value <= 0 or value % episode_steps:
                raise ValueError(f"{name} must be a positive multiple of the {episode_steps}-step episode, got {value}")
        if self.eval_episodes <= 0:
            raise ValueError(f"eval_episodes must be > 0, got {self.eval_episodes}")
        if self.method is not None and self.reward_learning is not None:
            _validate_method(self.method, self.reward_learning.segment_steps, algorithm_spec(self.algo).family)

    @property
    def episode_steps(self) -> int:
        return 500 if self.suite == "metaworld" else 1000

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> "RunConfig":
        data = dict(data)
        data["sac"] = SACConfig(**data["sac"]) if data.get("sac") else None
        data["reward_learning"] = RewardLearningConfig(**data["reward_learning"]) if data.get("reward_learning") else None
        data["stl"] = STLConfig(**data.get("stl", {}))
        data["method"] = MethodConfig(**data["method"]) if data.get("method") else None
        return RunConfig(**data)


def _validate_method(method: MethodConfig, segment_steps: int, family: str) -> None:
    """Method settings that would fail deep inside a run: checked up front, naming the key; the crop
    lengths only for the method that crops (they depend on the segment length)."""
    positive = (
        "surf_unlabelled_ratio", "surf_unlabelled_batch_factor", "surf_epochs", "surf_unlabelled_capacity", "mrn_meta_every_steps",
        "rime_beta_decay_epochs", "rime_warm_start_steps", "qpa_recent_episodes", "qpa_ensemble_size",
        "qpa_epochs", "bc_batch_size",
    )  # fmt: skip
    for name in positive:
        if getattr(method, name) <= 0:
            raise ValueError(f"method.{name} must be > 0, got {getattr(method, name)}")
    for name in ("surf_crop_window_steps", "rime_min_epochs", "qpa_augment_copies"):
        if getattr(method, name) < 0:
            raise ValueError(f"method.{name} must be >= 0, got {getattr(method, name)}")
    if not 0.0 < method.surf_confidence <= 1.0:
        raise ValueError(f"method.surf_confidence must be in (0, 1], got {method.surf_confidence}")
    if not 0.0 <= method.qpa_on_policy_fraction <= 1.0:
        raise ValueError(f"method.qpa_on_policy_fraction must be in [0, 1], got {method.qpa_on_policy_fraction}")
    if not 0.0 < method.rime_flip_tau < 1.0:
        raise ValueError(f"method.rime_flip_tau must be in (0, 1), got {method.rime_flip_tau}")
    crops = method.qpa_augment_copies > 0
    if family == "qpa" and crops and not 0 < method.qpa_crop_drop_min_steps <= method.qpa_crop_drop_max_steps < segment_steps:
        raise ValueError(
            f"QPA crops drop method.qpa_crop_drop_min_steps..qpa_crop_drop_max_steps steps of a "
            f"{segment_steps}-step segment: need 0 < min <= max < {segment_steps}, got "
            f"{method.qpa_crop_drop_min_steps}..{method.qpa_crop_drop_max_steps}"
        )
    if family == "surf" and method.surf_crop_window_steps >= segment_steps:
        raise ValueError(
            f"method.surf_crop_window_steps must be < the segment length {segment_steps}, got {method.surf_crop_window_steps}"
        )


def _cast(text: str, current: Any, key: str) -> Any:
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"override {key}: expected true/false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, int):
        return int(float(text))
    if isinstance(current, float):
        return float(text)
    return text


def apply_overrides(cfg: RunConfig, overrides: Sequence[str]) -> RunConfig:
    """Apply `section.field=value` / `field=value` overrides to a resolved config."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like key=value (e.g. sac.batch_size=256)")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if len(parts) == 1:
            names = {f.name for f in dataclasses.fields(cfg) if not dataclasses.is_dataclass(getattr(cfg, f.name))}
            if parts[0] not in names:
                raise ValueError(f"unknown override key {key!r}; valid keys are {sorted(names)} and section.field")
            cfg = dataclasses.replace(cfg, **{parts[0]: _cast(text, getattr(cfg, parts[0]), key)})
        elif len(parts) == 2:
            section, name = parts
            sub = getattr(cfg, section, None)
            if not dataclasses.is_dataclass(sub):
                valid = sorted(f.name for f in dataclasses.fields(cfg) if dataclasses.is_dataclass(getattr(cfg, f.name)))
                raise ValueError(f"unknown override section {section!r}; valid sections are {valid}")
            names = {f.name for f in dataclasses.fields(sub)}
            if name not in names:
                raise ValueError(f"unknown override key {key!r}; valid keys of {section} are {sorted(names)}")
            sub = dataclasses.replace(sub, **{name: _cast(text, getattr(sub, name), key)})
            cfg = dataclasses.replace(cfg, **{section: sub})
        else:
            raise ValueError(f"override key {key!r} has more than one dot")
    cfg.validate()
    return cfg


def config_differences(saved: dict[str, Any], cfg: RunConfig) -> list[str]:
    """Top-level keys in which a saved config (`to_dict()` of a resolved config, possibly from before a
    section existed) differs from the resolved `cfg`; [] when they describe the same run."""
    current = cfg.to_dict()
    normalised = RunConfig.from_saved(saved).to_dict()
    return sorted(key for key in current if normalised.get(key) != current[key])


def config_json(cfg: RunConfig) -> str:
    return json.dumps(cfg.to_dict(), indent=1, sort_keys=True)
