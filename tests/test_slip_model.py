"""SLIP model: accuracy against an independent scipy reference, conservation, scaling,
failures and input validation (MODELS.md "SLIP")."""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from reference_slip import reference_apex, reference_apex_stride, reference_stance
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models.base import FAILURES

DEG = math.pi / 180.0

HUMAN = SLIPParams(m=80.0, k=20_000.0, l0=1.0, g=9.81)
# a small animal with the human's relative stiffness k l0 / (m g) ≈ 25.5, other units
SMALL = SLIPParams(m=1.0, k=25.5 * 1.0 * 9.81 / 0.2, l0=0.2, g=9.81)


def _random_cases(params: SLIPParams, n: int, seed: int):
    """Apex states near running gaits, at the human's Froude number range."""
    rng = np.random.default_rng(seed)
    scale_v = math.sqrt(params.g * params.l0)
    for _ in range(n):
        beta = rng.uniform(62.0, 76.0) * DEG
        y = params.l0 * rng.uniform(0.96, 1.10)
        vx = scale_v * rng.uniform(1.0, 2.2)
        yield np.array([y, vx]), beta


@pytest.mark.parametrize("params", [HUMAN, SMALL], ids=["human", "small_animal"])
def test_next_apex_matches_scipy_reference(params):
    model = SLIP(params)
    compared = 0
    for state, beta in _random_cases(params, 40, seed=1):
        s = model.stride(state, [beta])
        ref = reference_apex_stride(state, beta, params.m, params.k, params.l0, params.g)
        if ref is None:
            assert s.failure is not None
            continue
        assert s.failure is None, (state, beta, s.failure)
        np.testing.assert_allclose(s.state, ref[0], rtol=1e-9, atol=0)
        assert s.t_stance == pytest.approx(ref[1], rel=1e-9)
        assert s.t_flight == pytest.approx(ref[2], rel=1e-9)
        compared += 1
    assert compared >= 25


def test_rough_ground_matches_reference():
    model = SLIP(HUMAN)
    state = np.array([1.0, 5.0])
    for ground in (-0.05, 0.02, 0.04):
        s = model.stride(state, [68 * DEG], ground=ground)
        ref = reference_apex_stride(state, 68 * DEG, ground=ground)
        # both measure the new apex from the new stance's ground (the foot's level)
        np.testing.assert_allclose(s.state, ref[0], rtol=1e-9)
        # absolute energy is conserved across the change of ground
        e_abs = model.energy(s.state) + HUMAN.m * HUMAN.g * ground
        assert e_abs == pytest.approx(model.energy(state), rel=1e-10)


def test_touchdown_section_matches_reference():
    speed = 5.1
    model = SLIPTouchdown(HUMAN, speed=speed)
    g, l0 = HUMAN.g, HUMAN.l0
    for delta_deg, beta_deg in [(13.0, 68.0), (11.0, 70.0), (15.0, 66.0)]:
        delta, beta = delta_deg * DEG, beta_deg * DEG
        s = model.stride([delta], [beta])
        st = reference_stance(beta, speed * math.cos(delta), -speed * math.sin(delta),
                              HUMAN.m, HUMAN.k, l0, g)
        t, x, y, vx, vy = st
        apex = y + vy**2 / (2 * g)
        if apex < l0 * math.sin(beta):  # the next flight never comes down to touchdown
            assert s.failure == "no_touchdown"
            continue
        vy_td = math.sqrt(vy**2 + 2 * g * (y - l0 * math.sin(beta)))
        assert s.state[0] == pytest.approx(math.atan2(vy_td, vx), rel=1e-9)
        assert s.t_stance == pytest.approx(t, rel=1e-9)
        # energy: the next touchdown happens at the same speed
        assert math.hypot(vx, vy_td) == pytest.approx(speed, rel=1e-12)


def test_energy_conserved_over_a_stride():
    model = SLIP(HUMAN)
    worst = 0.0
    for state, beta in _random_cases(HUMAN, 40, seed=2):
        s = model.stride(state, [beta])
        if s.failure is None:
            e0, e1 = model.energy(state), model.energy(s.state)
            worst = max(worst, abs(e1 - e0) / e0)
    assert worst < 1e-10


@pytest.mark.parametrize("k", [3_000.0, 5_000.0, 8_000.0, 12_000.0, 80_000.0])
def test_energy_conserved_for_soft_and_stiff_legs(k):
    """Soft legs compress deep into the nonlinear range: accuracy must hold there too."""
    params = SLIPParams(k=k)
    model = SLIP(params)
    rng = np.random.default_rng(3)
    worst, done = 0.0, 0
    for _ in range(200):
        state = np.array([rng.uniform(0.95, 1.1), rng.uniform(3.0, 7.0)])
        s = model.stride(state, [rng.uniform(45.0, 85.0) * DEG])
        if s.failure is None:
            done += 1
            worst = max(worst, abs(model.energy(s.state) - model.energy(state)) / model.energy(state))
    assert done >= 1
    assert worst < 1e-10


