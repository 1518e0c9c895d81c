"""Query selection picks the pairs its score says are most informative."""

from __future__ import annotations

import torch

from go1_stl.pbrl import RewardModel, RewardModelCfg, disagreement_scores, entropy_scores, select_queries
from tests.pbrl.synthetic import INPUT_DIM, random_segments, true_reward


def _briefly_trained_model() -> RewardModel:
    """Members trained on 30 labelled pairs: they agree on some pairs and disagree on others."""
    model = RewardModel(RewardModelCfg(hidden_dims=(32, 32), tl_epochs=5), INPUT_DIM, "cpu", seed=0)
    seg0, seg1 = random_segments(30, 10, seed=10), random_segments(30, 10, seed=11)
    labels = (true_reward(seg1).sum(-1) > true_reward(seg0).sum(-1)).float()
    model.train_tl(seg0, seg1, labels)
    return model


def test_disagreement_picks_higher_ensemble_std_than_uniform():
    model = _briefly_trained_model()
    seg0, seg1 = random_segments(1000, 10, seed=12), random_segments(1000, 10, seed=13)
    std = disagreement_scores(model, seg0, seg1)
    chosen = select_queries("disagreement", model, seg0, seg1, 100)
    uniform = select_queries("uniform", model, seg0, seg1, 100)
    assert float(std[chosen].mean()) > float(std[uniform].mean())
    assert float(std[chosen].min()) >= float(std.sort(descending=True).values[99])  # exactly the top 100


def test_entropy_picks_more_uncertain_pairs_than_uniform():
    model = _briefly_trained_model()
    seg0, seg1 = random_segments(1000, 10, seed=14), random_segments(1000, 10, seed=15)
    entropy = entropy_scores(model, seg0, seg1)
    chosen = select_queries("entropy", model, seg0, seg1, 100)
    uniform = select_queries("uniform", model, seg0, seg1, 100)
    assert float(entropy[chosen].mean()) > float(entropy[uniform].mean())
    assert float(entropy.max()) <= torch.log(torch.tensor(2.0)).item() + 1e-6
