"""Stride and env speed, side by side with the scipy reference, in one run.

    .venv/bin/python benchmarks/bench_stride.py [--inputs 200] [--env-steps 200000] [--profile]

On one fixed set of apex states and touchdown angles near the default gait (human
runner, 1 m apex at 5 m/s), all strides that succeed in both implementations:

- median µs per stride of ``SLIP.stride`` (numba warmed up first; each input timed over
  a loop of many calls with ``time.perf_counter_ns``), and of the raw compiled kernel;
- the same for the scipy ``solve_ivp`` DOP853 reference (rtol = atol = 1e-12,
  tests/reference_slip.py), with fewer repetitions;
- their ratio and the largest relative difference of the next apex state;
- median µs per stride of ``SLIPTouchdown.stride`` on the same strides, expressed on
  the touchdown section;
- env steps per second through ``gym.make("slip_envs/SLIP-v0")`` (the wrappers
  TimeLimit, OrderEnforcing, PassiveEnvChecker included) and on the unwrapped env.

Targets (issue 2): model.stride <= 5 µs median, >= 250x faster than the reference,
>= 50,000 env steps/s through gym.make. ``--profile`` prints a cProfile of the env loop.
"""
from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the scipy reference lives there

import gymnasium as gym  # noqa: E402

import slip_envs  # noqa: E402,F401  (registers the ids)
from reference_slip import reference_apex_stride  # noqa: E402
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown  # noqa: E402

DEG = math.pi / 180.0  # one degree [rad]
SEED = 20240602  # fixed inputs
MODEL_REPS = 300  # calls per input for the compiled model
REF_REPS = 2  # calls per input for the scipy reference (about 1 ms each)
BETA_ENV = 1.1596314  # rad: the fixed point of apex (1 m, 5 m/s), 66.44°
TARGET_STRIDE_US = 5.0
TARGET_RATIO = 250.0
TARGET_ENV_SPS = 50_000.0


def make_inputs(model: SLIP, n: int, seed: int = SEED) -> list[tuple[np.ndarray, float]]:
    """n (apex state, beta) pairs near the default gait whose strides succeed in both the
    model and the reference (so both are timed on complete strides)."""
    rng = np.random.default_rng(seed)
    p = model.params
    out = []
    while len(out) < n:
        state = np.array([rng.uniform(0.95, 1.10), rng.uniform(4.5, 5.5)])  # m, m/s
        beta = rng.uniform(62.0, 72.0) * DEG
        if model.stride(state, np.array([beta])).failure is not None:
            continue
        if reference_apex_stride(state, beta, p.m, p.k, p.l0, p.g) is None:
            continue
        out.append((state, beta))
    return out


def time_calls_us(fn, args_list, reps: int) -> list[float]:
    """Per input: mean µs per call of ``fn(*args)`` over ``reps`` back-to-back calls.
    ``fn`` may be a list (one callable per input)."""
    per_input = []
    clock = time.perf_counter_ns
    fns = fn if isinstance(fn, list) else [fn] * len(args_list)
    for fn, args in zip(fns, args_list):
        t0 = clock()
        for _ in range(reps):
            fn(*args)
        per_input.append((clock() - t0) / reps / 1e3)
    return per_input


def touchdown_inputs(p: SLIPParams, inputs):
    """The same strides on the touchdown section: (model at that touchdown speed, delta,
    beta), kept where the touchdown-to-touchdown stride succeeds (it also needs the
    *next* touchdown, so fewer inputs qualify)."""
    out = []
    for state, beta in inputs:
        y, vx = state
        vy = math.sqrt(2.0 * p.g * (y - p.l0 * math.sin(beta)))  # downward speed [m/s]
        model = SLIPTouchdown(p, speed=math.hypot(vx, vy))
        delta = math.atan2(vy, vx)
        if model.stride(np.array([delta]), np.array([beta])).failure is None:
            out.append((model, np.array([delta]), np.array([beta])))
    return out


