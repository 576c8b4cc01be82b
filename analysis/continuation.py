"""Pseudo-arclength continuation of branches of periodic gaits (notes §1.3.2, §6.1).

A periodic gait is a fixed point x* = P(x*, u; p) of the return map, and as one
parameter p varies the fixed points form curves, *branches*. Solving cell by cell on
a grid (:mod:`slip_envs.analysis.sweeps`) misses gaits close to a fold, where the
stable and the unstable branch merge and the residual P(x) - x barely changes sign.
:func:`continue_branch` follows a branch instead:

* **Unknowns.** w = (z, p): the free section coordinates z (on an energy level one
  coordinate is computed from the energy and dropped, as in
  :func:`slip_envs.analysis.fixed_points.find_fixed_point`) and the parameter p.
* **Predictor / corrector.** From a point w_k with unit tangent t_k (the null vector of
  [dF/dz, dF/dp], oriented like the previous one), the predictor is w_k + ds t_k and
  Newton solves {F(w) = 0, t_k . (w - w_pred) = 0} (Keller's pseudo-arclength
  condition), so a fold — where p turns back — is passed like any other point. Lengths
  are measured in scaled units: each state coordinate by max(|x_i|, 1) and p by the
  parameter's ``scale``.
* **Convergence.** The corrector stops when the solved rows of P^n(x) - x are below
  ``tol`` (scaled like the residual of ``find_fixed_point``), or when its Newton step
  has stalled at the noise floor within ``STALL_FACTOR`` of ``tol``; each point reports
  the residual of every coordinate.
* **Step control.** ds grows by ``STEP_GROW`` after an easy corrector (<= ``EASY_ITER``
  iterations), shrinks by ``STEP_SHRINK`` after a hard one, and is halved on a failed
  corrector or a tangent that turned more than ``MAX_TURN``; below ``min_step`` the
  branch ends (usually at the edge of the strides' domain).
* **Bifurcations.** With mu the nontrivial multipliers (the energy multiplier set apart
  by :func:`slip_envs.analysis.stability.classify_multipliers`), the test functions
  phi_fold = prod(mu - 1) and phi_flip = prod(mu + 1) change sign where a multiplier
  passes +1 or -1. A sign change of phi_fold with a sign change of dp/ds is a
  **fold** (saddle-node); without one, a **branch point**; a sign change of phi_flip
  is a **flip** (period doubling). A change in the number of complex multipliers
  outside the unit circle is a **Neimark-Sacker** point. Each is located by the
  Illinois (regula falsi) method along the arclength between the two points around
  it, until the parameter is known to ``locate_tol`` (default 1e-9, relative to
  max(1, |p|)).
* **Branch switching.** At a flip the period-2 orbit is born: it is a branch of fixed
  points of P o P (:class:`IteratedMap`) crossing the period-1 branch there with the
  flip's eigenvector v (J v = -v) as tangent. It is started by Newton on
  {P(P(x)) - x = 0, v . (z - z_flip) = eps} and continued like any branch (its
  multipliers are those of P o P).

Naming the parameter (:func:`resolve_parameter`). A string names an action coordinate
(``"beta"`` or ``"action:beta"``), a field of ``model.params`` (``"k"`` or
``"params:k"``; the model is rebuilt with the new parameters), or ``"energy"`` (the
energy level). Anything else is a :class:`Parameter` whose ``build(value)`` returns
the :class:`Setting` (model, action, policy, energy) at that value: e.g. the source's
g~ through the dimensionless helpers, or a hip gain of a policy. Example::

    from slip_envs.analysis import continue_branch
    from slip_envs.models.slip import SLIP
    model = SLIP()                                  # k = 20 kN/m, m = 80 kg, l0 = 1 m
    E = 80 * 9.81 * 1.0 + 0.5 * 80 * 5.0**2         # 1 m apex at 5 m/s [J]
    br = continue_branch(model, [0.97, 5.1], "beta", action=[1.19], energy=E,
                         bounds=(1.10, 1.30), direction="both")
    [(b.kind, math.degrees(b.value)) for b in br.bifurcations]   # fold 66.3055, flip 68.8536
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np

from slip_envs.analysis.fixed_points import _Problem, energy_gradient, scaled_residual
from slip_envs.analysis.linearize import linearize, policy_action, policy_jacobian
from slip_envs.analysis.stability import classify_multipliers
from slip_envs.models.base import Model, Stride

#: default first step [scaled arclength]
DEFAULT_STEP = 0.01
#: default largest step [scaled arclength]
DEFAULT_MAX_STEP = 0.05
#: default smallest step before the branch ends [scaled arclength]
DEFAULT_MIN_STEP = 1e-7
#: default cap on the number of branch points
DEFAULT_MAX_POINTS = 400
#: default corrector tolerance on the scaled residual max|P(x) - x| / max(1, max|x|)
DEFAULT_TOL = 1e-10
#: default location tolerance of bifurcations, relative to max(1, |p|)
DEFAULT_LOCATE_TOL = 1e-9
#: corrector Newton iterations before a step is refused
CORRECTOR_MAX_ITER = 10
#: a corrector that converged in at most this many iterations lets the step grow
EASY_ITER = 3
#: a corrector needing at least this many iterations shrinks the step
HARD_ITER = 6
STEP_GROW = 1.5  #: step growth factor after an easy corrector
STEP_SHRINK = 0.6  #: step shrink factor after a hard corrector
#: largest angle between consecutive tangents [rad]; more halves the step (branch jumping)
MAX_TURN = 0.5
#: relative step of the central difference dF/dp, times the parameter scale
PARAM_FD_STEP = 1e-6
#: chord iterations keep their Jacobian while the residual shrinks at least by this factor
CHORD_RATIO = 0.1
#: a Newton step with a fresh Jacobian must shrink the residual at least by this factor
NEWTON_CONTRACTION = 0.5
#: shooting problems kept per family (p and p +/- h of the last Jacobians)
PROBLEM_CACHE = 6
#: the corrector gives up when its residual grew this many times in a row
DIVERGED_GROWTHS = 2
#: Illinois iterations when locating a bifurcation
LOCATE_MAX_ITER = 80
#: scaled size of the first step off the period-1 branch onto the period-2 branch
SWITCH_OFFSET = 2e-3
#: smallest scaled distance between the two points of a period-2 orbit (else it is the
#: period-1 orbit found again)
PERIOD2_MIN_SPLIT = 1e-6
#: |Im mu| above which a multiplier counts as complex (Neimark-Sacker detection)
COMPLEX_TOL = 1e-9
#: a corrector whose Newton step fell below this [scaled] has reached the noise floor ...
STALL_STEP = 1e-12
#: ... and is accepted if its residual is within this factor of ``tol``
STALL_FACTOR = 100.0
#: scaled distance under which a state lies on a branch (between two of its points)
ON_BRANCH_TOL = 1e-4
#: ... and within which an interpolated state is solved and compared (``on_branches``)
ON_BRANCH_COARSE = 0.05
#: a located bifurcation also needs its arclength bracket below this [scaled]
SIGMA_TOL = 1e-7


# --- naming the parameter -----------------------------------------------------------------
@dataclass(frozen=True)
class Setting:
    """Everything that defines one return map of the family at one parameter value.

    ``model``; ``action`` (held action, None under a policy); ``policy`` (callable
    obs -> action for the closed loop, or None); ``energy`` (the level set E(x) = energy
    [J] for an energy-conserving model, or None)."""

    model: Model
    action: Any = None
    policy: Callable[[np.ndarray], Any] | None = None
    energy: float | None = None


@dataclass(frozen=True)
class Parameter:
    """A one-parameter family of return maps.

    Attributes:
        name: the parameter's name (for reports and plots).
        value: its value at the start of the branch.
        build: value -> :class:`Setting` of the map at that value.
        unit: its unit (e.g. "rad", "N/m", "J", "1").
        scale: its typical size, the unit of the scaled arclength (default max(|value|, 1e-12)).
    """

    name: str
    value: float
    build: Callable[[float], Setting]
    unit: str = ""
    scale: float | None = None

    def arc_scale(self) -> float:
        if self.scale is not None:
            return float(self.scale)
        return max(abs(float(self.value)), 1e-12)


def _rebuilder(model: Model) -> Callable[[Any], Model]:
    """params -> the same kind of model with these parameters.

    Through the model's pickling state when it holds ``params`` and the class restores
    itself with ``__setstate__`` (every other constructor argument is kept), else the
    constructor with the parameters alone. The caller checks the rebuild reproduces
    the model (:func:`params_parameter`)."""
    cls = type(model)
    state = model.__getstate__()
    restores = any("__setstate__" in vars(c) for c in cls.__mro__)
    if isinstance(state, dict) and "params" in state and restores:
        def rebuild(params: Any) -> Model:
            new = cls.__new__(cls)
            new.__setstate__({**state, "params": params})
            return new
        return rebuild
    return lambda params: cls(params)


def action_parameter(setting: Setting, name: str | int) -> Parameter:
    """The action coordinate ``name`` (held action; not under a policy)."""
    model = setting.model
    if setting.policy is not None:
        raise ValueError("an action coordinate cannot be the parameter under a policy "
                         "(the policy sets the action); use a Parameter with a build "
                         "function that changes the policy")
    names = tuple(model.action_names)
    if isinstance(name, str):
        if name not in names:
            raise ValueError(f"unknown action coordinate {name!r}; expected one of {list(names)}")
        i = names.index(name)
    else:
        i = int(name)
        if not 0 <= i < len(names):
            raise ValueError(f"action index {i} out of range [0, {len(names)})")
    u0 = np.atleast_1d(np.asarray(setting.action, dtype=np.float64)).reshape(-1).copy()

    def build(v: float) -> Setting:
        u = u0.copy()
        u[i] = v
        return replace(setting, action=u)

    return Parameter(names[i], float(u0[i]), build, "")


def params_parameter(setting: Setting, name: str,
                     rebuild: Callable[[Any], Model] | None = None,
                     check_state: Any = None) -> Parameter:
    """The field ``name`` of ``model.params`` (a dataclass); the model is rebuilt for
    each value by ``rebuild(params)`` (default: :func:`_rebuilder`). With
    ``check_state``, the rebuilt model at the start value must reproduce the model's
    stride from that state bit for bit (ValueError otherwise: pass ``rebuild``)."""
    model = setting.model
    params = model.params
    if not (is_dataclass(params) and name in {f.name for f in fields(params)}):
        raise ValueError(f"{name!r} is not a field of {type(params).__name__}")
    value = getattr(params, name)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"params field {name!r} is not a real number ({value!r})")
    rb = rebuild or _rebuilder(model)

    def build(v: float) -> Setting:
        return replace(setting, model=rb(replace(params, **{name: float(v)})))

    if check_state is not None:
        x = np.asarray(check_state, dtype=np.float64)
        u = (policy_action(setting.policy, x) if setting.policy is not None
             else setting.action)
        a = model.stride(x, u)
        b = build(float(value)).model.stride(x, u)
        if not (a.failure == b.failure and np.array_equal(np.asarray(a.state),
                                                           np.asarray(b.state), equal_nan=True)):
            raise ValueError(
                f"rebuilding {type(model).__name__} with new {type(params).__name__} does not "
                f"reproduce the model (constructor arguments besides the parameters are "
                f"lost); pass rebuild= or a Parameter whose build function makes the model")
    return Parameter(name, float(value), build, "")


def energy_parameter(setting: Setting) -> Parameter:
    """The energy level E [J] of an energy-conserving model."""
    if setting.energy is None:
        raise ValueError("continuing in the energy needs energy= (the start's level)")
    return Parameter("energy", float(setting.energy),
                     lambda v: replace(setting, energy=float(v)), "J")


def resolve_parameter(setting: Setting, parameter: str | Parameter,
                      start: Any = None) -> Parameter:
    """A :class:`Parameter` from a name (module docstring) or a Parameter itself
    (``start``: a state on which a rebuilt model is checked, :func:`params_parameter`)."""
    if isinstance(parameter, Parameter):
        return parameter
    if not isinstance(parameter, str):
        raise ValueError(f"parameter must be a name or a Parameter, got {parameter!r}")
    kind, _, name = parameter.partition(":")
    if not name:
        kind, name = "", parameter
    if kind not in ("", "action", "params"):
        raise ValueError(f"parameter prefix must be 'action:' or 'params:', got {parameter!r}")
    model = setting.model
    if kind == "" and name == "energy":
        return energy_parameter(setting)
    if kind == "action" or (kind == "" and name in tuple(model.action_names)):
        return action_parameter(setting, name)
    if kind == "params" or (kind == "" and is_dataclass(model.params)
                            and name in {f.name for f in fields(model.params)}):
        return params_parameter(setting, name, check_state=start)
    raise ValueError(
        f"unknown parameter {parameter!r}: not an action coordinate {list(model.action_names)}, "
        f"not a field of {type(model.params).__name__}, not 'energy'; pass a Parameter with "
        f"a build function for anything else")


# --- P o P -----------------------------------------------------------------------------------
class IteratedMap:
    """The n-stride map P^n of a model (the return map of period-n gaits).

    ``stride(x, u)`` runs n strides holding u, or, with ``policy``, choosing each
    stride's action u = policy(x) at its own section (the action is then empty).
    ``info["orbit"]`` holds the n section states of the orbit. ``linearize`` chains the
    model's linearizations (exact where the model's is).
    """

    def __init__(self, model: Model, n: int = 2, policy: Callable | None = None) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        self.model, self.n, self.policy = model, int(n), policy
        self.params = model.params
        self.state_names = tuple(model.state_names)
        self.action_names = () if policy is not None else tuple(model.action_names)
        self.conserves_energy = bool(model.conserves_energy)

    def energy(self, state: np.ndarray) -> float:
        return self.model.energy(state)

    def _u(self, x: np.ndarray, action: Any) -> np.ndarray:
        if self.policy is not None:
            return policy_action(self.policy, x)
        return np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)

    def stride(self, state: np.ndarray, action: Any, *, ground: float = 0.0,
               record: bool = False) -> Stride:
        x = np.asarray(state, dtype=np.float64)
        orbit = [x]
        t_st = t_fl = 0.0
        for i in range(self.n):
            s = self.model.stride(x, self._u(x, action), ground=ground if i == 0 else 0.0)
            if s.failure is not None:
                return Stride(np.full(x.size, np.nan), s.failure, s.t_stance, math.nan,
                              {"orbit": np.array(orbit), "failed_stride": i})
            t_st += s.t_stance
            t_fl += s.t_flight
            x = np.asarray(s.state, dtype=np.float64)
            orbit.append(x)
        return Stride(x, None, t_st, t_fl, {"orbit": np.array(orbit[:-1])})

    def linearize(self, state: np.ndarray, action: Any, ground: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P^n(x, u), dP^n/dx, dP^n/du) by the chain rule over the n strides."""
        x = np.asarray(state, dtype=np.float64)
        n = x.size
        J = np.eye(n)
        Ju = np.zeros((n, len(self.action_names)))
        for i in range(self.n):
            u = self._u(x, action)
            P, Jx, Jui = linearize(self.model, x, u, ground=ground if i == 0 else 0.0,
                                   need_action=True)
            if self.policy is not None:
                Jx = Jx + Jui @ policy_jacobian(self.policy, x)
            else:
                Ju = Jx @ Ju + Jui
            J = Jx @ J
            x = np.asarray(P, dtype=np.float64)
        return x, J, Ju