def test_failure_reasons_agree_with_reference_on_random_inputs():
    model = SLIP(HUMAN)
    rng = np.random.default_rng(4)
    for _ in range(30):
        state = np.array([rng.uniform(0.9, 1.1), rng.uniform(0.5, 7.0)])
        beta = rng.uniform(45.0, 85.0) * DEG
        s = model.stride(state, [beta])
        ref = reference_apex_stride(state, beta)
        assert (s.failure is None) == (ref is not None), (state, beta, s.failure)


def test_energy_conserved_along_recorded_trajectory():
    model = SLIP(HUMAN)
    s = model.stride([1.0, 5.0], [68 * DEG], record=True)
    tr = s.trajectory
    p = HUMAN
    stance = tr.phase == 1
    fx, _ = tr.foot
    leg = np.hypot(tr["x"] - fx, tr["y"])
    spring = np.where(stance, 0.5 * p.k * (leg - p.l0) ** 2, 0.0)
    energy = 0.5 * p.m * (tr["vx"] ** 2 + tr["vy"] ** 2) + p.m * p.g * tr["y"] + spring
    np.testing.assert_allclose(energy, model.energy([1.0, 5.0]), rtol=1e-10)
    # legs at rest length at both events; the path starts and ends at the apexes
    assert np.all(leg[stance] <= p.l0 * (1 + 1e-10))
    assert tr["y"][0] == pytest.approx(1.0, rel=1e-12)
    assert tr["y"][-1] == pytest.approx(s.state[0], rel=1e-12)
    assert tr["x"][-1] - tr["x"][0] == pytest.approx(s.info["stride_length"], rel=1e-12)


@pytest.mark.parametrize("ground", [-0.04, 0.0, 0.03])
def test_recorded_trajectory_is_continuous_and_conserves_energy_on_steps(ground):
    """World-frame samples: the stance starts where the flight ends, the leg is l0 at
    both events with the foot on the (raised or lowered) ground, energy is constant."""
    p = HUMAN
    model = SLIP(p)
    s = model.stride([1.0, 5.0], [68 * DEG], ground=ground, record=True)
    tr = s.trajectory
    fx, fy = tr.foot
    assert fy == ground
    leg = np.hypot(tr["x"] - fx, tr["y"] - fy)
    stance = tr.phase == 1
    spring = np.where(stance, 0.5 * p.k * (leg - p.l0) ** 2, 0.0)
    energy = 0.5 * p.m * (tr["vx"] ** 2 + tr["vy"] ** 2) + p.m * p.g * tr["y"] + spring
    np.testing.assert_allclose(energy, model.energy([1.0, 5.0]), rtol=1e-10)
    for name in ("touchdown", "liftoff"):
        at = np.flatnonzero(tr.t == tr.events[name])
        np.testing.assert_allclose(leg[at], p.l0, rtol=1e-10)
        assert np.ptp(tr["y"][at]) < 1e-12  # flight and stance samples meet
    assert tr["y"][-1] == pytest.approx(ground + s.state[0], rel=1e-12)


def test_dimensionless_map_is_invariant_under_consistent_scaling():
    """Scaling m, l0, g (k following k l0/(m g)) leaves the dimensionless map unchanged."""
    base = SLIP(HUMAN)
    state = np.array([1.02, 5.0])
    beta = 68 * DEG
    s0 = base.stride(state, [beta])
    for a_m, a_l, a_g in [(0.0125, 0.2, 1.0), (3.0, 2.5, 0.4), (1.0, 0.05, 1.62 / 9.81)]:
        p = SLIPParams(m=HUMAN.m * a_m, k=HUMAN.k * a_m * a_g / a_l, l0=HUMAN.l0 * a_l,
                       g=HUMAN.g * a_g)
        v_scale = math.sqrt(a_l * a_g)
        s1 = SLIP(p).stride(state * [a_l, v_scale], [beta])
        np.testing.assert_allclose(s1.state / [a_l, v_scale], s0.state, rtol=1e-12)
        assert s1.t_stance / math.sqrt(a_l / a_g) == pytest.approx(s0.t_stance, rel=1e-12)
        assert s1.duty_factor == pytest.approx(s0.duty_factor, rel=1e-12)


def _failure_cases():
    human = SLIP(HUMAN)
    return {
        "no_touchdown": (human, [0.5, 5.0], 68 * DEG),  # apex below l0 sin(beta)
        "fell": (SLIP(SLIPParams(k=500.0)), [1.0, 1.0], 80 * DEG),  # spring too soft
        "reversed": (human, [0.95, 1.0], 50 * DEG),  # too slow to vault over the foot
        "no_liftoff": (SLIP(HUMAN, stance_time_cap=0.05), [1.0, 5.0], 68 * DEG),
        # foot behind the hip: the leg lifts off while the mass still descends
        "no_flight": (human, [1.8113787000437964, 0.9524524749551166], 139.20802804815128 * DEG),
        "integration_failed": (human, [1.0, 1e308], 68 * DEG),  # overflow
    }


