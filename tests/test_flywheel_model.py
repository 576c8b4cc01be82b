"""Flywheel SLIP (docs/models.md, "Spoked runner"): the scipy reference, the r_g -> 0 limit
(SLIP), the impact law's energy and angular momentum, symmetric gaits, unit scaling,
failures, input validation, batches and recording."""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import reference_spoked as ref
from reference_slip import reference_apex_stride
from slip_envs.models import SLIP, SLIPParams
from slip_envs.models.base import FAILURES, HasEnergyGradient, HasNominalState, HasStrideBatch, \
    HasWithEnergy
from slip_envs.models.flywheel import FlywheelSLIP, FlywheelSLIPParams

DEG = math.pi / 180.0
G = 9.81
UNITS = (1.0, math.sqrt(G), math.sqrt(G))  # natural units of (y, vx, ω) with l0 = 1 m


def rel_error(x, x_ref, units=UNITS):
    """The accuracy contract's measure: max_i |x_i − ref_i| / max(|ref_i|, u_i)."""
    return max(abs(a - b) / max(abs(b), u) for a, b, u in zip(x, x_ref, units))


def random_apexes(n, seed, spin=(0.0, 6.0)):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (np.array([rng.uniform(0.96, 1.10), rng.uniform(3.5, 6.5), rng.uniform(*spin)]),
               rng.uniform(62.0, 76.0) * DEG)


# --- the independent reference ------------------------------------------------------------
@pytest.mark.parametrize("r_g", [0.1, 0.2, 0.4])
def test_next_apex_matches_scipy_reference(r_g):
    model = FlywheelSLIP(FlywheelSLIPParams(r_g=r_g))
    phys = ref.Phys(r_g=r_g)
    compared = 0
    for x, beta in random_apexes(10, seed=int(r_g * 100)):
        s = model.stride(x, [beta])
        out, nxt, t_st, t_fl, loss = ref.flywheel_apex_stride(tuple(x), beta, phys)
        assert s.failure == out, (x, beta)
        assert s.info["impact_loss"] == pytest.approx(loss, rel=1e-9, abs=1e-9 * model.energy(x))
        if out is None:
            assert rel_error(s.state, nxt) <= 1e-9
            assert s.t_stance == pytest.approx(t_st, rel=1e-9)
            assert s.t_flight == pytest.approx(t_fl, rel=1e-9)
            compared += 1
    assert compared >= 5


def test_failures_match_reference():
    """Each failure reached, with the reference's name (first event in time)."""
    cases = [
        (FlywheelSLIPParams(), (0.80, 5.0, 4.0), 68.0, "no_touchdown"),  # apex below l0 sin β
        (FlywheelSLIPParams(), (1.0, 0.5, 0.0), 60.0, "reversed"),  # too slow to vault
        (FlywheelSLIPParams(), (0.87, -1.0, 0.0), 60.0, "no_touchdown"),  # hub recedes (l̇ > 0)
        (FlywheelSLIPParams(), (1.0, -0.2, 0.0), 70.0, "reversed"),  # approaches, moving back
        (FlywheelSLIPParams(k=1_000.0), (1.2, 3.0, 2.0), 75.0, "fell"),  # soft leg collapses
        (FlywheelSLIPParams(k=1_000.0), (1.0, 5.0, 4.0), 68.0, "no_flight"),  # lifts off falling
    ]
    for params, x, beta_deg, name in cases:
        model = FlywheelSLIP(params)
        s = model.stride(np.array(x), [beta_deg * DEG])
        phys = ref.Phys(m=params.m, k=params.k, l0=params.l0, g=params.g, r_g=params.r_g)
        out = ref.flywheel_apex_stride(x, beta_deg * DEG, phys)[0]
        assert s.failure == out == name, (x, beta_deg, s.failure, out)
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)
        if name in ("fell", "reversed", "no_flight"):
            assert s.t_stance >= 0.0  # a stance began
        else:
            assert math.isnan(s.t_stance)


@pytest.mark.parametrize("x,beta_deg", [((1.4495, 6.1166, 6.6216), 63.18),
                                        ((1.8003, 5.402, 3.8815), 74.61)])
