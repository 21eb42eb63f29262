"""Every command's --help ends in runnable examples."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from egr_gp.report import cli as report_cli
from egr_gp.report import windows


@pytest.mark.parametrize(
    "main, command",
    [(report_cli.main, "egr-report"), (windows.main, "python -m egr_gp.report.windows")],
)
def test_report_help_shows_examples(main, command, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    examples = text[text.index("examples:") :]
    assert examples.count(command) >= 2, examples


@pytest.mark.slow
def test_train_help_lists_what_a_user_sets_and_no_internals():
    out = subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    conf = Path(__file__).resolve().parents[2] / "conf"
    for group in ("method", "experiment"):  # every shipped option, by name, on a line of its own
        for option in sorted(p.stem for p in (conf / group).glob("*.yaml")):
            assert re.search(rf"^\s+{option}\s", text, re.M), (group, option)
    for preset in ("env=uniform|concentric|file", "hydra/launcher=local|slurm"):
        assert preset in text, preset
    # the stored schemas, a data file's folder and the retired selectors are not shown
    assert "_schema" not in text and "layout_files" not in text
    examples = text[text.lower().index("== examples") :]
    assert examples.count("egr-train") >= 3, examples
    assert "method=" in examples and "reward=" not in examples and " model=" not in examples
