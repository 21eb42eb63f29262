"""A job of the paper profile at its own size keeps the profile's metric rows to the bit.

The golden rows (``tests/training/golden.py``) are tiny worlds; a product whose rounding depends
on its width or batch (the sparse GP's mean through agent blocks did, at some hundreds of
queries) passes them. This job is the rings' eq. 4 near job of ``--profile paper``, seeds 0 and 1
of its seed axis, 40 iterations: ``data/concentric_eq4_near_rows.csv`` holds the first 40 rows of
those seeds as the profile's run of 2026-12-21 wrote them (every column but ``wall_time``).
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parent / "data" / "concentric_eq4_near_rows.csv"
JOB = [
    "trainer.threads=1",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.diagnostics=true",
    "experiment=concentric",
    "method=egr_local_eq4_near",
    "trainer.diagnostics_plus=queried",
    "reward.plus_queries=needed",
    "trainer.seed=0",
    "trainer.seed_batch=2",
    "trainer.iterations=40",
]


@pytest.mark.slow
def test_the_rings_eq4_near_job_keeps_the_profiles_rows(tmp_path):
    import torch

    from egr_gp.training.api import train
    from paper.configs import PAPER_CONF

    torch.set_num_threads(1)
    train(JOB, tmp_path, config_dirs=[PAPER_CONF])
    want: dict[str, list[dict[str, str]]] = {}
    with DATA.open() as f:
        for row in csv.DictReader(f):
            want.setdefault(row.pop("seed"), []).append(row)
    for seed, rows in want.items():
        with (tmp_path / f"seed{seed}" / "metrics.csv").open() as f:
            got = list(csv.DictReader(f))
        assert len(got) == len(rows)
        for g, w in zip(got, rows, strict=True):
            differ = {k: (g.get(k), v) for k, v in w.items() if g.get(k) != v}
            assert not differ, f"seed {seed} iteration {w['iteration']}: {differ}"
