"""The spring hopper's stride as hybrid phases (``slip_envs.models.hybrid``), for
multiple shooting and collocation (``SpringHopper.hybrid_phases``; discrete control, Δx
held through stance).

State of every phase: (z, ż, θ, θ̇), z = y − (l0 + the liftoff ground) the height of the
COM above its liftoff height (in stance: the leg compression, z ≤ 0) [m, m/s, rad, rad/s].
With the leg force F = m (z̈ + g) (m ÿ = F − m g), the pitch obeys θ̈ = −F Δx / I in
stance and θ̈ = 0 in flight (notes eq. 8), so from any start (z0, ż0, θ0, θ̇0)

    θ̇(t) = θ̇0 − (Δx m/I) (ż(t) − ż0 + g t),
    θ(t) = θ0 + θ̇0 t − (Δx m/I) (z(t) − z0 − ż0 t + g t²/2),

and z(t) is the model's closed form (``_hopper_spring.leg_state`` of a ``ForceProfile``
started at (z0, ż0)). Phases:

1. **flight** from liftoff (z = 0, ż = ẏ): ballistic; guard z − ground = 0 falling
   (touchdown at rest length on the next ground). Transition: z − ground.
2. **compression**: z̈ = −ω_n² z − 2ζω_n ż − g (no actuator); guard ż = 0 rising
   (maximum compression). Transition: the identity.
3. **extension**: the same with the actuator force f on; guard z = 0 rising (liftoff).
   Transition: the section state (θ, θ̇, ż).

The flows are exact, and so are their derivatives (differentiated closed forms).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from slip_envs.models._hopper_pitch import ForceProfile
from slip_envs.models._hopper_spring import leg_state
from slip_envs.models.base import CODE_OK
from slip_envs.models.hybrid import HybridCycle, Phase, PhaseFlow, evaluate

if TYPE_CHECKING:
    from slip_envs.models._hopper_spring import SpringHopper

#: extension time guessed when a stride does not reach liftoff, in half damped periods
#: π/ω_d [-]
EXTENSION_GUESS = 0.5


def _leg_flow(mass: float, inertia: float, g: float, omega2: float, sigma: float,
              omega_d: float, f_on: float):
    """The flow of a stance phase with actuator force ``f_on`` [N] (0: passive)."""
    z_rest = (f_on / mass - g) / omega2  # the phase's equilibrium compression [m]

    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        z0, zd0, th0, om0 = (float(v) for v in s)
        dx = float(u[0])
        a = dx * mass / inertia
        amp = z0 - z_rest
        fp = ForceProfile(z_rest, amp, (zd0 + sigma * amp) / omega_d, sigma, omega_d, omega2,
                          mass, f_on)
        q = leg_state(tau, fp)
        e = math.exp(-sigma * tau)
        c, sn = math.cos(omega_d * tau), math.sin(omega_d * tau)
        # the damped oscillator's state-transition matrix d(z, ż)(tau) / d(z0, ż0)
        zz = e * (c + sigma / omega_d * sn)
        zv = e * sn / omega_d
        vz = -e * omega2 / omega_d * sn
        vv = e * (c - sigma / omega_d * sn)
        Q = q.z - z0 - zd0 * tau + 0.5 * g * tau * tau
        W = q.z_dot - zd0 + g * tau
        end = np.array([q.z, q.z_dot, th0 + om0 * tau - a * Q, om0 - a * W])
        d_state = np.array([
            [zz, zv, 0.0, 0.0],
            [vz, vv, 0.0, 0.0],
            [-a * (zz - 1.0), -a * (zv - tau), 1.0, tau],
            [-a * vz, -a * (vv - 1.0), 0.0, 1.0]])
        z_ddot = -omega2 * q.z - 2.0 * sigma * q.z_dot - g + f_on / mass
        d_time = np.array([q.z_dot, z_ddot, end[3], -a * (z_ddot + g)])
        d_action = np.array([[0.0], [0.0], [-mass / inertia * Q], [-mass / inertia * W]])
        ok = bool(tau > 0.0 and np.isfinite(end).all() and np.isfinite(d_state).all())
        return PhaseFlow(ok, end, d_state, d_time, d_action)
    return flow


def _leg_field(mass: float, inertia: float, g: float, omega2: float, sigma: float,
               f_on: float):
    def field(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        force = mass * (-omega2 * s[0] - 2.0 * sigma * s[1]) + f_on
        return [s[1], force / mass - g, s[3], -force * u[0] / inertia]
    return field


def _flight_flow(g: float):
    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        z0, zd0, th0, om0 = (float(v) for v in s)
        end = np.array([z0 + zd0 * tau - 0.5 * g * tau * tau, zd0 - g * tau, th0 + om0 * tau,
                        om0])
        d_state = np.eye(4)
        d_state[0, 1] = tau
        d_state[2, 3] = tau
        return PhaseFlow(bool(np.isfinite(end).all()), end, d_state,
                         np.array([zd0 - g * tau, -g, om0, 0.0]), np.zeros((4, len(u))))
    return flow


def spring_cycle(model: "SpringHopper", ground: float = 0.0) -> HybridCycle:
    """The liftoff-to-liftoff stride of the discrete-control spring hopper onto the ground
    ``ground`` [m] (module docstring)."""
    p = model.params
    leg = model.leg
    L, V, T, W = p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.l0 / p.g), math.sqrt(p.g / p.l0)
    gr = float(ground)
    names = ("z", "z_dot", "theta", "theta_dot")
    units = (L, V, 1.0, W)
    flight = Phase(
        name="flight", state_names=names, units=units,
        field=lambda s, u, xp: [s[1], -p.g, s[3], 0.0],
        flow=_flight_flow(p.g), guard=lambda s, u, xp: s[0] - gr, guard_unit=L,
        guard_direction=-1, transition=lambda s, u, xp: [s[0] - gr, s[1], s[2], s[3]],
        split=False)
    stance = {}
    for name, f_on, guard, direction, transition in (
            ("compression", 0.0, lambda s, u, xp: s[1], +1,
             lambda s, u, xp: [s[0], s[1], s[2], s[3]]),
            ("extension", p.f, lambda s, u, xp: s[0], +1,
             lambda s, u, xp: [s[2], s[3], s[1]])):
        stance[name] = Phase(
            name=name, state_names=names, units=units,
            field=_leg_field(p.m, p.I, p.g, leg.omega2, leg.sigma, f_on),
            flow=_leg_flow(p.m, p.I, p.g, leg.omega2, leg.sigma, leg.omega_d, f_on),
            guard=guard, guard_unit=V if name == "compression" else L,
            guard_direction=direction, transition=transition, split=True)

    def guess(x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, float]]:
        vert = model.vertical(float(x[2]), gr)
        if not (math.isfinite(vert.t_flight) and math.isfinite(vert.t_c)):
            raise ValueError(f"no stance to start from at y_dot = {x[2]} m/s (vertical "
                             f"outcome code {vert.code})")
        t_rise = vert.t_rise if vert.code == CODE_OK else EXTENSION_GUESS * math.pi / leg.omega_d
        s = np.array([0.0, float(x[2]), float(x[0]), float(x[1])])
        out = []
        for phase, dur in ((flight, vert.t_flight), (stance["compression"], vert.t_c),
                           (stance["extension"], t_rise)):
            out.append((s, float(dur)))
            fl = phase.flow(s, float(dur), u)
            if phase is not stance["extension"]:
                s = evaluate(phase.transition, fl.state, u)
        return out

    return HybridCycle(
        phases=(flight, stance["compression"], stance["extension"]),
        start=lambda x, u, xp: [0.0, x[2], x[0], x[1]],
        section_units=(1.0, W, V), action_units=(L,), time_unit=1.0 / p.omega_n,
        guess=guess, energy=None, ground=gr)
