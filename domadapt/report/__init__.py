"""The HTML run report: one self-contained file (every image inlined) to open in a browser.

``fit`` writes ``RUN/report.html`` at the end of a run and refreshes it at every sample step (that version reloads
itself every minute while the run goes on); ``domadapt report RUN_DIR...`` writes it for finished runs, and for
several runs (a study) one report comparing them. A report holds, top to bottom: the task's table (the very cells
the terminal prints), the labelled sample grids (newest first), one plot per loss family with both directions,
the learning rate and throughput, the task's own sections (:meth:`domadapt.tasks.Task.report_sections`: a
third-party task adds its figures the same way) and the recipe. Several runs give the combined table, the recipe
keys that differ, the newest samples side by side and the losses overlaid.

Plots are drawn with matplotlib, the page from a Jinja2 template (``report.html.j2`` beside this file).
"""

from __future__ import annotations

import base64
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import RunDirError
from ..rundir import REPORT, RunDir
from ..train.visuals import sidecar_path
from .plots import FAMILY_TITLES, line_plot, loss_families

__all__ = ["write_report", "load_run", "RunData", "REPORT_NAME"]

REPORT_NAME = REPORT
LIVE_REFRESH_S = 60
MAX_EARLIER_SAMPLES = 12


@dataclass
class RunData:
    """What a run directory holds, read for a report."""

    run_dir: Path
    label: str
    recipe_text: str
    recipe: Any = None  # the parsed recipe, or None when its plugins are not installed here
    recipe_error: str = ""
    records: list[dict[str, Any]] = field(default_factory=list)
    metrics: dict[str, Any] | None = None
    samples: list[tuple[int, Path, dict[str, Any]]] = field(default_factory=list)


