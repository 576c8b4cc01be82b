"""Adapters from the fuzzer to the scipy reference of the flywheel SLIP and the spoked
runner, ``tests/reference_spoked.py`` (polar Lagrangian stance derived by sympy,
DOP853 at rtol = atol = 1e-12, events refined by bisection on fresh integrations).

* FlywheelSLIP (apex section): the fall to touchdown is the exact parabola (the hub
  cannot meet the ground before the touchdown height l0 sin(beta) > 0 above it), the
  stance and its events are the reference's ``stance`` (touchdown impact included), the
  rise to the next apex is the exact parabola again.
* SpokedRunner (liftoff section): the flight in closed form (the hub's parabola and
  every spoke tip's height, whose first crossings ``oracle.first_crossing`` finds
  rigorously however fast the body spins: a fixed-step scan, the reference's own flight,
  misses brief crossings at fast spins), then the reference's ``stance`` (impact, the
  stance spoke's events and the other spokes' tips).

Both add near-tie margins computed in closed form at the section, at the touchdown and
at the deciding stance event (another event function within ``references.NEAR_TIE``
natural units of zero there), and decline (``UNDECIDED``) where the reference's horizon
``reference_spoked.T_MAX`` or its cost would end the run early.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import oracle
from .references import NEAR_TIE, RefResult, _call, _module, failure, undecided

#: flights with heights beyond this many l0, or turns beyond this many rad, are not
#: compared: round-off in them exceeds the tie margin (the model fails them) [-]
FLIGHT_ROUNDOFF_SCALE = 1e6

RANGE = 1e12  #: heights, speeds and spins beyond this many natural units (l0, sqrt(g l0),
# sqrt(g/l0)) are declined: the reference's fixed tolerances and event search are for
# motions on the scale of the leg (the model's own checks still run on every stride)
SPIN_IMPULSE = 1e6  #: a touchdown whose spin alone gives the hub a tangential speed beyond
# this many natural speed units is declined: the reference's impact adds the tangential
# impulse to the velocity vector, and its round-off (~1e-16 of that speed) then decides
# the sign of l_dot (a closed-form l_dot, unchanged by the impact, is not the reference's)


def _spin_speed(p: Any, omega: float) -> float:
    """|tangential hub speed| [m/s] the body spin ω alone gives at touchdown:
    r_g² |ω| l0 / (l0² + r_g²)."""
    rg2 = p.r_g * p.r_g
    return rg2 * abs(omega) * p.l0 / (p.l0 * p.l0 + rg2)


def _in_range(p: Any, lengths, speeds, rates) -> bool:
    """Every value within RANGE natural units (l0, sqrt(g l0), sqrt(g/l0))."""
    lim = (RANGE * p.l0, RANGE * math.sqrt(p.g * p.l0), RANGE * math.sqrt(p.g / p.l0))
    return all(abs(v) < lim[i] for i, vals in enumerate((lengths, speeds, rates))
               for v in vals)


def _phys(ref: Any, p: Any, d: int = 6):
    return ref.Phys(m=p.m, k=p.k, l0=p.l0, g=p.g, r_g=p.r_g, d=d)


def _stance_cap(p: Any, kappa: float = 1.0) -> float:
    """The models' default stance time cap [s] (STANCE_CAP_HALF_PERIODS half periods)."""
    from slip_envs.models.flywheel import STANCE_CAP_HALF_PERIODS
    return STANCE_CAP_HALF_PERIODS * math.pi / math.sqrt(p.k * kappa / p.m)


def _stance_margin(x: float, y: float, vx: float, vy: float, l0: float, v_unit: float,
                   mode: str, spokes: list[float], outcome: str | None) -> float:
    """Smallest value (natural units) at the hub state (x, y, vx, vy) relative to the
    foot of the stance event functions other than those of ``outcome`` (None: liftoff):
    hub height and leg collapse (fell), reversal, liftoff, other spokes' tips
    (double_support)."""
    l = math.hypot(x, y)
    th = math.atan2(y, -x)
    thd = (y * vx - x * vy) / (l * l)
    vals = {"fell": min(y / l0, (l - 0.05 * l0) / l0), None: abs(l0 - l) / l0,
            "reversed": (vx if mode == "flywheel" else l0 * thd) / v_unit,
            "double_support": min([(y - l0 * math.sin(th - a)) / l0 for a in spokes],
                                  default=math.inf)}
    return min(abs(v) for k, v in vals.items() if k != outcome)


