"""Reward models: each of A agents owns an independent model of the broadcast system reward.

All models share one batched interface (:class:`~egr_gp.models.base.RewardModel`):
``observe(x [A, S, D], y [A, S])``, ``fit()``, ``predict(x [A, Q, D]) -> (mean, std) [A, Q]``,
``state_dict`` / ``load_state_dict``, ``prior_std()``, ``reward_scale`` and ``stats()``.

* :class:`ExactGPRewardModel`: a batched GPyTorch ``ExactGP`` over a bounded memory, with its own
  cached Cholesky factor.
* :class:`SparseGPRewardModel`: a sparse GP with fixed inducing points and running sufficient
  statistics; cost per observation independent of the data seen.
* :class:`NeuralRewardModel`: the paper's neural baseline (mean only).
* :class:`TeamGPRewardModel`: one additive GP of the team reward over the joint state, fitted
  centrally (``G ~ sum_i f(s_i) + noise``); not a :class:`RewardModel` (its constructor is
  ``(n_groups, dim, config, *, seeds, device)`` and it predicts sums of terms), read only by the
  team counterfactual source (:mod:`egr_gp.shaping.team_counterfactuals`).

The options of the ``model`` group are registered by kind (:mod:`egr_gp.models.registry`):
:data:`REWARD_MODELS` holds the per-rover models (``exact``, ``sparse``, and any
:func:`register_reward_model` adds), :data:`TEAM_MODELS` the team models (``team``,
:func:`register_team_model`); only the reward rules whose ``model`` is ``team`` take a team
model, and the config checks give those rules that model and no other. The true
counterfactuals ("D++ with the functional form") are not a model: they are a counterfactual
source, :class:`egr_gp.shaping.TrueCounterfactuals`.
"""

from __future__ import annotations

from egr_gp.models.base import RewardModel
from egr_gp.models.exact import ExactGPConfig, ExactGPRewardModel, validate_exact_config
from egr_gp.models.gp import GPHyperConfig
from egr_gp.models.neural import NeuralConfig, NeuralRewardModel
from egr_gp.models.registry import (
    REWARD_MODELS,
    TEAM_MODELS,
    ModelSpec,
    model_kinds,
    model_spec,
    register_reward_model,
    register_team_model,
)
from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel, validate_sparse_config
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel, validate_team_config

__all__ = [
    "REWARD_MODELS",
    "TEAM_MODELS",
    "ModelSpec",
    "model_kinds",
    "model_spec",
    "register_reward_model",
    "register_team_model",
    "RewardModel",
    "GPHyperConfig",
    "ExactGPConfig",
    "ExactGPRewardModel",
    "validate_exact_config",
    "SparseGPConfig",
    "SparseGPRewardModel",
    "validate_sparse_config",
    "NeuralConfig",
    "NeuralRewardModel",
    "TeamGPConfig",
    "TeamGPRewardModel",
    "validate_team_config",
]
