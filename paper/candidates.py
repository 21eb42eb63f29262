"""What the paper's search commands share (``paper.calibrate``, ``paper.calibrate_coupling``,
``paper.credit_search``, ``paper.rings``): their candidate tables (read, written whole through a
rename, cells formatted once), the finished runs of a seed range, and a command line whose
errors are one line (exit 2) and whose result is one JSON line.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from egr_gp.report.runs import scan_runs
from paper.calibration import one_line, parse_seeds

# a candidate's (or an experiment's) name: one plain path component
PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def seed_spec(seeds: range) -> str:
    """``first-last``: how a seed range is written in tables and messages."""
    return f"{seeds[0]}-{seeds[-1]}"


def read_rows(
    path: Path, columns: tuple[str, ...], error: type[Exception] = ValueError
) -> list[dict]:
    """The rows of the table at ``path`` (none if it does not exist); ``error`` when its header
    is not ``columns``."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        if tuple(reader.fieldnames or ()) != columns:
            raise error(
                f"--table {path} has other columns than this tool's table; give another --table"
            )
    return rows


def write_table(path: Path, columns, rows) -> None:
    """Write a whole table (header ``columns``) through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def cell(value) -> str:
    """A table cell: booleans as pass / fail, floats to 6 significant digits."""
    if isinstance(value, bool):
        return "pass" if value else "fail"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def seed_runs(out_dir: Path, seeds: range, error: type[Exception]) -> list:
    """The finished runs of ``seeds`` under ``out_dir`` (the seed axis's ``seed<k>``), in seed
    order; ``error`` names the first seed without a usable run."""
    runs, skipped = scan_runs(out_dir)
    by_seed = {r.seed: r for r in runs if r.path.name == f"seed{r.seed}"}
    missing = [s for s in seeds if s not in by_seed]
    if missing:
        why = "; ".join(f"{s.path}: {s.reason}" for s in skipped[:1])
        raise error(
            f"no usable run of seed {missing[0]} under {out_dir}" + (f" ({why})" if why else "")
        )
    return [by_seed[s] for s in seeds]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line naming the argument, exit 2."""

    def error(self, message):  # one line, exit 2 (argparse prints its usage block too)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def to_json(value):
    """``value`` with non-finite floats as null (JSON has no nan), keys as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    return value


def candidate_arguments(
    parser: argparse.ArgumentParser, *, root: str, table: str, iterations: str, overrides: str
) -> None:
    """The arguments every calibration command takes: --seeds, --name, --root, --table,
    --iterations, --reporting, --replace and the overrides (their help: where each goes)."""
    parser.add_argument("--seeds", default="1000-1009", help="first-last (default 1000-1009)")
    parser.add_argument("--name", required=True, help="the candidate's name (plain)")
    parser.add_argument("--root", help=root)
    parser.add_argument("--table", help=table)
    parser.add_argument("--iterations", type=int, help=iterations)
    parser.add_argument("--reporting", action="store_true", help="allow seeds below 1000")
    parser.add_argument("--replace", action="store_true", help="replace the candidate's row")
    parser.add_argument("overrides", nargs="*", help=overrides)


def candidate_options(args: argparse.Namespace, prog: str) -> dict[str, Any]:
    """The keyword arguments :func:`candidate_arguments` parsed, for the command's function:
    ``seeds`` (a range), ``root``, ``table``, ``iterations``, ``reporting``, ``replace`` and
    ``say`` (progress lines on stderr, prefixed with ``prog``)."""
    return {
        "seeds": parse_seeds(args.seeds),
        "root": args.root,
        "table": args.table,
        "iterations": args.iterations,
        "reporting": args.reporting,
        "replace": args.replace,
        "say": lambda line: print(f"{prog}: {line}", file=sys.stderr, flush=True),
    }


def print_row(prog: str, compute: Callable[[], dict[str, Any]]) -> int:
    """Run ``compute`` and print its row as one JSON line (exit 0); a bad input, config,
    checkpoint or file is one line naming it on stderr, exit 2."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from egr_gp.training.checkpoint import CheckpointError

    try:
        row = compute()
    except (ValueError, HydraException, OmegaConfBaseException, CheckpointError, OSError) as e:
        print(f"{prog}: error: {one_line(e)}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json_line(row))
    return 0


def json_line(row: dict[str, Any]) -> str:
    import json

    return json.dumps(to_json(row))
