"""The measurement on digit and colour labels: linear probes of the digit and of the colour from each of FDN's
codes, with t-SNE maps of the codes and the decoder's translations.

Each probe (standardised features, multinomial logistic regression) is fitted on the codes of the fitted items and
scored on the scored items. ``tsne_place.png`` and ``tsne_appearance.png`` map the scored codes by digit and by
colour; ``translations.png`` decodes the place codes of several digits with the appearance codes of every colour.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from torch.utils.data import Subset

from domadapt.plugin import TaskEnv, TaskResult

from .codes import CODES, COLORED_KEYS, ROW_TITLES, Codes, _target
from .data import COLOR_NAMES, COLORS

__all__ = ["LabelProbes"]


class LabelProbes:
    """The colored digits measurement of :class:`~domadapt_disentangle.task.DisentanglementTask`, which this class
    is mixed into (it reads the task's ``codes``, ``items``, ``config`` and ``scored_split``)."""

    def _probe(self, x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, seed: int
               ) -> tuple[np.ndarray, bool]:
        """Predictions of a standardised multinomial logistic regression fitted on the train codes, and whether
        it converged."""
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        if len(np.unique(y_train)) < 2:
            return np.full(x_test.shape[0], y_train[0]), True
        probe = make_pipeline(StandardScaler(), LogisticRegression(C=self.config.probe_c,
                                                                   max_iter=self.config.probe_max_iter,
                                                                   random_state=seed))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            probe.fit(x_train, y_train)
        converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
        return probe.predict(x_test), converged

    def _colored(self, env: TaskEnv) -> TaskResult:
        cfg = self.config
        train = self.codes(env, "fit", cfg.probe_train_per_domain, keys=COLORED_KEYS)
        test = self.codes(env, "score", keys=COLORED_KEYS)
        names = list(env.domains)
        rows: dict[str, dict[str, float]] = {}
        converged, per_domain = {}, {}
        for c in CODES:
            x_tr, x_te = getattr(train, c), getattr(test, c)
            row = {}
            for label in COLORED_KEYS:
                pred, ok = self._probe(x_tr, train.targets[label], x_te, env.seed)
                hit = pred == test.targets[label]
                row[f"{label}_acc"] = 100.0 * float(hit.mean())
                converged[f"{c}_code/{label}"] = ok
                per_domain[f"{c}_code/{label}_acc"] = {names[d]: 100.0 * float(hit[test.domain == d].mean())
                                                       for d in range(len(names))}
            rows[f"{c}_code"] = row
        chance = {}
        for label in COLORED_KEYS:
            _, counts = np.unique(test.targets[label], return_counts=True)
            chance[f"{label}_acc"] = {"majority": 100.0 * float(counts.max() / counts.sum()),
                                      "uniform": 100.0 / len(counts)}
        files = []
        if env.run_dir is not None and cfg.figures:
            files += self._tsne(env, test)
            files += self._translations(env)
        colors_present = sorted({COLOR_NAMES[int(c)] for c in np.unique(test.targets["color"])},
                                key=COLOR_NAMES.index)
        details = {
            "targets": "colored_mnist digit and colour labels",
            "units": "accuracy on the scored codes in percent",
            "protocol": "standardised multinomial logistic regression (scikit-learn, L-BFGS) fitted on the train "
                        "codes, scored on the scored codes of every domain pooled",
            "scored_split": self.scored_split,
            "domains": names, "colors": colors_present,
            "n_train": int(train.place.shape[0]), "n_test": int(test.place.shape[0]),
            "place_code_dim": int(test.place.shape[1]), "appearance_code_dim": int(test.appearance.shape[1]),
            "chance": chance,
            "acc_per_domain": per_domain,
            "probe_converged": converged,
            "reconstruction_mse": test.reconstruction_mse,
            "files": files,
        }
        return TaskResult(task="disentanglement", rows=rows, details=details, row_titles=ROW_TITLES,
                          title=f"Disentanglement (colored digits, {len(names)} colours): linear-probe "
                                f"accuracy on the {self.scored_split} from each code, % (chance: digit "
                                f"{chance['digit_acc']['majority']:.1f}, colour "
                                f"{chance['color_acc']['majority']:.1f})",
                          columns=["digit_acc", "color_acc"])

    def _tsne(self, env: TaskEnv, test: Codes) -> list[str]:
        from sklearn.manifold import TSNE

        from .plots import tsne_figure

        n = test.place.shape[0]
        k = min(self.config.tsne_points, n)
        pick = np.sort(np.random.default_rng(env.seed).choice(n, size=k, replace=False))
        out = []
        for c in CODES:
            feats = getattr(test, c)[pick]
            perplexity = min(self.config.tsne_perplexity, max(1.0, (k - 1) / 3.0))
            points = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=env.seed,
                          n_jobs=1).fit_transform(feats.astype(np.float32))
            path = env.run_dir / f"tsne_{c}.png"
            tsne_figure(path, points, test.targets["digit"][pick], test.targets["color"][pick], COLOR_NAMES,
                        list(COLORS.values()), f"t-SNE of {k} {c} codes ({feats.shape[1]}-d), {self.scored_split}")
            out.append(path.name)
        return out

    @torch.no_grad()
    def _translations(self, env: TaskEnv) -> list[str]:
        from .plots import translation_figure

        names = list(env.domains)
        sets = {name: self.items(env, name, "score") for name in names}

        def item(name: str, index: int) -> tuple[torch.Tensor, dict[str, Any]]:
            x, t = next(iter(env.batches(Subset(sets[name], [index]), with_targets=True)))
            return x, t

        # Rows: the first test image of digit r, taken from the domains in turn.
        place_x, row_labels = [], []
        for r in range(self.config.translation_rows):
            name = names[r % len(names)]
            digits = [int(_target(sets[name], i)["digit"]) for i in range(len(sets[name]))]
            if r not in digits:
                continue
            x, t = item(name, digits.index(r))
            place_x.append(x)
            row_labels.append(f"digit {r}\n({COLOR_NAMES[int(t['color'][0])]})")
        if not place_x:
            return []
        # Columns: the appearance code of one test image per domain (a different image for each), then zeros.
        app_x, col_labels = [], []
        for k, name in enumerate(names):
            x, t = item(name, k % len(sets[name]))
            app_x.append(x)
            colour = COLOR_NAMES[int(t["color"][0])]
            col_labels.append(name if name == colour else f"{name}\n({colour})")
        px, ax = torch.cat(place_x), torch.cat(app_x)
        with env.autocast():
            place = env.method.encode_codes(px.to(env.device))[0]
            appearance = env.method.encode_codes(ax.to(env.device))[1]
        place, appearance = place.float(), appearance.float()
        appearance = torch.cat([appearance, torch.zeros_like(appearance[:1])])
        col_labels.append("all-zero\nappearance")
        r, k = place.shape[0], appearance.shape[0]
        with env.autocast():
            out = env.method.decode(place.repeat_interleave(k, 0), appearance.repeat(r, 1, 1, 1))
        # The reference decoder ends in a plain conv: clamp to [-1, 1], then [0, 1] for display.
        grid = ((out.float().clamp(-1.0, 1.0) + 1.0) / 2.0).cpu().numpy().reshape(r, k, *out.shape[1:])
        path = env.run_dir / "translations.png"
        translation_figure(path, ((px + 1.0) / 2.0).numpy(), row_labels,
                           [*((ax + 1.0) / 2.0).numpy(), None], col_labels, grid,
                           "decoder(place code of the row, appearance code of the column)")
        return [path.name]
