"""Stability maps: every periodic gait over a grid of two parameters.

For each cell (row value, column value) of the grid, :func:`stability_map` finds every
fixed point of the return map (stable and unstable branches), its nontrivial
multipliers and max |lambda|. Built-in sweeps (:class:`SweepSpec` subclasses):

* :class:`SLIPApexSweep` — SLIP apex map, rows = leg stiffness k [N/m], columns =
  touchdown angle beta [rad], at a fixed energy (Seyfarth et al. 2002: the J-shaped
  stable region in the k-beta plane);
* :class:`SLIPTouchdownSweep` — the source's sweep: SLIP on the touchdown section in
  its dimensionless units (m = l0 = 1, touchdown speed 1), rows = k~, columns =
  beta, at a fixed g~.

Method in each cell. The fixed points are searched on a 1-D coordinate (the apex
height on the energy level; the touchdown angle delta): the residual P(x) - x is
evaluated on a grid of starts ("scan"), every sign change brackets a fixed point,
Illinois (regula falsi) strides shrink the bracket to round-off, and Newton
(:func:`slip_envs.analysis.fixed_points.find_fixed_point`) finishes it (towards a scaled
residual of 1e-12, usually reached at its start; a point is kept if its residual is <=
``tol``, default ``SWEEP_TOL``) and classifies it. Seeding (``continuation=True``): the
fixed points of the previous cell of the row are tried as Newton starts where the scan
shows no sign change but the residual dips towards zero (two close roots in one scan
interval, next to a fold).

Batches. A row is solved at once (:func:`solve_row`): the scans of all its cells are
one batch of strides, and so is each bisection step towards the domain edges and each
Illinois step over every open bracket of the row, through the model's ``stride_batch``
when it has one (:func:`slip_envs.analysis.engines.batch_strides`; a loop over ``stride``
otherwise, with identical results).

Refinement (``refine=True``). A scan of ``n_scan`` starts misses the two gaits next to a
fold when they lie closer together than the scan's spacing (the residual does not change
sign between scan points): at g~ = 0.46, beta = 72 deg the default 24 starts miss the gaits
at k~ = 17.88 and 17.90, 0.03 below the fold at k~ = 17.908. So wherever a cell has more
fixed points than a neighbour (in one parameter), each of its gaits without a match in the
neighbour and with a real multiplier within ``FOLD_WINDOW`` of +1 is followed by
pseudo-arclength continuation (:func:`slip_envs.analysis.continuation.continue_branch`) in
that parameter towards the neighbour: if the branch gets there, the neighbour has that
gait; if it turns back at a fold in between, the cell's own gait on the other side of the
fold is solved from the mirror image of the start (:func:`refine_segment`). New gaits
can reveal new edges, so this repeats (``REFINE_ROUNDS``). Most such segments end at a
fold between the two cells and return the cell's own other gait, already known; where
strides alone make that certain (:func:`_folds_between`: on the neighbour, the
residual around the pair of gaits has one sign and stays away from zero at its
extremum), the continuation is skipped.

Parallelism. Rows are split in chunks, one task per chunk, through any
``concurrent.futures.Executor`` (``distributed.Client.get_executor()`` works unchanged);
by default a ``ProcessPoolExecutor`` with 2 workers, or ``engine="dask"`` (a local Dask
cluster, or a scheduler's ``address``; :mod:`slip_envs.analysis.engines`); the
refinement's segments likewise. Each task keeps its batches on one numba thread.
Progress bars count rows and segments.
"""
from __future__ import annotations

import contextlib
import json
import math
import time
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Sequence

import numpy as np

from slip_envs._extras import progress_bar
from slip_envs.analysis._cli import jsonable

from slip_envs.analysis._metrics import (SAME_POINT_TOL, same_point, scaled_distance,
                                          scaled_residual)
from slip_envs.analysis.continuation import Parameter, Setting, continue_branch
from slip_envs.analysis.engines import (batch_strides, check_engine, numba_threads,
                                        open_executor, process_context)
from slip_envs.analysis.fixed_points import (FixedPoint, energy_gradient, find_fixed_point,
                                             has_ability)
from slip_envs.analysis.linearize import linearize
from slip_envs.models.base import HasStrideBatch, Model

DEFAULT_WORKERS = 2  #: processes of the default executor
TASKS_PER_WORKER = 4  #: row chunks per worker (load balance vs per-task overhead)
#: default Newton tolerance of sweeps (scaled residual). Looser than find_fixed_point's
#: 1e-12 because the residual includes the coordinate eliminated on the energy level,
#: which holds only as well as the stride conserves energy (~1e-9 relative for very
#: soft legs, k l0/(m g) < 7, with the compiled SLIP stride).
SWEEP_TOL = 1e-9
#: most Illinois steps that shrink a scan bracket before Newton (each one batch per row)
BRACKET_ITER = 40
#: relative bracket width at which the Illinois steps stop: near round-off, so that Newton
#: usually starts at its tolerance and only linearizes once, to classify the gait
BRACKET_XTOL = 1e-13
EDGE_BISECT = 12  #: bisection strides towards each edge of the stride's domain in a scan
NEWTON_TOL = 1e-12  #: Newton iterates towards this, and a fixed point is kept if <= SWEEP_TOL
HEIGHT_MARGIN = 1e-6  #: margin above touchdown height / below the zero-speed apex [m]
# refinement of the edges of the region with gaits by continuation (module docstring);
# continuation lengths are scaled so that one grid spacing of the parameter is 1
REFINE_ROUNDS = 4  #: rounds of refinement (new points can reveal further edges)
REFINE_STEP = 0.3  #: first continuation step [grid spacings, scaled arclength]
REFINE_MAX_STEP = 0.5  #: largest continuation step [grid spacings, scaled arclength]
REFINE_MIN_STEP = 1e-3  #: smallest continuation step before a segment ends
REFINE_MAX_POINTS = 40  #: continuation points per segment between two cells
#: largest tangent turn per step [rad]: a fold between two cells is tight in these units
REFINE_MAX_TURN = 1.5
#: only gaits with a real multiplier within this of +1 are followed: a fold between two
#: cells makes a multiplier close to +1 at the cell next to it, while at the other edges
#: of the region with gaits (grazing touchdown, the foot slipping behind) |lambda| is large
FOLD_WINDOW = 0.6
FOLD_PARTNER_TOL = 1e-6  #: scaled distance under which a returned partner is a task's start
REFINE_HIT_TOL = 1e-9  #: a branch point is "at" a cell value within this fraction of the spacing
# the certain folds that need no continuation (_folds_between)
FOLD_SAMPLES = 33  #: residual samples of the window around a fold pair, on the neighbour
FOLD_GOLDEN = 24  #: golden-section steps towards the residual's extremum (0.618^24 ~ 1e-5)
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  #: golden-section ratio
#: the extremum must be this far from zero (relative to max(1, |coordinate|)) to count
#: as no root: far above the strides' round-off (~1e-13)
FOLD_MARGIN = 1e-10
POINT_FIELDS = ("row", "col", "row_value", "col_value", "lambda_re", "lambda_im", "max_abs",
                "stable", "residual", "duty_factor", "period")


