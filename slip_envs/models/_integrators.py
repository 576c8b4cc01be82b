"""Compiled building blocks shared by the stance integrators.

The stance phases are integrated with Gragg–Bulirsch–Stoer extrapolation: the
modified midpoint rule with the step sequence n_j = 2, 4, …, 2·N_STAGES, extrapolated
in h² by the Aitken–Neville scheme (Hairer, Nørsett & Wanner, *Solving ODEs I*,
§II.9). With N_STAGES = 6 the scheme has order 12, so a handful of macro steps per
stance reach round-off accuracy.

Error estimate. The extrapolation tableau T[j, k] gives one for free: the difference
of the last two entries of its last row, T[K, K] − T[K, K−1] (K = N_STAGES − 1), is
the error of T[K, K−1], a result of order 2K, and so a bound (pessimistic by a power
of the step) on the error of the returned T[K, K] (Hairer et al., §II.9, the error
estimate of ODEX). It scales as h^ESTIMATE_ORDER with the step h; the step-size rules
of the models use that exponent to decide when a halved step may grow again.
"""
from __future__ import annotations

import numpy as np
from numba import njit

N_STAGES = 6  #: extrapolation stages; order 2·N_STAGES
STEP_SEQUENCE = np.array([2 * (j + 1) for j in range(N_STAGES)], dtype=np.int64)
#: local order of the error estimate T[K, K] − T[K, K−1] in the step h (2K + 1 = 2 N_STAGES − 1)
ESTIMATE_ORDER = 2 * N_STAGES - 1

#: Neville coefficients 1 / ((n_j / n_{j-k})^2 - 1), precomputed as a table [j, k]
_NEVILLE = np.zeros((N_STAGES, N_STAGES))
for _j in range(N_STAGES):
    for _k in range(1, _j + 1):
        _NEVILLE[_j, _k] = 1.0 / ((STEP_SEQUENCE[_j] / STEP_SEQUENCE[_j - _k]) ** 2 - 1.0)
NEVILLE = _NEVILLE


@njit(cache=True, inline="always")
def neville_update(table, row, n_dim):
    """Aitken–Neville extrapolation in place: table[row, k] from table[row-1, k-1]."""
    for k in range(1, row + 1):
        c = NEVILLE[row, k]
        for i in range(n_dim):
            table[row, k, i] = table[row, k - 1, i] + (table[row, k - 1, i]
                                                       - table[row - 1, k - 1, i]) * c
