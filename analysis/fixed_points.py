"""Periodic gaits: Newton on P(x, u) - x by single shooting (notes §1.3.2, §6.1), or
multiple shooting and collocation.

A fixed point x* = P(x*, u*) of the return map is a periodic gait. :func:`find_fixed_point`
solves for it by Newton's method with a backtracking line search, the Jacobian coming
from :func:`slip_envs.analysis.linearize.linearize` (exact for SLIP, central differences
otherwise). Options:

* ``energy=E``: for a model whose stride conserves energy (SLIP), the unconstrained
  problem is singular (every level set is invariant, so dP/dx - I has a null
  direction). We then work on the level set E(x) = E: one coordinate (``eliminate``,
  default: the one with the largest |dE/dx_i x_i|, i.e. vx for SLIP) is computed
  from the others and E, and its equation is dropped (energy conservation makes it
  hold). The reported residual still uses every coordinate.
* ``free_action``: make action coordinates unknowns (e.g. find the beta of a periodic
  gait at a given apex height, with ``fixed=("y",)``).
* ``fixed``: hold state coordinates at their guessed values.
* ``policy``: the closed loop u = pi(x).

Non-square systems (more or fewer unknowns than equations) are solved in the
least-squares / minimum-norm sense.

Solvers. ``method=`` chooses how the periodic gait is solved for: single shooting as
above (the default), multiple shooting over the model's hybrid phases
(:mod:`slip_envs.analysis.shooting`) or Hermite–Simpson collocation through CasADi
(:mod:`slip_envs.analysis.collocation`, the ``[opt]`` extra). The options above mean
the same for every solver, and every solver returns a :class:`FixedPoint` whose
residual and multipliers come from the model's stride map at the solution.
``jacobian=`` ("auto", "exact", "fd") chooses how the stride map is linearized; a
Jacobian method passed as ``method=`` (the keyword's former meaning) still selects single
shooting with that Jacobian.

Residual and convergence. ``residual = max_i |P_i(x*, u*) - x_i*| / max(1, max_i |x_i*|)``:
relative to the state's magnitude for states larger than 1 (in SI units), absolute
below. ``converged`` is True only if ``residual <= tol``.

:func:`locate_bifurcation` finds where a branch of fixed points loses stability as an
action coordinate varies: a fold (saddle-node, a nontrivial multiplier = +1, where two
branches merge) or a flip (period doubling, a multiplier = -1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from slip_envs.analysis._metrics import SAME_POINT_TOL, scaled_distance, scaled_residual
from slip_envs.analysis.linearize import linearize, policy_action, policy_jacobian
from slip_envs.analysis.stability import classify_multipliers, restrict_to_invariants
from slip_envs.models.base import HasEnergyGradient, HasStrideBatch, HasWithEnergy, Model

#: Armijo sufficient-decrease constant of the line search [dimensionless]
ARMIJO = 1e-4
#: smallest line-search step fraction before giving up [dimensionless]
MIN_STEP_FRACTION = 2.0**-30
#: relative precision of the energy-level-set solve [dimensionless]
ENERGY_RTOL = 1e-15
#: iterations of the scalar energy solve
ENERGY_MAX_ITER = 60
#: relative step of the central differences of model.energy [dimensionless]
ENERGY_FD_STEP = 1e-6
#: relative spacing of the three points of the parabola fitted to E along the eliminated
#: coordinate [dimensionless] (project_to_energy)
ENERGY_FIT_STEP = 1e-3
#: distance (scaled like the residual) under which two fixed points are the same
DEDUP_TOL = SAME_POINT_TOL


@dataclass
class FixedPoint:
    """A fixed point of the return map and what is known about it.

    Attributes:
        state: x* (SI units, ``model.state_names``).
        action: u* (the policy's action at x* under a policy).
        converged: residual <= tol.
        residual: scaled max |P(x*, u*) - x*| (module docstring).
        iterations: Newton iterations taken.
        multipliers: all eigenvalues of the (closed-loop) Jacobian at x*, complex.
        trivial: mask over ``multipliers``: True for the energy direction.
        nontrivial: the other multipliers (complex).
        max_abs: max |nontrivial multiplier|.
        stable: converged and every nontrivial multiplier has |lambda| < 1.
        jacobian: dP/dx at x* (closed loop under a policy), n x n.
        failure: None, or why the solve failed (a stride failure, a stalled line search,
            the iteration cap).
        energy: E(x*) for energy-conserving models, else None.
        stride: facts of the stride at x*: t_stance, t_flight, duty_factor, info.
        solver: "single_shooting", "multiple_shooting" or "collocation".
        solver_info: what the solver reports beside the common fields (multiple
            shooting: its defect, segments, phase durations; collocation: its mesh,
            IPOPT's status and the collocation result before the Newton polish).
    """

    state: np.ndarray
    action: np.ndarray
    converged: bool
    residual: float
    iterations: int
    multipliers: np.ndarray
    trivial: np.ndarray
    nontrivial: np.ndarray
    max_abs: float
    stable: bool
    jacobian: np.ndarray
    failure: str | None = None
    energy: float | None = None
    stride: dict[str, Any] = field(default_factory=dict)
    solver: str = "single_shooting"
    solver_info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (complex multipliers as [re, im] pairs)."""
        return {
            "state": self.state.tolist(), "action": self.action.tolist(),
            "converged": bool(self.converged), "residual": float(self.residual),
            "iterations": int(self.iterations),
            "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers],
            "trivial": [bool(b) for b in self.trivial],
            "nontrivial": [[float(z.real), float(z.imag)] for z in self.nontrivial],
            "max_abs": float(self.max_abs), "stable": bool(self.stable),
            "jacobian": np.asarray(self.jacobian).tolist(), "failure": self.failure,
            "energy": None if self.energy is None else float(self.energy),
            "stride": {k: (float(v) if isinstance(v, (float, int, np.floating)) else v)
                       for k, v in self.stride.items() if k != "info"},
            "solver": self.solver,
            "solver_info": _json_ready(self.solver_info),
        }


def _json_ready(value: Any) -> Any:
    """``value`` with arrays as lists and numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


# --- helpers -----------------------------------------------------------------------------
def _resolve(names: Sequence[str], items: Iterable[str | int] | str | int | None, what: str
             ) -> list[int]:
    if items is None:
        return []
    if isinstance(items, (str, int, np.integer)):
        items = [items]
    out = []
    for it in items:
        if isinstance(it, str):
            if it not in names:
                raise ValueError(f"unknown {what} {it!r}; expected one of {list(names)}")
            out.append(names.index(it))
        else:
            i = int(it)
            if not 0 <= i < len(names):
                raise ValueError(f"{what} index {i} out of range [0, {len(names)})")
            out.append(i)
    return sorted(set(out))


_ABILITY_CACHE: dict[tuple[type, type], bool] = {}


def has_ability(model: Model, protocol: type) -> bool:
    """``isinstance(model, protocol)`` for the optional-ability protocols of
    :mod:`slip_envs.models.base`, remembered per model class (a runtime protocol check
    costs about as much as a stride; abilities are methods of the class)."""
    key = (type(model), protocol)
    hit = _ABILITY_CACHE.get(key)
    if hit is None:
        hit = _ABILITY_CACHE[key] = isinstance(model, protocol)
    return hit


def energy_gradient(model: Model, x: np.ndarray) -> np.ndarray:
    """dE/dx at a section state: the model's own if it has the ability
    (:class:`~slip_envs.models.base.HasEnergyGradient`), else central differences of
    ``model.energy`` (step ``ENERGY_FD_STEP`` relative)."""
    if has_ability(model, HasEnergyGradient):
        return np.asarray(model.energy_gradient(x), dtype=np.float64)
    return np.array([_energy_slope(model, x, i) for i in range(x.size)])


def _energy_slope(model: Model, x: np.ndarray, i: int) -> float:
    """dE/dx_i by a central difference of ``model.energy``."""
    h = ENERGY_FD_STEP * max(abs(x[i]), 1.0)
    xp = x.copy()
    xm = x.copy()
    xp[i] += h
    xm[i] -= h
    return (float(model.energy(xp)) - float(model.energy(xm))) / (2.0 * h)


def project_to_energy(model: Model, x: np.ndarray, energy: float, index: int) -> np.ndarray:
    """x with coordinate ``index`` changed so that E(x) = energy (NaN if impossible).

    Uses the model's ``with_energy`` if it has the ability
    (:class:`~slip_envs.models.base.HasWithEnergy`). Otherwise a numerical solve from the
    current value: E along the coordinate is fitted by a parabola through three points
    ``ENERGY_FIT_STEP`` apart (exact when the coordinate is a velocity: kinetic energy is
    quadratic in it) and its root nearest the current value taken; then Newton steps
    with the parabola's slope (or ``energy_gradient``) until |E - energy| <=
    ``ENERGY_RTOL`` max(|energy|, 1).
    """
    x = np.array(x, dtype=np.float64)
    if has_ability(model, HasWithEnergy):
        try:
            return np.asarray(model.with_energy(x, float(energy), int(index)), dtype=np.float64)
        except ValueError:
            return np.full_like(x, np.nan)
    scale = max(abs(energy), 1.0)
    c0 = x[index]
    h = ENERGY_FIT_STEP * max(abs(c0), 1.0)
    e0 = float(model.energy(x)) - energy
    if abs(e0) <= ENERGY_RTOL * scale:
        return x
    xp, xm = x.copy(), x.copy()
    xp[index] += h
    xm[index] -= h
    ep, em = float(model.energy(xp)) - energy, float(model.energy(xm)) - energy
    a = (ep - em) / (2.0 * h)  # slope at c0
    b = (ep - 2.0 * e0 + em) / (2.0 * h * h)  # curvature / 2
    disc = a * a - 4.0 * b * e0
    if b != 0.0 and disc >= 0.0:
        # the root of e0 + a d + b d^2 nearest d = 0, in the cancellation-free form
        q = -0.5 * (a + math.copysign(math.sqrt(disc), a))
        d = e0 / q if q != 0.0 else math.nan
    elif a != 0.0:
        d = -e0 / a
    else:
        d = math.nan
    if math.isfinite(d):
        x[index] = c0 + d
    has_grad = has_ability(model, HasEnergyGradient)
    for _ in range(ENERGY_MAX_ITER):
        r = float(model.energy(x)) - energy
        if abs(r) <= ENERGY_RTOL * scale:
            return x
        if has_grad:
            g = float(model.energy_gradient(x)[index])
        else:
            g = a + 2.0 * b * (x[index] - c0) if math.isfinite(d) else _energy_slope(
                model, x, index)
        if g == 0.0 or not math.isfinite(g):
            x[index] += ENERGY_FD_STEP * max(abs(x[index]), 1.0)
            continue
        x[index] -= r / g
        if not math.isfinite(x[index]):
            break
    r = float(model.energy(x)) - energy
    if abs(r) <= 1e3 * ENERGY_RTOL * scale:
        return x
    return np.full_like(x, np.nan)


def _stride_facts(model: Model, x: np.ndarray, u: np.ndarray, ground: float) -> dict[str, Any]:
    try:
        s = model.stride(x, u, ground=ground)
    except ValueError as exc:  # e.g. NaN state
        return {"failure": str(exc)}
    return {"failure": s.failure, "t_stance": float(s.t_stance), "t_flight": float(s.t_flight),
            "duty_factor": float(s.duty_factor), "period": float(s.period),
            "info": dict(s.info)}


class _Problem:
    """The shooting problem z -> F(z) = (P(x(z), u(z)) - x(z))[rows]."""

    def __init__(self, model, x0, u0, energy, free_action, fixed, policy, method, eliminate,
                 ground, step):
        self.model = model
        names = tuple(model.state_names)
        anames = tuple(model.action_names)
        self.n, self.m = len(names), len(anames)
        self.x0 = np.array(x0, dtype=np.float64).reshape(-1)
        if self.x0.shape != (self.n,) or not np.isfinite(self.x0).all():
            raise ValueError(f"state_guess must be finite with shape ({self.n},) "
                             f"({', '.join(names)}), got {np.asarray(x0).tolist()}")
        if policy is None:
            if u0 is None:
                raise ValueError("give an action (or a policy)")
            self.u0 = np.atleast_1d(np.asarray(u0, dtype=np.float64)).reshape(-1)
            if self.u0.shape != (self.m,) or not np.isfinite(self.u0).all():
                raise ValueError(f"action must be finite with shape ({self.m},) "
                                 f"({', '.join(anames)}), got {np.asarray(u0).tolist()}")
        else:
            if free_action:
                raise ValueError("free_action cannot be combined with a policy")
            self.u0 = None
        self.policy = policy
        self.fixed = _resolve(names, fixed, "state coordinate")
        if free_action is True:
            self.free_act = list(range(self.m))
        elif free_action is False or free_action is None:
            self.free_act = []
        else:
            self.free_act = _resolve(anames, free_action, "action coordinate")
        self.energy = None if energy is None else float(energy)
        self.e_idx = None
        if self.energy is not None:
            if not model.conserves_energy:
                raise ValueError(f"energy= needs a model that conserves energy; "
                                 f"{type(model).__name__} does not")
            if not math.isfinite(self.energy):
                raise ValueError(f"energy must be finite, got {energy!r}")
            if eliminate is None:
                g = np.abs(energy_gradient(model, self.x0) * np.maximum(np.abs(self.x0), 1e-12))
                g[self.fixed] = -1.0
                self.e_idx = int(np.argmax(g))
            else:
                self.e_idx = _resolve(names, eliminate, "state coordinate")[0]
            if self.e_idx in self.fixed:
                raise ValueError(f"cannot eliminate the held coordinate {names[self.e_idx]!r}")
        self.free_state = [i for i in range(self.n) if i not in self.fixed and i != self.e_idx]
        self.rows = [i for i in range(self.n) if i != self.e_idx]
        self.n_unknowns = len(self.free_state) + len(self.free_act)
        if self.n_unknowns == 0:
            raise ValueError("nothing to solve for: every coordinate is held or eliminated")
        self.method = method
        self.ground = float(ground)
        self.step = step

    def z0(self) -> np.ndarray:
        parts = [self.x0[self.free_state]]
        if self.free_act:
            parts.append(self.u0[self.free_act])
        return np.concatenate(parts)

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.free_state)
        x = self.x0.copy()
        x[self.free_state] = z[:k]
        if self.e_idx is not None:
            x = project_to_energy(self.model, x, self.energy, self.e_idx)
        if self.policy is not None:
            u = policy_action(self.policy, x) if np.isfinite(x).all() else np.full(self.m, np.nan)
        else:
            u = self.u0.copy()
            u[self.free_act] = z[k:]
        return x, u

    def stride_state(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, str | None]:
        if not (np.isfinite(x).all() and np.isfinite(u).all()):
            return np.full(self.n, np.nan), "left the domain (no state on the energy level)"
        try:
            s = self.model.stride(x, u, ground=self.ground)
        except ValueError as exc:
            return np.full(self.n, np.nan), f"invalid stride input: {exc}"
        if s.failure is not None:
            return np.full(self.n, np.nan), s.failure
        return np.asarray(s.state, dtype=np.float64), None

    def residual_vec(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                     str | None]:
        x, u = self.unpack(z)
        Px, why = self.stride_state(x, u)
        return (Px - x)[self.rows], x, u, Px, why

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dF/dz, closed-loop dP/dx) at (x, u)."""
        need_u = self.policy is not None or bool(self.free_act)
        _, Jx, Ju = linearize(self.model, x, u, ground=self.ground, step=self.step,
                              method=self.method, need_action=need_u)
        Jcl = Jx
        if self.policy is not None:
            Jcl = Jx + Ju @ policy_jacobian(self.policy, x, self.step)
        k = len(self.free_state)
        D = np.zeros((self.n, k))
        for j, i in enumerate(self.free_state):
            D[i, j] = 1.0
        if self.e_idx is not None and k:
            g = energy_gradient(self.model, x)
            for j, i in enumerate(self.free_state):
                D[self.e_idx, j] = -g[i] / g[self.e_idx]
        cols = [(Jcl @ D - D)[self.rows]]
        if self.free_act:
            cols.append(Ju[:, self.free_act][self.rows])
        return np.hstack(cols), Jcl


def _failed_result(problem: _Problem, x, u, residual, iterations, reason) -> FixedPoint:
    n = problem.n
    return FixedPoint(np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), False,
                      float(residual), iterations, np.full(n, np.nan, dtype=complex),
                      np.zeros(n, dtype=bool), np.full(n, np.nan, dtype=complex), math.nan,
                      False, np.full((n, n), np.nan), reason, None, {})


#: the solvers of :func:`find_fixed_point` (its ``method=``)
SOLVERS = ("single_shooting", "multiple_shooting", "collocation")
#: the Jacobian methods of ``linearize`` (``jacobian=``; formerly ``method=``, still accepted)
JACOBIAN_METHODS = ("auto", "exact", "fd")


def _solver_and_jacobian(method: Any, jacobian: Any) -> tuple[str, str]:
    """(solver, Jacobian method) from ``method=`` and ``jacobian=``. ``method`` names a
    solver ("single" is short for "single_shooting"); a Jacobian method given as
    ``method`` (the keyword's former meaning) selects single shooting with that
    Jacobian."""
    if jacobian not in JACOBIAN_METHODS:
        raise ValueError(f"jacobian must be one of {JACOBIAN_METHODS}, got {jacobian!r}")
    if method == "single":
        method = "single_shooting"
    if method in JACOBIAN_METHODS:
        if jacobian not in ("auto", method):
            raise ValueError(f"method={method!r} (a Jacobian method: the keyword's former "
                             f"meaning) conflicts with jacobian={jacobian!r}; use "
                             f"method='single_shooting', jacobian=...")
        return "single_shooting", method
    if method not in SOLVERS:
        raise ValueError(f"method must be one of {SOLVERS} (or, as formerly, a Jacobian "
                         f"method {JACOBIAN_METHODS}), got {method!r}")
    return method, jacobian


def find_fixed_point(model: Model, state_guess: Any, action: Any = None, energy: float | None = None,
                     free_action: bool | Sequence[str | int] = False,
                     fixed: Sequence[str | int] = (), policy: Callable[[np.ndarray], Any] | None = None,
                     tol: float = 1e-12,
                     max_iter: int = 50, *, method: str = "single_shooting",
                     jacobian: str = "auto", eliminate: str | int | None = None,
                     ground: float = 0.0, step: float | Sequence[float] | None = None,
                     segments: int | None = None, mesh: int | None = None) -> FixedPoint:
    """Find a periodic gait x* = P(x*, u*) by single shooting (Newton + line search),
    multiple shooting or collocation.

    Args:
        model: any model (``stride``, ``state_names``, ``action_names``, ``energy``);
            multiple shooting and collocation need its hybrid phases
            (:class:`~slip_envs.models.hybrid.HasHybridPhases`).
        state_guess: starting section state (SI units).
        action: the held action, or the starting guess of the free action coordinates.
        energy: work on the energy level set E(x) = energy [J] (energy-conserving models).
        free_action: True, or names/indices of action coordinates to solve for.
        fixed: names/indices of state coordinates held at their guessed values.
        policy: callable obs -> action for the closed loop (excludes ``free_action``;
            not with collocation).
        tol: convergence threshold: on the scaled residual (single shooting, module
            docstring) or on the lifted system's defect in natural units (multiple
            shooting, collocation's polish; ``slip_envs.analysis.shooting``).
        max_iter: Newton iteration cap.
        method: the solver: "single_shooting" (default; "single" for short),
            "multiple_shooting" (:mod:`slip_envs.analysis.shooting`) or "collocation"
            (:mod:`slip_envs.analysis.collocation`, the ``[opt]`` extra). For backward
            compatibility a Jacobian method ("auto", "exact", "fd"), the keyword's
            former meaning, selects single shooting with that Jacobian.
        jacobian: how the stride map's Jacobian is computed, "auto", "exact" or "fd"
            (see ``linearize``): single shooting's Newton steps, and the multipliers of
            every solver.
        eliminate: with ``energy``, the coordinate computed from E (name or index).
        ground: relative height of the next stance's ground [m] (0: flat).
        step: finite-difference step(s) for ``jacobian="fd"`` (and a policy's Jacobian).
        segments: shooting segments per numerically integrated phase (multiple
            shooting; default ``shooting.DEFAULT_SEGMENTS``; collocation: the Newton
            polish).
        mesh: collocation intervals per segment (collocation only; default
            ``collocation.DEFAULT_MESH``).

    Returns a :class:`FixedPoint` (``solver`` names the method); it never raises for a
    failing stride (``failure`` says what happened), only for bad arguments
    (ValueError) and, for collocation without casadi, ImportError. Whatever the solver,
    ``residual`` is max |P(x*) - x*| / max(1, |x*|) with the model's stride map P and the
    multipliers come from P's Jacobian at x*.
    """
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 0):
        raise ValueError(f"max_iter must be an integer >= 0, got {max_iter!r}")
    if not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol must be finite and > 0, got {tol!r}")
    solver, jac = _solver_and_jacobian(method, jacobian)
    if solver == "single_shooting" and segments is not None:
        raise ValueError("segments= applies to method='multiple_shooting' or 'collocation'")
    if solver != "collocation" and mesh is not None:
        raise ValueError("mesh= applies to method='collocation' only")
    pr = _Problem(model, state_guess, action, energy, free_action, fixed, policy, jac,
                  eliminate, ground, step)
    if solver == "multiple_shooting":
        from slip_envs.analysis.shooting import multiple_shooting

        return multiple_shooting(pr, tol, int(max_iter), segments)
    if solver == "collocation":
        from slip_envs.analysis.collocation import collocation

        return collocation(pr, tol, int(max_iter), segments, mesh)
    z = pr.z0()
    F, x, u, Px, why = pr.residual_vec(z)
    if why is not None:
        return _failed_result(pr, x, u, math.inf, 0, f"stride failed at the initial guess: {why}")
    res = scaled_residual(x, Px)
    it = 0
    reason = None
    while res > tol and it < max_iter:
        it += 1
        Jf, _ = pr.jacobian(x, u)
        if not np.isfinite(Jf).all():
            reason = "Jacobian not finite (a stride fails next to the iterate)"
            break
        dz = np.linalg.lstsq(Jf, -F, rcond=None)[0]
        f0 = float(np.linalg.norm(F))
        t = 1.0
        accepted = False
        last_why = None
        while t >= MIN_STEP_FRACTION:
            Fn, xn, un, Pn, why = pr.residual_vec(z + t * dz)
            if why is None:
                fn = float(np.linalg.norm(Fn))
                if fn <= (1.0 - ARMIJO * t) * f0:
                    accepted = True
                    break
            else:
                last_why = why
            t *= 0.5
        if not accepted:
            # at the noise floor the full Newton step may not decrease |F|: accept it if
            # the true residual does not grow, else stop
            Fn, xn, un, Pn, why = pr.residual_vec(z + dz)
            rn = scaled_residual(xn, Pn) if why is None else math.inf
            if rn <= res:
                z, F, x, u, Px, res = z + dz, Fn, xn, un, Pn, rn
            reason = ("line search failed" +
                      (f" (stride failures: {last_why})" if last_why else ""))
            break
        z = z + t * dz
        F, x, u, Px = Fn, xn, un, Pn
        res = scaled_residual(x, Px)
    converged = res <= tol
    if converged:
        reason = None
    elif reason is None:
        reason = f"no convergence in {max_iter} iterations"
    return fixed_point_at(pr, x, u, Px, res, it, converged, reason)


