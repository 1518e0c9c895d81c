"""The training loop shared by every method: S seeds in lock-step, one environment and one SAC
gradient step per seed per environment step (the B-Pref / PEBBLE protocol).

Per step, in B-Pref's order: act (random during the seed steps), update (state-entropy pre-training,
then the critic reset and reward learning, then SAC on the learned or true reward), step the
environments, label the transition with the reward SAC trains on, store it. At the end of every
episode: log it; every `eval_every` steps evaluate; every `checkpoint_every` steps save a checkpoint.
Checkpoints are taken between episodes (all episodes have a fixed length), so a resumed run
continues exactly as the uninterrupted one would.

Methods change the loop through these seams (`stl_bench.methods` subclasses this class):
`_build_core` (one seed's reward learner: the STL-PbRL core or a method's subclass of it),
`_agent_update` (the SAC step once reward learning runs), `_pretraining_update` (a step of the
state-entropy pre-training), `_learn_reward` / `_relabel` (the reward learners' turn, the replay
relabelling), `_shape_reward` (the reward SAC sees from r̂ψ and the fitness), and `_setup_method` /
`_method_state` / `_load_method_state` (a method's own state, in the checkpoints).
"""

from __future__ import annotations

import os
import pickle
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from go1_stl.pbrl import STLPbRL
from stl_bench.algorithms import AlgorithmSpec, algorithm_spec
from stl_bench.config import RunConfig, config_differences, core_config
from stl_bench.envs.vec import episode_success, make_vec_env
from stl_bench.replay import ReplayBuffer
from stl_bench.reward_learning import SeedRewardLearner
from stl_bench.rundir import checkpoint_path, git_commit
from stl_bench.runlog import RunLogger
from stl_bench.sac import BatchedSAC

EVAL_SEED_OFFSET = 1_000_000  # evaluation environments never share a seed with training ones


NUMPY_SAFE_GLOBALS = [
    np._core.multiarray._reconstruct,
    np.ndarray,
    np.dtype,
    *(type(np.dtype(c)) for c in "?bBhHiIlLqQefdgFD"),
]
"""What `torch.load(weights_only=True)` may build besides tensors: numpy arrays of the plain dtypes."""


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but CUDA is not available; use 'cpu' or 'auto'")
    return torch.device(name)


@dataclass
class EpisodeStats:
    """Running sums of the current training episode, per seed (numpy, shape (S,))."""

    num_seeds: int
    true_return: np.ndarray = field(init=False)
    fitness_sum: np.ndarray = field(init=False)
    success_steps: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.true_return = np.zeros(self.num_seeds)
        self.fitness_sum = np.zeros(self.num_seeds)
        self.success_steps = np.zeros(self.num_seeds)


