"""Dimensionless conventions: conversions, and invariance of the return map under scaling."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.analysis import dimensionless as dl
from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown


def test_seyfarth_runner_numbers_and_round_trips():
    m, k, l0, g, v = 80.0, 20_000.0, 1.0, 9.81, 5.0
    k_rel = dl.relative_stiffness(k, m, g, l0)
    assert k_rel == pytest.approx(20_000 / (80 * 9.81))
    assert dl.stiffness_from_relative(k_rel, m, g, l0) == pytest.approx(k)
    fr = dl.froude_number(v, g, l0)
    assert fr == pytest.approx(25 / 9.81)
    assert dl.speed_from_froude(fr, g, l0) == pytest.approx(v)
    kt = dl.source_stiffness(k, m, v, l0)
    gt = dl.source_gravity(g, v, l0)
    assert kt == pytest.approx(k * l0**2 / (m * v**2))
    assert gt == pytest.approx(g * l0 / v**2)
    assert dl.stiffness_from_source(kt, m, v, l0) == pytest.approx(k)
    assert dl.speed_from_source_gravity(gt, g, l0) == pytest.approx(v)
    # the two conventions: k~ = k_rel / Fr, g~ = 1 / Fr, and back
    assert dl.relative_to_source(k_rel, fr) == pytest.approx((kt, gt))
    assert dl.source_to_relative(kt, gt) == pytest.approx((k_rel, fr))
    assert dl.froude_from_source_gravity(gt) == pytest.approx(fr)
    assert dl.source_gravity_from_froude(fr) == pytest.approx(gt)
    nums = dl.source_numbers(SLIPParams(m=m, k=k, l0=l0, g=g), v)
    assert nums == pytest.approx({"k_rel": k_rel, "froude": fr, "k_tilde": kt, "g_tilde": gt})


def test_bad_values_raise():
    with pytest.raises(ValueError, match="m must be finite and > 0"):
        dl.relative_stiffness(1.0, -1.0, 9.81, 1.0)
    with pytest.raises(ValueError, match="g_tilde"):
        dl.source_to_relative(10.0, 0.0)
    with pytest.raises(ValueError, match="v must be finite"):
        dl.froude_number(math.nan, 9.81, 1.0)


@pytest.mark.parametrize("scale_m, scale_l, scale_g", [(0.5, 2.0, 1.0), (3.0, 0.3, 0.2),
                                                       (1.0, 1.0, 1.62 / 9.81)])
def test_scaling_leaves_dimensionless_apex_map_unchanged(scale_m, scale_l, scale_g):
    base = SLIPParams(m=80.0, k=20_000.0, l0=1.0, g=9.81)
    k_rel = dl.relative_stiffness(base.k, base.m, base.g, base.l0)
    m2, l2, g2 = base.m * scale_m, base.l0 * scale_l, base.g * scale_g
    other = SLIPParams(m=m2, k=dl.stiffness_from_relative(k_rel, m2, g2, l2), l0=l2, g=g2)
    a, b = SLIP(base), SLIP(other)
    beta = np.deg2rad(68.0)
    for xd in ([1.0, 1.6], [1.1, 1.4], [0.95, 1.7]):
        x1 = dl.apex_state_from_dimensionless(xd, base.l0, base.g)
        x2 = dl.apex_state_from_dimensionless(xd, other.l0, other.g)
        s1, s2 = a.stride(x1, [beta]), b.stride(x2, [beta])
        np.testing.assert_allclose(dl.apex_state_to_dimensionless(s1.state, base.l0, base.g),
                                   dl.apex_state_to_dimensionless(s2.state, other.l0, other.g),
                                   atol=1e-11)
        assert s1.t_stance / dl.time_scale_relative(base.l0, base.g) == pytest.approx(
            s2.t_stance / dl.time_scale_relative(other.l0, other.g), rel=1e-10)
    # and so are the fixed points and their multipliers
    x1 = dl.apex_state_from_dimensionless([1.0, 1.6], base.l0, base.g)
    x2 = dl.apex_state_from_dimensionless([1.0, 1.6], other.l0, other.g)
    f1 = find_fixed_point(a, x1, [beta], energy=a.energy(x1))
    f2 = find_fixed_point(b, x2, [beta], energy=b.energy(x2))
    assert f1.converged and f2.converged
    assert f1.nontrivial[0] == pytest.approx(f2.nontrivial[0], abs=1e-9)


def test_source_si_params_are_the_source_dimensionless_system():
    si = SLIPParams(m=80.0, k=20_000.0, l0=1.0, g=9.81)
    v = 5.3
    nums = dl.source_numbers(si, v)
    src = dl.source_si_params(nums["k_tilde"], nums["g_tilde"])
    assert (src.m, src.l0) == (1.0, 1.0)
    a = SLIPTouchdown(si, speed=v)
    b = SLIPTouchdown(src, speed=1.0)
    beta = np.deg2rad(68.0)
    for delta in (0.1, 0.2, 0.3):
        s1, s2 = a.stride([delta], [beta]), b.stride([delta], [beta])
        assert s1.state[0] == pytest.approx(s2.state[0], abs=1e-12)
        assert s1.t_stance / dl.time_scale_source(si.l0, v) == pytest.approx(s2.t_stance,
                                                                              rel=1e-10)
        assert s1.duty_factor == pytest.approx(s2.duty_factor, rel=1e-10)
