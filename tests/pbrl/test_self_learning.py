"""B_S / B_F classification: by trajectory fitness against δ (never including the trajectory being
classified), and a trajectory recorded as failed goes to B_F whatever its fitness."""

from __future__ import annotations

import torch

from go1_stl.pbrl import SelfLearning, SelfLearningCfg, TrajectoryRing

HORIZON, LENGTH = 4, 10


def _classify(failed_env: int | None) -> SelfLearning:
    """Two envs with the same fitness (1 per step) and 10-step trajectories; env `failed_env` ends each
    of its trajectories in failure (and claims failure mid-trajectory too, which must not count)."""
    ring = TrajectoryRing(num_envs=2, input_dim=1, steps_per_env=40, device=torch.device("cpu"))
    for t in range(3 * LENGTH):
        done = torch.full((2,), (t + 1) % LENGTH == 0)
        failed = None if failed_env is None else torch.arange(2) == failed_env
        ring.record(torch.arange(2.0).unsqueeze(1), torch.zeros(2), torch.ones(2), done, failed)
    cfg = SelfLearningCfg(delta_mode="fixed", delta=0.5, fitness_reduction="mean", segments_per_trajectory=2,
                          min_success_segments=1)  # fmt: skip
    learner = SelfLearning(cfg, HORIZON, input_dim=1, device=torch.device("cpu"))
    learner.harvest(ring)
    return learner


def _envs(store) -> set[int]:
    return set(store.inputs[: len(store), :, 0].flatten().long().tolist())


def test_fitness_above_delta_is_advantageous():
    learner = _classify(failed_env=None)
    assert _envs(learner.success) == {0, 1} and len(learner.failure) == 0
    assert learner.counts["success_trajectories"] == 6 and learner.counts["failed_trajectories"] == 0


def test_a_failed_trajectory_is_disadvantageous_whatever_its_fitness():
    learner = _classify(failed_env=0)
    assert _envs(learner.success) == {1} and _envs(learner.failure) == {0}
    assert learner.counts["success_trajectories"] == 3 and learner.counts["failed_trajectories"] == 3


def _split_by_quantile(fitness_sequence: list[float], harvest_each: bool) -> tuple[set[int], set[int], list[float]]:
    """Trajectories of LENGTH steps with constant per-step fitness F_i (one env; trajectory i's inputs hold
    i), classified with δ the median of the earlier ones. Returns the trajectories in B_S, in B_F, and the
    δ of every harvest."""
    ring = TrajectoryRing(
        num_envs=1, input_dim=1, steps_per_env=LENGTH * len(fitness_sequence), device=torch.device("cpu")
    )
    cfg = SelfLearningCfg(delta_mode="quantile", delta_quantile=0.5, fitness_reduction="mean", fitness_history=10,
                          segments_per_trajectory=1, min_success_segments=1)  # fmt: skip
    learner = SelfLearning(cfg, HORIZON, input_dim=1, device=torch.device("cpu"))
    deltas = []
    for index, fitness in enumerate(fitness_sequence):
        for t in range(LENGTH):
            done = torch.tensor([t == LENGTH - 1])
            ring.record(torch.tensor([[float(index)]]), torch.zeros(1), torch.tensor([fitness]), done)
        if harvest_each:
            learner.harvest(ring)
            deltas.append(learner.delta)
    if not harvest_each:
        learner.harvest(ring)
        deltas.append(learner.delta)
    return _envs(learner.success), _envs(learner.failure), deltas


def test_the_quantile_threshold_excludes_the_trajectory_it_classifies():
    """F = 1, 5, 3, 2, 4 one after another: the first has nothing to be compared with (neither store; the
    old rule put it in B_S, its own F being the whole history), then δ = median of the earlier F:
    5 > 1 (B_S), 3 = median(1, 5) = 3 (not above: B_F), 2 < 3 (B_F), 4 > median(1, 5, 3, 2) = 2.5 (B_S)."""
    success, failure, deltas = _split_by_quantile([1.0, 5.0, 3.0, 2.0, 4.0], harvest_each=True)
    assert success == {1, 4} and failure == {2, 3}
    assert deltas[1:] == [1.0, 3.0, 3.0, 2.5] and deltas[0] != deltas[0]  # NaN first


def test_a_tie_at_the_quantile_goes_to_the_failure_store():
    """Meta-world's early episodes: most leave the object where it was, so their F ties at one value, which
    becomes δ. Only the episode that moved the object towards its goal is advantageous; the tie and the
    episode that pushed it away are not (with "F ≥ δ" the whole tie went to B_S)."""
    untouched, towards, away = -0.5, -0.25, -0.75
    sequence = [untouched] * 6 + [towards, untouched, away, untouched]
    success, failure, deltas = _split_by_quantile(sequence, harvest_each=True)
    assert success == {6} and failure == {1, 2, 3, 4, 5, 7, 8, 9}
    assert deltas[6] == untouched


def test_trajectories_finishing_together_are_compared_with_earlier_ones_only():
    success, failure, deltas = _split_by_quantile([1.0, 5.0, 3.0], harvest_each=False)
    assert success == set() and failure == set() and deltas[0] != deltas[0]
    success, failure, _ = _split_by_quantile([1.0, 5.0, 3.0, 2.0], harvest_each=True)
    assert 0 not in success | failure and success | failure == {1, 2, 3}