def fixed_point_at(pr: _Problem, x: np.ndarray, u: np.ndarray, Px: np.ndarray,
                   residual: float, iterations: int, converged: bool, reason: str | None,
                   solver: str = "single_shooting",
                   solver_info: dict[str, Any] | None = None) -> FixedPoint:
    """The :class:`FixedPoint` at (x, u) found by a solver: the stride map's Jacobian
    there, its multipliers (the energy direction labelled trivial) and the stride's
    facts. ``Px`` is the stride map's P(x, u) (NaN for a failed stride)."""
    info = dict(solver_info or {})
    model = pr.model
    if not np.isfinite(Px).all():
        fp = _failed_result(pr, x, u, residual, iterations, reason)
        fp.solver, fp.solver_info = solver, info
        return fp
    # linearization and multipliers at the final iterate
    try:
        _, J = pr.jacobian(x, u)
    except ValueError as exc:  # pragma: no cover - defensive
        fp = _failed_result(pr, x, u, residual, iterations, f"linearization failed: {exc}")
        fp.solver, fp.solver_info = solver, info
        return fp
    E = None
    invariants = None
    if model.conserves_energy:
        try:
            E = float(model.energy(x))
            gE = energy_gradient(model, x)
            if np.isfinite(gE).all() and np.linalg.norm(gE) > 0.0:
                invariants = [gE]
        except (TypeError, ValueError):
            E, invariants = None, None
    if np.isfinite(J).all():
        rep = classify_multipliers(J, invariants=invariants)
        mult, triv, nontriv, max_abs, stable = (rep.multipliers, rep.trivial, rep.nontrivial,
                                                rep.max_abs, rep.stable)
    else:
        n = pr.n
        mult = np.full(n, np.nan, dtype=complex)
        triv = np.zeros(n, dtype=bool)
        nontriv = mult.copy()
        max_abs, stable = math.nan, False
    facts = _stride_facts(model, x, u, pr.ground)
    return FixedPoint(x, u, converged, residual, iterations, mult, triv, nontriv, max_abs,
                      bool(converged and stable), J, reason, E, facts, solver, info)


