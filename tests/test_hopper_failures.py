"""Regression tests for the hopper findings (issues 10 and 14): finite energy or a named
failure, bounded pitch integration, non-real input rejected everywhere, the failure
vocabulary of docs/models.md with the first event in time. Each test failed on the
code before the split (see the commit message of the hopper branch)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from reference_hopper import RELATIVE_PITCH_ATOL, reference_spring, rel_error

from slip_envs.models import Hopper, HopperParams
from slip_envs.models._hopper_pitch import MAGNUS_MAX_STEPS
from slip_envs.models.hopper import COLLAPSE_FRACTION, STANCE_CAP_DAMPED_PERIODS

SPRING = HopperParams(vertical="spring", f=20.0)
CONTINUOUS = dict(pitch_control="continuous", kp=0.4, kd=0.05)


# ---------------------------------------------------------------------------------
# energy: finite, or the stride fails
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, state", [
    ({}, [0.0, 1e160]),
    (CONTINUOUS, [0.0, 1e160]),
    ({"vertical": "spring"}, [0.0, 1e160, 1.0]),
    ({"vertical": "spring", **CONTINUOUS}, [0.0, 1e160, 1.0]),
])
def test_energy_overflow_is_integration_failed(kwargs, state):
    """½ I θ̇² overflows for θ̇ = 1e160 rad/s although the state is finite: the rule is
    that a successful stride reports finite numbers only, so this stride fails."""
    s = Hopper(HopperParams(**kwargs)).stride(np.array(state), [0.0])
    assert s.failure == "integration_failed"
    assert np.isnan(s.state).all() and math.isnan(s.t_flight)


@pytest.mark.parametrize("kwargs, state", [({}, [0.0, 1e150]),
                                           ({"vertical": "spring"}, [0.0, 1e150, 1.0])])
def test_huge_but_representable_state_succeeds_with_finite_energy(kwargs, state):
    model = Hopper(HopperParams(**kwargs))
    s = model.stride(np.array(state), [0.0])
    assert s.failure is None
    assert math.isfinite(s.info["energy"]) and s.info["energy"] == pytest.approx(
        0.5 * model.params.I * 1e300, rel=1e-12)


# ---------------------------------------------------------------------------------
# continuous pitch control in spring stance: bounded work, accurate or failed
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kp, kd, f, v", [(3.0, 2.0, 50.0, 20.0), (1.0, 10.0, 100.0, 30.0),
                                          (0.0, 20.0, 100.0, 25.0)])
def test_stiff_continuous_spring_stride_is_bounded_and_accurate(kp, kd, f, v):
    """The fixed-rate RK4 took up to 0.2 s on these strides (200 000 steps per phase).
    The Magnus integrator takes at most MAGNUS_MAX_STEPS per phase and agrees with a
    tight scipy reference (rtol = atol = 1e-13: at 1e-12 DOP853 itself is off by 2e-8
    in θ̇ when kd F/I ~ 1e4 /s makes the pitch rate stiff)."""
    import reference_hopper

    p = HopperParams(vertical="spring", f=f, pitch_control="continuous", kp=kp, kd=kd)
    x = np.array([0.1, -0.3, v])
    s = Hopper(p).stride(x, [0.01])
    assert s.failure is None
    assert 0 < s.info["pitch_steps"] <= 2 * MAGNUS_MAX_STEPS
    old = reference_hopper.RTOL, reference_hopper.ATOL
    reference_hopper.RTOL = reference_hopper.ATOL = 1e-13
    try:
        ref = reference_spring(p, x, 0.01)
    finally:
        reference_hopper.RTOL, reference_hopper.ATOL = old
    assert ref.failure is None
    if kp != 0.0:
        assert rel_error(p, s.state, ref.state) < 1e-9
        return
    # kp = 0: the pitch rate has a closed form, and the reference does not resolve it.
    # In stance d(u + kd θ̇)/dt = −(kd F / I)(u + kd θ̇), so at liftoff
    # θ̇ = −u/kd + (θ̇_td + u/kd) exp(−(kd/I) ∫F dt), with ∫F dt = m (ẏ_lo − ẏ_td) + m g t_s
    # (momentum) and θ̇_td = θ̇_0, ẏ_td = −v (flight on flat ground). Here kd ∫F / I ~ 1800:
    # θ̇ is −u/kd to machine precision, while DOP853 at 1e-13 is off by 4.5e-8 (and by
    # −6.9e-10 at 3e-14: the reference's own error, not the model's).
    u = 0.01
    impulse = p.m * (s.state[2] + v) + p.m * p.g * s.t_stance
    th_dot = -u / kd + (x[1] + u / kd) * math.exp(-kd / p.I * impulse)
    expect = np.array([ref.state[0], th_dot, ref.state[2]])  # θ, ẏ from the reference
    err = np.abs(s.state - expect) / np.maximum(np.abs(expect), reference_hopper.units(p))
    assert err[1] < 1e-12 and err.max() < 1e-9


def test_continuous_spring_beyond_the_step_bound_is_integration_failed():
    """kp = 1e8 m/rad: the stance pitch oscillates at sqrt(F kp / I) ~ 3e5 rad/s, some
    50 000 radians per stance, more than MAGNUS_MAX_STEPS steps can follow to 1e-12. The
    old RK4 capped its step count and returned a wrong success; now the stride fails.
    (kp = 1e6, the case of this test while the bound was 1000 steps, now succeeds in
    ~6300 steps and agrees with the reference to 3e-10.)"""
    p = HopperParams(vertical="spring", f=50.0, pitch_control="continuous", kp=1e8, kd=0.0)
    s = Hopper(p).stride(np.array([0.1, -0.3, 5.0]), [0.01])
    assert s.failure == "integration_failed"
    assert s.info["pitch_steps"] == MAGNUS_MAX_STEPS
    assert 0.0 <= s.t_stance < 0.5 and np.isnan(s.state).all()


# ---------------------------------------------------------------------------------
# non-real input rejected everywhere
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("ground", [True, np.bool_(True), "0.1", 1j, None, [0.1], math.nan,
                                    np.array([0.0, 0.1])])
@pytest.mark.parametrize("vertical", ["impulse", "spring"])
def test_bad_ground_rejected(vertical, ground):
    """ground=True was taken as 1 m in spring mode."""
    model = Hopper(HopperParams(vertical=vertical))
    x = np.zeros(2) if vertical == "impulse" else np.array([0.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="ground"):
        model.stride(x, [0.0], ground=ground)


@pytest.mark.parametrize("bad", [[True, 0.0, 2.0], ["0", 0.0, 2.0], [0.0, 1j, 2.0],
                                 np.array([0, 0, 2], dtype=complex), np.array([True, False, True]),
                                 np.array([0.0, 0.0, 2.0], dtype=object)])
def test_non_real_states_rejected(bad):
    with pytest.raises(ValueError, match="state"):
        Hopper(SPRING).stride(bad, [0.0])


@pytest.mark.parametrize("bad", [[True], np.array([True]), ["0.1"], [1j], np.array([0.1j])])
def test_non_real_actions_rejected(bad):
    for model in (Hopper(), Hopper(SPRING)):
        x = np.zeros(len(model.state_names)) + (0.0 if len(model.state_names) == 2 else 1.0)
        with pytest.raises(ValueError, match="action"):
            model.stride(x, bad)


def test_int_inputs_are_converted():
    for model in (Hopper(), Hopper(SPRING), Hopper(HopperParams(vertical="spring", **CONTINUOUS))):
        n = len(model.state_names)
        xi = np.array([0, 1, 2][:n], dtype=np.int32)
        a = model.stride(xi, np.array([0], dtype=np.int64), ground=0)
        b = model.stride(xi.astype(float), np.array([0.0]), ground=0.0)
        np.testing.assert_array_equal(a.state, b.state)
        assert a.failure == b.failure


@pytest.mark.parametrize("kwargs", [
    {"m": 10 ** 400}, {"kp": 1j}, {"f": "20"}, {"zeta": True}, {"I": np.bool_(True)},
    {"f": 1e200, "contact_time": 1e200},  # T = f α/(m g) overflows
    {"m": 1e-300, "g": 1e-300},  # m g underflows to 0
    {"vertical": "spring", "omega_n": 1e200},  # ω_n² overflows
    {"vertical": "spring", "f": 1e300, "m": 1e-10},  # f/m overflows
])
def test_bad_or_overflowing_params_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        HopperParams(**kwargs)


def test_params_store_floats_and_from_period_checks_types():
    p = HopperParams(m=2, I=np.float32(0.5), f=np.int64(40))
    assert all(type(getattr(p, k)) is float for k in ("m", "I", "f", "g"))
    for bad in ((True, 0.4), (0.3, True), ("0.3", 0.4), (10 ** 400, 0.4)):
        with pytest.raises(ValueError):
            HopperParams.from_period(*bad)


# ---------------------------------------------------------------------------------
# the failure vocabulary, first event in time
# ---------------------------------------------------------------------------------
def test_touchdown_at_rest_is_no_touchdown():
    """The apex exactly at the next touchdown height: the foot meets the ground with
    zero approach speed, a massless leg cannot load (rule b). g = 8, ẏ = 4 gives an
    exact apex 1 m above liftoff."""
    p = HopperParams(vertical="spring", g=8.0)
    s = Hopper(p).stride([0.0, 0.0, 4.0], [0.0], ground=1.0)
    assert s.failure == "no_touchdown" and math.isnan(s.t_stance)
    assert Hopper(p).stride([0.0, 0.0, 4.0], [0.0], ground=1.0 - 1e-9).failure is None


@pytest.mark.parametrize("continuous", [False, True])
def test_leg_collapse_is_fell_at_the_collapse_time(continuous):
    """Landing at 40 m/s compresses a 30 rad/s leg by more than l0: the leg collapses
    (length 5 % of l0) before maximum compression. The old model hopped on with the body
    below the ground."""
    p = HopperParams(vertical="spring", f=20.0, **(CONTINUOUS if continuous else {}))
    x = np.array([0.0, 0.0, 40.0])
    s = Hopper(p).stride(x, [0.0])
    ref = reference_spring(p, x, 0.0)
    assert s.failure == ref.failure == "fell"
    assert s.t_stance == pytest.approx(ref.t_stance, rel=1e-10)
    assert math.isnan(s.info["t_max_compression"]) and np.isnan(s.state).all()
    assert COLLAPSE_FRACTION == 0.05


def test_no_liftoff_stance_time_is_exactly_the_cap():
    weak = Hopper(HopperParams(vertical="spring", f=0.0))
    s = weak.stride([0.0, 0.0, 0.5], [0.0])
    assert s.failure == "no_liftoff"
    cap = STANCE_CAP_DAMPED_PERIODS * weak.params.damped_period
    assert s.t_stance == pytest.approx(cap, rel=1e-15) and s.t_stance == weak.stance_time_cap
    ref = reference_spring(weak.params, (0.0, 0.0, 0.5), 0.0)
    assert ref.failure == "no_liftoff" and ref.t_stance == pytest.approx(cap)
    # known facts are kept: the maximum compression was reached
    assert s.info["t_max_compression"] > 0 and s.info["z_c"] < 0


@pytest.mark.parametrize("v0", [0.0, -1.0])
def test_no_flight_at_the_section(v0):
    s = Hopper(SPRING).stride([0.0, 0.0, v0], [0.0])
    assert s.failure == reference_spring(SPRING, (0.0, 0.0, v0), 0.0).failure == "no_flight"
    assert math.isnan(s.t_stance) and math.isnan(s.t_flight)


def test_touchdown_below_the_apex_on_raised_ground_matches_reference():
    """A raised ground just below the apex: a slow touchdown, the reference agrees."""
    p = SPRING
    v0 = 2.0
    ground = 0.999 * v0 * v0 / (2 * p.g)
    x = np.array([0.1, 0.2, v0])
    s = Hopper(p).stride(x, [0.01], ground=ground)
    ref = reference_spring(p, x, 0.01, ground)
    assert s.failure == ref.failure
    if ref.failure is None:
        assert rel_error(p, s.state, ref.state) < 1e-9


@pytest.mark.parametrize("continuous", [False, True])
def test_record_of_a_failed_stance_runs_to_the_failure_event(continuous):
    """record=True keeps what is known: a no_liftoff stance is drawn up to the cap (the leg
    settling towards its static compression (f/m − g)/ω_n²), a collapse up to the
    collapse; strides without a stance have no trajectory."""
    kw = CONTINUOUS if continuous else {}
    weak = Hopper(HopperParams(vertical="spring", f=0.0, **kw))
    s = weak.stride([0.0, 0.1, 0.5], [0.01], record=True)
    tr = s.trajectory
    assert s.failure == "no_liftoff" and tr is not None
    assert tr.events["no_liftoff"] == pytest.approx(tr.events["touchdown"] + s.t_stance)
    assert tr.t[-1] == pytest.approx(tr.events["no_liftoff"])
    assert "liftoff" not in tr.events and np.isfinite(tr.q).all()
    p = weak.params
    z_eq = -p.g / p.omega_n ** 2
    # after three damped periods the oscillation about z_eq has decayed by e^{-ζ ω_n t}
    decay = math.exp(-p.zeta * p.omega_n * (s.t_stance - s.info["t_max_compression"]))
    assert abs(tr["y"][-1] - (p.l0 + z_eq)) <= 1.01 * decay * abs(s.info["z_c"] - z_eq)
    f = Hopper(HopperParams(vertical="spring", **kw)).stride([0.0, 0.0, 40.0], [0.0], record=True)
    assert f.failure == "fell"
    assert f.trajectory["y"][-1] == pytest.approx(COLLAPSE_FRACTION * p.l0, abs=1e-12)
    assert Hopper(SPRING).stride([0.0, 0.0, -1.0], [0.0], record=True).trajectory is None


def test_impulse_overflowing_pitch_is_integration_failed_as_the_closed_form_says():
    """Fuzz (main, 79 strides): a growing stance pitch (kd a α ~ −2000) whose exact next
    state is ~1e848 (mpmath closed form, 60 digits). The model's integration_failed is
    right; DOP853 had given up near 1e300 and the fuzz adapter took its last step for a
    success. Both references now say integration_failed."""
    import mpmath as mp
    from reference_hopper import closed_form_impulse, reference_impulse
    g = G_FUZZ_OVERFLOW
    p = HopperParams(**g["params"])
    th, om = closed_form_impulse(p, g["state"], g["u"])
    assert abs(th) > mp.mpf(10) ** 400
    assert Hopper(p).stride(g["state"], [g["u"]]).failure == "integration_failed"
    assert reference_impulse(p, g["state"], g["u"]).failure == "integration_failed"


G_FUZZ_OVERFLOW = dict(
    params=dict(m=0.30887683283960415, I=0.0001067701664816204, g=12.106725931247418,
                f=18.43433118745641, contact_time=0.4919144102982541, vertical="impulse",
                l0=0.7321205351479775, pitch_control="continuous",
                kp=-0.023663455192221995, kd=-0.02306623258198753),
    state=[-1.0190036338879018e+21, -12.081464440537653], u=-0.0024058249028699723)


# --- fuzz regressions: a pitch that decays far below one unit, then grows ----------------
G_DECAY_THEN_GROWTH = dict(
    params=dict(m=62.41116066748257, I=0.4326367307645433, g=14.588023378323788,
                f=1980.279078167431, contact_time=0.1, vertical="spring",
                omega_n=14.498546484498618, zeta=0.35369565071171144, l0=3.5696493490388885,
                pitch_control="continuous", kp=281.60758392266825, kd=0.3309188445375325),
    state=[-8.906700466740543e-84, -3.059908665441411, 13.328930218823396], u=0.0)


def _strict_reference(p, state, u: float, method: str):
    """reference_spring with every solve by ``method`` at rtol 1e-12 and a relative pitch
    tolerance (atol 1e-100), without the reference's fallback to an absolute one."""
    import reference_hopper
    from scipy.integrate import solve_ivp

    def solve(fun, t_end, q0, events=None, max_step=math.inf, pitch_atol=None):
        return solve_ivp(fun, (0.0, t_end), q0, method=method, rtol=1e-12,
                         atol=[1e-12, 1e-12, 1e-100, 1e-100] + [math.inf] * (len(q0) - 4),
                         events=events, max_step=max_step)
    old = reference_hopper._solve
    reference_hopper._solve = solve
    try:
        return reference_spring(p, state, u)
    finally:
        reference_hopper._solve = old


