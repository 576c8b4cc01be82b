"""SLIPPER model: conservation laws, the SLIP limit, sections, scaling, failures, inputs.

Everything here is checked against something independent of the compiled kernel:
energy and hip work from the Lagrangian's energy, angular momentum from point-mass
kinematics written out in this file, SLIP from the lead's SLIP model and its own scipy
reference (tests/reference_slip.py), section invariance of the multipliers, and the
dimensionless scaling of the source (docs/models.md, "Dimensionless forms").
"""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from reference_slip import reference_apex_stride as reference_slip_apex_stride
from reference_slipper import reference_apex_stride
from slip_envs.models import SLIP, SLIPPER, SLIPParams, SLIPPERParams, SLIPPERTouchdown
from slip_envs.models.base import FAILURES
from slip_envs.models.slipper import DEFAULT_SPEED, SOURCE_BETA

BETA = SOURCE_BETA  # 66 deg [rad]
SOURCE = SLIPPERParams.source(k_tilde=9.0)
STATES = {
    "source": (SOURCE, [1.0, 1.0, 0.1, 0.2]),
    "human": (SLIPPERParams(), [0.6, 6.9, -0.1, 1.0]),
    "spinning": (SLIPPERParams.source(k_tilde=8.0), [1.5, 1.2, 2.5, -1.5]),
}


def _masses(p: SLIPPERParams, gen, foot=(0.0, 0.0)):
    """Hip and body positions and velocities from a stance state (the definitions)."""
    l, th, ph, ld, thd, phd = gen
    xh, yh = foot[0] - l * math.cos(th), foot[1] + l * math.sin(th)
    vh = np.array([-ld * math.cos(th) + l * thd * math.sin(th),
                   ld * math.sin(th) + l * thd * math.cos(th)])
    rb = np.array([xh - p.r_c * math.sin(ph), yh - p.r_c * math.cos(ph)])
    vb = vh + p.r_c * phd * np.array([-math.cos(ph), math.sin(ph)])
    return np.array([xh, yh]), vh, rb, vb


def angular_momentum_about_com(p: SLIPPERParams, gen) -> float:
    """L_z (counter-clockwise) about the COM: both point masses plus the rotor I, which
    turns with phi (clockwise-positive, so it contributes -I phi_dot)."""
    rh, vh, rb, vb = _masses(p, gen)
    M = p.m_f + p.m_b
    rc = (p.m_f * rh + p.m_b * rb) / M
    vc = (p.m_f * vh + p.m_b * vb) / M

    def cross(r, v):
        return r[0] * v[1] - r[1] * v[0]

    return (p.m_f * cross(rh - rc, vh - vc) + p.m_b * cross(rb - rc, vb - vc)
            - p.I * gen[5])


# --- conservation and work -----------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(STATES))
@pytest.mark.parametrize("ground", [0.0, 0.04])
def test_energy_is_conserved_without_hip_torque(name, ground):
    p, x0 = STATES[name]
    m = SLIPPER(p)
    assert m.conserves_energy
    s = m.stride(x0, [BETA], ground=ground)
    assert s.failure is None
    E0 = m.energy(x0)
    E1 = m.energy(s.state) + p.total_mass * p.g * ground  # back to the old ground
    assert abs(E1 - E0) <= 1e-9 * E0
    # and through stance, by the Lagrangian's own energy
    e_td = m.stance_energy(s.info["touchdown_state"])
    e_lo = m.stance_energy(s.info["liftoff_state"])
    assert abs(e_lo - e_td) <= 1e-9 * E0


def test_constant_torque_does_the_work_tau_times_relative_rotation():
    tau = 0.04  # [N m] in the source's units
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="constant", hip_torque=tau)
    m = SLIPPER(p)
    assert not m.conserves_energy
    x0 = [1.0, 1.0, 0.1, 0.2]
    s = m.stride(x0, [BETA])
    td, lo = s.info["touchdown_state"], s.info["liftoff_state"]
    work = tau * ((lo[2] - td[2]) - (lo[1] - td[1]))  # +tau on phi, -tau on theta
    E0 = m.energy(x0)
    assert abs(work) > 1e-3 * E0  # a real effect
    assert m.energy(s.state) - E0 == pytest.approx(work, abs=1e-9 * E0)
    assert s.info["hip_work"] == pytest.approx(work, abs=1e-9 * E0)


