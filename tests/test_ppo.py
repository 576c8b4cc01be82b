"""slip_envs.agents.ppo: training artefacts, save/load round trip, the PPOPolicy map and its Jacobian,
the rl-zoo3 hyperparameter format.

One tiny training run (a few thousand strides) is shared by the module. The PPOPolicy
is checked against SB3's own inference path (VecNormalize.normalize_obs +
model.predict + the RescaleAction map), its Jacobian against central differences of
its float64 forward pass.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import slip_envs  # noqa: F401
from slip_envs.agents import ppo as P
from slip_envs.agents.hyperparams import hyperparams

ENV_ID = "slip_envs/SLIP-v0"
TINY_STEPS = 2048
OBS = np.array([[1.0, 5.0], [0.93, 5.2], [1.08, 4.8], [1.2, 4.5]])  # apex states [m, m/s]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    res = P.train_ppo(ENV_ID, out, timesteps=TINY_STEPS, seed=3, progress_bar=False,
                      n_evaluations=2, eval_episodes=2, n_checkpoints=2)
    return res


def test_training_writes_models_checkpoints_and_logs(trained):
    out = trained.out_dir
    for f in ("final/model.zip", "final/vecnormalize.pkl", "final/meta.json",
              "eval/evaluations.npz"):
        assert (out / f).is_file(), f
    assert list((out / "checkpoints").glob("ppo_*_steps.zip"))
    assert list((out / "checkpoints").glob("ppo_vecnormalize_*_steps.pkl"))
    assert list((out / "monitor").glob("*.monitor.csv"))
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    if trained.used_best:
        assert (out / "best/best_model.zip").is_file()
        assert (out / "best/vecnormalize.pkl").is_file()
    assert trained.timesteps >= TINY_STEPS


def test_save_load_round_trips_to_the_same_actions(trained, tmp_path):
    live = trained.final_policy
    live.save(tmp_path / "again")
    loaded = P.load_ppo(tmp_path / "again")
    np.testing.assert_array_equal(loaded.predict(OBS)[0], live.predict(OBS)[0])
    for x in OBS:
        assert np.array_equal(loaded(x), live(x))
    # the normalization statistics came back too
    np.testing.assert_array_equal(loaded.vec_normalize.obs_rms.mean, live.vec_normalize.obs_rms.mean)
    np.testing.assert_array_equal(loaded.vec_normalize.obs_rms.var, live.vec_normalize.obs_rms.var)
    assert loaded.meta["env_id"] == ENV_ID


def test_policy_matches_sb3_inference(trained):
    """Raw obs -> VecNormalize -> model.predict -> RescaleAction's map, in float32."""
    pol = trained.policy
    vn, model = pol.vec_normalize, pol.sb3_model
    env = gym.make(ENV_ID)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    a, _ = model.predict(vn.normalize_obs(OBS.astype(np.float32)), deterministic=True)
    expected = np.clip(low + (high - low) * (a.astype(np.float64) + 1.0) / 2.0, low, high)
    np.testing.assert_allclose(pol.predict(OBS)[0], expected, rtol=0, atol=1e-5)


def test_policy_is_deterministic(trained):
    pol = trained.policy
    assert np.array_equal(pol.predict(OBS)[0], pol.predict(OBS)[0])


def test_jacobian_matches_central_differences_of_the_float64_forward(trained):
    pol = trained.policy
    h = 1e-6
    for x in OBS:
        J = pol.jacobian(x)
        assert J.shape == (1, 2)
        fd = np.column_stack([(pol(x + h * e) - pol(x - h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)


def test_jacobian_is_zero_through_an_active_observation_clip(trained):
    pol = trained.policy
    x = np.array([pol._mu[0].item() + 1e3 * pol._sd[0].item(), 5.0])  # far beyond clip_obs
    assert pol.jacobian(x)[0, 0] == 0.0


def test_hyperparams_are_in_rl_zoo3_format():
    assert set(hyperparams) == set(slip_envs.ENV_IDS)
    for env_id, hp in hyperparams.items():
        assert int(hp["n_timesteps"]) > 0 and hp["policy"] == "MlpPolicy"
        nk = P.normalize_kwargs(hp["normalize"])
        assert nk == {"norm_obs": True, "norm_reward": False}
        (name, kw), = P.wrapper_specs(hp["env_wrapper"])
        assert name == "gymnasium.wrappers.RescaleAction"
        assert kw == {"min_action": -1.0, "max_action": 1.0}
    # every non-zoo key is a PPO argument: PPO accepts them
    env = P.make_vec(ENV_ID, 1, 0, wrappers=P.wrapper_specs(hyperparams[ENV_ID]["env_wrapper"]))
    rest = {k: v for k, v in hyperparams[ENV_ID].items() if k not in P.ZOO_KEYS}
    PPO("MlpPolicy", env, device="cpu", **rest)
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    env.close()


def test_subproc_vec_env_option():
    venv = P.make_vec(ENV_ID, 2, 0, vec_env="subproc")
    try:
        assert isinstance(venv, SubprocVecEnv)
        venv.reset()
        obs, rew, done, info = venv.step(np.zeros((2, 1), dtype=np.float32))
        assert obs.shape == (2, 2)
    finally:
        venv.close()
    assert isinstance(P.make_vec(ENV_ID, 1, 0, vec_env="subproc"), DummyVecEnv)
    with pytest.raises(ValueError, match="vec_env"):
        P.make_vec(ENV_ID, 1, 0, vec_env="threads")


def test_unknown_env_and_bad_budget():
    with pytest.raises(ValueError, match="no PPO hyperparameters"):
        P.get_hyperparams("CartPole-v1")
    with pytest.raises(ValueError, match=">= 1"):
        P.train_ppo(ENV_ID, "/nonexistent-never-created", timesteps=0)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        P.load_ppo(tmp_path / "nothing-here")
