"""The ``domadapt`` command line.

Every error a user can cause ends as one readable line on stderr and a non-zero exit code, never a traceback
(``DOMADAPT_DEBUG=1`` shows the traceback of an unexpected error).
"""

from __future__ import annotations

import functools
import os
import sys
import traceback
import warnings
from pathlib import Path
from typing import Annotated, Optional

import typer
import yaml
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .errors import DomadaptDeprecationWarning, DomadaptError, Interrupted, RecipeError

app = typer.Typer(no_args_is_help=True, add_completion=False,
                  help="Learn domain-invariant image representations from unpaired data and evaluate task heads "
                       "across domains.")
recipes_app = typer.Typer(no_args_is_help=True, help="Work with recipes.")
app.add_typer(recipes_app, name="recipes")

console = Console()
err_console = Console(stderr=True)


def _print_table(table) -> None:
    """Print a results table at its natural width when the console is narrower (80 columns in a pipe or a CI
    log): a wide table (Table II has twelve columns) stays one line per row instead of wrapping every cell. A title
    longer than the table is printed as one line of its own above it (rich would wrap it to the table's width)."""
    from rich.measure import Measurement

    natural = Measurement.get(console, console.options.update(max_width=1000), table).maximum
    title = table.title
    if title is not None:
        heading = console.render_str(title) if isinstance(title, str) else title
        if heading.cell_len > natural:
            console.print(heading, style=table.title_style or "table.title", soft_wrap=True, highlight=False)
            table.title = None
    narrow = console.width
    if natural > narrow:
        console.width = natural
    try:
        console.print(table)
    finally:
        console.width = narrow
        table.title = title


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A renamed name used under its old one is one line on stderr (``deprecated: ...``); other warnings as usual."""
    if issubclass(category, DomadaptDeprecationWarning):
        err_console.print(f"deprecated: {message}", markup=False, highlight=False, soft_wrap=True)
    else:
        _PLAIN_SHOWWARNING(message, category, filename, lineno, file, line)


_PLAIN_SHOWWARNING = warnings.showwarning


def _friendly(fn):
    """Turn domadapt errors into one line on stderr and exit code 1 (2 for unexpected errors); deprecation
    warnings into one line each."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("default", DomadaptDeprecationWarning)
                warnings.showwarning = _show_warning
                return fn(*args, **kwargs)
        except Interrupted as exc:  # stopped by a signal after writing its checkpoint
            err_console.print(f"interrupted: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(128 + exc.signum) from None
        except DomadaptError as exc:
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", markup=True, highlight=False,
                              soft_wrap=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print("interrupted; a run that wrote a checkpoint keeps it (continue with --resume)")
            raise typer.Exit(130) from None
        except (typer.Exit, typer.Abort):
            raise
        except Exception as exc:  # a bug: say so in one line unless debugging
            if os.environ.get("DOMADAPT_DEBUG"):
                traceback.print_exc()
            err_console.print(f"[bold red]internal error:[/] {type(exc).__name__}: {escape(str(exc))} "
                              f"(set DOMADAPT_DEBUG=1 for the traceback)", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper


class _TaskProgress:
    """A small progress context for task heads, drawn with rich."""

    def __init__(self, description: str, total: int, enabled: bool = True):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
        self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TimeRemainingColumn(), console=console, disable=not enabled)
        self.description, self.total = description, total

    def __enter__(self):
        self.progress.__enter__()
        self.task = self.progress.add_task(self.description, total=self.total)
        return self

    def advance(self, n: int = 1):
        self.progress.advance(self.task, n)

    def __exit__(self, *exc):
        self.progress.__exit__(*exc)


def _log(message: str) -> None:
    console.print(message, highlight=False, markup=False, soft_wrap=True)


def _progress_factory(quiet: bool):
    return lambda description, total: _TaskProgress(description, total, enabled=not quiet)


@app.command()
@_friendly
def fit(
    recipe: Annotated[Path, typer.Argument(help="The recipe YAML file.", exists=True, dir_okay=False)],
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="Override a recipe value: key.path=value "
                                                                    "(repeatable).")] = None,
    out: Annotated[Optional[Path], typer.Option(help="Run directory (default: runs/<recipe name>).")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --out from its checkpoint.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
    force_memory: Annotated[bool, typer.Option("--force-memory", help="Run even when one training step is "
                                                                      "estimated to need more memory than is "
                                                                      "free.")] = False,
    check: Annotated[bool, typer.Option("--check", help="First run the conformance kit's checks of every plugin "
                                                        "the recipe names, with its options (tiny runs, "
                                                        "seconds to minutes); stop at a broken contract.")] = False,
):
    """Train the recipe's method, then fit and evaluate its task head; prints the paper-style table."""
    from .api import fit as run_fit
    from .recipe import load_recipe
    from .rundir import RunDir

    r = load_recipe(recipe, set_ or [])
    if check and int(os.environ.get("RANK", "0")) == 0:
        import tempfile

        from .testing.recipe_check import check_recipe_plugins

        with tempfile.TemporaryDirectory(prefix="domadapt-check-") as workdir:
            check_recipe_plugins(r, workdir, log=_log)
    result = run_fit(r, out, resume=resume, force=force, show_progress=not quiet, console=console,
                     progress_factory=_progress_factory(quiet), log=_log, force_memory=force_memory)
    if int(os.environ.get("RANK", "0")) != 0:
        return
    console.print(f"trained {r.method.name} in {result.train_seconds:.1f} s; run directory: {result.run_dir}")
    if result.task is not None:
        _print_table(result.task.table(r.method.name))
        console.print(f"task {result.task.task} took {result.task_seconds:.1f} s; "
                      f"metrics in {RunDir(result.run_dir).metrics_file}")
    if result.report is not None:
        total = result.train_seconds + result.task_seconds
        share = f", {100 * result.report_seconds / total:.1f} % of the run" if total > 0 else ""
        console.print(f"report: {result.report} ({result.report_seconds:.1f} s{share})", highlight=False)


