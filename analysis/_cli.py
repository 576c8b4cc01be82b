"""Shared helpers of the command-line tools: argparse value types and JSON output.

Every CLI of the project (``python -m slip_envs.analysis …``, ``train.py``) validates its numbers
with these types, so a bad value gets the same clear message everywhere, and writes
its JSON through :func:`write_json`, so numpy values and complex multipliers always
serialise the same way.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Callable


def _describe(low: float, high: float, open_low: bool, open_high: bool) -> str:
    """'> 0', '>= 1', 'in (0, 180)', or '' for an unbounded interval."""
    lo_op = ">" if open_low else ">="
    hi_op = "<" if open_high else "<="
    if math.isinf(low) and math.isinf(high):
        return ""
    if math.isinf(high):
        return f"{lo_op} {low:g}"
    if math.isinf(low):
        return f"{hi_op} {high:g}"
    left = "(" if open_low else "["
    right = ")" if open_high else "]"
    return f"in {left}{low:g}, {high:g}{right}"


def real_arg(low: float = -math.inf, high: float = math.inf, *, open_low: bool = False,
             open_high: bool = False, what: str = "value") -> Callable[[str], float]:
    """An argparse type: a finite float in the interval from ``low`` to ``high``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        ok = (math.isfinite(v) and (v > low if open_low else v >= low)
              and (v < high if open_high else v <= high))
        if not ok:
            span = _describe(low, high, open_low, open_high)
            rule = span if span.startswith("in ") else (f"finite and {span}" if span else "finite")
            raise argparse.ArgumentTypeError(f"{what} must be {rule}, got {text!r}")
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


def int_arg(low: int = 1, high: int | None = None, *, what: str = "value") -> Callable[[str], int]:
    """An argparse type: an integer in [low, high] (no upper bound if ``high`` is None)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be an integer, got {text!r}") from None
        if v < low or (high is not None and v > high):
            span = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"{what} must be an integer {span}, got {text!r}")
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


finite_float = real_arg(what="value")
positive_float = real_arg(0.0, open_low=True, what="value")
nonnegative_float = real_arg(0.0, what="value")
positive_int = int_arg(1, what="value")
#: a touchdown angle from the ground [deg], strictly between 0 and 180
touchdown_angle_deg = real_arg(0.0, 180.0, open_low=True, open_high=True, what="touchdown angle")


def jsonable(o: Any) -> Any:
    """``json.dumps(default=...)`` hook: numpy scalars and arrays, bools, complex -> [re, im]."""
    import numpy as np

    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        if np.iscomplexobj(o):
            return [[float(z.real), float(z.imag)] for z in o.ravel()]
        return o.tolist()
    if isinstance(o, (complex, np.complexfloating)):
        return [float(o.real), float(o.imag)]
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | Path, data: Any, indent: int = 1) -> Path:
    """Write ``data`` as JSON (numpy-aware, see :func:`jsonable`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=indent, default=jsonable))
    return path
