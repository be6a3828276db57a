"""Typed, validated configuration loaded from TOML files in ``models/``."""

from .scenario import Scenario, load_scenario, models_dir, resolve_scenario

__all__ = ["Scenario", "load_scenario", "models_dir", "resolve_scenario"]
