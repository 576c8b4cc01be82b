"""SLIPPER's stance step for a stiff P hip law: the linearly implicit midpoint rule.

The P law tau = c0 - kp phi_dot damps the pendulum rate relative to the leg with the rate
kp w_phi, where (w_l, w_theta, w_phi) = A(q)^-1 (0, -1, 1) are the accelerations that a
unit hip torque gives (A the stance inertia matrix, docs/models.md). A small pitch
inertia or a large gain makes 1 / (kp w_phi) microseconds against a stance of a second:
the explicit Gragg-Bulirsch-Stoer step of ``_slipper_eom`` then needs steps of the
relaxation time (its stability bound), hundreds of thousands of them.

This step treats that one direction implicitly. The field's Jacobian in it is the rank-one
matrix J = -kp W e_phi_dot^T (W the unit-torque accelerations in the rate rows of the
integrator state), so (I - h J) x = b is solved in closed form (Sherman-Morrison: only the
three rate rows change). The scheme is the linearly implicit midpoint rule of Bader and
Deuflhard with its smoothing step,

    (I - h J_k)(y_{k+1} - y_k) = -(I + h J_k)(y_k - y_{k-1}) + 2 h f(y_k),

i.e. y_{k+1} - y_{k-1} = 2 h f(y_k) + h J_k (y_{k+1} - 2 y_k + y_{k-1}): symmetric, so
its smoothed end value has an error expansion in h^2, extrapolated by Aitken-Neville over
the step numbers n = 2, 6, 10, 14, 22, 34 (all 2 mod 4: the smoothed value then vanishes
for the infinitely stiff component, so the step is not limited by the relaxation time;
Hairer & Wanner, Solving ODEs II, IV.9; Numerical Recipes' ``stifbs``). J_k is evaluated
at every substep point (one extra evaluation of the accelerations with every force but a
unit torque set to zero, from the generated equations; no hand-typed mechanics).

The error estimate is the tableau's, as for the explicit step: the difference of the last
two entries of the last row, in the caller's units. The signature is that of
``_slipper_eom.stance_step`` plus a scratch buffer.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from slip_envs.models._slipper_eom import stance_accel_sc, stance_field

N_STIFF = 6  #: extrapolation stages of the stiff step [-]
#: substep numbers of the stages (each 2 mod 4) [-]
STIFF_SEQUENCE = np.array([2, 6, 10, 14, 22, 34], dtype=np.int64)
#: Neville coefficients 1 / ((n_j / n_{j-k})^2 - 1) [j, k]
_NEV = np.zeros((N_STIFF, N_STIFF))
for _j in range(N_STIFF):
    for _k in range(1, _j + 1):
        _NEV[_j, _k] = 1.0 / ((STIFF_SEQUENCE[_j] / STIFF_SEQUENCE[_j - _k]) ** 2 - 1.0)
STIFF_NEVILLE = _NEV
NY = 10  #: integrator state (see _slipper_eom.stance_field) [-]
#: rows of the scratch buffer a stiff step needs: two tableau rows, 4 vectors [-]
STIFF_SCRATCH_ROWS = 2 * N_STIFF + 4


@njit(cache=True, inline="always")
def unit_torque_accel(y, m_f, m_b, r_c, I, l0):  # pragma: no cover
    """(l_dd, theta_dd, phi_dd) per unit hip torque at the configuration of y: the
    generated accelerations with no spring, no gravity, no rates and tau = 1."""
    return stance_accel_sc(y[0], y[4], y[3], y[6], y[5], 0.0, 0.0, 0.0, 1.0, m_f, m_b, r_c,
                           I, 0.0, l0, 0.0)


@njit(cache=True, inline="always")
def _solve(b, y, hk, m_f, m_b, r_c, I, l0):  # pragma: no cover
    """b <- (I + hk W e_9^T)^-1 b in place, W the unit-torque accelerations at y in the
    rate rows 7-9 (hk = h kp)."""
    w0, w1, w2 = unit_torque_accel(y, m_f, m_b, r_c, I, l0)
    x9 = b[9] / (1.0 + hk * w2)
    b[7] -= hk * w0 * x9
    b[8] -= hk * w1 * x9
    b[9] = x9


@njit(cache=True)
def stiff_step(y, f, h, out, f_out, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g,
               scratch):  # pragma: no cover
    """One extrapolated linearly implicit midpoint step of length h (module docstring).

    y, out: integrator states; f = f(y) on entry; on exit f_out = f(out). Returns the
    error estimate max_i |T[K, K]_i - T[K, K-1]_i| inv_scale[i] (NaN propagates)."""
    old = scratch[0:N_STIFF]
    new = scratch[N_STIFF:2 * N_STIFF]
    yk = scratch[2 * N_STIFF]
    dl = scratch[2 * N_STIFF + 1]
    b = scratch[2 * N_STIFF + 2]
    for j in range(N_STIFF):
        n = STIFF_SEQUENCE[j]
        hs = h / n
        hk = hs * kp
        for i in range(NY):
            dl[i] = hs * f[i]
        _solve(dl, y, hk, m_f, m_b, r_c, I, l0)
        for i in range(NY):
            yk[i] = y[i] + dl[i]
        for _ in range(n - 1):
            d = stance_field(yk[0], yk[1], yk[2], yk[3], yk[4], yk[5], yk[6], yk[7], yk[8],
                             yk[9], c0, kp, m_f, m_b, r_c, I, k, l0, g)
            for i in range(NY):
                b[i] = hs * d[i] - dl[i]
            _solve(b, yk, hk, m_f, m_b, r_c, I, l0)
            for i in range(NY):
                dl[i] += 2.0 * b[i]
                yk[i] += dl[i]
        # smoothing step
        d = stance_field(yk[0], yk[1], yk[2], yk[3], yk[4], yk[5], yk[6], yk[7], yk[8],
                         yk[9], c0, kp, m_f, m_b, r_c, I, k, l0, g)
        for i in range(NY):
            b[i] = hs * d[i] - dl[i]
        _solve(b, yk, hk, m_f, m_b, r_c, I, l0)
        for i in range(NY):
            new[0, i] = yk[i] + b[i]
        for kk in range(1, j + 1):
            c = STIFF_NEVILLE[j, kk]
            for i in range(NY):
                new[kk, i] = new[kk - 1, i] + (new[kk - 1, i] - old[kk - 1, i]) * c
        for kk in range(j + 1):
            for i in range(NY):
                old[kk, i] = new[kk, i]
    K = N_STIFF - 1
    err = 0.0
    for i in range(NY):
        out[i] = new[K, i]
        e = abs(new[K, i] - new[K - 1, i]) * inv_scale[i]
        if e > err or e != e:
            err = e
    fo = stance_field(out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
                      out[8], out[9], c0, kp, m_f, m_b, r_c, I, k, l0, g)
    for i in range(NY):
        f_out[i] = fo[i]
    return err
