"""SLIPPER stride speed, side by side with the scipy reference, in one run.

    .venv/bin/python benchmarks/bench_slipper.py [--inputs 100] [--env-steps 50000]

On one fixed set of apex states and actions near the default SLIPPER-v0 gait (the
source's configuration at human scale with the P law on the pitch rate, ~7 m/s), all
strides that succeed in both implementations:

- median µs per stride of ``SLIPPER.stride`` (numba warmed up first; each input timed over
  a loop of calls with ``time.perf_counter_ns``), and of the raw compiled kernel; the
  median number of stance integrator steps (order-12 GBS steps, the liftoff iterations
  included);
- the same for the scipy reference (``solve_ivp`` DOP853, rtol = atol = 1e-12, on the
  lambdified sympy equations: tests/test_slipper_eom_generated.py), with fewer
  repetitions; their ratio and the largest relative difference of the next apex;
- the passive runner (hip_mode "none") and ``SLIPPERTouchdown`` on the source's
  dimensionless system (the hip-velocity section, the source's);
- ``stride_batch`` (one parallel compiled call, numba prange) against a loop of ``stride``
  on the same rows, µs per stride and the speed-up;
- env steps per second through ``gym.make("slip_envs/SLIPPER-v0")``.

Target (issue 6): SLIPPER.stride <= 15 µs median.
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

import gymnasium as gym  # noqa: E402
import numba  # noqa: E402

import slip_envs  # noqa: E402,F401  (registers the ids)
from slip_envs.envs.slipper import (  # noqa: E402
    DEFAULT_GAIT_ACTION,
    DEFAULT_GAIT_STATE,
    DEFAULT_PARAMS,
)
from slip_envs.models import SLIPPER, SLIPPERParams, SLIPPERTouchdown  # noqa: E402
from slip_envs.models import _slipper_kernel as kernel  # noqa: E402
from reference_slipper import reference_apex_stride, rel_error  # noqa: E402

SEED = 20240606  # fixed inputs
MODEL_REPS = 200  # calls per input for the compiled model
REF_REPS = 1  # calls per input for the scipy reference (about 10 ms each)
TARGET_STRIDE_US = 15.0  # [µs], issue 6


def make_inputs(model: SLIPPER, n: int, seed: int = SEED) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (apex state, action) pairs near the default gait that complete a stride."""
    rng = np.random.default_rng(seed)
    x0 = np.asarray(DEFAULT_GAIT_STATE)
    u0 = np.asarray(DEFAULT_GAIT_ACTION)[: len(model.action_names)]
    out = []
    while len(out) < n:
        x = (x0 * (1 + rng.uniform(-0.05, 0.05, 4))
             + np.array([0, 0, 0.05, 0.2]) * rng.uniform(-1, 1, 4))
        u = u0 + np.array([0.03, 0.1])[: u0.size] * rng.uniform(-1, 1, u0.size)
        if model.stride(x, u).failure is None:
            out.append((x, u))
    return out


def time_us(fn, args_list, reps: int) -> list[float]:
    """Per input: mean µs per call of fn(*args) over ``reps`` back-to-back calls."""
    clock = time.perf_counter_ns
    per = []
    for args in args_list:
        t0 = clock()
        for _ in range(reps):
            fn(*args)
        per.append((clock() - t0) / reps / 1e3)
    return per


