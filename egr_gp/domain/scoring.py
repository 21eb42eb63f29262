"""Closed-form scores of one joint state and of its counterfactuals, from sorted distances.

The kernels behind :mod:`egr_gp.domain.rewards` (which checks arguments and then calls these) and
behind the trainer's true counterfactual source (which calls them on tensors it already trusts).
No argument checks here.

How the counterfactuals are computed: for each POI the rover distances are sorted once. Removing
rover ``i`` (rank ``r``) or inserting ``n`` copies of it only shifts that sorted list, so the
``c``-th distance and the sum of the ``c`` closest follow in closed form from the sorted list and
its prefix sums. All rovers and all ``n`` come out of one vectorised pass; ``G`` is never re-run in
a loop. Ties need no care: equal distances are interchangeable in both statistics.

Shapes: ``...`` any batch dimensions, N rovers, P POIs, K partners (copies added).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


class CounterfactualScores(NamedTuple):
    """Per-POI scores of one joint state and of its counterfactuals.

    Attributes:
        base: ``[..., P]`` scores of the joint state as it is.
        removed: ``[..., N, P]`` scores with rover ``i`` removed (``z_{-i}``), or None.
        added: ``[..., N, n_max, P]`` scores with ``n`` copies of rover ``i`` added at its position
            (entry ``[..., i, n-1, :]``), or None.
    """

    base: Tensor
    removed: Tensor | None
    added: Tensor | None


def rover_poi_distances(positions: Tensor, pois: Tensor) -> Tensor:
    """Euclidean distances, POI-major.

    Args:
        positions: ``[..., N, 2]``.
        pois: ``[..., P, 2]``.

    Returns:
        ``[..., P, N]``: entry ``[..., k, j]`` is the distance of rover ``j`` to POI ``k``.
    """
    # x and y planes separately: two [..., P, N] differences instead of one [..., P, N, 2].
    dx = positions[..., 0].unsqueeze(-2) - pois[..., 0].unsqueeze(-1)
    dy = positions[..., 1].unsqueeze(-2) - pois[..., 1].unsqueeze(-1)
    return torch.addcmul(dx * dx, dy, dy).sqrt_()


class AddedScores(NamedTuple):
    """Addition counterfactuals stored compactly.

    ``D++`` with ``n`` copies differs from the case "rover i is the c-th closest" only while
    ``n < c - rank - 1``, which needs ``n <= max(c) - 2``. So the scores for ``n = 1 .. h``
    (``h = min(max_partners, max(c) - 2)``) are stored in ``head`` ``[h, ..., P, N]`` (n first, so
    that reductions over the trailing dimensions apply to head and tail alike), and the scores
    for every ``n > h``, which do not depend on ``n``, once in ``tail`` ``[..., P, N]``.
    """

    head: Tensor
    tail: Tensor
    max_partners: int

    def map(self, fn) -> AddedScores:
        """Apply a reduction over trailing (non-n) dimensions to head and tail."""
        return AddedScores(fn(self.head), fn(self.tail), self.max_partners)

    def full(self) -> Tensor:
        """The dense tensor ``[..., max_partners]`` (n last)."""
        rest = self.tail.unsqueeze(0).expand(
            self.max_partners - self.head.shape[0], *self.tail.shape
        )
        return torch.cat([self.head, rest], dim=0).movedim(0, -1)


def counterfactual_scores(
    d: Tensor,
    values: Tensor,
    radius: Tensor,
    coupling: Tensor,
    min_dist: float,
    score: str,
    *,
    removed: bool = False,
    max_partners: int = 0,
    max_coupling: int | None = None,
    dense: bool | None = None,
) -> CounterfactualScores:
    """Base, removal and addition scores, POI-major (see :func:`counterfactual_dense`).

    A POI with no rover strictly inside its radius scores 0 in every counterfactual (removing a
    rover or copying one adds nobody inside). Rewards are sparse, so when most POIs are inactive
    only the active ones are computed and the rest filled with zeros; the result is the same.

    Args:
        max_coupling: the largest coupling, if the caller knows it (saves reading it from the
            device).
        dense: compute every POI (no row selection, so no host sync: what accelerators want);
            None: dense off the CPU, sparse on it.
    """
    if dense is None:
        dense = d.device.type != "cpu"
    if dense:
        return counterfactual_dense(
            d,
            values,
            radius,
            coupling,
            min_dist,
            score,
            removed=removed,
            max_partners=max_partners,
            max_coupling=max_coupling,
        )
    n_rovers = d.shape[-1]
    lead = d.shape[:-1]  # [..., P]
    rows_d = d.reshape(-1, n_rovers)
    rows_radius = radius.reshape(-1)
    active = (rows_d < rows_radius.unsqueeze(-1)).any(-1).nonzero().squeeze(-1)
    if active.numel() > rows_d.shape[0] // 2:
        return counterfactual_dense(
            d,
            values,
            radius,
            coupling,
            min_dist,
            score,
            removed=removed,
            max_partners=max_partners,
            max_coupling=max_coupling,
        )
    sub = counterfactual_dense(
        rows_d.index_select(0, active),
        values.reshape(-1).index_select(0, active),
        rows_radius.index_select(0, active),
        coupling.reshape(-1).index_select(0, active),
        min_dist,
        score,
        removed=removed,
        max_partners=max_partners,
        max_coupling=max_coupling,
    )

    def fill(x: Tensor, dim: int) -> Tensor:  # rows of ``x`` along ``dim`` back among all rows
        shape = list(x.shape)
        shape[dim] = rows_d.shape[0]
        return x.new_zeros(shape).index_copy_(dim, active, x)

    base = fill(sub.base, 0).view(lead)
    out_removed = None if sub.removed is None else fill(sub.removed, 0).view(*lead, n_rovers)
    out_added = None
    if sub.added is not None:
        head = fill(sub.added.head, 1).view(sub.added.head.shape[0], *lead, n_rovers)
        tail = fill(sub.added.tail, 0).view(*lead, n_rovers)
        out_added = AddedScores(head, tail, max_partners)
    return CounterfactualScores(base, out_removed, out_added)


def counterfactual_dense(
    d: Tensor,
    values: Tensor,
    radius: Tensor,
    coupling: Tensor,
    min_dist: float,
    score: str,
    *,
    removed: bool = False,
    max_partners: int = 0,
    max_coupling: int | None = None,
) -> CounterfactualScores:
    """Base, removal and addition scores, POI-major, in one pass over sorted distances.

    Args:
        d: ``[..., P, N]`` raw distances.
        values, radius: ``[..., P]``; coupling: ``[..., P]`` long.
        removed: compute ``removed`` ``[..., P, N]`` (rover ``j`` removed).
        max_partners: compute ``added`` as an :class:`AddedScores` when > 0.
        max_coupling: ``coupling.max()`` if known (else it is read, a host sync).

    Returns:
        :class:`CounterfactualScores` in POI-major layout (note: not the public rover-major one),
        with ``added`` an :class:`AddedScores`.
    """
    n_rovers = d.shape[-1]
    s, order = torch.sort(d, dim=-1)  # ascending: s[..., k, 0] is the closest rover
    # s_pad[..., N] = inf so that "the c-th closest" of too few rovers fails the radius test.
    s_pad = torch.nn.functional.pad(s, (0, 1), value=float("inf"))
    # prefix[..., j] = sum of the j closest clamped distances, j = 0 .. N.
    prefix = torch.nn.functional.pad(torch.cumsum(s.clamp(min=min_dist), dim=-1), (1, 0))
    c = coupling
    mean = score == "mean_closest"
    numer = values * c.to(values.dtype)  # V * c, so that V / mean(d) = V * c / sum(d)
    first_val = values / s[..., 0].clamp(min=min_dist).square()  # closest_sq value if observed

    kth = _take(s_pad, (c - 1).clamp(max=n_rovers))
    base_val = numer / _take(prefix, c.clamp(max=n_rovers)) if mean else first_val
    base = torch.where(kth < radius, base_val, 0.0)

    out_removed = out_added = None
    if not (removed or max_partners):
        return CounterfactualScores(base, None, None)
    rank = torch.empty_like(order).scatter_(
        -1, order, torch.arange(n_rovers, device=d.device).expand_as(order)
    )  # rank[..., k, j]: position of rover j in POI k's sorted list
    dc = d.clamp(min=min_dist)
    c1 = c.unsqueeze(-1)  # [..., P, 1]
    unchanged = rank >= c1  # rover j is not among the c closest: neither change touches POI k
    if removed:
        # Rover j among the c closest: the (c+1)-th closest moves up; sum = C[c+1] - d_j.
        kth_rm = _take(s_pad, c.clamp(max=n_rovers))
        if mean:
            val_rm = numer.unsqueeze(-1) / (
                _take(prefix, (c + 1).clamp(max=n_rovers)).unsqueeze(-1) - dc
            )
        else:
            second = s_pad[..., 1:2].clamp(min=min_dist)
            first_rm = torch.where(rank == 0, second, s[..., :1].clamp(min=min_dist))
            val_rm = values.unsqueeze(-1) / first_rm.square()
        val_rm = torch.where((kth_rm < radius).unsqueeze(-1), val_rm, 0.0)
        out_removed = torch.where(unchanged, base.unsqueeze(-1), val_rm)
    if max_partners:
        # Case r < c <= r + n + 1: rover j (or a copy) is the c-th closest; sum = C[r] + (c-r) d_j.
        if mean:
            val_b = numer.unsqueeze(-1) / (_take_many(prefix, rank) + (c1 - rank) * dc)
        else:
            val_b = first_val.unsqueeze(-1).expand_as(d)
        val_b = torch.where(d < radius.unsqueeze(-1), val_b, 0.0)
        tail = torch.where(unchanged, base.unsqueeze(-1), val_b)  # [..., P, N]
        if max_coupling is None:
            max_coupling = int(c.max()) if c.numel() else 0
        n_head = min(max_partners, max(max_coupling - 2, 0))
        head = tail.new_empty((0, *tail.shape))
        if n_head:
            # Case c > r + n + 1: the c-th closest is s[c-1-n]; sum = C[c-n] + n d_j.
            n = torch.arange(1, n_head + 1, device=d.device).view(n_head, *([1] * c.ndim))
            kth_c = _take(s_pad.expand(n_head, *s_pad.shape), (c - 1 - n).clamp(0, n_rovers))
            inside_c = (kth_c < radius).unsqueeze(-1)  # [h, ..., P, 1]
            n = n.unsqueeze(-1)  # [h, 1.., 1, 1]
            if mean:
                sum_c = _take(
                    prefix.expand(n_head, *prefix.shape), (c - n.squeeze(-1)).clamp(0, n_rovers)
                )
                val_c = numer.unsqueeze(-1) / (sum_c.unsqueeze(-1) + n * dc)
                val_c = torch.where(inside_c, val_c, 0.0)
            else:
                val_c = torch.where(inside_c, first_val.unsqueeze(-1), 0.0)
            head = torch.where(n >= c1 - rank - 1, tail, val_c)  # [h, ..., P, N]
        out_added = AddedScores(head, tail, max_partners)
    return CounterfactualScores(base, out_removed, out_added)


def _take(x: Tensor, idx: Tensor) -> Tensor:
    """``x[..., idx[...]]``: x ``[..., L]``, idx ``[...]`` -> ``[...]``."""
    return x.gather(-1, idx.expand(x.shape[:-1]).unsqueeze(-1)).squeeze(-1)


def _take_many(x: Tensor, idx: Tensor) -> Tensor:
    """``x[..., idx[..., m]]``: x ``[..., L]``, idx ``[..., M]`` -> ``[..., M]``."""
    return x.gather(-1, idx.expand(*x.shape[:-1], idx.shape[-1]))
