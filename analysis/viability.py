"""Viability: the states from which a runner can keep going forever, and the actions
that keep it so (the viability kernel and the safe set; Zaytsev, Heim & Sprowitz; the
vibly library; docs/references.md).

Definitions, on the return map P(x, u) of a model (one stride per step):

* the *viability kernel* K is the largest set of section states such that every state
  in K has an action whose stride succeeds and lands in K again. A state outside K fails
  within finitely many strides whatever the actions;
* the *safe set* (vibly's Q_V) is the set of state-action pairs (x, u) whose stride
  succeeds and lands in K; the *safe actions* of a state are its slice of it.

On a grid. The state space (the coordinates that vary: the apex height y for SLIP on one
energy level, (theta, theta_dot) for the hopper) is cut into cells by ``edges``
(intervals [e_i, e_(i+1)], closed), the actions are the points of a grid. For each cell
and action the strides of the cell's vertices (2^d corners) are run, all of them in one
``stride_batch`` call over every vertex and action (the loop over ``stride`` for a model
without the batch: identical numbers). The successor of a cell is mapped onto the grid
by the *vertex-hull rule*:

    the image of the cell is taken to be the box spanned by its vertices' successors
    (in each coordinate, from the smallest to the largest), and it counts as landing in
    every cell that this box touches (a box edge on a cell edge touches both cells).
    The pair (cell, action) is *feasible* if every vertex's stride succeeds and every
    successor lies inside the grid; it is *safe* if it is feasible and every touched cell
    is in K.

K is the fixed point of K_(i+1) = {cells of K_i with a safe action under K_i}, from
K_0 = every cell with a feasible action (each step can only remove cells; it ends when
none is removed).

Consequence of the rule. Where P is monotone in each coordinate across a cell (1-D: the
apex map y -> y' between two vertices), and for an affine map (the impulse hopper's
pitch map, exactly), the box contains the image of the whole cell, so every state of a
viable cell has a successor in K under each of its safe actions: the computed kernel is
*inner* (conservative): it may miss viable states near K's boundary (at most about one
cell's image, which shrinks with the grid), but it contains no state that must fail. Where
P has an extremum inside a cell the image can poke out of the box by O(h^2) of the
cell width h; cells whose stride fails at any vertex are never viable, so the edges of
the region where strides succeed are cut inwards too. The action grid is a set of
points: a safe action range reported as [lo, hi] is the range of safe grid actions.

:func:`slip_viability` (SLIP, apex section, on the energy level of ``energy``; state
y [m], vx from the energy; action beta [rad]) and :func:`hopper_viability` (the impulse
hopper's pitch map; state (theta, theta_dot) inside a box of allowed pitch, which is the
constraint: the body is taken to have fallen outside it; action dx [m]) set the grids up.
"""
from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from slip_envs.analysis._cli import jsonable
from slip_envs.analysis.engines import batch_strides
from slip_envs.models.base import Model, params_dict

MAX_ITER = 10_000  #: cap of the kernel iteration (each step removes at least one cell)
DEFAULT_BETA_RANGE_DEG = (20.0, 89.0)  #: SLIP touchdown angles of the action grid [deg]
DEFAULT_THETA_MAX = math.pi / 4.0  #: hopper: pitch beyond which the body has fallen [rad]
DEFAULT_THETA_DOT_MAX = 4.0  #: hopper: pitch rates of the grid [rad/s]
DEFAULT_DX_MAX = 0.1  #: hopper: largest foot placement |dx| [m]


