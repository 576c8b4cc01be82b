"""Flywheel SLIP: SLIP whose body has rotational inertia locked to the stance leg
(docs/models.md, "Spoked runner"; notes §3.1).

A body of mass m and inertia I = m r_g² about its centre of mass (the hub, at the top
of the leg) on a massless spring leg (stiffness k, rest length l0). While the foot is
on the ground the leg is rigidly attached to the body, so the body turns with the leg
angle θ; in flight the body spins at a constant rate ω.

Stance (notes §3.1.2 with the missing l̇ restored; hub at (−l cos θ, l sin θ) from the
foot, θ from the ground, growing as the runner moves forward):

    m l̈ = m l θ̇² − k (l − l0) − m g sin θ,
    m (l² + r_g²) θ̈ = −2 m l l̇ θ̇ − m g l cos θ.

The kernel integrates the same motion in Cartesian coordinates r = (x, y) of the hub
relative to the foot (no trigonometry, one square root per evaluation):

    r̈ = (k/m)(l0/l − 1) r − g ŷ + q (y, −x),
    q = r_g² (2 (r·v)(r×v)/l² − g x) / (l² (l² + r_g²)),    r×v = y vx − x vy = l² θ̇,

where the last term is the tangential reaction of the locked inertia (r_g = 0 gives
SLIP's r̈ = (k/m)(l0/l − 1) r − g ŷ exactly). The test reference integrates the polar
Lagrangian instead, so the two check each other.

Touchdown impact (docs/models.md, "Touchdown impact"): once the foot is pinned the
hub's velocity across the leg must equal l0 θ̇ with θ̇ the body's spin. The ground's
impulse is along e_θ = (sin θ, cos θ) only, so the leg-length rate l̇ = v·e_l
(e_l = (−cos θ, sin θ)) is kept and the angular momentum about the foot is conserved:

    θ̇⁺ = (m l0 v_θ + I ω) / (m l0² + I),     v_θ = v·e_θ,
    ΔE = ½ μ_I (v_θ/l0 − ω)²,  μ_I = m l0² I / (m l0² + I).

Liftoff at l = l0 while extending; the body then spins at ω = θ̇_LO.

Integrator. Gragg–Bulirsch–Stoer steps of order 12 (the step sequence and Neville
coefficients of :mod:`slip_envs.models._integrators`). The macro step is the smallest
of the time scales of the stride: 1/STEPS_PER_HALF_PERIOD of the spring's half period
π/√(kκ/m) (more steps for soft legs), 1/SWEEP_STEPS of the time l0/v the hub needs to
travel one leg length at its touchdown speed v (the leg's sweep, and short grazing
stances), and 1/GRAVITY_STEPS of √(l0/g). Each step's error is estimated from the last
two diagonal entries of the extrapolation tableau; above :data:`ERR_TOL` (in units of
l0 and of the touchdown speed) the step is halved, at most :data:`MAX_REFINE` times,
after which the stride is ``integration_failed``. The step that holds the liftoff
predicted by a Taylor model is aimed at it (the first step too: a grazing touchdown's
stance can be far shorter than a step), and steps (and event corrections) shorter than
RK4_MAX_SUB·RK4_LIMIT over the fastest rate are taken by RK4 sub-steps; a stance so
short that l0² − l² never rises above its own round-off (:data:`GRAZE_PEAK`) ends at
the Taylor model's liftoff time. Events (liftoff, the hub reaching the ground, leg
collapse, the hub moving backward, and for the spoked runner another spoke's tip
reaching the ground) are detected on each step from the end values and from the cubic
Hermite interpolant of each event function (which also catches a dip below zero inside
a step), and located by safeguarded Newton on the integrator itself; the first event in
time wins (every event that has crossed by then is located), exact ties (to within
:data:`TIE_RTOL`) go fell, reversed, double_support, liftoff. At liftoff the velocity is scaled onto the stance's
energy level (:func:`project_energy`); an energy error above :data:`ENERGY_CHECK`
(relative to max(|E|, g l0)) is ``integration_failed``.

Section of :class:`FlywheelSLIP`: the apex (ẏ = 0 in flight), state (y, vx, ω): apex
height above the last stance's ground [m], forward speed [m/s], body spin [rad/s];
action (β,), the touchdown angle from the ground [rad], as SLIP.
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange, types

from slip_envs.models._integrators import N_STAGES, NEVILLE, STEP_SEQUENCE
from slip_envs.models.base import (
    CODE_DOUBLE_SUPPORT,
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    CODE_REVERSED,
    FAILURE_CODES,
    Stride,
    StrideBatch,
    Trajectory,
    fail_overflowed_rows,
    real_array,
    real_scalar,
)

# --- integration settings ---------------------------------------------------------------
STEPS_PER_HALF_PERIOD = 4  #: macro steps per half period π·sqrt(m/(k κ)) of the leg spring ...
STIFF_REFERENCE = 25.0  #: ... for legs at least this stiff, k κ l0/(m g) [-]; softer legs get
# STEPS_PER_HALF_PERIOD·sqrt(STIFF_REFERENCE / (k κ l0/(m g))) steps (deeper, more nonlinear)
SWEEP_STEPS = 3.0  #: macro steps per l0/v [-], the time to travel one leg length at speed v
GRAVITY_STEPS = 4.0  #: macro steps per sqrt(l0/g) [-]
STANCE_CAP_HALF_PERIODS = 40.0  #: stance time cap in spring half periods: beyond it, no_liftoff
ERR_TOL = 1e-10  #: per-step error estimate bound, in units of l0 and of the touchdown speed [-]
# (the estimate, the last two diagonal entries of the tableau, is that of the order-10 entry:
# the order-12 result kept is about ten times more accurate, ~1e-12 per default step)
MAX_REFINE = 8  #: step halvings allowed before a stance is integration_failed
MAX_STANCE_STEPS = 1_000_000  #: loop passes (steps and halvings) before a stance is integration_failed
EVENT_MAX_ITER = 60  #: iterations locating one event (safeguarded Newton + bisection)
EVENT_RTOL = 4e-16  #: an event function within this fraction of its scale counts as zero [-]
TIE_RTOL = 4.0 * EVENT_RTOL  #: at an event, another within this fraction of its scale of zero
# ties with it (exact ties go fell, reversed, double_support, liftoff) [-]
RK4_LIMIT = 2.5e-3  #: RK4 sub-steps are at most this long times the fastest rate [-]
# (local error ~ (rate·Δt)⁵/120 < 1e-15 of the motion's scale)
RK4_MAX_SUB = 4  #: steps of up to this many RK4 sub-steps replace a GBS step (16 vs 37 evaluations)
AIM_MIN = 1e-3  #: a step aimed at the predicted liftoff is at least this fraction of a macro step
GRAZE_PEAK = 1e-14  #: a stance whose liftoff function l0² − l² peaks below this fraction of
# l0² (a few hundred ulps) ends at the Taylor model's liftoff time (the function is round-off)
COLLAPSE_FRACTION = 0.05  #: the leg has collapsed at l <= this fraction of l0 [-]
RECORD_SAMPLES = 60  #: samples per phase in record=True trajectories
ENERGY_CHECK = 1e-8  #: a liftoff off the stance energy level by more than this (relative
# to max(|E|, g l0) per unit mass) is integration_failed; smaller errors are projected away
# (project_energy)
FLOAT_MAX = 1e300  #: parameter combinations beyond this magnitude count as overflow
PARALLEL_MIN_ROWS = 1024  #: stride_batch runs rows in parallel threads from this many rows on
# (below it the thread start costs more than the strides: ~4 µs each)

# kernel input errors (negative codes: raised as ValueError by the wrappers)
BAD_STATE = -1
BAD_ACTION = -2
BAD_GROUND = -3
BAD_SHAPE = -4  #: state or action of the wrong length (array entry point)

# event slots of the stance kernel, in tie priority order (docs/models.md, "Failures")
EV_FELL = 0  #: hub height y above the foot (> 0 while standing)
EV_COLLAPSE = 1  #: l² − (COLLAPSE_FRACTION l0)²
EV_REVERSED = 2  #: w_vx·vx + w_spin·(y vx − x vy): forward hub speed or spin
EV_SPOKES = 3  #: first double-support slot (one per other spoke); liftoff is the last slot

# --- named results of the compiled phases -----------------------------------------------
GBSResult = namedtuple("GBSResult", ["x", "y", "vx", "vy", "err"])
Impact = namedtuple("Impact", ["vx", "vy", "l_dot", "theta_dot", "loss"])
StanceResult = namedtuple("StanceResult", ["code", "t", "x", "y", "vx", "vy", "refinements"])
ApexStride = namedtuple("ApexStride", [
    "code", "y", "vx", "omega", "t_stance", "t_flight", "t_fall", "stride_length",
    "vy_td", "omega_td", "l_dot_td", "theta_dot_td", "loss",
    "x_lo", "y_lo", "vx_lo", "vy_lo", "refinements", "energy"])


# --- parameters ---------------------------------------------------------------------------
def _positive(obj: Any, name: str, allow_zero: bool = False) -> float:
    v = real_scalar(getattr(obj, name), f"{type(obj).__name__}.{name}")
    if v < 0.0 or (v == 0.0 and not allow_zero):
        rule = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{type(obj).__name__}.{name} must be finite and {rule}, got {v!r}")
    object.__setattr__(obj, name, v)
    return v


def _check_ratio(obj: Any, what: str, value: float) -> None:
    if not (math.isfinite(value) and abs(value) < FLOAT_MAX and (value == 0.0 or abs(value)
                                                                   > 1.0 / FLOAT_MAX)):
        raise ValueError(f"{type(obj).__name__}: {what} = {value!r} overflows; the parameters "
                         f"must keep it finite and between 1e-300 and 1e300 in magnitude")


@dataclass(frozen=True)
class FlywheelSLIPParams:
    """Flywheel SLIP parameters, SI units (docs/models.md, "Spoked runner").

    Defaults: the human runner of Seyfarth et al. (2002), m = 80 kg, k = 20 kN/m,
    l0 = 1 m, g = 9.81 m/s², with a body radius of gyration r_g = 0.2 m
    (I = m r_g² = 3.2 kg m²): r_g/l0 = 0.2, that of the spoked runner of notes §4.3
    (m = 15, I_yy = 10, l = 4: √(10/15)/4 = 0.204). r_g = 0 is plain SLIP.

    Attributes:
        m: body mass [kg]. k: leg stiffness [N/m]. l0: leg rest length [m].
        g: gravitational acceleration [m/s²]. r_g: body radius of gyration about the
        hub [m] (>= 0).
    """

    m: float = 80.0
    k: float = 20_000.0
    l0: float = 1.0
    g: float = 9.81
    r_g: float = 0.2

    def __post_init__(self) -> None:
        for name in ("m", "k", "l0", "g"):
            _positive(self, name)
        _positive(self, "r_g", allow_zero=True)
        _check_ratio(self, "k/m", self.k / self.m)
        _check_ratio(self, "k l0/(m g)", self.k * self.l0 / (self.m * self.g))
        _check_ratio(self, "g l0", self.g * self.l0)
        _check_ratio(self, "m g l0", self.m * self.g * self.l0)
        _check_ratio(self, "m r_g²", self.m * self.r_g * self.r_g)
        _check_ratio(self, "r_g/l0", self.r_g / self.l0)

    @property
    def inertia(self) -> float:
        """I = m r_g² [kg m²], the body's inertia about the hub."""
        return self.m * self.r_g * self.r_g

    @property
    def omega(self) -> float:
        """Natural frequency of the leg spring sqrt(k/m) [rad/s]."""
        return math.sqrt(self.k / self.m)

    @property
    def relative_stiffness(self) -> float:
        """k l0 / (m g) [-] (Blickhan; Seyfarth et al. 2002)."""
        return self.k * self.l0 / (self.m * self.g)

    @property
    def impact_mass(self) -> float:
        """μ_I = m l0² I / (m l0² + I) [kg m²]: the touchdown loses ½ μ_I (v_θ/l0 − ω)²."""
        ml2 = self.m * self.l0 * self.l0
        return ml2 * self.inertia / (ml2 + self.inertia)


