"""The fuzz run: blocks of random strides, bad inputs, the reference sample, the report.

Flow (``run``):

1. **Strides.** Each case of the table gets an equal share of ``strides``, in blocks of
   ``block`` strides that share one random parameter set. A block is reproducible from
   (seed, case, block index) alone. Every stride is timed on its own, in CPU time of
   its thread (``thread_time``; numba runs on one thread here), after a warm-up (numba
   compiles, or loads its cache, on the first call); a model with ``stride_batch`` runs each block in one call, and sub-batches
   slower than NOTICE are bisected and re-timed down to single strides. Every stride
   gets the cheap checks (``checks``); the flight oracle runs on every stride where it
   is cheap and on a sample where not.
2. **Bad input.** Per case: NaN, inf, bools, strings, None, complex numbers, wrong
   shapes, out-of-range actions and parameters must raise ValueError.
3. **References.** A random sample of strides (round-robin over the cases, the cases
   with fast references first) is re-run by the scipy references of tests/ in a process
   pool, within a time budget and a per-stride timeout.

Blocks and references run in a fork-started process pool of ``workers`` processes.
"""
from __future__ import annotations

import collections
import dataclasses
import fnmatch
import json
import math
import multiprocessing
import os
import signal
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slip_envs.models.base import FAILURES, HasStrideBatch

from . import checks as C
from .cases import CASES, Built, Case

PC = time.perf_counter  #: wall clock, for the phases
#: the clock of a stride's cost: CPU time of the calling thread. Numba runs on one thread
#: in the fuzz (``_one_thread``), so a stride's whole work is on it, and other load on
#: the machine (another job, the other worker) does not make a stride look slow.
SC = time.thread_time
RETIMES = 1  #: re-runs of a stride slower than SLOW, to confirm it (the faster counts) [-]
BATCH_CHECK_ROWS = 8  #: rows per block compared between stride_batch and stride [-]
WARMUP_ROWS = 4  #: untimed strides per case and process before timing [-]
POSITIVE_FIELDS = frozenset({"m", "k", "l0", "g", "I", "contact_time", "omega_n", "m_f",
                             "m_b", "r_c", "hip_gain", "r_g"})  #: negative is invalid


@dataclass
class Options:
    """What a run does. See ``tools/fuzz/__main__.py`` for the command line."""

    strides: int = 1_000_000  #: strides over all cases
    seed: int = 0
    models: tuple[str, ...] = ()  #: case names or patterns (fnmatch; "X" also means "X/*")
    reference_sample: int = 10_000  #: strides re-run by the scipy references
    oracle_sample: int = 60_000  #: strides given the (costly) flight oracle
    time_budget: float = 900.0  #: seconds for the reference phase [s] (a SLIPPER reference takes ~1 s)
    reference_timeout: float = 3.0  #: per reference stride [s]
    block: int = 250  #: strides per random parameter set
    workers: int = 2
    tol: float = C.STATE_TOL
    energy_tol: float = C.ENERGY_TOL
    json_path: str | None = "runs/fuzz/anomalies.json"
    show: int = 10  #: reproducers printed per (case, kind)
    max_stored: int = 5000  #: anomalies kept per (case, kind) for the JSON file (0: all)


@dataclass
class Acc:
    """Counts of one block (or of the whole run, merged)."""

    outcomes: collections.Counter = field(default_factory=collections.Counter)
    counts: collections.Counter = field(default_factory=collections.Counter)
    bins: collections.Counter = field(default_factory=collections.Counter)
    anomalies: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    max_seconds: float = 0.0
    max_energy: float = 0.0
    candidates: list = field(default_factory=list)

    def merge(self, other: "Acc", cap: int = 0) -> None:
        """Add ``other``'s counts; keep at most ``cap`` anomalies per kind (0: all)."""
        self.outcomes.update(other.outcomes)
        self.counts.update(other.counts)
        self.bins.update(other.bins)
        for a in other.anomalies:
            if cap and self.counts[("kept", a.kind)] >= cap:
                continue
            self.counts[("kept", a.kind)] += 1
            self.anomalies.append(a)
        self.errors.extend(other.errors)
        self.max_seconds = max(self.max_seconds, other.max_seconds)
        self.max_energy = max(self.max_energy, other.max_energy)


# ---------------------------------------------------------------------------------------
# process state (inherited by forked workers)
# ---------------------------------------------------------------------------------------
_CASES: list[Case] = CASES
_OPTS = Options()
_WARM: set[str] = set()
_BUILT: dict[tuple[int, int], Built] = {}


def _one_thread() -> None:
    """Numba's parallel kernels (stride_batch) run on the calling thread only: the
    workers are the parallelism, and SC then sees all of a stride's work."""
    import numba
    numba.set_num_threads(1)


def _init_worker() -> None:
    _one_thread()
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _rng(ci: int, block: int, stream: int = 0) -> np.random.Generator:
    return np.random.default_rng([_OPTS.seed, ci, block, stream])


