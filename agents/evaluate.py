"""Evaluate any policy on any registered env id: returns, survival, gait, multipliers.

For a policy π (callable obs → action, :mod:`slip_envs.agents.policy`) and an env id:

* **Episodes**, nominal and on rough terrain, over fixed seeds: the return (sum of
  per-stride rewards), whether the episode survived (reached the time limit without a
  failure), and the strides survived. Episode ``i`` resets with seed ``seed + i``; the
  rough-terrain run uses the same seeds on the env made with :data:`ROUGH_TERRAIN`
  keywords. The same seeds and terrain draws serve every policy, so the comparison is
  paired.
* **Closed-loop gait**: the fixed point x* = P(x*, π(x*)) by ``slip_envs.analysis.find_fixed_point``
  with the policy, on the energy level of the env's nominal state when the model
  conserves energy (SLIP: the nominal state is the target apex (y*, vx*)).
* **Multipliers**: the eigenvalues of the closed-loop Jacobian
  ∂P/∂x + ∂P/∂u·∂π/∂x at x* (``slip_envs.analysis.return_map_jacobian`` with the policy; the
  policy's own ``jacobian`` when it has one). For energy-conserving models the trivial
  multiplier 1 of the energy direction is set apart (``slip_envs.analysis.classify_multipliers``
  with ∇E); ``multipliers`` and ``spectral_radius`` are the nontrivial ones.
* **Convergence**: from the reset state of the first seed (projected onto x*'s energy
  level, since no policy can change SLIP's energy), the strides of the closed loop on
  the model (flat ground, float64) until every coordinate is within 1 % of x*:
  |x_i − x*_i| ≤ 0.01·max(|x*_i|, |x0_i − x*_i|) (the second term gives a relative
  test for coordinates whose fixed value is 0, e.g. a hopper's pitch). None if the
  loop fails or has not converged after ``CONVERGENCE_MAX_STRIDES``.

Everything is deterministic under ``seed``.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import slip_envs  # noqa: F401  (registers the ids)

#: keyword overrides that make each env's "rough" condition, of comparable severity:
#: SLIP and SLIPPER draw every stance's ground height from U(−r, r), r ≈ 60 % of the
#: default gait's flight clearance (apex hip height − touchdown hip height l0 sin β*):
#: SLIP 8.3 cm → r = 5 cm, SLIPPER 5.3 cm → r = 3 cm. The Hopper has no terrain (its
#: vertical motion is open loop): it gets a random pitch-rate kick of std 0.3 rad/s at
#: every stride instead (the env's ``kick_std``, a disturbance the agent cannot see),
#: a level picked from the baselines alone, before any PPO run, where they differ
#: (deadbeat PD survives it, the LQR PD mostly not).
ROUGH_TERRAIN: dict[str, dict[str, Any]] = {
    "slip_envs/SLIP-v0": {"roughness": 0.05},  # [m]
    "slip_envs/Hopper-v0": {"kick_std": 0.3},  # [rad/s]
    "slip_envs/SLIPPER-v0": {"roughness": 0.03},  # [m]
}
#: relative distance to the fixed point that counts as converged [dimensionless]
CONVERGENCE_TOL = 0.01
#: strides after which a closed loop that has not converged counts as not converging
CONVERGENCE_MAX_STRIDES = 200
#: closed-loop strides from the nominal state whose end serves as a fixed-point guess
SETTLE_STRIDES = 60


@dataclass
class EpisodeStats:
    """Per-episode outcomes over a fixed list of seeds."""

    seeds: list[int]
    returns: np.ndarray
    strides: np.ndarray
    survived: np.ndarray
    failures: Counter = field(default_factory=Counter)

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std_return(self) -> float:
        return float(np.std(self.returns))

    @property
    def survival_rate(self) -> float:
        return float(np.mean(self.survived))

    @property
    def mean_strides(self) -> float:
        return float(np.mean(self.strides))


def run_episodes(policy: Any, env_id: str, seeds: list[int],
                 env_kwargs: dict[str, Any] | None = None) -> EpisodeStats:
    """Run one episode per seed with ``policy`` (fed the env's float32 observations)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    rets, strides, survived = [], [], []
    fails: Counter = Counter()
    try:
        for s in seeds:
            if hasattr(policy, "reset"):
                policy.reset()
            obs, _ = env.reset(seed=int(s))
            total, n, terminated, truncated, info = 0.0, 0, False, False, {}
            while not (terminated or truncated):
                obs, r, terminated, truncated, info = env.step(policy(obs))
                total += float(r)
                n += 1
            rets.append(total)
            # the failed stride itself does not count as survived
            strides.append(n - 1 if terminated else n)
            survived.append(not terminated)
            if terminated:
                fails[str(info.get("failure"))] += 1
    finally:
        env.close()
    return EpisodeStats(list(map(int, seeds)), np.array(rets), np.array(strides),
                        np.array(survived, dtype=bool), fails)


# --- the closed-loop gait -------------------------------------------------------------------
def nominal_state(env: gym.Env) -> np.ndarray:
    """The env's nominal section state: its ``nominal_state()`` if it has one (SLIPPER),
    else its ``target`` if that is a full section state (SLIP: the target apex), else the
    reset state of seed 0 (Hopper), from which Newton finds the gait."""
    e = env.unwrapped
    n = len(e.model.state_names)
    fn = getattr(e, "nominal_state", None)
    if callable(fn):
        return np.asarray(fn(), dtype=np.float64)
    t = getattr(e, "target", None)
    if t is not None and np.shape(t) == (n,):
        return np.asarray(t, dtype=np.float64)
    _, info = e.reset(seed=0)
    return np.asarray(info.get("state", e.state), dtype=np.float64)


def _energy_index(model: Any, x: np.ndarray) -> int:
    """The coordinate that ``slip_envs.analysis.find_fixed_point`` eliminates on an energy level."""
    from slip_envs.analysis.fixed_points import energy_gradient

    return int(np.argmax(np.abs(energy_gradient(model, x) * np.maximum(np.abs(x), 1e-12))))


def _on_level(model: Any, x: np.ndarray, energy: float | None) -> np.ndarray:
    if energy is None:
        return np.asarray(x, dtype=np.float64)
    from slip_envs.analysis.fixed_points import project_to_energy

    return project_to_energy(model, x, energy, _energy_index(model, x))


def closed_loop_rollout(policy: Any, model: Any, x0: np.ndarray, n: int) -> np.ndarray:
    """Section states x0, x1, … of the closed loop on flat ground (stops at a failure)."""
    xs = [np.asarray(x0, dtype=np.float64)]
    for _ in range(n):
        x = xs[-1]
        s = model.stride(x, np.atleast_1d(np.asarray(policy(x), dtype=np.float64)))
        if s.failure is not None or not np.isfinite(s.state).all():
            break
        xs.append(np.asarray(s.state, dtype=np.float64))
    return np.array(xs)


def closed_loop_fixed_point(policy: Any, env: gym.Env) -> Any:
    """The closed-loop fixed point (``analysis.FixedPoint``) near the env's nominal state.

    Newton starts from the end of a ``SETTLE_STRIDES`` closed-loop rollout from the
    nominal state (close to x* when the loop is stable), then from the nominal state.
    """
    from slip_envs.analysis import find_fixed_point

    model = env.unwrapped.model
    x_nom = nominal_state(env)
    energy = float(model.energy(x_nom)) if getattr(model, "conserves_energy", False) else None
    guesses = []
    traj = closed_loop_rollout(policy, model, x_nom, SETTLE_STRIDES)
    if len(traj) > 1:
        guesses.append(_on_level(model, traj[-1], energy))
    guesses.append(x_nom)
    best = None
    for g in guesses:
        if not np.isfinite(g).all():
            continue
        fp = find_fixed_point(model, g, policy=policy, energy=energy)
        if fp.converged:
            return fp
        if best is None or fp.residual < best.residual:
            best = fp
    return best


def closed_loop_multipliers(policy: Any, model: Any, state: np.ndarray) -> Any:
    """``analysis.MultiplierReport`` of the closed-loop Jacobian at ``state``."""
    from slip_envs.analysis import classify_multipliers, return_map_jacobian
    from slip_envs.analysis.fixed_points import energy_gradient

    J = return_map_jacobian(model, state, policy=policy)
    invariants = ([energy_gradient(model, state)]
                  if getattr(model, "conserves_energy", False) else None)
    return J, classify_multipliers(J, invariants=invariants)


def convergence_strides(policy: Any, model: Any, x_star: np.ndarray, x0: np.ndarray,
                        tol: float = CONVERGENCE_TOL,
                        max_strides: int = CONVERGENCE_MAX_STRIDES) -> int | None:
    """Strides until |x_i − x*_i| ≤ tol·max(|x*_i|, |x0_i − x*_i|) for every i (module
    docstring); None if the loop fails or has not converged within ``max_strides``."""
    xs = np.asarray(x_star, dtype=np.float64)
    x0 = np.asarray(x0, dtype=np.float64)
    if not (np.isfinite(xs).all() and np.isfinite(x0).all()):
        return None
    scale = np.maximum(np.abs(xs), np.abs(x0 - xs))
    scale[scale == 0.0] = 1.0
    traj = closed_loop_rollout(policy, model, x0, max_strides)
    for n, x in enumerate(traj):
        if np.all(np.abs(x - xs) <= tol * scale):
            return n
    return None


# --- the whole evaluation -------------------------------------------------------------------
@dataclass
class PolicyEvaluation:
    """Everything :func:`evaluate_policy` measures for one policy on one env id."""

    name: str
    kind: str
    timesteps: int | None
    nominal: EpisodeStats
    rough: EpisodeStats
    fixed_point: Any  # analysis.FixedPoint (None if no solve was possible)
    jacobian: np.ndarray
    all_multipliers: np.ndarray
    trivial: np.ndarray
    multipliers: np.ndarray  # the nontrivial ones
    spectral_radius: float
    convergence_strides: int | None
    seconds: float = 0.0  # wall time of the evaluation [s]

    def to_report(self) -> dict[str, Any]:
        """The policy's entry of ``report.json`` (schema in train.py's docstring)."""
        fp = self.fixed_point

        def finite_list(v: Any) -> list[float]:
            a = np.asarray(v, dtype=np.float64).reshape(-1)
            return [float(x) for x in a] if np.isfinite(a).all() else []

        return {
            "kind": self.kind,
            "mean_return": self.nominal.mean_return,
            "std_return": self.nominal.std_return,
            "survival_rate": self.nominal.survival_rate,
            "survival_rate_rough": self.rough.survival_rate,
            "fixed_point": {
                "state": finite_list(fp.state) if fp is not None else [],
                "action": finite_list(fp.action) if fp is not None else [],
                "converged": bool(fp is not None and fp.converged),
            },
            "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers
                            if np.isfinite(z)],
            "spectral_radius": _json_float(self.spectral_radius),
            "convergence_strides": self.convergence_strides,
            "timesteps": self.timesteps,
        }


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def evaluate_policy(policy: Any, env_id: str, *, n_episodes: int = 20, seed: int = 0,
                    env_kwargs: dict[str, Any] | None = None,
                    rough_kwargs: dict[str, Any] | None = None, name: str | None = None,
                    kind: str = "baseline", timesteps: int | None = None) -> PolicyEvaluation:
    """Evaluate ``policy`` on ``env_id`` (module docstring). Deterministic under ``seed``.

    Args:
        n_episodes: episodes per condition (nominal and rough).
        seed: episode i resets with seed + i.
        env_kwargs: keyword overrides for both conditions.
        rough_kwargs: the rough-terrain overrides; default ``ROUGH_TERRAIN[env_id]``.
        kind: "baseline" or "ppo" (reported as is); timesteps: training steps or None.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    base = dict(env_kwargs or {})
    rough = {**base, **(ROUGH_TERRAIN.get(env_id, {}) if rough_kwargs is None else rough_kwargs)}
    seeds = [seed + i for i in range(n_episodes)]
    nominal = run_episodes(policy, env_id, seeds, base)
    rough_stats = run_episodes(policy, env_id, seeds, rough)

    env = gym.make(env_id, **base)
    try:
        model = env.unwrapped.model
        n = len(model.state_names)
        fp = closed_loop_fixed_point(policy, env)
        J = np.full((n, n), np.nan)
        all_mult = np.zeros(0, dtype=complex)  # none known without a fixed point
        trivial = np.zeros(0, dtype=bool)
        mult = all_mult.copy()
        rho = math.nan
        conv = None
        if fp is not None and fp.converged:
            J, rep = closed_loop_multipliers(policy, model, fp.state)
            all_mult, trivial, mult = rep.multipliers, rep.trivial, rep.nontrivial
            rho = rep.max_abs
            _, info = env.reset(seed=seed)
            x0 = _on_level(model, np.asarray(info.get("state", env.unwrapped.state)),
                           fp.energy)
            conv = convergence_strides(policy, model, fp.state, x0)
    finally:
        env.close()
    return PolicyEvaluation(name or getattr(policy, "name", "policy"), kind, timesteps,
                            nominal, rough_stats, fp, J, all_mult, trivial, mult, rho, conv)
