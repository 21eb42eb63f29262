"""``egr-train``: the Hydra entry point of the trainer.

``egr-train --help`` lists the groups and examples (``conf/config.yaml``, ``hydra.help``).
The configuration ships inside the package (``egr_gp.conf``, the repository's ``conf/``), so the
installed command finds it from any directory. A bad value stops before training with one line
naming the field and exit status 2.

One run directory belongs to one process: it is locked (:mod:`egr_gp.training.rundir`) before
anything is written — an explicit ``hydra.run.dir`` (or an explicit ``hydra.sweep.dir`` of a
multirun) in :func:`main`, before Hydra makes it — and a second process into it is refused with
exit 2 naming the holder. Nothing is written into the directory before every check passes:
Hydra's ``.hydra/`` files and job log are written by :func:`run` after the checks
(``hydra.output_subdir`` is null, ``hydra/job_logging=egr`` has no file handler), and a refused
run removes the directory it made. The default directory name holds the time to the
microsecond and a per-process suffix. A directory that already holds a run is refused unless
the run is resumed (``resume=true``, ``resume=auto`` or ``resume=<run dir>``), whose checkpoint
must match every setting that changes the trajectory; a finished run (``finished.json``) with
the same settings is left untouched, with others refused; an unfinished run without its
checkpoint is refused, never started over. In a multirun, a job with a bad config is reported
and skipped (``error.txt`` in its directory, unless the directory is another process's or holds
a finished run); the sweep goes on and exits 1 at the end.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import sys
import tempfile
import traceback
from pathlib import Path

import hydra
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from egr_gp.training import metrics as M
from egr_gp.training.checkpoint import config_diff, frozen_config
from egr_gp.training.config import (  # importing it registers the schemas
    RENAMED_KEYS,
    Config,
    validate_config,
)
from egr_gp.training.rundir import (
    RUN_FILES,
    DirectoryLock,
    LockedError,
    holds_run,
    read_finished,
    write_finished,
)

LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"  # Hydra's job log format

RESUME_FLAGS = {"true": "yes", "false": "no", "auto": "auto"}
# where multirun jobs report failures to the parent process (a file it made)
_FAILURES_ENV = "EGR_TRAIN_FAILURES"
log = logging.getLogger(__name__)
# a run directory this process locked in main() before Hydra (an explicit hydra.run.dir)
_PRELOCKED: DirectoryLock | None = None


class RunError(ValueError):
    """A run that must not start (its directory or its resume request is wrong)."""


def resume_mode(resume) -> tuple[str, Path | None]:
    """``("no" | "yes" | "auto" | "path", run directory or None)`` of a ``resume`` value."""
    if isinstance(resume, bool):
        return ("yes" if resume else "no"), None
    flag = str(resume).strip()
    if flag.lower() in RESUME_FLAGS:
        return RESUME_FLAGS[flag.lower()], None
    return "path", Path(flag)


def check_resume_target(resume) -> None:
    """A ``resume=<dir>`` must name a run directory with a checkpoint (checked before anything
    is created)."""
    mode, target = resume_mode(resume)
    if mode == "path" and not (target / "checkpoints" / "last.pt").is_file():
        raise RunError(
            f"resume must be true, false, auto or a run directory holding checkpoints/last.pt; "
            f"{str(resume)!r} is none of these (no checkpoint at {target / 'checkpoints'})"
        )


def plan(config: Config, out_dir: Path, mode: str) -> str:
    """What a run in ``out_dir`` with resume mode ``mode`` does: ``"fresh"``, ``"resume"`` (from
    the checkpoint) or ``"finished"`` (nothing: the run is done with these settings). Raises
    :class:`RunError` (or ``CheckpointError``) for a run that must not start; reads only."""
    from egr_gp.training.trainer import CheckpointError

    checkpoint_file = out_dir / "checkpoints" / "last.pt"
    if mode == "no":
        if holds_run(out_dir):
            raise RunError(
                f"{out_dir} already holds a run; continue it with resume=true (or "
                f"resume={out_dir}), or give the new run its own hydra.run.dir"
            )
        return "fresh"
    finished = read_finished(out_dir)
    if finished is not None:
        diff = config_diff(finished["config"], frozen_config(config))
        if diff:
            raise RunError(
                f"{out_dir} holds a finished run made with a different config (fields "
                f"{', '.join(diff)}); it is left as it is: give the new run its own hydra.run.dir"
            )
        done, wanted = finished["iterations"], config.trainer.iterations
        if wanted == done:
            return "finished"
        if wanted < done:
            raise RunError(
                f"trainer.iterations={wanted} is below the {done} iterations {out_dir} has "
                "finished; a run cannot be shortened (its rows stay as they are)"
            )
        if not checkpoint_file.is_file():
            raise RunError(
                f"{out_dir} holds a finished run of {done} iterations without "
                f"checkpoints/last.pt, so it cannot be continued to {wanted}"
            )
        return "resume"
    if checkpoint_file.is_file():
        return "resume"
    if mode in ("yes", "path"):
        raise CheckpointError(f"no checkpoint to resume at {checkpoint_file}")
    if holds_run(out_dir):  # auto, an unfinished run whose checkpoint is gone
        present = [f for f in RUN_FILES if (out_dir / f).exists()]
        raise RunError(
            f"{out_dir} holds an unfinished run ({', '.join(present)}) without "
            "checkpoints/last.pt: it cannot be continued, and resume=auto does not start over "
            "it; move it away or give the new run its own hydra.run.dir"
        )
    return "fresh"


def run(
    cfg: DictConfig,
    out_dir: str | Path,
    overrides: list[str] | None = None,
    hydra_cfg: DictConfig | None = None,
) -> list[dict]:
    """Validate ``cfg`` and train in ``out_dir`` (resuming if asked); returns the metric rows.

    The directory is locked for this process first (:class:`DirectoryLock`; another process
    there is refused). Nothing in it is written before the config is valid, the resume plan
    accepted and, on resume, the checkpoint accepted; a refused run that created the directory
    removes it again. A finished run with the same settings is left untouched (its rows are
    returned). ``hydra_cfg``: Hydra's config, saved as ``.hydra/hydra.yaml``.
    """
    from egr_gp.training.trainer import Trainer

    config: Config = OmegaConf.to_object(cfg)
    validate_config(config)
    check_resume_target(config.resume)
    mode, target = resume_mode(config.resume)
    out_dir = Path(target if target is not None else out_dir)
    lock = _lock(out_dir)
    try:
        what = plan(config, out_dir, mode)
        if what == "finished":
            log.info(
                "run %s has finished its %d iterations: nothing to do",
                out_dir,
                config.trainer.iterations,
            )
            lock.release()
            return read_metric_rows(out_dir)
        trainer = Trainer(config, out_dir)
        if what == "resume":
            trainer.load_checkpoint(out_dir / "checkpoints" / "last.pt")
    except BaseException:
        lock.discard()
        raise
    lock.stamp(" ".join(["egr-train", *(overrides or [])]))
    handler = _job_log(out_dir, hydra_cfg)
    try:
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        if overrides is not None:
            (out_dir / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
        _save_hydra_files(out_dir, cfg, overrides, hydra_cfg)
        rows = trainer.run()
        write_finished(out_dir, trainer.iteration_index, frozen_config(config))
        (out_dir / "error.txt").unlink(missing_ok=True)  # an earlier failed attempt's
        return rows
    finally:
        if handler is not None:
            logging.getLogger().removeHandler(handler)
            handler.close()
        lock.release()


def _lock(out_dir: Path) -> DirectoryLock:
    global _PRELOCKED
    if _PRELOCKED is not None and _PRELOCKED.directory.resolve() == out_dir.resolve():
        lock, _PRELOCKED = _PRELOCKED, None
        return lock
    try:
        return DirectoryLock(out_dir).acquire()
    except LockedError as e:
        raise RunError(str(e)) from None


def _job_log(out_dir: Path, hydra_cfg: DictConfig | None) -> logging.Handler | None:
    """The job log Hydra would have opened (``<run dir>/<job name>.log``), opened now that the
    run's checks passed (conf/hydra/job_logging/egr.yaml leaves it out)."""
    if hydra_cfg is None:
        return None
    handler = logging.FileHandler(out_dir / f"{hydra_cfg.hydra.job.name}.log")
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logging.getLogger().addHandler(handler)
    return handler


