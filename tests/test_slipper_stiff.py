"""SLIPPER with a stiff P hip law: bounded work, and no wrong success.

A tiny pitch inertia or a hip gain huge against it makes the P law's relaxation
(I + mu r_c^2) / K_phi microseconds against a stance of a second. The explicit stance step
then needed up to its 200,000-step budget (50-440 ms per stride in the fuzz run); the
stance now runs the linearly implicit step of ``_slipper_stiff`` there. Time is not
asserted: each stride's integrator step count (``info["steps"]``) is, and the outcome must
be the reference's (the state to the accuracy contract) or ``integration_failed``.

The reference integrates these stances with scipy's Radau (implicit) at rtol = atol =
1e-12: DOP853 would need millions of steps.
"""
from __future__ import annotations

import numpy as np
import pytest

import reference_slipper as R
from slip_envs.models import _slipper_kernel as K
from slip_envs.models.slipper import SLIPPER, SLIPPERParams, SLIPPERTouchdown

MATCH = 1e-9  #: the accuracy contract (relative, natural units)
#: stance integrator calls allowed (steps, rejected steps, event location); the explicit
#: step took up to MAX_STANCE_STEPS = 200,000 on these strides
MAX_STEPS = 3000

_P_LIGHT = dict(m_f=25.72680704176257, m_b=3.7766771465808278, r_c=0.002949755795528874,
                I=0.0, k=74.39943607120408, l0=1.493950705006075, g=1.0910864558155473,
                hip_mode="p", hip_gain=246.32499872301008, hip_torque=0.0,
                phi_dot_des=0.017224270317612315, pitch_rate_action=False)
_P_SPIN = dict(m_f=8.113641473363725, m_b=53.83954730340383, r_c=0.007875235988560512,
               I=0.0, k=2725.5585275761296, l0=1.8653149092722054, g=18.94148403759939,
               hip_mode="p", hip_gain=2064.080840598479, hip_torque=0.0,
               phi_dot_des=16.652130074266257, pitch_rate_action=False)
_P_RATE = dict(m_f=177.88235405102287, m_b=350.64094513533405, r_c=0.0014903232544856199,
               I=0.7896414614807442, k=18277.857908894344, l0=0.5490317307495306,
               g=1.347597081944534, hip_mode="p", hip_gain=19338.430200807914,
               hip_torque=0.0, phi_dot_des=0.0, pitch_rate_action=True)

#: (section, params, state, action): fuzz reproducers (their old times on a 2-core machine)
CASES = {
    # 56.9 ms: a commanded spin of -189 rad/s, relaxation 40 us
    "apex_rate_action": ("apex", _P_RATE,
                         [1.0163460219324345, 0.04413638503130206, -0.16109441653312384, 0.0],
                         [1.3936180534299987, -189.41967546695597]),
    # 438.9 ms: I = 0, m_b r_c^2 = 3e-5 kg m^2 against K_phi = 246 N m s/rad
    "touchdown_tiny_inertia": ("touchdown", _P_LIGHT,
                               [0.019444608626156573, 0.6039223221704642, 2.010004722585367,
                                -2.1714347587178233], [1.5707963267947624]),
    # 207.8 ms: a fast touchdown and phi_dot_des = 16.7 rad/s
    "touchdown_fast_spin": ("touchdown", _P_SPIN,
                            [59.86687539767408, 1.1366172579019023, -2.540984063995779, 0.0],
                            [1.5707963268067784]),
}


@pytest.fixture
def radau():
    old = R.METHOD
    R.METHOD = "Radau"
    try:
        yield
    finally:
        R.METHOD = old


@pytest.mark.parametrize("name", sorted(CASES))
def test_stiff_p_law_is_bounded_and_right(name, radau):
    section, kw, x, a = CASES[name]
    p = SLIPPERParams(**kw)
    if section == "apex":
        s = SLIPPER(p).stride(x, a)
        ref = R.reference_apex_stride(p, x, a)
    else:
        s = SLIPPERTouchdown(p, speed=None, velocity="hip").stride(x, a)
        ref = R.reference_touchdown_stride(p, x, a, velocity="hip")
    assert 0 < s.info["steps"] <= MAX_STEPS
    if s.failure == "integration_failed":
        return
    assert s.failure == ref["failure"]
    if s.ok:
        assert R.rel_error(p, s.state, ref["state"], section) <= MATCH


def test_the_stiff_step_is_chosen_only_for_a_stiff_p_law():
    """The default gait's P law (K_phi = 840 N m s/rad against 7.9 kg m^2) keeps the
    explicit step (its results and speed are unchanged); a relaxation STIFF_RATIO times
    faster than every other scale takes the stiff one."""
    import math

    from slip_envs.models._slipper_kernel import Config, derived, step_scale

    def ratio(p, phd, beta=1.15, ld=-3.0, thd=4.0):
        cfg = Config(p.m_f, p.m_b, p.r_c, p.I, p.k, p.l0, p.g, 2, p.hip_gain, 0.0, 0.0, 0,
                     K.STEP_FRACTION, 0, -1.0, K.STEP_TOL)
        d = derived(cfg)
        y = np.array([p.l0, beta, 0.0, math.cos(beta), math.sin(beta), 1.0, 0.0, ld, thd,
                      phd])
        f = np.zeros(10)
        v = math.hypot(ld, p.l0 * thd)
        return (step_scale(cfg, d, y, f, 0.0, p.hip_gain, v, False)
                / step_scale(cfg, d, y, f, 0.0, p.hip_gain, v, True))

    assert ratio(SLIPPERParams(hip_mode="p", hip_gain=840.43), 0.0) < K.STIFF_RATIO
    assert ratio(SLIPPERParams(**_P_LIGHT), 0.0) > K.STIFF_RATIO
