"""The d-spoke runner (docs/models.md, "Spoked runner"): the scipy reference (outcome,
landing spoke and next liftoff state), the touchdown search, energy and angular momentum
through touchdown, symmetric gaits and the 2π/d turn, the stiffness action, unit
scaling, properties, inputs and batches."""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

import reference_spoked as ref
from slip_envs.models.base import FAILURES, HasEnergyGradient, HasNominalState, HasStrideBatch, \
    HasWithEnergy
from slip_envs.models.spoked import KAPPA_RANGE, SpokedRunner, SpokedRunnerParams

G = 9.81
UNITS = (1.0, math.sqrt(G), math.sqrt(G))  # natural units of (θ, l̇, θ̇) with l0 = 1 m


def rel_error(x, x_ref, units=UNITS):
    return max(abs(a - b) / max(abs(b), u) for a, b, u in zip(x, x_ref, units))


def _model(d, **kw):
    return SpokedRunner(SpokedRunnerParams(d=d, **kw))


def _compare(d, x, kappa=1.0, ground=0.0, **kw):
    """Model and reference on one stride; returns the model's Stride."""
    m = _model(d, **kw)
    s = m.stride(np.array(x, dtype=float), [kappa], ground=ground)
    out, nxt, t_st, t_fl, spoke, loss = ref.spoked_stride(tuple(x), kappa, ref.Phys(d=d, **kw),
                                                          ground=ground)
    assert s.failure == out, (d, x, kappa, s.failure, out)
    if out is None or out not in ("double_support",) or spoke >= 0:
        assert s.info["spoke"] == spoke or out in ("fell",), (s.info["spoke"], spoke)
    if out is None:
        assert rel_error(s.state, nxt) <= 1e-9, (s.state, nxt)
        assert s.t_stance == pytest.approx(t_st, rel=1e-9)
        assert s.t_flight == pytest.approx(t_fl, rel=1e-9, abs=1e-12)
        E = m.energy(x)
        assert s.info["impact_loss"] == pytest.approx(loss, abs=1e-9 * E)
    return s


@pytest.mark.parametrize("d", [3, 4, 6])
def test_strides_near_gaits_match_scipy_reference(d):
    m = _model(d)
    x0 = m.periodic_symmetric(m.rolling_energy(5.0), branch=1)
    rng = np.random.default_rng(d)
    ok = 0
    for _ in range(6):
        x = x0 * (1 + rng.uniform(-0.04, 0.04, 3))
        s = _compare(d, x, kappa=rng.uniform(0.8, 1.25), ground=rng.uniform(-0.03, 0.03))
        ok += s.ok
    assert ok >= 4


@pytest.mark.parametrize("d,x,kappa,kw,expect,spoke", [
    (6, (1.946, 4.0, 7.0), 1.0, {}, None, 1),  # lands before the apex (hub still rising)
    (6, (1.9, 6.0, 9.0), 1.0, {}, None, 5),  # big hop: spokes pass over, the 5th lands
    (3, (1.9, 6.0, 9.0), 1.0, {}, None, 3),  # the lifted spoke itself, a full turn later
    (6, (1.8, 0.2, 0.3), 1.0, {}, "no_flight", 0),  # falls back onto the same spoke
    (6, (math.pi / 2 + math.pi / 6 + 0.01, 2.0, 4.0), 1.0, {}, "double_support", 1),  # at LO
    (8, (1.85, 1.0, 4.0), 0.5, {}, "double_support", 1),  # a neighbour touches in stance
    (3, (1.85, 2.0, 4.0), 1.0, {"k": 800.0}, "double_support", 1),  # soft: the next one too
    (2, (1.85, 2.0, 8.0), 1.0, {"k": 800.0}, "fell", 1),  # soft, the other spoke up: collapse
    (4, (1.95, 6.0, 0.5), 1.0, {}, "reversed", 1),  # too little spin to vault over
    (4, (2.3, 4.0, 3.0), 1.0, {}, None, 1),
])
def test_events_match_reference(d, x, kappa, kw, expect, spoke):
    s = _compare(d, x, kappa, **kw)
    assert s.failure == expect
    assert s.info["spoke"] == spoke
    if expect is None:
        assert s.ok and np.isfinite(s.state).all()
    else:
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)


def test_touchdown_before_apex_is_found():
    s = _model(6).stride([1.946, 4.0, 7.0], [1.0])
    assert s.ok and s.info["result"].vy_td > 0.0  # the hub was still rising


