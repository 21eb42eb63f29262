"""``python -m paper.calibrate``: criterion 2 judged on the lower end of the bootstrap
interval (hand-made final scores just below and above the bar), the table's rows and its refusal
to duplicate one, the tuning-seed guard, bad input in one line, and one tiny end-to-end run of the
command in-process (D++, D and G trained on 2 seeds for 3 iterations) that a rerun reuses (marked
slow: it trains for about 7 s)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import numpy as np
import pytest

from paper import calibrate as C
from paper import calibration

PROG = "python -m paper.calibrate: error: "
# a world where untrained rovers score (coupling 1, large radii), trained in seconds
TINY = [
    "experiment=uniform_tight",
    "env.n_rovers=3",
    "env.episode_length=6",
    "env.layout.n_pois=3",
    "env.layout.radius_range=[4.0,6.0]",
    "env.world_width=12",
    "env.world_height=12",
    "env.layout.margin=2",
    "env.layout.coupling=1",
    "trainer.batch_size=4",
]
Z = np.array([-1.0, 1.0] * 5)  # 10 seeds, mean 0


def _bad(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        C.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1, err  # no usage block, no traceback
    assert err.startswith(PROG), err
    return err


# -- criterion 2: the margin ---------------------------------------------------------------------


def test_the_margin_is_judged_on_the_lower_end():
    assert C.CRITERION_2 == 1.5 == calibration.MIN_RATIO_LOWER_END
    assert C.margin_holds(1.5) and C.margin_holds(1.51)
    assert not C.margin_holds(1.4999) and not C.margin_holds(math.nan)


@pytest.mark.parametrize("spread, holds", [(0.15, True), (0.2, False)])
def test_a_mean_above_the_bar_passes_only_with_its_interval_above(spread, holds):
    dpp = 1.6 + spread * Z  # mean 1.6 against 1.0: above the bar in mean either way
    finals = {"dpp": dpp, "d": np.ones(10), "g": np.ones(10)}
    c2 = C.criterion_2(finals)
    assert c2["dpp_over_d"] == pytest.approx(1.6) and c2["dpp_over_g"] == pytest.approx(1.6)
    lo = c2["dpp_over_d_lo"]
    assert (1.5 < lo < 1.52) if holds else (1.47 < lo < 1.5)  # just above / just below
    assert c2["dpp_over_d_hi"] > 1.6 and c2["holds"] is holds


def test_both_ratios_must_clear_the_margin():
    finals = {"dpp": 1.6 + 0.15 * Z, "d": np.ones(10), "g": np.full(10, 1.2)}
    c2 = C.criterion_2(finals)
    assert C.margin_holds(c2["dpp_over_d_lo"]) and not C.margin_holds(c2["dpp_over_g_lo"])
    assert c2["holds"] is False
    assert c2["dpp_final"] == pytest.approx(1.6) and c2["g_final"] == pytest.approx(1.2)


def test_a_d_that_scores_nothing_gives_no_interval_and_fails():
    c2 = C.criterion_2({"dpp": np.ones(3), "d": np.zeros(3), "g": np.ones(3)})
    assert math.isnan(c2["dpp_over_d"]) and c2["holds"] is False


# -- the table ---------------------------------------------------------------------------------


def _row(candidate="a", seeds="1000-1009", verdict=True) -> dict:
    row = {k: "x" for k in C.COLUMNS}
    row |= {"experiment": "w", "candidate": candidate, "seeds": seeds, "verdict": verdict}
    return row | {"dpp_over_d": 1.23456789, "criterion_1": False}


def test_rows_are_appended_under_one_header_and_a_duplicate_is_refused(tmp_path):
    table = tmp_path / "calibration" / "w.csv"
    C.write_row(table, _row("a"), replace=False)
    C.write_row(table, _row("b"), replace=False)
    C.write_row(table, _row("a", seeds="0-9"), replace=False)  # same name, other seeds: a new row
    rows = list(csv.DictReader(table.open()))
    assert [(r["candidate"], r["seeds"]) for r in rows] == [
        ("a", "1000-1009"),
        ("b", "1000-1009"),
        ("a", "0-9"),
    ]
    assert table.read_text().count("experiment,candidate") == 1
    assert rows[0]["verdict"] == "pass" and rows[0]["criterion_1"] == "fail"
    assert rows[0]["dpp_over_d"] == "1.23457"
    before = table.read_bytes()
    with pytest.raises(C.CalibrationError, match="already holds candidate 'a' on seeds 1000-1009"):
        C.write_row(table, _row("a", verdict=False), replace=False)
    assert table.read_bytes() == before
    C.write_row(table, _row("a", verdict=False), replace=True)
    rows = list(csv.DictReader(table.open()))
    assert [r["candidate"] for r in rows] == ["a", "b", "a"]  # replaced where it stood
    assert rows[0]["verdict"] == "fail" and rows[1]["verdict"] == "pass"


def test_a_table_of_other_columns_is_refused(tmp_path, capsys):
    table = tmp_path / "t.csv"
    table.write_text("a,b\n1,2\n")
    with pytest.raises(C.CalibrationError, match="other columns"):
        C.write_row(table, _row(), replace=False)
    err = _bad(capsys, ["--name", "x", "--table", str(table), "--root", str(tmp_path), *TINY])
    assert "--table" in err and table.read_text() == "a,b\n1,2\n"


# -- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--seeds", "1009-1000", "--name", "x", *TINY], "first <= last"),
        (["--seeds", "0-9", "--name", "x", *TINY], "--reporting"),  # the tuning-seed guard
        (["--seeds", "995-1004", "--name", "x", "--reporting", *TINY], "mixes"),
        (["--seeds", "1000", "--name", "x", *TINY], "at least 2 seeds"),
        (["--seeds", "1000-1001", *TINY], "--name"),  # missing (argparse, in one line)
        (["--name", "../up", *TINY], "--name must be plain"),
        (["--name", "a b", *TINY], "--name must be plain"),
        (["--name", "x", "env.n_rovers=3"], "experiment=<name>"),
        (["--name", "x", "experiment=none"], "experiment=<name>"),
        (["--name", "x", "experiment=unifrom"], "available: "),  # unknown: the options listed
        (["--name", "x", *TINY, "trainer.iterations=5"], "use --iterations"),
        (["--name", "x", *TINY, "trainer.seed=3"], "trainer.seed is set by the calibration"),
        (["--name", "x", *TINY, "method=dpp"], "method is set by the calibration"),
        (["--name", "x", "--iterations", "0", *TINY], "--iterations must be an integer >= 1"),
        (["--name", "x", "--iterations", "ten", *TINY], "--iterations"),
        (["--name", "x", *TINY, "reward.alpha=-1"], "reward.alpha must be >= 0"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(capsys, tmp_path, argv, named):
    table = tmp_path / "t.csv"
    err = _bad(capsys, ["--root", str(tmp_path / "runs"), "--table", str(table), *argv])
    assert named in err, err
    assert not table.exists() and not (tmp_path / "runs").exists()


def test_reporting_lets_the_reporting_seeds_through_the_guard(capsys, tmp_path):
    argv = ["--seeds", "0-9", "--name", "x", "--reporting", "experiment=nope"]
    err = _bad(capsys, ["--table", str(tmp_path / "t.csv"), *argv])
    assert "experiment/nope" in err and "--reporting" not in err  # past the guard
    assert C.check_seeds(range(0, 10), reporting=True) == "reporting"
    assert C.check_seeds(range(1000, 1010), reporting=False) == "tuning"


# -- end to end (slow: the fast tests above cover the margin, the table and the guards) -----------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The command on the tiny world, seeds 1000-1001, 3 iterations: (argv, stdout, paths)."""
    tmp = tmp_path_factory.mktemp("calibrate")
    paths = {"root": tmp / "runs", "table": tmp / "calibration" / "uniform_tight.csv"}
    argv = ["--seeds", "1000-1001", "--name", "tiny", "--iterations", "3"]
    argv += ["--root", str(paths["root"]), "--table", str(paths["table"]), *TINY]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert C.main(argv) == 0
    return argv, out.getvalue(), paths


