"""``python -m paper.stone_share``: where each stone rule puts the stepping stones on each world of
the paper, before any training: the share of rover-steps of untrained (initial) policies with
stones on, under the sensor-density rule (``reward.stones_near_pois``) and the radii rule
(``reward.stones_within_radii``), on the calibrated tight world and at every coupling of the
sweep. A rule stated in the world's own terms keeps its share where the worlds differ; a density
threshold moves with the number of POIs, their values and the world's size. Prints one JSON line
per world (``--seeds``, default 1000-1001: tuning seeds, 4 batches of 32 episodes each).
"""

from __future__ import annotations

import argparse
import json
import tempfile

import torch

from egr_gp.shaping.features import PoiSites
from egr_gp.shaping.stepping_stones import ShapingConfig, stones_on
from egr_gp.training.trainer import Trainer
from paper import configs

WORLDS = {
    "uniform_tight": ["experiment=uniform_tight"],
    **{
        f"coupling{c}": ["experiment=coupling_sweep", f"env.layout.coupling={c}"]
        for c in range(2, 10)
    },
}
RULES = {
    "sensor_1.3": ShapingConfig(stones_near_pois=1.3),
    "radii_1": ShapingConfig(stones_within_radii=1.0),
    "radii_2": ShapingConfig(stones_within_radii=2.0),
}


def shares(overrides: list[str], seeds: range, batches: int = 4) -> dict[str, float]:
    """Each rule's share of rover-steps with stones on, over ``batches`` rollouts per seed of the
    initial policies (the trainer's own rollout, no update)."""
    _, config = configs.compose(
        [
            *overrides,
            "method=dpp",
            f"trainer.seed={seeds[0]}",
            f"trainer.seed_batch={len(seeds)}",
            "trainer.progress=false",
            "trainer.posterior_maps=[]",
        ]
    )
    on = dict.fromkeys(RULES, 0.0)
    total = 0
    with tempfile.TemporaryDirectory() as out, torch.no_grad():
        trainer = Trainer(config, out)
        for _ in range(batches):
            r = trainer.rollout().rollout
            b, steps = r.g.shape
            n = r.positions.shape[-2]
            positions = r.positions[:, 1:].reshape(b * steps, n, 2)
            obs = r.obs.reshape(b * steps, n, -1)
            sites = PoiSites.from_layout(r.layout, steps)
            for name, rule in RULES.items():
                on[name] += float(stones_on(rule, positions, obs, sites).sum())
            total += b * steps * n
    return {name: round(v / total, 4) for name, v in on.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m paper.stone_share", description=__doc__.split("\n")[0]
    )
    p.add_argument("--seeds", default="1000-1001", help="first-last (tuning seeds, >= 1000)")
    p.add_argument("--batches", type=int, default=4, help="rollouts per seed")
    args = p.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    if seeds.start < 1000:
        p.error(f"--seeds must be tuning seeds (>= 1000), got {args.seeds}")
    if args.batches < 1:
        p.error(f"--batches must be >= 1, got {args.batches}")
    torch.set_num_threads(1)
    for world, overrides in WORLDS.items():
        print(json.dumps({"world": world, **shares(overrides, seeds, args.batches)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
