"""Compiled SLIPPER strides: flight, touchdown, stance, liftoff, and the stride drivers.

One function per phase, each returning a named result (numba namedtuples); the drivers
write one structured record (:data:`RESULT_DTYPE`) per stride, so that a single stride and
a batch of them (``prange``) run the same code and give bit-identical rows. The physics and
the accuracy rules are documented in :mod:`slip_envs.models.slipper`; this module is their
implementation:

* **Flight** (:func:`first_root_quad_cos`): hip height minus touchdown height, and body
  height, are a concave parabola in time plus a sinusoid of the pendulum angle,
  ``F(t) = c0 + c1 t + c2 t^2 + rho cos(phi0 + omega t)``. ``F'' = 2 c2 - rho omega^2 cos``
  changes sign only where ``cos(phi) = 2 c2 / (rho omega^2)``; between those angles ``F`` is
  convex or concave, so its minimum on each piece is known exactly (an end point, or the
  zero of the monotone ``F'`` on a convex piece). The first root is therefore bracketed
  exactly, however fast the body spins. The parabola bounds ``F`` to within ``rho``, so the
  first root lies within one pendulum turn of where the lower envelope reaches zero: the
  search needs a handful of pieces (at most ``MAX_FLIGHT_PIECES``).
* **Stance** (:func:`stance`): the generated Gragg–Bulirsch–Stoer step (``_slipper_eom``)
  with the tableau's error estimate; the step is chosen from every time scale at touchdown
  (:func:`initial_step`), halved where the estimate exceeds the tolerance (``STEP_TOL``, and
  error per unit step over a typical stance, ``STANCE_TOL_FACTOR``) and grown back when it
  is small; a conservative stance must also conserve energy to ``ENERGY_TOL`` or it is
  integrated again with half the step (at most ``MAX_REFINE`` times). The error units are
  the natural ones; where the next flight amplifies liftoff errors into the next section's
  angles by more than ``TWO_PASS_RATIO`` (a fast spin), the stance is integrated a second
  time with units tightened by that amplification. Events are found inside every step on
  quintic Hermite interpolants (value, rate and acceleration at both ends) by their
  Bernstein coefficients (no sign change is missed, a crossing and re-crossing inside one
  step included), then located with the integrator itself by safeguarded Newton on the step
  length; the first event in time wins, exact ties in the order fell, reversed, liftoff.
  ``integration_failed`` means the tolerance could not be met within ``MAX_HALVINGS``
  halvings or ``MAX_STANCE_STEPS`` steps, or non-finite numbers.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from slip_envs.models._slipper_eom import stance_energy, stance_field, stance_step
from slip_envs.models._slipper_stiff import STIFF_SCRATCH_ROWS, stiff_step
from slip_envs.models.base import (
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    CODE_REVERSED,
)

# --- integrator and event settings ---------------------------------------------------
#: initial stance step = STEP_FRACTION x (shortest stance time scale at touchdown) [-]
STEP_FRACTION = 0.5
STEP_TOL = 1e-10  #: max scaled error estimate of an accepted stance step [-]
#: ... and at most STANCE_TOL_FACTOR x STEP_TOL x h / (pi sqrt(M/k)): the errors of a stance
#: of typical length pi sqrt(M/k) add up to STANCE_TOL_FACTOR x STEP_TOL, however many
#: steps it takes (error per unit step) [-]
STANCE_TOL_FACTOR = 10.0
#: ... but never below this: the error estimate's own round-off floor (in the scaled
#: units), which halving cannot get under [-]
STEP_TOL_FLOOR = 1e-12
#: the stance error units are never tightened below this fraction of the natural unit [-]
UNIT_FLOOR = 1e-3
#: liftoff errors amplified by the next flight more than this: the stance runs again with
#: units tightened by the amplification [-]
TWO_PASS_RATIO = 3.0
#: ... and if UNIT_FLOOR keeps those units more than this above what the flight needs,
#: the next state cannot be certified: integration_failed [-]
MAX_UNIT_DEFICIT = 10.0
#: conservative stances: |E(liftoff) - E(touchdown)| <= ENERGY_TOL max(|E|, M g l0) [-]
ENERGY_TOL = 1e-10
MAX_HALVINGS = 24  #: halvings of one stance step before integration_failed [-]
#: after a halving the step doubles back (up to the initial step) when the error estimate
#: times this is below the tolerance (the estimate grows like h^11 for the order-10 entry)
STEP_GROWTH = 4096.0
MAX_REFINE = 3  #: stance re-integrations with half the step for the energy check [-]
STANCE_CAP_PERIODS = 4.0  #: stance time cap, in spring periods 2 pi sqrt(M/k) [-]
MAX_STANCE_STEPS = 10_000  #: stance integrator steps, all passes together, before
#: integration_failed (an explicit step costs ~1 µs: ~10 ms quiet, ~25 ms in a loaded fuzz) [-]
#: the same cap for a stance on the linearly implicit (stiff) step, whose steps cost about
#: 4-6 µs: ~8 ms quiet, ~30 ms in a loaded fuzz (4,000 gave 52-75 ms there) [-]
MAX_STIFF_STEPS = 1_500
LEG_COLLAPSE = 0.05  #: a leg shorter than this fraction of l0 has collapsed: fell [-]
STEP_ROTATION_LIMIT = 0.5  #: max leg or pendulum rotation per stance step [rad]
STEP_SHORTENING_LIMIT = 0.25  #: max leg shortening per stance step, fraction of l [-]
#: the P law's relaxation time (I + mu r_c^2)/K_phi counts this much [-]: the extrapolated
#: midpoint rule resolves the decay well beyond its own time scale (the error estimate
#: certifies the step either way)
P_SCALE_FACTOR = 3.0
#: the hip torque's time scale sqrt((I + mu r_c^2)/|tau|) at touchdown counts this much [-]
TORQUE_SCALE_FACTOR = 1.0
#: a P law whose two torque scales put the step more than this far below all the other
#: scales is stiff: its stance runs the linearly implicit step (_slipper_stiff), whose
#: steps may grow (doubling) from the torque scale up to the other scales [-]
STIFF_RATIO = 8.0
#: The stiff step's error does not grow like h^11 with the step (its stiff part shrinks
#: as the step grows), so its step doubles on trial: when err x STIFF_GROWTH is below the
#: doubled step's tolerance, or the estimate is down to round-off (below STIFF_ROUNDOFF,
#: in the scaled units: at the tolerance floor STEP_TOL_FLOOR the explicit rule would ask
#: for an estimate below its own round-off). A trial that fails is halved back like any
#: step, and the next STIFF_GROWTH_HOLD accepted steps keep their size [-]
STIFF_GROWTH = 4.0
STIFF_ROUNDOFF = 1e-14
STIFF_GROWTH_HOLD = 8
MIN_EVENT_TIME = 5e-324  #: an event after touchdown whose time underflows: this [s]
EVENT_MAX_ITER = 60  #: integrator calls to locate one stance event [-]
EVENT_TAYLOR = 1e-6  #: a Newton correction below this (in steps) ends with a Heun step [-]
EVENT_TIE_SLACK = 1e-3  #: interpolant roots this close (in steps) are located too [-]
BERN_DEPTH = 40  #: max Bernstein subdivisions when isolating an event in a step [-]
BERN_BISECT = 60  #: iterations on the isolated interpolant root, at most [-]
BERN_ROOT_TOL = 1e-8  #: the interpolant root is located to this fraction of a step [-]
MAX_FLIGHT_PIECES = 64  #: convex/concave flight pieces searched at most [-]
ROOT_MAX_ITER = 200  #: safeguarded Newton iterations for a flight root [-]
RECORD_FLIGHT_SAMPLES = 40  #: samples per flight half when recording [-]
RECORD_SUBSTEPS = 6  #: samples per integrator step in stance when recording [-]
#: record buffer rows: three flight halves and the stance samples
MAX_RECORD = 3 * RECORD_FLIGHT_SAMPLES + RECORD_SUBSTEPS * 4096 + 8
N_REC = 11  #: record columns: t, phase, x, y, x_b, y_b, phi, x_c, y_c, l, theta

NY = 10  #: integrator state: l, theta, phi, cos theta, sin theta, cos phi, sin phi, rates

# section codes
SECTION_APEX = 0
SECTION_TOUCHDOWN_COM = 1
SECTION_TOUCHDOWN_HIP = 2

# codes for bad inputs found by the kernel's own guard (the front ends check first)
BAD_STATE = -1
BAD_ACTION = -2
BAD_BETA = -3
BAD_GROUND = -4
BAD_SPEED = -5

#: The model, as the kernels see it. Hip mode 0 "none", 1 "constant", 2 "p"; section
#: SECTION_*; speed: the held touchdown speed of a reduced touchdown section [m/s], else -1;
#: step_tol: the stance steps' error tolerance (STEP_TOL).
Config = namedtuple("Config", ("m_f", "m_b", "r_c", "I", "k", "l0", "g", "hip_mode",
                               "hip_gain", "hip_torque", "phi_dot_des", "rate_action",
                               "step_fraction", "section", "speed", "step_tol"))

#: One stride's results, one record per stride (all float64, so that Python can read a
#: record with one ``tolist()`` of its float64 view, by the offsets of this dtype).
#: Stance states are (l, theta, phi, l_dot, theta_dot, phi_dot); COM states (x, y, vx, vy)
#: in the frame of the stride's start (start COM x = 0, heights from the last stance's
#: ground).
RESULT_DTYPE = np.dtype([
    ("code", np.float64),  # 0 or a failure code (slip_envs.models.base.FAILURE_CODES)
    ("state", np.float64, (4,)),  # next section state (touchdown sections: speed first)
    ("t_stance", np.float64),  # [s]
    ("t_flight", np.float64),  # [s]
    ("stride_length", np.float64),  # COM x from section to section [m]
    ("energy", np.float64),  # section energy of the next state [J]
    ("hip_work", np.float64),  # stance work of the hip torque [J] (0 if no stance)
    ("touchdown_speed", np.float64),  # COM speed at touchdown [m/s]
    ("touchdown_delta", np.float64),  # COM velocity angle below horizontal [rad]
    ("touchdown_state", np.float64, (6,)),
    ("liftoff_state", np.float64, (6,)),
    ("touchdown_com", np.float64, (4,)),
    ("liftoff_com", np.float64, (4,)),
    ("apex", np.float64, (4,)),  # (y_c from its ground, vx_c, phi, phi_dot) in the stride
    ("foot_x", np.float64),  # [m], start frame
    ("t_touchdown", np.float64),  # from the stride's start [s]
    ("steps", np.float64),  # stance integrator calls (steps, rejected ones, event location)
    ("n_record", np.float64),  # rows written to the record buffer
])

# named results of the phases
Derived = namedtuple("Derived", ("M", "rho_f", "rho_b", "j_pitch", "j_body", "m_eff",
                                 "t_spring", "t_cap"))
Fall = namedtuple("Fall", ("code", "t"))
Touchdown = namedtuple("Touchdown", ("code", "x_hip", "vx_hip", "vy_hip", "l_dot",
                                     "theta_dot"))
StanceEnd = namedtuple("StanceEnd", ("code", "t", "steps", "l", "theta", "phi", "l_dot",
                                     "theta_dot", "phi_dot", "work", "n_record"))
Com = namedtuple("Com", ("x", "y", "vx", "vy"))
Located = namedtuple("Located", ("ok", "hh", "calls"))


# ------------------------------------------------------------------------------------
# Small helpers
# ------------------------------------------------------------------------------------
@njit(cache=True)
def derived(cfg):  # pragma: no cover
    """Masses, distances, inertias and time scales of the configuration."""
    M = cfg.m_f + cfg.m_b
    rho_f = cfg.m_b * cfg.r_c / M  # COM -> hip [m]
    rho_b = cfg.m_f * cfg.r_c / M  # COM -> body [m]
    j_pitch = cfg.I + cfg.m_f * cfg.m_b / M * cfg.r_c * cfg.r_c  # about the COM [kg m^2]
    j_body = cfg.I + cfg.m_b * cfg.r_c * cfg.r_c  # about the hip [kg m^2]
    # the leg spring's mode: k [M^-1]_ll, largest over the configurations at
    # sin(phi - theta) = 0, is k / m_eff with m_eff = M - (m_b r_c)^2 / (I + m_b r_c^2)
    # (>= m_f: a light hip mass makes the spring mode fast)
    m_eff = M - (cfg.m_b * cfg.r_c) ** 2 / j_body
    t_spring = math.sqrt(M / cfg.k)
    return Derived(M, rho_f, rho_b, j_pitch, j_body, m_eff, t_spring,
                   STANCE_CAP_PERIODS * 2.0 * math.pi * t_spring)


@njit(cache=True)
def torque_law(cfg, action):  # pragma: no cover
    """(c0, kp) of the hip torque tau = c0 - kp phi_dot [N m] for this stride."""
    if cfg.hip_mode == 1:
        return cfg.hip_torque, 0.0
    if cfg.hip_mode == 2:
        des = action[1] if cfg.rate_action != 0 else cfg.phi_dot_des
        return cfg.hip_gain * des, cfg.hip_gain
    return 0.0, 0.0


@njit(cache=True)
def wrap(angle):  # pragma: no cover
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _rec_row(rec, n, t, phase, xf, yf, xb, yb, ph, xc, yc, l, th):  # pragma: no cover
    if n < rec.shape[0]:
        rec[n, 0] = t
        rec[n, 1] = phase
        rec[n, 2] = xf
        rec[n, 3] = yf
        rec[n, 4] = xb
        rec[n, 5] = yb
        rec[n, 6] = ph
        rec[n, 7] = xc
        rec[n, 8] = yc
        rec[n, 9] = l
        rec[n, 10] = th
        return n + 1
    return n


@njit(cache=True)
def flight_record(rec, n, t0, x0, y0, vx, vy, ph0, phd, dur, rho_f, rho_b, g,
                  nsamp):  # pragma: no cover
    """Samples of a ballistic COM flight from (x0, y0, vx, vy) for ``dur`` seconds."""
    for i in range(nsamp):
        s = dur * i / (nsamp - 1)
        xc = x0 + vx * s
        yc = y0 + vy * s - 0.5 * g * s * s
        ph = ph0 + phd * s
        sn = math.sin(ph)
        cs = math.cos(ph)
        n = _rec_row(rec, n, t0 + s, 0.0, xc + rho_f * sn, yc + rho_f * cs,
                     xc - rho_b * sn, yc - rho_b * cs, ph, xc, yc, math.nan, math.nan)
    return n


@njit(cache=True)
def _stance_record(rec, n, t, y, x_foot, y_ground, r_c, rho_f):  # pragma: no cover
    l = y[0]
    th = y[1]
    ph = y[2]
    xf = x_foot - l * math.cos(th)
    yf = y_ground + l * math.sin(th)
    sp = math.sin(ph)
    cp = math.cos(ph)
    return _rec_row(rec, n, t, 1.0, xf, yf, xf - r_c * sp, yf - r_c * cp, ph,
                    xf - rho_f * sp, yf - rho_f * cp, l, th)


# ------------------------------------------------------------------------------------
# Flight: first root of a parabola plus a sinusoid
# ------------------------------------------------------------------------------------
@njit(cache=True)
def _qc(c0, c1, c2, rho, ph0, om, t):  # pragma: no cover
    return c0 + t * (c1 + c2 * t) + rho * math.cos(ph0 + om * t)


@njit(cache=True)
def _qc_d(c1, c2, rho, ph0, om, t):  # pragma: no cover
    return c1 + 2.0 * c2 * t - rho * om * math.sin(ph0 + om * t)


@njit(cache=True)
def _qc_dd(c2, rho, ph0, om, t):  # pragma: no cover
    return 2.0 * c2 - rho * om * om * math.cos(ph0 + om * t)


@njit(cache=True)
def _qc_solve(c0, c1, c2, rho, ph0, om, a, b):  # pragma: no cover
    """The root in (a, b] of F with F(a) > 0 >= F(b), F single-crossing there:
    safeguarded Newton (bisection when Newton leaves the bracket)."""
    t = b
    for _ in range(ROOT_MAX_ITER):
        ft = _qc(c0, c1, c2, rho, ph0, om, t)
        if ft > 0.0:
            a = t
        else:
            b = t
        if ft == 0.0 or b - a <= 4.0 * 2.220446049250313e-16 * max(abs(b), 1e-300):
            return b
        d = _qc_d(c1, c2, rho, ph0, om, t)
        tn = t - ft / d if d != 0.0 else 0.5 * (a + b)
        if not (a < tn < b):
            tn = 0.5 * (a + b)
        if tn == t:
            return b
        t = tn
    return b


@njit(cache=True)
def _qc_dmin(c1, c2, rho, ph0, om, a, b):  # pragma: no cover
    """The zero in (a, b) of F' with F'(a) < 0 < F'(b) and F' increasing (convex F)."""
    t = 0.5 * (a + b)
    for _ in range(ROOT_MAX_ITER):
        d = _qc_d(c1, c2, rho, ph0, om, t)
        if d < 0.0:
            a = t
        else:
            b = t
        if d == 0.0 or b - a <= 4.0 * 2.220446049250313e-16 * max(abs(b), 1e-300):
            return t
        dd = _qc_dd(c2, rho, ph0, om, t)
        tn = t - d / dd if dd > 0.0 else 0.5 * (a + b)
        if not (a < tn < b):
            tn = 0.5 * (a + b)
        if tn == t:
            return t
        t = tn
    return t


@njit(cache=True)
def first_root_quad_cos(c0, c1, c2, rho, ph0, om, ta, tb):  # pragma: no cover
    """First t in [ta, tb] with F(t) = c0 + c1 t + c2 t^2 + rho cos(ph0 + om t) <= 0.

    Needs c2 <= 0 (a concave parabola). Returns (found, t): found = 1 with the root, 0 if
    F > 0 on [ta, tb], -1 if the interval needs more than MAX_FLIGHT_PIECES pieces.
    Exact bracketing: ``F'' = 2 c2 - rho om^2 cos(phi)`` has one sign between the angles
    where cos(phi) = 2 c2 / (rho om^2); on a concave piece the minimum is at an end, on a
    convex piece at the zero of the increasing F'.
    """
    if rho < 0.0:  # rho cos(u) = |rho| cos(u + pi)
        rho = -rho
        ph0 = ph0 + math.pi
    if om < 0.0:  # cos(ph0 + om t) = cos(-ph0 + |om| t)
        om = -om
        ph0 = -ph0
    # the phase modulo 2 pi: a phase of thousands of radians puts its round-off (eps
    # |ph0|) above the piece boundaries' resolution, and the nudge past a boundary below
    # then steps less than that round-off, 64 times (found -1: integration_failed)
    ph0 = ph0 % (2.0 * math.pi)
    if _qc(c0, c1, c2, rho, ph0, om, ta) <= 0.0:
        return 1, ta
    if not (tb > ta):
        return 0, ta
    curv = rho * om * om  # the cosine's curvature amplitude [m/s^2]; 0 also on underflow
    if curv == 0.0:
        kappa = -2.0  # a parabola (or a spin too slow to bend it): concave
    else:
        kappa = 2.0 * c2 / curv
    if kappa <= -1.0:  # concave on the whole interval
        if _qc(c0, c1, c2, rho, ph0, om, tb) <= 0.0:
            return 1, _qc_solve(c0, c1, c2, rho, ph0, om, ta, tb)
        return 0, tb
    alpha = math.acos(kappa)  # in [pi/2, pi): concave where cos(u) > kappa
    two_pi = 2.0 * math.pi
    a = ta
    for _ in range(MAX_FLIGHT_PIECES):
        w = (ph0 + om * a) % two_pi
        if w < alpha:
            convex = False
            du = alpha - w
        elif w < two_pi - alpha:
            convex = True
            du = two_pi - alpha - w
        else:
            convex = False
            du = two_pi + alpha - w
        e = a + du / om
        if e <= a:  # rounding at a piece boundary: step into the next piece
            e = a + 1e-15 * max(abs(a), 1.0)
        if e > tb:
            e = tb
        fe = _qc(c0, c1, c2, rho, ph0, om, e)
        if not convex:
            if fe <= 0.0:
                return 1, _qc_solve(c0, c1, c2, rho, ph0, om, a, e)
        else:
            da = _qc_d(c1, c2, rho, ph0, om, a)
            de = _qc_d(c1, c2, rho, ph0, om, e)
            if da < 0.0:  # (F increasing from a: no root on this piece)
                if de <= 0.0:  # decreasing on the whole piece
                    if fe <= 0.0:
                        return 1, _qc_solve(c0, c1, c2, rho, ph0, om, a, e)
                else:
                    tm = _qc_dmin(c1, c2, rho, ph0, om, a, e)
                    if _qc(c0, c1, c2, rho, ph0, om, tm) <= 0.0:
                        return 1, _qc_solve(c0, c1, c2, rho, ph0, om, a, tm)
        if e >= tb:
            return 0, tb
        a = e
    return -1, tb


@njit(cache=True)
def _window(c0, c2, rho, om, t_start, t_end):  # pragma: no cover
    """First-root window for F = c0 + c2 t^2 + rho cos(...) (c2 < 0) from t_start: F > 0
    before the lower envelope c0 + c2 t^2 - |rho| reaches 0, and F reaches <= 0 within
    one pendulum turn after that (where the cosine is -1). Returns (ta, tb)."""
    arho = abs(rho)
    ta = t_start
    if c0 - arho > 0.0:
        t_lo = math.sqrt((c0 - arho) / -c2) * (1.0 - 1e-9)
        if t_lo > ta:
            ta = t_lo
    tb = t_end
    if om != 0.0 and arho > 0.0:
        turn = 2.0 * math.pi / abs(om) * (1.0 + 1e-9)
        if ta + turn < tb:
            tb = ta + turn
    return ta, tb


@njit(cache=True)
def fall_to_touchdown(ya, ph, phd, h_td, rho_f, rho_b, g):  # pragma: no cover
    """From a COM apex at height ``ya`` above the next ground to touchdown (the first
    downward crossing of the hip through ``h_td``): Fall(code, time [s]).

    NO_TOUCHDOWN if the hip starts below the touchdown height, FELL if the body reaches
    the ground first or at the same instant, INTEGRATION_FAILED if no root was bracketed
    (never expected: the bounds are exact)."""
    f0 = ya + rho_f * math.cos(ph) - h_td  # hip above the touchdown height at the apex
    if f0 < 0.0:
        return Fall(CODE_NO_TOUCHDOWN, 0.0)
    if ya - rho_b * math.cos(ph) <= 0.0:  # the body on the ground at the apex: fell now
        return Fall(CODE_FELL, 0.0)
    c0 = ya - h_td  # F(t) = c0 - g t^2 / 2 + rho_f cos(ph + phd t)
    c2 = -0.5 * g
    t_hi = math.sqrt(max(0.0, c0 + rho_f) / -c2) * (1.0 + 1e-9) + 1e-300  # F < 0 after
    t_start = 0.0
    if f0 == 0.0:
        if rho_f * phd * math.sin(ph) >= 0.0:  # at the height and not rising
            t_td = 0.0
            t_start = -1.0
        else:  # rising out of the touchdown height: the crossing comes later
            t_start = 1e-12 * t_hi
    if t_start >= 0.0:
        ta, tb = _window(c0, c2, rho_f, phd, t_start, t_hi)
        found, t_td = first_root_quad_cos(c0, 0.0, c2, rho_f, ph, phd, ta, tb)
        if found == 0 and tb < t_hi:  # (rounding) search the rest
            found, t_td = first_root_quad_cos(c0, 0.0, c2, rho_f, ph, phd, tb, t_hi)
        if found != 1:
            return Fall(CODE_INTEGRATION_FAILED, 0.0)
    strike = body_strike(ya, 0.0, ph, phd, t_td, g, rho_b)
    if strike >= 0.0:
        return Fall(CODE_FELL, strike)
    if strike < -1.5:
        return Fall(CODE_INTEGRATION_FAILED, 0.0)
    return Fall(CODE_OK, t_td)


@njit(cache=True)
def _strike_in(y0, vy, ph0, phd, a, b, g, rho_b):  # pragma: no cover
    """First root of G(t) = y0 + vy t - g t^2/2 - rho_b cos(ph0 + phd t) in [a, b], where
    the envelope G + rho_b cos(...) - rho_b is <= 0: within one pendulum turn of a, the
    cosine reaches 1 and G <= 0. Returns the time, -1 (none) or -2 (unresolved)."""
    tb = b
    if phd != 0.0 and rho_b > 0.0:
        turn = 2.0 * math.pi / abs(phd) * (1.0 + 1e-9)
        if a + turn < tb:
            tb = a + turn
    found, t = first_root_quad_cos(y0, vy, -0.5 * g, -rho_b, ph0, phd, a, tb)
    if found == 0 and tb < b:  # (rounding at the window's end) search on
        found, t = first_root_quad_cos(y0, vy, -0.5 * g, -rho_b, ph0, phd, tb, b)
    if found == 1:
        return t
    return -1.0 if found == 0 else -2.0


@njit(cache=True)
def body_strike(y0, vy, ph0, phd, dur, g, rho_b):  # pragma: no cover
    """First time in [0, dur] at which the body reaches y = 0 in a ballistic COM flight
    from height y0 and vertical speed vy: the time [s], -1 if never, -2 if unresolved.

    G(t) = y0 + vy t - g t^2/2 - rho_b cos(ph0 + phd t) can only be <= 0 where the
    envelope E(t) = y0 - rho_b + vy t - g t^2/2 is <= 0, i.e. outside (t1, t2), the roots
    of E: the danger intervals [0, t1] and [t2, dur]."""
    e0 = y0 - rho_b
    disc = vy * vy + 2.0 * g * e0
    if disc < 0.0:  # E < 0 for all t: the whole flight
        return _strike_in(y0, vy, ph0, phd, 0.0, dur, g, rho_b)
    sq = math.sqrt(disc)
    t1 = (vy - sq) / g
    t2 = (vy + sq) / g
    if t1 >= 0.0:
        t = _strike_in(y0, vy, ph0, phd, 0.0, min(t1, dur), g, rho_b)
        if t != -1.0:
            return t
    if t2 <= dur:
        return _strike_in(y0, vy, ph0, phd, max(t2, 0.0), dur, g, rho_b)
    return -1.0


# ------------------------------------------------------------------------------------
# Touchdown and liftoff conversions
# ------------------------------------------------------------------------------------
@njit(cache=True)
def touchdown(vxc, vyc, ph, phd, beta, rho_f, l0):  # pragma: no cover
    """COM velocity and pendulum state at touchdown -> the hip's velocity and the leg's
    rates (l_dot [m/s], theta_dot [rad/s]). NO_TOUCHDOWN if the hip does not approach
    the foot (l_dot >= 0: a massless leg cannot load)."""
    sp = math.sin(ph)
    cp = math.cos(ph)
    vxf = vxc + rho_f * phd * cp
    vyf = vyc - rho_f * phd * sp
    cb = math.cos(beta)
    sb = math.sin(beta)
    ld = -vxf * cb + vyf * sb
    thd = (vxf * sb + vyf * cb) / l0
    code = CODE_OK if ld < 0.0 else CODE_NO_TOUCHDOWN
    return Touchdown(code, rho_f * sp, vxf, vyf, ld, thd)


@njit(cache=True)
def liftoff_com(l, th, ph, ld, thd, phd, x_foot, y_ground, rho_f):  # pragma: no cover
    """Stance state at liftoff -> COM (x, y, vx, vy) via the hip."""
    sp = math.sin(ph)
    cp = math.cos(ph)
    xf = x_foot - l * math.cos(th)
    yf = y_ground + l * math.sin(th)
    vxf = -ld * math.cos(th) + l * thd * math.sin(th)
    vyf = ld * math.sin(th) + l * thd * math.cos(th)
    return Com(xf - rho_f * sp, yf - rho_f * cp, vxf - rho_f * phd * cp,
               vyf + rho_f * phd * sp)


# ------------------------------------------------------------------------------------
# Stance
# ------------------------------------------------------------------------------------
@njit(cache=True)
def initial_step(cfg, d, y, f, c0, kp, v_hip):  # pragma: no cover
    """STEP_FRACTION x the shortest stance time scale at touchdown [s] (see
    :func:`step_scale`, every scale counted)."""
    return step_scale(cfg, d, y, f, c0, kp, v_hip, True)


@njit(cache=True)
def step_scale(cfg, d, y, f, c0, kp, v_hip, with_torque):  # pragma: no cover
    """STEP_FRACTION x the shortest stance time scale at touchdown [s]:

    * the leg spring's mode sqrt(m_eff / k) (see :func:`derived`; sqrt(m_f/k)-like for a
      light hip mass);
    * the rotation and leg-sweep rates: 1 / max(|theta_dot|, |phi_dot|, |l_dot| / l0);
    * the body's pendulum about the accelerating hip, sqrt((I + m_b r_c^2) /
      (m_b r_c (g + v omega_spring))) with v omega_spring the spring's peak acceleration;
    * the P law's relaxation (I + mu r_c^2) / K_phi (times P_SCALE_FACTOR) and the hip
      torque's sqrt((I + mu r_c^2) / |tau|) (times TORQUE_SCALE_FACTOR);
    * a short stance: 2 |l_dot| / l_ddot when the leg starts extending at once.

    ``with_torque`` False leaves out the two torque scales: the stiff step
    (:mod:`_slipper_stiff`) integrates the P law's relaxation implicitly (the caller then
    passes the field without the torque, for the short-stance scale).
    """
    scale = math.sqrt(d.m_eff / cfg.k)
    rate = max(abs(y[8]), abs(y[9]), abs(y[7]) / cfg.l0)
    if rate * scale > 1.0:
        scale = 1.0 / rate
    if cfg.r_c > 0.0:
        acc = cfg.g + v_hip / d.t_spring
        t_pend = math.sqrt(d.j_body / (cfg.m_b * cfg.r_c * acc))
        if t_pend < scale:
            scale = t_pend
    if kp > 0.0 and with_torque:
        t_p = P_SCALE_FACTOR * d.j_pitch / kp
        if t_p < scale:
            scale = t_p
    tau = abs(c0 - kp * y[9])
    if tau > 0.0 and with_torque:
        t_tau = TORQUE_SCALE_FACTOR * math.sqrt(d.j_pitch / tau)
        if t_tau < scale:
            scale = t_tau
    if f[7] > 0.0:
        t_short = -2.0 * y[7] / f[7]
        if t_short < scale:
            scale = t_short
    return cfg.step_fraction * scale


@njit(cache=True)
def _jet(e, y, f, l0, r_c, rho_f, vx_off):  # pragma: no cover
    """Event function e at a stance state, with its first and second time derivatives.

    e = 0 body height l sin(theta) - r_c cos(phi); 1 theta; 2 pi - theta; 3 l - LEG_COLLAPSE
    l0; 4 the COM's x relative to the foot (the event is on its rate vx_c); 5 l0 - l
    (liftoff). Events 0-3 are "fell", 4 "reversed", 5 liftoff: the tie order.
    ``vx_off`` = (vx_c as computed here at touchdown, the touchdown's exact COM vx): vx_c
    is measured from the first and starts at the second (see :func:`stance`)."""
    l = y[0]
    ct = y[3]
    st = y[4]
    cp = y[5]
    sp = y[6]
    ld = y[7]
    thd = y[8]
    phd = y[9]
    ldd = f[7]
    thdd = f[8]
    phdd = f[9]
    if e == 0:
        return (l * st - r_c * cp,
                ld * st + l * thd * ct + r_c * phd * sp,
                ldd * st + 2.0 * ld * thd * ct + l * thdd * ct - l * thd * thd * st
                + r_c * phdd * sp + r_c * phd * phd * cp)
    if e == 1:
        return y[1], thd, thdd
    if e == 2:
        return math.pi - y[1], -thd, -thdd
    if e == 3:
        return l - LEG_COLLAPSE * l0, ld, ldd
    if e == 4:
        return (-l * ct - rho_f * sp,
                (-ld * ct + l * thd * st - rho_f * phd * cp - vx_off[0]) + vx_off[1],
                -ldd * ct + 2.0 * ld * thd * st + l * thdd * st + l * thd * thd * ct
                - rho_f * phdd * cp + rho_f * phd * phd * sp)
    return l0 - l, -ld, -ldd


@njit(cache=True, inline="always")
def _jets(y, f, l0, r_c, rho_f, vx_off, out):  # pragma: no cover
    """All six event jets (value, rate, acceleration) of a stance state into out[6, 3],
    as :func:`_jet` (straight-line: this runs after every step)."""
    l = y[0]
    ct = y[3]
    st = y[4]
    cp = y[5]
    sp = y[6]
    ld = y[7]
    thd = y[8]
    phd = y[9]
    ldd = f[7]
    thdd = f[8]
    phdd = f[9]
    lthd = l * thd
    lthd2 = lthd * thd
    ldthd2 = 2.0 * ld * thd
    lthdd = l * thdd
    phd2 = phd * phd
    out[0, 0] = l * st - r_c * cp
    out[0, 1] = ld * st + lthd * ct + r_c * phd * sp
    out[0, 2] = ((ldd - lthd2) * st + (ldthd2 + lthdd) * ct
                 + r_c * (phdd * sp + phd2 * cp))
    out[1, 0] = y[1]
    out[1, 1] = thd
    out[1, 2] = thdd
    out[2, 0] = math.pi - y[1]
    out[2, 1] = -thd
    out[2, 2] = -thdd
    out[3, 0] = l - LEG_COLLAPSE * l0
    out[3, 1] = ld
    out[3, 2] = ldd
    out[4, 0] = -l * ct - rho_f * sp
    out[4, 1] = (-ld * ct + lthd * st - rho_f * phd * cp - vx_off[0]) + vx_off[1]
    out[4, 2] = ((lthd2 - ldd) * ct + (ldthd2 + lthdd) * st
                 + rho_f * (phd2 * sp - phdd * cp))
    out[5, 0] = l0 - l
    out[5, 1] = -ld
    out[5, 2] = -ldd


@njit(cache=True, inline="always")
def _may_cross(e, j0, j1, h):  # pragma: no cover
    """False if the interpolant of event e over the step is surely positive (all its
    Bernstein coefficients > 0), True if it needs :func:`_event_root`."""
    p0 = j0[e, 0]
    p1 = j1[e, 0]
    d0 = h * j0[e, 1]
    d1 = h * j1[e, 1]
    a0 = h * h * j0[e, 2]
    a1 = h * h * j1[e, 2]
    b1 = p0 + 0.2 * d0
    b2 = p0 + 0.4 * d0 + 0.05 * a0
    b3 = p1 - 0.4 * d1 + 0.05 * a1
    b4 = p1 - 0.2 * d1
    if e == 4:  # the rate of x_c: the coefficients' differences
        return not (b1 > p0 and b2 > b1 and b3 > b2 and b4 > b3 and p1 > b4)
    return not (p0 > 0.0 and b1 > 0.0 and b2 > 0.0 and b3 > 0.0 and b4 > 0.0 and p1 > 0.0)


@njit(cache=True)
def _value(e, y, f, l0, r_c, rho_f, vx_off):  # pragma: no cover
    """(value, rate) of event e: the function itself, or vx_c for e = 4."""
    g0, g1, g2 = _jet(e, y, f, l0, r_c, rho_f, vx_off)
    if e == 4:
        return g1, g2
    return g0, g1


#: binomial coefficients C(n, i) for the Bernstein polynomials of degree <= 5
BINOM = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                  [1.0, 2.0, 1.0, 0.0, 0.0, 0.0], [1.0, 3.0, 3.0, 1.0, 0.0, 0.0],
                  [1.0, 4.0, 6.0, 4.0, 1.0, 0.0], [1.0, 5.0, 10.0, 10.0, 5.0, 1.0]])


@njit(cache=True)
def _bern_eval(c, n, s):  # pragma: no cover
    """Value of the Bernstein polynomial sum c_i C(n, i) s^i (1 - s)^(n - i)."""
    u = 1.0 - s
    res = 0.0
    for i in range(n + 1):
        term = c[i] * BINOM[n, i]
        for _ in range(i):
            term *= s
        for _ in range(n - i):
            term *= u
        res += term
    return res


@njit(cache=True)
def _bern_bisect(c, n):  # pragma: no cover
    """The single root in (0, 1] of a Bernstein polynomial with c_0 > 0 >= c_n:
    safeguarded Newton on its power form (Horner), from the chord's root, to
    BERN_ROOT_TOL."""
    m = np.zeros(6)  # power-form coefficients: m_k = C(n, k) sum_i (-1)^(k-i) C(k, i) c_i
    for k in range(n + 1):
        acc = 0.0
        for i in range(k + 1):
            sgn = 1.0 if (k - i) % 2 == 0 else -1.0
            acc += sgn * BINOM[k, i] * c[i]
        m[k] = BINOM[n, k] * acc
    a = 0.0
    b = 1.0
    s = c[0] / (c[0] - c[n])
    for _ in range(BERN_BISECT):
        p = m[n]
        dp = 0.0
        for k in range(n - 1, -1, -1):
            dp = dp * s + p
            p = p * s + m[k]
        if p > 0.0:
            a = s
        else:
            b = s
        sn = s - p / dp if dp != 0.0 else 0.5 * (a + b)
        if not (a < sn < b):
            sn = 0.5 * (a + b)
        if abs(sn - s) <= BERN_ROOT_TOL or p == 0.0:
            return sn if a < sn <= b else s
        s = sn
    return s


@njit(cache=True)
def bernstein_first_root(b, n):  # pragma: no cover
    """First s in [0, 1] where the Bernstein polynomial sum b_i B_i^n(s) is <= 0, or 2.0.

    b_0 > 0 is expected. Subdivision at 1/2 (de Casteljau), left half first: an interval
    whose coefficients are all positive holds no root (convex hull); one with a single
    sign change and a non-positive end holds exactly one, found by bisection."""
    for i in range(n + 1):
        if not math.isfinite(b[i]):  # (callers check; NaN would subdivide to 2^40 leaves)
            return 0.0
    mn = b[0]
    changes = 0
    for i in range(1, n + 1):
        if b[i] < mn:
            mn = b[i]
        if (b[i - 1] > 0.0) != (b[i] > 0.0):
            changes += 1
    if mn > 0.0:
        return 2.0
    if b[0] <= 0.0:
        return 0.0
    if changes == 1 and b[n] <= 0.0:  # one crossing (the usual liftoff step)
        return _bern_bisect(b, n)
    stack = np.empty((BERN_DEPTH + 2, 6))
    lo = np.empty(BERN_DEPTH + 2)
    wd = np.empty(BERN_DEPTH + 2)
    tmp = np.empty((6, 6))
    c = np.empty(6)
    top = 0
    for i in range(n + 1):
        stack[0, i] = b[i]
    lo[0] = 0.0
    wd[0] = 1.0
    while top >= 0:
        for i in range(n + 1):
            c[i] = stack[top, i]
        a = lo[top]
        w = wd[top]
        top -= 1
        mn = c[0]
        for i in range(1, n + 1):
            if c[i] < mn:
                mn = c[i]
        if mn > 0.0:
            continue
        if c[0] <= 0.0:
            return a
        changes = 0
        for i in range(n):
            if (c[i] > 0.0) != (c[i + 1] > 0.0):
                changes += 1
        if changes == 1 and c[n] <= 0.0:
            return a + w * _bern_bisect(c, n)
        if top + 2 >= BERN_DEPTH + 2 or w < 1e-12:
            if _bern_eval(c, n, 0.5) <= 0.0:
                return a + 0.5 * w
            continue
        # split at 1/2: left = tmp[r, 0], right = tmp[n - r, r]
        for i in range(n + 1):
            tmp[0, i] = c[i]
        for r in range(1, n + 1):
            for i in range(n + 1 - r):
                tmp[r, i] = 0.5 * (tmp[r - 1, i] + tmp[r - 1, i + 1])
        top += 1  # right half
        for i in range(n + 1):
            stack[top, i] = tmp[n - i, i]
        lo[top] = a + 0.5 * w
        wd[top] = 0.5 * w
        top += 1  # left half, popped first
        for i in range(n + 1):
            stack[top, i] = tmp[i, 0]
        lo[top] = a
        wd[top] = 0.5 * w
    return 2.0


@njit(cache=True, inline="always")
def _pos6(p0, d0, a0, p1, d1, a1):  # pragma: no cover
    """True if all six Bernstein coefficients of the quintic Hermite interpolant with
    (scaled) end values p, slopes d and curvatures a are > 0."""
    return (p0 > 0.0 and p1 > 0.0 and p0 + 0.2 * d0 > 0.0 and p1 - 0.2 * d1 > 0.0
            and p0 + 0.4 * d0 + 0.05 * a0 > 0.0 and p1 - 0.4 * d1 + 0.05 * a1 > 0.0)


@njit(cache=True, inline="always")
def _screen(j0, j1, h):  # pragma: no cover
    """Bit e set if event e may cross zero in the step (see :func:`_may_cross`), in
    straight-line code: this runs after every step."""
    h2 = h * h
    mask = 0
    for e in (0, 1, 2, 3, 5):
        if not _pos6(j0[e, 0], h * j0[e, 1], h2 * j0[e, 2], j1[e, 0], h * j1[e, 1],
                     h2 * j1[e, 2]):
            mask |= 1 << e
    if _may_cross(4, j0, j1, h):
        mask |= 1 << 4
    return mask


@njit(cache=True)
def _event_root(e, j0, j1, h, bern):  # pragma: no cover
    """First root in [0, 1] (fraction of the step) of event e on the quintic Hermite
    interpolant of the step from the jets j0 (start) and j1 (end), or 2.0. ``bern`` is
    scratch (6,)."""
    p0 = j0[e, 0]
    p1 = j1[e, 0]
    d0 = h * j0[e, 1]
    d1 = h * j1[e, 1]
    a0 = h * h * j0[e, 2]
    a1 = h * h * j1[e, 2]
    # Bernstein coefficients of the quintic Hermite interpolant on [0, 1]
    bern[0] = p0
    bern[1] = p0 + 0.2 * d0
    bern[2] = p0 + 0.4 * d0 + 0.05 * a0
    bern[3] = p1 - 0.4 * d1 + 0.05 * a1
    bern[4] = p1 - 0.2 * d1
    bern[5] = p1
    n = 5
    if e == 4:  # the rate of x_c: differences of the coefficients (degree 4)
        for i in range(5):
            bern[i] = bern[i + 1] - bern[i]
        n = 4
    elif p0 == 0.0:  # starts on its zero (liftoff at touchdown): p(s) / s
        for i in range(5):
            bern[i] = bern[i + 1] * 5.0 / (i + 1.0)
        n = 4
    return bernstein_first_root(bern, n)


@njit(cache=True, inline="always")
def _step(y, f, h, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g, stiff,
          sbuf):  # pragma: no cover
    """One stance step: the explicit GBS step, or (``stiff``) the linearly implicit one."""
    if stiff:
        return stiff_step(y, f, h, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g,
                          sbuf)
    return stance_step(y, f, h, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g)


@njit(cache=True)
def _locate(e, y, f, h, s0, yo, fo, scratch, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0,
            g, rho_f, vx_off, tol, stiff, sbuf):  # pragma: no cover
    """Locate event e inside the step of length h from (y, f), starting from the
    interpolant's root s0: safeguarded Newton on the step length, every trial a real
    integrator step (the stiff one if ``stiff``, scratch ``sbuf``); a correction below
    EVENT_TAYLOR steps ends with a Heun step (with the stiff step: one more step).
    On success the state at the event is in (yo, fo). Returns Located(ok, hh, calls):
    ok = 1 located, 0 no crossing (the interpolant's alarm was not real), -1 failed;
    calls: integrator steps taken.

    A root within EVENT_TAYLOR steps of the step's start (a huge rate against a small
    value: a torque of 1e100 N m reverses the runner in 1e-100 s) is taken from the
    start's own Newton estimate -value / rate: trial steps there would differ from the
    start in no digit, and a Newton correction hh - (hh - t*) from a trial hh >> t*
    cancels to 0 (a zero-time event for a stance that began)."""
    val0, rate0 = _value(e, y, f, l0, r_c, rho_f, vx_off)
    if val0 > 0.0 and rate0 < 0.0 and val0 <= -rate0 * EVENT_TAYLOR * h:
        # > 0, error O(dh^2) like the Heun ending below; a time that underflows (7e-300
        # m/s against 1e76 m/s^2) is the smallest positive double: t_stance = 0 is kept
        # for an event at the touchdown instant itself
        dh = max(-val0 / rate0, MIN_EVENT_TIME)
        if stiff:
            err = _step(y, f, dh, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g,
                        stiff, sbuf)
            if not (err <= tol):
                return Located(-1, dh, 1)
            return Located(1, dh, 1)
        for i in range(NY):
            scratch[0, i] = y[i] + dh * f[i]
        fs = stance_field(scratch[0, 0], scratch[0, 1], scratch[0, 2], scratch[0, 3],
                          scratch[0, 4], scratch[0, 5], scratch[0, 6], scratch[0, 7],
                          scratch[0, 8], scratch[0, 9], c0, kp, m_f, m_b, r_c, I, k, l0, g)
        for i in range(NY):
            yo[i] = y[i] + 0.5 * dh * (f[i] + fs[i])
            fo[i] = fs[i]
        return Located(1, dh, 1)
    lo = 0.0
    hi = -1.0  # unknown until a trial has a non-positive value
    hh = s0 * h
    if hh <= 0.0:
        hh = 1e-3 * h
    for it in range(EVENT_MAX_ITER):
        err = _step(y, f, hh, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g,
                    stiff, sbuf)
        if not (err <= tol):  # (a sub-step of an accepted step: never expected)
            return Located(-1, hh, EVENT_MAX_ITER)
        val, rate = _value(e, yo, fo, l0, r_c, rho_f, vx_off)
        # (on its zero and moving away from it, like the leg at l0 and shortening just
        # after touchdown, whose trial states may not differ from it in any digit: not
        # crossed)
        if val > 0.0 or (val == 0.0 and rate > 0.0):
            lo = hh
            if hi < 0.0 and rate >= 0.0:
                return Located(0, hh, it + 1)  # rising again, no crossing: a false alarm
        else:
            hi = hh
        if rate == 0.0 or not math.isfinite(rate):
            dh = math.nan
        else:
            dh = -val / rate
        if math.isfinite(dh) and abs(dh) <= EVENT_TAYLOR * h and (
                hi >= 0.0 or dh > 0.0):
            if hh + dh < lo:  # (round-off near the step's start: never before it)
                dh = lo - hh
            if stiff:  # an explicit Heun step is unstable on the stiff direction
                err = _step(y, f, hh + dh, yo, fo, inv_scale, c0, kp, m_f, m_b, r_c, I,
                            k, l0, g, stiff, sbuf)
                if not (err <= tol):
                    return Located(-1, hh + dh, EVENT_MAX_ITER)
                return Located(1, hh + dh, it + 2)
            # Heun step over the tiny remainder (error O(dh^3))
            for i in range(NY):
                scratch[0, i] = yo[i] + dh * fo[i]
            fs = stance_field(scratch[0, 0], scratch[0, 1], scratch[0, 2], scratch[0, 3],
                              scratch[0, 4], scratch[0, 5], scratch[0, 6], scratch[0, 7],
                              scratch[0, 8], scratch[0, 9], c0, kp, m_f, m_b, r_c, I, k,
                              l0, g)
            for i in range(NY):
                yo[i] += 0.5 * dh * (fo[i] + fs[i])
                fo[i] = fs[i]  # (the field near the event; only positions are read)
            return Located(1, hh + dh, it + 1)
        hn = hh + dh if math.isfinite(dh) else -1.0
        upper = hi if hi >= 0.0 else h
        if not (lo < hn < upper):
            hn = 0.5 * (lo + upper)
        if hn == hh:
            return Located(1 if hi >= 0.0 else 0, hh, it + 1)
        hh = hn
    return Located(-1, hh, EVENT_MAX_ITER)


@njit(cache=True, inline="always")
def _step_tol(cfg, d, h, per_unit_step):  # pragma: no cover
    """The error tolerance of a stance step of length h: STEP_TOL, and (per_unit_step)
    the error per unit step."""
    if not per_unit_step:
        return cfg.step_tol
    tol = STANCE_TOL_FACTOR * cfg.step_tol * h / (math.pi * d.t_spring)
    if tol > cfg.step_tol:
        return cfg.step_tol
    return tol if tol > STEP_TOL_FLOOR else min(STEP_TOL_FLOOR, cfg.step_tol)


@njit(cache=True)
def _run_stance(y0, f0, h0, t_cap, units, relative, per_unit, c0, kp, cfg, d, work, jets,
                rec, nrec, t_rec, x_foot, y_ground, record, h_first, stiff,
                sbuf, vx_off, budget):  # pragma: no cover
    """Integrate one stance from the touchdown state y0 (field f0) with steps <= h0, the
    first one h_first (<= h0); ``stiff``: with the linearly implicit step (scratch sbuf).

    ``units``: the error unit of each integrator component. ``relative``: the leg length
    and the rates are measured relative to their current size where it is larger (else
    the units are absolute). ``per_unit``: the tolerance is also per unit step
    (:func:`_step_tol`). Returns (code, t, steps, nrec); the end state (the event, or the
    cap) is work[0] and its field work[2]. code: CODE_OK (liftoff), FELL, REVERSED,
    NO_LIFTOFF, INTEGRATION_FAILED."""
    m_f = cfg.m_f
    m_b = cfg.m_b
    r_c = cfg.r_c
    I = cfg.I
    k = cfg.k
    l0 = cfg.l0
    g = cfg.g
    rho_f = d.rho_f
    y = work[0]
    yn = work[1]
    f = work[2]
    fn = work[3]
    ye = work[4]
    fe = work[5]
    yb = work[6]
    fb = work[7]
    scratch = work[8:10]
    bern = work[10]
    inv_scale = work[13]
    cand = work[14]
    for i in range(NY):
        y[i] = y0[i]
        f[i] = f0[i]
        inv_scale[i] = 1.0 / units[i]
    if record:
        nrec = _stance_record(rec, nrec, t_rec, y, x_foot, y_ground, r_c, rho_f)
    j0 = jets[0]  # event jets at the start and the end of a step (swapped, not copied)
    j1 = jets[1]
    _jets(y, f, l0, r_c, rho_f, vx_off, j0)
    t = 0.0
    h = h_first
    steps = 0
    if not (h > 0.0):  # a time scale that underflows (or is NaN): no step can be taken
        return CODE_INTEGRATION_FAILED, t, steps, nrec
    grown = False  # (stiff step) the current step size is a trial growth
    hold = 0  # (stiff step) accepted steps to wait before the next trial growth
    while True:
        if steps >= budget:
            return CODE_INTEGRATION_FAILED, t, steps, nrec
        # keep the rotation and the leg shortening per step bounded
        while (max(abs(y[8]), abs(y[9])) * h > STEP_ROTATION_LIMIT
               or -y[7] * h > STEP_SHORTENING_LIMIT * y[0]):
            h *= 0.5
        if relative:  # relative to the current size where it exceeds the unit
            for i in (0, 7, 8, 9):
                inv_scale[i] = 1.0 / max(abs(y[i]), units[i])
        hs = h
        last = False
        if t + hs >= t_cap:
            hs = t_cap - t
            last = True
        accepted = False
        for _ in range(MAX_HALVINGS):
            err = _step(y, f, hs, yn, fn, inv_scale, c0, kp, m_f, m_b, r_c, I, k, l0, g,
                        stiff, sbuf)
            steps += 1
            if err <= _step_tol(cfg, d, hs, per_unit):
                accepted = True
                break
            if grown:  # a trial growth of the stiff step failed: hold the step a while
                hold = STIFF_GROWTH_HOLD
                grown = False
            hs *= 0.5
            h = hs
            last = False
        if not accepted:
            return CODE_INTEGRATION_FAILED, t, steps, nrec
        for i in range(NY):
            if not math.isfinite(yn[i]):
                return CODE_INTEGRATION_FAILED, t, steps, nrec
        # events inside (t, t + hs]: the interpolants' first roots
        _jets(yn, fn, l0, r_c, rho_f, vx_off, j1)
        for e in range(6):
            # a finite state whose event values or rates overflow (speeds of 1e154 m/s
            # squared): no event can be located on them
            if not (math.isfinite(j1[e, 0]) and math.isfinite(j1[e, 1])
                    and math.isfinite(j1[e, 2])):
                return CODE_INTEGRATION_FAILED, t, steps, nrec
        s_min = 2.0
        mask = _screen(j0, j1, hs)
        if mask != 0:
            for e in range(6):
                cand[e] = 2.0
                if mask & (1 << e):
                    cand[e] = _event_root(e, j0, j1, hs, bern)
                    if cand[e] < s_min:
                        s_min = cand[e]
        if s_min <= 1.0:
            best_e = -1
            best_hh = math.inf
            tie = 8.0 * 2.220446049250313e-16 * hs
            for _ in range(12):
                e_next = -1
                s_next = 2.0
                for e in range(6):
                    if cand[e] < s_next:
                        s_next = cand[e]
                        e_next = e
                if e_next < 0 or s_next * hs > best_hh + EVENT_TIE_SLACK * hs:
                    break
                cand[e_next] = 3.0  # located (or tried)
                loc = _locate(e_next, y, f, hs, s_next, yb, fb, scratch, inv_scale, c0,
                              kp, m_f, m_b, r_c, I, k, l0, g, rho_f, vx_off,
                              _step_tol(cfg, d, s_next * hs, per_unit), stiff, sbuf)
                steps += loc.calls
                if loc.ok < 0:
                    return CODE_INTEGRATION_FAILED, t, steps, nrec
                if loc.ok == 0:
                    continue
                if loc.hh < best_hh - tie or (loc.hh <= best_hh + tie and e_next < best_e):
                    best_hh = loc.hh
                    best_e = e_next
                    for i in range(NY):
                        ye[i] = yb[i]
                        fe[i] = fb[i]
                    # events already reached at this state came first (or tie)
                    for e2 in range(6):
                        if e2 != e_next and cand[e2] < 2.5:
                            val, rate = _value(e2, ye, fe, l0, r_c, rho_f, vx_off)
                            if (val < 0.0 or (val == 0.0 and rate <= 0.0)) \
                                    and cand[e2] > loc.hh / hs:
                                cand[e2] = loc.hh / hs
            if best_e >= 0:
                if record:
                    for i in range(1, RECORD_SUBSTEPS + 1):
                        _step(y, f, best_hh * i / RECORD_SUBSTEPS, yb, fb, inv_scale,
                              c0, kp, m_f, m_b, r_c, I, k, l0, g, stiff, sbuf)
                        nrec = _stance_record(rec, nrec, t_rec + t + best_hh * i
                                              / RECORD_SUBSTEPS, yb, x_foot, y_ground,
                                              r_c, rho_f)
                for i in range(NY):
                    y[i] = ye[i]
                    f[i] = fe[i]
                t += best_hh
                if best_e == 5:
                    return CODE_OK, t, steps, nrec
                if best_e == 4:
                    return CODE_REVERSED, t, steps, nrec
                return CODE_FELL, t, steps, nrec
        if record:
            for i in range(1, RECORD_SUBSTEPS + 1):
                _step(y, f, hs * i / RECORD_SUBSTEPS, yb, fb, inv_scale, c0, kp, m_f,
                      m_b, r_c, I, k, l0, g, stiff, sbuf)
                nrec = _stance_record(rec, nrec, t_rec + t + hs * i / RECORD_SUBSTEPS, yb,
                                      x_foot, y_ground, r_c, rho_f)
        for i in range(NY):
            y[i] = yn[i]
            f[i] = fn[i]
        j0, j1 = j1, j0
        if last:
            return CODE_NO_LIFTOFF, t_cap, steps, nrec
        t += hs
        grown = False
        if not stiff:
            if h < h0 and err * STEP_GROWTH < _step_tol(cfg, d, 2.0 * h, per_unit):
                h = min(2.0 * h, h0)
        elif hold > 0:
            hold -= 1
        elif h < h0 and (err * STIFF_GROWTH < _step_tol(cfg, d, 2.0 * h, per_unit)
                         or err <= STIFF_ROUNDOFF):
            h = min(2.0 * h, h0)
            grown = True


@njit(cache=True)
def stance(cfg, d, beta, ph, ld, thd, phd, c0, kp, v_hip, vx_c0, rec, nrec, t_rec,
           x_foot, y_ground, record):  # pragma: no cover
    """Stance from touchdown (l = l0, theta = beta) to liftoff or a failure.

    Returns StanceEnd(code, t [s], steps, the stance state at the end, hip work [J],
    record rows). The hip work is the energy at the end minus at touchdown (exact zero
    is not claimed: a conservative stance is certified to ENERGY_TOL).

    ``vx_c0`` is the touchdown's COM vx as the section gives it. The stance computes vx_c
    from the leg and pendulum rates, with a round-off of eps times the hip's and the
    body's speeds; a touchdown whose vx_c is below that (a COM nearly at rest while the
    hip and body move) would otherwise read a sign the inputs do not have. The reversed
    event is therefore on (vx_c - vx_c at touchdown) + vx_c0: exact at the touchdown
    instant, and the same function to round-off after it.

    Work is bounded: the passes and refinements of one stance share one budget of
    integrator steps, MAX_STANCE_STEPS (MAX_STIFF_STEPS with the stiff step)."""
    # one allocation for all vectors: integrator (rows 0-10), y0, f0, inverse scales,
    # events, units; the event jets; the stiff step's scratch
    buf = np.empty(16 * NY + 36 + STIFF_SCRATCH_ROWS * NY)
    work = buf[:16 * NY].reshape((16, NY))
    jets = buf[16 * NY:16 * NY + 36].reshape((2, 6, 3))
    sbuf = buf[16 * NY + 36:].reshape((STIFF_SCRATCH_ROWS, NY))
    y0 = work[11]
    y0[0] = cfg.l0
    y0[1] = beta
    y0[2] = ph
    y0[3] = math.cos(beta)
    y0[4] = math.sin(beta)
    y0[5] = math.cos(ph)
    y0[6] = math.sin(ph)
    y0[7] = ld
    y0[8] = thd
    y0[9] = phd
    fo = stance_field(y0[0], y0[1], y0[2], y0[3], y0[4], y0[5], y0[6], y0[7], y0[8], y0[9],
                      c0, kp, cfg.m_f, cfg.m_b, cfg.r_c, cfg.I, cfg.k, cfg.l0, cfg.g)
    f0 = work[12]
    for i in range(NY):
        f0[i] = fo[i]
    h0 = initial_step(cfg, d, y0, f0, c0, kp, v_hip)
    vx_off = (-y0[7] * y0[3] + y0[0] * y0[8] * y0[4] - d.rho_f * y0[9] * y0[5], vx_c0)
    # A P law whose relaxation (or torque) sets the step STIFF_RATIO times below every
    # other scale: the linearly implicit step, first step h0, then up to the other scales
    h_first = h0
    stiff = False
    # (the spring scale bounds every other scale: a cheap test first, for the default gait)
    if (cfg.hip_mode == 2 and kp > 0.0
            and STIFF_RATIO * h0 < cfg.step_fraction * math.sqrt(d.m_eff / cfg.k)):
        # (the short-stance scale from the field without the torque: the touchdown
        # transient's torque, over within the relaxation time, would set it)
        fz = stance_field(y0[0], y0[1], y0[2], y0[3], y0[4], y0[5], y0[6], y0[7], y0[8],
                          y0[9], 0.0, 0.0, cfg.m_f, cfg.m_b, cfg.r_c, cfg.I, cfg.k, cfg.l0,
                          cfg.g)
        f_free = work[13]  # (free until _run_stance fills the inverse scales)
        for i in range(NY):
            f_free[i] = fz[i]
        h_slow = step_scale(cfg, d, y0, f_free, c0, kp, v_hip, False)
        if h_slow > STIFF_RATIO * h0:
            stiff = True
            h0 = h_slow
    # Error units. Pass 1: the natural units (l0, sqrt(g l0), sqrt(g/l0), 1 rad, or the
    # touchdown's speed and rates where larger), relative to the current size where that
    # is larger (l, l_dot, theta_dot, phi_dot), error per unit step. A completed stance's
    # next state may need more: the flight after liftoff amplifies liftoff errors into the
    # next section's angles (a vertical speed error dv shifts the apex phase by
    # |phi_dot| dv / g; a rate error dw by t_up dw, t_up = vy / g, and through its share
    # of vy by |phi_dot| times the lever). Where that amplification, from the liftoff
    # state, exceeds TWO_PASS_RATIO and a flight follows, pass 2 integrates again with
    # absolute speed and rate units tightened by it (never below UNIT_FLOOR of the natural
    # unit: the estimate's round-off floor).
    v_nat = max(math.sqrt(cfg.g * cfg.l0), v_hip)
    w_th = max(math.sqrt(cfg.g / cfg.l0), v_hip / cfg.l0, abs(thd))  # leg rate
    w_ph = max(math.sqrt(cfg.g / cfg.l0), v_hip / cfg.l0, abs(phd))  # pitch rate
    unit_vec = work[15]
    unit_vec[0] = cfg.l0
    for i in range(1, 7):
        unit_vec[i] = 1.0
    unit_vec[7] = v_nat
    unit_vec[8] = w_th
    unit_vec[9] = w_ph
    e_td = stance_energy(cfg.l0, beta, ph, ld, thd, phd, cfg.m_f, cfg.m_b, cfg.r_c, cfg.I,
                         cfg.k, cfg.l0, cfg.g)
    e_scale = max(abs(e_td), d.M * cfg.g * cfg.l0)
    nrec0 = nrec
    code = CODE_INTEGRATION_FAILED
    t = 0.0
    steps = 0
    e_end = e_td
    deficit = 1.0
    budget = MAX_STIFF_STEPS if stiff else MAX_STANCE_STEPS
    for pass_ in range(2):  # the natural units, then (fast spins) the tight ones
        for refine in range(MAX_REFINE + 1):
            code, t, n_steps, nrec = _run_stance(y0, f0, h0 / 2.0 ** refine, d.t_cap,
                                                 unit_vec, pass_ == 0, pass_ == 0, c0, kp,
                                                 cfg, d, work, jets, rec, nrec0, t_rec,
                                                 x_foot, y_ground, record,
                                                 min(h_first, h0) / 2.0 ** refine, stiff,
                                                 sbuf, vx_off, budget - steps)
            steps += n_steps
            y = work[0]
            if code == CODE_INTEGRATION_FAILED:
                break
            e_end = stance_energy(y[0], y[1], y[2], y[7], y[8], y[9], cfg.m_f, cfg.m_b,
                                  cfg.r_c, cfg.I, cfg.k, cfg.l0, cfg.g)
            if cfg.hip_mode != 0 or abs(e_end - e_td) <= ENERGY_TOL * e_scale:
                break
            if refine == MAX_REFINE:
                code = CODE_INTEGRATION_FAILED
        if code != CODE_OK:
            break
        if pass_ == 1:
            if deficit > MAX_UNIT_DEFICIT:
                code = CODE_INTEGRATION_FAILED
            break
        # the flight's amplification, from the liftoff state (no flight, no amplification:
        # vy <= 0 is no_flight whatever the last digits)
        y = work[0]
        w_lo = abs(y[9])
        vy = (y[7] * y[4] + y[0] * y[8] * y[3]) + d.rho_f * y[9] * y[6]  # COM vy
        if not vy > 0.0:
            break
        t_up = max(vy, math.sqrt(cfg.g * cfg.l0)) / cfg.g
        # a speed error enters vy directly, a leg-rate error through l, a pitch-rate error
        # through rho_f (and accumulates over t_up)
        want_v = min(v_nat, cfg.g / max(w_lo, 1e-300))
        want_th = min(w_th, cfg.g / max(w_lo * cfg.l0, 1e-300))
        want_ph = min(w_ph, 1.0 / t_up, cfg.g / max(w_lo * d.rho_f, 1e-300))
        u_v = max(want_v, UNIT_FLOOR * v_nat)
        u_th = max(want_th, UNIT_FLOOR * w_th)
        u_ph = max(want_ph, UNIT_FLOOR * w_ph)
        if max(v_nat / u_v, w_th / u_th, w_ph / u_ph) <= TWO_PASS_RATIO:
            break
        # units floored this far above what the flight needs: the tolerance is out of reach
        deficit = max(u_v / want_v, u_th / want_th, u_ph / want_ph)
        unit_vec[7] = u_v
        unit_vec[8] = u_th
        unit_vec[9] = u_ph
    y = work[0]
    return StanceEnd(code, t, steps, y[0], y[1], y[2], y[7], y[8], y[9], e_end - e_td,
                     nrec)


# ------------------------------------------------------------------------------------
# Section energies
# ------------------------------------------------------------------------------------
@njit(cache=True)
def apex_energy(d, g, y, vx, phd):  # pragma: no cover
    """E = 1/2 M vx^2 + M g y + 1/2 (I + mu r_c^2) phi_dot^2 [J] at a COM apex."""
    return 0.5 * d.M * vx * vx + d.M * g * y + 0.5 * d.j_pitch * phd * phd


@njit(cache=True)
def touchdown_energy(d, g, hip_velocity, speed, delta, ph, phd):  # pragma: no cover
    """E - M g l0 sin(beta) [J] at a touchdown (hip at l0 sin beta): 1/2 M |v_c|^2 +
    1/2 (I + mu r_c^2) phi_dot^2 - M g rho_f cos(phi); (speed, delta) of the hip's
    velocity if ``hip_velocity`` else of the COM's."""
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    if hip_velocity:
        vx -= d.rho_f * phd * math.cos(ph)
        vy += d.rho_f * phd * math.sin(ph)
    return (0.5 * d.M * (vx * vx + vy * vy) + 0.5 * d.j_pitch * phd * phd
            - d.M * g * d.rho_f * math.cos(ph))


