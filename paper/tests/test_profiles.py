"""The paper's worlds and profiles: each coupling's calibrated world, the profiles' merging and
seeds, every run they launch composes, the calibration command, and the reproduction's command
line."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import yaml

from paper import calibration, credit_search, reproduce
from paper.configs import compose

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _config(overrides):
    return compose(list(overrides))[1]


@pytest.mark.parametrize("coupling", range(2, 10))
def test_coupling_sweep_gives_each_coupling_its_world(coupling):
    """Each coupling's world (conf/experiment/coupling_sweep.yaml) is the world of a passing row
    of its calibration table (paper/results/calibration/coupling_sweep.csv): the row's rovers, POIs,
    episode length and iterations, and its overrides of the layout (uniform's otherwise)."""
    import csv

    c = _config(["experiment=coupling_sweep", f"env.layout.coupling={coupling}"])
    assert c.env.layout.coupling == coupling and c.env.n_rovers >= coupling + 1
    table = RESULTS / "calibration" / "coupling_sweep.csv"
    rows = [r for r in csv.DictReader(table.open()) if r["coupling"] == str(coupling)]
    passing = [r for r in rows if r["verdict"] == "pass" and r["seed_set"] == "tuning"]
    assert passing, f"coupling {coupling} has no passing calibration row"

    def world_of(row):
        layout = {"rover_start": "uniform", "margin": 0.0, "radius_range": [2.0, 5.0]}
        for item in row["overrides"].split():
            key, value = item.split("=", 1)
            if key.startswith("env.layout.") and key[11:] in layout:
                layout[key[11:]] = yaml.safe_load(value)
        sizes = (int(row["n_rovers"]), int(row["n_pois"]), int(row["episode_length"]))
        return (*sizes, int(row["iterations"]), layout)

    layout = {k: getattr(c.env.layout, k) for k in ("rover_start", "margin", "radius_range")}
    layout["radius_range"] = list(layout["radius_range"])
    ours = (c.env.n_rovers, c.env.layout.n_pois, c.env.episode_length, c.trainer.iterations, layout)
    assert ours in [world_of(r) for r in passing]


def test_profiles_merge_overrides_and_have_enough_seeds():
    paper = reproduce.load_profile("paper")
    for name in ("uniform", "concentric", "concentric_reversed", "coupling_sweep"):
        assert paper["sweeps"][name]["seeds"] >= 10
    quick = reproduce.load_profile("quick")
    assert set(quick["sweeps"]) == set(paper["sweeps"])
    for name, sweep in quick["sweeps"].items():
        keys = [o.split("=", 1)[0] for o in sweep["overrides"]]
        assert len(keys) == len(set(keys)), name  # one value per key
        assert "trainer.iterations=4" in sweep["overrides"], name  # quick's value won
        assert sweep["seeds"] == 2
    for name, sweep in quick["sweeps"].items():  # the sweep and its parts at couplings 2 and 9
        if "coupling_sweep" in (name, sweep.get("group")):
            assert {"env.layout.coupling=2,9", "env.layout.coupling=9,2"} & set(
                sweep["overrides"]
            ), name
    # EGR as the paper writes it, the search's two selections, the NN baseline,
    # D++, D and G on the question's world, on uniform, on the rings and on the coupling sweep
    # (the selections with stepping stones within k radii of a POI on every world, the
    # partner-side search's rule: test_the_near_methods_are_the_selections_with_the_radii_rule)
    rows = {"egr_sparse", "nn", "dpp", "d", "g", "egr_local_eq4_near", "egr_team_near"}
    for world in ("uniform", "uniform_tight", "concentric", "concentric_reversed"):
        # a sweep and the parts of its grid
        parts = [s for n, s in paper["sweeps"].items() if n == world or s.get("group") == world]
        over = [o for s in parts for o in s["overrides"] if o.startswith("method=")]
        assert {m for o in over for m in o[7:].split(",")} == rows, world
    # the coupling sweep: every row, each method in one part only (one D++ per coupling, the
    # reference of every learned row), every part at the same couplings
    parts = [s for n, s in paper["sweeps"].items() if "coupling_sweep" in (n, s.get("group"))]
    over = [o for s in parts for o in s["overrides"] if o.startswith("method=")]
    methods = [m for o in over for m in o[7:].split(",")]
    assert sorted(methods) == sorted(rows)
    couplings = [
        sorted(int(c) for c in o.split("=")[1].split(","))
        for s in parts
        for o in s["overrides"]
        if o.startswith("env.layout.coupling=")
    ]
    assert couplings == [list(range(2, 10))] * len(parts)
    others = [n for n, s in paper["sweeps"].items() if n.startswith("coupling_sweep")]
    assert all(paper["sweeps"][n].get("group") in (None, "coupling_sweep") for n in others)


def test_merge_overrides_later_wins_and_bad_items_are_named():
    assert reproduce.merge_overrides(["a=1", "b=2"], ["a=3"]) == ["b=2", "a=3"]
    with pytest.raises(ValueError, match="key=value"):
        reproduce.merge_overrides(["a=1", 9])


def test_reproduce_command_line_errors(capsys):
    assert reproduce.main(["--profile", "nope", "--dry-run"]) == 2
    assert "profile must be one of" in capsys.readouterr().err
    assert reproduce.main(["--profile", "quick", "--only", "unknown", "--dry-run"]) == 2
    assert "unknown sweeps" in capsys.readouterr().err
    assert (
        reproduce.main(
            ["--profile", "quick", "--only", "uniform", "--dry-run", "--root", "/tmp/egr-dry"]
        )
        == 0
    )
    out = capsys.readouterr().out  # the seed axis: both seeds in one process per job
    assert "trainer.seed=0 trainer.seed_batch=2" in out and "resume=auto" in out
    argv = ["--profile", "quick", "--only", "uniform", "--dry-run", "--root", "/tmp/egr-dry"]
    assert reproduce.main([*argv, "--seed-batch", "1"]) == 0  # one process per seed
    assert "trainer.seed=range(0,2)" in capsys.readouterr().out
    assert reproduce.main([*argv, "--seed-batch", "3"]) == 0  # more than a sweep has: all
    assert "trainer.seed=0 trainer.seed_batch=2" in capsys.readouterr().out
    assert reproduce.main([*argv, "--seed-batch", "0"]) == 2
    assert "--seed-batch must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_uniform_tight_is_calibrated_the_untrained_policy_rarely_observes_a_poi():
    """Criterion 1 of experiment=uniform_tight (paper.calibration), on the reported
    seeds: at most 0.05 POIs observed per episode by the untrained policies (B = 256)."""
    from paper.calibration import MAX_UNTRAINED_POIS, untrained_observations

    rates = []
    for seed in range(10):
        config = _config(["experiment=uniform_tight", f"trainer.seed={seed}"])
        assert config.env.layout.rover_start == "perimeter" and config.env.layout.margin == 5.0
        rates.append(untrained_observations(config))
    assert max(rates) <= MAX_UNTRAINED_POIS, rates
    paper = _config(["experiment=uniform", "trainer.seed=0"])  # the paper's world does not pose it
    assert untrained_observations(paper) > MAX_UNTRAINED_POIS


def test_calibration_command_prints_one_json_line_and_refuses_bad_seeds(capsys):

    assert calibration.main(["--seeds", "3-4", "experiment=uniform_tight"]) == 0
    line = json.loads(capsys.readouterr().out)
    direct = calibration.untrained_observations(
        calibration.compose_config(["experiment=uniform_tight", "trainer.seed=3"])
    )
    assert list(line["per_seed"]) == ["3", "4"] and line["per_seed"]["3"] == direct
    assert line["holds"] == (line["max"] <= calibration.MAX_UNTRAINED_POIS)
    with pytest.raises(SystemExit) as e:
        calibration.main(["--seeds", "zero"])
    assert e.value.code == 2 and "--seeds" in capsys.readouterr().err


def _grid(overrides: list[str]) -> list[list[str]]:
    """Every combination of a sweep's comma-separated values (no brackets in these profiles)."""
    import itertools

    axes = []
    for item in overrides:
        key, value = item.split("=", 1)
        values = [value] if any(c in value for c in "[({") else value.split(",")
        axes.append([f"{key}={v}" for v in values])
    return [list(c) for c in itertools.product(*axes)]


@pytest.mark.parametrize("name", ["paper", "ablations"])
@pytest.mark.slow
def test_every_run_of_the_shipped_profiles_composes_and_validates(name):
    """Each egr-train run the profile would launch composes to a valid config (no training), and
    the variants sweep changes exactly what its variant says."""
    profile = reproduce.load_profile(name)
    for sweep in profile["sweeps"].values():
        for combo in _grid(sweep["overrides"]):
            _config(combo)  # raises on a bad key or value
    if name == "paper":
        assert profile["sweeps"]["uniform_tight"]["seeds"] >= 10
    if name == "ablations":
        variants = profile["sweeps"]["variants_tight"]
        by_variant = {}
        for combo in _grid(variants["overrides"]):
            variant = next(o for o in combo if o.startswith("variant="))[8:]
            by_variant[variant] = _config(combo).reward
        base = by_variant["none"]
        assert base.stones_near_pois > 0 and not base.estimated_g  # uniform_tight's EGR
        assert by_variant["stones_anywhere"].stones_near_pois == 0
        assert by_variant["eq4"].estimated_g
        assert by_variant["sensors"].features.kind == "sensors"
        assert by_variant["alpha0"].alpha == 0 and base.alpha == 1
        assert by_variant["count_cap"].features.count_cap == 3 and base.features.count_cap == 0


def test_first_seed_shifts_the_seeds_into_their_own_directory(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["--profile", "quick", "--only", "uniform", "--dry-run", "--first-seed", "1000"]
    assert reproduce.main(argv) == 0
    out = capsys.readouterr().out
    assert "trainer.seed=1000 trainer.seed_batch=2" in out
    # tuning runs never land in (or get reported with) the reported seeds' sweep
    assert "multirun/reproduce/quick_seeds1000/uniform" in out
    assert "multirun/reproduce/quick/" not in out
    assert reproduce.main([*argv[:-1], "-3"]) == 2
    assert "--first-seed must be >= 0" in capsys.readouterr().err


def test_the_longest_jobs_of_each_sweep_start_first():
    """Two workers stay busy when a multirun's longest jobs come first (Hydra runs the grid in
    order, the first override slowest): the team GP first among the methods, the highest
    coupling first, and no sweep of the team GP alone beside its world's other methods."""
    paper = reproduce.load_profile("paper")
    with_team = 0
    for name, sweep in paper["sweeps"].items():
        methods = [o[7:].split(",") for o in sweep["overrides"] if o.startswith("method=")]
        team = [m for m in methods[0] if m.startswith("egr_team")] if methods else []
        if team:
            with_team += 1
            assert methods[0][0] in team, name
            assert len(methods[0]) > 1, name
        for o in sweep["overrides"]:
            if o.startswith("env.layout.coupling=") and team:
                values = [int(c) for c in o.split("=")[1].split(",")]
                assert values == sorted(values, reverse=True), name
    # the team GP's rows on the four worlds and the coupling sweep
    assert with_team == 5


def test_the_near_methods_are_the_selections_with_the_radii_rule():
    """egr_local_eq4_near and egr_team_near are the search's rover-local selection's and team
    model's configs with the stone rule the partner-side search picked: the k of the radii
    candidate select()'s key ranks first in the team family (paper/README.md)."""
    rows = credit_search.read_table(RESULTS / "search" / f"{credit_search.WORLD}.csv")
    team = [r for r in rows if r["family"] == "team" and "stones_within_radii" in r["overrides"]]
    assert team, "the radii candidates' rows"

    def key(r):
        return (
            credit_search.judge(r)["met"],
            credit_search._rank(r["cosine_lo"]),
            credit_search._rank(r["ratio_lo"]),
        )

    best = max(team, key=key)
    k = float(best["overrides"].split("reward.stones_within_radii=")[1].split()[0])
    for near, base in (
        ("egr_team_near", "egr_team_botorch"),
        ("egr_local_eq4_near", "egr_local_eq4"),
    ):
        _, a = compose(["experiment=uniform_tight", f"method={near}"])
        _, b = compose(["experiment=uniform_tight", f"method={base}"])
        assert a.reward.stones_within_radii == k and a.reward.stones_near_pois == 0
        assert dataclasses.replace(a.reward, stones_within_radii=0.0) == b.reward
        assert a.model == b.model