# --- results ------------------------------------------------------------------------------------
@dataclass
class BranchPoint:
    """One fixed point on a branch.

    Attributes:
        parameter: p at this point (the parameter's unit).
        state: x* (SI units, ``model.state_names``); for period n, one point of the orbit.
        action: u* (under a policy, the policy's action at x*; empty for a period-n
            closed loop).
        multipliers, trivial, nontrivial, max_abs, stable: as
            :class:`slip_envs.analysis.fixed_points.FixedPoint` (of P^n for period n).
        residual: scaled max|P^n(x*) - x*|.
        arclength: scaled arclength from the start of the branch.
        dp_ds: the parameter component of the unit tangent (its sign flips at a fold).
        energy: the energy level, if any.
        orbit: the n section states of the orbit (period n), shape (n, n_state).
    """

    parameter: float
    state: np.ndarray
    action: np.ndarray
    multipliers: np.ndarray
    trivial: np.ndarray
    nontrivial: np.ndarray
    max_abs: float
    stable: bool
    residual: float
    arclength: float
    dp_ds: float
    energy: float | None = None
    orbit: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"parameter": float(self.parameter), "state": self.state.tolist(),
                "action": self.action.tolist(),
                "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers],
                "trivial": [bool(b) for b in self.trivial],
                "nontrivial": [[float(z.real), float(z.imag)] for z in self.nontrivial],
                "max_abs": float(self.max_abs), "stable": bool(self.stable),
                "residual": float(self.residual), "arclength": float(self.arclength),
                "dp_ds": float(self.dp_ds),
                "energy": None if self.energy is None else float(self.energy),
                "orbit": None if self.orbit is None else np.asarray(self.orbit).tolist()}


