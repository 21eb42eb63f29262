"""``egr-report``: learning curves, final-score tables, trajectories and posterior-std maps.

    egr-report multirun/reproduce/paper --out results/paper
    egr-report multirun/2026-12-14/10-00-00 --out results/mine     # any egr-train -m sweep

Reads every run directory (one with ``metrics.csv``) under the given sweep roots. A run's sweep is
the first directory below the root (or the root itself). Within a sweep, runs are grouped by the
overrides that vary across the sweep, ignoring the seed; when ``method`` varies, the other varying
overrides (e.g. ``env.layout.coupling``) form facets and methods are compared within each facet.

Statistics (one number per seed, so seeds are the unit of replication):

* **final score**: the mean training-batch objective over the last 10 % of iterations;
* **95 % CI**: Student t interval of the mean over seeds;
* **tests**: Welch's t-test and the Mann-Whitney U test of each group against the reference
  (EGR with the exact GP when present, else the sparse GP; in ablations the paper's default
  values);
* **ratios** (claims): ratio of means with a percentile bootstrap CI over seeds (2000 resamples,
  fixed seed).

Writes, per sweep, ``<out>/<sweep>/``: ``final_scores.csv``, ``curves*.png`` (mean and 95 % band
per group), ``trajectories*.png`` (the seed-0 evaluation episode of each group),
``posterior_std*.png`` (agent 0's posterior std over the world with 0 .. c-1 imagined partners at
several points of training), and for the coupling sweep ``final_vs_coupling.png``; and at the top
``summary.md`` (all tables), ``claims.csv`` / ``claims.md`` (the paper's claims, their statistic
and verdict, for the sweeps named uniform, concentric, concentric_reversed and coupling_sweep).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402
from scipy import stats  # noqa: E402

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
COLORS = {
    "egr_exact": "tab:blue",
    "egr_sparse": "tab:cyan",
    "nn": "tab:red",
    "dpp": "tab:green",
    "d": "tab:purple",
    "g": "tab:gray",
}
# the paper's settings: the reference group of an ablation
ABLATION_DEFAULTS = {
    "reward.alpha": "1",
    "reward.std_transform": "clip",
    "reward.std_units": "reward_scale",
    "model.kernel": "rbf",
    "reward.features.kind": "position_count",
    "model.n_inducing": "64",
    "model.capacity": "200",
    "reward.threshold": "0",
}
FINAL_FRACTION = 0.1
# "explores the outer ring" needs the ring to bring at least this share of the objective at the
# peak (added after the first paper run: a significant but 2 % share is not what Fig. 6 shows)
EXPLORE_SHARE = 0.05
BOOTSTRAP = 2000


@dataclass
class Run:
    """One training run: where it is, its overrides and its metrics (column -> ``[iterations]``)."""

    path: Path
    sweep: str
    overrides: dict[str, str]
    metrics: dict[str, np.ndarray]
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def method(self) -> str:
        if "method" in self.overrides:
            return self.overrides["method"]
        reward = self.config.get("reward", {}).get("kind", "?")
        if reward == "egr":
            return f"egr_{self.config.get('model', {}).get('kind', 'sparse')}"
        return reward

    @property
    def seed(self) -> int:
        return int(
            self.overrides.get("trainer.seed", self.config.get("trainer", {}).get("seed", 0))
        )

    def final(self, column: str = "objective_mean") -> float:
        """Mean of ``column`` over the last 10 % of iterations (at least one)."""
        values = self.metrics[column]
        k = max(1, math.ceil(FINAL_FRACTION * len(values)))
        return float(values[-k:].mean())


def find_runs(root: str | Path) -> list[Run]:
    """Every run directory under ``root`` (those holding a non-empty ``metrics.csv``)."""
    root = Path(root)
    runs = []
    for metrics_path in sorted(root.rglob("metrics.csv")):
        run_dir = metrics_path.parent
        metrics = _read_metrics(metrics_path)
        if not metrics:
            continue
        rel = run_dir.relative_to(root).parts
        sweep = rel[0] if len(rel) > 1 else root.name
        overrides = {}
        over_path = run_dir / ".hydra" / "overrides.yaml"
        if over_path.exists():
            for item in yaml.safe_load(over_path.read_text()) or []:
                key, _, value = item.partition("=")
                overrides[key.lstrip("+~")] = value
        config = {}
        if (run_dir / "config.yaml").exists():
            config = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
        runs.append(Run(run_dir, sweep, overrides, metrics, config))
    return runs


def _read_metrics(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {
        k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows])
        for k in rows[0]
    }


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


def reference_group(groups: dict[tuple, list[Run]]) -> tuple | None:
    """EGR exact (else sparse) among methods; in ablations the group of the paper's defaults."""
    for m in ("egr_exact", "egr_sparse"):
        for g in groups:
            if dict(g).get("method") == m:
                return g
    for g in groups:
        d = dict(g)
        if d and all(
            k in ABLATION_DEFAULTS and _same(v, ABLATION_DEFAULTS[k]) for k, v in d.items()
        ):
            return g
    return None


