"""GPyTorch building blocks shared by the exact and sparse GP reward models.

* :class:`BatchedExactGP`: the GPyTorch ``ExactGP`` (zero mean, one kernel per agent via
  ``batch_shape=[A]``). The reward models keep it as *the* model: its ``covar_module`` and
  ``likelihood`` hold the hyperparameters, and its own (slow, straightforward) posterior is the
  reference the fast cached paths are tested against.
* :func:`make_kernel`: ``ScaleKernel`` over RBF (default), Matern 5/2 or RQ, with ARD lengthscales.
* :func:`fit_exact_mll`: GPyTorch's exact marginal likelihood fitted by BoTorch's
  ``fit_gpytorch_mll`` (L-BFGS-B by default; dense Cholesky below 800 points, not the CG that
  inflates small variances above it: docs/models.md, "Exact GP").
* :func:`fitting_threads`: the thread settings every fit runs under (single-threaded BLAS for
  SciPy's L-BFGS-B, ``fit_threads`` torch threads); :func:`run_mll_fit`: BoTorch's fitting with
  them (the SGPR bound's fit is in :mod:`egr_gp.models.sgpr`).
* :func:`robust_cholesky`: Cholesky with escalating jitter (NotPSD never ends a run).
* :class:`GPHyperConfig`: the kernel, likelihood and fitting settings both GP models share, with
  the refit schedule (:func:`fit_due`) and their range checks (:func:`validate_gp_config`).

Targets are divided by a reward scale so that hyperparameters live in unit scale; inputs are
features in [0, 1] (the feature maps' fixed bounds). The prior mean stays 0, as in the paper.

Shapes: A agents, S points, Q queries, D feature dimensions.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from functools import partial

import gpytorch
import torch
from botorch.exceptions.errors import ModelFittingError
from botorch.exceptions.warnings import OptimizationWarning
from botorch.fit import fit_gpytorch_mll
from botorch.models.gpytorch import BatchedMultiOutputGPyTorchModel
from botorch.optim.fit import fit_gpytorch_mll_torch
from gpytorch.mlls import ExactMarginalLogLikelihood, MarginalLogLikelihood
from threadpoolctl import threadpool_limits  # a BoTorch dependency
from torch import Tensor

KERNELS = ("rbf", "matern52", "rq")
FIT_OPTIMIZERS = ("lbfgs", "adam")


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
        lengthscale_floor: lower bound of every lengthscale (features live in [0, 1]). The count
            feature is discrete, and maximum likelihood may drive its lengthscale toward 0 (one
            exact-GP fit reached 6e-12): the kernel's squared distances, computed as
            ``x^2 + y^2 - 2xy``, then round equal counts apart and the kernel matrix stops being
            positive definite. 0.01 is an eighth of the count's spacing (1 / 12).
        fit_steps: optimiser iterations of ``fit()``.
        fit_optimizer: ``lbfgs`` (SciPy's L-BFGS-B through BoTorch, the default) or ``adam``
            (``fit_lr`` its learning rate): see :func:`fit_exact_mll`.
        fit_points: at most this many held points (a random subset) enter the objective. 256
            points and 30 steps keep a refit of 10 agents near 1 s on one core.
        fit_threads: torch intra-op threads while a fit runs, with single-threaded BLAS (None:
            the process's settings, the former behaviour); see :func:`fitting_threads`.
        fit_every: refit after this many ``observe`` calls (the trainer observes once per
            iteration); 0 refits only when ``fit()`` is called.
        fit_growth: each interval between refits is this times the previous one (1: every
            ``fit_every`` calls; 2 with ``fit_every=5``: after 5, 15, 35, 75, ... calls), so that
            hyperparameters follow the data early and refits stop dominating long runs.
        fit_flat_targets: also fit the agents whose held targets are all equal (default False:
            they keep their current hyperparameters, the prior until the first informative
            data). On constant targets, e.g. G = 0 everywhere while untrained rovers never
            meet at a POI, maximum likelihood drives the outputscale to 0: the posterior turns
            certain everywhere, also at the counterfactual inputs it has never seen, and EGR's
            optimism a constant (measured: outputscale 1e-10 after the first refit on
            experiment=uniform_tight, paper/NOTES.md).
    """

    kind: str = ""
    kernel: str = "rbf"
    reward_scale: float | None = None
    lengthscale_init: float = 0.2
    outputscale_init: float = 1.0
    noise_init: float = 0.01
    noise_floor: float = 1e-4
    lengthscale_floor: float = 0.01
    fit_steps: int = 30
    fit_optimizer: str = "lbfgs"
    fit_lr: float = 0.05
    fit_points: int = 256
    fit_threads: int | None = 1
    fit_every: int = 10
    fit_growth: float = 1.0
    fit_flat_targets: bool = False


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
    if cfg.fit_optimizer not in FIT_OPTIMIZERS:
        raise ValueError(
            f"{prefix}.fit_optimizer must be one of {FIT_OPTIMIZERS}, got {cfg.fit_optimizer!r}"
        )
    for name in ("fit_points",):
        if getattr(cfg, name) < 1:
            raise ValueError(f"{prefix}.{name} must be >= 1, got {getattr(cfg, name)!r}")
    for name in ("fit_steps", "fit_every"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"{prefix}.{name} must be >= 0, got {getattr(cfg, name)!r}")
    for name in (
        "lengthscale_init",
        "outputscale_init",
        "noise_init",
        "noise_floor",
        "lengthscale_floor",
        "fit_lr",
    ):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{prefix}.{name} must be > 0, got {getattr(cfg, name)!r}")
    if not cfg.lengthscale_floor < cfg.lengthscale_init:
        raise ValueError(
            f"{prefix}.lengthscale_floor must be > 0 and below {prefix}.lengthscale_init "
            f"({cfg.lengthscale_init!r}), got {cfg.lengthscale_floor!r}"
        )
    if cfg.fit_threads is not None and not cfg.fit_threads >= 1:
        raise ValueError(f"{prefix}.fit_threads must be >= 1 or null, got {cfg.fit_threads!r}")
    if not cfg.fit_growth >= 1:
        raise ValueError(f"{prefix}.fit_growth must be >= 1, got {cfg.fit_growth!r}")
    if cfg.reward_scale is not None and not cfg.reward_scale > 0:
        raise ValueError(f"{prefix}.reward_scale must be > 0 or null, got {cfg.reward_scale!r}")


