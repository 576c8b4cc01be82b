"""Analytic baseline policies, all through the :class:`slip_envs.agents.policy.Policy` interface.

SLIP (apex section, state x = (y, vx), action u = (β,), β the touchdown angle from
the ground, docs/models.md, "SLIP"):

* :class:`FixedAngle` — the self-stable open-loop runner of Seyfarth et al. (2002):
  the same β at every stride.
* :class:`Deadbeat` — picks β so that the *next* apex height is the target, by root
  finding on the stride map (scipy ``brentq`` on a bracket found by scanning the
  action box). Fallback when no β in the box reaches the target: the β that minimises
  the miss |y'(β) − y*| (bounded scalar minimisation around the best scan point);
  if no β in the box completes a stride at all, the reference angle β_ref.
* :class:`LinearFeedback` — u = u* + K (x − x*), with K from the linearized stride
  map at the gait (x*, u*): A = ∂P/∂x, B = ∂P/∂u (``slip_envs.analysis.linearize``). The default
  gain is discrete LQR (``scipy.linalg.solve_discrete_are``, weights by Bryson's rule);
  ``gain="deadbeat"`` places every controllable multiplier at 0 (B⁻¹ or Ackermann).

Conserved energy. On SLIP's apex map E = ½ m vx² + m g y is conserved whatever β
is, so ∇E is a left eigenvector of A with eigenvalue 1 and ∇Eᵀ B = 0: no feedback
can move that multiplier. :class:`LinearFeedback` therefore designs K on the energy
level set: with T an orthonormal basis of ker ∇Eᵀ (``slip_envs.analysis.restrict_to_invariants``),
the reduced map is z' = (Tᵀ A T) z + (Tᵀ B) δu, z = Tᵀ (x − x*); its gain K_r gives
K = K_r Tᵀ. The closed loop A + B K then keeps the trivial multiplier 1 and has the
designed ones on the level set, and an energy offset produces no action.

Robust variants, each a named baseline of its own, by rules written down before any
learned policy was compared with them: ``deadbeat_raised`` and ``lqr_raised`` aim at the
target apex raised by the rough level's ground spread r, on the target's energy level
(:func:`slip_baselines`); SLIPPER's ``lqr_raised`` and the hopper's reward-matched
``lqr_reward_pd`` live beside their envs' other baselines.

:func:`baselines_for` builds the named baselines of any registered env id; the other
envs' baselines come from the modules of :data:`BASELINE_MODULES` (Hopper, SLIPPER,
FlywheelSLIP, SpokedRunner: ``slip_envs.agents.hopper_baselines``, ``slipper_baselines``,
``flywheel_baselines``, ``spoked_baselines``), each offering ``baselines(env) ->
dict[str, Policy]``, when those modules exist.
"""
from __future__ import annotations

import importlib
import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq, minimize_scalar

from slip_envs.agents.disturbance import disturbance
from slip_envs.agents.policy import LinearPolicy, Policy, as_batch
from slip_envs.models.base import HasStrideBatch, Model
from slip_envs.models.slip import SLIP

#: β samples [count] scanned over the action box to bracket the deadbeat root
DEADBEAT_SCAN = 25
#: absolute tolerance of the deadbeat root in β [rad]
DEADBEAT_XTOL = 1e-12
#: miss assigned to a failed stride in the fallback minimisation [unit of the coordinate];
#: finite so that the bounded minimiser's parabola steps stay defined
FAILED_MISS = 1e6
#: Bryson's rule: acceptable state deviation, as a fraction of max(|x*_i|, 1) [dimensionless]
LQR_STATE_FRACTION = 0.05
#: Bryson's rule: acceptable action deviation, as a fraction of the action range [dimensionless]
LQR_ACTION_FRACTION = 0.1

SLIP_ID = "slip_envs/SLIP-v0"
HOPPER_ID = "slip_envs/Hopper-v0"
SLIPPER_ID = "slip_envs/SLIPPER-v0"
FLYWHEEL_ID = "slip_envs/FlywheelSLIP-v0"
SPOKED_ID = "slip_envs/SpokedRunner-v0"

