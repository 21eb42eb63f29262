"""egr-report: grouping, statistics against independent computations, claims on synthetic
sweeps whose answer is known, and the whole command on a small real sweep."""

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
                        # the learned part's cost setting, as in the paper profile: no facet
                        **({"reward.plus_queries": "needed"} if m == "egr_sparse" else {}),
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


def _verdicts(root):
    grouped = {s: report.group_runs(runs) for s, runs in _by_sweep(report.find_runs(root)).items()}
    return {c["claim"]: c["verdict"] for c in report.judge_claims(grouped)}


def _by_sweep(runs):
    out = {}
    for r in runs:
        out.setdefault(r.sweep, []).append(r)
    return out


def test_claims_on_synthetic_uniform_sweeps(tmp_path):
    _sweep(tmp_path / "a", "uniform", {"egr_exact": 4.8, "nn": 2.0, "dpp": 5.0})
    v = _verdicts(tmp_path / "a")
    assert (
        v["uniform, coupling 3: EGR (exact GP) significantly beats the NN baseline"] == "reproduced"
    )
    assert v[
        "uniform, coupling 3: EGR (exact GP) is comparable to D++ with the functional form"
    ] == ("reproduced")
    _sweep(tmp_path / "b", "uniform", {"egr_exact": 1.0, "nn": 2.0, "dpp": 5.0})
    v = _verdicts(tmp_path / "b")
    assert v["uniform, coupling 3: EGR (exact GP) significantly beats the NN baseline"] == "not"
    assert (
        v["uniform, coupling 3: EGR (exact GP) is comparable to D++ with the functional form"]
        == "not"
    )


def test_claims_on_synthetic_concentric_and_coupling_sweeps(tmp_path):
    outer_heavy = {"objective_value15": lambda v: 0.8 * v, "objective_value5": lambda v: 0.2 * v}
    inner_heavy = {"objective_value15": lambda v: 0.1 * v, "objective_value5": lambda v: 0.9 * v}
    _sweep(
        tmp_path,
        "concentric",
        {"egr_sparse": 40.0, "dpp": 30.0},
        extra={"egr_sparse": outer_heavy, "dpp": inner_heavy},
    )
    for c, levels in (
        (2, {"egr_sparse": 5, "nn": 5, "dpp": 5}),
        (5, {"egr_sparse": 4.5, "nn": 0.5, "dpp": 5}),
    ):
        _sweep(tmp_path, "coupling_sweep", levels, facet={"env.layout.coupling": c})
    v = _verdicts(tmp_path)
    assert v["concentric: D++ settles on the inner ring"] == "reproduced"
    assert v["concentric: EGR (sparse GP) leaves the inner ring for the outer ring"] == "reproduced"
    assert v["concentric: EGR (sparse GP) ends ahead of D++"] == "reproduced"
    assert v["coupling sweep: the NN baseline fails beyond coupling 2"] == "reproduced"
    at2 = "coupling sweep: at coupling 2 EGR (sparse GP) and the NN baseline are comparable to D++"
    assert v[at2] == "reproduced"
    assert v["coupling sweep: EGR (sparse GP) stays close to the upper bound up to coupling 9"] == (
        "reproduced"
    )


@pytest.mark.slow
def test_egr_report_on_a_small_real_sweep(tmp_path):
    """Two methods x two seeds trained for real; the table is recomputed from metrics.csv."""
    tiny = [
        "env.n_rovers=3",
        "env.episode_length=5",
        "env.layout.n_pois=3",
        "env.layout.coupling=2",
        "trainer.iterations=10",
        "trainer.batch_size=4",
        "trainer.progress=false",
        "model.n_inducing=8",
        "model.fit_every=0",
        "trainer.map_resolution=5",
    ]
    for m in ("egr_sparse", "dpp"):
        for s in (0, 1):
            over = [f"method={m}", f"trainer.seed={s}"]
            d = tmp_path / "sweeps" / "uniform" / f"{m}_{s}"
            with initialize_config_module("egr_gp.conf", version_base="1.3"):
                cli.run(compose("config", overrides=[*tiny, *over]), d)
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


