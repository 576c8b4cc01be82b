"""Benchmark: a 100 x 100 SLIP stability map (k x beta at fixed energy) on 2 cores.

Prints, in one run:

* the map as ``python -m slip_envs.analysis stability-map --n-k 100 --n-beta 100`` runs it
  (2 worker processes, edges refined by continuation) and without the refinement
  (``--no-refine``): wall time, strides, strides/s, the tasks' CPU time;
* the same map through single strides (the model's batch hidden: the per-stride path
  every analysis routine falls back to), to show what the batches buy;
* with ``--baseline-rev REV`` (e.g. the main branch before the batched analysis), the same
  two maps computed by that revision's code, checked out into a temporary folder and run
  in a subprocess now, in rounds that alternate with this code's (``--rounds``, best
  wall time of each side), so that both see the same machine load; then the ratios.
  Without it, the ratios are taken against the numbers measured on main before the
  change (``MAIN_BEFORE``, another run: only indicative on a shared machine);
* a 5 x 5 subset, serially, with the compiled stride and with the scipy reference stride
  (DOP853, rtol = atol = 1e-12, tests/reference_slip.py), and the per-stride ratio.

Target: the map >= 3 x faster than main's code before the batched analysis.

    .venv/bin/python benchmarks/bench_stability_map.py [--n 100] [--baseline-rev 499fa12]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from slip_envs.analysis.sweeps import SLIPApexSweep, stability_map  # noqa: E402
from slip_envs.models.base import Stride  # noqa: E402

K_RANGE = (5_000.0, 40_000.0)  #: leg stiffness range [N/m]
BETA_RANGE_DEG = (50.0, 80.0)  #: touchdown angle range [deg]
TARGET_RATIO = 3.0  #: speed-up target against main before the batched analysis
#: main before the batched analysis (499fa12: SLIP without stride_batch), this benchmark's
#: earlier version on this machine, 100 x 100, 2 workers [s wall]; machine under load
MAIN_BEFORE = {"refined": 30.32, "plain": 20.26}

BASELINE_SCRIPT = """
import json, sys, time
import numpy as np
from slip_envs.analysis.sweeps import SLIPApexSweep, stability_map
if __name__ == "__main__":
    n = int(sys.argv[1])
    ks = np.linspace(5000.0, 40000.0, n)
    betas = np.deg2rad(np.linspace(50.0, 80.0, n))
    stability_map(SLIPApexSweep(), ks[:2], betas[:2], workers=2, progress=False)
    out = {}
    for name, refine in (("refined", True), ("plain", False)):
        t = time.perf_counter()
        sm = stability_map(SLIPApexSweep(), ks, betas, workers=2, progress=False, refine=refine)
        out[name] = {"wall": time.perf_counter() - t, "points": len(sm.points),
                     "stable": int(sm.stable.sum()), "strides": int(sm.strides),
                     "n_fixed": sm.n_fixed.tolist()}
    print("RESULT" + json.dumps(out))
"""


class ReferenceSLIP:
    """SLIP apex model whose stride is the scipy reference (tests/reference_slip.py)."""

    state_names = ("y", "vx")
    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, params):
        self.params = params

    def energy(self, state):
        p = self.params
        return 0.5 * p.m * state[1] ** 2 + p.m * p.g * state[0]

    def stride(self, state, action, *, ground=0.0, record=False):
        from reference_slip import reference_apex

        p = self.params
        r = reference_apex(np.asarray(state, float), float(action[0]), m=p.m, k=p.k,
                           l0=p.l0, g=p.g, ground=ground)
        if r.failure is not None:
            return Stride(np.full(2, np.nan), r.failure, r.t_stance, math.nan)
        return Stride(np.asarray(r.state), None, r.t_stance, r.t_flight)


class ReferenceSweep(SLIPApexSweep):
    """Same sweep, scipy reference stride, finite-difference Jacobians."""

    def model(self, r, c):
        from slip_envs.models.slip import SLIPParams

        return ReferenceSLIP(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))


class StrideBySLIPSweep(SLIPApexSweep):
    """The same sweep on SLIP without its batch ability (the per-stride fallback)."""

    def model(self, r, c):
        from slip_envs.models.slip import SLIP, SLIPParams

        class SLIPNoBatch(SLIP):
            stride_batch = None

        SLIPNoBatch.__name__ = "SLIP"
        return SLIPNoBatch(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))


def _baseline(rev: str, n: int) -> dict:
    """The two maps by revision ``rev``'s code, run now in a subprocess."""
    with tempfile.TemporaryDirectory(prefix="bench_map_") as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        # the package-dir mapping of pyproject.toml, by links
        for name in ("analysis", "agents"):
            os.symlink(Path(tmp) / name, Path(tmp) / "slip_envs" / name)
        script = Path(tmp) / "baseline_map.py"
        script.write_text(BASELINE_SCRIPT)
        env = dict(os.environ, PYTHONPATH=tmp)
        out = subprocess.run([sys.executable, str(script), str(n)], cwd=tmp, env=env,
                             check=True, capture_output=True, text=True).stdout
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT")][-1]
    return json.loads(line[len("RESULT"):])


