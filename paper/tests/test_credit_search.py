"""``python -m paper.credit_search``: the protocol's constants, the goal judged on the
conservative end of each interval (hand-made rows whose mean clears a bar and whose interval does
not), the selection rule, the scores from hand-made runs, the table and its refusal to duplicate a
row, the tuning-seed guard and bad input in one line, a failed candidate kept as a row (training
replaced by a stub), and one tiny end-to-end run of two candidates in-process (marked slow)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from egr_gp.report.runs import Run
from egr_gp.report.stats import mean_ci, ratio_ci
from egr_gp.training import metrics as M
from paper import configs
from paper import credit_search as S

PROG = "python -m paper.credit_search: error: "
# a world where untrained rovers score (coupling 1, large radii), trained in seconds
TINY = [
    "env.n_rovers=3",
    "env.episode_length=6",
    "env.layout.n_pois=3",
    "env.layout.radius_range=[4.0,6.0]",
    "env.world_width=12",
    "env.world_height=12",
    "env.layout.margin=2",
    "env.layout.coupling=1",
    "trainer.batch_size=4",
    "trainer.figures=false",
]
# interval ends that meet every goal criterion
GOOD = {
    "gminus_excess": -0.3,
    "gminus_excess_lo": -0.5,
    "gminus_excess_hi": -0.1,
    "spearman": 0.75,
    "spearman_lo": 0.65,
    "spearman_hi": 0.85,
    "cosine": 0.65,
    "cosine_lo": 0.55,
    "cosine_hi": 0.75,
    "ratio": 0.85,
    "ratio_lo": 0.75,
    "ratio_hi": 0.95,
}


def _row(name="egr_team", family="team", **cells) -> dict:
    """A table row as the CSV gives it back (strings), the GOOD numbers unless overridden."""
    row = {k: "x" for k in S.COLUMNS} | {k: str(v) for k, v in GOOD.items()}
    row |= {"world": S.WORLD, "candidate": name, "family": family, "seeds": "1000-1009"}
    row |= {"protocol": "pass", "status": "ok"}
    return row | {k: str(v) for k, v in cells.items()}


def _bad(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        S.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1, err  # no usage block, no traceback
    assert err.startswith(PROG), err
    return err


# -- the protocol --------------------------------------------------------------------------------


def test_the_protocol_is_the_one_written_before_the_runs():
    assert S.WORLD == "uniform_tight" and S.TUNING_SEEDS == range(1000, 1010)
    assert (S.MIN_SPEARMAN, S.MIN_COSINE, S.MIN_SCORE_RATIO) == (0.6, 0.5, 0.7)
    assert (S.MAX_GMINUS_EXCESS, S.STRETCH_COSINE, S.STRETCH_SCORE_RATIO) == (0.0, 0.8, 0.9)
    assert S.CANDIDATES["egr_paper"] == ("reference", ("method=egr_sparse",))
    assert S.CANDIDATES["nn"][1] == ("method=nn",)
    families = {n: f for n, (f, _) in S.CANDIDATES.items()}
    assert {n for n, f in families.items() if f == "rover_local"} >= {
        "egr_local",
        "egr_sparse_cap3",
    }
    team = {" ".join(o) for f, o in S.CANDIDATES.values() if f == "team"}
    assert team == {
        "method=egr_team",
        "method=egr_team reward.anchored=false",
        "method=egr_team model.priors=botorch",
        "method=egr_team model.priors=gamma",
        # the partner side (2026-12-20)
        "method=egr_team model.priors=botorch reward.kind=d_team",
        "method=egr_team model.priors=botorch reward.std_transform=normalize",
        "method=egr_team model.priors=botorch reward.stones_near_pois=0 "
        "reward.stones_within_radii=1",
        "method=egr_team model.priors=botorch reward.stones_near_pois=0 "
        "reward.stones_within_radii=2",
        "method=egr_team model.priors=botorch reward.features.kind=poi_occupancy",
    }
    assert set(families.values()) <= set(S.FAMILIES)
    assert "lower end" in S.CRITERIA and "upper end" in S.CRITERIA


def test_every_candidate_composes_to_its_model_with_the_diagnostics_on():
    seen, priors = {}, {}
    for name, (_, own) in S.CANDIDATES.items():
        _, config = configs.compose(S.train_overrides(own, [], S.TUNING_SEEDS, 300, True))
        assert config.trainer.diagnostics and config.trainer.seed_batch == 10
        assert config.env.layout.radius_range == [1.5, 3.5]  # round 3's world, the search's
        model = config.model.kind if config.model is not None else None  # nn: no model
        seen[name] = (config.reward.kind, model, config.reward.features.kind)
        priors[name] = (getattr(config.model, "priors", None), config.reward.estimated_g)
    assert seen["egr_paper"] == ("egr", "sparse", "position_count")
    assert seen["egr_local"] == ("egr", "sparse", "poi_relative")
    assert seen["egr_team_gamma"] == ("egr_team", "team", "poi_relative")
    assert seen["nn"][:2] == ("nn", None)
    assert priors["egr_local_gamma"] == ("gamma", False)
    assert priors["egr_local_botorch"] == ("botorch", False)
    assert priors["egr_local_eq4"] == ("none", True) and priors["egr_local"] == ("none", False)
    assert seen["egr_local_eq4"] == seen["egr_local_gamma"] == seen["egr_local"]


# -- the goal, on the conservative end -------------------------------------------------------------


def test_a_row_of_good_intervals_meets_the_goal_but_not_the_stretch():
    verdict = S.judge(_row())
    assert verdict == {
        "gminus_better": True,
        "spearman_ok": True,
        "cosine_ok": True,
        "score_ok": True,
        "met": 4,
        "goal": True,
        "stretch": False,
    }
    assert S.judge(_row(cosine_lo=0.8, ratio_lo=0.9))["stretch"] is True
    assert S.judge(_row(cosine_lo=0.79, ratio_lo=0.95))["stretch"] is False
    assert S.judge(_row(cosine_lo=0.85, ratio_lo=0.89))["stretch"] is False


@pytest.mark.parametrize(
    "criterion, cells",
    [  # each: the mean clears the bar, the conservative end of the interval does not
        ("gminus_better", {"gminus_excess": -0.2, "gminus_excess_hi": 0.01}),
        ("gminus_better", {"gminus_excess": -0.2, "gminus_excess_hi": 0.0}),  # strictly below
        ("spearman_ok", {"spearman": 0.7, "spearman_lo": 0.59}),
        ("cosine_ok", {"cosine": 0.9, "cosine_lo": 0.49}),
        ("score_ok", {"ratio": 0.95, "ratio_lo": 0.69}),
        ("cosine_ok", {"cosine": 0.9, "cosine_lo": "nan"}),  # no interval: fails
    ],
)
def test_a_mean_above_the_bar_does_not_count_without_its_interval(criterion, cells):
    verdict = S.judge(_row(**cells))
    assert verdict[criterion] is False and verdict["met"] == 3 and verdict["goal"] is False
    assert S.judge(_row())[criterion] is True  # the same row with GOOD ends passes


def test_the_bars_are_inclusive_on_the_lower_ends():
    verdict = S.judge(_row(spearman_lo=0.6, cosine_lo=0.5, ratio_lo=0.7))
    assert verdict["met"] == 4


# -- the selection rule ----------------------------------------------------------------------------


def test_the_candidate_meeting_more_criteria_wins_over_one_with_better_means():
    shiny = _row("egr_team", cosine=0.95, cosine_lo=0.45, ratio=1.2, ratio_hi=1.5)  # 3 met
    plain = _row("egr_team_gamma", cosine=0.52, cosine_lo=0.5, ratio=0.72, ratio_lo=0.7)  # 4
    assert S.select([shiny, plain]) == {"rover_local": None, "team": "egr_team_gamma"}


def test_ties_go_to_the_cosines_lower_end_then_the_ratios_then_the_order():
    a = _row("egr_team", cosine_lo=0.6, ratio_lo=0.8)
    b = _row("egr_team_botorch", cosine_lo=0.7, ratio_lo=0.71)
    assert S.select([a, b])["team"] == "egr_team_botorch"
    c = _row("egr_team_gamma", cosine_lo=0.7, ratio_lo=0.75)
    assert S.select([a, b, c])["team"] == "egr_team_gamma"
    d = _row("egr_team_unanchored", cosine_lo=0.7, ratio_lo=0.75)  # level with c: listed first
    assert S.select([c, d])["team"] == S.select([d, c])["team"] == "egr_team_unanchored"
    weak = _row("egr_team", spearman_lo=0.1, cosine_lo="nan", gminus_excess_hi=1)  # 1 met
    assert S.select([weak])["team"] == "egr_team"  # the best of what there is


def test_only_protocol_rows_that_trained_compete_and_each_family_picks_its_own():
    local = _row("egr_local", "rover_local", met=0)  # the stored verdict is not read
    failed = _row("egr_sparse_cap3", "rover_local", status="failed: RuntimeError: x", cosine_lo=1)
    short = _row("egr_team", cosine_lo=0.9, protocol="fail")  # e.g. fewer iterations
    team = _row("egr_team_gamma", cosine_lo=0.2)
    paper = _row("egr_paper", "reference", cosine_lo=0.99)
    nn = _row("nn", "baseline", cosine_lo=0.99)
    picked = S.select([local, failed, short, team, paper, nn])
    assert picked == {"rover_local": "egr_local", "team": "egr_team_gamma"}
    assert S.select([failed, short, paper, nn]) == {"rover_local": None, "team": None}
    assert S.ALWAYS_REPORTED == ("egr_paper", "nn")


# -- the scores from runs --------------------------------------------------------------------------


def _run(seed: int, objective, **diag) -> Run:
    n = len(objective)
    metrics = {M.ITERATION: np.arange(n, dtype=float), M.OBJECTIVE: np.asarray(objective, float)}
    metrics |= {k: np.asarray(v, float) for k, v in diag.items()}
    return Run(Path(f"seed{seed}"), "s", {"trainer.seed": str(seed)}, metrics)


def _diag(rmse, trivial, spearman, cosine) -> dict:
    return {
        M.DIAG_GMINUS_RMSE: rmse,
        M.DIAG_GMINUS_RMSE_TRIVIAL: trivial,
        M.DIAG_REWARD_SPEARMAN: spearman,
        M.DIAG_GRAD_COSINE: cosine,
    }


def test_scores_take_the_final_window_and_the_diagnostics_over_all_of_training():
    # 10 iterations: the final window is the last row; diagnostics average every row (blanks out)
    ten = np.zeros(10)
    runs = [
        _run(1000, [*ten[:9], 2.0], **_diag([1.0] * 10, [0.5] * 10, [0.2] * 9 + [1.0], ten)),
        _run(1001, [*ten[:9], 4.0], **_diag([3.0] * 10, [0.5] * 10, [np.nan] * 9 + [0.4], ten)),
        _run(1002, [*ten[:9], 6.0], **_diag([2.0] * 10, [1.0] * 10, [0.6] * 10, ten + 0.5)),
    ]
    dpp = np.array([8.0, 8.0, 8.0])
    out = S.scores(runs, dpp)
    assert (out["final"], out["final_lo"], out["final_hi"]) == pytest.approx(mean_ci([2, 4, 6]))
    assert (out["ratio"], out["ratio_lo"], out["ratio_hi"]) == ratio_ci([2.0, 4.0, 6.0], dpp)
    assert out["ratio"] == pytest.approx(0.5) and out["dpp_final"] == 8.0
    assert out["gminus_rmse"] == pytest.approx(2.0) and out["gminus_rmse_trivial"] == 2 / 3
    excess = mean_ci([0.5, 2.5, 1.0])
    assert (out["gminus_excess"], out["gminus_excess_lo"], out["gminus_excess_hi"]) == excess
    assert out["spearman"] == pytest.approx(np.mean([0.28, 0.4, 0.6]))  # over training, not final
    assert out["cosine"] == pytest.approx(0.5 / 3)
    assert set(out) == set(S.SCORE_KEYS)


def test_a_candidate_without_an_estimate_scores_nan_and_meets_nothing():
    runs = [_run(1000, [1.0, 1.0]), _run(1001, [2.0, 2.0])]  # no diag_* columns (e.g. g)
    out = S.scores(runs, np.array([2.0, 2.0]))
    assert math.isnan(out["gminus_excess_hi"]) and math.isnan(out["cosine_lo"])
    assert S.judge(out)["met"] == 0


# -- the table ------------------------------------------------------------------------------------


def test_rows_are_appended_under_one_header_and_a_duplicate_is_refused(tmp_path):
    table = tmp_path / "search" / "uniform_tight.csv"
    S.write_row(table, _row("egr_team") | {"protocol": True}, replace=False)
    S.write_row(table, _row("egr_local", "rover_local"), replace=False)
    S.write_row(table, _row("egr_team", seeds="1000-1001"), replace=False)  # other seeds: new
    rows = list(csv.DictReader(table.open()))
    assert [(r["candidate"], r["seeds"]) for r in rows] == [
        ("egr_team", "1000-1009"),
        ("egr_local", "1000-1009"),
        ("egr_team", "1000-1001"),
    ]
    assert tuple(rows[0]) == S.COLUMNS and rows[0]["protocol"] == "pass"
    assert table.read_text().count("world,candidate") == 1
    before = table.read_bytes()
    with pytest.raises(
        S.SearchError, match="already holds candidate 'egr_team' on seeds 1000-1009"
    ):
        S.write_row(table, _row("egr_team", status="failed: x"), replace=False)
    assert table.read_bytes() == before
    S.write_row(table, _row("egr_team", status="failed: x"), replace=True)
    rows = list(csv.DictReader(table.open()))
    assert [r["candidate"] for r in rows] == ["egr_team", "egr_local", "egr_team"]
    assert rows[0]["status"] == "failed: x" and rows[1]["status"] == "ok"


def test_select_reads_the_table(tmp_path, capsys):
    table = tmp_path / "t.csv"
    S.write_row(table, _row("egr_local", "rover_local"), replace=False)
    S.write_row(table, _row("egr_team", cosine_lo=0.4), replace=False)
    S.write_row(table, _row("egr_team_gamma"), replace=False)
    assert S.main(["--select", "--table", str(table)]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["selected"] == {"rover_local": "egr_local", "team": "egr_team_gamma"}
    assert line["always_reported"] == ["egr_paper", "nn"]
    (tmp_path / "o.csv").write_text("a,b\n1,2\n")
    assert "other columns" in _bad(capsys, ["--select", "--table", str(tmp_path / "o.csv")])
    missing = str(tmp_path / "missing.csv")
    assert "no such table" in _bad(capsys, ["--select", "--table", missing])
    (tmp_path / "empty.csv").write_text(",".join(S.COLUMNS) + "\n")
    assert "holds no candidate" in _bad(
        capsys, ["--select", "--table", str(tmp_path / "empty.csv")]
    )


# -- bad input and the tuning-seed guard -----------------------------------------------------------


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--seeds", "0-9"], "reporting seeds (< 1000)"),  # the tuning-seed guard
        (["--seeds", "999-1001"], "reporting seeds (< 1000)"),
        (["--seeds", "1000"], "at least 2 seeds"),
        (["--seeds", "1009-1000"], "first <= last"),
        (["--only", "egr_team,egr_tem"], "no candidate 'egr_tem'"),
        (["--only", "dpp"], "no candidate 'dpp'"),
        (["--iterations", "0"], "--iterations must be an integer >= 1"),
        (["trainer.iterations=5"], "use --iterations"),
        (["method=dpp"], "method is set by the search protocol"),
        (["experiment=uniform"], "experiment is set by the search protocol"),
        (["model.priors=gamma"], "model.priors is set by the search protocol"),
        (["reward.alpha=0"], "reward.alpha is set by the search protocol"),
        (["variant=eq4"], "variant is set by the search protocol"),
        (["trainer.seed=1"], "trainer.seed is set by the search protocol"),
        (["env.n_rovers=0"], "env.n_rovers"),  # a config's own range check
    ],
)
def test_bad_input_gives_one_line_and_exit_2_before_anything_is_written(
    capsys, tmp_path, argv, named
):
    table, root = tmp_path / "t.csv", tmp_path / "runs"
    err = _bad(capsys, ["--root", str(root), "--table", str(table), *argv])
    assert named in err, err
    assert not table.exists() and not root.exists()


def test_a_row_already_in_the_table_is_refused_before_any_training(capsys, tmp_path):
    table, root = tmp_path / "t.csv", tmp_path / "runs"
    S.write_row(table, _row("egr_local", "rover_local", seeds="1000-1001"), replace=False)
    argv = ["--seeds", "1000-1001", "--only", "egr_team,egr_local"]
    err = _bad(capsys, [*argv, "--root", str(root), "--table", str(table)])
    assert "already holds candidate 'egr_local' on seeds 1000-1001" in err
    assert not root.exists()


# -- failures are rows (training stubbed: fast) ----------------------------------------------------


def test_a_candidate_that_fails_is_a_row_and_the_others_go_on(tmp_path, monkeypatch):
    def train(cfg, out_dir, overrides, seeds):
        name = out_dir.name
        if name == "egr_local":
            raise RuntimeError("NotPSD\nat step 3")
        value = 4.0 if name == "dpp" else 3.0
        return [
            _run(k, [value] * 10, **_diag([1.0] * 10, [2.0] * 10, [0.7] * 10, [0.6] * 10))
            for k in seeds
        ]

    monkeypatch.setattr(S, "_train", train)
    table, lines = tmp_path / "t.csv", []
    rows = S.search(
        range(1000, 1010),
        ["egr_local", "egr_team"],
        root=tmp_path / "runs",
        table=table,
        emit=lines.append,
    )
    assert [r["candidate"] for r in lines] == ["egr_local", "egr_team"] and lines == rows
    failed, team = list(csv.DictReader(table.open()))
    assert failed["status"] == "failed: RuntimeError: NotPSD" and failed["final"] == "nan"
    assert failed["met"] == "0" and failed["dpp_final"] == "4"
    assert team["status"] == "ok" and team["protocol"] == "pass" and team["goal"] == "pass"
    assert float(team["ratio"]) == 0.75 and team["iterations"] == "300"
    assert S.select(csv.DictReader(table.open())) == {"rover_local": None, "team": "egr_team"}
    assert rows[1]["finals"] == dict.fromkeys(range(1000, 1010), 3.0) and rows[0]["finals"] == {}


# -- end to end (slow: the fast tests above cover the rule, the table and the guards) --------------


@pytest.fixture(scope="module")
def tiny_search(tmp_path_factory):
    """The command on the tiny world, seeds 1000-1001, 2 iterations, egr_local and egr_team."""
    tmp = tmp_path_factory.mktemp("search")
    paths = {"root": tmp / "runs", "table": tmp / "search" / "uniform_tight.csv"}
    argv = ["--seeds", "1000-1001", "--iterations", "2", "--only", "egr_team,egr_local"]
    argv += ["--root", str(paths["root"]), "--table", str(paths["table"]), *TINY]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert S.main(argv) == 0
    return argv, out.getvalue(), paths


def _tail(metrics_csv: Path, column: str, overall: bool = False) -> float:
    rows = list(csv.DictReader(metrics_csv.open()))
    rows = rows if overall else rows[-math.ceil(0.1 * len(rows)) :]
    values = [float(r[column]) for r in rows if r[column] != ""]
    return sum(values) / len(values)


@pytest.mark.slow  # trains D++ and two candidates (2 seeds, 2 iterations, about 6 s)
def test_the_command_trains_d_pp_and_each_candidate_and_prints_one_line_each(tiny_search):
    _, stdout, paths = tiny_search
    lines = [json.loads(line) for line in stdout.strip().splitlines()]
    assert [x["candidate"] for x in lines] == ["egr_local", "egr_team"]  # CANDIDATES' order
    dpp = [
        _tail(paths["root"] / "dpp" / f"seed{k}" / "metrics.csv", M.OBJECTIVE) for k in (1000, 1001)
    ]
    for line in lines:
        assert line["status"] == "ok" and line["protocol"] is False  # a tiny world, 2 iterations
        assert line["extra"] == " ".join(TINY) and line["seeds"] == "1000-1001"
        assert line["dpp_final"] == pytest.approx(np.mean(dpp))
        metrics = paths["root"] / line["candidate"] / "seed1001" / "metrics.csv"
        config = metrics.with_name("config.yaml").read_text()
        assert "diagnostics: true" in config and "iterations: 2\n" in config
        assert line["finals"]["1001"] == pytest.approx(_tail(metrics, M.OBJECTIVE))
        cosines = [
            _tail(metrics.parents[1] / f"seed{k}" / "metrics.csv", M.DIAG_GRAD_COSINE, True)
            for k in (1000, 1001)
        ]
        assert line["cosine"] == pytest.approx(np.mean(cosines))
        assert line["met"] == sum(line[k] for k in S.GOAL)
    assert "kind: egr_team" in (paths["root"] / "egr_team" / "seed1000" / "config.yaml").read_text()
    assert "diagnostics: false" in (paths["root"] / "dpp" / "seed1000" / "config.yaml").read_text()
    rows = list(csv.DictReader(paths["table"].open()))
    assert [r["candidate"] for r in rows] == ["egr_local", "egr_team"]
    assert float(rows[1]["cosine"]) == pytest.approx(lines[1]["cosine"], rel=1e-5)


@pytest.mark.slow  # reuses the tiny search's runs (resume=auto)
def test_a_rerun_is_refused_without_replace_and_reuses_the_runs_with_it(tiny_search, capsys):
    argv, stdout, paths = tiny_search
    err = _bad(capsys, argv)
    assert "already holds candidate 'egr_local'" in err
    stamp = (paths["root"] / "egr_team" / "seed1000" / "finished.json").stat().st_mtime_ns
    assert S.main([*argv, "--replace"]) == 0
    again = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [x["finals"] for x in again] == [json.loads(x)["finals"] for x in stdout.splitlines()]
    assert (paths["root"] / "egr_team" / "seed1000" / "finished.json").stat().st_mtime_ns == stamp
    assert len(list(csv.DictReader(paths["table"].open()))) == 2


def test_help_lists_the_candidates_the_criteria_and_examples(capsys):
    with pytest.raises(SystemExit) as stop:
        S.main(["--help"])
    text = capsys.readouterr().out
    assert stop.value.code == 0 and text.count("python -m paper.credit_search -") >= 2
    for name, (family, own) in S.CANDIDATES.items():
        assert f"{name} " in text and family in text and " ".join(own) in text, name
    assert S.CRITERIA in text
