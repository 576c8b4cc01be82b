"""Hopper stride speed, side by side with the scipy reference, in one run.

    .venv/bin/python benchmarks/bench_hopper.py [--inputs 200] [--reps 2000]

On one fixed set of liftoff states and foot placements (discrete pitch control):

- median µs per stride of ``Hopper.stride`` in ``impulse`` mode (closed form) and in
  ``spring`` mode (closed form + Newton liftoff, compiled with numba; warmed up first),
  and, for spring mode, of the raw compiled kernel;
- the same strides through the scipy ``solve_ivp`` DOP853 reference (rtol = atol =
  1e-12; the full ODE with events, from tests/test_hopper_model.py), fewer repetitions;
- their ratio and the largest relative difference of the next state.

Targets (issue 5): impulse <= 2 µs, spring <= 5 µs per stride (median).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the scipy reference lives there

from test_hopper_model import reference_impulse, reference_spring  # noqa: E402

from slip_envs.models.hopper import Hopper, HopperParams, _spring_stride  # noqa: E402

SEED = 20240605  # fixed inputs
REF_REPS = 1  # calls per input for the scipy reference (milliseconds each)
TARGET_US = {"impulse": 2.0, "spring": 5.0}


def make_inputs(mode: str, n: int, seed: int = SEED) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        th, om = rng.normal(0.0, 0.1), rng.normal(0.0, 0.5)  # rad, rad/s
        x = [th, om] if mode == "impulse" else [th, om, rng.uniform(0.5, 3.0)]  # ẏ [m/s]
        out.append((np.array(x), np.array([rng.normal(0.0, 0.02)])))  # Δx [m]
    return out


def per_input_us(fn, inputs, reps: int) -> list[float]:
    clock = time.perf_counter_ns
    res = []
    for args in inputs:
        t0 = clock()
        for _ in range(reps):
            fn(*args)
        res.append((clock() - t0) / reps / 1e3)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=200, help="number of (state, action) inputs")
    ap.add_argument("--reps", type=int, default=2000, help="model calls per input")
    ap.add_argument("--ref-inputs", type=int, default=40, help="inputs timed for scipy")
    args = ap.parse_args(argv)

    rows = []
    ok_all = True
    for mode in ("impulse", "spring"):
        p = HopperParams(vertical=mode, f=20.0)
        model = Hopper(p)
        inputs = make_inputs(mode, args.inputs)
        for x, u in inputs[:5]:  # warm up numba (compiled or cached) and the caches
            model.stride(x, u)
        t_model = statistics.median(per_input_us(model.stride, inputs, args.reps))
        t_kernel = float("nan")
        if mode == "spring":
            pars = (0.0, p.omega_n, p.zeta, p.g, p.f / p.m, p.m, p.I)

            def kernel(x, u):
                return _spring_stride(x[0], x[1], x[2], u[0], *pars)
            kin = [((float(x[0]), float(x[1]), float(x[2])), (float(u[0]),)) for x, u in inputs]
            t_kernel = statistics.median(per_input_us(kernel, kin, args.reps))
        ref_fn = ((lambda x, u: reference_impulse(p, x, u[0])) if mode == "impulse"
                  else (lambda x, u: reference_spring(p, x, u[0])[0]))
        sub = inputs[:args.ref_inputs]
        t_ref = statistics.median(per_input_us(ref_fn, sub, REF_REPS))
        diff = max(float(np.max(np.abs(model.stride(x, u).state - ref_fn(x, u))
                                / np.maximum(np.abs(ref_fn(x, u)), 1e-3))) for x, u in sub[:10])
        ok = t_model <= TARGET_US[mode]
        ok_all &= ok
        rows.append((mode, t_model, t_kernel, t_ref, t_ref / t_model, diff, TARGET_US[mode], ok))

    print(f"Hopper.stride vs scipy solve_ivp DOP853 (rtol=atol=1e-12), median µs per stride, "
          f"{args.inputs} inputs x {args.reps} calls (scipy: {args.ref_inputs} x {REF_REPS})")
    print(f"{'mode':<8} {'model µs':>9} {'kernel µs':>10} {'scipy µs':>10} {'ratio':>9} "
          f"{'max rel diff':>13} {'target µs':>10}  result")
    for mode, tm, tk, tr, ratio, diff, target, ok in rows:
        print(f"{mode:<8} {tm:>9.3f} {tk:>10.3f} {tr:>10.1f} {ratio:>8.0f}x {diff:>13.2e} "
              f"{target:>10.1f}  {'PASS' if ok else 'FAIL'}")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
