"""Only the ``z_{+n}`` estimates Algorithm 1 reads (``reward.plus_queries=needed``).

Algorithm 1 (:func:`~egr_gp.shaping.stepping_stones.algorithm1`) reads, for each rover-step,
``D++(K)`` (its early return: ``D++(K) <= D`` gives ``D``) and then ``D++(1), D++(2), ...`` only up
to the first ``n`` that improves on ``D++(n - 1)`` or whose std breaks the loop. With a learned
model every ``z_{+n}`` is a posterior query (the dominant cost of an EGR iteration: K = N - 1
queries per rover-step, 19 at 20 rovers), and where optimism is on the loop mostly ends at
``n = 1``. :func:`needed_plus_estimates` queries ``z_{-i}`` (and ``z``) for every rover-step and
``z_{+K}`` for every rover-step whose stepping stones are on (where they are off, ``D++(K)`` is
``-inf`` and the early return holds whatever the estimate), then ``z_{+n}`` for ``n = 1, 2, ...``
only at the rover-steps still looking, as Algorithm 1 would: a loop over n (at most K - 1 steps),
not over rovers or worlds.

What is not queried is filled as the team GP's ``plus_queries=stones`` fills it: ``g_plus`` at
``-inf`` (no stepping stone), ``std`` at 0 and ``g_plus_mean`` NaN, with ``plus_at`` ``[R, A, K]``
marking what was. Algorithm 1 gives the same reward and partner count as with every estimate,
because the entries it reads are the same numbers (the same queries in other batches: equal up to
the order of floating-point sums; tested). Of the diagnostics only ``diag_gplus_rmse`` reads
estimates beyond these: the trainer asks every ``z_{+n}`` again at the diagnostics' iterations
(``trainer.diagnostics_plus=every``, then ``trainer.diagnostics_every`` > 1), or scores the
queried ones (``queried``).

Shapes: R rover-steps (world-steps), A agents, K partners, D features, Q queries per agent.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

# reward.plus_queries: which z_{+n} a learned source estimates (every one takes all three)
PLUS_QUERIES = ("stones", "all", "needed")

# (queries [A, Q, D]) -> (mean [A, Q], optimistic value [A, Q], raw std [A, Q] or None)
Estimator = Callable[[Tensor], tuple[Tensor, Tensor, Tensor | None]]


class NeededEstimates(NamedTuple):
    """The estimates of one batch of rover-steps (see the module docstring for the fills).

    Attributes:
        g_minus: ``[R, A]`` the estimate of ``G(z_{-i})`` Algorithm 1 reads (anchored for eq. 4).
        g_plus: ``[R, A, K]`` the optimistic estimates of ``G(z_{+n})`` (``-inf`` where not
            queried or where stones are off).
        g_plus_mean: ``[R, A, K]`` their posterior means (NaN where not queried).
        std: ``[R, A, K]`` the raw std (0 where not queried), or None (no uncertainty).
        plus_at: ``[R, A, K]`` bool, the queried ``z_{+n}``.
    """

    g_minus: Tensor
    g_plus: Tensor
    g_plus_mean: Tensor
    std: Tensor | None
    plus_at: Tensor


def _agent_first(x: Tensor) -> Tensor:
    """``[R, A, ...]`` -> ``[A, R, ...]``."""
    return x.transpose(0, 1)


def _pending_index(pending: Tensor) -> tuple[Tensor, Tensor]:
    """Each agent's pending rover-steps, padded to the largest count: ``(rows [A, Q], real [A,
    Q])`` with ``real`` False on the padding (which repeats row 0)."""
    by_agent = _agent_first(pending)  # [A, R]
    counts = by_agent.sum(-1)
    q = int(counts.max())
    # a stable sort puts each agent's pending rows first, in rover-step order
    rows = torch.argsort((~by_agent).to(torch.int8), dim=-1, stable=True)[:, :q]
    real = torch.arange(q, device=pending.device)[None, :] < counts[:, None]
    return torch.where(real, rows, torch.zeros_like(rows)), real


def needed_plus_estimates(
    estimate: Estimator,
    g: Tensor,
    x: Tensor,
    x_minus: Tensor,
    x_plus: Tensor,
    *,
    estimated_g: bool,
    stones: Tensor | None,
    threshold: float,
    estimate_mean: Callable[[Tensor], Tensor] | None = None,
) -> NeededEstimates:
    """Query what Algorithm 1 reads and no more (see the module docstring).

    Args:
        estimate: the model's posterior at agent-first queries (:data:`Estimator`).
        g: ``[R]`` the broadcast ``G(z)`` (float64).
        x, x_minus: ``[R, A, D]`` features of ``z`` and ``z_{-i}``; x_plus: ``[R, A, K, D]``.
        estimated_g: eq. 4 (``reward.estimated_g``): both terms from the model, anchored at ``g``
            exactly as :class:`~egr_gp.shaping.model_counterfactuals.ModelCounterfactuals` does.
        stones: ``[R, A]`` bool, where stepping stones are on (``reward.stones_near_pois``), or
            None (everywhere).
        threshold: Algorithm 1's break on the raw std.
        estimate_mean: the model's mean alone at agent-first queries (``estimate``'s, to the
            bit), for a model with a std: where stones stand near POIs the queries of ``z_{-i}``
            (and ``z``) need no std, which is most of a GP's work per query.
    """
    r, a, k, dim = x_plus.shape
    # z_{+K} beside z_{-i} where every rover-step reads it; where stones stand near POIs only,
    # it is asked with the z_{+n} at the rover-steps whose stones are on (the rest return D)
    with_last = stones is None
    base = [x_minus, *([x] if estimated_g else []), *([x_plus[:, :, -1]] if with_last else [])]
    queries = _agent_first(torch.stack(base, dim=2)).reshape(a, r * len(base), dim)
    if estimate_mean is not None and not with_last:  # no std is read of these
        mean = estimate_mean(queries)
        opt, std = mean, mean  # unread (the std's dtype: a GP's is its mean's)
    else:
        mean, opt, std = estimate(queries)
    mean, opt = (_agent_first(v.reshape(a, r, len(base))) for v in (mean, opt))
    g_col = g[:, None]  # [R, 1]
    g_hat = mean[..., 1] if estimated_g else None
    g_minus = g_col - (g_hat - mean[..., 0]) if estimated_g else mean[..., 0]
    last = None
    if with_last:
        std_last = None if std is None else _agent_first(std.reshape(a, r, len(base)))[..., -1]
        last = (mean[..., -1], opt[..., -1], std_last)
    return algorithm1_queries(
        g,
        g_minus,
        g_hat,
        last,
        lambda j, rows, agents, real: estimate(x_plus[rows, agents, j]),
        partners=k,
        stones=stones,
        threshold=threshold,
        std_dtype=None if std is None else std.dtype,
    )


# (n - 1, rows [A, Q], agents [A, Q], real [A, Q]: False on the padding) -> (mean, optimistic
# value, raw std or None), each [A, Q] (what it gives on the padding is dropped)
PlusQuery = Callable[[int, Tensor, Tensor, Tensor], tuple[Tensor, Tensor, Tensor | None]]


def algorithm1_queries(
    g: Tensor,
    g_minus: Tensor,
    g_hat: Tensor | None,
    last: tuple[Tensor, Tensor, Tensor | None] | None,
    query: PlusQuery,
    *,
    partners: int,
    stones: Tensor | None,
    threshold: float,
    std_dtype: torch.dtype | None = torch.float64,
) -> NeededEstimates:
    """Algorithm 1's loop over ``n`` on estimates made on demand: the ``z_{+n}`` of the
    rover-steps still looking, ``n = 1, 2, ...``, from ``query`` (shared by the per-rover
    models, :func:`needed_plus_estimates`, and the team GP,
    :class:`~egr_gp.shaping.team_counterfactuals.TeamCounterfactuals`).

    Args:
        g: ``[R]`` the broadcast ``G(z)`` (float64); g_minus: ``[R, A]`` the estimate of
            ``G(z_{-i})`` as Algorithm 1 reads it (already anchored where the form anchors).
        g_hat: ``[R, A]`` the model's ``G_hat(z)`` to anchor the ``z_{+n}`` values at
            (``g + (value - g_hat)``), or None for the model's own values.
        last: ``(mean, optimistic value, raw std or None)``, each ``[R, A]``, of ``z_{+K}`` at
            every rover-step (Algorithm 1's early return reads it everywhere), or None: then
            ``z_{+K}`` is asked of ``query`` (``n - 1 = K - 1``) at the rover-steps where stones
            are on only (elsewhere the early return holds whatever the estimate).
        query: ``n - 1``, ``rows [A, Q]``, ``agents [A, Q]`` and ``real [A, Q]`` -> the
            estimates at those rover-steps' ``z_{+n}`` (:data:`PlusQuery`; the entries past an
            agent's pending count, ``real`` False, repeat row 0 and are dropped: a source that
            need not keep the agent-first shape skips them).
        partners: K; stones: ``[R, A]`` bool where stepping stones are on, or None (everywhere);
        threshold: Algorithm 1's break on the raw std.
        std_dtype: the model's std dtype, None for a model without one (read only where
            ``last`` is None: the fills' dtype where no stone is on).
    """
    r, a = g_minus.shape
    k = partners
    g_col = g[:, None]  # [R, 1]

    def anchor(value: Tensor, g_at: Tensor, g_hat_at: Tensor | None) -> Tensor:
        # eq. 4's anchoring (g + (value - g_hat)); the plain value otherwise
        return value if g_hat_at is None else g_at + (value - g_hat_at)

    device = g_minus.device
    on = torch.ones(r, a, dtype=torch.bool, device=device) if stones is None else stones
    agents_of = lambda rows: torch.arange(a, device=device)[:, None].expand_as(rows)  # noqa: E731
    if last is None:  # z_{+K} where the stones are on only, as the loop below asks z_{+n}
        last_rows, last_real = _pending_index(on)
        last_out = None
        if last_rows.shape[1]:
            last_out = query(k - 1, last_rows, agents_of(last_rows), last_real)
        # the dtypes of the full path (the anchored g_minus carries eq. 4's float64 promotion)
        dtype = g_minus.dtype
        if last_out is not None:
            dtype = last_out[0].dtype if g_hat is None else dtype
            std_dtype = None if last_out[2] is None else last_out[2].dtype
        has_std = std_dtype is not None
    else:
        mean_last, opt_last, std_last = last
        # the dtypes of the full path: eq. 4's anchoring at the float64 G promotes a float32 model's
        dtype = mean_last.dtype
        if g_hat is not None:
            dtype = torch.promote_types(mean_last.dtype, g.dtype)
        has_std = std_last is not None
        std_dtype = None if std_last is None else std_last.dtype
    g_plus = torch.full((r, a, k), float("-inf"), dtype=dtype, device=device)
    g_plus_mean = torch.full_like(g_plus, float("nan"))
    sd = torch.zeros(r, a, k, dtype=std_dtype, device=device) if has_std else None
    plus_at = torch.zeros(r, a, k, dtype=torch.bool, device=device)

    def store(n_idx: int, rows: Tensor, cols: Tensor, m: Tensor, o: Tensor, s: Tensor | None):
        gh = None if g_hat is None else g_hat[rows, cols]
        value = anchor(o, g[rows], gh)
        g_plus[rows, cols, n_idx] = torch.where(on[rows, cols], value, float("-inf"))
        g_plus_mean[rows, cols, n_idx] = anchor(m, g[rows], gh)
        plus_at[rows, cols, n_idx] = True
        if sd is not None:
            sd[rows, cols, n_idx] = s

    if last is None:
        if last_out is not None:
            rows, agents = last_rows[last_real], agents_of(last_rows)[last_real]
            m, o, s = (None if v is None else v[last_real] for v in last_out)
            store(k - 1, rows, agents, m, o, s)
    else:  # n = K at every rover-step: whole-column writes, anchored and masked as in store()
        g_plus[..., -1] = torch.where(on, anchor(opt_last, g_col, g_hat), float("-inf"))
        g_plus_mean[..., -1] = anchor(mean_last, g_col, g_hat)
        plus_at[..., -1] = True
        if sd is not None:
            sd[..., -1] = std_last

    # Algorithm 1's quantities, computed as algorithm1 computes them
    n_all = torch.arange(1, k + 1, dtype=g_plus.dtype, device=g_plus.device)
    d = g_col - g_minus
    pending = ~((g_plus[..., -1] - g_col) / n_all[-1] <= d)  # not the early return
    prev = d.clone()
    for j in range(k - 1):  # n = j + 1; n = K is already queried
        if not bool(pending.any()):
            break
        rows, real = _pending_index(pending)  # [A, Q]
        agents = agents_of(rows)
        m, o, s = query(j, rows, agents, real)
        rows, agents, m, o = rows[real], agents[real], m[real], o[real]
        s = None if s is None else s[real]
        store(j, rows, agents, m, o, s)
        dpp = (g_plus[rows, agents, j] - g[rows]) / n_all[j]
        stop = dpp > prev[rows, agents]  # the first improving n: Algorithm 1 returns it
        if s is not None:
            stop = stop | (s < threshold)  # the loop breaks here
        prev[rows, agents] = dpp
        pending[rows, agents] = ~stop
    return NeededEstimates(g_minus, g_plus, g_plus_mean, sd, plus_at)
