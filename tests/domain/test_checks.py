"""The finiteness checks of the hot paths (``checks.finite_flag``, ``checks.all_finite``) agree
with torch's elementwise ``isfinite`` on every dtype, layout and placement of NaN and infinities."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egr_gp.domain.checks import all_finite, finite_flag

SPECIAL = [float("nan"), float("inf"), -float("inf")]


@given(
    shape=st.lists(st.integers(0, 33), min_size=1, max_size=4),
    dtype=st.sampled_from([torch.float64, torch.float32, torch.float16, torch.int64]),
    marks=st.lists(
        st.tuples(st.floats(0, 1, exclude_max=True), st.sampled_from(SPECIAL)), max_size=3
    ),
    transpose=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_the_checks_agree_with_isfinite(shape, dtype, marks, transpose, seed):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(shape, generator=gen, dtype=torch.float64) * 100
    flat = x.reshape(-1)
    for where, value in marks:
        if flat.numel():
            flat[int(where * flat.numel())] = value
    x = flat.reshape(shape)
    if dtype == torch.int64:
        x = torch.nan_to_num(x).to(dtype)
    else:
        x = x.to(dtype)
    if transpose and x.ndim > 1:
        x = x.transpose(0, -1)  # a strided layout
    want = bool(torch.isfinite(x).all())
    assert all_finite(x) is want and bool(finite_flag(x)) is want
    plus_inf_or_nan = bool((torch.isnan(x) | (x == torch.inf)).any())
    assert bool(finite_flag(x, allow_minus_inf=True)) is (not plus_inf_or_nan)


@pytest.mark.parametrize("value", SPECIAL)
@pytest.mark.parametrize("at", [0, 1, 7, 8, 9, 4095, 100_000, 1_048_575])
def test_one_special_value_anywhere_in_a_large_block_is_seen(value, at):
    """The vectorised min/max loops and their tails: one NaN or infinity at any position of a
    float64 or float32 block of 2^20 values (a coupling-9 iteration's estimates are 0.67 M)."""
    for dtype in (torch.float64, torch.float32):
        x = torch.zeros(1_048_576, dtype=dtype)
        x[at] = value
        assert not all_finite(x)
        assert bool(finite_flag(x, allow_minus_inf=True)) is (value == -float("inf"))