# --- compiled kernels: stance -------------------------------------------------------------
@njit(cache=True, inline="always")
def _accel(x, y, vx, vy, w2, l0, g, rg2):
    """Hub acceleration relative to the foot (module docstring)."""
    r2 = x * x + y * y
    s = w2 * (l0 / math.sqrt(r2) - 1.0)
    q = rg2 * (2.0 * (x * vx + y * vy) * (y * vx - x * vy) - g * x * r2) / (r2 * r2 * (r2 + rg2))
    return s * x + q * y, s * y - g - q * x


@njit(cache=True)
def gbs_step(x, y, vx, vy, h, w2, l0, g, rg2, inv_l0, inv_v, table):
    """One Gragg–Bulirsch–Stoer step of length h [s] from (x, y, vx, vy).

    Returns the order-12 extrapolation and ``err``, the largest difference between the
    last two diagonal entries of the tableau, in units of l0 (positions) and of
    1/inv_v (velocities)."""
    ax0, ay0 = _accel(x, y, vx, vy, w2, l0, g, rg2)
    for j in range(N_STAGES):
        n = STEP_SEQUENCE[j]
        hs = h / n
        px, py, pvx, pvy = x, y, vx, vy
        cx = x + hs * vx
        cy = y + hs * vy
        cvx = vx + hs * ax0
        cvy = vy + hs * ay0
        for _ in range(n - 1):
            ax, ay = _accel(cx, cy, cvx, cvy, w2, l0, g, rg2)
            nx = px + 2.0 * hs * cvx
            ny = py + 2.0 * hs * cvy
            nvx = pvx + 2.0 * hs * ax
            nvy = pvy + 2.0 * hs * ay
            px, py, pvx, pvy = cx, cy, cvx, cvy
            cx, cy, cvx, cvy = nx, ny, nvx, nvy
        table[j, 0, 0] = cx
        table[j, 0, 1] = cy
        table[j, 0, 2] = cvx
        table[j, 0, 3] = cvy
        for kk in range(1, j + 1):
            c = NEVILLE[j, kk]
            for i in range(4):
                table[j, kk, i] = table[j, kk - 1, i] + (table[j, kk - 1, i]
                                                         - table[j - 1, kk - 1, i]) * c
    last = N_STAGES - 1
    err = 0.0
    for i in range(4):
        scale = inv_l0 if i < 2 else inv_v
        e = abs(table[last, last, i] - table[last, last - 1, i]) * scale
        if not (e <= err):  # NaN-propagating max
            err = e
    return GBSResult(table[last, last, 0], table[last, last, 1], table[last, last, 2],
                     table[last, last, 3], err)


@njit(cache=True)
def _events(x, y, vx, vy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, gv, dv):
    """Event functions (positive while the stance goes on) and their time derivatives.

    Slots: EV_FELL, EV_COLLAPSE, EV_REVERSED, one per other spoke (its tip's height
    above the ground, y − l0 sin(θ − a_i), for a spoke a_i ahead of the stance spoke
    in the sense of θ, given by cos a_i, sin a_i), and liftoff l0² − l² last."""
    ax, ay = _accel(x, y, vx, vy, w2, l0, g, rg2)
    r2 = x * x + y * y
    rv = x * vx + y * vy
    gv[EV_FELL] = y
    dv[EV_FELL] = vy
    lc = COLLAPSE_FRACTION * l0
    gv[EV_COLLAPSE] = r2 - lc * lc
    dv[EV_COLLAPSE] = 2.0 * rv
    gv[EV_REVERSED] = w_vx * vx + w_spin * (y * vx - x * vy)
    dv[EV_REVERSED] = w_vx * ax + w_spin * (y * ax - x * ay)
    n_sp = sp_cos.shape[0]
    if n_sp:
        l = math.sqrt(r2)
        ldot = rv / l
        for i in range(n_sp):
            # sin(θ − a) = sin θ cos a − cos θ sin a, with sin θ = y/l, cos θ = −x/l
            u = y * sp_cos[i] + x * sp_sin[i]
            du = vy * sp_cos[i] + vx * sp_sin[i]
            gv[EV_SPOKES + i] = y - l0 * u / l
            dv[EV_SPOKES + i] = vy - l0 * (du / l - u * ldot / r2)
    last = EV_SPOKES + n_sp
    gv[last] = l0 * l0 - r2
    dv[last] = -2.0 * rv


