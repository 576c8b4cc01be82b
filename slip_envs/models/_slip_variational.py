"""Exact linearization of the SLIP return maps (apex and touchdown sections).

The stride is a composition of maps between event surfaces, each differentiated
exactly:

1. **Flight, apex → touchdown** (closed form). From the apex (y0, vx0) the hip falls
   to the touchdown height ground + l0 sin β: vy_td = −sqrt(2 g d) with
   d = y0 − ground − l0 sin β. The touchdown state relative to the foot is
   s0 = (−l0 cos β, l0 sin β, vx0, vy_td); its derivatives in (y0, vx0, β) include the
   touchdown-time variation (d vy_td / d d = g / vy_td). At a grazing touchdown
   (d = 0) the map is not differentiable.
2. **Stance** (variational equations). With s = (x, y, vx, vy) relative to the foot,
   s' = f(s) = (vx, vy, w2 (l0/r − 1) x, w2 (l0/r − 1) y − g), w2 = k/m, the
   state-transition matrix obeys Φ' = A(s) Φ, A = df/ds, Φ(0) = I. The 4 + 16
   dimensional system is integrated with GBS steps (``_integrators``) from touchdown
   to the liftoff time of the product stride (``slip.py``, which locates it to
   round-off), in equal steps no longer than the stride's base step; the steps are
   halved (the whole stance redone) while the error estimate of the state part exceeds
   VAR_STEP_TOL.
3. **Liftoff event-time correction**. With h(s) = r − l0, the liftoff time varies by
   dt = −(∇h · Φ ds0) / (∇h · f), so the liftoff state varies by
   (I − f ∇hᵀ / (∇h · f)) Φ ds0.
4. **Flight, liftoff → apex** (closed form): y' = y_lo + vy_lo² / (2 g), vx' = vx_lo;
   or, on the touchdown section, to the next touchdown: δ' = atan2(vy_td', vx_lo)
   with vy_td' = sqrt(2 g (y_lo + vy_lo²/(2g) − l0 sin β)).

Saltation. The leg is massless and its force w2 (l0/r − 1) vanishes at r = l0, so the
flight and stance vector fields agree at touchdown and liftoff: the saltation matrices
S = I + (f+ − f−) nᵀ / (nᵀ f−) are the identity, and the event-time corrections above
are the whole effect of the events. :func:`saltation_matrix` computes S for a check.

The right-hand side, step rule and Jacobian assembly here are independent of the
product integrator in ``slip.py`` (only its liftoff time is shared), so comparing
them with central differences of ``SLIP.stride`` checks both.
"""
from __future__ import annotations

import math
from collections import namedtuple
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from slip_envs.models._integrators import N_STAGES, NEVILLE, STEP_SEQUENCE
from slip_envs.models.base import CODE_INTEGRATION_FAILED, CODE_OK, real_array, real_scalar
from slip_envs.models._slip_kernels import base_step

if TYPE_CHECKING:
    from slip_envs.models.slip import SLIP, SLIPTouchdown

N_VAR = 20  #: 4 states + 16 entries of Φ (row-major)
VAR_STEP_TOL = 1e-11  #: largest error estimate of a step, state part [l0, sqrt(g l0)]
MAX_VAR_REFINEMENTS = 6  #: the step count is doubled at most this many times

#: the stance flow: outcome code, (s, Φ) at the end as a 20-vector
Flow = namedtuple("Flow", ["code", "z"])
#: a linearized stride: outcome code, the map's Jacobians in the state and the action
Jacobians = namedtuple("Jacobians", ["code", "Jx", "Ju"])


@njit(cache=True, error_model="numpy")
def _rhs(z, out, w2, l0, g):
    """d/dt of (s, Φ) for SLIP stance; z and out have length 20."""
    x, y = z[0], z[1]
    r2 = x * x + y * y
    r = math.sqrt(r2)
    s = w2 * (l0 / r - 1.0)
    out[0] = z[2]
    out[1] = z[3]
    out[2] = s * x
    out[3] = s * y - g
    c = w2 * l0 / (r2 * r)
    kxx = s - c * x * x
    kxy = -c * x * y
    kyy = s - c * y * y
    # Φ rows 0..3 at z[4 + 4 i + j]; Φ' = A Φ with A = [[0, I], [K, 0]]
    for j in range(4):
        p0 = z[4 + j]
        p1 = z[8 + j]
        out[4 + j] = z[12 + j]
        out[8 + j] = z[16 + j]
        out[12 + j] = kxx * p0 + kxy * p1
        out[16 + j] = kxy * p0 + kyy * p1


