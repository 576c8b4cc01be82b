"""A stride as a sequence of hybrid phases: what multiple shooting and collocation need.

A stride of a running model is a cycle of smooth phases (flight, stance, ...) separated by
events: each phase flows by its own ODE ds/dt = f(s, u) until its *guard* g(s, u) crosses
zero (touchdown height, leg back at rest length, apex), and a *transition* maps its end
state into the next phase's coordinates (or, for the last phase, into the section
coordinates). :class:`HybridCycle` describes a model's stride that way, so that
``slip_envs.analysis.shooting`` (multiple shooting) and ``slip_envs.analysis.collocation``
(Hermite–Simpson collocation) can cut it into segments and impose the events as equations
(notes §1.3 and §6.1: periodic gaits as boundary-value problems).

Models that offer a description have the :class:`HasHybridPhases` ability (``isinstance``
test, like the abilities of ``slip_envs.models.base``).

Conventions.

* Every state is a 1-D float array in SI units, its coordinates named by
  ``Phase.state_names`` with their natural units in ``Phase.units`` (the solvers scale by
  them: l0 for lengths, sqrt(g l0) for speeds, 1 rad for angles, ...).
* ``Phase.flow(s, tau, u)`` is the model's own compiled (or closed-form) integration of
  the phase over ``tau`` seconds from ``s``, with its derivatives (:class:`PhaseFlow`); a
  failed integration returns ``ok=False``.
* ``field``, ``guard``, ``transition``, ``HybridCycle.start`` and ``HybridCycle.energy``
  are written once against a small math namespace ``xp`` (``sin``, ``cos``, ``sqrt``,
  ``atan2``): :data:`NUMERIC` evaluates them on floats, and the collocation module
  passes ``casadi`` to build the same expressions symbolically. They return sequences
  of scalars (or one scalar for a guard).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple, Protocol, Sequence, runtime_checkable

import numpy as np


class _Numeric:
    """The math namespace of the numeric evaluations: float functions of ``math``."""

    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    sqrt = staticmethod(math.sqrt)
    atan2 = staticmethod(math.atan2)


#: the ``xp`` namespace for evaluating descriptions on floats
NUMERIC = _Numeric()


class PhaseFlow(NamedTuple):
    """A phase integrated over ``tau`` seconds from ``s`` under the action ``u``.

    Attributes:
        ok: False if the integration failed (non-finite numbers, tolerance not met).
        state: s(tau), shape (n,).
        d_state: d s(tau) / d s(0), shape (n, n) (the state-transition matrix).
        d_time: d s(tau) / d tau = f(s(tau), u), shape (n,).
        d_action: d s(tau) / d u, shape (n, m).
    """

    ok: bool
    state: np.ndarray
    d_state: np.ndarray
    d_time: np.ndarray
    d_action: np.ndarray


#: the vector field f(s, u, xp) -> ds/dt of a phase (a sequence of n scalars)
Field = Callable[[Sequence[Any], Sequence[Any], Any], Sequence[Any]]


@dataclass(frozen=True)
class Phase:
    """One smooth phase of a stride and the event that ends it.

    Attributes:
        name: "fall", "stance", "rise", "flight", ... (for reports).
        state_names: the phase's coordinates.
        units: the natural unit of each coordinate (SI), for scaling.
        field: f(s, u, xp), the phase's ODE (collocation; checked against the compiled
            flow by the tests).
        flow: (s, tau, u) -> :class:`PhaseFlow`, the model's own integration.
        guard: g(s, u, xp): zero at the event that ends the phase.
        guard_unit: the natural unit of the guard's value (SI).
        guard_direction: the sign of dg/dt at the event: -1 (g falls through 0, e.g. the
            hip descending to the touchdown height) or +1.
        transition: (s, u, xp) -> the next phase's start state (for the last phase: the
            section state).
        split: True if the phase may be cut into several shooting segments (a stance
            integrated numerically); False for a closed-form phase (ballistic flight),
            which one segment integrates exactly.
    """

    name: str
    state_names: tuple[str, ...]
    units: tuple[float, ...]
    field: Field
    flow: Callable[[np.ndarray, float, np.ndarray], PhaseFlow]
    guard: Callable[[Sequence[Any], Sequence[Any], Any], Any]
    guard_unit: float
    guard_direction: int
    transition: Callable[[Sequence[Any], Sequence[Any], Any], Sequence[Any]]
    split: bool

    @property
    def dim(self) -> int:
        """Number of state coordinates."""
        return len(self.state_names)


@dataclass(frozen=True)
class HybridCycle:
    """A model's stride from its Poincaré section back to it, as hybrid phases.

    Attributes:
        phases: the phases in the order they happen.
        start: (x, u, xp) -> the first phase's start state from the section state x.
        section_units: the natural unit of each section coordinate (SI).
        action_units: the natural unit of each action coordinate (SI).
        time_unit: the natural time unit [s] (e.g. sqrt(l0/g)).
        guess: (x, u) -> [(start state, duration [s]) per phase] along the stride from
            (x, u): the starting trajectory of the solvers. It uses the model's stride
            and fills in what a failed stride did not reach (a documented guess, not a
            solution); ValueError if no phase can be guessed.
        energy: (x, u, xp) -> E [J] of a section state, for energy-conserving models
            (None otherwise): collocation imposes energy level sets with it.
        ground: the height of the next stance's ground [m] the description was built for.
    """

    phases: tuple[Phase, ...]
    start: Callable[[Sequence[Any], Sequence[Any], Any], Sequence[Any]]
    section_units: tuple[float, ...]
    action_units: tuple[float, ...]
    time_unit: float
    guess: Callable[[np.ndarray, np.ndarray], list[tuple[np.ndarray, float]]]
    energy: Callable[[Sequence[Any], Sequence[Any], Any], Any] | None = None
    ground: float = 0.0


@runtime_checkable
class HasHybridPhases(Protocol):
    """``hybrid_phases(ground=0.0) -> HybridCycle``: the stride as hybrid phases (for
    multiple shooting and collocation, ``slip_envs.analysis.shooting`` and
    ``slip_envs.analysis.collocation``). ValueError for a ground the section does not
    support."""

    def hybrid_phases(self, ground: float = 0.0) -> HybridCycle: ...


def evaluate(fn: Callable[..., Any], *args: Any) -> np.ndarray:
    """``fn(*args, NUMERIC)`` as a float array (a guard's scalar as shape ())."""
    return np.asarray(fn(*args, NUMERIC), dtype=np.float64)


def ballistic_flow(s: np.ndarray, tau: float, g: float, m: int) -> PhaseFlow:
    """Exact flight of a point (y, vx, vy) over ``tau`` [s] under gravity ``g`` [m/s²]:
    y + vy tau - g tau²/2, vx, vy - g tau; the derivatives in closed form (``m`` action
    coordinates, on which flight does not depend)."""
    y, vx, vy = float(s[0]), float(s[1]), float(s[2])
    end = np.array([y + vy * tau - 0.5 * g * tau * tau, vx, vy - g * tau])
    d_state = np.eye(3)
    d_state[0, 2] = tau
    return PhaseFlow(bool(np.isfinite(end).all()), end, d_state,
                     np.array([vy - g * tau, 0.0, -g]), np.zeros((3, m)))