@njit(cache=True, inline="always")
def _hermite(s, g0, d0, g1, d1):
    """Cubic Hermite interpolant on [0, 1] (d0, d1: slopes times the step) and its slope."""
    s2 = s * s
    s3 = s2 * s
    p = ((2 * s3 - 3 * s2 + 1) * g0 + (s3 - 2 * s2 + s) * d0
         + (-2 * s3 + 3 * s2) * g1 + (s3 - s2) * d1)
    dp = ((6 * s2 - 6 * s) * g0 + (3 * s2 - 4 * s + 1) * d0
          + (-6 * s2 + 6 * s) * g1 + (3 * s2 - 2 * s) * d1)
    return p, dp


@njit(cache=True)
def _dip(g0, d0, g1, d1):
    """Where the Hermite interpolant of a function positive at both ends of a step
    dips to its lowest interior value: (s in (0, 1), value), or (-1, 0) if it has no
    interior minimum below zero."""
    a = 6 * g0 + 3 * d0 - 6 * g1 + 3 * d1
    b = -6 * g0 - 4 * d0 + 6 * g1 - 2 * d1
    c = d0
    best_s = -1.0
    best_p = 0.0
    # roots of a s^2 + b s + c (the interpolant's slope)
    if a == 0.0:
        cands = (-c / b if b != 0.0 else -1.0, -1.0)
    else:
        disc = b * b - 4 * a * c
        if disc < 0.0:
            return best_s, best_p
        sq = math.sqrt(disc)
        qq = -0.5 * (b + (sq if b >= 0.0 else -sq))
        r1 = qq / a
        r2 = c / qq if qq != 0.0 else -1.0
        cands = (r1, r2)
    for s in cands:
        if 0.0 < s < 1.0:
            p, _ = _hermite(s, g0, d0, g1, d1)
            if p < best_p:
                best_s = s
                best_p = p
    return best_s, best_p


@njit(cache=True)
def _first_root(g0, d0, g1, d1):
    """First guess of the root in (0, 1] of the Hermite interpolant (g0 >= 0 >= g1)."""
    s = g0 / (g0 - g1) if g0 != g1 else 1.0
    for _ in range(8):
        p, dp = _hermite(s, g0, d0, g1, d1)
        if dp == 0.0:
            break
        s_new = s - p / dp
        if not (0.0 < s_new <= 1.0):
            break
        s = s_new
    return s


@njit(cache=True)
def rk4_step(x, y, vx, vy, h, w2, l0, g, rg2):
    """One classical Runge–Kutta step of length h [s] (may be negative)."""
    a1x, a1y = _accel(x, y, vx, vy, w2, l0, g, rg2)
    h2 = 0.5 * h
    x2, y2, vx2, vy2 = x + h2 * vx, y + h2 * vy, vx + h2 * a1x, vy + h2 * a1y
    a2x, a2y = _accel(x2, y2, vx2, vy2, w2, l0, g, rg2)
    x3, y3, vx3, vy3 = x + h2 * vx2, y + h2 * vy2, vx + h2 * a2x, vy + h2 * a2y
    a3x, a3y = _accel(x3, y3, vx3, vy3, w2, l0, g, rg2)
    x4, y4, vx4, vy4 = x + h * vx3, y + h * vy3, vx + h * a3x, vy + h * a3y
    a4x, a4y = _accel(x4, y4, vx4, vy4, w2, l0, g, rg2)
    h6 = h / 6.0
    return (x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4),
            y + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4),
            vx + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
            vy + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y))


@njit(cache=True)
def short_step(x, y, vx, vy, h, w2, l0, g, rg2, rate):
    """A step of length h [s] (may be negative) with |h|·rate <= RK4_MAX_SUB·RK4_LIMIT:
    RK4 sub-steps, each with |h_sub|·rate <= RK4_LIMIT (error ~ (rate·h_sub)⁵/120 below
    round-off), instead of a full GBS step."""
    q = abs(h) * rate / RK4_LIMIT
    if not math.isfinite(q):  # a rate beyond float64: the caller sees a non-finite step
        return math.nan, math.nan, math.nan, math.nan
    n = max(1, int(math.ceil(q)))
    hs = h / n
    for _ in range(n):
        x, y, vx, vy = rk4_step(x, y, vx, vy, hs, w2, l0, g, rg2)
    return x, y, vx, vy


@njit(cache=True)
def _state_at(tau, t0, x0, y0, vx0, vy0, tb, xb, yb, vxb, vyb, x, y, vx, vy, w2, l0, g, rg2,
              inv_l0, inv_v, rate, table):
    """The state at step time tau from the nearest of two known states (times t0, tb),
    by :func:`short_step` if that is close enough, else by a GBS step from the step's
    start (x, y, vx, vy) at time 0."""
    d0 = tau - t0
    db = tau - tb
    if abs(db) < abs(d0):
        d0, x0, y0, vx0, vy0 = db, xb, yb, vxb, vyb
    if abs(d0) * rate <= RK4_MAX_SUB * RK4_LIMIT:
        return short_step(x0, y0, vx0, vy0, d0, w2, l0, g, rg2, rate)
    r = gbs_step(x, y, vx, vy, tau, w2, l0, g, rg2, inv_l0, inv_v, table)
    return r.x, r.y, r.vx, r.vy


@njit(cache=True)
def _locate(k, hi, guess, hx, hy, hvx, hvy, x, y, vx, vy, w2, l0, g, rg2, inv_l0, inv_v, rate,
            w_vx, w_spin, sp_cos, sp_sin, gscale, table, gv, dv):
    """Root in (0, hi] of event k along the step from (x, y, vx, vy) at time 0: g_k > 0
    just after 0, g_k <= 0 at hi, where the state is (hx, hy, hvx, hvy).

    Safeguarded Newton with the event's own time derivative, on the integrator itself:
    each trial state comes from the nearest known state (the bracket's ends, the step's
    start) by RK4 sub-steps when it is within RK4_MAX_SUB·RK4_LIMIT of it (in units of
    1/``rate``, the fastest rate of the motion [1/s]), else by a GBS step from the
    start; bisection when Newton leaves the bracket. Stops at |g_k| <= EVENT_RTOL·gscale
    or a bracket two ulps wide. Returns (tau, state)."""
    lo = 0.0
    lx, ly, lvx, lvy = x, y, vx, vy
    tau = guess if 0.0 < guess <= hi else 0.5 * hi
    for _ in range(EVENT_MAX_ITER):
        if tau == hi:
            cx, cy, cvx, cvy = hx, hy, hvx, hvy
        else:
            cx, cy, cvx, cvy = _state_at(tau, lo, lx, ly, lvx, lvy, hi, hx, hy, hvx, hvy, x, y,
                                         vx, vy, w2, l0, g, rg2, inv_l0, inv_v, rate, table)
        _events(cx, cy, cvx, cvy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, gv, dv)
        gk = gv[k]
        if not math.isfinite(gk):
            return math.nan, cx, cy, cvx, cvy
        if abs(gk) <= EVENT_RTOL * gscale:
            return tau, cx, cy, cvx, cvy
        if gk < 0.0:
            hi = tau
            hx, hy, hvx, hvy = cx, cy, cvx, cvy
        else:
            lo = tau
            lx, ly, lvx, lvy = cx, cy, cvx, cvy
        if hi - lo <= 2.0 * np.spacing(hi):
            break
        dg = dv[k]
        t_new = tau - gk / dg if dg != 0.0 else 0.5 * (lo + hi)
        if not (lo < t_new < hi):
            t_new = 0.5 * (lo + hi)
        tau = t_new
    return hi, hx, hy, hvx, hvy


