"""The model counterfactual source: a learned reward model's estimates of each rover's
counterfactuals, and the variants the paper admits.

For every rover-step the model is queried at the rover's features with itself removed
(``z_{-i}``), as it is (``z``) and with ``n = 1 .. K`` partners (``z_{+n}``,
:mod:`egr_gp.shaping.features`). What the source returns (:class:`Counterfactuals`):

* eqs. 11-12 (default): ``g`` is the broadcast ``G(z)``, ``g_minus`` the posterior mean at
  ``z_{-i}``, ``g_plus`` the optimistic value ``mean + alpha * sigma'`` at ``z_{+n}``;
* eq. 4 (``reward.estimated_g``): both terms of each difference from the model,
  ``D = G_hat(z) - G_hat(z_{-i})`` and ``D++(n) = (G_hat'(z_{+n}) - G_hat(z)) / n``; returned as
  the estimates these imply anchored at the broadcast ``G(z)`` (``g_minus = G - D``,
  ``g_plus = G + n D++``), so that Algorithm 1 and the diagnostics read them like any other;
* stepping stones only near POIs (sec. 4.2: "agents add counterfactual partners near POIs"),
  by a sensor density (``reward.stones_near_pois`` > 0: where the rover's largest POI-quadrant
  density is below it) or by distance (``reward.stones_within_radii`` > 0: where the rover is
  farther than that many radii from every POI): there ``g_plus`` is ``-inf``, so Algorithm 1
  returns the difference reward.

``g_plus_mean`` is the estimate of ``G(z_{+n})`` without optimism, for the diagnostics.

Shapes: B worlds, T steps, N = A rovers, K partners, D features.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from egr_gp.models.base import RewardModel
from egr_gp.shaping.acquisition import optimistic_value
from egr_gp.shaping.counterfactuals import Counterfactuals, Rollout
from egr_gp.shaping.features import (
    FeatureConfig,
    PoiSites,
    counterfactual_features,
    feature_map_class,
    make_feature_map,
)
from egr_gp.shaping.needed_queries import PLUS_QUERIES, Estimator, needed_plus_estimates
from egr_gp.shaping.stepping_stones import ShapingConfig, stones_on


class ModelEstimates(NamedTuple):
    """A model's posterior at each rover's counterfactual features (one joint state per world).

    Attributes:
        g_hat: ``[B, A]`` mean at ``z`` (None unless asked for); g_minus: ``[B, A]`` mean at
            ``z_{-i}``.
        g_plus_mean: ``[B, A, K]`` mean at ``z_{+n}``; g_plus: the optimistic value there
            (the mean itself for models without uncertainty).
        std: ``[B, A, K]`` the posterior std at ``z_{+n}``, or None.
    """

    g_hat: Tensor | None
    g_minus: Tensor
    g_plus_mean: Tensor
    g_plus: Tensor
    std: Tensor | None


def model_posterior(
    model: RewardModel,
    shaping: ShapingConfig,
    features: FeatureConfig,
    positions: Tensor,
    obs: Tensor | None,
    *,
    world: tuple[float, float],
    min_dist: float = 1.0,
    max_partners: int | None = None,
    with_z: bool = False,
    layout=None,
) -> ModelEstimates:
    """A learned model's estimates at ``z_{-i}``, ``z_{+n}`` and, with ``with_z``, ``z``
    (see :class:`ModelEstimates`).

    Args:
        model: a :class:`~egr_gp.models.base.RewardModel` over ``features``.
        positions: ``[B, A, 2]``; obs: ``[B, A, 8]``.
        max_partners: K; None means ``shaping.max_partners`` or else A - 1.
        with_z: also query ``z`` itself (eq. 4 needs ``G_hat(z)``; one more query per rover-step).
        layout: the POIs, batch ``[B]`` (:class:`~egr_gp.shaping.features.PoiSites`; maps that
            read them, ``poi_relative``).
    """
    b, a = positions.shape[:2]
    k = max_partners or shaping.max_partners or max(a - 1, 1)
    x, x_minus, x_plus = counterfactual_features(
        features, positions, obs, k, world=world, min_dist=min_dist, layout=layout
    )
    # agent-first queries [A, B (1 [+ 1] + K), D]: the fast path (no gradients, chunked), whose
    # mean and std are those of the BoTorch posterior at q = 1 (tested)
    parts = [x_minus.unsqueeze(2), *([x.unsqueeze(2)] if with_z else []), x_plus]
    first = len(parts) - 1  # where the z_{+n} queries start
    queries = torch.cat(parts, dim=2)
    queries = queries.transpose(0, 1).reshape(a, b * (k + first), -1)
    with torch.no_grad():
        mean, std = model.predict(queries.to(torch.float64))
    mean = mean.reshape(a, b, k + first).transpose(0, 1)
    std = std.reshape(a, b, k + first).transpose(0, 1)
    g_minus, g_plus_mean = mean[..., 0], mean[..., first:]
    g_hat = mean[..., 1] if with_z else None
    if not model.has_uncertainty:
        return ModelEstimates(g_hat, g_minus, g_plus_mean, g_plus_mean, None)
    optimistic = optimistic_value(
        g_plus_mean,
        std[..., first:],
        shaping.alpha,
        shaping.std_transform,
        tuple(shaping.std_range),
        model.prior_std()[None, :, None],
        model.reward_scale if shaping.std_units == "reward_scale" else 1.0,
    )
    return ModelEstimates(g_hat, g_minus, g_plus_mean, optimistic, std[..., first:])


def posterior_estimator(model: RewardModel, shaping: ShapingConfig) -> Estimator:
    """The model's ``(mean, optimistic value, raw std or None)`` at agent-first queries
    ``[A, Q, D]``, each ``[A, Q]`` (elementwise as in :func:`model_posterior`)."""

    def estimate(queries: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        with torch.no_grad():
            mean, std = model.predict(queries.to(torch.float64))
        if not model.has_uncertainty:
            return mean, mean, None
        unit = model.reward_scale if shaping.std_units == "reward_scale" else 1.0
        opt = optimistic_value(
            mean,
            std,
            shaping.alpha,
            shaping.std_transform,
            tuple(shaping.std_range),
            model.prior_std()[:, None],
            unit,
        )
        return mean, opt, std

    return estimate


def model_estimates(
    model: RewardModel,
    shaping: ShapingConfig,
    features: FeatureConfig,
    positions: Tensor,
    obs: Tensor | None,
    *,
    world: tuple[float, float],
    min_dist: float = 1.0,
    max_partners: int | None = None,
) -> tuple[Tensor, Tensor, Tensor | None]:
    """``(g_minus [B, A], g_plus [B, A, K], sigma [B, A, K] or None)``: the posterior mean at
    ``z_{-i}``, the optimistic value at ``z_{+n}`` and the raw std there (the inputs of
    :func:`~egr_gp.shaping.stepping_stones.algorithm1`; :func:`model_posterior` has more)."""
    est = model_posterior(
        model,
        shaping,
        features,
        positions,
        obs,
        world=world,
        min_dist=min_dist,
        max_partners=max_partners,
    )
    return est.g_minus, est.g_plus, est.std


class ModelCounterfactuals:
    """A learned reward model's estimates of each rover's counterfactuals (see the module
    docstring for eqs. 11-12, eq. 4 and stones near POIs).

    Args:
        model: the A = N agents' :class:`~egr_gp.models.base.RewardModel`.
        shaping: optimism, std and variant settings
            (:class:`~egr_gp.shaping.stepping_stones.ShapingConfig`).
        features: the model's input (:class:`~egr_gp.shaping.features.FeatureConfig`).
        max_partners: K.
        world: ``(W, H)``; min_dist: the sensors' distance clamp.
        plus_queries: ``needed`` queries only the ``z_{+n}`` Algorithm 1 reads
            (:mod:`egr_gp.shaping.needed_queries`: the same rewards, far fewer queries; the
            others are left unestimated, and the diagnostics, every k-th iteration, ask again
            with ``every``); ``stones`` and ``all`` query every one (masked afterwards where
            the stones are off: most of an iteration's cost, docs/performance.md).
    """

    def __init__(
        self,
        model: RewardModel,
        shaping: ShapingConfig,
        features: FeatureConfig,
        *,
        max_partners: int,
        world: tuple[float, float],
        min_dist: float = 1.0,
        plus_queries: str = "stones",
    ) -> None:
        if plus_queries not in PLUS_QUERIES:
            raise ValueError(f"plus_queries must be one of {PLUS_QUERIES}, got {plus_queries!r}")
        self.model, self.shaping, self.features = model, shaping, features
        self.max_partners, self.world, self.min_dist = max_partners, world, min_dist
        self.plus_queries = plus_queries

    def _sites(self, rollout: Rollout, for_stones: bool = False) -> PoiSites | None:
        """The rollout's POIs per world-step (``[B T, P, ...]``), for maps that read them (or,
        ``for_stones``, for ``reward.stones_within_radii``)."""
        needs = for_stones or feature_map_class(self.features.kind).needs_layout
        if not needs:
            return None
        if rollout.layout is None:
            what = (
                "reward.stones_within_radii"
                if for_stones
                else f"features.kind={self.features.kind!r}"
            )
            raise ValueError(f"{what} needs the rollout's layout (Rollout.layout)")
        return PoiSites.from_layout(rollout.layout, rollout.g.shape[1])

    def observe(self, rollout: Rollout) -> dict[str, float]:
        """Every step's features with the broadcast G: Algorithm 1's "update the posterior",
        once per batch of rollouts; the model refits on its own schedule. Returns the model's
        stats as ``model_*`` metrics."""
        b, steps = rollout.g.shape
        n = rollout.positions.shape[-2]
        fmap = make_feature_map(self.features, world=self.world, min_dist=self.min_dist)
        x = fmap.states(  # z's features alone: observe reads no counterfactual
            rollout.positions[:, 1:].reshape(b * steps, n, 2),
            rollout.obs.reshape(b * steps, n, -1),
            self.max_partners,
            layout=self._sites(rollout),
        )
        y = rollout.g.reshape(1, b * steps).expand(n, -1)
        self.model.observe(x.transpose(0, 1).double(), y.double())
        return {f"model_{k}": v for k, v in self.model.stats().items()}

    def __call__(
        self, rollout: Rollout, *, minus: bool = True, plus: bool = True, every: bool = False
    ) -> Counterfactuals:
        """The counterfactuals of every rover-step (``every``: all ``z_{+n}`` estimated even
        under ``plus_queries=needed``, as the diagnostics need them)."""
        b, steps = rollout.g.shape
        n = rollout.positions.shape[-2]
        obs = rollout.obs.reshape(b * steps, n, -1)
        if plus and self.plus_queries == "needed" and not every:
            return self._needed(rollout, obs)
        est = model_posterior(
            self.model,
            self.shaping,
            self.features,
            rollout.positions[:, 1:].reshape(b * steps, n, 2),
            obs,
            world=self.world,
            min_dist=self.min_dist,
            max_partners=self.max_partners,
            with_z=self.shaping.estimated_g,
            layout=self._sites(rollout),
        )
        g = rollout.g.reshape(-1).double()[:, None]  # [B T, 1]
        g_minus, g_plus, g_plus_mean = est.g_minus, est.g_plus, est.g_plus_mean
        if self.shaping.estimated_g:  # eq. 4, anchored at the broadcast G
            g_minus = g - (est.g_hat - g_minus)
            g_plus = g.unsqueeze(-1) + (g_plus - est.g_hat.unsqueeze(-1))
            g_plus_mean = g.unsqueeze(-1) + (g_plus_mean - est.g_hat.unsqueeze(-1))
        near = self._stones(rollout, obs)
        if near is not None:
            g_plus = torch.where(near.unsqueeze(-1), g_plus, float("-inf"))
        k = g_plus.shape[-1]
        return Counterfactuals(
            rollout.g.double(),
            g_minus.reshape(b, steps, n),
            g_plus.reshape(b, steps, n, k),
            None if est.std is None else est.std.reshape(b, steps, n, k),
            estimated=True,
            g_plus_mean=g_plus_mean.reshape(b, steps, n, k),
        )

    def _stones(self, rollout: Rollout, obs: Tensor) -> Tensor | None:
        """``[B T, N]`` where stepping stones are on (``reward.stones_near_pois``: the rover's
        largest POI-quadrant density reaches it; ``reward.stones_within_radii``: it stands
        within that many radii of a POI), None for everywhere
        (:func:`~egr_gp.shaping.stepping_stones.stones_on`)."""
        if not self.shaping.stones_somewhere:
            return None
        b, steps = rollout.g.shape
        n = rollout.positions.shape[-2]
        sites = self._sites(rollout, for_stones=self.shaping.stones_within_radii > 0)
        positions = rollout.positions[:, 1:].reshape(b * steps, n, 2)
        return stones_on(self.shaping, positions, obs, sites)

    def _predict_mean(self, queries: Tensor) -> Tensor:
        with torch.no_grad():
            return self.model.predict_mean(queries.to(torch.float64))

    def _needed(self, rollout: Rollout, obs: Tensor) -> Counterfactuals:
        """``plus_queries=needed``: the counterfactuals with only what Algorithm 1 reads."""
        b, steps = rollout.g.shape
        n = rollout.positions.shape[-2]
        x, x_minus, x_plus = counterfactual_features(
            self.features,
            rollout.positions[:, 1:].reshape(b * steps, n, 2),
            obs,
            self.max_partners,
            world=self.world,
            min_dist=self.min_dist,
            layout=self._sites(rollout),
        )
        est = needed_plus_estimates(
            posterior_estimator(self.model, self.shaping),
            rollout.g.reshape(-1).double(),
            x,
            x_minus,
            x_plus,
            estimated_g=self.shaping.estimated_g,
            stones=self._stones(rollout, obs),
            threshold=self.shaping.threshold,
            estimate_mean=self._predict_mean if self.model.has_uncertainty else None,
        )
        k = x_plus.shape[-2]
        return Counterfactuals(
            rollout.g.double(),
            est.g_minus.reshape(b, steps, n),
            est.g_plus.reshape(b, steps, n, k),
            None if est.std is None else est.std.reshape(b, steps, n, k),
            estimated=True,
            g_plus_mean=est.g_plus_mean.reshape(b, steps, n, k),
            plus_at=est.plus_at.reshape(b, steps, n, k),
        )
