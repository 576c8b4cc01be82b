"""slip-envs: Gymnasium environments for the stability of running.

Importing the package registers every id of :data:`ENV_IDS` (safe to repeat):
``slip_envs/Hopper-v0``, ``slip_envs/SLIP-v0``, ``slip_envs/SLIPPER-v0``,
``slip_envs/FlywheelSLIP-v0`` and ``slip_envs/SpokedRunner-v0``.
``gym.make("slip_envs:slip_envs/SLIP-v0")`` imports it for you.

Each id also has a ``vector_entry_point`` (:mod:`slip_envs.envs.vector`): N sub-envs whose
strides run in one batched call, ``gym.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point", **options)``.
"""
from __future__ import annotations

from gymnasium.envs.registration import register as _register
from gymnasium.envs.registration import registry as _registry

__version__ = "0.1.0"

#: env id -> (entry point, max_episode_steps); the vector entry point is derived from the
#: entry point (:func:`slip_envs.envs.vector.vector_entry_point`)
ENV_IDS: dict[str, tuple[str, int]] = {
    "slip_envs/Hopper-v0": ("slip_envs.envs.hopper:HopperEnv", 200),
    "slip_envs/SLIP-v0": ("slip_envs.envs.slip:SLIPEnv", 200),
    "slip_envs/SLIPPER-v0": ("slip_envs.envs.slipper:SLIPPEREnv", 200),
    "slip_envs/FlywheelSLIP-v0": ("slip_envs.envs.flywheel:FlywheelSLIPEnv", 200),
    "slip_envs/SpokedRunner-v0": ("slip_envs.envs.spoked:SpokedRunnerEnv", 200),
}

#: the prefix of every vector entry point (kept equal to slip_envs.envs.vector's, which
#: is not imported here so that registering stays light)
_VECTOR_ENTRY_PREFIX = "slip_envs.envs.vector:"


def register() -> None:
    """Register every slip_envs id with Gymnasium; a second call does nothing."""
    for env_id, (entry_point, max_steps) in ENV_IDS.items():
        if env_id not in _registry:
            _register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps,
                      vector_entry_point=_VECTOR_ENTRY_PREFIX + entry_point.replace(":", "."))


register()