@pytest.mark.parametrize("rate_action", [False, True])
def test_p_law_energy_balance(rate_action):
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="p", pitch_rate_action=rate_action)
    m = SLIPPER(p)
    assert not m.conserves_energy
    x0 = [1.0, 1.0, 0.1, 0.6]
    a = [BETA, 0.3] if rate_action else [BETA]
    s = m.stride(x0, a)
    E0 = m.energy(x0)
    # apex-to-apex energy change = the stance work of the hip (from the Lagrangian's
    # energy at touchdown and liftoff): the COM <-> point-mass conversions lose nothing
    assert abs(s.info["hip_work"]) > 1e-4 * E0
    assert m.energy(s.state) - E0 == pytest.approx(s.info["hip_work"], abs=1e-9 * E0)


@pytest.mark.parametrize("mode", ["none", "p", "constant"])
def test_angular_momentum_about_com_is_constant_in_flight(mode):
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode=mode, hip_torque=0.03)
    m = SLIPPER(p)
    s1 = m.stride([0.7, 1.0, 0.0, 0.1], [BETA])
    s2 = m.stride(s1.state, [BETA])
    assert s1.failure is None and s2.failure is None
    L_liftoff = angular_momentum_about_com(p, s1.info["liftoff_state"])
    L_touchdown = angular_momentum_about_com(p, s2.info["touchdown_state"])
    assert L_touchdown == pytest.approx(L_liftoff, rel=1e-10, abs=1e-12)
    # ... and it is (I + mu r_c^2) phi_dot at the apex in between (clockwise phi)
    assert L_liftoff == pytest.approx(-p.pitch_inertia * s1.state[3], rel=1e-10, abs=1e-12)
    if mode != "none":  # the hip torque changes it in stance
        L0 = angular_momentum_about_com(p, s1.info["touchdown_state"])
        assert abs(L_liftoff - L0) > 1e-4


def test_flight_trajectory_keeps_the_link_rigid_and_the_com_ballistic():
    p, x0 = STATES["source"]
    s = SLIPPER(p).stride(x0, [BETA], record=True)
    tr = s.trajectory
    link = np.hypot(tr["x"] - tr["x_b"], tr["y"] - tr["y_b"])
    assert np.allclose(link, p.r_c, rtol=1e-12)
    xc = (p.m_f * tr["x"] + p.m_b * tr["x_b"]) / p.total_mass
    yc = (p.m_f * tr["y"] + p.m_b * tr["y_b"]) / p.total_mass
    assert np.allclose(xc, tr["x_c"], atol=1e-12) and np.allclose(yc, tr["y_c"], atol=1e-12)
    st = tr.phase == 1
    leg = np.hypot(tr["x"][st] - tr.foot[0], tr["y"][st] - tr.foot[1])
    assert np.allclose(leg, tr["l"][st], rtol=1e-12)
    assert tr.events["touchdown"] < tr.events["liftoff"] <= tr.t[-1]
    assert tr.t[-1] == pytest.approx(s.period, rel=1e-12)
    assert tr["y_c"][0] == pytest.approx(x0[0]) and tr["x_c"][0] == 0.0
    assert tr["y_c"][-1] == pytest.approx(s.state[0], rel=1e-12)
    assert tr["x_c"][-1] == pytest.approx(s.info["stride_length"], rel=1e-12)
    fl = tr.phase == 0
    t = tr.t[fl & (tr.t > tr.events["liftoff"])]
    y = tr["y_c"][fl & (tr.t > tr.events["liftoff"])]
    assert np.allclose(np.diff(y, 2) / np.diff(t)[1:] ** 2, -p.g, rtol=1e-6)
    # recording does not change the stride
    assert np.array_equal(SLIPPER(p).stride(x0, [BETA]).state, s.state)


