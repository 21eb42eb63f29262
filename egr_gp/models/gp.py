"""GPyTorch building blocks shared by the exact and sparse GP reward models.

* :class:`BatchedExactGP`: the GPyTorch ``ExactGP`` (zero mean, one kernel per agent via
  ``batch_shape=[A]``). The reward models keep it as *the* model: its ``covar_module`` and
  ``likelihood`` hold the hyperparameters, and its own (slow, straightforward) posterior is the
  reference the fast cached paths are tested against.
* :func:`make_kernel`: ``ScaleKernel`` over RBF (default), Matern 5/2 or RQ, with ARD lengthscales.
* :func:`fit_exact_mll`: Adam on the exact marginal likelihood with a dense Cholesky (not CG,
  which inflates small variances above ~800 points, gpytorch #728).
* :func:`robust_cholesky`: Cholesky with escalating jitter (NotPSD never ends a run).
* :class:`GPHyperConfig`: the kernel, likelihood and fitting settings both GP models share, with
  the refit schedule (:func:`fit_due`) and their range checks (:func:`validate_gp_config`).

Targets are divided by a reward scale so that hyperparameters live in unit scale; inputs are
features in [0, 1] (the feature maps' fixed bounds). The prior mean stays 0, as in the paper.

Shapes: A agents, S points, Q queries, D feature dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

import gpytorch
import torch
from torch import Tensor

KERNELS = ("rbf", "matern52", "rq")


@dataclass
class GPHyperConfig:
    """Kernel, likelihood, fitting and refit-schedule settings shared by the exact and sparse GP.

    Attributes:
        kind: which model (each model's config sets its own: ``exact``, ``sparse``).
        kernel: ``rbf`` (the paper's squared exponential), ``matern52`` or ``rq``.
        reward_scale: divide targets by this; None estimates it (RMS of the held rewards) at
            every ``fit()``; before the first fit with non-zero data it is 1.
        lengthscale_init, outputscale_init, noise_init: initial hyperparameters in unit reward
            scale (features are in [0, 1]); ``outputscale_init = 1`` puts the prior std at the
            reward scale.
        noise_floor: lower bound of the noise variance (unit scale), against NotPSD.
        fit_steps, fit_lr: optimiser iterations and learning rate of ``fit()``.
        fit_points: at most this many held points (a random subset) enter the objective. 256
            points and 30 steps keep a refit of 10 agents near 1 s on one core.
        fit_every: refit after this many ``observe`` calls (the trainer observes once per
            iteration); 0 refits only when ``fit()`` is called.
        fit_growth: each interval between refits is this times the previous one (1: every
            ``fit_every`` calls; 2 with ``fit_every=5``: after 5, 15, 35, 75, ... calls), so that
            hyperparameters follow the data early and refits stop dominating long runs.
        seed: seeds the reservoir and fit-subset draws.
    """

    kind: str = ""
    kernel: str = "rbf"
    reward_scale: float | None = None
    lengthscale_init: float = 0.2
    outputscale_init: float = 1.0
    noise_init: float = 0.01
    noise_floor: float = 1e-4
    fit_steps: int = 30
    fit_lr: float = 0.05
    fit_points: int = 256
    fit_every: int = 10
    fit_growth: float = 1.0
    seed: int = 0


def fit_due(calls: int, fit_every: int, fit_growth: float) -> bool:
    """Whether the refit schedule fits after the ``calls``-th observe call (1-based).

    The schedule fits at ``round(a_j)`` with ``a_0 = fit_every`` and
    ``a_{j+1} = a_j + fit_every * fit_growth^(j+1)``.
    """
    if not fit_every or calls < 1:
        return False
    if fit_growth == 1:
        return calls % fit_every == 0
    step = at = float(fit_every)
    while round(at) < calls:
        step *= fit_growth
        at += step
    return round(at) == calls


def rms(y: Tensor) -> float:
    """Root mean square of ``y``, without overflow for rewards near the float64 limit (the
    plain formula squares them) nor underflow for tiny ones."""
    plain = float(y.square().mean().sqrt())
    if plain > 0 and plain != float("inf"):
        return plain
    peak = float(y.abs().max()) if y.numel() else 0.0
    if peak == 0:
        return 0.0
    return peak * float((y / peak).square().mean().sqrt())


def validate_gp_config(cfg: GPHyperConfig, *, prefix: str = "model") -> None:
    """Raise a ValueError naming the first out-of-range field of the shared GP settings."""
    if cfg.kernel not in KERNELS:
        raise ValueError(f"{prefix}.kernel must be one of {KERNELS}, got {cfg.kernel!r}")
    for name in ("fit_points",):
        if getattr(cfg, name) < 1:
            raise ValueError(f"{prefix}.{name} must be >= 1, got {getattr(cfg, name)!r}")
    for name in ("fit_steps", "fit_every"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"{prefix}.{name} must be >= 0, got {getattr(cfg, name)!r}")
    for name in ("lengthscale_init", "outputscale_init", "noise_init", "noise_floor", "fit_lr"):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{prefix}.{name} must be > 0, got {getattr(cfg, name)!r}")
    if not cfg.fit_growth >= 1:
        raise ValueError(f"{prefix}.fit_growth must be >= 1, got {cfg.fit_growth!r}")
    if cfg.reward_scale is not None and not cfg.reward_scale > 0:
        raise ValueError(f"{prefix}.reward_scale must be > 0 or null, got {cfg.reward_scale!r}")


def make_kernel(name: str, n_agents: int, dim: int) -> gpytorch.kernels.ScaleKernel:
    """``ScaleKernel(base(ard_num_dims=D))`` with ``batch_shape=[A]`` (one kernel per agent)."""
    batch = torch.Size([n_agents])
    if name == "rbf":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=dim, batch_shape=batch)
    elif name == "matern52":
        base = gpytorch.kernels.MaternKernel(nu=2.5, ard_num_dims=dim, batch_shape=batch)
    elif name == "rq":
        base = gpytorch.kernels.RQKernel(ard_num_dims=dim, batch_shape=batch)
    else:
        raise ValueError(f"kernel must be one of {KERNELS}, got {name!r}")
    return gpytorch.kernels.ScaleKernel(base, batch_shape=batch)


class BatchedExactGP(gpytorch.models.ExactGP):
    """Zero-mean exact GP, one independent GP per agent (``batch_shape=[A]``).

    Args:
        train_x: ``[A, n, D]``; train_y: ``[A, n]``.
        likelihood: a ``GaussianLikelihood`` with ``batch_shape=[A]``.
        covar_module: from :func:`make_kernel`.
    """

    def __init__(self, train_x, train_y, likelihood, covar_module) -> None:
        super().__init__(train_x, train_y, likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=covar_module.batch_shape)
        self.covar_module = covar_module

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def make_gp(
    kernel: str,
    n_agents: int,
    dim: int,
    *,
    noise_floor: float,
    noise_init: float,
    outputscale_init: float,
    lengthscale_init: float,
) -> BatchedExactGP:
    """A :class:`BatchedExactGP` in float64 with initial hyperparameters (unit reward scale)."""
    batch = torch.Size([n_agents])
    likelihood = gpytorch.likelihoods.GaussianLikelihood(
        batch_shape=batch, noise_constraint=gpytorch.constraints.GreaterThan(noise_floor)
    )
    covar = make_kernel(kernel, n_agents, dim)
    gp = BatchedExactGP(None, None, likelihood, covar).double()
    likelihood.noise = max(noise_init, 2 * noise_floor)
    covar.outputscale = outputscale_init
    covar.base_kernel.lengthscale = lengthscale_init
    return gp


def kernel_matrix(gp: BatchedExactGP, x1: Tensor, x2: Tensor) -> Tensor:
    """Dense ``k(x1, x2)`` ``[A, n1, n2]`` of each agent's kernel."""
    return gp.covar_module(x1, x2).to_dense()


def noise(gp: BatchedExactGP) -> Tensor:
    """``[A]`` observation-noise variance (unit reward scale)."""
    return gp.likelihood.noise.reshape(-1)


def outputscale(gp: BatchedExactGP) -> Tensor:
    """``[A]`` prior variance of the reward (unit reward scale)."""
    return gp.covar_module.outputscale.reshape(-1)


def robust_cholesky(matrix: Tensor, *, max_tries: int = 6) -> Tensor:
    """Cholesky of ``[..., n, n]`` SPD matrices, adding jitter (1e-8 .. 1e-3 of the mean diagonal)
    only to the batch members that need it."""
    lower, info = torch.linalg.cholesky_ex(matrix)
    if not bool((info > 0).any()):
        return lower
    scale = matrix.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(1e-12)
    eye = torch.eye(matrix.shape[-1], dtype=matrix.dtype, device=matrix.device)
    jitter = 1e-8
    for _ in range(max_tries):
        bad = (info > 0).reshape(*info.shape, 1, 1)
        jittered = matrix + bad * (jitter * scale)[..., None, None] * eye
        lower, info = torch.linalg.cholesky_ex(jittered)
        if not bool((info > 0).any()):
            return lower
        matrix, jitter = jittered, jitter * 10
    raise torch.linalg.LinAlgError(
        "Cholesky failed even with jitter of 1e-3 x the mean diagonal: the kernel matrix is not "
        "positive definite (check for NaN features or a collapsed noise)"
    )


def fit_exact_mll(
    gp: BatchedExactGP,
    x: Tensor,
    y: Tensor,
    *,
    steps: int,
    lr: float,
    weights: Tensor | None = None,
) -> float:
    """Maximise each agent's exact marginal likelihood with Adam; returns the final mean -MLL/n.

    Args:
        gp: the model whose kernel and likelihood are fitted in place.
        x: ``[A, n, D]``; y: ``[A, n]`` (unit reward scale).
        steps, lr: Adam iterations and learning rate.
        weights: optional ``[A, n]`` replication counts: a point standing for k observations
            gets noise ``sigma^2 / k`` (merged duplicates).
    """
    gp.train()
    params = list(gp.covar_module.parameters()) + list(gp.likelihood.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    n = x.shape[-2]
    loss_value = float("nan")
    for _ in range(steps):
        opt.zero_grad()
        k = kernel_matrix(gp, x, x)
        diag = noise(gp)[:, None].expand(-1, n)
        if weights is not None:
            diag = diag / weights
        lower = robust_cholesky(k + torch.diag_embed(diag))
        alpha = torch.cholesky_solve(y.unsqueeze(-1), lower).squeeze(-1)
        log_det = 2 * lower.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        nll = 0.5 * ((y * alpha).sum(-1) + log_det) / n  # constant term dropped
        loss = nll.sum()
        loss.backward()
        opt.step()
        loss_value = float(nll.detach().mean())
    gp.eval()
    return loss_value
