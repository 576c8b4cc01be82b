"""Env steps per second: one env, the native vector env, Gymnasium's SyncVectorEnv.

    .venv/bin/python benchmarks/bench_vector_env.py [--env slip_envs/SLIP-v0|all]
                                                    [--num-envs 1024] [--steps 20]

In one run, for each env id, on actions at the env's nominal action (the same for every
sub-env and step; episodes that end are reset, as training does):

- ``gym.make(id)`` stepped in a Python loop (wrappers included), the reference;
- ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``, the native
  vector env: all N strides in one call, ``model.stride_batch`` when the model has it
  (``isinstance(model, HasStrideBatch)``), else the fallback loop over ``model.stride``
  (the path is printed);
- ``gym.make_vec(id, num_envs=N, vectorization_mode="sync")``: Gymnasium's SyncVectorEnv
  over N ``gym.make`` envs.

Rates are env steps (strides) per second of CPU time (``time.process_time``: this is
single-threaded work on a shared machine, where wall time measures the neighbours), the
best of a few repeats after a warm-up. Ratios are against the single env. Target
(issue 14.3): the native vector env >= 5x the single env on SLIP-v0 once SLIP has a
compiled ``stride_batch``.
"""
from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import slip_envs
from slip_envs.models.base import HasStrideBatch

REPEATS = 5  #: timed repeats; the best is reported
SINGLE_STEPS = 5_000  #: single-env steps per repeat
TARGET_RATIO = 5.0  #: native vector env / single env on SLIP-v0 (with stride_batch)


def _rate(step, n_calls: int, per_call: int) -> float:
    best = 0.0
    for _ in range(REPEATS):
        t0 = time.process_time()
        for _ in range(n_calls):
            step()
        dt = time.process_time() - t0
        best = max(best, n_calls * per_call / max(dt, 1e-9))
    return best


def single_rate(env_id: str) -> float:
    env = gym.make(env_id)
    a = env.unwrapped.nominal_action().astype(np.float32)
    env.reset(seed=0)

    def step():
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()

    for _ in range(200):  # warm-up (numba dispatch, caches)
        step()
    return _rate(step, SINGLE_STEPS, 1)


def vector_rate(env_id: str, n: int, steps: int, mode: str) -> tuple[float, str]:
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode)
    single = venv.single_action_space
    nominal = gym.make(env_id).unwrapped.nominal_action().astype(np.float32)
    a = np.tile(nominal, (n, 1)).reshape((n,) + single.shape)
    venv.reset(seed=0)

    def step():
        venv.step(a)  # both autoreset (NEXT_STEP) by themselves

    step()  # warm-up
    path = ""
    if mode == "vector_entry_point":
        path = ("stride_batch" if isinstance(venv.unwrapped.model, HasStrideBatch)
                else "loop over stride (fallback)")
    rate = _rate(step, steps, n)
    venv.close()
    return rate, path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="all", help="an env id or 'all' (default)")
    parser.add_argument("--num-envs", type=int, default=1024, help="N sub-envs (default 1024)")
    parser.add_argument("--steps", type=int, default=20, help="vector steps per repeat")
    args = parser.parse_args()
    ids = sorted(slip_envs.ENV_IDS) if args.env == "all" else [args.env]
    n = args.num_envs
    print(f"env steps/s (CPU time, best of {REPEATS}), N = {n} sub-envs\n")
    print(f"{'env':24s} {'gym.make':>10s} {'native':>10s} {'ratio':>6s} {'sync':>10s} "
          f"{'ratio':>6s}  native path")
    for env_id in ids:
        one = single_rate(env_id)
        native, path = vector_rate(env_id, n, args.steps, "vector_entry_point")
        sync, _ = vector_rate(env_id, n, max(2, args.steps // 4), "sync")
        print(f"{env_id:24s} {one:10.0f} {native:10.0f} {native / one:6.2f} {sync:10.0f} "
              f"{sync / one:6.2f}  {path}")
    print(f"\ntarget: native >= {TARGET_RATIO:g}x gym.make on slip_envs/SLIP-v0 with a "
          f"compiled stride_batch")


if __name__ == "__main__":
    main()