@app.command("eval")
@_friendly
def eval_(
    task: Annotated[str, typer.Option(help="The task to evaluate (e.g. classification, place_recognition).")],
    run: Annotated[Path, typer.Option(help="A finished run directory.", exists=True, file_okay=False)],
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="Change a task or data option: task.KEY=VALUE "
                                                                    "or data.KEY=VALUE (repeatable).")] = None,
    out: Annotated[Optional[Path], typer.Option(help="Results JSON (default: RUN/eval_<task>.json); the task's "
                                                     "files go in the folder of the same name.")] = None,
    device: Annotated[str, typer.Option(help="cpu, cuda or auto.")] = "auto",
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
):
    """Re-evaluate a finished run's method with a task head, from its checkpoint (optionally with other task
    options, or on other data)."""
    from .api import evaluate, load_run_recipe

    _check_device(device)
    target = out if out is not None else run / f"eval_{task}.json"
    result = evaluate(run, task, device, progress_factory=_progress_factory(quiet), overrides=set_ or [],
                      out=target, log=_log)
    _print_table(result.table(load_run_recipe(run).method.name))
    console.print(f"written {target}")


@app.command()
@_friendly
def extract(
    run: Annotated[Path, typer.Option(help="A finished run directory.", exists=True, file_okay=False)],
    domain: Annotated[str, typer.Option(help="The domain of the images: A (source) or B (target).")],
    images: Annotated[Path, typer.Option(help="An image file or a folder of images.", exists=True)],
    out: Annotated[Path, typer.Option(help="Where to write the PNG files.")],
    device: Annotated[str, typer.Option(help="cpu, cuda or auto.")] = "auto",
    force: Annotated[bool, typer.Option("--force", help="Write into a non-empty output folder.")] = False,
):
    """Write the method's encoding (for MDI: the invariant image) of each image as PNG."""
    from .api import extract as run_extract

    _check_device(device)
    written = run_extract(run, domain, images, out, device, force)
    console.print(f"wrote {len(written)} image(s) to {out}")


