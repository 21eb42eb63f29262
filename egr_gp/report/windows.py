"""``python -m egr_gp.report.windows``: a sweep's metrics in windows of training iterations.

How the diagnostics move over training: for each method (and
facet) of the sweeps found under the roots, each column's mean over the iterations of each
window per seed (blanks left out), then the mean over seeds with its 95 % t interval (seeds whose
window is all blank are left out, and the count says so). Prints one markdown table, or writes a
CSV with ``--csv``.

    python -m egr_gp.report.windows multirun/reproduce/paper --windows 0-29,135-164,270-299
"""

from __future__ import annotations

import argparse
import csv
import math
import sys

import numpy as np

from egr_gp.report.runs import (
    METHOD_LABELS,
    Run,
    check_one_run_per_seed,
    facet_label,
    group_runs,
    label,
    scan_roots,
)
from egr_gp.report.stats import mean_ci
from egr_gp.training import metrics as M

PROG = "python -m egr_gp.report.windows"
EXAMPLES = f"""examples:
  {PROG} multirun/reproduce/paper                 # the default windows of a 300-iteration run
  {PROG} multirun/mine --windows 0-9,90-99        # first and last ten of 100 iterations
  {PROG} multirun/mine --columns diag_grad_cosine --csv windows.csv
"""
COLUMNS = (
    M.DIAG_GRAD_COSINE,
    M.DIAG_REWARD_SPEARMAN,
    M.DIAG_GMINUS_RMSE,
    M.DIAG_GMINUS_RMSE_TRIVIAL,
    M.DIAG_PARTNERS_AGREE,
)
FIELDS = ["sweep", "facet", "method", "column", "window", "mean", "lo", "hi", "seeds"]


def parse_windows(spec: str) -> list[tuple[int, int]]:
    """``"0-29,135-164"`` -> ``[(0, 29), (135, 164)]`` (inclusive), or a ValueError naming the
    bad item."""
    out = []
    for item in spec.split(","):
        lo, sep, hi = item.strip().partition("-")
        try:
            a, b = int(lo), int(hi)
        except ValueError:
            a = b = -1
        if not sep or a < 0 or b < a:
            raise ValueError(
                f"--windows: {item.strip()!r} must be first-last with 0 <= first <= last"
            )
        out.append((a, b))
    return out


def seed_window_mean(run: Run, column: str, window: tuple[int, int]) -> float:
    """The mean of ``column`` over the run's iterations in ``window`` (inclusive), blanks left
    out; nan when none (or the run lacks the column)."""
    if column not in run.metrics:
        return math.nan
    it = run.metrics[M.ITERATION]
    values = run.metrics[column][(it >= window[0]) & (it <= window[1])]
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else math.nan


def window_rows(
    runs: list[Run], columns: tuple[str, ...], windows: list[tuple[int, int]]
) -> list[dict]:
    """Rows of :data:`FIELDS`: per sweep, facet, method, column and window (a ValueError
    naming both directories when a group holds two runs of one seed)."""
    by_sweep: dict[str, list[Run]] = {}
    for r in runs:
        by_sweep.setdefault(r.sweep, []).append(r)
    rows = []
    for sweep, sruns in sorted(by_sweep.items()):
        grouped = group_runs(sruns)
        check_one_run_per_seed(grouped, sweep)
        for facet, groups in grouped.items():
            for group, gruns in groups.items():
                # a sweep of one method names no group: name its method
                method = gruns[0].method
                name = label(group) if group else METHOD_LABELS.get(method, method)
                for column in columns:
                    for w in windows:
                        per_seed = np.array([seed_window_mean(r, column, w) for r in gruns])
                        per_seed = per_seed[np.isfinite(per_seed)]
                        m, lo, hi = mean_ci(per_seed) if per_seed.size else (math.nan,) * 3
                        rows.append(
                            {
                                "sweep": sweep,
                                "facet": facet_label(facet),
                                "method": name,
                                "column": column,
                                "window": f"{w[0]}-{w[1]}",
                                "mean": m,
                                "lo": lo,
                                "hi": hi,
                                "seeds": f"{per_seed.size}/{len(gruns)}",
                            }
                        )
    return rows


def markdown(rows: list[dict], windows: list[tuple[int, int]]) -> str:
    """One line per sweep, facet, method and column: the windows' means ``a / b / c``."""
    spans = [f"{a}-{b}" for a, b in windows]
    lines = [
        f"| sweep | facet | method | column | {' / '.join(spans)} | seeds |",
        "|---|---|---|---|---|---|",
    ]
    keyed: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        keyed.setdefault((r["sweep"], r["facet"], r["method"], r["column"]), {})[r["window"]] = r
    for (sweep, facet, method, column), by_w in keyed.items():
        means = " / ".join(f"{by_w[s]['mean']:.2f}" for s in spans)
        seeds = ", ".join(sorted({by_w[s]["seeds"] for s in spans}))
        lines.append(f"| {sweep} | {facet or '-'} | {method} | {column} | {means} | {seeds} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("roots", nargs="+", help="sweep directories (egr-train -m outputs)")
    parser.add_argument("--windows", default="0-29,135-164,270-299", help="first-last,...")
    parser.add_argument(
        "--columns", help=f"metrics.csv columns (default: those of {','.join(COLUMNS)} present)"
    )
    parser.add_argument("--csv", help="write the rows here instead of printing a table")
    args = parser.parse_args(argv)
    try:
        windows = parse_windows(args.windows)
    except ValueError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    runs, skipped = scan_roots(args.roots)
    for s in skipped:
        print(f"{PROG}: skipped {s.path}: {s.reason}", file=sys.stderr)
    if not runs:
        print(f"{PROG}: error: no finished runs under {args.roots}", file=sys.stderr)
        return 2
    known = set().union(*(r.metrics for r in runs))
    if args.columns is None:  # the diagnostics these runs have
        columns = tuple(c for c in COLUMNS if c in known)
    else:
        columns = tuple(c.strip() for c in args.columns.split(",") if c.strip())
    unknown = [c for c in columns if c not in known]
    if unknown or not columns:
        print(
            f"{PROG}: error: --columns {unknown or '(none)'} are not columns of these runs' "
            f"metrics.csv (they have: {', '.join(sorted(known))})",
            file=sys.stderr,
        )
        return 2
    last = min(int(r.metrics[M.ITERATION].max()) for r in runs)
    if any(a > last for a, _ in windows):
        print(
            f"{PROG}: warning: a window starts after iteration {last}, the last of some runs",
            file=sys.stderr,
        )
    try:
        rows = window_rows(runs, columns, windows)
    except ValueError as err:  # two runs of one seed in a group
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    if not args.csv:
        print(markdown(rows, windows))
        return 0
    try:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=FIELDS)
            writer.writeheader()
            writer.writerows(rows)
    except OSError as err:
        print(f"{PROG}: error: --csv {args.csv}: {err.strerror}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