def _built(ci: int, block: int) -> tuple[Built, np.random.Generator]:
    rng = _rng(ci, block)
    return _CASES[ci].build(rng), rng


def _anomaly(acc: Acc, kind: str, case: Case, b: Built, detail: str, x, a, g,
             result: dict | None = None, bins: dict | None = None) -> None:
    acc.counts[("anomaly", kind)] += 1
    if not _OPTS.max_stored or acc.counts[("stored", kind)] < _OPTS.max_stored:
        acc.counts[("stored", kind)] += 1
        acc.anomalies.append(C.Anomaly(kind, case.name, detail,
                                       C.reproducer(b.src, x, a, g), result or {},
                                       bins or {}))


def _row_bins(case: Case, b: Built, X: np.ndarray, U: np.ndarray) -> list[dict]:
    if case.bins is None:
        return [dict(b.bins) for _ in range(len(X))]
    cols = case.bins(b, X, U)
    return [{k: v[i] for k, v in cols.items()} for i in range(len(X))]


def _count_bins(acc: Acc, check: str, bins: dict, bad: bool) -> None:
    for name, label in bins.items():
        acc.bins[(check, name, label, "n")] += 1
        if bad:
            acc.bins[(check, name, label, "bad")] += 1


# ---------------------------------------------------------------------------------------
# 1. strides
# ---------------------------------------------------------------------------------------
def _stride_call(model, x, a, g):
    return model.stride(x, a) if g is None else model.stride(x, a, ground=g)


def _run_loop(model, X, U, G) -> tuple[list, np.ndarray]:
    """Every stride on its own, timed; exceptions are kept as results."""
    n = len(X)
    out: list = [None] * n
    dt = np.empty(n)
    stride = model.stride
    for i in range(n):
        x, a = X[i], U[i]
        if G is None:
            t0 = SC()
            try:
                r = stride(x, a)
            except Exception as e:  # noqa: BLE001 - an exception on valid input is a finding
                r = e
            dt[i] = SC() - t0
        else:
            g = float(G[i])
            t0 = SC()
            try:
                r = stride(x, a, ground=g)
            except Exception as e:  # noqa: BLE001
                r = e
            dt[i] = SC() - t0
        out[i] = r
    return out, dt


def _retime(model, X, U, G, dt: np.ndarray) -> None:
    for i in np.flatnonzero(dt > C.SLOW):
        g = None if G is None else float(G[i])
        for _ in range(RETIMES):
            t0 = SC()
            try:
                _stride_call(model, X[i], U[i], g)
            except Exception:  # noqa: BLE001
                pass
            dt[i] = min(dt[i], SC() - t0)


