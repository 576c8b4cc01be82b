"""The trainer: train PPO on slip-envs, compare it with the analytic baselines, report.

Read top to bottom: arguments, then for every env id: build the env and its baselines,
train PPO (agents/ppo.py, hyperparameters from agents/hyperparams.py), evaluate every
policy (agents/evaluate.py: returns and survival on nominal and rough terrain, the
closed-loop fixed point, its Floquet multipliers, convergence), print a comparison
table, draw the figures and write the report.

    python train.py                          # all envs, default budgets (< 5 min, 2 cores)
    python train.py --env slip_envs/SLIP-v0 --timesteps 50000 --seed 1
    python train.py --demo                   # the small run behind `make demo`
    python train.py evaluate --model runs/<stamp>/SLIP-v0/ppo/best

Outputs in ``--out`` (default ``runs/<timestamp>``): ``report.json``, ``report.md``, and
per env ``<Env>_learning_curve.png``, ``<Env>_return_map.png`` (cobwebs, one panel per
policy), ``<Env>_multipliers.png`` (unit circle), ``<Env>_phase_portrait.png``; PPO
models, checkpoints, monitor and TensorBoard logs under ``<Env>/ppo/``.

``report.json`` schema (stable; other tools read it)::

    {"created": ISO-8601, "seed": int, "envs": {ENV_ID: {"policies": {NAME: {
       "kind": "baseline" | "ppo", "mean_return": float, "std_return": float,
       "survival_rate": float, "survival_rate_rough": float,
       "fixed_point": {"state": [..], "action": [..], "converged": bool},
       "multipliers": [[re, im], ..], "spectral_radius": float,
       "convergence_strides": int | null, "timesteps": int | null}}}}}

``multipliers`` are the nontrivial Floquet multipliers of the closed loop at its fixed
point; for energy-conserving models (SLIP) the trivial multiplier 1 of the energy
direction is left out, and ``spectral_radius`` is the largest modulus among them
(null if no fixed point was found). Envs that cannot be built (not implemented yet)
are reported on stdout and in report.md and left out of ``envs``.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import math
import sys
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

import slip_envs
from slip_envs.analysis._cli import int_arg

#: fraction of each env's default PPO budget used by --demo
DEMO_FRACTION = 0.5
#: evaluation episodes per condition used by --demo
DEMO_EVAL_EPISODES = 10
#: strides drawn in the phase portraits
PHASE_STRIDES = 6
#: half-width of the return-map plots, relative to the fixed point's coordinate
RETURN_MAP_HALF_WIDTH = 0.15
#: samples of each return-map curve
RETURN_MAP_SAMPLES = 121
#: cobweb iterations
COBWEB_STRIDES = 12
#: magnitude printed as 0 in the tables [unit of the number]
DISPLAY_ZERO = 1e-9
#: moving-average window of the training-episode returns [episodes]
CURVE_WINDOW = 25
#: the phase plane (trajectory columns) drawn for each env; default: its first two
PHASE_PLANE: dict[str, tuple[str, str]] = {
    "slip_envs/SLIP-v0": ("y", "vy"),
    "slip_envs/Hopper-v0": ("theta", "theta_dot"),
    "slip_envs/SLIPPER-v0": ("phi", "phi_dot"),
}


# --- arguments -------------------------------------------------------------------------------
@dataclass
class Args:
    env: str = "all"
    """env id to train and evaluate (slip_envs/SLIP-v0, slip_envs/Hopper-v0, slip_envs/SLIPPER-v0) or `all`"""
    timesteps: int | None = None
    """PPO timesteps (strides) per env; default: n_timesteps of agents/hyperparams.py"""
    seed: int = 0
    """seed of training, evaluation episodes (seed + i) and terrain"""
    n_envs: int | None = None
    """parallel env copies for PPO; default: n_envs of agents/hyperparams.py"""
    vec_env: str = "dummy"
    """vectorization: dummy (one process) or subproc (one process per env copy)"""
    eval_episodes: int = 20
    """evaluation episodes per policy and condition (nominal, rough)"""
    out: str | None = None
    """output directory; default runs/<timestamp>"""
    demo: bool = False
    """small run for `make demo`: half the PPO budgets and 10 evaluation episodes"""
    progress_bar: bool = True
    """show SB3's progress bar while training"""


