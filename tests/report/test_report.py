"""egr-report: grouping, statistics against independent computations, and the whole command on
small sweeps (synthetic and real)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_module

from egr_gp import report
from egr_gp.training import cli


def _fake_run(root: Path, sweep: str, name: str, overrides: dict, curve, extra=None) -> Path:
    d = root / sweep / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(
        yaml.safe_dump([f"{k}={v}" for k, v in overrides.items()])
    )
    cols = {"iteration": list(range(len(curve))), "objective_mean": list(curve)}
    cols.update(extra or {})
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(zip(*cols.values(), strict=True))
    return d


def test_mean_ci_matches_the_t_interval_by_hand():
    x = np.arange(10, dtype=float)  # mean 4.5, sd sqrt(55/6)
    m, lo, hi = report.mean_ci(x)
    half = 2.2621571628 * math.sqrt(55 / 6) / math.sqrt(10)  # t_{0.975, 9}
    assert (
        m == 4.5 and lo == pytest.approx(4.5 - half, rel=1e-8) and hi == pytest.approx(4.5 + half)
    )
    assert math.isnan(report.mean_ci([1.0])[1])


def test_tests_and_ratio():
    a = np.array([10.0, 11, 12, 10.5, 11.5])
    b = np.array([1.0, 2, 1.5, 2.5, 1.2])
    p_t, p_u = report.compare(a, b)
    assert p_t < 1e-4 and p_u < 0.05  # clearly different
    assert report.compare(a, a) == (1.0, 1.0) or report.compare(a, a)[0] > 0.9
    r, lo, hi = report.ratio_ci(a, b)
    assert r == pytest.approx(a.mean() / b.mean()) and lo < r < hi


def test_final_score_is_the_mean_of_the_last_tenth(tmp_path):
    curve = list(range(20))  # last 10 % = iterations 18, 19
    _fake_run(tmp_path, "s", "0", {"method": "g", "trainer.seed": 0}, curve)
    (run,) = report.find_runs(tmp_path)
    assert run.final() == 18.5 and run.sweep == "s" and run.method == "g" and run.seed == 0


def test_grouping_facets_by_the_other_varying_override(tmp_path):
    for c in (2, 3):
        for m in ("egr_sparse", "dpp"):
            for s in (0, 1):
                _fake_run(
                    tmp_path,
                    "cs",
                    f"{c}{m}{s}",
                    {
                        "env.layout.coupling": c,
                        "method": m,
                        "trainer.seed": s,
                        "trainer.threads": 1,
                        # the learned part's cost and diagnostics settings, as in the paper
                        # profile: no facet
                        **(
                            {
                                "reward.plus_queries": "needed",
                                "trainer.diagnostics": True,
                                "trainer.diagnostics_plus": "queried",
                            }
                            if m == "egr_sparse"
                            else {"trainer.diagnostics": False}
                        ),
                        # an output setting a rerun adds to some runs only, and a fit's thread
                        # count (resumable, like trainer.threads): no facet either
                        **({"trainer.figures": False, "model.fit_threads": 2} if s == 1 else {}),
                    },
                    [1.0, 2.0],
                )
    grouped = report.group_runs(report.find_runs(tmp_path))
    assert list(grouped) == [(("env.layout.coupling", "2"),), (("env.layout.coupling", "3"),)]
    for groups in grouped.values():
        assert [dict(g)["method"] for g in groups] == ["egr_sparse", "dpp"]  # method order
        assert all(len(runs) == 2 for runs in groups.values())
    ablation = tmp_path / "ab"
    for a in (0, 1, 2):
        _fake_run(ablation, "alpha", str(a), {"reward.alpha": a, "trainer.seed": 0}, [1.0])
    runs = report.find_runs(ablation)
    groups = report.group_runs(runs)[()]
    defaults = report.sweep_defaults(runs)  # what the sweep composes to without its ablation
    assert defaults == {"reward.alpha": 1.0}
    assert report.reference_group(groups, defaults) == (("reward.alpha", "1"),)


def _sweep(root, sweep, means, seeds=10, extra=None, spread=0.1, facet=None):
    rng = np.random.default_rng(0)
    for m, level in means.items():
        for s in range(seeds):
            value = level + spread * rng.standard_normal()
            overrides = {"method": m, "trainer.seed": s, **(facet or {})}
            tag = "_".join(str(v) for v in (facet or {}).values())
            cols = {k: [f(value)] * 20 for k, f in (extra or {}).get(m, {}).items()}
            _fake_run(root, sweep, f"{m}{tag}_{s}", overrides, [value] * 20, cols)


@pytest.mark.slow
def test_egr_report_on_a_small_real_sweep(tmp_path):
    """Two methods x two seeds trained for real; the table is recomputed from metrics.csv."""
    tiny = [
        "experiment=none",
        "env.n_rovers=3",
        "env.episode_length=5",
        "env.layout.n_pois=3",
        "env.layout.coupling=2",
        "trainer.iterations=10",
        "trainer.batch_size=4",
        "trainer.progress=false",
        "trainer.figures=false",
        "trainer.map_resolution=5",
    ]
    gp = ["model.n_inducing=8", "model.fit_every=0"]
    for m in ("egr_sparse", "dpp"):
        for s in (0, 1):
            over = [f"method={m}", f"trainer.seed={s}"]
            d = tmp_path / "sweeps" / "uniform" / f"{m}_{s}"
            small = gp if m == "egr_sparse" else []
            with initialize_config_module("egr_gp.conf", version_base="1.3"):
                cli.run(compose("config", overrides=[*tiny, *over, *small]), d)
            (d / ".hydra").mkdir()
            (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(over))
    out = tmp_path / "results"
    assert report.main([str(tmp_path / "sweeps"), "--out", str(out)]) == 0
    for name in (
        "curves.png",
        "trajectories.png",
        "posterior_std_egr_sparse.png",
        "final_scores.csv",
    ):
        assert (out / "uniform" / name).is_file(), name
    assert not (out / "uniform" / "posterior_std_dpp.png").exists()  # no GP, no map
    rows = list(csv.DictReader(open(out / "uniform" / "final_scores.csv")))
    assert [r["group"] for r in rows] == ["EGR (sparse GP)", "D++ (functional form)"]
    dpp = [
        list(csv.DictReader(open(tmp_path / "sweeps" / "uniform" / f"dpp_{s}" / "metrics.csv")))
        for s in (0, 1)
    ]
    by_hand = np.mean([float(r[-1]["objective_mean"]) for r in dpp])  # last 10 % of 10 = 1 row
    assert float(rows[1]["final_mean"]) == pytest.approx(by_hand, rel=1e-3)
    assert rows[1]["reference"] == "EGR (sparse GP)" and 0 <= float(rows[1]["p_welch"]) <= 1
    assert "## uniform" in (out / "summary.md").read_text()


def test_egr_report_without_runs_is_an_error(tmp_path, capsys):
    assert report.main([str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no usable runs" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # nothing written


def test_trailing_moving_average():
    y = np.array([1.0, 2, 3, 4, 5])
    np.testing.assert_allclose(report.smooth(y, 2), [1, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(report.smooth(y, 10), np.cumsum(y) / np.arange(1, 6))


def test_egr_report_writes_the_diagnostics_tables_and_figures(tmp_path):
    """diagnostics.csv holds each method's mean over training of every diag_* column (blanks
    left out), recomputed here by hand, and diagnostics.png is drawn."""
    rng = np.random.default_rng(1)
    from egr_gp.training import metrics as M

    columns = M.DIAG_COLUMNS
    by_hand = {}
    for m in ("egr_sparse", "dpp"):
        per_seed = []
        for s in range(3):
            cols = {c: rng.uniform(0, 1, 20) for c in columns}
            cols["diag_stone_auc"][:5] = np.nan  # no stepping stones early on: blank
            _fake_run(
                tmp_path / "sw",
                "uniform",
                f"{m}{s}",
                {"method": m, "trainer.seed": s},
                rng.uniform(1, 2, 20),
                cols,
            )
            per_seed.append(np.nanmean(cols["diag_stone_auc"]))
        by_hand[m] = np.mean(per_seed)
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "sw"), "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "uniform" / "diagnostics.csv")))
    assert [r["group"] for r in rows] == ["EGR (sparse GP)", "D++ (functional form)"]
    for r, m in zip(rows, ("egr_sparse", "dpp"), strict=True):
        assert float(r["diag_stone_auc"]) == pytest.approx(by_hand[m], abs=1e-4)  # 4 digits
        assert float(r["diag_stone_auc_lo"]) < float(r["diag_stone_auc"])
    assert (out / "uniform" / "diagnostics.png").is_file()
    assert "Counterfactual fidelity" in (out / "summary.md").read_text()
    assert not (out / "claims.csv").exists()  # egr-report judges no claims of its own


def test_a_swept_config_group_is_tested_against_its_default_option(tmp_path):
    """variant=... is a config group, not a field: the reference row is its default option, found
    through the config directory the runs had on Hydra's search path (.hydra/hydra.yaml)."""
    conf = tmp_path / "conf" / "variant"
    conf.mkdir(parents=True)
    for v in ("none", "eq4", "alpha0"):
        (conf / f"{v}.yaml").write_text("# @package _global_\n")
    hydra_yaml = yaml.safe_dump({"hydra": {"searchpath": [f"file://{tmp_path / 'conf'}"]}})
    for v in ("none", "eq4", "alpha0"):
        for s in (0, 1):
            over = {"experiment": "uniform", "method": "egr_sparse", "variant": v}
            d = _fake_run(
                tmp_path / "runs", "variants", f"{v}{s}", {**over, "trainer.seed": s}, [1.0, 2.0]
            )
            (d / ".hydra" / "hydra.yaml").write_text(hydra_yaml)
    runs = report.find_runs(tmp_path / "runs")
    defaults = report.sweep_defaults(runs)
    assert defaults == {"variant": "none"}
    (groups,) = report.group_runs(runs).values()
    assert report.reference_group(groups, defaults) == (("variant", "none"),)


