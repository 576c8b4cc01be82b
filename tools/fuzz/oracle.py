"""Closed-form checks of the flight phases (no integrator involved).

In flight every model of slip-envs is ballistic: the COM follows a parabola and a body
pendulum turns at a constant rate. The heights that decide the flight's events are then

    G(t) = a + b t - g t^2 / 2 + rho cos(phi0 + w t),

exactly. :func:`first_crossing` finds the first t with G(t) <= 0 rigorously: samples on
a grid are followed by a curvature bound |G''| <= g + rho w^2, which says how far G can
dip between two positive samples; suspicious cells are refined recursively, so a brief
dip below zero (the event a coarse scan misses at fast spins) is found.

On top of it:

* :func:`slip_apex_flight`, :func:`slip_touchdown_start`, :func:`slipper_apex_flight`,
  :func:`slipper_touchdown_start`: what must happen before a stance can begin (the
  failure vocabulary's no_touchdown / fell in flight / reversed at the touchdown
  instant), as a set of acceptable outcome *tokens*;
* :func:`slipper_rise_check` and :func:`slipper_fall_check`: given a model's successful
  stride, the flights it claims are re-traced backwards from the new section state, and
  an earlier touchdown or a body strike that the model missed is reported.

Tokens: ``no_touchdown``, ``fell@flight`` (no stance began), ``fell``, ``reversed``,
``stance`` (a stance began: success or a failure with a finite t_stance). A verdict of
``None`` means a near tie: a margin is within round-off (``ROUNDOFF`` relative to the
magnitudes involved) for checks from a given state, or within the model's accuracy
(``STATE_TIE``) for checks that start from a model's output.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import brentq

ROUNDOFF = 1e-11  #: from given inputs: margins below this, relative, are near ties [-]
STATE_TIE = 1e-8  #: from a model's output state (itself accurate to ~1e-9): the same [-]
GRID_ANGLE = 0.1  #: first grid: at most this much pendulum rotation per cell [rad]
GRID_MIN = 64  #: first grid: at least this many cells [-]
GRID_MAX = 200_000  #: first grid: at most this many cells [-]
REFINE_CELLS = 32  #: cells per refinement of a suspicious cell [-]
REFINE_DEPTH = 5  #: refinements (each divides the possible hidden dip by 32^2) [-]
MAX_EVALUATIONS = 2_000_000  #: samples per search; beyond, the search gives up [-]


class GaveUp(Exception):
    """A crossing search needed more than MAX_EVALUATIONS samples."""

Height = Callable[[np.ndarray], np.ndarray]


@dataclass
class Crossing:
    """The first t in [t0, t1] with G(t) <= 0 (``t`` None: none) and the lowest local
    minimum of G sampled before it [m] (a near miss, for the near-tie test)."""

    t: float | None
    margin: float


def _ballistic(a: float, b: float, g: float, rho: float, phi0: float, w: float) -> Height:
    def G(t):
        return a + t * (b - 0.5 * g * t) + rho * np.cos(phi0 + w * t)
    return G


def first_crossing(G: Height, t0: float, t1: float, curvature: float,
                   cells: int, tol: float) -> Crossing:
    """First t in [t0, t1] with G(t) <= 0, for a G with |G''| <= ``curvature``.

    ``cells``: the first grid; ``tol`` [m]: a dip that cannot be deeper than this is
    ignored (reported through ``margin``).
    """
    margin = [math.inf]
    used = [0]

    def search(a: float, b: float, n: int, depth: int) -> float | None:
        used[0] += n + 1
        if used[0] > MAX_EVALUATIONS:
            raise GaveUp(f"more than {MAX_EVALUATIONS} samples")
        t = np.linspace(a, b, n + 1)
        v = G(t)
        dt = (b - a) / n
        slack = 0.125 * curvature * dt * dt  # max dip of G below its chord in a cell
        nonpos = np.flatnonzero(v <= 0.0)
        first = int(nonpos[0]) if nonpos.size else n + 1
        if first == 0:
            return float(a)
        lows = np.minimum(v[:-1], v[1:])[:first - 1] if first <= n else np.minimum(v[:-1], v[1:])
        # near misses: local minima of the samples before the crossing (samples that only
        # lead down into the crossing are not near misses)
        stop = min(first - 1, n)
        if stop >= 2:
            inner = v[1:stop]
            dips = inner[(inner <= v[0:stop - 1]) & (inner <= v[2:stop + 1])]
            if dips.size:
                margin[0] = min(margin[0], float(dips.min()))
        for i in np.flatnonzero(lows <= slack):
            if depth >= REFINE_DEPTH or slack <= tol:
                continue
            r = search(float(t[i]), float(t[i + 1]), REFINE_CELLS, depth + 1)
            if r is not None:
                return r
        if first > n:
            return None
        lo, hi = float(t[first - 1]), float(t[first])
        if depth < REFINE_DEPTH and slack > tol:
            r = search(lo, hi, REFINE_CELLS, depth + 1)
            if r is not None:
                return r
        if G(np.array([hi]))[0] == 0.0:
            return hi
        # xtol 1e-300: a root at t ~ 1e-240 s (a liftoff at a vanishing rate) needs about
        # a thousand halvings when brentq falls back to bisection
        return float(brentq(lambda s: float(G(np.array([s]))[0]), lo, hi, xtol=1e-300,
                            rtol=4 * np.finfo(float).eps, maxiter=2200))

    root = search(t0, t1, max(cells, 1), 0)
    return Crossing(root, margin[0])


def _gives_up(default):
    """Decorator: a search that gives up (GaveUp) makes the check return ``default``."""
    def wrap(fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except GaveUp:
                return default() if callable(default) else default
        return inner
    return wrap


def _cells(duration: float, rate: float) -> int:
    n = int(math.ceil(duration * abs(rate) / GRID_ANGLE)) if math.isfinite(rate) else GRID_MAX
    return min(max(n, GRID_MIN), GRID_MAX)


# --- SLIP (point mass) -------------------------------------------------------------
def slip_apex_flight(y: float, vx: float, beta: float, l0: float, g: float,
                     ground: float) -> frozenset[str] | None:
    """Acceptable first-flight tokens of a SLIP apex stride (None: near tie)."""
    drop = y - ground - l0 * math.sin(beta)
    if abs(drop) <= ROUNDOFF * max(abs(y), abs(ground), l0):
        return None
    if drop < 0.0:
        return frozenset({"no_touchdown"})
    vy = -math.sqrt(2.0 * g * drop)
    return _touchdown_tokens(vx, vy, vx, beta)


def slip_touchdown_start(delta: float, speed: float, beta: float, l0: float,
                         g: float) -> frozenset[str] | None:
    """Acceptable tokens at the start of a SLIP touchdown-section stride: the hip rising
    (no_touchdown), then the touchdown instant (see :func:`_touchdown_tokens`)."""
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    if abs(vx) <= ROUNDOFF * speed:
        return None
    rest = _touchdown_tokens(vx, vy, vx, beta)
    if vy > 0.0:
        return frozenset({"no_touchdown"} | ((rest or frozenset()) - {"stance"}))
    return rest


def _touchdown_tokens(vx_hip: float, vy_hip: float, vx_com: float,
                      beta: float) -> frozenset[str] | None:
    """At the touchdown instant: l_dot >= 0 (no stance begins) and/or COM vx <= 0
    (reversed); a stance otherwise. Both conditions: either name is accepted."""
    ld = -vx_hip * math.cos(beta) + vy_hip * math.sin(beta)
    if abs(ld) <= ROUNDOFF * (abs(vx_hip) + abs(vy_hip)):
        return None
    tokens = set()
    if ld >= 0.0:
        tokens.add("no_touchdown")
    if vx_com <= 0.0:
        tokens.add("reversed")
    return frozenset(tokens) if tokens else frozenset({"stance"})


# --- SLIPPER (two point masses, pendulum body) --------------------------------------
@dataclass(frozen=True)
class Pendulum:
    """What the flight checks need of SLIPPER's parameters (SI)."""

    rho_f: float  #: COM -> hip distance m_b r_c / M [m]
    rho_b: float  #: COM -> body distance m_f r_c / M [m]
    l0: float
    g: float

    @classmethod
    def of(cls, p) -> "Pendulum":
        M = p.m_f + p.m_b
        return cls(p.m_b * p.r_c / M, p.m_f * p.r_c / M, p.l0, p.g)

    def curvature(self, rho: float, w: float) -> float:
        return self.g + rho * w * w

    def com_touchdown(self, full, velocity: str) -> np.ndarray:
        """A touchdown state (speed, delta, phi, phi_dot) whose speed and delta are the
        hip's (``velocity="hip"``, the source's section) as the COM's; a COM state as it
        is. The hip moves at the COM's velocity plus rho_f phi_dot (cos phi, -sin phi)."""
        v, delta, ph, phd = (float(x) for x in full)
        if velocity != "hip":
            return np.array([v, delta, ph, phd])
        vx = v * math.cos(delta) - self.rho_f * phd * math.cos(ph)
        vy = -v * math.sin(delta) + self.rho_f * phd * math.sin(ph)
        return np.array([math.hypot(vx, vy), math.atan2(-vy, vx), ph, phd])

    def tie(self, height: float, turns: float, rel: float = ROUNDOFF) -> float:
        """Height margin [m] within which two events are a tie: ``rel`` of the lengths
        involved, more for many turns of the pendulum (the phase's round-off)."""
        return rel * max(self.l0, abs(height), self.rho_f + self.rho_b) * max(1.0, abs(turns))


