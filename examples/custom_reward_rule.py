"""A reward rule of your own: the difference reward with the team's residual shared out.

A reward rule turns the counterfactuals of a step (``G(z)``, ``G(z_{-i})``, ``G(z_{+n})``) into
each rover's reward. This script adds ``d_balanced``: ``r_i = D_i + (G - sum_j D_j) / N`` with
``D_i = G(z) - G(z_{-i})``, so that the rovers' rewards sum to G at every step while each keeps
its own contribution. It reads the true counterfactuals (the functional form, like ``d`` and
``dpp``) and needs no model; registered with one call and selected by a method::

    python examples/custom_reward_rule.py [run directory]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from egr_gp.shaping import RewardRule, register_reward_rule
from egr_gp.shaping.counterfactuals import Counterfactuals
from egr_gp.shaping.rules import Shaped
from egr_gp.training import register_method, train


def balanced_difference(cf: Counterfactuals, n_rovers: int, threshold: float) -> Shaped:
    """``[B, T]`` G and ``[B, T, N]`` G(z_{-i}) -> ``[B, T, N]`` rewards summing to G."""
    d = cf.g.unsqueeze(-1) - cf.g_minus
    reward = d + (cf.g - d.sum(-1)).unsqueeze(-1) / n_rovers
    return Shaped(reward.float(), None, {})


register_reward_rule(
    "d_balanced", RewardRule("true", minus=True, plus=False, shape=balanced_difference)
)
register_method("d_balanced", reward="d_balanced")


def main() -> int:
    run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/custom_reward_rule")
    overrides = [
        "experiment=demo",
        "method=d_balanced",
        "trainer.iterations=30",
        "trainer.checkpoint_every=10",
        "trainer.threads=1",
        "trainer.progress=false",
    ]
    start = time.perf_counter()
    rows = train(overrides, run_dir)
    seconds = time.perf_counter() - start
    first = sum(r["objective_mean"] for r in rows[:5]) / 5
    last = sum(r["objective_mean"] for r in rows[-5:]) / 5
    print("reward: reward.kind=d_balanced (method=d_balanced, the functional form, no model)")
    print(f"iterations: {len(rows)} in {seconds:.1f} s; run directory: {run_dir}")
    print(f"objective_mean: {first:.3f} over the first 5 iterations, {last:.3f} over the last 5")
    return 0


if __name__ == "__main__":
    sys.exit(main())