#: env id -> module that adds its baselines (``baselines(env) -> dict[str, Policy]``)
BASELINE_MODULES: dict[str, str] = {
    HOPPER_ID: "slip_envs.agents.hopper_baselines",
    SLIPPER_ID: "slip_envs.agents.slipper_baselines",
    FLYWHEEL_ID: "slip_envs.agents.flywheel_baselines",
    SPOKED_ID: "slip_envs.agents.spoked_baselines",
}


# --- SLIP baselines ------------------------------------------------------------------------
class FixedAngle(Policy):
    """The same touchdown angle β [rad, from the ground] at every stride (open loop).

    With β at a self-stable fixed point this is the self-stable SLIP runner of Seyfarth
    et al. (2002). Its Jacobian ∂π/∂x is zero.
    """

    def __init__(self, beta: float, name: str = "fixed_angle") -> None:
        b = float(beta)
        if not (0.0 < b < math.pi):
            raise ValueError(f"beta must be in (0, pi) rad, got {beta!r}")
        self.beta = b
        self.name = name

    def action(self, state: np.ndarray) -> np.ndarray:
        return np.array([self.beta])

    def action_batch(self, states: Any) -> np.ndarray:
        return np.full((as_batch(states).shape[0], 1), self.beta)

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        return np.zeros((1, np.asarray(state).size))


