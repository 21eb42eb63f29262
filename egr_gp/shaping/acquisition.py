"""UCB-style optimism on BoTorch's posterior and acquisition API.

:class:`RewardModelAdapter` exposes any :class:`~egr_gp.models.base.RewardModel` (batched over A
agents) as a single-output BoTorch ``Model``; :class:`OptimisticUCB` is an
``AnalyticAcquisitionFunction`` returning ``mean + alpha * transform(std)``, where the transform
is the paper's clip to ``[lo, hi]`` (default ``[0.4, 1.2]``) or its alternative, normalisation:
``lo + (hi - lo) * std / prior_std``. BoTorch's own ``UpperConfidenceBound`` is
``mean + sqrt(beta) * std`` (so the paper's alpha is ``sqrt(beta)``), has no clipping, and on a
batched model wants one-point query batches; this class evaluates all ``[A, m]`` queries in one
posterior call.

Shapes: A agents, m queries, D features.
"""

from __future__ import annotations

import torch
from botorch.acquisition.analytic import AnalyticAcquisitionFunction
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from botorch.utils.transforms import t_batch_mode_transform
from gpytorch.distributions import MultivariateNormal
from linear_operator.operators import DiagLinearOperator
from torch import Tensor

STD_TRANSFORMS = ("clip", "normalize")

__all__ = ["STD_TRANSFORMS", "OptimisticUCB", "RewardModelAdapter", "transform_std"]


class RewardModelAdapter(Model):
    """A reward model seen as a BoTorch model: ``posterior(X [A, m, q, D])``."""

    def __init__(self, reward_model) -> None:
        super().__init__()
        self.reward_model = reward_model

    @property
    def num_outputs(self) -> int:
        return 1

    @property
    def batch_shape(self) -> torch.Size:
        return torch.Size([self.reward_model.n_agents])

    def posterior(
        self,
        X: Tensor,
        output_indices=None,
        observation_noise=False,
        posterior_transform=None,
        **kw,
    ):
        a, d = self.reward_model.n_agents, self.reward_model.dim
        mean, std = self.reward_model.predict(X.reshape(a, -1, d))
        shape = X.shape[:-1]
        var = std.square().reshape(shape).clamp_min(1e-18)
        return GPyTorchPosterior(MultivariateNormal(mean.reshape(shape), DiagLinearOperator(var)))


def transform_std(
    std: Tensor, kind: str, lo: float, hi: float, prior_std: Tensor | float | None = None
) -> Tensor:
    """The paper's clip of the std to ``[lo, hi]``, or its normalised alternative."""
    if kind == "clip":
        return std.clamp(lo, hi)
    if kind == "normalize":
        if prior_std is None:
            raise ValueError("std_transform='normalize' needs the prior std")
        return lo + (hi - lo) * (std / prior_std).clamp(0.0, 1.0)
    raise ValueError(f"std_transform must be one of {STD_TRANSFORMS}, got {kind!r}")


class OptimisticUCB(AnalyticAcquisitionFunction):
    """``mean + alpha * transform(std)`` for every agent and query.

    Args:
        model: a BoTorch model, typically :class:`RewardModelAdapter`.
        alpha: optimism (>= 0; 0 is the plain posterior mean).
        std_transform: ``clip`` or ``normalize``; std_range: ``(lo, hi)``.
        prior_std: ``[A, 1]`` prior std, for ``normalize``.
        std_unit: the std is transformed in these units (``transform(std / u) * u``); 1 keeps the
            paper's absolute clip range.
    """

    def __init__(
        self,
        model: Model,
        alpha: float,
        std_transform: str = "clip",
        std_range: tuple[float, float] = (0.4, 1.2),
        prior_std: Tensor | None = None,
        std_unit: float = 1.0,
    ) -> None:
        super().__init__(model=model)
        if not alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {alpha!r}")
        self.alpha, self.std_transform, self.std_range = (
            float(alpha),
            std_transform,
            tuple(std_range),
        )
        self.prior_std = prior_std
        self.std_unit = float(std_unit)
        transform_std(torch.zeros(1), std_transform, *self.std_range, 1.0)  # validates the kind

    def mean_and_std(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and std ``[A, m]`` at ``X [A, m, 1, D]``."""
        mean, sigma = self._mean_and_sigma(X, min_var=0.0)
        return mean.squeeze(-1), sigma.squeeze(-1)

    def optimistic(self, mean: Tensor, std: Tensor) -> Tensor:
        u = self.std_unit
        prior = None if self.prior_std is None else self.prior_std / u
        return mean + self.alpha * u * transform_std(
            std / u, self.std_transform, *self.std_range, prior
        )

    @t_batch_mode_transform(expected_q=1)
    def forward(self, X: Tensor) -> Tensor:
        """``X [A, m, 1, D]`` -> ``[A, m]`` optimistic values."""
        return self.optimistic(*self.mean_and_std(X))
