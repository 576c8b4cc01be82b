"""Training on the native vector env (``vec_env="native"``, issue 14.3, trainer side).

The reference is the trainer's DummyVecEnv recipe (``make_vec_env(vec_env="dummy")``:
Monitor → DisturbanceControl → RescaleAction per copy, VecNormalize on top): the native
recipe (NativeVecEnv with RescaleAction and DisturbanceControl applied to the batch,
VecMonitor, the same VecNormalize) must give the same normalized observations, rewards,
dones and terminal observations step by step under the same actions, for fixed and for
evolving normalization statistics and through the curriculum's per-episode level draws;
and PPO and SAC trained on it must end with the same network parameters, bit for bit,
leaving the same kind of artefacts (models, meta.json, monitor logs the learning curve
reads).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

from slip_envs.agents import rl  # noqa: E402
from slip_envs.agents.figures import read_monitor  # noqa: E402
from slip_envs.agents.sb3_vector import NativeVecEnv  # noqa: E402

SLIP_ID = "slip_envs/SLIP-v0"
HOPPER_ID = "slip_envs/Hopper-v0"


def _pair(env_id: str, condition: str, n: int, training: bool):
    ref = rl.make_vec_env(env_id, n, 7, condition=condition, training=training)
    nat = rl.make_vec_env(env_id, n, 7, condition=condition, training=training,
                          vec_env="native")
    assert isinstance(nat, VecNormalize) and isinstance(nat.venv, VecMonitor)
    assert isinstance(nat.venv.venv, NativeVecEnv)
    assert nat.action_space == ref.action_space  # the agent's box: [-1, 1]
    assert nat.observation_space == ref.observation_space
    return ref, nat


@pytest.mark.parametrize("env_id, condition, training", [
    (SLIP_ID, "disturbed", False),   # frozen statistics (as the evaluation env)
    (SLIP_ID, "nominal", True),      # statistics updated from the batches
    (HOPPER_ID, "curriculum", True),  # a level drawn per episode and copy
])
def test_native_recipe_equals_the_dummy_recipe_step_by_step(env_id, condition, training):
    n = 4
    ref, nat = _pair(env_id, condition, n, training)
    if not training:  # the same frozen, nontrivial statistics in both
        for v in (ref, nat):
            v.obs_rms.mean = np.array([0.95, 4.8])
            v.obs_rms.var = np.array([0.01, 0.2])
    keyword = "kick_std" if env_id == HOPPER_ID else "roughness"
    if condition == "curriculum":
        for v in (ref, nat):  # as the CurriculumCallback does after the first reset
            v.reset()
            v.env_method("set_disturbance_range", 0.0, 0.6, 0.3)
    o1, o2 = ref.reset(), nat.reset()
    assert np.array_equal(o1, o2)
    assert nat.get_attr(keyword) == ref.get_attr(keyword)
    rng = np.random.default_rng(0)
    dones = 0
    levels = set()
    for t in range(150):
        a = rng.uniform(-1.1, 1.1, (n,) + ref.action_space.shape).astype(np.float32)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = nat.step(a)
        assert np.array_equal(o1, o2) and o1.dtype == o2.dtype, t
        assert np.array_equal(r1, r2) and r1.dtype == r2.dtype, t
        assert np.array_equal(d1, d2), t
        for k in np.flatnonzero(d1):
            assert np.array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i1[k]["episode"]["l"] == i2[k]["episode"]["l"]
            # Monitor rounds its float64 sum to 1e-6; VecMonitor sums in float32
            assert i1[k]["episode"]["r"] == pytest.approx(i2[k]["episode"]["r"], rel=1e-5,
                                                          abs=1e-6)
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"]
        got = nat.get_attr(keyword)
        assert got == ref.get_attr(keyword), t
        levels.update(got)
        dones += int(d1.sum())
        if training:
            assert np.array_equal(ref.obs_rms.mean, nat.obs_rms.mean)
            assert np.array_equal(ref.obs_rms.var, nat.obs_rms.var)
    assert dones >= 4  # autoresets were compared too
    if condition == "curriculum":
        assert len(levels) >= 4 and 0.0 in levels  # per-episode draws, some nominal
    ref.close()
    nat.close()


def test_native_options_and_their_errors():
    nat = NativeVecEnv(SLIP_ID, 3, rescale_action=(np.float32(-1.0), np.float32(1.0)),
                       disturbance="roughness", roughness=0.02)
    assert nat.action_space.low.tolist() == [-1.0] and nat.action_space.high.tolist() == [1.0]
    assert nat.get_attr("roughness") == [0.02] * 3
    nat.env_method("set_disturbance", 0.04, indices=[1])
    assert nat.get_attr("disturbance_level") == [0.02, 0.04, 0.02]
    assert nat.venv.levels("roughness").tolist() == [0.02, 0.04, 0.02]
    nat.set_attr("roughness", 0.0)
    assert nat.venv.levels("roughness").tolist() == [0.0] * 3
    with pytest.raises(ValueError, match="low <= high"):
        nat.env_method("set_disturbance_range", 0.1, 0.0)
    with pytest.raises(ValueError, match="nominal_share"):
        nat.env_method("set_disturbance_range", 0.0, 0.1, 1.5)
    with pytest.raises(ValueError, match=">= 0"):
        nat.env_method("set_disturbance", -0.1)
    with pytest.raises(ValueError, match="disturbance must be"):
        NativeVecEnv(SLIP_ID, 2, disturbance="wind")
    with pytest.raises(Exception, match="[Mm]in action"):
        NativeVecEnv(SLIP_ID, 2, rescale_action=(1.0, 1.0))
    with pytest.raises(ValueError, match="no batched form"):
        rl._native_rescale([("gymnasium.wrappers.ClipAction", {})])
    with pytest.raises(ValueError, match="vec_env"):
        rl.make_vec_env(SLIP_ID, 1, 0, vec_env="threads")
    nat.close()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """PPO (curriculum) and SAC (disturbed) on SLIP, each on both vectorizations."""
    out = tmp_path_factory.mktemp("native")
    runs = {}
    for algo, cond, steps, over in (("ppo", "curriculum", 256, {"n_steps": 32}),
                                    ("sac", "disturbed", 160, {"learning_starts": 40})):
        for vec in ("dummy", "native"):
            runs[algo, vec] = rl.train(SLIP_ID, algo, out / algo / vec, condition=cond,
                                       timesteps=steps, seed=4, vec_env=vec,
                                       progress_bar=False, n_evaluations=2, eval_episodes=2,
                                       n_checkpoints=1, tensorboard=False, overrides=over)
    return runs


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_native_training_equals_dummy_training(trained, algo):
    a, b = trained[algo, "dummy"], trained[algo, "native"]
    pa = a.final_policy.sb3_model.policy.state_dict()
    pb = b.final_policy.sb3_model.policy.state_dict()
    assert pa.keys() == pb.keys()
    for k in pa:
        assert th.equal(pa[k], pb[k]), k
    va, vb = a.final_policy.vec_normalize, b.final_policy.vec_normalize
    assert np.array_equal(va.obs_rms.mean, vb.obs_rms.mean)
    assert np.array_equal(va.obs_rms.var, vb.obs_rms.var)
    # best-model selection ran on the same episodes and chose the same model
    ea = np.load(a.out_dir / "eval" / "evaluations.npz")
    eb = np.load(b.out_dir / "eval" / "evaluations.npz")
    assert np.array_equal(ea["results"], eb["results"])
    assert a.used_best == b.used_best
    obs = np.array([[1.0, 5.0], [0.93, 5.2]])
    assert np.array_equal(a.policy.predict(obs)[0], b.policy.predict(obs)[0])


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_native_training_artefacts_and_learning_curve(trained, algo):
    r = trained[algo, "native"]
    d = r.out_dir
    for f in ("final/model.zip", "final/vecnormalize.pkl", "final/meta.json",
              "eval/evaluations.npz", "monitor/native.monitor.csv"):
        assert (d / f).is_file(), f
    assert list((d / "checkpoints").glob(f"{algo}_*_steps.zip"))
    meta = json.loads((d / "final" / "meta.json").read_text())
    assert meta["env_id"] == SLIP_ID and meta["algo"] == algo and meta["timesteps"] >= 160
    # the learning curve: the same episodes (lengths, and returns to VecMonitor's float32
    # sums) as the dummy run's per-copy Monitor files
    ts, rets = read_monitor(d / "monitor")
    ts_ref, rets_ref = read_monitor(trained[algo, "dummy"].out_dir / "monitor")
    assert ts.size == ts_ref.size > 0 and ts[-1] == ts_ref[-1]
    np.testing.assert_allclose(np.sort(rets), np.sort(rets_ref), rtol=1e-5, atol=1e-6)
    loaded = rl.load_policy(d, env_id=SLIP_ID)
    assert np.array_equal(loaded.predict(np.array([[1.0, 5.0]]))[0],
                          r.policy.predict(np.array([[1.0, 5.0]]))[0])


def test_the_learning_curve_figure_reads_a_native_run(trained, tmp_path):
    pytest.importorskip("matplotlib")
    from slip_envs.agents.figures import plot_learning_curves

    path = tmp_path / "lc.png"
    plot_learning_curves(SLIP_ID, {"ppo_curriculum": [Path(trained["ppo", "native"].out_dir)]},
                         {"lqr": 150.0}, path)
    assert path.is_file() and path.stat().st_size > 1000
