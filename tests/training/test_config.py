"""The Hydra schema: one default per setting, typed group options, YAML that restates nothing."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import (
    ConcentricLayoutConfig,
    FileLayoutConfig,
    UniformLayoutConfig,
    layout_kinds,
    layout_spec,
)
from egr_gp.models import ExactGPConfig, SparseGPConfig, model_kinds, model_spec
from egr_gp.training import config as config_module
from egr_gp.training.config import (
    Config,
    RewardConfig,
    TrainerConfig,
    max_optimism,
    memory_estimates,
    validate_config,
)

CONF = Path(__file__).resolve().parents[2] / "conf"


def _compose(overrides=()):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.mark.parametrize("kind, schema", [("sparse", SparseGPConfig), ("exact", ExactGPConfig)])
def test_model_group_composes_exactly_the_model_configs_defaults(kind, schema):
    cfg = _compose(["experiment=none", f"model={kind}"])
    assert OmegaConf.to_container(cfg.model) == dataclasses.asdict(schema())
    assert type(OmegaConf.to_object(cfg).model) is schema


@pytest.mark.parametrize(
    "env, schema",
    [("uniform", UniformLayoutConfig), ("concentric", ConcentricLayoutConfig)],
)
def test_env_groups_compose_the_layout_schema_defaults(env, schema):
    cfg = OmegaConf.to_object(_compose([f"env={env}"]))
    assert cfg.env.layout == schema()
    obs = RoverEnv(cfg.env, batch_size=2).reset(seed=0)
    assert obs.shape == (2, cfg.env.n_rovers, 8)


def test_experiment_none_is_the_dataclass_defaults():
    cfg = OmegaConf.to_object(_compose(["experiment=none"]))
    assert cfg.env == RoverEnvConfig()
    assert cfg.reward == RewardConfig()
    assert cfg.trainer == TrainerConfig()
    assert cfg.model == SparseGPConfig()  # the default method's, egr_sparse
    assert cfg == Config(model=SparseGPConfig())


def test_file_layout_sets_only_its_path():
    cfg = OmegaConf.to_object(_compose(["env=file"]))
    assert cfg.env.layout == FileLayoutConfig(path="layout_files/four_corners.yaml")
    env = RoverEnv(cfg.env, batch_size=1)
    env.reset(seed=0)
    assert env.pois.shape == (1, 4, 2)


@pytest.mark.parametrize(
    "override, field",
    [
        ("env.layout.coupling=2.5", "env.layout.coupling"),
        ("env.layout.n_pois=abc", "env.layout.n_pois"),
        ("env.layout.n_inner=4", "n_inner"),  # a concentric field on the uniform layout
        ("model.capacity=10", "capacity"),  # an exact-GP field on the sparse model
        ("model.n_inducing=1.5", "model.n_inducing"),
    ],
)
def test_typed_groups_refuse_wrong_types_and_foreign_fields(override, field):
    with pytest.raises(ConfigCompositionException) as err:
        _compose([override])
    assert field in str(err.value.__cause__) or field in str(err.value)


def test_layout_fields_override_and_are_checked():
    cfg = OmegaConf.to_object(
        _compose(["env=concentric", "env.layout.n_inner=4", "env.layout.outer_value=30"])
    )
    env = RoverEnv(cfg.env)
    env.reset(seed=0)
    assert env.pois.shape[1] == 10 and env.values[0, -1].item() == 30.0


def _schema_defaults() -> dict[str, dict]:
    """Each group option's YAML file with its schema, as plain defaults (the registered kinds
    are stored options without a YAML file; four_corners is the file layout's schema)."""
    envs = ("uniform", "concentric", "file")
    return {
        "env/layout/four_corners.yaml": dataclasses.asdict(FileLayoutConfig()),
        **{f"env/{k}.yaml": dataclasses.asdict(RoverEnvConfig()) for k in envs},
        "trainer/default.yaml": dataclasses.asdict(TrainerConfig()),
        **{
            f"reward/{p.stem}.yaml": dataclasses.asdict(RewardConfig())
            for p in (CONF / "reward").glob("*.yaml")
        },
    }


