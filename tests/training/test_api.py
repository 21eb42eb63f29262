"""The Python API of one run (compose_config, train) and methods registered from Python."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from dataclasses import dataclass

import pytest
import yaml

from egr_gp.models import REWARD_MODELS, SparseGPConfig, SparseGPRewardModel, register_reward_model
from egr_gp.training import compose_config, register_method, train
from egr_gp.training.launch import RunError
from egr_gp.training.schemas import METHODS, load_plugins

TINY = [
    "experiment=none",
    "env.n_rovers=2",
    "env.episode_length=4",
    "env.layout.n_pois=2",
    "env.layout.coupling=1",
    "trainer.batch_size=2",
    "trainer.iterations=3",
    "trainer.checkpoint_every=3",
    "trainer.posterior_maps=[]",
    "trainer.threads=1",
    "trainer.progress=false",
    "trainer.figures=false",
]


@dataclass
class TinySparseConfig(SparseGPConfig):
    kind: str = "test_tiny_sparse"
    n_inducing: int = 8


class TinySparse(SparseGPRewardModel):
    kind = "test_tiny_sparse"


@pytest.fixture
def tiny_sparse():
    register_reward_model("test_tiny_sparse", config=TinySparseConfig, model=TinySparse)
    register_method("test_egr_tiny", reward="egr", model="test_tiny_sparse", features="sensors")
    register_method("test_g", reward="g", settings={"reward": {"alpha": 3.0}})
    yield
    del REWARD_MODELS["test_tiny_sparse"], METHODS["test_egr_tiny"], METHODS["test_g"]


def test_a_method_registered_from_python_selects_its_model_and_features(tiny_sparse):
    config = compose_config([*TINY, "method=test_egr_tiny", "model.n_inducing=4"])
    assert type(config.model) is TinySparseConfig and config.model.n_inducing == 4
    assert config.reward.kind == "egr" and config.reward.features.kind == "sensors"
    # a method without a model clears the one the default method brings
    plain = compose_config([*TINY, "method=test_g"])
    assert plain.model is None and plain.reward.kind == "g" and plain.reward.alpha == 3.0
    assert METHODS["test_egr_tiny"]["defaults"] == [
        {"override /model": "test_tiny_sparse"},
        "_self_",
    ]


def test_train_runs_the_registered_model_through_the_run_directory(tiny_sparse, tmp_path):
    run_dir = tmp_path / "run"
    rows = train([*TINY, "method=test_egr_tiny"], run_dir)
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    with open(run_dir / "metrics.csv", newline="") as f:
        written = list(csv.DictReader(f))
    assert [float(r["objective_mean"]) for r in written] == [r["objective_mean"] for r in rows]
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["model"]["kind"] == "test_tiny_sparse" and saved["reward"]["kind"] == "egr"
    assert yaml.safe_load((run_dir / "overrides.yaml").read_text())[-1] == "method=test_egr_tiny"
    assert (run_dir / "finished.json").is_file()
    # the same checks as egr-train: a second run into the directory is refused ...
    with pytest.raises(RunError, match="already holds a run"):
        train([*TINY, "method=test_egr_tiny"], run_dir)
    # ... and the finished run with the same settings is left as it is
    again = train([*TINY, "method=test_egr_tiny", "resume=auto"], run_dir)
    assert [r["objective_mean"] for r in again] == [r["objective_mean"] for r in rows]


def test_config_dirs_add_options_and_bad_values_name_the_field(tmp_path):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "mine.yaml").write_text(
        "# @package _global_\nenv:\n  n_rovers: 3\ntrainer:\n  iterations: 7\n"
    )
    config = compose_config(["experiment=mine", "method=dpp"], config_dirs=[tmp_path])
    assert (config.env.n_rovers, config.trainer.iterations) == (3, 7)
    assert config.model is None and config.reward.kind == "dpp"
    with pytest.raises(ValueError, match="trainer.lr must be > 0, got -1.0"):
        compose_config(["trainer.lr=-1.0"])


def test_method_registration_refuses_unknown_kinds():
    with pytest.raises(ValueError, match="reward must be one of .*got 'egg'"):
        register_method("test_bad", reward="egg")
    with pytest.raises(ValueError, match="model must be one of .*got 'exakt'"):
        register_method("test_bad", reward="egr", model="exakt")
    with pytest.raises(ValueError, match="features must be one of .*got 'pixels'"):
        register_method("test_bad", reward="egr", model="exact", features="pixels")
    assert "test_bad" not in METHODS


def test_plugins_are_loaded_once_from_their_entry_points(monkeypatch):
    loaded = []

    class EntryPoint:
        name = "test_plugin"

        def load(self):
            loaded.append(self.name)

    import importlib.metadata

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [EntryPoint()])
    assert load_plugins() == ["test_plugin"] and load_plugins() == []
    assert loaded == ["test_plugin"]


PLUGIN = """
from dataclasses import dataclass

import torch

from egr_gp.domain.layouts import Layout, register_layout
from egr_gp.training import register_method


@dataclass
class PluginLine:
    kind: str = "plugin_line"
    n_pois: int = 3


def draw(cfg, draws, n_rovers, world, generator):
    x = torch.linspace(5.0, 25.0, cfg.n_pois, dtype=torch.float64)
    pois = torch.stack([x, torch.full_like(x, 15.0)], -1).expand(draws, -1, -1)
    full = torch.ones(draws, cfg.n_pois, dtype=torch.float64)
    start = torch.full((draws, n_rovers, 2), 15.0, dtype=torch.float64)
    return Layout(pois, full, 3 * full, full.long(), start)


register_layout("plugin_line", config=PluginLine, draw=draw)
register_method("plugin_dpp", reward="dpp")
"""


@pytest.mark.slow
def test_egr_train_loads_an_installed_plugin_and_selects_its_kinds_by_name(tmp_path):
    """A package names its registering module as an ``egr_gp.plugins`` entry point; egr-train
    imports it and the kinds it registers are options like the shipped ones."""
    (tmp_path / "my_egr_plugin.py").write_text(PLUGIN)
    info = tmp_path / "my_egr_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-egr-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[egr_gp.plugins]\nline = my_egr_plugin\n")
    run_dir = tmp_path / "run"
    world = [o for o in TINY if not o.startswith("env.layout.")]
    args = [*world, "env/layout=plugin_line", "env.layout.n_pois=4", "method=plugin_dpp"]
    proc = subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", *args, f"hydra.run.dir={run_dir}"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["env"]["layout"] == {"kind": "plugin_line", "n_pois": 4}
    assert saved["reward"]["kind"] == "dpp" and saved["model"] is None
    assert len((run_dir / "metrics.csv").read_text().splitlines()) == 1 + 3
