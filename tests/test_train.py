"""train.py: a tiny two-seed PPO+SAC run in a subprocess writes a valid report (schema
checked: per-seed figures, aggregates with intervals), robustness JSON and PNG, and loadable
models with meta.json; `evaluate --model` reuses every seed of a saved policy and refuses a
model of another env (exit 2); every env runs through the trainer; bad arguments exit
non-zero with a message; --help documents every option and its default."""
from __future__ import annotations

import dataclasses

import json
import math
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

import slip_envs

from slip_envs.agents import train

ROOT = Path(__file__).resolve().parents[1]

SUMMARY_KEYS = {"mean", "ci", "n_seeds", "n_episodes"}
SUMMARIES = ("survival_nominal", "survival_rough", "return_nominal", "return_rough",
             "strides_nominal", "strides_rough", "auc_survival", "spectral_radius")
RUN_KEYS = {"seed", "model", "timesteps", "train_seconds", "mean_return", "std_return",
            "survival_rate", "mean_strides", "mean_return_rough", "survival_rate_rough",
            "mean_strides_rough", "failures", "fixed_point", "multipliers", "spectral_radius",
            "convergence_strides"}
FIGURES = ("robustness", "learning_curve", "return_map", "multipliers", "phase_portrait")
SEEDS = [0, 1]
EPISODES = 2


def _strict_json(path: Path) -> dict:
    """Parse as standard JSON: NaN and Infinity are not JSON."""
    def bad(token: str):
        raise ValueError(f"{path} is not strict JSON: {token}")
    return json.loads(path.read_text(), parse_constant=bad)


def _check_summary(s: dict, learned: bool, n_seeds: int) -> None:
    assert set(s) >= SUMMARY_KEYS
    assert s["mean"] is None or (isinstance(s["mean"], float) and math.isfinite(s["mean"]))
    if learned and n_seeds < 2:
        assert s["ci"] is None  # one seed: no interval, not faked
    if s["ci"] is not None:
        lo, hi = s["ci"]
        assert lo <= s["mean"] + 1e-12 and s["mean"] <= hi + 1e-12