# ------------------------------------------------------------------------------------
# Stride drivers
# ------------------------------------------------------------------------------------
@njit(cache=True)
def _clear(out):  # pragma: no cover
    nan = math.nan
    out.code = CODE_INTEGRATION_FAILED
    for i in range(4):
        out.state[i] = nan
        out.touchdown_com[i] = nan
        out.liftoff_com[i] = nan
        out.apex[i] = nan
    for i in range(6):
        out.touchdown_state[i] = nan
        out.liftoff_state[i] = nan
    out.t_stance = nan
    out.t_flight = nan
    out.stride_length = nan
    out.energy = nan
    out.hip_work = 0.0
    out.touchdown_speed = nan
    out.touchdown_delta = nan
    out.foot_x = nan
    out.t_touchdown = nan
    out.steps = 0
    out.n_record = 0


@njit(cache=True)
def _check(cfg, state, action, ground):  # pragma: no cover
    """The kernel's own input guard (the front ends check first, with messages)."""
    for i in range(state.shape[0]):
        if not math.isfinite(state[i]):
            return BAD_STATE
    for i in range(action.shape[0]):
        if not math.isfinite(action[i]):
            return BAD_ACTION
    if not math.isfinite(ground):
        return BAD_GROUND
    if not (0.0 < action[0] < math.pi):
        return BAD_BETA
    if cfg.section != SECTION_APEX and state[0] < 0.0:
        return BAD_SPEED
    return CODE_OK