@njit(cache=True)
def _liftoff_time(x, y, vx, vy, w2, l0, g, rg2, at_touchdown):
    """Predicted time [s] to liftoff from a stance state (l < l0): the first positive root
    of the quadratic Taylor model of l0² − l²(t); inf if it has none. At the touchdown
    (``at_touchdown``) the leg is at rest length by construction, so the model's constant
    term is 0 exactly (not the round-off of l0² − x² − y²): the root is then the length of
    a grazing stance that the centrifugal term ends within its first step (and the spring
    force, 0 at rest length, is left out rather than taken from that round-off)."""
    ax, ay = _accel(x, y, vx, vy, 0.0 if at_touchdown else w2, l0, g, rg2)
    g0 = 0.0 if at_touchdown else l0 * l0 - (x * x + y * y)
    g1 = -2.0 * (x * vx + y * vy)
    g2 = -2.0 * (vx * vx + vy * vy + x * ax + y * ay)
    # g0 + g1 t + g2 t²/2 = 0, g0 > 0
    if g2 == 0.0:
        return -g0 / g1 if g1 < 0.0 else math.inf
    disc = g1 * g1 - 2.0 * g2 * g0
    if disc < 0.0:
        return math.inf
    sq = math.sqrt(disc)
    # the smallest positive root, computed without cancellation
    q = -0.5 * (g1 + (sq if g1 >= 0.0 else -sq))
    r1 = q / (0.5 * g2)
    r2 = g0 / q if q != 0.0 else math.inf
    best = math.inf
    if r1 > 0.0:
        best = r1
    if 0.0 < r2 < best:
        best = r2
    return best


@njit(cache=True)
def stance(x, y, vx, vy, w2, l0, g, rg2, h_macro, t_cap, v_scale, w_vx, w_spin, sp_cos, sp_sin):
    """Stance from touchdown (hub at l = l0 from the foot, velocity after the impact) to
    the first event: liftoff (l = l0 while extending), ``fell`` (hub at the ground, or
    l <= COLLAPSE_FRACTION l0), ``reversed`` (w_vx·vx + w_spin·l²θ̇ <= 0),
    ``double_support`` (another spoke's tip, at the angles whose cos/sin are
    ``sp_cos``/``sp_sin`` ahead of the stance spoke, at the ground) or ``no_liftoff``
    at ``t_cap`` [s]. Positions are relative to the foot. Returns a StanceResult.

    Steps are ``h_macro`` long (halved while the error estimate exceeds ERR_TOL), except
    that a step whose span holds the liftoff predicted by :func:`_liftoff_time` is
    aimed at it, and steps shorter than RK4_MAX_SUB·RK4_LIMIT/rate are RK4 sub-steps."""
    n_ev = EV_SPOKES + sp_cos.shape[0] + 1
    lo_slot = n_ev - 1
    table = np.empty((N_STAGES, N_STAGES, 4))
    buf = np.empty((7, n_ev))  # event values and rates: start, end, trial; scales
    g0, d0, g1, d1, gt, dt, scale = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6]
    inv_l0 = 1.0 / l0
    inv_v = 1.0 / v_scale
    rate = max(math.sqrt(w2), v_scale * inv_l0)  # fastest rate of the motion [1/s]
    for k in range(n_ev):
        scale[k] = l0
    scale[EV_COLLAPSE] = l0 * l0
    scale[lo_slot] = l0 * l0
    scale[EV_REVERSED] = v_scale * (w_vx + w_spin * l0)
    _events(x, y, vx, vy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, g0, d0)
    g0[lo_slot] = 0.0  # the leg is at rest length at touchdown
    t = 0.0
    h = h_macro
    refinements = 0
    for k in range(EV_SPOKES, lo_slot):
        if g0[k] <= 0.0:
            # another spoke's tip is at or under the stance ground at the touchdown (one
            # that left lower ground behind a step up): two spokes stand at once. The
            # crossing tests below only see tips coming down from above.
            return StanceResult(CODE_DOUBLE_SUPPORT, 0.0, x, y, vx, vy, refinements)
    if not (math.isfinite(rate) and math.isfinite(h_macro) and h_macro > 0.0):
        # speeds beyond float64 (an impact at an extreme spin): no step can be taken
        return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
    h_min = h_macro * 0.5 ** MAX_REFINE
    short = RK4_MAX_SUB * RK4_LIMIT / rate  # steps up to this long are RK4 sub-steps [s]
    steps = 0
    while True:
        steps += 1
        if steps > MAX_STANCE_STEPS:  # a bound on the work, whatever the inputs
            return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
        if t >= t_cap:
            return StanceResult(CODE_NO_LIFTOFF, t_cap, x, y, vx, vy, refinements)
        hh = h
        tp = _liftoff_time(x, y, vx, vy, w2, l0, g, rg2, t == 0.0)
        # a grazing stance whose whole compression is below the round-off of the liftoff
        # function l0² − l² (its peak ~ g'(0) tp/4): the root cannot be located on it, so
        # the liftoff is the Taylor model's tp (accurate to O(rate·tp) relative)
        graze = t == 0.0 and tp < hh and d0[lo_slot] * tp <= 4.0 * GRAZE_PEAK * l0 * l0
        if graze:
            hh = tp
        elif tp < hh:
            hh = max(tp, AIM_MIN * h_macro)
        capped = False
        if t + hh >= t_cap:
            hh = t_cap - t
            capped = True
        if hh <= short:
            nx, ny, nvx, nvy = short_step(x, y, vx, vy, hh, w2, l0, g, rg2, rate)
            err = 0.0
        else:
            r = gbs_step(x, y, vx, vy, hh, w2, l0, g, rg2, inv_l0, inv_v, table)
            nx, ny, nvx, nvy, err = r.x, r.y, r.vx, r.vy, r.err
        if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nvx)
                and math.isfinite(nvy) and math.isfinite(err)) or err > ERR_TOL:
            if h > h_min * 1.5:
                h *= 0.5
                refinements += 1
                continue
            return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
        _events(nx, ny, nvx, nvy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, g1, d1)
        # earliest event in (0, hh]
        best_k = -1
        best_tau = math.inf
        bx, by, bvx, bvy = nx, ny, nvx, nvy
        for k in range(n_ev):
            if k == lo_slot and graze:  # the liftoff at the step's end (see graze)
                if hh < best_tau:
                    best_tau, best_k = hh, k
                    bx, by, bvx, bvy = nx, ny, nvx, nvy
                continue
            ga, gb = g0[k], g1[k]
            da, db = d0[k] * hh, d1[k] * hh
            if k == lo_slot and 0.0 < gb <= EVENT_RTOL * scale[k] and db < 0.0:
                gb = 0.0  # within round-off of liftoff, still extending: take it here
            if gb <= 0.0:
                if k == lo_slot and ga < 0.0:
                    ga = 0.0
                guess = hh if gb == 0.0 else _first_root(max(ga, 0.0), da, gb, db) * hh
                hi = hh
                hx, hy, hvx, hvy = nx, ny, nvx, nvy
            elif ga > 0.0:
                s_m, p_m = _dip(ga, da, gb, db)
                if s_m < 0.0:
                    continue
                # the interpolant dips below zero: check the motion itself there
                tm = s_m * hh
                mx, my, mvx, mvy = _state_at(tm, 0.0, x, y, vx, vy, hh, nx, ny, nvx, nvy, x, y,
                                             vx, vy, w2, l0, g, rg2, inv_l0, inv_v, rate, table)
                _events(mx, my, mvx, mvy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, gt, dt)
                if gt[k] > 0.0:
                    continue
                hi = tm
                guess = _first_root(ga, da * s_m, gt[k], dt[k] * tm) * tm
                hx, hy, hvx, hvy = mx, my, mvx, mvy
            else:
                continue
            if hi > best_tau:
                # an earlier event was located at best_tau: this one comes first only if
                # it has crossed by then (its bracket then shrinks to (0, best_tau])
                _events(bx, by, bvx, bvy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, gt, dt)
                if gt[k] > 0.0:
                    continue
                hi = best_tau
                guess = 0.5 * best_tau
                hx, hy, hvx, hvy = bx, by, bvx, bvy
            tau, ex, ey, evx, evy = _locate(k, hi, guess, hx, hy, hvx, hvy, x, y, vx, vy, w2,
                                            l0, g, rg2, inv_l0, inv_v, rate, w_vx, w_spin,
                                            sp_cos, sp_sin, scale[k], table, gt, dt)
            if not math.isfinite(tau):
                return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
            if tau < best_tau:
                best_tau, best_k = tau, k
                bx, by, bvx, bvy = ex, ey, evx, evy
        if best_k >= 0:
            # at the event instant, an event of higher priority that is also at (or past)
            # zero, to within the round-off its root is located to, wins the tie
            _events(bx, by, bvx, bvy, w2, l0, g, rg2, w_vx, w_spin, sp_cos, sp_sin, gt, dt)
            code = CODE_OK
            for k in range(n_ev):
                if k == best_k or gt[k] <= TIE_RTOL * scale[k]:
                    if k == EV_FELL or k == EV_COLLAPSE:
                        code = CODE_FELL
                    elif k == EV_REVERSED:
                        code = CODE_REVERSED
                    elif k < lo_slot:
                        code = CODE_DOUBLE_SUPPORT
                    else:
                        code = CODE_OK
                    break
            if not (math.isfinite(bx) and math.isfinite(by) and math.isfinite(bvx)
                    and math.isfinite(bvy)):
                return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
            return StanceResult(code, t + best_tau, bx, by, bvx, bvy, refinements)
        if capped:
            return StanceResult(CODE_NO_LIFTOFF, t_cap, nx, ny, nvx, nvy, refinements)
        t += hh
        x, y, vx, vy = nx, ny, nvx, nvy
        for k in range(n_ev):
            g0[k] = g1[k]
            d0[k] = d1[k]
    return StanceResult(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)