@dataclass
class FlightVerdict:
    """Tokens acceptable for the first flight (None: near tie) and, when a stance begins,
    the touchdown time [s]."""

    tokens: frozenset[str] | None
    t_touchdown: float = math.nan
    why: str = ""  #: for a near tie: which margin


#: flights with more pendulum rotation than the first grid resolves [rad] are not judged
MAX_TURNS = GRID_MAX * GRID_ANGLE


@_gives_up(lambda: FlightVerdict(None, why="the crossing search gave up"))
def slipper_apex_flight(pd: Pendulum, state, beta: float, ground: float) -> FlightVerdict:
    """From a COM apex (y_c, vx_c, phi, phi_dot) to the first event of the flight: the
    hip reaching l0 sin(beta) descending (touchdown), or the body reaching the ground."""
    y_c, vx, ph, phd = (float(v) for v in state)
    ya = y_c - ground
    h_td = pd.l0 * math.sin(beta)
    f0 = ya + pd.rho_f * math.cos(ph) - h_td
    b0 = ya - pd.rho_b * math.cos(ph)
    t_hi = math.sqrt(2.0 * max(f0 + 2.0 * pd.rho_f, 0.0) / pd.g) * (1 + 1e-12)
    turns = phd * t_hi if math.isfinite(phd * t_hi) else math.inf
    tie0 = pd.tie(max(abs(y_c), abs(ground)), 1.0)  # at the apex itself: no phase error
    tie = pd.tie(max(abs(y_c), abs(ground)), turns)
    if abs(f0) <= tie0 or abs(b0) <= tie0:
        return FlightVerdict(None, why="apex on the touchdown height or body on the ground")
    if pd.tie(ya, 1.0) >= pd.l0 + pd.rho_f + pd.rho_b:
        # the height's round-off exceeds the leg and the pendulum: which of hip and body
        # reaches its height first is not decided by the inputs
        return FlightVerdict(None, why="apex too high for the pendulum's offsets")
    if f0 < 0.0 or b0 < 0.0:
        tokens = set()
        if f0 < 0.0:
            tokens.add("no_touchdown")
        if b0 < 0.0:
            tokens.update({"fell@flight", "fell"})
        return FlightVerdict(frozenset(tokens))
    if not abs(turns) < MAX_TURNS:
        return FlightVerdict(None, why="too many pendulum turns")
    hip = _ballistic(f0 - pd.rho_f * math.cos(ph), 0.0, pd.g, pd.rho_f, ph, phd)
    curv_f = pd.curvature(pd.rho_f, phd)
    td = first_crossing(hip, 0.0, t_hi, curv_f, _cells(t_hi, phd), 1e-3 * tie)
    if td.t is None:
        return FlightVerdict(None, why="no touchdown found")
    t_td = td.t
    # a hip that grazes the touchdown height before crossing it, or barely crosses: a tie
    if td.margin <= tie or _dip_depth(hip, t_td, curv_f) <= tie:
        return FlightVerdict(None, why="the hip grazes the touchdown height")
    body = _ballistic(ya, 0.0, pd.g, -pd.rho_b, ph, phd)
    curv_b = pd.curvature(pd.rho_b, phd)
    hit = first_crossing(body, 0.0, t_td, curv_b, _cells(t_td, phd), 1e-3 * tie)
    if hit.t is not None:
        if _dip_depth(body, hit.t, curv_b) <= tie or (t_td - hit.t) <= ROUNDOFF * t_td:
            return FlightVerdict(None, why="the body grazes the ground")
        return FlightVerdict(frozenset({"fell@flight", "fell"}))
    if hit.margin <= tie:
        return FlightVerdict(None, why="the body grazes the ground")
    ph_td = ph + phd * t_td
    if abs(h_td - (pd.rho_f + pd.rho_b) * math.cos(ph_td)) <= tie:
        return FlightVerdict(None, why="the body at the ground at the touchdown instant")
    vxf = vx + pd.rho_f * phd * math.cos(ph_td)
    vyf = -pd.g * t_td - pd.rho_f * phd * math.sin(ph_td)
    tokens = _touchdown_tokens(vxf, vyf, vx, beta)
    speeds = abs(vxf) + abs(vyf) + pd.rho_f * abs(phd)
    if tokens is not None and abs(vxf * math.cos(beta) - vyf * math.sin(beta)) <= \
            ROUNDOFF * max(1.0, abs(turns)) * speeds:
        tokens = None
    if tokens is not None and abs(vx) <= ROUNDOFF * (speeds + math.sqrt(pd.g * pd.l0)):
        tokens = None  # COM vx ~ 0 at touchdown: reversed at once, or not, is a tie
    return FlightVerdict(tokens, t_td, "" if tokens else "l_dot or vx near 0 at touchdown")


