"""The hopper's parameters and the part shared by both vertical models (notes §2).

:class:`HopperParams` validates and stores the parameters. :class:`Hopper` is the
shared base: the section and action names, the input checks (``real_array`` /
``real_scalar``), the section energy, the assembly of :class:`Stride` and
:class:`StrideBatch` results, and the dispatch ``Hopper(params)`` → the class of the
vertical model and pitch control (see :mod:`slip_envs.models.hopper`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from slip_envs.models.base import (
    CODE_OK,
    FAILURE_CODES,
    Stride,
    real_array,
    real_scalar,
)

VERTICAL_MODES = ("impulse", "spring")
PITCH_CONTROLS = ("discrete", "continuous")

_F64 = "d"  # numpy dtype char of float64


def _param(owner: str, name: str, value: Any) -> float:
    """A finite real parameter as a float, or ValueError (also for ints too large for a
    float, which ``float()`` reports as OverflowError)."""
    try:
        return real_scalar(value, f"{owner}.{name}")
    except OverflowError:
        raise ValueError(f"{owner}.{name} must be a finite real number, got an integer "
                         f"too large for a float ({value!r:.40}...)") from None


def compiled_entry(dispatcher: Any, *example_args: Any) -> Any:
    """The compiled function of a numba ``dispatcher`` for float arguments, called
    without the dispatcher's per-call type resolution (~0.3-0.6 µs of the ~3 µs of a
    stride). Compiles (or loads from the cache) with ``example_args`` first; falls back
    to the dispatcher itself if numba offers no entry point."""
    dispatcher(*example_args)
    try:
        return dispatcher.overloads[dispatcher.signatures[-1]].entry_point
    except (AttributeError, IndexError, KeyError):  # pragma: no cover - numba internals
        return dispatcher


#: a batch runs on numba's threads only if its estimated work is at least this [µs]:
#: starting the threads costs ~10-50 µs, and on a machine shared with other jobs a
#: parallel region waits for its slowest thread
PARALLEL_MIN_WORK_US = 5000.0


def run_batch(kernel: Any, n_rows: int, row_cost_us: float, *args: Any) -> None:
    """Call a compiled ``prange`` batch ``kernel(*args)``: on all of numba's threads if
    ``n_rows`` rows of ``row_cost_us`` [µs] each make enough work, else on one thread
    (the results are the same bit for bit: every row is computed alone)."""
    if n_rows * row_cost_us >= PARALLEL_MIN_WORK_US:
        kernel(*args)
        return
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        kernel(*args)
    finally:
        numba.set_num_threads(threads)


def _finite_derived(owner: str, **values: float) -> None:
    """ValueError if a derived constant overflowed (or underflowed to 0) [any unit]."""
    for name, v in values.items():
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{owner}: the parameters give {name} = {v!r}, which must be "
                             f"finite and > 0; use less extreme values")


# ---------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class HopperParams:
    """Parameters of the 2-DOF vertical hopper (SI units; notes §2, §4.1).

    Attributes:
        m: body mass [kg].
        I: body pitch inertia about the COM [kg m^2].
        g: gravitational acceleration [m/s^2].
        f: leg force [N]. ``impulse``: the constant stance force (must exceed m g, or
            the hopper cannot leave the ground). ``spring``: the open-loop actuator
            force, on from maximum compression to liftoff (may be 0).
        contact_time: stance duration α [s] (``impulse`` only; unused in ``spring``
            mode, where the stance time follows from the dynamics).
        vertical: ``"impulse"`` (notes §2.2, default) or ``"spring"`` (notes §2.1/§4.1).
        omega_n: leg natural frequency ω_n = sqrt(k/m) [rad/s] (``spring``).
        zeta: leg damping ratio ζ in [0, 1) (``spring``; underdamped only).
        l0: leg rest length [m]: the COM height above the ground at touchdown and liftoff.
        pitch_control: ``"discrete"`` (action = Δx held through stance, notes §2.2)
            or ``"continuous"`` (Δx(t) = u + kp θ(t) + kd θ̇(t) in stance, notes §2.3).
        kp: continuous-control proportional gain [m/rad] (``continuous`` only).
        kd: continuous-control derivative gain [m s/rad] (``continuous`` only).

    Every field must be a real number (bools, strings and complex numbers are
    rejected; ints are stored as floats), finite, and the derived constants (T, f/m,
    ω_n², ...) must be finite: otherwise ValueError.

    Defaults: m = 1 kg and I = 0.5 kg m^2 as in the source's stability study,
    ω_n = 30 rad/s and ζ = 0.15 as in notes §4.1, f = 20 N and α = 0.1 s (so in
    ``impulse`` mode T = f α/(m g) ≈ 0.204 s and the duty factor is m g/f ≈ 0.49).
    """

    m: float = 1.0
    I: float = 0.5  # noqa: E741 (the notes' name)
    g: float = 9.81
    f: float = 20.0
    contact_time: float = 0.1
    vertical: str = "impulse"
    omega_n: float = 30.0
    zeta: float = 0.15
    l0: float = 1.0
    pitch_control: str = "discrete"
    kp: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        if self.vertical not in VERTICAL_MODES:
            raise ValueError(f"HopperParams.vertical must be one of {VERTICAL_MODES}, "
                             f"got {self.vertical!r}")
        if self.pitch_control not in PITCH_CONTROLS:
            raise ValueError(f"HopperParams.pitch_control must be one of {PITCH_CONTROLS}, "
                             f"got {self.pitch_control!r}")
        for name in ("m", "I", "g", "f", "contact_time", "omega_n", "zeta", "l0", "kp", "kd"):
            object.__setattr__(self, name, _param("HopperParams", name, getattr(self, name)))
        for name in ("m", "I", "g", "contact_time", "omega_n", "l0"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"HopperParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.zeta < 1.0:
            raise ValueError(f"HopperParams.zeta must be in [0, 1) (underdamped leg), "
                             f"got {self.zeta!r}")
        try:
            self._check_derived()
        except OverflowError:  # float ** float overflows with an exception, not inf
            raise ValueError("HopperParams: the parameters overflow a derived constant "
                             "(T, f/m, omega_n^2, ...); use less extreme values") from None

    def _check_derived(self) -> None:
        """The derived constants the model uses must be finite (and > 0)."""
        weight = self.m * self.g
        _finite_derived("HopperParams", **{"m*g": weight})
        if self.vertical == "impulse":
            if not self.f > weight:
                raise ValueError(
                    f"HopperParams.f must exceed m*g = {weight!r} N in 'impulse' mode "
                    f"(period T = f*alpha/(m*g) must exceed the contact time), got {self.f!r}")
            alpha = self.contact_time
            T = self.f * alpha / weight
            _finite_derived("HopperParams", **{
                "the period T = f*alpha/(m*g)": T, "the flight time T - alpha": T - alpha,
                "f/I": self.f / self.I, "f*alpha^2/I": self.f * alpha * alpha / self.I,
                "the liftoff speed g*(T - alpha)/2": 0.5 * self.g * (T - alpha)})
        else:
            if self.f < 0.0:
                raise ValueError(f"HopperParams.f must be >= 0 in 'spring' mode, got {self.f!r}")
            w2 = self.omega_n * self.omega_n
            _finite_derived("HopperParams", **{
                "omega_n^2": w2, "g/omega_n^2": self.g / w2,
                "m*omega_n^2*l0": self.m * w2 * self.l0,
                "the damped period": self.damped_period, "sqrt(g/l0)": math.sqrt(self.g / self.l0)})
            if not math.isfinite(self.f / self.m):
                raise ValueError(f"HopperParams: f/m = {self.f / self.m!r} must be finite")

    @classmethod
    def from_period(cls, period: float, duty: float, **kwargs: Any) -> "HopperParams":
        """Impulse-mode parameters for a hopping period T [s] and duty factor α/T (0, 1).

        As in the source's stability study: α = duty·T and f = (T/α) m g = m g/duty.
        Other fields (m, I, g, pitch_control, ...) pass through ``kwargs``.
        """
        period = _param("from_period", "period", period)
        duty = _param("from_period", "duty", duty)
        if not period > 0.0:
            raise ValueError(f"period must be finite and > 0 s, got {period!r}")
        if not 0.0 < duty < 1.0:
            raise ValueError(f"duty must be in (0, 1), got {duty!r}")
        if kwargs.pop("vertical", "impulse") != "impulse":
            raise ValueError("from_period builds 'impulse' params (the period is set by f, "
                             "alpha, m, g); spring-mode periods follow from the dynamics")
        m = _param("from_period", "m", kwargs.pop("m", cls.m))
        g = _param("from_period", "g", kwargs.pop("g", cls.g))
        return cls(m=m, g=g, f=m * g / duty, contact_time=duty * period,
                   vertical="impulse", **kwargs)

    @property
    def period(self) -> float:
        """Impulse mode: the hopping period T = f α/(m g) [s] (notes §2.2.4); NaN for spring."""
        if self.vertical != "impulse":
            return math.nan
        return self.f * self.contact_time / (self.m * self.g)

    @property
    def damped_period(self) -> float:
        """Damped natural period of the leg, 2π/(ω_n sqrt(1 − ζ²)) [s]."""
        return 2.0 * math.pi / (self.omega_n * math.sqrt(1.0 - self.zeta ** 2))


# ---------------------------------------------------------------------------------
# the shared part of the model
# ---------------------------------------------------------------------------------
class Hopper:
    """The 2-DOF vertical hopper (notes §2): ``Hopper(params)`` returns the model of
    ``params.vertical`` and ``params.pitch_control`` (see :mod:`slip_envs.models.hopper`).

    Section: liftoff (start of flight). ``action_names``: ("dx",), the foot placement
    [m] ahead of the COM (``continuous`` pitch control: the constant offset u of Δx(t)).

    ``stride(state, action, ground=0.0, record=False)``: one flight then one stance.
    ``Stride.info`` always holds dx [m], energy [J] (at the new section, relative to the
    new stance's ground), impulse = ∫F dt [N s], impulse_moment = ∫(t_s − τ)F dτ
    [N s^2], apex_height [m] (above the last stance's ground) and stride_length (0:
    the hopper hops in place). Every number of a successful stride is finite: a stride
    whose state or info overflows is ``integration_failed``.

    Energy is not conserved (the leg force does work, the damper dissipates), so
    ``conserves_energy`` is False and there is no ``energy_gradient`` / ``with_energy``:
    fixing the energy of a section state constrains nothing the stride keeps.
    """

    conserves_energy = False
    action_names: tuple[str, ...] = ("dx",)
    state_names: ClassVar[tuple[str, ...]] = ()
    #: (vertical, pitch_control) -> the class that implements it (filled by subclasses)
    _classes: ClassVar[dict[tuple[str, str], type[Hopper]]] = {}
    #: the (vertical, pitch_control) pairs a subclass implements
    modes: ClassVar[tuple[tuple[str, str], ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for mode in cls.__dict__.get("modes", ()):
            Hopper._classes[mode] = cls

    def __new__(cls, params: HopperParams | None = None) -> Hopper:
        if cls is Hopper:
            p = HopperParams() if params is None else params
            if not isinstance(p, HopperParams):
                raise ValueError(f"params must be a HopperParams, got {type(p).__name__}")
            key = (p.vertical, p.pitch_control)
            if key not in Hopper._classes:  # the subclasses register on import
                import slip_envs.models.hopper  # noqa: F401
            cls = Hopper._classes[key]
        return object.__new__(cls)

    def __init__(self, params: HopperParams | None = None) -> None:
        if params is None:
            params = HopperParams()
        if not isinstance(params, HopperParams):
            raise ValueError(f"params must be a HopperParams, got {type(params).__name__}")
        if (params.vertical, params.pitch_control) not in self.modes:
            raise ValueError(f"{type(self).__name__} implements {self.modes} "
                             f"(vertical, pitch_control), got ({params.vertical!r}, "
                             f"{params.pitch_control!r}); use Hopper(params)")
        self.params = params
        self._n = len(self.state_names)
        self._shape = (self._n,)
        self._weight_height = params.m * params.g * params.l0  # m g l0 [J]

    # ---- impulse-mode constants (NaN here; ImpulseHopper overrides) ---------------
    @property
    def period(self) -> float:
        """Impulse mode: stride period T = f α/(m g) [s]; NaN in spring mode."""
        return math.nan

    @property
    def flight_time(self) -> float:
        """Impulse mode: flight time T − α [s]; NaN in spring mode."""
        return math.nan

    @property
    def liftoff_speed(self) -> float:
        """Impulse mode: vertical liftoff speed g (T − α)/2 [m/s]; NaN in spring mode."""
        return math.nan

    # ---- energy --------------------------------------------------------------------
    def section_energy(self, y_dot: float, theta_dot: float) -> float:
        """½ m ẏ² + ½ I θ̇² + m g l0 [J] at liftoff (height l0 above the stance ground)."""
        p = self.params
        return 0.5 * p.m * y_dot * y_dot + 0.5 * p.I * theta_dot * theta_dot + self._weight_height

    def energy(self, state: Any) -> float:
        """Mechanical energy at the liftoff section [J]: ½ m ẏ² + ½ I θ̇² + m g l0.

        Not conserved (the leg force does work); reported for information.
        """
        x = self._read_state(state)
        return float(self.section_energy(self._liftoff_speed_of(x), x[1]))

    def _liftoff_speed_of(self, x: list[float]) -> float:
        raise NotImplementedError

    # ---- input checks ----------------------------------------------------------------
    def _read_state(self, state: Any) -> list[float]:
        """The section state as floats; ValueError (real_array) for anything but a finite
        real vector of the right length. Exact float64 arrays take a fast path."""
        if type(state) is np.ndarray and state.shape == self._shape and state.dtype.char == _F64:
            x = state.tolist()
            total = sum(x)
            if total - total == 0.0:  # all finite (NaN/inf, or a sum that overflows:
                return x              # real_array below tells them apart)
        return real_array(state, "state", self._shape, self.state_names).tolist()

    def _read_action(self, action: Any) -> float:
        """The action Δx [m] as a float (real_array rules; a scalar is accepted)."""
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.char == _F64:
            u = action.item()
            if u - u == 0.0:
                return u
        elif type(action) is float and math.isfinite(action):
            return action
        return float(real_array(action, "action", (1,), self.action_names)[0])

    def _read(self, state: Any, action: Any) -> tuple[list[float], float]:
        """(state, action) of a stride: :meth:`_read_state` and :meth:`_read_action`, with
        their fast paths inlined (this runs once per stride)."""
        if (type(state) is np.ndarray and state.shape == self._shape
                and state.dtype.char == _F64 and type(action) is np.ndarray
                and action.shape == (1,) and action.dtype.char == _F64):
            x = state.tolist()
            u = action.item()
            total = sum(x) + u
            if total - total == 0.0:
                return x, u
        return self._read_state(state), self._read_action(action)

    def _read_ground(self, ground: Any) -> float:
        if type(ground) is float and math.isfinite(ground):
            return ground
        return real_scalar(ground, "ground")

    def _read_batch(self, states: Any, actions: Any, grounds: Any
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, n) states, (N, 1) actions, (N,) grounds (zeros if None) as contiguous
        float64 arrays; ValueError naming the first bad row."""
        X = np.ascontiguousarray(real_array(states, "states", (-1, self._n), self.state_names))
        U = np.ascontiguousarray(real_array(actions, "actions", (-1, 1), self.action_names))
        n = X.shape[0]
        if U.shape[0] != n:
            raise ValueError(f"actions must have one row per state: {n} states, "
                             f"{U.shape[0]} actions")
        if grounds is None:
            G = np.zeros(n)
        else:
            G = np.ascontiguousarray(real_array(grounds, "grounds", (-1,)))
            if G.shape[0] != n:
                raise ValueError(f"grounds must have one entry per state: {n} states, "
                                 f"{G.shape[0]} grounds")
        return X, U, G

    # ---- results ---------------------------------------------------------------------
    @staticmethod
    def _stride(code: int, state: tuple[float, ...], t_stance: float, t_flight: float,
                info: dict[str, Any]) -> Stride:
        """A Stride from a kernel outcome (NaN state and t_flight on a failure)."""
        if code == CODE_OK:
            return Stride(np.array(state), None, t_stance, t_flight, info)
        return Stride(np.full(len(state), math.nan), FAILURE_CODES[code], t_stance,
                      math.nan, info)

    def __repr__(self) -> str:
        return f"Hopper({self.params!r})"
