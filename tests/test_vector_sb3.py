"""agents/sb3_vector.py: the native vector env as an SB3 VecEnv.

The reference is SB3's own DummyVecEnv over ``gym.make`` envs (SB3's implementation of its
conventions: same-step autoreset, ``terminal_observation``, ``TimeLimit.truncated``,
``seed``): compared step by step. Then SB3's VecCheckNan and VecMonitor wrappers and a
short PPO run (a smoke test of the whole loop, ~ seconds).
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor  # noqa: E402

import slip_envs  # noqa: E402,F401
from slip_envs.agents.sb3_vector import NativeVecEnv  # noqa: E402

N_ENVS = 4


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and np.array_equal(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return a == b and type(a) is type(b)


def _same_infos(ref: list[dict], nat: list[dict]) -> None:
    assert len(ref) == len(nat)
    for i, (a, b) in enumerate(zip(ref, nat)):
        assert set(a) == set(b), (i, set(a) ^ set(b))
        for key in a:
            assert _same(a[key], b[key]), (i, key, a[key], b[key])


@pytest.mark.parametrize("env_id, options, spread", [
    # random angles over the whole box: many failures
    ("slip_envs/SLIP-v0", {"roughness": 0.02}, 1.0),
    # small foot placements with kicks under a short time limit: truncations and failures
    ("slip_envs/Hopper-v0", {"vertical": "spring", "kick_std": 0.05, "max_episode_steps": 12},
     0.1),
])
def test_step_by_step_equal_to_dummy_vec_env(env_id, options, spread):
    single = {k: v for k, v in options.items()}
    ref = DummyVecEnv([lambda: gym.make(env_id, **single) for _ in range(N_ENVS)])
    nat = NativeVecEnv(env_id, N_ENVS, **options)
    assert nat.num_envs == N_ENVS
    assert nat.observation_space == ref.observation_space
    assert nat.action_space == ref.action_space
    ref.seed(21)
    nat.seed(21)
    assert np.array_equal(ref.reset(), nat.reset())
    _same_infos(ref.reset_infos, nat.reset_infos)
    rng = np.random.default_rng(0)
    mid = 0.5 * (ref.action_space.low + ref.action_space.high)
    half = 0.5 * (ref.action_space.high - ref.action_space.low) * spread
    dones_seen = truncs_seen = 0
    for t in range(40):
        a = rng.uniform(mid - 1.1 * half, mid + 1.1 * half,
                        (N_ENVS,) + mid.shape).astype(np.float32)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = nat.step(a)
        assert np.array_equal(o1, o2) and o1.dtype == o2.dtype, t
        assert np.array_equal(r1, r2) and r1.dtype == r2.dtype, t
        assert np.array_equal(d1, d2), t
        _same_infos(i1, i2)
        _same_infos(ref.reset_infos, nat.reset_infos)
        dones_seen += int(d1.sum())
        truncs_seen += sum(i["TimeLimit.truncated"] for i in i1)
    assert dones_seen > 0
    if "max_episode_steps" in options:
        assert truncs_seen > 0


def test_sb3_wrappers_attributes_and_a_short_ppo_run():
    from stable_baselines3 import PPO

    nat = NativeVecEnv("slip_envs/SLIP-v0", 8)
    assert nat.get_attr("render_mode") == [None] * 8
    np.testing.assert_array_equal(nat.env_method("nominal_state", indices=[0])[0], [1.0, 5.0])
    assert nat.env_is_wrapped(gym.Wrapper) == [False] * 8
    with pytest.raises(ValueError, match="share one configuration"):
        nat.set_attr("sigma_y", 0.1, indices=[0])
    # SB3's reset options: one dict for all, or one per sub-env
    nat.set_options({"state": [1.1, 5.0]})
    np.testing.assert_array_equal(nat.reset(), np.float32([[1.1, 5.0]] * 8))
    nat.set_options([{"state": [1.0 + 0.01 * i, 5.0]} if i % 2 else {} for i in range(8)])
    nat.seed(3)
    obs = nat.reset()
    single = gym.make("slip_envs/SLIP-v0")
    for i in range(8):
        expect = [1.0 + 0.01 * i, 5.0] if i % 2 else single.reset(seed=3 + i)[0]
        np.testing.assert_array_equal(obs[i], np.float32(expect))
    assert nat.reset_infos[1]["state"].tolist() == [1.01, 5.0]
    env = VecCheckNan(VecMonitor(nat), raise_exception=True)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0,
                policy_kwargs={"net_arch": [16]}, device="cpu")
    model.learn(total_timesteps=8 * 32 * 2)
    assert model.num_timesteps == 8 * 32 * 2
    assert len(model.ep_info_buffer) > 0  # VecMonitor saw episodes end (and autoreset)
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (8, 1)
    env.close()


def test_wrapping_an_existing_vector_env_needs_same_step_autoreset():
    from gymnasium.vector import AutoresetMode

    venv = gym.make_vec("slip_envs/SLIP-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="SAME_STEP"):
        NativeVecEnv(venv)
    venv = gym.make_vec("slip_envs/SLIP-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP)
    assert NativeVecEnv(venv).num_envs == 2
    with pytest.raises(ValueError, match="num_envs is needed"):
        NativeVecEnv("slip_envs/SLIP-v0")