def _same(a: FixedPoint, b: FixedPoint, tol: float) -> bool:
    return scaled_distance(np.concatenate([b.state, b.action]),
                           np.concatenate([a.state, a.action])) <= tol


def find_fixed_points(model: Model, starts: Any, action: Any = None, energy: float | None = None,
                      *, actions: Any = None, dedup_tol: float = DEDUP_TOL,
                      keep_failed: bool = False, **kwargs: Any) -> list[FixedPoint]:
    """Every fixed point reached from a set of starting states, deduplicated.

    Args:
        starts: starting states, shape (N, n_state). With ``energy=`` only the free
            coordinates matter (the eliminated one is recomputed).
        action: the action (or the free-action guess) for every start.
        actions: optional per-start actions, shape (N, n_action), instead of ``action``.
        energy: as in :func:`find_fixed_point`.
        dedup_tol: two converged points closer than this (scaled like the residual, on
            state and action together) are one.
        keep_failed: also return the non-converged results (not deduplicated).
        **kwargs: passed to :func:`find_fixed_point` (free_action, fixed, policy, tol, ...).

    Returns the converged fixed points (stable and unstable branches alike), sorted by
    their first state coordinate, then the failures if ``keep_failed``.

    A model with ``stride_batch`` has its starts screened first in one batch: starts
    whose first stride fails are skipped (they cannot converge). Results are the same as
    without the screening (and with ``keep_failed`` every start is solved).
    """
    S = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    n = len(model.state_names)
    if S.shape[1] != n:
        raise ValueError(f"starts must have shape (N, {n}), got {S.shape}")
    if actions is not None:
        A = np.atleast_2d(np.asarray(actions, dtype=np.float64))
        if A.shape[0] != S.shape[0]:
            raise ValueError(f"actions must have one row per start, got {A.shape} for {S.shape}")
    found: list[FixedPoint] = []
    failed: list[FixedPoint] = []
    hopeless = _first_strides_fail(model, S, A if actions is not None else None, action,
                                   energy, kwargs) if not keep_failed else np.zeros(len(S), bool)
    for i, x0 in enumerate(S):
        if hopeless[i]:
            continue  # Newton would stop at its first stride: not a fixed point
        u0 = A[i] if actions is not None else action
        fp = find_fixed_point(model, x0, u0, energy, **kwargs)
        if not fp.converged:
            failed.append(fp)
            continue
        if not any(_same(fp, q, dedup_tol) for q in found):
            found.append(fp)
    found.sort(key=lambda p: tuple(p.state))
    return found + (failed if keep_failed else [])


