"""Property tests of SLIPPER strides (hypothesis), over mass ratios m_f/m_b from 1e-3 to
1e3, soft to stiff legs, fast spins and all three hip modes:

* the outcome is None or one of FAILURES, and a failure carries a NaN state;
* a success has a finite state and t_stance, t_flight >= 0;
* a conservative stride (hip_mode "none") conserves energy to 1e-9 relative to
  max(|E|, M g l0), on both sections;
* a sample agrees with the independent scipy reference (tests/reference_slipper.py) in
  the outcome's name and, on success, to the accuracy contract.

The examples are derandomized (the same every run), so the suite is reproducible.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import reference_slipper as R
from slip_envs.models.base import FAILURES
from slip_envs.models.slipper import SLIPPER, SLIPPERParams, SLIPPERTouchdown

ENERGY_TOL = 1e-9  #: the contract, relative to max(|E|, M g l0)
MATCH = 1e-9  #: the accuracy contract
#: flights turning the body more than this [rad] are compared with the reference at
#: rtol = atol = 1e-14: at 1e-12 the reference's own error in phi, amplified by the spin
#: over the flight, exceeds the contract
FAST_TURN = 5.0
COMMON = dict(deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@st.composite
def configurations(draw, modes=("none", "constant", "p")):
    """(params, apex state, action): dimensionless (m_b = l0 = g = 1) random runners."""
    ratio = 10 ** draw(st.floats(-3.0, 3.0))
    m_b = 1.0
    m_f = ratio * m_b
    M = m_f + m_b
    r_c = draw(st.floats(0.0, 0.95))
    I = M * draw(st.floats(0.0, 0.3)) ** 2
    if I + m_b * r_c * r_c < 1e-6 * M:  # the pendulum needs some inertia
        I = 0.01 * M
    k = M * 10 ** draw(st.floats(0.5, 2.5))  # relative stiffness k l0 / (M g)
    mode = draw(st.sampled_from(modes))
    J = I + m_f * m_b / M * r_c ** 2
    kw = {}
    if mode == "p":
        kw = dict(hip_gain=J * math.sqrt(k / M) * 10 ** draw(st.floats(-2.0, 0.3)),
                  phi_dot_des=draw(st.floats(-1.0, 1.0)))
    elif mode == "constant":
        kw = dict(hip_torque=0.05 * M * draw(st.floats(-1.0, 1.0)))
    p = SLIPPERParams(m_f=m_f, m_b=m_b, r_c=r_c, I=I, k=k, l0=1.0, g=1.0, hip_mode=mode,
                      **kw)
    beta = draw(st.floats(0.4, 2.7))
    omega_s = math.sqrt(k / M)
    speed = draw(st.sampled_from([1.0, omega_s])) * 10 ** draw(st.floats(-1.5, 1.0))
    delta = draw(st.floats(-0.2, 0.8))
    phi = draw(st.floats(-math.pi, math.pi))
    phi_dot = draw(st.sampled_from([-1.0, 1.0])) * 10 ** draw(st.floats(-2.0, 2.5))
    rho_f = m_b * r_c / M
    y = math.sin(beta) - rho_f * math.cos(phi) + max(0.0, speed * math.sin(delta)) ** 2 / 2
    y += draw(st.floats(-0.1, 0.3))
    return p, [y, speed * math.cos(delta), phi, phi_dot], [beta]


def _energy_error(model, x0, x1) -> float:
    p = model.params
    E0 = model.energy(x0)
    return abs(model.energy(x1) - E0) / max(abs(E0), p.total_mass * p.g * p.l0)


@settings(max_examples=400, **COMMON)
@given(configurations())
def test_outcomes_are_named_and_successes_are_finite(cfg):
    p, state, action = cfg
    s = SLIPPER(p).stride(state, action)
    assert s.failure is None or s.failure in FAILURES
    assert "hip_work" in s.info and "energy" in s.info
    if s.failure is None:
        assert np.isfinite(s.state).all()
        assert s.t_stance >= 0.0 and s.t_flight >= 0.0
        assert -math.pi <= s.state[2] < math.pi
    else:
        assert np.isnan(s.state).all() and math.isnan(s.t_flight)
        assert math.isfinite(s.info["hip_work"])


@settings(max_examples=300, **COMMON)
@given(configurations(modes=("none",)))
def test_conservative_strides_conserve_energy(cfg):
    p, state, action = cfg
    apex = SLIPPER(p)
    s = apex.stride(state, action)
    if s.ok:
        assert _energy_error(apex, state, s.state) <= ENERGY_TOL
        full = SLIPPERTouchdown(p, speed=None, velocity="com")
        x_td = [s.info["touchdown_speed"], s.info["touchdown_delta"],
                s.info["touchdown_state"][2], s.info["touchdown_state"][5]]
        t = full.stride(x_td, action)
        if t.ok:
            assert _energy_error(full, x_td, t.state) <= ENERGY_TOL


@settings(max_examples=25, **COMMON)
@given(configurations(), st.sampled_from(["apex", "hip", "com"]))
def test_a_sample_agrees_with_the_reference(cfg, section):
    p, state, action = cfg
    if section == "apex":
        model, x, kind = SLIPPER(p), state, "apex"
        ref = R.reference_apex_stride(p, x, action)
    else:
        x = [abs(state[1]) + 0.05, 0.3 * state[2] / math.pi, state[2], state[3]]
        model, kind = SLIPPERTouchdown(p, speed=None, velocity=section), "touchdown"
        ref = R.reference_touchdown_stride(p, x, action, velocity=section)
    s = model.stride(x, action)
    assert s.failure == ref["failure"]
    if s.ok:
        if abs(x[3]) * s.t_flight > FAST_TURN:
            old = R.RTOL
            try:
                R.RTOL = R.ATOL = 1e-14
                ref = (R.reference_apex_stride(p, x, action) if kind == "apex" else
                       R.reference_touchdown_stride(p, x, action, velocity=section))
            finally:
                R.RTOL = R.ATOL = old
        assert R.rel_error(p, s.state, ref["state"], kind) <= MATCH
