"""SLIPPER's flight events: every touchdown and body strike is found, however fast the
body spins.

The kernel cuts the flight into convex and concave pieces of
F(t) = c0 + c1 t + c2 t^2 + rho cos(phi0 + omega t) (``first_root_quad_cos``); here it is
checked against brute force: dense sampling with every sampled local minimum polished
(``reference_slipper.first_crossing``), on random parabolas and spins up to 1e4 rad/s,
and on grazing dips constructed to be a hair above or below zero.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from reference_slipper import first_crossing
from slip_envs.models._slipper_kernel import (
    body_strike,
    fall_to_touchdown,
    first_root_quad_cos,
)
from slip_envs.models.base import CODE_FELL, CODE_NO_TOUCHDOWN, CODE_OK

RNG_SEED = 20250101
N_RANDOM = 300  #: random flight functions [-]
TIME_TOL = 1e-9  #: located roots agree to this, relative to the interval [-]


def _brute(c0, c1, c2, rho, ph0, om, ta, tb):
    def F(t):
        return c0 + c1 * t + c2 * t * t + rho * np.cos(ph0 + om * t)
    return first_crossing(F, ta, tb, om)


def test_first_root_matches_dense_sampling_on_random_flights():
    rng = np.random.default_rng(RNG_SEED)
    found = 0
    for _ in range(N_RANDOM):
        g = 10 ** rng.uniform(-1, 1)
        c2 = -0.5 * g
        rho = 10 ** rng.uniform(-3, 0) * rng.choice([-1.0, 1.0])
        om = 10 ** rng.uniform(-2, 4) * rng.choice([-1.0, 1.0])
        ph0 = rng.uniform(-math.pi, math.pi)
        c1 = rng.uniform(-1.0, 2.0)
        c0 = abs(rho) * rng.uniform(-0.5, 3.0) + 1e-3
        tb = rng.uniform(0.1, 2.0)
        if c0 + rho * math.cos(ph0) <= 0.0:
            continue
        ok, t = first_root_quad_cos(c0, c1, c2, rho, ph0, om, 0.0, tb)
        ref = _brute(c0, c1, c2, rho, ph0, om, 0.0, tb)
        if ok == -1:  # too many pieces for a long window: callers narrow it first
            assert abs(om) * tb > 2 * math.pi * 20
            continue
        assert (ok == 1) == (ref is not None), (c0, c1, c2, rho, ph0, om, tb)
        if ref is not None:
            found += 1
            assert t == pytest.approx(ref, abs=TIME_TOL * tb)
    assert found > N_RANDOM // 4


@pytest.mark.parametrize("depth", [1e-9, -1e-9])
def test_a_brief_dip_between_samples_is_decided_by_its_sign(depth):
    """A fast spin makes a dip of width ~1/omega: it is found (or not) by its true
    minimum, not by where the samples happen to fall."""
    om, rho, g = 3000.0, 0.01, 1.0
    ph0 = math.pi  # the cosine term is -rho at t = 2 pi k / om
    t_dip = 2 * math.pi * 40 / om
    # choose c0 so that the minimum of F near t_dip is `depth`
    c1 = 0.0
    c2 = -0.5 * g

    def F(t, c0):
        return c0 + c1 * t + c2 * t * t + rho * math.cos(ph0 + om * t)

    # the minimum is near t_dip: find it for c0 = 0 by a dense local search
    ts = np.linspace(t_dip - 1e-3, t_dip + 1e-3, 200001)
    base = ts * (c1 + c2 * ts) + rho * np.cos(ph0 + om * ts)
    c0 = depth - float(base.min())
    ta = t_dip - 1.5 * math.pi / om  # the kernel narrows to about one turn as well
    assert F(ta, c0) > 0.0
    ok, t = first_root_quad_cos(c0, c1, c2, rho, ph0, om, ta, t_dip - 0.5 * math.pi / om)
    assert ok == 0  # before the dip: positive
    ok, t = first_root_quad_cos(c0, c1, c2, rho, ph0, om, ta, t_dip + 0.5 * math.pi / om)
    assert (ok == 1) == (depth < 0.0)
    if ok == 1:
        assert F(t, c0) == pytest.approx(0.0, abs=1e-12)


def test_touchdown_of_a_fast_spinning_body_is_the_first_downward_crossing():
    """The hip height over a fall with omega = 500 rad/s crosses the touchdown height
    many times; touchdown is the first crossing, as dense sampling finds it."""
    rho_f, rho_b, g = 0.05, 0.2, 9.81
    ya, ph, phd, h_td = 1.3, 0.4, 500.0, 0.9
    fall = fall_to_touchdown(ya, ph, phd, h_td, rho_f, rho_b, g)
    assert fall.code == CODE_OK

    def F(t):
        return ya - 0.5 * g * t * t + rho_f * np.cos(ph + phd * t) - h_td

    t_ref = first_crossing(F, 0.0, 1.0, phd)
    assert fall.t == pytest.approx(t_ref, abs=1e-12)
    assert F(fall.t) == pytest.approx(0.0, abs=1e-12)


def test_fall_reports_no_touchdown_and_body_strikes_first():
    rho_f, rho_b, g = 0.1, 0.3, 1.0
    assert fall_to_touchdown(0.5, 0.0, 0.0, 0.7, rho_f, rho_b, g).code == CODE_NO_TOUCHDOWN
    # a body that swings down fast enough reaches the ground before the hip's touchdown
    ya, ph, phd, h_td = 0.35, math.pi, 40.0, 0.2
    fall = fall_to_touchdown(ya, ph, phd, h_td, rho_f, rho_b, g)
    assert fall.code == CODE_FELL

    def body(t):
        return ya - 0.5 * g * t * t - rho_b * np.cos(ph + phd * t)

    def hip(t):
        return ya - 0.5 * g * t * t + rho_f * np.cos(ph + phd * t) - h_td

    t_b = first_crossing(body, 0.0, 2.0, phd)
    t_h = first_crossing(hip, 0.0, 2.0, phd)
    assert t_b < t_h
    assert fall.t == pytest.approx(t_b, abs=1e-12)


@pytest.mark.parametrize("vy,phd", [(2.0, 0.0), (2.0, 300.0), (0.5, -7000.0), (-0.3, 50.0)])
def test_body_strike_matches_dense_sampling(vy, phd):
    rng = np.random.default_rng(int(abs(phd)) + 3)
    for _ in range(40):
        y0 = rng.uniform(0.05, 0.6)
        rho_b = rng.uniform(0.01, 0.5)
        ph0 = rng.uniform(-math.pi, math.pi)
        dur = rng.uniform(0.05, 1.5)
        if y0 - rho_b * math.cos(ph0) <= 0.0:
            continue
        t = body_strike(y0, vy, ph0, phd, dur, 1.0, rho_b)

        def G(s):
            return y0 + vy * s - 0.5 * s * s - rho_b * np.cos(ph0 + phd * s)

        ref = first_crossing(G, 0.0, dur, phd)
        assert (t >= 0.0) == (ref is not None)
        if ref is not None:
            assert t == pytest.approx(ref, abs=TIME_TOL)