def test_pitch_decaying_far_below_a_unit_then_growing_stays_relative():
    """Fuzz (seed 0): a·kd ~ 7000 /s damps the pitch by ~e^-350 in stance, and where the
    leg force turns negative before liftoff (a·kp ~ −1e6 /s²) it grows again by ~1e14.
    The Magnus error test used to allow 1e-12 of a natural unit in absolute terms, so the
    stride returned θ̇' = −292 /s (DOP853 at atol = 1e-12: +765 /s); the exact answer is
    ~1e-66. The test now follows the state's own size below one unit. Checked against
    DOP853 with a pitch atol of 1e-100 (relative, independent of the Magnus steps)."""
    g = G_DECAY_THEN_GROWTH
    p = HopperParams(**g["params"])
    s = Hopper(p).stride(g["state"], [g["u"]])
    assert s.failure is None
    assert abs(s.state[0]) < 1e-60 and abs(s.state[1]) < 1e-60

    ref = _strict_reference(p, g["state"], g["u"], "DOP853")
    assert ref.failure is None
    assert rel_error(p, s.state, ref.state) < 1e-12
    # relative to the tiny state itself, too
    assert np.all(np.abs(s.state[:2] - ref.state[:2]) <= 1e-8 * np.abs(ref.state[:2]))


