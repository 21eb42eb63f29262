"""The wheel is the toolkit: a wheel built from the checkout holds egr_gp (with its configs)
and nothing of the paper's reproduction (paper/: profiles, claims, its configs and results)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_wheel_holds_the_toolkit_and_no_paper_module(tmp_path):
    # built from a copy of the checkout (paper/ included): no build/ left by an earlier build
    # can add or hide a file
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns(
        "__pycache__", "*.egg-info", ".venv", ".git", "build", "multirun", "outputs"
    )
    shutil.copytree(ROOT, src, ignore=ignore)
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["-w", str(tmp_path), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = tmp_path.glob("egr_gp-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"egr_gp", next(t for t in tops if t.endswith(".dist-info"))}, tops
    assert "egr_gp/training/trainer.py" in names and "egr_gp/conf/config.yaml" in names
    paperish = ("claim", "calibrat", "credit_search", "rings", "reproduce", "profiles")
    assert not [n for n in names if any(p in n for p in paperish)]
    # the paper's worlds and variants are not toolkit configs
    assert not [n for n in names if "uniform_tight" in n or "/variant/" in n]