def _check_report(report: dict, env_ids: list[str], n_levels: int = 9) -> None:
    assert report["schema"] == 2
    datetime.fromisoformat(report["created"])
    assert set(report["envs"]) <= set(env_ids)
    assert len(report["multiples"]) == n_levels and 0.0 in report["multiples"]
    for env_id, entry in report["envs"].items():
        assert set(entry) == {"disturbance", "policies", "comparison"}
        assert len(entry["disturbance"]["levels"]) == n_levels
        for name, p in entry["policies"].items():
            learned = p["kind"] == "learned"
            assert p["kind"] in ("baseline", "learned")
            assert len(p["runs"]) == (len(p["seeds"]) if learned else 1)
            for r in p["runs"]:
                assert set(r) == RUN_KEYS, name
                assert 0.0 <= r["survival_rate"] <= 1.0 and 0.0 <= r["survival_rate_rough"] <= 1.0
                if r["multipliers"]:
                    rho = max(math.hypot(*z) for z in r["multipliers"])
                    assert r["spectral_radius"] == pytest.approx(rho)
                if learned:
                    assert isinstance(r["timesteps"], int) and r["timesteps"] > 0
                    assert (Path(r["model"]) / "final" / "meta.json").is_file()
                else:
                    assert r["seed"] is None and r["timesteps"] is None
            for key in SUMMARIES:
                _check_summary(p["summary"][key], learned, len(p["seeds"]))
            for key in ("survival", "strides"):
                assert len(p["robustness"][key]) == n_levels
                for s in p["robustness"][key]:
                    _check_summary(s, learned, len(p["seeds"]))
        c = entry["comparison"]
        assert c["best_baseline"] in entry["policies"]
        for name, e in c["learned"].items():
            assert entry["policies"][name]["kind"] == "learned"
            assert set(e["target"]) == {"auc", "rough", "stable", "return", "all"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The brief's run: two seeds, PPO and SAC, trained on the disturbed SLIP."""
    out = tmp_path_factory.mktemp("run")
    proc = subprocess.run(
        [sys.executable, "train.py", "--seeds", *map(str, SEEDS), "--env", "slip_envs/SLIP-v0",
         "--algo", "ppo", "sac", "--train-condition", "disturbed", "--timesteps", "300",
         "--selection-episodes", "1",
         "--eval-episodes", str(EPISODES), "--out", str(out), "--no-progress-bar"],
        cwd=ROOT, capture_output=True, text=True, timeout=400)
    return out, proc


def test_tiny_run_writes_per_seed_and_aggregate_figures_with_cis(tiny_run):
    out, proc = tiny_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = _strict_json(out / "report.json")
    _check_report(report, ["slip_envs/SLIP-v0"])
    assert report["seeds"] == SEEDS and report["eval_episodes"] == EPISODES
    pols = report["envs"]["slip_envs/SLIP-v0"]["policies"]
    assert set(pols) == {"fixed_angle", "deadbeat", "lqr", "deadbeat_raised", "lqr_raised",
                         "ppo_disturbed", "sac_disturbed"}
    for name in ("ppo_disturbed", "sac_disturbed"):
        p = pols[name]
        assert p["seeds"] == SEEDS and [r["seed"] for r in p["runs"]] == SEEDS
        assert p["condition"] == "disturbed" and p["algo"] == name.split("_")[0]
        s = p["summary"]["auc_survival"]
        assert s["n_seeds"] == 2 and s["n_episodes"] == EPISODES and s["ci"] is not None
    assert pols["lqr"]["summary"]["auc_survival"]["n_seeds"] == 0
    # per-seed models load, with their meta.json, and the recorded condition
    from slip_envs.agents import load_policy

    for algo in ("ppo", "sac"):
        for seed in SEEDS:
            d = out / "SLIP-v0" / algo / "disturbed" / f"seed{seed}"
            meta = json.loads((d / "final" / "meta.json").read_text())
            assert (meta["algo"], meta["condition"], meta["seed"]) == (algo, "disturbed", seed)
            pol = load_policy(d)
            assert pol(np.array([1.0, 5.0])).shape == (1,)
    rob = _strict_json(out / "SLIP-v0_robustness.json")
    assert rob["env_id"] == "slip_envs/SLIP-v0" and len(rob["levels"]) == 9
    assert rob["levels"][-1] == pytest.approx(2 * 0.05)
    assert set(rob["policies"]) == set(pols)
    for fig in FIGURES:
        png = out / f"SLIP-v0_{fig}.png"
        assert png.is_file() and png.stat().st_size > 1000, png
    md = (out / "report.md").read_text()
    assert "## slip_envs/SLIP-v0" in md and "[95 % interval]" in md
    assert "2 × 2" in md  # seeds × episodes behind each learned number
    assert "== slip_envs/SLIP-v0 ==" in proc.stdout and "[train 4/4]" in proc.stdout


def test_evaluate_reuses_every_seed_of_a_saved_policy(tiny_run, tmp_path, capsys):
    out, proc = tiny_run
    assert proc.returncode == 0
    rc = train.main(["evaluate", "--model", str(out / "SLIP-v0" / "ppo" / "disturbed"),
                     "--eval-episodes", "1", "--out", str(tmp_path), "--no-figures"])
    assert rc == 0
    report = _strict_json(tmp_path / "report.json")
    _check_report(report, ["slip_envs/SLIP-v0"])
    p = report["envs"]["slip_envs/SLIP-v0"]["policies"]["ppo_disturbed"]
    assert p["seeds"] == SEEDS and p["runs"][0]["timesteps"] >= 300
    assert (tmp_path / "SLIP-v0_robustness.json").is_file()
    assert "== slip_envs/SLIP-v0 ==" in capsys.readouterr().out


@pytest.mark.parametrize("other", ["slip_envs/Hopper-v0", "slip_envs/SLIPPER-v0"])
def test_evaluate_refuses_a_model_of_another_env(tiny_run, other, tmp_path, capsys):
    out, _ = tiny_run
    model = out / "SLIP-v0" / "ppo" / "disturbed" / "seed0"
    rc = train.main(["evaluate", "--model", str(model), "--env", other, "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "trained on 'slip_envs/SLIP-v0'" in err and other in err
    assert not (tmp_path / "report.json").exists()


def test_every_env_runs_through_the_trainer(tmp_path):
    """Hopper and SLIPPER too (PPO, one seed: the interval is absent, not faked)."""
    rc = train.main(["--env", "all", "--timesteps", "128", "--eval-episodes", "1",
                     "--selection-episodes", "1", "--out",
                     str(tmp_path), "--no-progress-bar", "--no-figures"])
    assert rc == 0
    report = _strict_json(tmp_path / "report.json")
    _check_report(report, list(slip_envs.ENV_IDS))
    assert set(report["envs"]) == set(slip_envs.ENV_IDS)
    for entry in report["envs"].values():
        p = entry["policies"]["ppo_curriculum"]  # the default training condition
        assert p["summary"]["survival_rough"]["ci"] is None
        assert entry["comparison"]["learned"]["ppo_curriculum"]["target"]["auc"] is None


@pytest.mark.parametrize("argv, message", [
    (["--env", "Nope-v0"], "unknown env id"),
    (["--timesteps", "0"], "must be an integer >= 1"),
    (["--timesteps", "many"], "must be an integer"),
    (["--eval-episodes", "-3"], "must be an integer >= 1"),
    (["--n-envs", "0"], "must be an integer >= 1"),
    (["--seeds", "-1"], "seed must be an integer in [0, 2147483647]"),
    (["--seeds", "1", "1"], "must be distinct"),
    (["--algo", "dqn"], "invalid choice"),
    (["--train-condition", "windy"], "unknown training condition"),
    (["--train-condition", "disturbed0x"], "disturbed<m>x"),
    (["--preset", "huge"], "invalid choice"),
    (["--jobs", "0"], "must be an integer >= 1"),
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
    cli = {f.name for f in dataclasses.fields(train.Args) if f.metadata.get("cli", True)}
    assert {"condition_by_env", "n_envs_by_run"}.isdisjoint(cli)  # set by presets only
    for name, line in train._field_docs(train.Args).items():
        if name in cli:
            assert line.split()[0] in ok.stdout
    for flag in ("--env", "--timesteps", "--seeds", "--n-seeds", "--algo", "--train-condition",
                 "--n-envs", "--eval-episodes", "--out", "--demo", "--preset", "evaluate"):
        assert flag in ok.stdout
    text = " ".join(ok.stdout.split())  # argparse wraps lines
    assert "(default: ppo)" in text and "(default: 20)" in text  # defaults shown


def test_short_env_names_are_accepted():
    assert train.parse_args(["--env", "SLIP-v0"]).env == "slip_envs/SLIP-v0"


def test_seeds_and_presets():
    assert train.parse_args(["--n-seeds", "3"]).seeds == [0, 1, 2]
    assert train.parse_args(["--seeds", "4", "7"]).seeds == [4, 7]
    full = train.parse_args(["--preset", "full"])
    assert len(full.seeds) >= 3 and full.env == "all" and full.resume
    assert set(full.train_condition) <= {"disturbed", "curriculum"}
    assert full.condition_by_env == {e: [c] for e, c in train.FULL_CONDITIONS.items()}
    assert full.n_envs_by_run == train.FULL_N_ENVS
    given = train.parse_args(["--preset", "full", "--train-condition", "curriculum",
                              "--n-envs", "3"])
    assert given.condition_by_env == {} and given.n_envs_by_run == {}  # explicit wins
    assert train.parse_args([]).condition_by_env == {}
    assert train.parse_args(["--train-condition", "disturbed1.5x"]).train_condition == [
        "disturbed1.5x"]
    assert train.parse_args(["--preset", "full", "--seeds", "5"]).seeds == [5]  # explicit wins
    demo = train.parse_args(["--demo"])
    assert demo.demo and demo.seeds == [0] and demo.eval_episodes == 10
    args = train.parse_args(["evaluate", "--model", "m"])
    assert isinstance(args, train.EvaluateArgs) and args.model == ["m"]


@pytest.mark.parametrize("sub", [[], ["evaluate", "--model", "MODEL"]])
def test_out_that_is_a_file_fails_cleanly(sub, tiny_run, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    model = tiny_run[0] / "SLIP-v0" / "ppo" / "disturbed" / "seed0"
    argv = [str(model) if a == "MODEL" else a for a in sub]
    rc = train.main(argv + ["--out", str(blocker)] + ([] if sub else [
        "--env", "SLIP-v0", "--timesteps", "8", "--eval-episodes", "1", "--no-progress-bar"]))
    assert rc == 2
    err = capsys.readouterr().err
    assert "--out" in err and "a_file" in err


class _Stop(Exception):
    pass


def _planned_jobs(argv, monkeypatch):
    """The training jobs main_train would run for argv (stopped before any training)."""
    seen = []

    def fake_run_jobs(fn, jobs, n, label):
        seen.extend(jobs)
        raise _Stop

    monkeypatch.setattr(train, "run_jobs", fake_run_jobs)
    with pytest.raises(_Stop):
        train.main_train(train.parse_args(argv))
    return seen


def test_full_preset_plans_the_hopper_at_its_own_condition(tmp_path, monkeypatch):
    jobs = _planned_jobs(["--preset", "full", "--out", str(tmp_path / "f")], monkeypatch)
    assert len(jobs) == 30
    for j in jobs:
        if j.env_id == "slip_envs/Hopper-v0":
            assert j.condition == "disturbed1.5x"
            assert j.n_envs == (2 if j.algo == "ppo" else None)
            assert j.out_dir.endswith(f"Hopper-v0/{j.algo}/disturbed1.5x/seed{j.seed}")
        else:
            assert j.condition == "curriculum" and j.n_envs is None
    hop_ppo = next(j for j in jobs if j.env_id == "slip_envs/Hopper-v0" and j.algo == "ppo")
    assert hop_ppo.timesteps == train.FULL_TIMESTEPS[("ppo", "slip_envs/Hopper-v0")]
    mine = _planned_jobs(["--preset", "full", "--train-condition", "nominal", "--out",
                          str(tmp_path / "g")], monkeypatch)
    assert {j.condition for j in mine} == {"nominal"}
