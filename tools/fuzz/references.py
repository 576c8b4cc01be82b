"""Adapters from the fuzzer to the independent scipy references that live in tests/.

Nothing here integrates a model's physics from scratch; each adapter calls the
reference the tests already trust and adds what the fuzzer needs around it:

* SLIP: ``tests/reference_slip.py`` (polar-coordinate stance, DOP853 at 1e-12). That
  reference returns ``None`` for every failure; the adapter names the failure by
  integrating the same polar right-hand side (``reference_slip._stance_polar``) with one
  terminal event per failure of the vocabulary and taking the first in time, and checks
  the touchdown instant in closed form (``oracle.slip_apex_flight``).
* Hopper: ``closed_form_impulse`` (mpmath matrix exponential) and ``reference_spring``
  (the full (y, y_dot, theta, theta_dot) ODE with events, a ``RefStride``) of
  ``tests/reference_hopper.py``. A reference whose solver gives up, whose exact state
  overflows float64 or whose section energy does, says integration_failed.
  The adapter adds the section checks (no_flight at a liftoff with y_dot <= 0,
  no_touchdown below the next ground) with near-tie margins, and declines
  (``UNDECIDED``) states beyond its range and very long flights or stances.
* SLIPPER: ``reference_apex_stride`` and ``reference_touchdown_stride`` of
  ``tests/reference_slipper.py`` (lambdified sympy Lagrange equations, events located by
  DOP853 at 1e-12). The first flight is judged in closed form (``oracle``); a reference
  result that carries a ``"failure"`` key (None or a name) is taken as a first-event
  reference (the current one), one that does not as a success-only reference whose
  exceptions mean "could not decide". Reference flights that the closed-form check shows
  to have skipped an earlier event are declined, not compared.

Each adapter returns a :class:`RefResult`: the set of acceptable outcome names (None
for a success), the reference state, and flags saying how far it can be trusted.
"""
from __future__ import annotations

import functools
import importlib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from . import oracle

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
RTOL = ATOL = 1e-12  #: reference tolerances (the tests' own)
LEG_COLLAPSE = 0.05  #: a leg shorter than this fraction of l0 has collapsed: fell [-]
SLIP_HORIZON_HALF_PERIODS = 100.0  #: stance horizon of the SLIP adapter [half periods]
NEAR_TIE = 1e-8  #: a stance margin below this (natural units) makes a disagreement a near tie
HOPPER_FLIGHT_HORIZON = 90.0  #: the adapter declines longer flights (reference cost) [s]
HOPPER_STANCE_HORIZON = 9.0  #: ... and stances of 1.5 damped periods beyond this [s]
UNDECIDED = "undecided"


@dataclass
class RefResult:
    """What a reference says about one stride.

    Attributes:
        accept: acceptable outcomes: None (success) and/or failure names; ``{UNDECIDED}``
            if the reference could not decide (``note`` says why).
        state: the reference's next section state (successes).
        t_event: time of the deciding stance event [s] (liftoff or the failure), NaN
            if unknown; a model's no_liftoff at a cap before it is accepted.
        first_event: False if the reference cannot name failures in stance (a model's
            physical failure against its success is then unverified, not an anomaly).
        near_tie: a margin of the deciding events is below NEAR_TIE natural units.
    """

    accept: frozenset
    state: np.ndarray | None = None
    t_event: float = math.nan
    first_event: bool = True
    near_tie: bool = False
    note: str = ""
    extra: dict = field(default_factory=dict)


def undecided(note: str, near_tie: bool = False) -> RefResult:
    return RefResult(frozenset({UNDECIDED}), note=note, near_tie=near_tie)


def failure(*names: str, t_event: float = math.nan, near_tie: bool = False,
            note: str = "") -> RefResult:
    return RefResult(frozenset(names), t_event=t_event, near_tie=near_tie, note=note)


_TOKEN_NAMES = {"no_touchdown": "no_touchdown", "reversed": "reversed", "fell": "fell",
                "fell@flight": "fell"}


def _pre_stance(tokens: frozenset[str] | None, why: str = "") -> RefResult | None:
    """A RefResult for a stride decided before any stance, or None if a stance begins."""
    if tokens is None:
        return undecided(f"near tie before the stance ({why or 'at the touchdown instant'})",
                         near_tie=True)
    if tokens == {"stance"}:
        return None
    return failure(*sorted({_TOKEN_NAMES[t] for t in tokens if t in _TOKEN_NAMES}),
                   t_event=0.0, note="decided before the stance (closed form)")


