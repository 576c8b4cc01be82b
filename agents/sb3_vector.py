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

Wrap it in SB3's ``VecMonitor`` for episode statistics. Importable only with the
``[train]`` extra (stable-baselines3).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from slip_envs._extras import require

require("train", "stable_baselines3", what="slip_envs.agents.sb3_vector")

import gymnasium as gym  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3.common.vec_env.base_vec_env import (  # noqa: E402
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from slip_envs.envs.vector import StrideVectorEnv  # noqa: E402

#: the info keys of the vector layout that describe the autoreset, not a sub-env's step
_AUTORESET_KEYS = ("final_obs", "final_info")


def _rows(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info layout -> n single-env info dicts (NaN -> None)."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, values in infos.items():
        if key.startswith("_") or key in _AUTORESET_KEYS:
            continue
        present = infos.get("_" + key)
        idx = range(n) if present is None else np.flatnonzero(present).tolist()
        if isinstance(values, np.ndarray) and values.ndim == 1 and values.dtype != object:
            as_list = values.tolist()
            for i in idx:
                v = as_list[i]
                out[i][key] = None if isinstance(v, float) and math.isnan(v) else v
        else:
            for i in idx:
                v = values[i]
                out[i][key] = v.copy() if isinstance(v, np.ndarray) else v
    return out


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`~slip_envs.envs.vector.StrideVectorEnv`.

    ``NativeVecEnv(env_id, num_envs, **options)`` builds the vector env with
    ``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
    autoreset_mode=SAME_STEP, **options)``; ``NativeVecEnv(vector_env)`` wraps an existing
    one, which must use ``AutoresetMode.SAME_STEP``.
    """

    def __init__(self, env: str | StrideVectorEnv, num_envs: int | None = None,
                 **options: Any) -> None:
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
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    # ---- SB3 VecEnv API --------------------------------------------------------------
    def reset(self) -> np.ndarray:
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
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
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

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv.env, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError("the sub-envs of a native vector env share one configuration: "
                             "set_attr applies to all of them (indices=None)")
        setattr(self.venv.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]  # the sub-envs have no wrappers
