"""SLIPPER: the spring-loaded inverted pendulum with a pendulum body (notes §3.2).

Two point masses on a massless spring leg: the frame (hip) mass ``m_f`` at the top of the
leg and the body mass ``m_b`` hanging from the hip on a rigid link of length ``r_c``, at
pendulum angle ``phi``; an optional extra rotational inertia ``I`` turns with the link.
Positions follow the source code (MODELS.md): relative to the hip the body sits at
``-r_c (sin phi, cos phi)``, so ``phi = 0`` hangs the body straight below the hip and a
positive ``phi`` swings it backwards (``phi`` and the leg angle ``theta`` both grow
clockwise). The notes write another offset; this one is the code's.

Phases (MODELS.md "SLIPPER"):

* **Flight**: the centre of mass (COM) is ballistic, ``phi_dot`` is constant (the leg is
  massless, so the hip torque is zero) and the angular momentum about the COM,
  ``(I + mu r_c^2) phi_dot`` with ``mu = m_f m_b / (m_f + m_b)``, is conserved. The leg is
  held at the touchdown angle ``beta`` (from the ground, foot ahead of the hip).
* **Touchdown**: the hip height equals ``l0 sin(beta)`` while descending (the first
  downward crossing after the apex). The leg is massless, so there is no impact: the
  point-mass velocities are continuous, and the conversions COM <-> point masses
  conserve linear and angular momentum.
* **Stance**: generalized coordinates ``(l, theta, phi)`` about the pinned foot (hip at
  ``(-l cos theta, l sin theta)``), equations derived with sympy from the Lagrangian
  (``tools/derive_slipper.py`` writes ``_slipper_eom.py``), hip torque ``+tau`` on ``phi``
  and ``-tau`` on ``theta``. ``hip_mode``: ``"none"`` (tau = 0, energy conserved),
  ``"constant"`` (tau = ``hip_torque``) or ``"p"``, the source's "pControl" on the pitch
  rate, ``tau = -hip_gain (phi_dot - phi_dot_des)``.
* **Liftoff**: ``l = l0`` while extending.

Integrator: fixed-step Gragg–Bulirsch–Stoer extrapolation of order 12, as for SLIP
(``_integrators``: the modified midpoint rule with the step sequence 2, 4, …, 12 and
Aitken–Neville extrapolation in h²; Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.9),
generated for the stance field as ``_slipper_eom.stance_step``. The step is
``STEP_FRACTION`` times the shortest stance time scale: the spring,
``sqrt((m_f + m_b)/k)``; the rotation rates at touchdown; the P law's relaxation
``(I + mu r_c^2)/hip_gain`` (times ``P_SCALE_FACTOR``, a guard for stiff gains); and the
hip torque's ``sqrt((I + mu r_c^2)/|tau|)`` at touchdown. The liftoff step is located
on the quintic Hermite interpolant of ``l`` and finished by Newton's method on the step
length with the integrator itself. A fixed step makes the stride a smooth function of
the state (good for finite-difference Jacobians and Newton) and fast: one compiled
kernel per stride.

Sections:

* :class:`SLIPPER` — COM apex (``vy_c = 0`` in flight), state ``(y_c, vx_c, phi, phi_dot)``:
  COM apex height above the ground of the last stance [m], forward COM speed [m/s],
  pendulum angle [rad] (wrapped to [-pi, pi)) and rate [rad/s]. Used by the env.
* :class:`SLIPPERTouchdown` — touchdown, state ``(delta, phi, phi_dot)`` at a given COM
  touchdown speed (the source's choice), or ``(speed, delta, phi, phi_dot)`` with the
  speed free. ``delta`` is the angle of the COM velocity below the horizontal [rad].

Action: ``(beta,)``, the touchdown angle from the ground [rad] (a vertical-based angle of
attack is ``pi/2 - beta``); in ``"p"`` mode with ``pitch_rate_action=True`` it is ``(beta,
phi_dot_des)``, with the desired pitch rate [rad/s] of the P law for the coming stance.

Failures (MODELS.md): ``no_touchdown`` (the hip is below ``l0 sin(beta)`` at the apex, so
the foot would start below the ground; or the hip moves away from the foot at touchdown,
so the leg never loads; or a touchdown-section state has the hip rising); ``fell`` (the body mass reaches the ground, in stance or in
flight; theta leaves (0, pi); or the leg collapses, l <= LEG_COLLAPSE l0); ``reversed``
(COM horizontal velocity <= 0 in stance); ``no_liftoff`` (no liftoff within
``STANCE_CAP_PERIODS`` spring periods); ``no_flight`` (COM vertical velocity <= 0 at
liftoff: no apex follows); ``integration_failed`` (non-finite numbers). In stance the
checks run at every step. Should the rates grow far beyond their touchdown values (a
collapsing leg), the step is halved to keep the rotation and the leg shortening per step
bounded (``STEP_ROTATION_LIMIT``, ``STEP_SHORTENING_LIMIT``); ordinary strides never do.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit

from slip_envs.models._slipper_eom import stance_energy, stance_field, stance_step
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
    Trajectory,
    check_nonnegative,
    check_positive,
)

# --- the source's configuration (MODELS.md), in its units: body mass, l0, touchdown speed
SOURCE_FRAME_MASS_RATIO = 0.37  #: m_f / m_b [-]
SOURCE_LINK_RATIO = 0.57  #: r_c / l0 [-]
SOURCE_GYRATION_RATIO = 0.18  #: radius of gyration / l0 [-]: I = (m_f + m_b) (0.18 l0)^2
SOURCE_G_TILDE = 0.2  #: g l0 / v^2 [-]
SOURCE_K_TILDE = 9.0  #: k l0^2 / (m_b v^2) [-], the middle of the source's sweep 7..11
SOURCE_P_GAIN_TILDE = 2.0  #: K_phi / (m_b l0 v) [-], the source's pControl gain
SOURCE_BETA = math.radians(66.0)  #: touchdown angle from the ground [rad]

# --- defaults: the source's configuration scaled to a human-size runner ------------
DEFAULT_BODY_MASS = 60.0  #: m_b [kg]
DEFAULT_L0 = 1.0  #: leg rest length [m]
DEFAULT_G = 9.81  #: gravity [m/s^2]
#: the touchdown speed at which the defaults are the source's system [m/s] (~7 m/s)
DEFAULT_SPEED = math.sqrt(DEFAULT_G * DEFAULT_L0 / SOURCE_G_TILDE)

# --- integrator and event settings --------------------------------------------------
#: step = STEP_FRACTION * (shortest stance time scale) [-]. With the order-12 GBS step,
#: 0.25 keeps the tests' strides within 5e-11 (relative) of the fine-step limit and
#: SLIPPER-v0's gait within 4e-13, at ~10 steps per stance (the former fixed 8th-order
#: Dormand-Prince step reached 7e-10 and 4e-12 at 0.2, with ~18 steps)
STEP_FRACTION = 0.25
LEG_COLLAPSE = 0.05  #: a leg shorter than this fraction of l0 has collapsed: fell [-]
STEP_ROTATION_LIMIT = 0.5  #: max leg or pendulum rotation per stance step [rad]
STEP_SHORTENING_LIMIT = 0.25  #: max leg shortening per stance step, fraction of l [-]
#: the P law's relaxation time (I + mu r_c^2)/K_phi counts this much [-]: a guard for
#: stiff gains (the midpoint substeps must not outrun the relaxation by much)
P_SCALE_FACTOR = 8.0
#: the hip torque's time scale sqrt((I + mu r_c^2)/|tau|) at touchdown (from rest the
#: pendulum turns 1/2 rad in it) counts this much [-]: a strongly driven pendulum needs
#: shorter steps, a P law near its desired rate does not
TORQUE_SCALE_FACTOR = 1.0
STANCE_CAP_PERIODS = 4.0  #: stance time cap, in spring periods 2 pi sqrt(M/k) [-]
MAX_STANCE_STEPS = 20_000  #: hard cap on integrator steps per stance [-]
NEWTON_MAX_ITER = 6  #: full-step Newton iterations on the liftoff step length [-]
EVENT_HEUN_TOL = 1e-6  #: Newton corrections below this (in steps) end with a Heun step [-]
EVENT_SCAN = 16  #: samples of the Hermite interpolant to bracket liftoff [-]
EVENT_BISECT = 30  #: bisections of the Hermite interpolant (Newton refines) [-]
FLIGHT_ANGLE_STEP = 0.25  #: max pendulum rotation between flight scan points [rad]
FLIGHT_SCAN_MIN = 16  #: min flight scan points when the body may touch the ground [-]
MAX_FLIGHT_SCAN = 4096  #: cap on flight scan points [-]
TOUCHDOWN_NEWTON_ITER = 60  #: safeguarded Newton iterations for the touchdown time [-]
RECORD_FLIGHT_SAMPLES = 40  #: samples per flight half when recording [-]
RECORD_SUBSTEPS = 6  #: samples per integrator step in stance when recording [-]
#: record buffer rows: three flight halves and the stance samples
MAX_RECORD = 3 * RECORD_FLIGHT_SAMPLES + RECORD_SUBSTEPS * 2048 + 8

HIP_MODES = ("none", "constant", "p")
_HIP_CODE = {"none": 0, "constant": 1, "p": 2}

# Codes for bad inputs, found in the kernel (turned into ValueError by the front end).
_BAD_STATE = -1
_BAD_ACTION = -2
_BAD_BETA = -3
_BAD_GROUND = -4

# cfg vector layout (parameters as one float array)
_C_MF, _C_MB, _C_RC, _C_I, _C_K, _C_L0, _C_G = range(7)
_C_MODE, _C_GAIN, _C_TORQUE, _C_PHD_DES, _C_RATE_ACTION, _C_STEP = range(7, 13)
_N_CFG = 13

# Layout of the kernel's float output vector.
_O_STATE = 0  # 4 section coordinates (apex mode; touchdown mode: speed, delta, phi, phi_dot)
_O_T_STANCE = 4
_O_T_FLIGHT = 5
_O_STRIDE_LENGTH = 6  # COM x from section to section [m]
_O_TD_SPEED = 7  # COM speed at touchdown [m/s]
_O_TD_DELTA = 8  # COM velocity angle below horizontal at touchdown [rad]
_O_TD_GEN = 9  # (l, theta, phi, l_dot, theta_dot, phi_dot) at touchdown
_O_LO_GEN = 15  # the same at liftoff
_O_FOOT_X = 21  # foot x relative to the start COM x [m]
_O_T_TD = 22  # time from the start of the stride to touchdown [s]
_O_HIP_WORK = 23  # hip work in stance [J] (energy at liftoff - at touchdown)
_O_STEPS = 24  # integrator steps in stance (incl. the liftoff iterations)
_O_TD_COM = 25  # COM (x, y, vx, vy) at touchdown, start frame
_O_LO_COM = 29  # COM (x, y, vx, vy) at liftoff, start frame
_O_APEX = 33  # the apex (y_c from its ground, vx_c, phi, phi_dot) inside the stride
_O_ENERGY = 37  # section energy of the new state [J]
_N_OUT = 38

#: Trajectory columns of ``record=True`` (after t and phase): hip (x, y), body (x_b,
#: y_b), pendulum angle, COM (x_c, y_c), leg length and angle (NaN in flight).
REC_NAMES = ("x", "y", "x_b", "y_b", "phi", "x_c", "y_c", "l", "theta")
_N_REC = 2 + len(REC_NAMES)

_NY = 10  #: integrator state size (see _slipper_eom.stance_field)


# ------------------------------------------------------------------------------------
# Parameters
# ------------------------------------------------------------------------------------
def _check_real(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating,
                                                             np.integer)) \
                or not math.isfinite(value):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite real number, "
                             f"got {value!r}")


@dataclass(frozen=True)
class SLIPPERParams:
    """Parameters of SLIPPER (MODELS.md "SLIPPER", notes §3.2), SI units.

    The defaults are the source's configuration (m_f = 0.37 m_b, r_c = 0.57 l0,
    I = (m_f + m_b) 0.18^2 l0^2, g~ = 0.2, k~ = 9) scaled to a 60 kg body, l0 = 1 m and
    g = 9.81 m/s^2, i.e. to a touchdown speed of about 7 m/s. :meth:`source` builds the
    source's dimensionless system itself (or any scaled copy of it).

    Attributes:
        m_f: frame (hip) mass [kg], > 0.
        m_b: body mass [kg], > 0.
        r_c: hip-to-body link length [m], >= 0.
        I: extra rotational inertia turning with phi [kg m^2], >= 0, and I + m_b r_c^2 > 0.
        k: leg stiffness [N/m], > 0.
        l0: leg rest length [m], > 0.
        g: gravity [m/s^2], > 0.
        hip_mode: "none", "constant" or "p" (P on the pitch rate).
        hip_gain: K_phi [N m s/rad] of "p" mode, >= 0 (unused in the other modes).
        hip_torque: tau [N m] of "constant" mode (unused in the other modes).
        phi_dot_des: desired pitch rate [rad/s] of "p" mode when the action does not
            carry it.
        pitch_rate_action: "p" mode only: the action is (beta, phi_dot_des).
    """

    m_f: float = SOURCE_FRAME_MASS_RATIO * DEFAULT_BODY_MASS
    m_b: float = DEFAULT_BODY_MASS
    r_c: float = SOURCE_LINK_RATIO * DEFAULT_L0
    I: float = ((1.0 + SOURCE_FRAME_MASS_RATIO) * DEFAULT_BODY_MASS
                * (SOURCE_GYRATION_RATIO * DEFAULT_L0) ** 2)
    k: float = SOURCE_K_TILDE * DEFAULT_BODY_MASS * DEFAULT_SPEED ** 2 / DEFAULT_L0 ** 2
    l0: float = DEFAULT_L0
    g: float = DEFAULT_G
    hip_mode: str = "none"
    hip_gain: float = 0.0
    hip_torque: float = 0.0
    phi_dot_des: float = 0.0
    pitch_rate_action: bool = False

    def __post_init__(self) -> None:
        check_positive(self, "m_f", "m_b", "k", "l0", "g")
        check_nonnegative(self, "r_c", "I", "hip_gain")
        _check_real(self, "hip_torque", "phi_dot_des")
        if self.I + self.m_b * self.r_c ** 2 <= 0.0:
            raise ValueError("SLIPPERParams: r_c and I cannot both be 0 (the pendulum would "
                             f"have no inertia), got r_c={self.r_c!r}, I={self.I!r}")
        if self.hip_mode not in HIP_MODES:
            raise ValueError(f"SLIPPERParams.hip_mode must be one of {HIP_MODES}, "
                             f"got {self.hip_mode!r}")
        if not isinstance(self.pitch_rate_action, (bool, np.bool_)):
            raise ValueError("SLIPPERParams.pitch_rate_action must be a bool, "
                             f"got {self.pitch_rate_action!r}")
        if self.pitch_rate_action and self.hip_mode != "p":
            raise ValueError("SLIPPERParams.pitch_rate_action=True needs hip_mode='p', "
                             f"got hip_mode={self.hip_mode!r}")

    # ---- derived quantities ----------------------------------------------------
    @property
    def total_mass(self) -> float:
        """M = m_f + m_b [kg]."""
        return self.m_f + self.m_b

    @property
    def reduced_mass(self) -> float:
        """mu = m_f m_b / (m_f + m_b) [kg]."""
        return self.m_f * self.m_b / (self.m_f + self.m_b)

    @property
    def pitch_inertia(self) -> float:
        """Rotational inertia about the COM in flight, I + mu r_c^2 [kg m^2]."""
        return self.I + self.reduced_mass * self.r_c ** 2

    @classmethod
    def source(cls, k_tilde: float = SOURCE_K_TILDE, g_tilde: float = SOURCE_G_TILDE,
               hip_mode: str = "none", hip_gain_tilde: float = SOURCE_P_GAIN_TILDE,
               m_b: float = 1.0, l0: float = 1.0, speed: float = 1.0,
               **overrides: Any) -> SLIPPERParams:
        """The source's configuration (MODELS.md) in SI units.

        Masses scale with the body mass ``m_b`` [kg], lengths with ``l0`` [m] and time with
        ``l0 / speed`` [s] (``speed``: the touchdown speed the dimensionless system is
        made with): k = k~ m_b v^2 / l0^2, g = g~ v^2 / l0, K_phi = K~ m_b l0 v. With the
        defaults (m_b = l0 = speed = 1) the SI system *is* the source's dimensionless one.
        ``hip_gain_tilde`` is used in "p" mode only; ``overrides`` replace fields.
        """
        gain = hip_gain_tilde * m_b * l0 * speed if hip_mode == "p" else 0.0
        kw: dict[str, Any] = dict(
            m_f=SOURCE_FRAME_MASS_RATIO * m_b, m_b=m_b, r_c=SOURCE_LINK_RATIO * l0,
            I=(1.0 + SOURCE_FRAME_MASS_RATIO) * m_b * (SOURCE_GYRATION_RATIO * l0) ** 2,
            k=k_tilde * m_b * speed ** 2 / l0 ** 2, l0=l0, g=g_tilde * speed ** 2 / l0,
            hip_mode=hip_mode, hip_gain=gain)
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes: Any) -> SLIPPERParams:
        """A validated copy with some fields changed."""
        return replace(self, **changes)


# ------------------------------------------------------------------------------------
# Compiled kernel
# ------------------------------------------------------------------------------------
@njit(cache=True)
def _field(y, f, c0, kp, m_f, m_b, r_c, I, k, l0, g):  # pragma: no cover
    """f = stance_field(y) for arrays (_NY,)."""
    fo = stance_field(y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9], c0, kp,
                      m_f, m_b, r_c, I, k, l0, g)
    for i in range(_NY):
        f[i] = fo[i]


@njit(cache=True)
def _hermite5(s, p0, d0, a0, p1, d1, a1):  # pragma: no cover
    """Quintic Hermite interpolant on [0, 1] from values, slopes and curvatures."""
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    s5 = s4 * s
    return ((1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5) * p0
            + (s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5) * d0
            + (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5) * a0
            + (10.0 * s3 - 15.0 * s4 + 6.0 * s5) * p1
            + (-4.0 * s3 + 7.0 * s4 - 3.0 * s5) * d1
            + (0.5 * s3 - s4 + 0.5 * s5) * a1)


@njit(cache=True)
def _event_fraction(p0, d0, a0, p1, d1, a1):  # pragma: no cover
    """Root s in (0, 1] of the Hermite interpolant: its first upward crossing of 0 after
    it has been negative (p1 >= 0 at the end of the step)."""
    s_lo = 0.0
    s_hi = 1.0
    seen_neg = p0 < 0.0
    for i in range(1, EVENT_SCAN + 1):
        s = i / EVENT_SCAN
        pv = _hermite5(s, p0, d0, a0, p1, d1, a1)
        if pv < 0.0:
            seen_neg = True
            s_lo = s
        elif seen_neg:
            s_hi = s
            break
    for _ in range(EVENT_BISECT):
        s = 0.5 * (s_lo + s_hi)
        if _hermite5(s, p0, d0, a0, p1, d1, a1) < 0.0:
            s_lo = s
        else:
            s_hi = s
    return 0.5 * (s_lo + s_hi)


@njit(cache=True)
def _wrap(angle):  # pragma: no cover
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
def _flight_record(rec, n, t0, x0, y0, vx, vy, ph0, phd, dur, rho_f, rho_b, g,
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


@njit(cache=True)
def _stance_substeps(rec, n, t, y, f, h, x_foot, y_ground, c0, kp, m_f, m_b, r_c, I, k,
                     l0, g):  # pragma: no cover
    """Record samples inside one step (t, t + h] by extra integrator calls."""
    tmp = np.empty(_NY)
    ftmp = np.empty(_NY)
    rho_f = m_b * r_c / (m_f + m_b)
    for i in range(1, RECORD_SUBSTEPS + 1):
        hi = h * i / RECORD_SUBSTEPS
        stance_step(y, f, hi, tmp, ftmp, c0, kp, m_f, m_b, r_c, I, k, l0, g)
        n = _stance_record(rec, n, t + hi, tmp, x_foot, y_ground, r_c, rho_f)
    return n


@njit(cache=True)
def _touchdown_time(f0, g, rho_f, ph0, phd):  # pragma: no cover
    """First downward crossing of the hip height through the touchdown height.

    Flight from a COM apex: hip height minus touchdown height is
    F(t) = f0 - g t^2 / 2 + rho_f (cos(ph0 + phd t) - cos(ph0)), F(0) = f0 > 0. F > 0
    before t_lo = sqrt(2 max(0, f0 - 2 rho_f) / g) and F < 0 after
    t_hi = sqrt(2 (f0 + 2 rho_f) / g); the scan in between keeps the pendulum rotation
    per interval below FLIGHT_ANGLE_STEP, then a safeguarded Newton refines.
    Returns the time [s], or -1 if no crossing was bracketed.
    """
    if rho_f == 0.0 or phd == 0.0:
        return math.sqrt(2.0 * f0 / g)
    c0 = math.cos(ph0)
    t_lo = math.sqrt(2.0 * max(0.0, f0 - 2.0 * rho_f) / g)
    t_hi = math.sqrt(2.0 * (f0 + 2.0 * rho_f) / g)
    nscan = int(math.ceil((t_hi - t_lo) * abs(phd) / FLIGHT_ANGLE_STEP)) + 2
    if nscan > MAX_FLIGHT_SCAN:
        nscan = MAX_FLIGHT_SCAN
    ta = t_lo
    if f0 - 0.5 * g * ta * ta + rho_f * (math.cos(ph0 + phd * ta) - c0) <= 0.0:
        ta = 0.0  # only by rounding
    tb = ta
    found = False
    for i in range(1, nscan + 1):
        tb = t_lo + (t_hi - t_lo) * i / nscan
        if f0 - 0.5 * g * tb * tb + rho_f * (math.cos(ph0 + phd * tb) - c0) <= 0.0:
            found = True
            break
        ta = tb
    if not found:
        return -1.0
    t = 0.5 * (ta + tb)
    for _ in range(TOUCHDOWN_NEWTON_ITER):
        ft = f0 - 0.5 * g * t * t + rho_f * (math.cos(ph0 + phd * t) - c0)
        if ft > 0.0:
            ta = t
        else:
            tb = t
        dft = -g * t - rho_f * phd * math.sin(ph0 + phd * t)
        tn = t - ft / dft if dft != 0.0 else 0.5 * (ta + tb)
        if not (ta < tn < tb):
            tn = 0.5 * (ta + tb)
        if abs(tn - t) <= 4e-16 * t:
            t = tn
            break
        t = tn
    return t


@njit(cache=True)
def _body_hits_ground(y0, vy, ph0, phd, dur, g, rho_b):  # pragma: no cover
    """Does the body touch y = 0 during a ballistic COM flight (y0, vy) of ``dur`` s?"""
    nscan = int(math.ceil(dur * abs(phd) / FLIGHT_ANGLE_STEP)) + FLIGHT_SCAN_MIN
    if nscan > MAX_FLIGHT_SCAN:
        nscan = MAX_FLIGHT_SCAN
    for i in range(nscan + 1):
        s = dur * i / nscan
        if y0 + vy * s - 0.5 * g * s * s - rho_b * math.cos(ph0 + phd * s) <= 0.0:
            return True
    return False


@njit(cache=True)
def _fall_to_touchdown(ya, ph, phd, h_td, rho_f, rho_b, g):  # pragma: no cover
    """From a COM apex at height ``ya`` above the next ground to touchdown (hip at
    ``h_td``): (code, fall time). NO_TOUCHDOWN if the hip starts below touchdown height,
    FELL if the body reaches the ground first."""
    f0 = ya + rho_f * math.cos(ph) - h_td
    if not (f0 > 0.0):
        return CODE_NO_TOUCHDOWN, 0.0
    t = _touchdown_time(f0, g, rho_f, ph, phd)
    if t < 0.0:
        return CODE_INTEGRATION_FAILED, 0.0
    # the COM falls monotonically: the body can only touch if it can reach below
    if ya - 0.5 * g * t * t - rho_b <= 0.0:
        if _body_hits_ground(ya, 0.0, ph, phd, t, g, rho_b):
            return CODE_FELL, t
    return CODE_OK, t


@njit(cache=True)
def _kernel(mode, state, action, ground, cfg, record, out, rec):  # pragma: no cover
    """One stride of SLIPPER. Returns (status code, number of record rows).

    mode 0 (apex section): state = (y_c, vx_c, phi, phi_dot) at a COM apex, heights from
        the last stance's ground; ``ground`` is the next stance's ground relative to it.
        Flight -> touchdown -> stance -> liftoff -> flight -> apex.
    mode 1 (touchdown section): state = (speed, delta, phi, phi_dot) of the COM at a
        touchdown (hip at l0 sin beta above its ground). Stance -> liftoff -> flight ->
        apex -> flight -> touchdown on ``ground`` (relative).
    Negative codes flag bad inputs (non-finite numbers, beta outside (0, pi)).
    """
    nrec = 0
    for i in range(out.shape[0]):
        out[i] = math.nan
    for i in range(4):
        if not math.isfinite(state[i]):
            return _BAD_STATE, nrec
    for i in range(action.shape[0]):
        if not math.isfinite(action[i]):
            return _BAD_ACTION, nrec
    if not math.isfinite(ground):
        return _BAD_GROUND, nrec
    beta = action[0]
    if not (0.0 < beta < math.pi):
        return _BAD_BETA, nrec
    m_f = cfg[_C_MF]
    m_b = cfg[_C_MB]
    r_c = cfg[_C_RC]
    I = cfg[_C_I]
    k = cfg[_C_K]
    l0 = cfg[_C_L0]
    g = cfg[_C_G]
    hip_mode = int(cfg[_C_MODE])
    c0 = 0.0  # tau = c0 - kp * phi_dot [N m]
    kp = 0.0
    if hip_mode == 1:
        c0 = cfg[_C_TORQUE]
    elif hip_mode == 2:
        kp = cfg[_C_GAIN]
        des = action[1] if cfg[_C_RATE_ACTION] != 0.0 else cfg[_C_PHD_DES]
        c0 = kp * des
    M = m_f + m_b
    rho_f = m_b * r_c / M  # COM -> hip distance [m]
    rho_b = m_f * r_c / M  # COM -> body distance [m]
    h_td = l0 * math.sin(beta)
    cb = math.cos(beta)
    sb = math.sin(beta)
    # ---------------- first part: reach a touchdown ----------------------------------
    t_fA = 0.0
    if mode == 0:
        yc0 = state[0] - ground  # COM apex height above the new ground
        vx = state[1]
        ph = state[2]
        phd = state[3]
        code, t_fA = _fall_to_touchdown(yc0, ph, phd, h_td, rho_f, rho_b, g)
        if code != CODE_OK:
            return code, nrec
        if record:
            nrec = _flight_record(rec, nrec, 0.0, 0.0, state[0], vx, 0.0, ph, phd, t_fA,
                                  rho_f, rho_b, g, RECORD_FLIGHT_SAMPLES)
        xc = vx * t_fA
        yc = state[0] - 0.5 * g * t_fA * t_fA  # start frame (last stance ground = 0)
        vxc = vx
        vyc = -g * t_fA
        ph = ph + phd * t_fA
        y_ground = ground
    else:
        speed = state[0]
        delta = state[1]
        ph = state[2]
        phd = state[3]
        xc = 0.0
        yc = h_td - rho_f * math.cos(ph)
        vxc = speed * math.cos(delta)
        vyc = -speed * math.sin(delta)
        y_ground = 0.0
    out[_O_T_TD] = t_fA
    out[_O_TD_COM] = xc
    out[_O_TD_COM + 1] = yc
    out[_O_TD_COM + 2] = vxc
    out[_O_TD_COM + 3] = vyc
    out[_O_TD_SPEED] = math.sqrt(vxc * vxc + vyc * vyc)
    out[_O_TD_DELTA] = math.atan2(-vyc, vxc)
    # ---------------- touchdown: COM -> hip -> (l, theta, phi) ------------------------
    sp = math.sin(ph)
    cp = math.cos(ph)
    xf = xc + rho_f * sp
    vxf = vxc + rho_f * phd * cp
    vyf = vyc - rho_f * phd * sp
    x_foot = xf + l0 * cb
    out[_O_FOOT_X] = x_foot
    ld = -vxf * cb + vyf * sb
    thd = (vxf * sb + vyf * cb) / l0
    if not (ld < 0.0):
        return CODE_NO_TOUCHDOWN, nrec
    if mode == 1 and vyf > 0.0:  # a given touchdown state whose hip rises: not a touchdown
        return CODE_NO_TOUCHDOWN, nrec
    work = np.empty((6, _NY))  # one allocation for the integrator's vectors
    y = work[0]
    ynew = work[1]
    f = work[2]
    fnew = work[3]
    y_pred = work[4]
    f_pred = work[5]
    y[0] = l0
    y[1] = beta
    y[2] = ph
    y[3] = cb
    y[4] = sb
    y[5] = cp
    y[6] = sp
    y[7] = ld
    y[8] = thd
    y[9] = phd
    for i in range(3):
        out[_O_TD_GEN + i] = y[i]
        out[_O_TD_GEN + 3 + i] = y[7 + i]
    e_td = stance_energy(l0, beta, ph, ld, thd, phd, m_f, m_b, r_c, I, k, l0, g)
    # ---------------- stance ---------------------------------------------------------
    t_spring = math.sqrt(M / k)
    scale = t_spring
    rate = max(abs(thd), abs(phd))
    if rate * scale > 1.0:
        scale = 1.0 / rate
    i_pitch = I + m_f * m_b / M * r_c * r_c  # pitch inertia about the COM [kg m^2]
    if kp > 0.0:  # the P law relaxes phi_dot at the rate ~ kp / (I + mu r_c^2)
        t_p = P_SCALE_FACTOR * i_pitch / kp
        if t_p < scale:
            scale = t_p
    tau_td = abs(c0 - kp * phd)  # hip torque at touchdown [N m]
    if tau_td > 0.0:
        t_tau = TORQUE_SCALE_FACTOR * math.sqrt(i_pitch / tau_td)
        if t_tau < scale:
            scale = t_tau
    h = cfg[_C_STEP] * scale
    t_cap = STANCE_CAP_PERIODS * 2.0 * math.pi * t_spring
    t = 0.0
    status = CODE_NO_LIFTOFF
    steps = 0
    _field(y, f, c0, kp, m_f, m_b, r_c, I, k, l0, g)
    if record:
        nrec = _stance_record(rec, nrec, t_fA, y, x_foot, y_ground, r_c, rho_f)
    while steps < MAX_STANCE_STEPS and t < t_cap:
        # keep the rotation and the leg shortening per step bounded if the rates grow far
        # beyond their touchdown values (a collapsing leg): halve the step (this does not
        # happen in ordinary strides)
        while (max(abs(y[8]), abs(y[9])) * h > STEP_ROTATION_LIMIT
               or -y[7] * h > STEP_SHORTENING_LIMIT * y[0]):
            h *= 0.5
        stance_step(y, f, h, ynew, fnew, c0, kp, m_f, m_b, r_c, I, k, l0, g)
        steps += 1
        finite = True
        for i in range(_NY):
            if not math.isfinite(ynew[i]):
                finite = False
        if not finite:
            status = CODE_INTEGRATION_FAILED
            break
        if ynew[0] >= l0:
            # Liftoff inside (t, t + h]: the quintic Hermite interpolant of l brackets it,
            # Newton on the step length with the integrator refines it, and a Heun step
            # over the last (tiny) correction dh finishes (error O(dh^3)).
            frac = _event_fraction(y[0] - l0, y[7] * h, f[7] * h * h, ynew[0] - l0,
                                   ynew[7] * h, fnew[7] * h * h)
            hh = frac * h
            done = False
            for _ in range(NEWTON_MAX_ITER):
                stance_step(y, f, hh, ynew, fnew, c0, kp, m_f, m_b, r_c, I, k, l0, g)
                steps += 1
                res = ynew[0] - l0
                vel = ynew[7]
                acc = fnew[7]
                dh = -res / vel
                dh = -res / (vel + 0.5 * acc * dh)
                if not math.isfinite(dh):
                    break
                if abs(dh) <= EVENT_HEUN_TOL * h:
                    for i in range(_NY):
                        y_pred[i] = ynew[i] + dh * fnew[i]
                    _field(y_pred, f_pred, c0, kp, m_f, m_b, r_c, I, k, l0, g)
                    for i in range(_NY):
                        ynew[i] += 0.5 * dh * (fnew[i] + f_pred[i])
                    hh += dh
                    done = True
                    break
                hh += dh
            if not done:
                status = CODE_INTEGRATION_FAILED
                break
            if record:
                nrec = _stance_substeps(rec, nrec, t_fA + t, y, f, hh, x_foot, y_ground,
                                        c0, kp, m_f, m_b, r_c, I, k, l0, g)
            t += hh
            for i in range(_NY):
                y[i] = ynew[i]
            status = CODE_OK
            break
        # failures inside stance
        lq = ynew[0]
        thq = ynew[1]
        if lq <= LEG_COLLAPSE * l0 or thq <= 0.0 or thq >= math.pi:
            status = CODE_FELL
            break
        if lq * ynew[4] - r_c * ynew[5] <= 0.0:  # body height l sin(theta) - r_c cos(phi)
            status = CODE_FELL
            break
        vx_hip = -ynew[7] * ynew[3] + lq * ynew[8] * ynew[4]
        if vx_hip - rho_f * ynew[9] * ynew[5] <= 0.0:
            status = CODE_REVERSED
            break
        if record:
            nrec = _stance_substeps(rec, nrec, t_fA + t, y, f, h, x_foot, y_ground, c0,
                                    kp, m_f, m_b, r_c, I, k, l0, g)
        for i in range(_NY):
            y[i] = ynew[i]
            f[i] = fnew[i]
        t += h
    out[_O_STEPS] = steps
    out[_O_T_STANCE] = t
    if status != CODE_OK:
        return status, nrec
    for i in range(3):
        out[_O_LO_GEN + i] = y[i]
        out[_O_LO_GEN + 3 + i] = y[7 + i]
    out[_O_HIP_WORK] = stance_energy(y[0], y[1], y[2], y[7], y[8], y[9], m_f, m_b, r_c, I,
                                     k, l0, g) - e_td
    # ---------------- liftoff: (l, theta, phi) -> hip -> COM -------------------------
    l = y[0]
    th = y[1]
    ph = y[2]
    ld = y[7]
    thd = y[8]
    phd = y[9]
    if l * math.sin(th) - r_c * math.cos(ph) <= 0.0 or th <= 0.0 or th >= math.pi:
        return CODE_FELL, nrec
    sp = math.sin(ph)
    cp = math.cos(ph)
    xf = x_foot - l * math.cos(th)
    yf = y_ground + l * math.sin(th)
    vxf = -ld * math.cos(th) + l * thd * math.sin(th)
    vyf = ld * math.sin(th) + l * thd * math.cos(th)
    xc = xf - rho_f * sp
    yc = yf - rho_f * cp
    vxc = vxf - rho_f * phd * cp
    vyc = vyf + rho_f * phd * sp
    out[_O_LO_COM] = xc
    out[_O_LO_COM + 1] = yc
    out[_O_LO_COM + 2] = vxc
    out[_O_LO_COM + 3] = vyc
    if vxc <= 0.0:  # reversed inside the liftoff step (the step checks miss it)
        return CODE_REVERSED, nrec
    if not (vyc > 0.0):
        return CODE_NO_FLIGHT, nrec
    # ---------------- flight to the apex ---------------------------------------------
    t_fB = vyc / g
    y_apex = yc + 0.5 * vyc * t_fB  # start frame
    if yc - y_ground - rho_b <= 0.0:  # the COM rises: the body can only touch if low
        if _body_hits_ground(yc - y_ground, vyc, ph, phd, t_fB, g, rho_b):
            return CODE_FELL, nrec
    if record:
        nrec = _flight_record(rec, nrec, t_fA + t, xc, yc, vxc, vyc, ph, phd, t_fB,
                              rho_f, rho_b, g, RECORD_FLIGHT_SAMPLES)
    x_apex = xc + vxc * t_fB
    ph_apex = ph + phd * t_fB
    out[_O_APEX] = y_apex - y_ground
    out[_O_APEX + 1] = vxc
    out[_O_APEX + 2] = _wrap(ph_apex)
    out[_O_APEX + 3] = phd
    I_c = I + m_f * m_b / M * r_c * r_c
    if mode == 0:
        out[0] = y_apex - y_ground
        out[1] = vxc
        out[2] = _wrap(ph_apex)
        out[3] = phd
        out[_O_T_FLIGHT] = t_fA + t_fB
        out[_O_STRIDE_LENGTH] = x_apex
        out[_O_ENERGY] = 0.5 * M * vxc * vxc + M * g * out[0] + 0.5 * I_c * phd * phd
        return CODE_OK, nrec
    # mode 1: on from the apex to the next touchdown on ``ground`` (relative)
    ya = y_apex - ground
    code, t_fA2 = _fall_to_touchdown(ya, ph_apex, phd, h_td, rho_f, rho_b, g)
    if code != CODE_OK:
        return code, nrec
    if record:
        nrec = _flight_record(rec, nrec, t + t_fB, x_apex, y_apex, vxc, 0.0, ph_apex, phd,
                              t_fA2, rho_f, rho_b, g, RECORD_FLIGHT_SAMPLES)
    vy_td = -g * t_fA2
    speed = math.sqrt(vxc * vxc + vy_td * vy_td)
    ph_td = _wrap(ph_apex + phd * t_fA2)
    out[0] = speed
    out[1] = math.atan2(-vy_td, vxc)
    out[2] = ph_td
    out[3] = phd
    out[_O_T_FLIGHT] = t_fB + t_fA2
    out[_O_STRIDE_LENGTH] = x_apex + vxc * t_fA2
    out[_O_ENERGY] = 0.5 * M * speed * speed + 0.5 * I_c * phd * phd - M * g * rho_f * math.cos(
        ph_td)
    return CODE_OK, nrec


# ------------------------------------------------------------------------------------
# Python front ends
# ------------------------------------------------------------------------------------
def _vector(value: Any, size: int, what: str, names: tuple[str, ...]) -> np.ndarray:
    """float64 vector of length ``size`` or ValueError (finiteness: see _raise_bad)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        return value  # the hot path: nothing to convert
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        if size == 1 and arr.ndim == 0:
            return arr.reshape(1)
        raise ValueError(f"{what} must have shape ({size},) ({', '.join(names)}), "
                         f"got shape {arr.shape}")
    return arr