_STIFF_OR_FAST_PITCH = {  # fuzz (seed 0): integration_failed at the old bound of 1000 steps
    # kp < 0, kd > 0: a·kd up to 1.4e5 /s in stance (stiff), a slowly growing pitch
    "stiff": (dict(m=0.07284690834869216, I=1.656901932780643e-05, g=36.244186907624275,
                   f=0.3356841690519474, omega_n=19.088584614236428, zeta=0.0,
                   l0=0.3723810605887735, kp=-3.856903985350877, kd=0.4205188379681122),
              [0.9886124161006953, -3.6060208753134693, 0.5485349157960435],
              0.00020304960156637136, "Radau"),
    # kp > 0 with a·kp up to 1.4e7 /s²: some 330 radians of pitch oscillation per stance
    "oscillating": (dict(m=431.4164793151457, I=0.011147515786878432, g=15.586666816715672,
                         f=69911.0648965169, omega_n=17.306865514716502,
                         zeta=0.6897978962649444, l0=0.23864596690655185,
                         kp=2.0026218094100634, kd=-4.184400816638442e-05),
                    [0.6908093431887783, -15.57603033400161, 0.5018874792615655],
                    -0.00014327782079875262, "DOP853"),
}


@pytest.mark.parametrize("name", sorted(_STIFF_OR_FAST_PITCH))
def test_stiff_or_fast_stance_pitch_within_the_step_bound(name):
    """These strides need 1700..10000 Magnus steps; the bound was 1000 per phase
    (integration_failed where the pitch is computable). The bound is now MAGNUS_MAX_STEPS
    = 6000 per phase, and the strides agree with an independent scipy integration of
    the full ODE (Radau, implicit, for the stiff one; DOP853 for the oscillating one;
    pitch tolerances relative)."""
    kw, state, u, method = _STIFF_OR_FAST_PITCH[name]
    p = HopperParams(**kw, contact_time=0.1, vertical="spring", pitch_control="continuous")
    s = Hopper(p).stride(state, [u])
    assert s.failure is None
    assert 1000 < s.info["pitch_steps"] <= 2 * MAGNUS_MAX_STEPS
    ref = _strict_reference(p, state, u, method)
    assert ref.failure is None
    assert rel_error(p, s.state, ref.state) < 1e-9


