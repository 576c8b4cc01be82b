"""Multiple shooting: phase descriptions against scipy references, agreement with single
shooting on stable and unstable gaits, the case single shooting cannot start from, and
the find_fixed_point API (method = solver, jacobian = the Jacobian method)."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slip_envs.agents.policy import LinearPolicy
from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.models import SLIP, Hopper, HopperParams, SLIPParams, SLIPTouchdown
from slip_envs.models.hybrid import NUMERIC, HasHybridPhases, evaluate

sys.path.insert(0, str(Path(__file__).parent))
from reference_hopper import reference_spring  # noqa: E402
from reference_slip import reference_apex, reference_touchdown  # noqa: E402

P_SLIP = SLIPParams()
SLIP_MODEL = SLIP(P_SLIP)
E_SLIP = SLIP_MODEL.energy([1.0, 5.0])  #: the 1 m / 5 m/s energy shell [J]
HOPPER_PARAMS = HopperParams(vertical="spring")
HOPPER = Hopper(HOPPER_PARAMS)
AGREE = 1e-8  #: every solver agrees with single shooting to this (scaled) [-]
REF_TOL = 1e-9  #: the scipy reference returns a fixed point to this (scaled) [-]


def _touchdown_model(beta_deg: float) -> SLIPTouchdown:
    """SLIP's touchdown section at the speed of the 1 m / 5 m/s energy for this beta."""
    beta = math.radians(beta_deg)
    v = math.sqrt(2.0 * (E_SLIP / P_SLIP.m - P_SLIP.g * P_SLIP.l0 * math.sin(beta)))
    return SLIPTouchdown(P_SLIP, speed=v)


def _pd_gains() -> tuple[float, float]:
    """Deadbeat discrete PD gains of the spring hopper's pitch map at its upright hop
    (tr = det = 0 of the 2x2 pitch block of A + B K, from the exact linearization)."""
    x0, u0 = HOPPER.nominal_state()
    _, A, B = HOPPER.linearize(x0, u0)
    b1, b2, T = -B[0, 0], -B[1, 0], A[0, 1]
    kp = 1.0 / (b2 * T)
    return kp, (2.0 - b1 * kp) / b2


# --- the phase descriptions -----------------------------------------------------------------
def _cycles():
    yield "slip apex", SLIP_MODEL, SLIP_MODEL.hybrid_phases(), np.array([1.0, 5.0]), \
        np.array([math.radians(68.0)])
    td = _touchdown_model(68.0)
    yield "slip touchdown", td, td.hybrid_phases(), np.array([0.1]), np.array([math.radians(68.0)])
    yield "hopper", HOPPER, HOPPER.hybrid_phases(), np.array([0.05, 0.3, 1.3]), np.array([0.02])


@pytest.mark.parametrize("case", list(_cycles()), ids=lambda c: c[0])
def test_chained_phase_flows_are_the_models_stride(case):
    """The phases, run for the guessed durations and joined by their transitions, give
    the model's own next section state; every guard is zero at its phase's end."""
    _, model, cyc, x, u = case
    assert isinstance(model, HasHybridPhases)
    guess = cyc.guess(x, u)
    s = evaluate(cyc.start, x, u)
    np.testing.assert_allclose(s, guess[0][0], atol=1e-15)
    for ph, (s_guess, T) in zip(cyc.phases, guess):
        np.testing.assert_allclose(s, s_guess, rtol=1e-11, atol=1e-12)
        fl = ph.flow(s, T, u)
        assert fl.ok
        assert abs(float(evaluate(ph.guard, fl.state, u))) / ph.guard_unit < 1e-10
        s = evaluate(ph.transition, fl.state, u)
    np.testing.assert_allclose(s, model.stride(x, u).state, rtol=1e-11, atol=1e-12)


