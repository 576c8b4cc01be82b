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
evaluated on a grid of starts ("scan"), every sign change brackets a fixed point, a few
Illinois (regula falsi) strides shrink the bracket, and Newton
(:func:`slip_envs.analysis.fixed_points.find_fixed_point`) finishes it (towards a scaled
residual of 1e-12; a point is kept if its residual is <= ``tol``, default
``SWEEP_TOL``). Seeding (``continuation=True``): the fixed points of the previous cell of
the row are tried as Newton starts where the scan shows no sign change but the residual
dips towards zero (two close roots in one scan interval, next to a fold).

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
can reveal new edges, so this repeats (``REFINE_ROUNDS``).

Parallelism. Rows are split in chunks, one task per chunk, through any
``concurrent.futures.Executor`` (a Dask or Ray executor works unchanged); by default a
``ProcessPoolExecutor`` with 2 workers; the refinement's segments likewise. Progress bars
count rows and segments.
"""
from __future__ import annotations

import json
import math
import multiprocessing
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slip_envs._extras import progress_bar
from slip_envs.analysis._cli import jsonable

from slip_envs.analysis._metrics import SAME_POINT_TOL, same_point, scaled_distance
from slip_envs.analysis.continuation import Parameter, Setting, continue_branch
from slip_envs.analysis.fixed_points import FixedPoint, find_fixed_point, has_ability
from slip_envs.models.base import HasStrideBatch, Model

DEFAULT_WORKERS = 2  #: processes of the default executor
TASKS_PER_WORKER = 4  #: row chunks per worker (load balance vs per-task overhead)
#: default Newton tolerance of sweeps (scaled residual). Looser than find_fixed_point's
#: 1e-12 because the residual includes the coordinate eliminated on the energy level,
#: which holds only as well as the stride conserves energy (~1e-9 relative for very
#: soft legs, k l0/(m g) < 7, with the compiled SLIP stride).
SWEEP_TOL = 1e-9
BRACKET_ITER = 6  #: Illinois strides that shrink a scan bracket before Newton
BRACKET_XTOL = 1e-9  #: relative bracket width at which the Illinois steps stop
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


# --- one cell -------------------------------------------------------------------------------

def worker_context() -> multiprocessing.context.BaseContext:
    """The start method of the sweep's own worker processes: ``forkserver`` where the
    platform has it (workers fork from a clean server process, never from a parent whose
    numba thread pool is running — forking that one can kill the child), else ``spawn``."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")

def _same(a: FixedPoint, b: FixedPoint) -> bool:
    return same_point(b.state, a.state, SAME_POINT_TOL)


def _residuals(model: Model, starts: np.ndarray, action: np.ndarray, idx: int) -> np.ndarray:
    """P(x)_idx - x_idx for each start (NaN where the stride fails); in one compiled call
    when the model has the ability (:class:`~slip_envs.models.base.HasStrideBatch`)."""
    if len(starts) > 1 and has_ability(model, HasStrideBatch):
        S = np.ascontiguousarray(starts, dtype=np.float64)
        b = model.stride_batch(S, np.tile(np.asarray(action, dtype=np.float64), (len(S), 1)))
        return np.where(b.ok, b.state[:, idx] - S[:, idx], np.nan)
    out = np.full(len(starts), np.nan)
    for i, x in enumerate(starts):
        s = model.stride(x, action)
        if s.failure is None:
            out[i] = s.state[idx] - x[idx]
    return out


F_ok = math.isfinite  #: a scan residual is usable (the stride succeeded)


def _bracket_root(model: Model, u: np.ndarray, k: int, a: np.ndarray, b: np.ndarray,
                  fa: float, fb: float, state_of: Any) -> np.ndarray:
    """A start for Newton inside a sign-change bracket [a, b] of the scan residual:
    ``BRACKET_ITER`` Illinois (regula falsi) steps on strides alone, which leave Newton
    one or two iterations instead of four or five from the plain secant root."""
    side = 0
    for _ in range(BRACKET_ITER):
        w = fa / (fa - fb)
        m = state_of(a[k] + w * (b[k] - a[k]), a, b)
        fm = _residuals(model, m[None, :], u, k)[0]
        if not F_ok(fm):
            break  # a failed stride inside the bracket: leave it to Newton
        if fm == 0.0:
            return m
        if (fm > 0.0) == (fa > 0.0):
            a, fa = m, float(fm)
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = m, float(fm)
            if side == 1:
                fa *= 0.5
            side = 1
        if abs(b[k] - a[k]) <= BRACKET_XTOL * max(1.0, abs(a[k])):
            break
    w = fa / (fa - fb) if fa != fb else 0.5
    return state_of(a[k] + w * (b[k] - a[k]), a, b)