# --- the SLIP limit -----------------------------------------------------------------------
@pytest.mark.parametrize("r_c", [0.0, 1e-10])
@pytest.mark.parametrize("x0,beta", [([1.0, 1.0], 66.0), ([1.05, 1.2], 64.0), ([0.98, 0.9], 68.0)])
def test_rc_to_zero_is_slip_with_the_total_mass(r_c, x0, beta):
    p = SLIPPERParams.source(k_tilde=9.0, r_c=r_c)
    M = p.total_mass
    b = math.radians(beta)
    phd = 0.3
    s = SLIPPER(p).stride([x0[0], x0[1], 0.2, phd], [b])
    slip = SLIP(SLIPParams(m=M, k=p.k, l0=p.l0, g=p.g)).stride(np.array(x0), np.array([b]))
    assert s.failure is None and slip.failure is None
    assert np.max(np.abs(s.state[:2] - slip.state)) <= 1e-8
    assert s.t_stance == pytest.approx(slip.t_stance, abs=1e-8)
    ref = reference_slip_apex_stride(x0, b, m=M, k=p.k, l0=p.l0, g=p.g)
    ref_state = ref[0]
    assert np.max(np.abs(s.state[:2] - ref_state[:2])) <= 1e-8
    # the decoupled pendulum keeps turning at its rate
    assert s.state[3] == pytest.approx(phd, abs=1e-12 + 10 * r_c)
    turned = (0.2 + phd * s.period + math.pi) % (2 * math.pi) - math.pi
    assert s.state[2] == pytest.approx(turned, abs=1e-9 + 100 * r_c)


# --- sections ------------------------------------------------------------------------------
@pytest.mark.parametrize("velocity", ["com", "hip"])
def test_touchdown_section_follows_the_apex_strides(velocity):
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="p")
    apex = SLIPPER(p)
    s1 = apex.stride([1.0, 1.0, 0.1, 0.2], [BETA])
    s2 = apex.stride(s1.state, [BETA])
    rho_f = p.m_b * p.r_c / p.total_mass

    def section_state(st):  # (speed, delta, phi, phi_dot) of the COM or the hip
        td = st.info["touchdown_state"]
        v, d, ph, phd = (st.info["touchdown_speed"], st.info["touchdown_delta"], td[2],
                         td[5])
        if velocity == "hip":
            vx = v * math.cos(d) + rho_f * phd * math.cos(ph)
            vy = -v * math.sin(d) - rho_f * phd * math.sin(ph)
            v, d = math.hypot(vx, vy), math.atan2(-vy, vx)
        return [v, d, (ph + math.pi) % (2 * math.pi) - math.pi, phd]

    full = SLIPPERTouchdown(p, speed=None, velocity=velocity)
    x_td1 = section_state(s1)
    t = full.stride(x_td1, [BETA])
    assert np.max(np.abs(t.state - section_state(s2))) <= 1e-10
    assert np.max(np.abs(t.info["apex"] - s1.state)) <= 1e-10
    red = SLIPPERTouchdown(p, speed=x_td1[0], velocity=velocity).stride(x_td1[1:], [BETA])
    assert np.array_equal(red.state, t.state[1:])
    assert red.info["speed"] == t.state[0]


def test_multipliers_do_not_depend_on_the_section():
    from slip_envs.analysis import find_fixed_point, return_map_jacobian

    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="p", pitch_rate_action=True)
    full = SLIPPERTouchdown(p, speed=None)
    fp = find_fixed_point(full, [1.0, 0.145, 0.0, 0.0134], [BETA, -0.025],
                          free_action=["phi_dot_des"], fixed=["speed"], tol=1e-11)
    assert fp.converged
    apex_state = full.stride(fp.state, fp.action).info["apex"]
    J_apex = return_map_jacobian(SLIPPER(p), apex_state, fp.action)
    lam_td = np.sort_complex(np.linalg.eigvals(fp.jacobian))
    lam_apex = np.sort_complex(np.linalg.eigvals(J_apex))
    assert np.max(np.abs(lam_td - lam_apex)) <= 1e-5


