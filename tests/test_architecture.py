"""The package's shape: imports run down the layers, modules stay small, tests mirror the
packages, and the paths users import keep working."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "egr_gp"
LAYERS = ["domain", "models", "shaping", "training", "report"]
# re-exports at the historical import paths: above every layer
COMPAT_MODULES = {"egr_gp/rewards.py", "egr_gp/env.py", "egr_gp/acquisition.py"}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "egr_gp" or len(parts) < 2:
        return None
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else None


def _imports(path: Path) -> list[tuple[int, str, str]]:
    """``(line, imported module, source line)`` of every egr_gp import, at any depth."""
    tree = ast.parse(path.read_text())
    lines = path.read_text().splitlines()
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                out.append((node.lineno, name, lines[node.lineno - 1]))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, lines[node.lineno - 1]) for a in node.names]
    return out


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if "conf" not in p.relative_to(PACKAGE).parts)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_run_down_the_layers(path):
    rel = str(path.relative_to(ROOT))
    if rel in COMPAT_MODULES:
        return
    own = _layer("egr_gp." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts))
    if own is None:
        return
    for line, name, source in _imports(path):
        theirs = _layer(name)
        if theirs is None or theirs <= own:
            continue
        # the one sanctioned exception: a lazy compatibility re-export, marked in its source
        assert "compat re-export" in source, f"{rel}:{line} imports {name} from a higher layer"


def test_every_module_belongs_to_a_layer_or_is_a_compat_path():
    top = {str(p.relative_to(ROOT)) for p in PACKAGE.glob("*.py")} - {"egr_gp/__init__.py"}
    assert top == COMPAT_MODULES
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert packages == {*LAYERS, "profiles"}


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_small(path):
    assert len(path.read_text().splitlines()) <= 450, "split it: no module over about 400 lines"


def test_tests_mirror_the_packages():
    dirs = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert dirs == set(LAYERS)
    for layer in LAYERS:
        assert list((ROOT / "tests" / layer).glob("test_*.py")), layer


def test_the_historical_import_paths_still_work():
    import egr_gp.acquisition
    import egr_gp.domain.env
    import egr_gp.domain.rewards
    import egr_gp.env
    import egr_gp.models
    import egr_gp.rewards
    import egr_gp.shaping
    import egr_gp.shaping.acquisition

    for name in egr_gp.domain.rewards.__all__:
        assert getattr(egr_gp.rewards, name) is getattr(egr_gp.domain.rewards, name)
    assert egr_gp.env.RoverEnv is egr_gp.domain.env.RoverEnv
    assert egr_gp.acquisition.OptimisticUCB is egr_gp.shaping.acquisition.OptimisticUCB
    assert callable(egr_gp.shaping.algorithm1)
    for name in (
        "ExactGPRewardModel",
        "ExactGPConfig",
        "SparseGPRewardModel",
        "SparseGPConfig",
        "NeuralRewardModel",
        "NeuralConfig",
        "OracleRewardModel",
    ):
        assert hasattr(egr_gp.models, name), name


def test_the_former_oracle_model_gives_the_true_counterfactuals():
    import torch

    from egr_gp.domain import rewards
    from egr_gp.domain.env import RoverEnv
    from egr_gp.models import OracleRewardModel

    env = RoverEnv(batch_size=3)
    env.reset(seed=2)
    for _ in range(5):
        env.step(torch.rand(3, 10, 2) * 2 - 1)
    args = (env.positions, env.pois, env.values, env.radius, env.coupling)
    g, g_minus, g_plus = OracleRewardModel().counterfactuals(*args, max_partners=4)
    torch.testing.assert_close(g, rewards.system_reward(*args))
    torch.testing.assert_close(g.unsqueeze(-1) - g_minus, rewards.step_difference_rewards(*args))
    d_pp = (g_plus - g[:, None, None]) / torch.arange(1, 5)
    torch.testing.assert_close(d_pp, rewards.step_dpp_rewards(*args, 4))
