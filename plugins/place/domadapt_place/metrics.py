"""The place recognition metrics of the two papers and of the VPR literature, on retrieval results.

All functions take the output of :func:`domadapt_place.retrieval.search` (reference indices, (M, k), best first)
together with the queries' and references' ground truth, and are vectorised over queries.

* MDI (Han et al., ICRA 2020, Table I): the fraction of queries for which **any of the top N** retrieved
  references lies within **d metres** of the query: :func:`topn_within`, and the accuracy-against-distance curve
  of its figures: :func:`accuracy_curve`.
* VPR convention (NetVLAD, Arandjelović et al., CVPR 2016, and the benchmarks that follow it): recall@N, a query
  counting as recalled when one of its top N lies within 25 m: :func:`recall_at_n`. As in those evaluations
  (``pytorch-NetVlad``, ``VPR-methods-evaluation``), **every** query is in the denominator, also a query with no
  reference within 25 m at all (it can never be recalled); ``only=`` restricts the count to chosen queries.
* FDN (Tang et al., ICRA 2020): on frame-aligned sequences, top-1 accuracy within ±k frames
  (:func:`frame_accuracy`), and the area under the precision-recall curve of the top-1 matches ranked by their
  similarity (:func:`pr_curve`, :func:`pr_auc`).
* Coverage: a query with no reference within the largest threshold says the two passes do not cover the same
  route; :func:`require_coverage` stops a run before any training with one line naming the first such file.

"Within d" is inclusive (``error <= d``), as a radius search is. Fractions are in [0, 1]; tables print percent.
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np

from domadapt.plugin import DataError, RecipeError

__all__ = [
    "accuracy_curve", "distance_errors", "frame_accuracy", "frame_errors", "nearest_reference_distance",
    "pr_auc", "pr_curve", "recall_at_n", "require_coverage", "topn_within", "uncovered_queries",
]


# ----------------------------------------------------------------------------------------------- validation helpers

def _positions(x: Any, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < 1:
        raise DataError(f"{what} positions must be an array (count, coordinates) in metres, e.g. (M, 2) easting/"
                        f"northing; got shape {tuple(a.shape)}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise DataError(f"{what} positions hold NaN or infinite values in {int(bad.sum())} rows (first: row "
                        f"{int(np.flatnonzero(bad)[0])}); every image needs a position to be evaluated")
    return a


def _indices(indices: Any, n_queries: int, n_refs: int) -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim == 1:
        idx = idx[:, None]
    if idx.ndim != 2 or idx.shape[0] != n_queries:
        raise DataError(f"retrieved indices must be (queries, k) with {n_queries} query rows; got shape "
                        f"{tuple(np.shape(indices))}")
    if not np.issubdtype(idx.dtype, np.integer):
        raise DataError(f"retrieved indices must be integers, got dtype {idx.dtype}")
    if idx.size and (idx.min() < 0 or idx.max() >= n_refs):
        bad = idx[(idx < 0) | (idx >= n_refs)][0]
        raise DataError(f"retrieved index {int(bad)} is outside the reference map's 0..{n_refs - 1} (a -1 is "
                        f"faiss's 'no result'; search with k no larger than the map)")
    return idx


def _errors(errors: Any) -> np.ndarray:
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim == 1:
        e = e[:, None]
    if e.ndim != 2:
        raise DataError(f"errors must be (queries, k) distances, best match first; got shape {tuple(e.shape)}")
    if np.isnan(e).any():
        raise DataError("errors hold NaN values; every query needs a ground-truth position")
    return e


def _counts(values: Iterable[Any], what: str, k: int) -> tuple[int, ...]:
    out = tuple(int(n) for n in values)
    for n in out:
        if n < 1 or n > k:
            raise RecipeError(f"{what} N={n} needs the top {n} matches but {k} were retrieved; accepted: 1..{k} "
                              f"(retrieve more with a larger k)")
    return out


def _best_of_top(e: np.ndarray) -> np.ndarray:
    """(M, k): column n-1 holds the smallest error among each query's top n."""
    return np.minimum.accumulate(e, axis=1)


# ----------------------------------------------------------------------------------------------- metric distances

