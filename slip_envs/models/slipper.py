"""SLIPPER: the spring-loaded inverted pendulum with a pendulum body (notes §3.2).

Two point masses on a massless spring leg: the frame (hip) mass ``m_f`` at the top of the
leg and the body mass ``m_b`` hanging from the hip on a rigid link of length ``r_c``, at
pendulum angle ``phi``; an optional extra rotational inertia ``I`` turns with the link.
Positions follow the source code (walkerModels, SLIPPER/dynamics): relative to the hip the
body sits at ``-r_c (sin phi, cos phi)``, so ``phi = 0`` hangs the body straight below the
hip and a positive ``phi`` swings it backwards (``phi`` and the leg angle ``theta`` both
grow clockwise). The notes write another offset; this one is the code's (docs/models.md).

Phases:

* **Flight**: the centre of mass (COM) is ballistic, ``phi_dot`` is constant (the leg is
  massless, so the hip torque is zero) and the angular momentum about the COM,
  ``(I + mu r_c^2) phi_dot`` with ``mu = m_f m_b / (m_f + m_b)``, is conserved. The swing
  leg is placed at the touchdown angle ``beta`` (from the ground, foot ahead of the hip)
  at the apex.
* **Touchdown**: the first instant after the apex at which the hip descends through the
  height ``l0 sin(beta)``. The leg is massless, so there is no impact: the point-mass
  velocities are continuous, and the conversions COM <-> point masses conserve linear and
  angular momentum.
* **Stance**: generalized coordinates ``(l, theta, phi)`` about the pinned foot (hip at
  ``(-l cos theta, l sin theta)``), equations derived with sympy from the Lagrangian
  (``tools/derive_slipper.py`` writes ``_slipper_eom.py``), hip torque ``+tau`` on ``phi``
  and ``-tau`` on ``theta``. ``hip_mode``: ``"none"`` (tau = 0, energy conserved),
  ``"constant"`` (tau = ``hip_torque``) or ``"p"``, the source's "pControl" on the pitch
  rate, ``tau = -hip_gain (phi_dot - phi_dot_des)``.
* **Liftoff**: ``l = l0`` while extending.

Accuracy (checked, not assumed; the code is in ``_slipper_kernel``): flight events are
exact (the hip and body heights are a parabola plus a sinusoid, cut into convex and concave
pieces whose minima are known, so every touchdown and body strike is bracketed however fast
the body spins). Stance uses the Gragg–Bulirsch–Stoer extrapolation of order 12 (Hairer,
Nørsett & Wanner, *Solving ODEs I*, §II.9) with the tableau's error estimate: the step is
chosen from every time scale at touchdown (the leg spring's fastest mode
``sqrt((M - (m_b r_c)^2 / (I + m_b r_c^2)) / k)``, which is ``sqrt(m_f / k)``-like for a
light hip mass; the rotation and leg-sweep rates; the body's pendulum about the
accelerating hip; the P law's relaxation and the torque's time scale; a stance shorter than
a step), each step must pass ``STEP_TOL`` (and the error per unit step) or is halved, a
conservative stance must conserve energy to ``ENERGY_TOL`` or is integrated again with
half the step, and where the next flight would amplify liftoff errors (a fast spin) the
stance is integrated again with correspondingly tighter error units. Events in stance are
found inside every step on quintic Hermite interpolants and located with the integrator
itself. A stride that cannot meet this is ``integration_failed`` — never a wrong success.

Measured against an independent scipy reference (tests/reference_slipper.py), over mass
ratios m_f/m_b from 1e-3 to 1e3, touchdown speeds up to 10 sqrt(k/M) l0 and spins up to
~300 sqrt(g/l0): the outcome names agree, the next section state agrees to 1e-9 relative in
the natural units and a conservative stride conserves energy to 1e-11 relative to
max(|E|, M g l0). The limit: when the next flight turns a fast-spinning body by hundreds of
radians the next phi is that many times more sensitive to the liftoff state, and
double-precision round-off of the stance (~1e-13 relative) can reach a few 1e-9 there.

Sections:

* :class:`SLIPPER` — COM apex (``vy_c = 0`` in flight), state ``(y_c, vx_c, phi, phi_dot)``:
  COM apex height above the ground of the last stance [m], forward COM speed [m/s],
  pendulum angle [rad] (wrapped to [-pi, pi)) and rate [rad/s]. Used by the env.
* :class:`SLIPPERTouchdown` — touchdown (hip at ``l0 sin beta``), state ``(delta, phi,
  phi_dot)`` at a held touchdown speed (the source's reduced section) or ``(speed, delta,
  phi, phi_dot)`` with the speed free. ``velocity="hip"`` (the default, the source's):
  ``speed`` and ``delta`` are those of the hip (frame mass) velocity, so the stance starts
  from ``l_dot = -v cos(beta - delta)``, ``l theta_dot = v sin(beta - delta)``;
  ``velocity="com"``: those of the COM velocity.

Action: ``(beta,)``, the touchdown angle from the ground [rad] (a vertical-based angle of
attack is ``pi/2 - beta``); in ``"p"`` mode with ``pitch_rate_action=True`` it is
``(beta, phi_dot_des)``, with the desired pitch rate [rad/s] of the P law for the coming
stance. The model's defaults (``SLIPPERParams()``: passive, 1-D action) differ from
SLIPPER-v0's (the P law with ``pitch_rate_action=True``, 2-D action): for the env's action
use ``SLIPPERParams(hip_mode="p", hip_gain=..., pitch_rate_action=True)``.

Failures (slip_envs.models.base.FAILURES; the first event in time decides, exact ties in
the order fell, reversed, liftoff): ``no_touchdown`` (the hip is below ``l0 sin(beta)`` at
the apex, or a touchdown-section state has the hip rising, so the foot would start below
the ground; or the hip does not approach the foot at touchdown, ``l_dot >= 0``, so the
massless leg cannot load); ``fell`` (the body mass reaches the ground, in flight or stance;
theta leaves (0, pi); or the leg collapses, l <= LEG_COLLAPSE l0); ``reversed`` (the COM's
horizontal velocity <= 0 in stance, the touchdown instant included); ``no_liftoff``
(stance still running at ``STANCE_CAP_PERIODS`` spring periods ``2 pi sqrt(M/k)``;
``t_stance`` is then exactly that cap); ``no_flight`` (COM vertical velocity <= 0 at
liftoff); ``integration_failed`` (the error estimate or the energy check could not be met
within the bounded refinement, or non-finite numbers appeared).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from slip_envs.models import _slipper_kernel as _k
from slip_envs.models._slipper_eom import stance_energy
from slip_envs.models._slipper_kernel import (  # noqa: F401  (re-exported settings)
    ENERGY_TOL,
    LEG_COLLAPSE,
    MAX_RECORD,
    MAX_STANCE_STEPS,
    RESULT_DTYPE,
    STANCE_CAP_PERIODS,
    STEP_FRACTION,
    STEP_TOL,
)
from slip_envs.models.base import (
    FAILURE_CODES,
    StrideBatch,
    Stride,
    Trajectory,
    check_nonnegative,
    check_positive,
    real_array,
    real_scalar,
)

if TYPE_CHECKING:
    from slip_envs.models.hybrid import HybridCycle

# --- the source's configuration (docs/models.md), in its units: body mass, l0, speed ---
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

#: the nominal gait's apex (nominal_state): y_c = NOMINAL_APEX_HEIGHT l0 and vx_c =
#: NOMINAL_APEX_SPEED sqrt(g l0), the env's target (0.55 m, 6.93 m/s) for the defaults
NOMINAL_APEX_HEIGHT = 0.55  #: [-]
NOMINAL_APEX_SPEED = 6.93 / math.sqrt(9.81)  #: [-]
#: a reduced touchdown section's nominal gait starts from the apex gait at this fraction
#: of the held touchdown speed [-]
NOMINAL_SPEED_RATIO = 0.99
NEWTON_TOL = 1e-11  #: nominal_state: scaled residual of the periodic gait [-]
NEWTON_MAX_ITER = 40  #: nominal_state: Newton iterations [-]
NEWTON_FD_STEP = 1e-7  #: nominal_state: relative central-difference step [-]

HIP_MODES = ("none", "constant", "p")
_HIP_CODE = {"none": 0, "constant": 1, "p": 2}
VELOCITIES = ("hip", "com")  #: touchdown-section velocity: the frame mass's or the COM's

#: Trajectory columns of ``record=True`` (after t and phase): hip (x, y), body (x_b,
#: y_b), pendulum angle, COM (x_c, y_c), leg length and angle (NaN in flight).
REC_NAMES = ("x", "y", "x_b", "y_b", "phi", "x_c", "y_c", "l", "theta")

#: float64 slot of each RESULT_DTYPE field (from the dtype itself), for reading a result
#: record with one ``tolist()``
_SLOT = {name: RESULT_DTYPE.fields[name][1] // 8 for name in RESULT_DTYPE.names}
_N_SLOTS = RESULT_DTYPE.itemsize // 8
_S = _SLOT
_F64 = np.dtype(np.float64)  #: the float64 dtype (a singleton: compared with ``is``)
_CODE, _T_STANCE, _T_FLIGHT = _S["code"], _S["t_stance"], _S["t_flight"]
# the slots ``stride`` reads on every call, resolved once (dict lookups by name cost
# ~0.4 µs per stride)
_STRIDE_LENGTH, _ENERGY, _HIP_WORK = _S["stride_length"], _S["energy"], _S["hip_work"]
_TD_SPEED, _TD_DELTA, _FOOT_X, _STEPS = (_S["touchdown_speed"], _S["touchdown_delta"],
                                        _S["foot_x"], _S["steps"])
_TD_STATE = slice(_S["touchdown_state"], _S["touchdown_state"] + 6)
_LO_STATE = slice(_S["liftoff_state"], _S["liftoff_state"] + 6)
_STATE4 = slice(_S["state"], _S["state"] + 4)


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
    """Parameters of SLIPPER, SI units (notes §3.2;
    docs/models.md, "Parameters (`SLIPPERParams`)").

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
        m_f, m_b, r_c, I = (float(self.m_f), float(self.m_b), float(self.r_c),
                            float(self.I))
        if I + m_b * r_c * r_c <= 0.0:
            raise ValueError("SLIPPERParams: r_c and I cannot both be 0 (the pendulum would "
                             f"have no inertia), got r_c={self.r_c!r}, I={self.I!r}")
        # products the kernel forms must stay finite and positive (no overflow/underflow)
        derived = {"m_f + m_b": m_f + m_b, "I + m_b r_c^2": I + m_b * r_c * r_c,
                   "m_b r_c": m_b * r_c if r_c > 0.0 else 1.0,
                   "k / (m_f + m_b)": float(self.k) / (m_f + m_b),
                   "g l0": float(self.g) * float(self.l0),
                   "g / l0": float(self.g) / float(self.l0),
                   "k l0^2": float(self.k) * float(self.l0) * float(self.l0),
                   "hip_gain": float(self.hip_gain) + 1.0}
        for what, value in derived.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SLIPPERParams out of range: {what} = {value!r} (from "
                                 f"m_f={self.m_f!r}, m_b={self.m_b!r}, r_c={self.r_c!r}, "
                                 f"I={self.I!r}, k={self.k!r}, l0={self.l0!r}, g={self.g!r}); "
                                 "the parameters must keep these finite and > 0")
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
        return self.I + self.reduced_mass * self.r_c * self.r_c

    @classmethod
    def source(cls, k_tilde: float = SOURCE_K_TILDE, g_tilde: float = SOURCE_G_TILDE,
               hip_mode: str = "none", hip_gain_tilde: float = SOURCE_P_GAIN_TILDE,
               m_b: float = 1.0, l0: float = 1.0, speed: float = 1.0,
               **overrides: Any) -> SLIPPERParams:
        """The source's configuration (docs/models.md, "Parameters (`SLIPPERParams`)") in SI units.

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
# A small Newton solver for nominal_state (models must not import slip_envs.analysis)
# ------------------------------------------------------------------------------------
def _newton(fun: Any, z0: np.ndarray, what: str) -> np.ndarray:
    """z with fun(z) = 0 (max |fun| <= NEWTON_TOL max(1, |z|)) by damped Newton with a
    central-difference Jacobian, or ValueError naming ``what``."""
    z = np.array(z0, dtype=np.float64)

    def res(v: np.ndarray) -> np.ndarray:
        r = fun(v)
        return r if np.isfinite(r).all() else np.full(len(z), np.inf)

    r = res(z)
    for _ in range(NEWTON_MAX_ITER):
        if np.max(np.abs(r)) <= NEWTON_TOL * max(1.0, float(np.max(np.abs(z)))):
            return z
        J = np.empty((len(r), len(z)))
        for j in range(len(z)):
            h = NEWTON_FD_STEP * max(1.0, abs(z[j]))
            e = np.zeros(len(z))
            e[j] = h
            J[:, j] = (res(z + e) - res(z - e)) / (2.0 * h)
        if not np.isfinite(J).all():
            break
        dz = np.linalg.lstsq(J, -r, rcond=None)[0]
        lam = 1.0
        while lam > 1e-4:
            r_new = res(z + lam * dz)
            if np.max(np.abs(r_new)) < np.max(np.abs(r)):
                break
            lam *= 0.5
        else:
            break
        z = z + lam * dz
        r = r_new
    raise ValueError(f"nominal_state: no periodic gait found for {what}")


def _angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------------------------
# Front ends
# ------------------------------------------------------------------------------------
def _vec(flat: np.ndarray, name: str, n: int) -> np.ndarray:
    """The subarray field ``name`` (length n) of a result record's float64 view."""
    i = _SLOT[name]
    return flat[i:i + n]


