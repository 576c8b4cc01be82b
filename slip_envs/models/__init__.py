"""Pure-physics models. Each has ``stride(state, action)`` from section to section.

Names load lazily so that ``import slip_envs.models`` stays cheap.
"""
from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SLIP": "slip", "SLIPParams": "slip", "SLIPTouchdown": "slip",
    "Hopper": "hopper", "HopperParams": "hopper",
    "SLIPPER": "slipper", "SLIPPERParams": "slipper", "SLIPPERTouchdown": "slipper",
    "FlywheelSLIP": "flywheel", "FlywheelSLIPParams": "flywheel",
    "SpokedRunner": "spoked", "SpokedRunnerParams": "spoked",
    "Stride": "base", "Trajectory": "base", "Model": "base", "FAILURES": "base",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'slip_envs.models' has no attribute {name!r}")
    return getattr(importlib.import_module(f"slip_envs.models.{module}"), name)
