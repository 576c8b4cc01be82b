"""The notes' 2-DOF vertical hopper with pitch control (notes §2, §4.1; MODELS.md "Hopper").

A body of mass ``m`` and pitch inertia ``I`` about its centre of mass (COM) hops on a
massless vertical leg. At touchdown the foot is placed a horizontal distance Δx
ahead of the COM and held through stance. The vertical leg force F(t) acts at the
foot, so

    stance:  m ÿ = F(t) − m g,    θ̈ = −F(t) Δx / I          (notes eq. 8)
    flight:  m ÿ = −m g,          θ̈ = 0.

Sign convention (the notes give only eq. 8): x forward, y up, and θ is the body
pitch measured *clockwise* (θ > 0 pitches the body forward, "nose down"). An upward
force at a foot ahead of the COM (Δx > 0) then gives a backward (counter-clockwise)
moment, θ̈ = −F Δx / I, so the proportional law Δx = kp θ with kp > 0 puts the foot
where the body is falling. The recorded foot is at x = x_COM + Δx.

Two vertical models (``HopperParams.vertical``):

* ``"impulse"`` (notes §2.2, the default): F = f, constant, for the contact time α;
  F = 0 in flight. By impulse balance the period is T = f α / (m g) (notes §2.2.4)
  and the liftoff speed is g (T − α)/2. The vertical motion is exactly periodic
  whatever the pitch, so the section state is (θ, θ̇). Closed form, no ODE.
* ``"spring"`` (notes §2.1 and §4.1, after Cham): with z = y − l0 the leg
  compression coordinate (z ≤ 0 in stance),
  z̈ = −ω_n² z − 2 ζ ω_n ż − g + f_n(t)/m, with the open-loop actuator force f on
  from maximum compression (ż = 0) until liftoff. Touchdown when the leg reaches
  the ground at rest length (z = 0 descending), liftoff when it is back at rest
  length (z = 0 ascending). Solved in closed form (underdamped linear ODE per phase)
  with exact event times: max compression from an arctangent, liftoff by a
  safeguarded Newton iteration on the monotone rising branch. The section state is
  (θ, θ̇, ẏ) at liftoff. The leg force F = m(−ω_n² z − 2 ζ ω_n ż) + f_on may become
  negative just before liftoff when damping dominates; as in the notes, liftoff is
  the return to rest length, not F = 0 (``info["liftoff_force"]`` = f − 2 m ζ ω_n ẏ_lo
  reports the force at liftoff).

Pitch control (``HopperParams.pitch_control``):

* ``"discrete"`` (notes §2.2): the action is the foot placement Δx [m], held through
  stance. The pitch map is then exactly linear in (θ, θ̇, Δx) for a given vertical
  motion: θ̇' = θ̇ − (Δx/I) ∫F dt and θ' = θ + θ̇ T − (Δx/I) ∫(t_s − τ)F(τ) dτ, with
  both impulses computed exactly from the vertical motion (m ÿ = F − m g).
* ``"continuous"`` (notes §2.3): during stance Δx(t) = u + kp θ(t) + kd θ̇(t), with the
  gains ``kp`` [m/rad], ``kd`` [m s/rad] from the parameters and the action u [m] a
  constant offset (u = 0 is the notes' law). In ``impulse`` mode the stance is a
  linear constant-coefficient ODE, solved exactly by a compiled matrix exponential
  (Taylor series with scaling and squaring). In ``spring`` mode the force varies in
  time and the pitch ODE is integrated by a compiled classical RK4 with the exact
  F(t), with steps small enough for a relative accuracy near 1e-10.

Failures (MODELS.md): ``no_flight`` (ẏ ≤ 0 at the liftoff section), ``no_touchdown``
(the next ground is above the apex), ``no_liftoff`` (the actuator is too weak to bring
the leg back to rest length: the first rebound peak stays below it),
``integration_failed`` (non-finite numbers). The pitch itself has no failure here;
the env adds a pitch limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from slip_envs.models.base import (
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    FAILURE_CODES,
    Stride,
    Trajectory,
    as_vector,
    check_positive,
    failed,
)

VERTICAL_MODES = ("impulse", "spring")
PITCH_CONTROLS = ("discrete", "continuous")

#: liftoff Newton iteration: maximum iterations [-], and the Newton step (relative to
#: half a damped period) below which it stops after taking that step [-]: convergence
#: is quadratic, so the remaining error is ~(1e-10)^2, below round-off
NEWTON_MAX_ITER = 60
NEWTON_RTOL = 1e-10
#: matrix exponential: scale the matrix until its inf-norm is below this [-]
EXPM_SCALE_NORM = 0.5
#: matrix exponential: Taylor terms after scaling (error < 0.5**19/19! ~ 2e-23) [-]
EXPM_TAYLOR_TERMS = 18
#: continuous pitch control in spring mode: RK4 steps so that h * (fastest rate) <= this [-]
RK4_STEP_RATE = 0.005
#: ... and at least / at most this many RK4 steps per stance phase [-]
RK4_MIN_STEPS = 64
RK4_MAX_STEPS = 200_000
#: record=True: samples in flight and in each stance phase [-]
N_RECORD_FLIGHT = 80
N_RECORD_STANCE = 80

_F64 = "d"  # numpy dtype char of float64


# ---------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class HopperParams:
    """Parameters of the 2-DOF vertical hopper (SI units; notes §2, §4.1).

    Attributes:
        m: body mass [kg].
        I: body pitch inertia about the COM [kg m^2].
        g: gravitational acceleration [m/s^2].
        f: leg force [N]. ``impulse``: the constant stance force (must exceed m g, or
            the hopper cannot leave the ground). ``spring``: the open-loop actuator
            force, on from maximum compression to liftoff (may be 0).
        contact_time: stance duration α [s] (``impulse`` only; unused in ``spring``
            mode, where the stance time follows from the dynamics).
        vertical: ``"impulse"`` (notes §2.2, default) or ``"spring"`` (notes §2.1/§4.1).
        omega_n: leg natural frequency ω_n = sqrt(k/m) [rad/s] (``spring``).
        zeta: leg damping ratio ξ in [0, 1) (``spring``; underdamped only).
        l0: leg rest length [m]: the COM height at touchdown and liftoff.
        pitch_control: ``"discrete"`` (action = Δx held through stance, notes §2.2)
            or ``"continuous"`` (Δx(t) = u + kp θ(t) + kd θ̇(t) in stance, notes §2.3).
        kp: continuous-control proportional gain [m/rad] (``continuous`` only).
        kd: continuous-control derivative gain [m s/rad] (``continuous`` only).

    Defaults: m = 1 kg and I = 0.5 kg m^2 as in the source's stability study,
    ω_n = 30 rad/s and ξ = 0.15 as in notes §4.1, f = 20 N and α = 0.1 s (so in
    ``impulse`` mode T = f α/(m g) ≈ 0.204 s and the duty factor is m g/f ≈ 0.49).
    """

    m: float = 1.0
    I: float = 0.5  # noqa: E741 (the notes' name)
    g: float = 9.81
    f: float = 20.0
    contact_time: float = 0.1
    vertical: str = "impulse"
    omega_n: float = 30.0
    zeta: float = 0.15
    l0: float = 1.0
    pitch_control: str = "discrete"
    kp: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        if self.vertical not in VERTICAL_MODES:
            raise ValueError(f"HopperParams.vertical must be one of {VERTICAL_MODES}, "
                             f"got {self.vertical!r}")
        if self.pitch_control not in PITCH_CONTROLS:
            raise ValueError(f"HopperParams.pitch_control must be one of {PITCH_CONTROLS}, "
                             f"got {self.pitch_control!r}")
        check_positive(self, "m", "I", "g", "contact_time", "omega_n", "l0")
        for name in ("f", "zeta", "kp", "kd"):
            value = getattr(self, name)
            if (not isinstance(value, (int, float, np.floating, np.integer))
                    or isinstance(value, bool) or not math.isfinite(value)):
                raise ValueError(f"HopperParams.{name} must be a finite real number, "
                                 f"got {value!r}")
        if not 0.0 <= self.zeta < 1.0:
            raise ValueError(f"HopperParams.zeta must be in [0, 1) (underdamped leg), "
                             f"got {self.zeta!r}")
        if self.vertical == "impulse":
            weight = self.m * self.g
            if not self.f > weight:
                raise ValueError(
                    f"HopperParams.f must exceed m*g = {weight!r} N in 'impulse' mode "
                    f"(period T = f*alpha/(m*g) must exceed the contact time), got {self.f!r}"
                )
        elif self.f < 0.0:
            raise ValueError(f"HopperParams.f must be >= 0 in 'spring' mode, got {self.f!r}")

    @classmethod
    def from_period(cls, period: float, duty: float, **kwargs: Any) -> "HopperParams":
        """Impulse-mode parameters for a hopping period T [s] and duty factor α/T (0, 1).

        As in the source's stability study: α = duty·T and f = (T/α) m g = m g/duty.
        Other fields (m, I, g, pitch_control, ...) pass through ``kwargs``.
        """
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period must be finite and > 0 s, got {period!r}")
        if not (isinstance(duty, (int, float)) and 0.0 < duty < 1.0):
            raise ValueError(f"duty must be in (0, 1), got {duty!r}")
        if kwargs.pop("vertical", "impulse") != "impulse":
            raise ValueError("from_period builds 'impulse' params (the period is set by f, "
                             "alpha, m, g); spring-mode periods follow from the dynamics")
        m = float(kwargs.pop("m", cls.m))
        g = float(kwargs.pop("g", cls.g))
        return cls(m=m, g=g, f=m * g / duty, contact_time=duty * period,
                   vertical="impulse", **kwargs)

    @property
    def period(self) -> float:
        """Impulse mode: the hopping period T = f α/(m g) [s] (notes §2.2.4); NaN for spring."""
        if self.vertical != "impulse":
            return math.nan
        return self.f * self.contact_time / (self.m * self.g)

    @property
    def damped_period(self) -> float:
        """Damped natural period of the leg, 2π/(ω_n sqrt(1 − ξ²)) [s]."""
        return 2.0 * math.pi / (self.omega_n * math.sqrt(1.0 - self.zeta ** 2))


# ---------------------------------------------------------------------------------
# compiled kernels
# ---------------------------------------------------------------------------------
@njit(cache=True)
def _first_velocity_zero(p: float, q: float) -> float:
    """First x > 0 with p cos x + q sin x = 0 (in (0, π])."""
    x = math.atan2(-p, q) % math.pi
    if x <= 0.0:
        x += math.pi
    return x


@njit(cache=True)
def _spring_vertical(v0: float, ground: float, omega: float, zeta: float, g: float,
                     a_act: float):
    """Vertical motion of one spring-mode stride from liftoff at speed v0 [m/s].

    Returns (code, t_flight, v_td, t_c, z_c, t_s, v_lo): flight time, touchdown speed
    (magnitude, downward), time from touchdown to max compression, compression z_c
    (< 0), stance time and liftoff speed. ``a_act`` = f/m [m/s^2].
    """
    nan = math.nan
    if not v0 > 0.0:
        return CODE_NO_FLIGHT, nan, nan, nan, nan, nan, nan
    disc = v0 * v0 - 2.0 * g * ground
    if disc < 0.0:
        return CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan
    v_td = math.sqrt(disc)
    t_f = (v0 + v_td) / g
    sig = zeta * omega
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    w2 = omega * omega
    # phase 1 (passive): w = z - z1, z1 = -g/w^2; w(0) = g/w^2, w'(0) = -v_td
    w0 = g / w2
    b1 = (-v_td + sig * w0) / wd
    p = -v_td
    q = -(w2 * w0 + sig * (-v_td)) / wd
    x = _first_velocity_zero(p, q)
    t_c = x / wd
    z_c = -w0 + math.exp(-sig * t_c) * (w0 * math.cos(x) + b1 * math.sin(x))
    # phase 2 (actuator on): u = z - z2, z2 = (a_act - g)/w^2, u(0) = z_c - z2, u'(0) = 0
    z2 = (a_act - g) / w2
    u0 = z_c - z2
    if not u0 < 0.0:
        return CODE_NO_LIFTOFF, t_f, v_td, t_c, z_c, nan, nan
    half = math.pi / wd
    r = sig / wd
    z_peak = z2 - u0 * math.exp(-sig * half)
    if z_peak < 0.0:
        return CODE_NO_LIFTOFF, t_f, v_td, t_c, z_c, nan, nan
    if z_peak == 0.0:
        return CODE_NO_FLIGHT, t_f, v_td, t_c, z_c, nan, nan
    # z(t) = z2 + u0 e^{-sig t}(cos wd t + r sin wd t) rises monotonically on (0, half)
    lo = 0.0
    hi = half
    t = half * 0.5
    converged = False
    for _ in range(NEWTON_MAX_ITER):
        e = math.exp(-sig * t)
        c = math.cos(wd * t)
        s = math.sin(wd * t)
        h = z2 + u0 * e * (c + r * s)
        dh = -u0 * (w2 / wd) * e * s
        if h < 0.0:
            lo = t
        else:
            hi = t
        if dh > 0.0:
            step = h / dh
            if abs(step) <= NEWTON_RTOL * half:
                t -= step
                converged = True
                break
            t_new = t - step
        else:
            t_new = 0.5 * (lo + hi)
        if not (lo < t_new < hi):  # Newton left the bracket: bisect
            t_new = 0.5 * (lo + hi)
        t = t_new
    if not converged:
        return CODE_INTEGRATION_FAILED, t_f, v_td, t_c, z_c, nan, nan
    v_lo = -u0 * (w2 / wd) * math.exp(-sig * t) * math.sin(wd * t)
    if not v_lo > 0.0:
        return CODE_NO_FLIGHT, t_f, v_td, t_c, z_c, nan, nan
    return CODE_OK, t_f, v_td, t_c, z_c, t_c + t, v_lo


@njit(cache=True)
def _spring_stride(theta: float, theta_dot: float, v0: float, dx: float, ground: float,
                   omega: float, zeta: float, g: float, a_act: float, m: float, inertia: float):
    """One spring-mode stride with discrete pitch control, all in closed form.

    Returns (code, theta', theta_dot', v_lo, t_f, t_s, t_c, z_c, impulse, moment) with
    impulse = ∫F dt [N s] and moment = ∫(t_s − τ)F(τ)dτ [N s^2] over the stance.
    """
    nan = math.nan
    code, t_f, v_td, t_c, z_c, t_s, v_lo = _spring_vertical(v0, ground, omega, zeta, g, a_act)
    if code != CODE_OK:
        return code, nan, nan, nan, t_f, t_s, t_c, z_c, nan, nan
    # impulse balance, m y'' = F - m g, with y_lo = y_td (rest length both times)
    imp = m * (v_lo + v_td) + m * g * t_s
    mom = m * v_td * t_s + 0.5 * m * g * t_s * t_s
    th1 = theta + theta_dot * (t_f + t_s) - dx * mom / inertia
    thd1 = theta_dot - dx * imp / inertia
    return CODE_OK, th1, thd1, v_lo, t_f, t_s, t_c, z_c, imp, mom


@njit(cache=True)
def _expm_affine2(a21: float, a22: float, b2: float, t: float):
    """Exact flow of x' = [[0, 1], [a21, a22]] x + [0, b2] over time t.

    Returns (e11, e12, e21, e22, p1, p2): the matrix exponential e^{At} and the forced
    response ∫_0^t e^{As} ds [0, b2], from the exponential of the 3x3 augmented
    matrix by a Taylor series after scaling, then repeated squaring.
    """
    M = np.zeros((3, 3))
    M[0, 1] = t
    M[1, 0] = a21 * t
    M[1, 1] = a22 * t
    M[1, 2] = b2 * t
    norm = max(abs(M[0, 1]), abs(M[1, 0]) + abs(M[1, 1]) + abs(M[1, 2]))
    n_sq = 0
    if norm > EXPM_SCALE_NORM:
        n_sq = int(math.ceil(math.log2(norm / EXPM_SCALE_NORM)))
    M /= 2.0 ** n_sq
    E = np.eye(3)
    term = np.eye(3)
    for k in range(1, EXPM_TAYLOR_TERMS + 1):
        term = term @ M / k
        E += term
    for _ in range(n_sq):
        E = E @ E
    return E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]


@njit(cache=True)
def _impulse_continuous_stance(theta: float, theta_dot: float, u: float, alpha: float,
                               f_over_i: float, kp: float, kd: float):
    """Stance with θ̈ = −(f/I)(u + kp θ + kd θ̇) for the contact time α (notes eqs. 27-33)."""
    e11, e12, e21, e22, p1, p2 = _expm_affine2(-f_over_i * kp, -f_over_i * kd,
                                               -f_over_i * u, alpha)
    return (e11 * theta + e12 * theta_dot + p1, e21 * theta + e22 * theta_dot + p2)


@njit(cache=True)
def _leg_force(t: float, zs: float, amp_c: float, amp_s: float, sig: float, wd: float,
               w2: float, m: float, f_on: float) -> float:
    """Leg force m(−ω² z − 2σ ż) + f_on with z = zs + e^{−σt}(amp_c cos + amp_s sin)."""
    e = math.exp(-sig * t)
    c = math.cos(wd * t)
    s = math.sin(wd * t)
    z = zs + e * (amp_c * c + amp_s * s)
    zd = e * ((amp_s * wd - sig * amp_c) * c - (amp_c * wd + sig * amp_s) * s)
    return m * (-w2 * z - 2.0 * sig * zd) + f_on


@njit(cache=True)
def _rk4_pitch(theta: float, theta_dot: float, duration: float, n: int, zs: float,
               amp_c: float, amp_s: float, sig: float, wd: float, w2: float, m: float,
               f_on: float, inertia: float, u: float, kp: float, kd: float,
               t_offset: float, out_t: np.ndarray, out_th: np.ndarray, out_thd: np.ndarray):
    """RK4 of θ̈ = −F(t)(u + kp θ + kd θ̇)/I over one stance phase, n steps.

    Fills out_* (length n + 1) if they are long enough; returns (θ, θ̇) at the end.
    """
    h = duration / n
    th = theta
    om = theta_dot
    store = out_t.size >= n + 1
    if store:
        out_t[0] = t_offset
        out_th[0] = th
        out_thd[0] = om
    for i in range(n):
        t0 = i * h
        fa = _leg_force(t0, zs, amp_c, amp_s, sig, wd, w2, m, f_on) / inertia
        fb = _leg_force(t0 + 0.5 * h, zs, amp_c, amp_s, sig, wd, w2, m, f_on) / inertia
        fc = _leg_force(t0 + h, zs, amp_c, amp_s, sig, wd, w2, m, f_on) / inertia
        k1a = om
        k1b = -fa * (u + kp * th + kd * om)
        k2a = om + 0.5 * h * k1b
        k2b = -fb * (u + kp * (th + 0.5 * h * k1a) + kd * k2a)
        k3a = om + 0.5 * h * k2b
        k3b = -fb * (u + kp * (th + 0.5 * h * k2a) + kd * k3a)
        k4a = om + h * k3b
        k4b = -fc * (u + kp * (th + h * k3a) + kd * k4a)
        th += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        om += h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        if store:
            out_t[i + 1] = t_offset + t0 + h
            out_th[i + 1] = th
            out_thd[i + 1] = om
    return th, om


def _rk4_steps(duration: float, rate: float) -> int:
    n = int(math.ceil(duration * rate / RK4_STEP_RATE))
    return min(max(n, RK4_MIN_STEPS), RK4_MAX_STEPS)


# ---------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------
class Hopper:
    """The 2-DOF vertical hopper (notes §2); see the module docstring.

    Section: liftoff (start of flight). ``state_names``: ("theta", "theta_dot") in
    ``impulse`` mode, ("theta", "theta_dot", "y_dot") in ``spring`` mode [rad, rad/s,
    m/s]. ``action_names``: ("dx",), the foot placement [m] ahead of the COM
    (``continuous`` pitch control: the constant offset u of Δx(t)).

    ``stride(state, action, ground=0.0, record=False)``: one flight then one stance.
    ``ground`` is the next stance's ground height relative to the last one [m]
    (``spring`` mode only; ``impulse`` mode is flat by construction and rejects a
    nonzero ground). ``Stride.info`` holds dx [m], energy [J] (at the new section),
    impulse = ∫F dt [N s], impulse_moment = ∫(t_s − τ)F dτ [N s^2], apex_height [m],
    stride_length (0: the hopper hops in place) and, in spring mode, t_max_compression
    [s], the compression z_c [m] and liftoff_force [N].
    """

    conserves_energy = False
    action_names = ("dx",)

    def __init__(self, params: HopperParams | None = None) -> None:
        if params is None:
            params = HopperParams()
        if not isinstance(params, HopperParams):
            raise ValueError(f"params must be a HopperParams, got {type(params).__name__}")
        self.params = params
        p = params
        self._spring = p.vertical == "spring"
        self._continuous = p.pitch_control == "continuous"
        self.state_names: tuple[str, ...] = (("theta", "theta_dot", "y_dot") if self._spring
                                             else ("theta", "theta_dot"))
        self._n = len(self.state_names)
        self._m, self._I, self._g, self._f = float(p.m), float(p.I), float(p.g), float(p.f)
        self._a_act = self._f / self._m
        self._w, self._zeta, self._l0 = float(p.omega_n), float(p.zeta), float(p.l0)
        self._kp, self._kd = float(p.kp), float(p.kd)
        if not self._spring:
            alpha = float(p.contact_time)
            self._alpha = alpha
            self._T = self._f * alpha / (self._m * self._g)
            self._tf = self._T - alpha
            self._v_lo = 0.5 * self._g * self._tf
            self._imp = self._f * alpha  # ∫F dt [N s]
            self._mom = 0.5 * self._f * alpha * alpha  # ∫(α − τ) F dτ [N s^2]
            self._b_th = self._mom / self._I  # dθ'/d(−Δx) [rad/m]
            self._b_om = self._imp / self._I  # dθ̇'/d(−Δx) [rad/(s m)]
            self._duty = alpha / self._T
            self._energy = self._section_energy(self._v_lo)  # without the pitch term
            self._half_I = 0.5 * self._I
            self._info = {"impulse": self._imp, "impulse_moment": self._mom,
                          "apex_height": self._l0 + 0.5 * self._v_lo ** 2 / self._g,
                          "stride_length": 0.0}

    # ---- impulse-mode constants -----------------------------------------------
    @property
    def period(self) -> float:
        """Impulse mode: stride period T = f α/(m g) [s]; NaN in spring mode."""
        return self._T if not self._spring else math.nan

    @property
    def flight_time(self) -> float:
        """Impulse mode: flight time T − α [s]; NaN in spring mode."""
        return self._tf if not self._spring else math.nan

    @property
    def liftoff_speed(self) -> float:
        """Impulse mode: vertical liftoff speed g (T − α)/2 [m/s]; NaN in spring mode."""
        return self._v_lo if not self._spring else math.nan

    # ---- protocol ----------------------------------------------------------------
    def _section_energy(self, y_dot: float, theta_dot: float = 0.0) -> float:
        return (0.5 * self._m * y_dot * y_dot + 0.5 * self._I * theta_dot * theta_dot
                + self._m * self._g * self._l0)

    def energy(self, state: Any) -> float:
        """Mechanical energy at the liftoff section [J]: ½ m ẏ² + ½ I θ̇² + m g l0.

        Not conserved (the leg force does work); reported for information.
        """
        x = as_vector(state, self._n, "state", self.state_names)
        y_dot = x[2] if self._spring else self._v_lo
        return float(self._section_energy(float(y_dot), float(x[1])))

    def _read(self, state: Any, action: Any) -> tuple[list[float], float]:
        """Validate (state, action) cheaply: exact float64 arrays take a fast path."""
        n = self._n
        if type(state) is np.ndarray and state.shape == (n,) and state.dtype.char == _F64:
            x = state.tolist()
        else:
            x = as_vector(state, n, "state", self.state_names).tolist()
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.char == _F64:
            u = action.item()
        else:
            u = float(as_vector(action, 1, "action", self.action_names)[0])
        total = sum(x) + u
        if total - total != 0.0:  # NaN or +-inf somewhere (or a finite overflow: checked)
            for v in x:
                if not math.isfinite(v):
                    raise ValueError(f"state must be finite, got {x}")
            if not math.isfinite(u):
                raise ValueError(f"action must be finite, got [{u}]")
            # finite values whose sum overflows: accept
        return x, u

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride from liftoff to liftoff; see the class docstring."""
        x, u = self._read(state, action)
        if ground != 0.0:
            if not (isinstance(ground, (int, float, np.floating, np.integer))
                    and math.isfinite(ground)):
                raise ValueError(f"ground must be a finite height [m], got {ground!r}")
            if not self._spring:
                raise ValueError(f"'impulse' mode is flat by construction: ground must be 0, "
                                 f"got {ground!r}")
        if self._spring:
            return self._stride_spring(x, u, float(ground), record)
        th, om = x
        if self._continuous:
            th_td = th + om * self._tf
            th1, om1 = _impulse_continuous_stance(th_td, om, u, self._alpha, self._f / self._I,
                                                  self._kp, self._kd)
        else:
            th1 = th + om * self._T - u * self._b_th
            om1 = om - u * self._b_om
        if not (math.isfinite(th1) and math.isfinite(om1)):
            return failed(2, FAILURE_CODES[CODE_INTEGRATION_FAILED], {"dx": u})
        info = {"dx": u, "energy": self._energy + self._half_I * om1 * om1, **self._info}
        out = Stride(np.array((th1, om1)), None, self._alpha, self._tf, info)
        if record:
            out.trajectory = self._record_impulse(th, om, u)
        return out

    def _stride_spring(self, x: list[float], u: float, ground: float, record: bool) -> Stride:
        th, om, v0 = x
        if self._continuous:
            code, t_f, v_td, t_c, z_c, t_s, v_lo = _spring_vertical(
                v0, ground, self._w, self._zeta, self._g, self._a_act)
            imp = mom = math.nan
            if code == CODE_OK:
                imp = self._m * (v_lo + v_td) + self._m * self._g * t_s
                mom = self._m * v_td * t_s + 0.5 * self._m * self._g * t_s * t_s
                traj_arrays = self._continuous_spring_pitch(th + om * t_f, om, u, v_td, t_c,
                                                            z_c, t_s, t_f, record)
                th1, om1 = traj_arrays[0], traj_arrays[1]
        else:
            code, th1, om1, v_lo, t_f, t_s, t_c, z_c, imp, mom = _spring_stride(
                th, om, v0, u, ground, self._w, self._zeta, self._g, self._a_act,
                self._m, self._I)
        if code != CODE_OK:
            info = {"dx": u, "t_max_compression": t_c, "z_c": z_c, "stride_length": 0.0}
            return failed(3, FAILURE_CODES[code], info, t_stance=t_s, t_flight=t_f)
        if not (math.isfinite(th1) and math.isfinite(om1)):
            return failed(3, FAILURE_CODES[CODE_INTEGRATION_FAILED], {"dx": u},
                          t_stance=t_s, t_flight=t_f)
        info = {"dx": u, "energy": self._section_energy(v_lo, om1), "impulse": imp,
                "impulse_moment": mom, "apex_height": self._l0 + 0.5 * v0 * v0 / self._g,
                "stride_length": 0.0, "t_max_compression": t_c, "z_c": z_c,
                "liftoff_force": self._f - 2.0 * self._m * self._zeta * self._w * v_lo}
        out = Stride(np.array((th1, om1, v_lo)), None, t_s, t_f, info)
        if record:
            out.trajectory = self._record_spring(th, om, v0, u, ground, t_f, t_c, z_c, t_s,
                                                 traj_arrays if self._continuous else None)
        return out

    # ---- spring-mode helpers -------------------------------------------------------
    def _phases(self, v_td: float, t_c: float, z_c: float) -> list[tuple[float, ...]]:
        """(duration-less) closed forms of the two stance phases: (zs, amp_c, amp_s, f_on)."""
        w2 = self._w ** 2
        sig = self._zeta * self._w
        wd = self._w * math.sqrt(1.0 - self._zeta ** 2)
        w0 = self._g / w2
        z2 = (self._a_act - self._g) / w2
        u0 = z_c - z2
        return [(-w0, w0, (-v_td + sig * w0) / wd, 0.0), (z2, u0, sig * u0 / wd, self._f)]

    def _continuous_spring_pitch(self, th_td: float, om: float, u: float, v_td: float,
                                 t_c: float, z_c: float, t_s: float, t_f: float,
                                 record: bool) -> tuple:
        sig = self._zeta * self._w
        wd = self._w * math.sqrt(1.0 - self._zeta ** 2)
        w2 = self._w ** 2
        f_max = self._m * (w2 * abs(z_c) + 2.0 * sig * v_td) + self._f
        rate = (self._w + math.sqrt(f_max * abs(self._kp) / self._I)
                + f_max * abs(self._kd) / self._I)
        th, o = th_td, om
        pieces = []
        for (zs, ac, as_, f_on), dur, t0 in zip(self._phases(v_td, t_c, z_c),
                                               (t_c, t_s - t_c), (0.0, t_c)):
            n = _rk4_steps(dur, rate)
            size = n + 1 if record else 0
            bt, bth, bom = np.empty(size), np.empty(size), np.empty(size)
            th, o = _rk4_pitch(th, o, dur, n, zs, ac, as_, sig, wd, w2, self._m, f_on,
                               self._I, u, self._kp, self._kd, t_f + t0, bt, bth, bom)
            pieces.append((bt, bth, bom))
        return th, o, pieces

    # ---- trajectories (record=True) ----------------------------------------------------
    def _record_impulse(self, th: float, om: float, u: float) -> Trajectory:
        g, m, f, I, l0 = self._g, self._m, self._f, self._I, self._l0
        tf, alpha, v = self._tf, self._alpha, self._v_lo
        t1 = np.linspace(0.0, tf, N_RECORD_FLIGHT)
        y1 = l0 + v * t1 - 0.5 * g * t1 ** 2
        yd1 = v - g * t1
        th1, om1 = th + om * t1, np.full_like(t1, om)
        tau = np.linspace(0.0, alpha, N_RECORD_STANCE)
        th_td = th + om * tf
        y2 = l0 - v * tau + 0.5 * (f / m - g) * tau ** 2
        yd2 = -v + (f / m - g) * tau
        if self._continuous:
            pairs = [_impulse_continuous_stance(th_td, om, u, float(s), f / I, self._kp,
                                                self._kd) for s in tau]
            th2 = np.array([a for a, _ in pairs])
            om2 = np.array([b for _, b in pairs])
            dx2 = u + self._kp * th2 + self._kd * om2
        else:
            th2 = th_td + om * tau - u * 0.5 * f * tau ** 2 / I
            om2 = om - u * f * tau / I
            dx2 = np.full_like(tau, u)
        t = np.concatenate([t1, tf + tau])
        F = np.concatenate([np.zeros_like(t1), np.full_like(tau, f)])
        dx = np.concatenate([np.full_like(t1, dx2[0]), dx2])
        cols = (np.zeros_like(t), np.concatenate([y1, y2]), np.concatenate([th1, th2]),
                np.concatenate([yd1, yd2]), np.concatenate([om1, om2]), F, dx)
        phase = np.concatenate([np.zeros(t1.size), np.ones(tau.size)])
        return Trajectory(t, np.column_stack(cols),
                          ("x", "y", "theta", "y_dot", "theta_dot", "F", "dx"), phase,
                          foot=(float(dx2[0]), 0.0),
                          events={"touchdown": tf, "liftoff": tf + alpha})

    def _record_spring(self, th: float, om: float, v0: float, u: float, ground: float,
                       t_f: float, t_c: float, z_c: float, t_s: float,
                       cont: tuple | None) -> Trajectory:
        g, m, I, l0 = self._g, self._m, self._I, self._l0
        sig = self._zeta * self._w
        wd = self._w * math.sqrt(1.0 - self._zeta ** 2)
        w2 = self._w ** 2
        v_td = math.sqrt(v0 * v0 - 2.0 * g * ground)
        t1 = np.linspace(0.0, t_f, N_RECORD_FLIGHT)
        ts, ys, yds, ths, oms, Fs, dxs, phase = [t1], [l0 + v0 * t1 - 0.5 * g * t1 ** 2], \
            [v0 - g * t1], [th + om * t1], [np.full_like(t1, om)], [np.zeros_like(t1)], [], \
            [np.zeros(t1.size)]
        th_td = th + om * t_f
        for k, ((zs, ac, as_, f_on), dur, t0) in enumerate(
                zip(self._phases(v_td, t_c, z_c), (t_c, t_s - t_c), (0.0, t_c))):
            if cont is not None:
                bt, bth, bom = cont[2][k]
                tau = bt - t_f - t0
                th2, om2 = bth, bom
            else:
                tau = np.linspace(0.0, dur, N_RECORD_STANCE)
            e = np.exp(-sig * tau)
            c, s = np.cos(wd * tau), np.sin(wd * tau)
            z = zs + e * (ac * c + as_ * s)
            zd = e * ((as_ * wd - sig * ac) * c - (ac * wd + sig * as_) * s)
            F = m * (-w2 * z - 2.0 * sig * zd) + f_on
            if cont is None:
                # θ from the impulses of m y'' = F − m g since touchdown (time tt)
                tt = t0 + tau
                imp = m * (zd + v_td) + m * g * tt
                mom = m * (z + v_td * tt) + 0.5 * m * g * tt ** 2
                th2 = th_td + om * tt - u * mom / I
                om2 = om - u * imp / I
                dx2 = np.full_like(tau, u)
            else:
                dx2 = u + self._kp * th2 + self._kd * om2
            ts.append(t_f + t0 + tau)
            ys.append(ground + l0 + z)
            yds.append(zd)
            ths.append(th2)
            oms.append(om2)
            Fs.append(F)
            dxs.append(dx2)
            phase.append(np.ones(tau.size))
        dx_td = float(dxs[0][0])
        dxs.insert(0, np.full_like(t1, dx_td))
        t = np.concatenate(ts)
        cols = (np.zeros_like(t), np.concatenate(ys), np.concatenate(ths), np.concatenate(yds),
                np.concatenate(oms), np.concatenate(Fs), np.concatenate(dxs))
        return Trajectory(t, np.column_stack(cols),
                          ("x", "y", "theta", "y_dot", "theta_dot", "F", "dx"),
                          np.concatenate(phase), foot=(dx_td, float(ground)),
                          events={"touchdown": t_f, "max_compression": t_f + t_c,
                                  "liftoff": t_f + t_s})

    def __repr__(self) -> str:
        return f"Hopper({self.params!r})"