@njit(cache=True)
def impact(x, y, vx, vy, omega, l0, rg2):
    """Touchdown impact with the hub at (x, y) = l0 (−cos θ, sin θ) from the foot,
    velocity (vx, vy) [m/s] and spin ω [rad/s] before it (module docstring).

    Returns the velocity after it, l̇ (kept), θ̇⁺ and the energy lost per unit mass
    [J/kg], ½ (μ_I/m)(v_θ/l0 − ω)²."""
    c = -x / l0  # cos θ
    s = y / l0  # sin θ
    v_th = vx * s + vy * c
    l_dot = -vx * c + vy * s
    th_dot = (l0 * v_th + rg2 * omega) / (l0 * l0 + rg2)
    v_th_new = l0 * th_dot
    mismatch = v_th / l0 - omega
    loss = 0.5 * (l0 * l0 * rg2 / (l0 * l0 + rg2)) * mismatch * mismatch
    return Impact(-l_dot * c + v_th_new * s, l_dot * s + v_th_new * c, l_dot, th_dot, loss)


@njit(cache=True)
def stance_energy(x, y, vx, vy, w2, l0, g, rg2):
    """Stance energy per unit mass [J/kg]: ½|v|² + ½ r_g² θ̇² + ½ (k κ/m)(l − l0)² + g y,
    θ̇ = (y vx − x vy)/l² (the locked body turns with the leg)."""
    r2 = x * x + y * y
    spin = (y * vx - x * vy) / r2
    dl = math.sqrt(r2) - l0
    return 0.5 * (vx * vx + vy * vy + rg2 * spin * spin + w2 * dl * dl) + g * y


@njit(cache=True)
def project_energy(x, y, vx, vy, e_target, w2, l0, g, rg2):
    """Scale the hub velocity (and with it the locked spin) so that the stance energy is
    ``e_target`` [J/kg]: the projection onto the invariant energy level (Hairer, Lubich &
    Wanner, *Geometric Numerical Integration*, §IV.4). Returns (vx, vy, error): the
    energy error before the projection relative to max(|e_target|, g l0), which
    measures the integration error.

    The projection is applied when it changes the speed by at most ENERGY_CHECK
    (relative). A liftoff whose kinetic energy is a tiny part of the total (a nearly
    vertical bounce that barely leaves the ground) can have a round-off-sized energy
    error that only a large relative change of its small velocity would remove; its
    integrated velocity is kept as it is."""
    r2 = x * x + y * y
    spin = (y * vx - x * vy) / r2
    kin = 0.5 * (vx * vx + vy * vy + rg2 * spin * spin)
    dl = math.sqrt(r2) - l0
    pot = 0.5 * w2 * dl * dl + g * y
    err = abs(kin + pot - e_target) / max(abs(e_target), g * l0)
    if kin > 0.0 and e_target - pot > 0.0:
        sc = math.sqrt((e_target - pot) / kin)
        if abs(sc - 1.0) <= ENERGY_CHECK:
            return vx * sc, vy * sc, err
    return vx, vy, err


@njit(cache=True)
def stance_step(w2, l0, g, speed, stiff_reference):
    """Macro step [s] from every time scale of a stance (module docstring)."""
    half_period = math.pi / math.sqrt(w2)
    rel = w2 * l0 / g
    softness = max(1.0, math.sqrt(stiff_reference / rel))
    h = half_period / (STEPS_PER_HALF_PERIOD * softness)
    if speed > 0.0:
        h = min(h, l0 / (SWEEP_STEPS * speed))
    return min(h, math.sqrt(l0 / g) / GRAVITY_STEPS)


_NO_SPOKES = np.empty(0)


@njit(cache=True)
def apex_stride(y_apex, vx_apex, omega, beta, ground, w2, l0, g, rg2, t_cap):
    """Flywheel SLIP, apex → apex. Returns an ApexStride (positions relative to the foot;
    NaN where unknown)."""
    nan = math.nan
    if not (math.isfinite(y_apex) and math.isfinite(vx_apex) and math.isfinite(omega)):
        return ApexStride(BAD_STATE, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                          nan, nan, nan, nan, nan, 0, nan)
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return ApexStride(BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                          nan, nan, nan, nan, nan, 0, nan)
    if not math.isfinite(ground):
        return ApexStride(BAD_GROUND, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                          nan, nan, nan, nan, nan, 0, nan)
    sb = math.sin(beta)
    cb = math.cos(beta)
    drop = y_apex - ground - l0 * sb  # fall from the apex to touchdown height [m]
    if drop < 0.0:
        return ApexStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                          nan, nan, nan, nan, nan, nan, 0, nan)
    t_fall = math.sqrt(2.0 * drop / g)
    vy_td = -g * t_fall
    x_td = -l0 * cb
    y_td = l0 * sb
    imp = impact(x_td, y_td, vx_apex, vy_td, omega, l0, rg2)
    if imp.l_dot >= 0.0:  # the hub does not approach the foot: the leg cannot load
        return ApexStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, t_fall, nan, vy_td, nan,
                          imp.l_dot, imp.theta_dot, imp.loss, nan, nan, nan, nan, 0, nan)
    if imp.vx <= 0.0:  # reversed at the touchdown instant
        return ApexStride(CODE_REVERSED, nan, nan, nan, 0.0, nan, t_fall, nan, vy_td, omega,
                          imp.l_dot, imp.theta_dot, imp.loss, x_td, y_td, imp.vx, imp.vy, 0, nan)
    speed = math.sqrt(imp.vx * imp.vx + imp.vy * imp.vy)
    if not (math.isfinite(speed) and math.isfinite(imp.loss)):
        # the impact's velocity or energy loss overflows float64 (an extreme spin)
        return ApexStride(CODE_INTEGRATION_FAILED, nan, nan, nan, 0.0, nan, t_fall, nan, vy_td,
                          omega, imp.l_dot, imp.theta_dot, imp.loss, x_td, y_td, imp.vx,
                          imp.vy, 0, nan)
    h = stance_step(w2, l0, g, speed, STIFF_REFERENCE)
    v_scale = max(speed, math.sqrt(g * l0))
    st = stance(x_td, y_td, imp.vx, imp.vy, w2, l0, g, rg2, h, t_cap, v_scale, 1.0, 0.0,
                _NO_SPOKES, _NO_SPOKES)
    if st.code != CODE_OK:
        return ApexStride(st.code, nan, nan, nan, st.t, nan, t_fall, nan, vy_td, omega,
                          imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                          st.refinements, nan)
    e_td = stance_energy(x_td, y_td, imp.vx, imp.vy, w2, l0, g, rg2)
    vx_lo, vy_lo, corr = project_energy(st.x, st.y, st.vx, st.vy, e_td, w2, l0, g, rg2)
    if not corr <= ENERGY_CHECK:
        return ApexStride(CODE_INTEGRATION_FAILED, nan, nan, nan, st.t, nan, t_fall, nan, vy_td,
                          omega, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                          st.refinements, nan)
    st = StanceResult(st.code, st.t, st.x, st.y, vx_lo, vy_lo, st.refinements)
    r2 = st.x * st.x + st.y * st.y
    omega_lo = (st.y * st.vx - st.x * st.vy) / r2
    if st.vy <= 0.0:
        return ApexStride(CODE_NO_FLIGHT, nan, nan, nan, st.t, nan, t_fall, nan, vy_td, omega,
                          imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                          st.refinements, nan)
    t_rise = st.vy / g
    y_next = st.y + 0.5 * st.vy * t_rise
    length = vx_apex * t_fall + (st.x - x_td) + st.vx * t_rise
    e_next = 0.5 * (st.vx * st.vx + rg2 * omega_lo * omega_lo) + g * y_next  # per unit mass
    if not (math.isfinite(y_next) and math.isfinite(length) and math.isfinite(omega_lo)):
        return ApexStride(CODE_INTEGRATION_FAILED, nan, nan, nan, st.t, nan, t_fall, nan, vy_td,
                          omega, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                          st.refinements, nan)
    return ApexStride(CODE_OK, y_next, st.vx, omega_lo, st.t, t_fall + t_rise, t_fall, length,
                      vy_td, omega, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx,
                      st.vy, st.refinements, e_next)


