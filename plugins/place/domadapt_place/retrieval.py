"""Nearest-reference search: each query descriptor against the reference map, with faiss.

Retrieval-based place recognition locates a query image by the reference images whose global descriptors lie
nearest to its own (Han et al., "Multispectral Domain Invariant Image for Retrieval-based Place Recognition",
ICRA 2020, Sec. IV; Tang et al., "Adversarial feature disentanglement for place recognition across changing
appearance", ICRA 2020, Sec. IV). Every index here ranks by **squared L2 distance** between the rows exactly as
they are given, and returns squared L2 distances, whichever index answers. Descriptors of this plugin are
L2-normalised (``descriptors.base``), so ``d² = 2 - 2·cos`` and the ranking is the cosine ranking; a
similarity for precision-recall is ``-d²`` (or ``1 - d²/2``, the cosine, for unit rows).

Indexes (``index=``):

* ``"exact"``: ``faiss.IndexFlatL2``, brute force with BLAS. The reference answer, and the default.
* ``"ivfpq"``: the approximate index for large maps. Inverted lists over k-means cells (``nlist``, default
  ``4·√N`` rounded, at most ``N // 39`` so every centroid has faiss's 39 training points), of which ``nprobe``
  (default 128) are scanned per query with 4-bit product-quantised codes (``pq_m`` sub-quantisers, default the
  largest divisor of D up to D / 4, i.e. 64 for D = 256) in faiss's SIMD "fast scan"; the best
  ``k_factor · k`` candidates (default 32) are re-ranked on the raw vectors (``IndexRefineFlat``), so returned
  distances are exact. Chosen with ``benchmarks/place_retrieval.py`` on the hard case of unstructured random
  unit vectors, D = 256, queries near references: at one million references nprobe 64 / 128 / 256 gave
  recall@1 against exact 0.988 / 0.997 / 1.000 at 93 / 77 / 53 times exact's queries per second (2 shared
  CPU cores); at 100k, nprobe 32 / 64 / 128 gave 0.996 / 1.000 / 1.000 at 17 / 14 / 11 times.
* ``"ivf"``: ``faiss.IndexIVFFlat`` on the same cells (``nlist``, ``nprobe`` default 32), scanning raw vectors.
  At one million unstructured references it trades recall against speed far worse than ``ivfpq`` (nprobe 16:
  0.90 at 11x exact; nprobe 64: 0.988 at 3.4x); kept for maps whose memory cannot hold the codes and vectors.
* ``"hnsw"``: ``faiss.IndexHNSWFlat`` (``m`` 32, ``ef_construction`` 80, ``ef_search`` 128). On unstructured
  256-d vectors it was slower than exact at 100k references (0.983 recall@1), and its build is the slowest;
  it suits descriptors of low intrinsic dimension.

``ReferenceIndex.tune`` changes the search-time options (``nprobe``, ``k_factor``, ``ef_search``) without a
rebuild. Building an IVF index runs k-means on 64 points per cell for 10 iterations (a few minutes at 1M
references on two cores).

A query for which an approximate index finds fewer than ``k`` references (a few probed IVF cells holding fewer
than ``k`` points) is answered again by exact search, so every result row is full.
"""

from __future__ import annotations

import math
from typing import Any

import faiss
import numpy as np

from domadapt.plugin import DataError, RecipeError

__all__ = ["INDEXES", "ReferenceIndex", "search", "sync_threads"]

INDEXES = ("exact", "hnsw", "ivf", "ivfpq")

# Options each index accepts, with their defaults (None: computed from the reference count).
_OPTIONS: dict[str, dict[str, Any]] = {
    "exact": {},
    "hnsw": {"m": 32, "ef_construction": 80, "ef_search": 128},
    "ivf": {"nlist": None, "nprobe": 32, "seed": 1234},
    "ivfpq": {"nlist": None, "nprobe": 128, "pq_m": None, "k_factor": 32, "seed": 1234},
}

_SEARCH_OPTIONS = {"exact": (), "hnsw": ("ef_search",), "ivf": ("nprobe",), "ivfpq": ("nprobe", "k_factor")}


