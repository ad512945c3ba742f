"""domadapt: domain-invariant image representations from unpaired data, with pluggable task heads.

Library entry points::

    from domadapt import load_recipe, fit, registry
    print(registry.list_names("methods"))  # and registry.load(kind, name), registry.create(kind, name, ...)
    recipe = load_recipe("recipes/digits_embedded.yaml", ["train.epochs=1"])
    result = fit(recipe, "runs/demo")
"""

from .errors import CheckpointError, DataError, DomadaptError, PluginError, RecipeError, TrainingError
from .recipe import Recipe, load_recipe, parse_recipe
from . import registry
from .version import __version__


def __getattr__(name):
    # The training API pulls in the whole engine; import it only when asked for.
    if name in ("fit", "evaluate", "extract", "prepare_run_dir"):
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'domadapt' has no attribute {name!r}")


__all__ = [
    "DomadaptError", "RecipeError", "DataError", "PluginError", "CheckpointError", "TrainingError",
    "Recipe", "load_recipe", "parse_recipe", "fit", "evaluate", "extract", "prepare_run_dir",
    "registry", "__version__",
]