def test_impulse_map_beyond_the_float_range_times_an_exact_zero():
    """kp = 0, kd = −0.98, a α ~ 1e3: the stance flow grows like e^980, beyond the float
    range, so the precomputed pitch map has infinite entries (and its squarings gave
    m11 = 1 + inf·0 = NaN). With θ̇ = 0 and Δx = 0 the pitch never moves: the exact
    next state is (θ, 0) (mpmath closed form); the stride was integration_failed (inf·0 =
    NaN). A nonzero θ̇ still overflows: integration_failed."""
    from reference_hopper import closed_form_impulse
    p = HopperParams(vertical="impulse", f=100.0, I=0.01, contact_time=0.1,
                     pitch_control="continuous", kp=0.0, kd=-0.98)
    h = Hopper(p)
    assert h.pitch_map.m11 == 1.0 and h.pitch_map.m21 == 0.0
    exact = [float(v) for v in closed_form_impulse(p, [0.98, 0.0], 0.0)]
    s = h.stride([0.98, 0.0], [0.0])
    assert s.failure is None and list(s.state) == exact == [0.98, 0.0]
    b = h.stride_batch(np.array([[0.98, 0.0], [0.98, 1.0]]), np.zeros((2, 1)))
    assert list(b.state[0]) == exact and b.code[0] == 0 and b.code[1] != 0
    assert abs(closed_form_impulse(p, [0.98, 1.0], 0.0)[1]) > 10.0 ** 300  # overflows
    assert h.stride([0.98, 1.0], [0.0]).failure == "integration_failed"