def test_touchdown_time_is_the_first_root_of_the_tip_height():
    """Independent of both the model and the reference's event finder: a dense scan of
    every tip's closed-form height, then brentq on the first sign change."""
    d, l0 = 6, 1.0
    for x in ([1.946, 4.0, 7.0], [1.9, 6.0, 9.0], [1.94, 2.16, 4.67]):
        th, ld, w = x
        vy = ld * math.sin(th) + l0 * w * math.cos(th)
        y0 = l0 * math.sin(th)

        def tip(t, i):
            return y0 + vy * t - 0.5 * G * t * t - l0 * math.sin(th - 2 * math.pi * i / d + w * t)

        ts = np.linspace(1e-9, 2.0, 200_001)
        first = (math.inf, None)
        for i in range(1, d):
            f = np.array([tip(t, i) for t in ts[::10]])
            j = np.flatnonzero((f[:-1] > 0) & (f[1:] <= 0))
            if j.size:
                a, b = ts[::10][j[0]], ts[::10][j[0] + 1]
                t = brentq(tip, a, b, args=(i,), xtol=1e-15, rtol=1e-15)
                first = min(first, (t, i))
        s = _model(d).stride(x, [1.0])
        assert s.info["spoke"] == first[1]
        if s.ok:
            assert s.t_flight == pytest.approx(first[0], rel=1e-12, abs=1e-14)


def test_lifted_spoke_with_a_tiny_length_rate_lifts_off():
    """Fuzz, seed 0: l_dot = 3e-184 m/s at the liftoff. The lifted spoke's tip starts at the
    ground and rises at l_dot sin θ > 0 (then as t² with l0 sin θ ω² − g > 0); its height
    rate written as vy − l0 ω cos θ was round-off of either sign, and a negative one made
    the stride no_flight at t = 0. The reference: spoke 1 lands, then double_support."""
    p = dict(m=290.84026313056074, k=362550.48420279886, l0=1.707010335487874,
             g=14.124284589960142, r_g=0.0, d=6)
    x, kappa = (1.3704878414063542, 2.980093422243919e-184, 23.044942092750567), 1.2725178032515427
    s = SpokedRunner(SpokedRunnerParams(**p)).stride(x, [kappa])
    out, _, t_st, _, spoke, _ = ref.spoked_stride(x, kappa, ref.Phys(**p))
    assert (s.failure, s.info["spoke"]) == (out, spoke) == ("double_support", 1)
    assert s.t_stance == pytest.approx(t_st, rel=1e-9)


@pytest.mark.parametrize("l_dot", [3.170633426159409e-243, 1e-300, 5e-324])
def test_a_backward_spin_after_a_liftoff_at_a_vanishing_length_rate(l_dot):
    """Fuzz reproducer (l_dot = 3.2e-243 m/s, theta_dot < 0): the lifted spoke's tip
    rises from the ground as l_dot sin θ t + (l0 ω² sin θ − g) t²/2. The safe flight steps
    from the worst curvature grew only like the time since liftoff, the search ran out of
    its 4000 steps and the stride was integration_failed; the reference: the hub lands
    moving backwards, reversed. The flight now agrees with the reference (event, time)
    down to the smallest positive l_dot."""
    p = dict(m=6.221250293958724, k=403.2338845097421, l0=2.2093331701307686,
             g=1.6493161480346359, r_g=0.0, d=6)
    x, kappa = (1.1400193652690764, l_dot, -0.9593059439111034), 1.4239219220296568
    s = SpokedRunner(SpokedRunnerParams(**p)).stride(x, [kappa])
    out, *_ = ref.spoked_stride(x, kappa, ref.Phys(**p))
    assert s.failure == out == "reversed"
    # the same flight at an ordinary length rate lands after the same time to 1e-9:
    # l_dot enters the landing time only linearly
    td = SpokedRunner(SpokedRunnerParams(**p)).stride((x[0], 1e-12, x[2]), [kappa])
    assert td.failure == "reversed"
    assert s.info["result"].vx_td == pytest.approx(td.info["result"].vx_td, rel=1e-9)
    assert s.info["result"].vy_td == pytest.approx(td.info["result"].vy_td, rel=1e-9)


