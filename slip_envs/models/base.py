"""The model protocol shared by every runner: parameters, a stride map, failures.

A *model* is pure physics. ``stride(state, action)`` integrates one stride from a
Poincaré section to the next and returns a :class:`Stride`. A stride that cannot
complete is *data*: ``Stride.failure`` holds one of the names in :data:`FAILURES`
and ``Stride.state`` is filled with NaN. Bad *inputs* (NaN, inf, a wrong shape, a
negative mass) raise ``ValueError`` naming the value and the allowed range.

See ``docs/models.md`` (the physics contract) for the sections and failure reasons.

Besides the :class:`Model` protocol, a model may offer optional *abilities*, each a
small runtime-checkable protocol below (:class:`HasEnergyGradient`,
:class:`HasWithEnergy`, :class:`HasExactLinearization`, :class:`HasNominalState`,
:class:`HasStrideBatch`). Code that can use an ability tests
``isinstance(model, HasX)``; it never probes attributes or class names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

# --- failure reasons (docs/models.md, "Failures") --------------------------------------
NO_TOUCHDOWN = "no_touchdown"  #: the foot would start below the ground
FELL = "fell"  #: the body reaches the ground, or the leg angle leaves (0, pi)
REVERSED = "reversed"  #: horizontal velocity <= 0 in stance
NO_LIFTOFF = "no_liftoff"  #: the leg never regains rest length within the time cap
NO_FLIGHT = "no_flight"  #: vertical velocity <= 0 at liftoff: no apex follows
INTEGRATION_FAILED = "integration_failed"  #: the integrator could not reach its tolerance
DOUBLE_SUPPORT = "double_support"  #: spoked runner: the next spoke is on the ground already

FAILURES: tuple[str, ...] = (
    NO_TOUCHDOWN,
    FELL,
    REVERSED,
    NO_LIFTOFF,
    NO_FLIGHT,
    INTEGRATION_FAILED,
    DOUBLE_SUPPORT,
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
CODE_DOUBLE_SUPPORT = 7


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
        t_stance: stance duration [s]. On a failure during stance it is the time from
            touchdown to the failure event (``no_liftoff``: the stance time cap); NaN if
            no stance began (e.g. ``no_touchdown``).
        t_flight: flight duration of this stride [s], both halves around stance (NaN on
            failure).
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


# --- optional abilities (each a protocol; test with isinstance) --------------------
@runtime_checkable
class HasEnergyGradient(Protocol):
    """The gradient dE/dx [J per unit of each state coordinate] at a section state."""

    def energy_gradient(self, state: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class HasWithEnergy(Protocol):
    """``with_energy(state, energy, index)``: ``state`` with coordinate ``index``
    changed so that ``energy(result) == energy`` [J]; ValueError if no real value of
    that coordinate gives the energy (e.g. too little energy for the apex height)."""

    def with_energy(self, state: np.ndarray, energy: float, index: int) -> np.ndarray: ...


@runtime_checkable
class HasExactLinearization(Protocol):
    """``linearize(state, action, ground=0.0) -> (P(x, u), dP/dx, dP/du)``: the next
    section state and the exact Jacobians of the stride map (variational equations,
    not finite differences). Raises ValueError at a failed stride."""

    def linearize(self, state: np.ndarray, action: np.ndarray, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@runtime_checkable
class HasNominalState(Protocol):
    """``nominal_state() -> (state, action)``: a documented reference gait of the model's
    default parameters (a section state and an action near a periodic gait)."""

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class HasStrideBatch(Protocol):
    """``stride_batch(states (N, n), actions (N, m), grounds (N,) or None)`` ->
    :class:`StrideBatch`: N strides in one compiled call, each row bit-identical to
    ``stride`` on the same inputs."""

    def stride_batch(self, states: np.ndarray, actions: np.ndarray,
                     grounds: np.ndarray | None = None) -> StrideBatch: ...


@dataclass
class StrideBatch:
    """The results of N strides (:meth:`HasStrideBatch.stride_batch`).

    Attributes:
        state: (N, n) next section states, NaN rows where a stride failed.
        code: (N,) integer outcome codes, 0 for success, else an index into
            :data:`FAILURE_CODES`.
        t_stance, t_flight: (N,) durations [s] (NaN where unknown, as in :class:`Stride`).
        info: per-row facts as arrays of length N (e.g. ``stride_length`` [m],
            ``energy`` [J]); the keys are the model's, documented on its ``stride_batch``.
    """

    state: np.ndarray
    code: np.ndarray
    t_stance: np.ndarray
    t_flight: np.ndarray
    info: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.code.shape[0])

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: the strides that completed."""
        return self.code == CODE_OK

    @property
    def failure(self) -> list[str | None]:
        """(N,) failure names, None for success (as ``Stride.failure``)."""
        return [FAILURE_CODES[int(c)] for c in self.code.tolist()]

    @property
    def duty_factor(self) -> np.ndarray:
        """(N,) t_stance / (t_stance + t_flight), NaN where a stride failed."""
        with np.errstate(invalid="ignore", divide="ignore"):
            total = self.t_stance + self.t_flight
            return np.where(total > 0.0, self.t_stance / np.where(total > 0.0, total, 1.0),
                            np.nan)


