"""Running a study's runs as jobs of a cluster engine: submitit (Slurm, or submitit's local and debug executors).

Each run that is not done becomes one job. The job decides when it starts whether its run directory is to be
resumed (a checkpoint and no result), restarted or is already done, so a job that the scheduler preempted or timed
out and submitit requeued (:meth:`_StudyJob.checkpoint`) resumes from the run's last checkpoint, and a study
submitted again skips the finished runs as the local launcher does. The parent process waits for the jobs, says
each one's start and end with the path of its log, and then writes the combined table; a job that fails fails its
run alone.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import yaml

from ..errors import DomadaptError, RecipeError
from ..recipe import dump_recipe, parse_recipe
from .plan import StudyRun

__all__ = ["CLUSTERS", "submitit_available", "run_submitit"]

CLUSTERS = ("slurm", "local", "debug")  # submitit's executors: a Slurm cluster, local processes, in-process


def submitit_available() -> bool:
    """Whether the submitit package can be imported."""
    import importlib.util

    return importlib.util.find_spec("submitit") is not None


class _StudyJob:
    """One run as a submitit job (a picklable callable); requeued on preemption or timeout, it resumes."""

    def __init__(self, recipe_yaml: str, origin: str, run_dir: str, force: bool, threads: int | None):
        self.recipe_yaml, self.origin, self.run_dir, self.force, self.threads = (recipe_yaml, origin, run_dir,
                                                                                  force, threads)

    def __call__(self) -> tuple[str, str]:
        from ..api import fit
        from .plan import _state

        if self.threads:
            import torch

            torch.set_num_threads(self.threads)
        recipe = parse_recipe(yaml.safe_load(self.recipe_yaml), origin=self.origin)
        state, detail = _state(Path(self.run_dir), recipe)
        if state == "done":
            return "done", ""
        if state == "conflict" and not self.force:
            return "failed", detail
        try:
            fit(recipe, self.run_dir, resume=state == "resume", force=state in ("restart", "conflict"),
                show_progress=False)
        except DomadaptError as exc:
            return "failed", str(exc)
        return ("resumed" if state == "resume" else "ran"), ""

    def checkpoint(self, *args: Any, **kwargs: Any) -> Any:
        """Called by submitit on preemption or timeout: resubmit this job (the run resumes from its checkpoint;
        the trainer writes one every ``train.checkpoint_every`` steps)."""
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, *args, **kwargs)


def run_submitit(todo: list[StudyRun], out: Path, cluster: str | None, parameters: dict[str, Any],
                 on_run: Any, read_metrics: Any, poll_seconds: float = 2.0) -> None:
    """Submit every run of ``todo`` as a submitit job and wait for them all.

    Args:
        out: the study folder; the jobs' logs go to ``out/jobs/<job id>_*``.
        cluster: ``slurm``, ``local`` or ``debug`` (submitit's executors), or ``None`` for submitit's choice (Slurm
            where ``sbatch`` is found, else local).
        parameters: the executor's parameters, as submitit names them (``timeout_min``, ``cpus_per_task``,
            ``gpus_per_node``, ``mem_gb``, ``slurm_partition``, ...); ``cpus_per_task`` also sets each job's torch
            threads.
        on_run: as for :func:`~domadapt.study.runner.run_study`; a ``"log"`` event carries the job's id and log
            path as ``run.log[-1]``.
        read_metrics: called with each run that did not fail, before its ``"end"`` event.

    Raises:
        RecipeError: submitit is not installed, ``cluster`` is not one of :data:`CLUSTERS`, or an executor
            parameter is refused (naming it).
    """
    if not submitit_available():
        raise RecipeError("the submitit launcher needs the submitit package: pip install 'domadapt[cluster]' "
                          "(or pip install submitit)")
    import submitit

    if cluster is not None and cluster not in CLUSTERS:
        raise RecipeError(f"--cluster {cluster!r} is not one of {', '.join(CLUSTERS)}")
    executor = submitit.AutoExecutor(folder=out / "jobs" / "%j", cluster=cluster)
    try:
        executor.update_parameters(name="domadapt-study", **parameters)
    except Exception as exc:  # submitit names the parameter it does not know
        raise RecipeError(f"--launcher-set: the {executor.cluster} executor refused the parameters "
                          f"{parameters!r}: {exc}") from None
    threads = parameters.get("cpus_per_task")
    jobs = []
    for run in todo:
        job = executor.submit(_StudyJob(dump_recipe(run.recipe), str(run.run_dir / "recipe.yaml"), str(run.run_dir),
                                        run.state == "conflict", threads))
        jobs.append((run, job, time.perf_counter()))
        if on_run:
            on_run(run, "start")
            run.log.append(f"job {job.job_id}, log {job.paths.stdout}")
            on_run(run, "log")
    waiting = list(jobs)
    while waiting:
        still = []
        for run, job, t0 in waiting:
            if not job.done():
                still.append((run, job, t0))
                continue
            try:
                run.status, run.error = job.result()
            except Exception as exc:  # the job died (killed, out of memory, a node lost): its run fails alone
                first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
                run.status, run.error = "failed", f"job {job.job_id} failed ({first}); its log: {job.paths.stderr}"
            if run.status != "failed":
                read_metrics(run)
            run.wall_seconds = round(time.perf_counter() - t0, 2)
            if on_run:
                on_run(run, "end")
        waiting = still
        if waiting:
            time.sleep(poll_seconds)
