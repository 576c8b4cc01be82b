"""SLIP: the spring-loaded inverted pendulum (docs/models.md, "SLIP"; notes §3.1).

A point mass m on a massless spring leg of stiffness k and rest length l0. In flight
the mass is ballistic. Touchdown happens when the hip height above the ground equals
l0·sin β while descending, β being the touchdown angle *from the ground* with the foot
ahead of the hip (β = π/2 is a vertical leg). Peers that measure from the vertical
(e.g. the vibly library's ``angle_of_attack``) use π/2 − β. Liftoff happens when the
leg is back at rest length while extending.

Stance is integrated in Cartesian coordinates relative to the foot (equivalent to the
polar equations of notes §3.1, l̈ = lθ̇² − (k/m)(l − l0) − g sin θ and
θ̈ = −(g cos θ + 2 l̇ θ̇)/l, without their trigonometry):

    r̈ = (k/m)(l0/|r| − 1) r − g ŷ,      r = (x, y) of the mass relative to the foot.

Flight is exact (closed form).

Sections:
- :class:`SLIP`, the apex section: state (y, vx), the apex height above the ground of
  the last stance [m] and the forward speed [m/s]. Energy ½ m vx² + m g y is conserved,
  so the 2-D apex map has a trivial multiplier 1.
- :class:`SLIPTouchdown`, the touchdown section (the source code's choice): state δ,
  the angle of the velocity below the horizontal at touchdown [rad], at a given
  touchdown speed v [m/s].

Outcomes (the failure vocabulary of ``slip_envs.models.base``; the first event in time
decides, exact ties in the order fell, reversed, liftoff):
- ``no_touchdown``: the apex is below ground + l0 sin β (the foot would start below the
  ground), or on the touchdown section the hip rises (δ < 0), or at the touchdown
  height the hip is not approaching the foot (l̇ ≥ 0: a massless leg cannot load);
- ``reversed``: vx ≤ 0 in stance, the touchdown instant included (an apex with vx ≤ 0
  is carried through its flight to touchdown like any other);
- ``fell``: the mass reaches the ground (y ≤ 0 relative to the foot, which is also
  where θ leaves (0, π)) or the leg collapses (l ≤ LEG_COLLAPSE·l0);
- ``no_liftoff``: stance still running at the stance time cap (t_stance = the cap);
- ``no_flight``: vy ≤ 0 at liftoff;
- ``integration_failed``: the integrator's error estimate (``_slip_kernels``) could not
  be brought under its tolerance by the bounded refinement, the energy check failed
  after its restarts, or numbers overflowed. It never stands for a physical outcome.
On a failure ``t_stance`` is the (located) time of the failure event after touchdown,
NaN when no stance began.

Integration (``_slip_kernels``): order-12 Gragg–Bulirsch–Stoer steps chosen from the
spring's period and the leg's sweep rate, each certified by the extrapolation error
estimate and refined where it is too large, an energy check per stance, and every
event located inside its step. The result agrees with a tight scipy reference to
better than 1e-9 over wide ranges of stiffness, speed, touchdown angle and drop
height, or the stride is ``integration_failed``. ``stride_batch`` runs N strides in
one compiled call, in parallel, each row bit-identical to ``stride``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from slip_envs.models._slip_kernels import (
    ApexStride,
    TouchdownStride,
    apex_batch,
    apex_stride_arrays,
    apex_stride_values,
    spring_step,
    stance_samples,
    touchdown_batch,
    touchdown_stride_values,
)
from slip_envs.models.base import (
    CODE_OK,
    FAILURE_CODES,
    Stride,
    StrideBatch,
    Trajectory,
    real_array,
    real_scalar,
)

if TYPE_CHECKING:
    from slip_envs.models.hybrid import HybridCycle

STANCE_CAP_HALF_PERIODS = 40.0  #: default stance time cap, in half periods: then no_liftoff
RECORD_SAMPLES = 60  #: samples per phase in record=True trajectories

_new_tuple = tuple.__new__  # a kernel result namedtuple from its plain tuple, no copy


@dataclass(frozen=True)
class SLIPParams:
    """SLIP parameters in SI units. Defaults: the human runner of Seyfarth et al. (2002).

    Attributes:
        m: mass [kg]. k: leg stiffness [N/m]. l0: leg rest length [m].
        g: gravitational acceleration [m/s²].
    """

    m: float = 80.0
    k: float = 20_000.0
    l0: float = 1.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("m", "k", "l0", "g"):
            value = getattr(self, name)
            try:
                v = real_scalar(value, f"SLIPParams.{name}")
            except OverflowError:  # an int too large for a float
                raise ValueError(f"SLIPParams.{name} must be a finite real number > 0, "
                                 f"got an integer too large for a float") from None
            if not v > 0.0:
                raise ValueError(f"SLIPParams.{name} must be finite and > 0, got {value!r}")
            object.__setattr__(self, name, v)
        scales = {"k/m": self.k / self.m, "k l0/(m g)": self.k * self.l0 / (self.m * self.g),
                  "g l0": self.g * self.l0, "g/l0": self.g / self.l0}
        for name, v in scales.items():
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SLIPParams out of range: {name} = {v!r} over- or "
                                 f"underflows (m={self.m!r}, k={self.k!r}, l0={self.l0!r}, "
                                 f"g={self.g!r})")

    @property
    def omega(self) -> float:
        """Natural frequency of the leg spring sqrt(k/m) [rad/s]."""
        return math.sqrt(self.k / self.m)

    @property
    def relative_stiffness(self) -> float:
        """k l0 / (m g), dimensionless (Blickhan; Seyfarth et al. 2002)."""
        return self.k * self.l0 / (self.m * self.g)


# --- the models -------------------------------------------------------------------
_ndarray = np.ndarray
_empty = np.empty
_F8 = np.dtype(np.float64)
_SHAPE1 = (1,)
_SHAPE2 = (2,)
_BETA_RANGE = "beta (touchdown angle from the ground) must be finite and in (0, pi) rad"


def _check_beta(beta: float, what: str = "action") -> None:
    if not 0.0 < beta < math.pi:
        raise ValueError(f"{_BETA_RANGE}, got {what} {beta!r}")


def _threads(threads: int | None) -> int | None:
    """Validate a thread count for stride_batch (None: numba's current setting)."""
    if threads is None:
        return None
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer)):
        raise ValueError(f"threads must be an int or None, got {threads!r}")
    n_max = numba.config.NUMBA_NUM_THREADS
    if not 1 <= threads <= n_max:
        raise ValueError(f"threads must be in [1, {n_max}] (numba's NUMBA_NUM_THREADS), "
                         f"got {threads}")
    return int(threads)


