"""The seed axis: S seeds in one process give each seed the results of its separate run, in a
run directory of its own that resumes, reports and checkpoints like a separate run's."""

from __future__ import annotations

import csv
import math

import pytest
import torch
from hydra import compose, initialize_config_module

from egr_gp.report.runs import group_runs, scan_runs
from egr_gp.training import cli

TINY = [
    "experiment=none",
    "env.n_rovers=3",
    "env.episode_length=6",
    "env.layout.n_pois=3",
    "env.layout.radius_range=[4.0,6.0]",
    "env.world_width=12",
    "env.world_height=12",
    "trainer.iterations=4",
    "trainer.batch_size=4",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.posterior_maps=[]",
    "trainer.threads=1",
    "trainer.diagnostics=true",
]
# what the batched arithmetic cannot keep to the bit (within 1e-6: float32 gradients): the
# diagnostics' second backward pass (the reference gradient; MKL's results depend on the
# buffers' alignment) and means over the models' strided outputs; every other column, the
# training itself, is equal to the bit
METRIC_TOLERANCE = {"diag_grad_cosine", "diag_gminus_rmse", "diag_gplus_rmse", "posterior_std_mean"}


def _compose(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def _assert_same_run(batched, separate):
    rows_b, rows_s = _metrics(batched), _metrics(separate)
    assert len(rows_b) == len(rows_s) == 4
    for rb, rs in zip(rows_b, rows_s, strict=True):
        assert rb.keys() == rs.keys()
        for key in rb:
            if key in METRIC_TOLERANCE and rb[key] and rs[key]:
                assert math.isclose(float(rb[key]), float(rs[key]), rel_tol=1e-6), key
            else:
                assert rb[key] == rs[key], (key, rb[key], rs[key])
    eval_b = torch.load(batched / "eval_trajectory.pt", weights_only=True)
    eval_s = torch.load(separate / "eval_trajectory.pt", weights_only=True)
    assert torch.equal(eval_b["trajectory"], eval_s["trajectory"])
    state_b = torch.load(batched / "checkpoints" / "last.pt", weights_only=True)
    state_s = torch.load(separate / "checkpoints" / "last.pt", weights_only=True)
    for name, value in state_s["policy"].items():
        assert torch.equal(state_b["policy"][name], value), name
    assert state_b["config"] == state_s["config"]


@pytest.mark.parametrize("method", ["dpp", "d", "egr_sparse", "nn", "egr_exact"])
def test_batched_seeds_train_as_their_separate_runs(tmp_path, method):
    args = [*TINY, f"method={method}", *(["model.fit_every=2"] if "egr" in method else [])]
    cli.run(_compose([*args, "trainer.seed=5", "trainer.seed_batch=3"]), tmp_path / "batch")
    for seed in (5, 6, 7):
        cli.run(_compose([*args, f"trainer.seed={seed}"]), tmp_path / f"alone{seed}")
        _assert_same_run(tmp_path / "batch" / f"seed{seed}", tmp_path / f"alone{seed}")


def test_a_batch_resumes_and_so_does_each_seed_on_its_own(tmp_path):
    args = [*TINY, "method=egr_sparse", "model.fit_every=2", "trainer.checkpoint_every=1"]
    batch = [*args, "trainer.seed=1", "trainer.seed_batch=2"]
    cli.run(_compose(batch), tmp_path / "whole")
    cli.run(_compose([*batch, "trainer.iterations=2"]), tmp_path / "parts")  # interrupted at 2
    for run in (tmp_path / "parts" / "seed1", tmp_path / "parts" / "seed2"):
        (run / "finished.json").unlink()
    # seed 2 continues alone (its directory is a run of its own), then the batch finishes seed 1
    cli.run(_compose([*args, "trainer.seed=2", f"resume={tmp_path / 'parts' / 'seed2'}"]), "x")
    cli.run(_compose([*batch, "resume=auto"]), tmp_path / "parts")
    for seed in (1, 2):
        _assert_same_run(tmp_path / "parts" / f"seed{seed}", tmp_path / "whole" / f"seed{seed}")


def test_a_finished_batch_is_left_alone_and_a_new_length_continues_it(tmp_path):
    batch = [*TINY, "method=dpp", "trainer.seed=0", "trainer.seed_batch=2"]
    cli.run(_compose(batch), tmp_path)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    cli.run(_compose([*batch, "resume=auto"]), tmp_path)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    rows = cli.run(_compose([*batch, "trainer.iterations=6", "resume=auto"]), tmp_path)
    assert [r["iteration"] for r in rows] == list(range(6))
    assert len(_metrics(tmp_path / "seed1")) == 6


def test_the_report_reads_batched_seeds_as_separate_runs(tmp_path):
    sweep = tmp_path / "sweep"
    for k, method in enumerate(("dpp", "g")):
        over = [*TINY, f"method={method}", "trainer.seed=0", "trainer.seed_batch=2"]
        cli.run(_compose(over), sweep / f"{k}_{method}_seed0", over)
    runs, skipped = scan_runs(tmp_path)
    assert skipped == [] and len(runs) == 4
    assert sorted(r.seed for r in runs) == [0, 0, 1, 1]
    assert all("trainer.seed_batch" not in r.overrides for r in runs)
    (facets,) = group_runs(runs).values()
    assert sorted(len(v) for v in facets.values()) == [2, 2]  # g and dpp, two seeds each


def test_seed_batch_is_checked_and_named(tmp_path):
    with pytest.raises(ValueError, match="trainer.seed_batch must be >= 1, got 0"):
        cli.run(_compose([*TINY, "trainer.seed_batch=0"]), tmp_path)
    assert list(tmp_path.iterdir()) == []