def sum_last(x: Tensor) -> Tensor:
    """``x.sum(-1)`` for ``x [..., D]``, as explicit additions where D <= 4: torch's reduction over
    a short last dimension is several times slower than the additions, which give the same
    numbers (it adds such a row in order; tested to the bit)."""
    d = x.shape[-1]
    if d > 4 or d == 0:
        return x.sum(-1)
    out = x[..., 0]
    for i in range(1, d):  # a fresh tensor from the first addition, then in place
        out = out + x[..., i] if i == 1 else out.add_(x[..., i])
    return out


def kernel_of_sqdist(base: gpytorch.kernels.Kernel, d2: Tensor) -> Tensor:
    """A unit-outputscale base kernel (``make_kernel``'s RBF, Matern-5/2 or RQ, batch ``[A]``)
    as a function of the squared lengthscale-scaled distance ``d2 [A, ...]``: GPyTorch's
    formulas computed directly, since its ``__call__`` (lazy tensors, centring, checks) costs
    more than the kernel on the reward models' blocks (tested equal)."""
    if isinstance(base, gpytorch.kernels.RBFKernel):
        return torch.exp(-0.5 * d2)
    if isinstance(base, gpytorch.kernels.MaternKernel):  # nu = 2.5 (make_kernel)
        d = d2.clamp_min(1e-30).sqrt()  # a finite gradient at 0, as GPyTorch's
        return (1.0 + math.sqrt(5.0) * d + (5.0 / 3.0) * d2) * torch.exp(-math.sqrt(5.0) * d)
    alpha = base.alpha.reshape(-1, *([1] * (d2.ndim - 1)))  # RQ
    return (1.0 + d2 / (2.0 * alpha)).pow(-alpha)


def kernel_of_sqdist_(base: gpytorch.kernels.Kernel, d2: Tensor) -> Tensor:
    """:func:`kernel_of_sqdist`, overwriting ``d2`` where the kernel allows (the RBF: the same
    operations in place, so the same numbers); for a ``d2`` that no graph needs."""
    if isinstance(base, gpytorch.kernels.RBFKernel):
        return d2.mul_(-0.5).exp_()
    return kernel_of_sqdist(base, d2)