def _same(a: str | None, b: str) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return a == b


# -- statistics -------------------------------------------------------------------------------


def mean_ci(values: np.ndarray | list[float]) -> tuple[float, float, float]:
    """Mean and the 95 % Student t interval ``(mean, lo, hi)``; the interval is nan for n < 2."""
    x = np.asarray(values, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def compare(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided p-values ``(Welch t-test, Mann-Whitney U)`` of samples a vs b (nan if n < 2)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 2 or b.size < 2:
        return math.nan, math.nan
    if np.ptp(np.concatenate([a, b])) == 0:
        return 1.0, 1.0
    welch = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    mwu = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    return welch, mwu


def ratio_ci(a: np.ndarray, b: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """``mean(a) / mean(b)`` and its 95 % percentile-bootstrap interval over seeds."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    r = float(a.mean() / b.mean()) if b.mean() != 0 else math.nan
    if a.size < 2 or b.size < 2:
        return r, math.nan, math.nan
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, a.size, (BOOTSTRAP, a.size))].mean(1)
    rb = b[rng.integers(0, b.size, (BOOTSTRAP, b.size))].mean(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = ra / rb
    boot = boot[np.isfinite(boot)]
    if boot.size == 0:
        return r, math.nan, math.nan
    return r, float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))


def curve_band(runs: list[Run], column: str = "objective_mean") -> tuple[np.ndarray, ...]:
    """Per-iteration mean and 95 % t band over seeds: ``(iterations, mean, lo, hi)``, truncated
    to the shortest run."""
    n = min(len(r.metrics[column]) for r in runs)
    y = np.stack([r.metrics[column][:n] for r in runs])
    mean = y.mean(0)
    if len(runs) < 2:
        return np.arange(n), mean, mean, mean
    half = stats.t.ppf(0.975, len(runs) - 1) * y.std(0, ddof=1) / math.sqrt(len(runs))
    return np.arange(n), mean, mean - half, mean + half


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first values average what exists)."""
    if window <= 1:
        return y
    c = np.cumsum(np.insert(np.asarray(y, dtype=float), 0, 0.0))
    end = np.arange(1, len(y) + 1)
    start = np.maximum(0, end - window)
    return (c[end] - c[start]) / (end - start)


# -- tables -----------------------------------------------------------------------------------

TABLE_FIELDS = [
    "sweep",
    "facet",
    "group",
    "seeds",
    "final_mean",
    "final_ci_lo",
    "final_ci_hi",
    "eval_mean",
    "reference",
    "p_welch",
    "p_mannwhitney",
]


def final_table(sweep: str, grouped: dict[tuple, dict[tuple, list[Run]]]) -> list[dict[str, Any]]:
    """One row per (facet, group): final score with CI, evaluation objective, tests vs reference."""
    rows = []
    for facet, groups in grouped.items():
        ref = reference_group(groups)
        ref_scores = np.array([r.final() for r in groups[ref]]) if ref else None
        for group, runs in groups.items():
            scores = np.array([r.final() for r in runs])
            m, lo, hi = mean_ci(scores)
            evals = [e for e in (_eval_objective(r) for r in runs) if e is not None]
            if ref is not None and group != ref:
                p_t, p_u = compare(scores, ref_scores)
            else:
                p_t = p_u = math.nan
            rows.append(
                {
                    "sweep": sweep,
                    "facet": facet_label(facet),
                    "group": label(group),
                    "seeds": len(runs),
                    "final_mean": m,
                    "final_ci_lo": lo,
                    "final_ci_hi": hi,
                    "eval_mean": float(np.mean(evals)) if evals else math.nan,
                    "reference": label(ref) if ref is not None and group != ref else "",
                    "p_welch": p_t,
                    "p_mannwhitney": p_u,
                    **_value_shares(runs),
                }
            )
    return rows


def _value_shares(runs: list[Run]) -> dict[str, float]:
    """Where POI values differ (the rings): the mean share of the final objective from each
    value, ``share_value15`` etc. (mean over seeds of each seed's share)."""
    cols = sorted(c for c in runs[0].metrics if c.startswith("objective_value"))
    return {
        f"share_{c[10:]}": float(np.mean([r.final(c) / max(r.final(), 1e-9) for r in runs]))
        for c in cols
    }


def _eval_objective(run: Run) -> float | None:
    path = run.path / "eval_trajectory.pt"
    if not path.exists():
        return None
    return float(torch.load(path, weights_only=True)["objective"])


def write_csv(path: Path, rows: list[dict[str, Any]], fields: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in rows:
            w.writerow({k: _fmt(row.get(k)) for k in fields})


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}"
    return v


def markdown_table(rows: list[dict[str, Any]]) -> str:
    shares = sorted({k for row in rows for k in row if k.startswith("share_")})
    head = "| facet | group | seeds | final score (95 % CI) | eval | vs | p (Welch) | p (MWU) |"
    head += "".join(
        f" {k.replace('_', ' of G from POIs worth ', 1).replace('value', '')} |" for k in shares
    )
    lines = [head, "|" + "---|" * (8 + len(shares))]
    for r in rows:
        ci = (
            f"{r['final_mean']:.3f} [{r['final_ci_lo']:.3f}, {r['final_ci_hi']:.3f}]"
            if not math.isnan(r["final_ci_lo"])
            else f"{r['final_mean']:.3f}"
        )
        lines.append(
            f"| {r['facet'] or '-'} | {r['group']} | {r['seeds']} | {ci} | "
            f"{_fmt(r['eval_mean'])} | {r['reference'] or '-'} | {_pfmt(r['p_welch'])} | "
            f"{_pfmt(r['p_mannwhitney'])} |"
            + "".join(f" {r.get(k, math.nan):.2f} |" for k in shares)
        )
    return "\n".join(lines)


def _pfmt(p: float) -> str:
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "-"
    return f"{p:.2g}"


# -- figures ----------------------------------------------------------------------------------


def _color(group: tuple, i: int) -> str:
    m = dict(group).get("method")
    return COLORS.get(m, f"C{i % 10}")


def plot_curves(
    path: Path,
    grouped: dict[tuple, dict[tuple, list[Run]]],
    title: str,
    column: str = "objective_mean",
    ylabel: str = "episode objective G",
) -> Path:
    """One panel per facet; mean over seeds (smoothed) with its 95 % band, one line per group."""
    facets = list(grouped)
    cols = min(4, len(facets))
    rows = math.ceil(len(facets) / cols)
    size = (7.0, 4.5) if len(facets) == 1 else (4.2 * cols, 3.2 * rows)
    fig, axes = plt.subplots(rows, cols, figsize=size, dpi=110, squeeze=False)
    for ax, facet in zip(axes.flat, facets, strict=False):
        for i, (group, runs) in enumerate(grouped[facet].items()):
            if column not in runs[0].metrics:
                continue
            it, mean, lo, hi = curve_band(runs, column)
            w = max(1, len(it) // 30)
            c = _color(group, i)
            ax.plot(it, smooth(mean, w), color=c, lw=1.4, label=f"{label(group)} (n={len(runs)})")
            ax.fill_between(it, smooth(lo, w), smooth(hi, w), color=c, alpha=0.18, lw=0)
        ax.set_title(facet_label(facet) or title, fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(facets) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: mean over seeds, 95 % CI band", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_trajectories(path: Path, groups: dict[tuple, list[Run]], title: str) -> Path | None:
    """The lowest seed's evaluation episode of each group, side by side."""
    from egr_gp.plotting import draw_world

    shown = []
    for group, runs in groups.items():
        run = min(runs, key=lambda r: r.seed)
        if (run.path / "eval_trajectory.pt").exists():
            shown.append((group, run))
    if not shown:
        return None
    cols = min(3, len(shown))
    rows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), dpi=110, squeeze=False)
    for ax, (group, run) in zip(axes.flat, shown, strict=False):
        ev = torch.load(run.path / "eval_trajectory.pt", weights_only=True)
        env = run.config.get("env", {})
        draw_world(
            ax,
            ev["pois"],
            ev["values"],
            ev["radius"],
            ev["coupling"],
            ev["trajectory"],
            world=(env.get("world_width", 30.0), env.get("world_height", 30.0)),
            title=f"{label(group)}, seed {run.seed}: G = {ev['objective']:.2f}",
        )
    for ax in list(axes.flat)[len(shown) :]:
        ax.axis("off")
    fig.suptitle(f"{title}: evaluation episode (mean actions) after training", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_posterior_std(path: Path, run: Run, title: str, agent: int = 0) -> Path | None:
    """Agent ``agent``'s posterior std over the world (rows: points of training; columns: 0 ..
    c-1 imagined partners), from the run's ``posterior_maps.pt``."""
    maps_path = run.path / "posterior_maps.pt"
    if not maps_path.exists():
        return None
    maps = torch.load(maps_path, weights_only=True)
    snaps = maps["snapshots"]
    if not snaps:
        return None
    n_cols = snaps[0]["std"].shape[1]
    xs, ys = maps["xs"].numpy(), maps["ys"].numpy()
    stds = np.stack([s["std"][agent].float().numpy() for s in snaps])  # [S, n+1, R, R]
    vmax = float(stds.max())
    fig, axes = plt.subplots(
        len(snaps),
        n_cols,
        figsize=(3.1 * n_cols + 0.8, 2.9 * len(snaps)),
        dpi=100,
        squeeze=False,
    )
    pois = maps["pois"].numpy()
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    for i, snap in enumerate(snaps):
        for n in range(n_cols):
            ax = axes[i, n]
            im = ax.imshow(
                stds[i, n], origin="lower", extent=extent, vmin=0, vmax=vmax, cmap="viridis"
            )
            ax.plot(pois[:, 0], pois[:, 1], "r*", ms=5)
            ax.set_title(f"iteration {snap['iteration']}, {n} partner{'s' * (n != 1)}", fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.colorbar(im, ax=axes, shrink=0.6, label="posterior std of G")
    fig.suptitle(
        f"{title}: rover {agent}'s GP posterior std, alone with n imagined partners", fontsize=9
    )
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_final_vs(
    path: Path, grouped: dict[tuple, dict[tuple, list[Run]]], key: str, title: str
) -> Path:
    """Final score against a facet key (coupling), one line per method, 95 % CI error bars."""
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    by_group: dict[tuple, list[tuple[float, tuple]]] = defaultdict(list)
    for facet, groups in grouped.items():
        x = float(dict(facet)[key])
        for group, runs in groups.items():
            by_group[group].append((x, mean_ci([r.final() for r in runs])))
    for i, (group, pts) in enumerate(sorted(by_group.items(), key=lambda kv: _group_order(kv[0]))):
        pts.sort()
        x = [p[0] for p in pts]
        m = np.array([p[1][0] for p in pts])
        lo = np.array([p[1][1] for p in pts])
        hi = np.array([p[1][2] for p in pts])
        ax.errorbar(
            x,
            m,
            yerr=[m - lo, hi - m],
            color=_color(group, i),
            marker="o",
            ms=3,
            capsize=2,
            lw=1.2,
            label=label(group),
        )
    ax.set_xlabel(key.split(".")[-1])
    ax.set_ylabel("final score (objective, last 10 %)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# -- claims -----------------------------------------------------------------------------------


def _scores(groups: dict[tuple, list[Run]], method: str, column: str = "objective_mean"):
    for g, runs in groups.items():
        if dict(g).get("method") == method:
            return np.array([r.final(column) for r in runs])
    return None


def _egr(groups: dict[tuple, list[Run]]) -> tuple[str, np.ndarray | None]:
    for m in ("egr_exact", "egr_sparse"):
        s = _scores(groups, m)
        if s is not None:
            return m, s
    return "egr", None


def claims(by_sweep: dict[str, dict[tuple, dict[tuple, list[Run]]]]) -> list[dict[str, Any]]:
    """The paper's claims with the statistic that tests each, our number and a verdict.

    Criteria (written before the paper profile was run, except the 5 % magnitude floor of
    "explores", added after its first run showed a significant but 2 % share): "beats" = higher
    mean with Welch p < 0.05 (higher but p >= 0.05: partly); "comparable to the upper bound" =
    ratio of means EGR / D++ >= 0.9 (>= 0.7: partly); "settles on / leaves the inner ring" = the
    outer ring's share of the final objective < 0.5 / > 0.5; "explores and comes back" = EGR's
    peak outer share over training above D++'s (Welch p < 0.05), at least 5 % of the objective
    (else "partly (small)"), and its final share below half that peak; "fails" = ratio to D++
    <= 0.5; "stays close" = ratio to D++ >= 0.8; "comparable at coupling 2" = both ratios >= 0.9
    (this row, from the text of sec. 6.3, was added after the first look at the sweep). A ratio
    whose D++ mean is 0 is undefined (nan) and counts against the claim.
    """
    out: list[dict[str, Any]] = []

    def add(claim, statistic, value, verdict, sweep):
        out.append(
            {
                "sweep": sweep,
                "claim": claim,
                "statistic": statistic,
                "value": value,
                "verdict": verdict,
            }
        )

    if "uniform" in by_sweep:
        for groups in by_sweep["uniform"].values():
            for m in ("egr_exact", "egr_sparse"):
                egr = _scores(groups, m)
                nn, dpp = _scores(groups, "nn"), _scores(groups, "dpp")
                if egr is None or nn is None or dpp is None:
                    continue
                name = METHOD_LABELS[m]
                p, _ = compare(egr, nn)
                e, lo, hi = mean_ci(egr)
                n_, nlo, nhi = mean_ci(nn)
                beats = e > n_ and p < 0.05
                add(
                    f"uniform, coupling 3: {name} significantly beats the NN baseline",
                    "final score, mean [95 % CI], Welch p",
                    f"{name} {e:.3f} [{lo:.3f}, {hi:.3f}] vs NN {n_:.3f} [{nlo:.3f}, {nhi:.3f}], "
                    f"p = {p:.2g}, n = {len(egr)}/{len(nn)}",
                    "reproduced" if beats else ("not" if e <= n_ else "partly (not significant)"),
                    "uniform",
                )
                r, rlo, rhi = ratio_ci(egr, dpp)
                p2, _ = compare(egr, dpp)
                comparable = r >= 0.9
                add(
                    f"uniform, coupling 3: {name} is comparable to D++ with the functional form",
                    "ratio of final scores EGR / D++ [bootstrap 95 % CI], Welch p",
                    f"{r:.2f} [{rlo:.2f}, {rhi:.2f}], p = {p2:.2g}",
                    "reproduced" if comparable else ("partly" if r >= 0.7 else "not"),
                    "uniform",
                )
    for sweep, outer in (("concentric", 15), ("concentric_reversed", 5)):
        if sweep not in by_sweep:
            continue
        col_outer = f"objective_value{outer}"
        for groups in by_sweep[sweep].values():
            m, egr = _egr(groups)
            dpp = _scores(groups, "dpp")
            if egr is None or dpp is None:
                continue
            share = {k: _share(groups, k, col_outer) for k in (m, "dpp")}
            if share[m] is None or share["dpp"] is None:
                continue
            name = METHOD_LABELS.get(m, m)
            if sweep == "concentric":
                e_sh, d_sh = mean_ci(share[m]["final"]), mean_ci(share["dpp"]["final"])
                add(
                    "concentric: D++ settles on the inner ring",
                    "D++'s share of the final objective from the outer ring, mean [95 % CI]",
                    f"{d_sh[0]:.2f} [{d_sh[1]:.2f}, {d_sh[2]:.2f}]",
                    "reproduced" if d_sh[0] < 0.5 else "not",
                    sweep,
                )
                add(
                    f"concentric: {name} leaves the inner ring for the outer ring",
                    "EGR's share of the final objective from the outer ring, mean [95 % CI]",
                    f"{e_sh[0]:.2f} [{e_sh[1]:.2f}, {e_sh[2]:.2f}]",
                    "reproduced" if e_sh[0] > 0.5 else ("partly" if e_sh[0] > d_sh[0] else "not"),
                    sweep,
                )
                p, _ = compare(egr, dpp)
                e, d = egr.mean(), dpp.mean()
                add(
                    f"concentric: {name} ends ahead of D++",
                    "final score EGR vs D++, Welch p",
                    f"{e:.2f} vs {d:.2f}, p = {p:.2g}, n = {len(egr)}/{len(dpp)}",
                    "reproduced"
                    if e > d and p < 0.05
                    else ("partly (not significant)" if e > d else "not"),
                    sweep,
                )
            else:
                peak_e, peak_d = share[m]["peak"], share["dpp"]["peak"]
                fin_e = share[m]["final"]
                p, _ = compare(peak_e, peak_d)
                pe, pd_, fe = peak_e.mean(), peak_d.mean(), fin_e.mean()
                explored = pe > pd_ and p < 0.05
                came_back = fe < 0.5 * pe
                verdict = "not"
                if explored and came_back:
                    verdict = "reproduced" if pe >= EXPLORE_SHARE else "partly (small)"
                elif explored or (pe > pd_ and came_back):
                    verdict = "partly"
                add(
                    f"concentric reversed: {name} explores the (low-value) outer ring and comes "
                    "back",
                    "peak over training (10-iteration average) of the outer ring's share of the "
                    "objective, EGR vs D++ (Welch p), and EGR's final share",
                    f"peak {pe:.3f} vs D++ {pd_:.3f} (p = {p:.2g}); EGR final {fe:.3f}",
                    verdict,
                    sweep,
                )
    if "coupling_sweep" in by_sweep:
        key = "env.layout.coupling"
        rows = []
        for facet, groups in by_sweep["coupling_sweep"].items():
            c = int(float(dict(facet).get(key, "nan")))
            m, egr = _egr(groups)
            nn, dpp = _scores(groups, "nn"), _scores(groups, "dpp")
            if egr is None or nn is None or dpp is None:
                continue
            rows.append((c, ratio_ci(nn, dpp), ratio_ci(egr, dpp), METHOD_LABELS.get(m, m)))
        if rows:
            rows.sort()
            nn_txt = ", ".join(f"c{c}: {r[0]:.2f} [{r[1]:.2f}, {r[2]:.2f}]" for c, r, _, _ in rows)
            egr_txt = ", ".join(f"c{c}: {r[0]:.2f} [{r[1]:.2f}, {r[2]:.2f}]" for c, _, r, _ in rows)
            beyond = [r for c, r, _, _ in rows if c > 2]
            fails = all(r[0] <= 0.5 for r in beyond) if beyond else False
            some = sum(r[0] <= 0.5 for r in beyond)
            add(
                "coupling sweep: the NN baseline fails beyond coupling 2",
                "NN / D++ ratio of final scores per coupling [bootstrap 95 % CI]; fails = <= 0.5",
                nn_txt,
                "reproduced"
                if fails
                else (f"partly ({some} of {len(beyond)} couplings)" if some else "not"),
                "coupling_sweep",
            )
            close = [r[0] >= 0.8 for _, _, r, _ in rows]
            add(
                f"coupling sweep: {rows[0][3]} stays close to the upper bound up to coupling 9",
                "EGR / D++ ratio of final scores per coupling [bootstrap 95 % CI]; close = >= 0.8",
                egr_txt,
                "reproduced"
                if all(close)
                else (f"partly ({sum(close)} of {len(close)} couplings)" if any(close) else "not"),
                "coupling_sweep",
            )
            at2 = [(nn_r, egr_r) for c, nn_r, egr_r, _ in rows if c == 2]
            if at2:
                nn_r, egr_r = at2[0]
                both = nn_r[0] >= 0.9 and egr_r[0] >= 0.9
                add(
                    f"coupling sweep: at coupling 2 {rows[0][3]} and the NN baseline are "
                    "comparable to D++",
                    "EGR / D++ and NN / D++ at coupling 2 [bootstrap 95 % CI]; comparable = >= 0.9",
                    f"EGR {egr_r[0]:.2f} [{egr_r[1]:.2f}, {egr_r[2]:.2f}], "
                    f"NN {nn_r[0]:.2f} [{nn_r[1]:.2f}, {nn_r[2]:.2f}]",
                    "reproduced"
                    if both
                    else ("partly" if min(nn_r[0], egr_r[0]) >= 0.7 else "not"),
                    "coupling_sweep",
                )
    return out


def _share(groups, method, column):
    """Per seed: share of the objective from ``column``'s POIs over the last 10 % (final) and
    its peak over training (10-iteration moving average)."""
    for g, runs in groups.items():
        if dict(g).get("method") != method:
            continue
        if column not in runs[0].metrics:
            return None
        final, peak = [], []
        for r in runs:
            total = np.maximum(r.metrics["objective_mean"], 1e-9)
            share = r.metrics[column] / total
            final.append(r.final(column) / max(r.final(), 1e-9))
            peak.append(
                float(smooth(share, 10)[5:].max()) if len(share) > 5 else float(share.max())
            )
        return {"final": np.array(final), "peak": np.array(peak)}
    return None


# -- the command ------------------------------------------------------------------------------


def report(roots: list[str | Path], out: str | Path) -> dict[str, Any]:
    """Write everything for the runs under ``roots`` into ``out``; returns what was written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [r for root in roots for r in find_runs(root)]
    if not runs:
        raise ValueError(f"no runs (directories with metrics.csv) under {[str(r) for r in roots]}")
    sweeps: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        sweeps[r.sweep].append(r)
    by_sweep, tables, written = {}, [], []
    for sweep, sruns in sorted(sweeps.items()):
        grouped = group_runs(sruns)
        by_sweep[sweep] = grouped
        d = out / sweep
        rows = final_table(sweep, grouped)
        tables.append((sweep, rows))
        shares = sorted({k for row in rows for k in row if k.startswith("share_")})
        write_csv(d / "final_scores.csv", rows, TABLE_FIELDS + shares)
        written.append(plot_curves(d / "curves.png", grouped, sweep))
        first = next(iter(next(iter(grouped.values())).values()))[0]
        value_cols = sorted(c for c in first.metrics if c.startswith("objective_value"))
        for col in value_cols:
            written.append(
                plot_curves(
                    d / f"curves_{col}.png",
                    grouped,
                    sweep,
                    col,
                    f"objective from POIs worth {col[15:]}",
                )
            )
        facet_keys = {k for f in grouped for k, _ in f}
        if "env.layout.coupling" in facet_keys:
            written.append(
                plot_final_vs(d / "final_vs_coupling.png", grouped, "env.layout.coupling", sweep)
            )
        main = any("method" in dict(g) for groups in grouped.values() for g in groups)
        for facet, groups in grouped.items():
            suffix = "_" + "_".join(f"{k.split('.')[-1]}{v}" for k, v in facet) if facet else ""
            p = plot_trajectories(
                d / f"trajectories{suffix}.png", groups, f"{sweep} {facet_label(facet)}".strip()
            )
            if p:
                written.append(p)
            if not main:
                continue
            for group, gruns in groups.items():
                run = min(gruns, key=lambda r: r.seed)
                tag = dict(group).get("method", "run")
                p = plot_posterior_std(
                    d / f"posterior_std_{tag}{suffix}.png",
                    run,
                    f"{sweep} {facet_label(facet)} {label(group)}".strip(),
                )
                if p:
                    written.append(p)
    claim_rows = claims(by_sweep)
    write_csv(out / "claims.csv", claim_rows, ["sweep", "claim", "statistic", "value", "verdict"])
    claim_table = ["| claim | statistic | ours | verdict |", "|---|---|---|---|"] + [
        f"| {c['claim']} | {c['statistic']} | {c['value']} | {c['verdict']} |" for c in claim_rows
    ]
    lines = [
        "# egr-report summary",
        "",
        f"Runs: {len(runs)} in {len(sweeps)} sweeps. Final score = mean training-batch "
        "objective over the last 10 % of iterations, one number per seed; 95 % Student t "
        "CI; tests against the reference row (Welch t, Mann-Whitney U).",
        "",
    ]
    if claim_rows:
        lines += ["## Claims", "", *claim_table, ""]
    for sweep, rows in tables:
        lines += [f"## {sweep}", "", markdown_table(rows), ""]
    (out / "summary.md").write_text("\n".join(lines))
    criteria = " ".join((claims.__doc__ or "").split("\n\n")[1].split())
    body = claim_table if claim_rows else ["(no sweep named uniform, concentric, ...)"]
    (out / "claims.md").write_text("\n".join(["# The paper's claims", "", criteria, "", *body, ""]))
    return {"runs": len(runs), "sweeps": sorted(sweeps), "figures": [str(p) for p in written]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="egr-report", description=__doc__.split("\n")[0])
    parser.add_argument("roots", nargs="+", help="sweep directories (egr-train -m outputs)")
    parser.add_argument("--out", default="results", help="output directory (default results/)")
    args = parser.parse_args(argv)
    try:
        done = report(args.roots, args.out)
    except ValueError as e:
        print(f"egr-report: error: {e}", file=sys.stderr)
        return 2
    print(
        f"egr-report: {done['runs']} runs, sweeps {done['sweeps']}, "
        f"{len(done['figures'])} figures -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
