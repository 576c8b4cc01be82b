"""slip_envs/Hopper-v0: the notes' vertical hopper with pitch control, one stride per step."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from slip_envs.envs.base import (
    StrideEnv,
    params_from,
    real_option,
    reject_unknown_options,
)
from slip_envs.models.hopper import VERTICAL_MODES, Hopper, HopperParams
from slip_envs.render import Pose

PITCH_LIMIT = "pitch_limit"  #: env-level failure: |theta| exceeded ``theta_limit``

#: observation bounds: pitch [rad], pitch rate [rad/s], vertical liftoff speed [m/s]
THETA_OBS_MAX = math.pi
THETA_DOT_OBS_MAX = 50.0
Y_DOT_OBS_MAX = 20.0
#: notes §4.1: the spring hopper starts at rest with its foot 0.3 m above the ground [m]
DROP_HEIGHT = 0.3


def _hopper_params(params: Any, vertical: str | None) -> HopperParams:
    if vertical is not None and vertical not in VERTICAL_MODES:
        raise ValueError(f"vertical must be one of {VERTICAL_MODES}, got {vertical!r}")
    if params is None:
        return HopperParams(vertical=vertical or "impulse")
    if isinstance(params, HopperParams):
        if vertical is not None and vertical != params.vertical:
            raise ValueError(f"vertical={vertical!r} contradicts params.vertical="
                             f"{params.vertical!r}")
        return params
    if isinstance(params, dict):
        fields = dict(params)
        if vertical is not None:
            if fields.get("vertical", vertical) != vertical:
                raise ValueError(f"vertical={vertical!r} contradicts params['vertical']="
                                 f"{fields['vertical']!r}")
            fields["vertical"] = vertical
        params = fields
    return params_from(params, HopperParams)


class HopperEnv(StrideEnv):
    """
    ## Description
    The 2-DOF vertical hopper of the notes (§2, after Cham): a body of mass m and pitch
    inertia I hops on a massless vertical leg. The leg force F(t) acts at the foot, a
    horizontal distance Δx ahead of the centre of mass, so the stance pitches the
    body: θ̈ = −F Δx / I (notes eq. 8). Each step is one stride from liftoff to
    liftoff: flight, touchdown, stance, liftoff. The agent places the foot once per
    stride, at liftoff, and must keep the pitch near zero. The vertical motion is
    open loop: ``impulse`` (a constant force f for a contact time α, exactly periodic)
    or ``spring`` (Cham's spring, damper and actuator; notes §4.1). Physics in SI
    units; see docs/models.md ("Hopper") and :mod:`slip_envs.models.hopper`.

    ``info`` has the same keys on every step: those of :mod:`slip_envs.envs.base` plus
    ``theta``, ``theta_dot`` (the state after the step) and ``kick``.

    ## Action Space
    ``Box(-dx_max, dx_max, (1,), float32)``: the foot placement Δx [m] ahead of the COM,
    held through the next stance (default dx_max = 0.5 m). Out-of-range actions are
    clipped (``info["action_clipped"]``); NaN, inf, bools, strings, complex numbers, None
    or a wrong shape raise ``ValueError``.
    θ is positive when the body pitches forward, so Δx = kp θ + kd θ̇ with kp, kd > 0 is
    corrective.

    ## Observation Space
    The liftoff section state, float32:

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | θ: body pitch (clockwise, forward positive) | −π | π | rad |
    | 1 | θ̇: pitch rate | −50 | 50 | rad/s |
    | 2 | ẏ: vertical liftoff speed (``spring`` only) | 0 | 20 | m/s |

    ## Rewards
    ``exp(−(θ/σ_θ)²) − c (Δx/dx_max)²`` per completed stride, in [−c, 1]; σ_θ =
    ``sigma_theta`` (default 0.1 rad), c = ``action_cost`` (default 0.05). 0 for a
    failed stride.

    ## Starting State
    θ ~ U(−n, n) rad and θ̇ ~ U(−n, n) rad/s with n = ``reset_noise`` (default 0.1). In
    ``spring`` mode ẏ = √(2 g h) with h = 0.3 m, the notes' drop (foot 0.3 m above the
    ground, at rest), plus U(−n, n) m/s. ``nominal_state()`` is the noise-free centre:
    (0, 0), the upright periodic hop of ``impulse`` (with Δx = 0, ``nominal_action()``),
    or (0, 0, √(2 g h)) for ``spring``. ``reset(options={"state": [...]})`` starts from a
    given section state: it must lie in the observation box and be physical (``spring``:
    ẏ > 0, a liftoff rises); any other key, or options that are not a dict, raise
    ``ValueError``.

    ## Episode End
    Terminated when |θ| > ``theta_limit`` (default 0.5 rad ≈ 29°; ``info["failure"] ==
    "pitch_limit"``), when a stride fails (``no_liftoff``, ``no_touchdown``, ``no_flight``,
    ``integration_failed``; spring mode) or when the state leaves the observation box
    (``out_of_bounds``). Truncated after 200 strides (``max_episode_steps``).

    ## Arguments
    ``gym.make("slip_envs/Hopper-v0", vertical=None, params=None, theta_limit=0.5,
    dx_max=0.5, reset_noise=0.1, kick_std=0.0, roughness=0.0, sigma_theta=0.1,
    action_cost=0.05, render_mode=None)``

    - ``vertical``: ``"impulse"`` (default) or ``"spring"``.
    - ``params``: ``HopperParams`` or a dict of its fields (m, I, g, f, contact_time,
      vertical, omega_n, zeta, l0, pitch_control, kp, kd). Defaults: m = 1 kg,
      I = 0.5 kg m², f = 20 N, α = 0.1 s (T ≈ 0.204 s), ω_n = 30 rad/s, ξ = 0.15.
      With ``pitch_control="continuous"`` the stance adds kp θ(t) + kd θ̇(t) to the
      action (notes §2.3).
    - ``kick_std``: standard deviation [rad/s] of a random pitch-rate kick added to θ̇
      at the start of every stride, after the action is chosen (a disturbance the
      agent does not see before acting; ``info["kick"]``).
    - ``roughness`` (``spring`` mode only): each stance's ground height is drawn
      independently from U(−roughness, roughness) [m] around the nominal level 0
      (``info["energy"]`` counts heights from that level). The ``impulse`` model is flat
      by construction (its vertical motion is exactly periodic), so a nonzero roughness
      there raises ``ValueError``.
    - ``render_mode="rgb_array"``: ``render()`` returns a frame of the last stride: the
      COM path, the vertical leg and the pitched body bar at touchdown and liftoff; right
      after ``reset`` the body at its liftoff state with the leg at ``nominal_action()``
      (Δx = 0). ``render_mode="human"`` shows the frames in a non-blocking matplotlib
      window (a silent no-op display under Agg).

    ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` runs N copies in one
    batched call (:mod:`slip_envs.envs.vector`).

    ## Version History
    - v0: initial release (reset options and actions validated, ``info["period"]`` on
      every env, ``render_mode="human"``, a vector entry point).
    """

    KICK_INDEX = 1  #: the kick (``kick_std``) is added to the pitch rate [rad/s]
    STATE_INFO = (("theta", 0), ("theta_dot", 1))  #: pitch [rad] and rate [rad/s] after the step

    def __init__(self, vertical: str | None = None, params: HopperParams | dict | None = None,
                 theta_limit: float = 0.5, dx_max: float = 0.5, reset_noise: float = 0.1,
                 kick_std: float = 0.0, roughness: float = 0.0, sigma_theta: float = 0.1,
                 action_cost: float = 0.05, render_mode: str | None = None,
                 **unknown: Any) -> None:
        reject_unknown_options(type(self), unknown)
        p = _hopper_params(params, vertical)
        self.theta_limit = real_option("theta_limit", theta_limit, 0.0, strict=True,
                                       high=THETA_OBS_MAX)
        self.dx_max = real_option("dx_max", dx_max, 0.0, strict=True)
        self.reset_noise = real_option("reset_noise", reset_noise, 0.0, high=self.theta_limit)
        if real_option("roughness", roughness, 0.0) > 0.0 and p.vertical != "spring":
            raise ValueError(f"roughness={roughness!r} needs vertical='spring': the 'impulse' "
                             f"hopper is flat by construction (docs/models.md, Hopper)")
        self.sigma_theta = real_option("sigma_theta", sigma_theta, 0.0, strict=True)
        self.action_cost = real_option("action_cost", action_cost, 0.0)
        self._spring = p.vertical == "spring"
        if self._spring:
            self.y_dot0 = math.sqrt(2.0 * p.g * DROP_HEIGHT)
            if self.reset_noise >= self.y_dot0:
                raise ValueError(f"reset_noise must be < {self.y_dot0:.4g} m/s in spring mode, "
                                 f"got {reset_noise!r}")
            obs_low = np.array([-THETA_OBS_MAX, -THETA_DOT_OBS_MAX, 0.0])
            obs_high = np.array([THETA_OBS_MAX, THETA_DOT_OBS_MAX, Y_DOT_OBS_MAX])
            self._nominal = np.array([0.0, 0.0, self.y_dot0])
        else:
            obs_low = np.array([-THETA_OBS_MAX, -THETA_DOT_OBS_MAX])
            obs_high = -obs_low
            self._nominal = np.zeros(2)
        super().__init__(Hopper(p), action_low=np.array([-self.dx_max]),
                         action_high=np.array([self.dx_max]), obs_low=obs_low,
                         obs_high=obs_high, weight=p.m * p.g, render_mode=render_mode,
                         roughness=roughness, kick_std=kick_std)

    # ---- StrideEnv hooks -----------------------------------------------------------
    def nominal_state(self) -> np.ndarray:
        """The upright hop: (theta, theta_dot) = (0, 0) for ``impulse`` (a fixed point
        with zero foot placement), (0, 0, sqrt(2 g h)) for ``spring`` (the notes' drop
        from h = 0.3 m; the spring hop settles to its own liftoff speed)."""
        return self._nominal.copy()

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        n = self.reset_noise
        x = rng.uniform(-n, n, size=len(self.model.state_names))
        if self._spring:
            x[2] += self.y_dot0
        return x

    def _state_rule(self, state: np.ndarray) -> str | None:
        if self._spring and not state[2] > 0.0:
            return "the vertical liftoff speed y_dot must be > 0 m/s (a liftoff rises)"
        return None

    def _reward(self, x, u, exp):
        e = x[0] / self.sigma_theta
        a = u[0] / self.dx_max
        return exp(-e * e) - self.action_cost * a * a

    def _extra_failure(self, x):
        return PITCH_LIMIT, abs(x[0]) > self.theta_limit

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Pose:
        l0 = self.model.params.l0  # the COM is at l0 above the ground at liftoff [m]
        dx = float(action[0])
        return Pose(mass=(0.0, l0), leg_top=(dx, l0), foot=(dx, 0.0), pitch=float(state[0]))
