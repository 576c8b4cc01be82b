"""slip_envs/SLIP-v0: the spring-loaded inverted pendulum, one stride per step."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from slip_envs.envs.base import (
    StrideEnv,
    params_from,
    range_option,
    real_option,
    reject_unknown_options,
)
from slip_envs.models.base import real_array
from slip_envs.models.slip import SLIP, SLIPParams
from slip_envs.render import Pose

DEG = math.pi / 180.0  #: one degree [rad]
OBS_HEIGHT_FACTOR = 4.0  #: observation bound on the apex height y, in leg lengths [-]
OBS_MIN_SPEED_BOUND = 20.0  #: observation bound on vx at least this [m/s]
OBS_SPEED_FACTOR = 4.0  #: ... and at least this times the target speed [-]


class SLIPEnv(StrideEnv):
    """
    ## Description
    The spring-loaded inverted pendulum (SLIP) of Blickhan (1989) and Seyfarth et al.
    (2002): a point mass on a massless spring leg. Each step is one stride from apex to
    apex: ballistic flight down to touchdown, spring stance, liftoff, flight up to the
    next apex. The agent picks the touchdown angle once per stride, at the apex. Physics
    in SI units; see docs/models.md ("SLIP") and :mod:`slip_envs.models.slip`.

    ``info`` after each step has the same keys, success or failure: t_stance, t_flight,
    duty_factor, period, stride_length, energy (heights from the nominal ground level 0),
    failure, ground, action_clipped (see :mod:`slip_envs.envs.base`; None where a failed
    stride left a fact unknown).

    ## Action Space
    ``Box(beta_min, beta_max, (1,), float32)``: the touchdown angle β [rad], measured
    **from the ground**, foot ahead of the hip (π/2 is a vertical leg). Defaults 45°–90°.
    Peers that measure from the vertical (vibly's ``angle_of_attack``) use π/2 − β.
    Out-of-range actions are clipped (``info["action_clipped"]`` is True); NaN, inf,
    bools, strings, complex numbers, None or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(low, high, (2,), float32)``: the apex state

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | y: apex height above the last stance's ground | 0 | 4 l0 | m |
    | 1 | vx: forward speed at the apex | 0 | max(20, 4 vx*) | m/s |

    ## Rewards
    ``exp(-½ [((y − y*)/σ_y)² + ((vx − vx*)/σ_v)²])`` per completed stride, in (0, 1],
    largest (1) when the runner holds the target apex state (y*, vx*); 0 for a failed
    stride. σ_y = ``sigma_y`` (default 0.05 m), σ_v = ``sigma_v`` (default 0.25 m/s).

    ## Starting State
    y = y*(1 + U(−n, n)), vx = vx*(1 + U(−n, n)) with n = ``reset_noise`` (default 0.05),
    around ``nominal_state()`` = the target apex (y*, vx*), a fixed point of the apex map on
    flat ground for the right touchdown angle (about 67° for the default target).
    ``reset(options={"state": [y, vx]})`` starts from a given apex state: it must lie in
    the observation box and be physical (y > 0: the mass above the ground); any other
    key, or options that are not a dict, raise ``ValueError``.

    ## Episode End
    Terminated when a stride fails (``info["failure"]``: ``no_touchdown``, ``fell``,
    ``reversed``, ``no_liftoff``, ``no_flight``, ``integration_failed``) or the state
    leaves the observation box (``out_of_bounds``). Truncated after 200 strides
    (``max_episode_steps``).

    ## Arguments
    ``gym.make("slip_envs/SLIP-v0", params=None, target=(1.0, 5.0), reset_noise=0.05,
    roughness=0.0, sigma_y=0.05, sigma_v=0.25, beta_range=(45°, 90°), render_mode=None)``

    - ``params``: ``SLIPParams`` or a dict of its fields (m, k, l0, g). Default: the human
      runner m = 80 kg, k = 20 kN/m, l0 = 1 m, g = 9.81 m/s².
    - ``target``: the target apex state (y*, vx*) [m, m/s]; default a 1 m apex at 5 m/s.
    - ``roughness``: each stance's ground height is drawn independently from
      U(−roughness, roughness) [m] around the nominal level 0 (not a random walk).
    - ``render_mode="rgb_array"``: ``render()`` returns a frame of the last stride (path,
      leg at touchdown and liftoff); right after ``reset`` the runner at its apex with the
      leg at ``nominal_action()`` (the middle of ``beta_range``); after a stride that
      failed before touchdown, the apex it started from and the failure's name.
      ``render_mode="human"`` shows the same frames in a non-blocking matplotlib window
      (nothing is shown, and nothing fails, on a non-interactive backend such as Agg).

    ``gym.make_vec("slip_envs/SLIP-v0", num_envs=N, vectorization_mode=
    "vector_entry_point", **options)`` runs N copies in one batched call
    (:mod:`slip_envs.envs.vector`).

    ## Version History
    - v0: initial release (reset options and actions validated, ``info["period"]``,
      ``render_mode="human"``, a vector entry point).
    """

    def __init__(self, params: SLIPParams | dict | None = None,
                 target: tuple[float, float] = (1.0, 5.0), reset_noise: float = 0.05,
                 roughness: float = 0.0, sigma_y: float = 0.05, sigma_v: float = 0.25,
                 beta_range: tuple[float, float] = (45 * DEG, 90 * DEG),
                 render_mode: str | None = None,
                 **unknown: Any) -> None:
        reject_unknown_options(type(self), unknown)
        p = params_from(params, SLIPParams)
        model = SLIP(p)
        try:
            t = real_array(target, "target", (2,), model.state_names)
        except ValueError:
            t = None
        if t is None or (t <= 0).any():
            raise ValueError(f"target must be a finite apex state (y > 0 m, vx > 0 m/s), "
                             f"got {target!r}")
        b = range_option("beta_range", beta_range, 0.0, math.pi)
        self.target = t
        self.reset_noise = real_option("reset_noise", reset_noise, high=1.0)  # relative
        self.sigma_y = real_option("sigma_y", sigma_y, strict=True)
        self.sigma_v = real_option("sigma_v", sigma_v, strict=True)
        obs_high = np.array([OBS_HEIGHT_FACTOR * p.l0,
                             max(OBS_MIN_SPEED_BOUND, OBS_SPEED_FACTOR * t[1])])
        super().__init__(model, action_low=b[:1], action_high=b[1:],
                         obs_low=np.zeros(2), obs_high=obs_high, weight=p.m * p.g,
                         render_mode=render_mode, roughness=roughness)
        if t[0] >= obs_high[0]:
            raise ValueError(f"target apex height must be below {obs_high[0]} m, got {t[0]}")
        # the target and sigmas as Python floats for the reward (works on floats and on
        # the vector env's columns alike)
        self._ty, self._tv = float(t[0]), float(t[1])

    def nominal_state(self) -> np.ndarray:
        """The target apex (y*, vx*) [m, m/s]: the centre of the reset distribution. On
        flat ground every apex is a fixed point of the stride map for the touchdown
        angle that returns the runner to the same height (energy is conserved), if one
        exists in the action box (the default target: beta ~ 67 deg)."""
        return self.target.copy()

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        n = self.reset_noise
        return self.target * (1.0 + rng.uniform(-n, n, size=2))

    def _state_rule(self, state: np.ndarray) -> str | None:
        if not state[0] > 0.0:
            return "the apex height y must be > 0 m (the point mass above the ground)"
        return None

    def _reward(self, x, u, exp):
        ey = (x[0] - self._ty) / self.sigma_y
        ev = (x[1] - self._tv) / self.sigma_v
        return exp(-0.5 * (ey * ey + ev * ev))

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Pose:
        y = float(state[0])
        beta = float(action[0])
        l0 = self.model.params.l0
        return Pose(mass=(0.0, y), leg_top=(0.0, y),
                    foot=(l0 * math.cos(beta), y - l0 * math.sin(beta)))