@njit(cache=True)
def _stance_to_apex(cfg, d, out, xc, yc, vxc, vyc, ph, phd, beta, c0, kp, y_ground,
                    t_td, rec, nrec, record, section_hip):  # pragma: no cover
    """Touchdown (COM state in the stride frame, hip at y_ground + l0 sin beta) ->
    stance -> liftoff -> apex. Writes the touchdown/stance/liftoff facts into ``out``
    and returns (code, nrec); on success ``out.apex`` holds the apex (y_c over
    y_ground, vx_c, phi wrapped, phi_dot) and the liftoff COM is in ``out.liftoff_com``.
    ``section_hip`` >= 0 for touchdown sections (their hip must not rise)."""
    out.touchdown_com[0] = xc
    out.touchdown_com[1] = yc
    out.touchdown_com[2] = vxc
    out.touchdown_com[3] = vyc
    out.touchdown_speed = math.hypot(vxc, vyc)
    out.touchdown_delta = math.atan2(-vyc, vxc)
    td = touchdown(vxc, vyc, ph, phd, beta, d.rho_f, cfg.l0)
    x_foot = xc + td.x_hip + cfg.l0 * math.cos(beta)
    out.foot_x = x_foot
    out.touchdown_state[0] = cfg.l0
    out.touchdown_state[1] = beta
    out.touchdown_state[2] = ph
    out.touchdown_state[3] = td.l_dot
    out.touchdown_state[4] = td.theta_dot
    out.touchdown_state[5] = phd
    # the first event at the touchdown instant: fell (body on the ground), no_touchdown
    # (a rising hip on a touchdown section; the hip not approaching the foot), reversed
    if cfg.l0 * math.sin(beta) - cfg.r_c * math.cos(ph) <= 0.0:
        return CODE_FELL, nrec
    if section_hip >= 0 and td.vy_hip > 0.0:
        return CODE_NO_TOUCHDOWN, nrec
    if td.code != CODE_OK:
        return td.code, nrec
    if vxc <= 0.0:
        out.t_stance = 0.0
        return CODE_REVERSED, nrec
    v_hip = math.sqrt(td.vx_hip * td.vx_hip + td.vy_hip * td.vy_hip)
    if not v_hip < math.inf:  # (the squares overflow beyond 1e154 m/s)
        v_hip = math.hypot(td.vx_hip, td.vy_hip)
    st = stance(cfg, d, beta, ph, td.l_dot, td.theta_dot, phd, c0, kp, v_hip, vxc, rec,
                nrec, t_td, x_foot, y_ground, record)
    nrec = st.n_record
    out.steps = st.steps
    out.t_stance = st.t
    out.hip_work = st.work
    if st.code != CODE_OK:
        return st.code, nrec
    out.liftoff_state[0] = st.l
    out.liftoff_state[1] = st.theta
    out.liftoff_state[2] = st.phi
    out.liftoff_state[3] = st.l_dot
    out.liftoff_state[4] = st.theta_dot
    out.liftoff_state[5] = st.phi_dot
    lo = liftoff_com(st.l, st.theta, st.phi, st.l_dot, st.theta_dot, st.phi_dot, x_foot,
                     y_ground, d.rho_f)
    out.liftoff_com[0] = lo.x
    out.liftoff_com[1] = lo.y
    out.liftoff_com[2] = lo.vx
    out.liftoff_com[3] = lo.vy
    if not (lo.vy > 0.0):
        return CODE_NO_FLIGHT, nrec
    # flight up to the apex; the body may strike the stance ground on the way
    t_up = lo.vy / cfg.g
    strike = body_strike(lo.y - y_ground, lo.vy, st.phi, st.phi_dot, t_up, cfg.g, d.rho_b)
    if strike >= 0.0:
        return CODE_FELL, nrec
    if strike < -1.5:
        return CODE_INTEGRATION_FAILED, nrec
    if record:
        nrec = flight_record(rec, nrec, t_td + st.t, lo.x, lo.y, lo.vx, lo.vy, st.phi,
                             st.phi_dot, t_up, d.rho_f, d.rho_b, cfg.g,
                             RECORD_FLIGHT_SAMPLES)
    out.apex[0] = lo.y + 0.5 * lo.vy * t_up - y_ground
    out.apex[1] = lo.vx
    out.apex[2] = wrap(st.phi + st.phi_dot * t_up)
    out.apex[3] = st.phi_dot
    out.t_flight = t_up  # the second flight half, for now
    out.stride_length = lo.x + lo.vx * t_up  # apex x, for now
    return CODE_OK, nrec