def test_a_coupling_sweep_gets_final_pois_with_the_last_tenths_mean_and_t_interval(tmp_path):
    """final_pois.csv: per coupling and method, the mean over seeds of each seed's POIs observed
    over the last 10 % of iterations, with the t interval (computed here by hand)."""
    per_seed = {}
    for c in (2, 6):
        for s in range(3):
            pois = [0.0] * 18 + [c / 2 + s, c / 2 + s + 0.5]  # the last 10 %: 2 of 20 rows
            per_seed.setdefault(c, []).append(c / 2 + s + 0.25)
            _fake_run(
                tmp_path / "runs",
                "coupling_sweep",
                f"dpp{c}_{s}",
                {"method": "dpp", "trainer.seed": s, "env.layout.coupling": c},
                [1.0] * 20,
                {"pois_observed": pois},
            )
            _fake_run(  # a second method, so that the coupling is the facet
                tmp_path / "runs",
                "coupling_sweep",
                f"nn{c}_{s}",
                {"method": "nn", "trainer.seed": s, "env.layout.coupling": c},
                [1.0] * 20,
                {"pois_observed": [0.0] * 20},
            )
    report.report([tmp_path / "runs"], tmp_path / "out")
    with open(tmp_path / "out" / "coupling_sweep" / "final_pois.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["group"] for r in rows} == {"D++ (functional form)", "NN baseline"}
    assert all(float(r["pois_observed_final"]) == 0 for r in rows if r["group"] == "NN baseline")
    rows = {r["facet"]: r for r in rows if r["group"] != "NN baseline"}
    assert set(rows) == {"coupling=2", "coupling=6"}
    for c, values in per_seed.items():
        row = rows[f"coupling={c}"]
        half = 4.30265272975 * np.std(values, ddof=1) / math.sqrt(3)  # t_{0.975, 2}
        assert int(row["seeds"]) == 3 and row["group"] == "D++ (functional form)"
        assert float(row["pois_observed_final"]) == pytest.approx(np.mean(values), rel=1e-3)
        assert float(row["ci_lo"]) == pytest.approx(np.mean(values) - half, rel=1e-3)
        assert float(row["ci_hi"]) == pytest.approx(np.mean(values) + half, rel=1e-3)


def test_a_rerun_sweeps_folder_loses_the_outputs_it_no_longer_has(tmp_path):
    """A sweep reported with per-ring value columns, then rerun without them into the same
    --out: the per-value curves go, everything the rerun writes is there, a user's file stays,
    and the other sweep's folder is untouched under --update."""
    ring = {"objective_value15": lambda v: 0.8 * v, "objective_value5": lambda v: 0.2 * v}
    both = {"egr_sparse": ring, "dpp": ring}
    _sweep(tmp_path / "first", "concentric", {"egr_sparse": 3.0, "dpp": 5.0}, extra=both)
    _sweep(tmp_path / "first", "uniform", {"egr_sparse": 3.0, "dpp": 5.0})
    _sweep(tmp_path / "rerun", "concentric", {"egr_sparse": 3.0, "dpp": 5.0})
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "first"), "--out", str(out)]) == 0
    per_value = out / "concentric" / "curves_objective_value15.png"
    assert per_value.exists()
    (out / "concentric" / "notes.txt").write_text("mine")
    (out / "concentric" / "table.csv").write_text("another tool's")  # not one of the report's
    uniform_before = sorted(p.name for p in (out / "uniform").iterdir())
    assert report.main([str(tmp_path / "rerun"), "--out", str(out), "--update"]) == 0
    assert not per_value.exists()
    fresh = tmp_path / "fresh"  # what the rerun alone writes
    assert report.main([str(tmp_path / "rerun"), "--out", str(fresh)]) == 0
    left = {p.name for p in (out / "concentric").iterdir()}
    assert left == {p.name for p in (fresh / "concentric").iterdir()} | {"notes.txt", "table.csv"}
    assert "curves.png" in left and "final_scores.csv" in left
    assert sorted(p.name for p in (out / "uniform").iterdir()) == uniform_before


