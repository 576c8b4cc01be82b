"""Env steps per second: one env, the native vector env, Gymnasium's SyncVectorEnv.

    .venv/bin/python benchmarks/bench_vector_env.py [--env slip_envs/SLIP-v0|all]
                                                    [--num-envs 1024] [--steps 20]
                                                    [--roughness 0.0]

In one run, for each env id, on actions at the env's nominal action (the same for every
sub-env and step; episodes that end are reset, as training does; ``--roughness`` [m]
is passed to every env that takes it, so each stride also draws its ground height):

- ``gym.make(id)`` stepped in a Python loop (wrappers included), the reference;
- ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``, the native
  vector env: all N strides in one call, ``model.stride_batch`` when the model has it
  (``isinstance(model, HasStrideBatch)``), else the fallback loop over ``model.stride``
  (the path is printed). Timed twice: on one numba thread in CPU time, and on numba's
  threads (``numba.get_num_threads()``) in wall time;
- ``gym.make_vec(id, num_envs=N, vectorization_mode="sync")``: Gymnasium's SyncVectorEnv
  over N ``gym.make`` envs.

Clocks: single-threaded work is timed in CPU time (``time.process_time``: on a shared
machine wall time also measures the neighbours); the threaded native env only in wall
time (CPU time adds up the threads, and numba's OpenMP threads spin-wait between
parallel regions), against the single env's wall time of the same run. Each rate is the
best of a few repeats after a warm-up. The load average is printed before and after:
above about one job per core the threaded figures measure the neighbours (a parallel
region waits for its slowest thread), not the code.

Target (issue 14.3): the native vector env >= 5x the single env on SLIP-v0. On one
thread its ceiling is the single env's time per step over the batch's per stride (about
10 µs over 3 µs); 5x needs the second core (the "threads" column).
"""
from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numba
import numpy as np

import slip_envs
from slip_envs.models.base import HasStrideBatch

REPEATS = 5  #: timed repeats; the best is reported
SINGLE_STEPS = 5_000  #: single-env steps per repeat
TARGET_RATIO = 5.0  #: native vector env / single env on SLIP-v0 (with stride_batch)


def _rates(step, n_calls: int, per_call: int) -> tuple[float, float]:
    """(best steps/s in CPU time, best steps/s in wall time) over REPEATS repeats."""
    cpu = wall = 0.0
    for _ in range(REPEATS):
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(n_calls):
            step()
        dc, dw = time.process_time() - c0, time.perf_counter() - w0
        cpu = max(cpu, n_calls * per_call / max(dc, 1e-9))
        wall = max(wall, n_calls * per_call / max(dw, 1e-9))
    return cpu, wall


def single_rates(env_id: str, options: dict) -> tuple[float, float]:
    env = gym.make(env_id, **options)
    a = env.unwrapped.nominal_action().astype(np.float32)
    env.reset(seed=0)

    def step():
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()

    for _ in range(200):  # warm-up (numba dispatch, caches)
        step()
    return _rates(step, SINGLE_STEPS, 1)


def vector_rates(env_id: str, n: int, steps: int, mode: str, threads: int,
                 options: dict) -> tuple[float, float, str]:
    """(CPU-time rate, wall-time rate, the native path) on ``threads`` numba threads."""
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, **options)
    single = venv.single_action_space
    nominal = gym.make(env_id).unwrapped.nominal_action().astype(np.float32)
    a = np.tile(nominal, (n, 1)).reshape((n,) + single.shape)
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        venv.reset(seed=0)

        def step():
            venv.step(a)  # both autoreset (NEXT_STEP) by themselves

        step()  # warm-up
        path = ""
        if mode == "vector_entry_point":
            path = ("stride_batch" if isinstance(venv.unwrapped.model, HasStrideBatch)
                    else "loop over stride (fallback)")
        cpu, wall = _rates(step, steps, n)
    finally:
        numba.set_num_threads(before)
        venv.close()
    return cpu, wall, path


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="all", help="an env id or 'all' (default)")
    parser.add_argument("--num-envs", type=int, default=1024, help="N sub-envs (default 1024)")
    parser.add_argument("--steps", type=int, default=20, help="vector steps per repeat")
    parser.add_argument("--roughness", type=float, default=0.0,
                        help="every env's terrain roughness [m] (default 0: flat)")
    args = parser.parse_args()
    options = {"roughness": args.roughness} if args.roughness else {}
    ids = sorted(slip_envs.ENV_IDS) if args.env == "all" else [args.env]
    n = args.num_envs
    threads = numba.get_num_threads()
    print(f"env steps/s, best of {REPEATS}, N = {n} sub-envs, roughness {args.roughness:g} m; "
          f"{_load()}")
    print(f"cpu: CPU time on one thread; wall: wall time, native on numba's {threads} "
          f"threads, its ratio against gym.make's wall-time rate\n")
    print(f"{'env':26s} {'gym.make':>9s} {'native':>9s} {'ratio':>6s} {'native':>9s} "
          f"{'ratio':>6s} {'sync':>8s} {'ratio':>6s}  native path")
    print(f"{'':26s} {'cpu':>9s} {'1 thr cpu':>9s} {'':>6s} {f'{threads} thr wall':>9s} "
          f"{'':>6s} {'cpu':>8s}")
    for env_id in ids:
        try:
            gym.make(env_id, **options)
        except ValueError as exc:  # e.g. the impulse hopper is flat by construction
            print(f"{env_id:26s} skipped: {exc}")
            continue
        one_cpu, one_wall = single_rates(env_id, options)
        native1, _, path = vector_rates(env_id, n, args.steps, "vector_entry_point", 1,
                                        options)
        _, native_t, _ = vector_rates(env_id, n, args.steps, "vector_entry_point", threads,
                                      options)
        sync, _, _ = vector_rates(env_id, n, max(2, args.steps // 4), "sync", 1, options)
        print(f"{env_id:26s} {one_cpu:9.0f} {native1:9.0f} {native1 / one_cpu:6.2f} "
              f"{native_t:9.0f} {native_t / one_wall:6.2f} {sync:8.0f} {sync / one_cpu:6.2f}"
              f"  {path}")
    print(f"\n{_load()} (after)")
    print(f"target: native >= {TARGET_RATIO:g}x gym.make on slip_envs/SLIP-v0 (the wall "
          f"column, on {threads} threads; on one thread the ceiling is gym.make's time per "
          f"step over stride_batch's per stride)")


if __name__ == "__main__":
    main()
