"""Return-map Jacobians: central differences vs closed forms; closed loop; notes §6.1 fit."""
from __future__ import annotations

import numpy as np
import pytest

from slip_envs.agents.policy import FunctionPolicy, LinearPolicy
from slip_envs.analysis.linearize import (
    action_jacobian,
    estimate_linear_map,
    fd_jacobian,
    return_map_jacobian,
)
from slip_envs.models.base import Stride, failed


class Henon:
    """Toy model: the Hénon map P(x, y; a) = (1 - a x^2 + y, b x); fails for |x| > 10."""

    state_names = ("x", "y")
    action_names = ("a",)
    conserves_energy = False

    def __init__(self, b: float = 0.3):
        self.params = {"b": b}
        self.b = b

    def stride(self, state, action, *, ground=0.0, record=False):
        x, y = state
        a = action[0]
        if abs(x) > 10:
            return failed(2, "fell")
        return Stride(np.array([1 - a * x * x + y + ground, self.b * x]), None, 0.1, 0.2)

    def energy(self, state):
        return None

    def exact(self, state, a):
        x = state[0]
        return np.array([[-2 * a * x, 1.0], [self.b, 0.0]]), np.array([[-x * x], [0.0]])


def test_fd_jacobian_matches_henon_closed_form():
    m = Henon()
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform(-2, 2, 2)
        a = rng.uniform(0.5, 1.5)
        Jx, Ju = m.exact(x, a)
        np.testing.assert_allclose(return_map_jacobian(m, x, [a], method="fd"), Jx, atol=1e-8)
        np.testing.assert_allclose(action_jacobian(m, x, [a]), Ju, atol=1e-8)
    # "auto" falls back to differences for a model with no exact linearization
    np.testing.assert_allclose(return_map_jacobian(m, x, [a]), Jx, atol=1e-8)
    with pytest.raises(ValueError, match="no exact linearization"):
        return_map_jacobian(m, x, [a], method="exact")


class LinearizedHenon(Henon):
    """The same map with the exact-linearization ability (models/base.py protocol),
    under a class name no registry could know."""

    def linearize(self, state, action, ground=0.0):
        s = self.stride(np.asarray(state), np.asarray(action), ground=ground)
        if s.failure is not None:
            raise ValueError(f"failed stride: {s.failure}")
        Jx, Ju = self.exact(np.asarray(state), action[0])
        return s.state, Jx, Ju


def test_exact_linearization_is_found_by_its_ability():
    from slip_envs.analysis.linearize import has_exact_linearization, linearize

    m = LinearizedHenon()
    x, a = np.array([0.4, -0.2]), 1.2
    assert has_exact_linearization(m) and not has_exact_linearization(Henon())
    Jx, Ju = m.exact(x, a)
    P, Jx2, Ju2 = linearize(m, x, [a], method="exact")
    np.testing.assert_array_equal(Jx2, Jx)
    np.testing.assert_array_equal(Ju2, Ju)
    np.testing.assert_array_equal(return_map_jacobian(m, x, [a]), Jx)  # "auto": exact
    np.testing.assert_array_equal(action_jacobian(m, x, [a], method="exact"), Ju)
    # where the stride fails the Jacobians are NaN, as the differences give
    P, Jx3, Ju3 = linearize(m, np.array([20.0, 0.0]), [a], method="exact")
    assert np.isnan(P).all() and np.isnan(Jx3).all() and np.isnan(Ju3).all()


def test_closed_loop_jacobian_with_and_without_policy_jacobian():
    m = Henon()
    x = np.array([0.4, -0.2])
    a0 = 1.1
    K = np.array([[0.7, -0.3]])
    lin = LinearPolicy(x, [a0], K)
    Jx, Ju = m.exact(x, a0)
    expected = Jx + Ju @ K
    np.testing.assert_allclose(return_map_jacobian(m, x, policy=lin), expected, atol=1e-8)
    # a plain callable: dpi/dx by central differences of the policy
    plain = lambda s: np.array([a0 + K[0] @ (np.asarray(s) - x) + 0.5 * (s[0] - x[0]) ** 2])
    np.testing.assert_allclose(return_map_jacobian(m, x, policy=plain), expected, atol=1e-7)
    # a policy with a nonlinear known Jacobian
    fp = FunctionPolicy(lambda s: np.array([a0 + np.sin(s[0])]),
                        jacobian=lambda s: np.array([[np.cos(s[0]), 0.0]]))
    u = a0 + np.sin(x[0])
    Jx2, Ju2 = m.exact(x, u)
    np.testing.assert_allclose(return_map_jacobian(m, x, policy=fp),
                               Jx2 + Ju2 @ np.array([[np.cos(x[0]), 0.0]]), atol=1e-8)


