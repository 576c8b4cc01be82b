"""Linearization of a return map P(x, u): Jacobians by central differences or exactly.

* :func:`return_map_jacobian` gives dP/dx at (x, u); under a policy u = pi(x) it gives
  the closed-loop Jacobian dP/dx + dP/du . dpi/dx
  (docs/models.md, "Strides, sections and the return map"). ``method="fd"`` uses central differences; ``method="exact"`` uses the
  model's own exact linearization, the :class:`~slip_envs.models.base.HasExactLinearization`
  ability (for SLIP: variational equations through stance with the event-time
  corrections, :mod:`slip_envs.models._slip_variational`); ``"auto"`` picks the exact
  one when the model has it.
* :func:`action_jacobian` gives dP/du.
* :func:`estimate_linear_map` fits the linear map from a sequence of section states
  by least squares (notes §6.1).

Finite-difference step. The stride map is computed by an integrator with a relative
accuracy near 1e-12 and round-off near 1e-15; the central-difference error is
h^2 |P'''| / 6 + eps / h, minimised near h ~ eps^(1/3). We use
h_i = ``FD_REL_STEP`` * max(|x_i|, ``FD_MIN_SCALE``): about 1e-5 of the coordinate's
magnitude, which keeps both errors below ~1e-9 for smooth maps. If one side of the
difference fails (a failed stride), a one-sided difference is used instead; if both
fail the column is NaN.

Batches. For a model with ``stride_batch`` the 1 + 2n (+ 2m) strides of a
finite-difference Jacobian are one batch call, with the same numbers as stride by stride.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from slip_envs.models.base import HasExactLinearization

#: relative central-difference step [dimensionless] (see module docstring)
FD_REL_STEP = 1e-5
#: coordinate magnitude below which the FD step stops shrinking [same unit as the coordinate]
FD_MIN_SCALE = 1.0


_EXACT_CACHE: dict[type, bool] = {}


def has_exact_linearization(model: Any) -> bool:
    """True if ``method="exact"`` is available: the model has the
    :class:`~slip_envs.models.base.HasExactLinearization` ability (remembered per model
    class: a runtime protocol check costs about as much as a stride)."""
    hit = _EXACT_CACHE.get(type(model))
    if hit is None:
        hit = _EXACT_CACHE[type(model)] = isinstance(model, HasExactLinearization)
    return hit


def _exact(model: Any, x: np.ndarray, u: np.ndarray, ground: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``model.linearize``, with NaN Jacobians where it cannot differentiate (a failed
    stride, or e.g. a grazing touchdown): the FD Jacobians are NaN there too. Bad input
    still raises (from the stride)."""
    try:
        return model.linearize(x, u, ground)
    except ValueError:
        P = stride_map(model, x, u, ground)  # raises ValueError on bad input
        n, m = len(model.state_names), len(model.action_names)
        return P, np.full((n, n), np.nan), np.full((n, m), np.nan)


# --- the map and its finite differences ---------------------------------------------
def stride_map(model: Any, state: np.ndarray, action: np.ndarray, ground: float = 0.0
               ) -> np.ndarray:
    """P(x, u): the next section state, NaN-filled if the stride fails."""
    s = model.stride(np.asarray(state, dtype=np.float64), np.asarray(action, dtype=np.float64),
                     ground=ground)
    if s.failure is not None:
        return np.full(len(model.state_names), np.nan)
    return np.asarray(s.state, dtype=np.float64)


def fd_steps(x: np.ndarray, step: float | Sequence[float] | None = None) -> np.ndarray:
    """Per-coordinate central-difference steps: ``step`` (absolute) or the default rule."""
    x = np.asarray(x, dtype=np.float64)
    if step is None:
        return FD_REL_STEP * np.maximum(np.abs(x), FD_MIN_SCALE)
    h = np.broadcast_to(np.asarray(step, dtype=np.float64), x.shape).copy()
    if not np.isfinite(h).all() or (h <= 0).any():
        raise ValueError(f"step must be finite and > 0, got {np.asarray(step).tolist()}")
    return h