def test_a_spoke_under_the_stance_ground_at_touchdown_is_double_support():
    """Fuzz finding (d = 3, a step up of 7.7 mm): spoke 2 lands at psi = 150.25 deg; the
    spoke 120 deg behind it, which lifted off from the lower ground, then has its tip
    6 mm under the stance ground: two spokes stand at once. The model said
    double_support; the reference's stance events only see tips crossing the ground
    from above and carried on to 'fell'. The reference now checks the tips at the
    touchdown, and the geometry says the same."""
    p = dict(m=7.670857704665182, k=354.6488974698013, l0=0.7915486957232188,
             g=3.0272848048872376, r_g=0.0028137781209634062, d=3)
    x, kappa, ground = (0.6020979423224693, 0.11651149486990167, -5.311739477607824), \
        0.9024370064382238, 0.007729659128973883
    s = SpokedRunner(SpokedRunnerParams(**p)).stride(x, [kappa], ground=ground)
    out, *_ = ref.spoked_stride(x, kappa, ref.Phys(**p), ground=ground)
    assert s.failure == out == "double_support"
    psi = s.info["result"].psi_td % (2 * math.pi)
    l0 = p["l0"]
    tips = [l0 * math.sin(psi) - l0 * math.sin(psi - 2 * math.pi * i / 3) for i in (1, 2)]
    assert min(tips) < -1e-3 * l0  # a tip under the stance ground, not a tie


def test_a_rising_tip_under_the_stance_ground_at_touchdown_is_double_support():
    """Fuzz finding (d = 4, a step up of 0.79 m, 474 rad/s): spoke 1 lands with the
    spoke that lifted off (over the lower ground it left) 0.1 l0 under the stance
    ground and, the body spinning fast, rising. The stance's crossing test saw only tips
    coming down from above, missed it and the stride succeeded. A tip at or under the
    stance ground at the touchdown is double_support at t_stance = 0, as in the
    reference and by the geometry."""
    p = dict(m=0.029826853413568506, k=104.2729599016152, l0=1.6609313631361913,
             g=20.31595755658333, r_g=0.014283825430019277, d=4)
    x, kappa, ground = (1.4099757686845287, 8.615521788755902e-52, 474.5359892825401), \
        10.0, 0.7861034283856033
    s = SpokedRunner(SpokedRunnerParams(**p)).stride(x, [kappa], ground=ground)
    out, _, t_st, *_ = ref.spoked_stride(x, kappa, ref.Phys(**p), ground=ground)
    assert s.failure == out == "double_support"
    assert s.t_stance == t_st == 0.0
    psi = s.info["result"].psi_td
    tips = [math.sin(psi) - math.sin(psi - 2 * math.pi * i / 4) for i in (1, 2, 3)]
    assert min(tips) < -0.1  # [l0]: the spoke 90 deg ahead of the landing one


def test_a_flight_beyond_round_off_is_integration_failed():
    """Fuzz finding: l_dot = 3.4e10 m/s at the liftoff; the flight reaches 1e19 m, where
    the heights' round-off (1e3 m) is larger than the spokes (0.78 m), and the model
    said the hub 'fell' while the closed form said spoke 1 landed, at the same time.
    Neither can be told apart: a flight whose heights pass 1e6 l0 (or whose turn
    passes 1e6 rad) is integration_failed, and fails at once."""
    p = dict(m=21.88147884222459, k=48427.26739245779, l0=0.776208597170402,
             g=39.641819987135314, r_g=0.0, d=8)
    x = (1.2701797745398569, 33694267889.571423, 2061.57464011194)
    s = SpokedRunner(SpokedRunnerParams(**p)).stride(x, [1.0], ground=-0.002150709830845265)
    assert s.failure == "integration_failed"
    assert s.info["result"].refinements == 0
    # an ordinary flight of the same runner still lands
    s = SpokedRunner(SpokedRunnerParams(**p)).stride((x[0], 3.0, 10.0), [1.0])
    assert s.failure != "integration_failed"


