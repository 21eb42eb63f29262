"""Figures of a sweep: learning curves with 95 % bands, trajectories of the learned rovers,
posterior-std maps and the final score against a facet (coupling).

Library code draws with whatever matplotlib backend is active (scripts and CI set
``MPLBACKEND=Agg``); every function writes a PNG and returns its path.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from egr_gp.report import run_files
from egr_gp.report.runs import Run, _group_order, facet_label, label
from egr_gp.report.stats import curve_band, mean_ci, smooth
from egr_gp.training import metrics as M

COLORS = {
    "egr_exact": "tab:blue",
    "egr_sparse": "tab:cyan",
    "nn": "tab:red",
    "dpp": "tab:green",
    "d": "tab:purple",
    "g": "tab:gray",
    "egr_local_eq4": "tab:orange",
    "egr_team_botorch": "tab:brown",
    "egr_team": "tab:pink",
    "egr_team_gamma": "tab:olive",
    "egr_local": "gold",
    "egr_local_eq4_near": "darkorange",
    "egr_team_near": "saddlebrown",
    "d_team": "orchid",
}
# for groups without a method colour (variants, other sweeps): colours no method has
_OTHERS = ("black", "darkblue", "darkred", "darkgreen", "magenta", "teal", "lime", "salmon")


def _color(group: tuple, i: int) -> str:
    """A group's line colour: its method's where the method is all that names the group, else
    the i-th of the colours no method has (so that, e.g., two variants of one method differ)."""
    g = dict(group)
    if set(g) == {"method"} and g["method"] in COLORS:
        return COLORS[g["method"]]
    return _OTHERS[i % len(_OTHERS)]


def _band(ax, runs: list[Run], column: str, color: str, name: str, lw: float, alpha: float):
    """The mean over ``runs`` of ``column`` (smoothed to ~30 points) with its 95 % band."""
    it, mean, lo, hi = curve_band(runs, column)
    w = max(1, len(it) // 30)
    ax.plot(it, smooth(mean, w), color=color, lw=lw, label=name)
    ax.fill_between(it, smooth(lo, w), smooth(hi, w), color=color, alpha=alpha, lw=0)


def _save(fig, path: Path) -> Path:
    """Lay out, write and close ``fig``."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_curves(
    path: Path,
    grouped: dict[tuple, dict[tuple, list[Run]]],
    title: str,
    column: str = M.OBJECTIVE,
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
            name = f"{label(group)} (n={len(runs)})"
            _band(ax, runs, column, _color(group, i), name, lw=1.4, alpha=0.18)
        ax.set_title(facet_label(facet) or title, fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(facets) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: mean over seeds, 95 % CI band", fontsize=10)
    return _save(fig, path)


def plot_trajectories(path: Path, groups: dict[tuple, list[Run]], title: str) -> Path | None:
    """The lowest seed's evaluation episode of each group, side by side."""
    from egr_gp.domain.plotting import draw_world

    shown = []
    for group, runs in groups.items():
        for run in sorted(runs, key=lambda r: r.seed):  # the lowest seed with a good episode
            try:
                ev = run_files.read_evaluation(run.path)
            except run_files.RunFileError as e:
                run_files.skip(e)
                continue
            if ev is not None:
                shown.append((group, run, ev))
            break
    if not shown:
        return None
    cols = min(3, len(shown))
    rows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), dpi=110, squeeze=False)
    for ax, (group, run, ev) in zip(axes.flat, shown, strict=False):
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
    return _save(fig, path)


def plot_posterior_std(path: Path, run: Run, title: str, agent: int = 0) -> Path | None:
    """Agent ``agent``'s posterior std over the world (rows: points of training; columns: 0 ..
    c-1 imagined partners), from the run's ``posterior_maps.pt``."""
    try:
        maps = run_files.read_posterior_maps(run.path)
    except run_files.RunFileError as e:
        run_files.skip(e)
        return None
    if maps is None:
        return None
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
    return _save(fig, path)


def plot_diagnostics(path: Path, groups: dict[tuple, list[Run]], title: str) -> Path | None:
    """One panel per ``diag_*`` column: each group's mean over seeds (smoothed) with its 95 %
    band; None when the runs have no diagnostics."""
    present = [
        c for c in M.DIAG_COLUMNS if any(c in r.metrics for rs in groups.values() for r in rs)
    ]
    if not present:
        return None
    cols = 4
    rows = math.ceil(len(present) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.0 * rows), dpi=100, squeeze=False)
    for ax, column in zip(axes.flat, present, strict=False):
        for i, (group, runs) in enumerate(groups.items()):
            have = [
                r for r in runs if column in r.metrics and not np.isnan(r.metrics[column]).all()
            ]
            if not have:
                continue
            _band(ax, have, column, _color(group, i), label(group), lw=1.2, alpha=0.15)
        ax.set_title(column.removeprefix("diag_"), fontsize=9)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(present) :]:
        ax.axis("off")
    # every group once, from whichever panel it appears in (G has no G_hat(z_-i) panel line)
    handles = {}
    for ax in axes.flat:
        for h, name in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(name, h)
    spare = list(axes.flat)[len(present) :]
    where = spare[0] if spare else axes.flat[0]
    where.legend(
        list(handles.values()),
        list(handles),
        fontsize=7 if spare else 6,
        loc="center" if spare else "best",
    )
    fig.suptitle(f"{title}: counterfactual fidelity against the functional form", fontsize=10)
    return _save(fig, path)