def test_dimensionless_scaling_leaves_the_touchdown_map_unchanged():
    base = SLIPPERParams.source(k_tilde=8.0, hip_mode="p")
    m_b, l0, v = 60.0, 1.2, 6.5
    scaled = SLIPPERParams.source(k_tilde=8.0, hip_mode="p", m_b=m_b, l0=l0, speed=v)
    x = [0.2, 0.1, 0.05]  # delta [rad], phi [rad], phi_dot [1/(l0/v)]
    s0 = SLIPPERTouchdown(base, speed=1.0).stride(x, [BETA])
    s1 = SLIPPERTouchdown(scaled, speed=v).stride([x[0], x[1], x[2] * v / l0], [BETA])
    assert np.allclose([s1.state[0], s1.state[1], s1.state[2] * l0 / v], s0.state,
                       rtol=1e-10, atol=1e-11)
    assert s1.t_stance * v / l0 == pytest.approx(s0.t_stance, rel=1e-10)
    assert s1.info["speed"] / v == pytest.approx(s0.info["speed"], rel=1e-10)


# --- conversions -----------------------------------------------------------------------------
def test_com_and_point_mass_conversions_conserve_momentum():
    p = SLIPPERParams()
    m = SLIPPER(p)
    com = np.array([0.3, 0.9, 6.0, -1.0])
    both = m.com_to_masses(com, 0.4, 1.5)
    hip, body = both
    M = p.total_mass
    assert np.allclose((p.m_f * hip + p.m_b * body) / M, com)
    assert math.hypot(*(hip[:2] - body[:2])) == pytest.approx(p.r_c)
    c2, phi, phd = m.masses_to_com(hip, body)
    assert np.allclose(c2, com) and phi == pytest.approx(0.4) and phd == pytest.approx(1.5)
    assert m.hip_height([0.5, 6.0, 0.4, 1.5]) == pytest.approx(
        0.5 + p.m_b * p.r_c / M * math.cos(0.4))


# --- failures ---------------------------------------------------------------------------------
@pytest.mark.parametrize("params,state,beta,reason", [
    (SOURCE, [0.3, 1.0, 0.0, 0.0], BETA, "no_touchdown"),  # hip below l0 sin(beta)
    (SLIPPERParams.source(k_tilde=9.0, r_c=0.95), [1.0, 1.0, 0.0, 0.0], BETA, "fell"),
    (SLIPPERParams.source(k_tilde=0.5, r_c=0.3), [1.687, 0.028, 2.144, -2.798], 2.124, "fell"),
    (SLIPPERParams.source(k_tilde=0.5, r_c=0.3), [0.844, 0.109, 1.205, -2.352], 0.422,
     "reversed"),
    (SLIPPERParams.source(k_tilde=0.5, r_c=0.3), [1.272, 0.979, 0.566, -0.973], 1.279,
     "no_flight"),
])
def test_failures_are_data(params, state, beta, reason):
    s = SLIPPER(params).stride(state, [beta])
    ref = reference_apex_stride(params, state, [beta])
    assert s.failure == reason == ref["failure"] and reason in FAILURES
    assert np.isnan(s.state).all() and s.state.shape == (4,)
    assert math.isnan(s.t_flight)
    # the env reads these on failed strides too
    assert math.isfinite(s.info["hip_work"]) and "energy" in s.info
    # t_stance: from touchdown to the failure event if a stance began, else NaN
    assert math.isfinite(s.t_stance) == math.isfinite(ref["t_stance"])
    if math.isfinite(s.t_stance):
        assert s.t_stance == pytest.approx(ref["t_stance"], abs=1e-9)


