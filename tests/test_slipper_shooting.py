"""SLIPPER by multiple shooting and collocation (issue 12 item 2): the phase descriptions
(slip_envs/models/_slipper_phases.py) against the sympy Lagrange equations and a scipy
DOP853 reference, and agreement with single shooting to 1e-8 on a stable and on unstable
gaits, each gait also returned by the event-exact scipy stride reference
(tests/reference_slipper.py).

Gaits (the source's configuration, k~ = 9, beta = 66 deg, g~ = 0.2, the P law with the
desired pitch rate as an action):

* the full touchdown section of the hip's velocity, speed held at 1 by solving
  phi_dot_des: unstable (leading multiplier 1.09, the study's "unstable once speed is
  free");
* the reduced section (speed reset to 1) at that phi_dot_des: stable (max |lambda| 0.68);
* the apex section of SLIPPER-v0 (human scale, P law): the env's gait, unstable (1.09);
* the passive runner on its apex energy level: unstable (a complex pair of modulus 1.08).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import reference_slipper as R
from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.models.hybrid import HasHybridPhases, evaluate
from slip_envs.models.slipper import SOURCE_BETA, SLIPPER, SLIPPERParams, SLIPPERTouchdown

AGREE = 1e-8  #: every solver agrees with single shooting to this (scaled) [-]
REF_TOL = 1e-9  #: the scipy reference returns the gait to this (natural units) [-]
TOL = 1e-11  #: the solvers' tolerance [-]
P_SOURCE = SLIPPERParams.source(k_tilde=9.0, hip_mode="p", pitch_rate_action=True)
FULL = SLIPPERTouchdown(P_SOURCE, speed=None)  # the hip's velocity (the source's section)
RED = SLIPPERTouchdown(P_SOURCE, speed=1.0)
#: the full-section start: (speed, delta, phi, phi_dot), (beta, phi_dot_des) near the gait
FULL_START = (np.array([1.0, 0.145, 0.0, 0.0134]), np.array([SOURCE_BETA, -0.025]))
FREE_PHI_DOT_DES = dict(free_action=["phi_dot_des"], fixed=["speed"])


def _scaled(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


def _agree(ss, other, solver):
    assert ss.converged and other.converged, (ss.failure, other.failure)
    assert other.solver == solver and ss.solver == "single_shooting"
    assert _scaled(other.state, ss.state) <= AGREE
    assert _scaled(other.action, ss.action) <= AGREE
    assert other.stable == ss.stable
    np.testing.assert_allclose(np.sort_complex(other.multipliers),
                               np.sort_complex(ss.multipliers), rtol=1e-6, atol=1e-6)


def _env_model() -> SLIPPER:
    import gymnasium as gym

    import slip_envs  # noqa: F401  (registers the ids)

    return gym.make("slip_envs/SLIPPER-v0").unwrapped.model


# --- the descriptions ------------------------------------------------------------------------
def _cases():
    yield "apex P law", _env_model(), np.array([0.56, 6.9, 0.02, 0.1]), \
        np.array([1.15, -0.17])
    yield "apex passive", SLIPPER(SLIPPERParams()), np.array([0.55, 6.93, 0.01, 0.3]), \
        np.array([1.16])
    yield "touchdown hip", FULL, *FULL_START
    yield "touchdown com held", SLIPPERTouchdown(P_SOURCE, speed=1.0, velocity="com"), \
        np.array([0.15, 0.05, -0.1]), np.array([SOURCE_BETA, -0.02])


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[0])
def test_chained_phase_flows_are_the_models_stride(case):
    """The phases run for the guessed durations and joined by their transitions give the
    model's own next section state; each guard is zero at its phase's end."""
    _, model, x, u = case
    assert isinstance(model, HasHybridPhases)
    cyc = model.hybrid_phases()
    s = evaluate(cyc.start, x, u)
    for ph, (s_guess, T) in zip(cyc.phases, cyc.guess(x, u)):
        np.testing.assert_allclose(s, s_guess, rtol=1e-11, atol=1e-12)
        fl = ph.flow(s, T, u)
        assert fl.ok
        assert abs(float(evaluate(ph.guard, fl.state, u))) / ph.guard_unit < 1e-10
        s = evaluate(ph.transition, fl.state, u)
    np.testing.assert_allclose(s, model.stride(x, u).state, rtol=1e-10, atol=1e-11)


def _sympy_accelerations(p, s, tau):
    M, f, _ = R.lambdified()
    A = np.array(M(*s, tau, *R.pvec(p)), dtype=float)
    b = np.array(f(*s, tau, *R.pvec(p)), dtype=float).ravel()
    return np.linalg.solve(A, b)


def _random_stance_states(rng, n):
    for _ in range(n):
        yield np.array([rng.uniform(0.7, 1.0), rng.uniform(0.9, 2.2), rng.uniform(-1.0, 1.0),
                        rng.uniform(-1.0, 1.0), rng.uniform(-2.0, 0.0), rng.uniform(-2.0, 2.0)])


def test_symbolic_stance_field_is_the_lagrangian():
    """The field written for collocation (Cramer's rule on the mass matrix) against the
    sympy Lagrange equations of the reference, at random states and actions."""
    rng = np.random.default_rng(3)
    stance = FULL.hybrid_phases().phases[0]
    for s in _random_stance_states(rng, 20):
        u = np.array([1.1, rng.uniform(-1.0, 1.0)])
        tau = P_SOURCE.hip_gain * (u[1] - s[5])
        f = evaluate(stance.field, s, u)
        np.testing.assert_allclose(f[:3], s[3:], rtol=0, atol=0)
        np.testing.assert_allclose(f[3:], _sympy_accelerations(P_SOURCE, s, tau), rtol=1e-12,
                                   atol=1e-12)


def _scipy_flow(p, s0, tau, u):
    def rhs(t, y):
        torque = p.hip_gain * (u[1] - y[5])
        return [y[3], y[4], y[5], *_sympy_accelerations(p, y, torque)]

    units = np.array([p.l0, 1.0, 1.0, math.sqrt(p.g * p.l0), math.sqrt(p.g / p.l0),
                      math.sqrt(p.g / p.l0)])
    return solve_ivp(rhs, (0.0, tau), s0, method="DOP853", rtol=1e-12,
                     atol=1e-12 * units).y[:, -1]


def test_stance_flow_and_its_derivatives_against_scipy():
    """The compiled stance segment against DOP853 at 1e-12 on the sympy equations; its
    state-transition matrix and action derivative against central differences of the
    reference; its time derivative is the field at the end."""
    rng = np.random.default_rng(11)
    stance = FULL.hybrid_phases().phases[0]
    units = np.asarray(stance.units)
    for s0 in _random_stance_states(rng, 2):
        u = np.array([1.1, rng.uniform(-0.5, 0.5)])
        tau = rng.uniform(0.05, 0.4)
        fl = stance.flow(s0, tau, u)
        assert fl.ok
        ref = _scipy_flow(P_SOURCE, s0, tau, u)
        assert np.max(np.abs(fl.state - ref) / units) <= 1e-10
        np.testing.assert_allclose(fl.d_time, evaluate(stance.field, fl.state, u), atol=1e-12)
        h = 1e-5
        fd = np.column_stack([(_scipy_flow(P_SOURCE, s0 + h * units[i] * e, tau, u)
                               - _scipy_flow(P_SOURCE, s0 - h * units[i] * e, tau, u))
                              / (2 * h * units[i]) for i, e in enumerate(np.eye(6))])
        assert np.max(np.abs(fl.d_state - fd) * units[None, :] / units[:, None]) <= 1e-6
        du = (_scipy_flow(P_SOURCE, s0, tau, u + [0, h]) - _scipy_flow(P_SOURCE, s0, tau,
                                                                       u - [0, h])) / (2 * h)
        assert np.max(np.abs(fl.d_action[:, 1] - du) / units) <= 1e-6
    assert not stance.flow(np.array([np.nan, 1.0, 0.0, 0.0, 0.0, 0.0]), 0.1, u).ok


def test_the_touchdown_description_is_for_flat_ground_only():
    with pytest.raises(ValueError, match="flat ground only"):
        FULL.hybrid_phases(ground=0.1)
    assert SLIPPER(SLIPPERParams()).hybrid_phases(ground=0.1).ground == 0.1


# --- agreement with single shooting ------------------------------------------------------------
def _full_gait(method):
    x, u = FULL_START
    return find_fixed_point(FULL, x, u, tol=TOL, method=method, **FREE_PHI_DOT_DES)


def _touchdown_reference(model, fp):
    full = np.concatenate([[model.speed], fp.state]) if model.speed is not None else fp.state
    ref = R.reference_touchdown_stride(model.params, full, fp.action, velocity=model.velocity)
    assert ref["failure"] is None
    return R.rel_error(model.params, ref["state"], full, "touchdown")


@pytest.fixture(scope="module")
def full_single():
    fp = _full_gait("single_shooting")
    assert fp.converged and not fp.stable
    assert fp.max_abs == pytest.approx(1.0922, abs=1e-3)
    return fp


def test_unstable_full_section_gait_by_multiple_shooting(full_single):
    ms = _full_gait("multiple_shooting")
    _agree(full_single, ms, "multiple_shooting")
    assert ms.state[0] == 1.0  # the held coordinate
    assert _touchdown_reference(FULL, ms) <= REF_TOL
    stance, flight = ms.solver_info["durations"]
    assert stance == pytest.approx(ms.stride["t_stance"], rel=1e-9)
    assert flight == pytest.approx(ms.stride["t_flight"], rel=1e-9)


def test_stable_reduced_section_gait_by_multiple_shooting(full_single):
    """At the full gait's phi_dot_des the reduced section (speed reset to 1) has the same
    point as a stable fixed point; from a start 0.01 rad away in every angle."""
    u = full_single.action
    x0 = full_single.state[1:] + np.array([0.01, 0.01, 0.01])
    ss = find_fixed_point(RED, x0, u, tol=TOL)
    ms = find_fixed_point(RED, x0, u, tol=TOL, method="multiple_shooting")
    _agree(ss, ms, "multiple_shooting")
    assert ms.stable and ms.max_abs == pytest.approx(0.6819, abs=1e-3)
    assert _scaled(ms.state, full_single.state[1:]) <= AGREE
    assert _touchdown_reference(RED, ms) <= REF_TOL


def test_unstable_apex_gaits_by_multiple_shooting():
    """SLIPPER-v0's gait (beta and phi_dot_des solved at its apex height), and the
    passive runner's on its energy level (beta and the pendulum solved), each from a
    start off the gait; the event-exact reference returns each gait."""
    env = _env_model()
    x_env, u_env = env.nominal_state()
    passive = SLIPPER(SLIPPERParams())
    x_p, u_p = passive.nominal_state()
    runs = [(env, x_env + [0.0, 0.0, 0.02, 0.05], u_env + [0.005, 0.02],
             dict(free_action=["phi_dot_des"], fixed=["y_c"])),
            (passive, x_p + [0.0, 0.0, 0.01, 0.05], u_p + 0.003,
             dict(energy=passive.energy(x_p), free_action=True, fixed=["y_c"]))]
    for model, x0, u0, kw in runs:
        ss = find_fixed_point(model, x0, u0, tol=TOL, **kw)
        ms = find_fixed_point(model, x0, u0, tol=TOL, method="multiple_shooting", **kw)
        _agree(ss, ms, "multiple_shooting")
        assert not ms.stable and ms.max_abs > 1.05
        ref = R.reference_apex_stride(model.params, ms.state, ms.action)
        assert ref["failure"] is None
        assert R.rel_error(model.params, ref["state"], ms.state) <= REF_TOL


# --- collocation ---------------------------------------------------------------------------------
def test_collocation_agrees_on_the_stable_and_unstable_gaits(full_single):
    pytest.importorskip("casadi")
    co = _full_gait("collocation")
    _agree(full_single, co, "collocation")
    assert co.solver_info["collocation_error"] < 1e-5  # the raw fourth-order solution
    u = full_single.action
    x0 = full_single.state[1:] + 0.01
    ss = find_fixed_point(RED, x0, u, tol=TOL)
    co = find_fixed_point(RED, x0, u, tol=TOL, method="collocation")
    _agree(ss, co, "collocation")
    assert co.stable
    env = _env_model()
    x_env, u_env = env.nominal_state()
    kw = dict(free_action=["phi_dot_des"], fixed=["y_c"])
    x0, u0 = x_env + [0.0, 0.0, 0.02, 0.05], u_env + [0.005, 0.02]
    _agree(find_fixed_point(env, x0, u0, tol=TOL, **kw),
           find_fixed_point(env, x0, u0, tol=TOL, method="collocation", **kw), "collocation")


def test_the_descriptions_energy_is_the_models():
    """The symbolic energy collocation imposes with energy= is the model's energy()."""
    passive = SLIPPER(SLIPPERParams())
    x_p, u_p = passive.nominal_state()
    x = x_p + [0.01, 0.1, 0.2, 0.3]
    assert float(evaluate(passive.hybrid_phases().energy, x, u_p)) == \
        pytest.approx(passive.energy(x), rel=1e-14)
    for velocity in ("hip", "com"):
        model = SLIPPERTouchdown(P_SOURCE, speed=None, velocity=velocity)
        x_full = np.array([1.0, 0.2, 0.3, -0.4])
        assert float(evaluate(model.hybrid_phases().energy, x_full, FULL_START[1])) == \
            pytest.approx(model.energy(x_full), rel=1e-14)


def test_collocation_on_an_energy_level():
    """The passive apex gait with energy=."""
    pytest.importorskip("casadi")
    passive = SLIPPER(SLIPPERParams())
    x_p, u_p = passive.nominal_state()
    kw = dict(energy=passive.energy(x_p), free_action=True, fixed=["y_c"])
    x0, u0 = x_p + [0.0, 0.0, 0.01, 0.05], u_p + 0.003
    _agree(find_fixed_point(passive, x0, u0, tol=TOL, **kw),
           find_fixed_point(passive, x0, u0, tol=TOL, method="collocation", **kw),
           "collocation")
