"""Pictures of rover worlds: POIs with their observation radius, and rover trajectories.

Every function draws into a given ``Axes`` or writes a PNG (or an RGB array), and returns what it
drew. No backend is forced: matplotlib picks one (Agg when there is no display; scripts and CI set
``MPLBACKEND=Agg``), so notebooks show the figures inline.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

# POIs beyond this many are drawn as three collections (radii, stars, no labels) instead of
# three artists each: 10,000 POIs took over a minute one by one, and their labels are unreadable
MAX_DRAWN_ONE_BY_ONE = 100


def _draw_many_pois(
    ax: Axes, pois: torch.Tensor, values: torch.Tensor, radius: torch.Tensor, vmax: float
) -> None:
    """POIs ``[P, 2]`` with their radii ``[P]``, shaded and sized by value ``[P]``, as
    collections (one artist each for the radii and the stars)."""
    from matplotlib.collections import PatchCollection

    share = (values / max(vmax, 1e-9)).numpy()
    circles = [Circle((x, y), r) for (x, y), r in zip(pois.tolist(), radius.tolist(), strict=True)]
    colors = [(1.0, 0.5, 0.05, 0.06 + 0.14 * a) for a in share]
    ax.add_collection(PatchCollection(circles, facecolors=colors, edgecolors="none"))
    ax.scatter(pois[:, 0], pois[:, 1], marker="*", c="tab:red", s=(2 + 2 * share) ** 2, lw=0)


def draw_world(
    ax: Axes,
    pois: torch.Tensor,
    values: torch.Tensor,
    radius: torch.Tensor,
    coupling: torch.Tensor,
    trajectory: torch.Tensor | None = None,
    *,
    world: tuple[float, float] = (30.0, 30.0),
    title: str | None = None,
) -> Axes:
    """Draw one world.

    Args:
        ax: the axes to draw into.
        pois: ``[P, 2]``; values, radius, coupling: ``[P]``. Beyond
            :data:`MAX_DRAWN_ONE_BY_ONE` POIs they are drawn as collections, without labels.
        trajectory: ``[T+1, N, 2]`` rover positions (index 0 the start), or None.
        world: ``(width, height)``.
        title: optional axes title.

    Returns:
        ``ax``.
    """
    pois, values, radius = pois.detach().cpu(), values.detach().cpu(), radius.detach().cpu()
    vmax = float(values.max()) if values.numel() else 1.0
    if pois.shape[0] > MAX_DRAWN_ONE_BY_ONE:
        _draw_many_pois(ax, pois, values, radius, vmax)
        pois, values, radius, coupling = pois[:0], values[:0], radius[:0], coupling[:0]
    for (x, y), v, r, c in zip(
        pois.tolist(), values.tolist(), radius.tolist(), coupling.tolist(), strict=True
    ):
        ax.add_patch(
            Circle(
                (x, y),
                r,
                facecolor="tab:orange",
                edgecolor="tab:orange",
                lw=0.6,
                alpha=0.06 + 0.14 * v / max(vmax, 1e-9),
            )
        )
        ax.plot(x, y, marker="*", color="tab:red", markersize=8 + 6 * v / max(vmax, 1e-9))
        ax.annotate(f"{v:g}|c{c}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    if trajectory is not None:
        traj = trajectory.detach().cpu()
        cmap = plt.get_cmap("tab10")
        for i in range(traj.shape[1]):
            color = cmap(i % 10)
            ax.plot(traj[:, i, 0], traj[:, i, 1], "-", color=color, lw=1, alpha=0.8)
            ax.plot(traj[0, i, 0], traj[0, i, 1], "o", color=color, ms=4)
            ax.plot(traj[-1, i, 0], traj[-1, i, 1], "s", color=color, ms=4)
    ax.set_xlim(0, world[0])
    ax.set_ylim(0, world[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def save_world_png(path: str | Path, *args, **kwargs) -> Path:
    """Draw one world (arguments as :func:`draw_world`) into a new figure and save it as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=110)
    draw_world(ax, *args, **kwargs)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def world_rgb_array(*args, size: int = 400, **kwargs) -> np.ndarray:
    """Draw one world (arguments as :func:`draw_world`) into an ``[H, W, 3]`` uint8 array, off
    screen (its own Agg canvas, whatever the active backend)."""
    fig = Figure(figsize=(size / 100, size / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    draw_world(fig.add_subplot(), *args, **kwargs)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def save_learning_curve(path: str | Path, rows: list[dict], *, title: str | None = None) -> Path:
    """Mean episode objective (with a +-1 std band over the batch) per iteration, as PNG.

    Args:
        rows: the trainer's metric rows (``iteration``, ``objective_mean``, ``objective_std``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    if rows:
        it = [r["iteration"] for r in rows]
        mean = torch.tensor([r["objective_mean"] for r in rows], device="cpu")
        std = torch.tensor([r["objective_std"] for r in rows], device="cpu")
        ax.plot(it, mean, color="tab:blue", lw=1.5, label="mean over the batch")
        ax.fill_between(it, mean - std, mean + std, color="tab:blue", alpha=0.2, label="+-1 std")
        ax.legend(fontsize=8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("episode objective G")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