def cross_kernel(base: gpytorch.kernels.Kernel, x1: Tensor, x2: Tensor) -> Tensor:
    """``[A, n, m]`` the base kernel between ``x1 [A, n, D]`` and ``x2 [A, m, D]`` (one
    lengthscale per agent and dimension), through ``||a||^2 + ||b||^2 - 2 a.b`` as GPyTorch's
    ``covar_dist`` (one matmul, differentiable), clamped at 0."""
    ls = base.lengthscale  # [A, 1, D]
    a, b = x1 / ls, x2 / ls
    norms = sum_last(a.square()).unsqueeze(-1) + sum_last(b.square()).unsqueeze(-2)
    if torch.is_grad_enabled() and (a.requires_grad or b.requires_grad):
        return kernel_of_sqdist(base, (norms - 2 * a @ b.mT).clamp_min(0.0))
    # without a graph, the same operations in place: the [A, n, m] block is written once and
    # stays in cache through the chain (16-22 % faster on a [22, 64, 1024] block; the same bits)
    return kernel_of_sqdist_(base, norms.sub_(2 * a @ b.mT).clamp_min_(0.0))


def make_kernel(
    name: str, n_agents: int, dim: int, lengthscale_floor: float = 0.01
) -> gpytorch.kernels.ScaleKernel:
    """``ScaleKernel(base(ard_num_dims=D))`` with ``batch_shape=[A]`` (one kernel per agent),
    every lengthscale above ``lengthscale_floor`` (a GPyTorch ``GreaterThan`` constraint)."""
    batch = torch.Size([n_agents])
    common = {
        "ard_num_dims": dim,
        "batch_shape": batch,
        "lengthscale_constraint": gpytorch.constraints.GreaterThan(lengthscale_floor),
    }
    if name == "rbf":
        base = gpytorch.kernels.RBFKernel(**common)
    elif name == "matern52":
        base = gpytorch.kernels.MaternKernel(nu=2.5, **common)
    elif name == "rq":
        base = gpytorch.kernels.RQKernel(**common)
    else:
        raise ValueError(f"kernel must be one of {KERNELS}, got {name!r}")
    return gpytorch.kernels.ScaleKernel(base, batch_shape=batch)


class BatchedExactGP(gpytorch.models.ExactGP, BatchedMultiOutputGPyTorchModel):
    """Zero-mean exact GP, one independent GP per agent (``batch_shape=[A]``): a GPyTorch
    ``ExactGP`` and a BoTorch batched GPyTorch model, as BoTorch's own GPs are, so that BoTorch's
    fitting utilities (:func:`fit_exact_mll`) take it as it is and fit each agent's
    hyperparameters independently (BoTorch's batched L-BFGS-B over the ``[A]`` batch).

    Args:
        train_x: ``[A, n, D]``; train_y: ``[A, n]``.
        likelihood: a ``GaussianLikelihood`` with ``batch_shape=[A]``.
        covar_module: from :func:`make_kernel`.
    """

    def __init__(self, train_x, train_y, likelihood, covar_module) -> None:
        super().__init__(train_x, train_y, likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=covar_module.batch_shape)
        self.covar_module = covar_module
        # BoTorch's bookkeeping of a batched model with one output: the agents are the batch,
        # which its fitting treats as independent problems
        self._num_outputs = 1
        self._input_batch_shape = self._aug_batch_shape = covar_module.batch_shape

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
    lengthscale_floor: float = 0.01,
) -> BatchedExactGP:
    """A :class:`BatchedExactGP` in float64 with initial hyperparameters (unit reward scale)."""
    batch = torch.Size([n_agents])
    likelihood = gpytorch.likelihoods.GaussianLikelihood(
        batch_shape=batch, noise_constraint=gpytorch.constraints.GreaterThan(noise_floor)
    )
    covar = make_kernel(kernel, n_agents, dim, lengthscale_floor)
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


def flat_targets(y: Tensor) -> Tensor:
    """``[A]`` bool: the agents whose targets ``y [A, S]`` are all equal (nothing to fit)."""
    spread = y.amax(-1) - y.amin(-1)
    return spread <= 1e-12 * y.abs().amax(-1).clamp(min=1.0)


def parameters_snapshot(module: torch.nn.Module) -> dict[str, Tensor]:
    """A copy of every parameter of ``module`` (hyperparameters, inducing inputs)."""
    return {n: p.detach().clone() for n, p in module.named_parameters()}


def restore_parameters(
    module: torch.nn.Module, snapshot: dict[str, Tensor], agents: Tensor | None = None
) -> None:
    """Put back the parameters of a :func:`parameters_snapshot`; with ``agents`` (``[A]`` bool)
    only those agents' (every parameter of a batched model has the agents first)."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            if name not in snapshot:
                continue
            if agents is None:
                p.copy_(snapshot[name])
            elif p.shape[:1] == agents.shape:
                p[agents] = snapshot[name][agents]


def machine_cores() -> int:
    """The cores this process may run on (its CPU affinity, else ``os.cpu_count()``)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # no affinity on macOS and Windows
        return os.cpu_count() or 1


