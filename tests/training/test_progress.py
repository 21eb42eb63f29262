"""The progress bar and the log share the console: a log line printed while the bar is drawn
goes above the bar (tqdm.write), never onto the bar's line."""

from __future__ import annotations

import io
import logging
import sys

from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.training.trainer import Trainer

TINY = [
    "experiment=none",
    "method=egr_sparse",
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "trainer.iterations=4",
    "trainer.batch_size=2",
    "trainer.checkpoint_every=1",  # a log line every iteration
    "trainer.posterior_maps=[]",
    "trainer.progress=true",
    "trainer.figures=false",
    "model.n_inducing=8",
    "model.fit_every=1",  # and a refit line
]


def terminal_lines(text: str) -> list[str]:
    """What a terminal shows of ``text``: a carriage return moves back to the line's start and
    what follows overwrites it; a newline ends the line."""
    lines, line, col = [], [], 0
    for ch in text:
        if ch == "\n":
            lines.append("".join(line).rstrip())
            line, col = [], 0
        elif ch == "\r":
            col = 0
        else:
            if col < len(line):
                line[col] = ch
            else:
                line.append(ch)
            col += 1
    return lines + ["".join(line).rstrip()]


def test_terminal_lines_overwrite_after_a_carriage_return():
    assert terminal_lines("abc\rX\n") == ["Xbc", ""]
    assert terminal_lines("bar 1/4\r       \rlog line\nbar 2/4") == ["log line", "bar 2/4"]


def test_log_lines_print_above_the_bar(tmp_path, monkeypatch):
    console = io.StringIO()  # stdout (the log's console handler) and stderr (the bar) in one
    monkeypatch.setattr(sys, "stdout", console)
    monkeypatch.setattr(sys, "stderr", console)
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("[%(levelname)s] - %(message)s"))
    root = logging.getLogger()
    monkeypatch.setattr(root, "level", logging.INFO)
    root.addHandler(handler)
    try:
        with initialize_config_module("egr_gp.conf", version_base="1.3"):
            config = OmegaConf.to_object(compose("config", overrides=TINY))
        Trainer(config, tmp_path).run()
    finally:
        root.removeHandler(handler)
    shown = terminal_lines(console.getvalue())
    logged = [line for line in shown if "[INFO] - " in line]
    assert sum("checkpoint" in line for line in logged) == 4, shown
    assert any("reward model refit" in line for line in logged), shown
    for line in logged:  # each log line alone on its line: no bar fragment before or after it
        assert line.startswith("[INFO] - ") and "it/s" not in line and "%|" not in line, line
    assert any("4/4" in line for line in shown), shown  # the bar is drawn, and finishes
