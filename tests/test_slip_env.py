"""slip_envs/SLIP-v0: Gymnasium and SB3 conventions, determinism, pickling, reward,
action handling, failures, terrain, keyword validation, rendering and time limit.

Fixed points come from brentq on the model's stride and are cross-checked against the
independent scipy reference (tests/reference_slip.py), so "reward is 1 at the target"
is checked against physics, not against numbers the env produced itself.
"""
from __future__ import annotations

import copy
import functools
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from scipy.optimize import brentq
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import slip_envs  # noqa: F401  (registers the ids)
from reference_slip import reference_apex_stride
from slip_envs.envs.slip import SLIPEnv
from slip_envs.models import SLIP, SLIPParams

ENV_ID = "slip_envs/SLIP-v0"
DEG = math.pi / 180.0  # one degree [rad]
INFO_KEYS = {"t_stance", "t_flight", "duty_factor", "stride_length", "energy", "failure",
             "ground", "action_clipped"}
# the only checker warning we accept: SB3's advice to normalise the action Box to [-1, 1]
# (beta in radians is the documented action)
ALLOWED_WARNING = "symmetric and normalized"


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


def _checker_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if ALLOWED_WARNING not in str(w.message)]


# ---------------------------------------------------------------------------------
# env checkers
# ---------------------------------------------------------------------------------
CHECK_KWARGS = [{}, {"roughness": 0.05}, {"render_mode": "rgb_array"}]


@pytest.mark.parametrize("kwargs", CHECK_KWARGS, ids=["default", "rough", "rgb_array"])
def test_gymnasium_env_checker(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=False)
    assert _checker_warnings(caught) == []
    env.close()


@pytest.mark.parametrize("kwargs", CHECK_KWARGS, ids=["default", "rough", "rgb_array"])
def test_sb3_env_checker(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True, skip_render_check=False)
    assert _checker_warnings(caught) == []
    env.close()


# ---------------------------------------------------------------------------------
# determinism, pickling, copying
# ---------------------------------------------------------------------------------
def _actions(n: int, seed: int = 7) -> list[np.ndarray]:
    """Angles scattered around the 1 m / 5 m/s gait, so episodes last a while (the gait
    is stable; with small reset noise and roughness the runner survives 100+ strides)."""
    rng = np.random.default_rng(seed)
    b = fixed_point_beta()
    return [_act(b + rng.uniform(-0.5, 0.5) * DEG) for _ in range(n)]


def _rollout(env, actions, seed=None, reset=True):
    out = []
    if reset:
        obs, info = env.reset(seed=seed)
        out.append(("reset", obs.tobytes(), repr(info)))
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.tobytes(), r, term, trunc, repr(sorted(info.items()))))
        if term or trunc:
            break
    return out


def test_same_seed_same_episode_different_seed_differs():
    kwargs = {"roughness": 0.01, "reset_noise": 0.01}
    actions = _actions(200)
    a = _rollout(gym.make(ENV_ID, **kwargs), actions, seed=123)
    b = _rollout(gym.make(ENV_ID, **kwargs), actions, seed=123)
    c = _rollout(gym.make(ENV_ID, **kwargs), actions, seed=124)
    assert len(a) > 50  # a real episode, not an instant failure
    assert a == b
    assert a[0] != c[0]  # the starting state depends on the seed
    assert a[1:] != c[1:]


def _mid_episode_env():
    env = gym.make(ENV_ID, roughness=0.01, reset_noise=0.01)
    env.reset(seed=5)
    for a in _actions(20, seed=1):
        _, _, term, trunc, _ = env.step(a)
        assert not (term or trunc)
    return env


@pytest.mark.parametrize("clone", [lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy],
                         ids=["pickle", "deepcopy"])
def test_clone_mid_episode_continues_identically(clone):
    env = _mid_episode_env()
    twin = clone(env)
    assert twin is not env
    actions = _actions(100, seed=2)
    ours = _rollout(env, actions, reset=False)
    theirs = _rollout(twin, actions, reset=False)
    assert len(ours) > 20
    assert ours == theirs


# ---------------------------------------------------------------------------------
# types, spaces and info
# ---------------------------------------------------------------------------------
def test_types_bounds_and_info_keys():
    env = gym.make(ENV_ID, roughness=0.01, reset_noise=0.01)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert np.isfinite(env.action_space.low).all() and np.isfinite(env.action_space.high).all()
    steps = 0
    for a in _actions(60, seed=3) + [_act(89 * DEG)] * 5:  # ends with a failure
        obs, r, term, trunc, info = env.step(a)
        steps += 1
        assert obs.dtype == np.float32 and obs.shape == (2,)
        assert env.observation_space.contains(obs)
        assert type(r) is float and 0.0 <= r <= 1.0
        assert type(term) is bool and type(trunc) is bool
        assert INFO_KEYS <= set(info)
        assert type(info["action_clipped"]) is bool
        assert type(info["ground"]) is float
        if info["failure"] is None:
            for key in ("t_stance", "t_flight", "duty_factor", "stride_length", "energy"):
                assert type(info[key]) is float and math.isfinite(info[key]), key
            assert 0.0 < info["duty_factor"] < 1.0
            assert info["t_stance"] > 0 and info["t_flight"] > 0 and info["stride_length"] > 0
        if term:
            break
    assert term and info["failure"] is not None and r == 0.0
    assert steps > 60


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


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))


@pytest.mark.parametrize("bad", [np.zeros(2, np.float32), np.zeros(0, np.float32),
                                 np.zeros((2, 2), np.float32)])
def test_wrong_action_shape_raises(bad):
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(bad)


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
    h = np.array([env._next_ground() for _ in range(4000)])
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


def test_human_render_mode_is_rejected_by_the_env_itself():
    # gym.make("...", render_mode="human") wraps an rgb_array env in HumanRendering;
    # the env class alone does not offer "human"
    with pytest.raises(ValueError, match="render_mode"):
        SLIPEnv(render_mode="human")


def test_params_keyword_takes_a_dataclass_or_a_dict():
    small = SLIPParams(m=1.0, k=1250.0, l0=0.2, g=9.81)
    for value in (small, {"m": 1.0, "k": 1250.0, "l0": 0.2, "g": 9.81}):
        env = gym.make(ENV_ID, params=value, target=(0.2, 2.0))
        assert env.unwrapped.model.params == small


# ---------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------
def _check_frame(frame):
    assert isinstance(frame, np.ndarray)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 50 and frame.shape[1] > 50
    assert frame.min() < frame.max()  # something is drawn


def test_rgb_array_render_before_and_after_a_step():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0, options={"state": [1.0, 5.0]})
    before = env.render()
    _check_frame(before)
    env.step(_act(fixed_point_beta()))
    after = env.render()
    _check_frame(after)
    assert after.shape == before.shape
    assert not np.array_equal(before, after)  # the stride was drawn
    env.step(_act(89 * DEG))  # a failure still renders
    _check_frame(env.render())
    env.close()


def test_no_render_mode_renders_none():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(_act(fixed_point_beta()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the passive checker warns about render_mode None
        assert env.render() is None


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
