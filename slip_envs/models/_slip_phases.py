"""SLIP's stride as hybrid phases (``slip_envs.models.hybrid``), for multiple shooting
and collocation (``SLIP.hybrid_phases``, ``SLIPTouchdown.hybrid_phases``).

Phases of the apex section (state (y, vx), action β):

1. **fall**, state (y, vx, vy) of the mass, y above the ground of the last stance: exact
   ballistic flight from the apex (vy = 0) until the hip reaches the touchdown height,
   guard y − (ground + l0 sin β) = 0 falling. Transition: the mass relative to the foot,
   (−l0 cos β, y − ground, vx, vy).
2. **stance**, state (x, y, vx, vy) relative to the foot: r̈ = (k/m)(l0/|r| − 1) r − g ŷ,
   integrated with the state-transition matrix by the model's GBS steps
   (``_slip_variational``, the same equations and step rule as the exact
   linearization); guard |r| − l0 = 0 rising (liftoff). Transition: (y, vx, vy), heights
   now above the new ground.
3. **rise**, state (y, vx, vy): ballistic to the apex, guard vy = 0 falling.
   Transition: the section state (y, vx).

The touchdown section (state δ at the touchdown speed v) starts in stance at
(−l0 cos β, l0 sin β, v cos δ, −v sin δ); after liftoff one flight phase runs to the
touchdown height (guard y − l0 sin β = 0 falling) and the section state is
δ = atan2(−vy, vx).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from slip_envs.models._slip_kernels import base_step
from slip_envs.models._slip_variational import _flow
from slip_envs.models.base import CODE_OK
from slip_envs.models.hybrid import HybridCycle, Phase, PhaseFlow, ballistic_flow

if TYPE_CHECKING:
    from slip_envs.models.slip import SLIP, SLIPTouchdown

#: flight duration guessed when a stride gives none (the mass not rising at liftoff),
#: in units of sqrt(l0/g) [-]
FLIGHT_GUESS = 0.1


def _stance_field(w2: float, l0: float, g: float):
    def field(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        x, y, vx, vy = s[0], s[1], s[2], s[3]
        c = w2 * (l0 / xp.sqrt(x * x + y * y) - 1.0)
        return [vx, vy, c * x, c * y - g]
    return field


def _flight_field(g: float):
    def field(s: Sequence[Any], u: Sequence[Any], xp: Any) -> list[Any]:
        return [s[2], 0.0, -g]
    return field


def _stance_flow(w2: float, l0: float, g: float, h_spring: float):
    """The stance flow over tau [s] with its state-transition matrix (the base step of a
    stance at the segment's starting speed, ``_slip_kernels.base_step``)."""
    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        x, y, vx, vy = (float(v) for v in s)
        m = len(u)
        nan4 = np.full(4, np.nan)
        if not (tau > 0.0 and math.isfinite(tau) and math.isfinite(x + y + vx + vy)):
            return PhaseFlow(False, nan4, np.full((4, 4), np.nan), nan4, np.zeros((4, m)))
        h = base_step(h_spring, max(math.hypot(vx, vy), 1e-300), l0)
        res = _flow(x, y, vx, vy, tau, w2, l0, g, h)
        z = res.z
        end = z[:4].copy()
        phi = z[4:].reshape(4, 4).copy()
        xe, ye = end[0], end[1]
        c = w2 * (l0 / math.hypot(xe, ye) - 1.0)
        f_end = np.array([end[2], end[3], c * xe, c * ye - g])
        ok = res.code == CODE_OK and bool(np.isfinite(z).all())
        return PhaseFlow(ok, end, phi, f_end, np.zeros((4, m)))
    return flow


def _ballistic(g: float):
    def flow(s: np.ndarray, tau: float, u: np.ndarray) -> PhaseFlow:
        return ballistic_flow(s, tau, g, len(u))
    return flow


def _stance_phase(model: Any, transition: Any) -> Phase:
    p = model.params
    L, V = p.l0, math.sqrt(p.g * p.l0)
    return Phase(
        name="stance", state_names=("x", "y", "vx", "vy"), units=(L, L, V, V),
        field=_stance_field(model._w2, p.l0, p.g),
        flow=_stance_flow(model._w2, p.l0, p.g, model._h),
        guard=lambda s, u, xp: xp.sqrt(s[0] * s[0] + s[1] * s[1]) - p.l0,
        guard_unit=L, guard_direction=+1, transition=transition, split=True)



def apex_cycle(model: "SLIP", ground: float = 0.0) -> HybridCycle:
    """The apex stride of ``model`` (module docstring) onto the ground ``ground`` [m]."""
    p = model.params
    L, V, T = p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.l0 / p.g)
    gr = float(ground)
    fall = Phase(
        name="fall", state_names=("y", "vx", "vy"), units=(L, V, V),
        field=_flight_field(p.g), flow=_ballistic(p.g),
        guard=lambda s, u, xp: s[0] - gr - p.l0 * xp.sin(u[0]), guard_unit=L,
        guard_direction=-1,
        transition=lambda s, u, xp: [-p.l0 * xp.cos(u[0]), s[0] - gr, s[1], s[2]],
        split=False)
    stance = _stance_phase(model, lambda s, u, xp: [s[1], s[2], s[3]])
    rise = Phase(
        name="rise", state_names=("y", "vx", "vy"), units=(L, V, V),
        field=_flight_field(p.g), flow=_ballistic(p.g),
        guard=lambda s, u, xp: s[2], guard_unit=V, guard_direction=-1,
        transition=lambda s, u, xp: [s[0], s[1]], split=False)

    def guess(x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, float]]:
        beta = float(u[0])
        st = model.stride(np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64),
                          ground=gr)
        t_fall = st.info.get("t_fall")
        if t_fall is None:
            raise ValueError(f"no stance to start from: the apex {list(x)} is below the "
                             f"touchdown height ({st.failure})")
        vx = float(x[1])
        td = np.array([-p.l0 * math.cos(beta), p.l0 * math.sin(beta), vx, -p.g * t_fall])
        t_stance = st.t_stance if math.isfinite(st.t_stance) else math.pi / p.omega
        end = st.info.get("stance_end")
        if end is None or not np.isfinite(end).all():
            raise ValueError(f"no stance to start from ({st.failure})")
        lo = np.array([end[1], end[2], end[3]])
        t_rise = end[3] / p.g if end[3] > 0.0 else FLIGHT_GUESS * T
        return [(np.array([float(x[0]), vx, 0.0]), float(t_fall)), (td, float(t_stance)),
                (lo, float(t_rise))]

    return HybridCycle(
        phases=(fall, stance, rise),
        start=lambda x, u, xp: [x[0], x[1], 0.0],
        section_units=(L, V), action_units=(1.0,), time_unit=T, guess=guess,
        energy=lambda x, u, xp: 0.5 * p.m * x[1] * x[1] + p.m * p.g * x[0], ground=gr)


