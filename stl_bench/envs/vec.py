"""Many task instances stepped as one batch, with the per-step fitness f(s, a) of each task.

All benchmark episodes have a fixed length (Meta-world 500, DMControl 1000 steps) and never end early,
so the instances of a batch stay in lock-step: they reset together, and a run's evaluation and
checkpoint boundaries (multiples of 10k steps) always fall between episodes.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stl_bench.envs.dmc_env import DMCTask
from stl_bench.envs.metaworld_env import MetaworldTask


@dataclass(frozen=True)
class VecStep:
    """One step of every instance. Shapes: obs (N, obs_dim); the others (N,)."""

    obs: np.ndarray
    reward: np.ndarray  # ground-truth reward: for the teacher and for SAC only
    fitness: np.ndarray  # per-step fitness f(s, a) of the task (see `stl_bench.tasks`)
    success: np.ndarray  # bool; Meta-world's success indicator, DMC: speed >= target
    episode_done: bool  # the fixed-length episode ended at this step (all instances at once)


def episode_success(success_steps: np.ndarray, episode_steps: int, suite: str) -> np.ndarray:
    """Episode success from the count of successful steps: Meta-world, any step (B-Pref); DMControl,
    at least half of the steps at or above the target speed."""
    if suite == "metaworld":
        return success_steps > 0
    return success_steps >= episode_steps / 2


def metaworld_fitness(success: np.ndarray, goal_distance_m: np.ndarray) -> np.ndarray:
    """f = 1[success] - |p_object - p_goal|_2 (metres): success dominates, distance ranks the rest."""
    return success.astype(np.float64) - goal_distance_m


def dmc_fitness(speed_mps: np.ndarray, target_speed_mps: float) -> np.ndarray:
    """f = clip(v / v_target, 0, 1): the fraction of the target forward speed reached."""
    return np.clip(speed_mps / target_speed_mps, 0.0, 1.0)


class VecTaskEnv:
    """N instances of one task (one per seed and parallel env), stepped in a Python loop over C physics."""

    def __init__(self, suite: str, task: str, seeds: Sequence[int]) -> None:
        if suite == "metaworld":
            self._tasks: list[Any] = [MetaworldTask(task, seed) for seed in seeds]
        elif suite == "dmc":
            self._tasks = [DMCTask(task, seed) for seed in seeds]
        else:
            raise ValueError(f"unknown suite {suite!r}; valid suites are ['dmc', 'metaworld']")
        self.suite = suite
        self.num_envs = len(self._tasks)
        first = self._tasks[0]
        self.obs_dim: int = first.obs_dim
        self.action_dim: int = first.action_dim
        self.episode_steps: int = first.episode_steps
        self._episode_step = 0
        self._pending: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self._episode_step = 0
        return np.stack([task.reset() for task in self._tasks])

    def step(self, actions: np.ndarray) -> VecStep:
        if actions.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions must have shape {(self.num_envs, self.action_dim)}, got {actions.shape}")
        steps = [task.step(action) for task, action in zip(self._tasks, actions, strict=True)]
        self._episode_step += 1
        obs = np.stack([s.obs for s in steps])
        reward = np.array([s.reward for s in steps])
        if self.suite == "metaworld":
            success = np.array([s.success for s in steps])
            fitness = metaworld_fitness(success, np.array([s.goal_distance_m for s in steps]))
        else:
            target = self._tasks[0].spec.target_speed_mps
            speed = np.array([s.speed_mps for s in steps])
            success = speed >= target
            fitness = dmc_fitness(speed, target)
        return VecStep(obs, reward, fitness, success, self._episode_step == self.episode_steps)

    def step_async(self, actions: np.ndarray) -> None:
        """Hand over the actions of a step whose result `step_wait` returns; in-process, the step
        itself runs in `step_wait`."""
        self._pending = actions

    def step_wait(self) -> VecStep:
        actions, self._pending = self._pending, None
        if actions is None:
            raise RuntimeError("step_wait() without step_async()")
        return self.step(actions)

    def rng_states(self) -> list[Any]:
        return [task.rng_state() for task in self._tasks]

    def set_rng_states(self, states: list[Any]) -> None:
        for task, state in zip(self._tasks, states, strict=True):
            task.set_rng_state(state)

    def close(self) -> None:
        """Nothing to release in-process (the same interface as `SubprocVecTaskEnv`)."""


def _worker(connection, suite: str, task: str, seeds: list[int]) -> None:
    """Serve one chunk of instances to a `SubprocVecTaskEnv` until told to close."""
    env = VecTaskEnv(suite, task, seeds)
    while True:
        command, payload = connection.recv()
        if command == "reset":
            connection.send(env.reset())
        elif command == "step":
            connection.send(env.step(payload))
        elif command == "rng_states":
            connection.send(env.rng_states())
        elif command == "set_rng_states":
            env.set_rng_states(payload)
            connection.send(None)
        elif command == "close":
            connection.close()
            return


class SubprocVecTaskEnv:
    """`VecTaskEnv` with its instances spread over worker processes that step in parallel.

    Same interface and the same results as the in-process version (each instance is independent);
    worth it when stepping all instances costs more than a SAC update, e.g. many seeds and the
    evaluation's seeds x episodes instances on a many-core GPU host.
    """

    def __init__(self, suite: str, task: str, seeds: Sequence[int], workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        seeds = list(seeds)
        workers = min(workers, len(seeds))
        bounds = np.linspace(0, len(seeds), workers + 1).round().astype(int)
        self._chunks = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        # spawn: the parent may hold CUDA state, which forked children must not inherit.
        context = multiprocessing.get_context("spawn")
        self._connections = []
        self._processes = []
        for a, b in self._chunks:
            parent, child = context.Pipe()
            process = context.Process(target=_worker, args=(child, suite, task, seeds[a:b]), daemon=True)
            process.start()
            child.close()
            self._connections.append(parent)
            self._processes.append(process)
        probe = VecTaskEnv(suite, task, seeds[:1])
        self.suite = suite
        self.num_envs = len(seeds)
        self.obs_dim, self.action_dim, self.episode_steps = probe.obs_dim, probe.action_dim, probe.episode_steps

    def _send_all(self, command: str, payloads: Sequence[Any] | None = None) -> None:
        for i, connection in enumerate(self._connections):
            connection.send((command, None if payloads is None else payloads[i]))

    def _all(self, command: str, payloads: Sequence[Any] | None = None) -> list[Any]:
        self._send_all(command, payloads)
        return [connection.recv() for connection in self._connections]

    def reset(self) -> np.ndarray:
        return np.concatenate(self._all("reset"))

    def step(self, actions: np.ndarray) -> VecStep:
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        """Start a step in the workers: the caller works on while they step (`step_wait` collects)."""
        if actions.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions must have shape {(self.num_envs, self.action_dim)}, got {actions.shape}")
        self._send_all("step", [actions[a:b] for a, b in self._chunks])

    def step_wait(self) -> VecStep:
        parts = [connection.recv() for connection in self._connections]
        return VecStep(
            obs=np.concatenate([p.obs for p in parts]),
            reward=np.concatenate([p.reward for p in parts]),
            fitness=np.concatenate([p.fitness for p in parts]),
            success=np.concatenate([p.success for p in parts]),
            episode_done=parts[0].episode_done,
        )

    def rng_states(self) -> list[Any]:
        return [state for part in self._all("rng_states") for state in part]

    def set_rng_states(self, states: list[Any]) -> None:
        self._all("set_rng_states", [states[a:b] for a, b in self._chunks])

    def close(self) -> None:
        for connection in self._connections:
            connection.send(("close", None))
        for process in self._processes:
            process.join(timeout=10)


def make_vec_env(suite: str, task: str, seeds: Sequence[int], workers: int = 0) -> VecTaskEnv | SubprocVecTaskEnv:
    """In-process instances (`workers` 0), or spread over `workers` processes."""
    if workers <= 0:
        return VecTaskEnv(suite, task, seeds)
    return SubprocVecTaskEnv(suite, task, seeds, workers)
