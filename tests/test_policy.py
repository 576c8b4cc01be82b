"""The shared policy interface: callable, SB3-style predict, exact Jacobians."""
from __future__ import annotations

import numpy as np
import pytest

from slip_envs.agents.policy import FunctionPolicy, LinearPolicy


def _central(f, x, h=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.column_stack(cols)


def test_linear_policy_jacobian_matches_differences_inside_and_at_the_bounds():
    pol = LinearPolicy([1.0, 5.0], [1.2, 0.0], [[0.3, -0.1], [2.0, 1.0]],
                       low=[0.8, -0.5], high=[1.5, 0.5])
    inside = np.array([1.01, 5.02])
    np.testing.assert_allclose(pol.jacobian(inside), _central(pol, inside), atol=1e-8)
    # second component saturates (2.0*0.5 + 1.0*0.5 > 0.5): its row is zero, the other is K
    clipped = np.array([1.5, 5.5])
    J = pol.jacobian(clipped)
    np.testing.assert_allclose(J, _central(pol, clipped), atol=1e-8)
    assert np.all(J[1] == 0.0) and np.all(J[0] == pol.K[0])


def test_predict_accepts_single_and_batched_observations():
    pol = FunctionPolicy(lambda x: np.array([x.sum()]), name="sum")
    a, state = pol.predict(np.array([1.0, 2.0]))
    assert state is None and a.dtype == np.float32 and a.tolist() == [3.0]
    batch, _ = pol.predict(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert batch.shape == (2, 1) and batch[:, 0].tolist() == [3.0, 7.0]


def test_linear_policy_rejects_a_gain_of_the_wrong_shape():
    with pytest.raises(ValueError, match="K must have shape"):
        LinearPolicy([0.0, 0.0], [0.0], [[1.0, 2.0, 3.0]])