def _slip_stance_reference(s0, tau):
    p = P_SLIP
    w2 = p.k / p.m

    def rhs(t, z):
        x, y = z[0], z[1]
        c = w2 * (p.l0 / math.hypot(x, y) - 1.0)
        return [z[2], z[3], c * x, c * y - p.g]
    return solve_ivp(rhs, (0.0, tau), s0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]


def _hopper_reference(f_on, s0, tau, dx, stance=True):
    p = HOPPER_PARAMS

    def rhs(t, q):
        F = p.m * (-p.omega_n ** 2 * q[0] - 2 * p.zeta * p.omega_n * q[1]) + f_on if stance \
            else 0.0
        return [q[1], F / p.m - p.g, q[3], -F * dx / p.I]
    return solve_ivp(rhs, (0.0, tau), s0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]


def test_phase_flows_and_their_derivatives_against_scipy():
    """Each phase flow from random states and durations against DOP853 at 1e-12 (SLIP's
    stance in its Cartesian form, the hopper's phases from their ODEs); the
    state-transition matrix, time and action derivatives against central differences
    of the reference."""
    rng = np.random.default_rng(7)
    cyc = SLIP_MODEL.hybrid_phases()
    stance = cyc.phases[1]
    u = np.array([1.2])
    for _ in range(4):
        th = rng.uniform(1.0, 2.0)
        l = rng.uniform(0.85, 1.0)
        s0 = np.array([-l * math.cos(th), l * math.sin(th), rng.uniform(3, 6), rng.uniform(-2, 2)])
        tau = rng.uniform(0.01, 0.12)
        fl = stance.flow(s0, tau, u)
        assert fl.ok
        np.testing.assert_allclose(fl.state, _slip_stance_reference(s0, tau), atol=1e-9)
        np.testing.assert_allclose(fl.d_time, evaluate(stance.field, fl.state, u), atol=1e-12)
        h = 1e-6
        fd = np.column_stack([(_slip_stance_reference(s0 + h * e, tau)
                               - _slip_stance_reference(s0 - h * e, tau)) / (2 * h)
                              for e in np.eye(4)])
        np.testing.assert_allclose(fl.d_state, fd, atol=1e-5)
    hcyc = HOPPER.hybrid_phases()
    p = HOPPER_PARAMS
    for ph, f_on, stance_phase in ((hcyc.phases[0], 0.0, False), (hcyc.phases[1], 0.0, True),
                                   (hcyc.phases[2], p.f, True)):
        for _ in range(3):
            s0 = np.array([rng.uniform(-0.02, 0.0), rng.uniform(-1.5, 1.5), rng.uniform(-0.3, 0.3),
                           rng.uniform(-1, 1)])
            dx = rng.uniform(-0.05, 0.05)
            tau = rng.uniform(0.01, 0.1)
            fl = ph.flow(s0, tau, np.array([dx]))
            ref = _hopper_reference(f_on, s0, tau, dx, stance_phase)
            np.testing.assert_allclose(fl.state, ref, atol=1e-10)
            np.testing.assert_allclose(fl.d_time, evaluate(ph.field, fl.state, [dx]), atol=1e-10)
            h = 1e-6
            fd = np.column_stack([(_hopper_reference(f_on, s0 + h * e, tau, dx, stance_phase)
                                   - _hopper_reference(f_on, s0 - h * e, tau, dx, stance_phase))
                                  / (2 * h) for e in np.eye(4)])
            np.testing.assert_allclose(fl.d_state, fd, atol=1e-6)
            fu = (_hopper_reference(f_on, s0, tau, dx + h, stance_phase)
                  - _hopper_reference(f_on, s0, tau, dx - h, stance_phase)) / (2 * h)
            np.testing.assert_allclose(fl.d_action[:, 0], fu, atol=1e-6)