def test_refined_steps_still_match_reference(x, beta_deg):
    """Hard landings (high drop, fast): the error estimate halves the step, and the
    result still meets the reference to 1e-9."""
    model = FlywheelSLIP(FlywheelSLIPParams(r_g=0.3))
    s = model.stride(np.array(x), [beta_deg * DEG])
    assert s.ok and s.info["result"].refinements >= 1
    out, nxt, *_ = ref.flywheel_apex_stride(x, beta_deg * DEG, ref.Phys(r_g=0.3))
    assert out is None and rel_error(s.state, nxt) <= 1e-9


def _reference_stance(p, x, beta, ground=0.0):
    """reference_spoked's stance from the apex x: exact fall, then the scipy stance."""
    vy = -math.sqrt(2.0 * p.g * (x[0] - ground - p.l0 * math.sin(beta)))
    phys = ref.Phys(m=p.m, k=p.k, l0=p.l0, g=p.g, r_g=p.r_g)
    return ref.stance(beta, np.array([x[1], vy]), x[2], phys, 1.0, "flywheel")


def test_first_event_in_time_wins_within_one_step():
    """Fuzz, seed 0: a hard landing on a soft leg; the hub's forward speed reaches 0
    (reversed) 6 ms before it reaches the ground (fell), both inside one step. An event
    located later in the step order used to skip the others whose bracket ended after it."""
    p = FlywheelSLIPParams(m=27.315099229438392, k=112.433682070131, l0=5.210145265677957,
                           g=1.2827611636719731, r_g=0.0950194321423295)
    x, beta, ground = (375.75598157976367, 0.8396225299566498, -8.474568204594533), \
        1.325343104051922, -0.15693205186465262
    s = FlywheelSLIP(p).stride(x, [beta], ground=ground)
    out, t_st, _, _ = _reference_stance(p, x, beta, ground)
    assert s.failure == out == "reversed"
    assert s.t_stance == pytest.approx(t_st, rel=1e-9)


def test_stance_shorter_than_its_first_step():
    """Fuzz, seed 0: a flat leg (beta = 176 deg) landing almost tangentially on a body
    spinning at 1200 rad/s: the impact sets the leg turning at 185 rad/s and the
    centrifugal term ends the stance after 1.44 us, well inside the first 1.8 ms step,
    whose end the hub reaches below the ground (it was reported fell): no_flight (the hub
    leaves downward)."""
    p = FlywheelSLIPParams(m=1.299853979094567, k=15086.767265732566, l0=0.1843781106509814,
                           g=4.077732805112471, r_g=0.07846320298972007)
    x, beta = (0.012405389301904466, 0.0, 1203.6430352188984), 3.077617574410354
    s = FlywheelSLIP(p).stride(x, [beta])
    out, t_st, end, _ = _reference_stance(p, x, beta)
    assert out is None and end[3] < 0.0  # a liftoff, moving down
    assert s.failure == "no_flight"
    assert s.t_stance == pytest.approx(t_st, rel=1e-8)


def test_grazing_stance_below_round_off_of_the_leg_length():
    """Fuzz, seed 0: beta = 1.1e-10 (a flat leg) and vx = 0 at the apex: l_dot = -1.8e-11
    m/s at touchdown, and the whole compression (~1e-19 m) is far below the round-off of
    l. The stance ends when the centrifugal term l theta_dot^2 has reversed l_dot, after
    t = 2 |l_dot| / (l0 theta_dot^2 - g sin beta) (its Taylor expansion, exact to
    O(t * rate)); over it theta_dot changes by theta_ddot t. Locating the root of
    l0^2 - l^2 on round-off gave a 13x longer stance and the spin 1.7e-5 off."""
    p = FlywheelSLIPParams(m=0.0160275676879514, k=0.03274351245357677, l0=1.878985266149949,
                           g=1.731982229945901, r_g=1.0284663967211745)
    x, beta = (0.007082567117012864, 0.0, 0.3708141017439545), 1.135335395101324e-10
    s = FlywheelSLIP(p).stride(x, [beta])
    assert s.ok
    l0, g, rg2 = p.l0, p.g, p.r_g ** 2
    vy = -math.sqrt(2.0 * g * (x[0] - l0 * math.sin(beta)))
    l_dot = -x[1] * math.cos(beta) + vy * math.sin(beta)
    th_dot = (l0 * (x[1] * math.sin(beta) + vy * math.cos(beta)) + rg2 * x[2]) / (l0 ** 2 + rg2)
    t = -2.0 * l_dot / (l0 * th_dot ** 2 - g * math.sin(beta))
    th_ddot = (-2.0 * l0 * l_dot * th_dot - g * l0 * math.cos(beta)) / (l0 ** 2 + rg2)
    assert s.t_stance == pytest.approx(t, rel=1e-6)
    assert s.state[2] == pytest.approx(th_dot + th_ddot * t, rel=1e-10)


