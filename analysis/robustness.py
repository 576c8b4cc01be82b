"""Robustness of a gait, for a fixed action or a policy: basins, ground steps, rough terrain.

* :func:`basin_line` / :func:`basin_grid` — run strides from section states along a
  line (optionally on an energy level) or over a grid of two coordinates, and label
  each start: ``converged`` (the strides settle on a periodic gait: successive section
  states agree to ``tol``; with ``target``, on that gait), ``failed`` (a stride failed;
  the reason is kept), or ``bounded`` (neither within ``n_strides``).
* :func:`max_step_height` — the largest single ground step (up and down) after which
  the runner keeps going for ``n_after`` strides, by bracketing and bisection.
* :func:`terrain_survival` — strides survived on random terrain over seeds (the
  source's "survived steps" comparison): each stance's ground height is drawn
  independently from U(-roughness, roughness) [m], as in ``slip_envs/SLIP-v0``; either
  with the model directly and a numpy ``Generator`` per seed, or through
  ``gym.make(env_id, roughness=...)``.

A controller is either a fixed ``action`` or a ``policy`` (callable obs -> action; the
observation is the float64 section state).

Batches. The runs of a basin, of the terrain seeds and of the ground-step probes go in
lockstep (:func:`rollouts`): stride k of every run still going is one
:func:`~slip_envs.analysis.engines.batch_strides` call, the model's compiled
``stride_batch`` when it has one. Each run is identical to :func:`rollout` alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from slip_envs.analysis._metrics import scaled_distance
from slip_envs.analysis.engines import batch_strides
from slip_envs.analysis.fixed_points import project_to_energy
from slip_envs.models.base import FAILURE_CODES, Model

CONVERGED = "converged"
FAILED = "failed"
BOUNDED = "bounded"
OUTCOME_CODES = {CONVERGED: 1, BOUNDED: 0, FAILED: -1}  #: numeric codes for arrays/plots

DEFAULT_N_STRIDES = 60  #: stride budget of a basin run
DEFAULT_TOL = 1e-6  #: settle tolerance (scaled like fixed-point residuals)
STEP_SCAN = 16  #: coarse probes before bisection in max_step_height
STEP_BISECT = 30  #: bisection iterations in max_step_height


def _controller(action: Any, policy: Any):
    if (action is None) == (policy is None):
        raise ValueError("give exactly one of action (fixed) or policy (callable obs -> action)")
    if policy is not None:
        if not callable(policy):
            raise ValueError(f"policy must be callable obs -> action, got {type(policy).__name__}")
        return lambda x: np.atleast_1d(np.asarray(policy(x), dtype=np.float64)).reshape(-1)
    u = np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)
    if not np.isfinite(u).all():
        raise ValueError(f"action must be finite, got {u.tolist()}")
    return lambda x: u


@dataclass
class Rollout:
    """Strides from one start: ``states`` (k+1 x n) including the start, ``failure``
    (None or the reason of the stride that failed), ``grounds`` (absolute ground height of
    each stance [m])."""

    states: np.ndarray
    failure: str | None
    grounds: np.ndarray

    @property
    def strides(self) -> int:
        """Strides completed."""
        return len(self.states) - 1


def rollout(model: Model, state: Any, action: Any = None, policy: Any = None,
            n_strides: int = DEFAULT_N_STRIDES, grounds: Sequence[float] | None = None,
            stop_tol: float | None = None) -> Rollout:
    """Run up to ``n_strides`` strides from ``state``.

    ``grounds``: absolute ground height of each stance [m] (default flat); the model gets
    the change from the previous stance. ``stop_tol``: stop early once successive states
    agree to it (scaled).
    """
    ctrl = _controller(action, policy)
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    states = [x]
    level = 0.0
    used = []
    failure = None
    for k in range(int(n_strides)):
        h = 0.0 if grounds is None else float(grounds[k])
        try:
            u = ctrl(x)
            s = model.stride(x, u, ground=h - level)
        except ValueError as exc:  # e.g. a policy returning NaN
            failure = f"invalid: {exc}"
            break
        if s.failure is not None:
            failure = s.failure
            break
        level = h
        used.append(h)
        xn = np.asarray(s.state, dtype=np.float64)
        states.append(xn)
        if stop_tol is not None and scaled_distance(xn, x) <= stop_tol:
            break
        x = xn
    return Rollout(np.array(states), failure, np.array(used))


def rollouts(model: Model, states: Any, action: Any = None, policy: Any = None,
             n_strides: int = DEFAULT_N_STRIDES, grounds: Any = None,
             stop_tol: float | None = None) -> list[Rollout]:
    """:func:`rollout` from each row of ``states`` (N x n), in lockstep.

    ``grounds``: None (flat), or per run a sequence of absolute ground heights [m] (N
    rows of at least ``n_strides``). Stride k of every run still going is one batch
    (:func:`~slip_envs.analysis.engines.batch_strides`); a run stops at its failure, or
    early as in :func:`rollout`. The result of each run is the one :func:`rollout` gives:
    if the batch rejects its input (a policy's bad action), that stride is redone one run
    at a time, so each run fails on its own with the same message.
    """
    ctrl = _controller(action, policy)
    X = np.atleast_2d(np.asarray(states, dtype=np.float64))
    n_runs = len(X)
    hist = [[x.copy()] for x in X]
    used: list[list[float]] = [[] for _ in range(n_runs)]
    level = np.zeros(n_runs)
    failure: list[str | None] = [None] * n_runs
    x_now = [x.copy() for x in X]
    active = list(range(n_runs))
    for k in range(int(n_strides)):
        if not active:
            break
        go, acts, hs = [], [], []
        for i in active:
            h = 0.0 if grounds is None else float(grounds[i][k])
            try:
                u = ctrl(x_now[i])
            except ValueError as exc:  # e.g. a policy returning NaN
                failure[i] = f"invalid: {exc}"
                continue
            go.append(i)
            acts.append(u)
            hs.append(h)
        if not go:
            break
        rel = np.array([h - level[i] for h, i in zip(hs, go)])
        try:
            b = batch_strides(model, np.array([x_now[i] for i in go]), np.array(acts),
                              None if grounds is None else rel)
            results = [(b.state[t], FAILURE_CODES[int(b.code[t])]) for t in range(len(go))]
        except ValueError:
            results = []
            for t, i in enumerate(go):
                try:
                    s = model.stride(x_now[i], acts[t], ground=float(rel[t]))
                    results.append((s.state, s.failure))
                except ValueError as exc:
                    results.append((None, f"invalid: {exc}"))
        still = []
        for t, i in enumerate(go):
            xn, why = results[t]
            if why is not None:
                failure[i] = why
                continue
            level[i] = hs[t]
            used[i].append(hs[t])
            xn = np.array(xn, dtype=np.float64)
            hist[i].append(xn)
            if stop_tol is not None and scaled_distance(xn, x_now[i]) <= stop_tol:
                continue
            x_now[i] = xn
            still.append(i)
        active = still
    return [Rollout(np.array(hist[i]), failure[i], np.array(used[i])) for i in range(n_runs)]


def _outcome_of(r: Rollout, tol: float, target: np.ndarray | None, target_tol: float):
    last = r.states[-1]
    if r.failure is not None:
        return FAILED, r.failure, r.strides, last
    if target is not None:
        dist = scaled_distance(last, target)
        return (CONVERGED if dist <= target_tol else BOUNDED), None, r.strides, last
    if r.strides >= 1 and scaled_distance(r.states[-1], r.states[-2]) <= tol:
        return CONVERGED, None, r.strides, last
    return BOUNDED, None, r.strides, last


def _outcomes(model, starts, ctrl_kw, n_strides, tol, target, target_tol):
    """The outcome of each start (one lockstep batch of runs)."""
    if not len(starts):
        return []
    runs = rollouts(model, np.array(starts), n_strides=n_strides,
                    stop_tol=None if target is not None else tol, **ctrl_kw)
    return [_outcome_of(r, tol, target, target_tol) for r in runs]


@dataclass
class Basin:
    """Outcome of strides from each start of a line or grid.

    ``outcome`` holds "converged" / "bounded" / "failed" per start, ``code`` the same as
    1 / 0 / -1, ``failures`` the failure reason (or None), ``strides`` strides run,
    ``final`` the last state. For a grid the arrays are (n0, n1) in the order of
    ``values``; for a line, 1-D.
    """

    coordinates: tuple[str, ...]
    values: tuple[np.ndarray, ...]
    outcome: np.ndarray
    code: np.ndarray
    failures: np.ndarray
    strides: np.ndarray
    final: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def converged(self) -> np.ndarray:
        return self.code == OUTCOME_CODES[CONVERGED]

    def interval(self, around: float | None = None) -> tuple[float, float]:
        """For a line: the [lo, hi] range of the connected converged set containing
        ``around`` (default: the largest connected set). NaN if none."""
        v = self.values[0]
        c = self.converged
        if c.ndim != 1 or not c.any():
            return (math.nan, math.nan)
        runs, start = [], None
        for i, ok in enumerate(c):
            if ok and start is None:
                start = i
            if (not ok or i == len(c) - 1) and start is not None:
                end = i if ok else i - 1
                runs.append((start, end))
                start = None
        if around is not None:
            for a, b in runs:
                if v[a] <= around <= v[b]:
                    return (float(v[a]), float(v[b]))
            return (math.nan, math.nan)
        a, b = max(runs, key=lambda r: r[1] - r[0])
        return (float(v[a]), float(v[b]))

    def to_dict(self) -> dict[str, Any]:
        return {"coordinates": list(self.coordinates), "values": [v.tolist() for v in self.values],
                "code": self.code.tolist(), "failures": self.failures.tolist(),
                "strides": self.strides.tolist(), "meta": self.meta}


def _coord(model: Model, c: str | int) -> int:
    names = tuple(model.state_names)
    if isinstance(c, str):
        if c not in names:
            raise ValueError(f"unknown state coordinate {c!r}; expected one of {list(names)}")
        return names.index(c)
    i = int(c)
    if not 0 <= i < len(names):
        raise ValueError(f"state coordinate index {i} out of range [0, {len(names)})")
    return i


def basin_line(model: Model, center: Any, values: Sequence[float], coordinate: str | int = 0,
               action: Any = None, policy: Any = None, *, energy: float | None = None,
               eliminate: str | int | None = None, n_strides: int = DEFAULT_N_STRIDES,
               tol: float = DEFAULT_TOL, target: Any = None,
               target_tol: float = 1e-4) -> Basin:
    """Basin of attraction along a line: ``center`` with ``coordinate`` set to each of ``values``.

    With ``energy`` (energy-conserving models), the ``eliminate`` coordinate (default:
    the last one other than ``coordinate``) is recomputed so each start lies on that
    energy level — for SLIP, apex heights y at fixed energy. ``target``: require
    convergence to this state (within ``target_tol``, scaled) rather than to any gait.
    """
    ctrl_kw = {"action": action, "policy": policy}
    _controller(action, policy)
    c = _coord(model, coordinate)
    x0 = np.asarray(center, dtype=np.float64).reshape(-1)
    vals = np.asarray(values, dtype=np.float64).reshape(-1)
    e_idx = None
    if energy is not None:
        if eliminate is None:
            others = [i for i in range(x0.size) if i != c]
            if not others:
                raise ValueError("nothing to eliminate on the energy level")
            e_idx = others[-1]
        else:
            e_idx = _coord(model, eliminate)
        if e_idx == c:
            raise ValueError("the line coordinate cannot be the eliminated one")
    tgt = None if target is None else np.asarray(target, dtype=np.float64)
    starts, ok = [], []
    for v in vals:
        x = x0.copy()
        x[c] = v
        if e_idx is not None:
            x = project_to_energy(model, x, float(energy), e_idx)
        starts.append(x)
        ok.append(bool(np.isfinite(x).all()))
    results = iter(_outcomes(model, [x for x, g in zip(starts, ok) if g], ctrl_kw, n_strides,
                             tol, tgt, target_tol))
    out, fails, strides, finals = [], [], [], []
    for x, good in zip(starts, ok):
        if not good:
            out.append(FAILED)
            fails.append("no state on the energy level")
            strides.append(0)
            finals.append(x)
            continue
        o, f, k, last = next(results)
        out.append(o)
        fails.append(f)
        strides.append(k)
        finals.append(last)
    outcome = np.array(out, dtype=object)
    return Basin((model.state_names[c],), (vals,), outcome,
                 np.array([OUTCOME_CODES[o] for o in out]), np.array(fails, dtype=object),
                 np.array(strides), np.array(finals),
                 {"center": x0.tolist(), "energy": energy, "n_strides": n_strides, "tol": tol})


def basin_grid(model: Model, center: Any, values0: Sequence[float], values1: Sequence[float],
               coordinates: tuple[str | int, str | int] = (0, 1), action: Any = None,
               policy: Any = None, *, n_strides: int = DEFAULT_N_STRIDES,
               tol: float = DEFAULT_TOL, target: Any = None, target_tol: float = 1e-4) -> Basin:
    """Basin of attraction on a grid of two section coordinates (others at ``center``).

    Arrays are (len(values0), len(values1)). Without ``target`` a start counts as
    converged if it settles on *a* periodic gait (for SLIP: the one on its own energy
    level, since strides conserve energy).
    """
    ctrl_kw = {"action": action, "policy": policy}
    _controller(action, policy)
    c0, c1 = _coord(model, coordinates[0]), _coord(model, coordinates[1])
    if c0 == c1:
        raise ValueError("the two grid coordinates must differ")
    x0 = np.asarray(center, dtype=np.float64).reshape(-1)
    v0 = np.asarray(values0, dtype=np.float64).reshape(-1)
    v1 = np.asarray(values1, dtype=np.float64).reshape(-1)
    tgt = None if target is None else np.asarray(target, dtype=np.float64)
    shape = (v0.size, v1.size)
    outcome = np.empty(shape, dtype=object)
    fails = np.empty(shape, dtype=object)
    strides = np.zeros(shape, dtype=int)
    finals = np.zeros(shape + (x0.size,))
    starts = []
    for a in v0:
        for b in v1:
            x = x0.copy()
            x[c0], x[c1] = a, b
            starts.append(x)
    results = iter(_outcomes(model, starts, ctrl_kw, n_strides, tol, tgt, target_tol))
    for i in range(v0.size):
        for j in range(v1.size):
            o, f, k, last = next(results)
            outcome[i, j], fails[i, j], strides[i, j], finals[i, j] = o, f, k, last
    code = np.vectorize(lambda o: OUTCOME_CODES[o], otypes=[int])(outcome)
    return Basin((model.state_names[c0], model.state_names[c1]), (v0, v1), outcome, code, fails,
                 strides, finals, {"center": x0.tolist(), "n_strides": n_strides, "tol": tol})


# --- ground steps ---------------------------------------------------------------------------
@dataclass
class StepTolerance:
    """Largest single ground step survived [m] up and down (``h_max`` if never failed),
    with the failure seen just beyond each edge."""

    up: float
    down: float
    up_failure: str | None
    down_failure: str | None
    resolution: float
    n_after: int


def _survives(model, state, ctrl_kw, h, n_after) -> tuple[bool, str | None]:
    grounds = [h] * (n_after + 1)  # one step at the first stance, flat after it
    r = rollout(model, state, n_strides=n_after + 1, grounds=grounds, **ctrl_kw)
    return r.failure is None, r.failure


def _largest(model, state, ctrl_kw, sign, h_max, n_after, resolution):
    probes = np.linspace(0.0, h_max, STEP_SCAN + 1)[1:]
    ok_h, bad_h, bad_why = 0.0, None, None
    # h = 0 and every probe in one lockstep batch of runs
    heights = [0.0] + [sign * h for h in probes]
    runs = rollouts(model, np.tile(state, (len(heights), 1)), n_strides=n_after + 1,
                    grounds=[[h] * (n_after + 1) for h in heights], **ctrl_kw)
    if runs[0].failure is not None:
        return 0.0, runs[0].failure
    for h, r in zip(probes, runs[1:]):
        if r.failure is None:
            ok_h = h
        else:
            bad_h, bad_why = h, r.failure
            break
    if bad_h is None:
        return float(h_max), None
    lo, hi = ok_h, bad_h
    for _ in range(STEP_BISECT):
        if hi - lo <= resolution:
            break
        mid = 0.5 * (lo + hi)
        ok, why = _survives(model, state, ctrl_kw, sign * mid, n_after)
        if ok:
            lo = mid
        else:
            hi, bad_why = mid, why
    return float(lo), bad_why


def max_step_height(model: Model, state: Any, action: Any = None, policy: Any = None, *,
                    h_max: float = 0.5, n_after: int = 20, resolution: float = 1e-4
                    ) -> StepTolerance:
    """Largest single ground step up and down [m] survived from ``state``.

    The first stance is on ground raised (or lowered) by h, every later one on that new
    level; surviving means no failure in the ``n_after`` strides after the step. The
    first failing height is bracketed on ``STEP_SCAN`` probes in (0, h_max], then
    bisected to ``resolution`` [m] (assumes survival is monotone below that bracket).
    """
    ctrl_kw = {"action": action, "policy": policy}
    _controller(action, policy)
    if not (h_max > 0 and math.isfinite(h_max)):
        raise ValueError(f"h_max must be finite and > 0 m, got {h_max!r}")
    if not (resolution > 0):
        raise ValueError(f"resolution must be > 0 m, got {resolution!r}")
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    up, why_up = _largest(model, x, ctrl_kw, +1.0, h_max, n_after, resolution)
    down, why_down = _largest(model, x, ctrl_kw, -1.0, h_max, n_after, resolution)
    return StepTolerance(up, down, why_up, why_down, resolution, n_after)


# --- rough terrain --------------------------------------------------------------------------
@dataclass
class TerrainSurvival:
    """Strides survived per seed (capped at ``max_strides``) on terrain of ``roughness`` [m]."""

    roughness: float
    seeds: np.ndarray
    strides: np.ndarray
    failures: list[str | None]
    max_strides: int

    @property
    def mean(self) -> float:
        return float(np.mean(self.strides))

    @property
    def median(self) -> float:
        return float(np.median(self.strides))

    @property
    def survived_all(self) -> float:
        """Fraction of seeds that completed every stride."""
        return float(np.mean(self.strides >= self.max_strides))

    def to_dict(self) -> dict[str, Any]:
        return {"roughness": self.roughness, "seeds": self.seeds.tolist(),
                "strides": self.strides.tolist(), "failures": self.failures,
                "max_strides": self.max_strides, "mean": self.mean, "median": self.median,
                "survived_all": self.survived_all}


def terrain_survival(model: Model, state: Any, action: Any = None, policy: Any = None, *,
                     roughness: float = 0.02, seeds: Sequence[int] | int = 20,
                     max_strides: int = 100, env_id: str | None = None,
                     env_kwargs: dict[str, Any] | None = None) -> TerrainSurvival:
    """Strides survived on random terrain, one run per seed.

    Model mode (``env_id=None``): stance k's ground is U(-roughness, roughness) [m],
    drawn from ``numpy.random.default_rng(seed)``. Env mode: ``gym.make(env_id,
    roughness=roughness, **env_kwargs)``, reset with ``seed`` and
    ``options={"state": state}``, stepping until termination or ``max_strides``;
    "strides survived" counts steps without a failure (``info["failure"]``). ``model``
    is unused in env mode (may be None). ``seeds``: a count (0..n-1) or explicit seeds.
    """
    ctrl_kw = {"action": action, "policy": policy}
    ctrl = _controller(action, policy)
    if not (roughness >= 0 and math.isfinite(roughness)):
        raise ValueError(f"roughness must be finite and >= 0 m, got {roughness!r}")
    if not (isinstance(max_strides, (int, np.integer)) and max_strides >= 1):
        raise ValueError(f"max_strides must be an integer >= 1, got {max_strides!r}")
    seed_list = np.arange(seeds) if isinstance(seeds, (int, np.integer)) else np.asarray(seeds)
    x0 = np.asarray(state, dtype=np.float64).reshape(-1)
    counts, fails = [], []
    if env_id is None:  # every seed in one lockstep batch of runs
        grounds = [np.random.default_rng(int(seed)).uniform(-roughness, roughness,
                                                             size=max_strides)
                   for seed in seed_list]
        runs = rollouts(model, np.tile(x0, (len(seed_list), 1)), n_strides=max_strides,
                        grounds=grounds, **ctrl_kw)
        counts = [r.strides for r in runs]
        fails = [r.failure for r in runs]
    else:
        for seed in seed_list:
            n, why = _env_run(env_id, x0, ctrl, roughness, int(seed), max_strides,
                              env_kwargs or {})
            counts.append(n)
            fails.append(why)
    return TerrainSurvival(float(roughness), seed_list, np.array(counts), fails, int(max_strides))


def _env_run(env_id, x0, ctrl, roughness, seed, max_strides, env_kwargs):
    import gymnasium as gym

    import slip_envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id, roughness=roughness, max_episode_steps=max_strides, **env_kwargs)
    try:
        obs, info = env.reset(seed=seed, options={"state": x0})
        state = np.asarray(info.get("state", obs), dtype=np.float64)
        n = 0
        for _ in range(max_strides):
            obs, _, terminated, truncated, info = env.step(ctrl(state).astype(np.float32))
            if info.get("failure") is not None:
                return n, info["failure"]
            n += 1
            state = np.asarray(env.unwrapped.state, dtype=np.float64)
            if terminated or truncated:
                break
        return n, None
    finally:
        env.close()
