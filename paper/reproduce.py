"""``python -m paper.reproduce``: run a reproduction profile (Hydra multiruns) and report it.

    python -m paper.reproduce --profile quick    # CI: every sweep at toy size, a few minutes
    python -m paper.reproduce --profile paper    # the paper's experiments, 10 seeds
    python -m paper.reproduce --profile paper --only uniform,concentric --launcher slurm

A profile (``paper/profiles/<name>.yaml``) lists sweeps; each sweep is a list of ``egr-train``
overrides and becomes one ``egr-train -m`` into ``<root>/<sweep>`` with
``trainer.seed=range(0, seeds)`` (``--first-seed`` shifts it: tune on 1000 and up, report 0 ..),
``resume=auto``, the profile's common overrides and the paper's configs on Hydra's search path
(:mod:`paper.configs`). A profile may start from another (``base``) and override its seeds,
common overrides and per-sweep overrides; overrides of the same key replace each other (the later
wins), so the quick profile shrinks the paper's sweeps without restating them. Rerunning after an
interruption continues each unfinished run from its checkpoint and leaves finished ones
untouched. A root belongs to one reproduction at a time (a second one into it is refused, exit
2), as each sweep directory and run directory belongs to one ``egr-train``. After the sweeps,
:mod:`paper.report` writes the figures, tables and claims.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from tqdm import tqdm

from egr_gp.training.rundir import DirectoryLock, LockedError
from paper.configs import SEARCHPATH

PROFILES = Path(__file__).resolve().parent / "profiles"

LAUNCHERS = ("local", "slurm")
# a sweep's name is a directory below --root: one plain component, no '..' (nor a Hydra sweep)
PLAIN_NAME = re.compile(r"(?!.*\.\.)[A-Za-z0-9_][A-Za-z0-9_.-]*")
EXAMPLES = """examples:
  python -m paper.reproduce                        # the quick profile: every sweep at toy size
  python -m paper.reproduce --profile paper        # 10 seeds of everything
  python -m paper.reproduce --profile paper --only uniform,concentric
  python -m paper.reproduce --profile paper --launcher slurm   # each run a SLURM job (submitit)
  python -m paper.reproduce --profile paper --dry-run          # print the egr-train -m commands
  python -m paper.reproduce --profile paper --only uniform_tight --first-seed 1000  # tuning seeds
  python -m paper.reproduce --profile my_profile.yaml --root multirun/mine --results results/mine

Rerunning continues unfinished runs from their checkpoints. Progress (runs done / total and an
ETA, per sweep and overall) is shown on stderr; each sweep's output goes to <root>/<sweep>.log.
"""


def load_profile(name_or_path: str) -> dict[str, Any]:
    """The profile as ``{"seeds", "n_jobs", "sweeps": {name: {"seeds", "overrides"}}}`` with
    ``base`` profiles resolved and every sweep's overrides merged (common ones first)."""
    raw = _read_profile(name_or_path)
    _check_shape(raw, name_or_path)
    if "base" in raw:
        base = load_profile(raw["base"])
        seeds = raw.get("seeds", base["seeds"])
        n_jobs = raw.get("n_jobs", base["n_jobs"])
        extra = list(raw.get("overrides", []))
        per = raw.get("sweep_overrides", {}) or {}
        unknown = set(per) - set(base["sweeps"])
        if unknown:
            raise ValueError(f"sweep_overrides names unknown sweeps {sorted(unknown)}")
        sweeps = {
            name: {
                # a base sweep with its own seeds keeps its ratio to the base's seeds, capped
                "seeds": min(sweep["seeds"], seeds) if "seeds" in raw else sweep["seeds"],
                "overrides": merge_overrides(sweep["overrides"], extra, per.get(name, [])),
                **({"group": sweep["group"]} if "group" in sweep else {}),
            }
            for name, sweep in base["sweeps"].items()
        }
        return {"seeds": seeds, "n_jobs": n_jobs, "sweeps": sweeps}
    for key in ("seeds", "sweeps"):
        if key not in raw:
            raise ValueError(f"profile {name_or_path!r} must define {key!r}")
    seeds, common = int(raw["seeds"]), list(raw.get("overrides", []))
    if seeds < 1:
        raise ValueError(f"profile seeds must be >= 1, got {seeds}")
    sweeps = {}
    for name, sweep in raw["sweeps"].items():
        sweeps[name] = {
            "seeds": int(sweep.get("seeds", seeds)),
            "overrides": merge_overrides(common, sweep.get("overrides", [])),
            **({"group": sweep["group"]} if sweep.get("group", name) != name else {}),
        }
    return {"seeds": seeds, "n_jobs": int(raw.get("n_jobs", 2)), "sweeps": sweeps}