# --- what to sweep -----------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """A two-parameter family of return maps. Subclass and implement the hooks.

    Hooks: ``model(r, c)``, ``action(r, c)``, ``energy(r, c)`` (None: no level set),
    ``scan_states(r, c)`` (N x n starts, ordered along ``scan_index``), ``scan_index``
    (the coordinate whose residual is bracketed; None: Newton from every start).
    Instances must be picklable (plain fields) to run in worker processes.
    """

    row_name: str = "row"
    col_name: str = "col"
    row_unit: str = ""
    col_unit: str = ""
    #: multiply column values by this for display (e.g. 180/pi for degrees)
    col_display_scale: float = 1.0
    col_display_unit: str = ""

    scan_index: int | None = 0
    n_scan: int = 24
    #: True when ``model(r, c)`` does not depend on the column value c: the cells of a row
    #: then share one model and their strides one batch
    model_per_row: ClassVar[bool] = False

    def model(self, r: float, c: float) -> Model:  # pragma: no cover - abstract
        raise NotImplementedError

    def action(self, r: float, c: float) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def energy(self, r: float, c: float) -> float | None:
        return None

    def scan_states(self, r: float, c: float) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def scan_state(self, r: float, c: float, value: float, a: np.ndarray, b: np.ndarray
                   ) -> np.ndarray:
        """The state with scan coordinate ``value`` between scan states a and b
        (default: linear interpolation)."""
        k = self.scan_index
        w = (value - a[k]) / (b[k] - a[k]) if b[k] != a[k] else 0.5
        return a + w * (b - a)

    def scan_states_at(self, r: float, cs: Sequence[float], values: np.ndarray,
                       A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """:meth:`scan_state` for many items at once: row i is
        ``scan_state(r, cs[i], values[i], A[i], B[i])`` (override with a vectorised form
        that gives the same numbers)."""
        return np.array([self.scan_state(r, c, v, a, b)
                         for c, v, a, b in zip(cs, values, A, B)])

    def describe(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = type(self).__name__
        return d


@dataclass(frozen=True)
class SLIPApexSweep(SweepSpec):
    """SLIP apex map: rows k [N/m], columns beta [rad], fixed energy [J] (m, l0, g fixed)."""

    row_name: str = "k"
    col_name: str = "beta"
    row_unit: str = "N/m"
    col_unit: str = "rad"
    col_display_scale: float = 180.0 / math.pi
    col_display_unit: str = "deg"
    model_per_row: ClassVar[bool] = True
    m: float = 80.0
    l0: float = 1.0
    g: float = 9.81
    total_energy: float = 80.0 * 9.81 * 1.0 + 0.5 * 80.0 * 5.0**2  #: 1 m apex at 5 m/s [J]

    def model(self, r, c):
        from slip_envs.models.slip import SLIP, SLIPParams

        return SLIP(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))

    def action(self, r, c):
        return np.array([float(c)])

    def energy(self, r, c):
        return self.total_energy

    def scan_states(self, r, c):
        y_lo = self.l0 * math.sin(c) + HEIGHT_MARGIN
        y_hi = self.total_energy / (self.m * self.g) - 1e3 * HEIGHT_MARGIN
        if y_hi <= y_lo:
            return np.zeros((0, 2))
        y = np.linspace(y_lo, y_hi, self.n_scan)
        return np.column_stack([y, self._vx(y)])

    def _vx(self, y):
        return np.sqrt(np.maximum(2.0 * (self.total_energy / self.m - self.g * y), 0.0))

    def scan_state(self, r, c, value, a, b):
        """The apex state at height ``value`` on the energy level."""
        return np.array([value, float(self._vx(value))])

    def scan_states_at(self, r, cs, values, A, B):
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        return np.column_stack([v, self._vx(v)])


@dataclass(frozen=True)
class SLIPTouchdownSweep(SweepSpec):
    """The source's sweep: touchdown section, dimensionless (m = l0 = 1, speed 1);
    rows k~, columns beta [rad], fixed g~."""

    row_name: str = "k_tilde"
    col_name: str = "beta"
    row_unit: str = "1"
    col_unit: str = "rad"
    col_display_scale: float = 180.0 / math.pi
    col_display_unit: str = "deg"
    model_per_row: ClassVar[bool] = True
    g_tilde: float = 0.2
    delta_max: float = 1.45  #: largest touchdown velocity angle scanned [rad]

    def model(self, r, c):
        from slip_envs.analysis.dimensionless import source_si_params
        from slip_envs.models.slip import SLIPTouchdown

        return SLIPTouchdown(source_si_params(float(r), self.g_tilde), speed=1.0)

    def action(self, r, c):
        return np.array([float(c)])

    def scan_states(self, r, c):
        return np.linspace(1e-3, self.delta_max, self.n_scan).reshape(-1, 1)

    def scan_states_at(self, r, cs, values, A, B):
        # the linear interpolation of SweepSpec.scan_state, row by row in one go
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
        k = self.scan_index
        span = B[:, k] - A[:, k]
        same = span == 0.0
        w = np.where(same, 0.5, (v - A[:, k]) / np.where(same, 1.0, span))
        return A + w[:, None] * (B - A)


# --- one row of cells ------------------------------------------------------------------------
#: the start method of the sweep's own worker processes (engines.process_context: a fork
#: while no numba thread has run in this process, else a fork server)
worker_context = process_context


def _same(a: FixedPoint, b: FixedPoint) -> bool:
    return same_point(b.state, a.state, SAME_POINT_TOL)


F_ok = math.isfinite  #: a scan residual is usable (the stride succeeded)


class _Cell:
    """One cell of a row while it is solved: its model, action, energy level, the scan
    (with the points next to the stride's domain edges), the brackets and what was found."""

    __slots__ = ("c", "model", "u", "E", "starts", "F", "pts", "vals", "brackets", "roots",
                 "found", "solved")

    def __init__(self, c: float, model: Model, u: np.ndarray, E: float | None,
                 starts: np.ndarray) -> None:
        self.c, self.model, self.u, self.E = c, model, u, E
        self.starts = starts
        self.F = np.zeros(0)
        self.pts: list[np.ndarray] = []
        self.vals: list[float] = []
        self.brackets: list[int] = []  # i: a sign change between pts[i] and pts[i + 1]
        self.roots: list[np.ndarray] = []  # Newton's start in each bracket
        self.found: list[FixedPoint] = []
        self.solved: list[tuple[float, float]] = []  # scan brackets that gave a fixed point


def _residuals(cells: Sequence[_Cell], owner: Sequence[int], states: np.ndarray, k: int
               ) -> np.ndarray:
    """P(x)_k - x_k for each state (NaN where the stride fails), ``owner[t]`` naming the
    cell of row t: one :func:`~slip_envs.analysis.engines.batch_strides` call per model
    (one for the whole row when its cells share the model)."""
    out = np.full(len(states), np.nan)
    if not len(states):
        return out
    for rows, model, U in _groups(cells, owner):
        S = np.ascontiguousarray(states[rows])
        b = batch_strides(model, S, U)
        out[rows] = np.where(b.ok, b.state[:, k] - S[:, k], np.nan)
    return out


class _Cells(list):
    """The cells of a row (or of the neighbours of refinement tasks), with their actions
    stacked and their models numbered once, for :func:`_groups`."""

    def prepare(self) -> "_Cells":
        models: dict[int, int] = {}
        self.key = np.array([models.setdefault(id(cl.model), len(models)) for cl in self],
                            dtype=np.int64)
        self.n_models = len(models)
        self.U_all = np.array([cl.u for cl in self], dtype=np.float64)
        return self


def _groups(cells: Sequence[_Cell], owner: Sequence[int]):
    """(rows, model, actions of the rows) for each model among the owners' cells."""
    if not isinstance(cells, _Cells) or not hasattr(cells, "key"):
        cells = _Cells(cells).prepare()
    own = np.asarray(owner, dtype=np.int64)
    if cells.n_models == 1:
        yield np.arange(own.size), cells[int(own[0])].model, cells.U_all[own]
        return
    keys = cells.key[own]
    for g in range(cells.n_models):
        rows = np.flatnonzero(keys == g)
        if rows.size:
            yield rows, cells[int(own[rows[0]])].model, cells.U_all[own[rows]]


def _classify_many(J: np.ndarray, G: np.ndarray | None) -> list[tuple]:
    """:func:`~slip_envs.analysis.stability.classify_multipliers` for a stack of
    Jacobians J (R, n, n), with the invariant gradient G[i] (R, n) of each (None: no
    invariant), by stacked eigenvalue and QR calls. Returns per Jacobian (multipliers,
    trivial mask, nontrivial, max |nontrivial|, stable), as classify_multipliers does:
    the multipliers largest modulus first, the nontrivial ones those of J on the level
    set (restrict_to_invariants), matched greedily into the full spectrum."""
    def ordered(lam):
        return lam[np.lexsort((-lam.real, -np.abs(lam)))]

    R, n = J.shape[0], J.shape[1]
    lam_all = np.linalg.eigvals(J).astype(complex)
    mu_all = None
    if G is not None:
        q, _ = np.linalg.qr(G[:, :, None], mode="complete")
        T = q[:, :, 1:]
        Jr = np.swapaxes(T, 1, 2) @ J @ T
        mu_all = np.linalg.eigvals(Jr).astype(complex) if n > 1 else np.zeros((R, 0), complex)
    out = []
    for i in range(R):
        lam = ordered(lam_all[i])
        mask = np.zeros(n, dtype=bool)
        if mu_all is not None:
            nontrivial = ordered(mu_all[i])
            free = list(range(n))
            for mu in nontrivial:
                j = min(free, key=lambda t: abs(lam[t] - mu))
                free.remove(j)
            mask[free] = True
        else:
            nontrivial = lam
        max_abs = float(np.max(np.abs(nontrivial))) if nontrivial.size else 0.0
        out.append((lam, mask, np.asarray(nontrivial, dtype=complex), max_abs,
                    bool(max_abs < 1.0)))
    return out


def _converged_roots(cells: Sequence[_Cell], items: Sequence[tuple[int, np.ndarray]],
                     tol: float) -> list[FixedPoint | None]:
    """The fixed point at each root (cell j, state x) that is one already: the strides of
    all of them in one batch, and where the residual is at Newton's tolerance
    (``min(tol, NEWTON_TOL)``), the linearization (exact, or finite differences in one
    batch) and the multipliers (:func:`_classify_many`, stacked) give the
    :class:`FixedPoint` that :func:`find_fixed_point` would return after zero Newton
    iterations. None where the root needs Newton."""
    out: list[FixedPoint | None] = [None] * len(items)
    if not items:
        return out
    X = np.array([x for _, x in items], dtype=np.float64)
    res = np.full(len(items), np.inf)
    facts: dict[int, dict[str, Any]] = {}
    for rows, model, U in _groups(cells, [j for j, _ in items]):
        b = batch_strides(model, X[rows], U)
        for t, row in enumerate(rows):
            if b.code[t] == 0:
                res[row] = scaled_residual(X[row], b.state[t])
                ts, tf = float(b.t_stance[t]), float(b.t_flight[t])
                total = ts + tf
                facts[int(row)] = {
                    "failure": None, "t_stance": ts, "t_flight": tf,
                    "duty_factor": ts / total if total > 0.0 else math.nan,
                    "period": total,
                    "info": {key: (v[t].tolist() if np.ndim(v) > 1 else float(v[t]))
                             for key, v in b.info.items()}}
    good = [t for t in range(len(items)) if res[t] <= min(tol, NEWTON_TOL)]
    if not good:
        return out
    Js, Gs, Es = [], [], []
    for t in list(good):
        cl = cells[items[t][0]]
        _, Jx, _ = linearize(cl.model, X[t], cl.u, need_action=False)
        Js.append(Jx)
        E, gE = None, None
        if cl.model.conserves_energy:
            E = float(cl.model.energy(X[t]))
            gE = energy_gradient(cl.model, X[t])
            if not (np.isfinite(gE).all() and np.linalg.norm(gE) > 0.0):
                gE = None
        Es.append(E)
        Gs.append(gE)
    # one stacked classification per kind (with an invariant or without); a root whose
    # Jacobian is not finite is left to Newton, which decides and reports it
    for with_inv in (True, False):
        sel = [q for q, (J, gE) in enumerate(zip(Js, Gs))
               if np.isfinite(J).all() and (gE is not None) == with_inv]
        if not sel:
            continue
        reports = _classify_many(np.array([Js[q] for q in sel]),
                                 np.array([Gs[q] for q in sel]) if with_inv else None)
        for q, (lam, mask, nontriv, max_abs, stable) in zip(sel, reports):
            t = good[q]
            cl = cells[items[t][0]]
            out[t] = FixedPoint(X[t].copy(), cl.u.copy(), True, float(res[t]), 0, lam, mask,
                                nontriv, max_abs, stable, Js[q], None, Es[q], facts[t])
    return out


def _scan_with_edges(spec: SweepSpec, r: float, cells: Sequence[_Cell], k: int) -> None:
    """Every cell's scan, with extra points next to each edge of the stride's domain.

    Where a stride succeeds at one scan point and fails at the next, a fixed point can hide
    between the last success and the edge. Bisection (``EDGE_BISECT`` strides) finds the
    success closest to the edge, which is inserted into the scan. The scans of all cells
    are one batch, and each bisection step is one batch over every edge of the row.
    """
    owner = [j for j, cl in enumerate(cells) for _ in range(len(cl.starts))]
    S = np.concatenate([cl.starts for cl in cells]) if owner else np.zeros((0, 1))
    F = _residuals(cells, owner, S, k)
    pos = 0
    edges = []  # [cell, i, good, bad, f_good, ok_a]
    for j, cl in enumerate(cells):
        cl.F = F[pos:pos + len(cl.starts)]
        pos += len(cl.starts)
        for i in range(len(cl.starts) - 1):
            ok_a, ok_b = F_ok(cl.F[i]), F_ok(cl.F[i + 1])
            if ok_a != ok_b:
                good, bad = ((cl.starts[i], cl.starts[i + 1]) if ok_a
                             else (cl.starts[i + 1], cl.starts[i]))
                edges.append([j, i, good, bad, float(cl.F[i] if ok_a else cl.F[i + 1]), ok_a])
    for _ in range(EDGE_BISECT if edges else 0):
        G = np.array([e[2] for e in edges])
        Bd = np.array([e[3] for e in edges])
        mids = spec.scan_states_at(r, [cells[e[0]].c for e in edges],
                                   0.5 * (G[:, k] + Bd[:, k]), G, Bd)
        fm = _residuals(cells, [e[0] for e in edges], mids, k)
        for e, m, f in zip(edges, mids, fm):
            if F_ok(f):
                e[2], e[4] = m, float(f)
            else:
                e[3] = m
    at = {(e[0], e[1]): e for e in edges}
    for j, cl in enumerate(cells):
        if not len(cl.starts):
            continue
        pts, vals = [cl.starts[0]], [float(cl.F[0])]
        for i in range(len(cl.starts) - 1):
            e = at.get((j, i))
            if e is not None:
                _, _, good, bad, f_good, ok_a = e
                if ok_a:
                    pts += [good, bad]
                    vals += [f_good, math.nan]
                else:
                    pts += [bad, good]
                    vals += [math.nan, f_good]
            pts.append(cl.starts[i + 1])
            vals.append(float(cl.F[i + 1]))
        cl.pts, cl.vals = pts, vals


def _bracket_roots(spec: SweepSpec, r: float, cells: Sequence[_Cell], k: int) -> None:
    """A start for Newton inside each sign-change bracket of every cell's scan: Illinois
    (regula falsi) steps on strides alone, each step one batch over every open bracket of
    the row, until the bracket is ``BRACKET_XTOL`` narrow (relative), the residual is
    exactly 0, a stride inside fails or ``BRACKET_ITER`` steps are done; then the secant
    root of the bracket. Newton then usually starts at its tolerance already."""
    work = []  # [cell, bracket index, a, b, fa, fb, side, result]
    for j, cl in enumerate(cells):
        vals = cl.vals
        for i in range(len(cl.pts) - 1):
            if F_ok(vals[i]) and F_ok(vals[i + 1]) and (vals[i] == 0.0 or
                                                        vals[i] * vals[i + 1] < 0.0):
                cl.brackets.append(i)
                work.append([j, len(cl.brackets) - 1, cl.pts[i], cl.pts[i + 1], vals[i],
                             vals[i + 1], 0, None])
    for cl in cells:
        cl.roots = [None] * len(cl.brackets)
    active = list(work)
    for _ in range(BRACKET_ITER):
        if not active:
            break
        Aa = np.array([w[2] for w in active])
        Bb = np.array([w[3] for w in active])
        fa = np.array([w[4] for w in active])
        fb = np.array([w[5] for w in active])
        t = fa / (fa - fb)
        mids = spec.scan_states_at(r, [cells[w[0]].c for w in active],
                                   Aa[:, k] + t * (Bb[:, k] - Aa[:, k]), Aa, Bb)
        fm_all = _residuals(cells, [w[0] for w in active], mids, k)
        still = []
        for w, m, fm in zip(active, mids, fm_all):
            if not F_ok(fm):
                continue  # a failed stride inside the bracket: leave it to Newton
            if fm == 0.0:
                w[7] = m
                continue
            fm = float(fm)
            if (fm > 0.0) == (w[4] > 0.0):
                w[2], w[4] = m, fm
                if w[6] == -1:
                    w[5] *= 0.5
                w[6] = -1
            else:
                w[3], w[5] = m, fm
                if w[6] == 1:
                    w[4] *= 0.5
                w[6] = 1
            a, b = w[2], w[3]
            if abs(b[k] - a[k]) <= BRACKET_XTOL * max(1.0, abs(a[k])):
                continue
            still.append(w)
        active = still
    for w in work:
        j, n, a, b, fa, fb = w[:6]
        if w[7] is None:
            t = fa / (fa - fb) if fa != fb else 0.5
            w[7] = spec.scan_state(r, cells[j].c, a[k] + t * (b[k] - a[k]), a, b)
        cells[j].roots[n] = w[7]


def _solver(cl: _Cell, tol: float):
    """``solve(x0)``: Newton from x0 in the cell; keeps a new fixed point (True) or not."""
    def solve(x0: np.ndarray, fp: FixedPoint | None = None) -> bool:
        # iterate to the tight tolerance, accept at the sweep's (see SWEEP_TOL); ``fp``:
        # the fixed point at x0 if it is one already (_converged_roots)
        if fp is None:
            fp = find_fixed_point(cl.model, x0, cl.u, energy=cl.E, tol=min(tol, NEWTON_TOL))
        if not any(_same(fp, q) for q in cl.found) and _accept(fp, tol):
            cl.found.append(fp)
            return True
        return False
    return solve


def _solve_guesses(cells: Sequence[_Cell], j: int, guesses: Sequence[np.ndarray], k: int | None,
                   tol: float) -> None:
    """The guesses of cell j (the fixed points of its neighbour). With a scan, a guess is
    solved by Newton only if it does not fall in a bracket that already gave a fixed point
    and the residual there is smaller than at both ends of its scan interval (the residual
    dips towards zero between them: two close roots near a fold inside one scan
    interval). The residuals at the guesses are one batch."""
    cl = cells[j]
    solve = _solver(cl, tol)
    guesses = [np.asarray(x0, dtype=np.float64) for x0 in guesses]
    if k is None or not len(cl.starts):
        for x0 in guesses:
            solve(x0)
        return
    coords = np.array([q[k] for q in cl.pts])
    order = np.argsort(coords)
    sorted_coords = coords[order]
    todo = []  # (guess, scan position or None)
    for x0 in guesses:
        if any(lo <= x0[k] <= hi for lo, hi in cl.solved):
            continue
        p = int(np.searchsorted(sorted_coords, x0[k]))
        todo.append((x0, p if 0 < p < len(order) else None))
    inside = [x0 for x0, p in todo if p is not None]
    fg_all = iter(_residuals(cells, [j] * len(inside), np.array(inside), k) if inside else ())
    for x0, p in todo:
        if p is not None:
            fa, fb = cl.vals[order[p - 1]], cl.vals[order[p]]
            fg = next(fg_all)
            if F_ok(fa) and F_ok(fb) and F_ok(fg) and abs(fg) >= min(abs(fa), abs(fb)):
                continue
        solve(x0)


def solve_row(spec: SweepSpec, r: float, cols: Sequence[float],
              guesses: Sequence[np.ndarray] = (), counter: list[int] | None = None,
              tol: float = SWEEP_TOL, continuation: bool = True) -> list[list[FixedPoint]]:
    """Every fixed point of each cell (r, c) of a row: scan brackets, then guesses.

    The method of each cell is that of :func:`solve_cell`; the row only shares the work:
    the scans of all its cells are one batch of strides, and so is each bisection step
    towards the domain edges and each Illinois step inside the brackets (through
    ``stride_batch`` when the model has it, identical results either way). Newton
    (:func:`~slip_envs.analysis.fixed_points.find_fixed_point`) finishes each bracket.

    ``guesses`` seed the first cell; with ``continuation`` every further cell is seeded
    with the fixed points of the cell before it. Returns one list of fixed points per
    column, each sorted by state.
    """
    row_model = _counted(spec.model(r, cols[0]), counter) if (
        spec.model_per_row and len(cols)) else None
    cells = _Cells()
    for c in cols:
        c = float(c)
        model = row_model if row_model is not None else _counted(spec.model(r, c), counter)
        starts = np.asarray(spec.scan_states(r, c), dtype=np.float64)
        cells.append(_Cell(c, model, np.asarray(spec.action(r, c), dtype=np.float64),
                           spec.energy(r, c), starts))
    cells.prepare()
    k = spec.scan_index
    if k is not None:
        _scan_with_edges(spec, r, cells, k)
        _bracket_roots(spec, r, cells, k)
        items = [(j, x0) for j, cl in enumerate(cells) for x0 in cl.roots]
        ready = iter(_converged_roots(cells, items, tol))
        for cl in cells:
            solve = _solver(cl, tol)
            for i, x0 in zip(cl.brackets, cl.roots):
                fp0 = next(ready)
                a, b = cl.pts[i][k], cl.pts[i + 1][k]
                lo, hi = min(a, b), max(a, b)
                if any(lo <= q.state[k] <= hi for q in cl.found) or solve(x0, fp0):
                    cl.solved.append((lo, hi))
    prev = list(guesses)
    out = []
    for j, cl in enumerate(cells):
        _solve_guesses(cells, j, prev, k, tol)
        if k is None:
            solve = _solver(cl, tol)
            for x0 in cl.starts:
                solve(x0)
        cl.found.sort(key=lambda p: tuple(p.state))
        out.append(cl.found)
        prev = [fp.state for fp in cl.found] if continuation else []
    return out


def solve_cell(spec: SweepSpec, r: float, c: float, guesses: Sequence[np.ndarray] = (),
               counter: list[int] | None = None, tol: float = SWEEP_TOL) -> list[FixedPoint]:
    """Every fixed point of the cell (r, c): scan brackets, then continuation guesses.

    Each sign change of the scan residual is shrunk by Illinois steps and solved by
    Newton. Guesses (the fixed points of the neighbouring cell) matter where the scan
    sees no sign change: two close roots near a fold inside one scan interval. A guess
    is solved by Newton only if it does not fall in a bracket that already gave a fixed
    point and the residual there is smaller than at both ends of its scan interval (the
    residual dips towards zero between them). (:func:`solve_row` for one cell.)"""
    return solve_row(spec, r, [c], guesses, counter, tol)[0]


def _point_record(i: int, j: int, r: float, c: float, fp: FixedPoint) -> dict[str, Any]:
    lam = fp.nontrivial[np.argmax(np.abs(fp.nontrivial))] if fp.nontrivial.size else 0j
    return {
        "row": i, "col": j, "row_value": float(r), "col_value": float(c),
        "state": fp.state.tolist(), "action": fp.action.tolist(),
        "lambda_re": float(np.real(lam)), "lambda_im": float(np.imag(lam)),
        "max_abs": float(fp.max_abs), "stable": bool(fp.stable), "residual": float(fp.residual),
        "duty_factor": float(fp.stride.get("duty_factor", math.nan)),
        "period": float(fp.stride.get("period", math.nan)),
    }


def _run_rows(spec: SweepSpec, rows: Sequence[tuple[int, float]], cols: np.ndarray,
              continuation: bool, tol: float, threads: int | None = None
              ) -> tuple[list[dict[str, Any]], int, float]:
    """Worker task: every cell of the given rows (numba ``threads`` per batch, None:
    numba's setting). Returns (points, strides, CPU seconds of the task's thread)."""
    t0 = time.thread_time()
    counter = [0]
    points: list[dict[str, Any]] = []
    first_of_prev_row: list[np.ndarray] = []
    with numba_threads(threads):
        for i, r in rows:
            prev: list[np.ndarray] = list(first_of_prev_row) if continuation else []
            fps_row = solve_row(spec, float(r), cols, prev, counter, tol, continuation)
            for j, (c, fps) in enumerate(zip(cols, fps_row)):
                points.extend(_point_record(i, j, r, c, fp) for fp in fps)
            first_of_prev_row = [fp.state for fp in fps_row[0]] if fps_row else []
    return points, counter[0], time.thread_time() - t0

# --- refining the edges by continuation ----------------------------------------------------
def _counted(model: Model, counter: list[int] | None) -> Any:
    """``model`` with its strides counted in ``counter[0]`` (instance attributes wrap
    ``stride`` and ``stride_batch``: the type, and so the abilities, are unchanged)."""
    if counter is not None:
        orig = model.stride

        def counted(*a, **k):
            counter[0] += 1
            return orig(*a, **k)
        model.stride = counted
        if has_ability(model, HasStrideBatch):
            orig_batch = model.stride_batch

            def counted_batch(states, *a, **k):
                counter[0] += len(states)
                return orig_batch(states, *a, **k)
            model.stride_batch = counted_batch
    return model


def _accept(fp: FixedPoint, tol: float) -> bool:
    """A sweep keeps a fixed point at its tolerance (see SWEEP_TOL)."""
    if fp.residual <= tol and np.isfinite(fp.max_abs):
        fp.converged = True
        fp.failure = None
        fp.stable = bool(fp.max_abs < 1.0)
        return True
    return False


def refine_segment(spec: SweepSpec, cell: tuple[int, int, float, float],
                   neighbour: tuple[int, int, float, float], state: Sequence[float],
                   tol: float = SWEEP_TOL, counter: list[int] | None = None
                   ) -> list[tuple[int, int, float, float, FixedPoint]]:
    """Follow the branch of the fixed point ``state`` of ``cell`` towards ``neighbour``.

    ``cell`` and ``neighbour`` are (row index, column index, row value, column value) of
    two cells that differ in one parameter. The branch is continued in that parameter
    (:func:`slip_envs.analysis.continuation.continue_branch`) between the two values;
    every point where it reaches one of them is a fixed point of that cell (the
    neighbour's if the branch gets there, the cell's own if it turns back at a fold),
    polished by Newton. Returns (row, col, row value, col value, fixed point) tuples.
    """
    i, j, r, c = cell
    i2, j2, r2, c2 = neighbour
    along_rows = i2 != i
    v0, v1 = (r, r2) if along_rows else (c, c2)
    if (i2 != i) == (j2 != j) or v0 == v1:
        raise ValueError("cell and neighbour must differ in exactly one parameter")

    def at(v: float) -> tuple[float, float]:
        return (v, c) if along_rows else (r, v)

    def build(v: float) -> Setting:
        rr, cc = at(v)
        return Setting(_counted(spec.model(rr, cc), counter), spec.action(rr, cc), None,
                       spec.energy(rr, cc))

    spacing = abs(v1 - v0)
    param = Parameter(spec.row_name if along_rows else spec.col_name, v0, build,
                      spec.row_unit if along_rows else spec.col_unit, scale=spacing)
    s0 = build(v0)
    try:
        br = continue_branch(s0.model, state, param, action=s0.action, energy=s0.energy,
                             bounds=(min(v0, v1), max(v0, v1)),
                             direction=1 if v1 > v0 else -1, step=REFINE_STEP,
                             max_step=REFINE_MAX_STEP, min_step=REFINE_MIN_STEP,
                             max_points=REFINE_MAX_POINTS, tol=tol, switch=False,
                             detect=False, max_turn=REFINE_MAX_TURN, stop_at_fold=True)
    except ValueError:
        return []
    guesses: list[tuple[float, int, int, np.ndarray]] = []
    end = br.points[-1]
    if abs(end.parameter - v1) <= REFINE_HIT_TOL * spacing:
        guesses.append((v1, i2, j2, end.state))  # the branch reaches the neighbour
    elif len(br.points) >= 2 and br.points[-1].dp_ds * br.points[-2].dp_ds < 0.0:
        # it turned back at a fold between the cells: the other branch at the cell's own
        # value is near the mirror image of the start through the fold
        guesses.append((v0, i, j, 2.0 * end.state - np.asarray(state, dtype=np.float64)))
    out: list[tuple[int, int, float, float, FixedPoint]] = []
    for v, ii, jj, x in guesses:
        rr, cc = at(v)
        model = _counted(spec.model(rr, cc), counter)
        fp = find_fixed_point(model, x, spec.action(rr, cc), energy=spec.energy(rr, cc),
                              tol=min(tol, NEWTON_TOL))
        if _accept(fp, tol):
            out.append((ii, jj, rr, cc, fp))
    return out


def _run_refine(spec: SweepSpec, tasks: Sequence[tuple[Any, ...]], tol: float,
                threads: int | None = None) -> tuple[list[dict[str, Any]], int, float]:
    """Worker task: refine_segment for each task. Returns (points, strides, CPU seconds)."""
    with numba_threads(threads):
        return _refine_all(spec, tasks, tol)


def _refine_all(spec: SweepSpec, tasks: Sequence[tuple[Any, ...]], tol: float
                ) -> tuple[list[dict[str, Any]], int, float]:
    t0 = time.thread_time()
    counter = [0]
    points = []
    # a segment that turned back at a fold returns the other branch of its own cell: the
    # segment from that point to the same neighbour would only find the first one again
    partners: dict[tuple[Any, ...], list[np.ndarray]] = {}
    for cell, nb, state, _, _ in tasks:
        key = (cell[:2], nb[:2])
        if any(same_point(state, q, FOLD_PARTNER_TOL) for q in partners.get(key, ())):
            continue
        for ii, jj, rr, cc, fp in refine_segment(spec, cell, nb, state, tol, counter):
            points.append(_point_record(ii, jj, rr, cc, fp))
            if (ii, jj) == cell[:2]:
                partners.setdefault(key, []).append(fp.state)
    return points, counter[0], time.thread_time() - t0


def _refine_tasks(by_cell: dict[tuple[int, int], list[dict[str, Any]]], rows: np.ndarray,
                  cols: np.ndarray, done: set[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """(cell, neighbour, state) for the fixed points of a cell whose neighbour (in one
    parameter) has fewer fixed points: those left over when each of the neighbour's
    points is matched to the nearest of the cell's (greedily, closest pairs first), not
    tried before."""
    tasks = []
    for (i, j), pts in sorted(by_cell.items()):
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            i2, j2 = i + di, j + dj
            if not (0 <= i2 < rows.size and 0 <= j2 < cols.size):
                continue
            other = by_cell.get((i2, j2), [])
            if len(other) >= len(pts):
                continue
            pairs = sorted((scaled_distance(q["state"], p["state"]), a, b)
                           for a, p in enumerate(pts) for b, q in enumerate(other))
            used_a: set[int] = set()
            used_b: set[int] = set()
            for _, a, b in pairs:
                if a not in used_a and b not in used_b:
                    used_a.add(a)
                    used_b.add(b)
            for a, p in enumerate(pts):
                if a in used_a or not (p["lambda_im"] == 0.0
                                       and abs(p["lambda_re"] - 1.0) < FOLD_WINDOW):
                    continue
                key = (i, j, tuple(p["state"]), i2, j2)
                if key in done:
                    continue
                done.add(key)
                tasks.append(((i, j, float(rows[i]), float(cols[j])),
                              (i2, j2, float(rows[i2]), float(cols[j2])), list(p["state"]),
                              _fold_partner(p, pts), p["lambda_re"]))
    return tasks


def _fold_partner(p: dict[str, Any], pts: Sequence[dict[str, Any]]) -> list[float] | None:
    """The gait of the same cell that ``p`` would meet at a fold: the nearest one whose
    real multiplier lies on the other side of +1 (within ``FOLD_WINDOW``), or None."""
    best, best_d = None, math.inf
    for q in pts:
        if q is p or q["lambda_im"] != 0.0 or abs(q["lambda_re"] - 1.0) >= FOLD_WINDOW:
            continue
        if (q["lambda_re"] - 1.0) * (p["lambda_re"] - 1.0) >= 0.0:
            continue
        d = scaled_distance(q["state"], p["state"])
        if d < best_d:
            best, best_d = list(q["state"]), d
    return best


def _folds_between(spec: SweepSpec, tasks: Sequence[tuple[Any, ...]],
                   counter: list[int] | None = None) -> list[bool]:
    """For each refinement task: is it certain, from strides alone, that the branch of
    the task's gait folds back before the neighbour (so that continuation would only
    return the cell's own partner, already known)?

    Only for a gait with a partner (:func:`_fold_partner`: gaits a and b of the cell,
    multipliers on either side of +1) and a scan coordinate k. On the neighbour's return
    map the residual f(y) = P(x(y))_k - y is sampled at ``FOLD_SAMPLES`` points of the
    window W = [min(a, b) - |a - b|, max(a, b) + |a - b|] (in k, clipped to the
    neighbour's scan range), one batch for all tasks; then the sample closest to zero is
    refined by ``FOLD_GOLDEN`` golden-section steps towards the extremum of f (each one
    batch). The fold is certain when every
    value has one sign (no root of f in W, also not two close ones around the extremum),
    the extremum is inside W and farther than ``FOLD_MARGIN`` from zero, and the linear
    prediction of the gait a on the neighbour, a - f(a) / (lambda_a - 1), lies inside W:
    the branch would have to be in W at the neighbour, and is not. Anything else (a
    sign change, a failed stride, an extremum at the window's edge) is not certain: the
    task is continued as before."""
    k = spec.scan_index
    out = [False] * len(tasks)
    if k is None:
        return out
    cells = _Cells()
    models: dict[tuple[float, float], Model] = {}
    probe = []  # [task index, cell, a, b, lo, hi, lambda_a, sign]
    for t, task in enumerate(tasks):
        _, nb, state, partner, lam = task
        if partner is None or not math.isfinite(lam) or lam == 1.0:
            continue
        r2, c2 = nb[2], nb[3]
        key = (r2, c2 if not spec.model_per_row else 0.0)
        if key not in models:
            models[key] = _counted(spec.model(r2, c2), counter)
        cells.append(_Cell(c2, models[key], np.asarray(spec.action(r2, c2), dtype=np.float64),
                           spec.energy(r2, c2), np.zeros((0, len(state)))))
        a, b = np.asarray(state, dtype=np.float64), np.asarray(partner, dtype=np.float64)
        d = abs(b[k] - a[k])
        scan = np.asarray(spec.scan_states(r2, c2), dtype=np.float64)
        if not d > 0.0 or len(scan) < 2:
            continue
        # W, clipped to the neighbour's scan range (where its strides are defined)
        s_lo, s_hi = sorted((float(scan[0, k]), float(scan[-1, k])))
        lo, hi = max(min(a[k], b[k]) - d, s_lo), min(max(a[k], b[k]) + d, s_hi)
        if hi > lo:
            probe.append([t, len(cells) - 1, a, b, lo, hi, lam, 0])

    def states(items, values):
        # one call per neighbour row (its r), in the order of the items
        out = np.empty((len(items), len(tasks[0][2])))
        by_r: dict[float, list[int]] = {}
        for q, w in enumerate(items):
            by_r.setdefault(tasks[w[0]][1][2], []).append(q)
        vals = np.asarray(values, dtype=np.float64)
        for r2, qs in by_r.items():
            its = [items[q] for q in qs]
            out[qs] = spec.scan_states_at(r2, [cells[w[1]].c for w in its], vals[qs],
                                          np.array([w[2] for w in its]),
                                          np.array([w[3] for w in its]))
        return out

    cells.prepare()
    # the samples of W and the residual at a itself, one batch
    grid = np.linspace(0.0, 1.0, FOLD_SAMPLES)
    items, values = [], []
    for w in probe:
        for g in grid:
            items.append(w)
            values.append(w[4] + g * (w[5] - w[4]))
        items.append(w)
        values.append(w[2][k])
    if not items:
        return out
    f = _residuals(cells, [w[1] for w in items], states(items, values), k)
    n_s = FOLD_SAMPLES + 1
    golden = []  # [w, x0, x1, x2, x3, f1, f2] (a golden-section bracket around the extremum)
    for q, w in enumerate(probe):
        fw = f[q * n_s:(q + 1) * n_s - 1]
        fa = f[(q + 1) * n_s - 1]
        if not (np.isfinite(fw).all() and math.isfinite(fa)):
            continue
        sign = np.sign(fw[0])
        if sign == 0.0 or not (np.sign(fw) == sign).all():
            continue  # roots in W (or a zero): the continuation decides
        y_pred = w[2][k] - fa / (w[6] - 1.0)
        if not w[4] <= y_pred <= w[5]:
            continue  # the branch may leave W within one cell: not certain
        i_min = int(np.argmin(np.abs(fw)))
        if i_min == 0 or i_min == FOLD_SAMPLES - 1:
            continue  # the closest approach to zero lies at or beyond W's edge
        w[7] = sign
        y = w[4] + grid * (w[5] - w[4])
        lo, hi = float(y[i_min - 1]), float(y[i_min + 1])
        golden.append({"w": w, "lo": lo, "hi": hi, "x1": hi - GOLDEN * (hi - lo),
                       "x2": lo + GOLDEN * (hi - lo), "f1": None, "f2": None,
                       "m": float(abs(fw[i_min]))})
    for _ in range(FOLD_GOLDEN):
        if not golden:
            break
        need = [(g, n) for g in golden for n in (1, 2) if g[f"f{n}"] is None]
        fv = _residuals(cells, [g["w"][1] for g, _ in need],
                        states([g["w"] for g, _ in need], [g[f"x{n}"] for g, n in need]), k)
        for (g, n), v in zip(need, fv):
            g[f"f{n}"] = float(v)
        alive = []
        for g in golden:
            f1, f2, sign = g["f1"], g["f2"], g["w"][7]
            if not (math.isfinite(f1) and math.isfinite(f2)) or \
                    np.sign(f1) != sign or np.sign(f2) != sign:
                continue  # a root near the extremum, or a failed stride: not certain
            g["m"] = min(g["m"], abs(f1), abs(f2))
            if abs(f1) < abs(f2):  # the closest approach to zero is in [lo, x2]
                g["hi"], g["x2"], g["f2"] = g["x2"], g["x1"], f1
                g["x1"], g["f1"] = g["hi"] - GOLDEN * (g["hi"] - g["lo"]), None
            else:  # in [x1, hi]
                g["lo"], g["x1"], g["f1"] = g["x1"], g["x2"], f2
                g["x2"], g["f2"] = g["lo"] + GOLDEN * (g["hi"] - g["lo"]), None
            alive.append(g)
        golden = alive
    for g in golden:
        w = g["w"]
        if g["m"] > FOLD_MARGIN * max(1.0, abs(w[2][k])):
            out[w[0]] = True
    return out


# --- the map ---------------------------------------------------------------------------
@dataclass
class StabilityMap:
    """Result of :func:`stability_map`.

    Arrays are (n_rows, n_cols): ``n_fixed`` fixed points found, ``n_stable`` stable
    ones, ``max_abs`` = max |lambda| of the most stable fixed point (NaN if none),
    ``stable`` = some fixed point is stable. ``points`` lists every fixed point (dicts
    with row/col indices, state, action, lambda, max_abs, stable, residual, duty
    factor, period). ``strides`` counts every stride the map ran, ``wall_time`` [s] is
    the map's, ``cpu_time`` [s] the CPU time of the tasks' threads added up.
    """

    spec: dict[str, Any]
    row_values: np.ndarray
    col_values: np.ndarray
    n_fixed: np.ndarray
    n_stable: np.ndarray
    max_abs: np.ndarray
    stable: np.ndarray
    points: list[dict[str, Any]]
    strides: int = 0
    wall_time: float = 0.0
    cpu_time: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def exists(self) -> np.ndarray:
        return self.n_fixed > 0

    def summary(self) -> dict[str, Any]:
        return {
            "cells": int(self.n_fixed.size), "cells_with_gait": int(self.exists.sum()),
            "cells_stable": int(self.stable.sum()), "fixed_points": len(self.points),
            "strides": int(self.strides), "wall_time_s": float(self.wall_time),
            "cpu_time_s": float(self.cpu_time),
        }

    def to_json_dict(self) -> dict[str, Any]:
        return {"spec": self.spec, "row_values": self.row_values.tolist(),
                "col_values": self.col_values.tolist(), "summary": self.summary(),
                "meta": self.meta, "points": self.points}

    def save(self, stem: str | Path) -> dict[str, Path]:
        """Write ``stem.npz`` (arrays and the point table) and ``stem.json``."""
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        npz = stem.with_suffix(".npz")
        table = {f"point_{k}": np.array([p[k] for p in self.points], dtype=float)
                 for k in POINT_FIELDS}
        np.savez(npz, row_values=self.row_values, col_values=self.col_values,
                 n_fixed=self.n_fixed, n_stable=self.n_stable, max_abs=self.max_abs,
                 stable=self.stable,
                 point_state=np.array([p["state"] for p in self.points], dtype=float),
                 point_action=np.array([p["action"] for p in self.points], dtype=float),
                 **table)
        js = stem.with_suffix(".json")
        js.write_text(json.dumps(self.to_json_dict(), indent=1, default=jsonable))
        return {"npz": npz, "json": js}

    def plot(self, path: str | Path | None = None, ax: Any = None, title: str | None = None):
        from slip_envs.analysis.plots import plot_stability_region

        s = self.spec
        row_label = f"{s.get('row_name', 'row')} [{s.get('row_unit', '')}]"
        col_label = f"{s.get('col_name', 'col')} [{s.get('col_display_unit') or s.get('col_unit', '')}]"
        return plot_stability_region(self.row_values, self.col_values, self.max_abs, self.stable,
                                     self.exists, ax=ax, path=path, row_label=row_label,
                                     col_label=col_label, title=title or "stability map",
                                     col_scale=s.get("col_display_scale", 1.0))


def stability_map(spec: SweepSpec, row_values: Sequence[float], col_values: Sequence[float], *,
                  executor: Executor | None = None, workers: int = DEFAULT_WORKERS,
                  chunk_rows: int | None = None, progress: bool = True,
                  continuation: bool = True, tol: float = SWEEP_TOL,
                  refine: bool = True, engine: str | None = None,
                  address: str | None = None) -> StabilityMap:
    """Sweep a two-parameter family of return maps and record every fixed point.

    Args:
        spec: what to sweep (e.g. ``SLIPApexSweep(total_energy=...)``).
        row_values, col_values: the grid (SI units of the spec's parameters).
        executor: any ``concurrent.futures.Executor`` (e.g. a ``distributed.Client``'s
            ``client.get_executor()``); default: one made by ``engine``, created and shut
            down here. Pass ``workers=1`` and no executor or engine to run serially in
            this process.
        workers: processes of the default engine (or workers of a local Dask cluster).
        chunk_rows: rows per task; default spreads the rows over
            ``TASKS_PER_WORKER`` tasks per worker.
        progress: show a progress bar (rows done; tqdm if installed, else text).
        continuation: seed each cell with the fixed points of its neighbour.
        tol: Newton tolerance (scaled residual) of every fixed point (``SWEEP_TOL``).
        refine: refine the edges of the region with gaits by continuation (module
            docstring): gaits next to a fold that the scan of a cell missed are found
            by following the branch from the neighbouring cell.
        engine: without ``executor``: "process" (the default: a ``ProcessPoolExecutor``
            of ``workers`` processes) or "dask" (a ``distributed.LocalCluster`` of
            ``workers`` processes started and stopped here, or the scheduler at
            ``address``; needs the ``[cluster]`` extra).
        address: a Dask scheduler address ("tcp://host:8786") for ``engine="dask"``.

    Results do not depend on the engine or the executor: each chunk of rows is solved by
    the same code, every row in batches of strides (:func:`solve_row`), each batch on one
    numba thread. The chunking only decides which rows are seeded with the fixed points
    of the row before (the first row of a chunk is not).
    """
    rows = np.asarray(row_values, dtype=np.float64).reshape(-1)
    cols = np.asarray(col_values, dtype=np.float64).reshape(-1)
    if rows.size == 0 or cols.size == 0:
        raise ValueError("row_values and col_values must be non-empty")
    if not (np.isfinite(rows).all() and np.isfinite(cols).all()):
        raise ValueError("row_values and col_values must be finite")
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    check_engine(engine, address)
    if executor is not None and engine is not None:
        raise ValueError("give an executor or an engine, not both")
    serial = executor is None and engine is None and workers == 1
    threads = 1  # batches of a map are small: one numba thread each (and per parallel task)
    engine_used = "serial" if serial else ("executor" if executor is not None
                                           else (engine or "process"))
    n_tasks_target = max(1, workers * TASKS_PER_WORKER)
    if chunk_rows is None:
        chunk_rows = max(1, math.ceil(rows.size / n_tasks_target))
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
    indexed = list(enumerate(rows.tolist()))
    chunks = [indexed[i:i + chunk_rows] for i in range(0, len(indexed), chunk_rows)]
    t0 = time.perf_counter()
    points: list[dict[str, Any]] = []
    strides = 0
    cpu = 0.0
    refined = 0
    n_refine_tasks = 0
    certain_folds = 0
    stack = contextlib.ExitStack()

    def run(fn, jobs, bar):
        """(points, strides, seconds) of each job, serially or through the executor."""
        nonlocal executor
        if serial:
            for job, size in jobs:
                yield fn(spec, job, *extra[fn])
                if bar is not None:
                    bar.update(size)
            return
        if executor is None:  # made on first use, shut down at the end of the map
            if engine in (None, "process"):
                # a model built here loads its compiled kernels (~1 s for SLIP) once:
                # worker processes forked from here inherit them
                spec.model(float(rows[0]), float(cols[0]))
            executor = stack.enter_context(open_executor(engine, workers, address))
        futures = {executor.submit(fn, spec, job, *extra[fn]): size for job, size in jobs}
        for fut in as_completed(futures):
            yield fut.result()
            if bar is not None:
                bar.update(futures[fut])

    extra = {_run_rows: (cols, continuation, tol, threads), _run_refine: (tol, threads)}
    with stack:
        bar = progress_bar(rows.size, "stability map", "row") if progress else None
        try:
            for p, n, dt in run(_run_rows, [(ch, len(ch)) for ch in chunks], bar):
                points += p
                strides += n
                cpu += dt
        finally:
            if bar is not None:
                bar.close()
        if refine:
            by_cell: dict[tuple[int, int], list[dict[str, Any]]] = {}
            for p in points:
                by_cell.setdefault((p["row"], p["col"]), []).append(p)
            done: set[tuple[Any, ...]] = set()
            for _ in range(REFINE_ROUNDS):
                tasks = _refine_tasks(by_cell, rows, cols, done)
                n_refine_tasks += len(tasks)
                # the certain folds need no continuation: decided here, in a few batches,
                # so that only the others are spread over the workers
                t_fold = time.thread_time()
                counter = [0]
                with numba_threads(1):
                    certain = _folds_between(spec, tasks, counter)
                strides += counter[0]
                cpu += time.thread_time() - t_fold
                certain_folds += sum(certain)
                tasks = [t for t, fold in zip(tasks, certain) if not fold]
                if not tasks:
                    break
                size = max(1, math.ceil(len(tasks) / n_tasks_target))
                jobs = [(tasks[k:k + size], len(tasks[k:k + size]))
                        for k in range(0, len(tasks), size)]
                bar = progress_bar(len(tasks), "refining edges", "segment") if progress else None
                new = 0
                try:
                    for p_new, n, dt in run(_run_refine, jobs, bar):
                        strides += n
                        cpu += dt
                        for p in p_new:
                            cell = by_cell.setdefault((p["row"], p["col"]), [])
                            if not any(same_point(p["state"], q["state"]) for q in cell):
                                cell.append(p)
                                points.append(p)
                                new += 1
                finally:
                    if bar is not None:
                        bar.close()
                refined += new
                if not new:
                    break
    wall = time.perf_counter() - t0
    points.sort(key=lambda p: (p["row"], p["col"], p["state"]))
    shape = (rows.size, cols.size)
    n_fixed = np.zeros(shape, dtype=np.int64)
    n_stable = np.zeros(shape, dtype=np.int64)
    max_abs = np.full(shape, np.nan)
    for p in points:
        i, j = p["row"], p["col"]
        n_fixed[i, j] += 1
        n_stable[i, j] += p["stable"]
        if not (p["max_abs"] >= max_abs[i, j]):  # NaN-aware min
            max_abs[i, j] = p["max_abs"]
    return StabilityMap(spec.describe(), rows, cols, n_fixed, n_stable, max_abs, n_stable > 0,
                        points, strides, wall, cpu,
                        {"chunk_rows": chunk_rows, "tasks": len(chunks), "workers": workers,
                         "continuation": continuation, "tol": tol, "refine": refine,
                         "engine": engine_used,
                         "refine_segments": n_refine_tasks, "refine_certain": certain_folds,
                         "refined_points": refined})
