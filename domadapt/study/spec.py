"""A study file: its schema (``name``, ``recipe``, ``variants``, ``set``, ``seeds``, ``title``, ``table``), reading
and validating it into a :class:`Study` whose every variant has a resolved recipe per seed, the variants a run
selects, and the command line's lists (``--only``, ``--seeds``).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..config import bounded, build, join_key, show
from ..errors import RecipeError
from ..recipe import Recipe, apply_overrides, parse_recipe, read_recipe_file

__all__ = ["Study", "Variant", "load_study", "variant_overrides", "select_variants", "parse_seeds", "split_list"]

# A variant or study name becomes a folder name.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")

@dataclass
class _TableFile:
    """The ``table`` section: which rows and columns of each run's task result the combined table keeps."""

    protocols: list[str] | None = None
    metrics: list[str] | None = None
    decimals: int = bounded(1, min=0, max=6)
    protocol_titles: dict[str, str] = field(default_factory=dict)


@dataclass
class _VariantFile:
    label: str | None = None
    set: list[str] | dict[str, Any] = field(default_factory=list)
    default: bool = True


@dataclass
class _StudyFile:
    name: str
    recipe: str
    variants: dict[str, _VariantFile]
    set: list[str] | dict[str, Any] = field(default_factory=list)
    seeds: list[int] | None = None
    title: str = ""
    table: _TableFile = field(default_factory=_TableFile)


@dataclass
class Variant:
    """One row group of the table: a name (its folder), a label (its row title) and a resolved recipe per seed;
    ``default``: whether a study run without ``only`` runs it (false for a variant sized for another machine, such
    as a paper's full schedule for a GPU, which runs only when named)."""

    name: str
    label: str
    recipes: dict[int, Recipe]
    default: bool = True


@dataclass
class Study:
    """A validated study: every variant's recipe resolved for every seed. Build one with :func:`load_study`."""

    name: str
    title: str
    path: Path
    recipe_path: Path
    seeds: list[int]
    variants: list[Variant]
    protocols: list[str] | None = None
    metrics: list[str] | None = None
    decimals: int = 1
    protocol_titles: dict[str, str] = field(default_factory=dict)

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        raise KeyError(name)


def variant_overrides(overrides: list[str] | dict[str, Any]) -> list[str]:
    """The ``key.path=value`` strings of a ``set`` entry given as a list of strings or a mapping.

    A mapping's key is a dotted key path and its value replaces the whole value at that path (``losses: {}`` sets
    an empty mapping). Each value is written as one-line YAML, which :func:`domadapt.recipe.apply_overrides` reads
    back to the same plain data.
    """
    if isinstance(overrides, list):
        return list(overrides)
    out = []
    for key, value in overrides.items():
        text = yaml.safe_dump(value, default_flow_style=True, width=math.inf, sort_keys=False)  # domain order
        out.append(f"{key}={text.removesuffix(chr(10) + '...' + chr(10)).strip()}")  # a scalar ends with "..."
    return out


def _check_name(value: str, key_path: str, origin: str, what: str) -> None:
    if not _NAME.match(value):
        raise RecipeError(f"{what} {show(value)} cannot be a folder name; use letters, digits and _ . + - "
                          f"(starting with a letter or digit)", key_path, origin)


