"""Dimensionless forms of the running models (MODELS.md, "Dimensionless forms").

Two conventions are in use:

* **Relative stiffness** (Blickhan 1989; Seyfarth et al. 2002; Geyer et al. 2005):
  k_rel = k l0 / (m g), with the Froude number Fr = v^2 / (g l0). Lengths scale by
  l0, time by sqrt(l0/g), speeds by sqrt(g l0).
* **The source's** (notes §3.2, "Dimension analysis"): lengths by l0, masses by the
  (body) mass m, time by l0 / v with v the touchdown speed, so
  k~ = k l0^2 / (m v^2) and g~ = g l0 / v^2 (the notes' "g l0 / v0" is a typo).
  SI parameters m = 1, l0 = 1, k = k~, g = g~ with touchdown speed 1 are exactly the
  source's dimensionless system (:func:`source_si_params`).

They are related by k~ = k_rel / Fr and g~ = 1 / Fr. Every function takes and returns
plain floats in SI units (kg, m, s, N/m) or dimensionless numbers.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # imported lazily at run time: the models are not needed for conversions
    from slip_envs.models.slip import SLIPParams


def _pos(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


# --- relative stiffness and Froude number ---------------------------------------------
def relative_stiffness(k: float, m: float, g: float, l0: float) -> float:
    """k_rel = k l0 / (m g) [dimensionless]; k [N/m], m [kg], g [m/s^2], l0 [m]."""
    return _pos("k", k) * _pos("l0", l0) / (_pos("m", m) * _pos("g", g))


def stiffness_from_relative(k_rel: float, m: float, g: float, l0: float) -> float:
    """k [N/m] from k_rel = k l0 / (m g)."""
    return _pos("k_rel", k_rel) * _pos("m", m) * _pos("g", g) / _pos("l0", l0)


def froude_number(v: float, g: float, l0: float) -> float:
    """Fr = v^2 / (g l0) [dimensionless]; v [m/s]."""
    return _pos("v", v) ** 2 / (_pos("g", g) * _pos("l0", l0))


def speed_from_froude(froude: float, g: float, l0: float) -> float:
    """v [m/s] from Fr = v^2 / (g l0)."""
    return math.sqrt(_pos("froude", froude) * _pos("g", g) * _pos("l0", l0))


# --- the source's convention ------------------------------------------------------------
def source_stiffness(k: float, m: float, v: float, l0: float) -> float:
    """k~ = k l0^2 / (m v^2) [dimensionless]; v is the touchdown speed [m/s]."""
    return _pos("k", k) * _pos("l0", l0) ** 2 / (_pos("m", m) * _pos("v", v) ** 2)


def stiffness_from_source(k_tilde: float, m: float, v: float, l0: float) -> float:
    """k [N/m] from k~ = k l0^2 / (m v^2)."""
    return _pos("k_tilde", k_tilde) * _pos("m", m) * _pos("v", v) ** 2 / _pos("l0", l0) ** 2


def source_gravity(g: float, v: float, l0: float) -> float:
    """g~ = g l0 / v^2 [dimensionless] (the inverse Froude number)."""
    return _pos("g", g) * _pos("l0", l0) / _pos("v", v) ** 2


def speed_from_source_gravity(g_tilde: float, g: float, l0: float) -> float:
    """Touchdown speed v [m/s] from g~ = g l0 / v^2."""
    return math.sqrt(_pos("g", g) * _pos("l0", l0) / _pos("g_tilde", g_tilde))


# --- conversions between the conventions ------------------------------------------------
def relative_to_source(k_rel: float, froude: float) -> tuple[float, float]:
    """(k_rel, Fr) -> (k~, g~) = (k_rel / Fr, 1 / Fr)."""
    k_rel, froude = _pos("k_rel", k_rel), _pos("froude", froude)
    return k_rel / froude, 1.0 / froude


def source_to_relative(k_tilde: float, g_tilde: float) -> tuple[float, float]:
    """(k~, g~) -> (k_rel, Fr) = (k~ / g~, 1 / g~)."""
    k_tilde, g_tilde = _pos("k_tilde", k_tilde), _pos("g_tilde", g_tilde)
    return k_tilde / g_tilde, 1.0 / g_tilde


def froude_from_source_gravity(g_tilde: float) -> float:
    """Fr = 1 / g~."""
    return 1.0 / _pos("g_tilde", g_tilde)


def source_gravity_from_froude(froude: float) -> float:
    """g~ = 1 / Fr."""
    return 1.0 / _pos("froude", froude)


def source_si_params(k_tilde: float, g_tilde: float) -> SLIPParams:
    """SLIPParams(m=1, l0=1, k=k~, g=g~): with touchdown speed 1 this *is* the source's
    dimensionless system (mass, length and time units m, l0 and l0/v)."""
    from slip_envs.models.slip import SLIPParams

    return SLIPParams(m=1.0, k=_pos("k_tilde", k_tilde), l0=1.0, g=_pos("g_tilde", g_tilde))


def source_numbers(params: SLIPParams, speed: float) -> dict[str, float]:
    """Both conventions for SLIP parameters (m, k, l0, g) at touchdown speed ``speed``."""
    m, k, l0, g = params.m, params.k, params.l0, params.g
    return {
        "k_rel": relative_stiffness(k, m, g, l0),
        "froude": froude_number(speed, g, l0),
        "k_tilde": source_stiffness(k, m, speed, l0),
        "g_tilde": source_gravity(g, speed, l0),
    }


# --- states -------------------------------------------------------------------------------
def apex_state_to_dimensionless(state: Any, l0: float, g: float) -> np.ndarray:
    """SLIP apex (y [m], vx [m/s]) -> (y / l0, vx / sqrt(g l0)) (relative convention)."""
    y, vx = np.asarray(state, dtype=np.float64)
    return np.array([y / _pos("l0", l0), vx / math.sqrt(_pos("g", g) * l0)])


def apex_state_from_dimensionless(state: Any, l0: float, g: float) -> np.ndarray:
    """Inverse of :func:`apex_state_to_dimensionless`."""
    y, vx = np.asarray(state, dtype=np.float64)
    return np.array([y * _pos("l0", l0), vx * math.sqrt(_pos("g", g) * l0)])


def time_scale_relative(l0: float, g: float) -> float:
    """Time unit sqrt(l0 / g) [s] of the relative-stiffness convention."""
    return math.sqrt(_pos("l0", l0) / _pos("g", g))


def time_scale_source(l0: float, v: float) -> float:
    """Time unit l0 / v [s] of the source's convention."""
    return _pos("l0", l0) / _pos("v", v)
