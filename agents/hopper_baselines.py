"""Analytic pitch controllers for the vertical hopper (notes §2.2): PD, deadbeat PD, LQR.

All are :class:`PitchPD` instances, i.e. policies of the common interface
(:mod:`slip_envs.agents.policy`): callables obs -> Δx [m] with ``predict`` and an exact
``jacobian``. They work on either section state, (θ, θ̇) in ``impulse`` mode or
(θ, θ̇, ẏ) in ``spring`` mode (ẏ is not fed back).
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from slip_envs.agents.policy import LinearPolicy
from slip_envs.models.hopper import HopperParams


class PitchPD(LinearPolicy):
    """Discrete pitch PD: Δx = kp θ_n + kd θ̇_n [m] (notes eq. 19's control law).

    Args:
        kp: proportional gain [m/rad].
        kd: derivative gain [m s/rad].
        low, high: optional bounds on Δx [m] (e.g. the env's action Box); where a bound
            is active the Jacobian is 0.
        name: label for reports.
    """

    def __init__(self, kp: float, kd: float, low: float | None = None,
                 high: float | None = None, name: str = "pitch_pd") -> None:
        for label, v in (("kp", kp), ("kd", kd)):
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v)):
                raise ValueError(f"PitchPD.{label} must be a finite number, got {v!r}")
        self.kp = float(kp)
        self.kd = float(kd)
        super().__init__(np.zeros(2), np.zeros(1), [[self.kp, self.kd]],
                         low=None if low is None else [low], high=None if high is None else [high],
                         name=name)

    def _raw(self, state: np.ndarray) -> float:
        x = np.asarray(state, dtype=np.float64).reshape(-1)
        if x.size < 2:
            raise ValueError(f"PitchPD needs a state (theta, theta_dot[, y_dot]), got {x.tolist()}")
        return self.kp * x[0] + self.kd * x[1]

    def action(self, state: np.ndarray) -> np.ndarray:
        u = np.array([self._raw(state)])
        if self.low is not None or self.high is not None:
            u = np.clip(u, self.low, self.high)
        return u

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        """dΔx/dx (1 × n_state): [kp, kd, 0...], or 0 where a bound clips the action."""
        x = np.asarray(state, dtype=np.float64).reshape(-1)
        J = np.zeros((1, x.size))
        u = self._raw(x)
        clipped = ((self.low is not None and u < self.low[0])
                   or (self.high is not None and u > self.high[0]))
        if not clipped:
            J[0, 0], J[0, 1] = self.kp, self.kd
        return J

    def __repr__(self) -> str:
        return f"PitchPD(kp={self.kp!r}, kd={self.kd!r}, name={self.name!r})"


def _discrete_params(params: HopperParams) -> None:
    if params.pitch_control != "discrete":
        raise ValueError("these gains are for discrete foot placement; use params with "
                         "pitch_control='discrete'")


def deadbeat_pd(params: HopperParams, low: float | None = None, high: float | None = None) -> PitchPD:
    """The deadbeat discrete PD (both multipliers 0; notes §2.2.3) for ``params``.

    ``impulse``: K = 1/(2αT), C = (2 − α²K)/(2α), converted to (kp, kd).
    ``spring``: the same conditions (tr M = det M = 0) on the exact pitch map at the
    vertical limit cycle (:func:`slip_envs.analysis.hopper_maps.pitch_map_ab`).
    """
    from slip_envs.analysis import hopper_maps as hm

    _discrete_params(params)
    if params.vertical == "impulse":
        kp, kd = hm.deadbeat_pd_gains(hm.setup_from_params(params))
    else:
        kp, kd = hm.deadbeat_gains_ab(*hm.pitch_map_ab(params))
    return PitchPD(kp, kd, low=low, high=high, name="deadbeat_pd")


def lqr_pd(params: HopperParams, Q: Any = None, R: Any = None, low: float | None = None,
           high: float | None = None) -> PitchPD:
    """Discrete LQR on the pitch map, Δx = −K_lqr (θ, θ̇), as a :class:`PitchPD`.

    Cost Σ xᵀQx + R Δx² (defaults Q = I, R = 1); ``scipy.linalg.solve_discrete_are``.
    """
    from slip_envs.analysis import hopper_maps as hm

    _discrete_params(params)
    kp, kd = hm.lqr_gains(*hm.pitch_map_ab(params), Q=Q, R=R)
    return PitchPD(kp, kd, low=low, high=high, name="lqr_pd")


def reward_lqr_pd(params: HopperParams, sigma_theta: float, action_cost: float, dx_max: float,
                  low: float | None = None, high: float | None = None) -> PitchPD:
    """The LQR PD of the env's own reward (the *reward-matched rule*, fixed before any
    learned comparison): Hopper-v0's reward exp(−(θ/σ_θ)²) − c (Δx/dx_max)² is
    1 − θ²/σ_θ² − c Δx²/dx_max² to second order, so Q = diag(1/σ_θ², 0) [1/rad²] and
    R = c/dx_max² [1/m²]. For additive zero-mean kicks the optimal linear law does not
    depend on the kick's size (certainty equivalence), so this is the linear design that
    maximises the expected reward of the kicked (rough) condition near the gait."""
    for label, v in (("sigma_theta", sigma_theta), ("dx_max", dx_max)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{label} must be finite and > 0, got {v!r}")
    if not (math.isfinite(action_cost) and action_cost > 0):
        raise ValueError(f"action_cost must be finite and > 0 (R > 0), got {action_cost!r}")
    Q = np.diag([1.0 / sigma_theta ** 2, 0.0])
    R = np.array([[action_cost / dx_max ** 2]])
    pol = lqr_pd(params, Q=Q, R=R, low=low, high=high)
    pol.name = "lqr_reward_pd"
    return pol


def baselines(env: gym.Env) -> dict[str, PitchPD]:
    """The named hopper baselines for a Hopper-v0 env (``slip_envs.agents.baselines.baselines_for``):
    deadbeat PD, LQR PD (Q = I, R = 1) and the reward-matched LQR PD
    (:func:`reward_lqr_pd`) for its params, clipped to its action box Δx [m]. With
    ``pitch_control="continuous"`` the stance law does the work and the only baseline
    is the zero offset ("continuous_pd")."""
    e = env.unwrapped
    low, high = float(e.action_space.low[0]), float(e.action_space.high[0])
    p = e.model.params
    if p.pitch_control == "continuous":
        return {"continuous_pd": PitchPD(0.0, 0.0, low=low, high=high, name="continuous_pd")}
    return {"deadbeat_pd": deadbeat_pd(p, low=low, high=high),
            "lqr_pd": lqr_pd(p, low=low, high=high),
            "lqr_reward_pd": reward_lqr_pd(p, e.sigma_theta, e.action_cost, e.dx_max,
                                           low=low, high=high)}