# --- validation helpers -----------------------------------------------------------
#: numpy dtype kinds accepted as real numbers: signed/unsigned integers and floats
_REAL_KINDS = "iuf"


def _type_name(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"array of dtype {value.dtype}"
    return type(value).__name__


def real_scalar(value: Any, what: str) -> float:
    """``value`` as a finite Python float, or ValueError naming it and its type.

    Accepts Python and numpy ints and floats (and 0-d real arrays); rejects bools,
    strings, complex numbers, None and anything else, and NaN/inf.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{what} must be a real number, got {value!r} (bool)")
    if isinstance(value, (int, float, np.integer, np.floating)):
        v = float(value)
    elif isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in _REAL_KINDS:
        v = float(value)
    else:
        raise ValueError(f"{what} must be a real number, got {value!r} ({_type_name(value)})")
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {v!r}")
    return v


def _reject_non_real_elements(value: Any, what: str) -> None:
    """Lists and tuples: reject bool, str, complex and None elements, which numpy
    would otherwise convert silently (``[1, True]`` becomes an int array)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (list, tuple)):
            stack.extend(v)
        elif isinstance(v, (bool, np.bool_)) or not isinstance(
                v, (int, float, np.integer, np.floating, np.ndarray)):
            raise ValueError(f"{what} must hold real numbers only, got {v!r} "
                             f"({_type_name(v)}) in {value!r}")


def real_array(value: Any, what: str, shape: tuple[int, ...],
               names: tuple[str, ...] = ()) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (-1 = any length), or ValueError.

    Integer arrays are converted (so compiled kernels see float64 only); bool, complex,
    string and object arrays are rejected with their dtype named. A scalar is accepted
    for shape ``(1,)``. The message names ``what``, its coordinates ``names`` and, for
    2-D input, the first row with a non-finite entry.
    """
    if type(value) is np.ndarray:
        arr = value
    else:
        if isinstance(value, (list, tuple)):
            _reject_non_real_elements(value, what)
        elif isinstance(value, (bool, np.bool_, str, bytes, complex)) or value is None:
            raise ValueError(f"{what} must hold real numbers, got {value!r} "
                             f"({_type_name(value)})")
        arr = np.asarray(value)
    if arr.dtype.kind not in _REAL_KINDS:
        raise ValueError(f"{what} must hold real numbers, got {arr.tolist()!r} "
                         f"(dtype {arr.dtype})" if arr.size <= 8 else
                         f"{what} must hold real numbers, got an array of dtype {arr.dtype}")
    if arr.dtype != np.float64:
        arr = arr.astype(np.float64)
    if arr.ndim == 0 and shape == (1,):
        arr = arr.reshape(1)
    if arr.ndim != len(shape) or any(s != -1 and a != s for a, s in zip(arr.shape, shape)):
        dims = ", ".join("N" if s == -1 else str(s) for s in shape)
        want = f"({dims},)" if len(shape) == 1 else f"({dims})"
        label = f" ({', '.join(names)})" if names else ""
        raise ValueError(f"{what} must have shape {want}{label}, got shape {arr.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        if arr.ndim == 2:
            row = int(np.flatnonzero(~finite.all(axis=1))[0])
            raise ValueError(f"{what} must be finite: row {row} is {arr[row].tolist()}")
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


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
    """Return ``value`` as a finite float64 vector of length ``size`` or raise ValueError
    (:func:`real_array` with shape ``(size,)``)."""
    return real_array(value, what, (size,), names)


def params_dict(params: Any) -> dict[str, Any]:
    """Parameter dataclass -> plain dict (for JSON reports)."""
    return {f.name: getattr(params, f.name) for f in fields(params)}


def failed(size: int, reason: str, info: dict[str, Any] | None = None,
           t_stance: float = math.nan, t_flight: float = math.nan) -> Stride:
    """A failed stride: NaN state, the reason, and whatever facts are known."""
    return Stride(np.full(size, np.nan), reason, t_stance, t_flight, info or {})


def fail_overflowed_rows(code: np.ndarray, state: np.ndarray, t_flight: np.ndarray,
                         *joules: np.ndarray) -> None:
    """Mark successful batch rows whose info in joules overflowed as integration_failed.

    Kernels work per unit mass; the wrapper multiplies by the mass. A row that is finite
    per unit mass but infinite in joules met a non-finite number, so it fails, as the
    single-stride path does (``code``, ``state`` and ``t_flight`` are edited in place).
    """
    over = code == CODE_OK
    finite = np.ones(code.shape, dtype=bool)
    for q in joules:
        finite &= np.abs(q) < np.inf
    over &= ~finite
    if over.any():
        code[over] = CODE_INTEGRATION_FAILED
        state[over] = np.nan
        t_flight[over] = np.nan
