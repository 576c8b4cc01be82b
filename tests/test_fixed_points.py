"""Single shooting: closed forms on toy maps, the scipy reference, published SLIP facts."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slip_envs.agents.policy import LinearPolicy
from slip_envs.analysis.fixed_points import find_fixed_point, find_fixed_points, locate_bifurcation
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models.base import Stride, failed

sys.path.insert(0, str(Path(__file__).parent))
from reference_slip import reference_apex_stride  # noqa: E402


class Henon:
    """P(x, y; a) = (1 - a x^2 + y, b x); fails for |x| > 10."""

    state_names = ("x", "y")
    action_names = ("a",)
    conserves_energy = False

    def __init__(self, b=0.3):
        self.params = {"b": b}
        self.b = b

    def stride(self, state, action, *, ground=0.0, record=False):
        x, y = state
        if abs(x) > 10:
            return failed(2, "fell")
        return Stride(np.array([1 - action[0] * x * x + y, self.b * x]), None, 0.1, 0.1)

    def energy(self, state):
        return None

    def fixed_points(self, a):
        b = self.b
        r = math.sqrt((1 - b) ** 2 + 4 * a)
        return [np.array([x, b * x]) for x in ((-(1 - b) - r) / (2 * a), (-(1 - b) + r) / (2 * a))]

    def jacobian(self, state, a):
        return np.array([[-2 * a * state[0], 1.0], [self.b, 0.0]])


class TwoStrides:
    """The second iterate P∘P of a model, as a model."""

    def __init__(self, model):
        self.model = model
        self.params = model.params
        self.state_names = model.state_names
        self.action_names = model.action_names
        self.conserves_energy = model.conserves_energy

    def energy(self, x):
        return self.model.energy(x)

    def stride(self, x, u, *, ground=0.0, record=False):
        s = self.model.stride(x, u)
        return s if s.failure else self.model.stride(s.state, u)


# --- toy maps with closed forms -------------------------------------------------------
def test_henon_fixed_points_and_multipliers():
    m = Henon()
    a = 0.9
    starts = np.array([[x, 0.0] for x in np.linspace(-2.5, 2.5, 11)])
    fps = find_fixed_points(m, starts, [a], jacobian="fd")
    expected = m.fixed_points(a)
    assert len(fps) == 2
    for fp, xs in zip(fps, expected):
        assert fp.converged and fp.residual <= 1e-12
        np.testing.assert_allclose(fp.state, xs, atol=1e-12)
        lam = np.sort_complex(np.linalg.eigvals(m.jacobian(xs, a)))
        np.testing.assert_allclose(np.sort_complex(fp.multipliers), lam, atol=1e-7)
        assert not fp.trivial.any()
        assert fp.stable == (np.max(np.abs(lam)) < 1)
    # the left fixed point is a saddle (unstable) for every a > 0
    assert not fps[0].stable


def test_free_action_with_held_coordinate():
    # hold x = 0.5: then y = b x and a = (1 - x + b x) / x^2
    m = Henon()
    fp = find_fixed_point(m, [0.5, 0.0], [1.0], free_action=True, fixed=("x",), jacobian="fd")
    assert fp.converged
    assert fp.state[0] == 0.5
    assert fp.action[0] == pytest.approx((1 - 0.5 + 0.3 * 0.5) / 0.25, abs=1e-12)
    assert fp.state[1] == pytest.approx(0.15, abs=1e-12)


def test_closed_loop_fixed_point_and_multipliers():
    m = Henon()
    a0 = 0.9
    xs = m.fixed_points(a0)[1]
    K = np.array([[0.4, 0.2]])
    pol = LinearPolicy(xs, [a0], K)
    fp = find_fixed_point(m, xs + 0.01, policy=pol, jacobian="fd")
    assert fp.converged
    np.testing.assert_allclose(fp.state, xs, atol=1e-12)
    Ju = np.array([[-xs[0] ** 2], [0.0]])
    lam = np.linalg.eigvals(m.jacobian(xs, a0) + Ju @ K)
    np.testing.assert_allclose(np.sort_complex(fp.multipliers), np.sort_complex(lam), atol=1e-7)


def test_failures_are_reported_not_raised():
    m = Henon()
    fp = find_fixed_point(m, [20.0, 0.0], [0.9], jacobian="fd")
    assert not fp.converged and "initial guess" in fp.failure and "fell" in fp.failure
    fp = find_fixed_point(m, [2.0, 0.0], [0.9], jacobian="fd", max_iter=1)
    assert not fp.converged and fp.residual > 1e-12 and fp.iterations == 1
    assert not fp.stable
    with pytest.raises(ValueError, match="conserves energy"):
        find_fixed_point(m, [0.1, 0.1], [0.9], energy=1.0)
    with pytest.raises(ValueError, match="unknown state coordinate"):
        find_fixed_point(m, [0.1, 0.1], [0.9], fixed=("z",))
    with pytest.raises(ValueError, match="shape"):
        find_fixed_point(m, [0.1, 0.1, 0.1], [0.9])


# --- SLIP ----------------------------------------------------------------------------
P_SLIP = SLIPParams(m=80.0, k=20_000.0, l0=1.0, g=9.81)
SLIP_MODEL = SLIP(P_SLIP)
E_SLIP = SLIP_MODEL.energy([1.0, 5.0])  # a 1 m apex at 5 m/s (Seyfarth et al. 2002)
BETA_68 = np.deg2rad(68.0)


def _all_fixed_points(beta, n=40):
    """Every SLIP fixed point on the energy level, from a grid over the admissible apex heights."""
    y_lo = P_SLIP.l0 * math.sin(beta) + 1e-6
    y_hi = E_SLIP / (P_SLIP.m * P_SLIP.g) - 1e-3
    starts = np.column_stack([np.linspace(y_lo, y_hi, n), np.full(n, 5.0)])
    return find_fixed_points(SLIP_MODEL, starts, [beta], energy=E_SLIP)


@pytest.fixture(scope="module")
def edges():
    fold = locate_bifurcation(SLIP_MODEL, [1.05, 5.0], [np.deg2rad(66.8)], kind="fold",
                              energy=E_SLIP)
    flip = locate_bifurcation(SLIP_MODEL, [0.94, 5.1], [np.deg2rad(68.5)], kind="flip",
                              energy=E_SLIP)
    assert fold.converged and flip.converged
    return fold, flip


def test_energy_fixed_point_reproduces_under_scipy_reference():
    fp = find_fixed_point(SLIP_MODEL, [1.0, 5.0], [BETA_68], energy=E_SLIP)
    assert fp.converged and fp.residual <= 1e-12
    assert fp.energy == pytest.approx(E_SLIP, rel=1e-14)
    ref, _, _ = reference_apex_stride(fp.state, BETA_68, m=P_SLIP.m, k=P_SLIP.k,
                                      l0=P_SLIP.l0, g=P_SLIP.g)
    np.testing.assert_allclose(ref, fp.state, atol=1e-9, rtol=0)
    # the energy direction is labelled trivial, with multiplier 1
    assert fp.trivial.sum() == 1
    assert fp.multipliers[fp.trivial][0] == pytest.approx(1.0, abs=1e-8)
    assert fp.nontrivial.shape == (1,)


def test_exact_and_fd_newton_agree():
    a = find_fixed_point(SLIP_MODEL, [1.0, 5.0], [BETA_68], energy=E_SLIP, jacobian="exact")
    b = find_fixed_point(SLIP_MODEL, [1.0, 5.0], [BETA_68], energy=E_SLIP, jacobian="fd")
    np.testing.assert_allclose(a.state, b.state, atol=1e-11)
    np.testing.assert_allclose(a.nontrivial, b.nontrivial, atol=1e-6)


def test_free_beta_at_given_apex_height():
    fp = find_fixed_point(SLIP_MODEL, [1.0, 5.0], [BETA_68], energy=E_SLIP, free_action=True,
                          fixed=("y",))
    assert fp.converged and fp.state[0] == 1.0
    # the beta found gives a periodic gait from that state (independent scipy check)
    ref, _, _ = reference_apex_stride(fp.state, fp.action[0])
    np.testing.assert_allclose(ref, fp.state, atol=1e-9)


def test_multipliers_are_section_independent():
    for beta_deg in (67.0, 68.0, 68.5):
        beta = np.deg2rad(beta_deg)
        for fp in _all_fixed_points(beta, n=20):
            y, vx = fp.state
            drop = y - P_SLIP.l0 * math.sin(beta)
            vy = math.sqrt(2 * P_SLIP.g * drop)
            td = SLIPTouchdown(P_SLIP, speed=math.hypot(vx, vy))
            fpt = find_fixed_point(td, [math.atan2(vy, vx) + 0.01], [beta])
            assert fpt.converged
            assert fpt.state[0] == pytest.approx(math.atan2(vy, vx), abs=1e-9)
            assert not fpt.trivial.any()
            assert fpt.multipliers[0] == pytest.approx(fp.nontrivial[0], abs=1e-6)


def test_published_facts_beta_68_stable_narrow_band(edges):
    fold, flip = edges
    fps = _all_fixed_points(BETA_68)
    assert len(fps) == 2  # stable and unstable branches
    assert sum(fp.stable for fp in fps) == 1
    stable = next(fp for fp in fps if fp.stable)
    assert stable.stride["duty_factor"] > 0.3  # a running gait with flight
    # a band only a few degrees wide, containing 68 deg
    lo, hi = np.rad2deg(fold.value), np.rad2deg(flip.value)
    assert lo < 68.0 < hi
    assert 1.0 < hi - lo < 5.0
    # below the band: no periodic gait at all; above: every periodic gait unstable
    for b in (60.0, 64.0, lo - 0.05):
        assert _all_fixed_points(np.deg2rad(b)) == []
    for b in (hi + 0.05, 69.5, 70.0):
        fps = _all_fixed_points(np.deg2rad(b))
        assert fps and not any(fp.stable for fp in fps)
    for b in (lo + 0.05, 67.0, hi - 0.05):
        assert any(fp.stable for fp in _all_fixed_points(np.deg2rad(b)))


def test_lower_edge_is_a_saddle_node(edges):
    fold, _ = edges
    assert fold.fixed_point.converged
    assert fold.fixed_point.nontrivial[0] == pytest.approx(1.0, abs=1e-6)
    gaps = []
    for d in (0.2, 0.05, 0.0125):
        fps = _all_fixed_points(fold.value + np.deg2rad(d))
        near = sorted((fp for fp in fps if abs(fp.state[0] - fold.fixed_point.state[0]) < 0.1),
                      key=lambda p: p.nontrivial[0].real)
        assert len(near) == 2  # two branches ...
        lam = [p.nontrivial[0].real for p in near]
        assert lam[0] < 1.0 < lam[1]  # ... on either side of +1
        gaps.append(abs(near[0].state[0] - near[1].state[0]))
    # ... that merge: separation ~ sqrt(beta - beta_fold), halving per 4x closer
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[1] / gaps[2] == pytest.approx(2.0, rel=0.1)


def test_upper_edge_is_a_period_doubling(edges):
    _, flip = edges
    xs = flip.fixed_point
    assert xs.converged
    assert xs.nontrivial[0] == pytest.approx(-1.0, abs=1e-6)
    # the multiplier crosses -1 through the edge
    lam = []
    for d in (-0.05, 0.05):
        fp = find_fixed_point(SLIP_MODEL, xs.state, [flip.value + np.deg2rad(d)], energy=E_SLIP)
        lam.append(fp.nontrivial[0].real)
    assert -1.0 < lam[0] < 0 and lam[1] < -1.0
    # a period-2 orbit branches off the period-1 orbit there (here on the stable side:
    # subcritical), shrinking onto it at the edge
    two = TwoStrides(SLIP_MODEL)
    amps = []
    for d in (-0.1, -0.025):
        beta = flip.value + np.deg2rad(d)
        p1 = find_fixed_point(SLIP_MODEL, xs.state, [beta], energy=E_SLIP)
        starts = np.column_stack([np.linspace(xs.state[0] - 0.03, xs.state[0] + 0.03, 41),
                                  np.full(41, 5.0)])
        orbit = [fp for fp in find_fixed_points(two, starts, [beta], energy=E_SLIP, jacobian="fd")
                 if abs(fp.state[0] - p1.state[0]) > 1e-5]
        assert len(orbit) == 2
        a, b = orbit
        # the two points are images of each other under one stride
        np.testing.assert_allclose(SLIP_MODEL.stride(a.state, [beta]).state, b.state, atol=1e-9)
        amps.append(abs(a.state[0] - b.state[0]))
    assert amps[1] < 0.6 * amps[0]


# --- energy abilities: protocol, not attribute probes -----------------------------------------
def test_energy_projection_fallback_matches_the_closed_form():
    from slip_envs.analysis.fixed_points import energy_gradient, project_to_energy

    model = SLIP(P_SLIP)
    for y, vx in ((1.0, 5.0), (0.9, 5.3), (1.2, 4.0), (0.95, 5.2)):
        x = project_to_energy(model, np.array([y, vx]), E_SLIP, 1)
        np.testing.assert_allclose(x, model.state_from_energy(y, E_SLIP), rtol=1e-14)
        g = energy_gradient(model, np.array([y, vx]))
        np.testing.assert_allclose(g, [P_SLIP.m * P_SLIP.g, P_SLIP.m * vx], rtol=1e-8)
    too_high = E_SLIP / (P_SLIP.m * P_SLIP.g) + 0.1
    assert np.isnan(project_to_energy(model, np.array([too_high, 5.0]), E_SLIP, 1)).all()


def test_energy_abilities_are_used_when_the_model_has_them():
    from slip_envs.analysis.fixed_points import energy_gradient, has_ability, project_to_energy
    from slip_envs.models.base import HasEnergyGradient, HasWithEnergy

    calls = []

    class WithAbilities(SLIP):
        def energy_gradient(self, state):
            calls.append("gradient")
            return np.array([self.params.m * self.params.g, self.params.m * state[1]])

        def with_energy(self, state, energy, index):
            calls.append("with_energy")
            assert index == 1
            return SLIP.with_energy(self, state, energy, index)

    m = WithAbilities(P_SLIP)
    assert has_ability(m, HasEnergyGradient) and has_ability(m, HasWithEnergy)
    x = project_to_energy(m, np.array([1.0, 4.0]), E_SLIP, 1)
    np.testing.assert_allclose(x, [1.0, 5.0], rtol=1e-14)
    energy_gradient(m, x)
    assert calls == ["with_energy", "gradient"]
    fp = find_fixed_point(m, [0.94, 5.1], [BETA_68], energy=E_SLIP)
    ref = find_fixed_point(SLIP(P_SLIP), [0.94, 5.1], [BETA_68], energy=E_SLIP)
    np.testing.assert_allclose(fp.state, ref.state, atol=1e-10)