def _dip_depth(G: Height, t: float, curvature: float) -> float:
    """How far G goes below 0 after crossing at t, estimated from the slope there [m]."""
    h = 1e-7 * max(t, 1e-300)
    lo = max(t - h, 0.0)
    slope = (G(np.array([t + h]))[0] - G(np.array([lo]))[0]) / (t + h - lo)
    return slope * slope / (2.0 * curvature) if curvature > 0 else math.inf


def slipper_touchdown_start(pd: Pendulum, r_c: float, state4, beta: float) -> frozenset[str] | None:
    """At a given touchdown (speed, delta, phi, phi_dot): fell (body at or below the
    ground), reversed (COM vx <= 0), no_touchdown (hip rising, or l_dot >= 0); a stance
    otherwise. Several conditions: any of their names is accepted."""
    v, delta, ph, phd = (float(x) for x in state4)
    vxc = v * math.cos(delta)
    vyc = -v * math.sin(delta)
    vxf = vxc + pd.rho_f * phd * math.cos(ph)
    vyf = vyc - pd.rho_f * phd * math.sin(ph)
    body = pd.l0 * math.sin(beta) - r_c * math.cos(ph)
    ld = -vxf * math.cos(beta) + vyf * math.sin(beta)
    vel = abs(v) + pd.rho_f * abs(phd)
    if (abs(body) <= ROUNDOFF * max(pd.l0, r_c) or abs(vxc) <= ROUNDOFF * abs(v)
            or abs(vyf) <= ROUNDOFF * vel or abs(ld) <= ROUNDOFF * vel):
        return None
    tokens = set()
    if body < 0.0:
        tokens.update({"fell", "fell@flight"})
    if vxc <= 0.0:
        tokens.add("reversed")
    if vyf > 0.0 or ld >= 0.0:
        tokens.add("no_touchdown")
    return frozenset(tokens) if tokens else frozenset({"stance"})


