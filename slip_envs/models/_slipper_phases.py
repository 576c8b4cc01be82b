"""SLIPPER's stride as hybrid phases (``slip_envs.models.hybrid``), for multiple shooting
and collocation (``SLIPPER.hybrid_phases``, ``SLIPPERTouchdown.hybrid_phases``).

Coordinates (docs/models.md): in flight the COM (y_c, vx_c, vy_c) moves ballistically and
the pendulum turns at a constant rate, phi(t) = phi + phi_dot t (no torque acts in flight,
and the pitch inertia about the COM is constant); the hip is at the COM plus
rho_f (sin phi, cos phi), rho_f = m_b r_c / M. In stance the state is
(l, theta, phi, l_dot, theta_dot, phi_dot) relative to the pinned foot (hip at
(-l cos theta, l sin theta)), under the Lagrange equations of notes §3.2 with the hip
torque tau = c0 - kp phi_dot of the hip mode (the P law: c0 = kp phi_dot_des).

Phases of the apex section (state (y_c, vx_c, phi, phi_dot), action beta or
(beta, phi_dot_des)):

1. **fall**, state (y_c, vx_c, vy_c, phi, phi_dot), y_c above the last stance's ground:
   exact flight from the apex (vy_c = 0) until the hip comes down to the touchdown height,
   guard y_c + rho_f cos(phi) - (ground + l0 sin beta) = 0 falling. Transition: the stance
   start (l0, beta, phi, l_dot, theta_dot, phi_dot), the leg rates from the hip velocity
   (vx_h, vy_h): l_dot = -vx_h cos(beta) + vy_h sin(beta), l0 theta_dot = vx_h sin(beta) +
   vy_h cos(beta).
2. **stance**: the model's compiled GBS step (``_slipper_eom.stance_step``) on equal steps
   over the segment, with the tableau's error estimate checked (the step count doubles
   until every step passes the kernel's tolerance); its derivatives by central
   differences at that same step count (so they are differences of one smooth map).
   Guard l - l0 = 0 rising (liftoff). Transition: the COM flight state, heights above
   the new ground.
3. **rise**: exact flight to the apex, guard vy_c = 0 falling. Transition: the section
   state (y_c, vx_c, phi, phi_dot).

The touchdown section (state (speed, delta, phi, phi_dot), or (delta, phi, phi_dot) at a
held speed; ``velocity`` "hip" or "com" says whose velocity speed and delta describe)
starts in stance at (l0, beta, phi, l_dot, theta_dot, phi_dot); after liftoff one flight
phase runs to the touchdown height (guard y_c + rho_f cos(phi) - l0 sin(beta) = 0
falling) and the section state is the speed and angle atan2(-v_y, v_x) of the section's
velocity there. Flat ground only.

The pendulum angle is not wrapped here (the model's section state is, to [-pi, pi)): a
gait found by these phases is compared with the model's stride, which is the same for
gaits whose phi stays in [-pi, pi).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numba import njit

from slip_envs.models import _slipper_kernel as _k
from slip_envs.models._slipper_eom import stance_field, stance_step
from slip_envs.models.hybrid import HybridCycle, Phase, PhaseFlow, evaluate

if TYPE_CHECKING:
    from slip_envs.models.slipper import SLIPPER, SLIPPERTouchdown

#: flight duration guessed when a stride gives none, in units of sqrt(l0/g) [-]
FLIGHT_GUESS = 0.1
#: central-difference step of the stance flow's derivatives, in natural units [-]
FLOW_FD_STEP = 1e-6
#: the stance flow doubles its step count at most this many times [-]
FLOW_MAX_DOUBLINGS = 20
#: ... and fails beyond this many steps in one segment [-]
FLOW_MAX_STEPS = 200_000


# --- the compiled stance flow --------------------------------------------------------------
@njit(cache=True)
def _load(s, y):  # pragma: no cover
    """Integrator state (l, theta, phi, cos theta, sin theta, cos phi, sin phi, rates) of a
    stance state (l, theta, phi, l_dot, theta_dot, phi_dot)."""
    y[0] = s[0]
    y[1] = s[1]
    y[2] = s[2]
    y[3] = math.cos(s[1])
    y[4] = math.sin(s[1])
    y[5] = math.cos(s[2])
    y[6] = math.sin(s[2])
    y[7] = s[3]
    y[8] = s[4]
    y[9] = s[5]


@njit(cache=True)
def _eval_field(cfg, y, c0, kp, f):  # pragma: no cover
    r = stance_field(y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9], c0, kp,
                     cfg.m_f, cfg.m_b, cfg.r_c, cfg.I, cfg.k, cfg.l0, cfg.g)
    for i in range(_k.NY):
        f[i] = r[i]


@njit(cache=True)
def _run(cfg, d, s0, tau, c0, kp, n, inv_scale, end, fend):  # pragma: no cover
    """n equal GBS steps over tau [s] from the stance state s0; the end state and its
    field into end, fend (6 each). Returns the largest error estimate over the steps in
    units of the step tolerance (inf if a number is not finite)."""
    y = np.empty(_k.NY)
    f = np.empty(_k.NY)
    yo = np.empty(_k.NY)
    fo = np.empty(_k.NY)
    _load(s0, y)
    _eval_field(cfg, y, c0, kp, f)
    h = tau / n
    tol = _k._step_tol(cfg, d, h, True)
    worst = 0.0
    for _ in range(n):
        err = stance_step(y, f, h, yo, fo, inv_scale, c0, kp, cfg.m_f, cfg.m_b, cfg.r_c,
                          cfg.I, cfg.k, cfg.l0, cfg.g)
        if not math.isfinite(err):
            return math.inf
        if err / tol > worst:
            worst = err / tol
        for i in range(_k.NY):
            y[i] = yo[i]
            f[i] = fo[i]
    for i in range(3):  # (l, theta, phi) and the rates
        end[i] = y[i]
        fend[i] = f[i]
        end[i + 3] = y[i + 7]
        fend[i + 3] = f[i + 7]
    for i in range(6):
        if not (math.isfinite(end[i]) and math.isfinite(fend[i])):
            return math.inf
    return worst


@njit(cache=True)
def stance_flow(cfg_t, s0, tau, action, units, action_units, end, fend, d_state,
                d_action):  # pragma: no cover
    """The stance flow over tau [s] from s0 = (l, theta, phi, l_dot, theta_dot, phi_dot):
    end state, its field, d end / d s0 (6 x 6) and d end / d action (6 x m) into the
    buffers. Returns the step count, or -1 if the tolerance was not met (or a number was
    not finite)."""
    cfg = _k.Config(*cfg_t)
    d = _k.derived(cfg)
    c0, kp = _k.torque_law(cfg, action)
    v_nat = math.sqrt(cfg.g * cfg.l0)
    w_nat = math.sqrt(cfg.g / cfg.l0)
    inv_scale = np.empty(_k.NY)
    inv_scale[0] = 1.0 / cfg.l0
    for i in range(1, 7):
        inv_scale[i] = 1.0
    inv_scale[7] = 1.0 / max(v_nat, abs(s0[3]))
    inv_scale[8] = 1.0 / max(w_nat, abs(s0[4]))
    inv_scale[9] = 1.0 / max(w_nat, abs(s0[5]))
    y = np.empty(_k.NY)
    f = np.empty(_k.NY)
    _load(s0, y)
    _eval_field(cfg, y, c0, kp, f)
    f[7] = 0.0  # (the short-stance scale is a touchdown rule: not mid-stance)
    v_hip = math.sqrt(s0[3] * s0[3] + (s0[0] * s0[4]) ** 2)
    h0 = _k.initial_step(cfg, d, y, f, c0, kp, v_hip)
    if not (tau > 0.0 and math.isfinite(tau) and h0 > 0.0 and math.isfinite(h0)):
        return -1
    n = max(1, int(math.ceil(tau / h0)))
    ok = False
    for _ in range(FLOW_MAX_DOUBLINGS + 1):
        if n > FLOW_MAX_STEPS:
            return -1
        worst = _run(cfg, d, s0, tau, c0, kp, n, inv_scale, end, fend)
        if worst == math.inf:
            return -1
        if worst <= 1.0:
            ok = True
            break
        n *= 2
    if not ok:
        return -1
    e_p = np.empty(6)
    e_m = np.empty(6)
    scratch = np.empty(6)
    s = s0.copy()
    for i in range(6):
        hh = FLOW_FD_STEP * units[i]
        s[i] = s0[i] + hh
        if _run(cfg, d, s, tau, c0, kp, n, inv_scale, e_p, scratch) == math.inf:
            return -1
        s[i] = s0[i] - hh
        if _run(cfg, d, s, tau, c0, kp, n, inv_scale, e_m, scratch) == math.inf:
            return -1
        s[i] = s0[i]
        for r in range(6):
            d_state[r, i] = (e_p[r] - e_m[r]) / (2.0 * hh)
    a = action.copy()
    for j in range(action.shape[0]):
        hh = FLOW_FD_STEP * action_units[j]
        a[j] = action[j] + hh
        cp, kpp = _k.torque_law(cfg, a)
        if _run(cfg, d, s0, tau, cp, kpp, n, inv_scale, e_p, scratch) == math.inf:
            return -1
        a[j] = action[j] - hh
        cm, kpm = _k.torque_law(cfg, a)
        if _run(cfg, d, s0, tau, cm, kpm, n, inv_scale, e_m, scratch) == math.inf:
            return -1
        a[j] = action[j]
        for r in range(6):
            d_action[r, j] = (e_p[r] - e_m[r]) / (2.0 * hh)
    return n


# --- the descriptions ----------------------------------------------------------------------
def _accelerations(s: Sequence[Any], tau: Any, p: Any, xp: Any) -> list[Any]:
    """(l_dd, theta_dd, phi_dd) of the stance state s = (l, theta, phi, l_dot, theta_dot,
    phi_dot) under the hip torque tau: M(q) q_dd = f(q, q_d, tau) of the SLIPPER
    Lagrangian (notes §3.2; the same equations ``tools/derive_slipper.py`` generates the
    compiled kernel from), solved by Cramer's rule, written against ``xp``."""
    l, th, ph, ld, thd, phd = s[0], s[1], s[2], s[3], s[4], s[5]
    M = p.m_f + p.m_b
    a = p.m_b * p.r_c
    sd, cd = xp.sin(ph - th), xp.cos(ph - th)
    sth, cth = xp.sin(th), xp.cos(th)
    # the mass matrix (M01 = 0) and the generalized forces
    m00, m02 = M, a * cd
    m11, m12 = l * l * M, l * a * sd
    m22 = p.I + p.m_b * p.r_c * p.r_c
    f0 = p.k * (p.l0 - l) - M * p.g * sth + M * l * thd * thd + a * sd * phd * phd
    f1 = -l * a * cd * phd * phd - tau - 2.0 * M * l * ld * thd - M * p.g * l * cth
    f2 = -p.g * a * xp.sin(ph) + tau - 2.0 * a * sd * ld * thd + a * cd * l * thd * thd

    def det3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
        return (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
                + a02 * (a10 * a21 - a11 * a20))

    D = det3(m00, 0.0, m02, 0.0, m11, m12, m02, m12, m22)
    return [det3(f0, 0.0, m02, f1, m11, m12, f2, m12, m22) / D,
            det3(m00, f0, m02, 0.0, f1, m12, m02, f2, m22) / D,
            det3(m00, 0.0, f0, 0.0, m11, f1, m02, m12, f2) / D]