def test_update_drops_a_retired_sweep_and_refuses_what_it_cannot_drop(tmp_path, capsys):
    """--update --drop <sweep>: the named sweep of the report already in --out loses its summary
    section and its folder's report files (a user's file keeps the folder); the others stay.
    Dropping without --update, a sweep reported now, one the report has not, or a path: exit 2,
    nothing written."""
    for sweep in ("concentric", "uniform", "retired"):
        _sweep(tmp_path / "first", sweep, {"egr_sparse": 3.0, "dpp": 5.0}, seeds=3)
    _sweep(tmp_path / "rerun", "concentric", {"egr_sparse": 3.0, "dpp": 5.0}, seeds=3)
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "first"), "--out", str(out)]) == 0
    (out / "uniform" / "notes.txt").write_text("mine")
    (out / "mine").mkdir()  # a user's folder with a file of a report's name: never a sweep
    (out / "mine" / "final_scores.csv").write_text("mine")
    (out / "curves.png").write_text("mine")  # at the top of --out
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "final_scores.csv").write_text("not the report's")
    (out / "linked").symlink_to(elsewhere)
    with open(out / "summary.md", "a") as f:  # a section of that name, as if reported once
        f.write("\n## linked\n")
    before = (out / "summary.md").read_text()
    rerun = [str(tmp_path / "rerun"), "--out", str(out)]
    for bad, says in (
        ([*rerun, "--drop", "retired"], "--drop needs --update"),
        ([*rerun, "--update", "--drop", "concentric"], "that sweep is among the runs reported"),
        ([*rerun, "--update", "--drop", "nowhere"], "no such sweep in the report"),
        ([*rerun, "--update", "--drop", "mine"], "no such sweep in the report"),  # a folder only
        ([*rerun, "--update", "--drop", "linked"], "is a link"),
        ([*rerun, "--update", "--drop", "../out"], "must be a sweep's name, not a path"),
        ([*rerun, "--update", "--drop", ""], "must be a sweep's name, not a path"),
    ):
        capsys.readouterr()
        assert report.main(bad) == 2
        assert says in capsys.readouterr().err
        assert (out / "summary.md").read_text() == before
    assert report.main([*rerun, "--update", "--drop", "retired", "--drop", "uniform"]) == 0
    summary = (out / "summary.md").read_text()
    assert "## concentric" in summary
    assert "## retired" not in summary and "## uniform" not in summary
    assert not (out / "retired").exists()
    assert [p.name for p in (out / "uniform").iterdir()] == ["notes.txt"]
    mine = [out / "mine" / "final_scores.csv", out / "curves.png", elsewhere / "final_scores.csv"]
    assert all(p.read_text() != "" for p in mine)  # none of them touched
    assert report.main([*rerun, "--update"]) == 0  # nothing of them is kept again
    assert "## uniform" not in (out / "summary.md").read_text()