def _finite_vector(value: Any, size: int, what: str, names: tuple[str, ...]) -> np.ndarray:
    arr = _vector(value, size, what, names)
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} ({', '.join(names)}) must be finite, got {arr.tolist()}")
    return arr


class _SLIPPERBase:
    """Shared parts of the two sections: parameters, the kernel call, conversions."""

    state_names: tuple[str, ...] = ()

    def __init__(self, params: SLIPPERParams | None = None, *,
                 step_fraction: float = STEP_FRACTION) -> None:
        params = SLIPPERParams() if params is None else params
        if not isinstance(params, SLIPPERParams):
            raise ValueError(f"params must be a SLIPPERParams, got {type(params).__name__}")
        if isinstance(step_fraction, bool) or not (0.0 < float(step_fraction) <= 1.0):
            raise ValueError(f"step_fraction must be in (0, 1], got {step_fraction!r}")
        self.params = params
        self.step_fraction = float(step_fraction)
        p = params
        cfg = np.zeros(_N_CFG)
        cfg[:7] = (p.m_f, p.m_b, p.r_c, p.I, p.k, p.l0, p.g)
        cfg[_C_MODE] = _HIP_CODE[p.hip_mode]
        cfg[_C_GAIN] = p.hip_gain
        cfg[_C_TORQUE] = p.hip_torque
        cfg[_C_PHD_DES] = p.phi_dot_des
        cfg[_C_RATE_ACTION] = 1.0 if p.pitch_rate_action else 0.0
        cfg[_C_STEP] = self.step_fraction
        self._cfg = cfg
        self._p = tuple(float(v) for v in cfg[:7])
        self.action_names: tuple[str, ...] = (("beta", "phi_dot_des") if p.pitch_rate_action
                                              else ("beta",))
        self._na = len(self.action_names)
        self._empty_rec = np.empty((0, _N_REC))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    def _call(self, kmode: int, s: np.ndarray, action: Any, ground: float,
              record: bool) -> tuple[int, np.ndarray, np.ndarray]:
        a = _vector(action, self._na, "action", self.action_names)
        if type(ground) is float:
            gr = ground
        else:
            try:
                gr = float(ground)
            except (TypeError, ValueError):
                raise ValueError(f"ground must be a finite height [m], got {ground!r}") from None
        out = np.empty(_N_OUT)
        rec = np.empty((MAX_RECORD, _N_REC)) if record else self._empty_rec
        code, nrec = _kernel(kmode, s, a, gr, self._cfg, bool(record), out, rec)
        if code < 0:
            self._raise_bad(code, s, a, gr)
        return code, out, rec[:nrec]

    def _raise_bad(self, code: int, s: np.ndarray, a: np.ndarray, ground: float) -> None:
        if code == _BAD_STATE:
            given = s.tolist()[-len(self.state_names):]  # without a held section speed
            raise ValueError(f"state ({', '.join(self.state_names)}) must be finite, "
                             f"got {given}")
        if code == _BAD_ACTION:
            raise ValueError(f"action ({', '.join(self.action_names)}) must be finite, "
                             f"got {a.tolist()}")
        if code == _BAD_GROUND:
            raise ValueError(f"ground must be a finite height [m], got {ground!r}")
        raise ValueError("beta (the touchdown angle from the ground) must be in (0, pi) rad, "
                         f"got {a[0]!r}")

    def _stride(self, out: np.ndarray, code: int, new: np.ndarray, traj: Trajectory | None,
                n: int) -> Stride:
        o = out.tolist()
        info = {
            "stride_length": o[_O_STRIDE_LENGTH],
            "energy": o[_O_ENERGY],
            "hip_work": o[_O_HIP_WORK],
            "touchdown_speed": o[_O_TD_SPEED],
            "touchdown_delta": o[_O_TD_DELTA],
            "foot_x": o[_O_FOOT_X],
            "touchdown_state": out[_O_TD_GEN:_O_TD_GEN + 6],
            "liftoff_state": out[_O_LO_GEN:_O_LO_GEN + 6],
            "raw": out,
        }
        if code != CODE_OK:
            return Stride(np.full(n, np.nan), FAILURE_CODES[code], o[_O_T_STANCE],
                          math.nan, info, traj)
        return Stride(new, None, o[_O_T_STANCE], o[_O_T_FLIGHT], info, traj)

    def _trajectory(self, rec: np.ndarray, out: np.ndarray, ground: float,
                    t_td: float) -> Trajectory:
        t_st = float(out[_O_T_STANCE])
        events = {"touchdown": t_td}
        if math.isfinite(t_st) and math.isfinite(float(out[_O_LO_GEN])):
            events["liftoff"] = t_td + t_st
        traj = Trajectory(t=rec[:, 0].copy(), q=rec[:, 2:].copy(), names=REC_NAMES,
                          phase=rec[:, 1].copy(), foot=(float(out[_O_FOOT_X]), float(ground)),
                          events=events)
        traj.ground = float(ground)  # the stance ground in the trajectory's frame [m]
        return traj

    # ---- conversions and energy (SI) -----------------------------------------------
    def com_to_masses(self, com: Any, phi: float, phi_dot: float) -> np.ndarray:
        """COM (x, y, vx, vy) and (phi, phi_dot) -> rows hip, body of (x, y, vx, vy).

        Hip = COM + (m_b r_c / M)(sin phi, cos phi); body = COM - (m_f r_c / M)(sin phi,
        cos phi); velocities by differentiation. The total momentum is M v_COM and the
        angular momentum about the COM is (I + mu r_c^2) phi_dot, by construction.
        """
        x, y, vx, vy = _finite_vector(com, 4, "com", ("x", "y", "vx", "vy")).tolist()
        p = self.params
        rf = p.m_b * p.r_c / p.total_mass
        rb = p.m_f * p.r_c / p.total_mass
        s, c = math.sin(phi), math.cos(phi)
        return np.array([[x + rf * s, y + rf * c, vx + rf * phi_dot * c, vy - rf * phi_dot * s],
                         [x - rb * s, y - rb * c, vx - rb * phi_dot * c, vy + rb * phi_dot * s]])

    def masses_to_com(self, hip: Any, body: Any) -> tuple[np.ndarray, float, float]:
        """Hip and body (x, y, vx, vy) -> (COM (x, y, vx, vy), phi, phi_dot). Needs r_c > 0."""
        hf = _finite_vector(hip, 4, "hip", ("x", "y", "vx", "vy"))
        hb = _finite_vector(body, 4, "body", ("x", "y", "vx", "vy"))
        p = self.params
        if p.r_c <= 0.0:
            raise ValueError(f"masses_to_com needs r_c > 0, got r_c={p.r_c!r}")
        com = (p.m_f * hf + p.m_b * hb) / p.total_mass
        dx, dy = hf[0] - hb[0], hf[1] - hb[1]  # = r_c (sin phi, cos phi)
        phi = math.atan2(dx, dy)
        dvx, dvy = hf[2] - hb[2], hf[3] - hb[3]  # = r_c phi_dot (cos phi, -sin phi)
        phi_dot = (dvx * math.cos(phi) - dvy * math.sin(phi)) / p.r_c
        return com, phi, phi_dot

    def stance_energy(self, gen: Any) -> float:
        """Mechanical energy [J] of a stance state (l, theta, phi, l_dot, theta_dot,
        phi_dot), foot at height 0 (code generated from the Lagrangian)."""
        y = _finite_vector(gen, 6, "stance state",
                           ("l", "theta", "phi", "l_dot", "theta_dot", "phi_dot"))
        return float(stance_energy(*y.tolist(), *self._p))


