"""The hopper model (slip_envs.models.hopper) against an independent scipy reference,
closed forms and the notes' §4.1 spring hopper."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.models.base import FAILURES, Model
from slip_envs.models.hopper import Hopper, HopperParams

from reference_hopper import reference_impulse, reference_spring


# ---------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [
    {"m": -1.0}, {"m": math.nan}, {"I": 0.0}, {"g": math.inf}, {"contact_time": -0.1},
    {"vertical": "springy"}, {"pitch_control": "pid"}, {"zeta": 1.0}, {"zeta": -0.1},
    {"omega_n": 0.0}, {"l0": -1.0}, {"f": 9.81}, {"f": 5.0}, {"kp": math.nan},
    {"kd": "1"}, {"m": True}, {"vertical": "spring", "f": -1.0},
])
def test_bad_params_raise(kwargs):
    with pytest.raises(ValueError):
        HopperParams(**kwargs)


def test_params_defaults_and_from_period():
    p = HopperParams()
    assert p.vertical == "impulse" and p.m == 1.0 and p.I == 0.5
    assert HopperParams(vertical="spring").omega_n == 30.0
    assert HopperParams(vertical="spring").zeta == 0.15
    q = HopperParams.from_period(0.3, 0.4)
    assert q.contact_time == pytest.approx(0.12) and q.f == pytest.approx(9.81 / 0.4)
    assert q.period == pytest.approx(0.3, rel=1e-14)
    with pytest.raises(ValueError):
        HopperParams.from_period(0.3, 1.0)
    with pytest.raises(ValueError):
        HopperParams.from_period(-1.0, 0.5)
    with pytest.raises(ValueError):
        HopperParams.from_period(0.3, 0.4, vertical="spring")
    with pytest.raises(dataclasses_frozen_error()):
        p.m = 2.0  # type: ignore[misc]


def dataclasses_frozen_error():
    import dataclasses
    return dataclasses.FrozenInstanceError


def test_protocol_and_names():
    for mode, names in (("impulse", ("theta", "theta_dot")),
                        ("spring", ("theta", "theta_dot", "y_dot"))):
        model = Hopper(HopperParams(vertical=mode))
        assert isinstance(model, Model)
        assert model.state_names == names and model.action_names == ("dx",)
        assert model.conserves_energy is False


# ---------------------------------------------------------------------------------
# impulse mode
# ---------------------------------------------------------------------------------
def test_impulse_period_and_liftoff_speed():
    p = HopperParams(m=2.0, f=60.0, contact_time=0.08)
    model = Hopper(p)
    T = 60.0 * 0.08 / (2.0 * 9.81)
    assert model.period == pytest.approx(T, rel=1e-15)
    s = model.stride([0.0, 0.0], [0.0])
    assert s.t_stance == pytest.approx(0.08) and s.period == pytest.approx(T, rel=1e-14)
    assert s.duty_factor == pytest.approx(2.0 * 9.81 / 60.0, rel=1e-13)
    # ẏ at liftoff g(T − α)/2, and the stance impulse balances gravity over a period
    assert model.liftoff_speed == pytest.approx(0.5 * 9.81 * (T - 0.08), rel=1e-14)
    assert s.info["impulse"] == pytest.approx(p.m * p.g * T, rel=1e-14)


def test_impulse_stride_matches_scipy_reference():
    rng = np.random.default_rng(1)
    for _ in range(4):
        m, I = rng.uniform(0.5, 3.0), rng.uniform(0.1, 2.0)
        p = HopperParams(m=m, I=I, f=m * 9.81 * rng.uniform(1.2, 4.0),
                         contact_time=rng.uniform(0.05, 0.3))
        x = rng.normal(0.0, 0.3, 2)
        u = rng.normal(0.0, 0.1)
        got = Hopper(p).stride(x, [u]).state
        np.testing.assert_allclose(got, reference_impulse(p, x, u).state, rtol=1e-10, atol=1e-11)


def test_impulse_continuous_stride_matches_scipy_reference():
    rng = np.random.default_rng(2)
    for kp, kd in ((0.8, 0.3), (2.0, 0.0), (0.0, 0.5), (-0.3, 0.2), (0.0, 0.0)):
        p = HopperParams(f=rng.uniform(15.0, 40.0), contact_time=rng.uniform(0.05, 0.2),
                         pitch_control="continuous", kp=kp, kd=kd)
        x = rng.normal(0.0, 0.3, 2)
        u = rng.normal(0.0, 0.05)
        got = Hopper(p).stride(x, [u]).state
        np.testing.assert_allclose(got, reference_impulse(p, x, u).state, rtol=1e-10, atol=1e-11)


def test_impulse_rejects_uneven_ground_and_bad_inputs():
    model = Hopper()
    with pytest.raises(ValueError, match="flat"):
        model.stride([0.0, 0.0], [0.0], ground=0.1)
    for bad_state in ([0.0], [math.nan, 0.0], [0.0, math.inf], [[0.0, 0.0]], "ab"):
        with pytest.raises(ValueError):
            model.stride(bad_state, [0.0])
    for bad_action in ([0.0, 1.0], [math.nan], np.array([np.inf])):
        with pytest.raises(ValueError):
            model.stride([0.0, 0.0], bad_action)
    # lists, int arrays and scalars are accepted
    a = model.stride([0.1, 0.2], 0.01).state
    b = model.stride(np.array([0.1, 0.2]), np.array([0.01])).state
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------
# spring mode
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("f, state, u, ground", [
    (10.0, (0.1, -0.4, 2.43), 0.02, 0.0),
    (50.0, (-0.05, 0.3, 3.66), -0.01, 0.0),
    (20.0, (0.0, 0.2, 1.5), 0.03, 0.05),
    (8.0, (0.2, 0.0, 1.0), 0.0, -0.1),
])
def test_spring_stride_matches_scipy_reference(f, state, u, ground):
    p = HopperParams(vertical="spring", f=f)
    s = Hopper(p).stride(np.array(state), [u], ground=ground)
    ref = reference_spring(p, state, u, ground)
    assert s.failure is None and ref.failure is None
    np.testing.assert_allclose(s.state, ref.state, rtol=1e-9, atol=1e-10)
    assert s.t_flight == pytest.approx(ref.t_flight, rel=1e-10)
    assert s.t_stance == pytest.approx(ref.t_stance, rel=1e-9)


def test_spring_short_flight_on_flat_ground_matches_scipy_reference():
    """A slow liftoff and a strong actuator (fuzz, seed 0): the flight (7.7 ms) is shorter
    than the reference's first solver step, which once found the touchdown at t = 0 (its
    event function starts at 0 on flat ground) and began the stance rising."""
    p = HopperParams(m=8.170638462567384, I=2.883010042507936, g=19.98899305758716,
                     f=11459.879430936313, vertical="spring", omega_n=8.307659352731227,
                     zeta=0.09127077469125999, l0=2.9037686320945273)
    state = (0.0, -6.622291094904735, 0.07726920551526634)
    s = Hopper(p).stride(np.array(state), [0.0])
    ref = reference_spring(p, state, 0.0)
    assert s.failure is None and ref.failure is None
    assert ref.t_flight == pytest.approx(2.0 * state[2] / p.g, rel=1e-12)  # the parabola
    np.testing.assert_allclose(s.state, ref.state, rtol=1e-9, atol=1e-10)
    assert s.t_stance == pytest.approx(ref.t_stance, rel=1e-9)


def test_spring_continuous_stride_matches_scipy_reference():
    p = HopperParams(vertical="spring", f=20.0, pitch_control="continuous", kp=0.4, kd=0.05)
    state = (0.1, -0.3, 1.4)
    s = Hopper(p).stride(np.array(state), [0.01])
    ref = reference_spring(p, state, 0.01)
    np.testing.assert_allclose(s.state, ref.state, rtol=1e-9, atol=1e-10)
    assert s.t_stance == pytest.approx(ref.t_stance, rel=1e-9)


def test_spring_failures():
    model = Hopper(HopperParams(vertical="spring", f=10.0))
    assert model.stride([0.0, 0.0, 0.0], [0.0]).failure == "no_flight"
    assert model.stride([0.0, 0.0, -1.0], [0.0]).failure == "no_flight"
    s = model.stride([0.0, 0.0, 1.0], [0.0], ground=0.2)  # apex 0.051 m < 0.2 m
    assert s.failure == "no_touchdown" and np.isnan(s.state).all()
    weak = Hopper(HopperParams(vertical="spring", f=0.0))
    s = weak.stride([0.0, 0.0, 0.5], [0.0])  # a passive leg rebounds from 1 m/s, not 0.5
    assert s.failure == "no_liftoff" and np.isnan(s.state).all()
    assert reference_spring(weak.params, (0.0, 0.0, 0.5), 0.0).failure == "no_liftoff"
    assert weak.stride([0.0, 0.0, 1.0], [0.0]).failure is None
    assert reference_spring(weak.params, (0.0, 0.0, 1.0), 0.0).failure is None
    for s in (model.stride([0.0, 0.0, 0.0], [0.0]), weak.stride([0.0, 0.0, 0.5], [0.0])):
        assert s.failure in FAILURES


def test_spring_threshold_force_measured():
    """No hopping below a force f*; measured by bisection on 'still hopping after 300
    strides from the notes' drop (foot 0.3 m above ground)', compared with the closed
    form f* = m g (1 − exp(−ζπ/√(1 − ζ²)))."""
    from slip_envs.analysis.hopper_maps import spring_threshold_force

    v_drop = math.sqrt(2 * 9.81 * 0.3)

    def hops(f: float) -> bool:
        model = Hopper(HopperParams(vertical="spring", f=f))
        x = np.array([0.0, 0.0, v_drop])
        for _ in range(300):
            s = model.stride(x, [0.0])
            if s.failure is not None:
                return False
            x = s.state
        return True

    lo, hi = 0.0, 10.0
    assert not hops(lo) and hops(hi)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not hops(mid) else (lo, mid)
    f_star = spring_threshold_force(HopperParams(vertical="spring"))
    assert f_star == pytest.approx(3.7193, abs=1e-4)
    # just above f* the cycle exists (tiny hops, multiplier ~0.25) and attracts the drop;
    # just below, the drop dies out: the bisection lands on f*
    assert abs(0.5 * (lo + hi) - f_star) < 1e-4 * f_star
    # well below: every starting speed dies out
    for f in (1.0, 3.0, 3.6):
        model = Hopper(HopperParams(vertical="spring", f=f))
        for v0 in (0.1, 1.0, 3.0):
            x = np.array([0.0, 0.0, v0])
            for _ in range(100):
                s = model.stride(x, [0.0])
                if s.failure:
                    break
                x = s.state
            assert s.failure == "no_liftoff", (f, v0)


def test_spring_limit_cycle_notes_41():
    """Notes §4.1 (m = 1, ω_n = 30, ξ = 0.15): a stable limit cycle that
    slip_envs.analysis.find_fixed_point finds, longer than the damped natural period, growing
    with f. Pitch held by the LQR policy so that no multiplier sits at 1 (with Δx = 0
    the pitch drifts: a double multiplier 1)."""
    from slip_envs.agents.hopper_baselines import lqr_pd
    from slip_envs.analysis import find_fixed_point
    from slip_envs.analysis.hopper_maps import spring_limit_cycle

    periods = {}
    for f in (10.0, 20.0, 50.0):
        p = HopperParams(vertical="spring", f=f)
        model = Hopper(p)
        fp = find_fixed_point(model, [0.1, 0.0, 1.0], [0.0], policy=lqr_pd(p))
        assert fp.converged, (f, fp.failure)
        assert abs(fp.state[0]) < 1e-10 and abs(fp.state[1]) < 1e-10
        assert fp.stable and np.max(np.abs(fp.multipliers)) < 1.0
        # the vertical multiplier (pitch and height decouple at zero pitch) agrees with
        # the scan + Brent search of slip_envs.analysis.hopper_maps
        cycle = spring_limit_cycle(p)
        assert fp.state[2] == pytest.approx(cycle.y_dot, rel=1e-10)
        assert fp.jacobian[2, 2] == pytest.approx(cycle.multiplier, abs=1e-6)
        assert 0.0 < cycle.multiplier < 1.0
        s = model.stride(fp.state, [0.0])
        periods[f] = s.period
        # the fixed point is the state the simulation itself settles to
        x = np.array([0.0, 0.0, 2.43])
        for _ in range(200):
            x = model.stride(x, [0.0]).state
        assert x[2] == pytest.approx(fp.state[2], rel=1e-9)
        assert s.period > p.damped_period
    assert periods[10.0] < periods[20.0] < periods[50.0]
    # the notes report ~0.27 s at 10 N and 0.859 s at 50 N (SCS simulation)
    assert periods[10.0] == pytest.approx(0.2554, abs=5e-4)
    assert periods[50.0] == pytest.approx(0.8429, abs=5e-4)
    assert abs(periods[10.0] - 0.27) / 0.27 < 0.06
    assert abs(periods[50.0] - 0.859) / 0.859 < 0.02


# ---------------------------------------------------------------------------------
# trajectories and energy
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [
    {}, {"pitch_control": "continuous", "kp": 0.5, "kd": 0.2},
    {"vertical": "spring", "f": 15.0},
    {"vertical": "spring", "f": 15.0, "pitch_control": "continuous", "kp": 0.5, "kd": 0.2},
])
def test_record_trajectory(kwargs):
    p = HopperParams(**kwargs)
    model = Hopper(p)
    x = np.array([0.05, 0.3, 1.2]) if p.vertical == "spring" else np.array([0.05, 0.3])
    ground = 0.02 if p.vertical == "spring" else 0.0
    s = model.stride(x, [0.01], record=True, ground=ground)
    tr = s.trajectory
    assert tr is not None
    for col in ("x", "y", "theta", "theta_dot", "y_dot", "F", "dx"):
        assert tr[col].shape == tr.t.shape and np.isfinite(tr[col]).all()
    assert (tr["x"] == 0.0).all()
    assert np.all(np.diff(tr.t) >= 0)
    assert tr.events["touchdown"] == pytest.approx(s.t_flight)
    assert tr.events["liftoff"] == pytest.approx(s.period)
    if p.vertical == "spring":
        assert tr.events["touchdown"] < tr.events["max_compression"] < tr.events["liftoff"]
    assert tr.foot == (pytest.approx(tr["dx"][0]), ground)
    # the end of the record is the new section state, the start is the old one
    assert tr["theta"][-1] == pytest.approx(s.state[0], abs=1e-12)
    assert tr["theta_dot"][-1] == pytest.approx(s.state[1], abs=1e-12)
    assert tr["theta"][0] == x[0]
    assert tr["y"][0] == pytest.approx(p.l0) and tr["y"][-1] == pytest.approx(p.l0 + ground)
    # F is zero in flight, and its stance integral is the reported impulse
    st = tr.phase == 1
    assert (tr["F"][~st] == 0.0).all()
    assert np.trapezoid(tr["F"][st], tr.t[st]) == pytest.approx(s.info["impulse"], rel=2e-3)


def test_energy():
    model = Hopper(HopperParams(m=2.0, I=0.4, vertical="spring", l0=0.8))
    E = model.energy([0.1, 2.0, 3.0])
    assert E == pytest.approx(0.5 * 2 * 9 + 0.5 * 0.4 * 4 + 2 * 9.81 * 0.8)
    imp = Hopper()
    assert imp.energy([0.0, 0.0]) == pytest.approx(0.5 * imp.liftoff_speed ** 2 + 9.81)


# --- fuzz regressions: huge actions in continuous spring mode ---------------------------
_HUGE_ACTION_STRIDES = [  # (params, state, action) from the 400,000-stride fuzz on main
    (dict(m=0.5298073015561695, I=4.340822029014036e-06, g=3.911028897320329,
          f=3.534122313835051, omega_n=46.68205004198185, zeta=0.4681106810742108,
          l0=0.1920189242884542, kp=0.009105776170013883, kd=-1.7842703999924623e-05),
     [2.811363609657762e-90, -9.514400238215527e-42, 0.6893993254376308],
     -7.062674270360732e+108),
    (dict(m=0.01837801125707894, I=9.26676258134966, g=29.008566688692696,
          f=31.731987562685422, omega_n=8.485957928538157, zeta=0.3311458765299834,
          l0=8.503855280074964, kp=0.0, kd=9.4687460129646),
     [-0.28688558936821273, 0.0, 13.883315995988697], -1.5270925447441555e+35),
    (dict(m=81.57303319330022, I=27.591585806726556, g=1.9830235533001905,
          f=8534.574488697286, omega_n=98.79379732236158, zeta=0.07573003715990217,
          l0=8.996816807209655, kp=0.0, kd=0.1413224371556251),
     [2.4013180063548805, -5.7162384835095815e-36, 0.9308365618615361],
     2.4151109243416523e+142),
]


@pytest.mark.parametrize("case", range(len(_HUGE_ACTION_STRIDES)))
def test_continuous_spring_huge_action_matches_reference(case):
    """Actions of 1e35..1e142 in continuous spring mode: the Magnus steps used to fail
    (integration_failed at the step bound: expm_affine's scaling followed the huge
    affine column and lost B); the stride now agrees with the independent DOP853
    reference of tests/reference_hopper.py to 1e-9."""
    from reference_hopper import reference_spring, rel_error
    kw, state, u = _HUGE_ACTION_STRIDES[case]
    p = HopperParams(**kw, contact_time=0.1, vertical="spring", pitch_control="continuous")
    s = Hopper(p).stride(state, [u])
    ref = reference_spring(p, state, u)
    assert ref.failure is None and s.failure is None
    assert rel_error(p, s.state, ref.state) < 1e-9
    assert s.info["pitch_steps"] < 500


def test_continuous_spring_huge_action_energy_overflow_fails_fast():
    """An action of 4.5e269 (fuzz: 57 ms strides ending at the step bound): the exact
    pitch is finite but its section energy ½ I θ̇'² overflows, the documented
    integration_failed; it is now reached in a few dozen Magnus steps."""
    p = HopperParams(m=0.20333375580077093, I=0.5452767379243976, g=39.26298240705225, f=0.0,
                     contact_time=0.1, vertical="spring", omega_n=13.539835958505364,
                     zeta=0.05349296222736749, l0=0.5582115170708647,
                     pitch_control="continuous", kp=-0.13893249695843993, kd=0.0)
    s = Hopper(p).stride([0.31646243953330533, 1.3239646381876402, 2.77687650669152],
                         [4.5249682922425675e+269])
    assert s.failure == "integration_failed"
    assert s.info["pitch_steps"] < 100
