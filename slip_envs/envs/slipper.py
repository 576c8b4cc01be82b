"""slip_envs/SLIPPER-v0: SLIP with a pendulum body, one stride per step."""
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
from slip_envs.models.slipper import (
    DEFAULT_BODY_MASS,
    DEFAULT_L0,
    DEFAULT_SPEED,
    SLIPPER,
    SOURCE_P_GAIN_TILDE,
    SLIPPERParams,
)
from slip_envs.render import Pose

DEG = math.pi / 180.0  #: one degree [rad]
TIPPED = "tipped"  #: env-level failure: |phi| > phi_limit at an apex

#: The env's default runner: the source's configuration at human scale (SLIPPERParams
#: defaults: m_b = 60 kg, m_f = 22.2 kg, r_c = 0.57 m, k~ = 9 at ~7 m/s) with the source's
#: P law on the pitch rate (K~ = 2, i.e. K_phi = 2 m_b l0 v [N m s/rad]) and the desired
#: pitch rate as the second action.
DEFAULT_HIP_GAIN = SOURCE_P_GAIN_TILDE * DEFAULT_BODY_MASS * DEFAULT_L0 * DEFAULT_SPEED
DEFAULT_PARAMS = SLIPPERParams(hip_mode="p", hip_gain=DEFAULT_HIP_GAIN, pitch_rate_action=True)

#: The periodic gait of DEFAULT_PARAMS through the apex (y_c, vx_c) = (0.55 m, 6.93 m/s)
#: (single shooting with beta and phi_dot_des free; tests/test_slipper_env.py re-solves
#: it): apex state (y_c [m], vx_c [m/s], phi [rad], phi_dot [rad/s]) and its action
#: (beta [rad] ~ 65.99 deg, phi_dot_des [rad/s]).
DEFAULT_TARGET = (0.55, 6.93)
DEFAULT_GAIT_STATE = (0.55, 6.93, -0.009420251659036762, 0.09418942175308727)
DEFAULT_GAIT_ACTION = (1.151713399474416, -0.17800251429657932)

OBS_HEIGHT_FACTOR = 3.0  #: observation bound on y_c, in leg lengths [-]
OBS_MIN_SPEED_BOUND = 30.0  #: observation bound on vx_c at least this [m/s]
OBS_SPEED_FACTOR = 4.0  #: ... and at least this times the target speed [-]
OBS_PHI_DOT_BOUND = 25.0  #: observation bound on |phi_dot| [rad/s]


