"""egr-report on a sweep holding bad and unfinished runs: each is named, left out of the
statistics (so the seed counts drop), optionally kept with --allow-partial; nothing usable, no
output."""

from __future__ import annotations

import csv
import shutil

import yaml
from hydra import compose, initialize_config_module

from egr_gp.report import cli as report_cli
from egr_gp.training import cli

TINY = [
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "env.layout.coupling=2",
    "trainer.iterations=6",
    "trainer.batch_size=2",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
]


def _sweep(root):
    """Six dpp runs (seeds 0-5) and one g run; then damage four of the dpp runs."""
    for method, seed in [("dpp", s) for s in range(6)] + [("g", 0)]:
        over = [f"method={method}", f"trainer.seed={seed}"]
        with initialize_config_module("egr_gp.conf", version_base="1.3"):
            cfg = compose("config", overrides=[*TINY, *over])
        cli.run(cfg, root / "uniform" / f"{method}_{seed}", over)
    runs = {s: root / "uniform" / f"dpp_{s}" for s in range(6)}
    # unfinished: the header and the first 2 of 6 rows (a killed run)
    lines = (runs[1] / "metrics.csv").read_text().splitlines()
    (runs[1] / "metrics.csv").write_text("\n".join(lines[:3]) + "\n")
    # corrupt: a cell that is not a number
    text = (runs[2] / "metrics.csv").read_text().splitlines()
    text[3] = "3,garbage" + text[3][text[3].index(",", 2) :]
    (runs[2] / "metrics.csv").write_text("\n".join(text) + "\n")
    (runs[3] / "metrics.csv").write_bytes(b"")  # empty
    (runs[4] / "eval_trajectory.pt").unlink()  # stopped before its evaluation
    return runs


def _final_rows(out):
    return {r["group"]: r for r in csv.DictReader(open(out / "uniform" / "final_scores.csv"))}


def test_bad_and_unfinished_runs_are_named_and_left_out(tmp_path, capsys):
    runs = _sweep(tmp_path / "sweeps")
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "sweeps"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"skipped {runs[1]}: unfinished: 2 of 6 iterations" in err
    assert f"skipped {runs[2]}: corrupt {runs[2] / 'metrics.csv'}: row 3" in err
    assert f"skipped {runs[3]}: empty {runs[3] / 'metrics.csv'}" in err
    assert f"skipped {runs[4]}: unfinished: 6 iterations but no eval_trajectory.pt" in err
    rows = _final_rows(out)
    assert rows["D++ (functional form)"]["seeds"] == "2"  # seeds 0 and 5 only
    summary = (out / "summary.md").read_text()
    assert "## Skipped runs" in summary and all(str(runs[s]) in summary for s in (1, 2, 3, 4))
    # the D++ final score is that of seeds 0 and 5 alone
    finals = []
    for s in (0, 5):
        last = list(csv.DictReader(open(runs[s] / "metrics.csv")))[-1]
        finals.append(float(last["objective_mean"]))
    assert abs(float(rows["D++ (functional form)"]["final_mean"]) - sum(finals) / 2) < 1e-3


def test_allow_partial_keeps_unfinished_runs_with_their_row_counts(tmp_path, capsys):
    _sweep(tmp_path / "sweeps")
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "sweeps"), "--out", str(out), "--allow-partial"]) == 0
    rows = _final_rows(out)
    dpp = rows["D++ (functional form)"]
    assert dpp["seeds"] == "4"  # 0, 5 and the two unfinished ones; corrupt and empty stay out
    assert "seed 1: 2 of 6 iterations" in dpp["partial"]
    assert "unfinished runs kept" in (out / "summary.md").read_text()


def test_nothing_usable_is_exit_2_and_writes_nothing(tmp_path, capsys):
    runs = _sweep(tmp_path / "sweeps")
    for s in (0, 5):
        shutil.rmtree(runs[s])
    shutil.rmtree(tmp_path / "sweeps" / "uniform" / "g_0")
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "sweeps"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no usable runs" in err and "4 skipped" in err
    assert not out.exists()


def test_the_report_reads_the_runs_own_overrides(tmp_path):
    """egr-train records the overrides of an accepted run; a later refused job that rewrote
    Hydra's .hydra/overrides.yaml does not regroup it."""
    run = tmp_path / "s" / "x"
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cli.run(compose("config", overrides=[*TINY, "method=dpp"]), run, ["method=dpp"])
    (run / ".hydra").mkdir()
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["method=g"]))
    from egr_gp.report import find_runs

    (found,) = find_runs(tmp_path / "s")
    assert found.method == "dpp"
