"""Independent slow reference for SLIPPER (tests and benchmarks only, never the product).

* **Stance**: the Euler–Lagrange equations of the sympy derivation in
  ``tools/derive_slipper.py``, lambdified (M(q) q'' = f(q, q', tau) solved by numpy at every
  call, not the generated Cramer code of the kernel), integrated by scipy's DOP853 at
  rtol = atol = 1e-12 (atol in the natural unit of each coordinate). Events: every stance
  event function (body height, theta, pi - theta, leg collapse, COM horizontal velocity,
  liftoff) is checked on a grid of 16 points inside each DOP853 step of the dense output,
  so a crossing and re-crossing inside one step is seen too; the first crossing is located
  by ``brentq`` on the dense output (order 7, error-controlled like the steps) and the
  earliest event wins (exact ties: fell, then reversed, then liftoff).
* **Flight**: the closed-form ballistic COM with the pendulum turning at a constant rate;
  the hip-touchdown and body-strike functions are sampled densely (64 points per pendulum
  turn, at least 2048 per flight), each sampled local minimum is polished by a bounded scalar
  minimisation (so a brief dip between samples is found), and the first crossing is located
  by ``brentq``. This is a different algorithm from the kernel's (which cuts the flight into
  convex and concave pieces).
* Point-mass <-> COM conversions written out here from the definitions
  (docs/models.md, "Geometry and the φ offset"):
  hip = COM + (m_b r_c / M)(sin phi, cos phi), body = hip - r_c (sin phi, cos phi).

The outcome names follow the failure vocabulary (slip_envs.models.base.FAILURES): the first
event in time decides. :func:`reference_apex_stride` and :func:`reference_touchdown_stride`
return a dict with ``failure`` (None or a name), ``state`` (NaN on a failure), ``t_stance``,
``t_flight`` and the stance states at touchdown and liftoff.
"""
from __future__ import annotations

import functools
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

from slip_envs.models.slipper import LEG_COLLAPSE, STANCE_CAP_PERIODS, SLIPPERParams

ROOT = Path(__file__).resolve().parents[1]
RTOL = ATOL = 1e-12  #: DOP853 tolerances (atol times each coordinate's natural unit)
#: the stance solver: DOP853; a stiff P law (microsecond relaxation against a stance of a
#: second) needs an implicit one, "Radau" (tests of such strides set it)
METHOD = "DOP853"
SCAN = 16  #: event-function samples inside each DOP853 step [-]
STOP_MARGIN = 1e-9  #: the solver stops this far (in units) past an event [-]
FLIGHT_PER_TURN = 64  #: flight samples per pendulum turn [-]
FLIGHT_MIN_SAMPLES = 2048  #: flight samples at least [-]
FLIGHT_MAX_SAMPLES = 4_000_000  #: flight samples at most [-]


