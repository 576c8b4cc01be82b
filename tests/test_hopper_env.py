"""slip_envs/Hopper-v0: determinism with kicks, reward, termination, options, reset
states, rendering of the pitch; the baselines through the env. The conventions every env
shares are in tests/test_env_conformance.py."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.agents.hopper_baselines import PitchPD, deadbeat_pd, lqr_pd
from slip_envs.analysis import hopper_maps as hm
from slip_envs.envs.hopper import PITCH_LIMIT, HopperEnv
from slip_envs.models.hopper import Hopper, HopperParams

ENV_ID = "slip_envs/Hopper-v0"
def _rollout(env, policy, n=120, seed=None, reset=True):
    out = []
    if reset:
        obs, info = env.reset(seed=seed)
        out.append(obs.tobytes())
    else:
        obs = env.unwrapped._obs()
    for _ in range(n):
        obs, r, term, trunc, info = env.step(policy(obs))
        out.append((obs.tobytes(), r, term, trunc, repr(sorted(info.items()))))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("vertical", ["impulse", "spring"])
def test_seeded_determinism_with_kicks(vertical):
    pol = lqr_pd(HopperParams(vertical=vertical))
    kw = {"vertical": vertical, "kick_std": 0.2}
    a = _rollout(gym.make(ENV_ID, **kw), pol, seed=3)
    b = _rollout(gym.make(ENV_ID, **kw), pol, seed=3)
    c = _rollout(gym.make(ENV_ID, **kw), pol, seed=4)
    assert len(a) > 30 and a == b
    assert a[0] != c[0] and a[1:] != c[1:]


def test_types_bounds_reward_and_info():
    env = gym.make(ENV_ID, kick_std=0.5)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    for space in (env.observation_space, env.action_space):
        assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    rng = np.random.default_rng(0)
    for _ in range(300):
        obs, r, term, trunc, info = env.step(rng.uniform(-0.5, 0.5, 1).astype(np.float32))
        assert type(r) is float and -0.05 <= r <= 1.0
        assert type(term) is bool and type(trunc) is bool and obs.dtype == np.float32
        assert type(info["kick"]) is float and type(info["period"]) is float
        if term or trunc:
            obs, info = env.reset()
    # reward is 1 at zero pitch with zero action, and decays with |θ|
    e = HopperEnv()
    e.reset(options={"state": [0.0, 0.0]})
    assert e.step(np.zeros(1, np.float32))[1] == 1.0
    e.reset(options={"state": [0.0, 0.5]})  # drifts to θ = T·0.5 ≈ 0.1 rad
    r = e.step(np.zeros(1))[1]
    T = Hopper().period
    assert r == pytest.approx(math.exp(-(0.5 * T / 0.1) ** 2), rel=1e-6)


def test_pitch_limit_termination():
    env = HopperEnv(theta_limit=0.3)
    env.reset(options={"state": [0.25, 1.0]})
    obs, r, term, trunc, info = env.step(np.zeros(1))
    assert term and info["failure"] == PITCH_LIMIT and abs(env.state[0]) > 0.3
    # the physics itself (no env limit) would continue: the model has no pitch failure
    assert Hopper().stride(env.state, np.zeros(1)).failure is None


def test_model_failure_terminates_spring_env():
    env = HopperEnv(params={"vertical": "spring", "f": 0.0})
    env.reset(options={"state": [0.0, 0.0, 0.5]})
    obs, r, term, trunc, info = env.step(np.zeros(1))
    assert term and info["failure"] == "no_liftoff" and r == 0.0


def test_spring_start_is_the_notes_drop():
    env = HopperEnv(vertical="spring", reset_noise=0.0)
    obs, _ = env.reset(seed=1)
    assert obs[2] == pytest.approx(math.sqrt(2 * 9.81 * 0.3), rel=1e-6)
    assert obs[0] == 0.0 and obs[1] == 0.0


@pytest.mark.parametrize("vertical", ["impulse", "spring"])
def test_baselines_hold_the_pitch(vertical):
    params = HopperParams(vertical=vertical)
    for pol in (deadbeat_pd(params), lqr_pd(params), PitchPD(*deadbeat_pd(params).K[0])):
        env = gym.make(ENV_ID, vertical=vertical, reset_noise=0.05)
        obs, _ = env.reset(seed=2)
        total, steps = 0.0, 0
        while True:
            obs, r, term, trunc, info = env.step(pol.predict(obs)[0])
            total, steps = total + r, steps + 1
            if term or trunc:
                break
        assert trunc and not term and steps == 200 and total > 190.0
    # and the unstable discrete P law loses the body
    env = gym.make(ENV_ID, vertical=vertical)
    obs, _ = env.reset(seed=2)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(PitchPD(0.5, 0.0)(obs))
        if term or trunc:
            break
    assert term and info["failure"] in (PITCH_LIMIT, "out_of_bounds")


def test_pitch_pd_policy_interface():
    pol = PitchPD(0.7, 0.2, low=-0.1, high=0.1)
    assert pol([0.1, 0.1]) == pytest.approx([0.09])
    assert pol([1.0, 0.0]) == pytest.approx([0.1])  # clipped
    a, state = pol.predict(np.array([[0.1, 0.1], [0.0, 0.1]], np.float32))
    assert a.shape == (2, 1) and a.dtype == np.float32 and state is None
    np.testing.assert_array_equal(pol.jacobian(np.array([0.1, 0.1, 2.0])), [[0.7, 0.2, 0.0]])
    np.testing.assert_array_equal(pol.jacobian(np.array([1.0, 0.0])), [[0.0, 0.0]])
    with pytest.raises(ValueError):
        PitchPD(math.nan, 0.0)
    # deadbeat gains equal the analysis closed form
    p = HopperParams()
    assert (deadbeat_pd(p).kp, deadbeat_pd(p).kd) == pytest.approx(
        hm.deadbeat_pd_gains(hm.setup_from_params(p)))


@pytest.mark.parametrize("kwargs", [
    {"params": {"m": -1.0}}, {"params": {"mass": 1.0}}, {"params": {"f": 5.0}},
    {"params": 3}, {"vertical": "pogo"}, {"vertical": "spring", "params": {"vertical": "impulse"}},
    {"vertical": "impulse", "params": HopperParams(vertical="spring")},
    {"theta_limit": -0.1}, {"theta_limit": 4.0}, {"dx_max": 0.0}, {"dx_max": math.inf},
    {"reset_noise": -1.0}, {"kick_std": math.nan}, {"roughness": 0.05},
    {"vertical": "spring", "roughness": -0.01}, {"sigma_theta": 0.0}, {"action_cost": "x"},
    {"render_mode": "bogus"}, {"kick_std": True},
])
def test_bad_kwargs_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        HopperEnv(**kwargs)


def test_a_bad_action_draws_no_kick():
    """The action is checked before the kick is drawn: a rejected step leaves the RNG and
    the state untouched, so the episode continues as if it had not been tried."""
    env, twin = HopperEnv(kick_std=0.1), HopperEnv(kick_std=0.1)
    env.reset(seed=0)
    twin.reset(seed=0)
    for bad in (np.array([np.nan], np.float32), np.zeros(2), [[0.0, 1.0]], True):
        with pytest.raises(ValueError):
            env.step(bad)
    a, b = env.step(np.array([0.1])), twin.step(np.array([0.1]))
    assert a[0].tobytes() == b[0].tobytes() and a[4]["kick"] == b[4]["kick"] != 0.0
    obs, r, term, trunc, info = env.step(np.array([3.0]))  # clipped, not an error
    assert info["action_clipped"] is True


def test_reset_states():
    env = HopperEnv(vertical="spring")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.reset(options={"state": [0.0, 0.0]})
    with pytest.raises(ValueError, match=r"y_dot = -1\.0 is outside the observation box"):
        env.reset(options={"state": [0.0, 0.0, -1.0]})
    # ẏ = 0 is inside the box but no liftoff: the body must rise
    with pytest.raises(ValueError, match=r"not a physical state: the vertical liftoff speed "
                                         r"y_dot must be > 0"):
        env.reset(options={"state": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        HopperEnv().reset(options={"state": [0.0, 0.0, 1.0]})


@pytest.mark.parametrize("vertical", ["impulse", "spring"])
def test_nominal_state_is_the_upright_hop(vertical):
    env = HopperEnv(vertical=vertical, reset_noise=0.0)
    x = env.nominal_state()
    _, info = env.reset(seed=1)
    np.testing.assert_array_equal(info["state"], x)
    assert env.nominal_action() == pytest.approx([0.0])
    if vertical == "impulse":  # an exact fixed point with zero foot placement
        np.testing.assert_array_equal(x, [0.0, 0.0])
        np.testing.assert_array_equal(env.model.stride(x, np.zeros(1)).state, x)
    else:
        np.testing.assert_allclose(x, [0.0, 0.0, math.sqrt(2 * 9.81 * 0.3)], rtol=1e-15)


def test_render_draws_the_pitch():
    env = HopperEnv(render_mode="rgb_array")
    env.reset(options={"state": [0.3, 0.0]})
    pose = env._pose(env.state, np.array([0.2]))
    assert pose.pitch == 0.3 and pose.foot == (0.2, 0.0) and pose.leg_top == (0.2, 1.0)
    tilted = env.render()
    env.reset(options={"state": [-0.3, 0.0]})
    assert not np.array_equal(env.render(), tilted)  # the body bar turns with theta


def test_gym_make_kwargs_and_params_object():
    env = gym.make(ENV_ID, params=HopperParams(vertical="spring", f=30.0), theta_limit=0.4)
    u = env.unwrapped
    assert u.model.params.f == 30.0 and u.theta_limit == 0.4
    assert env.observation_space.shape == (3,)
    assert gym.make("slip_envs:slip_envs/Hopper-v0").observation_space.shape == (2,)
    frame = gym.make(ENV_ID, render_mode="rgb_array")
    frame.reset(seed=0)
    frame.step(np.zeros(1))
    img = frame.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8


def test_rough_terrain_spring_mode():
    env = gym.make(ENV_ID, vertical="spring", roughness=0.04, reset_noise=0.0)
    pol = lqr_pd(env.unwrapped.model.params)
    obs, _ = env.reset(seed=4)
    grounds = []
    for _ in range(40):
        obs, r, term, trunc, info = env.step(pol(obs))
        if term:
            break
        grounds.append(info["ground"])
    assert len(grounds) == 40 and max(map(abs, grounds)) <= 0.04 and len(set(grounds)) == 40
    # the ground changes the hop: the liftoff speed differs from the flat-ground run
    flat = gym.make(ENV_ID, vertical="spring", reset_noise=0.0)
    obs_f, _ = flat.reset(seed=4)
    for _ in range(5):
        obs_f = flat.step(pol(obs_f))[0]
    o = env.reset(seed=4)[0]
    for _ in range(5):
        o = env.step(pol(o))[0]
    assert abs(o[2] - obs_f[2]) > 1e-4


def test_baselines_for_registry():
    from slip_envs.agents.baselines import baselines_for

    env = gym.make(ENV_ID, vertical="spring")
    pols = baselines_for(ENV_ID, env)
    assert set(pols) == {"deadbeat_pd", "lqr_pd", "lqr_reward_pd"}
    assert pols["deadbeat_pd"].high[0] == pytest.approx(env.action_space.high[0])
    cont = gym.make(ENV_ID, params={"pitch_control": "continuous", "kp": 0.5, "kd": 0.2})
    assert set(baselines_for(ENV_ID, cont)) == {"continuous_pd"}


def test_failed_stride_leaves_unknown_facts_none():
    """envs/base.py: stride facts a failure left unknown are None (not NaN), period too;
    a failure in stance reports its time (no_liftoff: exactly the stance time cap)."""
    env = HopperEnv(params={"vertical": "spring", "f": 0.0})
    env.reset(options={"state": [0.0, 0.0, 0.5]})
    info = env.step(np.zeros(1))[4]
    assert info["failure"] == "no_liftoff"
    assert info["t_stance"] == env.unwrapped.model.stance_time_cap
    assert info["t_flight"] is None and info["period"] is None


def test_rough_terrain_energy_is_in_the_absolute_frame():
    """As SLIP-v0 and SLIPPER-v0: info["energy"] counts heights from the nominal level 0,
    so at liftoff (COM at l0 above the stance's ground) it is
    ½ m ẏ² + ½ I θ̇² + m g (ground + l0)."""
    env = HopperEnv(vertical="spring", roughness=0.04, reset_noise=0.0)
    p = env.model.params
    env.reset(seed=3)
    seen = 0
    for _ in range(10):
        obs, r, term, trunc, info = env.step(np.zeros(1))
        if term:
            break
        th, om, yd = env.state
        expected = 0.5 * p.m * yd**2 + 0.5 * p.I * om**2 + p.m * p.g * (info["ground"] + p.l0)
        assert info["energy"] == pytest.approx(expected, rel=1e-12)
        seen += info["ground"] != 0.0
    assert seen >= 5


def test_render_draws_the_ground_under_the_foot_on_rough_terrain():
    """The ground line of the frame is at the stance foot's height in the trajectory's
    frame (the last stance's ground), not at the env's absolute ground height."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from slip_envs.render import draw_stride

    env = HopperEnv(vertical="spring", roughness=0.04, reset_noise=0.0,
                    render_mode="rgb_array")
    env.reset(seed=3)
    for _ in range(3):
        env.step(np.zeros(1))
    stride = env.last_stride
    assert env.ground != 0.0 and stride.trajectory is not None
    ax = Figure().add_subplot(1, 1, 1)
    draw_stride(ax, stride, env.model, env.ground)
    ground_line = ax.get_lines()[0]
    np.testing.assert_allclose(ground_line.get_ydata(), stride.trajectory.foot[1])
