"""The Hydra schema: one default per setting, typed group options, YAML that restates nothing,
and renamed keys refused with the new name."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import ConcentricLayoutConfig, FileLayoutConfig, UniformLayoutConfig
from egr_gp.models import ExactGPConfig, SparseGPConfig
from egr_gp.training.cli import renamed_keys_in
from egr_gp.training.config import Config, RewardConfig, TrainerConfig

CONF = Path(__file__).resolve().parents[2] / "conf"


def _compose(overrides=()):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.mark.parametrize("kind, schema", [("sparse", SparseGPConfig), ("exact", ExactGPConfig)])
def test_model_group_composes_exactly_the_model_configs_defaults(kind, schema):
    cfg = _compose([f"model={kind}"])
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


def test_the_bare_config_is_the_dataclass_defaults():
    cfg = OmegaConf.to_object(_compose())
    assert cfg.env == RoverEnvConfig()
    assert cfg.reward == RewardConfig()
    assert cfg.trainer == TrainerConfig()
    assert cfg.model == SparseGPConfig()
    assert cfg == Config()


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
    """Each group option's schema, as plain defaults."""
    gp = {"exact": ExactGPConfig(), "sparse": SparseGPConfig()}
    layouts = {
        "uniform": UniformLayoutConfig(),
        "concentric": ConcentricLayoutConfig(),
        "file": FileLayoutConfig(),
    }
    return {
        **{f"model/{k}.yaml": dataclasses.asdict(v) for k, v in gp.items()},
        **{f"env/layout/{k}.yaml": dataclasses.asdict(v) for k, v in layouts.items()},
        **{f"env/{k}.yaml": dataclasses.asdict(RoverEnvConfig()) for k in layouts},
        "trainer/default.yaml": dataclasses.asdict(TrainerConfig()),
        **{
            f"reward/{p.stem}.yaml": dataclasses.asdict(RewardConfig())
            for p in (CONF / "reward").glob("*.yaml")
        },
    }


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


def test_renamed_keys_name_the_new_key():
    assert renamed_keys_in(["model.policy=reservoir"]) == [
        "model.policy was renamed model.memory_policy: use model.memory_policy=..."
    ]
    assert renamed_keys_in(["model.memory_policy=reservoir", "reward=egr"]) == []
    proc = subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", "model.policy=window"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "model.memory_policy" in proc.stderr.strip().splitlines()[-1]
