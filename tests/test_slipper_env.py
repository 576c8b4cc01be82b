"""slip_envs/SLIPPER-v0: the spaces, reward at the gait (checked with the independent scipy
reference), reset states, failures and their info, terrain, rendering of the pendulum, and
the baselines (fixed action vs LQR from the linearized map). The conventions every env
shares are in tests/test_env_conformance.py."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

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
    {"render_mode": "bogus"}, {"reset_noise": True}, {"roughness": "0.01"},
])
def test_bad_kwargs_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        SLIPPEREnv(**kwargs)


def test_bad_reset_state_raises_value_error():
    env = SLIPPEREnv()
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.reset(seed=0, options={"state": [0.5, 7.0, 0.0]})
    with pytest.raises(ValueError, match="finite"):
        env.reset(seed=0, options={"state": [0.5, math.nan, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"phi = 4\.0 is outside the observation box"):
        env.reset(seed=0, options={"state": [0.5, 7.0, 4.0, 0.0]})


def test_reset_state_with_a_mass_below_the_ground_is_unphysical():
    """Inside the box but impossible: the body (or, upside down, the hip) below the ground.
    The body hangs m_f r_c / M below the COM at phi = 0 (0.154 m for the default runner)."""
    env = SLIPPEREnv()
    p = env.model.params
    r_body = p.m_f * p.r_c / p.total_mass
    hip, body = env.model.com_to_masses([0.0, 0.1, 0.0, 0.0], 0.0, 0.0)
    assert body[1] == pytest.approx(0.1 - r_body) and body[1] < 0.0  # independent check
    with pytest.raises(ValueError, match=r"not a physical state: the hip and the body mass "
                                         r"must be above the ground"):
        env.reset(options={"state": [0.1, 7.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="not a physical state"):  # upside down: hip low
        env.reset(options={"state": [0.1, 7.0, math.pi, 0.0]})
    # just above: accepted, and the stride then fails as data, not as an error
    env.reset(options={"state": [r_body + 1e-3, 7.0, 0.0, 0.0]})
    assert env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))[4]["failure"] is not None


def test_nominal_state_and_action_are_the_default_gait():
    env = SLIPPEREnv(reset_noise=0.0)
    np.testing.assert_array_equal(env.nominal_state(), DEFAULT_GAIT_STATE)
    np.testing.assert_array_equal(env.nominal_action(), DEFAULT_GAIT_ACTION)
    _, info = env.reset(seed=4)
    np.testing.assert_array_equal(info["state"], DEFAULT_GAIT_STATE)
    other = SLIPPEREnv(target=(0.6, 6.0), params={"hip_mode": "none"})
    np.testing.assert_array_equal(other.nominal_state(), [0.6, 6.0, 0.0, 0.0])
    assert other.nominal_action() == pytest.approx([67.5 * math.pi / 180])


def test_failures_terminate():
    env = SLIPPEREnv()
    env.reset(seed=0, options={"state": [0.2, 6.9, 0.0, 0.0]})  # hip below l0 sin(beta)
    _, r, term, _, info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert term and r == 0.0 and info["failure"] == "no_touchdown"
    tight = SLIPPEREnv(phi_limit=1e-4)
    tight.reset(seed=0)
    _, _, term, _, info = tight.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))
    assert term and info["failure"] == TIPPED


def test_hip_work_is_reported_on_every_step_and_none_on_a_failure():
    env = SLIPPEREnv()
    env.reset(options={"state": list(DEFAULT_GAIT_STATE)})
    info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))[4]
    assert info["failure"] is None and type(info["hip_work"]) is float
    env.reset(options={"state": [0.2, 6.9, 0.0, 0.0]})
    info = env.step(np.asarray(DEFAULT_GAIT_ACTION, np.float32))[4]
    assert info["failure"] == "no_touchdown" and "hip_work" in info and info["hip_work"] is None


def test_render_draws_the_pendulum():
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
    # the reset frame's pose: hip and body where the model's own conversion puts them
    e = env.unwrapped
    phi = 0.4
    pose = e._pose(np.array([0.9, 6.9, phi, 0.0]), e.nominal_action())
    hip, body = e.model.com_to_masses([0.0, 0.9, 6.9, 0.0], phi, 0.0)
    np.testing.assert_allclose(pose.mass, hip[:2], rtol=1e-14)
    np.testing.assert_allclose(pose.bob, body[:2], rtol=1e-14)
    beta = DEFAULT_GAIT_ACTION[0]
    np.testing.assert_allclose(np.subtract(pose.foot, pose.leg_top),
                               [math.cos(beta), -math.sin(beta)], rtol=1e-14)


def test_render_after_a_failure_with_an_empty_trajectory():
    """Random actions used to crash render() (a zero-size trajectory in render.py)."""
    from slip_envs.render import draw_scene

    env = SLIPPEREnv(render_mode="rgb_array")
    rng = np.random.default_rng(0)
    seen_empty = False
    for episode in range(20):
        env.reset(seed=episode)
        for _ in range(50):
            a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
            _, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        frame = env.render()
        assert frame.ndim == 3 and frame.std() > 0
        traj = env.last_stride.trajectory
        seen_empty |= info["failure"] is not None and (traj is None or len(traj.t) == 0)
        if seen_empty:
            break
    assert seen_empty, "no failed stride with an empty trajectory was reached"
    import matplotlib.figure

    ax = matplotlib.figure.Figure().add_subplot(1, 1, 1)
    draw_scene(ax, env._pose(env._start_state, env.last_action), env.last_stride, env.model)
    assert ax.get_title().startswith(f"failure: {env.last_stride.failure}")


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
