"""Every method's metric rows on a small world, as the code computed them when the golden files
were written (``tests/training/data/golden/<case>.csv``): the regression check that a change
meant to make training faster leaves its results as they were, to the bit (``wall_time`` aside).

A case is a method with the settings the paper profile runs it with (the seed axis, stones near
POIs, ``reward.plus_queries=needed``, diagnostics), 6 iterations so that the first refit (after
5 observe calls) and the iteration after it are in the rows. A change that alters the float order
of a case on purpose rewrites its file (``python tests/training/golden.py --write [CASE ...]``)
and says so in its commit.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "data" / "golden"
WORLD = [
    "experiment=uniform",
    "env.n_rovers=6",
    "env.layout.n_pois=4",
    "env.layout.coupling=2",
    "env.world_width=10",
    "env.world_height=10",
    "env.episode_length=8",
    "trainer.batch_size=4",
    "trainer.iterations=6",
    "trainer.seed=3",
    "trainer.seed_batch=2",
    "trainer.threads=1",
    "trainer.posterior_maps=[]",
    "trainer.figures=false",
]
NEAR = ["reward.stones_near_pois=0.5"]
NEEDED = ["reward.plus_queries=needed", "trainer.diagnostics=false"]
DIAG = ["trainer.diagnostics=true"]
CASES = {
    "g": ["method=g"],
    "d": ["method=d"],
    "dpp": ["method=dpp", *DIAG],
    "nn": ["method=nn", *DIAG],
    "nn_needed": ["method=nn", *NEEDED],
    "egr_sparse": ["method=egr_sparse", *DIAG],
    "egr_sparse_needed": ["method=egr_sparse", *NEEDED],
    "egr_exact": ["method=egr_exact", "model.capacity=64"],
    "egr_local_eq4": ["method=egr_local_eq4", *NEAR, *DIAG],
    "egr_local_eq4_needed": ["method=egr_local_eq4", *NEAR, *NEEDED],
    "egr_team_botorch": ["method=egr_team_botorch", *NEAR, *DIAG],
    "egr_team_botorch_needed": ["method=egr_team_botorch", *NEEDED],
    "egr_team_botorch_near_needed": ["method=egr_team_botorch", *NEAR, *NEEDED],
    # small query blocks: the team model's queries split inside a block of world-steps
    "egr_team_botorch_chunked": ["method=egr_team_botorch", "model.query_chunk=40", *DIAG],
    "egr_team_botorch_chunked_needed": [
        "method=egr_team_botorch",
        "model.query_chunk=40",
        *NEAR,
        *NEEDED,
    ],
    "egr_sparse_chunked_needed": ["method=egr_sparse", "model.query_chunk=40", *NEEDED],
}


def run_case(name: str, extra: list[str] = ()) -> dict[str, list[dict[str, str]]]:
    """Each seed's metric rows of case ``name`` (``seed<k>`` -> rows of strings, no wall time),
    with ``extra`` overrides after the case's."""
    import torch

    from egr_gp.training.api import compose_config
    from egr_gp.training.trainer import Trainer

    torch.set_num_threads(1)
    config = compose_config([*WORLD, *CASES[name], *extra])
    with tempfile.TemporaryDirectory() as out:
        Trainer(config, out).run()
        return {
            d.name: [
                {k: v for k, v in row.items() if k != "wall_time"}
                for row in csv.DictReader((d / "metrics.csv").open())
            ]
            for d in sorted(Path(out).glob("seed*"))
        }


def read_golden(name: str) -> dict[str, list[dict[str, str]]]:
    rows: dict[str, list[dict[str, str]]] = {}
    with (GOLDEN / f"{name}.csv").open() as f:
        for row in csv.DictReader(f):
            rows.setdefault(row.pop("seed"), []).append(row)
    return rows


def write_golden(name: str) -> Path:
    runs = run_case(name)
    fields = ["seed", *next(iter(runs.values()))[0]]
    path = GOLDEN / f"{name}.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for seed, rows in runs.items():
            for row in rows:
                w.writerow({"seed": seed, **row})
    return path


def main() -> None:
    p = argparse.ArgumentParser(description="write the golden metric rows")
    p.add_argument("--write", action="store_true", help="(re)write the files")
    p.add_argument("cases", nargs="*", help=f"default: all of {list(CASES)}")
    args = p.parse_args()
    if not args.write:
        p.error("pass --write to rewrite the golden files")
    for name in args.cases or CASES:
        print(write_golden(name), file=sys.stderr)


if __name__ == "__main__":
    main()
