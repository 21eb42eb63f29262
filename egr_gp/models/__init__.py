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

``GP_MODELS`` maps each GP config's ``kind`` (the Hydra ``model`` group option) to its config,
model class and range check. ``team`` is registered like the others (``model=team``) but is no
per-rover model: only the reward rules whose ``model`` is ``team`` take it, and the config
checks give those rules that model and no other (``ROVER_GP_KINDS``: the per-rover ones). The
true counterfactuals ("D++ with the functional form") are not a model: they are a
counterfactual source, :class:`egr_gp.shaping.TrueCounterfactuals`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from egr_gp.models.base import RewardModel
from egr_gp.models.exact import ExactGPConfig, ExactGPRewardModel, validate_exact_config
from egr_gp.models.gp import GPHyperConfig
from egr_gp.models.neural import NeuralConfig, NeuralRewardModel
from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel, validate_sparse_config
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel, validate_team_config


class GPModel(NamedTuple):
    """A GP reward model option: its config (the Hydra schema), class and range check."""

    config: type[GPHyperConfig]
    model: type[RewardModel] | type[TeamGPRewardModel]
    validate: Callable[[GPHyperConfig], None]


GP_MODELS: dict[str, GPModel] = {
    "exact": GPModel(ExactGPConfig, ExactGPRewardModel, validate_exact_config),
    "sparse": GPModel(SparseGPConfig, SparseGPRewardModel, validate_sparse_config),
    "team": GPModel(TeamGPConfig, TeamGPRewardModel, validate_team_config),
}
# the GP options that are one model per rover (RewardModel): the ``gp`` rules' models
ROVER_GP_KINDS = tuple(k for k, spec in GP_MODELS.items() if issubclass(spec.model, RewardModel))

__all__ = [
    "GP_MODELS",
    "GPModel",
    "ROVER_GP_KINDS",
    "RewardModel",
    "GPHyperConfig",
    "ExactGPConfig",
    "ExactGPRewardModel",
    "SparseGPConfig",
    "SparseGPRewardModel",
    "NeuralConfig",
    "NeuralRewardModel",
    "TeamGPConfig",
    "TeamGPRewardModel",
    "validate_team_config",
]
