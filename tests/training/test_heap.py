"""``trainer.keep_heap``: glibc's thresholds fixed so that large temporaries come from the heap and
stay there (what the allocator does, read back from ``mallinfo2``), the trainer applying it only
when asked, nothing outside glibc, and the same training to the bit either way."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from egr_gp.training import heap
from egr_gp.training import trainer as trainer_module
from egr_gp.training.api import compose_config

from tiny import TINY, compose_overrides

GLIBC = heap._mallopt() is not None
HERE = Path(__file__).resolve().parent

# a fresh interpreter (glibc's own adaptive thresholds), which allocates and frees a 48 MiB
# tensor: above glibc's largest adaptive mmap threshold (32 MiB), below keep_heap's 64 MiB
PROBE = """
import ctypes, json, sys, torch
from egr_gp.training import heap

class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
applied = heap.keep_heap() if sys.argv[1] == "keep" else None
before = libc.mallinfo2()
x = torch.empty(48 << 20, dtype=torch.uint8)
during = libc.mallinfo2()
del x
after = libc.mallinfo2()
print(json.dumps({"applied": applied, "mapped": during.hblkhd - before.hblkhd,
                  "free_after": after.fordblks}))
"""


def _probe(mode: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout)


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt")
def test_keep_heap_serves_large_blocks_from_the_heap_and_keeps_them_after_free():
    default, kept = _probe("default"), _probe("keep")
    assert default["mapped"] >= 48 << 20  # glibc maps it afresh (and unmaps it on free)
    assert default["free_after"] < 48 << 20
    assert kept["applied"] is True
    assert kept["mapped"] == 0  # from the heap
    assert kept["free_after"] >= 48 << 20  # and kept there for the next block


def test_keep_heap_does_nothing_outside_glibc(monkeypatch):
    monkeypatch.setattr(heap, "_mallopt", lambda: None)
    assert heap.keep_heap() is False


@pytest.mark.parametrize("keep", [True, False])
def test_the_trainer_fixes_the_heap_only_when_asked(tmp_path, monkeypatch, keep):
    calls = []
    monkeypatch.setattr(trainer_module, "keep_heap", lambda: calls.append(True) or True)
    trainer_module.Trainer(compose_config([*TINY, f"trainer.keep_heap={keep}"]), tmp_path)
    assert calls == ([True] if keep else [])


def test_a_run_resumes_with_keep_heap_changed(tmp_path):
    """A bookkeeping setting: a checkpoint made without it continues with it."""
    from egr_gp.training import cli

    cli.run(compose_overrides([*TINY, "trainer.keep_heap=false"]), tmp_path)
    cli.run(compose_overrides([*TINY, "trainer.iterations=3", "resume=auto"]), tmp_path)
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2"]


def test_a_fresh_process_without_keep_heap_trains_the_golden_rows():
    """The golden rows (tests/training/test_golden_metrics.py, in a process where the trainer
    has fixed the heap) are also what the C library's own thresholds give, in a process that
    never fixed them: the setting changes no result."""
    code = (
        f"import sys, json; sys.path.insert(0, {str(HERE)!r}); from golden import run_case;"
        "print(json.dumps(run_case('egr_sparse_needed', ['trainer.keep_heap=false'])))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    sys.path.insert(0, str(HERE))
    from golden import read_golden

    assert json.loads(done.stdout.strip().splitlines()[-1]) == read_golden("egr_sparse_needed")
