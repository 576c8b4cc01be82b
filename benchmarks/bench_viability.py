"""Benchmark: SLIP's viability kernel on a 200 x 200 grid (apex height x touchdown
angle) at one energy, on 2 cores.

Prints the wall time (best of --repeats, after a warm-up) and strides/s of the kernel
(all 201 x 200 vertex strides in one stride_batch call, on numba's threads, then the
kernel iteration), the same on one thread, and beside them the strides/s of the scipy
reference stride (DOP853 at rtol = atol = 1e-12, tests/reference_slip.py) timed on a
small sample of the same vertices in the same run. Target: under 10 s.

    .venv/bin/python benchmarks/bench_viability.py [--n 200] [--ref-sample 20]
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

from slip_envs.analysis.engines import numba_threads  # noqa: E402
from slip_envs.analysis.viability import slip_grid, slip_viability  # noqa: E402
from slip_envs.models.slip import SLIP  # noqa: E402

TARGET_S = 10.0  #: wall-time target of the 200 x 200 kernel [s]


def _best(fn, repeats):
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="apex heights and angles (default 200)")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats (best of)")
    ap.add_argument("--ref-sample", type=int, default=20, help="reference strides timed")
    args = ap.parse_args()

    slip_viability(n_states=8, n_actions=8)  # warm the compiled kernels (not timed)
    t2, res = _best(lambda: slip_viability(n_states=args.n, n_actions=args.n), args.repeats)
    with numba_threads(1):
        t1, _ = _best(lambda: slip_viability(n_states=args.n, n_actions=args.n), args.repeats)
    s = res.summary()
    lo, hi = (math.degrees(v) for v in s["safe_action_span"])
    print(f"SLIP viability kernel {args.n} x {args.n} (apex height x beta), "
          f"E = {res.meta['energy']:.1f} J, k = {res.meta['params']['k']:.0f} N/m")
    print(f"  wall time         {t2:8.3f} s on numba's threads   (target < {TARGET_S:.0f} s: "
          f"{'met' if t2 < TARGET_S else 'MISSED'})")
    print(f"  one thread        {t1:8.3f} s")
    print(f"  strides           {s['strides']:8d}   ({s['strides'] / t2:,.0f} strides/s; "
          f"one thread {s['strides'] / t1:,.0f})")
    print(f"  kernel            {s['kernel_cells']:8d} of {s['cells']} cells, "
          f"{s['iterations']} iterations; safe beta {lo:.2f}..{hi:.2f} deg, "
          f"{s['safe_pairs']} safe pairs")

    # the scipy reference on a sample of the same vertex strides
    from reference_slip import reference_apex

    model = SLIP()
    grid = slip_grid(model, res.meta["energy"], res.grid.edges[0])
    rng = np.random.default_rng(0)
    ys = rng.choice(res.grid.edges[0], args.ref_sample)
    betas = rng.choice(res.actions, args.ref_sample)
    states = grid.to_states(ys[:, None])
    p = model.params
    t0 = time.perf_counter()
    for x, b in zip(states, betas):
        reference_apex(x, float(b), m=p.m, k=p.k, l0=p.l0, g=p.g)
    t_ref = (time.perf_counter() - t0) / args.ref_sample
    reps = 50
    t0 = time.perf_counter()
    for _ in range(reps):
        for x, b in zip(states, betas):
            model.stride(x, [b])
    t_one = (time.perf_counter() - t0) / (reps * args.ref_sample)
    print(f"  scipy reference   {1 / t_ref:8.0f} strides/s on {args.ref_sample} of the vertices; "
          f"the kernel's batch {s['strides'] / t2 * t_ref:,.0f} x faster, single compiled "
          f"strides on the same sample {1 / t_one:,.0f} strides/s ({t_ref / t_one:,.0f} x)")
    print(f"  the whole kernel with the reference stride would take ~{s['strides'] * t_ref:,.0f} s")


if __name__ == "__main__":
    main()
