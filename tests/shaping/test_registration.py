"""Feature maps and reward rules added by registration: every consumer reads the registry."""

from __future__ import annotations

import pytest
import torch

from egr_gp.models import SparseGPConfig, TeamGPConfig
from egr_gp.shaping import REWARD_RULES, RewardRule, register_reward_rule
from egr_gp.shaping.counterfactuals import Counterfactuals
from egr_gp.shaping.features import (
    FEATURE_MAPS,
    FeatureConfig,
    FeatureMap,
    PositionCount,
    feature_dim,
    feature_map_class,
    make_feature_map,
    register_feature_map,
    team_feature_kinds,
    validate_feature_config,
)
from egr_gp.shaping.rules import Shaped, check_reward_model, difference
from egr_gp.training.config import RewardConfig


class Scaled(FeatureMap):
    """``[x / W, y / H]`` with no count: ``z_{-i}`` and ``z_{+n}`` equal ``z``."""

    dim = 2

    def __call__(self, positions, obs, max_partners, *, layout=None):
        wh = torch.tensor(self.world, dtype=positions.dtype)
        x = positions / wh
        return x, x.clone(), x.unsqueeze(-2).expand(*x.shape[:-1], max_partners, 2)


@pytest.fixture
def scaled():
    cls = register_feature_map("test_scaled")(Scaled)  # the decorator form
    yield cls
    del FEATURE_MAPS["test_scaled"]


def test_a_registered_map_is_read_by_every_consumer(scaled):
    assert scaled.kind == "test_scaled" and feature_map_class("test_scaled") is Scaled
    assert feature_dim("test_scaled") == 2
    validate_feature_config(FeatureConfig(kind="test_scaled"))
    fmap = make_feature_map(FeatureConfig(kind="test_scaled"), world=(20.0, 10.0))
    x, x_minus, x_plus = fmap(torch.tensor([[[10.0, 5.0], [20.0, 0.0]]]), None, 3)
    torch.testing.assert_close(x, torch.tensor([[[0.5, 0.5], [1.0, 0.0]]]))
    assert x_plus.shape == (1, 2, 3, 2)
    # not a team map: the team rule refuses it, naming the maps that are
    assert "test_scaled" not in team_feature_kinds()
    team = RewardConfig(kind="egr_team", features=FeatureConfig(kind="test_scaled"))
    with pytest.raises(ValueError, match=r"features.kind must be one of \('position_count'"):
        check_reward_model(team, TeamGPConfig())
    per_rover = RewardConfig(kind="egr", features=FeatureConfig(kind="test_scaled"))
    check_reward_model(per_rover, SparseGPConfig())


def test_a_registered_count_map_gives_team_states():
    @register_feature_map("test_count")
    class Count(PositionCount):
        pass

    try:
        assert "test_count" in team_feature_kinds() and Count.kind == "test_count"
        team = RewardConfig(kind="egr_team", features=FeatureConfig(kind="test_count"))
        check_reward_model(team, TeamGPConfig())
        assert PositionCount.kind == "position_count"  # the parent keeps its own kind
    finally:
        del FEATURE_MAPS["test_count"]


def test_feature_map_registration_refuses_what_no_model_could_read(scaled):
    with pytest.raises(ValueError, match="'test_scaled' is already registered"):
        register_feature_map("test_scaled", Scaled)

    class NoDim(FeatureMap):
        def __call__(self, positions, obs, max_partners, *, layout=None):
            raise NotImplementedError

    with pytest.raises(ValueError, match="must set dim"):
        register_feature_map("test_nodim", NoDim)
    with pytest.raises(TypeError, match="must be a FeatureMap subclass"):
        register_feature_map("test_dict", dict)
    with pytest.raises(ValueError, match="features.kind must be one of .*'test_scaled'.*'nope'"):
        feature_map_class("nope")


def _half_d(cf: Counterfactuals, n_rovers: int, threshold: float) -> Shaped:
    shaped = difference(cf, n_rovers, threshold)
    return shaped._replace(reward=shaped.reward / 2)


def test_a_registered_rule_is_checked_and_shapes_rewards():
    rule = register_reward_rule("test_half_d", RewardRule("true", True, False, _half_d))
    try:
        assert REWARD_RULES["test_half_d"] is rule
        check_reward_model(RewardConfig(kind="test_half_d"), None)  # reads no model
        g = torch.tensor([[3.0]], dtype=torch.float64)
        cf = Counterfactuals(g, torch.tensor([[[1.0, 2.0]]], dtype=torch.float64), None, None)
        torch.testing.assert_close(rule.shape(cf, 2, 0.0).reward, torch.tensor([[[1.0, 0.5]]]))
        with pytest.raises(ValueError, match="'test_half_d' is already registered"):
            register_reward_rule("test_half_d", rule)
    finally:
        del REWARD_RULES["test_half_d"]


@pytest.mark.parametrize(
    "rule, match",
    [
        (RewardRule("true", True, True, _half_d, model="gp"), "source 'true' with model 'gp'"),
        (RewardRule("model", True, True, _half_d), "source 'model' with model None"),
        (RewardRule("oracle", True, True, _half_d), "source 'oracle'"),
        (RewardRule("model", True, True, _half_d, model="gp"), "instantaneous"),
        (RewardRule("true", True, True, _half_d, timings=("daily",)), "timings must be"),
    ],
)
def test_rule_registration_refuses_sources_and_models_the_trainer_lacks(rule, match):
    with pytest.raises(ValueError, match=match):
        register_reward_rule("test_bad", rule)
    assert "test_bad" not in REWARD_RULES


def test_the_rules_that_read_a_model_refuse_none_and_the_others_take_none():
    for kind in ("g", "d", "dpp", "nn"):
        check_reward_model(RewardConfig(kind=kind), None)
    with pytest.raises(ValueError, match=r"reward.kind=egr needs a GP per rover \(model=exact"):
        check_reward_model(RewardConfig(kind="egr"), None)
    team = RewardConfig(kind="egr_team", features=FeatureConfig(kind="poi_relative"))
    with pytest.raises(ValueError, match="reward.kind=egr_team needs model=team"):
        check_reward_model(team, None)
