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
  step whose numbers overflow is rejected and shrunk like any other.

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
def _scaled_generator(t: float, h: float, fp: ForceProfile, law: PitchLaw) -> Affine:
    """h Â(t)."""
    a = force(t, fp) / law.inertia
    return Affine(0.0, h, -h * a * law.kp, -h * a * law.kd, 0.0, -h * a * law.u)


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
                 law: PitchLaw) -> Pitch:
    """One sixth-order Magnus step from time t over h (three Gauss-Legendre nodes)."""
    a_1 = _scaled_generator(t + GAUSS_1 * h, h, fp, law)
    a_2 = _scaled_generator(t + 0.5 * h, h, fp, law)
    a_3 = _scaled_generator(t + GAUSS_3 * h, h, fp, law)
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
def pitch_phase(theta: float, theta_dot: float, duration: float, fp: ForceProfile,
                law: PitchLaw, sample_t: np.ndarray, out_theta: np.ndarray,
                out_theta_dot: np.ndarray) -> PitchPhase:
    """Integrate the stance pitch ODE over one phase of ``duration`` [s].

    Adaptive sixth-order Magnus steps with step doubling (module docstring). If
    ``sample_t`` (sorted times in [0, duration]) is non-empty, (θ, θ̇) at those times
    are written to ``out_theta``/``out_theta_dot`` (dense output: one extra Magnus step
    from the last accepted point, so the step sequence and the end state do not
    depend on the samples).
    """
    nan = math.nan
    t = 0.0
    th = theta
    om = theta_dot
    h = duration * MAGNUS_FIRST_STEP
    steps = 0
    k = 0  # next sample
    n_samples = sample_t.size
    while k < n_samples and sample_t[k] <= 0.0:
        out_theta[k] = th
        out_theta_dot[k] = om
        k += 1
    while t < duration:
        if steps >= MAGNUS_MAX_STEPS:
            return PitchPhase(CODE_INTEGRATION_FAILED, nan, nan, steps, t)
        steps += 1
        last = t + h >= duration
        if last:
            h = duration - t
        big = magnus6_step(t, h, th, om, fp, law)
        half = magnus6_step(t, 0.5 * h, th, om, fp, law)
        two = magnus6_step(t + 0.5 * h, 0.5 * h, half.theta, half.theta_dot, fp, law)
        d_th = (two.theta - big.theta) / RICHARDSON
        d_om = (two.theta_dot - big.theta_dot) / RICHARDSON
        # per component relative to max(|x_i|, s unit_i); the floor s is one natural
        # unit, or MAGNUS_FLOOR_GAIN times the state's size (in units) if that is less
        s_unit = min(1.0, max(MAGNUS_FLOOR_GAIN * max(abs(two.theta),
                                                      abs(two.theta_dot) / law.unit_rate),
                              MAGNUS_FLOOR))
        err = max(abs(d_th) / max(s_unit, abs(two.theta)),
                  abs(d_om) / max(s_unit * law.unit_rate, abs(two.theta_dot)))
        if not (err < math.inf and d_th - d_th == 0.0 and d_om - d_om == 0.0):
            # NaN or inf: the trial step overflowed: shrink it
            h *= STEP_SHRINK_MIN
            continue
        if err <= MAGNUS_TOL:
            t_new = duration if last else t + h
            while k < n_samples and sample_t[k] < t_new:
                s = magnus6_step(t, sample_t[k] - t, th, om, fp, law)
                out_theta[k] = s.theta
                out_theta_dot[k] = s.theta_dot
                k += 1
            th = two.theta + d_th
            om = two.theta_dot + d_om
            t = t_new
            if not (abs(th) < PITCH_OVERFLOW and abs(om) < PITCH_OVERFLOW):
                return PitchPhase(CODE_INTEGRATION_FAILED, nan, nan, steps, t)
            grow = STEP_GROW_MAX
            if err > 0.0:
                grow = min(STEP_GROW_MAX,
                           STEP_SAFETY * (MAGNUS_TOL / err) ** (1.0 / MAGNUS_ERROR_ORDER))
            h *= grow
        else:
            h *= max(STEP_SHRINK_MIN,
                     STEP_SAFETY * (MAGNUS_TOL / err) ** (1.0 / MAGNUS_ERROR_ORDER))
    while k < n_samples:
        out_theta[k] = th
        out_theta_dot[k] = om
        k += 1
    return PitchPhase(CODE_OK, th, om, steps, duration)

