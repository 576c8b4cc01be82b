"""Analytic baselines for SLIPPER-v0 (the :class:`slip_envs.agents.policy.Policy` interface).

SLIPPER's apex section has state x = (y_c, vx_c, phi, phi_dot) and action u = (beta,)
or, in "p" mode with ``pitch_rate_action``, (beta, phi_dot_des)
(docs/models.md, "Hip torque modes (`hip_mode`)").

* :class:`FixedAction` — the open-loop runner: the gait's action u* at every stride
  (for a one-dimensional action, the fixed touchdown angle of Seyfarth et al. 2002).
  The default env's gait is unstable open loop (its largest multiplier is ~1.09: the
  speed drifts), so this baseline falls after some tens of strides.
* LQR — :class:`slip_envs.agents.baselines.LinearFeedback` designed at the gait: u = u* +
  K (x - x*) with A = dP/dx, B = dP/du from ``slip_envs.analysis.linearize`` and K from discrete
  LQR (``scipy.linalg.solve_discrete_are``, Bryson's-rule weights). When the model
  conserves energy (hip_mode "none") K is designed on the energy level set, where the
  trivial multiplier 1 lives outside the reach of any feedback.

:func:`slipper_gait` finds the periodic gait through the env's target apex (y*, vx*)
by single shooting (``slip_envs.analysis.find_fixed_point``), with the actions free.
:func:`baselines` builds both policies for an env (``slip_envs.agents.baselines.baselines_for``
calls it for "slip_envs/SLIPPER-v0").
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from slip_envs.agents.baselines import LinearFeedback
from slip_envs.agents.disturbance import SLIPPER_ID, disturbance
from slip_envs.agents.policy import Policy, as_batch
from slip_envs.models.base import Model

#: Newton tolerance of the gait (scaled residual, slip_envs.analysis.fixed_points) [-]
GAIT_TOL = 1e-11
#: default guess of the touchdown angle [rad] when the env has no nominal action
BETA_GUESS = math.radians(66.0)


class FixedAction(Policy):
    """The same action at every stride (open loop); its Jacobian is zero."""

    def __init__(self, action: Any, name: str = "fixed_angle") -> None:
        a = np.atleast_1d(np.asarray(action, dtype=np.float64))
        if a.ndim != 1 or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite vector, got {action!r}")
        if not (0.0 < a[0] < math.pi):
            raise ValueError(f"beta must be in (0, pi) rad, got {a[0]!r}")
        self.u = a
        self.name = name

    def action(self, state: np.ndarray) -> np.ndarray:
        return self.u.copy()

    def action_batch(self, states: Any) -> np.ndarray:
        return np.tile(self.u, (as_batch(states).shape[0], 1))

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        return np.zeros((self.u.size, np.asarray(state).size))


def slipper_gait(model: Model, target: Any, state_guess: Any = None, action_guess: Any = None,
                 tol: float = GAIT_TOL) -> tuple[np.ndarray, np.ndarray]:
    """The periodic gait (x*, u*) of a SLIPPER apex model through the apex (y*, vx*).

    Unknowns: (phi, phi_dot) and every action coordinate, with y_c = y* and vx_c = vx*
    held. That is square for two actions (beta, phi_dot_des); with one action and energy
    conserved the energy level of (y*, vx*) removes one equation; with one action and no
    conservation only vx_c is held and y_c is solved for. Raises ValueError if Newton
    does not converge.
    """
    from slip_envs.analysis.fixed_points import find_fixed_point

    t = np.asarray(target, dtype=np.float64)
    x0 = (np.array([t[0], t[1], 0.0, 0.0]) if state_guess is None
          else np.asarray(state_guess, dtype=np.float64).copy())
    x0[:2] = t
    na = len(model.action_names)
    u0 = np.zeros(na) if action_guess is None else np.asarray(action_guess, dtype=np.float64)
    if action_guess is None:
        u0[0] = BETA_GUESS
    energy = None
    if na >= 2:
        fixed = ["y_c", "vx_c"]
    elif model.conserves_energy:
        fixed, energy = ["y_c"], float(model.energy(x0))
    else:
        fixed = ["vx_c"]
    fp = find_fixed_point(model, x0, u0, energy=energy, free_action=True, fixed=fixed, tol=tol)
    if not fp.converged:
        raise ValueError(f"no periodic gait through the apex {t.tolist()} from the guess "
                         f"{x0.tolist()}, {u0.tolist()}: {fp.failure}")
    return fp.state, fp.action


def _target_gait(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The periodic gait (x*, u*) through the env's target apex, shot from its nominal
    state (and, with a pitch-rate action, the default gait's action)."""
    from slip_envs.envs.slipper import DEFAULT_GAIT_ACTION

    e = env.unwrapped
    u_guess = (np.array(DEFAULT_GAIT_ACTION) if len(e.model.action_names) == 2 else None)
    return slipper_gait(e.model, e.target, e.nominal_state(), u_guess)


def baselines(env: gym.Env) -> dict[str, Policy]:
    """``fixed_angle`` (FixedAction(u*)) and ``lqr`` (LinearFeedback) at the env's target
    gait, and ``lqr_raised``: the *raised-target rule* (fixed before any learned
    comparison), LQR at the periodic gait through the apex (y* + r, vx*) with r the rough
    level's roughness (``slip_envs.agents.disturbance``, 0.03 m): a stance ground up to r
    above the last one then leaves the nominal flight clearance. A runner without hip work
    (energy conserved) cannot gain height: its raised apex is (y* + r, sqrt(vx*² − 2 g r)),
    the COM's height bought with its speed."""
    e = env.unwrapped
    low = e.action_space.low.astype(np.float64)
    high = e.action_space.high.astype(np.float64)
    xs, us = _target_gait(env)
    if (us < low).any() or (us > high).any():
        raise ValueError(f"the gait's action {us.tolist()} lies outside the action box "
                         f"[{low.tolist()}, {high.tolist()}]")
    return {"fixed_angle": FixedAction(us),
            "lqr": LinearFeedback.design(e.model, xs, us, low, high, gain="lqr", name="lqr"),
            **raised(env, disturbance(SLIPPER_ID).rough, xs, us)}


def raised(env: gym.Env, raise_by: float, xs: Any = None, us: Any = None) -> dict[str, Policy]:
    """``lqr_raised``: LQR at the periodic gait through the target apex raised by
    ``raise_by`` [m] (with the speed traded for it when energy is conserved), found by
    shooting from the target gait (xs, us) (computed when not given). :func:`baselines`
    uses ``raise_by`` = the rough level's roughness; other values trace the family's
    trade of nominal return for clearance (:mod:`slip_envs.agents.frontier`)."""
    e = env.unwrapped
    low = e.action_space.low.astype(np.float64)
    high = e.action_space.high.astype(np.float64)
    if xs is None or us is None:
        xs, us = _target_gait(env)
    r = float(raise_by)
    target = np.asarray(e.target, dtype=np.float64) + [r, 0.0]
    if e.model.conserves_energy:  # no hip work: trade the COM's speed for height, as SLIP
        target[1] = math.sqrt(target[1] ** 2 - 2.0 * e.model.params.g * r)
    xr, ur = slipper_gait(e.model, target, xs, us)
    if (ur < low).any() or (ur > high).any():
        raise ValueError(f"the raised gait's action {ur.tolist()} lies outside the action box")
    return {"lqr_raised": LinearFeedback.design(e.model, xr, ur, low, high, gain="lqr",
                                                name="lqr_raised")}
