"""StrideEnv: a Gymnasium env over any :class:`slip_envs.models.base.Model`.

One ``step`` is one stride. The observation is the model's Poincaré-section state
(float32, inside a finite Box), the action is the model's action (float32 Box; an
out-of-range action is clipped, as Gymnasium's Pendulum does, and
``info["action_clipped"]`` says so; NaN or inf raises ``ValueError``). A failed
stride terminates the episode and ``info["failure"]`` names it. A state that leaves
the observation Box also terminates, with ``failure == "out_of_bounds"``.

``info`` after each step: t_stance [s], t_flight [s], duty_factor, stride_length [m],
energy [J], failure (None or a name), ground (absolute height of the last stance's
ground [m]), action_clipped. Stride facts that a failure left unknown are None.

Subclasses supply the starting state, the reward, the next ground height and any
extra termination rule.
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from slip_envs.models.base import Model, Stride

OUT_OF_BOUNDS = "out_of_bounds"  #: env-level failure: the state left the observation Box


def params_from(value: Any, cls: type, default: Any = None) -> Any:
    """An env's ``params`` keyword: a params dataclass, a dict of its fields, or None
    (``default`` if given, else ``cls()``). Anything else is a ValueError."""
    if value is None:
        return cls() if default is None else default
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls(**value)
        except TypeError as exc:
            allowed = ", ".join(cls.__dataclass_fields__)
            raise ValueError(f"params: {exc}; allowed fields: {allowed}") from None
    raise ValueError(f"params must be a {cls.__name__}, a dict of its fields, or None; "
                     f"got {type(value).__name__}")


def real_option(name: str, value: Any, low: float = 0.0, strict: bool = False,
                high: float = math.inf) -> float:
    """A real keyword option in [low, high) (or (low, high) if ``strict``), as a float."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not (math.isfinite(v) and (v > low if strict else v >= low) and v < high):
        rel = ">" if strict else ">="
        bound = "" if high == math.inf else f" and < {high:g}"
        raise ValueError(f"{name} must be finite, {rel} {low:g}{bound}, got {value!r}")
    return v


def range_option(name: str, value: Any, low: float = -math.inf,
                 high: float = math.inf) -> np.ndarray:
    """A (low, high) keyword option with low_bound < low < high < high_bound."""
    r = np.asarray(value, dtype=np.float64)
    if r.shape != (2,) or not np.isfinite(r).all() or not (low < r[0] < r[1] < high):
        raise ValueError(f"{name} must be (low, high) with {low:g} < low < high < {high:g}, "
                         f"got {value!r}")
    return r


def reject_unknown_options(env_cls: type, unknown: dict[str, Any]) -> None:
    """ValueError naming keyword options an env does not have, and the ones it has."""
    if unknown:
        import inspect

        allowed = [n for n in inspect.signature(env_cls.__init__).parameters
                   if n not in ("self", "unknown")]
        raise ValueError(f"{env_cls.__name__} got unknown option(s) {sorted(unknown)}; "
                         f"allowed: {', '.join(allowed)}")


def _known(value: float) -> float | None:
    """A stride fact as a Python float, or None where the stride failed before it was known
    (None rather than NaN keeps infos comparable, e.g. by Gymnasium's checker)."""
    v = float(value)
    return None if math.isnan(v) else v