def test_no_yaml_file_shadows_a_registered_kind():
    """A stored option (``model/<kind>``, ``env/layout/<kind>``) is shadowed by a YAML file of
    its name; the registered kinds have none, and every option composes its own schema."""
    kinds = {"model": model_kinds(), "env/layout": layout_kinds()}
    for group, names in kinds.items():
        assert not [k for k in names if (CONF / group / f"{k}.yaml").exists()], group
    for kind, schema in {k: model_spec(k).config for k in model_kinds()}.items():
        cfg = OmegaConf.to_object(_compose(["experiment=none", f"model={kind}"]))
        assert type(cfg.model) is schema and cfg.model == schema()
    for kind in ("uniform", "concentric"):
        cfg = OmegaConf.to_object(_compose(["experiment=none", f"env/layout={kind}"]))
        assert cfg.env.layout == layout_spec(kind).config()


@pytest.mark.parametrize("path", sorted(_schema_defaults()))
def test_group_option_yaml_sets_only_what_differs_from_its_schema(path):
    data = yaml.safe_load((CONF / path).read_text()) or {}
    defaults = _schema_defaults()[path]
    # an option's `kind` is its identity (the reward options), not a restated setting
    restated = {
        k: v
        for k, v in data.items()
        if k not in ("defaults", "kind") and k in defaults and defaults[k] == v
    }
    assert not restated, f"{path} restates schema defaults {restated}"


def _validated(overrides=()):
    config = OmegaConf.to_object(_compose(overrides))
    validate_config(config)
    return config


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
@pytest.mark.parametrize("method", ["egr_sparse", "egr_exact", "dpp"])
def test_every_experiment_passes_the_range_and_memory_checks(experiment, method):
    _validated([f"experiment={experiment}", f"method={method}"])


@pytest.mark.parametrize(
    "override, what",
    [
        ("model.n_inducing=100000", "its sparse GPs' statistics"),
        ("trainer.batch_size=100000000", "its rollouts"),
        ("trainer.map_resolution=20000", "its posterior maps"),
    ],
)
def test_memory_sized_settings_are_refused_with_the_estimate(override, what):
    """Each of these raised an allocator RuntimeError (or was killed) after the run began."""
    with pytest.raises(ValueError) as err:
        _validated([override])
    message = str(err.value)
    assert re.fullmatch(
        rf"{re.escape(override)} needs about [\d,.]+ GiB for {what}, more than this machine's "
        r"[\d,.]+ GiB of memory; lower it",
        message,
    ), message
    need, have = (float(x.replace(",", "")) for x in re.findall(r"([\d,.]+) GiB", message))
    assert need > have


@pytest.mark.parametrize(
    "overrides, setting, what",
    [
        (["model.n_inducing=100000"], "model.n_inducing=100000", "its team GPs' statistics"),
        (
            ["model.n_inducing=4000", "trainer.batch_size=20000"],
            "model.n_inducing=4000 with trainer.batch_size=20000",
            "its team GP's features of a batch",
        ),
        (["trainer.map_resolution=20000"], "trainer.map_resolution=20000", "its posterior maps"),
    ],
)
def test_memory_sized_team_gp_settings_are_refused_with_the_estimate(
    monkeypatch, overrides, setting, what
):
    """The memory check covered the sparse GP only: model.n_inducing=100000 raised an allocator
    RuntimeError when the team GP allocated its statistics."""
    monkeypatch.setattr(config_module, "device_memory", lambda device: (8 * 2**30, "8 GiB's"))
    with pytest.raises(ValueError) as err:
        _validated(["method=egr_team_botorch", *overrides])
    assert re.fullmatch(
        rf"{re.escape(setting)} needs about [\d,.]+ GiB for {what}, more than 8 GiB's 8.0 GiB "
        r"of memory; lower it",
        str(err.value),
    ), str(err.value)
    _validated(["method=egr_team_botorch"])  # the shipped settings fit