def _with_edges(model: Model, starts: np.ndarray, F: np.ndarray, u: np.ndarray, k: int,
                state_of: Any) -> tuple[list[np.ndarray], list[float]]:
    """The scan with extra points next to each edge of the stride's domain.

    Where a stride succeeds at one scan point and fails at the next, a fixed point can
    hide between the last success and the edge. Bisection (``EDGE_BISECT`` strides) finds
    the success closest to the edge, which is inserted into the scan.
    """
    pts = [starts[0]]
    vals = [float(F[0])]
    for i in range(len(starts) - 1):
        ok_a, ok_b = F_ok(F[i]), F_ok(F[i + 1])
        if ok_a != ok_b:
            good, bad = (starts[i], starts[i + 1]) if ok_a else (starts[i + 1], starts[i])
            f_good = float(F[i] if ok_a else F[i + 1])
            for _ in range(EDGE_BISECT):
                mid = state_of(0.5 * (good[k] + bad[k]), good, bad)
                fm = _residuals(model, mid[None, :], u, k)[0]
                if F_ok(fm):
                    good, f_good = mid, float(fm)
                else:
                    bad = mid
            if ok_a:
                pts.append(good)
                vals.append(f_good)
                pts.append(bad)
                vals.append(math.nan)
            else:
                pts.append(bad)
                vals.append(math.nan)
                pts.append(good)
                vals.append(f_good)
        pts.append(starts[i + 1])
        vals.append(float(F[i + 1]))
    return pts, vals


def solve_cell(spec: SweepSpec, r: float, c: float, guesses: Sequence[np.ndarray] = (),
               counter: list[int] | None = None, tol: float = SWEEP_TOL) -> list[FixedPoint]:
    """Every fixed point of the cell (r, c): scan brackets, then continuation guesses.

    Each sign change of the scan residual is shrunk by Illinois steps and solved by
    Newton. Guesses (the fixed points of the neighbouring cell) matter where the scan
    sees no sign change: two close roots near a fold inside one scan interval. A guess
    is solved by Newton only if it does not fall in a bracket that already gave a fixed
    point and the residual there is smaller than at both ends of its scan interval (the
    residual dips towards zero between them)."""
    model = _counted(spec.model(r, c), counter)
    u = spec.action(r, c)
    E = spec.energy(r, c)
    found: list[FixedPoint] = []

    def solve(x0):
        # iterate to the tight tolerance, accept at the sweep's (see SWEEP_TOL)
        fp = find_fixed_point(model, x0, u, energy=E, tol=min(tol, NEWTON_TOL))
        if not any(_same(fp, q) for q in found) and _accept(fp, tol):
            found.append(fp)
            return True
        return False

    starts = spec.scan_states(r, c)
    solved: list[tuple[float, float]] = []  # scan brackets that gave a fixed point
    if spec.scan_index is None:
        for x0 in guesses:
            solve(np.asarray(x0, dtype=np.float64))
        for x0 in starts:
            solve(x0)
    else:
        k = spec.scan_index
        if len(starts):
            F = _residuals(model, starts, u, k)
            pts, vals = _with_edges(model, starts, F, u, k,
                                    lambda v, a, b: spec.scan_state(r, c, v, a, b))
            for i in range(len(pts) - 1):
                if F_ok(vals[i]) and F_ok(vals[i + 1]) and (
                        vals[i] == 0.0 or vals[i] * vals[i + 1] < 0.0):
                    a, b = pts[i][k], pts[i + 1][k]
                    lo, hi = min(a, b), max(a, b)
                    if any(lo <= q.state[k] <= hi for q in found) or solve(_bracket_root(
                            model, u, k, pts[i], pts[i + 1], vals[i], vals[i + 1],
                            lambda v, a, b: spec.scan_state(r, c, v, a, b))):
                        solved.append((lo, hi))
            coords = np.array([q[k] for q in pts])
            order = np.argsort(coords)
            for x0 in guesses:
                x0 = np.asarray(x0, dtype=np.float64)
                if any(lo <= x0[k] <= hi for lo, hi in solved):
                    continue
                pos = int(np.searchsorted(coords[order], x0[k]))
                if 0 < pos < len(order):
                    fa, fb = vals[order[pos - 1]], vals[order[pos]]
                    fg = _residuals(model, x0[None, :], u, k)[0]
                    if F_ok(fa) and F_ok(fb) and F_ok(fg) and abs(fg) >= min(abs(fa), abs(fb)):
                        continue
                solve(x0)
        else:
            for x0 in guesses:
                solve(np.asarray(x0, dtype=np.float64))
    found.sort(key=lambda p: tuple(p.state))
    return found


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
              continuation: bool, tol: float) -> tuple[list[dict[str, Any]], int, float]:
    """Worker task: every cell of the given rows. Returns (points, strides, seconds)."""
    t0 = time.perf_counter()
    counter = [0]
    points: list[dict[str, Any]] = []
    first_of_prev_row: list[np.ndarray] = []
    for i, r in rows:
        prev: list[np.ndarray] = list(first_of_prev_row) if continuation else []
        for j, c in enumerate(cols):
            fps = solve_cell(spec, float(r), float(c), prev, counter, tol)
            points.extend(_point_record(i, j, r, c, fp) for fp in fps)
            prev = [fp.state for fp in fps] if continuation else []
            if j == 0:
                first_of_prev_row = [fp.state for fp in fps]
    return points, counter[0], time.perf_counter() - t0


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


