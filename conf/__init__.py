"""Hydra configuration of egr-gp, shipped with the package (the top-level conf/ folder)."""
