"""Runs on disk: finding them, reading their metrics, and grouping them for comparison.

A run is a directory with ``metrics.csv`` (and, from Hydra, ``.hydra/overrides.yaml`` and the
trainer's ``config.yaml``). Its sweep is the first directory below the root (or the root itself).
Within a sweep, runs are grouped by the overrides that vary across it, ignoring the seed; when
``method`` varies, the other varying overrides (e.g. ``env.layout.coupling``) form facets and
methods are compared within each facet.
"""

from __future__ import annotations

import csv
import math
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from egr_gp.shaping import REWARD_RULES
from egr_gp.training import metrics as M
from egr_gp.training.rundir import read_finished

# overrides that never split runs into facets or groups: bookkeeping and outputs (a profile
# that adds trainer.figures=false keeps the runs it finished before); reward.plus_queries,
# which changes which z_{+n} a model is asked for, not the rewards; and the diagnostics'
# settings, which add columns, not a different training (a checkpoint resumes under other
# values). The paper profile sets these on the learned part of a sweep only and compares it
# with the reference rows (D++, D, G) facet by facet.
IGNORED = {
    "trainer.seed",
    "resume",
    "trainer.threads",
    "trainer.keep_heap",
    "model.fit_threads",
    "trainer.progress",
    "trainer.figures",
    "reward.plus_queries",
    "trainer.diagnostics",
    "trainer.diagnostics_every",
    "trainer.diagnostics_plus",
}
METHOD_LABELS = {
    "egr_exact": "EGR (exact GP)",
    "egr_sparse": "EGR (sparse GP)",
    "egr_local": "EGR (sparse GP, poi_relative features)",
    "egr_local_eq4": "EGR (sparse GP, poi_relative features, eq. 4)",
    "egr_team": "EGR (team GP, fitted centrally)",
    "egr_team_gamma": "EGR (team GP, Gamma priors, fitted centrally)",
    "egr_team_botorch": "EGR (team GP, BoTorch's priors, fitted centrally)",
    "egr_local_eq4_near": "EGR (sparse GP, poi_relative, eq. 4, stones near POIs)",
    "egr_team_near": "EGR (team GP, BoTorch's priors, stones near POIs)",
    "d_team": "D (team GP's G_hat(z_-i))",
    "nn": "NN baseline",
    "dpp": "D++ (functional form)",
    "d": "D",
    "g": "G",
}
METHOD_ORDER = list(METHOD_LABELS)
# the final score: the mean over the last 10 % of iterations
FINAL_FRACTION = 0.1
# columns every metrics.csv must have (egr_gp.training.metrics)
REQUIRED_COLUMNS = (M.ITERATION, M.OBJECTIVE)


def final_rows(n: int) -> int:
    """How many of ``n`` rows form the final window: the last 10 % (at least one)."""
    return max(1, math.ceil(FINAL_FRACTION * n))


def method_of(config: dict[str, Any]) -> str:
    """A run's method from its config: the reward kind, followed by the GP's kind for rewards
    whose rule uses the ``model`` group (``egr_sparse``)."""
    reward = config.get("reward", {}).get("kind", "?")
    rule = REWARD_RULES.get(reward)
    if rule is not None and rule.uses_gp:
        return f"{reward}_{(config.get('model') or {}).get('kind', '?')}"
    return reward


@dataclass
class Run:
    """One training run: where it is, its overrides and its metrics (column -> ``[iterations]``)."""

    path: Path
    sweep: str
    overrides: dict[str, str]
    metrics: dict[str, np.ndarray]
    config: dict[str, Any] = field(default_factory=dict)
    partial: str = ""  # why the run is unfinished, when kept with allow_partial

    @property
    def method(self) -> str:
        """The ``method`` override, else the reward kind (with the GP kind for GP rewards)."""
        if "method" in self.overrides:
            return self.overrides["method"]
        return method_of(self.config)

    @property
    def seed(self) -> int:
        return int(
            self.overrides.get("trainer.seed", self.config.get("trainer", {}).get("seed", 0))
        )

    def final(self, column: str = M.OBJECTIVE) -> float:
        """Mean of ``column`` over the last 10 % of iterations (at least one), blanks left out
        (nan if all are blank or the run lacks the column)."""
        if column not in self.metrics:
            return math.nan
        values = self.metrics[column]
        return _nan_mean(values[-final_rows(len(values)) :])

    def overall(self, column: str) -> float:
        """Mean of ``column`` over every iteration, blanks left out (nan if none): how a
        diagnostic behaved over the whole of training, exploration included."""
        return _nan_mean(self.metrics[column]) if column in self.metrics else math.nan