def test_touchdown_of_a_body_spinning_backwards_absurdly_fast():
    """Fuzz, seed 0: θ̇ = −5.5e76 rad/s. The hub's and the tips' first-reach times were
    (b + sqrt(b² + 2 a f))/a with b < 0 (0 by cancellation): the flight stalled and the
    stride was integration_failed. Spoke 3 lands when the body has turned back ~0.05 rad;
    the spin's impulse then makes θ̇ < 0 at once: reversed at the touchdown instant."""
    p = SpokedRunnerParams(m=638.3522440304754, k=109540.25540835565, l0=0.10369537065592076,
                           g=2.7132396367043614, r_g=0.0002061942028271951, d=4)
    th, ld, w = 0.9209862792658519, 0.005929359957060475, -5.509779221448634e+76
    s = SpokedRunner(p).stride([th, ld, w], [2.0723634990100455])
    assert (s.failure, s.t_stance, s.info["spoke"]) == ("reversed", 0.0, 3)
    r = s.info["result"]
    # the landing tip is at the ground (closed-form flight) and the impact reverses the body
    t = (r.psi_td - (th - 3 * 2 * math.pi / p.d)) / w  # the spoke's turn: the flight time
    assert 0.0 < t < 1e-77
    y = p.l0 * math.sin(th) + (ld * math.sin(th) + p.l0 * w * math.cos(th)) * t - 0.5 * p.g * t * t
    assert abs(y - p.l0 * math.sin(r.psi_td)) <= 1e-12 * p.l0
    assert r.theta_dot_td < 0.0


# --- energy and momentum ------------------------------------------------------------------
def test_energy_and_angular_momentum_through_touchdown():
    p = SpokedRunnerParams(d=5, r_g=0.3)
    m = SpokedRunner(p)
    I = p.m * p.r_g ** 2
    mu = p.m * p.l0 ** 2 * I / (p.m * p.l0 ** 2 + I)
    x0 = m.periodic_symmetric(m.rolling_energy(6.0), branch=1)
    for f in (0.97, 1.0, 1.04):
        x = x0 * np.array([1.0, 1.0, f])
        s = m.stride(x, [1.0], record=True)
        assert s.ok
        r = s.info["result"]
        psi = r.psi_td
        # closed-form impact facts
        v_th = r.vx_td * math.sin(psi) + r.vy_td * math.cos(psi)
        loss = 0.5 * mu * (v_th / p.l0 - x[2]) ** 2
        E0 = m.energy(x)
        assert s.info["impact_loss"] == pytest.approx(loss, abs=1e-12 * E0)
        assert m.energy(s.state) == pytest.approx(E0 - loss, abs=1e-9 * E0)
        rx, ry = -p.l0 * math.cos(psi), p.l0 * math.sin(psi)
        h_before = p.m * (ry * r.vx_td - rx * r.vy_td) + I * x[2]
        assert (p.m * p.l0 ** 2 + I) * r.theta_dot_td == pytest.approx(h_before, rel=1e-13)
        # flight keeps the energy, stance keeps it (recorded samples, no projection)
        tr = s.trajectory
        fx, fy = tr.foot
        e = []
        for row, ph in zip(tr.q, tr.phase):
            hx, hy, hvx, hvy, _, om = row
            en = 0.5 * p.m * (hvx ** 2 + hvy ** 2) + 0.5 * I * om ** 2 + p.m * G * hy
            if ph == 1:
                en += 0.5 * p.k * (math.hypot(hx - fx, hy - fy) - p.l0) ** 2
            e.append(en)
        e = np.array(e)
        assert np.ptp(e[tr.phase == 0]) <= 1e-12 * E0
        assert np.ptp(e[tr.phase == 1]) <= 1e-9 * E0
        assert e[tr.phase == 0][-1] - e[tr.phase == 1][0] == pytest.approx(loss, abs=1e-9 * E0)


# --- gaits --------------------------------------------------------------------------------
@pytest.mark.parametrize("d", [3, 5, 6])
def test_symmetric_gait_turns_one_spacing_without_loss(d):
    m = _model(d)
    x = m.periodic_symmetric(m.rolling_energy(5.0), branch=1)
    s = m.stride(x, [1.0])
    assert s.ok and s.info["spoke"] == 1
    assert rel_error(s.state, x) <= 1e-9
    r = s.info["result"]
    assert r.psi_td == pytest.approx(math.pi - x[0], abs=1e-9)  # mirror of the liftoff
    turn = (s.state[0] - r.psi_td) + x[2] * s.t_flight  # stance sweep + flight turn
    assert turn == pytest.approx(2 * math.pi / d, rel=1e-9)
    assert s.info["impact_loss"] <= 1e-10 * m.energy(x)


