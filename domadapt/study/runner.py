"""Running a study: every selected variant × seed that is not done, one after another through
:func:`domadapt.api.fit` (resuming the interrupted ones), each failure recorded and the study going on; then the
combined table written.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from ..api import fit
from ..errors import DomadaptError, RunDirError
from ..rundir import RunDir
from .plan import StudyRun, default_out, plan_study
from .spec import Study, select_variants
from .table import StudyResult

__all__ = ["run_study"]


def _read_metrics(run: StudyRun) -> None:
    try:
        run.metrics = RunDir(run.run_dir).read_metrics()
    except RunDirError as exc:
        run.status, run.error = "failed", str(exc)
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
