"""Cost of the team GP's counterfactuals per training iteration, ``reward.plus_queries=all``
against ``needed``, in one run; prints one JSON line.

The coupling sweep's largest world (coupling 9: N = 22 rovers, K = 8 partners, T = 50 steps,
B = 32 worlds of one seed): rovers scattered around the 2 POIs of radius 3.5, real sensors,
``poi_relative`` team states; the model has seen one such rollout and been fitted once (BoTorch's
priors, the team selection's). Timed: one call of the counterfactual source on a fresh rollout
(the trainer's call, ``minus`` and ``plus``), best of ``--reps``. Reported: both times, their
ratio, the share of ``z_{+n}`` that ``needed`` estimated, and the largest difference of
Algorithm 1's rewards between the two (the same up to floating-point order) with the partner
counts that differ (0). ``--quick``: B = 4, for the test suite.

Usage: ``python benchmarks/team_counterfactual_cost.py [--quick] [--reps 3]``.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from egr_gp.domain.layouts import Layout
from egr_gp.domain.sensors import rover_sensors
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel
from egr_gp.shaping.counterfactuals import Rollout
from egr_gp.shaping.features import FeatureConfig
from egr_gp.shaping.stepping_stones import ShapingConfig, algorithm1
from egr_gp.shaping.team_counterfactuals import TeamCounterfactuals

WORLD = (30.0, 30.0)
N, K, T, COUPLING, RADIUS = 22, 8, 50, 9, 3.5


def rollout(b: int, seed: int) -> Rollout:
    """B worlds of T steps: each rover wanders around one of 2 POIs (half the team each)."""
    gen = torch.Generator().manual_seed(seed)
    pois = torch.tensor([[9.0, 10.0], [21.0, 19.0]]).expand(b, 2, 2).clone()
    home = pois[:, torch.arange(N) % 2].unsqueeze(1)  # [b, 1, N, 2]
    steps = torch.randn(b, T + 1, N, 2, generator=gen).cumsum(1) * 0.6
    positions = (home + 6 * (torch.rand(b, 1, N, 2, generator=gen) - 0.5) + steps).clamp(0, 30)
    layout = Layout(
        pois,
        torch.ones(b, 2),
        torch.full((b, 2), RADIUS),
        torch.full((b, 2), COUPLING, dtype=torch.long),
        positions[:, 0],
    )
    obs = rover_sensors(positions[:, 1:], pois[:, None], torch.ones(b, 1, 2))
    # G: how many POIs have at least COUPLING rovers inside their radius (the instantaneous G)
    inside = (positions[:, 1:, :, None] - pois[:, None, None]).norm(dim=-1) <= RADIUS
    g = (inside.sum(2) >= COUPLING).sum(-1).double()
    return Rollout(positions, obs, g, layout)


def source(model: TeamGPRewardModel, plus_queries: str) -> TeamCounterfactuals:
    return TeamCounterfactuals(
        model,
        ShapingConfig(alpha=1.0),
        FeatureConfig(kind="poi_relative"),
        max_partners=K,
        world=WORLD,
        plus_queries=plus_queries,
    )


def shaped(cf, b: int):
    return algorithm1(
        cf.g.reshape(-1),
        cf.g_minus.reshape(b * T, N),
        cf.g_plus.reshape(b * T, N, K),
        cf.std.reshape(b * T, N, K),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="B = 4 worlds")
    parser.add_argument("--reps", type=int, default=3, help="timed calls per setting (best)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    b = 4 if args.quick else 32
    model = TeamGPRewardModel(1, 3, TeamGPConfig(fit_every=0, priors="botorch"))
    source(model, "all").observe(rollout(b, seed=0))
    model.fit()
    test = rollout(b, seed=1)
    out: dict = {"B": b, "N": N, "K": K, "T": T}
    results = {}
    for name in ("all", "needed"):
        src = source(model, name)
        times = []
        for _ in range(args.reps):
            t0 = time.perf_counter()
            results[name] = src(test)
            times.append(time.perf_counter() - t0)
        out[f"{name}_s"] = round(min(times), 3)
    out["all_over_needed"] = round(out["all_s"] / out["needed_s"], 2)
    out["needed_share_of_plus_queries"] = round(float(results["needed"].plus_at.double().mean()), 4)
    r_all, r_needed = shaped(results["all"], b), shaped(results["needed"], b)
    out["reward_max_abs_diff"] = float(f"{float((r_all.reward - r_needed.reward).abs().max()):.3g}")
    out["partners_differ"] = int((r_all.partners != r_needed.partners).sum())
    out["g_positive_share"] = round(float((test.g > 0).double().mean()), 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
