"""Canonical correlation analysis (Hotelling 1936) by the textbook construction, and Pearson correlation matrices.

The canonical correlations of two blocks ``X`` (n x p) and ``Y`` (n x q) are the singular values of ``Q_X^T Q_Y``
where ``Q_X``, ``Q_Y`` are orthonormal bases of the column spaces of the centred blocks (Bjorck & Golub, "Numerical
methods for computing angles between linear subspaces", 1973). The bases here come from the singular value
decomposition of each centred block rather than its QR factorisation: the same column space, and directions with
(numerically) no variance are dropped, so a code with a dead unit or a constant coordinate still has a
well-defined answer. The canonical weights map each block onto its canonical variates; fitted on one sample, they
are applied to another to score held-out canonical correlations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CCA", "canonical_correlations", "pearson_matrix"]


def _basis(x: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centred ``x`` -> (mean, orthonormal basis of its column space (n, r), weights (p, r) with
    ``(x - mean) @ weights == basis``)."""
    mean = x.mean(axis=0)
    xc = x - mean
    u, s, vt = np.linalg.svd(xc, full_matrices=False)
    keep = s > rtol * (s[0] if s.size else 0.0)
    if s.size == 0 or not keep.any():
        return mean, u[:, :0], vt[:0].T
    return mean, u[:, keep], vt[keep].T / s[keep]


@dataclass
class CCA:
    """Canonical weights fitted on one sample.

    Attributes:
        correlations: the canonical correlations of the fitting sample, largest first (``min(rank X, rank Y)``
            of them, each in [0, 1]).
        x_mean, y_mean: the fitting sample's column means.
        x_weights, y_weights: (p, k) and (q, k): ``(X - x_mean) @ x_weights`` are the canonical variates of ``X``
            (unit variance per sample size on the fitting sample, uncorrelated with each other).
    """

    correlations: np.ndarray
    x_mean: np.ndarray
    y_mean: np.ndarray
    x_weights: np.ndarray
    y_weights: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray, rtol: float = 1e-8) -> "CCA":
        """Fit on ``x`` (n, p) and ``y`` (n, q), both float, rows paired.

        Args:
            rtol: singular values of a centred block below ``rtol`` times its largest count as zero variance.
        """
        x, y = _as_2d(x), _as_2d(y)
        if x.shape[0] != y.shape[0]:
            raise ValueError(f"x has {x.shape[0]} rows and y {y.shape[0]}; CCA needs paired rows")
        if x.shape[0] < 2:
            raise ValueError("CCA needs at least two rows")
        mx, qx, wx = _basis(x, rtol)
        my, qy, wy = _basis(y, rtol)
        k = min(qx.shape[1], qy.shape[1])
        if k == 0:
            return cls(np.zeros(0), mx, my, wx[:, :0], wy[:, :0])
        u, s, vt = np.linalg.svd(qx.T @ qy, full_matrices=False)
        return cls(np.clip(s[:k], 0.0, 1.0), mx, my, wx @ u[:, :k], wy @ vt[:k].T)

    def transform(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The canonical variates of another sample under the fitted weights: (n, k) each."""
        return (_as_2d(x) - self.x_mean) @ self.x_weights, (_as_2d(y) - self.y_mean) @ self.y_weights

    def score(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Held-out canonical correlations: the Pearson correlation of each pair of fitted canonical variates on
        the sample ``(x, y)``, in the fitted order, as absolute values (a variate pair that is constant on the
        sample scores 0)."""
        u, v = self.transform(x, y)
        if u.shape[1] == 0:
            return np.zeros(0)
        u = u - u.mean(axis=0)
        v = v - v.mean(axis=0)
        den = np.linalg.norm(u, axis=0) * np.linalg.norm(v, axis=0)
        num = np.abs((u * v).sum(axis=0))
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        return np.clip(r, 0.0, 1.0)


def canonical_correlations(x: np.ndarray, y: np.ndarray, rtol: float = 1e-8) -> np.ndarray:
    """The canonical correlations of ``x`` and ``y`` (in-sample), largest first."""
    return CCA.fit(x, y, rtol).correlations


def pearson_matrix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(p, q) Pearson correlations between the columns of ``x`` (n, p) and of ``y`` (n, q); 0 where a column is
    constant."""
    x, y = _as_2d(x), _as_2d(y)
    xc = x - x.mean(axis=0)
    yc = y - y.mean(axis=0)
    nx = np.linalg.norm(xc, axis=0)
    ny = np.linalg.norm(yc, axis=0)
    den = np.outer(nx, ny)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (xc.T @ yc) / np.where(den > 0, den, 1.0), 0.0)


def _as_2d(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a.reshape(a.shape[0], -1) if a.ndim != 2 else a
