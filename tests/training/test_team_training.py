"""The team model and the poi_relative features in training: the group options compose and
validate, a run of each writes every column, resumes to the bit and trains on the seed axis as
its separate runs, bad combinations are refused naming the field, and the posterior maps read
the POIs and the team model."""

from __future__ import annotations

import csv
import dataclasses
import math
import sys

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig
from egr_gp.models import SparseGPConfig, SparseGPRewardModel, TeamGPConfig, TeamGPRewardModel
from egr_gp.report.runs import method_of
from egr_gp.shaping import TeamCounterfactuals
from egr_gp.shaping.features import FeatureConfig
from egr_gp.training import cli
from egr_gp.training import metrics as M
from egr_gp.training.analysis import posterior_maps
from egr_gp.training.config import validate_config
from egr_gp.training.trainer import Trainer

# coupling 2 in a small world: the untrained rovers meet at POIs (G > 0), so the team GP fits
TINY = [
    "experiment=none",
    "env.n_rovers=3",
    "env.episode_length=6",
    "env.layout.n_pois=3",
    "env.layout.coupling=2",
    "env.layout.radius_range=[4.0,6.0]",
    "env.world_width=12",
    "env.world_height=12",
    "trainer.iterations=3",
    "trainer.batch_size=4",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.posterior_maps=[]",
    "trainer.threads=1",
    "trainer.diagnostics=true",
]
SMALL_GP = ["model.n_inducing=16", "model.fit_every=1"]  # the sparse and team GPs' fields
TEAM = [*TINY, "method=egr_team_botorch", "model.priors=none", *SMALL_GP]  # flat priors
# as in tests/training/test_seed_axis.py: the diagnostics' second backward pass and means over
# strided model outputs keep to 1e-6, not to the bit
METRIC_TOLERANCE = {"diag_grad_cosine", "diag_gminus_rmse", "diag_gplus_rmse", "posterior_std_mean"}