@dataclass
class BranchBifurcation:
    """A bifurcation found on a branch.

    Attributes:
        kind: "fold", "flip", "branch_point" or "neimark_sacker".
        value: the located parameter value.
        point: the fixed point there.
        accuracy: width of the final parameter bracket (the location error bound).
        located: the location reached ``locate_tol``.
        index: it lies between ``points[index]`` and ``points[index + 1]``.
        eigenvector: (flip) the state-space eigenvector of the multiplier -1.
        test_value: the test function at the located point (~0).
    """

    kind: str
    value: float
    point: BranchPoint
    accuracy: float
    located: bool
    index: int
    eigenvector: np.ndarray | None = None
    test_value: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "value": float(self.value), "accuracy": float(self.accuracy),
                "located": bool(self.located), "index": int(self.index),
                "test_value": float(self.test_value),
                "eigenvector": None if self.eigenvector is None else self.eigenvector.tolist(),
                "point": self.point.to_dict()}


@dataclass
class Branch:
    """A branch of fixed points (:func:`continue_branch`).

    ``points`` are ordered along the branch; ``bifurcations`` lie between them;
    ``children`` are the period-2 branches switched onto at flips; ``stop_reason`` says
    why each end of the branch ended."""

    parameter: str
    unit: str
    period: int
    points: list[BranchPoint]
    bifurcations: list[BranchBifurcation]
    children: list["Branch"] = field(default_factory=list)
    stop_reason: list[str] = field(default_factory=list)
    state_names: tuple[str, ...] = ()

    @property
    def values(self) -> np.ndarray:
        """The parameter along the branch."""
        return np.array([p.parameter for p in self.points])

    @property
    def states(self) -> np.ndarray:
        """(N, n_state) fixed points along the branch."""
        return np.array([p.state for p in self.points])

    @property
    def stable(self) -> np.ndarray:
        return np.array([p.stable for p in self.points], dtype=bool)

    @property
    def max_abs(self) -> np.ndarray:
        return np.array([p.max_abs for p in self.points])

    def find(self, kind: str) -> list[BranchBifurcation]:
        """The bifurcations of one kind."""
        return [b for b in self.bifurcations if b.kind == kind]

    def to_dict(self) -> dict[str, Any]:
        return {"parameter": self.parameter, "unit": self.unit, "period": self.period,
                "state_names": list(self.state_names), "stop_reason": list(self.stop_reason),
                "points": [p.to_dict() for p in self.points],
                "bifurcations": [b.to_dict() for b in self.bifurcations],
                "children": [c.to_dict() for c in self.children]}