def test_nominal_state_is_a_passive_fixed_point():
    m = SpokedRunner()
    assert isinstance(m, HasNominalState)
    x, u = m.nominal_state()
    assert u.tolist() == [1.0]
    assert rel_error(m.stride(x, u).state, x) <= 1e-9


def test_stiffness_scale_only_changes_the_stance():
    m = SpokedRunner()
    x, _ = m.nominal_state()
    soft, stiff = m.stride(x, [0.8]), m.stride(x, [1.25])
    assert soft.t_flight == stiff.t_flight  # the flight does not depend on the next spoke
    assert soft.t_stance > stiff.t_stance
    # κ = 1 is the parameters' own stiffness
    m2 = SpokedRunner(SpokedRunnerParams(k=20_000.0 * 1.25))
    np.testing.assert_array_equal(m2.stride(x, [1.0]).state, stiff.state)


def test_unit_scaling_leaves_the_dimensionless_map_unchanged():
    a = SpokedRunnerParams(d=5)
    m, l0, g = 3.0, 0.25, 1.62  # a small robot on the Moon
    b = SpokedRunnerParams(d=5, m=m, l0=l0, g=g, k=a.k * (m * g / l0) / (a.m * a.g / a.l0),
                           r_g=a.r_g * l0 / a.l0)
    A, B = SpokedRunner(a), SpokedRunner(b)
    ua = np.array([1.0, math.sqrt(a.g * a.l0), math.sqrt(a.g / a.l0)])
    ub = np.array([1.0, math.sqrt(g * l0), math.sqrt(g / l0)])
    x0 = A.periodic_symmetric(A.rolling_energy(5.0), 1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = x0 * (1 + rng.uniform(-0.03, 0.03, 3))
        ra, rb = A.stride(x, [1.1]), B.stride(x / ua * ub, [1.1])
        assert ra.failure == rb.failure
        if ra.ok:
            np.testing.assert_allclose(rb.state / ub, ra.state / ua, rtol=1e-9, atol=1e-12)


# --- properties, inputs, batches ----------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(th=st.floats(0.05, 3.09), ld=st.floats(0.01, 8.0), w=st.floats(-5.0, 15.0),
       kappa=st.floats(*KAPPA_RANGE), d=st.integers(2, 9), ground=st.floats(-0.2, 0.2))
def test_any_stride_is_a_named_outcome(th, ld, w, kappa, d, ground):
    m = _model(d)
    s = m.stride([th, ld, w], [kappa], ground=ground)
    assert s.failure is None or s.failure in FAILURES
    if s.ok:
        assert np.isfinite(s.state).all() and s.t_stance >= 0 and s.t_flight >= 0
        assert 0 < s.state[0] < math.pi and s.state[1] > 0
        assert m.energy(s.state) + m.params.m * G * ground <= m.energy([th, ld, w]) * (1 + 1e-9)
    else:
        assert np.isnan(s.state).all()


@pytest.mark.parametrize("kwargs", [{"d": 1}, {"d": 2.5}, {"d": True}, {"d": "6"}, {"d": 65},
                                    {"r_g": -1.0}, {"k": math.nan}])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        SpokedRunnerParams(**kwargs)


@pytest.mark.parametrize("state,action", [
    ([1.9, 2.0, 4.0], [0.0]), ([1.9, 2.0, 4.0], [KAPPA_RANGE[1] * 1.01]),
    ([1.9, 2.0, 4.0], [True]), ([1.9, -1.0, 4.0], [1.0]), ([math.pi, 2.0, 4.0], [1.0]),
    ([1.9, 2.0], [1.0]), ([1.9, math.nan, 4.0], [1.0]), ([1.9, 2.0, 4.0], ["1"])])
def test_bad_inputs_raise(state, action):
    with pytest.raises(ValueError):
        SpokedRunner().stride(state, action)
    with pytest.raises(ValueError):  # the same as arrays (the fast path, where they are float)
        SpokedRunner().stride(np.array(state), np.array(action))


