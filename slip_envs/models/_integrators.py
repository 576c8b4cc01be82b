"""Compiled building blocks shared by the stance integrators.

The stance phases are integrated with fixed-step Gragg–Bulirsch–Stoer extrapolation:
the modified midpoint rule with the step sequence n_j = 2, 4, …, 2·N_STAGES,
extrapolated in h² by the Aitken–Neville scheme (Hairer, Nørsett & Wanner, *Solving
ODEs I*, §II.9). With N_STAGES = 6 the scheme has order 12, so a handful of macro
steps per stance reach round-off accuracy. A fixed scheme (no error control) keeps
the map smooth in its inputs, which the finite-difference Jacobians rely on.
"""
from __future__ import annotations

import numpy as np
from numba import njit

N_STAGES = 6  #: extrapolation stages; order 2·N_STAGES
STEP_SEQUENCE = np.array([2 * (j + 1) for j in range(N_STAGES)], dtype=np.int64)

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
