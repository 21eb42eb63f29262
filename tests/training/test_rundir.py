"""One process per run directory, finished runs left alone, nothing written before the checks,
crafted checkpoints refused, and a full disk that keeps the last good checkpoint."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from egr_gp.training import checkpoint, cli, rundir
from egr_gp.training.cli import RunError
from egr_gp.training.rundir import DirectoryLock
from egr_gp.training.trainer import CheckpointError

from tiny import TINY
from tiny import compose_overrides as _compose

# long enough (several seconds) that two processes started together overlap
SLOW = [*TINY, "trainer.iterations=400", "trainer.checkpoint_every=100", "trainer.threads=1"]


def _start(*args, cwd=None, pre=""):
    command = [sys.executable, "-m", "egr_gp.training.cli", *args]
    if pre:  # e.g. a file size limit, through the shell
        command = ["bash", "-c", pre + ' && exec "$@"', "bash", *command]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )


def _finish(proc):
    out, err = proc.communicate(timeout=300)
    return proc.returncode, out, err


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(directory)): p.read_bytes() for p in directory.rglob("*") if p.is_file()
    }


def _rows(run: Path) -> list[str]:
    return [line.split(",")[0] for line in (run / "metrics.csv").read_text().splitlines()[1:]]


def test_a_locked_directory_is_refused_naming_the_holder(tmp_path):
    with DirectoryLock(tmp_path / "run"):
        probe = (
            "import sys; from egr_gp.training.rundir import DirectoryLock, LockedError\n"
            "try:\n    DirectoryLock(sys.argv[1]).acquire()\n"
            "except LockedError as e:\n    print(e); sys.exit(3)\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", probe, str(tmp_path / "run")], capture_output=True, text=True
        )
        assert done.returncode == 3
        assert f"{tmp_path / 'run'} is in use by another process (pid {os.getpid()}" in done.stdout
    DirectoryLock(tmp_path / "run").acquire().release()  # free once its holder lets go


@pytest.mark.slow
def test_two_runs_racing_into_one_directory_one_trains_the_other_exits_2(tmp_path):
    """Three pairs at once, each pair into its own directory: in every pair exactly one process
    trains and the other is refused with exit 2 naming the directory, and the directory holds
    one run's rows once each."""
    pairs = []
    for k in range(3):
        run = tmp_path / f"run{k}"
        pairs.append(
            (run, [_start(*SLOW, f"trainer.seed={s}", f"hydra.run.dir={run}") for s in (0, 1)])
        )
    for run, procs in pairs:
        results = [_finish(p) for p in procs]
        codes = sorted(rc for rc, _, _ in results)
        assert codes == [0, 2], [r[2][-500:] for r in results]
        (loser,) = [err for rc, _, err in results if rc == 2]
        last = loser.strip().splitlines()[-1]
        assert last.startswith("egr-train: error: ") and str(run) in last
        assert _rows(run) == [str(i) for i in range(400)]
        (winner_seed,) = [s for s, (rc, _, _) in zip((0, 1), results, strict=True) if rc == 0]
        assert f"seed: {winner_seed}" in (run / "config.yaml").read_text()
        assert json.loads((run / "finished.json").read_text())["iterations"] == 400


@pytest.mark.slow
def test_two_sweeps_into_one_sweep_directory_leave_only_clean_runs(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *SLOW, "trainer.iterations=200", f"hydra.sweep.dir={sweep}", "trainer.seed=0,1"]
    procs = [_start(*args), _start(*args)]
    results = [_finish(p) for p in procs]
    assert sorted(rc for rc, _, _ in results) == [0, 2], [r[2][-500:] for r in results]
    (loser,) = [err for rc, _, err in results if rc == 2]
    assert f"{sweep} is in use by another process" in loser
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert len(jobs) == 2
    for job in jobs:
        assert _rows(job) == [str(i) for i in range(200)]
        assert not (job / "error.txt").exists()


