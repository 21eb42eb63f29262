"""The reproduction's commands end their --help in runnable examples."""

from __future__ import annotations

import pytest

from paper import report as paper_report
from paper import reproduce


@pytest.mark.parametrize(
    "main, command",
    [(reproduce.main, "python -m paper.reproduce"), (paper_report.main, "python -m paper.report")],
)
def test_reproduce_and_report_help_show_examples(main, command, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    examples = text[text.index("examples:") :]
    assert examples.count(command) >= 2, examples