def test_every_method_and_every_unnamed_group_gets_its_own_colour():
    """The paper profile's methods in one figure never share a colour (the team selection and
    D++ once did), and groups named by more than a method (variants) differ from each other and
    from every method."""
    from egr_gp.report import figures

    methods = sorted(p.stem for p in (Path(__file__).parents[2] / "conf" / "method").glob("*.yaml"))
    methods = [m for m in methods if m != "none"]
    colours = [figures._color((("method", m),), i) for i, m in enumerate(methods)]
    assert len(set(colours)) == len(colours), dict(zip(methods, colours, strict=True))
    variants = [(("method", "egr_sparse"), ("variant", v)) for v in ("none", "eq4", "alpha0")]
    others = [figures._color(g, i) for i, g in enumerate(variants)]
    assert len(set(others)) == 3 and not set(others) & set(colours)


def _seed_batch(root: Path, job: str, method: str, seeds, level: float) -> None:
    """A job of the seed axis: ``<root>/<job>/seed<k>`` runs, the job directory no run itself."""
    for s in seeds:
        over = {"method": method, "trainer.seed": s}
        _fake_run(root / job, "", f"seed{s}", over, [level] * 4)


def test_a_multirun_on_the_seed_axis_is_one_sweep_whose_methods_share_a_table(tmp_path):
    """`egr-train -m method=dpp,g trainer.seed_batch=2` makes <sweep>/<job>/seed<k>: reported
    as the sweep itself, D++ and G in one table, exactly as without the seed axis."""
    sweep = tmp_path / "sw"
    _seed_batch(sweep, "0_dpp_seed0", "dpp", (0, 1), 2.0)
    _seed_batch(sweep, "1_g_seed0", "g", (0, 1), 1.0)
    runs = report.find_runs(sweep)
    assert {r.sweep for r in runs} == {"sw"} and len(runs) == 4
    out = tmp_path / "out"
    assert report.main([str(sweep), "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "sw" / "final_scores.csv")))
    assert [r["group"] for r in rows] == ["D++ (functional form)", "G"]
    assert [int(r["seeds"]) for r in rows] == [2, 2]
    from egr_gp.report import windows

    assert {r["sweep"] for r in windows.window_rows(runs, ("objective_mean",), [(0, 3)])} == {"sw"}


def test_a_run_reached_twice_is_counted_once(tmp_path, capsys):
    for m, level in (("dpp", 2.0), ("g", 1.0)):
        for s in (0, 1):
            _fake_run(tmp_path, "plain", f"{m}{s}", {"method": m, "trainer.seed": s}, [level] * 4)
    once, twice = tmp_path / "once", tmp_path / "twice"
    assert report.main([str(tmp_path / "plain"), "--out", str(once)]) == 0
    root = str(tmp_path / "plain")
    assert report.main([root, root, str(tmp_path), "--out", str(twice)]) == 0
    assert "already counted" in capsys.readouterr().err
    assert (twice / "plain" / "final_scores.csv").read_text() == (
        once / "plain" / "final_scores.csv"
    ).read_text()
    assert [
        int(r["seeds"]) for r in csv.DictReader(open(twice / "plain" / "final_scores.csv"))
    ] == [
        2,
        2,
    ]


def test_two_runs_of_one_seed_in_a_group_are_refused_naming_both(tmp_path, capsys):
    """A copied run directory (or a seed batch inside a run's directory) would count a seed
    twice: refused before anything is written, both directories named."""
    for s in (0, 1):
        _fake_run(tmp_path, "sw", f"dpp{s}", {"method": "dpp", "trainer.seed": s}, [1.0] * 4)
    _fake_run(tmp_path, "sw", "dpp0_copy", {"method": "dpp", "trainer.seed": 0}, [1.0] * 4)
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "sw"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "dpp0 and" in err and "dpp0_copy are both seed 0" in err and len(err.splitlines()) == 1
    assert not out.exists()
    from egr_gp.report import windows

    assert windows.main([str(tmp_path / "sw"), "--columns", "objective_mean"]) == 2
    assert "both seed 0" in capsys.readouterr().err
