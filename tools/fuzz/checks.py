"""What counts as an anomaly, and the small measures the checks share.

Anomaly kinds (each makes ``make fuzz`` fail):

* ``exception``: a stride raised on valid input;
* ``bad_input``: bad input (NaN, inf, bool, str, None, complex, a wrong shape, a value
  outside the documented range) was accepted, or raised something else than ValueError;
* ``unknown_failure``: a failure name outside ``slip_envs.models.base.FAILURES``;
* ``nonfinite_success``: a success with a NaN/inf state, time or numeric info entry;
* ``failure_fields``: a failure whose state is not NaN, whose t_flight is not NaN, or a
  no_touchdown with a stance time (the vocabulary: nothing after the failure is known);
* ``negative_time``: t_stance or t_flight < 0;
* ``zero_stance``: a stance of zero duration ending in liftoff (success, no_flight) or
  no_liftoff: a loaded leg (l_dot < 0) cannot lift off at once;
* ``slow``: a stride over SLOW seconds (strides over NOTICE are counted, not flagged);
* ``energy``: a conservative stride whose energy changes by more than the tolerance,
  relative to max(|E|, M g l0) (dissipative models: an energy gain);
* ``reference_outcome`` / ``reference_state``: disagreement with the scipy reference;
* ``flight_oracle``: the closed-form flight check contradicts the stride;
* ``batch_mismatch``: a ``stride_batch`` row differs from ``stride`` on the same input;
* ``input_mutated``: a stride wrote into its input arrays.

Counted but not anomalies: ``ambiguous`` (a near tie of two events, within the margins
``oracle.ROUNDOFF``, ``oracle.STATE_TIE``, ``references.NEAR_TIE``), ``unverified`` (a
model's failure in stance where the reference cannot name failures), ``undecided`` (the
reference did not decide, e.g. beyond its horizon).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_envs.models.base import FAILURES

from .references import UNDECIDED, RefResult

SLOW = 0.050  #: a stride slower than this is an anomaly [s]
NOTICE = 0.010  #: strides slower than this are counted [s]
STATE_TOL = 1e-8  #: reference agreement, natural-unit relative measure [-]
ENERGY_TOL = 1e-8  #: energy conservation, relative to max(|E|, M g l0) [-]

ANOMALY_KINDS = ("exception", "bad_input", "unknown_failure", "nonfinite_success",
                 "failure_fields", "negative_time", "zero_stance", "slow", "energy",
                 "reference_outcome", "reference_state", "flight_oracle", "batch_mismatch",
                 "input_mutated")
INFO_KINDS = ("ambiguous", "unverified", "undecided")
#: failures in stance that a success-only reference can neither confirm nor deny
PHYSICAL = frozenset({"fell", "reversed", "no_touchdown", "no_liftoff"})
EXCEPTION = "exception"


TOKEN_TEXT = {"stance": "a stance (l_dot < 0 and COM vx > 0 at touchdown)",
              "fell@flight": "fell in flight", "fell": "fell",
              "no_touchdown": "no_touchdown", "reversed": "reversed"}


def outcome_label(failure: Any) -> str:
    """A row label for the outcome table."""
    if failure is None:
        return "ok"
    if failure in FAILURES or failure == EXCEPTION:
        return str(failure)
    return "other"


def distance(x: np.ndarray, ref: np.ndarray, units: np.ndarray,
             angles: tuple[int, ...] = ()) -> float:
    """max_i |x_i - ref_i| / max(|ref_i|, u_i); angle coordinates compared mod 2 pi."""
    x = np.asarray(x, float)
    ref = np.asarray(ref, float)
    d = np.abs(x - ref)
    for i in angles:
        d[i] = abs(math.remainder(float(x[i] - ref[i]), 2.0 * math.pi))
    return float(np.max(d / np.maximum(np.abs(ref), units)))


def kernel_tokens(failure: str | None, t_stance: float) -> frozenset[str]:
    """The flight-oracle tokens a model's outcome satisfies (see ``oracle``)."""
    began = math.isfinite(t_stance)
    if failure == "no_touchdown":  # on a touchdown section: the *next* touchdown
        return frozenset({"no_touchdown", "stance"}) if began else frozenset({"no_touchdown"})
    if failure == "fell":
        return frozenset({"fell", "stance"}) if began else frozenset({"fell", "fell@flight"})
    if failure == "reversed":
        return frozenset({"reversed", "stance"}) if began and t_stance > 0 else \
            frozenset({"reversed"})
    if failure in (None, "no_flight", "no_liftoff"):
        return frozenset({"stance"})
    if failure in ("integration_failed", "double_support"):
        return frozenset({"stance"}) if began else frozenset()
    return frozenset()


