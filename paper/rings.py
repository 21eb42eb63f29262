"""``python -m paper.rings``: what each method's rovers do on the concentric rings
:func:`ring_stats` of rollouts of a checkpoint's policies
(:func:`rollout_stats`, :func:`analyse_run`) at stages of training (:func:`rings`: the seed axis
trained stage by stage, in-process, ``resume=auto``, as :mod:`.calibrate` does), written as
``rows.csv``, ``summary.csv`` (means over seeds with 95 % t intervals) and ``rings.png``.

Shapes: B episodes, T steps (T + 1 positions), N rovers, P POIs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np
import torch
import yaml
from hydra.errors import HydraException
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torch import Tensor

from egr_gp.domain import rewards
from egr_gp.domain.env import RoverEnvConfig
from egr_gp.domain.layouts import Layout, concatenate, layout_config
from egr_gp.models import model_spec
from egr_gp.report.runs import METHOD_LABELS, final_rows, read_metrics
from egr_gp.report.stats import mean_ci
from egr_gp.training import metrics as M
from egr_gp.training.checkpoint import CheckpointError
from egr_gp.training.config import Config, validate_config
from egr_gp.training.launch import plan, run
from paper import calibrate as C
from paper import configs
from paper.calibration import CALIBRATION_BATCH, one_line, parse_seeds
from paper.candidates import PLAIN_NAME, OneLineParser, seed_spec, to_json, write_table

PROG = "python -m paper.rings"
METHODS = tuple(METHOD_LABELS)  # conf/method's options
EPISODES = CALIBRATION_BATCH  # episodes per analysis (rounded up to whole training batches)
MAX_RINGS = 4  # more distinct POI values than this are no rings: no per-ring columns
MAX_POI_COLUMNS = 24  # per-POI columns only for layouts of at most this many POIs
KEYS = ("experiment", "method", "seed", "stage")
CURVES = (M.OBJECTIVE, M.POLICY_STD, M.SHAPED_REWARD, M.POIS_OBSERVED)
RING = re.compile(r"pois_(v[^_]+)")
SHOWN = re.compile(r"objective|pois_observed|team|end_spread|policy_std|(pois|team)_v[^_]+")
PLOTS = (
    ("pois", "POIs observed per episode"),
    ("team", "rovers at an observed POI (best step)"),
    ("end_spread", "mean pairwise distance of final positions"),
)


class RingsError(ValueError):
    """An analysis that must not run (bad input) or whose runs cannot be read."""


def _mean(x: Tensor, mask: Tensor | None = None) -> float:
    """Mean of ``x`` (where ``mask``); nan when nothing is selected."""
    x = x.float() if mask is None else x.float()[mask]
    return float(x.mean()) if x.numel() else math.nan


def ring_stats(positions: Tensor, layout: Layout, env: RoverEnvConfig | None = None) -> dict:
    """Statistics of the episodes ``positions [B, T+1, N, 2]`` in the worlds of ``layout``
    (``pois [B, P, 2]``, ``values``, ``radius``, ``coupling [B, P]``) under ``env`` (default
    :class:`RoverEnvConfig`): per ring (the POIs of one value, ``v5``) the fraction of episodes
    observing one of its POIs (``episodes_v5``), POIs observed per episode (``pois_v5``), the
    mean first step of an observed POI (``first_v5``), the rovers inside an observed POI's
    radius at its best (highest-scoring) step (``team_v5``), the fraction of rovers ending
    inside one (``end_v5``); per POI ``poi<j>`` (fraction of episodes) and ``poi<j>_first``;
    overall the same, ``end_pois`` (POIs with a rover inside at the end), ``end_spread`` (mean
    pairwise distance of the final positions), ``path_length`` and ``reach`` (farthest from the
    start centroid), per rover. A POI is observed at a step when at least its coupling of rovers
    are strictly inside its radius (the environment's rule); steps are 1..T, the start (0)
    counts only with ``env.include_start``."""
    env = env or RoverEnvConfig()
    pois, values, n = layout.pois, layout.values, positions.shape[-2]
    d = torch.linalg.vector_norm(positions.unsqueeze(-2) - pois[:, None, None], dim=-1)
    inside = d < layout.radius[:, None, None]  # [B, T+1, N, P]
    count = inside.sum(2)  # [B, T+1, P]
    observed = count >= layout.coupling[:, None]
    observed[:, 0] &= env.include_start
    lay = [x.unsqueeze(1) for x in (pois, values, layout.radius, layout.coupling)]
    scores = rewards.poi_scores(positions, *lay, min_dist=env.min_dist, score=env.score)
    scores = torch.where(observed, scores.to(torch.float64), -1.0)  # [B, T+1, P]
    ever = observed.any(1)  # [B, P]
    team = count.gather(1, scores.argmax(1, keepdim=True)).squeeze(1)  # at the best step
    first = observed.to(torch.uint8).argmax(1)  # the first observed step
    end, final = inside[:, -1], positions[:, -1]  # [B, N, P], [B, N, 2]
    pairs = torch.cdist(final, final).sum((-1, -2)) / max(n * (n - 1), 1)
    centre = positions[:, :1].mean(2, keepdim=True)
    out = {
        "objective": float(scores.clamp(min=0).amax(1).sum(-1).mean()),
        "pois_observed": _mean(ever.sum(-1)),
        "first_step": _mean(first, ever),
        "team": _mean(team, ever),
        "end_at_poi": _mean(end.any(-1)),
        "end_pois": _mean(end.any(1).sum(-1)),
        "end_spread": _mean(pairs) if n > 1 else math.nan,
        "path_length": _mean((positions[:, 1:] - positions[:, :-1]).norm(dim=-1).sum(1)),
        "reach": _mean((positions - centre).norm(dim=-1).amax(1)),
    }
    distinct = torch.unique(values).tolist()
    for v in distinct if len(distinct) <= MAX_RINGS else []:
        ring, tag, hit = values == v, f"v{v:g}", ever & (values == v)
        out[f"episodes_{tag}"] = _mean(hit.any(-1))
        out[f"pois_{tag}"] = _mean(hit.sum(-1))
        out[f"first_{tag}"] = _mean(first, hit)
        out[f"team_{tag}"] = _mean(team, hit)
        out[f"end_{tag}"] = _mean((end & ring[:, None]).any(-1))
    for j in range(pois.shape[1]) if pois.shape[1] <= MAX_POI_COLUMNS else []:
        out[f"poi{j}"] = _mean(ever[:, j])
        out[f"poi{j}_first"] = _mean(first[:, j], ever[:, j])
    return out


def run_config(run_dir: str | Path) -> Config:
    """The validated :class:`Config` of a run from its ``config.yaml`` (the resolved config
    egr-train writes; ``model`` and ``env.layout`` typed by their ``kind``)."""
    path = Path(run_dir) / "config.yaml"
    try:
        raw = yaml.safe_load(path.read_text())
        model, layout = raw.pop("model"), raw["env"].pop("layout")
        config = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(Config), raw))
        config.model = None if model is None else model_spec(model["kind"]).config(**model)
        config.env.layout = layout_config(layout)
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError) as e:
        raise RingsError(f"{path}: not a run's config ({type(e).__name__}: {e})") from None
    validate_config(config)
    return config


@torch.no_grad()
def rollout_stats(config: Config, checkpoint: str | Path, episodes: int = EPISODES) -> dict:
    """``iteration``, ``episodes`` and :func:`ring_stats` of ``episodes`` (whole batches) from
    the policies of ``checkpoint`` (one seed's, made with ``config``: the load checks), with
    ``shaped_return`` (the method's shaped reward summed over an episode, mean over episodes and
    rovers; ``_min``, ``_max``: of the rovers' means) and ``policy_std`` (``_min``, ``_max``:
    over rovers). The run's files and the process's torch generator are left as they were."""
    from egr_gp.training.trainer import Trainer

    state = torch.get_rng_state()
    try:
        with tempfile.TemporaryDirectory(prefix="egr-rings-") as out:
            trainer = Trainer(config, out)
            trainer.load_checkpoint(checkpoint)
            batches, returns = [], []
            for _ in range(-(-episodes // config.trainer.batch_size)):
                rollout = trainer.rollout().rollout
                cf = trainer.source(rollout, minus=trainer.rule.minus, plus=trainer.rule.plus)
                shaped = trainer.rule.shape(cf, trainer.n, config.reward.threshold)
                batches.append(rollout)
                returns.append(shaped.reward.sum(1))  # [b, N]
    finally:
        torch.set_rng_state(state)
    positions = torch.cat([r.positions for r in batches])
    stats = ring_stats(positions, concatenate([r.layout for r in batches]), config.env)
    rover_return = torch.cat(returns).double().mean(0)  # [N]
    std = trainer.policy.log_std.detach().exp().mean(-1)  # [N]
    out = {"iteration": trainer.iteration_index, "episodes": positions.shape[0], **stats}
    for name, x in (("shaped_return", rover_return), ("policy_std", std)):
        out |= {name: float(x.mean()), f"{name}_min": float(x.min()), f"{name}_max": float(x.max())}
    return out


def curve_stats(metrics_csv: str | Path, upto: int) -> dict[str, float]:
    """``train_<column>``: the mean of the last 10 % (:func:`final_rows`) of the first ``upto``
    rows of ``metrics.csv`` of the objective (and its part per POI value), the policy std, the
    mean shaped reward and POIs observed; nan for a column the run lacks."""
    metrics = read_metrics(Path(metrics_csv))
    if len(metrics[M.ITERATION]) < upto:
        raise RingsError(f"{metrics_csv} has {len(metrics[M.ITERATION])} rows, not {upto}")
    out = {}
    for column in (*CURVES, *M.value_columns(metrics)):
        tail = metrics.get(column, np.full(upto, np.nan))[:upto][-final_rows(upto) :]
        out[f"train_{column}"] = float(np.nanmean(tail)) if np.isfinite(tail).any() else math.nan
    return out


def analyse_run(run_dir: str | Path, episodes: int = EPISODES, checkpoint=None) -> dict:
    """:func:`rollout_stats` and :func:`curve_stats` of a finished or unfinished run directory,
    from its ``config.yaml`` and ``checkpoint`` (default ``checkpoints/last.pt``)."""
    path = checkpoint or Path(run_dir, "checkpoints", "last.pt")
    stats = rollout_stats(run_config(run_dir), path, episodes)
    return stats | curve_stats(Path(run_dir, "metrics.csv"), stats["iteration"])


def summarise(rows: list[dict]) -> list[dict]:
    """One row per (experiment, method, stage): ``seeds`` and each column's mean over the seeds
    and 95 % t interval (:func:`mean_ci`; ``<column>_lo``, ``_hi``), blanks (nan) left out."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in KEYS if k != "seed"), []).append(r)
    out = []
    for (experiment, method, stage), group in groups.items():
        row = {"experiment": experiment, "method": method, "stage": stage, "seeds": len(group)}
        for k in [k for k in group[0] if k not in KEYS]:
            x = np.array([g.get(k, math.nan) for g in group], dtype=float)
            m, lo, hi = mean_ci(x[np.isfinite(x)]) if np.isfinite(x).any() else (math.nan,) * 3
            row |= {k: m, f"{k}_lo": lo, f"{k}_hi": hi}
        out.append(row)
    return out


def ring_tags(row: dict) -> list[str]:
    """The rings (``v5``, ``v15``) a row of statistics has columns for."""
    return [m.group(1) for k in row if (m := RING.fullmatch(k))]


def plot(summary: list[dict], path: str | Path) -> Path:
    """``rings.png``: per method (colour) and ring (line style), POIs observed per episode and
    the team at an observed POI against the stage, and the final positions' spread; 95 % bars."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PLOTS), figsize=(15, 4.2))
    tags = sorted({t for r in summary for t in ring_tags(r)}, key=lambda t: float(t[1:]))
    styles = dict(zip(tags, ("-", "--", ":", "-."), strict=False))
    for i, method in enumerate(dict.fromkeys(r["method"] for r in summary)):
        rs = sorted((r for r in summary if r["method"] == method), key=lambda r: r["stage"])
        name = METHOD_LABELS.get(method, method)
        lines = [(axes[2], PLOTS[2][0], name, "-")]
        for ax, (col, _) in zip(axes[:2], PLOTS[:2], strict=True):
            lines += [(ax, f"{col}_{t}", f"{name}, {t}", ls) for t, ls in styles.items()]
        for ax, col, label, ls in lines:
            y, lo, hi = (np.array([r.get(col + s, np.nan) for r in rs]) for s in ("", "_lo", "_hi"))
            x, err = [r["stage"] for r in rs], np.nan_to_num(np.stack([y - lo, hi - y]))
            ax.errorbar(x, y, yerr=err, color=f"C{i}", ls=ls, marker="o", capsize=3, label=label)
    for ax, (_, title) in zip(axes, PLOTS, strict=True):
        ax.set(title=title, xlabel="training iterations")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _at(run_dir: Path) -> int:
    """The iteration of a run's checkpoint (0 without one)."""
    path = run_dir / "checkpoints" / "last.pt"
    try:
        return int(torch.load(path, weights_only=True)["iteration"]) if path.is_file() else 0
    except Exception as e:  # noqa: BLE001 - any unreadable checkpoint
        raise RingsError(f"{path} is not a readable checkpoint ({type(e).__name__})") from None


def _seed_config(config: Config, seed: int, iterations: int) -> Config:
    trainer = dataclasses.replace(config.trainer, seed=seed, seed_batch=1, iterations=iterations)
    return dataclasses.replace(config, trainer=trainer)


def check_input(experiment, methods, stages, overrides, episodes) -> None:
    """A RingsError naming the first bad argument: an experiment that is no plain name, an
    unknown or repeated method, stages not increasing integers >= 1, an override of a key the
    tool sets itself, episodes not an integer >= 1."""
    if not isinstance(experiment, str) or not PLAIN_NAME.fullmatch(experiment):
        raise RingsError(f"--experiment must name a conf/experiment option, got {experiment!r}")
    if not methods or any(m not in METHODS for m in methods) or len(set(methods)) < len(methods):
        raise RingsError(f"--methods must be distinct methods of {METHODS}, got {methods!r}")
    ints = all(isinstance(s, int) and not isinstance(s, bool) for s in stages)
    if not stages or not ints or stages != sorted(set(stages)) or stages[0] < 1:
        raise RingsError(f"--stages must be increasing integers >= 1, got {stages!r}")
    for o in overrides:
        key = str(o).split("=", 1)[0].lstrip("+~")
        if key in (*C.MANAGED, "experiment") or key.startswith("hydra"):
            hint = {"trainer.iterations": " (use --stages)", "experiment": " (use --experiment)"}
            raise RingsError(f"override {o!r}: {key} is set by {PROG}{hint.get(key, '')}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise RingsError(f"--episodes must be an integer >= 1, got {episodes!r}")


def check_runs(root: Path, method: str, config: Config, seeds: range, stages: list[int]) -> dict:
    """``{seed: its checkpoint's iteration}`` of ``method``'s runs under ``root``; an error for a
    run of another config or directory :func:`plan` refuses, or past a stage without its own."""
    ats = {}
    for k in seeds:
        d = root / method / f"seed{k}"
        ats[k] = at = _at(d)
        plan(_seed_config(config, k, max(at, stages[-1])), d, "auto")
        gone = [s for s in stages if s < at and not (d / "checkpoints" / f"stage{s}.pt").is_file()]
        if gone:
            why = f"past stage {gone[0]}, without checkpoints/stage{gone[0]}.pt"
            raise RingsError(f"{d} is at iteration {at}, {why}: give another --root")
    return ats


def _write(path: Path, rows: list[dict]) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    write_table(path, columns, [{k: _cell(r.get(k)) for k in columns} for r in rows])


def _cell(v) -> str:
    return "" if v is None or v != v else f"{v:.6g}" if isinstance(v, float) else str(v)


def rings(
    experiment: str,
    methods: list,
    seeds: range,
    stages: list,
    *,
    root=None,
    out=None,
    overrides=(),
    episodes: int = EPISODES,
    reporting: bool = False,
    say=None,
) -> dict:
    """Train ``methods`` on ``seeds`` of ``experiment`` (and ``overrides``) to each of ``stages``
    in turn, in ``root``, and analyse each seed at each stage into ``out`` (module docstring).
    Every check (arguments, configs, run directories) comes before any training. Returns the
    JSON line (the files; per method the last stage's means); ``say``: a line of progress."""
    say = say or (lambda line: None)
    seed_set = C.check_seeds(seeds, reporting)
    check_input(experiment, methods, stages, overrides, episodes)
    root = Path(root or Path("multirun", "rings", experiment))
    out = Path(out or Path("paper", "results", "rings", experiment))
    ats = {}
    for method in methods:
        _, config = configs.compose(
            C.train_overrides(experiment, overrides, method, seeds, stages[-1])
        )
        ats[method] = check_runs(root, method, config, seeds, stages)
    files = {"rows": out / "rows.csv", "summary": out / "summary.csv", "figure": out / "rings.png"}
    rows: list[dict] = []
    for stage in stages:
        for method in methods:
            train = C.train_overrides(experiment, overrides, method, seeds, stage)
            cfg, config = configs.compose(train)
            if any(at < stage for at in ats[method].values()):
                say(f"training {method}, seeds {seed_spec(seeds)}, to {stage} iterations")
                run(cfg, root / method, train)
            for k in seeds:
                d = root / method / f"seed{k}"
                ats[method][k] = _at(d)
                snapshot = d / "checkpoints" / f"stage{stage}.pt"
                if ats[method][k] == stage:  # keep this stage's checkpoint
                    tmp = d / "checkpoints" / f".stage{stage}.{os.getpid()}.tmp"
                    shutil.copyfile(d / "checkpoints" / "last.pt", tmp)
                    os.replace(tmp, snapshot)
                say(f"analysing {method}, seed {k}, stage {stage}")
                stats = rollout_stats(_seed_config(config, k, stage), snapshot, episodes)
                keys = dict(zip(KEYS, (experiment, method, k, stage), strict=True))
                rows.append(keys | stats | curve_stats(d / "metrics.csv", stage))
        summary = summarise(rows)
        _write(files["rows"], rows)
        _write(files["summary"], summary)
        plot(summary, files["figure"])
    last = {r["method"]: {k: v for k, v in r.items() if SHOWN.fullmatch(k)} for r in summary}
    head = {"experiment": experiment, "methods": list(methods), "seeds": seed_spec(seeds)}
    head |= {"seed_set": seed_set, "stages": list(stages), "episodes": rows[0]["episodes"]}
    return head | {"root": str(root), **{k: str(v) for k, v in files.items()}, "last_stage": last}


def main(argv: list[str] | None = None) -> int:
    """The command line (``--help``); prints the summary as one JSON line. Bad input: one line
    naming the argument, exit 2."""
    parser = OneLineParser(
        prog=PROG,
        description="train methods in stages and measure what their rovers do on the rings",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"example:\n  {PROG} --seeds 1000-1004 --methods nn,dpp --stages 50,100,300,600",
    )
    for flag, default, about in (
        ("--seeds", "1000-1004", "first-last (1000-1004)"),
        ("--methods", "nn,dpp", f"comma-separated, of {METHODS} (nn,dpp)"),
        ("--stages", "50,100,300,600", "increasing iteration counts (50,100,300,600)"),
        ("--experiment", "concentric", "a conf/experiment option (concentric)"),
        ("--root", None, "the runs (multirun/rings/<experiment>)"),
        ("--out", None, "CSVs and figure (paper/results/rings/<experiment>)"),
    ):
        parser.add_argument(flag, default=default, help=about)
    parser.add_argument("--episodes", type=int, default=EPISODES, help=f"({EPISODES})")
    parser.add_argument("--reporting", action="store_true", help="allow seeds below 1000")
    parser.add_argument("overrides", nargs="*", help="further egr-train overrides")
    args = parser.parse_args(argv)
    matplotlib.use("Agg")
    try:
        opts = {k: getattr(args, k) for k in ("root", "out", "overrides", "episodes", "reporting")}
        opts["say"] = lambda line: print(f"{PROG}: {line}", file=sys.stderr, flush=True)
        stages = [int(x) if re.fullmatch(r"\s*\d+\s*", x) else x for x in args.stages.split(",")]
        seeds, methods = parse_seeds(args.seeds), args.methods.split(",")
        got = rings(args.experiment, methods, seeds, stages, **opts)
    except (ValueError, HydraException, OmegaConfBaseException, CheckpointError, OSError) as e:
        print(f"{PROG}: error: {one_line(e)}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps(to_json(got)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