# --- agreement with single shooting -----------------------------------------------------------
def _scaled(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / max(1.0, float(np.max(np.abs(b))))


def _agree(ss, ms):
    assert ss.converged and ms.converged, (ss.failure, ms.failure)
    assert ms.solver == "multiple_shooting" and ss.solver == "single_shooting"
    assert _scaled(ms.state, ss.state) <= AGREE
    assert _scaled(ms.action, ss.action) <= AGREE
    assert ms.stable == ss.stable
    np.testing.assert_allclose(np.sort_complex(ms.multipliers), np.sort_complex(ss.multipliers),
                               rtol=1e-6, atol=1e-6)
    assert ms.solver_info["defect"] <= 1e-12


# SLIP on the 1 m / 5 m/s energy shell: the Seyfarth band's stable gait (68 deg), the
# unstable upper branch above the fold (67 deg, multiplier +1.44), the flip-unstable
# lower branch above 68.85 deg (70 deg: -4.55) and a strongly unstable one (70.5: -13.4)
SLIP_GAITS = [(68.0, 0.95, True), (67.0, 1.2, False), (70.0, 0.95, False),
              (70.5, 0.95, False)]


@pytest.mark.parametrize("beta_deg, y0, stable", SLIP_GAITS)
def test_slip_apex_agrees_with_single_shooting(beta_deg, y0, stable):
    beta = [math.radians(beta_deg)]
    x0 = SLIP_MODEL.state_from_energy(y0, E_SLIP)
    ss = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP)
    ms = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, method="multiple_shooting")
    _agree(ss, ms)
    assert ms.stable is stable
    assert ms.energy == pytest.approx(E_SLIP, rel=1e-13)
    # the independent scipy reference returns the point
    ref = reference_apex(ms.state, beta[0])
    assert ref.failure is None and _scaled(ref.state, ms.state) <= REF_TOL
    # the phase durations are the stride's
    fall, stance, rise = ms.solver_info["durations"]
    assert stance == pytest.approx(ms.stride["t_stance"], rel=1e-9)
    assert fall + rise == pytest.approx(ms.stride["t_flight"], rel=1e-9)


def test_slip_free_action_agrees():
    """beta solved at a held apex height."""
    x0 = SLIP_MODEL.state_from_energy(1.0, E_SLIP)
    kw = dict(energy=E_SLIP, free_action=True, fixed=("y",))
    ss = find_fixed_point(SLIP_MODEL, x0, [math.radians(68.0)], **kw)
    ms = find_fixed_point(SLIP_MODEL, x0, [math.radians(68.0)], method="multiple_shooting", **kw)
    _agree(ss, ms)
    assert ms.state[0] == 1.0
    ref = reference_apex(ms.state, ms.action[0])
    assert _scaled(ref.state, ms.state) <= REF_TOL


@pytest.mark.parametrize("beta_deg, d0", [(68.0, 0.1), (70.0, 0.0), (68.0, 0.45)])
def test_slip_touchdown_section_agrees(beta_deg, d0):
    model = _touchdown_model(beta_deg)
    beta = [math.radians(beta_deg)]
    ss = find_fixed_point(model, [d0], beta)
    ms = find_fixed_point(model, [d0], beta, method="multiple_shooting")
    _agree(ss, ms)
    ref = reference_touchdown(ms.state[0], model.speed, beta[0])
    assert ref.failure is None and abs(ref.state[0] - ms.state[0]) <= REF_TOL


def test_segment_count_does_not_change_the_gait():
    beta = [math.radians(70.0)]
    x0 = SLIP_MODEL.state_from_energy(0.95, E_SLIP)
    pts = [find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, method="multiple_shooting",
                            segments=k) for k in (1, 2, 8)]
    assert [p.solver_info["segments"] for p in pts] == [[1, 1, 1], [1, 2, 1], [1, 8, 1]]
    for p in pts[1:]:
        assert p.converged and _scaled(p.state, pts[0].state) <= AGREE