def _call(fn, *args, **kwargs):
    """A reference function's result, or a ``RefResult`` saying it raised (the tests'
    references were written for ordinary strides; their errors mean "cannot decide")."""
    try:
        return fn(*args, **kwargs)
    except Exception as e:  # noqa: BLE001
        return undecided(f"{fn.__name__} raised {type(e).__name__}: {e}"[:200])


@functools.lru_cache(maxsize=None)
def _module(name: str):
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    return importlib.import_module(name)


# --- first events of a stance ----------------------------------------------------------
@dataclass
class Event:
    """A terminal stance event: ``fn(y)`` crosses 0 in ``direction``; ``outcome`` is its
    failure name (None: liftoff); ``rank`` breaks exact ties (fell 0, reversed 1,
    liftoff 2); ``scale`` is its natural unit (for the near-tie margin)."""

    fn: Any
    direction: int
    outcome: str | None
    rank: int
    scale: float


SCAN_PER_STEP = 32  #: dense-output samples per solver step scanned for missed events [-]


def first_event(rhs, y0: np.ndarray, horizon: float, events: list[Event],
                extra_margins=(), rates=None) -> tuple[str | None, float, np.ndarray, float]:
    """Integrate ``rhs`` (DOP853, rtol = atol = 1e-12) from touchdown to its first event.

    Returns (outcome, time, state there, margin): ``outcome`` None at liftoff,
    "no_liftoff" if no event comes within ``horizon``, "undecided" if scipy fails;
    ``margin`` the smallest value, in natural units, that an event function other than
    the deciding one reaches before the event (a near tie if tiny).

    Two traps of event location at a touchdown are avoided: a function that starts at
    exactly 0 (l = l0) would be "found" at t = 0, and one that starts at +1e-16 and
    returns above 0 within the first step would be missed. So every event function is
    made negative of its direction at t = 0 exactly (the events are decided by the
    pre-stance checks there).

    ``rates`` maps an event's index to the time derivative of its function (a function
    of the state). For those events a crossing and return within one solver step, too
    brief for the dense scan, is still found: the derivative changes sign across the
    step (an extremum of the event function); if the function has passed zero at that
    extremum, the crossing lies between the step's start and it.
    """
    def wrap(ev: Event):
        def g(t, y):
            if t == 0.0:
                return -ev.direction * 1.0
            return ev.fn(y)
        g.terminal = True
        g.direction = ev.direction
        return g

    sol = solve_ivp(rhs, (0.0, horizon), y0, method="DOP853", rtol=RTOL, atol=ATOL,
                    events=[wrap(e) for e in events], dense_output=True)
    if sol.status == -1:
        return UNDECIDED, sol.t[-1], sol.y[:, -1], math.inf
    hits = [(te[0], i) for i, te in enumerate(sol.t_events) if te.size]
    t_end = sol.t[-1]
    ts = np.linspace(0.0, t_end, 401)[1:-1]
    ys = sol.sol(ts) if ts.size else np.zeros((len(y0), 0))
    margin = math.inf
    for e in events:
        if ts.size:
            vals = np.array([e.fn(ys[:, k]) for k in range(ts.size)]) * -e.direction
            margin = min(margin, float(vals.min()) / e.scale)
    for fn, scale in extra_margins:
        margin = min(margin, abs(fn(y0)) / scale)
    states = {i: sol.y_events[i][0] for _, i in hits}
    # scipy's event finder sees sign changes between the solver's steps only: an event
    # function that passes zero and comes back within one step (a grazing liftoff where
    # the leg stretches 1e-6 l0 beyond its rest length for a moment) is missed. Scan the
    # dense output, SCAN_PER_STEP points per step, up to the first event found.
    t_first = min(hits)[0] if hits else sol.t[-1]
    grid = np.concatenate([np.linspace(a, b, SCAN_PER_STEP, endpoint=False)
                           for a, b in zip(sol.t[:-1], sol.t[1:])] + [[sol.t[-1]]])
    grid = grid[(grid > 0.0) & (grid < t_first)]
    if grid.size:
        ys = sol.sol(grid)
        for i, e in enumerate(events):
            vals = np.array([e.fn(ys[:, k]) for k in range(grid.size)]) * e.direction
            past = np.flatnonzero(vals >= 0.0)
            if not past.size:
                continue
            j = int(past[0])
            a = grid[j - 1] if j > 0 else 0.0
            fa = e.fn(sol.sol(a)) * e.direction if a > 0.0 else -1.0
            if fa >= 0.0:
                continue
            t_ev = brentq(lambda t: e.fn(sol.sol(t)), a, grid[j], xtol=1e-15,
                          rtol=4 * np.finfo(float).eps)
            hits = [h for h in hits if h[0] <= t_ev] + [(t_ev, i)]
            states[i] = sol.sol(t_ev)
    for i, rate in (rates or {}).items():
        e = events[i]
        t_first = min(hits)[0] if hits else sol.t[-1]
        d = np.array([rate(sol.y[:, k]) for k in range(sol.t.size)]) * e.direction
        for k in np.flatnonzero((d[:-1] > 0.0) & (d[1:] <= 0.0)):
            a, b = sol.t[k], sol.t[k + 1]
            if a >= t_first:
                break
            if e.fn(sol.sol(a)) * e.direction >= 0.0 and a > 0.0:
                continue  # already past zero at the step's start: not a brief crossing
            t_x = brentq(lambda t: rate(sol.sol(t)), a, b, xtol=1e-15,
                         rtol=4 * np.finfo(float).eps)
            if e.fn(sol.sol(t_x)) * e.direction < 0.0 or t_x <= 0.0:
                continue
            t_ev = brentq(lambda t: e.fn(sol.sol(t)), a, t_x, xtol=1e-15,
                          rtol=4 * np.finfo(float).eps)
            if t_ev < t_first:
                hits = [h for h in hits if h[0] <= t_ev] + [(t_ev, i)]
                states[i] = sol.sol(t_ev)
            break
    if not hits:
        return "no_liftoff", horizon, sol.y[:, -1], margin
    t_ev, idx = min(hits, key=lambda h: (h[0], events[h[1]].rank))
    return events[idx].outcome, t_ev, states[idx], margin


