"""Property tests of the SLIP stride (hypothesis) over parameters, states and actions.

For every stride: the outcome is None or a name of FAILURES; a success has a finite
state, t_stance >= 0 and t_flight >= 0 and conserves energy to 1e-9 of
max(|E|, m g l0); a failure has a NaN state and NaN t_flight, and t_stance is NaN
exactly when no stance began. A sample of strides agrees with the scipy reference.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reference_slip import reference_apex, reference_touchdown
from slip_envs.models import FAILURES, SLIP, SLIPParams, SLIPTouchdown

REL = 1e-9  # the accuracy contract [relative]
G = 9.81  # [m/s²]

PROPERTY_SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                             suppress_health_check=[HealthCheck.too_slow])
REFERENCE_SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                              suppress_health_check=[HealthCheck.too_slow])

_MODELS: dict[tuple[float, float, float], SLIP] = {}


def _model(log_krel: float, log_m: float, log_l0: float) -> SLIP:
    key = (log_krel, log_m, log_l0)
    if key not in _MODELS:
        m, l0 = 10.0**log_m, 10.0**log_l0
        _MODELS[key] = SLIP(SLIPParams(m=m, k=10.0**log_krel * m * G / l0, l0=l0, g=G))
    return _MODELS[key]


@st.composite
def apex_strides(draw):
    """(model, apex state, beta, ground) over the contract's ranges: k l0/(m g) in
    [2, 1e3], touchdown speeds up to 10 omega l0, beta in (0.05, pi - 0.05), apexes from
    below the touchdown height to 50 l0 above it, vx of either sign, uneven ground."""
    model = _model(draw(st.sampled_from(np.linspace(math.log10(2.0), 3.0, 8).tolist())),
                   draw(st.sampled_from([0.0, 1.0, 1.9])),
                   draw(st.sampled_from([-0.3, 0.0, 0.3])))
    p = model.params
    ground = draw(st.sampled_from([0.0, 0.0, -0.1, 0.05])) * p.l0
    v_max = 10.0 * p.omega * p.l0  # [m/s]
    if draw(st.booleans()):  # anywhere in the ranges
        beta = draw(st.floats(0.05, math.pi - 0.05))
        drop = p.l0 * draw(st.one_of(st.floats(-0.1, 0.0), st.floats(0.0, 1e-6),
                                     st.floats(0.0, 50.0)))
        vy = math.sqrt(2.0 * G * max(drop, 0.0))
        vx_max = math.sqrt(max(v_max**2 - vy**2, 0.0))
        vx = vx_max * draw(st.one_of(st.floats(-0.05, 1.0), st.floats(0.0, 1e-3)))
    else:  # around running gaits, where most strides succeed
        beta = draw(st.floats(0.9, 1.45))
        drop = p.l0 * draw(st.floats(0.0, 0.6))
        vx = math.sqrt(G * p.l0) * draw(st.floats(0.3, 4.0))
    y = ground + p.l0 * math.sin(beta) + drop
    return model, np.array([y, vx]), beta, ground


def _check_stride(model, s, state, beta, ground) -> None:
    assert s.failure is None or s.failure in FAILURES
    p = model.params
    if "stance_end" in s.info:  # a stance ran: its end conserves the apex energy
        x, y, vx, vy = s.info["stance_end"]
        e_end = (0.5 * p.m * (vx * vx + vy * vy) + p.m * p.g * y
                 + 0.5 * p.k * (math.hypot(x, y) - p.l0) ** 2)
        e_apex = 0.5 * p.m * state[1] ** 2 + p.m * p.g * (state[0] - ground)
        assert abs(e_end - e_apex) <= REL * max(abs(e_apex), p.m * p.g * p.l0)
    if s.failure is None:
        assert np.isfinite(s.state).all()
        assert s.t_stance >= 0.0 and s.t_flight >= 0.0
        e0 = model.energy(state)
        e1 = model.energy(s.state) + p.m * p.g * ground  # back to the first ground
        assert abs(e1 - e0) <= REL * max(abs(e0), p.m * p.g * p.l0)
    else:
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)
        assert math.isnan(s.t_stance) == (s.failure == "no_touchdown")
        if not math.isnan(s.t_stance):
            assert s.t_stance >= 0.0


@PROPERTY_SETTINGS
@given(apex_strides())
def test_every_apex_stride_is_a_success_with_conserved_energy_or_a_named_failure(case):
    model, state, beta, ground = case
    s = model.stride(state, np.array([beta]), ground=ground)
    _check_stride(model, s, state, beta, ground)
    if s.failure is None:
        assert s.info["energy"] == model.energy(s.state) or math.isclose(
            s.info["energy"], model.energy(s.state), rel_tol=1e-12)


@REFERENCE_SETTINGS
@given(apex_strides())
def test_apex_strides_agree_with_the_reference(case):
    model, state, beta, ground = case
    p = model.params
    s = model.stride(state, np.array([beta]), ground=ground)
    ref = reference_apex(state, beta, p.m, p.k, p.l0, p.g, ground=ground,
                         t_cap=model.stance_time_cap)
    assert s.failure == ref.failure
    if ref.failure is None:
        unit = np.array([p.l0, math.sqrt(p.g * p.l0)])
        assert np.max(np.abs(s.state - ref.state) / np.maximum(np.abs(ref.state), unit)) <= REL


@PROPERTY_SETTINGS
@given(apex_strides(), st.integers(1, 6))
def test_a_batch_is_the_strides_row_by_row(case, n):
    model, state, beta, ground = case
    rng = np.random.default_rng(n)
    states = state * (1.0 + 0.01 * rng.standard_normal((n, 2)))
    betas = np.clip(beta + 0.02 * rng.standard_normal((n, 1)), 0.01, math.pi - 0.01)
    grounds = np.full(n, ground)
    b = model.stride_batch(states, betas, grounds)
    for i in range(n):
        s = model.stride(states[i], betas[i], ground=ground)
        assert b.failure[i] == s.failure
        np.testing.assert_array_equal(b.state[i], s.state)
        np.testing.assert_array_equal([b.t_stance[i], b.t_flight[i]], [s.t_stance, s.t_flight])


@st.composite
def touchdown_strides(draw):
    model = _model(draw(st.sampled_from(np.linspace(math.log10(2.0), 3.0, 8).tolist())),
                   0.0, 0.0)
    p = model.params
    speed = p.omega * p.l0 * draw(st.floats(1e-3, 10.0))
    td = SLIPTouchdown(p, speed=speed)
    return td, draw(st.floats(-0.2, math.pi / 2 + 0.1)), draw(st.floats(0.05, math.pi - 0.05))


@PROPERTY_SETTINGS
@given(touchdown_strides())
def test_every_touchdown_stride_is_finite_or_a_named_failure(case):
    model, delta, beta = case
    s = model.stride(np.array([delta]), np.array([beta]))
    assert s.failure is None or s.failure in FAILURES
    if s.failure is None:
        assert np.isfinite(s.state).all() and 0.0 <= s.state[0] <= math.pi / 2
        assert s.t_stance >= 0.0 and s.t_flight >= 0.0
    else:
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)


@REFERENCE_SETTINGS
@given(touchdown_strides())
def test_touchdown_strides_agree_with_the_reference(case):
    model, delta, beta = case
    p = model.params
    s = model.stride(np.array([delta]), np.array([beta]))
    ref = reference_touchdown(delta, model.speed, beta, p.m, p.k, p.l0, p.g,
                              t_cap=model.stance_time_cap)
    assert s.failure == ref.failure
    if ref.failure is None:
        assert abs(s.state[0] - ref.state[0]) <= REL * max(abs(ref.state[0]), 1.0)


_NOT_REAL = st.one_of(st.booleans(), st.text(max_size=3), st.complex_numbers(allow_nan=False),
                      st.none(), st.just(object()))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2), _NOT_REAL)
def test_anything_but_real_numbers_is_a_value_error(where, junk):
    model = SLIP()
    args = [[1.0, 5.0], [1.2], 0.0]
    if where == 0:
        args[0] = [1.0, junk]
    elif where == 1:
        args[1] = [junk]
    else:
        args[2] = junk
    try:
        model.stride(args[0], args[1], ground=args[2])
    except ValueError:
        return
    raise AssertionError(f"accepted {junk!r} in argument {where}")
