"""The disentanglement task's sections of the run report: the figures the run wrote, captioned from its details."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from domadapt.plugin import ReportFigure, ReportSection, TaskResult

from .codes import CODES

__all__ = ["DisentanglementReport"]


class DisentanglementReport:
    """The run report of :class:`~domadapt_disentangle.task.DisentanglementTask`, which this class is mixed into
    (it reads the task's ``config``)."""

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
