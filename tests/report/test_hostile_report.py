"""egr-report on a sweep holding bad and unfinished runs: each is named, left out of the
statistics (so the seed counts drop), optionally kept with --allow-partial; nothing usable, no
output."""

from __future__ import annotations

import csv
import shutil

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_module

from egr_gp.report import cli as report_cli
from egr_gp.report.runs import scan_runs
from egr_gp.training import cli

TINY = [
    "experiment=none",
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "env.layout.coupling=2",
    "trainer.iterations=6",
    "trainer.batch_size=2",
    "trainer.progress=false",
    "trainer.figures=false",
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
    (runs[1] / "finished.json").unlink()  # written last: a killed run has none
    # corrupt: a cell that is not a number
    text = (runs[2] / "metrics.csv").read_text().splitlines()
    text[3] = "3,garbage" + text[3][text[3].index(",", 2) :]
    (runs[2] / "metrics.csv").write_text("\n".join(text) + "\n")
    (runs[3] / "metrics.csv").write_bytes(b"")  # empty
    (runs[4] / "eval_trajectory.pt").unlink()  # stopped before its evaluation
    (runs[4] / "finished.json").unlink()  # (and so before its finished record)
    return runs


def _final_rows(out):
    return {r["group"]: r for r in csv.DictReader(open(out / "uniform" / "final_scores.csv"))}


@pytest.mark.slow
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


@pytest.mark.slow
def test_allow_partial_keeps_unfinished_runs_with_their_row_counts(tmp_path, capsys):
    _sweep(tmp_path / "sweeps")
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "sweeps"), "--out", str(out), "--allow-partial"]) == 0
    rows = _final_rows(out)
    dpp = rows["D++ (functional form)"]
    assert dpp["seeds"] == "4"  # 0, 5 and the two unfinished ones; corrupt and empty stay out
    assert "seed 1: 2 of 6 iterations" in dpp["partial"]
    assert "unfinished runs kept" in (out / "summary.md").read_text()


@pytest.mark.slow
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


# -- each bad run named under "Skipped runs", never pooled, never a traceback -------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """One finished dpp run of 20 iterations (final window: rows 19 and 20), copied per case."""
    run = tmp_path_factory.mktemp("template") / "run"
    over = ["method=dpp", "trainer.seed=0"]
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*TINY, "trainer.iterations=20", *over])
    cli.run(cfg, run, over)
    return run


def _edit_rows(edit):
    """A damage that rewrites metrics.csv's lines (``lines[0]`` the header, ``lines[k]`` row k)."""

    def damage(d):
        lines = (d / "metrics.csv").read_text().splitlines()
        (d / "metrics.csv").write_text("\n".join(edit(lines)) + "\n")

    return damage


def _cell(row, column, value):
    """Row ``row`` with cell ``column`` set to ``value`` (objective_mean is column 1)."""

    def edit(lines):
        cells = lines[row].split(",")
        cells[column] = value
        return [*lines[:row], ",".join(cells), *lines[row + 1 :]]

    return _edit_rows(edit)


def _drop_column(column):
    return _edit_rows(lambda lines: [",".join(np.delete(ln.split(","), column)) for ln in lines])


def _config(edit):
    def damage(d):
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        (d / "config.yaml").write_text(yaml.safe_dump(edit(cfg)))

    return damage


def _set(cfg, section, key, value):
    cfg[section][key] = value
    return cfg


def _file(name, text):
    return lambda d: (d / name).write_text(text)


def _both(*damages):
    return lambda d: [damage(d) for damage in damages]


def _last_twice(lines):
    last = lines[-1].split(",")
    last[1] = "1000"
    return [*lines[:-1], ",".join(last), ",".join(last)]


