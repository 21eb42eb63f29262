"""Reward models: each of A agents owns an independent model of the broadcast system reward.

All models share one batched interface (:class:`~egr_gp.models.base.RewardModel`):
``observe(x [A, S, D], y [A, S])``, ``fit()``, ``predict(x [A, Q, D]) -> (mean, std) [A, Q]``,
``state_dict`` / ``load_state_dict``, ``prior_std()``, ``reward_scale`` and ``stats()``.

* :class:`ExactGPRewardModel`: a batched GPyTorch ``ExactGP`` over a bounded memory, with its own
  cached Cholesky factor.
* :class:`SparseGPRewardModel`: a sparse GP with fixed inducing points and running sufficient
  statistics; cost per observation independent of the data seen.
* :class:`NeuralRewardModel`: the paper's neural baseline (mean only).

``GP_MODELS`` maps each GP config's ``kind`` (the Hydra ``model`` group option) to its config,
model class and range check. The true counterfactuals ("D++ with the functional form") are not a
model: they are a counterfactual source, :class:`egr_gp.shaping.TrueCounterfactuals`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from egr_gp.models.base import RewardModel
from egr_gp.models.exact import ExactGPConfig, ExactGPRewardModel, validate_exact_config
from egr_gp.models.gp import GPHyperConfig
from egr_gp.models.neural import NeuralConfig, NeuralRewardModel
from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel, validate_sparse_config


class GPModel(NamedTuple):
    """A GP reward model option: its config (the Hydra schema), class and range check."""

    config: type[GPHyperConfig]
    model: type[RewardModel]
    validate: Callable[[GPHyperConfig], None]


GP_MODELS: dict[str, GPModel] = {
    "exact": GPModel(ExactGPConfig, ExactGPRewardModel, validate_exact_config),
    "sparse": GPModel(SparseGPConfig, SparseGPRewardModel, validate_sparse_config),
}

__all__ = [
    "GP_MODELS",
    "GPModel",
    "RewardModel",
    "GPHyperConfig",
    "ExactGPConfig",
    "ExactGPRewardModel",
    "SparseGPConfig",
    "SparseGPRewardModel",
    "NeuralConfig",
    "NeuralRewardModel",
    "OracleRewardModel",
]


def __getattr__(name: str):
    # Compatibility: the oracle became the true counterfactual source of the shaping layer.
    # Imported lazily so that this (lower) layer does not import the shaping layer.
    if name == "OracleRewardModel":
        from egr_gp.shaping.counterfactuals import OracleRewardModel  # compat re-export

        return OracleRewardModel
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