def _batch_rows(model, X, U, G) -> tuple[list, np.ndarray, Any]:
    """stride_batch over the block; per-row (failure, state, t_stance, t_flight, info)."""
    t0 = SC()
    res = model.stride_batch(X, U, G)
    total = SC() - t0
    n = len(X)
    dt = np.full(n, total / max(n, 1))

    def bisect(idx: np.ndarray, seconds: float) -> None:
        if seconds <= C.NOTICE:
            return
        if idx.size == 1:
            dt[idx[0]] = seconds
            return
        for half in (idx[: idx.size // 2], idx[idx.size // 2:]):
            t1 = SC()
            model.stride_batch(X[half], U[half], None if G is None else G[half])
            s = SC() - t1
            dt[half] = s / half.size
            bisect(half, s)

    bisect(np.arange(n), total)
    names = res.failure
    rows = []
    for i in range(n):
        info = {k: v[i] for k, v in res.info.items()}
        rows.append((names[i], res.state[i], float(res.t_stance[i]), float(res.t_flight[i]),
                     info))
    return rows, dt, res


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True)


def run_block(task: tuple[int, int, int]) -> Acc:
    """One block: strides of one random parameter set, with the per-stride checks."""
    ci, block, n = task
    case = _CASES[ci]
    acc = Acc()
    cpu0 = time.process_time()
    try:
        b, rng = _built(ci, block)
        X, U, G = case.sample(rng, b, n)
        X = np.ascontiguousarray(X, float)
        U = np.ascontiguousarray(U, float)
        model = b.model
        if case.name not in _WARM:
            _warm(model, X, U, G)
            _WARM.add(case.name)
        X0, U0 = X.copy(), U.copy()
        batch = isinstance(model, HasStrideBatch)
        if batch:
            rows, dt, _ = _batch_rows(model, X, U, G)
        else:
            results, dt = _run_loop(model, X, U, G)
            _retime(model, X, U, G, dt)
            rows = []
            for r in results:
                if isinstance(r, BaseException):
                    rows.append((C.EXCEPTION, np.full(X.shape[1], np.nan), math.nan, math.nan,
                                 {"error": f"{type(r).__name__}: {r}"}))
                else:
                    rows.append((r.failure, r.state, r.t_stance, r.t_flight, r.info))
        if not (np.array_equal(X, X0) and np.array_equal(U, U0)):
            changed = np.flatnonzero(~(np.all(X == X0, axis=1) & np.all(U == U0, axis=1)))
            i = int(changed[0])
            _anomaly(acc, "input_mutated", case, b,
                     f"{changed.size} strides wrote into their inputs", X0[i], U0[i],
                     None if G is None else float(G[i]))
        acc.counts[("seconds", "strides")] += float(dt.sum())
        bins = _row_bins(case, b, X, U)
        sampled = _oracle_rows(case, ci, block, n)
        cand = _candidate_rows(ci, block, n)
        for i, (fail, state, t_st, t_fl, info) in enumerate(rows):
            g = None if G is None else float(G[i])
            _check_row(acc, case, b, X0[i], U0[i], g, fail, state, t_st, t_fl, info,
                       float(dt[i]), bins[i], i in sampled)
            if i in cand and fail != C.EXCEPTION:
                acc.candidates.append({
                    "ci": ci, "block": block, "row": i, "x": X0[i], "a": U0[i],
                    "g": 0.0 if g is None else g, "has_ground": G is not None,
                    "failure": fail, "state": np.asarray(state, float), "t_stance": t_st,
                    "t_flight": t_fl, "bins": bins[i]})
        if batch:
            _check_batch(acc, case, b, X0, U0, G, rows, rng)
    except Exception:  # noqa: BLE001 - a bug of the harness: reported, never hidden
        acc.errors.append(f"{case.name} block {block}: {traceback.format_exc()}")
    acc.counts[("cpu", "strides")] += time.process_time() - cpu0
    return acc


def _warm(model, X, U, G) -> None:
    for i in range(min(WARMUP_ROWS, len(X))):
        try:
            _stride_call(model, X[i], U[i], None if G is None else float(G[i]))
        except Exception:  # noqa: BLE001
            pass
    if isinstance(model, HasStrideBatch):
        try:
            k = min(WARMUP_ROWS, len(X))
            model.stride_batch(X[:k], U[:k], None if G is None else G[:k])
        except Exception:  # noqa: BLE001
            pass


_PLAN: dict[int, int] = {}  #: case index -> number of blocks (set by run)


def _per_block(sample: int, ci: int) -> int:
    """Rows per block of case ``ci`` for a sample of ``sample`` strides over all cases."""
    return int(math.ceil(sample / max(len(_CASES), 1) / max(_PLAN.get(ci, 1), 1)))


def _candidate_rows(ci: int, block: int, n: int) -> set[int]:
    """The rows of a block re-run by the reference (its own random stream)."""
    if _OPTS.reference_sample <= 0 or _CASES[ci].reference is None:
        return set()
    k = _per_block(_OPTS.reference_sample, ci)
    rng = _rng(ci, block, 1)
    return set(rng.choice(n, size=min(k, n), replace=False).tolist())


def _oracle_rows(case: Case, ci: int, block: int, n: int) -> set[int]:
    """The rows of a block given the flight oracle: all if it is cheap, else a sample."""
    if case.oracle is None:
        return set()
    if case.cheap_oracle:
        return set(range(n))
    k = _per_block(_OPTS.oracle_sample, ci)
    rng = _rng(ci, block, 2)
    return set(rng.choice(n, size=min(k, n), replace=False).tolist())


def _check_row(acc: Acc, case: Case, b: Built, x, a, g, fail, state, t_st, t_fl, info,
               seconds: float, bins: dict, oracle_row: bool) -> None:
    """The per-stride checks (see ``checks``)."""
    label = C.outcome_label(fail)
    acc.outcomes[label] += 1
    acc.max_seconds = max(acc.max_seconds, seconds)
    state = np.asarray(state, float) if not isinstance(state, np.ndarray) else state
    res = None

    def result() -> dict:
        nonlocal res
        if res is None:
            res = C.result_dict(fail, state, t_st, t_fl, seconds)
        return res

    def flag(kind: str, detail: str) -> None:
        _anomaly(acc, kind, case, b, detail, x, a, g, result(), bins)

    if seconds > C.NOTICE:
        acc.counts[("info", "over_notice")] += 1
        if seconds > C.SLOW:
            flag("slow", f"{seconds * 1e3:.1f} ms (limit {C.SLOW * 1e3:.0f} ms)")
    if fail == C.EXCEPTION:
        flag("exception", info.get("error", ""))
        return
    if fail is not None and fail not in FAILURES:
        flag("unknown_failure", f"failure {fail!r} is not one of FAILURES")
        return
    t_st, t_fl = float(t_st), float(t_fl)
    if fail is None:
        bad = C.nonfinite_fields(state, t_st, t_fl, info)
        if state.shape != b.units.shape:
            bad.insert(0, f"state shape {state.shape}")
        if bad:
            flag("nonfinite_success", "success with non-finite " + ", ".join(bad))
    else:
        problems = []
        if not np.all(np.isnan(state)):
            problems.append(f"state {state.tolist()} is not NaN")
        if not math.isnan(t_fl):
            problems.append(f"t_flight {t_fl!r} is not NaN")
        if fail == "no_touchdown" and not math.isnan(t_st) and not case.starts_in_stance:
            problems.append(f"no_touchdown with t_stance {t_st!r} (no stance began)")
        if problems:
            flag("failure_fields", f"{fail}: " + "; ".join(problems))
    if t_st < 0.0 or t_fl < 0.0:
        flag("negative_time", f"t_stance {t_st!r}, t_flight {t_fl!r}")
    if t_st == 0.0 and fail in (None, "no_flight", "no_liftoff"):
        flag("zero_stance", f"{fail or 'success'} with t_stance 0")
    # energy
    if fail is None and case.energy is not None and (
            case.dissipative or (case.conserves is not None and case.conserves(b, a))):
        e0 = case.energy(b, x, a)
        e1 = case.energy(b, state, a) + b.weight * (g or 0.0)
        if math.isfinite(e0) and math.isfinite(e1):
            err = (e1 - e0) / max(abs(e0), b.energy_unit)
            tol = _OPTS.energy_tol
            bad = err > tol if case.dissipative else abs(err) > tol
            acc.counts[("energy", "checked")] += 1
            acc.max_energy = max(acc.max_energy, abs(err))
            _count_bins(acc, "energy", bins, bad)
            if bad:
                flag("energy", f"energy {'gained' if err > 0 else 'changed'} by {err:.3g} "
                               f"(relative to max(|E|, M g l0); E = {float(e0)!r} J)")
    # flight oracle
    if oracle_row and case.oracle is not None:
        row = {"failure": fail, "state": state, "t_stance": t_st, "t_flight": t_fl,
               "info": {k: info.get(k) for k in case.keep_info}}
        t0 = PC()
        status, msg = case.oracle(b, x, a, 0.0 if g is None else g, row)
        acc.counts[("seconds", "oracle")] += PC() - t0
        acc.counts[("oracle", status)] += 1
        if status in ("ok", "anomaly"):
            _count_bins(acc, "oracle", bins, status == "anomaly")
        if status == "anomaly":
            flag("flight_oracle", msg)


def _check_batch(acc: Acc, case: Case, b: Built, X, U, G, rows, rng) -> None:
    n = len(X)
    for i in rng.choice(n, size=min(BATCH_CHECK_ROWS, n), replace=False).tolist():
        g = None if G is None else float(G[i])
        try:
            r = _stride_call(b.model, X[i], U[i], g)
        except Exception as e:  # noqa: BLE001
            _anomaly(acc, "batch_mismatch", case, b, f"stride raised {e!r} where "
                     "stride_batch did not", X[i], U[i], g)
            continue
        fail, state, t_st, t_fl, _ = rows[i]
        if not (r.failure == fail and _same(r.state, state) and _same(r.t_stance, t_st)
                and _same(r.t_flight, t_fl)):
            _anomaly(acc, "batch_mismatch", case, b,
                     f"stride_batch row {i}: {fail} {np.asarray(state).tolist()} "
                     f"{t_st!r} {t_fl!r}; stride: {r.failure} {r.state.tolist()} "
                     f"{r.t_stance!r} {r.t_flight!r}", X[i], U[i], g)


# ---------------------------------------------------------------------------------------
# 2. bad input
# ---------------------------------------------------------------------------------------
def _bad_calls(case: Case, b: Built, x: np.ndarray, a: np.ndarray,
               has_ground: bool) -> list[tuple[str, str, Any]]:
    """(label, reproducer, thunk) of calls that must raise ValueError."""
    model = b.model
    calls: list[tuple[str, str, Any]] = []
    ns, na = len(x), len(a)
    xs, as_ = x.tolist(), a.tolist()

    def stride_call(label, state, action, **kw):
        g = kw.get("ground")
        src = C.reproducer(b.src, state, action, None) if "ground" not in kw else \
            f"{b.src}.stride({C.py(state)}, {C.py(action)}, ground={C.py(g)})"
        calls.append((label, src, lambda: model.stride(state, action, **kw)))

    for i in range(ns):
        bad = x.copy()
        bad[i] = math.nan
        stride_call(f"state[{i}] = nan", bad, a)
    for v, lab in ((math.inf, "inf"), (-math.inf, "-inf")):
        bad = x.copy()
        bad[-1] = v
        stride_call(f"state[-1] = {lab}", bad, a)
    stride_call("bool in state", [True] + xs[1:], a)
    stride_call("str in state", ["1.0"] + xs[1:], a)
    stride_call("None in state", [None] + xs[1:], a)
    stride_call("state is a string", "1.0" * ns, a)
    stride_call("state is None", None, a)
    stride_call("state too long", xs + [0.0], a)
    stride_call("state too short", xs[:-1], a)
    stride_call("state 2-D", x.reshape(1, -1), a)
    stride_call("complex state", x.astype(complex), a)
    stride_call("bool array state", np.ones(ns, bool), a)
    if ns > 1:
        stride_call("scalar state", 1.0, a)
    for v, lab in ((math.nan, "nan"), (math.inf, "inf")):
        bad = a.copy()
        bad[0] = v
        stride_call(f"action[0] = {lab}", x, bad)
    stride_call("bool action", x, [True] * na)
    stride_call("str action", x, ["0.5"] * na)
    stride_call("action too long", x, as_ + [0.0])
    stride_call("empty action", x, [])
    stride_call("action is None", x, None)
    stride_call("complex action", x, a.astype(complex))
    if model.action_names and model.action_names[0] == "beta":
        for v in (0.0, math.pi, -0.1, 3.5):
            stride_call(f"beta = {v!r}", x, [v] + as_[1:])
    if has_ground:
        for v in (math.nan, math.inf, True, "0.1", None):
            stride_call(f"ground = {v!r}", x, a, ground=v)
    else:
        stride_call("ground = 0.1 on a flat-only section", x, a, ground=0.1)
    # parameters
    p = model.params
    for f in dataclasses.fields(p):
        value = getattr(p, f.name)
        if isinstance(value, bool):
            bads = [1, "yes", None]
        elif isinstance(value, float):
            bads = [math.nan, math.inf, True, "1.0", None]
            if f.name in POSITIVE_FIELDS:
                bads.append(-1.0)
        elif isinstance(value, str):
            bads = ["bogus", None, 1.0]
        else:
            continue
        for v in bads:
            calls.append((f"{type(p).__name__}.{f.name} = {v!r}",
                          f"dataclasses.replace({p!r}, {f.name}={C.py(v)})",
                          lambda f=f, v=v: dataclasses.replace(p, **{f.name: v})))
    if case.bad_ctor is not None:
        import slip_envs.models as models
        scope = {n: getattr(models, n) for n in models.__all__}
        for label, src in case.bad_ctor(b):
            calls.append((label, src, lambda src=src: eval(src, scope)))  # noqa: S307
    return calls


def run_bad_inputs(ci: int) -> Acc:
    case = _CASES[ci]
    acc = Acc()
    try:
        b, rng = _built(ci, 0)
        X, U, G = case.sample(rng, b, 8)
        for label, src, thunk in _bad_calls(case, b, X[0], U[0], G is not None):
            acc.counts[("bad_input", "checked")] += 1
            try:
                thunk()
            except ValueError:
                continue
            except Exception as e:  # noqa: BLE001
                detail = f"{label}: raised {type(e).__name__}: {e}"[:300]
            else:
                detail = f"{label}: accepted"
            acc.counts[("anomaly", "bad_input")] += 1
            acc.anomalies.append(C.Anomaly("bad_input", case.name, detail, src))
    except Exception:  # noqa: BLE001
        acc.errors.append(f"{case.name} bad inputs: {traceback.format_exc()}")
    return acc


# ---------------------------------------------------------------------------------------
# 3. references
# ---------------------------------------------------------------------------------------
class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def run_reference(c: dict) -> dict:
    ci = c["ci"]
    case = _CASES[ci]
    key = (ci, c["block"])
    if key not in _BUILT:
        if len(_BUILT) > 256:
            _BUILT.clear()
        _BUILT[key] = _built(ci, c["block"])[0]
    b = _BUILT[key]
    out = {"ci": ci, "c": c}
    cpu0 = time.process_time()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, _OPTS.reference_timeout)
    t0 = PC()
    try:
        # a fresh floating-point state per task: a timeout inside numpy can leave a
        # handler behind (e.g. linalg's "raise on invalid") that would fire later
        with np.errstate(all="ignore", call=None):
            ref = case.reference(b.model, c["x"], c["a"], c["g"])
        kind, detail, d = C.compare_reference(c["failure"], c["state"], c["t_stance"], ref,
                                              b.units, case.angles, _OPTS.tol)
        out["ref"] = "|".join(sorted("success" if v is None else v for v in ref.accept))
    except _Timeout:
        kind, detail, d = "undecided", f"reference timeout ({_OPTS.reference_timeout} s)", math.nan
    except Exception as e:  # noqa: BLE001 - an adapter that breaks: undecided, and counted
        kind, detail, d = "undecided", f"adapter error {type(e).__name__}: {e}"[:300], math.nan
        out["adapter_error"] = (C.reproducer(b.src, c["x"], c["a"], c["g"]) + "\n"
                                + traceback.format_exc())
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
    out.update(kind=kind, detail=detail, distance=d, seconds=PC() - t0, src=b.src,
               cpu=time.process_time() - cpu0)
    return out


