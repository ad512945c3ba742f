"""The measurement on Gaussian latents: the canonical correlations between each of FDN's codes and each latent.

The CCA weights are fitted on the codes of the fitted items, the correlations scored on the scored items; the
appearance latent is also split into the directions in which the domains differ and the rest. ``correlations.png``
shows the Pearson correlations of every code dimension with every latent dimension.
"""

from __future__ import annotations

import numpy as np

from domadapt.plugin import TaskEnv, TaskResult

from .cca import CCA, canonical_correlations, pearson_matrix
from .codes import CODES, GAUSSIAN_KEYS, ROW_TITLES, Codes

__all__ = ["LatentScores"]


class LatentScores:
    """The linear Gaussian measurement of :class:`~domadapt_disentangle.task.DisentanglementTask`, which this
    class is mixed into (it reads the task's ``codes``, ``config`` and ``scored_split``)."""

    def _gaussian(self, env: TaskEnv) -> TaskResult:
        train = self.codes(env, "fit", keys=GAUSSIAN_KEYS)
        test = self.codes(env, "score", keys=GAUSSIAN_KEYS)
        code = {"place": (train.place, test.place), "appearance": (train.appearance, test.appearance)}
        latent = {"place": (train.targets["place"], test.targets["place"]),
                  "appearance": (train.targets["appearance"], test.targets["appearance"])}
        rows: dict[str, dict[str, float]] = {}
        held_out, in_sample, per_domain = {}, {}, {}
        names = list(env.domains)
        for c in CODES:
            row = {}
            for z in CODES:
                cca = CCA.fit(code[c][0], latent[z][0])
                scores = cca.score(code[c][1], latent[z][1])
                row[f"cc_{z}_latent"] = 100.0 * float(scores.mean()) if scores.size else 0.0
                row[f"cc1_{z}_latent"] = 100.0 * float(scores[0]) if scores.size else 0.0
                held_out[f"{c}_code/{z}_latent"] = scores.tolist()
                in_sample[f"{c}_code/{z}_latent"] = cca.correlations.tolist()
                per_domain[f"{c}_code/{z}_latent"] = {
                    names[d]: float(cca.score(code[c][1][test.domain == d], latent[z][1][test.domain == d]).mean())
                    for d in range(len(names))}
            rows[f"{c}_code"] = row
        split = self._appearance_split(train, test)
        for c in CODES:
            for part, (fit_a, score_a) in split.items():
                if fit_a.shape[1] == 0:
                    continue
                scores = CCA.fit(code[c][0], fit_a).score(code[c][1], score_a)
                rows[f"{c}_code"][f"cc_{part}_appearance"] = 100.0 * float(scores.mean()) if scores.size else 0.0
        between = canonical_correlations(test.place, test.appearance)
        pearson = {(c, z): pearson_matrix(code[c][1], latent[z][1]) for c in CODES for z in CODES}
        files = []
        if env.run_dir is not None and self.config.figures:
            from .plots import correlation_figure

            path = env.run_dir / "correlations.png"
            correlation_figure(path, pearson, CODES, CODES,
                               f"Pearson correlations on the {self.scored_split}, {len(names)} domains pooled")
            files.append(path.name)
        details = {
            "targets": "linear_gaussian latents",
            "units": "canonical correlations in percent (mean over canonical pairs; cc1: the first pair)",
            "protocol": "CCA weights fitted on the train codes of all domains pooled; correlations of the fitted "
                        "canonical variates on the scored codes",
            "scored_split": self.scored_split,
            "domains": names,
            "n_train": int(train.place.shape[0]), "n_test": int(test.place.shape[0]),
            "place_code_dim": int(test.place.shape[1]), "appearance_code_dim": int(test.appearance.shape[1]),
            "canonical_correlations": held_out,
            "fit_canonical_correlations": in_sample,
            "mean_cc_per_domain": per_domain,
            "cc_place_code_appearance_code": between.tolist(),
            "appearance_split": {"domain_varying_dims": int(split["varying"][0].shape[1]),
                                 "domain_invariant_dims": int(split["invariant"][0].shape[1]),
                                 "about": "the appearance latent projected on the span of the domains' mean "
                                          "differences (estimated from the train latents; cc_varying_appearance) "
                                          "and on its orthogonal complement (cc_invariant_appearance): a "
                                          "direction of a in which no two domains differ is distributed like a "
                                          "place coordinate, so no method can tell it from s"},
            "pearson": {f"{c}_code/{z}_latent": m.tolist() for (c, z), m in pearson.items()},
            "reconstruction_mse": test.reconstruction_mse,
            "files": files,
        }
        return TaskResult(task="disentanglement", rows=rows, details=details, row_titles=ROW_TITLES,
                          title=f"Disentanglement (linear Gaussian): canonical correlation of each code with each "
                                f"latent on the {self.scored_split}, %",
                          columns=["cc_place_latent", "cc_appearance_latent", "cc1_place_latent",
                                   "cc1_appearance_latent"])

    @staticmethod
    def _appearance_split(train: Codes, test: Codes) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The appearance latent of the fit and scored items in coordinates of the span of the domains' mean
        differences (``varying``) and of its orthogonal complement (``invariant``); the span is estimated from
        the fit items."""
        a_fit, a_score = train.targets["appearance"], test.targets["appearance"]
        domains = np.unique(train.domain)
        means = np.array([a_fit[train.domain == d].mean(axis=0) for d in domains])
        diffs = means[1:] - means[:1]
        dim = a_fit.shape[1]
        if diffs.shape[0] == 0:
            basis = np.zeros((dim, 0))
        else:
            _, sv, vt = np.linalg.svd(diffs, full_matrices=True)
            rank = int((sv > 1e-8 * max(sv.max(), 1e-300)).sum())
            basis = vt[:rank].T
        complement = np.linalg.svd(np.eye(dim) - basis @ basis.T)[0][:, :dim - basis.shape[1]]
        return {"varying": (a_fit @ basis, a_score @ basis),
                "invariant": (a_fit @ complement, a_score @ complement)}