class Deadbeat(Policy):
    """β chosen so that the next apex's coordinate ``coordinate`` equals ``target``.

    Root finding on the stride map of ``model`` (flat ground: the policy cannot see
    the next stance's ground): scan ``DEADBEAT_SCAN`` angles over [low, high], then
    ``brentq`` on the sign change whose root is nearest ``beta_ref``. Fallback, when
    no scanned interval brackets a root (the target is out of reach from this state,
    e.g. its energy is too low for the target height): the β minimising the miss
    |P(x, β)_i − target| (bounded Brent minimisation around the best scan point); if
    every scanned β fails, ``beta_ref``. ``last_status`` records which case applied:
    "root", "min_miss" or "no_stride".

    Args:
        model: the stride model (e.g. ``SLIP``), one action coordinate.
        target: the target value of the next section state's coordinate [its unit,
            m for SLIP's apex height y].
        low, high: the action box [rad].
        beta_ref: preferred angle among several roots and last resort [rad]; default
            the box midpoint.
        coordinate: index or name of the controlled state coordinate (default 0: y).
    """

    def __init__(self, model: Model, target: float, low: float, high: float,
                 beta_ref: float | None = None, coordinate: int | str = 0,
                 name: str = "deadbeat") -> None:
        if len(model.action_names) != 1:
            raise ValueError(f"Deadbeat needs a model with one action, got {model.action_names}")
        self.model = model
        self.target = float(target)
        if not math.isfinite(self.target):
            raise ValueError(f"target must be finite, got {target!r}")
        self.low, self.high = float(low), float(high)
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"need finite low < high, got low={low!r}, high={high!r}")
        self.beta_ref = 0.5 * (self.low + self.high) if beta_ref is None else float(beta_ref)
        if isinstance(coordinate, str):
            if coordinate not in model.state_names:
                raise ValueError(f"unknown coordinate {coordinate!r}; "
                                 f"expected one of {model.state_names}")
            coordinate = model.state_names.index(coordinate)
        self.index = int(coordinate)
        self.name = name
        self.last_status = ""

    def miss(self, state: np.ndarray, beta: float) -> float:
        """P(x, β)_i − target; NaN if the stride fails."""
        s = self.model.stride(state, np.array([beta]))
        if s.failure is not None:
            return math.nan
        return float(s.state[self.index]) - self.target

    def _scan(self, state: np.ndarray, grid: np.ndarray) -> np.ndarray:
        """P(x, β)_i − target at every β of ``grid`` (NaN where the stride fails): one
        compiled call when the model has ``stride_batch`` (rows bit-identical to ``stride``)."""
        if isinstance(self.model, HasStrideBatch):
            b = self.model.stride_batch(np.repeat(state[None, :], grid.size, axis=0),
                                        grid[:, None])
            return np.where(b.ok, b.state[:, self.index] - self.target, np.nan)
        return np.array([self.miss(state, beta) for beta in grid])

    def _solve(self, state: np.ndarray, f: np.ndarray | None = None) -> tuple[float, str]:
        """(β, status) for ``state``; ``f``: its scan if already computed (action_batch)."""
        grid = np.linspace(self.low, self.high, DEADBEAT_SCAN)
        if f is None:
            f = self._scan(state, grid)
        ok = np.isfinite(f)
        if not ok.any():
            return self.beta_ref, "no_stride"
        roots = []
        for i in range(len(grid) - 1):
            if ok[i] and ok[i + 1]:
                if f[i] == 0.0:
                    roots.append(grid[i])
                elif f[i] * f[i + 1] < 0.0:
                    roots.append(brentq(lambda b: self.miss(state, b), grid[i], grid[i + 1],
                                        xtol=DEADBEAT_XTOL))
        if ok[-1] and f[-1] == 0.0:
            roots.append(grid[-1])
        if roots:
            return float(min(roots, key=lambda b: abs(b - self.beta_ref))), "root"
        # fallback: minimise the miss around the best valid scan point
        j = int(np.nanargmin(np.where(ok, np.abs(f), np.nan)))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]

        def cost(beta: float) -> float:
            m = self.miss(state, beta)
            return abs(m) if math.isfinite(m) else FAILED_MISS

        res = minimize_scalar(cost, bounds=(a, b), method="bounded",
                              options={"xatol": DEADBEAT_XTOL})
        best = float(res.x) if cost(float(res.x)) <= abs(f[j]) else float(grid[j])
        return best, "min_miss"

    def action(self, state: np.ndarray) -> np.ndarray:
        beta, self.last_status = self._solve(np.asarray(state, dtype=np.float64))
        return np.array([beta])

    def action_batch(self, states: Any) -> np.ndarray:
        """β for every row (N, 1): the scans of all rows in one ``stride_batch`` call of
        N·``DEADBEAT_SCAN`` strides (each row bit-identical to ``stride``, hence to the
        scan :meth:`action` makes), then each row's root as in :meth:`action`: row i is
        ``self(states[i])`` exactly. ``last_status`` is the last row's."""
        X = as_batch(states)
        if X.shape[0] == 0:
            return np.zeros((0, 1))
        if (type(self).action is not Deadbeat.action or type(self)._scan is not Deadbeat._scan
                or not isinstance(self.model, HasStrideBatch)):
            return super().action_batch(X)  # a rule of its own: the loop over it
        grid = np.linspace(self.low, self.high, DEADBEAT_SCAN)
        b = self.model.stride_batch(np.repeat(X, grid.size, axis=0),
                                    np.tile(grid, X.shape[0])[:, None])
        F = np.where(b.ok, b.state[:, self.index] - self.target, np.nan).reshape(-1, grid.size)
        out = np.empty((X.shape[0], 1))
        for i in range(X.shape[0]):
            out[i, 0], self.last_status = self._solve(X[i], F[i])
        return out

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        """∂β/∂x. At a root, by the implicit function theorem on P_i(x, β(x)) = target:
        −(∂P_i/∂x)/(∂P_i/∂β), with the stride-map Jacobians of ``slip_envs.analysis.linearize``.
        Elsewhere (fallback branches) by central differences of this policy."""
        from slip_envs.analysis.linearize import action_jacobian, fd_jacobian, return_map_jacobian

        x = np.asarray(state, dtype=np.float64)
        u = self.action(x)
        if self.last_status == "root" and self.low < u[0] < self.high:
            Jx = return_map_jacobian(self.model, x, u)
            Ju = action_jacobian(self.model, x, u)
            return -(Jx[self.index] / Ju[self.index, 0]).reshape(1, -1)
        return fd_jacobian(lambda z: self.action(z), x)


