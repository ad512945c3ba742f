"""The disentanglement task: how much of each latent factor each of FDN's two codes carries.

FDN (Tang et al., "Adversarial feature disentanglement for place recognition across changing appearance") splits
an image into a place code and an appearance code. On data whose factors are known, this task measures the split
on every domain's ``test`` split, with anything fitted (CCA weights, probes) fitted on the ``train`` split's codes
only. Which measurement runs follows from the items' targets:

* latents ``{"place": s, "appearance": a}`` (the ``linear_gaussian`` source): the canonical correlations between
  each code and each latent, pooled over the domains; rows ``place_code`` / ``appearance_code``, columns
  ``cc_place_latent`` / ``cc_appearance_latent`` (the mean over the canonical pairs) and ``cc1_...`` (the first
  pair), in percent (100: the latent is a linear function of the code). ``correlations.png``: the Pearson
  correlations of every code dimension with every latent dimension.
* labels ``{"digit": d, "color": c}`` (the ``colored_mnist`` source): linear-probe accuracy (standardised features,
  multinomial logistic regression) of the digit and of the colour from each code, in percent; chance levels in
  the details. ``tsne_place.png``, ``tsne_appearance.png``: t-SNE maps of test codes by digit and by colour;
  ``translations.png``: the decoder's image of place codes of several test digits in the appearance codes of
  every colour and in the all-zero appearance code.

A good split puts the place factor in the place code only (high ``cc_place_latent`` / ``digit_acc``, low
``cc_appearance_latent`` / ``color_acc`` in the place code's row) and the appearance factor in the appearance code.

What the task measures is in :mod:`.codes`; the measurement on latents in :mod:`.latent_scores`, the one on labels
in :mod:`.label_probes`, and the run report's sections in :mod:`.report`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Subset

from domadapt.plugin import DataError, RecipeError, Task, TaskEnv, TaskResult, bounded

from .codes import COLORED_KEYS, GAUSSIAN_KEYS, Codes, _first_target, _need, target_kind
from .label_probes import LabelProbes
from .latent_scores import LatentScores
from .report import DisentanglementReport

__all__ = ["DisentanglementTask", "Codes", "target_kind", "GAUSSIAN_KEYS", "COLORED_KEYS"]


class DisentanglementTask(LatentScores, LabelProbes, DisentanglementReport, Task):
    """Canonical correlations (Gaussian latents) or linear probes (colored digits) of FDN's two codes; see the
    module docstring."""

    @dataclass
    class Config:
        """Options of the disentanglement task.

        Attributes:
            probe_train_per_domain: train codes per domain the digit and colour probes are fitted on (the first ones
                of the split; ``None``: all).
            probe_c: inverse L2 strength of the logistic-regression probes (scikit-learn's ``C``).
            probe_max_iter: L-BFGS iterations of a probe.
            tsne_points: test codes (drawn at random over all domains, fixed by the seed) in each t-SNE map.
            tsne_perplexity: t-SNE's perplexity (lowered to fit fewer points).
            translation_rows: place codes (test digits 0, 1, ... of the domains in turn) in ``translations.png``.
            figures: write the figures when the run has a directory.
            evaluate_on: ``test``: fit on the ``train`` split, score on the ``test`` split (the reported figures);
                ``validation``: carve each domain's ``train`` split instead, fitting on its first items and scoring
                on its last ``validation_fraction`` (for choosing settings without looking at ``test``).
            validation_fraction: the share of each ``train`` split held out by ``evaluate_on: validation``.
        """

        probe_train_per_domain: int | None = bounded(1000, min=1)
        probe_c: float = bounded(1.0, min=0.0, min_exclusive=True)
        probe_max_iter: int = bounded(1000, min=1)
        tsne_points: int = bounded(500, min=5)
        tsne_perplexity: float = bounded(30.0, min=1.0)
        translation_rows: int = bounded(6, min=1, max=10)
        figures: bool = True
        evaluate_on: Literal["test", "validation"] = "test"
        validation_fraction: float = bounded(0.2, min=0.0, max=1.0, min_exclusive=True)

    # ---- checks -------------------------------------------------------------------------------------------------

    @classmethod
    def conformance_recipe(cls, workdir):
        """FDN's linear toy on two domains of the linear Gaussian process, trained for four steps."""
        return {"name": "disentanglement_conformance", "seed": 0,
                "data": {"image_size": 8, "channels": 1, "flip": False, "domains": {
                    f"d{k}": {"name": "linear_gaussian", "domain": k, "train_size": 128, "test_size": 64}
                    for k in range(2)}},
                "method": {"name": "fdn", "arch": "linear", "place_channels": 5, "appearance_dim": 5},
                "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.1},
                           "place_domain": {"weight": 0.1}},
                "train": {"epochs": 1, "decay_epochs": 0, "steps_per_epoch": 4, "batch_size": 32,
                          "device": "cpu", "sample_every": 0, "checkpoint_every": 1000},
                "task": {}}

    def check_data(self, source: Any, target: Any, domains: dict[str, Any] | None = None) -> None:
        """Before training: every domain (``domains``, which ``fit`` passes; else the source and target, as
        ``A`` and ``B``) gives Gaussian latents or digit / colour labels, all of one kind."""
        self._kinds(domains if domains else {"A": source, "B": target})

    @staticmethod
    def _kinds(domains: dict[str, Any]) -> str:
        kinds = {}
        for name, src in domains.items():
            first = _first_target(src.load("train"))
            kind = target_kind(first)
            if kind is None:
                raise _need(name, src, first)
            kinds[name] = kind
        if len(set(kinds.values())) != 1:
            raise DataError("the disentanglement task needs one kind of target in every domain; got " +
                            ", ".join(f"{k}: {v}" for k, v in kinds.items()))
        return next(iter(kinds.values()))

    def _kind(self, env: TaskEnv) -> str:
        kind = self._kinds(env.domains)
        for attr in ("encode_codes", "decode"):
            if not callable(getattr(env.method, attr, None)):
                raise RecipeError(f"the disentanglement task needs a method with place and appearance codes "
                                  f"(encode_codes, decode: 'fdn'); method {env.method_name!r} has no {attr}",
                                  "method")
        return kind

    # ---- codes --------------------------------------------------------------------------------------------------

    def items(self, env: TaskEnv, name: str, role: str) -> Subset:
        """The items of domain ``name`` that are fitted on (``role="fit"``) or scored (``"score"``): the ``train``
        and ``test`` splits, or with ``evaluate_on: validation`` the first and last parts of ``train``."""
        validation = self.config.evaluate_on == "validation"
        split = "train" if role == "fit" or validation else "test"
        dataset = env.domains[name].load(split)
        n = len(dataset)
        if n == 0:
            raise DataError(f"the {split} split of domain {name!r} is empty; the disentanglement task needs its "
                            f"items")
        if not validation:
            return Subset(dataset, range(n))
        held = min(n - 1, max(1, round(self.config.validation_fraction * n)))
        if held < 1:
            raise DataError(f"the train split of domain {name!r} has {n} item(s): too few to hold some out "
                            f"(evaluate_on: validation)")
        return Subset(dataset, range(n - held) if role == "fit" else range(n - held, n))

    @property
    def scored_split(self) -> str:
        return "test split" if self.config.evaluate_on == "test" else "validation part of the train split"

    @torch.no_grad()
    def codes(self, env: TaskEnv, role: str, per_domain: int | None = None,
              keys: tuple[str, ...] = GAUSSIAN_KEYS) -> Codes:
        """Both codes of the fitted (``role="fit"``) or scored (``"score"``) items of every domain (the first
        ``per_domain`` of each), flattened, pooled in domain order."""
        place, appearance, domains = [], [], []
        targets: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        sq_err, count = 0.0, 0
        for d, name in enumerate(env.domains):
            dataset = self.items(env, name, role)
            if per_domain is not None and per_domain < len(dataset):
                dataset = Subset(dataset.dataset, list(dataset.indices)[:per_domain])
            for x, t in env.batches(dataset, with_targets=True):
                with env.autocast():
                    x = x.to(env.device)
                    p, a = env.method.encode_codes(x)
                    rec = env.method.decode(p, a)
                p, a, rec = p.float(), a.float(), rec.float()
                sq_err += float(((rec - x.float()) ** 2).sum())
                count += x.numel()
                place.append(p.flatten(1).cpu().double().numpy())
                appearance.append(a.flatten(1).cpu().double().numpy())
                domains.append(np.full(x.shape[0], d, dtype=np.int64))
                for k in keys:
                    targets[k].append(np.asarray(t[k].numpy()))
        return Codes(np.concatenate(place), np.concatenate(appearance),
                     {k: np.concatenate(v) for k, v in targets.items()}, np.concatenate(domains),
                     sq_err / max(count, 1))

    # ---- run ----------------------------------------------------------------------------------------------------

    def run(self, env: TaskEnv) -> TaskResult:
        from threadpoolctl import threadpool_limits

        kind = self._kind(env)
        # NumPy's BLAS, scikit-learn and t-SNE get as many threads as torch has (``train.threads``): BLAS
        # threads beyond the cores a run was given contend with each other (measured on a shared 2-core machine:
        # a 7,000 x 1,024 logistic-regression probe took 77 s with OpenBLAS's 2 threads, 4 s with 1).
        with threadpool_limits(limits=max(1, torch.get_num_threads())):
            if kind == "gaussian":
                return self._gaussian(env)
            return self._colored(env)
