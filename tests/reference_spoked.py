"""Independent slow reference for the flywheel SLIP and the spoked runner (tests and
benchmarks only, never the product path).

Formulation, deliberately other than the compiled kernel's:

- stance in *polar* coordinates (l, θ) about the foot, the equations of motion derived
  here by sympy from the Lagrangian of docs/models.md ("Spoked runner")
  L = ½ m (l̇² + l² θ̇²) + ½ I θ̇² − ½ k κ (l − l0)² − m g l sin θ
  (the kernel integrates a hand-derived Cartesian form);
- flight integrated numerically (Cartesian hub plus body angle), not in closed form;
- the touchdown impact as a vector impulse along the tangent t̂ ⟂ r, sized so that the
  angular momentum about the foot, m (r × v) + I ω, is conserved and the body then
  spins at (r × v⁺)/l0² (the kernel uses the closed form of docs/models.md);
- every event (touchdown, liftoff, hub at the ground, leg collapse, reversal, other
  spokes' tips) through solve_ivp's event finder (DOP853, rtol = atol = 1e-12, flight
  steps capped so a brief crossing cannot hide between two steps), then refined by
  bisection on fresh integrations from the last step before the event, so the event
  time is located to round-off on the integrator itself rather than its interpolant.

Outcomes use the names of slip_envs.models.base.FAILURES; a success returns the next
section state.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

RTOL = ATOL = 1e-12
FLIGHT_MAX_STEP = 2e-3  #: s, flight step cap of the event search
STANCE_MAX_STEP = 5e-3  #: s
MAX_REBOUNDS = 50  #: maxima of the leg length within one stance followed past [-]
COLLAPSE = 0.05  #: l0 fraction
T_MAX = 20.0  #: s, integration horizon of every phase
BISECT = 200  #: bisection iterations of the event refinement


@functools.lru_cache(maxsize=1)
def _polar_rhs():
    """(l, θ, l̇, θ̇, m, k, l0, g, I) -> (l̈, θ̈) from the Lagrangian (sympy)."""
    t = sp.symbols("t")
    m, k, l0, g, I = sp.symbols("m k l0 g I", positive=True)
    l = sp.Function("l")(t)
    th = sp.Function("theta")(t)
    L = (sp.Rational(1, 2) * m * (l.diff(t) ** 2 + l ** 2 * th.diff(t) ** 2)
         + sp.Rational(1, 2) * I * th.diff(t) ** 2
         - sp.Rational(1, 2) * k * (l - l0) ** 2 - m * g * l * sp.sin(th))
    eqs = [sp.diff(L.diff(q.diff(t)), t) - L.diff(q) for q in (l, th)]
    ldd, thdd = sp.symbols("ldd thdd")
    L_, T_, LD, TD = sp.symbols("L T LD TD")
    subs = {l.diff(t, 2): ldd, th.diff(t, 2): thdd}
    eqs = [e.subs(subs) for e in eqs]
    subs2 = {l.diff(t): LD, th.diff(t): TD}
    eqs = [e.subs(subs2).subs({l: L_, th: T_}) for e in eqs]
    sol = sp.solve(eqs, [ldd, thdd], dict=True)[0]
    return sp.lambdify((L_, T_, LD, TD, m, k, l0, g, I), [sol[ldd], sol[thdd]], "math")


@dataclass(frozen=True)
class Phys:
    m: float = 80.0
    k: float = 20_000.0
    l0: float = 1.0
    g: float = 9.81
    r_g: float = 0.2
    d: int = 6

    @property
    def I(self) -> float:  # noqa: E743
        return self.m * self.r_g ** 2


def _refine(fun, t0, y0, t_hit, event, args=()):
    """Locate the zero of ``event`` between t0 (event > 0) and about t_hit by bisection on
    fresh integrations from (t0, y0). Returns (t, y) with event(t, y) <= 0."""

    def state(t):
        if t == t0:
            return np.asarray(y0, dtype=float)
        s = solve_ivp(fun, (t0, t), y0, method="DOP853", rtol=RTOL, atol=ATOL, args=args)
        return s.y[:, -1]

    lo, hi = t0, t_hit
    y_hi = state(hi)
    grow = max(1e-12, 1e-9 * abs(t_hit - t0))
    tries = 0
    while event(hi, y_hi, *args) > 0.0 and tries < 60:
        hi += grow
        grow *= 2.0
        y_hi = state(hi)
        tries += 1
    for _ in range(BISECT):
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            break
        y_mid = state(mid)
        if event(mid, y_mid, *args) > 0.0:
            lo = mid
        else:
            hi, y_hi = mid, y_mid
    return hi, y_hi


def _run(fun, y0, events, max_step, args=(), start=None):
    """Integrate until the first terminal event; returns (index of the event, t, y) after
    the bisection refinement, with ties broken by the order of ``events`` (an event at or
    below zero at the stop counts). Index None if no event within T_MAX. If ``start`` is
    a list, the (t, y) the refinement restarted from is appended to it."""
    for e in events:
        e.terminal = True
    sol = solve_ivp(fun, (0.0, T_MAX), y0, method="DOP853", rtol=RTOL, atol=ATOL,
                    events=events, max_step=max_step, args=args, dense_output=False)
    hits = [(ev[0], i) for i, ev in enumerate(sol.t_events) if ev.size]
    if not hits:
        return None, sol.t[-1], sol.y[:, -1]
    t_hit, idx = min(hits)
    # restart from the last step before the event
    j = int(np.searchsorted(sol.t, t_hit)) - 1
    j = max(j, 0)
    while j > 0 and sol.t[j] >= t_hit:
        j -= 1
    t0, ys = sol.t[j], sol.y[:, j]
    if start is not None:
        start.append((t0, ys))
    t, y = _refine(fun, t0, ys, t_hit, events[idx], args)
    for i, e in enumerate(events):  # ties: the first in priority order at/below zero
        if e(t, y, *args) <= 0.0 and (i < idx):
            return i, t, y
    return idx, t, y


# --- phases -------------------------------------------------------------------------------
def _flight(t, s, g, om):
    # s = (x, y, vx, vy, phi)
    return [s[2], s[3], 0.0, -g, om]


def _stance(t, s, m, k, l0, g, I):
    ldd, thdd = _polar_rhs()(s[0], s[1], s[2], s[3], m, k, l0, g, I)
    return [s[2], s[3], ldd, thdd]


def impact(r, v, omega, m, I, l0):
    """Velocity and spin after the foot at the origin is pinned with the hub at r
    (|r| = l0): tangential impulse, angular momentum about the foot conserved."""
    r = np.asarray(r, float)
    v = np.asarray(v, float)
    that = np.array([r[1], -r[0]]) / l0  # direction of increasing θ
    c = r[1] * v[0] - r[0] * v[1]  # (r × v) in the sense of θ = l0 v·t̂
    c_new = (m * c + I * omega) / (m + I / l0 ** 2)
    impulse = m * (c_new - c) / l0
    v_new = v + impulse / m * that
    loss = 0.5 * m * (v @ v) + 0.5 * I * omega ** 2 - 0.5 * m * (v_new @ v_new) \
        - 0.5 * I * (c_new / l0 ** 2) ** 2
    return v_new, c_new / l0 ** 2, loss


def stance(theta, v, omega, p: Phys, kappa=1.0, mode="flywheel"):
    """Touchdown at leg angle θ with hub velocity v and spin ω before the impact, to the
    first stance event. Returns (outcome, t_stance, (x, y, vx, vy) relative to the foot
    at the end, loss). mode: "flywheel" (reversed: vx <= 0) or "spoked" (θ̇ <= 0, and
    the other spokes' tips)."""
    l0 = p.l0
    r = np.array([-l0 * math.cos(theta), l0 * math.sin(theta)])
    v_new, th_dot, loss = impact(r, v, omega, p.m, p.I, l0)
    l_dot = (r @ v_new) / l0
    if l_dot >= 0.0:
        return "no_touchdown", math.nan, None, loss
    if (v_new[0] if mode == "flywheel" else th_dot) <= 0.0:
        return "reversed", 0.0, None, loss
    if mode == "spoked":
        # another spoke's tip already at or below the stance ground at the touchdown (a
        # spoke over lower ground behind a step, say): two spokes stand at once. The
        # events below see only crossings from above, so this is checked here.
        for i in range(1, p.d):
            if l0 * math.sin(theta) - l0 * math.sin(theta - 2.0 * math.pi * i / p.d) <= 0.0:
                return "double_support", 0.0, None, loss
    args = (p.m, p.k * kappa, l0, p.g, p.I)

    def fell(t, s, *a):
        return s[0] * math.sin(s[1])

    def collapse(t, s, *a):
        return s[0] - COLLAPSE * l0

    def reversed_(t, s, *a):
        if mode == "flywheel":
            return -s[2] * math.cos(s[1]) + s[0] * s[3] * math.sin(s[1])
        return s[3]

    spokes = []
    if mode == "spoked":
        for i in range(1, p.d):
            a = 2.0 * math.pi * i / p.d

            def tip(t, s, *aa, a=a):
                return s[0] * math.sin(s[1]) - l0 * math.sin(s[1] - a)
            spokes.append(tip)

    def liftoff(t, s, *a):
        # negative once the leg is longer than l0 after the first instant of stance
        return l0 - s[0] if t > 0.0 else 1.0

    def longest(t, s, *a):  # l' from + to -: a maximum of the leg length (l' <= 0 at the
        return s[2] if t > 0.0 else -1.0  # start of every segment, so none at t = 0

    events = [fell, collapse, reversed_] + spokes + [liftoff]
    for e in events + [longest]:
        e.direction = -1
    # A grazing liftoff (the leg back at l0 for a millisecond inside one step, then the
    # spring pulling it short again) gives liftoff no sign change at the steps' ends.
    # It leaves a maximum of l behind it, past l0: such a stop is refined back to the
    # crossing. A maximum short of l0 is a rebound within stance: go on from it.
    y = [l0, theta, l_dot, th_dot]
    t_done = 0.0
    for _ in range(MAX_REBOUNDS):
        start = []
        idx, t, y = _run(_stance, y, events + [longest], STANCE_MAX_STEP, args, start)
        if idx is None:
            return "no_liftoff", t_done + t, None, loss
        if idx == len(events):  # a maximum of l short of l0
            t_done += t
            continue
        if events[idx] is liftoff and y[2] <= 0.0:  # stopped at a maximum past l0
            t, y = _refine(_stance, start[0][0], start[0][1], t, liftoff, args)
        t = t_done + t
        break
    else:
        return "no_liftoff", t_done, None, loss
    name = events[idx]
    if name is fell or name is collapse:
        out = "fell"
    elif name is reversed_:
        out = "reversed"
    elif name is liftoff:
        out = None
    else:
        out = "double_support"
    l, th, ld, thd = y
    x = -l * math.cos(th)
    yy = l * math.sin(th)
    vx = -ld * math.cos(th) + l * thd * math.sin(th)
    vy = ld * math.sin(th) + l * thd * math.cos(th)
    return out, t, (x, yy, vx, vy), loss


def flywheel_apex_stride(state, beta, p: Phys, ground=0.0):
    """Flywheel SLIP apex (y, vx, ω) -> (outcome, next apex or None, t_stance, t_flight,
    impact loss [J])."""
    y0, vx0, om = state
    y_td = ground + p.l0 * math.sin(beta)
    if y0 < y_td:
        return "no_touchdown", None, math.nan, math.nan, math.nan

    def td(t, s, g, om):
        return s[1] - y_td
    td.direction = -1
    if y0 == y_td:
        t_fall, v = 0.0, np.array([vx0, 0.0])
    else:
        idx, t_fall, s = _run(_flight, [0.0, y0, vx0, 0.0, 0.0], [td], FLIGHT_MAX_STEP,
                              (p.g, om))
        v = np.array([s[2], s[3]])
    out, t_st, lo, loss = stance(beta, v, om, p, mode="flywheel")
    if out is not None:
        return out, None, t_st, math.nan, loss
    x, y, vx, vy = lo
    if vy <= 0.0:
        return "no_flight", None, t_st, math.nan, loss
    om_lo = (y * vx - x * vy) / (x * x + y * y)

    def apex(t, s, g, om):
        return s[3]
    apex.direction = -1
    idx, t_rise, s = _run(_flight, [x, y, vx, vy, 0.0], [apex], FLIGHT_MAX_STEP, (p.g, om_lo))
    return None, np.array([s[1], s[2], om_lo]), t_st, t_fall + t_rise, loss


def spoked_stride(state, kappa, p: Phys, ground=0.0):
    """Spoked runner liftoff (θ, l̇, θ̇) -> (outcome, next liftoff state or None, t_stance,
    t_flight, spoke that landed, impact loss [J])."""
    th, ld, thd = state
    l0, g, d = p.l0, p.g, p.d
    x0, y0 = -l0 * math.cos(th), l0 * math.sin(th)
    vx0 = -ld * math.cos(th) + l0 * thd * math.sin(th)
    vy0 = ld * math.sin(th) + l0 * thd * math.cos(th)
    floor = max(0.0, ground)
    if y0 <= ground:
        return "fell", None, math.nan, math.nan, -1, math.nan
    for i in range(1, d):
        if y0 - l0 * math.sin(th - 2 * math.pi * i / d) <= floor:
            return "double_support", None, math.nan, math.nan, i, math.nan

    def hub(t, s, g, om):
        return s[1] - ground

    tips = []
    for i in range(d):
        a = 2.0 * math.pi * i / d

        def tip(t, s, g, om, a=a, i=i):
            # spoke 0 is over the ground it left until the body has turned half a turn
            lev = 0.0 if (i == 0 and abs(s[4] - th) < math.pi) else ground
            return s[1] - lev - l0 * math.sin(s[4] - a) if t > 0.0 else 1.0
        tips.append(tip)
    events = [hub] + tips
    for e in events:
        e.direction = -1
    idx, t_fl, s = _run(_flight, [x0, y0, vx0, vy0, th], events, FLIGHT_MAX_STEP, (g, thd))
    if idx is None:
        return "integration_failed", None, math.nan, math.nan, -1, math.nan
    if idx == 0:
        return "fell", None, math.nan, math.nan, -1, math.nan
    spoke = idx - 1
    if spoke == 0:
        if abs(s[4] - th) < math.pi:
            return "no_flight", None, math.nan, math.nan, 0, math.nan
        spoke = d  # the same spoke after a turn
    psi = s[4] - 2.0 * math.pi * spoke / d
    out, t_st, lo, loss = stance(psi, np.array([s[2], s[3]]), thd, p, kappa, mode="spoked")
    if out is not None:
        return out, None, t_st, math.nan, spoke, loss
    x, y, vx, vy = lo
    r2 = x * x + y * y
    new = np.array([math.atan2(y, -x), (x * vx + y * vy) / math.sqrt(r2), (y * vx - x * vy) / r2])
    return None, new, t_st, t_fl, spoke, loss
