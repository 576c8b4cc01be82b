"""Default-gait stride times of this checkout against an earlier commit, in one run.

    .venv/bin/python benchmarks/bench_release.py [--ref 19f22d6] [--rounds 3] [--reps 20000]

The earlier code is exported from git (``git archive``) into a temporary directory and
both versions run the same workloads in child processes, alternating (new, old, new, old,
...), so machine load affects both alike. Workloads: the nominal gait of each env that
both versions have (``nominal_state``/``nominal_action`` of this checkout's env, the env's
own model and parameters) plus the spring hopper with discrete and with continuous pitch
control (gains kp = 0.4 m/rad, kd = 0.05 m s/rad, as bench_hopper.py) at the same state.
Each workload times ``model.stride`` on the nominal input and 7 nearby inputs (the state
and action moved by up to 1 %), each over a loop of ``--reps`` calls after a warm-up; the
figure is the median over the inputs, the best of the rounds per version. It prints µs
per stride for both versions, their ratio (new / old) and the largest relative difference
of the next states (the old code's accuracy was not certified: a difference is not by
itself an error of either side).

The default reference 19f22d6 is the first release (0.1.0), before the accuracy and
kernel rework of issue 10, whose target is "no default gait slower by more than 10 %".
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the first release, before issue 10's rework
REF_DEFAULT = "19f22d6"
#: env ids both versions have
ENV_IDS = ("slip_envs/SLIP-v0", "slip_envs/Hopper-v0", "slip_envs/SLIPPER-v0")
#: continuous pitch-control gains of the spring hopper workload [m/rad, m s/rad]
GAINS = {"kp": 0.4, "kd": 0.05}
#: inputs per workload: the nominal one and this many moved by up to NEAR [-]
N_NEAR = 7
NEAR = 0.01

CHILD = r"""
import json, sys, time
import numpy as np
import slip_envs
from slip_envs import models as M
root, spec = sys.argv[1], json.loads(sys.argv[2])
assert slip_envs.__file__.startswith(root), (slip_envs.__file__, root)
ns = {name: getattr(M, name) for name in ("SLIP", "SLIPParams", "Hopper", "HopperParams",
                                          "SLIPPER", "SLIPPERParams")}
out = {}
for w in spec["workloads"]:
    model = eval(w["model"], ns)
    xs, us = np.array(w["states"]), np.array(w["actions"])
    times, states = [], []
    for x, u in zip(xs, us):
        s = model.stride(x, u)  # warm-up (compiles or loads the numba cache)
        for _ in range(200):
            model.stride(x, u)
        t0 = time.perf_counter_ns()
        for _ in range(spec["reps"]):
            model.stride(x, u)
        times.append((time.perf_counter_ns() - t0) / spec["reps"] / 1e3)
        states.append([float(v) for v in s.state] if s.failure is None else None)
    out[w["name"]] = {"us": float(np.median(times)), "states": states}
print(json.dumps(out))
"""


def workloads() -> list[dict]:
    """The nominal gaits of this checkout's envs and the two spring hopper controls."""
    import gymnasium as gym

    import slip_envs  # noqa: F401  (registers the envs)
    rng = np.random.default_rng(0)
    out = []

    def add(name: str, model: str, x: np.ndarray, u: np.ndarray) -> None:
        xs = [x] + [x * (1.0 + NEAR * rng.uniform(-1, 1, x.size)) for _ in range(N_NEAR)]
        us = [u] + [u * (1.0 + NEAR * rng.uniform(-1, 1, u.size)) for _ in range(N_NEAR)]
        out.append({"name": name, "model": model, "states": [list(map(float, v)) for v in xs],
                    "actions": [list(map(float, v)) for v in us]})

    for env_id in ENV_IDS:
        env = gym.make(env_id).unwrapped
        model = env.model
        x, u = np.asarray(env.nominal_state(), float), np.asarray(env.nominal_action(), float)
        cls = "Hopper" if type(model).__name__.endswith("Hopper") else type(model).__name__
        add(env_id.split("/")[1], f"{cls}({model.params!r})", x, u)
        if env_id.endswith("Hopper-v0"):
            from slip_envs.models import HopperParams
            state = [0.02, -0.1, 2.0]  # θ [rad], θ̇ [rad/s], ẏ at liftoff [m/s]
            for control, gains in (("discrete", {}), ("continuous", GAINS)):
                p = HopperParams(vertical="spring", pitch_control=control, **gains)
                add(f"Hopper spring {control}", f"Hopper({p!r})", np.array(state),
                    np.array([0.01]))
    return out


def run_side(root: Path, spec: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", CHILD, str(root), json.dumps(spec)],
                         env=env, cwd=str(root), capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"benchmark child failed in {root}:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def max_rel_diff(a: list, b: list) -> float | None:
    diffs = [float(np.max(np.abs(np.subtract(x, y)) / np.maximum(np.abs(y), 1.0)))
             for x, y in zip(a, b) if x is not None and y is not None]
    return max(diffs) if diffs else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default=REF_DEFAULT, help="git commit to compare with")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=20000)
    ap.add_argument("--json", default="", help="write the figures to this file")
    args = ap.parse_args(argv)
    spec = {"workloads": workloads(), "reps": args.reps}
    with tempfile.TemporaryDirectory(prefix="slip_envs_ref_") as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.ref, "slip_envs"],
                                 capture_output=True, check=False)
        if archive.returncode != 0:
            raise SystemExit(f"git archive {args.ref} failed: {archive.stderr.decode()}")
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        sides = {"new": ROOT, "old": Path(tmp)}
        best: dict[str, dict] = {"new": {}, "old": {}}
        for r in range(args.rounds):
            for side, root in sides.items():
                for name, v in run_side(root, spec).items():
                    if name not in best[side] or v["us"] < best[side][name]["us"]:
                        best[side][name] = v
            print(f"  round {r + 1}/{args.rounds} done", file=sys.stderr)
    print(f"Default-gait stride, µs (best of {args.rounds} rounds of the median over "
          f"{1 + N_NEAR} inputs x {args.reps} calls); old = {args.ref}, new = this checkout")
    print(f"{'workload':26s} {'old':>8s} {'new':>8s} {'new/old':>8s} {'max rel. diff':>14s}")
    rows = {}
    for w in spec["workloads"]:
        n, o = best["new"][w["name"]], best["old"][w["name"]]
        diff = max_rel_diff(n["states"], o["states"])
        rows[w["name"]] = {"old_us": o["us"], "new_us": n["us"], "ratio": n["us"] / o["us"],
                           "max_rel_diff": diff}
        d = "-" if diff is None else f"{diff:.1e}"
        print(f"{w['name']:26s} {o['us']:8.2f} {n['us']:8.2f} {n['us'] / o['us']:8.3f} {d:>14s}")
    if args.json:
        Path(args.json).write_text(json.dumps({"ref": args.ref, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
