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
    "trainer.figures=false",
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


def test_a_finished_record_that_disagrees_with_its_metrics_is_refused_and_not_reported(
    tmp_path, capsys
):
    import json

    from egr_gp.report import cli as report_cli

    run = tmp_path / "sw" / "r"
    _run(run)
    record = json.loads((run / "finished.json").read_text())
    (run / "finished.json").write_text(json.dumps({**record, "iterations": 999}))
    with pytest.raises(RunError, match="says 999 iterations but .*metrics.csv holds 2 rows"):
        _run(run, "trainer.iterations=999", "resume=auto")
    assert report_cli.main([str(tmp_path / "sw"), "--out", str(tmp_path / "out")]) == 2
    assert "finished.json says 999 iterations but metrics.csv holds 2 rows" in (
        capsys.readouterr().err
    )
