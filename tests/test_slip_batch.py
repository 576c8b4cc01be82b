"""SLIP.stride_batch and SLIPTouchdown.stride_batch: each row bit-identical to
``stride`` on the same inputs (every outcome, random rows, uneven ground, one or all
threads), bad input rejected for the whole batch with the offending row named."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.models import FAILURES, SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models._slip_kernels import ApexStride, apex_stride_values
from slip_envs.models.base import FAILURE_CODES, HasStrideBatch, StrideBatch

DEG = math.pi / 180.0
HUMAN = SLIPParams()

#: one apex stride per outcome: (state, beta [rad], ground [m])
OUTCOMES = {
    None: ([1.0, 5.0], 68 * DEG, 0.0),
    "no_touchdown": ([0.5, 5.0], 68 * DEG, 0.0),
    "fell": ([50.0, 5.0], 0.1, 0.0),
    "reversed": ([0.95, 1.0], 50 * DEG, 0.0),
    "no_liftoff": ([1.0, 5.0], 68 * DEG, 0.0),  # with a short stance cap, below
    "no_flight": ([1.8113787000437964, 0.9524524749551166], 139.20802804815128 * DEG, 0.0),
    "integration_failed": ([1.0, 1e155], 68 * DEG, 0.0),  # v² overflows
}


def _assert_row_is_stride(b: StrideBatch, i: int, s) -> None:
    assert b.failure[i] == s.failure
    assert FAILURE_CODES[int(b.code[i])] == s.failure
    np.testing.assert_array_equal(b.state[i], s.state)
    np.testing.assert_array_equal([b.t_stance[i], b.t_flight[i]], [s.t_stance, s.t_flight])
    for key in ("stride_length", "energy", "t_fall"):
        np.testing.assert_array_equal(b.info[key][i], s.info.get(key, math.nan))
    np.testing.assert_array_equal(b.info["stance_end"][i],
                                  s.info.get("stance_end", (math.nan,) * 4))


def test_slip_models_have_the_batch_ability():
    assert isinstance(SLIP(), HasStrideBatch)
    assert isinstance(SLIPTouchdown(), HasStrideBatch)


@pytest.mark.parametrize("threads", [None, 1])
def test_every_outcome_is_the_stride_row_by_row(threads):
    assert set(OUTCOMES) == {None, *FAILURES} - {"double_support"}
    for reason, (state, beta, ground) in OUTCOMES.items():
        model = SLIP(HUMAN, stance_time_cap=0.05 if reason == "no_liftoff" else None)
        s = model.stride(np.array(state), np.array([beta]), ground=ground)
        assert s.failure == reason
        b = model.stride_batch([state], [[beta]], [ground], threads=threads)
        _assert_row_is_stride(b, 0, s)


def test_random_rows_are_the_strides():
    model = SLIP(HUMAN)
    rng = np.random.default_rng(3)
    n = 600
    states = np.column_stack([rng.uniform(0.5, 3.0, n), rng.uniform(-2.0, 30.0, n)])
    actions = rng.uniform(0.05, math.pi - 0.05, (n, 1))
    grounds = rng.uniform(-0.3, 0.3, n)
    b = model.stride_batch(states, actions, grounds)
    assert len(b) == n and b.state.shape == (n, 2)
    assert len(set(b.failure)) >= 5  # the rows reach most outcomes
    for i in range(n):
        _assert_row_is_stride(b, i, model.stride(states[i], actions[i], ground=grounds[i]))
    one = model.stride_batch(states, actions, grounds, threads=1)
    for field in ("state", "code", "t_stance", "t_flight"):
        np.testing.assert_array_equal(getattr(one, field), getattr(b, field))


def test_the_unpacked_fields_of_stride_are_the_kernels_by_name():
    """SLIP.stride reads the kernel's fields by unpacking; the named tuple must agree."""
    model = SLIP(HUMAN)
    p = model.params
    s = model.stride(np.array([1.0, 5.0]), np.array([68 * DEG]))
    r = tuple.__new__(ApexStride, apex_stride_values(
        1.0, 5.0, 68 * DEG, 0.0, p.m, p.k / p.m, p.l0, p.g, model._h, model.stance_time_cap))
    assert (r.code, r.t_stance, r.t_flight) == (0, s.t_stance, s.t_flight)
    assert (r.y, r.vx) == tuple(s.state)
    assert s.info == {"stride_length": r.stride_length, "energy": r.energy,
                      "t_fall": r.t_fall, "stance_end": r.stance_end}


def test_an_empty_batch():
    b = SLIP().stride_batch(np.zeros((0, 2)), np.zeros((0, 1)))
    assert len(b) == 0 and b.state.shape == (0, 2)


@pytest.mark.parametrize("states, actions, grounds, match", [
    ([[1.0, 5.0], [1.0, math.nan]], [[1.2], [1.2]], None, "row 1"),
    ([[1.0, 5.0], [1.0, 5.0]], [[1.2], [3.5]], None, r"row 1 .*\(0, pi\)|\(0, pi\).*row 1"),
    ([[1.0, 5.0], [1.0, 5.0]], [[1.2], [1.2]], [0.0, math.inf], "row 1|finite"),
    ([[1.0, 5.0, 0.0]], [[1.2]], None, "shape"),
    ([[1.0, 5.0]], [[1.2], [1.2]], None, "shape"),
    ([[1.0, 5.0]], [[1.2]], [0.0, 0.0], "shape"),
    ([[True, True]], [[1.2]], None, "real"),
    ([["1", "5"]], [[1.2]], None, "real"),
    ([[1.0, 5.0]], [[1.2 + 0j]], None, "real"),
])
def test_bad_batches_are_value_errors_naming_the_row(states, actions, grounds, match):
    with pytest.raises(ValueError, match=match):
        SLIP().stride_batch(np.array(states), np.array(actions),
                            None if grounds is None else np.array(grounds))


@pytest.mark.parametrize("threads", [0, 99, 1.5, True, "2"])
def test_bad_thread_counts_are_value_errors(threads):
    with pytest.raises(ValueError, match="threads"):
        SLIP().stride_batch([[1.0, 5.0]], [[1.2]], threads=threads)


def test_int_batches_are_converted():
    model = SLIP()
    a = model.stride_batch(np.array([[1, 5], [2, 6]]), np.array([[1], [1]]))
    b = model.stride_batch(np.array([[1.0, 5.0], [2.0, 6.0]]), np.array([[1.0], [1.0]]))
    np.testing.assert_array_equal(a.state, b.state)


def test_touchdown_batches_are_the_strides():
    model = SLIPTouchdown(HUMAN, speed=5.0)
    rng = np.random.default_rng(4)
    n = 300
    deltas = rng.uniform(-0.2, 0.8, (n, 1))
    actions = rng.uniform(0.6, 1.6, (n, 1))
    b = model.stride_batch(deltas, actions)
    assert len(set(b.failure)) >= 3
    for i in range(n):
        s = model.stride(deltas[i], actions[i])
        assert b.failure[i] == s.failure
        np.testing.assert_array_equal(b.state[i], s.state)
        np.testing.assert_array_equal([b.t_stance[i], b.t_flight[i]], [s.t_stance, s.t_flight])
        np.testing.assert_array_equal(b.info["energy"][i], s.info.get("energy", math.nan))
        np.testing.assert_array_equal(b.info["stride_length"][i],
                                      s.info.get("stride_length", math.nan))
    with pytest.raises(ValueError, match="row 1"):
        model.stride_batch(deltas[:2], actions[:2], [0.0, 0.1])
    with pytest.raises(ValueError, match="row 0"):
        model.stride_batch([[math.nan]], [[1.2]])
