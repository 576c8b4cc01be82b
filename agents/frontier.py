"""The raised-target frontier: how much nominal return the analytic designs pay for robustness.

SLIP's and SLIPPER's robust baselines (``lqr_raised``, ``deadbeat_raised``) aim at the
target apex raised by the rough level's roughness r. Raising the apex buys flight
clearance against a higher stance ground and costs reward, which wants the target height.
This module traces that trade for the whole family: the same designs aimed at the apex
raised by ``h`` for a range of ``h`` from 0 (the nominal baselines themselves) past r, each
evaluated on the same paired episodes as ``train.py`` (``eval_seed`` + i, every level of
the robustness curve). Each design gives one point:

* its nominal return (the flat-ground episodes, level 0) as a percentage of the best
  nominal return of the env's named baselines on the same episodes;
* its survival AUC over 0–2× rough (:func:`slip_envs.agents.stats.survival_auc`),
  with a 95 % bootstrap interval over episodes.

Saved learned models (``--model``, as for ``train.py evaluate``) are evaluated on the same
episodes and placed on the same axes, one point per seed. Two readings follow:

* the *target box* of issue 11 (nominal return ≥ 95 % of the best baseline's, AUC above the
  best baseline's): whether any design of the family, or any learned policy, lies in it;
* the *matched-return* comparison: the family's AUC interpolated at a learned policy's
  nominal return (the family's curve is piecewise linear between the sampled raises), and
  the learned policy's AUC minus it: positive when the policy survives more than the
  analytic design that pays the same in nominal return.

Run::

    python -m slip_envs.agents.frontier --env SLIP-v0 \\
        --model runs/full/SLIP-v0/ppo/curriculum runs/full/SLIP-v0/sac/curriculum \\
        --out docs/figures/full

It writes ``<Env>_frontier.json`` and ``<Env>_frontier.png`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import slip_envs
from slip_envs.agents.disturbance import ROUGH_MULTIPLES, SLIP_ID, SLIPPER_ID, disturbance
from slip_envs.agents.evaluate import robustness_curve
from slip_envs.agents.policy import Policy
from slip_envs.agents.stats import summarize, survival_auc

#: raises of the family, as multiples of the rough level [dimensionless]: 0 (the nominal
#: baselines), finely up to the rough level (the named robust baselines), and past it
RAISE_MULTIPLES: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5)
#: the return share of the target box (issue 11: within 5 % of the best baseline's)
RETURN_SHARE = 0.95


def _slip_family(env: gym.Env, raise_by: float) -> dict[str, Policy]:
    from slip_envs.agents.baselines import slip_raised

    return slip_raised(env, raise_by)


def _slipper_family(env: gym.Env, raise_by: float) -> dict[str, Policy]:
    from slip_envs.agents.slipper_baselines import raised

    return raised(env, raise_by)


#: env id -> (env, raise [m]) -> the family's designs at that raise, by name
FAMILIES: dict[str, Callable[[gym.Env, float], dict[str, Policy]]] = {
    SLIP_ID: _slip_family,
    SLIPPER_ID: _slipper_family,
}


@dataclass
class Point:
    """One policy on the frontier's axes."""

    name: str
    raise_by: float | None  #: [m]; None for a learned policy
    seed: int | None
    ret: np.ndarray  #: nominal return per episode
    auc: np.ndarray  #: survival AUC per episode [0, 1]

    def to_json(self, ref: float) -> dict[str, Any]:
        s = summarize(self.auc, per_seed=False)
        return {"name": self.name, "raise": self.raise_by, "seed": self.seed,
                "return_nominal": float(self.ret.mean()),
                "return_share": float(self.ret.mean() / ref),
                "auc": s.to_json()}


def evaluate_point(policy: Policy, env_id: str, n_episodes: int, eval_seed: int, name: str,
                   raise_by: float | None = None, seed: int | None = None) -> Point:
    """The policy's nominal return and survival AUC per episode on the paired episodes."""
    seeds = list(range(eval_seed, eval_seed + n_episodes))
    curve = robustness_curve(policy, env_id, seeds, ROUGH_MULTIPLES)
    survived = np.stack([c.survived.astype(np.float64) for c in curve], axis=-1)
    return Point(name, raise_by, seed, np.asarray(curve[0].returns, dtype=np.float64),
                 survival_auc(survived, ROUGH_MULTIPLES))


