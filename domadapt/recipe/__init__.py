"""Recipes: one YAML file that names a dataset per domain, a method, its constraint losses and a task.

A recipe is read with ``yaml.safe_load``, dotted overrides (``train.epochs=2``) are applied to the plain data, and
the result is built into typed objects. Every plugin a recipe names is resolved through the registry and its own
options are built into that plugin's ``Config`` dataclass, so a typo anywhere is reported with its key path before
any data is loaded or any net is built. A loss that needs a tensor the method does not produce is rejected here too.
"""

from __future__ import annotations

from .files import MAX_FILE_BYTES, apply_overrides, dump_recipe, load_recipe, read_recipe_file
from .resolve import parse_recipe
from .schema import DataConfig, DomainSpec, LossSpec, OptimGroup, PluginSpec, Recipe, TrainConfig

__all__ = ["Recipe", "PluginSpec", "LossSpec", "DomainSpec", "OptimGroup", "DataConfig", "TrainConfig", "load_recipe",
           "parse_recipe", "apply_overrides", "dump_recipe", "read_recipe_file", "MAX_FILE_BYTES"]
