"""Layouts read from YAML or JSON files (``FileLayoutConfig``), with errors that name the file
and the field.

The file holds ``pois``: a list of ``{x, y, value, radius, coupling}`` (value, radius and coupling
fall back to the config's defaults), and optionally ``rovers`` (one ``[x, y]`` start per rover)
and ``world: [width, height]``, which must agree with the environment's world. A relative path is
looked up in the working directory, then in the directories of :func:`layout_dirs` (plain paths;
the training layer adds the configuration folder it ships, so that ``layout_files/*.yaml`` are
found from any directory; :func:`add_layout_dir` adds one of the user's own).
A file that gives a key twice in one mapping is refused (YAML's ``safe_load`` and ``json.loads``
would keep the last one silently), as are keys other than those above (a typo such as
``radus`` would otherwise take the default), more than :data:`~egr_gp.domain.layouts.MAX_POIS`
POIs, files larger than :data:`MAX_LAYOUT_BYTES` (checked before parsing) and numbers beyond the
float32 range the environment computes in.

Shapes: B worlds (draws), N rovers, P POIs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

from egr_gp.domain.layout_registry import MAX_POIS, Layout, register_layout, require

FLOAT32_MAX = float(torch.finfo(torch.float32).max)
# the largest layout file read: 256 bytes per POI (a POI of five full-precision keys in JSON
# indented by 4 takes about 190) and 64 KiB for the rest; checked before parsing, since YAML
# parses about 200 KB/s and a 200,000-POI file took a minute to be refused by its count
MAX_LAYOUT_BYTES = 256 * MAX_POIS + 64 * 1024
# the keys a layout file may give, at its top level and in each POI
LAYOUT_KEYS = ("pois", "rovers", "world")
POI_KEYS = ("x", "y", "value", "radius", "coupling")
# where a relative layout path is looked up after the working directory (add_layout_dir)
_LAYOUT_DIRS: list[Path] = []


@dataclass
class FileLayoutConfig:
    """A layout read from a YAML or JSON file.

    The file holds ``pois``: a list of ``{x, y, value, radius, coupling}`` (value, radius and
    coupling fall back to the defaults below), and optionally ``rovers``: a list of ``[x, y]``
    start positions (one per rover; random starts when absent) and ``world: [width, height]``,
    which must then agree with the environment's world. At most :data:`MAX_POIS` POIs and
    :data:`MAX_LAYOUT_BYTES` bytes; no other key and no key twice in one mapping; numbers within
    the float32 range the environment computes in.
    """

    kind: str = "file"
    path: str = ""
    default_value: float = 1.0
    default_radius: float = 3.0
    default_coupling: int = 3


def add_layout_dir(directory: str | Path) -> None:
    """Look up relative layout paths in ``directory`` too (after the working directory and the
    directories added before it; adding one twice keeps its first place)."""
    directory = Path(directory)
    if directory not in _LAYOUT_DIRS:
        _LAYOUT_DIRS.append(directory)


def layout_dirs() -> tuple[Path, ...]:
    """The directories a relative layout path is looked up in, after the working directory."""
    return tuple(_LAYOUT_DIRS)


def find_layout_file(path: str | Path) -> Path:
    """``path`` itself if it is a file (or absolute), else the first of :func:`layout_dirs`
    holding it; a ValueError naming ``layout.path`` and the places searched otherwise."""
    path = Path(path)
    if path.is_file() or path.is_absolute():
        found = path
    else:
        found = next((d / path for d in _LAYOUT_DIRS if (d / path).is_file()), path)
    if not found.is_file():
        where = "".join(f", {d}" for d in _LAYOUT_DIRS)
        raise ValueError(
            f"layout.path: no such file: {path} (searched the working directory{where})"
        )
    return found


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
    path = find_layout_file(path)
    size = path.stat().st_size
    if size > MAX_LAYOUT_BYTES:
        raise ValueError(
            f"layout.path: {path} holds {size} bytes; a layout file must be at most "
            f"{MAX_LAYOUT_BYTES} bytes (MAX_LAYOUT_BYTES: 256 per POI for MAX_POIS={MAX_POIS}, "
            "and 64 KiB for the rest)"
        )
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
    _known_keys(data, LAYOUT_KEYS, f"layout file {path}")
    return data


def _known_keys(mapping: dict, allowed: tuple[str, ...], where: str) -> None:
    """A ValueError naming the first key of ``mapping`` not in ``allowed``, and ``allowed``."""
    unknown = [k for k in mapping if k not in allowed]
    if unknown:
        raise ValueError(
            f"{where}: unknown key {unknown[0]!r}; the allowed keys are {', '.join(allowed)}"
        )


def layout_from_file(cfg: FileLayoutConfig, draws: int, n_rovers: int, world, gen) -> Layout:
    """The file's layout for ``draws`` worlds (random rover starts from ``gen`` where the file
    gives none)."""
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
        _known_keys(row, POI_KEYS, where)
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


def _validate_file(cfg: FileLayoutConfig, *, n_rovers: int, world: tuple[float, float]) -> None:
    require(bool(cfg.path), "layout.path", "a path to a YAML or JSON layout file", cfg.path)
    require(cfg.default_value >= 0, "layout.default_value", ">= 0", cfg.default_value)
    require(cfg.default_radius > 0, "layout.default_radius", "> 0", cfg.default_radius)
    require(cfg.default_coupling >= 1, "layout.default_coupling", ">= 1", cfg.default_coupling)


# extent None: the file is read and checked, and its POIs and values counted
register_layout("file", config=FileLayoutConfig, draw=layout_from_file, validate=_validate_file)
