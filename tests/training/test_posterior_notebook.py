"""The posterior-variance notebook, executed as a user would (the inline backend, not Agg): every
cell runs (its own asserts included) and the figures are in the executed notebook. pytest's
nbmake run skips this notebook (pyproject addopts) so that it is executed once."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "posterior_variance.ipynb"


@pytest.mark.slow
def test_the_executed_notebook_shows_its_figures(tmp_path, monkeypatch):
    # ipykernel picks matplotlib's inline backend unless MPLBACKEND says otherwise (CI sets Agg)
    monkeypatch.delenv("MPLBACKEND", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    images = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    ]
    assert len(images) >= 8, [json.dumps(c.get("outputs", []))[:200] for c in nb.cells]
    text = "".join(
        out.get("text", "") for cell in nb.cells if cell.cell_type == "code" for out in cell.outputs
    )
    assert "peak at" in text  # the optimize_acqf section ran
    assert "diag_grad_cosine" in text and "mean over training" in text  # the diagnostics ran
    assert "RMSE of" in text and "last iteration" in text  # the team model's section ran
