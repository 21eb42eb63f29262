"""Cost of one posterior map (``egr_gp.training.analysis.posterior_maps``) at the coupling sweep's
largest world; prints one JSON line.

A run with ``trainer.posterior_maps`` saves one map per seed at each requested fraction of
training (the paper profile: 0, 10, 50 and 100 %), so 40 maps for a 10-seed job. The world: N = 22
rovers, 2 POIs, K = 8 partners, every ``n = 0 .. 8`` drawn, a 31 x 31 grid (the trainer's
``map_resolution``). The models have seen 500 random points each: a sparse GP per rover over
``position_count`` (EGR as the paper writes it), one over ``poi_relative`` (the rover-local
selection's features), and the team GP over ``poi_relative``. Timed: one map per model, best of
``--reps``. ``--quick``: 6 rovers, a 7 x 7 grid, for the test suite.

Usage: ``python benchmarks/posterior_map_cost.py [--quick] [--reps 3]``.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig
from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel
from egr_gp.shaping.features import FeatureConfig
from egr_gp.training.analysis import posterior_maps


def models(n: int, points: int) -> dict[str, tuple[object, FeatureConfig]]:
    """The three models, each observed at ``points`` random states (seeded)."""
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(n, points, 3, generator=gen, dtype=torch.float64)
    y = torch.rand(n, points, generator=gen, dtype=torch.float64)
    sparse = SparseGPRewardModel(n, 3, SparseGPConfig())
    sparse.observe(x, y)
    local = SparseGPRewardModel(n, 3, SparseGPConfig())
    local.observe(x, y)
    team = TeamGPRewardModel(1, 3, TeamGPConfig())
    team.observe(torch.rand(1, points, n, 3, generator=gen, dtype=torch.float64), y[:1])
    return {
        "sparse_position_count": (sparse, FeatureConfig()),
        "sparse_poi_relative": (local, FeatureConfig(kind="poi_relative")),
        "team_poi_relative": (team, FeatureConfig(kind="poi_relative")),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="6 rovers, a 7 x 7 grid")
    parser.add_argument("--reps", type=int, default=3, help="best of this many maps per model")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    n, k, res = (6, 3, 7) if args.quick else (22, 8, 31)
    env = RoverEnv(RoverEnvConfig(n_rovers=n, layout=UniformLayoutConfig(n_pois=2)), batch_size=1)
    env.reset(seed=0)
    out = {"rovers": n, "partners": k, "resolution": res}
    for name, (model, features) in models(n, 100 if args.quick else 500).items():
        best = float("inf")
        for _ in range(args.reps):
            start = time.perf_counter()
            maps = posterior_maps(model, env, features, k, k, res)
            best = min(best, time.perf_counter() - start)
        assert torch.isfinite(maps.std).all()
        out[f"{name}_s"] = round(best, 4)
        out[f"{name}_per_10_seed_job_s"] = round(40 * out[f"{name}_s"], 2)  # 4 fractions x 10
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
