"""StrideEnv: a Gymnasium env over any :class:`slip_envs.models.base.Model`.

One ``step`` is one stride. The observation is the model's Poincaré-section state
(float32, inside a finite Box), the action is the model's action (float32 Box; an
out-of-range action is clipped, as Gymnasium's Pendulum does, and
``info["action_clipped"]`` says so). A failed stride terminates the episode and
``info["failure"]`` names it. A state that leaves the observation Box also terminates,
with ``failure == "out_of_bounds"``.

This module is the one home of the rules every env shares:

- **inputs**: actions must be real numbers of the action's shape (bools, strings,
  complex, object arrays, None, NaN and inf are a ValueError naming the value and its
  type; :func:`slip_envs.models.base.real_array`); ``reset(options=...)`` takes None or
  a dict whose only key is ``"state"``, a section state inside the observation Box that
  obeys the env's physical rule (:meth:`StrideEnv._state_rule`);
- **terrain**: each stance's ground height is drawn independently from
  U(-roughness, roughness) [m] around the nominal level 0 with the env's own RNG
  (:meth:`StrideEnv._next_ground`), never a random walk;
- **info** after each step, the same keys on every step, success or failure:
  t_stance [s], t_flight [s], duty_factor, period [s] (t_stance + t_flight),
  stride_length [m], energy [J] (absolute: heights from the nominal ground level 0, see
  :meth:`StrideEnv._absolute_energy`), failure (None or a name), ground (absolute height
  of the last stance's ground [m]), action_clipped, plus the env's
  :attr:`StrideEnv.STRIDE_INFO` keys, :attr:`StrideEnv.STATE_INFO` keys and "kick" for
  envs with a kick. Stride facts that a failure left unknown are None (not NaN);
- **reset info**: ``{"state": the float64 section state, "ground": 0.0}``;
- **rendering**: ``render_mode="rgb_array"`` returns frames, ``render_mode="human"``
  shows them in a non-blocking matplotlib window (:mod:`slip_envs.render`). Right after
  ``reset`` the frame shows the runner at its section state with the leg at
  :meth:`StrideEnv.nominal_action`; after a stride, the recorded stride; after a stride
  that failed before anything was recorded, the section state it started from and the
  failure's name.

Subclasses supply, as documented hooks: :meth:`~StrideEnv.nominal_state`,
:meth:`~StrideEnv._initial_state` (the reset distribution), :meth:`~StrideEnv._reward`,
:meth:`~StrideEnv._pose` (for drawing), and optionally
:meth:`~StrideEnv.nominal_action`, :meth:`~StrideEnv._state_rule`,
:meth:`~StrideEnv._extra_failure` and the info declarations. The hooks that the vector
env (:mod:`slip_envs.envs.vector`) also calls on (N,) columns are written once for
both: see :meth:`~StrideEnv._reward`.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces
from numba import njit

from slip_envs.models.base import Model, Stride, real_array, real_scalar

OUT_OF_BOUNDS = "out_of_bounds"  #: env-level failure: the state left the observation Box
RESET_OPTION_KEYS = ("state",)  #: the keys ``reset(options=...)`` accepts
RENDER_MODES = ["rgb_array", "human"]  #: what every StrideEnv can render
#: action dtypes taken by the fast path of ``step`` without conversion
_FAST_ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))

#: an elementwise exponential: math.exp for Python floats, :func:`exp_each` for arrays
Exp = Callable[[Any], Any]


@njit(cache=True)
def _exp_into(values: np.ndarray, out: np.ndarray) -> None:
    for i in range(values.shape[0]):
        out[i] = math.exp(values[i])


@njit(cache=True)
def _sin_into(values: np.ndarray, out: np.ndarray) -> None:
    for i in range(values.shape[0]):
        out[i] = math.sin(values[i])


#: numba's math.exp and math.sin call the C library's exp and sin, as CPython's math module
#: does, so the compiled loops give math's results bit for bit; with Intel SVML numba may
#: vectorize them with SVML's own functions instead, so then the plain map is used
_COMPILED_ELEMENTWISE = not numba.config.USING_SVML


def _each(kernel: Callable, fn: Callable[[float], float], values: Any) -> np.ndarray:
    v = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if not _COMPILED_ELEMENTWISE:
        return np.fromiter(map(fn, v.tolist()), dtype=np.float64, count=v.size)
    out = np.empty_like(v)
    kernel(v, out)
    return out


def exp_each(values: np.ndarray) -> np.ndarray:
    """``math.exp`` of each element of a 1-D float array, bit for bit (one compiled loop,
    a few ns per element; an overflow gives inf where ``math.exp`` would raise).

    The vector env uses it in :meth:`StrideEnv._reward` so that its rewards are
    bit-identical to the single env's (``math.exp`` and ``np.exp`` differ in the last
    bit for a few percent of the arguments).
    """
    return _each(_exp_into, math.exp, values)


def sin_each(values: np.ndarray) -> np.ndarray:
    """``math.sin`` of each element of a 1-D float array, bit for bit (as
    :func:`exp_each`; inf gives NaN where ``math.sin`` would raise)."""
    return _each(_sin_into, math.sin, values)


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
    """A real keyword option in [low, high) (or (low, high) if ``strict``), as a float.
    Bools, strings, None and complex numbers are a ValueError, as NaN and inf are."""
    v = real_scalar(value, name)
    if not ((v > low if strict else v >= low) and v < high):
        rel = ">" if strict else ">="
        bound = "" if high == math.inf else f" and < {high:g}"
        raise ValueError(f"{name} must be finite, {rel} {low:g}{bound}, got {value!r}")
    return v


def range_option(name: str, value: Any, low: float = -math.inf,
                 high: float = math.inf) -> np.ndarray:
    """A (low, high) keyword option with low_bound < low < high < high_bound."""
    try:
        r = real_array(value, name, (2,))
    except ValueError:
        r = None
    if r is None or not (low < r[0] < r[1] < high):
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
    """Base class; see the module docstring. Not registered itself.

    Class attributes a subclass may set (each also read by the vector env):

    - ``STRIDE_INFO``: keys of ``Stride.info`` (and of ``StrideBatch.info``) reported in
      the step info as floats (None on a failed stride), e.g. SLIPPER's "hip_work".
    - ``STATE_INFO``: (info key, state index) pairs copied from the env's state after
      the step (the unchanged state on a failure), e.g. the hopper's "theta".
    - ``KICK_INDEX``: the state coordinate to which a random kick N(0, kick_std) is added
      at the start of each stride, after the action is chosen (the hopper's pitch rate);
      then ``info["kick"]`` is reported on every step. None: the env has no kick.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 2}

    STRIDE_INFO: tuple[str, ...] = ()
    STATE_INFO: tuple[tuple[str, int], ...] = ()
    KICK_INDEX: int | None = None

    def __init__(self, model: Model, action_low: np.ndarray, action_high: np.ndarray,
                 obs_low: np.ndarray, obs_high: np.ndarray, *, weight: float,
                 render_mode: str | None = None, roughness: float = 0.0,
                 kick_std: float = 0.0) -> None:
        """``weight``: the runner's total weight M g [N], which moves the model's energy
        (heights from the new stance's ground) to the nominal ground level 0.
        ``roughness`` [m]: half-width of the uniform ground-height draw (0: flat).
        ``kick_std`` [state units]: std of the kick on ``KICK_INDEX`` (0: none)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.model = model
        self.render_mode = render_mode
        self.roughness = real_option("roughness", roughness)
        self.kick_std = real_option("kick_std", kick_std)
        if self.kick_std > 0.0 and self.KICK_INDEX is None:
            raise ValueError(f"{type(self).__name__} has no kick; kick_std must be 0")
        self._weight = float(weight)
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
        self._record = render_mode is not None
        self.state: np.ndarray = np.zeros(len(model.state_names))
        self.ground: float = 0.0  # absolute height of the last stance's ground [m]
        self.last_stride: Stride | None = None
        self.last_action: np.ndarray | None = None
        self._start_state: np.ndarray = self.state  # where the last stride began
        self._window = None  # the human-mode window, opened on the first frame

    # ---- hooks for subclasses --------------------------------------------------
    def nominal_state(self) -> np.ndarray:
        """The section state the env is designed around (float64, a fresh copy): the
        noise-free centre of the reset distribution; each env's docstring says what it
        is (e.g. SLIP-v0's target apex)."""
        raise NotImplementedError

    def nominal_action(self) -> np.ndarray:
        """The action of the env's reference gait where the env knows it; by default the
        middle of the action box. Rendering draws the leg at it right after ``reset``."""
        return 0.5 * (self.action_space.low.astype(np.float64)
                      + self.action_space.high.astype(np.float64))

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """A random starting section state drawn with ``rng`` (the env's ``np_random``;
        the vector env passes each sub-env's own)."""
        raise NotImplementedError

    def _state_rule(self, state: np.ndarray) -> str | None:
        """Why a section state inside the observation box is physically impossible (a
        sentence naming the rule), or None if it is possible. Default: no rule."""
        return None

    def _reward(self, x: Sequence[Any], u: Sequence[Any], exp: Exp) -> Any:
        """The reward of a completed stride that reached state ``x`` with action ``u``.

        ``x[i]`` is state coordinate i and ``u[j]`` action coordinate j: Python floats in
        the single env, (N,) float64 columns in the vector env, which calls the same
        code; ``exp`` is the matching elementwise exponential. Use only arithmetic that
        means the same for both (``+ - * /``, ``abs``, ``exp``).
        """
        raise NotImplementedError

    def _extra_failure(self, x: Sequence[Any]) -> tuple[str, Any] | None:
        """An env-level termination rule on a valid new state: ``(name, flag)`` with
        ``flag`` True (a bool for floats, a bool array for (N,) columns; see
        :meth:`_reward` for ``x``) where the rule ends the episode, or None if the env
        has no such rule."""
        return None

    def _pose(self, state: np.ndarray, action: np.ndarray) -> Any:
        """The runner drawn at section state ``state`` with the leg at ``action``: a
        :class:`slip_envs.render.Pose`."""
        raise NotImplementedError

    # ---- shared rules ------------------------------------------------------------
    def _next_ground(self, rng: Any) -> Any:
        """Absolute height [m] of the next stance's ground: U(-roughness, roughness),
        independent per stance, drawn with ``rng``; exactly 0 (no draw) on flat ground.

        ``rng`` is the env's ``np_random`` (a float back), or in the vector env the
        draws of many sub-envs at once (:class:`slip_envs.envs.vector.SubEnvDraws`, an
        (R,) array back, each row drawn from its own sub-env's generator as here)."""
        if self.roughness == 0.0:
            return 0.0
        return rng.uniform(-self.roughness, self.roughness)

    def _kick(self, rng: Any) -> Any:
        """The kick added to state coordinate ``KICK_INDEX`` at the start of a stride:
        N(0, kick_std) drawn with ``rng`` (as :meth:`_next_ground`)."""
        return rng.normal(0.0, self.kick_std)

    def _absolute_energy(self, model_energy: Any, ground: Any) -> Any:
        """The model's energy [J] (heights from the new stance's ground, at absolute
        height ``ground`` [m]) with heights from the nominal ground level 0 instead:
        E + M g ground. Floats or arrays."""
        return model_energy + self._weight * ground

    def check_state(self, value: Any, what: str = "options['state']") -> np.ndarray:
        """``value`` as a float64 section state, or a ValueError that says what is allowed:
        real numbers of the state's shape, inside the observation box, obeying the env's
        physical rule (:meth:`_state_rule`)."""
        names = self.model.state_names
        s = real_array(value, what, (len(names),), names)
        for name, v, (lo, hi) in zip(names, s.tolist(), self._o_bounds):
            if not lo <= v <= hi:
                box = ", ".join(f"{n} in [{a:g}, {b:g}]" for n, (a, b) in
                                zip(names, self._o_bounds))
                raise ValueError(f"{what}: {name} = {v!r} is outside the observation box; "
                                 f"allowed: {box}")
        rule = self._state_rule(s)
        if rule is not None:
            raise ValueError(f"{what} = {s.tolist()} is not a physical state: {rule}")
        return s.copy()

    def parse_reset_options(self, options: Any) -> np.ndarray | None:
        """The starting state ``reset(options=...)`` asks for, or None for a random start.

        ``options`` is None or a dict whose only allowed key is ``"state"``
        (:meth:`check_state`); anything else is a ValueError listing what is allowed.
        """
        if options is None:
            return None
        names = ", ".join(self.model.state_names)
        if not isinstance(options, dict):
            raise ValueError(f"options must be None or a dict with the optional key 'state' "
                             f"(a section state ({names})), got {options!r} "
                             f"({type(options).__name__})")
        unknown = [k for k in options if k not in RESET_OPTION_KEYS]
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown!r}; allowed: 'state' "
                             f"(a section state ({names}))")
        if "state" not in options:
            return None
        return self.check_state(options["state"])

    def _check_action(self, action: Any) -> tuple[np.ndarray, list[float], bool]:
        """(clipped float64 action, the same as a list, whether it was clipped)."""
        if (type(action) is np.ndarray and action.dtype in _FAST_ACTION_DTYPES
                and action.shape == self._a_shape):
            values = action.tolist()  # fast path: the common case, no conversion
        else:
            values = real_array(action, "action", self._a_shape,
                                self.model.action_names).tolist()
        clipped = False
        out = []
        for v, (lo, hi) in zip(values, self._a_bounds):
            if not math.isfinite(v):
                raise ValueError(f"action ({', '.join(self.model.action_names)}) must be "
                                 f"finite, got {values}")
            if v < lo:
                v, clipped = lo, True
            elif v > hi:
                v, clipped = hi, True
            out.append(v)
        return np.array(out), out, clipped

    # ---- gymnasium API ---------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        state = self.parse_reset_options(options)  # bad options change nothing, not the RNG
        super().reset(seed=seed)
        if state is None:
            state = np.asarray(self._initial_state(self.np_random), dtype=np.float64)
        self.state = state
        self.ground = 0.0
        self.last_stride = None
        self.last_action = None
        self._start_state = state
        obs, info = self._obs(), {"state": self.state.copy(), "ground": 0.0}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _obs(self) -> np.ndarray:
        return np.array([lo if v < lo else hi if v > hi else v
                         for v, (lo, hi) in zip(self.state.tolist(), self._o_bounds)],
                        dtype=np.float32)

    def step(self, action: Any):
        a, u, was_clipped = self._check_action(action)
        kick = 0.0
        if self.kick_std > 0.0:
            kick = float(self._kick(self.np_random))
            self.state = self.state.copy()
            self.state[self.KICK_INDEX] += kick
        next_ground = self._next_ground(self.np_random) if self.roughness > 0.0 else 0.0
        start = self.state
        stride = self.model.stride(start, a, ground=next_ground - self.ground,
                                   record=self._record)
        self.last_stride = stride
        self.last_action = a
        self._start_state = start
        failure = stride.failure
        ok = failure is None
        reward = 0.0
        if ok:
            new_state = stride.state
            x = new_state.tolist()
            if any(v < lo or v > hi for v, (lo, hi) in zip(x, self._o_bounds)):
                failure = OUT_OF_BOUNDS
            else:
                rule = self._extra_failure(x)
                if rule is not None and rule[1]:
                    failure = rule[0]
            reward = float(self._reward(x, u, math.exp))
            self.state = new_state
            self.ground = next_ground
        info = {
            "t_stance": _known(stride.t_stance),
            "t_flight": _known(stride.t_flight),
            "duty_factor": _known(stride.duty_factor),
            "period": _known(stride.period),
            "stride_length": _known(stride.info["stride_length"]) if ok else None,
            "energy": (float(self._absolute_energy(stride.info["energy"], self.ground))
                       if ok else None),
            "failure": failure,
            "ground": float(self.ground),
            "action_clipped": was_clipped,
        }
        for key in self.STRIDE_INFO:
            info[key] = _known(stride.info[key]) if ok else None
        if self.STATE_INFO:
            x_now = self.state.tolist()
            for key, i in self.STATE_INFO:
                info[key] = x_now[i]
        if self.KICK_INDEX is not None:
            info["kick"] = kick
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, failure is not None, False, info

    # ---- rendering ---------------------------------------------------------------
    def render(self):
        """An (H, W, 3) uint8 frame (``rgb_array``), a window update (``human``, returns
        None), or None without a render mode. See the module docstring for what is drawn."""
        if self.render_mode is None:
            return None
        from slip_envs.render import HumanWindow, render_scene

        if self.last_stride is None:
            action = self.nominal_action()
        else:
            action = self.last_action
        frame = render_scene(self._pose(self._start_state, action), self.last_stride,
                             action, self.model)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow(type(self).__name__)
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        super().close()