def test_stance_pitch_growing_out_of_the_float_range_fails_fast():
    """Fuzz (seed 0): kd < 0 makes the stance pitch grow like exp(∫ a |kd| dt) ~ e^11000;
    the strides spent the whole step bound on trial steps that overflow (57-66 ms in the
    fuzz, integration_failed). A pitch beyond PITCH_OVERFLOW now ends the phase at once."""
    p = HopperParams(m=0.06484545104451923, I=1.5999224657505463e-05, g=10.529162335473583,
                     f=0.0475322949686023, contact_time=0.1, vertical="spring",
                     omega_n=7.672971463555186, zeta=0.11385007358612009,
                     l0=0.73218722349911, pitch_control="continuous", kp=0.0,
                     kd=-0.5293936763955621)
    s = Hopper(p).stride([0.0, 2.8230941396389397, 2.3785981403915066], [0.14369470443106205])
    assert s.failure == "integration_failed"
    assert s.info["pitch_steps"] < MAGNUS_MAX_STEPS // 2


def _bisect(fn, lo, hi, n=120):
    """The sign change of fn in [lo, hi] (fn(lo) < 0 < fn(hi)) by n bisections."""
    for _ in range(n):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if fn(mid) < 0 else (lo, mid)
    return (lo + hi) / 2


