"""Analytic baselines for FlywheelSLIP-v0 (the :class:`slip_envs.agents.policy.Policy` interface).

The flywheel SLIP's apex section has state x = (y, vx, ω) and action u = (β,), the
touchdown angle from the ground (docs/models.md,
"Flywheel SLIP (placed leg): apex section"). At a periodic gait (x*, β*) the open-loop stride map A = ∂P/∂x has three
multipliers:

- 1, the *family multiplier*: every gait has matched spin, so its touchdown loses
  nothing and the loss is second order around it; ∇E is a left eigenvector with
  eigenvalue 1 (∇Eᵀ A = ∇Eᵀ) and, since a κ- or β-change costs no energy to first
  order, ∇Eᵀ B = 0: no feedback can move it, and the gaits of nearby energies are the
  family's other members;
- 0 exactly: the stance sees the apex only through the two rates (l̇, θ̇⁺) just after
  the impact, so the 3 × 3 map has rank 2;
- λ, the one that decides stability (0.79 at the default target, open-loop stable).

So the designs live on the energy level set (``LinearFeedback`` restricts A and B to
ker ∇Eᵀ, exactly as for SLIP), where the map is 2-D with multipliers (0, λ):

* ``fixed_angle`` — :class:`~slip_envs.agents.baselines.FixedAngle` at β*: the open-loop
  self-stable runner; closed loop = open loop, multipliers (1; λ, 0).
* ``lqr`` — :class:`~slip_envs.agents.baselines.LinearFeedback` with discrete LQR on the
  level set (Bryson's-rule weights, as SLIP-v0's): β = β* + K (x − x*), K ∇E-blind.
* ``deadbeat`` — :class:`~slip_envs.agents.baselines.Deadbeat` on the apex height: β
  chosen by root finding so that the next apex height is y*. **It exists**: on the
  level set only one multiplier is nontrivial (the other is already 0), and the next
  apex height depends on β (∂y'/∂β = −1.86 m/rad at the default gait), so one β per
  stride sets it. What y' = y* leaves free on the level set is how the kinetic energy
  splits between vx and ω, and that split barely carries over a stride: linearized at
  the default gait the closed loop has the multipliers 0.0047 and 0 on the level set
  (and the family's 1), i.e. deadbeat to within half a percent in one stride. (The
  linear deadbeat ``LinearFeedback.design(..., gain="deadbeat")``, Ackermann on the
  level set, puts both at 0 exactly, but only for small deviations.)

:func:`baselines` builds the three for an env (``slip_envs.agents.baselines.baselines_for``
calls it for "slip_envs/FlywheelSLIP-v0").
"""
from __future__ import annotations

import gymnasium as gym

from slip_envs.agents.baselines import Deadbeat, FixedAngle, LinearFeedback
from slip_envs.agents.policy import Policy

ENV_ID = "slip_envs/FlywheelSLIP-v0"


def baselines(env: gym.Env) -> dict[str, Policy]:
    """{"fixed_angle", "lqr", "deadbeat"} at the target gait of a FlywheelSLIP-v0 env
    (``env.unwrapped.nominal_state()``, ``nominal_action()``; see the module docstring)."""
    e = env.unwrapped
    low = float(e.action_space.low[0])
    high = float(e.action_space.high[0])
    xs = e.nominal_state()
    beta = float(e.nominal_action()[0])
    return {
        "fixed_angle": FixedAngle(beta),
        "lqr": LinearFeedback.design(e.model, xs, [beta], [low], [high], gain="lqr",
                                     name="lqr"),
        "deadbeat": Deadbeat(e.model, xs[0], low, high, beta_ref=beta, coordinate="y",
                             name="deadbeat"),
    }