def _launcher_parameters(launcher: str, settings: list[str] | None, cluster: str | None) -> dict:
    """``--launcher-set KEY=VALUE`` as a mapping (values read as YAML); one line for a bad one."""
    if launcher not in ("local", "submitit"):
        raise RecipeError(f"--launcher {launcher!r} is not one of local, submitit")
    if launcher == "local" and (settings or cluster):
        raise RecipeError("--launcher-set and --cluster apply to --launcher submitit only")
    parameters = {}
    for item in settings or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise RecipeError(f"--launcher-set {item!r}: expected KEY=VALUE (e.g. timeout_min=240)")
        try:
            parameters[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise RecipeError(f"--launcher-set {item!r}: the value is not YAML") from None
    return parameters


@app.command()
@_friendly
def study(
    study_file: Annotated[Path, typer.Argument(metavar="STUDY", help="The study YAML file.", exists=True,
                                               dir_okay=False)],
    out: Annotated[Optional[Path], typer.Option(help="The study folder (default: runs/<study name>).")] = None,
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Run only this variant (repeatable or "
                                                                     "comma-separated).")] = None,
    seeds: Annotated[Optional[list[str]], typer.Option("--seeds", help="Run these seeds instead of the study's "
                                                                       "(repeatable or comma-separated).")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="List the runs and their state; run nothing.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace runs that were made from another recipe.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Runs at a time, each a process with an even "
                                                                   "share of the cores (no progress bars).")] = 1,
    launcher: Annotated[str, typer.Option(help="local (this machine) or submitit (every run a job of a cluster "
                                               "engine: Slurm, or submitit's local / debug executor).")] = "local",
    cluster: Annotated[Optional[str], typer.Option(help="With --launcher submitit: slurm, local or debug "
                                                        "(default: Slurm where sbatch is found, else local).")] = None,
    launcher_set: Annotated[Optional[list[str]], typer.Option(
        "--launcher-set", help="With --launcher submitit: an executor parameter KEY=VALUE (timeout_min=240, "
                               "slurm_partition=gpu, gpus_per_node=1, cpus_per_task=8); repeatable.")] = None,
):
    """Run every variant x seed of a study that is not done yet, and write its combined table (docs/studies.md)."""
    from rich.markup import escape

    from .study import load_study, parse_seeds, plan_study, run_study, select_variants, split_list

    s = load_study(study_file, parse_seeds(seeds))
    selected = split_list(only)
    if dry_run:
        chosen = select_variants(s, selected)
        table = Table(title=f"study {s.name}: {len(s.variants)} variant(s) x {len(s.seeds)} seed(s)")
        for col in ("variant", "seed", "run directory", "state"):
            table.add_column(col)
        notes = []
        for r in plan_study(s, out):
            state = r.state if r.variant in chosen else "not selected"
            if r.variant not in chosen and not selected and not s.variant(r.variant).default:
                state = f"not run by default (--only {r.variant})"
            table.add_row(r.variant, str(r.seed), str(r.run_dir), state)
            if r.detail:
                notes.append(r.detail)
        console.print(table)
        for note in notes:
            _log(f"conflict: {note}")
        return

    def report(run, event):
        if event == "start":
            how = {"resume": "resuming", "restart": "restarting", "conflict": "replacing"}.get(run.state, "running")
            _log(f"{run.variant} seed {run.seed}: {how} in {run.run_dir}")
        elif event == "log":
            _log(f"{run.variant} seed {run.seed}: {run.log[-1]}")
        elif run.status == "failed":
            _log(f"{run.variant} seed {run.seed}: failed")
        else:
            took = f" in {run.wall_seconds:.1f} s" if run.wall_seconds is not None else ""
            _log(f"{run.variant} seed {run.seed}: {run.status}{took}")

    parameters = _launcher_parameters(launcher, launcher_set, cluster)
    if jobs > 1 and launcher == "local":
        from .study import threads_per_job

        _log(f"{jobs} runs at a time, {threads_per_job(jobs)} thread(s) each")
    result = run_study(s, out, only=selected, force=force, show_progress=not quiet, console=console,
                       progress_factory=_progress_factory(quiet), on_run=report, jobs=jobs, launcher=launcher,
                       cluster=cluster, launcher_parameters=parameters)
    _print_table(result.table())
    finished = [run.run_dir for run in result.runs if run.metrics is not None]
    if finished:  # one HTML report comparing the study's finished runs
        from .report import write_report

        try:
            result.paths.append(write_report(finished, result.out / "report.html"))
        except Exception as exc:  # the study's runs and tables are written; a report that fails is said
            _log(f"the study's report could not be written ({type(exc).__name__}: {exc})")
    _log(f"written {', '.join(str(p) for p in result.paths)}")
    for run in result.failures:
        err_console.print(f"[bold red]error:[/] {run.variant} seed {run.seed} ({run.run_dir}): "
                          f"{escape(run.error)}", highlight=False, soft_wrap=True)
    if result.failures:
        raise typer.Exit(1)