# --- SLIP ------------------------------------------------------------------------------
def _slip_stance(beta: float, vx: float, vy: float, m: float, k: float, l0: float,
                 g: float) -> tuple[str | None, float, np.ndarray, float]:
    """Polar stance (reference_slip's right-hand side) from touchdown with hip velocity
    (vx, vy) to its first event: (outcome, time, liftoff (x, y, vx, vy), margin).

    Outcomes: None (liftoff), "fell" (height l sin(theta) <= 0, which is also theta
    leaving (0, pi), or l <= LEG_COLLAPSE l0), "reversed" (horizontal velocity <= 0),
    "no_liftoff" (none within the horizon). ``margin``: see :func:`first_event`, with the
    vertical speed at liftoff.
    """
    rsl = _module("reference_slip")
    omega = math.sqrt(k / m)
    horizon = SLIP_HORIZON_HALF_PERIODS * math.pi / omega
    v_unit = max(math.sqrt(g * l0), math.hypot(vx, vy))
    ld0 = -vx * math.cos(beta) + vy * math.sin(beta)
    thd0 = (vx * math.sin(beta) + vy * math.cos(beta)) / l0

    def rhs(t, s):
        return rsl._stance_polar(t, s, k / m, l0, g)

    events = [
        Event(lambda s: s[0] - l0, 1, None, 2, l0),
        Event(lambda s: -s[2] * math.cos(s[1]) + s[0] * s[3] * math.sin(s[1]), -1,
              "reversed", 1, v_unit),
        Event(lambda s: s[0] * math.sin(s[1]), -1, "fell", 0, l0),
        Event(lambda s: s[0] - LEG_COLLAPSE * l0, -1, "fell", 0, l0),
    ]
    out, t_ev, (l, th, ld, thd), margin = first_event(
        rhs, np.array([l0, beta, ld0, thd0]), horizon, events,
        rates={0: lambda s: s[2],  # l' for the liftoff, a_x for the forward speed:
               1: lambda s: -(k / m) * (l0 - s[0]) * math.cos(s[1])})
    lo = np.array([-l * math.cos(th), l * math.sin(th),
                   -ld * math.cos(th) + l * thd * math.sin(th),
                   ld * math.sin(th) + l * thd * math.cos(th)])
    if out is None:
        margin = min(margin, abs(lo[3]) / v_unit)
    return out, t_ev, lo, margin


