"""``egr-demo``: a seeded rollout of random rovers on the uniform layout.

Prints the episode objective (and D, D++ of world 0) as one JSON line and saves a PNG of the world
with the rovers' trajectories: ``make rollout``, the domain alone, without training (``make demo``
trains EGR: ``egr-train experiment=demo``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig
from egr_gp.domain.plotting import save_world_png


def run(seed: int, batch_size: int, episode_length: int, coupling: int, out: Path) -> dict:
    """Roll out uniformly random actions in ``batch_size`` copies of one seeded uniform world."""
    cfg = RoverEnvConfig(
        episode_length=episode_length, layout=UniformLayoutConfig(coupling=coupling)
    )
    env = RoverEnv(cfg, batch_size=batch_size)
    env.reset(seed=seed)
    gen = torch.Generator(device="cpu").manual_seed(seed)
    done = False
    while not done:
        actions = 2 * torch.rand(batch_size, cfg.n_rovers, 2, generator=gen, device="cpu") - 1
        done = bool(env.step(actions).done.all())
    objective = env.episode_objective()
    d = env.difference_rewards()[0]
    dpp = env.dpp_rewards()[0]
    png = save_world_png(
        out / "world.png",
        env.pois[0],
        env.values[0],
        env.radius[0],
        env.coupling[0],
        env.trajectory[0],
        world=(cfg.world_width, cfg.world_height),
        title=f"uniform layout, seed {seed}, random rovers: G = {objective[0]:.3f}",
    )
    return {
        "seed": seed,
        "worlds": batch_size,
        "episode_length": episode_length,
        "coupling": coupling,
        "objective_world0": round(float(objective[0]), 4),
        "objective_mean": round(float(objective.mean()), 4),
        "objective_max": round(float(objective.max()), 4),
        "difference_world0": [round(x, 4) for x in d.tolist()],
        "dpp_n1_world0": [round(x, 4) for x in dpp[:, 0].tolist()],
        "png": str(png),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=64, help="parallel worlds (default 64)")
    p.add_argument("--episode-length", type=int, default=50)
    p.add_argument("--coupling", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("demo_out"))
    args = p.parse_args(argv)
    try:
        summary = run(args.seed, args.batch_size, args.episode_length, args.coupling, args.out)
    except ValueError as e:
        print(f"egr-demo: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