@dataclass
class StateGrid:
    """The cells of the state space and how grid coordinates relate to section states.

    Attributes:
        names: the grid coordinates (d of them), e.g. ("y",).
        units: their units, e.g. ("m",).
        edges: per coordinate, the increasing cell edges (N_i + 1 values).
        to_states: (K, d) grid points -> (K, n) section states of the model.
        coords: (K, n) section states -> (K, d) grid coordinates.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    edges: tuple[np.ndarray, ...]
    to_states: Callable[[np.ndarray], np.ndarray]
    coords: Callable[[np.ndarray], np.ndarray]

    def __post_init__(self) -> None:
        self.edges = tuple(np.asarray(e, dtype=np.float64).reshape(-1) for e in self.edges)
        if not (len(self.names) == len(self.units) == len(self.edges) >= 1):
            raise ValueError("names, units and edges need one entry per grid coordinate")
        for name, e in zip(self.names, self.edges):
            if e.size < 2 or not np.isfinite(e).all() or not (np.diff(e) > 0).all():
                raise ValueError(f"edges of {name!r} must be >= 2 finite increasing values")

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per coordinate."""
        return tuple(e.size - 1 for e in self.edges)

    @property
    def centres(self) -> tuple[np.ndarray, ...]:
        return tuple(0.5 * (e[1:] + e[:-1]) for e in self.edges)

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """(K, d) grid coordinates -> (K, d) cell indices (-1 outside the grid)."""
        P = np.atleast_2d(points)
        out = np.empty(P.shape, dtype=np.int64)
        for a, e in enumerate(self.edges):
            i = np.searchsorted(e, P[:, a], side="right") - 1
            i = np.where(P[:, a] == e[-1], e.size - 2, i)
            out[:, a] = np.where((P[:, a] >= e[0]) & (P[:, a] <= e[-1]), i, -1)
        return out


