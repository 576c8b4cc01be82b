"""Analysis of return maps: fixed points, Jacobians, multipliers, Jury, sweeps.

Works on any model of :mod:`slip_envs.models` (the ``Model`` protocol), optionally
under a policy. Names load lazily so that ``import slip_envs.analysis`` stays cheap.

    from slip_envs.analysis import find_fixed_point, return_map_jacobian, floquet_multipliers, jury_stable
"""
from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    # stability.py
    "floquet_multipliers": "stability", "spectral_radius": "stability",
    "jury_conditions": "stability", "jury_stable": "stability",
    "characteristic_polynomial": "stability", "classify_multipliers": "stability",
    "restrict_to_invariants": "stability", "MultiplierReport": "stability",
    "JuryCondition": "stability",
    # linearize.py
    "return_map_jacobian": "linearize", "action_jacobian": "linearize",
    "estimate_linear_map": "linearize", "policy_jacobian": "linearize",
    # fixed_points.py
    "find_fixed_point": "fixed_points", "find_fixed_points": "fixed_points",
    "FixedPoint": "fixed_points", "locate_bifurcation": "fixed_points",
    "Bifurcation": "fixed_points",
    # continuation.py
    **{name: "continuation" for name in (
        "continue_branch", "Branch", "BranchPoint", "BranchBifurcation", "Parameter",
        "Setting", "IteratedMap", "resolve_parameter", "on_branches")},
    # figures.py
    "build_figures": "figures", "REGISTRY": "figures",
    # sweeps.py
    "stability_map": "sweeps", "StabilityMap": "sweeps",
    # robustness.py
    "basin_line": "robustness", "basin_grid": "robustness",
    "max_step_height": "robustness", "terrain_survival": "robustness",
    # dimensionless.py
    **{name: "dimensionless" for name in (
        "relative_stiffness", "stiffness_from_relative", "froude_number", "speed_from_froude",
        "source_stiffness", "stiffness_from_source", "source_gravity",
        "speed_from_source_gravity", "relative_to_source", "source_to_relative",
        "froude_from_source_gravity", "source_gravity_from_froude", "source_si_params",
        "source_numbers", "apex_state_to_dimensionless", "apex_state_from_dimensionless",
        "time_scale_relative", "time_scale_source")},
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'slip_envs.analysis' has no attribute {name!r}")
    return getattr(importlib.import_module(f"slip_envs.analysis.{module}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
