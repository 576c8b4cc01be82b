"""The policy interface shared by analytic baselines and trained PPO models.

A policy is a callable ``obs -> action`` (raw SI units, float64 arrays) that also has
``predict(obs, deterministic=True) -> (action, None)`` like a Stable-Baselines3 model,
so the two are interchangeable in evaluation and analysis. A policy that knows its
own derivative provides ``jacobian(obs) -> dπ/dx`` (shape: n_action × n_state);
analysis uses it for the closed-loop return map instead of finite differences.

``action_batch(states)`` gives the actions of a batch (N × n_state → N × n_action) for the
batched evaluation, row i equal to ``policy(states[i])`` bit for bit: by default a loop
over ``action``; :class:`LinearPolicy` (and the open-loop baselines) compute it in one
vectorized expression that keeps that equality (the gain product is summed over the
state coordinates in index order with elementwise operations, never a BLAS product,
whose rounding depends on the batch's shape).
"""
from __future__ import annotations

from typing import Any

import numpy as np


def as_batch(states: Any) -> np.ndarray:
    """``states`` as a float64 (N, n) array; ValueError if it is not two-dimensional."""
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"a batch of states must have shape (N, n_state), got {arr.shape}")
    return arr


class Policy:
    """Base class: subclasses implement ``action(state)`` on float64 section states."""

    #: a short name for reports
    name: str = "policy"

    def action(self, state: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, obs: Any) -> np.ndarray:
        return np.atleast_1d(np.asarray(self.action(np.asarray(obs, dtype=np.float64)),
                                        dtype=np.float64))

    def action_batch(self, states: Any) -> np.ndarray:
        """Actions (N, n_action) float64 of the states (N, n_state); row i equals
        ``self(states[i])`` exactly. Default: a loop; subclasses may vectorize."""
        return np.stack([self(x) for x in as_batch(states)])

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style prediction. Accepts one observation or a batch (n_envs × n_state)."""
        arr = np.asarray(obs, dtype=np.float64)
        if arr.ndim == 2:
            return self.action_batch(arr).astype(np.float32), None
        return self(arr).astype(np.float32), None

    def reset(self) -> None:
        """Clear any internal state between episodes (stateless by default)."""


class FunctionPolicy(Policy):
    """Wrap a plain callable ``state -> action`` (and optionally its Jacobian)."""

    def __init__(self, fn, jacobian=None, name: str = "function") -> None:
        self._fn = fn
        self._jac = jacobian
        self.name = name
        if jacobian is not None:
            self.jacobian = lambda x: np.atleast_2d(np.asarray(jacobian(x), dtype=np.float64))

    def action(self, state: np.ndarray) -> np.ndarray:
        return self._fn(state)


class LinearPolicy(Policy):
    """u = u* + K (x − x*), clipped to [low, high] if bounds are given.

    Its exact Jacobian is K, with zero rows for the action components a bound clips.
    """

    def __init__(self, x_star: Any, u_star: Any, K: Any, low: Any = None, high: Any = None,
                 name: str = "linear") -> None:
        self.x_star = np.atleast_1d(np.asarray(x_star, dtype=np.float64))
        self.u_star = np.atleast_1d(np.asarray(u_star, dtype=np.float64))
        self.K = np.atleast_2d(np.asarray(K, dtype=np.float64))
        if self.K.shape != (self.u_star.size, self.x_star.size):
            raise ValueError(
                f"K must have shape ({self.u_star.size}, {self.x_star.size}), got {self.K.shape}"
            )
        self.low = None if low is None else np.asarray(low, dtype=np.float64)
        self.high = None if high is None else np.asarray(high, dtype=np.float64)
        self.name = name

    def _affine(self, states: np.ndarray) -> np.ndarray:
        """u* + K (x − x*) for x of shape (n,) or (N, n): K's columns times the state
        deviations, summed in index order elementwise, so a row's value does not depend
        on the batch (module docstring)."""
        dx = states - self.x_star
        acc = dx[..., 0:1] * self.K[:, 0]
        for j in range(1, self.x_star.size):
            acc = acc + dx[..., j:j + 1] * self.K[:, j]
        return self.u_star + acc

    def action(self, state: np.ndarray) -> np.ndarray:
        u = self._affine(np.asarray(state, dtype=np.float64))
        if self.low is not None or self.high is not None:
            u = np.clip(u, self.low, self.high)
        return u

    def action_batch(self, states: Any) -> np.ndarray:
        """u* + K (x − x*) for every row at once (clipped); a subclass with its own
        ``action`` rule gets the base class's loop over it instead."""
        if type(self).action is not LinearPolicy.action:
            return super().action_batch(states)
        u = self._affine(as_batch(states))
        if self.low is not None or self.high is not None:
            u = np.clip(u, self.low, self.high)
        return u

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        """dπ/dx: K, or zero rows where the action box clips."""
        K = self.K.copy()
        if self.low is not None or self.high is not None:
            raw = self._affine(np.asarray(state, dtype=np.float64))
            lo = -np.inf if self.low is None else self.low
            hi = np.inf if self.high is None else self.high
            K[(raw < lo) | (raw > hi)] = 0.0
        return K