def test_resume_auto_leaves_a_finished_run_alone_even_without_its_checkpoints(tmp_path):
    cli.run(_compose(TINY), tmp_path)
    for p in (tmp_path / "checkpoints").iterdir():
        p.unlink()
    before = _snapshot(tmp_path)
    rows = cli.run(_compose([*TINY, "resume=auto"]), tmp_path)  # the same config: a no-op
    assert [r["iteration"] for r in rows] == [0, 1]
    assert _snapshot(tmp_path) == before
    with pytest.raises(RunError, match=r"different config \(fields trainer.lr\)"):
        cli.run(_compose([*TINY, "trainer.lr=0.1", "resume=auto"]), tmp_path)
    with pytest.raises(RunError, match="cannot be shortened"):
        cli.run(_compose([*TINY, "trainer.iterations=1", "resume=auto"]), tmp_path)
    with pytest.raises(RunError, match="without checkpoints/last.pt, so it cannot be continued"):
        cli.run(_compose([*TINY, "trainer.iterations=3", "resume=auto"]), tmp_path)
    assert _snapshot(tmp_path) == before


def test_an_unfinished_run_without_its_checkpoint_is_refused_never_restarted(tmp_path):
    cli.run(_compose(TINY), tmp_path)
    (tmp_path / "finished.json").unlink()
    (tmp_path / "checkpoints" / "last.pt").unlink()
    before = _snapshot(tmp_path)
    with pytest.raises(RunError, match=r"unfinished run \(metrics.csv, config.yaml\) without"):
        cli.run(_compose([*TINY, "resume=auto"]), tmp_path)
    assert _snapshot(tmp_path) == before


@pytest.mark.slow
def test_a_refused_run_leaves_the_existing_runs_files_hydras_included_byte_identical(tmp_path):
    run = tmp_path / "run"
    rc, _, err = _finish(_start(*TINY, f"hydra.run.dir={run}"))
    assert rc == 0, err
    assert (run / ".hydra" / "overrides.yaml").is_file() and (run / "cli.log").is_file()
    before = _snapshot(run)
    for change in ("trainer.lr=0.1", "trainer.iterations=1"):
        rc, _, err = _finish(_start(*TINY, change, "resume=auto", f"hydra.run.dir={run}"))
        assert rc == 2 and err.strip().splitlines()[-1].startswith("egr-train: error: ")
        assert _snapshot(run) == before


@pytest.mark.slow
def test_a_refused_run_with_a_default_name_leaves_no_directory(tmp_path):
    rc, _, err = _finish(_start(*TINY, "env.n_rovers=0", cwd=tmp_path))
    assert rc == 2 and "env.n_rovers" in err
    assert list(tmp_path.iterdir()) == []  # neither outputs/<date>/<run> nor its parents


@pytest.mark.slow
def test_a_finished_job_refused_on_a_sweeps_rerun_gets_no_error_file(tmp_path):
    sweep = tmp_path / "sweep"
    args = [*TINY, f"hydra.sweep.dir={sweep}", "trainer.seed=0,1"]
    rc, _, err = _finish(_start("-m", *args))
    assert rc == 0, err
    before = _snapshot(sweep)
    rc, _, err = _finish(_start("-m", *args, "trainer.lr=0.1", "resume=auto"))
    assert rc == 1 and "2 job(s) of the sweep failed" in err
    for job in ("0_dpp_seed0", "1_dpp_seed1"):
        assert f"{sweep / job} holds a finished run made with a different config" in err
    after = _snapshot(sweep)
    assert {k: v for k, v in after.items() if k != "multirun.yaml"} == {
        k: v for k, v in before.items() if k != "multirun.yaml"
    }


def _state(tmp_path) -> tuple[Path, dict]:
    cli.run(_compose(TINY), tmp_path)
    (tmp_path / "finished.json").unlink()  # as if killed after its last checkpoint
    ckpt = tmp_path / "checkpoints" / "last.pt"
    return ckpt, torch.load(ckpt, weights_only=True)


