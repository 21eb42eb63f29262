"""Checkpoints: a format tag, an atomic write, and a config check that names the fields.

A checkpoint is a plain dict of tensors, numbers and containers (loaded with
``weights_only=True``, so a foreign pickle cannot run code): the format tag, the iteration, the
config sections that must match to continue, the trainer's state and the metric rows so far.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import torch

CHECKPOINT_FORMAT = "egr-gp-checkpoint-v2"
# Config sections that must match for a checkpoint to be continued: every setting that changes
# the trajectory. These trainer fields may change (length, bookkeeping and output only).
FROZEN_SECTIONS = ("env", "reward", "model", "trainer")
RESUMABLE_FIELDS = {
    "trainer": {
        "iterations",
        "seed_batch",
        "checkpoint_every",
        "progress",
        "figures",
        "threads",
        "keep_heap",
        "posterior_maps",
        "map_resolution",
        "diagnostics",
        "diagnostics_every",
        "diagnostics_plus",
    },
    "model": {"fit_threads"},  # like trainer.threads: how many threads, not what is computed
}
# Fields that left the schema, each with the value every run had (None: any value; the trainer
# set the seeds from trainer.seed): a record made before holds them and is compared without them.
RETIRED_FIELDS = {
    "model": {"seed": None, "fit_objective": "sgpr", "fit_bound": "direct"},
    "reward": {"neural": {"seed": None}},
}
STATE_KEYS = ("iteration", "elapsed", "config", "policy", "optimizer", "model", "rng", "rows")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be continued (corrupt, foreign, or from another config)."""


class OutputError(OSError):
    """An output file of a run could not be written (a full disk, a file size limit)."""


def write_failed(path: Path, run_dir: Path, error: BaseException) -> OutputError:
    """The error for a failed write of ``path`` in the run ``run_dir``, with the recovery that
    works: the last good checkpoint, when there is one, is kept and continues the run."""
    reason = getattr(error, "strerror", None) or str(error).strip().splitlines()[0][:120]
    last = run_dir / "checkpoints" / "last.pt"
    if last.is_file():
        hint = (
            f"the last good checkpoint {last} is kept: free disk space, then rerun the same "
            f"command with resume={run_dir}"
        )
    else:
        hint = "no checkpoint was written yet: free disk space and rerun in a new directory"
    return OutputError(f"could not write {path} ({reason}); {hint}")


def plain(section: Any) -> Any:
    """A config section as plain, comparable, checkpoint-safe containers."""
    if dataclasses.is_dataclass(section):
        return {f.name: plain(getattr(section, f.name)) for f in dataclasses.fields(section)}
    if isinstance(section, dict):
        return {k: plain(x) for k, x in section.items()}
    if isinstance(section, (list, tuple)):
        return [plain(x) for x in section]
    if isinstance(section, float) and math.isinf(section):
        return str(section)
    return section


def frozen_config(cfg: Any) -> dict[str, Any]:
    """The settings of ``cfg`` a checkpoint records and checks: :data:`FROZEN_SECTIONS` less
    :data:`RESUMABLE_FIELDS`."""
    out = {}
    for key in FROZEN_SECTIONS:
        section = plain(getattr(cfg, key))
        if section is None:  # no model (g, d, dpp, nn)
            out[key] = None
            continue
        free = RESUMABLE_FIELDS.get(key, set())
        out[key] = {k: v for k, v in section.items() if k not in free}
    return out


