"""train.py: a tiny-budget run in a subprocess writes a valid report (schema checked) and
the figures; `evaluate --model` reuses its model; bad arguments exit non-zero with a
message; --help documents every option."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest

import slip_envs

from slip_envs.agents import train

ROOT = Path(__file__).resolve().parents[1]

POLICY_KEYS = {"kind", "mean_return", "std_return", "survival_rate", "survival_rate_rough",
               "fixed_point", "multipliers", "spectral_radius", "convergence_strides",
               "timesteps"}
FIGURES = ("learning_curve", "return_map", "multipliers", "phase_portrait")


def _strict_json(path: Path) -> dict:
    """Parse as standard JSON: NaN and Infinity are not JSON."""
    def bad(token: str):
        raise ValueError(f"{path} is not strict JSON: {token}")
    return json.loads(path.read_text(), parse_constant=bad)


def _check_report(report: dict, env_ids: list[str]) -> None:
    assert set(report) == {"created", "seed", "envs"}
    datetime.fromisoformat(report["created"])
    assert isinstance(report["seed"], int)
    assert set(report["envs"]) <= set(env_ids)
    for env_id, entry in report["envs"].items():
        assert set(entry) == {"policies"}
        assert "ppo" in entry["policies"]
        for name, p in entry["policies"].items():
            assert set(p) == POLICY_KEYS, name
            assert p["kind"] in ("baseline", "ppo")
            for k in ("mean_return", "std_return", "survival_rate", "survival_rate_rough"):
                assert isinstance(p[k], float) and math.isfinite(p[k]), (name, k)
            assert 0.0 <= p["survival_rate"] <= 1.0 and 0.0 <= p["survival_rate_rough"] <= 1.0
            fp = p["fixed_point"]
            assert set(fp) == {"state", "action", "converged"}
            assert isinstance(fp["converged"], bool)
            assert all(isinstance(v, float) for v in fp["state"] + fp["action"])
            assert all(len(z) == 2 and all(isinstance(c, float) for c in z)
                       for z in p["multipliers"])
            assert p["spectral_radius"] is None or isinstance(p["spectral_radius"], float)
            if p["multipliers"]:
                rho = max(math.hypot(*z) for z in p["multipliers"])
                assert p["spectral_radius"] == pytest.approx(rho)
            assert p["convergence_strides"] is None or isinstance(p["convergence_strides"], int)
            if p["kind"] == "ppo":
                assert isinstance(p["timesteps"], int) and p["timesteps"] > 0
            else:
                assert p["timesteps"] is None


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    proc = subprocess.run(
        [sys.executable, "train.py", "--env", "all", "--timesteps", "512", "--eval-episodes",
         "2", "--seed", "1", "--out", str(out), "--no-progress-bar"],
        cwd=ROOT, capture_output=True, text=True, timeout=240)
    return out, proc


def test_tiny_run_writes_a_valid_report(tiny_run):
    out, proc = tiny_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = _strict_json(out / "report.json")
    _check_report(report, list(slip_envs.ENV_IDS))
    assert report["seed"] == 1
    assert "slip_envs/SLIP-v0" in report["envs"]
    assert set(report["envs"]["slip_envs/SLIP-v0"]["policies"]) == {
        "fixed_angle", "deadbeat", "lqr", "ppo"}
    md = (out / "report.md").read_text()
    for env_id in slip_envs.ENV_IDS:  # every env is reported: run, skipped or failed
        assert f"## {env_id}" in md
    for env_id in report["envs"]:
        slug = env_id.split("/")[-1]
        for fig in FIGURES:
            png = out / f"{slug}_{fig}.png"
            assert png.is_file() and png.stat().st_size > 1000, png
        assert f"== {env_id} ==" in proc.stdout  # the printed comparison table
        assert "spectral radius" in proc.stdout


def test_evaluate_subcommand_reuses_the_model(tiny_run, tmp_path, capsys):
    out, proc = tiny_run
    assert proc.returncode == 0
    model = out / "SLIP-v0" / "ppo" / "final"
    rc = train.main(["evaluate", "--model", str(model), "--eval-episodes", "1",
                     "--out", str(tmp_path)])
    assert rc == 0
    report = _strict_json(tmp_path / "report.json")
    _check_report(report, ["slip_envs/SLIP-v0"])
    assert report["envs"]["slip_envs/SLIP-v0"]["policies"]["ppo"]["timesteps"] >= 512
    assert "== slip_envs/SLIP-v0 ==" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--env", "Nope-v0"], "unknown env id"),
    (["--timesteps", "0"], "must be an integer >= 1"),
    (["--timesteps", "many"], "must be an integer"),
    (["--eval-episodes", "-3"], "must be an integer >= 1"),
    (["--n-envs", "0"], "must be an integer >= 1"),
    (["--seed", "-1"], "seed must be an integer in [0, 2147483647]"),
    (["--vec-env", "threads"], "invalid choice"),
    (["evaluate"], "--model"),
    (["evaluate", "--model", "x", "--env", "all"], "unknown env id"),
])
def test_bad_arguments_exit_non_zero_with_a_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        train.parse_args(argv)
    assert exc.value.code != 0
    assert message in capsys.readouterr().err


def test_evaluate_missing_model_fails_cleanly(tmp_path, capsys):
    assert train.main(["evaluate", "--model", str(tmp_path / "none"), "--out",
                       str(tmp_path / "o")]) != 0
    assert "cannot load model" in capsys.readouterr().err


def test_real_cli_exit_status_and_help():
    bad = subprocess.run([sys.executable, "train.py", "--env", "Nope-v0"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "unknown env id" in bad.stderr
    ok = subprocess.run([sys.executable, "train.py", "--help"], cwd=ROOT, capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0
    for line in train._field_docs(train.Args).values():
        assert line.split()[0] in ok.stdout
    for flag in ("--env", "--timesteps", "--seed", "--n-envs", "--eval-episodes", "--out",
                 "--demo", "evaluate"):
        assert flag in ok.stdout


def test_short_env_names_are_accepted():
    assert train.parse_args(["--env", "SLIP-v0"]).env == "slip_envs/SLIP-v0"
    args = train.parse_args(["evaluate", "--model", "m"])
    assert isinstance(args, train.EvaluateArgs) and args.model == "m"


@pytest.mark.parametrize("sub", [[], ["evaluate", "--model", "MODEL"]])
def test_out_that_is_a_file_fails_cleanly(sub, tiny_run, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    model = tiny_run[0] / "SLIP-v0" / "ppo" / "final"
    argv = [str(model) if a == "MODEL" else a for a in sub]
    rc = train.main(argv + ["--out", str(blocker)] + ([] if sub else [
        "--env", "SLIP-v0", "--timesteps", "8", "--eval-episodes", "1", "--no-progress-bar"]))
    assert rc == 2
    err = capsys.readouterr().err
    assert "--out" in err and "a_file" in err