def test_no_liftoff_at_the_stance_cap():
    model = FlywheelSLIP(stance_time_cap=0.05)
    s = model.stride([1.0, 5.0, 4.4], [68 * DEG])
    assert s.failure == "no_liftoff"
    assert s.t_stance == 0.05


def test_non_finite_numbers_are_integration_failed():
    s = FlywheelSLIP().stride([1.0, 1e200, 0.0], [68 * DEG])  # overflows in stance
    assert s.failure == "integration_failed"


# --- the SLIP limit -----------------------------------------------------------------------
@pytest.mark.parametrize("r_g", [0.0, 1e-6])
def test_small_inertia_is_slip(r_g):
    """r_g = 0 (and r_g -> 0, the difference being O(r_g²)) gives SLIP's outcome and next
    apex to 1e-9. Compared with the SLIP on this branch only where that SLIP is right: apex
    speed > 0 and the hub approaching the foot at touchdown (its known shortcuts are a
    vx <= 0 apex called reversed and a receding hub called no_flight)."""
    fly = FlywheelSLIP(FlywheelSLIPParams(r_g=r_g))
    slip = SLIP(SLIPParams())
    n = 0
    for x, beta in random_apexes(40, seed=7):
        s = fly.stride(x, [beta])
        s0 = slip.stride(x[:2], [beta])
        assert s.failure == s0.failure
        if s.ok:
            assert rel_error(s.state[:2], s0.state) <= 1e-9
            assert s.t_stance == pytest.approx(s0.t_stance, rel=1e-9)
            n += 1
    assert n >= 30


def test_slip_limit_where_old_slip_shortcuts():
    """Where the SLIP on this branch takes a shortcut, the r_g = 0 flywheel agrees with the
    independent reference instead (an apex moving backwards, a hub receding at touchdown)."""
    fly = FlywheelSLIP(FlywheelSLIPParams(r_g=0.0))
    phys = ref.Phys(r_g=0.0)
    for x, beta_deg in [((0.87, -1.0, 0.0), 60.0), ((1.0, -0.2, 0.0), 70.0),
                        ((1.0, 0.0, 0.0), 89.0)]:
        s = fly.stride(np.array(x), [beta_deg * DEG])
        assert s.failure == ref.flywheel_apex_stride(x, beta_deg * DEG, phys)[0]


def test_slip_limit_against_slip_reference():
    fly = FlywheelSLIP(FlywheelSLIPParams(r_g=0.0))
    for x, beta in random_apexes(6, seed=3):
        r = reference_apex_stride(x[:2], beta)
        s = fly.stride(x, [beta])
        if r is None:
            assert s.failure is not None
        else:
            assert rel_error(s.state[:2], r[0]) <= 1e-9


# --- the touchdown impact -----------------------------------------------------------------
def _touchdown(x, beta, l0=1.0):
    """Closed-form fall: hub velocity (vx, vy) at touchdown."""
    drop = x[0] - l0 * math.sin(beta)
    return x[1], -math.sqrt(2 * G * drop)


