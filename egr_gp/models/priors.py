"""Hyperparameter priors for the GP reward models' kernels and noise (``model.priors``), against
the long-lengthscale, large-outputscale fits maximum likelihood finds on the rovers' rewards
(paper/NOTES.md: exact-GP lengthscales 1.7-40 in the unit cube, outputscales up to 187).

* ``none``: maximum likelihood (the default).
* ``botorch``: BoTorch's current defaults: the dimension-scaled LogNormal lengthscale prior of
  ``get_covar_module_with_dim_scaled_prior`` (``LogNormal(sqrt(2) + log(D) / 2, sqrt(3))``) and
  the ``LogNormal(-4, 1)`` noise prior of ``get_gaussian_likelihood_with_lognormal_prior``; no
  outputscale prior (BoTorch's default kernel has no outputscale).
* ``gamma``: BoTorch's former defaults, ``Gamma(3, 6)`` on lengthscales and ``Gamma(1.1, 0.05)``
  on the noise, with a ``Gamma(2, 2 / m)`` outputscale prior whose mean ``m`` is the initial
  outputscale (in unit reward scale: the reward scale sets it).

Priors are registered on the GPyTorch modules (so a GPyTorch MLL would see them too); the
direct bounds of the sparse and team models add :func:`log_prior` themselves.
"""

from __future__ import annotations

import math

import gpytorch
import torch
from gpytorch.priors import GammaPrior, LogNormalPrior
from torch import Tensor

PRIORS = ("none", "botorch", "gamma")


def register_priors(
    kernel: gpytorch.kernels.ScaleKernel,
    likelihood: gpytorch.likelihoods.GaussianLikelihood,
    priors: str,
    dim: int,
    outputscale_mean: float,
) -> None:
    """Register ``priors`` (:data:`PRIORS`) on a ScaleKernel's base lengthscales and
    outputscale and on the likelihood's noise; ``none`` registers nothing."""
    if priors not in PRIORS:
        raise ValueError(f"model.priors must be one of {PRIORS}, got {priors!r}")
    if priors == "none":
        return
    if priors == "botorch":
        ls = LogNormalPrior(loc=math.sqrt(2) + 0.5 * math.log(dim), scale=math.sqrt(3))
        noise, out = LogNormalPrior(loc=-4.0, scale=1.0), None
    else:
        ls, noise = GammaPrior(3.0, 6.0), GammaPrior(1.1, 0.05)
        out = GammaPrior(2.0, 2.0 / outputscale_mean)
    kernel.base_kernel.register_prior(
        "lengthscale_prior", ls, lambda m: m.lengthscale, lambda m, v: m._set_lengthscale(v)
    )
    likelihood.noise_covar.register_prior(
        "noise_prior", noise, lambda m: m.noise, lambda m, v: m._set_noise(v)
    )
    if out is not None:
        kernel.register_prior(
            "outputscale_prior", out, lambda m: m.outputscale, lambda m, v: m._set_outputscale(v)
        )
    dtype = kernel.base_kernel.raw_lengthscale.dtype  # the priors' buffers in the kernel's dtype
    kernel.to(dtype)
    likelihood.to(dtype)


def log_prior(module: torch.nn.Module, batch: int) -> Tensor:
    """``[batch]`` the log prior density of each batch member's hyperparameters (0 without
    priors): every registered prior's log density, summed within each member."""
    total = None
    for _, sub, prior, closure, _ in module.named_priors():
        lp = prior.log_prob(closure(sub)).reshape(batch, -1).sum(-1)
        total = lp if total is None else total + lp
    if total is None:
        p = next(module.parameters())
        return torch.zeros(batch, dtype=p.dtype, device=p.device)
    return total
