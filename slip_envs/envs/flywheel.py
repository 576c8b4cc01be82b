"""slip_envs/FlywheelSLIP-v0: SLIP with a locked flywheel body, one stride per step."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq

from slip_envs.envs.base import (
    StrideEnv,
    params_from,
    range_option,
    real_option,
    reject_unknown_options,
)
from slip_envs.models.base import real_array
from slip_envs.models.flywheel import FlywheelSLIP, FlywheelSLIPParams
from slip_envs.render import Pose

DEG = math.pi / 180.0  #: one degree [rad]
OBS_HEIGHT_FACTOR = 4.0  #: observation bound on the apex height y, in leg lengths [-]
OBS_MIN_SPEED_BOUND = 20.0  #: observation bound on vx at least this [m/s] ...
OBS_SPEED_FACTOR = 4.0  #: ... and at least this times the target speed [-]
#: observation bound on |omega|: this times (the speed bound / l0), a spin matched to
#: rolling at twice the largest forward speed the box allows [-]
OBS_SPIN_FACTOR = 2.0
DEFAULT_TARGET = (1.0, 5.0)  #: the target apex (y* [m], vx* [m/s]), SLIP-v0's
BETA_REF = 66.5 * DEG  #: among several gaits through the target apex, the β* nearest this [rad]
GAIT_SCAN = 25  #: touchdown angles scanned over the action box to bracket a gait [count]
GAIT_XTOL = 1e-14  #: absolute tolerance of the gait's touchdown angle [rad]
#: a target gait must repeat to this relative error (natural units: l0, sqrt(g l0),
#: sqrt(g/l0)); the stride itself is accurate to ~1e-10 [-]
GAIT_CHECK = 1e-8


def matched_gait(model: FlywheelSLIP, y: float, vx: float, low: float, high: float,
                 beta_ref: float) -> tuple[np.ndarray, float]:
    """The periodic gait through the apex (y, vx) [m, m/s] with matched spin, and its β.

    A periodic gait keeps its energy, so its touchdown loses nothing: the spin at the
    apex is the rolling rate ``model.matched_spin`` of the touchdown (docs/models.md,
    "Flywheel SLIP (placed leg): apex section"). Along those matched apexes one equation
    is left, y'(β) = y, as for SLIP: the touchdown angles in [low, high] are scanned
    (``GAIT_SCAN`` of them), each sign change is refined by ``brentq`` and the root
    nearest ``beta_ref`` is kept. Returns (apex state (y, vx, ω) [m, m/s, rad/s], β [rad]);
    ValueError if no β in the box gives a gait that repeats to ``GAIT_CHECK``.
    """
    p = model.params

    def state(beta: float) -> np.ndarray:
        return np.array([y, vx, model.matched_spin(np.array([y, vx, 0.0]), beta)])

    def miss(beta: float) -> float:
        x = state(beta)
        if not math.isfinite(x[2]):
            return math.nan
        s = model.stride(x, np.array([beta]))
        return math.nan if s.failure is not None else float(s.state[0]) - y

    grid = np.linspace(low, high, GAIT_SCAN)
    f = [miss(b) for b in grid.tolist()]
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], f[:-1], f[1:]):
        if math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0.0:
            roots.append(float(a) if fa == 0.0 else brentq(miss, a, b, xtol=GAIT_XTOL))
    scale = np.array([p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.g / p.l0)])
    for beta in sorted(roots, key=lambda b: abs(b - beta_ref)):
        x = state(beta)
        s = model.stride(x, np.array([beta]))
        if s.failure is None and np.max(np.abs(s.state - x) / np.maximum(np.abs(x), scale)) \
                <= GAIT_CHECK:
            return x, beta
    raise ValueError(f"no periodic gait with matched spin through the apex (y, vx) = "
                     f"({y!r} m, {vx!r} m/s) for a touchdown angle in [{low:.6g}, {high:.6g}] "
                     f"rad")


class FlywheelSLIPEnv(StrideEnv):
    """
    ## Description
    The flywheel SLIP (notes §3.1; docs/models.md, "Spoked runner"): SLIP whose body has
    a rotational inertia I = m r_g² about the hip (the hub), locked to the leg while the
    foot is on the ground and spinning freely at a constant rate ω in flight. Each step
    is one stride from apex to apex: flight down to touchdown, where the foot is pinned
    and an impact forces the body's spin to the leg's rolling rate (losing energy unless
    the spin already matches), spring stance with the body turning with the leg, liftoff
    at rest length, flight up to the next apex. The agent picks the touchdown angle once
    per stride, at the apex. Physics in SI units (:mod:`slip_envs.models.flywheel`).

    **Why this target gait.** A periodic gait keeps its energy, so its spin matches at
    touchdown: every gait is a *matched* gait, and through a given apex (y*, vx*) there
    is one for the right β (:func:`matched_gait`). The default target is the apex of
    SLIP-v0, 1 m at 5 m/s (Seyfarth's runner), with its matched spin: (y*, vx*, ω*) =
    (1 m, 5 m/s, 4.0760 rad/s) at β* = 66.492°, 1811.4 J (SLIP-v0's 1784.8 J plus the
    spin's 26.6 J), 4.92 m/s on average, duty factor 0.39, so the two envs compare
    directly. Its stride map has the multipliers 1 (the family of matched gaits over
    the energy), 0 (the stance sees the apex only through the two rates after the
    impact) and 0.79: open-loop stable, as SLIP's gait there (0.79), and like it near
    the fold at the shallow edge of the stable band (at this β the gaits end about 1 %
    of energy lower). The flight clears the touchdown height l0 sin β* by 8.3 cm. The
    model's reference gait at β = 68° (``FlywheelSLIP.nominal_state``, multiplier −0.016,
    nearly deadbeat) flies only 1.5 cm above its touchdown height: a 5 % start in apex
    height or 1.5 cm of ground roughness would make the touchdown impossible
    (``no_touchdown``), so it is not the env's target. On flat ground the runner can only
    lose energy (at mismatched touchdowns), never gain it.

    ## Action Space
    ``Box(beta_min, beta_max, (1,), float32)``: the touchdown angle β [rad] **from the
    ground**, foot ahead of the hip (π/2 is a vertical leg); defaults 45°–90°. vibly's
    ``angle_of_attack`` is π/2 − β. Out-of-range actions are clipped
    (``info["action_clipped"]``); NaN, inf, bools, strings, complex numbers, None or a
    wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(low, high, (3,), float32)``: the apex state

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | y: hub apex height above the last stance's ground | 0 | 4 l0 | m |
    | 1 | vx: forward speed at the apex | 0 | V = max(20, 4 vx*) | m/s |
    | 2 | omega: body spin, positive rolling forward | −2 V/l0 | 2 V/l0 | rad/s |

    (2 V/l0 is the spin of a body rolling at twice the largest speed of the box.)

    ## Rewards
    ``exp(-½ [((y − y*)/σ_y)² + ((vx − vx*)/σ_v)² + ((ω − ω*)/σ_ω)²])`` per completed
    stride, in (0, 1]: 1 on the target gait, which holds the target apex and reaches
    touchdown with matched spin (the spin term rewards running without impact losses);
    0 for a failed stride. Defaults σ_y = 0.05 m, σ_v = 0.25 m/s, σ_ω = 0.25 rad/s
    (σ_v/l0: a spin error worth the speed error at the leg's tip).

    ## Starting State
    On the target gait's energy level E*: y = y*(1 + U(−n, n)), ω = ω*(1 + U(−n, n)) with
    n = ``reset_noise`` (default 0.05), and vx > 0 such that ½ m vx² + m g y + ½ I ω² = E*.
    The runner cannot gain energy on flat ground, and with a fixed β its gaits end about
    1 % of energy below E*: starts off the level would start many episodes on an energy
    from which no action of the box ever returns to the target. ``nominal_state()`` is
    the target gait (y*, vx*, ω*), ``nominal_action()`` its β*.
    ``reset(options={"state": [y, vx, omega]})`` starts from any apex inside the
    observation box that is physical (y > 0: the hub above the ground); any other key,
    or options that are not a dict, raise ``ValueError``.

    ## Episode End
    Terminated when a stride fails (``info["failure"]``: ``no_touchdown``, ``fell``,
    ``reversed``, ``no_liftoff``, ``no_flight``, ``integration_failed``) or the state
    leaves the observation box (``out_of_bounds``). Truncated after 200 strides
    (``max_episode_steps``).

    ## Arguments
    ``gym.make("slip_envs/FlywheelSLIP-v0", params=None, target=(1.0, 5.0),
    reset_noise=0.05, roughness=0.0, sigma_y=0.05, sigma_v=0.25, sigma_omega=0.25,
    beta_range=(45°, 90°), render_mode=None)``

    - ``params``: ``FlywheelSLIPParams`` or a dict of its fields (m, k, l0, g, r_g).
      Default: Seyfarth's runner m = 80 kg, k = 20 kN/m, l0 = 1 m, g = 9.81 m/s² with
      r_g = 0.2 m (I = 3.2 kg m², r_g/l0 of the spoked runner of notes §4.3).
    - ``target``: the target apex (y*, vx*) [m, m/s]; the target gait is the periodic
      gait with matched spin through it (:func:`matched_gait`, the β* in ``beta_range``
      nearest 66.5°), a ``ValueError`` if there is none.
    - ``reset_noise``: n above, in [0, 1), small enough that every start has a real vx
      inside the box (else ``ValueError``).
    - ``roughness``: each stance's ground height is drawn independently from
      U(−roughness, roughness) [m] around the nominal level 0 (not a random walk).
    - ``render_mode="rgb_array"``: ``render()`` returns a frame of the last stride (the
      hub's path, the leg at touchdown and liftoff, the body as a wheel of radius r_g
      with a mark at its angle, at the apexes fainter); right after ``reset`` the runner
      at its apex with the leg at ``nominal_action()``; after a stride that failed before
      touchdown, the apex it started from and the failure's name.
      ``render_mode="human"`` shows the frames in a non-blocking matplotlib window (a
      silent no-op display under Agg).

    ``info`` has the same keys on every step: those of :mod:`slip_envs.envs.base`
    (``energy`` includes the spin's ½ I ω²) plus ``impact_loss`` [J], the kinetic energy
    lost at the stride's touchdown (None on a failed stride).
    ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` runs N copies in one
    batched call (:mod:`slip_envs.envs.vector`).

    ## Version History
    - v0: initial release.
    """

    STRIDE_INFO = ("impact_loss",)  #: kinetic energy lost at the touchdown impact [J]

    def __init__(self, params: FlywheelSLIPParams | dict | None = None,
                 target: tuple[float, float] = DEFAULT_TARGET, reset_noise: float = 0.05,
                 roughness: float = 0.0, sigma_y: float = 0.05, sigma_v: float = 0.25,
                 sigma_omega: float = 0.25,
                 beta_range: tuple[float, float] = (45 * DEG, 90 * DEG),
                 render_mode: str | None = None, **unknown: Any) -> None:
        reject_unknown_options(type(self), unknown)
        p = params_from(params, FlywheelSLIPParams)
        model = FlywheelSLIP(p)
        b = range_option("beta_range", beta_range, 0.0, math.pi)
        low, high = float(b[0]), float(b[1])
        self.reset_noise = real_option("reset_noise", reset_noise, high=1.0)  # relative
        self.sigma = np.array([real_option("sigma_y", sigma_y, strict=True),
                               real_option("sigma_v", sigma_v, strict=True),
                               real_option("sigma_omega", sigma_omega, strict=True)])
        try:
            t = real_array(target, "target", (2,), ("y*", "vx*"))
        except ValueError:
            t = None
        if t is None or (t <= 0).any():
            raise ValueError(f"target must be a finite apex (y* > 0 m, vx* > 0 m/s), "
                             f"got {target!r}")
        if t[0] >= OBS_HEIGHT_FACTOR * p.l0:
            raise ValueError(f"target apex height must be below {OBS_HEIGHT_FACTOR * p.l0} m, "
                             f"got {t[0]}")
        x, beta = matched_gait(model, float(t[0]), float(t[1]), low, high, BETA_REF)
        speed_bound = max(OBS_MIN_SPEED_BOUND, OBS_SPEED_FACTOR * float(x[1]))
        spin_bound = OBS_SPIN_FACTOR * speed_bound / p.l0
        obs_low = np.array([0.0, 0.0, -spin_bound])
        obs_high = np.array([OBS_HEIGHT_FACTOR * p.l0, speed_bound, spin_bound])
        super().__init__(model, action_low=b[:1], action_high=b[1:], obs_low=obs_low,
                         obs_high=obs_high, weight=p.m * p.g, render_mode=render_mode,
                         roughness=roughness)
        self.target = x  #: the target gait's apex (y*, vx*, ω*) [m, m/s, rad/s]
        self.gait_action = np.array([beta])  #: its touchdown angle (β*,) [rad]
        self.target_energy = model.energy(x)  #: E* [J], the energy of every random start
        # reward constants as Python floats (the reward runs on floats and on columns)
        self._t = [float(v) for v in x]
        self._s = [float(v) for v in self.sigma]
        self._check_reset_noise(speed_bound)

    def nominal_state(self) -> np.ndarray:
        """The target gait's apex (y*, vx*, ω*) [m, m/s, rad/s], a fixed point of the stride
        map at ``nominal_action()``: the centre of the reset distribution."""
        return self.target.copy()

    def nominal_action(self) -> np.ndarray:
        """The target gait's touchdown angle (β*,) [rad] (68° for the default target)."""
        return self.gait_action.copy()

    def _speed_on_level(self, y: float, omega: float) -> float:
        """vx [m/s] of the apex at height y [m] with spin ω [rad/s] on the energy level E*
        (NaN if that level is below the apex's potential and spin energy)."""
        p = self.model.params
        ke = self.target_energy / p.m - p.g * y - 0.5 * p.r_g * p.r_g * omega * omega
        return math.sqrt(2.0 * ke) if ke > 0.0 else math.nan

    def _check_reset_noise(self, speed_bound: float) -> None:
        """ValueError unless every start of the reset distribution has a real vx in the box
        (the slowest start is the highest with the fastest spin, the fastest the lowest
        with the slowest)."""
        n = self.reset_noise
        y, _, om = self.target.tolist()
        slowest = self._speed_on_level(y * (1.0 + n), om * (1.0 + n))
        fastest = self._speed_on_level(y * (1.0 - n), om * (1.0 - n))
        if not (slowest > 0.0 and fastest < speed_bound and y * (1.0 + n) <
                self.observation_space.high[0]):
            raise ValueError(f"reset_noise = {n!r} is too large: the starts on the target's "
                             f"energy level ({self.target_energy:.6g} J) need a real apex "
                             f"speed vx in (0, {speed_bound:g}) m/s and y below "
                             f"{self.observation_space.high[0]:g} m")

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        n = self.reset_noise
        u = rng.uniform(-n, n, size=2)
        y = self._t[0] * (1.0 + u[0])
        om = self._t[2] * (1.0 + u[1])
        return np.array([y, self._speed_on_level(y, om), om])

    def _state_rule(self, state: np.ndarray) -> str | None:
        if not state[0] > 0.0:
            return "the apex height y must be > 0 m (the hub above the ground)"
        return None

    def _reward(self, x, u, exp):
        t, s = self._t, self._s
        e0 = (x[0] - t[0]) / s[0]
        e1 = (x[1] - t[1]) / s[1]
        e2 = (x[2] - t[2]) / s[2]
        return exp(-0.5 * (e0 * e0 + e1 * e1 + e2 * e2))

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Pose:
        """The hub at its apex, the leg at β, the body turned so that it meets the leg at
        touchdown (as in the recorded stride: φ_apex = β − ω t_fall)."""
        y, _, omega = (float(v) for v in state)
        beta = float(action[0])
        p = self.model.params
        drop = y - p.l0 * math.sin(beta)
        t_fall = math.sqrt(2.0 * drop / p.g) if drop > 0.0 else 0.0
        return Pose(mass=(0.0, y), leg_top=(0.0, y),
                    foot=(p.l0 * math.cos(beta), y - p.l0 * math.sin(beta)),
                    body_angle=beta - omega * t_fall, body_radius=p.r_g)
