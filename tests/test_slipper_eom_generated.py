"""SLIPPER's generated equations of motion, and the compiled stride against scipy.

* ``tools/derive_slipper.py`` regenerates ``slip_envs/models/_slipper_eom.py`` to the
  same text (the file is generated, not edited by hand).
* The generated (cse'd, Cramer's rule, sin/cos-state) accelerations and energy agree
  with the sympy expressions of the derivation, lambdified and solved with numpy.
* The compiled stride (fixed-step order-12 Gragg–Bulirsch–Stoer kernel, Hermite/Newton liftoff, analytic
  flight) matches an independent reference: scipy ``solve_ivp(DOP853, rtol = atol =
  1e-12)`` on the lambdified M(q) q'' = f(q, q', tau), with scipy's event location for
  touchdown, liftoff and the apex, and the COM <-> point-mass conversions written out
  here from the definitions.

``reference_stride`` is also used by tests/test_slipper_model.py and the benchmark.
"""
from __future__ import annotations

import functools
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from slip_envs.models import _slipper_eom as gen
from slip_envs.models.slipper import (
    SLIPPER,
    SLIPPERParams,
    SLIPPERTouchdown,
)

ROOT = Path(__file__).resolve().parents[1]
RTOL = ATOL = 1e-12  #: reference integrator tolerances
MATCH = 1e-9  #: compiled vs reference, max |diff| / max(1, |x|)
T_MAX = 100.0  #: integration horizon of the reference phases [s] (events end them)


