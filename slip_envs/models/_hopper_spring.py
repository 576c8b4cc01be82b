"""The spring hopper (notes §2.1, §4.1, after Cham): a leg spring and damper plus an
open-loop actuator force.

With z = y − (l0 + ground) the leg compression (z ≤ 0 in stance),

    stance:  z̈ = −ω_n² z − 2 ζ ω_n ż − g + f_on/m,    flight: z̈ = −g,

the actuator force f_on = f from maximum compression (ż = 0) until liftoff, 0 before.
Touchdown when the foot reaches the ground at rest length (z = 0 descending), liftoff
when the leg is back at rest length (z = 0 rising). Every phase is an underdamped
linear ODE, solved in closed form with exact event times: maximum compression from an
arctangent, liftoff (and a leg collapse) by a safeguarded Newton iteration on a
monotone branch. The leg force F = m(−ω_n² z − 2 ζ ω_n ż) + f_on may turn negative just
before liftoff when damping dominates; as in the notes, liftoff is the return to rest
length, not F = 0 (``info["liftoff_force"]`` = f − 2 m ζ ω_n ẏ_lo reports it).

Events, the first in time decides the stride (docs/models.md failure vocabulary):

* ``no_flight``: the liftoff state has ẏ ≤ 0, or the leg reaches rest length with
  ẏ = 0 (a tangent touch);
* ``no_touchdown``: the apex l0 + ẏ²/(2g) is not above the next ground's touchdown
  height l0 + ground (the foot would start below the ground, or meet it at rest);
* ``fell``: the leg collapses, leg length ≤ :data:`COLLAPSE_FRACTION` l0 (t_stance is
  the time of the collapse);
* ``no_liftoff``: the actuator cannot bring the leg back to rest length (its first
  rebound peak stays below it, and every later one is lower). The stance then runs
  to the stance time cap, :data:`STANCE_CAP_DAMPED_PERIODS` damped leg periods, which is
  t_stance. A stance that lifts off always ends within one damped period (at most half a
  period to maximum compression, half a period up), so the cap never cuts a liftoff
  short;
* ``integration_failed``: non-finite numbers (e.g. a state so large that its energy
  overflows, as a huge action's can: the Magnus steps' exponentials scale by the pitch
  block alone, so such a stride ends in a few dozen steps), a Newton iteration that does
  not converge, or the pitch integrator's bounded refinement (continuous control,
  MAGNUS_MAX_STEPS = 6000 steps per stance phase, ~4 ms) exhausted, or a pitch beyond
  1e300 in stance.

Pitch, by class:

* :class:`SpringHopper` (discrete control, Δx held): the pitch map is exactly linear in
  (θ, θ̇, Δx) for a given vertical motion, θ̇' = θ̇ − (Δx/I) ∫F dt and θ' = θ + θ̇ T −
  (Δx/I) ∫(t_s − τ)F dτ, both impulses from impulse balance (m ÿ = F − m g). All
  closed form, and so is the exact Jacobian (:meth:`SpringHopper.linearize`).
* :class:`SpringHopperContinuous` (Δx(t) = u + kp θ + kd θ̇ in stance): the pitch ODE
  is linear with the known F(t) of each stance phase, integrated by adaptive
  sixth-order Magnus steps (:func:`slip_envs.models._hopper_pitch.pitch_phase`).
"""
from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit, prange

from slip_envs.models._hopper_base import Hopper, HopperParams, compiled_entry, run_batch
from slip_envs.models._hopper_pitch import (
    ForceProfile,
    PitchLaw,
    force,
    growth_potential,
    pitch_phase,
    uses_foot_coordinates,
)
from slip_envs.models.base import (
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    FAILURE_CODES,
    Stride,
    StrideBatch,
    Trajectory,
    real_scalar,
)

#: the leg collapses (``fell``) when its length is at most this fraction of l0 [-]
COLLAPSE_FRACTION = 0.05
#: the stance time cap, in damped leg periods 2π/(ω_n sqrt(1 − ζ²)) [-]
STANCE_CAP_DAMPED_PERIODS = 3.0
#: event Newton iterations: at most this many [-], stopping after a step below
#: NEWTON_RTOL half damped periods [-] (quadratic convergence: error ~ 1e-20)
NEWTON_MAX_ITER = 60
NEWTON_RTOL = 1e-10
#: record=True: samples in flight and in each stance phase [-]
N_RECORD_FLIGHT = 80
N_RECORD_STANCE = 80
#: vertical fixed point search (nominal_state): liftoff speeds scanned, geometrically
#: spaced on [VERTICAL_SCAN_MIN, VERTICAL_SCAN_MAX] [m/s]
VERTICAL_SCAN_MIN = 1e-4
VERTICAL_SCAN_MAX = 30.0
VERTICAL_SCAN_POINTS = 400


