"""The team GP's summed kernel features ``a = sum_j w_j c(U, s_j)`` of sums of terms, in full
and relative to a base sum, for :class:`~egr_gp.models.team.TeamGPRewardModel`.

A rover's counterfactual joint states differ from the state they are drawn from in a few terms:
``z_{-i}`` drops rover ``i``'s term and changes the terms of the rovers that counted it,
``z_{+n}`` changes rover ``i``'s multiplicity and the terms of the rovers that see its place.

:func:`features_around` (R queries per base sum) and :func:`features_at` (each query names
its base; the bases' own features, :func:`base_sums`, computed once for all its queries)
therefore compute ``a`` of each query as its base's ``a`` plus the changed terms only
(``+ w c(U, s)`` for the query's term, ``- w c(U, s)`` for the base's), exact up to
floating-point order, at a fraction of the kernel evaluations (tested against
:func:`summed_features` of the queries themselves).

A count map's counterfactuals have more structure: rover ``j``'s changed state in any ``z_{+n}``
is its state with its count shifted by ``n``, whichever rover ``i`` the query is about. So the
queries of one world-step at one shift draw each term from one of two states, the base's or the
shifted one, and :func:`swapped_features` computes them from the two states' kernel rows once
per world-step (``2 J`` rows) instead of once per changed term (up to ``R J``): one batched
matrix product per world-step, when the rovers gather and each query changes many terms.

Shapes: G groups, q (or c) sums, J terms per sum, R queries per base sum, M inducing inputs,
D state dimensions.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from egr_gp.domain.checks import all_finite
from egr_gp.models.gp import sum_last
from egr_gp.models.team_bound import TeamHypers

# features_at's base-side kernel rows come from a table of every base term's row once the
# changed entries outnumber the base terms by this factor (both give the same numbers)
TABLE_FROM = 1.0


def as_states(
    states: Tensor, groups: int, dim: int, device: torch.device, name: str, ndim: int = 4
) -> Tensor:
    """``states`` as float64 on ``device``, or a ValueError naming ``name`` unless it has
    ``ndim`` dimensions, G = ``groups`` first, D = ``dim`` last and only finite values."""
    states = torch.as_tensor(states).to(device, torch.float64)
    if states.ndim != ndim or states.shape[0] != groups or states.shape[-1] != dim:
        raise ValueError(
            f"{name} must have shape [G, ..., D] ({ndim} dimensions) with G = {groups}, "
            f"D = {dim}, got {tuple(states.shape)}"
        )
    if not all_finite(states):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return states


def as_weights(states: Tensor, weights: Tensor | None, device: torch.device) -> Tensor:
    """The terms' weights ``states.shape[:-1]`` as float64 (None: all 1), or a ValueError."""
    if weights is None:
        return torch.ones(states.shape[:-1], dtype=torch.float64, device=device)
    weights = torch.as_tensor(weights).to(device, torch.float64)
    if weights.shape != states.shape[:-1]:
        raise ValueError(
            f"mask must have shape {tuple(states.shape[:-1])} (the states' without D), "
            f"got {tuple(weights.shape)}"
        )
    return weights


def summed_features(hypers: TeamHypers, states: Tensor, weights: Tensor | None = None) -> Tensor:
    """``[G, M, q]`` for ``states [G, q, J, D]`` and term ``weights [G, q, J]`` (None: each
    term once)."""
    g, q, j, d = states.shape
    c = hypers.corr(states.reshape(g, q * j, d)).reshape(g, -1, q, j)
    return c.sum(-1) if weights is None else (c * weights.unsqueeze(1)).sum(-1)


class BaseSums(NamedTuple):
    """A set of base sums' kernel features, shared by every query around them.

    Attributes:
        terms: ``[G, M, c J]`` ``c(U, s)`` of every base term; a: ``[G, M, c]`` the bases'
            summed features; prior: ``[G, c]`` their unit-outputscale prior variances.
    """

    terms: Tensor
    a: Tensor
    prior: Tensor

    def slice(self, lo: int, hi: int) -> BaseSums:
        """The sums of bases ``lo .. hi - 1`` (``J`` terms each)."""
        j = self.terms.shape[2] // max(self.a.shape[2], 1)
        return BaseSums(
            self.terms[:, :, lo * j : hi * j], self.a[:, :, lo:hi], self.prior[:, lo:hi]
        )