def flywheel_apex(model: Any, state: np.ndarray, action: np.ndarray,
                  ground: float) -> RefResult:
    """FlywheelSLIP apex (y, vx, omega) -> next apex by reference_spoked.stance."""
    ref = _module("reference_spoked")
    p = model.params
    y, vx, om = (float(v) for v in state)
    beta = float(action[0])
    l0, g = p.l0, p.g
    if not _in_range(p, (y, ground), (vx,), (om,)):
        return undecided("state beyond the reference's range")
    drop = y - ground - l0 * math.sin(beta)
    tie = abs(drop) <= NEAR_TIE * l0
    if drop < 0.0:
        return failure("no_touchdown", near_tie=tie, note="the apex is below the touchdown "
                       "height (closed form)")
    vy = -math.sqrt(2.0 * g * drop)
    v_unit = max(math.sqrt(g * l0), math.hypot(vx, vy))
    if _spin_speed(p, om) > SPIN_IMPULSE * v_unit:
        return undecided("the spin's touchdown impulse is beyond the reference's round-off")
    # the impact (as the reference computes it) decides no_touchdown / reversed at once;
    # their margins in closed form
    c, s = math.cos(beta), math.sin(beta)
    l_dot = -vx * c + vy * s
    rg2 = p.r_g * p.r_g
    th_dot = (l0 * (vx * s + vy * c) + rg2 * om) / (l0 * l0 + rg2)
    vx_new = -l_dot * c + l0 * th_dot * s
    tie = tie or abs(l_dot) <= NEAR_TIE * v_unit or abs(vx_new) <= NEAR_TIE * v_unit
    out = _call(ref.stance, beta, np.array([vx, vy]), om, _phys(ref, p), 1.0, "flywheel")
    if isinstance(out, RefResult):
        return out
    name, t_st, end, _ = out
    if name == "no_liftoff":  # no event within the reference's horizon T_MAX
        if _stance_cap(p) > t_st:
            return undecided("no stance event within the reference's horizon, which ends "
                             "before the model's stance cap")
        return failure("no_liftoff", t_event=float(t_st), near_tie=tie)
    if end is not None:
        tie = tie or _stance_margin(*end, l0, v_unit, "flywheel", [], name) <= NEAR_TIE
    if name is not None:
        return failure(name, t_event=float(t_st) if math.isfinite(t_st) else math.nan,
                       near_tie=tie)
    x_lo, y_lo, vx_lo, vy_lo = end
    tie = tie or abs(vy_lo) <= NEAR_TIE * v_unit
    if vy_lo <= 0.0:
        return failure("no_flight", t_event=float(t_st), near_tie=tie)
    om_lo = (y_lo * vx_lo - x_lo * vy_lo) / (x_lo * x_lo + y_lo * y_lo)
    apex = np.array([y_lo + 0.5 * vy_lo * vy_lo / g, vx_lo, om_lo])
    return RefResult(frozenset({None}), apex, t_event=float(t_st), near_tie=tie)


def _lifted_tip(ld: float, s: float, c: float, w: float, l0: float, g: float):
    """Height [m] above the ground it left of the tip of the spoke that lifted off (at leg
    angle θ, sin θ = s, cos θ = c, length rate ld, spin w), as a function of the time
    since the liftoff: l̇ s t − g t²/2 + l0 (s (1 − cos wt) + c (wt − sin wt)), in a form
    whose value and rate just after the liftoff (0 and l̇ s > 0) keep their sign."""
    def G(t):
        a = w * t
        # wt − sin wt: its series where it cancels (|wt| < 0.5), else directly
        small = np.abs(a) < 0.5
        a2 = a * a
        ser = a * a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0 * (1.0 - a2 / 72.0 * (
            1.0 - a2 / 110.0 * (1.0 - a2 / 156.0 * (1.0 - a2 / 210.0))))))
        ams = np.where(small, ser, a - np.sin(a))
        return ld * s * t - 0.5 * g * t * t + l0 * (s * 2.0 * np.sin(0.5 * a) ** 2 + c * ams)
    return G


