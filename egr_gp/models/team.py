"""The additive team GP: one model of the team reward over the joint state, fitted centrally.

``G_t = sum_i f(s_{t,i}) + eps_t``, ``f ~ GP(0, s2 c)`` shared by all rovers over a rover's local
state (the unit cube of a feature map's team states, :mod:`egr_gp.shaping.features`),
``eps ~ N(0, sigma^2)``. A sum of GP values is a GP (``cov(G_t, G_u) = s2 sum_ij c(s_{t,i},
s_{u,j})``); with one shared set of M inducing inputs ``U`` and ``u = f(U)``, ``G_t`` is the
linear-Gaussian model ``phi_t^T u + eps_t`` with the summed features
``phi_t = C_UU^{-1} a_t``, ``a_t = sum_i c(U, s_{t,i})`` (docs/models.md, "Team GP"). So:

* **Streaming statistics** (float64): ``S = sum_t a_t a_t^T`` and ``r = sum_t a_t G_t``. These
  are the phi-space sums ``A = sum phi phi^T = C^{-1} S C^{-1}``, ``b = sum phi G = C^{-1} r``
  held in the kernel's own coordinates (no ``C^{-1}`` in the running sums). ``observe`` costs
  ``O(n N M + n M^2)``.
* **Posterior of u** (:meth:`TeamGPRewardModel.posterior_u`; the posterior and the predictions
  are :class:`~egr_gp.models.team_posterior.TeamPosterior`'s): with ``Q = C_UU + (s2 / sigma^2)
  S``, ``mean = (s2 / sigma^2) C Q^{-1} r``, ``cov = s2 C Q^{-1} C`` (reward units).
* **Predictions of sums** ``sum_j w_j f(s_j)`` over any set of states (:meth:`predict`):
  ``a = sum_j w_j c(U, s_j)``, mean ``(s2 / sigma^2) a^T Q^{-1} r``, variance
  ``s2 (w^T C_SS w - a^T (C^{-1} - Q^{-1}) a)``: the collapsed-bound (SGPR) predictive of a
  linear functional, ``phi^T Sigma_u phi`` plus the part of the prior the inducing inputs do not
  explain (so far from ``U`` the std returns to the prior's, not to 0). With ``U`` at the data
  and N = 1 it is the exact GP posterior (tested). :meth:`predict_around` (R queries per base) and
  :meth:`predict_at` (each query names its base) take sums that differ from a base sum in a few
  terms (counterfactuals) through the changed terms only; :meth:`predict_swapped` takes sums
  whose every term is one of two states (a count map's counterfactuals: the base's or the
  rover's count shifted) from the two states' kernel rows.
* **Refits** (``fit()``, or on the ``fit_every`` / ``fit_growth`` schedule of observe calls) of
  the lengthscales, outputscale, noise and (``learn_inducing``) ``U`` to Titsias' collapsed bound
  over a bounded reservoir of steps (:mod:`egr_gp.models.team_bound`, through BoTorch's
  ``fit_gpytorch_mll``), optional hyperparameter priors; then the statistics are rebuilt from
  the reservoir, each step weighted by ``n_seen / n_held``.
* **Groups**: G independent problems (e.g. one per training seed), batch dimension first; every
  parameter, statistic, reservoir, reward scale and random stream is per group, so a group's
  results equal those of a model holding only that group (with the same seed; tested).

Shapes: G groups, n steps, N rovers (terms per step), q queries, J terms per query, M inducing
inputs, D state dimensions.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from botorch.exceptions.errors import ModelFittingError
from linear_operator.utils.errors import NotPSDError
from torch import Tensor

from egr_gp.domain.checks import all_finite
from egr_gp.models.base import (
    check_generator_state,
    check_module_state,
    check_state_count,
    check_state_scale,
    check_state_shape,
)
from egr_gp.models.gp import (
    GPHyperConfig,
    fit_due,
    flat_targets,
    parameters_snapshot,
    restore_parameters,
    rms,
    validate_gp_config,
)
from egr_gp.models.priors import PRIORS
from egr_gp.models.registry import register_team_model
from egr_gp.models.team_bound import (
    TeamHypers,
    fit_team_bound,
    initial_inducing,
    reservoir_insert,
)
from egr_gp.models.team_features import as_states, summed_features
from egr_gp.models.team_posterior import TeamPosterior

log = logging.getLogger(__name__)
# the keys of TeamGPRewardModel.state_dict
TEAM_STATE_KEYS = (
    "hypers",
    "S",
    "r",
    "y_scale",
    "x_held",
    "y_held",
    "generators",
    "n_seen",
    "n_fits",
    "observe_calls",
)


@dataclass
class TeamGPConfig(GPHyperConfig):
    """Configuration of :class:`TeamGPRewardModel` (the Hydra ``model=team`` schema).

    Attributes:
        n_inducing: M, inducing inputs shared by all rovers of a group.
        fit_capacity: reservoir steps per group kept for refits.
        fit_points: steps of the reservoir the bound uses (a random subset per group).
        learn_inducing: fit the inducing inputs too (else they stay at the Sobol set).
        priors: hyperparameter priors, ``none``, ``botorch`` or ``gamma``
            (:class:`~egr_gp.models.team_bound.TeamHypers`).
        query_chunk: sums per block in ``predict``.
        outputscale_init: f's prior variance in unit reward scale; 0.1 puts the prior std of a
            sum of 10 terms with independent states at about the reward scale.
        the rest: see :class:`~egr_gp.models.gp.GPHyperConfig` (``fit_steps`` are L-BFGS
            iterations at most or Adam steps exactly).
    """

    kind: str = "team"
    outputscale_init: float = 0.1
    n_inducing: int = 64
    fit_capacity: int = 1000
    fit_points: int = 1000
    learn_inducing: bool = True
    priors: str = "none"
    query_chunk: int = 4096


def validate_team_config(cfg: TeamGPConfig) -> None:
    """Raise a ValueError naming the first out-of-range field."""
    validate_gp_config(cfg)
    if cfg.priors not in PRIORS:
        raise ValueError(f"model.priors must be one of {PRIORS}, got {cfg.priors!r}")
    for name in ("n_inducing", "fit_capacity", "query_chunk"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"model.{name} must be >= 1, got {getattr(cfg, name)!r}")


class TeamGPRewardModel(TeamPosterior):
    """G independent additive team GPs (see the module docstring).

    Args:
        n_groups: G.
        dim: D, the local-state dimension (states in [0, 1]^D).
        config: :class:`TeamGPConfig`.
        seed: seeds the Sobol set of inducing inputs (the same for every group) and, without
            ``seeds``, the groups (``seed + g``).
        seeds: one seed per group (reservoir, fit subsets); None: ``seed + g``.
        inducing: ``[M, D]`` or ``[G, M, D]`` initial inducing inputs (default: a scrambled
            Sobol set drawn from ``seed``, the same for every group).
        device: where everything lives.
    """

    has_uncertainty = True

    def __init__(
        self,
        n_groups: int,
        dim: int,
        config: TeamGPConfig | None = None,
        *,
        seed: int = 0,
        seeds: Sequence[int] | None = None,
        inducing: Tensor | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        for name, value in (("n_groups", n_groups), ("dim", dim)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.config = cfg = config or TeamGPConfig()
        validate_team_config(cfg)
        self.n_groups, self.dim, self.device = n_groups, dim, torch.device(device)
        seeds = [seed + g for g in range(n_groups)] if seeds is None else list(seeds)
        if len(seeds) != n_groups:
            raise ValueError(f"seeds must have one seed per group ({n_groups}), got {len(seeds)}")
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        inducing = initial_inducing(inducing, n_groups, dim, cfg.n_inducing, seed)
        self.hypers = TeamHypers(
            cfg.kernel,
            n_groups,
            dim,
            inducing,
            noise_floor=cfg.noise_floor,
            lengthscale_floor=cfg.lengthscale_floor,
            priors=cfg.priors,
            init=(
                max(cfg.noise_init, 2 * cfg.noise_floor),
                cfg.outputscale_init,
                cfg.lengthscale_init,
            ),
        ).to(self.device)
        m = inducing.shape[1]
        self.S = torch.zeros(n_groups, m, m, dtype=torch.float64, device=self.device)
        self.r = torch.zeros(n_groups, m, dtype=torch.float64, device=self.device)
        self.y_scale = torch.ones(n_groups, dtype=torch.float64, device=self.device)
        if cfg.reward_scale is not None:
            self.y_scale.fill_(cfg.reward_scale)
        self.x_held: Tensor | None = None  # [G, n_held, N, D]
        self.y_held: Tensor | None = None  # [G, n_held]
        self.n_seen = self.n_fits = self._observe_calls = 0
        self._cache: tuple[Tensor, Tensor] | None = None

    @property
    def inducing(self) -> Tensor:
        """``[G, M, D]`` the inducing inputs."""
        return self.hypers.inducing.detach()

    @property
    def n_held(self) -> int:
        return 0 if self.y_held is None else self.y_held.shape[1]

    @property
    def reward_scale(self) -> Tensor:
        """``[G]`` the unit each group measures rewards in (targets are divided by it)."""
        return self.y_scale

    def prior_std(self) -> Tensor:
        """``[G]`` the prior std of f at one state (reward units)."""
        return self.hypers.outputscale().detach().sqrt() * self.y_scale

    def noise_variance(self) -> Tensor:
        """``[G]`` the fitted noise variance of G (reward units)."""
        return self.hypers.noise().detach() * self.y_scale.square()

    def _check_states(self, states: Tensor, name: str, ndim: int = 4) -> Tensor:
        return as_states(states, self.n_groups, self.dim, self.device, name, ndim)

    @torch.no_grad()
    def summed_features(self, states: Tensor, weights: Tensor | None = None) -> Tensor:
        """``a = sum_j w_j c(U, s_j)``: ``[G, M, q]`` for ``states [G, q, J, D]``, ``weights
        [G, q, J]`` (None: every term once). ``phi = C_UU^{-1} a``."""
        return summed_features(self.hypers, states, weights)

    @torch.no_grad()
    def observe(self, states: Tensor, g: Tensor) -> None:
        """Ingest n steps per group (and refit on the schedule).

        Args:
            states: ``[G, n, N, D]`` every rover's local state; g: ``[G, n]`` the team reward.
        """
        states = self._check_states(states, "states")
        g = torch.as_tensor(g).to(self.device, torch.float64)
        if g.shape != states.shape[:2]:
            raise ValueError(
                f"g must have shape [G, n] = {tuple(states.shape[:2])}, got {tuple(g.shape)}"
            )
        if not all_finite(g):
            raise ValueError(
                "g must be finite (no NaN or inf): the team model refuses such targets"
            )
        if self.x_held is not None and states.shape[2] != self.x_held.shape[2]:
            raise ValueError(
                f"states must have N = {self.x_held.shape[2]} rovers per step (as before), got "
                f"{states.shape[2]}"
            )
        a = self.summed_features(states)  # [G, M, n]
        self.S.baddbmm_(a, a.transpose(-1, -2))
        self.r.add_((a @ g.unsqueeze(-1)).squeeze(-1))
        self.x_held, self.y_held = reservoir_insert(
            self.x_held,
            self.y_held,
            states,
            g,
            self.n_seen,
            self.config.fit_capacity,
            self.generators,
        )
        self.n_seen += states.shape[1]
        self._cache = None
        self._observe_calls += 1
        if fit_due(self._observe_calls, self.config.fit_every, self.config.fit_growth):
            self.fit()

    # -- hyperparameters ------------------------------------------------------------------------

    def fit(self) -> None:
        """Refit every group with informative data to the collapsed bound of its reservoir
        (groups whose held rewards are all equal keep their hyperparameters unless
        ``fit_flat_targets``), then rebuild the statistics. A failed fit keeps the previous."""
        self.n_fits += 1
        if self.n_held == 0:
            return
        cfg = self.config
        before = (parameters_snapshot(self.hypers), self.y_scale.clone())
        if cfg.reward_scale is None:
            scale = torch.tensor([rms(y) for y in self.y_held], dtype=torch.float64)
            self.y_scale = torch.where(scale > 0, scale.to(self.device), self.y_scale)
        x, y = self.x_held, self.y_held / self.y_scale[:, None]
        if self.n_held > cfg.fit_points:
            idx = torch.stack(
                [
                    torch.randperm(self.n_held, generator=gen)[: cfg.fit_points]
                    for gen in self.generators
                ]
            ).to(self.device)
            x = x.gather(1, idx[..., None, None].expand(-1, -1, *x.shape[2:]))
            y = y.gather(1, idx)
        flat = (
            flat_targets(y)
            if not cfg.fit_flat_targets
            else torch.zeros_like(y[:, 0], dtype=torch.bool)
        )
        if cfg.fit_steps and not bool(flat.all()):
            self.hypers.inducing.requires_grad_(cfg.learn_inducing)
            try:
                fit_team_bound(
                    self.hypers,
                    x,
                    y,
                    ~flat,
                    steps=cfg.fit_steps,
                    optimizer=cfg.fit_optimizer,
                    lr=cfg.fit_lr,
                )
            except (ModelFittingError, NotPSDError, torch.linalg.LinAlgError) as err:
                log.warning("team GP: the fit failed (%s); the previous fit is kept", err)
                restore_parameters(self.hypers, before[0])
            self.hypers.eval()
            restore_parameters(self.hypers, before[0], flat)
        self._rebuild_statistics()
        try:  # a fit the optimiser accepts may still leave factors we cannot compute
            self._factors()
        except torch.linalg.LinAlgError:
            log.warning("team GP: the fitted kernel is not positive definite; the previous kept")
            restore_parameters(self.hypers, before[0])
            self.y_scale = before[1]
            self._rebuild_statistics()

    @torch.no_grad()
    def _rebuild_statistics(self) -> None:
        """The statistics from the reservoir under the current kernel and inducing inputs, each
        step weighted by ``n_seen / n_held``."""
        weight = self.n_seen / self.n_held
        a = self.summed_features(self.x_held)
        self.S = weight * (a @ a.transpose(-1, -2))
        self.r = weight * (a @ self.y_held.unsqueeze(-1)).squeeze(-1)
        self._cache = None

    def state_dict(self) -> dict:
        """Everything needed to continue exactly (tensors and numbers: ``weights_only`` loads)."""
        return {
            "hypers": {k: v.detach().clone() for k, v in self.hypers.state_dict().items()},
            "S": self.S,
            "r": self.r,
            "y_scale": self.y_scale,
            "x_held": self.x_held,
            "y_held": self.y_held,
            "generators": [gen.get_state() for gen in self.generators],
            "n_seen": self.n_seen,
            "n_fits": self.n_fits,
            "observe_calls": self._observe_calls,
        }

    def check_state_dict(self, state: dict) -> None:
        """Raise a ValueError naming the key when ``state`` is not a team GP's of this group
        count, state dim, kernel and inducing count, or holds NaN, inf or negative counts."""
        if not isinstance(state, dict):
            raise ValueError(f"state_dict must be a dict, got {type(state).__name__}")
        missing = [k for k in TEAM_STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"state_dict is no team GP's: it lacks {missing}")
        g, m, d = self.n_groups, self.inducing.shape[1], self.dim
        check_module_state("hypers", state["hypers"], self.hypers)
        check_state_shape("S", state["S"], (g, m, m))
        check_state_shape("r", state["r"], (g, m))
        check_state_shape("y_scale", state["y_scale"], (g,))
        check_state_scale("y_scale", state["y_scale"])
        x_held, y_held = state["x_held"], state["y_held"]
        held = 0
        if x_held is not None or y_held is not None:
            check_state_shape("x_held", x_held, (g, None, None, d))
            held = x_held.shape[1]
            check_state_shape("y_held", y_held, (g, held))
            if held > self.config.fit_capacity or x_held.shape[2] < 1:
                raise ValueError(
                    f"state_dict x_held must hold 1 to model.fit_capacity = "
                    f"{self.config.fit_capacity} steps of at least one rover, got "
                    f"{tuple(x_held.shape)}"
                )
        gens = state["generators"]
        if not isinstance(gens, (list, tuple)) or len(gens) != g:
            raise ValueError(
                f"state_dict generators must list {g} generator states (one per group)"
            )
        for k, (given, gen) in enumerate(zip(gens, self.generators, strict=True)):
            check_generator_state(f"generators[{k}]", given, gen)
        if check_state_count("n_seen", state["n_seen"]) < held:
            raise ValueError(
                f"state_dict n_seen must be at least the {held} steps held, got {state['n_seen']}"
            )
        check_state_count("n_fits", state["n_fits"])
        check_state_count("observe_calls", state["observe_calls"])

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output; a ValueError (nothing changed) if it does not fit
        this model (:meth:`check_state_dict`)."""
        self.check_state_dict(state)
        self.hypers.load_state_dict(state["hypers"])
        self.hypers.eval()
        dev = self.device
        self.S, self.r, self.y_scale = (state[k].to(dev) for k in ("S", "r", "y_scale"))
        self.x_held = None if state["x_held"] is None else state["x_held"].to(dev)
        self.y_held = None if state["y_held"] is None else state["y_held"].to(dev)
        for gen, s in zip(self.generators, state["generators"], strict=True):
            gen.set_state(s)
        self.n_seen, self.n_fits = int(state["n_seen"]), int(state["n_fits"])
        self._observe_calls = int(state["observe_calls"])
        self._cache = None

    @torch.no_grad()
    def stats(self) -> dict[str, float]:
        """Means over the groups: steps seen and held, lengthscale, outputscale, noise (unit
        reward scale), inducing inputs."""
        h = self.hypers
        return {
            "n_seen": float(self.n_seen),
            "n_held": float(self.n_held),
            "n_inducing": float(self.inducing.shape[1]),
            "lengthscale": float(h.covar_module.base_kernel.lengthscale.mean()),
            "outputscale": float(h.outputscale().mean()),
            "noise": float(h.noise().mean()),
            "reward_scale": float(self.y_scale.mean()),
        }


register_team_model(
    "team", config=TeamGPConfig, model=TeamGPRewardModel, validate=validate_team_config
)
