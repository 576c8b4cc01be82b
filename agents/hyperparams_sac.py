"""SAC hyperparameters in rl-zoo3's python config format (``--conf-file
slip_envs.agents.hyperparams_sac``); the entries live in :mod:`slip_envs.agents.hyperparams`."""
from slip_envs.agents.hyperparams import sac_hyperparams as hyperparams

__all__ = ["hyperparams"]