def _flight_events(th: float, ld: float, thd: float, ground: float, p: Any):
    """The spoked runner's flight from its liftoff, in closed form: (t, spoke, margin) of
    the first touchdown (spoke 1..d-1 ahead, d = the lifted spoke after half a turn, 0 =
    the lifted spoke back on the ground it left; -1: the hub reaches the ground first),
    and the smallest near miss of the other tips and the hub before it [natural units].

    Each height is a + b t − g t²/2 + l0 cos(φ0 + ω t); its first crossing is found by
    ``oracle.first_crossing`` (a grid with the curvature bound g + l0 ω², cells refined
    where a dip could hide), not by the model's step rule."""
    l0, g, d = p.l0, p.g, p.d
    spacing = 2.0 * math.pi / d
    s, c = math.sin(th), math.cos(th)
    y0 = l0 * s
    vy = ld * s + l0 * thd * c
    # the hub reaches the ground by t_hub: every event comes at or before it
    h0 = y0 - ground
    t_hub = (vy + math.sqrt(vy * vy + 2.0 * g * h0)) / g if vy >= 0.0 else \
        2.0 * h0 / (math.sqrt(vy * vy + 2.0 * g * h0) - vy)
    curv = g + l0 * thd * thd
    tol = 0.1 * NEAR_TIE * l0
    cells = oracle._cells(t_hub, thd)
    found = []  # (t, spoke, margin)
    for i in range(1, d):
        G = oracle._ballistic(h0, vy, g, l0, th - i * spacing + 0.5 * math.pi, thd)
        cr = oracle.first_crossing(G, 0.0, t_hub, curv, cells, tol)
        found.append((cr.t if cr.t is not None else math.inf, i, cr.margin))
    # the lifted spoke: over the ground it left for half a turn, then over the next ground
    G0 = _lifted_tip(ld, s, c, thd, l0, g)
    t_half = math.pi / abs(thd) if thd != 0.0 else math.inf
    # where G0 is surely positive: G0 >= l̇ s t − curv t²/2 > 0 on (0, 2 l̇ s / curv); and
    # with kappa = G0''(0) = l0 s ω² − g > 0 (the tip accelerating away from the ground),
    # G0 >= kappa t²/2 − l0 |ω|³ t³/6 >= kappa t²/4 at t = 1.5 kappa / (l0 |ω|³) (when the
    # length rate is too small for the first bound to be representable)
    t_start = ld * s / curv
    kappa = l0 * s * thd * thd - g
    if kappa > 0.0:
        t_start = max(t_start, min(1.5 * kappa / (l0 * abs(thd) ** 3), 0.5 * t_hub))
    end = min(t_hub, t_half)
    if t_start < end:
        cr = oracle.first_crossing(G0, t_start, end, curv, cells, tol)
        found.append((cr.t if cr.t is not None else math.inf, 0, cr.margin))
    if t_half < t_hub:
        cr = oracle.first_crossing(lambda t: G0(t) - ground, t_half, t_hub, curv, cells, tol)
        found.append((cr.t if cr.t is not None else math.inf, d, cr.margin))
    found.sort()
    t, spoke, _ = found[0] if found[0][0] <= t_hub else (t_hub, -1, math.inf)
    # near misses before the event, and the other events' heights at it
    margin = min([m for _, _, m in found] + [math.inf]) / l0
    for t_i, i, _ in found:
        if i == spoke:
            continue
        if i in (0, d):
            h = float(G0(np.array([t]))[0]) - (0.0 if i == 0 else ground)
        else:
            h = float(oracle._ballistic(h0, vy, g, l0, th - i * spacing + 0.5 * math.pi,
                                        thd)(np.array([t]))[0])
        margin = min(margin, abs(h) / l0)
    if spoke >= 0:
        margin = min(margin, abs(h0 + vy * t - 0.5 * g * t * t) / l0)
        if spoke in (0, d):
            margin = min(margin, abs(abs(thd) * t - math.pi))  # the half-turn switch [rad]
    return t, spoke, margin


