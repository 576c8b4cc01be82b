"""The trainer: learned (PPO, SAC) vs analytic control on slip-envs, over seeds, with CIs.

Read top to bottom: arguments (and presets); the jobs (one training run per env,
algorithm, training condition and seed; one evaluation per policy and seed); then per
env: the analytic baselines, the learned policies, every policy evaluated on the same
episodes at every disturbance level (:mod:`slip_envs.agents.evaluate`), the aggregation
over seeds and episodes with 95 % intervals and the learned-vs-analytic comparison
(:mod:`slip_envs.agents.report`), the printed table, the figures
(:mod:`slip_envs.agents.figures`), the report.

    python train.py                                   # all envs, PPO, one seed (< 5 min)
    python train.py --seeds 0 1 2 --algo ppo sac --train-condition disturbed curriculum
    python train.py --env SLIP-v0 --n-seeds 3 --timesteps 50000
    python train.py --env SLIP-v0 --algo ppo sac --vec-env native --n-envs 64  # batched envs
    python train.py --demo                            # `make demo`: small, one seed
    python train.py --preset full                     # the documented full comparison
    python train.py evaluate --model runs/<stamp>/SLIP-v0/ppo/disturbed   # all its seeds
    python train.py evaluate --model A/seed0 B/seed0 --env slip_envs/SLIP-v0

Outputs in ``--out`` (default ``runs/<timestamp>``): ``report.json`` (schema in
:mod:`slip_envs.agents.report`), ``report.md``, per env ``<Env>_robustness.json`` and
``<Env>_robustness.png`` (survival and strides survived against the disturbance level,
one line per policy, 95 % intervals shaded), ``<Env>_learning_curve.png``,
``<Env>_return_map.png``, ``<Env>_multipliers.png``, ``<Env>_phase_portrait.png``;
the models under ``<Env>/<algo>/<condition>/seed<k>/`` (layout and ``meta.json`` in
:mod:`slip_envs.agents.rl`; load any of them with :func:`slip_envs.agents.load_policy`).

Presets (explicit options win): ``default`` — PPO, training condition ``curriculum``,
seed 0, 20 episodes per level; ``demo`` — as default at half the PPO budgets with 10
episodes; ``full`` — every env, ``FULL_ALGOS`` (PPO and SAC), ``FULL_CONDITION``
(curriculum; ``FULL_CONDITIONS`` per env: the hopper at 1.5× its rough kicks), seeds 0–2,
``FULL_TIMESTEPS`` and ``FULL_N_ENVS``, 30 episodes per level, two worker
processes, output in ``runs/full``, resumable (a finished training run with the same
settings is loaded instead of retrained, so running the same command again after an
interruption continues where it stopped). Deterministic: every
run is seeded, torch uses one thread per process, and the jobs' results do not depend on
which worker ran them.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import slip_envs
from slip_envs.agents.disturbance import CONDITIONS, condition_multiple  # noqa: F401
from slip_envs.analysis._cli import int_arg

#: fraction of each env's default PPO budget used by --demo
DEMO_FRACTION = 0.5
#: the algorithms (the training conditions: slip_envs.agents.disturbance.CONDITIONS)
ALGOS = ("ppo", "sac")
#: the full preset's learners and training condition (chosen by the tuning runs of
#: agents/TUNING.md, at other seeds than the preset's): both learners, the curriculum,
#: except on the envs of FULL_CONDITIONS
FULL_ALGOS = ("ppo", "sac")
FULL_CONDITION = "curriculum"
#: the full preset's training condition where it is not FULL_CONDITION (unless
#: --train-condition is given): the hopper trains at 1.5× its rough kicks (the third
#: tuning round: falls, rare at 1×, are frequent enough there to learn from)
FULL_CONDITIONS: dict[str, str] = {"slip_envs/Hopper-v0": "disturbed1.5x"}
#: the full preset's env copies per training run where they are not the hyperparameters'
#: (unless --n-envs is given): more PPO updates per stride on the hopper
FULL_N_ENVS: dict[tuple[str, str], int] = {("ppo", "slip_envs/Hopper-v0"): 2}
#: the full preset's budgets [strides per run]; unlisted pairs use n_timesteps of
#: agents/hyperparams.py. PPO gets twice its default on every env (the curriculum's
#: second half then trains on the whole range as long as the first half widened it).
FULL_TIMESTEPS: dict[tuple[str, str], int] = {
    ("ppo", "slip_envs/SLIP-v0"): 300_000,
    ("ppo", "slip_envs/Hopper-v0"): 240_000,
    ("ppo", "slip_envs/SLIPPER-v0"): 120_000,
    ("ppo", "slip_envs/FlywheelSLIP-v0"): 80_000,
    ("ppo", "slip_envs/SpokedRunner-v0"): 60_000,
}
#: presets: option values that replace the defaults (explicit options win)
PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "demo": {"eval_episodes": 10},
    "full": {"env": "all", "algo": list(FULL_ALGOS), "train_condition": [FULL_CONDITION],
             "seeds": [0, 1, 2], "eval_episodes": 30, "jobs": 2, "resume": True,
             "out": "runs/full"},
}


# --- arguments -------------------------------------------------------------------------------
@dataclass
class Args:
    env: str = "all"
    """env id to train and evaluate (slip_envs/SLIP-v0, slip_envs/Hopper-v0, slip_envs/SLIPPER-v0, slip_envs/FlywheelSLIP-v0, slip_envs/SpokedRunner-v0, short names accepted) or `all`"""
    algo: list[str] = field(default_factory=lambda: ["ppo"])
    """learners to train: ppo, sac (one or more)"""
    seeds: list[int] = field(default_factory=lambda: [0])
    """training seeds: every learner is trained once per seed"""
    n_seeds: int | None = None
    """train on seeds 0 .. n-1 instead of --seeds"""
    train_condition: list[str] = field(default_factory=lambda: ["curriculum"])
    """training conditions: nominal, disturbed (the rough level), disturbed<m>x (m times the rough level, e.g. disturbed1.5x), curriculum (half the episodes flat, the others at a level drawn up to a top that widens from 0 to 2x rough)"""
    timesteps: int | None = None
    """timesteps (strides) per training run; default: n_timesteps of agents/hyperparams.py"""
    n_envs: int | None = None
    """parallel env copies per training run; default: n_envs of agents/hyperparams.py"""
    vec_env: str = "dummy"
    """vectorization of the training envs: dummy (copies stepped in turn), subproc (one process per copy) or native (the env's own vector env: all copies' strides in one batched call, the same training number for number; faster env steps only with many copies, e.g. --n-envs 64)"""
    eval_episodes: int = 20
    """evaluation episodes per policy and disturbance level (the same for every policy)"""
    eval_seed: int = 0
    """evaluation episode i resets with eval_seed + i"""
    selection_episodes: int = 10
    """episodes per best-model evaluation during training (EvalCallback; 8 evaluations per run)"""
    jobs: int = 1
    """worker processes for training and evaluation (the machine's cores at most)"""
    resume: bool = False
    """load a finished training run with the same settings from --out instead of retraining"""
    figures: bool = True
    """draw the figures"""
    out: str | None = None
    """output directory; default runs/<timestamp>"""
    preset: str = "default"
    """option set: default, demo (small: make demo), full (the documented full comparison)"""
    demo: bool = False
    """the same as --preset demo"""
    progress_bar: bool = True
    """show SB3's progress bar while training (with --jobs 1)"""
    condition_by_env: dict[str, list[str]] = field(default_factory=dict, metadata={"cli": False})
    """per-env training conditions that replace train_condition (set by --preset full)"""
    n_envs_by_run: dict[tuple[str, str], int] = field(default_factory=dict,
                                                      metadata={"cli": False})
    """per (algo, env) env copies that replace the hyperparameters' (set by --preset full)"""


@dataclass
class EvaluateArgs:
    model: list[str] = field(default_factory=list)
    """saved models: training directories (seed<k>/, or a directory of seed<k>/ runs: one policy over its seeds), final/ or best/ directories, rl-zoo3 run folders, or zips"""
    env: str | None = None
    """their env id; default: the one recorded with the models (a mismatch is refused)"""
    eval_episodes: int = 20
    """evaluation episodes per policy and disturbance level"""
    eval_seed: int = 0
    """evaluation episode i resets with eval_seed + i"""
    jobs: int = 1
    """worker processes for the evaluations"""
    figures: bool = True
    """draw the figures"""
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


def _condition(text: str) -> str:
    """A --train-condition value: nominal, disturbed, disturbed<m>x or curriculum."""
    try:
        condition_multiple(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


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


_TYPES: dict[str, Any] = {"timesteps": _positive_int, "n_envs": _positive_int,
                          "eval_episodes": _positive_int, "jobs": _positive_int,
                          "selection_episodes": _positive_int,
                          "n_seeds": _positive_int, "seeds": _seed, "eval_seed": _seed,
                          "train_condition": _condition}
_CHOICES: dict[str, list[str]] = {"vec_env": ["dummy", "subproc", "native"], "algo": list(ALGOS),
                                  "preset": list(PRESETS)}


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def _add_fields(parser: argparse.ArgumentParser, cls: type, allow_all: bool) -> None:
    """One option per field; defaults are None here (so presets can tell what was given)
    and shown in the help text."""
    docs = _field_docs(cls)
    for f in dataclasses.fields(cls):
        if not f.metadata.get("cli", True):
            continue
        flag = "--" + f.name.replace("_", "-")
        d = _default(f)
        shown = " ".join(map(str, d)) if isinstance(d, list) else d
        help_ = docs.get(f.name, "") + ("" if f.name == "model" else f" (default: {shown})")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                                help=help_)
            continue
        kind = _TYPES.get(f.name, str)
        if f.name == "env":
            kind = _env_id(allow_all)
        kw: dict[str, Any] = {"type": kind, "default": None, "help": help_}
        if f.name in _CHOICES:
            kw["choices"] = _CHOICES[f.name]
        if str(f.type).startswith("list"):
            kw["nargs"] = "+"
        if f.name == "model":
            kw["required"] = True
        parser.add_argument(flag, **kw)


def parse_args(argv: list[str] | None = None) -> Args | EvaluateArgs:
    parser = argparse.ArgumentParser(
        prog="train.py", description="Train PPO/SAC on slip-envs over seeds and training "
        "conditions, compare with the analytic baselines on the same episodes at every "
        "disturbance level (robustness curves, 95 % intervals, closed-loop Floquet "
        "multipliers), write a report.")
    _add_fields(parser, Args, allow_all=True)
    sub = parser.add_subparsers(dest="command")
    ev = sub.add_parser("evaluate", help="evaluate saved models against the baselines",
                        description="Evaluate saved PPO/SAC models against their env's "
                        "baselines: robustness curves, report, figures.")
    _add_fields(ev, EvaluateArgs, allow_all=False)
    ns = parser.parse_args(argv)
    if ns.command == "evaluate":
        return EvaluateArgs(**{f.name: (getattr(ns, f.name) if getattr(ns, f.name) is not None
                                        else _default(f)) for f in dataclasses.fields(EvaluateArgs)})
    preset = PRESETS["demo" if ns.demo else (ns.preset or "default")]
    values = {}
    for f in dataclasses.fields(Args):
        if not f.metadata.get("cli", True):
            continue
        given = getattr(ns, f.name)
        values[f.name] = given if given is not None else preset.get(f.name, _default(f))
    args = Args(**values)
    if (ns.preset or "default") == "full" and not ns.demo:
        if ns.train_condition is None:
            args.condition_by_env = {e: [c] for e, c in FULL_CONDITIONS.items()}
        if ns.n_envs is None:
            args.n_envs_by_run = dict(FULL_N_ENVS)
    if ns.demo:
        args.preset, args.demo = "demo", True
    if args.preset == "demo":
        args.demo = True
    if args.n_seeds is not None:
        args.seeds = list(range(args.n_seeds))
    if len(set(args.seeds)) != len(args.seeds):
        parser.error(f"--seeds must be distinct, got {args.seeds}")
    args.algo = list(dict.fromkeys(args.algo))
    args.train_condition = list(dict.fromkeys(args.train_condition))
    return args


# --- jobs (run in this process or in worker processes) ---------------------------------------------
def _slug(env_id: str) -> str:
    return env_id.split("/")[-1]


@dataclass
class TrainJob:
    env_id: str
    algo: str
    condition: str
    seed: int
    timesteps: int
    n_envs: int | None
    vec_env: str
    out_dir: str
    resume: bool
    progress_bar: bool
    selection_episodes: int = 10


def run_train_job(job: TrainJob) -> dict[str, Any]:
    """Train (or resume) one run; returns what the report needs (picklable)."""
    from slip_envs.agents.rl import train

    res = train(job.env_id, job.algo, job.out_dir, condition=job.condition,
                timesteps=job.timesteps, seed=job.seed, n_envs=job.n_envs, vec_env=job.vec_env,
                progress_bar=job.progress_bar, resume=job.resume,
                eval_episodes=job.selection_episodes)
    return {"out_dir": str(res.out_dir), "timesteps": res.timesteps, "seconds": res.seconds,
            "used_best": res.used_best, "resumed": res.resumed}


@dataclass
class EvalJob:
    env_id: str
    name: str
    source: str  # "baseline" or a model path
    kind: str
    episodes: int
    eval_seed: int
    timesteps: int | None = None


def run_eval_job(job: EvalJob) -> Any:
    """Evaluate one policy (a baseline by name, or a saved model); picklable result."""
    import gymnasium as gym

    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.evaluate import evaluate_policy

    t0 = time.perf_counter()
    if job.source == "baseline":
        env = gym.make(job.env_id)
        pol = baselines_for(job.env_id, env)[job.name]
        env.close()
    else:
        from slip_envs.agents.rl import load_policy, th

        th.set_num_threads(1)  # these nets are small: one thread is fastest, and fair to others
        pol = load_policy(job.source, env_id=job.env_id, name=job.name)
    ev = evaluate_policy(pol, job.env_id, n_episodes=job.episodes, seed=job.eval_seed,
                         name=job.name, kind=job.kind, timesteps=job.timesteps)
    ev.seconds = time.perf_counter() - t0
    return ev


def run_jobs(fn: Any, jobs: list[Any], n_workers: int, label: str) -> list[Any]:
    """Run ``fn`` over ``jobs`` in order (one process) or in ``n_workers`` spawned worker
    processes, printing progress; results in the order of ``jobs``."""
    out: list[Any] = [None] * len(jobs)
    t0 = time.perf_counter()

    def done(i: int, r: Any) -> None:
        out[i] = r
        n = sum(o is not None for o in out)
        print(f"[{label} {n}/{len(jobs)}] {_describe(jobs[i])} done "
              f"({time.perf_counter() - t0:.0f} s elapsed)", flush=True)

    if n_workers <= 1 or len(jobs) <= 1:
        for i, j in enumerate(jobs):
            done(i, fn(j))
        return out
    env = dict(os.environ)
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by the workers
    try:
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("spawn")) as ex:
            futures = {ex.submit(fn, j): i for i, j in enumerate(jobs)}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                done(futures[fut], fut.result())
    finally:
        os.environ.clear()
        os.environ.update(env)
    return out


