"""``model.block_bytes`` sets how many agents of the sparse GP's predictions share a kernel block:
a setting of speed alone. Training gives the golden rows with one agent a block as with all, and
a run resumes with it changed."""

from __future__ import annotations

import pytest
from golden import read_golden, run_case

from tiny import TINY, compose_overrides


@pytest.mark.parametrize("block_bytes", [1, 1 << 40])
def test_training_gives_the_golden_rows_whatever_the_block(block_bytes):
    rows = run_case("egr_sparse_needed", [f"model.block_bytes={block_bytes}"])
    assert rows == read_golden("egr_sparse_needed")


def test_a_run_resumes_with_block_bytes_changed(tmp_path):
    from egr_gp.training import cli

    sparse = [*TINY, "method=egr_sparse"]
    cli.run(compose_overrides([*sparse, "model.block_bytes=1"]), tmp_path)
    cli.run(compose_overrides([*sparse, "trainer.iterations=3", "resume=auto"]), tmp_path)
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2"]


def test_block_bytes_out_of_range_is_refused_by_name():
    from egr_gp.training.api import compose_config

    with pytest.raises(ValueError, match="model.block_bytes must be >= 1, got 0"):
        compose_config([*TINY, "method=egr_sparse", "model.block_bytes=0"])