def test_near_critically_damped_maximum_compression_model_exact_reference_declines():
    """Fuzz (seed 0, discrete and continuous): ζ = 0.9989 and a slow landing, so the leg
    creeps to maximum compression at its equilibrium (ÿ ~ 0 there). DOP853's event time
    for ẏ = 0 moved by up to 1e-3 s with its atol (θ' off by 4e-3 rad); the model's closed
    form agrees with an mpmath solution of the leg ODE at 40 digits; the reference now
    declines such a maximum compression."""
    import mpmath as mp
    p = HopperParams(m=0.13552240670394203, I=0.0013919762289046748, g=4.503544382279229,
                     f=16.28907435108802, contact_time=0.1, vertical="spring",
                     omega_n=130.4410871486895, zeta=0.9989131094382551,
                     l0=0.4892587724731764, pitch_control="discrete")
    v0 = 0.035750314326482104
    vert = Hopper(p).vertical(v0, 0.0)
    with mp.workdps(40):  # z'' + 2σ z' + ω² z = F_on/m − g by mpmath's ODE solver
        m, g, wn, ze, f = (mp.mpf(x) for x in (p.m, p.g, p.omega_n, p.zeta, p.f))
        sig = ze * wn
        passive = mp.odefun(lambda t, y: [y[1], -wn ** 2 * y[0] - 2 * sig * y[1] - g],
                            0, [mp.mpf(0), -mp.mpf(v0)])
        t_c = _bisect(lambda t: passive(t)[1], mp.mpf(0.01), mp.mpf(0.5))  # ẏ's zero
        z_c = passive(t_c)[0]
        active = mp.odefun(lambda t, y: [y[1], -wn ** 2 * y[0] - 2 * sig * y[1] + f / m - g],
                           0, [z_c, mp.mpf(0)])
        t_r = _bisect(lambda t: active(t)[0], mp.mpf(1e-6), mp.mpf(0.1))
    assert abs(vert.t_c - float(t_c)) < 1e-12
    assert abs(vert.t_stance - float(t_c + t_r)) < 1e-12
    with pytest.raises(RuntimeError, match="near-tangential"):
        reference_spring(p, [-1.1528572707274012, 8.862408750499107, v0], 0.0)