def _objective_tail(metrics_csv) -> float:
    """The mean objective of the last 10 % of rows, read by hand."""
    rows = list(csv.DictReader(metrics_csv.open()))
    tail = rows[-math.ceil(0.1 * len(rows)) :]
    return sum(float(r["objective_mean"]) for r in tail) / len(tail)


@pytest.mark.slow  # trains D++, D and G (about 7 s, once per module)
def test_the_command_trains_each_method_and_prints_its_row_as_one_json_line(tiny_run):
    _, stdout, paths = tiny_run
    assert len(stdout.strip().splitlines()) == 1
    line = json.loads(stdout)
    assert set(C.COLUMNS) <= set(line)
    assert line["experiment"] == "uniform_tight" and line["candidate"] == "tiny"
    assert line["overrides"] == " ".join(TINY[1:]) and line["seeds"] == "1000-1001"
    assert line["seed_set"] == "tuning" and line["iterations"] == 3
    for method in C.METHODS:
        for seed in (1000, 1001):
            d = paths["root"] / method / f"seed{seed}"
            config = (d / "config.yaml").read_text()
            assert f"kind: {method}\n" in config and "iterations: 3\n" in config
            assert line["finals"][method][str(seed)] == pytest.approx(
                _objective_tail(d / "metrics.csv")
            )
        assert line[f"{method}_final"] == pytest.approx(
            np.mean(list(line["finals"][method].values()))
        )
    assert line["dpp_final"] > 0
    assert line["dpp_over_d"] == pytest.approx(line["dpp_final"] / line["d_final"])
    assert line["dpp_over_g_lo"] <= line["dpp_over_g"] <= line["dpp_over_g_hi"]
    assert line["criterion_2"] == (line["dpp_over_d_lo"] >= 1.5 and line["dpp_over_g_lo"] >= 1.5)
    # criterion 1 as paper.calibration computes it
    direct = calibration.untrained_observations(
        calibration.compose_config([*TINY, "trainer.seed=1001"])
    )
    assert line["per_seed"]["1001"] == direct
    assert line["untrained_pois_worst"] == max(line["per_seed"].values()) > 0.05
    assert line["criterion_1"] is False and line["verdict"] is False  # coupling 1: not tight


