"""How much survival any policy can get out of Hopper-v0: dynamic programming on the pitch map.

The impulse hopper's pitch map is linear (``slip_envs.analysis.hopper_maps.pitch_map_ab``):
a stride from the liftoff state x = (θ, θ̇) with foot placement u and the pitch-rate kick w
(drawn after u is chosen) ends at

    x' = A x + B sat(u) + A e₂ w,      sat(u) = clip(u, −dx_max, dx_max),  w ~ N(0, σ²),

and the episode ends (a fall) when |θ'| > θ_limit. Survival of an episode is reaching the
200-stride time limit. With V_0 = 1 and

    V_{k+1}(x) = max_u E_w[ 1{|θ'| ≤ θ_limit} V_k(x') ],

V_k(x) is the largest probability over *all* policies (any function of the state and the
strides left) of surviving k more strides from x. Its mean over the reset distribution
(θ, θ̇ ~ U(−n, n)) is the survival ceiling at that kick level; the trapezoid of the
ceilings over the robustness levels is the ceiling of the survival AUC (an optimum per
level: a single policy that does not know the level can only do worse). The same
recursion with u fixed to a policy's action (policy evaluation) gives that policy's
survival on the same grid.

The grid's values are estimates, not bounds: interpolation and the action grid err
either way by a fraction of a point. Two runs in the env bracket the optimum from
below. :class:`CeilingPolicy` takes at every stride the action that is optimal for the
first stride of the 200-stride problem (a stationary policy; the exact optimum may
change its action as the strides left run out), and the baselines and learned policies
run beside it on the same paired episodes.

Numerics: V on a regular (θ, θ̇) grid over |θ| ≤ θ_limit (beyond it the stride has
failed) and |θ̇| ≤ THETA_DOT_MAX (0 outside: from there no action in the box saves the
pitch), with bilinear interpolation; the action is maximised over a grid of the action
box. With z = A x + B u (the state before the kick) the kick only shifts z along A e₂, so
each iteration first tabulates W(z) = E_w[1{|θ_z + A12 w| ≤ θ_limit} V(z + A e₂ w)] and
then maximises W(A x + B u) over u: O(grid × (nodes + actions)) per stride. W's pitch
axis extends |A12|·KICK_CUT·σ beyond the limit, since a kick can bring such a pre-kick
pitch back inside it. The kick expectation is Gauss–Legendre quadrature over the
interval of kicks that end the stride within the limit, so the fall's indicator is
never integrated across.

Run ``python -m slip_envs.agents.hopper_ceiling --out docs/figures/full`` (JSON, PNG);
``--model runs/full/Hopper-v0/ppo/curriculum …`` adds saved learned policies, run on the
same episodes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.agents.disturbance import HOPPER_ID, ROUGH_MULTIPLES, disturbance
from slip_envs.agents.policy import Policy, as_batch

#: grid: θ over [−θ_limit, θ_limit] and θ̇ over [−THETA_DOT_MAX, THETA_DOT_MAX] [rad/s]
N_THETA = 161
N_THETA_DOT = 241
THETA_DOT_MAX = 6.0
#: actions tried per stride over the action box [count]
N_ACTIONS = 101
#: Gauss–Legendre nodes of the kick expectation over the surviving interval [count]
N_NODES = 32
#: the kick's normal density is integrated over ±KICK_CUT σ [σ] (mass outside: 2e-9)
KICK_CUT = 6.0
#: strides of an episode (Hopper-v0's time limit)
HORIZON = 200
#: paired episodes per level of the full preset (train.py --preset full)
PRESET_EPISODES = 30
#: tie tolerance of the greedy action: among actions within this of the best value, the
#: one nearest the deadbeat PD's action is taken [probability]
TIE = 1e-9


@numba.njit(cache=True, inline="always")
def _interp(V, t0, dt, s0, ds, t, s):
    """Bilinear interpolation of V[i, j] at (θ, θ̇) = (t, s); 0 outside the grid."""
    fi = (t - t0) / dt
    fj = (s - s0) / ds
    n, m = V.shape
    if not (fi >= 0.0 and fi <= n - 1 and fj >= 0.0 and fj <= m - 1):
        return 0.0
    i = min(int(fi), n - 2)
    j = min(int(fj), m - 2)
    a = fi - i
    b = fj - j
    return ((1 - a) * ((1 - b) * V[i, j] + b * V[i, j + 1])
            + a * ((1 - b) * V[i + 1, j] + b * V[i + 1, j + 1]))


@numba.njit(cache=True)
def _kick_expectation(V, t0, dt, s0, ds, tw0, n_w, et, es, sigma, xg, wg, limit, cut):
    """W[i, j] = E_w[1{|θ_z + et w| ≤ limit} V(z + (et, es) w)], w ~ N(0, σ²), at the
    pre-kick states z = (tw0 + i dt, s0 + j ds), i < n_w: W's pitch axis is wider than V's
    (a kick can bring a pitch beyond the limit back inside it). The indicator is handled
    exactly: w is integrated over the interval where the pitch ends within the limit (cut
    to ±cut·σ), by Gauss–Legendre nodes xg, weights wg on [−1, 1] with the normal density."""
    m = V.shape[1]
    W = np.zeros((n_w, m))
    c = 1.0 / (sigma * math.sqrt(2.0 * math.pi)) if sigma > 0.0 else 0.0
    for i in range(n_w):
        t = tw0 + i * dt
        for j in range(m):
            s = s0 + j * ds
            if sigma == 0.0:
                W[i, j] = _interp(V, t0, dt, s0, ds, t, s) if abs(t) <= limit else 0.0
                continue
            a = -cut * sigma
            b = cut * sigma
            if et > 0.0:
                a = max(a, (-limit - t) / et)
                b = min(b, (limit - t) / et)
            elif et < 0.0:
                a = max(a, (limit - t) / et)
                b = min(b, (-limit - t) / et)
            elif abs(t) > limit:
                b = a
            if b <= a:
                continue
            h = 0.5 * (b - a)
            mid = 0.5 * (a + b)
            acc = 0.0
            for q in range(xg.size):
                w = mid + h * xg[q]
                acc += wg[q] * math.exp(-0.5 * (w / sigma) ** 2) * _interp(
                    V, t0, dt, s0, ds, t + et * w, s + es * w)
            W[i, j] = acc * h * c
    return W


@numba.njit(cache=True)
def _greedy(W, t0, dt, s0, ds, A, B, us, X, ref, tie=TIE):
    """For every state row of X: max over us of W(A x + B u) (W's axes t0, dt, s0, ds), and
    the maximiser: among the actions within ``tie`` of the maximum, the one nearest
    ref[row]."""
    N = X.shape[0]
    best = np.empty(N)
    arg = np.empty(N)
    vals = np.empty(us.size)
    for r in range(N):
        zt = A[0, 0] * X[r, 0] + A[0, 1] * X[r, 1]
        zs = A[1, 0] * X[r, 0] + A[1, 1] * X[r, 1]
        vb = -1.0
        for k in range(us.size):
            vals[k] = _interp(W, t0, dt, s0, ds, zt + B[0] * us[k], zs + B[1] * us[k])
            vb = max(vb, vals[k])
        a = us[0]
        d = math.inf
        for k in range(us.size):
            if vals[k] >= vb - tie and abs(us[k] - ref[r]) < d:
                a = us[k]
                d = abs(us[k] - ref[r])
        best[r] = vb
        arg[r] = a
    return best, arg


@numba.njit(cache=True)
def _evaluate(W, t0, dt, s0, ds, A, B, X, U):
    """W(A x + B u) for every row of X with its action U[row]."""
    N = X.shape[0]
    out = np.empty(N)
    for r in range(N):
        out[r] = _interp(W, t0, dt, s0, ds, A[0, 0] * X[r, 0] + A[0, 1] * X[r, 1] + B[0] * U[r],
                         A[1, 0] * X[r, 0] + A[1, 1] * X[r, 1] + B[1] * U[r])
    return out


@dataclass
class Grid:
    """The pitch map, its grid and the kick quadrature at one kick std σ [rad/s]."""

    A: np.ndarray
    B: np.ndarray
    limit: float
    dx_max: float
    sigma: float
    theta: np.ndarray  #: V's pitch axis, ±θ_limit [rad]
    theta_dot: np.ndarray
    nodes: np.ndarray  #: Gauss–Legendre nodes on [−1, 1]
    weights: np.ndarray

    @classmethod
    def for_env(cls, env: gym.Env, sigma: float, n_theta: int = N_THETA,
                n_theta_dot: int = N_THETA_DOT, theta_dot_max: float = THETA_DOT_MAX,
                n_nodes: int = N_NODES) -> "Grid":
        from slip_envs.analysis import hopper_maps as hm

        e = env.unwrapped
        p = e.model.params
        if p.vertical != "impulse" or p.pitch_control == "continuous":
            raise ValueError("the ceiling needs the impulse hopper with discrete pitch control "
                             "(its pitch map is linear)")
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"kick std must be finite and >= 0, got {sigma!r}")
        A, B = hm.pitch_map_ab(p)
        xg, wg = np.polynomial.legendre.leggauss(n_nodes)
        return cls(np.asarray(A, float), np.asarray(B, float).reshape(-1), float(e.theta_limit),
                   float(e.dx_max), float(sigma),
                   np.linspace(-e.theta_limit, e.theta_limit, n_theta),
                   np.linspace(-theta_dot_max, theta_dot_max, n_theta_dot),
                   xg, wg)

    @property
    def _axes(self) -> tuple[float, float, float, float]:
        """V's axes: θ start and step, θ̇ start and step."""
        t, s = self.theta, self.theta_dot
        return float(t[0]), float(t[1] - t[0]), float(s[0]), float(s[1] - s[0])

    @property
    def n_pad(self) -> int:
        """Extra pitch nodes on each side of W's axis: a pre-kick pitch up to
        |A12|·KICK_CUT·σ beyond the limit can still end the stride within it."""
        dt = float(self.theta[1] - self.theta[0])
        return int(math.ceil(abs(self.A[0, 1]) * KICK_CUT * self.sigma / dt))

    @property
    def w_axes(self) -> tuple[float, float, float, float]:
        """W's axes: V's, with the pitch axis padded by :attr:`n_pad` nodes each side."""
        t0, dt, s0, ds = self._axes
        return t0 - self.n_pad * dt, dt, s0, ds

    def points(self) -> np.ndarray:
        T, S = np.meshgrid(self.theta, self.theta_dot, indexing="ij")
        return np.column_stack([T.ravel(), S.ravel()])

    def kick_expectation(self, V: np.ndarray) -> np.ndarray:
        e = self.A[:, 1]  # A e₂: the kick's effect on (θ', θ̇')
        return _kick_expectation(V, *self._axes, self.w_axes[0], V.shape[0] + 2 * self.n_pad,
                                 float(e[0]), float(e[1]), self.sigma, self.nodes,
                                 self.weights, self.limit, KICK_CUT)

    def actions(self, n: int = N_ACTIONS) -> np.ndarray:
        return np.linspace(-self.dx_max, self.dx_max, n)

    def clipped(self, policy: Policy | None, X: np.ndarray) -> np.ndarray:
        """``policy``'s foot placement at every row of X, clipped to the action box as the
        env clips it; zeros for no policy."""
        if policy is None:
            return np.zeros(X.shape[0])
        return np.clip(policy.action_batch(X)[:, 0], -self.dx_max, self.dx_max)


def value_iteration(grid: Grid, horizon: int = HORIZON, policy: Policy | None = None,
                    n_actions: int = N_ACTIONS, ref: Policy | None = None) -> np.ndarray:
    """W_{horizon−1}, from W_k(z) = E_w[1{|θ'| ≤ limit} V_k(z + A e₂ w)], with V_k the
    optimal (``policy`` None; ties towards ``ref``) or ``policy``'s survival probability
    over k strides. The survival over ``horizon`` strides from x is then
    W(A x + B u(x)) (:func:`survival_from`)."""
    X = grid.points()
    shape = (grid.theta.size, grid.theta_dot.size)
    V = np.ones(shape)
    us = grid.actions(n_actions)
    fixed = None if policy is None else grid.clipped(policy, X)
    refs = grid.clipped(ref, X)
    W = grid.kick_expectation(V)
    for _ in range(horizon - 1):
        if fixed is None:
            V = _greedy(W, *grid.w_axes, grid.A, grid.B, us, X, refs)[0].reshape(shape)
        else:
            V = _evaluate(W, *grid.w_axes, grid.A, grid.B, X, fixed).reshape(shape)
        W = grid.kick_expectation(V)
    return W


def survival_from(grid: Grid, W: np.ndarray, X0: np.ndarray,
                  policy: Policy | None = None, n_actions: int = N_ACTIONS,
                  ref: Policy | None = None) -> np.ndarray:
    """Survival probability from each row of X0 over the strides ``W`` was computed for
    (:func:`value_iteration`): optimal, or ``policy``'s when given (then W must come from
    the same policy's evaluation)."""
    X0 = as_batch(X0)
    if policy is None:
        return _greedy(W, *grid.w_axes, grid.A, grid.B, grid.actions(n_actions), X0,
                       grid.clipped(ref, X0))[0]
    return _evaluate(W, *grid.w_axes, grid.A, grid.B, X0, grid.clipped(policy, X0))


class CeilingPolicy(Policy):
    """The survival-optimal policy of one kick level, made stationary: at every stride the
    action maximising E_w[V_{K−1}] (optimal for the first stride of the K-stride problem;
    its survival in the env is a lower bound on the optimum), ties broken towards
    ``ref``'s action (the deadbeat PD). Its actions come from a table, so
    it has no Jacobian (``jacobian`` is that of ``ref``: where the ceiling policy agrees
    with the deadbeat PD, the interior, their closed loops are the same)."""

    def __init__(self, grid: Grid, W: np.ndarray, ref: Policy, n_actions: int = N_ACTIONS,
                 name: str = "survival_optimal") -> None:
        self.grid, self.W, self.ref = grid, W, ref
        self.us = grid.actions(n_actions)
        self.name = name

    def action_batch(self, states: Any) -> np.ndarray:
        X = np.ascontiguousarray(as_batch(states)[:, :2], dtype=np.float64)
        return _greedy(self.W, *self.grid.w_axes, self.grid.A, self.grid.B, self.us, X,
                       self.grid.clipped(self.ref, X))[1].reshape(-1, 1)

    def action(self, state: np.ndarray) -> np.ndarray:
        return self.action_batch(np.asarray(state, dtype=np.float64).reshape(1, -1))[0]

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        return self.ref.jacobian(state)


def _reset_states(env: gym.Env, n: int) -> np.ndarray:
    """A uniform n×n grid of cell centres over the reset box (θ, θ̇) ~ U(−r, r)²."""
    r = float(env.unwrapped.reset_noise)
    c = (np.arange(n) + 0.5) / n * 2 * r - r
    T, S = np.meshgrid(c, c, indexing="ij")
    return np.column_stack([T.ravel(), S.ravel()])


def _monte_carlo(policy: Policy, level: float, episodes: int, seed: int) -> np.ndarray:
    """Survived (0/1) of the paired episodes seed, seed + 1, … at one kick level."""
    from slip_envs.agents.evaluate import run_episodes_batch

    st = run_episodes_batch(policy, HOPPER_ID, list(range(seed, seed + episodes)), [level])[0]
    return st.survived.astype(np.float64)


def _paired(opt: list[np.ndarray], base: list[np.ndarray], multiples: tuple[float, ...],
            n: int, per_seed: bool = False) -> dict[str, Any]:
    """Paired AUC difference (a policy − the deadbeat PD) on the first n episodes. ``opt``:
    per level, survived of shape (E,) (no training seed: bootstrap over episodes) or
    (S, E) with ``per_seed`` (a learned policy: the two-stage bootstrap over seeds and
    episodes)."""
    from slip_envs.agents.stats import paired_difference, summarize, survival_auc

    a = survival_auc(np.stack([o[..., :n] for o in opt], axis=-1), multiples)
    b = survival_auc(np.stack([x[:n] for x in base], axis=-1), multiples)
    d = paired_difference(a, b) if per_seed else summarize(a - b, per_seed=False)
    return {"episodes": n, "auc": float(a.mean()), "auc_deadbeat_pd": float(b.mean()),
            "difference": d.to_json()}


def ceiling(multiples: tuple[float, ...] = ROUGH_MULTIPLES, mc_episodes: int = 1000,
            eval_seed: int = 0, progress: bool = True,
            learned: dict[str, list[tuple[int, Policy]]] | None = None,
            **grid_kw: Any) -> dict[str, Any]:
    """At every level: the survival ceiling and the named baselines' survival on the grid
    (mean over the reset box), and by Monte Carlo in the env (``mc_episodes`` paired
    episodes) for the baselines, the ceiling policy and the ``learned`` policies
    ({name: [(seed, policy)]}, survival averaged over their seeds); the AUCs, and the
    paired AUC differences against the deadbeat PD on the preset's first 30 episodes and
    on all of them."""
    from slip_envs.agents.hopper_baselines import baselines
    from slip_envs.agents.stats import survival_auc

    d = disturbance(HOPPER_ID)
    env = gym.make(HOPPER_ID)
    base = baselines(env)
    ref = base["deadbeat_pd"]
    X0 = _reset_states(env, 20)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    opt: list[np.ndarray] = []  # survived per episode at each level, survival-optimal
    db: list[np.ndarray] = []  # and deadbeat PD
    learned_surv: dict[str, list[np.ndarray]] = {}  # (seeds, episodes) per level
    for m in multiples:
        sigma = float(m) * d.rough
        g = Grid.for_env(env, sigma, **grid_kw)
        W = value_iteration(g, ref=ref)
        row: dict[str, Any] = {"multiple": float(m), "level": sigma,
                               "ceiling_grid": float(survival_from(g, W, X0, ref=ref).mean())}
        for n, p in base.items():
            row[f"{n}_grid"] = float(survival_from(g, value_iteration(g, policy=p), X0,
                                                   policy=p).mean())
        if mc_episodes > 0:
            opt.append(_monte_carlo(CeilingPolicy(g, W, ref), sigma, mc_episodes,
                                    eval_seed))
            row["survival_optimal_mc"] = float(opt[-1].mean())
            for n, p in base.items():
                surv = _monte_carlo(p, sigma, mc_episodes, eval_seed)
                row[f"{n}_mc"] = float(surv.mean())
                if n == "deadbeat_pd":
                    db.append(surv)
            for n, runs in (learned or {}).items():
                surv = np.stack([_monte_carlo(p, sigma, mc_episodes, eval_seed)
                                 for _, p in runs])
                row[f"{n}_mc"] = float(surv.mean())
                learned_surv.setdefault(n, []).append(surv)
        rows.append(row)
        if progress:
            print(f"[{time.perf_counter() - t0:6.1f} s] σ = {sigma:.3f} rad/s: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in row.items()
                              if k not in ("multiple", "level")), flush=True)
    env.close()
    auc = {k: float(survival_auc(np.array([r[k] for r in rows]), multiples))
           for k in rows[0] if k not in ("multiple", "level")}
    sizes = sorted({min(PRESET_EPISODES, mc_episodes), mc_episodes}) if mc_episodes > 1 else []
    paired = {"survival_optimal": [_paired(opt, db, multiples, n) for n in sizes]}
    for name, surv in learned_surv.items():
        paired[name] = [_paired(surv, db, multiples, n, per_seed=True) for n in sizes]
    return {"env_id": HOPPER_ID, "multiples": list(multiples), "paired": paired,
            "levels": [r["level"] for r in rows], "rows": rows, "auc": auc,
            "grid": {"n_theta": grid_kw.get("n_theta", N_THETA),
                     "n_theta_dot": grid_kw.get("n_theta_dot", N_THETA_DOT),
                     "theta_dot_max": grid_kw.get("theta_dot_max", THETA_DOT_MAX),
                     "n_actions": N_ACTIONS, "n_nodes": grid_kw.get("n_nodes", N_NODES),
                     "horizon": HORIZON, "reset_states": int(X0.shape[0])},
            "mc_episodes": mc_episodes, "eval_seed": eval_seed,
            "wall_seconds": time.perf_counter() - t0}