@pytest.mark.parametrize("which", ["pd", "p", "mixed"])
def test_hopper_closed_loop_agrees(which):
    """Spring hopper under discrete foot placement Δx = K (x - x_ref): deadbeat PD
    (stable), P only (never stable, det > 1: notes §2.2.3) and a mixed law with a ẏ term."""
    kp, kd = _pd_gains()
    K = {"pd": [[kp, kd, 0.0]], "p": [[kp, 0.0, 0.0]], "mixed": [[0.5 * kp, 0.7 * kd, 0.3]]}[which]
    pol = LinearPolicy([0.1, 0.0, 1.2], [0.0], K)
    ss = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol)
    ms = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol, method="multiple_shooting")
    _agree(ss, ms)
    assert ms.stable is (which != "p")
    ref = reference_spring(HOPPER_PARAMS, ms.state, float(pol(ms.state)[0]))
    assert ref.failure is None and _scaled(ref.state, ms.state) <= REF_TOL


def test_hopper_on_a_staircase_agrees():
    """Hopping down 2 cm every stride: damping and actuator still balance in a gait."""
    kp, kd = _pd_gains()
    pol = LinearPolicy([0.0, 0.0, 1.2], [0.0], [[kp, kd, 0.0]])
    ss = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol, ground=-0.02)
    ms = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol, ground=-0.02,
                          method="multiple_shooting")
    _agree(ss, ms)
    flat = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol)
    assert ms.state[2] > flat.state[2] + 0.01  # faster liftoff after the longer drop
    ref = reference_spring(HOPPER_PARAMS, ms.state, float(pol(ms.state)[0]), ground=-0.02)
    assert ref.failure is None and _scaled(ref.state, ms.state) <= REF_TOL


def test_hopper_free_foot_placement_agrees():
    kw = dict(free_action=True, fixed=("theta",))
    ss = find_fixed_point(HOPPER, [0.1, 0.3, 1.0], [0.02], **kw)
    ms = find_fixed_point(HOPPER, [0.1, 0.3, 1.0], [0.02], method="multiple_shooting", **kw)
    _agree(ss, ms)
    assert abs(ms.action[0]) < 1e-12 and abs(ms.state[1]) < 1e-12  # upright: Δx = θ̇ = 0


# --- where single shooting cannot start ----------------------------------------------------
def test_single_shooting_fails_where_multiple_shooting_converges():
    """SLIP's touchdown section at beta = 70.5 deg (the 1 m / 5 m/s energy): the periodic
    gait delta* = 0.0078 rad is strongly flip-unstable (multiplier -13.4). From
    delta0 = 0.05 rad the stride fails (the flight after liftoff never comes back down
    to the touchdown height: no_touchdown), so single shooting stops at its first
    stride; multiple shooting needs only each phase's flow and converges to the gait."""
    model = _touchdown_model(70.5)
    beta = [math.radians(70.5)]
    assert model.stride([0.05], beta).failure == "no_touchdown"
    ss = find_fixed_point(model, [0.05], beta)
    assert not ss.converged and "no_touchdown" in ss.failure
    ms = find_fixed_point(model, [0.05], beta, method="multiple_shooting")
    assert ms.converged and ms.residual < 1e-9
    assert ms.nontrivial[0].real == pytest.approx(-13.4164, abs=1e-3)
    assert not ms.stable
    near = find_fixed_point(model, [0.0], beta)  # single shooting from a start that works
    assert near.converged and abs(near.state[0] - ms.state[0]) <= AGREE
    ref = reference_touchdown(ms.state[0], model.speed, beta[0])
    assert abs(ref.state[0] - ms.state[0]) <= REF_TOL