def test_fast_path_equals_converted_inputs_and_names_the_fields():
    """float64 arrays (the compiled fast path, fields unpacked by position) and lists
    (converted and checked first) give the same stride, and ``info`` agrees with the
    named ``result`` field by field."""
    model = SpokedRunner()
    x0, _ = model.nominal_state()
    rng = np.random.default_rng(5)
    outcomes = set()
    for i in range(40):
        x = (x0 * (1.0 + rng.uniform(-0.3, 0.3, 3))).tolist()
        kappa = rng.uniform(0.5, 1.5)
        fast = model.stride(np.array(x), np.array([kappa]))
        slow = model.stride(x, [kappa])
        outcomes.add(fast.failure)
        assert fast.failure == slow.failure
        np.testing.assert_array_equal(fast.state, slow.state)
        assert tuple(fast.info["result"]) == pytest.approx(tuple(slow.info["result"]),
                                                           rel=0, abs=0, nan_ok=True)
        r = fast.info["result"]
        m = model.params.m
        assert fast.info["liftoff"] == (r.x_lo, r.y_lo, r.vx_lo, r.vy_lo)
        assert fast.info["spoke"] == r.spoke
        assert fast.info["stride_length"] == r.stride_length or math.isnan(r.stride_length)
        assert fast.info["impact_loss"] == m * r.loss or math.isnan(r.loss)
        assert fast.t_stance == r.t_stance or math.isnan(r.t_stance)
        if fast.ok:
            assert fast.t_flight == r.t_flight
            np.testing.assert_array_equal(fast.state, [r.theta, r.l_dot, r.theta_dot])
            assert fast.info["energy"] == model.energy(fast.state)
    assert None in outcomes and len(outcomes) > 1


def test_batch_rows_equal_single_strides_bit_for_bit():
    m = SpokedRunner()
    assert isinstance(m, HasStrideBatch)
    x0, _ = m.nominal_state()
    rng = np.random.default_rng(3)
    for n in (11, 1100):  # the serial and the parallel kernels
        S = x0 * (1 + rng.uniform(-0.15, 0.15, (n, 3)))
        A = rng.uniform(0.7, 1.4, (n, 1))
        Gr = rng.uniform(-0.03, 0.03, n)
        b = m.stride_batch(S, A, Gr)
        for i in range(0, n, max(1, n // 30)):
            s = m.stride(S[i], A[i], ground=float(Gr[i]))
            assert b.failure[i] == s.failure and b.info["spoke"][i] == s.info["spoke"]
            np.testing.assert_array_equal(b.state[i], s.state)
    with pytest.raises(ValueError, match="row 0"):
        m.stride_batch([[1.9, 2.0, 4.0]], [[20.0]])


def test_abilities():
    m = SpokedRunner()
    assert isinstance(m, HasEnergyGradient) and isinstance(m, HasWithEnergy)
    x = np.array([1.9, 2.0, 4.5])
    h = 1e-5
    fd = [(m.energy(x + h * e) - m.energy(x - h * e)) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(m.energy_gradient(x), fd, rtol=1e-8)
    for i in range(3):
        y = m.with_energy(x, m.energy(x) * 1.01, i)
        assert m.energy(y) == pytest.approx(m.energy(x) * 1.01, rel=1e-13)
    assert pickle.loads(pickle.dumps(m)).stride(x, [1.0]).failure == m.stride(x, [1.0]).failure


def test_recorded_trajectory_turns_the_body_with_the_landing_spoke():
    m = SpokedRunner()
    x, u = m.nominal_state()
    s = m.stride(x, u, record=True)
    tr = s.trajectory
    i = int(np.argmax(tr.phase == 1))
    # at touchdown the body angle minus one spacing is the landing spoke's angle
    assert tr["phi"][i] - tr.spacing * tr.spoke == pytest.approx(s.info["result"].psi_td,
                                                                 abs=1e-12)
    assert tr["phi"][i] == pytest.approx(tr["phi"][i - 1], abs=1e-12)
    assert tr["y"][0] == pytest.approx(m.params.l0 * math.sin(x[0]), rel=1e-14)


def test_spins_beyond_float64_fail_instead_of_hanging():
    """The flywheel's overflow at touchdown (an impact whose speed or energy loss is not
    a float64) ends the spoked stride as integration_failed, never as a stance with an
    infinite rate; finite results otherwise."""
    model = SpokedRunner()
    x0 = np.asarray(model.nominal_state()[0], float)
    outcomes = set()
    for spin in 10.0 ** np.arange(100.0, 309.0, 4.0):
        s = model.stride(np.array([x0[0], x0[1], spin]), [1.0])
        outcomes.add(s.failure)
        assert s.failure in FAILURES or s.failure is None
        if s.ok:
            assert np.all(np.isfinite(s.state))
    assert "integration_failed" in outcomes