@functools.lru_cache(maxsize=None)
def derive_module():
    """tools/derive_slipper.py imported as a module."""
    spec = importlib.util.spec_from_file_location("derive_slipper",
                                                  ROOT / "tools" / "derive_slipper.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["derive_slipper"] = mod
    spec.loader.exec_module(mod)
    return mod


@functools.lru_cache(maxsize=None)
def eom():
    return derive_module().derive()


@functools.lru_cache(maxsize=None)
def lambdified():
    """(M(q, qd, tau, params), f(...), E(q, qd, params)) as numpy functions."""
    e = eom()
    args = (*e.q, *e.qd, e.tau, *e.params)
    M = sp.lambdify(args, e.mass_matrix, "numpy")
    f = sp.lambdify(args, e.forcing, "numpy")
    E = sp.lambdify((*e.q, *e.qd, *e.params), e.energy, "numpy")
    return M, f, E


def _pvec(p: SLIPPERParams) -> tuple[float, ...]:
    return (p.m_f, p.m_b, p.r_c, p.I, p.k, p.l0, p.g)


def _torque_law(p: SLIPPERParams, action) -> tuple[float, float]:
    """(c0, kp) with tau = c0 - kp phi_dot, from the definitions in MODELS.md."""
    if p.hip_mode == "none":
        return 0.0, 0.0
    if p.hip_mode == "constant":
        return p.hip_torque, 0.0
    des = action[1] if p.pitch_rate_action else p.phi_dot_des
    return p.hip_gain * des, p.hip_gain


def reference_stance(p: SLIPPERParams, y0, c0: float, kp: float):
    """solve_ivp of the lambdified Lagrange equations until l = l0 while extending."""
    Mf, ff, _ = lambdified()
    pr = _pvec(p)

    def rhs(t, y):
        tau = c0 - kp * y[5]
        a = np.linalg.solve(np.array(Mf(*y, tau, *pr), dtype=float),
                            np.array(ff(*y, tau, *pr), dtype=float).ravel())
        return [y[3], y[4], y[5], a[0], a[1], a[2]]

    def liftoff(t, y):
        return y[0] - p.l0

    liftoff.terminal = True
    liftoff.direction = 1
    sol = solve_ivp(rhs, (0.0, T_MAX), y0, method="DOP853", rtol=RTOL, atol=ATOL,
                    events=liftoff)
    assert sol.t_events[0].size, "reference: no liftoff"
    return sol.t_events[0][-1], sol.y_events[0][-1]


def _flight_rhs(g):
    def rhs(t, z):  # z = (x_c, y_c, vx_c, vy_c, phi, phi_dot)
        return [z[2], z[3], 0.0, -g, z[5], 0.0]
    return rhs


def reference_flight_to_touchdown(p: SLIPPERParams, z0, beta: float, ground: float):
    """COM flight until the hip height equals ground + l0 sin(beta) while descending."""
    M = p.m_f + p.m_b

    def hip_above(t, z):
        return z[1] + (p.m_b * p.r_c / M) * math.cos(z[4]) - ground - p.l0 * math.sin(beta)

    hip_above.terminal = True
    hip_above.direction = -1
    sol = solve_ivp(_flight_rhs(p.g), (0.0, T_MAX), z0, method="DOP853", rtol=RTOL,
                    atol=ATOL, events=hip_above)
    return sol.t_events[0][0], sol.y_events[0][0]


def reference_flight_to_apex(p: SLIPPERParams, z0):
    def vy(t, z):
        return z[3]

    vy.terminal = True
    vy.direction = -1
    sol = solve_ivp(_flight_rhs(p.g), (0.0, T_MAX), z0, method="DOP853", rtol=RTOL,
                    atol=ATOL, events=vy)
    return sol.t_events[0][0], sol.y_events[0][0]


def com_to_stance(p: SLIPPERParams, z, beta: float, ground: float):
    """COM flight state at touchdown -> foot x and (l, theta, phi, rates).

    The masses from the definitions: hip = COM + m_b/M r_c (sin phi, cos phi), body =
    hip - r_c (sin phi, cos phi); then (l, theta) from the hip relative to the foot.
    """
    M = p.m_f + p.m_b
    xc, yc, vxc, vyc, ph, phd = z
    a = p.m_b / M * p.r_c
    xh, yh = xc + a * math.sin(ph), yc + a * math.cos(ph)
    vxh, vyh = vxc + a * phd * math.cos(ph), vyc - a * phd * math.sin(ph)
    x_foot = xh + p.l0 * math.cos(beta)
    rx, ry = xh - x_foot, yh - ground  # hip relative to the foot = (-l cos th, l sin th)
    l = math.hypot(rx, ry)
    th = math.atan2(ry, -rx)
    ld = (rx * vxh + ry * vyh) / l
    thd = (ry * vxh - rx * vyh) / l ** 2
    return x_foot, np.array([l, th, ph, ld, thd, phd])


def stance_to_com(p: SLIPPERParams, y, x_foot: float, ground: float):
    """(l, theta, phi, rates) -> COM flight state, via the two point masses."""
    l, th, ph, ld, thd, phd = y
    xh, yh = x_foot - l * math.cos(th), ground + l * math.sin(th)
    vxh = -ld * math.cos(th) + l * thd * math.sin(th)
    vyh = ld * math.sin(th) + l * thd * math.cos(th)
    xb, yb = xh - p.r_c * math.sin(ph), yh - p.r_c * math.cos(ph)
    vxb, vyb = vxh - p.r_c * phd * math.cos(ph), vyh + p.r_c * phd * math.sin(ph)
    M = p.m_f + p.m_b
    return np.array([(p.m_f * xh + p.m_b * xb) / M, (p.m_f * yh + p.m_b * yb) / M,
                     (p.m_f * vxh + p.m_b * vxb) / M, (p.m_f * vyh + p.m_b * vyb) / M, ph, phd])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def reference_stride(p: SLIPPERParams, state, action, ground: float = 0.0) -> dict:
    """Apex -> apex by scipy: the next apex state, stance and flight times."""
    beta = float(action[0])
    c0, kp = _torque_law(p, action)
    y_c, vx, ph, phd = state
    tA, zA = reference_flight_to_touchdown(p, [0.0, y_c, vx, 0.0, ph, phd], beta, ground)
    x_foot, y_td = com_to_stance(p, zA, beta, ground)
    tS, y_lo = reference_stance(p, y_td, c0, kp)
    tB, zB = reference_flight_to_apex(p, stance_to_com(p, y_lo, x_foot, ground))
    return {"state": np.array([zB[1] - ground, zB[2], _wrap(zB[4]), zB[5]]),
            "t_stance": tS, "t_flight": tA + tB, "liftoff_state": y_lo,
            "touchdown_state": y_td}


def reference_touchdown_stride(p: SLIPPERParams, full_state, action) -> dict:
    """Touchdown -> touchdown by scipy, state (speed, delta, phi, phi_dot), flat ground."""
    beta = float(action[0])
    c0, kp = _torque_law(p, action)
    v, delta, ph, phd = full_state
    M = p.m_f + p.m_b
    yc = p.l0 * math.sin(beta) - p.m_b / M * p.r_c * math.cos(ph)
    x_foot, y_td = com_to_stance(p, [0.0, yc, v * math.cos(delta), -v * math.sin(delta),
                                     ph, phd], beta, 0.0)
    tS, y_lo = reference_stance(p, y_td, c0, kp)
    tB, zB = reference_flight_to_apex(p, stance_to_com(p, y_lo, x_foot, 0.0))
    tA, zA = reference_flight_to_touchdown(p, zB, beta, 0.0)
    return {"state": np.array([math.hypot(zA[2], zA[3]), math.atan2(-zA[3], zA[2]),
                               _wrap(zA[4]), zA[5]]), "t_stance": tS, "t_flight": tA + tB}


def rel_diff(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


# ------------------------------------------------------------------------------------
def test_regenerating_gives_the_same_text():
    text = derive_module().render(eom())
    path = ROOT / "slip_envs" / "models" / "_slipper_eom.py"
    assert text == path.read_text(), ("_slipper_eom.py differs from what tools/derive_slipper.py "
                                      "generates: run `python tools/derive_slipper.py`")
    assert text.startswith("# GENERATED by tools/derive_slipper.py")
    assert "DO NOT EDIT" in text.splitlines()[1]


def test_mass_matrix_is_symmetric_and_l_theta_orthogonal():
    m = eom().mass_matrix
    assert sp.simplify(m - m.T) == sp.zeros(3, 3)
    assert m[0, 1] == 0


def test_generated_accelerations_match_the_sympy_expressions():
    Mf, ff, Ef = lambdified()
    rng = np.random.default_rng(0)
    for p in (SLIPPERParams(), SLIPPERParams.source(k_tilde=7.0), SLIPPERParams(r_c=0.0)):
        pr = _pvec(p)
        for _ in range(20):
            y = np.array([rng.uniform(0.6, 1.0) * p.l0, rng.uniform(0.3, 2.8),
                          rng.uniform(-3.0, 3.0), *rng.normal(0.0, 2.0, size=3)])
            tau = rng.normal(0.0, 10.0)
            ref = np.linalg.solve(np.array(Mf(*y, tau, *pr), float),
                                  np.array(ff(*y, tau, *pr), float).ravel())
            got = np.array(gen.stance_accel(*y, tau, *pr))
            assert np.allclose(got, ref, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(ref).max()))
            assert gen.stance_energy(*y, *pr) == pytest.approx(Ef(*y, *pr), rel=1e-13)
            # the sin/cos-state field agrees with the angle form
            f = gen.stance_field(y[0], y[1], y[2], math.cos(y[1]), math.sin(y[1]),
                                 math.cos(y[2]), math.sin(y[2]), y[3], y[4], y[5], tau, 0.0,
                                 *pr)
            assert np.allclose(f[7:], ref, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(ref).max()))


