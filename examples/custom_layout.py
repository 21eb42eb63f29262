"""A layout of your own: POIs on a regular grid, registered and trained on with EGR.

egr_gp ships three layouts (``uniform``, ``concentric``, ``file``). This script adds ``grid``:
``rows x cols`` POIs ``spacing`` apart around the world's centre, each worth ``value`` and
needing ``coupling`` rovers within ``radius``, rovers starting at random. A layout is a config
dataclass (its ``kind`` names it), a draw function and a range check, registered with one call;
it is then the option ``env/layout=grid`` of the configuration::

    python examples/custom_layout.py [run directory]

The run is EGR with a sparse GP per rover (``method=egr_sparse``) on 6 rovers for 30 steps.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

from egr_gp.domain.layouts import MAX_POIS, Layout, register_layout, require
from egr_gp.training import train


@dataclass
class GridLayoutConfig:
    """POIs on a ``rows x cols`` grid centred in the world (``env.layout.<field>=...``)."""

    kind: str = "grid"
    rows: int = 2
    cols: int = 3
    spacing: float = 8.0
    value: float = 1.0
    radius: float = 4.0
    coupling: int = 2


def draw_grid(
    cfg: GridLayoutConfig,
    draws: int,
    n_rovers: int,
    world: tuple[float, float],
    generator: torch.Generator,
) -> Layout:
    """``draws`` worlds (CPU tensors, float64 positions, long couplings): the grid is fixed, the
    rover starts uniform in the world, drawn from ``generator``."""
    cols = (torch.arange(cfg.cols, dtype=torch.float64) - (cfg.cols - 1) / 2) * cfg.spacing
    rows = (torch.arange(cfg.rows, dtype=torch.float64) - (cfg.rows - 1) / 2) * cfg.spacing
    gy, gx = torch.meshgrid(rows + world[1] / 2, cols + world[0] / 2, indexing="ij")
    pois = torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)  # [P, 2], row by row
    p = pois.shape[0]
    wh = torch.tensor(world, dtype=torch.float64)
    start = wh * torch.rand(draws, n_rovers, 2, generator=generator, dtype=torch.float64)
    return Layout(
        pois.expand(draws, p, 2),
        torch.full((draws, p), cfg.value, dtype=torch.float64),
        torch.full((draws, p), cfg.radius, dtype=torch.float64),
        torch.full((draws, p), cfg.coupling, dtype=torch.long),
        start,
    )


def validate_grid(cfg: GridLayoutConfig, *, n_rovers: int, world: tuple[float, float]) -> None:
    """One line naming the first bad field (``require`` is egr_gp's own helper)."""
    require(cfg.rows >= 1 and cfg.cols >= 1, "layout.rows/cols", ">= 1", (cfg.rows, cfg.cols))
    require(cfg.rows * cfg.cols <= MAX_POIS, "layout.rows * cols", f"<= {MAX_POIS}", cfg.rows)
    require(cfg.spacing > 0, "layout.spacing", "> 0", cfg.spacing)
    width = (max(cfg.rows, cfg.cols) - 1) * cfg.spacing
    require(width <= min(world), "layout.spacing", f"small enough to fit the world {world}", width)
    require(cfg.value >= 0, "layout.value", ">= 0", cfg.value)
    require(cfg.radius > 0, "layout.radius", "> 0", cfg.radius)
    require(cfg.coupling >= 1, "layout.coupling", ">= 1", cfg.coupling)


def grid_extent(cfg: GridLayoutConfig, **_) -> tuple[int, float]:
    """``(P, V)``: the POIs and their total value (what the config checks bound sensors by)."""
    return cfg.rows * cfg.cols, cfg.rows * cfg.cols * cfg.value


register_layout(
    "grid", config=GridLayoutConfig, draw=draw_grid, validate=validate_grid, extent=grid_extent
)


def main() -> int:
    run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/custom_layout")
    overrides = [
        "experiment=none",  # the schema's world (30 x 30), with the fields below
        "env/layout=grid",
        "env.layout.coupling=2",
        "env.n_rovers=6",
        "env.episode_length=30",
        "method=egr_sparse",
        "reward.std_units=reward_scale",
        "trainer.iterations=30",
        "trainer.checkpoint_every=10",
        "trainer.posterior_maps=[]",
        "trainer.threads=1",
        "trainer.progress=false",
    ]
    start = time.perf_counter()
    rows = train(overrides, run_dir)
    seconds = time.perf_counter() - start
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())["env"]["layout"]
    lay = draw_grid(GridLayoutConfig(**saved), 1, 6, (30.0, 30.0), torch.Generator())
    first = sum(r["objective_mean"] for r in rows[:5]) / 5
    last = sum(r["objective_mean"] for r in rows[-5:]) / 5
    print(f"layout: env.layout.kind={saved['kind']} ({saved['rows']} x {saved['cols']} POIs)")
    print("POIs:", ", ".join(f"({x:g}, {y:g})" for x, y in lay.pois[0].tolist()))
    print(f"iterations: {len(rows)} in {seconds:.1f} s; run directory: {run_dir}")
    print(f"objective_mean: {first:.3f} over the first 5 iterations, {last:.3f} over the last 5")
    return 0


if __name__ == "__main__":
    sys.exit(main())