def test_grazing_liftoff_model_exact_reference_declines():
    """Fuzz (seed 0, discrete): a tiny actuator force lifts the hip off at 3e-4 m/s; the
    reference's stance force keeps acting above the touchdown height, so the hip rose
    above it and fell back within one DOP853 step (with the fuzz's relative pitch
    tolerance), and the reference said no_liftoff.
    The model's liftoff agrees with an mpmath solution of the leg ODE (40 digits); the
    reference now declines when the hip peaks above the touchdown height unseen."""
    import mpmath as mp
    p = HopperParams(m=0.4950437159819354, I=0.0026374953931047884, g=0.5215653869110188,
                     f=0.0072741565755287, contact_time=0.1, vertical="spring",
                     omega_n=43.330364478484, zeta=0.1248202560468572, l0=5.909252084985054,
                     pitch_control="discrete")
    v0 = 0.01993614006935708
    vert = Hopper(p).vertical(v0, 0.0)
    assert vert.code == 0 and 0.0 < vert.v_lo < 1e-3
    with mp.workdps(40):
        m, g, wn, ze, f = (mp.mpf(x) for x in (p.m, p.g, p.omega_n, p.zeta, p.f))
        sig = ze * wn
        passive = mp.odefun(lambda t, y: [y[1], -wn ** 2 * y[0] - 2 * sig * y[1] - g],
                            0, [mp.mpf(0), -mp.mpf(v0)])
        t_c = _bisect(lambda t: passive(t)[1], mp.mpf(1e-4), mp.mpf(0.07))
        active = mp.odefun(lambda t, y: [y[1], -wn ** 2 * y[0] - 2 * sig * y[1] + f / m - g],
                           0, [passive(t_c)[0], mp.mpf(0)])
        lo, hi = mp.mpf(vert.t_rise) * 0.999, mp.mpf(vert.t_rise) * 1.001
        assert active(lo)[0] < 0 < active(hi)[0]  # z crosses rest length upward here
        t_r = _bisect(lambda t: active(t)[0], lo, hi)
        v_lo = active(t_r)[1]
    assert abs(vert.t_stance - float(t_c + t_r)) < 1e-12
    assert abs(vert.v_lo - float(v_lo)) < 1e-12 * math.sqrt(p.g * p.l0)
    import reference_hopper
    x, u = [0.12405640137676976, -0.2872357028956748, v0], 0.0429484450147656
    with pytest.raises(RuntimeError, match="grazing liftoff"):  # the fuzz's tolerances
        reference_spring(p, x, u, pitch_atol=reference_hopper.RELATIVE_PITCH_ATOL)
    ref = reference_spring(p, x, u)  # (with other steps DOP853 happens to see it)
    assert ref.failure is None and abs(ref.state[2] - vert.v_lo) < 1e-9 * math.sqrt(p.g * p.l0)


def test_stiff_decay_then_growth_with_kp_zero_matches_the_closed_form():
    """With kp = 0 the stance pitch rate obeys ω' = −a(t) (u + kd ω), so s = u + kd ω
    decays as s(T) = s(0) exp(−kd J/I), J the stance's impulse: here kd J/I ≈ 1088 and the
    liftoff rate is −u/kd to round-off. The damping term makes the leg force strongly
    negative before liftoff, where the pitch equation is anti-damped and multiplies any
    deviation in ω (round-off included) by about e^25. Integrated on (θ, θ̇) the model's θ̇
    was 1.75e-6 rad/s off (the DOP853 reference 2e-3 off: found by the full fuzz); on
    (θ, Δx), where the round-off of the decay is relative to Δx, it is right to 1e-9 (or
    the stride must be integration_failed)."""
    p = HopperParams(m=86.79564015928173, I=0.2083378438736069, g=15.32994418057331,
                     f=414.17298519462355, contact_time=0.1, vertical="spring",
                     omega_n=85.05014437109206, zeta=0.1769536629077763,
                     l0=0.2740724356675366, pitch_control="continuous", kp=0.0,
                     kd=0.13625264259626269)
    x, u = [-0.05547946893828848, 0.0, 11.880391844272944], -0.05656342885523013
    s = Hopper(p).stride(x, [u])
    v_unit = math.sqrt(p.g / p.l0)
    impulse = p.m * (s.state[2] + x[2]) + p.m * p.g * s.t_stance  # J [N s]
    assert p.kd * impulse / p.I > 1000.0  # the decay is complete: ω = −u/kd
    if s.failure is None:
        assert abs(s.state[1] - (-u / p.kd)) <= 1e-9 * max(abs(u / p.kd), v_unit)
    else:
        assert s.failure == "integration_failed"
    # the reference too (it was 2e-3 off on (θ, θ̇); it now redoes such a stance on Δx)
    ref = reference_spring(p, x, u, pitch_atol=RELATIVE_PITCH_ATOL)
    assert ref.failure is None
    assert abs(ref.state[1] - (-u / p.kd)) <= 1e-9 * max(abs(u / p.kd), v_unit)