def save(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically: a kill or a power cut mid-write keeps the previous
    file (the new one is written beside it, flushed to disk, then renamed over it, and the
    directory entry is flushed too)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save({"format": CHECKPOINT_FORMAT, **state}, path)
    return path


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` to ``path`` through a temporary file, with fsync of the file and the
    directory around ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
    except (OSError, RuntimeError) as e:  # torch reports a short write as a RuntimeError
        tmp.unlink(missing_ok=True)
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        raise write_failed(path, run_dir, e) from None
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def load(path: str | Path, cfg: Any, map_location: Any = None) -> dict[str, Any]:
    """Read a checkpoint and check that it continues ``cfg``; raises :class:`CheckpointError`.

    ``map_location``: the device its tensors are loaded to (the run's device)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint to resume at {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty (0 bytes): not a readable egr-gp checkpoint")
    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not ours or corrupt"
        first = (str(e).strip().splitlines() or [""])[0][:200]
        raise CheckpointError(
            f"{path} is not a readable egr-gp checkpoint ({type(e).__name__}"
            + (f": {first})" if first else ")")
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path} is not an egr-gp checkpoint (format {CHECKPOINT_FORMAT} expected)"
        )
    missing = [k for k in STATE_KEYS if k not in state]
    if missing or not isinstance(state.get("config"), dict):
        raise CheckpointError(f"{path} is incomplete: it lacks {', '.join(missing) or 'config'}")
    diff = config_diff(state["config"], frozen_config(cfg))
    if diff:
        raise CheckpointError(
            f"{path} was made with a different config (fields {', '.join(diff)}); resume with "
            "the same config (only trainer.iterations, checkpoint_every, progress, threads and "
            "the output options may change)"
        )
    return state


def check_progress(state: dict[str, Any], path: Path, iterations: int, metrics: Path) -> None:
    """A checkpoint's progress must be one this run can continue: its iteration an int in
    ``0..iterations`` (a run cannot be shortened), its rows exactly iterations ``0..k-1``, and
    ``metrics`` (the run's ``metrics.csv``, written before each checkpoint) holding at least
    those rows in that order. Raises :class:`CheckpointError` naming what is wrong."""
    k, rows, elapsed = state["iteration"], state["rows"], state.get("elapsed", 0.0)
    if not isinstance(k, int) or isinstance(k, bool) or k < 0:
        raise CheckpointError(f"{path} holds iteration {k!r}: not an iteration (an int >= 0)")
    ok = isinstance(elapsed, (int, float)) and not isinstance(elapsed, bool)
    if not ok or not math.isfinite(elapsed) or elapsed < 0:
        raise CheckpointError(
            f"{path} holds elapsed {elapsed!r:.40}: not a training time (a finite number >= 0)"
        )
    if not isinstance(rows, list):
        raise CheckpointError(
            f"{path} holds rows {rows!r:.40}: not the metric rows (a list of mappings)"
        )
    if k > iterations:
        raise CheckpointError(
            f"{path} is at iteration {k}, beyond trainer.iterations={iterations}; a run cannot "
            f"be shortened: resume with trainer.iterations >= {k}"
        )
    done = [r.get("iteration") if isinstance(r, dict) else None for r in rows]
    if done != list(range(k)):
        raise CheckpointError(
            f"{path} is at iteration {k} but holds {len(done)} metric rows: they must be the "
            f"rows of iterations 0..{k - 1}, once each, in order"
        )
    if k and metrics.is_file():
        try:
            with open(metrics, newline="") as f:
                written = [r.get("iteration") for r in csv.DictReader(f)][:k]
        except (csv.Error, UnicodeDecodeError, OSError) as e:
            raise CheckpointError(f"{metrics} is not a readable metrics table ({e})") from None
        if written != [str(i) for i in range(k)]:
            raise CheckpointError(
                f"{path} is at iteration {k} but {metrics} does not hold its rows 0..{k - 1} "
                f"in order ({len(written)} of them found): the two are not of one run"
            )


def config_diff(theirs: dict[str, Any], ours: dict[str, Any]) -> list[str]:
    """The dotted fields where two frozen configs differ. A field ``theirs`` lacks (a record
    made before the field existed) counts as the field's default; one that left the schema
    (:data:`RETIRED_FIELDS`) is not compared when the record holds the value every run had; and
    where ``ours`` has no model (a reward that reads none), the record's model is not compared
    (records made before held the unused settings of a sparse GP there). A field that became
    resumable after the record was made (:data:`RESUMABLE_FIELDS`) is not compared either."""
    theirs = _without_retired(theirs, ours, RETIRED_FIELDS)
    if isinstance(theirs, dict):
        theirs = {
            key: {f: v for f, v in section.items() if f not in RESUMABLE_FIELDS[key]}
            if key in RESUMABLE_FIELDS and isinstance(section, dict)
            else section
            for key, section in theirs.items()
        }
    if isinstance(theirs, dict) and ours.get("model") is None:
        theirs = {**theirs, "model": None}
    return _diff(_with_defaults(theirs, ours, frozen_config(_default_config(ours))), ours)


def _without_retired(record: Any, ours: Any, retired: dict[str, Any]) -> Any:
    """``record`` less the retired fields ``ours`` lacks that hold the value every run had."""
    if not (isinstance(record, dict) and isinstance(ours, dict)):
        return record
    out = dict(record)
    for key, spec in retired.items():
        if isinstance(spec, dict):
            out[key] = _without_retired(out.get(key), ours.get(key), spec)
            if key not in record:
                del out[key]
        elif key in out and key not in ours and (spec is None or out[key] == spec):
            del out[key]
    return out


def _diff(theirs: dict[str, Any], ours: dict[str, Any]) -> list[str]:
    out = []
    for key in sorted(set(theirs) | set(ours)):
        a, b = theirs.get(key), ours.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += [f"{key}.{d}" for d in _diff(a, b)]
        elif a != b:
            out.append(key)
    return out


def _with_defaults(record: Any, ours: Any, defaults: Any) -> Any:
    """``record`` with the fields ``ours`` has and it lacks set to their schema defaults."""
    if not (isinstance(record, dict) and isinstance(ours, dict) and isinstance(defaults, dict)):
        return record
    filled = {k: _with_defaults(v, ours.get(k), defaults.get(k)) for k, v in record.items()}
    for key in ours.keys() - filled.keys():
        if key in defaults and not isinstance(defaults[key], dict):
            filled[key] = defaults[key]
    return filled


def _default_config(ours: dict[str, Any]):
    """The schema's defaults, with the defaults of ``ours``'s model kind as the model."""
    from egr_gp.models import model_spec  # imported when needed
    from egr_gp.training.config import Config

    kind = (ours.get("model") or {}).get("kind")
    try:
        return Config(model=model_spec(kind).config() if kind else None)
    except ValueError:  # a kind no longer registered: its fields are compared as they are
        return Config()


def stack_optimizer_states(states: list[dict[str, Any]]) -> dict[str, Any]:
    """The Adam states of the seeds' policies (each rover-first) as the state of their stacked
    policies (seed-major, as :class:`~egr_gp.training.policies.PolicyEnsemble` stacks them)."""
    first = states[0]
    return {
        "state": {
            i: {
                m: v if m == "step" else torch.cat([st["state"][i][m] for st in states])
                for m, v in first["state"][i].items()
            }
            for i in first["state"]
        },
        "param_groups": first["param_groups"],
    }
