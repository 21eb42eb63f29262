"""The paper's experiment presets, the method group, the refit schedule, resume=auto, the
reproduction profiles and the posterior maps."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig
from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import fit_due
from egr_gp.report import credit_search, reproduce
from egr_gp.shaping.features import FeatureConfig
from egr_gp.training import cli
from egr_gp.training.analysis import posterior_maps
from egr_gp.training.config import validate_config


def _config(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    config = OmegaConf.to_object(cfg)
    validate_config(config)
    return config


def test_uniform_preset_has_the_papers_numbers():
    c = _config(["experiment=uniform"])
    assert (c.env.world_width, c.env.world_height, c.env.n_rovers) == (30.0, 30.0, 10)
    lay = c.env.layout
    assert lay.kind == "uniform" and lay.n_pois == 18 and lay.coupling == 3
    assert list(lay.radius_range) == [2.0, 5.0]


@pytest.mark.parametrize(
    "name, inner, outer", [("concentric", 5.0, 15.0), ("concentric_reversed", 15.0, 5.0)]
)
def test_concentric_presets(name, inner, outer):
    lay = _config([f"experiment={name}"]).env.layout
    assert lay.kind == "concentric"
    assert (lay.inner_value, lay.outer_value) == (inner, outer)
    assert lay.inner_coupling == lay.outer_coupling == 3


@pytest.mark.parametrize("coupling", range(2, 10))
def test_coupling_sweep_gives_each_coupling_its_world(coupling):
    """Each coupling's world (conf/experiment/coupling_sweep.yaml) is the world of a passing row
    of its calibration table (results/calibration/coupling_sweep.csv): the row's rovers, POIs,
    episode length and iterations, and its overrides of the layout (uniform's otherwise)."""
    import csv

    c = _config(["experiment=coupling_sweep", f"env.layout.coupling={coupling}"])
    assert c.env.layout.coupling == coupling and c.env.n_rovers >= coupling + 1
    table = Path(__file__).parents[2] / "results" / "calibration" / "coupling_sweep.csv"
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


@pytest.mark.parametrize(
    "method, reward, model",
    [
        ("g", "g", None),
        ("d", "d", None),
        ("dpp", "dpp", None),
        ("nn", "nn", None),
        ("egr_sparse", "egr", "sparse"),
        ("egr_exact", "egr", "exact"),
    ],
)
def test_method_group_selects_reward_and_model_and_keeps_the_experiment(method, reward, model):
    c = _config(["experiment=uniform", f"method={method}"])
    assert c.reward.kind == reward
    if model:
        assert c.model.kind == model
    assert c.env.layout.n_pois == 18 and c.trainer.iterations == 300  # experiment still there
    if method == "egr_exact":
        assert (c.model.capacity, c.model.memory_policy) == (200, "reservoir")


def _scripted_objective(env_cfg: RoverEnvConfig, ring: str) -> tuple[float, int]:
    """Three teams of rovers (3, 3, 4) head for POIs of one ring, each team to the next POI of
    its own third of the ring once all its members stand on the current one. Returns the
    episode objective and the number of POIs observed."""
    env = RoverEnv(env_cfg, batch_size=1)
    env.reset(seed=0)
    n_in = env_cfg.layout.n_inner
    n_out = env_cfg.layout.n_outer
    ids = list(range(n_in)) if ring == "inner" else list(range(n_in, n_in + n_out))
    third = len(ids) // 3
    plans = [ids[k * third :] + ids[: k * third] for k in range(3)]
    teams = [[0, 1, 2], [3, 4, 5], [6, 7, 8, 9]]
    next_poi = [0, 0, 0]
    pois = env.pois[0]
    for _ in range(env_cfg.episode_length):
        here = env.positions[0]
        actions = torch.zeros(10, 2)
        for k, team in enumerate(teams):
            target = pois[plans[k][next_poi[k]]]
            if (target - here[team]).norm(dim=-1).max() < 0.5 and next_poi[k] + 1 < third:
                next_poi[k] += 1
                target = pois[plans[k][next_poi[k]]]
            v = target - here[team]
            actions[team] = v / v.abs().amax(-1, keepdim=True).clamp_min(1.0)
        out = env.step(actions.unsqueeze(0))
    return float(out.objective[0]), int((env.best_scores[0] > 0).sum())


def test_concentric_episode_length_makes_the_outer_ring_the_better_and_harder_plan():
    normal = _config(["experiment=concentric"]).env
    inner_g, inner_n = _scripted_objective(normal, "inner")
    outer_g, outer_n = _scripted_objective(normal, "outer")
    assert outer_g > inner_g > 0  # the outer ring is worth leaving the inner one for
    assert max(inner_n, outer_n) <= 12 // 2  # no plan observes more than half of the POIs
    reversed_env = _config(["experiment=concentric_reversed"]).env
    r_inner, _ = _scripted_objective(reversed_env, "inner")
    r_outer, _ = _scripted_objective(reversed_env, "outer")
    assert r_inner > r_outer > 0


def test_refit_schedule():
    def due(every, growth, upto):
        return {k for k in range(1, upto + 1) if fit_due(k, every, growth)}

    assert due(5, 2.0, 300) == {5, 15, 35, 75, 155}
    assert due(10, 1.0, 35) == {10, 20, 30}
    assert due(0, 1.0, 100) == set()
    assert due(2, 1.5, 20) == {2, 5, 10, 16}  # 2, +3, +4.5 (round 9.5 -> 10), +6.75 -> 16.25


def test_trainer_refits_on_the_schedule(tmp_path, monkeypatch):
    from egr_gp.training.trainer import Trainer

    config = _config(
        [
            "env.n_rovers=3",
            "env.episode_length=4",
            "env.layout.n_pois=3",
            "trainer.iterations=12",
            "trainer.batch_size=2",
            "trainer.progress=false",
            "trainer.posterior_maps=[]",
            "model.n_inducing=8",
            "model.fit_every=2",
            "model.fit_growth=2",
            "model.fit_points=16",
            "model.fit_steps=1",
        ]
    )
    trainer = Trainer(config, tmp_path)
    fitted = []
    real_fit = trainer.model.fit
    monkeypatch.setattr(
        trainer.model, "fit", lambda: (fitted.append(trainer.iteration_index + 1), real_fit())
    )
    trainer.run()
    assert fitted == [2, 6]  # intervals 2, 4 (then 8 would be 14 > 12)


def test_resume_auto_starts_then_continues(tmp_path):
    base = [
        "env.n_rovers=3",
        "env.episode_length=5",
        "env.layout.n_pois=3",
        "reward=dpp",
        "trainer.batch_size=4",
        "trainer.progress=false",
        "trainer.checkpoint_every=2",
        "resume=auto",
    ]
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        first = compose("config", overrides=[*base, "trainer.iterations=3"])
        longer = compose("config", overrides=[*base, "trainer.iterations=5"])
    rows = cli.run(first, tmp_path / "run")  # no checkpoint yet: starts
    assert len(rows) == 3
    rows = cli.run(longer, tmp_path / "run")  # checkpoint: continues from iteration 3
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3, 4]
    straight = cli.run(longer, tmp_path / "straight")
    assert [r["objective_mean"] for r in rows] == [r["objective_mean"] for r in straight]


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
            assert "env.layout.coupling=2,9" in sweep["overrides"], name
    # issue 19, item 3: EGR as the paper writes it, the search's two selections, the NN baseline,
    # D++, D and G on the question's world, on uniform and on the rings (the team GP's cost keeps
    # it off the coupling sweep)
    table = Path(__file__).parents[2] / "results" / "search" / f"{credit_search.WORLD}.csv"
    selected = credit_search.select(credit_search.read_table(table))
    rows = {"egr_sparse", "nn", "dpp", "d", "g", selected["rover_local"], selected["team"]}
    assert rows == {"egr_sparse", "egr_local_eq4", "egr_team_botorch", "nn", "dpp", "d", "g"}
    for world in ("uniform", "uniform_tight", "concentric", "concentric_reversed"):
        # a sweep and the parts of its grid
        parts = [s for n, s in paper["sweeps"].items() if n == world or s.get("group") == world]
        over = [o for s in parts for o in s["overrides"] if o.startswith("method=")]
        assert {m for o in over for m in o[7:].split(",")} == rows, world
    # the coupling sweep: the rover-local selection, not the team's (its cost; paper.yaml)
    parts = [s for n, s in paper["sweeps"].items() if "coupling_sweep" in (n, s.get("group"))]
    over = [o for s in parts for o in s["overrides"] if o.startswith("method=")]
    methods = {m for o in over for m in o[7:].split(",")}
    assert methods == rows - {selected["team"], "g"}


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


