"""The rover domain's rewards at their historical import path: see :mod:`egr_gp.domain.rewards`."""

from egr_gp.domain.rewards import *  # noqa: F403
from egr_gp.domain.rewards import __all__  # noqa: F401