def compare_reference(failure: str | None, state: np.ndarray, t_stance: float,
                      ref: RefResult, units: np.ndarray, angles: tuple[int, ...],
                      tol: float) -> tuple[str, str, float]:
    """(kind, detail, distance): kind "agree", an anomaly kind or an info kind."""
    if UNDECIDED in ref.accept:
        return "undecided", ref.note, math.nan
    if failure == "no_liftoff" and math.isfinite(t_stance) and math.isfinite(ref.t_event) \
            and ref.t_event >= t_stance * (1.0 - 1e-9):
        return "agree", "", math.nan  # the reference's event comes after the model's cap
    want = ", ".join("success" if a is None else a for a in
                     sorted(ref.accept, key=lambda a: "" if a is None else a))
    if failure in ref.accept:
        if failure is not None:
            return "agree", "", math.nan
        d = distance(state, ref.state, units, angles)
        if d <= tol:
            return "agree", "", d
        detail = (f"next state differs by {d:.3g} (natural units): model "
                  f"{np.asarray(state).tolist()}, reference {ref.state.tolist()}")
        return ("ambiguous" if ref.near_tie else "reference_state"), detail, d
    got = "success" if failure is None else failure
    detail = f"model says {got}, reference says {want}"
    if ref.note:
        detail += f" ({ref.note})"
    if None in ref.accept and not ref.first_event and failure in PHYSICAL:
        return "unverified", detail, math.nan
    if ref.near_tie:
        return "ambiguous", detail, math.nan
    return "reference_outcome", detail, math.nan


def nonfinite_fields(state: np.ndarray, t_stance: float, t_flight: float,
                     info: dict) -> list[str]:
    """Names of the non-finite parts of a success (state, times, numeric info)."""
    bad = []
    if not np.all(np.isfinite(state)):
        bad.append("state")
    if not math.isfinite(t_stance):
        bad.append("t_stance")
    if not math.isfinite(t_flight):
        bad.append("t_flight")
    for key, value in info.items():
        if isinstance(value, (bool, np.bool_, str)) or value is None:
            continue
        if isinstance(value, (int, float, np.integer, np.floating)):
            if not math.isfinite(value):
                bad.append(f"info[{key!r}]")
        elif isinstance(value, (np.ndarray, list, tuple)):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                continue
            if not np.all(np.isfinite(arr)):
                bad.append(f"info[{key!r}]")
    return bad


def py(value: Any) -> str:
    """Python source for a value, floats at full precision, non-finite spelled out."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "float('nan')"
        if math.isinf(v):
            return "float('inf')" if v > 0 else "-float('inf')"
        return repr(v)
    if isinstance(value, (int, np.integer)):
        return repr(int(value))
    if isinstance(value, np.ndarray):
        if value.dtype == np.float64 and value.ndim == 1:
            return "[" + ", ".join(py(v) for v in value.tolist()) + "]"
        return f"np.array({py(value.tolist())}, dtype={str(value.dtype)!r})"
    if isinstance(value, list):
        return "[" + ", ".join(py(v) for v in value) + "]"
    if isinstance(value, tuple):
        return "(" + ", ".join(py(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    return repr(value)


def reproducer(src: str, state: Any, action: Any, ground: float | None) -> str:
    """``Model(Params(...)).stride([...], [...])`` with full-precision reprs."""
    g = "" if not ground else f", ground={py(ground)}"
    return f"{src}.stride({py(state)}, {py(action)}{g})"


@dataclass
class Anomaly:
    """One anomaly, with what is needed to reproduce it."""

    kind: str
    case: str
    detail: str
    repro: str
    result: dict = field(default_factory=dict)
    bins: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"kind": self.kind, "case": self.case, "detail": self.detail,
                "repro": self.repro, "result": self.result, "bins": self.bins}


def result_dict(failure: Any, state: Any, t_stance: float, t_flight: float,
                seconds: float | None = None) -> dict:
    out = {"failure": failure, "state": [float(v) for v in np.ravel(state)],
           "t_stance": float(t_stance), "t_flight": float(t_flight)}
    if seconds is not None:
        out["seconds"] = float(seconds)
    return out
