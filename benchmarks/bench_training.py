"""Training and evaluation speed: DummyVecEnv vs the native vector env; sequential vs
batched policy evaluation.

    .venv/bin/python benchmarks/bench_training.py [--env slip_envs/SLIP-v0|all]
        [--large-envs 16 64] [--rollouts 2] [--episodes 20] [--numba-threads N]
        [--skip-eval | --skip-learn]

In one run, for each env id:

1. **PPO learn()**, env steps per second, on the trainer's recipe
   (:func:`slip_envs.agents.rl.make_vec_env`, the env's PPO hyperparameters, nominal
   condition) with ``vec_env="dummy"`` (the reference) and ``vec_env="native"``, at the
   trainer's ``n_envs`` and at each of ``--large-envs`` copies (with ``n_steps`` scaled so that a
   rollout has as many steps as at the trainer's ``n_envs``). Each measurement is
   ``--rollouts`` rollouts and their updates, after a one-rollout warm-up (numba's and
   torch's first calls), best of ``REPEATS``; rates of CPU time (``time.process_time``:
   the work is single-threaded, torch on one thread, and on a shared machine wall time
   measures the neighbours) and of wall time. Ratio = native / dummy.
   Beside it, the recipe alone (``env only``: the same VecNormalize'd vectorization
   stepped with random actions, no learner), which shows how much of learn() is the env.
2. **The evaluation** of one env as the trainer runs it: every analytic baseline and one
   learned policy (the PPO model of step 1, native run at the trainer's ``n_envs``),
   ``--episodes`` episodes at each of the 9 robustness levels
   (:func:`slip_envs.agents.evaluate.robustness_curve`) sequentially (``batched=False``,
   one env, one episode after another: the reference) and batched (one native vector env
   for all of them), in episodes/s of wall time with the ratio and a check that both give
   the same numbers per episode; beside it the closed-loop gait analysis that
   ``evaluate_policy`` adds (the same code either way) and the totals.

``--numba-threads``: numba's thread count for the run (default: numba's own setting);
the vector env runs its batches below ``THREADED_MIN_ROWS`` rows on one thread either way,
the baselines' own batch calls (SLIP's Deadbeat scan) use this setting.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import slip_envs

REPEATS = 3  #: timed repeats of each learn() measurement; the best is reported
PPO_ID = "ppo"
EVAL_REPEATS = 2  #: timed repeats of each evaluation; the best is reported


def learn_rate(env_id: str, vec_env: str, n_envs: int, n_steps: int, rollouts: int
               ) -> tuple[float, float, Any]:
    """(steps/s of CPU time, steps/s of wall time, the model) of PPO learn()."""
    from slip_envs.agents import rl

    hp = rl.get_hyperparams(env_id, PPO_ID)
    for k in rl.ZOO_KEYS:
        hp.pop(k, None)
    hp["n_steps"] = n_steps
    hp["batch_size"] = min(int(hp["batch_size"]), n_steps * n_envs)
    venv = rl.make_vec_env(env_id, n_envs, 0, vec_env=vec_env)
    model = rl.PPO("MlpPolicy", venv, seed=0, device="cpu", verbose=0, **hp)
    model.learn(total_timesteps=n_steps * n_envs)  # warm-up
    steps = rollouts * n_steps * n_envs
    best_cpu = best_wall = 0.0
    for _ in range(REPEATS):
        c0, w0 = time.process_time(), time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        c1, w1 = time.process_time(), time.perf_counter()
        best_cpu = max(best_cpu, steps / max(c1 - c0, 1e-9))
        best_wall = max(best_wall, steps / max(w1 - w0, 1e-9))
    return best_cpu, best_wall, model


def env_rate(env_id: str, vec_env: str, n_envs: int, n_steps: int) -> float:
    """Steps/s of CPU time of the recipe alone (VecNormalize over the vectorization,
    uniform random agent actions, no learner), best of ``REPEATS`` after a warm-up."""
    from slip_envs.agents import rl

    venv = rl.make_vec_env(env_id, n_envs, 0, vec_env=vec_env)
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.0, 1.0, (n_steps, n_envs) + venv.action_space.shape).astype(np.float32)
    for a in acts[: max(1, n_steps // 10)]:
        venv.step(a)
    best = 0.0
    for _ in range(REPEATS):
        c0 = time.process_time()
        for a in acts:
            venv.step(a)
        best = max(best, n_steps * n_envs / max(time.process_time() - c0, 1e-9))
    venv.close()
    return best


def bench_learn(env_id: str, larger: list[int], rollouts: int) -> Any:
    from slip_envs.agents import rl

    hp = rl.get_hyperparams(env_id, PPO_ID)
    n0, steps0 = int(hp["n_envs"]), int(hp["n_steps"])
    print(f"\n{env_id}: PPO learn(), env steps/s (best of {REPEATS}; {rollouts} rollouts of "
          f"{n0 * steps0} steps + updates); 'env only': the same recipe stepped with random "
          f"actions, no learner (CPU time)")
    print(f"{'n_envs':>7s} {'n_steps':>8s} {'dummy cpu':>10s} {'native cpu':>11s} {'ratio':>6s}"
          f" {'dummy wall':>11s} {'native wall':>12s} {'ratio':>6s}"
          f" {'env only dummy':>15s} {'native':>8s} {'ratio':>6s}")
    keep = None
    for n in dict.fromkeys([n0, *larger]):
        n_steps = max(1, (n0 * steps0) // n)
        dc, dw, _ = learn_rate(env_id, "dummy", n, n_steps, rollouts)
        nc, nw, model = learn_rate(env_id, "native", n, n_steps, rollouts)
        de, ne = env_rate(env_id, "dummy", n, n_steps), env_rate(env_id, "native", n, n_steps)
        if keep is None:
            keep = model
        print(f"{n:7d} {n_steps:8d} {dc:10.0f} {nc:11.0f} {nc / dc:6.2f} {dw:11.0f} "
              f"{nw:12.0f} {nw / dw:6.2f} {de:15.0f} {ne:8.0f} {ne / de:6.2f}")
    return keep


def _same(a: list[Any], b: list[Any]) -> bool:
    return all(x.level == y.level and np.array_equal(x.returns, y.returns)
               and np.array_equal(x.strides, y.strides)
               and np.array_equal(x.survived, y.survived) and x.failures == y.failures
               for x, y in zip(a, b))


def bench_eval(env_id: str, model: Any, episodes: int) -> None:
    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.disturbance import ROUGH_MULTIPLES
    from slip_envs.agents.evaluate import analyse_gait, robustness_curve
    from slip_envs.agents.rl import SB3Policy

    env = gym.make(env_id)
    policies = dict(baselines_for(env_id, env))
    if model is not None:
        policies["ppo"] = SB3Policy.from_sb3(model, model.get_vec_normalize_env(),
                                             env.action_space.low, env.action_space.high,
                                             PPO_ID, name="ppo")
    env.close()
    seeds = list(range(episodes))
    n_ep = episodes * len(ROUGH_MULTIPLES)
    for pol in policies.values():  # warm-up: every policy's and the vector env's first calls
        robustness_curve(pol, env_id, seeds[:1], (0.0, 1.0), batched=True)
        robustness_curve(pol, env_id, seeds[:1], (0.0, 1.0), batched=False)
    print(f"\n{env_id}: evaluation of {n_ep} episodes per policy ({episodes} seeds x "
          f"{len(ROUGH_MULTIPLES)} levels), robustness curve sequential (batched=False) vs "
          f"batched: episodes/s of CPU and of wall time (best of {EVAL_REPEATS}, the modes "
          f"alternating); 'gait s' = the closed-loop gait analysis evaluate_policy adds "
          f"(the same code in both, wall); 'same' = identical returns, strides, survival "
          f"and failures per episode")
    print(f"{'policy':16s} {'seq cpu':>8s} {'batch cpu':>10s} {'ratio':>6s} {'seq wall':>9s} "
          f"{'batch wall':>11s} {'ratio':>6s} {'gait s':>7s}  same")
    sums = np.zeros(4)
    for name, pol in policies.items():
        best = np.full(4, np.inf)  # cpu seq, cpu batch, wall seq, wall batch [s]
        same = True
        for _ in range(EVAL_REPEATS):
            curves = []
            for k, batched in enumerate((False, True)):
                c0, w0 = time.process_time(), time.perf_counter()
                curves.append(robustness_curve(pol, env_id, seeds, ROUGH_MULTIPLES,
                                               batched=batched))
                best[k] = min(best[k], time.process_time() - c0)
                best[2 + k] = min(best[2 + k], time.perf_counter() - w0)
            same = same and _same(*curves)
        w0 = time.perf_counter()
        analyse_gait(pol, env_id, 0)
        gait = time.perf_counter() - w0
        sums += best
        r = n_ep / best
        print(f"{name:16s} {r[0]:8.0f} {r[1]:10.0f} {r[1] / r[0]:6.2f} {r[2]:9.0f} "
              f"{r[3]:11.0f} {r[3] / r[2]:6.2f} {gait:7.2f}  {same}")
    r = len(policies) * n_ep / sums
    print(f"{'all policies':16s} {r[0]:8.0f} {r[1]:10.0f} {r[1] / r[0]:6.2f} {r[2]:9.0f} "
          f"{r[3]:11.0f} {r[3] / r[2]:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="slip_envs/SLIP-v0", help="an env id or 'all'")
    parser.add_argument("--large-envs", type=int, nargs="+", default=[16, 64],
                        help="the larger n_envs of the learn() comparison (default 16 64)")
    parser.add_argument("--rollouts", type=int, default=2, help="rollouts per measurement")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per level")
    parser.add_argument("--numba-threads", type=int, default=None,
                        help="numba's thread count (default: numba's setting)")
    parser.add_argument("--skip-eval", action="store_true", help="only the learn() part")
    parser.add_argument("--skip-learn", action="store_true",
                        help="only the evaluation part (no learned policy in it)")
    args = parser.parse_args()
    import numba

    if args.numba_threads is not None:
        numba.set_num_threads(args.numba_threads)
    from slip_envs.agents.rl import th

    th.set_num_threads(1)
    ids = sorted(slip_envs.ENV_IDS) if args.env == "all" else [args.env]
    print(f"torch threads 1, numba threads {numba.get_num_threads()}")
    for env_id in ids:
        model = None if args.skip_learn else bench_learn(env_id, args.large_envs, args.rollouts)
        if not args.skip_eval:
            bench_eval(env_id, model, args.episodes)


if __name__ == "__main__":
    main()
