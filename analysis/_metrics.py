"""The one scaled distance of the analysis package, and its tolerance for "the same point".

Section states mix lengths, speeds and angles of order 1 in SI units, so distances and
residuals are measured as ``max_i |a_i - b_i| / max(1, max_i |b_i|)``: relative to the
state's magnitude for states larger than 1, absolute below. Fixed-point residuals
(:func:`scaled_residual`), deduplication of fixed points (:data:`SAME_POINT_TOL`) and the
settle test of rollouts all use it.
"""
from __future__ import annotations

import math

import numpy as np

#: two fixed points closer than this (scaled distance, :func:`scaled_distance`) are one [-]
SAME_POINT_TOL = 1e-7


def scaled_distance(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a - ref| / max(1, max |ref|) [-] (inf if either is not finite)."""
    a = np.asarray(a, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if not (np.isfinite(a).all() and np.isfinite(ref).all()):
        return math.inf
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - ref))) / max(1.0, float(np.max(np.abs(ref))))


def scaled_residual(x: np.ndarray, Px: np.ndarray) -> float:
    """The fixed-point residual max |P(x) - x| / max(1, max |x|) (inf if P(x) is not finite)."""
    return scaled_distance(Px, x)


def same_point(a: np.ndarray, b: np.ndarray, tol: float = SAME_POINT_TOL) -> bool:
    """True if ``a`` and ``b`` are one point: scaled distance from ``b`` <= ``tol``."""
    return scaled_distance(a, b) <= tol