def interpolate_family(points: list[Point], share: float, ref: float) -> float | None:
    """The family's AUC at nominal return ``share`` × ``ref`` (piecewise linear in the
    sampled (return, AUC) pairs, sorted by return); None outside their range."""
    r = np.array([p.ret.mean() / ref for p in points])
    a = np.array([p.auc.mean() for p in points])
    order = np.argsort(r)
    r, a = r[order], a[order]
    if not r[0] <= share <= r[-1]:
        return None
    return float(np.interp(share, r, a))


def frontier(env_id: str, learned: dict[str, list[tuple[int, Policy]]] | None = None, *,
             raise_multiples: tuple[float, ...] = RAISE_MULTIPLES, n_episodes: int = 30,
             eval_seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Evaluate the raised family of ``env_id`` at every raise, the env's named baselines
    and the ``learned`` policies ({name: [(seed, policy)]}) on the same episodes; the
    frontier's JSON (module docstring)."""
    from slip_envs.agents.baselines import baselines_for

    if env_id not in FAMILIES:
        raise ValueError(f"no raised family for env id {env_id!r}; known: {sorted(FAMILIES)}")
    d = disturbance(env_id)
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if progress:
            print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", flush=True)

    env = gym.make(env_id)
    try:
        named = {n: evaluate_point(p, env_id, n_episodes, eval_seed, n)
                 for n, p in baselines_for(env_id, env).items()}
        say(f"{len(named)} named baselines")
        family: dict[str, list[Point]] = {}
        for k, m in enumerate(raise_multiples):
            h = float(m) * d.rough
            for n, p in FAMILIES[env_id](env, h).items():
                family.setdefault(n, []).append(evaluate_point(p, env_id, n_episodes,
                                                               eval_seed, n, raise_by=h))
            say(f"raise {k + 1}/{len(raise_multiples)}: {h:g} {d.unit}")
    finally:
        env.close()
    ref_name = max(named, key=lambda n: named[n].ret.mean())
    ref = float(named[ref_name].ret.mean())
    best_name = max(named, key=lambda n: named[n].auc.mean())
    best_auc = float(named[best_name].auc.mean())
    out_learned: dict[str, Any] = {}
    for name, runs in (learned or {}).items():
        pts = [evaluate_point(p, env_id, n_episodes, eval_seed, name, seed=s) for s, p in runs]
        say(f"learned {name}: {len(pts)} seed(s)")
        rows = []
        for pt in pts:
            row = pt.to_json(ref)
            row["family_auc_at_return"] = {n: interpolate_family(f, row["return_share"], ref)
                                           for n, f in family.items()}
            rows.append(row)
        table = np.stack([pt.auc for pt in pts])
        out_learned[name] = {"seeds": rows, "auc": summarize(table).to_json(),
                             "return_share": float(np.mean([r["return_share"] for r in rows]))}
    in_box = {n: [p.raise_by for p in f
                  if p.ret.mean() >= RETURN_SHARE * ref and p.auc.mean() > best_auc]
              for n, f in family.items()}
    best_in_share = {}
    for n, f in family.items():
        ok = [p for p in f if p.ret.mean() >= RETURN_SHARE * ref]
        top = max(ok, key=lambda p: p.auc.mean()) if ok else None
        best_in_share[n] = (None if top is None else
                            {"raise": top.raise_by, "auc": float(top.auc.mean())})
    return {
        "env_id": env_id, "n_episodes": n_episodes, "eval_seed": eval_seed,
        "multiples": list(ROUGH_MULTIPLES),
        "disturbance": {"keyword": d.keyword, "rough": d.rough, "unit": d.unit},
        "raises": [float(m) * d.rough for m in raise_multiples],
        "reference_return": {"policy": ref_name, "return_nominal": ref},
        "best_baseline": {"policy": best_name, "auc": best_auc},
        "return_share_target": RETURN_SHARE,
        "named": {n: p.to_json(ref) for n, p in named.items()},
        "family": {n: [p.to_json(ref) for p in f] for n, f in family.items()},
        "family_in_target_box": in_box,
        "family_best_auc_within_return_share": best_in_share,
        "learned": out_learned,
        "wall_seconds": time.perf_counter() - t0,
    }


def plot_frontier(res: dict[str, Any], path: Path) -> None:
    """AUC against nominal return share: the family's lines (raise labels in cm; raise 0
    is the nominal baseline), the learned seeds, and the target box shaded."""
    from slip_envs.agents.figures import _legend_outside, _plt, _slug, _style

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.8, 4.8))
    box_x = 100.0 * res["return_share_target"]
    box_y = 100.0 * res["best_baseline"]["auc"]
    ax.fill_between([box_x, 110.0], box_y, 105.0, color="tab:green", alpha=0.12, lw=0,
                    label=f"target: return ≥ {box_x:.0f} %, AUC > {box_y:.0f} % "
                          f"({res['best_baseline']['policy']})")
    i = 0
    for name, pts in res["family"].items():
        st = _style(i)
        i += 1
        x = [100.0 * p["return_share"] for p in pts]
        y = [100.0 * p["auc"]["mean"] for p in pts]
        ax.plot(x, y, color=st["color"], marker=st["marker"], ls="-", lw=1.2, ms=4,
                label=f"{name} family (raise 0 … {100 * max(res['raises']):g} cm)")
        for p, xi, yi in zip(pts, x, y):
            ax.annotate(f"{100 * p['raise']:g}", (xi, yi), textcoords="offset points",
                        xytext=(4, 3), fontsize=6, color=st["color"])
    for name, lr in res["learned"].items():
        st = _style(i)
        i += 1
        x = [100.0 * r["return_share"] for r in lr["seeds"]]
        y = [100.0 * r["auc"]["mean"] for r in lr["seeds"]]
        ax.scatter(x, y, color=st["color"], marker="*", s=70, zorder=5,
                   label=f"{name} (one star per seed)")
    ax.set_xlabel(f"nominal return [% of {res['reference_return']['policy']}'s "
                  f"{res['reference_return']['return_nominal']:.1f}]")
    ax.set_ylabel("survival AUC over 0–2× rough [% of episodes]")
    ax.set_xlim(None, 105.0)
    ax.set_ylim(None, 103.0)
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    ax.set_title(f"{_slug(res['env_id'])}: nominal return vs robustness "
                 f"(labels: apex raise [cm]; {res['n_episodes']} paired episodes)", fontsize=9)
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from slip_envs.agents.train import load_saved_or_say

    ap = argparse.ArgumentParser(prog="python -m slip_envs.agents.frontier",
                                 description="the raised-target family's nominal return "
                                             "against its survival AUC, with learned models "
                                             "on the same episodes")
    ap.add_argument("--env", required=True, help=f"one of {sorted(FAMILIES)} (short names "
                                                  "accepted)")
    ap.add_argument("--model", nargs="*", default=[], help="saved models (train.py layout)")
    ap.add_argument("--episodes", type=int, default=30, help="paired episodes per level")
    ap.add_argument("--eval-seed", type=int, default=0, help="seed of the first episode")
    ap.add_argument("--out", default=".", help="output directory")
    args = ap.parse_args(argv)
    env_id = args.env if args.env.startswith("slip_envs/") else f"slip_envs/{args.env}"
    if env_id not in FAMILIES:
        print(f"error: --env {args.env!r}: the raised family exists for "
              f"{sorted(FAMILIES)} only", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print(f"error: --episodes must be >= 1, got {args.episodes}", file=sys.stderr)
        return 2
    learned = load_saved_or_say(args.model, env_id)
    if learned is None:
        return 2
    res = frontier(env_id, learned, n_episodes=args.episodes, eval_seed=args.eval_seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    slug = env_id.split("/", 1)[1]
    (out / f"{slug}_frontier.json").write_text(json.dumps(res, indent=1))
    plot_frontier(res, out / f"{slug}_frontier.png")
    print(f"wrote {out / (slug + '_frontier.json')} and .png in {res['wall_seconds']:.1f} s")
    for n, b in res["family_best_auc_within_return_share"].items():
        print(f"  {n}: best AUC with return >= {100 * RETURN_SHARE:.0f} %: "
              + ("none" if b is None else f"{100 * b['auc']:.1f} % (raise {100 * b['raise']:g} cm)"))
    for n, lr in res["learned"].items():
        print(f"  {n}: AUC {100 * lr['auc']['mean']:.1f} %, return "
              f"{100 * lr['return_share']:.1f} %")
    return 0


if __name__ == "__main__":
    assert slip_envs  # registers the ids
    sys.exit(main())