class _SLIPPERBase:
    """Shared parts of the two sections: parameters, the kernel call, conversions."""

    state_names: tuple[str, ...] = ()
    _section: int = _k.SECTION_APEX
    _held_speed: float = -1.0

    def __init__(self, params: SLIPPERParams | None = None, *,
                 step_fraction: float = STEP_FRACTION) -> None:
        params = SLIPPERParams() if params is None else params
        if not isinstance(params, SLIPPERParams):
            raise ValueError(f"params must be a SLIPPERParams, got {type(params).__name__}")
        frac = real_scalar(step_fraction, "step_fraction")
        if not 0.0 < frac <= 1.0:
            raise ValueError(f"step_fraction must be in (0, 1], got {step_fraction!r}")
        self.params = params
        self.step_fraction = frac
        self.action_names: tuple[str, ...] = (("beta", "phi_dot_des") if params.pitch_rate_action
                                              else ("beta",))
        self._na = len(self.action_names)
        self._empty_rec = np.empty((0, _k.N_REC))
        self._build()

    def _set_config(self, cfg: Any) -> None:
        """The kernel configuration (a ``_slipper_kernel.Config``), in both forms the
        kernels take."""
        self._cfg = tuple(cfg)  # a plain tuple: numba dispatches it much faster
        self._cfg_array = np.array(self._cfg, dtype=np.float64)  # (stride_plain)

    def _build(self) -> None:
        p = self.params
        cfg = _k.Config(float(p.m_f), float(p.m_b), float(p.r_c), float(p.I), float(p.k),
                        float(p.l0), float(p.g), _HIP_CODE[p.hip_mode], float(p.hip_gain),
                        float(p.hip_torque), float(p.phi_dot_des),
                        1 if p.pitch_rate_action else 0, self.step_fraction, self._section,
                        float(self._held_speed), STEP_TOL)
        self._set_config(cfg)
        self._p = (float(p.m_f), float(p.m_b), float(p.r_c), float(p.I), float(p.k),
                   float(p.l0), float(p.g))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    # ---- input checks ----------------------------------------------------------------
    def _action(self, action: Any) -> np.ndarray:
        if type(action) is np.ndarray and action.dtype is _F64 and action.shape == (self._na,):
            return action  # the hot path; finiteness is checked in the kernel
        try:
            return real_array(action, f"action ({', '.join(self.action_names)})", (self._na,))
        except ValueError as exc:
            arr = np.asarray(action) if isinstance(action, (list, tuple, np.ndarray)) else None
            if self._na == 1 and arr is not None and arr.shape == (2,):
                raise ValueError(
                    f"{exc}. This model's action is (beta,) only; the 2-D action (beta, "
                    "phi_dot_des) of SLIPPER-v0 needs the P law with the desired pitch rate "
                    "as an action: SLIPPERParams(hip_mode='p', hip_gain=..., "
                    "pitch_rate_action=True)") from None
            raise

    def _state(self, state: Any, n: int) -> np.ndarray:
        if type(state) is np.ndarray and state.dtype is _F64 and state.shape == (n,):
            return state
        return real_array(state, f"state ({', '.join(self.state_names)})", (n,))

    @staticmethod
    def _ground(ground: Any) -> float:
        if type(ground) is float:
            return ground  # finiteness is checked in the kernel
        return real_scalar(ground, "ground")

    def _raise_bad(self, code: int, s: np.ndarray, a: np.ndarray, ground: float) -> None:
        if code == _k.BAD_STATE:
            given = s.tolist()[-len(self.state_names):]  # without a held section speed
            raise ValueError(f"state ({', '.join(self.state_names)}) must be finite, "
                             f"got {given}")
        if code == _k.BAD_ACTION:
            raise ValueError(f"action ({', '.join(self.action_names)}) must be finite, "
                             f"got {a.tolist()}")
        if code == _k.BAD_GROUND:
            raise ValueError(f"ground must be a finite height [m], got {ground!r}")
        if code == _k.BAD_SPEED:
            raise ValueError(f"speed (the touchdown speed [m/s]) must be >= 0, got {s[0]!r}")
        raise ValueError("beta (the touchdown angle from the ground) must be in (0, pi) rad, "
                         f"got {a[0]!r}")

    # ---- the kernel call ---------------------------------------------------------------
    def _run(self, s4: np.ndarray, a: np.ndarray, ground: float,
             record: bool) -> tuple[np.ndarray, list[float], np.ndarray]:
        """The kernel on one stride: (the result record's float64 view, its values as a
        list, the record buffer's rows)."""
        flat = np.empty(_N_SLOTS)
        if record:
            rec = np.empty((MAX_RECORD, _k.N_REC))
            _k.stride_one(self._cfg, s4, a, ground, flat, rec, True)
        else:
            rec = self._empty_rec
            _k.stride_plain(self._cfg_array, s4, a, ground, flat)
        vals = flat.tolist()
        if vals[_CODE] < 0.0:
            self._raise_bad(int(vals[_CODE]), s4, a, ground)
        return flat, vals, rec[:int(vals[_SLOT["n_record"]])] if record else rec

    def _stride(self, flat: np.ndarray, vals: list[float], new: np.ndarray,
                traj: Trajectory | None) -> Stride:
        info = {"stride_length": vals[_STRIDE_LENGTH], "energy": vals[_ENERGY],
                "hip_work": vals[_HIP_WORK], "touchdown_speed": vals[_TD_SPEED],
                "touchdown_delta": vals[_TD_DELTA], "foot_x": vals[_FOOT_X],
                "touchdown_state": flat[_TD_STATE], "liftoff_state": flat[_LO_STATE],
                "steps": int(vals[_STEPS])}
        code = vals[_CODE]
        if code != 0.0:
            return Stride(np.full(len(self.state_names), math.nan), FAILURE_CODES[int(code)],
                          vals[_T_STANCE], math.nan, info, traj)
        return Stride(new, None, vals[_T_STANCE], vals[_T_FLIGHT], info, traj)

    def _trajectory(self, rec: np.ndarray, vals: list[float], ground: float) -> Trajectory:
        t_td = vals[_SLOT["t_touchdown"]]
        t_st = vals[_SLOT["t_stance"]]
        events = {"touchdown": t_td}
        if math.isfinite(t_st) and math.isfinite(vals[_SLOT["liftoff_state"]]):
            events["liftoff"] = t_td + t_st
        traj = Trajectory(t=rec[:, 0].copy(), q=rec[:, 2:].copy(), names=REC_NAMES,
                          phase=rec[:, 1].copy(), foot=(vals[_SLOT["foot_x"]], float(ground)),
                          events=events)
        traj.ground = float(ground)  # the stance ground in the trajectory's frame [m]
        return traj

    def _batch(self, states: Any, actions: Any, grounds: Any, n: int) -> np.ndarray:
        """Check a batch (whole-batch ValueError naming the row) and run it."""
        S = real_array(states, "states", (-1, n), self.state_names)
        N = S.shape[0]
        try:
            A = real_array(actions, "actions", (N, self._na), self.action_names)
        except ValueError as exc:
            arr = np.asarray(actions) if isinstance(actions, (list, tuple, np.ndarray)) else None
            if self._na == 1 and arr is not None and arr.ndim == 2 and arr.shape[1] == 2:
                raise ValueError(f"{exc}; the 2-D action (beta, phi_dot_des) needs "
                                 "SLIPPERParams(hip_mode='p', pitch_rate_action=True)") from None
            raise
        if grounds is None:
            G = np.zeros(N)
        else:
            try:
                G = real_array(grounds, "grounds", (N,))
            except ValueError:
                arr = np.asarray(grounds) if isinstance(grounds, np.ndarray) else None
                if arr is not None and arr.dtype.kind in "iuf" and arr.shape == (N,):
                    i = int(np.flatnonzero(~np.isfinite(arr))[0])
                    raise ValueError(f"grounds must be finite: row {i} is {arr[i]!r}") from None
                raise
        bad = np.flatnonzero(~((A[:, 0] > 0.0) & (A[:, 0] < math.pi)))
        if bad.size:
            i = int(bad[0])
            raise ValueError("actions: beta (the touchdown angle from the ground) must be in "
                             f"(0, pi) rad: row {i} is {A[i].tolist()}")
        return S, A, G

    def _batch_run(self, S4: np.ndarray, A: np.ndarray, G: np.ndarray) -> np.ndarray:
        out = np.empty(S4.shape[0], RESULT_DTYPE)
        _k.stride_batch(self._cfg, np.ascontiguousarray(S4), np.ascontiguousarray(A),
                        np.ascontiguousarray(G), out)
        return out

    @staticmethod
    def _batch_info(out: np.ndarray) -> dict[str, np.ndarray]:
        return {name: out[name].copy() for name in (
            "stride_length", "energy", "hip_work", "touchdown_speed", "touchdown_delta",
            "foot_x", "touchdown_state", "liftoff_state", "touchdown_com", "liftoff_com")} | {
            "steps": out["steps"].astype(np.int64)}

    # ---- conversions and energy (SI) -----------------------------------------------
    def com_to_masses(self, com: Any, phi: float, phi_dot: float) -> np.ndarray:
        """COM (x, y, vx, vy) and (phi, phi_dot) -> rows hip, body of (x, y, vx, vy).

        Hip = COM + (m_b r_c / M)(sin phi, cos phi); body = COM - (m_f r_c / M)(sin phi,
        cos phi); velocities by differentiation. The total momentum is M v_COM and the
        angular momentum about the COM is (I + mu r_c^2) phi_dot, by construction.
        """
        x, y, vx, vy = real_array(com, "com", (4,), ("x", "y", "vx", "vy")).tolist()
        phi = real_scalar(phi, "phi")
        phi_dot = real_scalar(phi_dot, "phi_dot")
        p = self.params
        rf = p.m_b * p.r_c / p.total_mass
        rb = p.m_f * p.r_c / p.total_mass
        s, c = math.sin(phi), math.cos(phi)
        return np.array([[x + rf * s, y + rf * c, vx + rf * phi_dot * c, vy - rf * phi_dot * s],
                         [x - rb * s, y - rb * c, vx - rb * phi_dot * c, vy + rb * phi_dot * s]])

    def masses_to_com(self, hip: Any, body: Any) -> tuple[np.ndarray, float, float]:
        """Hip and body (x, y, vx, vy) -> (COM (x, y, vx, vy), phi, phi_dot). Needs r_c > 0."""
        hf = real_array(hip, "hip", (4,), ("x", "y", "vx", "vy"))
        hb = real_array(body, "body", (4,), ("x", "y", "vx", "vy"))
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
        y = real_array(gen, "stance state", (6,),
                       ("l", "theta", "phi", "l_dot", "theta_dot", "phi_dot"))
        return float(stance_energy(*y.tolist(), *self._p))


