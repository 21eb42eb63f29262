"""Every method's metric rows equal, to the bit, those of the code that wrote the golden files
(``golden.py``: the settings the paper profile runs each method with, the seed axis, a refit)."""

from __future__ import annotations

import pytest
from golden import CASES, read_golden, run_case


@pytest.mark.parametrize("name", list(CASES))
def test_metric_rows_are_the_golden_ones(name):
    got, want = run_case(name), read_golden(name)
    assert list(got) == list(want)  # the same seeds' directories
    for seed in want:
        assert len(got[seed]) == len(want[seed])
        for row_got, row_want in zip(got[seed], want[seed], strict=True):
            differ = {k: (row_got.get(k), v) for k, v in row_want.items() if row_got.get(k) != v}
            assert not differ, f"{name} {seed} iteration {row_want['iteration']}: {differ}"
            assert set(row_got) == set(row_want)
