"""One selector: ``method=`` sets the reward kind, the model (or none) and the features; a bare
``egr-train`` is ``experiment=uniform method=egr_sparse``; the composed config of every shipped
experiment x method is the one the previous selectors (``reward=`` + ``model=``) gave.

``data/resolved_methods.json`` was written from the commit before the ``reward`` group was folded
into the methods: for each experiment x method, the fields whose value differs from their
dataclass's default (``model.kind`` and ``env.layout.kind`` always), with ``model: null`` for the
methods that read no model (there the old selectors left a sparse GP's settings in the config).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

import egr_gp.training.config  # noqa: F401 - registers the schemas
from egr_gp.training.config import validate_config

EXPECTED = json.loads((Path(__file__).parent / "data" / "resolved_methods.json").read_text())
CONF = Path(__file__).resolve().parents[2] / "conf"
NO_MODEL = {"g", "d", "dpp", "nn"}


def _compose(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


def non_defaults(obj, prefix: str = "") -> dict:
    """The fields of the config ``obj`` whose value differs from its dataclass's default, dotted;
    ``<node>.kind`` of the model and the layout always; ``model: None`` when there is none."""
    out = {}
    base = type(obj)()
    for f in dataclasses.fields(obj):
        v, d = getattr(obj, f.name), getattr(base, f.name)
        if f.name == "model" and not prefix and v is None:
            out["model"] = None
        elif dataclasses.is_dataclass(v):
            if f.name in ("model", "layout"):
                out[f"{prefix}{f.name}.kind"] = v.kind
            out.update(non_defaults(v, f"{prefix}{f.name}."))
        elif _plain(v) != _plain(d):
            out[f"{prefix}{f.name}"] = _plain(v)
    return out


def test_every_shipped_experiment_and_method_is_in_the_expectation():
    experiments = {p.stem for p in (CONF / "experiment").glob("*.yaml")}
    methods = {p.stem for p in (CONF / "method").glob("*.yaml")}
    seen = {tuple(k.split()) for k in EXPECTED}
    assert {(f"experiment={e}", f"method={m}") for e in experiments for m in methods} == seen


@pytest.mark.parametrize("combo", sorted(EXPECTED))
def test_each_experiment_and_method_composes_as_before(combo):
    config = OmegaConf.to_object(_compose(combo.split()))
    assert non_defaults(config) == EXPECTED[combo]


def test_a_bare_run_is_egr_on_the_uniform_world():
    bare = OmegaConf.to_object(_compose([]))
    assert bare == OmegaConf.to_object(_compose(["experiment=uniform", "method=egr_sparse"]))
    assert bare.reward.kind == "egr" and bare.model.kind == "sparse"
    assert bare.env.episode_length == 30 and bare.trainer.iterations == 300
    validate_config(bare)


@pytest.mark.parametrize("method", sorted(NO_MODEL))
def test_a_method_without_a_model_has_no_model_keys(method):
    """The experiment's GP refit schedule (model.fit_every) is cleared by such a method."""
    cfg = _compose([f"method={method}"])
    assert cfg.model is None
    assert "model" not in {k.split(".")[0] for k in _flat(OmegaConf.to_container(cfg))}
    validate_config(OmegaConf.to_object(cfg))


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif v is not None:
            out[f"{prefix}{k}"] = v
    return out


def test_the_reward_group_is_gone_and_methods_set_the_reward_kind():
    assert not (CONF / "reward").exists()
    for path in (CONF / "method").glob("*.yaml"):
        node = yaml.safe_load(path.read_text())
        kind = (node.get("reward") or {}).get("kind")
        parent = next((d for d in node.get("defaults", []) if isinstance(d, str)), None)
        assert kind or parent, f"{path.name} sets no reward.kind"
    with pytest.raises(Exception, match="reward"):
        _compose(["reward=dpp"])


@pytest.mark.slow
def test_cfg_job_of_dpp_prints_no_model_keys():
    out = subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", "method=dpp", "--cfg", "job"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    printed = yaml.safe_load(out.stdout)
    assert printed["model"] is None and printed["reward"]["kind"] == "dpp"