_REAL = types.float64
_VECTOR = types.float64[::1]  # C-contiguous: an exact match is the dispatcher's fast path


@njit((_VECTOR, _VECTOR, _REAL, _REAL, _REAL, _REAL, _REAL, _REAL, _VECTOR), cache=True)
def apex_stride_arrays(state, action, ground, w2, l0, g, rg2, t_cap, out):
    """:func:`apex_stride` for a float64 state (y, vx, ω) and action (β,) array, writing
    the next state (y, vx, ω) into ``out`` (3,) (NaN on failure) and handing back the
    plain tuple of the ApexStride fields (boxing the namedtuple costs more): the fast
    path of ``FlywheelSLIP.stride``. The explicit signature compiles no other versions:
    any other argument type is a TypeError (the caller then converts and checks)."""
    if state.size != 3 or action.size != 1 or out.size != 3:
        nan = math.nan
        return ApexStride(BAD_SHAPE, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                          nan, nan, nan, nan, nan, 0, nan)[:]
    r = apex_stride(state[0], state[1], state[2], action[0], ground, w2, l0, g, rg2, t_cap)
    out[0] = r.y
    out[1] = r.vx
    out[2] = r.omega
    return r[:]


@njit(cache=True)
def apex_stride_values(y_apex, vx_apex, omega, beta, ground, w2, l0, g, rg2, t_cap):
    """:func:`apex_stride` handing back the plain tuple of its fields (rebuilt as the
    ApexStride by the caller): the path of converted (non-float64-array) inputs."""
    return apex_stride(y_apex, vx_apex, omega, beta, ground, w2, l0, g, rg2, t_cap)[:]


@njit(cache=True)
def _apex_row(i, states, betas, grounds, w2, l0, g, rg2, t_cap, out_state, out_code,
              out_t_stance, out_t_flight, out_length, out_loss, out_energy):
    """Row i of a batch: :func:`apex_stride` written into the output arrays."""
    r = apex_stride(states[i, 0], states[i, 1], states[i, 2], betas[i], grounds[i], w2, l0, g,
                    rg2, t_cap)
    out_code[i] = r.code
    out_state[i, 0] = r.y
    out_state[i, 1] = r.vx
    out_state[i, 2] = r.omega
    out_t_stance[i] = r.t_stance
    out_t_flight[i] = r.t_flight
    out_length[i] = r.stride_length
    out_loss[i] = r.loss
    out_energy[i] = r.energy


@njit(cache=True, parallel=True)
def apex_stride_batch(states, betas, grounds, w2, l0, g, rg2, t_cap, out_state, out_code,
                      out_t_stance, out_t_flight, out_length, out_loss, out_energy):
    """Rows of :func:`apex_stride` in parallel (prange); the same arithmetic per row."""
    for i in prange(states.shape[0]):
        _apex_row(i, states, betas, grounds, w2, l0, g, rg2, t_cap, out_state, out_code,
                  out_t_stance, out_t_flight, out_length, out_loss, out_energy)


@njit(cache=True)
def apex_stride_rows(states, betas, grounds, w2, l0, g, rg2, t_cap, out_state, out_code,
                     out_t_stance, out_t_flight, out_length, out_loss, out_energy):
    """Rows of :func:`apex_stride` one after the other (small batches: no thread start)."""
    for i in range(states.shape[0]):
        _apex_row(i, states, betas, grounds, w2, l0, g, rg2, t_cap, out_state, out_code,
                  out_t_stance, out_t_flight, out_length, out_loss, out_energy)


@njit(cache=True)
def stance_samples(x, y, vx, vy, t_stance, n, w2, l0, g, rg2):
    """Dense stance samples (x, y, vx, vy relative to the foot) at n+1 equal times."""
    table = np.empty((N_STAGES, N_STAGES, 4))
    out = np.empty((n + 1, 4))
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = x, y, vx, vy
    h = t_stance / n
    for i in range(n):
        r = gbs_step(x, y, vx, vy, h, w2, l0, g, rg2, 1.0 / l0, 1.0, table)
        x, y, vx, vy = r.x, r.y, r.vx, r.vy
        out[i + 1, 0], out[i + 1, 1], out[i + 1, 2], out[i + 1, 3] = x, y, vx, vy
    return out


# --- Python side --------------------------------------------------------------------------
REC_NAMES = ("x", "y", "vx", "vy", "phi", "omega")  #: record=True columns (hub, body angle, spin)
_F64 = np.dtype(np.float64)
_SHAPE_1 = (1,)
_SHAPE_3 = (3,)
_new_tuple = tuple.__new__  # a kernel result namedtuple from its plain tuple, no copy
_empty = np.empty


def ground_height(ground: Any) -> float:
    """``ground`` [m] as a float, or ValueError (bools and strings rejected)."""
    if type(ground) is float:
        return ground
    return real_scalar(ground, "ground (height of the next stance's ground [m])")


def flight_samples(t0: float, t1: float, x: float, y: float, vx: float, vy: float, phi: float,
                   omega: float, g: float, n: int = RECORD_SAMPLES) -> np.ndarray:
    """Ballistic samples over [t0, t1] from the hub state at t0 (world frame); columns
    :data:`REC_NAMES`."""
    t = np.linspace(t0, t1, n) if t1 > t0 else np.array([t0])
    tau = t - t0
    return np.column_stack([x + vx * tau, y + vy * tau - 0.5 * g * tau**2,
                            np.full_like(tau, vx), vy - g * tau, phi + omega * tau,
                            np.full_like(tau, omega)])


def stance_trajectory(x_foot: float, y_foot: float, td: tuple[float, float, float, float],
                      t_stance: float, w2: float, l0: float, g: float, rg2: float,
                      phi_offset: float = 0.0) -> np.ndarray:
    """Stance samples in the world frame, columns :data:`REC_NAMES`; the body angle is
    the leg angle θ plus ``phi_offset`` (the stance spoke's angle from the body's)."""
    st = stance_samples(*td, t_stance, RECORD_SAMPLES, w2, l0, g, rg2)
    x, y, vx, vy = st[:, 0], st[:, 1], st[:, 2], st[:, 3]
    theta = np.arctan2(y, -x)
    spin = (y * vx - x * vy) / (x * x + y * y)
    return np.column_stack([x + x_foot, y + y_foot, vx, vy, theta + phi_offset, spin])


