"""Studies: one paper table from several trained models.

A study file names a base recipe, an ordered set of named *variants* (each a set of overrides on the base recipe)
and the seeds to run each with. Every variant × seed is one ordinary run directory, ``<out>/<variant>/seed<N>``,
made by :func:`domadapt.api.fit`; the task rows of all runs are combined into one table whose cells are the mean
± sample standard deviation over seeds (``study.md``, ``study.csv``, ``study.json``).

A study can be stopped and started again at will: a finished run whose saved recipe is the variant's is skipped,
an interrupted one is resumed from its checkpoint, and a run directory made from a different recipe is refused
(naming the keys that differ) unless ``force`` is set. See ``docs/studies.md``.

The package: :mod:`~domadapt.study.spec` (the study file), :mod:`~domadapt.study.plan` (each run's folder and
state), :mod:`~domadapt.study.runner` (running them), :mod:`~domadapt.study.table` (the combined table).
"""

from __future__ import annotations

from .plan import StudyRun, default_out, plan_study
from .runner import run_study, threads_per_job
from .spec import Study, Variant, load_study, parse_seeds, select_variants, split_list, variant_overrides
from .table import StudyResult

__all__ = ["Study", "Variant", "StudyRun", "StudyResult", "load_study", "plan_study", "run_study",
           "variant_overrides", "select_variants", "default_out", "parse_seeds", "split_list", "threads_per_job"]