def test_old_state_without_the_failed_count_loads():
    learner = _classify(failed_env=None)
    state = learner.state_dict()
    del state["counts"]["failed_trajectories"]
    learner.load_state_dict(state)
    assert learner.stats()["sl_failed_trajectories"] == 0.0


def test_the_teacher_anchor_keeps_the_labels_that_sl_alone_overrules():
    """SL ranks by feature 0, the teacher's pairs by feature 1 against feature 0: SL alone forgets them,
    SL with the anchor learns a reward that satisfies both."""
    from go1_stl.pbrl import LABEL_SIGMA1, BufferCfg, RewardModelCfg, SegmentBatch, STLPbRL, STLPbRLCfg

    def segments(f0: float, f1: float, count: int = 64) -> torch.Tensor:
        out = 0.1 * torch.randn(count, HORIZON, 2, generator=torch.Generator().manual_seed(int(10 * f0 + f1)))
        out[..., 0] += f0
        out[..., 1] += f1
        return out

    def trained(weight: float) -> tuple[float, float]:
        cfg = STLPbRLCfg(
            reward_model=RewardModelCfg(hidden_dims=(32, 32), normalization="none"),
            buffer=BufferCfg(segment_length=HORIZON, max_episode_steps=LENGTH),
            self_learning=SelfLearningCfg(batch_size=32, teacher_anchor_weight=weight),
        )
        stl = STLPbRL(cfg, input_dim=2, num_envs=1, device="cpu")
        stl.labelled.add(segments(1.0, -1.0), segments(-1.0, 1.0), torch.full((64,), float(LABEL_SIGMA1)))
        no_reward = torch.zeros(64, HORIZON)
        stl.self_learning.success.add(SegmentBatch(segments(1.0, 0.0), no_reward, no_reward), torch.ones(64))
        stl.self_learning.failure.add(SegmentBatch(segments(-1.0, 0.0), no_reward, no_reward), torch.zeros(64))
        for _ in range(200):
            sl_accuracy = stl.self_learning.update(stl.reward_model, None, stl._teacher_anchor())["sl_accuracy"]
        return sl_accuracy, stl.reward_model.ranking_accuracy(*stl.labelled.view())

    sl_alone, labels_alone = trained(0.0)
    sl_anchored, labels_anchored = trained(1.0)
    assert sl_alone == 1.0 and labels_alone < 0.5
    assert sl_anchored == 1.0 and labels_anchored == 1.0


def _ring_of(trajectories: list[tuple[list[float], bool]]) -> TrajectoryRing:
    """One env; trajectory i's inputs hold i; its per-step fitness and whether a step succeeded."""
    length = len(trajectories[0][0])
    ring = TrajectoryRing(num_envs=1, input_dim=1, steps_per_env=length * len(trajectories), device=torch.device("cpu"))
    for index, (fitness, success) in enumerate(trajectories):
        for t, value in enumerate(fitness):
            done = torch.tensor([t == length - 1])
            succeeded = torch.tensor([success and t == length // 2])  # one successful step mid-trajectory
            ring.record(
                torch.tensor([[float(index)]]), torch.zeros(1), torch.tensor([value]), done, succeeded=succeeded
            )
    return ring


def test_the_success_split_follows_the_recorded_flag_whatever_the_fitness():
    """The authors' Meta-world rule: a trajectory with a successful step is advantageous."""
    ring = _ring_of([([0.0] * LENGTH, True), ([1.0] * LENGTH, False), ([0.5] * LENGTH, True)])
    cfg = SelfLearningCfg(delta_mode="success", segments_per_trajectory=2, min_success_segments=1)
    learner = SelfLearning(cfg, HORIZON, input_dim=1, device=torch.device("cpu"))
    learner.harvest(ring)
    assert _envs(learner.success) == {0, 2} and _envs(learner.failure) == {1}
    assert learner.counts["success_trajectories"] == 2


def test_the_segment_split_judges_each_segment_by_its_mean_fitness():
    """The authors' DMControl rule: segment mean f > 0.95 -> B_S, <= 0.80 -> B_F, between: neither. A
    trajectory whose first half is at 1.0 and second half at 0.0 gives segments to both stores."""
    half = LENGTH // 2
    ring = _ring_of([([1.0] * LENGTH, False), ([0.9] * LENGTH, False), ([0.5] * LENGTH, False),
                     ([1.0] * half + [0.0] * half, False)])  # fmt: skip
    cfg = SelfLearningCfg(delta_mode="segment", segments_per_trajectory=20, min_success_segments=1)
    learner = SelfLearning(cfg, HORIZON, input_dim=1, device=torch.device("cpu"))
    learner.harvest(ring)
    assert _envs(learner.success) == {0, 3} and _envs(learner.failure) == {2, 3}
    stored = torch.cat([learner.success.inputs[: len(learner.success)], learner.failure.inputs[: len(learner.failure)]])
    assert 1 not in stored.flatten().long().tolist()  # mean 0.9: neither store