# ---------------------------------------------------------------------------------
# compiled vertical motion
# ---------------------------------------------------------------------------------
class SpringLeg(NamedTuple):
    """The spring hopper's constants, as compiled code uses them."""

    g: float  #: [m/s²]
    omega2: float  #: ω_n² [1/s²]
    sigma: float  #: ζ ω_n [1/s]
    omega_d: float  #: ω_n sqrt(1 − ζ²) [rad/s]
    mass: float  #: [kg]
    f: float  #: actuator force [N]
    l0: float  #: [m]
    z_collapse: float  #: compression at which the leg collapses, −(1 − 0.05) l0 [m]
    t_cap: float  #: stance time cap [s]


class SpringVertical(NamedTuple):
    """The vertical motion of one stride from liftoff (NaN where not reached)."""

    code: int
    t_flight: float  #: liftoff to touchdown [s]
    v_td: float  #: touchdown speed, downward [m/s]
    t_c: float  #: touchdown to maximum compression [s]
    z_c: float  #: maximum compression (< 0) [m]
    t_rise: float  #: maximum compression to liftoff [s]
    t_stance: float  #: touchdown to liftoff, or to the failure event [s]
    v_lo: float  #: liftoff speed [m/s]


class Crossing(NamedTuple):
    converged: bool
    t: float  #: [s]


class SpringRow(NamedTuple):
    """One spring-mode stride (NaN where unknown)."""

    code: int
    theta: float  #: [rad]
    theta_dot: float  #: [rad/s]
    y_dot: float  #: liftoff speed [m/s]
    t_flight: float  #: [s]
    t_stance: float  #: [s]
    t_max_compression: float  #: [s]
    z_c: float  #: [m]
    impulse: float  #: ∫F dt [N s]
    impulse_moment: float  #: ∫(t_s − τ)F dτ [N s²]
    energy: float  #: ½ m ẏ'² + ½ I θ̇'² + m g l0 [J]
    liftoff_force: float  #: f − 2 m ζ ω_n ẏ' [N]
    apex_height: float  #: l0 + ẏ²/(2g) above the last ground [m]
    pitch_steps: int  #: Magnus steps of the continuous pitch control (0 if discrete)


@njit(cache=True)
def spring_leg(g: float, omega_n: float, zeta: float, f: float, m: float, l0: float
               ) -> SpringLeg:
    wd = omega_n * math.sqrt(1.0 - zeta * zeta)
    return SpringLeg(g, omega_n * omega_n, zeta * omega_n, wd, m, f, l0,
                     -(1.0 - COLLAPSE_FRACTION) * l0,
                     STANCE_CAP_DAMPED_PERIODS * 2.0 * math.pi / wd)


@njit(cache=True)
def passive_motion(v_td: float, leg: SpringLeg) -> ForceProfile:
    """Touchdown to maximum compression: z(0) = 0, ż(0) = −v_td, no actuator."""
    w0 = leg.g / leg.omega2
    return ForceProfile(-w0, w0, (-v_td + leg.sigma * w0) / leg.omega_d, leg.sigma,
                        leg.omega_d, leg.omega2, leg.mass, 0.0)


@njit(cache=True)
def actuated_motion(z_c: float, leg: SpringLeg) -> ForceProfile:
    """Maximum compression to liftoff: z(0) = z_c, ż(0) = 0, actuator force f on."""
    z2 = (leg.f / leg.mass - leg.g) / leg.omega2
    u0 = z_c - z2
    return ForceProfile(z2, u0, leg.sigma / leg.omega_d * u0, leg.sigma, leg.omega_d,
                        leg.omega2, leg.mass, leg.f)


class LegState(NamedTuple):
    z: float  #: compression [m]
    z_dot: float  #: compression rate [m/s]


@njit(cache=True)
def leg_state(t: float, fp: ForceProfile) -> LegState:
    """z(t) and ż(t) together (one exp, cos and sin)."""
    e = math.exp(-fp.sigma * t)
    c = math.cos(fp.omega_d * t)
    s = math.sin(fp.omega_d * t)
    return LegState(fp.z_rest + e * (fp.amp_cos * c + fp.amp_sin * s),
                    e * ((fp.amp_sin * fp.omega_d - fp.sigma * fp.amp_cos) * c
                         - (fp.amp_cos * fp.omega_d + fp.sigma * fp.amp_sin) * s))


@njit(cache=True)
def crossing(fp: ForceProfile, target: float, lo: float, hi: float, rising: bool,
             scale: float) -> Crossing:
    """The time in [lo, hi] where z(t) = target, z monotone there (rising or not):
    Newton safeguarded by bisection; converged after a step below NEWTON_RTOL·scale."""
    t = 0.5 * (lo + hi)
    for _ in range(NEWTON_MAX_ITER):
        q = leg_state(t, fp)
        h = q.z - target
        dh = q.z_dot
        if (h < 0.0) == rising:
            lo = t
        else:
            hi = t
        if dh != 0.0 and (dh > 0.0) == rising:
            step = h / dh
            if abs(step) <= NEWTON_RTOL * scale:  # (kept in the bracket against round-off)
                return Crossing(True, min(max(t - step, lo), hi))
            t_new = t - step
        else:
            t_new = 0.5 * (lo + hi)
        if not lo < t_new < hi:  # Newton left the bracket: bisect
            t_new = 0.5 * (lo + hi)
        t = t_new
    return Crossing(False, t)


