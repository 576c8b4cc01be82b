"""Hopper.stride_batch (issue 14.1): N strides in one compiled parallel call, every row
bit-identical to ``stride`` on the same inputs, for every outcome; bad input rejected for
the whole batch, naming the row."""
from __future__ import annotations

import numpy as np
import pytest

from slip_envs.models import Hopper, HopperParams
from slip_envs.models.base import FAILURES, HasStrideBatch

MODES = [dict(), dict(pitch_control="continuous", kp=0.4, kd=0.05),
         dict(vertical="spring"), dict(vertical="spring", pitch_control="continuous", kp=0.4,
                                       kd=0.05)]
IMPULSE_INFO = {"dx", "energy", "impulse", "impulse_moment", "apex_height", "stride_length"}
SPRING_INFO = IMPULSE_INFO | {"t_max_compression", "z_c", "liftoff_force", "pitch_steps"}


def assert_rows_match_strides(model: Hopper, X: np.ndarray, U: np.ndarray,
                              G: np.ndarray | None) -> list[str | None]:
    b = model.stride_batch(X, U, G)
    assert len(b) == X.shape[0] and b.state.shape == X.shape
    spring = len(model.state_names) == 3
    assert set(b.info) == (SPRING_INFO if spring else IMPULSE_INFO)
    for i in range(X.shape[0]):
        g = 0.0 if G is None else float(G[i])
        s = model.stride(X[i], U[i], ground=g)
        np.testing.assert_array_equal(b.state[i], s.state)  # NaN == NaN here
        assert b.failure[i] == s.failure
        np.testing.assert_array_equal(b.t_stance[i], s.t_stance)
        np.testing.assert_array_equal(b.t_flight[i], s.t_flight)
        for k, v in s.info.items():
            np.testing.assert_array_equal(b.info[k][i], v, err_msg=f"row {i}, info {k}")
    return b.failure


@pytest.mark.parametrize("kwargs", MODES)
def test_random_rows_bit_identical(kwargs):
    model = Hopper(HopperParams(**kwargs))
    assert isinstance(model, HasStrideBatch)
    rng = np.random.default_rng(7)
    n = 64
    X = np.column_stack([rng.normal(0, 0.3, n), rng.normal(0, 2.0, n), rng.uniform(0.2, 4.0, n)])
    X = X[:, :len(model.state_names)]
    U = rng.normal(0.0, 0.03, (n, 1))
    G = rng.uniform(-0.2, 0.2, n) if len(model.state_names) == 3 else None
    assert_rows_match_strides(model, X, U, G)


def test_every_spring_failure_reason_bit_identical():
    """One batch with a success and every spring failure: no_flight (ẏ <= 0),
    no_touchdown (ground above the apex), fell (a 40 m/s landing collapses the leg),
    no_liftoff (an actuator below the no-hopping threshold, slow landing) and
    integration_failed (an energy that overflows)."""
    model = Hopper(HopperParams(vertical="spring", f=2.0))  # f* = 3.72 N
    X = np.array([[0.1, 0.2, 3.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 40.0],
                  [0.0, 0.0, 0.3], [0.0, 1e160, 3.0]])
    U = np.full((6, 1), 0.01)
    G = np.array([0.05, 0.0, 0.2, 0.0, 0.0, 0.0])
    got = assert_rows_match_strides(model, X, U, G)
    assert got == [None, "no_flight", "no_touchdown", "fell", "no_liftoff", "integration_failed"]


def test_continuous_spring_step_bound_failure_bit_identical():
    # kp = 1e8: beyond the Magnus step bound (kp = 1e6 now succeeds in ~6300 steps)
    model = Hopper(HopperParams(vertical="spring", f=50.0, pitch_control="continuous",
                                kp=1e8, kd=0.0))
    X = np.array([[0.1, -0.3, 5.0], [0.0, 0.0, 0.0]])
    got = assert_rows_match_strides(model, X, np.full((2, 1), 0.01), None)
    assert got == ["integration_failed", "no_flight"]
    assert set(got) <= set(FAILURES)


@pytest.mark.parametrize("kwargs", MODES[:2])
def test_impulse_failure_rows_bit_identical(kwargs):
    model = Hopper(HopperParams(**kwargs))
    X = np.array([[0.1, 0.2], [0.0, 1e160], [1e308, 1e308]])
    got = assert_rows_match_strides(model, X, np.zeros((3, 1)), np.zeros(3))
    assert got == [None, "integration_failed", "integration_failed"]


@pytest.mark.parametrize("kwargs", MODES)
def test_empty_batch(kwargs):
    model = Hopper(HopperParams(**kwargs))
    b = model.stride_batch(np.zeros((0, len(model.state_names))), np.zeros((0, 1)))
    assert len(b) == 0 and b.state.shape == (0, len(model.state_names))


@pytest.mark.parametrize("kwargs", MODES)
def test_bad_batches_rejected_naming_the_row(kwargs):
    model = Hopper(HopperParams(**kwargs))
    n = len(model.state_names)
    X = np.ones((5, n))
    U = np.zeros((5, 1))
    bad = X.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="row 3"):
        model.stride_batch(bad, U)
    bad_u = U.copy()
    bad_u[2, 0] = np.inf
    with pytest.raises(ValueError, match="row 2"):
        model.stride_batch(X, bad_u)
    for states, actions in ((X[:, :1], U), (X, U[:4]), (X, np.zeros((5, 2))), (X[0], U[0]),
                            (X.astype(bool), U), (X, U.astype(complex))):
        with pytest.raises(ValueError):
            model.stride_batch(states, actions)
    with pytest.raises(ValueError, match="grounds"):
        model.stride_batch(X, U, np.zeros(4))
    with pytest.raises(ValueError, match="grounds"):
        model.stride_batch(X, U, np.array([0.0, 0.0, np.nan, 0.0, 0.0]))
    # int arrays are converted
    b = model.stride_batch(X.astype(np.int64), U.astype(np.int64))
    np.testing.assert_array_equal(b.state, model.stride_batch(X, U).state)


def test_impulse_batch_rejects_uneven_ground_naming_the_row():
    with pytest.raises(ValueError, match="row 1"):
        Hopper().stride_batch(np.zeros((3, 2)), np.zeros((3, 1)), np.array([0.0, 0.1, 0.0]))


@pytest.mark.parametrize("kwargs, n", [(MODES[0], 260_000), (MODES[3], 520)])
def test_batches_on_all_threads_are_bit_identical(kwargs, n):
    """Batches large enough to run on numba's threads (run_batch's work threshold)."""
    from slip_envs.models._hopper_base import PARALLEL_MIN_WORK_US

    model = Hopper(HopperParams(**kwargs))
    cost = 0.02 if len(model.state_names) == 2 else model.row_cost_us
    assert n * cost >= PARALLEL_MIN_WORK_US
    rng = np.random.default_rng(11)
    X = np.column_stack([rng.normal(0, 0.3, n), rng.normal(0, 2.0, n), rng.uniform(0.2, 4.0, n)])
    X = X[:, :len(model.state_names)]
    U = rng.normal(0.0, 0.03, (n, 1))
    b = model.stride_batch(X, U)
    for i in range(0, n, max(1, n // 2000)):  # a sample of the rows
        s = model.stride(X[i], U[i])
        np.testing.assert_array_equal(b.state[i], s.state)
        assert b.t_stance[i] == s.t_stance and b.info["energy"][i] == s.info["energy"]