@app.command()
@_friendly
def report(
    runs: Annotated[list[Path], typer.Argument(metavar="RUN_DIR...", help="One run directory, or several (a "
                                                                         "study's) to compare.")],
    out: Annotated[Optional[Path], typer.Option(help="The HTML file (default: RUN_DIR/report.html; for several "
                                                     "runs, report.html in the folder holding them).")] = None,
):
    """Write the HTML report of a run (or one comparing several): table, labelled samples, losses, the task's
    figures, the recipe; one self-contained file to open in a browser."""
    from .errors import RunDirError
    from .report import write_report

    for run in runs:
        if not run.is_dir():
            raise RunDirError(f"{run} is not a folder")
    path = write_report(runs, out)
    console.print(f"written {path}", highlight=False)


def _check_device(device: str) -> None:
    from .errors import RecipeError
    if device not in ("auto", "cpu", "cuda"):
        raise RecipeError(f"unknown device {device!r}; expected auto, cpu or cuda", "--device")


@app.command()
@_friendly
def plugins():
    """List every registered plugin by group with its distribution, and the broken ones with their error."""
    from . import registry

    ok, bad = registry.check_all()
    table = Table(title="domadapt plugins")
    for col in ("group", "name", "distribution"):
        table.add_column(col)
    for rec in sorted(ok, key=lambda r: (r.group, r.name)):
        table.add_row(rec.group, rec.name, rec.distribution)
    console.print(table)
    if bad:
        err_console.print(f"[bold red]{len(bad)} broken plugin(s):[/]")
        for rec in bad:
            err_console.print(f"  {rec.group} {rec.name} ({rec.distribution}): {rec.error}", highlight=False,
                              soft_wrap=True)


@recipes_app.command("check")
@_friendly
def recipes_check(
    recipe: Annotated[Path, typer.Argument(help="The recipe YAML file.", exists=True, dir_okay=False)],
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="Override: key.path=value.")] = None,
    show: Annotated[bool, typer.Option("--show", help="Print the resolved recipe.")] = False,
):
    """Validate a recipe (every key, type, value and plugin) without running it."""
    from .recipe import dump_recipe, load_recipe

    r = load_recipe(recipe, set_ or [])
    losses = ", ".join(f"{s.name}×{s.weight:g}" for s in r.losses) or "none"
    if r.data.domains is None:
        domains = f"{r.source.name} → {r.target.name}"
    else:  # named domains: each with its source; the task's source and target named
        domains = (", ".join(f"{s.domain} ({s.name})" for s in r.domains)
                   + f" (the task: {r.source_domain} → {r.target_domain})")
    console.print(f"ok: {r.name}: {domains}, method {r.method.name}, losses {losses}, "
                  f"task {r.task.name if r.task else 'none'}", highlight=False)
    if show:
        console.print(dump_recipe(r), highlight=False, markup=False)


def _write_catalog(out: Optional[Path], distribution: Optional[str]) -> None:
    from .catalog import render_catalog, render_distribution_catalog, write_catalog, write_distribution_catalog

    if distribution is not None:
        if out is None:
            sys.stdout.write(render_distribution_catalog(distribution))
            return
        written = write_distribution_catalog(distribution, out)
        console.print(f"written {written}", highlight=False, markup=False, soft_wrap=True)
        return
    if out is None:
        sys.stdout.write(render_catalog())
        return
    console.print(f"written {write_catalog(out)}", highlight=False, markup=False, soft_wrap=True)


_CATALOG_OUT = typer.Option(help="Write the Markdown here (docs/catalog.md) instead of printing it.", dir_okay=False)
_CATALOG_DISTRIBUTION = typer.Option(help="Instead, the catalog of the plugins this installed distribution declares "
                                          "(a plugin package's own options tables).")


@recipes_app.command("catalog")
@_friendly
def recipes_catalog(
    out: Annotated[Optional[Path], _CATALOG_OUT] = None,
    distribution: Annotated[Optional[str], _CATALOG_DISTRIBUTION] = None,
):
    """Print (or write) the catalog of recipes and plugins: every section, key, type, default, bound and
    description of a recipe and of each plugin's options, generated from the schema; with --distribution, the
    options tables of the plugins that one installed distribution declares."""
    _write_catalog(out, distribution)


@recipes_app.command("reference", hidden=True)
@_friendly
def recipes_reference(
    out: Annotated[Optional[Path], _CATALOG_OUT] = None,
    distribution: Annotated[Optional[str], _CATALOG_DISTRIBUTION] = None,
):
    """The former name of ``recipes catalog``."""
    from .errors import deprecated

    deprecated("`domadapt recipes reference` is now `domadapt recipes catalog`")
    _write_catalog(out, distribution)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
