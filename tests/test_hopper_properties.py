"""Property tests of the hopper (hypothesis): outcomes are named, successes finite, the
impulse mode's vertical motion exactly periodic, and random strides of both vertical
models and both pitch controls agree with the independent scipy DOP853 reference
(tests/reference_hopper.py) to 1e-9 in the project's measure."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from reference_hopper import reference_stride, rel_error

from slip_envs.models import Hopper, HopperParams
from slip_envs.models.base import FAILURES

#: deterministic examples (CI), no deadline (first calls compile or load numba caches)
SETTINGS = dict(deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
MODES = [("impulse", "discrete"), ("impulse", "continuous"), ("spring", "discrete"),
         ("spring", "continuous")]


def real(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def hopper_params(draw, vertical: str, control: str) -> HopperParams:
    m, inertia = draw(real(0.2, 5.0)), draw(real(0.05, 2.0))
    gains = {}
    if control == "continuous":
        gains = {"kp": draw(real(-1.0, 3.0)), "kd": draw(real(-0.3, 1.0))}
    if vertical == "impulse":
        return HopperParams(m=m, I=inertia, f=m * 9.81 * draw(real(1.05, 5.0)),
                            contact_time=draw(real(0.02, 0.4)), pitch_control=control,
                            **gains)
    return HopperParams(m=m, I=inertia, vertical="spring", f=m * draw(real(0.0, 100.0)),
                        omega_n=draw(real(10.0, 60.0)), zeta=draw(real(0.0, 0.5)),
                        l0=draw(real(0.5, 2.0)), pitch_control=control, **gains)


@st.composite
def stride_case(draw, vertical: str, control: str, extreme: bool = False):
    p = draw(hopper_params(vertical, control))
    big = 1e300 if extreme else None
    th = draw(real(-big, big) if extreme else real(-1.0, 1.0))
    om = draw(real(-big, big) if extreme else real(-5.0, 5.0))
    u = draw(real(-big, big) if extreme else real(-0.1, 0.1))
    if vertical == "impulse":
        return p, np.array([th, om]), u, 0.0
    v = draw(real(-big, big) if extreme else real(-1.0, 8.0))
    ground = draw(real(-big, big) if extreme else real(-0.3, 0.3))
    return p, np.array([th, om, v]), u, ground


def _check_outcome(model: Hopper, x: np.ndarray, u: float, ground: float) -> None:
    s = model.stride(x, np.array([u]), ground=ground)
    assert s.failure is None or s.failure in FAILURES
    if s.failure is None:
        assert np.isfinite(s.state).all() and s.state.shape == x.shape
        assert s.t_stance >= 0.0 and s.t_flight >= 0.0
        assert math.isfinite(s.t_stance) and math.isfinite(s.t_flight)
        for k, v in s.info.items():
            assert math.isfinite(v), (k, v)
    else:
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)
        assert math.isnan(s.t_stance) or s.t_stance >= 0.0


@settings(max_examples=60, **SETTINGS)
@given(st.sampled_from(MODES).flatmap(lambda mc: stride_case(*mc)))
def test_outcome_is_named_and_success_is_finite(case):
    p, x, u, ground = case
    _check_outcome(Hopper(p), x, u, ground)


@settings(max_examples=60, **SETTINGS)
@given(st.sampled_from(MODES).flatmap(lambda mc: stride_case(*mc, extreme=True)))
def test_extreme_inputs_give_named_outcomes_and_finite_successes(case):
    """States, actions and grounds anywhere in ±1e300: never an exception, never a
    non-finite success."""
    p, x, u, ground = case
    _check_outcome(Hopper(p), x, u, ground)


@settings(max_examples=40, **SETTINGS)
@given(hopper_params("impulse", "discrete") | hopper_params("impulse", "continuous"),
       real(-1.0, 1.0), real(-10.0, 10.0), real(-0.5, 0.5))
def test_impulse_vertical_motion_is_exactly_periodic(p, th, om, u):
    """Whatever the pitch and the foot placement: stance α, flight T − α with
    T = f α/(m g), the stance impulse f α = m g T (the vertical motion repeats), and the
    energy's vertical part ½ m v_lo² + m g l0 with v_lo = g (T − α)/2."""
    model = Hopper(p)
    T = p.f * p.contact_time / (p.m * p.g)
    x = np.array([th, om])
    for _ in range(3):
        s = model.stride(x, np.array([u]))
        assert s.failure is None
        assert s.t_stance == p.contact_time
        assert math.isclose(s.t_flight, T - p.contact_time, rel_tol=1e-14)
        assert math.isclose(s.info["impulse"], p.m * p.g * T, rel_tol=1e-14)
        v_lo = 0.5 * p.g * (T - p.contact_time)
        vertical = s.info["energy"] - 0.5 * p.I * s.state[1] ** 2
        assert math.isclose(vertical, 0.5 * p.m * v_lo ** 2 + p.m * p.g * p.l0, rel_tol=1e-12,
                            abs_tol=1e-12 * s.info["energy"])
        x = s.state


def _agrees_with_reference(p: HopperParams, x: np.ndarray, u: float, ground: float) -> None:
    s = Hopper(p).stride(x, np.array([u]), ground=ground)
    ref = reference_stride(p, x, u, ground)
    assert s.failure == ref.failure, (s.failure, ref.failure)
    t_unit = math.sqrt(p.l0 / p.g)  # natural unit of time [s]
    if ref.failure is None:
        assert rel_error(p, s.state, ref.state) < 1e-9
        assert abs(s.t_flight - ref.t_flight) < 1e-9 * max(ref.t_flight, t_unit)
    if not math.isnan(ref.t_stance):
        assert abs(s.t_stance - ref.t_stance) < 1e-9 * max(ref.t_stance, t_unit)


@st.composite
def away_from_event_edges(draw, vertical: str, control: str):
    """Spring strides whose outcome is not decided by a hair: the apex not within 1 mm
    of the touchdown height, the liftoff not a tangent touch."""
    p, x, u, ground = draw(stride_case(vertical, control))
    if vertical == "spring":
        v = x[2]
        assume(abs(v) > 0.05)
        assume(abs(v * v / (2 * p.g) - ground) > 1e-3)
        model = Hopper(p)
        vert = model.vertical(v, ground)
        assume(not (vert.code == 0 and vert.v_lo < 1e-3))
    return p, x, u, ground


@settings(max_examples=25, **SETTINGS)
@given(away_from_event_edges("impulse", "discrete"))
def test_impulse_discrete_agrees_with_scipy(case):
    _agrees_with_reference(*case)


@settings(max_examples=25, **SETTINGS)
@given(away_from_event_edges("impulse", "continuous"))
def test_impulse_continuous_agrees_with_scipy(case):
    _agrees_with_reference(*case)


@settings(max_examples=25, **SETTINGS)
@given(away_from_event_edges("spring", "discrete"))
def test_spring_discrete_agrees_with_scipy(case):
    _agrees_with_reference(*case)


@settings(max_examples=25, **SETTINGS)
@given(away_from_event_edges("spring", "continuous"))
def test_spring_continuous_agrees_with_scipy(case):
    _agrees_with_reference(*case)
