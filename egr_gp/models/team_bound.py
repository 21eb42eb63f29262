"""The team GP's hyperparameters, Titsias' collapsed bound and the reservoir it is fitted on,
for :class:`~egr_gp.models.team.TeamGPRewardModel`.

The model: ``G_t = sum_i f(s_{t,i}) + eps_t`` with ``f ~ GP(0, s2 c)`` shared by all rovers
(``c`` a unit-outputscale GPyTorch kernel over the local-state cube) and one set of inducing inputs
``U``. With ``a_t = sum_i c(U, s_{t,i})`` the summed kernel features, the Nystrom approximation
of ``cov(G_t, G_u) = s2 sum_ij c(s_{t,i}, s_{u,j})`` is ``Q_tu = s2 a_t^T C_UU^{-1} a_u``, and
the collapsed (Titsias) bound of the data is

    log N(y; 0, Q + sigma^2 I) - sum_t (K_tt - Q_tt) / (2 sigma^2),
    K_tt = s2 sum_ij c(s_{t,i}, s_{t,j}),

computed here through the ``M x M`` matrices only (Woodbury), ``O(n N M + n N^2 + n M^2)`` per
group. :class:`TeamBound` is it as a GPyTorch ``MarginalLogLikelihood`` whose
``compute_custom_loss`` returns one negative bound per group, so BoTorch's ``fit_gpytorch_mll``
takes it as it takes the sparse model's SGPR bound: for several groups its batched L-BFGS-B
optimises each group's hyperparameters independently (:class:`TeamHypers` is a BoTorch batched
model whose batch is the groups), and Adam (``fit_gpytorch_mll_torch`` without a stopping
criterion, so a fixed number of elementwise steps) is independent per group by construction.

Shapes: G groups, n steps, N rovers (terms per step), M inducing inputs, D state dimensions.
"""

from __future__ import annotations

import math
from functools import partial

import gpytorch
import torch
from botorch.fit import fit_gpytorch_mll
from botorch.models.gpytorch import BatchedMultiOutputGPyTorchModel
from botorch.optim.fit import fit_gpytorch_mll_torch
from torch import Tensor

from egr_gp.models.gp import (
    cross_kernel,
    kernel_of_sqdist,
    kernel_of_sqdist_,
    make_kernel,
    sum_last,
)
from egr_gp.models.priors import log_prior, register_priors

_BOUND_JITTER = 1e-6  # added to C_UU (unit diagonal) inside the bound, so that its gradients exist


class TeamHypers(gpytorch.models.GP, BatchedMultiOutputGPyTorchModel):
    """Per-group kernel, noise and inducing inputs (every parameter has the groups first), as a
    BoTorch batched model whose batch is the groups.

    Args:
        kernel: ``rbf``, ``matern52`` or ``rq`` (:func:`~egr_gp.models.gp.make_kernel`, ARD).
        groups: G; dim: D; inducing: ``[G, M, D]`` initial inducing inputs.
        noise_floor, lengthscale_floor: lower bounds (unit reward scale, unit cube).
        priors: hyperparameter priors, one of :data:`~egr_gp.models.priors.PRIORS` (that
            module's docstring; ``gamma``'s outputscale prior has the initial outputscale as
            its mean, i.e. it is set from the reward scale).
        init: initial ``(noise, outputscale, lengthscale)`` (unit reward scale); the outputscale
            is also the ``gamma`` outputscale prior's mean.
    """

    def __init__(
        self,
        kernel: str,
        groups: int,
        dim: int,
        inducing: Tensor,
        *,
        noise_floor: float,
        lengthscale_floor: float,
        priors: str = "none",
        init: tuple[float, float, float] = (0.01, 1.0, 0.2),
    ) -> None:
        super().__init__()
        batch = torch.Size([groups])
        self.covar_module = make_kernel(kernel, groups, dim, lengthscale_floor)
        self.likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=batch, noise_constraint=gpytorch.constraints.GreaterThan(noise_floor)
        )
        self.inducing = torch.nn.Parameter(inducing.clone())
        register_priors(self.covar_module, self.likelihood, priors, dim, init[1])
        self._num_outputs = 1
        self._input_batch_shape = self._aug_batch_shape = batch
        self.double()
        f64 = partial(torch.tensor, dtype=torch.float64)  # not through float32 (1e-8 off)
        base = self.covar_module.base_kernel
        self.likelihood.noise, self.covar_module.outputscale, base.lengthscale = map(f64, init)
        self.eval()

    @property
    def groups(self) -> int:
        return self._aug_batch_shape[0]

    def corr(self, states: Tensor) -> Tensor:
        """``[G, M, Q]`` unit-outputscale kernel between the inducing inputs and
        ``states [G, Q, D]`` (:func:`~egr_gp.models.gp.cross_kernel`)."""
        return cross_kernel(self.covar_module.base_kernel, self.inducing, states)

    def within(self, states: Tensor) -> Tensor:
        """``[G, q, J, J]`` unit-outputscale kernel among the terms of each sum,
        ``states [G, q, J, D]``."""
        x = states / self.covar_module.base_kernel.lengthscale.unsqueeze(1)  # [G, q, J, D]
        # J is small: the differences themselves (exact zeros on the diagonal)
        return self.of_sqdist(sum_last((x.unsqueeze(-2) - x.unsqueeze(-3)).square()))

    def of_sqdist(self, d2: Tensor) -> Tensor:
        """The base kernel of the squared scaled distance ``d2 [G, ...]``
        (:func:`~egr_gp.models.gp.kernel_of_sqdist`)."""
        return kernel_of_sqdist(self.covar_module.base_kernel, d2)

    def of_sqdist_(self, d2: Tensor) -> Tensor:
        """:meth:`of_sqdist` overwriting ``d2`` (:func:`~egr_gp.models.gp.kernel_of_sqdist_`)."""
        return kernel_of_sqdist_(self.covar_module.base_kernel, d2)

    def outputscale(self) -> Tensor:
        return self.covar_module.outputscale.reshape(-1)

    def noise(self) -> Tensor:
        return self.likelihood.noise.reshape(-1)

    def log_prior(self) -> Tensor:
        """``[G]`` the log prior density of each group's hyperparameters (0 without priors)."""
        return log_prior(self, self.groups)

    def load_state_dict(self, state_dict, strict: bool = True, **kwargs):
        # the plain module's (BoTorch's version re-reads training targets, which this has none of)
        return torch.nn.Module.load_state_dict(self, state_dict, strict=strict)

    def forward(self, x: Tensor):  # pragma: no cover - the bound is computed directly
        raise NotImplementedError("TeamHypers holds hyperparameters; see collapsed_bound")


