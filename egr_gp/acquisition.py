"""BoTorch acquisition at its historical import path: see :mod:`egr_gp.shaping.acquisition`."""

from egr_gp.shaping.acquisition import *  # noqa: F403
from egr_gp.shaping.acquisition import __all__  # noqa: F401
