"""slip_envs.agents.rl: the env recipe, training conditions, the curriculum, SB3Policy for PPO
and SAC, load_policy (train.py's and rl-zoo3's layouts, the env-id check), meta.json.

Independent references: SB3's own inference path (VecNormalize.normalize_obs + the model's
deterministic ``predict`` + RescaleAction's affine map) for the actions; central
differences of the float64 forward pass for the Jacobians.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RescaleAction
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import slip_envs  # noqa: F401
from slip_envs.agents import rl
from slip_envs.agents.disturbance import DisturbanceControl
from slip_envs.agents.hyperparams import HYPERPARAMS

SLIP_ID = "slip_envs/SLIP-v0"
OBS = np.array([[1.0, 5.0], [0.93, 5.2], [1.08, 4.8], [1.2, 4.5]])  # apex states [m, m/s]
STEPS = {"ppo": 512, "sac": 300}
META_KEYS = {"env_id", "algo", "condition", "seed", "timesteps", "requested_timesteps",
             "n_envs", "hyperparams", "env_kwargs", "disturbance", "action_low",
             "action_high", "obs_shape", "train_seconds", "versions", "which"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("rl")
    res = {}
    for algo in ("ppo", "sac"):
        d = rl.model_dir(out, SLIP_ID, algo, "disturbed", 3)
        res[algo] = rl.train(SLIP_ID, algo, d, condition="disturbed", timesteps=STEPS[algo],
                             seed=3, progress_bar=False, n_evaluations=2, eval_episodes=2,
                             n_checkpoints=1)
    return res


def _sb3_actions(pol: rl.SB3Policy, obs: np.ndarray) -> np.ndarray:
    """Raw obs -> VecNormalize -> model.predict(deterministic) -> RescaleAction's map."""
    vn, model = pol.vec_normalize, pol.sb3_model
    a, _ = model.predict(vn.normalize_obs(obs.astype(np.float32)), deterministic=True)
    low, high = pol.low, pol.high
    return np.clip(low + (high - low) * (a.astype(np.float64) + 1.0) / 2.0, low, high)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_layout_meta_and_logs(runs, algo):
    r = runs[algo]
    assert r.out_dir.parts[-4:] == ("SLIP-v0", algo, "disturbed", "seed3")
    for f in ("final/model.zip", "final/vecnormalize.pkl", "final/meta.json",
              "eval/evaluations.npz"):
        assert (r.out_dir / f).is_file(), f
    assert list((r.out_dir / "checkpoints").glob(f"{algo}_*_steps.zip"))
    assert list((r.out_dir / "monitor").glob("*.monitor.csv"))
    assert any((r.out_dir / "tb").rglob("events.out.tfevents.*"))
    meta = json.loads((r.out_dir / "final" / "meta.json").read_text())
    assert META_KEYS <= set(meta)
    assert (meta["env_id"], meta["algo"], meta["condition"], meta["seed"]) == (
        SLIP_ID, algo, "disturbed", 3)
    assert meta["timesteps"] >= STEPS[algo] and meta["disturbance"]["keyword"] == "roughness"
    assert {"torch", "stable_baselines3", "gymnasium", "numpy", "slip_envs"} <= set(meta["versions"])
    assert r.policy.meta["condition"] == "disturbed" and r.policy.name == f"{algo}_disturbed"


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_load_policy_round_trips_to_sb3s_deterministic_actions(runs, algo, tmp_path):
    r = runs[algo]
    pol = rl.load_policy(r.out_dir)  # the training directory: best model if any
    assert isinstance(pol, rl.SB3Policy) and pol.algo == algo and pol.env_id == SLIP_ID
    np.testing.assert_allclose(pol.predict(OBS)[0], _sb3_actions(pol, OBS), rtol=0, atol=2e-5)
    for x in OBS:  # obs -> action on the env's own action space, one at a time too
        u = pol(x)
        assert u.shape == (1,) and 45 * np.pi / 180 - 1e-7 <= u[0] <= np.pi / 2 + 1e-7
        np.testing.assert_allclose(u, pol.predict(x)[0], atol=1e-6)
    # saving the loaded policy again gives the same actions
    pol.save(tmp_path / "again")
    again = rl.load_policy(tmp_path / "again")
    assert np.array_equal(again.predict(OBS)[0], pol.predict(OBS)[0])
    with pytest.raises(ValueError, match="deterministic"):
        pol.predict(OBS, deterministic=False)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_jacobian_matches_central_differences(runs, algo):
    pol = runs[algo].policy
    h = 1e-6
    for x in OBS:
        J = pol.jacobian(x)
        assert J.shape == (1, 2) and J.dtype == np.float64
        fd = np.column_stack([(pol(x + h * e) - pol(x - h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-8)


def test_jacobian_is_zero_through_an_active_observation_clip(runs):
    pol = runs["ppo"].policy
    x = np.array([pol._mu[0].item() + 1e3 * pol._sd[0].item(), 5.0])  # far beyond clip_obs
    assert pol.jacobian(x)[0, 0] == 0.0


@pytest.mark.parametrize("other", ["slip_envs/Hopper-v0", "slip_envs/SLIPPER-v0"])
def test_a_mismatched_env_id_is_refused(runs, other, tmp_path):
    with pytest.raises(rl.EnvMismatch, match="trained on 'slip_envs/SLIP-v0'"):
        rl.load_policy(runs["ppo"].out_dir, env_id=other)
    # without any record, the shapes still tell (SLIP: 2 observations, SLIPPER: 4)
    bare = tmp_path / "bare.zip"
    shutil.copy(runs["sac"].out_dir / "final" / "model.zip", bare)
    if other.endswith("SLIPPER-v0"):
        with pytest.raises(rl.EnvMismatch, match="not trained on"):
            rl.load_policy(bare, env_id=other)
    with pytest.raises(ValueError, match="no env id recorded"):
        rl.load_policy(bare)


def test_rl_zoo3_layout(runs, tmp_path):
    """logs/<algo>/<env>_<n>/ with <env>.zip and <env>/{args,config}.yml, vecnormalize.pkl
    (the OrderedDict-pair YAML that rl-zoo3 writes)."""
    src = runs["sac"].out_dir / "final"
    run = tmp_path / "logs" / "sac" / "SLIP-v0_1"
    (run / "SLIP-v0").mkdir(parents=True)
    shutil.copy(src / "model.zip", run / "SLIP-v0.zip")
    shutil.copy(src / "vecnormalize.pkl", run / "SLIP-v0" / "vecnormalize.pkl")
    (run / "SLIP-v0" / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - algo\n    - sac\n"
        "  - - env\n    - slip_envs/SLIP-v0\n  - - seed\n    - 3\n")
    (run / "SLIP-v0" / "config.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - n_timesteps\n    - 300\n")
    pol = rl.load_policy(run)
    assert pol.env_id == SLIP_ID and pol.algo == "sac" and pol.meta["source"] == "rl-zoo3"
    ref = rl.load_policy(src)
    np.testing.assert_array_equal(pol.predict(OBS)[0], ref.predict(OBS)[0])
    with pytest.raises(rl.EnvMismatch):
        rl.load_policy(run, env_id="slip_envs/Hopper-v0")


def test_resume_loads_a_finished_run_instead_of_training(runs):
    r = runs["ppo"]
    again = rl.train(SLIP_ID, "ppo", r.out_dir, condition="disturbed", timesteps=STEPS["ppo"],
                     seed=3, progress_bar=False, resume=True)
    assert again.resumed and again.timesteps == r.timesteps
    assert np.array_equal(again.policy.predict(OBS)[0], r.policy.predict(OBS)[0])


def test_the_recipe_is_what_training_uses(monkeypatch, tmp_path):
    """rl.train builds its training env with make_vec_env: Monitor, DisturbanceControl,
    RescaleAction to [-1, 1] in a DummyVecEnv under VecNormalize (obs only)."""
    seen = []
    real = rl.make_vec_env

    def spy(*a, **kw):
        venv = real(*a, **kw)
        seen.append(venv)
        return venv

    monkeypatch.setattr(rl, "make_vec_env", spy)
    res = rl.train(SLIP_ID, "ppo", tmp_path / "r", condition="disturbed", timesteps=64,
                   seed=0, progress_bar=False, n_evaluations=0, n_checkpoints=0,
                   tensorboard=False)
    assert len(seen) == 1
    venv = seen[0]
    assert res.policy.vec_normalize.norm_obs and not res.policy.vec_normalize.norm_reward
    assert isinstance(venv, VecNormalize) and venv.norm_obs and not venv.norm_reward
    assert isinstance(venv.venv, DummyVecEnv)
    assert venv.venv.num_envs == HYPERPARAMS["ppo"][SLIP_ID]["n_envs"]
    e = venv.venv.envs[0]
    chain = []
    while isinstance(e, gym.Wrapper):
        chain.append(type(e))
        e = e.env
    assert chain.index(RescaleAction) < chain.index(DisturbanceControl) < chain.index(Monitor)
    assert venv.action_space.low.tolist() == [-1.0] and venv.action_space.high.tolist() == [1.0]
    assert venv.get_attr("roughness") == [0.05] * venv.num_envs  # the disturbed condition


def test_make_vec_env_public_and_conditions():
    from slip_envs.agents import make_vec_env

    nominal = make_vec_env(SLIP_ID, 2, 0)
    assert nominal.get_attr("roughness") == [0.0, 0.0]
    hop = make_vec_env("slip_envs/Hopper-v0", 1, 0, algo="sac", condition="disturbed")
    assert hop.get_attr("kick_std") == [0.3]
    hop15 = make_vec_env("slip_envs/Hopper-v0", 2, 0, condition="disturbed1.5x")
    assert hop15.get_attr("kick_std") == pytest.approx([0.45, 0.45], abs=1e-15)
    slip2 = make_vec_env(SLIP_ID, 1, 0, condition="disturbed2x")
    assert slip2.get_attr("roughness") == pytest.approx([0.1], abs=1e-15)
    hop15.close()
    slip2.close()
    for bad in ("windy", "disturbedx", "disturbed0x", "disturbed-1x", "disturbed1.5",
                "Disturbed", 1.5):
        with pytest.raises(ValueError, match="training condition"):
            make_vec_env(SLIP_ID, 1, 0, condition=bad)
    with pytest.raises(ValueError, match="vec_env"):
        make_vec_env(SLIP_ID, 1, 0, vec_env="threads")
    for v in (nominal, hop):
        v.close()


def test_curriculum_widens_the_level_range_of_every_episode():
    venv = rl.make_vec_env(SLIP_ID, 2, 5, condition="curriculum", normalize=False)
    cb = rl.CurriculumCallback(top=0.1, total=1000, ramp=0.5)
    assert cb.target(0) == 0.0 and cb.target(250) == pytest.approx(0.05)
    assert cb.target(500) == cb.target(999) == pytest.approx(0.1)
    venv.env_method("set_disturbance_range", 0.0, 0.08)
    drawn = set()
    for _ in range(5):
        venv.reset()
        levels = venv.get_attr("roughness")
        assert all(0.0 <= v <= 0.08 for v in levels)
        drawn.update(levels)
    assert len(drawn) >= 8  # a new level every episode, different across the copies
    venv.env_method("set_disturbance_range", 0.0, 0.08, 1.0)  # every episode nominal
    venv.reset()
    assert venv.get_attr("roughness") == [0.0, 0.0]
    venv.env_method("set_disturbance_range", 0.0, 0.08, 0.5)
    flat = 0
    for _ in range(20):
        venv.reset()
        flat += sum(v == 0.0 for v in venv.get_attr("roughness"))
    assert 8 <= flat <= 32  # about half of 40 episodes on flat ground
    with pytest.raises(ValueError, match="low <= high"):
        venv.env_method("set_disturbance_range", 0.1, 0.0)
    with pytest.raises(ValueError, match="nominal_share"):
        venv.env_method("set_disturbance_range", 0.0, 0.1, 1.5)
    venv.close()


def test_hyperparams_are_in_rl_zoo3_format_for_both_algorithms():
    from stable_baselines3 import PPO, SAC

    from slip_envs.agents import hyperparams_sac

    assert hyperparams_sac.hyperparams is HYPERPARAMS["sac"]
    for algo, cls in (("ppo", PPO), ("sac", SAC)):
        assert set(HYPERPARAMS[algo]) == set(slip_envs.ENV_IDS)
        for env_id, hp in HYPERPARAMS[algo].items():
            assert int(hp["n_timesteps"]) > 0 and hp["policy"] == "MlpPolicy"
            assert rl.normalize_kwargs(hp["normalize"]) == {"norm_obs": True, "norm_reward": False}
            (name, kw), = rl.wrapper_specs(hp["env_wrapper"])
            assert name == "gymnasium.wrappers.RescaleAction"
            assert kw == {"min_action": -1.0, "max_action": 1.0}
        env = rl.make_vec_env(SLIP_ID, 1, 0, algo=algo)
        rest = {k: v for k, v in HYPERPARAMS[algo][SLIP_ID].items() if k not in rl.ZOO_KEYS}
        cls("MlpPolicy", env, device="cpu", **rest)  # every other key is an argument
        env.close()
    with pytest.raises(ValueError, match="unknown algorithm"):
        rl.get_hyperparams(SLIP_ID, "dqn")
    with pytest.raises(ValueError, match="no PPO hyperparameters"):
        rl.get_hyperparams("CartPole-v1", "ppo")


def test_bad_budget_and_missing_model(tmp_path):
    with pytest.raises(ValueError, match=">= 1"):
        rl.train(SLIP_ID, "ppo", tmp_path / "never", timesteps=0)
    with pytest.raises(ValueError, match="training condition"):
        rl.train(SLIP_ID, "ppo", tmp_path / "never", condition="windy")
    with pytest.raises(FileNotFoundError):
        rl.load_policy(tmp_path / "nothing-here")


def test_importing_agents_does_not_import_torch_or_sb3():
    code = ("import sys, slip_envs.agents as A; A.Policy; A.baselines_for; A.FixedAngle; "
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules, "
            "sorted(m for m in sys.modules if m.startswith(('torch', 'stable')))")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    # without the [train] extra, the trainer's names fail with one line naming it
    missing = ("import sys; sys.modules['torch'] = None; import slip_envs.agents as A\n"
               "try:\n    A.load_policy\nexcept ImportError as e:\n"
               "    assert '[train]' in str(e) and '\\n' not in str(e), e\nelse:\n"
               "    raise SystemExit('no ImportError')")
    subprocess.run([sys.executable, "-c", missing], check=True, timeout=120)
