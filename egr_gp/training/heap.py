"""The C library's heap settings for a training process (``trainer.keep_heap``).

A training iteration allocates and frees the same large temporary tensors many times: a sparse
GP's kernel rows over its inducing points are ``[A, M, chunk]`` float64 blocks of 5-12 MB, the
team GP's and the policies' work tensors are of the same order. glibc serves a block above its
mmap threshold (128 KiB at the start, raised as the process frees such blocks) with fresh pages
from the kernel, and returns freed memory at the heap's top once more than the trim threshold is
free; either way the next block of the same size is zeroed and page-faulted in again, which cost
a quarter to a third of a learned method's iteration in a process alone here, about a tenth with
two processes side by side (``benchmarks/heap_cost.py``).

:func:`keep_heap` fixes both thresholds so that such blocks come from the heap and stay there
for reuse: blocks up to :data:`MMAP_THRESHOLD` from the heap, and up to :data:`TRIM_THRESHOLD`
of freed memory kept. The arithmetic is untouched (torch aligns every block the same way, so
every result is the same to the bit); the cost is that the process holds its peak heap until
it exits. A process-wide setting, like ``torch.set_num_threads``: it cannot be undone (glibc's
adaptive threshold is not restored), and outside glibc (macOS, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

# mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 64 << 20  # blocks up to 64 MiB from the heap; larger ones still mapped
TRIM_THRESHOLD = 1 << 30  # keep up to 1 GiB of freed memory for reuse


@functools.cache
def _mallopt():
    """glibc's ``mallopt``, or None where the C library has none (not glibc)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
        gnu_get_libc_version = libc.gnu_get_libc_version  # glibc's own symbol
    except (OSError, AttributeError):
        return None
    del gnu_get_libc_version
    fn = libc.mallopt
    fn.argtypes, fn.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return fn


def keep_heap() -> bool:
    """Fix glibc's mmap and trim thresholds (see the module docstring); True where they are set,
    False where the C library is not glibc or refused a value."""
    mallopt = _mallopt()
    if mallopt is None:
        return False
    # the mmap threshold first: setting either fixes both (glibc stops adapting them)
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
