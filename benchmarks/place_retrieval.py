"""Reference-map search for place recognition: exact faiss search against numpy, approximate indexes against exact.

    python benchmarks/place_retrieval.py                          # 10k, 100k and 1M references
    python benchmarks/place_retrieval.py --sizes 10000,100000 --queries 2000
    python benchmarks/place_retrieval.py --sizes 1000000 --indexes ivfpq --sweep ivfpq=64,128,256
    python benchmarks/place_retrieval.py --sizes 100000 --indexes hnsw --opts hnsw:m=16,ef_construction=40

Data (synthetic, not descriptors of images): references are random unit vectors of dimension 256 (``--dim``), the
size of a NetVLAD / DenseVLAD descriptor after the PCA to 256 that VPR pipelines commonly apply. Each query is a
reference chosen at random plus isotropic Gaussian noise of half the reference's norm (``--noise 0.5``: cosine
about 0.89 to its source), renormalised, so every query has one clearly nearest reference and recall means
something. Unstructured random vectors are the hard case for approximate indexes (no clusters to exploit), so the
recall figures are conservative for real descriptors. ``--spectrum ALPHA`` gives the references a decaying
per-dimension scale (i+1)^-ALPHA instead, closer to PCA-reduced descriptors.

For every size the script prints:

* exact (``IndexFlatL2``) against a plain numpy search (``‖q‖² + ‖r‖² − 2 q·r`` in float64, in chunks): the
  fraction of queries with the same top-1 index and the largest absolute difference of the top-1 squared distance;
* for each approximate index: build seconds, queries/s, the speed-up over exact's queries/s, and recall@1 against
  exact (the fraction of queries whose approximate top-1 is exact's top-1), plus each method's top-1 hit rate on
  the reference the query was drawn from.

Timings use all of torch's threads (``sync_threads``), queries in one batch, after one warm-up batch; they are
reported, never asserted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugins" / "place"))

from domadapt_place.retrieval import ReferenceIndex, sync_threads  # noqa: E402


SEARCH_KNOB = {"hnsw": "ef_search", "ivf": "nprobe", "ivfpq": "nprobe"}


def unit_rows(rng: np.random.Generator, n: int, d: int, alpha: float = 0.0, chunk: int = 200_000) -> np.ndarray:
    """Gaussian rows with per-dimension std (i + 1)^-alpha, scaled to unit norm (alpha 0: uniform on the sphere)."""
    scale = (np.arange(1, d + 1, dtype=np.float32) ** -alpha)[None, :]
    out = np.empty((n, d), np.float32)
    for s in range(0, n, chunk):
        x = rng.standard_normal((min(chunk, n - s), d), dtype=np.float32) * scale
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        out[s:s + x.shape[0]] = x
    return out


def numpy_top1(reference: np.ndarray, queries: np.ndarray, chunk: int = 50_000) -> tuple[np.ndarray, np.ndarray]:
    """Top-1 squared L2 distance and index by plain numpy in float64 (the independent reference)."""
    q = queries.astype(np.float64)
    qn = (q * q).sum(1)
    best_d = np.full(q.shape[0], np.inf)
    best_i = np.zeros(q.shape[0], np.int64)
    for s in range(0, reference.shape[0], chunk):
        r = reference[s:s + chunk].astype(np.float64)
        d2 = qn[:, None] + (r * r).sum(1)[None, :] - 2.0 * q @ r.T
        i = d2.argmin(1)
        d = d2[np.arange(q.shape[0]), i]
        better = d < best_d
        best_d[better], best_i[better] = d[better], i[better] + s
    return best_d, best_i


def timed_search(index: ReferenceIndex, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, float]:
    index.search(queries[: min(100, len(queries))], k)  # warm-up (page faults, OpenMP pool)
    t = time.perf_counter()
    d, i = index.search(queries, k)
    return d, i, time.perf_counter() - t


def parse_opts(items: list[str]) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for item in items:
        name, _, kv = item.partition(":")
        for pair in filter(None, kv.split(",")):
            key, _, value = pair.partition("=")
            out.setdefault(name, {})[key] = int(value)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="10000,100000,1000000", help="comma-separated reference counts")
    p.add_argument("--queries", type=int, default=2000)
    p.add_argument("--dim", type=int, default=256)
    p.add_argument("--noise", type=float, default=0.5, help="query noise norm relative to the unit reference")
    p.add_argument("--spectrum", type=float, default=0.0,
                   help="alpha: per-dimension std (i+1)^-alpha of the references (0: uniform on the sphere)")
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--indexes", default="ivfpq,ivf", help="approximate indexes to compare with exact")
    p.add_argument("--opts", nargs="*", default=[], help="per-index options, e.g. hnsw:ef_search=64 ivf:nprobe=64")
    p.add_argument("--sweep", nargs="*", default=[],
                   help="search-time values to try on one build, e.g. ivf=16,32,64 hnsw=64,128")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    opts = parse_opts(args.opts)
    sweep = dict(item.split("=", 1) for item in args.sweep)

    print(f"threads {sync_threads()}  dim {args.dim}  spectrum alpha {args.spectrum}  queries {args.queries}  "
          f"noise {args.noise}  k {args.k}")
    for n in (int(s) for s in args.sizes.split(",")):
        rng = np.random.default_rng(args.seed)
        ref = unit_rows(rng, n, args.dim, args.spectrum)
        source = rng.integers(0, n, args.queries)
        qry = ref[source] + args.noise * unit_rows(rng, args.queries, args.dim)
        qry /= np.linalg.norm(qry, axis=1, keepdims=True)

        t = time.perf_counter()
        exact = ReferenceIndex(ref, "exact")
        build = time.perf_counter() - t
        de, ie, te = timed_search(exact, qry, args.k)
        nd, ni = numpy_top1(ref, qry)
        qps_exact = len(qry) / te
        print(f"\nN={n:>9,d}  exact   build {build:7.1f} s  {qps_exact:10.0f} q/s  "
              f"top-1 = numpy {np.mean(ie[:, 0] == ni):.4f}  max |d2 - numpy| {np.abs(de[:, 0] - nd).max():.2e}  "
              f"top-1 = source {np.mean(ie[:, 0] == source):.4f}", flush=True)
        for name in filter(None, args.indexes.split(",")):
            t = time.perf_counter()
            approx = ReferenceIndex(ref, name, **opts.get(name, {}))
            build = time.perf_counter() - t
            knob = SEARCH_KNOB[name]
            values = [int(v) for v in sweep[name].split(",")] if name in sweep else [approx.options[knob]]
            for value in values:
                approx.tune(**{knob: value})
                da, ia, ta = timed_search(approx, qry, args.k)
                qps = len(qry) / ta
                shown = ", ".join(f"{k}={v}" for k, v in approx.options.items())
                print(f"{'':12s}{name:7s} build {build:7.1f} s  {qps:10.0f} q/s  x{qps / qps_exact:6.1f} exact  "
                      f"recall@1 vs exact {np.mean(ia[:, 0] == ie[:, 0]):.4f}  "
                      f"top-1 = source {np.mean(ia[:, 0] == source):.4f}  ({shown})", flush=True)
            del approx
        del exact, ref


if __name__ == "__main__":
    main()
