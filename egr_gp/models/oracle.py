"""The oracle: the true system reward with counterfactual partners ("D++ with the functional
form", the paper's unrealistic upper bound).

It reads the joint state and the POIs, which no learned model may, so it does not take features:
:meth:`OracleRewardModel.counterfactuals` returns the true ``G(z_{-i})`` and ``G(z_{+n})`` of one
joint state per world, which :func:`egr_gp.shaping.algorithm1` consumes exactly as it consumes a
learned model's estimates (with std 0).

Shapes: B worlds, N = A rovers, P POIs, n partners.
"""

from __future__ import annotations

from torch import Tensor

from egr_gp import rewards


class OracleRewardModel:
    """True counterfactual system rewards from :mod:`egr_gp.rewards`."""

    has_uncertainty = False

    def __init__(self, *, min_dist: float = 1.0, score: str = "mean_closest") -> None:
        self.min_dist, self.score = min_dist, score

    def counterfactuals(
        self,
        positions: Tensor,
        pois: Tensor,
        values: Tensor,
        radius: Tensor,
        coupling: Tensor,
        max_partners: int,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """True per-step rewards of one joint state and its counterfactuals.

        Args:
            positions: ``[B, N, 2]``; pois ``[B, P, 2]``; values, radius, coupling ``[B, P]``.
            max_partners: the largest n.

        Returns:
            ``(g [B], g_minus [B, N], g_plus [B, N, n])``: ``G(z)``, ``G(z_{-i})``, ``G(z_{+n})``.
        """
        cf = rewards.counterfactual_poi_scores(
            positions,
            pois,
            values,
            radius,
            coupling,
            max_partners=max_partners,
            min_dist=self.min_dist,
            score=self.score,
        )
        return cf.base.sum(-1), cf.removed.sum(-1), cf.added.sum(-1)