@dataclass
class ViabilityResult:
    """The viability kernel and safe set on a grid (module docstring).

    Attributes:
        grid: the state cells (:class:`StateGrid`).
        action_name, action_unit: the action coordinate (one).
        actions: the action grid (M values).
        feasible: (cells..., M) bool: every vertex stride succeeds inside the grid.
        safe: (cells..., M) bool: feasible and landing in the kernel (the safe set).
        kernel: (cells...) bool: the viability kernel.
        iterations: kernel iterations to the fixed point.
        strides: strides run; wall_time [s].
        meta: model, parameters, energy, the rule.
    """

    grid: StateGrid
    action_name: str
    action_unit: str
    actions: np.ndarray
    feasible: np.ndarray
    safe: np.ndarray
    kernel: np.ndarray
    iterations: int
    strides: int
    wall_time: float
    meta: dict[str, Any] = field(default_factory=dict)
    #: display factor of the actions (e.g. 180/pi for degrees) and its unit
    action_display: tuple[float, str] = (1.0, "")

    @property
    def kernel_fraction(self) -> float:
        """Fraction of the state cells in the kernel."""
        return float(self.kernel.mean())

    @property
    def safe_fraction(self) -> float:
        """Fraction of the (cell, action) pairs in the safe set."""
        return float(self.safe.mean())

    def safe_actions(self, cell: Sequence[int]) -> np.ndarray:
        """The safe grid actions of a cell (index tuple)."""
        return self.actions[self.safe[tuple(cell)]]

    def safe_ranges(self, cell: Sequence[int]) -> list[tuple[float, float]]:
        """The safe actions of a cell as ranges [lo, hi] of consecutive grid actions."""
        mask = self.safe[tuple(cell)]
        out, start = [], None
        for j, ok in enumerate(mask):
            if ok and start is None:
                start = j
            if start is not None and (not ok or j == mask.size - 1):
                end = j if ok else j - 1
                out.append((float(self.actions[start]), float(self.actions[end])))
                start = None
        return out

    def safe_action_span(self) -> tuple[float, float]:
        """Smallest and largest action that is safe in some kernel cell (NaN if none)."""
        any_safe = self.safe.reshape(-1, self.actions.size).any(axis=0)
        if not any_safe.any():
            return (math.nan, math.nan)
        idx = np.flatnonzero(any_safe)
        return (float(self.actions[idx[0]]), float(self.actions[idx[-1]]))

    def summary(self) -> dict[str, Any]:
        lo, hi = self.safe_action_span()
        return {"cells": int(self.kernel.size), "kernel_cells": int(self.kernel.sum()),
                "kernel_fraction": self.kernel_fraction, "safe_pairs": int(self.safe.sum()),
                "feasible_pairs": int(self.feasible.sum()), "safe_fraction": self.safe_fraction,
                "safe_action_span": [lo, hi], "iterations": self.iterations,
                "strides": self.strides, "wall_time_s": self.wall_time,
                "strides_per_s": self.strides / self.wall_time if self.wall_time > 0 else None}

    def to_json_dict(self) -> dict[str, Any]:
        cells = []
        for idx in itertools.product(*(range(n) for n in self.grid.shape)):
            if self.kernel[idx]:
                cells.append({"cell": list(idx),
                              "lo": [float(e[i]) for e, i in zip(self.grid.edges, idx)],
                              "hi": [float(e[i + 1]) for e, i in zip(self.grid.edges, idx)],
                              "safe_ranges": self.safe_ranges(idx)})
        return {"meta": self.meta, "summary": self.summary(),
                "state": {"names": list(self.grid.names), "units": list(self.grid.units),
                          "edges": [e.tolist() for e in self.grid.edges]},
                "action": {"name": self.action_name, "unit": self.action_unit,
                           "values": self.actions.tolist()},
                "rule": "vertex hull (module docstring of slip_envs.analysis.viability)",
                "kernel": self.kernel.astype(int).tolist(), "kernel_cells": cells}

    def save(self, stem: str | Path) -> dict[str, Path]:
        """Write ``stem.json`` (kernel, safe ranges per kernel cell) and ``stem.npz``
        (the boolean arrays)."""
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        js = stem.with_suffix(".json")
        js.write_text(json.dumps(self.to_json_dict(), indent=1, default=jsonable))
        npz = stem.with_suffix(".npz")
        np.savez(npz, kernel=self.kernel, safe=self.safe, feasible=self.feasible,
                 actions=self.actions, **{f"edges_{n}": e for n, e in
                                          zip(self.grid.names, self.grid.edges)})
        return {"json": js, "npz": npz}

    def plot(self, path: str | Path | None = None, title: str | None = None):
        """The safe set and the kernel; for one state coordinate: the Q-map (state x
        action) and the kernel along the state with the width of its safe action set;
        for two: the kernel in the state plane coloured by the width of the safe action
        set, and the safe actions on the slice through the middle of the first
        coordinate."""
        import matplotlib.pyplot as plt

        from slip_envs.analysis import plots

        scale, disp_unit = self.action_display
        a_disp = self.actions * scale
        a_label = f"{self.action_name} [{disp_unit or self.action_unit}]"
        g = self.grid
        da = float(np.mean(np.diff(a_disp))) if a_disp.size > 1 else 1.0
        width = self.safe.sum(axis=-1) * abs(da)
        fig, ax = plt.subplots(1, 2, figsize=(11.5, 4.4))
        if len(g.shape) == 1:
            e = g.edges[0]
            code = np.where(self.safe, 2, np.where(self.feasible, 1, 0))
            ext = [a_disp[0] - da / 2, a_disp[-1] + da / 2, e[0], e[-1]]
            im = ax[0].imshow(code, origin="lower", aspect="auto", extent=ext,
                              cmap=plt.matplotlib.colors.ListedColormap(
                                  ["#3b3b3b", "#f2d49b", "#2e8b57"]), vmin=-0.5, vmax=2.5,
                              interpolation="nearest")
            cb = fig.colorbar(im, ax=ax[0], ticks=[0, 1, 2])
            cb.ax.set_yticklabels(["fails or\nleaves grid", "lands\noutside K", "safe"])
            ax[0].set_xlabel(a_label)
            ax[0].set_ylabel(f"{g.names[0]} [{g.units[0]}]")
            ax[0].set_title("safe set (Q-map): state x action")
            c = g.centres[0]
            ax[1].plot(width, c, color="tab:green", lw=1.5, label="safe action set")
            lo = np.array([self.actions[m].min() * scale if m.any() else np.nan
                           for m in self.safe])
            hi = np.array([self.actions[m].max() * scale if m.any() else np.nan
                           for m in self.safe])
            ax2 = ax[1].twiny()
            ax2.plot(lo, c, color="tab:blue", lw=1.0, ls="--", label="smallest safe action")
            ax2.plot(hi, c, color="tab:red", lw=1.0, ls="--", label="largest safe action")
            ax2.set_xlabel(f"safe {a_label}")
            ax[1].fill_betweenx(c, 0, np.where(self.kernel, width.max() * 1.05, 0),
                                step="mid", color="tab:green", alpha=0.12, label="kernel K")
            ax[1].set_xlabel(f"width of the safe action set [{disp_unit or self.action_unit}]")
            ax[1].set_ylabel(f"{g.names[0]} [{g.units[0]}]")
            ax[1].set_ylim(e[0], e[-1])
            h1, l1 = ax[1].get_legend_handles_labels()
            h2, l2 = ax2.get_legend_handles_labels()
            ax[1].legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left",
                         bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
            ax[1].set_title("viability kernel along the state", pad=30)
        else:
            e0, e1 = g.edges[0], g.edges[1]
            ext = [e0[0], e0[-1], e1[0], e1[-1]]
            im = ax[0].imshow(np.where(self.kernel, width, np.nan).T, origin="lower",
                              aspect="auto", extent=ext, cmap="viridis",
                              interpolation="nearest")
            cb = fig.colorbar(im, ax=ax[0])
            cb.set_label(f"width of the safe action set [{disp_unit or self.action_unit}]")
            ax[0].set_xlabel(f"{g.names[0]} [{g.units[0]}]")
            ax[0].set_ylabel(f"{g.names[1]} [{g.units[1]}]")
            ax[0].set_title("viability kernel K (coloured), outside: white")
            i_mid = g.shape[0] // 2
            sl = self.safe[i_mid]
            code = np.where(sl, 2, np.where(self.feasible[i_mid], 1, 0))
            ax[1].imshow(code.T, origin="lower", aspect="auto",
                         extent=[e1[0], e1[-1], a_disp[0] - da / 2, a_disp[-1] + da / 2],
                         cmap=plt.matplotlib.colors.ListedColormap(
                             ["#3b3b3b", "#f2d49b", "#2e8b57"]), vmin=-0.5, vmax=2.5,
                         interpolation="nearest")
            ax[1].set_xlabel(f"{g.names[1]} [{g.units[1]}] at {g.names[0]} = "
                             f"{g.centres[0][i_mid]:.3g} {g.units[0]}")
            ax[1].set_ylabel(a_label)
            ax[1].set_title("safe (green), lands outside K (tan),\nfails or leaves the grid (grey)")
        fig.suptitle(title or "viability kernel and safe set", fontsize=10)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=plots.DPI, bbox_inches="tight")
        return fig


