"""``egr-train``: the Hydra entry point of the trainer.

``egr-train --help`` lists the groups and examples (``conf/config.yaml``, ``hydra.help``).
The configuration ships inside the package (``egr_gp.conf``, the repository's ``conf/``), so the
installed command finds it from any directory. A bad value stops before training with one line
naming the field and exit status 2. A run never shares or overwrites another run's directory:
the default directory name holds the time to the microsecond and a per-process suffix, and a
directory that already holds a run is refused unless the run is resumed (``resume=true``,
``resume=auto`` or ``resume=<run dir>``), whose checkpoint must match every setting that changes
the trajectory. In a multirun, a job with a bad config is reported and skipped; the sweep goes
on and exits 1 at the end.
"""

from __future__ import annotations

import logging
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

from egr_gp.training.config import (  # importing it registers the schemas
    RENAMED_KEYS,
    Config,
    validate_config,
)

# files whose presence means a directory holds a run
RUN_FILES = ("metrics.csv", "config.yaml", "checkpoints/last.pt")
RESUME_FLAGS = {"true": "yes", "false": "no", "auto": "auto"}
# where multirun jobs report failures to the parent process (a file it made)
_FAILURES_ENV = "EGR_TRAIN_FAILURES"
log = logging.getLogger(__name__)


class RunError(ValueError):
    """A run that must not start (its directory or its resume request is wrong)."""


def holds_run(directory: Path) -> bool:
    return any((directory / f).exists() for f in RUN_FILES)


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


def run(cfg: DictConfig, out_dir: str | Path, overrides: list[str] | None = None) -> list[dict]:
    """Validate ``cfg`` and train in ``out_dir`` (resuming if asked); returns the metric rows.

    Nothing in the run directory is written before the config is valid and, on resume, the
    checkpoint is accepted.
    """
    from egr_gp.training.trainer import CheckpointError, Trainer

    config: Config = OmegaConf.to_object(cfg)
    validate_config(config)
    check_resume_target(config.resume)
    mode, target = resume_mode(config.resume)
    out_dir = Path(target if target is not None else out_dir)
    checkpoint = out_dir / "checkpoints" / "last.pt"
    if mode == "yes" and not checkpoint.is_file():
        raise CheckpointError(f"no checkpoint to resume at {checkpoint}")
    # auto: continue where a checkpoint exists (an interrupted sweep), else start afresh
    resume = mode in ("yes", "path") or (mode == "auto" and checkpoint.is_file())
    if mode == "no" and holds_run(out_dir):
        raise RunError(
            f"{out_dir} already holds a run; continue it with resume=true (or resume={out_dir}), "
            "or give the new run its own hydra.run.dir"
        )
    trainer = Trainer(config, out_dir)
    if resume:
        trainer.load_checkpoint(checkpoint)
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    if overrides is not None:
        (out_dir / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
    return trainer.run()


def renamed_keys_in(overrides: list[str]) -> list[str]:
    """Messages for command-line overrides that use a key renamed in :data:`RENAMED_KEYS`."""
    out = []
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key in RENAMED_KEYS:
            out.append(f"{key} was renamed {RENAMED_KEYS[key]}: use {RENAMED_KEYS[key]}=...")
    return out


def preflight(argv: list[str]) -> list[str]:
    """Problems found in the command line before Hydra creates or writes anything."""
    problems = renamed_keys_in(argv)
    if any(a in ("-m", "--multirun") for a in argv):
        return problems
    values = {a.split("=", 1)[0].lstrip("+~"): a.split("=", 1)[1] for a in argv if "=" in a}
    resume = values.get("resume", "false")
    try:
        check_resume_target(resume)
    except RunError as e:
        problems.append(str(e))
        return problems
    run_dir = values.get("hydra.run.dir")
    mode, _ = resume_mode(resume)
    if run_dir and "${" not in run_dir and mode == "no" and holds_run(Path(run_dir)):
        problems.append(
            f"{run_dir} already holds a run; continue it with resume=true, or give the new run "
            "its own hydra.run.dir"
        )
    if run_dir and "${" not in run_dir and not _writable(Path(run_dir)):
        problems.append(f"cannot write the run directory {run_dir} (permission denied)")
    return problems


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
        run(cfg, out_dir, list(hc.overrides.task))
    except (ValueError, CheckpointError, OSError) as e:
        message = f"egr-train: error: {e}"
        if hc.mode != RunMode.MULTIRUN:
            print(message, file=sys.stderr)
            sys.exit(2)
        _job_failed(hc, out_dir, message)
    except Exception as e:  # noqa: BLE001 - in a multirun, one job's crash must not hide
        if hc.mode != RunMode.MULTIRUN:  # a single run keeps its traceback
            raise
        log.exception("job %s failed", hc.job.num)
        trace = traceback.format_exc()
        _job_failed(hc, out_dir, f"egr-train: error: {type(e).__name__}: {e}", trace)


def _job_failed(hc, out_dir: str, message: str, detail: str = "") -> None:
    """A multirun goes on with the other jobs; this one is reported on stderr, marked with
    ``error.txt`` in its directory and counted for the sweep's exit status."""
    job = " ".join(hc.overrides.task)
    print(f"{message} (job {hc.job.num}: {job})", file=sys.stderr)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    Path(out_dir, "error.txt").write_text(message + "\n" + detail)
    failures = os.environ.get(_FAILURES_ENV)
    if failures:
        with open(failures, "a") as f:
            f.write(f"job {hc.job.num} ({job}): {message.removeprefix('egr-train: error: ')}\n")


def main() -> None:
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
    if failed:
        print(
            f"egr-train: {failed.count(chr(10))} job(s) of the sweep failed:\n{failed}",
            end="",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