def test_the_team_gp_estimates_count_its_statistics_and_features():
    config = OmegaConf.to_object(
        _compose(["method=egr_team_botorch", "model.n_inducing=1000", "trainer.seed_batch=2"])
    )
    need = {s: b for s, b, _ in memory_estimates(config, n_pois=18)}
    b, t, n = config.trainer.batch_size, config.env.episode_length, config.env.n_rovers
    # S of each of the 2 seeds, and C_UU, its Cholesky factor and Q of one: float64 1000 x 1000
    assert need["model.n_inducing=1000"] == 8 * (2 + 3) * 1000 * 1000
    assert need[f"model.n_inducing=1000 with trainer.batch_size={b}"] == 8 * b * t * n * 1000


@pytest.mark.parametrize(
    "method", ["method=egr_sparse", "method=egr_exact", "method=egr_team_botorch"]
)
@pytest.mark.parametrize("alpha", ["1e308", "1e37"])
def test_an_optimism_that_overflows_the_returns_is_refused_naming_reward_alpha(method, alpha):
    """reward.alpha=1e308 was reported as 'actions must not be NaN': alpha * std was inf (1e37:
    the float32 returns were), the advantages NaN, then the actions."""
    with pytest.raises(ValueError) as err:
        _validated([method, f"reward.alpha={alpha}"])
    assert re.match(
        rf"reward.alpha must be in \[0, [\d.e+]+\], got {re.escape(repr(float(alpha)))}: alpha x "
        r"reward.std_range\[1\]=1.2 x the std unit",
        str(err.value),
    ), str(err.value)


def test_the_optimism_bound_follows_the_std_range_units_and_episode_length():
    absolute = OmegaConf.to_object(
        _compose(
            [
                "method=egr_sparse",
                "reward.std_units=absolute",
                "reward.std_range=[0.5,2.0]",
                "env.episode_length=40",
            ]
        )
    )
    fmax = float(torch.finfo(torch.float32).max)
    b, n = absolute.trainer.batch_size, absolute.env.n_rovers
    assert max_optimism(absolute, total_value=50.0) == fmax / (4 * b * 40 * n * 2.0)
    scaled = OmegaConf.to_object(_compose(["method=egr_sparse", "reward.std_units=reward_scale"]))
    t, hi = scaled.env.episode_length, scaled.reward.std_range[1]
    t *= scaled.trainer.batch_size * scaled.env.n_rovers  # every reward of a batch
    assert max_optimism(scaled, total_value=50.0) == fmax / (4 * t * hi * 50.0)
    fixed = OmegaConf.to_object(
        _compose(["method=egr_sparse", "reward.std_units=reward_scale", "model.reward_scale=1e3"])
    )
    assert max_optimism(fixed, total_value=50.0) == fmax / (4 * t * hi * 1e3)
    _validated(["method=dpp", "reward.alpha=1e308"])  # no GP: alpha scales nothing


def test_the_memory_check_compares_against_the_device_memory(monkeypatch):
    config = OmegaConf.to_object(_compose(["trainer.batch_size=4096"]))
    need = dict((s, b) for s, b, _ in memory_estimates(config, n_pois=18))
    rollout = need["trainer.batch_size=4096"]
    assert 2**20 < rollout < 2**40  # B N (16 (T + 1) + 64 T + 24 (P + N)) bytes
    monkeypatch.setattr(config_module, "device_memory", lambda device: (rollout - 1, "tiny's"))
    with pytest.raises(ValueError, match="trainer.batch_size=4096 needs about .* than tiny's"):
        validate_config(config)
    monkeypatch.setattr(config_module, "device_memory", lambda device: (rollout + 1, "tiny's"))
    monkeypatch.setattr(config_module, "memory_estimates", lambda c, n: [("x", rollout, "y")])
    validate_config(config)  # what fits passes