def collapsed_bound(hypers: TeamHypers, x: Tensor, y: Tensor) -> Tensor:
    """Titsias' collapsed bound per group (module docstring), differentiable.

    Args:
        x: ``[G, n, N, D]`` local states of n steps; y: ``[G, n]`` team rewards (unit scale).

    Returns:
        ``[G]``.
    """
    g, n, n_terms, d = x.shape
    s2, sigma2 = hypers.outputscale(), hypers.noise()
    snr = s2 / sigma2
    z = hypers.inducing
    m = z.shape[-2]
    eye = torch.eye(m, dtype=x.dtype, device=x.device)
    l_uu = torch.linalg.cholesky(hypers.corr(z) + _BOUND_JITTER * eye)
    a = hypers.corr(x.reshape(g, n * n_terms, d)).reshape(g, m, n, n_terms).sum(-1)  # [G, M, n]
    k_tt = hypers.within(x).sum((-1, -2))  # [G, n]
    v = torch.linalg.solve_triangular(l_uu, a, upper=False)  # [G, M, n]
    l_b = torch.linalg.cholesky(eye + snr[:, None, None] * (v @ v.transpose(-1, -2)))
    c = torch.linalg.solve_triangular(l_b, v @ y.unsqueeze(-1), upper=False)
    quad = (y.square().sum(-1) - snr * c.square().sum((-1, -2))) / sigma2
    logdet = n * sigma2.log() + 2 * l_b.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    trace = s2 * (k_tt.sum(-1) - v.square().sum((-1, -2))) / (2 * sigma2)
    return -0.5 * (n * math.log(2 * math.pi) + logdet + quad) - trace


class TeamBound(gpytorch.mlls.MarginalLogLikelihood):
    """The collapsed bound (plus the log prior) per step, as a GPyTorch MLL for BoTorch's
    ``fit_gpytorch_mll``; ``compute_custom_loss()`` is ``[G]`` (0 for inactive groups).

    Args:
        hypers: the :class:`TeamHypers` fitted in place; x: ``[G, n, N, D]``; y: ``[G, n]``;
        active: ``[G]`` bool, the groups whose bound is optimised.
    """

    def __init__(self, hypers: TeamHypers, x: Tensor, y: Tensor, active: Tensor) -> None:
        super().__init__(hypers.likelihood, hypers)
        self.x, self.y, self.active = x, y, active

    def compute_custom_loss(self) -> Tensor:
        value = (
            collapsed_bound(self.model, self.x, self.y) + self.model.log_prior()
        ) / self.x.shape[1]
        return torch.where(self.active, -value, torch.zeros_like(value))

    def forward(self, *args, **kwargs):  # pragma: no cover - BoTorch calls compute_custom_loss
        return -self.compute_custom_loss()


