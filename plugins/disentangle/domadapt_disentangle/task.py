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
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Subset

from domadapt.plugin import DataError, RecipeError, ReportFigure, ReportSection, Task, TaskEnv, TaskResult, bounded

from .cca import CCA, canonical_correlations, pearson_matrix
from .data import COLOR_NAMES, COLORS

__all__ = ["DisentanglementTask", "Codes", "target_kind", "GAUSSIAN_KEYS", "COLORED_KEYS"]

GAUSSIAN_KEYS = ("place", "appearance")
COLORED_KEYS = ("digit", "color")
ROW_TITLES = {"place_code": "Place code", "appearance_code": "Appearance code"}
CODES = ("place", "appearance")


def _target(dataset: Any, i: int) -> Any:
    reader = getattr(dataset, "target", None)
    return reader(i) if callable(reader) else dataset[i][1]


def _first_target(dataset: Any) -> Any:
    return _target(dataset, 0)


def target_kind(target: Any) -> str | None:
    """``"gaussian"`` for a dict holding ``place`` and ``appearance`` latents, ``"colored"`` for one holding
    ``digit`` and ``color``, else ``None``."""
    if isinstance(target, dict):
        if all(k in target for k in GAUSSIAN_KEYS):
            return "gaussian"
        if all(k in target for k in COLORED_KEYS):
            return "colored"
    return None


def _describe(target: Any) -> str:
    if isinstance(target, dict):
        return "a dict with keys " + ", ".join(repr(k) for k in target)
    return f"{type(target).__name__} targets ({target!r})"


def _need(domain: str, source: Any, target: Any) -> DataError:
    name = getattr(source, "short_name", None) or type(source).__name__
    return DataError(f"the disentanglement task needs item targets holding the latents 'place' and 'appearance' "
                     f"(the linear_gaussian source) or the labels 'digit' and 'color' (the colored_mnist source); "
                     f"domain {domain!r} ({name}) gives {_describe(target)}")


@dataclass
class Codes:
    """Flattened codes (float64) of one split of every domain, pooled in domain order, with their targets."""

    place: np.ndarray
    appearance: np.ndarray
    targets: dict[str, np.ndarray]
    domain: np.ndarray          # index of the domain (in env.domains order) of every row
    reconstruction_mse: float   # mean squared error of decode(place, appearance) against the input, [-1, 1] units


class DisentanglementTask(Task):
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

    # ---- linear Gaussian ----------------------------------------------------------------------------------------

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

    # ---- colored MNIST ------------------------------------------------------------------------------------------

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

    # ---- the run report -----------------------------------------------------------------------------------------

    def report_sections(self, result: TaskResult, files: Path) -> list[ReportSection]:
        """The figures the run wrote (``correlations.png``; ``tsne_place.png``, ``tsne_appearance.png``,
        ``translations.png``), captioned from the details; the correlation matrices are redrawn from
        ``metrics.json`` when the run wrote no figure."""
        d = result.details if isinstance(result.details, dict) else {}
        split = d.get("scored_split", "scored split")
        domains = d.get("domains") or []
        pooled = f"{len(domains)} domains pooled ({', '.join(map(str, domains))})" if domains else "domains pooled"
        n_test = d.get("n_test")
        dims = {c: d.get(f"{c}_code_dim") for c in CODES}
        figures: list[ReportFigure] = []

        def found(name: str) -> Path | None:
            p = Path(files) / name
            return p if p.is_file() else None

        correlations = (f"Pearson correlation of every code dimension with every latent dimension on the {split}, "
                        f"{pooled}. Panel rows: the place and appearance codes; panel columns: the place and "
                        f"appearance latents; in a panel, rows are code dimensions and columns latent dimensions, "
                        f"colour from -1 (blue) to 1 (red). A clean split correlates each code with its own latent "
                        f"only.")
        path = found("correlations.png")
        if path is not None:
            figures.append(ReportFigure(correlations, path=path))
        elif isinstance(d.get("pearson"), dict):
            matrices = {(c, z): np.asarray(d["pearson"].get(f"{c}_code/{z}_latent"), dtype=float)
                        for c in CODES for z in CODES}
            if all(m.ndim == 2 and m.size for m in matrices.values()):
                from .plots import correlation_figure

                buf = io.BytesIO()
                correlation_figure(buf, matrices, CODES, CODES, f"Pearson correlations on the {split}, {pooled}")
                figures.append(ReportFigure(f"{correlations} Redrawn from metrics.json (the run wrote no figure).",
                                            png=buf.getvalue()))
        points = min(self.config.tsne_points, n_test) if isinstance(n_test, int) else self.config.tsne_points
        for c in CODES:
            path = found(f"tsne_{c}.png")
            if path is None:
                continue
            dim = f" ({dims[c]}-d)" if dims[c] else ""
            good = "cluster by digit and mix the colours" if c == "place" else "cluster by colour and mix the digits"
            figures.append(ReportFigure(
                f"t-SNE map of {points} {c} codes{dim} of the {split}, {pooled}: the same points coloured by digit "
                f"(left) and by the image's colour (right); the axes are t-SNE's and carry no unit. A {c} code "
                f"should {good}.", path=path))
        path = found("translations.png")
        if path is not None:
            figures.append(ReportFigure(
                f"Translations on the {split}: the decoder's image of the place code of each row's image (first "
                f"column: a test digit, its colour in brackets) with the appearance code of each column's image "
                f"(top row: one test image per domain), the last column the all-zero appearance code. A clean split "
                f"keeps the row's digit and takes the column's colour.", path=path))
        if not figures:
            return []
        text = []
        if dims["place"] and dims["appearance"]:
            mse = d.get("reconstruction_mse")
            rec = f"; reconstruction MSE {mse:.4g} ([-1, 1] units)" if isinstance(mse, (int, float)) else ""
            text.append(f"Place code {dims['place']}-d, appearance code {dims['appearance']}-d; "
                        f"{d.get('n_train', '?')} codes fitted on, {n_test if n_test is not None else '?'} "
                        f"scored{rec}.")
        return [ReportSection(result.title or result.task, figures, text)]