BAD_RUNS = {
    "blank_final_objective": (
        _cell(20, 1, ""),
        "non-finite objective in the final window: {m} row 20 has objective_mean blank",
    ),
    "inf_in_the_final_window": (
        _cell(19, 1, "inf"),
        "non-finite objective in the final window: {m} row 19 has objective_mean inf",
    ),
    "inf_before_the_final_window": (_cell(3, 1, "-inf"), "row 3 has objective_mean -inf"),
    "row_0_three_times": (
        _both(
            _edit_rows(lambda ln: [ln[0], ln[1], ln[1], ln[1]]),
            _config(lambda c: _set(c, "trainer", "iterations", 3)),
        ),
        "corrupt {m}: iterations must be 0 .. 2, each once, in order; row 2 repeats iteration 0",
    ),
    "last_row_twice": (_edit_rows(_last_twice), "row 21 repeats iteration 19"),
    "rows_out_of_order": (
        _edit_rows(lambda ln: [*ln[:5], ln[6], ln[5], *ln[7:]]),
        "rows out of order: row 5 holds iteration 5, where 4 belongs",
    ),
    "a_row_missing": (_edit_rows(lambda ln: ln[:7] + ln[8:]), "iteration 6 is missing"),
    "truncated_last_row": (
        _edit_rows(lambda ln: [*ln[:-1], ",".join(ln[-1].split(",")[:3])]),
        "corrupt {m}: row 20 (line 21) has 3 fields, its header 10 (truncated)",
    ),
    "an_extra_field": (
        _edit_rows(lambda ln: [ln[0], ln[1] + ",7", *ln[2:]]),
        "corrupt {m}: row 1 (line 2) has 11 fields, its header 10 (extra fields)",
    ),
    "no_objective_column": (_drop_column(1), "corrupt {m}: no 'objective_mean' column"),
    "no_iteration_column": (_drop_column(0), "corrupt {m}: no 'iteration' column"),
    "a_repeated_column": (_cell(0, 2, "objective_mean"), "column 'objective_mean' repeats"),
    "config_a_list": (_file("config.yaml", "- a\n- b\n"), "config.yaml must be a mapping"),
    "config_trainer_a_number": (
        _config(lambda c: {**c, "trainer": 5}),
        "config.yaml: trainer must be a mapping, got 5",
    ),
    "config_iterations_a_word": (
        _config(lambda c: _set(c, "trainer", "iterations", "many")),
        "config.yaml: trainer.iterations must be an integer >= 1, got 'many'",
    ),
    "config_reward_kind_a_list": (
        _config(lambda c: _set(c, "reward", "kind", ["dpp"])),
        "config.yaml: reward.kind must be a string",
    ),
    "more_rows_than_iterations": (
        _config(lambda c: _set(c, "trainer", "iterations", 10)),
        "metrics.csv has 20 rows but config.yaml says trainer.iterations=10",
    ),
    "overrides_a_mapping": (
        _file("overrides.yaml", "method: dpp\n"),
        "overrides.yaml must be a list of 'key=value' strings, got a dict",
    ),
    "overrides_a_bare_word": (
        _file("overrides.yaml", "[method=dpp, dpp]\n"),
        "overrides.yaml must be a list of 'key=value' strings, got 'dpp'",
    ),
    "overrides_a_number": (
        _file("overrides.yaml", "[method=dpp, 5]\n"),
        "overrides.yaml must be a list of 'key=value' strings, got 5",
    ),
    "overrides_seed_a_word": (
        _file("overrides.yaml", "[method=dpp, trainer.seed=abc]\n"),
        "overrides.yaml: trainer.seed must be an integer, got 'abc'",
    ),
}


@pytest.mark.parametrize("case", BAD_RUNS)
def test_a_bad_run_is_skipped_with_its_reason(finished_run, tmp_path, case):
    damage, reason = BAD_RUNS[case]
    run = tmp_path / "sweep" / case
    shutil.copytree(finished_run, run)
    damage(run)
    runs, skipped = scan_runs(tmp_path / "sweep")
    assert runs == [] and [s.path for s in skipped] == [run]
    assert reason.format(m=run / "metrics.csv") in skipped[0].reason
    # allow_partial keeps unfinished runs, never bad ones
    assert scan_runs(tmp_path / "sweep", allow_partial=True)[0] == []


def test_the_report_names_every_bad_run_and_pools_only_the_good_one(finished_run, tmp_path, capsys):
    root = tmp_path / "sweeps"
    shutil.copytree(finished_run, root / "uniform" / "good")
    for case, (damage, _) in BAD_RUNS.items():
        shutil.copytree(finished_run, root / "uniform" / case)
        damage(root / "uniform" / case)
    out = tmp_path / "out"
    assert report_cli.main([str(root), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert f"1 runs ({len(BAD_RUNS)} skipped)" in captured.out
    assert "Traceback" not in captured.err
    summary = (out / "summary.md").read_text()
    skipped = summary.split("## Skipped runs")[1].split("\n## ")[0]
    assert all(f"| {root / 'uniform' / case} |" in skipped for case in BAD_RUNS)
    assert str(root / "uniform" / "good") not in skipped
    (row,) = _final_rows(out).values()
    assert row["seeds"] == "1"


def test_out_naming_a_file_is_one_line_and_exit_2(finished_run, tmp_path, capsys):
    shutil.copytree(finished_run, tmp_path / "sweeps" / "uniform" / "good")
    existing = tmp_path / "results"
    existing.write_text("keep")
    for out in (existing, existing / "below"):
        assert report_cli.main([str(tmp_path / "sweeps"), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith(f"egr-report: error: --out {out}") and "Traceback" not in err
    assert existing.read_text() == "keep" and sorted(tmp_path.iterdir()) == [
        tmp_path / "results",
        tmp_path / "sweeps",
    ]