def test_reversing_in_the_liftoff_step_is_reversed():
    """A strong constant hip torque brakes the COM to a backward liftoff inside the last
    stance step. The scipy reference reverses first too: the stride must not come back as
    a completed stride with a backward apex."""
    p = SLIPPERParams(hip_mode="constant", hip_torque=200.0)
    state = [0.9962937261198188, 6.087981846302542, 0.31841055214307, -8.802820647240281]
    beta = 0.6389099162743357
    ref = reference_apex_stride(p, state, [beta])
    assert ref["failure"] == "reversed"
    s = SLIPPER(p).stride(state, [beta])
    assert s.failure == "reversed"
    assert s.t_stance == pytest.approx(ref["t_stance"], abs=1e-9)
    assert np.isnan(s.state).all()


def test_random_strides_fail_only_with_named_reasons():
    rng = np.random.default_rng(1)
    seen = set()
    for kt, rc, mode in [(0.5, 0.3, "none"), (9.0, 0.57, "p"), (30.0, 0.95, "constant")]:
        m = SLIPPER(SLIPPERParams.source(k_tilde=kt, r_c=rc, hip_mode=mode, hip_torque=0.1))
        for _ in range(300):
            s = m.stride([rng.uniform(0.3, 2.0), rng.uniform(0.02, 3.0), rng.uniform(-3, 3),
                          rng.uniform(-3, 3)], [rng.uniform(0.3, 2.8)])
            assert s.failure is None or s.failure in FAILURES
            assert s.failure != "integration_failed"
            assert np.isfinite(s.state).all() == (s.failure is None)
            assert s.failure is not None or s.state[1] > 0.0  # completed strides go forward
            seen.add(s.failure)
    assert {None, "no_touchdown", "fell"} <= seen


# --- inputs ---------------------------------------------------------------------------------
@pytest.mark.parametrize("state,action,ground", [
    ([1.0, np.nan, 0.0, 0.0], [BETA], 0.0),
    ([1.0, 1.0, np.inf, 0.0], [BETA], 0.0),
    ([1.0, 1.0, 0.0], [BETA], 0.0),
    ([1.0, 1.0, 0.0, 0.0], [BETA, 0.1], 0.0),
    ([1.0, 1.0, 0.0, 0.0], [np.nan], 0.0),
    ([1.0, 1.0, 0.0, 0.0], [0.0], 0.0),
    ([1.0, 1.0, 0.0, 0.0], [math.pi], 0.0),
    ([1.0, 1.0, 0.0, 0.0], [BETA], math.nan),
    ([1.0, 1.0, 0.0, 0.0], [BETA], "flat"),
    ([1.0, 1.0, 0.0, 0.0], [BETA], "0.1"),  # numbers only, not strings of numbers
    ([1.0, 1.0, 0.0, 0.0], [BETA], True),
    (np.array([1.0, 1.0, 0.0, 0.0], dtype=complex), [BETA], 0.0),
    (np.array(["1", "1", "0", "0"]), [BETA], 0.0),
    (np.array([True, True, False, False]), [BETA], 0.0),
    ([1.0, 1.0, 0.0, True], [BETA], 0.0),
    ([1.0, 1.0, 0.0, 0.0], np.array([1.1 + 0j]), 0.0),
])
def test_bad_inputs_raise_value_error(state, action, ground):
    with pytest.raises(ValueError):
        SLIPPER(SOURCE).stride(state, action, ground=ground)


def test_integer_inputs_are_converted():
    m = SLIPPER(SOURCE)
    assert np.array_equal(m.stride(np.array([1, 1, 0, 0]), np.array([1]), ground=0).state,
                          m.stride([1.0, 1.0, 0.0, 0.0], [1.0]).state)


def test_the_two_dimensional_action_error_says_how_to_get_it():
    with pytest.raises(ValueError, match="pitch_rate_action=True"):
        SLIPPER().stride([0.55, 6.93, 0.0, 0.0], [1.15, 0.1])