@pytest.mark.parametrize("r_g", [0.1, 0.3])
def test_touchdown_loses_half_mu_mismatch_squared(r_g):
    """Energy: kept in flight and stance (recorded samples, integrated without the liftoff
    projection), dropping at touchdown by exactly ½ μ_I (v_θ/l0 − ω)²."""
    p = FlywheelSLIPParams(r_g=r_g)
    model = FlywheelSLIP(p)
    I = p.m * r_g ** 2
    mu = p.m * p.l0 ** 2 * I / (p.m * p.l0 ** 2 + I)
    for x, beta in random_apexes(5, seed=11):
        s = model.stride(x, [beta], record=True)
        if not s.ok:
            continue
        vx, vy = _touchdown(x, beta)
        v_th = vx * math.sin(beta) + vy * math.cos(beta)
        loss = 0.5 * mu * (v_th / p.l0 - x[2]) ** 2
        E0 = model.energy(x)
        assert s.info["impact_loss"] == pytest.approx(loss, rel=1e-12, abs=1e-12 * E0)
        assert model.energy(s.state) == pytest.approx(E0 - loss, abs=1e-9 * E0)
        tr = s.trajectory
        fx, fy = tr.foot
        e = []
        for row, ph in zip(tr.q, tr.phase):
            hx, hy, hvx, hvy, _, om = row
            kin = 0.5 * p.m * (hvx ** 2 + hvy ** 2) + 0.5 * I * om ** 2 + p.m * G * hy
            if ph == 1:
                lx, ly = hx - fx, hy - fy
                kin += 0.5 * p.k * (math.hypot(lx, ly) - p.l0) ** 2
            e.append(kin)
        e = np.array(e)
        flight_before = e[tr.phase == 0][: np.argmax(tr.phase == 1)]
        stance = e[tr.phase == 1]
        assert np.ptp(flight_before) <= 1e-12 * E0
        assert np.ptp(stance) <= 1e-9 * E0
        assert flight_before[0] - stance[0] == pytest.approx(loss, abs=1e-9 * E0)


def test_angular_momentum_about_the_foot_is_continuous():
    p = FlywheelSLIPParams(r_g=0.3)
    model = FlywheelSLIP(p)
    I = p.m * p.r_g ** 2
    for x, beta in random_apexes(5, seed=5):
        s = model.stride(x, [beta], record=True)
        vx, vy = _touchdown(x, beta)
        rx, ry = -p.l0 * math.cos(beta), p.l0 * math.sin(beta)
        h_before = p.m * (ry * vx - rx * vy) + I * x[2]
        res = s.info["result"]
        h_after = (p.m * p.l0 ** 2 + I) * res.theta_dot_td
        assert h_after == pytest.approx(h_before, rel=1e-13)
        # the velocity along the leg is kept
        assert res.l_dot_td == pytest.approx(-vx * math.cos(beta) + vy * math.sin(beta), rel=1e-13)
        if s.ok:  # and the recorded first stance sample has that state
            tr = s.trajectory
            i = int(np.argmax(tr.phase == 1))
            hx, hy, hvx, hvy, phi, om = tr.q[i]
            fx, fy = tr.foot
            assert phi == pytest.approx(beta, abs=1e-12)
            assert om == pytest.approx(res.theta_dot_td, rel=1e-12)
            assert (hy - fy) * hvx - (hx - fx) * hvy == pytest.approx(
                p.l0 ** 2 * res.theta_dot_td, rel=1e-12)


def test_impact_example_of_docs():
    """docs/models.md: m = 80, l0 = 1, r_g = 0.2, v_θ = 4, ω = 0: θ̇⁺ = 3.846, ΔE = 24.6 J."""
    from slip_envs.models.flywheel import impact

    beta = 70 * DEG
    # a velocity with v·e_θ = 4 and v·e_l = -1
    e_th = np.array([math.sin(beta), math.cos(beta)])
    e_l = np.array([-math.cos(beta), math.sin(beta)])
    v = 4 * e_th - 1 * e_l
    r = impact(-math.cos(beta), math.sin(beta), v[0], v[1], 0.0, 1.0, 0.04)
    assert r.theta_dot == pytest.approx(4 / 1.04, rel=1e-14)
    assert 80 * r.loss == pytest.approx(0.5 * (80 * 3.2 / 83.2) * 16, rel=1e-14)
    assert round(80 * r.loss, 1) == 24.6 and round(r.theta_dot, 3) == 3.846
    assert r.l_dot == pytest.approx(-1.0, rel=1e-14)


