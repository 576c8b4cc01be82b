"""Compatibility names for the PPO-only API of slip-envs 0.2 (use :mod:`slip_envs.agents.rl`).

``train_ppo(env_id, out_dir, ...)`` is ``rl.train(env_id, "ppo", out_dir, ...)``;
``load_ppo`` is :func:`slip_envs.agents.rl.load_policy`; ``PPOPolicy`` is
:class:`slip_envs.agents.rl.SB3Policy`.
"""
from __future__ import annotations

import os
from typing import Any

from slip_envs.agents.rl import (  # noqa: F401  (re-exported)
    ZOO_KEYS,
    SB3Policy,
    TrainResult,
    load_policy,
    make_vec_env,
    normalize_kwargs,
    wrapper_specs,
)
from slip_envs.agents.rl import train as _train

PPOPolicy = SB3Policy
load_ppo = load_policy


def train_ppo(env_id: str, out_dir: str | os.PathLike, **kwargs: Any) -> TrainResult:
    """:func:`slip_envs.agents.rl.train` with ``algo="ppo"``."""
    return _train(env_id, "ppo", out_dir, **kwargs)