def test_trust_region_takes_over_where_the_line_search_stalls():
    """beta = 70.8 deg: the gait delta* = 0.00088 rad has the multiplier -124.6; from
    delta0 = 0.3 rad Newton's line search stalls on a local minimum of the defect, and the
    trust-region solve from the start reaches the gait that single shooting finds from
    delta0 = 0."""
    model = _touchdown_model(70.8)
    beta = [math.radians(70.8)]
    ms = find_fixed_point(model, [0.3], beta, method="multiple_shooting")
    assert ms.converged and ms.solver_info["lifted_solver"] == "newton+trust_region"
    ss = find_fixed_point(model, [0.0], beta)
    _agree(ss, ms)
    assert ms.nontrivial[0].real == pytest.approx(-124.6, abs=0.01)
    ms1 = find_fixed_point(model, [0.05], beta, method="multiple_shooting")
    assert ms1.solver_info["lifted_solver"] == "newton"
    assert abs(ms1.state[0] - ss.state[0]) <= AGREE


def test_failures_are_data():
    """No gait below the Seyfarth band (64 deg): multiple shooting reports a failure."""
    fp = find_fixed_point(SLIP_MODEL, [1.0, 5.0], [math.radians(64.0)], energy=E_SLIP,
                          method="multiple_shooting", max_iter=30)
    assert not fp.converged and fp.failure
    assert not fp.stable
    # no stance to start from: the apex below the touchdown height
    fp = find_fixed_point(SLIP_MODEL, [0.5, 5.0], [math.radians(68.0)],
                          method="multiple_shooting")
    assert not fp.converged and fp.failure.startswith("no initial trajectory")


# --- the API -----------------------------------------------------------------------------------
def test_method_is_the_solver_and_old_jacobian_spellings_still_work():
    x0, beta = [1.0, 5.0], [math.radians(68.0)]
    ref = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP)
    assert ref.solver == "single_shooting"
    for kw in ({"method": "fd"}, {"method": "exact"}, {"jacobian": "fd"},
               {"method": "single", "jacobian": "exact"}, {"method": "single_shooting"}):
        fp = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, **kw)
        assert fp.solver == "single_shooting" and fp.converged
        assert _scaled(fp.state, ref.state) <= 1e-11
    fp = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, method="multiple_shooting",
                          jacobian="fd")
    assert fp.converged and fp.solver == "multiple_shooting"
    d = fp.to_dict()
    assert d["solver"] == "multiple_shooting" and isinstance(d["solver_info"]["durations"], list)


@pytest.mark.parametrize("kw, match", [
    ({"method": "newton"}, "method must be one of"),
    ({"method": "fd", "jacobian": "exact"}, "conflicts"),
    ({"jacobian": "spline"}, "jacobian must be one of"),
    ({"segments": 3}, "segments= applies"),
    ({"method": "multiple_shooting", "mesh": 3}, "mesh= applies"),
    ({"method": "multiple_shooting", "segments": 0}, "segments must be an integer"),
    ({"method": "multiple_shooting", "segments": True}, "segments must be an integer"),
])
def test_bad_options_are_value_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        find_fixed_point(SLIP_MODEL, [1.0, 5.0], [1.2], energy=E_SLIP, **kw)


def test_models_without_phases_are_refused_by_name():
    from slip_envs.models import Hopper as H

    impulse = H(HopperParams())
    assert not isinstance(impulse, HasHybridPhases)
    with pytest.raises(ValueError, match="ImpulseHopper has no hybrid-phase description"):
        find_fixed_point(impulse, [0.0, 0.0], [0.0], method="multiple_shooting")
    with pytest.raises(ValueError, match="flat ground only"):
        _touchdown_model(68.0).hybrid_phases(ground=0.1)


def test_collocation_without_casadi_is_one_import_error_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(ImportError) as info:
        find_fixed_point(SLIP_MODEL, [1.0, 5.0], [1.2], energy=E_SLIP, method="collocation")
    msg = str(info.value)
    assert "\n" not in msg and "[opt]" in msg and "collocation" in msg


def test_numeric_namespace_matches_math():
    assert NUMERIC.atan2(1.0, -1.0) == math.atan2(1.0, -1.0)
    assert NUMERIC.sqrt(2.0) == math.sqrt(2.0)
