"""SLIPPER with r_c = 0 is SLIP with the total mass m_f + m_b (docs/models.md): 20,000
paired random strides must give the same outcome names (the failure vocabulary is the same
in every model) and the same apex state to 1e-8 where both succeed.

The SLIP model is being fixed in parallel on another branch. Until that fix is merged, SLIP
here still has two known defects (probed below, so the probes turn false by themselves
once it is fixed):

* SLIP_SHORTCUT: an apex with vx <= 0 is called "reversed" without integrating (the
  vocabulary integrates it to touchdown: "no_touchdown" if the hip does not approach the
  foot there, else "reversed" at the touchdown instant);
* SLIP_NO_LOAD: a touchdown whose hip moves away from the foot (l_dot >= 0) starts a
  zero-length stance and ends "no_flight" (the vocabulary: "no_touchdown").

While a defect is present, every mismatch must be one of these two kinds, checked from the
apex state alone (vx <= 0; l_dot >= 0 at touchdown), and every other disagreement fails
the test. Once both are fixed the test demands zero mismatches: it is not weakened.
"""
from __future__ import annotations

import math

import numpy as np

from slip_envs.models import SLIP, SLIPParams
from slip_envs.models.base import HasStrideBatch
from slip_envs.models.slipper import SLIPPER, SLIPPERParams

N_PAIRS = 20_000
STATE_TOL = 1e-8  #: apex states agree to this [m, m/s]
SLIP_PARAMS = SLIPParams()  # m = 80 kg, k = 20 kN/m, l0 = 1 m, g = 9.81
M_F = 20.0  #: frame mass [kg]; m_b = 80 - 20
I_SMALL = 1e-3  #: the pendulum's own inertia, decoupled with r_c = 0 [kg m^2]


def _slip_shortcut() -> bool:
    """SLIP answers an apex with vx <= 0 as "reversed" without any stance."""
    s = SLIP(SLIP_PARAMS).stride(np.array([1.2, -0.5]), np.array([1.2]))
    return s.failure == "reversed" and not s.t_stance == 0.0


def _slip_no_load() -> bool:
    """SLIP lets a touchdown whose hip moves away from the foot end in "no_flight"."""
    return SLIP(SLIP_PARAMS).stride(np.array([1.0, 5.0]), np.array([2.0])).failure \
        == "no_flight"


def _touchdown_l_dot(y, vx, beta, p: SLIPParams) -> float:
    """Leg length rate at touchdown from an apex (y, vx) (NaN if no touchdown height)."""
    drop = y - p.l0 * math.sin(beta)
    if drop < 0.0:
        return math.nan
    vy = -math.sqrt(2.0 * p.g * drop)
    return -vx * math.cos(beta) + vy * math.sin(beta)


def _strides(rng):
    y = rng.uniform(0.5, 2.0, N_PAIRS)
    vx = rng.uniform(-2.0, 10.0, N_PAIRS)
    beta = rng.uniform(0.3, 2.9, N_PAIRS)
    phi = rng.uniform(-math.pi, math.pi, N_PAIRS)
    phi_dot = rng.normal(0.0, 3.0, N_PAIRS)
    return y, vx, beta, phi, phi_dot


def test_slipper_with_rc_zero_is_slip_with_the_total_mass():
    p = SLIP_PARAMS
    slipper = SLIPPER(SLIPPERParams(m_f=M_F, m_b=p.m - M_F, r_c=0.0, I=I_SMALL, k=p.k,
                                    l0=p.l0, g=p.g))
    slip = SLIP(p)
    rng = np.random.default_rng(2024)
    y, vx, beta, phi, phi_dot = _strides(rng)
    b = slipper.stride_batch(np.column_stack([y, vx, phi, phi_dot]), beta[:, None])
    if isinstance(slip, HasStrideBatch):
        sb = slip.stride_batch(np.column_stack([y, vx]), beta[:, None])
        slip_fail, slip_state = sb.failure, sb.state
    else:
        runs = [slip.stride(np.array([y[i], vx[i]]), np.array([beta[i]]))
                for i in range(N_PAIRS)]
        slip_fail = [s.failure for s in runs]
        slip_state = np.array([s.state for s in runs])
    shortcut, no_load = _slip_shortcut(), _slip_no_load()
    unexplained, kinds, both_ok = [], {"shortcut": 0, "no_load": 0}, 0
    slipper_fail = b.failure  # (a property that builds the list: read it once)
    for i in range(N_PAIRS):
        a, s = slipper_fail[i], slip_fail[i]
        if a is None and s is None:
            both_ok += 1
            assert np.max(np.abs(b.state[i, :2] - slip_state[i])) <= STATE_TOL, i
            continue
        if a == s:
            continue
        ld = _touchdown_l_dot(y[i], vx[i], beta[i], p)
        if shortcut and vx[i] <= 0.0 and s == "reversed" and a == (
                "no_touchdown" if not ld < 0.0 else "reversed"):
            kinds["shortcut"] += 1
        elif no_load and ld >= 0.0 and s == "no_flight" and a == "no_touchdown":
            kinds["no_load"] += 1
        else:
            unexplained.append((i, a, s, y[i], vx[i], beta[i]))
    print(f"{N_PAIRS} pairs, {both_ok} both succeed; mismatches from SLIP's known defects: "
          f"{kinds} (defects present: shortcut={shortcut}, no_load={no_load})")
    assert both_ok > N_PAIRS // 10
    assert not unexplained, unexplained[:10]
    if not (shortcut or no_load):
        assert kinds == {"shortcut": 0, "no_load": 0}
