"""SLIPPER.stride_batch / SLIPPERTouchdown.stride_batch: N strides in one compiled,
parallel call, every row bit-identical to ``stride`` on the same inputs, bad input
rejected for the whole batch with the offending row named."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.models import _slipper_kernel as K
from slip_envs.models.base import FAILURES, HasStrideBatch, StrideBatch
from slip_envs.models.slipper import SLIPPER, SLIPPERParams, SLIPPERTouchdown

#: params reaching every failure reason (the source's units, no link: r_c = 0)
SOFT = SLIPPERParams.source(k_tilde=9.0, r_c=0.0)
#: rows of SOFT reaching each failure reason (apex state, beta), each confirmed by the
#: scipy reference (tests/test_slipper_accuracy.py); integration_failed needs an
#: unreachable tolerance, below
REASON_ROWS = {
    "no_touchdown": ([2.3259846161011417, 0.8412262739581198, 1.2940638143982073,
                      1.0067243153057943], 2.7964744228922243),
    "fell": ([1.4429814122259543, 2.4831077814613254, 0.5811181041963531,
              0.36457239618607573], 0.2744096057562846),
    "reversed": ([1.5244443015977591, 0.40212509174149424, -0.2924567509650886,
                  -0.7819084623568421], 0.9082460191929935),
    "no_flight": ([1.6819183866906933, 2.851391088977806, 0.33043707618338714,
                   -1.303157231604361], 1.0419449204283107),
    "no_liftoff": ([0.9854507299884602, 0.07518164062499999, 0.0, 0.0], 1.4),
    None: ([2.3344853934219776, 1.6144299396578345, -0.7364540870016669,
            -0.16290994799305278], 1.0186260390874413),
}
INFO_KEYS = ("stride_length", "energy", "hip_work", "touchdown_speed", "touchdown_delta",
             "foot_x", "touchdown_state", "liftoff_state", "steps")


def _same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def _check_rows(model, states, actions, grounds=None):
    b = model.stride_batch(states, actions, grounds)
    assert isinstance(b, StrideBatch) and len(b) == len(states)
    names = b.failure
    for i in range(len(states)):
        g = 0.0 if grounds is None else float(grounds[i])
        s = model.stride(states[i], actions[i], ground=g)
        assert names[i] == s.failure
        assert _same(b.state[i], s.state), i
        assert _same(b.t_stance[i], s.t_stance) and _same(b.t_flight[i], s.t_flight), i
        for key in INFO_KEYS:
            assert _same(b.info[key][i], s.info[key]), (i, key)
    return b


def test_the_models_have_the_batch_ability():
    assert isinstance(SLIPPER(SOFT), HasStrideBatch)
    assert isinstance(SLIPPERTouchdown(SOFT, speed=1.0), HasStrideBatch)


def test_every_failure_reason_row_is_bit_identical_to_stride():
    m = SLIPPER(SOFT)
    states = np.array([r[0] for r in REASON_ROWS.values()])
    actions = np.array([[r[1]] for r in REASON_ROWS.values()])
    b = _check_rows(m, states, actions)
    assert b.failure == list(REASON_ROWS)
    assert set(b.failure) | {"integration_failed", "double_support"} == set(FAILURES) | {None}
    # integration_failed: an unreachable error tolerance (a test-only configuration)
    strict = SLIPPER(SOFT)
    strict._set_config(K.Config(*strict._cfg)._replace(step_tol=1e-30))
    b2 = _check_rows(strict, states[-1:], actions[-1:])
    assert b2.failure == ["integration_failed"]
    assert math.isfinite(b2.info["hip_work"][0])


def test_random_rows_are_bit_identical_to_stride():
    rng = np.random.default_rng(7)
    n = 300
    for p in (SLIPPERParams(), SLIPPERParams(hip_mode="p", hip_gain=840.0,
                                             pitch_rate_action=True)):
        m = SLIPPER(p)
        states = np.column_stack([rng.uniform(0.3, 1.5, n), rng.uniform(-1.0, 9.0, n),
                                  rng.uniform(-math.pi, math.pi, n), rng.normal(0, 5, n)])
        beta = rng.uniform(0.6, 2.0, n)
        actions = (beta[:, None] if not p.pitch_rate_action
                   else np.column_stack([beta, rng.normal(0, 1, n)]))
        grounds = rng.uniform(-0.1, 0.1, n)
        b = _check_rows(m, states, actions, grounds)
        assert len(set(b.failure)) >= 3


@pytest.mark.parametrize("velocity", ["hip", "com"])
@pytest.mark.parametrize("speed", [1.0, None])
def test_touchdown_batch_rows_are_bit_identical_to_stride(velocity, speed):
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="p")
    m = SLIPPERTouchdown(p, speed=speed, velocity=velocity)
    rng = np.random.default_rng(11)
    n = 60
    red = np.column_stack([rng.uniform(-0.3, 0.6, n), rng.normal(0, 0.5, n),
                           rng.normal(0, 0.3, n)])
    states = red if speed is not None else np.column_stack([rng.uniform(0.5, 1.5, n), red])
    actions = np.full((n, 1), math.radians(66))
    b = _check_rows(m, states, actions)
    for i in range(n):
        s = m.stride(states[i], actions[i])
        assert _same(b.info["speed"][i], s.info["speed"])
        assert _same(b.info["apex"][i], s.info["apex"])


def test_bad_batch_input_is_rejected_naming_the_row():
    m = SLIPPER(SOFT)
    good = np.array([[1.0, 1.0, 0.1, 0.2]] * 4)
    acts = np.full((4, 1), 1.15)
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="row 2"):
        m.stride_batch(bad, acts)
    bad_beta = acts.copy()
    bad_beta[1, 0] = 3.5
    with pytest.raises(ValueError, match="row 1"):
        m.stride_batch(good, bad_beta)
    with pytest.raises(ValueError, match="row 3"):
        m.stride_batch(good, acts, np.array([0.0, 0.0, 0.0, math.inf]))
    for wrong in (good.astype(bool), good.astype(complex), good.astype(str)):
        with pytest.raises(ValueError, match="real numbers"):
            m.stride_batch(wrong, acts)
    with pytest.raises(ValueError, match="shape"):
        m.stride_batch(good[:, :3], acts)
    with pytest.raises(ValueError, match="shape"):
        m.stride_batch(good, acts[:3])
    with pytest.raises(ValueError, match="phi_dot_des"):
        m.stride_batch(good, np.full((4, 2), 1.15))
    # integers are converted, not rejected
    ints = m.stride_batch(np.array([[1, 1, 0, 0]]), np.array([[1]]))
    assert ints.failure[0] == m.stride([1.0, 1.0, 0.0, 0.0], [1.0]).failure
    with pytest.raises(ValueError, match="speed"):
        SLIPPERTouchdown(SOFT, speed=None).stride_batch([[-1.0, 0.1, 0.0, 0.0]], [[1.15]])