class FlywheelSLIP:
    """Flywheel SLIP on the apex section (module docstring; docs/models.md, "Spoked runner").

    State ``(y, vx, omega)``: apex height above the last stance's ground [m], forward
    speed [m/s] and body spin [rad/s] (positive rolling forward, the sense of θ).
    Action ``(beta,)``: the touchdown angle from the ground [rad], foot ahead of the hub
    for β < π/2 (vibly's ``angle_of_attack`` = π/2 − β).

    ``stride(state, action, ground=h)`` runs apex → touchdown (impact) → stance →
    liftoff → apex, landing on ground ``h`` [m] above the last one; the new apex height
    is measured from the new ground. ``Stride.info``: ``stride_length`` [m], ``energy``
    [J] of the new apex (from the new ground; NaN on a failure), ``impact_loss`` [J]
    (½ μ_I (v_θ/l0 − ω)²), ``t_fall`` [s] (apex to touchdown), ``liftoff`` (x, y, vx,
    vy of the hub relative to the foot [m, m/s]) and ``result``, the kernel's named
    result :data:`ApexStride` with everything else by name (``vy_td`` [m/s], the
    vertical hub velocity just before touchdown; ``l_dot_td`` [m/s], ``theta_dot_td``
    [rad/s] just after the impact; ``refinements``, the step halvings the error
    estimate asked for; per unit mass: ``loss`` [J/kg]).

    Energy. E = ½ m vx² + m g y + ½ I ω² is kept by flight and stance and loses the
    impact loss at touchdown, which is zero when the spin matches the rolling rate and
    quadratic in the mismatch. Every periodic gait therefore has matched spin and keeps
    E exactly, and near one the loss is second order: ∇E is a left eigenvector of the
    return map with multiplier 1 at every fixed point, the *family multiplier* of the
    one-parameter family (over E) of matched gaits. ``conserves_energy`` is True in
    this sense (the analysis labels that multiplier trivial and searches gaits on a
    level set E(x) = E); a single stride far from a gait does lose energy.
    """

    state_names = ("y", "vx", "omega")
    action_names = ("beta",)
    conserves_energy = True
    params_type = FlywheelSLIPParams

    def __init__(self, params: FlywheelSLIPParams | None = None,
                 stance_time_cap: float | None = None) -> None:
        """``stance_time_cap`` [s]: a stance still running after it is ``no_liftoff``
        (default STANCE_CAP_HALF_PERIODS half periods of the leg spring)."""
        if params is None:
            params = FlywheelSLIPParams()
        if not isinstance(params, self.params_type):
            raise ValueError(f"params must be a {self.params_type.__name__}, "
                             f"got {type(params).__name__}")
        self.params = params
        self._w2 = params.k / params.m
        self._l0 = params.l0
        self._g = params.g
        self._rg2 = params.r_g * params.r_g
        self._m = params.m
        half_period = math.pi / params.omega
        if stance_time_cap is None:
            cap = STANCE_CAP_HALF_PERIODS * half_period
        else:
            cap = real_scalar(stance_time_cap, "stance_time_cap [s]")
            if cap <= 0.0:
                raise ValueError(f"stance_time_cap must be a finite time > 0 s, got {cap!r}")
        self._t_cap = float(cap)
        self._custom_cap = stance_time_cap is not None
        self._nominal: tuple[np.ndarray, np.ndarray] | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {"params": self.params,
                "stance_time_cap": self._t_cap if self._custom_cap else None}

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__init__(d["params"], d["stance_time_cap"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    # --- inputs ---------------------------------------------------------------------------
    def _state(self, state: Any) -> np.ndarray:
        if type(state) is np.ndarray and state.shape == (3,) and state.dtype == np.float64:
            return state
        return real_array(state, "state", (3,), self.state_names)

    def _beta(self, action: Any) -> float:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype == np.float64:
            beta = float(action[0])
        else:
            beta = float(real_array(action, "action", (1,), self.action_names)[0])
        return beta

    def _raise(self, code: int, state: np.ndarray, beta: float, ground: float) -> None:
        if code == BAD_STATE:
            raise ValueError(f"state (y, vx, omega) must be finite, got {state.tolist()}")
        if code == BAD_ACTION:
            raise ValueError(f"beta (touchdown angle from the ground) must be finite and in "
                             f"(0, pi) rad, got {beta!r}")
        if code == BAD_GROUND:
            raise ValueError(f"ground must be a finite height [m], got {ground!r}")
        raise AssertionError(f"kernel input code {code} without a bad input")

    # --- the stride -----------------------------------------------------------------------
    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One apex-to-apex stride. Failures are data (``Stride.failure``).

        Fast path: float64 arrays and a float ground go straight to the compiled kernel
        (which checks finiteness, shapes and the range of beta); anything else is
        converted and checked first (:func:`~slip_envs.models.base.real_array`), as in
        ``SLIP.stride``."""
        if type(ground) is not float:
            ground = ground_height(ground)
        new_state = _empty(3)
        try:
            fields = apex_stride_arrays(state, action, ground, self._w2, self._l0, self._g,
                                        self._rg2, self._t_cap, new_state)
        except TypeError:  # not float64 arrays: convert (ints) or reject (bool, str, ...)
            fields = self._converted(state, action, ground)
            new_state[0] = fields[1]
            new_state[1] = fields[2]
            new_state[2] = fields[3]
        # the ApexStride fields by name, unpacked in the namedtuple's order (cheaper than
        # reading the attributes of the rebuilt namedtuple)
        (code, _y, _vx, _om, t_stance, t_flight, t_fall, stride_length, _vy_td, _om_td,
         _l_dot_td, _th_dot_td, loss, x_lo, y_lo, vx_lo, vy_lo, _refinements,
         energy) = fields
        r = _new_tuple(ApexStride, fields)
        m = self._m
        energy_j = m * energy
        loss_j = m * loss
        info = {"stride_length": stride_length, "energy": energy_j,
                "impact_loss": loss_j, "t_fall": t_fall,
                "liftoff": (x_lo, y_lo, vx_lo, vy_lo), "result": r}
        if code:
            if code < 0:
                self._bad_input(code, state, action, ground)
            return Stride(np.full(3, math.nan), FAILURE_CODES[code], t_stance, math.nan,
                          info)
        if not (abs(energy_j) < math.inf and loss_j < math.inf):
            # finite per unit mass (the kernel's units) but not in joules: a number
            # became infinite, so the stride fails (docs/models.md, failure names)
            return Stride(np.full(3, math.nan), "integration_failed", t_stance, math.nan,
                          info)
        traj = None
        if record:
            traj = self._trajectory(self._state(state), self._beta(action), ground, r)
        return Stride(new_state, None, t_stance, t_flight, info, traj)

    def _converted(self, state: Any, action: Any, ground: float) -> tuple:
        y, vx, om = real_array(state, "state", _SHAPE_3, self.state_names).tolist()
        beta = self._beta(action)
        return apex_stride_values(y, vx, om, beta, ground, self._w2, self._l0, self._g,
                                  self._rg2, self._t_cap)

    def _bad_input(self, code: int, state: Any, action: Any, ground: float) -> None:
        """Raise the ValueError that names the bad input of a kernel code < 0."""
        s = self._state(state)  # wrong shapes, dtypes and non-finite entries raise here
        beta = self._beta(action)
        self._raise(code, s, beta, ground)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled call (numba prange threads from PARALLEL_MIN_ROWS rows
        on); row i equals ``stride(states[i], actions[i], ground=grounds[i])`` bit for
        bit. ``info``: ``stride_length`` [m], ``impact_loss`` [J], ``energy`` [J] (NaN
        where a stride failed). Invalid rows raise ValueError naming the row."""
        S = real_array(states, "states", (-1, 3), self.state_names)
        A = real_array(actions, "actions", (S.shape[0], 1), self.action_names)
        G = (np.zeros(S.shape[0]) if grounds is None
             else real_array(grounds, "grounds", (S.shape[0],)))
        bad = ~((A[:, 0] > 0.0) & (A[:, 0] < math.pi))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"actions row {i}: beta must be in (0, pi) rad, got {A[i, 0]!r}")
        n = S.shape[0]
        out = np.empty((n, 3))
        code = np.empty(n, dtype=np.int64)
        t_st, t_fl, length, loss, energy = (np.empty(n) for _ in range(5))
        kernel = apex_stride_batch if n >= PARALLEL_MIN_ROWS else apex_stride_rows
        kernel(S, np.ascontiguousarray(A[:, 0]), G, self._w2, self._l0, self._g, self._rg2,
               self._t_cap, out, code, t_st, t_fl, length, loss, energy)
        m = self._m
        with np.errstate(over="ignore", invalid="ignore"):
            loss_j = m * loss
            energy_j = m * energy
        fail_overflowed_rows(code, out, t_fl, energy_j, loss_j)
        return StrideBatch(out, code, t_st, t_fl,
                           {"stride_length": length, "impact_loss": loss_j,
                            "energy": energy_j})

    # --- energy ---------------------------------------------------------------------------
    def energy(self, state: Any) -> float:
        """E = ½ m vx² + m g y + ½ I ω² [J] of an apex state (from its ground)."""
        y, vx, om = self._state(state).tolist()
        p = self.params
        return p.m * (0.5 * vx * vx + p.g * y + 0.5 * self._rg2 * om * om)

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(y, vx, ω) = (m g, m vx, I ω) [J/m, J s/m, J s]."""
        y, vx, om = self._state(state).tolist()
        p = self.params
        return np.array([p.m * p.g, p.m * vx, p.m * self._rg2 * om])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with coordinate ``index`` (0: y, 1: vx, 2: ω) set so that its energy is
        ``energy`` [J]; vx and ω keep their sign (ValueError if no real value does it)."""
        x = self._state(state).copy()
        E = real_scalar(energy, "energy [J]")
        p = self.params
        i = int(index)
        rest = E / p.m - (0.5 * x[1] ** 2 + p.g * x[0] + 0.5 * self._rg2 * x[2] ** 2)
        if i == 0:
            x[0] += rest / p.g
            return x
        if i == 1:
            ke = rest + 0.5 * x[1] ** 2
            if ke < 0.0:
                raise ValueError(f"energy {E} J is too low for the apex height and spin of "
                                 f"{x.tolist()}")
            x[1] = math.copysign(math.sqrt(2.0 * ke), x[1] if x[1] != 0.0 else 1.0)
            return x
        if i == 2:
            if self._rg2 == 0.0:
                raise ValueError("with r_g = 0 the spin carries no energy: eliminate y or vx")
            ke = rest + 0.5 * self._rg2 * x[2] ** 2
            if ke < 0.0:
                raise ValueError(f"energy {E} J is too low for the apex of {x.tolist()}")
            x[2] = math.copysign(math.sqrt(2.0 * ke / self._rg2), x[2] if x[2] != 0.0 else 1.0)
            return x
        raise ValueError(f"index must be 0 (y), 1 (vx) or 2 (omega), got {index!r}")

    def matched_spin(self, state: Any, beta: float) -> float:
        """The spin ω [rad/s] that makes the touchdown from apex (y, vx) at β lossless:
        v_θ/l0 at touchdown (NaN if the apex is below l0 sin β)."""
        y, vx, _ = self._state(state).tolist()
        p = self.params
        drop = y - p.l0 * math.sin(beta)
        if drop < 0.0:
            return math.nan
        vy = -math.sqrt(2.0 * p.g * drop)
        return (vx * math.sin(beta) + vy * math.cos(beta)) / p.l0

    def matched_state(self, y: float, energy: float, beta: float) -> np.ndarray:
        """The apex state (y, vx, ω) at height y [m] with energy ``energy`` [J] whose spin
        matches the touchdown at β [rad] (no impact loss); ValueError if none exists."""
        p = self.params
        y = real_scalar(y, "y [m]")
        drop = y - p.l0 * math.sin(beta)
        if drop < 0.0:
            raise ValueError(f"apex height {y} m is below the touchdown height "
                             f"{p.l0 * math.sin(beta)} m")
        w = -math.sqrt(2.0 * p.g * drop) * math.cos(beta)  # v_θ = vx sin β + w
        sb = math.sin(beta)
        rho = self._rg2 / (p.l0 * p.l0)
        # E/m = vx²/2 + g y + ρ (vx sin β + w)²/2, a quadratic in vx
        a = 0.5 * (1.0 + rho * sb * sb)
        b = rho * sb * w
        c = 0.5 * rho * w * w + p.g * y - energy / p.m
        disc = b * b - 4 * a * c
        if disc < 0.0:
            raise ValueError(f"energy {energy} J is too low for an apex at {y} m")
        vx = (-b + math.sqrt(disc)) / (2 * a)
        if vx <= 0.0:
            raise ValueError(f"energy {energy} J gives no forward apex speed at {y} m")
        return np.array([y, vx, (vx * sb + w) / p.l0])

    # --- nominal gait ---------------------------------------------------------------------
    #: reference gait: β = 68° at the energy of a 1 m apex at 5 m/s without spin
    NOMINAL_BETA = math.radians(68.0)
    NOMINAL_APEX = (1.0, 5.0)  #: (y [m], vx [m/s]) that defines the nominal energy

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The periodic (matched, symmetric) gait at β = 68° with the energy of a 1 m apex
        at 5 m/s (spin 0): found by a secant search on the apex height along the matched
        states of that energy; state (y, vx, ω), action (β,). Raises ValueError if these
        parameters have no such gait."""
        if self._nominal is None:
            p = self.params
            y0, v0 = self.NOMINAL_APEX
            E = p.m * p.g * y0 + 0.5 * p.m * v0 * v0
            beta = self.NOMINAL_BETA
            x = self._periodic_on_matched(E, beta, 0.94 * p.l0)
            self._nominal = (x, np.array([beta]))
        return self._nominal[0].copy(), self._nominal[1].copy()

    def _periodic_on_matched(self, energy: float, beta: float, y_guess: float) -> np.ndarray:
        """Secant on r(y) = P(x(y))_y − y along the matched states x(y) of one energy."""
        act = np.array([beta])

        def res(y):
            x = self.matched_state(y, energy, beta)
            s = self.stride(x, act)
            if s.failure is not None:
                raise ValueError(f"stride failed ({s.failure}) at apex {x.tolist()}")
            return s.state[0] - y, x

        ya, yb = y_guess, y_guess + 1e-3 * self.params.l0
        ra, _ = res(ya)
        rb, xb = res(yb)
        for _ in range(40):
            if rb == ra:
                break
            yc = yb - rb * (yb - ya) / (rb - ra)
            ya, ra = yb, rb
            yb = yc
            rb, xb = res(yb)
            if abs(rb) <= 1e-13 * self.params.l0:
                return xb
        if abs(rb) <= 1e-10 * self.params.l0:
            return xb
        raise ValueError(f"no periodic gait found near apex height {y_guess} m "
                         f"(residual {rb} m)")

    # --- recording ------------------------------------------------------------------------
    def _trajectory(self, s: np.ndarray, beta: float, ground: float, r: Any) -> Trajectory:
        p = self.params
        g = p.g
        cb, sb = math.cos(beta), math.sin(beta)
        x_foot = s[1] * r.t_fall + p.l0 * cb
        t_td = r.t_fall
        t_lo = t_td + r.t_stance
        phi_td = beta  # the body turns with the leg from touchdown on
        before = flight_samples(0.0, t_td, 0.0, s[0], s[1], 0.0, phi_td - s[2] * t_td, s[2], g)
        imp = impact(-p.l0 * cb, p.l0 * sb, s[1], r.vy_td, s[2], p.l0, self._rg2)
        stance_q = stance_trajectory(x_foot, ground, (-p.l0 * cb, p.l0 * sb, imp.vx, imp.vy),
                                     r.t_stance, self._w2, p.l0, g, self._rg2)
        theta_lo = math.atan2(r.y_lo, -r.x_lo)
        after = flight_samples(t_lo, r.t_flight + r.t_stance, x_foot + r.x_lo, ground + r.y_lo,
                               r.vx_lo, r.vy_lo, theta_lo, r.omega, g)
        t = np.concatenate([np.linspace(0.0, t_td, len(before)),
                            np.linspace(t_td, t_lo, len(stance_q)),
                            np.linspace(t_lo, r.t_flight + r.t_stance, len(after))])
        phase = np.concatenate([np.zeros(len(before)), np.ones(len(stance_q)),
                                np.zeros(len(after))])
        traj = Trajectory(t=t, q=np.vstack([before, stance_q, after]), names=REC_NAMES,
                          phase=phase, foot=(float(x_foot), float(ground)),
                          events={"touchdown": float(t_td), "liftoff": float(t_lo)})
        traj.ground = float(ground)
        return traj