@pytest.mark.parametrize(
    "craft, message",
    [
        ({"iteration": -3}, "holds iteration -3: not an iteration"),
        ({"iteration": 10**6}, "beyond trainer.iterations=2; a run cannot be shortened"),
        ({"iteration": 2.0}, "not an iteration"),
        ({"rows": 5}, "holds rows 5: not the metric rows"),
        ({"elapsed": float("nan")}, "holds elapsed nan: not a training time"),
        ({"elapsed": -1.0}, "holds elapsed -1.0: not a training time"),
        ("undecodable_csv", "metrics.csv is not a readable metrics table"),
        ("short_rows", "holds 1 metric rows: they must be the rows of iterations 0..1"),
        ("short_csv", "does not hold its rows 0..1 in order"),
    ],
)
def test_crafted_checkpoints_are_refused_and_change_nothing(tmp_path, craft, message):
    ckpt, state = _state(tmp_path)
    if isinstance(craft, dict):
        state.update(craft)
    elif craft == "short_rows":
        state["rows"] = state["rows"][:1]
    elif craft == "undecodable_csv":
        (tmp_path / "metrics.csv").write_bytes(b"iteration,objective_mean\n\xff\xfe\x00,1\n")
    else:
        lines = (tmp_path / "metrics.csv").read_text().splitlines(keepends=True)
        (tmp_path / "metrics.csv").write_text("".join(lines[:2]))
    torch.save(state, ckpt)
    before = _snapshot(tmp_path)
    with pytest.raises(CheckpointError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cli.run(_compose([*TINY, "resume=true"]), tmp_path)
    assert _snapshot(tmp_path) == before


TEAM = [*TINY, "method=egr_team_botorch", "model.n_inducing=8", "model.fit_every=1"]


@pytest.mark.parametrize(
    "method, key, craft, message",
    [
        (TEAM, "n_seen", lambda v: -5, "state_dict n_seen must be an integer >= 0, got -5"),
        (TEAM, "S", lambda v: torch.full_like(v, float("nan")), "state_dict S must be finite"),
        (TEAM, "S", lambda v: v[:, :2, :2], r"state_dict S must be a \[1, 8, 8\] tensor"),
        (TEAM, "y_scale", lambda v: torch.full_like(v, float("inf")), "y_scale must be finite"),
        (
            [*TINY, "method=egr_exact"],
            "y",
            lambda v: torch.full_like(v, float("inf")),
            "state_dict y must be finite",
        ),
    ],
)
def test_crafted_model_tensors_are_refused_on_resume_and_change_nothing(
    tmp_path, method, key, craft, message
):
    """They loaded and crashed the training later (a Cholesky of NaN), or went unnoticed."""
    cli.run(_compose(method), tmp_path)
    (tmp_path / "finished.json").unlink()
    ckpt = tmp_path / "checkpoints" / "last.pt"
    state = torch.load(ckpt, weights_only=True)
    state["model"][key] = craft(state["model"][key])
    torch.save(state, ckpt)
    before = _snapshot(tmp_path)
    with pytest.raises(CheckpointError, match=f"{ckpt} does not fit this run.*{message}"):
        cli.run(_compose([*method, "resume=true"]), tmp_path)
    assert _snapshot(tmp_path) == before


def test_resume_with_fewer_iterations_than_done_is_refused(tmp_path):
    cli.run(_compose([*TINY, "trainer.iterations=4"]), tmp_path)
    (tmp_path / "finished.json").unlink()
    before = _snapshot(tmp_path)
    with pytest.raises(CheckpointError, match="iteration 4, beyond trainer.iterations=2"):
        cli.run(_compose([*TINY, "resume=true"]), tmp_path)
    assert _snapshot(tmp_path) == before


def test_a_full_disk_keeps_the_last_good_checkpoint_and_the_suggested_resume_works(
    tmp_path, monkeypatch
):
    real_save, calls = torch.save, []

    def save(obj, f, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            f.write(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save)
    every = [*TINY, "trainer.iterations=4", "trainer.checkpoint_every=2"]
    with pytest.raises(checkpoint.OutputError) as failure:
        cli.run(_compose(every), tmp_path)
    text = str(failure.value)
    assert "No space left on device" in text and f"resume={tmp_path}" in text
    assert not (tmp_path / "checkpoints" / "last.pt.tmp").exists()
    assert torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)["iteration"] == 2
    rows = cli.run(_compose([*every, f"resume={tmp_path}"]), tmp_path)  # the suggested command
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3]
    assert _rows(tmp_path) == ["0", "1", "2", "3"]