def on_branches(branches: Sequence[Branch], value: float, state: Any,
                tol: float = ON_BRANCH_TOL,
                solve: Callable[[np.ndarray], np.ndarray] | None = None) -> bool:
    """Does one of ``branches`` pass through (``value``, ``state``)?

    The branch state at ``value`` is interpolated linearly between consecutive points; it
    matches if its scaled distance from ``state`` is <= ``tol``. Points far apart on a
    curved branch interpolate poorly: with ``solve`` (state guess -> the fixed point at
    ``value``), an interpolation within ``ON_BRANCH_COARSE`` is solved and compared."""
    from slip_envs.analysis._metrics import scaled_distance

    x = np.asarray(state, dtype=np.float64)
    for br in branches:
        vals = br.values
        for a in range(len(vals) - 1):
            lo, hi = sorted((vals[a], vals[a + 1]))
            if lo <= value <= hi:
                w = 0.0 if hi == lo else (value - vals[a]) / (vals[a + 1] - vals[a])
                xi = (1.0 - w) * br.points[a].state + w * br.points[a + 1].state
                d = scaled_distance(x, xi)
                if d <= tol:
                    return True
                if solve is not None and d <= ON_BRANCH_COARSE:
                    xs = np.asarray(solve(xi), dtype=np.float64)
                    if scaled_distance(x, xs) <= tol:
                        return True
    return False


