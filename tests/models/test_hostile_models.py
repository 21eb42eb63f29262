"""Hostile inputs to the reward models: rewards near the float64 limit, empty observations."""

from __future__ import annotations

import pytest
import torch

from egr_gp.models import ExactGPRewardModel, NeuralRewardModel, SparseGPConfig, SparseGPRewardModel


@pytest.mark.parametrize("scale", [1e200, 1e-200])
@pytest.mark.parametrize("make", ["exact", "sparse"])
def test_gps_with_extreme_reward_scales_keep_finite_calibrated_means(make, scale):
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(2, 80, 3, generator=gen, dtype=torch.float64)
    y = scale * (1.0 + x[..., 0])
    model = (
        ExactGPRewardModel(2, 3)
        if make == "exact"
        else SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16))
    )
    model.observe(x, y)
    model.fit()
    mean, std = model.predict(x[:, :10])
    assert torch.isfinite(mean).all() and torch.isfinite(std).all()
    assert ((mean / scale - (1.0 + x[:, :10, 0])).abs() < 0.2).all()
    assert 0.5 < model.reward_scale / scale < 2.5


@pytest.mark.parametrize("make", [ExactGPRewardModel, SparseGPRewardModel, NeuralRewardModel])
def test_observing_no_points_changes_nothing(make):
    model = make(2, 3)
    before = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    model.observe(torch.zeros(2, 0, 3, dtype=torch.float64), torch.zeros(2, 0, dtype=torch.float64))
    after = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    assert model.n_seen == 0
    for a, b in zip(before, after, strict=True):
        torch.testing.assert_close(a, b)


def test_the_neural_baseline_refuses_targets_beyond_float32():
    model = NeuralRewardModel(1, 2)
    with pytest.raises(ValueError, match="trains in float32"):
        model.observe(
            torch.rand(1, 5, 2, dtype=torch.float64), torch.full((1, 5), 1e200, dtype=torch.float64)
        )
