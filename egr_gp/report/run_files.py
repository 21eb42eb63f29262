"""A run's figure inputs, read and checked before anything is drawn from them.

``eval_trajectory.pt`` (the evaluation episode: ``trajectory [T+1, N, 2]``, the world's
``pois [P, 2]``, ``values``, ``radius``, ``coupling`` ``[P]`` and the episode's ``objective``) and
``posterior_maps.pt`` (``xs [R]``, ``ys [R]``, ``pois [P, 2]`` and ``snapshots``, each with an
``iteration`` and ``std`` ``[A, n + 1, R, R]``). A file that does not load, lacks a key, has a
shape that disagrees with the others or holds a non-finite number is a :class:`RunFileError`
naming the file and the field: the report names it and draws nothing from it. Both load with
``weights_only=True`` (plain tensors and containers, no code).
"""

from __future__ import annotations

import math
import pickle
import sys
from pathlib import Path
from typing import Any

import torch

EVALUATION = "eval_trajectory.pt"
POSTERIOR_MAPS = "posterior_maps.pt"
# nothing this project writes is near this size; a larger file is not read
MAX_BYTES = 512 * 2**20


class RunFileError(ValueError):
    """A run's file that cannot be drawn from; the message names the file and the field."""


def read_evaluation(run_dir: str | Path) -> dict[str, Any] | None:
    """The checked evaluation episode of ``run_dir`` (None when the run has none)."""
    path = Path(run_dir) / EVALUATION
    if not path.exists():
        return None
    ev = _load(path)
    traj = _tensor(ev, "trajectory", path, dims=3)
    if traj.shape[-1] != 2 or traj.shape[0] < 1:
        _bad(path, "trajectory", f"must be [T+1, N, 2], got {list(traj.shape)}")
    pois = _tensor(ev, "pois", path, dims=2)
    if pois.shape[-1] != 2:
        _bad(path, "pois", f"must be [P, 2], got {list(pois.shape)}")
    for key in ("values", "radius", "coupling"):
        t = _tensor(ev, key, path, dims=None)
        if t.dim() > 1 or (t.dim() == 1 and t.shape[0] != pois.shape[0]):
            _bad(path, key, f"must be [P] with P = {pois.shape[0]} POIs, got {list(t.shape)}")
    _number(ev, "objective", path)
    return ev


def evaluation_objective(run_dir: str | Path) -> float | None:
    """The evaluation episode's objective (None without an evaluation); a RunFileError for a bad
    file."""
    ev = read_evaluation(run_dir)
    return None if ev is None else float(ev["objective"])


def read_posterior_maps(run_dir: str | Path) -> dict[str, Any] | None:
    """The checked posterior maps of ``run_dir`` (None when the run has none)."""
    path = Path(run_dir) / POSTERIOR_MAPS
    if not path.exists():
        return None
    maps = _load(path)
    xs, ys = _tensor(maps, "xs", path, dims=1), _tensor(maps, "ys", path, dims=1)
    pois = _tensor(maps, "pois", path, dims=2)
    if pois.shape[-1] != 2:
        _bad(path, "pois", f"must be [P, 2], got {list(pois.shape)}")
    snaps = maps.get("snapshots")
    if not isinstance(snaps, list):
        _bad(path, "snapshots", f"must be a list, got {type(snaps).__name__}")
    grid = [len(xs), len(ys)]
    for i, snap in enumerate(snaps):
        where = f"snapshots[{i}]"
        if not isinstance(snap, dict):
            _bad(path, where, f"must be a mapping, got {type(snap).__name__}")
        _number(snap, "iteration", path, prefix=where)
        std = _tensor(snap, "std", path, dims=4, prefix=where)
        if list(std.shape[-2:]) != grid or std.shape[1] < 1:
            _bad(
                path,
                f"{where}.std",
                f"must be [A, n + 1, {grid[0]}, {grid[1]}] (the grid of xs and ys), "
                f"got {list(std.shape)}",
            )
    return maps


def skip(error: RunFileError) -> None:
    """Name a file the report leaves out (on stderr)."""
    print(f"egr-report: skipped {error}", file=sys.stderr)


def _load(path: Path) -> dict[str, Any]:
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise RunFileError(f"{path}: {size} bytes, more than the {MAX_BYTES} this report reads")
    try:
        obj = torch.load(path, weights_only=True, map_location="cpu")
    except (EOFError, pickle.UnpicklingError, RuntimeError, OSError, ValueError, TypeError) as e:
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:120]
        raise RunFileError(f"{path} does not load ({type(e).__name__}: {first})") from None
    if not isinstance(obj, dict):
        raise RunFileError(f"{path} must hold a mapping, got {type(obj).__name__}")
    return obj


def _bad(path: Path, field: str, why: str):
    raise RunFileError(f"{path}: {field} {why}")


def _tensor(d: dict, key: str, path: Path, dims: int | None, prefix: str = "") -> torch.Tensor:
    name = f"{prefix}.{key}" if prefix else key
    if key not in d:
        _bad(path, name, "is missing")
    t = d[key]
    if not isinstance(t, torch.Tensor):
        _bad(path, name, f"must be a tensor, got {type(t).__name__}")
    if dims is not None and t.dim() != dims:
        _bad(path, name, f"must have {dims} dimensions, got {list(t.shape)}")
    if t.is_floating_point() and not bool(torch.isfinite(t).all()):
        _bad(path, name, "holds a non-finite number")
    return t


def _number(d: dict, key: str, path: Path, prefix: str = "") -> float:
    name = f"{prefix}.{key}" if prefix else key
    v = d.get(key)
    if isinstance(v, torch.Tensor) and v.numel() == 1:
        v = v.item()
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        _bad(path, name, f"must be a finite number, got {v!r:.40}")
    return float(v)