def _first_strides_fail(model: Model, S: np.ndarray, A: np.ndarray | None, action: Any,
                        energy: float | None, kwargs: dict[str, Any]) -> np.ndarray:
    """(N,) bool: the starts whose first Newton iterate (the start on the energy level,
    with its action, as :func:`find_fixed_point` forms it) has a failing stride, found by
    one ``stride_batch`` call. Such a start cannot give a fixed point, so
    :func:`find_fixed_points` skips it. All False (no screening) for a model without the
    batch ability, where a loop of strides would save nothing over Newton's own."""
    out = np.zeros(len(S), dtype=bool)
    if len(S) < 2 or not has_ability(model, HasStrideBatch):
        return out
    from slip_envs.analysis.engines import batch_strides

    rows, xs, us = [], [], []
    for i, x0 in enumerate(S):
        try:
            pr = _Problem(model, x0, A[i] if A is not None else action, energy,
                          kwargs.get("free_action", False), kwargs.get("fixed", ()),
                          kwargs.get("policy"), kwargs.get("method", "auto"),
                          kwargs.get("eliminate"), kwargs.get("ground", 0.0),
                          kwargs.get("step"))
            x, u = pr.unpack(pr.z0())
        except ValueError:
            continue  # find_fixed_point reports it
        if np.isfinite(x).all() and np.isfinite(u).all():
            rows.append(i)
            xs.append(x)
            us.append(u)
    if rows:
        ground = float(kwargs.get("ground", 0.0))
        try:
            b = batch_strides(model, np.array(xs), np.array(us),
                              np.full(len(rows), ground) if ground != 0.0 else None)
        except ValueError:
            return out  # e.g. an action out of range: each start reports it itself
        out[np.array(rows)[~b.ok]] = True
    return out