def _run_threads(threads: int | None, fn, *args) -> None:
    """Run ``fn(*args)`` with numba's thread count set to ``threads`` (then restored)."""
    if threads is None:
        fn(*args)
        return
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        fn(*args)
    finally:
        numba.set_num_threads(before)


def _batch_actions(actions: Any, n: int) -> np.ndarray:
    a = real_array(actions, "actions", (n, 1), ("beta",))
    bad = ~((a[:, 0] > 0.0) & (a[:, 0] < math.pi))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{_BETA_RANGE}: actions row {row} is {a[row].tolist()}")
    return a


class _SLIPBase:
    """What both SLIP sections share: parameters, integration step, time cap."""

    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, params: SLIPParams | None = None,
                 stance_time_cap: float | None = None) -> None:
        """``stance_time_cap`` [s]: a stance still running after it is ``no_liftoff``
        (default: STANCE_CAP_HALF_PERIODS half periods of the leg spring)."""
        if params is None:
            params = SLIPParams()
        if not isinstance(params, SLIPParams):
            raise ValueError(f"params must be a SLIPParams, got {type(params).__name__}")
        self.params = params
        self._w2 = params.k / params.m
        self._l0 = params.l0
        self._g = params.g
        self._m = params.m
        try:
            self._h = spring_step(params.omega, params.relative_stiffness)
        except OverflowError:
            self._h = math.nan
        if not (math.isfinite(self._h) and self._h > 0.0):
            raise ValueError(f"SLIPParams out of range: the integration step of {params!r} "
                             "over- or underflows")
        if stance_time_cap is None:
            stance_time_cap = STANCE_CAP_HALF_PERIODS * math.pi / params.omega
        cap = real_scalar(stance_time_cap, "stance_time_cap")
        if not cap > 0.0:
            raise ValueError(f"stance_time_cap must be a finite time > 0 s, got {cap!r}")
        self._t_cap = cap
        #: (m, w2, l0, g, spring step, stance time cap): the kernels' parameters
        self._kernel_params = (self._m, self._w2, self._l0, self._g, self._h, self._t_cap)

    @property
    def stance_time_cap(self) -> float:
        """The stance time cap [s]: a stance still running then is ``no_liftoff``."""
        return self._t_cap

    def _beta(self, action: Any) -> float:
        beta = float(real_array(action, "action", _SHAPE1, self.action_names)[0])
        _check_beta(beta)
        return beta

    def __getstate__(self):
        return {"params": self.params, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["stance_time_cap"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    def _trajectory(self, x_foot, y_foot, x_td, y_td, vx_td, vy_td, t_stance, t_before,
                    lo, t_after) -> Trajectory:
        """Dense samples: flight (before) → stance → flight (after), in the world frame
        with the foot at (x_foot, y_foot). ``x_td, y_td`` (touchdown) and ``lo`` (liftoff
        x, y, vx, vy) are relative to the foot. Columns x, y, vx, vy of the mass."""
        p = self.params
        n = RECORD_SAMPLES
        g = p.g
        ts, qs, phase = [], [], []
        # flight before touchdown, ending at the touchdown point
        tb = np.linspace(0.0, t_before, n) if t_before > 0 else np.zeros(1)
        tau = tb - t_before  # time relative to touchdown (<= 0)
        xb = x_foot + x_td + vx_td * tau
        yb = y_foot + y_td + vy_td * tau - 0.5 * g * tau**2
        ts.append(tb)
        qs.append(np.column_stack([xb, yb, np.full_like(tb, vx_td), vy_td - g * tau]))
        phase.append(np.zeros_like(tb))
        if t_stance > 0:
            st = stance_samples(x_td, y_td, vx_td, vy_td, t_stance, n, self._w2, p.l0, g)
            st = st.copy()
            st[:, 0] += x_foot
            st[:, 1] += y_foot
            ts.append(t_before + np.linspace(0.0, t_stance, n + 1))
            qs.append(st)
            phase.append(np.ones(n + 1))
        x_lo, y_lo, vx_lo, vy_lo = lo
        ta = np.linspace(0.0, t_after, n)
        ts.append(t_before + t_stance + ta)
        qs.append(np.column_stack([x_foot + x_lo + vx_lo * ta,
                                   y_foot + y_lo + vy_lo * ta - 0.5 * g * ta**2,
                                   np.full_like(ta, vx_lo), vy_lo - g * ta]))
        phase.append(np.zeros_like(ta))
        traj = Trajectory(t=np.concatenate(ts), q=np.concatenate(qs),
                          names=("x", "y", "vx", "vy"), phase=np.concatenate(phase),
                          foot=(float(x_foot), float(y_foot)),
                          events={"touchdown": float(t_before),
                                  "liftoff": float(t_before + t_stance)})
        traj.ground = float(y_foot)
        return traj


class SLIP(_SLIPBase):
    """SLIP on the apex section: state (y, vx), action (beta,).

    ``stride(state, action, ground=0.0)`` runs apex → touchdown → stance → liftoff →
    apex. ``ground`` is the height [m] of the next stance's ground relative to the
    ground that ``state``'s y is measured from; the returned y is measured from the
    new stance's ground. ``info`` (success) holds ``stride_length`` [m], ``energy`` [J]
    (relative to the new ground), ``t_fall`` [s] (apex to touchdown) and ``stance_end``
    (x, y, vx, vy) of the mass relative to the foot at liftoff [m, m/s]. On a failure
    ``info`` keeps ``t_fall`` once the touchdown height was reached and ``stance_end``
    (the state at the failure event) once a stance began.

    Abilities (``slip_envs.models.base``): ``energy_gradient``, ``with_energy``,
    ``nominal_state``, ``linearize`` (exact, by variational equations) and
    ``stride_batch``; ``hybrid_phases`` (``slip_envs.models.hybrid``).
    """

    state_names = ("y", "vx")

    def energy(self, state: Any) -> float:
        """Mechanical energy ½ m vx² + m g y [J] of an apex state."""
        y, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        return 0.5 * self.params.m * vx * vx + self.params.m * self.params.g * y

    def energy_gradient(self, state: Any) -> np.ndarray:
        """dE/d(y, vx) = (m g [J/m], m vx [J s/m]) at an apex state."""
        _, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        return np.array([self.params.m * self.params.g, self.params.m * vx])

    def with_energy(self, state: Any, energy: float, index: int) -> np.ndarray:
        """``state`` with y (index 0) or vx (index 1) changed so that its energy is
        ``energy`` [J]. For vx the root with the sign of the given vx is taken (+ for
        vx = 0); ValueError if the energy is below m g y (no real vx)."""
        y, vx = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        e = real_scalar(energy, "energy")
        p = self.params
        if isinstance(index, (bool, np.bool_)) or index not in (0, 1):
            raise ValueError(f"index must be 0 (y) or 1 (vx), got {index!r}")
        if index == 0:
            return np.array([(e - 0.5 * p.m * vx * vx) / (p.m * p.g), vx])
        ke = e - p.m * p.g * y
        if ke < 0.0:
            raise ValueError(f"energy {e} J is below m g y = {p.m * p.g * y} J at the apex "
                             f"height y = {y} m: no real forward speed")
        speed = math.sqrt(2.0 * ke / p.m)
        return np.array([y, -speed if vx < 0.0 else speed])

    def state_from_energy(self, y: float, energy: float) -> np.ndarray:
        """The apex state (y, vx > 0) with the given height [m] and energy [J]
        (:meth:`with_energy` on vx); ValueError if no forward speed is left."""
        state = self.with_energy(np.array([real_scalar(y, "y"), 1.0]), energy, 1)
        if not state[1] > 0.0:
            raise ValueError(f"energy {energy} J is too low for an apex at y = {y} m")
        return state

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference gait: the stable periodic apex state at β = NOMINAL_BETA (68°)
        on the energy shell of an apex at NOMINAL_APEX l0 with speed
        NOMINAL_FROUDE_SPEED sqrt(g l0) (for the default human runner: the energy of
        (1 m, 5 m/s), 1784.8 J). Found by a scan of the shell and a bracketed search,
        to |P(y) − y| <= 1e-13 l0. For the default parameters it is
        y = 0.940267 m, vx = 5.115854 m/s (non-trivial multiplier −0.161).
        Returns (state, action)."""
        return _nominal_apex(self)

    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(x, u), dP/dx (2×2), dP/du (2×1)): the next apex and the exact Jacobians of
        the apex map (variational equations through stance with the event-time
        corrections; ``slip_envs.models._slip_variational``). ValueError at a failed
        stride."""
        from slip_envs.models._slip_variational import linearize_apex

        return linearize_apex(self, state, action, ground)

    def hybrid_phases(self, ground: float = 0.0) -> "HybridCycle":
        """The apex stride as hybrid phases (fall, stance, rise) for multiple shooting and
        collocation (``slip_envs.models.hybrid``; ``_slip_phases`` describes them);
        ``ground`` [m] as in :meth:`stride`."""
        from slip_envs.models._slip_phases import apex_cycle

        return apex_cycle(self, real_scalar(ground, "ground"))

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One apex-to-apex stride. Failures are data (``Stride.failure``).

        Fast path: float64 arrays and a float ground go straight to the compiled
        kernel (which checks finiteness, shapes and the range of beta); anything else
        is converted and checked first (:func:`~slip_envs.models.base.real_array`)."""
        if type(ground) is not float:
            ground = real_scalar(ground, "ground")
        new_state = _empty(2)
        m, w2, l0, g, h_spring, t_cap = self._kernel_params
        try:
            fields = apex_stride_arrays(state, action, ground, m, w2, l0, g, h_spring, t_cap,
                                        new_state)
        except TypeError:  # not float64 arrays: convert (ints) or reject (bool, str, ...)
            fields = self._converted(state, action, ground)
            converted = _new_tuple(ApexStride, fields)
            new_state[0] = converted.y
            new_state[1] = converted.vx
        # The ApexStride fields by name, unpacked in the namedtuple's order: rebuilding
        # the namedtuple and reading its attributes would cost 5 % of a stride here.
        # (tests/test_slip_batch.py checks the two readings agree field by field.)
        (code, _y, _vx, t_stance, t_flight, stride_length, energy, t_fall, stance_end,
         _refinements) = fields
        if code != CODE_OK:
            return self._failed(_new_tuple(ApexStride, fields), state, action, ground)
        info = {"stride_length": stride_length, "energy": energy, "t_fall": t_fall,
                "stance_end": stance_end}
        traj = None
        if record:
            traj = self._record(_new_tuple(ApexStride, fields), state, action, ground)
        return Stride(new_state, None, t_stance, t_flight, info, traj)

    def _converted(self, state: Any, action: Any, ground: float) -> tuple:
        y0, vx0 = real_array(state, "state", _SHAPE2, self.state_names).tolist()
        beta = self._beta(action)
        return apex_stride_values(y0, vx0, beta, ground, self._m, self._w2, self._l0,
                                  self._g, self._h, self._t_cap)

    def _failed(self, r: ApexStride, state: Any, action: Any, ground: float) -> Stride:
        if r.code < 0:  # bad input: let the checks name it
            real_array(state, "state", _SHAPE2, self.state_names)
            self._beta(action)
            real_scalar(ground, "ground")
            raise AssertionError(f"kernel input code {r.code} without a bad input")
        info = {}
        if not math.isnan(r.t_fall):
            info["t_fall"] = r.t_fall
        if not math.isnan(r.t_stance):
            info["stance_end"] = r.stance_end
        return Stride(np.full(2, np.nan), FAILURE_CODES[r.code], r.t_stance, math.nan, info)

    def _record(self, r: ApexStride, state: Any, action: Any, ground: float) -> Trajectory:
        p = self.params
        vx0 = float(real_array(state, "state", _SHAPE2, self.state_names)[1])
        beta = self._beta(action)
        sb, cb = math.sin(beta), math.cos(beta)
        return self._trajectory(
            x_foot=vx0 * r.t_fall + p.l0 * cb, y_foot=ground, x_td=-p.l0 * cb,
            y_td=p.l0 * sb, vx_td=vx0, vy_td=-p.g * r.t_fall, t_stance=r.t_stance,
            t_before=r.t_fall, lo=r.stance_end, t_after=r.t_flight - r.t_fall)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None, *,
                     threads: int | None = None) -> StrideBatch:
        """N apex strides in one compiled call, parallel over rows (numba ``prange``).

        Args:
            states: (N, 2) apex states (y [m], vx [m/s]).
            actions: (N, 1) touchdown angles beta [rad] in (0, pi).
            grounds: (N,) next-ground heights [m] (as ``stride``'s ``ground``), or None
                for flat ground.
            threads: numba threads for this call (None: numba's setting,
                ``numba.get_num_threads()``); 1 runs it on one thread.

        Returns a :class:`StrideBatch` whose every row is bit-identical to ``stride`` on
        the same inputs. ``info`` keys (arrays of length N, NaN where unknown):
        ``stride_length`` [m], ``energy`` [J] (of the next apex, relative to the new
        ground), ``t_fall`` [s], ``stance_end`` (N, 4) (x, y, vx, vy relative to the foot
        at liftoff or at the failure event) and ``refinements`` (int: step halvings and
        stance restarts the integrator needed; 0 for ordinary strides).
        Bad input (NaN, wrong shape, beta outside (0, pi), bools, strings) is a
        ValueError for the whole batch naming the first offending row.
        """
        s = real_array(states, "states", (-1, 2), self.state_names)
        n = s.shape[0]
        a = _batch_actions(actions, n)
        gr = np.zeros(n) if grounds is None else real_array(grounds, "grounds", (n,))
        s, a, gr = (np.ascontiguousarray(v) for v in (s, a, gr))
        out_state = np.empty((n, 2))
        code = np.empty(n, dtype=np.int64)
        t_stance, t_flight, length, energy, t_fall = (np.empty(n) for _ in range(5))
        end = np.empty((n, 4))
        refinements = np.empty(n, dtype=np.int64)
        _run_threads(_threads(threads), apex_batch, s, a, gr, self._m, self._w2, self._l0,
                     self._g, self._h, self._t_cap, out_state, code, t_stance, t_flight,
                     length, energy, t_fall, end, refinements)
        return StrideBatch(out_state, code, t_stance, t_flight,
                           {"stride_length": length, "energy": energy, "t_fall": t_fall,
                            "stance_end": end, "refinements": refinements})


class SLIPTouchdown(_SLIPBase):
    """SLIP on the touchdown section at a fixed touchdown speed: state (delta,).

    delta is the angle of the velocity below the horizontal at touchdown [rad]; the
    touchdown speed ``speed`` [m/s] is the same every stride on flat ground (energy
    conservation). This is the section of the notes' source code. ``info`` (success):
    ``stride_length`` [m], ``energy`` [J], ``stance_end`` (liftoff state relative to the
    foot). Abilities: ``nominal_state``, ``linearize``, ``stride_batch``,
    ``hybrid_phases``.
    """

    state_names = ("delta",)
    #: the section fixes the touchdown speed, so the 1-D state has no energy direction
    #: (no trivial multiplier): energy is a parameter of the section, not a state function
    conserves_energy = False

    def __init__(self, params: SLIPParams | None = None, speed: float = 5.0,
                 stance_time_cap: float | None = None) -> None:
        super().__init__(params, stance_time_cap)
        v = real_scalar(speed, "speed")
        if not v > 0.0:
            raise ValueError(f"speed must be a finite touchdown speed > 0 m/s, got {speed!r}")
        self.speed = v

    def __getstate__(self):
        return {"params": self.params, "speed": self.speed, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["speed"], d["stance_time_cap"])

    def energy(self, state: Any, beta: float) -> float:
        """Energy [J] of the gait at touchdown, hip at l0 sin(beta) above the ground:
        ½ m v² + m g l0 sin(beta). It depends on the action, not on the state δ."""
        p = self.params
        return 0.5 * p.m * self.speed**2 + p.m * p.g * p.l0 * math.sin(
            real_scalar(beta, "beta"))

    @staticmethod
    def _flat(ground: Any) -> None:
        if real_scalar(ground, "ground") != 0.0:
            raise ValueError("SLIPTouchdown is defined on flat ground only: ground must be 0, "
                             f"got {ground!r}")

    def nominal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The stable periodic touchdown angle δ in (0, π/2) at β = NOMINAL_BETA (68°)
        for this model's touchdown speed (for the default 5 m/s: δ = 0.116707 rad);
        ValueError if the map has none. Returns (state, action)."""
        return _nominal_touchdown(self)

    def linearize(self, state: Any, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(δ, β), dP/dδ (1×1), dP/dβ (1×1)), exact (variational equations).
        ValueError at a failed stride."""
        from slip_envs.models._slip_variational import linearize_touchdown

        self._flat(ground)
        return linearize_touchdown(self, state, action)

    def hybrid_phases(self, ground: float = 0.0) -> "HybridCycle":
        """The touchdown stride as hybrid phases (stance, flight) for multiple shooting
        and collocation (``slip_envs.models.hybrid``, ``_slip_phases``); flat ground only
        (ValueError otherwise)."""
        from slip_envs.models._slip_phases import touchdown_cycle

        self._flat(ground)
        return touchdown_cycle(self)

    def stride(self, state: Any, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        """One touchdown-to-touchdown stride on flat ground."""
        if type(ground) is not float or ground != 0.0:
            self._flat(ground)
        if type(state) is _ndarray and state.dtype is _F8 and state.shape == _SHAPE1:
            delta = state.item()
        else:
            delta = float(real_array(state, "state", _SHAPE1, self.state_names)[0])
        if type(action) is _ndarray and action.dtype is _F8 and action.shape == _SHAPE1:
            beta = action.item()
        else:
            beta = self._beta(action)
        r = _new_tuple(TouchdownStride, touchdown_stride_values(
            delta, self.speed, beta, self._w2, self._l0, self._g, self._h, self._t_cap))
        if r.code != CODE_OK:
            if r.code < 0:  # bad input: let the checks name it
                real_array([delta], "state", _SHAPE1, self.state_names)
                real_scalar(beta, "beta")
                _check_beta(beta)
            info = {} if math.isnan(r.t_stance) else {"stance_end": r.stance_end}
            return Stride(np.full(1, np.nan), FAILURE_CODES[r.code], r.t_stance, math.nan,
                          info)
        info = {"stride_length": r.stride_length, "energy": self.energy(None, beta),
                "stance_end": r.stance_end}
        traj = None
        if record:
            p = self.params
            sb, cb = math.sin(beta), math.cos(beta)
            traj = self._trajectory(
                x_foot=p.l0 * cb, y_foot=0.0, x_td=-p.l0 * cb, y_td=p.l0 * sb,
                vx_td=self.speed * math.cos(delta), vy_td=-self.speed * math.sin(delta),
                t_stance=r.t_stance, t_before=0.0,
                lo=r.stance_end, t_after=r.t_flight)
        return Stride(np.array((r.delta,)), None, r.t_stance, r.t_flight, info, traj)

    def stride_batch(self, states: Any, actions: Any, grounds: Any = None, *,
                     threads: int | None = None) -> StrideBatch:
        """N touchdown strides in one compiled call, parallel over rows.

        ``states`` (N, 1) δ [rad], ``actions`` (N, 1) β [rad], ``grounds`` None or all 0
        (flat ground only); ``threads`` as :meth:`SLIP.stride_batch`. Rows are
        bit-identical to ``stride``. ``info`` keys: ``stride_length`` [m], ``energy`` [J],
        ``stance_end`` (N, 4), ``refinements``.
        """
        s = real_array(states, "states", (-1, 1), self.state_names)
        n = s.shape[0]
        a = _batch_actions(actions, n)
        if grounds is not None:
            gr = real_array(grounds, "grounds", (n,))
            if (gr != 0.0).any():
                row = int(np.flatnonzero(gr != 0.0)[0])
                raise ValueError("SLIPTouchdown is defined on flat ground only: grounds must "
                                 f"be 0, row {row} is {gr[row]!r}")
        s, a = np.ascontiguousarray(s), np.ascontiguousarray(a)
        out_state = np.empty((n, 1))
        code = np.empty(n, dtype=np.int64)
        t_stance, t_flight, length = (np.empty(n) for _ in range(3))
        end = np.empty((n, 4))
        refinements = np.empty(n, dtype=np.int64)
        _run_threads(_threads(threads), touchdown_batch, s, a, self.speed, self._w2,
                     self._l0, self._g, self._h, self._t_cap, out_state, code, t_stance,
                     t_flight, length, end, refinements)
        p = self.params
        energy = 0.5 * p.m * self.speed**2 + p.m * p.g * p.l0 * np.sin(a[:, 0])
        energy[code != CODE_OK] = np.nan
        return StrideBatch(out_state, code, t_stance, t_flight,
                           {"stride_length": length, "energy": energy, "stance_end": end,
                            "refinements": refinements})


# --- the reference gait ---------------------------------------------------------------
NOMINAL_BETA = math.radians(68.0)  #: touchdown angle of the reference gait [rad]
NOMINAL_APEX = 1.0  #: the reference energy is that of an apex at this height [l0] ...
NOMINAL_FROUDE_SPEED = 5.0 / math.sqrt(9.81)  #: ... and this speed [sqrt(g l0)]
NOMINAL_GRID = 60  #: apex heights scanned on the energy shell for periodic gaits
NOMINAL_MAX_ITER = 80  #: iterations of the bracketed root search (Illinois)
NOMINAL_TOL = 1e-13  #: |P(y) - y| / l0 accepted by the search
NOMINAL_FD_STEP = 1e-6  #: relative step of the multiplier's difference quotient


def _bracketed_root(fn, a: float, b: float, fa: float, fb: float) -> float:
    """A root of ``fn`` in [a, b], fa and fb of opposite signs: the Illinois variant of
    false position (Dahlquist & Björck), which keeps the bracket."""
    side = 0
    for _ in range(NOMINAL_MAX_ITER):
        c = (a * fb - b * fa) / (fb - fa)
        fc = fn(c)
        if not math.isfinite(fc):
            return math.nan
        if abs(fc) <= NOMINAL_TOL:
            return c
        if fc * fb > 0.0:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return math.nan


def _periodic_root(residual, lo: float, hi: float, what: str) -> float:
    """The stable zero of ``residual`` (P(x) - x of a 1-D map) in (lo, hi) found by a
    scan and a bracketed search, or the first zero if none is stable."""
    grid = np.linspace(lo, hi, NOMINAL_GRID)
    values = [residual(v) for v in grid]
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:]):
        if math.isfinite(fa) and math.isfinite(fb) and fa * fb < 0.0:
            root = _bracketed_root(residual, a, b, fa, fb)
            if math.isfinite(root):
                roots.append(root)
    if not roots:
        raise ValueError(f"no periodic gait at beta = 68 deg: {what}")
    for root in roots:
        h = NOMINAL_FD_STEP * max(abs(root), 1.0)
        multiplier = 1.0 + (residual(root + h) - residual(root - h)) / (2.0 * h)
        if abs(multiplier) < 1.0:
            return root
    return roots[0]


def _nominal_apex(model: SLIP) -> tuple[np.ndarray, np.ndarray]:
    p = model.params
    action = np.array([NOMINAL_BETA])
    energy = p.m * p.g * p.l0 * (NOMINAL_APEX + 0.5 * NOMINAL_FROUDE_SPEED**2)

    def residual(y: float) -> float:
        try:
            x = model.state_from_energy(y, energy)
        except ValueError:
            return math.nan
        s = model.stride(x, action)
        return (s.state[0] - y) / p.l0 if s.failure is None else math.nan

    # apex heights from the touchdown height to (almost) all the energy in height
    lo = p.l0 * math.sin(NOMINAL_BETA)
    hi = energy / (p.m * p.g)
    y = _periodic_root(residual, lo + 1e-9 * (hi - lo), hi - 1e-6 * (hi - lo),
                       f"the apex map of {p!r} has no fixed point on its energy shell")
    return model.state_from_energy(y, energy), action


def _nominal_touchdown(model: SLIPTouchdown) -> tuple[np.ndarray, np.ndarray]:
    action = np.array([NOMINAL_BETA])

    def residual(d: float) -> float:
        s = model.stride(np.array([d]), action)
        return s.state[0] - d if s.failure is None else math.nan

    d = _periodic_root(residual, 0.0, 0.5 * math.pi,
                       f"the touchdown map at speed {model.speed} m/s has no fixed point")
    return np.array([d]), action