@dataclass
class EvaluateArgs:
    model: str = ""
    """a saved PPO model: a directory with model.zip/best_model.zip, or the zip"""
    env: str | None = None
    """its env id; default: the one recorded in the model's meta.json"""
    seed: int = 0
    """seed of the evaluation episodes (seed + i) and terrain"""
    eval_episodes: int = 20
    """evaluation episodes per policy and condition (nominal, rough)"""
    out: str | None = None
    """output directory; default runs/<timestamp>-evaluate"""


def _field_docs(cls: type) -> dict[str, str]:
    """The docstring line under each dataclass field (CleanRL/tyro style)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if (isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
            docs[a.target.id] = b.value.value.strip()
    return docs


_positive_int = int_arg(1, what="value")
_seed = int_arg(0, 2**31 - 1, what="seed")


def _env_id(allow_all: bool):
    known = list(slip_envs.ENV_IDS)

    def parse(text: str) -> str:
        if allow_all and text == "all":
            return text
        if text in known:
            return text
        short = {k.split("/")[-1]: k for k in known}  # accept "SLIP-v0"
        if text in short:
            return short[text]
        choices = (["all"] if allow_all else []) + known
        raise argparse.ArgumentTypeError(f"unknown env id {text!r}; choose from {choices}")
    return parse


_TYPES = {"timesteps": _positive_int, "n_envs": _positive_int, "eval_episodes": _positive_int,
          "seed": _seed}


def _add_fields(parser: argparse.ArgumentParser, cls: type, allow_all: bool) -> None:
    docs = _field_docs(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        help_ = docs.get(f.name, "")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=help_)
            continue
        kind = _TYPES.get(f.name, str)
        if f.name == "env":
            kind = _env_id(allow_all)
        kw: dict[str, Any] = {"type": kind, "default": f.default, "help": help_}
        if f.name == "vec_env":
            kw["choices"] = ["dummy", "subproc"]
        if f.name == "model":
            kw["required"] = True
        parser.add_argument(flag, **kw)


def parse_args(argv: list[str] | None = None) -> Args | EvaluateArgs:
    parser = argparse.ArgumentParser(
        prog="train.py", description="Train PPO on slip-envs, compare with the analytic "
        "baselines (returns, survival, closed-loop Floquet multipliers), write a report.")
    _add_fields(parser, Args, allow_all=True)
    sub = parser.add_subparsers(dest="command")
    ev = sub.add_parser("evaluate", help="evaluate a saved PPO model against the baselines",
                        description="Evaluate a saved PPO model against its env's baselines.")
    _add_fields(ev, EvaluateArgs, allow_all=False)
    ns = parser.parse_args(argv)
    if ns.command == "evaluate":
        return EvaluateArgs(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(EvaluateArgs)})
    return Args(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(Args)})


# --- per-env work ---------------------------------------------------------------------------
def _slug(env_id: str) -> str:
    return env_id.split("/")[-1]


def _not_implemented(exc: BaseException) -> bool:
    """True when building the env failed because its module does not exist yet."""
    return (isinstance(exc, ModuleNotFoundError) and exc.name is not None
            and exc.name.startswith("slip_envs."))


def evaluate_all(env_id: str, policies: dict[str, Any], kinds: dict[str, str],
                 timesteps: dict[str, int | None], seed: int, episodes: int) -> dict[str, Any]:
    from slip_envs.agents.evaluate import evaluate_policy

    out = {}
    for name, pol in policies.items():
        t0 = time.perf_counter()
        out[name] = evaluate_policy(pol, env_id, n_episodes=episodes, seed=seed, name=name,
                                    kind=kinds[name], timesteps=timesteps[name])
        out[name].seconds = time.perf_counter() - t0
    return out


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _tiny0(v: float) -> float:
    """0 for round-off-size numbers in the printed table (the JSON keeps them)."""
    return 0.0 if abs(v) < DISPLAY_ZERO else float(v)


TABLE_HEADER = ("policy", "kind", "return", "surv.", "surv. rough", "strides rough",
                "ρ (spectral radius)", "conv. strides", "fixed point")


def table_rows(evals: dict[str, Any]) -> list[tuple[str, ...]]:
    rows = []
    for name, ev in evals.items():
        fp = ev.fixed_point
        fp_txt = ("(" + ", ".join(f"{_tiny0(v):.4g}" for v in fp.state) + ") u=("
                  + ", ".join(f"{_tiny0(v):.4g}" for v in fp.action) + ")"
                  if fp is not None and fp.converged else "not found")
        rows.append((name, ev.kind, f"{ev.nominal.mean_return:.1f} ± {ev.nominal.std_return:.1f}",
                     f"{100 * ev.nominal.survival_rate:.0f}%", f"{100 * ev.rough.survival_rate:.0f}%",
                     f"{ev.rough.mean_strides:.1f}", _fmt(ev.spectral_radius),
                     "—" if ev.convergence_strides is None else str(ev.convergence_strides),
                     fp_txt))
    return rows


def print_table(env_id: str, evals: dict[str, Any]) -> str:
    rows = [TABLE_HEADER, *table_rows(evals)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(TABLE_HEADER))]
    lines = [f"== {env_id} =="]
    for j, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    text = "\n".join(lines)
    print(text, flush=True)
    return text


# --- figures -------------------------------------------------------------------------------
def _read_monitor(monitor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps, returns) of the training episodes of every Monitor file, in time order."""
    rows = []
    for f in sorted(monitor_dir.glob("*.monitor.csv")):
        lines = f.read_text().splitlines()[2:]  # skip the JSON comment and the header
        for line in lines:
            r, l, t = line.split(",")[:3]
            rows.append((float(t), float(r), int(l)))
    if not rows:
        return np.zeros(0), np.zeros(0)
    rows.sort()
    arr = np.array(rows)
    return np.cumsum(arr[:, 2]), arr[:, 1]


