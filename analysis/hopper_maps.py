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

    ``method`` ("expm" or "closed") selects how the continuous maps are evaluated.
    """
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")
    if method not in ("expm", "closed"):
        raise ValueError(f"method must be 'expm' or 'closed', got {method!r}")
    kp, kd = np.broadcast_arrays(np.asarray(kp, dtype=float), np.asarray(kd, dtype=float))
    if control == "discrete_p":
        return discrete_p_map(kp, s)
    if control == "discrete_pd":
        return discrete_pd_map(kp, kd, s)
    if control == "continuous_p":
        return continuous_p_map(kp, s) if method == "expm" else continuous_p_map_closed(kp, s)
    return continuous_pd_map(kp, kd, s) if method == "expm" else continuous_pd_map_closed(kp, kd, s)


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
    p.add_argument("--method", choices=("expm", "closed"), default="expm",
                   help="continuous maps by scipy expm or the notes' expanded closed forms")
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