def _line(name: str, sm) -> str:
    s = sm.summary()
    return (f"  {name:<22} {sm.wall_time:7.2f} s wall  {sm.strides:8d} strides "
            f"({sm.strides / sm.wall_time:,.0f}/s), tasks' CPU {sm.cpu_time:6.2f} s, "
            f"{s['fixed_points']} fixed points, {s['cells_stable']} stable cells")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="grid size n x n (default 100)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--baseline-rev", default=None,
                    help="git revision whose code is timed beside (e.g. 499fa12)")
    ap.add_argument("--rounds", type=int, default=2,
                    help="alternating rounds of both sides, best wall time kept (default 2)")
    ap.add_argument("--ref-n", type=int, default=5, help="reference subset size (default 5)")
    ap.add_argument("--no-stride-path", action="store_true",
                    help="skip the per-stride version of the map")
    args = ap.parse_args()

    spec = SLIPApexSweep()
    ks = np.linspace(*K_RANGE, args.n)
    betas = np.deg2rad(np.linspace(*BETA_RANGE_DEG, args.n))
    stability_map(spec, ks[:2], betas[:2], workers=args.workers, progress=False)  # warm-up
    print(f"SLIP stability map {args.n} x {args.n} (k {K_RANGE[0]:.0f}-{K_RANGE[1]:.0f} N/m, "
          f"beta {BETA_RANGE_DEG[0]:.0f}-{BETA_RANGE_DEG[1]:.0f} deg, "
          f"E = {spec.total_energy:.1f} J) on {args.workers} workers")
    # rounds alternate between this code and the baseline's (the machine's load changes
    # within minutes); each side keeps its best wall time
    ours: dict = {}
    b: dict = {}
    for _ in range(args.rounds):
        for name, refine in (("refined", True), ("plain", False)):
            sm = stability_map(spec, ks, betas, workers=args.workers, progress=False,
                               refine=refine)
            if name not in ours or sm.wall_time < ours[name].wall_time:
                ours[name] = sm
        if args.baseline_rev:
            for name, v in _baseline(args.baseline_rev, args.n).items():
                if name not in b or v["wall"] < b[name]["wall"]:
                    b[name] = v
    for name in ("refined", "plain"):
        print(_line(f"batched, {name}", ours[name]))
    r = ours["refined"]
    print(f"  refinement: {r.meta['refine_segments']} segments, "
          f"{r.meta.get('refine_certain', 0)} certain folds without continuation, "
          f"{r.meta['refined_points']} gaits added")
    if not args.no_stride_path:
        for name, refine in (("refined", True), ("plain", False)):
            sm = stability_map(StrideBySLIPSweep(), ks, betas, workers=args.workers,
                               progress=False, refine=refine)
            same = np.array_equal(sm.n_fixed, ours[name].n_fixed) and \
                sm.points == ours[name].points
            print(_line(f"single strides, {name}", sm) + f"  (same map: {same})")
    base = MAIN_BEFORE
    where = "MAIN_BEFORE (another run)"
    if args.baseline_rev:
        base = {k: v["wall"] for k, v in b.items()}
        where = f"revision {args.baseline_rev}, this run"
        for name in ("refined", "plain"):
            same = b[name]["n_fixed"] == ours[name].n_fixed.tolist()
            print(f"  {args.baseline_rev + ', ' + name:<22} {b[name]['wall']:7.2f} s wall  "
                  f"{b[name]['strides']:8d} strides, {b[name]['points']} fixed points, "
                  f"{b[name]['stable']} stable cells (same cells with gaits: {same})")
    for name in ("refined", "plain"):
        ratio = base[name] / ours[name].wall_time
        print(f"  speed-up {name:<8} {ratio:6.2f} x against {where} "
              f"(target >= {TARGET_RATIO:.0f} x: {'met' if ratio >= TARGET_RATIO else 'MISSED'})")

    # reference: 5 x 5 subset, serial, compiled vs scipy stride
    idx = np.linspace(0, args.n - 1, args.ref_n).round().astype(int)
    sub_k, sub_b = ks[idx], betas[idx]
    fast = stability_map(spec, sub_k, sub_b, workers=1, progress=False, continuation=False,
                         refine=False)
    t0 = time.perf_counter()
    ref = stability_map(ReferenceSweep(), sub_k, sub_b, workers=1, progress=False,
                        continuation=False, refine=False)
    print(f"{args.ref_n} x {args.ref_n} subset, serial (no seeding, no refinement):")
    print(f"  compiled stride  {fast.wall_time:8.3f} s  {fast.strides:7d} strides "
          f"(+ exact linearizations)")
    print(f"  scipy reference  {time.perf_counter() - t0:8.3f} s  {ref.strides:7d} strides "
          f"(finite-difference Jacobians)")
    print(f"  ratio            {ref.wall_time / fast.wall_time:8.1f} x map wall time")
    print(f"  same cells stable under both strides: {np.array_equal(fast.stable, ref.stable)}; "
          f"same fixed-point counts: {np.array_equal(fast.n_fixed, ref.n_fixed)}")


if __name__ == "__main__":
    main()