@njit(cache=True)
def apex_stride(cfg, state, action, ground, out, rec, record):  # pragma: no cover
    """One stride apex -> apex (SLIPPER's COM apex section), results in ``out``.

    state = (y_c, vx_c, phi, phi_dot) at a COM apex, heights from the last stance's ground;
    ``ground`` is the next stance's ground relative to it. Flight -> touchdown -> stance
    -> liftoff -> flight -> apex."""
    _clear(out)
    bad = _check(cfg, state, action, ground)
    if bad != CODE_OK:
        out.code = bad
        return
    d = derived(cfg)
    beta = action[0]
    c0, kp = torque_law(cfg, action)
    h_td = cfg.l0 * math.sin(beta)
    y_c = state[0]
    vx = state[1]
    ph = state[2]
    phd = state[3]
    fall = fall_to_touchdown(y_c - ground, ph, phd, h_td, d.rho_f, d.rho_b, cfg.g)
    if fall.code != CODE_OK:
        out.code = fall.code
        return
    t_fa = fall.t
    out.t_touchdown = t_fa
    nrec = 0
    if record:
        nrec = flight_record(rec, nrec, 0.0, 0.0, y_c, vx, 0.0, ph, phd, t_fa, d.rho_f,
                             d.rho_b, cfg.g, RECORD_FLIGHT_SAMPLES)
    code, nrec = _stance_to_apex(cfg, d, out, vx * t_fa, y_c - 0.5 * cfg.g * t_fa * t_fa,
                                 vx, -cfg.g * t_fa, ph + phd * t_fa, phd, beta, c0, kp,
                                 ground, t_fa, rec, nrec, record, -1)
    out.n_record = nrec
    out.code = code
    if code != CODE_OK:
        out.t_flight = math.nan
        out.stride_length = math.nan
        for i in range(4):
            out.apex[i] = math.nan
        return
    for i in range(4):
        out.state[i] = out.apex[i]
    out.t_flight = t_fa + out.t_flight
    yA = out.state[0]
    vA = out.state[1]
    out.energy = apex_energy(d, cfg.g, yA, vA, out.state[3])