def _latest_per_step(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per step and kind (training terms, or a validation: an epoch's last step has both): a resumed run
    logs again the steps after its last checkpoint, and the later record of a step and kind is the one kept."""
    latest = {(rec["step"], "val_criterion" in rec): rec for rec in records}
    return [latest[key] for key in sorted(latest)]


def load_run(run_dir: str | Path, label: str | None = None) -> RunData:
    """Read a run directory (its recipe, training records, task results and sample grids).

    Raises:
        RunDirError: when ``run_dir`` has no ``recipe.yaml``.
    """
    run = RunDir(run_dir)
    data = RunData(run.path, label or run.path.name, run.read_recipe_text())
    try:
        data.recipe = run.read_recipe()
    except Exception as exc:  # a plugin missing here: the report still shows the logs, and says so
        data.recipe_error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    data.records = _latest_per_step(run.read_records())
    if run.is_finished():
        try:
            data.metrics = run.read_metrics()
        except RunDirError:
            data.metrics = None
    for step, png in run.sample_grids():
        side = sidecar_path(png)
        info: dict[str, Any] = {}
        if side.is_file():
            try:
                info = json.loads(side.read_text())
            except json.JSONDecodeError:
                info = {}
        data.samples.append((step, png, info))
    return data


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _sample(run: RunData, step: int, png: Path, info: dict[str, Any], with_run: bool) -> dict[str, str]:
    rows = info.get("rows") or []
    what = f"rows: {', '.join(rows)}" if rows else "rows as the method gives them"
    prefix = f"{run.label}, " if with_run else ""
    return {"src": _data_uri(png.read_bytes()), "alt": f"{prefix}samples at step {step}; {what}",
            "caption": f"{prefix}step {step}: {what}; one column per pair of the batch"}


def _status(run: RunData) -> str:
    if not run.records:
        return "no training records yet"
    last = run.records[-1]
    epochs = run.recipe.train.epochs if run.recipe is not None else None
    of = f" of {epochs}" if epochs else ""
    done = " (finished; the task's results below)" if run.metrics is not None else ""
    return f"step {last['step']}, epoch {last.get('epoch', '?')}{of}{done}"


def _table(run: RunData, with_run: bool) -> dict[str, Any] | None:
    from ..tasks import TaskResult

    if not run.metrics or "rows" not in run.metrics:
        return None
    result = TaskResult.from_dict(run.metrics)
    method = run.metrics.get("method", "adapted")
    metrics, rows = result.grid(method)
    header = (["run"] if with_run else []) + ["protocol"] + metrics
    protocols = list(result.rows)
    body = [{"lead": ([run.label] if with_run else []) + [name], "cells": cells, "protocol": protocols[i]}
            for i, (name, cells) in enumerate(rows)]
    notes = []
    if not with_run:
        bits = [f"{k.replace('_', ' ')} {run.metrics[k]}" for k in ("train_seconds", "task_seconds", "device",
                                                                     "precision") if k in run.metrics]
        if bits:
            notes.append("; ".join(bits))
    return {"run": run.label, "title": result.title or result.task, "header": header, "metrics": metrics,
            "rows": body, "notes": notes}


def _combined_table(runs: list[RunData]) -> dict[str, Any] | None:
    tables = [t for t in (_table(r, with_run=True) for r in runs) if t]
    if not tables:
        return None
    metrics: list[str] = []
    for t in tables:
        metrics += [m for m in t["metrics"] if m not in metrics]
    rows = []
    for t in tables:
        for row in t["rows"]:
            by = dict(zip(t["metrics"], row["cells"]))
            rows.append({"lead": row["lead"], "cells": [by.get(m, "-") for m in metrics],
                         "protocol": row["protocol"]})
    titles = {t["title"] for t in tables}
    return {"run": "all", "title": titles.pop() if len(titles) == 1 else "results", "header":
            ["run", "protocol"] + metrics, "metrics": metrics, "rows": rows, "notes": []}


def _loss_plots(runs: list[RunData]) -> list[dict[str, str]]:
    keys: list[str] = []
    for r in runs:
        for rec in r.records:
            keys += [k for k in rec if k not in keys]
    plots = []
    many = len(runs) > 1
    for family, members in loss_families(keys).items():
        series = []
        for r in runs:
            for key, direction in members:
                pts = [(rec["step"], rec[key]) for rec in r.records if isinstance(rec.get(key), (int, float))]
                if not pts:
                    continue
                label = " ".join(x for x in ((r.label if many else ""), direction or ("" if many else key)) if x)
                series.append((label, [p[0] for p in pts], [p[1] for p in pts]))
        if series:
            title = FAMILY_TITLES.get(family, family)
            plots.append({"src": _data_uri(line_plot(series, title)), "alt": f"{family} over steps"})
    return plots


def _lr_plots(runs: list[RunData]) -> list[dict[str, str]]:
    many = len(runs) > 1
    out = []
    for key, title, ylabel in (("lr", "learning rate (generator side)", "lr"),
                               ("pairs_per_s", "throughput", "pairs / s")):
        series = [(r.label if many else "", [rec["step"] for rec in r.records if key in rec],
                   [rec[key] for rec in r.records if key in rec]) for r in runs]
        series = [s for s in series if s[1]]
        if series:
            out.append({"src": _data_uri(line_plot(series, title, ylabel=ylabel)), "alt": f"{key} over steps"})
    return out


def _task_sections(run: RunData) -> tuple[list[dict[str, Any]], list[str]]:
    from ..tasks import TaskResult

    if run.recipe is None or run.recipe.task is None or not run.metrics or "rows" not in run.metrics:
        return [], []
    try:
        task = run.recipe.task.build()
        sections = task.report_sections(TaskResult.from_dict(run.metrics), run.run_dir)
    except Exception as exc:  # a task's figure code must not cost the rest of the report
        return [], [f"the task {run.recipe.task.name!r} could not draw its report section: {type(exc).__name__}: "
                    f"{exc}"]
    out = []
    for sec in sections:
        figures = []
        for fig in sec.figures:
            png = fig.png if fig.png is not None else (Path(fig.path).read_bytes()
                                                       if fig.path is not None and Path(fig.path).is_file() else None)
            if png:
                figures.append({"src": _data_uri(png), "caption": fig.caption})
        out.append({"title": sec.title, "figures": figures, "text": list(sec.text)})
    return out, []


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: data}


def _differences(runs: list[RunData]) -> list[tuple[str, list[str]]]:
    import yaml

    flat = []
    for r in runs:
        try:
            flat.append(_flatten(yaml.safe_load(r.recipe_text) or {}))
        except yaml.YAMLError:
            flat.append({})
    keys: list[str] = []
    for f in flat:
        keys += [k for k in f if k not in keys]
    missing = object()
    out = []
    for k in keys:
        values = [f.get(k, missing) for f in flat]
        if any(v != values[0] for v in values[1:]):
            out.append((k, ["-" if v is missing else json.dumps(v) if not isinstance(v, str) else v
                            for v in values]))
    return out


def _labels(run_dirs: list[Path]) -> list[str]:
    if len(run_dirs) == 1:
        return [run_dirs[0].name]
    common = Path(os.path.commonpath([str(p.resolve()) for p in run_dirs]))
    labels = [str(p.resolve().relative_to(common)) or p.name for p in run_dirs]
    return labels if len(set(labels)) == len(labels) else [str(p) for p in run_dirs]


def _domains_line(recipe: Any) -> str:
    if recipe.data.domains is None:  # the two-domain spelling: A is the source, B the target
        return f"domain A: {recipe.source.name} (source), domain B: {recipe.target.name} (target)"
    names = ", ".join(f"{s.domain} ({s.name})" for s in recipe.domains)
    return f"domains: {names}; the task: {recipe.source_domain} → {recipe.target_domain}"


def default_report_path(run_dirs: list[Path]) -> Path:
    """``RUN/report.html`` for one run; for several, ``report.html`` in the folder that holds them all."""
    if len(run_dirs) == 1:
        return run_dirs[0] / REPORT_NAME
    return Path(os.path.commonpath([str(p.resolve()) for p in run_dirs])) / REPORT_NAME


def write_report(run_dirs: list[str | Path] | str | Path, out: str | Path | None = None, live: bool = False
                 ) -> Path:
    """Write the HTML report of one run or the comparison of several; returns its path.

    Args:
        run_dirs: one run directory or several.
        out: the HTML file (default :func:`default_report_path`).
        live: the run is still training (the page reloads itself every minute and has no task section yet).

    Raises:
        RunDirError: when a folder is not a run directory, or ``out`` is not an ``.html`` file.
    """
    import jinja2

    from ..version import __version__

    dirs = [Path(run_dirs)] if isinstance(run_dirs, (str, Path)) else [Path(p) for p in run_dirs]
    if not dirs:
        raise RunDirError("no run directory given")
    target = Path(out) if out is not None else default_report_path(dirs)
    if target.suffix.lower() not in (".html", ".htm"):
        raise RunDirError(f"the report must be an .html file; got {target}")
    runs = [load_run(d, label) for d, label in zip(dirs, _labels(dirs))]
    many = len(runs) > 1

    tables = [_combined_table(runs)] if many else [_table(runs[0], with_run=False)]
    tables = [t for t in tables if t]
    if many:
        samples = [_sample(r, *r.samples[-1], with_run=True) for r in runs if r.samples]
        earlier: list[dict[str, str]] = []
    else:
        run = runs[0]
        newest = run.samples[::-1]
        keep = newest[1:MAX_EARLIER_SAMPLES + 1]
        if len(newest) > MAX_EARLIER_SAMPLES + 1:
            keep.append(newest[-1])  # the first grid, to compare with
        samples = [_sample(run, *newest[0], with_run=False)] if newest else []
        earlier = [_sample(run, *s, with_run=False) for s in keep]
    task_sections, task_notes = ([], []) if (many or live) else _task_sections(runs[0])
    for r in runs:
        if r.recipe_error:
            task_notes.append(f"{r.label}: the recipe could not be read with the plugins installed here "
                              f"({r.recipe_error}); its task's figures are left out")
    first = runs[0]
    if many:
        title = f"{len(runs)} runs compared"
        subtitle = [f"{r.label}: {_status(r)}" for r in runs]
    else:
        method = first.recipe.method.name if first.recipe is not None else "?"
        task = first.recipe.task.name if first.recipe is not None and first.recipe.task else "no task"
        title = f"{first.recipe.name if first.recipe is not None else first.label}: {method}, {task}"
        subtitle = [f"run directory {first.run_dir}", _status(first)]
        if first.recipe is not None:
            subtitle.insert(1, _domains_line(first.recipe))
    if live:
        subtitle.append(f"training: this page reloads every {LIVE_REFRESH_S} s")
    nav = [(a, n) for a, n, on in (("results", "Results", bool(tables)),
                                   ("differences", "Differences", many), ("samples", "Samples", True),
                                   ("losses", "Losses", True), ("recipe", "Recipe", True)) if on]
    nav[3:3] = [(f"task-{i + 1}", s["title"]) for i, s in enumerate(task_sections)]
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(Path(__file__).parent)),
                             autoescape=jinja2.select_autoescape(["html", "j2"]), trim_blocks=True,
                             lstrip_blocks=True, undefined=jinja2.StrictUndefined)
    html = env.get_template("report.html.j2").render(
        title=title, subtitle=subtitle, nav=nav, live=LIVE_REFRESH_S if live else 0, tables=tables,
        differences=_differences(runs) if many else [], runs=[r.label for r in runs], samples=samples,
        samples_note=("the newest grid of each run" if many else ""), earlier=earlier,
        loss_plots=_loss_plots(runs), lr_plots=_lr_plots(runs), task_sections=task_sections,
        task_notes=task_notes, recipes=[(r.label, r.recipe_text) for r in runs], version=__version__,
        generated=time.strftime("%Y-%m-%d %H:%M:%S %Z"))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(html, encoding="utf-8")
    os.replace(tmp, target)
    return target