# --- the continuation machinery ----------------------------------------------------------------
class _Family:
    """F(z, p) = (P^n(x(z), u(p)) - x(z))[rows] for one parameter family."""

    def __init__(self, param: Parameter, x_start: np.ndarray, period: int, method: str,
                 eliminate: str | int | None) -> None:
        self.param = param
        self.period = int(period)
        self.method = method
        self.p_scale = param.arc_scale()
        self.template = np.asarray(x_start, dtype=np.float64).copy()
        self._cache: dict[float, tuple[_Problem, Setting]] = {}
        s0 = param.build(param.value)
        self.n = len(s0.model.state_names)
        pr = self._make_problem(s0, eliminate)
        self.e_idx = pr.e_idx
        self.free = list(pr.free_state)
        self.rows = list(pr.rows)
        if len(self.rows) != len(self.free):
            raise ValueError("continuation needs as many free coordinates as equations "
                             f"({len(self.free)} vs {len(self.rows)})")
        self.z_scale = np.maximum(np.abs(self.template[self.free]), 1.0)

    def _make_problem(self, s: Setting, eliminate: Any) -> _Problem:
        model = s.model
        policy = s.policy
        action = s.action
        if self.period > 1:
            model = IteratedMap(model, self.period, policy)
            if policy is not None:
                policy, action = None, np.zeros(0)
        return _Problem(model, self.template, action, s.energy, (), (), policy, self.method,
                        eliminate, 0.0, None)

    def problem(self, p: float) -> tuple[_Problem, Setting]:
        """The shooting problem at p (the last ``PROBLEM_CACHE`` values are kept: a
        Jacobian needs p and p +/- h)."""
        hit = self._cache.get(p)
        if hit is not None:
            return hit
        s = self.param.build(float(p))
        pr = self._make_problem(s, self.e_idx)
        if len(self._cache) >= PROBLEM_CACHE:
            self._cache.pop(next(iter(self._cache)))
        self._cache[float(p)] = (pr, s)
        return pr, s

    # scaled unknowns w = (z / z_scale, p / p_scale)
    def pack(self, z: np.ndarray, p: float) -> np.ndarray:
        return np.concatenate([z / self.z_scale, [p / self.p_scale]])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, float]:
        return w[:-1] * self.z_scale, float(w[-1] * self.p_scale)

    def residual(self, w: np.ndarray):
        z, p = self.unpack(w)
        pr, _ = self.problem(p)
        F, x, u, Px, why = pr.residual_vec(z)
        return F, x, u, Px, why

    def jacobian(self, w: np.ndarray, x: np.ndarray, u: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray] | None:
        """(d F / d w (scaled), rows x (free + 1); closed-loop dP^n/dx), or None where a
        stride fails nearby."""
        z, p = self.unpack(w)
        pr, _ = self.problem(p)
        Fz, Jcl = pr.jacobian(x, u)
        h = PARAM_FD_STEP
        cols = []
        for sgn in (1.0, -1.0):
            wp = w.copy()
            wp[-1] += sgn * h
            Fp, *_, why = self.residual(wp)
            if why is not None:
                return None
            cols.append(Fp)
        dFdp = (cols[0] - cols[1]) / (2.0 * h)
        J = np.column_stack([Fz * self.z_scale[None, :], dFdp])
        return (J, Jcl) if np.isfinite(J).all() and np.isfinite(Jcl).all() else None