def _describe(job: Any) -> str:
    if isinstance(job, TrainJob):
        return f"{_slug(job.env_id)} {job.algo}/{job.condition}/seed{job.seed}"
    return f"{_slug(job.env_id)} {job.name}"


# --- per env: evaluate, aggregate, print, draw -------------------------------------------------------
def _not_implemented(exc: BaseException) -> bool:
    """True when building the env failed because its module does not exist yet."""
    return (isinstance(exc, ModuleNotFoundError) and exc.name is not None
            and exc.name.startswith("slip_envs."))


def finish_env(env_id: str, baselines: dict[str, Any], learned: dict[str, list[Any]],
               learned_info: dict[str, tuple[str, str]], out: Path, eval_seed: int,
               figures: bool, notes: list[str]) -> tuple[Any, dict[str, Any]]:
    """Aggregate, print and draw one env's evaluations; returns (EnvResult, json entry)."""
    from slip_envs.agents import report as R

    some = next(iter(baselines.values()), None) or next(iter(learned.values()))[0].evaluation
    res = R.EnvResult(env_id, tuple(some.multiples), baselines, learned, learned_info,
                      notes=notes)
    entry = R.env_entry(res)
    print(R.text_table(env_id, entry), flush=True)
    for line in R.verdict_lines(entry):
        print(line, flush=True)
    if figures:
        res.figures = make_figures(env_id, res, entry, out, eval_seed)
    return res, entry