@_gives_up(None)
def slipper_rise_check(pd: Pendulum, new_apex, t_rise: float, old_ground: float) -> str | None:
    """The rising flight that ends at the apex ``new_apex`` (y_c from the new ground,
    vx, phi, phi_dot) after ``t_rise`` [s]: does the body go below ``old_ground`` (its
    height in the new ground's frame) on the way? A message, or None."""
    y, _, ph, phd = (float(v) for v in new_apex)
    if t_rise < -STATE_TIE * math.sqrt(pd.l0 / pd.g):
        return f"t_flight implies a negative rise time {t_rise!r} s"
    t_rise = max(t_rise, 0.0)
    turns = phd * t_rise
    if t_rise == 0.0 or not abs(turns) < MAX_TURNS:
        return None
    tie = pd.tie(y, turns, STATE_TIE)
    # time runs backwards from the apex: u = -s
    body = _ballistic(y - old_ground, 0.0, pd.g, -pd.rho_b, ph, -phd)
    curv = pd.curvature(pd.rho_b, phd)
    hit = first_crossing(body, 0.0, t_rise, curv, _cells(t_rise, phd), 1e-3 * tie)
    if hit.t is None or hit.t >= t_rise * (1 - STATE_TIE):
        return None
    if _dip_depth(body, hit.t, curv) <= tie:
        return None
    return (f"the body reaches the ground {hit.t!r} s before the apex, in the rise after "
            f"liftoff (the rise lasts {t_rise!r} s)")


