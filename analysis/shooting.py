"""Periodic gaits by multiple shooting over the hybrid phases of a stride (notes §1.3, §6.1).

Single shooting (:func:`slip_envs.analysis.fixed_points.find_fixed_point`) solves
P(x) − x = 0 through whole strides: every iterate must survive a complete stride, and on
a strongly unstable gait a small change of x grows by the multipliers within the stride.
Multiple shooting cuts the stride into short *segments* along the model's hybrid phases
(``slip_envs.models.hybrid``: e.g. SLIP's fall, stance and rise) and solves for all of
them at once:

* unknowns: the free section coordinates z (exactly as single shooting parametrizes them:
  held coordinates, the energy level set, free actions, a policy), the start state of
  every segment but the first (which is the section state mapped into the first phase),
  and the duration T_p of every phase; a phase that the model integrates numerically
  (a stance) is cut into ``segments`` equal segments of T_p / segments each, a closed-form
  phase (flight) is one segment;
* equations: continuity (the next segment starts where the flow of the previous one
  ends, s_{k+1} − Φ(s_k, T_p/K) = 0), the event that ends each phase (its guard,
  e.g. the touchdown height y − l0 sin β = 0, the liftoff |r| − l0 = 0, the apex vy = 0),
  the phase transitions (the next phase starts at the transition of the phase's end
  state) and periodicity at the section (the section state after the last phase equals
  x, on the coordinates single shooting keeps).

Each segment is integrated by the model's own compiled (or closed-form) flow, which
also gives its state-transition matrix, so the Jacobian of the whole system is exact
(the small algebraic maps, guards, transitions and the section embedding, are
differentiated by central differences). The system is square exactly when single
shooting's is; it is solved by Newton's method in natural units (``Phase.units``,
``HybridCycle.time_unit``) with the least-squares step and the backtracking line search
of single shooting. A trial point whose durations are not positive, or whose segment
flow fails, is rejected by the line search: no iterate needs a complete stride, only its
segments. Should the line search stall (a local minimum of |R| along the Newton
direction), ``scipy.optimize.least_squares`` (trust-region reflective, durations bounded
below) is run from the starting trajectory with the same exact Jacobian
(``solver_info["lifted_solver"]`` says which solved it).

Convergence: the largest scaled equation (``defect``, in natural units) is at most
``tol``. The returned :class:`~slip_envs.analysis.fixed_points.FixedPoint` is then
checked against the model's own stride map: its ``residual`` is single shooting's
max |P(x*) − x*| / max(1, |x*|) with P the model's ``stride``, and ``converged``
requires it to be at most :data:`STRIDE_CHECK_TOL` (both integrations are accurate to
~1e-10, so they agree to that; a larger residual means the orbit found is not the
model's stride, e.g. it crosses an event the wrong way). The multipliers come from the
stride map's Jacobian at x*, exactly as for single shooting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from slip_envs.analysis.linearize import policy_jacobian
from slip_envs.models.hybrid import HasHybridPhases, HybridCycle, evaluate

if TYPE_CHECKING:
    from slip_envs.analysis.fixed_points import _Problem

#: default number of shooting segments of each numerically integrated phase (stance) [-]
DEFAULT_SEGMENTS = 4
#: the model's stride map must return the multiple-shooting solution to within this
#: (scaled like the fixed-point residual) for it to count as converged [-]
STRIDE_CHECK_TOL = 1e-8
#: central-difference step of the algebraic maps (guards, transitions, the section
#: embedding), in units of each coordinate's natural unit [-]
MAP_FD_STEP = 1e-6
#: Armijo sufficient-decrease constant of the line search [-]
ARMIJO = 1e-4
#: smallest line-search step fraction before giving up [-]
MIN_STEP_FRACTION = 2.0**-30
#: the trust-region fallback: a phase lasts at least this many time units [-], ...
MIN_DURATION = 1e-6
#: ... a trial point outside the domain gets this residual in every equation [-], ...
TRUST_REGION_PENALTY = 1e3
#: ... its tolerances on the step, the cost and the gradient [-] (to round-off: the
#: result is judged by its defect against ``tol``) ...
TRUST_REGION_XTOL = 1e-15
#: ... and at most this many residual evaluations per allowed Newton iteration [-]
TRUST_REGION_EVALS_PER_ITER = 4


@dataclass
class LiftedSolution:
    """The outcome of a multiple-shooting solve.

    Attributes:
        state: the section state x* [SI]. action: u*.
        converged: ``defect <= tol``.
        defect: the largest equation of the lifted system, in natural units [-].
        iterations: Newton iterations taken.
        failure: None, or why the solve stopped.
        durations: the duration of each phase [s].
        segments: per phase, the start state of each of its segments [SI].
        phase_names: the phases' names.
        method: "newton", or "newton+trust_region" when the fallback solved it.
    """

    state: np.ndarray
    action: np.ndarray
    converged: bool
    defect: float
    iterations: int
    failure: str | None
    durations: np.ndarray
    segments: list[list[np.ndarray]] = field(default_factory=list)
    phase_names: tuple[str, ...] = ()
    method: str = "newton"


def cycle_of(model: Any, ground: float) -> HybridCycle:
    """The model's :class:`~slip_envs.models.hybrid.HybridCycle` (ability
    :class:`~slip_envs.models.hybrid.HasHybridPhases`), or ValueError naming the model."""
    if not isinstance(model, HasHybridPhases):
        raise ValueError(f"{type(model).__name__} has no hybrid-phase description "
                         "(hybrid_phases), which multiple shooting and collocation need; "
                         "use method='single_shooting'")
    return model.hybrid_phases(ground=ground)


def check_segments(segments: Any) -> int:
    """A valid segment count (int >= 1), or ValueError."""
    if segments is None:
        return DEFAULT_SEGMENTS
    if isinstance(segments, (bool, np.bool_)) or not isinstance(segments, (int, np.integer)) \
            or segments < 1:
        raise ValueError(f"segments must be an integer >= 1, got {segments!r}")
    return int(segments)


def _map_jacobian(fn: Any, s: np.ndarray, u: np.ndarray, s_units: np.ndarray,
                  u_units: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fn(s, u), d fn/ds, d fn/du) of an algebraic map written against ``xp``, by
    central differences of MAP_FD_STEP natural units."""
    f0 = evaluate(fn, s, u)
    shape = f0.shape
    ds = np.empty(shape + (s.size,))
    du = np.empty(shape + (u.size,))
    for i in range(s.size):
        h = MAP_FD_STEP * s_units[i]
        sp, sm = s.copy(), s.copy()
        sp[i] += h
        sm[i] -= h
        ds[..., i] = (evaluate(fn, sp, u) - evaluate(fn, sm, u)) / (2.0 * h)
    for j in range(u.size):
        h = MAP_FD_STEP * u_units[j]
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        du[..., j] = (evaluate(fn, s, up) - evaluate(fn, s, um)) / (2.0 * h)
    return f0, ds, du


