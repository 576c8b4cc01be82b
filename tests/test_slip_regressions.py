"""Regressions from the SLIP stride fuzz run (issue 10): strides that came back as
successes, or as the wrong failure, with wrong numbers. Each test compares against the
independent scipy reference (tests/reference_slip.py) or an exact fact, and fails on
the fixed-step kernel that preceded the certified one."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from reference_slip import reference_apex, reference_touchdown, stance_outcome
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown

DEG = math.pi / 180.0
HUMAN = SLIPParams()  # m = 80 kg, k = 20 kN/m, l0 = 1 m, g = 9.81 m/s²
REL = 1e-9  # the accuracy contract [relative]
STANCE_CAP_HALF_PERIODS = 40  # the models' default stance time cap [half periods]


def _check_against_reference(model: SLIP, state, beta, ground=0.0):
    p = model.params
    s = model.stride(np.array(state, dtype=float), np.array([beta]), ground=ground)
    t_cap = STANCE_CAP_HALF_PERIODS * math.pi / p.omega  # the default cap [s]
    ref = reference_apex(state, beta, p.m, p.k, p.l0, p.g, ground=ground, t_cap=t_cap)
    assert s.failure == ref.failure
    if ref.failure is None:
        unit = np.array([p.l0, math.sqrt(p.g * p.l0)])
        err = np.abs(s.state - ref.state) / np.maximum(np.abs(ref.state), unit)
        assert err.max() <= REL, (s.state, ref.state)
    if not math.isnan(ref.t_stance):
        assert s.t_stance == pytest.approx(ref.t_stance, rel=REL, abs=1e-12)
    return s, ref


def test_a_stance_shorter_than_one_step_is_integrated():
    # a flat leg and a 50 m drop: the mass hits the ground 3.2 ms after touchdown
    # (the old kernel said no_flight with t_stance 0)
    s, ref = _check_against_reference(SLIP(HUMAN), [50.0, 5.0], 0.1)
    assert s.failure == "fell"
    assert 3.1e-3 < s.t_stance < 3.3e-3
    assert s.info["stance_end"][1] == pytest.approx(0.0, abs=1e-14)  # at the ground
    # 30 m/s: the true stance is 0.0327 s (the old kernel reported 0)
    s, _ = _check_against_reference(SLIP(HUMAN), [1.0, 30.0], 1.1)
    assert s.failure == "no_flight"
    assert s.t_stance == pytest.approx(0.0327, abs=1e-4)


def test_a_fast_stride_is_accurate():
    # the step ignored the sweep rate v/l0: apex 0.6959 m against the true 0.6845 m
    s, ref = _check_against_reference(SLIP(HUMAN), [1.0, 20.0], 0.3)
    assert s.failure is None
    assert s.state[0] == pytest.approx(0.68454837, abs=1e-8)


def _stance_energy(p: SLIPParams, x, y, vx, vy) -> float:
    """Energy [J] of a stance state relative to the foot (spring included)."""
    stretch = math.hypot(x, y) - p.l0
    return 0.5 * p.m * (vx * vx + vy * vy) + p.m * p.g * y + 0.5 * p.k * stretch**2


def test_energy_is_conserved_at_touchdown_speeds_beyond_omega_l0():
    """The old kernel missed 1e-8 on most strides with touchdown speed >= omega l0.
    Checked over the stance (touchdown to its end, whatever the outcome) and, for the
    successes, apex to apex."""
    model = SLIP(HUMAN)
    p = model.params
    v_unit = p.omega * p.l0  # [m/s]
    rng = np.random.default_rng(10)
    n = 300
    beta = rng.uniform(0.15, 1.5, n)
    speed = v_unit * rng.uniform(1.0, 10.0, n)
    angle = rng.uniform(0.0, 0.3, n)  # of the touchdown velocity below the horizontal
    vx, vy = speed * np.cos(angle), speed * np.sin(angle)
    states = np.column_stack([p.l0 * np.sin(beta) + vy**2 / (2 * p.g), vx])
    stances = successes = 0
    for x, b, vy_td in zip(states, beta, vy):
        s = model.stride(x, np.array([b]))
        if "stance_end" not in s.info:
            continue
        stances += 1
        e_td = _stance_energy(p, -p.l0 * math.cos(b), p.l0 * math.sin(b), x[1], -vy_td)
        e_end = _stance_energy(p, *s.info["stance_end"])
        scale = max(abs(e_td), p.m * p.g * p.l0)
        assert abs(e_end - e_td) <= 1e-9 * scale, (x, b, s.failure)
        if s.failure is None:
            successes += 1
            assert abs(model.energy(s.state) - model.energy(x)) <= 1e-9 * scale
    assert stances == n and successes >= 10
    for x, b in zip(states[:6], beta[:6]):
        _check_against_reference(model, x, b)


def test_stance_time_cap_is_exact():
    # the old kernel overshot the cap by a step (cap 0.05 s -> t_stance 0.066 s)
    model = SLIP(HUMAN, stance_time_cap=0.05)
    s = model.stride([1.0, 5.0], [68 * DEG])
    assert s.failure == "no_liftoff"
    assert s.t_stance == 0.05
    assert np.isnan(s.state).all() and math.isnan(s.t_flight)


@pytest.mark.parametrize("params, state, beta_deg, reason", [
    (HUMAN, [1.0, 1.0], 50.0, "reversed"),
    (SLIPParams(k=500.0), [1.0, 1.0], 80.0, "fell"),
    (HUMAN, [1.4190302330952282, 4.9645294490769650], 23.428384427717640, "reversed"),
])
def test_the_failure_time_is_the_located_event(params, state, beta_deg, reason):
    """t_stance of a failure in stance is the time of the event, located (the old
    kernel reported the end of the step it was noticed in)."""
    s, ref = _check_against_reference(SLIP(params), state, beta_deg * DEG)
    assert s.failure == reason
    x, y, vx, _ = s.info["stance_end"]
    assert (vx if reason == "reversed" else y) == pytest.approx(0.0, abs=1e-12)


def test_a_collapsing_leg_is_fell():
    # a nearly vertical leg and a 5 m drop on a soft spring: the leg shortens to
    # 5 % of l0 while the mass is still 4.9 cm above the foot
    model = SLIP(SLIPParams(k=2000.0))
    s, ref = _check_against_reference(model, [5.0, 0.5], 1.528888888888889)
    assert s.failure == "fell"
    x, y, _, _ = s.info["stance_end"]
    assert math.hypot(x, y) == pytest.approx(0.05 * model.params.l0, rel=1e-12)
    assert y > 0.04


def test_ground_must_be_a_real_number():
    model = SLIP(HUMAN)
    for bad in (True, False, np.bool_(False), "0.1", None, [0.1], 1j):
        with pytest.raises(ValueError, match="ground"):
            model.stride([1.0, 5.0], [1.2], ground=bad)
        with pytest.raises(ValueError, match="ground"):  # False == 0 passed here
            SLIPTouchdown(HUMAN).stride([0.2], [1.2], ground=bad)
    a = model.stride([1.0, 5.0], [1.2], ground=np.float64(0.02))
    b = model.stride([1.0, 5.0], [1.2], ground=0.02)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(model.stride([1.0, 5.0], [1.2], ground=0).state,
                                  model.stride([1.0, 5.0], [1.2]).state)


@pytest.mark.parametrize("state, action", [
    (np.array([1.0 + 0j, 5.0]), np.array([1.2])),
    (np.array(["1.0", "5.0"]), np.array([1.2])),
    (np.array([True, True]), np.array([1.2])),
    (np.array([1.0, 5.0]), np.array([1.2 + 0j])),
    (np.array([1.0, 5.0]), np.array(["1.2"])),
    (np.array([1.0, 5.0]), np.array([True])),
    (np.array([1.0, 5.0], dtype=object), np.array([1.2])),
])
def test_non_real_arrays_are_value_errors(state, action):
    # complex and string arrays reached numba (TypingError); bools gave nonsense
    with pytest.raises(ValueError, match="real"):
        SLIP(HUMAN).stride(state, action)


def _compiled_versions() -> dict[str, int]:
    """Number of compiled versions of every numba kernel the SLIP module uses."""
    modules = {sys.modules[SLIP.__module__]}
    modules |= {sys.modules[obj.py_func.__module__] for obj in vars(modules.copy().pop()).values()
                if isinstance(obj, CPUDispatcher)}
    return {f"{m.__name__}.{name}": len(obj.signatures) for m in modules
            for name, obj in vars(m).items() if isinstance(obj, CPUDispatcher)}


def test_int_arrays_are_converted_without_compiling_new_kernels():
    model = SLIP(HUMAN)
    ref = model.stride(np.array([1.0, 5.0]), np.array([1.0]))
    model.stride([1.0, 5.0], [1.0])  # the conversion path, compiled once
    before = _compiled_versions()
    assert before
    for state, action in [(np.array([1, 5]), np.array([1])),
                          (np.array([1, 5], dtype=np.int32), np.array([1.0])),
                          (np.array([1.0, 5.0], dtype=np.float32), np.array([1], dtype=np.uint8)),
                          ([1, 5], 1)]:
        s = model.stride(state, action)
        np.testing.assert_array_equal(s.state, ref.state)
    assert _compiled_versions() == before


def test_a_hip_moving_away_from_the_foot_is_no_touchdown():
    # foot behind the hip (beta > 90 deg), barely falling: the leg length grows at the
    # touchdown height, so the massless leg never loads (the old kernel: no_flight)
    model = SLIP(HUMAN)
    s = model.stride([1.0, 5.0], [100 * DEG])
    assert s.failure == "no_touchdown"
    assert math.isnan(s.t_stance) and "t_fall" in s.info
    assert stance_outcome(100 * DEG, 5.0, -math.sqrt(2 * 9.81 * (1 - math.sin(100 * DEG))),
                          80.0, 20_000.0, 1.0, 9.81)[0] == "no_touchdown"


def test_a_touchdown_section_stride_ending_with_the_hip_moving_away_is_no_touchdown():
    """Fuzz reproducer: a foot placed behind the hip (beta = 100.8 deg) on the touchdown
    section. The flight after liftoff comes back to the touchdown height with the hip
    moving away from the foot (l_dot = +0.0052 m/s, far from a tie), so no stance begins:
    the stride used to return the next delta as a success. The reference (and the apex
    section, where the same touchdown is checked after the fall) says no_touchdown."""
    p = SLIPParams(m=443.53128037186826, k=2230153.109771555, l0=0.1385607884917461,
                   g=0.9890905147668412)
    model = SLIPTouchdown(p, speed=0.3540652709775223)
    delta, beta = 0.7726639097570519, 1.7592134656049494
    s = model.stride([delta], [beta])
    assert s.failure == "no_touchdown"
    assert math.isnan(s.state[0]) and s.t_stance > 0.0
    ref = reference_touchdown(delta, model.speed, beta, p.m, p.k, p.l0, p.g,
                              t_cap=model.stance_time_cap)
    assert ref.failure == "no_touchdown"
    # the stance itself agrees with the reference's liftoff to 1e-9
    v_unit = math.sqrt(p.g * p.l0)
    units = np.array([p.l0, p.l0, v_unit, v_unit])
    lo = np.array(s.info["stance_end"])
    end = np.array(ref.stance_end)
    assert np.max(np.abs(lo - end) / np.maximum(np.abs(end), units)) < 1e-9
    # the same flight from the apex section: the apex stride's touchdown check agrees
    x, y, vx, vy = lo
    apex = SLIP(p).stride([y + 0.5 * vy * vy / p.g, vx], [beta])
    assert apex.failure == "no_touchdown"


def _short_step_stance(p, apex, beta, event, direction, t_end, atol, max_step):
    """An independent stance for the regressions below: Cartesian equations about the
    foot from the touchdown after a fall from ``apex``, DOP853 at rtol 1e-13 with steps of
    at most ``max_step`` (so that brief events are not stepped over), to the first
    ``event(z)`` crossing in ``direction``."""
    from scipy.integrate import solve_ivp
    w2 = p.k / p.m

    def rhs(t, z):
        r = math.hypot(z[0], z[1])
        a = w2 * (p.l0 - r) / r
        return [z[2], z[3], a * z[0], a * z[1] - p.g]

    def ev(t, z):
        return event(z)
    ev.terminal, ev.direction = True, direction
    vy = -math.sqrt(2 * p.g * (apex[0] - p.l0 * math.sin(beta)))
    return solve_ivp(rhs, (0.0, t_end), [-p.l0 * math.cos(beta), p.l0 * math.sin(beta),
                                         apex[1], vy],
                     method="DOP853", rtol=1e-13, atol=atol, events=ev, max_step=max_step)


def test_a_grazing_liftoff_inside_one_reference_step_is_found():
    """Fuzz finding, against the reference: a nearly vertical leg (beta = pi/2 - 6e-14)
    on a soft spring after a 1e-7 m drop. After one bounce the leg stretches back to l0
    and beyond by only 2e-6 l0 for 1.3 ms, inside one 90 ms DOP853 step, so the
    reference's event finder (and its 32-point scan per step) missed the liftoff and
    carried the stance on with a leg pulling on the mass. The reference now also looks
    for a maximum of l inside a step. Both agree with an integration whose steps are
    limited to 1 ms, which sees the liftoff directly."""
    p = SLIPParams(m=35.10999915832248, k=173.80664018118762, l0=6.670543797761951,
                   g=9.571880688759556)
    x, beta = [6.670543912783274, 0.00022077359771549657], 1.5707963267948355
    s = SLIP(p).stride(x, [beta])
    ref = reference_apex(x, beta, p.m, p.k, p.l0, p.g)
    assert s.failure is None and ref.failure is None
    units = np.array([p.l0, math.sqrt(p.g * p.l0)])
    assert np.max(np.abs(s.state - ref.state) / np.maximum(np.abs(ref.state), units)) < REL
    # independent: Cartesian stance with steps of at most 1 ms, liftoff at l = l0 rising
    sol = _short_step_stance(p, x, beta, lambda z: math.hypot(z[0], z[1]) - p.l0, 1,
                             t_end=100.0, atol=1e-15, max_step=1e-3)
    xl, yl, vxl, vyl = sol.y_events[0][0]
    apex = np.array([yl + 0.5 * vyl ** 2 / p.g, vxl])
    assert s.t_stance == pytest.approx(sol.t_events[0][0], rel=1e-9)
    assert np.max(np.abs(s.state - apex) / np.maximum(np.abs(apex), units)) < 1e-8


def test_a_reversal_just_before_liftoff_is_reversed():
    """Fuzz finding, against the reference: a stiff leg at beta = 49 deg and a slow run.
    vx reaches 0 at t = 0.0670835 s and stays below 0 (down to -1.2e-6 m/s) until the
    liftoff 93 us later; the model said reversed, the reference missed it: in its last
    step the polar equations carried on past the liftoff with the leg pulling, vx came
    back above 0, and no sign change was left at the step's ends. The reference now
    looks for a minimum of vx inside a step. Both agree with an integration of steps of
    at most 10 us."""
    p = SLIPParams(m=127.5851042079072, k=298871.4127990655, l0=0.19664760841042342,
                   g=0.837176645932378)
    x, beta = [0.14869674822004653, 0.26179608975513663], 0.8546621372440846
    s = SLIP(p).stride(x, [beta])
    ref = reference_apex(x, beta, p.m, p.k, p.l0, p.g)
    assert s.failure == ref.failure == "reversed"
    assert s.t_stance == pytest.approx(ref.t_stance, rel=1e-9)
    sol = _short_step_stance(p, x, beta, lambda z: z[2], -1, t_end=1.0, atol=1e-16,
                             max_step=1e-5)
    xs, ys = sol.y_events[0][0][:2]
    assert math.hypot(xs, ys) < p.l0  # still in stance when vx reaches 0
    assert s.t_stance == pytest.approx(sol.t_events[0][0], rel=1e-9)


def test_an_apex_with_nonpositive_speed_is_carried_to_touchdown():
    """vx <= 0 at the apex is integrated through the flight (the old kernel returned
    'reversed' at the apex without a touchdown)."""
    model = SLIP(HUMAN)
    for vx in (0.0, -1.0):  # the hip still approaches the foot: reversed at touchdown
        s = model.stride([1.0, vx], [68 * DEG])
        assert s.failure == "reversed"
        assert s.t_stance == 0.0
        assert s.info["t_fall"] == pytest.approx(math.sqrt(2 * (1 - math.sin(68 * DEG)) / 9.81))
        _check_against_reference(model, [1.0, vx], 68 * DEG)
    # moving backwards and barely falling: the hip moves away from the foot
    s = model.stride([0.93, -5.0], [68 * DEG])
    assert s.failure == "no_touchdown"
    _check_against_reference(model, [0.93, -5.0], 68 * DEG)


@pytest.mark.parametrize("params, state, beta, reason, t_stance", [
    # the leg lifts 0.3 mm above l0 for 16 ms, inside one 43 ms step: liftoff at 0.816 s
    # (the old kernel missed it and ran the stance on to 1.75 s)
    (SLIPParams(m=1.2577252883881573, k=55.78230192104144, l0=1.9127466208849722, g=9.81),
     [1.64539944, 2.29707249], 1.035092876995914, None, 0.8156620218),
    # vx dips to zero within one step: reversed (the old kernel: a success)
    (SLIPParams(m=45.63439468822669, k=736665.4968497937, l0=0.5286601115572537, g=9.81),
     [0.20345382582984223, 28.418215911672174], 0.3950432133064886, "reversed", 0.0211002443),
])
def test_an_event_inside_a_step_is_found_first(params, state, beta, reason, t_stance):
    s, _ = _check_against_reference(SLIP(params), state, beta)
    assert s.failure == reason
    assert s.t_stance == pytest.approx(t_stance, rel=1e-8)


def test_successful_strides_never_report_negative_times():
    """The fuzz run found t_stance ~ -3e-22 on successes: grazing stances, where the
    hip barely approaches the foot, are the shortest; they must come out >= 0."""
    model = SLIP(HUMAN)
    rng = np.random.default_rng(11)
    done = 0
    for _ in range(300):
        beta = rng.uniform(91.0, 170.0) * DEG
        vx = 10 ** rng.uniform(-1, 1.3)
        # touchdown velocity just inside l_dot < 0: |vy| sin(beta) > vx |cos(beta)|
        vy = vx * abs(math.cos(beta)) / math.sin(beta) * (1 + 10 ** rng.uniform(-12, -1))
        s = model.stride([math.sin(beta) + vy * vy / (2 * 9.81), vx], [beta])
        if s.failure is None:
            done += 1
            assert s.t_stance >= 0.0 and s.t_flight >= 0.0
        if not math.isnan(s.t_stance):
            assert s.t_stance >= 0.0
    assert done >= 10