@_gives_up(None)
def slipper_fall_check(pd: Pendulum, new_td, beta: float, t_flight: float,
                       ground: float) -> str | None:
    """The flight that ends at the touchdown ``new_td`` (speed, delta, phi, phi_dot):
    the hip must be above l0 sin(beta) from the apex until then, descending at the end,
    and the body above the ground all along. A message, or None."""
    v, delta, ph, phd = (float(x) for x in new_td)
    v_unit = math.sqrt(pd.g * pd.l0)
    h_td = pd.l0 * math.sin(beta)
    vy = -v * math.sin(delta)
    vx = v * math.cos(delta)
    if not (math.isfinite(phd) and math.isfinite(t_flight)):
        return None
    y_td = h_td - pd.rho_f * math.cos(ph)
    vyf = vy - pd.rho_f * phd * math.sin(ph)
    if vyf >= 0.0 and abs(vyf) > STATE_TIE * (abs(v) + pd.rho_f * abs(phd) + v_unit):
        return f"the hip is not descending at the touchdown (hip vy = {vyf!r} m/s)"
    if vx <= 0.0 or vyf >= 0.0:
        return None
    t_a = max(-vy / pd.g, 0.0)  # apex -> touchdown [s]
    turns = phd * max(t_flight, t_a)
    if not abs(turns) < MAX_TURNS:
        return None
    tie = pd.tie(y_td + 0.5 * vy * vy / pd.g, turns, STATE_TIE)
    # backwards in time from the touchdown, u = -s >= 0
    hip = _ballistic(y_td - h_td, -vy, pd.g, pd.rho_f, ph, -phd)
    curv = pd.curvature(pd.rho_f, phd)
    u0 = 0.5 * abs(vyf) / curv  # on (0, u0] the hip is above its touchdown height
    if t_a > u0:
        earlier = first_crossing(hip, u0, t_a, curv, _cells(t_a - u0, phd), 1e-3 * tie)
        if earlier.t is not None and _dip_depth(hip, earlier.t, curv) > tie \
                and earlier.t < t_a * (1 - STATE_TIE):
            return (f"the hip is below l0 sin(beta) {earlier.t!r} s before the reported "
                    f"touchdown, after the apex ({t_a!r} s before it): an earlier touchdown "
                    f"was missed")
    body_fall = _ballistic(y_td, -vy, pd.g, -pd.rho_b, ph, -phd)
    curv_b = pd.curvature(pd.rho_b, phd)
    hit = first_crossing(body_fall, 0.0, t_a, curv_b, _cells(t_a, phd), 1e-3 * tie)
    if hit.t is not None and _dip_depth(body_fall, hit.t, curv_b) > tie:
        return f"the body reaches the ground {hit.t!r} s before the reported touchdown"
    t_rise = t_flight - t_a
    if t_rise < -STATE_TIE * math.sqrt(pd.l0 / pd.g) * max(1.0, t_flight * pd.g / v_unit):
        return f"t_flight {t_flight!r} s is shorter than apex -> touchdown {t_a!r} s"
    if t_rise > 0.0:
        y_apex = y_td + 0.5 * vy * vy / pd.g
        ph_apex = ph + phd * (-t_a)
        msg = slipper_rise_check(pd, (y_apex, vx, ph_apex, phd), t_rise, -ground)
        if msg:
            return msg
    return None
