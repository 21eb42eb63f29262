"""Titsias' collapsed SGPR bound and its fit, for the sparse reward model's refits.

* :func:`collapsed_bound`: the bound per point, ``[A]``, in plain torch over the batch of agents.
* :class:`CollapsedSGPR`: the same bound as GPyTorch states it (an ``ExactGP`` over an
  ``InducingPointKernel``, with ``ExactMarginalLogLikelihood``): the reference the direct bound
  is tested against, and ``bound="gpytorch"``.
* :func:`fit_sgpr`: the kernel, the noise and the inducing inputs fitted to the bound by BoTorch's
  ``fit_gpytorch_mll`` (batched L-BFGS-B, one independent problem per agent).

The direct bound is GPyTorch's value (to 1e-14 here, gradients to 1e-11; tested) at about 0.8x
the time per evaluation and gradient (10 agents x 1000 points, M = 64: 50 ms against 60 ms on
one core here): GPyTorch's lazy low-rank operators cost the difference.

Shapes: A agents, S points, M inducing points, D features.
"""

from __future__ import annotations

import math

import gpytorch
import torch
from botorch.models.gpytorch import BatchedMultiOutputGPyTorchModel
from gpytorch.mlls import ExactMarginalLogLikelihood
from linear_operator.utils.cholesky import psd_safe_cholesky
from torch import Tensor

from egr_gp.models.gp import (
    BatchedExactGP,
    flat_targets,
    parameters_snapshot,
    restore_parameters,
    run_mll_fit,
)
from egr_gp.models.priors import log_prior

BOUNDS = ("direct", "gpytorch")


def collapsed_bound(
    kernel: gpytorch.kernels.Kernel, noise: Tensor, inducing: Tensor, x: Tensor, y: Tensor
) -> Tensor:
    """Titsias' collapsed bound per point, ``[A]``, differentiable in every argument:
    ``(log N(y | 0, Q + s I) - tr(K - Q) / (2 s)) / S`` with ``Q = K_xz K_zz^-1 K_zx = V^T V``
    (``V = L^-1 K_zx``, ``K_zz = L L^T``) and ``s`` the noise, through ``M x M`` factors
    (Woodbury): ``log |Q + s I| = S log s + log |I + V V^T / s|``, ``tr Q = |V|^2``. ``O(S M^2)``
    like GPyTorch's, without its lazy operators. (Forming ``K_zx K_xz`` first would be 20%
    cheaper but loses positive definiteness where ``K_zz`` is ill-conditioned: measured.)

    Args:
        kernel: the agents' kernel (``batch_shape=[A]``, outputscale included).
        noise: ``[A]`` noise variances; inducing: ``[A, M, D]``; x: ``[A, S, D]``; y: ``[A, S]``.
    """
    n = x.shape[-2]
    l_zz = psd_safe_cholesky(kernel(inducing, inducing).to_dense())  # GPyTorch's jitter policy
    v = torch.linalg.solve_triangular(l_zz, kernel(inducing, x).to_dense(), upper=False)
    eye = torch.eye(inducing.shape[-2], dtype=x.dtype, device=x.device)
    l_b = psd_safe_cholesky(eye + v @ v.transpose(-1, -2) / noise[:, None, None])
    c = torch.linalg.solve_triangular(l_b, v @ y.unsqueeze(-1), upper=False).squeeze(-1)
    c = c / noise[:, None]
    logdet = n * noise.log() + 2 * l_b.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    quad = y.square().sum(-1) / noise - c.square().sum(-1)
    trace = (kernel(x, x, diag=True).sum(-1) - v.square().sum((-2, -1))) / noise
    return -0.5 * (quad + logdet + n * math.log(2 * math.pi) + trace) / n