def base_sums(hypers: TeamHypers, base: Tensor, base_weights: Tensor) -> BaseSums:
    """:class:`BaseSums` of ``base [G, c, J, D]`` with ``base_weights [G, c, J]``."""
    g, c, j, d = base.shape
    cb = hypers.corr(base.reshape(g, c * j, d))  # [G, M, c J]
    m = cb.shape[1]
    a = (cb.reshape(g, m, c, j) * base_weights.unsqueeze(1)).sum(-1)
    w_b = base_weights.unsqueeze(-1) * base_weights.unsqueeze(-2)
    prior = (hypers.within(base) * w_b).sum((-1, -2))
    return BaseSums(cb, a, prior)


def features_around(
    hypers: TeamHypers,
    base: Tensor,
    base_weights: Tensor,
    states: Tensor,
    weights: Tensor,
    sums: BaseSums | None = None,
) -> tuple[Tensor, Tensor]:
    """``(a [G, M, c, R], prior [G, c, R])``: the features of ``states [G, c, R, J, D]`` with
    ``weights [G, c, R, J]`` and each sum's unit-outputscale prior variance ``sum_jk w_j w_k
    c(s_j, s_k)``, where query ``[g, t, r]`` is the base sum ``base[g, t] [J, D]``
    (``base_weights [G, c, J]``) with some terms changed (term ``j`` of a query replaces term
    ``j`` of its base): :func:`features_at` with R queries per base. ``sums``: the bases'
    :func:`base_sums`, when the caller has them (computed here otherwise)."""
    g, c, r, j, d = states.shape
    base_of = torch.arange(c, device=states.device).repeat_interleave(r).expand(g, c * r)
    a, prior = features_at(
        hypers,
        base,
        base_weights,
        base_sums(hypers, base, base_weights) if sums is None else sums,
        states.reshape(g, c * r, j, d),
        weights.reshape(g, c * r, j),
        base_of,
    )
    return a.reshape(g, -1, c, r), prior.reshape(g, c, r)


def features_at(
    hypers: TeamHypers,
    base: Tensor,
    base_weights: Tensor,
    sums: BaseSums,
    states: Tensor,
    weights: Tensor,
    base_of: Tensor,
) -> tuple[Tensor, Tensor]:
    """``(a [G, M, Q], prior [G, Q])`` of the queries ``states [G, Q, J, D]`` (``weights
    [G, Q, J]``), query ``q`` being base sum ``base_of[g, q]`` of ``base [G, c, J, D]``
    (``base_weights [G, c, J]``, features ``sums``: :func:`base_sums`) with some terms changed.

    With Delta a query's changed terms, its prior variance is its base's plus, per changed term,
    ``w_j (2 sum_k w_k c_jk - sum_{k in Delta} w_k c_jk)`` over the query's terms minus the same
    over the base's (the pairs outside Delta are the base's own)."""
    g, q, j, d = states.shape
    cb = sums.terms
    m = cb.shape[1]
    a = sums.a.gather(2, base_of.unsqueeze(1).expand(g, m, q))  # each query's base's [G, M, Q]
    prior = sums.prior.gather(1, base_of)  # [G, Q]
    at_base = base_of[..., None, None].expand(g, q, j, d)
    query_base = base.gather(1, at_base)  # [G, Q, J, D]
    query_base_w = base_weights.gather(1, base_of.unsqueeze(-1).expand(g, q, j))
    changed = (states != query_base).any(-1) | (weights != query_base_w)
    flat = changed.reshape(g, q * j)
    n_max = int(flat.sum(-1).max()) if flat.numel() else 0
    if n_max:
        # the changed terms first (a stable sort keeps their order), padded to the largest count
        idx = torch.argsort((~flat).to(torch.uint8), dim=-1, stable=True)[:, :n_max]  # [G, n]
        valid = flat.gather(1, idx)
        query, term = idx // j, idx % j  # the query and term of each changed entry
        step = base_of.gather(1, query)  # its base sum
        base_idx = step * j + term  # the base term it replaces (in c J)
        x = states.reshape(g, -1, d).gather(1, idx.unsqueeze(-1).expand(-1, -1, d))
        w_new = torch.where(valid, weights.reshape(g, -1).gather(1, idx), 0.0)
        w_old = torch.where(valid, base_weights.reshape(g, -1).gather(1, base_idx), 0.0)
        old = cb.gather(2, base_idx.unsqueeze(1).expand(-1, m, -1))
        contrib = hypers.corr(x) * w_new.unsqueeze(1) - old * w_old.unsqueeze(1)  # [G, M, n]
        a.scatter_add_(2, query.unsqueeze(1).expand(-1, m, -1), contrib)
        # the prior: each changed term's row of kernels in its query and in its base
        delta = changed.gather(1, query.unsqueeze(-1).expand(-1, -1, j))
        x_b = base.reshape(g, -1, d).gather(1, base_idx.unsqueeze(-1).expand(-1, -1, d))
        rows = []
        for own, terms, tw, w_own, at in (
            (x, states, weights, w_new, query),
            (x_b, base, base_weights, w_old, step),
        ):
            sw = tw.gather(1, at.unsqueeze(-1).expand(-1, -1, j))  # [G, n, J]
            if terms is base and n_max > TABLE_FROM * base.shape[1] * j:
                # many changed entries share a base term: every base term's row once (c J
                # rows, the same numbers as per entry), then each entry's gathered
                table = _rows(hypers, base.reshape(g, -1, d), base.repeat_interleave(j, dim=1))
                k = table.gather(1, base_idx.unsqueeze(-1).expand(-1, -1, j)) * sw
            else:
                s = terms.gather(1, at[..., None, None].expand(-1, -1, j, d))  # [G, n, J, D]
                k = _rows(hypers, own, s) * sw  # [G, n, J]
            rows.append(w_own * (2 * k.sum(-1) - (k * delta).sum(-1)))
        prior.scatter_add_(1, query, rows[0] - rows[1])
    return a, prior


