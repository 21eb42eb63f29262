"""A feature map of your own: polar coordinates around the world's centre plus a rover count.

A reward model sees each rover through a feature map, which also says how removing the rover
(``z_{-i}``) and adding ``n`` partners at its place (``z_{+n}``) change its input. This script
adds ``polar_count`` (D = 4): the rover's distance from the world's centre (over the half
diagonal), its direction as ``(cos + 1) / 2`` and ``(sin + 1) / 2``, and the number of rovers
within ``reward.features.count_radius`` over ``N + K``. Only the count changes under the
counterfactuals (``k - 1`` for ``z_{-i}``, ``k + n`` for ``z_{+n}``), so the map derives from
egr_gp's :class:`~egr_gp.shaping.features.CountFeatureMap`, which builds every counterfactual
(and the team states) from a membership matrix and an encoding of counts. It is registered with
one decorator and selected by a registered method::

    python examples/custom_feature_map.py [run directory]

The run is EGR with a sparse GP per rover over these features on the concentric rings, a world
whose value depends on the distance from the centre.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import torch
from torch import Tensor

from egr_gp.shaping.features import CountFeatureMap, register_feature_map
from egr_gp.training import register_method, train


@register_feature_map("polar_count")
class PolarCount(CountFeatureMap):
    """``[r / r_max, (cos t + 1) / 2, (sin t + 1) / 2, k / (N + K)]`` per rover."""

    dim = 4
    positive = ("count_radius",)  # FeatureConfig fields this map needs > 0

    def _parts(self, positions: Tensor, sites, max_partners: int):
        """``(member [..., N, N], context)``: who counts in whose count, and the fixed part."""
        member = (torch.cdist(positions, positions) < self.config.count_radius).to(positions)
        centre = torch.tensor(self.world, dtype=positions.dtype, device=positions.device) / 2
        rel = positions - centre
        angle = torch.atan2(rel[..., 1], rel[..., 0])
        radius = rel.norm(dim=-1) / math.hypot(*centre.tolist())
        fixed = torch.stack([radius, (angle.cos() + 1) / 2, (angle.sin() + 1) / 2], dim=-1)
        return member, (fixed, positions.shape[-2] + max_partners)

    def _encode(self, ctx, count: Tensor) -> Tensor:
        """Features ``[..., E, N, 4]`` from counts ``[..., E, N]``."""
        fixed, denominator = ctx
        return torch.cat([self._over(fixed, count), (count / denominator).unsqueeze(-1)], dim=-1)


register_method("egr_polar", reward="egr", model="sparse", features="polar_count")


def main() -> int:
    run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/custom_feature_map")
    overrides = [
        "experiment=concentric",
        "method=egr_polar",
        "env.n_rovers=6",
        "reward.features.count_radius=4.0",
        "trainer.iterations=30",
        "trainer.checkpoint_every=10",
        "trainer.posterior_maps=[]",
        "trainer.threads=1",
        "trainer.progress=false",
    ]
    start = time.perf_counter()
    rows = train(overrides, run_dir)
    seconds = time.perf_counter() - start
    # the map at two rovers 3 apart on the inner ring's radius, counted together
    fmap = PolarCount(world=(30.0, 30.0))
    x, x_minus, x_plus = fmap(torch.tensor([[[21.0, 15.0], [21.0, 18.0]]]), None, 2)
    first = sum(r["objective_mean"] for r in rows[:5]) / 5
    last = sum(r["objective_mean"] for r in rows[-5:]) / 5
    print(
        "features of rover 0, z / z_-i / z_+1:",
        *(f"{v:.3f}" for v in x[0, 0].tolist()),
        "/",
        f"{x_minus[0, 0, 3]:.3f} / {x_plus[0, 0, 0, 3]:.3f} (count feature)",
    )
    print(f"features: reward.features.kind=polar_count (D = {PolarCount.dim}), method=egr_polar")
    print(f"iterations: {len(rows)} in {seconds:.1f} s; run directory: {run_dir}")
    print(f"objective_mean: {first:.3f} over the first 5 iterations, {last:.3f} over the last 5")
    return 0


if __name__ == "__main__":
    sys.exit(main())