def plot_ceiling(res: dict[str, Any], path: Path) -> None:
    """Survival against the kick level: the ceiling (grid), the survival-optimal policy
    and every other policy in the env (Monte Carlo); the baselines' grid values stay in
    the JSON."""
    from slip_envs.agents.figures import _legend_outside, _plt, _style

    plt = _plt()
    x = np.asarray(res["levels"])
    fig, ax = plt.subplots(figsize=(7.6, 4.3))
    keys = ["ceiling_grid"] + [k for k in res["rows"][0] if k.endswith("_mc")]
    labels = {"ceiling_grid": "ceiling: best over all policies (DP grid)",
              "survival_optimal_mc": "survival-optimal policy, run in the env"}
    for i, k in enumerate(keys):
        st = _style(i)
        y = 100.0 * np.array([r[k] for r in res["rows"]])
        label = labels.get(k, k.removesuffix("_mc"))
        ax.plot(x, y, ls=st["ls"], marker=st["marker"], color=st["color"], ms=4, lw=1.3,
                label=f"{label} (AUC {100 * res['auc'][k]:.1f} %)")
    ax.axvline(disturbance(HOPPER_ID).rough, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel(disturbance(HOPPER_ID).axis_label)
    ax.set_ylabel("survival over 200 strides [% of episodes]")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    ax.set_title("Hopper-v0: survival ceiling (dynamic programming) and the policies\n"
                 f"policies: {res['mc_episodes']} paired env episodes per level "
                 "(dotted line: the rough level)", fontsize=9)
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m slip_envs.agents.hopper_ceiling",
                                 description="Hopper-v0's survival ceiling over all policies "
                                             "(dynamic programming) against its baselines")
    ap.add_argument("--episodes", type=int, default=1000,
                    help="Monte Carlo episodes per level in the env (0: grid only)")
    ap.add_argument("--eval-seed", type=int, default=0, help="seed of the first episode")
    ap.add_argument("--model", nargs="*", default=[],
                    help="saved Hopper-v0 models (train.py layout) to run on the same episodes")
    ap.add_argument("--out", default=".", help="output directory")
    args = ap.parse_args(argv)
    if args.episodes < 0:
        print(f"error: --episodes must be >= 0, got {args.episodes}", file=sys.stderr)
        return 2
    from slip_envs.agents.train import load_saved_or_say

    learned = load_saved_or_say(args.model, HOPPER_ID)
    if learned is None:
        return 2
    res = ceiling(mc_episodes=args.episodes, eval_seed=args.eval_seed, learned=learned)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "Hopper-v0_ceiling.json").write_text(json.dumps(res, indent=1))
    plot_ceiling(res, out / "Hopper-v0_ceiling.png")
    print(f"wrote {out / 'Hopper-v0_ceiling.json'} and .png in {res['wall_seconds']:.1f} s")
    for k, v in res["auc"].items():
        print(f"  AUC {k}: {100 * v:.1f} %")
    for name, rows in res["paired"].items():
        for p in rows:
            d = p["difference"]
            ci = ("no interval" if d["ci"] is None
                  else f"[{100 * d['ci'][0]:+.1f}, {100 * d['ci'][1]:+.1f}]")
            print(f"  {name} − deadbeat_pd on {p['episodes']} paired episodes: "
                  f"{100 * d['mean']:+.1f} pts {ci}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