@pytest.mark.parametrize(
    "override, field",
    [
        ("env.world_width=1e39", "env.world_width"),
        ("env.min_dist=1e39", "env.min_dist"),
        ("env.layout.value_range=[1,1e39]", "env.layout.value_range"),
        ("trainer.lr=1e39", "trainer.lr"),
        ("reward.features.count_radius=1e39", "reward.features.count_radius"),
    ],
)
def test_values_beyond_float32_are_refused_by_name(override, field):
    with pytest.raises(ValueError, match=rf"^{re.escape(field)} must be within the float32 range"):
        _validated([override])


def test_a_file_layout_is_read_and_checked_before_the_run(tmp_path):
    path = tmp_path / "world.yaml"
    path.write_text("pois:\n  - {x: 5, y: 5, value: 1.0e+39}\n")
    with pytest.raises(ValueError, match=r"pois\[0\].value must be within the float32 range"):
        _validated(["env=file", f"env.layout.path={path}"])
    path.write_text("pois:\n  - {x: 5, y: 5}\n  - {x: 6, y: 6, x: 7}\n")
    with pytest.raises(ValueError, match=f"{re.escape(str(path))} gives the key 'x' twice"):
        _validated(["env=file", f"env.layout.path={path}"])
    path.write_text("pois:\n  - {x: 5, y: 5, radus: 12}\n")  # a typo took the default radius
    with pytest.raises(ValueError, match=r"pois\[0\]: unknown key 'radus'; the allowed keys"):
        _validated(["env=file", f"env.layout.path={path}"])


@pytest.mark.parametrize(
    "overrides, top",
    [
        ([], "18"),  # 18 POIs of value 1, min_dist 1, 1/d
        (["env.sensor_density=inverse_sq", "env.min_dist=0.5"], "72"),  # 18 / 0.5^2
        (["env=concentric"], "120"),  # 6 x 5 + 6 x 15
        (["env=file"], "26"),  # four_corners.yaml: 5 + 10 + 3 + 8
    ],
)
def test_stones_near_pois_no_sensor_can_reach_is_refused(overrides, top):
    """1e300 silently turned the stepping stones off: no rover ever reads that much."""
    _validated([*overrides, f"reward.stones_near_pois={top}"])  # reachable: all POIs together
    with pytest.raises(ValueError) as err:
        _validated([*overrides, "reward.stones_near_pois=1e300"])
    assert str(err.value).startswith("reward.stones_near_pois=1e+300 is above the largest")
    assert f"can read in this world, {top} " in str(err.value)
    with pytest.raises(ValueError, match="reward.stones_near_pois"):
        _validated([*overrides, f"reward.stones_near_pois={float(top) * 1.001}"])


@pytest.mark.parametrize("seed", [2**63, 99999999999999999999, -1])
def test_seeds_beyond_int64_are_refused(seed):
    with pytest.raises(ValueError, match=r"trainer.seed must be an integer in \[0, 2\^63 - 3\]"):
        _validated([f"trainer.seed={seed}"])


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
@pytest.mark.parametrize("method", ["egr_team_botorch", "egr_local"])
def test_every_experiment_passes_the_checks_with_the_team_and_poi_relative_methods(
    experiment, method
):
    config = _validated([f"experiment={experiment}", f"method={method}"])
    assert config.reward.features.kind == "poi_relative"
    team = method == "egr_team_botorch"
    assert config.model.kind == ("team" if team else "sparse")


def test_the_team_model_option_is_its_schema():
    from egr_gp.models import TeamGPConfig

    cfg = _compose(["experiment=none", "method=egr_team_botorch", "model.priors=none"])
    assert OmegaConf.to_container(cfg.model) == dataclasses.asdict(TeamGPConfig())
    assert type(OmegaConf.to_object(cfg).model) is TeamGPConfig


def test_the_reward_config_documents_and_defaults_anchored():
    assert RewardConfig().anchored is True
    assert "anchored:" in RewardConfig.__doc__
    assert RewardConfig().plus_queries == "stones" and "plus_queries:" in RewardConfig.__doc__
