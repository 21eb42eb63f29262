"""egr-report's figure inputs: a garbage, empty, truncated, wrong-typed or inconsistent
eval_trajectory.pt or posterior_maps.pt is named and drawn from nowhere, never a traceback; a
non-finite evaluation of one seed is named and left out of its group's evaluation column."""

from __future__ import annotations

import csv
import pickle
from pathlib import Path

import pytest
import torch
import yaml

from egr_gp.report import cli as report_cli
from egr_gp.report import run_files


def _run(root: Path, name: str, seed: int, method: str = "egr_sparse") -> Path:
    d = root / "sw" / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(
        yaml.safe_dump([f"method={method}", f"trainer.seed={seed}"])
    )
    (d / "metrics.csv").write_text("iteration,objective_mean\n0,1.0\n1,1.5\n")
    return d


def _evaluation(objective: float = 1.25) -> dict:
    return {
        "trajectory": torch.rand(5, 3, 2) * 10,
        "pois": torch.rand(4, 2) * 10,
        "values": torch.ones(4),
        "radius": torch.full((4,), 3.0),
        "coupling": torch.full((4,), 2),
        "objective": objective,
    }


def _maps(grid: int = 6, std=None) -> dict:
    std = torch.rand(3, 2, grid, grid).half() if std is None else std
    return {
        "xs": torch.linspace(0, 30, grid),
        "ys": torch.linspace(0, 30, grid),
        "pois": torch.rand(4, 2),
        "values": torch.ones(4),
        "radius": torch.full((4,), 3.0),
        "snapshots": [{"iteration": 0, "mean": torch.zeros(3, 2, grid, grid), "std": std}],
    }


def _write(path: Path, content) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)


def _truncated(obj) -> bytes:
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()[: len(buf.getvalue()) // 2]


BAD_EVALUATIONS = {
    "garbage": b"\x00not a torch file at all",
    "empty": b"",
    "truncated": _truncated(_evaluation()),
    "a list": [1, 2, 3],
    "no trajectory": {k: v for k, v in _evaluation().items() if k != "trajectory"},
    "trajectory a string": {**_evaluation(), "trajectory": "xyz"},
    "trajectory of the wrong shape": {**_evaluation(), "trajectory": torch.rand(5, 3)},
    "values of another length": {**_evaluation(), "values": torch.ones(7)},
    "nan in the trajectory": {**_evaluation(), "trajectory": torch.full((5, 3, 2), float("nan"))},
    "a pickle": pickle.dumps({"trajectory": 1}),
}
BAD_MAPS = {
    "garbage": b"garbage",
    "empty": b"",
    "truncated": _truncated(_maps()),
    "no snapshots": {k: v for k, v in _maps().items() if k != "snapshots"},
    "5 grid points for 31 x 31 maps": {**_maps(31), "xs": torch.linspace(0, 30, 5)},
    "all nan": _maps(6, torch.full((3, 2, 6, 6), float("nan")).half()),
    "std a number": {**_maps(), "snapshots": [{"iteration": 0, "std": 3.0}]},
}


@pytest.mark.parametrize("case", sorted(BAD_EVALUATIONS))
def test_a_bad_evaluation_file_is_named_and_not_drawn(tmp_path, capsys, case):
    d = _run(tmp_path / "runs", "a", 0)
    _write(d / "eval_trajectory.pt", BAD_EVALUATIONS[case])
    with pytest.raises(run_files.RunFileError, match="eval_trajectory.pt"):
        run_files.read_evaluation(d)
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"skipped {d / 'eval_trajectory.pt'}" in err, err
    assert not (out / "sw" / "trajectories.png").exists()
    (row,) = csv.DictReader(open(out / "sw" / "final_scores.csv"))
    assert row["eval_mean"] in ("", "nan")


@pytest.mark.parametrize("case", sorted(BAD_MAPS))
def test_bad_posterior_maps_are_named_and_not_drawn(tmp_path, capsys, case):
    d = _run(tmp_path / "runs", "a", 0)
    _run(tmp_path / "runs", "b", 0, "dpp")  # two methods: the report draws each one's maps
    _write(d / "posterior_maps.pt", BAD_MAPS[case])
    with pytest.raises(run_files.RunFileError, match="posterior_maps.pt"):
        run_files.read_posterior_maps(d)
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    assert f"skipped {d / 'posterior_maps.pt'}" in capsys.readouterr().err
    assert not list((out / "sw").glob("posterior_std_*.png"))


def test_good_files_are_drawn_and_one_seeds_nan_evaluation_is_left_out(tmp_path, capsys):
    good = [_run(tmp_path / "runs", f"s{s}", s) for s in range(3)]
    _run(tmp_path / "runs", "dpp", 0, "dpp")
    for d, objective in zip(good, (1.0, 2.0, float("nan")), strict=True):
        _write(d / "eval_trajectory.pt", _evaluation(objective))
    _write(good[0] / "posterior_maps.pt", _maps())
    assert run_files.read_posterior_maps(good[0])["snapshots"][0]["iteration"] == 0
    out = tmp_path / "out"
    assert report_cli.main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"skipped {good[2] / 'eval_trajectory.pt'}: objective must be a finite" in err
    row = next(csv.DictReader(open(out / "sw" / "final_scores.csv")))
    assert row["seeds"] == "3" and float(row["eval_mean"]) == pytest.approx(1.5)  # 2 finite
    assert (out / "sw" / "trajectories.png").is_file()
    assert list((out / "sw").glob("posterior_std_*.png"))
