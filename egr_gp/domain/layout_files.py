"""Layouts read from YAML or JSON files (``FileLayoutConfig``), with errors that name the file
and the field.

The file holds ``pois``: a list of ``{x, y, value, radius, coupling}`` (value, radius and coupling
fall back to the config's defaults), and optionally ``rovers`` (one ``[x, y]`` start per rover)
and ``world: [width, height]``, which must agree with the environment's world. A relative path is
looked up in the working directory, then among the shipped layouts (``conf/layout_files``).
A file that gives a key twice in one mapping is refused (YAML's ``safe_load`` and ``json.loads``
would keep the last one silently), as are more than :data:`~egr_gp.domain.layouts.MAX_POIS`
POIs and numbers beyond the float32 range the environment computes in.

Shapes: B worlds (draws), N rovers, P POIs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import torch
import yaml

from egr_gp.domain.layouts import MAX_POIS, FileLayoutConfig, Layout, require

FLOAT32_MAX = float(torch.finfo(torch.float32).max)


class _DuplicateKey(ValueError):
    """A mapping of a layout file that gives ``key`` twice (``line``: 1-based, None for JSON)."""

    def __init__(self, key: Any, line: int | None = None) -> None:
        super().__init__(key, line)
        self.key, self.line = key, line


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.safe_load``'s loader, refusing a key given twice in one mapping."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *anchor`, resolved by SafeLoader
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            duplicate = key in seen
        except TypeError:  # an unhashable key: SafeLoader's own error says so
            break
        if duplicate:
            raise _DuplicateKey(key, key_node.start_mark.line + 1)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads``'s ``object_pairs_hook``, refusing a key given twice in one object."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def load_layout_file(path: str | Path) -> dict[str, Any]:
    """Read a layout file (``.yaml``/``.yml`` or ``.json``) into a dict, with clear errors."""
    path = Path(path)
    if not path.is_file() and not path.is_absolute():
        # the shipped layouts (conf/layout_files, packaged as egr_gp.conf) work from any directory
        import importlib.resources

        shipped = Path(str(importlib.resources.files("egr_gp.conf").joinpath(str(path))))
        path = shipped if shipped.is_file() else path
    if not path.is_file():
        raise ValueError(f"layout.path: no such file: {path}")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            data = json.loads(text, object_pairs_hook=_unique_pairs)
        else:
            data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader
    except _DuplicateKey as e:
        where = f" (line {e.line})" if e.line is not None else ""
        raise ValueError(
            f"layout.path: {path} gives the key {e.key!r} twice in one mapping{where}; "
            "each key must appear once (which one would count is ambiguous)"
        ) from None
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        raise ValueError(
            f"layout.path: {path} is not valid {path.suffix[1:].upper()}: {e}"
        ) from None
    if not isinstance(data, dict) or "pois" not in data:
        raise ValueError(f"layout.path: {path} must be a mapping with a 'pois' list")
    return data


def layout_from_file(cfg: FileLayoutConfig, draws: int, n_rovers: int, world, gen) -> Layout:
    data = load_layout_file(cfg.path)
    width, height = world
    if "world" in data:
        w = data["world"]
        ok = isinstance(w, (list, tuple)) and len(w) == 2
        if ok:
            ok = [_number(v, f"layout file {cfg.path}: world") for v in w] == [width, height]
        if not ok:
            raise ValueError(
                f"layout file {cfg.path}: world {w} does not match the environment's world "
                f"[{width:g}, {height:g}]"
            )
    rows = data["pois"]
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"layout file {cfg.path}: 'pois' must be a non-empty list")
    if len(rows) > MAX_POIS:
        raise ValueError(
            f"layout file {cfg.path}: 'pois' must list at most {MAX_POIS} POIs (MAX_POIS), "
            f"got {len(rows)}"
        )
    pois, values, radius, coupling = [], [], [], []
    for i, row in enumerate(rows):
        where = f"layout file {cfg.path}: pois[{i}]"
        if not isinstance(row, dict) or "x" not in row or "y" not in row:
            raise ValueError(f"{where} must be a mapping with at least x and y")
        x, y = _number(row["x"], f"{where}.x"), _number(row["y"], f"{where}.y")
        require(
            0 <= x <= width and 0 <= y <= height,
            f"{where}.x/y",
            f"inside the world [0, {width:g}] x [0, {height:g}]",
            (x, y),
        )
        v = _number(row.get("value", cfg.default_value), f"{where}.value")
        r = _number(row.get("radius", cfg.default_radius), f"{where}.radius")
        c = row.get("coupling", cfg.default_coupling)
        require(v >= 0, f"{where}.value", ">= 0", v)
        require(r > 0, f"{where}.radius", "> 0", r)
        require(
            isinstance(c, int) and not isinstance(c, bool) and c >= 1,
            f"{where}.coupling",
            "an integer >= 1",
            c,
        )
        pois.append((x, y))
        values.append(v)
        radius.append(r)
        coupling.append(c)
    pois_t = torch.tensor(pois, dtype=torch.float64, device="cpu").expand(draws, -1, -1)
    per = [
        torch.tensor(a, dtype=torch.float64, device="cpu").expand(draws, -1)
        for a in (values, radius)
    ]
    coupling_t = torch.tensor(coupling, dtype=torch.long, device="cpu").expand(draws, -1)
    if data.get("rovers") is not None:
        rovers = data["rovers"]
        if not isinstance(rovers, list) or len(rovers) != n_rovers:
            raise ValueError(
                f"layout file {cfg.path}: 'rovers' must list one start position per rover "
                f"(n_rovers={n_rovers}), got "
                f"{len(rovers) if isinstance(rovers, list) else repr(rovers)}"
            )
        starts = []
        for j, p in enumerate(rovers):
            where = f"layout file {cfg.path}: rovers[{j}]"
            require(isinstance(p, (list, tuple)) and len(p) == 2, where, "an [x, y] pair", p)
            starts.append([_number(p[0], f"{where}.x"), _number(p[1], f"{where}.y")])
        start = torch.tensor(starts, dtype=torch.float64, device="cpu")
        if bool(
            (
                (start < 0)
                | (start > torch.tensor([width, height], dtype=torch.float64, device="cpu"))
            ).any()
        ):
            raise ValueError(f"layout file {cfg.path}: every rover start must lie inside the world")
        start = start.expand(draws, -1, -1)
    else:
        wh = torch.tensor([width, height], dtype=torch.float64, device="cpu")
        start = wh * torch.rand(
            draws, n_rovers, 2, generator=gen, dtype=torch.float64, device="cpu"
        )
    return Layout(pois_t, per[0], per[1], coupling_t, start)


def _number(x: Any, name: str) -> float:
    """A finite number within the float32 range from a layout file, or a ValueError naming the
    file and field."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {x!r}")
    if abs(x) > FLOAT32_MAX:
        raise ValueError(
            f"{name} must be within the float32 range (|x| <= {FLOAT32_MAX:.4g}) the environment "
            f"computes in, got {x!r}"
        )
    return float(x)