class SLIPPER(_SLIPPERBase):
    """SLIPPER on the COM apex section (see the module docstring; MODELS.md "SLIPPER").

    State ``(y_c, vx_c, phi, phi_dot)``: COM apex height above the last stance's ground
    [m], forward COM speed [m/s], pendulum angle [rad] (phi = 0: body below the hip;
    wrapped to [-pi, pi)) and rate [rad/s]. Action ``(beta,)`` [rad] from the ground, or
    ``(beta, phi_dot_des)`` [rad, rad/s] with ``params.pitch_rate_action`` in "p" mode.

    ``stride(state, action, ground=h)`` lands on ground ``h`` [m] relative to the last one;
    the new apex height is measured from the new ground. ``Stride.info`` holds the stride
    length [m] (COM, apex to apex), the energy [J] of the new state, the hip work [J], the
    touchdown COM speed [m/s] and angle [rad], the stance states (l, theta, phi, rates) at
    touchdown and liftoff, the COM (x, y, vx, vy) there and the foot's x [m].
    ``record=True`` adds a Trajectory with columns :data:`REC_NAMES` (hip "x", "y"; body
    "x_b", "y_b"; "phi"; COM "x_c", "y_c"; "l", "theta"), the foot and the event times.
    """

    state_names: tuple[str, ...] = ("y_c", "vx_c", "phi", "phi_dot")

    @property
    def conserves_energy(self) -> bool:
        """True only without hip torque (hip_mode == "none")."""
        return self.params.hip_mode == "none"

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride apex -> apex. Failures come back as data (``Stride.failure``)."""
        s = _vector(state, 4, "state", self.state_names)
        code, out, rec = self._call(0, s, action, ground, record)
        traj = self._trajectory(rec, out, ground, float(out[_O_T_TD])) if record else None
        return self._stride(out, code, out[:4].copy(), traj, 4)

    def energy(self, state: Any) -> float:
        """E = 1/2 M vx_c^2 + M g y_c + 1/2 (I + mu r_c^2) phi_dot^2 [J] at an apex, from
        the state's ground."""
        y, vx, _, phd = _finite_vector(state, 4, "state", self.state_names).tolist()
        p = self.params
        M = p.total_mass
        return 0.5 * M * vx * vx + M * p.g * y + 0.5 * p.pitch_inertia * phd * phd

    def hip_height(self, state: Any) -> float:
        """Hip height [m] at the apex: y_c + (m_b r_c / M) cos(phi)."""
        y, _, ph, _ = _finite_vector(state, 4, "state", self.state_names).tolist()
        p = self.params
        return y + p.m_b * p.r_c / p.total_mass * math.cos(ph)


