"""The native vector env (:mod:`slip_envs.envs.vector`) as a Stable-Baselines3 ``VecEnv``.

SB3 does not take Gymnasium ``VectorEnv`` objects; :class:`NativeVecEnv` wraps one with
SB3's conventions, so that ``PPO("MlpPolicy", NativeVecEnv("slip_envs/SLIP-v0", 64))``
trains on N sub-envs stepped in one batched stride call:

- ``step`` returns (obs (N, n) float32, rewards (N,) float32, dones (N,) bool, infos: a
  list of N dicts) and resets a finished sub-env at once: its row of ``obs`` is the new
  episode's first observation, its info holds ``terminal_observation`` (the last
  observation of the finished episode) and the finished step's info; every info has
  ``TimeLimit.truncated`` (truncated and not terminated). This is Gymnasium's
  ``SAME_STEP`` autoreset, which the wrapped vector env runs in.
- infos are the single env's (None where a stride fact is unknown), as SB3's
  ``DummyVecEnv`` of ``gym.make`` envs would return them; ``reset_infos`` likewise.
- ``seed(s)`` seeds sub-env i with s + i at the next ``reset()``, as every SB3 VecEnv.
- attributes and methods (``get_attr``, ``env_method``, ``set_attr``) reach the one
  single-env instance holding the configuration that all sub-envs share
  (``StrideVectorEnv.env``); ``set_attr`` therefore applies to all sub-envs or none.
- ``get_images`` / ``render`` give sub-env 0's frame only.

Two options give what per-env gym wrappers give a ``DummyVecEnv`` (the trainer's recipe,
:func:`slip_envs.agents.rl.make_vec_env` with ``vec_env="native"``), applied to the whole
(N, m) batch:

- ``rescale_action=(min_action, max_action)``: the agent's action box becomes
  [min_action, max_action] per component, mapped affinely onto the env's box by the very
  map of gymnasium's ``RescaleAction`` (``gymnasium.wrappers.utils.rescale_box``), so
  the env receives the same numbers as through that wrapper;
- ``disturbance="roughness"`` or ``"kick_std"``: each sub-env's level of that
  disturbance under the rules of :class:`~slip_envs.agents.disturbance.DisturbanceControl`
  (``env_method("set_disturbance", level)``, ``env_method("set_disturbance_range", low,
  high, share)`` drawing a level at every reset of each sub-env from that sub-env's own
  generator, seeded by its first seeded reset; ``get_attr("disturbance_level")`` and
  ``get_attr(keyword)`` per sub-env), through the vector env's per-sub-env levels
  (:meth:`StrideVectorEnv.set_levels`).

Wrap it in SB3's ``VecMonitor`` for episode statistics. Importable only with the
``[train]`` extra (stable-baselines3).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from slip_envs._extras import require

require("train", "stable_baselines3", what="slip_envs.agents.sb3_vector")

import gymnasium as gym  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from gymnasium.wrappers.utils import rescale_box  # noqa: E402
from stable_baselines3.common.vec_env.base_vec_env import (  # noqa: E402
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from slip_envs.envs.vector import LEVEL_KEYWORDS, StrideVectorEnv  # noqa: E402
from slip_envs.models.base import real_scalar  # noqa: E402

#: the info keys of the vector layout that describe the autoreset, not a sub-env's step
_AUTORESET_KEYS = ("final_obs", "final_info")


def _column(values: Any) -> list[Any]:
    """One info key's values, one per sub-env, as the single env reports them: Python
    scalars (NaN -> None: the vector layout's NaN marks a value the single env reports as
    None), arrays copied."""
    if isinstance(values, np.ndarray) and values.dtype != object:
        if values.ndim == 1:
            col = values.tolist()
            if values.dtype.kind == "f":
                return [None if v != v else v for v in col]  # v != v: NaN
            return col
        return [row.copy() for row in values]
    return [v.copy() if isinstance(v, np.ndarray) else v for v in values]


def _rows(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info layout -> n single-env info dicts (NaN -> None).

    Column-wise: a key every sub-env reports goes into all n dicts in one ``zip`` (the
    per-step cost is then a few µs per key, not per key and sub-env); a key only some
    report (its ``_key`` mask) is added to those."""
    keys: list[str] = []
    columns: list[list[Any]] = []
    partial: list[tuple[str, list[Any], list[int]]] = []
    for key, values in infos.items():
        if key.startswith("_") or key in _AUTORESET_KEYS:
            continue
        if len(values) != n:
            raise ValueError(f"info key {key!r} has {len(values)} values for {n} sub-envs")
        present = infos.get("_" + key)
        if present is None or present.all():
            keys.append(key)
            columns.append(_column(values))
        else:  # only the rows that report it (an autoreset's final infos: the ended ones)
            idx = np.flatnonzero(present)
            rows = values[idx] if isinstance(values, np.ndarray) else [values[i] for i in idx]
            partial.append((key, _column(rows), idx.tolist()))
    out = ([dict(zip(keys, row)) for row in zip(*columns)] if keys
           else [{} for _ in range(n)])
    for key, col, idx in partial:
        for i, v in zip(idx, col):
            out[i][key] = v
    return out


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`~slip_envs.envs.vector.StrideVectorEnv`.

    ``NativeVecEnv(env_id, num_envs, **options)`` builds the vector env with
    ``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
    autoreset_mode=SAME_STEP, **options)``; ``NativeVecEnv(vector_env)`` wraps an existing
    one, which must use ``AutoresetMode.SAME_STEP``. ``rescale_action`` and
    ``disturbance``: see the module docstring.
    """

    def __init__(self, env: str | StrideVectorEnv, num_envs: int | None = None, *,
                 rescale_action: tuple[Any, Any] | None = None,
                 disturbance: str | None = None, **options: Any) -> None:
        if isinstance(env, str):
            if num_envs is None:
                raise ValueError("num_envs is needed with an env id")
            env = gym.make_vec(env, num_envs=num_envs, vectorization_mode="vector_entry_point",
                               autoreset_mode=AutoresetMode.SAME_STEP, **options)
        elif options or num_envs not in (None, getattr(env, "num_envs", None)):
            raise ValueError("options and num_envs go with an env id, not an existing vector env")
        if not isinstance(env, StrideVectorEnv):
            raise ValueError(f"env must be an env id or a StrideVectorEnv, got {env!r}")
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"the vector env must use AutoresetMode.SAME_STEP (SB3 resets in "
                             f"the same step), got {env.autoreset_mode}")
        self.venv = env
        self._actions: np.ndarray | None = None
        action_space = env.single_action_space
        self._to_env = None  # agent action -> env action (rescale_action)
        if rescale_action is not None:
            # gymnasium's RescaleAction, applied to the batch: the same map and checks
            lo, hi = rescale_action
            action_space = gym.wrappers.RescaleAction(env.env, lo, hi).action_space
            _, _, self._to_env = rescale_box(env.single_action_space, lo, hi)
        if disturbance is not None and disturbance not in LEVEL_KEYWORDS:
            raise ValueError(f"disturbance must be None or one of {LEVEL_KEYWORDS}, "
                             f"got {disturbance!r}")
        self.disturbance = disturbance
        n = env.num_envs
        if disturbance is not None:  # every sub-env starts at the env's own level
            self._level = env.levels(disturbance)
            self._level_rng: list[np.random.Generator | None] = [None] * n
            self._level_range: list[tuple[float, float, float] | None] = [None] * n
            env.set_levels(disturbance, self._level)
        super().__init__(n, env.single_observation_space, action_space)

    # ---- SB3 VecEnv API --------------------------------------------------------------
    def reset(self) -> np.ndarray:
        if self.disturbance is not None:
            self._draw_levels(list(range(self.num_envs)), self._seeds)
        options = self._options
        if all(not o for o in options):
            obs, infos = self.venv.reset(seed=self._seeds)
        else:
            # sub-envs sharing one options dict (SB3's set_options gives all the same
            # object) are reset together, with a reset_mask each
            groups: dict[int, list[int]] = {}
            for i, o in enumerate(options):
                groups.setdefault(id(o), []).append(i)
            infos = {}
            for members in groups.values():
                mask = np.zeros(self.num_envs, dtype=bool)
                mask[members] = True
                opts = {**options[members[0]], "reset_mask": mask}
                obs, part = self.venv.reset(seed=self._seeds, options=opts)
                for key, v in part.items():
                    if key.startswith("_"):
                        infos[key] = infos.get(key, np.zeros(self.num_envs, bool)) | v
                    elif key in infos:
                        infos[key][mask] = v[mask]
                    else:
                        infos[key] = v.copy()
        self.reset_infos = _rows(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions if self._to_env is None else self._to_env(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        if self.disturbance is not None and dones.any():  # the autoreset's new levels
            self._draw_levels(np.flatnonzero(dones).tolist(), None)
        rows = _rows(infos, self.num_envs)
        if dones.any():
            final = _rows(infos["final_info"], self.num_envs)
            final_obs = infos["final_obs"]
            for i in np.flatnonzero(dones).tolist():
                self.reset_infos[i] = rows[i]
                rows[i] = final[i]
                rows[i]["terminal_observation"] = final_obs[i]
        limit = (truncated & ~terminated).tolist()
        for i, info in enumerate(rows):
            info["TimeLimit.truncated"] = limit[i]
        return obs, rewards.astype(np.float32), dones, rows

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.venv.render()]

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    # ---- per sub-env disturbance levels (the ``disturbance`` option) -------------------
    def _draw_levels(self, rows: list[int], seeds: Sequence[int | None] | None) -> None:
        """What DisturbanceControl.reset does, for the sub-envs ``rows`` being reset (with
        ``seeds[i]``, None: unseeded)."""
        for i in rows:
            s = None if seeds is None else seeds[i]
            if s is not None or self._level_rng[i] is None:
                self._level_rng[i] = np.random.default_rng(s)
            r = self._level_range[i]
            if r is not None:
                lo, hi, share = r
                rng = self._level_rng[i]
                u, level = rng.random(), rng.uniform(lo, hi)
                self._level[i] = 0.0 if u < share else float(level)
        self.venv.set_levels(self.disturbance, self._level)

    def _check_level(self, value: Any, what: str) -> float:
        v = real_scalar(value, f"{what} ({self.disturbance})")
        if v < 0.0:
            raise ValueError(f"{what} ({self.disturbance}) must be >= 0, got {v!r}")
        return v

    def set_disturbance(self, level: Any, indices: VecEnvIndices = None) -> None:
        """Hold the sub-envs' level at ``level`` from the next stride on (no more draws)."""
        v = self._check_level(level, "disturbance level")
        for i in self._indices(indices):
            self._level_range[i] = None
            self._level[i] = v
        self.venv.set_levels(self.disturbance, self._level)

    def set_disturbance_range(self, low: Any, high: Any, nominal_share: Any = 0.0,
                              indices: VecEnvIndices = None) -> None:
        """Draw the level of every following episode of the sub-envs: 0 with probability
        ``nominal_share``, else from U(low, high) [the disturbance's unit]."""
        lo = self._check_level(low, "disturbance range low")
        hi = self._check_level(high, "disturbance range high")
        if hi < lo:
            raise ValueError(f"disturbance range needs low <= high, got ({lo!r}, {hi!r})")
        share = real_scalar(nominal_share, "nominal_share")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"nominal_share must be in [0, 1], got {share!r}")
        for i in self._indices(indices):
            self._level_range[i] = (lo, hi, share)

    _LEVEL_METHODS = ("set_disturbance", "set_disturbance_range")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if self.disturbance is not None and attr_name in ("disturbance_level", self.disturbance):
            return [float(self._level[i]) for i in self._indices(indices)]
        value = getattr(self.venv.env, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if self.disturbance is not None and attr_name == self.disturbance:
            v = self._check_level(value, "disturbance level")
            for i in self._indices(indices):
                self._level[i] = v
            self.venv.set_levels(self.disturbance, self._level)
            return
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError("the sub-envs of a native vector env share one configuration: "
                             "set_attr applies to all of them (indices=None)")
        setattr(self.venv.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        if self.disturbance is not None and method_name in self._LEVEL_METHODS:
            getattr(self, method_name)(*method_args, indices=indices, **method_kwargs)
            return [None for _ in self._indices(indices)]
        method = getattr(self.venv.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]  # the sub-envs have no wrappers
