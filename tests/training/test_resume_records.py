"""Records made before the method selector and the retired fields still match their runs: a
finished or checkpointed run of g, d, dpp or nn recorded a sparse GP's unused settings as its
model, and every GP run recorded ``model.seed`` (the trainer set it from trainer.seed) and the
sparse GP's ``fit_objective=sgpr`` / ``fit_bound=direct``."""

from __future__ import annotations

import dataclasses

from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.models import SparseGPConfig
from egr_gp.training.checkpoint import config_diff, frozen_config


def _frozen(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    return frozen_config(OmegaConf.to_object(cfg))


def _old_record(ours, **model):
    """``ours`` as a record made before: a sparse GP's settings with the retired fields."""
    record = {k: dict(v) if isinstance(v, dict) else v for k, v in ours.items()}
    old = dataclasses.asdict(SparseGPConfig()) | {"fit_objective": "sgpr", "fit_bound": "direct"}
    old.pop("fit_threads")  # resumable, not recorded
    base = ours["model"] or old
    record["model"] = {**old, **base, "seed": 0, **model} if ours["model"] else {**old, "seed": 0}
    record["reward"] = {**ours["reward"], "neural": {**ours["reward"]["neural"], "seed": 0}}
    return record


def test_a_record_of_a_method_without_a_model_matches_its_run():
    ours = _frozen(["method=dpp"])
    assert ours["model"] is None
    assert config_diff(_old_record(ours), ours) == []
    other = _old_record(ours)
    other["reward"]["kind"] = "d"
    assert config_diff(other, ours) == ["reward.kind"]


def test_retired_fields_with_the_value_every_run_had_are_not_compared():
    ours = _frozen(["method=egr_sparse"])
    assert config_diff(_old_record(ours), ours) == []
    if "seed" not in ours["model"]:  # retired: the trainer set it from trainer.seed anyway
        assert config_diff(_old_record(ours, seed=7), ours) == []
    if "fit_objective" not in ours["model"]:  # once retired, a run of another value is refused
        assert config_diff(_old_record(ours, fit_objective="exact"), ours) == [
            "model.fit_objective"
        ]
    assert config_diff(_old_record(ours, n_inducing=8), ours) == ["model.n_inducing"]


def test_a_field_that_became_resumable_is_not_compared():
    """A record made while ``trainer.diagnostics_plus`` was frozen holds it; it resumes under
    either value now, while a frozen field of the same section still counts."""
    ours = _frozen(["method=egr_team_botorch"])
    assert "diagnostics_plus" not in ours["trainer"]
    for value in ("every", "queried"):
        record = {k: dict(v) if isinstance(v, dict) else v for k, v in ours.items()}
        record["trainer"]["diagnostics_plus"] = value
        assert config_diff(record, ours) == []
        record["trainer"]["lr"] = ours["trainer"]["lr"] * 2
        assert config_diff(record, ours) == ["trainer.lr"]
