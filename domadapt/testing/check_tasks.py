"""``check_task``: the conformance check of a task, by a tiny fit of its recipe (its contracts are listed in
:mod:`domadapt.testing.conformance`)."""

from __future__ import annotations

import copy
import io
import json
import math
from pathlib import Path
from typing import Any

import torch

from .check_common import ConformanceResult, _Check, _example, _refuses_unknown_key, _same, _workdir


def check_task(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
               recipe: dict[str, Any] | None = None) -> ConformanceResult:
    """Checks the registered task ``name`` (see :mod:`domadapt.testing.conformance`) by fitting ``recipe`` (plain
    recipe data; default: the task's ``conformance_recipe(workdir)``, else a tiny passthrough recipe on
    ``synthetic_shapes``) with the task section set to ``name`` and ``options``."""
    from rich.console import Console

    from .. import registry
    from ..api import fit, run_task
    from ..errors import DomadaptError
    from ..recipe import parse_recipe
    from ..tasks import ReportSection, TaskResult
    from . import report_figure_size, saved_task_result, tiny_recipe_data

    check = _Check("task", name)
    wd = _workdir(workdir)
    cls = registry.load("tasks", name)
    if recipe is None:
        recipe = _example(cls, wd, "conformance_recipe") or tiny_recipe_data(
            method={"name": "passthrough"}, losses={}, train={"device": "cpu", "epochs": 1, "decay_epochs": 0})
    data = copy.deepcopy(recipe)
    task_options = dict(options) if options is not None else {
        k: v for k, v in (data.get("task") or {}).items() if k != "name"}
    data["task"] = {"name": name, **task_options}
    data.setdefault("train", {})["report"] = False

    def parse(opts: dict[str, Any]) -> Any:
        return parse_recipe({**data, "task": {"name": name, **opts}})

    try:
        parsed = parse(task_options)
    except DomadaptError as exc:
        check.fail(f"its tiny recipe is refused: {exc}")
    _refuses_unknown_key(check, parse, task_options, "task")
    try:
        fitted = fit(parsed, wd / f"task-{name}", show_progress=False, log=lambda *_: None)
    except DomadaptError as exc:
        check.fail(f"a tiny fit failed: {exc}")
    result = fitted.task
    check.require(isinstance(result, TaskResult), f"run() returned {type(result).__name__}, not a TaskResult")
    check.require(isinstance(result.rows, dict) and result.rows, "its result has no rows")
    for row, metrics in result.rows.items():
        check.require(isinstance(row, str) and isinstance(metrics, dict) and metrics,
                      f"row {row!r} is not a name with a mapping of metrics")
        for metric, value in metrics.items():
            check.require(isinstance(value, (int, float)) and not isinstance(value, bool)
                          and not math.isinf(float(value)),
                          f"row {row!r} metric {metric!r} is {value!r}, not a finite number (or NaN)")
    try:
        text = json.dumps(result.to_dict(), default=float)
    except (TypeError, ValueError) as exc:
        check.fail(f"its result is not JSON-serialisable: {exc}")
    check.require(_same(TaskResult.from_dict(json.loads(text)).rows, result.rows),
                  "its rows change through to_dict / from_dict")
    check.require(_same(saved_task_result(fitted.run_dir).rows, result.rows), "metrics.json holds other rows")
    Console(file=io.StringIO(), width=80).print(result.table(parsed.method.name))
    check.passed(f"a tiny fit gives rows {', '.join(result.rows)} of numbers, in metrics.json, JSON round trip and "
                 "table")
    again_dir = wd / f"task-{name}-again"
    again_dir.mkdir()
    again = run_task(parsed, fitted.method, torch.device("cpu"), again_dir, log=lambda *_: None)
    check.require(_same(again.rows, result.rows), "running the task again with the same seed gave other rows")
    check.passed("running it again with the same seed gives the same rows")
    sections = cls(parsed.task.config).report_sections(result, fitted.run_dir)
    check.require(isinstance(sections, list) and all(isinstance(s, ReportSection) for s in sections),
                  "report_sections() must return a list of ReportSection")
    n_figures = 0
    for section in sections:
        for figure in section.figures:
            try:
                width, height = report_figure_size(figure)
            except (AssertionError, OSError, ValueError) as exc:
                check.fail(f"report figure {figure.caption!r} is not a captioned PNG: {exc}")
            check.require(width > 0 and height > 0, f"report figure {figure.caption!r} is empty")
            n_figures += 1
    check.passed(f"{len(sections)} report section(s) with {n_figures} captioned PNG figure(s)")
    return check.result
