"""slip_envs/SLIPPER-v0: both env checkers, determinism, pickling, bad inputs, reward at the
gait (checked with the independent scipy reference), failures, terrain, rendering, and
the baselines (fixed action vs LQR from the linearized map)."""
from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.envs.slipper import (
    DEFAULT_GAIT_ACTION,
    DEFAULT_GAIT_STATE,
    DEFAULT_PARAMS,
    TIPPED,
    SLIPPEREnv,
)
from test_slipper_eom_generated import reference_stride

ENV_ID = "slip_envs/SLIPPER-v0"
ALLOWED_WARNING = "symmetric and normalized"  # SB3/gym advice on the radian action box
INFO_KEYS = {"t_stance", "t_flight", "duty_factor", "stride_length", "energy", "failure",
             "ground", "action_clipped", "hip_work"}


def _rollout(env, seed: int, n: int = 30, actions=None):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(seed)
    for i in range(n):
        a = (np.asarray(DEFAULT_GAIT_ACTION, np.float32) if actions is None
             else actions(rng, obs))
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["failure"], info["ground"]))
        if term or trunc:
            break
    return out


def _same(a, b) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            if not (np.array_equal(x[0], y[0]) and x[1:] == y[1:]):
                return False
        elif not np.array_equal(x, y):
            return False
    return True


@pytest.mark.parametrize("kwargs", [{}, {"params": {"hip_mode": "none"}, "roughness": 0.02}])
def test_both_checkers_pass(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    bad = [str(w.message) for w in caught if ALLOWED_WARNING not in str(w.message)]
    assert not bad, bad


def test_spaces_and_step_types():
    env = gym.make(ENV_ID)
    assert env.action_space.shape == (2,) and env.observation_space.shape == (4,)
    assert env.unwrapped.model.action_names == ("beta", "phi_dot_des")
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert isinstance(r, float) and isinstance(term, bool) and isinstance(trunc, bool)
    assert INFO_KEYS <= set(info) and info["failure"] is None
    assert env.observation_space.contains(obs)
    assert 0.0 < r <= 1.0
    one = gym.make(ENV_ID, params={"hip_mode": "none"})
    assert one.action_space.shape == (1,)
    assert gym.spec(ENV_ID).max_episode_steps == 200


def test_default_gait_is_periodic_by_the_scipy_reference_and_rewarded():
    ref = reference_stride(DEFAULT_PARAMS, DEFAULT_GAIT_STATE, DEFAULT_GAIT_ACTION)
    assert np.max(np.abs(ref["state"] - DEFAULT_GAIT_STATE)) <= 1e-9 * 6.93
    env = SLIPPEREnv()
    env.reset(seed=0, options={"state": list(DEFAULT_GAIT_STATE)})
    obs, r, term, _, info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert not term
    x = np.asarray(DEFAULT_GAIT_STATE)
    expected = math.exp(-0.5 * ((x[2] / 0.2) ** 2 + (x[3] / 1.0) ** 2))  # y*, vx* on target
    assert r == pytest.approx(expected, rel=1e-4)
    assert np.allclose(obs, np.float32(x), rtol=1e-5, atol=1e-6)


def test_determinism_under_seed_with_terrain():
    def act(rng, obs):
        return (np.asarray(DEFAULT_GAIT_ACTION) + rng.normal(0, 0.01, 2)).astype(np.float32)

    e1 = gym.make(ENV_ID, roughness=0.01)
    e2 = gym.make(ENV_ID, roughness=0.01)
    a, b = _rollout(e1, 7, actions=act), _rollout(e2, 7, actions=act)
    assert _same(a, b)
    assert not _same(a, _rollout(e2, 8, actions=act))
    grounds = [s[5] for s in a[1:]]
    assert all(abs(g) <= 0.01 for g in grounds) and len(set(grounds)) > 1


def test_pickling_and_copy_continue_identically():
    env = SLIPPEREnv(roughness=0.01)
    env.reset(seed=5)
    for _ in range(3):
        env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    a = np.asarray(DEFAULT_GAIT_ACTION, np.float32)
    steps = [env.step(a) for _ in range(3)]
    for c in clones:
        for s in steps:
            o, r, term, trunc, info = c.step(a)
            assert np.array_equal(o, s[0]) and r == s[1] and info["ground"] == s[4]["ground"]


@pytest.mark.parametrize("action", [[np.nan, 0.0], [1.1, np.inf], [1.1], [1.1, 0.0, 0.0]])
def test_bad_actions_raise_value_error(action):
    env = SLIPPEREnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.asarray(action, dtype=np.float32))


