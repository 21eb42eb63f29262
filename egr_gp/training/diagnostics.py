"""Counterfactual-fidelity diagnostics: a reward's estimates and shaped rewards against the
functional form's on the same rollouts (``trainer.diagnostics=true``).

Every iteration, beside the reward the run learns from, the true counterfactuals of the same
rollouts (:class:`~egr_gp.shaping.TrueCounterfactuals`) and Algorithm 1 on them (the functional
form's D++, "dpp") are computed, and compared over all rover-steps:

* ``diag_gminus_rmse``: RMSE of the run's ``G_hat(z_{-i})`` to the true ``G(z_{-i})``;
  ``diag_gminus_rmse_trivial``: the same for the trivial estimate ``G(z)`` (removing the rover
  changes nothing), the bar an estimate must beat;
* ``diag_gplus_rmse``: RMSE of the run's ``G_hat(z_{+n})`` (without optimism) to the true
  ``G(z_{+n})`` over all ``n``, at the rover-steps whose ``z_{+n}`` the run estimated
  (``Counterfactuals.plus_at``: the team GP's ``reward.plus_queries=stones`` skips those where
  stepping stones are off);
* ``diag_stone_auc``: ROC AUC of the run's shaped reward for the rover-steps where the functional
  form's Algorithm 1 returns a stepping stone (a ``D++(n)`` branch) against the rest (blank when
  there are none, or only those);
* ``diag_partners_agree``: share of rover-steps where the run's Algorithm 1 picks the same ``n``
  as the functional form's (rules without stepping stones pick 0);
* ``diag_reward_spearman``: Spearman rank correlation of the shaped reward with the functional
  form's D++ reward (blank when either is constant);
* ``diag_grad_cosine``: cosine between this iteration's policy gradient under the shaped rewards
  and under the functional form's D++ rewards (same batch, same log-probabilities; the entropy
  bonus left out), per rover, averaged over rovers.

Estimates a rule does not make (``G(z_{+n})`` for ``d``, both for ``g``) are blank. For
``method=dpp`` the diagnostics are a self-check: RMSE 0, agreement, rank correlation and cosine
1 (tested).

Shapes: B worlds, T steps, N rovers, K partners.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy import stats
from torch import Tensor

from egr_gp.shaping import Counterfactuals
from egr_gp.shaping.rules import Shaped
from egr_gp.training import metrics as M


def rmse(estimate: Tensor | None, truth: Tensor | None) -> float:
    """Root mean squared error; nan when there is no estimate."""
    if estimate is None or truth is None:
        return math.nan
    diff = estimate.double() - truth.double()
    return float(diff.square().mean().sqrt())


def _where_estimated(used: Counterfactuals, *xs: Tensor | None) -> list[Tensor | None]:
    """``xs [B, T, N, K]`` at the rover-steps whose ``z_{+n}`` ``used`` estimated
    (``Counterfactuals.plus_at``; all where None)."""
    if used.plus_at is None:
        return list(xs)
    return [None if x is None else x[used.plus_at] for x in xs]


def roc_auc(score: Tensor, positive: Tensor) -> float:
    """Area under the ROC curve of ``score`` for ``positive`` (ties count a half: the
    Mann-Whitney statistic); nan without both classes."""
    s = score.detach().reshape(-1).double().cpu().numpy()
    y = positive.detach().reshape(-1).cpu().numpy().astype(bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    ranks = stats.rankdata(s)  # average ranks for ties
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def spearman(a: Tensor, b: Tensor) -> float:
    """Spearman rank correlation; nan when either is constant."""
    x = a.detach().reshape(-1).double().cpu().numpy()
    y = b.detach().reshape(-1).double().cpu().numpy()
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    return float(stats.spearmanr(x, y).statistic)


def counterfactual_diagnostics(
    used: Counterfactuals, shaped: Shaped, true: Counterfactuals, reference: Shaped
) -> dict[str, float]:
    """All diagnostics but the gradient cosine (see the module docstring).

    Args:
        used: the counterfactuals the run's rule read.
        shaped: what the run's rule returned.
        true: the functional form's counterfactuals of the same rollouts.
        reference: Algorithm 1 on ``true`` (the functional form's D++).
    """
    g_true = true.g.unsqueeze(-1).expand_as(true.g_minus)
    partners = (
        shaped.partners if shaped.partners is not None else torch.zeros_like(reference.partners)
    )
    return {
        M.DIAG_GMINUS_RMSE: rmse(used.g_minus, true.g_minus),
        M.DIAG_GMINUS_RMSE_TRIVIAL: rmse(g_true, true.g_minus),
        M.DIAG_GPLUS_RMSE: rmse(*_where_estimated(used, used.g_plus_mean, true.g_plus)),
        M.DIAG_STONE_AUC: roc_auc(shaped.reward, reference.partners > 0),
        M.DIAG_PARTNERS_AGREE: float((partners == reference.partners).double().mean()),
        M.DIAG_REWARD_SPEARMAN: spearman(shaped.reward, reference.reward),
    }


def per_rover_cosine(grads_a: list[Tensor], grads_b: list[Tensor]) -> float:
    """Mean over rovers of the cosine between two gradients of the stacked policies (every
    parameter ``[N, ...]``, rover first); rovers with a zero gradient are left out."""
    a = torch.cat([g.reshape(g.shape[0], -1) for g in grads_a], dim=1).double()
    b = torch.cat([g.reshape(g.shape[0], -1) for g in grads_b], dim=1).double()
    norms = a.norm(dim=1) * b.norm(dim=1)
    ok = norms > 0
    if not bool(ok.any()):
        return math.nan
    return float(((a * b).sum(1)[ok] / norms[ok]).mean())
