"""The disturbance of every env: its keyword, its "rough" level, and a wrapper that sets it.

Each env has one scalar disturbance, an env keyword of the same name as the env
attribute that the env reads at every stride:

* ``slip_envs/SLIP-v0``: ``roughness`` r [m], every stance's ground height is drawn from
  U(−r, r) around the nominal level 0. Rough level 0.05 m, about 60 % of the default
  gait's flight clearance (apex hip height 1 m − touchdown hip height l0 sin β* ≈ 0.917 m).
* ``slip_envs/SLIPPER-v0``: ``roughness`` r [m], the same rule; rough level 0.03 m (about
  60 % of that gait's 5.3 cm clearance).
* ``slip_envs/Hopper-v0``: ``kick_std`` σ [rad/s], a random pitch-rate kick N(0, σ²) added
  at the start of every stride after the action is chosen (the impulse hopper has no
  terrain: its vertical motion is open loop). Rough level 0.3 rad/s.
* ``slip_envs/FlywheelSLIP-v0``: ``roughness`` r [m], SLIP's rule; rough level 0.05 m (about
  60 % of the default gait's 8.3 cm flight clearance). Baselines, survival of 20 episodes:
  fixed_angle, lqr, deadbeat 100 % up to 0.03 m; at 0.05 m 80 %, 100 %, 60 %; none at 0.08 m.
* ``slip_envs/SpokedRunner-v0``: ``roughness`` r [m]; rough level 0.03 m, about the hub's rise
  in the default gait's flight (g t_flight²/8 = 3.3 cm: a ground that much higher or lower
  meets the landing spoke a whole flight-rise earlier or later). Baselines, survival of
  20 episodes: fixed_kappa, lqr, deadbeat 100 % up to 0.02 m; at 0.03 m 35 %, 100 %, 40 %;
  lqr 65 % at 0.05 m; none at 0.07 m. (Measured before a tip under a higher next ground
  at liftoff counted as ``double_support``; with that rule, 30 episodes at 0.03 m give
  13 %, 100 %, 0 %.)

The rough levels were fixed from the analytic baselines alone, before any learned policy
was trained. A *level* is the keyword's value; robustness curves run over
``ROUGH_MULTIPLES`` × the rough level (0 to 2×).

:class:`DisturbanceControl` wraps an env so that training code can change its level
between episodes (``VecEnv.env_method("set_disturbance", level)``, which SB3 forwards
through the wrapper chain): the curriculum of :mod:`slip_envs.agents.rl` uses it.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from slip_envs.models.base import real_scalar

SLIP_ID = "slip_envs/SLIP-v0"
HOPPER_ID = "slip_envs/Hopper-v0"
SLIPPER_ID = "slip_envs/SLIPPER-v0"
FLYWHEEL_ID = "slip_envs/FlywheelSLIP-v0"
SPOKED_ID = "slip_envs/SpokedRunner-v0"


@dataclass(frozen=True)
class Disturbance:
    """One env's disturbance.

    Attributes:
        keyword: the env keyword and attribute (``roughness`` or ``kick_std``).
        rough: the level the evaluation calls "rough" [unit].
        unit: its unit, for axis labels.
        label: a short description for axis labels and reports.
    """

    keyword: str
    rough: float
    unit: str
    label: str

    @property
    def axis_label(self) -> str:
        return f"{self.label} [{self.unit}]"


DISTURBANCES: dict[str, Disturbance] = {
    SLIP_ID: Disturbance("roughness", 0.05, "m", "ground roughness r (stance ground ~ U(−r, r))"),
    HOPPER_ID: Disturbance("kick_std", 0.3, "rad/s", "pitch-rate kick std σ (every stride)"),
    SLIPPER_ID: Disturbance("roughness", 0.03, "m", "ground roughness r (stance ground ~ U(−r, r))"),
    FLYWHEEL_ID: Disturbance("roughness", 0.05, "m",
                             "ground roughness r (stance ground ~ U(−r, r))"),
    SPOKED_ID: Disturbance("roughness", 0.03, "m",
                           "ground roughness r (stance ground ~ U(−r, r))"),
}

#: robustness-curve levels as multiples of the rough level [dimensionless]: 9 levels, 0 to 2×
ROUGH_MULTIPLES: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)


def disturbance(env_id: str) -> Disturbance:
    """The :class:`Disturbance` of ``env_id``; ValueError for an unknown id."""
    if env_id not in DISTURBANCES:
        raise ValueError(f"no disturbance known for env id {env_id!r}; known: {sorted(DISTURBANCES)}")
    return DISTURBANCES[env_id]


def rough_kwargs(env_id: str, multiple: float = 1.0) -> dict[str, float]:
    """The env keyword of ``multiple`` × the rough level, e.g. ``{"roughness": 0.05}``."""
    d = disturbance(env_id)
    return {d.keyword: float(multiple) * d.rough}


def levels(env_id: str, multiples: tuple[float, ...] = ROUGH_MULTIPLES) -> np.ndarray:
    """The disturbance levels [unit] of a robustness curve: ``multiples`` × rough."""
    return np.asarray(multiples, dtype=np.float64) * disturbance(env_id).rough


#: the named training conditions and their level as a multiple of the rough level
#: (None: the curriculum's changes during training)
_CONDITION_MULTIPLES: dict[str, float | None] = {"nominal": 0.0, "disturbed": 1.0,
                                                 "curriculum": None}
#: the training conditions of ``train.py`` and :func:`slip_envs.agents.rl.train`, besides
#: ``disturbed<m>x``
CONDITIONS: tuple[str, ...] = tuple(_CONDITION_MULTIPLES)
_DISTURBED_AT = re.compile(r"disturbed(\d+(?:\.\d+)?)x")


def condition_multiple(condition: Any) -> float | None:
    """The disturbance level of a training condition as a multiple of the rough level:
    0 for "nominal", 1 for "disturbed", m for "disturbed<m>x" (e.g. "disturbed1.5x":
    every training episode at 1.5× the rough level; m > 0), None for "curriculum" (its
    level changes during training). ValueError for anything else."""
    if condition in _CONDITION_MULTIPLES:
        return _CONDITION_MULTIPLES[condition]
    m = _DISTURBED_AT.fullmatch(condition) if isinstance(condition, str) else None
    if m is None or not 0.0 < float(m.group(1)) < math.inf:
        raise ValueError(f"unknown training condition {condition!r}; choose from "
                         f"{list(CONDITIONS)} or disturbed<m>x (m > 0 times the rough level, "
                         f"e.g. disturbed1.5x)")
    return float(m.group(1))


def _level(value: Any, what: str) -> float:
    v = real_scalar(value, what)
    if v < 0.0:
        raise ValueError(f"{what} must be >= 0, got {v!r}")
    return v


class DisturbanceControl(gym.Wrapper):
    """Lets the disturbance level of the wrapped env change between episodes.

    ``set_disturbance(level)`` assigns ``level`` [the disturbance's unit] to the env's
    attribute ``keyword`` (``roughness`` or ``kick_std``), which the env reads at every
    stride; it applies from the next stride on. ``set_disturbance_range(low, high, share)``
    instead draws a new level at every reset (0 with probability ``share``, else from
    U(low, high)), from the wrapper's own
    generator (seeded by the first ``reset(seed=...)``, so the env's own random stream is
    untouched). ``disturbance_level`` reads the current level.
    """

    def __init__(self, env: gym.Env, keyword: str) -> None:
        super().__init__(env)
        if keyword not in ("roughness", "kick_std"):
            raise ValueError(f"keyword must be 'roughness' or 'kick_std', got {keyword!r}")
        self.keyword = keyword
        self._range: tuple[float, float, float] | None = None
        self._rng: np.random.Generator | None = None

    @property
    def disturbance_level(self) -> float:
        return float(getattr(self.env.unwrapped, self.keyword))

    def set_disturbance(self, level: Any) -> None:
        """Hold the level at ``level`` [unit] from the next stride on."""
        v = _level(level, f"disturbance level ({self.keyword})")
        self._range = None
        setattr(self.env.unwrapped, self.keyword, v)

    def set_disturbance_range(self, low: Any, high: Any, nominal_share: Any = 0.0) -> None:
        """Draw the level of every following episode: 0 with probability
        ``nominal_share``, else from U(low, high) [unit]."""
        lo = _level(low, f"disturbance range low ({self.keyword})")
        hi = _level(high, f"disturbance range high ({self.keyword})")
        if hi < lo:
            raise ValueError(f"disturbance range needs low <= high, got ({lo!r}, {hi!r})")
        share = real_scalar(nominal_share, "nominal_share")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"nominal_share must be in [0, 1], got {share!r}")
        self._range = (lo, hi, share)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        if self._range is not None:
            lo, hi, share = self._range
            u, level = self._rng.random(), self._rng.uniform(lo, hi)
            setattr(self.env.unwrapped, self.keyword, 0.0 if u < share else float(level))
        return self.env.reset(seed=seed, options=options)
