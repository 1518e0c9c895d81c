"""The benchmark environments: protocol (fixed episodes, goal re-randomisation, seeding, action
scaling) and the fitness functions of every task."""

from __future__ import annotations

import numpy as np
import pytest

from stl_bench.envs.vec import VecTaskEnv, dmc_fitness, episode_success, metaworld_fitness
from stl_bench.tasks import TASKS, task_spec


def test_fitness_functions():
    # Meta-world: 1[success] - distance (m); DMC: the fraction of the target speed, clipped to [0, 1].
    np.testing.assert_allclose(metaworld_fitness(np.array([True, False]), np.array([0.02, 0.3])), [0.98, -0.3])
    np.testing.assert_allclose(dmc_fitness(np.array([-2.0, 0.0, 2.5, 5.0, 9.0]), 5.0), [0.0, 0.0, 0.5, 1.0, 1.0])
    assert episode_success(np.array([0, 1]), 500, "metaworld").tolist() == [False, True]
    assert episode_success(np.array([499, 500]), 1000, "dmc").tolist() == [False, True]


def test_every_task_has_a_fitness_and_hyper_parameters():
    assert {name for suite, name in TASKS if suite == "metaworld"} == {
        "hammer", "door-open", "button-press", "sweep-into", "drawer-open", "window-open",
    }  # fmt: skip
    assert {"walker", "cheetah", "quadruped"} <= {name for suite, name in TASKS if suite == "dmc"}
    assert (
        task_spec("metaworld", "door-open").sac.hidden_dim == 256 and task_spec("dmc", "walker").sac.hidden_dim == 1024
    )
    with pytest.raises(ValueError, match="valid tasks are"):
        task_spec("dmc", "humanoid")
    with pytest.raises(ValueError, match="valid suites are"):
        task_spec("atari", "pong")


def test_metaworld_expert_succeeds_and_fitness_rewards_it():
    from metaworld.policies import ENV_POLICY_MAP

    env = VecTaskEnv("metaworld", "door-open", [0])
    policy = ENV_POLICY_MAP["door-open-v3"]()
    obs = env.reset()
    fitness, success = [], []
    for _ in range(env.episode_steps):
        step = env.step(np.clip(policy.get_action(obs[0]), -1, 1)[None])
        obs = step.obs
        fitness.append(step.fitness[0])
        success.append(step.success[0])
    assert step.episode_done and any(success)
    # Before the door moves the fitness is minus the handle's distance to its goal; once open, ~1.
    assert fitness[0] < -0.4 and fitness[-1] > 0.9


def test_metaworld_goal_is_redrawn_every_episode_and_seeded():
    a, b = VecTaskEnv("metaworld", "door-open", [3]), VecTaskEnv("metaworld", "door-open", [3])
    goals_a = [a.reset()[0, -3:] for _ in range(3)]
    goals_b = [b.reset()[0, -3:] for _ in range(3)]
    np.testing.assert_array_equal(goals_a, goals_b)
    assert not np.allclose(goals_a[0], goals_a[1])
    state = a.rng_states()
    next_goal = a.reset()[0, -3:]
    a.set_rng_states(state)
    np.testing.assert_array_equal(a.reset()[0, -3:], next_goal)


def test_dmc_actions_are_rescaled_to_the_actuator_range_and_seeded():
    env = VecTaskEnv("dmc", "quadruped", [0, 1])
    obs = env.reset()
    assert obs.shape == (2, env.obs_dim) and env.action_dim == 12
    env.step(np.ones((2, env.action_dim)))
    physics = env._tasks[0]._env.physics
    np.testing.assert_allclose(physics.data.ctrl, physics.model.actuator_ctrlrange[:, 1])
    state = env.rng_states()
    first = env.reset()
    env.set_rng_states(state)
    np.testing.assert_array_equal(env.reset(), first)


def test_dmc_episode_is_1000_steps_and_fitness_follows_speed():
    env = VecTaskEnv("dmc", "cheetah", [0])
    env.reset()
    for t in range(1000):
        step = env.step(np.zeros((1, env.action_dim)))
        assert step.episode_done == (t == 999)
    speed = env._tasks[0].spec.speed(env._tasks[0]._env.physics)
    assert step.fitness[0] == pytest.approx(np.clip(speed / 10.0, 0, 1))


def test_bad_actions_are_rejected():
    env = VecTaskEnv("dmc", "walker", [0])
    env.reset()
    with pytest.raises(ValueError, match="actions must have shape"):
        env.step(np.zeros((2, env.action_dim)))


def test_worker_processes_give_the_same_steps():
    from stl_bench.envs.vec import SubprocVecTaskEnv

    seeds = [0, 1, 2]
    local = VecTaskEnv("dmc", "walker", seeds)
    remote = SubprocVecTaskEnv("dmc", "walker", seeds, workers=2)
    try:
        np.testing.assert_array_equal(local.reset(), remote.reset())
        actions = np.random.default_rng(0).uniform(-1, 1, (20, 3, local.action_dim))
        for i, action in enumerate(actions):
            # Every other step started in the workers and collected later, as the trainer does.
            if i % 2:
                a = local.step(action)
                remote.step_async(action)
                b = remote.step_wait()
            else:
                local.step_async(action)
                a, b = local.step_wait(), remote.step(action)
            np.testing.assert_array_equal(a.obs, b.obs)
            np.testing.assert_array_equal(a.reward, b.reward)
            np.testing.assert_array_equal(a.fitness, b.fitness)
        states = remote.rng_states()
        assert len(states) == 3
        first = remote.reset()
        remote.set_rng_states(states)
        np.testing.assert_array_equal(remote.reset(), first)
    finally:
        remote.close()


def test_step_wait_needs_a_step_async():
    env = VecTaskEnv("dmc", "walker", [0])
    env.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        env.step_wait()
