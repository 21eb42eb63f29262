"""The additive team GP's posterior: of ``u = f(U)`` and of sums of ``f`` over any set of states,
as :class:`TeamPosterior`, the part of :class:`~egr_gp.models.team.TeamGPRewardModel` that reads
its statistics (``S``, ``r``), hyperparameters and reward scale and writes nothing but its cache of
factors (the formulas: :mod:`egr_gp.models.team`'s docstring).

Shapes: G groups, q (or Q) queries, J terms per query, c base sums, R queries per base sum, M
inducing inputs, D state dimensions.
"""

from __future__ import annotations

import torch
from torch import Tensor

from egr_gp.models.gp import robust_cholesky
from egr_gp.models.team_features import (
    BaseSums,
    as_weights,
    base_sums,
    features_around,
    features_at,
    swapped_features,
)


class TeamPosterior:
    """Posterior of the team GP (a mixin of :class:`~egr_gp.models.team.TeamGPRewardModel`,
    which provides ``hypers``, ``S``, ``r``, ``y_scale``, ``config``, ``device``, ``n_groups``,
    ``_cache`` and ``_check_states``)."""

    @torch.no_grad()
    def _factors(self) -> tuple[Tensor, Tensor]:
        """``(delta = C^{-1} - Q^{-1} [G, M, M], w = (s2 / sigma^2) Q^{-1} r [G, M])``."""
        if self._cache is None:
            snr = self.hypers.outputscale() / self.hypers.noise()
            c_uu = self.hypers.corr(self.hypers.inducing)
            l_uu = robust_cholesky(c_uu)
            l_q = robust_cholesky(c_uu + snr[:, None, None] * self.S)
            w = torch.cholesky_solve(self.r.unsqueeze(-1), l_q).squeeze(-1) * snr[:, None]
            delta = torch.cholesky_inverse(l_uu) - torch.cholesky_inverse(l_q)
            self._cache = (delta, w)
        return self._cache

    @torch.no_grad()
    def posterior_u(self) -> tuple[Tensor, Tensor]:
        """``(mean [G, M], covariance [G, M, M])`` of ``u = f(U)`` (reward units)."""
        delta, w = self._factors()
        c_uu = self.hypers.corr(self.hypers.inducing)
        s2 = self.hypers.outputscale() * self.y_scale.square()
        # C Q^{-1} C = C - C delta C
        return (c_uu @ w.unsqueeze(-1)).squeeze(-1), s2[:, None, None] * (
            c_uu - c_uu @ delta @ c_uu
        )

    def _weights(self, states: Tensor, weights: Tensor | None) -> Tensor:
        return as_weights(states, weights, self.device)

    @torch.no_grad()
    def predict(self, states: Tensor, mask: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Posterior mean and std of ``sum_j w_j f(s_j)`` for each of q sums per group.

        Args:
            states: ``[G, q, J, D]``.
            mask: ``[G, q, J]`` which terms are present (bool), or each term's multiplicity
                (a float ``w_j >= 0``; ``n + 1`` for a rover with n copies); None: all once.

        Returns:
            ``(mean [G, q], std [G, q])`` in reward units.
        """
        states = self._check_states(states, "states")
        w_terms = self._weights(states, mask)
        step = self.config.query_chunk
        parts = []
        for lo in range(0, states.shape[1], step):  # blocks of queries bound the memory
            x, wt = states[:, lo : lo + step], w_terms[:, lo : lo + step]
            parts.append(self._moments(self.summed_features(x, wt), self._prior(x, wt)))
        if not parts:
            empty = states.new_zeros(self.n_groups, 0)
            return empty, empty.clone()
        return tuple(torch.cat([p[i] for p in parts], dim=1) for i in range(2))

    @torch.no_grad()
    def base_sums(self, base: Tensor, base_mask: Tensor | None = None) -> BaseSums:
        """The kernel features of the base sums ``base [G, c, J, D]`` (``base_mask [G, c,
        J]``), for :meth:`predict_at` calls around the same bases to share
        (:func:`~egr_gp.models.team_features.base_sums`)."""
        base = self._check_states(base, "base")
        return base_sums(self.hypers, base, self._weights(base, base_mask))

    def _around_blocks(self, c: int, r: int) -> list[slice]:
        """The blocks of bases :meth:`predict_around` takes R queries per base in."""
        step = max(1, self.config.query_chunk // max(r, 1))
        return [slice(lo, lo + step) for lo in range(0, c, step)]

    @torch.no_grad()
    def around_sums(self, base: Tensor, base_mask: Tensor, r: int) -> list[BaseSums]:
        """The base sums' features block by block as :meth:`predict_around` with R = ``r``
        queries per base computes them (so that two calls around the same bases, as
        ``G_hat(z_{-i})`` and ``G_hat(z_{+K})`` of every rover, share them, to the bit)."""
        base = self._check_states(base, "base")
        base_w = self._weights(base, base_mask)
        blocks = self._around_blocks(base.shape[1], r)
        return [base_sums(self.hypers, base[:, sl], base_w[:, sl]) for sl in blocks]

    @torch.no_grad()
    def predict_around(
        self,
        base: Tensor,
        base_mask: Tensor,
        states: Tensor,
        mask: Tensor,
        sums: list[BaseSums] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """:meth:`predict` of ``states [G, c, R, J, D]`` (``mask [G, c, R, J]``), each query
        ``[g, t, r]`` its base sum ``base [G, c, J, D]`` (``base_mask [G, c, J]``) with some
        terms changed, through the changed terms only
        (:func:`~egr_gp.models.team_features.features_around`; :meth:`predict`'s values up to
        floating-point order). ``sums``: the bases' :meth:`around_sums` for this R, when the
        caller has them (computed here otherwise). Returns ``(mean, std)``, each ``[G, c, R]``."""
        base = self._check_states(base, "base")
        states = self._check_states(states, "states", ndim=5)
        g, c, r = states.shape[:3]
        base_w = self._weights(base, base_mask)
        w_terms = self._weights(states, mask)
        blocks = self._around_blocks(c, r)
        if sums is not None and len(sums) != len(blocks):
            raise ValueError(f"sums must be around_sums(base, base_mask, {r}) ({len(blocks)})")
        parts = []
        for i, sl in enumerate(blocks):
            a, prior = features_around(
                self.hypers,
                base[:, sl],
                base_w[:, sl],
                states[:, sl],
                w_terms[:, sl],
                None if sums is None else sums[i],
            )
            parts.append(self._moments(a.flatten(2), prior.flatten(1)))
        return tuple(torch.cat([p[i] for p in parts], dim=1).reshape(g, c, r) for i in range(2))

    @torch.no_grad()
    def predict_at(
        self,
        base: Tensor,
        base_mask: Tensor,
        states: Tensor,
        mask: Tensor,
        base_of: Tensor,
        sums: BaseSums | None = None,
    ) -> tuple[Tensor, Tensor]:
        """:meth:`predict` of ``states [G, Q, J, D]`` (``mask [G, Q, J]``), query ``[g, q]``
        being base sum ``base_of[g, q]`` of ``base [G, c, J, D]`` (``base_mask [G, c, J]``)
        with some terms changed: the bases' features once (or ``sums``, the caller's
        :meth:`base_sums` of them, shared by its calls), then each query's changed terms
        (:func:`~egr_gp.models.team_features.features_at`; for queries of a few bases each, as
        Algorithm 1's pending ``z_{+n}``). Returns ``(mean, std)``, each ``[G, Q]``."""
        base = self._check_states(base, "base")
        states = self._check_states(states, "states")
        base_w = self._weights(base, base_mask)
        w_terms = self._weights(states, mask)
        base_of = torch.as_tensor(base_of, device=self.device)
        if base_of.shape != states.shape[:2] or base_of.dtype != torch.long:
            raise ValueError(
                f"base_of must be a long tensor of shape {tuple(states.shape[:2])}, got "
                f"{base_of.dtype} {tuple(base_of.shape)}"
            )
        if base_of.numel() and (int(base_of.min()) < 0 or int(base_of.max()) >= base.shape[1]):
            raise ValueError(f"base_of must index the {base.shape[1]} base sums")
        if sums is None:
            sums = base_sums(self.hypers, base, base_w)
        step = self.config.query_chunk
        parts = []
        for lo in range(0, states.shape[1], step):
            sl = slice(lo, lo + step)
            a, prior = features_at(
                self.hypers, base, base_w, sums, states[:, sl], w_terms[:, sl], base_of[:, sl]
            )
            parts.append(self._moments(a, prior))
        if not parts:
            empty = states.new_zeros(self.n_groups, 0)
            return empty, empty.clone()
        return tuple(torch.cat([p[i] for p in parts], dim=1) for i in range(2))

    @torch.no_grad()
    def predict_swapped(
        self,
        base: Tensor,
        alt: Tensor,
        swap: Tensor,
        weights: Tensor,
        base_terms: Tensor | None = None,
        std: bool = True,
    ) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """:meth:`predict` of the sums whose query ``[g, t, r]`` takes term ``j`` from ``alt
        [G, c, J, D]`` where ``swap [G, c, R, J]`` and from ``base [G, c, J, D]`` elsewhere,
        with ``weights [G, c, R, J]`` (a count map's counterfactuals: ``alt`` every rover's
        state with its count shifted;
        :func:`~egr_gp.models.team_features.swapped_features`), up to floating-point order.
        ``base_terms``: the bases' ``c(U, s)`` (:meth:`base_sums`' ``terms``), if the caller
        has them. Returns ``(mean, std, prior std)``, each ``[G, c, R]``; ``std=False``: the
        mean alone (the same numbers), ``(mean, None, None)``."""
        base = self._check_states(base, "base")
        alt = self._check_states(alt, "alt")
        if alt.shape != base.shape:
            raise ValueError(
                f"alt must have base's shape {tuple(base.shape)}, got {tuple(alt.shape)}"
            )
        g, c, j = base.shape[:3]
        if swap.ndim != 4 or swap.shape[:2] != (g, c) or swap.shape[3] != j:
            raise ValueError(
                f"swap must have shape [G, c, R, J] = [{g}, {c}, R, {j}], got {tuple(swap.shape)}"
            )
        r = swap.shape[2]
        weights = torch.as_tensor(weights).to(self.device, torch.float64)
        if weights.shape != swap.shape:
            raise ValueError(
                f"weights must have swap's shape {tuple(swap.shape)}, got {tuple(weights.shape)}"
            )
        swap = swap.to(self.device, torch.bool)
        sd = (self.hypers.outputscale().sqrt() * self.y_scale)[:, None]  # [G, 1]
        parts = []
        for sl in self._around_blocks(c, r):
            terms = None
            if base_terms is not None:
                terms = base_terms[:, :, sl.start * j : min(sl.stop, c) * j]
            a, prior = swapped_features(
                self.hypers, base[:, sl], alt[:, sl], swap[:, sl], weights[:, sl], terms, std
            )
            if not std:
                parts.append((self._mean(a.flatten(2)),))
                continue
            mean, sigma = self._moments(a.flatten(2), prior.flatten(1))
            parts.append((mean, sigma, sd * prior.flatten(1).clamp_min(0.0).sqrt()))
        out = [
            torch.cat([p[i] for p in parts], dim=1).reshape(g, c, r) for i in range(len(parts[0]))
        ]
        return (out[0], None, None) if not std else tuple(out)

    def _moments(self, a: Tensor, prior: Tensor) -> tuple[Tensor, Tensor]:
        """``(mean [G, q], std [G, q])`` of q sums from their features ``a [G, M, q]`` and
        unit-outputscale prior variances ``prior [G, q]``."""
        delta, _ = self._factors()
        sd = (self.hypers.outputscale().sqrt() * self.y_scale)[:, None]  # [G, 1]
        # out of place: a may be a strided view (one rover per world-step), and the product's
        # layout, so the order of the sum below, follows a's
        var = (prior - (a * (delta @ a)).sum(-2)).clamp_min(0.0)
        return self._mean(a), sd * var.sqrt()

    def _mean(self, a: Tensor) -> Tensor:
        """``[G, q]`` the posterior mean of q sums from their features ``a [G, M, q]``."""
        return (self._factors()[1].unsqueeze(-2) @ a).squeeze(-2)

    def _prior(self, states: Tensor, w_terms: Tensor) -> Tensor:
        """``[G, q]`` unit-outputscale prior variance ``sum_jk w_j w_k c(s_j, s_k)`` of each sum."""
        return (w_terms.unsqueeze(-1) * self.hypers.within(states) * w_terms.unsqueeze(-2)).sum(
            (-1, -2)
        )

    @torch.no_grad()
    def prior_std_at(self, states: Tensor, mask: Tensor | None = None) -> Tensor:
        """``[G, q]`` the prior std of each sum (arguments as in :meth:`predict`)."""
        states = self._check_states(states, "states")
        return (self.hypers.outputscale().sqrt() * self.y_scale)[:, None] * self._prior(
            states, self._weights(states, mask)
        ).sqrt()

    def predict_f(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """f's posterior mean and std at single states ``x [G, Q, D]`` -> ``[G, Q]`` each."""
        return self.predict(self._check_states(x, "x", ndim=3).unsqueeze(-2))
