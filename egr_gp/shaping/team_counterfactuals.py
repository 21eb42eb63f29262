"""The team counterfactual source: each rover's counterfactuals from one additive team GP
(:class:`~egr_gp.models.team.TeamGPRewardModel`), fitted centrally and used by every rover.

For every rover-step the team's estimate is a sum of one learned term per rover over the rovers'
local states (a feature map's team states, :meth:`~egr_gp.shaping.features.FeatureMap.team_states`):

* ``G_hat(z)``: the sum over the N rovers as they are;
* ``G_hat(z_{-i})``: rover ``i``'s term dropped and every other rover's state recomputed
  without it (their counts drop where ``i`` counted);
* ``G_hat(z_{+n})``: ``n`` more terms at rover ``i``'s state (its copies) and every state that
  sees its place recomputed with them; ``G_hat'(z_{+n}) = mean + alpha * sigma'`` is eq. 12's
  optimistic value from the team posterior's std there
  (:func:`~egr_gp.shaping.acquisition.optimistic_value`).

``anchored`` (default) keeps the observed ``G(z)`` and models only the differences:
``g_minus = G(z) - (G_hat(z) - G_hat(z_{-i}))``, ``g_plus = G(z) + (G_hat'(z_{+n}) - G_hat(z))``
(and ``g_plus_mean`` likewise without optimism); with no data the means are 0 and these are
exactly ``G(z)`` (plus the optimism). Unanchored, they are the model's own values. Stepping
stones only near POIs (``reward.stones_near_pois`` or ``reward.stones_within_radii``) as in
:class:`~egr_gp.shaping.model_counterfactuals.ModelCounterfactuals`.

``plus_queries="stones"`` (default) estimates ``z_{+n}`` only at the rover-steps where stepping
stones are on (``reward.stones_near_pois`` / ``stones_within_radii``): elsewhere Algorithm 1
returns D whatever the estimates, and these are most of the team model's queries (K of every K + 1
counterfactual sums; about 5 rover-steps in 6 have no stones on uniform_tight). The shaped rewards
are those of ``"all"`` up to floating-point order; ``Counterfactuals.plus_at`` marks the estimated
rover-steps (elsewhere ``std`` is 0 and ``g_plus_mean`` NaN), and ``posterior_std_mean`` and
``diag_gplus_rmse`` average over them only. ``"all"`` estimates every rover-step (the search's
team rows before this option were so measured).

Groups: the rollouts' B worlds are G groups of B / G worlds, group-major (world ``b`` belongs to
group ``b // (B / G)``), one team model each (the model's groups); ``groups = 1`` is the plain
case.

Shapes: B worlds, T steps, N rovers, K partners, D local-state dimensions, G groups.
"""

from __future__ import annotations

import torch
from torch import Tensor

from egr_gp.models.team import TeamGPRewardModel
from egr_gp.models.team_features import BaseSums
from egr_gp.shaping.acquisition import optimistic_value
from egr_gp.shaping.counterfactuals import Counterfactuals, Rollout
from egr_gp.shaping.features import FeatureConfig, PoiSites, TeamStates, make_feature_map
from egr_gp.shaping.needed_queries import NeededEstimates, algorithm1_queries
from egr_gp.shaping.stepping_stones import ShapingConfig, stones_on

TEAM_PLUS_QUERIES = ("stones", "all", "needed")