def test_posterior_maps_equal_direct_queries_of_a_lone_rover():
    """The map at a grid point is the model's prediction for features built by hand:
    [x / W, y / H, (1 + n) / (N + K)] for a rover alone with n partners (position_count)."""
    cfg = RoverEnvConfig(n_rovers=4, layout=UniformLayoutConfig(n_pois=3))
    env = RoverEnv(cfg, batch_size=2)
    env.reset(seed=3)
    model = SparseGPRewardModel(4, 3, SparseGPConfig(n_inducing=16, seed=0))
    gen = torch.Generator().manual_seed(0)
    model.observe(
        torch.rand(4, 50, 3, generator=gen, dtype=torch.float64),
        torch.rand(4, 50, generator=gen, dtype=torch.float64),
    )
    k, res = 3, 5
    maps = posterior_maps(model, env, FeatureConfig(), max_partners=k, n_max=2, resolution=res)
    assert maps.std.shape == (4, 3, res, res)
    iy, ix = 3, 1
    x, y = float(maps.xs[ix]), float(maps.ys[iy])
    for n in range(3):
        feats = torch.tensor([[x / 30.0, y / 30.0, (1 + n) / (4 + k)]], dtype=torch.float64)
        mean, std = model.predict(feats.expand(4, 1, 3).contiguous())
        torch.testing.assert_close(maps.std[:, n, iy, ix], std[:, 0].float(), atol=2e-3, rtol=0)
        torch.testing.assert_close(maps.mean[:, n, iy, ix], mean[:, 0].float(), atol=2e-3, rtol=0)
    # where the data went (high count feature here) the std is lower than at the prior
    assert float(maps.std.max()) <= 1.0 + 1e-3