def _compose(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _config(overrides):
    return OmegaConf.to_object(_compose(overrides))


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def _assert_same_run(a, b, iterations=3):
    rows_a, rows_b = _metrics(a), _metrics(b)
    assert len(rows_a) == len(rows_b) == iterations
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert ra.keys() == rb.keys()
        for key in set(ra) - {M.WALL_TIME}:
            if key in METRIC_TOLERANCE and ra[key] and rb[key]:
                assert math.isclose(float(ra[key]), float(rb[key]), rel_tol=1e-6), key
            else:
                assert ra[key] == rb[key], (key, ra[key], rb[key])
    state_a, state_b = (
        torch.load(d / "checkpoints" / "last.pt", weights_only=True) for d in (a, b)
    )
    for name, value in state_b["policy"].items():
        assert torch.equal(state_a["policy"][name], value), name
    model_a, model_b = state_a["model"], state_b["model"]
    for key in ("S", "r", "y_scale", "x_held", "y_held"):
        assert torch.equal(model_a[key], model_b[key]), key
    for key, value in model_b["hypers"].items():
        assert torch.equal(model_a["hypers"][key], value), key
    assert model_a["n_fits"] == model_b["n_fits"] == iterations
    assert state_a["config"] == state_b["config"]


# -- composition and checks ---------------------------------------------------------------------


def test_the_team_options_compose_to_the_team_model_and_validate():
    cfg = _compose(["experiment=none", "method=egr_team_botorch"])
    assert OmegaConf.to_container(cfg.model) == dataclasses.asdict(TeamGPConfig(priors="botorch"))
    config = OmegaConf.to_object(cfg)
    assert type(config.model) is TeamGPConfig
    assert config.reward.kind == "egr_team" and config.reward.features.kind == "poi_relative"
    assert config.reward.anchored
    validate_config(config)
    # with the default (position_count) features, too
    plain = _config(["method=egr_team_botorch", "reward.features.kind=position_count"])
    assert plain.reward.features.kind == "position_count"
    validate_config(plain)
    # the report names it by its reward kind, not egr_team_team
    assert method_of(OmegaConf.to_container(cfg)) == "egr_team"


def test_the_rover_local_method_is_the_sparse_gp_over_poi_relative_features():
    config = _config(["method=egr_local"])
    assert config.reward.kind == "egr" and type(config.model) is SparseGPConfig
    assert config.reward.features == FeatureConfig(kind="poi_relative")
    validate_config(config)
    assert method_of(dataclasses.asdict(config)) == "egr_sparse"


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["method=egr_sparse", "model=team"],
            r"reward.kind=egr needs a GP per rover.*model.kind='team'",
        ),
        (
            ["method=egr_sparse", "reward.kind=egr_team", "reward.features.kind=poi_relative"],
            r"reward.kind=egr_team needs model=team.*'sparse'",
        ),
        (
            ["method=egr_exact", "reward.kind=egr_team", "reward.features.kind=poi_relative"],
            r"reward.kind=egr_team needs model=team.*'exact'",
        ),
        (
            ["method=egr_team_botorch", "reward.features.kind=sensors"],
            r"^reward.features.kind must be one of \('position_count', 'poi_relative', "
            r"'poi_occupancy'\) for reward.kind=egr_team",
        ),
        (
            ["method=egr_team_botorch", "reward.estimated_g=true"],
            r"^reward.estimated_g=true is eq. 4",
        ),
        (["method=egr_sparse", "reward.anchored=false"], r"^reward.anchored=false is read only"),
        (
            ["method=egr_team_botorch", "reward.plus_queries=needed"],  # TINY has the diagnostics
            r"^reward.plus_queries=needed leaves the z_\{\+n\} that Algorithm 1 does not read",
        ),
        (
            ["method=dpp", "reward.plus_queries=needed"],
            r"^reward.plus_queries=needed is read only by the learned models "
            r"\(reward.kind=nn\|egr\|egr_team\|d_team\), not by reward.kind=dpp",
        ),
        (
            ["method=egr_sparse", "reward.plus_queries=needed"],  # TINY has the diagnostics
            r"^reward.plus_queries=needed leaves the z_\{\+n\} that Algorithm 1 does not read",
        ),
        (
            ["method=egr_team_botorch", "reward.plus_queries=near"],
            r"^reward.plus_queries must be one of",
        ),
        (
            ["method=egr_team_botorch", "model.n_inducing=0"],
            r"^model.n_inducing must be >= 1, got 0",
        ),
        (["method=egr_team_botorch", "model.priors=flat"], r"^model.priors must be one of"),
        (["method=egr_team_botorch", "model.fit_capacity=0"], r"^model.fit_capacity must be >= 1"),
        (["method=egr_team_botorch", "reward.timing=increment"], r"^reward.timing must be one of"),
        (
            ["method=egr_local", "reward.features.distance_cap=0"],
            r"^reward.features.distance_cap must be > 0, got 0",
        ),
        (["reward.features.kind=grid"], r"^reward.features.kind must be one of \('position_c"),
    ],
)
def test_bad_combinations_are_refused_naming_the_field(tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        cli.run(_compose([*TINY, *overrides]), tmp_path / "run")
    assert not (tmp_path / "run").exists()  # nothing written


@pytest.mark.parametrize(
    "overrides",
    [
        ["method=egr_sparse", "reward.plus_queries=needed"],  # TINY has the diagnostics
        ["method=egr_team_botorch", "reward.plus_queries=needed"],
        ["method=egr_sparse", "reward.kind=egr_team", "reward.features.kind=poi_relative"],
    ],
)
def test_a_trainer_built_directly_refuses_what_the_config_checks_refuse(tmp_path, overrides):
    """Without cli.run's checks (a Trainer from Python), the reward/model pairing and
    plus_queries are still checked, with the config checks' own message."""
    cfg = _config([*TINY, *overrides])
    with pytest.raises(ValueError) as from_cli:
        cli.run(_compose([*TINY, *overrides]), tmp_path / "cli")
    with pytest.raises(ValueError) as direct:
        Trainer(cfg, tmp_path / "direct")
    assert str(direct.value) == str(from_cli.value)


def test_the_command_line_refuses_the_team_model_for_per_rover_egr(tmp_path, monkeypatch, capsys):
    run_dir = tmp_path / "run"
    argv = ["egr-train", *TINY, "method=egr_sparse", "model=team", f"hydra.run.dir={run_dir}"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    assert "reward.kind=egr needs a GP per rover, model=exact|sparse" in capsys.readouterr().err
    assert not run_dir.exists()


# -- training -----------------------------------------------------------------------------------


def test_a_team_run_writes_every_column_and_fits_on_its_data(tmp_path):
    rows = cli.run(_compose(TEAM), tmp_path)
    (written,) = {tuple(r) for r in _metrics(tmp_path)}
    model_columns = tuple(c for c in written if c.startswith(M.MODEL_PREFIX))
    assert model_columns == M.TEAM_MODEL_COLUMNS
    for column in (M.OBJECTIVE, M.SHAPED_REWARD, M.G_MEAN, M.PARTNERS, M.POSTERIOR_STD):
        assert column in written
    assert set(M.DIAG_COLUMNS) <= set(written)
    for row in rows:
        for column in (*M.TEAM_MODEL_COLUMNS, M.SHAPED_REWARD, M.POSTERIOR_STD, M.PARTNERS):
            assert math.isfinite(row[column]), column
        for column in (M.DIAG_GMINUS_RMSE, M.DIAG_GMINUS_RMSE_TRIVIAL, M.DIAG_REWARD_SPEARMAN):
            assert math.isfinite(row[column]), column
    # one team model: B T steps per iteration, each step once (not once per rover)
    assert [r["model_n_seen"] for r in rows] == [24.0, 48.0, 72.0]
    assert sum(r[M.G_MEAN] for r in rows) > 0  # the data are informative ...
    assert rows[-1]["model_lengthscale"] != TeamGPConfig().lengthscale_init  # ... and fitted
    assert (tmp_path / "eval_trajectory.pt").is_file()


def test_team_d_is_g_less_the_team_models_anchored_counterfactual(tmp_path):
    """reward.kind=d_team: D with the team GP's G_hat(z_-i) (anchored), no stepping stones; the
    trainer's rewards are G(z) - g_minus of the team source on the same rollouts."""
    config = _config([*TEAM, "reward.kind=d_team"])
    trainer = Trainer(config, tmp_path)
    rows = trainer.run()
    assert all(M.PARTNERS not in r for r in rows)  # no Algorithm 1
    assert all(math.isfinite(r[M.DIAG_GMINUS_RMSE]) for r in rows)
    batch = trainer.rollout()
    cf = trainer.source(batch.rollout, minus=True, plus=False)
    assert cf.g_plus is None
    shaped = trainer.rule.shape(cf, trainer.n, 0.0)
    expected = (batch.rollout.g.double().unsqueeze(-1) - cf.g_minus).float()
    assert torch.equal(shaped.reward, expected)
    assert not torch.equal(cf.g_minus, batch.rollout.g.double().unsqueeze(-1).expand_as(cf.g_minus))


def test_a_team_run_resumes_to_the_bit(tmp_path):
    args = [*TEAM, "trainer.checkpoint_every=1"]
    cli.run(_compose(args), tmp_path / "whole")
    cli.run(_compose([*args, "trainer.iterations=2"]), tmp_path / "parts")
    (tmp_path / "parts" / "finished.json").unlink()  # as if killed after its checkpoint at 2
    cli.run(_compose([*args, "resume=auto"]), tmp_path / "parts")
    _assert_same_run(tmp_path / "parts", tmp_path / "whole")


@pytest.mark.slow
def test_team_seeds_on_the_seed_axis_train_and_resume_as_their_separate_runs(tmp_path):
    args = [*TEAM, "trainer.checkpoint_every=1", "trainer.seed=4"]
    batch = [*args, "trainer.seed_batch=2"]
    cli.run(_compose([*batch, "trainer.iterations=2"]), tmp_path / "batch")  # interrupted
    for seed in (4, 5):
        (tmp_path / "batch" / f"seed{seed}" / "finished.json").unlink()
    cli.run(_compose([*batch, "resume=auto"]), tmp_path / "batch")
    for seed in (4, 5):
        alone = [*args, f"trainer.seed={seed}"]
        cli.run(_compose(alone), tmp_path / f"alone{seed}")
        _assert_same_run(tmp_path / "batch" / f"seed{seed}", tmp_path / f"alone{seed}")
    a, b = (_metrics(tmp_path / f"alone{s}") for s in (4, 5))
    assert a[-1]["model_lengthscale"] != b[-1]["model_lengthscale"]  # each seed its own model


def test_plus_queries_where_stones_are_on_train_as_all_queries_on_the_seed_axis(tmp_path):
    """Stones near POIs on two seeds of the seed axis: plus_queries=stones (default) trains as
    plus_queries=all (objective, shaped reward, partners and G_hat(z_-i) to 1e-9, every
    iteration, both seeds); only the z_{+n} averages change, over fewer rover-steps."""
    args = [
        *TEAM,
        "reward.stones_near_pois=0.6",
        "trainer.seed_batch=2",
        "trainer.diagnostics=true",
    ]
    cli.run(_compose(args), tmp_path / "stones")
    cli.run(_compose([*args, "reward.plus_queries=all"]), tmp_path / "all")
    same = (M.OBJECTIVE, M.SHAPED_REWARD, M.PARTNERS, M.DIAG_GMINUS_RMSE, M.DIAG_REWARD_SPEARMAN)
    differ = 0
    for seed in (0, 1):
        a, b = (_metrics(tmp_path / q / f"seed{seed}") for q in ("stones", "all"))
        assert len(a) == len(b) == 3
        for ra, rb in zip(a, b, strict=True):
            for column in same:
                assert float(ra[column]) == pytest.approx(float(rb[column]), rel=1e-9, abs=1e-9)
            differ += ra[M.POSTERIOR_STD] != rb[M.POSTERIOR_STD]
    assert differ  # the std is averaged where stones are on only


@pytest.mark.parametrize("method", ["egr_sparse", "nn"])
def test_only_the_needed_plus_queries_train_as_every_query_on_the_seed_axis(tmp_path, method):
    """plus_queries=needed (per-rover models, no diagnostics) trains two seeds of the seed axis
    as the default that queries every z_{+n}: every metric of every iteration to 1e-9 (the NN's
    float32 outputs to 1e-5: other batches of queries round differently), the std's average
    aside (over the queried z_{+n} only)."""
    tol = 1e-9 if method == "egr_sparse" else 1e-5
    args = [
        *TINY,
        f"method={method}",
        *(SMALL_GP if method == "egr_sparse" else []),
        "trainer.seed_batch=2",
        "trainer.diagnostics=false",
    ]
    cli.run(_compose(args), tmp_path / "stones")
    cli.run(_compose([*args, "reward.plus_queries=needed"]), tmp_path / "needed")
    for seed in (0, 1):
        a, b = (_metrics(tmp_path / q / f"seed{seed}") for q in ("stones", "needed"))
        assert len(a) == len(b) == 3
        assert sum(float(r[M.G_MEAN]) for r in a) > 0  # the world is not empty
        for ra, rb in zip(a, b, strict=True):
            for column in ra.keys() - {M.POSTERIOR_STD, "wall_time"}:
                x, y = float(ra[column]), float(rb[column])
                same = x == pytest.approx(y, rel=tol, abs=tol) or math.isnan(x) and math.isnan(y)
                assert same, (column, ra["iteration"], x, y)


def test_the_trainer_gives_each_seed_one_team_model_of_one_group(tmp_path):
    trainer = Trainer(_config([*TEAM, "trainer.seed_batch=2"]), tmp_path / "a", seeds=[0, 1])
    assert len(trainer.models) == 2 and trainer.models[0] is not trainer.models[1]
    for source, model in zip(trainer.source.sources, trainer.models, strict=True):
        assert isinstance(source, TeamCounterfactuals) and source.model is model
        assert isinstance(model, TeamGPRewardModel) and model.n_groups == 1 and model.dim == 3
        assert source.anchored and source.max_partners == 2
    unanchored = Trainer(_config([*TEAM, "reward.anchored=false"]), tmp_path / "b")
    assert isinstance(unanchored.source, TeamCounterfactuals) and not unanchored.source.anchored


def test_the_rover_local_poi_relative_egr_trains_with_its_posterior_maps(tmp_path):
    over = [*TINY, "method=egr_local", *SMALL_GP, "trainer.posterior_maps=[0,1]"]
    over.append("trainer.map_resolution=5")
    rows = cli.run(_compose(over), tmp_path)
    assert len(rows) == 3
    assert all(
        math.isfinite(r[M.SHAPED_REWARD]) and math.isfinite(r[M.POSTERIOR_STD]) for r in rows
    )
    saved = torch.load(tmp_path / "posterior_maps.pt", weights_only=True)
    assert [s["iteration"] for s in saved["snapshots"]] == [1, 3]
    assert saved["snapshots"][0]["std"].shape == (3, 2, 5, 5)  # rovers, 0..c-1 partners, grid
    # the same model through the plain override of the sparse EGR
    config = _config([*TINY, "method=egr_sparse", "reward.features.kind=poi_relative"])
    assert config == _config([*TINY, "method=egr_local"])


# -- posterior maps -----------------------------------------------------------------------------


def _env(coupling=2):
    cfg = RoverEnvConfig(
        n_rovers=3,
        world_width=12.0,
        world_height=12.0,
        layout=UniformLayoutConfig(n_pois=1, coupling=coupling, radius_range=[3.0, 3.0]),
    )
    env = RoverEnv(cfg, batch_size=1)
    env.reset(seed=2)
    return env


def _poi_relative_state(env, x, y, n, caps=(2.0, 2.0)):
    """The poi_relative state, by hand, of a rover alone at (x, y) with n partners (one POI)."""
    (px, py), r, c = env.pois[0, 0].tolist(), float(env.radius[0, 0]), float(env.coupling[0, 0])
    scaled = math.hypot(x - px, y - py) / r
    inside = float(scaled < 1)
    return [min(scaled, caps[0]) / caps[0], min(inside * (1 + n) / c, caps[1]) / caps[1], inside]


def _grid_points(maps, env):
    """(ix, iy) of one grid point inside the POI's radius and one outside."""
    (px, py), r = env.pois[0, 0].tolist(), float(env.radius[0, 0])
    dist = [[math.hypot(float(x) - px, float(y) - py) / r for x in maps.xs] for y in maps.ys]
    inside = min(
        ((ix, iy) for iy, row in enumerate(dist) for ix, d in enumerate(row)),
        key=lambda p: dist[p[1]][p[0]],
    )
    outside = next((ix, iy) for iy, row in enumerate(dist) for ix, d in enumerate(row) if d > 1.2)
    return inside, outside


def test_poi_relative_posterior_maps_are_the_lone_rovers_queries():
    env = _env()
    model = SparseGPRewardModel(3, 3, SparseGPConfig(n_inducing=16, fit_every=0))
    gen = torch.Generator().manual_seed(0)
    model.observe(
        torch.rand(3, 40, 3, generator=gen, dtype=torch.float64),
        torch.rand(3, 40, generator=gen, dtype=torch.float64),
    )
    features = FeatureConfig(kind="poi_relative")
    maps = posterior_maps(model, env, features, max_partners=2, n_max=1, resolution=7)
    assert maps.std.shape == (3, 2, 7, 7)
    for ix, iy in _grid_points(maps, env):
        x, y = float(maps.xs[ix]), float(maps.ys[iy])
        for n in range(2):
            state = torch.tensor([_poi_relative_state(env, x, y, n)], dtype=torch.float64)
            mean, std = model.predict(state.expand(3, 1, 3).contiguous())
            torch.testing.assert_close(maps.mean[:, n, iy, ix], mean[:, 0].float())
            torch.testing.assert_close(maps.std[:, n, iy, ix], std[:, 0].float())


def test_team_posterior_maps_are_f_at_the_lone_rovers_state():
    env = _env()
    model = TeamGPRewardModel(1, 3, TeamGPConfig(n_inducing=16, fit_every=0))
    gen = torch.Generator().manual_seed(1)
    model.observe(
        torch.rand(1, 40, 3, 3, generator=gen, dtype=torch.float64),
        torch.rand(1, 40, generator=gen, dtype=torch.float64),
    )
    features = FeatureConfig(kind="poi_relative")
    maps = posterior_maps(model, env, features, max_partners=2, n_max=1, resolution=7)
    assert maps.mean.shape == maps.std.shape == (1, 2, 7, 7)  # one f for every rover
    for ix, iy in _grid_points(maps, env):
        x, y = float(maps.xs[ix]), float(maps.ys[iy])
        for n in range(2):
            state = torch.tensor([[_poi_relative_state(env, x, y, n)]], dtype=torch.float64)
            mean, std = model.predict_f(state)
            torch.testing.assert_close(maps.mean[0, n, iy, ix], mean[0, 0].float())
            torch.testing.assert_close(maps.std[0, n, iy, ix], std[0, 0].float())
    two = TeamGPRewardModel(2, 3, TeamGPConfig(n_inducing=8))
    with pytest.raises(ValueError, match="the team model must have one group"):
        posterior_maps(two, env, features, max_partners=2, n_max=1, resolution=3)


def test_a_team_trainer_saves_its_posterior_maps_when_asked(tmp_path):
    trainer = Trainer(_config([*TEAM, "trainer.map_resolution=4"]), tmp_path)
    trainer.iteration()
    (path,) = trainer.save_posterior_maps()
    saved = torch.load(path, weights_only=True)
    assert saved["snapshots"][0]["std"].shape == (1, 2, 4, 4)
    assert torch.isfinite(saved["snapshots"][0]["std"].float()).all()
