"""UCB-style optimism on BoTorch's model and acquisition API.

* :class:`RewardModelAdapter` is any :class:`~egr_gp.models.base.RewardModel` (A agents) as a
  BoTorch ``Model`` with ``batch_shape = [A]``, following the convention of a batched
  ``SingleTaskGP``: ``posterior(X)`` takes ``X`` of shape ``[..., A, q, D]`` (a plain ``[q, D]``
  is broadcast to every agent; any other agent dimension is refused) and returns a
  ``GPyTorchPosterior`` over ``[..., A, q]`` with each agent's full ``q x q`` covariance,
  differentiable in ``X``; ``observation_noise`` adds the model's noise (or the given one),
  ``posterior_transform`` is applied. With ``agent=i`` it is agent ``i``'s model alone
  (``batch_shape = []``, ``X`` of shape ``[..., q, D]``).
* :class:`OptimisticUCB` is an ``AnalyticAcquisitionFunction``: ``mean + alpha * transform(std)``,
  the transform being the paper's clip to ``[lo, hi]`` (default ``[0.4, 1.2]``) or its
  alternative, ``lo + (hi - lo) * std / prior_std``. BoTorch's ``UpperConfidenceBound`` is
  ``mean + sqrt(beta) * std``: the paper's alpha is ``sqrt(beta)``, and the two agree without
  clipping (tested).
* :func:`agent_acquisition` is one agent's optimistic UCB, ready for
  ``botorch.optim.optimize_acqf`` over the feature box ``[0, 1]^D``.

Training evaluates tens of thousands of counterfactual queries per iteration; it reads the
model's fast ``predict`` (the same mean and std as the posterior at ``q = 1``, without gradients)
and applies the same transform, :meth:`OptimisticUCB.optimistic`.

Shapes: A agents, q points per query batch, D features.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import torch
from botorch.acquisition.analytic import AnalyticAcquisitionFunction
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from botorch.utils.transforms import t_batch_mode_transform
from gpytorch.distributions import MultivariateNormal
from torch import Tensor

from egr_gp.domain.checks import all_finite
from egr_gp.models.base import RewardModel

STD_TRANSFORMS = ("clip", "normalize")

__all__ = [
    "STD_TRANSFORMS",
    "OptimisticUCB",
    "RewardModelAdapter",
    "agent_acquisition",
    "optimistic_value",
    "transform_std",
]

# added to the posterior covariance's diagonal, relative to each agent's prior variance, so that
# MultivariateNormal accepts a model with no uncertainty (the neural baseline) or a point at the
# data (invisible in the std: 1e-5 of the prior std)
_JITTER = 1e-10
# posterior covariances are in reward units squared: beyond this reward scale they overflow float64
_MAX_SCALE = math.sqrt(torch.finfo(torch.float64).max)


def check_agent(agent, n_agents: int, *, optional: bool = False) -> int | None:
    """``agent`` as an int in ``[0, n_agents)`` (None allowed with ``optional``), else a
    ValueError naming it (a bool or a float such as 1.5 is no agent index)."""
    if agent is None and optional:
        return None
    if isinstance(agent, bool) or not isinstance(agent, Integral) or not 0 <= agent < n_agents:
        none = " or None" if optional else ""
        raise ValueError(f"agent must be an int in [0, {n_agents}){none}, got {agent!r}")
    return int(agent)


def _check_model(model) -> RewardModel:
    if not isinstance(model, RewardModel):
        raise ValueError(f"model must be a RewardModel, got {type(model).__name__}")
    return model


def _number(name: str, value, *, positive: bool = False) -> float:
    """``value`` as a finite float ``>= 0`` (``> 0`` with ``positive``), else a ValueError."""
    if isinstance(value, Tensor) and value.numel() == 1:
        value = value.item()
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


def check_std_range(std_range) -> tuple[float, float]:
    """``std_range`` as ``(lo, hi)`` with ``0 <= lo <= hi``, both finite, else a ValueError."""
    try:
        lo, hi = std_range
    except (TypeError, ValueError):
        raise ValueError(f"std_range must be (lo, hi), two numbers, got {std_range!r}") from None
    lo, hi = _number("std_range lo", lo), _number("std_range hi", hi)
    if not lo <= hi:
        raise ValueError(f"std_range must be (lo, hi) with lo <= hi, got {tuple(std_range)!r}")
    return lo, hi


class RewardModelAdapter(Model):
    """A reward model as a BoTorch ``Model`` (see the module docstring).

    Args:
        reward_model: the A agents' model.
        agent: None for all agents (``batch_shape = [A]``), or one agent's index (an int in
            ``[0, A)``).
    """

    def __init__(self, reward_model: RewardModel, agent: int | None = None) -> None:
        super().__init__()
        self.reward_model = _check_model(reward_model)
        self.agent = check_agent(agent, reward_model.n_agents, optional=True)

    @property
    def num_outputs(self) -> int:
        return 1

    @property
    def batch_shape(self) -> torch.Size:
        return (
            torch.Size([]) if self.agent is not None else torch.Size([self.reward_model.n_agents])
        )

    def posterior(
        self,
        X: Tensor,
        output_indices: list[int] | None = None,
        observation_noise: bool | Tensor = False,
        posterior_transform=None,
        **kwargs,
    ) -> GPyTorchPosterior:
        """``X [..., A, q, D]`` (or ``[..., q, D]`` for one agent) -> a posterior over
        ``[..., A, q]`` (or ``[..., q]``)."""
        if output_indices not in (None, [0]):
            raise ValueError(f"the reward models have one output; output_indices {output_indices}")
        if kwargs:
            raise ValueError(f"unsupported posterior arguments {sorted(kwargs)}")
        model = self.reward_model
        a, d = model.n_agents, model.dim
        if not isinstance(X, Tensor):
            raise ValueError(f"X must be a torch.Tensor, got {type(X).__name__}")
        if X.ndim < 2 or X.shape[-1] != d:
            raise ValueError(f"X must have shape [..., q, D] with D = {d}, got {tuple(X.shape)}")
        if X.shape[-2] < 1:
            raise ValueError(f"X must hold q >= 1 points per batch, got shape {tuple(X.shape)}")
        if not all_finite(X):
            raise ValueError("X must be finite (no NaN or inf)")
        if not model.reward_scale <= _MAX_SCALE:
            raise ValueError(
                f"the posterior covariance is in reward units squared, which overflows float64 "
                f"for this model's reward_scale {model.reward_scale:.3g} (at most "
                f"{_MAX_SCALE:.3g}): divide the rewards by a constant first"
            )
        if self.agent is not None:
            X = X.unsqueeze(-3).expand(*X.shape[:-2], a, *X.shape[-2:])
        elif X.ndim == 2:
            X = X.expand(a, *X.shape)
        elif X.shape[-3] != a:
            raise ValueError(
                f"X must have shape [..., A, q, D] with A = {a} agents (BoTorch's batched-model "
                f"convention), got {tuple(X.shape)}"
            )
        batch, q = X.shape[:-3], X.shape[-2]
        mean, cov = model.posterior_block(X.reshape(-1, a, q, d))  # [b, A, q], [b, A, q, q]
        eye = torch.eye(q, dtype=cov.dtype, device=cov.device)
        # a sparse posterior is PSD only up to rounding: symmetric, no negative variance, and a
        # jitter relative to the prior variance keep MultivariateNormal's Cholesky working
        cov = 0.5 * (cov + cov.transpose(-1, -2))
        var = cov.diagonal(dim1=-2, dim2=-1)
        cov = cov - torch.diag_embed(var - var.clamp_min(0.0))
        if observation_noise is True:
            cov = cov + model.noise_variance()[:, None, None] * eye
        elif isinstance(observation_noise, Tensor):
            cov = cov + observation_noise.reshape(-1, a, q).to(cov).unsqueeze(-1) * eye
        cov = cov + (_JITTER * (model.prior_std().square() + 1e-30))[:, None, None] * eye
        mean, cov = mean.reshape(*batch, a, q), cov.reshape(*batch, a, q, q)
        if self.agent is not None:
            mean, cov = mean[..., self.agent, :], cov[..., self.agent, :, :]
        posterior = GPyTorchPosterior(MultivariateNormal(mean, cov))
        return posterior_transform(posterior) if posterior_transform is not None else posterior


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


def optimistic_value(
    mean: Tensor,
    std: Tensor,
    alpha: float,
    std_transform: str = "clip",
    std_range: tuple[float, float] = (0.4, 1.2),
    prior_std: Tensor | float | None = None,
    std_unit: float = 1.0,
) -> Tensor:
    """``mean + alpha * u * transform(std / u)`` elementwise (see :class:`OptimisticUCB`)."""
    prior = None if prior_std is None else prior_std / std_unit
    return mean + alpha * std_unit * transform_std(std / std_unit, std_transform, *std_range, prior)


class OptimisticUCB(AnalyticAcquisitionFunction):
    """``mean + alpha * transform(std)`` (eqs. 12-13's optimistic value).

    Args:
        model: a BoTorch model, typically :class:`RewardModelAdapter`.
        alpha: optimism (finite, >= 0; 0 is the plain posterior mean).
        std_transform: ``clip`` or ``normalize``; std_range: ``(lo, hi)``, finite,
            ``0 <= lo <= hi``.
        prior_std: the prior std (``[A, 1]`` for the agent-batched adapter, a number or
            ``[1]`` for one agent), for ``normalize``.
        std_unit: the std is transformed in these units (``transform(std / u) * u``); 1 keeps the
            paper's absolute clip range (finite, > 0).

    ``forward(X [b, 1, D])`` -> ``[b]`` for one agent's model; for the agent-batched adapter
    ``X [b, A, 1, D]`` -> ``[b, A]``.
    """

    def __init__(
        self,
        model: Model,
        alpha: float,
        std_transform: str = "clip",
        std_range: tuple[float, float] = (0.4, 1.2),
        prior_std: Tensor | float | None = None,
        std_unit: float = 1.0,
    ) -> None:
        super().__init__(model=model)
        self.alpha, self.std_transform = _number("alpha", alpha), std_transform
        self.std_range = check_std_range(std_range)
        self.prior_std = prior_std
        self.std_unit = _number("std_unit", std_unit, positive=True)
        transform_std(torch.zeros(1), std_transform, *self.std_range, 1.0)  # validates the kind

    def optimistic(self, mean: Tensor, std: Tensor) -> Tensor:
        """The optimistic value from a posterior mean and std of the same shape."""
        return optimistic_value(
            mean,
            std,
            self.alpha,
            self.std_transform,
            self.std_range,
            self.prior_std,
            self.std_unit,
        )

    @t_batch_mode_transform(expected_q=1, assert_output_shape=False)
    def forward(self, X: Tensor) -> Tensor:
        posterior = self.model.posterior(X)
        mean = posterior.mean.squeeze(-1).squeeze(-1)  # [b] or [b, A]
        std = posterior.variance.clamp_min(0.0).sqrt().squeeze(-1).squeeze(-1)
        return self.optimistic(mean, std)


def agent_acquisition(
    model,
    agent: int,
    *,
    alpha: float = 1.0,
    std_range: tuple[float, float] = (0.4, 1.2),
    std_transform: str = "clip",
    std_unit: float = 1.0,
) -> OptimisticUCB:
    """Agent ``agent``'s optimistic UCB over its feature space, a BoTorch acquisition function.

    Args:
        model: a :class:`~egr_gp.models.base.RewardModel`.
        agent: which agent, an int in ``[0, A)``.
        alpha, std_range, std_transform, std_unit: as in :class:`OptimisticUCB` (the ``reward``
            settings of a run).

    Returns:
        An :class:`OptimisticUCB` on ``X [b, 1, D]``, to maximise with
        ``optimize_acqf(acq, bounds=torch.stack([zeros(D), ones(D)]), q=1, ...)``: where the
        agent's optimism peaks.

    Raises:
        ValueError: naming the argument out of range.
    """
    agent = check_agent(agent, _check_model(model).n_agents)
    return OptimisticUCB(
        RewardModelAdapter(model, agent),
        alpha,
        std_transform,
        std_range,
        model.prior_std()[agent],
        std_unit=std_unit,
    )
