"""SLIP: the spring-loaded inverted pendulum (docs/models.md, "SLIP"; notes §3.1).

A point mass m on a massless spring leg of stiffness k and rest length l0. In flight
the mass is ballistic. Touchdown happens when the hip height above the ground equals
l0·sin β while descending, β being the touchdown angle *from the ground* with the foot
ahead of the hip (β = π/2 is a vertical leg). Peers that measure from the vertical
(e.g. the vibly library's ``angle_of_attack``) use π/2 − β. Liftoff happens when the
leg is back at rest length while extending.

Stance is integrated in Cartesian coordinates relative to the foot (equivalent to the
polar equations of notes §3.1, l̈ = lθ̇² − (k/m)(l − l0) − g sin θ and
θ̈ = −(g cos θ + 2 l̇ θ̇)/l, without their trigonometry):

    r̈ = (k/m)(l0/|r| − 1) r − g ŷ,      r = (x, y) of the mass relative to the foot.

Flight is exact (closed form).

Sections:
- :class:`SLIP`, the apex section: state (y, vx), the apex height above the ground of
  the last stance [m] and the forward speed [m/s]. Energy ½ m vx² + m g y is conserved,
  so the 2-D apex map has a trivial multiplier 1.
- :class:`SLIPTouchdown`, the touchdown section (the source code's choice): state δ,
  the angle of the velocity below the horizontal at touchdown [rad], at a given
  touchdown speed v [m/s].

Outcomes (the failure vocabulary of ``slip_envs.models.base``; the first event in time
decides, exact ties in the order fell, reversed, liftoff):
- ``no_touchdown``: the apex is below ground + l0 sin β (the foot would start below the
  ground), or on the touchdown section the hip rises (δ < 0), or at the touchdown
  height the hip is not approaching the foot (l̇ ≥ 0: a massless leg cannot load);
- ``reversed``: vx ≤ 0 in stance, the touchdown instant included (an apex with vx ≤ 0
  is carried through its flight to touchdown like any other);
- ``fell``: the mass reaches the ground (y ≤ 0 relative to the foot, which is also
  where θ leaves (0, π)) or the leg collapses (l ≤ LEG_COLLAPSE·l0);
- ``no_liftoff``: stance still running at the stance time cap (t_stance = the cap);
- ``no_flight``: vy ≤ 0 at liftoff;
- ``integration_failed``: the error estimate below could not be brought under its
  tolerance by the bounded refinement, the energy check failed after its restarts, or
  numbers overflowed. It never stands for a physical outcome.
On a failure ``t_stance`` is the (located) time of the failure event after touchdown,
NaN when no stance began.

Integrator and accuracy. Stance uses order-12 Gragg–Bulirsch–Stoer steps
(``_integrators``) of a *base step* set by every time scale of the stance:

- the spring: STEPS_PER_HALF_PERIOD steps per half period π sqrt(m/k), more for soft
  legs (k l0/(m g) < STIFF_REFERENCE), which compress deep into the nonlinear range
  and whose stance is paced by gravity;
- the sweep of the leg: the mass moves at most SWEEP_PER_STEP leg lengths per step at
  its touchdown speed |v|, i.e. h ≤ SWEEP_PER_STEP l0/|v| (fast runners, high drops).

Every step is certified by the extrapolation tableau's error estimate (positions in
units of l0, velocities in units of max(|v_td|, sqrt(g l0))): a step whose estimate
exceeds STEP_TOL, or that produced non-finite numbers, is halved and retried (at most
MAX_HALVINGS times in a row; the step grows back once the estimate allows). Events are
located inside the step in which they occur, by safeguarded Newton iterations on the
sub-step length (started from the cubic Hermite interpolant and finished with a
third-order Taylor step), so a stance shorter than one step is integrated like any
other. The stride is conservative, so the stance also checks energy at its end: an
error above ENERGY_TOL (relative to max(|E|, m g l0)) restarts the stance with the base
step halved, at most MAX_RESTARTS times. Measured against the scipy reference
(tests/reference_slip.py) this gives 1e-9 relative accuracy or better for
k l0/(m g) in [2, 1e3], touchdown speeds up to 10 ω l0, β in (0.05, π − 0.05) and
apexes from grazing to 50 l0 (tests/test_slip_accuracy.py).

Smoothness. Finite-difference Jacobians and Newton's method need the computed map to
be smooth in its inputs. The base step is a continuous function of the parameters and
the touchdown velocity, and the number of steps changes only where the stance time
crosses a multiple of it, where the result moves by far less than its error. Step
halving and energy restarts are discrete decisions, so they are made rare where gaits
live: the tolerances sit several orders of magnitude above the estimates of ordinary
strides (about 1e-14 at the default gait against STEP_TOL = 1e-11), so only strides
near a collapse, very deep compressions or extreme speeds refine.
``StrideBatch.info["refinements"]`` reports how often a stride refined.

Named results: the compiled phases return namedtuples (:data:`GBSStep`,
:data:`Touchdown`, :data:`StanceEnd`, :data:`Rise`, :data:`ApexStride`,
:data:`TouchdownStride`). At the Python boundary the kernels hand back the plain tuple
of the same fields (numba boxes a namedtuple through its Python constructor, about
0.5 µs per call, a sixth of a stride), which the wrappers rebuild as the namedtuple
with ``tuple.__new__`` (no copy) and read by field name.
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import njit, prange

from slip_envs.models._integrators import ESTIMATE_ORDER, N_STAGES, NEVILLE, STEP_SEQUENCE
from slip_envs.models.base import (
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
    real_array,
    real_scalar,
)

# --- integration settings ---------------------------------------------------------
STEPS_PER_HALF_PERIOD = 6  #: base steps per half period π·sqrt(m/k) of the leg spring ...
STIFF_REFERENCE = 25.0  #: ... for legs at least this stiff, k l0/(m g) [dimensionless];
# softer legs compress deeper (~ l0 / (k l0/(m g))) into the nonlinear l0/|r| range,
# so they get STEPS_PER_HALF_PERIOD·sqrt(STIFF_REFERENCE / (k l0/(m g))) steps
SWEEP_PER_STEP = 0.25  #: largest distance moved per base step at the touchdown speed [l0]
STEP_TOL = 1e-10  #: largest accepted error estimate of one step [l0 and velocity scale]
MAX_HALVINGS = 16  #: a step is halved at most this many times below the base step
GROWTH_SAFETY = 0.25  #: a halved step doubles again when 2^ESTIMATE_ORDER·estimate is below
# GROWTH_SAFETY·STEP_TOL (so that the doubled step is expected to pass)
MAX_STEP_ATTEMPTS = 200_000  #: accepted + rejected steps per stance; beyond: integration_failed
ENERGY_TOL = 1e-10  #: largest stance energy error, relative to max(|E|, m g l0)
MAX_RESTARTS = 2  #: stance restarts with a halved base step when the energy check fails
STANCE_CAP_HALF_PERIODS = 40.0  #: default stance time cap, in half periods: then no_liftoff
LEG_COLLAPSE = 0.05  #: the leg has collapsed (fell) at l <= LEG_COLLAPSE·l0 [fraction of l0]
EVENT_MAX_ITER = 60  #: Newton/bisection iterations to locate one event in a step
EVENT_TOL = 1e-15  #: event located when |distance| <= EVENT_TOL·(l0 or velocity scale)
TAYLOR_LIMIT = 1e-4  #: finish an event with Taylor steps once rate·|Δt| is below this
# [rad]: the Taylor step's error is ~(rate·Δt)⁴/24 of the velocity scale
DIP_MARGIN = 0.05  #: a dip of an event distance inside a step is searched when the Hermite
# interpolant's minimum is below DIP_MARGIN times the distance's variation over the step
DIP_STEP_TOL = 1e-9  #: the search for a dip's minimum stops at this fraction of the step
HERMITE_MAX_ITER = 30  #: iterations on the cubic Hermite interpolant (the first guess)
RECORD_SAMPLES = 60  #: samples per phase in record=True trajectories

# stance events, in the order that breaks exact ties (fell, reversed, liftoff)
EV_GROUND = 0  #: the mass reaches the ground: y <= 0 (fell)
EV_COLLAPSE = 1  #: the leg collapses: |r| <= LEG_COLLAPSE l0 (fell)
EV_REVERSED = 2  #: vx <= 0 (reversed)
EV_LIFTOFF = 3  #: |r| >= l0 while extending (liftoff)
N_EVENTS = 4
NO_EVENT = -1

# kernel input errors (negative codes: raised as ValueError by the wrappers)
_BAD_STATE = -1
_BAD_ACTION = -2
_BAD_GROUND = -3

# --- named results of the compiled phases -----------------------------------------
#: one GBS step: the state (relative to the foot) and its error estimate [dimensionless]
GBSStep = namedtuple("GBSStep", ["x", "y", "vx", "vy", "error"])
#: a point on the stance trajectory (relative to the foot) [m, m/s]
Point = namedtuple("Point", ["x", "y", "vx", "vy"])
#: an event located inside a step: its kind (EV_*), sub-step length s [s], the state
Event = namedtuple("Event", ["kind", "s", "x", "y", "vx", "vy"])
#: the fall, apex → touchdown: outcome code, fall time [s], touchdown state (foot frame)
Touchdown = namedtuple("Touchdown", ["code", "t_fall", "x", "y", "vx", "vy"])
#: the stance: outcome code (CODE_OK = liftoff), stance time [s], end state (foot frame),
#: and how often the step was halved or the stance restarted
StanceEnd = namedtuple("StanceEnd", ["code", "t", "x", "y", "vx", "vy", "refinements"])
#: the rise, liftoff → apex: apex height above the foot [m], rise time [s], x advance [m]
Rise = namedtuple("Rise", ["y", "t_rise", "dx"])
#: one apex-to-apex stride (NaN where unknown); energy is per unit mass [J/kg]
ApexStride = namedtuple("ApexStride", [
    "code", "y", "vx", "t_stance", "t_flight", "stride_length", "energy", "t_fall",
    "x_end", "y_end", "vx_end", "vy_end", "refinements"])
#: one touchdown-to-touchdown stride (NaN where unknown)
TouchdownStride = namedtuple("TouchdownStride", [
    "code", "delta", "t_stance", "t_flight", "stride_length",
    "x_end", "y_end", "vx_end", "vy_end", "refinements"])

_new_tuple = tuple.__new__  # namedtuple from the kernels' plain tuple, without a copy


@dataclass(frozen=True)
class SLIPParams:
    """SLIP parameters in SI units. Defaults: the human runner of Seyfarth et al. (2002).

    Attributes:
        m: mass [kg]. k: leg stiffness [N/m]. l0: leg rest length [m].
        g: gravitational acceleration [m/s²].
    """

    m: float = 80.0
    k: float = 20_000.0
    l0: float = 1.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("m", "k", "l0", "g"):
            value = getattr(self, name)
            try:
                v = real_scalar(value, f"SLIPParams.{name}")
            except OverflowError:  # an int too large for a float
                raise ValueError(f"SLIPParams.{name} must be a finite real number > 0, "
                                 f"got an integer too large for a float") from None
            if not v > 0.0:
                raise ValueError(f"SLIPParams.{name} must be finite and > 0, got {value!r}")
            object.__setattr__(self, name, v)
        scales = {"k/m": self.k / self.m, "k l0/(m g)": self.k * self.l0 / (self.m * self.g),
                  "g l0": self.g * self.l0, "g/l0": self.g / self.l0}
        for name, v in scales.items():
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SLIPParams out of range: {name} = {v!r} over- or "
                                 f"underflows (m={self.m!r}, k={self.k!r}, l0={self.l0!r}, "
                                 f"g={self.g!r})")

    @property
    def omega(self) -> float:
        """Natural frequency of the leg spring sqrt(k/m) [rad/s]."""
        return math.sqrt(self.k / self.m)

    @property
    def relative_stiffness(self) -> float:
        """k l0 / (m g), dimensionless (Blickhan; Seyfarth et al. 2002)."""
        return self.k * self.l0 / (self.m * self.g)


def spring_step(params: SLIPParams) -> float:
    """The spring-limited base step [s]: STEPS_PER_HALF_PERIOD per half period, more for
    soft legs (module docstring). The kernel also limits it by the sweep rate."""
    half_period = math.pi / params.omega
    softness = max(1.0, math.sqrt(STIFF_REFERENCE / params.relative_stiffness))
    return half_period / math.ceil(STEPS_PER_HALF_PERIOD * softness)


# --- compiled kernels: one step, events ----------------------------------------------
@njit(cache=True, error_model="numpy")
def base_step(h_spring, speed, l0):
    """The base step [s] of a stance with touchdown speed ``speed`` [m/s]: the spring's
    (``spring_step``), or less so that the mass moves at most SWEEP_PER_STEP l0 per step."""
    return min(h_spring, SWEEP_PER_STEP * l0 / speed)


@njit(cache=True, error_model="numpy")
def _gbs_step(x, y, vx, vy, h, w2, l0, g, inv_v, table):
    """One GBS step of size h of r̈ = w2 (l0/|r| − 1) r − g ŷ, with its error estimate
    max(|Δx|, |Δy|)/l0, max(|Δvx|, |Δvy|)·inv_v from the tableau (``_integrators``)."""
    # f(z0) is shared by every member of the step sequence
    r0 = math.sqrt(x * x + y * y)
    s0 = w2 * (l0 / r0 - 1.0)
    ax0 = s0 * x
    ay0 = s0 * y - g
    for j in range(N_STAGES):
        n = STEP_SEQUENCE[j]
        hs = h / n
        # z_prev = z0, z_cur = z0 + hs f(z0)
        px, py, pvx, pvy = x, y, vx, vy
        cx = x + hs * vx
        cy = y + hs * vy
        cvx = vx + hs * ax0
        cvy = vy + hs * ay0
        for _ in range(n - 1):
            r = math.sqrt(cx * cx + cy * cy)
            s = w2 * (l0 / r - 1.0)
            nx = px + 2.0 * hs * cvx
            ny = py + 2.0 * hs * cvy
            nvx = pvx + 2.0 * hs * (s * cx)
            nvy = pvy + 2.0 * hs * (s * cy - g)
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
    k = N_STAGES - 1
    err_r = max(abs(table[k, k, 0] - table[k, k - 1, 0]),
                abs(table[k, k, 1] - table[k, k - 1, 1])) / l0
    err_v = max(abs(table[k, k, 2] - table[k, k - 1, 2]),
                abs(table[k, k, 3] - table[k, k - 1, 3])) * inv_v
    return GBSStep(table[k, k, 0], table[k, k, 1], table[k, k, 2], table[k, k, 3],
                   max(err_r, err_v))


@njit(cache=True, error_model="numpy")
def _energy(x, y, vx, vy, w2, l0, g):
    """Stance energy per unit mass [J/kg], height measured from the foot."""
    stretch = math.sqrt(x * x + y * y) - l0
    return 0.5 * (vx * vx + vy * vy) + g * y + 0.5 * w2 * stretch * stretch


@njit(cache=True, error_model="numpy")
def _distance(kind, x, y, vx, vy, w2, l0, g):
    """Signed distance to the stance event ``kind`` (> 0 before it, <= 0 at or past it)
    and its time derivative along the motion."""
    if kind == EV_GROUND:
        return y, vy
    r = math.sqrt(x * x + y * y)
    if kind == EV_REVERSED:
        return vx, w2 * (l0 / r - 1.0) * x
    r_dot = (x * vx + y * vy) / r
    if kind == EV_COLLAPSE:
        return r - LEG_COLLAPSE * l0, r_dot
    return l0 - r, -r_dot  # EV_LIFTOFF


@njit(cache=True, error_model="numpy")
def _taylor(x, y, vx, vy, dt, w2, l0, g):
    """The state a short time dt later, by a Taylor step of fourth order in the positions
    and third order in the velocities, for |dt| far below every time scale of the stance.
    With a = s r - g ŷ, s = w2 (l0/|r| - 1): ȧ = ṡ r + s v and ä = s̈ r + 2 ṡ v + s a."""
    r = math.sqrt(x * x + y * y)
    s = w2 * (l0 / r - 1.0)
    ax = s * x
    ay = s * y - g
    r_dot = (x * vx + y * vy) / r
    r_ddot = (vx * vx + vy * vy + x * ax + y * ay - r_dot * r_dot) / r
    s_dot = -w2 * l0 * r_dot / (r * r)
    s_ddot = -w2 * l0 * (r_ddot - 2.0 * r_dot * r_dot / r) / (r * r)
    jx = s_dot * x + s * vx  # jerk ȧ
    jy = s_dot * y + s * vy
    qx = s_ddot * x + 2.0 * s_dot * vx + s * ax  # snap ä
    qy = s_ddot * y + 2.0 * s_dot * vy + s * ay
    return Point(x + dt * (vx + dt * (0.5 * ax + dt * (jx / 6.0 + dt * qx / 24.0))),
                 y + dt * (vy + dt * (0.5 * ay + dt * (jy / 6.0 + dt * qy / 24.0))),
                 vx + dt * (ax + dt * (0.5 * jx + dt * qx / 6.0)),
                 vy + dt * (ay + dt * (0.5 * jy + dt * qy / 6.0)))


@njit(cache=True, error_model="numpy")
def _hermite_root(d0, dd0, d1, dd1):
    """A root u in (0, 1] of the cubic Hermite interpolant through (0, d0, dd0) and
    (1, d1, dd1) (derivatives per unit u), with d0 >= 0 (taken as the positive side even
    when it is 0 or a round-off below) and d1 <= 0: the first guess of an event."""
    a = 0.0
    b = 1.0
    u = d0 / (d0 - d1) if d0 > 0.0 else 0.5
    for _ in range(HERMITE_MAX_ITER):
        u2 = u * u
        u3 = u2 * u
        p = ((2.0 * u3 - 3.0 * u2 + 1.0) * d0 + (u3 - 2.0 * u2 + u) * dd0
             + (-2.0 * u3 + 3.0 * u2) * d1 + (u3 - u2) * dd1)
        dp = ((6.0 * u2 - 6.0 * u) * d0 + (3.0 * u2 - 4.0 * u + 1.0) * dd0
              + (-6.0 * u2 + 6.0 * u) * d1 + (3.0 * u2 - 2.0 * u) * dd1)
        if p > 0.0:
            a = u
        else:
            b = u
        u_new = u - p / dp if dp != 0.0 else 0.5 * (a + b)
        if not (a < u_new < b):
            u_new = 0.5 * (a + b)
        if abs(u_new - u) <= 1e-12:
            return u_new
        u = u_new
    return u


@njit(cache=True, error_model="numpy")
def _locate(kind, x0, y0, vx0, vy0, s_hi, x1, y1, vx1, vy1, w2, l0, g, inv_v, rate, table):
    """Locate event ``kind`` in a step from (x0, ...) at sub-step 0 to (x1, ...) at s_hi,
    where its distance is <= 0: safeguarded Newton on the sub-step length s with GBS
    steps from the step's start, finished by Taylor steps once rate·|Δs| < TAYLOR_LIMIT.
    Returns the Event."""
    tol = EVENT_TOL / inv_v if kind == EV_REVERSED else EVENT_TOL * l0
    d0, dd0 = _distance(kind, x0, y0, vx0, vy0, w2, l0, g)
    d1, dd1 = _distance(kind, x1, y1, vx1, vy1, w2, l0, g)
    lo = 0.0
    hi = s_hi
    s = s_hi * _hermite_root(d0, dd0 * s_hi, d1, dd1 * s_hi)
    if s == s_hi:
        p = Point(x1, y1, vx1, vy1)
    else:
        st = _gbs_step(x0, y0, vx0, vy0, s, w2, l0, g, inv_v, table)
        p = Point(st.x, st.y, st.vx, st.vy)
    for _ in range(EVENT_MAX_ITER):
        d, dd = _distance(kind, p.x, p.y, p.vx, p.vy, w2, l0, g)
        if abs(d) <= tol:
            break
        if d > 0.0:
            lo = s
        else:
            hi = s
        dt = -d / dd if dd != 0.0 else math.nan
        if abs(dt) * rate < TAYLOR_LIMIT and lo <= s + dt <= hi:
            p = _taylor(p.x, p.y, p.vx, p.vy, dt, w2, l0, g)
            s += dt
            continue
        s_new = s + dt
        if not (lo < s_new < hi):
            s_new = 0.5 * (lo + hi)
        if s_new == s:
            break
        s = s_new
        st = _gbs_step(x0, y0, vx0, vy0, s, w2, l0, g, inv_v, table)
        p = Point(st.x, st.y, st.vx, st.vy)
    return Event(kind, s, p.x, p.y, p.vx, p.vy)


@njit(cache=True, error_model="numpy")
def _distance_rates(kind, x, y, vx, vy, w2, l0, g):
    """The first and second time derivatives of the distance to event ``kind``."""
    r = math.sqrt(x * x + y * y)
    s = w2 * (l0 / r - 1.0)
    ax = s * x
    ay = s * y - g
    if kind == EV_GROUND:
        return vy, ay
    r_dot = (x * vx + y * vy) / r
    if kind == EV_REVERSED:
        return ax, s * vx - w2 * l0 * r_dot / (r * r) * x
    r_ddot = (vx * vx + vy * vy + x * ax + y * ay - r_dot * r_dot) / r
    if kind == EV_COLLAPSE:
        return r_dot, r_ddot
    return -r_dot, -r_ddot  # EV_LIFTOFF


@njit(cache=True, error_model="numpy")
def _hermite_min(d0, dd0, d1, dd1):
    """The smallest value on [0, 1] of the cubic Hermite interpolant through (0, d0, dd0)
    and (1, d1, dd1) (derivatives per unit u), and where it is taken."""
    # p'(u) = a u² + b u + c
    a = 6.0 * (d0 - d1) + 3.0 * (dd0 + dd1)
    b = -6.0 * (d0 - d1) - 4.0 * dd0 - 2.0 * dd1
    c = dd0
    best_u = 0.0 if d0 <= d1 else 1.0
    best = min(d0, d1)
    disc = b * b - 4.0 * a * c
    if disc >= 0.0:
        sq = math.sqrt(disc)
        for u in ((-b - sq) / (2.0 * a) if a != 0.0 else -c / b,
                  (-b + sq) / (2.0 * a) if a != 0.0 else -c / b):
            if 0.0 < u < 1.0:
                u2 = u * u
                u3 = u2 * u
                p = ((2.0 * u3 - 3.0 * u2 + 1.0) * d0 + (u3 - 2.0 * u2 + u) * dd0
                     + (-2.0 * u3 + 3.0 * u2) * d1 + (u3 - u2) * dd1)
                if p < best:
                    best = p
                    best_u = u
    return best, best_u


@njit(cache=True, error_model="numpy")
def _dip(kind, x0, y0, vx0, vy0, s_hi, x1, y1, vx1, vy1, w2, l0, g, inv_v, table):
    """Does the distance to event ``kind``, > 0 at both ends of a step (sub-steps 0 and
    s_hi), reach 0 in between? Only a step over which the distance falls and then
    rises can hide such a double crossing; where the Hermite interpolant's minimum
    comes within DIP_MARGIN of the distance's variation over the step of 0, the minimum
    is found by Newton's method on the distance rate. Returns an Event at a sub-step
    where the distance is <= 0 (the crossing lies before it), or of kind NO_EVENT."""
    none = Event(NO_EVENT, s_hi, x1, y1, vx1, vy1)
    d0, dd0 = _distance(kind, x0, y0, vx0, vy0, w2, l0, g)
    d1, dd1 = _distance(kind, x1, y1, vx1, vy1, w2, l0, g)
    if not (dd0 < 0.0 < dd1):
        return none
    p_min, u_min = _hermite_min(d0, dd0 * s_hi, d1, dd1 * s_hi)
    if p_min > DIP_MARGIN * (abs(d0 - d1) + (dd1 - dd0) * s_hi):
        return none
    lo = 0.0
    hi = s_hi
    s = u_min * s_hi
    if not 0.0 < s < s_hi:
        s = 0.5 * s_hi
    for _ in range(EVENT_MAX_ITER):
        st = _gbs_step(x0, y0, vx0, vy0, s, w2, l0, g, inv_v, table)
        d, _ = _distance(kind, st.x, st.y, st.vx, st.vy, w2, l0, g)
        if d <= 0.0:
            return Event(kind, s, st.x, st.y, st.vx, st.vy)
        rate, accel = _distance_rates(kind, st.x, st.y, st.vx, st.vy, w2, l0, g)
        if rate < 0.0:
            lo = s
        else:
            hi = s
        s_new = s - rate / accel if accel > 0.0 else math.nan
        if not (lo < s_new < hi):
            s_new = 0.5 * (lo + hi)
        if abs(s_new - s) <= DIP_STEP_TOL * s_hi:
            return none  # the minimum is found and above 0: no event
        s = s_new
    return none


@njit(cache=True, error_model="numpy")
def _first_event(x0, y0, vx0, vy0, h, end, w2, l0, g, inv_v, rate, table):
    """The first stance event inside an accepted step of length h from (x0, ...) to the
    GBSStep ``end``, or an Event of kind NO_EVENT. Events are visited in the tie order;
    one that has happened by the current first event (also inside a dip of its distance,
    see :func:`_dip`) is located before it."""
    kind = NO_EVENT
    s = h
    x, y, vx, vy = end.x, end.y, end.vx, end.vy
    for k in range(N_EVENTS):
        d, _ = _distance(k, x, y, vx, vy, w2, l0, g)
        s_k, xk, yk, vxk, vyk = s, x, y, vx, vy
        if d > 0.0:
            dip = _dip(k, x0, y0, vx0, vy0, s, x, y, vx, vy, w2, l0, g, inv_v, table)
            if dip.kind == NO_EVENT:
                continue
            s_k, xk, yk, vxk, vyk = dip.s, dip.x, dip.y, dip.vx, dip.vy
        ev = _locate(k, x0, y0, vx0, vy0, s_k, xk, yk, vxk, vyk, w2, l0, g, inv_v, rate,
                     table)
        if kind == NO_EVENT or ev.s < s:
            kind, s, x, y, vx, vy = k, ev.s, ev.x, ev.y, ev.vx, ev.vy
    return Event(kind, s, x, y, vx, vy)


@njit(cache=True, error_model="numpy")
def _event_code(kind):
    if kind == EV_LIFTOFF:
        return CODE_OK
    if kind == EV_REVERSED:
        return CODE_REVERSED
    return CODE_FELL


# --- compiled kernels: the phases -------------------------------------------------
@njit(cache=True, error_model="numpy")
def _fall(y_apex, vx_apex, beta, ground, l0, g):
    """Apex → touchdown (closed form). The hip falls from y_apex to ground + l0 sin β;
    no_touchdown if the apex is below that height."""
    nan = math.nan
    drop = y_apex - ground - l0 * math.sin(beta)  # fall height from apex to touchdown [m]
    if drop < 0.0:
        return Touchdown(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan)
    t_fall = math.sqrt(2.0 * drop / g)
    return Touchdown(CODE_OK, t_fall, -l0 * math.cos(beta), l0 * math.sin(beta), vx_apex,
                     -g * t_fall)


@njit(cache=True, error_model="numpy")
def _stance_run(x, y, vx, vy, h_base, t_cap, w2, l0, g, inv_v, rate, table):
    """Stance from touchdown with base step h_base (halved locally where the error
    estimate demands), up to the first event or the time cap."""
    t = 0.0
    h = h_base
    level = 0  # h = h_base / 2**level
    refinements = 0
    grow_below = GROWTH_SAFETY * STEP_TOL / 2.0 ** ESTIMATE_ORDER
    for _ in range(MAX_STEP_ATTEMPTS):
        last = t + h >= t_cap
        h_try = t_cap - t if last else h
        st = _gbs_step(x, y, vx, vy, h_try, w2, l0, g, inv_v, table)
        if not (st.error <= STEP_TOL and math.isfinite(st.x + st.y + st.vx + st.vy)):
            if level == MAX_HALVINGS:
                return StanceEnd(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)
            h *= 0.5
            level += 1
            refinements += 1
            continue
        ev = _first_event(x, y, vx, vy, h_try, st, w2, l0, g, inv_v, rate, table)
        if ev.kind != NO_EVENT:
            return StanceEnd(_event_code(ev.kind), t + ev.s, ev.x, ev.y, ev.vx, ev.vy,
                             refinements)
        x, y, vx, vy = st.x, st.y, st.vx, st.vy
        if last:
            return StanceEnd(CODE_NO_LIFTOFF, t_cap, x, y, vx, vy, refinements)
        t += h_try
        if level > 0 and st.error < grow_below:
            h *= 2.0
            level -= 1
    return StanceEnd(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, refinements)


@njit(cache=True, error_model="numpy")
def _stance(x, y, vx, vy, w2, l0, g, h_spring, t_cap):
    """Touchdown → liftoff (|r| = l0, extending) or the first failure event.

    (x, y, vx, vy) is the touchdown state relative to the foot, with the hip
    approaching the foot. Returns the StanceEnd: the liftoff (CODE_OK) or failure state
    and the time since touchdown."""
    if vx <= 0.0:  # the touchdown instant is part of the stance
        return StanceEnd(CODE_REVERSED, 0.0, x, y, vx, vy, 0)
    speed = math.sqrt(vx * vx + vy * vy)
    h_base = base_step(h_spring, speed, l0)
    e_td = _energy(x, y, vx, vy, w2, l0, g)
    if not (math.isfinite(e_td) and h_base > 0.0):
        return StanceEnd(CODE_INTEGRATION_FAILED, 0.0, x, y, vx, vy, 0)
    inv_v = 1.0 / math.sqrt(g * l0)  # velocity unit of the error estimate [s/m]
    rate = max(math.sqrt(w2), speed / l0)
    e_scale = max(abs(e_td), g * l0)
    table = np.empty((N_STAGES, N_STAGES, 4))
    refinements = 0
    end = StanceEnd(CODE_INTEGRATION_FAILED, 0.0, x, y, vx, vy, 0)
    for _ in range(MAX_RESTARTS + 1):
        end = _stance_run(x, y, vx, vy, h_base, t_cap, w2, l0, g, inv_v, rate, table)
        refinements += end.refinements
        if end.code == CODE_INTEGRATION_FAILED:
            break
        e_end = _energy(end.x, end.y, end.vx, end.vy, w2, l0, g)
        if abs(e_end - e_td) <= ENERGY_TOL * e_scale:
            return StanceEnd(end.code, end.t, end.x, end.y, end.vx, end.vy, refinements)
        h_base *= 0.5
        refinements += 1
    return StanceEnd(CODE_INTEGRATION_FAILED, end.t, end.x, end.y, end.vx, end.vy,
                     refinements)


@njit(cache=True, error_model="numpy")
def _loads(x, y, vx, vy):
    """True if the hip approaches the foot (l̇ < 0), so the massless leg can load."""
    return x * vx + y * vy < 0.0


@njit(cache=True, error_model="numpy")
def _liftoff_code(vy):
    """The liftoff event: a flight with an apex follows only if vy > 0."""
    return CODE_OK if vy > 0.0 else CODE_NO_FLIGHT


@njit(cache=True, error_model="numpy")
def _rise(y, vx, vy, g):
    """Liftoff → apex (closed form), heights relative to the foot."""
    t_rise = vy / g
    return Rise(y + 0.5 * vy * t_rise, t_rise, vx * t_rise)


@njit(cache=True, error_model="numpy")
def _apex_stride(y_apex, vx_apex, beta, ground, w2, l0, g, h_spring, t_cap):
    """Apex → apex. Returns the ApexStride (codes < 0: bad input)."""
    nan = math.nan
    if not (math.isfinite(y_apex) and math.isfinite(vx_apex)):
        return ApexStride(_BAD_STATE, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return ApexStride(_BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    if not math.isfinite(ground):
        return ApexStride(_BAD_GROUND, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    td = _fall(y_apex, vx_apex, beta, ground, l0, g)
    if td.code != CODE_OK or not _loads(td.x, td.y, td.vx, td.vy):
        return ApexStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, td.t_fall,
                          nan, nan, nan, nan, 0)
    st = _stance(td.x, td.y, td.vx, td.vy, w2, l0, g, h_spring, t_cap)
    code = st.code
    if code == CODE_OK:
        code = _liftoff_code(st.vy)
    if code != CODE_OK:
        return ApexStride(code, nan, nan, st.t, nan, nan, nan, td.t_fall,
                          st.x, st.y, st.vx, st.vy, st.refinements)
    rise = _rise(st.y, st.vx, st.vy, g)
    length = vx_apex * td.t_fall + (st.x - td.x) + rise.dx
    energy = 0.5 * st.vx * st.vx + g * rise.y
    if not (math.isfinite(rise.y) and math.isfinite(length) and math.isfinite(energy)):
        return ApexStride(CODE_INTEGRATION_FAILED, nan, nan, st.t, nan, nan, nan, td.t_fall,
                          st.x, st.y, st.vx, st.vy, st.refinements)
    return ApexStride(CODE_OK, rise.y, st.vx, st.t, td.t_fall + rise.t_rise, length, energy,
                      td.t_fall, st.x, st.y, st.vx, st.vy, st.refinements)


@njit(cache=True, error_model="numpy")
def _apex_stride_fields(y_apex, vx_apex, beta, ground, w2, l0, g, h_spring, t_cap):
    """:func:`_apex_stride` as the plain tuple of the ApexStride fields (the Python
    boundary; see the module docstring)."""
    return _apex_stride(y_apex, vx_apex, beta, ground, w2, l0, g, h_spring, t_cap)[:]


@njit(cache=True, parallel=True, error_model="numpy")
def _apex_batch(states, actions, grounds, w2, l0, g, h_spring, t_cap, out_state, out_code,
                out_t_stance, out_t_flight, out_length, out_energy, out_t_fall, out_end,
                out_refinements):
    """:func:`_apex_stride` for every row, in parallel over rows."""
    for i in prange(states.shape[0]):
        r = _apex_stride(states[i, 0], states[i, 1], actions[i, 0], grounds[i], w2, l0, g,
                         h_spring, t_cap)
        out_code[i] = r.code
        out_state[i, 0] = r.y
        out_state[i, 1] = r.vx
        out_t_stance[i] = r.t_stance
        out_t_flight[i] = r.t_flight
        out_length[i] = r.stride_length
        out_energy[i] = r.energy
        out_t_fall[i] = r.t_fall
        out_end[i, 0] = r.x_end
        out_end[i, 1] = r.y_end
        out_end[i, 2] = r.vx_end
        out_end[i, 3] = r.vy_end
        out_refinements[i] = r.refinements


@njit(cache=True, error_model="numpy")
def _touchdown_stride(delta, speed, beta, w2, l0, g, h_spring, t_cap):
    """Touchdown → touchdown on flat ground. Returns the TouchdownStride."""
    nan = math.nan
    if not math.isfinite(delta):
        return TouchdownStride(_BAD_STATE, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return TouchdownStride(_BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    x_td = -l0 * math.cos(beta)
    y_td = l0 * math.sin(beta)
    drop = nan  # fall height from the next apex to the next touchdown [m]
    # a rising hip at the section, or a hip not approaching the foot: no stance
    if vy > 0.0 or not _loads(x_td, y_td, vx, vy):
        return TouchdownStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    st = _stance(x_td, y_td, vx, vy, w2, l0, g, h_spring, t_cap)
    code = st.code
    if code == CODE_OK:
        code = _liftoff_code(st.vy)
    if code == CODE_OK:
        # the flight from liftoff must come back down to the touchdown height
        drop = st.y + 0.5 * st.vy * st.vy / g - y_td
        if not drop >= 0.0:
            code = CODE_NO_TOUCHDOWN
    if code != CODE_OK:
        return TouchdownStride(code, nan, st.t, nan, nan, st.x, st.y, st.vx, st.vy,
                               st.refinements)
    vy_td = math.sqrt(2.0 * g * drop)
    t_flight = (st.vy + vy_td) / g
    return TouchdownStride(CODE_OK, math.atan2(vy_td, st.vx), st.t, t_flight,
                           (st.x - x_td) + st.vx * t_flight, st.x, st.y, st.vx, st.vy,
                           st.refinements)


@njit(cache=True, error_model="numpy")
def _touchdown_stride_fields(delta, speed, beta, w2, l0, g, h_spring, t_cap):
    """:func:`_touchdown_stride` as the plain tuple of its fields (the Python boundary)."""
    return _touchdown_stride(delta, speed, beta, w2, l0, g, h_spring, t_cap)[:]


@njit(cache=True, parallel=True, error_model="numpy")
def _touchdown_batch(deltas, actions, speed, w2, l0, g, h_spring, t_cap, out_state, out_code,
                     out_t_stance, out_t_flight, out_length, out_end, out_refinements):
    """:func:`_touchdown_stride` for every row, in parallel over rows."""
    for i in prange(deltas.shape[0]):
        r = _touchdown_stride(deltas[i, 0], speed, actions[i, 0], w2, l0, g, h_spring, t_cap)
        out_code[i] = r.code
        out_state[i, 0] = r.delta
        out_t_stance[i] = r.t_stance
        out_t_flight[i] = r.t_flight
        out_length[i] = r.stride_length
        out_end[i, 0] = r.x_end
        out_end[i, 1] = r.y_end
        out_end[i, 2] = r.vx_end
        out_end[i, 3] = r.vy_end
        out_refinements[i] = r.refinements


@njit(cache=True, error_model="numpy")
def _stance_samples(x, y, vx, vy, t_stance, n, w2, l0, g):
    """Dense stance samples at n+1 equally spaced times over [0, t_stance]."""
    table = np.empty((N_STAGES, N_STAGES, 4))
    out = np.empty((n + 1, 4))
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = x, y, vx, vy
    h = t_stance / n
    inv_v = 1.0 / max(math.sqrt(vx * vx + vy * vy), math.sqrt(g * l0))
    for i in range(n):
        st = _gbs_step(x, y, vx, vy, h, w2, l0, g, inv_v, table)
        x, y, vx, vy = st.x, st.y, st.vx, st.vy
        out[i + 1, 0], out[i + 1, 1], out[i + 1, 2], out[i + 1, 3] = x, y, vx, vy
    return out


# --- Python side ------------------------------------------------------------------
_ndarray = np.ndarray
_F8 = np.dtype(np.float64)
_SHAPE1 = (1,)
_SHAPE2 = (2,)
_BETA_RANGE = "beta (touchdown angle from the ground) must be finite and in (0, pi) rad"


def _check_beta(beta: float, what: str = "action") -> None:
    if not 0.0 < beta < math.pi:
        raise ValueError(f"{_BETA_RANGE}, got {what} {beta!r}")


def _threads(threads: int | None) -> int | None:
    """Validate a thread count for stride_batch (None: numba's current setting)."""
    if threads is None:
        return None
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer)):
        raise ValueError(f"threads must be an int or None, got {threads!r}")
    n_max = numba.config.NUMBA_NUM_THREADS
    if not 1 <= threads <= n_max:
        raise ValueError(f"threads must be in [1, {n_max}] (numba's NUMBA_NUM_THREADS), "
                         f"got {threads}")
    return int(threads)