def fd_jacobian(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                step: float | Sequence[float] | None = None,
                f0: np.ndarray | None = None) -> np.ndarray:
    """Central-difference Jacobian of a vector function ``fn`` at ``x``.

    Falls back to a one-sided difference where one side is non-finite (e.g. a failed
    stride); needs ``f0 = fn(x)`` for that (computed if not given).
    """
    x = np.asarray(x, dtype=np.float64)
    h = fd_steps(x, step)
    plus, minus = _perturbed(x, h)
    fps = [np.asarray(fn(z), dtype=np.float64) for z in plus]
    fms = [np.asarray(fn(z), dtype=np.float64) for z in minus]
    need_f0 = any(not (np.isfinite(fp).all() and np.isfinite(fm).all())
                  for fp, fm in zip(fps, fms))
    if need_f0 and f0 is None:
        f0 = np.asarray(fn(x), dtype=np.float64)
    return _fd_columns(fps, fms, f0, h)


def _perturbed(x: np.ndarray, h: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The points x + h_i e_i and x - h_i e_i of the central differences."""
    plus, minus = [], []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i]
        plus.append(x + e)
        minus.append(x - e)
    return plus, minus


def _fd_columns(fps: Sequence[np.ndarray], fms: Sequence[np.ndarray], f0: np.ndarray | None,
                h: np.ndarray) -> np.ndarray:
    """The Jacobian's columns from the values at x +- h_i e_i: central differences, or
    one-sided (with ``f0``) where one side is not finite, NaN where neither is."""
    cols = []
    for i, (fp, fm) in enumerate(zip(fps, fms)):
        ok_p, ok_m = np.isfinite(fp).all(), np.isfinite(fm).all()
        if ok_p and ok_m:
            cols.append((fp - fm) / (2.0 * h[i]))
        elif ok_p:
            cols.append((fp - f0) / h[i])
        elif ok_m:
            cols.append((f0 - fm) / h[i])
        else:
            cols.append(np.full(np.size(f0), np.nan))
    return np.column_stack(cols) if cols else np.zeros((0, 0))


def _fd_by_batch(model: Any, x: np.ndarray, u: np.ndarray, ground: float,
                 step: float | Sequence[float] | None, need_state: bool, need_action: bool,
                 action_step: float | Sequence[float] | None = None
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None:
    """(P, dP/dx, dP/du) by central differences with all 1 + 2n (+ 2m) strides in one
    ``stride_batch`` call: the same numbers as stride by stride (each row of a batch is
    bit-identical to ``stride``). None if the model has no batch, or the batch rejects
    the input (the stride-by-stride path then raises its own error)."""
    from slip_envs.analysis.engines import batch_strides, has_batch

    if not has_batch(model):
        return None
    n = x.size
    hx = fd_steps(x, step) if need_state else np.zeros(0)
    hu = fd_steps(u, action_step) if need_action else np.zeros(0)
    xp, xm = _perturbed(x, hx) if need_state else ([], [])
    up, um = _perturbed(u, hu) if need_action else ([], [])
    states = [x] + xp + xm + [x] * (2 * len(up))
    actions = [u] * (1 + 2 * len(xp)) + up + um
    try:
        b = batch_strides(model, np.array(states), np.array(actions),
                          np.full(len(states), ground) if ground != 0.0 else None)
    except ValueError:
        return None
    out = np.where(b.ok[:, None], b.state, np.nan)
    if out.shape[1] != len(model.state_names):  # pragma: no cover - a model's own error
        return None
    P = out[0]
    k = 1
    Jx = Ju = None
    if need_state:
        Jx = _fd_columns(list(out[k:k + n]), list(out[k + n:k + 2 * n]), P, hx)
        k += 2 * n
    if need_action:
        m = u.size
        Ju = _fd_columns(list(out[k:k + m]), list(out[k + m:k + 2 * m]), P, hu)
    return P, Jx, Ju


# --- policies ----------------------------------------------------------------------------
def policy_action(policy: Any, state: np.ndarray) -> np.ndarray:
    """u = pi(x) as a float64 vector (policy: any callable obs -> action)."""
    return np.atleast_1d(np.asarray(policy(np.asarray(state, dtype=np.float64)),
                                    dtype=np.float64)).reshape(-1)


def policy_jacobian(policy: Any, state: np.ndarray, step: float | Sequence[float] | None = None
                    ) -> np.ndarray:
    """dpi/dx (n_action x n_state): ``policy.jacobian(x)`` if it has one, else central differences."""
    x = np.asarray(state, dtype=np.float64)
    jac = getattr(policy, "jacobian", None)
    if callable(jac):
        K = np.atleast_2d(np.asarray(jac(x), dtype=np.float64))
    else:
        K = fd_jacobian(lambda z: policy_action(policy, z), x, step)
    if K.shape[1] != x.size:
        raise ValueError(f"policy Jacobian must have {x.size} columns, got shape {K.shape}")
    return K


# --- public Jacobians ----------------------------------------------------------------------
def _check_method(method: str) -> None:
    if method not in ("auto", "fd", "exact"):
        raise ValueError(f"method must be 'auto', 'fd' or 'exact', got {method!r}")


def _use_exact(model: Any, method: str) -> bool:
    """Whether ``method`` ("auto", "exact", "fd") means the model's exact linearization."""
    _check_method(method)
    exact = method in ("auto", "exact") and has_exact_linearization(model)
    if method == "exact" and not exact:
        raise ValueError(f"no exact linearization for {type(model).__name__} (it has no "
                         "linearize(state, action, ground) ability); use method='fd'")
    return exact


def linearize(model: Any, state: Any, action: Any, *, ground: float = 0.0,
              step: float | Sequence[float] | None = None, method: str = "auto",
              need_action: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(P(x, u), dP/dx, dP/du) at (x, u). dP/du is None if not ``need_action`` (FD only).

    ``method``: "fd", "exact" (raises ValueError if the model has none) or "auto".
    """
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    u = np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)
    if _use_exact(model, method):
        return _exact(model, x, u, ground)
    batched = _fd_by_batch(model, x, u, ground, step, True, need_action)
    if batched is not None:
        return batched
    P = stride_map(model, x, u, ground)
    Jx = fd_jacobian(lambda z: stride_map(model, z, u, ground), x, step, f0=P)
    Ju = None
    if need_action:
        Ju = fd_jacobian(lambda v: stride_map(model, x, v, ground), u, None, f0=P)
    return P, Jx, Ju


def return_map_jacobian(model: Any, state: Any, action: Any = None, policy: Any = None,
                        step: float | Sequence[float] | None = None, method: str = "auto",
                        *, ground: float = 0.0) -> np.ndarray:
    """Jacobian of the return map at a section state (n_state x n_state).

    Args:
        model: any model with ``stride(state, action, ground=...)``.
        state: section state x (SI units, ``model.state_names``).
        action: the held action u (``model.action_names``); ignored if ``policy`` is given.
        policy: optional callable obs -> action; then u = pi(x) and the result is the
            closed-loop Jacobian dP/dx + dP/du . dpi/dx (dpi/dx from
            ``policy.jacobian(x)`` if present, else central differences).
        step: absolute central-difference step(s) on x; default: ~1e-5 relative
            (module docstring).
        method: "fd", "exact" or "auto" (exact when the model has it, e.g. SLIP).
        ground: height of the next stance's ground relative to the last one [m].

    Returns NaN entries where the stride fails on both sides of a difference.
    """
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    if policy is not None:
        u = policy_action(policy, x)
    else:
        if action is None:
            raise ValueError("give an action or a policy")
        u = np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)
    _, Jx, Ju = linearize(model, x, u, ground=ground, step=step, method=method,
                          need_action=policy is not None)
    if policy is None:
        return Jx
    return Jx + Ju @ policy_jacobian(policy, x, step)


def action_jacobian(model: Any, state: Any, action: Any, step: float | Sequence[float] | None = None,
                    method: str = "auto", *, ground: float = 0.0) -> np.ndarray:
    """dP/du at (x, u) (n_state x n_action), by central differences or exactly."""
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    u = np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)
    if _use_exact(model, method):
        return _exact(model, x, u, ground)[2]
    batched = _fd_by_batch(model, x, u, ground, None, False, True, action_step=step)
    if batched is not None:
        return batched[2]
    P = stride_map(model, x, u, ground)
    return fd_jacobian(lambda v: stride_map(model, x, v, ground), u, step, f0=P)


# --- least-squares map from data (notes §6.1) ----------------------------------------------
@dataclass
class LinearMapEstimate:
    """x_{n+1} - x* ~ A (x_n - x*), fitted by least squares.

    Attributes:
        A: the estimated Jacobian (n x n).
        fixed_point: x* (given, or from the affine fit x_{n+1} = A x_n + c).
        offset: c of the affine fit (zero when the fixed point was given).
        residual: RMS of the fit residual [state units].
        n_pairs: number of (x_n, x_{n+1}) pairs used.
        rank: rank of the regression matrix (< n or n+1 means the data are not rich enough).
    """

    A: np.ndarray
    fixed_point: np.ndarray
    offset: np.ndarray
    residual: float
    n_pairs: int
    rank: int


def estimate_linear_map(states: Any, next_states: Any = None, fixed_point: Any = None
                        ) -> LinearMapEstimate:
    """Least-squares linear return map from section states (notes §6.1).

    Args:
        states: a sequence x_1, ..., x_N of section states (N x n) — consecutive pairs
            (x_k, x_(k+1)) are used — or a list of such sequences (pairs taken within
            each), or, with ``next_states``, the "before" states of explicit pairs.
        next_states: optional "after" states, same shape as ``states``.
        fixed_point: optional x*. If given, A is fitted on deviations from it (the
            notes' warning: only x* may be subtracted). Otherwise the affine model
            x_(n+1) = A x_n + c is fitted and x* = (I - A)^(-1) c.

    Raises ValueError if there are too few pairs for the unknowns.
    """
    X0, X1 = _pairs(states, next_states)
    n = X0.shape[1]
    if fixed_point is not None:
        xs = np.asarray(fixed_point, dtype=np.float64).reshape(-1)
        if xs.shape != (n,):
            raise ValueError(f"fixed_point must have length {n}, got {xs.shape}")
        R = X0 - xs
        need = n
    else:
        R = np.column_stack([X0, np.ones(len(X0))])
        need = n + 1
    if len(X0) < need:
        raise ValueError(f"need at least {need} state pairs to fit the map, got {len(X0)}")
    target = X1 - xs if fixed_point is not None else X1
    coef, _, rank, _ = np.linalg.lstsq(R, target, rcond=None)
    fit = R @ coef
    residual = float(np.sqrt(np.mean((target - fit) ** 2)))
    if fixed_point is not None:
        A = coef.T
        c = np.zeros(n)
    else:
        A = coef[:n].T
        c = coef[n]
        try:
            xs = np.linalg.solve(np.eye(n) - A, c)
        except np.linalg.LinAlgError:
            xs = np.full(n, np.nan)
    return LinearMapEstimate(A, xs, c, residual, len(X0), int(rank))


def _pairs(states: Any, next_states: Any) -> tuple[np.ndarray, np.ndarray]:
    if next_states is not None:
        X0 = np.atleast_2d(np.asarray(states, dtype=np.float64))
        X1 = np.atleast_2d(np.asarray(next_states, dtype=np.float64))
        if X0.shape != X1.shape:
            raise ValueError(f"states and next_states must match, got {X0.shape} and {X1.shape}")
    else:
        seqs = states
        arr = None
        try:
            arr = np.asarray(states, dtype=np.float64)
        except ValueError:
            arr = None  # ragged: a list of sequences
        if arr is not None and arr.ndim == 2:
            seqs = [arr]
        elif arr is not None and arr.ndim == 1:
            seqs = [arr.reshape(-1, 1)]
        elif arr is not None and arr.ndim == 3:
            seqs = list(arr)
        x0s, x1s = [], []
        for seq in seqs:
            s = np.asarray(seq, dtype=np.float64)
            if s.ndim == 1:
                s = s.reshape(-1, 1)
            x0s.append(s[:-1])
            x1s.append(s[1:])
        X0, X1 = np.concatenate(x0s), np.concatenate(x1s)
    keep = np.isfinite(X0).all(axis=1) & np.isfinite(X1).all(axis=1)
    return X0[keep], X1[keep]
