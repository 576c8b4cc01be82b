"""slip_envs.agents.report: aggregation over seeds and episodes, the best baselines, the paired
differences and the four targets, on hand-made evaluations whose answers are known."""
from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from slip_envs.agents import report as R
from slip_envs.agents.evaluate import EpisodeStats, GaitAnalysis, PolicyEvaluation

ENV = "slip_envs/SLIP-v0"
MULT = (0.0, 1.0, 2.0)
E = 4  # episodes per level


def _ev(name: str, survived: list[list[int]], ret0: float, rho: float,
        kind: str = "baseline") -> PolicyEvaluation:
    """A fake evaluation: survived[level][episode], nominal return ret0 per episode."""
    curve = []
    for j, s in enumerate(survived):
        s = np.array(s, dtype=bool)
        rets = np.full(E, ret0 if j == 0 else 50.0)
        curve.append(EpisodeStats(list(range(E)), rets, np.where(s, 200, 10), s,
                                  Counter({"fell": int((~s).sum())}) if (~s).any() else Counter(),
                                  MULT[j] * 0.05))
    gait = GaitAnalysis(None, np.zeros((2, 2)), np.array([rho + 0j]), np.array([False]),
                        np.array([rho + 0j]), rho, None)
    return PolicyEvaluation(name, kind, None if kind == "baseline" else 100, MULT, curve, gait)


def _result(learned_runs):
    base = {"good": _ev("good", [[1, 1, 1, 1], [1, 1, 1, 0], [0, 0, 0, 0]], 100.0, 0.1),
            "tracker": _ev("tracker", [[1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0]], 160.0, 0.0)}
    res = R.EnvResult(ENV, MULT, base, {"ppo_curriculum": learned_runs},
                      {"ppo_curriculum": ("ppo", "curriculum")})
    return res, R.env_entry(res)


def _learned(survived_per_seed, ret0=156.0, rhos=(0.5, 0.6)):
    return [R.LearnedRun(s, _ev("ppo_curriculum", surv, ret0, rho, "ppo"), f"m{s}", 1.0)
            for s, (surv, rho) in enumerate(zip(survived_per_seed, rhos))]


def test_best_baselines_and_a_learned_policy_that_meets_every_target():
    full = [[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0]]
    res, entry = _result(_learned([full, full]))
    c = entry["comparison"]
    # AUC per episode (trapezoids over 0, 1, 2, divided by 2): good = (1 + 0.75·... by hand
    good_auc = np.mean([(1 + 1) / 2 * 1 + (1 + 0) / 2 * 1 for _ in range(3)] + [(1 + 0) / 2 + 0]) / 2
    assert entry["policies"]["good"]["summary"]["auc_survival"]["mean"] == pytest.approx(good_auc)
    assert c["best_baseline"] == "good" and c["best_baseline_rough"] == "good"
    assert c["best_baseline_return"] == "tracker"
    e = c["learned"]["ppo_curriculum"]
    learned_auc = np.mean([1.0, 1.0, 0.75, 0.75])
    assert e["auc_difference"]["mean"] == pytest.approx(learned_auc - good_auc)
    assert e["auc_difference"]["ci"][0] > 0  # every episode at least as good, two better
    assert e["rough_survival_difference"]["mean"] == pytest.approx(0.25)
    assert e["nominal_return_ratio"] == pytest.approx(156.0 / 160.0)
    assert e["max_spectral_radius"] == pytest.approx(0.6)
    assert e["target"] == {"auc": True, "rough": True, "stable": True, "return": True,
                           "all": True}
    p = entry["policies"]["ppo_curriculum"]
    assert p["seeds"] == [0, 1] and p["n_episodes"] == E and len(p["runs"]) == 2
    assert p["summary"]["spectral_radius"]["mean"] == pytest.approx(0.55)
    json.dumps(entry, allow_nan=False)  # strict JSON


def test_targets_fail_one_by_one():
    weak = [[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 0, 0]]
    _, entry = _result(_learned([weak, weak], ret0=140.0, rhos=(0.5, 1.02)))
    t = entry["comparison"]["learned"]["ppo_curriculum"]["target"]
    assert t == {"auc": False, "rough": False, "stable": False, "return": False, "all": False}


def test_one_seed_leaves_the_auc_target_undecided():
    full = [[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 1]]
    _, entry = _result(_learned([full], rhos=(0.5,)))
    e = entry["comparison"]["learned"]["ppo_curriculum"]
    assert e["auc_difference"]["ci"] is None
    assert e["target"]["auc"] is None and e["target"]["all"] is None
    assert entry["policies"]["ppo_curriculum"]["summary"]["survival_rough"]["ci"] is None
    assert entry["policies"]["good"]["summary"]["survival_rough"]["ci"] is not None


def test_text_table_and_formatting():
    full = [[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0]]
    _, entry = _result(_learned([full, full]))
    text = R.text_table(ENV, entry)
    assert "ppo_curriculum" in text and "2 × 4" in text and "— × 4" in text
    assert R.fmt_summary({"mean": 0.5, "ci": [0.25, 0.75]}, 100, ".0f") == "50 [25, 75]"
    assert R.fmt_summary({"mean": 0.5, "ci": None}, 100, ".0f") == "50"
    assert R.fmt_summary(None) == "—"
    assert any("met" in line for line in R.verdict_lines(entry))
