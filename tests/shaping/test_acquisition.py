"""Optimism on BoTorch's acquisition API: clip units and agreement with BoTorch's UCB."""

from __future__ import annotations

import torch

from egr_gp.models import ExactGPRewardModel
from egr_gp.shaping.acquisition import OptimisticUCB, RewardModelAdapter


def test_std_units_reward_scale_scales_the_clip_range():
    model = ExactGPRewardModel(2, 3)
    mean = torch.zeros(2, 4, dtype=torch.float64)
    std = torch.tensor([0.01, 0.05, 0.2, 1.0], dtype=torch.float64).expand(2, 4)
    absolute = OptimisticUCB(RewardModelAdapter(model), 1.0).optimistic(mean, std)
    torch.testing.assert_close(absolute, std.clamp(0.4, 1.2))
    scaled = OptimisticUCB(RewardModelAdapter(model), 1.0, std_unit=0.1).optimistic(mean, std)
    torch.testing.assert_close(scaled, std.clamp(0.04, 0.12))
