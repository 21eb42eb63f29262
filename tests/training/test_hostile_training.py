"""Hostile use of egr-train: shared run directories, resumes that do not match, misspelt group
options, non-finite and unknown settings, bad checkpoints, unwritable and missing directories,
and a sweep with one bad job. Each is refused with one line naming the culprit, and nothing
that was there is changed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra.errors import ConfigCompositionException

from egr_gp.training import checkpoint, cli
from egr_gp.training.cli import RunError
from egr_gp.training.trainer import CheckpointError

from tiny import TINY
from tiny import compose_overrides as _compose


def _egr_train(*args, cwd=None, wait=True):
    proc = subprocess.Popen(
        [sys.executable, "-m", "egr_gp.training.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    if not wait:
        return proc
    out, err = proc.communicate(timeout=240)
    return proc.returncode, out, err


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(directory)): p.read_bytes() for p in directory.rglob("*") if p.is_file()
    }


@pytest.mark.slow
def test_two_runs_started_together_write_two_directories(tmp_path):
    procs = [_egr_train(*TINY, f"trainer.seed={s}", cwd=tmp_path, wait=False) for s in (0, 1)]
    for p in procs:
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    runs = sorted(p.parent for p in tmp_path.glob("outputs/*/*/metrics.csv"))
    assert len(runs) == 2 and runs[0] != runs[1]
    for run in runs:  # each holds its own two iterations, not interleaved rows of both
        assert len((run / "metrics.csv").read_text().splitlines()) == 1 + 2


@pytest.mark.slow
def test_a_directory_holding_a_run_is_refused_and_left_byte_identical(tmp_path):
    run = tmp_path / "run"
    rc, _, err = _egr_train(*TINY, f"hydra.run.dir={run}")
    assert rc == 0, err
    before = _snapshot(run)
    rc, _, err = _egr_train(*TINY, "trainer.seed=5", f"hydra.run.dir={run}")
    assert rc == 2 and "already holds a run" in err.strip().splitlines()[-1]
    assert _snapshot(run) == before  # .hydra included: refused before Hydra writes anything
    with pytest.raises(RunError, match="already holds a run"):
        cli.run(_compose([*TINY, "trainer.seed=5"]), run)
    assert _snapshot(run) == before


@pytest.mark.parametrize(
    "change, field",
    [
        ("trainer.seed=1", "trainer.seed"),
        ("trainer.batch_size=3", "trainer.batch_size"),
        ("trainer.lr=0.1", "trainer.lr"),
        ("env.episode_length=5", "env.episode_length"),
    ],
)
def test_resume_with_another_trajectory_setting_is_refused_untouched(tmp_path, change, field):
    cli.run(_compose(TINY), tmp_path)
    before = _snapshot(tmp_path)
    # refused by the finished record, before the checkpoint is read; the same from the checkpoint
    with pytest.raises(RunError, match=rf"different config \(fields {field}\)"):
        cli.run(_compose([*TINY, change, "resume=true"]), tmp_path)
    assert _snapshot(tmp_path) == before
    (tmp_path / "finished.json").unlink()
    before = _snapshot(tmp_path)
    with pytest.raises(CheckpointError, match=rf"different config \(fields {field}\)"):
        cli.run(_compose([*TINY, change, "resume=true"]), tmp_path)
    assert _snapshot(tmp_path) == before  # config.yaml and metrics.csv untouched


def test_resume_may_change_length_and_bookkeeping(tmp_path):
    cli.run(_compose(TINY), tmp_path)
    more = [*TINY, "trainer.iterations=3", "trainer.checkpoint_every=1", "resume=true"]
    rows = cli.run(_compose(more), tmp_path)
    assert [r["iteration"] for r in rows] == [0, 1, 2]


@pytest.mark.parametrize("target", ["typo_dir", "yes", "runs/missing"])
@pytest.mark.slow
def test_resume_of_a_missing_run_is_refused_and_creates_nothing(tmp_path, target):
    rc, _, err = _egr_train(*TINY, f"resume={target}", cwd=tmp_path)
    assert rc == 2
    assert "resume must be true, false, auto or a run directory" in err.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []  # no outputs/, no typo_dir/


@pytest.mark.parametrize(
    "override, name", [("experiment=unifrom", "unifrom"), ("method=egr_sprase", "egr_sprase")]
)
@pytest.mark.slow
def test_misspelt_group_options_are_refused_by_name(tmp_path, override, name):
    rc, _, err = _egr_train(*TINY, override, cwd=tmp_path)
    assert rc != 0 and name in err
    assert not (tmp_path / "outputs").exists() or not list(
        (tmp_path / "outputs").rglob("metrics.csv")
    )


@pytest.mark.parametrize(
    "override, message",
    [
        ("reward.alpha=inf", "reward.alpha must be finite, got inf"),
        ("trainer.lr=inf", "trainer.lr must be finite, got inf"),
        ("trainer.entropy_coef=nan", "trainer.entropy_coef must be finite, got nan"),
        ("trainer.init_log_std=1000", "trainer.init_log_std must be in [-20, 5]"),
        ("env.layout.value_range=[1,inf]", "env.layout.value_range must be finite"),
        ("reward.std_range=[1]", "reward.std_range must be [lo, hi] (two numbers)"),
        ("+trainer.foo=1", "unknown config key(s) trainer.foo"),
        ("model.fit_lr=-inf", "model.fit_lr must be finite"),
    ],
)
def test_bad_settings_stop_before_training_with_the_field_named(tmp_path, override, message):
    gp = ["method=egr_sparse"] if override.startswith("model.") else []  # dpp has no model
    with pytest.raises(ValueError) as err:
        cli.run(_compose([*TINY, *gp, override]), tmp_path / "run")
    assert message in str(err.value)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "override, field",
    [
        ("env.layout.coupling=2.5", "env.layout.coupling"),
        ("env.layout.n_pois=abc", "env.layout.n_pois"),
    ],
)
def test_wrong_types_in_layouts_are_refused_while_composing(override, field):
    with pytest.raises(ConfigCompositionException) as err:
        _compose([*TINY, override])
    assert field in f"{err.value} {err.value.__cause__}"


def _egr_train_here(monkeypatch, capsys, *args) -> tuple[int, str]:
    """``egr-train`` in this process (its ``main``, as the console script calls it): ``(exit
    code, stderr)``; the subprocess tests (slow) check the same at the process level."""
    monkeypatch.setenv("HYDRA_FULL_ERROR", "0")
    monkeypatch.setattr(sys, "argv", ["egr-train", *args])
    with pytest.raises(SystemExit) as e:
        cli.main()
    return e.value.code, capsys.readouterr().err


def test_bad_settings_on_the_command_line_are_one_line_and_exit_2_in_process(
    tmp_path, monkeypatch, capsys
):
    rc, err = _egr_train_here(
        monkeypatch, capsys, *TINY, "reward.alpha=inf", f"hydra.run.dir={tmp_path / 'a'}"
    )
    assert rc == 2 and err.strip().splitlines()[-1] == (
        "egr-train: error: reward.alpha must be finite, got inf"
    )
    rc, err = _egr_train_here(
        monkeypatch, capsys, *TINY, "env.layout.coupling=2.5", f"hydra.run.dir={tmp_path / 'b'}"
    )
    assert rc != 0 and "env.layout.coupling" in err
    assert not (tmp_path / "a" / "metrics.csv").exists()


@pytest.mark.slow
def test_bad_settings_on_the_command_line_are_one_line_and_exit_2(tmp_path):
    rc, _, err = _egr_train(*TINY, "reward.alpha=inf", f"hydra.run.dir={tmp_path / 'a'}")
    assert rc == 2 and err.strip().splitlines()[-1] == (
        "egr-train: error: reward.alpha must be finite, got inf"
    )
    rc, _, err = _egr_train(*TINY, "env.layout.coupling=2.5", f"hydra.run.dir={tmp_path / 'b'}")
    assert rc != 0 and "env.layout.coupling" in err
    assert not (tmp_path / "a" / "metrics.csv").exists()


def _real_checkpoint(tmp_path) -> Path:
    """The checkpoint of a run killed after its last checkpoint (no finished record yet)."""
    cli.run(_compose(TINY), tmp_path)
    (tmp_path / "finished.json").unlink()
    return tmp_path / "checkpoints" / "last.pt"


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage", "missing_keys", "shapes"])
def test_unreadable_checkpoints_are_one_clear_error(tmp_path, damage):
    ckpt = _real_checkpoint(tmp_path)
    data = ckpt.read_bytes()
    if damage == "empty":
        ckpt.write_bytes(b"")
    elif damage == "truncated":
        ckpt.write_bytes(data[: len(data) // 3])
    elif damage == "garbage":
        ckpt.write_bytes(os.urandom(4096))
    elif damage == "missing_keys":
        torch.save({"format": checkpoint.CHECKPOINT_FORMAT, "iteration": 2}, ckpt)
    else:
        state = torch.load(ckpt, weights_only=True)
        state["policy"] = {k: torch.zeros(3, 3) for k in state["policy"]}
        torch.save(state, ckpt)
    with pytest.raises(CheckpointError, match=str(ckpt).replace(".", r"\.")):
        cli.run(_compose([*TINY, "resume=true"]), tmp_path)


@pytest.mark.slow
def test_an_empty_checkpoint_on_the_command_line_is_one_line_and_exit_2(tmp_path):
    ckpt = _real_checkpoint(tmp_path)
    ckpt.write_bytes(b"")
    rc, _, err = _egr_train(*TINY, f"hydra.run.dir={tmp_path}", "resume=true")
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "is empty (0 bytes)" in lines[0], err


def test_checkpoints_are_flushed_to_disk_before_and_after_the_rename(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    checkpoint.save(tmp_path / "c" / "last.pt", {"x": torch.zeros(2)})
    assert len(calls) == 2  # the temporary file, then the directory holding the new name
    assert not list((tmp_path / "c").glob("*.tmp"))


def test_an_unwritable_run_directory_is_one_line_and_exit_2_in_process(
    tmp_path, monkeypatch, capsys
):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    rc, err = _egr_train_here(monkeypatch, capsys, *TINY, f"hydra.run.dir={blocker / 'run'}")
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "cannot write the run directory" in lines[0], err


@pytest.mark.slow
def test_an_unwritable_run_directory_is_one_line_and_exit_2(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    rc, _, err = _egr_train(*TINY, f"hydra.run.dir={blocker / 'run'}")
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "cannot write the run directory" in lines[0], err


@pytest.mark.slow
def test_a_sweep_goes_on_past_an_invalid_job_and_exits_1(tmp_path):
    rc, _, err = _egr_train(
        "-m",
        "hydra/launcher=local",
        *TINY,
        "env.layout.coupling=0,2",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert rc == 1, err
    assert "layout.coupling must be >= 1, got 0" in err and "1 job(s) of the sweep failed" in err
    done = sorted(p.parent.name for p in tmp_path.glob("*/metrics.csv"))
    assert done == ["1_dpp_seed0"]  # the valid job ran
    assert (tmp_path / "0_dpp_seed0" / "error.txt").is_file()


def test_a_sweep_goes_on_past_a_job_that_crashes_and_exits_1(tmp_path, monkeypatch, capsys):
    """A runtime failure inside one job (not a bad setting) is logged with its traceback in that
    job's error.txt, the other jobs run, and the sweep exits 1 naming it."""
    from egr_gp.training.trainer import Trainer

    real = Trainer.iteration

    def crash_on_seed_0(self):
        if self.cfg.trainer.seed == 0 and self.iteration_index == 1:
            raise RuntimeError("a numerical failure in iteration 1")
        return real(self)

    monkeypatch.setattr(Trainer, "iteration", crash_on_seed_0)
    argv = ["egr-train", "-m", "hydra/launcher=basic", *TINY, "trainer.seed=0,1"]
    monkeypatch.setattr(sys, "argv", [*argv, f"hydra.sweep.dir={tmp_path}"])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert "1 job(s) of the sweep failed" in err and "a numerical failure" in err
    (failed,) = [p for p in tmp_path.iterdir() if (p / "error.txt").exists()]
    text = (failed / "error.txt").read_text()
    assert "RuntimeError: a numerical failure in iteration 1" in text and "Traceback" in text
    assert len(list(tmp_path.glob("*/eval_trajectory.pt"))) == 1  # the other seed finished