@contextmanager
def fitting_threads(threads: int | None) -> Iterator[None]:
    """Run a fit with ``threads`` torch intra-op threads and single-threaded BLAS (``None``: the
    process's settings, unchanged); the previous thread count comes back afterwards.

    L-BFGS-B takes many small sequential steps. SciPy >= 1.15's L-BFGS-B calls OpenBLAS, whose
    idle threads spin against torch's (a known SciPy behaviour; BoTorch limits them in its own
    SciPy calls, but not in the batched fit that ``fit_gpytorch_mll`` runs here), and on two
    shared cores torch's OpenMP threads cost more than they give on a bound over 10 x 64 x 1000
    kernel entries. Measured on refits of 10 agents x 1000 points (30 steps, GPyTorch's bound)
    while the 2-core machine was shared (load 4), four refits each: 47-58 s with the process's
    2 torch + 2 BLAS threads, 24-54 s with 2 + 1, 2.6-3.8 s with 1 + 1 (4.6 s with 2 + 2 when
    it was idle; ``benchmarks/refit_cost.py``). More threads than :func:`machine_cores` only
    spin against each other: ``threads`` is capped there (the trainer warns of it).
    """
    if threads is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(min(threads, machine_cores()))
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(before)


def run_mll_fit(
    mll: MarginalLogLikelihood,
    *,
    steps: int,
    lr: float = 0.05,
    optimizer: str = "lbfgs",
    threads: int | None = 1,
    context: AbstractContextManager | None = None,
) -> bool:
    """BoTorch's ``fit_gpytorch_mll`` on ``mll`` (L-BFGS-B with at most ``steps`` iterations, or
    ``steps`` Adam steps at ``lr``) under :func:`fitting_threads` and ``context``; its warnings
    (an optimiser that stopped at ``steps``) are silenced. Returns False where BoTorch gave up
    (``ModelFittingError``, after its rollback and retries); the model is left in eval mode."""
    if optimizer == "adam":
        kwargs = {
            "optimizer": fit_gpytorch_mll_torch,
            "optimizer_kwargs": {
                "step_limit": steps,
                "optimizer": partial(torch.optim.Adam, lr=lr),
            },
        }
    else:
        kwargs = {"optimizer_kwargs": {"options": {"maxiter": steps}}}
    try:
        with fitting_threads(threads), context or nullcontext(), warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizationWarning)
            fit_gpytorch_mll(mll, **kwargs)
    except ModelFittingError:
        return False
    finally:
        mll.model.eval()
    return True


def fit_exact_mll(
    gp: BatchedExactGP,
    x: Tensor,
    y: Tensor,
    *,
    steps: int,
    lr: float = 0.05,
    optimizer: str = "lbfgs",
    keep_flat: bool = True,
    threads: int | None = 1,
) -> bool:
    """Maximise each agent's exact marginal likelihood, independently of the other agents:
    GPyTorch's ``ExactMarginalLogLikelihood`` (dense Cholesky below 800 points) fitted by
    BoTorch's ``fit_gpytorch_mll``, with its rollback and retries on numerical failure.

    Args:
        gp: the model whose kernel and likelihood are fitted in place (its train data become
            ``x``, ``y``).
        x: ``[A, S, D]``; y: ``[A, S]`` (unit reward scale).
        steps: iterations of the optimiser.
        lr: Adam's learning rate (``optimizer="adam"``).
        optimizer: ``lbfgs`` (BoTorch's default: L-BFGS-B, one independent problem per agent)
            or ``adam`` (BoTorch's torch loop; elementwise, so also independent per agent).
            Measured in ``benchmarks/reward_model_cost.py`` (README, "Reward-model cost").
        keep_flat: agents whose targets are all equal keep their hyperparameters
            (:attr:`GPHyperConfig.fit_flat_targets`).
        threads: :func:`fitting_threads` (:attr:`GPHyperConfig.fit_threads`).

    Returns:
        Whether the fit succeeded; on failure the previous hyperparameters are kept.
    """
    flat = flat_targets(y) if keep_flat else torch.zeros(y.shape[0], dtype=torch.bool)
    if bool(flat.all()):
        return True
    before = parameters_snapshot(gp)
    gp.set_train_data(x, y, strict=False)
    mll = ExactMarginalLogLikelihood(gp.likelihood, gp)
    if not run_mll_fit(mll, steps=steps, lr=lr, optimizer=optimizer, threads=threads):
        return False
    restore_parameters(gp, before, flat)
    return True