class SLIPPERTouchdown(_SLIPPERBase):
    """SLIPPER on the touchdown section, as in the source.

    ``SLIPPERTouchdown(params, speed=v)``: state ``(delta, phi, phi_dot)`` with the COM
    touchdown speed held at ``v`` [m/s] — the source's reduced section: the next
    touchdown's speed is reported in ``info["speed"]`` but not fed back.
    ``SLIPPERTouchdown(params, speed=None)``: the full section, state ``(speed, delta,
    phi, phi_dot)``, speed free.

    ``delta`` [rad] is the angle of the COM velocity below the horizontal at touchdown,
    when the hip is at l0 sin(beta) above the ground; ``phi``, ``phi_dot`` are the
    pendulum angle [rad] and rate [rad/s]. A stride runs touchdown -> stance -> liftoff ->
    apex -> touchdown with one action; ``info["apex"]`` is the apex in between.
    """

    def __init__(self, params: SLIPPERParams | None = None, speed: float | None = 1.0, *,
                 step_fraction: float = STEP_FRACTION) -> None:
        super().__init__(params, step_fraction=step_fraction)
        if speed is not None:
            if isinstance(speed, bool) or not isinstance(speed, (int, float, np.floating,
                                                                 np.integer)) \
                    or not math.isfinite(speed) or speed <= 0.0:
                raise ValueError(f"speed must be finite and > 0 [m/s] or None, got {speed!r}")
            speed = float(speed)
        self.speed = speed
        self.state_names = (("delta", "phi", "phi_dot") if speed is not None
                            else ("speed", "delta", "phi", "phi_dot"))

    @property
    def conserves_energy(self) -> bool:
        """True on the full section without hip torque. (On the reduced section the speed
        is reset to ``speed`` each stride, which no energy is conserved by.)"""
        return self.speed is None and self.params.hip_mode == "none"

    def _full(self, state: Any) -> np.ndarray:
        s = _vector(state, len(self.state_names), "state", self.state_names)
        if self.speed is not None:
            s = np.array([self.speed, s[0], s[1], s[2]])
        return s

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride touchdown -> touchdown (the next one on ``ground`` [m], relative)."""
        s = self._full(state)
        n = len(self.state_names)
        if math.isfinite(s[0]) and s[0] <= 0.0:
            _vector(action, self._na, "action", self.action_names)
            return Stride(np.full(n, np.nan), FAILURE_CODES[CODE_REVERSED], math.nan,
                          math.nan, {})
        code, out, rec = self._call(1, s, action, ground, record)
        traj = self._trajectory(rec, out, ground, 0.0) if record else None
        new = out[:4].copy() if self.speed is None else out[1:4].copy()
        st = self._stride(out, code, new, traj, n)
        st.info["apex"] = out[_O_APEX:_O_APEX + 4]
        if st.ok:
            st.info["speed"] = float(out[0])
            if self.speed is not None:
                st.info["energy"] = self.energy(new)
        return st

    def energy(self, state: Any) -> float:
        """E - M g l0 sin(beta) [J] at a touchdown: 1/2 M v^2 + 1/2 (I + mu r_c^2)
        phi_dot^2 - g m_b r_c cos(phi), heights counted from the hip's touchdown height.
        The omitted constant depends on beta only, so with hip_mode == "none" and a fixed
        beta this is conserved from stride to stride (reduced section: at ``speed``)."""
        v, _, ph, phd = self._full(state).tolist()
        p = self.params
        M = p.total_mass
        return (0.5 * M * v * v + 0.5 * p.pitch_inertia * phd * phd
                - p.g * p.m_b * p.r_c * math.cos(ph))