def _check_shape(raw: Any, name: str) -> None:
    """A ValueError naming what is malformed in a profile's YAML."""

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise ValueError(f"profile {name!r}: {what}")

    need(isinstance(raw, dict), f"must be a mapping, got {type(raw).__name__}")
    unknown = sorted(set(map(str, raw)) - set(PROFILE_KEYS))
    need(not unknown, f"unknown keys {unknown}; a profile has {', '.join(PROFILE_KEYS)}")
    for key in ("seeds", "n_jobs"):
        if key in raw:
            v = raw[key]
            ok = isinstance(v, int) and not isinstance(v, bool) and v >= 1
            need(ok, f"{key} must be an integer >= 1, got {v!r}")
    for key in ("overrides",):
        need(isinstance(raw.get(key, []), list), f"{key} must be a list of key=value strings")
    if "sweeps" in raw:
        sweeps = raw["sweeps"]
        need(isinstance(sweeps, dict) and sweeps, "sweeps must be a mapping of sweep names")
        for sweep_name, sweep in sweeps.items():
            need(
                isinstance(sweep_name, str) and PLAIN_NAME.fullmatch(sweep_name) is not None,
                f"sweep name {sweep_name!r} is not plain: names must be letters, digits, '_', "
                "'-' and '.' (not empty, no path separator, no '..'), since each sweep writes "
                "into <root>/<name>",
            )
            need(isinstance(sweep, dict), f"sweep {sweep_name!r} must be a mapping")
            unknown = sorted(set(map(str, sweep)) - set(SWEEP_KEYS))
            need(
                not unknown,
                f"sweep {sweep_name!r}: unknown keys {unknown}; a sweep has "
                f"{', '.join(SWEEP_KEYS)}",
            )
            need(
                isinstance(sweep.get("overrides", []), list),
                f"sweep {sweep_name!r}: overrides must be a list",
            )
            if "group" in sweep:
                g = sweep["group"]
                need(
                    isinstance(g, str) and PLAIN_NAME.fullmatch(g) is not None,
                    f"sweep {sweep_name!r}: group {g!r} is not a plain name",
                )
            if "seeds" in sweep:
                v = sweep["seeds"]
                ok = isinstance(v, int) and not isinstance(v, bool) and v >= 1
                need(ok, f"sweep {sweep_name!r}: seeds must be an integer >= 1, got {v!r}")
        for sweep_name, sweep in sweeps.items():
            g = sweep.get("group", sweep_name)
            need(
                g in sweeps and sweeps[g].get("group", g) == g,
                f"sweep {sweep_name!r}: group {g!r} must name another sweep of the profile "
                "that is not itself a part",
            )
    if "sweep_overrides" in raw:
        per = raw["sweep_overrides"] or {}
        need(isinstance(per, dict), "sweep_overrides must be a mapping")
        for k, v in per.items():
            need(isinstance(v, list), f"sweep_overrides[{k!r}] must be a list")
    lists = [("overrides", raw.get("overrides"))]
    lists += [
        (f"sweep {n!r}", (w or {}).get("overrides")) for n, w in (raw.get("sweeps") or {}).items()
    ]
    lists += [(f"sweep_overrides[{n!r}]", v) for n, v in (raw.get("sweep_overrides") or {}).items()]
    for where, overrides in lists:
        for item in overrides if isinstance(overrides, list) else []:
            key = str(item).split("=", 1)[0].lstrip("+~")
            need(
                key not in PLACED_BY_THE_REPRODUCTION,
                f"{where}: {item!r} sets where runs go; every sweep's runs go to "
                "<root>/<sweep> (choose the root with --root)",
            )