@functools.lru_cache(maxsize=None)
def derive_module():
    """tools/derive_slipper.py imported as a module."""
    spec = importlib.util.spec_from_file_location("derive_slipper",
                                                  ROOT / "tools" / "derive_slipper.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["derive_slipper"] = mod
    spec.loader.exec_module(mod)
    return mod


@functools.lru_cache(maxsize=None)
def eom():
    return derive_module().derive()


@functools.lru_cache(maxsize=None)
def lambdified():
    """(M(q, qd, tau, params), f(...), E(q, qd, params)) as numpy functions."""
    e = eom()
    args = (*e.q, *e.qd, e.tau, *e.params)
    M = sp.lambdify(args, e.mass_matrix, "numpy", cse=True)
    f = sp.lambdify(args, e.forcing, "numpy", cse=True)
    E = sp.lambdify((*e.q, *e.qd, *e.params), e.energy, "numpy", cse=True)
    return M, f, E


@functools.lru_cache(maxsize=None)
def lambdified_system():
    """The 3x4 matrix (M | f) as a flat list of 12, one function of (q, qd, tau, params)
    in scalar math (fast)."""
    e = eom()
    args = (*e.q, *e.qd, e.tau, *e.params)
    return sp.lambdify(args, list(e.mass_matrix.row_join(e.forcing)), "math", cse=True)


def pvec(p: SLIPPERParams) -> tuple[float, ...]:
    return (p.m_f, p.m_b, p.r_c, p.I, p.k, p.l0, p.g)


def torque_law(p: SLIPPERParams, action) -> tuple[float, float]:
    """(c0, kp) with tau = c0 - kp phi_dot, from the definitions of
    docs/models.md, "Hip torque modes (`hip_mode`)"."""
    if p.hip_mode == "none":
        return 0.0, 0.0
    if p.hip_mode == "constant":
        return p.hip_torque, 0.0
    des = action[1] if p.pitch_rate_action else p.phi_dot_des
    return p.hip_gain * des, p.hip_gain


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def stance_energy(p: SLIPPERParams, y) -> float:
    return float(lambdified()[2](*y, *pvec(p)))


# --- conversions, from the definitions ---------------------------------------------------
def com_to_stance(p: SLIPPERParams, z, beta: float, ground: float):
    """COM flight state (x, y, vx, vy, phi, phi_dot) at touchdown -> foot x and the stance
    state (l, theta, phi, l_dot, theta_dot, phi_dot)."""
    M = p.m_f + p.m_b
    xc, yc, vxc, vyc, ph, phd = z
    a = p.m_b / M * p.r_c
    xh, yh = xc + a * math.sin(ph), yc + a * math.cos(ph)
    vxh, vyh = vxc + a * phd * math.cos(ph), vyc - a * phd * math.sin(ph)
    x_foot = xh + p.l0 * math.cos(beta)
    rx, ry = xh - x_foot, yh - ground  # hip relative to the foot = (-l cos th, l sin th)
    l = math.hypot(rx, ry)
    th = math.atan2(ry, -rx)
    ld = (rx * vxh + ry * vyh) / l
    thd = (ry * vxh - rx * vyh) / l ** 2
    return x_foot, np.array([l, th, ph, ld, thd, phd])


def stance_to_com(p: SLIPPERParams, y, x_foot: float, ground: float):
    """Stance state -> COM flight state (x, y, vx, vy, phi, phi_dot), via the point masses."""
    l, th, ph, ld, thd, phd = y
    xh, yh = x_foot - l * math.cos(th), ground + l * math.sin(th)
    vxh = -ld * math.cos(th) + l * thd * math.sin(th)
    vyh = ld * math.sin(th) + l * thd * math.cos(th)
    xb, yb = xh - p.r_c * math.sin(ph), yh - p.r_c * math.cos(ph)
    vxb, vyb = vxh - p.r_c * phd * math.cos(ph), vyh + p.r_c * phd * math.sin(ph)
    M = p.m_f + p.m_b
    return np.array([(p.m_f * xh + p.m_b * xb) / M, (p.m_f * yh + p.m_b * yb) / M,
                     (p.m_f * vxh + p.m_b * vxb) / M, (p.m_f * vyh + p.m_b * vyb) / M, ph, phd])


def hip_velocity(p: SLIPPERParams, z) -> tuple[float, float]:
    M = p.m_f + p.m_b
    a = p.m_b / M * p.r_c
    return z[2] + a * z[5] * math.cos(z[4]), z[3] - a * z[5] * math.sin(z[4])


# --- stance -------------------------------------------------------------------------------
def _units(p: SLIPPERParams) -> np.ndarray:
    v = math.sqrt(p.g * p.l0)
    w = math.sqrt(p.g / p.l0)
    return np.array([p.l0, 1.0, 1.0, v, w, w])


def _event_values(p: SLIPPERParams, Y: np.ndarray) -> np.ndarray:
    """Rows: body height, theta, pi - theta, l - collapse, COM vx, l0 - l (liftoff)."""
    l, th, ph, ld, thd, phd = Y
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    vxc = -ld * np.cos(th) + l * thd * np.sin(th) - rho_f * phd * np.cos(ph)
    return np.array([l * np.sin(th) - p.r_c * np.cos(ph), th, np.pi - th,
                     l - LEG_COLLAPSE * p.l0, vxc, p.l0 - l])


#: stance event rows -> outcome, in the tie order (fell, reversed, liftoff)
_STANCE_OUTCOME = ("fell", "fell", "fell", "fell", "reversed", "liftoff")


def reference_stance(p: SLIPPERParams, y0, c0: float, kp: float) -> tuple[str, float, np.ndarray]:
    """Stance from touchdown: (outcome, time from touchdown, state at the event).

    outcome is "liftoff", "fell", "reversed" or "no_liftoff" (at the stance time cap
    STANCE_CAP_PERIODS spring periods 2 pi sqrt(M/k)). The solver stops a hair past an
    event (STOP_MARGIN of the unit, so nothing fires at touchdown, where l = l0); the
    first crossing of each event function is then found on its dense output."""
    system = lambdified_system()
    pr = pvec(p)
    M = p.m_f + p.m_b
    t_cap = STANCE_CAP_PERIODS * 2.0 * math.pi * math.sqrt(M / p.k)

    def rhs(t, y):
        tau = c0 - kp * y[5]
        A = np.array(system(*y, tau, *pr), dtype=float).reshape(3, 4)
        a = np.linalg.solve(A[:, :3], A[:, 3])
        return [y[3], y[4], y[5], a[0], a[1], a[2]]

    margins = STOP_MARGIN * np.array([p.l0, 1.0, 1.0, p.l0, math.sqrt(p.g * p.l0), p.l0])

    def stopper(i):
        def ev(t, y):
            return _event_values(p, np.asarray(y).reshape(6, 1))[i, 0] + margins[i]
        ev.terminal = True
        ev.direction = -1
        return ev

    atol = ATOL * _units(p)
    sol = solve_ivp(rhs, (0.0, t_cap), np.asarray(y0, float), method=METHOD, rtol=RTOL,
                    atol=atol, events=[stopper(i) for i in range(6)], dense_output=True)
    # dense scan of every step for the first event (a crossing and re-crossing inside a
    # step included); liftoff counts only after the leg has been shorter than l0
    ts = sol.t
    grid = np.concatenate([[0.0]] + [np.linspace(ts[i], ts[i + 1], SCAN + 1)[1:]
                                     for i in range(len(ts) - 1)])

    def G(i, t):
        return _event_values(p, sol.sol(t).reshape(6, 1))[i, 0]

    vals = _event_values(p, sol.sol(grid))
    vals[5, 0] = 1.0  # l = l0 at touchdown is not a liftoff
    hit = vals <= 0.0
    if not hit.any():
        return "no_liftoff", t_cap, sol.y[:, -1]
    first = int(np.argmax(hit.any(axis=0)))
    if first == 0:  # at touchdown already (the callers check this first)
        return _STANCE_OUTCOME[int(np.argmax(hit[:, 0]))], 0.0, np.asarray(y0, float)
    best_t, best_i = math.inf, -1
    for i in range(6):
        if not hit[i, first]:
            continue
        a, b = grid[first - 1], grid[first]
        if i == 5 and first == 1:  # a stance shorter than one scan interval
            a = 0.5 * b
            while G(5, a) <= 0.0 and a > 1e-16 * b:
                a *= 0.5
            if G(5, a) <= 0.0:  # the leg never shortened: it leaves at once
                a = b = 0.0
        t_i = b if a == b else brentq(lambda t: G(i, t), a, b, xtol=1e-16 * max(b, 1e-300),
                                      rtol=4 * np.finfo(float).eps)
        if t_i < best_t:  # strict: on an exact tie the earlier row (the priority) stays
            best_t, best_i = t_i, i
    return _STANCE_OUTCOME[best_i], best_t, sol.sol(best_t)


# --- flight -------------------------------------------------------------------------------
def first_crossing(fun, t0: float, t1: float, rate: float) -> float | None:
    """First t in [t0, t1] with fun(t) <= 0 (fun(t0) > 0 expected), or None.

    ``rate`` [rad/s] is the pendulum's turning rate: the grid has FLIGHT_PER_TURN samples
    per turn and FLIGHT_MIN_SAMPLES at least; every sampled local minimum is polished."""
    if not t1 > t0:
        return t0 if fun(t0) <= 0.0 else None
    n = int(min(FLIGHT_MAX_SAMPLES, max(FLIGHT_MIN_SAMPLES,
                                       FLIGHT_PER_TURN * abs(rate) * (t1 - t0) / (2 * math.pi))))
    t = np.linspace(t0, t1, n + 1)
    v = fun(t)
    if v[0] <= 0.0:
        return t0
    cand = []
    below = np.flatnonzero(v <= 0.0)
    if below.size:
        j = int(below[0])
        cand.append((t[j - 1], t[j]))
    # dips between samples: polish each sampled local minimum that comes earlier
    loc = np.flatnonzero((v[1:-1] <= v[:-2]) & (v[1:-1] <= v[2:])) + 1
    for j in loc:
        if cand and t[j] >= cand[0][1]:
            break
        r = minimize_scalar(fun, bounds=(t[j - 1], t[j + 1]), method="bounded",
                            options={"xatol": 1e-15 * max(1.0, t[j + 1])})
        if r.fun <= 0.0:
            cand.insert(0, (t[j - 1], float(r.x)))
            break
    if not cand:
        return None
    a, b = cand[0]
    if fun(a) <= 0.0:
        return a
    return brentq(fun, a, b, xtol=1e-16 * max(b, 1e-300), rtol=4 * np.finfo(float).eps)


def _flight_funcs(p: SLIPPERParams, y0: float, vy0: float, ph0: float, phd: float,
                  ground: float, h_td: float):
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    rho_b = p.m_f * p.r_c / M

    def yc(t):
        return y0 + vy0 * t - 0.5 * p.g * t * t

    def hip_above(t):  # hip height minus the touchdown height over `ground`
        return yc(t) + rho_f * np.cos(ph0 + phd * t) - ground - h_td

    def body(t):  # body height over `ground`
        return yc(t) - rho_b * np.cos(ph0 + phd * t) - ground

    return hip_above, body


def fall_to_touchdown(p: SLIPPERParams, y0: float, ph0: float, phd: float, ground: float,
                      h_td: float) -> tuple[str | None, float]:
    """From a COM apex (height y0, vy = 0) to the first downward crossing of the hip through
    ground + h_td: (None or "no_touchdown" or "fell", time)."""
    hip_above, body = _flight_funcs(p, y0, 0.0, ph0, phd, ground, h_td)
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    if hip_above(0.0) < 0.0:
        return "no_touchdown", math.nan
    if hip_above(0.0) == 0.0 and rho_f * phd * math.sin(ph0) >= 0.0:
        t_td = 0.0  # at the touchdown height and not rising
    else:
        t_hi = math.sqrt(2.0 * max(0.0, y0 - ground - h_td + 2.0 * rho_f) / p.g) * (1 + 1e-9)
        eps_t = 0.0
        if hip_above(0.0) == 0.0:  # rising out of the touchdown height: skip the start
            eps_t = 1e-12 * max(t_hi, 1e-300)
        t_td = first_crossing(hip_above, eps_t, t_hi, phd)
        if t_td is None:
            raise AssertionError("reference: no touchdown before the envelope says so")
    t_b = first_crossing(body, 0.0, t_td, phd)
    if t_b is not None and t_b <= t_td:
        return "fell", t_b
    return None, t_td


# --- strides ------------------------------------------------------------------------------
def _failed(name: str, t_stance=math.nan, **extra) -> dict:
    return {"failure": name, "state": None, "t_stance": t_stance, "t_flight": math.nan, **extra}


def _stance_and_rise(p: SLIPPERParams, z_td, beta: float, ground: float, c0: float, kp: float,
                     velocity_of_section: str | None = None) -> dict:
    """Touchdown checks, stance, liftoff checks and the flight up to the apex."""
    M = p.m_f + p.m_b
    x_foot, y_td = com_to_stance(p, z_td, beta, ground)
    if z_td[1] - (p.m_f * p.r_c / M) * math.cos(z_td[4]) - ground <= 0.0:
        return _failed("fell", touchdown_state=y_td)
    if velocity_of_section is not None and hip_velocity(p, z_td)[1] > 0.0:
        return _failed("no_touchdown", touchdown_state=y_td)
    if y_td[3] >= 0.0:
        return _failed("no_touchdown", touchdown_state=y_td)
    if z_td[2] <= 0.0:
        return _failed("reversed", 0.0, touchdown_state=y_td)
    outcome, tS, y_lo = reference_stance(p, y_td, c0, kp)
    if outcome != "liftoff":
        return _failed(outcome, tS, touchdown_state=y_td)
    z_lo = stance_to_com(p, y_lo, x_foot, ground)
    if z_lo[3] <= 0.0:
        return _failed("no_flight", tS, touchdown_state=y_td, liftoff_state=y_lo)
    t_up = z_lo[3] / p.g
    _, body = _flight_funcs(p, z_lo[1], z_lo[3], z_lo[4], z_lo[5], ground, 0.0)
    t_b = first_crossing(body, 0.0, t_up, z_lo[5])
    if t_b is not None:
        return _failed("fell", tS, touchdown_state=y_td, liftoff_state=y_lo)
    apex = np.array([z_lo[0] + z_lo[2] * t_up, z_lo[1] + 0.5 * z_lo[3] * t_up, z_lo[2], 0.0,
                     z_lo[4] + z_lo[5] * t_up, z_lo[5]])
    return {"failure": None, "t_stance": tS, "t_up": t_up, "apex": apex,
            "touchdown_state": y_td, "liftoff_state": y_lo, "x_foot": x_foot}


def reference_apex_stride(p: SLIPPERParams, state, action, ground: float = 0.0) -> dict:
    """Apex -> apex (SLIPPER's apex section), next ground ``ground`` relative to the last."""
    beta = float(action[0])
    c0, kp = torque_law(p, action)
    y_c, vx, ph, phd = (float(v) for v in state)
    h_td = p.l0 * math.sin(beta)
    why, tA = fall_to_touchdown(p, y_c, ph, phd, ground, h_td)
    if why is not None:
        return _failed(why)
    zA = np.array([vx * tA, y_c - 0.5 * p.g * tA * tA, vx, -p.g * tA, ph + phd * tA, phd])
    r = _stance_and_rise(p, zA, beta, ground, c0, kp)
    if r["failure"] is not None:
        return r
    a = r["apex"]
    r["state"] = np.array([a[1] - ground, a[2], wrap(a[4]), a[5]])
    r["t_flight"] = tA + r["t_up"]
    r["stride_length"] = a[0]
    return r


def reference_touchdown_stride(p: SLIPPERParams, full_state, action, velocity: str = "hip",
                               ground: float = 0.0) -> dict:
    """Touchdown -> touchdown, state (speed, delta, phi, phi_dot) of the ``velocity`` ("hip":
    the frame mass, the source's; "com") at touchdown (hip at l0 sin beta over its ground)."""
    beta = float(action[0])
    c0, kp = torque_law(p, action)
    v, delta, ph, phd = (float(x) for x in full_state)
    M = p.m_f + p.m_b
    a = p.m_b / M * p.r_c
    h_td = p.l0 * math.sin(beta)
    vx, vy = v * math.cos(delta), -v * math.sin(delta)
    if velocity == "hip":  # COM velocity from the hip's
        vx, vy = vx - a * phd * math.cos(ph), vy + a * phd * math.sin(ph)
    z_td = np.array([0.0, h_td - a * math.cos(ph), vx, vy, ph, phd])
    r = _stance_and_rise(p, z_td, beta, 0.0, c0, kp, velocity_of_section=velocity)
    if r["failure"] is not None:
        return r
    ap = r["apex"]
    why, tA = fall_to_touchdown(p, ap[1], ap[4], ap[5], ground, h_td)
    if why is not None:
        return _failed(why, r["t_stance"])
    zA = np.array([ap[0] + ap[2] * tA, ap[1] - 0.5 * p.g * tA * tA, ap[2], -p.g * tA,
                   ap[4] + ap[5] * tA, ap[5]])
    wx, wy = (hip_velocity(p, zA) if velocity == "hip" else (zA[2], zA[3]))
    r["state"] = np.array([math.hypot(wx, wy), math.atan2(-wy, wx), wrap(zA[4]), zA[5]])
    r["t_flight"] = r["t_up"] + tA
    r["apex_state"] = np.array([ap[1], ap[2], wrap(ap[4]), ap[5]])
    return r


def rel_error(p: SLIPPERParams, got, ref, kind: str = "apex") -> float:
    """The accuracy contract's error: max_i |x_i - ref_i| / max(|ref_i|, u_i) with u_i the
    natural unit (l0, sqrt(g l0), 1 rad, sqrt(g/l0))."""
    v = math.sqrt(p.g * p.l0)
    w = math.sqrt(p.g / p.l0)
    units = {"apex": (p.l0, v, 1.0, w), "touchdown": (v, 1.0, 1.0, w)}[kind]
    got = np.asarray(got, float)
    ref = np.asarray(ref, float)
    d = np.abs(got - ref)
    if kind == "apex":
        d[2] = abs(wrap(got[2] - ref[2]))
    else:
        d[1] = abs(wrap(got[1] - ref[1]))
        d[2] = abs(wrap(got[2] - ref[2]))
    return float(np.max(d / np.maximum(np.abs(ref), units)))
