"""Independent slow reference for the hopper (tests and benchmarks only, never the product).

The full ODE (y, ẏ, θ, θ̇) of notes §2 is integrated with scipy's DOP853 at
rtol = atol = 1e-12 (``pitch_atol`` of reference_spring: 1e-100 for the fuzz), every
event located by its event finder, in world coordinates
(the hip height y, the leg force F = k (y_td − y) − b ẏ + f_on), a different
formulation from the model's closed forms and compiled pitch integrator. It knows the
failure vocabulary of docs/models.md: the first event in time decides the outcome.
A spring stance whose ∫|F| |kd| / I dt (a fifth, monitored component) exceeds
FOOT_STIFFNESS is integrated again on (y, ẏ, θ, Δx), Δx = u + kp θ + kd θ̇: there the
relative tolerance holds Δx to its own size through a stiff decay and the growth a
negative leg force gives it before liftoff (on θ̇ that growth amplifies errors of the
size of kd θ̇ instead).

``reference_stride(params, state, u, ground)`` returns a :class:`RefStride`.
``rel_error(params, x, x_ref)`` is the accuracy measure of the project's contract:
max_i |x_i − x_ref_i| / max(|x_ref_i|, unit_i) with the natural units 1 rad,
sqrt(g/l0) [1/s] and sqrt(g l0) [m/s].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

RTOL = ATOL = 1e-12
#: absolute tolerance of the pitch components θ, θ̇ [rad, rad/s]: ATOL by default, and
#: the fuzz's (``reference_spring(..., pitch_atol=RELATIVE_PITCH_ATOL)``): in
#: effect relative (RTOL). A pitch damped by e^-300 in a stiff compression can grow
#: again by 1e14 where the leg force turns negative before liftoff; an absolute 1e-12
#: is then amplified into an O(100) answer (fuzz, seed 0) while the exact one is ~1e-66.
#: Not the default: DOP853 can take minutes on such strides (the fuzz has a timeout).
RELATIVE_PITCH_ATOL = 1e-100
#: spring mode with continuous control: a stance whose ∫|F| |kd| / I dt exceeds this is
#: integrated again on (θ, Δx), Δx = u + kp θ + kd θ̇ the foot placement [-]
FOOT_STIFFNESS = 20.0
#: the leg collapses (``fell``) at this fraction of the rest length [-]
COLLAPSE_FRACTION = 0.05
#: the stance time cap of spring mode, in damped leg periods [-] (as the model's)
STANCE_CAP_DAMPED_PERIODS = 3.0
#: at least this many reference steps while the hip is above a raised touchdown height [-]
FLIGHT_SAMPLES = 8


@dataclass
class RefStride:
    """failure (None or a name), next state (NaN on failure), t_flight, t_stance [s]."""

    failure: str | None
    state: np.ndarray
    t_flight: float
    t_stance: float


def _dx(p, u: float, th: float, om: float) -> float:
    return u + p.kp * th + p.kd * om if p.pitch_control == "continuous" else u


def _solve(fun, t_end, q0, events=None, max_step=math.inf, pitch_atol=None):
    pa = ATOL if pitch_atol is None else pitch_atol
    # a fifth component (spring mode's stiffness monitor) is left out of the error control
    atol = [ATOL, ATOL, pa, pa] + [math.inf] * (len(q0) - 4)
    sol = solve_ivp(fun, (0.0, t_end), q0, method="DOP853", rtol=RTOL,
                    atol=atol, events=events, max_step=max_step)
    q = sol.y[:, -1]
    if sol.status == -1 and abs(q[2]) < OVERFLOWING and abs(q[3]) < OVERFLOWING:
        # the relative pitch tolerance can stall DOP853 (e.g. a huge action acting on a
        # pitch rate that starts at 1e-36): fall back to the absolute ATOL
        sol = solve_ivp(fun, (0.0, t_end), q0, method="DOP853", rtol=RTOL,
                        atol=[ATOL] * 4 + atol[4:], events=events, max_step=max_step)
    return sol


#: a maximum compression whose ÿ is below this fraction of g + v_td ω_n is a
#: near-tangential zero of ẏ (a near-critically damped leg creeping to its equilibrium):
#: DOP853's event time is then off by up to 1e-3 s (and erratic in atol) while the
#: closed form is exact, so the reference declines (RuntimeError) [-]
MAXC_TANGENTIAL = 1e-3
#: a solver that gave up with a pitch beyond this has met an overflowing pitch [-]
OVERFLOWING = 1e250


def _gave_up(sol, fail: np.ndarray, t_stance: float) -> RefStride:
    """The solver stopped short (status -1). With |θ| or |θ̇| beyond OVERFLOWING the pitch
    is on its way out of the float range: integration_failed, the models' outcome for
    non-finite numbers. Otherwise the reference cannot decide: RuntimeError."""
    q = sol.y[:, -1]
    if not (abs(q[2]) < OVERFLOWING and abs(q[3]) < OVERFLOWING):
        return RefStride("integration_failed", fail, math.nan, t_stance)
    raise RuntimeError(f"the reference solver gave up: {sol.message}")


def reference_impulse(p, state, u: float) -> RefStride:
    """Impulse mode: flight for T − α (F = 0), then F = f for α (time-based switches)."""
    alpha = p.contact_time
    T = p.f * alpha / (p.m * p.g)
    v_lo = 0.5 * p.g * (T - alpha)

    def fun(F):
        def rhs(t, q):  # q = (y, ẏ, θ, θ̇)
            return [q[1], F / p.m - p.g, q[3], -F * _dx(p, u, q[2], q[3]) / p.I]
        return rhs

    th, om = state
    s1 = _solve(fun(0.0), T - alpha, [p.l0, v_lo, th, om])
    if s1.status != 0:
        return _gave_up(s1, np.full(2, math.nan), math.nan)
    s2 = _solve(fun(p.f), alpha, s1.y[:, -1])
    if s2.status != 0:  # DOP853 gave up (e.g. a pitch that overflows): no success claimed
        return _gave_up(s2, np.full(2, math.nan), alpha)
    q = s2.y[:, -1]
    return RefStride(None, np.array([q[2], q[3]]), T - alpha, alpha)


def closed_form_impulse(p, state, u: float, dps: int = 60) -> tuple:
    """Impulse mode in closed form at ``dps`` decimal digits (mpmath): the flight shear
    θ += θ̇ (T − α), then the exact stance flow exp(α Â) of the augmented matrix
    Â = [[0, 1, 0], [−a kp, −a kd, −a u], [0, 0, 0]], a = f/I (kp = kd = 0 for discrete
    control). Returns (θ', θ̇') as mpmath numbers (they may exceed the float range)."""
    import mpmath as mp
    with mp.workdps(dps):
        alpha = mp.mpf(p.contact_time)
        T = mp.mpf(p.f) * alpha / (mp.mpf(p.m) * mp.mpf(p.g))
        th = mp.mpf(state[0]) + mp.mpf(state[1]) * (T - alpha)
        om = mp.mpf(state[1])
        a = mp.mpf(p.f) / mp.mpf(p.I)
        kp, kd = ((mp.mpf(p.kp), mp.mpf(p.kd)) if p.pitch_control == "continuous"
                  else (mp.mpf(0), mp.mpf(0)))
        gen = mp.matrix([[0, 1, 0], [-a * kp, -a * kd, -a * mp.mpf(u)], [0, 0, 0]]) * alpha
        v = mp.expm(gen) * mp.matrix([th, om, 1])
        return +v[0], +v[1]


def reference_spring(p, state, u: float, ground: float = 0.0,
                     pitch_atol: float | None = None) -> RefStride:
    """Spring mode (notes §2.1, §4.1): flight to the ground, passive stance to maximum
    compression, actuated stance to rest length; fell / no_liftoff / no_flight /
    no_touchdown by events, the first in time."""
    th, om, v0 = (float(v) for v in state)
    nan = math.nan
    fail = np.full(3, nan)
    if not v0 > 0.0:
        return RefStride("no_flight", fail, nan, nan)
    k, b = p.m * p.omega_n ** 2, 2.0 * p.m * p.zeta * p.omega_n
    y_td = p.l0 + ground  # hip height at touchdown and liftoff [m]
    y_fell = ground + COLLAPSE_FRACTION * p.l0
    t_cap = STANCE_CAP_DAMPED_PERIODS * 2.0 * math.pi / (
        p.omega_n * math.sqrt(1.0 - p.zeta ** 2))

    kd = p.kd if p.pitch_control == "continuous" else 0.0

    def rhs(f_on, stance, foot=False):
        # q = (y, ẏ, θ, θ̇ or Δx, ∫|F| |kd| / I dt); with ``foot`` the fourth component is
        # the foot placement Δx = u + kp θ + kd θ̇: Δx' = kp θ̇ − F kd Δx / I
        def fun(t, q):
            F = k * (y_td - q[0]) - b * q[1] + f_on if stance else 0.0
            stiff = abs(F) * abs(kd) / p.I
            if foot:
                om = (q[3] - u - p.kp * q[2]) / p.kd
                return [q[1], F / p.m - p.g, om, p.kp * om - F * p.kd * q[3] / p.I, stiff]
            return [q[1], F / p.m - p.g, q[3], -F * _dx(p, u, q[2], q[3]) / p.I, stiff]
        return fun

    def ev_touch(t, q):
        # only a descending hip touches down: the flight starts at the touchdown height
        # on flat ground, and a zero at t = 0 must not count as the touchdown
        return q[0] - y_td if q[1] < 0.0 else 1.0
    ev_touch.terminal, ev_touch.direction = True, -1

    def ev_maxc(t, q):
        return q[1]
    ev_maxc.terminal, ev_maxc.direction = True, 1

    def ev_lift(t, q):
        return q[0] - y_td
    ev_lift.terminal, ev_lift.direction = True, 1

    def ev_fell(t, q):
        return q[0] - y_fell
    ev_fell.terminal, ev_fell.direction = True, -1

    def ev_peak(t, q):  # the hip's first peak in the actuated phase
        return q[1]
    ev_peak.terminal, ev_peak.direction = True, -1

    apex = p.l0 + 0.5 * v0 * v0 / p.g
    if not apex > y_td:  # the foot would start below the ground, or touch at rest
        return RefStride("no_touchdown", fail, nan, nan)
    # flight: steps short enough to see a touchdown just below the apex (the ballistic
    # arc is integrated exactly by any step, so the event finder needs the sampling): a
    # few steps in the time the hip spends above the touchdown height around the apex
    above = 2.0 * math.sqrt(2.0 * (apex - y_td) / p.g) if ground > 0.0 else math.inf
    s1 = _solve(rhs(0.0, False), 2.0 * v0 / p.g + 10.0, [p.l0, v0, th, om, 0.0], ev_touch,
                max_step=above / FLIGHT_SAMPLES)
    t_f = s1.t_events[0][0]
    q_td = s1.y_events[0][0]

    def stance(foot):
        """(RefStride, the stiffness ∫|F| |kd| / I dt reached)."""
        q = q_td.copy()
        if foot:
            q[3] = u + p.kp * q[2] + p.kd * q[3]
        s2 = _solve(rhs(0.0, True, foot), t_cap, q, [ev_maxc, ev_fell], pitch_atol=pitch_atol)
        if s2.status == -1:  # DOP853 gave up: an overflowing pitch, or no outcome claimed
            return _gave_up(s2, fail, s2.t[-1]), s2.y[4, -1]
        if s2.t_events[1].size:
            return RefStride("fell", fail, nan, s2.t_events[1][0]), s2.y[4, -1]
        t_c = s2.t_events[0][0]
        acc = k * (y_td - s2.y_events[0][0][0]) / p.m - p.g  # ÿ at maximum compression
        if abs(acc) < MAXC_TANGENTIAL * (p.g + abs(q[1]) * p.omega_n):
            raise RuntimeError("maximum compression is a near-tangential zero of ẏ (ÿ ~ 0): "
                               "its time is ill-conditioned for the event finder")
        s3 = _solve(rhs(p.f, True, foot), t_cap - t_c, s2.y_events[0][0],
                    [ev_lift, ev_fell, ev_peak], pitch_atol=pitch_atol)
        stiff = s3.y[4, -1]
        if s3.status == -1:
            return _gave_up(s3, fail, t_c + s3.t[-1]), stiff
        if s3.t_events[1].size:
            return RefStride("fell", fail, nan, t_c + s3.t_events[1][0]), stiff
        if not s3.t_events[0].size:
            if s3.t_events[2].size and s3.y_events[2][0][0] >= y_td:
                # the hip rose above the touchdown height and fell back within one step: a
                # grazing liftoff the event finder missed (fuzz, seed 0: v_lo = 3e-4 m/s)
                raise RuntimeError("grazing liftoff: the hip peaks above the touchdown "
                                   "height but no liftoff event was found")
            # the first peak is below the touchdown height, every later one lower
            return RefStride("no_liftoff", fail, nan, t_cap), stiff
        q = s3.y_events[0][0]
        if not q[1] > 0.0:
            return RefStride("no_flight", fail, nan, t_c + s3.t_events[0][0]), stiff
        om_lo = (q[3] - u - p.kp * q[2]) / p.kd if foot else q[3]
        return RefStride(None, np.array([q[2], om_lo, q[1]]), t_f,
                         t_c + s3.t_events[0][0]), stiff

    ref, stiff = stance(False)
    if kd != 0.0 and stiff > FOOT_STIFFNESS:
        # stiff: θ̇'s round-off, relative to θ̇, is amplified by e^{∫|F| kd / I} where the
        # leg force is negative; on (θ, Δx) the stiff decay acts on Δx alone
        ref, _ = stance(True)
    return ref


def reference_stride(p, state, u: float, ground: float = 0.0) -> RefStride:
    """The reference stride of either vertical model."""
    if p.vertical == "impulse":
        return reference_impulse(p, state, u)
    return reference_spring(p, state, u, ground)


def units(p) -> np.ndarray:
    """Natural units of the section coordinates (θ [rad], θ̇ [1/s], ẏ [m/s])."""
    return np.array([1.0, math.sqrt(p.g / p.l0), math.sqrt(p.g * p.l0)])


def rel_error(p, x, x_ref) -> float:
    """max_i |x_i − x_ref_i| / max(|x_ref_i|, unit_i) (the project's accuracy measure)."""
    x, x_ref = np.asarray(x, dtype=float), np.asarray(x_ref, dtype=float)
    u = units(p)[:x.size]
    return float(np.max(np.abs(x - x_ref) / np.maximum(np.abs(x_ref), u)))
