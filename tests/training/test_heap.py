"""``trainer.keep_heap``: glibc's thresholds fixed so that large temporaries come from the heap and
stay there (what the allocator does, read back from ``mallinfo2``), the trainer applying it only
when asked, nothing outside glibc, and the same training to the bit either way."""

from __future__ import annotations

import ctypes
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
MALLINFO2 = GLIBC and hasattr(ctypes.CDLL(None), "mallinfo2")  # glibc >= 2.33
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

libc = ctypes.CDLL(None)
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


@pytest.mark.skipif(not MALLINFO2, reason="glibc's mallopt and mallinfo2")
def test_keep_heap_serves_large_blocks_from_the_heap_and_keeps_them_after_free():
    default, kept = _probe("default"), _probe("keep")
    assert default["mapped"] >= 48 << 20  # glibc maps it afresh (and unmaps it on free)
    assert default["free_after"] < 48 << 20
    assert kept["applied"] is True
    assert kept["mapped"] == 0  # from the heap
    assert kept["free_after"] >= 48 << 20  # and kept there for the next block


def test_keep_heap_does_nothing_outside_glibc(monkeypatch):
    class NotGlibc:  # a C library without glibc's own symbol (musl, macOS)
        mallopt = None

    heap._mallopt.cache_clear()
    monkeypatch.setattr(heap.ctypes, "CDLL", lambda name: NotGlibc())
    try:
        assert heap._mallopt() is None
        assert heap.keep_heap() is False
    finally:
        heap._mallopt.cache_clear()


def _fake_mallopt(monkeypatch, largest_mmap_threshold: int | None) -> list[tuple[int, int]]:
    """A mallopt that records its calls and refuses mmap thresholds above the given one (None:
    every one); the trim threshold is always taken."""
    calls = []

    def mallopt(param, value):
        calls.append((param, value))
        if param == heap._M_MMAP_THRESHOLD:
            return int(largest_mmap_threshold is not None and value <= largest_mmap_threshold)
        return 1

    monkeypatch.setattr(heap, "_mallopt", lambda: mallopt)
    return calls


def test_keep_heap_sets_the_mmap_threshold_first_and_falls_back_for_older_glibc(monkeypatch):
    calls = _fake_mallopt(monkeypatch, 64 << 20)
    assert heap.keep_heap() is True
    assert calls == [(heap._M_MMAP_THRESHOLD, 64 << 20), (heap._M_TRIM_THRESHOLD, 1 << 30)]
    calls = _fake_mallopt(monkeypatch, 32 << 20)  # glibc <= 2.34
    assert heap.keep_heap() is True
    assert calls == [
        (heap._M_MMAP_THRESHOLD, 64 << 20),
        (heap._M_MMAP_THRESHOLD, 32 << 20),
        (heap._M_TRIM_THRESHOLD, 1 << 30),
    ]


def test_a_refused_mmap_threshold_leaves_the_trim_threshold_alone(monkeypatch):
    """A fixed trim threshold beside glibc's initial mmap threshold would map every large block
    afresh: without the mmap threshold nothing is set."""
    calls = _fake_mallopt(monkeypatch, None)
    assert heap.keep_heap() is False
    assert all(param == heap._M_MMAP_THRESHOLD for param, _ in calls)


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
