"""Closed-form Poincaré maps of the vertical hopper's pitch (notes §2.2-2.3), deadbeat
and LQR gains, and the source's stability region over (kp, kd).

Notation (notes §2.2): contact time α [s], period T [s], stance force f [N], pitch
inertia I [kg m^2]; with the foot placement Δx = kp θ + kd θ̇ [m],

    K = ½ (f/I) kp,   C = ½ (f/I) kd     [1/s^2 per rad, 1/s].

Maps of the liftoff-to-liftoff pitch state (θ, θ̇):

* discrete P   M = [[1 − α²K, T], [−2αK, 1]]                       (eq. 11)
* discrete PD  M = [[1 − α²K, T − α²C], [−2αK, 1 − 2αC]]            (eq. 19)
* continuous P / PD  M = e^{Aα} [[1, T − α], [0, 1]],
  A = [[0, 1], [−2K, 0]] or [[0, 1], [−2K, −2C]]                    (eqs. 27-33),
  through ``scipy.linalg.expm`` or the notes' expanded MATLAB forms (which agree
  wherever they are defined: C² ≠ 2K for PD, K ≠ 0 for P).
* the general hybrid linear map (eq. 37) for ż = A z + B with a linear guard.

Stability (notes §2.2.3): discrete P is never stable, det M = 1 + αK(2T − α) > 1 for
K > 0 (and tr M > 2 for K < 0); continuous P has det M = 1, so at best marginal.
Deadbeat discrete PD: tr M = det M = 0 gives K = 1/(2αT), C = (2 − α²K)/(2α).

The source's stability study sweeps (kp, kd) at a period T and duty factor α/T with
m = 1, I = 0.5 and f = (T/α) m g, and plots max |λ| where the map is stable:
:func:`stability_region`, and ``python -m slip_envs.analysis hopper-region`` (:func:`register_cli`).
"""
from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import scipy.linalg

from slip_envs.analysis._cli import finite_float, int_arg, positive_float, real_arg, write_json

#: gravitational acceleration used by the source's study [m/s^2]
G_DEFAULT = 9.81
#: the source's study: body mass [kg] and pitch inertia [kg m^2]
M_SOURCE = 1.0
I_SOURCE = 0.5
#: a map counts as asymptotically stable only if max|λ| < 1 − MARGINAL_TOL [-]; this keeps
#: the marginal continuous-P maps (det M = 1, |λ| = 1 up to round-off) out of the region
MARGINAL_TOL = 1e-9
#: the four control types of the source's study
CONTROLS = ("discrete_p", "discrete_pd", "continuous_p", "continuous_pd")
#: how control_map evaluates the continuous maps
METHODS = ("expm", "closed", "cayley")


# ---------------------------------------------------------------------------------
# gains and setups
# ---------------------------------------------------------------------------------
def gains_to_KC(kp: Any, kd: Any, f: float, I: float) -> tuple[Any, Any]:  # noqa: E741
    """(K, C) = (½ (f/I) kp, ½ (f/I) kd) (notes §2.2.2-2.2.3)."""
    return 0.5 * f / I * np.asarray(kp, dtype=float), 0.5 * f / I * np.asarray(kd, dtype=float)


def KC_to_gains(K: Any, C: Any, f: float, I: float) -> tuple[Any, Any]:  # noqa: E741
    """(kp, kd) [m/rad, m s/rad] from (K, C): kp = 2 I K / f, kd = 2 I C / f."""
    return 2.0 * I / f * np.asarray(K, dtype=float), 2.0 * I / f * np.asarray(C, dtype=float)


