"""Benchmark: the analysis routines on stride_batch against the same routines stride by
stride (the model's batch hidden), in one run, with their results compared.

* basin_grid: SLIP, 30 x 30 starts (apex height x speed), up to 60 strides each;
* terrain_survival: SLIP, 200 seeds of rough ground, up to 100 strides each;
* max_step_height: SLIP, up and down;
* find_fixed_points: SLIP, 60 starts on the energy level;
* linearize: the spring hopper, finite differences (1 + 2n + 2m strides) x 200 states;
* the stability map of one row (100 touchdown angles) at k = 20 kN/m.

    .venv/bin/python benchmarks/bench_batch.py [--repeats 3]
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slip_envs.analysis.fixed_points import find_fixed_points
from slip_envs.analysis.linearize import linearize
from slip_envs.analysis.robustness import basin_grid, max_step_height, terrain_survival
from slip_envs.analysis.sweeps import SLIPApexSweep, solve_row
from slip_envs.models import SLIP
from slip_envs.models.hopper import HopperParams, SpringHopper


class LoopSLIP(SLIP):
    stride_batch = None  # the per-stride path


class LoopSpringHopper(SpringHopper):
    stride_batch = None


LoopSLIP.__name__ = "SLIP"


class LoopSweep(SLIPApexSweep):
    def model(self, r, c):
        from slip_envs.models.slip import SLIPParams

        return LoopSLIP(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))


def _best(fn, repeats):
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats (best of)")
    args = ap.parse_args()
    beta = [math.radians(68.0)]
    E = SLIP().energy([1.0, 5.0])
    fp = [p for p in find_fixed_points(SLIP(), [[0.98, 5.0], [1.02, 5.0]], beta, energy=E)
          if p.stable][0]
    hp = HopperParams(vertical="spring")
    hx, hu = SpringHopper(hp).nominal_state()
    H = hx + np.outer(np.linspace(-1, 1, 200), [0.1, 0.5, 0.05])
    starts = np.column_stack([np.linspace(0.9, 1.6, 60), np.full(60, 5.0)])
    cases = {
        "basin_grid 30x30": lambda m: basin_grid(
            m, fp.state, np.linspace(0.9, 1.2, 30), np.linspace(4.6, 5.6, 30), action=beta,
            n_strides=60).code.tolist(),
        "terrain 200 seeds": lambda m: terrain_survival(
            m, fp.state, action=beta, roughness=0.01, seeds=200, max_strides=100).strides.tolist(),
        "max_step_height": lambda m: vars(max_step_height(m, fp.state, action=beta, h_max=0.3)),
        "find_fixed_points 60": lambda m: [p.state.tolist() for p in find_fixed_points(
            m, starts, beta, energy=E)],
    }
    print(f"{'routine':<24} {'batch [s]':>10} {'strides [s]':>12} {'ratio':>7}  same")
    for name, fn in cases.items():
        tb, rb = _best(lambda: fn(SLIP()), args.repeats)
        tl, rl = _best(lambda: fn(LoopSLIP()), args.repeats)
        print(f"{name:<24} {tb:10.3f} {tl:12.3f} {tl / tb:7.2f}  {rb == rl}")
    hb, hl = SpringHopper(hp), LoopSpringHopper(hp)
    tb, jb = _best(lambda: [linearize(hb, x, hu, method="fd")[1] for x in H], args.repeats)
    tl, jl = _best(lambda: [linearize(hl, x, hu, method="fd")[1] for x in H], args.repeats)
    same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(jb, jl))
    print(f"{'fd linearize x200':<24} {tb:10.3f} {tl:12.3f} {tl / tb:7.2f}  {same}")
    cols = np.deg2rad(np.linspace(50.0, 80.0, 100))
    tb, rb = _best(lambda: solve_row(SLIPApexSweep(), 20_000.0, cols), args.repeats)
    tl, rl = _best(lambda: solve_row(LoopSweep(), 20_000.0, cols), args.repeats)
    same = all(len(a) == len(b) and all(np.array_equal(p.state, q.state) for p, q in zip(a, b))
               for a, b in zip(rb, rl))
    print(f"{'map row, 100 cells':<24} {tb:10.3f} {tl:12.3f} {tl / tb:7.2f}  {same}")


if __name__ == "__main__":
    main()