@pytest.mark.parametrize("method", ["method=dpp", "method=egr_sparse"])
def test_more_threads_than_cores_are_capped_with_a_warning_naming_the_field(
    tmp_path, monkeypatch, caplog, method
):
    """trainer.threads=1000 was accepted as given: 14 s for 3 tiny iterations."""
    from egr_gp.models import gp
    from egr_gp.training import config as config_module
    from egr_gp.training.trainer import Trainer

    monkeypatch.setattr(config_module, "machine_cores", lambda: 2)
    monkeypatch.setattr(gp, "machine_cores", lambda: 2)
    before = torch.get_num_threads()
    overrides = [*TINY, method, "trainer.threads=1000"]
    if method != "method=dpp":
        overrides.append("model.fit_threads=64")
    cfg = config_module.OmegaConf.to_object(_compose(overrides))
    try:
        with caplog.at_level("WARNING", logger="egr_gp.training.config"):
            Trainer(cfg, tmp_path)
        assert torch.get_num_threads() == 2
        with gp.fitting_threads(64):
            assert torch.get_num_threads() == 2
        with gp.fitting_threads(1):
            assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    warned = [r.getMessage() for r in caplog.records]
    want = [
        "trainer.threads=1000 is more than this machine's 2 core(s) (allowed: 1 to 2, or null); "
        "using 2"
    ]
    if method != "method=dpp":
        want.append(
            "model.fit_threads=64 is more than this machine's 2 core(s) (allowed: 1 to 2, or "
            "null); using 2"
        )
    assert warned == want
    caplog.clear()
    with caplog.at_level("WARNING", logger="egr_gp.training.config"):
        assert config_module.usable_threads(2, "trainer.threads") == 2  # as many as cores: as given
    assert not caplog.records


def test_the_largest_allowed_optimism_trains_with_finite_rewards(tmp_path):
    """reward.alpha is refused beyond max_optimism; at it, a run's returns stay finite."""
    from omegaconf import OmegaConf

    from egr_gp.domain.layouts import poi_extent
    from egr_gp.training.config import max_optimism

    overrides = [*TINY, "method=egr_sparse", "model.n_inducing=8", "reward.std_units=absolute"]
    cfg = OmegaConf.to_object(_compose(overrides))
    world = (cfg.env.world_width, cfg.env.world_height)
    _, total = poi_extent(cfg.env.layout, n_rovers=cfg.env.n_rovers, world=world)
    bound = max_optimism(cfg, total)
    with pytest.raises(ValueError, match=r"^reward.alpha must be in \[0, "):
        cli.run(_compose([*overrides, f"reward.alpha={bound * 1.01!r}"]), tmp_path / "over")
    rows = cli.run(_compose([*overrides, f"reward.alpha={bound!r}"]), tmp_path / "at")
    assert len(rows) == 2
    assert all(
        torch.isfinite(torch.tensor(list(r.values()), dtype=torch.float64)).all() for r in rows
    )
