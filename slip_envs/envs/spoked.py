"""slip_envs/SpokedRunner-v0: the d-spoke runner, one stride (liftoff to liftoff) per step."""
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
    sin_each,
)
from slip_envs.models.base import CODE_OK, StrideBatch
from slip_envs.models.spoked import KAPPA_RANGE, SpokedRunner, SpokedRunnerParams
from slip_envs.render import Pose

DEFAULT_SPEED = 3.0  #: rolling speed [m/s] that labels the default target gait's energy
DEFAULT_KAPPA_RANGE = (0.5, 1.5)  #: default action box of the stiffness scale κ [-]
FAST_BRANCH = 1  #: SpokedRunner.periodic_symmetric's index of the fast-spin branch
PASSIVE_KAPPA = 1.0  #: κ of the passive runner (every spoke at stiffness k) [-]
OBS_MIN_SPEED_BOUND = 20.0  #: observation bound on l_dot at least this [m/s] ...
OBS_SPEED_FACTOR = 4.0  #: ... and at least this times the target speed [-]; theta_dot's
#: bound is the same speed over l0 [rad/s]


class EnvSpokedRunner(SpokedRunner):
    """The spoked runner as the env uses it: :class:`SpokedRunner` whose ``stride_batch``
    also reports ``info["energy"]`` [J] (NaN on a failure), which every env's step info
    carries and ``SpokedRunner.stride_batch`` leaves out. Each row's energy is computed as
    ``SpokedRunner.stride`` computes it (same operations, ``math.sin`` per row through
    :func:`~slip_envs.envs.base.sin_each`), so the native vector env's infos equal the
    single env's bit for bit."""

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None) -> StrideBatch:
        b = super().stride_batch(states, actions, grounds)
        if "energy" in b.info:  # the model reports it itself
            return b
        p = self.params
        th, ld, thd = b.state[:, 0], b.state[:, 1], b.state[:, 2]
        sin_th = sin_each(th)
        J = p.l0 * p.l0 + p.r_g * p.r_g  # (m l0² + I)/m [m²], as SpokedRunner._J
        gl0 = p.g * p.l0
        with np.errstate(invalid="ignore"):
            energy = p.m * (0.5 * (ld * ld + J * thd * thd) + gl0 * sin_th)
        b.info["energy"] = np.where(b.code == CODE_OK, energy, np.nan)
        return b