@njit(cache=True)
def touchdown_speed(v0: float, ground: float, g: float) -> float:
    """|ż| at the next touchdown height, sqrt(v0² − 2 g ground) without overflow;
    NaN if the apex is not above it (no touchdown)."""
    if ground > 0.0:
        s = math.sqrt(2.0 * g * ground)
        if not v0 > s:
            return math.nan
        return math.sqrt((v0 - s) * (v0 + s))
    return math.hypot(v0, math.sqrt(-2.0 * g * ground))


@njit(cache=True)
def spring_vertical(v0: float, ground: float, leg: SpringLeg) -> SpringVertical:
    """The vertical motion of one stride from liftoff at speed v0 [m/s], events in the
    order they happen (module docstring)."""
    nan = math.nan
    if not v0 > 0.0:
        return SpringVertical(CODE_NO_FLIGHT, nan, nan, nan, nan, nan, nan, nan)
    v_td = touchdown_speed(v0, ground, leg.g)
    if not v_td > 0.0:
        return SpringVertical(CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, nan)
    t_f = (v0 + v_td) / leg.g
    half = math.pi / leg.omega_d
    # passive phase: to the first zero of ż (in (0, half])
    fp1 = passive_motion(v_td, leg)
    p = -v_td  # ż(t) e^{σt} = p cos(ω_d t) + q sin(ω_d t)
    q = -(leg.g - leg.sigma * v_td) / leg.omega_d
    x = math.atan2(-p, q) % math.pi
    if x <= 0.0:
        x += math.pi
    t_c = x / leg.omega_d
    z_c = leg_state(t_c, fp1).z
    if z_c <= leg.z_collapse:
        c = crossing(fp1, leg.z_collapse, 0.0, t_c, False, half)
        code = CODE_FELL if c.converged else CODE_INTEGRATION_FAILED
        return SpringVertical(code, t_f, v_td, nan, nan, nan, c.t, nan)
    # actuated phase: z = z2 + u0 e^{−σt}(cos + (σ/ω_d) sin), first peak after half
    fp2 = actuated_motion(z_c, leg)
    z_next = fp2.z_rest - fp2.amp_cos * math.exp(-leg.sigma * half)
    # (z_c lies below the passive equilibrium −g/ω², hence below z2 for f >= 0: the leg
    # rises from maximum compression, and its lowest point in stance is z_c)
    if not (fp2.amp_cos < 0.0 and z_next > 0.0):
        if z_next == 0.0:  # rest length reached at rest
            return SpringVertical(CODE_NO_FLIGHT, t_f, v_td, t_c, z_c, half, t_c + half, nan)
        # the rebound peaks below rest length, every later peak lower: no liftoff ever
        return SpringVertical(CODE_NO_LIFTOFF, t_f, v_td, t_c, z_c, nan, leg.t_cap, nan)
    c = crossing(fp2, 0.0, 0.0, half, True, half)
    if not c.converged:
        return SpringVertical(CODE_INTEGRATION_FAILED, t_f, v_td, t_c, z_c, nan, nan, nan)
    v_lo = leg_state(c.t, fp2).z_dot
    if not v_lo > 0.0:
        return SpringVertical(CODE_NO_FLIGHT, t_f, v_td, t_c, z_c, c.t, t_c + c.t, nan)
    return SpringVertical(CODE_OK, t_f, v_td, t_c, z_c, c.t, t_c + c.t, v_lo)


@njit(cache=True)
def _row(code: int, theta: float, theta_dot: float, v0: float, vert: SpringVertical,
         leg: SpringLeg, inertia: float, steps: int, t_event: float) -> SpringRow:
    """Assemble a SpringRow: impulses, energy and liftoff force from the vertical motion;
    any non-finite number of a successful stride makes it integration_failed. On a
    failure, ``t_event`` is the time from touchdown to the failure event [s]."""
    nan = math.nan
    m = leg.mass
    apex = leg.l0 + 0.5 * v0 * v0 / leg.g
    if code != CODE_OK:
        return SpringRow(code, nan, nan, nan, nan, t_event, vert.t_c, vert.z_c,
                         nan, nan, nan, nan, apex, steps)
    t_s = vert.t_stance
    # impulse balance, m ÿ = F − m g, with the same height at touchdown and liftoff
    imp = m * (vert.v_lo + vert.v_td) + m * leg.g * t_s
    mom = m * vert.v_td * t_s + 0.5 * m * leg.g * t_s * t_s
    energy = (0.5 * m * vert.v_lo * vert.v_lo + 0.5 * inertia * theta_dot * theta_dot
              + m * leg.g * leg.l0)
    lift_force = leg.f - 2.0 * m * leg.sigma * vert.v_lo
    total = (theta + theta_dot + vert.v_lo + vert.t_flight + t_s + imp + mom + energy
             + lift_force + apex)
    if not total - total == 0.0:  # a NaN or inf somewhere (or finite values whose sum
        for v in (theta, theta_dot, vert.v_lo, vert.t_flight, t_s, imp, mom, energy,
                  lift_force, apex):  # overflows: check one by one)
            if not math.isfinite(v):
                return SpringRow(CODE_INTEGRATION_FAILED, nan, nan, nan, nan, t_s, vert.t_c,
                                 vert.z_c, nan, nan, nan, nan, apex, steps)
    return SpringRow(CODE_OK, theta, theta_dot, vert.v_lo, vert.t_flight, t_s, vert.t_c,
                     vert.z_c, imp, mom, energy, lift_force, apex, steps)