def _round_robin(cands: list[dict]) -> list[dict]:
    """The reference order: round robin over the cases with fast references, then round
    robin over those with slow ones (``Case.slow_reference``), so that the time budget
    runs out, if it does, in the slow cases' share."""
    out = []
    for slow in (False, True):
        by_case: dict[int, list[dict]] = collections.defaultdict(list)
        for c in cands:
            if _CASES[c["ci"]].slow_reference == slow:
                by_case[c["ci"]].append(c)
        queues = [collections.deque(v) for _, v in sorted(by_case.items())]
        while queues:
            for q in list(queues):
                out.append(q.popleft())
                if not q:
                    queues.remove(q)
    return out


# ---------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------
@dataclass
class Report:
    options: Options
    cases: list[str]
    unavailable: dict[str, str]
    acc: dict[str, Acc]
    reference: dict[str, collections.Counter]
    ref_max: dict[str, float]
    ref_examples: dict[str, list[dict]]
    errors: list[str]
    runtime: float
    phase_seconds: dict[str, float]
    ref_done: int = 0
    ref_planned: int = 0

    @property
    def anomalies(self) -> list[C.Anomaly]:
        return [a for acc in self.acc.values() for a in acc.anomalies]

    def anomaly_count(self, case: str | None = None, kind: str | None = None) -> int:
        total = 0
        for name, acc in self.acc.items():
            if case is not None and name != case:
                continue
            for (tag, k), v in acc.counts.items():
                if tag == "anomaly" and (kind is None or k == kind):
                    total += v
        return total

    @property
    def exit_code(self) -> int:
        if self.errors:
            return 3
        return 1 if self.anomaly_count() else 0


