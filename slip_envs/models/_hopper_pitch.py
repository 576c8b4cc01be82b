"""Compiled pitch kernels of the hopper (notes §2.2-2.3), shared by both vertical models.

The pitch obeys θ̈ = −F(t) Δx / I in stance and θ̈ = 0 in flight (notes eq. 8). With the
foot placement Δx = u + kp θ + kd θ̇ (u the action; kp = kd = 0 for discrete control)
the stance is the linear ODE

    d/dt (θ, θ̇, 1) = Â(t) (θ, θ̇, 1),   Â(t) = [[0, 1, 0], [−a kp, −a kd, −a u], [0, 0, 0]],

with a(t) = F(t)/I. Everything here acts on such *affine* 3×3 matrices [[B, c], [0, 0]],
stored as :class:`Affine` named tuples (b11, b12, b21, b22, c1, c2).

* :func:`expm_affine`: the exact flow e^Ω of a constant Ω (scaling and squaring of a
  Taylor series, to round-off). The impulse model's stance (F = f constant) is one such
  flow (notes eqs. 27-33).
* :func:`pitch_phase`: the spring model's stance, where F(t) varies. Sixth-order Magnus
  steps (three Gauss-Legendre nodes; Blanes, Casas & Ros, BIT 40, 2000) with step
  doubling: each step is compared with two half steps, the difference estimates the
  error (relative to max(|x|, unit), or to the state itself when it is far below one
  unit: see :data:`MAGNUS_FLOOR`), the result is Richardson-extrapolated, and the
  step size adapts. Each Magnus step is an exact matrix exponential, so the stiff
  decay of θ̇ when a·kd is large (the foot-placement derivative gain times a stance
  force of hundreds of newtons) costs no stability limit, unlike an explicit scheme;
  but the truncated Magnus series is accurate only while h·a·kd is moderate, so a
  very stiff stance (∫a·kd dt ~ 1e4) takes thousands of steps (~0.7 µs each).
  The work is bounded: beyond :data:`MAGNUS_MAX_STEPS` attempted steps per phase the
  phase fails (``integration_failed``), never a silent inaccurate success. A trial
  step whose numbers overflow is rejected and shrunk like any other. A stiff phase
  (:data:`FOOT_COORDINATES_STIFFNESS`) is integrated on (θ, Δx), the foot placement
  Δx = u + kp θ + kd θ̇ in place of θ̇: the stiff term then acts on Δx alone, and
  Δx's error is held to its own size where the rest of the stance (its impulse J(t):
  :func:`impulse`) can amplify it, as a negative leg force before liftoff does.

Results are named tuples (:class:`PitchPhase`).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from slip_envs.models.base import CODE_INTEGRATION_FAILED, CODE_OK

#: matrix exponential: scale Ω until its inf-norm is at most this [-] ...
EXPM_SCALE_NORM = 0.5
#: ... then sum this many Taylor terms (error < 0.5**15/15! ~ 2e-17 relative) [-]
EXPM_TAYLOR_TERMS = 14
#: Magnus steps: local error tolerance, relative to max(|θ|, s rad) and
#: max(|θ̇|, s sqrt(g/l0)), s = min(1, max(MAGNUS_FLOOR_GAIN max(|θ|, |θ̇|/sqrt(g/l0)),
#: MAGNUS_FLOOR)) [-]
MAGNUS_TOL = 1e-12
#: smallest state size s of the error test [-]: below one natural unit the test is
#: relative to the state itself (a pitch that decays by e^-300 in a stiff compression
#: and grows again by 1e14 where F < 0 near liftoff must not carry a 1e-12 absolute error)
MAGNUS_FLOOR = 1e-100
#: ... the floor is this multiple of the state's size (in natural units), at most one
#: unit: states down to 1/MAGNUS_FLOOR_GAIN of a unit keep the unit floor (and the step
#: counts of ordinary strides) [-]
MAGNUS_FLOOR_GAIN = 100.0
#: Magnus steps: at most this many attempted (accepted + rejected) steps per stance phase
#: [-]; beyond it the phase is integration_failed (bounded work, ~0.6 µs per step: at
#: most ~8 ms per stride on a quiet machine)
MAGNUS_MAX_STEPS = 6000
#: a phase whose accepted pitch |θ| or |θ̇| exceeds this has overflowed for all
#: purposes (its section energy ½ I θ̇² would not be finite): integration_failed at
#: once, instead of spending the step bound on trial steps that overflow [rad, rad/s]
PITCH_OVERFLOW = 1e300
#: a stance phase whose stiffness bound ∫|a kd| dt (:func:`stance_stiffness`) exceeds
#: this is integrated on (θ, Δx), Δx = u + kp θ + kd θ̇ the foot placement, instead of
#: (θ, θ̇) [-]. Δx obeys Δx' = kp θ̇ − a kd Δx: the stiff decay acts on Δx alone and its
#: round-off stays relative to Δx. On (θ, θ̇), θ̇ relaxes to −(u + kp θ)/kd with a
#: round-off relative to θ̇ itself, which an anti-damped end of stance (a < 0: the
#: damper pulls the foot) then amplifies by e^{∫|a| kd dt}.
FOOT_COORDINATES_STIFFNESS = 20.0
#: on (θ, Δx), where the rest of the stance can amplify a Δx error by e^G > 1, the error
#: test also holds Δx to MAGNUS_TOL relative to the larger of |Δx| and its scale
#: (|kp| max(s, |θ|) + |kd| max(s sqrt(g/l0), |θ̇|)) times e^{-G - FOOT_GROWTH_MARGIN};
#: G is estimated on a grid of FOOT_GRID intervals per phase [-]
FOOT_GRID = 64
FOOT_GROWTH_MARGIN = 2.0
#: first step size, as a fraction of the phase duration [-]
MAGNUS_FIRST_STEP = 0.25
#: step-size control: safety factor, largest growth and largest shrink per step [-]
STEP_SAFETY = 0.9
STEP_GROW_MAX = 4.0
STEP_SHRINK_MIN = 0.1
#: order of the step-doubling error estimate (sixth-order steps: error ~ h^7) [-]
MAGNUS_ERROR_ORDER = 7.0
#: Richardson factor of step doubling for a sixth-order method, 2^6 − 1 [-]
RICHARDSON = 63.0

_SQRT15 = math.sqrt(15.0)
#: Gauss-Legendre nodes on [0, 1] (three points) [-]
GAUSS_1 = 0.5 - _SQRT15 / 10.0
GAUSS_3 = 0.5 + _SQRT15 / 10.0


class ForceProfile(NamedTuple):
    """One stance phase's leg force F(t) = mass (−ω² z − 2σ ż) + f_on [N], with the leg
    compression z(t) = z_rest + e^{−σt}(amp_cos cos ω_d t + amp_sin sin ω_d t) [m],
    t [s] from the start of the phase."""

    z_rest: float  #: the phase's equilibrium compression [m]
    amp_cos: float  #: [m]
    amp_sin: float  #: [m]
    sigma: float  #: decay rate ζ ω_n [1/s]
    omega_d: float  #: damped frequency ω_n sqrt(1 − ζ²) [rad/s]
    omega2: float  #: ω_n² [1/s²]
    mass: float  #: body mass [kg]
    f_on: float  #: actuator force in this phase [N]


class PitchLaw(NamedTuple):
    """θ̈ = −F (u + kp θ + kd θ̇) / I in stance."""

    inertia: float  #: I [kg m²]
    u: float  #: constant foot-placement offset (the action) [m]
    kp: float  #: [m/rad]
    kd: float  #: [m s/rad]
    unit_rate: float  #: the natural unit of θ̇ in the error test, sqrt(g/l0) [1/s]
    g: float  #: gravity [m/s²] (a phase's impulse J = m (ż(t) − ż(0) + g t))


class PitchPhase(NamedTuple):
    """Result of :func:`pitch_phase`."""

    code: int  #: CODE_OK or CODE_INTEGRATION_FAILED
    theta: float  #: θ at the end of the phase [rad] (NaN on failure)
    theta_dot: float  #: θ̇ at the end of the phase [rad/s] (NaN on failure)
    steps: int  #: attempted Magnus steps (accepted + rejected) [-]
    t_reached: float  #: time integrated before the end or the failure [s]


class Affine(NamedTuple):
    """The affine 3×3 matrix [[b11, b12, c1], [b21, b22, c2], [0, 0, 0]] (a generator),
    or [[b11, b12, c1], [b21, b22, c2], [0, 0, 1]] (a flow e^Ω)."""

    b11: float
    b12: float
    b21: float
    b22: float
    c1: float
    c2: float


class Pitch(NamedTuple):
    """θ, θ̇ [rad, rad/s]."""

    theta: float
    theta_dot: float


@njit(cache=True)
def force(t: float, fp: ForceProfile) -> float:
    """F(t) [N] of one stance phase (see :class:`ForceProfile`)."""
    e = math.exp(-fp.sigma * t)
    c = math.cos(fp.omega_d * t)
    s = math.sin(fp.omega_d * t)
    z = fp.z_rest + e * (fp.amp_cos * c + fp.amp_sin * s)
    zd = e * ((fp.amp_sin * fp.omega_d - fp.sigma * fp.amp_cos) * c
              - (fp.amp_cos * fp.omega_d + fp.sigma * fp.amp_sin) * s)
    return fp.mass * (-fp.omega2 * z - 2.0 * fp.sigma * zd) + fp.f_on


@njit(cache=True)
def impulse(t: float, fp: ForceProfile, g: float) -> float:
    """J(t) = ∫_0^t F dt [N s] of one stance phase: F = m (z̈ + g), so J = m (ż(t) − ż(0) +
    g t) (the profile's z obeys z̈ = F/m − g: the hip's height, up to a constant)."""
    e = math.exp(-fp.sigma * t)
    a = fp.amp_sin * fp.omega_d - fp.sigma * fp.amp_cos
    b = fp.amp_cos * fp.omega_d + fp.sigma * fp.amp_sin
    zd = e * (a * math.cos(fp.omega_d * t) - b * math.sin(fp.omega_d * t))
    return fp.mass * (zd - a + g * t)


@njit(cache=True)
def _impulse_grid(duration: float, fp: ForceProfile, g: float, sign: float) -> np.ndarray:
    """−sign J(t) at FOOT_GRID + 1 equally spaced times of the phase [N s]."""
    w = np.empty(FOOT_GRID + 1)
    for i in range(FOOT_GRID + 1):
        w[i] = -sign * impulse(duration * i / FOOT_GRID, fp, g)
    return w


@njit(cache=True)
def growth_potential(duration: float, fp: ForceProfile, g: float, kd: float) -> float:
    """max over the phase of −sign(kd) J(t) [N s] (≥ 0, J(0) = 0), on the grid of
    :func:`_impulse_grid`: how far the leg force can amplify a deviation of Δx once the
    phase has started (Δx' = −a kd Δx + ...: the factor is e^{|kd| / I times this})."""
    w = _impulse_grid(duration, fp, g, 1.0 if kd > 0.0 else -1.0)
    return max(0.0, np.max(w))


@njit(cache=True)
def expm_affine(o: Affine) -> Affine:
    """e^Ω for Ω = [[B, c], [0, 0]] (2×2 B, 2-vector c): the 2×2 block e^B and the last
    column ∫_0^1 e^{sB} ds c.

    Taylor series (Horner form) after scaling Ω by 2^-j until B's inf-norm is <= 0.5
    (c does not enter the choice of j), then j
    squarings: exact to round-off (relative error ~ 2^j eps, the usual growth of
    squaring); non-finite input gives NaN. If an entry overflows, the squarings are
    redone with :func:`mul0`, so exact zeros stay zero (entries that overflow are inf).
    """
    nan = math.nan
    # the scaling follows B alone: the series of [[B, c], [0, 0]] is [[Σ B^k/k!,
    # Σ B^k/(k+1)! c], [0, 1]], whose convergence and squarings do not depend on c (c
    # enters linearly); a norm that included c would square a huge action's flow hundreds
    # of times and lose B to round-off
    norm = max(abs(o.b11) + abs(o.b12), abs(o.b21) + abs(o.b22))
    if not (norm < math.inf and abs(o.c1) + abs(o.c2) < math.inf):  # inf or NaN entries
        return Affine(nan, nan, nan, nan, nan, nan)
    j = 0
    if norm > EXPM_SCALE_NORM:
        j = int(math.ceil(math.log2(norm / EXPM_SCALE_NORM)))
    s = 0.5 ** j
    b11, b12, b21, b22, c1, c2 = o.b11 * s, o.b12 * s, o.b21 * s, o.b22 * s, o.c1 * s, o.c2 * s
    # E = I + Ω/1 (I + Ω/2 (I + ... (I + Ω/N))), on [[E, f], [0, 1]]
    e11, e12, e21, e22, f1, f2 = 1.0, 0.0, 0.0, 1.0, 0.0, 0.0
    for k in range(EXPM_TAYLOR_TERMS, 0, -1):
        r = 1.0 / k
        n11 = (b11 * e11 + b12 * e21) * r + 1.0
        n12 = (b11 * e12 + b12 * e22) * r
        n21 = (b21 * e11 + b22 * e21) * r
        n22 = (b21 * e12 + b22 * e22) * r + 1.0
        g1 = (b11 * f1 + b12 * f2 + c1) * r
        g2 = (b21 * f1 + b22 * f2 + c2) * r
        e11, e12, e21, e22, f1, f2 = n11, n12, n21, n22, g1, g2
    t11, t12, t21, t22, t1, t2 = e11, e12, e21, e22, f1, f2  # the scaled exponential
    for _ in range(j):
        n11 = e11 * e11 + e12 * e21
        n12 = e11 * e12 + e12 * e22
        n21 = e21 * e11 + e22 * e21
        n22 = e21 * e12 + e22 * e22
        g1 = e11 * f1 + e12 * f2 + f1
        g2 = e21 * f1 + e22 * f2 + f2
        e11, e12, e21, e22, f1, f2 = n11, n12, n21, n22, g1, g2
    total = e11 + e12 + e21 + e22 + f1 + f2
    if not total - total == 0.0:  # an entry overflowed: redo the squarings zero-safe
        return _square_zero_safe(t11, t12, t21, t22, t1, t2, j)
    return Affine(e11, e12, e21, e22, f1, f2)


@njit(cache=True)
def mul0(x: float, y: float) -> float:
    """x·y, and 0 if either factor is exactly 0 (also 0·inf: an overflowed entry of an
    exact flow times an exact zero is an exact zero, not NaN)."""
    if x == 0.0 or y == 0.0:
        return 0.0
    return x * y


@njit(cache=True)
def _square_zero_safe(e11: float, e12: float, e21: float, e22: float, f1: float, f2: float,
                      j: int) -> Affine:
    """j squarings of [[E, f], [0, 1]] with :func:`mul0` (the slow path of
    :func:`expm_affine` once an entry overflows): entries that are exactly 0 stay 0
    (e.g. e21 of a triangular B, kp = 0, or f of a zero action), instead of inf·0 = NaN
    spreading to the finite ones."""
    for _ in range(j):
        n11 = mul0(e11, e11) + mul0(e12, e21)
        n12 = mul0(e11, e12) + mul0(e12, e22)
        n21 = mul0(e21, e11) + mul0(e22, e21)
        n22 = mul0(e21, e12) + mul0(e22, e22)
        g1 = mul0(e11, f1) + mul0(e12, f2) + f1
        g2 = mul0(e21, f1) + mul0(e22, f2) + f2
        e11, e12, e21, e22, f1, f2 = n11, n12, n21, n22, g1, g2
    return Affine(e11, e12, e21, e22, f1, f2)


@njit(cache=True)
def apply_affine(e: Affine, theta: float, theta_dot: float) -> Pitch:
    """The flow [[E, f], [0, 1]] applied to (θ, θ̇, 1)."""
    return Pitch(e.b11 * theta + e.b12 * theta_dot + e.c1,
                 e.b21 * theta + e.b22 * theta_dot + e.c2)


@njit(cache=True)
def constant_stance_flow(duration: float, accel: float, law_u: float, kp: float, kd: float
                         ) -> Affine:
    """e^{Â duration} for a constant a = F/I = ``accel`` [1/(m s²)]: the stance of the
    impulse model (notes eqs. 27-33; eqs. 9-10 when kp = kd = 0)."""
    return expm_affine(Affine(0.0, duration, -duration * accel * kp, -duration * accel * kd,
                              0.0, -duration * accel * law_u))


@njit(cache=True)
def _scaled_generator(t: float, h: float, fp: ForceProfile, law: PitchLaw, foot: bool
                      ) -> Affine:
    """h Â(t) on (θ, θ̇, 1), or with ``foot`` on (θ, Δx, 1), Δx = u + kp θ + kd θ̇ (needs
    kd ≠ 0): θ' = (Δx − u − kp θ)/kd and Δx' = kp θ' − a kd Δx."""
    a = force(t, fp) / law.inertia
    if foot:
        r = h / law.kd
        kp_r = law.kp * r
        return Affine(-kp_r, r, -law.kp * kp_r, kp_r - h * a * law.kd, -law.u * r,
                      -law.u * kp_r)
    return Affine(0.0, h, -h * a * law.kp, -h * a * law.kd, 0.0, -h * a * law.u)


@njit(cache=True)
def stance_stiffness(duration: float, fp: ForceProfile, law: PitchLaw) -> float:
    """An upper bound of ∫|a| |kd| dt over the phase [-]: |F| <= m (ω_n² (|z_rest| + r) +
    2σ ω_n r) + |f_on| with r the amplitude of the compression's oscillation."""
    r = math.hypot(fp.amp_cos, fp.amp_sin)
    omega_n = math.sqrt(fp.omega2)
    f_max = fp.mass * (fp.omega2 * (abs(fp.z_rest) + r) + 2.0 * fp.sigma * omega_n * r) \
        + abs(fp.f_on)
    return f_max / law.inertia * abs(law.kd) * duration


@njit(cache=True)
def _comm(x: Affine, y: Affine) -> Affine:
    """The commutator [X, Y] = XY − YX of two affine generators:
    ([Bx, By], Bx cy − By cx)."""
    return Affine(x.b12 * y.b21 - y.b12 * x.b21,
                  x.b11 * y.b12 + x.b12 * y.b22 - y.b11 * x.b12 - y.b12 * x.b22,
                  x.b21 * y.b11 + x.b22 * y.b21 - y.b21 * x.b11 - y.b22 * x.b21,
                  x.b21 * y.b12 - y.b21 * x.b12,
                  x.b11 * y.c1 + x.b12 * y.c2 - y.b11 * x.c1 - y.b12 * x.c2,
                  x.b21 * y.c1 + x.b22 * y.c2 - y.b21 * x.c1 - y.b22 * x.c2)


@njit(cache=True)
def _lin(x: Affine, a: float, y: Affine, b: float) -> Affine:
    """a X + b Y."""
    return Affine(a * x.b11 + b * y.b11, a * x.b12 + b * y.b12, a * x.b21 + b * y.b21,
                  a * x.b22 + b * y.b22, a * x.c1 + b * y.c1, a * x.c2 + b * y.c2)


@njit(cache=True)
def magnus6_step(t: float, h: float, theta: float, theta_dot: float, fp: ForceProfile,
                 law: PitchLaw, foot: bool) -> Pitch:
    """One sixth-order Magnus step from time t over h (three Gauss-Legendre nodes), on
    (θ, θ̇) or with ``foot`` on (θ, Δx) (see :func:`_scaled_generator`; the second field
    of the result is then Δx)."""
    a_1 = _scaled_generator(t + GAUSS_1 * h, h, fp, law, foot)
    a_2 = _scaled_generator(t + 0.5 * h, h, fp, law, foot)
    a_3 = _scaled_generator(t + GAUSS_3 * h, h, fp, law, foot)
    # the Magnus expansion in the Legendre basis of the generator on the step
    alpha1 = a_2
    alpha2 = _lin(a_3, _SQRT15 / 3.0, a_1, -_SQRT15 / 3.0)
    alpha3 = _lin(_lin(a_3, 10.0 / 3.0, a_2, -20.0 / 3.0), 1.0, a_1, 10.0 / 3.0)
    c_1 = _comm(alpha1, alpha2)
    c_2 = _lin(_comm(alpha1, _lin(alpha3, 2.0, c_1, 1.0)), -1.0 / 60.0, alpha1, 0.0)
    left = _lin(_lin(alpha1, -20.0, alpha3, -1.0), 1.0, c_1, 1.0)
    omega = _lin(_lin(alpha1, 1.0, alpha3, 1.0 / 12.0), 1.0,
                 _comm(left, _lin(alpha2, 1.0, c_2, 1.0)), 1.0 / 240.0)
    return apply_affine(expm_affine(omega), theta, theta_dot)


@njit(cache=True)
def uses_foot_coordinates(duration: float, fp: ForceProfile, law: PitchLaw) -> bool:
    """Whether :func:`pitch_phase` integrates this phase on (θ, Δx)."""
    return law.kd != 0.0 and stance_stiffness(duration, fp, law) > FOOT_COORDINATES_STIFFNESS


@njit(cache=True)
def _rate(theta: float, x2: float, law: PitchLaw, foot: bool) -> float:
    """θ̇ from the integrated second coordinate (θ̇ itself, or Δx with ``foot``)."""
    if foot:
        return (x2 - law.u - law.kp * theta) / law.kd
    return x2


@njit(cache=True)
def pitch_phase(theta: float, theta_dot: float, duration: float, fp: ForceProfile,
                law: PitchLaw, sample_t: np.ndarray, out_theta: np.ndarray,
                out_theta_dot: np.ndarray, growth_after: float = 0.0) -> PitchPhase:
    """Integrate the stance pitch ODE over one phase of ``duration`` [s].

    Adaptive sixth-order Magnus steps with step doubling (module docstring). A stiff
    phase (:func:`stance_stiffness` above :data:`FOOT_COORDINATES_STIFFNESS`) is
    integrated on (θ, Δx) instead of (θ, θ̇); the error test is on (θ, θ̇) either way. If
    ``sample_t`` (sorted times in [0, duration]) is non-empty, (θ, θ̇) at those times
    are written to ``out_theta``/``out_theta_dot`` (dense output: one extra Magnus step
    from the last accepted point, so the step sequence and the end state do not
    depend on the samples). ``growth_after`` [N s] is :func:`growth_potential` of the
    stance phases after this one (0 for the last).
    """
    nan = math.nan
    foot = uses_foot_coordinates(duration, fp, law)
    # on (θ, Δx): the largest amplification of a Δx error from a time t on, e^G, G =
    # |kd| / I (max over [t, end of stance] of −sign(kd) J, minus its value at t); the
    # future's maximum from the grid points after t (suffix maxima; the last entry
    # holds the later phases)
    suffix = np.zeros(FOOT_GRID + 2 if foot else 1)  # (no grid off the foot coordinates)
    sign = 1.0 if law.kd > 0.0 else -1.0
    if foot:
        w = _impulse_grid(duration, fp, law.g, sign)
        suffix[FOOT_GRID + 1] = w[FOOT_GRID] + growth_after
        for i in range(FOOT_GRID, -1, -1):
            suffix[i] = max(w[i], suffix[i + 1])
    t = 0.0
    th = theta
    x2 = law.u + law.kp * theta + law.kd * theta_dot if foot else theta_dot
    h = duration * MAGNUS_FIRST_STEP
    steps = 0
    k = 0  # next sample
    n_samples = sample_t.size
    while k < n_samples and sample_t[k] <= 0.0:
        out_theta[k] = th
        out_theta_dot[k] = theta_dot
        k += 1
    while t < duration:
        if steps >= MAGNUS_MAX_STEPS:
            return PitchPhase(CODE_INTEGRATION_FAILED, nan, nan, steps, t)
        steps += 1
        last = t + h >= duration
        if last:
            h = duration - t
        big = magnus6_step(t, h, th, x2, fp, law, foot)
        half = magnus6_step(t, 0.5 * h, th, x2, fp, law, foot)
        two = magnus6_step(t + 0.5 * h, 0.5 * h, half.theta, half.theta_dot, fp, law, foot)
        d_th = (two.theta - big.theta) / RICHARDSON
        d_x2 = (two.theta_dot - big.theta_dot) / RICHARDSON
        om_two = _rate(two.theta, two.theta_dot, law, foot)
        d_om = (d_x2 - law.kp * d_th) / law.kd if foot else d_x2  # the error in θ̇
        # per component relative to max(|x_i|, s unit_i); the floor s is one natural
        # unit, or MAGNUS_FLOOR_GAIN times the state's size (in units) if that is less
        s_unit = min(1.0, max(MAGNUS_FLOOR_GAIN * max(abs(two.theta),
                                                      abs(om_two) / law.unit_rate),
                              MAGNUS_FLOOR))
        err = max(abs(d_th) / max(s_unit, abs(two.theta)),
                  abs(d_om) / max(s_unit * law.unit_rate, abs(om_two)))
        if foot:
            # Δx against its own size where the rest of the stance can amplify it: a Δx
            # decayed far below kd θ̇ grows again where the leg force is negative (by up
            # to e^G), and so would an error measured against θ̇ alone
            t_end = duration if last else t + h
            i = min(FOOT_GRID + 1, int(t_end / duration * FOOT_GRID) + 1)
            w_end = -sign * impulse(t_end, fp, law.g)
            growth = abs(law.kd) / law.inertia * (max(w_end, suffix[i]) - w_end)
            if growth > 0.0:
                # Δx's size if θ and θ̇ were at the error test's floors (errors within
                # the θ, θ̇ tests move Δx by at most MAGNUS_TOL times this), shrunk by
                # the amplification to come
                scale = (abs(law.kp) * max(s_unit, abs(two.theta)) + abs(law.kd)
                         * max(s_unit * law.unit_rate, abs(om_two)))
                floor = max(scale * math.exp(-min(growth + FOOT_GROWTH_MARGIN, 700.0)),
                            MAGNUS_FLOOR * abs(law.kd) * law.unit_rate)
                err = max(err, abs(d_x2) / max(floor, abs(two.theta_dot)))
        if not (err < math.inf and d_th - d_th == 0.0 and d_om - d_om == 0.0):
            # NaN or inf: the trial step overflowed: shrink it
            h *= STEP_SHRINK_MIN
            continue
        if err <= MAGNUS_TOL:
            t_new = duration if last else t + h
            while k < n_samples and sample_t[k] < t_new:
                s = magnus6_step(t, sample_t[k] - t, th, x2, fp, law, foot)
                out_theta[k] = s.theta
                out_theta_dot[k] = _rate(s.theta, s.theta_dot, law, foot)
                k += 1
            th = two.theta + d_th
            x2 = two.theta_dot + d_x2
            t = t_new
            if not (abs(th) < PITCH_OVERFLOW and abs(_rate(th, x2, law, foot)) < PITCH_OVERFLOW):
                return PitchPhase(CODE_INTEGRATION_FAILED, nan, nan, steps, t)
            grow = STEP_GROW_MAX
            if err > 0.0:
                grow = min(STEP_GROW_MAX,
                           STEP_SAFETY * (MAGNUS_TOL / err) ** (1.0 / MAGNUS_ERROR_ORDER))
            h *= grow
        else:
            h *= max(STEP_SHRINK_MIN,
                     STEP_SAFETY * (MAGNUS_TOL / err) ** (1.0 / MAGNUS_ERROR_ORDER))
    om = _rate(th, x2, law, foot)
    while k < n_samples:
        out_theta[k] = th
        out_theta_dot[k] = om
        k += 1
    return PitchPhase(CODE_OK, th, om, steps, duration)
