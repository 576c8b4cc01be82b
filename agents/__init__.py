"""Policies (analytic baselines, PPO and SAC), training and evaluation.

``import slip_envs.agents`` is light: it imports neither torch nor Stable-Baselines3.
The names below load their module on first use; those that need the ``[train]`` extra
(``make_vec_env``, ``load_policy``, ``SB3Policy``) raise a one-line
ImportError naming it when it is missing.

- :func:`make_vec_env` — the SB3 env recipe train.py trains on (Monitor, RescaleAction to
  [−1, 1], VecNormalize on the observations; :mod:`slip_envs.agents.rl`).
- :func:`load_policy` — any PPO/SAC model saved by train.py or rl-zoo3, as a
  :class:`Policy` on the env's own action space, with ``jacobian`` and ``predict``.
- one training run (algorithm, training condition, seed): :func:`slip_envs.agents.rl.train`;
  the whole comparison: :mod:`slip_envs.agents.train` (``train.py``).
- :class:`Policy`, :class:`LinearPolicy`, :class:`FunctionPolicy` — the policy interface.
- Baselines: :class:`FixedAngle`, :class:`Deadbeat`, :class:`LinearFeedback`,
  :func:`baselines_for` (every env's named baselines), :class:`PitchPD`,
  :class:`FixedAction`.
- :func:`evaluate_policy` — robustness curve, returns, closed-loop gait and multipliers.
"""
from __future__ import annotations

import importlib
from typing import Any

_LAZY: dict[str, str] = {
    "make_vec_env": "slip_envs.agents.rl",
    "load_policy": "slip_envs.agents.rl",
    "SB3Policy": "slip_envs.agents.rl",
    "EnvMismatch": "slip_envs.agents.rl",
    "Policy": "slip_envs.agents.policy",
    "LinearPolicy": "slip_envs.agents.policy",
    "FunctionPolicy": "slip_envs.agents.policy",
    "FixedAngle": "slip_envs.agents.baselines",
    "Deadbeat": "slip_envs.agents.baselines",
    "LinearFeedback": "slip_envs.agents.baselines",
    "baselines_for": "slip_envs.agents.baselines",
    "PitchPD": "slip_envs.agents.hopper_baselines",
    "FixedAction": "slip_envs.agents.slipper_baselines",
    "evaluate_policy": "slip_envs.agents.evaluate",
    "DISTURBANCES": "slip_envs.agents.disturbance",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'slip_envs.agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
