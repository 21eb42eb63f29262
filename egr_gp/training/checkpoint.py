"""Checkpoints: a format tag, an atomic write, and a config check that names the fields.

A checkpoint is a plain dict of tensors, numbers and containers (loaded with
``weights_only=True``, so a foreign pickle cannot run code): the format tag, the iteration, the
config sections that must match to continue, the trainer's state and the metric rows so far.
"""

from __future__ import annotations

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
        "checkpoint_every",
        "progress",
        "threads",
        "posterior_maps",
        "map_resolution",
        "diagnostics",
    }
}
STATE_KEYS = ("iteration", "elapsed", "config", "policy", "optimizer", "model", "rng", "rows")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be continued (corrupt, foreign, or from another config)."""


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
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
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


def config_diff(theirs: dict[str, Any], ours: dict[str, Any]) -> list[str]:
    """The dotted fields where two frozen configs differ."""
    out = []
    for key in sorted(set(theirs) | set(ours)):
        a, b = theirs.get(key), ours.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += [f"{key}.{d}" for d in config_diff(a, b)]
        elif a != b:
            out.append(key)
    return out
