"""The trainer's figures: robustness curves, learning curves, return maps, multipliers,
phase portraits. Every axis names its quantity and unit; legends sit outside the data.

Each ``plot_*`` function draws one PNG and returns nothing; the data come from
:mod:`slip_envs.agents.evaluate` (per-policy evaluations), :mod:`slip_envs.agents.report`
(summaries with confidence intervals) and a training run's logs (Monitor files and the
EvalCallback's ``evaluations.npz``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from slip_envs.agents.disturbance import disturbance
from slip_envs.models.base import Model

#: strides drawn in the phase portraits
PHASE_STRIDES = 6
#: half-width of the return-map plots, relative to the fixed point's coordinate
RETURN_MAP_HALF_WIDTH = 0.15
#: samples of each return-map curve
RETURN_MAP_SAMPLES = 121
#: cobweb iterations
COBWEB_STRIDES = 12
#: moving-average window of the training-episode returns [episodes]
CURVE_WINDOW = 25
#: figure resolution [dots per inch]
DPI = 110
#: the phase plane (trajectory columns) drawn for each env; default: its first two
PHASE_PLANE: dict[str, tuple[str, str]] = {
    "slip_envs/SLIP-v0": ("y", "vy"),
    "slip_envs/Hopper-v0": ("theta", "theta_dot"),
    "slip_envs/SLIPPER-v0": ("phi", "phi_dot"),
    "slip_envs/FlywheelSLIP-v0": ("y", "vy"),
    "slip_envs/SpokedRunner-v0": ("y", "vy"),
}
#: symbol and unit of every state / trajectory coordinate the envs use
COORDINATES: dict[str, tuple[str, str]] = {
    "x": ("x", "m"), "y": ("y", "m"), "vx": ("v_x", "m/s"), "vy": ("v_y", "m/s"),
    "theta": ("θ", "rad"), "theta_dot": ("θ̇", "rad/s"), "y_dot": ("ẏ", "m/s"),
    "y_c": ("y_c", "m"), "vx_c": ("v_x,c", "m/s"), "phi": ("φ", "rad"),
    "phi_dot": ("φ̇", "rad/s"), "x_b": ("x_b", "m"), "y_b": ("y_b", "m"),
    "x_c": ("x_c", "m"), "l": ("l", "m"), "F": ("F", "N"), "dx": ("Δx", "m"),
    "delta": ("δ", "rad"), "beta": ("β", "rad"),
    "omega": ("ω", "rad/s"), "l_dot": ("l̇", "m/s"), "kappa": ("κ", "-"),
}
#: line styles cycled over policies, so that coinciding lines stay distinguishable
STYLES: tuple[tuple[str, str], ...] = (("-", "o"), ("--", "s"), ("-.", "^"), (":", "D"),
                                       ((0, (5, 1, 1, 1)), "v"), ((0, (3, 1)), "P"),
                                       ((0, (1, 1)), "X"), ((0, (8, 2)), "*"))


def coordinate_label(name: str, index: str = "") -> str:
    """``θ̇_n [rad/s]`` for ``("theta_dot", "n")``, ``y_(n+1) [m]`` for ``("y", "n+1")``;
    unknown names keep their own text."""
    sym, unit = COORDINATES.get(name, (name, ""))
    text = (f"{sym}_{index}" if len(index) == 1 else f"{sym}_({index})") if index else sym
    return f"{text} [{unit}]" if unit else text


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _slug(env_id: str) -> str:
    return env_id.split("/")[-1]


def _style(i: int) -> dict[str, Any]:
    ls, mk = STYLES[i % len(STYLES)]
    return {"ls": ls, "marker": mk, "color": f"C{i % 10}"}


def _legend_outside(ax: Any, **kw: Any) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7, **kw)


# --- robustness ------------------------------------------------------------------------------
def plot_robustness(env_id: str, levels: Sequence[float], curves: dict[str, dict[str, Any]],
                    path: Path, note: str = "") -> None:
    """Survival rate and mean strides survived against the disturbance level, one line per
    policy with its 95 % interval shaded (where one exists).

    ``curves[name]`` has "survival" and "strides": lists (one per level) of summaries
    ``{"mean": float, "ci": [lo, hi] | None}``, and "label" (legend text).
    """
    plt = _plt()
    d = disturbance(env_id)
    x = np.asarray(levels, dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2))
    for i, (name, c) in enumerate(curves.items()):
        st = _style(i)
        for ax, key, scale in ((axes[0], "survival", 100.0), (axes[1], "strides", 1.0)):
            m = np.array([np.nan if s["mean"] is None else s["mean"] for s in c[key]]) * scale
            ax.plot(x, m, ls=st["ls"], marker=st["marker"], color=st["color"], ms=4, lw=1.3,
                    label=c.get("label", name))
            if all(s["ci"] is not None for s in c[key]):
                lo = np.array([s["ci"][0] for s in c[key]]) * scale
                hi = np.array([s["ci"][1] for s in c[key]]) * scale
                ax.fill_between(x, lo, hi, color=st["color"], alpha=0.15, lw=0)
    for ax in axes:
        ax.axvline(d.rough, color="0.6", lw=0.8, ls=":")
        ax.set_xlabel(d.axis_label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("survival rate [% of episodes]")
    axes[0].set_ylim(-3, 103)
    axes[1].set_ylabel("mean strides survived [strides]")
    axes[0].set_title("survival (dotted line: the rough level)", fontsize=9)
    axes[1].set_title("strides survived (of at most 200)", fontsize=9)
    _legend_outside(axes[1])
    fig.suptitle(f"{_slug(env_id)}: robustness to the disturbance" + (f"\n{note}" if note else ""),
                 fontsize=10, y=1.06)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)


# --- learning curves ---------------------------------------------------------------------------
def read_monitor(monitor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps, returns) of the training episodes of every Monitor file, in time order."""
    rows = []
    for f in sorted(Path(monitor_dir).glob("*.monitor.csv")):
        for line in f.read_text().splitlines()[2:]:  # skip the JSON comment and the header
            r, n, t = line.split(",")[:3]
            rows.append((float(t), float(r), int(n)))
    if not rows:
        return np.zeros(0), np.zeros(0)
    rows.sort()
    arr = np.array(rows)
    return np.cumsum(arr[:, 2]), arr[:, 1]


