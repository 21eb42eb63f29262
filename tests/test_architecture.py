"""The package's shape: imports run down the layers, the toolkit never imports the paper's
reproduction, modules stay small and tests mirror the packages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "egr_gp"
LAYERS = ["domain", "models", "shaping", "training", "report"]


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
    own = _layer("egr_gp." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts))
    if own is None:
        return
    for line, name, _ in _imports(path):
        theirs = _layer(name)
        assert theirs is None or theirs <= own, f"{rel}:{line} imports {name} from a higher layer"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_toolkit_never_imports_the_paper(path):
    """``paper/`` is the reproduction beside the package, not in the wheel: nothing installed
    may depend on it."""
    for line, name, _ in _imports_of_any(path):
        assert name.split(".")[0] != "paper", f"{path.relative_to(ROOT)}:{line} imports {name}"


def _imports_of_any(path: Path) -> list[tuple[int, str, str]]:
    """``(line, module, source)`` of every absolute import, egr_gp's or not."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module, ""))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, "") for a in node.names]
    return out


def test_every_module_belongs_to_a_layer():
    top = {str(p.relative_to(ROOT)) for p in PACKAGE.glob("*.py")}
    assert top == {"egr_gp/__init__.py"}
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert packages == set(LAYERS)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_small(path):
    """A guide, not a rule to split by: a module holds one responsibility (the trainer: its loop,
    outputs and checkpoints); one past about 600 lines has probably grown a second one."""
    assert len(path.read_text().splitlines()) <= 600, "look for a second responsibility in it"


def test_tests_mirror_the_packages():
    dirs = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert dirs == set(LAYERS)
    for layer in LAYERS:
        assert list((ROOT / "tests" / layer).glob("test_*.py")), layer


@pytest.mark.parametrize(
    "path", sorted((PACKAGE / "domain").glob("*.py")), ids=lambda p: str(p.relative_to(ROOT))
)
def test_the_domain_is_free_of_hydra_and_omegaconf(path):
    """The rover domain is plain Python and torch: configuration frameworks (Hydra, OmegaConf)
    and the shipped configuration package (``egr_gp.conf``) belong to the training layer."""
    banned = ("hydra", "omegaconf")
    for line, name, _ in _imports_of_any(path):
        assert name.split(".")[0] not in banned, f"{path.relative_to(ROOT)}:{line} imports {name}"
        assert not name.startswith("egr_gp.conf"), f"{path.relative_to(ROOT)}:{line} imports {name}"
    text = path.read_text()
    for call in ("importlib.resources", 'files("egr_gp.conf")', "import_module("):
        assert call not in text, f"{path.relative_to(ROOT)} reads {call}"
