"""The model protocol shared by every runner: parameters, a stride map, failures.

A *model* is pure physics. ``stride(state, action)`` integrates one stride from a
Poincaré section to the next and returns a :class:`Stride`. A stride that cannot
complete is *data*: ``Stride.failure`` holds one of the names in :data:`FAILURES`
and ``Stride.state`` is filled with NaN. Bad *inputs* (NaN, inf, a wrong shape, a
negative mass) raise ``ValueError`` naming the value and the allowed range.

See ``MODELS.md`` (the physics contract) for the sections and failure reasons.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

# --- failure reasons (MODELS.md, "Poincaré sections and strides") -----------------
NO_TOUCHDOWN = "no_touchdown"  #: the foot would start below the ground
FELL = "fell"  #: the body reaches the ground, or the leg angle leaves (0, pi)
REVERSED = "reversed"  #: horizontal velocity <= 0 in stance
NO_LIFTOFF = "no_liftoff"  #: the leg never regains rest length within the time cap
NO_FLIGHT = "no_flight"  #: vertical velocity <= 0 at liftoff: no apex follows
INTEGRATION_FAILED = "integration_failed"  #: non-finite numbers or step cap reached

FAILURES: tuple[str, ...] = (
    NO_TOUCHDOWN,
    FELL,
    REVERSED,
    NO_LIFTOFF,
    NO_FLIGHT,
    INTEGRATION_FAILED,
)

#: Integer codes used by compiled kernels; index into FAILURES (0 = success).
FAILURE_CODES: dict[int, str | None] = {0: None, **{i + 1: f for i, f in enumerate(FAILURES)}}
CODE_OK = 0
CODE_NO_TOUCHDOWN = 1
CODE_FELL = 2
CODE_REVERSED = 3
CODE_NO_LIFTOFF = 4
CODE_NO_FLIGHT = 5
CODE_INTEGRATION_FAILED = 6


@dataclass
class Trajectory:
    """Dense samples of one stride, for plots and rendering (``record=True``).

    ``t`` [s], and the columns of ``q`` named by ``names`` (SI units). ``phase`` is 0
    in flight and 1 in stance. ``foot`` is the (x, y) of the stance foot [m] and
    ``events`` maps event names ("touchdown", "liftoff", ...) to times [s].
    """

    t: np.ndarray
    q: np.ndarray
    names: tuple[str, ...]
    phase: np.ndarray
    foot: tuple[float, float] = (0.0, 0.0)
    events: dict[str, float] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.q[:, self.names.index(name)]


@dataclass
class Stride:
    """The result of one stride from section to section.

    Attributes:
        state: next section state (NaN-filled when ``failure`` is not None).
        failure: ``None`` or one of :data:`FAILURES`.
        t_stance: stance duration [s] (NaN if stance never completed).
        t_flight: flight duration of this stride [s], both halves around stance.
        info: model-specific facts (stride_length [m], energy [J], ...).
        trajectory: dense samples if the stride was called with ``record=True``.
    """

    state: np.ndarray
    failure: str | None
    t_stance: float
    t_flight: float
    info: dict[str, Any] = field(default_factory=dict)
    trajectory: Trajectory | None = None

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def duty_factor(self) -> float:
        """t_stance / (t_stance + t_flight), NaN on failure."""
        total = self.t_stance + self.t_flight
        if not (total > 0.0):
            return math.nan
        return self.t_stance / total

    @property
    def period(self) -> float:
        """Stride duration [s] from section to section."""
        return self.t_stance + self.t_flight


@runtime_checkable
class Model(Protocol):
    """What analysis, envs and agents rely on. Every model in slip_envs.models has it.

    ``state_names`` / ``action_names`` name the section coordinates and the action;
    ``stride`` maps one section state to the next. ``energy(state)`` is the
    mechanical energy [J] where it is conserved (``None`` otherwise, via
    ``conserves_energy``).
    """

    params: Any
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    conserves_energy: bool

    def stride(self, state: np.ndarray, action: np.ndarray, *, ground: float = 0.0,
               record: bool = False) -> Stride: ...

    def energy(self, state: np.ndarray) -> float: ...


# --- validation helpers -----------------------------------------------------------
def check_positive(obj: Any, *names: str) -> None:
    """Raise ValueError unless each named field of ``obj`` is finite and > 0."""
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
            raise ValueError(f"{type(obj).__name__}.{name} must be a real number, got {value!r}")
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(
                f"{type(obj).__name__}.{name} must be finite and > 0, got {value!r}"
            )


def check_nonnegative(obj: Any, *names: str) -> None:
    """Raise ValueError unless each named field of ``obj`` is finite and >= 0."""
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
            raise ValueError(f"{type(obj).__name__}.{name} must be a real number, got {value!r}")
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(
                f"{type(obj).__name__}.{name} must be finite and >= 0, got {value!r}"
            )


def as_vector(value: Any, size: int, what: str, names: tuple[str, ...] = ()) -> np.ndarray:
    """Return ``value`` as a float64 vector of length ``size`` or raise ValueError.

    Rejects wrong shapes and NaN/inf with a message naming ``what`` and its coordinates.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        label = f" ({', '.join(names)})" if names else ""
        raise ValueError(f"{what} must have shape ({size},){label}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def params_dict(params: Any) -> dict[str, Any]:
    """Parameter dataclass -> plain dict (for JSON reports)."""
    return {f.name: getattr(params, f.name) for f in fields(params)}


def failed(size: int, reason: str, info: dict[str, Any] | None = None,
           t_stance: float = math.nan, t_flight: float = math.nan) -> Stride:
    """A failed stride: NaN state, the reason, and whatever facts are known."""
    return Stride(np.full(size, np.nan), reason, t_stance, t_flight, info or {})