# --- bifurcations -----------------------------------------------------------------------
@dataclass
class Bifurcation:
    """A point where a branch of fixed points loses stability as a parameter varies.

    Attributes:
        kind: "fold" (saddle-node: a nontrivial multiplier +1) or "flip" (period
            doubling: a multiplier -1).
        fixed_point: the fixed point at the bifurcation (state, action, multipliers).
        parameter: the action coordinate that was varied (name).
        value: its value at the bifurcation.
        test_function: det(Jr - I) (fold) or det(Jr + I) (flip) there, Jr being the
            Jacobian on the energy level set; ~0.
        converged: the augmented Newton solve reached ``tol``.
    """

    kind: str
    fixed_point: FixedPoint
    parameter: str
    value: float
    test_function: float
    converged: bool


def locate_bifurcation(model: Model, state_guess: Any, action: Any, kind: str = "fold",
                       parameter: str | int = 0, energy: float | None = None,
                       tol: float = 1e-10, max_iter: int = 40, *, method: str = "auto",
                       eliminate: str | int | None = None, param_step: float = 1e-6
                       ) -> Bifurcation:
    """Locate a fold (multiplier +1) or flip (multiplier -1) in one action coordinate.

    Newton on the augmented system {P(x, u) - x = 0 (on the energy level if given),
    det(Jr -/+ I) = 0} in the unknowns (free state coordinates, u_parameter), with a
    finite-difference Jacobian of the augmented residual (the inner Jacobian Jr comes
    from ``linearize``, exact for SLIP). Start near the bifurcation (e.g. from the
    last stable cell of a sweep).
    """
    if kind not in ("fold", "flip"):
        raise ValueError(f"kind must be 'fold' or 'flip', got {kind!r}")
    sign = -1.0 if kind == "fold" else 1.0
    pr = _Problem(model, state_guess, action, energy, [parameter], (), None, method,
                  eliminate, 0.0, None)
    anames = tuple(model.action_names)
    p_idx = pr.free_act[0]

    def invariants(x):
        if model.conserves_energy:
            g = energy_gradient(model, x)
            if np.isfinite(g).all() and np.linalg.norm(g) > 0:
                return [g]
        return None

    def G(w):
        F, x, u, Px, why = pr.residual_vec(w)
        if why is not None:
            return np.full(len(pr.rows) + 1, np.nan)
        _, Jx, _ = linearize(model, x, u, method=method, need_action=False)
        inv = invariants(x)
        Jr = restrict_to_invariants(Jx, inv)[0] if inv else Jx
        test = float(np.linalg.det(Jr + sign * np.eye(Jr.shape[0])))
        return np.concatenate([F, [test]])

    w = pr.z0()
    Gw = G(w)
    it = 0
    while it < max_iter and np.isfinite(Gw).all() and np.max(np.abs(Gw)) > tol:
        it += 1
        h = param_step * np.maximum(np.abs(w), 1.0)
        cols = []
        for i in range(w.size):
            e = np.zeros_like(w)
            e[i] = h[i]
            cols.append((G(w + e) - G(w - e)) / (2.0 * h[i]))
        JG = np.column_stack(cols)
        if not np.isfinite(JG).all():
            break
        dw = np.linalg.lstsq(JG, -Gw, rcond=None)[0]
        t = 1.0
        g0 = float(np.linalg.norm(Gw))
        while t >= MIN_STEP_FRACTION:
            Gn = G(w + t * dw)
            if np.isfinite(Gn).all() and np.linalg.norm(Gn) <= (1 - ARMIJO * t) * g0:
                break
            t *= 0.5
        else:
            break
        w = w + t * dw
        Gw = Gn
    x, u = pr.unpack(w)
    # polish the fixed point itself at the found parameter value
    fp = find_fixed_point(model, x, u, energy=energy, jacobian=method, eliminate=eliminate,
                          tol=1e-12)
    test = float(Gw[-1]) if np.isfinite(Gw).all() else math.nan
    ok = bool(np.isfinite(Gw).all() and np.max(np.abs(Gw)) <= tol)
    return Bifurcation(kind, fp, anames[p_idx], float(u[p_idx]), test, ok)
