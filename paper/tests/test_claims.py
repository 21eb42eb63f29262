"""The paper's claims on synthetic sweeps whose answer is known, and their rows in
``python -m paper.report`` (with --update, the rows a report of all runs would write)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import yaml

from egr_gp import report as toolkit
from paper import claims as paper_claims
from paper import report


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
    runs = _by_sweep(toolkit.find_runs(root))
    grouped = {s: toolkit.group_runs(sruns) for s, sruns in runs.items()}
    return {c["claim"]: c["verdict"] for c in paper_claims.judge_claims(grouped)}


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
    from paper.claim_criteria import AtMost, Beyond
    from paper.claim_statistics import Measurement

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
    # --drop: a retired sweep's claims rows go, as a report of the rerun alone writes them
    dropped = tmp_path / "dropped"
    assert report.main([str(tmp_path / "first"), "--out", str(dropped)]) == 0
    rerun = [str(tmp_path / "rerun"), "--out", str(dropped), "--update", "--drop", "uniform"]
    assert report.main(rerun) == 0
    alone = tmp_path / "alone"
    assert report.main([str(tmp_path / "rerun"), "--out", str(alone)]) == 0
    assert (dropped / "claims.csv").read_text() == (alone / "claims.csv").read_text()
    assert not (dropped / "uniform").exists()
    # without --update a rerun report drops the other sweeps
    assert report.main([str(tmp_path / "rerun"), "--out", str(out)]) == 0
    assert {r["sweep"] for r in csv.DictReader(open(out / "claims.csv"))} == {"concentric"}


def test_the_coupling_diagnostic_claims_judge_every_coupling(tmp_path):
    """The three diagnostic bars per coupling, on each interval's conservative end: a model
    whose cosine falls short at coupling 9 only holds the other two and partly this one."""
    from egr_gp.training import metrics as M

    for c in range(2, 10):
        cosine = 0.2 if c == 9 else 0.7
        extra = {
            "m": {
                M.DIAG_GMINUS_RMSE: lambda v: 0.1,
                M.DIAG_GMINUS_RMSE_TRIVIAL: lambda v: 0.5,
                M.DIAG_REWARD_SPEARMAN: lambda v: 0.8 + 0.01 * v,
                M.DIAG_GRAD_COSINE: lambda v, x=cosine: x + 0.01 * v,
            }
        }
        facet = {"env.layout.coupling": c}
        levels = {"m": 1.0, "dpp": 2.0}
        _sweep(tmp_path, "coupling_sweep", levels, extra=extra, facet=facet, spread=1.0)
    runs = _by_sweep(toolkit.find_runs(tmp_path))
    grouped = {s: toolkit.group_runs(r) for s, r in runs.items()}
    claims = paper_claims._coupling_diagnostic_claims("coupling_sweep", ("m",))
    got = [row["verdict"] for row in paper_claims.judge_claims(grouped, claims)]
    assert got == ["holds", "holds", "partly (7 of 8 couplings)"]
