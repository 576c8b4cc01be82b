"""Analytic baselines for SpokedRunner-v0 (the :class:`slip_envs.agents.policy.Policy` interface).

The spoked runner's liftoff section has state x = (θ, l̇, θ̇) and action u = (κ,), the
stiffness scale of the spoke that lands next (docs/models.md,
"d-spoke runner: liftoff section"). At a periodic gait (x*, κ*) the open-loop map A = ∂P/∂x has the family
multiplier 1 (∇Eᵀ A = ∇Eᵀ: a gait keeps its energy and the touchdown loss is second
order around it; and ∇Eᵀ B = 0 since κ costs no energy, so no feedback moves it) and
**two** nontrivial multipliers: besides the stance, the spin sets when the next spoke
lands. At the default target (rolling speed 3 m/s, κ* = 1) they are the complex pair
−0.583 ± 0.657i, |λ| = 0.879: stable, slowly ringing. Every design lives on the energy
level set (``LinearFeedback`` restricts A and B to ker ∇Eᵀ, as for SLIP), where the map
is 2-D with one input:

* ``fixed_kappa`` — :class:`FixedAction` at κ* = 1: the passive runner, closed loop =
  open loop.
* ``lqr`` — :class:`~slip_envs.agents.baselines.LinearFeedback`, discrete LQR on the level
  set with Bryson's-rule weights: κ = 1 + K (x − x*); multipliers −0.356 ± 0.468i,
  |λ| = 0.588 at the default gait.
* ``deadbeat`` — ``LinearFeedback`` with ``gain="deadbeat"``: Ackermann's formula on the
  level set puts both nontrivial multipliers at 0 (a nilpotent closed loop: any small
  deviation on the level set is gone after **two** strides). (A_r, B_r) is controllable
  (the controllability matrix's singular values are 0.69 and 0.42 at the default gait),
  so this gain exists.

  **A one-stride deadbeat does not exist**: one κ per stride can set one coordinate of
  the next liftoff, but the level set has two nontrivial ones. Setting one of them by
  κ leaves the other's zero dynamics: holding θ' = θ* leaves the multiplier −0.514
  (stable, but no deadbeat), holding l̇' or θ̇' unstable ones (3.87, −1.58). The
  two-stride deadbeat is the fastest a single κ can do.

:func:`baselines` builds the three for an env (``slip_envs.agents.baselines.baselines_for``
calls it for "slip_envs/SpokedRunner-v0").
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from slip_envs.agents.baselines import LinearFeedback
from slip_envs.agents.policy import Policy

ENV_ID = "slip_envs/SpokedRunner-v0"


class FixedAction(Policy):
    """The same action at every stride (open loop; here the passive κ); Jacobian zero."""

    def __init__(self, action: Any, name: str = "fixed_kappa") -> None:
        a = np.atleast_1d(np.asarray(action, dtype=np.float64))
        if a.ndim != 1 or a.size == 0 or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite, non-empty vector, got {action!r}")
        self.u = a
        self.name = name

    def action(self, state: np.ndarray) -> np.ndarray:
        return self.u.copy()

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        return np.zeros((self.u.size, np.asarray(state).size))


def baselines(env: gym.Env) -> dict[str, Policy]:
    """{"fixed_kappa", "lqr", "deadbeat"} at the target gait of a SpokedRunner-v0 env
    (``env.unwrapped.nominal_state()``, ``nominal_action()``; see the module docstring)."""
    e = env.unwrapped
    low = e.action_space.low.astype(np.float64)
    high = e.action_space.high.astype(np.float64)
    xs = e.nominal_state()
    us = e.nominal_action()
    return {
        "fixed_kappa": FixedAction(us),
        "lqr": LinearFeedback.design(e.model, xs, us, low, high, gain="lqr", name="lqr"),
        "deadbeat": LinearFeedback.design(e.model, xs, us, low, high, gain="deadbeat",
                                          name="deadbeat"),
    }