class SpokedRunnerEnv(StrideEnv):
    """
    ## Description
    The d-spoke runner (notes §3.1, "spoked touchdown"; docs/models.md, "Spoked runner"):
    a body of mass m and inertia I = m r_g² carrying d massless spring spokes (stiffness
    k, rest length l0) at the spacing 2π/d, like a rimless wheel with springy spokes.
    In stance one spoke stands on the ground, locked to the body; in flight the body
    spins at its liftoff rate until the next spoke's tip reaches the ground (an impact
    matches the spin to the new spoke's rolling rate, losing energy unless it already
    matches). Each step is one stride from a liftoff to the next: flight, touchdown of the
    next spoke, stance, liftoff. The agent sets, once per stride at the liftoff, the
    stiffness scale κ of the spoke that lands next (stiffness k κ through its stance;
    changing the stiffness of an unloaded massless spoke costs no energy, so κ steers
    the gait but cannot add energy). Physics in SI units (:mod:`slip_envs.models.spoked`).

    **Why this target gait.** With the default runner (d = 6, r_g = 0.2 m) the study
    (``slip_envs.analysis.spoked_study``) finds stable passive gaits (κ = 1) only on the
    fast-spin branch of the symmetric gaits, at rolling speeds around 3 m/s and from
    5.5 m/s on. The default target is the symmetric fast-branch gait at the energy
    ``rolling_energy(3 m/s)`` = 1159.2 J, liftoff (θ*, l̇*, θ̇*) = (1.8752 rad,
    1.6830 m/s, 2.6728 rad/s), about 2.99 m/s on average, duty factor 0.55, every
    stride landing on the next spoke. It lies in the middle of the slow window of stable
    passive gaits, about 2.65–3.3 m/s (−7 % to +7 % of its energy; |λ| from 0.78 to
    0.91; the branch's symmetric gait ends below, a flip bounds it above, near
    3.35 m/s): its nontrivial multipliers are a complex pair of
    modulus 0.88 (besides the family multiplier 1 of the gaits over the energy). The
    gaits between the windows (e.g. the model's reference gait at 5 m/s) are unstable
    passively and the fast ones are marginal (|λ| ≈ 0.97–0.98), so the target is a gait
    that the passive runner holds with margin and that control can improve.

    ## Action Space
    ``Box(kappa_min, kappa_max, (1,), float32)``: κ [-], the next spoke's stiffness
    scale; default 0.5–1.5 (κ = 1, the passive runner, in the middle), at most the
    model's 0.1–10 (``kappa_range``). Out-of-range actions are clipped
    (``info["action_clipped"]``); NaN, inf, bools, strings, complex numbers, None or a
    wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(low, high, (3,), float32)``: the liftoff state of the spoke that lifts off

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | theta: its angle from the ground (the body's angle) | 0 | π | rad |
    | 1 | l_dot: its length rate | 0 | V = max(20, 4 v*) | m/s |
    | 2 | theta_dot: the body's spin, rolling forward | 0 | V/l0 | rad/s |

    (Every liftoff has 0 < θ < π, l̇ > 0 and θ̇ > 0: a stance whose spin drops to 0 has
    ``reversed``.)

    ## Rewards
    ``exp(-½ [((θ − θ*)/σ_θ)² + ((l̇ − l̇*)/σ_l)² + ((θ̇ − θ̇*)/σ_w)²])`` per completed
    stride, in (0, 1]: 1 on the target gait; 0 for a failed stride. Defaults
    σ_θ = 0.05 rad, σ_l = 0.25 m/s, σ_w = 0.25 rad/s.

    ## Starting State
    On the target gait's energy level E*: θ = θ*(1 + U(−n, n)), θ̇ = θ̇*(1 + U(−n, n))
    with n = ``reset_noise`` (default 0.05), and l̇ > 0 such that
    ½ m l̇² + ½ (m l0² + I) θ̇² + m g l0 sin θ = E*. κ cannot add energy and the impacts
    only take it, so a start below E* could never return to the target, and gaits of
    other energies are other gaits (the family multiplier 1). ``nominal_state()`` is the
    target liftoff (θ*, l̇*, θ̇*); ``nominal_action()`` is (1,), the passive gait's κ.
    ``reset(options={"state": [theta, l_dot, theta_dot]})`` starts from any liftoff inside
    the observation box that is physical (0 < θ < π and l̇ > 0: a spoke that extends as
    it lifts off); any other key, or options that are not a dict, raise ``ValueError``.

    ## Episode End
    Terminated when a stride fails (``info["failure"]``: ``double_support`` (two spokes
    on the ground), ``no_touchdown``, ``fell``, ``reversed`` (the hub swings back),
    ``no_liftoff``, ``no_flight``, ``integration_failed``) or the state leaves the
    observation box (``out_of_bounds``). Truncated after 200 strides
    (``max_episode_steps``).

    ## Arguments
    ``gym.make("slip_envs/SpokedRunner-v0", params=None, target=3.0, reset_noise=0.05,
    roughness=0.0, sigma_theta=0.05, sigma_l_dot=0.25, sigma_theta_dot=0.25,
    kappa_range=(0.5, 1.5), render_mode=None)``

    - ``params``: ``SpokedRunnerParams`` or a dict of its fields (m, k, l0, g, r_g, d).
      Default: Seyfarth's runner m = 80 kg, k = 20 kN/m, l0 = 1 m, g = 9.81 m/s² with
      r_g = 0.2 m and d = 6 spokes.
    - ``target``: the rolling speed v* [m/s] that labels the target gait's energy,
      ``rolling_energy(v*)`` = m g l0 + ½ (m + I/l0²) v*²; the target is the symmetric
      passive gait (κ = 1) of the fast-spin branch at that energy
      (``SpokedRunner.periodic_symmetric``), a ``ValueError`` if there is none.
    - ``reset_noise``: n above, in [0, 1), small enough that every start has 0 < θ < π
      and a real l̇ inside the box (else ``ValueError``).
    - ``roughness``: each stance's ground height is drawn independently from
      U(−roughness, roughness) [m] around the nominal level 0 (not a random walk).
    - ``render_mode="rgb_array"``: ``render()`` returns a frame of the last stride: the
      hub's path and, at touchdown and liftoff, every spoke (the stance spoke to its
      foot) and the body's rotation; right after ``reset`` the runner at its liftoff
      state; after a stride that failed before anything was recorded, the liftoff it
      started from and the failure's name. ``render_mode="human"`` shows the frames in a
      non-blocking matplotlib window (a silent no-op display under Agg).

    ``info`` has the same keys on every step: those of :mod:`slip_envs.envs.base`
    (``t_flight`` is the flight that opens the stride, ``t_stance`` the stance that ends
    it) plus ``impact_loss`` [J] (energy lost at the touchdown) and ``spoke`` (which spoke
    landed, as a float: 1 is the next one; None on a failed stride).
    ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` runs N copies in one
    batched call (:mod:`slip_envs.envs.vector`).

    ## Version History
    - v0: initial release.
    """

    #: energy lost at the touchdown impact [J]; the spoke that landed (1: the next one)
    STRIDE_INFO = ("impact_loss", "spoke")

    def __init__(self, params: SpokedRunnerParams | dict | None = None,
                 target: float = DEFAULT_SPEED, reset_noise: float = 0.05,
                 roughness: float = 0.0, sigma_theta: float = 0.05,
                 sigma_l_dot: float = 0.25, sigma_theta_dot: float = 0.25,
                 kappa_range: tuple[float, float] = DEFAULT_KAPPA_RANGE,
                 render_mode: str | None = None, **unknown: Any) -> None:
        reject_unknown_options(type(self), unknown)
        p = params_from(params, SpokedRunnerParams)
        model = EnvSpokedRunner(p)
        speed = real_option("target (rolling speed v* [m/s])", target, strict=True)
        k = range_option("kappa_range", kappa_range)
        if not KAPPA_RANGE[0] <= k[0] <= PASSIVE_KAPPA <= k[1] <= KAPPA_RANGE[1]:
            raise ValueError(f"kappa_range must be (low, high) with {KAPPA_RANGE[0]:g} <= low "
                             f"<= 1 <= high <= {KAPPA_RANGE[1]:g} (the model's range, with "
                             f"the passive runner's kappa = 1), got {kappa_range!r}")
        self.reset_noise = real_option("reset_noise", reset_noise, high=1.0)  # relative
        self.sigma = np.array([real_option("sigma_theta", sigma_theta, strict=True),
                               real_option("sigma_l_dot", sigma_l_dot, strict=True),
                               real_option("sigma_theta_dot", sigma_theta_dot, strict=True)])
        x = model.periodic_symmetric(model.rolling_energy(speed), FAST_BRANCH, PASSIVE_KAPPA)
        speed_bound = max(OBS_MIN_SPEED_BOUND, OBS_SPEED_FACTOR * speed)
        obs_low = np.zeros(3)
        obs_high = np.array([math.pi, speed_bound, speed_bound / p.l0])
        super().__init__(model, action_low=k[:1], action_high=k[1:], obs_low=obs_low,
                         obs_high=obs_high, weight=p.m * p.g, render_mode=render_mode,
                         roughness=roughness)
        self.target_speed = speed  #: the rolling speed v* that labels the target [m/s]
        self.target = x  #: the target gait's liftoff (θ*, l̇*, θ̇*) [rad, m/s, rad/s]
        self.target_energy = model.energy(x)  #: E* [J], the energy of every random start
        self._t = [float(v) for v in x]
        self._s = [float(v) for v in self.sigma]
        self._check_reset_noise(speed_bound)

    def nominal_state(self) -> np.ndarray:
        """The target gait's liftoff (θ*, l̇*, θ̇*) [rad, m/s, rad/s], a fixed point of the
        stride map at κ = 1: the centre of the reset distribution."""
        return self.target.copy()

    def nominal_action(self) -> np.ndarray:
        """(1.0,): the passive runner's κ, the target gait's action."""
        return np.array([PASSIVE_KAPPA])

    def _l_dot_on_level(self, theta: float, theta_dot: float) -> float:
        """l̇ [m/s] of the liftoff at θ [rad] with spin θ̇ [rad/s] on the energy level E*
        (NaN if that level is below its potential and spin energy)."""
        p = self.model.params
        J = p.l0 * p.l0 + p.r_g * p.r_g  # (m l0² + I)/m [m²]
        ke = (self.target_energy / p.m - p.g * p.l0 * math.sin(theta)
              - 0.5 * J * theta_dot * theta_dot)
        return math.sqrt(2.0 * ke) if ke > 0.0 else math.nan

    def _check_reset_noise(self, speed_bound: float) -> None:
        """ValueError unless every start of the reset distribution is a liftoff inside the
        box: 0 < θ < π and a real l̇ > 0 below the bound (the slowest l̇ is at the highest
        hub, sin θ largest, with the fastest spin; the fastest at the lowest, slowest)."""
        n = self.reset_noise
        th, _, w = self._t
        lo, hi = th * (1.0 - n), th * (1.0 + n)
        ok = 0.0 < lo and hi < math.pi
        if ok:
            sin_max = 1.0 if lo <= 0.5 * math.pi <= hi else max(math.sin(lo), math.sin(hi))
            sin_min = min(math.sin(lo), math.sin(hi))
            p = self.model.params
            J = p.l0 * p.l0 + p.r_g * p.r_g
            e = self.target_energy / p.m
            slow = e - p.g * p.l0 * sin_max - 0.5 * J * (w * (1.0 + n)) ** 2
            fast = e - p.g * p.l0 * sin_min - 0.5 * J * (w * (1.0 - n)) ** 2
            ok = slow > 0.0 and math.sqrt(2.0 * fast) < speed_bound
        if not ok:
            raise ValueError(f"reset_noise = {n!r} is too large: the starts on the target's "
                             f"energy level ({self.target_energy:.6g} J) need 0 < theta < pi "
                             f"and a real l_dot in (0, {speed_bound:g}) m/s")

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        n = self.reset_noise
        u = rng.uniform(-n, n, size=2)
        th = self._t[0] * (1.0 + u[0])
        w = self._t[2] * (1.0 + u[1])
        return np.array([th, self._l_dot_on_level(th, w), w])

    def _state_rule(self, state: np.ndarray) -> str | None:
        th, ld, _ = state.tolist()
        if not (0.0 < th < math.pi and ld > 0.0):
            return ("a liftoff needs 0 < theta < pi rad (the hub above the ground) and "
                    "l_dot > 0 m/s (the spoke extending)")
        return None

    def _reward(self, x, u, exp):
        t, s = self._t, self._s
        e0 = (x[0] - t[0]) / s[0]
        e1 = (x[1] - t[1]) / s[1]
        e2 = (x[2] - t[2]) / s[2]
        return exp(-0.5 * (e0 * e0 + e1 * e1 + e2 * e2))

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Pose:
        """The runner at the liftoff: the foot of the spoke that lifts off at the origin,
        the hub at (−l0 cos θ, l0 sin θ), every spoke at θ − 2π j/d."""
        th = float(state[0])
        p = self.model.params
        hub = (-p.l0 * math.cos(th), p.l0 * math.sin(th))
        spokes = tuple(th - p.spacing * j for j in range(1, p.d))
        return Pose(mass=hub, leg_top=hub, foot=(0.0, 0.0), body_angle=th,
                    body_radius=p.r_g, spokes=spokes)