@pytest.mark.parametrize("reason", [f for f in FAILURES if f != "double_support"])
def test_every_failure_reason_is_reachable(reason):
    model, state, beta = _failure_cases()[reason]
    s = model.stride(state, [beta])
    assert s.failure == reason
    assert np.isnan(s.state).all()


def test_failure_agrees_with_reference():
    # reversing in stance (the reference sees the mass fall back: no liftoff with vy > 0)
    assert reference_apex_stride([0.95, 1.0], 50 * DEG) is None
    assert reference_apex_stride([0.5, 5.0], 68 * DEG) is None


@pytest.mark.parametrize("kwargs", [
    {"m": -1.0}, {"m": 0.0}, {"k": float("nan")}, {"l0": float("inf")}, {"g": -9.81},
    {"m": "80"}, {"m": True}, {"k": 1j}, {"m": 10**400},
])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError, match="must be"):
        SLIPParams(**kwargs)


@pytest.mark.parametrize("kwargs", [
    {"k": 1e308, "m": 1e-10},  # k/m overflows
    {"m": 1e10, "k": 1e-300, "g": 1e10, "l0": 1e-10},  # k l0 / (m g) underflows
    {"m": 1e10, "k": 1e-290, "g": 1e10, "l0": 1e-10},  # so soft the step underflows
    {"g": 1e300, "l0": 1e10},  # g l0 overflows
])
def test_parameters_whose_scales_overflow_raise(kwargs):
    with pytest.raises(ValueError, match="out of range"):
        SLIP(SLIPParams(**kwargs))


def test_integer_parameters_are_floats():
    p = SLIPParams(m=80, k=20_000, l0=1, g=10)
    assert all(type(getattr(p, f)) is float for f in ("m", "k", "l0", "g"))
    assert SLIP(p).stride([1.0, 5.0], [1.2]).failure is None


@pytest.mark.parametrize("cap", [0.0, -1.0, float("nan"), True, "1"])
def test_bad_stance_time_caps_raise(cap):
    with pytest.raises(ValueError, match="stance_time_cap"):
        SLIP(HUMAN, stance_time_cap=cap)


@pytest.mark.parametrize("state,action,match", [
    ([1.0, float("nan")], [1.2], "finite"),
    ([1.0, 5.0, 0.0], [1.2], "shape"),
    ([[1.0, 5.0]], [1.2], "shape"),
    ([1.0, 5.0], [float("inf")], "finite"),
    ([1.0, 5.0], [1.2, 0.1], "shape"),
    ([1.0, 5.0], [-0.1], r"\(0, pi\)"),
    ([1.0, 5.0], [3.5], r"\(0, pi\)"),
])
def test_bad_inputs_raise(state, action, match):
    with pytest.raises(ValueError, match=match):
        SLIP(HUMAN).stride(np.asarray(state), np.asarray(action))


def test_bad_ground_and_speed_raise():
    with pytest.raises(ValueError, match="ground"):
        SLIP().stride([1.0, 5.0], [1.2], ground=float("nan"))
    with pytest.raises(ValueError, match="speed"):
        SLIPTouchdown(HUMAN, speed=-1.0)
    with pytest.raises(ValueError, match="params"):
        SLIP({"m": 80})


def test_model_is_picklable_and_accepts_lists_and_floats():
    model = pickle.loads(pickle.dumps(SLIP(HUMAN)))
    a = model.stride(np.array([1.0, 5.0]), np.array([1.19]))
    b = model.stride([1.0, 5.0], 1.19)
    np.testing.assert_array_equal(a.state, b.state)
    assert model.state_names == ("y", "vx") and model.action_names == ("beta",)


def _reference_failure(state, beta, p=HUMAN):
    """The failure name of the scipy reference: the *first* stance event decides."""
    return reference_apex(state, beta, p.m, p.k, p.l0, p.g).failure


@pytest.mark.parametrize("state,beta_deg,reason", [
    # foot behind the hip: the leg lifts off descending inside a step whose end, past
    # liftoff, lies below the foot (must not be reported as fell)
    ([1.8113787000437964, 0.9524524749551166], 139.20802804815128, "no_flight"),
    ([1.6638184657406998, 1.5122921818163055], 151.93047452321161, "no_flight"),
    ([1.7335707545909300, 1.7835333764778114], 141.39506352446642, "no_flight"),
    # a flat leg: the mass reverses, then reaches the ground, both inside one step
    ([1.1211143028374588, 2.2334114790642210], 21.694198194106978, "reversed"),
    ([1.4190302330952282, 4.9645294490769650], 23.428384427717640, "reversed"),
])
def test_failure_name_is_the_first_event_of_the_stance(state, beta_deg, reason):
    beta = beta_deg * DEG
    assert _reference_failure(state, beta) == reason
    assert SLIP(HUMAN).stride(state, [beta]).failure == reason


@pytest.mark.parametrize("ground", ["0.1", None, [0.1], np.array([0.1]), object()])
def test_ground_of_a_wrong_type_is_a_value_error(ground):
    with pytest.raises(ValueError, match="ground"):
        SLIP(HUMAN).stride([1.0, 5.0], [1.2], ground=ground)