def swapped_features(
    hypers: TeamHypers,
    base: Tensor,
    alt: Tensor,
    swap: Tensor,
    weights: Tensor,
    base_terms: Tensor | None = None,
    prior: bool = True,
) -> tuple[Tensor, Tensor | None]:
    """``(a [G, M, c, R], prior [G, c, R] or None)`` of the sums ``sum_j w_j f(s_j)`` where
    query ``[g, t, r]`` takes term ``j`` from ``alt [G, c, J, D]`` where ``swap [G, c, R, J]``
    (bool) and from ``base [G, c, J, D]`` elsewhere, with ``weights [G, c, R, J]``:
    :func:`summed_features` and the prior variance of those states, up to floating-point order
    (tested), from the ``2 J`` kernel rows of each world-step.

    ``base_terms``: ``c(U, base)`` ``[G, M, c J]`` (a :class:`BaseSums`' ``terms``), when the
    caller has it; ``prior=False``: ``a`` alone (a mean needs no prior variance).

    With ``v = w swap`` and ``u = w (1 - swap)``, ``a = C(U, alt) v + C(U, base) u`` and the prior
    variance is ``v' C_aa v + 2 v' C_ab u + u' C_bb u`` (``C_ab[j, k] = c(alt_j, base_k)``)."""
    g, c, r, j = swap.shape
    d = base.shape[-1]
    cb = hypers.corr(base.reshape(g, c * j, d)) if base_terms is None else base_terms
    ca = hypers.corr(alt.reshape(g, c * j, d))
    m = cb.shape[1]
    v = weights * swap  # [G, c, R, J]
    u = weights - v
    vt, ut = v.transpose(-1, -2), u.transpose(-1, -2)  # [G, c, J, R]
    per_step = lambda x: x.reshape(g, m, c, j).transpose(1, 2)  # noqa: E731 - [G, c, M, J]
    a = per_step(ca) @ vt + per_step(cb) @ ut  # [G, c, M, R]
    if not prior:
        return a.transpose(1, 2), None
    ls = hypers.covar_module.base_kernel.lengthscale.unsqueeze(1)  # [G, 1, 1, D]
    xa, xb = alt / ls, base / ls

    def among(x: Tensor, y: Tensor) -> Tensor:  # [G, c, J, J] c(x_j, y_k)
        diff = x.unsqueeze(-2) - y.unsqueeze(-3)
        if torch.is_grad_enabled() and diff.requires_grad:
            return hypers.of_sqdist(sum_last(diff.square()))
        # without a graph, in place (the same operations, so the same numbers)
        return hypers.of_sqdist_(sum_last(diff.square_()))

    var = (
        ((among(xa, xa) @ vt) * vt).sum(-2)
        + 2 * ((among(xa, xb) @ ut) * vt).sum(-2)
        + ((among(xb, xb) @ ut) * ut).sum(-2)
    )
    return a.transpose(1, 2), var


def _rows(hypers: TeamHypers, x: Tensor, s: Tensor) -> Tensor:
    """``[G, n, J]`` the unit-outputscale kernel between ``x [G, n, D]`` and ``s [G, n, J, D]``."""
    ls = hypers.covar_module.base_kernel.lengthscale.unsqueeze(1)  # [G, 1, 1, D]
    return hypers.of_sqdist(sum_last(((x.unsqueeze(-2) - s) / ls).square()))