def test_egr_run_saves_posterior_maps_at_the_requested_fractions(tmp_path):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "env.n_rovers=3",
                "env.episode_length=4",
                "env.layout.n_pois=3",
                "env.layout.coupling=3",
                "trainer.iterations=4",
                "trainer.batch_size=2",
                "trainer.progress=false",
                "trainer.posterior_maps=[0,0.5,1]",
                "trainer.map_resolution=6",
                "model.n_inducing=8",
                "model.fit_every=0",
            ],
        )
    cli.run(cfg, tmp_path)
    saved = torch.load(tmp_path / "posterior_maps.pt", weights_only=True)
    assert [s["iteration"] for s in saved["snapshots"]] == [1, 2, 4]
    assert saved["snapshots"][0]["std"].shape == (3, 3, 6, 6)  # agents, 0..c-1 partners, grid
    # data only shrink the posterior: the last snapshot's mean std is below the first's
    first, last = (saved["snapshots"][i]["std"].float().mean() for i in (0, -1))
    assert last < first


@pytest.mark.slow
def test_uniform_tight_is_calibrated_the_untrained_policy_rarely_observes_a_poi():
    """Criterion 1 of experiment=uniform_tight (egr_gp.training.calibration), on the reported
    seeds: at most 0.05 POIs observed per episode by the untrained policies (B = 256)."""
    from egr_gp.training.calibration import MAX_UNTRAINED_POIS, untrained_observations

    rates = []
    for seed in range(10):
        config = _config(["experiment=uniform_tight", f"trainer.seed={seed}"])
        assert config.env.layout.rover_start == "perimeter" and config.env.layout.margin == 5.0
        rates.append(untrained_observations(config))
    assert max(rates) <= MAX_UNTRAINED_POIS, rates
    paper = _config(["experiment=uniform", "trainer.seed=0"])  # the paper's world does not pose it
    assert untrained_observations(paper) > MAX_UNTRAINED_POIS


def test_calibration_command_prints_one_json_line_and_refuses_bad_seeds(capsys):
    import json

    from egr_gp.training import calibration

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
