"""Compiled SLIP stance: one GBS step, the stance events, the phases of a stride.

Equations: r̈ = (k/m)(l0/|r| − 1) r − g ŷ with r = (x, y) the mass relative to the foot
(the polar equations of notes §3.1 in Cartesian form). The Python models are in
``slip.py``; this module is the compiled part they call.

Step. Stance uses order-12 Gragg–Bulirsch–Stoer steps (``_integrators``) of a *base
step* set by every time scale of the stance:

- the spring: STEPS_PER_HALF_PERIOD steps per half period π sqrt(m/k), more for soft
  legs (k l0/(m g) < STIFF_REFERENCE), which compress deep into the nonlinear range
  and whose stance is paced by gravity (:func:`spring_step`);
- the sweep of the leg: the mass moves at most SWEEP_PER_STEP leg lengths per step at
  its touchdown speed |v|, i.e. h ≤ SWEEP_PER_STEP l0/|v| (fast runners, high drops;
  :func:`base_step`).

Certificate. Every step is checked by the extrapolation tableau's error estimate
(positions in units of l0, velocities in units of sqrt(g l0): the apex height
y + vy²/(2g) is that sensitive to vy), weighted by l0/|r| near the foot, where a near
collision turns the velocity by an angle ~ miss distance / |r| and so amplifies errors:
a step whose weighted estimate exceeds STEP_TOL, or that produced non-finite numbers,
is halved and retried (at most MAX_HALVINGS times below the base step; a halved step
grows back once its estimate allows). Over the stance, the sum of the accepted steps'
estimates must stay below STANCE_TOL, and since the stride is conservative the energy
at the stance's end must agree with the touchdown energy to ENERGY_TOL (relative to
max(|E|, m g l0)); otherwise the stance is redone with the base step halved, at most
MAX_RESTARTS times (a stance still running at the time cap needs only the energy
check: it has no state to certify). When these cannot be met the stride is
``integration_failed``, and only then. Against the scipy reference
(tests/reference_slip.py, rtol = atol = 1e-12) the next state agrees to 2e-10
(relative, in the units above; the reference's own error is of that size: against a
1e-14 reference the kernel is within 5e-11) and energy is conserved to 1e-10, over
k l0/(m g) in [2, 1e3], touchdown speeds up to 10 ω l0, β in (0.05, π − 0.05) and
apexes from grazing to 50 l0 (15,000 random strides; tests/test_slip_accuracy.py and
tests/test_slip_properties.py check samples of them).

Events. The stance ends at the first of: the mass at the ground (y ≤ 0: fell), the leg
collapsed (|r| ≤ LEG_COLLAPSE l0: fell), vx ≤ 0 (reversed), liftoff (|r| ≥ l0). After
each accepted step the signed distance to every event is checked at the step's end; a
crossing is located inside the step by safeguarded Newton iterations on the sub-step
length (started on the cubic Hermite interpolant, finished with fourth-order Taylor
steps), so a stance shorter than one step is integrated like any other. A distance
that falls and rises again within one step can hide a double crossing (the leg lifting
briefly above l0, a brief reversal): where the Hermite interpolant's minimum comes near
zero, the minimum itself is found and checked (:func:`_dip`). Exact ties go to fell,
then reversed, then liftoff.

Smoothness. Finite-difference Jacobians and Newton's method need the computed map to
be smooth in its inputs. The base step is a continuous function of the parameters and
the touchdown speed; the number of steps changes only where the stance time crosses a
multiple of it, where the result moves by far less than its error. Step halving and
stance restarts are discrete decisions, so they are kept away from ordinary gaits: the
step estimates there are 1e-13 to 1e-11, below STEP_TOL = 1e-10, and their sums below
STANCE_TOL (no stride of the human runner with y in [0.9, 1.3] m, vx in [2, 8] m/s,
β in [55°, 80°] refines; tests/test_slip_accuracy.py); refining strides (7 % of the
wide ranges above) are those near a collapse, with very deep compressions or extreme
speeds.
``SLIP.stride_batch(...).info["refinements"]`` counts them. The dip search changes
nothing unless it finds an event.

Named results. The phases return namedtuples (:data:`GBSStep`, :data:`Event`,
:data:`Touchdown`, :data:`StanceEnd`, :data:`Rise`, :data:`ApexStride`,
:data:`TouchdownStride`). At the Python boundary (``*_values``, ``*_arrays``) a kernel
hands back the plain tuple of the same fields, because numba boxes a namedtuple through
its Python constructor (about 0.5 µs, a sixth of a stride); the callers rebuild the
namedtuple with ``tuple.__new__`` and read it by field name (``SLIP.stride``'s fast
path unpacks it once in the field order instead, checked by tests/test_slip_batch.py).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange, types

from slip_envs.models._integrators import ESTIMATE_ORDER, N_STAGES, NEVILLE, STEP_SEQUENCE
from slip_envs.models.base import (
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    CODE_REVERSED,
)

# --- integration settings ---------------------------------------------------------
STEPS_PER_HALF_PERIOD = 6  #: base steps per half period π·sqrt(m/k) of the leg spring ...
STIFF_REFERENCE = 25.0  #: ... for legs at least this stiff, k l0/(m g) [dimensionless];
# softer legs compress deeper (~ l0 / (k l0/(m g))) into the nonlinear l0/|r| range,
# so they get STEPS_PER_HALF_PERIOD·sqrt(STIFF_REFERENCE / (k l0/(m g))) steps
SWEEP_PER_STEP = 0.25  #: largest distance moved per base step at the touchdown speed [l0]
STEP_TOL = 1e-10  #: largest accepted error estimate of one step, in units of l0 and
# sqrt(g l0), weighted by max(1, l0/|r|) near the foot [dimensionless]
STANCE_TOL = 2e-10  #: largest sum of the accepted steps' weighted estimates over a stance
MAX_HALVINGS = 16  #: a step is halved at most this many times below the base step
GROWTH_SAFETY = 0.25  #: a halved step doubles again when 2^ESTIMATE_ORDER·estimate is below
# GROWTH_SAFETY·STEP_TOL (so that the doubled step is expected to pass)
MAX_STEP_ATTEMPTS = 200_000  #: accepted + rejected steps per stance; beyond: integration_failed
ENERGY_TOL = 5e-10  #: largest stance energy error, relative to max(|E|, m g l0) (the contract
# is 1e-9; a single step at STEP_TOL may already cost 1e-10)
MAX_RESTARTS = 3  #: stance restarts with a halved base step (error sum or energy too large)
LEG_COLLAPSE = 0.05  #: the leg has collapsed (fell) at l <= LEG_COLLAPSE·l0 [fraction of l0]
EVENT_MAX_ITER = 60  #: Newton/bisection iterations to locate one event in a step
EVENT_TOL = 1e-15  #: event located when |distance| <= EVENT_TOL·(l0, or sqrt(g l0) for vx)
TAYLOR_LIMIT = 1e-4  #: finish an event with Taylor steps once rate·|Δt| is below this
# [rad]: the Taylor step's error is ~(rate·Δt)⁴/24 of the velocity scale
DIP_MARGIN = 0.05  #: a dip of an event distance inside a step is searched when the Hermite
# interpolant's minimum is below DIP_MARGIN times the distance's variation over the step
DIP_STEP_TOL = 1e-9  #: the search for a dip's minimum stops at this fraction of the step
FOOT_SHRINK = 2.0**-52  #: relative shrink of a touchdown point rounded outside |r| = l0
FOOT_ROUNDING_STEPS = 4  #: at most this many shrinks (one or two suffice)
HERMITE_MAX_ITER = 30  #: iterations on the cubic Hermite interpolant (the first guess)

# stance events, in the order that breaks exact ties (fell, reversed, liftoff)
EV_GROUND = 0  #: the mass reaches the ground: y <= 0 (fell)
EV_COLLAPSE = 1  #: the leg collapses: |r| <= LEG_COLLAPSE l0 (fell)
EV_REVERSED = 2  #: vx <= 0 (reversed)
EV_LIFTOFF = 3  #: |r| >= l0 while extending (liftoff)
N_EVENTS = 4
NO_EVENT = -1

# kernel input errors (negative codes: raised as ValueError by the wrappers)
BAD_STATE = -1  #: non-finite state
BAD_ACTION = -2  #: beta not finite or outside (0, pi)
BAD_GROUND = -3  #: non-finite ground height
BAD_SHAPE = -4  #: state or action of the wrong length (array entry point)

_REAL = types.float64
_VECTOR = types.float64[::1]  # C-contiguous: an exact match is the dispatcher's fast path

# --- named results of the compiled phases -----------------------------------------
#: one GBS step: the state (relative to the foot) and its error estimate [dimensionless]
GBSStep = namedtuple("GBSStep", ["x", "y", "vx", "vy", "error"])
#: a point on the stance trajectory (relative to the foot) [m, m/s]
Point = namedtuple("Point", ["x", "y", "vx", "vy"])
#: the signed distances to the four stance events (> 0 before each) and their rates
Distances = namedtuple("Distances", [
    "ground", "ground_rate", "collapse", "collapse_rate", "reversed", "reversed_rate",
    "liftoff", "liftoff_rate"])
#: an event located inside a step: its kind (EV_*), sub-step length s [s], the state
Event = namedtuple("Event", ["kind", "s", "x", "y", "vx", "vy"])
#: the fall, apex → touchdown: outcome code, fall time [s], touchdown state (foot frame)
Touchdown = namedtuple("Touchdown", ["code", "t_fall", "x", "y", "vx", "vy"])
#: the stance: outcome code (CODE_OK = liftoff), stance time [s], end state (foot frame),
#: the sum of the accepted steps' error estimates and how often the step was halved or
#: the stance restarted
StanceEnd = namedtuple("StanceEnd", ["code", "t", "x", "y", "vx", "vy", "error",
                                     "refinements"])
#: the rise, liftoff → apex: apex height above the foot [m], rise time [s], x advance [m]
Rise = namedtuple("Rise", ["y", "t_rise", "dx"])
#: one apex-to-apex stride (NaN where unknown): next apex (y [m] above the new ground,
#: vx [m/s]), durations [s], stride length [m], energy of the next apex [J], fall time
#: [s], the stance end state (x, y, vx, vy) relative to the foot (liftoff or failure
#: event) and the number of refinements
ApexStride = namedtuple("ApexStride", [
    "code", "y", "vx", "t_stance", "t_flight", "stride_length", "energy", "t_fall",
    "stance_end", "refinements"])
#: one touchdown-to-touchdown stride (NaN where unknown): next δ [rad], durations [s],
#: stride length [m], stance end state, refinements
TouchdownStride = namedtuple("TouchdownStride", [
    "code", "delta", "t_stance", "t_flight", "stride_length", "stance_end", "refinements"])


def spring_step(omega: float, relative_stiffness: float) -> float:
    """The spring-limited base step [s] for a leg of natural frequency ``omega`` [rad/s]
    and relative stiffness k l0/(m g): STEPS_PER_HALF_PERIOD steps per half period, more
    for soft legs (module docstring). :func:`base_step` also limits it by the sweep."""
    half_period = math.pi / omega
    softness = max(1.0, math.sqrt(STIFF_REFERENCE / relative_stiffness))
    return half_period / math.ceil(STEPS_PER_HALF_PERIOD * softness)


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
def _distances(x, y, vx, vy, w2, l0, g):
    """:func:`_distance` for all four events at once (one square root)."""
    r = math.sqrt(x * x + y * y)
    r_dot = (x * vx + y * vy) / r
    return Distances(y, vy, r - LEG_COLLAPSE * l0, r_dot, vx, w2 * (l0 / r - 1.0) * x,
                     l0 - r, -r_dot)


@njit(cache=True, error_model="numpy")
def _pick(dist, kind):
    """(distance, rate) of event ``kind`` from a Distances."""
    if kind == EV_GROUND:
        return dist.ground, dist.ground_rate
    if kind == EV_COLLAPSE:
        return dist.collapse, dist.collapse_rate
    if kind == EV_REVERSED:
        return dist.reversed, dist.reversed_rate
    return dist.liftoff, dist.liftoff_rate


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
def _locate(kind, x0, y0, vx0, vy0, d0, dd0, s_hi, x1, y1, vx1, vy1, d1, dd1, w2, l0, g,
            inv_v, rate, table):
    """Locate event ``kind`` in a step from (x0, ...) at sub-step 0 (distance d0 >= 0,
    rate dd0) to (x1, ...) at s_hi (distance d1 <= 0, rate dd1): safeguarded Newton on
    the sub-step length s with GBS steps from the step's start, finished by Taylor
    steps once rate·|Δs| < TAYLOR_LIMIT. Returns the Event."""
    tol = EVENT_TOL / inv_v if kind == EV_REVERSED else EVENT_TOL * l0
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
def _dip(kind, x0, y0, vx0, vy0, d0, dd0, s_hi, x1, y1, vx1, vy1, d1, dd1, w2, l0, g, inv_v,
         table):
    """Does the distance to event ``kind``, > 0 at both ends of a step (sub-steps 0 and
    s_hi), reach 0 in between? Only a step over which the distance falls and then
    rises can hide such a double crossing; where the Hermite interpolant's minimum
    comes within DIP_MARGIN of the distance's variation over the step of 0, the minimum
    is found by Newton's method on the distance rate. Returns an Event at a sub-step
    where the distance is <= 0 (the crossing lies before it), or of kind NO_EVENT."""
    none = Event(NO_EVENT, s_hi, x1, y1, vx1, vy1)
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
def _quiet(d0, d1):
    """True if no event can lie in the step: every distance is > 0 at its end and none
    turns from falling to rising (which could hide a dip, :func:`_dip`)."""
    return (d1.ground > 0.0 and d1.collapse > 0.0 and d1.reversed > 0.0 and d1.liftoff > 0.0
            and not (d0.ground_rate < 0.0 < d1.ground_rate)
            and not (d0.collapse_rate < 0.0 < d1.collapse_rate)
            and not (d0.reversed_rate < 0.0 < d1.reversed_rate)
            and not (d0.liftoff_rate < 0.0 < d1.liftoff_rate))


@njit(cache=True, error_model="numpy")
def _first_event(x0, y0, vx0, vy0, dist0, h, end, dist1, w2, l0, g, inv_v, rate, table):
    """The first stance event inside an accepted step of length h from (x0, ...) to the
    GBSStep ``end`` (event distances dist0, dist1 at both ends), or an Event of kind
    NO_EVENT. Events are visited in the tie order; one that has happened by the current
    first event (also inside a dip of its distance, see :func:`_dip`) is located
    before it."""
    kind = NO_EVENT
    s = h
    x, y, vx, vy = end.x, end.y, end.vx, end.vy
    if _quiet(dist0, dist1):
        return Event(kind, s, x, y, vx, vy)
    for k in range(N_EVENTS):
        d0, dd0 = _pick(dist0, k)
        if kind == NO_EVENT:
            d1, dd1 = _pick(dist1, k)
            happened = d1 <= 0.0
        else:  # at the first event found so far
            d1, dd1 = _distance(k, x, y, vx, vy, w2, l0, g)
            # a liftoff needs the leg extending: right after touchdown |r| - l0 is
            # round-off, and an event there must not be taken for a liftoff
            happened = d1 <= 0.0 and (k != EV_LIFTOFF or dd1 <= 0.0)
        s_k, xk, yk, vxk, vyk = s, x, y, vx, vy
        if not happened:
            dip = _dip(k, x0, y0, vx0, vy0, d0, dd0, s, x, y, vx, vy, d1, dd1, w2, l0, g,
                       inv_v, table)
            if dip.kind == NO_EVENT:
                continue
            s_k, xk, yk, vxk, vyk = dip.s, dip.x, dip.y, dip.vx, dip.vy
            d1, dd1 = _distance(k, xk, yk, vxk, vyk, w2, l0, g)
        ev = _locate(k, x0, y0, vx0, vy0, d0, dd0, s_k, xk, yk, vxk, vyk, d1, dd1, w2, l0, g,
                     inv_v, rate, table)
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
def _foot_point(beta, l0):
    """The mass relative to the foot at touchdown, (-l0 cos β, l0 sin β), rounded so that
    |r| <= l0: a leg one rounding error too long would pull on the mass (the massless
    leg only pushes), which decides the outcome of a touchdown with vx within 1e-15
    m/s of 0."""
    x = -l0 * math.cos(beta)
    y = l0 * math.sin(beta)
    for _ in range(FOOT_ROUNDING_STEPS):
        if math.sqrt(x * x + y * y) <= l0:
            break
        x *= 1.0 - FOOT_SHRINK
        y *= 1.0 - FOOT_SHRINK
    return Point(x, y, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def _fall(y_apex, vx_apex, beta, ground, l0, g):
    """Apex → touchdown (closed form). The hip falls from y_apex to ground + l0 sin β;
    no_touchdown if the apex is below that height."""
    nan = math.nan
    drop = y_apex - ground - l0 * math.sin(beta)  # fall height from apex to touchdown [m]
    if drop < 0.0:
        return Touchdown(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan)
    t_fall = math.sqrt(2.0 * drop / g)
    foot = _foot_point(beta, l0)
    return Touchdown(CODE_OK, t_fall, foot.x, foot.y, vx_apex, -g * t_fall)


@njit(cache=True, error_model="numpy")
def _stance_run(x, y, vx, vy, h_base, t_cap, w2, l0, g, inv_v, rate, table):
    """Stance from touchdown with base step h_base (halved locally where the error
    estimate demands), up to the first event or the time cap."""
    t = 0.0
    h = h_base
    level = 0  # h = h_base / 2**level
    refinements = 0
    error = 0.0  # sum of the accepted steps' error estimates
    grow_below = GROWTH_SAFETY * STEP_TOL / 2.0 ** ESTIMATE_ORDER
    dist = _distances(x, y, vx, vy, w2, l0, g)
    for _ in range(MAX_STEP_ATTEMPTS):
        last = t + h >= t_cap
        h_try = t_cap - t if last else h
        st = _gbs_step(x, y, vx, vy, h_try, w2, l0, g, inv_v, table)
        dist_end = _distances(st.x, st.y, st.vx, st.vy, w2, l0, g)
        # near the foot the motion is sensitive to errors like l0/|r| (a near collision
        # turns the velocity by an angle ~ its miss distance / |r|): weigh the estimate
        r_min = min(dist.collapse, dist_end.collapse) + LEG_COLLAPSE * l0
        weighted = st.error * max(1.0, l0 / r_min)
        if not (weighted <= STEP_TOL and math.isfinite(st.x + st.y + st.vx + st.vy)):
            if level == MAX_HALVINGS:
                return StanceEnd(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, error, refinements)
            h *= 0.5
            level += 1
            refinements += 1
            continue
        ev = _first_event(x, y, vx, vy, dist, h_try, st, dist_end, w2, l0, g, inv_v, rate,
                          table)
        error += weighted
        if ev.kind != NO_EVENT:
            return StanceEnd(_event_code(ev.kind), t + ev.s, ev.x, ev.y, ev.vx, ev.vy, error,
                             refinements)
        x, y, vx, vy = st.x, st.y, st.vx, st.vy
        dist = dist_end
        if last:
            return StanceEnd(CODE_NO_LIFTOFF, t_cap, x, y, vx, vy, error, refinements)
        t += h_try
        if level > 0 and weighted < grow_below:
            h *= 2.0
            level -= 1
    return StanceEnd(CODE_INTEGRATION_FAILED, t, x, y, vx, vy, error, refinements)


@njit(cache=True, error_model="numpy")
def _stance(x, y, vx, vy, w2, l0, g, h_spring, t_cap):
    """Touchdown → liftoff (|r| = l0, extending) or the first failure event.

    (x, y, vx, vy) is the touchdown state relative to the foot, with the hip
    approaching the foot. A stance whose summed step error estimates exceed STANCE_TOL,
    or whose energy is off by more than ENERGY_TOL, is redone with the base step halved
    (at most MAX_RESTARTS times). Returns the StanceEnd: the liftoff (CODE_OK) or
    failure state and the time since touchdown."""
    if vx <= 0.0:  # the touchdown instant is part of the stance
        return StanceEnd(CODE_REVERSED, 0.0, x, y, vx, vy, 0.0, 0)
    speed = math.sqrt(vx * vx + vy * vy)
    h_base = base_step(h_spring, speed, l0)
    e_td = _energy(x, y, vx, vy, w2, l0, g)
    if not (math.isfinite(e_td) and h_base > 0.0):
        return StanceEnd(CODE_INTEGRATION_FAILED, 0.0, x, y, vx, vy, 0.0, 0)
    inv_v = 1.0 / math.sqrt(g * l0)  # velocity unit of the error estimate [s/m]
    rate = max(math.sqrt(w2), speed / l0)
    e_scale = max(abs(e_td), g * l0)
    table = np.empty((N_STAGES, N_STAGES, 4))
    refinements = 0
    end = StanceEnd(CODE_INTEGRATION_FAILED, 0.0, x, y, vx, vy, 0.0, 0)
    for _ in range(MAX_RESTARTS + 1):
        end = _stance_run(x, y, vx, vy, h_base, t_cap, w2, l0, g, inv_v, rate, table)
        refinements += end.refinements
        if end.code == CODE_INTEGRATION_FAILED:
            break
        e_end = _energy(end.x, end.y, end.vx, end.vy, w2, l0, g)
        # (a stance still running at the cap has no state to certify, only its energy)
        accurate = end.error <= STANCE_TOL or end.code == CODE_NO_LIFTOFF
        if accurate and abs(e_end - e_td) <= ENERGY_TOL * e_scale:
            return StanceEnd(end.code, end.t, end.x, end.y, end.vx, end.vy, end.error,
                             refinements)
        h_base *= 0.5
        refinements += 1
    return StanceEnd(CODE_INTEGRATION_FAILED, end.t, end.x, end.y, end.vx, end.vy, end.error,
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
def apex_stride(y_apex, vx_apex, beta, ground, m, w2, l0, g, h_spring, t_cap):
    """Apex → apex: fall, stance, liftoff event, rise. Returns the ApexStride (codes < 0:
    bad input). m [kg] only scales the energy."""
    nan = math.nan
    unknown = (nan, nan, nan, nan)
    if not (math.isfinite(y_apex) and math.isfinite(vx_apex)):
        return ApexStride(BAD_STATE, nan, nan, nan, nan, nan, nan, nan, unknown, 0)
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return ApexStride(BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, unknown, 0)
    if not math.isfinite(ground):
        return ApexStride(BAD_GROUND, nan, nan, nan, nan, nan, nan, nan, unknown, 0)
    td = _fall(y_apex, vx_apex, beta, ground, l0, g)
    if td.code != CODE_OK or not _loads(td.x, td.y, td.vx, td.vy):
        return ApexStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, td.t_fall,
                          unknown, 0)
    st = _stance(td.x, td.y, td.vx, td.vy, w2, l0, g, h_spring, t_cap)
    end = (st.x, st.y, st.vx, st.vy)
    code = st.code
    if code == CODE_OK:
        code = _liftoff_code(st.vy)
    if code != CODE_OK:
        return ApexStride(code, nan, nan, st.t, nan, nan, nan, td.t_fall, end,
                          st.refinements)
    rise = _rise(st.y, st.vx, st.vy, g)
    length = vx_apex * td.t_fall + (st.x - td.x) + rise.dx
    energy = m * (0.5 * st.vx * st.vx + g * rise.y)
    if not (math.isfinite(rise.y) and math.isfinite(length) and math.isfinite(energy)):
        return ApexStride(CODE_INTEGRATION_FAILED, nan, nan, st.t, nan, nan, nan, td.t_fall,
                          end, st.refinements)
    return ApexStride(CODE_OK, rise.y, st.vx, st.t, td.t_fall + rise.t_rise, length, energy,
                      td.t_fall, end, st.refinements)


@njit(cache=True, error_model="numpy")
def apex_stride_values(y_apex, vx_apex, beta, ground, m, w2, l0, g, h_spring, t_cap):
    """:func:`apex_stride` handing back the plain tuple of its fields (the Python
    boundary; rebuilt as the ApexStride by the caller, see the module docstring)."""
    return apex_stride(y_apex, vx_apex, beta, ground, m, w2, l0, g, h_spring, t_cap)[:]


@njit((_VECTOR, _VECTOR, _REAL, _REAL, _REAL, _REAL, _REAL, _REAL, _REAL, _VECTOR),
      cache=True, error_model="numpy")
def apex_stride_arrays(state, action, ground, m, w2, l0, g, h_spring, t_cap, out):
    """:func:`apex_stride_values` for a float64 state (y, vx) and action (beta,) array,
    writing the next state (y, vx) into ``out`` (2,) (NaN on failure): the fast path of
    ``SLIP.stride``. The explicit signature compiles no other versions: any other
    argument type is a TypeError (the caller then converts and checks)."""
    if state.size != 2 or action.size != 1 or out.size != 2:
        nan = math.nan
        return ApexStride(BAD_SHAPE, nan, nan, nan, nan, nan, nan, nan, (nan, nan, nan, nan),
                          0)[:]
    r = apex_stride(state[0], state[1], action[0], ground, m, w2, l0, g, h_spring, t_cap)
    out[0] = r.y
    out[1] = r.vx
    return r[:]


@njit(cache=True, parallel=True, error_model="numpy")
def apex_batch(states, actions, grounds, m, w2, l0, g, h_spring, t_cap, out_state, out_code,
               out_t_stance, out_t_flight, out_length, out_energy, out_t_fall, out_end,
               out_refinements):
    """:func:`apex_stride` for every row, in parallel over rows (``prange``)."""
    for i in prange(states.shape[0]):
        r = apex_stride(states[i, 0], states[i, 1], actions[i, 0], grounds[i], m, w2, l0, g,
                        h_spring, t_cap)
        out_code[i] = r.code
        out_state[i, 0] = r.y
        out_state[i, 1] = r.vx
        out_t_stance[i] = r.t_stance
        out_t_flight[i] = r.t_flight
        out_length[i] = r.stride_length
        out_energy[i] = r.energy
        out_t_fall[i] = r.t_fall
        for j in range(4):
            out_end[i, j] = r.stance_end[j]
        out_refinements[i] = r.refinements


@njit(cache=True, error_model="numpy")
def touchdown_stride(delta, speed, beta, w2, l0, g, h_spring, t_cap):
    """Touchdown → touchdown on flat ground: stance, liftoff event, flight to the next
    touchdown. Returns the TouchdownStride (codes < 0: bad input)."""
    nan = math.nan
    unknown = (nan, nan, nan, nan)
    if not math.isfinite(delta):
        return TouchdownStride(BAD_STATE, nan, nan, nan, nan, unknown, 0)
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return TouchdownStride(BAD_ACTION, nan, nan, nan, nan, unknown, 0)
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    foot = _foot_point(beta, l0)
    x_td = foot.x
    y_td = foot.y
    # a rising hip at the section, or a hip not approaching the foot: no stance
    if vy > 0.0 or not _loads(x_td, y_td, vx, vy):
        return TouchdownStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, unknown, 0)
    st = _stance(x_td, y_td, vx, vy, w2, l0, g, h_spring, t_cap)
    end = (st.x, st.y, st.vx, st.vy)
    drop = nan  # fall height from the next apex to the next touchdown [m]
    code = st.code
    if code == CODE_OK:
        code = _liftoff_code(st.vy)
    if code == CODE_OK:
        # the flight from liftoff must come back down to the touchdown height
        drop = st.y + 0.5 * st.vy * st.vy / g - y_td
        if not drop >= 0.0:
            code = CODE_NO_TOUCHDOWN
    if code != CODE_OK:
        return TouchdownStride(code, nan, st.t, nan, nan, end, st.refinements)
    vy_td = math.sqrt(2.0 * g * drop)
    if not _loads(x_td, y_td, st.vx, -vy_td):
        # the next touchdown finds the hip moving away from the foot (a foot placed
        # behind the hip): no stance begins, so there is no next section state
        return TouchdownStride(CODE_NO_TOUCHDOWN, nan, st.t, nan, nan, end, st.refinements)
    t_flight = (st.vy + vy_td) / g
    return TouchdownStride(CODE_OK, math.atan2(vy_td, st.vx), st.t, t_flight,
                           (st.x - x_td) + st.vx * t_flight, end, st.refinements)


@njit(cache=True, error_model="numpy")
def touchdown_stride_values(delta, speed, beta, w2, l0, g, h_spring, t_cap):
    """:func:`touchdown_stride` handing back the plain tuple of its fields."""
    return touchdown_stride(delta, speed, beta, w2, l0, g, h_spring, t_cap)[:]


@njit(cache=True, parallel=True, error_model="numpy")
def touchdown_batch(deltas, actions, speed, w2, l0, g, h_spring, t_cap, out_state, out_code,
                    out_t_stance, out_t_flight, out_length, out_end, out_refinements):
    """:func:`touchdown_stride` for every row, in parallel over rows (``prange``)."""
    for i in prange(deltas.shape[0]):
        r = touchdown_stride(deltas[i, 0], speed, actions[i, 0], w2, l0, g, h_spring, t_cap)
        out_code[i] = r.code
        out_state[i, 0] = r.delta
        out_t_stance[i] = r.t_stance
        out_t_flight[i] = r.t_flight
        out_length[i] = r.stride_length
        for j in range(4):
            out_end[i, j] = r.stance_end[j]
        out_refinements[i] = r.refinements


@njit(cache=True, error_model="numpy")
def stance_samples(x, y, vx, vy, t_stance, n, w2, l0, g):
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
