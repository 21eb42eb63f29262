"""The runnable examples (examples/*.py): each runs from a scratch directory against the installed
package and trains what it registered; their classes compute what they claim."""

from __future__ import annotations

import csv
import math
import runpy
import subprocess
import sys
import time
from pathlib import Path

import gpytorch
import pytest
import torch
import yaml

from egr_gp.domain.layouts import LAYOUTS
from egr_gp.models import REWARD_MODELS
from egr_gp.shaping import FEATURE_MAPS, REWARD_RULES
from egr_gp.shaping.counterfactuals import Counterfactuals
from egr_gp.training.schemas import METHODS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# what each example registers (its config.yaml names it) and a line it prints
EXPECTED = {
    "custom_reward_model.py": (("model", "kind"), "matern12", "model: Matern12RewardModel"),
    "custom_layout.py": (("env", "layout", "kind"), "grid", "layout: env.layout.kind=grid"),
    "custom_feature_map.py": (
        ("reward", "features", "kind"),
        "polar_count",
        "features: reward.features.kind=polar_count",
    ),
    "custom_reward_rule.py": (("reward", "kind"), "d_balanced", "reward: reward.kind=d_balanced"),
}


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECTED)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_runs_from_a_scratch_directory_and_trains_what_it_registered(name, tmp_path):
    keys, kind, line = EXPECTED[name]
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "run"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-2000:]
    print(f"{name}: {seconds:.1f} s")
    assert line in proc.stdout
    assert seconds < 120, f"{name} took {seconds:.0f} s"
    saved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    for key in keys:
        saved = saved[key]
    assert saved == kind
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == list(range(30))
    assert all(math.isfinite(float(r["objective_mean"])) for r in rows)
    if name == "custom_reward_model.py":  # the model's own stats are the run's model_* columns
        assert all(float(r["model_matern12_lengthscale"]) > 0 for r in rows)


@pytest.fixture
def load():
    """Load an example as a module (its registrations run) and undo them afterwards."""
    registries = (REWARD_MODELS, LAYOUTS, FEATURE_MAPS, REWARD_RULES, METHODS)
    saved = [dict(r) for r in registries]

    def run(name: str) -> dict:
        return runpy.run_path(str(EXAMPLES / name), run_name=f"example_{Path(name).stem}")

    yield run
    for registry, before in zip(registries, saved, strict=True):
        registry.clear()
        registry.update(before)


def test_the_matern12_model_predicts_gpytorchs_posterior_and_resumes_exactly(load):
    ex = load("custom_reward_model.py")
    model = ex["Matern12RewardModel"](2, 3, ex["Matern12Config"](fit_every=0), seed=0)
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(2, 40, 3, generator=gen, dtype=torch.float64)
    model.observe(x, torch.sin(4 * x[..., 0]) + x[..., 1])
    model.fit()
    q = torch.rand(2, 700, 3, generator=gen, dtype=torch.float64)  # two chunks
    mean, std = model.predict(q)
    gp = model.gp  # GPyTorch's own exact posterior of the same module and data
    gp.set_train_data(model.x, model.y / model.y_scale, strict=False)
    gp.eval()
    with torch.no_grad(), gpytorch.settings.fast_computations(False, False, False):
        post = gp(q)  # the latent f's posterior, as predict's
        torch.testing.assert_close(mean, post.mean * model.y_scale)
        torch.testing.assert_close(std, post.variance.clamp_min(0).sqrt() * model.y_scale)
        base = gp.covar_module.base_kernel  # Matern-1/2 is exp(-|x - x'| / l) with ARD l
        ls = base.lengthscale  # [A, 1, D]
        by_hand = torch.exp(-torch.cdist(q[:, :5] / ls, x[:, :4] / ls))
        torch.testing.assert_close(base(q[:, :5], x[:, :4]).to_dense(), by_hand)
    again = ex["Matern12RewardModel"](2, 3, ex["Matern12Config"](fit_every=0), seed=1)
    again.load_state_dict(model.state_dict())
    for a, b in zip(again.predict(q), (mean, std), strict=True):
        torch.testing.assert_close(a, b)


def test_the_grid_layout_draws_its_grid_and_refuses_one_too_wide(load):
    ex = load("custom_layout.py")
    lay = ex["draw_grid"](ex["GridLayoutConfig"](), 2, 4, (30.0, 30.0), torch.Generator())
    want = [[7.0, 11.0], [15.0, 11.0], [23.0, 11.0], [7.0, 19.0], [15.0, 19.0], [23.0, 19.0]]
    assert lay.pois.tolist() == [want, want]
    assert lay.coupling.dtype == torch.long and lay.rover_start.shape == (2, 4, 2)
    with pytest.raises(ValueError, match="layout.spacing must be small enough"):
        ex["validate_grid"](ex["GridLayoutConfig"](spacing=20.0), n_rovers=4, world=(30.0, 30.0))


def test_the_polar_feature_map_computes_its_features_and_counterfactuals(load):
    ex = load("custom_feature_map.py")
    fmap = ex["PolarCount"](world=(30.0, 30.0))  # count_radius 5
    pos = torch.tensor([[[15.0, 25.0], [15.0, 22.0], [0.0, 0.0]]])
    x, x_minus, x_plus = fmap(pos, None, 2)
    r = 10 / math.hypot(15, 15)
    # rover 0: 10 above the centre (angle 90 degrees), rover 1 within 5 of it: k = 2 of N + K = 5
    torch.testing.assert_close(x[0, 0], torch.tensor([r, 0.5, 1.0, 2 / 5]))
    torch.testing.assert_close(x_minus[0, 0, 3], torch.tensor(1 / 5))
    torch.testing.assert_close(x_plus[0, 0, :, 3], torch.tensor([3 / 5, 4 / 5]))
    torch.testing.assert_close(x[0, 2, 0], torch.tensor(1.0))  # the corner: the half diagonal
    team = fmap.team_states(pos, None, 2)  # rover 1's state in z_{-0}: its count without rover 0
    torch.testing.assert_close(team.minus[0, 0, 1, 3], torch.tensor(1 / 5))


def test_the_balanced_rule_shares_out_the_residual(load):
    ex = load("custom_reward_rule.py")
    g = torch.tensor([[4.0, 0.0]], dtype=torch.float64)
    g_minus = torch.tensor([[[1.0, 4.0, 4.0], [0.0, 0.0, 0.0]]], dtype=torch.float64)
    out = ex["balanced_difference"](Counterfactuals(g, g_minus, None, None), 3, 0.0)
    # D = (3, 0, 0), residual 4 - 3 = 1 shared by 3
    torch.testing.assert_close(out.reward[0, 0], torch.tensor([3 + 1 / 3, 1 / 3, 1 / 3]))
    torch.testing.assert_close(out.reward.sum(-1), g.float())