def _slip_apex_from_liftoff(lo: np.ndarray, g: float) -> np.ndarray:
    return np.array([lo[1] + 0.5 * lo[3] ** 2 / g, lo[2]])


def slip_apex(model: Any, state: np.ndarray, action: np.ndarray, ground: float) -> RefResult:
    """SLIP apex (y, vx) -> next apex, by reference_slip.reference_apex_stride."""
    p = model.params
    y, vx = (float(v) for v in state)
    beta = float(action[0])
    pre = _pre_stance(oracle.slip_apex_flight(y, vx, beta, p.l0, p.g, ground))
    if pre is not None:
        return pre
    if not all(math.isfinite(v) and abs(v) < 1e150 for v in (y, vx, ground)):
        return undecided("state beyond the reference's range")
    vy = -math.sqrt(2.0 * p.g * (y - ground - p.l0 * math.sin(beta)))
    out, t_ev, lo, margin = _slip_stance(beta, vx, vy, p.m, p.k, p.l0, p.g)
    tie = margin <= NEAR_TIE
    if out == UNDECIDED:
        return undecided("the stance integration failed")
    if out is not None:
        return failure(out, t_event=t_ev, near_tie=tie)
    if lo[3] <= 0.0:
        return failure("no_flight", t_event=t_ev, near_tie=tie)
    ref = _call(_module("reference_slip").reference_apex_stride,
                [y, vx], beta, m=p.m, k=p.k, l0=p.l0, g=p.g, ground=ground)
    if isinstance(ref, RefResult):
        return ref
    mine = _slip_apex_from_liftoff(lo, p.g)
    units = np.array([p.l0, math.sqrt(p.g * p.l0)])
    if ref is None or float(np.max(np.abs(ref[0] - mine) / np.maximum(np.abs(mine), units))) \
            > 1e-9:
        return undecided("reference_apex_stride and the event integration disagree "
                         "(an event missed by one of them)", near_tie=tie)
    return RefResult(frozenset({None}), np.asarray(ref[0], float), t_event=float(ref[1]),
                     near_tie=tie)


def slip_touchdown(model: Any, state: np.ndarray, action: np.ndarray,
                   ground: float) -> RefResult:
    """SLIP touchdown section (delta,) at the model's speed: reference_slip's stance,
    then the ballistic flight to the next touchdown in closed form."""
    p = model.params
    delta = float(state[0])
    beta = float(action[0])
    v = float(model.speed)
    pre = _pre_stance(oracle.slip_touchdown_start(delta, v, beta, p.l0, p.g))
    if pre is not None:
        return pre
    vx, vy = v * math.cos(delta), -v * math.sin(delta)
    out, t_ev, lo, margin = _slip_stance(beta, vx, vy, p.m, p.k, p.l0, p.g)
    tie = margin <= NEAR_TIE
    if out == UNDECIDED:
        return undecided("the stance integration failed")
    if out is not None:
        return failure(out, t_event=t_ev, near_tie=tie)
    if lo[3] <= 0.0:
        return failure("no_flight", t_event=t_ev, near_tie=tie)
    st = _call(_module("reference_slip").reference_stance, beta, vx, vy, p.m, p.k, p.l0,
               p.g, t_max=t_ev * 2 + 1.0)
    if isinstance(st, RefResult):
        return st
    v_unit = math.sqrt(p.g * p.l0)
    if st is None or float(np.max(np.abs(np.array(st[1:]) - lo) / np.maximum(
            np.abs(lo), [p.l0, p.l0, v_unit, v_unit]))) > 1e-9:
        return undecided("reference_stance and the event integration disagree (an event "
                         "missed by one of them)", near_tie=tie)
    t_st, x, y, vxl, vyl = st
    drop = y + 0.5 * vyl * vyl / p.g - p.l0 * math.sin(beta)
    if abs(drop) <= NEAR_TIE * p.l0:
        tie = True
    if drop < 0.0:
        return failure("no_touchdown", t_event=t_st, near_tie=tie,
                       note="the next apex is below the touchdown height")
    vy_td = -math.sqrt(2.0 * p.g * drop)
    ld = -vxl * math.cos(beta) + vy_td * math.sin(beta)
    if abs(ld) <= NEAR_TIE * v_unit:
        tie = True
    if ld >= 0.0:
        return failure("no_touchdown", t_event=t_st, near_tie=tie,
                       note="l_dot >= 0 at the next touchdown")
    return RefResult(frozenset({None}), np.array([math.atan2(-vy_td, vxl)]), t_event=t_st,
                     near_tie=tie)