@pytest.mark.parametrize("speed", [None, 1.0])
def test_touchdown_section_checks_every_coordinate(speed):
    m = SLIPPERTouchdown(None, speed=speed)
    n = 4 if speed is None else 3
    with pytest.raises(ValueError):
        m.stride([0.0] + [math.nan] * (n - 1), [math.nan])
    with pytest.raises(ValueError):
        m.stride([0.1] * n, [math.nan])
    if speed is None:
        with pytest.raises(ValueError, match="speed"):
            m.stride([-1.0, 0.1, 0.0, 0.0], [BETA])
    with pytest.raises(ValueError, match="velocity"):
        SLIPPERTouchdown(None, velocity="body")


@pytest.mark.parametrize("kwargs", [
    {"m_f": -1.0}, {"m_b": 0.0}, {"k": math.nan}, {"r_c": -0.1}, {"I": -1.0},
    {"r_c": 0.0, "I": 0.0}, {"hip_mode": "pd"}, {"hip_gain": -2.0},
    {"hip_torque": math.inf}, {"pitch_rate_action": True},  # needs hip_mode "p"
    {"g": True}, {"r_c": 1e200}, {"m_f": 1e308, "m_b": 1e308}, {"g": 1e300, "l0": 1e300},
])
def test_bad_params_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        SLIPPERParams(**kwargs)


def test_other_bad_arguments():
    with pytest.raises(ValueError):
        SLIPPER(params={"m_f": 1.0})
    with pytest.raises(ValueError):
        SLIPPER(SOURCE, step_fraction=0.0)
    with pytest.raises(ValueError):
        SLIPPERTouchdown(SOURCE, speed=-1.0)
    with pytest.raises(ValueError):
        SLIPPERTouchdown(SOURCE, speed=1.0).stride([0.1, 0.0], [BETA])


# --- optional abilities -------------------------------------------------------------------------
def test_nominal_states_are_periodic_gaits():
    from slip_envs.models.base import HasNominalState

    env_like = SLIPPERParams(hip_mode="p", hip_gain=2.0 * 60.0 * 1.0 * DEFAULT_SPEED,
                             pitch_rate_action=True)
    for model in (SLIPPER(), SLIPPER(env_like), SLIPPERTouchdown(speed=None),
                  SLIPPERTouchdown(SLIPPERParams.source(), speed=1.0),
                  SLIPPERTouchdown(SLIPPERParams.source(hip_mode="p", pitch_rate_action=True),
                                   speed=1.0, velocity="com")):
        assert isinstance(model, HasNominalState)
        x, u = model.nominal_state()
        s = model.stride(x, u)
        assert s.ok and np.max(np.abs(s.state - x)) <= 1e-10
        if isinstance(model, SLIPPERTouchdown) and model.speed is not None:
            assert s.info["speed"] == pytest.approx(model.speed, abs=1e-10)
    x, u = SLIPPER().nominal_state()  # the documented gait of the defaults
    assert x[:2].tolist() == [0.55, 6.93] and abs(x[3] - 0.2333) < 1e-3
    assert math.degrees(u[0]) == pytest.approx(66.35, abs=0.01)
    with pytest.raises(ValueError, match="speed=None"):
        SLIPPERTouchdown(SLIPPERParams(), speed=1.0).nominal_state()


