"""The C library's heap settings for a training process (``trainer.keep_heap``).

A training iteration allocates and frees the same large temporary tensors many times: a sparse
GP's kernel rows over its inducing points are ``[A, M, chunk]`` float64 blocks of 5-12 MB, the
team GP's and the policies' work tensors are of the same order. glibc serves a block above its
mmap threshold (128 KiB at the start, raised as the process frees such blocks) with fresh pages
from the kernel, and returns freed memory at the heap's top once more than the trim threshold is
free; either way the next block of the same size is zeroed and page-faulted in again. On this
project's machine that cost 0.13-0.36 of a method's iteration in a process alone and about a
tenth with two processes side by side (``benchmarks/heap_cost.py``).

:func:`keep_heap` fixes both thresholds so that such blocks come from the heap and stay there
for reuse: blocks up to :data:`MMAP_THRESHOLD` (or :data:`MMAP_THRESHOLD_OLD_GLIBC` where glibc
refuses more) from the heap, and up to :data:`TRIM_THRESHOLD` of freed memory kept. Only where
the allocation goes changes, not the arithmetic: the golden metric rows are equal with and
without it (``tests/training/test_heap.py``). The cost is that the process holds its peak heap
until it exits. A process-wide setting, like ``torch.set_num_threads``: it cannot be undone
(glibc's adaptive thresholds are not restored). Outside glibc (macOS, musl) it does nothing, and
an allocator preloaded in glibc's place (jemalloc, tcmalloc) ignores it.
"""

from __future__ import annotations

import ctypes
import functools

# mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 64 << 20  # blocks up to 64 MiB from the heap; larger ones still mapped
MMAP_THRESHOLD_OLD_GLIBC = 32 << 20  # glibc <= 2.34 refuses a threshold above 32 MiB
TRIM_THRESHOLD = 1 << 30  # keep up to 1 GiB of freed memory for reuse


@functools.cache
def _mallopt():
    """glibc's ``mallopt`` from the running process's own symbols, or None (not glibc)."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 - glibc's own symbol: is this glibc?
        fn = libc.mallopt
    except (OSError, AttributeError):
        return None
    fn.argtypes, fn.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return fn


def keep_heap() -> bool:
    """Fix glibc's mmap and trim thresholds (see the module docstring); True where they are set,
    False where the C library is not glibc or refused them (nothing changed then)."""
    mallopt = _mallopt()
    if mallopt is None:
        return False
    # the mmap threshold first, and the trim threshold only once it holds: setting either stops
    # glibc adapting both, and a fixed trim threshold beside the initial 128 KiB mmap threshold
    # would map every large block afresh (several times slower than glibc's defaults)
    mapped = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) or mallopt(
        _M_MMAP_THRESHOLD, MMAP_THRESHOLD_OLD_GLIBC
    )
    return bool(mapped) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