@njit(cache=True)
def discrete_row(theta: float, theta_dot: float, v0: float, dx: float, ground: float,
                 leg: SpringLeg, inertia: float) -> SpringRow:
    """One stride with Δx held through stance: the pitch from the two impulses."""
    vert = spring_vertical(v0, ground, leg)
    if vert.code != CODE_OK:
        return _row(vert.code, 0.0, 0.0, v0, vert, leg, inertia, 0, vert.t_stance)
    m = leg.mass
    t_s = vert.t_stance
    imp = m * (vert.v_lo + vert.v_td) + m * leg.g * t_s
    mom = m * vert.v_td * t_s + 0.5 * m * leg.g * t_s * t_s
    th1 = theta + theta_dot * (vert.t_flight + t_s) - dx * mom / inertia
    om1 = theta_dot - dx * imp / inertia
    return _row(CODE_OK, th1, om1, v0, vert, leg, inertia, 0, math.nan)


@njit(cache=True)
def growth_after(duration: float, fp: ForceProfile, t_next: float, next_fp: ForceProfile,
                 law: PitchLaw) -> float:
    """``growth_after`` of a phase followed by the last one (``next_fp`` for ``t_next``):
    the next phase's growth potential, computed only where the phase is integrated on
    the foot coordinates (0 otherwise: unused)."""
    if not uses_foot_coordinates(duration, fp, law):
        return 0.0
    return growth_potential(t_next, next_fp, law.g, law.kd)


@njit(cache=True)
def continuous_row(theta: float, theta_dot: float, v0: float, ground: float, leg: SpringLeg,
                   law: PitchLaw) -> SpringRow:
    """One stride with Δx(t) = u + kp θ + kd θ̇ in stance (u = law.u, the action):
    Magnus steps per stance phase."""
    vert = spring_vertical(v0, ground, leg)
    if vert.code != CODE_OK:
        return _row(vert.code, 0.0, 0.0, v0, vert, leg, law.inertia, 0, vert.t_stance)
    th_td = theta + theta_dot * vert.t_flight
    none = np.empty(0)  # no dense output
    passive = passive_motion(vert.v_td, leg)
    rise = actuated_motion(vert.z_c, leg)
    a = pitch_phase(th_td, theta_dot, vert.t_c, passive, law,
                    none, none, none,
                    growth_after(vert.t_c, passive, vert.t_rise, rise, law))
    if a.code != CODE_OK:
        return _row(a.code, 0.0, 0.0, v0, vert, leg, law.inertia, a.steps, a.t_reached)
    b = pitch_phase(a.theta, a.theta_dot, vert.t_rise, rise, law, none, none, none)
    return _row(b.code, b.theta, b.theta_dot, v0, vert, leg, law.inertia, a.steps + b.steps,
                vert.t_c + b.t_reached)


@njit(cache=True, parallel=True)
def spring_batch(states: np.ndarray, actions: np.ndarray, grounds: np.ndarray, leg: SpringLeg,
                 law: PitchLaw, continuous: bool, out_state: np.ndarray, out_code: np.ndarray,
                 out_t_stance: np.ndarray, out_t_flight: np.ndarray, out_t_c: np.ndarray,
                 out_z_c: np.ndarray, out_impulse: np.ndarray, out_moment: np.ndarray,
                 out_energy: np.ndarray, out_lift_force: np.ndarray, out_apex: np.ndarray,
                 out_steps: np.ndarray) -> None:
    """:func:`discrete_row` or :func:`continuous_row` for every row, in parallel."""
    for i in prange(states.shape[0]):
        if continuous:
            r = continuous_row(states[i, 0], states[i, 1], states[i, 2], grounds[i], leg,
                               PitchLaw(law.inertia, actions[i, 0], law.kp, law.kd,
                                        law.unit_rate, law.g))
        else:
            r = discrete_row(states[i, 0], states[i, 1], states[i, 2], actions[i, 0],
                             grounds[i], leg, law.inertia)
        out_state[i, 0] = r.theta
        out_state[i, 1] = r.theta_dot
        out_state[i, 2] = r.y_dot
        out_code[i] = r.code
        out_t_stance[i] = r.t_stance
        out_t_flight[i] = r.t_flight
        out_t_c[i] = r.t_max_compression
        out_z_c[i] = r.z_c
        out_impulse[i] = r.impulse
        out_moment[i] = r.impulse_moment
        out_energy[i] = r.energy
        out_lift_force[i] = r.liftoff_force
        out_apex[i] = r.apex_height
        out_steps[i] = r.pitch_steps