MAX_PROFILE_BYTES = 2**20  # the shipped profiles are a few kB
PROFILE_KEYS = ("base", "seeds", "n_jobs", "overrides", "sweeps", "sweep_overrides")
SWEEP_KEYS = ("overrides", "seeds", "group")
# Hydra settings that would move a sweep's runs away from <root>/<sweep>
PLACED_BY_THE_REPRODUCTION = ("hydra.sweep.dir", "hydra.sweep.subdir", "hydra.run.dir")


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (YAML keeps the last)."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            line = key_node.start_mark.line + 1
            raise ValueError(f"{key!r} is given twice (line {line}); each key once")
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass


def merge_overrides(*lists: list[str]) -> list[str]:
    """Concatenate override lists; a later ``key=value`` replaces an earlier one of that key."""
    merged: dict[str, str] = {}
    for overrides in lists:
        for item in overrides:
            if not isinstance(item, str) or "=" not in item:
                raise ValueError(
                    f"overrides must be 'key=value' strings (quote values with commas in YAML), "
                    f"got {item!r}"
                )
            key = item.split("=", 1)[0].lstrip("+~")
            merged.pop(key, None)
            merged[key] = item
    return list(merged.values())


def sweep_dir(root: Path, name: str, sweep: dict[str, Any]) -> Path:
    """Where a sweep's runs go: ``<root>/<name>``, or ``<root>/<group>/<name>`` for a sweep with
    a ``group`` (part of another sweep's grid, run and timed on its own: egr-report files a run
    under the first directory below the root, so the group's parts are reported as one sweep)."""
    group = sweep.get("group")
    return root / name if group in (None, name) else root / group / name


def sweep_command(
    root: Path, name: str, sweep: dict[str, Any], n_jobs: int, launcher: str = "local"
) -> list[str]:
    """The ``egr-train -m`` command line of one sweep: its seeds as batches of the seed axis
    (``sweep["seed_batch"]`` seeds per job, default all of them: ``trainer.seed`` the batch's
    first seed, ``trainer.seed_batch`` its size), or one job per seed with a batch of 1."""
    first, seeds = sweep.get("first_seed", 0), sweep["seeds"]
    batch = min(sweep.get("seed_batch") or seeds, seeds)
    if seeds % batch:
        raise ValueError(f"sweep {name}: --seed-batch {batch} must divide its {seeds} seeds")
    if batch == 1:
        seed_args = [f"trainer.seed=range({first},{first + seeds})"]
    else:
        starts = ",".join(str(k) for k in range(first, first + seeds, batch))
        seed_args = [f"trainer.seed={starts}", f"trainer.seed_batch={batch}"]
    return [
        sys.executable,
        "-m",
        "egr_gp.training.cli",
        "-m",
        f"hydra/launcher={launcher}",
        *([f"hydra.launcher.n_jobs={n_jobs}"] if launcher == "local" else []),
        f"hydra.sweep.dir={sweep_dir(root, name, sweep)}",
        SEARCHPATH,
        *sweep["overrides"],
        *seed_args,
        "resume=auto",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m paper.reproduce",
        description=__doc__.split("\n")[0],
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--profile", default="quick", help="quick, paper, or a profile YAML path")
    parser.add_argument("--root", help="where the sweeps go (default multirun/reproduce/<profile>)")
    parser.add_argument(
        "--results",
        help="where the report goes (default paper/results for the paper profile, else "
        "results/<profile>)",
    )
    parser.add_argument("--only", help="comma-separated sweep names to run (default: all)")
    parser.add_argument("--launcher", default="local", choices=LAUNCHERS)
    parser.add_argument("--n-jobs", type=int, help="joblib workers (default: the profile's)")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="seeds first_seed .. first_seed + seeds - 1 (default 0: the reported seeds; tune "
        "on 1000 and up)",
    )
    parser.add_argument(
        "--seed-batch",
        type=int,
        help="seeds per process (the seed axis, trainer.seed_batch; default: all of a sweep's "
        "seeds in one; 1: one process per seed)",
    )
    parser.add_argument("--no-report", action="store_true", help="run the sweeps only")
    parser.add_argument("--dry-run", action="store_true", help="print the commands only")
    args = parser.parse_args(argv)
    if args.n_jobs is not None and args.n_jobs < 1:
        print(f"reproduce: error: --n-jobs must be >= 1, got {args.n_jobs}", file=sys.stderr)
        return 2
    try:
        profile = load_profile(args.profile)
    except (ValueError, FileNotFoundError, yaml.YAMLError) as e:
        first = (str(e).strip().splitlines() or [""])[0]
        print(f"reproduce: error: profile {args.profile}: {first}", file=sys.stderr)
        return 2
    label = Path(args.profile).stem
    if args.first_seed:  # tuning seeds never share a directory or a report with reported ones
        label = f"{label}_seeds{args.first_seed}"
    root = Path(args.root or f"multirun/reproduce/{label}").resolve()
    names = list(profile["sweeps"])
    if args.only is not None:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in profile["sweeps"]]
        if unknown or not names:
            what = f"unknown sweeps {unknown}" if unknown else "no sweep"
            print(
                f"reproduce: error: --only names {what}; sweeps of profile "
                f"{args.profile}: {', '.join(profile['sweeps'])}",
                file=sys.stderr,
            )
            return 2
    if args.first_seed < 0:
        print(
            f"reproduce: error: --first-seed must be >= 0, got {args.first_seed}",
            file=sys.stderr,
        )
        return 2
    if args.seed_batch is not None and args.seed_batch < 1:
        print(
            f"reproduce: error: --seed-batch must be >= 1, got {args.seed_batch}",
            file=sys.stderr,
        )
        return 2
    for name, sweep in profile["sweeps"].items():
        sweep["first_seed"] = args.first_seed
        sweep["seed_batch"] = args.seed_batch
        if args.seed_batch and sweep["seeds"] % min(args.seed_batch, sweep["seeds"]):
            print(
                f"reproduce: error: --seed-batch {args.seed_batch} must divide the "
                f"{sweep['seeds']} seeds of sweep {name}",
                file=sys.stderr,
            )
            return 2
    n_jobs = args.n_jobs if args.n_jobs is not None else profile["n_jobs"]
    if args.dry_run:
        return _run_sweeps(args, profile, root, names, label, n_jobs)
    try:  # one reproduction per root: its logs, timings and sweeps are this process's
        lock = DirectoryLock(root, "reproduction root").acquire()
    except LockedError as e:
        print(f"reproduce: error: {e}", file=sys.stderr)
        return 2
    try:
        return _run_sweeps(args, profile, root, names, label, n_jobs)
    finally:
        lock.release()


