"""SLIPPER strides you can trust: regressions for the fuzz run's wrong successes, and the
accuracy contract against the independent scipy reference (tests/reference_slipper.py).

Every regression below came back from the former kernel as a wrong answer (the old value
is noted); the reference decides what is right. The sweep checks the contract over mass
ratios m_f/m_b from 1e-3 to 1e3, touchdown speeds up to 10 omega l0 (omega = sqrt(k/M)) and
fast spins: the same outcome name, the next state to 1e-9 relative in the natural units,
and energy to 1e-9 relative to max(|E|, M g l0) when no hip torque acts.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import reference_slipper as R
from slip_envs.models.slipper import SLIPPER, SLIPPERParams, SLIPPERTouchdown

MATCH = 1e-9  #: the accuracy contract (relative, natural units)
ENERGY_TOL = 1e-9  #: relative to max(|E|, M g l0)
#: flights turning the body more than this [rad] are compared with the reference at
#: rtol = atol = 1e-14 (at 1e-12 its own phi error, amplified by the spin, nears 1e-9)
FAST_TURN = 5.0


def _energy_error(model, x0, x1) -> float:
    p = model.params
    E0 = model.energy(x0)
    return abs(model.energy(x1) - E0) / max(abs(E0), p.total_mass * p.g * p.l0)


def _reference(p, x, a, section="apex", velocity="hip", tight=False):
    old = R.RTOL
    try:
        if tight:
            R.RTOL = R.ATOL = 1e-14
        if section == "apex":
            return R.reference_apex_stride(p, x, a)
        return R.reference_touchdown_stride(p, x, a, velocity=velocity)
    finally:
        R.RTOL = R.ATOL = old


def _agrees(p, model, x, a, section="apex", velocity="hip"):
    s = model.stride(x, a)
    ref = _reference(p, x, a, section, velocity)
    assert s.failure == ref["failure"]
    if s.ok:
        if abs(x[3]) * s.t_flight > FAST_TURN:
            ref = _reference(p, x, a, section, velocity, tight=True)
        kind = "apex" if section == "apex" else "touchdown"
        assert R.rel_error(p, s.state, ref["state"], kind) <= MATCH
        if p.hip_mode == "none":
            assert _energy_error(model, x, s.state) <= ENERGY_TOL
    return s, ref


# --- regressions: wrong successes and hidden outcomes of the former kernel -------------------
def test_light_hip_mass_spring_mode_is_resolved():
    """The hip's own spring mode sqrt(k/m_f) was ignored: ok with (1.47, 4.95, 0.50,
    -17.97) and a -5 % energy error; the reference gives (0.704, 6.58, -1.07, -14.93)."""
    p = SLIPPERParams(m_f=0.6, I=0.266328)
    s, ref = _agrees(p, SLIPPER(p), [0.55, 6.93, 0.0, 0.0], [1.1517])
    assert s.ok
    assert np.allclose(s.state, [0.704, 6.58, -1.07, -14.93], atol=5e-3)


def test_light_hip_wrong_huge_apex_is_no_flight():
    """The former kernel returned ok with an apex 73,853 m high; the reference: no_flight."""
    p = SLIPPERParams(m_f=0.0056912385120647365, m_b=1.0, r_c=0.8757677241829298, I=0.0,
                      k=58.96694758897947, l0=1.0, g=1.0)
    s, _ = _agrees(p, SLIPPER(p), [1.432902977767669, 0.2491318957998851,
                                   1.3242632981954419, -26.992898366798975],
                   [1.867501902310516])
    assert s.failure == "no_flight"


def test_fast_spinning_body_strike_in_flight_is_found():
    """The flight scan missed a brief body strike of a fast-spinning body: ok; truth:
    fell."""
    p = SLIPPERParams(m_f=1455.3954705298856, m_b=249.79642891006768, r_c=0.2707793932744846,
                      I=0.0, k=320017.4981881017, l0=0.2339975823122621, g=1.2202644857388794)
    s, _ = _agrees(p, SLIPPER(p), [0.34123190827643746, 0.5343584372351705,
                                   2.662119604947283, 23.382126045090875],
                   [1.6242675703111782])
    assert s.failure == "fell"


@pytest.mark.parametrize("params,state,beta,truth", [
    # the former kernel: integration_failed
    (dict(m_f=0.19328037881214888, I=0.14324359098043352),
     [0.5151634206749339, 6.802842108200891, 0.23164509685821183, -0.6019847693086753],
     1.1232809597812765, None),
    (dict(m_f=0.006828614990748725, m_b=1.0, r_c=0.8613675202196124, I=0.00244682975898857,
          k=16.494525139683038, l0=1.0, g=1.0),
     [1.9036175858471764, 4.897391256941201, -0.37230671422827016, 5.320989910077652],
     1.3003497011055702, "no_flight"),
    # the former kernel: fell (judged at a step's end, after the real liftoff)
    (dict(m_f=0.06808508267533263, I=0.0827555296400026),
     [0.6660331864769106, 6.414780394809334, -0.18750526784784094, -1.6866255979327334],
     1.155966436593909, "no_flight"),
    # the former kernel: reversed (the later of two failures in one step)
    (dict(m_f=0.18772680939583122, I=0.25380819105374547),
     [0.6797637643613421, 7.639280672217993, 0.20418231225447364, -1.4336890953249788],
     1.1043296779125304, "fell"),
])
def test_hidden_and_misordered_outcomes(params, state, beta, truth):
    p = SLIPPERParams(**params)
    s, _ = _agrees(p, SLIPPER(p), state, [beta])
    assert s.failure == truth


@pytest.mark.parametrize("params,state,beta", [
    (dict(m_f=0.8407171510320949, m_b=0.01733970928546972, r_c=0.0006196807921047129,
          I=0.00028423079834245503, k=47.72257780406036, l0=0.21895236267785148,
          g=2.7517954544198533),
     [0.08307152783744112, 6.495834781455287e-05, 1.375205505007413, 8.976762245705324e-289],
     0.19223545635383077),
    (dict(m_f=0.020397288721132764, m_b=0.05665906143925669, r_c=1.8762268599925587,
          I=0.038382082210687646, k=14.346793469387473, l0=3.306537893255119,
          g=17.814160782260938, hip_mode="p", hip_gain=7.262593096356267),
     [1.6785632162011785, 6.077957263057423, 1.751318952363973e-232, 2.5197531762287966e-259],
     1.1807123800937898),
])
def test_subnormal_pendulum_rates_are_strides_like_any_other(params, state, beta):
    """phi_dot ~ 1e-260: rho omega^2 underflows to 0 in the flight's curvature test (the
    former kernel: ZeroDivisionError, which also aborted whole stride_batch calls). The
    reference decides; the batch agrees with the single stride."""
    p = SLIPPERParams(**params)
    model = SLIPPER(p)
    s, _ = _agrees(p, model, state, [beta])
    b = model.stride_batch(np.array([state, state]), np.array([[beta], [beta]]))
    assert b.failure == [s.failure, s.failure]


def test_an_event_just_after_touchdown_has_its_own_small_positive_time():
    """beta = pi - 8.9e-16: the leg angle reaches pi (fell) (pi - beta) / theta_dot =
    1.8e-17 s after touchdown. The event is located from the step's start, not by Newton
    trials far beyond it (the former kernels: -3.7e-17 s, a negative time, then 0.0, a
    cancellation hh - (hh - t*)). Checked against the closed-form touchdown."""
    p = SLIPPERParams(m_f=1.7784844295155595, m_b=7.670857704665182, r_c=0.31013038988568725,
                      I=0.08169825821258125, k=1089.873739906012, l0=0.7915486957232188,
                      g=3.0272848048872376)
    state, beta = [1.2918548593337082, 7.213994674696378e-137, 0.0, 363.6514737285203], \
        3.1415926535897922
    s, ref = _agrees(p, SLIPPER(p), state, [beta])
    # closed-form flight to the touchdown, then theta_dot there
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    y, vx, ph0, w = state
    def hip(t):
        return y - 0.5 * p.g * t * t + rho_f * np.cos(ph0 + w * t) - p.l0 * math.sin(beta)
    grid = np.linspace(0.0, 1.0, 200_001)  # 0.0018 rad of pendulum turn per cell
    i = int(np.argmax(hip(grid) <= 0.0))
    t_td = brentq(hip, grid[i - 1], grid[i], xtol=1e-15)
    ph = ph0 + w * t_td
    vxf = vx + rho_f * w * math.cos(ph)
    vyf = -p.g * t_td - rho_f * w * math.sin(ph)
    thd = (vxf * math.sin(beta) + vyf * math.cos(beta)) / p.l0
    assert s.failure == "fell" and s.t_stance > 0.0
    assert s.t_stance == pytest.approx((math.pi - beta) / thd, rel=1e-6)


def test_apex_with_backward_speed_is_integrated_to_touchdown():
    """vx <= 0 at an apex: integrated like any other (no shortcut); with beta = 1.7 the
    foot is behind the hip, the leg loads, and the COM moves backward at touchdown:
    reversed at the touchdown instant (the former kernel: a completed stride)."""
    p = SLIPPERParams()
    s, ref = _agrees(p, SLIPPER(p), [1.0, 0.0, 0.0, 0.0], [1.7])
    assert s.failure == "reversed" and s.t_stance == 0.0
    # the hip moving away from the foot at touchdown: no loaded stance begins
    s2, _ = _agrees(p, SLIPPER(p), [1.0, 9.0, 0.0, 0.0], [2.0])
    assert s2.failure == "no_touchdown" and math.isnan(s2.t_stance)


def test_no_liftoff_stance_time_is_exactly_the_cap():
    """Just enough speed to vault over a near-vertical leg: the runner lingers on top
    past the stance time cap, which t_stance then equals."""
    from slip_envs.models.slipper import STANCE_CAP_PERIODS

    p = SLIPPERParams.source(k_tilde=9.0, r_c=0.0)
    s, ref = _agrees(p, SLIPPER(p), [0.9854507299884602, 0.07518164062499999, 0.0, 0.0],
                     [1.4])
    assert s.failure == "no_liftoff"
    assert s.t_stance == STANCE_CAP_PERIODS * 2 * math.pi * math.sqrt(p.total_mass / p.k)


@pytest.mark.parametrize("state,beta,reason", [
    ([2.3259846161011417, 0.8412262739581198, 1.2940638143982073, 1.0067243153057943],
     2.7964744228922243, "no_touchdown"),
    ([1.4429814122259543, 2.4831077814613254, 0.5811181041963531, 0.36457239618607573],
     0.2744096057562846, "fell"),
    ([1.5244443015977591, 0.40212509174149424, -0.2924567509650886, -0.7819084623568421],
     0.9082460191929935, "reversed"),
    ([1.6819183866906933, 2.851391088977806, 0.33043707618338714, -1.303157231604361],
     1.0419449204283107, "no_flight"),
])
def test_the_batch_tests_reason_rows_are_the_references(state, beta, reason):
    p = SLIPPERParams.source(k_tilde=9.0, r_c=0.0)
    s, _ = _agrees(p, SLIPPER(p), state, [beta])
    assert s.failure == reason


# --- the contract over the ranges ----------------------------------------------------------------
def _runner(rng, ratio):
    m_b = 1.0
    m_f = ratio * m_b
    M = m_f + m_b
    r_c = rng.uniform(0.0, 0.9)
    I = M * rng.uniform(0.02, 0.3) ** 2
    k = M * 10 ** rng.uniform(1.0, 2.3)  # relative stiffness 10..200
    mode = rng.choice(["none", "none", "p", "constant"])
    J = I + m_f * m_b / M * r_c ** 2
    kw = {}
    if mode == "p":
        kw = dict(hip_gain=J * math.sqrt(k / M) * 10 ** rng.uniform(-2, 0.3),
                  phi_dot_des=rng.normal(0, 0.5))
    elif mode == "constant":
        kw = dict(hip_torque=0.02 * M * rng.normal())
    return SLIPPERParams(m_f=m_f, m_b=m_b, r_c=r_c, I=I, k=k, l0=1.0, g=1.0,
                         hip_mode=str(mode), **kw)


def _touchdown_guess(rng, p, fast_spin):
    """(speed, delta, phi, phi_dot) near a touchdown worth running."""
    omega = math.sqrt(p.k / p.total_mass)
    speed = rng.choice([rng.uniform(1.0, 6.0), omega * rng.uniform(1.0, 10.0)])
    phi_dot = (rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(1.5, 2.5) if fast_spin
               else rng.normal(0.0, 0.5))
    return [speed, rng.uniform(0.05, 0.5), rng.normal(0.0, 0.3), phi_dot]


def _candidate(rng, p, i):
    """(model, section, state, action) from a random touchdown; every fourth spins fast."""
    x_td = _touchdown_guess(rng, p, fast_spin=(i % 4 == 3))
    beta = [math.radians(rng.uniform(60.0, 78.0))]
    section = ("apex", "hip", "com")[i % 3]
    if section == "apex":  # the apex above this touchdown
        rho_f = p.m_b * p.r_c / p.total_mass
        v, d, ph, phd = x_td
        x = [p.l0 * math.sin(beta[0]) - rho_f * math.cos(ph) + (v * math.sin(d)) ** 2
             / (2 * p.g), v * math.cos(d), ph, phd]
        return SLIPPER(p), section, x, beta
    return SLIPPERTouchdown(p, speed=None, velocity=section), section, x_td, beta


N_POOL = 80  #: candidates drawn per mass ratio [-]
N_OK, N_FAILED = 5, 3  #: completed and failed strides compared per mass ratio [-]


@pytest.mark.parametrize("ratio", [1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3])
def test_accuracy_contract_over_mass_ratios_speeds_and_spins(ratio):
    """From a pool of random runners at m_f/m_b = ratio (all sections, all hip modes,
    touchdown speeds up to 10 omega l0, every fourth spinning at 30-300 sqrt(g/l0)), the
    first N_OK completed and N_FAILED failed strides must match the reference."""
    rng = np.random.default_rng(int(round(math.log10(ratio))) + 100)
    chosen_ok, chosen_failed = [], []
    for i in range(N_POOL):
        p = _runner(rng, ratio)
        model, section, x, beta = _candidate(rng, p, i)
        ok = model.stride(x, beta).ok
        bucket, limit = (chosen_ok, N_OK) if ok else (chosen_failed, N_FAILED)
        if len(bucket) < limit:
            bucket.append((p, model, section, x, beta))
        if len(chosen_ok) == N_OK and len(chosen_failed) == N_FAILED:
            break
    assert len(chosen_ok) >= 3
    for p, model, section, x, beta in chosen_ok + chosen_failed:
        _agrees(p, model, x, beta, section, section)