@njit(cache=True, error_model="numpy")
def _gbs(z, h, w2, l0, g, inv_v, table, out, work):
    """One GBS step of size h from z into ``out``; returns the error estimate of the
    state part (positions / l0, velocities · inv_v). ``work``: (5, 20) scratch."""
    zp, zc, zn, f0, fc = work[0], work[1], work[2], work[3], work[4]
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
    k = N_STAGES - 1
    for i in range(N_VAR):
        out[i] = table[k, k, i]
    err = 0.0
    for i in range(4):
        scale = 1.0 / l0 if i < 2 else inv_v
        err = max(err, abs(table[k, k, i] - table[k, k - 1, i]) * scale)
    return err


@njit(cache=True, error_model="numpy")
def _flow(x, y, vx, vy, t_end, w2, l0, g, h_base):
    """(s, Φ) from touchdown state (x, y, vx, vy) over the time t_end [s]."""
    table = np.empty((N_STAGES, N_STAGES, N_VAR))
    work = np.empty((5, N_VAR))
    z = np.zeros(N_VAR)
    z_next = np.empty(N_VAR)
    inv_v = 1.0 / math.sqrt(g * l0)
    n = max(1, int(math.ceil(t_end / h_base)))
    for _ in range(MAX_VAR_REFINEMENTS + 1):
        z[:] = 0.0
        z[0], z[1], z[2], z[3] = x, y, vx, vy
        for i in range(4):
            z[4 + 5 * i] = 1.0
        h = t_end / n
        worst = 0.0
        for _step in range(n):
            worst = max(worst, _gbs(z, h, w2, l0, g, inv_v, table, z_next, work))
            z[:] = z_next
        if worst <= VAR_STEP_TOL and np.isfinite(z).all():
            return Flow(CODE_OK, z)
        n *= 2
    return Flow(CODE_INTEGRATION_FAILED, z)


@njit(cache=True, error_model="numpy")
def _liftoff_derivative(z, w2, l0, g):
    """M = (I − f ∇hᵀ / (∇h · f)) Φ: the derivative of the liftoff state in the
    touchdown state, with the liftoff-time variation (h = r − l0)."""
    f = np.empty(N_VAR)
    _rhs(z, f, w2, l0, g)
    r = math.sqrt(z[0] * z[0] + z[1] * z[1])
    gh0 = z[0] / r
    gh1 = z[1] / r
    den = gh0 * f[0] + gh1 * f[1]
    M = np.empty((4, 4))
    for j in range(4):
        dt = -(gh0 * z[4 + j] + gh1 * z[8 + j]) / den
        for i in range(4):
            M[i, j] = z[4 + 4 * i + j] + f[i] * dt
    return M


@njit(cache=True, error_model="numpy")
def apex_jacobians(y0, vx0, beta, ground, w2, l0, g, h_spring, t_stance):
    """dP/dx (2×2) and dP/du (2×1) of the SLIP apex map at a successful stride whose
    stance lasts t_stance [s]."""
    Jx = np.full((2, 2), np.nan)
    Ju = np.full((2, 1), np.nan)
    sb = math.sin(beta)
    cb = math.cos(beta)
    d = y0 - ground - l0 * sb
    vy_td = -math.sqrt(2.0 * g * d)
    # touchdown state and its derivatives in (y0, vx0, beta)
    D0 = np.zeros((4, 3))
    D0[3, 0] = g / vy_td
    D0[2, 1] = 1.0
    D0[0, 2] = l0 * sb
    D0[1, 2] = l0 * cb
    D0[3, 2] = (g / vy_td) * (-l0 * cb)
    x_td = -l0 * cb
    y_td = l0 * sb
    flow = _flow(x_td, y_td, vx0, vy_td, t_stance, w2, l0, g,
                 base_step(h_spring, math.sqrt(vx0 * vx0 + vy_td * vy_td), l0))
    if flow.code != CODE_OK:
        return Jacobians(flow.code, Jx, Ju)
    M = _liftoff_derivative(flow.z, w2, l0, g)
    vy = flow.z[3]
    D3 = np.zeros((2, 4))
    D3[0, 1] = 1.0
    D3[0, 3] = vy / g
    D3[1, 2] = 1.0
    T = D3 @ M @ D0
    Jx[:, :] = T[:, 0:2]
    Ju[:, 0] = T[:, 2]
    return Jacobians(CODE_OK, Jx, Ju)


