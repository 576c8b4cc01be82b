"""The d-spoke runner: the flywheel SLIP with d spring spokes fixed to the body
(docs/models.md, "Spoked runner"; notes §3.1, "Spoked TD: θ = β + 2π/d").

A body of mass m and inertia I = m r_g² carries d ≥ 2 massless spring spokes
(stiffness k, rest length l0) at the spacing 2π/d. In stance one spoke stands on the
ground, locked to the body (the stance of :mod:`slip_envs.models.flywheel`); in flight
the body spins at the constant rate ω it had at liftoff, and the spokes turn with it.

Section: the liftoff (the stance spoke back at l = l0 while extending), state
(θ, l̇, θ̇): the leg angle of the spoke that lifts off [rad] (from the ground, as θ in
stance: it is also the body's angle), its length rate [m/s] and the spin [rad/s].
Heights are measured from the ground that spoke stood on. Action (κ,): the stiffness
scale of the spoke that lands next, which then has stiffness k κ through its stance
(κ = 1 is the passive runner; changing the stiffness of an unloaded massless spoke
costs no energy). κ must lie in :data:`KAPPA_RANGE`.

Flight and touchdown. After spoke 0 lifts off at θ, spoke i (i = 1 … d−1 ahead in the
sense of θ; i = 1 is "the next spoke") has the angle ψ_i(t) = θ − 2π i/d + ω t and its
tip the height y(t) − l0 sin ψ_i(t) above the ground, y(t) = l0 sin θ + v_y t − g t²/2.
The touchdown is the first instant a tip reaches the ground while descending (which
may come before the hub's apex); the spoke that lands is reported in
``info["spoke"]`` (1 in every gait of the contract, where the body turns by exactly
2π/d per stride; a spoke may pass over the ground without touching, and then a later
one lands; ``spoke`` = d is the lifted spoke itself after a full turn). The instant
is found without any time grid: each tip height f(t) has
|f''| ≤ g + l0 ω², so from any t where every f > 0 the first instant the lower bound
f + f' τ − (g + l0 ω²) τ²/2 can reach zero is safe to step to; the steps converge
quadratically onto the first touchdown from below and never jump over one (a tip
that only grazes the ground to within :data:`TOUCH_RTOL` l0 counts as touching if it
is still descending there).

Failures (docs/models.md, "Failures"), first event in time:

- ``double_support``: another spoke's tip is at or below the ground at liftoff (the
  ground of the stance that ends, or the next stance's ground if that is higher), or
  reaches the ground during a stance (its tip height is a stance event function).
- ``reversed``: θ̇ ≤ 0 in stance, the touchdown instant (after the impact) included.
- ``fell``: the hub reaches the ground (in flight, or in stance), or the stance spoke
  collapses to l ≤ 0.05 l0.
- ``no_touchdown``: the landing spoke finds the hub moving away from its tip
  (l̇ ≥ 0 at touchdown), so it cannot load.
- ``no_flight``: the spoke that just lifted off comes back down onto the ground it left
  (the body having turned less than half a revolution) before any other spoke lands:
  the runner never hands its weight to another spoke.
  (A liftoff with the hub moving down is *not* a failure here: the section is the
  liftoff, and the next spoke can catch a falling hub.)
- ``no_liftoff``, ``integration_failed`` as for the flywheel SLIP.

``stride(state, action, ground=h)``: the spokes ahead land on ground h [m] above the
ground of the stance that ends (the spoke that lifted off is checked against the
ground it left); the returned state is measured from the new stance's ground.

Periodic gaits. The section coordinate θ is the angle of whichever spoke lifts off, so
θ' = θ means the body turned by exactly 2π/d (for ``spoke`` = 1) during the stride:
stance sweep θ_LO − θ_TD plus flight turn ω t_flight. A periodic gait keeps its energy,
so its touchdown is lossless (matched spin); the symmetric gaits (liftoff the mirror of
touchdown, θ_LO = π − θ_TD) have matched spin automatically and form a one-parameter
family over the energy; see :meth:`SpokedRunner.symmetric_state`.
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange, types

from slip_envs.models.base import (
    CODE_DOUBLE_SUPPORT,
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    CODE_REVERSED,
    FAILURE_CODES,
    Stride,
    StrideBatch,
    Trajectory,
    fail_overflowed_rows,
    real_array,
    real_scalar,
)
from slip_envs.models.flywheel import (
    BAD_ACTION,
    BAD_GROUND,
    BAD_SHAPE,
    BAD_STATE,
    ENERGY_CHECK,
    PARALLEL_MIN_ROWS,
    REC_NAMES,
    STANCE_CAP_HALF_PERIODS,
    STIFF_REFERENCE,
    FlywheelSLIPParams,
    StanceResult,
    _check_ratio,
    flight_samples,
    ground_height,
    impact,
    project_energy,
    stance,
    stance_energy,
    stance_step,
    stance_trajectory,
)

KAPPA_RANGE = (0.1, 10.0)  #: allowed stiffness scales κ of the next spoke [-]
D_MAX = 64  #: most spokes allowed
FLIGHT_MAX_ITER = 4000  #: safe steps allowed in one touchdown search
TOUCH_RTOL = 4e-15  #: a tip within this fraction of l0 of the ground touches it [-]
SERIES_TURN = 0.5  #: a − sin a by its series below this turn [rad]
CUBIC_SAFETY = 0.9  #: share of the cubic bound's step taken (room for round-off) [-]
#: a flight whose heights reach this many l0, or whose turn this many rad, fails [-]
FLIGHT_ROUNDOFF_SCALE = 1e6

#: what landed (or failed) at the end of a flight
Touchdown = namedtuple("Touchdown", ["code", "t", "spoke", "psi", "vx", "vy", "x_hub",
                                     "iterations"])
SpokedStride = namedtuple("SpokedStride", [
    "code", "theta", "l_dot", "theta_dot", "t_stance", "t_flight", "spoke", "psi_td",
    "vx_td", "vy_td", "l_dot_td", "theta_dot_td", "loss", "x_lo", "y_lo", "vx_lo", "vy_lo",
    "x_foot", "stride_length", "refinements"])


@dataclass(frozen=True)
class SpokedRunnerParams(FlywheelSLIPParams):
    """Spoked-runner parameters, SI units: those of :class:`FlywheelSLIPParams` (the
    Seyfarth runner with r_g = 0.2 m by default) and the number of spokes ``d``
    (an integer, 2 ≤ d ≤ D_MAX; default 6)."""

    d: int = 6

    def __post_init__(self) -> None:
        super().__post_init__()
        d = self.d
        if isinstance(d, (bool, np.bool_)) or not isinstance(d, (int, np.integer)):
            raise ValueError(f"SpokedRunnerParams.d (number of spokes) must be an integer, "
                             f"got {d!r} ({type(d).__name__})")
        if not 2 <= int(d) <= D_MAX:
            raise ValueError(f"SpokedRunnerParams.d must be in [2, {D_MAX}], got {d!r}")
        object.__setattr__(self, "d", int(d))

    @property
    def spacing(self) -> float:
        """Angle between neighbouring spokes 2π/d [rad]."""
        return 2.0 * math.pi / self.d


# --- compiled kernels ------------------------------------------------------------------
@njit(cache=True)
def _a_minus_sin(a):
    """a − sin a [rad] without cancellation for small |a| (its Taylor series, error below
    1e-16 relative for |a| <= SERIES_TURN)."""
    if abs(a) > SERIES_TURN:
        return a - math.sin(a)
    a2 = a * a
    # a³/3! − a⁵/5! + … − a¹⁵/15!, nested
    r = 1.0
    for n in (15, 13, 11, 9, 7, 5):
        r = 1.0 - a2 / (n * (n - 1)) * r
    return a * a2 / 6.0 * r


@njit(cache=True)
def _lifted_tip(t, l_dot, s, c, om, l0, g):
    """Height above the ground it left [m] and its rate [m/s] of the tip of the spoke that
    lifted off t [s] ago at leg angle θ (sin θ = s, cos θ = −x/l0 = c) with length rate
    l̇ and spin ω: y(t) − l0 sin(θ + ωt) with y(t) = l0 s + (l̇ s + l0 ω c) t − g t²/2,
    written as l̇ s t − g t²/2 + l0 (s (1 − cos ωt) + c (ωt − sin ωt)) so that the
    tip's height and rate just after the liftoff (0 and l̇ sin θ > 0) keep their sign
    instead of the round-off of l0 ω cos θ."""
    a = om * t
    half = math.sin(0.5 * a)
    one_minus_cos = 2.0 * half * half
    f = l_dot * s * t - 0.5 * g * t * t + l0 * (s * one_minus_cos + c * _a_minus_sin(a))
    df = l_dot * s - g * t + l0 * om * (c * one_minus_cos + s * math.sin(a))
    return f, df


@njit(cache=True)
def _first_reach(f, df, curvature):
    """The first τ >= 0 [s] where f + df τ − curvature τ²/2 = 0 (f >= 0 [m], curvature
    > 0 [m/s²]), in the form without cancellation for either sign of df [m/s]."""
    root = math.sqrt(df * df + 2.0 * curvature * f)
    if df >= 0.0:
        return (df + root) / curvature
    return 2.0 * f / (root - df)


@njit(cache=True)
def next_touchdown(theta, l_dot, theta_dot, ground, l0, g, d):
    """Flight from the liftoff (θ, l̇, θ̇) of spoke 0 to the first touchdown (module
    docstring). Positions relative to the foot of spoke 0. Returns a Touchdown: the
    time, the spoke that lands and its angle ψ, the hub velocity and x."""
    nan = math.nan
    c = math.cos(theta)
    s = math.sin(theta)
    y0 = l0 * s
    vx = -l_dot * c + l0 * theta_dot * s
    vy = l_dot * s + l0 * theta_dot * c
    om = theta_dot
    x0 = -l0 * c
    spacing = 2.0 * math.pi / d
    if y0 <= ground:
        return Touchdown(CODE_FELL, 0.0, -1, nan, vx, vy, x0, 0)
    floor = max(0.0, ground)
    for i in range(1, d):
        if y0 - l0 * math.sin(theta - i * spacing) <= floor:
            return Touchdown(CODE_DOUBLE_SUPPORT, 0.0, i, theta - i * spacing, vx, vy, x0, 0)
    tol = TOUCH_RTOL * l0
    bound = g + l0 * om * om  # |f''| of every tip height
    t = 0.0
    for it in range(FLIGHT_MAX_ITER):
        y = y0 + vy * t - 0.5 * g * t * t
        vyt = vy - g * t
        if (abs(y0) + abs(vy) * t + 0.5 * g * t * t > FLIGHT_ROUNDOFF_SCALE * l0
                or abs(om * t) > FLIGHT_ROUNDOFF_SCALE):
            # heights of 1e6 l0 or turns of 1e6 rad: their round-off (2e-10 l0, 2e-10
            # rad) would exceed the accuracy asked of the landing, which then cannot be
            # told from the hub's or another spoke's
            return Touchdown(CODE_INTEGRATION_FAILED, t, -1, nan, vx, vyt, x0 + vx * t, it)
        # the hub
        fh = y - ground
        if fh <= tol and vyt <= 0.0:
            return Touchdown(CODE_FELL, t, -1, nan, vx, vyt, x0 + vx * t, it)
        step = math.inf
        if fh > 0.0:
            step = _first_reach(fh, vyt, g)  # exact: f'' = -g
        hit = -1
        # spoke 0 falls back onto the ground it left until the body has turned half a
        # revolution; after that it can only come down ahead, on the next ground
        back = abs(om * t) < math.pi
        for i in range(d):
            if i == 0:  # lifted off at height 0, rising: a form without cancellation
                f, df = _lifted_tip(t, l_dot, s, c, om, l0, g)
                if not back:
                    f -= ground
                elif f >= 0.0 and df >= 0.0:
                    # Rising and accelerating upwards (f2 = f'' > 0), the tip cannot come
                    # back down within tau = 3 f2 / max|f'''|, max|f'''| = l0 |omega|^3:
                    # f(t + tau) >= f + f' tau + f2 tau^2/2 - l0 |omega|^3 tau^3/6 > 0.
                    # The safe step from the worst curvature grows only like the time
                    # since liftoff; after a liftoff at l_dot = 1e-240 m/s that took more
                    # steps than allowed. This one is a fixed share of the turn (it stops
                    # at the half turn, where the spoke's ground changes).
                    ddf = l0 * om * om * math.sin(theta + om * t) - g
                    if ddf > 0.0:
                        tau3 = CUBIC_SAFETY * 3.0 * ddf / (l0 * abs(om) ** 3)
                        tau3 = min(tau3, (math.pi - abs(om * t)) / abs(om))
                        tau = max(_first_reach(f, df, bound), tau3)
                        if tau < step:
                            step = tau
                        continue
            else:
                psi = theta - i * spacing + om * t
                f = y - l0 * math.sin(psi) - ground
                df = vyt - l0 * om * math.cos(psi)
            if f <= tol and df <= 0.0:
                if hit < 0:
                    hit = i
                continue
            tau = _first_reach(max(f, 0.0), df, bound)
            if tau < step:
                step = tau
        if hit >= 0:
            if hit == 0:
                if back:
                    return Touchdown(CODE_NO_FLIGHT, t, 0, theta + om * t, vx, vyt, x0 + vx * t,
                                     it)
                hit = d  # spoke 0 again, after the body turned round
            return Touchdown(CODE_OK, t, hit, theta - hit * spacing + om * t, vx, vyt,
                             x0 + vx * t, it)
        if not (step > 0.0 and math.isfinite(step)):
            return Touchdown(CODE_INTEGRATION_FAILED, t, -1, nan, vx, vyt, x0 + vx * t, it)
        t_new = t + step
        if t_new == t:  # at round-off distance from an event that is not quite reached
            t_new = t + 2.0 * np.spacing(t)
        t = t_new
    return Touchdown(CODE_INTEGRATION_FAILED, t, -1, nan, vx, vy - g * t, x0 + vx * t,
                     FLIGHT_MAX_ITER)


@njit(cache=True)
def _spoke_offsets(d):
    """cos and sin of the angles 2π i/d (i = 1 … d−1) of the other spokes ahead of the
    stance spoke."""
    n = d - 1
    cs = np.empty(n)
    sn = np.empty(n)
    for i in range(n):
        a = 2.0 * math.pi * (i + 1) / d
        cs[i] = math.cos(a)
        sn[i] = math.sin(a)
    return cs, sn


@njit(cache=True)
def liftoff_stride(theta, l_dot, theta_dot, kappa, ground, m_k, l0, g, rg2, d, cap_factor,
                   t_cap_fixed, kappa_lo, kappa_hi):
    """Spoked runner, liftoff → liftoff. ``m_k`` = k/m [1/s²]; the stance cap is
    ``t_cap_fixed`` [s] if > 0, else ``cap_factor`` half periods of the κ-scaled spring.
    Returns a SpokedStride (positions relative to the new foot)."""
    nan = math.nan
    if not (math.isfinite(theta) and math.isfinite(l_dot) and math.isfinite(theta_dot)
            and 0.0 < theta < math.pi and l_dot > 0.0):
        return SpokedStride(BAD_STATE, nan, nan, nan, nan, nan, -1, nan, nan, nan, nan, nan,
                            nan, nan, nan, nan, nan, nan, nan, 0)
    if not (math.isfinite(kappa) and kappa_lo <= kappa <= kappa_hi):
        return SpokedStride(BAD_ACTION, nan, nan, nan, nan, nan, -1, nan, nan, nan, nan, nan,
                            nan, nan, nan, nan, nan, nan, nan, 0)
    if not math.isfinite(ground):
        return SpokedStride(BAD_GROUND, nan, nan, nan, nan, nan, -1, nan, nan, nan, nan, nan,
                            nan, nan, nan, nan, nan, nan, nan, 0)
    td = next_touchdown(theta, l_dot, theta_dot, ground, l0, g, d)
    if td.code != CODE_OK:
        return SpokedStride(td.code, nan, nan, nan, nan, nan, td.spoke, td.psi, td.vx, td.vy,
                            nan, nan, nan, nan, nan, nan, nan, nan, nan, 0)
    psi = td.psi
    x_td = -l0 * math.cos(psi)
    y_td = l0 * math.sin(psi)
    x_foot = td.x_hub - x_td  # new foot, relative to the old one
    imp = impact(x_td, y_td, td.vx, td.vy, theta_dot, l0, rg2)
    if imp.l_dot >= 0.0:
        return SpokedStride(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, td.spoke, psi, td.vx,
                            td.vy, imp.l_dot, imp.theta_dot, imp.loss, nan, nan, nan, nan,
                            x_foot, nan, 0)
    if imp.theta_dot <= 0.0:
        return SpokedStride(CODE_REVERSED, nan, nan, nan, 0.0, nan, td.spoke, psi, td.vx,
                            td.vy, imp.l_dot, imp.theta_dot, imp.loss, x_td, y_td, imp.vx,
                            imp.vy, x_foot, nan, 0)
    w2 = m_k * kappa
    speed = math.sqrt(imp.vx * imp.vx + imp.vy * imp.vy)
    if not (math.isfinite(speed) and math.isfinite(imp.loss)):
        # the impact's velocity or energy loss overflows float64 (an extreme spin)
        return SpokedStride(CODE_INTEGRATION_FAILED, nan, nan, nan, 0.0, nan, td.spoke, psi,
                            td.vx, td.vy, imp.l_dot, imp.theta_dot, imp.loss, x_td, y_td,
                            imp.vx, imp.vy, x_foot, nan, 0)
    h = stance_step(w2, l0, g, speed, STIFF_REFERENCE)
    t_cap = t_cap_fixed if t_cap_fixed > 0.0 else cap_factor * math.pi / math.sqrt(w2)
    v_scale = max(speed, math.sqrt(g * l0))
    sp_cos, sp_sin = _spoke_offsets(d)
    st = stance(x_td, y_td, imp.vx, imp.vy, w2, l0, g, rg2, h, t_cap, v_scale, 0.0, 1.0,
                sp_cos, sp_sin)
    if st.code != CODE_OK:
        return SpokedStride(st.code, nan, nan, nan, st.t, nan, td.spoke, psi, td.vx, td.vy,
                            imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                            x_foot, nan, st.refinements)
    e_td = stance_energy(x_td, y_td, imp.vx, imp.vy, w2, l0, g, rg2)
    vx_lo, vy_lo, corr = project_energy(st.x, st.y, st.vx, st.vy, e_td, w2, l0, g, rg2)
    if not corr <= ENERGY_CHECK:
        return SpokedStride(CODE_INTEGRATION_FAILED, nan, nan, nan, st.t, nan, td.spoke, psi,
                            td.vx, td.vy, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y,
                            st.vx, st.vy, x_foot, nan, st.refinements)
    st = StanceResult(st.code, st.t, st.x, st.y, vx_lo, vy_lo, st.refinements)
    r2 = st.x * st.x + st.y * st.y
    l = math.sqrt(r2)
    th_new = math.atan2(st.y, -st.x)
    ld_new = (st.x * st.vx + st.y * st.vy) / l
    thd_new = (st.y * st.vx - st.x * st.vy) / r2
    length = x_foot + st.x - (-l0 * math.cos(theta))
    if not (math.isfinite(th_new) and math.isfinite(ld_new) and math.isfinite(thd_new)):
        return SpokedStride(CODE_INTEGRATION_FAILED, nan, nan, nan, st.t, nan, td.spoke, psi,
                            td.vx, td.vy, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y,
                            st.vx, st.vy, x_foot, nan, st.refinements)
    return SpokedStride(CODE_OK, th_new, ld_new, thd_new, st.t, td.t, td.spoke, psi, td.vx,
                        td.vy, imp.l_dot, imp.theta_dot, imp.loss, st.x, st.y, st.vx, st.vy,
                        x_foot, length, st.refinements)


_REAL = types.float64
_INT = types.int64
_VECTOR = types.float64[::1]  # C-contiguous: an exact match is the dispatcher's fast path


@njit((_VECTOR, _VECTOR, _REAL, _REAL, _REAL, _REAL, _REAL, _INT, _REAL, _REAL, _REAL, _REAL,
       _VECTOR), cache=True)
def liftoff_stride_arrays(state, action, ground, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                          kappa_lo, kappa_hi, out):
    """:func:`liftoff_stride` for a float64 state (θ, l̇, θ̇) and action (κ,) array,
    writing the next state into ``out`` (3,) (NaN on failure) and handing back the plain
    tuple of the SpokedStride fields: the fast path of ``SpokedRunner.stride``. The
    explicit signature compiles no other versions: any other argument type is a
    TypeError (the caller then converts and checks)."""
    if state.size != 3 or action.size != 1 or out.size != 3:
        nan = math.nan
        return SpokedStride(BAD_SHAPE, nan, nan, nan, nan, nan, -1, nan, nan, nan, nan, nan,
                            nan, nan, nan, nan, nan, nan, nan, 0)[:]
    r = liftoff_stride(state[0], state[1], state[2], action[0], ground, m_k, l0, g, rg2, d,
                       cap_factor, t_cap_fixed, kappa_lo, kappa_hi)
    out[0] = r.theta
    out[1] = r.l_dot
    out[2] = r.theta_dot
    return r[:]


@njit(cache=True)
def _liftoff_row(i, states, kappas, grounds, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                 kappa_lo, kappa_hi, out_state, out_code, out_t_stance, out_t_flight,
                 out_length, out_loss, out_spoke):
    """Row i of a batch: :func:`liftoff_stride` written into the output arrays."""
    r = liftoff_stride(states[i, 0], states[i, 1], states[i, 2], kappas[i], grounds[i], m_k,
                       l0, g, rg2, d, cap_factor, t_cap_fixed, kappa_lo, kappa_hi)
    out_code[i] = r.code
    out_state[i, 0] = r.theta
    out_state[i, 1] = r.l_dot
    out_state[i, 2] = r.theta_dot
    out_t_stance[i] = r.t_stance
    out_t_flight[i] = r.t_flight
    out_length[i] = r.stride_length
    out_loss[i] = r.loss
    out_spoke[i] = r.spoke


@njit(cache=True, parallel=True)
def liftoff_stride_batch(states, kappas, grounds, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                         kappa_lo, kappa_hi, out_state, out_code, out_t_stance, out_t_flight,
                         out_length, out_loss, out_spoke):
    """Rows of :func:`liftoff_stride` in parallel (prange); the same arithmetic per row."""
    for i in prange(states.shape[0]):
        _liftoff_row(i, states, kappas, grounds, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                     kappa_lo, kappa_hi, out_state, out_code, out_t_stance, out_t_flight,
                     out_length, out_loss, out_spoke)


@njit(cache=True)
def liftoff_stride_rows(states, kappas, grounds, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                        kappa_lo, kappa_hi, out_state, out_code, out_t_stance, out_t_flight,
                        out_length, out_loss, out_spoke):
    """Rows of :func:`liftoff_stride` one after the other (small batches)."""
    for i in range(states.shape[0]):
        _liftoff_row(i, states, kappas, grounds, m_k, l0, g, rg2, d, cap_factor, t_cap_fixed,
                     kappa_lo, kappa_hi, out_state, out_code, out_t_stance, out_t_flight,
                     out_length, out_loss, out_spoke)


# --- Python side -------------------------------------------------------------------------
_new_tuple = tuple.__new__  # a kernel result namedtuple from its plain tuple, no copy
_empty = np.empty


class SpokedRunner:
    """The d-spoke runner on the liftoff section (module docstring; docs/models.md,
    "Spoked runner").

    State ``(theta, l_dot, theta_dot)`` [rad, m/s, rad/s] at the liftoff of the stance
    spoke (θ in (0, π), l̇ > 0); action ``(kappa,)`` [-], the next spoke's stiffness
    scale, in :data:`KAPPA_RANGE` (1: passive).

    ``Stride.info``: ``stride_length`` [m] (hub, section to section), ``energy`` [J] of
    the new state (from the new ground; NaN on a failure), ``spoke`` (which spoke
    landed, 1 = the next one), ``impact_loss`` [J], ``liftoff`` (hub x, y, vx, vy
    relative to the new foot [m, m/s]) and ``result``, the kernel's named result
    :data:`SpokedStride` with everything else by name (``psi_td`` [rad], the landing
    spoke's angle; ``vx_td``, ``vy_td`` [m/s], the hub velocity just before touchdown;
    ``l_dot_td`` [m/s], ``theta_dot_td`` [rad/s] just after the impact; ``x_foot`` [m],
    the new foot relative to the old one; ``refinements``). ``t_flight`` is the flight
    before the stance (liftoff → touchdown).

    ``conserves_energy`` is True in the sense of :class:`~slip_envs.models.flywheel.
    FlywheelSLIP`: every periodic gait keeps E, and the touchdown loss is second order
    in the spin mismatch around one, so ∇E carries the family multiplier 1.
    """

    state_names = ("theta", "l_dot", "theta_dot")
    action_names = ("kappa",)
    conserves_energy = True

    def __init__(self, params: SpokedRunnerParams | None = None,
                 stance_time_cap: float | None = None) -> None:
        """``stance_time_cap`` [s]: a stance still running after it is ``no_liftoff``
        (default STANCE_CAP_HALF_PERIODS half periods of the κ-scaled spoke spring)."""
        if params is None:
            params = SpokedRunnerParams()
        if not isinstance(params, SpokedRunnerParams):
            raise ValueError(f"params must be a SpokedRunnerParams, got {type(params).__name__}")
        self.params = params
        self._mk = params.k / params.m
        self._rg2 = params.r_g * params.r_g
        self._J = params.l0 * params.l0 + self._rg2  # (m l0² + I)/m [m²]
        self._gl0 = params.g * params.l0
        if stance_time_cap is None:
            self._t_cap = 0.0
        else:
            cap = real_scalar(stance_time_cap, "stance_time_cap [s]")
            if cap <= 0.0:
                raise ValueError(f"stance_time_cap must be a finite time > 0 s, got {cap!r}")
            self._t_cap = cap
        _check_ratio(params, "k κ_max/m", self._mk * KAPPA_RANGE[1])
        self._kernel_params = (self._mk, params.l0, params.g, self._rg2, params.d,
                               STANCE_CAP_HALF_PERIODS, self._t_cap, KAPPA_RANGE[0],
                               KAPPA_RANGE[1])

    def __getstate__(self) -> dict[str, Any]:
        return {"params": self.params, "stance_time_cap": self._t_cap or None}

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__init__(d["params"], d["stance_time_cap"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    # --- inputs ---------------------------------------------------------------------------
    def _state(self, state: Any) -> np.ndarray:
        if type(state) is np.ndarray and state.shape == (3,) and state.dtype == np.float64:
            return state
        return real_array(state, "state", (3,), self.state_names)

    def _kappa(self, action: Any) -> float:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype == np.float64:
            return float(action[0])
        return float(real_array(action, "action", (1,), self.action_names)[0])

    def _raise(self, code: int, state: np.ndarray, kappa: float, ground: float) -> None:
        if code == BAD_STATE:
            raise ValueError(f"state (theta, l_dot, theta_dot) must be finite with theta in "
                             f"(0, pi) rad and l_dot > 0 m/s (a spoke extending as it lifts "
                             f"off), got {state.tolist()}")
        if code == BAD_ACTION:
            raise ValueError(f"kappa (stiffness scale of the next spoke) must be finite and in "
                             f"[{KAPPA_RANGE[0]}, {KAPPA_RANGE[1]}], got {kappa!r}")
        if code == BAD_GROUND:
            raise ValueError(f"ground must be a finite height [m], got {ground!r}")
        raise AssertionError(f"kernel input code {code} without a bad input")

    def _kernel(self, s: np.ndarray, kappa: float, ground: float) -> Any:
        p = self.params
        return liftoff_stride(s[0], s[1], s[2], kappa, ground, self._mk, p.l0, p.g, self._rg2,
                              p.d, STANCE_CAP_HALF_PERIODS, self._t_cap, KAPPA_RANGE[0],
                              KAPPA_RANGE[1])

    # --- the stride -----------------------------------------------------------------------
    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One liftoff-to-liftoff stride. Failures are data (``Stride.failure``).

        Fast path: float64 arrays and a float ground go straight to the compiled kernel
        (which checks finiteness, shapes and the ranges of θ, l̇ and κ); anything else is
        converted and checked first (:func:`~slip_envs.models.base.real_array`)."""
        if type(ground) is not float:
            ground = ground_height(ground)
        new_state = _empty(3)
        try:
            fields = liftoff_stride_arrays(state, action, ground, *self._kernel_params,
                                           new_state)
        except TypeError:  # not float64 arrays: convert (ints) or reject (bool, str, ...)
            fields = self._kernel(self._state(state), self._kappa(action), ground)[:]
            new_state[0] = fields[1]
            new_state[1] = fields[2]
            new_state[2] = fields[3]
        # the SpokedStride fields by name, unpacked in the namedtuple's order (cheaper than
        # reading the attributes of the rebuilt namedtuple)
        (code, theta, l_dot, theta_dot, t_stance, t_flight, spoke, _psi_td, _vx_td, _vy_td,
         _l_dot_td, _theta_dot_td, loss, x_lo, y_lo, vx_lo, vy_lo, _x_foot, stride_length,
         _refinements) = fields
        r = _new_tuple(SpokedStride, fields)
        m = self.params.m
        info = {"stride_length": stride_length, "energy": math.nan, "spoke": spoke,
                "impact_loss": m * loss, "liftoff": (x_lo, y_lo, vx_lo, vy_lo),
                "result": r}
        if code != CODE_OK:
            if code < 0:
                s = self._state(state)  # wrong shapes, dtypes and non-finite entries raise here
                self._raise(code, s, self._kappa(action), ground)
            return Stride(np.full(3, np.nan), FAILURE_CODES[code], t_stance, math.nan, info)
        energy = m * (0.5 * (l_dot * l_dot + self._J * theta_dot * theta_dot)
                      + self._gl0 * math.sin(theta))
        info["energy"] = energy
        if not (abs(energy) < math.inf and info["impact_loss"] < math.inf):
            # finite per unit mass (the kernel's units) but not in joules: a number
            # became infinite, so the stride fails (docs/models.md, failure names)
            return Stride(np.full(3, np.nan), "integration_failed", t_stance, math.nan, info)
        traj = None
        if record:
            traj = self._trajectory(self._state(state), self._kappa(action), ground, r)
        return Stride(new_state, None, t_stance, t_flight, info, traj)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled call (numba prange threads from PARALLEL_MIN_ROWS rows
        on); row i equals ``stride(states[i], actions[i], ground=grounds[i])`` bit for bit.
        ``info``: ``stride_length`` [m], ``impact_loss`` [J], ``spoke``. Invalid rows raise
        ValueError naming the row."""
        S = real_array(states, "states", (-1, 3), self.state_names)
        A = real_array(actions, "actions", (S.shape[0], 1), self.action_names)
        G = (np.zeros(S.shape[0]) if grounds is None
             else real_array(grounds, "grounds", (S.shape[0],)))
        bad = ~((S[:, 0] > 0.0) & (S[:, 0] < math.pi) & (S[:, 1] > 0.0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"states row {i}: theta must be in (0, pi) rad and l_dot > 0 m/s, "
                             f"got {S[i].tolist()}")
        bad = ~((A[:, 0] >= KAPPA_RANGE[0]) & (A[:, 0] <= KAPPA_RANGE[1]))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"actions row {i}: kappa must be in [{KAPPA_RANGE[0]}, "
                             f"{KAPPA_RANGE[1]}], got {A[i, 0]!r}")
        n = S.shape[0]
        p = self.params
        out = np.empty((n, 3))
        code = np.empty(n, dtype=np.int64)
        spoke = np.empty(n, dtype=np.int64)
        t_st, t_fl, length, loss = (np.empty(n) for _ in range(4))
        kernel = liftoff_stride_batch if n >= PARALLEL_MIN_ROWS else liftoff_stride_rows
        kernel(S, np.ascontiguousarray(A[:, 0]), G, self._mk, p.l0, p.g, self._rg2, p.d,
               STANCE_CAP_HALF_PERIODS, self._t_cap, KAPPA_RANGE[0], KAPPA_RANGE[1], out, code,
               t_st, t_fl, length, loss, spoke)
        with np.errstate(over="ignore", invalid="ignore"):
            loss_j = p.m * loss
            energy_j = p.m * (0.5 * (out[:, 1] ** 2 + self._J * out[:, 2] ** 2)
                              + self._gl0 * np.sin(out[:, 0]))
        fail_overflowed_rows(code, out, t_fl, energy_j, loss_j)
        ok = code == CODE_OK
        return StrideBatch(out, code, t_st, np.where(ok, t_fl, np.nan),
                           {"stride_length": np.where(ok, length, np.nan),
                            "impact_loss": loss_j, "spoke": spoke})

    # --- energy ---------------------------------------------------------------------------
    def energy(self, state: Any) -> float:
        """E = ½ m (l̇² + l0² θ̇²) + ½ I θ̇² + m g l0 sin θ [J] at a liftoff (from the ground
        the spoke stood on)."""
        th, ld, thd = self._state(state).tolist()
        p = self.params
        return p.m * (0.5 * (ld * ld + (p.l0 * p.l0 + self._rg2) * thd * thd)
                      + p.g * p.l0 * math.sin(th))

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(θ, l̇, θ̇) = (m g l0 cos θ, m l̇, (m l0² + I) θ̇)."""
        th, ld, thd = self._state(state).tolist()
        p = self.params
        return np.array([p.m * p.g * p.l0 * math.cos(th), p.m * ld,
                         p.m * (p.l0 * p.l0 + self._rg2) * thd])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with coordinate ``index`` (0: θ, on the same side of π/2; 1: l̇ > 0;
        2: θ̇, same sign) set so that its energy is ``energy`` [J]; ValueError if none."""
        x = self._state(state).copy()
        E = real_scalar(energy, "energy [J]") / self.params.m
        p = self.params
        J = p.l0 * p.l0 + self._rg2
        i = int(index)
        if i == 0:
            sn = (E - 0.5 * (x[1] ** 2 + J * x[2] ** 2)) / (p.g * p.l0)
            if not 0.0 < sn <= 1.0:
                raise ValueError(f"no leg angle gives energy {energy} J with the rates of "
                                 f"{x.tolist()}")
            a = math.asin(sn)
            x[0] = a if x[0] <= 0.5 * math.pi else math.pi - a
            return x
        ke = E - p.g * p.l0 * math.sin(x[0])
        if i == 1:
            r = 2.0 * (ke - 0.5 * J * x[2] ** 2)
            if not r > 0.0:
                raise ValueError(f"energy {energy} J leaves no positive l_dot at {x.tolist()}")
            x[1] = math.sqrt(r)
            return x
        if i == 2:
            r = 2.0 * (ke - 0.5 * x[1] ** 2) / J
            if r < 0.0:
                raise ValueError(f"energy {energy} J is too low for {x.tolist()}")
            x[2] = math.copysign(math.sqrt(r), x[2] if x[2] != 0.0 else 1.0)
            return x
        raise ValueError(f"index must be 0 (theta), 1 (l_dot) or 2 (theta_dot), got {index!r}")

    def rolling_energy(self, speed: float) -> float:
        """E [J] of the hub at height l0 rolling at ``speed`` [m/s] with matched spin
        speed/l0: m g l0 + ½ (m + I/l0²) speed². A convenient energy label."""
        p = self.params
        return p.m * (p.g * p.l0 + 0.5 * (1.0 + self._rg2 / p.l0 ** 2) * speed * speed)

    # --- symmetric gaits ------------------------------------------------------------------
    def flight_turn(self, theta: float) -> float:
        """Body turn in flight [rad] of a symmetric gait that lifts off at θ:
        2π/d − (2θ − π) (the stance sweeps 2θ − π of the spacing)."""
        return self.params.spacing - (2.0 * theta - math.pi)

    def symmetric_state(self, theta: float, theta_dot: float) -> np.ndarray:
        """The liftoff state (θ, l̇, θ̇) whose flight is symmetric: the next spoke lands
        at π − θ with the hub at the liftoff height, after the body turned by
        :meth:`flight_turn` at the rate θ̇ (time 2 v_y/g). Its touchdown is lossless (the
        mirror of the liftoff). ValueError if θ ∉ (π/2, π/2 + π/d) or θ̇ <= 0."""
        p = self.params
        phi = self.flight_turn(theta)
        if not (0.5 * math.pi < theta < math.pi and phi > 0.0 and theta_dot > 0.0):
            raise ValueError(f"a symmetric liftoff needs theta in (pi/2, pi/2 + pi/d) and "
                             f"theta_dot > 0, got {theta!r}, {theta_dot!r}")
        vy = p.g * phi / (2.0 * theta_dot)
        l_dot = (vy - p.l0 * theta_dot * math.cos(theta)) / math.sin(theta)
        return np.array([theta, l_dot, theta_dot])

    def symmetric_spins(self, theta: float, energy: float) -> tuple[float, float]:
        """The two spins θ̇ [rad/s] (slow: high flight; fast: flat) of the symmetric
        liftoff states at θ with energy ``energy`` [J] (NaN, NaN if the energy is below
        their minimum)."""
        p = self.params
        J = p.l0 * p.l0 + self._rg2
        sn, cs = math.sin(theta), math.cos(theta)
        phi = self.flight_turn(theta)
        a = p.g * phi / (2.0 * sn)  # l̇ = a/θ̇ + b θ̇
        b = -p.l0 * cs / sn
        target = 2.0 * (energy / p.m - p.g * p.l0 * sn)
        # 2 KE/m = (a/w + b w)^2 + J w^2 = a²/w² + 2ab + (b² + J) w²; in z = w²:
        # (b² + J) z² + (2ab − target) z + a² = 0
        A = b * b + J
        B = 2.0 * a * b - target
        C = a * a
        disc = B * B - 4.0 * A * C
        if not (disc >= 0.0 and B < 0.0):
            return math.nan, math.nan
        sq = math.sqrt(disc)
        z_big = (-B + sq) / (2.0 * A)
        z_small = C / (A * z_big)
        return math.sqrt(z_small), math.sqrt(z_big)

    # --- nominal gait ---------------------------------------------------------------------
    NOMINAL_SPEED = 5.0  #: rolling speed [m/s] that sets the nominal energy (rolling_energy)

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """A periodic passive gait (κ = 1) of these parameters: the symmetric gait on the
        fast branch at the energy ``rolling_energy(NOMINAL_SPEED)``, by a secant search on
        θ along the symmetric states of that energy. ValueError if none is found."""
        E = self.rolling_energy(self.NOMINAL_SPEED)
        return self.periodic_symmetric(E, branch=1), np.array([1.0])

    def periodic_symmetric(self, energy: float, branch: int = 1, kappa: float = 1.0
                           ) -> np.ndarray:
        """A symmetric periodic gait of energy ``energy`` [J] on ``branch`` (0: slow spin,
        1: fast) at stiffness scale κ: the root of θ' − θ along the symmetric states,
        bracketed on a grid of θ in (π/2, π/2 + π/d) and refined by the secant method.
        ValueError if there is none."""
        act = np.array([float(kappa)])
        lo, hi = 0.5 * math.pi, 0.5 * math.pi + math.pi / self.params.d

        def state_at(th):
            w = self.symmetric_spins(th, energy)[branch]
            return None if not math.isfinite(w) else self.symmetric_state(th, w)

        def res(th):
            x = state_at(th)
            if x is None:
                return math.nan, x
            s = self.stride(x, act)
            return (s.state[0] - th if s.failure is None else math.nan), x

        grid = np.linspace(lo, hi, 26)[1:-1]
        vals = [res(t)[0] for t in grid]
        for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
            if math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0.0:
                for _ in range(60):  # bisection on the bracket, then the secant
                    mid = 0.5 * (a + b)
                    fm, xm = res(mid)
                    if not math.isfinite(fm):
                        break
                    if fa * fm <= 0.0:
                        b, fb = mid, fm
                    else:
                        a, fa = mid, fm
                    if b - a <= 1e-13:
                        return xm
                c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
                return res(c)[1]
        raise ValueError(f"no symmetric periodic gait at energy {energy} J on branch {branch} "
                         f"for {self.params}")

    # --- recording ------------------------------------------------------------------------
    def _trajectory(self, s: np.ndarray, kappa: float, ground: float, r: Any) -> Trajectory:
        """World frame with the old foot at (0, 0); the body angle ``phi`` is the angle of
        the spoke that lifted off at the section (the landing spoke is phi − 2π·spoke/d)."""
        p = self.params
        th, ld, thd = s.tolist()
        c, sn = math.cos(th), math.sin(th)
        x0, y0 = -p.l0 * c, p.l0 * sn
        vx, vy = -ld * c + p.l0 * thd * sn, ld * sn + p.l0 * thd * c
        t_td = r.t_flight
        flight = flight_samples(0.0, t_td, x0, y0, vx, vy, th, thd, p.g)
        offset = r.spoke * p.spacing
        imp = impact(-p.l0 * math.cos(r.psi_td), p.l0 * math.sin(r.psi_td), r.vx_td, r.vy_td,
                     thd, p.l0, self._rg2)
        stance_q = stance_trajectory(r.x_foot, ground, (-p.l0 * math.cos(r.psi_td),
                                                        p.l0 * math.sin(r.psi_td), imp.vx,
                                                        imp.vy),
                                     r.t_stance, self._mk * kappa, p.l0, p.g, self._rg2,
                                     phi_offset=offset)
        t = np.concatenate([np.linspace(0.0, t_td, len(flight)),
                            np.linspace(t_td, t_td + r.t_stance, len(stance_q))])
        phase = np.concatenate([np.zeros(len(flight)), np.ones(len(stance_q))])
        traj = Trajectory(t=t, q=np.vstack([flight, stance_q]), names=REC_NAMES, phase=phase,
                          foot=(float(r.x_foot), float(ground)),
                          events={"touchdown": float(t_td), "liftoff": float(t_td + r.t_stance)})
        traj.ground = float(ground)
        traj.spoke = int(r.spoke)
        traj.spacing = p.spacing
        return traj