class SLIPPER(_SLIPPERBase):
    """SLIPPER on the COM apex section (see the module docstring; docs/models.md).

    State ``(y_c, vx_c, phi, phi_dot)``: COM apex height above the last stance's ground
    [m], forward COM speed [m/s], pendulum angle [rad] (phi = 0: body below the hip;
    wrapped to [-pi, pi)) and rate [rad/s]. Action ``(beta,)`` [rad] from the ground, or
    ``(beta, phi_dot_des)`` [rad, rad/s] with ``params.pitch_rate_action`` in "p" mode.

    The defaults differ from SLIPPER-v0's: ``SLIPPER()`` is the passive runner
    (hip_mode "none") with the 1-D action ``(beta,)``; the env uses the source's P law with
    the desired pitch rate as a second action, ``SLIPPERParams(hip_mode="p",
    hip_gain=..., pitch_rate_action=True)``.

    ``stride(state, action, ground=h)`` lands on ground ``h`` [m] relative to the last one;
    the new apex height is measured from the new ground. ``Stride.info`` holds the stride
    length [m] (COM, apex to apex), the energy [J] of the new state, the hip work [J] (the
    stance work of the hip torque; 0 if no stance began; up to the failure event on a
    failed stance), the touchdown COM speed [m/s] and angle [rad], the stance states (l,
    theta, phi, rates) at touchdown and liftoff, the COM (x, y, vx, vy) there, the foot's x
    [m] and the integrator ``steps``. ``record=True`` adds a Trajectory with columns
    :data:`REC_NAMES` (hip "x", "y"; body "x_b", "y_b"; "phi"; COM "x_c", "y_c"; "l",
    "theta"), the foot and the event times.
    """

    state_names: tuple[str, ...] = ("y_c", "vx_c", "phi", "phi_dot")

    @property
    def conserves_energy(self) -> bool:
        """True only without hip torque (hip_mode == "none")."""
        return self.params.hip_mode == "none"

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride apex -> apex. Failures come back as data (``Stride.failure``)."""
        # the hot path inline (float64 arrays of the right shapes, a float ground: their
        # finiteness is checked in the kernel); anything else through the full checks
        s = state if (type(state) is np.ndarray and state.dtype is _F64
                      and state.shape == (4,)) else self._state(state, 4)
        a = action if (type(action) is np.ndarray and action.dtype is _F64
                       and action.shape == (self._na,)) else self._action(action)
        gr = ground if type(ground) is float else self._ground(ground)
        flat, vals, rec = self._run(s, a, gr, record)
        traj = self._trajectory(rec, vals, gr) if record else None
        return self._stride(flat, vals, flat[_STATE4], traj)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled, parallel call (numba ``prange``).

        ``states`` (N, 4), ``actions`` (N, m), ``grounds`` (N,) or None (flat). Each row is
        bit-identical to ``stride`` on the same inputs. Bad input (a non-finite entry, a
        wrong shape, bool/str/complex dtype, beta outside (0, pi)) raises ValueError for
        the whole batch, naming the first bad row. ``info`` holds (N,) arrays
        ``stride_length``, ``energy``, ``hip_work``, ``touchdown_speed``,
        ``touchdown_delta``, ``foot_x``, ``steps`` and (N, 6) ``touchdown_state``,
        ``liftoff_state``, (N, 4) ``touchdown_com``, ``liftoff_com``, as in ``stride``.
        """
        S, A, G = self._batch(states, actions, grounds, 4)
        out = self._batch_run(S, A, G)
        return StrideBatch(out["state"].copy(), out["code"].astype(np.int64),
                           out["t_stance"].copy(), out["t_flight"].copy(),
                           self._batch_info(out))

    def hybrid_phases(self, ground: float = 0.0) -> "HybridCycle":
        """The apex stride as hybrid phases (fall, stance, rise) for multiple shooting and
        collocation (``slip_envs.models.hybrid``; ``_slipper_phases`` describes them);
        ``ground`` [m] as in :meth:`stride`."""
        from slip_envs.models._slipper_phases import apex_cycle

        return apex_cycle(self, real_scalar(ground, "ground"))

    def energy(self, state: Any) -> float:
        """E = 1/2 M vx_c^2 + M g y_c + 1/2 (I + mu r_c^2) phi_dot^2 [J] at an apex, from
        the state's ground."""
        y, vx, _, phd = real_array(state, "state", (4,), self.state_names).tolist()
        p = self.params
        M = p.total_mass
        return 0.5 * M * vx * vx + M * p.g * y + 0.5 * p.pitch_inertia * phd * phd

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(y_c, vx_c, phi, phi_dot) = (M g, M vx_c, 0, (I + mu r_c^2) phi_dot)."""
        _, vx, _, phd = real_array(state, "state", (4,), self.state_names).tolist()
        p = self.params
        M = p.total_mass
        return np.array([M * p.g, M * vx, 0.0, p.pitch_inertia * phd])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with coordinate ``index`` (0 y_c, 1 vx_c, 3 phi_dot; phi does not
        enter the energy) changed so that energy(result) = ``energy`` [J]; a speed keeps
        its sign. ValueError if no real value gives the energy."""
        x = real_array(state, "state", (4,), self.state_names).copy()
        E = real_scalar(energy, "energy")
        p = self.params
        M = p.total_mass
        if index == 0:
            x[0] = (E - 0.5 * M * x[1] ** 2 - 0.5 * p.pitch_inertia * x[3] ** 2) / (M * p.g)
            return x
        if index in (1, 3):
            other = x.copy()
            other[index] = 0.0
            rest = E - self.energy(other)
            coef = 0.5 * (M if index == 1 else p.pitch_inertia)
            if rest < 0.0:
                raise ValueError(f"with_energy: energy {E!r} J is below what the other "
                                 f"coordinates of {x.tolist()} hold")
            x[index] = math.copysign(math.sqrt(rest / coef), x[index])
            return x
        raise ValueError(f"with_energy: index must be 0 (y_c), 1 (vx_c) or 3 (phi_dot), "
                         f"got {index!r} (phi does not enter the apex energy)")

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """A periodic gait of this model's parameters: (apex state, action).

        The gait through the apex y_c = NOMINAL_APEX_HEIGHT l0 (0.55 l0) at the forward
        speed NOMINAL_APEX_SPEED sqrt(g l0) (the env's target 6.93 m/s for g = 9.81 m/s^2,
        l0 = 1 m), solved by Newton from beta = 66 deg, phi = phi_dot = 0: passive, the
        touchdown angle and (phi, phi_dot) are solved (the speed returns by energy); with
        the P law and the rate action, beta and phi_dot_des; otherwise beta and the speed.
        For the defaults (SLIPPERParams()): apex (0.55 m, 6.93 m/s, phi ~ 0, phi_dot
        0.233 rad/s), beta = 66.35 deg. Cached; ValueError if no gait is found near the
        start."""
        cached = getattr(self, "_nominal", None)
        if cached is None:
            p = self.params
            cached = self._nominal = self._apex_gait(
                NOMINAL_APEX_SPEED * math.sqrt(p.g * p.l0))
        return cached[0].copy(), cached[1].copy()

    def _apex_gait(self, vx_star: float) -> tuple[np.ndarray, np.ndarray]:
        """The periodic gait through the apex (NOMINAL_APEX_HEIGHT l0, vx_star)."""
        p = self.params
        y_star = NOMINAL_APEX_HEIGHT * p.l0
        mode = "none" if p.hip_mode == "none" else (
            "rate" if p.pitch_rate_action else "speed")

        def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if mode == "none":
                return np.array([y_star, vx_star, z[1], z[2]]), np.array([z[0]])
            if mode == "rate":
                return np.array([y_star, vx_star, z[2], z[3]]), np.array([z[0], z[1]])
            return np.array([y_star, z[1], z[2], z[3]]), np.array([z[0]])

        def residual(z: np.ndarray) -> np.ndarray:
            x, u = unpack(z)
            if not 0.0 < u[0] < math.pi:
                return np.full(len(z), np.inf)
            s = self.stride(x, u)
            if not s.ok:
                return np.full(len(z), np.inf)
            r = s.state - x
            r[2] = _angle_diff(s.state[2], x[2])
            return r[[0, 2, 3]] if mode == "none" else r

        z0 = {"none": [SOURCE_BETA, 0.0, 0.0], "rate": [SOURCE_BETA, 0.0, 0.0, 0.0],
              "speed": [SOURCE_BETA, vx_star, 0.0, 0.0]}[mode]
        z = _newton(residual, np.array(z0), f"{p!r} through the apex ({y_star!r} m, "
                                             f"{vx_star!r} m/s)")
        return unpack(z)

    def hip_height(self, state: Any) -> float:
        """Hip height [m] at the apex: y_c + (m_b r_c / M) cos(phi)."""
        y, _, ph, _ = real_array(state, "state", (4,), self.state_names).tolist()
        p = self.params
        return y + p.m_b * p.r_c / p.total_mass * math.cos(ph)