@pytest.mark.parametrize("model,state", [
    (SLIPPER(SLIPPERParams()), [0.6, 6.9, -0.1, 1.0]),
    (SLIPPERTouchdown(SOURCE, speed=None, velocity="hip"), [1.1, 0.15, 0.3, 0.7]),
    (SLIPPERTouchdown(SOURCE, speed=None, velocity="com"), [1.1, 0.15, 0.3, 0.7]),
    (SLIPPERTouchdown(SOURCE, speed=0.9, velocity="hip"), [0.15, 0.3, 0.7]),
])
def test_energy_gradient_and_with_energy(model, state):
    from slip_envs.models.base import HasEnergyGradient, HasWithEnergy

    assert isinstance(model, HasEnergyGradient) and isinstance(model, HasWithEnergy)
    x = np.array(state)
    g = model.energy_gradient(x)
    for i in range(len(x)):  # against central differences of energy()
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros(len(x))
        e[i] = h
        fd = (model.energy(x + e) - model.energy(x - e)) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-6, abs=1e-6 * max(1.0, abs(model.energy(x))))
    E = model.energy(x) * 1.1 + 0.05
    names = model.state_names
    for name in ("vx_c", "y_c", "phi_dot", "speed"):
        if name in names:
            i = names.index(name)
            y = model.with_energy(x, E, i)
            assert model.energy(y) == pytest.approx(E, rel=1e-12)
            assert np.array_equal(np.delete(y, i), np.delete(x, i))
    with pytest.raises(ValueError):
        model.with_energy(x, -1e9, names.index("phi_dot"))
    with pytest.raises(ValueError):
        model.with_energy(x, E, names.index("phi"))


def test_names_flags_and_pickling():
    m = SLIPPER(SLIPPERParams(hip_mode="p", hip_gain=800.0, pitch_rate_action=True))
    assert m.state_names == ("y_c", "vx_c", "phi", "phi_dot")
    assert m.action_names == ("beta", "phi_dot_des")
    assert not m.conserves_energy and SLIPPER(SOURCE).conserves_energy
    assert SLIPPERTouchdown(SOURCE, speed=None).conserves_energy
    assert not SLIPPERTouchdown(SOURCE, speed=1.0).conserves_energy
    assert SLIPPERTouchdown(SOURCE, speed=None).state_names == ("speed", "delta", "phi",
                                                                "phi_dot")
    x = [0.55, 6.9, 0.0, 0.1]
    m2 = pickle.loads(pickle.dumps(m))
    assert np.array_equal(m2.stride(x, [BETA, -0.2]).state, m.stride(x, [BETA, -0.2]).state)
    assert SLIPPERParams().k == pytest.approx(9.0 * 60.0 * DEFAULT_SPEED ** 2)


def test_touchdown_section_needs_a_descending_hip():
    """Touchdown is the hip reaching l0 sin(beta) while descending
    (docs/models.md, "Flight, touchdown and liftoff"), as for SLIPTouchdown: a section state whose hip rises has no touchdown there (the hip came
    from below the touchdown height, with the foot below the ground)."""
    p = SLIPPERParams.source()
    model = SLIPPERTouchdown(p, speed=1.0, velocity="com")
    rho_f = p.m_b * p.r_c / p.total_mass
    # COM and hip rising (phi_dot = 0): no touchdown, on either section
    assert model.stride([-0.2, 0.0, 0.0], [BETA]).failure == "no_touchdown"
    assert SLIPPERTouchdown(p, speed=1.0, velocity="hip").stride(
        [-0.2, 0.0, 0.0], [BETA]).failure == "no_touchdown"
    from slip_envs.models import SLIPTouchdown  # the SLIP twin agrees
    assert SLIPTouchdown(SLIPParams(m=1.0, k=9.0, l0=1.0, g=0.2), speed=1.0).stride(
        [-0.2], [BETA]).failure == "no_touchdown"
    # COM rising, but the swinging body makes the hip descend: a valid touchdown
    delta, phi, phi_dot = -0.1, 0.5, 2.0
    assert math.sin(-delta) - rho_f * phi_dot * math.sin(phi) < 0.0  # hip vy
    assert model.stride([delta, phi, phi_dot], [BETA]).failure != "no_touchdown"


def test_bad_touchdown_state_message_shows_the_given_state():
    with pytest.raises(ValueError, match=r"\(delta, phi, phi_dot\) must be finite, got "
                                         r"\[0\.1, nan, 0\.0\]"):
        SLIPPERTouchdown(SOURCE, speed=1.0).stride([0.1, math.nan, 0.0], [BETA])
