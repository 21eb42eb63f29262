"""The paper's experiment presets, the method group, the refit schedule, resume=auto, the
reproduction profiles and the posterior maps."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig
from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import fit_due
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
            "experiment=none",
            "env.n_rovers=3",
            "env.episode_length=4",
            "env.layout.n_pois=3",
            "trainer.iterations=12",
            "trainer.batch_size=2",
            "trainer.progress=false",
            "trainer.figures=false",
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
        "experiment=none",
        "env.n_rovers=3",
        "env.episode_length=5",
        "env.layout.n_pois=3",
        "method=dpp",
        "trainer.batch_size=4",
        "trainer.progress=false",
        "trainer.figures=false",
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


def test_posterior_maps_equal_direct_queries_of_a_lone_rover():
    """The map at a grid point is the model's prediction for features built by hand:
    [x / W, y / H, (1 + n) / (N + K)] for a rover alone with n partners (position_count)."""
    cfg = RoverEnvConfig(n_rovers=4, layout=UniformLayoutConfig(n_pois=3))
    env = RoverEnv(cfg, batch_size=2)
    env.reset(seed=3)
    model = SparseGPRewardModel(4, 3, SparseGPConfig(n_inducing=16))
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


@pytest.mark.parametrize("kind", ["position_count", "poi_relative", "poi_occupancy", "sensors"])
def test_every_agents_map_is_its_model_at_its_own_lone_state(kind):
    """A slow reference: for each agent i its own world per grid point (rover i there, the
    others far away) and rover i's features in it; the maps ask each model at the same states."""
    from egr_gp.domain.sensors import rover_sensors
    from egr_gp.shaping.features import PoiSites, counterfactual_features
    from egr_gp.training.analysis import _FAR

    cfg = RoverEnvConfig(n_rovers=5, layout=UniformLayoutConfig(n_pois=3))
    env = RoverEnv(cfg, batch_size=2)
    env.reset(seed=4)
    features = FeatureConfig(kind=kind)
    dim = {"sensors": 8, "poi_occupancy": 4}.get(kind, 3)
    model = SparseGPRewardModel(5, dim, SparseGPConfig(n_inducing=12))
    gen = torch.Generator().manual_seed(2)
    model.observe(
        torch.rand(5, 60, dim, generator=gen, dtype=torch.float64),
        torch.rand(5, 60, generator=gen, dtype=torch.float64),
    )
    k, n_max, res = 3, 2, 4
    maps = posterior_maps(model, env, features, max_partners=k, n_max=n_max, resolution=res)
    for i in range(5):
        for iy in range(res):
            for ix in range(res):
                positions = torch.full((1, 5, 2), _FAR)
                positions[0, i] = torch.stack([maps.xs[ix], maps.ys[iy]])
                obs = rover_sensors(positions, env.pois[:1], env.values[:1], min_dist=cfg.min_dist)
                x, _, x_plus = counterfactual_features(
                    features,
                    positions,
                    obs,
                    k,
                    world=(cfg.world_width, cfg.world_height),
                    min_dist=cfg.min_dist,
                    layout=PoiSites(env.pois[:1], env.radius[:1], env.coupling[:1]),
                )
                states = torch.cat([x[0, i][None], x_plus[0, i, :n_max]]).double()  # [n_max+1, D]
                every = states.expand(5, *states.shape).contiguous()
                mean, std = model.predict(every)
                torch.testing.assert_close(maps.mean[i, :, iy, ix], mean[i].float())
                torch.testing.assert_close(maps.std[i, :, iy, ix], std[i].float())


def test_egr_run_saves_posterior_maps_at_the_requested_fractions(tmp_path):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "experiment=none",
                "env.n_rovers=3",
                "env.episode_length=4",
                "env.layout.n_pois=3",
                "env.layout.coupling=3",
                "trainer.iterations=4",
                "trainer.batch_size=2",
                "trainer.progress=false",
                "trainer.figures=false",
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
