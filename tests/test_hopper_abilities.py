"""The hopper's optional abilities (models/base.py protocols): nominal_state, exact
linearize where the closed forms give it, no energy abilities (energy is not conserved);
the class layout behind ``Hopper(params)``."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from slip_envs.analysis import hopper_maps as hm
from slip_envs.models import Hopper, HopperParams
from slip_envs.models.base import (
    HasEnergyGradient,
    HasExactLinearization,
    HasNominalState,
    HasStrideBatch,
    HasWithEnergy,
    Model,
)
from slip_envs.models.hopper import ImpulseHopper, SpringHopper, SpringHopperContinuous

CONT = dict(pitch_control="continuous", kp=0.6, kd=0.15)


@pytest.mark.parametrize("kwargs, cls, exact", [
    ({}, ImpulseHopper, True), (CONT, ImpulseHopper, True),
    ({"vertical": "spring"}, SpringHopper, True),
    ({"vertical": "spring", **CONT}, SpringHopperContinuous, False),
])
def test_class_layout_and_abilities(kwargs, cls, exact):
    p = HopperParams(**kwargs)
    model = Hopper(p)
    assert type(model) is cls and isinstance(model, Hopper) and isinstance(model, Model)
    assert isinstance(model, HasNominalState) and isinstance(model, HasStrideBatch)
    assert isinstance(model, HasExactLinearization) is exact
    assert not isinstance(model, HasEnergyGradient) and not isinstance(model, HasWithEnergy)
    assert model.conserves_energy is False
    assert repr(model) == f"Hopper({p!r})"
    clone = pickle.loads(pickle.dumps(model))
    assert type(clone) is cls and clone.params == p
    x, u = model.nominal_state()
    np.testing.assert_array_equal(clone.stride(x, u).state, model.stride(x, u).state)
    with pytest.raises(ValueError, match="implements"):
        cls(HopperParams(vertical="spring" if cls is ImpulseHopper else "impulse"))


@pytest.mark.parametrize("kwargs", [{}, CONT, {"vertical": "spring"},
                                    {"vertical": "spring", **CONT},
                                    {"vertical": "spring", "f": 50.0}])
def test_nominal_state_is_a_fixed_point(kwargs):
    model = Hopper(HopperParams(**kwargs))
    x, u = model.nominal_state()
    s = model.stride(x, u)
    assert s.failure is None
    np.testing.assert_allclose(s.state, x, rtol=1e-12, atol=1e-12)
    if model.params.vertical == "spring":
        # an independent search over the stride map (slip_envs.analysis.hopper_maps)
        cycle = hm.spring_limit_cycle(model.params)
        assert x[2] == pytest.approx(cycle.y_dot, rel=1e-10)


def test_nominal_state_needs_a_vertical_cycle():
    below = HopperParams(vertical="spring", f=2.0)  # f* = 3.72 N: no hopping
    with pytest.raises(ValueError, match="no stable vertical limit cycle"):
        Hopper(below).nominal_state()


def test_impulse_linearize_equals_the_notes_maps():
    """Discrete: M = [[1, T], [0, 1]], b = −(f/I)(α²/2, α), and with Δx = kp θ + kd θ̇ the
    closed loop M + b [kp, kd] is eq. 19. Continuous: M is eq. 33 (scipy expm and the
    notes' expanded closed form)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        m, inertia = rng.uniform(0.5, 3.0), rng.uniform(0.1, 2.0)
        base = dict(m=m, I=inertia, f=m * 9.81 * rng.uniform(1.2, 4.0),
                    contact_time=rng.uniform(0.05, 0.3))
        kp, kd = rng.uniform(0.0, 2.0), rng.uniform(0.0, 0.5)
        p = HopperParams(**base)
        s = hm.setup_from_params(p)
        x0 = rng.normal(0, 0.2, 2)
        P, A, B = Hopper(p).linearize(x0, [0.01])
        np.testing.assert_array_equal(P, Hopper(p).stride(x0, [0.01]).state)
        np.testing.assert_allclose(A, [[1.0, s.T], [0.0, 1.0]], rtol=1e-15)
        np.testing.assert_allclose(B[:, 0], [-0.5 * s.f * s.alpha ** 2 / s.I,
                                             -s.f * s.alpha / s.I], rtol=1e-15)
        np.testing.assert_allclose(A + B @ np.array([[kp, kd]]),
                                   hm.discrete_pd_map(kp, kd, s), rtol=1e-13, atol=1e-13)
        pc = HopperParams(**base, pitch_control="continuous", kp=kp, kd=kd)
        _, Ac, Bc = Hopper(pc).linearize(x0, [0.0])
        np.testing.assert_allclose(Ac, hm.continuous_pd_map(kp, kd, s), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(Ac, hm.continuous_pd_map_closed(kp, kd, s), rtol=1e-9,
                                   atol=1e-10)
        # the action column: the response to a constant offset u, from two strides
        d = Hopper(pc).stride(x0, [1e-3]).state - Hopper(pc).stride(x0, [0.0]).state
        np.testing.assert_allclose(Bc[:, 0] * 1e-3, d, rtol=1e-9, atol=1e-15)


def test_spring_linearize_matches_central_differences_and_the_pitch_map():
    """The closed-form Jacobian (implicit differentiation of the event times) against
    central differences of the stride, on flat and uneven ground; its pitch block
    against slip_envs.analysis.hopper_maps.pitch_map_ab."""
    rng = np.random.default_rng(5)
    for f, ground in ((10.0, 0.0), (20.0, 0.05), (50.0, -0.1), (3.8, 0.0)):
        p = HopperParams(vertical="spring", f=f)
        model = Hopper(p)
        x = np.array([rng.normal(0, 0.2), rng.normal(0, 1.0), rng.uniform(0.5, 3.0)])
        u = np.array([rng.normal(0, 0.02)])
        P, A, B = model.linearize(x, u, ground=ground)
        np.testing.assert_array_equal(P, model.stride(x, u, ground=ground).state)
        J = np.empty((3, 4))
        for j in range(4):
            h = 1e-6 * (1.0 if j < 3 else 0.1)
            xp, xm, up, um = x.copy(), x.copy(), u.copy(), u.copy()
            if j < 3:
                xp[j] += h
                xm[j] -= h
            else:
                up[0] += h
                um[0] -= h
            J[:, j] = (model.stride(xp, up, ground=ground).state
                       - model.stride(xm, um, ground=ground).state) / (2 * h)
        np.testing.assert_allclose(A, J[:, :3], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(B, J[:, 3:], rtol=1e-6, atol=1e-7)
        if ground == 0.0:
            Ap, Bp = hm.pitch_map_ab(p, y_dot=x[2])
            np.testing.assert_allclose(A[:2, :2], Ap, rtol=1e-14)
            np.testing.assert_allclose(B[:2], Bp, rtol=1e-14)


def test_spring_vertical_multiplier_equals_the_limit_cycle_search():
    for f in (10.0, 50.0):
        p = HopperParams(vertical="spring", f=f)
        model = Hopper(p)
        x, u = model.nominal_state()
        _, A, _ = model.linearize(x, u)
        assert A[2, 2] == pytest.approx(hm.spring_limit_cycle(p).multiplier, abs=1e-7)


def test_linearize_rejects_failed_strides():
    with pytest.raises(ValueError, match="failed stride"):
        Hopper().linearize([0.0, 1e160], [0.0])
    with pytest.raises(ValueError, match="failed stride"):
        Hopper(HopperParams(vertical="spring")).linearize([0.0, 0.0, -1.0], [0.0])