def test_one_sided_difference_where_a_side_fails():
    m = Henon()
    x = np.array([10.0 - 1e-6, 0.1])  # x + h fails, x - h succeeds
    J = return_map_jacobian(m, x, [1.0], step=1e-4, method="fd")
    Jx, _ = m.exact(x, 1.0)
    np.testing.assert_allclose(J[:, 1], Jx[:, 1], atol=1e-8)
    assert J[0, 0] == pytest.approx(Jx[0, 0], rel=1e-4)


def test_bad_arguments():
    m = Henon()
    with pytest.raises(ValueError, match="method"):
        return_map_jacobian(m, [0.1, 0.1], [1.0], method="magic")
    with pytest.raises(ValueError, match="step"):
        return_map_jacobian(m, [0.1, 0.1], [1.0], step=-1.0)
    with pytest.raises(ValueError, match="action or a policy"):
        return_map_jacobian(m, [0.1, 0.1])


def test_fd_jacobian_of_smooth_function_is_accurate():
    f = lambda z: np.array([np.exp(z[0]) * np.sin(z[1]), z[0] ** 3 * z[1]])
    z = np.array([0.3, 2.0])
    J = np.array([[np.exp(z[0]) * np.sin(z[1]), np.exp(z[0]) * np.cos(z[1])],
                  [3 * z[0] ** 2 * z[1], z[0] ** 3]])
    np.testing.assert_allclose(fd_jacobian(f, z), J, atol=1e-9)


def test_estimate_linear_map_recovers_jacobian_near_fixed_point():
    # Hénon fixed point for a=0.2 (stable: multipliers inside the unit circle)
    m = Henon()
    a = 0.2
    b = m.b
    xs = (-(1 - b) + np.sqrt((1 - b) ** 2 + 4 * a)) / (2 * a)
    xstar = np.array([xs, b * xs])
    Jx, _ = m.exact(xstar, a)
    assert np.max(np.abs(np.linalg.eigvals(Jx))) < 1
    rng = np.random.default_rng(1)
    runs = []
    for _ in range(6):  # perturbed rollouts near x*
        x = xstar + 1e-4 * rng.standard_normal(2)
        seq = [x]
        for _ in range(8):
            x = m.stride(x, [a]).state
            seq.append(x)
        runs.append(np.array(seq))
    est = estimate_linear_map(runs)
    np.testing.assert_allclose(est.A, Jx, atol=1e-3)
    np.testing.assert_allclose(est.fixed_point, xstar, atol=1e-7)
    assert est.n_pairs == 48 and est.rank == 3
    # with the fixed point given, the fit is on deviations only
    est2 = estimate_linear_map(runs, fixed_point=xstar)
    np.testing.assert_allclose(est2.A, Jx, atol=1e-3)
    # explicit pairs, a linear map: exact recovery
    A = np.array([[0.5, 0.2], [-0.1, 0.8]])
    X0 = rng.standard_normal((10, 2))
    est3 = estimate_linear_map(X0, X0 @ A.T, fixed_point=[0.0, 0.0])
    np.testing.assert_allclose(est3.A, A, atol=1e-12)
    with pytest.raises(ValueError, match="at least"):
        estimate_linear_map(X0[:2])


# --- SLIP: exact linearization (variational equations + event-time corrections) ---------
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown  # noqa: E402

from slip_envs.models._slip_variational import saltation_matrix, stance_vector_field  # noqa: E402
from slip_envs.analysis.linearize import has_exact_linearization, linearize  # noqa: E402

SLIP_CASES = [  # (y, vx), beta [deg], ground [m]
    ((1.0, 5.0), 68.0, 0.0),
    ((0.96, 5.1), 66.0, 0.02),
    ((1.3, 3.0), 75.0, -0.05),
    ((1.1, 6.0), 60.0, 0.0),
    ((1.2, 3.5), 72.0, 0.05),
]