def select(patterns: tuple[str, ...], cases: list[Case]) -> list[Case]:
    if not patterns:
        return list(cases)
    out = []
    for c in cases:
        if any(fnmatch.fnmatchcase(c.name, p) or c.name.startswith(p + "/") for p in patterns):
            out.append(c)
    unknown = [p for p in patterns if not any(
        fnmatch.fnmatchcase(c.name, p) or c.name.startswith(p + "/") for c in cases)]
    if unknown:
        raise ValueError(f"--models: no case matches {unknown}; cases: "
                         f"{', '.join(c.name for c in cases)}")
    return out


def _pool(workers: int):
    if workers <= 1:
        return None
    return multiprocessing.get_context("fork").Pool(workers, initializer=_init_worker)


def _imap(pool, fn, tasks):
    if pool is None:
        return map(fn, tasks)
    return pool.imap_unordered(fn, tasks, chunksize=1)


def run(options: Options | None = None, cases: list[Case] | None = None,
        progress: bool = True) -> Report:
    """Run the fuzz; see the module docstring."""
    global _CASES, _OPTS
    opts = options or Options()
    t_start = PC()
    chosen = select(opts.models, cases if cases is not None else CASES)
    unavailable = {c.name: why for c in chosen if (why := c.available())}
    _CASES = [c for c in chosen if c.name not in unavailable]
    _OPTS = opts
    _WARM.clear()
    _BUILT.clear()
    per_case = opts.strides // max(len(_CASES), 1)
    tasks = []
    _PLAN.clear()
    for ci in range(len(_CASES)):
        n_blocks = max(1, int(math.ceil(per_case / opts.block)))
        _PLAN[ci] = n_blocks
        left = per_case
        for blk in range(n_blocks):
            k = min(opts.block, left)
            left -= k
            if k > 0:
                tasks.append((ci, blk, k))
    # interleave the cases so that a slow case does not end up alone at the end
    tasks.sort(key=lambda t: (t[1], t[0]))
    warnings.simplefilter("ignore")
    old_err = np.seterr(all="ignore")
    if opts.workers <= 1:  # no pool: this process runs the strides (with a pool, it must
        _one_thread()      # not start numba's threads before forking)
    accs = {c.name: Acc() for c in _CASES}
    phase: dict[str, float] = {}
    pool = _pool(opts.workers)
    try:
        t0 = PC()
        done = 0
        next_note = 0.1
        for ci, acc in _imap(pool, _run_block_task, tasks):
            accs[_CASES[ci].name].merge(acc, opts.max_stored)
            accs[_CASES[ci].name].candidates.extend(acc.candidates)
            done += 1
            if progress and done / len(tasks) >= next_note:
                print(f"  strides: {done}/{len(tasks)} blocks, {PC() - t0:.0f} s", flush=True)
                next_note += 0.1
        phase["strides"] = PC() - t0
        t0 = PC()
        for ci, acc in _imap(pool, _run_bad_task, range(len(_CASES))):
            accs[_CASES[ci].name].merge(acc, opts.max_stored)
        phase["bad_input"] = PC() - t0
        # references
        t0 = PC()
        cands = _round_robin([c for a in accs.values() for c in a.candidates])
        reference = {c.name: collections.Counter() for c in _CASES}
        ref_max = {c.name: 0.0 for c in _CASES}
        examples: dict[str, list[dict]] = collections.defaultdict(list)
        errors = [e for a in accs.values() for e in a.errors]
        n_done = 0
        next_note = 0.1
        if cands:
            it = _imap(pool, run_reference, cands)
            try:
                for out in it:
                    n_done += 1
                    _take_reference(out, accs, reference, ref_max, examples, errors)
                    elapsed = PC() - t0
                    # progress: every tenth of the sample or of the time budget
                    done_frac = max(n_done / len(cands), elapsed / opts.time_budget)
                    if progress and done_frac >= next_note:
                        disagree = sum(r[k] for r in reference.values()
                                       for k in ("reference_state", "reference_outcome"))
                        print(f"  references: {n_done}/{len(cands)} strides, {elapsed:.0f} s "
                              f"of a {opts.time_budget:.0f} s budget, {disagree} "
                              f"disagreements", flush=True)
                        while next_note <= done_frac:
                            next_note += 0.1
                    if elapsed > opts.time_budget:
                        break
            finally:
                if pool is not None:
                    pool.terminate()
                    pool.join()
                    pool = None
        phase["references"] = PC() - t0
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        np.seterr(**old_err)
    report = Report(opts, [c.name for c in _CASES], unavailable, accs, reference, ref_max,
                    dict(examples), errors, PC() - t_start, phase, n_done, len(cands))
    return report