class _Invalid(Exception):
    """A trial point outside the domain (a non-positive duration, a failed flow)."""


class LiftedProblem:
    """The multiple-shooting system of a :class:`HybridCycle` around a single-shooting
    parametrization ``problem`` (``fixed_points._Problem``: held coordinates, energy
    level set, free actions, policy). See the module docstring."""

    def __init__(self, cycle: HybridCycle, problem: "_Problem", segments: int) -> None:
        self.cycle = cycle
        self.pr = problem
        self.phases = cycle.phases
        self.K = [segments if ph.split else 1 for ph in self.phases]
        self.nz = problem.n_unknowns
        z_units = [cycle.section_units[i] for i in problem.free_state]
        z_units += [cycle.action_units[j] for j in problem.free_act]
        units = list(z_units)
        self.block: dict[tuple[int, int], int] = {}
        offset = self.nz
        for p, ph in enumerate(self.phases):
            for k in range(self.K[p]):
                if p == 0 and k == 0:
                    continue
                self.block[(p, k)] = offset
                offset += ph.dim
                units += list(ph.units)
        self.t_index = list(range(offset, offset + len(self.phases)))
        units += [cycle.time_unit] * len(self.phases)
        self.size = offset + len(self.phases)
        #: equations: the system is square exactly when single shooting's is
        self.n_equations = self.size - self.nz + len(problem.rows)
        self.units = np.array(units, dtype=np.float64)
        self.section_units = np.asarray(cycle.section_units, dtype=np.float64)
        self.action_units = np.asarray(cycle.action_units, dtype=np.float64)
        self.rows = list(problem.rows)

    # --- the unknowns --------------------------------------------------------------
    def pack(self, z: np.ndarray, segments: Sequence[Sequence[np.ndarray]],
             durations: Sequence[float]) -> np.ndarray:
        """The unknown vector from z, the segments' start states and the durations."""
        w = np.empty(self.size)
        w[:self.nz] = z
        for (p, k), off in self.block.items():
            w[off:off + self.phases[p].dim] = segments[p][k]
        w[self.t_index] = durations
        return w

    def initial(self, z: np.ndarray, guess: Sequence[tuple[np.ndarray, float]] | None = None
                ) -> np.ndarray:
        """The unknowns along a guessed trajectory: each phase from its guessed start
        state (``HybridCycle.guess`` at the section state of z by default), its segments'
        starts by the phase's own flow."""
        x, u = self.pr.unpack(z)
        if not (np.isfinite(x).all() and np.isfinite(u).all()):
            raise ValueError("the initial guess is outside the domain (no state on the "
                             "energy level)")
        if guess is None:
            guess = self.cycle.guess(x, u)
        segs, durs = [], []
        for p, ph in enumerate(self.phases):
            s, T = np.asarray(guess[p][0], dtype=np.float64), float(guess[p][1])
            if p == 0:
                s = evaluate(self.cycle.start, x, u)
            if not (T > 0.0 and math.isfinite(T)):
                raise ValueError(f"the guessed {ph.name} duration {T!r} s is not positive")
            starts = [s]
            for _ in range(self.K[p] - 1):
                fl = ph.flow(starts[-1], T / self.K[p], u)
                if not fl.ok:
                    raise ValueError(f"the {ph.name} flow fails along the initial guess")
                starts.append(fl.state)
            segs.append(starts)
            durs.append(T)
        return self.pack(z, segs, durs)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[list[np.ndarray]],
                                              np.ndarray]:
        """(x, u, segment start states per phase, durations) of the unknowns w."""
        x, u = self.pr.unpack(w[:self.nz])
        start = evaluate(self.cycle.start, x, u)
        segs = []
        for p, ph in enumerate(self.phases):
            row = []
            for k in range(self.K[p]):
                if p == 0 and k == 0:
                    row.append(start)
                else:
                    off = self.block[(p, k)]
                    row.append(w[off:off + ph.dim].copy())
            segs.append(row)
        return x, u, segs, w[self.t_index].copy()

    # --- d(x, u)/dz ------------------------------------------------------------------
    def _dxu_dz(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dx/dz (n x nz) and du/dz (m x nz), as ``_Problem.jacobian`` builds them."""
        from slip_envs.analysis.fixed_points import energy_gradient

        pr = self.pr
        k = len(pr.free_state)
        Dx = np.zeros((pr.n, self.nz))
        for j, i in enumerate(pr.free_state):
            Dx[i, j] = 1.0
        if pr.e_idx is not None and k:
            g = energy_gradient(pr.model, x)
            for j, i in enumerate(pr.free_state):
                Dx[pr.e_idx, j] = -g[i] / g[pr.e_idx]
        Du = np.zeros((pr.m, self.nz))
        if pr.policy is not None:
            Du = policy_jacobian(pr.policy, x, pr.step) @ Dx
        else:
            for j, a in enumerate(pr.free_act):
                Du[a, k + j] = 1.0
        return Dx, Du

    # --- the equations -------------------------------------------------------------
    def equations(self, w: np.ndarray, jacobian: bool = True
                  ) -> tuple[np.ndarray, np.ndarray | None]:
        """(R(w), dR/dw): the scaled equations (module docstring) and their Jacobian in
        the unscaled unknowns. Raises _Invalid outside the domain."""
        cyc = self.cycle
        x, u = self.pr.unpack(w[:self.nz])
        if not (np.isfinite(x).all() and np.isfinite(u).all()):
            raise _Invalid("no state on the energy level")
        if jacobian:
            Dx, Du = self._dxu_dz(x)
            Dx_w = np.zeros((x.size, self.size))
            Du_w = np.zeros((u.size, self.size))
            Dx_w[:, :self.nz] = Dx
            Du_w[:, :self.nz] = Du
        s0, ds0_x, ds0_u = _map_jacobian(cyc.start, x, u, self.section_units,
                                         self.action_units)
        res: list[np.ndarray] = []
        rows: list[np.ndarray] = []
        for p, ph in enumerate(self.phases):
            T = w[self.t_index[p]]
            if not (T > 0.0 and math.isfinite(T)):
                raise _Invalid(f"non-positive {ph.name} duration")
            tau = T / self.K[p]
            units = np.asarray(ph.units)
            for k in range(self.K[p]):
                if p == 0 and k == 0:
                    s = s0
                    ds = ds0_x @ Dx_w + ds0_u @ Du_w if jacobian else None
                else:
                    off = self.block[(p, k)]
                    s = w[off:off + ph.dim]
                    if jacobian:
                        ds = np.zeros((ph.dim, self.size))
                        ds[:, off:off + ph.dim] = np.eye(ph.dim)
                fl = ph.flow(np.array(s, dtype=np.float64), tau, u)
                if not fl.ok:
                    raise _Invalid(f"the {ph.name} flow failed")
                e = fl.state
                de = None
                if jacobian:
                    de = fl.d_state @ ds + fl.d_action @ Du_w
                    de[:, self.t_index[p]] += fl.d_time / self.K[p]
                if k < self.K[p] - 1:  # continuity inside the phase
                    off = self.block[(p, k + 1)]
                    res.append((w[off:off + ph.dim] - e) / units)
                    if jacobian:
                        J = -de
                        J[:, off:off + ph.dim] += np.eye(ph.dim)
                        rows.append(J / units[:, None])
                    continue
                # the event that ends the phase
                gv, g_s, g_u = _map_jacobian(ph.guard, e, u, units, self.action_units)
                res.append(np.atleast_1d(gv / ph.guard_unit))
                if jacobian:
                    rows.append(((g_s @ de + g_u @ Du_w) / ph.guard_unit)[None, :])
                tv, t_s, t_u = _map_jacobian(ph.transition, e, u, units, self.action_units)
                if p < len(self.phases) - 1:  # the next phase starts at the transition
                    nxt = self.phases[p + 1]
                    off = self.block[(p + 1, 0)]
                    nu = np.asarray(nxt.units)
                    res.append((w[off:off + nxt.dim] - tv) / nu)
                    if jacobian:
                        J = -(t_s @ de + t_u @ Du_w)
                        J[:, off:off + nxt.dim] += np.eye(nxt.dim)
                        rows.append(J / nu[:, None])
                else:  # periodicity at the section
                    su = self.section_units[self.rows]
                    res.append((tv - x)[self.rows] / su)
                    if jacobian:
                        J = t_s @ de + t_u @ Du_w - Dx_w
                        rows.append(J[self.rows] / su[:, None])
        R = np.concatenate(res)
        if not np.isfinite(R).all():
            raise _Invalid("non-finite equations")
        return R, (np.vstack(rows) if jacobian else None)

    def event_directions(self, w: np.ndarray) -> str | None:
        """None if every phase's guard crosses zero in its documented direction at the
        solution w, else a sentence naming the first phase that does not."""
        x, u, segs, durs = self.unpack(w)
        for p, ph in enumerate(self.phases):
            fl = ph.flow(segs[p][-1], durs[p] / self.K[p], u)
            if not fl.ok:
                return f"the {ph.name} flow failed at the solution"
            _, g_s, _ = _map_jacobian(ph.guard, fl.state, u, np.asarray(ph.units),
                                      self.action_units)
            rate = float(np.atleast_1d(g_s @ fl.d_time)[0])
            if not rate * ph.guard_direction > 0.0:
                return (f"the {ph.name} phase ends on its event crossed the wrong way "
                        f"(rate {rate:.3g}, expected sign {ph.guard_direction:+d})")
        return None

    def defect(self, w: np.ndarray) -> float:
        """max |R(w)| (inf outside the domain)."""
        try:
            R, _ = self.equations(w, jacobian=False)
        except (_Invalid, ValueError):
            return math.inf
        return float(np.max(np.abs(R))) if R.size else 0.0


def solve_lifted(lifted: LiftedProblem, w0: np.ndarray, tol: float, max_iter: int
                 ) -> LiftedSolution:
    """Newton's method with a backtracking line search on the lifted system, in the
    natural units of the unknowns (module docstring)."""
    w = np.array(w0, dtype=np.float64)
    reason = None
    try:
        R, J = lifted.equations(w)
    except (_Invalid, ValueError) as exc:
        return _solution(lifted, w, False, math.inf, 0, f"the initial trajectory is "
                         f"outside the domain: {exc}")
    units = lifted.units
    defect = float(np.max(np.abs(R))) if R.size else 0.0
    it = 0
    while defect > tol and it < max_iter:
        it += 1
        if not np.isfinite(J).all():
            reason = "Jacobian not finite"
            break
        dw = units * np.linalg.lstsq(J * units[None, :], -R, rcond=None)[0]
        f0 = float(np.linalg.norm(R))
        t = 1.0
        accepted = False
        while t >= MIN_STEP_FRACTION:
            try:
                Rn, Jn = lifted.equations(w + t * dw)
            except (_Invalid, ValueError):
                t *= 0.5
                continue
            if float(np.linalg.norm(Rn)) <= (1.0 - ARMIJO * t) * f0:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            # at the noise floor the full step may not decrease |R|: take it if the
            # largest equation does not grow, else stop
            try:
                Rn, Jn = lifted.equations(w + dw)
                dn = float(np.max(np.abs(Rn)))
            except (_Invalid, ValueError):
                dn = math.inf
            if dn <= defect:
                w, R, J, defect = w + dw, Rn, Jn, dn
            reason = "line search failed"
            break
        w = w + t * dw
        R, J = Rn, Jn
        defect = float(np.max(np.abs(R))) if R.size else 0.0
    converged = defect <= tol
    if converged:
        return _solution(lifted, w, True, defect, it, None)
    if reason is None:
        reason = f"no convergence in {max_iter} iterations"
    # Newton's line search stalls where |R| has a local minimum along the Newton
    # direction; a trust-region least-squares solve from the start often gets around it
    tr = _trust_region(lifted, np.array(w0, dtype=np.float64), max_iter)
    if tr is not None:
        w_tr, d_tr, n_tr = tr
        if d_tr <= tol or d_tr < defect:
            ok = d_tr <= tol
            return _solution(lifted, w_tr, ok, d_tr, it + n_tr,
                             None if ok else f"{reason}; trust region: no convergence",
                             "newton+trust_region")
    return _solution(lifted, w, False, defect, it, reason)


def _trust_region(lifted: LiftedProblem, w0: np.ndarray, max_iter: int
                  ) -> tuple[np.ndarray, float, int] | None:
    """``scipy.optimize.least_squares`` (trust-region reflective, the durations bounded
    below by MIN_DURATION time units) on the scaled system from w0: (w, defect, Jacobian
    evaluations), or None if it cannot start. A trial point outside the domain gets a
    large constant residual (TRUST_REGION_PENALTY), which shrinks the trust region."""
    from scipy.optimize import least_squares

    units = lifted.units

    def fun(ws: np.ndarray) -> np.ndarray:
        try:
            return lifted.equations(ws * units, jacobian=False)[0]
        except (_Invalid, ValueError):
            return np.full(lifted.n_equations, TRUST_REGION_PENALTY)

    def jac(ws: np.ndarray) -> np.ndarray:
        try:
            return lifted.equations(ws * units)[1] * units[None, :]
        except (_Invalid, ValueError):
            return np.zeros((lifted.n_equations, lifted.size))

    lower = np.full(lifted.size, -np.inf)
    lower[lifted.t_index] = MIN_DURATION
    ws0 = w0 / units
    ws0[lifted.t_index] = np.maximum(ws0[lifted.t_index], 2.0 * MIN_DURATION)
    if not np.all(np.isfinite(fun(ws0)) & (np.abs(fun(ws0)) < TRUST_REGION_PENALTY)):
        return None
    try:
        r = least_squares(fun, ws0, jac=jac, method="trf", bounds=(lower, np.inf),
                          xtol=TRUST_REGION_XTOL, ftol=TRUST_REGION_XTOL,
                          gtol=TRUST_REGION_XTOL,
                          max_nfev=TRUST_REGION_EVALS_PER_ITER * max(max_iter, 1))
    except (ValueError, np.linalg.LinAlgError):
        return None
    w = r.x * units
    return w, lifted.defect(w), int(r.njev or 0)


def _solution(lifted: LiftedProblem, w: np.ndarray, converged: bool, defect: float,
              iterations: int, reason: str | None, method: str = "newton") -> LiftedSolution:
    x, u, segs, durs = lifted.unpack(w)
    return LiftedSolution(x, u, converged, defect, iterations, reason, durs, segs,
                          tuple(ph.name for ph in lifted.phases), method)


def multiple_shooting(pr: "_Problem", tol: float, max_iter: int, segments: int | None = None,
                      guess: Sequence[tuple[np.ndarray, float]] | None = None) -> Any:
    """``find_fixed_point(..., method="multiple_shooting")`` on the single-shooting
    parametrization ``pr``: the lifted solve from the trajectory ``guess`` (default:
    ``HybridCycle.guess`` at the starting state), then the
    :class:`~slip_envs.analysis.fixed_points.FixedPoint` at its solution (module
    docstring). Returns the FixedPoint."""
    from slip_envs.analysis.fixed_points import _failed_result

    cycle = cycle_of(pr.model, pr.ground)
    lifted = LiftedProblem(cycle, pr, check_segments(segments))
    z0 = pr.z0()
    try:
        w0 = lifted.initial(z0, guess)
    except ValueError as exc:
        x0, u0 = pr.unpack(z0)
        fp = _failed_result(pr, x0, u0, math.inf, 0, f"no initial trajectory: {exc}")
        fp.solver = "multiple_shooting"
        fp.solver_info = {"segments": lifted.K}
        return fp
    sol = solve_lifted(lifted, w0, tol, max_iter)
    return finish(lifted, sol, "multiple_shooting")


def finish(lifted: LiftedProblem, sol: LiftedSolution, solver: str,
           info: dict[str, Any] | None = None, iterations: int | None = None) -> Any:
    """The FixedPoint of a lifted solution, checked against the model's stride map
    (module docstring: ``residual``, ``converged`` and :data:`STRIDE_CHECK_TOL`);
    ``iterations`` (default: the Newton iterations) is its ``iterations``."""
    from slip_envs.analysis._metrics import scaled_residual
    from slip_envs.analysis.fixed_points import fixed_point_at

    pr = lifted.pr
    x, u = sol.state, sol.action
    Px, why = pr.stride_state(x, u)
    residual = scaled_residual(x, Px) if why is None else math.inf
    reason = sol.failure
    converged = sol.converged
    if converged:
        wrong_way = lifted.event_directions(
            lifted.pack(_z_of(pr, x, u), sol.segments, sol.durations))
        if why is not None:
            converged, reason = False, (f"the {solver} orbit is not a stride of the model: "
                                        f"the stride from x* fails ({why})")
        elif wrong_way is not None:
            converged, reason = False, f"the {solver} orbit is not a stride: {wrong_way}"
        elif not residual <= STRIDE_CHECK_TOL:
            converged, reason = False, (
                f"the {solver} orbit is not the model's stride: |P(x*) - x*| = "
                f"{residual:.3g} > {STRIDE_CHECK_TOL:g} (scaled)")
    details = {"defect": sol.defect, "segments": list(lifted.K), "lifted_solver": sol.method,
               "phases": list(sol.phase_names), "durations": sol.durations.copy(),
               "lifted_iterations": sol.iterations}
    details.update(info or {})
    its = sol.iterations if iterations is None else iterations
    return fixed_point_at(pr, x, u, Px, residual, its, converged, reason, solver, details)


def _z_of(pr: "_Problem", x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The single-shooting unknowns z of a section state and action (inverse of
    ``_Problem.unpack`` on its image)."""
    parts = [x[pr.free_state]]
    if pr.free_act:
        parts.append(u[pr.free_act])
    return np.concatenate(parts)
