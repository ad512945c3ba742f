"""What a place recognition run leaves for a person to look at: the accuracy plot, a grid of matches, a CSV per query.

* :func:`plot_accuracy_vs_distance`: accuracy against distance threshold, one curve per protocol, as in the
  figures of Han et al., ICRA 2020 (MDI), Fig. 6 (top-1 localisation accuracy against the error allowed).
* :func:`save_match_grid`: each query beside its top-k references, every match captioned with its position
  error in metres, green within the threshold and red beyond it.
* :func:`per_query_rows` / :func:`write_per_query_csv`: one CSV row per query (name, position, top-k names,
  errors, correct flags), so a reader can find which queries fail without rerunning anything.

Figures are drawn on matplotlib's Agg canvas directly (``matplotlib.figure.Figure``), never through pyplot, so
nothing here opens a window, needs a display, or changes the process's matplotlib backend. A figure's pixel size
is its size in inches times ``dpi``, exactly (no tight bounding box), so callers and tests know it in advance.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from domadapt.plugin import DataError

__all__ = ["accuracy_vs_distance_png", "per_query_rows", "plot_accuracy_vs_distance", "save_match_grid",
           "write_per_query_csv"]

_GREEN, _RED = "#1a9641", "#d7191c"


def _figure(width: float, height: float, dpi: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=fig.dpi)
    return path


def plot_accuracy_vs_distance(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path,
                              title: str = "", xlabel: str = "distance threshold (m)",
                              ylabel: str = "accuracy (%)", size: tuple[float, float] = (6.0, 4.0),
                              dpi: int = 100) -> Path:
    """A PNG of accuracy (percent) against distance threshold, one line per label.

    Args:
        curves: ``{label: (thresholds, accuracy)}`` with accuracy as fractions in [0, 1], e.g. from
            :func:`domadapt_place.metrics.accuracy_curve`.
        path: the PNG to write (parent folders are made).
        title: the figure title.
        xlabel, ylabel: axis labels.
        size: inches (width, height); the PNG is ``size * dpi`` pixels.
        dpi: pixels per inch.

    Returns:
        the path written.

    Raises:
        DataError: no curves, or a curve whose thresholds and accuracies differ in length.
    """
    fig = _accuracy_figure(curves, title, xlabel, ylabel, size, dpi)
    return _save(fig, path)


def accuracy_vs_distance_png(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str = "",
                             xlabel: str = "distance threshold (m)", ylabel: str = "accuracy (%)",
                             size: tuple[float, float] = (6.0, 4.0), dpi: int = 100) -> bytes:
    """:func:`plot_accuracy_vs_distance`'s figure as PNG bytes (for the run report, e.g. redrawn from
    ``metrics.json``'s curves when no PNG was written); the same arguments but ``path``."""
    buf = io.BytesIO()
    _accuracy_figure(curves, title, xlabel, ylabel, size, dpi).savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _accuracy_figure(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str, xlabel: str, ylabel: str,
                     size: tuple[float, float], dpi: int):
    if not curves:
        raise DataError("plot_accuracy_vs_distance needs at least one curve {label: (thresholds, accuracy)}")
    fig = _figure(size[0], size[1], dpi)
    ax = fig.add_subplot(1, 1, 1)
    for label, (t, a) in curves.items():
        t, a = np.asarray(t, float).reshape(-1), np.asarray(a, float).reshape(-1)
        if t.shape != a.shape:
            raise DataError(f"curve {label!r} has {t.size} thresholds but {a.size} accuracies")
        ax.plot(t, 100.0 * a, label=str(label), linewidth=1.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    if title:
        ax.set_title(title)
    fig.tight_layout()  # arranges the axes inside the fixed canvas; the pixel size stays size * dpi
    return fig


def _as_hwc(image: Any, what: str) -> np.ndarray:
    """(C, H, W) tensor / array with C 1 or 3, values in [0, 1], to an (H, W) or (H, W, 3) float array."""
    if hasattr(image, "detach"):
        image = image.detach().float().cpu().numpy()
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[0] not in (1, 3):
        raise DataError(f"{what} must be a (C, H, W) image with C = 1 or 3; got shape {tuple(a.shape)}")
    # Values outside [0, 1] (an unbounded invariant image) are clipped, not rescaled: the caller decides how to
    # normalise, and two images of the grid stay comparable.
    a = np.clip(np.nan_to_num(a), 0.0, 1.0)
    return a[0] if a.shape[0] == 1 else a.transpose(1, 2, 0)


def save_match_grid(query_images: Sequence[Any], match_images: Sequence[Sequence[Any]], errors: np.ndarray,
                    path: str | Path, threshold: float = 25.0, query_titles: Sequence[str] | None = None,
                    match_titles: Sequence[Sequence[str]] | None = None, title: str = "", cell: float = 1.6,
                    dpi: int = 100) -> Path:
    """A PNG grid: one row per query, the query first, then its top-k matches captioned with their errors.

    Each match's caption is its position error (``"3.2 m"``, after its name when ``match_titles`` are given),
    green with a green frame when the error is within ``threshold`` metres, red otherwise. Columns are headed
    ``query``, ``top-1`` … ``top-k``; rows by ``query_titles`` (default ``query 0`` …).

    Args:
        query_images: M images (C, H, W) in [0, 1], C 1 or 3 (a tensor (M, C, H, W) works too).
        match_images: M sequences of k images each, best match first.
        errors: (M, k) metres.
        path: the PNG to write.
        threshold: metres within which a match is correct (inclusive).
        query_titles: M row labels, e.g. file names.
        match_titles: M sequences of k names, e.g. reference file names.
        title: a figure title (adds 0.4 inch to the height).
        cell: inches per grid cell; the PNG is ``(k + 1) * cell * dpi`` by ``M * cell * dpi`` pixels (+ title).
        dpi: pixels per inch.

    Returns:
        the path written.

    Raises:
        DataError: the counts of queries, matches, errors and titles disagree, or an image is not (C, H, W).
    """
    m = len(query_images)
    e = np.asarray(errors, dtype=float)
    if m == 0:
        raise DataError("save_match_grid needs at least one query")
    if e.ndim != 2 or e.shape[0] != m or len(match_images) != m:
        raise DataError(f"save_match_grid: {m} queries, {len(match_images)} match rows and errors of shape "
                        f"{tuple(e.shape)}; they must be M, M and (M, k)")
    k = e.shape[1]
    for i, row in enumerate(match_images):
        if len(row) != k:
            raise DataError(f"save_match_grid: query {i} has {len(row)} match images but {k} errors")
    if query_titles is not None and len(query_titles) != m:
        raise DataError(f"save_match_grid: {len(query_titles)} query titles for {m} queries")
    if match_titles is not None and (len(match_titles) != m or any(len(r) != k for r in match_titles)):
        raise DataError(f"save_match_grid: match_titles must be {m} rows of {k} names")

    top = 0.4 if title else 0.0
    fig = _figure((k + 1) * cell, m * cell + top, dpi)
    if title:
        fig.suptitle(title, fontsize="medium", y=1.0 - 0.1 / (m * cell + top))
    # Leave room at the top of each cell for its caption, and at the left of the first column for row labels.
    grid = fig.add_gridspec(m, k + 1, left=0.06, right=0.99, bottom=0.01, top=1.0 - (top + 0.25) / (m * cell + top),
                            wspace=0.08, hspace=0.35)
    for i in range(m):
        for j in range(k + 1):
            ax = fig.add_subplot(grid[i, j])
            if j == 0:
                img = _as_hwc(query_images[i], f"query image {i}")
                caption, colour = "query" if i == 0 else "", "black"
                ax.set_ylabel(query_titles[i] if query_titles is not None else f"query {i}", fontsize="x-small")
            else:
                img = _as_hwc(match_images[i][j - 1], f"match image {j - 1} of query {i}")
                err = e[i, j - 1]
                ok = bool(err <= threshold)
                colour = _GREEN if ok else _RED
                name = f"{match_titles[i][j - 1]}: " if match_titles is not None else ""
                caption = f"{name}{err:.1f} m"
                if i == 0:
                    caption = f"top-{j}\n{caption}"
                for spine in ax.spines.values():
                    spine.set_edgecolor(colour)
                    spine.set_linewidth(2.5)
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0.0, vmax=1.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if caption:
                ax.set_title(caption, fontsize="x-small", color=colour, pad=2)
    return _save(fig, path)


def per_query_rows(query_names: Sequence[str], query_pos: np.ndarray, ref_names: Sequence[str],
                   indices: np.ndarray, errors: np.ndarray, threshold: float = 25.0) -> list[dict[str, Any]]:
    """One dict per query for :func:`write_per_query_csv`.

    Columns: ``query``, ``x``, ``y`` (the query's position; ``z`` too for 3-D positions), then for each rank r
    = 1..k ``match_r`` (reference name), ``error_r_m`` and ``correct_r`` (error within ``threshold`` metres).

    Args:
        query_names: M names.
        query_pos: (M, 2) positions in metres.
        ref_names: N names.
        indices: (M, k) retrieved reference indices.
        errors: (M, k) metres.
        threshold: metres (inclusive).
    """
    pos = np.asarray(query_pos, float)
    idx = np.asarray(indices)
    e = np.asarray(errors, float)
    if not (len(query_names) == pos.shape[0] == idx.shape[0] == e.shape[0]) or idx.shape != e.shape:
        raise DataError(f"per_query_rows: {len(query_names)} names, positions {tuple(pos.shape)}, indices "
                        f"{tuple(idx.shape)} and errors {tuple(e.shape)} must describe the same M queries and k")
    axes = ("x", "y", "z")[: pos.shape[1]]
    rows = []
    for q in range(len(query_names)):
        row: dict[str, Any] = {"query": query_names[q]}
        row.update({a: float(pos[q, c]) for c, a in enumerate(axes)})
        for r in range(idx.shape[1]):
            row[f"match_{r + 1}"] = ref_names[int(idx[q, r])]
            row[f"error_{r + 1}_m"] = float(e[q, r])
            row[f"correct_{r + 1}"] = bool(e[q, r] <= threshold)
        rows.append(row)
    return rows


def write_per_query_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write rows as a CSV with a header; columns in the order they first appear.

    Floats are written in Python's shortest round-trip form, booleans as ``true`` / ``false``, lists and
    tuples joined with ``;``; missing keys are empty cells.

    Returns:
        the path written.
    """
    fields: dict[str, None] = {}
    for row in rows:
        fields.update(dict.fromkeys(row))

    def cell(v: Any) -> Any:
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple, np.ndarray)):
            return ";".join(str(cell(x)) for x in v)
        return v

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: cell(v) for k, v in row.items()})
    return path