# Python entry points: compiled results cross into Python as plain tuples (numba boxes a
# plain tuple ~3x faster than a named tuple) and are named again there (_named_row).
@njit(cache=True)
def _discrete_entry(theta: float, theta_dot: float, v0: float, dx: float, ground: float,
                    g: float, omega_n: float, zeta: float, f: float, m: float, l0: float,
                    inertia: float) -> tuple:
    return discrete_row(theta, theta_dot, v0, dx, ground,
                        spring_leg(g, omega_n, zeta, f, m, l0), inertia)[:]


@njit(cache=True)
def _continuous_entry(theta: float, theta_dot: float, v0: float, dx: float, ground: float,
                      g: float, omega_n: float, zeta: float, f: float, m: float, l0: float,
                      inertia: float, kp: float, kd: float, unit_rate: float) -> tuple:
    return continuous_row(theta, theta_dot, v0, ground, spring_leg(g, omega_n, zeta, f, m, l0),
                          PitchLaw(inertia, dx, kp, kd, unit_rate, g))[:]


#: a compiled row's plain tuple named again (SpringRow._make without its checks)
def _named_row(raw: tuple) -> SpringRow:
    return tuple.__new__(SpringRow, raw)


@njit(cache=True)
def _vertical_entry(v0: float, ground: float, leg: SpringLeg) -> tuple:
    return spring_vertical(v0, ground, leg)[:]


