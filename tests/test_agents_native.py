"""Training on the native vector env (``vec_env="native"``, issue 14.3, trainer side).

The reference is the trainer's DummyVecEnv recipe (``make_vec_env(vec_env="dummy")``:
Monitor → DisturbanceControl → RescaleAction per copy, VecNormalize on top): the native
recipe (NativeVecEnv with RescaleAction and DisturbanceControl applied to the batch,
VecMonitor, the same VecNormalize) must give the same normalized observations, rewards,
dones and terminal observations step by step under the same actions, on every env id,
for fixed and for evolving normalization statistics and through the curriculum's
per-episode level draws; PPO and SAC learning on it must end with the same network
parameters and statistics, bit for bit, on every env id; and a full training run
(rl.train, and train.py --vec-env native) leaves the same kind of artefacts (models,
meta.json, monitor logs the learning curve reads) and the same best-model selection.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import slip_envs

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

from slip_envs.agents import rl  # noqa: E402
from slip_envs.agents.disturbance import disturbance  # noqa: E402
from slip_envs.agents.figures import read_monitor  # noqa: E402
from slip_envs.agents.sb3_vector import NativeVecEnv  # noqa: E402

SLIP_ID = "slip_envs/SLIP-v0"
ENV_IDS = sorted(slip_envs.ENV_IDS)


@pytest.fixture
def one_torch_thread():
    """One torch thread for the block (the trainer's setting; with two on a shared 2-core
    machine SAC's small updates run ~10x slower), restored after."""
    n = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n)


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
] + [(e, "curriculum", True) for e in ENV_IDS])  # a level drawn per episode and copy
def test_native_recipe_equals_the_dummy_recipe_step_by_step(env_id, condition, training):
    n = 4
    ref, nat = _pair(env_id, condition, n, training)
    if not training:  # the same frozen, nontrivial statistics in both
        for v in (ref, nat):
            v.obs_rms.mean = np.array([0.95, 4.8])
            v.obs_rms.var = np.array([0.01, 0.2])
    keyword = disturbance(env_id).keyword
    if condition == "curriculum":
        top = 2.0 * disturbance(env_id).rough  # the curriculum's widest range
        for v in (ref, nat):  # as the CurriculumCallback does after the first reset
            v.reset()
            v.env_method("set_disturbance_range", 0.0, top, 0.3)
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


#: tiny learn() budgets: PPO one rollout (n_steps per copy) and its update; SAC gradient
#: steps after a short warm-up
_TINY = {"ppo": ({"n_steps": 16, "batch_size": 32, "n_epochs": 2}, 64),
         "sac": ({"learning_starts": 20, "batch_size": 32}, 50)}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ppo_and_sac_learn_the_same_on_both_recipes_on_every_env(env_id, algo,
                                                                   one_torch_thread):
    """learn() on the curriculum's widest range (levels drawn per episode): the same
    network and normalization statistics, bit for bit, at the trainer's n_envs."""
    over, steps = _TINY[algo]
    out = []
    for vec in ("dummy", "native"):
        hp = rl.get_hyperparams(env_id, algo)
        n = int(hp["n_envs"])
        for k in rl.ZOO_KEYS:
            hp.pop(k, None)
        venv = rl.make_vec_env(env_id, n, 3, algo=algo, condition="curriculum", vec_env=vec)
        venv.env_method("set_disturbance_range", 0.0, 2.0 * disturbance(env_id).rough, 0.5)
        model = rl.ALGOS[algo]("MlpPolicy", venv, seed=3, device="cpu", **{**hp, **over})
        model.learn(steps)
        out.append((model.policy.state_dict(), venv.obs_rms.mean.copy(),
                    venv.obs_rms.var.copy(), venv.get_attr(disturbance(env_id).keyword)))
        venv.close()
    (pa, ma, va, la), (pb, mb, vb, lb) = out
    assert pa.keys() == pb.keys()
    for k in pa:
        assert th.equal(pa[k], pb[k]), k
    assert np.array_equal(ma, mb) and np.array_equal(va, vb)
    assert la == lb  # the levels the copies drew last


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


def test_train_cli_with_native_vec_env(tmp_path, capsys):
    """``train.py --vec-env native`` end to end, PPO and SAC (one env; every env's
    learn() is compared above): the run finishes, the models are trained on the native
    recipe (its one VecMonitor file) and evaluated beside the baselines."""
    from slip_envs.agents import train

    rc = train.main(["--env", "SLIP-v0", "--algo", "ppo", "sac", "--vec-env", "native",
                     "--timesteps", "128", "--eval-episodes", "2", "--selection-episodes", "1",
                     "--out", str(tmp_path), "--no-progress-bar", "--no-figures"])
    assert rc == 0, capsys.readouterr().err
    report = json.loads((tmp_path / "report.json").read_text())
    policies = report["envs"][SLIP_ID]["policies"]
    for algo in ("ppo", "sac"):
        run = tmp_path / "SLIP-v0" / algo / "curriculum" / "seed0"
        assert (run / "monitor" / "native.monitor.csv").is_file(), algo
        assert not list((run / "monitor").glob("0.monitor.csv"))
        assert f"{algo}_curriculum" in policies
    assert any(p.get("kind") == "baseline" for p in policies.values())


def test_importing_rl_keeps_numba_threadsafe_and_openmp_passive(tmp_path):
    """In a fresh interpreter that imports slip_envs.agents.rl first: OMP_WAIT_POLICY is
    PASSIVE, and two threads launching numba parallel kernels at once (as the thread
    workers of a Dask cluster do) run to the end with the results of one thread (numba's
    workqueue layer would abort the process here)."""
    import subprocess
    import sys
    import textwrap

    script = tmp_path / "threads.py"
    script.write_text(textwrap.dedent("""
        import os, threading, numpy as np
        import slip_envs.agents.rl
        import numba
        from slip_envs.models import SLIP
        m = SLIP()
        X = np.tile([1.0, 5.0], (4096, 1)) * np.linspace(0.9, 1.1, 4096)[:, None]
        A = np.full((4096, 1), 1.18)
        ref = m.stride_batch(X, A).state
        out = []
        def work():
            for _ in range(20):
                out.append(np.array_equal(m.stride_batch(X, A).state, ref, equal_nan=True))
        ts = [threading.Thread(target=work) for _ in range(2)]
        [t.start() for t in ts]
        [t.join() for t in ts]
        print(os.environ.get("OMP_WAIT_POLICY"), numba.threading_layer(), all(out), len(out))
    """))
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY",
                                                            "NUMBA_THREADING_LAYER")}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    policy, layer, same, n = out.stdout.split()
    assert policy == "PASSIVE" and layer != "workqueue" and same == "True" and n == "40"