class StrideEnv(gym.Env):
    """Base class; see the module docstring. Not registered itself."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, model: Model, action_low: np.ndarray, action_high: np.ndarray,
                 obs_low: np.ndarray, obs_high: np.ndarray,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.model = model
        self.render_mode = render_mode
        self.action_space = spaces.Box(np.asarray(action_low, np.float32),
                                       np.asarray(action_high, np.float32), dtype=np.float32)
        self.observation_space = spaces.Box(np.asarray(obs_low, np.float32),
                                            np.asarray(obs_high, np.float32), dtype=np.float32)
        # bounds as Python lists: per-element Python arithmetic beats numpy ufuncs on
        # vectors this short, and env steps are on the RL hot path
        self._a_shape = self.action_space.shape
        self._a_bounds = list(zip(self.action_space.low.astype(np.float64).tolist(),
                                  self.action_space.high.astype(np.float64).tolist()))
        self._o_bounds = list(zip(self.observation_space.low.astype(np.float64).tolist(),
                                  self.observation_space.high.astype(np.float64).tolist()))
        self.state: np.ndarray = np.zeros(len(model.state_names))
        self.ground: float = 0.0  # absolute height of the last stance's ground [m]
        self.last_stride: Stride | None = None
        self.last_action: np.ndarray | None = None

    # ---- hooks for subclasses --------------------------------------------------
    def _initial_state(self, options: dict[str, Any] | None) -> np.ndarray:
        raise NotImplementedError

    def _reward(self, state: np.ndarray, action: np.ndarray, stride: Stride) -> float:
        raise NotImplementedError

    def _next_ground(self) -> float:
        """Absolute height [m] of the next stance's ground. Flat by default."""
        return 0.0

    def _extra_failure(self, state: np.ndarray) -> str | None:
        """An env-level termination rule on a valid new state (None: keep going)."""
        return None

    def _stride_info(self, stride: Stride) -> dict[str, Any]:
        return {}

    # ---- gymnasium API ---------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.state = np.asarray(self._initial_state(options), dtype=np.float64)
        self.ground = 0.0
        self.last_stride = None
        self.last_action = None
        return self._obs(), {"state": self.state.copy(), "ground": 0.0}

    def _obs(self) -> np.ndarray:
        return np.array([lo if v < lo else hi if v > hi else v
                         for v, (lo, hi) in zip(self.state.tolist(), self._o_bounds)],
                        dtype=np.float32)

    def _check_action(self, action: Any) -> tuple[np.ndarray, bool]:
        a = action if type(action) is np.ndarray else np.asarray(action, dtype=np.float64)
        if a.shape != self._a_shape:
            if a.size != len(self._a_bounds):
                raise ValueError(
                    f"action must have shape {self._a_shape} "
                    f"({', '.join(self.model.action_names)}), got shape {np.shape(action)}"
                )
            a = a.reshape(self._a_shape)
        values = a.tolist()
        clipped = False
        out = []
        for v, (lo, hi) in zip(values, self._a_bounds):
            if not math.isfinite(v):
                raise ValueError(f"action must be finite, got {values}")
            if v < lo:
                v, clipped = lo, True
            elif v > hi:
                v, clipped = hi, True
            out.append(v)
        return np.array(out), clipped

    def step(self, action: Any):
        a, was_clipped = self._check_action(action)
        next_ground = self._next_ground()
        rel_ground = next_ground - self.ground
        stride = self.model.stride(self.state, a, ground=rel_ground,
                                   record=self.render_mode == "rgb_array")
        self.last_stride = stride
        self.last_action = a
        failure = stride.failure
        if failure is None:
            new_state = stride.state
            if any(v < lo or v > hi for v, (lo, hi) in zip(new_state.tolist(), self._o_bounds)):
                failure = OUT_OF_BOUNDS
            else:
                failure = self._extra_failure(new_state)
            self.state = new_state
            self.ground = next_ground
        terminated = failure is not None
        reward = 0.0 if stride.failure is not None else float(self._reward(self.state, a, stride))
        info = {
            "t_stance": _known(stride.t_stance),
            "t_flight": _known(stride.t_flight),
            "duty_factor": _known(stride.duty_factor),
            "stride_length": _known(stride.info.get("stride_length", math.nan)),
            "energy": _known(stride.info.get("energy", math.nan)),
            "failure": failure,
            "ground": float(self.ground),
            "action_clipped": was_clipped,
        }
        info.update(self._stride_info(stride))
        return self._obs(), reward, bool(terminated), False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from slip_envs.render import render_stride

        return render_stride(self.last_stride, self.last_action, self.model, self.ground)
