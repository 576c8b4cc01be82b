"""Independent slow reference for SLIP (tests and benchmarks only, never the product).

Stance is integrated with scipy's DOP853 at rtol = atol = 1e-12 in the *polar* form of
docs/models.md (l, θ about the foot), a different formulation from the compiled kernel,
and its events located with scipy's event finder (plus a scan of the dense output for
events that come and go within one solver step). The rise to the apex is integrated
too; the fall to touchdown is the exact parabola.

The outcome rules are the project's failure vocabulary (models/base.py), written out
here on their own:

- ``no_touchdown``: the apex (apex section) is below the touchdown height
  ground + l0 sin β, or the hip rises at the touchdown section (δ < 0), or at touchdown
  the leg length rate l̇ = -vx cos β + vy sin β is >= 0 (the hip is not approaching the
  foot, so the massless leg cannot load);
- in stance, the first event in time decides: ``fell`` (height l sin θ <= 0, or the leg
  collapses to l <= 5 % of l0), ``reversed`` (vx <= 0, the touchdown instant included),
  liftoff (l = l0, extending); exact ties in the order fell, reversed, liftoff;
  ``no_liftoff`` if none happens within the stance time cap;
- ``no_flight``: vy <= 0 at liftoff; on the touchdown section also ``no_touchdown``
  when the next flight's apex is below the touchdown height.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

RTOL = ATOL = 1e-12
COLLAPSE = 0.05  #: leg collapse: l <= COLLAPSE * l0 is "fell" [fraction of l0]
T_MAX_DEFAULT = 10.0  #: stance time limit when no cap is given [s]
FLIGHT_T_MAX = 1e3  #: time limit for a flight phase [s]
SCAN_PER_STEP = 32  #: samples of the dense output per solver step, scanned for missed events


@dataclass
class RefStride:
    """Outcome of one reference stride: failure name (None = success), the next section
    state (NaN on failure), t_stance [s] (time to the failure event in stance, NaN if no
    stance began), t_flight [s] (NaN on failure), the stance end state relative to the
    foot (x, y, vx, vy) and the touchdown state (x, y, vx, vy)."""

    failure: str | None
    state: np.ndarray
    t_stance: float
    t_flight: float
    stance_end: tuple[float, float, float, float] | None = None
    touchdown: tuple[float, float, float, float] | None = None


def _flight(t, s, g):
    # s = (x, y, vx, vy)
    return [s[2], s[3], 0.0, -g]


def _stance_polar(t, s, k_m, l0, g):
    # s = (l, theta, ldot, thetadot); docs/models.md SLIP stance equations
    l, th, ld, thd = s
    ldd = l * thd**2 - k_m * (l - l0) - g * math.sin(th)
    thdd = -(g * math.cos(th) + 2.0 * ld * thd) / l
    return [ld, thd, ldd, thdd]


def _cartesian(s):
    l, th, ld, thd = s
    return (-l * math.cos(th), l * math.sin(th),
            -ld * math.cos(th) + l * thd * math.sin(th),
            ld * math.sin(th) + l * thd * math.cos(th))


def _brief_crossing(sol, value, rate, t_end, inclusive):
    """The time of a crossing of ``value`` from < 0 to >= 0 that came back within one
    solver step (missed by the event finder), before ``t_end``, or None.

    Such a crossing leaves a maximum of ``value`` inside the step: ``rate`` (its time
    derivative) changes sign from + to - across it. If ``value`` has passed 0 at that
    maximum (``inclusive``: or reached it), the crossing lies between the step's start
    and the maximum. Only the first such step counts."""
    d = np.array([rate(sol.y[:, j]) for j in range(sol.t.size)])
    for j in np.flatnonzero((d[:-1] > 0.0) & (d[1:] <= 0.0)):
        a, b = sol.t[j], sol.t[j + 1]
        if a >= t_end:
            return None
        if value(sol.y[:, j]) >= 0.0:
            continue
        t_x = brentq(lambda t: rate(sol.sol(t)), a, b, xtol=1e-15,
                     rtol=4 * np.finfo(float).eps)
        v_x = value(sol.sol(t_x))
        if v_x > 0.0 or (inclusive and v_x == 0.0):
            t_ev = brentq(lambda t: value(sol.sol(t)), a, t_x, xtol=1e-15,
                          rtol=4 * np.finfo(float).eps)
            return t_ev if t_ev < t_end else None
        return None
    return None


def stance_outcome(beta, vx, vy, m, k, l0, g, t_max=T_MAX_DEFAULT):
    """Stance from touchdown (leg l0 at angle beta) with velocity (vx, vy).

    Returns (outcome, t, (x, y, vx, vy) at the end relative to the foot), outcome one
    of "liftoff", "no_touchdown", "fell", "reversed", "no_liftoff"; t is NaN for
    no_touchdown."""
    th0 = beta
    ld0 = -vx * math.cos(th0) + vy * math.sin(th0)
    thd0 = (vx * math.sin(th0) + vy * math.cos(th0)) / l0
    start = (-l0 * math.cos(th0), l0 * math.sin(th0), vx, vy)
    if ld0 >= 0.0:
        return "no_touchdown", math.nan, start
    if vx <= 0.0:
        return "reversed", 0.0, start

    def liftoff(t, s, *a):
        # liftoff is l = l0 *while extending*: while the leg shortens (l' <= 0, also at
        # touchdown, where l = l0 up to round-off) report "not yet"
        return s[0] - l0 if s[2] > 0.0 else -1.0

    def reversed_(t, s, *a):  # horizontal velocity -ldot cos(th) + l thdot sin(th)
        if t == 0.0:  # exact at touchdown: the polar form may round a tiny vx > 0 below 0
            return vx
        return -s[2] * math.cos(s[1]) + s[0] * s[3] * math.sin(s[1])

    def fell(t, s, *a):  # height l sin(th) of the mass above the foot
        return s[0] * math.sin(s[1])

    def collapse(t, s, *a):
        return s[0] - COLLAPSE * l0

    events = (fell, collapse, reversed_, liftoff)  # tie order: fell, reversed, liftoff
    names = ("fell", "fell", "reversed", "liftoff")
    directions = (-1, -1, -1, 1)
    for ev, direction in zip(events, directions):
        ev.terminal, ev.direction = True, direction
    sol = solve_ivp(_stance_polar, (0.0, t_max), [l0, th0, ld0, thd0], method="DOP853",
                    rtol=RTOL, atol=ATOL, events=events, args=(k / m, l0, g),
                    dense_output=True)
    found = [(sol.t_events[i][0], i) for i in range(len(events)) if sol.t_events[i].size]
    t_end = min(found)[0] if found else t_max
    # The event finder only sees sign changes between the solver's steps: an event
    # function that dips through zero and back within one step (a short lift of the
    # leg above l0, a brief reversal) is missed. Scan the dense output finely for them.
    t_grid = np.concatenate([np.linspace(a, b, SCAN_PER_STEP, endpoint=False)
                             for a, b in zip(sol.t[:-1], sol.t[1:])] + [[sol.t[-1]]])
    t_grid = t_grid[(t_grid > 0.0) & (t_grid <= t_end)]
    if t_grid.size:
        l, th, ld, thd = sol.sol(t_grid)
        values = (l * np.sin(th), l - COLLAPSE * l0,
                  -ld * np.cos(th) + l * thd * np.sin(th), np.where(ld > 0.0, l - l0, -1.0))
        for i, ev in enumerate(events):
            past = np.flatnonzero(values[i] * directions[i] >= 0.0)
            if past.size and (not found or t_grid[past[0]] < min(found)[0]):
                j = past[0]
                a = t_grid[j - 1] if j > 0 else 0.0
                fa = ev(a, sol.sol(a))
                if fa * directions[i] < 0.0:
                    t_ev = brentq(lambda t: ev(t, sol.sol(t)), a, t_grid[j], xtol=1e-15,
                                  rtol=4 * np.finfo(float).eps)
                    found = [f for f in found if f[0] < t_ev] + [(t_ev, i)]
    # A grazing liftoff can be shorter than the scan's spacing (the leg stretching 2e-6 l0
    # past its rest length for 1 ms inside a 90 ms step), and so can a brief reversal (vx
    # dipping to <= 0 and, with the leg pulling after a liftoff the solver's step carried
    # past, rising again). Both leave a trace at the steps' ends: the rate of the event's
    # quantity changes sign across the step (a maximum of l: l' from + to -; a minimum of
    # vx: a_x = -k/m (l0 - l) cos(theta) from - to +).
    def vx_of(y):
        return -y[2] * np.cos(y[1]) + y[0] * y[3] * np.sin(y[1])

    def ax_of(y):
        return -(k / m) * (l0 - y[0]) * np.cos(y[1])

    for i, value, rate, inclusive in (
            (3, lambda y: y[0] - l0, lambda y: y[2], False),  # liftoff: l - l0 up through 0
            (2, lambda y: -vx_of(y), lambda y: -ax_of(y), True)):  # reversed: vx down to 0
        t_ev = _brief_crossing(sol, value, rate, min(found)[0] if found else t_max,
                               inclusive)
        if t_ev is not None:
            found = [f for f in found if f[0] < t_ev] + [(t_ev, i)]
    if not found:
        return "no_liftoff", t_max, _cartesian(sol.y[:, -1])
    t, i = min(found)
    state = sol.y_events[i][0] if sol.t_events[i].size and sol.t_events[i][0] == t \
        else sol.sol(t)
    return names[i], t, _cartesian(state)


def reference_stance(beta, vx, vy, m, k, l0, g, t_max=T_MAX_DEFAULT):
    """Stance from touchdown with velocity (vx, vy); returns (t_stance, x, y, vx, vy)
    at liftoff relative to the foot, or None if the stance fails first."""
    outcome, t, end = stance_outcome(beta, vx, vy, m, k, l0, g, t_max)
    if outcome != "liftoff":
        return None
    return (t, *end)


def _fall(drop, g):
    """Ballistic fall from an apex through the height ``drop`` >= 0 [m]: (t_fall, vy_td).
    Closed form: an integrator's absolute tolerance would swamp the touchdown speed of
    a grazing drop (sqrt(2 g d) for a drop d of 1e-15 m is 1.4e-7 m/s)."""
    t_fall = math.sqrt(2.0 * drop / g)
    return t_fall, -g * t_fall


def _rise(x, y, vx, vy, g):
    """Ballistic rise from liftoff to the apex: (apex height, t_rise), integrated."""
    def apex(t, s, g):
        return s[3]
    apex.terminal = True
    apex.direction = -1
    sol = solve_ivp(_flight, (0.0, FLIGHT_T_MAX), [x, y, vx, vy], method="DOP853",
                    rtol=RTOL, atol=ATOL, events=apex, args=(g,))
    return sol.y_events[0][0][1], sol.t_events[0][0]


def reference_apex(state, beta, m=80.0, k=20_000.0, l0=1.0, g=9.81, ground=0.0,
                   t_cap=T_MAX_DEFAULT) -> RefStride:
    """Apex (y, vx) -> next apex, with the failure name of the first event.

    ``ground`` is the next stance's ground relative to the ground of ``state``; the
    returned apex height is measured from that new ground (the foot's level)."""
    nan2 = np.full(2, np.nan)
    y0, vx0 = float(state[0]), float(state[1])
    drop = y0 - ground - l0 * math.sin(beta)  # apex above the touchdown height [m]
    if drop < 0.0:
        return RefStride("no_touchdown", nan2, math.nan, math.nan)
    t_fall, vy_td = _fall(drop, g)
    td = (-l0 * math.cos(beta), l0 * math.sin(beta), vx0, vy_td)
    outcome, t_st, end = stance_outcome(beta, vx0, vy_td, m, k, l0, g, t_cap)
    if outcome != "liftoff":
        return RefStride(outcome, nan2, t_st, math.nan, end, td)
    x, y, vx, vy = end
    if vy <= 0.0:
        return RefStride("no_flight", nan2, t_st, math.nan, end, td)
    ya, t_rise = _rise(x, y, vx, vy, g)
    return RefStride(None, np.array([ya, vx]), t_st, t_fall + t_rise, end, td)


def reference_touchdown(delta, speed, beta, m=80.0, k=20_000.0, l0=1.0, g=9.81,
                        t_cap=T_MAX_DEFAULT) -> RefStride:
    """Touchdown section: delta (velocity angle below the horizontal) at ``speed`` ->
    the next touchdown's delta, on flat ground."""
    nan1 = np.full(1, np.nan)
    vx0 = speed * math.cos(delta)
    vy0 = -speed * math.sin(delta)
    if vy0 > 0.0:
        return RefStride("no_touchdown", nan1, math.nan, math.nan)
    td = (-l0 * math.cos(beta), l0 * math.sin(beta), vx0, vy0)
    outcome, t_st, end = stance_outcome(beta, vx0, vy0, m, k, l0, g, t_cap)
    if outcome != "liftoff":
        return RefStride(outcome, nan1, t_st, math.nan, end, td)
    x, y, vx, vy = end
    if vy <= 0.0:
        return RefStride("no_flight", nan1, t_st, math.nan, end, td)
    y_td = l0 * math.sin(beta)
    ya, t_rise = _rise(x, y, vx, vy, g)
    if ya < y_td:
        return RefStride("no_touchdown", nan1, t_st, math.nan, end, td)
    t_fall, vy_td = _fall(ya - y_td, g)
    if -l0 * math.cos(beta) * vx + y_td * vy_td >= 0.0:
        # at the next touchdown the hip moves away from the foot: no stance begins
        return RefStride("no_touchdown", nan1, t_st, math.nan, end, td)
    return RefStride(None, np.array([math.atan2(-vy_td, vx)]), t_st, t_rise + t_fall,
                     end, td)


def reference_apex_stride(state, beta, m=80.0, k=20_000.0, l0=1.0, g=9.81, ground=0.0):
    """Apex (y, vx) -> (next apex, t_stance, t_flight), or None if the stride fails."""
    r = reference_apex(state, beta, m, k, l0, g, ground)
    if r.failure is not None:
        return None
    return r.state, r.t_stance, r.t_flight