@njit(cache=True, error_model="numpy")
def touchdown_jacobians(delta, speed, beta, w2, l0, g, h_spring, t_stance):
    """dP/dδ (1×1) and dP/dβ (1×1) of the SLIP touchdown-section map at a successful
    stride whose stance lasts t_stance [s]."""
    Jx = np.full((1, 1), np.nan)
    Ju = np.full((1, 1), np.nan)
    sb = math.sin(beta)
    cb = math.cos(beta)
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    D0 = np.zeros((4, 2))
    D0[2, 0] = -speed * math.sin(delta)
    D0[3, 0] = -speed * math.cos(delta)
    D0[0, 1] = l0 * sb
    D0[1, 1] = l0 * cb
    flow = _flow(-l0 * cb, l0 * sb, vx, vy, t_stance, w2, l0, g,
                 base_step(h_spring, speed, l0))
    if flow.code != CODE_OK:
        return Jacobians(flow.code, Jx, Ju)
    M = _liftoff_derivative(flow.z, w2, l0, g)
    yl, vxl, vyl = flow.z[1], flow.z[2], flow.z[3]
    drop = yl + 0.5 * vyl * vyl / g - l0 * sb
    vyt = math.sqrt(2.0 * g * drop)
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
    return Jacobians(CODE_OK, Jx, Ju)


def _checked(jac: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    if jac.code != CODE_OK or not (np.isfinite(jac.Jx).all() and np.isfinite(jac.Ju).all()):
        raise ValueError(f"the exact linearization of this stride failed ({what}): the "
                         "variational integration did not reach its tolerance")
    return jac.Jx, jac.Ju


def linearize_apex(model: "SLIP", state: Any, action: Any, ground: Any = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P(x, u), dP/dx, dP/du) of the apex map; P is ``model.stride``'s next state.
    ValueError at a failed stride or a grazing touchdown (not differentiable)."""
    x = real_array(state, "state", (2,), model.state_names)
    beta = model._beta(action)
    gr = real_scalar(ground, "ground")
    s = model.stride(x, np.array([beta]), ground=gr)
    if s.failure is not None:
        raise ValueError(f"no linearization at a failed stride ({s.failure}) from state "
                         f"{x.tolist()} with beta {beta}")
    p = model.params
    if not x[0] - gr - p.l0 * math.sin(beta) > 0.0:
        raise ValueError("the apex map is not differentiable at a grazing touchdown "
                         "(apex exactly at the touchdown height)")
    Jx, Ju = _checked(apex_jacobians(float(x[0]), float(x[1]), beta, gr, model._w2, p.l0,
                                     p.g, model._h, s.t_stance), "apex section")
    return s.state.copy(), Jx, Ju


def linearize_touchdown(model: "SLIPTouchdown", state: Any, action: Any
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P(δ, β), dP/dδ, dP/dβ) of the touchdown-section map (flat ground)."""
    x = real_array(state, "state", (1,), model.state_names)
    beta = model._beta(action)
    s = model.stride(x, np.array([beta]))
    if s.failure is not None:
        raise ValueError(f"no linearization at a failed stride ({s.failure}) from state "
                         f"{x.tolist()} with beta {beta}")
    p = model.params
    Jx, Ju = _checked(touchdown_jacobians(float(x[0]), model.speed, beta, model._w2, p.l0,
                                          p.g, model._h, s.t_stance), "touchdown section")
    return s.state.copy(), Jx, Ju


def saltation_matrix(f_minus: np.ndarray, f_plus: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """S = I + (f+ − f−) nᵀ / (nᵀ f−) for a jump-free event with guard gradient n."""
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
