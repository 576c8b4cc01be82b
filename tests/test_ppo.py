"""slip_envs.agents.ppo: the PPO-only names of slip-envs 0.2 still work (train_ppo,
load_ppo, PPOPolicy) and mean the same as slip_envs.agents.rl's."""
from __future__ import annotations

import numpy as np

from slip_envs.agents import ppo as P
from slip_envs.agents import rl


def test_compat_names(tmp_path):
    res = P.train_ppo("slip_envs/SLIP-v0", tmp_path / "r", timesteps=64, seed=1,
                      progress_bar=False, n_evaluations=0, n_checkpoints=0, tensorboard=False)
    assert isinstance(res.policy, P.PPOPolicy) and P.PPOPolicy is rl.SB3Policy
    assert res.algo == "ppo" and res.condition == "nominal"
    loaded = P.load_ppo(tmp_path / "r")
    x = np.array([1.0, 5.0])
    assert np.array_equal(loaded(x), res.policy(x))
    assert P.load_ppo is rl.load_policy and P.make_vec_env is rl.make_vec_env


def test_training_without_tensorboard_leaves_no_temp_folder(tmp_path, monkeypatch):
    """SB3 makes tempdir/SB3-<time> for every run it has no log folder for; train() must
    not (one empty folder per training run piled up in /tmp)."""
    import tempfile
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)  # conftest's; SB3 would use it instead
    assert tempfile.gettempdir() == str(scratch)
    for algo in ("ppo", "sac"):
        rl.train("slip_envs/SLIP-v0", algo, tmp_path / algo, timesteps=64, seed=1,
                 progress_bar=False, n_evaluations=0, n_checkpoints=0, tensorboard=False)
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")] == []
