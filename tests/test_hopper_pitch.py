"""The compiled pitch kernels (slip_envs.models._hopper_pitch) against scipy: the affine
matrix exponential against scipy.linalg.expm, the adaptive Magnus integrator against
solve_ivp on the same linear ODE, its dense output, and its step bound."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from slip_envs.models._hopper_pitch import (
    MAGNUS_MAX_STEPS,
    Affine,
    ForceProfile,
    PitchLaw,
    constant_stance_flow,
    expm_affine,
    force,
    growth_potential,
    impulse,
    pitch_phase,
    uses_foot_coordinates,
)
from slip_envs.models.base import CODE_INTEGRATION_FAILED, CODE_OK

UNIT_RATE = math.sqrt(9.81)  # sqrt(g/l0) with l0 = 1 m [1/s]


def _full(e: Affine) -> np.ndarray:
    return np.array([[e.b11, e.b12, e.c1], [e.b21, e.b22, e.c2], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0, 1e3])
def test_expm_affine_equals_scipy(scale):
    rng = np.random.default_rng(int(scale * 10))
    for _ in range(20):
        b = rng.normal(0.0, scale, 6)
        if scale >= 30.0:  # stay finite: a stiff decaying block and a rotation
            b[:4] = (-abs(b[0]), b[1] * 0.1, -b[1] * 0.1, -abs(b[3]))
        ref = scipy.linalg.expm(np.array([[b[0], b[1], b[4]], [b[2], b[3], b[5]], [0, 0, 0]]))
        got = _full(expm_affine(Affine(*b)))
        err = np.max(np.abs(got - ref)) / max(1.0, np.max(np.abs(ref)))
        # squaring j ~ log2(norm) times grows round-off ~ norm eps, in both codes
        assert err < 1e-13 * max(1.0, scale / 30.0), err


def test_expm_affine_propagates_non_finite():
    assert all(math.isnan(v) for v in expm_affine(Affine(math.inf, 0.0, 0.0, 0.0, 0.0, 0.0)))
    assert all(math.isnan(v) for v in expm_affine(Affine(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)))


def _profile(z_rest, amp_cos, amp_sin, f_on, zeta=0.15, omega=30.0, m=1.0) -> ForceProfile:
    return ForceProfile(z_rest, amp_cos, amp_sin, zeta * omega, omega * math.sqrt(1 - zeta ** 2),
                        omega ** 2, m, f_on)


def _scipy_pitch(th, om, duration, fp, law, t_eval=None):
    def rhs(t, q):
        a = force(t, fp) / law.inertia
        return [q[1], -a * (law.u + law.kp * q[0] + law.kd * q[1])]
    sol = solve_ivp(rhs, (0.0, duration), [th, om], method="DOP853", rtol=1e-13, atol=1e-13,
                    t_eval=t_eval)
    return sol.y


def test_constant_force_phase_equals_the_exact_flow():
    """F = f_on constant (no spring motion): Magnus steps are exact exponentials."""
    fp = _profile(0.0, 0.0, 0.0, 25.0)
    law = PitchLaw(0.5, 0.02, 1.5, 0.3, UNIT_RATE, 9.81)
    e = constant_stance_flow(0.12, 25.0 / 0.5, law.u, law.kp, law.kd)
    th_ref = e.b11 * 0.1 + e.b12 * -0.4 + e.c1
    om_ref = e.b21 * 0.1 + e.b22 * -0.4 + e.c2
    r = pitch_phase(0.1, -0.4, 0.12, fp, law, np.empty(0), np.empty(0), np.empty(0))
    assert r.code == CODE_OK
    assert r.theta == pytest.approx(th_ref, rel=1e-13, abs=1e-15)
    assert r.theta_dot == pytest.approx(om_ref, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("kp, kd, amp, f_on", [
    (0.4, 0.05, -0.05, 30.0), (3.0, 2.0, -0.4, 30.0), (0.0, 8.0, -0.6, 300.0),
    (5.0, 0.0, -0.3, 30.0), (-0.5, -0.2, -0.1, 30.0)])
def test_varying_force_phase_agrees_with_scipy(kp, kd, amp, f_on):
    """An actuated phase (rising from compression amp [m] with actuator force f_on): stiff
    (kd F/I up to ~1e4 /s), oscillatory (kp) and unstable (negative gains) pitch laws.
    (Where F < 0 for long, θ̇ − θ̇* grows by exp(kd/I ∫|F|): with kd = 8 and a 30 N
    actuator that is e^160, and round-off alone decides the result in any code.)"""
    fp = _profile(z_rest=(f_on - 9.81) / 900.0, amp_cos=amp,
                  amp_sin=0.15 / math.sqrt(1 - 0.15 ** 2) * amp, f_on=f_on)
    law = PitchLaw(0.5, 0.01, kp, kd, UNIT_RATE, 9.81)
    duration = 0.035  # F > 0 throughout, as in a stance up to liftoff
    assert min(force(t, fp) for t in np.linspace(0.0, duration, 50)) > 0.0
    r = pitch_phase(0.1, -0.3, duration, fp, law, np.empty(0), np.empty(0), np.empty(0))
    ref = _scipy_pitch(0.1, -0.3, duration, fp, law)[:, -1]
    assert r.code == CODE_OK and r.t_reached == duration
    err = max(abs(r.theta - ref[0]) / max(1.0, abs(ref[0])),
              abs(r.theta_dot - ref[1]) / max(UNIT_RATE, abs(ref[1])))
    assert err < 1e-10, err


def test_dense_output_at_sample_times_and_unchanged_end_state():
    fp = _profile(-0.0109, 0.0109, -0.05, 0.0)
    law = PitchLaw(0.5, 0.02, 1.0, 0.2, UNIT_RATE, 9.81)
    duration = 0.05
    ts = np.linspace(0.0, duration, 17)
    a, b = np.empty(ts.size), np.empty(ts.size)
    r = pitch_phase(0.2, 0.5, duration, fp, law, ts, a, b)
    plain = pitch_phase(0.2, 0.5, duration, fp, law, np.empty(0), np.empty(0), np.empty(0))
    assert (r.theta, r.theta_dot, r.steps) == (plain.theta, plain.theta_dot, plain.steps)
    ref = _scipy_pitch(0.2, 0.5, duration, fp, law, t_eval=ts)
    np.testing.assert_allclose(a, ref[0], rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(b, ref[1], rtol=1e-9, atol=1e-10)
    assert a[0] == 0.2 and a[-1] == r.theta


def test_constant_force_is_exact_in_one_step_whatever_the_rate():
    """With F constant the generator commutes with itself: every Magnus step is exact and
    the error estimate is round-off, so even ~90 rad of pitch oscillation take a few
    steps (the impulse model's stance)."""
    fp = _profile(0.0, 0.0, 0.0, 100.0)
    law = PitchLaw(0.5, 0.0, 1e3, 0.0, UNIT_RATE, 9.81)  # sqrt(2e5) rad/s for 0.2 s: ~90 rad
    r = pitch_phase(0.1, 0.0, 0.2, fp, law, np.empty(0), np.empty(0), np.empty(0))
    e = constant_stance_flow(0.2, 200.0, 0.0, 1e3, 0.0)
    assert r.code == CODE_OK and r.steps < 10
    assert r.theta == pytest.approx(e.b11 * 0.1, rel=1e-12, abs=1e-13)


def test_step_bound_gives_integration_failed():
    fp = _profile(0.01, -0.1, -0.02, 100.0)  # a varying force, ~100-200 N
    law = PitchLaw(0.5, 0.0, 1e7, 0.0, UNIT_RATE, 9.81)  # ~5e4 rad/s for 0.2 s: ~1e4 rad
    r = pitch_phase(0.1, 0.0, 0.2, fp, law, np.empty(0), np.empty(0), np.empty(0))
    assert r.code == CODE_INTEGRATION_FAILED and r.steps == MAGNUS_MAX_STEPS
    assert math.isnan(r.theta) and 0.0 < r.t_reached < 0.2


# --- regressions: a huge affine column (the action u) -----------------------------------
@pytest.mark.parametrize("c2", [1e3, 1e60, 9.7e138, 4.5e269])
def test_expm_affine_huge_affine_column_keeps_b(c2):
    """e^Ω for Ω = [[B, c], [0, 0]] with a nilpotent B = [[0, h], [−k, 0]]·small and a
    huge c: the affine column enters linearly, so the exact flow is known in closed form
    (B = [[0, h], [0, 0]]: E = [[1, h], [0, 1]], f = (h c2/2, c2)); a nilpotent B
    survives many squarings, the general case below does not."""
    h = 0.37
    e = expm_affine(Affine(0.0, h, 0.0, 0.0, 0.0, c2))
    assert (e.b11, e.b12, e.b21, e.b22) == (1.0, h, 0.0, 1.0)
    assert e.c1 == pytest.approx(0.5 * h * c2, rel=1e-14)
    assert e.c2 == pytest.approx(c2, rel=1e-14)


def test_expm_affine_huge_affine_column_general_b():
    """A general B with a huge c: against the flow of B alone (scipy) and the linear
    column ∫ e^{sB} ds c = B^{-1}(e^B − I) c. Before the fix the scaling norm included c,
    and ~500 squarings of an almost-identity matrix lost B (the fuzz found Magnus steps
    that never passed their error test for actions ~1e100..1e270)."""
    b = np.array([[0.0, 0.3], [-0.8, -0.2]])
    c = np.array([0.0, -3.3e150])
    e = expm_affine(Affine(b[0, 0], b[0, 1], b[1, 0], b[1, 1], c[0], c[1]))
    eb = scipy.linalg.expm(b)
    col = np.linalg.solve(b, (eb - np.eye(2)) @ c)
    np.testing.assert_allclose([[e.b11, e.b12], [e.b21, e.b22]], eb, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose([e.c1, e.c2], col, rtol=1e-12)


@pytest.mark.parametrize("amp, f_on", [(-0.05, 30.0), (-0.4, 300.0), (0.02, 0.0)])
def test_phase_impulse_equals_the_quadrature_of_the_force(amp, f_on):
    """J(t) = m (ż(t) − ż(0) + g t) against scipy's quad of F(t) (the profile's z_rest is
    the phase's equilibrium (f_on/m − g)/ω², as in the model)."""
    from scipy.integrate import quad
    g = 9.81
    fp = _profile(z_rest=(f_on - g) / 900.0, amp_cos=amp, amp_sin=0.3 * amp, f_on=f_on)
    for t in (0.0, 0.01, 0.037, 0.2):
        ref = quad(lambda s: force(s, fp), 0.0, t, epsabs=0.0, epsrel=1e-13, limit=200)[0]
        assert impulse(t, fp, g) == pytest.approx(ref, rel=1e-11, abs=1e-13)
    # the growth potential: the largest drop of J over the phase (kd > 0) or rise (kd < 0)
    ts = np.linspace(0.0, 0.2, 4001)
    j = np.array([impulse(t, fp, g) for t in ts])
    tol = 1e-3 * np.ptp(j)
    assert growth_potential(0.2, fp, g, 1.0) == pytest.approx(max(0.0, -j.min()), abs=tol)
    assert growth_potential(0.2, fp, g, -1.0) == pytest.approx(max(0.0, j.max()), abs=tol)


def test_stiff_decay_then_negative_force_agrees_with_scipy_on_the_foot_placement():
    """kd F/I up to ~1e4 /s (a decay by ~e^-2000), then the leg force turns negative and the
    deviation of Δx = u + kp θ + kd θ̇ from its slow manifold grows by e^{kd/I ∫|F|} ~
    e^360. On (θ, θ̇) round-off and step errors measured against θ̇ are amplified alike
    (3e-8 relative); the phase is integrated on (θ, Δx) and Δx held to its own size where
    it will grow (3e-12). Reference: DOP853 on (θ, Δx) with a relative tolerance."""
    f_on = 300.0
    fp = _profile(z_rest=(f_on - 9.81) / 900.0, amp_cos=-0.6,
                  amp_sin=0.15 / math.sqrt(1 - 0.15 ** 2) * -0.6, f_on=f_on)
    law = PitchLaw(0.5, 0.01, 0.7, 8.0, UNIT_RATE, 9.81)
    ts = np.linspace(0.0, 0.4, 4001)
    f = np.array([force(t, fp) for t in ts])
    i0 = int(np.argmax(f < 0.0))
    i1 = i0 + int(np.argmax(f[i0:] >= 0.0))
    duration = float(ts[i1])  # to the end of the negative-force stretch
    j = np.array([impulse(t, fp, 9.81) for t in ts])
    assert law.kd / law.inertia * (j[i0] - j[i1]) > 300.0  # the growth exponent
    assert uses_foot_coordinates(duration, fp, law)
    th, om = 0.1, -0.3

    def rhs(t, q):
        a = force(t, fp) / law.inertia
        w = (q[1] - law.u - law.kp * q[0]) / law.kd
        return [w, law.kp * w - a * law.kd * q[1]]
    sol = solve_ivp(rhs, (0.0, duration), [th, law.u + law.kp * th + law.kd * om],
                    method="DOP853", rtol=1e-13, atol=1e-300)
    ref_th = sol.y[0, -1]
    ref_om = (sol.y[1, -1] - law.u - law.kp * ref_th) / law.kd
    r = pitch_phase(th, om, duration, fp, law, np.empty(0), np.empty(0), np.empty(0))
    assert r.code == CODE_OK
    assert r.theta == pytest.approx(ref_th, rel=1e-10)
    assert r.theta_dot == pytest.approx(ref_om, rel=1e-10)
