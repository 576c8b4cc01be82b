"""slip_envs/SLIP-v0: reward, action clipping, failures, terrain, keyword validation,
reset states, rendering and time limit. The conventions every env shares (checkers,
determinism, pickling, types, bad input, rendering modes, registration) are in
tests/test_env_conformance.py.

Fixed points come from brentq on the model's stride and are cross-checked against the
independent scipy reference (tests/reference_slip.py), so "reward is 1 at the target"
is checked against physics, not against numbers the env produced itself.
"""
from __future__ import annotations

import functools
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

import slip_envs  # noqa: F401  (registers the ids)
from reference_slip import reference_apex_stride
from slip_envs.envs.slip import SLIPEnv
from slip_envs.models import SLIP, SLIPParams

ENV_ID = "slip_envs/SLIP-v0"
DEG = math.pi / 180.0  # one degree [rad]


@functools.lru_cache(maxsize=None)
def fixed_point_beta(y: float = 1.0, vx: float = 5.0) -> float:
    """Touchdown angle [rad] that maps apex (y, vx) to itself on flat ground.

    Energy is conserved, so matching the apex height y alone makes (y, vx) a fixed point.
    """
    model = SLIP()
    state = np.array([y, vx])

    def height_error(beta: float) -> float:
        s = model.stride(state, np.array([beta]))
        assert s.failure is None, s.failure
        return s.state[0] - y

    return brentq(height_error, 60 * DEG, 72 * DEG, xtol=1e-15, rtol=1e-15)


def _act(beta: float) -> np.ndarray:
    return np.array([beta], dtype=np.float32)


def _actions(n: int, seed: int = 7) -> list[np.ndarray]:
    """Angles scattered around the 1 m / 5 m/s gait, so episodes last a while (the gait
    is stable; with small reset noise and roughness the runner survives 100+ strides)."""
    rng = np.random.default_rng(seed)
    b = fixed_point_beta()
    return [_act(b + rng.uniform(-0.5, 0.5) * DEG) for _ in range(n)]


def test_stride_facts_match_the_reference():
    """info's stance and flight times agree with the scipy reference for the same stride."""
    beta = 67 * DEG
    env = SLIPEnv()
    env.reset(options={"state": [1.0, 5.0]})
    obs, r, term, trunc, info = env.step(np.array([beta]))
    ref_state, t_stance, t_flight = reference_apex_stride([1.0, 5.0], beta)
    assert not term
    np.testing.assert_allclose(env.state, ref_state, rtol=1e-9)
    np.testing.assert_allclose(obs, ref_state.astype(np.float32), rtol=1e-6)
    assert info["t_stance"] == pytest.approx(t_stance, rel=1e-9)
    assert info["t_flight"] == pytest.approx(t_flight, rel=1e-9)
    assert info["duty_factor"] == pytest.approx(t_stance / (t_stance + t_flight), rel=1e-9)


# ---------------------------------------------------------------------------------
# reward
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("target", [(1.0, 5.0), (1.05, 4.0)])
def test_reward_is_one_on_a_target_that_is_a_fixed_point(target):
    beta = fixed_point_beta(*target)
    # independent check that (target, beta) is a fixed point: the scipy reference
    ref_state, _, _ = reference_apex_stride(list(target), beta)
    np.testing.assert_allclose(ref_state, target, rtol=1e-9)

    env = gym.make(ENV_ID, target=target)
    env.reset(seed=0, options={"state": list(target)})
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.array([beta]))
        assert not term
        assert r > 0.999999
        np.testing.assert_allclose(obs, np.float32(target), rtol=1e-6)
    # off the fixed point the reward is strictly smaller, and it falls with the error
    rewards = []
    for dbeta in (0.5 * DEG, 1.5 * DEG):
        env.reset(options={"state": list(target)})
        rewards.append(env.step(np.array([beta + dbeta]))[1])
    assert 0.0 < rewards[1] < rewards[0] < 0.999


