"""The scripted teacher labels as B-Pref specifies (Eq. 3–5) and never exceeds its budget."""

from __future__ import annotations

import math

import pytest
import torch

from go1_stl.pbrl import LABEL_EQUAL, LABEL_SIGMA0, LABEL_SIGMA1, LABEL_SKIP, ScriptedTeacher, TeacherCfg


def _random_pairs(count: int, horizon: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(count, horizon, generator=generator), torch.randn(count, horizon, generator=generator)


class TestMistakes:
    @pytest.mark.parametrize("epsilon", [0.1, 0.2])
    def test_flip_rate_matches_epsilon(self, epsilon):
        reward0, reward1 = _random_pairs(10_000, 5, seed=1)
        rational = (reward1.sum(-1) > reward0.sum(-1)).float()
        teacher = ScriptedTeacher(TeacherCfg(feedback_budget=10_000, mistake_probability=epsilon), seed=7)
        labels = teacher.label(reward0, reward1)
        flip_rate = float((labels != rational).float().mean())
        assert abs(flip_rate - epsilon) <= 0.015
        assert teacher.mistakes == int((labels != rational).sum())

    def test_no_mistakes_is_rational(self):
        reward0, reward1 = _random_pairs(1000, 5, seed=2)
        labels = ScriptedTeacher(TeacherCfg(feedback_budget=1000)).label(reward0, reward1)
        assert torch.equal(labels, (reward1.sum(-1) > reward0.sum(-1)).float())


class TestRationality:
    def test_myopic_hand_computed(self):
        # H = 3, gamma = 0.5: weights gamma^(H-t) = (0.25, 0.5, 1) for t = 1, 2, 3.
        # sigma0 = (1, 0, 0): myopic 0.25, plain sum 1.0.  sigma1 = (0, 0, 0.3): myopic 0.3, sum 0.3.
        reward0 = torch.tensor([[1.0, 0.0, 0.0]])
        reward1 = torch.tensor([[0.0, 0.0, 0.3]])
        myopic = ScriptedTeacher(TeacherCfg(feedback_budget=2, gamma=0.5))
        assert myopic.myopic_returns(reward0).item() == pytest.approx(0.25)
        assert myopic.myopic_returns(reward1).item() == pytest.approx(0.3)
        assert myopic.label(reward0, reward1).item() == LABEL_SIGMA1  # the late reward wins
        far_sighted = ScriptedTeacher(TeacherCfg(feedback_budget=1, gamma=1.0))
        assert far_sighted.label(reward0, reward1).item() == LABEL_SIGMA0  # the plain sum wins

    def test_stochastic_beta_follows_bradley_terry(self):
        # Return difference 1 with beta = 1: P[sigma1 preferred] = 1 / (1 + e^-1) = 0.7311.
        count = 10_000
        reward0 = torch.zeros(count, 4)
        reward1 = torch.full((count, 4), 0.25)
        labels = ScriptedTeacher(TeacherCfg(feedback_budget=count, beta=1.0), seed=3).label(reward0, reward1)
        expected = 1.0 / (1.0 + math.exp(-1.0))
        assert abs(float(labels.mean()) - expected) <= 0.015


class TestThresholds:
    def test_equal_threshold(self):
        # Returns 1.0 vs 1.2 (|diff| 0.2 < 0.5): equal; 1.0 vs 2.0: strict.
        reward0 = torch.tensor([[0.5, 0.5], [0.5, 0.5]])
        reward1 = torch.tensor([[0.6, 0.6], [1.0, 1.0]])
        teacher = ScriptedTeacher(TeacherCfg(feedback_budget=2, equal_threshold=0.5, mistake_probability=1.0))
        labels = teacher.label(reward0, reward1)
        assert labels.tolist() == [LABEL_EQUAL, LABEL_SIGMA0]  # equal is never flipped; the strict one is
        assert teacher.label_counts["equal"] == 1 and teacher.mistakes == 1

    def test_skip_threshold(self):
        # Skip when both returns are below -5: (-6, -7) skipped, (-6, -4) answered.
        reward0 = torch.tensor([[-3.0, -3.0], [-3.0, -3.0]])
        reward1 = torch.tensor([[-3.5, -3.5], [-2.0, -2.0]])
        teacher = ScriptedTeacher(TeacherCfg(feedback_budget=2, skip_threshold=-5.0))
        assert teacher.label(reward0, reward1).tolist() == [LABEL_SKIP, LABEL_SIGMA1]
        assert teacher.feedback_used == 2  # skipped queries were asked, so they count

    def test_defaults_never_skip_or_equal(self):
        reward0, reward1 = _random_pairs(500, 3, seed=4)
        labels = ScriptedTeacher(TeacherCfg(feedback_budget=500)).label(reward0, reward1)
        assert set(labels.unique().tolist()) <= {LABEL_SIGMA0, LABEL_SIGMA1}


class TestBudget:
    def test_budget_is_never_exceeded(self):
        teacher = ScriptedTeacher(TeacherCfg(feedback_budget=100))
        for _ in range(3):
            teacher.label(*_random_pairs(30, 4, seed=5))
        assert teacher.feedback_used == 90
        with pytest.raises(ValueError, match="num_queries .*remaining feedback budget"):
            teacher.label(*_random_pairs(30, 4, seed=6))
        assert teacher.feedback_used == 90
        teacher.label(*_random_pairs(10, 4, seed=6))
        assert teacher.feedback_used == 100 and teacher.feedback_remaining == 0
        with pytest.raises(ValueError):
            teacher.label(*_random_pairs(1, 4, seed=6))
        assert teacher.feedback_used == 100
