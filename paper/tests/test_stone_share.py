"""paper.stone_share: each stone rule's share of rover-steps, a share, nested where the rules
are (within 1 radius of a POI is within 2)."""

from __future__ import annotations

import pytest

from paper import stone_share


@pytest.mark.parametrize("world", ["uniform_tight", "coupling9"])
def test_stone_shares_are_shares_and_the_radii_rules_nest(world):
    got = stone_share.shares(stone_share.WORLDS[world], range(1000, 1002), batches=1)
    assert set(got) == set(stone_share.RULES)
    assert all(0.0 <= v <= 1.0 for v in got.values())
    assert got["radii_1"] <= got["radii_2"]
    assert got["radii_2"] > 0  # the untrained rovers pass near some POI


def test_reporting_seeds_are_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        stone_share.main(["--seeds", "0-1"])
    assert stop.value.code == 2 and "tuning seeds" in capsys.readouterr().err