class Trainer:
    """Trains one method on one task for several seeds at once (batched networks)."""

    stores_fitness = False  # keep f(s, a) in the replay (for rewards that add it)

    def __init__(
        self,
        cfg: RunConfig,
        seeds: Sequence[int],
        run_dir: Path,
        device: str = "auto",
        tensorboard: bool = True,
        resume: bool = False,
        env_workers: int = 0,
    ) -> None:
        """`env_workers` > 0 steps the training and the evaluation environments in that many worker
        processes each (same results, faster with many seeds on a many-core host)."""
        self.cfg = cfg.resolved()
        self.algo: AlgorithmSpec = algorithm_spec(self.cfg.algo)
        self.seeds = tuple(int(s) for s in seeds)
        self.num_seeds = len(self.seeds)
        self.run_dir = Path(run_dir)
        self.device = resolve_device(device)
        self.checkpoint_file = checkpoint_path(self.run_dir, self.seeds)
        self._seed_everything()

        self.env = make_vec_env(self.cfg.suite, self.cfg.task, self.seeds, env_workers)
        eval_seeds = [EVAL_SEED_OFFSET + 1000 * s + i for s in self.seeds for i in range(self.cfg.eval_episodes)]
        self.eval_env = make_vec_env(self.cfg.suite, self.cfg.task, eval_seeds, env_workers)
        obs_dim, action_dim = self.env.obs_dim, self.env.action_dim
        self.agent = BatchedSAC(self.cfg.sac, self.num_seeds, obs_dim, action_dim, self.device, self.generator)
        self.replay = ReplayBuffer(
            self.num_seeds,
            self.cfg.replay_capacity,
            obs_dim,
            action_dim,
            self.device,
            store_fitness=self.stores_fitness,
        )
        self.reward_learners: list[SeedRewardLearner] = []
        # The task's success flag goes to the reward learners only for the split that reads it.
        self._records_success = self.algo.learned_reward and self.cfg.effective_stl.delta_mode == "success"
        if self.algo.learned_reward:
            self.reward_learners = [
                SeedRewardLearner(self._build_core(seed, obs_dim + action_dim)) for seed in self.seeds
            ]

        self.step = 0
        self.episodes = 0
        self._obs: np.ndarray | None = None
        self._needs_reset = True
        self._episode = EpisodeStats(self.num_seeds)
        self._last_metrics: dict[str, torch.Tensor] = {}
        self._reward_updates = 0
        self.last_eval: list[dict[str, float]] = []
        self._setup_method()
        if resume and self.checkpoint_file.exists():
            self.load(self.checkpoint_file)
        self.logger = RunLogger(self.run_dir, self.seeds, self.step if resume else None, tensorboard)

    # --- setup --------------------------------------------------------------------------------
    def _seed_everything(self) -> None:
        base = self.seeds[0]
        random.seed(base)
        np.random.seed(base)
        torch.manual_seed(base)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(np.random.SeedSequence(list(self.seeds)).generate_state(1)[0]))

    def _build_core(self, seed: int, input_dim: int) -> STLPbRL:
        """One seed's reward learner on its single environment: the STL-PbRL core for PEBBLE."""
        return STLPbRL(core_config(self.cfg, seed), input_dim=input_dim, num_envs=1, device=self.device)

    def _setup_method(self) -> None:
        """Build a method's own state (called before a checkpoint is loaded); nothing for PEBBLE."""

    @property
    def reward_learning_start(self) -> int:
        """First step at which the reward model is trained and SAC trains on it."""
        return self.cfg.seed_steps + self.cfg.unsupervised_steps

    # --- the loop -----------------------------------------------------------------------------
    def train(
        self,
        until_step: int | None = None,
        wall_budget_s: float | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> bool:
        """Train to `until_step` (default: the config's total). Stops early, at an episode boundary with
        a checkpoint, once `wall_budget_s` has passed. Returns True when `until_step` was reached."""
        until_step = self.cfg.total_steps if until_step is None else min(until_step, self.cfg.total_steps)
        start_time = time.monotonic()
        while self.step < until_step:
            self._train_step()
            if progress is not None:
                progress(self.step)
            if self._needs_reset:
                self._end_episode()
                out_of_time = wall_budget_s is not None and time.monotonic() - start_time > wall_budget_s
                if self.step % self.cfg.checkpoint_every == 0 or self.step >= until_step or out_of_time:
                    self.save(self.checkpoint_file)
                if out_of_time and self.step < until_step:
                    return False
        return True

    def _train_step(self) -> None:
        if self._needs_reset:
            self._obs = self.env.reset()
            self._episode.reset()
            self._needs_reset = False
        obs = torch.as_tensor(self._obs, dtype=torch.float32, device=self.device)
        if self.step < self.cfg.seed_steps:
            action = torch.rand(obs.shape[0], self.env.action_dim, device=self.device, generator=self.generator) * 2 - 1
        else:
            action = self.agent.act(obs[:, None], sample=True)[:, 0]
        # The update of this step does not see this step's transition (B-Pref's order), so the
        # environments step meanwhile: in worker processes on other cores, and on a GPU the update's
        # kernels run while the CPU steps in-process environments (nothing in it waits for the host).
        self.env.step_async(action.cpu().numpy())
        self._update(self.step)
        result = self.env.step_wait()
        next_obs = torch.as_tensor(result.obs, dtype=torch.float32, device=self.device)
        rm_input = torch.cat([obs, action], dim=-1)
        true_reward = torch.as_tensor(result.reward, dtype=torch.float32, device=self.device)
        fitness = torch.as_tensor(result.fitness, dtype=torch.float32, device=self.device)
        if self.reward_learners:
            done = torch.full((1,), result.episode_done, dtype=torch.bool, device=self.device)
            succeeded = torch.as_tensor(result.success, device=self.device) if self._records_success else None
            learned_reward = torch.empty_like(true_reward)
            for i, learner in enumerate(self.reward_learners):
                row = slice(i, i + 1)
                success = None if succeeded is None else succeeded[row]
                learner.record(rm_input[row], true_reward[row], fitness[row], done, success)
                learned_reward[row] = learner.reward(rm_input[row])
            stored_reward = self._shape_reward(learned_reward, fitness)
        else:
            stored_reward = true_reward
        self.replay.add(obs, action, stored_reward, next_obs, torch.ones_like(true_reward), fitness)
        self._episode.true_return += result.reward
        self._episode.fitness_sum += result.fitness
        self._episode.success_steps += result.success
        self._obs = result.obs
        self.step += 1
        if result.episode_done:
            self._needs_reset = True

    def _update(self, step: int) -> None:
        """The update of this step, before the environment step (B-Pref's order)."""
        start = self.reward_learning_start
        if self.cfg.unsupervised_steps > 0:
            if step == start:
                self._learn_reward(step)
                if self.algo.critic_reset:
                    self.agent.reset_critic()
                self._last_metrics = self.agent.update_after_reset(self.replay, self.cfg.reset_critic_updates)
            elif step > start:
                self._learn_reward(step)
                self._last_metrics = self._agent_update(step)
            elif step > self.cfg.seed_steps:
                self._last_metrics = self._pretraining_update(step)
        elif step >= start:
            self._learn_reward(step)
            self._last_metrics = self._agent_update(step)

    def _agent_update(self, step: int) -> dict[str, torch.Tensor]:
        """The SAC step once reward learning runs: one update on a uniform batch of stored rewards."""
        return self.agent.update(self.replay, step)

    def _pretraining_update(self, step: int) -> dict[str, torch.Tensor]:
        """A step of unsupervised pre-training: SAC on the k-NN state-entropy reward."""
        return self.agent.update_state_entropy(self.replay, step, self.cfg.entropy_k)

    def _learn_reward(self, step: int) -> None:
        """Give each seed's reward learner its turn; relabel that seed's replay when its model changed."""
        for i, learner in enumerate(self.reward_learners):
            if learner.maybe_update(step):
                self._relabel(i)
                self._reward_updates += 1

    def _relabel(self, seed_index: int) -> None:
        """Rewrite the stored rewards of one seed with its current reward model."""
        self.replay.relabel(seed_index, self.reward_learners[seed_index].relabel)

    def _shape_reward(self, learned_reward: torch.Tensor, fitness: torch.Tensor) -> torch.Tensor:
        """The reward SAC trains on, from r̂ψ (S,) or (S, B) and the fitness of the same steps: r̂ψ itself."""
        return learned_reward

    def _end_episode(self) -> None:
        self.episodes += 1
        steps = self.env.episode_steps
        sac_metrics = {f"sac_{k}": float(v.mean()) for k, v in self._last_metrics.items()}
        success = episode_success(self._episode.success_steps, steps, self.cfg.suite)
        for i, seed in enumerate(self.seeds):
            values: dict[str, Any] = {
                "episode": self.episodes,
                "true_return": float(self._episode.true_return[i]),
                "success": float(success[i]),
                "fitness": float(self._episode.fitness_sum[i] / steps),
                **sac_metrics,
            }
            if self.reward_learners:
                values.update(self.reward_learners[i].metrics())
            self.logger.log(seed, self.step, "train", values)
        if self.step % self.cfg.eval_every == 0:
            self.evaluate()

    # --- evaluation ---------------------------------------------------------------------------
    @torch.no_grad()
    def evaluate(self) -> list[dict[str, float]]:
        """`eval_episodes` deterministic episodes per seed, run side by side; logs and returns per-seed
        success rate (%), fitness F (mean over steps, averaged over episodes) and true return."""
        episodes = self.cfg.eval_episodes
        obs = self.eval_env.reset()
        true_return = np.zeros(self.eval_env.num_envs)
        fitness_sum = np.zeros(self.eval_env.num_envs)
        success_steps = np.zeros(self.eval_env.num_envs)
        for _ in range(self.eval_env.episode_steps):
            obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(self.num_seeds, episodes, -1)
            action = self.agent.act(obs_t, sample=False).reshape(self.eval_env.num_envs, -1)
            result = self.eval_env.step(action.cpu().numpy())
            true_return += result.reward
            fitness_sum += result.fitness
            success_steps += result.success
            obs = result.obs
        steps = self.eval_env.episode_steps
        success = episode_success(success_steps, steps, self.cfg.suite)
        self.last_eval = []
        for i, seed in enumerate(self.seeds):
            rows = slice(i * episodes, (i + 1) * episodes)
            values = {
                "success_rate": 100.0 * float(success[rows].mean()),
                "fitness": float((fitness_sum[rows] / steps).mean()),
                "true_return": float(true_return[rows].mean()),
            }
            if self.reward_learners:
                values["feedback_used"] = float(self.reward_learners[i].feedback_used)
            self.last_eval.append(values)
            self.logger.log(seed, self.step, "eval", values)
        return self.last_eval

    # --- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        if not self._needs_reset:
            raise RuntimeError("checkpoints are taken between episodes only")
        return {
            "format": 1,
            "config": self.cfg.to_dict(),
            "seeds": list(self.seeds),
            "step": self.step,
            "episodes": self.episodes,
            "reward_updates": self._reward_updates,
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "reward_learners": [learner.state_dict() for learner in self.reward_learners],
            "env_rng": self.env.rng_states(),
            "eval_env_rng": self.eval_env.rng_states(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "numpy_rng": np.random.get_state(),
            "python_rng": random.getstate(),
            "method": self._method_state(),
            "git_commit": git_commit(),
        }

    def _method_state(self) -> dict[str, Any]:
        """A method's own state for the checkpoint (empty for PEBBLE)."""
        return {}

    def _load_method_state(self, state: dict[str, Any]) -> None:
        """Restore what `_method_state` saved."""

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save(self.state_dict(), tmp)
        os.replace(tmp, path)

    def load(self, path: Path) -> None:
        # weights_only: a checkpoint is data and never runs code; numpy arrays (replay, RNG states) are the
        # only globals it holds.
        try:
            with torch.serialization.safe_globals(NUMPY_SAFE_GLOBALS):
                state = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as err:
            raise ValueError(f"checkpoint {path} holds more than arrays: refused (it could run code)") from err
        if state["seeds"] != list(self.seeds):
            raise ValueError(f"checkpoint {path} is for seeds {state['seeds']}, not {list(self.seeds)}")
        differing = config_differences(state["config"], self.cfg)
        if differing:
            raise ValueError(
                f"checkpoint {path} was made with a different configuration ({differing}); see its config.json"
            )
        self.step = int(state["step"])
        self.episodes = int(state["episodes"])
        self._reward_updates = int(state["reward_updates"])
        self.agent.load_state_dict(state["agent"])
        self.replay.load_state_dict(state["replay"])
        for learner, learner_state in zip(self.reward_learners, state["reward_learners"], strict=True):
            learner.load_state_dict(learner_state)
        self.env.set_rng_states(state["env_rng"])
        self.eval_env.set_rng_states(state["eval_env_rng"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        np.random.set_state(state["numpy_rng"])
        random.setstate(state["python_rng"])
        self._load_method_state(state.get("method", {}))
        self._needs_reset = True

    def close(self) -> None:
        self.logger.close()
        self.env.close()
        self.eval_env.close()
