"""Studies: one paper table from several trained models.

A study file names a base recipe, an ordered set of named *variants* (each a set of overrides on the base recipe)
and the seeds to run each with. Every variant × seed is one ordinary run directory, ``<out>/<variant>/seed<N>``,
made by :func:`domadapt.api.fit`; the task rows of all runs are combined into one table whose cells are the mean
± sample standard deviation over seeds (``study.md``, ``study.csv``, ``study.json``).

A study can be stopped and started again at will: a finished run whose saved recipe is the variant's is skipped,
an interrupted one is resumed from its checkpoint, and a run directory made from a different recipe is refused
(naming the keys that differ) unless ``force`` is set. See ``docs/studies.md``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .api import fit
from .config import bounded, build, key_path, show
from .errors import DomadaptError, PluginError, RecipeError, RunDirError
from .recipe import Recipe, apply_overrides, dump_recipe, parse_recipe, read_recipe_file
from .rundir import RECIPE, RunDir, differences, write_json
from .tasks import PROTOCOL_TITLES

__all__ = ["Study", "Variant", "StudyRun", "StudyResult", "load_study", "plan_study", "run_study",
           "variant_overrides", "select_variants", "default_out", "parse_seeds", "split_list"]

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


@dataclass
class StudyRun:
    """One variant × seed: where it runs and the state its run directory is in.

    Attributes:
        state: ``todo`` (no run yet), ``resume`` (a checkpoint but no ``metrics.json``), ``restart`` (the same
            recipe, nothing to resume from and no result: run again from scratch), ``done`` (``metrics.json`` and
            the same recipe) or ``conflict`` (the folder holds another recipe's run, or is not a run).
        detail: for a conflict, why (the differing keys).
        status: after :func:`run_study`: ``done`` (skipped), ``ran``, ``resumed``, ``failed`` or ``skipped`` (not
            selected, or a conflict left alone).
    """

    variant: str
    seed: int
    run_dir: Path
    recipe: Recipe = field(repr=False)
    state: str
    detail: str = ""
    status: str = ""
    error: str = ""
    metrics: dict[str, Any] | None = field(default=None, repr=False)
    wall_seconds: float | None = None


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


def _check_name(value: str, path: str, source: str, what: str) -> None:
    if not _NAME.match(value):
        raise RecipeError(f"{what} {show(value)} cannot be a folder name; use letters, digits and _ . + - "
                          f"(starting with a letter or digit)", path, source)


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
        key = key_path("variants", name)
        _check_name(name, key, src, "variant name")
        label = spec.label if spec.label is not None else name
        if label in labels:
            raise RecipeError(f"label {show(label)} is also variant {labels[label]!r}'s; each row needs its own label",
                              f"{key}.label", src)
        labels[label] = name
        data = apply_overrides(base, variant_overrides(spec.set), f"{src}: {key}.set")
        recipes = {}
        for seed in raw.seeds:
            recipe = parse_recipe({**data, "seed": seed}, source=f"{recipe_path} (variant {name} of {src})")
            if recipe.task is None:
                raise RecipeError("the resolved recipe names no task, so its runs give no table row; add a "
                                  "'task' section to the recipe or to the variant's set", f"{key}.set", src)
            recipes[seed] = recipe
        variants.append(Variant(name, label, recipes, default=spec.default))
    return Study(name=raw.name, title=raw.title, path=path, recipe_path=recipe_path, seeds=list(raw.seeds),
                 variants=variants, protocols=raw.table.protocols, metrics=raw.table.metrics,
                 decimals=raw.table.decimals, protocol_titles=dict(raw.table.protocol_titles))


def _state(run_dir: Path, recipe: Recipe) -> tuple[str, str]:
    """The state of ``run_dir`` for ``recipe`` and, for a conflict, why."""
    run = RunDir(run_dir)
    if run.is_empty():
        return "todo", ""
    saved_path = run.recipe_file
    if not saved_path.is_file():
        return "conflict", f"{run_dir} is not empty and holds no {RECIPE}, so it is not a run"
    try:
        saved = read_recipe_file(saved_path)
    except RecipeError as exc:
        return "conflict", str(exc)
    # Compared with every default filled in, so a recipe saved before an option existed (at its default) is the
    # same recipe; as plain YAML data where the saved one no longer parses (a plugin that is not installed).
    try:
        saved = parse_recipe(saved, source=str(saved_path)).to_dict()
    except (RecipeError, PluginError):
        pass
    changed = differences(yaml.safe_load(yaml.safe_dump(saved, sort_keys=False)), yaml.safe_load(dump_recipe(recipe)))
    if changed:
        return "conflict", f"{run_dir} was run with another recipe; it differs at {', '.join(changed)}"
    if run.is_finished():
        return "done", ""
    if run.last_checkpoint.is_file():
        return "resume", ""
    return "restart", ""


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


def default_out(study: Study) -> Path:
    """``runs/<study name>``."""
    return Path("runs") / study.name


def plan_study(study: Study, out: str | Path | None = None) -> list[StudyRun]:
    """Every variant × seed of ``study`` with its run directory and its state; changes nothing."""
    out = Path(out) if out is not None else default_out(study)
    runs = []
    for v in study.variants:
        for seed in study.seeds:
            run_dir = out / v.name / f"seed{seed}"
            state, detail = _state(run_dir, v.recipes[seed])
            runs.append(StudyRun(v.name, seed, run_dir, v.recipes[seed], state, detail))
    return runs


def _read_metrics(run: StudyRun) -> None:
    path = RunDir(run.run_dir).metrics_file
    try:
        run.metrics = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        run.status, run.error = "failed", f"{path} cannot be read: {exc}"
        run.metrics = None


def _check_out(study: Study, out: Path, force: bool) -> None:
    previous = out / "study.json"
    if previous.is_file() and not force:
        try:
            name = json.loads(previous.read_text()).get("name")
        except (OSError, ValueError, AttributeError):
            name = None
        if name != study.name:
            raise RunDirError(f"{out} holds the results of study {name!r}, not {study.name!r}; pass another "
                              f"--out, or --force to write over them")


def run_study(study: Study, out: str | Path | None = None, only: list[str] | None = None, force: bool = False,
              show_progress: bool = True, console: Any = None, progress_factory: Any = None,
              on_run: Any = None) -> StudyResult:
    """Run every selected variant × seed that is not done, then write the combined table.

    Runs in state ``done`` are skipped, ``resume`` ones continue from their checkpoint, ``restart`` ones start
    again; a run that fails with a :class:`~domadapt.errors.DomadaptError` is recorded (``status`` ``failed``) and
    the study goes on. The table uses every run that has finished, selected or not.

    Args:
        study: from :func:`load_study`.
        out: the study folder; default ``runs/<study name>``.
        only: run only these variants (the table still shows the others' finished runs).
        force: replace runs in state ``conflict`` (and earlier results of another study in ``out``).
        show_progress, console, progress_factory: passed to :func:`domadapt.api.fit`.
        on_run: called as ``on_run(run, event)`` with event ``"start"`` before a run and ``"end"`` after it (or
            after it is skipped), for progress reports.

    Raises:
        RunDirError: before anything runs, when a selected run is in state ``conflict`` and ``force`` is not set,
            naming the run directory and the differing keys.
        RecipeError: when ``table.protocols`` or ``table.metrics`` names something no finished run has.
    """
    out = Path(out) if out is not None else default_out(study)
    selected = select_variants(study, only)
    runs = plan_study(study, out)
    conflicts = [r for r in runs if r.variant in selected and r.state == "conflict"]
    if conflicts and not force:
        more = f" (and {len(conflicts) - 1} more run(s))" if len(conflicts) > 1 else ""
        raise RunDirError(f"{conflicts[0].detail}{more}; pass --force to replace it, or another --out")
    _check_out(study, out, force)
    for run in runs:
        if run.state == "done":
            run.status = "done"
            _read_metrics(run)
        elif run.variant not in selected or (run.state == "conflict" and not force):
            run.status = "skipped"
        else:
            if on_run:
                on_run(run, "start")
            t0 = time.perf_counter()
            try:
                fit(run.recipe, run.run_dir, resume=run.state == "resume",
                    force=run.state in ("restart", "conflict"), show_progress=show_progress, console=console,
                    progress_factory=progress_factory)
            except DomadaptError as exc:
                run.status, run.error = "failed", str(exc)
            else:
                run.status = "resumed" if run.state == "resume" else "ran"
                _read_metrics(run)
            run.wall_seconds = round(time.perf_counter() - t0, 2)
        if on_run and run.status != "skipped":
            on_run(run, "end")
    result = StudyResult(study, out, runs)
    result.write()
    return result


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _spread(values: list[float], own_std: float | None) -> tuple[float, float | None]:
    if len(values) >= 2:
        return statistics.fmean(values), statistics.stdev(values)
    return values[0], own_std


@dataclass
class StudyResult:
    """The runs of a study and the combined table.

    Attributes:
        study: the study.
        out: its folder.
        runs: every variant × seed, with ``status`` and (when finished) the run's ``metrics.json``.
    """

    study: Study
    out: Path
    runs: list[StudyRun]
    paths: list[Path] = field(default_factory=list)
    cells: dict[str, dict[str, dict[str, dict[str, Any]]]] = field(init=False, repr=False)
    protocols: list[str] = field(init=False)
    metrics: list[str] = field(init=False)

    def __post_init__(self) -> None:
        finished = [r for r in self.runs if r.metrics is not None]
        seen_p: list[str] = []
        seen_m: list[str] = []
        for r in finished:
            for protocol, row in (r.metrics.get("rows") or {}).items():
                if protocol not in seen_p:
                    seen_p.append(protocol)
                seen_m += [m for m in row if m not in seen_m]
        companions = {m for m in seen_m if m.endswith("_std") and m[:-4] in seen_m}
        self.protocols = self._pick(self.study.protocols, seen_p, "table.protocols", bool(finished))
        self.metrics = self._pick(self.study.metrics, [m for m in seen_m if m not in companions], "table.metrics",
                                  bool(finished), known=seen_m)
        self.cells = {}
        for v in self.study.variants:
            done = [r for r in finished if r.variant == v.name]
            table: dict[str, dict[str, dict[str, Any]]] = {}
            for protocol in self.protocols:
                for metric in self.metrics:
                    have = [(r.seed, row) for r in done
                            for row in [(r.metrics.get("rows") or {}).get(protocol) or {}]
                            if _is_number(row.get(metric))]
                    if not have:
                        continue
                    values = [float(row[metric]) for _, row in have]
                    own = have[0][1].get(f"{metric}_std") if len(have) == 1 else None
                    mean, std = _spread(values, float(own) if _is_number(own) else None)
                    table.setdefault(protocol, {})[metric] = {
                        "seeds": [s for s, _ in have], "values": values, "mean": mean, "std": std, "n": len(have)}
            self.cells[v.name] = table

    def _pick(self, asked: list[str] | None, seen: list[str], path: str, any_finished: bool,
              known: list[str] | None = None) -> list[str]:
        if asked is None:
            return seen
        known = seen if known is None else known
        for i, name in enumerate(asked):
            if any_finished and name not in known:
                raise RecipeError(f"no finished run has {name!r}; they have: {', '.join(known) or 'nothing'}",
                                  f"{path}[{i}]", str(self.study.path))
        return list(asked)

    @property
    def failures(self) -> list[StudyRun]:
        """The runs that failed in this invocation."""
        return [r for r in self.runs if r.status == "failed"]

    def _label(self, v: Variant) -> str:
        n = sum(1 for r in self.runs if r.variant == v.name and r.metrics is not None)
        return v.label if n == len(self.study.seeds) else f"{v.label} ({n}/{len(self.study.seeds)} seeds)"

    def _cell(self, cell: dict[str, Any] | None) -> str:
        if cell is None:
            return "-"
        d = self.study.decimals
        if cell["std"] is None:
            return f"{cell['mean']:.{d}f}"
        return f"{cell['mean']:.{d}f} ± {cell['std']:.{d}f}"

    def rows(self) -> list[tuple[str, str | None, list[str]]]:
        """The table's rows as ``(label, protocol title or None, formatted cells)``, one per variant (× protocol
        when the table keeps several protocols)."""
        out = []
        several = len(self.protocols) > 1
        titles = self.study.protocol_titles
        unrun = self._unrun()
        for v in self.study.variants:
            if v.name in unrun:
                continue  # not run by default and never run: the caption names it
            shown: set[str | None] = set()
            for protocol in self.protocols:
                cells = self.cells[v.name].get(protocol, {})
                if several and not cells and any(self.cells[v.name].get(p) for p in self.protocols):
                    continue  # a protocol this variant does not run (raw images of a translation baseline)
                title = titles.get(protocol) or PROTOCOL_TITLES.get(protocol, protocol) if several else None
                if not cells and title in shown:
                    continue  # a variant without figures: one empty row per protocol title
                shown.add(title)
                out.append((self._label(v), title, [self._cell(cells.get(m)) for m in self.metrics]))
        return out

    def _unrun(self) -> list[str]:
        """The variants marked ``default: false`` that have no figures yet (left out of the table)."""
        return [v.name for v in self.study.variants if not v.default and not any(self.cells[v.name].values())]

    def _header(self) -> list[str]:
        return ["variant"] + (["protocol"] if len(self.protocols) > 1 else []) + self.metrics

    def _caption(self) -> str:
        seeds = ", ".join(str(s) for s in self.study.seeds)
        spread = "mean ± sample standard deviation over seeds" if len(self.study.seeds) > 1 else "seed"
        caption = f"{spread} {seeds}; study {self.study.name}, base recipe {self.study.recipe_path}"
        unrun = self._unrun()
        if unrun:
            caption += f"; not run (default: false, run with --only): {', '.join(unrun)}"
        return caption

    def table(self) -> Any:
        """The combined table as a :class:`rich.table.Table`."""
        from rich.table import Table

        table = Table(title=self.study.title or self.study.name, caption=self._caption())
        for i, col in enumerate(self._header()):
            table.add_column(col, justify="left" if i < len(self._header()) - len(self.metrics) else "right")
        for label, protocol, cells in self.rows():
            table.add_row(label, *([protocol] if protocol else []), *cells)
        return table

    def markdown(self) -> str:
        """The combined table as Markdown, headed by the study's title."""
        header = self._header()
        lines = [f"## {self.study.title or self.study.name}", "",
                 "| " + " | ".join(header) + " |",
                 "|" + "|".join("---" if i < len(header) - len(self.metrics) else "---:"
                                for i in range(len(header))) + "|"]
        for label, protocol, cells in self.rows():
            lines.append("| " + " | ".join([label, *([protocol] if protocol else []), *cells]) + " |")
        return "\n".join(lines + ["", self._caption().capitalize() + ".", ""])

    def csv(self) -> str:
        """The combined table as CSV: unformatted means, ``<metric>_std`` and ``<metric>_n`` columns."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(["variant", "label", "protocol"]
                        + [c for m in self.metrics for c in (m, f"{m}_std", f"{m}_n")])
        for v in self.study.variants:
            for protocol in self.protocols:
                row: list[Any] = [v.name, v.label, protocol]
                for m in self.metrics:
                    cell = self.cells[v.name].get(protocol, {}).get(m)
                    row += ["", "", 0] if cell is None else [cell["mean"], "" if cell["std"] is None else cell["std"],
                                                             cell["n"]]
                writer.writerow(row)
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        """Everything ``study.json`` holds: the table's cells and every run's rows, state and timings."""
        variants = []
        for v in self.study.variants:
            runs = []
            for r in (r for r in self.runs if r.variant == v.name):
                m = r.metrics or {}
                runs.append({"seed": r.seed, "run_dir": str(r.run_dir), "state": r.state, "status": r.status,
                             "error": r.error or None, "rows": m.get("rows"),
                             "train_seconds": m.get("train_seconds"), "task_seconds": m.get("task_seconds"),
                             "wall_seconds": r.wall_seconds})
            variants.append({"name": v.name, "label": v.label, "table": self.cells[v.name], "runs": runs})
        return {"name": self.study.name, "title": self.study.title, "study_file": str(self.study.path),
                "recipe": str(self.study.recipe_path), "seeds": self.study.seeds, "out": str(self.out),
                "protocols": self.protocols, "metrics": self.metrics, "variants": variants}

    def write(self) -> list[Path]:
        """Write ``study.md``, ``study.csv`` and ``study.json`` into the study folder, each atomically."""
        self.out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, text in (("study.md", self.markdown()), ("study.csv", self.csv())):
            path = self.out / name
            tmp = path.with_name(f".{name}.tmp")
            tmp.write_text(text)
            tmp.replace(path)
            paths.append(path)
        write_json(self.out / "study.json", self.to_dict())
        self.paths = paths + [self.out / "study.json"]
        return self.paths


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