def _torque(p: Any, u: Sequence[Any]) -> tuple[Any, float]:
    """(c0, kp) of tau = c0 - kp phi_dot (the hip modes of docs/models.md)."""
    if p.hip_mode == "constant":
        return p.hip_torque, 0.0
    if p.hip_mode == "p":
        des = u[1] if p.pitch_rate_action else p.phi_dot_des
        return p.hip_gain * des, p.hip_gain
    return 0.0, 0.0


def _stance_field(p: Any):
    def field(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        c0, kp = _torque(p, u)
        return [s[3], s[4], s[5], *_accelerations(s, c0 - kp * s[5], p, xp)]
    return field


def _flight_field(g: float):
    def field(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        return [s[2], 0.0, -g, s[4], 0.0]
    return field


def _flight_flow(g: float):
    """Exact flight of (y_c, vx_c, vy_c, phi, phi_dot) over tau [s] with its derivatives."""
    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        y, vx, vy, ph, phd = (float(v) for v in s)
        end = np.array([y + vy * tau - 0.5 * g * tau * tau, vx, vy - g * tau, ph + phd * tau,
                        phd])
        d_state = np.eye(5)
        d_state[0, 2] = tau
        d_state[3, 4] = tau
        return PhaseFlow(bool(np.isfinite(end).all()), end, d_state,
                         np.array([vy - g * tau, 0.0, -g, phd, 0.0]), np.zeros((5, len(u))))
    return flow


def _stance_flow(model: Any, units: np.ndarray, action_units: np.ndarray):
    cfg = model._cfg

    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        m = len(u)
        end, fend = np.empty(6), np.empty(6)
        d_state, d_action = np.empty((6, 6)), np.empty((6, m))
        s = np.ascontiguousarray(s, dtype=np.float64)
        u = np.ascontiguousarray(u, dtype=np.float64)
        if not (np.isfinite(s).all() and np.isfinite(u).all() and math.isfinite(tau)):
            n = -1
        else:
            n = stance_flow(cfg, s, float(tau), u, units, action_units, end, fend, d_state,
                            d_action)
        if n < 0:
            nan6 = np.full(6, np.nan)
            return PhaseFlow(False, nan6, np.full((6, 6), np.nan), nan6, np.zeros((6, m)))
        return PhaseFlow(True, end, d_state, fend, d_action)
    return flow


def _units(p: Any) -> tuple[float, float, float, float]:
    """(length, speed, rate, time) natural units: l0, sqrt(g l0), sqrt(g/l0), sqrt(l0/g)."""
    return p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.g / p.l0), math.sqrt(p.l0 / p.g)


def _action_units(model: Any) -> tuple[float, ...]:
    _, _, W, _ = _units(model.params)
    return (1.0, W) if model.params.pitch_rate_action else (1.0,)


def _leg_start(p: Any, ph: Any, phd: Any, vxh: Any, vyh: Any, beta: Any, xp: Any
               ) -> list[Any]:
    """The stance start (l0, beta, phi, l_dot, theta_dot, phi_dot) of a hip velocity."""
    cb, sb = xp.cos(beta), xp.sin(beta)
    return [p.l0, beta, ph, -vxh * cb + vyh * sb, (vxh * sb + vyh * cb) / p.l0, phd]


def _liftoff_com(rho_f: float):
    """Stance state -> COM flight state (y_c, vx_c, vy_c, phi, phi_dot), y_c above the
    stance's ground."""
    def transition(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        l, th, ph, ld, thd, phd = s[0], s[1], s[2], s[3], s[4], s[5]
        ct, st, cp, sp = xp.cos(th), xp.sin(th), xp.cos(ph), xp.sin(ph)
        vxh = -ld * ct + l * thd * st
        vyh = ld * st + l * thd * ct
        return [l * st - rho_f * cp, vxh - rho_f * phd * cp, vyh + rho_f * phd * sp, ph, phd]
    return transition


def _stance_phase(model: Any, transition: Any) -> Phase:
    p = model.params
    L, V, W, _ = _units(p)
    units = (L, 1.0, 1.0, V, W, W)
    return Phase(
        name="stance", state_names=("l", "theta", "phi", "l_dot", "theta_dot", "phi_dot"),
        units=units, field=_stance_field(p),
        flow=_stance_flow(model, np.array(units), np.array(_action_units(model))),
        guard=lambda s, u, xp: s[0] - p.l0, guard_unit=L, guard_direction=+1,
        transition=transition, split=True)


def _flight_names() -> tuple[str, ...]:
    return ("y_c", "vx_c", "vy_c", "phi", "phi_dot")


def _liftoff_guess(model: Any, st: Any, u: np.ndarray, stance: Phase) -> np.ndarray:
    lo = st.info.get("liftoff_state")
    if lo is None or not np.isfinite(lo).all() or not math.isfinite(st.t_stance):
        raise ValueError(f"no stance to start from ({st.failure})")
    return evaluate(stance.transition, np.asarray(lo, dtype=np.float64), u)


def _fall_time(model: Any, y: float, ph: float, phd: float, beta: float,
               ground: float) -> float | None:
    """Apex -> touchdown time [s] of the hip from a COM apex y [m] above the stance
    ground, onto ``ground`` (the kernel's exact flight root), or None."""
    d = _k.derived(_k.Config(*model._cfg))
    fall = _k.fall_to_touchdown(y - ground, ph, phd, model.params.l0 * math.sin(beta),
                                d.rho_f, d.rho_b, model.params.g)
    return float(fall.t) if fall.code == _k.CODE_OK and fall.t > 0.0 else None


def apex_cycle(model: "SLIPPER", ground: float = 0.0) -> HybridCycle:
    """The apex stride of ``model`` (module docstring) onto the ground ``ground`` [m]."""
    p = model.params
    L, V, W, T = _units(p)
    M = p.total_mass
    rho_f = p.m_b * p.r_c / M
    gr = float(ground)
    f_units = (L, V, V, 1.0, W)

    def touchdown(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        vxh = s[1] + rho_f * s[4] * xp.cos(s[3])
        vyh = s[2] - rho_f * s[4] * xp.sin(s[3])
        return _leg_start(p, s[3], s[4], vxh, vyh, u[0], xp)

    fall = Phase(
        name="fall", state_names=_flight_names(), units=f_units, field=_flight_field(p.g),
        flow=_flight_flow(p.g),
        guard=lambda s, u, xp: s[0] + rho_f * xp.cos(s[3]) - gr - p.l0 * xp.sin(u[0]),
        guard_unit=L, guard_direction=-1, transition=touchdown, split=False)
    stance = _stance_phase(model, _liftoff_com(rho_f))
    rise = Phase(
        name="rise", state_names=_flight_names(), units=f_units, field=_flight_field(p.g),
        flow=_flight_flow(p.g), guard=lambda s, u, xp: s[2], guard_unit=V,
        guard_direction=-1, transition=lambda s, u, xp: [s[0], s[1], s[3], s[4]],
        split=False)

    def guess(x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, float]]:
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        beta = float(u[0])
        t_fall = _fall_time(model, float(x[0]), float(x[2]), float(x[3]), beta, gr)
        if t_fall is None:
            raise ValueError(f"no stance to start from: the hip does not reach the "
                             f"touchdown height from the apex {x.tolist()}")
        start = np.array([x[0], x[1], 0.0, x[2], x[3]])
        td = evaluate(touchdown, fall.flow(start, t_fall, u).state, u)
        st = model.stride(x, u, ground=gr)
        lo = _liftoff_guess(model, st, u, stance)
        t_rise = lo[2] / p.g if lo[2] > 0.0 else FLIGHT_GUESS * T
        return [(start, t_fall), (td, float(st.t_stance)), (lo, float(t_rise))]

    J = p.pitch_inertia
    return HybridCycle(
        phases=(fall, stance, rise),
        start=lambda x, u, xp: [x[0], x[1], 0.0, x[2], x[3]],
        section_units=(L, V, 1.0, W), action_units=_action_units(model), time_unit=T,
        guess=guess,
        energy=lambda x, u, xp: 0.5 * M * x[1] * x[1] + M * p.g * x[0] + 0.5 * J * x[3] * x[3],
        ground=gr)


def touchdown_cycle(model: "SLIPPERTouchdown") -> HybridCycle:
    """The touchdown-to-touchdown stride of ``model`` on flat ground (module docstring)."""
    p = model.params
    L, V, W, T = _units(p)
    M = p.total_mass
    rho_f = p.m_b * p.r_c / M
    J = p.pitch_inertia
    hip = model.velocity == "hip"
    held = model.speed
    f_units = (L, V, V, 1.0, W)

    def full(x: Sequence[Any]) -> list[Any]:
        return [held, x[0], x[1], x[2]] if held is not None else [x[0], x[1], x[2], x[3]]

    def hip_velocity(v: Any, de: Any, ph: Any, phd: Any, xp: Any) -> tuple[Any, Any]:
        vx, vy = v * xp.cos(de), -v * xp.sin(de)
        if hip:
            return vx, vy
        return vx + rho_f * phd * xp.cos(ph), vy - rho_f * phd * xp.sin(ph)

    def start(x: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        v, de, ph, phd = full(x)
        vxh, vyh = hip_velocity(v, de, ph, phd, xp)
        return _leg_start(p, ph, phd, vxh, vyh, u[0], xp)

    def section(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        vx, vy, ph, phd = s[1], s[2], s[3], s[4]
        if hip:
            vx, vy = vx + rho_f * phd * xp.cos(ph), vy - rho_f * phd * xp.sin(ph)
        out = [xp.atan2(-vy, vx), ph, phd]
        return out if held is not None else [xp.sqrt(vx * vx + vy * vy), *out]

    stance = _stance_phase(model, _liftoff_com(rho_f))
    flight = Phase(
        name="flight", state_names=_flight_names(), units=f_units, field=_flight_field(p.g),
        flow=_flight_flow(p.g),
        guard=lambda s, u, xp: s[0] + rho_f * xp.cos(s[3]) - p.l0 * xp.sin(u[0]),
        guard_unit=L, guard_direction=-1, transition=section, split=False)

    def guess(x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, float]]:
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        st = model.stride(x, u)
        lo = _liftoff_guess(model, st, u, stance)
        t_flight = st.t_flight
        if not math.isfinite(t_flight):
            t_up = max(float(lo[2]), 0.0) / p.g
            y_apex = float(lo[0]) + 0.5 * max(float(lo[2]), 0.0) ** 2 / p.g
            ph_apex = float(lo[3]) + float(lo[4]) * t_up
            t_down = _fall_time(model, y_apex, ph_apex, float(lo[4]), float(u[0]), 0.0)
            t_flight = t_up + t_down if t_down is not None else FLIGHT_GUESS * T
        return [(evaluate(start, x, u), float(st.t_stance)), (lo, float(t_flight))]

    def energy(x: Sequence[Any], u: Sequence[Any], xp: Any) -> Any:
        """The model's energy(): E - M g l0 sin(beta) [J] from the COM velocity."""
        v, de, ph, phd = full(x)
        vx, vy = v * xp.cos(de), -v * xp.sin(de)
        if hip:
            vx, vy = vx - rho_f * phd * xp.cos(ph), vy + rho_f * phd * xp.sin(ph)
        return (0.5 * M * (vx * vx + vy * vy) + 0.5 * J * phd * phd
                - p.g * p.m_b * p.r_c * xp.cos(ph))

    section_units = (1.0, 1.0, W) if held is not None else (V, 1.0, 1.0, W)
    return HybridCycle(
        phases=(stance, flight), start=start, section_units=section_units,
        action_units=_action_units(model), time_unit=T, guess=guess, energy=energy,
        ground=0.0)
