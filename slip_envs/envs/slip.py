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
from slip_envs.models.base import Stride
from slip_envs.models.slip import SLIP, SLIPParams

DEG = math.pi / 180.0  #: one degree [rad]


class SLIPEnv(StrideEnv):
    """
    ## Description
    The spring-loaded inverted pendulum (SLIP) of Blickhan (1989) and Seyfarth et al.
    (2002): a point mass on a massless spring leg. Each step is one stride from apex to
    apex: ballistic flight down to touchdown, spring stance, liftoff, flight up to the
    next apex. The agent picks the touchdown angle once per stride, at the apex. Physics
    in SI units; see MODELS.md ("SLIP").

    ## Action Space
    ``Box(beta_min, beta_max, (1,), float32)``: the touchdown angle β [rad], measured
    **from the ground**, foot ahead of the hip (π/2 is a vertical leg). Defaults 45°–90°.
    Peers that measure from the vertical (vibly's ``angle_of_attack``) use π/2 − β.
    Out-of-range actions are clipped (``info["action_clipped"]`` is True); NaN or inf
    raises ``ValueError``.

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
    y = y*(1 + U(−n, n)), vx = vx*(1 + U(−n, n)) with n = ``reset_noise`` (default 0.05).
    ``reset(options={"state": [y, vx]})`` starts from a given apex state.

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
    - ``render_mode="rgb_array"``: ``render()`` draws the last stride.

    ## Version History
    - v0: initial release.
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
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (2,) or not np.isfinite(t).all() or (t <= 0).any():
            raise ValueError(f"target must be a finite apex state (y > 0 m, vx > 0 m/s), "
                             f"got {target!r}")
        b = range_option("beta_range", beta_range, 0.0, math.pi)
        self.target = t
        self.reset_noise = real_option("reset_noise", reset_noise, high=1.0)  # relative
        self.roughness = real_option("roughness", roughness)
        self.sigma_y = real_option("sigma_y", sigma_y, strict=True)
        self.sigma_v = real_option("sigma_v", sigma_v, strict=True)
        obs_high = np.array([4.0 * p.l0, max(20.0, 4.0 * t[1])])
        super().__init__(model, action_low=b[:1], action_high=b[1:],
                         obs_low=np.zeros(2), obs_high=obs_high, render_mode=render_mode)
        if t[0] >= obs_high[0]:
            raise ValueError(f"target apex height must be below {obs_high[0]} m, got {t[0]}")

    def _initial_state(self, options: dict[str, Any] | None) -> np.ndarray:
        if options and "state" in options:
            s = np.asarray(options["state"], dtype=np.float64)
            if s.shape != (2,) or not np.isfinite(s).all():
                raise ValueError(f"options['state'] must be a finite (y, vx), got {s!r}")
            return s
        n = self.reset_noise
        return self.target * (1.0 + self.np_random.uniform(-n, n, size=2))

    def _reward(self, state: np.ndarray, action: np.ndarray, stride: Stride) -> float:
        ey = (state[0] - self.target[0]) / self.sigma_y
        ev = (state[1] - self.target[1]) / self.sigma_v
        return math.exp(-0.5 * (ey * ey + ev * ev))

    def _next_ground(self) -> float:
        if self.roughness == 0.0:
            return 0.0
        return float(self.np_random.uniform(-self.roughness, self.roughness))

    def _stride_info(self, stride: Stride) -> dict[str, Any]:
        if stride.failure is not None:
            return {}
        p = self.model.params
        # energy relative to the nominal ground level 0 (the model's is relative to
        # the last stance's ground)
        return {"energy": float(stride.info["energy"] + p.m * p.g * self.ground)}
