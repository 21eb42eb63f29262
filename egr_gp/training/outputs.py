"""What a run writes besides checkpoints: ``metrics.csv``, TensorBoard events, the evaluation
episode with its pictures, and the posterior-map snapshots.

Shapes: T steps, N rovers, P POIs, A agents, R grid points per axis.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import torch

from egr_gp.training import metrics as M
from egr_gp.training.checkpoint import atomic_torch_save, write_failed


class MetricsLog:
    """Appends metric rows to ``metrics.csv`` and to TensorBoard (``tb/``, tags ``charts/...``).

    Args:
        out_dir: the run directory.
        start: the first iteration this log will write (a resumed run drops later events).
    """

    def __init__(self, out_dir: Path, start: int = 0) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.path = out_dir / "metrics.csv"
        self.writer = SummaryWriter(str(out_dir / "tb"), purge_step=start or None)

    def append(self, row: dict[str, float]) -> None:
        """One row: to the CSV (a metric without a value, NaN, is left blank) and to
        TensorBoard (blank metrics skipped)."""
        new = not self.path.exists() or row[M.ITERATION] == 0
        try:
            with open(self.path, "w" if new else "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(row))
                if new:
                    w.writeheader()
                w.writerow({k: _blank_nan(v) for k, v in row.items()})
        except OSError as e:
            raise write_failed(self.path, self.path.parent, e) from None
        for key, value in row.items():
            if key != M.ITERATION and not (isinstance(value, float) and math.isnan(value)):
                self.writer.add_scalar(f"charts/{key}", value, row[M.ITERATION])

    def add_hparams(self, config: dict[str, Any], rows: list[dict[str, float]]) -> None:
        """The run's settings (flattened ``section.field``) with its final metrics, so that the
        TensorBoard HParams tab compares the runs of a sweep by their config."""
        if not rows:
            return
        k = max(1, -(-len(rows) // 10))  # the final score: the last 10 % of iterations
        final = sum(r[M.OBJECTIVE] for r in rows[-k:]) / k
        metrics = {"hparam/final_objective": final, "hparam/last_objective": rows[-1][M.OBJECTIVE]}
        self.writer.add_hparams(hparam_values(config), metrics, run_name=".")

    def close(self) -> None:
        self.writer.close()


def hparam_values(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as flat ``a.b`` keys with the scalar types TensorBoard accepts (lists
    and None as text)."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(hparam_values(value, f"{name}."))
        elif isinstance(value, (bool, int, float, str)):
            out[name] = value
        else:
            out[name] = str(value)
    return out


def _blank_nan(value):
    return "" if isinstance(value, float) and math.isnan(value) else value


def rewrite_metrics(out_dir: Path, rows: list[dict[str, float]]) -> None:
    """Replace ``metrics.csv`` by ``rows`` (a resumed run drops rows written after its
    checkpoint)."""
    with open(out_dir / "metrics.csv", "w", newline="") as f:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows({k: _blank_nan(v) for k, v in r.items()} for r in rows)


def save_evaluation(
    out_dir: Path,
    env,
    objective: float,
    rows: list[dict[str, float]],
    *,
    world: tuple[float, float],
    label: str,
    figures: bool = True,
) -> Path:
    """``eval_trajectory.pt`` (trajectory ``[T+1, N, 2]`` and the world of world 0), with
    ``trajectory.png`` and ``learning_curve.png`` (``figures=False``: the data file alone, and
    the figures of an earlier length of the run removed)."""
    path = out_dir / "eval_trajectory.pt"
    torch.save(  # on the host, so that the file loads on any machine
        {
            "trajectory": env.trajectory[0].cpu(),
            "pois": env.pois[0].cpu(),
            "values": env.values[0].cpu(),
            "radius": env.radius[0].cpu(),
            "coupling": env.coupling[0].cpu(),
            "objective": objective,
        },
        path,
    )
    if not figures:  # an earlier length's figures would no longer show this run
        for name in ("trajectory.png", "learning_curve.png"):
            (out_dir / name).unlink(missing_ok=True)
        return path
    from egr_gp.domain.plotting import save_learning_curve, save_world_png  # matplotlib: ~1 s

    save_world_png(
        out_dir / "trajectory.png",
        env.pois[0],
        env.values[0],
        env.radius[0],
        env.coupling[0],
        env.trajectory[0],
        world=world,
        title=f"{label}: evaluation episode, G = {objective:.3f}",
    )
    save_learning_curve(out_dir / "learning_curve.png", rows, title=f"reward = {label}")
    return path


def append_posterior_maps(out_dir: Path, iteration: int, maps: Any, env) -> Path:
    """Add one snapshot (mean and std ``[A, n + 1, R, R]`` in float16) of
    :func:`egr_gp.training.analysis.posterior_maps` to ``posterior_maps.pt`` (atomically)."""
    path = out_dir / "posterior_maps.pt"
    saved = torch.load(path, weights_only=True) if path.exists() else {"snapshots": []}
    snaps = [s for s in saved["snapshots"] if s["iteration"] != iteration]
    mean, std = maps.mean.half().cpu(), maps.std.half().cpu()
    snaps.append({"iteration": iteration, "mean": mean, "std": std})
    saved.update(
        xs=maps.xs.cpu(),
        ys=maps.ys.cpu(),
        pois=env.pois[0].cpu(),
        values=env.values[0].cpu(),
        radius=env.radius[0].cpu(),
        snapshots=sorted(snaps, key=lambda s: s["iteration"]),
    )
    atomic_torch_save(saved, path)
    return path
