"""Reward models: each of A agents owns an independent model of the broadcast system reward.

All models share one batched interface (:class:`~egr_gp.models.base.RewardModel`):
``observe(x [A, n, D], y [A, n])``, ``fit()`` and ``predict(x [A, m, D]) -> (mean, std) [A, m]``.

* :class:`ExactGPRewardModel`: a batched GPyTorch ``ExactGP`` over a bounded memory, with its own
  cached Cholesky factor.
* :class:`SparseGPRewardModel`: a sparse GP with fixed inducing points and running sufficient
  statistics; cost per observation independent of the data seen.
* :class:`NeuralRewardModel`: the paper's neural baseline (mean only).
* :class:`OracleRewardModel`: the true G with counterfactual partners (the paper's upper bound).
"""

from egr_gp.models.base import RewardModel
from egr_gp.models.exact import ExactGPConfig, ExactGPRewardModel
from egr_gp.models.neural import NeuralConfig, NeuralRewardModel
from egr_gp.models.oracle import OracleRewardModel
from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel

__all__ = [
    "RewardModel",
    "ExactGPConfig",
    "ExactGPRewardModel",
    "SparseGPConfig",
    "SparseGPRewardModel",
    "NeuralConfig",
    "NeuralRewardModel",
    "OracleRewardModel",
]
