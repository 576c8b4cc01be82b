"""Aggregate evaluations over seeds and episodes, compare learned with analytic, write reports.

``report.json`` (schema 2; stable, other tools read it)::

    {"schema": 2, "created": ISO-8601, "command": str, "wall_seconds": float,
     "seeds": [int, ...],            # training seeds
     "eval_seed": int,               # evaluation episode i resets with eval_seed + i
     "eval_episodes": int,           # episodes per level (the same for every policy)
     "multiples": [float, ...],      # disturbance levels as multiples of the rough level
     "algos": [str, ...], "train_conditions": [str, ...],
     "skipped": {ENV_ID: why}, "failed": {ENV_ID: why},
     "envs": {ENV_ID: {
       "disturbance": {"keyword": str, "unit": str, "rough": float, "levels": [float, ...]},
       "policies": {NAME: {
         "kind": "baseline" | "learned", "algo": null | "ppo" | "sac",
         "condition": null | "nominal" | "disturbed" | "disturbed<m>x" | "curriculum",
         "seeds": [int, ...],        # [] for a baseline (deterministic, no training seed)
         "n_episodes": int,
         "runs": [{                  # one per training seed; one (seed null) for a baseline
           "seed": int | null, "model": str | null, "timesteps": int | null,
           "train_seconds": float | null,
           "mean_return": float, "std_return": float, "survival_rate": float,
           "mean_strides": float,                       # nominal (level 0)
           "mean_return_rough": float, "survival_rate_rough": float,
           "mean_strides_rough": float,                 # rough (level 1x)
           "failures": {multiple: {failure: count}},
           "fixed_point": {"state": [..], "action": [..], "converged": bool},
           "multipliers": [[re, im], ..], "spectral_radius": float | null,
           "convergence_strides": int | null}, ...],
         "summary": {KEY: SUMMARY, ...},
         "robustness": {"survival": [SUMMARY per level], "strides": [SUMMARY per level]}}},
       "comparison": {
         "best_baseline": NAME | null,          # largest mean survival AUC
         "best_baseline_rough": NAME | null,    # largest mean rough survival
         "best_baseline_return": NAME | null,   # largest mean nominal return
         "best_learned": NAME | null,           # largest mean survival AUC
         "learned": {NAME: {
           "auc_difference": SUMMARY,             # paired, vs best_baseline
           "rough_survival_difference": SUMMARY,  # paired, vs best_baseline_rough
           "nominal_return_ratio": float | null,  # mean return / best_baseline_return's
           "max_spectral_radius": float | null,   # over the seeds
           "target": {"auc": bool | null, "rough": bool, "stable": bool, "return": bool,
                      "all": bool | null}}}}}}}

``SUMMARY`` = ``{"mean": float | null, "ci": [lo, hi] | null, "n_seeds": int,
"n_episodes": int}`` (:mod:`slip_envs.agents.stats`): the mean over seeds and episodes and
its 95 % stratified-bootstrap interval. ``n_seeds`` is 0 for a baseline (its interval is
over episodes); a learned policy trained on one seed has ``ci`` null. Summary keys:
``survival_nominal``, ``survival_rough``, ``return_nominal``, ``return_rough``,
``strides_nominal``, ``strides_rough``, ``auc_survival`` (survival integrated over the
levels, divided by their range: mean survival from 0 to 2x rough, per episode), and
``spectral_radius`` (one value per seed; ``n_episodes`` 1; null where no fixed point was
found on some seed). Targets (issue 11): ``auc`` — the paired AUC difference's interval
is above 0 (null without an interval); ``rough`` — mean rough survival at least the best
baseline's; ``stable`` — ρ < 1 on every seed; ``return`` — mean nominal return at least
``RETURN_FRACTION`` of the best baseline's.

Per env, ``<Env>_robustness.json`` holds the curves alone: ``{"env_id", "disturbance",
"multiples", "levels", "policies": {NAME: {"survival": [SUMMARY], "strides": [SUMMARY],
"auc_survival": SUMMARY, "n_seeds", "n_episodes"}}}``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from slip_envs.agents.disturbance import disturbance, levels
from slip_envs.agents.evaluate import PolicyEvaluation
from slip_envs.agents.stats import Summary, paired_difference, summarize, survival_auc

#: the learned policy's nominal return must reach this fraction of the best baseline's
RETURN_FRACTION = 0.95
#: magnitude printed as 0 in the tables [unit of the number]
DISPLAY_ZERO = 1e-9


@dataclass
class LearnedRun:
    """One training seed of a learned policy and its evaluation."""

    seed: int
    evaluation: PolicyEvaluation
    model: str
    train_seconds: float | None = None


@dataclass
class EnvResult:
    """Everything the trainer knows about one env."""

    env_id: str
    multiples: tuple[float, ...]
    baselines: dict[str, PolicyEvaluation] = field(default_factory=dict)
    learned: dict[str, list[LearnedRun]] = field(default_factory=dict)
    learned_info: dict[str, tuple[str, str]] = field(default_factory=dict)  # name -> (algo, cond)
    figures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# --- aggregation --------------------------------------------------------------------------------
def _tables(evs: list[PolicyEvaluation], what: str) -> np.ndarray:
    """(S seeds × L levels × E episodes) of one outcome."""
    return np.stack([ev.table(what) for ev in evs])


def policy_entry(kind: str, evs: list[PolicyEvaluation], seeds: list[int | None],
                 models: list[str | None], train_seconds: list[float | None],
                 algo: str | None, condition: str | None) -> dict[str, Any]:
    """One policy's ``report.json`` entry (module docstring)."""
    learned = kind == "learned"
    mult = evs[0].multiples
    i0, i1 = mult.index(0.0), mult.index(1.0)
    surv = _tables(evs, "survived")
    rets = _tables(evs, "returns")
    strides = _tables(evs, "strides")
    auc = survival_auc(np.moveaxis(surv, 1, 2), mult)  # (S, E)

    def summ(table: np.ndarray) -> dict[str, Any]:
        return summarize(table, per_seed=learned).to_json()

    rhos = [ev.spectral_radius for ev in evs]
    if all(math.isfinite(r) for r in rhos):
        rho = summarize(np.array(rhos).reshape(-1, 1), per_seed=learned).to_json()
        rho["max"] = float(max(rhos))
        if not learned:
            rho["ci"] = None  # one deterministic number, no interval
    else:
        rho = {"mean": None, "ci": None, "n_seeds": len(rhos) if learned else 0,
               "n_episodes": 1, "max": None}
    summary = {
        "survival_nominal": summ(surv[:, i0]), "survival_rough": summ(surv[:, i1]),
        "return_nominal": summ(rets[:, i0]), "return_rough": summ(rets[:, i1]),
        "strides_nominal": summ(strides[:, i0]), "strides_rough": summ(strides[:, i1]),
        "auc_survival": summ(auc), "spectral_radius": rho,
    }
    runs = []
    for ev, s, m, t in zip(evs, seeds, models, train_seconds):
        runs.append({"seed": s, "model": m, "train_seconds": t, **ev.to_report()})
    return {"kind": kind, "algo": algo, "condition": condition,
            "seeds": [int(s) for s in seeds if s is not None], "n_episodes": int(surv.shape[2]),
            "runs": runs, "summary": summary,
            "robustness": {"survival": [summ(surv[:, j]) for j in range(len(mult))],
                           "strides": [summ(strides[:, j]) for j in range(len(mult))]}}