class LinearFeedback(LinearPolicy):
    """u = u* + K (x − x*), clipped to the action box; K from the linearized map.

    Build it with :meth:`design`. Attributes ``A``, ``B`` (open-loop Jacobians at the
    gait), ``T`` (basis of the level set of the conserved quantities, identity if none)
    and ``gain`` ("lqr" or "deadbeat") record how K was made.
    """

    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    gain: str

    @classmethod
    def design(cls, model: Model, x_star: Any, u_star: Any, low: Any, high: Any,
               gain: str = "lqr", Q: np.ndarray | None = None, R: np.ndarray | None = None,
               invariants: Sequence[np.ndarray] | str | None = "auto",
               name: str | None = None) -> "LinearFeedback":
        """Design K at the gait (x*, u*) of ``model``.

        Args:
            model: the stride model; x*, u* should be a fixed point (a periodic gait).
            low, high: the action box (the policy clips to it).
            gain: "lqr" — discrete LQR, K_r = −(R + B_rᵀ P B_r)⁻¹ B_rᵀ P A_r with P from
                ``solve_discrete_are``; "deadbeat" — all controllable multipliers at 0
                (K_r = −B_r⁻¹ A_r if B_r is square, Ackermann's formula for one action).
            Q, R: LQR weights on the full state and the action; default Bryson's rule,
                Q = diag(1/(``LQR_STATE_FRACTION``·max(|x*_i|, 1))²), R = diag(1/
                (``LQR_ACTION_FRACTION``·(high − low))²).
            invariants: gradients of conserved quantities (rows), "auto" (∇E when
                ``model.conserves_energy``), or None.
        """
        from slip_envs.analysis.fixed_points import energy_gradient
        from slip_envs.analysis.linearize import action_jacobian, return_map_jacobian
        from slip_envs.analysis.stability import restrict_to_invariants

        xs = np.atleast_1d(np.asarray(x_star, dtype=np.float64))
        us = np.atleast_1d(np.asarray(u_star, dtype=np.float64))
        lo = np.atleast_1d(np.asarray(low, dtype=np.float64))
        hi = np.atleast_1d(np.asarray(high, dtype=np.float64))
        A = return_map_jacobian(model, xs, us)
        B = action_jacobian(model, xs, us)
        if not (np.isfinite(A).all() and np.isfinite(B).all()):
            raise ValueError(f"the stride map is not differentiable at x*={xs.tolist()}, "
                             f"u*={us.tolist()} (a stride fails nearby)")
        if isinstance(invariants, str):
            if invariants != "auto":
                raise ValueError(f"invariants must be 'auto', None or gradients, got {invariants!r}")
            invariants = [energy_gradient(model, xs)] if model.conserves_energy else None
        if invariants is None or np.asarray(invariants).size == 0:
            T = np.eye(xs.size)
        else:
            _, T = restrict_to_invariants(A, invariants)
        Ar, Br = T.T @ A @ T, T.T @ B
        if gain == "lqr":
            if Q is None:
                Q = np.diag(1.0 / (LQR_STATE_FRACTION * np.maximum(np.abs(xs), 1.0)) ** 2)
            if R is None:
                R = np.diag(1.0 / (LQR_ACTION_FRACTION * (hi - lo)) ** 2)
            Q, R = np.atleast_2d(Q), np.atleast_2d(R)
            Qr = T.T @ Q @ T
            P = solve_discrete_are(Ar, Br, Qr, R)
            Kr = -np.linalg.solve(R + Br.T @ P @ Br, Br.T @ P @ Ar)
        elif gain == "deadbeat":
            Kr = _deadbeat_gain(Ar, Br)
        else:
            raise ValueError(f"gain must be 'lqr' or 'deadbeat', got {gain!r}")
        K = Kr @ T.T
        pol = cls(xs, us, K, low=lo, high=hi, name=name or gain)
        pol.A, pol.B, pol.T, pol.gain = A, B, T, gain
        return pol


def _deadbeat_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """K with every eigenvalue of A + B K at 0 (B square: −B⁻¹A; one input: Ackermann)."""
    n, m = B.shape
    if n == m:
        return -np.linalg.solve(B, A)
    if m != 1:
        raise ValueError(f"deadbeat gain needs B square or one action, got B of shape {B.shape}; "
                         f"use gain='lqr'")
    C = np.column_stack([np.linalg.matrix_power(A, i) @ B for i in range(n)])
    if np.linalg.matrix_rank(C) < n:
        raise ValueError("(A, B) is not controllable on the level set: no deadbeat gain")
    e = np.zeros((1, n))
    e[0, -1] = 1.0
    return -e @ np.linalg.solve(C, np.linalg.matrix_power(A, n))