# --- Hopper ------------------------------------------------------------------------------
FLOAT_MAX = sys.float_info.max
#: a reference state whose size or section energy is within this relative margin of the
#: float range is a near tie between success and integration_failed [-]
OVERFLOW_TIE = 1e-6


def _finite_or_failed(state: np.ndarray, res: RefResult, inertia: float | None = None
                      ) -> RefResult:
    """``res``, or integration_failed where the reference state is not a float64 success:
    non-finite numbers, or a section energy ½ I θ̇² that overflows (the models' contract,
    docs/models.md: a success has a finite state *and* finite info, so a stride whose
    energy overflows is integration_failed)."""
    if not np.all(np.isfinite(state)):
        return failure("integration_failed", note="the reference's numbers overflow")
    if inertia is not None:
        rot = 0.5 * inertia * float(state[1]) * float(state[1])  # inf if it overflows
        if abs(rot / FLOAT_MAX - 1.0) <= OVERFLOW_TIE:
            return undecided("the section energy is at the float range", near_tie=True)
        if not rot < FLOAT_MAX:
            return failure("integration_failed", note="the section energy overflows")
    return res


def hopper_impulse(model: Any, state: np.ndarray, action: np.ndarray,
                   ground: float) -> RefResult:
    """Impulse hopper (theta, theta_dot) by the closed form of
    tests/reference_hopper.closed_form_impulse (mpmath, 60 and 90 digits: the stance is a
    constant-coefficient linear ODE, its flow an exact matrix exponential). DOP853
    (``reference_impulse``) cannot stand in for it at the extremes the fuzzer samples: it
    gives up near 1e300 when the true state overflows (and the adapter took its last
    step for a success), and is slow for a stiff pitch."""
    import mpmath as mp
    if not np.all(np.abs(state) < 1e300) or abs(float(action[0])) > 1e300:
        return undecided("state beyond the reference's range")
    ref = _module("reference_hopper")
    args = (model.params, [float(v) for v in state], float(action[0]))
    lo = _call(ref.closed_form_impulse, *args, dps=60)
    if isinstance(lo, RefResult):
        return lo
    hi = _call(ref.closed_form_impulse, *args, dps=90)
    if isinstance(hi, RefResult):
        return hi
    with mp.workdps(90):
        for a, b in zip(lo, hi):
            if abs(a - b) > mp.mpf(10) ** -20 * max(abs(b), 1):
                return undecided("the closed form disagrees with itself at 60 and 90 digits")
        big = max(abs(hi[0]), abs(hi[1]))
        if big > mp.mpf(FLOAT_MAX) * (1 + OVERFLOW_TIE):
            return failure("integration_failed", note="the exact state overflows float64")
        if big > mp.mpf(FLOAT_MAX) * (1 - OVERFLOW_TIE):
            return undecided("the exact state is at the float range", near_tie=True)
    out = np.array([float(hi[0]), float(hi[1])])
    return _finite_or_failed(out, RefResult(frozenset({None}), out,
                                            t_event=model.params.contact_time),
                             model.params.I)