def distance_errors(query_pos: np.ndarray, ref_pos: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Metres between each query and each of its retrieved references.

    Args:
        query_pos: (M, 2) query positions in metres (any number of coordinates, the same for both).
        ref_pos: (N, 2) reference positions in metres.
        indices: (M, k) retrieved reference indices (or (M,) for the top-1 only).

    Returns:
        (M, k) Euclidean distances in metres, float64.

    Raises:
        DataError: shapes disagree, positions are not finite, or an index is outside the map.
    """
    q = _positions(query_pos, "query")
    r = _positions(ref_pos, "reference")
    if q.shape[1] != r.shape[1]:
        raise DataError(f"query positions have {q.shape[1]} coordinates but reference positions have "
                        f"{r.shape[1]}; both passes need positions in the same frame")
    idx = _indices(indices, q.shape[0], r.shape[0])
    return np.linalg.norm(r[idx] - q[:, None, :], axis=-1)


def topn_within(errors: np.ndarray, ns: Sequence[int] = (1, 5),
                ds: Sequence[float] = (1, 2, 3, 5, 10)) -> dict[tuple[int, float], float]:
    """MDI's table metric: the fraction of queries with at least one of their top N within d metres.

    Han et al., ICRA 2020, Table I ("top-N within d m"). A query counts for (N, d) when
    ``min(errors[q, :N]) <= d``.

    Args:
        errors: (M, k) metres from :func:`distance_errors`, best match first.
        ns: the N values, each 1..k.
        ds: the thresholds in metres.

    Returns:
        ``{(n, d): fraction}`` for every pair, in [0, 1] (0.0 for no queries).

    Raises:
        RecipeError: an N larger than the k retrieved.
    """
    e = _errors(errors)
    ns = _counts(ns, "top-N", e.shape[1])
    best = _best_of_top(e)
    m = max(e.shape[0], 1)
    return {(n, d): float((best[:, n - 1] <= d).sum() / m) for n in ns for d in ds}


def recall_at_n(errors: np.ndarray, ns: Sequence[int] = (1, 5, 10, 20), threshold: float = 25.0,
                only: np.ndarray | None = None) -> dict[int, float]:
    """Recall@N, the VPR convention: a query is recalled when one of its top N lies within ``threshold`` metres.

    The denominator is every query, as in the NetVLAD evaluation and its successors: a query with no reference
    within the threshold at all counts as a miss, not as absent. Pass ``only`` (a boolean mask or indices, e.g.
    ``~np.isin(np.arange(M), uncovered_queries(...))``) to count only some queries.

    Args:
        errors: (M, k) metres, best match first.
        ns: the N values, each 1..k.
        threshold: metres (inclusive).
        only: the queries to count; all when None.

    Returns:
        ``{n: fraction}`` in [0, 1] (0.0 when no query is counted).

    Raises:
        RecipeError: an N larger than the k retrieved.
    """
    e = _errors(errors)
    if only is not None:
        sel = np.asarray(only)
        e = e[sel]
    ns = _counts(ns, "recall@N", e.shape[1])
    table = topn_within(e, ns, (threshold,))
    return {n: table[(n, threshold)] for n in ns}


def accuracy_curve(errors_top1: np.ndarray, max_d: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy against distance threshold, for MDI's plots: the fraction of queries with error <= t.

    Args:
        errors_top1: (M,) top-1 errors in metres; an (M, k) array gives the curve of the best of its top k.
        max_d: the largest threshold, included.
        step: the spacing of thresholds from 0.

    Returns:
        ``(thresholds, accuracy)``: thresholds ``0, step, …, max_d`` and the fraction at each.

    Raises:
        RecipeError: ``step`` or ``max_d`` not positive.
    """
    if not step > 0 or not max_d > 0:
        raise RecipeError(f"accuracy curve needs max_d > 0 and step > 0 metres; got max_d={max_d}, step={step}")
    e = _errors(errors_top1).min(axis=1)
    # Rounding, not arange's float accumulation, decides whether max_d itself is a threshold.
    thresholds = np.arange(int(np.floor(max_d / step + 1e-9)) + 1) * step
    counts = np.searchsorted(np.sort(e), thresholds, side="right")
    return thresholds, counts / max(e.size, 1)


# ----------------------------------------------------------------------------------------------- frame-aligned sequences

def frame_errors(query_frames: np.ndarray, ref_frames: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Absolute frame offsets between each query and its retrieved references (frame-aligned sequences).

    Args:
        query_frames: (M,) frame numbers of the queries.
        ref_frames: (N,) frame numbers of the references, in the same numbering.
        indices: (M, k) or (M,) retrieved reference indices.

    Returns:
        (M, k) integer offsets ``|ref_frames[idx] - query_frames|``.
    """
    qf = np.asarray(query_frames).reshape(-1)
    rf = np.asarray(ref_frames).reshape(-1)
    for what, f in (("query", qf), ("reference", rf)):
        if not np.issubdtype(f.dtype, np.integer):
            raise DataError(f"{what} frame numbers must be integers, got dtype {f.dtype}")
    idx = _indices(indices, qf.size, rf.size)
    return np.abs(rf[idx].astype(np.int64) - qf[:, None].astype(np.int64))


def frame_accuracy(query_frames: np.ndarray, ref_frames: np.ndarray, top1: np.ndarray,
                   ks: Sequence[int] = (0, 1, 3, 5, 10)) -> dict[int, float]:
    """FDN's accuracy: the fraction of queries whose top-1 reference is within ±k frames of the query's frame.

    Tang et al., ICRA 2020, Sec. IV: Nordland and Alderley are frame-aligned, so a match is correct when its frame
    number is close to the query's; FDN's evaluation accepts ±3 frames (``k=3``).

    Args:
        query_frames: (M,) integer frame numbers.
        ref_frames: (N,) integer frame numbers.
        top1: (M,) top-1 indices, or (M, k) retrieved indices of which the first column is used.
        ks: the tolerances in frames (>= 0).

    Returns:
        ``{k: fraction}`` in [0, 1].
    """
    top1 = np.asarray(top1)
    off = frame_errors(query_frames, ref_frames, top1[:, :1] if top1.ndim == 2 else top1)[:, 0]
    m = max(off.size, 1)
    out = {}
    for k in ks:
        if int(k) < 0:
            raise RecipeError(f"frame tolerance must be >= 0 frames, got {k}")
        out[int(k)] = float((off <= int(k)).sum() / m)
    return out


# ----------------------------------------------------------------------------------------------- precision / recall

def pr_curve(scores: np.ndarray, correct: np.ndarray,
             n_positives: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision and recall of accepting each query's top-1 match when its similarity is at least a threshold.

    FDN's evaluation (Tang et al., ICRA 2020; ``fdn/evaluator.py`` of dawnos/fdn-pr): each query keeps its top-1
    match and that match's similarity; a match is a true positive when it is correct (within the frame or metre
    tolerance). Sweeping the threshold over the scores from high to low, ``precision = TP / accepted`` and
    ``recall = TP / n_positives``. FDN passes its correctness flags to scikit-learn's
    ``precision_recall_curve``, so there ``n_positives`` is the number of **correct top-1 matches** (the
    default here); give ``n_positives`` = the number of queries that have a true match in the map for the
    loop-closure convention, where a query whose top-1 is wrong still counts against recall.

    From a search: ``scores = -distances[:, 0]``; ``correct = frame_errors(...)[:, 0] <= 3`` (FDN's ±3 frames)
    or ``distance_errors(...)[:, 0] <= 25``; for the loop-closure denominator, ``n_positives = M -
    len(uncovered_queries(query_pos, ref_pos, 25))``.

    The curve follows the scikit-learn release FDN used (0.2x): ordered by increasing threshold (recall
    decreasing), it stops at the first threshold that reaches the largest recall, and ends with the point
    (recall 0, precision 1). Tied scores form one threshold.

    Args:
        scores: (M,) similarity of each query's top-1 match (higher is more similar; ``-d²`` from search).
        correct: (M,) whether each top-1 match is correct.
        n_positives: the recall denominator; ``correct.sum()`` when None.

    Returns:
        ``(precision, recall, thresholds)``: precision and recall of length T + 1, thresholds (increasing) of
        length T.

    Raises:
        DataError: shapes disagree or scores are not finite; ``n_positives`` smaller than the true positives.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    c = np.asarray(correct).reshape(-1).astype(bool)
    if s.shape != c.shape:
        raise DataError(f"pr_curve needs one score per correctness flag; got {s.size} scores and {c.size} flags")
    if not np.isfinite(s).all():
        raise DataError("pr_curve scores hold NaN or infinite values")
    total_tp = int(c.sum())
    p = total_tp if n_positives is None else int(n_positives)
    if p < total_tp:
        raise DataError(f"n_positives={p} is smaller than the {total_tp} correct matches; it must count every "
                        f"query that has a true match")
    if s.size == 0:
        return np.ones(1), np.zeros(1), np.zeros(0)
    order = np.argsort(-s, kind="stable")
    s, c = s[order], c[order]
    tps = np.cumsum(c)
    # The last position of each run of equal scores: accepting a threshold accepts all its ties.
    ends = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]
    tps = tps[ends]
    accepted = ends + 1
    thresholds = s[ends]
    last = int(np.searchsorted(tps, tps[-1]))  # first threshold at which the largest recall is reached
    tps, accepted, thresholds = tps[: last + 1], accepted[: last + 1], thresholds[: last + 1]
    precision = tps / accepted
    recall = tps / p if p > 0 else np.zeros_like(precision, dtype=np.float64)
    return np.r_[precision[::-1], 1.0], np.r_[recall[::-1], 0.0], thresholds[::-1]


def pr_auc(scores: np.ndarray, correct: np.ndarray, n_positives: int | None = None,
           rule: str = "fdn11") -> float:
    """Area under the precision-recall curve of top-1 matches (:func:`pr_curve`), FDN's way by default.

    Rules:

    * ``"fdn11"`` (FDN's published numbers): the curve is first smoothed to 11 recall levels 0, 0.1, …, 1 (the
      TREC-style smoothing FDN took from CALC, Merrill & Huang 2018): at level r, the precision is the largest
      precision from the curve's start (full recall) up to the curve point whose recall is nearest r (the first
      such point on ties), i.e. the best precision at a recall no smaller than that point's. The area is the
      trapezoid rule over those 11 points (scikit-learn's ``auc``).
    * ``"trapezoid"``: the trapezoid rule over the raw curve (``auc(recall, precision)``), no smoothing.

    Args:
        scores: (M,) similarity of each query's top-1 match.
        correct: (M,) whether each top-1 match is correct.
        n_positives: recall denominator (see :func:`pr_curve`).
        rule: ``"fdn11"`` or ``"trapezoid"``.

    Returns:
        the area in [0, 1]; 0.0 when there is nothing to recall (no positives).

    Raises:
        RecipeError: an unknown rule.
    """
    if rule not in ("fdn11", "trapezoid"):
        raise RecipeError(f"unknown PR-AUC rule {rule!r}; accepted: fdn11, trapezoid")
    precision, recall, _ = pr_curve(scores, correct, n_positives)
    if recall.max() <= 0:
        return 0.0
    if rule == "fdn11":
        levels = np.linspace(0.0, 1.0, 11)
        nearest = np.abs(levels[:, None] - recall[None, :]).argmin(axis=1)  # first index on ties
        x, y = levels, np.maximum.accumulate(precision)[nearest]
    else:
        # The curve runs in decreasing recall: integrate in increasing order.
        x, y = recall[::-1], precision[::-1]
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2.0))


# ----------------------------------------------------------------------------------------------- coverage

def nearest_reference_distance(query_pos: np.ndarray, ref_pos: np.ndarray, chunk: int = 4_000_000) -> np.ndarray:
    """Metres from each query to its nearest reference position (exact, in float64).

    Positions are centred on the reference mean first, so map coordinates such as UTM (millions of metres) keep
    their centimetres. Work is done in blocks of about ``chunk`` query-reference pairs.

    Returns:
        (M,) distances.
    """
    q = _positions(query_pos, "query")
    r = _positions(ref_pos, "reference")
    if r.shape[0] == 0:
        raise DataError("the reference pass has no positions; a reference map needs at least one image")
    if q.shape[1] != r.shape[1]:
        raise DataError(f"query positions have {q.shape[1]} coordinates but reference positions have "
                        f"{r.shape[1]}; both passes need positions in the same frame")
    centre = r.mean(axis=0)
    q, r = q - centre, r - centre
    rn = (r * r).sum(axis=1)
    out = np.empty(q.shape[0])
    step = max(1, chunk // r.shape[0])
    for s in range(0, q.shape[0], step):
        qb = q[s:s + step]
        d2 = (qb * qb).sum(axis=1)[:, None] + rn[None, :] - 2.0 * qb @ r.T
        out[s:s + step] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


def uncovered_queries(query_pos: np.ndarray, ref_pos: np.ndarray, d: float) -> np.ndarray:
    """Indices of the queries with no reference within ``d`` metres (inclusive).

    Returns:
        (U,) int64 indices, ascending.
    """
    return np.flatnonzero(nearest_reference_distance(query_pos, ref_pos) > d)


def require_coverage(query_pos: np.ndarray, ref_pos: np.ndarray, d: float, names: Sequence[str] | None = None,
                     where: str = "") -> None:
    """Stop with one line when a query has no reference within ``d`` metres (the largest evaluation threshold).

    Such a query can never be counted correct, so its pass does not cover the reference route; this is checked
    before any training starts.

    Args:
        query_pos: (M, 2) query positions in metres.
        ref_pos: (N, 2) reference positions in metres.
        d: the largest threshold, metres.
        names: the queries' file names, to name the first uncovered one.
        where: the dataset or file the queries came from, for the message.

    Raises:
        DataError: naming the first uncovered query, its distance to the nearest reference, and how many there are.
    """
    nearest = nearest_reference_distance(query_pos, ref_pos)
    bad = np.flatnonzero(nearest > d)
    if bad.size == 0:
        return
    first = int(bad[0])
    label = names[first] if names is not None and len(names) > first else f"query #{first}"
    prefix = f"{where}: " if where else ""
    raise DataError(f"{prefix}{bad.size} of {nearest.size} queries have no reference within {d:g} m (first: "
                    f"{label}, nearest reference {nearest[first]:.1f} m away); the query pass must cover the "
                    f"reference route, or the threshold must be larger")