def _best(policies: dict[str, dict[str, Any]], key: str, kind: str) -> str | None:
    cands = [(p["summary"][key]["mean"], n) for n, p in policies.items()
             if p["kind"] == kind and p["summary"][key]["mean"] is not None]
    return max(cands)[1] if cands else None


def comparison(res: EnvResult, policies: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Best baselines, paired differences and the targets of every learned policy."""
    mult = res.multiples
    i1 = mult.index(1.0)
    best_auc = _best(policies, "auc_survival", "baseline")
    best_rough = _best(policies, "survival_rough", "baseline")
    best_ret = _best(policies, "return_nominal", "baseline")
    out: dict[str, Any] = {"best_baseline": best_auc, "best_baseline_rough": best_rough,
                           "best_baseline_return": best_ret,
                           "best_learned": _best(policies, "auc_survival", "learned"),
                           "learned": {}}
    for name, runs in res.learned.items():
        evs = [r.evaluation for r in runs]
        surv = _tables(evs, "survived")
        entry: dict[str, Any] = {}
        if best_auc is not None:
            b = res.baselines[best_auc].table("survived")  # (L, E)
            entry["auc_difference"] = paired_difference(
                survival_auc(np.moveaxis(surv, 1, 2), mult), survival_auc(b.T, mult)).to_json()
        else:
            entry["auc_difference"] = None
        if best_rough is not None:
            b = res.baselines[best_rough].table("survived")[i1]
            entry["rough_survival_difference"] = paired_difference(surv[:, i1], b).to_json()
        else:
            entry["rough_survival_difference"] = None
        p = policies[name]["summary"]
        ref_ret = policies[best_ret]["summary"]["return_nominal"]["mean"] if best_ret else None
        ratio = (p["return_nominal"]["mean"] / ref_ret
                 if ref_ret not in (None, 0.0) else None)
        rho_max = p["spectral_radius"]["max"]
        auc_ci = entry["auc_difference"]["ci"] if entry["auc_difference"] else None
        t_auc = None if auc_ci is None else bool(auc_ci[0] > 0.0)
        ref_rough = (policies[best_rough]["summary"]["survival_rough"]["mean"]
                     if best_rough else 0.0)
        t_rough = bool(p["survival_rough"]["mean"] >= ref_rough)
        t_stable = bool(rho_max is not None and rho_max < 1.0)
        t_ret = bool(ratio is not None and ratio >= RETURN_FRACTION) if best_ret else True
        t_all = None if t_auc is None else bool(t_auc and t_rough and t_stable and t_ret)
        entry.update(nominal_return_ratio=ratio, max_spectral_radius=rho_max,
                     target={"auc": t_auc, "rough": t_rough, "stable": t_stable,
                             "return": t_ret, "all": t_all})
        out["learned"][name] = entry
    return out


def env_entry(res: EnvResult) -> dict[str, Any]:
    """The ``envs[ENV_ID]`` entry of report.json."""
    d = disturbance(res.env_id)
    policies: dict[str, dict[str, Any]] = {}
    for name, ev in res.baselines.items():
        policies[name] = policy_entry("baseline", [ev], [None], [None], [None], None, None)
    for name, runs in res.learned.items():
        algo, cond = res.learned_info[name]
        policies[name] = policy_entry("learned", [r.evaluation for r in runs],
                                      [r.seed for r in runs], [r.model for r in runs],
                                      [r.train_seconds for r in runs], algo, cond)
    return {"disturbance": {"keyword": d.keyword, "unit": d.unit, "rough": d.rough,
                            "levels": levels(res.env_id, res.multiples).tolist()},
            "policies": policies, "comparison": comparison(res, policies)}


def robustness_json(env_id: str, entry: dict[str, Any], multiples: tuple[float, ...]
                    ) -> dict[str, Any]:
    """The content of ``<Env>_robustness.json`` (module docstring)."""
    return {"env_id": env_id, "disturbance": entry["disturbance"], "multiples": list(multiples),
            "levels": entry["disturbance"]["levels"],
            "policies": {n: {"survival": p["robustness"]["survival"],
                             "strides": p["robustness"]["strides"],
                             "auc_survival": p["summary"]["auc_survival"],
                             "n_seeds": len(p["seeds"]), "n_episodes": p["n_episodes"]}
                         for n, p in entry["policies"].items()}}


# --- text -----------------------------------------------------------------------------------------
def fmt_summary(s: dict[str, Any] | None, scale: float = 1.0, spec: str = ".2f",
                unit: str = "") -> str:
    """``mean [lo, hi]`` (or the mean alone without an interval; — without a mean)."""
    if s is None or s.get("mean") is None:
        return "—"
    m = format(s["mean"] * scale, spec) + unit
    if s.get("ci") is None:
        return m
    lo, hi = (format(v * scale, spec) for v in s["ci"])
    return f"{m} [{lo}, {hi}]"


def _tiny0(v: float) -> float:
    """0 for round-off-size numbers in the printed table (the JSON keeps them)."""
    return 0.0 if abs(v) < DISPLAY_ZERO else float(v)


TABLE_HEADER = ("policy", "seeds × episodes", "surv. nominal %", "surv. rough %",
                "AUC surv. 0–2× %", "return nominal", "return rough", "strides rough",
                "ρ (max over seeds)", "conv. strides", "fixed point (first seed)")


def table_rows(entry: dict[str, Any]) -> list[tuple[str, ...]]:
    rows = []
    for name, p in entry["policies"].items():
        s = p["summary"]
        run0 = p["runs"][0]
        fp = run0["fixed_point"]
        fp_txt = ("(" + ", ".join(f"{_tiny0(v):.4g}" for v in fp["state"]) + ") u=("
                  + ", ".join(f"{_tiny0(v):.4g}" for v in fp["action"]) + ")"
                  if fp["converged"] else "not found")
        n = (f"{len(p['seeds'])} × {p['n_episodes']}" if p["kind"] == "learned"
             else f"— × {p['n_episodes']}")
        rho = s["spectral_radius"]
        rho_txt = fmt_summary(rho, spec=".3f")
        if p["kind"] == "learned" and rho.get("max") is not None and len(p["seeds"]) > 1:
            rho_txt += f" ({rho['max']:.3f})"
        conv = [r["convergence_strides"] for r in p["runs"]]
        conv_txt = "/".join("—" if c is None else str(c) for c in conv)
        rows.append((name, n, fmt_summary(s["survival_nominal"], 100, ".0f"),
                     fmt_summary(s["survival_rough"], 100, ".0f"),
                     fmt_summary(s["auc_survival"], 100, ".0f"),
                     fmt_summary(s["return_nominal"], spec=".1f"),
                     fmt_summary(s["return_rough"], spec=".1f"),
                     fmt_summary(s["strides_rough"], spec=".1f"), rho_txt, conv_txt, fp_txt))
    return rows


def text_table(env_id: str, entry: dict[str, Any]) -> str:
    rows = [TABLE_HEADER, *table_rows(entry)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(TABLE_HEADER))]
    lines = [f"== {env_id} =="]
    for j, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def verdict_lines(entry: dict[str, Any]) -> list[str]:
    """The learned-vs-analytic verdict of one env, in words."""
    c = entry["comparison"]
    out = []
    if c["best_baseline"] is not None:
        out.append(f"Best analytic baseline by survival AUC: **{c['best_baseline']}**; at the "
                   f"rough level: **{c['best_baseline_rough']}**; by nominal return: "
                   f"**{c['best_baseline_return']}**.")
    for name, e in c["learned"].items():
        t = e["target"]
        ratio = e["nominal_return_ratio"]
        out.append(
            f"- **{name}** vs {c['best_baseline']}: AUC difference "
            f"{fmt_summary(e['auc_difference'], 100, '+.1f', ' pts')}; rough-survival "
            f"difference vs {c['best_baseline_rough']} "
            f"{fmt_summary(e['rough_survival_difference'], 100, '+.0f', ' pts')}; nominal "
            f"return {'—' if ratio is None else f'{100 * ratio:.1f} %'} of "
            f"{c['best_baseline_return']}'s; max ρ {e['max_spectral_radius'] if e['max_spectral_radius'] is None else round(e['max_spectral_radius'], 3)}. "
            f"Targets: AUC {_yn(t['auc'])}, rough {_yn(t['rough'])}, stable {_yn(t['stable'])}, "
            f"return {_yn(t['return'])} → **{'met' if t['all'] else 'not met' if t['all'] is False else 'undecided (one seed: no interval)'}**.")
    return out


def _yn(v: bool | None) -> str:
    return "—" if v is None else ("yes" if v else "no")


def write_report(out: Path, meta: dict[str, Any], results: dict[str, EnvResult],
                 entries: dict[str, dict[str, Any]], skipped: dict[str, str],
                 failed: dict[str, str]) -> dict[str, Any]:
    """Write report.json, report.md and every ``<Env>_robustness.json``; return the JSON."""
    report = {"schema": 2,
              "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              **meta, "skipped": skipped, "failed": failed, "envs": entries}
    (out / "report.json").write_text(json.dumps(report, indent=2, allow_nan=False))
    for env_id, entry in entries.items():
        slug = env_id.split("/")[-1]
        (out / f"{slug}_robustness.json").write_text(json.dumps(
            robustness_json(env_id, entry, results[env_id].multiples), indent=2,
            allow_nan=False))
    n_seeds = len(meta["seeds"])
    md = ["# slip-envs: learned vs analytic control", "",
          f"Created {report['created']} by `{meta['command']}`; total wall time "
          f"{meta['wall_seconds']:.0f} s. Learned policies: {', '.join(meta['algos'])} trained "
          f"under {', '.join(meta['train_conditions'])} on {n_seeds} seed(s) "
          f"({', '.join(map(str, meta['seeds']))}); every policy ran the same "
          f"{meta['eval_episodes']} evaluation episodes (reset seeds {meta['eval_seed']} … "
          f"{meta['eval_seed'] + meta['eval_episodes'] - 1}) at each of "
          f"{len(meta['multiples'])} disturbance levels "
          f"({', '.join(f'{m:g}' for m in meta['multiples'])} × the rough level).", "",
          "Numbers are mean [95 % interval]: a learned policy's mean is over its seeds × "
          "episodes, its interval a stratified bootstrap over seeds, then episodes within "
          "each seed (no interval with one seed); a baseline is deterministic, its interval "
          "is over episodes. Columns: surv. = share of episodes reaching the 200-stride time "
          "limit, nominal (level 0) and rough (1×); AUC = survival integrated over the levels "
          "0–2× and divided by that range; return = sum of per-stride rewards; strides rough = "
          "strides survived on the rough level; ρ = largest modulus of the nontrivial "
          "closed-loop Floquet multipliers at the nominal closed-loop fixed point (SLIP's "
          "trivial multiplier 1 of the conserved energy left out; ρ < 1 is a stable gait); "
          "conv. strides = strides from the first episode's reset state until every "
          "coordinate is within 1 % of the fixed point, per seed.", ""]
    for env_id, entry in entries.items():
        res = results[env_id]
        d = entry["disturbance"]
        slug = env_id.split("/")[-1]
        md += [f"## {env_id}", "",
               f"Disturbance: `{d['keyword']}`, rough level {d['rough']:g} {d['unit']}; "
               f"levels {', '.join(f'{v:g}' for v in d['levels'])} {d['unit']}.", ""]
        md += [f"![{slug} robustness]({slug}_robustness.png)", ""] if (
            f"{slug}_robustness.png" in res.figures) else []
        md += res.notes + ([""] if res.notes else [])
        md += ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
        md += ["| " + " | ".join(row) + " |" for row in table_rows(entry)]
        md += [""] + verdict_lines(entry) + [""]
        for name, p in entry["policies"].items():
            for r in p["runs"]:
                fails = r["failures"].get("1.0") or {}
                tag = f"{name}" + (f" seed {r['seed']}" if r["seed"] is not None else "")
                extra = (f"; trained {r['timesteps']} strides in {r['train_seconds']:.0f} s, "
                         f"model `{r['model']}`" if r["seed"] is not None
                         and r["train_seconds"] is not None else "")
                md.append(f"- {tag}: nominal return {r['mean_return']:.1f} ± "
                          f"{r['std_return']:.1f}, survival {100 * r['survival_rate']:.0f} % / "
                          f"rough {100 * r['survival_rate_rough']:.0f} %, failures on rough: "
                          f"{', '.join(f'{k}: {v}' for k, v in fails.items()) or 'none'}; "
                          f"ρ {r['spectral_radius'] if r['spectral_radius'] is None else round(r['spectral_radius'], 4)}{extra}.")
        md += [""] + [f"![{f}]({f})" for f in res.figures if not f.endswith("_robustness.png")]
        md += [""]
    for env_id, why in skipped.items():
        md += [f"## {env_id}", "", f"Skipped: {why}", ""]
    for env_id, why in failed.items():
        md += [f"## {env_id}", "", f"FAILED: {why}", ""]
    (out / "report.md").write_text("\n".join(md))
    return report