# ---------------------------------------------------------------------------------
# actions
# ---------------------------------------------------------------------------------
def test_out_of_range_action_is_clipped_and_flagged():
    env = gym.make(ENV_ID)
    low, high = float(env.action_space.low[0]), float(env.action_space.high[0])
    for outside, edge in ((high + 0.3, high), (low - 0.3, low), (100.0, high)):
        env.reset(options={"state": [1.2, 5.0]})
        o_out, r_out, t_out, _, i_out = env.step(np.array([outside], dtype=np.float32))
        env.reset(options={"state": [1.2, 5.0]})
        o_edge, r_edge, t_edge, _, i_edge = env.step(np.array([edge], dtype=np.float32))
        assert i_out["action_clipped"] is True
        assert i_edge["action_clipped"] is False
        assert o_out.tobytes() == o_edge.tobytes() and r_out == r_edge and t_out == t_edge
        assert i_out["failure"] == i_edge["failure"]
    env.reset(options={"state": [1.0, 5.0]})
    info = env.step(_act(fixed_point_beta()))[4]
    assert info["action_clipped"] is False


# ---------------------------------------------------------------------------------
# failures
# ---------------------------------------------------------------------------------
def test_no_touchdown_terminates_with_zero_reward():
    env = gym.make(ENV_ID)
    obs0, _ = env.reset(seed=0, options={"state": [0.5, 5.0]})
    # the hip would touch down at l0 sin(80°) ≈ 0.985 m, above the 0.5 m apex
    obs, r, term, trunc, info = env.step(_act(80 * DEG))
    assert info["failure"] == "no_touchdown"
    assert term is True and trunc is False
    assert r == 0.0 and type(r) is float
    assert env.observation_space.contains(obs)
    assert info["t_stance"] is None and info["energy"] is None


def test_fell_or_other_failure_terminates():
    """A very flat leg at low speed cannot vault: the stride fails with a named reason."""
    env = SLIPEnv()
    env.reset(options={"state": [1.0, 1.0]})
    obs, r, term, trunc, info = env.step(np.array([46 * DEG]))
    assert term is True and r == 0.0
    assert info["failure"] in {"fell", "reversed", "no_flight", "no_liftoff"}


# ---------------------------------------------------------------------------------
# terrain
# ---------------------------------------------------------------------------------
def _lag1_autocorrelation(x: np.ndarray) -> float:
    d = x - x.mean()
    return float(np.dot(d[:-1], d[1:]) / np.dot(d, d))


def _check_independent_uniform(h: np.ndarray, r: float) -> None:
    n = h.size
    sigma = r / math.sqrt(3.0)  # std of U(-r, r)
    assert (np.abs(h) <= r).all()
    assert abs(h.mean()) < 4.0 * sigma / math.sqrt(n)  # no drift
    assert abs(_lag1_autocorrelation(h)) < 4.0 / math.sqrt(n)  # not a random walk (≈ 1)
    assert h.std() == pytest.approx(sigma, rel=0.15)  # roughness really applied


def test_ground_draws_are_independent_and_bounded():
    r = 0.04
    env = SLIPEnv(roughness=r)
    env.reset(seed=11)
    h = np.array([env._next_ground(env.np_random) for _ in range(4000)])
    _check_independent_uniform(h, r)


def test_rough_run_ground_bounded_and_energy_conserved_in_absolute_frame():
    r = 0.02
    env = gym.make(ENV_ID, roughness=r, max_episode_steps=10_000)
    env.reset(seed=3, options={"state": [1.0, 5.0]})
    base = env.unwrapped
    p = base.model.params
    energy0 = 0.5 * p.m * 5.0**2 + p.m * p.g * 1.0  # J; the first stance's ground is 0
    beta = _act(fixed_point_beta())  # the 1 m / 5 m/s gait is stable: it rides the bumps
    grounds = []
    for _ in range(500):
        obs, rew, term, trunc, info = env.step(beta)
        assert not (term or trunc), info["failure"]
        g_abs = info["ground"]
        grounds.append(g_abs)
        y, vx = base.state  # float64 apex, y above this stance's ground
        energy = 0.5 * p.m * vx**2 + p.m * p.g * (y + g_abs)
        assert energy == pytest.approx(energy0, rel=1e-9)
        assert info["energy"] == pytest.approx(energy0, rel=1e-9)
    _check_independent_uniform(np.array(grounds), r)


def test_flat_by_default():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    for a in _actions(30):
        info = env.step(a)[4]
        assert info["ground"] == 0.0