def _run_threads(threads: int | None, fn, *args) -> None:
    """Run ``fn(*args)`` with numba's thread count set to ``threads`` (then restored)."""
    if threads is None:
        fn(*args)
        return
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        fn(*args)
    finally:
        numba.set_num_threads(before)


def _batch_actions(actions: Any, n: int) -> np.ndarray:
    a = real_array(actions, "actions", (n, 1), ("beta",))
    bad = ~((a[:, 0] > 0.0) & (a[:, 0] < math.pi))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{_BETA_RANGE}: actions row {row} is {a[row].tolist()}")
    return a


class _SLIPBase:
    """What both SLIP sections share: parameters, integration step, time cap."""

    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, params: SLIPParams | None = None,
                 stance_time_cap: float | None = None) -> None:
        """``stance_time_cap`` [s]: a stance still running after it is ``no_liftoff``
        (default: STANCE_CAP_HALF_PERIODS half periods of the leg spring)."""
        if params is None:
            params = SLIPParams()
        if not isinstance(params, SLIPParams):
            raise ValueError(f"params must be a SLIPParams, got {type(params).__name__}")
        self.params = params
        self._w2 = params.k / params.m
        self._l0 = params.l0
        self._g = params.g
        self._h = spring_step(params)
        if stance_time_cap is None:
            stance_time_cap = STANCE_CAP_HALF_PERIODS * math.pi / params.omega
        cap = real_scalar(stance_time_cap, "stance_time_cap")
        if not cap > 0.0:
            raise ValueError(f"stance_time_cap must be a finite time > 0 s, got {cap!r}")
        self._t_cap = cap

    @property
    def stance_time_cap(self) -> float:
        """The stance time cap [s]: a stance still running then is ``no_liftoff``."""
        return self._t_cap

    def _beta(self, action: Any) -> float:
        beta = float(real_array(action, "action", _SHAPE1, self.action_names)[0])
        _check_beta(beta)
        return beta

    def __getstate__(self):
        return {"params": self.params, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["stance_time_cap"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    def _trajectory(self, x_foot, y_foot, x_td, y_td, vx_td, vy_td, t_stance, t_before,
                    lo, t_after) -> Trajectory:
        """Dense samples: flight (before) → stance → flight (after), in the world frame
        with the foot at (x_foot, y_foot). ``x_td, y_td`` (touchdown) and ``lo`` (liftoff
        x, y, vx, vy) are relative to the foot. Columns x, y, vx, vy of the mass."""
        p = self.params
        n = RECORD_SAMPLES
        g = p.g
        ts, qs, phase = [], [], []
        # flight before touchdown, ending at the touchdown point
        tb = np.linspace(0.0, t_before, n) if t_before > 0 else np.zeros(1)
        tau = tb - t_before  # time relative to touchdown (<= 0)
        xb = x_foot + x_td + vx_td * tau
        yb = y_foot + y_td + vy_td * tau - 0.5 * g * tau**2
        ts.append(tb)
        qs.append(np.column_stack([xb, yb, np.full_like(tb, vx_td), vy_td - g * tau]))
        phase.append(np.zeros_like(tb))
        if t_stance > 0:
            st = _stance_samples(x_td, y_td, vx_td, vy_td, t_stance, n, self._w2, p.l0, g)
            st = st.copy()
            st[:, 0] += x_foot
            st[:, 1] += y_foot
            ts.append(t_before + np.linspace(0.0, t_stance, n + 1))
            qs.append(st)
            phase.append(np.ones(n + 1))
        x_lo, y_lo, vx_lo, vy_lo = lo
        ta = np.linspace(0.0, t_after, n)
        ts.append(t_before + t_stance + ta)
        qs.append(np.column_stack([x_foot + x_lo + vx_lo * ta,
                                   y_foot + y_lo + vy_lo * ta - 0.5 * g * ta**2,
                                   np.full_like(ta, vx_lo), vy_lo - g * ta]))
        phase.append(np.zeros_like(ta))
        traj = Trajectory(t=np.concatenate(ts), q=np.concatenate(qs),
                          names=("x", "y", "vx", "vy"), phase=np.concatenate(phase),
                          foot=(float(x_foot), float(y_foot)),
                          events={"touchdown": float(t_before),
                                  "liftoff": float(t_before + t_stance)})
        traj.ground = float(y_foot)
        return traj


class SLIP(_SLIPBase):
    """SLIP on the apex section: state (y, vx), action (beta,).

    ``stride(state, action, ground=0.0)`` runs apex → touchdown → stance → liftoff →
    apex. ``ground`` is the height [m] of the next stance's ground relative to the
    ground that ``state``'s y is measured from; the returned y is measured from the
    new stance's ground. ``info`` (success) holds ``stride_length`` [m], ``energy`` [J]
    (relative to the new ground), ``t_fall`` [s] (apex to touchdown) and ``stance_end``
    (x, y, vx, vy) of the mass relative to the foot at liftoff [m, m/s]. On a failure
    ``info`` keeps ``t_fall`` once the touchdown height was reached and ``stance_end``
    (the state at the failure event) once a stance began.

    Abilities (``slip_envs.models.base``): ``energy_gradient``, ``with_energy``,
    ``nominal_state``, ``linearize`` (exact, by variational equations) and
    ``stride_batch``.
    """

    state_names = ("y", "vx")

    def energy(self, state: Any) -> float:
        """Mechanical energy ½ m vx² + m g y [J] of an apex state."""
        y, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        return 0.5 * self.params.m * vx * vx + self.params.m * self.params.g * y

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(y, vx) = (m g [J/m], m vx [J s/m]) at an apex state."""
        _, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        return np.array([self.params.m * self.params.g, self.params.m * vx])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with y (index 0) or vx (index 1) changed so that its energy is
        ``energy`` [J]. For vx the root with the sign of the given vx is taken (+ for
        vx = 0); ValueError if the energy is below m g y (no real vx)."""
        y, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        e = real_scalar(energy, "energy")
        p = self.params
        if isinstance(index, (bool, np.bool_)) or index not in (0, 1):
            raise ValueError(f"index must be 0 (y) or 1 (vx), got {index!r}")
        if index == 0:
            return np.array([(e - 0.5 * p.m * vx * vx) / (p.m * p.g), vx])
        ke = e - p.m * p.g * y
        if ke < 0.0:
            raise ValueError(f"energy {e} J is below m g y = {p.m * p.g * y} J at the apex "
                             f"height y = {y} m: no real forward speed")
        speed = math.sqrt(2.0 * ke / p.m)
        return np.array([y, -speed if vx < 0.0 else speed])

    def state_from_energy(self, y: float, energy: float) -> np.ndarray:
        """The apex state (y, vx > 0) with the given height [m] and energy [J]
        (:meth:`with_energy` on vx); ValueError if no forward speed is left."""
        state = self.with_energy(np.array([real_scalar(y, "y"), 1.0]), energy, 1)
        if not state[1] > 0.0:
            raise ValueError(f"energy {energy} J is too low for an apex at y = {y} m")
        return state

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference gait: the periodic apex state at β = NOMINAL_BETA (68°) with the
        energy of an apex at NOMINAL_APEX l0 and NOMINAL_FROUDE_SPEED sqrt(g l0) (for the
        default human runner: the energy of (1 m, 5 m/s)), found by a secant search on
        that energy shell. Returns (state, action)."""
        return _nominal_apex(self)

    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(x, u), dP/dx (2×2), dP/du (2×1)): the next apex and the exact Jacobians of
        the apex map (variational equations through stance with the event-time
        corrections; ``slip_envs.models._slip_variational``). ValueError at a failed
        stride."""
        from slip_envs.models._slip_variational import linearize_apex

        return linearize_apex(self, state, action, ground)

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One apex-to-apex stride. Failures are data (``Stride.failure``)."""
        if type(state) is _ndarray and state.dtype is _F8 and state.shape == _SHAPE2:
            y0, vx0 = state.tolist()
        else:
            y0, vx0 = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        if type(action) is _ndarray and action.dtype is _F8 and action.shape == _SHAPE1:
            beta = action.item()
        else:
            beta = self._beta(action)
        if type(ground) is not float:
            ground = real_scalar(ground, "ground")
        r = _new_tuple(ApexStride, _apex_stride_fields(
            y0, vx0, beta, ground, self._w2, self._l0, self._g, self._h, self._t_cap))
        if r.code != CODE_OK:
            return self._failed(r, y0, vx0, beta, ground)
        info = {"stride_length": r.stride_length, "energy": self.params.m * r.energy,
                "t_fall": r.t_fall, "stance_end": (r.x_end, r.y_end, r.vx_end, r.vy_end)}
        traj = self._record(r, vx0, beta, ground) if record else None
        return Stride(np.array((r.y, r.vx)), None, r.t_stance, r.t_flight, info, traj)

    def _failed(self, r: ApexStride, y0: float, vx0: float, beta: float,
                ground: float) -> Stride:
        if r.code == _BAD_STATE:
            real_array([y0, vx0], "state", _SHAPE2, self.state_names)
        if r.code == _BAD_ACTION:
            real_scalar(beta, "beta")
            _check_beta(beta)
        if r.code == _BAD_GROUND:
            real_scalar(ground, "ground")
        info = {}
        if not math.isnan(r.t_fall):
            info["t_fall"] = r.t_fall
        if not math.isnan(r.t_stance):
            info["stance_end"] = (r.x_end, r.y_end, r.vx_end, r.vy_end)
        return Stride(np.full(2, np.nan), FAILURE_CODES[r.code], r.t_stance, math.nan, info)

    def _record(self, r: ApexStride, vx0: float, beta: float, ground: float) -> Trajectory:
        p = self.params
        sb, cb = math.sin(beta), math.cos(beta)
        return self._trajectory(
            x_foot=vx0 * r.t_fall + p.l0 * cb, y_foot=ground, x_td=-p.l0 * cb,
            y_td=p.l0 * sb, vx_td=vx0, vy_td=-p.g * r.t_fall, t_stance=r.t_stance,
            t_before=r.t_fall, lo=(r.x_end, r.y_end, r.vx_end, r.vy_end),
            t_after=r.t_flight - r.t_fall)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None, *,
                     threads: int | None = None) -> StrideBatch:
        """N apex strides in one compiled call, parallel over rows (numba ``prange``).

        Args:
            states: (N, 2) apex states (y [m], vx [m/s]).
            actions: (N, 1) touchdown angles beta [rad] in (0, pi).
            grounds: (N,) next-ground heights [m] (as ``stride``'s ``ground``), or None
                for flat ground.
            threads: numba threads for this call (None: numba's setting,
                ``numba.get_num_threads()``); 1 runs it on one thread.

        Returns a :class:`StrideBatch` whose every row is bit-identical to ``stride`` on
        the same inputs. ``info`` keys (arrays of length N, NaN where unknown):
        ``stride_length`` [m], ``energy`` [J] (of the next apex, relative to the new
        ground), ``t_fall`` [s], ``stance_end`` (N, 4) (x, y, vx, vy relative to the foot
        at liftoff or at the failure event) and ``refinements`` (int: step halvings and
        stance restarts the integrator needed; 0 for ordinary strides).
        Bad input (NaN, wrong shape, beta outside (0, pi), bools, strings) is a
        ValueError for the whole batch naming the first offending row.
        """
        s = real_array(states, "states", (-1, 2), self.state_names)
        n = s.shape[0]
        a = _batch_actions(actions, n)
        gr = np.zeros(n) if grounds is None else real_array(grounds, "grounds", (n,))
        s, a, gr = (np.ascontiguousarray(v) for v in (s, a, gr))
        out_state = np.empty((n, 2))
        code = np.empty(n, dtype=np.int64)
        t_stance, t_flight, length, energy, t_fall = (np.empty(n) for _ in range(5))
        end = np.empty((n, 4))
        refinements = np.empty(n, dtype=np.int64)
        _run_threads(_threads(threads), _apex_batch, s, a, gr, self._w2, self._l0, self._g,
                     self._h, self._t_cap, out_state, code, t_stance, t_flight, length,
                     energy, t_fall, end, refinements)
        energy *= self.params.m
        return StrideBatch(out_state, code, t_stance, t_flight,
                           {"stride_length": length, "energy": energy, "t_fall": t_fall,
                            "stance_end": end, "refinements": refinements})


class SLIPTouchdown(_SLIPBase):
    """SLIP on the touchdown section at a fixed touchdown speed: state (delta,).

    delta is the angle of the velocity below the horizontal at touchdown [rad]; the
    touchdown speed ``speed`` [m/s] is the same every stride on flat ground (energy
    conservation). This is the section of the notes' source code. ``info`` (success):
    ``stride_length`` [m], ``energy`` [J], ``stance_end`` (liftoff state relative to the
    foot). Abilities: ``nominal_state``, ``linearize``, ``stride_batch``.
    """

    state_names = ("delta",)
    #: the section fixes the touchdown speed, so the 1-D state has no energy direction
    #: (no trivial multiplier): energy is a parameter of the section, not a state function
    conserves_energy = False

    def __init__(self, params: SLIPParams | None = None, speed: float = 5.0,
                 stance_time_cap: float | None = None) -> None:
        super().__init__(params, stance_time_cap)
        v = real_scalar(speed, "speed")
        if not v > 0.0:
            raise ValueError(f"speed must be a finite touchdown speed > 0 m/s, got {speed!r}")
        self.speed = v

    def __getstate__(self):
        return {"params": self.params, "speed": self.speed, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["speed"], d["stance_time_cap"])

    def energy(self, state: Any, beta: float) -> float:
        """Energy [J] of the gait at touchdown, hip at l0 sin(beta) above the ground:
        ½ m v² + m g l0 sin(beta). It depends on the action, not on the state δ."""
        p = self.params
        return 0.5 * p.m * self.speed**2 + p.m * p.g * p.l0 * math.sin(
            real_scalar(beta, "beta"))

    @staticmethod
    def _flat(ground: Any) -> None:
        if real_scalar(ground, "ground") != 0.0:
            raise ValueError("SLIPTouchdown is defined on flat ground only: ground must be 0, "
                             f"got {ground!r}")

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The periodic touchdown angle δ at β = NOMINAL_BETA (68°) for this model's
        touchdown speed, found by a secant search from the apex reference gait's δ.
        ValueError if there is none near it. Returns (state, action)."""
        return _nominal_touchdown(self)

    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(δ, β), dP/dδ (1×1), dP/dβ (1×1)), exact (variational equations).
        ValueError at a failed stride."""
        from slip_envs.models._slip_variational import linearize_touchdown

        self._flat(ground)
        return linearize_touchdown(self, state, action)

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One touchdown-to-touchdown stride on flat ground."""
        if type(ground) is not float or ground != 0.0:
            self._flat(ground)
        if type(state) is _ndarray and state.dtype is _F8 and state.shape == _SHAPE1:
            delta = state.item()
        else:
            delta = float(real_array(state, "state", _SHAPE1, self.state_names)[0])
        if type(action) is _ndarray and action.dtype is _F8 and action.shape == _SHAPE1:
            beta = action.item()
        else:
            beta = self._beta(action)
        r = _new_tuple(TouchdownStride, _touchdown_stride_fields(
            delta, self.speed, beta, self._w2, self._l0, self._g, self._h, self._t_cap))
        if r.code != CODE_OK:
            if r.code == _BAD_STATE:
                real_array([delta], "state", _SHAPE1, self.state_names)
            if r.code == _BAD_ACTION:
                real_scalar(beta, "beta")
                _check_beta(beta)
            info = {} if math.isnan(r.t_stance) else {
                "stance_end": (r.x_end, r.y_end, r.vx_end, r.vy_end)}
            return Stride(np.full(1, np.nan), FAILURE_CODES[r.code], r.t_stance, math.nan,
                          info)
        info = {"stride_length": r.stride_length, "energy": self.energy(None, beta),
                "stance_end": (r.x_end, r.y_end, r.vx_end, r.vy_end)}
        traj = None
        if record:
            p = self.params
            sb, cb = math.sin(beta), math.cos(beta)
            traj = self._trajectory(
                x_foot=p.l0 * cb, y_foot=0.0, x_td=-p.l0 * cb, y_td=p.l0 * sb,
                vx_td=self.speed * math.cos(delta), vy_td=-self.speed * math.sin(delta),
                t_stance=r.t_stance, t_before=0.0,
                lo=(r.x_end, r.y_end, r.vx_end, r.vy_end), t_after=r.t_flight)
        return Stride(np.array((r.delta,)), None, r.t_stance, r.t_flight, info, traj)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None, *,
                     threads: int | None = None) -> StrideBatch:
        """N touchdown strides in one compiled call, parallel over rows.

        ``states`` (N, 1) δ [rad], ``actions`` (N, 1) β [rad], ``grounds`` None or all 0
        (flat ground only); ``threads`` as :meth:`SLIP.stride_batch`. Rows are
        bit-identical to ``stride``. ``info`` keys: ``stride_length`` [m], ``energy`` [J],
        ``stance_end`` (N, 4), ``refinements``.
        """
        s = real_array(states, "states", (-1, 1), self.state_names)
        n = s.shape[0]
        a = _batch_actions(actions, n)
        if grounds is not None:
            gr = real_array(grounds, "grounds", (n,))
            if (gr != 0.0).any():
                row = int(np.flatnonzero(gr != 0.0)[0])
                raise ValueError("SLIPTouchdown is defined on flat ground only: grounds must "
                                 f"be 0, row {row} is {gr[row]!r}")
        s, a = np.ascontiguousarray(s), np.ascontiguousarray(a)
        out_state = np.empty((n, 1))
        code = np.empty(n, dtype=np.int64)
        t_stance, t_flight, length = (np.empty(n) for _ in range(3))
        end = np.empty((n, 4))
        refinements = np.empty(n, dtype=np.int64)
        _run_threads(_threads(threads), _touchdown_batch, s, a, self.speed, self._w2,
                     self._l0, self._g, self._h, self._t_cap, out_state, code, t_stance,
                     t_flight, length, end, refinements)
        p = self.params
        energy = 0.5 * p.m * self.speed**2 + p.m * p.g * p.l0 * np.sin(a[:, 0])
        energy[code != CODE_OK] = np.nan
        return StrideBatch(out_state, code, t_stance, t_flight,
                           {"stride_length": length, "energy": energy, "stance_end": end,
                            "refinements": refinements})


# --- the reference gait ---------------------------------------------------------------
NOMINAL_BETA = math.radians(68.0)  #: touchdown angle of the reference gait [rad]
NOMINAL_APEX = 1.0  #: the reference energy is that of an apex at this height [l0] ...
NOMINAL_FROUDE_SPEED = 5.0 / math.sqrt(9.81)  #: ... and this speed [sqrt(g l0)]
NOMINAL_MAX_ITER = 40  #: secant iterations of the reference-gait search
NOMINAL_TOL = 1e-12  #: |P(y) - y| / l0 accepted by the search


def _secant(fn, x0: float, x1: float, tol: float) -> float:
    """A root of ``fn`` by the secant method from x0, x1 (NaN if it does not converge)."""
    f0, f1 = fn(x0), fn(x1)
    for _ in range(NOMINAL_MAX_ITER):
        if not (math.isfinite(f0) and math.isfinite(f1)) or f1 == f0:
            return math.nan
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        f1 = fn(x1)
        if abs(f1) <= tol:
            return x1
    return math.nan


def _nominal_apex(model: SLIP) -> tuple[np.ndarray, np.ndarray]:
    p = model.params
    action = np.array([NOMINAL_BETA])
    energy = p.m * p.g * p.l0 * (NOMINAL_APEX + 0.5 * NOMINAL_FROUDE_SPEED**2)

    def residual(y: float) -> float:
        try:
            x = model.state_from_energy(y, energy)
        except ValueError:
            return math.nan
        s = model.stride(x, action)
        return (s.state[0] - y) / p.l0 if s.failure is None else math.nan

    y = _secant(residual, NOMINAL_APEX * p.l0, (NOMINAL_APEX + 1e-3) * p.l0, NOMINAL_TOL)
    if not math.isfinite(y):
        raise ValueError(f"no periodic apex gait at beta = 68 deg near y = {p.l0} m "
                         f"for {p!r}")
    return model.state_from_energy(y, energy), action


def _nominal_touchdown(model: SLIPTouchdown) -> tuple[np.ndarray, np.ndarray]:
    p = model.params
    action = np.array([NOMINAL_BETA])
    apex, _ = _nominal_apex(SLIP(p))
    vy = math.sqrt(2.0 * p.g * (apex[0] - p.l0 * math.sin(NOMINAL_BETA)))
    delta0 = math.atan2(vy, apex[1])

    def residual(d: float) -> float:
        s = model.stride(np.array([d]), action)
        return s.state[0] - d if s.failure is None else math.nan

    d = _secant(residual, delta0, delta0 + 1e-3, NOMINAL_TOL)
    if not math.isfinite(d):
        raise ValueError(f"no periodic touchdown gait at beta = 68 deg and speed "
                         f"{model.speed} m/s near delta = {delta0:.4f} rad")
    return np.array([d]), action