def _run_refine(spec: SweepSpec, tasks: Sequence[tuple[Any, ...]], tol: float
                ) -> tuple[list[dict[str, Any]], int, float]:
    """Worker task: refine_segment for each task. Returns (points, strides, seconds)."""
    t0 = time.perf_counter()
    counter = [0]
    points = []
    # a segment that turned back at a fold returns the other branch of its own cell: the
    # segment from that point to the same neighbour would only find the first one again
    partners: dict[tuple[Any, ...], list[np.ndarray]] = {}
    for cell, nb, state in tasks:
        key = (cell[:2], nb[:2])
        if any(same_point(state, q, FOLD_PARTNER_TOL) for q in partners.get(key, ())):
            continue
        for ii, jj, rr, cc, fp in refine_segment(spec, cell, nb, state, tol, counter):
            points.append(_point_record(ii, jj, rr, cc, fp))
            if (ii, jj) == cell[:2]:
                partners.setdefault(key, []).append(fp.state)
    return points, counter[0], time.perf_counter() - t0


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
                              (i2, j2, float(rows[i2]), float(cols[j2])), list(p["state"])))
    return tasks


# --- the map ---------------------------------------------------------------------------
@dataclass
class StabilityMap:
    """Result of :func:`stability_map`.

    Arrays are (n_rows, n_cols): ``n_fixed`` fixed points found, ``n_stable`` stable
    ones, ``max_abs`` = max |lambda| of the most stable fixed point (NaN if none),
    ``stable`` = some fixed point is stable. ``points`` lists every fixed point (dicts
    with row/col indices, state, action, lambda, max_abs, stable, residual, duty
    factor, period).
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
                  refine: bool = True) -> StabilityMap:
    """Sweep a two-parameter family of return maps and record every fixed point.

    Args:
        spec: what to sweep (e.g. ``SLIPApexSweep(total_energy=...)``).
        row_values, col_values: the grid (SI units of the spec's parameters).
        executor: any ``concurrent.futures.Executor``; default: a
            ``ProcessPoolExecutor(workers)`` created and shut down here. Pass
            ``workers=1`` and no executor to run serially in this process.
        chunk_rows: rows per task; default spreads the rows over
            ``TASKS_PER_WORKER`` tasks per worker.
        progress: show a progress bar (rows done; tqdm if installed, else text).
        continuation: seed each cell with the fixed points of its neighbour.
        tol: Newton tolerance (scaled residual) of every fixed point (``SWEEP_TOL``).
        refine: refine the edges of the region with gaits by continuation (module
            docstring): gaits next to a fold that the scan of a cell missed are found
            by following the branch from the neighbouring cell.
    """
    rows = np.asarray(row_values, dtype=np.float64).reshape(-1)
    cols = np.asarray(col_values, dtype=np.float64).reshape(-1)
    if rows.size == 0 or cols.size == 0:
        raise ValueError("row_values and col_values must be non-empty")
    if not (np.isfinite(rows).all() and np.isfinite(cols).all()):
        raise ValueError("row_values and col_values must be finite")
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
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
    own = None
    refined = 0
    n_refine_tasks = 0

    def run(fn, jobs, bar):
        """(points, strides, seconds) of each job, serially or through the executor."""
        nonlocal executor, own
        if executor is None and workers == 1:
            for job, size in jobs:
                yield fn(spec, job, *extra[fn])
                if bar is not None:
                    bar.update(size)
            return
        if executor is None:
            own = ProcessPoolExecutor(max_workers=workers, mp_context=worker_context())
            executor = own
        futures = {executor.submit(fn, spec, job, *extra[fn]): size for job, size in jobs}
        for fut in as_completed(futures):
            yield fut.result()
            if bar is not None:
                bar.update(futures[fut])

    extra = {_run_rows: (cols, continuation, tol), _run_refine: (tol,)}
    try:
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
                if not tasks:
                    break
                n_refine_tasks += len(tasks)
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
    finally:
        if own is not None:
            own.shutdown()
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
                         "refine_segments": n_refine_tasks, "refined_points": refined})