def plot_learning_curve(env_id: str, ppo_dir: Path, evals: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ts, rets = _read_monitor(ppo_dir / "monitor")
    if ts.size:
        ax.plot(ts, rets, ".", ms=1.5, color="0.75", label="training episodes")
        w = min(CURVE_WINDOW, ts.size)
        ma = np.convolve(rets, np.ones(w) / w, mode="valid")
        ax.plot(ts[w - 1:], ma, "-", color="tab:blue", lw=1.2, label=f"training, mean of {w}")
    npz = ppo_dir / "eval" / "evaluations.npz"
    if npz.is_file():
        d = np.load(npz)
        m, s = d["results"].mean(axis=1), d["results"].std(axis=1)
        ax.errorbar(d["timesteps"], m, yerr=s, fmt="o-", color="tab:red", ms=3, lw=1,
                    capsize=2, label="evaluation (deterministic)")
    for i, (name, ev) in enumerate(evals.items()):
        if ev.kind == "baseline":
            ax.axhline(ev.nominal.mean_return, ls="--", lw=0.8, color=f"C{i + 2}",
                       label=f"{name} (baseline)")
    ax.set_xlabel("timesteps (strides)")
    ax.set_ylabel("episode return")
    ax.set_title(f"{_slug(env_id)}: PPO learning curve")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _panels(n: int, size: float = 3.6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(size * n, size), squeeze=False)
    fig.subplots_adjust(wspace=0.4)
    return fig, list(axes[0])


def plot_multipliers(env_id: str, evals: dict[str, Any], path: Path) -> None:
    from slip_envs.analysis import plots

    fig, axes = _panels(len(evals))
    for ax, (name, ev) in zip(axes, evals.items()):
        lam = ev.all_multipliers
        ok = np.isfinite(lam)
        plots.plot_multipliers(lam[ok], ev.trivial[ok], ax=ax,
                               title=f"{name}: ρ = {_fmt(ev.spectral_radius)}")
    fig.suptitle(f"{_slug(env_id)}: closed-loop Floquet multipliers")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plots.close(fig)


def plot_return_maps(env_id: str, env: Any, evals: dict[str, Any], policies: dict[str, Any],
                     seed: int, path: Path) -> None:
    """One panel per policy. Energy-conserving 2-D maps (SLIP) are exactly 1-D on the
    energy level of the fixed point: P is drawn there and the cobweb is the true
    closed loop. Otherwise P is the slice through x* along coordinate 0 (the others
    held at x*) and the cobweb follows the true iterates of coordinate 0."""
    from slip_envs.agents.evaluate import _energy_index, _on_level, closed_loop_rollout
    from slip_envs.analysis import plots

    model = env.unwrapped.model
    names = list(model.state_names)
    _, info = env.reset(seed=seed)
    x_reset = np.asarray(info.get("state", env.unwrapped.state), dtype=np.float64)
    fig, axes = _panels(len(evals), 4.0)
    subs = set()
    for ax, (name, ev) in zip(axes, evals.items()):
        pol, fp = policies[name], ev.fixed_point
        if fp is None or not fp.converged:
            ax.set_title(f"{name}: no fixed point")
            continue
        xs = fp.state
        reducible = fp.energy is not None and xs.size == 2
        c = 0
        if reducible:
            c = 1 - _energy_index(model, xs)
        x0 = _on_level(model, x_reset, fp.energy) if reducible else x_reset
        half = max(RETURN_MAP_HALF_WIDTH * abs(xs[c]), 3.0 * abs(x0[c] - xs[c]), 1e-3)
        grid = np.linspace(xs[c] - half, xs[c] + half, RETURN_MAP_SAMPLES)

        def point(v: float) -> np.ndarray:
            x = xs.copy()
            x[c] = v
            return _on_level(model, x, fp.energy) if reducible else x

        def P(v: float) -> float:
            x = point(v)
            if not np.isfinite(x).all():
                return math.nan
            s = model.stride(x, np.atleast_1d(pol(x)))
            return math.nan if s.failure is not None else float(s.state[c])

        Px = np.array([P(v) for v in grid])
        if reducible:
            cob_start, cob_map = float(x0[c]), P
            sub = "on the energy level of each fixed point; cobweb: the closed loop"
        else:
            seq = closed_loop_rollout(pol, model, x0, COBWEB_STRIDES)[:, c]
            it = iter(seq[1:])
            cob_start, cob_map = float(seq[0]), (lambda _v: next(it, math.nan))
            sub = (f"P on the slice through x* along {names[c]}; cobweb: true iterates "
                   f"of {names[c]}")
        plots.plot_return_map(grid, Px, cobweb_start=cob_start, cobweb_map=cob_map,
                              n_cobweb=COBWEB_STRIDES, fixed_points=[float(xs[c])],
                              stable=[bool(ev.spectral_radius < 1.0)], ax=ax,
                              xlabel=f"{names[c]}_n", ylabel=f"{names[c]}_(n+1)",
                              title=name)
        subs.add(sub)
    fig.suptitle(f"{_slug(env_id)}: return maps with cobwebs ({'; '.join(sorted(subs))})",
                 fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plots.close(fig)


def _plane(tr: Any, a: str, b: str) -> np.ndarray:
    """Columns a and b of a trajectory; b = "<a>_dot" missing from the columns is the
    numerical time derivative of a, taken within each phase (flight, stance) so that
    the kinks at touchdown and liftoff are not smeared."""
    qa = tr.q[:, tr.names.index(a)]
    if b in tr.names:
        return np.column_stack([qa, tr.q[:, tr.names.index(b)]])
    t = np.asarray(tr.t, dtype=float)
    cut = np.flatnonzero((np.diff(t) <= 0) | (np.diff(np.asarray(tr.phase)) != 0)) + 1
    out = []
    for seg in np.split(np.arange(t.size), cut):
        if seg.size >= 2:
            out.append(np.column_stack([qa[seg], np.gradient(qa[seg], t[seg])]))
    return np.vstack(out) if out else np.zeros((0, 2))


def plot_phase(env_id: str, env: Any, policies: dict[str, Any], seed: int, path: Path) -> None:
    """Continuous trajectories of every closed loop from the same reset state."""
    from slip_envs.analysis import plots

    model = env.unwrapped.model
    _, info = env.reset(seed=seed)
    x = np.asarray(info.get("state", env.unwrapped.state), dtype=np.float64)
    probe = model.stride(x, np.atleast_1d(next(iter(policies.values()))(x)), record=True)
    cols = probe.trajectory.names if probe.trajectory is not None else ()
    a, b = PHASE_PLANE.get(env_id, tuple(cols[:2]))
    if a not in cols or not (b in cols or b == f"{a}_dot"):
        a, b = cols[:2]
    trajs, labels = [], []
    for name, pol in policies.items():
        xi, pts = x.copy(), []
        for _ in range(PHASE_STRIDES):
            s = model.stride(xi, np.atleast_1d(pol(xi)), record=True)
            if s.trajectory is not None:
                pts.append(_plane(s.trajectory, a, b))
            if s.failure is not None:
                break
            xi = s.state
        if pts:
            trajs.append(np.vstack(pts))
            labels.append(name)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    plots.plot_phase_portrait(trajs, ax=ax, xlabel=a, ylabel=b,
                              title=f"{_slug(env_id)}: phase portrait, {PHASE_STRIDES} strides "
                                    f"from the same reset state")
    for line, lab in zip(ax.get_lines(), labels):
        line.set_label(lab)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plots.close(fig)


def make_figures(env_id: str, env: Any, evals: dict[str, Any], policies: dict[str, Any],
                 seed: int, out: Path, ppo_dir: Path | None) -> list[str]:
    slug = _slug(env_id)
    made = []
    jobs = [(f"{slug}_return_map.png", lambda p: plot_return_maps(env_id, env, evals, policies,
                                                                  seed, p)),
            (f"{slug}_multipliers.png", lambda p: plot_multipliers(env_id, evals, p)),
            (f"{slug}_phase_portrait.png", lambda p: plot_phase(env_id, env, policies, seed, p))]
    if ppo_dir is not None:
        jobs.insert(0, (f"{slug}_learning_curve.png",
                        lambda p: plot_learning_curve(env_id, ppo_dir, evals, p)))
    for fname, fn in jobs:
        try:
            fn(out / fname)
            made.append(fname)
        except Exception as exc:  # a figure must not sink the run; say what broke
            print(f"[{env_id}] could not draw {fname}: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
    return made


# --- the report ---------------------------------------------------------------------------------
def write_report(out: Path, seed: int, results: dict[str, dict[str, Any]],
                 skipped: dict[str, str], failed: dict[str, str], seconds: float,
                 command: str) -> None:
    report = {"created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "seed": int(seed),
              "envs": {env_id: {"policies": {n: ev.to_report() for n, ev in r["evals"].items()}}
                       for env_id, r in results.items()}}
    (out / "report.json").write_text(json.dumps(report, indent=2))
    md = [f"# slip-envs: PPO vs analytic baselines", "",
          f"Created {report['created']} by `{command}`, seed {seed}, "
          f"total wall time {seconds:.0f} s.", "",
          "Columns: return = mean ± std of the episode return over the evaluation seeds "
          "(nominal resets, at most 200 strides); surv. = share of episodes reaching the "
          "time limit, nominal and on rough terrain (ground height of every stance "
          "U(±5 cm) for SLIP, U(±3 cm) for SLIPPER, about 60 % of each default gait's "
          "flight clearance; the Hopper has no terrain: pitch-rate kicks of std 0.3 rad/s "
          "every stride); strides rough = mean strides survived on rough terrain; "
          "ρ = largest modulus of the nontrivial closed-loop Floquet multipliers at the "
          "closed-loop fixed point (SLIP's trivial multiplier 1 of the conserved energy is "
          "left out; ρ < 1 is a stable gait); conv. strides = strides from the first "
          "seed's reset state (on the fixed point's energy level) until every coordinate "
          "is within 1 % of the fixed point.", ""]
    for env_id, r in results.items():
        md += [f"## {env_id}", ""]
        if r.get("note"):
            md += [r["note"], ""]
        md += ["| " + " | ".join(TABLE_HEADER) + " |",
               "|" + "---|" * len(TABLE_HEADER)]
        md += ["| " + " | ".join(row) + " |" for row in table_rows(r["evals"])]
        md += [""]
        for name, ev in r["evals"].items():
            fails = ", ".join(f"{k}: {v}" for k, v in sorted(ev.rough.failures.items())) or "none"
            fails_n = ", ".join(f"{k}: {v}" for k, v in sorted(ev.nominal.failures.items())) or "none"
            mult = ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in ev.all_multipliers)
            md.append(f"- **{name}**: strides survived nominal {ev.nominal.mean_strides:.1f}, "
                      f"rough {ev.rough.mean_strides:.1f}; failures nominal: {fails_n}; "
                      f"rough: {fails}; "
                      f"rough-terrain return {ev.rough.mean_return:.1f} ± "
                      f"{ev.rough.std_return:.1f}; all multipliers: {mult} "
                      f"(trivial: {[bool(t) for t in ev.trivial]}); "
                      f"evaluated in {getattr(ev, 'seconds', 0.0):.1f} s.")
        md += [""]
        if r.get("train"):
            md += [r["train"], ""]
        md += [f"![{f}]({f})" for f in r.get("figures", [])] + [""]
    for env_id, why in skipped.items():
        md += [f"## {env_id}", "", f"Skipped: {why}", ""]
    for env_id, why in failed.items():
        md += [f"## {env_id}", "", f"FAILED: {why}", ""]
    (out / "report.md").write_text("\n".join(md))


# --- main ---------------------------------------------------------------------------------------
def _out_dir(arg: str | None, suffix: str = "") -> Path:
    if arg:
        return Path(arg)
    return Path("runs") / (datetime.now().strftime("%Y%m%d-%H%M%S") + suffix)


def _make_out(out: Path) -> bool:
    """Create the output directory; False (with a message on stderr) if that fails."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. --out names an existing file
        print(f"error: cannot create the output directory (--out {out}): {exc}",
              file=sys.stderr)
        return False
    return True


def run_env(env_id: str, args: Args, out: Path) -> dict[str, Any]:
    """Train, evaluate, print and draw one env. Raises if the env cannot be built."""
    import gymnasium as gym

    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.hyperparams import hyperparams
    from slip_envs.agents.ppo import train_ppo

    t0 = time.perf_counter()
    env = gym.make(env_id)  # raises (e.g. ModuleNotFoundError) if not implemented
    baselines = baselines_for(env_id, env)
    note = "" if baselines else "No analytic baselines for this env (yet): PPO only."
    timesteps = args.timesteps
    if timesteps is None:
        timesteps = int(hyperparams[env_id]["n_timesteps"])
        if args.demo:
            timesteps = max(1, int(DEMO_FRACTION * timesteps))
    ppo_dir = out / _slug(env_id) / "ppo"
    print(f"[{env_id}] training PPO for {timesteps} timesteps "
          f"({len(baselines)} baselines: {', '.join(baselines) or 'none'})", flush=True)
    tr = train_ppo(env_id, ppo_dir, timesteps=timesteps, seed=args.seed, n_envs=args.n_envs,
                   vec_env=args.vec_env, progress_bar=args.progress_bar)
    train_txt = (f"PPO: {tr.timesteps} timesteps in {tr.seconds:.1f} s "
                 f"({tr.steps_per_second:.0f} steps/s); evaluated model: "
                 f"{'best by EvalCallback' if tr.used_best else 'final'} "
                 f"(`{(ppo_dir / ('best' if tr.used_best else 'final')).as_posix()}`).")
    print(f"[{env_id}] {train_txt}", flush=True)
    policies = {**baselines, "ppo": tr.policy}
    kinds = {n: ("ppo" if n == "ppo" else "baseline") for n in policies}
    steps = {n: (tr.timesteps if n == "ppo" else None) for n in policies}
    evals = evaluate_all(env_id, policies, kinds, steps, args.seed, args.eval_episodes)
    print_table(env_id, evals)
    figures = make_figures(env_id, env, evals, policies, args.seed, out, ppo_dir)
    env.close()
    dt = time.perf_counter() - t0
    print(f"[{env_id}] done in {dt:.1f} s", flush=True)
    return {"evals": evals, "figures": figures, "note": note,
            "train": train_txt + f" Env total (training, evaluation, figures): {dt:.1f} s."}


def main_train(args: Args) -> int:
    if args.demo and args.eval_episodes == Args.eval_episodes:
        args.eval_episodes = DEMO_EVAL_EPISODES
    out = _out_dir(args.out, "-demo" if args.demo else "")
    if not _make_out(out):
        return 2
    env_ids = list(slip_envs.ENV_IDS) if args.env == "all" else [args.env]
    t0 = time.perf_counter()
    results, skipped, failed = {}, {}, {}
    for env_id in env_ids:
        try:
            results[env_id] = run_env(env_id, args, out)
        except Exception as exc:
            if _not_implemented(exc):
                skipped[env_id] = f"not implemented yet ({type(exc).__name__}: {exc})"
                print(f"[{env_id}] skipped: {skipped[env_id]}", flush=True)
            else:
                failed[env_id] = f"{type(exc).__name__}: {exc}"
                print(f"[{env_id}] FAILED: {failed[env_id]}", file=sys.stderr, flush=True)
                traceback.print_exc()
    seconds = time.perf_counter() - t0
    write_report(out, args.seed, results, skipped, failed, seconds,
                 "python train.py " + " ".join(sys.argv[1:]))
    print(f"wrote {out / 'report.json'} and {out / 'report.md'} in {seconds:.1f} s", flush=True)
    if not results and not failed:
        print("error: no env could be built", file=sys.stderr)
        return 1
    return 1 if failed else 0


def main_evaluate(args: EvaluateArgs) -> int:
    import gymnasium as gym

    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.ppo import load_ppo

    try:
        pol = load_ppo(args.model, env_id=args.env)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: cannot load model {args.model!r}: {exc}", file=sys.stderr)
        return 2
    env_id = args.env or pol.meta.get("env_id")
    if env_id not in slip_envs.ENV_IDS:
        print(f"error: the model's env id {env_id!r} is not a slip_envs id; pass --env",
              file=sys.stderr)
        return 2
    out = _out_dir(args.out, "-evaluate")
    if not _make_out(out):
        return 2
    t0 = time.perf_counter()
    env = gym.make(env_id)
    policies = {**baselines_for(env_id, env), "ppo": pol}
    kinds = {n: ("ppo" if n == "ppo" else "baseline") for n in policies}
    ts = pol.meta.get("timesteps")
    steps = {n: (int(ts) if n == "ppo" and ts is not None else None) for n in policies}
    evals = evaluate_all(env_id, policies, kinds, steps, args.seed, args.eval_episodes)
    print_table(env_id, evals)
    figures = make_figures(env_id, env, evals, policies, args.seed, out, None)
    env.close()
    seconds = time.perf_counter() - t0
    results = {env_id: {"evals": evals, "figures": figures,
                        "note": f"Model: `{args.model}`."}}
    write_report(out, args.seed, results, {}, {}, seconds,
                 "python train.py " + " ".join(sys.argv[1:]))
    print(f"wrote {out / 'report.json'} and {out / 'report.md'} in {seconds:.1f} s", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if isinstance(args, EvaluateArgs):
        return main_evaluate(args)
    return main_train(args)


if __name__ == "__main__":
    sys.exit(main())