def hopper_spring(model: Any, state: np.ndarray, action: np.ndarray,
                  ground: float) -> RefResult:
    """Spring hopper (theta, theta_dot, y_dot) by tests/reference_hopper.reference_spring
    (its stance cap is the model's: STANCE_CAP_DAMPED_PERIODS damped leg periods)."""
    p = model.params
    th, om, v0 = (float(v) for v in state)
    v_unit = math.sqrt(p.g * p.l0)
    if abs(v0) <= NEAR_TIE * v_unit and v0 != 0.0:
        return undecided("liftoff speed near 0", near_tie=True)
    if v0 <= 0.0:
        return failure("no_flight", note="y_dot <= 0 at the liftoff section")
    disc = v0 * v0 - 2.0 * p.g * ground
    if abs(disc) <= NEAR_TIE * v_unit ** 2:
        return undecided("the apex grazes the next ground", near_tie=True)
    if disc < 0.0:
        return failure("no_touchdown", note="the next ground is above the apex")
    if (v0 + math.sqrt(disc)) / p.g > HOPPER_FLIGHT_HORIZON:
        return undecided("flight longer than the adapter's horizon")
    if 1.5 * p.damped_period > HOPPER_STANCE_HORIZON:
        return undecided("stance longer than the adapter's horizon")
    if not (abs(th) < 1e150 and abs(om) < 1e150 and abs(float(action[0])) < 1e150):
        return undecided("state beyond the reference's range")
    rh = _module("reference_hopper")
    ref = _call(rh.reference_spring, p, [th, om, v0], float(action[0]), ground,
                pitch_atol=rh.RELATIVE_PITCH_ATOL)  # θ, θ̇ relative (a decay then growth)
    if isinstance(ref, RefResult):
        return ref
    if ref.failure is not None:
        if ref.failure == "no_touchdown":  # the closed form above found the touchdown
            return undecided("reference_spring found no touchdown the closed form finds")
        if ref.failure == "integration_failed":  # DOP853 gave up on an overflowing pitch
            # in stance: no success, but the vertical motion (independent of the pitch)
            # is not certified beyond that point either, so its failures stay acceptable
            return failure("integration_failed", "fell", "no_liftoff", "no_flight",
                           note="the reference's pitch overflows in stance")
        return failure(ref.failure, t_event=float(ref.t_stance))
    out = np.asarray(ref.state, float)
    return _finite_or_failed(out, RefResult(frozenset({None}), out,
                                            t_event=float(ref.t_stance)), p.I)


# --- SLIPPER -----------------------------------------------------------------------------
def _slipper_result(res: Any) -> tuple[bool, str | None, np.ndarray | None, float, float]:
    """(named, failure, state, t_stance, t_flight) from a SLIPPER reference's result: a
    dict (or object) with "state", "t_stance", "t_flight" and, for a first-event
    reference, "failure"."""
    get = res.get if isinstance(res, dict) else (lambda k, d=None: getattr(res, k, d))
    named = (isinstance(res, dict) and "failure" in res) or hasattr(res, "failure")
    fail = get("failure", None) if named else None
    state = get("state", None)
    state = None if state is None else np.asarray(state, float)
    return named, fail, state, float(get("t_stance", math.nan)), float(get("t_flight",
                                                                            math.nan))


#: the SLIPPER reference module in tests/: an event-exact scipy DOP853 integration of the
#: sympy Lagrange equations (reference_apex_stride, reference_touchdown_stride)
SLIPPER_REFERENCE = "reference_slipper"


@functools.lru_cache(maxsize=None)
def slipper_reference_names_failures() -> bool:
    """Does tests/reference_slipper provide the first-event references (results with a
    "failure" key)? Decided by what the module defines, not by a timed probe run (a
    probe that paid the sympy derivation under the reference timeout would fail, and the
    cached answer would send every later stride to the fallback)."""
    mod = _module(SLIPPER_REFERENCE)
    return all(callable(getattr(mod, name, None))
               for name in ("reference_apex_stride", "reference_touchdown_stride"))


REF_RANGE = 1e4  #: SLIPPER references are run for |lengths, speeds, rates| below this
#: many natural units (beyond, the scipy runs take minutes and say nothing new) [-]


def _in_range(p: Any, lengths_speeds, rate: float, ground: float) -> bool:
    scale = max(p.l0, math.sqrt(p.g * p.l0))
    return bool(np.all(np.abs(lengths_speeds) < REF_RANGE * scale)
                and abs(rate) < REF_RANGE * math.sqrt(p.g / p.l0)
                and abs(ground) < REF_RANGE * p.l0)


#: stance horizon of the event-augmented SLIPPER fallback: twice the kernels' cap of four
#: spring periods 2 pi sqrt(M/k) (a later liftoff is a no_liftoff for both) [periods]
SLIPPER_HORIZON_PERIODS = 8.0