def bench_model(name: str, model: SLIPPER, n: int) -> float:
    inputs = make_inputs(model, n)
    p = model.params
    for x, u in inputs[:3]:
        model.stride(x, u)  # warm up
    med = statistics.median(time_us(model.stride, inputs, MODEL_REPS))
    flat = np.empty(kernel.RESULT_DTYPE.itemsize // 8)
    rec = np.empty((0, kernel.N_REC))
    kern = [(model._cfg, x, u, 0.0, flat, rec, False) for x, u in inputs]
    kmed = statistics.median(time_us(kernel.stride_one, kern, MODEL_REPS))
    ref_inputs = inputs[: max(1, n // 5)]
    rmed = statistics.median(time_us(lambda x, u: reference_apex_stride(p, x, u), ref_inputs,
                                     REF_REPS))
    diff = max(rel_error(p, model.stride(x, u).state, reference_apex_stride(p, x, u)["state"])
               for x, u in ref_inputs)
    steps = statistics.median(model.stride(x, u).info["steps"] for x, u in inputs)
    print(f"{name:<38} {med:9.2f} {kmed:9.2f} {steps:5.0f} {rmed:11.1f} {rmed / med:8.0f}x "
          f"{diff:10.1e}")
    return med


def bench_batch(name: str, model, states: np.ndarray, actions: np.ndarray) -> None:
    """stride_batch vs a loop of stride on the same N rows (warmed up)."""
    model.stride_batch(states[:2], actions[:2])
    model.stride(states[0], actions[0])
    t0 = time.perf_counter()
    b = model.stride_batch(states, actions)
    t_batch = time.perf_counter() - t0
    t0 = time.perf_counter()
    for x, u in zip(states, actions):
        model.stride(x, u)
    t_loop = time.perf_counter() - t0
    n = len(states)
    print(f"{name:<38} batch {t_batch / n * 1e6:7.2f} µs/stride, loop {t_loop / n * 1e6:7.2f} "
          f"µs/stride, speed-up {t_loop / t_batch:5.1f}x ({n} rows, {int(b.ok.sum())} ok, "
          f"numba threads {numba.get_num_threads()})")


def bench_touchdown(n: int) -> float:
    p = SLIPPERParams.source(k_tilde=9.0, hip_mode="p", pitch_rate_action=True)
    model = SLIPPERTouchdown(p, speed=1.0, velocity="hip")
    rng = np.random.default_rng(SEED)
    inputs = []
    while len(inputs) < n:
        x = np.array([0.145, 0.0, 0.0134]) + rng.uniform(-1, 1, 3) * np.array([0.02, 0.05, 0.05])
        u = np.array([math.radians(66.0), -0.025])
        if model.stride(x, u).failure is None:
            inputs.append((x, u))
    model.stride(*inputs[0])
    return statistics.median(time_us(model.stride, inputs, MODEL_REPS))


def bench_env(n_steps: int) -> float:
    env = gym.make("slip_envs/SLIPPER-v0")
    a = np.asarray(DEFAULT_GAIT_ACTION, np.float32)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for i in range(n_steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=i)
    return n_steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100, help="inputs per model (default 100)")
    ap.add_argument("--env-steps", type=int, default=50_000, help="env steps (default 50000)")
    ap.add_argument("--batch", type=int, default=20_000, help="stride_batch rows (default 20000)")
    args = ap.parse_args(argv)
    print(f"{'model':<38} {'stride µs':>9} {'kernel µs':>9} {'steps':>5} {'scipy ref µs':>11} "
          f"{'ratio':>9} {'max rel':>10}")
    med = bench_model("SLIPPER-v0 default (P law, 2 actions)", SLIPPER(DEFAULT_PARAMS),
                      args.inputs)
    bench_model("SLIPPER passive (hip_mode none)", SLIPPER(SLIPPERParams()), args.inputs)
    td = bench_touchdown(args.inputs)
    print(f"SLIPPERTouchdown (source units, P law): {td:.2f} µs median per stride")
    rng = np.random.default_rng(SEED)
    x0 = np.asarray(DEFAULT_GAIT_STATE)
    states = x0 * (1 + rng.uniform(-0.05, 0.05, (args.batch, 4)))
    actions = np.tile(np.asarray(DEFAULT_GAIT_ACTION), (args.batch, 1))
    bench_batch("stride_batch SLIPPER-v0 default", SLIPPER(DEFAULT_PARAMS), states, actions)
    td_model = SLIPPERTouchdown(SLIPPERParams.source(k_tilde=9.0, hip_mode="p",
                                                     pitch_rate_action=True), speed=1.0)
    td_states = np.array([0.145, 0.0, 0.0134]) + rng.uniform(-1, 1, (args.batch, 3)) * 0.02
    td_actions = np.tile([math.radians(66.0), -0.025], (args.batch, 1))
    bench_batch("stride_batch SLIPPERTouchdown (hip)", td_model, td_states, td_actions)
    sps = bench_env(args.env_steps)
    print(f"env steps/s through gym.make('slip_envs/SLIPPER-v0'): {sps:,.0f}")
    ok = med <= TARGET_STRIDE_US
    print(f"target: SLIPPER.stride <= {TARGET_STRIDE_US:g} µs median: "
          f"{'met' if ok else 'NOT met'} ({med:.2f} µs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