@njit(cache=True)
def touchdown_stride(cfg, state, action, ground, out, rec, record):  # pragma: no cover
    """One stride touchdown -> touchdown, results in ``out``.

    state = (speed, delta, phi, phi_dot) at a touchdown (hip at l0 sin beta above its
    ground), speed and delta of the hip's velocity (section SECTION_TOUCHDOWN_HIP, the
    source's) or of the COM's (SECTION_TOUCHDOWN_COM). Stance -> liftoff -> flight ->
    apex -> flight -> touchdown on ``ground`` (relative)."""
    _clear(out)
    bad = _check(cfg, state, action, ground)
    if bad != CODE_OK:
        out.code = bad
        return
    d = derived(cfg)
    beta = action[0]
    c0, kp = torque_law(cfg, action)
    h_td = cfg.l0 * math.sin(beta)
    speed = state[0]
    delta = state[1]
    ph = state[2]
    phd = state[3]
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    if cfg.section == SECTION_TOUCHDOWN_HIP:  # the COM's velocity from the hip's
        vx -= d.rho_f * phd * math.cos(ph)
        vy += d.rho_f * phd * math.sin(ph)
    out.t_touchdown = 0.0
    code, nrec = _stance_to_apex(cfg, d, out, 0.0, h_td - d.rho_f * math.cos(ph), vx, vy,
                                 ph, phd, beta, c0, kp, 0.0, 0.0, rec, 0, record, 1)
    if code == CODE_OK:
        # from the apex to the next touchdown on `ground`
        t_up = out.t_flight
        ya = out.apex[0]
        ph_a = out.liftoff_state[2] + out.apex[3] * t_up
        fall = fall_to_touchdown(ya - ground, ph_a, out.apex[3], h_td, d.rho_f, d.rho_b,
                                 cfg.g)
        code = fall.code
        if code == CODE_OK:
            t_fb = fall.t
            w = out.apex[3]
            x_apex = out.stride_length
            if record:
                nrec = flight_record(rec, nrec, out.t_stance + t_up, x_apex, ya, out.apex[1],
                                     0.0, ph_a, w, t_fb, d.rho_f, d.rho_b, cfg.g,
                                     RECORD_FLIGHT_SAMPLES)
            vxn = out.apex[1]
            vyn = -cfg.g * t_fb
            ph_n = ph_a + w * t_fb
            if cfg.section == SECTION_TOUCHDOWN_HIP:
                vxn += d.rho_f * w * math.cos(ph_n)
                vyn -= d.rho_f * w * math.sin(ph_n)
            sp = math.sqrt(vxn * vxn + vyn * vyn)
            out.state[0] = sp
            out.state[1] = math.atan2(-vyn, vxn)
            out.state[2] = wrap(ph_n)
            out.state[3] = w
            out.t_flight = t_up + t_fb
            out.stride_length = x_apex + out.apex[1] * t_fb
            # energy - M g l0 sin(beta) of the next state; on the reduced section at the
            # held speed
            hip = cfg.section == SECTION_TOUCHDOWN_HIP
            if cfg.speed > 0.0:
                out.energy = touchdown_energy(d, cfg.g, hip, cfg.speed, out.state[1],
                                              out.state[2], w)
            else:
                out.energy = touchdown_energy(d, cfg.g, hip, sp, out.state[1],
                                              out.state[2], w)
    out.n_record = nrec
    out.code = code
    if code != CODE_OK:
        out.t_flight = math.nan
        out.stride_length = math.nan
        for i in range(4):
            out.state[i] = math.nan


