"""The checking mode of ``fit`` (``domadapt fit RECIPE --check``): the conformance kit run over the plugins one
recipe names, with the recipe's own options, before anything trains.

What a run enforces by itself costs nothing at run time (declared reads, scalar terms, the first batch's image
range); the rest of the plugin contracts are the kit's (:mod:`domadapt.testing.conformance`), which builds each
plugin again, runs it on tiny data and checks what the engine relies on. ``--check`` runs those checks for the
recipe's method, each of its losses (under the recipe's method and its options), each domain's dataset and
augmentation, and its task; the first broken contract stops the command with one line naming the plugin, its
place in the recipe and the contract, before the run directory is made.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from ..config import to_dict
from ..errors import DomadaptError
from ..recipe import Recipe
from .check_common import ConformanceError, ConformanceResult

__all__ = ["RecipeCheckError", "check_recipe_plugins"]


class RecipeCheckError(DomadaptError):
    """A plugin that a recipe names broke a contract of the conformance kit (the message says which, where)."""


def _options(spec: Any) -> dict[str, Any]:
    return dict(to_dict(spec.config) or {})


def check_recipe_plugins(recipe: Recipe, workdir: str | Path, log: Callable[[str], None] | None = None
                         ) -> list[ConformanceResult]:
    """Run the kit's check of every plugin ``recipe`` names, with its options; returns their reports.

    Args:
        recipe: a validated recipe.
        workdir: an empty folder for the checks' tiny runs and files.
        log: called with one line per plugin checked.

    Raises:
        RecipeCheckError: at the first broken contract, naming the recipe key of the plugin.
    """
    from .conformance import check_dataset, check_loss, check_method, check_task, check_transform

    workdir = Path(workdir)
    channels = recipe.data.channels
    method = recipe.method
    checks: list[tuple[str, Callable[[Path], ConformanceResult]]] = [
        ("method", lambda wd: check_method(method.name, _options(method), workdir=wd, channels=channels))]
    for spec in recipe.losses:
        checks.append((f"losses.{spec.name}", lambda wd, s=spec: check_loss(
            s.use, _options(s), method=method.name, method_options=_options(method), workdir=wd,
            channels=channels)))
    seen: set[tuple[str, str]] = set()
    for spec in recipe.domains:
        key = (spec.name, repr(_options(spec)))
        if key in seen:  # two domains of one source with the same options (the modality differs otherwise)
            continue
        seen.add(key)
        checks.append((f"domain {spec.domain}'s dataset", lambda wd, s=spec: check_dataset(
            s.name, _options(s), workdir=wd)))
    for i, spec in enumerate(recipe.augment):
        checks.append((f"data.augment[{i}]", lambda wd, s=spec: check_transform(s.name, _options(s), workdir=wd)))
    if recipe.task is not None:
        task = recipe.task
        checks.append(("task", lambda wd: check_task(task.name, _options(task), workdir=wd)))
    reports = []
    for i, (where, run) in enumerate(checks):
        wd = workdir / f"{i:02d}"
        wd.mkdir(parents=True, exist_ok=True)
        try:
            report = run(wd)
        except ConformanceError as exc:
            raise RecipeCheckError(f"--check: {where}: {exc}") from None
        reports.append(report)
        if log is not None:
            log(f"checked {where}: {report.kind} {report.name!r}, {len(report.checked)} contracts hold")
    return reports
