"""Packaging: the wheel claims only ``slip_envs``; the core paths (envs, models, rendering,
analysis) run with the training stack blocked; a missing extra is one ImportError line
that names it; the console scripts are declared and resolve."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: modules of the [train] extra that no core path may import
TRAIN_ONLY = ("torch", "stable_baselines3", "tensorboard", "tqdm", "rich")

#: prepended to a subprocess script: any import of TRAIN_ONLY raises ImportError, as if
#: the core install were all there is
BLOCKER = textwrap.dedent(f"""
    import sys
    BLOCKED = {TRAIN_ONLY!r}
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"No module named {{name!r}} (blocked by the test)")
            return None
    sys.meta_path.insert(0, _Block())
""")


def _run(script: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + textwrap.dedent(script)],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_wheel_installs_only_slip_envs(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                        "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("slip_envs-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    dist_info = {t for t in tops if t.endswith(".dist-info")}
    assert tops - dist_info == {"slip_envs"}, sorted(tops)
    packages = {n.rsplit("/", 1)[0] for n in names if n.startswith("slip_envs/")}
    assert {"slip_envs/analysis", "slip_envs/agents", "slip_envs/models",
            "slip_envs/envs"} <= packages
    assert "slip_envs/py.typed" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    # nothing but Python sources, py.typed and metadata
    others = [n for n in names if not n.endswith(".py") and n != "slip_envs/py.typed"
              and not n.split("/")[0].endswith(".dist-info")]
    assert others == []


def test_core_paths_run_without_the_training_stack():
    r = _run("""
        import numpy as np, gymnasium as gym
        import slip_envs
        for env_id in slip_envs.ENV_IDS:
            env = gym.make(env_id, render_mode="rgb_array")
            obs, _ = env.reset(seed=0)
            env.action_space.seed(0)
            assert env.render().ndim == 3
            for _ in range(3):
                obs, r, term, trunc, info = env.step(env.action_space.sample())
                assert env.render().ndim == 3
                if term:
                    break
        from slip_envs.models import SLIP
        from slip_envs.analysis import find_fixed_point, stability_map, floquet_multipliers
        m = SLIP()
        fp = find_fixed_point(m, [0.95, 5.1], [np.deg2rad(68)], energy=m.energy([1.0, 5.0]))
        assert fp.converged and fp.stable
        import slip_envs.agents, slip_envs.agents.baselines, slip_envs.render
        import slip_envs.analysis.sweeps, slip_envs.analysis.robustness, slip_envs.analysis.plots
        import slip_envs.analysis.__main__
        bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED]
        assert not bad, bad
        print("ok")
    """)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout + r.stderr


def test_missing_extra_is_one_import_error_line_naming_it():
    r = _run("""
        try:
            import slip_envs.agents.ppo
        except ImportError as exc:
            print(repr(str(exc)))
        else:
            raise SystemExit("imported without torch")
    """)
    assert r.returncode == 0, r.stderr
    msg = r.stdout.strip()
    assert "\\n" not in msg
    assert "[train]" in msg and "pip install" in msg


@pytest.mark.parametrize("script, target", [
    ("slip-envs-train", "slip_envs.agents.train:main"),
    ("slip-envs-analysis", "slip_envs.analysis.__main__:main"),
])
def test_console_scripts_are_declared_and_resolve(script, target):
    eps = {ep.name: ep for ep in metadata.entry_points(group="console_scripts")}
    assert script in eps, sorted(e for e in eps if e.startswith("slip"))
    assert eps[script].value == target
    assert callable(eps[script].load())


def test_train_py_is_a_thin_entry_point():
    text = (ROOT / "train.py").read_text()
    assert "from slip_envs.agents.train import main" in text
    assert len(text.splitlines()) < 20
    r = subprocess.run([sys.executable, "train.py", "--help"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "usage" in r.stdout