@pytest.mark.parametrize("state, beta_deg, ground", SLIP_CASES)
def test_slip_exact_jacobian_matches_central_differences(state, beta_deg, ground):
    m = SLIP(SLIPParams())
    x = np.array(state)
    u = np.array([np.deg2rad(beta_deg)])
    assert has_exact_linearization(m)
    P, Jx, Ju = linearize(m, x, u, ground=ground, method="exact")
    P2, Jx2, Ju2 = linearize(m, x, u, ground=ground, method="fd")
    assert m.stride(x, u, ground=ground).failure is None
    np.testing.assert_allclose(P, P2, atol=1e-11)  # the two integrators agree
    np.testing.assert_allclose(Jx, Jx2, atol=1e-6, rtol=0)
    np.testing.assert_allclose(Ju, Ju2, atol=1e-6, rtol=0)
    # default "auto" picks the exact one
    np.testing.assert_array_equal(return_map_jacobian(m, x, u, ground=ground), Jx)


@pytest.mark.parametrize("delta", [0.1, 0.2, 0.3])
def test_slip_touchdown_exact_jacobian_matches_central_differences(delta):
    m = SLIPTouchdown(SLIPParams(), speed=5.0)
    x = np.array([delta])
    u = np.array([np.deg2rad(68.0)])
    _, Jx, Ju = linearize(m, x, u, method="exact")
    Jx2 = return_map_jacobian(m, x, u, method="fd")
    # the map curves strongly in beta: a smaller step keeps the h^2 error below 1e-8
    Ju2 = action_jacobian(m, x, u, step=1e-6, method="fd")
    np.testing.assert_allclose(Jx, Jx2, atol=1e-6, rtol=0)
    np.testing.assert_allclose(Ju, Ju2, atol=1e-6, rtol=0)


def test_slip_closed_loop_exact_matches_fd():
    m = SLIP(SLIPParams())
    x = np.array([1.0, 5.0])
    pol = LinearPolicy(x, [np.deg2rad(68)], [[0.3, -0.05]])
    np.testing.assert_allclose(return_map_jacobian(m, x, policy=pol, method="exact"),
                               return_map_jacobian(m, x, policy=pol, method="fd"), atol=1e-6)


def test_slip_saltation_matrices_are_identity():
    # the leg force vanishes at r = l0, so flight and stance fields agree at both events
    p = SLIPParams()
    w2 = p.k / p.m
    beta = np.deg2rad(68)
    s = np.array([-p.l0 * np.cos(beta), p.l0 * np.sin(beta), 5.0, -1.2])
    f_stance = stance_vector_field(s, w2, p.l0, p.g)
    f_flight = np.array([s[2], s[3], 0.0, -p.g])
    normal = np.array([s[0], s[1], 0.0, 0.0]) / p.l0  # grad of r - l0
    np.testing.assert_allclose(saltation_matrix(f_flight, f_stance, normal), np.eye(4),
                               atol=1e-12)


def test_slip_exact_energy_left_eigenvector():
    # energy conservation: grad E^T J = grad E^T at any apex state
    m = SLIP(SLIPParams())
    p = m.params
    for x, b in [((1.0, 5.0), 68), ((1.2, 4.0), 72)]:
        J = return_map_jacobian(m, x, [np.deg2rad(b)], method="exact")
        P = m.stride(np.array(x), np.array([np.deg2rad(b)])).state
        g_in = np.array([p.m * p.g, p.m * x[1]])
        g_out = np.array([p.m * p.g, p.m * P[1]])
        np.testing.assert_allclose(g_out @ J, g_in, rtol=1e-9)


def test_estimate_linear_map_recovers_slip_jacobian_from_rollouts():
    from slip_envs.analysis.fixed_points import find_fixed_point

    m = SLIP(SLIPParams())
    beta = np.array([np.deg2rad(68.0)])
    fp = find_fixed_point(m, [1.0, 5.0], beta, energy=m.energy([1.0, 5.0]))
    J = return_map_jacobian(m, fp.state, beta, method="exact")
    rng = np.random.default_rng(5)
    runs = []
    for _ in range(6):
        x = fp.state + 1e-5 * rng.standard_normal(2)
        seq = [x]
        for _ in range(5):
            x = m.stride(x, beta).state
            seq.append(x)
        runs.append(np.array(seq))
    est = estimate_linear_map(runs, fixed_point=fp.state)
    np.testing.assert_allclose(est.A, J, atol=1e-3)
    lam = np.sort(np.linalg.eigvals(est.A).real)
    assert lam == pytest.approx(np.sort([fp.nontrivial[0].real, 1.0]), abs=1e-3)