def env_steps_per_second(env, n_steps: int) -> tuple[float, int]:
    action = np.array([BETA_ENV], dtype=np.float32)
    env.reset(seed=0)
    resets = 0
    step = env.step
    t0 = time.perf_counter()
    for _ in range(n_steps):
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            env.reset()
            resets += 1
    return n_steps / (time.perf_counter() - t0), resets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=200, help="number of (state, beta) inputs")
    ap.add_argument("--env-steps", type=int, default=200_000, help="env steps to time")
    ap.add_argument("--profile", action="store_true", help="cProfile the gym.make env loop")
    args = ap.parse_args()

    params = SLIPParams()
    model = SLIP(params)
    inputs = make_inputs(model, args.inputs)

    # warm up numba (compile or load the cache) and the caches of the CPU
    for state, beta in inputs:
        model.stride(state, np.array([beta]))

    # --- accuracy on the same inputs ---------------------------------------------
    max_rel = 0.0
    for state, beta in inputs:
        ours = model.stride(state, np.array([beta])).state
        ref = reference_apex_stride(state, beta, params.m, params.k, params.l0, params.g)[0]
        max_rel = max(max_rel, float(np.max(np.abs(ours - ref) / np.abs(ref))))

    # --- timing --------------------------------------------------------------------
    model_args = [(state, np.array([beta])) for state, beta in inputs]
    t_model = time_calls_us(model.stride, model_args, MODEL_REPS)

    kernel = getattr(sys.modules[SLIP.__module__], "_apex_stride", None)
    t_kernel = None
    if kernel is not None:
        kargs = [(float(s[0]), float(s[1]), b, 0.0, model._w2, model._l0, model._g,
                  model._h, model._t_cap) for s, b in inputs]
        try:
            kernel(*kargs[0])
            t_kernel = time_calls_us(kernel, kargs, MODEL_REPS)
        except TypeError:  # the private kernel's signature changed: skip this row
            t_kernel = None

    ref_args = [(state, beta, params.m, params.k, params.l0, params.g) for state, beta in inputs]
    t_ref = time_calls_us(reference_apex_stride, ref_args, REF_REPS)

    td = touchdown_inputs(params, inputs)
    t_td = time_calls_us([m_td.stride for m_td, _, _ in td], [(d, b) for _, d, b in td],
                         MODEL_REPS)

    env = gym.make("slip_envs/SLIP-v0")
    env_steps_per_second(env, 2_000)  # warm-up
    sps, resets = env_steps_per_second(env, args.env_steps)
    raw = gym.make("slip_envs/SLIP-v0").unwrapped
    sps_raw, _ = env_steps_per_second(raw, args.env_steps // 4)

    med_model = statistics.median(t_model)
    med_ref = statistics.median(t_ref)
    ratio = med_ref / med_model

    def ok(flag: bool) -> str:
        return "ok" if flag else "MISSED"

    rows = [
        ("SLIP.stride (apex section)", f"{med_model:10.2f} µs", f"{MODEL_REPS} x {len(inputs)}",
         f"<= {TARGET_STRIDE_US:g} µs  {ok(med_model <= TARGET_STRIDE_US)}"),
    ]
    if t_kernel is not None:
        rows.append(("  compiled kernel alone", f"{statistics.median(t_kernel):10.2f} µs",
                     f"{MODEL_REPS} x {len(inputs)}", "(no Python wrapper)"))
    rows += [
        ("scipy DOP853 reference", f"{med_ref:10.1f} µs", f"{REF_REPS} x {len(inputs)}", ""),
        ("ratio reference / model", f"{ratio:10.0f} x", "",
         f">= {TARGET_RATIO:g} x  {ok(ratio >= TARGET_RATIO)}"),
        ("max rel. diff. of next apex", f"{max_rel:10.1e}", f"{len(inputs)} inputs",
         f"<= 1e-9  {ok(max_rel <= 1e-9)}"),
        ("SLIPTouchdown.stride", f"{statistics.median(t_td):10.2f} µs",
         f"{MODEL_REPS} x {len(td)}", ""),
        ("env steps/s via gym.make", f"{sps:10,.0f} /s", f"{args.env_steps:,} steps",
         f">= {TARGET_ENV_SPS:,.0f}/s  {ok(sps >= TARGET_ENV_SPS)}"),
        ("env steps/s unwrapped", f"{sps_raw:10,.0f} /s", f"{args.env_steps // 4:,} steps", ""),
    ]
    print(f"SLIP stride benchmark: {len(inputs)} apex states y in [0.95, 1.10] m, "
          f"vx in [4.5, 5.5] m/s, beta in [62, 72] deg; m={params.m:g} kg, k={params.k:g} N/m, "
          f"l0={params.l0:g} m")
    print(f"env loop: fixed beta = {BETA_ENV} rad, default reset noise; "
          f"{resets} resets on termination/truncation")
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    header = ("quantity", "median", "calls", "target")
    widths = [max(w, len(h)) for w, h in zip(widths, header)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths))
    print(line)
    print("-" * len(line))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))

    if args.profile or sps < TARGET_ENV_SPS:
        print("\ncProfile of the gym.make env loop (top 15 by total time):")
        prof = cProfile.Profile()
        prof.enable()
        env_steps_per_second(env, 50_000)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