def _slipper_stance_events(p: Any, y0: np.ndarray, c0: float, kp: float):
    """The module's Lagrange equations (lambdified sympy) from touchdown to the first
    event: (outcome, t, y, margin) with outcome None (liftoff), "fell" (body or hip at
    the ground, theta leaving (0, pi), or l <= LEG_COLLAPSE l0), "reversed" (COM vx <= 0),
    "no_liftoff" (none within the horizon), "undecided" (scipy failed)."""
    mod = _module(SLIPPER_REFERENCE)
    Mf, ff, _ = mod.lambdified()
    pr = mod.pvec(p)
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M

    def rhs(t, y):
        tau = c0 - kp * y[5]
        a = np.linalg.solve(np.array(Mf(*y, tau, *pr), dtype=float),
                            np.array(ff(*y, tau, *pr), dtype=float).ravel())
        return [y[3], y[4], y[5], a[0], a[1], a[2]]

    def com_vx(y):
        vx_hip = -y[3] * math.cos(y[1]) + y[0] * y[4] * math.sin(y[1])
        return vx_hip - rho_f * y[5] * math.cos(y[2])

    y0 = np.array(y0, float)
    y0[0] = p.l0  # touchdown: the leg is at rest length (not l0 +- round-off)
    v_unit = max(math.sqrt(p.g * p.l0), math.hypot(y0[3], p.l0 * y0[4]),
                 rho_f * abs(y0[5]))
    events = [
        Event(lambda y: y[0] - p.l0, 1, None, 2, p.l0),
        Event(lambda y: y[0] * math.sin(y[1]), -1, "fell", 0, p.l0),
        Event(lambda y: y[0] * math.sin(y[1]) - p.r_c * math.cos(y[2]), -1, "fell", 0, p.l0),
        Event(lambda y: y[0] - LEG_COLLAPSE * p.l0, -1, "fell", 0, p.l0),
        Event(com_vx, -1, "reversed", 1, v_unit),
    ]
    horizon = SLIPPER_HORIZON_PERIODS * 2.0 * math.pi * math.sqrt(M / p.k)
    out, t_ev, y, margin = first_event(
        rhs, y0, horizon, events,
        extra_margins=[(com_vx, v_unit), (lambda y: y[3], v_unit),
                       (lambda y: y[0] * math.sin(y[1]) - p.r_c * math.cos(y[2]), p.l0)])
    return out, t_ev, y, margin


def _slipper_fallback(p: Any, action, z_td: np.ndarray, beta: float, ground_td: float,
                      next_ground: float | None) -> RefResult:
    """From a COM touchdown state z_td = (x, y, vx, vy, phi, phi_dot) (start frame, stance
    ground at ``ground_td``): event-augmented stance, then the rise to the apex and, if
    ``next_ground`` is given (touchdown section), the fall to the next touchdown, both
    in closed form (``oracle``)."""
    mod = _module(SLIPPER_REFERENCE)
    pd = oracle.Pendulum.of(p)
    c0, kp = mod.torque_law(p, action)
    x_foot, y_td = mod.com_to_stance(p, z_td, beta, ground_td)
    out, t_st, y_lo, margin = _slipper_stance_events(p, y_td, c0, kp)
    tie = margin <= NEAR_TIE
    if out == UNDECIDED:
        return undecided("the stance integration failed", near_tie=tie)
    if out is not None:
        return failure(out, t_event=t_st, near_tie=tie)
    zB = mod.stance_to_com(p, y_lo, x_foot, ground_td)
    v_unit = max(math.sqrt(p.g * p.l0), math.hypot(zB[2], zB[3]))
    if abs(zB[3]) <= NEAR_TIE * v_unit:
        tie = True
    if zB[3] <= 0.0:
        return failure("no_flight", t_event=t_st, near_tie=tie)
    t_rise = zB[3] / p.g
    y_apex = zB[1] - ground_td + 0.5 * zB[3] ** 2 / p.g  # above the stance ground
    ph_apex = zB[4] + zB[5] * t_rise
    apex = np.array([y_apex, zB[2], math.remainder(ph_apex, 2 * math.pi), zB[5]])
    if oracle.slipper_rise_check(pd, apex, t_rise, 0.0):
        return failure("fell", t_event=t_st, near_tie=tie,
                       note="the body reaches the ground in the rise")
    if next_ground is None:
        return RefResult(frozenset({None}), apex, t_event=t_st, near_tie=tie)
    start = np.array([y_apex, zB[2], ph_apex, zB[5]])
    v = oracle.slipper_apex_flight(pd, start, beta, next_ground)
    if v.tokens is None:
        return undecided("near tie in the flight to the next touchdown", near_tie=True)
    if v.tokens != {"stance"}:
        return failure(*sorted({_TOKEN_NAMES[t] for t in v.tokens}), t_event=t_st,
                       near_tie=tie, note="at the next touchdown")
    t = v.t_touchdown
    vy = -p.g * t
    ph = ph_apex + zB[5] * t
    return RefResult(frozenset({None}), np.array([math.hypot(zB[2], vy), math.atan2(-vy, zB[2]),
                                                  math.remainder(ph, 2 * math.pi), zB[5]]),
                     t_event=t_st, near_tie=tie)


