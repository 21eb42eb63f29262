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

import logging
import os
import sys
import tempfile
import traceback
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from egr_gp.training.config import register_schemas
from egr_gp.training.launch import (  # noqa: F401 - run, plan, RunError: egr-train's API
    PRELOCKED,
    RunError,
    check_resume_target,
    plan,
    read_metric_rows,
    resume_mode,
    run,
)
from egr_gp.training.rundir import DirectoryLock, LockedError, holds_run, read_finished
from egr_gp.training.schemas import load_plugins

# where multirun jobs report failures to the parent process (a file it made)
_FAILURES_ENV = "EGR_TRAIN_FAILURES"
log = logging.getLogger(__name__)
# the registrations of installed packages (entry points "egr_gp.plugins"), then every registry
# in Hydra's ConfigStore; at import, so that a multirun's worker processes have them too
load_plugins()
register_schemas()


def preflight(argv: list[str]) -> list[str]:
    """Problems found in the command line before Hydra creates or writes anything. An explicit
    run or sweep directory is locked here, before Hydra makes it (and kept for the process)."""
    values = override_values(argv)
    if any(a in ("-m", "--multirun") for a in argv):
        sweep_dir = values.get("hydra.sweep.dir")
        if not sweep_dir or "${" in sweep_dir:
            return []
        if not _writable(Path(sweep_dir)):
            return [f"cannot write the sweep directory {sweep_dir} (permission denied)"]
        try:  # held until the process ends: the sweep's jobs lock their own directories
            _SWEEP_LOCKS.append(DirectoryLock(sweep_dir, "sweep directory").acquire())
        except LockedError as e:
            return [str(e)]
        return []
    resume = values.get("resume", "false")
    try:
        check_resume_target(resume)
    except RunError as e:
        return [str(e)]
    run_dir = values.get("hydra.run.dir")
    mode, target = resume_mode(resume)
    if target is not None:
        run_dir = str(target)
    if not run_dir or "${" in run_dir:
        return []
    if not _writable(Path(run_dir)):
        return [f"cannot write the run directory {run_dir} (permission denied)"]
    if mode == "no" and holds_run(Path(run_dir)):
        return [
            f"{run_dir} already holds a run; continue it with resume=true, or give the new run "
            "its own hydra.run.dir"
        ]
    try:
        lock = DirectoryLock(run_dir).acquire()
    except LockedError as e:
        return [str(e)]
    if mode == "no" and holds_run(Path(run_dir)):  # a run that started before we locked
        lock.discard()
        return [f"{run_dir} already holds a run; give the new run its own hydra.run.dir"]
    PRELOCKED.append(lock)
    return []


_SWEEP_LOCKS: list[DirectoryLock] = []


def override_values(argv: list[str]) -> dict[str, str]:
    """``{key: value}`` of the command line's ``key=value`` overrides as Hydra reads them (quotes
    removed: ``hydra.run.dir='runs/x'`` is ``runs/x``); a value Hydra's grammar refuses is kept as
    written (Hydra then names it)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser, out = OverridesParser.create(), {}
    for a in argv:
        if "=" not in a or a.startswith("-"):
            continue
        key, raw = a.split("=", 1)
        try:
            (override,) = parser.parse_overrides([a])
            value = override.value()
            out[key.lstrip("+~")] = raw if not isinstance(value, str) else value
        except Exception:  # noqa: BLE001 - Hydra reports a malformed override itself
            out[key.lstrip("+~")] = raw
    return out


def with_run_dir_of_resume(argv: list[str]) -> list[str]:
    """``resume=<run dir>`` without ``hydra.run.dir`` also makes that directory Hydra's run
    directory, so Hydra creates no default ``outputs/<date>/<time>`` beside it."""
    values = override_values(argv)
    if any(a in ("-m", "--multirun") for a in argv) or "hydra.run.dir" in values:
        return argv
    _, target = resume_mode(values.get("resume", "false"))
    return argv if target is None else [*argv, f"hydra.run.dir={target}"]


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
        if isinstance(e, OSError) and not e.filename:  # name where it was writing
            message = f"egr-train: error: {e.strerror or e} while writing the run in {out_dir}"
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
    argv = sys.argv[1:] = with_run_dir_of_resume(sys.argv[1:])
    for message in preflight(argv):
        print(f"egr-train: error: {message}", file=sys.stderr)
        sys.exit(2)
    try:
        with tempfile.NamedTemporaryFile("r", prefix="egr-train-failures-", delete=False) as f:
            os.environ[_FAILURES_ENV] = f.name
    except OSError as e:  # no temporary directory to write in (a full disk, ulimit -f)
        while PRELOCKED:
            PRELOCKED.pop().discard()
        for lock in _SWEEP_LOCKS:
            lock.discard()
        print(f"egr-train: error: no usable temporary directory ({e})", file=sys.stderr)
        sys.exit(2)
    try:
        _main()
        failed = Path(f.name).read_text()
    finally:
        Path(f.name).unlink(missing_ok=True)
        while PRELOCKED:  # never reached run() (e.g. --cfg job, --help)
            PRELOCKED.pop().discard()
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
