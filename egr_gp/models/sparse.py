"""Sparse GP reward model: inducing points, running sufficient statistics, and refits to the
collapsed SGPR bound.

For inducing inputs ``Z`` (M points per agent; a scrambled Sobol set in the feature cube
[0, 1]^D at first) the DTC/VFE posterior needs only ``S = sum_x c(x) c(x)^T`` and
``r = sum_x c(x) y`` over all observations, with ``c(x) = k(Z, x) / outputscale``. So ``observe``
costs ``O(M^2)`` per point and the memory is ``O(M^2)`` whatever was seen; each prediction costs
two ``M x M`` Cholesky factors (cached between observations) and ``O(M^2)`` per query. With the
inducing points at the data, the posterior is the exact GP's (tested).

Refits (``fit()``, or on the ``fit_every`` schedule of observe calls) fit the kernel, the noise
and the inducing inputs to Titsias' collapsed bound (computed directly in torch, the value of
GPyTorch's ``InducingPointKernel`` with its ``ExactMarginalLogLikelihood``, through BoTorch's
fitting; :func:`~egr_gp.models.sgpr.fit_sgpr`), warm-started from the last fit, on a bounded
reservoir sample of the observations (``fit_capacity`` points per agent). The bound knows the
inducing points: fitted instead by the exact likelihood of the reservoir (the former behaviour,
retired) the lengthscales fell to 0.014-0.06 in the unit cube, far below the spacing of 64 fixed
points, and the posterior was the prior almost everywhere. Since the statistics depend on the
hyperparameters and on ``Z``, they are then rebuilt from the reservoir, each point weighted by
``n_seen / n_held`` so that the posterior keeps the confidence of everything seen; between
refits they are exact for all data. (GPyTorch's own SGPR has no online update, and adds a
diagonal correction to the predictive variance.)

Shapes: A agents, S observations, Q queries, D features, M inducing points.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from egr_gp.models.base import RewardModel, check_state_count
from egr_gp.models.exact import ExactGPConfig, ExactGPRewardModel
from egr_gp.models.gp import (
    GPHyperConfig,
    cross_kernel,
    fit_due,
    noise,
    outputscale,
    parameters_snapshot,
    restore_parameters,
    rms,
    robust_cholesky,
    validate_gp_config,
)
from egr_gp.models.priors import PRIORS, register_priors
from egr_gp.models.registry import register_reward_model
from egr_gp.models.sgpr import fit_sgpr

log = logging.getLogger(__name__)


@dataclass
class SparseGPConfig(GPHyperConfig):
    """Configuration of :class:`SparseGPRewardModel` (also the Hydra ``model=sparse`` schema).

    Attributes:
        n_inducing: M, inducing points per agent (64 suits D <= 4, 128-256 D = 6-8).
        fit_capacity: reservoir points per agent kept for hyperparameter refits.
        fit_points: points of the reservoir the refit's objective uses (the SGPR bound costs
            ``O(S M^2)``, so by default all of it).
        learn_inducing: fit the inducing inputs too (else they stay where they are: the Sobol
            set).
        fit_steps: L-BFGS-B iterations per refit, 10 here (30 before; see below).
        query_chunk: queries per block in ``predict``.
        priors: hyperparameter priors, one of :data:`~egr_gp.models.priors.PRIORS` (its
            docstring), added to the bound of the refits; ``gamma``'s outputscale prior has mean
            ``outputscale_init``.
        the rest: see :class:`~egr_gp.models.gp.GPHyperConfig`.

    The refit settings were chosen by measurement (2026-12-15, ``benchmarks/refit_cost.py``; the
    trainer's reservoirs, 10 agents x 1000 points, D = 3, M = 64). Every refit warm-starts from
    the current hyperparameters and inducing inputs (it did before). The former settings (30
    steps, GPyTorch's bound, the process's threads) took 4.6 s a refit idle and 46 s on the
    shared 2-core machine: 48 evaluations of the bound at 50-100 ms, and SciPy's L-BFGS-B against
    OpenBLAS threads (3.1 s of 11 s in one profile; :func:`~egr_gp.models.gp.fitting_threads`).
    Candidates, chained over five refits of three training runs (one every 10 iterations, each
    keeping its own fit), scored by the held-out NLL per point of the next iteration's
    observations against the former settings (mean +- sd over the 15 refits): the noise, the
    former settings on a random 90% of each reservoir, three draws, -0.001 / +0.004 / +0.005
    +- 0.008; 15 steps +0.003 +- 0.008; 10 steps +0.004 +- 0.013; 5 steps after a first fit of
    30 +0.007 +- 0.011; 500 of the 1000 points +0.012 +- 0.020; inducing inputs fixed after the
    first fit +0.013 +- 0.015. 10 steps is the cheapest within the noise; ``refit_cost.py`` on
    three other runs (9 refits): 10 steps -0.001 +- 0.010 (noise +0.003 +- 0.005), 0.72 s a
    refit against 4.6 s, the same hour; 15 steps +0.002 +- 0.010. The bound per point on the
    reservoir, which the fit maximises, ends 0.008 lower (the noise: 0.0002): fewer steps
    optimise it less, without a worse prediction of new data.
    """

    kind: str = "sparse"
    n_inducing: int = 64
    fit_capacity: int = 1000
    fit_points: int = 1000
    fit_steps: int = 10
    learn_inducing: bool = True
    query_chunk: int = 1024  # cache-sized blocks: 3x faster than 16384 here
    priors: str = "none"


def validate_sparse_config(cfg: SparseGPConfig) -> None:
    """Raise a ValueError naming the first out-of-range field."""
    validate_gp_config(cfg)
    for name in ("n_inducing", "fit_capacity", "query_chunk"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"model.{name} must be >= 1, got {getattr(cfg, name)!r}")
    if cfg.priors not in PRIORS:
        raise ValueError(f"model.priors must be one of {PRIORS}, got {cfg.priors!r}")


class SparseGPRewardModel(RewardModel):
    """A batch of A sparse GPs with streaming sufficient statistics (see the module docstring).

    Args:
        n_agents: A; dim: D; config: :class:`SparseGPConfig`.
        inducing: optional ``[M, D]`` or ``[A, M, D]`` inducing inputs replacing the Sobol set.
        seed: seeds the Sobol set, the reservoir and the fit-subset draws.
        device: where the statistics and the GP module live.
    """

    kind = "sparse"
    state_keys = ("memory", "S", "r", "inducing", "n_seen", "observe_calls")

    def __init__(
        self,
        n_agents: int,
        dim: int,
        config: SparseGPConfig | None = None,
        *,
        inducing: Tensor | None = None,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(n_agents, dim, device, seed=seed)
        self.config = cfg = config or SparseGPConfig()
        validate_sparse_config(cfg)
        # The reservoir and the hyperparameters live in an exact model over the reservoir.
        self.memory = ExactGPRewardModel(
            n_agents,
            dim,
            ExactGPConfig(
                **{
                    **{f.name: getattr(cfg, f.name) for f in fields(GPHyperConfig)},
                    "kind": "exact",
                    "fit_every": 0,  # the sparse model schedules its own refits
                },
                capacity=cfg.fit_capacity,
                memory_policy="reservoir",
            ),
            seed=seed,
            device=self.device,
        )
        self.gp = self.memory.gp
        register_priors(
            self.gp.covar_module, self.gp.likelihood, cfg.priors, dim, cfg.outputscale_init
        )
        if inducing is None:
            sobol = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed)
            inducing = sobol.draw(cfg.n_inducing, dtype=torch.float64)
        inducing = torch.as_tensor(inducing, dtype=torch.float64).to(self.device)
        if inducing.ndim == 2:
            inducing = inducing.expand(n_agents, *inducing.shape)
        if inducing.shape[0] != n_agents or inducing.shape[2] != dim:
            raise ValueError(
                f"inducing must have shape [M, D] or [A, M, D], got {tuple(inducing.shape)}"
            )
        self.inducing = inducing.contiguous()
        m = self.inducing.shape[1]
        self.S = torch.zeros(n_agents, m, m, dtype=torch.float64, device=self.device)
        self.r = torch.zeros(n_agents, m, dtype=torch.float64, device=self.device)
        self._cache: tuple[Tensor, Tensor] | None = None
        self._observe_calls = 0

    @property
    def y_scale(self) -> float:
        return self.memory.y_scale

    @property
    def reward_scale(self) -> float:
        return self.memory.y_scale

    def prior_std(self) -> Tensor:
        return self.memory.prior_std()

    def _corr(self, x: Tensor) -> Tensor:
        """``[A, M, n]`` unit-outputscale kernel between inducing points and x (computed directly:
        :func:`~egr_gp.models.gp.cross_kernel`, GPyTorch's formula)."""
        return cross_kernel(self.gp.covar_module.base_kernel, self.inducing, x)

    def observe(self, x: Tensor, y: Tensor) -> None:
        x, y = self._check_xy(x, y)
        x, y = x.to(torch.float64), y.to(torch.float64)
        with torch.no_grad():
            c = self._corr(x)
            self.S.baddbmm_(c, c.transpose(-1, -2))
            self.r.add_((c @ y.unsqueeze(-1)).squeeze(-1))
        self.memory.observe(x, y)
        self.n_seen += x.shape[1]
        self._cache = None
        self._observe_calls += 1
        if fit_due(self._observe_calls, self.config.fit_every, self.config.fit_growth):
            self.fit()

    def fit(self) -> None:
        self.n_fits += 1
        if self.memory.n_held == 0:
            return
        before = (
            parameters_snapshot(self.gp),
            self.inducing.clone(),
            self.memory.y_scale,
        )
        self._fit()
        try:  # a fit BoTorch calls a success may still leave factors we cannot compute
            self._factors()
        except torch.linalg.LinAlgError:
            log.warning("sparse GP: the fitted kernel is not positive definite; the previous kept")
            state, self.inducing, self.memory.y_scale = before
            restore_parameters(self.gp, state)
            self.memory._cache = None
            self._rebuild_statistics()

    def _fit(self) -> None:
        mem, cfg = self.memory, self.config
        if cfg.reward_scale is None:
            scale = rms(mem.y)
            if scale > 0:
                mem.y_scale = scale
        x, y = mem.x, mem.y / mem.y_scale
        if mem.n_held > cfg.fit_points:
            idx = torch.randperm(mem.n_held, generator=mem.generator, device=self.device)
            x, y = x[:, idx[: cfg.fit_points]], y[:, idx[: cfg.fit_points]]
        if cfg.fit_steps:
            ok, self.inducing = fit_sgpr(
                mem.gp,
                self.inducing,
                x,
                y,
                steps=cfg.fit_steps,
                lr=cfg.fit_lr,
                optimizer=cfg.fit_optimizer,
                learn_inducing=cfg.learn_inducing,
                keep_flat=not cfg.fit_flat_targets,
                threads=cfg.fit_threads,
            )
            if not ok:
                log.warning("sparse GP: the SGPR fit failed; the previous fit is kept")
        mem._cache = None
        self._rebuild_statistics()

    @torch.no_grad()
    def _rebuild_statistics(self) -> None:
        """The statistics from the reservoir under the current kernel and inducing inputs, each
        point weighted by ``n_seen / n_held``."""
        weight = self.n_seen / self.memory.n_held
        c = self._corr(self.memory.x)
        self.S = weight * (c @ c.transpose(-1, -2))
        self.r = weight * (c @ self.memory.y.unsqueeze(-1)).squeeze(-1)
        self._cache = None

    @torch.no_grad()
    def _factors(self) -> tuple[Tensor, Tensor]:
        if self._cache is None:
            # signal-to-noise ratio s2 / sigma2: the reward scale cancels (and squaring a scale
            # near 1e200 would overflow)
            snr = outputscale(self.gp) / noise(self.gp)  # [A]
            cmm = self._corr(self.inducing)
            l_mm = robust_cholesky(cmm)
            q = cmm + snr[:, None, None] * self.S
            l_q = robust_cholesky(q)
            # mean(x) = (s2 / sigma2) c(x)^T Q^-1 r, precomputed as a weight vector
            w = torch.cholesky_solve(self.r.unsqueeze(-1), l_q).squeeze(-1) * snr[:, None]
            # var(x) / s2 = 1 - c^T (Cmm^-1 - Q^-1) c: one matmul per query block instead of two
            # triangular solves (float64 keeps the difference of the two inverses accurate)
            delta = torch.cholesky_inverse(l_mm) - torch.cholesky_inverse(l_q)
            self._cache = (delta, w)
        return self._cache

    @torch.no_grad()
    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x = self._check_x(x).to(torch.float64)
        prior_std = outputscale(self.gp).sqrt()[:, None] * self.y_scale  # [A, 1]
        delta, w = self._factors()
        means, stds = [], []
        for chunk in x.split(self.config.query_chunk, dim=1):
            c = self._corr(chunk)  # [A, M, c]
            means.append((w.unsqueeze(-2) @ c).squeeze(-2))
            ratio = (1 - (delta @ c).mul_(c).sum(-2)).clamp_min(0.0)  # c * (delta @ c)
            stds.append(prior_std * ratio.sqrt())
        return torch.cat(means, dim=1), torch.cat(stds, dim=1)

    @torch.no_grad()
    def predict_mean(self, x: Tensor) -> Tensor:
        """:meth:`predict`'s mean without the variance's ``M^2`` work per query (same chunks,
        the same numbers)."""
        x = self._check_x(x).to(torch.float64)
        _, w = self._factors()
        means = [
            (w.unsqueeze(-2) @ self._corr(c)).squeeze(-2)
            for c in x.split(self.config.query_chunk, dim=1)
        ]
        return torch.cat(means, dim=1)

    def posterior_block(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Joint posterior ``(mean [b, A, q], covariance [b, A, q, q])`` at ``x [b, A, q, D]``,
        differentiable in ``x``: ``s2 (C_qq - c^T (Cmm^-1 - Q^-1) c)``."""
        x = x.to(torch.float64)
        delta, w = self._factors()
        s2 = outputscale(self.gp) * self.y_scale * self.y_scale  # [A]; inf, not OverflowError
        c = self.gp.covar_module.base_kernel(self.inducing, x).to_dense()  # [b, A, M, q]
        c_qq = self.gp.covar_module.base_kernel(x, x).to_dense()  # [b, A, q, q]
        mean = (w.unsqueeze(-2) @ c).squeeze(-2)
        cov = c_qq - c.transpose(-1, -2) @ delta @ c
        return mean, cov * s2[:, None, None]

    def noise_variance(self) -> Tensor:
        return self.memory.noise_variance()

    def state_dict(self) -> dict:
        return {
            "memory": self.memory.state_dict(),
            "S": self.S,
            "r": self.r,
            "inducing": self.inducing,
            "n_seen": self.n_seen,
            "observe_calls": self._observe_calls,
        }

    def check_state_dict(self, state: dict) -> None:
        """Raise a ValueError naming what differs when ``state`` is not a sparse GP's of this
        agent count and feature dim (another kind's, a crafted one)."""
        self._check_state(state)
        self.memory.check_state_dict(state["memory"])
        m = self.inducing.shape[1]  # model.n_inducing (or the inducing inputs it was built with)
        self._check_state_tensor("inducing", state["inducing"], ("A", m, "D"))
        self._check_state_tensor("S", state["S"], ("A", m, m))
        self._check_state_tensor("r", state["r"], ("A", m))
        check_state_count("n_seen", state["n_seen"])
        check_state_count("observe_calls", state["observe_calls"])

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output; a ValueError (nothing changed) if it does not fit
        this model (:meth:`check_state_dict`)."""
        self.check_state_dict(state)
        self.memory.load_state_dict(state["memory"])
        self.S, self.r, self.inducing = (state[k].to(self.device) for k in ("S", "r", "inducing"))
        self.n_seen, self._observe_calls = int(state["n_seen"]), int(state["observe_calls"])
        self._cache = None

    def stats(self) -> dict[str, float]:
        out = self.memory.stats()
        out.update(n_seen=float(self.n_seen), n_inducing=float(self.inducing.shape[1]))
        return out


register_reward_model(
    "sparse", config=SparseGPConfig, model=SparseGPRewardModel, validate=validate_sparse_config
)
