"""Stride and env speed, side by side with the scipy reference, in one run.

    .venv/bin/python benchmarks/bench_stride.py [--inputs 200] [--rounds 5]
                                                [--env-steps 200000] [--profile]

On one fixed set of apex states and touchdown angles near the default gait (human
runner, 1 m apex at 5 m/s), all strides that succeed in both implementations:

- ``SLIP.stride`` at the default gait (apex (1 m, 5 m/s), beta = BETA_ENV) and the median
  over the inputs (µs per stride, each input timed over a loop of many calls);
- the compiled kernel alone (``_slip_kernels.apex_stride_arrays`` with its arguments
  ready), and the ratio stride / kernel (target <= 1.3: the Python wrapper's share);
- the scipy ``solve_ivp`` DOP853 reference (rtol = atol = 1e-12, tests/reference_slip.py)
  and the ratio reference / model, with the largest relative difference of the apex;
- ``SLIPTouchdown.stride`` on the same strides, expressed on the touchdown section;
- ``SLIP.stride_batch`` on BATCH_SIZE strides (the inputs repeated) on one thread: µs
  per stride and its ratio to the kernel's mean (target <= 1.05), and on two threads
  (wall time): the throughput ratio to one thread (wall time; target >= 1.7),
  strides/s of each, beside the same ratio for a bare prange loop (the control: the
  speedup the machine offers at that moment);
- env steps per second through ``gym.make("slip_envs/SLIP-v0")`` (the wrappers
  TimeLimit, OrderEnforcing, PassiveEnvChecker included) and on the unwrapped env.

numba is warmed up first. Every time is the best of ``--rounds`` rounds (per input, then
the median over the inputs), because the machine may be shared with other jobs: a round
that another process interrupted is slower, never faster. ``--profile`` prints a cProfile of the env
loop.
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

import numba
import numpy as np
from numba import njit, prange

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the scipy reference lives there

import gymnasium as gym  # noqa: E402

import slip_envs  # noqa: E402,F401  (registers the ids)
from reference_slip import reference_apex_stride  # noqa: E402
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown  # noqa: E402
from slip_envs.models._slip_kernels import apex_stride_arrays  # noqa: E402

DEG = math.pi / 180.0  # one degree [rad]
SEED = 20240602  # fixed inputs
MODEL_REPS = 300  # calls per input for the compiled model
GAIT_REPS = 20_000  # calls at the default gait ...
GAIT_CHUNKS = 20  # ... timed in this many chunks (the best chunk counts)
REF_REPS = 2  # calls per input for the scipy reference (about 2 ms each)
BATCH_SIZE = 4096  # strides per stride_batch call
BATCH_REPS = 4  # stride_batch calls per round (the fastest counts)
BETA_ENV = 1.1596314  # rad: the fixed point of apex (1 m, 5 m/s), 66.44°
DEFAULT_GAIT = (1.0, 5.0)  # apex (y [m], vx [m/s]) of the default gait
TARGET_STRIDE_US = 5.0
TARGET_WRAPPER_RATIO = 1.3
TARGET_RATIO = 250.0
TARGET_BATCH_RATIO = 1.05
TARGET_THREAD_SPEEDUP = 1.7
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


CLOCKS = {"wall": time.perf_counter_ns, "cpu": time.thread_time_ns}
_clock = CLOCKS["wall"]  # set by --clock


def time_calls_us(fn, args_list, reps: int, rounds: int = 1) -> list[float]:
    """Per input: µs per call of ``fn(*args)``, the mean over ``reps`` back-to-back calls,
    the best of ``rounds`` rounds (interleaved over the inputs, so that a burst of load
    from another process spoils one round of a few inputs, not an input's every round).
    ``fn`` may be a list (one callable per input)."""
    clock = _clock
    fns = fn if isinstance(fn, list) else [fn] * len(args_list)
    best = [math.inf] * len(args_list)
    for _ in range(rounds):
        for i, (fn_i, args) in enumerate(zip(fns, args_list)):
            t0 = clock()
            for _ in range(reps):
                fn_i(*args)
            best[i] = min(best[i], (clock() - t0) / reps / 1e3)
    return best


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


def batch_seconds(model: SLIP, states, actions, threads: int, calls: int,
                  clock=time.perf_counter_ns) -> float:
    """Time [s] of one ``stride_batch`` call, the fastest of ``calls``."""
    best = math.inf
    for _ in range(calls):
        t0 = clock()
        model.stride_batch(states, actions, threads=threads)
        best = min(best, (clock() - t0) / 1e9)
    return best


CONTROL_WORK = 3000  #: square roots per element of the control loop (~ a stride's work)


@njit(parallel=True, cache=True)
def _control_loop(x, out):
    """An embarrassingly parallel loop with no memory traffic: its 2-thread speedup is
    what the machine offers right now (the reference for stride_batch's)."""
    for i in prange(x.shape[0]):
        acc = 0.0
        for k in range(CONTROL_WORK):
            acc += math.sqrt(x[i] + k)
        out[i] = acc


def control_speedup(threads: int, calls: int) -> float:
    """Wall-time speedup of :func:`_control_loop` on ``threads`` threads over one."""
    x = np.linspace(0.0, 1.0, BATCH_SIZE)
    out = np.empty_like(x)
    best = {}
    for n in (1, threads):
        numba.set_num_threads(n)
        best[n] = math.inf
        for _ in range(calls):
            t0 = time.perf_counter()
            _control_loop(x, out)
            best[n] = min(best[n], time.perf_counter() - t0)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return best[1] / best[threads]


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
    ap.add_argument("--rounds", type=int, default=5, help="rounds; each figure is the best")
    ap.add_argument("--env-steps", type=int, default=200_000, help="env steps to time")
    ap.add_argument("--profile", action="store_true", help="cProfile the gym.make env loop")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="wall: elapsed time; cpu: CPU time of the calling thread for the "
                         "one-thread figures (on a loaded machine; the 2-thread batch and "
                         "the env loop are always wall time)")
    args = ap.parse_args()
    rounds = max(1, args.rounds)
    global _clock
    _clock = CLOCKS[args.clock]

    params = SLIPParams()
    model = SLIP(params)
    inputs = make_inputs(model, args.inputs)
    states = np.array([s for s, _ in inputs])
    actions = np.array([[b] for _, b in inputs])
    reps = -(-BATCH_SIZE // len(inputs))
    batch_states = np.tile(states, (reps, 1))[:BATCH_SIZE]
    batch_actions = np.tile(actions, (reps, 1))[:BATCH_SIZE]
    two_threads = min(2, numba.config.NUMBA_NUM_THREADS)

    # warm up numba (compile or load the cache) and the caches of the CPU
    for state, beta in inputs:
        model.stride(state, np.array([beta]))
    for threads in (1, two_threads):
        model.stride_batch(batch_states, batch_actions, threads=threads)

    # --- accuracy on the same inputs ---------------------------------------------
    max_rel = 0.0
    for state, beta in inputs:
        ours = model.stride(state, np.array([beta])).state
        ref = reference_apex_stride(state, beta, params.m, params.k, params.l0, params.g)[0]
        max_rel = max(max_rel, float(np.max(np.abs(ours - ref) / np.abs(ref))))

    # --- timing --------------------------------------------------------------------
    gait = [(np.array(DEFAULT_GAIT), np.array([BETA_ENV]))] * GAIT_CHUNKS
    t_gait = min(time_calls_us(model.stride, gait, GAIT_REPS // GAIT_CHUNKS, rounds))

    model_args = [(state, np.array([beta])) for state, beta in inputs]
    t_model = statistics.median(time_calls_us(model.stride, model_args, MODEL_REPS, rounds))

    m, w2, l0, g, h, cap = (params.m, params.k / params.m, params.l0, params.g, model._h,
                            model.stance_time_cap)
    out = np.empty(2)
    kernel_args = [(state, np.array([beta]), 0.0, m, w2, l0, g, h, cap, out)
                   for state, beta in inputs]
    t_kernels = time_calls_us(apex_stride_arrays, kernel_args, MODEL_REPS, rounds)
    t_kernel = statistics.median(t_kernels)
    t_kernel_mean = statistics.fmean(t_kernels)

    ref_args = [(state, beta, params.m, params.k, params.l0, params.g) for state, beta in inputs]
    t_ref = statistics.median(time_calls_us(reference_apex_stride, ref_args, REF_REPS))

    td = touchdown_inputs(params, inputs)
    t_td = statistics.median(time_calls_us([m_td.stride for m_td, _, _ in td],
                                           [(d, b) for _, d, b in td], MODEL_REPS, rounds))

    calls = BATCH_REPS * rounds
    t_batch1 = batch_seconds(model, batch_states, batch_actions, 1, calls, _clock)
    t_batch1_wall = batch_seconds(model, batch_states, batch_actions, 1, calls)
    t_batch2 = batch_seconds(model, batch_states, batch_actions, two_threads, calls)
    control_speedup(two_threads, 1)  # compile or load
    machine_speedup = control_speedup(two_threads, calls)
    us_batch1 = t_batch1 / BATCH_SIZE * 1e6
    us_batch2 = t_batch2 / BATCH_SIZE * 1e6

    env = gym.make("slip_envs/SLIP-v0")
    env_steps_per_second(env, 2_000)  # warm-up
    sps, resets = env_steps_per_second(env, args.env_steps)
    raw = gym.make("slip_envs/SLIP-v0").unwrapped
    sps_raw, _ = env_steps_per_second(raw, args.env_steps // 4)

    wrapper_ratio = t_model / t_kernel
    ratio = t_ref / t_model
    batch_ratio = us_batch1 / t_kernel_mean
    speedup = t_batch1_wall / t_batch2

    def ok(flag: bool) -> str:
        return "ok" if flag else "MISSED"

    calls = f"{MODEL_REPS} x {len(inputs)}"
    batch_calls = f"{BATCH_SIZE} x {BATCH_REPS * rounds}"
    rows = [
        ("SLIP.stride, default gait", f"{t_gait:10.2f} µs", f"{GAIT_REPS}",
         f"{1e6 / t_gait:,.0f} strides/s"),
        ("SLIP.stride (apex section)", f"{t_model:10.2f} µs", calls,
         f"<= {TARGET_STRIDE_US:g} µs  {ok(t_model <= TARGET_STRIDE_US)}"),
        ("  compiled kernel alone", f"{t_kernel:10.2f} µs", calls,
         f"{1e6 / t_kernel:,.0f} strides/s"),
        ("  ratio stride / kernel", f"{wrapper_ratio:10.2f} x", "",
         f"<= {TARGET_WRAPPER_RATIO:g} x  {ok(wrapper_ratio <= TARGET_WRAPPER_RATIO)}"),
        ("scipy DOP853 reference", f"{t_ref:10.1f} µs", f"{REF_REPS} x {len(inputs)}", ""),
        ("ratio reference / model", f"{ratio:10.0f} x", "",
         f">= {TARGET_RATIO:g} x  {ok(ratio >= TARGET_RATIO)}"),
        ("max rel. diff. of next apex", f"{max_rel:10.1e}", f"{len(inputs)} inputs",
         f"<= 1e-9  {ok(max_rel <= 1e-9)}"),
        ("SLIPTouchdown.stride", f"{t_td:10.2f} µs", f"{MODEL_REPS} x {len(td)}", ""),
        ("stride_batch, 1 thread", f"{us_batch1:10.2f} µs", batch_calls,
         f"{1 / us_batch1 * 1e6:,.0f} strides/s"),
        ("  ratio to the kernel (mean)", f"{batch_ratio:10.2f} x", "",
         f"<= {TARGET_BATCH_RATIO:g} x  {ok(batch_ratio <= TARGET_BATCH_RATIO)}"),
        (f"stride_batch, {two_threads} threads", f"{us_batch2:10.2f} µs", batch_calls,
         f"{1 / us_batch2 * 1e6:,.0f} strides/s"),
        ("  throughput vs 1 thread", f"{speedup:10.2f} x", "",
         f">= {TARGET_THREAD_SPEEDUP:g} x  {ok(speedup >= TARGET_THREAD_SPEEDUP)}"),
        ("  control: a bare prange loop", f"{machine_speedup:10.2f} x", batch_calls,
         "(what the machine gives now)"),
        ("env steps/s via gym.make", f"{sps:10,.0f} /s", f"{args.env_steps:,} steps",
         f">= {TARGET_ENV_SPS:,.0f}/s  {ok(sps >= TARGET_ENV_SPS)}"),
        ("env steps/s unwrapped", f"{sps_raw:10,.0f} /s", f"{args.env_steps // 4:,} steps", ""),
    ]
    print(f"SLIP stride benchmark: {len(inputs)} apex states y in [0.95, 1.10] m, "
          f"vx in [4.5, 5.5] m/s, beta in [62, 72] deg; m={params.m:g} kg, k={params.k:g} N/m, "
          f"l0={params.l0:g} m; best of {rounds} rounds; {args.clock} clock; numba threads "
          f"available: {numba.config.NUMBA_NUM_THREADS}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"env loop: fixed beta = {BETA_ENV} rad, default reset noise; "
          f"{resets} resets on termination/truncation")
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    header = ("quantity", "median", "calls", "target / rate")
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