def _nan_mean(values: np.ndarray) -> float:
    """Mean of the non-blank values (nan if there are none)."""
    kept = values[~np.isnan(values)]
    return float(kept.mean()) if kept.size else math.nan


def per_seed(runs: list[Run], column: str = M.OBJECTIVE, overall: bool = False) -> np.ndarray:
    """One number per run: ``column``'s final value (:meth:`Run.final`), or with ``overall`` its
    mean over training (:meth:`Run.overall`); nan where the run has none."""
    return np.array([r.overall(column) if overall else r.final(column) for r in runs])


@dataclass
class Skipped:
    """A run directory left out of the statistics, and why."""

    path: Path
    reason: str


def find_runs(root: str | Path, allow_partial: bool = False) -> list[Run]:
    """The usable runs under ``root`` (see :func:`scan_runs`, which also says what it skipped)."""
    return scan_runs(root, allow_partial)[0]


def scan_runs(root: str | Path, allow_partial: bool = False) -> tuple[list[Run], list[Skipped]]:
    """Every run directory under ``root`` (those holding ``metrics.csv``), and those left out.

    Left out, each with its reason: a bad ``metrics.csv`` (:func:`read_metrics`: empty, rows
    not of the header's length, a required column missing, iterations not ``0 .. n-1`` once
    each in order, a non-finite objective in the final window); a ``config.yaml`` or
    ``overrides.yaml`` that is unreadable or of the wrong shape; more rows than the config's
    ``trainer.iterations``; an unfinished run (fewer rows, or no ``eval_trajectory.pt``, which
    a run writes last) unless ``allow_partial``, which keeps it with ``Run.partial`` saying what
    it has.
    """
    root = Path(root)
    runs, skipped = [], []
    for metrics_path in sorted(root.rglob("metrics.csv")):
        run_dir = metrics_path.parent
        try:
            metrics = read_metrics(metrics_path)
            config = _check_config(_read_yaml(run_dir / "config.yaml", {}))
            overrides = _overrides(run_dir)
            partial = _unfinished(run_dir, metrics, config)
        except ValueError as e:
            skipped.append(Skipped(run_dir, str(e)))
            continue
        if partial and not allow_partial:
            skipped.append(Skipped(run_dir, f"unfinished: {partial}"))
            continue
        rel = run_dir.relative_to(root).parts
        if _seed_axis_child(run_dir, config):  # <job>/seed<k>: filed where its job is
            rel = rel[:-1]
        sweep = rel[0] if len(rel) > 1 else root.name
        runs.append(Run(run_dir, sweep, overrides, metrics, config, partial))
    return runs, skipped


def scan_roots(
    roots: list[str | Path], allow_partial: bool = False
) -> tuple[list[Run], list[Skipped]]:
    """:func:`scan_runs` of every root, each run directory once: a directory reached again
    (the same root twice, a root inside another, a link to a run) is not counted again; every
    repeat is named in the skipped list."""
    runs, skipped, seen = [], [], {}
    for root in roots:
        found, left_out = scan_runs(root, allow_partial)
        skipped += left_out
        for r in found:
            key = r.path.resolve()
            if key in seen:
                skipped.append(Skipped(r.path, f"already counted (reached as {seen[key]})"))
                continue
            seen[key] = r.path
            runs.append(r)
    return runs, skipped


