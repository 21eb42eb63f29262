"""Counterfactual sources: the one seam between a batch of rollouts and every reward rule.

A source turns a batch of rollouts into :class:`Counterfactuals`: per step, ``G(z)``, each rover's
``G(z_{-i})`` and ``G(z_{+n})`` for ``n = 1 .. K``, and the std at ``z_{+n}`` (or None). A reward
rule (:mod:`egr_gp.shaping.rules`) then turns these into per-step rewards, whatever the source:

* :class:`TrueCounterfactuals`: the functional form, from the joint state and the POIs (closed
  form, :mod:`egr_gp.domain.scoring`); per step or as increments of the running episode
  objective. This is what "D++ with the functional form" and D use.
* :class:`~egr_gp.shaping.model_counterfactuals.ModelCounterfactuals`: a learned reward
  model's estimates at the counterfactual features of each rover; for GPs ``G(z_{+n})`` is the
  optimistic value ``mean + alpha * sigma'`` (eqs. 12-13). It also feeds the model
  (Algorithm 1's "update the posterior").

Both have ``observe(rollout) -> stats`` (a no-op for the true source) and
``__call__(rollout, minus=..., plus=..., every=False) -> Counterfactuals`` (``every``: every
``z_{+n}`` estimated even under ``reward.plus_queries=needed``, for the diagnostics; the functional
form computes every one anyway).

Shapes: B worlds, T steps, N = A rovers, P POIs, K partners, D features.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import torch
from torch import Tensor

from egr_gp.domain import scoring
from egr_gp.domain.layouts import Layout
from egr_gp.models.base import RewardModel

TIMINGS = ("instantaneous", "increment")


@dataclass
class Rollout:
    """What a counterfactual source reads of a batch of B episodes of T steps.

    Attributes:
        positions: ``[B, T + 1, N, 2]`` (index 0: the start positions).
        obs: ``[B, T, N, 8]`` sensor values after each move.
        g: ``[B, T]`` the broadcast system reward ``G(z_t)`` after each move.
        layout: the worlds they ran in (:class:`~egr_gp.domain.layouts.Layout`: POIs
            ``[B, P, 2]``, values, radius, coupling ``[B, P]``); only the functional form reads it.
    """

    positions: Tensor
    obs: Tensor
    g: Tensor
    layout: Layout | None = None

    def group(self, s: int, groups: int) -> Rollout:
        """The rollouts of group ``s`` of ``groups`` equal groups of worlds (a seed's)."""
        if groups == 1:
            return self
        sl = _group_slice(self.positions.shape[0], s, groups)
        lay = self.layout
        if lay is not None:
            lay = Layout(
                lay.pois[sl],
                lay.values[sl],
                lay.radius[sl],
                lay.coupling[sl],
                lay.rover_start[sl],
                max_coupling=lay.max_coupling,
            )
        obs, g = (None if x is None else x[sl] for x in (self.obs, self.g))
        return Rollout(self.positions[sl], obs, g, lay)


class Counterfactuals(NamedTuple):
    """Per-step system rewards of a batch of rollouts and of each rover's counterfactuals.

    Attributes:
        g: ``[B, T]`` ``G(z_t)`` (or its increment of the episode objective).
        g_minus: ``[B, T, N]`` ``G(z_{-i})``, or None when not asked for.
        g_plus: ``[B, T, N, K]`` ``G(z_{+n})`` (optimistic for a GP), or None.
        std: ``[B, T, N, K]`` the posterior std at ``z_{+n}``, or None (no uncertainty).
        estimated: whether a learned model made them (then a NaN is possible and checked).
        g_plus_mean: ``[B, T, N, K]`` the estimate of ``G(z_{+n})`` without optimism (the
            posterior mean; ``g_plus`` itself for the functional form), or None.
        plus_at: ``[B, T, N]`` bool, the rover-steps whose ``z_{+n}`` estimates were computed,
            or ``[B, T, N, K]``, the estimates themselves, or None (every one). Elsewhere a
            source that skips them (the team GP's ``reward.plus_queries=stones``: stepping
            stones are off there anyway; a per-rover model's ``needed``: Algorithm 1 does not
            read them) leaves ``g_plus`` at ``-inf``, ``std`` at 0 and ``g_plus_mean`` NaN; the
            metrics of ``std`` and ``g_plus_mean`` average over ``plus_at`` only.
    """

    g: Tensor
    g_minus: Tensor | None
    g_plus: Tensor | None
    std: Tensor | None
    estimated: bool = False
    g_plus_mean: Tensor | None = None
    plus_at: Tensor | None = None

    def group(self, s: int, groups: int) -> Counterfactuals:
        """The counterfactuals of group ``s`` of ``groups`` equal groups of worlds."""
        if groups == 1:
            return self
        sl = _group_slice(self.g.shape[0], s, groups)
        return self._replace(
            **{k: v[sl] for k, v in self._asdict().items() if isinstance(v, Tensor)}
        )

    @classmethod
    def cat(cls, parts: list[Counterfactuals]) -> Counterfactuals:
        """The counterfactuals of consecutive groups of worlds as one batch."""
        if len(parts) == 1:
            return parts[0]
        first = parts[0]
        return first._replace(
            **{
                k: torch.cat([getattr(p, k) for p in parts])
                for k, v in first._asdict().items()
                if isinstance(v, Tensor)
            }
        )


def _group_slice(n_worlds: int, s: int, groups: int) -> slice:
    b = n_worlds // groups
    return slice(s * b, (s + 1) * b)


class CounterfactualSource(Protocol):
    """What the trainer needs of a source (see the module docstring)."""

    model: RewardModel | None

    def observe(self, rollout: Rollout) -> dict[str, float]: ...

    def __call__(
        self, rollout: Rollout, *, minus: bool, plus: bool, every: bool = False
    ) -> Counterfactuals: ...


class TrueCounterfactuals:
    """The functional form: true ``G``, ``G(z_{-i})``, ``G(z_{+n})`` of every step, computed
    from the rollout's joint states and its layout.

    Args:
        max_partners: K.
        timing: ``instantaneous`` (the rewards of each joint state ``z_t``) or ``increment``
            (the increase of the running episode objective ``sum_k max_{tau <= t} s_k``, which
            sums to the episode objective).
        include_start: with ``increment``, whether the start positions count.
        min_dist, score: the domain's score settings (:mod:`egr_gp.domain.rewards`).
    """

    model = None

    def __init__(
        self,
        *,
        max_partners: int,
        timing: str = "instantaneous",
        include_start: bool = False,
        min_dist: float = 1.0,
        score: str = "mean_closest",
    ) -> None:
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
        self.max_partners, self.timing = max_partners, timing
        self.include_start, self.min_dist, self.score = include_start, min_dist, score

    @classmethod
    def for_env(cls, env_config, *, max_partners: int, timing: str = "instantaneous"):
        """The source with the score settings of a :class:`~egr_gp.domain.env.RoverEnvConfig`."""
        return cls(
            max_partners=max_partners,
            timing=timing,
            include_start=env_config.include_start,
            min_dist=env_config.min_dist,
            score=env_config.score,
        )

    def observe(self, rollout: Rollout) -> dict[str, float]:
        return {}

    def __call__(
        self, rollout: Rollout, *, minus: bool = True, plus: bool = True, every: bool = False
    ) -> Counterfactuals:
        if rollout.layout is None:
            raise ValueError("the functional form needs the rollout's layout (Rollout.layout)")
        lay = rollout.layout
        increment = self.timing == "increment"
        start = 0 if (increment and self.include_start) else 1
        positions = rollout.positions[:, start:]
        b, steps = positions.shape[:2]
        d = scoring.rover_poi_distances(positions, lay.pois.unsqueeze(1))  # [B, T, P, N]
        cf = scoring.counterfactual_scores(
            d,
            lay.values.unsqueeze(1).expand(b, steps, -1),
            lay.radius.unsqueeze(1).expand(b, steps, -1),
            lay.coupling.unsqueeze(1).expand(b, steps, -1),
            self.min_dist,
            self.score,
            removed=minus,
            max_partners=self.max_partners if plus else 0,
            max_coupling=lay.max_coupling,
        )
        # kernels are POI-major; per rover: removed [B, T, N, P], added [B, T, N, K, P]
        removed = None if cf.removed is None else cf.removed.movedim(-2, -1)
        signal = _increments if increment else _instantaneous
        g = signal(cf.base, start)
        # (summing head and tail over POIs before spreading n out would save memory, but sums
        # in another order: 1 ulp off the results of earlier runs)
        g_plus = None if cf.added is None else signal(cf.added.full().movedim(-3, -1), start)
        g_minus = None if removed is None else signal(removed, start)
        return Counterfactuals(g, g_minus, g_plus, None, g_plus_mean=g_plus)


class GroupedCounterfactuals:
    """S independent sources over S equal groups of worlds (the seed axis): group s's rollouts
    go to source s alone, so a learned model sees exactly what it would in a run of its own seed
    (its own draws, fits and statistics), and the functional form (one source S times) computes
    each group as a run of it alone (to the bit, and in blocks that stay in the cache: all S x B
    worlds at once were slower per world, measured). ``model`` is None; ``models`` lists the S
    models (None for the functional form). ``observe`` returns one stats dict per group."""

    model = None

    def __init__(self, sources: list) -> None:
        self.sources = list(sources)
        self.models = [src.model for src in self.sources]

    def observe(self, rollout: Rollout) -> list[dict[str, float]]:
        groups = len(self.sources)
        return [src.observe(rollout.group(s, groups)) for s, src in enumerate(self.sources)]

    def __call__(
        self, rollout: Rollout, *, minus: bool = True, plus: bool = True, every: bool = False
    ):
        groups = len(self.sources)
        return Counterfactuals.cat(
            [
                src(rollout.group(s, groups), minus=minus, plus=plus, every=every)
                for s, src in enumerate(self.sources)  # a loop over seeds: one model each
            ]
        )


def _instantaneous(per_poi: Tensor, start: int) -> Tensor:
    return per_poi.sum(-1)


def _increments(per_poi: Tensor, start: int) -> Tensor:
    """Per-step increase of the running episode objective ``sum_k max_{tau <= t} s_k``.

    ``per_poi``: ``[B, T', ..., P]`` over the counted steps (``T' = T + 1`` when the start
    positions count, ``start = 0``); returns ``[B, T, ...]``.
    """
    best = per_poi.cummax(dim=1).values.sum(-1)  # running objective
    first = best.narrow(1, 0, 1)
    prev = torch.cat(
        [torch.zeros_like(first) if start == 1 else first, best.narrow(1, 0, best.shape[1] - 1)],
        dim=1,
    )
    inc = best - prev
    return inc if start == 1 else inc.narrow(1, 1, inc.shape[1] - 1)