def test_out_of_box_actions_are_clipped():
    env = SLIPPEREnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.15, 50.0], np.float32))
    assert info["action_clipped"] and env.last_action[1] == pytest.approx(2.0)


@pytest.mark.parametrize("kwargs", [
    {"params": 3}, {"params": {"mass": 1.0}}, {"params": {"m_b": -1.0}},
    {"target": (0.5, -1.0)}, {"target": (10.0, 7.0)}, {"target": (0.5,)},
    {"reset_noise": 1.5}, {"reset_noise": -0.1}, {"roughness": -0.01},
    {"sigma_phi": 0.0}, {"sigma_y": math.nan}, {"beta_range": (1.2, 1.0)},
    {"beta_range": (0.0, 1.0)}, {"phi_dot_des_range": (1.0, -1.0)}, {"phi_limit": 0.0},
    {"render_mode": "human"},
])
def test_bad_kwargs_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        SLIPPEREnv(**kwargs)


def test_bad_reset_state_raises_value_error():
    env = SLIPPEREnv()
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"state": [0.5, 7.0, 0.0]})
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"state": [0.5, math.nan, 0.0, 0.0]})


def test_failures_terminate():
    env = SLIPPEREnv()
    env.reset(seed=0, options={"state": [0.2, 6.9, 0.0, 0.0]})  # hip below l0 sin(beta)
    _, r, term, _, info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert term and r == 0.0 and info["failure"] == "no_touchdown"
    tight = SLIPPEREnv(phi_limit=1e-4)
    tight.reset(seed=0)
    _, _, term, _, info = tight.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert term and info["failure"] == TIPPED


def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.ndim == 3 and first.shape[2] == 3 and first.dtype == np.uint8
    env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    frame = env.render()
    assert frame.shape == first.shape and frame.std() > 0
    traj = env.unwrapped.last_stride.trajectory
    assert {"x", "y", "x_b", "y_b", "phi"} <= set(traj.names)
    assert set(traj.events) == {"touchdown", "liftoff"}


def test_baselines_fixed_action_and_lqr():
    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.evaluate import closed_loop_multipliers

    env = gym.make(ENV_ID)
    pols = baselines_for(ENV_ID, env)
    assert set(pols) == {"fixed_angle", "lqr", "lqr_raised"}
    model = env.unwrapped.model
    lqr = pols["lqr"]
    assert np.allclose(lqr.x_star, DEFAULT_GAIT_STATE, atol=1e-9)
    assert np.allclose(lqr.u_star, DEFAULT_GAIT_ACTION, atol=1e-9)
    _, open_loop = closed_loop_multipliers(pols["fixed_angle"], model, lqr.x_star)
    _, closed = closed_loop_multipliers(lqr, model, lqr.x_star)
    assert open_loop.max_abs > 1.0 > closed.max_abs
    obs, _ = env.reset(seed=0)
    n = 0
    for n in range(1, 201):
        obs, r, term, trunc, _ = env.step(lqr.predict(obs)[0])
        if term or trunc:
            break
    assert not term and trunc and n == 200
    # energy-conserving runner: the gait through the target with beta alone
    none = gym.make(ENV_ID, params={"hip_mode": "none"})
    p2 = baselines_for(ENV_ID, none)
    _, rep = closed_loop_multipliers(p2["lqr"], none.unwrapped.model, p2["lqr"].x_star)
    assert rep.max_abs < 1.0