def check_one_run_per_seed(grouped: dict[tuple, dict[tuple, list[Run]]], sweep: str) -> None:
    """A ValueError naming both directories when a group of ``sweep`` holds two runs of one seed
    (a copied run directory, a seed batch inside a run's directory): pooled, they would count
    one seed twice and shrink the interval."""
    for facet, groups in grouped.items():
        for group, runs in groups.items():
            by_seed: dict[int, Run] = {}
            for r in runs:
                if r.seed in by_seed:
                    where = f"{sweep} {facet_label(facet)} {label(group)}".replace("  ", " ")
                    raise ValueError(
                        f"{by_seed[r.seed].path} and {r.path} are both seed {r.seed} of "
                        f"{where.strip()}: one seed is one run (remove the copy, or report the "
                        "directories apart)"
                    )
                by_seed[r.seed] = r


SEED_DIR = re.compile(r"seed(\d+)")


def _seed_axis_child(run_dir: Path, config: dict[str, Any]) -> bool:
    """Whether ``run_dir`` is one seed of a seed batch (``<job>/seed<k>``, k its own seed, its
    job directory no run itself)."""
    m = SEED_DIR.fullmatch(run_dir.name)
    if m is None or (run_dir.parent / "metrics.csv").exists():
        return False
    seed = (config.get("trainer") or {}).get("seed") if config else None
    return seed is None or int(m.group(1)) == seed


def _unfinished(run_dir: Path, metrics: dict[str, np.ndarray], config: dict[str, Any]) -> str:
    """Why a run is unfinished ("" if it is not, or if it has no config to tell); a ValueError
    when it has more rows than its config's iterations (rows of another run)."""
    expected = config.get("trainer", {}).get("iterations") if config else None
    rows = len(metrics[M.ITERATION])
    finished = read_finished(run_dir)  # a ValueError naming a record that is none
    if finished is not None and finished["iterations"] != rows:
        raise ValueError(
            f"finished.json says {finished['iterations']} iterations but metrics.csv holds "
            f"{rows} rows: not of one run"
        )
    if expected is not None and rows > expected:
        raise ValueError(
            f"metrics.csv has {rows} rows but config.yaml says trainer.iterations={expected}"
        )
    if expected is not None and rows < expected:
        return f"{rows} of {expected} iterations"
    if config and not (run_dir / "eval_trajectory.pt").exists():
        return f"{rows} iterations but no eval_trajectory.pt (stopped before its evaluation)"
    return ""


def _check_config(config: Any) -> dict[str, Any]:
    """``config`` if it has the shape the report reads (a mapping; ``trainer``, ``env``,
    ``reward`` and ``model`` mappings; integer ``trainer.iterations`` >= 1 and ``trainer.seed``;
    string ``kind`` values), else a ValueError naming the field."""
    if not isinstance(config, dict):
        raise ValueError(f"config.yaml must be a mapping, got a {type(config).__name__}")
    for section in ("trainer", "env", "reward", "model"):
        value = config.get(section) or {}  # model: null for the methods without one
        if not isinstance(value, dict):
            raise ValueError(f"config.yaml: {section} must be a mapping, got {value!r:.60}")
    trainer = config.get("trainer", {})
    for key, v in (("iterations", trainer.get("iterations", 1)), ("seed", trainer.get("seed", 0))):
        if isinstance(v, bool) or not isinstance(v, int) or (key == "iterations" and v < 1):
            need = "an integer >= 1" if key == "iterations" else "an integer"
            raise ValueError(f"config.yaml: trainer.{key} must be {need}, got {v!r:.60}")
    for section in ("reward", "model"):
        kind = (config.get(section) or {}).get("kind", "")
        if not isinstance(kind, str):
            raise ValueError(f"config.yaml: {section}.kind must be a string, got {kind!r:.60}")
    return config


def _overrides(run_dir: Path) -> dict[str, str]:
    """The run's command-line overrides: its own ``overrides.yaml`` (written by egr-train once
    the run is accepted), else Hydra's ``.hydra/overrides.yaml``; a ValueError when that is not
    a list of ``key=value`` strings (or ``~key`` deletions) or its ``trainer.seed`` is not an
    integer."""
    items: Any = []
    for path in (run_dir / "overrides.yaml", run_dir / ".hydra" / "overrides.yaml"):
        if path.exists():
            items = _read_yaml(path, [])
            break
    name = path.relative_to(run_dir)
    if not isinstance(items, list):
        raise ValueError(
            f"{name} must be a list of 'key=value' strings, got a {type(items).__name__}"
        )
    out = {}
    for item in items:
        if not isinstance(item, str) or not ("=" in item or item.startswith("~")):
            raise ValueError(f"{name} must be a list of 'key=value' strings, got {item!r:.60}")
        key, _, value = item.partition("=")
        out[key.lstrip("+~")] = value
    seed = out.get("trainer.seed", "0")
    if not re.fullmatch(r"\s*[+-]?\d+\s*", seed):
        raise ValueError(f"{name}: trainer.seed must be an integer, got {seed!r}")
    return out