@pytest.mark.slow  # trains D++, D and G (about 7 s, once per module)
def test_the_table_holds_the_printed_row(tiny_run):
    _, stdout, paths = tiny_run
    line = json.loads(stdout)
    (row,) = list(csv.DictReader(paths["table"].open()))
    assert tuple(row) == C.COLUMNS
    assert row["candidate"] == "tiny" and row["criterion_1"] == "fail" and row["verdict"] == "fail"
    for key in ("dpp_final", "dpp_over_d", "dpp_over_d_lo", "dpp_over_g_hi"):
        assert float(row[key]) == pytest.approx(line[key], rel=1e-5)
    assert row["date"] == line["date"] and "lower end" in row["criteria"]


@pytest.mark.slow  # trains D++, D and G (about 7 s, once per module)
def test_a_rerun_is_refused_without_replace_and_reuses_the_runs_with_it(tiny_run, capsys):
    argv, stdout, paths = tiny_run
    table = paths["table"].read_bytes()
    err = _bad(capsys, argv)
    assert "already holds candidate 'tiny' on seeds 1000-1001" in err
    assert paths["table"].read_bytes() == table
    finished = paths["root"] / "dpp" / "seed1000" / "finished.json"
    stamp = finished.stat().st_mtime_ns
    assert C.main([*argv, "--replace"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert finished.stat().st_mtime_ns == stamp  # resume=auto left the finished run alone
    assert again["finals"] == json.loads(stdout)["finals"]
    assert len(list(csv.DictReader(paths["table"].open()))) == 1


@pytest.mark.slow  # trains D++, D and G (about 7 s, once per module)
def test_a_root_holding_another_candidate_is_refused_before_any_rollout(tiny_run, capsys):
    argv, _, paths = tiny_run
    other = paths["table"].with_name("other.csv")
    i = argv.index("--table")
    argv = [*argv[:i], "--table", str(other), *argv[i + 2 :], "env.layout.n_pois=4"]
    argv[argv.index("tiny")] = "other"
    err = _bad(capsys, argv)
    assert "different config" in err and "seed1000" in err
    assert not other.exists()


def test_help_shows_the_uniform_tight_candidates(capsys):
    with pytest.raises(SystemExit) as stop:
        C.main(["--help"])
    text = capsys.readouterr().out
    assert stop.value.code == 0 and text.count("python -m paper.calibrate --") >= 3
    assert "'env.layout.radius_range=[1.5,3.5]'" in text and "--reporting --seeds 0-9" in text