def touchdown_cycle(model: "SLIPTouchdown") -> HybridCycle:
    """The touchdown-to-touchdown stride of ``model`` on flat ground (module docstring)."""
    p = model.params
    L, V, T = p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.l0 / p.g)
    v = model.speed
    stance = _stance_phase(model, lambda s, u, xp: [s[1], s[2], s[3]])
    flight = Phase(
        name="flight", state_names=("y", "vx", "vy"), units=(L, V, V),
        field=_flight_field(p.g), flow=_ballistic(p.g),
        guard=lambda s, u, xp: s[0] - p.l0 * xp.sin(u[0]), guard_unit=L,
        guard_direction=-1, transition=lambda s, u, xp: [xp.atan2(-s[2], s[1])],
        split=False)

    def guess(x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, float]]:
        beta, delta = float(u[0]), float(x[0])
        st = model.stride(np.array([delta]), np.array([beta]))
        end = st.info.get("stance_end")
        if end is None or not np.isfinite(end).all() or not math.isfinite(st.t_stance):
            raise ValueError(f"no stance to start from at delta = {delta} ({st.failure})")
        td = np.array([-p.l0 * math.cos(beta), p.l0 * math.sin(beta), v * math.cos(delta),
                       -v * math.sin(delta)])
        y, vy = end[1], end[3]
        drop = y + 0.5 * vy * abs(vy) / p.g - p.l0 * math.sin(beta)
        if vy > 0.0 and drop >= 0.0:
            t_flight = (vy + math.sqrt(2.0 * p.g * drop)) / p.g
        elif vy > 0.0:  # the flight does not come down to the touchdown height: return to
            t_flight = 2.0 * vy / p.g  # the liftoff height
        else:
            t_flight = FLIGHT_GUESS * T
        return [(td, float(st.t_stance)), (np.array([y, end[2], vy]), float(t_flight))]

    return HybridCycle(
        phases=(stance, flight),
        start=lambda x, u, xp: [-p.l0 * xp.cos(u[0]), p.l0 * xp.sin(u[0]),
                                v * xp.cos(x[0]), -v * xp.sin(x[0])],
        section_units=(1.0,), action_units=(1.0,), time_unit=T, guess=guess, energy=None,
        ground=0.0)