class SLIPPEREnv(StrideEnv):
    """
    ## Description
    SLIPPER, the spring-loaded inverted pendulum with a pendulum body (notes §3.2,
    docs/models.md "SLIPPER"): a frame (hip) mass at the top of a massless spring leg and a
    body mass hanging from the hip on a rigid link (phi = 0: straight below the hip),
    with an extra rotational inertia. A hip torque acts between leg and body in stance.
    Each step is one stride from a centre-of-mass (COM) apex to the next: flight
    (ballistic COM, constant pitch rate), touchdown when the hip is at l0 sin(beta),
    stance (equations derived with sympy from the Lagrangian), liftoff at rest length,
    flight up to the apex. Physics in SI units.

    The default runner is the source's configuration at human scale (m_b = 60 kg,
    m_f = 22.2 kg, r_c = 0.57 m, I = 2.66 kg m^2, k = 26.5 kN/m, l0 = 1 m, g = 9.81 m/s^2:
    the source's k~ = 9, g~ = 0.2 at a 7 m/s touchdown) with the source's P law on the
    pitch rate in stance, tau = -K_phi (phi_dot - phi_dot_des), K_phi = 840 N m s/rad
    (the source's gain 2).

    ## Action Space
    With the default params (hip_mode "p", ``pitch_rate_action=True``):
    ``Box([beta_min, rate_min], [beta_max, rate_max], (2,), float32)``:

    | Num | Action | Default min | Default max | Unit |
    |-----|--------|-------------|-------------|------|
    | 0 | beta: touchdown angle from the ground, foot ahead of the hip | 45° | 90° | rad |
    | 1 | phi_dot_des: desired pitch rate of the P law for the coming stance | -2 | 2 | rad/s |

    With params whose ``pitch_rate_action`` is False (hip modes "none", "constant", or
    "p" with a fixed ``phi_dot_des``) the action is ``(beta,)`` only. A vertical-based
    angle of attack is pi/2 - beta. Out-of-range actions are clipped
    (``info["action_clipped"]``); NaN, inf, bools, strings, complex numbers, None or a
    wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(low, high, (4,), float32)``, the COM apex state:

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | y_c: COM apex height above the last stance's ground | 0 | 3 l0 | m |
    | 1 | vx_c: COM forward speed | 0 | max(30, 4 vx*) | m/s |
    | 2 | phi: pendulum angle (0: body below the hip), wrapped | -pi | pi | rad |
    | 3 | phi_dot: pitch rate (constant in flight) | -25 | 25 | rad/s |

    ## Rewards
    ``exp(-1/2 [((y_c - y*)/s_y)^2 + ((vx_c - vx*)/s_v)^2 + (phi/s_phi)^2 +
    (phi_dot/s_w)^2])`` per completed stride, in (0, 1]: hold the target gait (y*, vx*)
    with the body upright on its hip (phi = 0, not swinging). 0 for a failed stride.
    Defaults s_y = 0.05 m, s_v = 0.25 m/s, s_phi = 0.2 rad, s_w = 1 rad/s.

    ## Starting State
    The nominal apex state (the periodic gait through the target for the default params,
    ``DEFAULT_GAIT_STATE``; else (y*, vx*, 0, 0)) plus independent noise: y_c and vx_c
    times 1 + U(-n, n), phi + U(-n, n) rad and phi_dot + U(-n, n) rad/s with
    n = ``reset_noise`` (default 0.05); ``nominal_state()`` is that nominal apex and
    ``nominal_action()`` the gait's action (``DEFAULT_GAIT_ACTION``; else the middle of the
    action box). ``reset(options={"state": [y_c, vx_c, phi, phi_dot]})`` starts from a
    given apex: it must lie in the observation box and be physical (the hip and the body
    mass above the ground); any other key, or options that are not a dict, raise
    ``ValueError``.

    ## Episode End
    Terminated when a stride fails (``info["failure"]``: ``no_touchdown``, ``fell`` — the
    body mass reaches the ground —, ``reversed``, ``no_liftoff``, ``no_flight``,
    ``integration_failed``), when the state leaves the observation box
    (``out_of_bounds``) or when |phi| > ``phi_limit`` at an apex (``tipped``). Truncated
    after 200 strides (``max_episode_steps``).

    ## Arguments
    ``gym.make("slip_envs/SLIPPER-v0", params=None, target=(0.55, 6.93), reset_noise=0.05,
    roughness=0.0, sigma_y=0.05, sigma_v=0.25, sigma_phi=0.2, sigma_phi_dot=1.0,
    beta_range=(45°, 90°), phi_dot_des_range=(-2, 2), phi_limit=pi/2, render_mode=None)``

    - ``params``: ``SLIPPERParams`` or a dict of its fields; default ``DEFAULT_PARAMS``.
    - ``target``: the target apex (y*, vx*) [m, m/s].
    - ``roughness``: each stance's ground height is drawn independently from
      U(-roughness, roughness) [m] around the nominal level 0 (``self.np_random``).
    - ``render_mode="rgb_array"``: ``render()`` returns a frame of the last stride: hip and
      body paths, the leg and the pendulum link (the body's rotation phi) at touchdown and
      liftoff; right after ``reset`` the runner at its apex (hip, link, body, leg at
      ``nominal_action()``); after a stride that failed before anything was recorded,
      the apex it started from and the failure's name. ``render_mode="human"`` shows the
      frames in a non-blocking matplotlib window (a silent no-op display under Agg).

    ``info`` has the same keys on every step: those of :mod:`slip_envs.envs.base` plus
    ``hip_work`` [J] (the hip torque's work over the stride; None on a failed stride).
    ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` runs N copies in one
    batched call (:mod:`slip_envs.envs.vector`).

    ## Version History
    - v0: initial release (reset options and actions validated, ``hip_work`` on every step,
      ``info["period"]``, ``render_mode="human"``, a vector entry point).
    """

    STRIDE_INFO = ("hip_work",)  #: the hip torque's work over the stride [J]

    def __init__(self, params: SLIPPERParams | dict | None = None,
                 target: tuple[float, float] = DEFAULT_TARGET, reset_noise: float = 0.05,
                 roughness: float = 0.0, sigma_y: float = 0.05, sigma_v: float = 0.25,
                 sigma_phi: float = 0.2, sigma_phi_dot: float = 1.0,
                 beta_range: tuple[float, float] = (45 * DEG, 90 * DEG),
                 phi_dot_des_range: tuple[float, float] = (-2.0, 2.0),
                 phi_limit: float = math.pi / 2, render_mode: str | None = None,
                 **unknown: Any) -> None:
        reject_unknown_options(type(self), unknown)
        p = params_from(params, SLIPPERParams, DEFAULT_PARAMS)
        model = SLIPPER(p)
        try:
            t = real_array(target, "target", (2,), ("y*", "vx*"))
        except ValueError:
            t = None
        if t is None or (t <= 0).any():
            raise ValueError("target must be a finite apex (y* > 0 m, vx* > 0 m/s), "
                             f"got {target!r}")
        self.target = t
        self.reset_noise = real_option("reset_noise", reset_noise, high=1.0)
        self.sigma = np.array([real_option("sigma_y", sigma_y, strict=True),
                               real_option("sigma_v", sigma_v, strict=True),
                               real_option("sigma_phi", sigma_phi, strict=True),
                               real_option("sigma_phi_dot", sigma_phi_dot, strict=True)])
        self.phi_limit = real_option("phi_limit", phi_limit, strict=True)
        b = range_option("beta_range", beta_range, 0.0, math.pi)
        low, high = [b[0]], [b[1]]
        if p.pitch_rate_action:
            r = range_option("phi_dot_des_range", phi_dot_des_range)
            low.append(r[0])
            high.append(r[1])
        obs_high = np.array([OBS_HEIGHT_FACTOR * p.l0,
                             max(OBS_MIN_SPEED_BOUND, OBS_SPEED_FACTOR * t[1]), math.pi,
                             OBS_PHI_DOT_BOUND])
        obs_low = np.array([0.0, 0.0, -math.pi, -OBS_PHI_DOT_BOUND])
        if t[0] >= obs_high[0]:
            raise ValueError(f"target apex height must be below {obs_high[0]} m, got {t[0]}")
        super().__init__(model, action_low=np.array(low), action_high=np.array(high),
                         obs_low=obs_low, obs_high=obs_high, weight=p.total_mass * p.g,
                         render_mode=render_mode, roughness=roughness)
        self._default_gait = p == DEFAULT_PARAMS and tuple(t.tolist()) == DEFAULT_TARGET
        if self._default_gait:
            self._nominal = np.array(DEFAULT_GAIT_STATE)
        else:
            self._nominal = np.array([t[0], t[1], 0.0, 0.0])
        # reward constants as Python floats (the reward runs on floats and on columns)
        self._ty, self._tv = float(t[0]), float(t[1])
        self._s = [float(v) for v in self.sigma]
        # COM -> hip and COM -> body distances along the link [m]
        self._r_hip = p.m_b * p.r_c / p.total_mass
        self._r_body = p.m_f * p.r_c / p.total_mass

    def nominal_state(self) -> np.ndarray:
        """The noise-free starting apex: for the default params and target the periodic
        gait ``DEFAULT_GAIT_STATE`` (y_c, vx_c, phi, phi_dot); else (y*, vx*, 0, 0)."""
        return self._nominal.copy()

    def nominal_action(self) -> np.ndarray:
        """``DEFAULT_GAIT_ACTION`` (beta, phi_dot_des) of the default gait; else the middle
        of the action box."""
        if self._default_gait and self.action_space.shape == (2,):
            return np.array(DEFAULT_GAIT_ACTION)
        return super().nominal_action()

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        n = self.reset_noise
        u = rng.uniform(-n, n, size=4)
        x = self._nominal.copy()
        x[0] *= 1.0 + u[0]
        x[1] *= 1.0 + u[1]
        x[2] += u[2]
        x[3] += u[3]
        return x

    def _state_rule(self, state: np.ndarray) -> str | None:
        y, _, phi, _ = state.tolist()
        c = math.cos(phi)
        if not (y + self._r_hip * c > 0.0 and y - self._r_body * c > 0.0):
            return ("the hip and the body mass must be above the ground: "
                    f"y_c + {self._r_hip:.4g} cos(phi) > 0 and y_c - {self._r_body:.4g} "
                    "cos(phi) > 0 [m]")
        return None

    def _reward(self, x, u, exp):
        s = self._s
        e0 = (x[0] - self._ty) / s[0]
        e1 = (x[1] - self._tv) / s[1]
        e2 = x[2] / s[2]
        e3 = x[3] / s[3]
        return exp(-0.5 * (e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3))

    def _extra_failure(self, x):
        return TIPPED, abs(x[2]) > self.phi_limit

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Pose:
        y, _, phi, _ = (float(v) for v in state)
        sn, cs = math.sin(phi), math.cos(phi)
        hip = (self._r_hip * sn, y + self._r_hip * cs)
        body = (-self._r_body * sn, y - self._r_body * cs)
        beta = float(action[0])
        l0 = self.model.params.l0
        foot = (hip[0] + l0 * math.cos(beta), hip[1] - l0 * math.sin(beta))
        return Pose(mass=hip, leg_top=hip, foot=foot, bob=body)