class CollapsedSGPR(gpytorch.models.ExactGP, BatchedMultiOutputGPyTorchModel):
    """Titsias' collapsed variational bound as GPyTorch states it: an ``ExactGP`` whose kernel is
    an ``InducingPointKernel`` over the given kernel, so that ``ExactMarginalLogLikelihood`` is
    the SGPR bound (the trace term is the kernel's added loss). It shares ``covar_module`` and
    ``likelihood`` with the sparse reward model's GP, so fitting it fits them in place.

    Args:
        x: ``[A, S, D]``; y: ``[A, S]``; gp: the :class:`~egr_gp.models.gp.BatchedExactGP`
            holding the kernel and likelihood; inducing: ``[A, M, D]`` initial inducing inputs.
    """

    def __init__(self, x: Tensor, y: Tensor, gp: BatchedExactGP, inducing: Tensor) -> None:
        super().__init__(x, y, gp.likelihood)
        batch = gp.covar_module.batch_shape
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.InducingPointKernel(
            gp.covar_module, inducing_points=inducing.clone(), likelihood=gp.likelihood
        )
        self._num_outputs = 1
        self._input_batch_shape = self._aug_batch_shape = batch

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class DirectSGPR(CollapsedSGPR):
    """:class:`CollapsedSGPR` whose loss BoTorch takes from :func:`collapsed_bound` (BoTorch's
    ``compute_custom_loss`` hook), not from GPyTorch's operators; the same parameters."""

    def compute_custom_loss(self, mll: ExactMarginalLogLikelihood, **kwargs) -> Tensor:
        """``[A]`` the negated bound per point (what BoTorch's batched L-BFGS-B minimises), with
        the log density of the hyperparameters' priors (if any, per point) added to the bound."""
        noise = self.likelihood.noise.reshape(-1)
        ip = self.covar_module
        x = self.train_inputs[0]
        bound = collapsed_bound(ip.base_kernel, noise, ip.inducing_points, x, self.train_targets)
        a = noise.shape[0]
        prior = log_prior(ip.base_kernel, a) + log_prior(self.likelihood, a)
        return -(bound + prior / x.shape[-2])


def fit_sgpr(
    gp: BatchedExactGP,
    inducing: Tensor,
    x: Tensor,
    y: Tensor,
    *,
    steps: int,
    lr: float = 0.05,
    optimizer: str = "lbfgs",
    learn_inducing: bool = True,
    keep_flat: bool = True,
    threads: int | None = 1,
    bound: str = "direct",
) -> tuple[bool, Tensor]:
    """Fit the kernel, the noise and (with ``learn_inducing``) the inducing inputs of each agent
    to Titsias' collapsed bound, through BoTorch's ``fit_gpytorch_mll``, independently per agent,
    starting from the current hyperparameters and ``inducing`` (a warm start). The bound knows
    the inducing points, so it does not choose what they cannot represent (lengthscales far
    below their spacing), which the exact marginal likelihood of a reservoir did.

    Args:
        gp: its kernel and likelihood are fitted in place.
        inducing: ``[A, M, D]``; x: ``[A, S, D]``; y: ``[A, S]`` (unit reward scale).
        steps, lr, optimizer: as in :func:`~egr_gp.models.gp.fit_exact_mll`.
        keep_flat: as there (those agents keep their inducing inputs too).
        threads: :func:`~egr_gp.models.gp.fitting_threads`.
        bound: ``direct`` (:func:`collapsed_bound`, what the sparse model's refits use) or
            ``gpytorch`` (:class:`CollapsedSGPR`'s GPyTorch operators: the former refits' path,
            kept as the reference of the tests and of ``benchmarks/refit_cost.py``): the same
            objective.

    Returns:
        ``(succeeded, inducing [A, M, D])``: the fitted inducing inputs (the given ones when the
        fit failed or they are not learned).
    """
    if bound not in BOUNDS:
        raise ValueError(f"bound must be one of {BOUNDS}, got {bound!r}")
    flat = flat_targets(y) if keep_flat else torch.zeros(y.shape[0], dtype=torch.bool)
    if bool(flat.all()):
        return True, inducing
    before = parameters_snapshot(gp)
    model = (DirectSGPR if bound == "direct" else CollapsedSGPR)(x, y, gp, inducing)
    model.covar_module.inducing_points.requires_grad_(learn_inducing)
    mll = ExactMarginalLogLikelihood(gp.likelihood, model)
    # BoTorch turns GPyTorch's fast computations off on import, which makes GPyTorch's bound
    # build the dense S x S matrix; the low-rank (Woodbury) path is exact here and O(S M^2)
    fast = gpytorch.settings.fast_computations(
        covar_root_decomposition=False, log_prob=True, solves=True
    )
    ok = run_mll_fit(mll, steps=steps, lr=lr, optimizer=optimizer, threads=threads, context=fast)
    gp.eval()
    if not ok:
        return False, inducing
    restore_parameters(gp, before, flat)
    fitted = model.covar_module.inducing_points.detach().clone()
    fitted[flat] = inducing[flat]
    return True, fitted
