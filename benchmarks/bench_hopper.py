"""Hopper stride speed, side by side with the scipy reference, in one run.

    .venv/bin/python benchmarks/bench_hopper.py [--inputs 200] [--reps 2000] [--repeat 1]

On fixed sets of liftoff states and foot placements, for each vertical model
(``impulse``, ``spring``) and pitch control (``discrete``; ``continuous`` with
kp = 0.4 m/rad, kd = 0.05 m s/rad):

- median µs per stride of ``Hopper.stride`` (compiled with numba, warmed up first);
- the same strides through the scipy ``solve_ivp`` DOP853 reference (rtol = atol =
  1e-12, tests/reference_hopper.py), fewer of them;
- their ratio, and the largest error against the reference in the project's measure
  max_i |x_i − x_ref_i| / max(|x_ref_i|, unit_i);
- the stiff corner of spring mode with continuous control (large kd and fast landings),
  where a fixed-rate integrator's step count explodes: the slowest stride [µs];
- if the model has ``stride_batch`` (:class:`slip_envs.models.base.HasStrideBatch`): µs
  per row of one batch of --batch rows (on numba's threads and on one thread: on a
  machine shared with other jobs parallel threads wait for each other), against a
  Python loop over ``stride``.

``--repeat R`` runs every timing R times and keeps the best, ``--windows W`` splits each
input's calls into W short windows and keeps the best (both for a loaded machine).
Targets: impulse <= 2 µs, spring <= 5 µs per stride (median, discrete control).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numba
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the scipy reference lives there

from reference_hopper import reference_stride, rel_error  # noqa: E402

from slip_envs.models import Hopper, HopperParams  # noqa: E402
from slip_envs.models.base import HasStrideBatch  # noqa: E402

SEED = 20240605  # fixed inputs
GAINS = {"kp": 0.4, "kd": 0.05}  # continuous pitch control gains [m/rad, m s/rad]
STIFF_GAINS = {"kp": 3.0, "kd": 2.0}  # the stiff corner [m/rad, m s/rad]
TARGET_US = {("impulse", "discrete"): 2.0, ("spring", "discrete"): 5.0}


def make_inputs(mode: str, n: int, seed: int = SEED, v_range=(0.5, 3.0)
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        th, om = rng.normal(0.0, 0.1), rng.normal(0.0, 0.5)  # rad, rad/s
        x = [th, om] if mode == "impulse" else [th, om, rng.uniform(*v_range)]  # ẏ [m/s]
        out.append((np.array(x), np.array([rng.normal(0.0, 0.02)])))  # Δx [m]
    return out


def per_input_us(fn, inputs, reps: int, windows: int = 1) -> list[float]:
    """µs per call for each input: the best of ``windows`` timing windows of ``reps``
    calls (short windows, so that on a shared machine most of them run unpreempted)."""
    clock = time.perf_counter_ns
    res = []
    for args in inputs:
        best = float("inf")
        for _ in range(windows):
            t0 = clock()
            for _ in range(reps):
                fn(*args)
            best = min(best, (clock() - t0) / reps / 1e3)
        res.append(best)
    return res


def best_of(repeat: int, measure):
    return min(measure() for _ in range(repeat))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=200, help="number of (state, action) inputs")
    ap.add_argument("--reps", type=int, default=2000, help="model calls per input")
    ap.add_argument("--ref-inputs", type=int, default=40, help="inputs timed for scipy")
    ap.add_argument("--batch", type=int, default=4000, help="rows of the stride_batch timing")
    ap.add_argument("--repeat", type=int, default=1, help="repeat each timing, keep the best")
    ap.add_argument("--windows", type=int, default=1,
                    help="split each input's calls into this many windows, keep the best "
                         "(e.g. 10 on a loaded machine)")
    args = ap.parse_args(argv)

    rows, batch_rows = [], []
    ok_all = True
    for mode in ("impulse", "spring"):
        for control in ("discrete", "continuous"):
            gains = GAINS if control == "continuous" else {}
            p = HopperParams(vertical=mode, f=20.0, pitch_control=control, **gains)
            model = Hopper(p)
            inputs = make_inputs(mode, args.inputs)
            for x, u in inputs[:5]:  # warm up numba (compiled or cached)
                model.stride(x, u)
            reps = args.reps if control == "discrete" or mode == "impulse" else args.reps // 10
            t_model = best_of(args.repeat, lambda: statistics.median(
                per_input_us(model.stride, inputs, max(reps // args.windows, 1),
                             args.windows)))
            sub = inputs[:args.ref_inputs]

            def ref_fn(x, u, p=p):
                return reference_stride(p, x, float(u[0]))
            t_ref = statistics.median(per_input_us(ref_fn, sub, 1))
            err = max(rel_error(p, model.stride(x, u).state, ref_fn(x, u).state)
                      for x, u in sub)
            target = TARGET_US.get((mode, control), float("nan"))
            ok = not t_model > target
            ok_all &= ok
            rows.append((mode, control, t_model, t_ref, t_ref / t_model, err, target, ok))
            if isinstance(model, HasStrideBatch):
                X = np.array([x for x, _ in make_inputs(mode, args.batch)])
                U = np.array([u for _, u in make_inputs(mode, args.batch)])
                model.stride_batch(X[:4], U[:4])  # warm up

                def t_batch():
                    t0 = time.perf_counter_ns()
                    model.stride_batch(X, U)
                    return (time.perf_counter_ns() - t0) / len(X) / 1e3
                tb = best_of(max(args.repeat, 3), t_batch)
                threads = numba.get_num_threads()
                numba.set_num_threads(1)  # the kernel alone, free of thread contention
                tb1 = best_of(max(args.repeat, 3), t_batch)
                numba.set_num_threads(threads)
                n_loop = min(len(X), 500)
                loop = [(X[i], U[i]) for i in range(n_loop)]
                tl = best_of(args.repeat, lambda: sum(per_input_us(model.stride, loop, 1))
                             / n_loop)
                batch_rows.append((mode, control, tb, tb1, tl))

    # the stiff corner: spring mode, continuous control with large gains, fast landings
    p = HopperParams(vertical="spring", f=50.0, pitch_control="continuous", **STIFF_GAINS)
    model = Hopper(p)
    stiff = make_inputs("spring", 20, v_range=(5.0, 20.0))
    model.stride(*stiff[0])
    # each stride timed alone: best of 3 calls, so that a time slice lost to another
    # process on a shared machine is not counted
    t_stiff = [min(per_input_us(model.stride, [xu], 1)[0] for _ in range(3)) for xu in stiff]
    outcomes = {}
    for x, u in stiff:
        outcomes[str(model.stride(x, u).failure)] = outcomes.get(
            str(model.stride(x, u).failure), 0) + 1

    print(f"Hopper.stride vs scipy solve_ivp DOP853 (rtol=atol=1e-12), median µs per stride, "
          f"{args.inputs} inputs x {args.reps} calls (continuous spring: x {args.reps // 10}; "
          f"scipy: {args.ref_inputs} x 1), best of {args.repeat} runs and {args.windows} "
          f"windows")
    print(f"{'mode':<8} {'pitch':<11} {'model µs':>9} {'scipy µs':>10} {'ratio':>9} "
          f"{'max error':>10} {'target µs':>10}  result")
    for mode, control, tm, tr, ratio, err, target, ok in rows:
        print(f"{mode:<8} {control:<11} {tm:>9.3f} {tr:>10.1f} {ratio:>8.0f}x {err:>10.2e} "
              f"{target:>10.1f}  {'PASS' if ok else 'FAIL'}")
    print(f"stiff corner (spring, continuous, kp = {STIFF_GAINS['kp']}, kd = "
          f"{STIFF_GAINS['kd']}, f = 50 N, ẏ in [5, 20] m/s, 20 strides): slowest "
          f"{max(t_stiff):.1f} µs, median {statistics.median(t_stiff):.1f} µs; outcomes "
          f"{outcomes}")
    if batch_rows:
        print(f"stride_batch, {args.batch} rows in one call (numba prange on "
              f"{numba.get_num_threads()} threads, and on 1) vs a Python loop over stride, "
              f"µs per row")
        print(f"{'mode':<8} {'pitch':<11} {'batch µs':>9} {'1 thread':>9} {'loop µs':>9} "
              f"{'loop/batch':>11} {'loop/1 thread':>14}")
        for mode, control, tb, tb1, tl in batch_rows:
            print(f"{mode:<8} {control:<11} {tb:>9.3f} {tb1:>9.3f} {tl:>9.3f} {tl / tb:>10.1f}x "
                  f"{tl / tb1:>13.1f}x")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