# ---------------------------------------------------------------------------------
# the models
# ---------------------------------------------------------------------------------
class _SpringBase(Hopper):
    """The shared part of both spring-mode classes: state (θ, θ̇, ẏ) at liftoff [rad,
    rad/s, m/s]; the vertical motion; batches; records; the vertical fixed point.

    ``stride(state, action, ground=0.0, record=False)``: ``ground`` is the next stance's
    ground height relative to the last one [m]. Besides the shared keys, ``Stride.info``
    holds t_max_compression [s], the compression z_c [m], liftoff_force [N] and
    pitch_steps [-] (Magnus steps of continuous control; 0 for discrete). With
    ``record=True`` the trajectory also covers failed strides whose stance began
    (``fell``: up to the collapse; ``no_liftoff``: up to the stance time cap, the leg
    settling on its spring).
    """

    state_names = ("theta", "theta_dot", "y_dot")
    row_cost_us: ClassVar[float]  #: compiled work per stride_batch row [µs]

    def __init__(self, params: HopperParams | None = None) -> None:
        super().__init__(params)
        p = self.params
        self.leg = spring_leg(p.g, p.omega_n, p.zeta, p.f, p.m, p.l0)
        #: the stance gains of Δx(t) = u + kp θ + kd θ̇ (0 for discrete control)
        self._kp, self._kd = (p.kp, p.kd) if p.pitch_control == "continuous" else (0.0, 0.0)
        self._unit_rate = math.sqrt(p.g / p.l0)  # natural unit of θ̇ [1/s]
        kernel, self._consts = self._entry_and_consts()
        self._entry = compiled_entry(kernel, 0.0, 0.0, 1.0, 0.0, 0.0, *self._consts)

    @property
    def stance_time_cap(self) -> float:
        """The stance time cap [s] (module docstring): the t_stance of ``no_liftoff``."""
        return self.leg.t_cap

    def _liftoff_speed_of(self, x: list[float]) -> float:
        return x[2]

    def _entry_and_consts(self) -> tuple[Any, tuple[float, ...]]:
        """The compiled stride of this pitch control, and its constant arguments after
        (θ, θ̇, ẏ, Δx, ground)."""
        raise NotImplementedError

    def __getstate__(self) -> dict[str, Any]:
        return {"params": self.params}  # compiled entry points do not pickle

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["params"])

    def _row(self, x: list[float], u: float, ground: float) -> SpringRow:
        """The compiled stride from checked inputs."""
        return _named_row(self._entry(x[0], x[1], x[2], u, ground, *self._consts))

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride from liftoff to liftoff; see the module docstring."""
        x, u = self._read(state, action)
        if type(ground) is not float or ground - ground != 0.0:  # not a finite float
            ground = self._read_ground(ground)
        r = _named_row(self._entry(x[0], x[1], x[2], u, ground, *self._consts))
        info = {"dx": u, "energy": r.energy, "impulse": r.impulse,
                "impulse_moment": r.impulse_moment, "apex_height": r.apex_height,
                "stride_length": 0.0, "t_max_compression": r.t_max_compression,
                "z_c": r.z_c, "liftoff_force": r.liftoff_force, "pitch_steps": r.pitch_steps}
        if r.code != CODE_OK:
            out = Stride(np.full(3, math.nan), FAILURE_CODES[r.code], r.t_stance, math.nan,
                         info)
            if record and r.code in (CODE_FELL, CODE_NO_LIFTOFF):
                out.trajectory = self._record(x, u, ground)
            return out
        out = Stride(np.array((r.theta, r.theta_dot, r.y_dot)), None, r.t_stance, r.t_flight,
                     info)
        if record:
            out.trajectory = self._record(x, u, ground)
        return out

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled, parallel call; row i is bit-identical to
        ``stride(states[i], actions[i], ground=grounds[i])``.

        ``info`` keys (arrays of N, NaN where unknown): dx [m], energy [J], impulse
        [N s], impulse_moment [N s^2], apex_height [m], stride_length [m],
        t_max_compression [s], z_c [m], liftoff_force [N], pitch_steps [-] (Magnus
        steps of continuous control, 0 for discrete).
        """
        X, U, G = self._read_batch(states, actions, grounds)
        n = X.shape[0]
        state = np.empty((n, 3))
        code, steps = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        arrays = {k: np.empty(n) for k in ("t_stance", "t_flight", "t_max_compression", "z_c",
                                           "impulse", "impulse_moment", "energy",
                                           "liftoff_force", "apex_height")}
        p = self.params
        law = PitchLaw(p.I, 0.0, self._kp, self._kd, self._unit_rate, p.g)  # u: each row's action
        run_batch(spring_batch, n, self.row_cost_us, X, U, G, self.leg, law,
                  p.pitch_control == "continuous", state, code, arrays["t_stance"], arrays["t_flight"], arrays["t_max_compression"],
                     arrays["z_c"], arrays["impulse"], arrays["impulse_moment"],
                     arrays["energy"], arrays["liftoff_force"], arrays["apex_height"], steps)
        info = {"dx": U[:, 0].copy(), "stride_length": np.zeros(n), "pitch_steps": steps,
                **{k: arrays[k] for k in ("energy", "impulse", "impulse_moment",
                                          "apex_height", "t_max_compression", "z_c",
                                          "liftoff_force")}}
        return StrideBatch(state, code, arrays["t_stance"], arrays["t_flight"], info)

    # ---- the vertical motion ---------------------------------------------------------
    def vertical(self, y_dot: float, ground: float = 0.0) -> SpringVertical:
        """The vertical motion of a stride from liftoff speed ``y_dot`` [m/s] (the pitch
        does not affect it): :class:`SpringVertical`."""
        return SpringVertical._make(_vertical_entry(real_scalar(y_dot, "y_dot"),
                                                    real_scalar(ground, "ground"), self.leg))

    def vertical_fixed_point(self) -> float:
        """The liftoff speed ẏ* [m/s] of the stable vertical limit cycle on flat ground
        (the largest stable fixed point of ẏ → ẏ' on [1e-4, 30] m/s, by a scan and
        Brent's method); ValueError if there is none (f below the no-hopping threshold
        m g (1 − exp(−ζπ/sqrt(1 − ζ²))))."""
        from scipy.optimize import brentq

        def excess(v: float) -> float:
            r = self.vertical(v)
            return r.v_lo - v if r.code == CODE_OK else math.nan

        vs = np.geomspace(VERTICAL_SCAN_MIN, VERTICAL_SCAN_MAX, VERTICAL_SCAN_POINTS)
        d = np.array([excess(v) for v in vs])
        best = math.nan
        for i in range(vs.size - 1):
            if np.isfinite(d[i]) and np.isfinite(d[i + 1]) and d[i] * d[i + 1] < 0.0:
                if d[i] > 0.0:  # V − v falls through 0: slope of V below 1 (attracting
                    # from above); check |V'| < 1 with a central difference
                    v = brentq(excess, vs[i], vs[i + 1], xtol=1e-14,
                               rtol=4 * np.finfo(float).eps)
                    h = 1e-6 * v
                    slope = 1.0 + (excess(v + h) - excess(v - h)) / (2.0 * h)
                    if abs(slope) < 1.0:
                        best = v
        if not math.isfinite(best):
            raise ValueError(f"no stable vertical limit cycle for f = {self.params.f!r} N "
                             f"on [{VERTICAL_SCAN_MIN}, {VERTICAL_SCAN_MAX}] m/s")
        return float(best)

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The upright hop on the vertical limit cycle: (θ, θ̇, ẏ) = (0, 0, ẏ*) with
        Δx = 0, a fixed point of the stride map (:meth:`vertical_fixed_point`)."""
        return np.array([0.0, 0.0, self.vertical_fixed_point()]), np.zeros(1)

    # ---- trajectories (record=True) ---------------------------------------------------
    def _stance_phases(self, vert: SpringVertical) -> list[tuple[ForceProfile, float, float]]:
        """(force profile, duration [s], start after touchdown [s]) of each stance phase
        that happened, up to liftoff or the failure event (none if no stance began)."""
        leg = self.leg
        if vert.code == CODE_FELL and math.isnan(vert.t_c):  # collapsed while compressing
            return [(passive_motion(vert.v_td, leg), vert.t_stance, 0.0)]
        if math.isnan(vert.t_c) or math.isnan(vert.t_stance):
            return []
        return [(passive_motion(vert.v_td, leg), vert.t_c, 0.0),
                (actuated_motion(vert.z_c, leg), vert.t_stance - vert.t_c if math.isnan(vert.t_rise)
                 else vert.t_rise, vert.t_c)]

    def _pitch_in_stance(self, th_td: float, om: float, u: float, v_td: float,
                         phases: list[tuple[ForceProfile, np.ndarray, float]]
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """θ, θ̇ [rad, rad/s] at the sample times ``tau`` of each stance phase."""
        raise NotImplementedError

    def _record(self, x: list[float], u: float, ground: float) -> Trajectory | None:
        """Dense samples of the stride up to liftoff or, for a failure in stance (fell,
        no_liftoff), up to the failure event (no_liftoff: the stance time cap, the leg
        settling on its spring); None if no stance began."""
        p = self.params
        th, om, v0 = x
        vert = self.vertical(v0, ground)
        phases = self._stance_phases(vert)
        if not phases:
            return None
        t_f = vert.t_flight
        t1 = np.linspace(0.0, t_f, N_RECORD_FLIGHT)
        ts, ys, yds, ths, oms = [t1], [p.l0 + v0 * t1 - 0.5 * p.g * t1 ** 2], [v0 - p.g * t1], \
            [th + om * t1], [np.full_like(t1, om)]
        Fs, dxs, phase = [np.zeros_like(t1)], [], [np.zeros(t1.size)]
        sampled = [(fp, np.linspace(0.0, dur, N_RECORD_STANCE), t0) for fp, dur, t0 in phases]
        pitch = self._pitch_in_stance(th + om * t_f, om, u, vert.v_td, sampled)
        for (fp, tau, t0), (th2, om2) in zip(sampled, pitch):
            motion = [leg_state(s, fp) for s in tau]
            ts.append(t_f + t0 + tau)
            ys.append(ground + p.l0 + np.array([q.z for q in motion]))
            yds.append(np.array([q.z_dot for q in motion]))
            Fs.append(np.array([force(s, fp) for s in tau]))
            ths.append(th2)
            oms.append(om2)
            dxs.append(u + self._kp * th2 + self._kd * om2)
            phase.append(np.ones(tau.size))
        dx_td = float(dxs[0][0])
        dxs.insert(0, np.full_like(t1, dx_td))
        t = np.concatenate(ts)
        cols = (np.zeros_like(t), np.concatenate(ys), np.concatenate(ths), np.concatenate(yds),
                np.concatenate(oms), np.concatenate(Fs), np.concatenate(dxs))
        events = {"touchdown": t_f}
        if not math.isnan(vert.t_c):
            events["max_compression"] = t_f + vert.t_c
        events["liftoff" if vert.code == CODE_OK else FAILURE_CODES[vert.code]] = \
            t_f + vert.t_stance
        return Trajectory(t, np.column_stack(cols),
                          ("x", "y", "theta", "y_dot", "theta_dot", "F", "dx"),
                          np.concatenate(phase), foot=(dx_td, float(ground)), events=events)


class SpringHopper(_SpringBase):
    """The spring hopper with discrete pitch control (module docstring)."""

    modes = (("spring", "discrete"),)
    row_cost_us = 0.3  #: compiled work per stride_batch row [µs] (run_batch's threads)

    def _entry_and_consts(self) -> tuple[Any, tuple[float, ...]]:
        p = self.params
        return _discrete_entry, (p.g, p.omega_n, p.zeta, p.f, p.m, p.l0, p.I)

    def _pitch_in_stance(self, th_td: float, om: float, u: float, v_td: float,
                         phases: list[tuple[ForceProfile, np.ndarray, float]]
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """θ, θ̇ from the impulses of m ÿ = F − m g since touchdown (time tt)."""
        p = self.params
        out = []
        for fp, tau, t0 in phases:
            motion = [leg_state(s, fp) for s in tau]
            z = np.array([q.z for q in motion])
            zd = np.array([q.z_dot for q in motion])
            tt = t0 + tau
            imp = p.m * (zd + v_td) + p.m * p.g * tt
            mom = p.m * (z + v_td * tt) + 0.5 * p.m * p.g * tt ** 2
            out.append((th_td + om * tt - u * mom / p.I, om - u * imp / p.I))
        return out

    def hybrid_phases(self, ground: float = 0.0) -> Any:
        """The stride as hybrid phases (flight, compression, extension) for multiple
        shooting and collocation (``slip_envs.models.hybrid``; ``_hopper_phases``
        describes them); ``ground`` [m] as in :meth:`stride`."""
        from slip_envs.models._hopper_phases import spring_cycle

        return spring_cycle(self, self._read_ground(ground))

    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(x, u), ∂P/∂x, ∂P/∂u), exact: the derivatives of the closed forms (the event
        times by implicit differentiation). ValueError at a failed stride."""
        x = self._read_state(state)
        u = self._read_action(action)
        g_h = self._read_ground(ground)
        r = self._row(x, u, g_h)
        if r.code != CODE_OK:
            raise ValueError(f"cannot linearize at a failed stride ({FAILURE_CODES[r.code]})")
        vert = self.vertical(x[2], g_h)
        d = _vertical_derivatives(x[2], vert, self.leg)
        p = self.params
        m, g, inertia, om = p.m, p.g, p.I, x[1]
        t_s = vert.t_stance
        d_imp = m * (d.v_lo + d.v_td) + m * g * d.t_stance
        d_mom = m * (d.v_td * t_s + vert.v_td * d.t_stance) + m * g * t_s * d.t_stance
        imp, mom = r.impulse, r.impulse_moment
        dtheta_dv = om * (d.t_flight + d.t_stance) - u * d_mom / inertia
        A = np.array([[1.0, vert.t_flight + t_s, dtheta_dv],
                      [0.0, 1.0, -u * d_imp / inertia],
                      [0.0, 0.0, d.v_lo]])
        B = np.array([[-mom / inertia], [-imp / inertia], [0.0]])
        return np.array((r.theta, r.theta_dot, r.y_dot)), A, B


