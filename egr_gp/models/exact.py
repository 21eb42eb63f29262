"""Exact GP reward model: a batched GPyTorch ``ExactGP`` over a bounded memory, with a cached
Cholesky factor.

Why not the straightforward GPyTorch path: for 10 agents with 2000 points each, the library's
first posterior costs ~3 s, ``get_fantasy_model`` ~3.4 s for one new point, and above 800 points its
default solver (CG) inflates small variances (docs/models.md, "Exact GP"). Here:

* **Bounded memory** (``capacity`` points per agent) with a configurable policy: ``window`` keeps
  the latest points (tracks a reward that drifts as policies learn), ``reservoir`` keeps a uniform
  sample of everything seen (Vitter's algorithm R, vectorised per agent).
* **One factorisation per batch of observations**, not per observation: ``observe`` only writes
  into the memory; the first ``predict`` afterwards factorises ``k(X, X) + sigma^2 I`` once
  (float64, jitter escalation) and caches ``L`` and ``alpha``; every later prediction is
  ``O(Q W^2)`` for Q queries.
* **Hyperparameters refit on a schedule** (``fit()``, or on the ``fit_every`` / ``fit_growth``
  schedule of observe calls) by Adam on the exact marginal likelihood with a dense Cholesky, on
  at most ``fit_points`` of the held points.

The posterior is the textbook one for the held data and is tested against both a closed form and
the GPyTorch model's own (slow) posterior.

Shapes: A agents, S observations, Q queries, D features, W = capacity.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import gpytorch
import torch
from torch import Tensor

from egr_gp.models.base import (
    RewardModel,
    check_generator_state,
    check_module_state,
    check_state_count,
    check_state_scale,
)
from egr_gp.models.gp import (
    GPHyperConfig,
    fit_due,
    fit_exact_mll,
    kernel_matrix,
    make_gp,
    noise,
    outputscale,
    parameters_snapshot,
    restore_parameters,
    rms,
    robust_cholesky,
    validate_gp_config,
)
from egr_gp.models.registry import register_reward_model

MEMORY_POLICIES = ("window", "reservoir")
log = logging.getLogger(__name__)


@dataclass
class ExactGPConfig(GPHyperConfig):
    """Configuration of :class:`ExactGPRewardModel` (also the Hydra ``model=exact`` schema).

    Attributes:
        capacity: points held per agent (W).
        memory_policy: ``window`` (latest W) or ``reservoir`` (uniform sample of all seen).
        query_chunk: queries per block in ``predict`` (bounds memory to A x W x chunk).
        the rest: see :class:`~egr_gp.models.gp.GPHyperConfig`.
    """

    kind: str = "exact"
    capacity: int = 1000
    memory_policy: str = "window"
    query_chunk: int = 256  # cache-sized blocks: measured fastest here (0.66 s vs 0.87 s at 4096)


def validate_exact_config(cfg: ExactGPConfig) -> None:
    """Raise a ValueError naming the first out-of-range field."""
    validate_gp_config(cfg)
    if cfg.memory_policy not in MEMORY_POLICIES:
        raise ValueError(
            f"model.memory_policy must be one of {MEMORY_POLICIES}, got {cfg.memory_policy!r}"
        )
    for name in ("capacity", "query_chunk"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"model.{name} must be >= 1, got {getattr(cfg, name)!r}")


class ExactGPRewardModel(RewardModel):
    """A batch of A exact GPs over bounded memories (see the module docstring).

    Args:
        n_agents: A.
        dim: D, the feature dimension (features in [0, 1]).
        config: :class:`ExactGPConfig`.
        seed: seeds the reservoir and fit-subset draws.
        device: where the memory, the factor and the GP module live.
    """

    kind = "exact"
    state_keys = ("gp", "x", "y", "y_scale", "n_seen", "observe_calls", "generator")

    def __init__(
        self,
        n_agents: int,
        dim: int,
        config: ExactGPConfig | None = None,
        *,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(n_agents, dim, device, seed=seed)
        self.config = cfg = config or ExactGPConfig()
        validate_exact_config(cfg)
        self.gp = make_gp(
            cfg.kernel,
            n_agents,
            dim,
            noise_floor=cfg.noise_floor,
            noise_init=cfg.noise_init,
            outputscale_init=cfg.outputscale_init,
            lengthscale_init=cfg.lengthscale_init,
            lengthscale_floor=cfg.lengthscale_floor,
        ).to(self.device)
        self.x = torch.zeros(n_agents, 0, dim, dtype=torch.float64, device=self.device)
        self.y = torch.zeros(n_agents, 0, dtype=torch.float64, device=self.device)
        self.y_scale = float(cfg.reward_scale or 1.0)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self._cache: tuple[Tensor, Tensor] | None = None
        self._observe_calls = 0

    @property
    def n_held(self) -> int:
        return self.x.shape[1]

    # -- data ---------------------------------------------------------------------------------

    def observe(self, x: Tensor, y: Tensor) -> None:
        x, y = self._check_xy(x, y)
        x, y = x.to(torch.float64), y.to(torch.float64)
        cap = self.config.capacity
        if self.config.memory_policy == "window":
            self.x = torch.cat([self.x, x], dim=1)[:, -cap:]
            self.y = torch.cat([self.y, y], dim=1)[:, -cap:]
        else:
            self._reservoir_insert(x, y)
        self.n_seen += x.shape[1]
        self._cache = None
        self._observe_calls += 1
        if fit_due(self._observe_calls, self.config.fit_every, self.config.fit_growth):
            self.fit()

    def _reservoir_insert(self, x: Tensor, y: Tensor) -> None:
        """Vitter's algorithm R for a batch: point t (0-based over all seen) replaces a uniform
        slot with probability W / (t + 1); when two points of one batch pick the same slot the
        later one wins, as in the sequential algorithm."""
        cap, held, n = self.config.capacity, self.n_held, x.shape[1]
        free = min(cap - held, n)
        if free > 0:
            self.x = torch.cat([self.x, x[:, :free]], dim=1)
            self.y = torch.cat([self.y, y[:, :free]], dim=1)
            x, y, n = x[:, free:], y[:, free:], n - free
        if n == 0:
            return
        dev = self.device
        t = self.n_seen + free + torch.arange(n, dtype=torch.float64, device=dev)  # global index
        u = torch.rand(self.n_agents, n, generator=self.generator, dtype=torch.float64, device=dev)
        slot = (u * (t + 1)).long()  # uniform in [0, t]
        accepted = slot < cap
        point = torch.arange(n, device=dev).expand(self.n_agents, n)
        winner = torch.full((self.n_agents, cap), -1, dtype=torch.long, device=dev)
        winner.scatter_reduce_(1, slot.clamp(max=cap - 1), torch.where(accepted, point, -1), "amax")
        replace = winner >= 0
        src = winner.clamp(min=0)
        self.x = torch.where(
            replace.unsqueeze(-1), x.gather(1, src.unsqueeze(-1).expand(-1, -1, self.dim)), self.x
        )
        self.y = torch.where(replace, y.gather(1, src), self.y)

    # -- hyperparameters ------------------------------------------------------------------------

    def fit(self) -> None:
        self.n_fits += 1
        if self.n_held == 0:
            return
        cfg = self.config
        if cfg.reward_scale is None:
            scale = rms(self.y)
            if scale > 0:
                self.y_scale = scale
        x, y = self.x, self.y / self.y_scale
        if self.n_held > cfg.fit_points:
            idx = torch.randperm(self.n_held, generator=self.generator, device=self.device)
            idx = idx[: cfg.fit_points]
            x, y = x[:, idx], y[:, idx]
        before = parameters_snapshot(self.gp)
        if cfg.fit_steps and not fit_exact_mll(
            self.gp,
            x,
            y,
            steps=cfg.fit_steps,
            lr=cfg.fit_lr,
            optimizer=cfg.fit_optimizer,
            keep_flat=not cfg.fit_flat_targets,
            threads=cfg.fit_threads,
        ):
            log.warning("exact GP: the hyperparameter fit failed; the previous ones are kept")
        self._cache = None
        try:  # a fit BoTorch calls a success may still leave a kernel matrix we cannot factor
            self._factor()
        except torch.linalg.LinAlgError:
            log.warning("exact GP: the fitted kernel is not positive definite; the previous kept")
            restore_parameters(self.gp, before)
            self._cache = None

    # -- posterior ----------------------------------------------------------------------------

    @torch.no_grad()
    def _factor(self) -> tuple[Tensor, Tensor]:
        if self._cache is None:
            k = kernel_matrix(self.gp, self.x, self.x)
            k.diagonal(dim1=-2, dim2=-1).add_(noise(self.gp)[:, None])
            lower = robust_cholesky(k)
            alpha = torch.cholesky_solve((self.y / self.y_scale).unsqueeze(-1), lower).squeeze(-1)
            self._cache = (lower, alpha)
        return self._cache

    @torch.no_grad()
    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x = self._check_x(x).to(torch.float64)
        prior_var = outputscale(self.gp)[:, None]  # [A, 1]
        if self.n_held == 0:
            mean = torch.zeros(x.shape[:2], dtype=torch.float64, device=self.device)
            return mean, (prior_var.sqrt() * self.y_scale).expand_as(mean).clone()
        lower, alpha = self._factor()
        means, stds = [], []
        for chunk in x.split(self.config.query_chunk, dim=1):
            k_star = kernel_matrix(self.gp, chunk, self.x)  # [A, c, W]
            means.append(k_star @ alpha.unsqueeze(-1))
            v = torch.linalg.solve_triangular(lower, k_star.transpose(-1, -2), upper=False)
            var = (prior_var - v.square().sum(-2)).clamp_min(0.0)
            stds.append(var.sqrt())
        mean = torch.cat(means, dim=1).squeeze(-1) * self.y_scale
        return mean, torch.cat(stds, dim=1) * self.y_scale

    @torch.no_grad()
    def predict_mean(self, x: Tensor) -> Tensor:
        """:meth:`predict`'s mean without the triangular solve of its variance (same chunks,
        the same numbers)."""
        x = self._check_x(x).to(torch.float64)
        if self.n_held == 0:
            return torch.zeros(x.shape[:2], dtype=torch.float64, device=self.device)
        _, alpha = self._factor()
        means = [
            kernel_matrix(self.gp, c, self.x) @ alpha.unsqueeze(-1)
            for c in x.split(self.config.query_chunk, dim=1)
        ]
        return torch.cat(means, dim=1).squeeze(-1) * self.y_scale

    def posterior_block(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Joint posterior ``(mean [b, A, q], covariance [b, A, q, q])`` at ``x [b, A, q, D]``,
        differentiable in ``x`` (the factor of the held data is a constant here)."""
        x = x.to(torch.float64)
        s2 = self.y_scale * self.y_scale  # inf beyond 1.3e154, not Python's OverflowError
        k_qq = kernel_matrix(self.gp, x, x)  # [b, A, q, q]
        if self.n_held == 0:
            return x.new_zeros(x.shape[:-1]), k_qq * s2
        lower, alpha = self._factor()
        k_star = kernel_matrix(self.gp, x, self.x)  # [b, A, q, W]
        mean = (k_star @ alpha.unsqueeze(-1)).squeeze(-1) * self.y_scale
        v = torch.linalg.solve_triangular(lower, k_star.transpose(-1, -2), upper=False)
        return mean, (k_qq - v.transpose(-1, -2) @ v) * s2

    def noise_variance(self) -> Tensor:
        return noise(self.gp).detach() * self.y_scale * self.y_scale

    def gpytorch_posterior(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """The same posterior through GPyTorch's own ``ExactGP`` prediction (slow; a reference).

        Uses Cholesky (not CG) whatever the size, so it is the exact posterior.
        """
        x = self._check_x(x).to(torch.float64)
        self.gp.set_train_data(self.x, self.y / self.y_scale, strict=False)
        self.gp.eval()
        with torch.no_grad(), gpytorch.settings.max_cholesky_size(10**9):
            f = self.gp(x)
            return f.mean * self.y_scale, f.variance.clamp_min(0).sqrt() * self.y_scale

    def state_dict(self) -> dict:
        """Everything needed to continue exactly (tensors and numbers: loads with weights_only)."""
        return {
            "gp": self.gp.state_dict(),
            "x": self.x,
            "y": self.y,
            "y_scale": self.y_scale,
            "n_seen": self.n_seen,
            "observe_calls": self._observe_calls,
            "generator": self.generator.get_state(),
        }

    def check_state_dict(self, state: dict) -> None:
        """Raise a ValueError naming what differs when ``state`` is not an exact GP's of this
        agent count, feature dim and kernel (another kind's, a crafted one)."""
        self._check_state(state)
        self._check_state_tensor("x", state["x"], ("A", None, "D"))
        held = state["x"].shape[1]
        self._check_state_tensor("y", state["y"], ("A", held))
        if held > self.config.capacity:
            raise ValueError(
                f"state_dict x holds {held} points, more than model.capacity = "
                f"{self.config.capacity}"
            )
        check_module_state("gp", state["gp"], self.gp)
        check_state_scale("y_scale", state["y_scale"])
        if check_state_count("n_seen", state["n_seen"]) < held:
            raise ValueError(
                f"state_dict n_seen must be at least the {held} points held, got {state['n_seen']}"
            )
        check_state_count("observe_calls", state["observe_calls"])
        check_generator_state("generator", state["generator"], self.generator)

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output; a ValueError (nothing changed) if it does not fit
        this model (:meth:`check_state_dict`)."""
        self.check_state_dict(state)
        self.gp.load_state_dict(state["gp"], keep_transforms=False)  # no transforms here
        self.x, self.y = state["x"].to(self.device), state["y"].to(self.device)
        self.y_scale, self.n_seen = float(state["y_scale"]), int(state["n_seen"])
        self._observe_calls = int(state["observe_calls"])
        self.generator.set_state(state["generator"])
        self._cache = None

    def prior_std(self) -> Tensor:
        return outputscale(self.gp).detach().sqrt() * self.y_scale

    @property
    def reward_scale(self) -> float:
        return self.y_scale

    def stats(self) -> dict[str, float]:
        ls = self.gp.covar_module.base_kernel.lengthscale.detach()
        return {
            "n_seen": float(self.n_seen),
            "n_held": float(self.n_held),
            "lengthscale_mean": float(ls.mean()),
            # reward units squared: inf when the scale's square overflows (scale > 1.3e154)
            "noise_mean": float(noise(self.gp).detach().mean()) * self.y_scale * self.y_scale,
            "outputscale_mean": float(outputscale(self.gp).detach().mean())
            * self.y_scale
            * self.y_scale,
            "reward_scale": self.y_scale,
        }


register_reward_model(
    "exact", config=ExactGPConfig, model=ExactGPRewardModel, validate=validate_exact_config
)
