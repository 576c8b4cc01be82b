"""PPO and SAC hyperparameters per env id, in rl-zoo3's python config format.

rl-zoo3 reads ``hyperparams`` from a module: this one for PPO, and
:mod:`slip_envs.agents.hyperparams_sac` for SAC::

    python -m rl_zoo3.train --algo ppo --env slip_envs/SLIP-v0 --gym-packages slip_envs \\
        --conf-file slip_envs.agents.hyperparams
    python -m rl_zoo3.train --algo sac --env slip_envs/SLIP-v0 --gym-packages slip_envs \\
        --conf-file slip_envs.agents.hyperparams_sac

:data:`HYPERPARAMS` maps "ppo" and "sac" to the two dicts.

Keys follow rl-zoo3: ``n_timesteps``, ``policy``, ``n_envs``, ``normalize`` (a string
rl-zoo3 evaluates into VecNormalize keywords), ``env_wrapper`` (``{"module.Class":
kwargs}``), ``policy_kwargs``; every other key is a ``stable_baselines3.PPO`` (or ``SAC``) argument.
:mod:`slip_envs.agents.ppo` and ``train.py`` read the same dict (``train.py --timesteps``
overrides ``n_timesteps``).

Choices common to all envs:
- actions are rescaled to [-1, 1] (gymnasium ``RescaleAction``), so the Gaussian's
  initial std exp(``log_std_init``) is a fraction of the half action range;
  ``log_std_init = -1`` (std ≈ 0.37) keeps the first rollouts from falling at every
  stride while still exploring the whole box;
- observations are normalized (VecNormalize), rewards are not: every env's reward is
  already O(1) per stride (SLIP's is in (0, 1]), and unnormalized rewards keep the
  EvalCallback's returns and the learning curves in the env's own units;
- one step is one stride and episodes last at most 200 strides, so γ = 0.99 (a
  100-stride horizon) values survival over the whole episode;
- ``n_timesteps`` is sized so that ``python train.py`` (all envs) stays under five
  minutes on a 2-core machine at ~2,500 PPO steps/s.
"""
from __future__ import annotations

from typing import Any

_RESCALE = {"gymnasium.wrappers.RescaleAction": {"min_action": -1.0, "max_action": 1.0}}
_NORMALIZE = "dict(norm_obs=True, norm_reward=False)"

_COMMON: dict[str, Any] = {
    "policy": "MlpPolicy",
    "n_envs": 4,
    "normalize": _NORMALIZE,
    "env_wrapper": _RESCALE,
    "n_steps": 512,
    "batch_size": 128,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "learning_rate": 3e-4,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.0},
}

hyperparams: dict[str, dict[str, Any]] = {
    # budgets: past where the deterministic evaluation return of seed-0 runs levels off
    # (SLIP ~130k strides, Hopper ~20k, SLIPPER ~30k). The Hopper's return saturates
    # long before its gait's multipliers settle (40k gave rho ~0.94, 60k ~0.64).
    "slip_envs/SLIP-v0": {**_COMMON, "n_timesteps": 150_000},
    "slip_envs/Hopper-v0": {**_COMMON, "n_timesteps": 60_000},
    "slip_envs/SLIPPER-v0": {**_COMMON, "n_timesteps": 60_000},
    # the flywheel runner's gait sits near its fold (as SLIP's): an exploration std of
    # 0.37 (8° of touchdown angle) ends the first rollouts after 3-4 strides, 0.14 (3°)
    # lets them run while the box is still explored
    "slip_envs/FlywheelSLIP-v0": {**_COMMON, "n_timesteps": 40_000,
                                  "policy_kwargs": {"net_arch": [64, 64],
                                                    "log_std_init": -2.0}},
    "slip_envs/SpokedRunner-v0": {**_COMMON, "n_timesteps": 30_000},
}


_SAC_COMMON: dict[str, Any] = {
    "policy": "MlpPolicy",
    "n_envs": 1,
    "normalize": _NORMALIZE,
    "env_wrapper": _RESCALE,
    "learning_rate": 7.3e-4,
    "buffer_size": 100_000,
    "batch_size": 256,
    "learning_starts": 1_000,
    "gamma": 0.99,
    "tau": 0.02,
    "train_freq": 1,
    "gradient_steps": 1,
    "ent_coef": "auto",
    "policy_kwargs": {"net_arch": [64, 64]},
}

#: SAC entries (rl-zoo3 format). One env, one gradient step per stride; [64, 64] nets as
#: PPO's, which keeps a gradient step cheap on a CPU; a small buffer (the episodes are
#: at most 200 strides).
sac_hyperparams: dict[str, dict[str, Any]] = {
    "slip_envs/SLIP-v0": {**_SAC_COMMON, "n_timesteps": 30_000},
    "slip_envs/Hopper-v0": {**_SAC_COMMON, "n_timesteps": 20_000},
    "slip_envs/SLIPPER-v0": {**_SAC_COMMON, "n_timesteps": 20_000},
    "slip_envs/FlywheelSLIP-v0": {**_SAC_COMMON, "n_timesteps": 20_000},
    "slip_envs/SpokedRunner-v0": {**_SAC_COMMON, "n_timesteps": 20_000},
}

#: algorithm -> env id -> entry
HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {"ppo": hyperparams, "sac": sac_hyperparams}
