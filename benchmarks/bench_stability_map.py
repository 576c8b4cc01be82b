"""Benchmark: a 100 x 100 SLIP stability map (k x beta at fixed energy) on 2 cores.

Prints the wall time and strides/s of the compiled map (edges refined by continuation)
and of the same map without the refinement, then the same map serially on
a 5 x 5 subset with the scipy reference stride (DOP853, rtol = atol = 1e-12, from
tests/reference_slip.py) in place of the compiled one, and the per-stride ratio.
Target: the 100 x 100 map in under 30 s.

    .venv/bin/python benchmarks/bench_stability_map.py [--n 100] [--workers 2]
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from slip_envs.analysis.sweeps import SLIPApexSweep, solve_cell, stability_map  # noqa: E402
from slip_envs.models.base import Stride  # noqa: E402

K_RANGE = (5_000.0, 40_000.0)  #: leg stiffness range [N/m]
BETA_RANGE_DEG = (50.0, 80.0)  #: touchdown angle range [deg]
TARGET_S = 30.0  #: wall-time target for the 100 x 100 map [s]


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

    def state_from_energy(self, y, energy):
        p = self.params
        ke = energy - p.m * p.g * y
        if not ke > 0:
            raise ValueError("energy too low")
        return np.array([y, math.sqrt(2 * ke / p.m)])

    def stride(self, state, action, *, ground=0.0, record=False):
        from reference_slip import reference_apex_stride

        p = self.params
        try:
            r = reference_apex_stride(np.asarray(state, float), float(action[0]), m=p.m, k=p.k,
                                      l0=p.l0, g=p.g, ground=ground)
        except (IndexError, ValueError):
            r = None
        if r is None:
            return Stride(np.full(2, np.nan), "fell", math.nan, math.nan)
        st, t_st, period = r
        if st[1] <= 0.0:  # MODELS.md "reversed"; the reference does not flag it itself
            return Stride(np.full(2, np.nan), "reversed", t_st, math.nan)
        return Stride(np.asarray(st), None, t_st, period - t_st)


class ReferenceSweep(SLIPApexSweep):
    """Same sweep, scipy reference stride, finite-difference Jacobians."""

    def model(self, r, c):
        from slip_envs.models.slip import SLIPParams

        return ReferenceSLIP(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="grid size n x n (default 100)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--ref-n", type=int, default=5, help="reference subset size (default 5)")
    args = ap.parse_args()

    spec = SLIPApexSweep()
    ks = np.linspace(*K_RANGE, args.n)
    betas = np.deg2rad(np.linspace(*BETA_RANGE_DEG, args.n))
    # warm the numba caches in this process and in workers (not timed)
    stability_map(spec, ks[:2], betas[:2], workers=args.workers, progress=False)
    sm = stability_map(spec, ks, betas, workers=args.workers, progress=False)
    s = sm.summary()
    print(f"SLIP stability map {args.n} x {args.n} (k {K_RANGE[0]:.0f}-{K_RANGE[1]:.0f} N/m, "
          f"beta {BETA_RANGE_DEG[0]:.0f}-{BETA_RANGE_DEG[1]:.0f} deg, E = {spec.total_energy:.1f} J)"
          f" on {args.workers} workers")
    print(f"  wall time        {sm.wall_time:8.2f} s   (target < {TARGET_S:.0f} s: "
          f"{'met' if sm.wall_time < TARGET_S else 'MISSED'})")
    print(f"  cells            {s['cells']:8d}   with gait {s['cells_with_gait']}, "
          f"stable {s['cells_stable']}, fixed points {s['fixed_points']}")
    print(f"  strides          {sm.strides:8d}   ({sm.strides / sm.wall_time:,.0f} strides/s wall, "
          f"{sm.strides / sm.cpu_time:,.0f} strides/s per worker)")
    print(f"  cells/s          {s['cells'] / sm.wall_time:8.1f}")
    # the same map without the continuation refinement of its edges, in the same run
    plain = stability_map(spec, ks, betas, workers=args.workers, progress=False, refine=False)
    p = plain.summary()
    print(f"  refinement       {sm.meta['refine_segments']:8d} segments continued, "
          f"{sm.meta['refined_points']} gaits added ({p['fixed_points']} -> {s['fixed_points']} "
          f"fixed points, {p['cells_with_gait']} -> {s['cells_with_gait']} cells with gait, "
          f"{p['cells_stable']} -> {s['cells_stable']} stable)")
    print(f"  without it       {plain.wall_time:8.2f} s wall: refinement costs "
          f"{sm.wall_time / plain.wall_time:.2f} x")

    # reference: 5 x 5 subset, serial, compiled vs scipy stride
    idx = np.linspace(0, args.n - 1, args.ref_n).round().astype(int)
    sub_k, sub_b = ks[idx], betas[idx]
    fast = stability_map(spec, sub_k, sub_b, workers=1, progress=False, continuation=False,
                         refine=False)
    ref = stability_map(ReferenceSweep(), sub_k, sub_b, workers=1, progress=False,
                        continuation=False, refine=False)
    print(f"{args.ref_n} x {args.ref_n} subset, serial (no seeding, no refinement):")
    print(f"  compiled stride  {fast.wall_time:8.3f} s  {fast.strides:7d} strides "
          f"(+ exact linearizations)")
    print(f"  scipy reference  {ref.wall_time:8.3f} s  {ref.strides:7d} strides "
          f"(finite-difference Jacobians)")
    print(f"  ratio            {ref.wall_time / fast.wall_time:8.1f} x map wall time")
    # the strides alone, on the same states
    states, actions, models = [], [], []
    for p in fast.points + ref.points:
        states.append(np.asarray(p["state"]))
        actions.append(np.asarray(p["action"]))
        models.append(p["row_value"])
    from slip_envs.models.slip import SLIP, SLIPParams

    fast_models = {k: SLIP(SLIPParams(m=spec.m, k=k, l0=spec.l0, g=spec.g)) for k in set(models)}
    ref_models = {k: ReferenceSLIP(SLIPParams(m=spec.m, k=k, l0=spec.l0, g=spec.g))
                  for k in set(models)}
    reps = 50
    t0 = time.perf_counter()
    for _ in range(reps):
        for x, u, k in zip(states, actions, models):
            fast_models[k].stride(x, u)
    t_fast = (time.perf_counter() - t0) / (reps * len(states))
    t0 = time.perf_counter()
    for x, u, k in zip(states, actions, models):
        ref_models[k].stride(x, u)
    t_ref = (time.perf_counter() - t0) / len(states)
    print(f"  one stride       compiled {1e6 * t_fast:.1f} us, scipy {1e6 * t_ref:.0f} us: "
          f"{t_ref / t_fast:,.0f} x")
    same_stable = np.array_equal(fast.stable, ref.stable)
    same_exist = np.array_equal(fast.n_fixed, ref.n_fixed)
    print(f"  same cells stable under both strides: {same_stable}; same fixed-point counts: "
          f"{same_exist}")
    if not same_exist:
        print("    fixed points per cell (compiled / reference):")
        print("    " + str(fast.n_fixed.tolist()) + " / " + str(ref.n_fixed.tolist()))
        # why: the residual of the reference's fixed points under the compiled stride,
        # and the compiled stride's energy error there (the sweep keeps residual <= 1e-9)
        for p in ref.points:
            i, j = p["row"], p["col"]
            if fast.n_fixed[i, j] == ref.n_fixed[i, j]:
                continue
            mdl = fast_models[p["row_value"]]
            x = np.asarray(p["state"])
            st = mdl.stride(x, np.asarray(p["action"]))
            if st.failure is not None:
                print(f"    k={p['row_value']:.0f} beta={math.degrees(p['col_value']):.1f}: "
                      f"compiled stride fails ({st.failure})")
                continue
            res = np.max(np.abs(st.state - x)) / max(1.0, np.max(np.abs(x)))
            de = mdl.energy(st.state) / mdl.energy(x) - 1.0
            print(f"    k={p['row_value']:.0f} N/m beta={math.degrees(p['col_value']):.1f} deg: "
                  f"compiled residual {res:.1e}, compiled energy error {de:.1e}")


if __name__ == "__main__":
    main()