def test_reversed_claim_needs_a_real_excursion(tmp_path):
    """EGR visits the 5-valued outer ring early (30 % of its objective) and returns; D++ never
    goes. The same excursion at 1 % is only 'partly (small)'."""

    def sweep(root, share):
        for m in ("egr_sparse", "dpp"):
            for s in range(6):
                total = np.full(40, 20.0 + s)
                outer = np.zeros(40)
                if m == "egr_sparse":
                    outer[8:20] = share * total[8:20]
                cols = {"objective_value5": outer, "objective_value15": total - outer}
                _fake_run(
                    root,
                    "concentric_reversed",
                    f"{m}{s}",
                    {"method": m, "trainer.seed": s},
                    total,
                    cols,
                )

    sweep(tmp_path / "big", 0.3)
    claim = (
        "concentric reversed: EGR (sparse GP) explores the (low-value) outer ring and comes back"
    )
    assert _verdicts(tmp_path / "big")[claim] == "reproduced"
    sweep(tmp_path / "small", 0.01)
    assert _verdicts(tmp_path / "small")[claim] == "partly (small)"


def test_trailing_moving_average():
    y = np.array([1.0, 2, 3, 4, 5])
    np.testing.assert_allclose(report.smooth(y, 2), [1, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(report.smooth(y, 10), np.cumsum(y) / np.arange(1, 6))


def test_calibration_claims_on_synthetic_tight_sweeps(tmp_path):
    """D++ 6 vs D 3 and G 3.5 with untrained rovers observing 0.01 POIs: the world holds; D at
    5 (ratio 1.2) or 0.2 POIs at iteration 0 fails it."""

    def pois(first):
        return {"pois_observed": lambda v: first}  # constant: iteration 0 is `first`

    means = {"dpp": 6.0, "d": 3.0, "g": 3.5}
    _sweep(tmp_path / "ok", "uniform_tight", means, extra={m: pois(0.01) for m in means})
    v = _verdicts(tmp_path / "ok")
    untrained = (
        "uniform_tight calibration: the untrained policies observe at most 0.05 POIs per episode"
    )
    assert v[untrained] == "holds"
    assert (
        v[
            "uniform_tight calibration: D++ (functional form) ends at least 1.5x D "
            "(the lower end of the ratio's 95 % interval)"
        ]
        == "holds"
    )
    assert (
        v[
            "uniform_tight calibration: D++ (functional form) ends at least 1.5x G "
            "(the lower end of the ratio's 95 % interval)"
        ]
        == "holds"
    )
    means["d"] = 5.0
    _sweep(tmp_path / "bad", "uniform_tight", means, extra={m: pois(0.2) for m in means})
    v = _verdicts(tmp_path / "bad")
    assert v[untrained] == "fails"
    assert (
        v[
            "uniform_tight calibration: D++ (functional form) ends at least 1.5x D "
            "(the lower end of the ratio's 95 % interval)"
        ]
        == "fails"
    )
    assert (
        v[
            "uniform_tight calibration: D++ (functional form) ends at least 1.5x G "
            "(the lower end of the ratio's 95 % interval)"
        ]
        == "holds"
    )


def test_mechanism_claims_read_the_diagnostics(tmp_path):
    """An EGR whose G_hat(z_-i) halves the trivial error and whose gradient is closer to D++'s
    than G's holds those rows; an AUC of exactly 0.5 (a constant model) fails the stone row."""

    def diag(gminus, auc, cosine):
        return {
            "diag_gminus_rmse": lambda v: gminus + 0.01 * v,
            "diag_gminus_rmse_trivial": lambda v: 1.0,
            "diag_stone_auc": lambda v: auc,
            "diag_grad_cosine": lambda v: cosine + 0.01 * v,
        }

    extra = {"egr_sparse": diag(0.5, 0.5, 0.3), "g": diag(1.0, 0.5, 0.1), "dpp": diag(0, 1, 1)}
    _sweep(tmp_path, "uniform_tight", {"egr_sparse": 3.0, "g": 3.0, "dpp": 6.0}, extra=extra)
    v = _verdicts(tmp_path)
    egr = "uniform_tight mechanism: EGR (sparse GP)'s"
    assert v[f"{egr} G_hat(z_-i) is closer to G(z_-i) than the trivial estimate G(z)"] == "holds"
    ranks = f"{egr} shaped reward ranks the functional form's stepping stones above the other"
    assert v[ranks + " rover-steps"] == "fails"
    assert v[f"{egr} policy gradient points along D++'s"] == "holds"
    assert v[f"{egr} policy gradient is closer to D++'s than G's"] == "holds"


def test_credit_claims_judge_each_learned_model_on_the_goal(tmp_path):
    """The team model's rows: a Spearman whose interval clears 0.6 holds, a cosine of 0.45
    fails 0.5, and 0.75x D++ with a tight interval holds the 0.7x row; the rover-local model,
    absent from the sweep, has no rows."""

    def diag(spearman, cosine):
        return {
            "diag_gminus_rmse": lambda v: 0.5 + 0.01 * v,
            "diag_gminus_rmse_trivial": lambda v: 1.0,
            "diag_reward_spearman": lambda v: spearman + 0.001 * v,
            "diag_grad_cosine": lambda v: cosine + 0.001 * v,
        }

    extra = {"egr_team": diag(0.7, 0.45), "dpp": diag(1.0, 1.0)}
    _sweep(tmp_path, "uniform_tight", {"egr_team": 6.0, "dpp": 8.0}, extra=extra)
    v = _verdicts(tmp_path)
    team = "uniform_tight credit: EGR (team GP, fitted centrally)"
    assert v[f"{team}'s G_hat(z_-i) is closer to G(z_-i) than the trivial G(z)"] == "holds"
    assert v[f"{team}'s reward ranks rover-steps as D++'s does (Spearman >= 0.6)"] == "holds"
    assert v[f"{team}'s policy gradient is D++'s (cosine >= 0.5)"] == "fails"
    ratio = f"{team} ends at least 0.7x D++ (the lower end of the ratio's 95 % interval)"
    assert v[ratio] == "holds"
    assert not any("poi_relative features, eq. 4" in k for k in v)


def test_coupling_calibration_claims_judge_every_coupling_on_its_lower_end(tmp_path):
    """D++'s POIs per episode must clear 1 at the lower end of every coupling's interval (2-9,
    each measured), and D++ / D 1.5 from coupling 3 (a D of exactly 0 counts as an infinite
    ratio): coupling 9's POIs of 0.8 fail the first row; coupling 2's ratio of 1.1 is not
    judged; a sweep without coupling 5 fails both rows."""

    def pois(level):
        return {"pois_observed": lambda v: level + 0.01 * v}

    def write(root, couplings):
        for c in couplings:
            pois_level, d = {2: (3.0, 4.5), 9: (0.8, 0.0)}.get(c, (2.0, 1.0))
            extra = {"dpp": pois(pois_level), "d": pois(0.5)}
            facet = {"env.layout.coupling": c}
            _sweep(root, "coupling_sweep", {"dpp": 5.0, "d": d}, extra=extra, facet=facet)
            if d == 0:  # D scores exactly 0 on every seed
                for k in range(10):
                    f = root / "coupling_sweep" / f"d{c}_{k}" / "metrics.csv"
                    rows = list(csv.reader(f.open()))
                    head = rows[0].index("objective_mean")
                    for r in rows[1:]:
                        r[head] = "0.0"
                    with open(f, "w", newline="") as out:
                        csv.writer(out).writerows(rows)

    seen = (
        "coupling sweep calibration: D++ observes at least 1 POI per episode at every coupling "
        "(the lower end of the 95 % interval)"
    )
    margin = (
        "coupling sweep calibration: D++ (functional form) ends at least 1.5x D from coupling 3 "
        "(the lower end of the ratio's 95 % interval)"
    )
    write(tmp_path / "all", range(2, 10))
    v = _verdicts(tmp_path / "all")
    assert v[seen] == "partly (7 of 8 couplings)"
    assert v[margin] == "holds"
    write(tmp_path / "gap", [2, 3, 4, 6, 7, 8, 9])
    v = _verdicts(tmp_path / "gap")
    assert v[seen] == v[margin] == "fails (couplings 5 not measured)"
    # D at coupling 3 close to D++: the margin fails there
    write(tmp_path / "close", [2, 4, 5, 6, 7, 8, 9])
    _sweep(
        tmp_path / "close",
        "coupling_sweep",
        {"dpp": 5.0, "d": 4.0},
        extra={"dpp": pois(2.0)},
        facet={"env.layout.coupling": 3},
    )
    assert _verdicts(tmp_path / "close")[margin] == "partly (6 of 7 couplings)"


def test_beyond_and_at_most_criteria_by_hand():
    from egr_gp.report.claim_criteria import AtMost, Beyond
    from egr_gp.report.claim_statistics import Measurement

    def m(mean, lo, hi):
        return Measurement({"mean": mean, "lo": lo, "hi": hi, "value": mean}, "")

    assert Beyond(0.5).verdict(m(0.6, 0.55, 0.65)) == "holds"
    assert Beyond(0.5).verdict(m(0.6, 0.45, 0.75)) == "partly (not significant)"
    assert Beyond(0.5).verdict(m(0.6, math.nan, math.nan)) == "partly (not significant)"
    assert Beyond(0.5).verdict(m(0.4, 0.3, 0.45)) == "fails"
    assert Beyond(0.0, below=True).verdict(m(-0.2, -0.3, -0.1)) == "holds"
    assert Beyond(0.0, below=True).verdict(m(0.2, 0.1, 0.3)) == "fails"
    assert AtMost(0.05).verdict(m(0.05, 0, 0)) == "holds"
    assert AtMost(0.05).verdict(m(math.nan, 0, 0)) == "fails"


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
    assert "mechanism" in (out / "claims.csv").read_text()


def test_a_swept_config_group_is_tested_against_its_default_option(tmp_path):
    """variant=... is a config group, not a field: the reference row is its default option."""
    for v in ("none", "eq4", "alpha0"):
        for s in (0, 1):
            over = {"experiment": "uniform_tight", "method": "egr_sparse", "variant": v}
            _fake_run(tmp_path, "variants", f"{v}{s}", {**over, "trainer.seed": s}, [1.0, 2.0])
    runs = report.find_runs(tmp_path)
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


def test_update_keeps_the_other_sweeps_and_equals_a_report_of_all_runs(tmp_path):
    """Report sweeps A, then rerun sweep B alone with --update: claims.csv is the one a report of
    A and B together writes, A's summary section and folder stay, B's are the new ones."""
    ring = {"objective_value15": lambda v: 0.8 * v, "objective_value5": lambda v: 0.2 * v}

    def worlds(root, egr_on_rings, uniform=True):
        if uniform:
            _sweep(tmp_path / root, "uniform", {"egr_sparse": 4.8, "nn": 2.0, "dpp": 5.0})
        levels = {"egr_sparse": egr_on_rings, "dpp": 30.0}
        _sweep(tmp_path / root, "concentric", levels, extra={"egr_sparse": ring, "dpp": ring})

    worlds("all", 40.0)
    worlds("first", 1.0)  # concentric's first runs: EGR far behind
    worlds("rerun", 40.0, uniform=False)
    full, out = tmp_path / "full", tmp_path / "out"
    assert report.main([str(tmp_path / "all"), "--out", str(full)]) == 0
    assert report.main([str(tmp_path / "first"), "--out", str(out)]) == 0
    ahead = "concentric: EGR (sparse GP) ends ahead of D++"
    first = {r["claim"]: r["verdict"] for r in csv.DictReader(open(out / "claims.csv"))}
    assert first[ahead] == "not"
    uniform_csv = (out / "uniform" / "final_scores.csv").read_text()
    assert report.main([str(tmp_path / "rerun"), "--out", str(out), "--update"]) == 0
    assert (out / "claims.csv").read_text() == (full / "claims.csv").read_text()
    assert (out / "uniform" / "final_scores.csv").read_text() == uniform_csv  # untouched
    summary = (out / "summary.md").read_text()
    assert "## uniform" in summary and "## concentric" in summary
    assert "the sections and claims of uniform" in summary
    sections = summary.split("\n## ")
    assert sections[-1] == (full / "summary.md").read_text().split("\n## ")[-1]  # uniform's
    # without --update a rerun report drops the other sweeps
    assert report.main([str(tmp_path / "rerun"), "--out", str(out)]) == 0
    assert {r["sweep"] for r in csv.DictReader(open(out / "claims.csv"))} == {"concentric"}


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