class TeamCounterfactuals:
    """An additive team GP's estimates of every rover's counterfactuals (module docstring).

    Args:
        model: the G groups' :class:`~egr_gp.models.team.TeamGPRewardModel` over ``features``.
        shaping: optimism, std and variant settings
            (:class:`~egr_gp.shaping.stepping_stones.ShapingConfig`; ``estimated_g`` is not read:
            ``anchored`` is the team's form of eq. 4).
        features: a map with team states (``position_count``, ``poi_relative``).
        max_partners: K.
        world: ``(W, H)``; min_dist: the sensors' distance clamp.
        groups: G (must divide B and equal the model's groups).
        anchored: the anchored estimates (default) or the model's own values.
        chunk: world-steps per group per block (bounds the memory of the ``z_{+n}`` states,
            ``G * chunk * N * K * N * D`` floats).
        plus_queries: ``stones`` (estimate ``z_{+n}`` only where stepping stones are on),
            ``all`` or ``needed`` (only what Algorithm 1 reads; module docstring).
    """

    def __init__(
        self,
        model: TeamGPRewardModel,
        shaping: ShapingConfig,
        features: FeatureConfig,
        *,
        max_partners: int,
        world: tuple[float, float],
        min_dist: float = 1.0,
        groups: int = 1,
        anchored: bool = True,
        chunk: int = 256,
        plus_queries: str = "stones",
    ) -> None:
        self.fmap = make_feature_map(features, world=world, min_dist=min_dist)
        if not self.fmap.has_team_states:
            self.fmap.team_states(torch.zeros(1, 1, 2), None, 1)  # raises, naming the kinds
        if model.dim != self.fmap.dim:
            raise ValueError(
                f"the team model's dim ({model.dim}) must be features.kind={features.kind!r}'s "
                f"dimension ({self.fmap.dim})"
            )
        if isinstance(groups, bool) or not isinstance(groups, int) or groups < 1:
            raise ValueError(f"groups must be an integer >= 1, got {groups!r}")
        if model.n_groups != groups:
            raise ValueError(
                f"groups ({groups}) must equal the team model's groups ({model.n_groups})"
            )
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk!r}")
        if max_partners < 1:
            raise ValueError(f"max_partners must be >= 1, got {max_partners!r}")
        self.model, self.shaping, self.features = model, shaping, features
        self.max_partners, self.groups = max_partners, groups
        if plus_queries not in TEAM_PLUS_QUERIES:
            raise ValueError(
                f"plus_queries must be one of {TEAM_PLUS_QUERIES}, got {plus_queries!r}"
            )
        self.anchored, self.chunk = anchored, chunk
        self.needed = plus_queries == "needed"
        # where the stones are off everywhere but near POIs, estimate z_{+n} only there
        # (also for the diagnostics' full queries under needed: ``every``)
        self.stones_only = plus_queries in ("stones", "needed") and shaping.stones_somewhere

    def _steps(self, rollout: Rollout) -> tuple[Tensor, Tensor, PoiSites | None]:
        """``(positions [G, S, N, 2], obs [G, S, N, 8], sites [G, S, P, ...] or None)`` with S =
        (B / G) T world-steps per group."""
        b, steps = rollout.g.shape
        if b % self.groups:
            raise ValueError(f"groups ({self.groups}) must divide the number of worlds B = {b}")
        n = rollout.positions.shape[-2]
        shape = (self.groups, b * steps // self.groups)
        positions = rollout.positions[:, 1:].reshape(*shape, n, 2)
        obs = rollout.obs.reshape(*shape, n, -1)
        sites = None
        if self.fmap.needs_layout or self.shaping.stones_within_radii > 0:
            if rollout.layout is None:
                raise ValueError(
                    f"features.kind={self.features.kind!r} needs the rollout's layout "
                    "(Rollout.layout)"
                )
            sites = PoiSites(
                *(
                    x.reshape(*shape, *x.shape[1:])
                    for x in PoiSites.from_layout(rollout.layout, steps)
                )
            )
        return positions, obs, sites

    def _on_block(self, method, positions, obs, sites):
        """``method`` of the feature map (itself, ``team_states``, ``team_counts``) on a block's
        ``[G, c, ...]`` world-steps, their batch dimensions flattened."""
        layout = None if sites is None else PoiSites(*(s.flatten(0, 1) for s in sites))
        return method(positions.flatten(0, 1), obs.flatten(0, 1), self.max_partners, layout=layout)

    def observe(self, rollout: Rollout) -> dict[str, float]:
        """Every step's local states with the broadcast G into the group's team model (which
        refits on its own schedule). Returns the model's stats as ``model_*`` metrics."""
        positions, obs, sites = self._steps(rollout)
        x = self._on_block(self.fmap.states, positions, obs, sites)
        states = x.reshape(*positions.shape[:3], -1)
        self.model.observe(states.double(), rollout.g.reshape(positions.shape[:2]).double())
        return {f"model_{k}": v for k, v in self.model.stats().items()}

    def _team_states(self, positions, obs, sites) -> tuple[TeamStates, Tensor, Tensor]:
        """``(team states, z [G, c, N, D] float64, G_hat(z) [G, c])`` of one block."""
        g, c, n = positions.shape[:3]
        ts = self._on_block(self.fmap.team_states, positions, obs, sites)
        z = ts.z.reshape(g, c, n, ts.z.shape[-1]).double()
        g_hat, _ = self.model.predict(z, z.new_ones(g, c, n))
        return ts, z, g_hat

    def _minus(self, ts: TeamStates, z: Tensor, sums: list[BaseSums] | None = None) -> Tensor:
        """``[G, c, N]`` ``G_hat(z_{-i})``: z with rover i's term dropped and its neighbours'
        changed, around z (whose ``around_sums`` for N queries per base are ``sums``, if
        given)."""
        g, c, n, d = z.shape
        mean, _ = self.model.predict_around(
            z,
            z.new_ones(g, c, n),
            ts.minus.reshape(g, c, n, n, d).double(),
            ts.minus_weight.expand(g, c, n, n).double(),
            sums,
        )
        return mean

    def _block(self, positions, obs, sites, minus: bool, plus: bool):
        """The model's means and stds for one block ``[G, c, ...]`` of world-steps:
        ``(g_hat [G, c], minus [G, c, N], plus (mean, std, prior std or None) [G, c, N, K])``."""
        if hasattr(self.fmap, "team_counts"):  # a count map: every query swaps counts
            return self._block_counts(positions, obs, sites, minus, plus)
        g, c, n = positions.shape[:3]
        k = self.max_partners
        ts, z, g_hat = self._team_states(positions, obs, sites)
        d = z.shape[-1]
        g_minus = plus_out = None
        if minus:
            g_minus = self._minus(ts, z)
        if plus:
            states = ts.plus.reshape(g, c, n, k, n, d)
            weights = ts.plus_weight.expand(g, c, n, k, n)
            if self.stones_only:
                near = self._near(positions, obs, sites)
                plus_out = self._plus_where_stones(z, states, weights, near)
            else:
                plus_out = self._plus(z, states.flatten(2, 3), weights.flatten(2, 3))
                plus_out = tuple(None if x is None else x.reshape(g, c, n, k) for x in plus_out)
        return g_hat, g_minus, plus_out

    def _plus(self, base: Tensor, states: Tensor, weights: Tensor):
        """``(mean, std, prior std or None)``, each ``[G, c, R]``, of the sums ``states
        [G, c, R, N, D]`` (``weights [G, c, R, N]``) around their bases ``base [G, c, N, D]``."""
        g, c, r, n, d = states.shape
        states, weights = states.double(), weights.double()
        mean, std = self.model.predict_around(base, base.new_ones(g, c, n), states, weights)
        prior = None
        if self.shaping.std_transform == "normalize":
            prior = self.model.prior_std_at(
                states.reshape(g, c * r, n, d), weights.reshape(g, c * r, n)
            ).reshape(g, c, r)
        return mean, std, prior

    def _near(self, positions: Tensor, obs: Tensor, sites: PoiSites | None) -> Tensor | None:
        """``[G, c, N]`` where stepping stones are on, or None (everywhere;
        :func:`~egr_gp.shaping.stepping_stones.stones_on`)."""
        return stones_on(self.shaping, positions, obs, sites)

    def _plus_where_stones(self, z: Tensor, states: Tensor, weights: Tensor, near: Tensor):
        """:meth:`_plus` of the rover-steps where stepping stones are on only (``near [G, c,
        N]``), gathered into P = the most of any group, each with its world-step's sum as its
        base, and scattered back ``[G, c, N, K]``: NaN means (0 std) elsewhere, and ``near``."""
        g, c, n, k, _, d = states.shape
        flat = near.reshape(g, c * n)
        p = int(flat.sum(-1).max())
        mean = z.new_full((g, c * n, k), float("nan"), dtype=torch.float64)
        std = torch.zeros_like(mean)
        prior = torch.ones_like(mean) if self.shaping.std_transform == "normalize" else None
        if p:
            # the near rover-steps first (a stable sort keeps their order), then padding
            idx = torch.argsort((~flat).to(torch.uint8), dim=-1, stable=True)[:, :p]  # [G, P]
            valid = flat.gather(1, idx).unsqueeze(-1)  # [G, P, 1]
            base = z.double().gather(1, (idx // n)[..., None, None].expand(-1, -1, n, d))
            at = idx[..., None, None, None]
            sel = states.reshape(g, c * n, k, n, d).gather(1, at.expand(-1, -1, k, n, d))
            w = weights.reshape(g, c * n, k, n).gather(1, at[..., 0].expand(-1, -1, k, n))
            out = self._plus(base, sel, w)
            fill = (float("nan"), 0.0, 1.0)
            for full, part, value in zip((mean, std, prior), out, fill, strict=True):
                if full is not None:  # padding lands on distinct far rover-steps: refill it
                    full.scatter_(1, idx.unsqueeze(-1).expand(-1, -1, k), part.where(valid, value))
        shape = (g, c, n, k)
        return (
            mean.reshape(shape),
            std.reshape(shape),
            None if prior is None else prior.reshape(shape),
            near,
        )

    def _optimistic(
        self,
        mean: Tensor,
        std: Tensor,
        states: Tensor | None = None,
        weights: Tensor | None = None,
        prior: Tensor | None = None,
    ) -> Tensor:
        """eq. 12's optimistic value of sums ``[G, ...]`` (``states [G, ..., N, D]``, or their
        prior std ``prior``, read by ``std_transform=normalize``)."""
        s = self.shaping
        g = mean.shape[0]
        if s.std_transform != "normalize":
            prior = None
        elif prior is None:
            prior = self.model.prior_std_at(
                states.reshape(g, -1, *states.shape[-2:]), weights.reshape(g, -1, weights.shape[-1])
            ).reshape(mean.shape)
        unit = 1.0
        if s.std_units == "reward_scale":
            unit = self.model.reward_scale.reshape(g, *([1] * (mean.ndim - 1)))
        return optimistic_value(
            mean, std, s.alpha, s.std_transform, tuple(s.std_range), prior, unit
        )

    def _needed_block(self, positions, obs, sites, g_obs: Tensor) -> NeededEstimates:
        """``plus_queries=needed`` for one block ``[G, c, ...]`` of world-steps (``g_obs [G, c]``
        the observed G): :func:`~egr_gp.shaping.needed_queries.algorithm1_queries` over its
        R = G c rover-steps' rows (group-major), each ``z_{+n}`` a sum around its world-step's."""
        if hasattr(self.fmap, "team_counts"):  # a count map: every query swaps counts
            return self._needed_counts(positions, obs, sites, g_obs)
        g, c, n = positions.shape[:3]
        k = self.max_partners
        ts, z, g_hat = self._team_states(positions, obs, sites)
        d = z.shape[-1]
        ones = z.new_ones(g, c, n)
        # every query of the block is a sum around its world-step's z: z's kernel features once
        # for z_{-i} and z_{+K} (N queries per base each) and once for the pending z_{+n}
        around = self.model.around_sums(z, ones, n)
        est = self._minus(ts, z, around)
        plus_w = ts.plus_weight.expand(g, c, n, k, n)
        stones = None
        if self.shaping.stones_somewhere:
            stones = self._near(positions, obs, sites).reshape(g * c, n)
        plus = ts.plus.reshape(g, c, n, k, n, d)
        # z_{+K} of every rover-step, beside z_{-i} around the same sums; where the stones stand
        # near POIs only, Algorithm 1's loop asks it where they are on (the rest return D)
        last = None
        if stones is None:
            last_s, last_w = plus[:, :, :, -1].double(), plus_w[:, :, :, -1].double()
            mean, std = self.model.predict_around(z, ones, last_s, last_w, around)
            opt = self._optimistic(mean, std, last_s, last_w)
            last = (mean.reshape(g * c, n), opt.reshape(g * c, n), std.reshape(g * c, n))
        bases = self.model.base_sums(z, ones)

        def query(j: int, rows: Tensor, agents: Tensor, real: Tensor):
            # each real (row, agent) pair's z_{+j+1} as a sum around its world-step, padded per
            # group (the loop's padding per agent is skipped: stones gather at a few rovers)
            group, step, pos, p = _per_group(rows[real], c, g)
            at_step = torch.zeros(g, p, dtype=torch.long, device=rows.device)
            at_agent = torch.zeros_like(at_step)
            at_step[group, pos], at_agent[group, pos] = step, agents[real]
            gi = torch.arange(g, device=rows.device)[:, None]
            s_q = plus[gi, at_step, at_agent, j].double()  # [G, P, N, D]
            w_q = plus_w[gi, at_step, at_agent, j].double()  # [G, P, N]
            # the block's world-step sums are the bases (their features once per call)
            m, sd = self.model.predict_at(z, ones, s_q, w_q, at_step, bases)
            o = self._optimistic(m, sd, s_q, w_q)
            return _back(rows, real, (m[group, pos], o[group, pos], sd[group, pos]))

        return self._algorithm1(g_obs, g_hat, est, last, query, stones)

    def _counts(self, positions, obs, sites):
        """``(team counts, z [G, c, N, D] float64, G_hat(z) [G, c], z's BaseSums)`` of a count
        map's block (:class:`~egr_gp.shaping.features.TeamCounts`)."""
        g, c, n = positions.shape[:3]
        tc = self._on_block(self.fmap.team_counts, positions, obs, sites)
        z = tc.z().reshape(g, c, n, -1).double()
        ones = z.new_ones(g, c, n)
        g_hat, _ = self.model.predict(z, ones)
        return tc, z, g_hat, self.model.base_sums(z, ones)

    def _swapped(
        self,
        tc,
        z: Tensor,
        bases: BaseSums,
        shift: int,
        at: Tensor | None = None,
        agents: Tensor | None = None,
        std: bool = True,
    ):
        """``(mean, std, prior std)`` (``std=False``: ``(mean, None, None)``), each ``[G, c,
        N]`` (``[G, P, N]`` at the world-steps ``at [G, P]``; ``[G, P, R]`` for the rovers
        ``agents [G, P, R]`` there), of every
        rover's ``z_{-i}`` (``shift = -1``) or ``z_{+shift}``: rover ``j``'s count shifted
        wherever ``i`` counts in it, ``i``'s weight 0 or ``1 + shift``
        (``TeamPosterior.predict_swapped``: two kernel rows per rover and world-step, however
        many queries change a term; the rovers gather as they learn)."""
        g, c, n, d = z.shape
        swap = tc.by_i.reshape(g, c, n, n).to(torch.bool)  # [G, c, i, j]: i counts in j's
        base, terms = z, bases.terms
        rows = None
        if at is not None:
            rows = (torch.arange(g, device=z.device)[:, None] * c + at).reshape(-1)
            base = z.gather(1, at[..., None, None].expand(-1, -1, n, d))
            swap = swap.gather(1, at[..., None, None].expand(-1, -1, n, n))
            cols = (at[..., None] * n + torch.arange(n, device=z.device)).reshape(g, -1)
            terms = terms.gather(2, cols.unsqueeze(1).expand(-1, terms.shape[1], -1))
        alt = tc.shifted(shift, rows).reshape(g, -1, n, d).double()
        own = torch.eye(n, dtype=torch.float64, device=z.device).expand(*swap.shape[:2], n, n)
        if agents is not None:  # the queries of these rovers only
            swap = swap.gather(2, agents.unsqueeze(-1).expand(-1, -1, -1, n))
            own = own.gather(2, agents.unsqueeze(-1).expand(-1, -1, -1, n))
        w = 1.0 - own if shift < 0 else 1.0 + shift * own
        return self.model.predict_swapped(base, alt, swap, w, terms, std)

    def _block_counts(self, positions, obs, sites, minus: bool, plus: bool):
        """:meth:`_block` for a count map: ``z_{-i}`` and every ``z_{+n}`` by
        :meth:`_swapped` (where stepping stones are on only, with ``stones_only``)."""
        g, c, n = positions.shape[:3]
        k = self.max_partners
        tc, z, g_hat, bases = self._counts(positions, obs, sites)
        g_minus = self._swapped(tc, z, bases, -1, std=False)[0] if minus else None
        if not plus:
            return g_hat, g_minus, None
        normalize = self.shaping.std_transform == "normalize"
        if not self.stones_only:
            out = [self._swapped(tc, z, bases, m) for m in range(1, k + 1)]
            mean, std, prior = (torch.stack([o[i] for o in out], dim=-1) for i in range(3))
            return g_hat, g_minus, (mean, std, prior if normalize else None)
        near = self._near(positions, obs, sites)  # [G, c, N]
        mean = z.new_full((g, c, n, k), float("nan"))
        std = torch.zeros_like(mean)
        prior = torch.ones_like(mean) if normalize else None
        at, slot = _steps_with(near.any(-1))
        if at.shape[1]:
            gi = torch.arange(g, device=z.device)[:, None]
            for m in range(1, k + 1):
                part = self._swapped(tc, z, bases, m, at)  # [G, P, N]
                for full, p in zip((mean, std, prior), part, strict=True):
                    if full is not None:  # only the near rover-steps: the rest keep the fill
                        here = full[gi, at, :, m - 1]
                        full[gi, at, :, m - 1] = torch.where(near[gi, at], p, here)
        return g_hat, g_minus, (mean, std, prior, near)

    def _needed_counts(self, positions, obs, sites, g_obs: Tensor) -> NeededEstimates:
        """:meth:`_needed_block` for a count map: every query by :meth:`_swapped`."""
        g, c, n = positions.shape[:3]
        k = self.max_partners
        tc, z, g_hat, bases = self._counts(positions, obs, sites)

        def estimates(shift: int, at: Tensor | None = None, agents: Tensor | None = None):
            mean, std, prior = self._swapped(tc, z, bases, shift, at, agents)
            return mean, self._optimistic(mean, std, prior=prior), std

        est = self._swapped(tc, z, bases, -1, std=False)[0]  # G_hat(z_{-i}): no std is read
        stones = None
        if self.shaping.stones_somewhere:
            stones = self._near(positions, obs, sites).reshape(g * c, n)
        last = None
        if stones is None:  # z_{+K} of every rover-step (Algorithm 1's early return)
            last = tuple(x.reshape(g * c, n) for x in estimates(k))

        def query(j: int, rows: Tensor, agents: Tensor, real: Tensor):
            # the world-steps with a real (row, agent) pair, padded per group, and at each its
            # asked rovers, padded to the most of any world-step (the padding is dropped)
            flat_rows, flat_agents = rows[real], agents[real]
            group, step = flat_rows // c, flat_rows % c
            asked = torch.zeros(g, c, dtype=torch.bool, device=rows.device)
            asked[group, step] = True
            at, slot = _steps_with(asked)
            p = at.shape[1]
            where = group * p + slot[group, step]  # each pair's world-step in [G P]
            _, _, rank, r = _per_group(where * n + flat_agents, n, g * p)
            who = torch.zeros(g * p, r, dtype=torch.long, device=rows.device)
            who[where, rank] = flat_agents
            out = estimates(j + 1, at, who.reshape(g, p, r))
            return _back(rows, real, tuple(v.reshape(g * p, r)[where, rank] for v in out))

        return self._algorithm1(g_obs, g_hat, est, last, query, stones)

    def _algorithm1(self, g_obs, g_hat, est, last, query, stones) -> NeededEstimates:
        """:func:`~egr_gp.shaping.needed_queries.algorithm1_queries` of a block's estimates
        (``g_obs``, ``g_hat [G, c]``, ``est = G_hat(z_{-i}) [G, c, N]``)."""
        g, c, n = est.shape
        flat = lambda x: x.reshape(g * c, *x.shape[2:])  # noqa: E731
        g_rows = flat(g_obs)
        g_hat_rows = flat(g_hat)[:, None].expand(g * c, n)
        g_minus = g_rows[:, None] - (g_hat_rows - flat(est)) if self.anchored else flat(est)
        return algorithm1_queries(
            g_rows,
            g_minus,
            g_hat_rows if self.anchored else None,
            last,
            query,
            partners=self.max_partners,
            stones=stones,
            threshold=self.shaping.threshold,
        )

    def _needed(self, rollout: Rollout, positions, obs, sites) -> Counterfactuals:
        """The counterfactuals of ``plus_queries=needed``, block by block."""
        b, steps = rollout.g.shape
        n, per, k = positions.shape[2], positions.shape[1], self.max_partners
        g_obs = rollout.g.reshape(self.groups, per).double()
        parts = []
        for lo in range(0, per, self.chunk):
            part = slice(lo, lo + self.chunk)
            est = self._needed_block(
                positions[:, part],
                obs[:, part],
                None if sites is None else PoiSites(*(s[:, part] for s in sites)),
                g_obs[:, part],
            )
            # back to [G, c, ...] so that the blocks join along the world-steps
            parts.append([x.reshape(self.groups, -1, *x.shape[1:]) for x in est])
        g_minus, g_plus, g_plus_mean, std, plus_at = (
            torch.cat([p[j] for p in parts], dim=1) for j in range(5)
        )
        return Counterfactuals(
            rollout.g.double(),
            g_minus.reshape(b, steps, n),
            g_plus.reshape(b, steps, n, k),
            std.reshape(b, steps, n, k),
            estimated=True,
            g_plus_mean=g_plus_mean.reshape(b, steps, n, k),
            plus_at=plus_at.reshape(b, steps, n, k),
        )

    def __call__(
        self, rollout: Rollout, *, minus: bool = True, plus: bool = True, every: bool = False
    ) -> Counterfactuals:
        """``Counterfactuals(g [B, T], g_minus [B, T, N] or None, g_plus [B, T, N, K] or None,
        std [B, T, N, K] or None, estimated=True, g_plus_mean)`` (module docstring; ``every``:
        the ``z_{+n}`` of ``plus_queries=stones`` even under ``needed``, for the diagnostics)."""
        b, steps = rollout.g.shape
        positions, obs, sites = self._steps(rollout)
        if self.needed and minus and plus and not every:
            return self._needed(rollout, positions, obs, sites)
        n, per = positions.shape[2], positions.shape[1]
        blocks = []
        for lo in range(0, per, self.chunk):  # blocks of world-steps bound the memory
            part = slice(lo, lo + self.chunk)
            blocks.append(
                self._block(
                    positions[:, part],
                    obs[:, part],
                    None if sites is None else PoiSites(*(s[:, part] for s in sites)),
                    minus,
                    plus,
                )
            )
        g = rollout.g.reshape(self.groups, per).double()
        g_hat = torch.cat([blk[0] for blk in blocks], dim=1)
        g_minus = g_plus = g_plus_mean = std = plus_at = None
        if minus:
            est = torch.cat([blk[1] for blk in blocks], dim=1)
            g_minus = g.unsqueeze(-1) - (g_hat.unsqueeze(-1) - est) if self.anchored else est
            g_minus = g_minus.reshape(b, steps, n)
        if plus:
            mean, std, prior = (
                None if blocks[0][2][j] is None else torch.cat([blk[2][j] for blk in blocks], dim=1)
                for j in range(3)
            )
            s = self.shaping
            unit = (
                self.model.reward_scale[:, None, None, None]
                if s.std_units == "reward_scale"
                else 1.0
            )
            opt = optimistic_value(
                mean, std, s.alpha, s.std_transform, tuple(s.std_range), prior, unit
            )
            if self.anchored:  # G(z) + (G_hat'(z_{+n}) - G_hat(z))
                g4, g_hat4 = g[..., None, None], g_hat[..., None, None]
                opt, mean = g4 + (opt - g_hat4), g4 + (mean - g_hat4)
            if s.stones_somewhere:
                near = self._near(positions, obs, sites)  # [G, S, N]
                opt = torch.where(near.unsqueeze(-1), opt, float("-inf"))
            k = self.max_partners
            g_plus, g_plus_mean, std = (x.reshape(b, steps, n, k) for x in (opt, mean, std))
            if self.stones_only:
                plus_at = torch.cat([blk[2][3] for blk in blocks], dim=1).reshape(b, steps, n)
        return Counterfactuals(
            rollout.g.double(),
            g_minus,
            g_plus,
            std,
            estimated=True,
            g_plus_mean=g_plus_mean,
            plus_at=plus_at,
        )


def _steps_with(mask: Tensor) -> tuple[Tensor, Tensor]:
    """``(at [G, P], slot [G, c])`` for ``mask [G, c]``: each group's marked world-steps first
    (in order, padded with unmarked ones to P, the most of any group) and each world-step's
    place in ``at`` (meaningful where marked)."""
    g, c = mask.shape
    p = int(mask.sum(-1).max()) if mask.numel() else 0
    at = torch.argsort((~mask).to(torch.uint8), dim=-1, stable=True)[:, :p]
    slot = torch.zeros(g, c, dtype=torch.long, device=mask.device)
    slot.scatter_(1, at, torch.arange(p, device=mask.device).expand(g, p))
    return at, slot


def _per_group(flat_rows: Tensor, c: int, g: int) -> tuple[Tensor, Tensor, Tensor, int]:
    """``(group, step, pos, P)`` of rows ``g * c + step``: each row's group, world-step and place
    among its group's rows (in order), and P the most rows of any group."""
    group, step = flat_rows // c, flat_rows % c
    order = torch.argsort(group, stable=True)
    counts = torch.bincount(group, minlength=g)
    start = torch.cumsum(counts, 0) - counts
    pos = torch.empty_like(order)
    pos[order] = torch.arange(order.numel(), device=order.device) - start[group[order]]
    return group, step, pos, int(counts.max()) if counts.numel() else 0


def _back(rows: Tensor, real: Tensor, values: tuple[Tensor, ...]) -> tuple[Tensor, ...]:
    """Values of the real (row, agent) pairs back to the loop's ``[A, Q]`` (0 on its padding,
    which it drops)."""
    out = []
    for v in values:
        full = v.new_zeros(rows.shape)
        full[real] = v
        out.append(full)
    return tuple(out)