def _run_block_task(task):
    return task[0], run_block(task)


def _run_bad_task(ci):
    return ci, run_bad_inputs(ci)


def _take_reference(out: dict, accs, reference, ref_max, examples, errors) -> None:
    case = _CASES[out["ci"]]
    c = out["c"]
    kind = out["kind"]
    reference[case.name][kind] += 1
    reference[case.name]["compared"] += 1
    accs[case.name].counts[("cpu", "references")] += out.get("cpu", 0.0)
    model = "success" if c["failure"] is None else c["failure"]
    accs[case.name].counts[("confusion", f"{model} -> {out.get('ref', 'undecided')}")] += 1
    if kind == "agree":
        reference[case.name]["agree_success" if c["failure"] is None else "agree_failure"] += 1
    if math.isfinite(out["distance"]):
        ref_max[case.name] = max(ref_max[case.name], out["distance"])
    if "adapter_error" in out:
        reference[case.name]["adapter_error"] += 1
        if reference[case.name]["adapter_error"] <= 3:
            errors.append(f"{case.name} reference adapter: {out['adapter_error']}")
    acc = accs[case.name]
    g = c["g"] if c["has_ground"] else None
    for check in ("reference",):
        if kind in ("agree", "reference_state", "reference_outcome"):
            _count_bins(acc, check, c["bins"], kind != "agree")
    if kind in C.ANOMALY_KINDS:
        acc.counts[("anomaly", kind)] += 1
        if _OPTS.max_stored and acc.counts[("kept", kind)] >= _OPTS.max_stored:
            return
        acc.counts[("kept", kind)] += 1
        acc.anomalies.append(C.Anomaly(
            kind, case.name, out["detail"], C.reproducer(out["src"], c["x"], c["a"], g),
            C.result_dict(c["failure"], c["state"], c["t_stance"], c["t_flight"]), c["bins"]))
    elif kind in ("ambiguous", "unverified", "undecided"):
        if len(examples[(case.name, kind)]) < 5:
            examples[(case.name, kind)].append(
                {"detail": out["detail"], "repro": C.reproducer(out["src"], c["x"], c["a"], g)})