CASES = [
    # (params, apex state, action, ground)
    (SLIPPERParams.source(k_tilde=9.0), [1.0, 1.0, 0.1, 0.2], [math.radians(66)], 0.0),
    (SLIPPERParams.source(k_tilde=7.0, hip_mode="p"), [1.05, 1.0, -0.2, 0.5],
     [math.radians(66)], 0.0),
    (SLIPPERParams.source(k_tilde=11.0, hip_mode="constant", hip_torque=0.03),
     [1.0, 1.0, 0.0, -0.3], [math.radians(64)], 0.05),
    (SLIPPERParams(), [1.0, 7.0, 0.1, 1.0], [math.radians(66)], -0.03),
    (SLIPPERParams(hip_mode="p", hip_gain=800.0, pitch_rate_action=True),
     [0.55, 6.93, 0.0, 0.1], [math.radians(66), -0.2], 0.0),
]


@pytest.mark.parametrize("p,state,action,ground", CASES)
def test_compiled_stride_matches_scipy_reference(p, state, action, ground):
    ref = reference_stride(p, state, action, ground)
    s = SLIPPER(p).stride(state, action, ground=ground)
    assert s.failure is None
    assert rel_diff(s.state, ref["state"]) <= MATCH
    assert s.t_stance == pytest.approx(ref["t_stance"], rel=MATCH, abs=MATCH)
    assert s.t_flight == pytest.approx(ref["t_flight"], rel=MATCH, abs=MATCH)
    assert rel_diff(s.info["liftoff_state"], ref["liftoff_state"]) <= MATCH


@pytest.mark.parametrize("hip_mode", ["none", "p"])
def test_compiled_touchdown_section_matches_scipy_reference(hip_mode):
    p = SLIPPERParams.source(k_tilde=8.0, hip_mode=hip_mode)
    full = [1.0, 0.2, 0.05, 0.1]
    ref = reference_touchdown_stride(p, full, [math.radians(66)])
    s = SLIPPERTouchdown(p, speed=None).stride(full, [math.radians(66)])
    assert s.failure is None
    assert rel_diff(s.state, ref["state"]) <= MATCH
    assert s.t_stance == pytest.approx(ref["t_stance"], rel=MATCH)
    assert s.t_flight == pytest.approx(ref["t_flight"], rel=MATCH)
    red = SLIPPERTouchdown(p, speed=1.0).stride(full[1:], [math.radians(66)])
    assert rel_diff(red.state, ref["state"][1:]) <= MATCH
    assert red.info["speed"] == pytest.approx(ref["state"][0], rel=MATCH)
