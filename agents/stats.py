"""Means and 95 % confidence intervals over training seeds and evaluation episodes.

A learned policy's figure depends on two random draws: the training seed (the policy)
and the evaluation episode (reset state, terrain). Its per-episode values form an
(S seeds × E episodes) table; :func:`stratified_bootstrap` resamples it in two stages, as
the data were made: S seeds with replacement, then, within each drawn seed, E of that
seed's episodes with replacement (the episodes are strata of their seed). The statistic
is the grand mean; the interval is the percentile interval of the resampled means.

An analytic baseline has no training seed: its table is (1 × E), and its interval is
the bootstrap over episodes alone (:func:`summarize` with ``per_seed=False``, which
treats every episode as its own stratum). With one training seed a learned policy's
interval does not exist (seed-to-seed variation cannot be estimated from one seed):
``ci`` is None, never an interval over episodes dressed up as one over policies.

Paired comparisons (:func:`paired_difference`) bootstrap the per-episode difference
learned(seed, episode) − baseline(episode) in the same two stages: every policy ran the
same episodes, so the baseline's own episode-to-episode spread cancels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: bootstrap resamples
N_RESAMPLES = 4000
#: confidence level of the intervals
CONFIDENCE = 0.95
#: seed of the bootstrap's own generator (the intervals are reproducible)
BOOTSTRAP_SEED = 20240611


@dataclass
class Summary:
    """Mean and interval of one figure, with the data behind it."""

    mean: float
    ci: tuple[float, float] | None
    n_seeds: int
    n_episodes: int

    def to_json(self) -> dict[str, Any]:
        return {"mean": _f(self.mean),
                "ci": None if self.ci is None else [_f(self.ci[0]), _f(self.ci[1])],
                "n_seeds": self.n_seeds, "n_episodes": self.n_episodes}


def _f(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _table(values: Any) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"values must be a non-empty (seeds × episodes) table, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("values must be finite")
    return a


def stratified_bootstrap(values: Any, n_resamples: int = N_RESAMPLES,
                         confidence: float = CONFIDENCE, seed: int = BOOTSTRAP_SEED
                         ) -> tuple[float, float] | None:
    """Percentile interval of the grand mean of an (S × E) table by the two-stage
    bootstrap of the module docstring; None when S < 2."""
    a = _table(values)
    if not (0.0 < confidence < 1.0) or n_resamples < 1:
        raise ValueError(f"need 0 < confidence < 1 and n_resamples >= 1, got {confidence!r}, "
                         f"{n_resamples!r}")
    S, E = a.shape
    if S < 2:
        return None
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples)
    chunk = max(1, 2_000_000 // (S * E))  # bounded memory
    for start in range(0, n_resamples, chunk):
        b = min(chunk, n_resamples - start)
        s_idx = rng.integers(0, S, size=(b, S))
        e_idx = rng.integers(0, E, size=(b, S, E))
        means[start:start + b] = a[s_idx[:, :, None], e_idx].mean(axis=(1, 2))
    alpha = 1.0 - confidence
    lo, hi = np.quantile(means, [alpha / 2, 1.0 - alpha / 2])
    return float(lo), float(hi)


def summarize(values: Any, per_seed: bool = True, **kw: Any) -> Summary:
    """Mean and interval of an (S × E) table (a 1-D array is one seed's episodes).

    ``per_seed=True`` (a learned policy): the two-stage bootstrap, no interval for S = 1.
    ``per_seed=False`` (a baseline, or any figure without a training seed): every episode
    is an independent unit (the table is flattened), no interval for fewer than 2.
    """
    a = _table(values)
    if per_seed:
        return Summary(float(a.mean()), stratified_bootstrap(a, **kw), a.shape[0], a.shape[1])
    flat = a.reshape(-1, 1)
    return Summary(float(flat.mean()), stratified_bootstrap(flat, **kw), 0, flat.shape[0])


def paired_difference(learned: Any, baseline: Any, **kw: Any) -> Summary:
    """learned (S × E) − baseline (E,) per episode, summarized by the two-stage bootstrap.

    The columns must be the same episodes in the same order (paired evaluation)."""
    a = _table(learned)
    b = np.asarray(baseline, dtype=np.float64).reshape(-1)
    if b.size != a.shape[1]:
        raise ValueError(f"paired difference needs the same episodes: {a.shape[1]} vs {b.size}")
    return summarize(a - b[None, :], per_seed=True, **kw)


def survival_auc(survived: Any, multiples: Any) -> np.ndarray:
    """Area under each episode's survival-vs-level curve, normalized by the range.

    ``survived``: (..., L) 0/1 at each of L levels (multiples of the rough level, from 0
    up, increasing). Trapezoidal rule over the multiples, divided by their range: the
    mean survival over the levels from the first to the last, in [0, 1]."""
    s = np.asarray(survived, dtype=np.float64)
    m = np.asarray(multiples, dtype=np.float64).reshape(-1)
    if m.size < 2 or s.shape[-1] != m.size or not np.all(np.diff(m) > 0):
        raise ValueError(f"need >= 2 increasing levels matching the last axis, got {m.tolist()} "
                         f"and shape {s.shape}")
    widths = np.diff(m)
    area = ((s[..., 1:] + s[..., :-1]) * 0.5 * widths).sum(axis=-1)
    return area / (m[-1] - m[0])
