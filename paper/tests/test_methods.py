"""The paper's worlds, variants and legacy methods compose with ``method=`` as they did with the
former ``reward=`` + ``model=`` selectors.

``resolved_methods.json`` was written from the commit before the ``reward`` group was folded into
the methods: for each paper experiment x method (and the variants on uniform_tight), the fields
whose value differs from their dataclass's default, ``model: null`` for g, d, dpp and nn (see
tests/training/test_methods.py, which holds the same for the toolkit's experiments).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from paper.configs import SEARCHPATH
from tests.training.test_methods import non_defaults

EXPECTED = json.loads((Path(__file__).parent / "resolved_methods.json").read_text())


def _composed(combo: str):
    """One combination's config, composed in its own test (not a module fixture composing all
    95), so that pytest-xdist's workers share the work."""
    from hydra import compose, initialize_config_module

    import egr_gp.training.config  # noqa: F401 - registers the schemas

    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return OmegaConf.to_object(compose("config", overrides=[SEARCHPATH, *combo.split()]))


@pytest.mark.parametrize("combo", sorted(EXPECTED))
def test_each_paper_experiment_and_method_composes_as_before(combo):
    assert non_defaults(_composed(combo)) == EXPECTED[combo]


def test_the_quick_budget_gives_the_gp_methods_cheap_refits():
    from paper.configs import compose

    _, gp = compose(["experiment=uniform", "method=egr_sparse", "budget=quick"])
    assert (gp.model.fit_every, gp.model.fit_points, gp.model.fit_steps) == (2, 64, 3)
    assert gp.model.fit_growth == 2.0  # the experiment's, kept
    _, dpp = compose(["experiment=uniform", "method=dpp", "budget=quick"])
    assert dpp.model is None
