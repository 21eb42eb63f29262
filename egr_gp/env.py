"""The batched rover environment at its historical import path: see :mod:`egr_gp.domain.env`."""

from egr_gp.domain.env import RoverEnv, RoverEnvConfig, StepResult, validate_env_config

__all__ = ["RoverEnv", "RoverEnvConfig", "StepResult", "validate_env_config"]