def make_figures(env_id: str, res: Any, entry: dict[str, Any], out: Path,
                 eval_seed: int) -> list[str]:
    """Every figure of one env; a figure that fails is reported, not fatal."""
    import gymnasium as gym

    from slip_envs.agents import figures as F
    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.rl import load_policy

    slug = _slug(env_id)
    env = gym.make(env_id)
    policies = dict(baselines_for(env_id, env))
    evals = dict(res.baselines)
    for name, runs in res.learned.items():  # the closed loop of each learned policy's first seed
        policies[name] = load_policy(runs[0].model, env_id=env_id, name=name)
        evals[name] = runs[0].evaluation
    curves = {}
    for name, p in entry["policies"].items():
        n = (f"{len(p['seeds'])} seeds × {p['n_episodes']}" if p["kind"] == "learned"
             else f"{p['n_episodes']} episodes")
        auc = R_fmt(p["summary"]["auc_survival"])
        curves[name] = {"survival": p["robustness"]["survival"],
                        "strides": p["robustness"]["strides"],
                        "label": f"{name} ({n}; AUC {auc})"}
    learning = {name: [Path(r.model) for r in runs if (Path(r.model) / "monitor").is_dir()]
                for name, runs in res.learned.items()}
    learning = {n: v for n, v in learning.items() if v}
    base_ret = {n: p["summary"]["return_nominal"]["mean"] for n, p in entry["policies"].items()
                if p["kind"] == "baseline"}
    jobs = [(f"{slug}_robustness.png",
             lambda p: F.plot_robustness(env_id, entry["disturbance"]["levels"], curves, p,
                                         note="shaded: 95 % interval (learned: over seeds and "
                                              "episodes; baselines: over episodes)")),
            (f"{slug}_return_map.png",
             lambda p: F.plot_return_maps(env_id, env, evals, policies, eval_seed, p)),
            (f"{slug}_multipliers.png", lambda p: F.plot_multipliers(env_id, evals, p)),
            (f"{slug}_phase_portrait.png",
             lambda p: F.plot_phase(env_id, env, policies, eval_seed, p))]
    if learning:
        jobs.insert(1, (f"{slug}_learning_curve.png",
                        lambda p: F.plot_learning_curves(env_id, learning, base_ret, p)))
    made = []
    for fname, fn in jobs:
        try:
            fn(out / fname)
            made.append(fname)
        except Exception as exc:  # a figure must not sink the run; say what broke
            print(f"[{env_id}] could not draw {fname}: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
    env.close()
    return made


def R_fmt(s: dict[str, Any]) -> str:
    from slip_envs.agents.report import fmt_summary

    return fmt_summary(s, 100, ".0f", " %")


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


def _budget(env_id: str, algo: str, args: Args) -> int:
    from slip_envs.agents.hyperparams import HYPERPARAMS

    if args.timesteps is not None:
        return int(args.timesteps)
    if args.preset == "full" and (algo, env_id) in FULL_TIMESTEPS:
        return FULL_TIMESTEPS[(algo, env_id)]
    total = int(HYPERPARAMS[algo][env_id]["n_timesteps"])
    return max(1, int(DEMO_FRACTION * total)) if args.demo else total


def main_train(args: Args) -> int:
    import gymnasium as gym

    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.report import LearnedRun, write_report
    from slip_envs.agents.rl import model_dir

    out = _out_dir(args.out, "-demo" if args.demo else "")
    if not _make_out(out):
        return 2
    t0 = time.perf_counter()
    env_ids = list(slip_envs.ENV_IDS) if args.env == "all" else [args.env]
    skipped: dict[str, str] = {}
    failed: dict[str, str] = {}
    baseline_names: dict[str, list[str]] = {}
    for env_id in env_ids:  # which envs can be built, and their baselines
        try:
            env = gym.make(env_id)
            baseline_names[env_id] = list(baselines_for(env_id, env))
            env.close()
        except Exception as exc:
            if _not_implemented(exc):
                skipped[env_id] = f"not implemented yet ({type(exc).__name__}: {exc})"
            else:
                failed[env_id] = f"{type(exc).__name__}: {exc}"
                traceback.print_exc()
            print(f"[{env_id}] not run: {skipped.get(env_id) or failed[env_id]}", flush=True)
    env_ids = [e for e in env_ids if e in baseline_names]

    # 1. train every learner on every seed and condition
    train_jobs = [TrainJob(e, a, c, s, _budget(e, a, args),
                           args.n_envs_by_run.get((a, e), args.n_envs), args.vec_env,
                           str(model_dir(out, e, a, c, s)), args.resume,
                           args.progress_bar and args.jobs == 1, args.selection_episodes)
                  for e in env_ids for a in args.algo
                  for c in args.condition_by_env.get(e, args.train_condition)
                  for s in args.seeds]
    conditions = list(dict.fromkeys(j.condition for j in train_jobs))
    print(f"training {len(train_jobs)} runs ({', '.join(args.algo)} × "
          f"{', '.join(conditions)} × seeds {args.seeds} × {len(env_ids)} envs) "
          f"with {args.jobs} worker(s)", flush=True)
    trained = run_jobs(run_train_job, train_jobs, args.jobs, "train")

    # 2. evaluate every policy (baselines once, learned once per seed) on the same episodes
    eval_jobs = [EvalJob(e, n, "baseline", "baseline", args.eval_episodes, args.eval_seed)
                 for e in env_ids for n in baseline_names[e]]
    for j, r in zip(train_jobs, trained):
        eval_jobs.append(EvalJob(j.env_id, f"{j.algo}_{j.condition}", r["out_dir"], j.algo,
                                 args.eval_episodes, args.eval_seed, r["timesteps"]))
    evals = run_jobs(run_eval_job, eval_jobs, args.jobs, "evaluate")

    # 3. per env: aggregate, compare, print, draw
    results, entries = {}, {}
    for env_id in env_ids:
        try:
            base = {j.name: ev for j, ev in zip(eval_jobs, evals)
                    if j.env_id == env_id and j.source == "baseline"}
            learned: dict[str, list[LearnedRun]] = {}
            info: dict[str, tuple[str, str]] = {}
            for tj, r in zip(train_jobs, trained):
                if tj.env_id != env_id:
                    continue
                name = f"{tj.algo}_{tj.condition}"
                ev = next(ev for j, ev in zip(eval_jobs, evals)
                          if j.source == r["out_dir"])
                learned.setdefault(name, []).append(
                    LearnedRun(tj.seed, ev, r["out_dir"], r["seconds"]))
                info[name] = (tj.algo, tj.condition)
            notes = [f"Training: {', '.join(f'{n} {len(v)} seed(s) × {v[0].evaluation.timesteps} strides' for n, v in learned.items())}."]
            results[env_id], entries[env_id] = finish_env(env_id, base, learned, info, out,
                                                          args.eval_seed, args.figures, notes)
        except Exception as exc:
            failed[env_id] = f"{type(exc).__name__}: {exc}"
            print(f"[{env_id}] FAILED: {failed[env_id]}", file=sys.stderr, flush=True)
            traceback.print_exc()
    seconds = time.perf_counter() - t0
    meta = {"command": "python train.py " + " ".join(sys.argv[1:]), "wall_seconds": seconds,
            "seeds": list(args.seeds), "eval_seed": args.eval_seed,
            "eval_episodes": args.eval_episodes,
            "multiples": list(next(iter(results.values())).multiples) if results else [],
            "algos": list(args.algo), "train_conditions": conditions,
            "preset": args.preset}
    write_report(out, meta, results, entries, skipped, failed)
    print(f"wrote {out / 'report.json'} and {out / 'report.md'} in {seconds:.1f} s", flush=True)
    if not results and not failed:
        print("error: no env could be built", file=sys.stderr)
        return 1
    return 1 if failed else 0


def _model_runs(path: Path) -> list[Path]:
    """A directory of ``seed<k>/`` runs gives every run; anything else is one run."""
    if path.is_dir() and not (path / "final").is_dir() and not (path / "best").is_dir():
        runs = sorted(p for p in path.glob("seed*") if p.is_dir())
        if runs:
            return runs
    return [path]


def load_saved(paths: list[str], env_id: str) -> dict[str, list[tuple[int, Any]]]:
    """The saved models under ``paths`` (each a run or a directory of ``seed<k>/`` runs),
    loaded for ``env_id``, grouped by policy name: {name: [(seed, Policy)]}. Raises
    :class:`slip_envs.agents.rl.EnvMismatch` (a ValueError) for a model of another env."""
    out: dict[str, list[tuple[int, Any]]] = {}
    if not paths:  # nothing to load: no training stack needed
        return out
    from slip_envs.agents.rl import load_policy

    for m in paths:
        for run in _model_runs(Path(m)):
            pol = load_policy(run, env_id=env_id)
            seed = pol.meta.get("seed")
            out.setdefault(pol.name, []).append(
                (int(seed) if seed is not None else len(out.get(pol.name, [])), pol))
    return out


def load_saved_or_say(paths: list[str], env_id: str) -> dict[str, list[tuple[int, Any]]] | None:
    """:func:`load_saved` for a command line: None (after one ``error:`` line on stderr)
    when a model is missing, unreadable or of another env."""
    try:
        return load_saved(paths, env_id)
    except (FileNotFoundError, ValueError, OSError) as exc:
        print(f"error: cannot load model: {exc}", file=sys.stderr)
        return None


def main_evaluate(args: EvaluateArgs) -> int:
    import gymnasium as gym

    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.report import LearnedRun, write_report
    from slip_envs.agents.rl import EnvMismatch, load_policy

    # load every model first: a missing model or an env mismatch stops here (exit 2)
    loaded: list[tuple[Path, Any]] = []
    env_id = args.env
    try:
        for m in args.model:
            for run in _model_runs(Path(m)):
                pol = load_policy(run, env_id=env_id)
                env_id = env_id or pol.env_id
                loaded.append((run, pol))
    except EnvMismatch as exc:
        print(f"error: {exc}; evaluate it on its own env (--env {exc.recorded}) or give "
              f"models trained on {exc.requested}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError, OSError) as exc:
        print(f"error: cannot load model: {exc}", file=sys.stderr)
        return 2
    if env_id not in slip_envs.ENV_IDS:
        print(f"error: the models' env id {env_id!r} is not a slip_envs id; pass --env",
              file=sys.stderr)
        return 2
    out = _out_dir(args.out, "-evaluate")
    if not _make_out(out):
        return 2
    t0 = time.perf_counter()
    env = gym.make(env_id)
    names = list(baselines_for(env_id, env))
    env.close()
    jobs = [EvalJob(env_id, n, "baseline", "baseline", args.eval_episodes, args.eval_seed)
            for n in names]
    for run, pol in loaded:
        ts = pol.meta.get("timesteps")
        jobs.append(EvalJob(env_id, pol.name, str(run), pol.algo, args.eval_episodes,
                            args.eval_seed, int(ts) if ts is not None else None))
    evals = run_jobs(run_eval_job, jobs, args.jobs, "evaluate")
    base = {j.name: ev for j, ev in zip(jobs, evals) if j.source == "baseline"}
    learned: dict[str, list[LearnedRun]] = {}
    info: dict[str, tuple[str, str]] = {}
    for (run, pol), ev in zip(loaded, evals[len(names):]):
        seed = pol.meta.get("seed")
        learned.setdefault(pol.name, []).append(LearnedRun(
            int(seed) if seed is not None else len(learned.get(pol.name, [])), ev, str(run),
            pol.meta.get("train_seconds")))
        info[pol.name] = (pol.algo, str(pol.meta.get("condition", "unknown")))
    notes = [f"Models: {', '.join(f'`{m}`' for m in args.model)}."]
    res, entry = finish_env(env_id, base, learned, info, out, args.eval_seed, args.figures,
                            notes)
    seconds = time.perf_counter() - t0
    seeds = sorted({r.seed for runs in learned.values() for r in runs})
    meta = {"command": "python train.py " + " ".join(sys.argv[1:]), "wall_seconds": seconds,
            "seeds": seeds, "eval_seed": args.eval_seed, "eval_episodes": args.eval_episodes,
            "multiples": list(res.multiples), "algos": sorted({a for a, _ in info.values()}),
            "train_conditions": sorted({c for _, c in info.values()}), "preset": None}
    write_report(out, meta, {env_id: res}, {env_id: entry}, {}, {})
    print(f"wrote {out / 'report.json'} and {out / 'report.md'} in {seconds:.1f} s", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if isinstance(args, EvaluateArgs):
        return main_evaluate(args)
    return main_train(args)


if __name__ == "__main__":
    sys.exit(main())
