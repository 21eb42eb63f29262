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
# Config sections that must match for a checkpoint to be continued (trainer.iterations may grow).
FROZEN_SECTIONS = ("env", "reward", "model")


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
    """The sections of ``cfg`` a checkpoint records and checks."""
    return {key: plain(getattr(cfg, key)) for key in FROZEN_SECTIONS}


def save(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (a kill mid-write keeps the previous file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"format": CHECKPOINT_FORMAT, **state}, tmp)
    os.replace(tmp, path)
    return path


def load(path: str | Path, cfg: Any) -> dict[str, Any]:
    """Read a checkpoint and check that it continues ``cfg``; raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint to resume at {path}")
    try:
        state = torch.load(path, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not ours or corrupt"
        raise CheckpointError(
            f"{path} is not a readable egr-gp checkpoint ({type(e).__name__}: "
            f"{str(e).splitlines()[0][:200]})"
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path} is not an egr-gp checkpoint (format {CHECKPOINT_FORMAT} expected)"
        )
    ours = frozen_config(cfg)
    for key in FROZEN_SECTIONS:
        theirs = state["config"][key]
        if theirs != ours[key]:
            diff = sorted(
                k for k in set(ours[key]) | set(theirs) if ours[key].get(k) != theirs.get(k)
            )
            raise CheckpointError(
                f"{path} was made with a different {key} config "
                f"(fields {', '.join(f'{key}.{d}' for d in diff)}); resume with the same config"
            )
    return state
