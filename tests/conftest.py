import os

import pytest
import torch
from hypothesis import HealthCheck, settings

os.environ.setdefault("MPLBACKEND", "Agg")
# One torch thread per pytest-xdist worker (`make test` runs one worker per core), two otherwise:
# workers that each spread over every core only contend for them.
torch.set_num_threads(1 if os.environ.get("PYTEST_XDIST_WORKER") else min(2, os.cpu_count() or 1))

settings.register_profile(
    "default", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci",
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")

# Notebooks collected by nbmake take no decorator: the ones executed only by the full suite.
SLOW_NOTEBOOKS = {"results.ipynb"}


def pytest_collection_modifyitems(config, items):
    """Mark the notebooks in SLOW_NOTEBOOKS slow (`make test` runs -m "not slow")."""
    for item in items:
        if item.path.suffix == ".ipynb" and item.path.name in SLOW_NOTEBOOKS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _restore_logging():
    """Each test leaves the logging configuration as it found it: a test that runs egr-train's
    Hydra main in-process gets Hydra's console handler on the root logger, bound to that test's
    captured stream; left there, every later log line (in any test) would write to a closed file."""
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for handler in root.handlers:
        if handler not in handlers:
            root.removeHandler(handler)
    root.setLevel(level)
