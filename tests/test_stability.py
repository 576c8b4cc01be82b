"""Multipliers and Jury's test (notes §2.2.3) against eigenvalues and closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from slip_envs.analysis.stability import (
    characteristic_polynomial,
    classify_multipliers,
    floquet_multipliers,
    jury_conditions,
    jury_stable,
    restrict_to_invariants,
    spectral_radius,
)

#: matrices whose spectral radius is this close to 1 are too close to call in float64
BOUNDARY_GAP = 1e-9


def test_jury_agrees_with_eigenvalues_on_random_matrices():
    rng = np.random.default_rng(20240601)
    n_checked = 0
    n_stable = 0
    for trial in range(10_000):
        n = int(rng.integers(2, 5))
        scale = rng.uniform(0.2, 1.8)
        A = rng.standard_normal((n, n)) * scale / np.sqrt(n)
        rho = np.max(np.abs(np.linalg.eigvals(A)))
        if abs(rho - 1.0) < BOUNDARY_GAP:
            continue
        assert jury_stable(A) == (rho < 1.0), (trial, A, rho)
        n_checked += 1
        n_stable += rho < 1.0
    # both outcomes must be well represented for the test to mean anything
    assert n_checked > 9_900
    assert 0.2 < n_stable / n_checked < 0.8


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7])
def test_jury_on_polynomials_with_known_roots(n):
    rng = np.random.default_rng(n)
    for _ in range(300):
        # conjugate pairs and real roots, moduli around 1
        roots = []
        while len(roots) < n:
            r = rng.uniform(0.1, 1.3)
            if len(roots) <= n - 2 and rng.random() < 0.5:
                phi = rng.uniform(0, np.pi)
                roots += [r * np.exp(1j * phi), r * np.exp(-1j * phi)]
            else:
                roots.append(r * rng.choice([-1.0, 1.0]))
        roots = np.array(roots)
        rho = np.max(np.abs(roots))
        if abs(rho - 1.0) < 1e-6:
            continue
        coeffs = np.real(np.poly(roots)) * rng.uniform(0.5, 3.0) * rng.choice([-1, 1])
        assert jury_stable(coeffs) == (rho < 1.0)


def test_jury_two_by_two_matches_notes_conditions():
    # notes eqs. 12-14: |det| < 1, 1 - tr + det > 0, 1 + tr + det > 0
    rng = np.random.default_rng(3)
    for _ in range(2000):
        J = rng.uniform(-1.5, 1.5, (2, 2))
        tr, det = np.trace(J), np.linalg.det(J)
        expected = abs(det) < 1 and 1 - tr + det > 0 and 1 + tr + det > 0
        assert jury_stable(J) == expected
    conds = jury_conditions([1.0, -1.8, 0.81])  # double root 0.9
    assert [c.name for c in conds] == ["|a_n| < a_0", "P(1) > 0", "(-1)^n P(-1) > 0"]
    assert all(c.holds for c in conds)


def test_jury_table_rows_for_cubic():
    # P(z) = z^3 - 1.3 z^2 - 0.08 z + 0.24; Ogata's b_k = a3 a_(k+1) - a0 a_(2-k)
    a = np.array([1.0, -1.3, -0.08, 0.24])
    conds = jury_conditions(a)
    assert len(conds) == 4
    b2 = a[3] ** 2 - a[0] ** 2
    b0 = a[3] * a[1] - a[0] * a[2]
    assert conds[3].lhs == pytest.approx(abs(b2))
    assert conds[3].rhs == pytest.approx(abs(b0))
    assert jury_stable(a) == (np.max(np.abs(np.roots(a))) < 1)


def test_characteristic_polynomial_matches_numpy():
    rng = np.random.default_rng(7)
    for n in range(1, 7):
        A = rng.standard_normal((n, n))
        np.testing.assert_allclose(characteristic_polynomial(A), np.poly(A), atol=1e-10)


def test_discrete_p_control_is_never_stable_and_deadbeat_pd_is():
    # notes eq. 11 and 19 with alpha=0.1, T=0.4
    alpha, T = 0.1, 0.4
    for K in np.linspace(0.1, 200, 50):
        M = np.array([[1 - alpha**2 * K, T], [-2 * alpha * K, 1]])
        assert not jury_stable(M)
    K = 1 / (2 * alpha * T)
    C = (2 - alpha**2 * K) / (2 * alpha)
    M = np.array([[1 - alpha**2 * K, T - alpha**2 * C], [-2 * alpha * K, 1 - 2 * alpha * C]])
    np.testing.assert_allclose(characteristic_polynomial(M), [1, 0, 0], atol=1e-12)
    assert jury_stable(M)
    assert spectral_radius(M) < 1e-6


def test_floquet_multipliers_order_and_radius():
    J = np.diag([0.5, -2.0, 1.0])
    lam = floquet_multipliers(J)
    np.testing.assert_allclose(lam, [-2.0, 1.0, 0.5])
    assert spectral_radius(J) == pytest.approx(2.0)
    assert spectral_radius(lam) == pytest.approx(2.0)
    assert lam.dtype == complex


def test_trivial_multiplier_from_invariant():
    # a map that conserves E(x) = x0 + x1^2 at x = (a, b): a linear map with left
    # eigenvector grad E = (1, 2b) and eigenvalue 1, other multiplier -0.6
    b = 0.7
    g = np.array([1.0, 2 * b])
    # J = I + v w^T with w ⟂? construct: J = V diag(1, mu) V^-1 with first row of V^-1 = g
    mu = -0.6
    Vinv = np.array([g, [0.3, -1.1]])
    V = np.linalg.inv(Vinv)
    J = V @ np.diag([1.0, mu]) @ Vinv
    np.testing.assert_allclose(g @ J, g, atol=1e-12)
    Jr, T = restrict_to_invariants(J, [g])
    assert Jr.shape == (1, 1)
    assert Jr[0, 0] == pytest.approx(mu)
    np.testing.assert_allclose(g @ T, 0.0, atol=1e-12)
    rep = classify_multipliers(J, invariants=[g])
    assert rep.trivial.sum() == 1
    assert rep.multipliers[rep.trivial][0] == pytest.approx(1.0)
    assert rep.nontrivial[0] == pytest.approx(mu)
    assert rep.stable and rep.max_abs == pytest.approx(0.6)
    # without invariants, n_trivial picks the one closest to +1
    rep2 = classify_multipliers(J, n_trivial=1)
    assert rep2.nontrivial[0] == pytest.approx(mu)
    rep3 = classify_multipliers(np.diag([1.0, 1.5]), n_trivial=1)
    assert not rep3.stable


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="square"):
        floquet_multipliers(np.ones((2, 3)))
    with pytest.raises(ValueError, match="leading coefficient"):
        jury_conditions([0.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        jury_conditions([1.0, np.nan])
    with pytest.raises(ValueError, match="n_trivial"):
        classify_multipliers(np.eye(2), n_trivial=3)