@njit(cache=True)
def stride_one(cfg_t, state, action, ground, flat, rec, record):  # pragma: no cover
    """One stride of either section. ``cfg_t`` is ``tuple(Config(...))`` (a plain tuple
    dispatches much faster than a namedtuple); ``flat`` is a float64 buffer of
    RESULT_DTYPE.itemsize / 8 slots, written as one RESULT_DTYPE record."""
    cfg = Config(*cfg_t)
    out = flat.view(RESULT_DTYPE)[0]
    if cfg.section == SECTION_APEX:
        apex_stride(cfg, state, action, ground, out, rec, record)
    else:
        touchdown_stride(cfg, state, action, ground, out, rec, record)


@njit(cache=True)
def stride_plain(cfg_a, state, action, ground, flat):  # pragma: no cover
    """:func:`stride_one` without a record, the configuration as a float64 array of the
    Config fields (its integer fields exact): the per-stride hot path, since numba
    dispatches an array and five arguments faster than a 16-tuple and seven."""
    cfg = Config(cfg_a[0], cfg_a[1], cfg_a[2], cfg_a[3], cfg_a[4], cfg_a[5], cfg_a[6],
                 int(cfg_a[7]), cfg_a[8], cfg_a[9], cfg_a[10], int(cfg_a[11]), cfg_a[12],
                 int(cfg_a[13]), cfg_a[14], cfg_a[15])
    out = flat.view(RESULT_DTYPE)[0]
    rec = np.empty((0, N_REC))
    if cfg.section == SECTION_APEX:
        apex_stride(cfg, state, action, ground, out, rec, False)
    else:
        touchdown_stride(cfg, state, action, ground, out, rec, False)


@njit(cache=True, parallel=True)
def stride_batch(cfg_t, states, actions, grounds, out):  # pragma: no cover
    """N strides in parallel (numba prange), row i into the record out[i]: the same code
    as :func:`stride_one`, so every row is bit-identical to a single stride."""
    cfg = Config(*cfg_t)
    rec = np.empty((0, N_REC))
    for i in prange(states.shape[0]):
        if cfg.section == SECTION_APEX:
            apex_stride(cfg, states[i], actions[i], grounds[i], out[i], rec, False)
        else:
            touchdown_stride(cfg, states[i], actions[i], grounds[i], out[i], rec, False)
