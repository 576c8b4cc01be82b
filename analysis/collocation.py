"""Periodic gaits by direct collocation: Hermite–Simpson on each hybrid phase, through
CasADi and IPOPT (notes §1.3 and §6.1; the ``[opt]`` extra).

The stride is described by the model's hybrid phases (``slip_envs.models.hybrid``), the
same description multiple shooting uses (:mod:`slip_envs.analysis.shooting`). Each phase
p gets a mesh of N_p equal intervals over its unknown duration T_p, with the state at
every knot and interval midpoint as unknowns, and the separated Hermite–Simpson
conditions on every interval [t_k, t_k+1] of length h = T_p / N_p,

    s_k+1 − s_k − h/6 (f_k + 4 f_m + f_k+1) = 0,
    s_m − (s_k + s_k+1)/2 − h/8 (f_k − f_k+1) = 0,

f being the phase's vector field ``Phase.field`` written once against a math namespace and
built here symbolically by CasADi (one source of truth: the tests check it against the
model's compiled integrator at random states). The events are constraints: the first
phase starts at the section state mapped in (``HybridCycle.start``), each phase ends on
its guard (touchdown height, liftoff at l0, apex, ...), the next phase starts at the
transition of its end state, and the section state after the last phase equals the
starting one on the coordinates single shooting keeps. The section state, the free
actions and the energy level set (``HybridCycle.energy``) are handled as single shooting
handles them: held coordinates and actions are fixed, ``energy=`` adds the constraint
E(x, u) = E and drops the periodicity of the eliminated coordinate. A policy u = π(x)
(a Python callable, which cannot enter the symbolic problem) enters through its affine
model at the starting state, u = π(x0) + ∂π/∂x (x − x0) (exact for a linear policy);
the polish below then imposes the policy itself. Everything is scaled
by the natural units of the description. IPOPT solves the (square) feasibility problem
with a zero objective.

Accuracy. Hermite–Simpson is fourth order: on the default mesh
(:data:`DEFAULT_MESH` intervals per shooting segment) a stance is good to ~1e-7, far from
the 1e-8 agreement with single shooting that the package asks of every solver. So the
collocation result is always **polished by a multiple-shooting Newton solve**
(:func:`slip_envs.analysis.shooting.solve_lifted`) started from the collocation
trajectory (its knots at the segment boundaries and its phase durations): the returned
FixedPoint is the polished one, checked against the model's stride map like every
solver's, and ``solver_info`` keeps the raw collocation result (``collocation_state``,
``collocation_action``, ``collocation_error``: its scaled distance from the polished
point) beside IPOPT's status and iteration count. A flight phase integrated in closed
form by the model is exact under Hermite–Simpson (its trajectory is a polynomial of
degree ≤ 2), so it gets one interval.

Without casadi, ``find_fixed_point(..., method="collocation")`` raises the one-line
ImportError of ``slip_envs._extras.require``.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from slip_envs._extras import require
from slip_envs.analysis._metrics import scaled_distance
from slip_envs.analysis.linearize import policy_jacobian
from slip_envs.analysis.shooting import (
    LiftedProblem,
    _z_of,
    check_segments,
    cycle_of,
    finish,
    solve_lifted,
)
from slip_envs.models.hybrid import HybridCycle

if TYPE_CHECKING:
    from slip_envs.analysis.fixed_points import FixedPoint, _Problem

#: default collocation intervals per shooting segment of a numerically integrated phase [-]
DEFAULT_MESH = 5
#: intervals of a closed-form (flight) phase: Hermite–Simpson is exact on it [-]
FLIGHT_INTERVALS = 1
#: IPOPT's convergence tolerance (scaled constraint violation and optimality) [-]
IPOPT_TOL = 1e-10
#: IPOPT's iteration cap [-]
IPOPT_MAX_ITER = 500
#: a phase lasts at least this many natural time units (``HybridCycle.time_unit``) [-]
MIN_DURATION = 1e-3


def check_mesh(mesh: Any) -> int:
    """A valid mesh (int >= 1 intervals per segment), or ValueError."""
    if mesh is None:
        return DEFAULT_MESH
    if isinstance(mesh, (bool, np.bool_)) or not isinstance(mesh, (int, np.integer)) or mesh < 1:
        raise ValueError(f"mesh must be an integer >= 1, got {mesh!r}")
    return int(mesh)


def _as_list(v: Any) -> list[Any]:
    return [v[i] for i in range(v.shape[0])]


def collocation(pr: "_Problem", tol: float, max_iter: int, segments: int | None = None,
                mesh: int | None = None) -> "FixedPoint":
    """``find_fixed_point(..., method="collocation")`` on the single-shooting
    parametrization ``pr`` (module docstring): IPOPT on the Hermite–Simpson problem from
    the model's guessed trajectory, then the multiple-shooting polish (``segments`` per
    phase, Newton to ``tol``, at most ``max_iter`` iterations)."""
    require("opt", "casadi", what="find_fixed_point(method='collocation')")
    import casadi as ca

    from slip_envs.analysis.fixed_points import _failed_result

    cycle = cycle_of(pr.model, pr.ground)
    if pr.energy is not None and cycle.energy is None:
        raise ValueError(f"energy= needs a symbolic energy in the hybrid phases of "
                         f"{type(pr.model).__name__}; use method='multiple_shooting'")
    n_mesh = check_mesh(mesh)
    lifted = LiftedProblem(cycle, pr, check_segments(segments))
    N = [lifted.K[p] * n_mesh if ph.split else FLIGHT_INTERVALS
         for p, ph in enumerate(cycle.phases)]
    x0, u0 = pr.unpack(pr.z0())

    def failed(reason: str, info: dict[str, Any] | None = None) -> "FixedPoint":
        fp = _failed_result(pr, x0, u0, math.inf, 0, reason)
        fp.solver = "collocation"
        fp.solver_info = {"mesh": N, **(info or {})}
        return fp

    try:
        guess = cycle.guess(x0, u0)
        knots0, mids0 = _initial_knots(cycle, guess, N, u0)
    except ValueError as exc:
        return failed(f"no initial trajectory: {exc}")
    built = _build(ca, cycle, pr, N, x0, u0)
    opti = built["opti"]
    xs, us = np.asarray(cycle.section_units), np.asarray(cycle.action_units)
    opti.set_initial(built["X"], x0 / xs)
    opti.set_initial(built["U"], u0 / us)
    for p, ph in enumerate(cycle.phases):
        un = np.asarray(ph.units)[:, None]
        opti.set_initial(built["S"][p], knots0[p] / un)
        opti.set_initial(built["M"][p], mids0[p] / un)
        opti.set_initial(built["T"][p], guess[p][1] / cycle.time_unit)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"},
                {"tol": IPOPT_TOL, "max_iter": IPOPT_MAX_ITER})
    try:
        sol = opti.solve()
        values = sol.value
        stats = sol.stats()
    except RuntimeError:  # IPOPT did not succeed: report its status
        values = opti.debug.value
        stats = opti.stats()
    status = str(stats.get("return_status", "unknown"))
    ipopt_iter = int(stats.get("iter_count", -1))
    info = {"mesh": N, "ipopt_status": status, "ipopt_iterations": ipopt_iter}
    if not stats.get("success", False):
        return failed(f"collocation did not converge (IPOPT: {status})", info)
    X = np.atleast_1d(np.asarray(values(built["X"]), dtype=np.float64)).reshape(-1) * xs
    U = np.atleast_1d(np.asarray(values(built["U"]), dtype=np.float64)).reshape(-1) * us
    durations = [float(values(T)) * cycle.time_unit for T in built["T"]]
    segs = []
    for p, ph in enumerate(cycle.phases):
        S = np.asarray(values(built["S"][p]), dtype=np.float64).reshape(ph.dim, N[p] + 1)
        S = S * np.asarray(ph.units)[:, None]
        step = N[p] // lifted.K[p]
        segs.append([S[:, k * step].copy() for k in range(lifted.K[p])])
    # the multiple-shooting polish from the collocation trajectory
    w0 = lifted.pack(_z_of(pr, X, U), segs, durations)
    polished = solve_lifted(lifted, w0, tol, max_iter)
    info.update({"collocation_state": X, "collocation_action": U,
                 "collocation_durations": np.array(durations),
                 "collocation_error": scaled_distance(np.concatenate([X, U]),
                                                      np.concatenate([polished.state,
                                                                      polished.action])),
                 "polish_iterations": polished.iterations})
    return finish(lifted, polished, "collocation", info, iterations=ipopt_iter)


def _initial_knots(cycle: HybridCycle, guess: list[tuple[np.ndarray, float]], N: list[int],
                   u: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Knot and midpoint states of every phase along the guessed trajectory, by the
    phases' own flows from each guessed phase start."""
    knots, mids = [], []
    for p, ph in enumerate(cycle.phases):
        s0, T = np.asarray(guess[p][0], dtype=np.float64), float(guess[p][1])
        h = T / N[p]
        K = np.empty((ph.dim, N[p] + 1))
        M = np.empty((ph.dim, N[p]))
        K[:, 0] = s0
        for k in range(N[p]):
            half = ph.flow(K[:, k], 0.5 * h, u)
            full = ph.flow(K[:, k], h, u)
            if not (half.ok and full.ok):
                raise ValueError(f"the {ph.name} flow fails along the initial guess")
            M[:, k] = half.state
            K[:, k + 1] = full.state
        knots.append(K)
        mids.append(M)
    return knots, mids


