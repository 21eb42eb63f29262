"""Run directories are one kind each: a seed batch's root holds only its seed<k> runs and a single
run never holds a seed batch, whatever ``resume`` says (nested, a report would count a seed
twice)."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_module

from egr_gp.training import cli
from egr_gp.training.cli import RunError

TINY = [
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "trainer.iterations=2",
    "trainer.batch_size=2",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
    "method=dpp",
]


def _run(out, *extra):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return cli.run(compose("config", overrides=[*TINY, *extra]), out)


@pytest.mark.parametrize("resume", ["false", "auto", "true"])
def test_a_seed_batch_never_trains_inside_a_single_runs_directory(tmp_path, resume):
    _run(tmp_path / "r")
    before = sorted(p.name for p in (tmp_path / "r").iterdir())
    with pytest.raises(RunError, match="holds a run of one seed; a seed batch"):
        _run(tmp_path / "r", "trainer.seed_batch=2", f"resume={resume}")
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == before  # no seed<k> made


@pytest.mark.parametrize("resume", ["false", "auto"])
def test_a_single_run_never_trains_at_a_seed_batchs_root(tmp_path, resume):
    _run(tmp_path / "b", "trainer.seed_batch=2")
    with pytest.raises(RunError, match=r"is a seed batch's directory \(seed0, seed1\)"):
        _run(tmp_path / "b", f"resume={resume}")
    assert not (tmp_path / "b" / "metrics.csv").exists()
    # the batch itself continues where it is
    assert len(_run(tmp_path / "b", "trainer.seed_batch=2", "resume=auto")) == 2
