"""Starting a run in its directory: the checks, the lock, the resume plan, the seed axis's
per-seed directories, and what a run writes besides the trainer's outputs (``config.yaml``,
``overrides.yaml``, Hydra's ``.hydra/`` files and the job log), in that order: nothing is written
before every check has passed. :func:`run` is what ``egr-train`` calls (:mod:`.cli`).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import logging
import math
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf

from egr_gp.training import metrics as M
from egr_gp.training.checkpoint import config_diff, frozen_config
from egr_gp.training.config import Config, validate_config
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
log = logging.getLogger(__name__)
# a run directory this process locked in egr-train's main() before Hydra (an explicit
# hydra.run.dir), handed to run() when it starts there
PRELOCKED: list[DirectoryLock] = []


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
        rows = _metric_row_count(out_dir)
        if rows is not None and rows != done:
            raise RunError(
                f"{out_dir / 'finished.json'} says {done} iterations but {out_dir / 'metrics.csv'} "
                f"holds {rows} rows: the two are not of one run; it is left as it is"
            )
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
    """Validate ``cfg`` and train in ``out_dir`` (resuming if asked); returns the metric rows
    (of the first seed, with a seed axis).

    The directory (and with ``trainer.seed_batch`` > 1 each seed's ``<out_dir>/seed<k>``) is
    locked for this process first (:class:`DirectoryLock`; another process there is refused).
    Nothing in it is written before the config is valid, the resume plan accepted and, on
    resume, the checkpoint accepted; a refused run that created the directory removes it again.
    A finished run with the same settings is left untouched (its rows are returned); with a
    seed axis, each seed is planned on its own and the seeds left to train run as batches of
    the seeds at the same point. ``hydra_cfg``: Hydra's config, saved as ``.hydra/hydra.yaml``.
    """
    from egr_gp.training.trainer import Trainer

    config: Config = OmegaConf.to_object(cfg)
    validate_config(config)
    check_resume_target(config.resume)
    mode, target = resume_mode(config.resume)
    out_dir = Path(target if target is not None else out_dir)
    t = config.trainer
    seeds = [t.seed + k for k in range(t.seed_batch)]
    dirs = [out_dir] if t.seed_batch == 1 else [out_dir / f"seed{k}" for k in seeds]
    locks = [_lock(out_dir)]
    try:
        _check_one_kind(out_dir, t.seed_batch)
        if t.seed_batch > 1:
            locks += [_lock(d) for d in dirs]
        plans = [plan(_seed_config(config, k), d, mode) for k, d in zip(seeds, dirs, strict=True)]
        trainers = []
        for batch, what in _batches(seeds, dirs, plans):
            trainer = Trainer(config, out_dir, seeds=batch)
            if what == "resume":
                trainer.load_checkpoint([o / "checkpoints" / "last.pt" for o in trainer.outs])
            trainers.append(trainer)
    except BaseException:
        for lock in reversed(locks):
            lock.discard()
        raise
    if not trainers:
        log.info("run %s has finished its %d iterations: nothing to do", out_dir, t.iterations)
        for lock in locks:
            lock.release()
        return read_metric_rows(dirs[0])
    for lock in locks:
        lock.stamp(" ".join(["egr-train", *(overrides or [])]))
    handler = _job_log(out_dir, hydra_cfg)
    try:
        rows = None
        for trainer in trainers:
            for k, d in zip(trainer.seeds, trainer.outs, strict=True):
                seed_cfg = cfg if t.seed_batch == 1 else _seed_dictconfig(cfg, k)
                seed_overrides = overrides if t.seed_batch == 1 else _seed_overrides(overrides, k)
                (d / "config.yaml").write_text(OmegaConf.to_yaml(seed_cfg, resolve=True))
                if seed_overrides is not None:
                    (d / "overrides.yaml").write_text(yaml.safe_dump(list(seed_overrides)))
                _save_hydra_files(d, seed_cfg, seed_overrides, hydra_cfg)
            first = trainer.run()
            rows = first if rows is None and trainer.seeds[0] == seeds[0] else rows
            for k, d in zip(trainer.seeds, trainer.outs, strict=True):
                frozen = frozen_config(_seed_config(config, k))
                write_finished(d, trainer.iteration_index, frozen)
                (d / "error.txt").unlink(missing_ok=True)  # an earlier failed attempt's
        (out_dir / "error.txt").unlink(missing_ok=True)
        return rows if rows is not None else read_metric_rows(dirs[0])
    finally:
        if handler is not None:
            logging.getLogger().removeHandler(handler)
            handler.close()
        for lock in locks:
            lock.release()


def _metric_row_count(out_dir: Path) -> int | None:
    """The rows of ``out_dir``'s metrics.csv (None without one); a RunError naming an unreadable
    one."""
    path = out_dir / "metrics.csv"
    if not path.is_file():
        return None
    try:
        with open(path, newline="") as f:
            return sum(1 for _ in csv.DictReader(f))
    except (csv.Error, UnicodeDecodeError, OSError) as e:
        raise RunError(f"{path} is not a readable metrics table ({e})") from None


def _check_one_kind(out_dir: Path, seed_batch: int) -> None:
    """A RunError when ``out_dir`` holds the other kind of run, whatever ``resume`` says: a seed
    batch's root holds only its ``seed<k>`` runs, and a single run no seed batch (nested, the
    report would count a seed twice)."""
    if seed_batch > 1 and holds_run(out_dir):
        raise RunError(
            f"{out_dir} holds a run of one seed; a seed batch (trainer.seed_batch={seed_batch}) "
            "needs a directory of its own"
        )
    batch = sorted(p.name for p in _seed_dirs(out_dir))
    if seed_batch == 1 and batch:
        raise RunError(
            f"{out_dir} is a seed batch's directory ({', '.join(batch[:3])}"
            f"{', ...' if len(batch) > 3 else ''}); a single run needs a directory of its own "
            "(or continue the batch with its trainer.seed and trainer.seed_batch)"
        )


def _seed_dirs(out_dir: Path) -> list[Path]:
    """The ``seed<k>`` directories of ``out_dir`` that hold a run (a seed batch's)."""
    if not out_dir.is_dir():
        return []
    return [p for p in out_dir.glob("seed*") if p.name[4:].isdigit() and holds_run(p)]


def _seed_config(config: Config, seed: int) -> Config:
    """The config of one seed's run alone."""
    if config.trainer.seed_batch == 1:
        return config
    trainer = dataclasses.replace(config.trainer, seed=seed, seed_batch=1)
    return dataclasses.replace(config, trainer=trainer)


def _seed_dictconfig(cfg: DictConfig, seed: int) -> DictConfig:
    one = copy.deepcopy(cfg)
    one.trainer.seed, one.trainer.seed_batch = seed, 1
    return one


def _seed_overrides(overrides: list[str] | None, seed: int) -> list[str] | None:
    """A batch job's overrides as those of the seed's separate run."""
    if overrides is None:
        return None
    drop = ("trainer.seed=", "trainer.seed_batch=", "+trainer.seed=", "++trainer.seed=")
    kept = [o for o in overrides if not o.startswith(drop)]
    return [*kept, f"trainer.seed={seed}"]


def _batches(seeds, dirs, plans) -> list[tuple[list[int], str]]:
    """The seeds left to train, in batches that start from one point: the fresh ones together,
    the resumed ones by their checkpoint's iteration (a batch killed while writing its seeds'
    checkpoints resumes as two batches); finished seeds are left out."""
    groups: dict[tuple[str, int], list[int]] = {}
    for seed, d, what in zip(seeds, dirs, plans, strict=True):
        if what == "finished":
            continue
        at = _checkpoint_iteration(d) if what == "resume" else 0
        groups.setdefault((what, at), []).append(seed)
    return [(batch, what) for (what, _), batch in groups.items()]


def _checkpoint_iteration(run_dir: Path) -> int:
    """The iteration of a run's checkpoint (-1 if unreadable: its load names the problem)."""
    import torch

    try:
        state = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
        return int(state["iteration"])
    except Exception:  # noqa: BLE001 - the resume itself reports what is wrong
        return -1


def _lock(out_dir: Path) -> DirectoryLock:
    for lock in PRELOCKED:
        if lock.directory.resolve() == out_dir.resolve():
            PRELOCKED.remove(lock)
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