# --- symmetric gaits ----------------------------------------------------------------------
def _symmetric_apex(p, l_mid, w_mid):
    """A symmetric stance built from midstance (θ = π/2, l̇ = 0) with the reference's polar
    equations, independently of the model: liftoff state, its mirror touchdown angle, and
    the apex of the flight that mirrors into it."""
    I = p.m * p.r_g ** 2

    def lo(t, s, *a):
        return s[0] - p.l0
    lo.terminal, lo.direction = True, 1
    sol = solve_ivp(ref._stance, (0, 5), [l_mid, math.pi / 2, 0.0, w_mid], method="DOP853",
                    rtol=1e-13, atol=1e-13, events=lo, args=(p.m, p.k, p.l0, p.g, I))
    l, th, ld, thd = sol.y_events[0][0]
    vx = -ld * math.cos(th) + l * thd * math.sin(th)
    vy = ld * math.sin(th) + l * thd * math.cos(th)
    apex = np.array([l * math.sin(th) + vy ** 2 / (2 * p.g), vx, thd])
    return apex, math.pi - th


@pytest.mark.parametrize("r_g", [0.15, 0.35])
def test_symmetric_matched_gait_is_lossless_fixed_point(r_g):
    p = FlywheelSLIPParams(r_g=r_g)
    model = FlywheelSLIP(p)
    apex, beta = _symmetric_apex(p, 0.91, 5.3)
    s = model.stride(apex, [beta])
    assert s.ok
    assert s.info["impact_loss"] <= 1e-10 * model.energy(apex)
    assert rel_error(s.state, apex) <= 1e-9
    assert model.matched_spin(apex, beta) == pytest.approx(apex[2], rel=1e-9)


def test_nominal_state_is_a_fixed_point():
    model = FlywheelSLIP()
    assert isinstance(model, HasNominalState)
    x, u = model.nominal_state()
    s = model.stride(x, u)
    assert rel_error(s.state, x) <= 1e-10
    assert s.info["impact_loss"] <= 1e-10 * model.energy(x)
    assert model.energy(x) == pytest.approx(80 * G + 0.5 * 80 * 25, rel=1e-12)


# --- scaling ------------------------------------------------------------------------------
def test_unit_scaling_leaves_the_dimensionless_map_unchanged():
    """m, l0, g scaled with k l0/(m g), r_g/l0 and the Froude number held: the map in units
    of l0, sqrt(g l0) and sqrt(g/l0) is the same."""
    a = FlywheelSLIPParams()
    m, l0, g = 2.5, 0.3, 3.7  # another body, another planet
    b = FlywheelSLIPParams(m=m, l0=l0, g=g, k=a.k * (m * g / l0) / (a.m * a.g / a.l0),
                           r_g=a.r_g * l0 / a.l0)
    A, B = FlywheelSLIP(a), FlywheelSLIP(b)
    sa = np.array([a.l0, math.sqrt(a.g * a.l0), math.sqrt(a.g / a.l0)])
    sb = np.array([l0, math.sqrt(g * l0), math.sqrt(g / l0)])
    for x, beta in random_apexes(6, seed=2):
        ra, rb = A.stride(x, [beta]), B.stride(x / sa * sb, [beta])
        assert ra.failure == rb.failure
        if ra.ok:
            np.testing.assert_allclose(rb.state / sb, ra.state / sa, rtol=1e-9, atol=1e-12)
            assert rb.t_stance * math.sqrt(g / l0) == pytest.approx(
                ra.t_stance * math.sqrt(a.g / a.l0), rel=1e-9)


# --- properties ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(y=st.floats(0.2, 3.0), vx=st.floats(-3.0, 12.0), om=st.floats(-20.0, 20.0),
       beta=st.floats(0.05, 3.09), r_g=st.sampled_from([0.0, 0.1, 0.5]),
       ground=st.floats(-0.3, 0.3))
def test_any_stride_is_a_named_outcome(y, vx, om, beta, r_g, ground):
    model = FlywheelSLIP(FlywheelSLIPParams(r_g=r_g))
    s = model.stride([y, vx, om], [beta], ground=ground)
    assert s.failure is None or s.failure in FAILURES
    if s.ok:
        assert np.isfinite(s.state).all() and s.t_stance >= 0 and s.t_flight >= 0
        assert model.energy(s.state) + model.params.m * G * ground <= \
            model.energy([y, vx, om]) * (1 + 1e-9) + 1e-9
    else:
        assert np.isnan(s.state).all()
        assert math.isnan(s.t_stance) or s.t_stance >= 0


