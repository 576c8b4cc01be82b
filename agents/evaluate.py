"""Evaluate any policy on any registered env id: robustness, returns, gait, multipliers.

For a policy π (callable obs → action, :mod:`slip_envs.agents.policy`) and an env id:

* **Episodes at every disturbance level** (the robustness curve): the env's disturbance
  (:mod:`slip_envs.agents.disturbance`: ground roughness for SLIP and SLIPPER, the pitch
  kick for the hopper) at ``multiples`` × its rough level, by default 0, 0.25, …, 2.
  Episode ``i`` resets with seed ``seed + i`` at every level, so every policy and every
  level runs the same reset states and the same random numbers (a level only scales the
  draws: U(−r, r) = r·U(−1, 1), N(0, σ²) = σ·N(0, 1)): the comparison is paired.
  Per episode: the return (sum of per-stride rewards), whether it survived (reached the
  time limit without a failure), the strides survived and the failure. Level 0 is the
  *nominal* condition and level 1× the *rough* one.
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
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.agents.disturbance import DISTURBANCES, ROUGH_MULTIPLES, disturbance
from slip_envs.analysis.fixed_points import FixedPoint
from slip_envs.models.base import Model

#: a policy as evaluation sees it: raw section state -> raw action
PolicyFn = Callable[[np.ndarray], np.ndarray]

#: keyword overrides of each env's "rough" condition (the 1× level of
#: slip_envs.agents.disturbance): SLIP ground U(±5 cm), SLIPPER U(±3 cm), each about 60 %
#: of the default gait's flight clearance; the Hopper (no terrain: its vertical motion is
#: open loop) a pitch-rate kick of std 0.3 rad/s every stride, a disturbance the agent
#: cannot see, picked from the baselines alone before any learned run.
ROUGH_TERRAIN: dict[str, dict[str, Any]] = {
    env_id: {d.keyword: d.rough} for env_id, d in DISTURBANCES.items()}
#: relative distance to the fixed point that counts as converged [dimensionless]
CONVERGENCE_TOL = 0.01
#: strides after which a closed loop that has not converged counts as not converging
CONVERGENCE_MAX_STRIDES = 200
#: closed-loop strides from the nominal state whose end serves as a fixed-point guess
SETTLE_STRIDES = 60


@dataclass
class EpisodeStats:
    """Per-episode outcomes over a fixed list of seeds (one disturbance level)."""

    seeds: list[int]
    returns: np.ndarray
    strides: np.ndarray
    survived: np.ndarray
    failures: Counter = field(default_factory=Counter)
    level: float = 0.0  # the disturbance level [its unit]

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


def run_episodes(policy: PolicyFn, env_id: str, seeds: list[int],
                 env_kwargs: dict[str, Any] | None = None) -> EpisodeStats:
    """Run one episode per seed with ``policy`` (fed the env's float32 observations)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    rets, strides, survived = [], [], []
    fails: Counter = Counter()
    reset = getattr(policy, "reset", None)  # Policy.reset; plain callables have none
    try:
        for s in seeds:
            if reset is not None:
                reset()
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
    d = DISTURBANCES.get(env_id)
    level = float((env_kwargs or {}).get(d.keyword, 0.0)) if d is not None else 0.0
    return EpisodeStats(list(map(int, seeds)), np.array(rets, dtype=np.float64),
                        np.array(strides, dtype=np.int64), np.array(survived, dtype=bool),
                        fails, level)


def robustness_curve(policy: PolicyFn, env_id: str, seeds: list[int],
                     multiples: tuple[float, ...] = ROUGH_MULTIPLES,
                     env_kwargs: dict[str, Any] | None = None) -> list[EpisodeStats]:
    """The same episodes (``seeds``) at every level ``multiples`` × the rough level."""
    d = disturbance(env_id)
    return [run_episodes(policy, env_id, seeds, {**(env_kwargs or {}), d.keyword: m * d.rough})
            for m in multiples]


# --- the closed-loop gait -------------------------------------------------------------------
def nominal_state(env: gym.Env) -> np.ndarray:
    """The env's nominal section state ``env.unwrapped.nominal_state()``.

    FALLBACK (goes away once every env has ``nominal_state()``, the envs rework): SLIP-v0's
    target apex (its ``target`` is the full section state), and for the hopper the reset
    state of seed 0, from which Newton finds the gait."""
    e = env.unwrapped
    try:
        fn = e.nominal_state
    except AttributeError:  # FALLBACK, see the docstring
        fn = None
    if fn is not None:
        return np.asarray(fn(), dtype=np.float64).reshape(-1)
    n = len(e.model.state_names)
    t = getattr(e, "target", None)  # FALLBACK, see the docstring
    if t is not None and np.shape(t) == (n,):
        return np.asarray(t, dtype=np.float64)
    _, info = e.reset(seed=0)
    return np.asarray(info["state"], dtype=np.float64)


def _energy_index(model: Model, x: np.ndarray) -> int:
    """The coordinate that ``slip_envs.analysis.find_fixed_point`` eliminates on an energy level."""
    from slip_envs.analysis.fixed_points import energy_gradient

    return int(np.argmax(np.abs(energy_gradient(model, x) * np.maximum(np.abs(x), 1e-12))))


def _on_level(model: Model, x: np.ndarray, energy: float | None) -> np.ndarray:
    if energy is None:
        return np.asarray(x, dtype=np.float64)
    from slip_envs.analysis.fixed_points import project_to_energy

    return project_to_energy(model, x, energy, _energy_index(model, x))


def closed_loop_rollout(policy: PolicyFn, model: Model, x0: np.ndarray, n: int) -> np.ndarray:
    """Section states x0, x1, … of the closed loop on flat ground (stops at a failure)."""
    xs = [np.asarray(x0, dtype=np.float64)]
    for _ in range(n):
        x = xs[-1]
        s = model.stride(x, np.atleast_1d(np.asarray(policy(x), dtype=np.float64)))
        if s.failure is not None or not np.isfinite(s.state).all():
            break
        xs.append(np.asarray(s.state, dtype=np.float64))
    return np.array(xs)


def closed_loop_fixed_point(policy: PolicyFn, env: gym.Env) -> FixedPoint | None:
    """The closed-loop fixed point near the env's nominal state (None if no guess is finite).

    Newton starts from the end of a ``SETTLE_STRIDES`` closed-loop rollout from the
    nominal state (close to x* when the loop is stable), then from the nominal state.
    """
    from slip_envs.analysis import find_fixed_point

    model: Model = env.unwrapped.model
    x_nom = nominal_state(env)
    energy = float(model.energy(x_nom)) if model.conserves_energy else None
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


def closed_loop_multipliers(policy: PolicyFn, model: Model, state: np.ndarray) -> Any:
    """(J, ``analysis.MultiplierReport``) of the closed-loop Jacobian at ``state``."""
    from slip_envs.analysis import classify_multipliers, return_map_jacobian
    from slip_envs.analysis.fixed_points import energy_gradient

    J = return_map_jacobian(model, state, policy=policy)
    invariants = [energy_gradient(model, state)] if model.conserves_energy else None
    return J, classify_multipliers(J, invariants=invariants)


def convergence_strides(policy: PolicyFn, model: Model, x_star: np.ndarray, x0: np.ndarray,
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


@dataclass
class GaitAnalysis:
    """The closed loop at its fixed point (:func:`analyse_gait`)."""

    fixed_point: FixedPoint | None
    jacobian: np.ndarray
    all_multipliers: np.ndarray
    trivial: np.ndarray
    multipliers: np.ndarray  # the nontrivial ones
    spectral_radius: float
    convergence_strides: int | None


def analyse_gait(policy: PolicyFn, env_id: str, seed: int = 0,
                 env_kwargs: dict[str, Any] | None = None) -> GaitAnalysis:
    """Fixed point, multipliers and convergence of the nominal closed loop (module docstring)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        model: Model = env.unwrapped.model
        n = len(model.state_names)
        fp = closed_loop_fixed_point(policy, env)
        J = np.full((n, n), np.nan)
        all_mult = np.zeros(0, dtype=complex)  # none known without a fixed point
        trivial = np.zeros(0, dtype=bool)
        mult = all_mult.copy()
        rho, conv = math.nan, None
        if fp is not None and fp.converged:
            J, rep = closed_loop_multipliers(policy, model, fp.state)
            all_mult, trivial, mult = rep.multipliers, rep.trivial, rep.nontrivial
            rho = rep.max_abs
            _, info = env.reset(seed=seed)
            x0 = _on_level(model, np.asarray(info["state"], dtype=np.float64), fp.energy)
            conv = convergence_strides(policy, model, fp.state, x0)
    finally:
        env.close()
    return GaitAnalysis(fp, J, all_mult, trivial, mult, rho, conv)


# --- the whole evaluation -------------------------------------------------------------------
@dataclass
class PolicyEvaluation:
    """Everything :func:`evaluate_policy` measures for one policy on one env id."""

    name: str
    kind: str
    timesteps: int | None
    multiples: tuple[float, ...]
    curve: list[EpisodeStats]  # one per level of ``multiples``
    gait: GaitAnalysis
    seconds: float = 0.0  # wall time of the evaluation [s]

    @property
    def nominal(self) -> EpisodeStats:
        return self.curve[self.multiples.index(0.0)]

    @property
    def rough(self) -> EpisodeStats:
        return self.curve[self.multiples.index(1.0)]

    # the gait, flat
    @property
    def fixed_point(self) -> FixedPoint | None:
        return self.gait.fixed_point

    @property
    def spectral_radius(self) -> float:
        return self.gait.spectral_radius

    @property
    def multipliers(self) -> np.ndarray:
        return self.gait.multipliers

    @property
    def all_multipliers(self) -> np.ndarray:
        return self.gait.all_multipliers

    @property
    def trivial(self) -> np.ndarray:
        return self.gait.trivial

    @property
    def convergence_strides(self) -> int | None:
        return self.gait.convergence_strides

    def table(self, what: str) -> np.ndarray:
        """(L levels × E episodes) of "survived" (0/1), "returns" or "strides"."""
        return np.array([getattr(st, what) for st in self.curve], dtype=np.float64)

    def to_report(self) -> dict[str, Any]:
        """This run's entry in ``report.json`` (``runs`` of a policy; schema in
        :mod:`slip_envs.agents.report`)."""
        fp = self.fixed_point

        def finite_list(v: Any) -> list[float]:
            a = np.asarray(v, dtype=np.float64).reshape(-1)
            return [float(x) for x in a] if np.isfinite(a).all() else []

        return {
            "timesteps": self.timesteps,
            "mean_return": self.nominal.mean_return,
            "std_return": self.nominal.std_return,
            "survival_rate": self.nominal.survival_rate,
            "mean_strides": self.nominal.mean_strides,
            "mean_return_rough": self.rough.mean_return,
            "survival_rate_rough": self.rough.survival_rate,
            "mean_strides_rough": self.rough.mean_strides,
            "failures": {str(m): dict(sorted(st.failures.items()))
                         for m, st in zip(self.multiples, self.curve) if st.failures},
            "fixed_point": {
                "state": finite_list(fp.state) if fp is not None else [],
                "action": finite_list(fp.action) if fp is not None else [],
                "converged": bool(fp is not None and fp.converged),
            },
            "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers
                            if np.isfinite(z)],
            "spectral_radius": _json_float(self.spectral_radius),
            "convergence_strides": self.convergence_strides,
        }


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def evaluate_policy(policy: PolicyFn, env_id: str, *, n_episodes: int = 20, seed: int = 0,
                    multiples: tuple[float, ...] = ROUGH_MULTIPLES,
                    env_kwargs: dict[str, Any] | None = None, name: str | None = None,
                    kind: str = "baseline", timesteps: int | None = None) -> PolicyEvaluation:
    """Evaluate ``policy`` on ``env_id`` (module docstring). Deterministic under ``seed``.

    Args:
        n_episodes: episodes per level.
        seed: episode i resets with seed + i, at every level.
        multiples: the disturbance levels as multiples of the rough level; must contain
            0 (nominal) and 1 (rough) and increase.
        env_kwargs: keyword overrides for every level.
        kind: "baseline" or the algorithm ("ppo", "sac"); timesteps: training steps or None.
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
    mult = tuple(float(m) for m in multiples)
    if 0.0 not in mult or 1.0 not in mult or any(b <= a for a, b in zip(mult, mult[1:])):
        raise ValueError(f"multiples must increase and contain 0 and 1, got {list(mult)}")
    seeds = [seed + i for i in range(n_episodes)]
    curve = robustness_curve(policy, env_id, seeds, mult, env_kwargs)
    gait = analyse_gait(policy, env_id, seed, env_kwargs)
    label = name or getattr(policy, "name", "policy")  # a Policy's label; callables have none
    return PolicyEvaluation(label, kind, timesteps, mult, curve, gait)