# ---------------------------------------------------------------------------------
# keyword validation
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"params": {"m": -80.0}}, r"\bm\b.*> 0.*-80"),
        ({"params": {"k": 0.0}}, r"\bk\b.*> 0"),
        ({"params": {"mass": 80.0}}, r"mass.*allowed fields: m, k, l0, g"),
        ({"params": "human"}, r"params"),
        ({"roughness": -0.01}, r"roughness.*>= 0"),
        ({"roughness": math.nan}, r"roughness"),
        ({"target": (1.0,)}, r"target"),
        ({"target": (math.nan, 5.0)}, r"target"),
        ({"target": (-1.0, 5.0)}, r"target"),
        ({"target": (1.0, 0.0)}, r"target"),
        ({"target": (10.0, 5.0)}, r"target"),  # above the observation box
        ({"beta_range": (1.2, 0.8)}, r"beta_range"),
        ({"beta_range": (0.0, 1.0)}, r"beta_range"),
        ({"beta_range": (1.0, 4.0)}, r"beta_range"),
        ({"beta_range": (1.0,)}, r"beta_range"),
        ({"render_mode": "bogus"}, r"render_mode.*rgb_array"),
    ],
)
def test_bad_kwargs_raise_helpful_value_error(kwargs, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gym.make warns about an unknown render_mode first
        with pytest.raises(ValueError, match=match):
            gym.make(ENV_ID, **kwargs)


@pytest.mark.parametrize("state, match", [
    ([10.0, 50.0], r"y = 10\.0 is outside the observation box; allowed: y in \[0, 4\], "
                   r"vx in \[0, 20\]"),
    ([1.0, 50.0], r"vx = 50\.0 is outside the observation box"),
    ([-1.0, -1.0], r"y = -1\.0 is outside the observation box"),
    ([0.0, 5.0], r"not a physical state: the apex height y must be > 0 m"),
])
def test_reset_state_outside_the_box_or_unphysical_is_a_value_error(state, match):
    env = SLIPEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(options={"state": state})
    # before this check, [10, 50] started an episode whose observation was clipped to
    # [4, 20] while info["state"] said [10, 50]: the observation must be the state
    obs, info = env.reset(options={"state": [3.9, 19.0]})
    np.testing.assert_allclose(obs, info["state"].astype(np.float32))


def test_nominal_state_is_the_target_and_the_reset_centre():
    env = gym.make(ENV_ID, target=(1.05, 4.0), reset_noise=0.0)
    np.testing.assert_array_equal(env.unwrapped.nominal_state(), [1.05, 4.0])
    _, info = env.reset(seed=3)
    np.testing.assert_array_equal(info["state"], [1.05, 4.0])
    # the nominal action is the middle of the touchdown-angle box
    assert env.unwrapped.nominal_action() == pytest.approx([67.5 * DEG])


def test_params_keyword_takes_a_dataclass_or_a_dict():
    small = SLIPParams(m=1.0, k=1250.0, l0=0.2, g=9.81)
    for value in (small, {"m": 1.0, "k": 1250.0, "l0": 0.2, "g": 9.81}):
        env = gym.make(ENV_ID, params=value, target=(0.2, 2.0))
        assert env.unwrapped.model.params == small


# ---------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------
def test_pose_puts_the_foot_at_the_touchdown_angle():
    """The reset frame's leg: from the point mass at the apex height, at beta from the
    ground, foot ahead of the hip."""
    env = SLIPEnv(render_mode="rgb_array")
    env.reset(options={"state": [1.2, 5.0]})
    beta = 70 * DEG
    pose = env._pose(env.state, np.array([beta]))
    assert pose.mass == (0.0, 1.2) and pose.bob is None and pose.pitch is None
    np.testing.assert_allclose(pose.foot, [math.cos(beta), 1.2 - math.sin(beta)], rtol=1e-15)


def test_render_after_no_touchdown_draws_the_start_state():
    """A stride that fails before touchdown records nothing: the frame shows the apex it
    started from with the attempted leg (not a blank "no stride" frame, not a crash)."""
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(options={"state": [0.5, 5.0]})
    fresh = env.render()
    info = env.step(_act(80 * DEG))[4]
    assert info["failure"] == "no_touchdown"
    frame = env.render()
    assert frame.shape == fresh.shape and not np.array_equal(frame, fresh)


# ---------------------------------------------------------------------------------
# time limit
# ---------------------------------------------------------------------------------
def test_truncated_after_200_strides():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 200
    beta = np.array([fixed_point_beta()])  # a stable fixed point: the runner never falls
    env.reset(seed=0, options={"state": [1.0, 5.0]})
    for i in range(1, 201):
        obs, r, term, trunc, info = env.step(beta)
        assert term is False, info["failure"]
        assert trunc is (i == 200)
        assert r > 0.999999
