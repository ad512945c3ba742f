"""The recipe's own sections of the catalog: the top level, ``data``, ``method``, ``losses``, ``train`` and
``task``, from the recipe schema (:mod:`domadapt.recipe.schema`)."""

from __future__ import annotations

import dataclasses

from .docstrings import _markdown, _prose
from .plugins import _groups
from .tables import _code, _config_section, _fields, _link, _spec_table, _table
from .values import _default, bounds_text, type_text, value_text


def _recipe_sections() -> list[str]:
    from .. import recipe
    from ..recipe.schema import DataConfig, LossSpec, TrainConfig, _RecipeFile

    groups = {kind: title for kind, title, _ in _groups()}
    top = {f.name: f for f in dataclasses.fields(_RecipeFile)}
    method_default = (_RecipeFile().method or {}).get("name")
    sections = {"data": "`data`", "method": "`method`", "losses": "`losses`", "train": "`train`",
                "task": "`task`"}
    kinds = {"data": "mapping", "method": "mapping", "losses": "mapping", "train": "mapping",
             "task": "mapping | null"}
    rows = []
    for f, tp in _fields(_RecipeFile):
        if f.name in sections:
            kind = f"{_code(kinds[f.name])} ({_link(sections[f.name])})"
        else:
            kind = _code(type_text(tp))
        rows.append((_code(f.name), kind, _code(_default(f)) if _default(f) != "required" else "required",
                     bounds_text(f.metadata), _markdown(f.metadata.get("doc", ""), cell=True)))
    blocks = ["## Top level", _prose(recipe.__doc__ or "").split("\n\n", 1)[0], _table(rows)]

    blocks += ["## `data`"]
    blocks += _config_section(DataConfig, "data", 3)
    blocks += ["### Datasets: `data.source`, `data.target`, `data.domains`",
               "Each domain's dataset is a mapping: `name` picks a plugin of "
               f"{_link(groups['datasets'])}; every other key is an option of that dataset (its table there).",
               _spec_table([("name", "str", "required", "", "a registered dataset")])]
    blocks += ["### Augmentations: the items of `data.augment`",
               f"Each item is a mapping: `name` picks a transform of {_link(groups['transforms'])}; every other key "
               "is an option of that transform.",
               _spec_table([("name", "str", "required", "", "a registered transform")])]

    blocks += ["## `method`",
               f"A mapping: `name` picks a method of {_link(groups['methods'])}; every other key is an option of "
               "that method (its table there).",
               _spec_table([("name", "str", _code(value_text(method_default)) if method_default else "required",
                             "", "a registered method")])]

    weight = next(f for f in dataclasses.fields(LossSpec) if f.name == "weight")
    blocks += ["## `losses`",
               "A mapping of loss names to their options (an empty entry, `cycle:`, takes every default). A key "
               f"picks a loss of {_link(groups['losses'])} unless `use` names one, so one loss can appear under "
               "several keys; every other key is an option of that loss (its table there).",
               _spec_table([("use", "str", "the entry's key", "", "the registered loss"),
                            ("weight", "float", _code(value_text(weight.default)), "x ≥ 0.0",
                             "the loss's weight in the objective")])]

    blocks += ["## `train`"]
    blocks += _config_section(TrainConfig, "train", 3)

    task_default = top["task"].default
    blocks += ["## `task`",
               f"`null` (no task) or a mapping: `name` picks a task of {_link(groups['tasks'])}; every other key is "
               "an option of that task (its table there).",
               _spec_table([("name", "str", "required", "", "a registered task")])]
    if task_default is not None:  # the schema's default task, should it have one
        blocks.append(f"Default: {_code(value_text(task_default))}.")
    return blocks
