"""Matplotlib (Agg) figures for return-map analysis. Each function takes arrays (and
optionally an Axes), draws, and saves a PNG if ``path`` is given; it returns the Figure.

* :func:`plot_multipliers` — Floquet multipliers against the unit circle.
* :func:`plot_return_map` — a 1-D return map x -> P(x) with the diagonal and a cobweb.
* :func:`plot_stability_region` — a two-parameter stability map (max |lambda| where
  stable, grey where periodic but unstable, white where there is no periodic gait).
* :func:`plot_phase_portrait` — trajectories in a 2-D state plane.
* :func:`plot_basin` — a basin of attraction on a grid.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110  #: resolution of saved PNGs [dots per inch]


def _axes(ax: Any, figsize: tuple[float, float] = (5.0, 4.0)):
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize)
    else:
        fig = ax.figure
    return fig, ax


def _save(fig, path: str | Path | None) -> None:
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI, bbox_inches="tight")


def close(fig) -> None:
    """Release a figure returned by these helpers."""
    plt.close(fig)


def plot_multipliers(multipliers: Sequence[complex] | np.ndarray, trivial: Sequence[bool] | None = None,
                     *, ax: Any = None, path: str | Path | None = None, title: str = "Floquet multipliers"):
    """Multipliers in the complex plane with the unit circle; trivial ones hollow."""
    lam = np.asarray(multipliers, dtype=complex).reshape(-1)
    triv = np.zeros(lam.size, bool) if trivial is None else np.asarray(trivial, bool).reshape(-1)
    fig, ax = _axes(ax, (4.2, 4.2))
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8, label="|λ| = 1")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    inside = np.abs(lam) < 1
    nt = ~triv
    ax.plot(lam[nt & inside].real, lam[nt & inside].imag, "o", color="tab:green", label="stable")
    ax.plot(lam[nt & ~inside].real, lam[nt & ~inside].imag, "o", color="tab:red", label="unstable")
    if triv.any():
        ax.plot(lam[triv].real, lam[triv].imag, "o", mfc="none", color="k", label="trivial")
    r = max(1.2, float(np.max(np.abs(lam[np.isfinite(lam)]), initial=0.0)) * 1.1)
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xlabel("Re λ [-]")
    ax.set_ylabel("Im λ [-]")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)  # beside the axes: never over a multiplier
    _save(fig, path)
    return fig


def plot_return_map(x: np.ndarray, Px: np.ndarray, *, cobweb_start: float | None = None,
                    cobweb_map: Any = None, n_cobweb: int = 20, fixed_points: Sequence[float] = (),
                    stable: Sequence[bool] = (), ax: Any = None, path: str | Path | None = None,
                    xlabel: str = "x_n", ylabel: str = "x_(n+1)", title: str = "return map"):
    """A 1-D return map sampled at ``x`` (values ``Px``, NaN where the stride fails).

    With ``cobweb_start`` and ``cobweb_map`` (a callable x -> P(x) or NaN), draws the
    cobweb of ``n_cobweb`` iterations. Fixed points are marked (filled = stable).
    """
    x = np.asarray(x, dtype=float)
    Px = np.asarray(Px, dtype=float)
    fig, ax = _axes(ax)
    ax.plot(x, Px, "-", color="tab:blue", label="P")
    lo = np.nanmin(np.concatenate([x, Px]))
    hi = np.nanmax(np.concatenate([x, Px]))
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="identity")
    if cobweb_start is not None and cobweb_map is not None:
        xs, ys = [cobweb_start], [cobweb_start]
        xn = cobweb_start
        for _ in range(n_cobweb):
            yn = float(cobweb_map(xn))
            if not np.isfinite(yn):
                break
            xs += [xn, yn]
            ys += [yn, yn]
            xn = yn
        ax.plot(xs, ys, "-", color="tab:orange", lw=0.8, label="cobweb")
    for i, fp in enumerate(fixed_points):
        st = bool(stable[i]) if i < len(stable) else False
        ax.plot([fp], [fp], "o", color="tab:green" if st else "tab:red",
                mfc=None if st else "none")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    _save(fig, path)
    return fig


def plot_stability_region(row_values: np.ndarray, col_values: np.ndarray, max_abs: np.ndarray,
                          stable: np.ndarray, exists: np.ndarray | None = None, *,
                          ax: Any = None, path: str | Path | None = None,
                          row_label: str = "row", col_label: str = "column",
                          title: str = "stability map", col_scale: float = 1.0,
                          row_scale: float = 1.0):
    """Stability map: colour = max|λ| of the most stable fixed point where stable.

    Rows are drawn on the y axis, columns on the x axis (labels should carry units) (values multiplied by
    ``row_scale``/``col_scale`` for display, e.g. 180/pi for degrees). Grey marks cells
    with periodic gaits that are all unstable; white, cells with none.
    """
    rv = np.asarray(row_values, float) * row_scale
    cv = np.asarray(col_values, float) * col_scale
    S = np.asarray(stable, bool)
    A = np.where(S, np.asarray(max_abs, float), np.nan)
    fig, ax = _axes(ax, (5.5, 4.2))
    if exists is not None:
        ex = np.asarray(exists, bool) & ~S
        ax.pcolormesh(cv, rv, np.where(ex, 1.0, np.nan), cmap="Greys", vmin=0, vmax=2.5,
                      shading="nearest")
    mesh = ax.pcolormesh(cv, rv, A, cmap="viridis", vmin=0.0, vmax=1.0, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="max |λ| (stable)")
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=mesh.cmap(0.35), label="stable gait (colour: max |λ|)")]
    if exists is not None:
        handles.append(Patch(facecolor="0.7", label="periodic gaits, all unstable"))
    handles.append(Patch(facecolor="white", edgecolor="0.5", label="no periodic gait"))
    # below the axes, outside the map
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=len(handles), framealpha=0.9)
    ax.set_xlabel(col_label)
    ax.set_ylabel(row_label)
    ax.set_title(title)
    _save(fig, path)
    return fig


def plot_phase_portrait(trajectories: Sequence[np.ndarray], *, ax: Any = None,
                        path: str | Path | None = None, xlabel: str = "x", ylabel: str = "ẋ",
                        title: str = "phase portrait", markers: bool = False):
    """Each trajectory is an (N, 2) array of points in the plane."""
    fig, ax = _axes(ax)
    for tr in trajectories:
        tr = np.asarray(tr, float)
        ax.plot(tr[:, 0], tr[:, 1], "-o" if markers else "-", ms=2, lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _save(fig, path)
    return fig


def plot_basin(x_values: np.ndarray, y_values: np.ndarray, converged: np.ndarray, *,
               fixed_point: Sequence[float] | None = None, ax: Any = None,
               path: str | Path | None = None, xlabel: str = "x", ylabel: str = "y",
               title: str = "basin of attraction"):
    """``converged[i, j]`` for (x_values[i], y_values[j]): converged cells in colour, others white."""
    fig, ax = _axes(ax)
    C = np.asarray(converged, float)
    ax.pcolormesh(np.asarray(x_values), np.asarray(y_values), C.T, cmap="Blues", vmin=0, vmax=1.3,
                  shading="nearest")
    if fixed_point is not None:
        ax.plot([fixed_point[0]], [fixed_point[1]], "r*", ms=10, label="fixed point")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _save(fig, path)
    return fig


#: marker of each bifurcation kind in branch plots
BIFURCATION_MARKERS = {"fold": "v", "flip": "s", "branch_point": "o", "neimark_sacker": "D"}


def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """Maximal runs [a, b] of equal values of ``mask`` (b inclusive), overlapping by one
    point so that the drawn pieces connect."""
    out = []
    a = 0
    for i in range(1, len(mask) + 1):
        if i == len(mask) or mask[i] != mask[a]:
            out.append((a, min(i, len(mask) - 1), bool(mask[a])))
            a = i
    return out


def plot_branch(branch: Any, *, ax_state: Any = None, ax_multiplier: Any = None,
                coord: int = 0, colour: Any = None, label: str | None = None,
                param_scale: float = 1.0, state_scale: float = 1.0,
                markers: bool = True):
    """A branch of :func:`slip_envs.analysis.continuation.continue_branch` on up to two Axes:
    state coordinate ``coord`` (every point of the orbit for period n) and the nontrivial
    multiplier of largest modulus (real part; the modulus for a complex pair, dotted)
    against the parameter. Stable pieces solid, unstable dashed, bifurcations marked
    (:data:`BIFURCATION_MARKERS`). The caller labels the axes with units."""
    if not branch.points:
        return None
    # the located bifurcations join the points, so that the stable and unstable pieces
    # meet exactly there
    pts = list(branch.points)
    for bif in sorted(branch.bifurcations, key=lambda b: b.index, reverse=True):
        q = bif.point
        nxt = pts[min(bif.index + 1, len(pts) - 1)]
        q = type(q)(**{**q.__dict__, "stable": nxt.stable})  # it starts the next piece
        pts.insert(bif.index + 1, q)
    p = np.array([q.parameter for q in pts]) * param_scale
    stable = np.array([q.stable for q in pts], dtype=bool)
    if branch.period > 1 and pts[0].orbit is not None:
        series = [np.array([q.orbit[j, coord] for q in pts]) * state_scale
                  for j in range(pts[0].orbit.shape[0])]
    else:
        series = [np.array([q.state[coord] for q in pts]) * state_scale]
    lw = 1.4 if branch.period == 1 else 0.9
    first = True
    for a, b, st in _runs(stable):
        for s in series:
            if ax_state is not None:
                ax_state.plot(p[a:b + 1], s[a:b + 1], "-" if st else "--", color=colour, lw=lw,
                              label=label if first else None)
                first = False
    if ax_multiplier is not None:
        lam = np.array([q.nontrivial[0] if q.nontrivial.size else np.nan for q in pts])
        cx = np.abs(lam.imag) > 0
        y = np.where(cx, np.abs(lam), lam.real)
        for a, b, st in _runs(stable):
            ax_multiplier.plot(p[a:b + 1], y[a:b + 1], "-" if st else "--", color=colour, lw=lw)
        if cx.any():
            ax_multiplier.plot(p[cx], np.abs(lam[cx]), ":", color=colour, lw=lw)
    if markers:
        for bif in branch.bifurcations:
            mk = BIFURCATION_MARKERS.get(bif.kind, "o")
            v = bif.value * param_scale
            if ax_state is not None:
                ax_state.plot([v], [bif.point.state[coord] * state_scale], mk, color=colour,
                              mec="k", ms=6, zorder=5)
            if ax_multiplier is not None and bif.point.nontrivial.size:
                ax_multiplier.plot([v], [bif.point.nontrivial[0].real], mk, color=colour,
                                   mec="k", ms=6, zorder=5)
    for child in branch.children:
        plot_branch(child, ax_state=ax_state, ax_multiplier=ax_multiplier, coord=coord,
                    colour=colour, param_scale=param_scale, state_scale=state_scale,
                    markers=markers)
    return ax_state