def _read_yaml(path: Path, default: Any) -> Any:
    if not path.exists():
        return default
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ValueError(f"unreadable {path.name} ({type(e).__name__})") from None
    return default if data is None else data


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    """``metrics.csv`` as ``{column: [n]}`` (floats, blanks nan, ``n`` rows; blank lines left
    out); a ValueError naming the file and the row, line or column when the file is empty, a
    header column repeats, a :data:`REQUIRED_COLUMNS` column is missing, a row has more or fewer
    fields than the header, a cell is not a number, the iterations are not ``0 .. n-1`` once
    each in order (:func:`_check_iterations`), or the objective is inf anywhere or blank or
    inf in the final window (the last 10 % of rows, :func:`final_rows`)."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            table = [(reader.line_num, row) for row in reader if row]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"unreadable {path} ({type(e).__name__})") from None
    if len(table) < 2:
        raise ValueError(f"empty {path} (no rows)")
    header = table[0][1]
    repeated = sorted({k for k in header if header.count(k) > 1})
    missing = [k for k in REQUIRED_COLUMNS if k not in header]
    if repeated or missing:
        what = f"column {repeated[0]!r} repeats" if repeated else f"no {missing[0]!r} column"
        raise ValueError(f"corrupt {path}: {what} in its header (line 1)")
    values = np.empty((len(table) - 1, len(header)))
    for i, (line, row) in enumerate(table[1:]):
        if len(row) != len(header):
            how = "truncated" if len(row) < len(header) else "extra fields"
            raise ValueError(
                f"corrupt {path}: row {i + 1} (line {line}) has {len(row)} fields, "
                f"its header {len(header)} ({how})"
            )
        for j, v in enumerate(row):
            try:
                values[i, j] = float(v) if v.strip() else np.nan
            except ValueError:
                raise ValueError(
                    f"corrupt {path}: row {i + 1}, column {header[j]!r} holds {v!r:.40}"
                ) from None
    out = dict(zip(header, values.T.copy(), strict=True))
    _check_iterations(out[M.ITERATION], path)
    objective = out[M.OBJECTIVE]
    start = len(objective) - final_rows(len(objective))
    for i, v in enumerate(objective):
        if np.isinf(v) or (i >= start and np.isnan(v)):
            where = "in the final window" if i >= start else "before the final window"
            raise ValueError(
                f"non-finite objective {where}: {path} row {i + 1} has {M.OBJECTIVE} "
                f"{'blank' if np.isnan(v) else v} (the final window is rows {start + 1}-"
                f"{len(objective)})"
            )
    return out


def _check_iterations(it: np.ndarray, path: Path) -> None:
    """A ValueError naming the first row of ``it`` (``[n]``) that breaks ``0 .. n-1``, each
    exactly once, in order (a blank, a repeat, rows out of order, a missing iteration)."""
    wrong = np.flatnonzero(it != np.arange(len(it)))
    if not wrong.size:
        return
    i = int(wrong[0])
    v = it[i]
    if not float(v).is_integer():  # blank, inf or a fraction
        problem = f"row {i + 1} holds {'a blank' if np.isnan(v) else v}"
    elif v in it[:i]:
        problem = f"row {i + 1} repeats iteration {int(v)}"
    elif i in it:
        problem = f"rows out of order: row {i + 1} holds iteration {int(v)}, where {i} belongs"
    else:
        problem = f"iteration {i} is missing (row {i + 1} holds {int(v)})"
    raise ValueError(
        f"corrupt {path}: iterations must be 0 .. {len(it) - 1}, each once, in order; {problem}"
    )


# -- grouping ---------------------------------------------------------------------------------


def varying_keys(runs: list[Run]) -> list[str]:
    """Override keys whose value differs across ``runs`` (seed and bookkeeping excluded)."""
    keys = sorted({k for r in runs for k in r.overrides} - IGNORED)
    return [k for k in keys if len({r.overrides.get(k) for r in runs}) > 1]


def group_runs(runs: list[Run]) -> dict[tuple, dict[tuple, list[Run]]]:
    """``{facet: {group: [runs]}}``; facet and group are tuples of ``(key, value)``."""
    keys = varying_keys(runs)
    facet_keys = [k for k in keys if k != "method"] if "method" in keys else []
    group_keys = ["method"] if "method" in keys else keys
    out: dict[tuple, dict[tuple, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for r in runs:
        facet = tuple((k, r.overrides.get(k)) for k in facet_keys)
        group = tuple((k, r.overrides.get(k)) for k in group_keys)
        out[facet][group].append(r)
    return {
        f: dict(sorted(g.items(), key=lambda kv: _group_order(kv[0])))
        for f, g in sorted(out.items(), key=lambda kv: [_num(v) for _, v in kv[0]])
    }


def _num(v: str | None) -> Any:
    try:
        return (0, float(v))
    except (TypeError, ValueError):
        return (1, str(v))


def _group_order(group: tuple) -> list:
    d = dict(group)
    if "method" in d:
        m = d["method"]
        return [METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m]
    return [_num(v) for _, v in group]


def label(group: tuple) -> str:
    d = dict(group)
    if list(d) == ["method"]:
        return METHOD_LABELS.get(d["method"], d["method"])
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in group) or "all runs"


def facet_label(facet: tuple) -> str:
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in facet)


def reference_group(
    groups: dict[tuple, list[Run]], defaults: dict[str, Any] | None = None
) -> tuple | None:
    """The group the others are tested against: EGR with the exact GP (else the sparse GP) among
    methods; in an ablation, the group whose values are the sweep's ``defaults`` (what the sweep
    composes to without the ablated overrides, :func:`sweep_defaults`)."""
    for m in REFERENCE_METHODS:
        for g in groups:
            if dict(g).get("method") == m:
                return g
    for g in groups:
        d = dict(g)
        if d and defaults and all(k in defaults and _same(v, defaults[k]) for k, v in d.items()):
            return g
    return None


REFERENCE_METHODS = ("egr_exact", "egr_sparse")


def sweep_defaults(runs: list[Run]) -> dict[str, Any]:
    """The value each varying override would have without it: the sweep's other overrides
    composed with the shipped configuration and the config directories the run had on Hydra's
    search path (``.hydra/hydra.yaml``: a paper world, say) — the ablation's reference setting."""
    keys = [k for k in varying_keys(runs) if k != "method"]
    if not keys or not runs:
        return {}
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    import egr_gp.training.config  # noqa: F401 - registers the schemas

    base = [f"{k}={v}" for k, v in runs[0].overrides.items() if k not in keys and k not in IGNORED]
    searchpath = _searchpath(runs[0].path)
    if searchpath:
        base.append(f"hydra.searchpath=[{','.join(searchpath)}]")
    try:
        with initialize_config_module("egr_gp.conf", version_base="1.3"):
            cfg = compose("config", overrides=base, return_hydra_config=True)
    except Exception:  # noqa: BLE001 - runs from another version of the configs: no reference
        return {}
    choices = OmegaConf.select(cfg, "hydra.runtime.choices", default={}) or {}
    out = {}
    for k in keys:
        value = OmegaConf.select(cfg, k, default=None)
        if value is None:  # a config group (variant=...): its default option
            value = choices.get(k)
        if value is not None:
            out[k] = value
    return out


def _searchpath(run_dir: Path) -> list[str]:
    """The extra config directories of a run (``hydra.searchpath`` in its ``.hydra/hydra.yaml``;
    none when the file is missing or unreadable)."""
    try:
        hydra_cfg = yaml.safe_load((Path(run_dir) / ".hydra" / "hydra.yaml").read_text())
        paths = hydra_cfg["hydra"]["searchpath"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return []
    return [str(p) for p in paths] if isinstance(paths, list) else []


def _same(a: str | None, b: Any) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)