# --- inputs, abilities, batches -----------------------------------------------------------
@pytest.mark.parametrize("kwargs", [
    {"m": -1.0}, {"k": 0.0}, {"l0": math.nan}, {"g": math.inf}, {"r_g": -0.1}, {"m": True},
    {"k": "20000"}, {"r_g": 1j}, {"k": 1e300, "m": 1e-300}, {"m": 1e-300, "r_g": 1e-300}])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        FlywheelSLIPParams(**kwargs)


@pytest.mark.parametrize("state,action", [
    ([1.0, 5.0], [1.2]), ([1.0, math.nan, 0.0], [1.2]), ([1.0, 5.0, 0.0], [True]),
    (["1", 5.0, 0.0], [1.2]), ([1.0, 5.0, 0.0], [0.0]), ([1.0, 5.0, 0.0], [math.pi]),
    ([1.0, 5.0, 0.0], [1.2, 0.1]), ([1.0, 5.0, math.inf], [1.2])])
def test_bad_inputs_raise(state, action):
    with pytest.raises(ValueError):
        FlywheelSLIP().stride(state, action)
    with pytest.raises(ValueError):  # the same as arrays (the fast path, where they are float)
        FlywheelSLIP().stride(np.array(state), np.array(action))


def test_fast_path_equals_converted_inputs_and_names_the_fields():
    """float64 arrays (the compiled fast path, fields unpacked by position) and lists
    (converted and checked first) give the same stride, and ``info`` agrees with the
    named ``result`` field by field."""
    model = FlywheelSLIP()
    rng = np.random.default_rng(3)
    outcomes = set()
    for _ in range(60):
        x = [rng.uniform(0.85, 1.1), rng.uniform(-0.5, 7), rng.uniform(0, 6)]
        beta = rng.uniform(55, 80) * DEG
        fast = model.stride(np.array(x), np.array([beta]))
        slow = model.stride(x, [beta])
        outcomes.add(fast.failure)
        assert fast.failure == slow.failure
        np.testing.assert_array_equal(fast.state, slow.state)
        assert tuple(fast.info["result"]) == pytest.approx(tuple(slow.info["result"]),
                                                           rel=0, abs=0, nan_ok=True)
        r = fast.info["result"]
        m = model.params.m
        assert fast.info["liftoff"] == (r.x_lo, r.y_lo, r.vx_lo, r.vy_lo)
        assert fast.info["stride_length"] == r.stride_length or math.isnan(r.stride_length)
        assert fast.info["t_fall"] == r.t_fall or math.isnan(r.t_fall)
        assert fast.info["impact_loss"] == m * r.loss or math.isnan(r.loss)
        assert fast.info["energy"] == m * r.energy or math.isnan(r.energy)
        assert fast.t_stance == r.t_stance or math.isnan(r.t_stance)
        if fast.ok:
            assert fast.t_flight == r.t_flight
            np.testing.assert_array_equal(fast.state, [r.y, r.vx, r.omega])
    assert None in outcomes and len(outcomes) > 1


def test_bad_ground_raises():
    for ground in (math.nan, True, "0"):
        with pytest.raises(ValueError):
            FlywheelSLIP().stride([1.0, 5.0, 0.0], [1.2], ground=ground)