def load_study(path: str | Path, seeds: list[int] | None = None) -> Study:
    """Read and validate a study file, resolving every variant's recipe for every seed.

    Args:
        path: the study YAML file; its ``recipe`` is relative to the file's folder.
        seeds: replace the file's ``seeds``.

    Raises:
        RecipeError: naming the study file and the key path of the first problem (or the base recipe's file and
            the variant, for a problem in a resolved recipe).
    """
    path = Path(path)
    src = str(path)
    raw = build(_StudyFile, read_recipe_file(path, what="study"), "", src)
    _check_name(raw.name, "name", src, "study name")
    recipe_path = Path(os.path.normpath(path.parent / raw.recipe))  # an absolute raw.recipe stays itself
    try:
        is_file = recipe_path.is_file()
    except (OSError, ValueError):  # a name too long for the file system, a NUL character
        is_file = False
    if not is_file:
        shown = str(recipe_path) if str(recipe_path).isprintable() else show(str(recipe_path))
        raise RecipeError(f"base recipe {shown} does not exist (the path is relative to the study file)",
                          "recipe", src)
    if not raw.variants:
        raise RecipeError("no variants; name at least one, e.g. `variants: {baseline: {}}`", "variants", src)
    base = apply_overrides(read_recipe_file(recipe_path), variant_overrides(raw.set), f"{src}: set")
    if seeds is not None:
        raw.seeds, seeds_path = list(seeds), "--seeds"
    else:
        seeds_path = "seeds"
        if raw.seeds is None:
            raw.seeds = [base.get("seed", 0)]
    if not raw.seeds:
        raise RecipeError("no seeds; give at least one, e.g. [0]", seeds_path, src)
    for i, seed in enumerate(raw.seeds):
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise RecipeError(f"seed {show(seed)} is not an integer", f"{seeds_path}[{i}]", src)
    if len(set(raw.seeds)) != len(raw.seeds):
        raise RecipeError(f"seeds {raw.seeds} name a seed twice", seeds_path, src)
    variants, labels = [], {}
    for name, spec in raw.variants.items():
        key = join_key("variants", name)
        _check_name(name, key, src, "variant name")
        label = spec.label if spec.label is not None else name
        if label in labels:
            raise RecipeError(f"label {show(label)} is also variant {labels[label]!r}'s; each row needs its own label",
                              f"{key}.label", src)
        labels[label] = name
        data = apply_overrides(base, variant_overrides(spec.set), f"{src}: {key}.set")
        recipes = {}
        for seed in raw.seeds:
            recipe = parse_recipe({**data, "seed": seed}, origin=f"{recipe_path} (variant {name} of {src})")
            if recipe.task is None:
                raise RecipeError("the resolved recipe names no task, so its runs give no table row; add a "
                                  "'task' section to the recipe or to the variant's set", f"{key}.set", src)
            recipes[seed] = recipe
        variants.append(Variant(name, label, recipes, default=spec.default))
    return Study(name=raw.name, title=raw.title, path=path, recipe_path=recipe_path, seeds=list(raw.seeds),
                 variants=variants, protocols=raw.table.protocols, metrics=raw.table.metrics,
                 decimals=raw.table.decimals, protocol_titles=dict(raw.table.protocol_titles))


def select_variants(study: Study, only: list[str] | None) -> set[str]:
    """The names of the variants ``only`` selects (when it is empty, every variant not marked ``default: false``).

    Raises:
        RecipeError: for a name that is not one of the study's variants, listing them.
    """
    names = [v.name for v in study.variants]
    if not only:
        return {v.name for v in study.variants if v.default}
    for item in only:
        if item not in names:
            raise RecipeError(f"unknown variant {item!r}; the study's variants: {', '.join(names)}", "--only")
    return set(only)


def split_list(items: list[str] | None) -> list[str] | None:
    """Command-line lists: repeated options and comma-separated values alike (``--only a,b --only c``)."""
    if not items:
        return None
    return [part.strip() for item in items for part in item.split(",") if part.strip()]


def parse_seeds(items: list[str] | None) -> list[int] | None:
    """``--seeds`` values as integers.

    Raises:
        RecipeError: naming the value that is not an integer.
    """
    seeds = split_list(items)
    if seeds is None:
        return None
    try:
        return [int(s) for s in seeds]
    except ValueError:
        bad = next(s for s in seeds if not s.lstrip("-").isdigit())
        raise RecipeError(f"seed {bad!r} is not an integer; give integers, e.g. --seeds 0,1,2", "--seeds") from None
