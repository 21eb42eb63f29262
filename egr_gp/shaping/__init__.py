"""Shaping: from rollouts to each rover's per-step reward.

* :mod:`~egr_gp.shaping.features`: what a reward model sees, and how ``z_{-i}`` / ``z_{+n}``
  enter it.
* :mod:`~egr_gp.shaping.acquisition`: UCB-style optimism on BoTorch's model API.
* :mod:`~egr_gp.shaping.stepping_stones`: eqs. 11-13 and Algorithm 1.
* :mod:`~egr_gp.shaping.counterfactuals`, :mod:`~egr_gp.shaping.model_counterfactuals`,
  :mod:`~egr_gp.shaping.team_counterfactuals`: the counterfactual sources (the functional form,
  a learned model per rover, one team model), the one seam every reward goes through.
* :mod:`~egr_gp.shaping.rules`: the table from reward kind to source and rule.

A feature map (:func:`register_feature_map`) and a reward rule (:func:`register_reward_rule`)
are added by a class or a :class:`RewardRule` and one call, from any module.
"""

from egr_gp.shaping.counterfactuals import Counterfactuals, Rollout, TrueCounterfactuals
from egr_gp.shaping.features import (
    FEATURE_MAPS,
    FeatureConfig,
    FeatureMap,
    register_feature_map,
)
from egr_gp.shaping.model_counterfactuals import (
    ModelCounterfactuals,
    ModelEstimates,
    model_estimates,
    model_posterior,
)
from egr_gp.shaping.rules import REWARD_RULES, RewardRule, register_reward_rule
from egr_gp.shaping.stepping_stones import (
    STD_UNITS,
    Shaped,
    ShapingConfig,
    algorithm1,
    validate_shaping_config,
)
from egr_gp.shaping.team_counterfactuals import TeamCounterfactuals

__all__ = [
    "FEATURE_MAPS",
    "REWARD_RULES",
    "STD_UNITS",
    "Counterfactuals",
    "FeatureConfig",
    "FeatureMap",
    "ModelCounterfactuals",
    "ModelEstimates",
    "RewardRule",
    "Rollout",
    "Shaped",
    "ShapingConfig",
    "TeamCounterfactuals",
    "TrueCounterfactuals",
    "algorithm1",
    "model_estimates",
    "model_posterior",
    "register_feature_map",
    "register_reward_rule",
    "validate_shaping_config",
]
