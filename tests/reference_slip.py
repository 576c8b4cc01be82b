"""Independent slow reference for SLIP (tests and benchmarks only, never the product).

Everything is integrated with scipy's DOP853 at rtol = atol = 1e-12 and located with
its event finder: flight in Cartesian coordinates, stance in the *polar* form of
MODELS.md (l, θ about the foot), a different formulation from the compiled kernel.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

RTOL = ATOL = 1e-12


def _flight(t, s, g):
    # s = (x, y, vx, vy)
    return [s[2], s[3], 0.0, -g]


def _stance_polar(t, s, k_m, l0, g):
    # s = (l, theta, ldot, thetadot); MODELS.md SLIP stance equations
    l, th, ld, thd = s
    ldd = l * thd**2 - k_m * (l - l0) - g * math.sin(th)
    thdd = -(g * math.cos(th) + 2.0 * ld * thd) / l
    return [ld, thd, ldd, thdd]


def reference_stance(beta, vx, vy, m, k, l0, g, t_max=10.0):
    """Stance from touchdown with velocity (vx, vy); returns (t_stance, x, y, vx, vy)
    at liftoff relative to the foot, or None if the stance fails first (the horizontal
    velocity reaches 0, the mass reaches the ground, or no liftoff within t_max)."""
    # polar: x = -l cos(th), y = l sin(th) =>
    # ldot = -vx cos(th) + vy sin(th); l thdot = vx sin(th) + vy cos(th)
    th0 = beta
    ld0 = -vx * math.cos(th0) + vy * math.sin(th0)
    thd0 = (vx * math.sin(th0) + vy * math.cos(th0)) / l0

    def liftoff(t, s, *a):
        return s[0] - l0
    liftoff.terminal = True
    liftoff.direction = 1

    def reversed_(t, s, *a):  # horizontal velocity -ldot cos(th) + l thdot sin(th)
        return -s[2] * math.cos(s[1]) + s[0] * s[3] * math.sin(s[1])
    reversed_.terminal = True
    reversed_.direction = -1

    def fell(t, s, *a):  # height l sin(th) of the mass above the foot
        return s[0] * math.sin(s[1])
    fell.terminal = True
    fell.direction = -1

    sol = solve_ivp(_stance_polar, (0.0, t_max), [l0, th0, ld0, thd0], method="DOP853",
                    rtol=RTOL, atol=ATOL, events=(liftoff, reversed_, fell),
                    args=(k / m, l0, g))
    if sol.t_events[0].size == 0:  # reversed, fell, or no liftoff within t_max
        return None
    l, th, ld, thd = sol.y_events[0][0]
    t = sol.t_events[0][0]
    x = -l * math.cos(th)
    y = l * math.sin(th)
    vxl = -ld * math.cos(th) + l * thd * math.sin(th)
    vyl = ld * math.sin(th) + l * thd * math.cos(th)
    return t, x, y, vxl, vyl


def reference_apex_stride(state, beta, m=80.0, k=20_000.0, l0=1.0, g=9.81, ground=0.0):
    """Apex (y, vx) -> (next apex, t_stance, t_flight), or None if the stride fails.

    ``ground`` is the next stance's ground relative to the ground of ``state``; the
    returned apex height is measured from that new ground (the foot's level)."""
    y0, vx0 = state
    y_td = ground + l0 * math.sin(beta)
    if y0 < y_td:
        return None

    def td(t, s, g):
        return s[1] - y_td
    td.terminal = True
    td.direction = -1
    if y0 == y_td:
        vy_td, t_fall = 0.0, 0.0
    else:
        sol = solve_ivp(_flight, (0.0, 100.0), [0.0, y0, vx0, 0.0], method="DOP853",
                        rtol=RTOL, atol=ATOL, events=td, args=(g,))
        t_fall = sol.t_events[0][0]
        vy_td = sol.y_events[0][0][3]
    st = reference_stance(beta, vx0, vy_td, m, k, l0, g)
    if st is None:
        return None
    t_st, x, y, vx, vy = st
    if vy <= 0:
        return None

    def apex(t, s, g):
        return s[3]
    apex.terminal = True
    apex.direction = -1
    sol = solve_ivp(_flight, (0.0, 100.0), [x, y, vx, vy], method="DOP853",
                    rtol=RTOL, atol=ATOL, events=apex, args=(g,))
    ya = sol.y_events[0][0][1]
    t_rise = sol.t_events[0][0]
    return np.array([ya, vx]), t_st, t_fall + t_rise