def test_batch_rows_equal_single_strides_bit_for_bit():
    model = FlywheelSLIP()
    assert isinstance(model, HasStrideBatch)
    rng = np.random.default_rng(0)
    for n in (17, 1100):  # the serial and the parallel kernels
        S = np.column_stack([rng.uniform(0.85, 1.1, n), rng.uniform(-0.5, 7, n),
                             rng.uniform(0, 6, n)])
        A = rng.uniform(55, 80, (n, 1)) * DEG
        Gr = rng.uniform(-0.05, 0.05, n)
        b = model.stride_batch(S, A, Gr)
        assert len(b) == n and b.ok.sum() > n // 3
        for i in range(0, n, max(1, n // 40)):
            s = model.stride(S[i], A[i], ground=float(Gr[i]))
            assert b.failure[i] == s.failure
            np.testing.assert_array_equal(b.state[i], s.state)
            if s.ok:
                assert b.t_stance[i] == s.t_stance and b.t_flight[i] == s.t_flight
                assert b.info["energy"][i] == s.info["energy"]
    with pytest.raises(ValueError, match="row 1"):
        model.stride_batch([[1, 5, 0], [1, 5, 0]], [[1.2], [4.0]])


def test_abilities_energy_gradient_and_with_energy():
    model = FlywheelSLIP()
    assert isinstance(model, HasEnergyGradient) and isinstance(model, HasWithEnergy)
    x = np.array([1.0, 5.0, 3.0])
    h = 1e-4  # central differences of a quadratic are exact up to round-off
    fd = [(model.energy(x + h * e) - model.energy(x - h * e)) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(model.energy_gradient(x), fd, rtol=1e-9)
    for i in range(3):
        y = model.with_energy(x, 1900.0, i)
        assert model.energy(y) == pytest.approx(1900.0, rel=1e-14)
    with pytest.raises(ValueError):
        model.with_energy(x, 10.0, 1)


def test_pickle_round_trip():
    model = FlywheelSLIP(FlywheelSLIPParams(r_g=0.3), stance_time_cap=1.0)
    clone = pickle.loads(pickle.dumps(model))
    x = np.array([1.0, 5.0, 3.0])
    np.testing.assert_array_equal(clone.stride(x, [1.2]).state, model.stride(x, [1.2]).state)


def test_recorded_trajectory_is_continuous():
    model = FlywheelSLIP()
    x, u = model.nominal_state()
    s = model.stride(x, u, record=True, ground=-0.03)
    tr = s.trajectory
    assert tr.names == ("x", "y", "vx", "vy", "phi", "omega")
    i_td = int(np.argmax(tr.phase == 1))
    i_lo = len(tr.phase) - int(np.argmax(tr.phase[::-1] == 1))
    for i in (i_td, i_lo):  # positions and body angle continuous at both events (the
        # stance samples are integrated apart from the stride: they agree to its accuracy)
        assert tr["x"][i] == pytest.approx(tr["x"][i - 1], abs=1e-9)
        assert tr["y"][i] == pytest.approx(tr["y"][i - 1], abs=1e-9)
        assert tr["phi"][i] == pytest.approx(tr["phi"][i - 1], abs=1e-9)
    assert tr.t[-1] == pytest.approx(s.period, rel=1e-12)
    assert tr["y"][-1] + 0.03 == pytest.approx(s.state[0], rel=1e-12)  # apex over new ground
    assert tr["vy"][-1] == pytest.approx(0.0, abs=1e-12)


def test_spins_beyond_float64_fail_instead_of_hanging():
    """Fuzz reproducer: at ω = 4.2e164 rad/s the impact's speed and energy loss overflow;
    the stance then had an infinite rate, its RK4 sub-step count was int(NaN) and the
    stride never returned (the fuzz's workers hung in stride_batch). Such a stride is
    now integration_failed at once; below the overflow a stride succeeds with a finite
    state that matches the closed form of its flight."""
    model = FlywheelSLIP(FlywheelSLIPParams(m=0.10265599436974188, k=6.123317588846334,
                                            l0=1.2094092491332753, g=2.4578146720719376,
                                            r_g=0.002180082589939846))
    beta = np.array([1.384209892989789])
    x = np.array([95.44152103890565, -9.715107431443161e-05, 4.227172347795855e+164])
    s = model.stride(x, beta, ground=-8.191726731084592e-06)
    assert s.failure == "integration_failed"
    b = model.stride_batch(x[None, :], beta[None, :], np.array([-8.191726731084592e-06]))
    assert b.failure[0] == "integration_failed"
    outcomes = set()
    for omega in 10.0 ** np.arange(100.0, 309.0, 4.0):
        s = model.stride(np.array([x[0], x[1], omega]), beta)
        outcomes.add(s.failure)
        assert s.failure in FAILURES or s.failure is None
        if s.ok:
            assert np.all(np.isfinite(s.state))
            # ballistic rise from liftoff to the apex: y = y_lo + vy_lo² / (2 g)
            y_lo, vy_lo = s.info["liftoff"][1], s.info["liftoff"][3]
            assert s.state[0] == pytest.approx(y_lo + 0.5 * vy_lo ** 2 / model.params.g,
                                               rel=1e-12)
    assert None in outcomes and "integration_failed" in outcomes


@pytest.mark.parametrize("x, beta, params", [
    ([0.15860387783596772, 42.61510940819165, 1.3644789347491969e+155], 0.8146405735553741,
     dict(m=133.11810290383133, k=152505.1498059894, l0=0.21426714002027686,
          g=11.961100255924404, r_g=0.018649899800027462)),
    ([26.70409910241627, 20.142329392806303, 7.469375837161077e+153], 0.0018199084590221292,
     dict(m=897.9754389789856, k=1534716.4605706949, l0=1.5447618344034295,
          g=6.273602739521399, r_g=0.5433529047718405)),
])
def test_energies_overflowing_in_joules_fail(x, beta, params):
    """Fuzz reproducers: the kernel works per unit mass, where these strides stay finite;
    times the mass, the impact loss (and the energy) overflow float64. They were
    successes with info["impact_loss"] = inf; a number became infinite, so they are
    integration_failed, in stride and in stride_batch alike."""
    model = FlywheelSLIP(FlywheelSLIPParams(**params))
    p = model.params
    # the loss the impact law predicts is beyond float64 in joules: ½ m r_g² ω² alone
    # (the spin's energy, which the locked impact mostly loses) overflows
    with np.errstate(over="ignore"):
        assert 0.5 * p.m * p.r_g ** 2 * np.float64(x[2]) ** 2 == np.inf
    s = model.stride(np.array(x), np.array([beta]))
    assert s.failure == "integration_failed"
    assert np.all(np.isnan(s.state))
    b = model.stride_batch(np.array([x, x]), np.array([[beta], [beta]]))
    assert list(b.failure) == ["integration_failed"] * 2
    assert np.all(np.isnan(b.state))
    # a spin 1e150 times slower gives finite numbers in joules as well
    s = model.stride(np.array([x[0], x[1], x[2] * 1e-150]), np.array([beta]))
    if s.ok:
        assert math.isfinite(s.info["impact_loss"]) and math.isfinite(s.info["energy"])


@pytest.mark.parametrize("r_g", [0.0, 0.9110403341645711])
def test_a_barely_lifting_vertical_bounce_is_a_success(r_g):
    """Fuzz reproducer: a vertical leg (beta = pi/2 + 3e-14) after a 9e-7 m drop, soft
    leg, no spin. The liftoff's kinetic energy is 1e-12 of the total, so the round-off
    energy error (1e-12 relative) needed a 2.3e-6 relative change of the small speed to
    be projected away; the check on that change said integration_failed. The energy
    error is now checked relative to the energy (max(|E|, g l0)), and so small a
    velocity is kept as integrated. r_g = 0 must give SLIP's next apex (and SLIP's
    reference's), any r_g the reference's; the reference had to learn to find this
    grazing liftoff (the leg at l0 for a millisecond inside one of its steps)."""
    p = dict(m=939.180889913609, k=3027.63992483531, l0=6.260425563299396,
             g=0.8154823942248123)
    x, beta = [6.260426434643106, 0.0005594748020599742, 0.0], 1.5707963267949194
    model = FlywheelSLIP(FlywheelSLIPParams(r_g=r_g, **p))
    s = model.stride(np.array(x), np.array([beta]))
    assert s.failure is None
    units = (p["l0"], math.sqrt(p["g"] * p["l0"]), math.sqrt(p["g"] / p["l0"]))
    out, nxt, t_st, _, _ = ref.flywheel_apex_stride(x, beta, ref.Phys(r_g=r_g, **p))
    assert out is None
    assert rel_error(s.state, nxt, units) < 1e-9
    assert s.t_stance == pytest.approx(t_st, rel=1e-8)
    if r_g == 0.0:
        slip = reference_apex_stride(x[:2], beta, p["m"], p["k"], p["l0"], p["g"])
        assert rel_error(s.state[:2], slip[0], units[:2]) < 1e-9