@dataclass(frozen=True)
class PitchSetup:
    """The constants of the impulse hopper's pitch map: f [N], I [kg m^2], α [s], T [s]."""

    f: float
    I: float  # noqa: E741
    alpha: float
    T: float

    def __post_init__(self) -> None:
        for name in ("f", "I", "alpha", "T"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PitchSetup.{name} must be finite and > 0, got {v!r}")
        if not self.T > self.alpha:
            raise ValueError(f"PitchSetup.T must exceed the contact time alpha = {self.alpha!r} s, "
                             f"got T = {self.T!r}")

    @property
    def duty(self) -> float:
        return self.alpha / self.T


def source_setup(period: float, duty: float, m: float = M_SOURCE, I: float = I_SOURCE,  # noqa: E741
                 g: float = G_DEFAULT) -> PitchSetup:
    """The source's study: α = duty·T, f = (T/α) m g (so that T = f α/(m g))."""
    _check_period_duty(period, duty)
    if not (math.isfinite(m) and m > 0 and math.isfinite(g) and g > 0):
        raise ValueError(f"m and g must be finite and > 0, got m={m!r}, g={g!r}")
    alpha = duty * period
    return PitchSetup(f=period / alpha * m * g, I=I, alpha=alpha, T=period)


def setup_from_params(params: Any) -> PitchSetup:
    """PitchSetup of an impulse-mode :class:`slip_envs.models.hopper.HopperParams`."""
    if params.vertical != "impulse":
        raise ValueError("setup_from_params needs vertical='impulse' params; for 'spring' "
                         "use pitch_map_ab(params)")
    return PitchSetup(f=params.f, I=params.I, alpha=params.contact_time, T=params.period)


def _check_period_duty(period: float, duty: float) -> None:
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ValueError(f"period must be finite and > 0 s, got {period!r}")
    if not (isinstance(duty, (int, float)) and 0.0 < duty < 1.0):
        raise ValueError(f"duty factor must be in (0, 1), got {duty!r}")


# ---------------------------------------------------------------------------------
# the closed-form maps
# ---------------------------------------------------------------------------------
def _mat(a11: Any, a12: Any, a21: Any, a22: Any) -> np.ndarray:
    a11, a12, a21, a22 = np.broadcast_arrays(*(np.asarray(v) for v in (a11, a12, a21, a22)))
    return np.stack([np.stack([a11, a12], -1), np.stack([a21, a22], -1)], -2)


def discrete_p_map(kp: Any, s: PitchSetup) -> np.ndarray:
    """Discrete proportional control Δx = kp θ_n: M = [[1 − α²K, T], [−2αK, 1]] (eq. 11).

    ``kp`` may be an array; the result has shape kp.shape + (2, 2).
    """
    K, _ = gains_to_KC(kp, 0.0, s.f, s.I)
    a = s.alpha
    return _mat(1.0 - a * a * K, np.full_like(K, s.T), -2.0 * a * K, np.ones_like(K))


def discrete_pd_map(kp: Any, kd: Any, s: PitchSetup) -> np.ndarray:
    """Discrete PD Δx = kp θ_n + kd θ̇_n: M = [[1 − α²K, T − α²C], [−2αK, 1 − 2αC]] (eq. 19)."""
    K, C = gains_to_KC(kp, kd, s.f, s.I)
    a = s.alpha
    return _mat(1.0 - a * a * K, s.T - a * a * C, -2.0 * a * K, 1.0 - 2.0 * a * C)


def _flight_shear(s: PitchSetup) -> np.ndarray:
    return np.array([[1.0, s.T - s.alpha], [0.0, 1.0]])


def continuous_pd_map(kp: Any, kd: Any, s: PitchSetup) -> np.ndarray:
    """Continuous PD in stance: M = e^{Aα} [[1, T − α], [0, 1]], A = [[0, 1], [−2K, −2C]]
    (eqs. 32-33), by ``scipy.linalg.expm`` (batched over array gains)."""
    K, C = gains_to_KC(kp, kd, s.f, s.I)
    K, C = np.broadcast_arrays(K, C)
    A = _mat(np.zeros_like(K), np.ones_like(K), -2.0 * K, -2.0 * C)
    return scipy.linalg.expm(A * s.alpha) @ _flight_shear(s)


#: |δ| below which sinh(δ)/δ is summed as its series 1 + δ²/6 + δ⁴/120 (error < 1e-18) [-]
SINHC_SERIES_BELOW = 1e-3


def expm2(X: np.ndarray) -> np.ndarray:
    """e^X of (..., 2, 2) real matrices by the Cayley–Hamilton form (vectorised):
    e^X = e^μ [cosh δ I + (sinh δ / δ)(X − μ I)], μ = tr X / 2, δ² = μ² − det X
    (complex δ for a rotation). Agrees with ``scipy.linalg.expm`` to round-off and is
    ~10⁴ times faster on large grids."""
    X = np.asarray(X, dtype=float)
    mu = 0.5 * (X[..., 0, 0] + X[..., 1, 1])
    det = X[..., 0, 0] * X[..., 1, 1] - X[..., 0, 1] * X[..., 1, 0]
    delta = np.sqrt((mu * mu - det).astype(complex))
    small = np.abs(delta) < SINHC_SERIES_BELOW
    d2 = delta * delta
    safe = np.where(small, 1.0, delta)
    sinhc = np.where(small, 1.0 + d2 / 6.0 + d2 * d2 / 120.0, np.sinh(safe) / safe)
    c = np.real(np.exp(mu) * np.cosh(delta))
    k = np.real(np.exp(mu) * sinhc)
    eye = np.eye(2)
    return c[..., None, None] * eye + k[..., None, None] * (X - mu[..., None, None] * eye)


def continuous_pd_map_fast(kp: Any, kd: Any, s: PitchSetup) -> np.ndarray:
    """:func:`continuous_pd_map` through :func:`expm2` instead of scipy (for large grids)."""
    K, C = gains_to_KC(kp, kd, s.f, s.I)
    K, C = np.broadcast_arrays(K, C)
    A = _mat(np.zeros_like(K), np.ones_like(K), -2.0 * K, -2.0 * C)
    return expm2(A * s.alpha) @ _flight_shear(s)


def continuous_p_map(kp: Any, s: PitchSetup) -> np.ndarray:
    """Continuous P in stance: M = e^{Aα} [[1, T − α], [0, 1]], A = [[0, 1], [−2K, 0]]
    (eqs. 27-31), by ``scipy.linalg.expm``."""
    return continuous_pd_map(kp, 0.0, s)


def continuous_p_map_closed(kp: Any, s: PitchSetup) -> np.ndarray:
    """The notes' expanded form of eq. 31 (MATLAB output, §2.3.1), with a = α:

    M11 = (e^{√2√−K a} + e^{−√2√−K a})/2,
    M12 = M11 (T − a) + √2 (e^{√2√−K a} − e^{−√2√−K a}) / (4 √−K),
    M21 = √2√−K (e^{√2√−K a} − e^{−√2√−K a})/2,
    M22 = M11 + M21 (T − a).

    Evaluated in complex arithmetic (√−K is imaginary for K > 0) and returned real.
    Undefined at K = 0 (division by √−K): NaN there.
    """
    K, _ = gains_to_KC(kp, 0.0, s.f, s.I)
    K = np.asarray(K, dtype=complex)
    a, T = s.alpha, s.T
    r = np.sqrt(-K)
    with np.errstate(divide="ignore", invalid="ignore"):
        ep, em = np.exp(math.sqrt(2.0) * r * a), np.exp(-math.sqrt(2.0) * r * a)
        m11 = ep / 2 + em / 2
        m12 = m11 * (T - a) + (math.sqrt(2.0) * ep - math.sqrt(2.0) * em) / (4.0 * r)
        m21 = math.sqrt(2.0) * r * ep / 2 - math.sqrt(2.0) * r * em / 2
        m22 = ep / 2 + em / 2 + m21 * (T - a)
    M = _mat(m11, m12, m21, m22)
    out = np.real(M)
    out[np.broadcast_to((K == 0)[..., None, None], out.shape)] = np.nan
    return out


def continuous_pd_map_closed(kp: Any, kd: Any, s: PitchSetup) -> np.ndarray:
    """The notes' expanded form of eq. 33 (MATLAB output, §2.3.2), with a = α and
    r = √(C² − 2K):

    M11 = (C e^{(r−C)a} − C e^{−(C+r)a} + r e^{(r−C)a} + r e^{−(C+r)a}) / (2r),
    M12 = (e^{(r−C)a} − e^{−(C+r)a}) / (2r) + (T − a) M11,
    M21 = −K (e^{(r−C)a} − e^{−(C+r)a}) / r,
    M22 = (C e^{−(C+r)a} − C e^{(r−C)a} + r e^{(r−C)a} + r e^{−(C+r)a}) / (2r) + (T − a) M21.

    (The notes' typeset M22 has stray closing brackets; this is its evident meaning,
    and the one that equals expm.) Complex arithmetic; undefined where C² = 2K
    (r = 0, the critically damped stance): NaN there.
    """
    K, C = gains_to_KC(kp, kd, s.f, s.I)
    K, C = np.broadcast_arrays(np.asarray(K, dtype=complex), np.asarray(C, dtype=complex))
    a, T = s.alpha, s.T
    r = np.sqrt(C * C - 2.0 * K)
    with np.errstate(divide="ignore", invalid="ignore"):
        ep, em = np.exp((r - C) * a), np.exp(-(C + r) * a)
        m11 = (C * ep - C * em + r * ep + r * em) / (2.0 * r)
        m12 = (ep - em) / (2.0 * r) + (T - a) * m11
        m21 = -(K * ep - K * em) / r
        m22 = (C * em - C * ep + r * ep + r * em) / (2.0 * r) + (T - a) * m21
    out = np.real(_mat(m11, m12, m21, m22))
    out[np.broadcast_to((r == 0)[..., None, None], out.shape)] = np.nan
    return out


def control_map(control: str, kp: Any, kd: Any, s: PitchSetup, method: str = "expm") -> np.ndarray:
    """The pitch map of one of :data:`CONTROLS` (kd ignored by the P types).

    ``method`` selects how the continuous maps are evaluated: "expm" (scipy), "closed"
    (the notes' expanded forms) or "cayley" (:func:`expm2`, fast on large grids).
    """
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    kp, kd = np.broadcast_arrays(np.asarray(kp, dtype=float), np.asarray(kd, dtype=float))
    if control == "discrete_p":
        return discrete_p_map(kp, s)
    if control == "discrete_pd":
        return discrete_pd_map(kp, kd, s)
    if control == "continuous_p":
        kd = np.zeros_like(kd)
        if method == "closed":
            return continuous_p_map_closed(kp, s)
    elif method == "closed":
        return continuous_pd_map_closed(kp, kd, s)
    return continuous_pd_map(kp, kd, s) if method == "expm" else continuous_pd_map_fast(kp, kd, s)


# ---------------------------------------------------------------------------------
# the general hybrid linear map (eq. 37)
# ---------------------------------------------------------------------------------
def affine_flow(A: Any, B: Any, z0: Any, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact flow of ż = A z + B over dt: returns (z(dt), e^{A dt}).

    Uses the exponential of the augmented matrix [[A, B], [0, 0]], so A need not be
    invertible.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A
    aug[:n, n] = B
    E = scipy.linalg.expm(aug * dt)
    z0 = np.asarray(z0, dtype=float).reshape(n)
    return E[:n, :n] @ z0 + E[:n, n], E[:n, :n]


def hybrid_linear_map(A: Any, B: Any, e: Any, z0: Any, dt: float, t0: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The general Poincaré-map Jacobian of a hybrid linear mode (notes eqs. 34-37).

    The mode is ż = A z + B; with the time t appended, X = [t, z] and
    Ẋ = [[0, 0], [0, A]] X + [1, B] (eq. 35). The mode ends on the guard eᵀX = c
    (eq. 36; ``e`` has length n + 1, its first entry weighs the time) after ``dt``
    (the caller's event time from X_n = [t0, z0]). Then (eq. 37)

        ∂X_{n+1}/∂X_n = Φ − Ẋ_{n+1} (eᵀẊ_{n+1})⁻¹ eᵀ Φ,   Φ = [[1, 0], [0, e^{A Δt}]].

    A time-based guard is e = [1, 0, ...]; a state-based one weighs z. Returns
    (X_{n+1}, ∂X_{n+1}/∂X_n). Raises ValueError if the flow is tangent to the guard
    (eᵀẊ_{n+1} = 0).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    e = np.asarray(e, dtype=float).reshape(n + 1)
    z1, expA = affine_flow(A, B, z0, dt)
    Phi = np.eye(n + 1)
    Phi[1:, 1:] = expA
    X1 = np.concatenate([[t0 + dt], z1])
    X1dot = np.concatenate([[1.0], A @ z1 + np.asarray(B, dtype=float).reshape(n)])
    rate = float(e @ X1dot)
    if rate == 0.0:
        raise ValueError("the flow is tangent to the guard (e^T dX/dt = 0): the event time "
                         "does not depend smoothly on the state")
    J = Phi - np.outer(X1dot, e @ Phi) / rate
    return X1, J


def continuous_pd_map_hybrid(kp: float, kd: float, s: PitchSetup) -> np.ndarray:
    """The continuous-PD pitch map composed from two time-guarded modes with eq. 37.

    Flight (A = [[0, 1], [0, 0]], B = 0) for T − α, then stance (A = [[0, 1],
    [−2K, −2C]], B = 0) for α; each mode's clock restarts at 0 (reset R = diag(0, 1,
    1)). Returns the (θ, θ̇) block of R J_stance R J_flight, which equals eq. 33.
    """
    K, C = (float(v) for v in gains_to_KC(kp, kd, s.f, s.I))
    R = np.diag([0.0, 1.0, 1.0])
    z = np.zeros(2)
    Af = np.array([[0.0, 1.0], [0.0, 0.0]])
    As = np.array([[0.0, 1.0], [-2.0 * K, -2.0 * C]])
    _, Jf = hybrid_linear_map(Af, np.zeros(2), [1.0, 0.0, 0.0], z, s.T - s.alpha)
    _, Js = hybrid_linear_map(As, np.zeros(2), [1.0, 0.0, 0.0], z, s.alpha)
    return (R @ Js @ R @ Jf)[1:, 1:]


# ---------------------------------------------------------------------------------
# pitch map of any HopperParams; deadbeat and LQR gains
# ---------------------------------------------------------------------------------
@dataclass
class VerticalCycle:
    """The vertical limit cycle of a spring-mode hopper (pitch held at zero).

    Attributes: y_dot (liftoff speed at the fixed point) [m/s], period, t_stance,
    t_flight [s], multiplier (dẏ'/dẏ at the fixed point, central difference) [-],
    impulse = ∫F dt [N s], impulse_moment = ∫(t_s − τ)F dτ [N s^2], and all fixed
    points found on the scan (``candidates``, stable or not).
    """

    y_dot: float
    period: float
    t_stance: float
    t_flight: float
    multiplier: float
    impulse: float
    impulse_moment: float
    candidates: list[tuple[float, float]] = field(default_factory=list)


def spring_threshold_force(params: Any) -> float:
    """Smallest actuator force [N] that sustains hopping in spring mode (closed form).

    From rest at touchdown the passive leg reaches z_c = −(g/ω²)(1 + ρ) with
    ρ = exp(−ζπ/√(1 − ζ²)); the actuator's first rebound peak reaches rest length iff
    (f/m − g) ≥ −g ρ, so f* = m g (1 − ρ). Small hops exist just above f* and the
    limit cycle shrinks to zero height as f → f*⁺; below f* no hop survives.
    """
    rho = math.exp(-params.zeta * math.pi / math.sqrt(1.0 - params.zeta ** 2))
    return params.m * params.g * (1.0 - rho)


def spring_limit_cycle(params: Any, y_dot_max: float = 30.0, n_scan: int = 400,
                       ground: float = 0.0) -> VerticalCycle:
    """Find the stable vertical fixed point ẏ* of a spring-mode hopper (Δx = 0).

    Scans ẏ on (0, y_dot_max] for sign changes of V(ẏ) − ẏ, polishes each with
    Brent's method, and returns the stable one (|V'| < 1) of largest ẏ. Raises
    ValueError if there is none (e.g. f below :func:`spring_threshold_force`).
    """
    from scipy.optimize import brentq

    from slip_envs.models.hopper import Hopper

    if params.vertical != "spring":
        raise ValueError("spring_limit_cycle needs vertical='spring' params")
    model = Hopper(params)
    zero = np.zeros(1)

    def V(v: float) -> float:
        s = model.stride(np.array([0.0, 0.0, v]), zero, ground=ground)
        return s.state[2] - v if s.failure is None else math.nan

    vs = np.geomspace(1e-4, y_dot_max, n_scan)
    d = np.array([V(v) for v in vs])
    cands = []
    for i in range(n_scan - 1):
        if np.isfinite(d[i]) and np.isfinite(d[i + 1]) and d[i] * d[i + 1] < 0.0:
            v = brentq(V, vs[i], vs[i + 1], xtol=1e-14, rtol=4 * np.finfo(float).eps)
            h = 1e-6 * v
            mult = 1.0 + (V(v + h) - V(v - h)) / (2.0 * h)
            cands.append((float(v), float(mult)))
    stable = [c for c in cands if abs(c[1]) < 1.0]
    if not stable:
        raise ValueError(
            f"no stable vertical limit cycle for f = {params.f!r} N on (0, {y_dot_max}] m/s "
            f"(threshold force m g (1 - rho) = {spring_threshold_force(params):.6g} N)")
    v, mult = max(stable)
    s = model.stride(np.array([0.0, 0.0, v]), zero, ground=ground)
    return VerticalCycle(v, s.period, s.t_stance, s.t_flight, mult, s.info["impulse"],
                         s.info["impulse_moment"], cands)


def pitch_map_ab(params: Any, y_dot: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The exact linear discrete pitch map (θ, θ̇)' = A (θ, θ̇) + B Δx of any hopper.

    A = [[1, T], [0, 1]], B = [−∫(t_s − τ)F dτ / I, −∫F dt / I]ᵀ (notes eqs. 9-10 with
    a general force profile). ``impulse``: T = f α/(m g), B = [−f α²/(2I), −f α/I].
    ``spring``: at liftoff speed ``y_dot`` (default: the vertical limit cycle).
    """
    if params.vertical == "impulse":
        s = setup_from_params(params)
        A = np.array([[1.0, s.T], [0.0, 1.0]])
        B = np.array([[-0.5 * s.f * s.alpha ** 2 / s.I], [-s.f * s.alpha / s.I]])
        return A, B
    from slip_envs.models.hopper import Hopper

    if y_dot is None:
        y_dot = spring_limit_cycle(params).y_dot
    st = Hopper(params).stride(np.array([0.0, 0.0, float(y_dot)]), np.zeros(1))
    if st.failure is not None:
        raise ValueError(f"the stride from y_dot = {y_dot!r} m/s fails ({st.failure})")
    A = np.array([[1.0, st.period], [0.0, 1.0]])
    B = np.array([[-st.info["impulse_moment"] / params.I], [-st.info["impulse"] / params.I]])
    return A, B


def deadbeat_pd_gains(s: PitchSetup) -> tuple[float, float]:
    """Deadbeat discrete PD gains (kp, kd) [m/rad, m s/rad] of the impulse hopper.

    tr M = det M = 0 in eq. 19 gives K = 1/(2αT), C = (2 − α²K)/(2α) (notes §2.2.3,
    MODELS.md); then kp = 2IK/f, kd = 2IC/f. Both multipliers are 0 and the pitch
    returns exactly to zero in two strides (M² = 0).
    """
    K = 1.0 / (2.0 * s.alpha * s.T)
    C = (2.0 - s.alpha ** 2 * K) / (2.0 * s.alpha)
    kp, kd = KC_to_gains(K, C, s.f, s.I)
    return float(kp), float(kd)


def deadbeat_gains_ab(A: Any, B: Any) -> tuple[float, float]:
    """Deadbeat (kp, kd) for any map x' = A x + B Δx with A = [[1, T], [0, 1]].

    With M = A + B [kp, kd]: tr M − det M = 1 + b2 T kp = 0 and tr M = 0 give
    kp = −1/(b2 T), kd = −(2 + b1 kp)/b2. Equals :func:`deadbeat_pd_gains` for the
    impulse hopper.
    """
    A = np.asarray(A, dtype=float)
    b1, b2 = np.asarray(B, dtype=float).reshape(2)
    T = A[0, 1]
    if not (np.allclose(A[0, 0], 1.0) and np.allclose(A[1, 1], 1.0) and A[1, 0] == 0.0):
        raise ValueError(f"A must be [[1, T], [0, 1]], got {A.tolist()}")
    if b2 == 0.0 or T == 0.0:
        raise ValueError("the pitch map is not controllable (b2 = 0 or T = 0)")
    kp = -1.0 / (b2 * T)
    kd = -(2.0 + b1 * kp) / b2
    return float(kp), float(kd)


def lqr_gains(A: Any, B: Any, Q: Any = None, R: Any = None) -> tuple[float, float]:
    """Discrete LQR for x' = A x + B Δx: Δx = −K_lqr x, returned as (kp, kd) = −K_lqr.

    Minimises Σ xᵀQx + R Δx² (defaults Q = I [1/rad², s²/rad²], R = 1 [1/m²]) with
    ``scipy.linalg.solve_discrete_are``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(2, 1)
    Q = np.eye(2) if Q is None else np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.eye(1) if R is None else np.atleast_2d(np.asarray(R, dtype=float))
    if Q.shape != (2, 2) or R.shape != (1, 1):
        raise ValueError(f"Q must be 2x2 and R 1x1, got {Q.shape} and {R.shape}")
    if not (np.isfinite(Q).all() and np.isfinite(R).all()) or R[0, 0] <= 0:
        raise ValueError("Q must be finite and R finite and > 0")
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return float(-K[0, 0]), float(-K[0, 1])


# ---------------------------------------------------------------------------------
# the stability region
# ---------------------------------------------------------------------------------
def max_abs_eig2(M: np.ndarray) -> np.ndarray:
    """max |λ| of (..., 2, 2) matrices, from tr and det (vectorised)."""
    tr = M[..., 0, 0] + M[..., 1, 1]
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
    disc = np.sqrt((0.25 * tr * tr - det).astype(complex))
    return np.maximum(np.abs(0.5 * tr + disc), np.abs(0.5 * tr - disc))


@dataclass
class StabilityRegion:
    """max |λ| over a (kp, kd) grid for each control type (the source's study).

    ``max_abs[c]`` and ``stable[c]`` have shape (len(kp), len(kd)) (index [i, j] is
    kp[i], kd[j]); ``stable`` is max|λ| < 1 − MARGINAL_TOL. The P types ignore kd.
    """

    period: float
    duty: float
    setup: PitchSetup
    kp: np.ndarray
    kd: np.ndarray
    max_abs: dict[str, np.ndarray]
    stable: dict[str, np.ndarray]
    m: float = M_SOURCE
    g: float = G_DEFAULT

    def summary(self) -> list[dict[str, Any]]:
        """Per control type: stable fraction and the gains of the smallest max|λ|."""
        rows = []
        for c, ma in self.max_abs.items():
            i, j = np.unravel_index(np.nanargmin(ma), ma.shape)
            rows.append({"control": c, "stable_fraction": float(self.stable[c].mean()),
                         "min_max_abs": float(ma[i, j]), "kp_at_min": float(self.kp[i]),
                         "kd_at_min": float(self.kd[j]),
                         "min_is_stable": bool(self.stable[c][i, j])})
        return rows


def stability_region(period: float, duty: float, kp: Sequence[float], kd: Sequence[float],
                     controls: Sequence[str] = CONTROLS, *, m: float = M_SOURCE,
                     I: float = I_SOURCE, g: float = G_DEFAULT,  # noqa: E741
                     method: str = "expm") -> StabilityRegion:
    """max |λ| over the (kp, kd) grid at period T [s] and duty factor α/T, for each
    control type, with f = (T/α) m g (the source's study; m = 1, I = 0.5 by default).
    """
    s = source_setup(period, duty, m=m, I=I, g=g)
    kp = np.asarray(kp, dtype=float).reshape(-1)
    kd = np.asarray(kd, dtype=float).reshape(-1)
    if kp.size == 0 or kd.size == 0 or not (np.isfinite(kp).all() and np.isfinite(kd).all()):
        raise ValueError("kp and kd grids must be non-empty and finite")
    KP, KD = np.meshgrid(kp, kd, indexing="ij")
    max_abs, stable = {}, {}
    for c in controls:
        ma = max_abs_eig2(control_map(c, KP, KD, s, method=method))
        max_abs[c] = ma
        stable[c] = ma < 1.0 - MARGINAL_TOL
    return StabilityRegion(period, duty, s, kp, kd, max_abs, stable, m=m, g=g)


def plot_region(region: StabilityRegion, path: str) -> None:
    """Save a PNG: one panel per control type, max |λ| where stable (blank elsewhere)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(region.max_abs)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False, constrained_layout=True)
    extent = (region.kp[0], region.kp[-1], region.kd[0], region.kd[-1])
    im = None
    for ax, (c, ma) in zip(axes[0], region.max_abs.items()):
        shown = np.where(region.stable[c], ma, np.nan).T
        im = ax.imshow(shown, origin="lower", extent=extent, aspect="auto", vmin=0.0,
                       vmax=1.0, cmap="viridis")
        ax.set_title(f"{c.replace('_', ' ')}\nstable {100 * region.stable[c].mean():.1f}%",
                     fontsize=9)
        if not region.stable[c].any():
            ax.text(0.5, 0.5, f"no stable gains\n(min max|λ| = {np.nanmin(ma):.4g})",
                    transform=ax.transAxes, ha="center", va="center", fontsize=8)
        ax.set_xlabel("kp [m/rad]")
        ax.set_ylabel("kd [m s/rad]" + (" (unused)" if c.endswith("_p") else ""))
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="max |λ| (stable only)")
    fig.suptitle(f"Hopper pitch stability: T = {region.period:g} s, duty = {region.duty:g}, "
                 f"f = {region.setup.f:.3g} N, I = {region.setup.I:g} kg m²", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_region(region: StabilityRegion, out_dir: str, stem: str = "hopper_region"
                ) -> dict[str, str]:
    """Write ``stem``.png, .npz and .json into ``out_dir``; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {ext: os.path.join(out_dir, f"{stem}.{ext}") for ext in ("png", "npz", "json")}
    arrays = {"kp": region.kp, "kd": region.kd}
    for c in region.max_abs:
        arrays[f"max_abs_{c}"] = region.max_abs[c]
        arrays[f"stable_{c}"] = region.stable[c]
    np.savez(paths["npz"], period=region.period, duty=region.duty, f=region.setup.f,
             I=region.setup.I, alpha=region.setup.alpha, m=region.m, g=region.g,
             controls=np.array(list(region.max_abs)), **arrays)
    meta = {"period": region.period, "duty": region.duty, "m": region.m, "g": region.g,
            "I": region.setup.I, "f": region.setup.f, "alpha": region.setup.alpha,
            "kp_range": [float(region.kp[0]), float(region.kp[-1])],
            "kd_range": [float(region.kd[0]), float(region.kd[-1])],
            "n_kp": int(region.kp.size), "n_kd": int(region.kd.size),
            "marginal_tol": MARGINAL_TOL, "deadbeat_kp_kd": list(deadbeat_pd_gains(region.setup)),
            "summary": region.summary()}
    write_json(paths["json"], meta, indent=2)
    plot_region(region, paths["png"])
    return paths


# ---------------------------------------------------------------------------------
# CLI: python -m slip_envs.analysis hopper-region ...
# ---------------------------------------------------------------------------------
_duty = real_arg(0.0, 1.0, open_low=True, open_high=True, what="duty factor")
_grid_size = int_arg(2, 2000, what="grid size")


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``hopper-region`` subcommand to an argparse ``subparsers`` object.

    The handler is stored as ``func`` (``args.func(args)`` returns an exit code).
    """
    p = subparsers.add_parser(
        "hopper-region",
        help="max |lambda| of the hopper's pitch map over a (kp, kd) grid (notes §2.2-2.3)",
        description="The source's stability study: for hopping period T and duty factor "
                    "alpha/T, with f = (T/alpha) m g, compute max |lambda| of the pitch map "
                    "over a (kp, kd) grid for discrete P, discrete PD, continuous P and "
                    "continuous PD control. Writes PNG + .npz + .json to --out.")
    p.add_argument("--period", type=positive_float, default=0.3, help="hopping period T [s]")
    p.add_argument("--duty", type=_duty, default=0.4, help="duty factor alpha/T in (0, 1)")
    p.add_argument("--kp-range", type=finite_float, nargs=2, default=(-0.5, 3.0),
                   metavar=("LO", "HI"), help="kp grid range [m/rad]")
    p.add_argument("--kd-range", type=finite_float, nargs=2, default=(-0.2, 1.0),
                   metavar=("LO", "HI"), help="kd grid range [m s/rad]")
    p.add_argument("--n", type=_grid_size, default=201, help="grid points per axis")
    p.add_argument("--mass", type=positive_float, default=M_SOURCE, help="body mass m [kg]")
    p.add_argument("--inertia", type=positive_float, default=I_SOURCE,
                   help="pitch inertia I [kg m^2]")
    p.add_argument("--g", type=positive_float, default=G_DEFAULT, help="gravity [m/s^2]")
    p.add_argument("--controls", nargs="+", choices=CONTROLS, default=list(CONTROLS),
                   help="control types to compute")
    p.add_argument("--method", choices=METHODS, default="cayley",
                   help="continuous maps by scipy expm, the notes' expanded closed forms, or "
                        "the fast 2x2 Cayley-Hamilton exponential")
    p.add_argument("--out", default="runs/hopper_region", help="output directory")
    p.set_defaults(func=_run_region, _region_parser=p)
    return p


def _run_region(args: argparse.Namespace) -> int:
    parser = getattr(args, "_region_parser", None)

    def fail(msg: str) -> int:
        if parser is not None:
            parser.error(msg)  # exits with status 2
        raise SystemExit(f"hopper-region: error: {msg}")

    for name in ("kp_range", "kd_range"):
        lo, hi = getattr(args, name)
        if not lo < hi:
            return fail(f"--{name.replace('_', '-')} needs LO < HI, got {lo} {hi}")
    kp = np.linspace(*args.kp_range, args.n)
    kd = np.linspace(*args.kd_range, args.n)
    region = stability_region(args.period, args.duty, kp, kd, controls=args.controls,
                              m=args.mass, I=args.inertia, g=args.g, method=args.method)
    paths = save_region(region, args.out)
    s = region.setup
    print(f"hopper pitch stability: T = {s.T:g} s, duty = {s.duty:g}, alpha = {s.alpha:g} s, "
          f"f = {s.f:.4g} N, m = {region.m:g} kg, I = {s.I:g} kg m^2, grid {args.n}x{args.n}")
    print(f"{'control':<14} {'stable %':>9} {'min max|λ|':>11} {'kp':>9} {'kd':>9}")
    for row in region.summary():
        print(f"{row['control']:<14} {100 * row['stable_fraction']:>9.2f} "
              f"{row['min_max_abs']:>11.4g} {row['kp_at_min']:>9.4g} {row['kd_at_min']:>9.4g}")
    kp_db, kd_db = deadbeat_pd_gains(s)
    print(f"deadbeat discrete PD: kp = {kp_db:.6g} m/rad, kd = {kd_db:.6g} m s/rad")
    for ext in ("png", "npz", "json"):
        print(f"wrote {paths[ext]}")
    return 0


# ---------------------------------------------------------------------------------
# the notes' hopper figures (``python -m slip_envs.analysis figures`` imports these)
# ---------------------------------------------------------------------------------
#: the source's stability study (walkerModels, Vertical Hopper/stableParmSearchVerticalHopper.m):
#: duty factor α/T, gains kp, kd in [0, 1] [m/rad, m s/rad], periods swept in [0.1, 2] s
REGION_DUTY = 0.4
REGION_GAIN_MAX = 1.0
REGION_PERIODS = (0.25, 0.5, 1.0, 2.0)  #: periods drawn [s]
REGION_N = {False: 201, True: 41}  #: grid points per gain axis, full and quick
#: notes §4.1, the Cham hopper: forces of Figs. 6-9 [N], the GRF force of Fig. 4 [N],
#: the drop (the foot 0.3 m above the ground, at rest) [m]
CHAM_FORCES = (1.0, 10.0, 50.0, 100.0)
CHAM_GRF_FORCE = 10.0
CHAM_DROP_HEIGHT = 0.3
#: the notes' captions: period [s] (None where the caption gives none)
CHAM_NOTES = {
    1.0: (None, "Fig. 6: phase portrait (stable spiral), period 0 s"),
    10.0: (0.27, "Fig. 7: stable limit cycle, period 0.27 s (closer to the damped natural "
                 "period ~0.3295 s)"),
    50.0: (0.859, "Fig. 8: stable limit cycle, period 0.859 s"),
    100.0: (None, "Fig. 9: no stable limit cycle evolved (might be bifurcation)"),
}
CHAM_NOTES_DAMPED_PERIOD = 0.3295  #: the notes' "damped natural period" [s]
#: strides simulated from the drop (full, quick), and the GRF window from release [s]
CHAM_STRIDES = {False: 40, True: 12}
CHAM_GRF_WINDOW = 1.5
#: a drop "has settled" when its liftoff speed is within this fraction of the cycle's [-]
CHAM_SETTLED = (1e-2, 1e-3)
CHAM_SETTLE_MAX_STRIDES = 500  #: strides searched for the settling (no record: fast) [-]
FIGURE_DPI = 110  #: resolution of the figures [dots per inch]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig: Any, out: Any, name: str, data: dict[str, Any]) -> dict[str, Any]:
    from pathlib import Path

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / f"{name}.png", dpi=FIGURE_DPI, bbox_inches="tight")
    _pyplot().close(fig)
    write_json(out / f"{name}.json", data, indent=1)
    return data


def _region_numbers(T: float, region: StabilityRegion, kp: np.ndarray) -> dict[str, Any]:
    """The numbers behind one period's panels, with the notes' closed forms beside them."""
    s = region.setup
    summary = {row["control"]: row for row in region.summary()}
    kp_db, kd_db = deadbeat_pd_gains(s)
    K_db = 1.0 / (2.0 * s.alpha * s.T)
    M_db = discrete_pd_map(kp_db, kd_db, s)
    i, j = np.unravel_index(np.argmin(region.max_abs["discrete_pd"]),
                            region.max_abs["discrete_pd"].shape)
    K, _ = gains_to_KC(kp, 0.0, s.f, s.I)
    det_p = np.linalg.det(discrete_p_map(kp, s))
    det_cp = np.linalg.det(control_map("continuous_p", kp, 0.0, s, method="cayley"))
    return {
        "T": T, "alpha": s.alpha, "f": s.f,
        "controls": summary,
        "deadbeat_discrete_pd": {
            "notes_closed_form": {"K": K_db, "C": (2.0 - s.alpha ** 2 * K_db) / (2.0 * s.alpha),
                                  "kp": kp_db, "kd": kd_db,
                                  "in_gain_range": bool(0 <= kp_db <= REGION_GAIN_MAX
                                                        and 0 <= kd_db <= REGION_GAIN_MAX)},
            "project_at_closed_form": {
                "trace": float(np.trace(M_db)), "det": float(np.linalg.det(M_db)),
                "max_abs_M_squared": float(np.max(np.abs(M_db @ M_db))),
                "max_abs_eigenvalue": float(max_abs_eig2(M_db)),
                "note": "M is nilpotent (M^2 = 0): its double eigenvalue 0 is computed as "
                        "~sqrt(eps), the usual sensitivity of a Jordan block"},
            "project_grid_minimum": {"kp": float(region.kp[i]), "kd": float(region.kd[j]),
                                     "max_abs": float(region.max_abs["discrete_pd"][i, j])},
        },
        "discrete_p_det": {
            "notes": "det M = 1 + alpha K (2T - alpha) > 1 for K > 0: never stable",
            "notes_closed_form_min_over_kp": float(np.min(1.0 + s.alpha * K * (2 * s.T - s.alpha))),
            "project_min_over_kp": float(np.min(det_p)),
            "project_max_abs_difference": float(np.max(np.abs(
                det_p - (1.0 + s.alpha * K * (2 * s.T - s.alpha))))),
        },
        "continuous_p_det": {
            "notes": "det M = 1 (eq. 31: e^{A alpha} with tr A = 0, times a shear): at best "
                     "marginal",
            "project_max_abs_det_minus_1": float(np.max(np.abs(det_cp - 1.0))),
        },
    }


def figure_hopper_regions(out: Any, *, quick: bool = False) -> dict[str, Any]:
    """The hopper's pitch stability regions (notes §2.2-2.3; the source's study).

    For each period T in :data:`REGION_PERIODS` at duty factor α/T = 0.4, with m = 1 kg,
    I = 0.5 kg m² and f = (T/α) m g: max |λ| of the pitch map over kp, kd in [0, 1],
    coloured where the map is stable (max |λ| < 1 − MARGINAL_TOL), for discrete PD
    (eq. 19) and continuous PD (eq. 33) control, with the deadbeat discrete-PD gains of
    the closed form marked. The P controls have no stable gain at all: their max |λ|
    along kp is drawn as curves (discrete P: det M > 1; continuous P: det M = 1).

    Writes ``out/hopper_regions.png`` and ``.json`` and returns the JSON dict: ``setup``
    (m, I, g, duty, gain range, grid size) and ``periods``, one entry per T with
    ``controls`` (stable_fraction, min_max_abs and its gains per control type),
    ``deadbeat_discrete_pd`` (the notes' closed form K = 1/(2αT), C = (2 − α²K)/(2α)
    beside the project's max |λ| there and its grid minimum), ``discrete_p_det`` and
    ``continuous_p_det`` (the notes' determinants beside the computed ones).
    ``quick=True``: a 41 × 41 grid instead of 201 × 201.
    """
    plt = _pyplot()
    n = REGION_N[bool(quick)]
    kp = np.linspace(0.0, REGION_GAIN_MAX, n)
    kd = np.linspace(0.0, REGION_GAIN_MAX, n)
    regions = [stability_region(T, REGION_DUTY, kp, kd, method="cayley") for T in REGION_PERIODS]
    data = {"figure": "hopper_regions",
            "source": "notes §2.2-2.3 (eqs. 11, 19, 31, 33); the source code (walkerModels, "
                      "Vertical Hopper/stableParmSearchVerticalHopper.m)",
            "setup": {"m": M_SOURCE, "I": I_SOURCE, "g": G_DEFAULT, "duty": REGION_DUTY,
                      "f_rule": "f = (T/alpha) m g", "kp_range": [0.0, REGION_GAIN_MAX],
                      "kd_range": [0.0, REGION_GAIN_MAX], "n": n, "marginal_tol": MARGINAL_TOL},
            "periods": [_region_numbers(T, r, kp) for T, r in zip(REGION_PERIODS, regions)]}

    n_t = len(REGION_PERIODS)
    fig = plt.figure(figsize=(3.1 * n_t + 1.2, 9.6), constrained_layout=True)
    grid = fig.add_gridspec(3, n_t)
    extent = (0.0, REGION_GAIN_MAX, 0.0, REGION_GAIN_MAX)
    im = None
    for row, control in enumerate(("discrete_pd", "continuous_pd")):
        for col, (T, r) in enumerate(zip(REGION_PERIODS, regions)):
            ax = fig.add_subplot(grid[row, col])
            shown = np.where(r.stable[control], r.max_abs[control], np.nan).T
            im = ax.imshow(shown, origin="lower", extent=extent, aspect="equal", vmin=0.0,
                           vmax=1.0, cmap="viridis")
            ax.set_title(f"{control.replace('_', ' ')}, T = {T:g} s\n(α = {r.setup.alpha:g} s, "
                         f"f = {r.setup.f:.3g} N): stable {100 * r.stable[control].mean():.1f} %",
                         fontsize=8)
            ax.set_xlabel("kp [m/rad]", fontsize=8)
            ax.set_ylabel("kd [m s/rad]", fontsize=8)
            ax.tick_params(labelsize=7)
            if control == "discrete_pd":
                kp_db, kd_db = deadbeat_pd_gains(r.setup)
                if kp_db <= REGION_GAIN_MAX and kd_db <= REGION_GAIN_MAX:
                    ax.plot(kp_db, kd_db, "x", color="tab:red", ms=8, mew=2,
                            label="deadbeat gains\n(closed form)")
                if col == 0:  # the region lies below kd = 0.5 at every period drawn
                    ax.legend(loc="upper left", fontsize=6, framealpha=0.9)
    fig.colorbar(im, ax=fig.axes, shrink=0.6, label="max |λ| (stable gains only)")
    colors = plt.get_cmap("plasma")(np.linspace(0.0, 0.85, n_t))
    for col_span, control, style, what in ((slice(0, n_t // 2), "discrete_p", "-",
                                            "det M = 1 + αK(2T − α) > 1: never stable"),
                                           (slice(n_t // 2, n_t), "continuous_p", "--",
                                            "det M = 1: at best marginal")):
        ax = fig.add_subplot(grid[2, col_span])
        for k, ((T, r), c) in enumerate(zip(zip(REGION_PERIODS, regions), colors)):
            # curves that coincide (|λ| = 1 exactly where continuous P is marginal) stay
            # distinguishable by their staggered markers
            ax.plot(r.kp, r.max_abs[control][:, 0], style, color=c, lw=1.4, label=f"T = {T:g} s",
                    marker="osv^"[k % 4], ms=4, markevery=(k * max(1, n // 40), max(4, n // 10)))
        ax.axhline(1.0, color="k", lw=0.8, ls=":", label="|λ| = 1")
        ax.set_xlabel("kp [m/rad] (kd unused)", fontsize=8)
        ax.set_ylabel("max |λ| [-]", fontsize=8)
        ax.set_title(f"{control.replace('_', ' ')}: {what}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=n_t + 1, fontsize=7)
    fig.suptitle(f"Hopper pitch stability regions (notes §2.2-2.3): duty α/T = {REGION_DUTY:g}, "
                 f"m = {M_SOURCE:g} kg, I = {I_SOURCE:g} kg m², f = (T/α) m g", fontsize=10)
    return _finish(fig, out, "hopper_regions", data)


# ---- the Cham spring hopper (notes §4.1) -------------------------------------------
@dataclass
class DropRun:
    """The strides of a spring hopper released from rest with its foot at the drop height
    (liftoff-section states, trajectories with time from the release)."""

    states: list[np.ndarray]
    periods: list[float]
    failure: str | None
    t: np.ndarray  #: time from the release [s]
    y: np.ndarray  #: COM height above the ground [m]
    y_dot: np.ndarray  #: [m/s]
    F: np.ndarray  #: leg force [N]
    t_liftoff: list[float]  #: release to each liftoff [s]


def cham_drop(params: Any, n_strides: int, drop_height: float = CHAM_DROP_HEIGHT) -> DropRun:
    """Simulate ``n_strides`` strides (or until one fails) from the notes' drop: at rest,
    foot ``drop_height`` above the ground, so the first touchdown is at speed
    sqrt(2 g h). The record of a failed stride (no_liftoff) is kept up to the stance
    time cap: the leg settling on its spring."""
    from slip_envs.models.hopper import Hopper

    model = Hopper(params)
    v_drop = math.sqrt(2.0 * params.g * drop_height)
    t_rise = v_drop / params.g  # the first stride starts at a virtual liftoff this early
    x = np.array([0.0, 0.0, v_drop])
    zero = np.zeros(1)
    t0 = -t_rise
    ts, ys, yds, Fs, states, periods, lifts = [], [], [], [], [x], [], []
    failure = None
    for _ in range(n_strides):
        s = model.stride(x, zero, record=True)
        tr = s.trajectory
        if tr is not None:
            keep = tr.t + t0 >= 0.0
            ts.append(tr.t[keep] + t0)
            ys.append(tr["y"][keep])
            yds.append(tr["y_dot"][keep])
            Fs.append(tr["F"][keep])
        if s.failure is not None:
            failure = s.failure
            break
        t0 += s.period
        lifts.append(t0)
        periods.append(s.period)
        x = s.state
        states.append(x)
    cat = (lambda a: np.concatenate(a) if a else np.zeros(0))
    return DropRun(states, periods, failure, cat(ts), cat(ys), cat(yds), cat(Fs), lifts)


def _drop_settling(params: Any, y_dot_cycle: float) -> dict[str, Any]:
    """How many strides [-] and how long from the release [s] the drop needs to come
    within each tolerance of CHAM_SETTLED of the cycle's liftoff speed (None if not
    within CHAM_SETTLE_MAX_STRIDES)."""
    from slip_envs.models.hopper import Hopper

    model = Hopper(params)
    v_drop = math.sqrt(2.0 * params.g * CHAM_DROP_HEIGHT)
    x, t = np.array([0.0, 0.0, v_drop]), -v_drop / params.g
    out: dict[str, Any] = {f"{tol:g}": None for tol in CHAM_SETTLED}
    for k in range(1, CHAM_SETTLE_MAX_STRIDES + 1):
        s = model.stride(x, np.zeros(1))
        if s.failure is not None:
            break
        x, t = s.state, t + s.period
        for tol in CHAM_SETTLED:
            if out[f"{tol:g}"] is None and abs(x[2] - y_dot_cycle) <= tol * y_dot_cycle:
                out[f"{tol:g}"] = {"strides": k, "t_release": t}
        if all(v is not None for v in out.values()):
            break
    return out


def _cham_case(f: float, quick: bool) -> tuple[dict[str, Any], DropRun, Any]:
    """The numbers of one force: the project's cycle (if any) and the drop's transient."""
    from slip_envs.models.hopper import Hopper, HopperParams

    p = HopperParams(vertical="spring", f=f)
    run = cham_drop(p, CHAM_STRIDES[bool(quick)])
    notes_period, caption = CHAM_NOTES.get(f, (None, ""))
    case: dict[str, Any] = {"f": f, "notes": {"period": notes_period, "caption": caption}}
    cycle_traj = None
    try:
        cycle = spring_limit_cycle(p)
    except ValueError:
        cycle = None
    if cycle is None:
        z_eq = (f / p.m - p.g) / p.omega_n ** 2  # static compression on the actuated leg
        case["project"] = {
            "stable_cycle": False,
            "why": f"f = {f:g} N is below the no-hopping threshold f* = m g (1 - exp(-zeta pi "
                   f"/ sqrt(1 - zeta^2))) = {spring_threshold_force(p):.6g} N",
            "drop_strides_before_no_liftoff": len(run.periods), "drop_failure": run.failure,
            "rest_height": p.l0 + z_eq, "rest_compression": z_eq}
        return case, run, None
    _, A, _ = Hopper(p).linearize(np.array([0.0, 0.0, cycle.y_dot]), np.zeros(1))
    s = Hopper(p).stride(np.array([0.0, 0.0, cycle.y_dot]), np.zeros(1), record=True)
    cycle_traj = s.trajectory
    settle = _drop_settling(p, cycle.y_dot)
    case["project"] = {
        "stable_cycle": True, "period": cycle.period, "t_stance": cycle.t_stance,
        "t_flight": cycle.t_flight, "y_dot_liftoff": cycle.y_dot,
        "apex_above_l0": cycle.y_dot ** 2 / (2 * p.g),
        "multiplier_central_difference": cycle.multiplier,
        "multiplier_exact": float(A[2, 2]), "other_fixed_points": cycle.candidates,
        "drop_settles_within": settle,
        "drop_periods": run.periods}
    if notes_period is not None:
        case["project"]["relative_difference_to_notes"] = cycle.period / notes_period - 1.0
    return case, run, cycle_traj


CHAM_100N_FINDING = (
    "The notes' caption says no stable limit cycle evolves at f = 100 N. The stated model "
    "(m = 1 kg, omega_n = 30 rad/s, zeta = 0.15, actuator on from maximum compression to "
    "liftoff) has one: a single fixed point of the liftoff-speed map, period {period:.4f} s, "
    "multiplier {mult:.4f} (|lambda| < 1: stable; exact derivative and central difference "
    "agree), liftoff speed {v:.4f} m/s, apex {apex:.2f} m above rest length. From the notes' "
    "drop (0.3 m) the hops grow towards it: within 1 % after {n2} strides ({t2:.1f} s), within "
    "0.1 % after {n3} strides ({t3:.1f} s). A simulation a few seconds long (about as long as "
    "the other figures' cycles need) shows an unfinished transient of growing, open loops, "
    "which reads as 'no stable cycle'; the notes' simulator (SCS, with its own ground-contact "
    "model) also differs from the stated model. The project does not reproduce the caption.")


def figure_cham_hopper(out: Any, *, quick: bool = False) -> dict[str, Any]:
    """The Cham spring hopper of notes §4.1 (m = 1 kg, ω_n = 30 rad/s, ζ = 0.15, l0 = 1 m,
    released at rest with the foot 0.3 m above the ground).

    Panels: the ground reaction force over time at f = 10 N (notes Fig. 4) and the phase
    portraits (y, ẏ) at f = 1, 10, 50 and 100 N (notes Figs. 6-9): the drop's transient
    and, where it exists, the stable limit cycle (the fixed point of the liftoff-speed
    map), with the periods of the project and the notes.

    Writes ``out/cham_hopper.png`` and ``.json`` and returns the JSON dict: ``params``,
    ``threshold_force`` (closed form f* = m g (1 − exp(−ζπ/sqrt(1 − ζ²)))),
    ``damped_period`` (project 2π/(ω_n sqrt(1 − ζ²)) and the notes' figure), ``cases``
    keyed by the force in N (each with ``notes`` period and caption and ``project``:
    the cycle's period, stance and flight times, liftoff speed, multiplier, how fast the
    drop settles, or why there is no cycle), ``grf`` (t [s], F [N] at 10 N from the
    release, with its peak) and ``finding_100N``. ``quick=True`` simulates 12 strides
    per force instead of 40.
    """
    from slip_envs.models.hopper import HopperParams

    plt = _pyplot()
    p = HopperParams(vertical="spring")
    cases, runs, cycles = {}, {}, {}
    for f in CHAM_FORCES:
        cases[f"{f:g}"], runs[f], cycles[f] = _cham_case(f, quick)
    grf_run = runs[CHAM_GRF_FORCE] if CHAM_GRF_FORCE in runs else cham_drop(
        HopperParams(vertical="spring", f=CHAM_GRF_FORCE), CHAM_STRIDES[bool(quick)])
    window = grf_run.t <= CHAM_GRF_WINDOW
    c100 = cases[f"{100.0:g}"]["project"]
    settle = c100.get("drop_settles_within", {})
    s2, s3 = settle.get(f"{CHAM_SETTLED[0]:g}"), settle.get(f"{CHAM_SETTLED[1]:g}")
    finding = (CHAM_100N_FINDING.format(period=c100["period"], mult=c100["multiplier_exact"],
                                        v=c100["y_dot_liftoff"], apex=c100["apex_above_l0"],
                                        n2=s2["strides"] if s2 else -1,
                                        t2=s2["t_release"] if s2 else math.nan,
                                        n3=s3["strides"] if s3 else -1,
                                        t3=s3["t_release"] if s3 else math.nan)
               if c100.get("stable_cycle") else "no stable cycle at 100 N in the project either")
    data = {
        "figure": "cham_hopper", "source": "notes §4.1, Figs. 4 and 6-9",
        "params": {"m": p.m, "omega_n": p.omega_n, "zeta": p.zeta, "l0": p.l0, "g": p.g,
                   "drop_height": CHAM_DROP_HEIGHT, "strides_simulated": CHAM_STRIDES[bool(quick)]},
        "threshold_force": {"closed_form": spring_threshold_force(p),
                            "formula": "f* = m g (1 - exp(-zeta pi / sqrt(1 - zeta^2)))"},
        "damped_period": {"project": p.damped_period, "notes": CHAM_NOTES_DAMPED_PERIOD,
                          "formula": "2 pi / (omega_n sqrt(1 - zeta^2))"},
        "cases": cases,
        "grf": {"f": CHAM_GRF_FORCE, "t": grf_run.t[window].tolist(),
                "F": grf_run.F[window].tolist(), "peak": float(np.max(grf_run.F[window])),
                "liftoffs": [t for t in grf_run.t_liftoff if t <= CHAM_GRF_WINDOW]},
        "finding_100N": finding,
    }

    fig = plt.figure(figsize=(13.0, 8.0), constrained_layout=True)
    grid = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(grid[0, 0:2])
    ax.plot(grf_run.t[window], grf_run.F[window], color="tab:blue", lw=1.2, label="leg force F")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.axhline(p.m * p.g, color="tab:gray", ls=":", lw=1.0, label="body weight m g")
    ax.set_xlabel("time from release [s]")
    ax.set_ylabel("ground reaction force [N]")
    ax.set_title(f"f = {CHAM_GRF_FORCE:g} N (notes Fig. 4): the damper's jump at touchdown, "
                 "the actuator's +f at maximum compression; liftoff at rest length (the "
                 "damper may pull just before)", fontsize=9)
    ax.set_ylim(top=1.3 * float(np.max(grf_run.F[window])))  # room for the legend
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9, ncol=2)
    slots = [grid[0, 2], grid[1, 0], grid[1, 1], grid[1, 2]]
    for slot, f in zip(slots, CHAM_FORCES):
        ax = fig.add_subplot(slot)
        run, cyc, case = runs[f], cycles[f], cases[f"{f:g}"]
        ax.plot(run.y, run.y_dot, color="tab:blue", lw=0.6, alpha=0.55,
                label="drop from 0.3 m (transient)")
        ax.plot(run.y[:1], run.y_dot[:1], "o", color="tab:blue", ms=4)
        if cyc is not None:
            ax.plot(cyc["y"], cyc["y_dot"], color="tab:red", lw=2.2, ls="--",
                    label="stable limit cycle")
            pr = case["project"]
            notes_t = case["notes"]["period"]
            title = (f"f = {f:g} N: project T = {pr['period']:.4f} s, |λ| = "
                     f"{pr['multiplier_exact']:.3f}\nnotes: "
                     + (f"T = {notes_t:g} s" if notes_t is not None
                        else case["notes"]["caption"].split(": ", 1)[1]))
            settled = pr["drop_settles_within"].get(f"{CHAM_SETTLED[0]:g}")
            if notes_t is None and settled:  # the caption the project does not reproduce
                title += (f"\nproject: stable; the drop is within 1 % of it after "
                          f"{settled['strides']} hops ({settled['t_release']:.1f} s)")
        else:
            title = (f"f = {f:g} N < f* = {data['threshold_force']['closed_form']:.3g} N: no "
                     f"hopping,\nsettles on the spring (notes: stable spiral)")
        ax.axvline(p.l0, color="0.5", lw=0.6, ls=":", label="touchdown / liftoff height")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("COM height y [m]")
        ax.set_ylabel("vertical velocity ẏ [m/s]")
    handles, labels = ax.get_legend_handles_labels()
    for other in fig.axes[1:]:
        for h, lab in zip(*other.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.suptitle("Cham's spring hopper (notes §4.1): m = 1 kg, ω_n = 30 rad/s, ζ = 0.15, "
                 "released at rest 0.3 m above the ground", fontsize=10)
    return _finish(fig, out, "cham_hopper", data)
