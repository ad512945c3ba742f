"""Running a study: every selected variant × seed that is not done, one after another through
:func:`domadapt.api.fit` (resuming the interrupted ones), or ``jobs`` at a time in worker processes that share the
CPU's cores between them; each failure recorded and the study going on; then the combined table written.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import yaml

from ..api import fit
from ..errors import DomadaptError, RecipeError, RunDirError
from ..recipe import dump_recipe, parse_recipe
from ..rundir import RunDir
from .plan import StudyRun, default_out, plan_study
from .spec import Study, select_variants
from .table import StudyResult

__all__ = ["run_study", "cores_available", "threads_per_job"]


def cores_available() -> int:
    """The cores this process may run on (its CPU affinity where the system says, else the CPU count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def threads_per_job(jobs: int, cores: int | None = None) -> int:
    """The torch threads each of ``jobs`` concurrent runs gets: the cores shared evenly, at least one."""
    return max(1, (cores or cores_available()) // max(1, jobs))


class _Milestones:
    """Says ``what: k of total`` each time ``k`` passes another ``1 / parts`` of ``total`` (and at the end)."""

    def __init__(self, emit: Any, what: str, total: int, parts: int, done: int = 0):
        self.emit, self.what, self.total, self.parts = emit, what, max(1, int(total)), parts
        self.done = done
        self.said = self.done * parts // self.total

    def advance(self, n: int = 1) -> None:
        self.done += n
        part = min(self.done, self.total) * self.parts // self.total
        if part > self.said:
            self.said = part
            self.emit(f"{self.what}: {min(self.done, self.total)} of {self.total}")


class _LineProgress:
    """A task's progress (``progress(description, total)`` with ``advance()``) as a line at each quarter."""

    def __init__(self, emit: Any, description: str, total: int):
        self.milestones = _Milestones(emit, description, total, 4)

    def __enter__(self) -> _LineProgress:
        return self

    def advance(self, n: int = 1) -> None:
        self.milestones.advance(n)

    def __exit__(self, *exc: Any) -> None:
        return None


def _training_lines(emit: Any):
    """A trainer callback saying the training's progress in lines, at each tenth of its steps."""
    from ..train.callbacks import Callback

    class TrainingLines(Callback):
        milestones: _Milestones | None = None

        def on_fit_start(self, trainer: Any, step: int) -> None:
            total = trainer.recipe.train.epochs * trainer.steps_per_epoch
            self.milestones = _Milestones(emit, "training steps", total, 10, done=step)

        def on_record(self, trainer: Any, step: int, record: dict[str, Any]) -> None:
            if self.milestones is not None and step > self.milestones.done:
                self.milestones.advance(step - self.milestones.done)

    return TrainingLines()


def _fit_in_worker(recipe_yaml: str, origin: str, run_dir: str, resume: bool, force: bool, threads: int,
                   key: int, lines: Any) -> tuple[str, str]:
    """One run in a worker process with ``threads`` torch threads; its log lines and progress go to the queue
    ``lines`` as ``(key, line)``. Returns (status, error)."""
    import torch

    torch.set_num_threads(threads)

    def emit(line: Any) -> None:
        lines.put((key, str(line)))

    recipe = parse_recipe(yaml.safe_load(recipe_yaml), origin=origin)
    try:
        fit(recipe, run_dir, resume=resume, force=force, show_progress=False, log=emit,
            progress_factory=lambda description, total: _LineProgress(emit, description, total),
            callbacks=[_training_lines(emit)])
    except DomadaptError as exc:
        return "failed", str(exc)
    return ("resumed" if resume else "ran"), ""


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
              on_run: Any = None, jobs: int = 1, launcher: str = "local", cluster: str | None = None,
              launcher_parameters: dict[str, Any] | None = None) -> StudyResult:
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
        jobs: how many runs at a time. Above 1 each run is a worker process (spawned, so nothing of this
            process's state is shared) with the cores shared between them (:func:`threads_per_job`) and no
            progress bars: each line it logs, and its progress at each tenth of its training steps and each
            quarter of a task's loops, is reported as ``on_run(run, "log")`` (the line is ``run.log[-1]``). The
            runs' results are the same as one at a time, up to the float rounding that a different thread count
            can change. Memory adds up: each run's estimate holds for it alone.
        launcher: ``local`` (this machine: one at a time, or ``jobs`` at a time) or ``submitit``: every run a job
            of a cluster engine (:mod:`~domadapt.study.launchers`; ``jobs`` is then the scheduler's business).
        cluster, launcher_parameters: for ``submitit``: its executor (``slurm``, ``local``, ``debug``; ``None``:
            Slurm where available, else local) and the executor's parameters (``timeout_min``,
            ``slurm_partition``, ``gpus_per_node``, ``cpus_per_task``, ...).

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
    todo = []
    for run in runs:
        if run.state == "done":
            run.status = "done"
            _read_metrics(run)
        elif run.variant not in selected or (run.state == "conflict" and not force):
            run.status = "skipped"
        else:
            todo.append(run)
            continue
        if on_run and run.status != "skipped":
            on_run(run, "end")
    if launcher == "submitit":
        from .launchers import run_submitit

        if todo:
            run_submitit(todo, out, cluster, dict(launcher_parameters or {}), on_run, _read_metrics)
    elif launcher != "local":
        raise RecipeError(f"--launcher {launcher!r} is not one of local, submitit")
    elif jobs > 1 and len(todo) > 1:
        _run_concurrently(todo, jobs, on_run)
    else:
        for run in todo:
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
            if on_run:
                on_run(run, "end")
    result = StudyResult(study, out, runs)
    result.write()
    return result


def _run_concurrently(todo: list[StudyRun], jobs: int, on_run: Any) -> None:
    """Run ``todo`` in ``jobs`` spawned worker processes, in the plan's order, each as :func:`run_study` would;
    each line a run logs (and its progress, at each tenth of its training and each quarter of a task's loop) is
    added to its ``log`` and reported as it comes, as ``on_run(run, "log")``."""
    threads = threads_per_job(jobs)
    context = multiprocessing.get_context("spawn")
    pending = list(enumerate(todo))
    started: dict[Any, tuple[StudyRun, float]] = {}

    def drain(queue: Any) -> None:
        while True:
            try:
                key, line = queue.get_nowait()
            except Exception:  # queue.Empty, from the manager's proxy
                return
            run = todo[key]
            run.log.append(line)
            if on_run:
                on_run(run, "log")

    with context.Manager() as manager, ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        queue = manager.Queue()
        try:
            while pending or started:
                while pending and len(started) < jobs:
                    key, run = pending.pop(0)
                    if on_run:
                        on_run(run, "start")
                    future = pool.submit(_fit_in_worker, dump_recipe(run.recipe), str(run.run_dir / "recipe.yaml"),
                                         str(run.run_dir), run.state == "resume",
                                         run.state in ("restart", "conflict"), threads, key, queue)
                    started[future] = (run, time.perf_counter())
                done, _ = wait(list(started), timeout=0.5, return_when=FIRST_COMPLETED)
                drain(queue)
                for future in done:
                    run, t0 = started.pop(future)
                    try:
                        run.status, run.error = future.result()
                    except Exception as exc:  # a worker that died (killed, out of memory) fails its run only
                        run.status, run.error = "failed", f"the worker process failed: {type(exc).__name__}: {exc}"
                    drain(queue)
                    if run.status != "failed":
                        _read_metrics(run)
                    run.wall_seconds = round(time.perf_counter() - t0, 2)
                    if on_run:
                        on_run(run, "end")
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