def _save_hydra_files(out_dir, cfg, overrides, hydra_cfg) -> None:
    """Hydra's ``.hydra/`` files, written after the checks (``hydra.output_subdir`` is null)."""
    if hydra_cfg is None:
        return
    hydra_dir = out_dir / ".hydra"
    hydra_dir.mkdir(exist_ok=True)
    (hydra_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    (hydra_dir / "hydra.yaml").write_text(OmegaConf.to_yaml(hydra_cfg))
    (hydra_dir / "overrides.yaml").write_text(OmegaConf.to_yaml(list(overrides or [])))


def read_metric_rows(out_dir: Path) -> list[dict]:
    """``metrics.csv`` as rows of numbers (blanks as nan)."""
    path = out_dir / "metrics.csv"
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = [
            {k: float(v) if v != "" else math.nan for k, v in r.items()} for r in csv.DictReader(f)
        ]
    return [{**r, M.ITERATION: int(r[M.ITERATION])} for r in rows]


def renamed_keys_in(overrides: list[str]) -> list[str]:
    """Messages for command-line overrides that use a key renamed in :data:`RENAMED_KEYS`."""
    out = []
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key in RENAMED_KEYS:
            out.append(f"{key} was renamed {RENAMED_KEYS[key]}: use {RENAMED_KEYS[key]}=...")
    return out


def preflight(argv: list[str]) -> list[str]:
    """Problems found in the command line before Hydra creates or writes anything. An explicit
    run or sweep directory is locked here, before Hydra makes it (and kept for the process)."""
    global _PRELOCKED
    problems = renamed_keys_in(argv)
    values = {a.split("=", 1)[0].lstrip("+~"): a.split("=", 1)[1] for a in argv if "=" in a}
    if any(a in ("-m", "--multirun") for a in argv):
        sweep_dir = values.get("hydra.sweep.dir")
        if problems or not sweep_dir or "${" in sweep_dir:
            return problems
        if not _writable(Path(sweep_dir)):
            return [f"cannot write the sweep directory {sweep_dir} (permission denied)"]
        try:  # held until the process ends: the sweep's jobs lock their own directories
            _SWEEP_LOCKS.append(DirectoryLock(sweep_dir, "sweep directory").acquire())
        except LockedError as e:
            problems.append(str(e))
        return problems
    resume = values.get("resume", "false")
    try:
        check_resume_target(resume)
    except RunError as e:
        problems.append(str(e))
        return problems
    run_dir = values.get("hydra.run.dir")
    mode, target = resume_mode(resume)
    if target is not None:
        run_dir = str(target)
    if problems or not run_dir or "${" in run_dir:
        return problems
    if not _writable(Path(run_dir)):
        return [f"cannot write the run directory {run_dir} (permission denied)"]
    if mode == "no" and holds_run(Path(run_dir)):
        return [
            f"{run_dir} already holds a run; continue it with resume=true, or give the new run "
            "its own hydra.run.dir"
        ]
    try:
        _PRELOCKED = DirectoryLock(run_dir).acquire()
    except LockedError as e:
        return [str(e)]
    if mode == "no" and holds_run(Path(run_dir)):  # a run that started before we locked
        _PRELOCKED.discard()
        _PRELOCKED = None
        return [f"{run_dir} already holds a run; give the new run its own hydra.run.dir"]
    return problems


_SWEEP_LOCKS: list[DirectoryLock] = []


def _writable(directory: Path) -> bool:
    """Whether ``directory`` exists and is writable, or could be created."""
    for d in (directory, *directory.parents):
        if d.exists():
            return os.access(d, os.W_OK | os.X_OK)
    return True


@hydra.main(config_path="pkg://egr_gp.conf", config_name="config", version_base="1.3")
def _main(cfg: DictConfig) -> None:
    from egr_gp.training.trainer import CheckpointError

    hc = HydraConfig.get()
    out_dir = hc.runtime.output_dir
    try:
        run(cfg, out_dir, list(hc.overrides.task), HydraConfig.instance().cfg)
    except (ValueError, CheckpointError, OSError) as e:
        message = f"egr-train: error: {e}"
        if hc.mode != RunMode.MULTIRUN:
            _discard_default_dir(hc, out_dir)
            print(message, file=sys.stderr)
            sys.exit(2)
        _job_failed(hc, out_dir, message)
    except Exception as e:  # noqa: BLE001 - in a multirun, one job's crash must not hide
        if hc.mode != RunMode.MULTIRUN:  # a single run keeps its traceback
            raise
        log.exception("job %s failed", hc.job.num)
        trace = traceback.format_exc()
        _job_failed(hc, out_dir, f"egr-train: error: {type(e).__name__}: {e}", trace)


def _discard_default_dir(hc, out_dir: str) -> None:
    """A refused single run under the default (unique) directory name removes the directory
    Hydra made for it, when nothing but empty files is in it."""
    if not any(o.startswith("hydra.run.dir=") for o in hc.overrides.hydra):
        lock = DirectoryLock(out_dir)
        try:
            lock.acquire()
        except (LockedError, OSError):
            return
        lock.created = True
        lock.discard()
        # and the empty parents Hydra made for it (outputs/<date>), up to the working directory
        cwd = Path.cwd().resolve()
        for parent in Path(out_dir).resolve().parents:
            if parent == cwd or cwd not in parent.parents:
                break
            try:
                parent.rmdir()
            except OSError:
                break


def _job_failed(hc, out_dir: str, message: str, detail: str = "") -> None:
    """A multirun goes on with the other jobs; this one is reported on stderr, marked with
    ``error.txt`` in its directory (unless another process holds the directory or it holds a
    finished run: a clean run never gets one) and counted for the sweep's exit status."""
    job = " ".join(hc.overrides.task)
    print(f"{message} (job {hc.job.num}: {job})", file=sys.stderr)
    try:
        with DirectoryLock(out_dir):
            if read_finished(Path(out_dir)) is None:
                Path(out_dir, "error.txt").write_text(message + "\n" + detail)
    except (LockedError, ValueError, OSError):
        pass
    failures = os.environ.get(_FAILURES_ENV)
    if failures:
        with open(failures, "a") as f:
            f.write(f"job {hc.job.num} ({job}): {message.removeprefix('egr-train: error: ')}\n")


def main() -> None:
    global _PRELOCKED
    argv = sys.argv[1:]
    for message in preflight(argv):
        print(f"egr-train: error: {message}", file=sys.stderr)
        sys.exit(2)
    with tempfile.NamedTemporaryFile("r", prefix="egr-train-failures-", delete=False) as f:
        os.environ[_FAILURES_ENV] = f.name
    try:
        _main()
        failed = Path(f.name).read_text()
    finally:
        Path(f.name).unlink(missing_ok=True)
        if _PRELOCKED is not None:  # never reached run() (e.g. --cfg job, --help)
            _PRELOCKED.discard()
            _PRELOCKED = None
        for lock in _SWEEP_LOCKS:
            lock.release()
    if failed:
        print(
            f"egr-train: {failed.count(chr(10))} job(s) of the sweep failed:\n{failed}",
            end="",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
