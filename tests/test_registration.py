"""Registration of the slip_envs ids with Gymnasium (issue 2, "Registration").

Both id forms in fresh interpreters, for every id, are in tests/test_env_conformance.py.
Here: the entry points, registering twice, unknown ids, and SB3's SubprocVecEnv with fork
and with spawn (in a fresh interpreter started outside the repository).
"""
from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import gymnasium as gym
import pytest

import slip_envs

REPO = Path(__file__).resolve().parents[1]
IDS = {
    "slip_envs/Hopper-v0": "slip_envs.envs.hopper:HopperEnv",
    "slip_envs/SLIP-v0": "slip_envs.envs.slip:SLIPEnv",
    "slip_envs/SLIPPER-v0": "slip_envs.envs.slipper:SLIPPEREnv",
}
SUBPROCESS_TIMEOUT_S = 120  # generous: a cold numba cache or a busy machine


def _run(tmp_path: Path, code: str) -> str:
    """Run ``code`` as a script in a fresh interpreter with cwd = tmp_path; return stdout."""
    assert REPO not in tmp_path.resolve().parents and tmp_path.resolve() != REPO
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(code))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc.stdout


def test_all_ids_registered_with_entry_points_and_time_limit():
    for env_id, entry_point in IDS.items():
        spec = gym.spec(env_id)
        assert spec.entry_point == entry_point
        assert spec.max_episode_steps == 200
        module, cls = entry_point.split(":")
        assert spec.vector_entry_point == f"slip_envs.envs.vector:{module}.{cls}"
    assert set(IDS) <= set(slip_envs.ENV_IDS)


def test_register_twice_is_safe():
    before = {k: gym.registry[k] for k in IDS}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        slip_envs.register()
        slip_envs.register()
        importlib.reload(slip_envs)  # re-runs the import-time register()
    assert [str(w.message) for w in caught] == []  # no "Overriding environment" warning
    for k in IDS:
        assert gym.registry[k] == before[k]
    assert sum(k.startswith("slip_envs/") for k in gym.registry) == len(slip_envs.ENV_IDS)
    gym.make("slip_envs/SLIP-v0").reset(seed=0)


@pytest.mark.parametrize("env_id, error", [
    ("slip_envs/Nope-v0", gym.error.NameNotFound),
    ("slip_envs:slip_envs/Nope-v0", gym.error.NameNotFound),
    ("slip_envs/SLIP-v9", gym.error.VersionNotFound),
])
def test_unknown_id_gives_gymnasiums_error(env_id, error):
    with pytest.raises(error):
        gym.make(env_id)


def test_subproc_vec_env_fork_and_spawn(tmp_path):
    pytest.importorskip("stable_baselines3")  # the [train] extra
    out = _run(tmp_path, """
        import numpy as np
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        BETA = 1.16  # rad, near the 1 m / 5 m/s gait

        def run(env_id, start_method):
            vec = make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                               vec_env_kwargs={"start_method": start_method})
            try:
                obs = vec.reset()
                assert obs.shape == (2, 2) and obs.dtype == np.float32, obs
                assert not np.array_equal(obs[0], obs[1])  # seeds 0 and 1
                for _ in range(5):
                    obs, rewards, dones, infos = vec.step(np.full((2, 1), BETA, np.float32))
                    assert obs.shape == (2, 2) and rewards.shape == (2,)
                    assert np.isfinite(rewards).all() and ((0 <= rewards) & (rewards <= 1)).all()
                    assert all("failure" in i for i in infos)
                return vec.get_attr("spec")[0].id
            finally:
                vec.close()

        if __name__ == "__main__":
            import slip_envs  # the plain id needs the registry in the forked workers
            print("fork", run("slip_envs/SLIP-v0", "fork"))
            # spawned workers start fresh: the module-prefixed id imports slip_envs there
            print("spawn", run("slip_envs:slip_envs/SLIP-v0", "spawn"))
    """)
    assert out.split() == ["fork", "slip_envs/SLIP-v0", "spawn", "slip_envs/SLIP-v0"]