@pytest.mark.slow
def test_a_file_size_limit_while_checkpointing_is_one_line_and_exit_2(tmp_path):
    run = tmp_path / "run"
    rc, _, err = _finish(_start(*TINY, f"hydra.run.dir={run}", pre="ulimit -f 16"))
    last = err.strip().splitlines()[-1]
    assert rc == 2 and last.startswith("egr-train: error: could not write ")
    assert "last.pt" in last and "no checkpoint was written yet" in last
    assert not (run / "checkpoints" / "last.pt.tmp").exists()


def test_a_finished_record_that_is_not_one_is_named(tmp_path):
    (tmp_path / rundir.FINISHED_NAME).write_text("[1, 2]")
    with pytest.raises(ValueError, match="finished.json is not a finished record"):
        rundir.read_finished(tmp_path)


def test_a_checkpoint_from_before_a_new_field_resumes_with_its_default(tmp_path):
    """Records made before a field existed (reward.anchored, features.distance_cap) count the
    field as its default; any field they do hold must still match."""
    ckpt, state = _state(tmp_path)
    del state["config"]["reward"]["anchored"]
    del state["config"]["reward"]["features"]["distance_cap"]
    torch.save(state, ckpt)
    rows = cli.run(_compose([*TINY, "trainer.iterations=3", "resume=true"]), tmp_path)
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    state = torch.load(ckpt, weights_only=True)
    (tmp_path / "finished.json").unlink()
    state["config"]["reward"]["features"].pop("distance_cap", None)
    state["config"]["reward"]["features"]["count_radius"] = 9.0
    torch.save(state, ckpt)
    with pytest.raises(CheckpointError, match=r"fields reward.features.count_radius\)"):
        cli.run(_compose([*TINY, "trainer.iterations=4", "resume=true"]), tmp_path)


@pytest.mark.parametrize("kind", ["symlink", "dangling symlink", "directory"])
def test_a_lock_file_that_is_not_a_regular_file_is_refused_and_nothing_is_written(tmp_path, kind):
    """The lock never follows a link (O_NOFOLLOW): a .lock pointing at another file leaves that
    file's bytes alone; a .lock that is a directory is refused; each is one line naming it."""
    run, precious = tmp_path / "runs" / "l", tmp_path / "precious.txt"
    run.mkdir(parents=True)
    precious.write_text("precious\n")
    if kind == "symlink":
        (run / ".lock").symlink_to(precious)
    elif kind == "dangling symlink":
        (run / ".lock").symlink_to(tmp_path / "nowhere")
    else:
        (run / ".lock").mkdir()
    with pytest.raises(rundir.LockedError, match=r"\.lock is a (symbolic link|directory)") as e:
        DirectoryLock(run).acquire()
    assert "\n" not in str(e.value) and str(run) in str(e.value)
    assert precious.read_text() == "precious\n"
    assert not (tmp_path / "nowhere").exists()  # nothing created through the dangling link


def test_a_directory_the_lock_could_not_take_is_not_left_behind(tmp_path, monkeypatch):
    real_open = os.open

    def refuse(path, flags, mode=0o777):
        if str(path).endswith(".lock"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_open(path, flags, mode)

    monkeypatch.setattr(os, "open", refuse)
    new = tmp_path / "new" / "run"
    with pytest.raises(rundir.LockedError, match="cannot be opened"):
        DirectoryLock(new).acquire()
    assert not new.exists()