# --- SLIP gait and registry -----------------------------------------------------------------
def slip_gait(model: Model, target: Any, low: float, high: float) -> tuple[np.ndarray, float]:
    """The periodic gait through the apex state ``target`` = (y*, vx*) and its β*.

    With energy conserved, P(x*, β) = x* reduces to one equation y'(β) = y*, solved by
    :class:`Deadbeat` at x* (root nearest the box midpoint). Raises ValueError if no β
    in [low, high] gives a periodic gait there.
    """
    xs = np.asarray(target, dtype=np.float64)
    db = Deadbeat(model, xs[0], low, high)
    beta = float(db(xs)[0])
    if db.last_status != "root":
        raise ValueError(f"no beta in [{low}, {high}] rad makes the apex state {xs.tolist()} "
                         f"periodic (deadbeat status {db.last_status!r})")
    return xs, beta


def raised_apex(model: SLIP, target: Any, raise_by: float) -> np.ndarray:
    """The apex (y* + raise_by, vx) on the energy level of ``target`` = (y*, vx*):
    vx = sqrt(vx*² − 2 g raise_by) (SLIP's E = ½ m vx² + m g y is conserved, so the
    runner can trade speed for height but gain neither)."""
    t = np.asarray(target, dtype=np.float64)
    y = float(t[0]) + float(raise_by)
    x = model.state_from_energy(y, float(model.energy(t)))
    return np.asarray(x, dtype=np.float64)


def slip_raised(env: gym.Env, raise_by: float) -> dict[str, Policy]:
    """``deadbeat_raised`` and ``lqr_raised`` aimed at the target apex raised by
    ``raise_by`` [m] on the target's energy level (:func:`raised_apex`). The baselines of
    :func:`slip_baselines` use ``raise_by`` = the rough level's roughness; other values
    trace the family's trade of nominal return for clearance
    (:mod:`slip_envs.agents.frontier`)."""
    e = env.unwrapped
    low = float(e.action_space.low[0])
    high = float(e.action_space.high[0])
    xr, beta_r = slip_gait(e.model, raised_apex(e.model, e.target, raise_by), low, high)
    return {
        "deadbeat_raised": Deadbeat(e.model, xr[0], low, high, beta_ref=beta_r,
                                    name="deadbeat_raised"),
        "lqr_raised": LinearFeedback.design(e.model, xr, [beta_r], [low], [high], gain="lqr",
                                            name="lqr_raised"),
    }


def slip_baselines(env: gym.Env) -> dict[str, Policy]:
    """The SLIP-v0 baselines at the env's target gait, and their raised variants.

    ``fixed_angle``, ``deadbeat`` and ``lqr`` hold the target apex (y*, vx*).
    ``deadbeat_raised`` and ``lqr_raised`` follow the *raised-target rule* (fixed before
    any learned comparison): aim at the apex raised by the rough level's roughness r
    (``slip_envs.agents.disturbance``, 0.05 m) on the target's energy level
    (:func:`raised_apex`). On ground drawn from U(−r, r) a stance ground can be up to r
    above the last one; the raised apex keeps the nominal flight clearance against the
    highest step, at the price of missing the reward's target height by r.
    """
    e = env.unwrapped
    low = float(e.action_space.low[0])
    high = float(e.action_space.high[0])
    xs, beta = slip_gait(e.model, e.target, low, high)
    return {
        "fixed_angle": FixedAngle(beta),
        "deadbeat": Deadbeat(e.model, xs[0], low, high, beta_ref=beta),
        "lqr": LinearFeedback.design(e.model, xs, [beta], [low], [high], gain="lqr",
                                     name="lqr"),
        **slip_raised(env, disturbance(SLIP_ID).rough),
    }


def baselines_for(env_id: str, env: gym.Env) -> dict[str, Policy]:
    """The named baseline policies of a registered env id, built for ``env``.

    SLIP-v0: :func:`slip_baselines`. Other ids: ``baselines(env)`` of the module named
    in :data:`BASELINE_MODULES`; if that module does not exist (yet), no baselines
    (an empty dict). An id with no entry anywhere raises ValueError.
    """
    if env_id == SLIP_ID:
        return slip_baselines(env)
    mod_name = BASELINE_MODULES.get(env_id)
    if mod_name is None:
        raise ValueError(f"no baselines known for env id {env_id!r}; "
                         f"known: {[SLIP_ID, *BASELINE_MODULES]}")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name == mod_name:
            return {}
        raise
    return dict(mod.baselines(env))
