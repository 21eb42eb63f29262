"""Every command's --help ends in runnable examples."""

from __future__ import annotations

import subprocess
import sys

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
def test_train_help_lists_groups_and_examples():
    out = subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    for group in ("experiment", "method"):
        assert group in out.stdout, group
    examples = out.stdout[out.stdout.lower().index("examples") :]
    assert examples.count("egr-train") >= 3, examples