def _run_sweeps(args, profile, root: Path, names: list[str], label: str, n_jobs: int) -> int:
    """Run the sweeps ``names`` into ``root`` one after the other, then the report."""
    began = time.perf_counter()
    timing_path = root / "timings.json"
    timings = json.loads(timing_path.read_text()) if timing_path.exists() else {}
    totals = {name: sweep_size(profile["sweeps"][name]) for name in names}
    # each sweep's runs finished before this invocation (sweep directories do not overlap)
    found = {n: finished_runs(sweep_dir(root, n, profile["sweeps"][n])) for n in names}
    already = sum(found.values())
    overall = _bar(sum(totals.values()), "all sweeps", 0, already, disable=args.dry_run)
    for name in names:
        cmd = sweep_command(root, name, profile["sweeps"][name], n_jobs, args.launcher)
        print(f"[reproduce] {name}: {' '.join(cmd[3:])}", flush=True)
        if args.dry_run:
            continue
        start = time.perf_counter()
        log = root / f"{name}.log"
        with open(log, "w") as f:
            proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
            rc = _follow(
                proc, sweep_dir(root, name, profile["sweeps"][name]), totals[name], name, overall
            )
        wall = time.perf_counter() - start
        if rc == 0 and found[name] == totals[name] and name in timings:
            # every run was finished before: keep the time of the invocation that ran them
            print(f"[reproduce] {name}: every run was finished; its time is kept", flush=True)
        else:
            timings[name] = {
                "wall_s": round(wall, 1),
                "returncode": rc,
                "command": f"python -m paper.reproduce --profile {args.profile} --only {name}",
                "date": time.strftime("%Y-%m-%d"),
                "workers": n_jobs if args.launcher == "local" else None,
                "runs": totals[name],
                # > 0: a resumed part, whose wall_s is this invocation's share only
                "runs_already_finished": found[name],
            }
        timing_path.write_text(json.dumps(timings, indent=2))
        print(f"[reproduce] {name}: {wall:.0f} s, exit {rc} (log {log})", flush=True)
        if rc != 0:
            overall.close()
            print(f"reproduce: error: sweep {name} failed; see {log}", file=sys.stderr)
            return 1
    overall.close()
    if args.dry_run:
        return 0
    rc = 0
    results = Path(args.results or default_results(label))
    if not args.no_report:
        from paper import report

        rc = report.main([str(root), "--out", str(results)])
    # the invocation's own wall time, sweeps and report, beside the parts' (the runs it found
    # finished were not rerun: a full run of the profile has none)
    command = ["python -m paper.reproduce", f"--profile {args.profile}"]
    if args.only is not None:
        command.append(f"--only {','.join(names)}")
    command += [f"--n-jobs {n_jobs}", *(["--no-report"] if args.no_report else [])]
    timings["_total"] = {
        "wall_s": round(time.perf_counter() - began, 1),
        "command": " ".join(command),
        "date": time.strftime("%Y-%m-%d"),
        "workers": n_jobs if args.launcher == "local" else None,
        "sweeps": names,
        "runs": sum(totals.values()),
        "runs_already_finished": already,
        "report_returncode": None if args.no_report else rc,
    }
    timing_path.write_text(json.dumps(timings, indent=2))
    if not args.no_report and results.is_dir():
        (results / "timings.json").write_text(json.dumps(timings, indent=2))
    return rc


