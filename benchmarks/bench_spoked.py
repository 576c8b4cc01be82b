"""Flywheel SLIP and spoked-runner stride speed beside SLIP and the scipy reference.

    .venv/bin/python benchmarks/bench_spoked.py [--inputs 40] [--reps 300] [--rounds 7]

On one fixed set of inputs near each model's default gait (strides that succeed):

- median µs per stride of ``SLIP().stride`` at its default gait (apex near (1 m, 5 m/s),
  β = 68°), of ``FlywheelSLIP().stride`` (same apexes, β, spin near the matched one)
  and of ``SpokedRunner().stride`` (liftoff states near its nominal gait, κ = 1);
  numba warmed up first; the three are timed in interleaved rounds (best round kept)
  so that the load of a shared machine affects them alike;
- the scipy reference (tests/reference_spoked.py, DOP853 at rtol = atol = 1e-12 with
  event refinement) on a few of the same inputs, and its ratio to each model;
- ``stride_batch`` per stride on all inputs at once (serial kernel) and on 4096 rows
  (numba prange threads; on a loaded machine the threads may not get cores);
- the largest relative difference from the reference of the next section state.

Target (issue 13): the flywheel stride costs at most 1.5x the SLIP stride.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the scipy reference lives there

import reference_spoked as ref  # noqa: E402
from slip_envs.models import SLIP  # noqa: E402
from slip_envs.models.flywheel import FlywheelSLIP  # noqa: E402
from slip_envs.models.spoked import SpokedRunner  # noqa: E402

DEG = math.pi / 180.0  #: one degree [rad]
SEED = 20240613  #: fixed inputs
BETA = 68.0 * DEG  #: touchdown angle of the default gait [rad]
REF_INPUTS = 4  #: inputs timed with the (slow) reference
BATCH_LARGE = 4096  #: rows of the large (threaded) batch
TARGET_RATIO = 1.5  #: flywheel stride / SLIP stride


def make_inputs(n: int, seed: int = SEED):
    """n apex states for SLIP and the flywheel SLIP, and n liftoff states for the spoked
    runner, all near the default gaits and all succeeding."""
    rng = np.random.default_rng(seed)
    fly = FlywheelSLIP()
    spk = SpokedRunner()
    x_spk, _ = spk.nominal_state()
    apex, lift = [], []
    while len(apex) < n:
        y, vx = rng.uniform(0.95, 1.05), rng.uniform(4.7, 5.3)
        om = fly.matched_spin(np.array([y, vx, 0.0]), BETA) * rng.uniform(0.9, 1.1)
        x = np.array([y, vx, om])
        if fly.stride(x, [BETA]).ok and SLIP().stride(x[:2], [BETA]).ok:
            apex.append(x)
    while len(lift) < n:
        x = x_spk * (1.0 + rng.uniform(-0.01, 0.01, 3))
        if spk.stride(x, [1.0]).ok:
            lift.append(x)
    return apex, lift


def per_call_us(fn, inputs, reps: int) -> float:
    """Median over inputs of the mean µs per call of ``fn(x)`` over ``reps`` calls."""
    out = []
    for x in inputs:
        t0 = time.perf_counter_ns()
        for _ in range(reps):
            fn(x)
        out.append((time.perf_counter_ns() - t0) / reps / 1e3)
    return statistics.median(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", type=int, default=40, help="inputs per model (default 40)")
    ap.add_argument("--reps", type=int, default=300, help="calls per input (default 300)")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default 7)")
    args = ap.parse_args(argv)
    slip, fly, spk = SLIP(), FlywheelSLIP(), SpokedRunner()
    apex, lift = make_inputs(args.inputs)
    b = np.array([BETA])
    k1 = np.array([1.0])
    apex2 = [x[:2].copy() for x in apex]
    cases = {
        "SLIP().stride": (lambda x: slip.stride(x, b), apex2),
        "FlywheelSLIP().stride": (lambda x: fly.stride(x, b), apex),
        "SpokedRunner().stride": (lambda x: spk.stride(x, k1), lift),
    }
    for fn, xs in cases.values():  # warm-up (compilation, caches)
        for x in xs[:3]:
            fn(x)
    best = {k: math.inf for k in cases}
    for _ in range(args.rounds):
        for k, (fn, xs) in cases.items():
            best[k] = min(best[k], per_call_us(fn, xs, args.reps))
    # batch: the inputs as one small batch (serial kernel) and tiled to BATCH_LARGE rows
    # (prange threads)
    batch = {}
    for name, model, xs, u in (("FlywheelSLIP", fly, apex, BETA), ("SpokedRunner", spk, lift, 1.0)):
        for n in (len(xs), BATCH_LARGE):
            S = np.resize(np.array(xs), (n, 3))
            A = np.full((n, 1), u)
            model.stride_batch(S, A)  # compile / warm
            t_best = math.inf
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                model.stride_batch(S, A)
                t_best = min(t_best, time.perf_counter() - t0)
            batch[(name, n)] = t_best / n * 1e6
    # reference
    pf = ref.Phys(m=fly.params.m, k=fly.params.k, l0=fly.params.l0, g=fly.params.g,
                  r_g=fly.params.r_g)
    ps = ref.Phys(m=spk.params.m, k=spk.params.k, l0=spk.params.l0, g=spk.params.g,
                  r_g=spk.params.r_g, d=spk.params.d)
    units = (1.0, math.sqrt(9.81), math.sqrt(9.81))
    t_ref_f, t_ref_s, err_f, err_s = [], [], 0.0, 0.0
    for x in apex[:REF_INPUTS]:
        t0 = time.perf_counter()
        out, nxt, *_ = ref.flywheel_apex_stride(tuple(x), BETA, pf)
        t_ref_f.append((time.perf_counter() - t0) * 1e6)
        s = fly.stride(x, b)
        err_f = max(err_f, max(abs(a - c) / max(abs(c), u) for a, c, u in zip(s.state, nxt, units)))
    for x in lift[:REF_INPUTS]:
        t0 = time.perf_counter()
        out, nxt, *_ = ref.spoked_stride(tuple(x), 1.0, ps)
        t_ref_s.append((time.perf_counter() - t0) * 1e6)
        s = spk.stride(x, k1)
        err_s = max(err_s, max(abs(a - c) / max(abs(c), u) for a, c, u in zip(s.state, nxt, units)))
    rf, rs = statistics.median(t_ref_f), statistics.median(t_ref_s)
    s_slip = best["SLIP().stride"]
    s_fly = best["FlywheelSLIP().stride"]
    s_spk = best["SpokedRunner().stride"]
    print(f"inputs {args.inputs} per model, {args.reps} calls each, best of {args.rounds} "
          f"interleaved rounds")
    print(f"{'':32s}{'µs/stride':>11s}{'/ SLIP':>9s}{'ref / it':>10s}")
    print(f"{'SLIP().stride':32s}{s_slip:11.2f}{1.0:9.2f}{'':>10s}")
    print(f"{'FlywheelSLIP().stride':32s}{s_fly:11.2f}{s_fly / s_slip:9.2f}{rf / s_fly:10.0f}")
    print(f"{'SpokedRunner().stride':32s}{s_spk:11.2f}{s_spk / s_slip:9.2f}{rs / s_spk:10.0f}")
    for (name, n), us in batch.items():
        label = f"{name}.stride_batch N={n}"
        print(f"{label:32s}{us:11.2f}{us / s_slip:9.2f}")
    print(f"scipy reference: flywheel {rf / 1e3:.1f} ms, spoked {rs / 1e3:.1f} ms per stride; "
          f"max relative state difference: flywheel {err_f:.1e}, spoked {err_s:.1e}")
    ok = s_fly / s_slip <= TARGET_RATIO
    print(f"target flywheel/SLIP <= {TARGET_RATIO}: {'met' if ok else 'NOT met'} "
          f"({s_fly / s_slip:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
