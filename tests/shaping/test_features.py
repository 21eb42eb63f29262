"""Feature maps: how removal and partners enter a reward model's input."""

from __future__ import annotations

import pytest
import torch

from egr_gp.shaping.features import FeatureConfig, counterfactual_features


def test_features_express_removal_and_partners():
    positions = torch.tensor([[[5.0, 5.0], [6.0, 5.0], [20.0, 20.0]]])
    x, xm, xp = counterfactual_features(
        FeatureConfig(count_radius=3.0), positions, None, 2, world=(30.0, 30.0)
    )
    k_max = 3 + 2
    torch.testing.assert_close(x[0, :, 2], torch.tensor([2.0, 2.0, 1.0]) / k_max)
    torch.testing.assert_close(xm[0, :, 2], torch.tensor([1.0, 1.0, 0.0]) / k_max)
    torch.testing.assert_close(
        xp[0, :, :, 2], torch.tensor([[3.0, 4.0], [3.0, 4.0], [2.0, 3.0]]) / k_max
    )
    torch.testing.assert_close(x[0, :, :2], positions[0] / 30.0)
    obs = torch.rand(1, 3, 8)
    s, sm, sp = counterfactual_features(
        FeatureConfig(kind="sensors"), positions, obs, 2, world=(30.0, 30.0)
    )
    raw = lambda f: f / (1 - f)  # noqa: E731 - invert the squash
    torch.testing.assert_close(raw(s[..., 4:]) - raw(sm[..., 4:]), torch.full((1, 3, 4), 0.25))
    torch.testing.assert_close(raw(sp[..., 1, 4:]) - raw(s[..., 4:]), torch.full((1, 3, 4), 0.5))
    torch.testing.assert_close(s[..., :4], sm[..., :4])


def test_a_count_cap_folds_counts_beyond_it_onto_it():
    """Cap 3 (the coupling): counts 1, 2, 3 map to 1/3, 2/3, 1 and every larger one to 1."""
    positions = torch.tensor([[[5.0, 5.0], [6.0, 5.0], [5.0, 6.0], [6.0, 6.0], [20.0, 20.0]]])
    x, xm, xp = counterfactual_features(
        FeatureConfig(count_radius=3.0, count_cap=3), positions, None, 2, world=(30.0, 30.0)
    )
    torch.testing.assert_close(x[0, :, 2], torch.tensor([1.0, 1.0, 1.0, 1.0, 1 / 3]))  # 4 -> 3
    torch.testing.assert_close(xm[0, :, 2], torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0]))  # 3, 0
    torch.testing.assert_close(xp[0, 4, :, 2], torch.tensor([2 / 3, 1.0]))
    assert float(xp.max()) <= 1.0  # no partner query beyond the cap
    with pytest.raises(ValueError, match="count_cap"):
        counterfactual_features(FeatureConfig(count_cap=-1), positions, None, 2, world=(30.0, 30.0))
