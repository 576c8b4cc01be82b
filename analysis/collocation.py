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
    nlp = _build(ca, cycle, pr, N, x0, u0)
    xs, us = np.asarray(cycle.section_units), np.asarray(cycle.action_units)
    w0 = np.concatenate([x0 / xs, u0 / us] + [
        np.concatenate([(knots0[p] / np.asarray(ph.units)[:, None]).ravel(order="F"),
                        (mids0[p] / np.asarray(ph.units)[:, None]).ravel(order="F"),
                        [guess[p][1] / cycle.time_unit]])
        for p, ph in enumerate(cycle.phases)])
    solver = ca.nlpsol("collocation", "ipopt", {"x": nlp["w"], "g": nlp["g"], "f": 0},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                        "ipopt.tol": IPOPT_TOL, "ipopt.max_iter": IPOPT_MAX_ITER})
    out = solver(x0=w0, lbx=nlp["lbw"], ubx=nlp["ubw"], lbg=0.0, ubg=0.0)
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    ipopt_iter = int(stats.get("iter_count", -1))
    info = {"mesh": N, "ipopt_status": status, "ipopt_iterations": ipopt_iter}
    if not stats.get("success", False):
        return failed(f"collocation did not converge (IPOPT: {status})", info)
    w = np.asarray(out["x"], dtype=np.float64).reshape(-1)
    X = w[:pr.n] * xs
    U = w[pr.n:pr.n + pr.m] * us
    durations, segs = [], []
    for p, ph in enumerate(cycle.phases):
        off = nlp["offsets"][p]
        S = w[off:off + ph.dim * (N[p] + 1)].reshape((ph.dim, N[p] + 1), order="F")
        S = S * np.asarray(ph.units)[:, None]
        durations.append(float(w[nlp["t_index"][p]]) * cycle.time_unit)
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
    """The CasADi NLP (module docstring) in scaled unknowns w = (x, u, then per phase its
    knots and midpoints column by column and its duration): ``w``, the equality
    constraints ``g`` (all = 0), the bounds ``lbw``, ``ubw``, the offset of each phase's
    knots in w and the index of each duration."""
    xs = [float(v) for v in cycle.section_units]
    us = [float(v) for v in cycle.action_units]
    tu = float(cycle.time_unit)
    Xs = ca.SX.sym("x", pr.n)
    Us = ca.SX.sym("u", pr.m)
    X = [xs[i] * Xs[i] for i in range(pr.n)]
    U = [us[j] * Us[j] for j in range(pr.m)]
    g: list[Any] = []
    for i in pr.fixed:
        g.append(Xs[i] - float(x0[i]) / xs[i])
    if pr.policy is not None:  # its affine model at the start (module docstring)
        K = policy_jacobian(pr.policy, x0, pr.step)
        for j in range(pr.m):
            model_u = float(u0[j]) + sum(float(K[j, i]) * (X[i] - float(x0[i]))
                                         for i in range(pr.n))
            g.append((U[j] - model_u) / us[j])
    else:
        for j in range(pr.m):
            if j not in pr.free_act:
                g.append(Us[j] - float(u0[j]) / us[j])
    if pr.energy is not None:
        g.append((cycle.energy(X, U, ca) - pr.energy) / max(abs(pr.energy), 1.0))
    blocks = [Xs, Us]
    lbw = [-np.inf] * (pr.n + pr.m)
    offsets, t_index = [], []
    size = pr.n + pr.m
    prev_end: list[Any] | None = None
    for p, ph in enumerate(cycle.phases):
        un = [float(v) for v in ph.units]
        d = ph.dim
        Sp = ca.SX.sym(f"s{p}", d, N[p] + 1)
        Mp = ca.SX.sym(f"m{p}", d, N[p])
        Tp = ca.SX.sym(f"T{p}")
        blocks += [ca.vec(Sp), ca.vec(Mp), Tp]
        offsets.append(size)
        size += d * (2 * N[p] + 1)
        t_index.append(size)
        size += 1
        lbw += [-np.inf] * (d * (2 * N[p] + 1)) + [MIN_DURATION]

        def state(col: Any, un: list[float] = un) -> list[Any]:
            return [un[i] * col[i] for i in range(len(un))]

        first = state(Sp[:, 0])
        target = cycle.start(X, U, ca) if p == 0 else \
            cycle.phases[p - 1].transition(prev_end, U, ca)
        g += [(first[i] - target[i]) / un[i] for i in range(d)]
        # the Hermite–Simpson conditions of all intervals at once: the field as one
        # CasADi function mapped over the knots and midpoints (physical units inside)
        s_sym = ca.SX.sym("s", d)
        f_sym = ph.field([s_sym[i] for i in range(d)], U, ca)
        field = ca.Function("field", [s_sym, Us], [ca.vertcat(*f_sym)])
        scale = ca.DM(un)
        Sphys = Sp * ca.repmat(scale, 1, N[p] + 1)
        Mphys = Mp * ca.repmat(scale, 1, N[p])
        Fk = field.map(N[p] + 1)(Sphys, ca.repmat(Us, 1, N[p] + 1))
        Fm = field.map(N[p])(Mphys, ca.repmat(Us, 1, N[p]))
        h = Tp * tu / N[p]
        left, right = Sphys[:, :N[p]], Sphys[:, 1:]
        f_left, f_right = Fk[:, :N[p]], Fk[:, 1:]
        inv = ca.repmat(1.0 / scale, 1, N[p])
        simpson = (right - left - h / 6.0 * (f_left + 4.0 * Fm + f_right)) * inv
        hermite = (Mphys - 0.5 * (left + right) - h / 8.0 * (f_left - f_right)) * inv
        g += [ca.vec(simpson), ca.vec(hermite)]
        prev_end = state(Sp[:, N[p]])
        g.append(ph.guard(prev_end, U, ca) / float(ph.guard_unit))
    last = cycle.phases[-1].transition(prev_end, U, ca)
    g += [(last[i] - X[i]) / xs[i] for i in pr.rows]
    return {"w": ca.vertcat(*blocks), "g": ca.vertcat(*g), "lbw": np.array(lbw),
            "ubw": np.full(len(lbw), np.inf), "offsets": offsets, "t_index": t_index}