class _VerticalDerivatives(NamedTuple):
    """d/dẏ of the vertical motion's quantities [per m/s]."""

    v_td: float
    t_flight: float
    t_stance: float
    v_lo: float


def _vertical_derivatives(v0: float, vert: SpringVertical, leg: SpringLeg
                          ) -> _VerticalDerivatives:
    """Derivatives of the vertical closed forms with respect to the liftoff speed v0:
    touchdown speed, flight time, stance time and next liftoff speed. The event times
    (maximum compression ż = 0, liftoff z = 0) by implicit differentiation."""
    g, w2, sig, wd = leg.g, leg.omega2, leg.sigma, leg.omega_d
    dvtd = v0 / vert.v_td
    dtf = (1.0 + dvtd) / g
    # passive phase: z depends on v_td through amp_sin = (−v_td + σ w0)/ω_d
    tc = vert.t_c
    e, c, s = math.exp(-sig * tc), math.cos(wd * tc), math.sin(wd * tc)
    dzdot_dv = e * (-c + sig / wd * s)  # ∂ż/∂v_td at fixed t
    zddot_c = -w2 * vert.z_c - g  # z̈ at maximum compression (ż = 0, no actuator)
    dtc = -dzdot_dv / zddot_c
    dzc = -e * s / wd  # ∂z/∂v_td at t_c (ż = 0 there, so the time shift adds nothing)
    # actuated phase: z = z2 + u0 e^{−στ}(cos + (σ/ω_d) sin), u0 = z_c − z2
    fp2 = actuated_motion(vert.z_c, leg)
    u0 = fp2.amp_cos
    tr = vert.t_rise
    gl = math.exp(-sig * tr) * (math.cos(wd * tr) + sig / wd * math.sin(wd * tr))
    dtr = -gl / vert.v_lo  # dτ/du0 from z(τ) = 0
    zddot_l = leg.f / leg.mass - g - 2.0 * sig * vert.v_lo  # z̈ at liftoff (z = 0)
    dvlo_du0 = vert.v_lo / u0 + zddot_l * dtr
    return _VerticalDerivatives(dvtd, dtf, (dtc + dtr * dzc) * dvtd, dvlo_du0 * dzc * dvtd)


