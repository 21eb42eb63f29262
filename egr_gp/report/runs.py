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
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from egr_gp.shaping import REWARD_RULES
from egr_gp.training import metrics as M

# overrides that never distinguish groups
IGNORED = {"trainer.seed", "resume", "trainer.threads", "trainer.progress"}
METHOD_LABELS = {
    "egr_exact": "EGR (exact GP)",
    "egr_sparse": "EGR (sparse GP)",
    "nn": "NN baseline",
    "dpp": "D++ (functional form)",
    "d": "D",
    "g": "G",
}
METHOD_ORDER = list(METHOD_LABELS)
# the final score: the mean over the last 10 % of iterations
FINAL_FRACTION = 0.1


def method_of(config: dict[str, Any]) -> str:
    """A run's method from its config: the reward kind, followed by the GP's kind for rewards
    whose rule uses the ``model`` group (``egr_sparse``)."""
    reward = config.get("reward", {}).get("kind", "?")
    rule = REWARD_RULES.get(reward)
    if rule is not None and rule.uses_gp:
        return f"{reward}_{config.get('model', {}).get('kind', '?')}"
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
        return _nan_mean(values[-max(1, math.ceil(FINAL_FRACTION * len(values))) :])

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

    Left out: an empty or unreadable ``metrics.csv`` or ``config.yaml``; an unfinished run (fewer
    rows than its config's ``trainer.iterations``, or no ``eval_trajectory.pt``, which a run
    writes last) unless ``allow_partial``, which keeps it with ``Run.partial`` saying what it has.
    """
    root = Path(root)
    runs, skipped = [], []
    for metrics_path in sorted(root.rglob("metrics.csv")):
        run_dir = metrics_path.parent
        try:
            metrics = read_metrics(metrics_path)
            config = _read_yaml(run_dir / "config.yaml", {})
            overrides = _overrides(run_dir)
        except ValueError as e:
            skipped.append(Skipped(run_dir, str(e)))
            continue
        partial = _unfinished(run_dir, metrics, config)
        if partial and not allow_partial:
            skipped.append(Skipped(run_dir, f"unfinished: {partial}"))
            continue
        rel = run_dir.relative_to(root).parts
        sweep = rel[0] if len(rel) > 1 else root.name
        runs.append(Run(run_dir, sweep, overrides, metrics, config, partial))
    return runs, skipped


def _unfinished(run_dir: Path, metrics: dict[str, np.ndarray], config: dict[str, Any]) -> str:
    """Why a run is unfinished ("" if it is not, or if it has no config to tell)."""
    expected = config.get("trainer", {}).get("iterations") if config else None
    rows = len(next(iter(metrics.values())))
    if expected is not None and rows < int(expected):
        return f"{rows} of {expected} iterations"
    if config and not (run_dir / "eval_trajectory.pt").exists():
        return f"{rows} iterations but no eval_trajectory.pt (stopped before its evaluation)"
    return ""


def _overrides(run_dir: Path) -> dict[str, str]:
    """The run's command-line overrides: its own ``overrides.yaml`` (written by egr-train once
    the run is accepted), else Hydra's ``.hydra/overrides.yaml``."""
    items: list = []
    for path in (run_dir / "overrides.yaml", run_dir / ".hydra" / "overrides.yaml"):
        if path.exists():
            items = _read_yaml(path, [])
            break
    out = {}
    for item in items:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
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
    """``metrics.csv`` as ``{column: [iterations]}``; a ValueError naming the file, row and
    column when it is empty or holds something that is not a number."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"unreadable {path} ({type(e).__name__})") from None
    if not rows:
        raise ValueError(f"empty {path} (no rows)")
    out = {}
    for k in rows[0]:
        values = []
        for i, r in enumerate(rows):
            v = r.get(k)
            try:
                values.append(float(v) if v not in ("", None) else np.nan)
            except ValueError:
                raise ValueError(f"corrupt {path}: row {i + 1}, column {k!r} holds {v!r}") from None
        out[k] = np.array(values)
    return out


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
    composed with the shipped configuration (the ablation's reference setting)."""
    keys = [k for k in varying_keys(runs) if k != "method"]
    if not keys or not runs:
        return {}
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    import egr_gp.training.config  # noqa: F401 - registers the schemas

    base = [f"{k}={v}" for k, v in runs[0].overrides.items() if k not in keys and k not in IGNORED]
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


def _same(a: str | None, b: Any) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)