def slipper_apex(model: Any, state: np.ndarray, action: np.ndarray,
                 ground: float) -> RefResult:
    """SLIPPER apex section: reference_slipper.reference_apex_stride if it names
    failures, else its Lagrange equations with the vocabulary's events
    (:func:`_slipper_fallback`); the first flight in closed form either way."""
    p = model.params
    pd = oracle.Pendulum.of(p)
    beta = float(action[0])
    verdict = oracle.slipper_apex_flight(pd, state, beta, ground)
    pre = _pre_stance(verdict.tokens, verdict.why)
    if pre is not None:
        return pre
    if not _in_range(p, state[:2], state[3], ground):
        return undecided("state beyond the reference's range")
    if not slipper_reference_names_failures():
        y_c, vx, ph, phd = (float(v) for v in state)
        t = verdict.t_touchdown
        z = np.array([vx * t, y_c - 0.5 * p.g * t * t, vx, -p.g * t, ph + phd * t, phd])
        return _slipper_fallback(p, action, z, beta, ground, None)
    mod = _module(SLIPPER_REFERENCE)
    try:
        res = mod.reference_apex_stride(p, [float(v) for v in state],
                                        [float(a) for a in action], ground)
    except Exception as e:  # noqa: BLE001
        return undecided(f"reference raised {type(e).__name__}: {e}"[:200])
    named, fail, ref_state, t_st, t_fl = _slipper_result(res)
    if fail is not None:
        return failure(fail, t_event=t_st)
    if ref_state is None or not np.all(np.isfinite(ref_state)):
        return undecided("reference returned no finite state")
    return RefResult(frozenset({None}), ref_state, t_event=t_st)


def slipper_touchdown(model: Any, state: np.ndarray, action: np.ndarray,
                      ground: float) -> RefResult:
    """SLIPPER touchdown section (the hip's or the COM's velocity, ``model.velocity``):
    reference_touchdown_stride if the module's references name failures, else
    :func:`_slipper_fallback`. Held speed: the state is (delta, phi, phi_dot) at
    model.speed."""
    p = model.params
    pd = oracle.Pendulum.of(p)
    beta = float(action[0])
    held = model.speed is not None
    full = np.concatenate([[model.speed], state]) if held else np.asarray(state, float)
    com = pd.com_touchdown(full, model.velocity)
    pre = _pre_stance(oracle.slipper_touchdown_start(pd, p.r_c, com, beta))
    if pre is not None:
        return pre
    if not _in_range(p, full[:1], full[3], ground):
        return undecided("state beyond the reference's range")
    v, delta, ph, phd = (float(x) for x in com)
    if not slipper_reference_names_failures():
        if model.velocity == "hip":  # (the fallback reports the COM's speed and angle)
            return undecided("the fallback reference is for the COM section only")
        M = p.m_f + p.m_b
        yc = p.l0 * math.sin(beta) - p.m_b / M * p.r_c * math.cos(ph)
        z = np.array([0.0, yc, v * math.cos(delta), -v * math.sin(delta), ph, phd])
        res = _slipper_fallback(p, action, z, beta, 0.0, ground)
    else:
        mod = _module(SLIPPER_REFERENCE)
        try:
            out = mod.reference_touchdown_stride(p, [float(x) for x in full],
                                                 [float(a) for a in action],
                                                 velocity=model.velocity, ground=ground)
        except Exception as e:  # noqa: BLE001
            return undecided(f"reference raised {type(e).__name__}: {e}"[:200])
        _, fail, ref_state, t_st, _ = _slipper_result(out)
        if fail is not None:
            return failure(fail, t_event=t_st)
        if ref_state is None or not np.all(np.isfinite(ref_state)):
            return undecided("reference returned no finite state")
        res = RefResult(frozenset({None}), ref_state, t_event=t_st)
    if held and res.state is not None:
        res.extra["speed"] = float(res.state[0])
        res.state = res.state[1:]
    return res
