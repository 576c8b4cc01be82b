"""The impulse hopper (notes §2.2-2.3): F = f for the contact time α, then flight.

By impulse balance the period is T = f α/(m g) and the liftoff speed g (T − α)/2
(notes §2.2.4, eqs. 20-26): the vertical motion is exactly periodic whatever the
pitch, and the pitch map from liftoff to liftoff is *affine* and the same for every
stride,

    (θ, θ̇)' = M (θ, θ̇) + b Δx,

for both pitch controls (the flight shear [[1, T − α], [0, 1]] then the stance flow):

* discrete (Δx held through stance; notes eqs. 9-10): M = [[1, T], [0, 1]],
  b = −(f/I) (α²/2, α);
* continuous (Δx(t) = u + kp θ + kd θ̇ in stance; notes eqs. 27-33): M = e^{Aα}
  [[1, T − α], [0, 1]] with A = [[0, 1], [−kp f/I, −kd f/I]], and b the forced response
  to u = 1, from the exact exponential of the augmented matrix (:mod:`_hopper_pitch`).

M and b are computed once per model; a stride is six multiplications. The map is
exactly linear, so :meth:`ImpulseHopper.linearize` returns (M, b) exactly.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit, prange

from slip_envs.models._hopper_base import Hopper, HopperParams, run_batch
from slip_envs.models._hopper_pitch import apply_affine, constant_stance_flow, mul0
from slip_envs.models.base import (
    CODE_INTEGRATION_FAILED,
    CODE_OK,
    Stride,
    StrideBatch,
    Trajectory,
)

#: compiled work per stride_batch row [µs] (for run_batch's choice of threads)
ROW_COST_US = 0.02
#: record=True: samples in flight and in stance [-]
N_RECORD_FLIGHT = 80
N_RECORD_STANCE = 80


class AffineMap(NamedTuple):
    """(θ, θ̇)' = M (θ, θ̇) + b Δx: the impulse hopper's pitch map."""

    m11: float  #: [-]
    m12: float  #: [s]
    m21: float  #: [1/s]
    m22: float  #: [-]
    b1: float  #: [rad/m]
    b2: float  #: [rad/(s m)]


class ImpulseRow(NamedTuple):
    """One impulse-mode stride: the outcome code, the next state and its energy."""

    code: int
    theta: float  #: [rad]
    theta_dot: float  #: [rad/s]
    energy: float  #: [J]


@njit(cache=True)
def impulse_row(theta: float, theta_dot: float, dx: float, pm: AffineMap, energy_0: float,
                half_inertia: float) -> ImpulseRow:
    """The affine pitch map and the section energy energy_0 + ½ I θ̇'² [J]; any
    non-finite result is integration_failed (the same arithmetic as
    :meth:`ImpulseHopper.stride`, which runs it in Python)."""
    th1 = pm.m11 * theta + pm.m12 * theta_dot + pm.b1 * dx
    om1 = pm.m21 * theta + pm.m22 * theta_dot + pm.b2 * dx
    energy = energy_0 + half_inertia * om1 * om1
    if th1 - th1 == 0.0 and energy - energy == 0.0:  # both finite (energy finite ⇒ om1 finite)
        return ImpulseRow(CODE_OK, th1, om1, energy)
    # an overflowed (infinite) entry of the map times an exact zero is zero, not NaN
    th1, om1 = zero_safe_map(theta, theta_dot, dx, pm)
    energy = energy_0 + half_inertia * om1 * om1
    if th1 - th1 == 0.0 and energy - energy == 0.0:
        return ImpulseRow(CODE_OK, th1, om1, energy)
    return ImpulseRow(CODE_INTEGRATION_FAILED, math.nan, math.nan, math.nan)


@njit(cache=True)
def zero_safe_map(theta: float, theta_dot: float, dx: float, pm: AffineMap) -> tuple:
    """(θ', θ̇') of the map with :func:`mul0` products: the slow path of a stride whose
    plain arithmetic is not finite (a map entry that overflowed, times an input that is
    exactly 0, e.g. kp = 0, θ̇ = 0, Δx = 0 with a map growing beyond the float range)."""
    return (mul0(pm.m11, theta) + mul0(pm.m12, theta_dot) + mul0(pm.b1, dx),
            mul0(pm.m21, theta) + mul0(pm.m22, theta_dot) + mul0(pm.b2, dx))


@njit(cache=True, parallel=True)
def impulse_batch(states: np.ndarray, actions: np.ndarray, pm: AffineMap, energy_0: float,
                  half_inertia: float, out_state: np.ndarray, out_code: np.ndarray,
                  out_energy: np.ndarray) -> None:
    """:func:`impulse_row` for every row, in parallel."""
    for i in prange(states.shape[0]):
        r = impulse_row(states[i, 0], states[i, 1], actions[i, 0], pm, energy_0, half_inertia)
        out_state[i, 0] = r.theta
        out_state[i, 1] = r.theta_dot
        out_code[i] = r.code
        out_energy[i] = r.energy


class ImpulseHopper(Hopper):
    """The impulse hopper, both pitch controls (module docstring). State (θ, θ̇)
    [rad, rad/s] at liftoff; action Δx [m]. Flat ground only (``ground`` must be 0)."""

    modes = (("impulse", "discrete"), ("impulse", "continuous"))
    state_names = ("theta", "theta_dot")

    def __init__(self, params: HopperParams | None = None) -> None:
        super().__init__(params)
        p = self.params
        alpha = p.contact_time
        self._alpha = alpha
        self._T = p.f * alpha / (p.m * p.g)
        self._tf = self._T - alpha
        self._v_lo = 0.5 * p.g * self._tf
        self.pitch_map = self._pitch_map()
        self._energy_0 = 0.5 * p.m * self._v_lo * self._v_lo + self._weight_height
        self._half_I = 0.5 * p.I
        self._info = {"impulse": p.f * alpha, "impulse_moment": 0.5 * p.f * alpha * alpha,
                      "apex_height": p.l0 + 0.5 * self._v_lo ** 2 / p.g, "stride_length": 0.0}

    def _pitch_map(self) -> AffineMap:
        """M and b of the module docstring, for this model's pitch control."""
        p = self.params
        if p.pitch_control == "discrete":  # notes eqs. 9-10
            return AffineMap(1.0, self._T, 0.0, 1.0, -0.5 * p.f * self._alpha ** 2 / p.I,
                             -p.f * self._alpha / p.I)
        e = constant_stance_flow(self._alpha, p.f / p.I, 1.0, p.kp, p.kd)
        tf = self._tf  # the stance flow after the flight shear [[1, T − α], [0, 1]]
        return AffineMap(e.b11, e.b11 * tf + e.b12, e.b21, e.b21 * tf + e.b22, e.c1, e.c2)

    # ---- constants -------------------------------------------------------------------
    @property
    def period(self) -> float:
        return self._T

    @property
    def flight_time(self) -> float:
        return self._tf

    @property
    def liftoff_speed(self) -> float:
        return self._v_lo

    def _liftoff_speed_of(self, x: list[float]) -> float:
        return self._v_lo

    # ---- strides -----------------------------------------------------------------------
    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One stride from liftoff to liftoff (module docstring); ``ground`` must be 0."""
        (th, om), u = self._read(state, action)
        if type(ground) is not float or ground != 0.0:
            if self._read_ground(ground) != 0.0:
                raise ValueError(f"'impulse' mode is flat by construction: ground must be 0, "
                                 f"got {ground!r}")
        m11, m12, m21, m22, b1, b2 = self.pitch_map  # the AffineMap fields, in order
        # the arithmetic of impulse_row, in Python (bit-identical, no call overhead)
        th1 = m11 * th + m12 * om + b1 * u
        om1 = m21 * th + m22 * om + b2 * u
        energy = self._energy_0 + self._half_I * om1 * om1
        if not (th1 - th1 == 0.0 and energy - energy == 0.0):  # impulse_row's slow path
            th1, om1 = zero_safe_map(th, om, u, self.pitch_map)
            energy = self._energy_0 + self._half_I * om1 * om1
        if th1 - th1 == 0.0 and energy - energy == 0.0:
            out = Stride(np.array((th1, om1)), None, self._alpha, self._tf,
                         {"dx": u, "energy": energy, **self._info})
            if record:
                out.trajectory = self._record(th, om, u)
            return out
        return self._stride(CODE_INTEGRATION_FAILED, (th, om), self._alpha, math.nan,
                            {"dx": u, **self._info})

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        """N strides in one compiled, parallel call; row i is bit-identical to
        ``stride(states[i], actions[i])``. ``grounds`` must be None or all zero.

        ``info`` keys (arrays of N): dx [m], energy [J] (NaN where a stride failed),
        impulse [N s], impulse_moment [N s^2], apex_height [m], stride_length [m].
        """
        X, U, G = self._read_batch(states, actions, grounds)
        nonzero = np.flatnonzero(G)
        if nonzero.size:
            i = int(nonzero[0])
            raise ValueError(f"'impulse' mode is flat by construction: grounds must be 0, "
                             f"row {i} is {G[i]!r}")
        n = X.shape[0]
        state, code, energy = np.empty((n, 2)), np.empty(n, dtype=np.int64), np.empty(n)
        run_batch(impulse_batch, n, ROW_COST_US, X, U, self.pitch_map, self._energy_0,
                  self._half_I, state, code, energy)
        ok = code == CODE_OK
        t_stance = np.full(n, self._alpha)
        t_flight = np.where(ok, self._tf, math.nan)
        info = {"dx": U[:, 0].copy(), "energy": energy,
                **{k: np.full(n, v) for k, v in self._info.items()}}
        return StrideBatch(state, code, t_stance, t_flight, info)

    # ---- abilities -----------------------------------------------------------------------
    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(x, u), ∂P/∂x = M, ∂P/∂u = b): exact, the map is affine (notes eqs. 11, 19,
        31, 33 with the gains moved into the action). ValueError at a failed stride."""
        s = self.stride(state, action, ground=ground)
        if s.failure is not None:
            raise ValueError(f"cannot linearize at a failed stride ({s.failure})")
        pm = self.pitch_map
        return (s.state, np.array([[pm.m11, pm.m12], [pm.m21, pm.m22]]),
                np.array([[pm.b1], [pm.b2]]))

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The upright hop: (θ, θ̇) = (0, 0) with Δx = 0, a fixed point of the pitch map
        for any parameters (the vertical motion is periodic by construction)."""
        return np.zeros(2), np.zeros(1)

    # ---- trajectories ---------------------------------------------------------------------
    def _record(self, th: float, om: float, u: float) -> Trajectory:
        p = self.params
        g, m, f, inertia, l0 = p.g, p.m, p.f, p.I, p.l0
        tf, alpha, v = self._tf, self._alpha, self._v_lo
        t1 = np.linspace(0.0, tf, N_RECORD_FLIGHT)
        y1 = l0 + v * t1 - 0.5 * g * t1 ** 2
        yd1 = v - g * t1
        th1, om1 = th + om * t1, np.full_like(t1, om)
        tau = np.linspace(0.0, alpha, N_RECORD_STANCE)
        th_td = th + om * tf
        y2 = l0 - v * tau + 0.5 * (f / m - g) * tau ** 2
        yd2 = -v + (f / m - g) * tau
        kp, kd = (p.kp, p.kd) if p.pitch_control == "continuous" else (0.0, 0.0)
        pitch = [apply_affine(constant_stance_flow(float(s), f / inertia, u, kp, kd), th_td, om)
                 for s in tau]
        th2 = np.array([q.theta for q in pitch])
        om2 = np.array([q.theta_dot for q in pitch])
        dx2 = u + kp * th2 + kd * om2
        t = np.concatenate([t1, tf + tau])
        F = np.concatenate([np.zeros_like(t1), np.full_like(tau, f)])
        dx = np.concatenate([np.full_like(t1, dx2[0]), dx2])
        cols = (np.zeros_like(t), np.concatenate([y1, y2]), np.concatenate([th1, th2]),
                np.concatenate([yd1, yd2]), np.concatenate([om1, om2]), F, dx)
        phase = np.concatenate([np.zeros(t1.size), np.ones(tau.size)])
        return Trajectory(t, np.column_stack(cols),
                          ("x", "y", "theta", "y_dot", "theta_dot", "F", "dx"), phase,
                          foot=(float(dx2[0]), 0.0),
                          events={"touchdown": tf, "liftoff": tf + alpha})