class SpringHopperContinuous(_SpringBase):
    """The spring hopper with continuous pitch control (module docstring).

    No exact linearization: the ẏ column would need variational equations through the
    force profile and both event times; use finite differences
    (``slip_envs.analysis.return_map_jacobian``). ``Stride`` info also holds
    pitch_steps, the Magnus steps taken (bounded by MAGNUS_MAX_STEPS per phase).
    """

    modes = (("spring", "continuous"),)
    row_cost_us = 10.0  #: compiled work per stride_batch row [µs] (run_batch's threads)

    def _entry_and_consts(self) -> tuple[Any, tuple[float, ...]]:
        p = self.params
        return _continuous_entry, (p.g, p.omega_n, p.zeta, p.f, p.m, p.l0, p.I, self._kp,
                                   self._kd, self._unit_rate)

    def _pitch_in_stance(self, th_td: float, om: float, u: float, v_td: float,
                         phases: list[tuple[ForceProfile, np.ndarray, float]]
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The same Magnus steps as the stride, with dense output at the sample times."""
        law = PitchLaw(self.params.I, u, self._kp, self._kd, self._unit_rate,
                       self.params.g)
        out = []
        th, o = th_td, om
        for i, (fp, tau, _) in enumerate(phases):
            a, b = np.empty(tau.size), np.empty(tau.size)
            after = 0.0
            if i + 1 < len(phases):  # the passive phase, followed by the actuated one
                after = growth_after(float(tau[-1]), fp, float(phases[i + 1][1][-1]),
                                     phases[i + 1][0], law)
            res = pitch_phase(th, o, float(tau[-1]), fp, law, tau, a, b, after)
            th, o = res.theta, res.theta_dot
            out.append((a, b))
        return out