def _build(ca: Any, cycle: HybridCycle, pr: "_Problem", N: list[int], x0: np.ndarray,
           u0: np.ndarray) -> dict[str, Any]:
    """The CasADi Opti problem (module docstring), in scaled unknowns."""
    opti = ca.Opti()
    xs, us = np.asarray(cycle.section_units), np.asarray(cycle.action_units)
    Xs = opti.variable(pr.n)
    Us = opti.variable(pr.m)
    X = [xs[i] * Xs[i] for i in range(pr.n)]
    U = [us[j] * Us[j] for j in range(pr.m)]
    for i in pr.fixed:
        opti.subject_to(Xs[i] == x0[i] / xs[i])
    if pr.policy is not None:  # its affine model at the start (module docstring)
        K = policy_jacobian(pr.policy, x0, pr.step)
        for j in range(pr.m):
            model_u = u0[j] + sum(K[j, i] * (X[i] - x0[i]) for i in range(pr.n))
            opti.subject_to((U[j] - model_u) / us[j] == 0)
    else:
        for j in range(pr.m):
            if j not in pr.free_act:
                opti.subject_to(Us[j] == u0[j] / us[j])
    if pr.energy is not None:
        e_unit = max(abs(pr.energy), 1.0)
        opti.subject_to((cycle.energy(X, U, ca) - pr.energy) / e_unit == 0)
    S, M, T = [], [], []
    tu = cycle.time_unit
    prev_end = None
    for p, ph in enumerate(cycle.phases):
        un = np.asarray(ph.units)
        Sp = opti.variable(ph.dim, N[p] + 1)
        Mp = opti.variable(ph.dim, N[p])
        Tp = opti.variable()
        S.append(Sp)
        M.append(Mp)
        T.append(Tp)
        opti.subject_to(Tp >= MIN_DURATION)

        def state(col: Any, un: np.ndarray = un) -> list[Any]:
            return [un[i] * col[i] for i in range(len(un))]

        first = state(Sp[:, 0])
        if p == 0:
            target = cycle.start(X, U, ca)
        else:
            target = cycle.phases[p - 1].transition(prev_end, U, ca)
        opti.subject_to(ca.vertcat(*[(first[i] - target[i]) / un[i]
                                     for i in range(ph.dim)]) == 0)
        h = Tp * tu / N[p]
        fk = ph.field(state(Sp[:, 0]), U, ca)
        for k in range(N[p]):
            sk, sk1, sm = state(Sp[:, k]), state(Sp[:, k + 1]), state(Mp[:, k])
            fk1 = ph.field(sk1, U, ca)
            fm = ph.field(sm, U, ca)
            simpson = [(sk1[i] - sk[i] - h / 6.0 * (fk[i] + 4.0 * fm[i] + fk1[i])) / un[i]
                       for i in range(ph.dim)]
            hermite = [(sm[i] - 0.5 * (sk[i] + sk1[i]) - h / 8.0 * (fk[i] - fk1[i])) / un[i]
                       for i in range(ph.dim)]
            opti.subject_to(ca.vertcat(*simpson, *hermite) == 0)
            fk = fk1
        end = state(Sp[:, N[p]])
        opti.subject_to(ph.guard(end, U, ca) / ph.guard_unit == 0)
        prev_end = end
    last = cycle.phases[-1].transition(prev_end, U, ca)
    opti.subject_to(ca.vertcat(*[(last[i] - X[i]) / xs[i] for i in pr.rows]) == 0)
    return {"opti": opti, "X": Xs, "U": Us, "S": S, "M": M, "T": T}