# ---------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------
def _table(headers: list[str], rows: list[list[Any]]) -> str:
    cells = [[str(h) for h in headers]] + [[str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = []
    for j, r in enumerate(cells):
        lines.append("  ".join(v.ljust(widths[i]) if i == 0 else v.rjust(widths[i])
                               for i, v in enumerate(r)))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_report(rep: Report) -> str:
    o = rep.options
    out = []
    n = sum(sum(a.outcomes.values()) for a in rep.acc.values())
    out.append(f"slip-envs fuzz: seed {o.seed}, {n} "
               f"strides over {len(rep.cases)} cases, {rep.runtime:.0f} s "
               f"(strides {rep.phase_seconds.get('strides', 0):.0f} s, bad input "
               f"{rep.phase_seconds.get('bad_input', 0):.0f} s, references "
               f"{rep.phase_seconds.get('references', 0):.0f} s; {o.workers} workers)")
    cpu = {k: sum(a.counts.get(("cpu", k), 0.0) for a in rep.acc.values())
           for k in ("strides", "references")}
    out.append(f"  CPU time of the workers: strides {cpu['strides']:.0f} s, references "
               f"{cpu['references']:.0f} s (wall time depends on the machine's load)")
    for name, why in rep.unavailable.items():
        out.append(f"  (skipped {name}: {why})")
    names = ["ok", *FAILURES, "exception", "other"]
    rows = []
    for case in rep.cases:
        a = rep.acc[case]
        rows.append([case, sum(a.outcomes.values())] + [a.outcomes.get(k, 0) for k in names]
                    + [a.counts.get(("info", "over_notice"), 0),
                       a.counts.get(("anomaly", "slow"), 0), f"{a.max_seconds * 1e3:.2f}"])
    out.append("\nOutcomes per case (strides over 10 ms / 50 ms, slowest stride [ms]; CPU "
               "time of each stride):")
    out.append(_table(["case", "strides", *names, ">10ms", ">50ms", "max ms"], rows))
    kinds = [k for k in C.ANOMALY_KINDS if rep.anomaly_count(kind=k)]
    out.append("\nAnomalies per case:" if kinds else "\nAnomalies per case: none")
    if kinds:
        rows = [[case] + [rep.anomaly_count(case, k) for k in kinds]
                + [rep.anomaly_count(case)] for case in rep.cases]
        out.append(_table(["case", *kinds, "total"], rows))
    rows = []
    for case in rep.cases:
        r = rep.reference.get(case, {})
        a = rep.acc[case]
        if not r and not a.counts.get(("energy", "checked")) and not any(
                k[0] == "oracle" for k in a.counts):
            continue
        rows.append([case, r.get("compared", 0), r.get("agree", 0), r.get("reference_state", 0),
                     r.get("reference_outcome", 0), r.get("ambiguous", 0), r.get("unverified", 0),
                     r.get("undecided", 0), f"{rep.ref_max.get(case, 0.0):.1e}",
                     a.counts.get(("energy", "checked"), 0), f"{a.max_energy:.1e}",
                     a.counts.get(("oracle", "ok"), 0) + a.counts.get(("oracle", "anomaly"), 0),
                     a.counts.get(("oracle", "ambiguous"), 0)])
    out.append(f"\nIndependent checks ({rep.ref_done} of {rep.ref_planned} planned reference "
               f"strides done; tolerance {o.tol:g} natural units, energy {o.energy_tol:g}):")
    out.append(_table(["case", "ref", "agree", "state", "outcome", "near-tie", "unverified",
                       "undecided", "max diff", "energy", "max dE", "oracle", "near-tie"], rows))
    # diagnostics by parameter bins
    merged: collections.Counter = collections.Counter()
    for case, a in rep.acc.items():
        for (check, bname, label, what), v in a.bins.items():
            merged[(case, check, bname, label, what)] += v
    brows = []
    for (case, check, bname, label, what), v in sorted(merged.items()):
        if what != "n":
            continue
        bad = merged.get((case, check, bname, label, "bad"), 0)
        if bad:
            brows.append([case, check, bname, label, f"{bad}/{v}", f"{100.0 * bad / v:.1f} %"])
    if brows:
        out.append("\nWhere the anomalies are (checked strides per parameter bin):")
        out.append(_table(["case", "check", "bin", "range", "anomalies", "rate"], brows))
    # reproducers
    shown = collections.Counter()
    lines = []
    for an in sorted(rep.anomalies, key=lambda a: (a.case, a.kind)):
        key = (an.case, an.kind)
        if shown[key] >= o.show:
            continue
        shown[key] += 1
        lines.append(f"[{an.case}] {an.kind}: {an.detail}\n    {an.repro}")
    if lines:
        out.append(f"\nReproducers (up to {o.show} per case and kind):")
        out.extend(lines)
    if rep.ref_examples:
        out.append("\nNear ties, unverified and undecided reference strides (examples):")
        for (case, kind), exs in sorted(rep.ref_examples.items()):
            for e in exs[:2]:
                out.append(f"[{case}] {kind}: {e['detail']}\n    {e['repro']}")
    if rep.errors:
        out.append("\nHARNESS ERRORS (bugs of the fuzzer, not of the models):")
        out.extend(rep.errors[:10])
    total = rep.anomaly_count()
    where = ""
    if o.json_path and total:
        kept = len(rep.anomalies)
        where = (f"; written to {o.json_path}" + ("" if kept == total else
                 f" ({kept} kept: at most {o.max_stored} per case and kind, --max-stored)"))
    out.append(f"\n{total} anomalies{where}.")
    return "\n".join(out)


def write_json(rep: Report, path: str | os.PathLike) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    data = {
        "options": dataclasses.asdict(rep.options),
        "runtime_seconds": rep.runtime,
        "phase_seconds": rep.phase_seconds,
        "cpu_seconds": {k: sum(a.counts.get(("cpu", k), 0.0) for a in rep.acc.values())
                        for k in ("strides", "references")},
        "cases": rep.cases,
        "unavailable": rep.unavailable,
        "outcomes": {c: dict(a.outcomes) for c, a in rep.acc.items()},
        "anomaly_counts": {c: {k: v for (t, k), v in a.counts.items() if t == "anomaly"}
                           for c, a in rep.acc.items()},
        "reference": {c: dict(v) for c, v in rep.reference.items()},
        "reference_confusion": {c: {k: v for (t, k), v in a.counts.items() if t == "confusion"}
                                for c, a in rep.acc.items()},
        "reference_strides": {"done": rep.ref_done, "planned": rep.ref_planned},
        "bins": [{"case": c, "check": k[0], "bin": k[1], "range": k[2], "what": k[3], "count": v}
                 for c, a in rep.acc.items() for k, v in a.bins.items()],
        "errors": rep.errors,
        "anomalies_kept_per_case_and_kind": rep.options.max_stored or "all",
        "anomalies": [a.as_dict() for a in rep.anomalies],
    }
    with open(path, "w") as fh:
        json.dump(data, fh, indent=1, default=_json_default)


def _json_default(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)