def fit_team_bound(
    hypers: TeamHypers,
    x: Tensor,
    y: Tensor,
    active: Tensor,
    *,
    steps: int,
    optimizer: str = "lbfgs",
    lr: float = 0.05,
) -> None:
    """Maximise each active group's bound through BoTorch's ``fit_gpytorch_mll``: ``lbfgs``
    (L-BFGS-B, ``steps`` iterations at most; batched and independent per group for G > 1) or
    ``adam`` (exactly ``steps`` Adam steps). Raises what the fit raises (the caller restores)."""
    mll = TeamBound(hypers, x, y, active)
    if optimizer == "adam":
        kwargs = {
            "optimizer": fit_gpytorch_mll_torch,
            "optimizer_kwargs": {
                "step_limit": steps,
                "optimizer": partial(torch.optim.Adam, lr=lr),
                "stopping_criterion": None,
            },
        }
    else:
        kwargs = {"optimizer_kwargs": {"options": {"maxiter": steps}}}
    with torch.enable_grad():  # also when called from a no-grad observe
        fit_gpytorch_mll(mll, **kwargs)
    hypers.eval()


def reservoir_insert(
    x_held: Tensor | None,
    y_held: Tensor | None,
    x: Tensor,
    y: Tensor,
    n_seen: int,
    capacity: int,
    generators: list[torch.Generator],
) -> tuple[Tensor, Tensor]:
    """The bound's data: a uniform sample of at most ``capacity`` steps per group, Vitter's
    algorithm R as in :class:`~egr_gp.models.exact.ExactGPRewardModel` (when two steps of one
    batch pick the same slot the later wins), each group drawing from its own generator (one
    draw per group per call, so that groups stay independent).

    Args:
        x_held: ``[G, h, N, D]`` or None; y_held: ``[G, h]`` or None: the sample so far.
        x: ``[G, n, N, D]``; y: ``[G, n]``: new steps; n_seen: steps seen before them.

    Returns:
        The new ``(x_held, y_held)``.
    """
    held = 0 if y_held is None else y_held.shape[1]
    n, groups, dev = x.shape[1], x.shape[0], x.device
    free = min(capacity - held, n)
    if free > 0:
        xs, ys = x[:, :free], y[:, :free]
        x_held = xs if x_held is None else torch.cat([x_held, xs], dim=1)
        y_held = ys if y_held is None else torch.cat([y_held, ys], dim=1)
        x, y, n = x[:, free:], y[:, free:], n - free
    if n == 0:
        return x_held, y_held
    t = n_seen + free + torch.arange(n, dtype=torch.float64, device=dev)  # global index
    u = torch.stack([torch.rand(n, generator=gen, dtype=torch.float64) for gen in generators])
    slot = (u.to(dev) * (t + 1)).long()  # uniform in [0, t]
    accepted = slot < capacity
    point = torch.arange(n, device=dev).expand(groups, n)
    winner = torch.full((groups, capacity), -1, dtype=torch.long, device=dev)
    winner.scatter_reduce_(
        1, slot.clamp(max=capacity - 1), torch.where(accepted, point, -1), "amax"
    )
    replace, src = winner >= 0, winner.clamp(min=0)
    take = src[..., None, None].expand(-1, -1, *x.shape[2:])
    x_held = torch.where(replace[..., None, None], x.gather(1, take), x_held)
    return x_held, torch.where(replace, y.gather(1, src), y_held)


def initial_inducing(inducing: Tensor | None, groups: int, dim: int, m: int, seed: int) -> Tensor:
    """``[G, M, D]`` float64 inducing inputs: ``inducing`` (``[M, D]`` for every group, or
    ``[G, M, D]``), or a scrambled Sobol set of ``m`` points drawn from ``seed``."""
    if inducing is None:
        sobol = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed)
        inducing = sobol.draw(m, dtype=torch.float64)
    inducing = torch.as_tensor(inducing, dtype=torch.float64)
    if inducing.ndim == 2:
        inducing = inducing.expand(groups, *inducing.shape)
    if inducing.ndim != 3 or inducing.shape[0] != groups or inducing.shape[2] != dim:
        raise ValueError(
            f"inducing must have shape [M, D] or [G, M, D] with G = {groups}, D = {dim}, "
            f"got {tuple(inducing.shape)}"
        )
    return inducing