def spoked_liftoff(model: Any, state: np.ndarray, action: np.ndarray,
                   ground: float) -> RefResult:
    """SpokedRunner liftoff (theta, l_dot, theta_dot) -> next liftoff: the flight in closed
    form (:func:`_flight_events`), the stance by reference_spoked.stance."""
    ref = _module("reference_spoked")
    p = model.params
    th, ld, thd = (float(v) for v in state)
    kappa = float(action[0])
    l0, g, d = p.l0, p.g, p.d
    if not _in_range(p, (ground,), (ld,), (thd,)):
        return undecided("state beyond the reference's range")
    spacing = 2.0 * math.pi / d
    y0 = l0 * math.sin(th)
    vx = -ld * math.cos(th) + l0 * thd * math.sin(th)
    vy0 = ld * math.sin(th) + l0 * thd * math.cos(th)
    v_unit = max(math.sqrt(g * l0), math.hypot(vx, vy0))
    if _spin_speed(p, thd) > SPIN_IMPULSE * max(v_unit, math.sqrt(2.0 * g * abs(y0 - ground))):
        return undecided("the spin's touchdown impulse is beyond the reference's round-off")
    # the section's own checks: the hub at the ground, another spoke down already
    floor = max(0.0, ground)
    tips0 = [y0 - l0 * math.sin(th - i * spacing) - floor for i in range(1, d)]
    tie = min([abs(y0 - ground)] + [abs(v) for v in tips0]) <= NEAR_TIE * l0
    if y0 <= ground:
        return failure("fell", near_tie=tie, note="the hub is at the ground at the liftoff")
    if min(tips0) <= 0.0:
        return failure("double_support", near_tie=tie,
                       note="another spoke is at the ground at the liftoff")
    try:
        t_fl, spoke, margin = _flight_events(th, ld, thd, ground, p)
    except oracle.GaveUp:
        return undecided("the closed-form flight search gave up")
    tie = tie or margin <= NEAR_TIE
    if (abs(y0) + abs(vy0) * t_fl + 0.5 * g * t_fl * t_fl > FLIGHT_ROUNDOFF_SCALE * l0
            or abs(thd * t_fl) > FLIGHT_ROUNDOFF_SCALE):
        # the model fails these (integration_failed), and the closed form's heights carry
        # round-off beyond the tie margin too: nothing to compare
        return undecided("flight heights or turn beyond round-off (1e6 l0 or rad)")
    if spoke < 0:
        return failure("fell", near_tie=tie, note="the hub reaches the ground in flight")
    if spoke == 0:
        return failure("no_flight", near_tie=tie,
                       note="the lifted spoke comes back down on the ground it left")
    psi = th - spoke * spacing + thd * t_fl
    vy_td = vy0 - g * t_fl
    v_unit = max(v_unit, math.hypot(vx, vy_td))
    c, s = math.cos(psi), math.sin(psi)
    l_dot_td = -vx * c + vy_td * s
    rg2 = p.r_g * p.r_g
    th_dot_td = (l0 * (vx * s + vy_td * c) + rg2 * thd) / (l0 * l0 + rg2)
    tie = tie or abs(l_dot_td) <= NEAR_TIE * v_unit or abs(l0 * th_dot_td) <= NEAR_TIE * v_unit
    out = _call(ref.stance, psi, np.array([vx, vy_td]), thd, _phys(ref, p, d), kappa, "spoked")
    if isinstance(out, RefResult):
        return out
    name, t_st, end, _ = out
    if name == "no_liftoff":  # no stance event within the reference's horizon T_MAX
        if _stance_cap(p, kappa) > t_st:
            return undecided("no stance event within the reference's horizon, which ends "
                             "before the model's stance cap")
        return failure("no_liftoff", t_event=float(t_st), near_tie=tie)
    spokes = [spacing * i for i in range(1, d)]
    if end is not None:
        tie = tie or _stance_margin(*end, l0, v_unit, "spoked", spokes, name) <= NEAR_TIE
    if name is not None:
        return failure(name, t_event=float(t_st) if math.isfinite(t_st) else math.nan,
                       near_tie=tie)
    x1, y1, vx1, vy1 = end
    r2 = x1 * x1 + y1 * y1
    new = np.array([math.atan2(y1, -x1), (x1 * vx1 + y1 * vy1) / math.sqrt(r2),
                    (y1 * vx1 - x1 * vy1) / r2])
    return RefResult(frozenset({None}), new, t_event=float(t_st), near_tie=tie)