def sync_threads() -> int:
    """Give faiss's OpenMP pool torch's intra-op thread count, so one setting (``torch.set_num_threads``, or the
    run's ``OMP_NUM_THREADS``) governs both and the two libraries do not oversubscribe a shared CPU.

    Returns:
        the thread count faiss now uses.
    """
    import torch

    n = max(1, int(torch.get_num_threads()))
    faiss.omp_set_num_threads(n)
    return n


def _as_matrix(x: Any, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise DataError(f"{what} descriptors must be a numeric (rows, dim) array; could not convert: {e}") from None
    if a.ndim != 2:
        raise DataError(f"{what} descriptors must be a 2-D array (rows, dim); got shape {tuple(a.shape)}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise DataError(
            f"{what} descriptors hold NaN or infinite values in {rows.size} of {a.shape[0]} rows (first: row "
            f"{int(rows[0])}); a descriptor that failed to compute must be dropped or fixed before search")
    # faiss reads the buffer directly: it must be C-contiguous float32.
    return np.ascontiguousarray(a)


def _divisor_at_most(n: int, cap: int) -> int:
    return max(m for m in range(1, cap + 1) if n % m == 0)


def _resolve_options(index: str, opts: dict[str, Any]) -> dict[str, Any]:
    if index not in _OPTIONS:
        raise RecipeError(f"unknown retrieval index {index!r}; accepted: {', '.join(INDEXES)}")
    accepted = _OPTIONS[index]
    unknown = sorted(set(opts) - set(accepted))
    if unknown:
        names = ", ".join(accepted) if accepted else "none"
        raise RecipeError(f"unknown option(s) {', '.join(unknown)} for retrieval index {index!r}; accepted: {names}")
    resolved = {**accepted, **opts}
    for key, value in resolved.items():
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < (0 if key == "seed" else 1):
            raise RecipeError(f"retrieval index {index!r} option {key} must be a positive integer, got {value!r}")
    return resolved


class ReferenceIndex:
    """The reference map's descriptors in a faiss index, built once and searched by any number of query batches.

    Args:
        reference: (N, D) reference descriptors; converted to float32.
        index: one of :data:`INDEXES`.
        **opts: the index's options (see the module docstring); unknown ones are refused.

    Raises:
        DataError: the reference is not a 2-D array, is empty, or holds NaN / infinite rows.
        RecipeError: an unknown index or option, or an option that is not a positive integer.
    """

    def __init__(self, reference: np.ndarray, index: str = "exact", **opts: Any):
        self.kind = index
        self.options = _resolve_options(index, opts)
        ref = _as_matrix(reference, "reference")
        if ref.shape[0] == 0 or ref.shape[1] == 0:
            raise DataError(f"the reference map is empty (descriptor array of shape {tuple(ref.shape)}); "
                            f"a reference pass needs at least one image with a descriptor of dimension >= 1")
        self.size, self.dim = ref.shape
        # Kept (not copied) for the exact fallback of approximate indexes.
        self._reference = ref
        sync_threads()
        self.index = self._build(ref)

    def _build(self, ref: np.ndarray) -> faiss.Index:
        n, d = ref.shape
        o = self.options
        if self.kind == "exact":
            index = faiss.IndexFlatL2(d)
        elif self.kind == "hnsw":
            index = faiss.IndexHNSWFlat(d, o["m"], faiss.METRIC_L2)
            index.hnsw.efConstruction = o["ef_construction"]
            index.hnsw.efSearch = o["ef_search"]
        else:
            nlist = o["nlist"]
            if nlist is None:
                # faiss's rule of thumb (4·sqrt(N) cells), kept to at least 39 training points per centroid.
                nlist = int(min(max(1, round(4 * math.sqrt(n))), max(1, n // 39)))
            if nlist > n:
                raise RecipeError(f"retrieval index {self.kind!r} option nlist={nlist} exceeds the {n} references; "
                                  f"accepted: 1..{n}")
            o["nlist"] = nlist
            quantizer = faiss.IndexFlatL2(d)
            if self.kind == "ivf":
                index = ivf = faiss.IndexIVFFlat(quantizer, d, nlist, faiss.METRIC_L2)
            else:
                pq_m = o["pq_m"] or _divisor_at_most(d, max(1, d // 4))
                if d % pq_m:
                    raise RecipeError(f"retrieval index 'ivfpq' option pq_m={pq_m} must divide the descriptor "
                                      f"dimension {d}")
                o["pq_m"] = pq_m
                # 4-bit codes scanned with SIMD lookups ("fast scan") make probing many cells cheap; the
                # shortlist of k_factor * k candidates is then re-ranked on the raw vectors, so the distances
                # returned are exact squared L2 and PQ's coarseness only decides the shortlist.
                ivf = faiss.IndexIVFPQFastScan(quantizer, d, nlist, pq_m, 4, faiss.METRIC_L2)
                index = faiss.IndexRefineFlat(ivf)
                index.k_factor = o["k_factor"]
            ivf.cp.seed = o["seed"]
            ivf.cp.verbose = False
            # faiss trains on up to 256 points per centroid for 25 iterations by default: at a million references
            # that is minutes of k-means for cells whose exact placement hardly changes recall (cells only decide
            # which lists are scanned). 64 points per centroid and 10 iterations cost a tenth of that.
            ivf.cp.max_points_per_centroid = 64
            ivf.cp.niter = 10
            index.train(ref)
            ivf.nprobe = min(o["nprobe"], nlist)
            self._ivf = ivf
            self._quantizer = quantizer  # the IVF index does not own its Python-side quantizer
        index.add(ref)
        return index

    def tune(self, **opts: int) -> None:
        """Change the search-time option of an approximate index without rebuilding it.

        Args:
            **opts: ``ef_search`` for ``"hnsw"``, ``nprobe`` for ``"ivf"``.

        Raises:
            RecipeError: an option this index does not have at search time, or not a positive integer.
        """
        accepted = _SEARCH_OPTIONS[self.kind]
        unknown = sorted(set(opts) - set(accepted))
        if unknown:
            raise RecipeError(f"retrieval index {self.kind!r} has no search-time option {', '.join(unknown)}; "
                              f"accepted: {', '.join(accepted) if accepted else 'none'}")
        resolved = _resolve_options(self.kind, opts)
        for key in opts:
            self.options[key] = resolved[key]
        if "ef_search" in opts:
            self.index.hnsw.efSearch = self.options["ef_search"]
        if "nprobe" in opts:
            self._ivf.nprobe = min(self.options["nprobe"], self.options["nlist"])
        if "k_factor" in opts:
            self.index.k_factor = self.options["k_factor"]

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest references of every query.

        Args:
            queries: (M, D) query descriptors, D the reference's dimension.
            k: how many references per query; clamped to the reference count N.

        Returns:
            ``(distances, indices)``, each (M, min(k, N)): squared L2 distances (float32, ascending per row) and
            reference row indices (int64).

        Raises:
            DataError: the queries are not (M, D) with the reference's D, or hold NaN / infinite rows.
            RecipeError: ``k`` is not a positive integer.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise RecipeError(f"the number of retrieved references k must be a positive integer, got {k!r}")
        q = _as_matrix(queries, "query")
        if q.shape[1] != self.dim:
            raise DataError(f"query descriptors have dimension {q.shape[1]} but the reference map's have "
                            f"{self.dim}; both passes must be described by the same descriptor")
        k = int(min(k, self.size))
        if q.shape[0] == 0:
            return np.zeros((0, k), np.float32), np.zeros((0, k), np.int64)
        sync_threads()
        distances, indices = self.index.search(q, k)
        short = (indices < 0).any(axis=1)
        if short.any():
            distances[short], indices[short] = faiss.knn(q[short], self._reference, k)
        return distances, indices.astype(np.int64, copy=False)

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v}" for k, v in self.options.items())
        return f"ReferenceIndex({self.kind!r}, size={self.size}, dim={self.dim}{', ' + opts if opts else ''})"


def search(reference: np.ndarray, queries: np.ndarray, k: int, index: str = "exact",
           **opts: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest references of every query by squared L2 distance (builds a :class:`ReferenceIndex`).

    Args:
        reference: (N, D) reference descriptors.
        queries: (M, D) query descriptors.
        k: references per query, clamped to N.
        index: ``"exact"`` (default), ``"hnsw"`` or ``"ivf"``.
        **opts: the index's options (module docstring).

    Returns:
        ``(distances, indices)``, each (M, min(k, N)), squared L2 distances ascending per row.

    Raises:
        DataError: empty reference, dimension mismatch, NaN / infinite rows.
        RecipeError: unknown index or option, ``k`` < 1.
    """
    return ReferenceIndex(reference, index, **opts).search(queries, k)
