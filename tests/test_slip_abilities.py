"""The optional abilities of the SLIP models (models/base.py protocols): energy gradient,
with_energy, the nominal (reference) gait and the exact linearization."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models.base import (
    HasEnergyGradient,
    HasExactLinearization,
    HasNominalState,
    HasStrideBatch,
    HasWithEnergy,
)

DEG = math.pi / 180.0


def test_abilities_are_declared_by_protocol():
    apex, td = SLIP(), SLIPTouchdown()
    for ability in (HasEnergyGradient, HasWithEnergy, HasExactLinearization, HasNominalState,
                    HasStrideBatch):
        assert isinstance(apex, ability)
    for ability in (HasExactLinearization, HasNominalState, HasStrideBatch):
        assert isinstance(td, ability)
    # the touchdown section fixes the speed: its energy is no function of the state
    assert not isinstance(td, HasWithEnergy) and not isinstance(td, HasEnergyGradient)


def test_energy_gradient_is_the_derivative_of_the_energy():
    model = SLIP(SLIPParams(m=70.0))
    x = np.array([1.05, 4.3])
    h = 1e-6
    fd = [(model.energy(x + e) - model.energy(x - e)) / (2 * h) for e in np.eye(2) * h]
    np.testing.assert_allclose(model.energy_gradient(x), fd, rtol=1e-8)


def test_with_energy_sets_the_energy():
    model = SLIP()
    x = np.array([1.0, 5.0])
    target = model.energy(x) * 1.1
    for index in (0, 1):
        y = model.with_energy(x, target, index)
        assert model.energy(y) == pytest.approx(target, rel=1e-14)
        assert y[1 - index] == x[1 - index]
    assert model.with_energy([1.0, -5.0], target, 1)[1] < 0.0  # keeps the direction
    with pytest.raises(ValueError, match="below"):
        model.with_energy(x, 0.5 * model.params.m * model.params.g, 1)
    with pytest.raises(ValueError, match="index"):
        model.with_energy(x, target, 2)
    np.testing.assert_array_equal(model.state_from_energy(1.0, target),
                                  model.with_energy(x, target, 1))


def test_nominal_state_is_the_68_degree_periodic_gait():
    model = SLIP()
    state, action = model.nominal_state()
    assert action[0] == pytest.approx(68 * DEG, abs=1e-15)
    # the energy of an apex at 1 m and 5 m/s (the default runner), documented
    assert model.energy(state) == pytest.approx(model.energy([1.0, 5.0]), rel=1e-12)
    # a periodic gait: independently found by the analysis package's solver
    fp = find_fixed_point(model, [1.0, 5.0], action, energy=model.energy([1.0, 5.0]))
    assert fp.converged
    np.testing.assert_allclose(state, fp.state, rtol=1e-8)
    np.testing.assert_allclose(model.stride(state, action).state, state, rtol=1e-10)


def test_nominal_touchdown_state_is_the_same_gait_on_the_touchdown_section():
    apex, action = SLIP().nominal_state()
    p = SLIP().params
    vy = math.sqrt(2 * p.g * (apex[0] - p.l0 * math.sin(action[0])))
    model = SLIPTouchdown(p, speed=math.hypot(apex[1], vy))
    delta, td_action = model.nominal_state()
    assert td_action[0] == action[0]
    assert delta[0] == pytest.approx(math.atan2(vy, apex[1]), rel=1e-8)
    assert model.stride(delta, td_action).state[0] == pytest.approx(delta[0], rel=1e-10)


def test_the_multipliers_agree_on_both_sections():
    """docs/models.md: Floquet multipliers do not depend on the section."""
    apex_model = SLIP()
    apex, action = apex_model.nominal_state()
    _, Jx, _ = apex_model.linearize(apex, action)
    lam = sorted(np.linalg.eigvals(Jx).real)  # the trivial 1 (energy) and the other
    p = apex_model.params
    vy = math.sqrt(2 * p.g * (apex[0] - p.l0 * math.sin(action[0])))
    td = SLIPTouchdown(p, speed=math.hypot(apex[1], vy))
    delta, _ = td.nominal_state()
    _, Jd, _ = td.linearize(delta, action)
    nontrivial = lam[0] if abs(lam[1] - 1.0) < abs(lam[0] - 1.0) else lam[1]
    assert min(abs(lam[0] - 1.0), abs(lam[1] - 1.0)) < 1e-8
    assert Jd[0, 0] == pytest.approx(nontrivial, abs=1e-7)


def test_linearize_is_exact_against_central_differences_and_fails_on_failures():
    model = SLIP(SLIPParams(k=12_000.0))
    x, u = np.array([1.1, 4.0]), np.array([70 * DEG])
    P, Jx, Ju = model.linearize(x, u, 0.02)
    np.testing.assert_array_equal(P, model.stride(x, u, ground=0.02).state)
    h = 1e-6
    for j in range(2):
        e = np.eye(2)[j] * h
        col = (model.stride(x + e, u, ground=0.02).state
               - model.stride(x - e, u, ground=0.02).state) / (2 * h)
        np.testing.assert_allclose(Jx[:, j], col, atol=1e-6)
    col = (model.stride(x, u + h, ground=0.02).state
           - model.stride(x, u - h, ground=0.02).state) / (2 * h)
    np.testing.assert_allclose(Ju[:, 0], col, atol=1e-5)
    with pytest.raises(ValueError, match="failed stride"):
        model.linearize([0.5, 5.0], u)  # no_touchdown
    with pytest.raises(ValueError, match="flat ground"):
        SLIPTouchdown().linearize([0.2], u, 0.1)