def default_results(label: str) -> str:
    """Where a profile's report goes by default: ``paper/results`` for the paper profile (the
    committed results), ``results/<label>`` (not committed) for any other."""
    return str(PROFILES.parent / "results") if label == "paper" else f"results/{label}"


def sweep_size(sweep: dict[str, Any]) -> int:
    """Runs in a sweep: the product of the lengths of its comma-separated override values (Hydra's
    sweep syntax, commas outside brackets) times its seeds."""
    size = sweep["seeds"]
    for item in sweep["overrides"]:
        value = item.split("=", 1)[1]
        depth, commas = 0, 0
        for ch in value:
            depth += ch in "[({"
            depth -= ch in "])}"
            commas += ch == "," and depth == 0
        size *= commas + 1
    return size


def finished_runs(sweep_dir: Path) -> int:
    """Runs of a sweep that have finished (a run writes eval_trajectory.pt last)."""
    if not sweep_dir.exists():
        return 0
    return sum(1 for _ in sweep_dir.glob("*/eval_trajectory.pt")) + sum(
        1
        for _ in sweep_dir.glob("*/seed*/eval_trajectory.pt")  # the seed axis's runs
    )


def _bar(total: int, desc: str, position: int, initial: int = 0, disable: bool = False) -> tqdm:
    return tqdm(
        disable=disable,
        total=total,
        initial=initial,
        desc=desc,
        position=position,
        unit="run",
        leave=position == 0,
        dynamic_ncols=True,
        mininterval=1 if sys.stderr.isatty() else 30,
    )


def _follow(proc: subprocess.Popen, sweep_dir: Path, total: int, name: str, overall: tqdm) -> int:
    """Wait for a sweep's process, showing runs done / total and an ETA for the sweep and for
    everything (tqdm on stderr) while the sweep's own output goes to its log file."""
    done = finished_runs(sweep_dir)
    bar = _bar(total, name, 1, done)
    while proc.poll() is None:
        time.sleep(POLL_SECONDS)
        now = finished_runs(sweep_dir)
        if now > done:
            bar.update(now - done)
            overall.update(now - done)
            done = now
    now = finished_runs(sweep_dir)
    bar.update(max(now - done, 0))
    overall.update(max(now - done, 0))
    bar.close()
    return proc.returncode


POLL_SECONDS = 2.0


def _read_profile(name_or_path: str) -> dict[str, Any]:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        if path.stat().st_size > MAX_PROFILE_BYTES:  # checked before YAML parses it
            raise ValueError(
                f"{path.stat().st_size} bytes, more than a profile's {MAX_PROFILE_BYTES}"
            )
        try:
            return _load_yaml(path.read_text())
        except yaml.YAMLError as e:
            raise ValueError(f"not valid YAML ({type(e).__name__})") from None
    available = sorted(p.stem for p in PROFILES.glob("*.yaml"))
    if name_or_path not in available:
        raise ValueError(f"profile must be one of {available} or a YAML path, got {name_or_path!r}")
    return _load_yaml((PROFILES / f"{name_or_path}.yaml").read_text())


if __name__ == "__main__":
    sys.exit(main())