def _box_counts(bad: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For boxes of cell indices [lo, hi] (inclusive, arrays (..., d)), the number of
    ``bad`` cells inside each, by a d-dimensional summed-area table."""
    d = bad.ndim
    S = np.zeros(tuple(n + 1 for n in bad.shape), dtype=np.int64)
    S[tuple(slice(1, None) for _ in range(d))] = bad.astype(np.int64)
    for a in range(d):
        S = np.cumsum(S, axis=a)
    total = np.zeros(lo.shape[:-1], dtype=np.int64)
    for corner in itertools.product((0, 1), repeat=d):
        idx = tuple(np.where(c, hi[..., a] + 1, lo[..., a]) for a, c in enumerate(corner))
        sign = (-1) ** (d - sum(corner))
        total += sign * S[idx]
    return total


def viability_kernel(model: Model, grid: StateGrid, actions: Sequence[float], *,
                     action_name: str | None = None, action_unit: str = "",
                     max_iter: int = MAX_ITER, meta: dict[str, Any] | None = None
                     ) -> ViabilityResult:
    """The viability kernel and safe set of ``model`` on ``grid`` x ``actions`` (module
    docstring: the vertex-hull rule, iterated to its fixed point).

    Args:
        model: any model with one action coordinate (``stride_batch`` used if it has it).
        grid: the state cells and the map between grid coordinates and section states.
        actions: the action grid (M finite values).
        max_iter: cap on the kernel iterations.
    """
    t0 = time.perf_counter()
    A = np.asarray(actions, dtype=np.float64).reshape(-1)
    if A.size < 1 or not np.isfinite(A).all():
        raise ValueError("actions must be a non-empty grid of finite values")
    if len(model.action_names) != 1:
        raise ValueError(f"viability_kernel needs a model with one action coordinate, "
                         f"{type(model).__name__} has {len(model.action_names)}")
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    d = len(grid.shape)
    # every vertex of the grid, with every action: one batch
    nodes = np.array(list(itertools.product(*grid.edges)), dtype=np.float64).reshape(-1, d)
    states = np.asarray(grid.to_states(nodes), dtype=np.float64)
    n_nodes, M = len(nodes), A.size
    S = np.repeat(states, M, axis=0)
    U = np.tile(A, n_nodes).reshape(-1, 1)
    b = batch_strides(model, S, U)
    ok = b.ok.reshape(n_nodes, M)
    nxt = np.full((n_nodes * M, d), np.nan)
    if ok.any():
        nxt[b.ok] = np.asarray(grid.coords(b.state[b.ok]), dtype=np.float64).reshape(-1, d)
    nxt = nxt.reshape(n_nodes, M, d)
    inside = ok.copy()
    for a, e in enumerate(grid.edges):
        with np.errstate(invalid="ignore"):
            inside &= (nxt[..., a] >= e[0]) & (nxt[..., a] <= e[-1])
    # per cell: its 2^d vertices (node indices in the product order)
    node_shape = tuple(e.size for e in grid.edges)
    cell_idx = np.indices(grid.shape).reshape(d, -1).T  # (C, d)
    feasible = np.ones((len(cell_idx), M), dtype=bool)
    lo = np.full((len(cell_idx), M, d), np.inf)
    hi = np.full((len(cell_idx), M, d), -np.inf)
    for corner in itertools.product((0, 1), repeat=d):
        v = np.ravel_multi_index(tuple(cell_idx[:, a] + corner[a] for a in range(d)), node_shape)
        feasible &= inside[v]
        lo = np.fmin(lo, nxt[v])
        hi = np.fmax(hi, nxt[v])
    # the touched cells of each box (closed cells: a box edge on a cell edge touches both)
    i_lo = np.zeros(lo.shape, dtype=np.int64)
    i_hi = np.zeros(hi.shape, dtype=np.int64)
    for a, e in enumerate(grid.edges):
        n = e.size - 1
        with np.errstate(invalid="ignore"):
            lo_a = np.where(feasible, lo[..., a], e[0])
            hi_a = np.where(feasible, hi[..., a], e[0])
        i_lo[..., a] = np.clip(np.searchsorted(e, lo_a, side="left") - 1, 0, n - 1)
        i_hi[..., a] = np.clip(np.searchsorted(e, hi_a, side="right") - 1, 0, n - 1)
    K = feasible.any(axis=1).reshape(grid.shape)
    it = 0
    while True:
        it += 1
        bad = _box_counts(~K, i_lo, i_hi)  # (C, M)
        safe = feasible & (bad == 0)
        K_new = safe.any(axis=1).reshape(grid.shape) & K
        if np.array_equal(K_new, K) or it >= max_iter:
            K = K_new
            break
        K = K_new
    safe = feasible & (_box_counts(~K, i_lo, i_hi) == 0)
    info = dict(meta or {})
    info.update({"model": type(model).__name__, "rule": "vertex hull",
                 "converged": bool(it < max_iter)})
    return ViabilityResult(grid, action_name or model.action_names[0], action_unit, A,
                           feasible.reshape(grid.shape + (M,)), safe.reshape(grid.shape + (M,)),
                           K, it, int(n_nodes * M), time.perf_counter() - t0, info)


# --- SLIP and the hopper -------------------------------------------------------------------------
def slip_grid(model: Any, energy: float, y_edges: np.ndarray) -> StateGrid:
    """The apex section of SLIP on the energy level ``energy`` [J]: grid coordinate y [m],
    vx = sqrt(2 (E/m - g y)) [m/s] (0 at the top of the level)."""
    p = model.params
    e_spec = float(energy) / p.m

    def to_states(pts: np.ndarray) -> np.ndarray:
        y = pts[:, 0]
        return np.column_stack([y, np.sqrt(np.maximum(2.0 * (e_spec - p.g * y), 0.0))])

    return StateGrid(("y",), ("m",), (np.asarray(y_edges, dtype=np.float64),), to_states,
                     lambda s: np.asarray(s)[:, :1])


def slip_viability(model: Any = None, energy: float | None = None, *, n_states: int = 200,
                   n_actions: int = 200, y_range: tuple[float, float] | None = None,
                   beta_range_deg: tuple[float, float] = DEFAULT_BETA_RANGE_DEG
                   ) -> ViabilityResult:
    """SLIP's viability kernel over apex heights on one energy level, actions beta.

    Args:
        model: a :class:`~slip_envs.models.slip.SLIP` (default parameters if None).
        energy: the energy level [J] (default: apex 1 m at 5 m/s).
        n_states: apex-height cells; n_actions: touchdown angles.
        y_range: apex heights [m] of the grid; default from l0 sin(beta_min) (lower apexes
            cannot touch down at any angle of the grid) to E/(m g) (vx = 0).
        beta_range_deg: touchdown angles from the ground [deg]; beta = 90 deg minus
            vibly's angle of attack (measured from the vertical).
    """
    from slip_envs.models.slip import SLIP

    model = SLIP() if model is None else model
    p = model.params
    E = float(model.energy([1.0, 5.0])) if energy is None else float(energy)
    y_top = E / (p.m * p.g)
    b_lo, b_hi = (float(v) for v in beta_range_deg)
    if not (0.0 < b_lo < b_hi < 180.0):
        raise ValueError(f"beta_range_deg must be LO < HI in (0, 180), got {beta_range_deg}")
    lo, hi = y_range if y_range is not None else (p.l0 * math.sin(math.radians(b_lo)), y_top)
    if not (0.0 <= lo < hi <= y_top):
        raise ValueError(f"y_range must be LO < HI within [0, E/(m g) = {y_top:.6g}] m, got "
                         f"{[lo, hi]}")
    for name, n in (("n_states", n_states), ("n_actions", n_actions)):
        if not (isinstance(n, (int, np.integer)) and n >= 2):
            raise ValueError(f"{name} must be an integer >= 2, got {n!r}")
    grid = slip_grid(model, E, np.linspace(lo, hi, n_states + 1))
    betas = np.deg2rad(np.linspace(b_lo, b_hi, n_actions))
    res = viability_kernel(model, grid, betas, action_name="beta", action_unit="rad",
                           meta={"energy": E, "params": params_dict(p), "section": "apex"})
    res.action_display = (180.0 / math.pi, "deg")
    return res


def hopper_viability(model: Any = None, *, n_theta: int = 100, n_theta_dot: int = 100,
                     n_actions: int = 41, theta_max: float = DEFAULT_THETA_MAX,
                     theta_dot_max: float = DEFAULT_THETA_DOT_MAX,
                     dx_max: float = DEFAULT_DX_MAX) -> ViabilityResult:
    """The hopper's viability kernel in pitch (theta, theta_dot) at liftoff, actions dx.

    The body counts as fallen when |theta| > ``theta_max`` [rad] (the constraint: the
    grid's box, which also bounds |theta_dot| by ``theta_dot_max`` [rad/s]); the foot
    placement is limited to |dx| <= ``dx_max`` [m]. Default model: the impulse hopper
    with discrete control (its pitch map is affine, so the vertex-hull rule is exact).
    """
    from slip_envs.models.hopper import Hopper

    model = Hopper() if model is None else model
    if tuple(model.state_names) != ("theta", "theta_dot"):
        raise ValueError("hopper_viability needs a hopper with state (theta, theta_dot) "
                         f"(impulse mode), got {model.state_names}")
    for name, v in (("theta_max", theta_max), ("theta_dot_max", theta_dot_max),
                    ("dx_max", dx_max)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    for name, n in (("n_theta", n_theta), ("n_theta_dot", n_theta_dot),
                    ("n_actions", n_actions)):
        if not (isinstance(n, (int, np.integer)) and n >= 2):
            raise ValueError(f"{name} must be an integer >= 2, got {n!r}")
    grid = StateGrid(("theta", "theta_dot"), ("rad", "rad/s"),
                     (np.linspace(-theta_max, theta_max, n_theta + 1),
                      np.linspace(-theta_dot_max, theta_dot_max, n_theta_dot + 1)),
                     lambda pts: pts, lambda s: s)
    return viability_kernel(model, grid, np.linspace(-dx_max, dx_max, n_actions),
                            action_name="dx", action_unit="m",
                            meta={"params": params_dict(model.params), "section": "liftoff",
                                  "theta_max": theta_max, "theta_dot_max": theta_dot_max,
                                  "dx_max": dx_max})
