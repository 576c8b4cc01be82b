"""Exact linearization of the SLIP return maps (apex and touchdown sections).

The stride is a composition of maps between event surfaces, each differentiated
exactly:

1. **Flight, apex -> touchdown** (closed form). From the apex (y0, vx0) the hip falls
   to the touchdown height ground + l0 sin(beta): vy_td = -sqrt(2 g d) with
   d = y0 - ground - l0 sin(beta). The touchdown state relative to the foot is
   s0 = (-l0 cos b, l0 sin b, vx0, vy_td); its derivatives in (y0, vx0, beta) include
   the touchdown-time variation (dvy_td/dd = g / vy_td).
2. **Stance** (variational equations). With s = (x, y, vx, vy) relative to the foot,
   s' = f(s) = (vx, vy, w2 (l0/r - 1) x, w2 (l0/r - 1) y - g), w2 = k/m, and the
   state-transition matrix obeys Phi' = A(s) Phi, A = df/ds, Phi(0) = I. The 4 + 16
   dimensional system is integrated by fixed-step Gragg-Bulirsch-Stoer extrapolation
   (order 12), and the liftoff event r = l0 is located by Newton on the last step.
3. **Liftoff event-time correction**. With h(s) = r - l0, the liftoff time varies by
   dt = -(grad h . Phi ds0) / (grad h . f), so the liftoff state varies by
   (I - f grad h^T / (grad h . f)) Phi ds0.
4. **Flight, liftoff -> apex** (closed form): y' = y_lo + vy_lo^2 / (2 g), vx' = vx_lo;
   or, on the touchdown section, to the next touchdown: delta' = atan2(vy_td', vx_lo)
   with vy_td' = sqrt(2 g (y_lo + vy_lo^2/(2g) - l0 sin b)).

Saltation. The leg is massless and its force w2 (l0/r - 1) vanishes at r = l0, so
the flight and stance vector fields agree at touchdown and liftoff: the saltation
matrices S = I + (f+ - f-) n^T / (n^T f-) are the identity, and the event-time
corrections above are the whole effect of the events. ``saltation_matrix`` computes
S for a check.

This module is independent of the product integrator in
``slip_envs.models.slip`` (its own right-hand side, step sizes and event solve), so
comparing it with central differences of ``SLIP.stride`` checks both.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from slip_envs.analysis.linearize import register_exact_linearization

N_STAGES = 6  #: GBS extrapolation stages (order 2 N_STAGES)
STEP_SEQUENCE = np.array([2 * (j + 1) for j in range(N_STAGES)], dtype=np.int64)
STEPS_PER_HALF_PERIOD = 8  #: macro steps per half period pi sqrt(m/k) of the leg spring
STANCE_CAP_HALF_PERIODS = 40.0  #: stance time cap, in half periods
EVENT_MAX_ITER = 50  #: Newton iterations on the liftoff step length
EVENT_TOL = 1e-15  #: relative tolerance on the leg length at liftoff
N_VAR = 20  #: 4 states + 16 entries of Phi (row-major)

_NEV = np.zeros((N_STAGES, N_STAGES))
for _j in range(N_STAGES):
    for _k in range(1, _j + 1):
        _NEV[_j, _k] = 1.0 / ((STEP_SEQUENCE[_j] / STEP_SEQUENCE[_j - _k]) ** 2 - 1.0)
NEVILLE = _NEV

# status codes (match slip_envs.models.base CODE_*)
_OK, _NO_TOUCHDOWN, _FELL, _REVERSED, _NO_LIFTOFF, _NO_FLIGHT, _FAILED = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True)
def _rhs(z, out, w2, l0, g):
    """d/dt of (s, Phi) for SLIP stance; z and out have length 20."""
    x, y, vx, vy = z[0], z[1], z[2], z[3]
    r2 = x * x + y * y
    r = math.sqrt(r2)
    s = w2 * (l0 / r - 1.0)
    out[0] = vx
    out[1] = vy
    out[2] = s * x
    out[3] = s * y - g
    c = w2 * l0 / (r2 * r)
    kxx = s - c * x * x
    kxy = -c * x * y
    kyy = s - c * y * y
    # Phi rows 0..3 at z[4 + 4 i + j]; Phi' = A Phi
    for j in range(4):
        p0 = z[4 + j]
        p1 = z[8 + j]
        out[4 + j] = z[12 + j]
        out[8 + j] = z[16 + j]
        out[12 + j] = kxx * p0 + kxy * p1
        out[16 + j] = kxy * p0 + kyy * p1


@njit(cache=True)
def _gbs(z, h, w2, l0, g, table, zp, zc, zn, f0, fc):
    """One GBS step of size h from z; returns the new 20-vector."""
    _rhs(z, f0, w2, l0, g)
    for j in range(N_STAGES):
        n = STEP_SEQUENCE[j]
        hs = h / n
        for i in range(N_VAR):
            zp[i] = z[i]
            zc[i] = z[i] + hs * f0[i]
        for _ in range(n - 1):
            _rhs(zc, fc, w2, l0, g)
            for i in range(N_VAR):
                zn[i] = zp[i] + 2.0 * hs * fc[i]
                zp[i] = zc[i]
                zc[i] = zn[i]
        for i in range(N_VAR):
            table[j, 0, i] = zc[i]
        for kk in range(1, j + 1):
            c = NEVILLE[j, kk]
            for i in range(N_VAR):
                table[j, kk, i] = table[j, kk - 1, i] + (table[j, kk - 1, i]
                                                         - table[j - 1, kk - 1, i]) * c
    last = N_STAGES - 1
    return table[last, last].copy()


@njit(cache=True)
def _stance_var(x, y, vx, vy, w2, l0, g, h_macro, t_cap):
    """Stance from touchdown to liftoff with Phi. Returns (code, t, z[20], M[4,4]),
    M the liftoff-state derivative including the event-time correction."""
    table = np.empty((N_STAGES, N_STAGES, N_VAR))
    zp = np.empty(N_VAR)
    zc = np.empty(N_VAR)
    zn = np.empty(N_VAR)
    f0 = np.empty(N_VAR)
    fc = np.empty(N_VAR)
    z = np.zeros(N_VAR)
    z[0], z[1], z[2], z[3] = x, y, vx, vy
    for i in range(4):
        z[4 + 5 * i] = 1.0
    M = np.full((4, 4), np.nan)
    if x * vx + y * vy >= 0.0:  # the leg would extend at once: no stance
        return _OK, 0.0, z, np.eye(4)
    t = 0.0
    n_max = int(t_cap / h_macro) + 1
    for _ in range(n_max):
        zn_ = _gbs(z, h_macro, w2, l0, g, table, zp, zc, zn, f0, fc)
        if not np.isfinite(zn_).all():
            return _FAILED, t, z, M
        if zn_[1] <= 0.0:
            return _FELL, t + h_macro, zn_, M
        if zn_[2] <= 0.0:
            return _REVERSED, t + h_macro, zn_, M
        if zn_[0] * zn_[0] + zn_[1] * zn_[1] >= l0 * l0:
            # liftoff inside the step: Newton (safeguarded by bisection) on its length
            r0 = math.sqrt(z[0] ** 2 + z[1] ** 2)
            r1 = math.sqrt(zn_[0] ** 2 + zn_[1] ** 2)
            lo, hi = 0.0, h_macro
            hstep = h_macro * (l0 - r0) / (r1 - r0)
            ze = _gbs(z, hstep, w2, l0, g, table, zp, zc, zn, f0, fc)
            for _it in range(EVENT_MAX_ITER):
                r = math.sqrt(ze[0] ** 2 + ze[1] ** 2)
                gv = r - l0
                if gv >= 0.0:
                    hi = hstep
                else:
                    lo = hstep
                if abs(gv) <= EVENT_TOL * l0:
                    break
                dg = (ze[0] * ze[2] + ze[1] * ze[3]) / r
                hnew = hstep - gv / dg if dg > 0.0 else 0.5 * (lo + hi)
                if not (lo < hnew < hi):
                    hnew = 0.5 * (lo + hi)
                if hnew == hstep:
                    break
                hstep = hnew
                ze = _gbs(z, hstep, w2, l0, g, table, zp, zc, zn, f0, fc)
            # event-time correction: M = (I - f gradh^T / (gradh . f)) Phi
            r = math.sqrt(ze[0] ** 2 + ze[1] ** 2)
            _rhs(ze, fc, w2, l0, g)
            gh0 = ze[0] / r
            gh1 = ze[1] / r
            den = gh0 * fc[0] + gh1 * fc[1]
            for j in range(4):
                row_dt = -(gh0 * ze[4 + j] + gh1 * ze[8 + j]) / den
                for i in range(4):
                    M[i, j] = ze[4 + 4 * i + j] + fc[i] * row_dt
            return _OK, t + hstep, ze, M
        z = zn_
        t += h_macro
    return _NO_LIFTOFF, t, z, M


@njit(cache=True)
def apex_map_jacobian(y0, vx0, beta, ground, w2, l0, g, h_macro, t_cap):
    """SLIP apex map and its exact derivatives.

    Returns (code, P[2], Jx[2,2], Ju[2,1]); code 0 on success (else a failure code and NaN).
    """
    P = np.full(2, np.nan)
    Jx = np.full((2, 2), np.nan)
    Ju = np.full((2, 1), np.nan)
    sb = math.sin(beta)
    cb = math.cos(beta)
    d = y0 - ground - l0 * sb
    if d <= 0.0:
        return _NO_TOUCHDOWN, P, Jx, Ju
    if vx0 <= 0.0:
        return _REVERSED, P, Jx, Ju
    vy_td = -math.sqrt(2.0 * g * d)
    # touchdown state and its derivatives w.r.t. (y0, vx0, beta)
    D0 = np.zeros((4, 3))
    D0[3, 0] = g / vy_td
    D0[2, 1] = 1.0
    D0[0, 2] = l0 * sb
    D0[1, 2] = l0 * cb
    D0[3, 2] = (g / vy_td) * (-l0 * cb)
    code, t_st, z, M = _stance_var(-l0 * cb, l0 * sb, vx0, vy_td, w2, l0, g, h_macro, t_cap)
    if code != _OK:
        return code, P, Jx, Ju
    vy = z[3]
    if vy <= 0.0:
        return _NO_FLIGHT, P, Jx, Ju
    P[0] = z[1] + 0.5 * vy * vy / g
    P[1] = z[2]
    D3 = np.zeros((2, 4))
    D3[0, 1] = 1.0
    D3[0, 3] = vy / g
    D3[1, 2] = 1.0
    T = D3 @ M @ D0
    Jx[:, :] = T[:, 0:2]
    Ju[:, 0] = T[:, 2]
    return _OK, P, Jx, Ju


@njit(cache=True)
def touchdown_map_jacobian(delta, speed, beta, w2, l0, g, h_macro, t_cap):
    """SLIP touchdown-section map delta -> delta' and its exact derivatives.

    Returns (code, P[1], Jx[1,1], Ju[1,1]).
    """
    P = np.full(1, np.nan)
    Jx = np.full((1, 1), np.nan)
    Ju = np.full((1, 1), np.nan)
    sb = math.sin(beta)
    cb = math.cos(beta)
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    if vx <= 0.0:
        return _REVERSED, P, Jx, Ju
    if vy > 0.0:
        return _NO_TOUCHDOWN, P, Jx, Ju
    D0 = np.zeros((4, 2))
    D0[2, 0] = -speed * math.sin(delta)
    D0[3, 0] = -speed * math.cos(delta)
    D0[0, 1] = l0 * sb
    D0[1, 1] = l0 * cb
    code, t_st, z, M = _stance_var(-l0 * cb, l0 * sb, vx, vy, w2, l0, g, h_macro, t_cap)
    if code != _OK:
        return code, P, Jx, Ju
    yl, vxl, vyl = z[1], z[2], z[3]
    if vyl <= 0.0:
        return _NO_FLIGHT, P, Jx, Ju
    drop = yl + 0.5 * vyl * vyl / g - l0 * sb
    if drop <= 0.0:
        return _NO_TOUCHDOWN, P, Jx, Ju
    vyt = math.sqrt(2.0 * g * drop)
    P[0] = math.atan2(vyt, vxl)
    q = vxl * vxl + vyt * vyt
    a = vxl / q  # d delta' / d vyt
    b = -vyt / q  # d delta' / d vx
    dv = g / vyt  # d vyt / d drop
    D3 = np.zeros((1, 4))
    D3[0, 1] = a * dv
    D3[0, 2] = b
    D3[0, 3] = a * dv * vyl / g
    T = D3 @ M @ D0
    Jx[0, 0] = T[0, 0]
    Ju[0, 0] = T[0, 1] + a * dv * (-l0 * cb)
    return _OK, P, Jx, Ju


def saltation_matrix(f_minus: np.ndarray, f_plus: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """S = I + (f+ - f-) n^T / (n^T f-) for a jump-free event with guard gradient n."""
    f_minus = np.asarray(f_minus, dtype=np.float64)
    f_plus = np.asarray(f_plus, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    return np.eye(f_minus.size) + np.outer(f_plus - f_minus, n) / float(n @ f_minus)


def stance_vector_field(s: np.ndarray, w2: float, l0: float, g: float) -> np.ndarray:
    """f(s) of SLIP stance (foot frame), for checks."""
    x, y, vx, vy = s
    r = math.hypot(x, y)
    c = w2 * (l0 / r - 1.0)
    return np.array([vx, vy, c * x, c * y - g])


def _steps(params) -> tuple[float, float, float, float, float]:
    w2 = params.k / params.m
    half = math.pi / math.sqrt(w2)
    return w2, params.l0, params.g, half / STEPS_PER_HALF_PERIOD, STANCE_CAP_HALF_PERIODS * half


def _slip_exact(model, x, u, ground):
    w2, l0, g, h, cap = _steps(model.params)
    code, P, Jx, Ju = apex_map_jacobian(float(x[0]), float(x[1]), float(u[0]), float(ground),
                                        w2, l0, g, h, cap)
    return P, Jx, Ju


def _touchdown_exact(model, x, u, ground):
    if ground != 0.0:
        raise ValueError("SLIPTouchdown is defined on flat ground only: ground must be 0")
    w2, l0, g, h, cap = _steps(model.params)
    code, P, Jx, Ju = touchdown_map_jacobian(float(x[0]), float(model.speed), float(u[0]),
                                             w2, l0, g, h, cap)
    return P, Jx, Ju


def register() -> None:
    """Register the SLIP and SLIPTouchdown exact linearizations with slip_envs.analysis.linearize."""
    register_exact_linearization("SLIP", _slip_exact)
    register_exact_linearization("SLIPTouchdown", _touchdown_exact)


register()