def plot_learning_curves(env_id: str, runs: dict[str, list[Path]],
                         baseline_returns: dict[str, float], path: Path) -> None:
    """One panel per learned policy (algorithm and training condition), one colour per
    seed: the moving average of the training episodes' returns (the *stochastic* policy on
    the training envs) and the EvalCallback's deterministic evaluations (mean ± std).
    Baselines' nominal evaluation returns are horizontal reference lines, each with its
    own dash pattern and marker positions, so lines at the same height stay apart."""
    plt = _plt()
    names = list(runs)
    fig, axes = plt.subplots(1, max(len(names), 1), figsize=(5.6 * max(len(names), 1), 4.0),
                             squeeze=False)
    for ax, name in zip(axes[0], names):
        xmax = 1.0
        for k, run_dir in enumerate(runs[name]):
            color = f"C{k % 10}"
            seed = run_dir.name
            ts, rets = read_monitor(run_dir / "monitor")
            if ts.size:
                w = min(CURVE_WINDOW, ts.size)
                ma = np.convolve(rets, np.ones(w) / w, mode="valid")
                ax.plot(ts[w - 1:], ma, "-", color=color, lw=1.0,
                        label=f"{seed}: training (stochastic), mean of {w} episodes")
                xmax = max(xmax, float(ts[-1]))
            npz = run_dir / "eval" / "evaluations.npz"
            if npz.is_file():
                dd = np.load(npz)
                m, s = dd["results"].mean(axis=1), dd["results"].std(axis=1)
                ax.errorbar(dd["timesteps"], m, yerr=s, fmt="o", color=color, ms=3, lw=0.8,
                            capsize=2, label=f"{seed}: evaluation (deterministic) ± std")
                if dd["timesteps"].size:
                    xmax = max(xmax, float(dd["timesteps"][-1]))
        for j, (bname, ret) in enumerate(baseline_returns.items()):
            st = _style(j + 3)
            n_marks = 6
            xs = xmax * (np.arange(n_marks) + (j + 1) / (len(baseline_returns) + 1)) / n_marks
            ax.axhline(ret, ls=st["ls"], lw=0.9, color=st["color"])
            ax.plot(xs, np.full(n_marks, ret), st["marker"], color=st["color"], ms=4, ls="none",
                    label=f"{bname} (baseline, nominal): {ret:.1f}")
        ax.set_xlabel("timesteps [strides]")
        ax.set_ylabel("episode return [sum of per-stride rewards]")
        ax.set_title(f"{name}", fontsize=9)
        ax.grid(alpha=0.3)
        _legend_outside(ax)
    fig.suptitle(f"{_slug(env_id)}: learning curves (training returns: stochastic policy on the "
                 f"training condition; evaluations: deterministic policy)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)


# --- the closed loop ---------------------------------------------------------------------------
def _panels(n: int, size: float = 3.8):
    plt = _plt()
    fig, axes = plt.subplots(1, n, figsize=(size * n, size), squeeze=False)
    fig.subplots_adjust(wspace=0.45)
    return fig, list(axes[0])


def _fmt(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.3f}"


def plot_multipliers(env_id: str, evals: dict[str, Any], path: Path) -> None:
    """The nontrivial and trivial multipliers of every policy's closed loop, unit circle."""
    from slip_envs.analysis import plots

    fig, axes = _panels(len(evals))
    for ax, (name, ev) in zip(axes, evals.items()):
        lam = ev.all_multipliers
        ok = np.isfinite(lam)
        plots.plot_multipliers(lam[ok], ev.trivial[ok], ax=ax,
                               title=f"{name}: ρ = {_fmt(ev.spectral_radius)}")
        ax.set_xlabel("Re λ [dimensionless]")
        ax.set_ylabel("Im λ [dimensionless]")
    fig.suptitle(f"{_slug(env_id)}: closed-loop Floquet multipliers at each fixed point")
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plots.close(fig)


def plot_return_maps(env_id: str, env: Any, evals: dict[str, Any],
                     policies: dict[str, Callable[[np.ndarray], np.ndarray]], seed: int,
                     path: Path) -> None:
    """One panel per policy. Energy-conserving 2-D maps (SLIP) are exactly 1-D on the
    energy level of the fixed point: P is drawn there and the cobweb is the true closed
    loop. Otherwise P is the slice through x* along coordinate 0 (the others held at x*)
    and the cobweb follows the true iterates of coordinate 0."""
    from slip_envs.agents.evaluate import _energy_index, _on_level, closed_loop_rollout
    from slip_envs.analysis import plots

    model: Model = env.unwrapped.model
    names = list(model.state_names)
    _, info = env.reset(seed=seed)
    x_reset = np.asarray(info["state"], dtype=np.float64)
    fig, axes = _panels(len(evals), 4.0)
    subs = set()
    for ax, (name, ev) in zip(axes, evals.items()):
        pol, fp = policies[name], ev.fixed_point
        if fp is None or not fp.converged:
            ax.set_title(f"{name}: no fixed point")
            ax.set_axis_off()
            continue
        xs = fp.state
        reducible = fp.energy is not None and xs.size == 2
        c = 1 - _energy_index(model, xs) if reducible else 0
        x0 = _on_level(model, x_reset, fp.energy) if reducible else x_reset
        half = max(RETURN_MAP_HALF_WIDTH * abs(xs[c]), 3.0 * abs(x0[c] - xs[c]), 1e-3)
        grid = np.linspace(xs[c] - half, xs[c] + half, RETURN_MAP_SAMPLES)

        def point(v: float) -> np.ndarray:
            x = xs.copy()
            x[c] = v
            return _on_level(model, x, fp.energy) if reducible else x

        def P(v: float) -> float:
            x = point(v)
            if not np.isfinite(x).all():
                return math.nan
            s = model.stride(x, np.atleast_1d(pol(x)))
            return math.nan if s.failure is not None else float(s.state[c])

        Px = np.array([P(v) for v in grid])
        if reducible:
            cob_start, cob_map = float(x0[c]), P
            sub = "on the energy level of each fixed point; cobweb: the closed loop"
        else:
            seq = closed_loop_rollout(pol, model, x0, COBWEB_STRIDES)[:, c]
            it = iter(seq[1:])
            cob_start, cob_map = float(seq[0]), (lambda _v: next(it, math.nan))
            sub = (f"P on the slice through x* along {names[c]}; cobweb: true iterates "
                   f"of {names[c]}")
        plots.plot_return_map(grid, Px, cobweb_start=cob_start, cobweb_map=cob_map,
                              n_cobweb=COBWEB_STRIDES, fixed_points=[float(xs[c])],
                              stable=[bool(ev.spectral_radius < 1.0)], ax=ax,
                              xlabel=coordinate_label(names[c], "n"),
                              ylabel=coordinate_label(names[c], "n+1"), title=name)
        subs.add(sub)
    fig.suptitle(f"{_slug(env_id)}: return maps with cobwebs ({'; '.join(sorted(subs))})",
                 fontsize=9)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plots.close(fig)


def _plane(tr: Any, a: str, b: str) -> np.ndarray:
    """Columns a and b of a trajectory; b = "<a>_dot" missing from the columns is the
    numerical time derivative of a, taken within each phase (flight, stance) so that the
    kinks at touchdown and liftoff are not smeared."""
    qa = tr.q[:, tr.names.index(a)]
    if b in tr.names:
        return np.column_stack([qa, tr.q[:, tr.names.index(b)]])
    t = np.asarray(tr.t, dtype=float)
    cut = np.flatnonzero((np.diff(t) <= 0) | (np.diff(np.asarray(tr.phase)) != 0)) + 1
    out = []
    for seg in np.split(np.arange(t.size), cut):
        if seg.size >= 2:
            out.append(np.column_stack([qa[seg], np.gradient(qa[seg], t[seg])]))
    return np.vstack(out) if out else np.zeros((0, 2))


def plot_phase(env_id: str, env: Any, policies: dict[str, Callable[[np.ndarray], np.ndarray]],
               seed: int, path: Path) -> None:
    """Continuous trajectories of every closed loop from the same reset state."""
    plt = _plt()
    model: Model = env.unwrapped.model
    _, info = env.reset(seed=seed)
    x = np.asarray(info["state"], dtype=np.float64)
    probe = model.stride(x, np.atleast_1d(next(iter(policies.values()))(x)), record=True)
    cols = probe.trajectory.names if probe.trajectory is not None else ()
    a, b = PHASE_PLANE.get(env_id, tuple(cols[:2]))
    if a not in cols or not (b in cols or b == f"{a}_dot"):
        a, b = cols[:2]
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for i, (name, pol) in enumerate(policies.items()):
        xi, pts = x.copy(), []
        for _ in range(PHASE_STRIDES):
            s = model.stride(xi, np.atleast_1d(pol(xi)), record=True)
            if s.trajectory is not None:
                pts.append(_plane(s.trajectory, a, b))
            if s.failure is not None:
                break
            xi = s.state
        if pts:
            tr = np.vstack(pts)
            st = _style(i)
            ax.plot(tr[:, 0], tr[:, 1], ls=st["ls"], color=st["color"], lw=1.0, label=name)
    ax.set_xlabel(coordinate_label(a))
    ax.set_ylabel(coordinate_label(b))
    ax.set_title(f"{_slug(env_id)}: phase portrait, {PHASE_STRIDES} strides from the same "
                 f"reset state", fontsize=9)
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