_DECAY_THEN_GROWTH_WITH_KP = [  # full-length fuzz (seed 0, 1,600 reference strides)
    # (params, state, u, ground): a stiff stance (∫|a| kd dt ~ 600-10,000) whose leg force
    # turns negative before liftoff, where the pitch grows by up to e^300 (θ̇' ~ 1e136)
    (dict(m=0.06111973274722485, I=0.006242246056054753, g=14.228200673301657,
          f=0.9945113952795308, omega_n=77.7763698626996, zeta=0.4298744141670552,
          l0=3.709493665292651, kp=0.2847611523996184, kd=63.578390208998805),
     [-0.19190320834506314, 0.0, 4.6063188072624195], -1.5558796739399443,
     -0.47540943896180443),
    (dict(m=0.9054982108920951, I=3.7046290898582773e-05, g=15.673343366413842, f=0.0,
          omega_n=1638.829318207006, zeta=0.3605526487366421, l0=0.2065556087872834,
          kp=-6.293614843075355e-05, kd=0.17029842308989124),
     [-0.9148706410129688, 7.142588194985929, 0.644776262666809], -0.02040840046377232, 0.0),
    (dict(m=0.9054982108920951, I=3.7046290898582773e-05, g=15.673343366413842, f=0.0,
          omega_n=1638.829318207006, zeta=0.3605526487366421, l0=0.2065556087872834,
          kp=-6.293614843075355e-05, kd=0.17029842308989124),
     [-3.570167967829128e-103, 12.811497710557198, 0.08012733259241335],
     -0.03711973603652728, 0.0),
    (dict(m=0.08734237072801454, I=0.00011977806147503275, g=17.441659638965437,
          f=1.842617630186725, omega_n=1868.8300955860075, zeta=0.42290002803093035,
          l0=0.41601694623863794, kp=0.07901642057399931, kd=0.5480097839755066),
     [4.2863323942136636e-119, -28.378438663453657, 4.479976348513118], 0.0, 0.0),
    (dict(m=0.012813151924418417, I=0.0023949164114247, g=1.7150063356712832,
          f=2.2080937667111164e-05, omega_n=36.770193607021305, zeta=0.25319100913501214,
          l0=1.6522519275062526, kp=-0.001113888167565498, kd=3.608929870783575),
     [0.48904140464301604, 601.2929210123126, 13.900148628937663], 0.0022862248767831286,
     -0.4272220140571509),
    (dict(m=286.2327426704838, I=390.21772857951464, g=1.184608979360155, f=0.376734428883037,
          omega_n=80.26618213300333, zeta=0.4829981555579249, l0=1.4375610551665263,
          kp=0.0004035724898424409, kd=110.10966430167123),
     [-0.19274813609022856, 1.046301189938412e-238, 6.443931296252179],
     0.0012028628483793835, 5.931533404662064e-05),
]


@pytest.mark.parametrize("case", range(len(_DECAY_THEN_GROWTH_WITH_KP)))
def test_stiff_decay_then_growth_with_kp_agrees_with_the_reference(case):
    """kp ≠ 0, so no closed form: the model against DOP853 on (y, ẏ, θ, Δx) with a relative
    pitch tolerance (reference_spring integrates a stance again on the foot placement when
    its ∫|F| |kd| / I dt exceeds 20). The model was 2e-8 to 2e-2 off (natural units,
    relative): its error test held Δx's error to 1e-12 of kd θ̇ while Δx sat on the slow
    manifold far below it, and the negative leg force before liftoff then amplified that
    error by up to e^300. The test now also holds Δx to its own size where the rest of
    the stance can amplify it."""
    params, state, u, ground = _DECAY_THEN_GROWTH_WITH_KP[case]
    p = HopperParams(vertical="spring", pitch_control="continuous", **params)
    s = Hopper(p).stride(state, [u], ground=ground)
    ref = reference_spring(p, state, u, ground, pitch_atol=RELATIVE_PITCH_ATOL)
    assert s.failure is None and ref.failure is None
    assert s.info["pitch_steps"] < 2 * MAGNUS_MAX_STEPS
    assert rel_error(p, s.state, ref.state) < 1e-9