def _tangent(J: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    """Unit null vector of the rows x (rows+1) Jacobian, oriented like ``prev``."""
    _, _, vt = np.linalg.svd(J)
    t = vt[-1]
    if prev is not None and float(t @ prev) < 0.0:
        t = -t
    return t / np.linalg.norm(t)


@dataclass
class _Pt:
    w: np.ndarray
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    Px: np.ndarray
    res: float
    iters: int
    J: np.ndarray  #: closed-loop dP^n/dx at x
    Jw: np.ndarray  #: scaled dF/dw at w
    s: float = 0.0


def _correct(fam: _Family, w_pred: np.ndarray, t_ref: np.ndarray, tol: float,
             max_iter: int = CORRECTOR_MAX_ITER, J0: np.ndarray | None = None) -> _Pt | None:
    """Newton on {F(w) = 0, t_ref . (w - w_pred) = 0}; None if it fails.

    Chord iterations: the Jacobian ``J0`` (of the previous branch point) or the last one
    computed is kept while the residual contracts by ``CHORD_RATIO`` per iteration, and
    recomputed otherwise; the converged point gets a fresh one (tangent, multipliers)."""
    w = w_pred.copy()
    step = math.inf
    last = math.inf
    growths = 0
    J = J0
    J_at: np.ndarray | None = None  # where J (and Jcl) were computed
    Jcl = None
    fresh = False  # the last step used a Jacobian computed at its own iterate
    for it in range(max_iter + 1):
        F, x, u, Px, why = fam.residual(w)
        if why is not None:
            return None
        # Newton drives the solved rows; the eliminated coordinate holds as well as the
        # stride conserves energy and is reported in the full residual
        res_rows = float(np.max(np.abs(F))) / max(1.0, float(np.max(np.abs(x)))) if F.size else 0.0
        if it > 0 and (res_rows <= tol or (step <= STALL_STEP and res_rows <= STALL_FACTOR * tol)):
            if J_at is None or not np.array_equal(J_at, w):
                jac = fam.jacobian(w, x, u)
                if jac is None:
                    return None
                J, Jcl = jac
            return _Pt(w, _tangent(J, t_ref), x, u, Px, scaled_residual(x, Px), it, Jcl, J)
        if it == max_iter:
            return None
        growths = growths + 1 if res_rows > last else 0
        if growths >= DIVERGED_GROWTHS or (fresh and res_rows > NEWTON_CONTRACTION * last):
            return None  # diverging, or a full Newton step that barely helped
        fresh = False
        if J is None or (it > 0 and res_rows > CHORD_RATIO * last):
            jac = fam.jacobian(w, x, u)
            if jac is None:
                return None
            J, Jcl = jac
            J_at = w.copy()
            fresh = res_rows > STALL_FACTOR * tol  # at the noise floor contraction stalls
        last = res_rows
        A = np.vstack([J, t_ref[None, :]])
        G = np.concatenate([F, [float(t_ref @ (w - w_pred))]])
        try:
            dw = np.linalg.solve(A, -G)
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(dw).all():
            return None
        w = w + dw
        step = float(np.max(np.abs(dw)))
    return None


def _point_record(fam: _Family, pt: _Pt) -> BranchPoint:
    z, p = fam.unpack(pt.w)
    pr, s = fam.problem(p)
    J = pt.J
    inv = None
    E = None
    model = pr.model
    if model.conserves_energy:
        g = energy_gradient(model, pt.x)
        if np.isfinite(g).all() and np.linalg.norm(g) > 0.0:
            inv = [g]
        E = float(model.energy(pt.x))
    rep = classify_multipliers(J, invariants=inv)
    orbit = None
    if fam.period > 1:
        st = model.stride(pt.x, pt.u)
        orbit = st.info.get("orbit")
    action = pt.u
    if s.policy is not None:
        action = policy_action(s.policy, pt.x)
    return BranchPoint(p, pt.x.copy(), np.asarray(action, dtype=np.float64).copy(),
                       rep.multipliers, rep.trivial, rep.nontrivial, rep.max_abs,
                       bool(rep.stable), pt.res, pt.s, float(pt.t[-1]), E, orbit)


def _tests(bp: BranchPoint) -> tuple[float, float, int]:
    mu = bp.nontrivial
    fold = float(np.real(np.prod(mu - 1.0))) if mu.size else 1.0
    flip = float(np.real(np.prod(mu + 1.0))) if mu.size else 1.0
    n_cx = int(np.sum((np.abs(mu) > 1.0) & (np.abs(mu.imag) > COMPLEX_TOL)))
    return fold, flip, n_cx


def _ns_test(bp: BranchPoint) -> float:
    mu = bp.nontrivial
    cx = mu[np.abs(mu.imag) > COMPLEX_TOL]
    return float(np.max(np.abs(cx)) - 1.0) if cx.size else math.nan


def _locate(fam: _Family, a: _Pt, ds: float, fa: float, fb: float,
            test: Callable[[BranchPoint], float], tol: float, locate_tol: float
            ) -> tuple[_Pt | None, BranchPoint | None, float, bool]:
    """Root of test along the arc from ``a`` (sigma = 0) to sigma = ds (Illinois)."""
    lo, hi = 0.0, ds
    flo, fhi = fa, fb
    side = 0
    best: tuple[_Pt, BranchPoint] | None = None
    p_lo = fam.unpack(a.w)[1]
    p_hi = math.nan
    for _ in range(LOCATE_MAX_ITER):
        sig = (lo * fhi - hi * flo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
        if not (min(lo, hi) < sig < max(lo, hi)):
            sig = 0.5 * (lo + hi)
        pt = _correct(fam, a.w + sig * a.t, a.t, tol)
        if pt is None:
            return None, None, math.inf, False
        pt.s = a.s + sig
        bp = _point_record(fam, pt)
        f = test(bp)
        best = (pt, bp)
        if not math.isfinite(f):
            return pt, bp, math.inf, False
        if f == 0.0:
            return pt, bp, 0.0, True
        if (f > 0) == (flo > 0):
            lo, flo, p_lo = sig, f, bp.parameter
            if side == -1:
                fhi *= 0.5
            side = -1
        else:
            hi, fhi, p_hi = sig, f, bp.parameter
            if side == 1:
                flo *= 0.5
            side = 1
        width = abs(p_hi - p_lo) if math.isfinite(p_hi) else math.inf
        p_tol = locate_tol * max(1.0, abs(bp.parameter))
        if width <= p_tol and abs(hi - lo) <= SIGMA_TOL:
            return pt, bp, width, True
        if abs(hi - lo) <= 1e-15:
            break
    assert best is not None
    width = abs(p_hi - p_lo) if math.isfinite(p_hi) else math.inf
    return best[0], best[1], width, width <= locate_tol * max(1.0, abs(best[1].parameter))


def _flip_vector(J: np.ndarray) -> np.ndarray:
    """The real eigenvector of J for the eigenvalue closest to -1 (unit length)."""
    lam, V = np.linalg.eig(J)
    i = int(np.argmin(np.abs(lam + 1.0)))
    v = np.real(V[:, i])
    return v / np.linalg.norm(v)


def _trace(fam: _Family, start: _Pt, direction: float, bounds: tuple[float, float],
           step: float, min_step: float, max_step: float, max_points: int, tol: float,
           locate_tol: float, bar: Any, detect: bool = True, max_turn: float = MAX_TURN,
           stop_at_fold: bool = False
           ) -> tuple[list[BranchPoint], list[BranchBifurcation], str, list[_Pt]]:
    """One direction of a branch from ``start`` (tangent already oriented)."""
    cur = replace(start, t=start.t * direction, s=0.0)
    pts = [cur]
    recs = [_point_record(fam, cur)]
    bifs: list[BranchBifurcation] = []
    ds = step
    lo, hi = bounds
    reason = f"reached {max_points} points"
    while len(recs) < max_points:
        nxt = _correct(fam, cur.w + ds * cur.t, cur.t, tol, J0=cur.Jw)
        ok = nxt is not None and float(nxt.t @ cur.t) >= math.cos(max_turn)
        if ok:
            dist = float(np.linalg.norm(nxt.w - cur.w))
            ok = dist <= 2.0 * ds
        if not ok:
            ds *= 0.5
            if ds < min_step:
                reason = "step below min_step (edge of the strides' domain or a corrector failure)"
                break
            continue
        nxt.s = cur.s + ds
        p_new = fam.unpack(nxt.w)[1]
        if not lo <= p_new <= hi:
            # land on the bound: shorten the step so that p hits it
            p_cur = fam.unpack(cur.w)[1]
            target = hi if p_new > hi else lo
            dp_ds = (p_new - p_cur) / ds
            if dp_ds != 0.0:
                sig = (target - p_cur) / dp_ds
                if 0.0 < sig < ds:
                    end = _correct_at(fam, cur, target, tol)
                    if end is not None:
                        end.s = cur.s + sig
                        rec = _point_record(fam, end)
                        if detect:
                            _detect(fam, cur, recs[-1], end, rec, sig, len(recs) - 1, bifs,
                                    tol, locate_tol)
                        pts.append(end)
                        recs.append(rec)
            reason = f"reached the bound {target:g}"
            break
        rec = _point_record(fam, nxt)
        if detect:
            _detect(fam, cur, recs[-1], nxt, rec, ds, len(recs) - 1, bifs, tol, locate_tol)
        pts.append(nxt)
        recs.append(rec)
        if bar is not None:
            bar.update(1)
        if stop_at_fold and rec.dp_ds * recs[-2].dp_ds < 0.0:
            reason = "turned back at a fold"
            break
        if nxt.iters <= EASY_ITER:
            ds = min(ds * STEP_GROW, max_step)
        elif nxt.iters >= HARD_ITER:
            ds = max(ds * STEP_SHRINK, min_step)
        cur = nxt
    return recs, bifs, reason, pts


def _correct_at(fam: _Family, cur: _Pt, target: float, tol: float) -> _Pt | None:
    """The fixed point at p = target near ``cur`` (corrector with the parameter row)."""
    e = np.zeros_like(cur.w)
    e[-1] = 1.0
    w_pred = cur.w.copy()
    w_pred[-1] = target / fam.p_scale
    pt = _correct(fam, w_pred, e, tol)
    if pt is not None and float(pt.t @ cur.t) < 0:
        pt.t = -pt.t
    return pt


def _detect(fam: _Family, a: _Pt, ra: BranchPoint, b: _Pt, rb: BranchPoint, ds: float,
            index: int, out: list[BranchBifurcation], tol: float, locate_tol: float) -> None:
    fa, pa, ca = _tests(ra)
    fb, pb, cb = _tests(rb)
    found: list[BranchBifurcation] = []
    if fa * fb < 0.0:
        turned = ra.dp_ds * rb.dp_ds < 0.0
        kind = "fold" if turned else "branch_point"
        pt, bp, acc, ok = _locate(fam, a, ds, fa, fb, lambda r: _tests(r)[0], tol, locate_tol)
        if bp is not None:
            found.append(BranchBifurcation(kind, bp.parameter, bp, acc, ok, index,
                                           test_value=_tests(bp)[0]))
    if pa * pb < 0.0:
        pt, bp, acc, ok = _locate(fam, a, ds, pa, pb, lambda r: _tests(r)[1], tol, locate_tol)
        if bp is not None:
            found.append(BranchBifurcation("flip", bp.parameter, bp, acc, ok, index,
                                           eigenvector=_flip_vector(pt.J),
                                           test_value=_tests(bp)[1]))
    if ca != cb:
        na, nb = _ns_test(ra), _ns_test(rb)
        if math.isfinite(na) and math.isfinite(nb) and na * nb < 0:
            pt, bp, acc, ok = _locate(fam, a, ds, na, nb, _ns_test, tol, locate_tol)
        else:
            bp, acc, ok = (rb, math.inf, False)
        if bp is not None:
            found.append(BranchBifurcation("neimark_sacker", bp.parameter, bp, acc, ok, index,
                                           test_value=_ns_test(bp)))
    found.sort(key=lambda b: b.point.arclength)
    out.extend(found)


def _start_point(fam: _Family, x0: np.ndarray, p0: float, tol: float) -> _Pt:
    """Converge the start at fixed p = p0 and get its tangent."""
    pr, _ = fam.problem(p0)
    z0 = x0[fam.free]
    w0 = fam.pack(z0, p0)
    e = np.zeros_like(w0)
    e[-1] = 1.0
    pt = _correct(fam, w0, e, tol, max_iter=4 * CORRECTOR_MAX_ITER)
    if pt is None:
        raise ValueError(f"no fixed point near the start {x0.tolist()} at {fam.param.name} = "
                         f"{p0:g} (Newton failed); give a start closer to a periodic gait")
    # orient the tangent so that the parameter grows
    if pt.t[-1] < 0.0:
        pt.t = -pt.t
    return pt


def continue_branch(model: Model, start: Any, parameter: str | Parameter, *,
                    action: Any = None, energy: float | None = None,
                    policy: Callable[[np.ndarray], Any] | None = None,
                    bounds: tuple[float, float] | None = None, direction: str | int = 1,
                    step: float = DEFAULT_STEP, min_step: float = DEFAULT_MIN_STEP,
                    max_step: float = DEFAULT_MAX_STEP, max_points: int = DEFAULT_MAX_POINTS,
                    tol: float = DEFAULT_TOL, locate_tol: float = DEFAULT_LOCATE_TOL,
                    switch: bool = True, period: int = 1, method: str = "auto",
                    eliminate: str | int | None = None, progress: bool = False,
                    detect: bool = True, max_turn: float = MAX_TURN,
                    stop_at_fold: bool = False) -> Branch:
    """Follow a branch of periodic gaits in one parameter (module docstring).

    Args:
        model: any model (``Model`` protocol).
        start: a section state near a fixed point at the start value of the parameter.
        parameter: what varies: an action name, a params field, "energy", or a
            :class:`Parameter` (then ``model``/``action``/``energy``/``policy`` only give
            the start's setting for ``resolve_parameter``; its ``build`` defines the rest).
        action: the held action (not under a policy).
        energy: the energy level [J] for an energy-conserving model (the level set on
            which the fixed points are sought; the energy multiplier is set apart).
        policy: callable obs -> action for the closed loop.
        bounds: (lo, hi) the parameter stays in; default: the start value +/- 50 % of
            the parameter's scale.
        direction: +1 (parameter increasing at the start), -1, or "both".
        step, min_step, max_step: scaled arclength steps (module docstring).
        max_points: cap on the number of points per direction.
        tol: corrector tolerance on the scaled residual.
        locate_tol: bifurcation location tolerance relative to max(1, |p|).
        switch: at each flip, switch onto the period-2 branch (``Branch.children``).
        period: continue period-n orbits (fixed points of P^n).
        method: Jacobian method of ``linearize`` ("auto", "exact", "fd").
        eliminate: with ``energy``, the coordinate computed from the energy.
        progress: show a progress bar (points).
        detect: detect and locate bifurcations (False: only trace the branch).
        stop_at_fold: end the branch at the first point past a fold.
        max_turn: largest angle between consecutive unit tangents [rad] (scaled
            coordinates); a larger turn halves the step.

    Returns a :class:`Branch`. Raises ValueError for bad arguments or when no fixed
    point is found near ``start``.
    """
    setting = Setting(model, action, policy, energy)
    x0 = np.asarray(start, dtype=np.float64).reshape(-1)
    if not np.isfinite(x0).all():
        raise ValueError(f"start must be finite, got {x0.tolist()}")
    param = resolve_parameter(setting, parameter, start=x0)
    for name, v in (("step", step), ("min_step", min_step), ("max_step", max_step),
                    ("tol", tol), ("locate_tol", locate_tol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    if not min_step <= step <= max_step:
        raise ValueError(f"need min_step <= step <= max_step, got {min_step}, {step}, {max_step}")
    if not (isinstance(max_points, (int, np.integer)) and max_points >= 2):
        raise ValueError(f"max_points must be an integer >= 2, got {max_points!r}")
    if direction not in (1, -1, "both"):
        raise ValueError(f"direction must be 1, -1 or 'both', got {direction!r}")
    p0 = float(param.value)
    if bounds is None:
        half = 0.5 * param.arc_scale()
        bounds = (p0 - half, p0 + half)
    lo, hi = (float(bounds[0]), float(bounds[1]))
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and lo <= p0 <= hi):
        raise ValueError(f"bounds must be finite LO < HI around the start value {p0:g}, "
                         f"got {bounds!r}")
    n_state = len(param.build(p0).model.state_names)
    if x0.size != n_state:
        raise ValueError(f"start must have {n_state} coordinates, got {x0.size}")
    fam = _Family(param, x0, period, method, eliminate)
    first = _start_point(fam, x0, p0, tol)
    bar = None
    if progress:
        from slip_envs._extras import progress_bar

        bar = progress_bar(max_points * (2 if direction == "both" else 1),
                           f"continuation in {param.name}", "point")
    try:
        dirs = (1.0, -1.0) if direction == "both" else (float(direction),)
        runs = [_trace(fam, first, d, (lo, hi), step, min_step, max_step, max_points, tol,
                       locate_tol, bar, detect, max_turn, stop_at_fold) for d in dirs]
    finally:
        if bar is not None:
            bar.close()
    if len(runs) == 2:
        (r1, b1, why1, _), (r2, b2, why2, _) = runs
        n2 = len(r2)
        # reverse the second run so the branch is ordered along one arclength
        for r in r2:
            r.arclength = -r.arclength
            r.dp_ds = -r.dp_ds
        recs = r2[::-1][:-1] + r1
        for b in b2:
            b.index = n2 - 2 - b.index
            b.point.arclength = -b.point.arclength
            b.point.dp_ds = -b.point.dp_ds
        bifs = b2[::-1] + [replace(b, index=b.index + n2 - 1) for b in b1]
        reasons = [why2, why1]
    else:
        recs, bifs, why, _ = runs[0]
        reasons = [why]
    branch = Branch(param.name, param.unit, period, recs, bifs, [], reasons,
                    tuple(model.state_names))
    if switch and period == 1:
        for b in branch.find("flip"):
            child = switch_to_period_two(fam, b, (lo, hi), branch.state_names, step=step,
                                         min_step=min_step,
                                         max_step=max_step, max_points=max_points, tol=tol,
                                         locate_tol=locate_tol, method=method,
                                         eliminate=eliminate)
            if child is not None:
                branch.children.append(child)
    return branch


def switch_to_period_two(fam: _Family, flip: BranchBifurcation, bounds: tuple[float, float],
                         state_names: tuple[str, ...], **kwargs: Any) -> Branch | None:
    """The period-2 branch born at ``flip`` (module docstring), or None if not found."""
    bp = flip.point
    v = flip.eigenvector
    if v is None:
        return None
    method = kwargs.pop("method", "auto")
    eliminate = kwargs.pop("eliminate", None)
    tol = kwargs["tol"]
    fam2 = _Family(fam.param, bp.state, 2, method,
                   eliminate if eliminate is not None else fam.e_idx)
    vz = v[fam2.free] / fam2.z_scale
    if not np.linalg.norm(vz) > 0:
        return None
    vz = vz / np.linalg.norm(vz)
    w_flip = fam2.pack(bp.state[fam2.free], bp.parameter)
    nrm = np.concatenate([vz, [0.0]])
    for eps in (SWITCH_OFFSET, -SWITCH_OFFSET, 0.25 * SWITCH_OFFSET, -0.25 * SWITCH_OFFSET):
        w_pred = w_flip + eps * nrm
        pt = _correct(fam2, w_pred, nrm, tol, max_iter=4 * CORRECTOR_MAX_ITER)
        if pt is None:
            continue
        rec = _point_record(fam2, pt)
        orbit = rec.orbit
        if orbit is None or len(orbit) < 2:
            continue
        split = float(np.max(np.abs(orbit[0] - orbit[1]))) / max(1.0, float(np.max(np.abs(orbit[0]))))
        if split <= PERIOD2_MIN_SPLIT:
            continue
        # orient the tangent away from the flip
        if float(pt.t @ (pt.w - w_flip)) < 0.0:
            pt.t = -pt.t
        lo, hi = bounds
        recs, bifs, why, _ = _trace(fam2, pt, 1.0, (lo, hi), kwargs["step"], kwargs["min_step"],
                                    kwargs["max_step"], kwargs["max_points"], tol,
                                    kwargs["locate_tol"], None)
        return Branch(fam.param.name, fam.param.unit, 2, recs, bifs, [], [why], state_names)
    return None