class SLIPPERTouchdown(_SLIPPERBase):
    """SLIPPER on the touchdown section, as in the source.

    ``SLIPPERTouchdown(params, speed=v, velocity="hip")``: state ``(delta, phi, phi_dot)``
    with the touchdown speed held at ``v`` [m/s] — the source's reduced section: the next
    touchdown's speed is reported in ``info["speed"]`` but not fed back.
    ``SLIPPERTouchdown(params, speed=None)``: the full section, state ``(speed, delta,
    phi, phi_dot)``, speed free.

    ``velocity`` says whose velocity ``speed`` and ``delta`` [rad, below the horizontal]
    describe: ``"hip"`` (the default) the frame mass m_f's, as in the source code
    (walkerModels, SLIPPER/oneStepSimulationSLIPPER.m), whose stance then starts from
    l_dot = -v cos(beta - delta), l theta_dot = v sin(beta - delta); ``"com"`` the centre of
    mass's. The touchdown is the hip at l0 sin(beta) above the ground, descending; ``phi``,
    ``phi_dot`` are the pendulum angle [rad] and rate [rad/s]. A stride runs touchdown ->
    stance -> liftoff -> apex -> touchdown with one action; ``info["apex"]`` is the apex in
    between (y_c, vx_c, phi, phi_dot) and ``info["touchdown_speed"]``/``"touchdown_delta"``
    the COM's speed and angle at the starting touchdown (whatever ``velocity``).
    """

    def __init__(self, params: SLIPPERParams | None = None, speed: float | None = 1.0, *,
                 velocity: str = "hip", step_fraction: float = STEP_FRACTION) -> None:
        if velocity not in VELOCITIES:
            raise ValueError(f"velocity must be one of {VELOCITIES} (whose velocity the "
                             f"section's speed and delta are), got {velocity!r}")
        if speed is not None:
            speed = real_scalar(speed, "speed")
            if speed <= 0.0:
                raise ValueError(f"speed must be finite and > 0 [m/s] or None, got {speed!r}")
        self.speed = speed
        self.velocity = velocity
        self._section = (_k.SECTION_TOUCHDOWN_HIP if velocity == "hip"
                         else _k.SECTION_TOUCHDOWN_COM)
        self._held_speed = -1.0 if speed is None else speed
        self.state_names = (("delta", "phi", "phi_dot") if speed is not None
                            else ("speed", "delta", "phi", "phi_dot"))
        super().__init__(params, step_fraction=step_fraction)

    def __repr__(self) -> str:
        return (f"SLIPPERTouchdown({self.params!r}, speed={self.speed!r}, "
                f"velocity={self.velocity!r})")

    @property
    def conserves_energy(self) -> bool:
        """True on the full section without hip torque. (On the reduced section the speed
        is reset to ``speed`` each stride, which no energy is conserved by.)"""
        return self.speed is None and self.params.hip_mode == "none"

    def _full(self, state: Any) -> np.ndarray:
        n = len(self.state_names)
        s = self._state(state, n)
        if self.speed is not None:
            s = np.array([self.speed, s[0], s[1], s[2]])
        return s

    def hybrid_phases(self, ground: float = 0.0) -> "HybridCycle":
        """The touchdown stride as hybrid phases (stance, flight) for multiple shooting
        and collocation (``slip_envs.models.hybrid``, ``_slipper_phases``); flat ground only
        (ValueError otherwise)."""
        from slip_envs.models._slipper_phases import touchdown_cycle

        if real_scalar(ground, "ground") != 0.0:
            raise ValueError(f"SLIPPERTouchdown.hybrid_phases: flat ground only (the "
                             f"section's touchdown height is l0 sin(beta) above the stance "
                             f"ground), got ground={ground!r}")
        return touchdown_cycle(self)

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride touchdown -> touchdown (the next one on ``ground`` [m], relative)."""
        s = self._full(state)
        a = self._action(action)
        gr = self._ground(ground)
        flat, vals, rec = self._run(s, a, gr, record)
        traj = self._trajectory(rec, vals, gr) if record else None
        new = _vec(flat, "state", 4)
        st = self._stride(flat, vals, new if self.speed is None else new[1:], traj)
        st.info["apex"] = _vec(flat, "apex", 4)
        st.info["speed"] = vals[_SLOT["state"]] if st.ok else math.nan
        return st

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled, parallel call (numba ``prange``); each row is
        bit-identical to ``stride``. ``states`` (N, 3) on the reduced section, (N, 4) on
        the full one; bad input raises ValueError for the whole batch naming the row.
        ``info`` as for :meth:`SLIPPER.stride_batch`, plus ``speed`` (N,), the next
        touchdown speed, and ``apex`` (N, 4)."""
        n = len(self.state_names)
        S, A, G = self._batch(states, actions, grounds, n)
        if self.speed is not None:
            S = np.column_stack([np.full(S.shape[0], self.speed), S])
        neg = np.flatnonzero(S[:, 0] < 0.0)
        if neg.size:
            i = int(neg[0])
            raise ValueError(f"states: speed must be >= 0 [m/s]: row {i} is {S[i].tolist()}")
        out = self._batch_run(S, A, G)
        state = out["state"].copy() if self.speed is None else out["state"][:, 1:].copy()
        info = self._batch_info(out)
        info["speed"] = out["state"][:, 0].copy()
        info["apex"] = out["apex"].copy()
        return StrideBatch(state, out["code"].astype(np.int64), out["t_stance"].copy(),
                           out["t_flight"].copy(), info)

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """A periodic gait on this section: (state, action).

        The full section: the apex gait of :meth:`SLIPPER.nominal_state` seen at its
        touchdown (exactly that gait). The reduced section: the fixed point at the held
        speed (with the P law's rate action, (delta, phi, phi_dot) and phi_dot_des solved
        so that the next touchdown speed is the held one too), by Newton from the apex gait
        at NOMINAL_SPEED_RATIO times the held speed seen at its touchdown. Cached;
        ValueError if none is found."""
        cached = getattr(self, "_nominal", None)
        if cached is not None:
            return cached[0].copy(), cached[1].copy()
        p = self.params
        apex = SLIPPER(p, step_fraction=self.step_fraction)
        try:
            x_a, u = (apex.nominal_state() if self.speed is None
                      else apex._apex_gait(NOMINAL_SPEED_RATIO * self.speed))
        except ValueError as exc:
            raise ValueError(f"{exc}; the reduced section holds the touchdown speed at "
                             f"{self.speed!r} m/s: hold it near the runner's own (e.g. "
                             "SLIPPERParams() runs at ~7 m/s; SLIPPERParams.source() at 1) "
                             "or use speed=None") from None
        s = apex.stride(x_a, u)
        td = s.info["touchdown_state"]
        ph, phd = float(td[2]), float(td[5])
        v, de = s.info["touchdown_speed"], s.info["touchdown_delta"]
        if self.velocity == "hip":
            rho = p.m_b * p.r_c / p.total_mass
            vx = v * math.cos(de) + rho * phd * math.cos(ph)
            vy = -v * math.sin(de) - rho * phd * math.sin(ph)
            v, de = math.hypot(vx, vy), math.atan2(-vy, vx)
        x_full = np.array([v, de, _angle_diff(ph, 0.0), phd])
        if self.speed is None:
            self._nominal = (x_full, u)
            return x_full.copy(), u.copy()
        rate = p.pitch_rate_action

        def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return z[:3], (np.array([u[0], z[3]]) if rate else u)

        def residual(z: np.ndarray) -> np.ndarray:
            x, a = unpack(z)
            st = self.stride(x, a)
            if not st.ok:
                return np.full(len(z), np.inf)
            r = st.state - x
            r[0] = _angle_diff(st.state[0], x[0])
            r[1] = _angle_diff(st.state[1], x[1])
            return np.append(r, st.info["speed"] - self.speed) if rate else r

        z0 = np.append(x_full[1:], u[1]) if rate else x_full[1:]
        z = _newton(residual, z0, f"{p!r} at speed {self.speed!r}")
        x, a = unpack(z)
        self._nominal = (x, a)
        return x.copy(), a.copy()

    def energy(self, state: Any) -> float:
        """E - M g l0 sin(beta) [J] at a touchdown: 1/2 M |v_c|^2 + 1/2 (I + mu r_c^2)
        phi_dot^2 - g m_b r_c cos(phi), heights counted from the hip's touchdown height,
        v_c the COM velocity (from the hip's with ``velocity="hip"``). The omitted
        constant depends on beta only, so with hip_mode == "none" and a fixed beta this is
        conserved from stride to stride (reduced section: at ``speed``)."""
        v, de, ph, phd = self._checked_full(state)
        d = _k.derived(_k.Config(*self._cfg))
        return float(_k.touchdown_energy(d, self.params.g, self.velocity == "hip", v, de, ph,
                                         phd))

    def _checked_full(self, state: Any) -> list[float]:
        s = real_array(state, "state", (len(self.state_names),), self.state_names)
        if self.speed is not None:
            return [self.speed, *s.tolist()]
        return s.tolist()

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(state) [J per unit] of :meth:`energy` (the section's coordinates)."""
        v, de, ph, phd = self._checked_full(state)
        p = self.params
        M = p.total_mass
        rho = p.m_b * p.r_c / M
        J = p.pitch_inertia
        if self.velocity == "hip":
            c = math.cos(de - ph)
            s = math.sin(de - ph)
            grad = [M * (v - rho * phd * c), M * rho * phd * v * s,
                    -M * rho * phd * v * s + M * p.g * rho * math.sin(ph),
                    M * (rho * rho * phd - rho * v * c) + J * phd]
        else:
            grad = [M * v, 0.0, M * p.g * rho * math.sin(ph), J * phd]
        return np.array(grad if self.speed is None else grad[1:])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with coordinate ``index`` (the speed on the full section, or phi_dot)
        changed so that energy(result) = ``energy`` [J]; phi_dot keeps its sign, the speed
        stays >= 0. ValueError if no real value gives it (or for the angles)."""
        x = real_array(state, "state", (len(self.state_names),), self.state_names).copy()
        E = real_scalar(energy, "energy")
        names = self.state_names
        if not (isinstance(index, (int, np.integer)) and 0 <= index < len(names)
                and names[index] in ("speed", "phi_dot")):
            raise ValueError(f"with_energy: index must name 'speed' or 'phi_dot' in {names}, "
                             f"got {index!r}")
        # energy is quadratic in the coordinate: E(q) = a q^2 + b q + c
        x0, x1, xm = x.copy(), x.copy(), x.copy()
        x0[index], x1[index], xm[index] = 0.0, 1.0, -1.0
        c = self.energy(x0) - E
        a = 0.5 * (self.energy(x1) + self.energy(xm)) - self.energy(x0)
        b = 0.5 * (self.energy(x1) - self.energy(xm))
        disc = b * b - 4.0 * a * c
        if not (a > 0.0 and disc >= 0.0):
            raise ValueError(f"with_energy: no real {names[index]} gives {E!r} J with the "
                             f"other coordinates of {x.tolist()}")
        roots = ((-b + math.sqrt(disc)) / (2.0 * a), (-b - math.sqrt(disc)) / (2.0 * a))
        if names[index] == "speed":
            q = max(roots)
            if q < 0.0:
                raise ValueError(f"with_energy: no speed >= 0 gives {E!r} J")
        else:
            q = roots[0] if x[index] >= 0.0 else roots[1]
        x[index] = q
        return x
