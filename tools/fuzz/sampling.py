"""Random draws for the fuzzer: log-uniform ranges, mixtures, grazing values, edges.

Every draw is vectorised over the rows of one block and takes the block's
``numpy.random.Generator``, so a run is reproducible from its seed alone. Scales are
given in natural units (lengths in l0, speeds in sqrt(g l0), rates in sqrt(g/l0)); the
case table (``cases.py``) multiplies them in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

Draw = Callable[[np.random.Generator, int], np.ndarray]

TINY = 5e-324  #: the smallest positive float (a subnormal) [-]
PI_BELOW = math.nextafter(math.pi, 0.0)  #: the largest float below math.pi [rad]


def logu(rng: np.random.Generator, lo: float, hi: float, n: int | None = None):
    """Log-uniform draws in [lo, hi] (lo, hi > 0)."""
    return np.exp(rng.uniform(math.log(lo), math.log(hi), n))


def signed(rng: np.random.Generator, values: np.ndarray) -> np.ndarray:
    """``values`` with a random sign on each entry."""
    return np.where(rng.random(values.shape) < 0.5, -values, values)


def mixture(rng: np.random.Generator, n: int, parts: Sequence[tuple[float, Draw]]) -> np.ndarray:
    """n draws; each row comes from one of the weighted ``parts`` (weight, draw(rng, k))."""
    weights = np.array([w for w, _ in parts], float)
    which = rng.choice(len(parts), size=n, p=weights / weights.sum())
    out = np.empty(n)
    for i, (_, draw) in enumerate(parts):
        rows = np.flatnonzero(which == i)
        if rows.size:
            out[rows] = draw(rng, rows.size)
    return out


def const(value: float) -> Draw:
    """A draw that always returns ``value``."""
    return lambda rng, k: np.full(k, float(value))


def choice(values: Sequence[float]) -> Draw:
    """A draw picking uniformly from ``values``."""
    arr = np.asarray(values, float)
    return lambda rng, k: rng.choice(arr, size=k)


def uniform(lo: float, hi: float) -> Draw:
    return lambda rng, k: rng.uniform(lo, hi, k)


def log_range(lo: float, hi: float, sign: bool = False) -> Draw:
    """Log-uniform magnitudes in [lo, hi], optionally with a random sign."""
    if sign:
        return lambda rng, k: signed(rng, logu(rng, lo, hi, k))
    return lambda rng, k: logu(rng, lo, hi, k)


def touchdown_angles() -> Draw:
    """Touchdown angles beta in (0, pi) [rad]: running-like, anywhere, and the edges.

    Grazing legs (beta -> 0 or pi, the leg along the ground) and the two extreme floats
    inside the open interval are included on purpose.
    """
    return lambda rng, k: mixture(rng, k, [
        (0.45, uniform(0.6, 1.5)),
        (0.20, lambda r, m: r.uniform(0.0, math.pi, m).clip(TINY, PI_BELOW)),
        (0.08, log_range(1e-12, 0.3)),
        (0.08, lambda r, m: math.pi - logu(r, 1e-12, 0.3, m)),
        (0.08, lambda r, m: math.pi / 2 + signed(r, logu(r, 1e-15, 1e-3, m))),
        (0.03, const(math.pi / 2)),
        (0.04, choice([TINY, PI_BELOW, 1e-300, math.pi - 1e-15])),
        (0.04, uniform(1.5, 2.6)),  # foot behind the hip
    ])


def clearance(scale: float) -> Draw:
    """Heights above an event threshold [scale units]: ordinary, grazing from above and
    below, exactly on it, high, and absurd (both signs)."""
    return lambda rng, k: scale * mixture(rng, k, [
        (0.50, log_range(1e-3, 3.0)),
        (0.10, log_range(1e-15, 1e-4)),
        (0.05, const(0.0)),
        (0.12, lambda r, m: -logu(r, 1e-15, 1.0, m)),
        (0.13, log_range(3.0, 100.0)),
        (0.05, log_range(1e3, 1e200)),
        (0.05, lambda r, m: -logu(r, 1e3, 1e200, m)),
    ])


def forward_speed(typical: float, fast: float) -> Draw:
    """Forward speeds: ordinary (``typical`` scale), up to 10 ``fast`` (10 omega l0),
    non-positive, subnormal-small and absurdly large."""
    return lambda rng, k: mixture(rng, k, [
        (0.30, lambda r, m: typical * logu(r, 0.3, 10.0, m)),
        (0.40, lambda r, m: fast * logu(r, 1e-3, 10.0, m)),
        (0.04, const(0.0)),
        (0.06, lambda r, m: -typical * logu(r, 1e-15, 10.0, m)),
        (0.05, lambda r, m: typical * logu(r, 1e-300, 1e-6, m)),
        (0.05, lambda r, m: typical * logu(r, 1e3, 1e200, m)),
        (0.10, lambda r, m: typical * logu(r, 1e-6, 0.3, m)),
    ])


def spin_rate(unit: float) -> Draw:
    """Pendulum / body rates [unit = sqrt(g/l0)]: zero, slow, a few hundred, absurd."""
    return lambda rng, k: unit * mixture(rng, k, [
        (0.10, const(0.0)),
        (0.25, lambda r, m: signed(r, r.uniform(0.0, 3.0, m))),
        (0.35, log_range(1e-3, 300.0, sign=True)),
        (0.20, log_range(100.0, 400.0, sign=True)),
        (0.05, log_range(1e-300, 1e-8, sign=True)),
        (0.05, log_range(1e3, 1e200, sign=True)),
    ])


def pendulum_angle() -> Draw:
    """Pendulum angles [rad]: anywhere on the circle, 0, the wrap edges, far outside."""
    return lambda rng, k: mixture(rng, k, [
        (0.70, uniform(-math.pi, math.pi)),
        (0.08, const(0.0)),
        (0.08, choice([-math.pi, PI_BELOW, math.pi, -PI_BELOW, math.pi / 2, -math.pi / 2])),
        (0.09, log_range(3.5, 1e6, sign=True)),
        (0.05, log_range(1e-300, 1e-9, sign=True)),
    ])


def velocity_angle() -> Draw:
    """Angles of a touchdown velocity below the horizontal, delta [rad]: descending,
    grazing, level, rising, near vertical, anywhere and absurd."""
    return lambda rng, k: mixture(rng, k, [
        (0.50, uniform(0.0, 1.2)),
        (0.10, log_range(1e-15, 1e-3)),
        (0.04, const(0.0)),
        (0.10, lambda r, m: -logu(r, 1e-15, 1.0, m)),
        (0.10, lambda r, m: math.pi / 2 + signed(r, logu(r, 1e-15, 1e-2, m))),
        (0.11, uniform(-math.pi, math.pi)),
        (0.05, log_range(1e3, 1e300, sign=True)),
    ])


def generic_value(unit: float) -> Draw:
    """A real coordinate with no special threshold [unit]: ordinary, zero, tiny, large,
    absurd (both signs)."""
    return lambda rng, k: unit * mixture(rng, k, [
        (0.55, uniform(-1.0, 1.0)),
        (0.10, const(0.0)),
        (0.10, log_range(1e-300, 1e-6, sign=True)),
        (0.15, log_range(1.0, 1e3, sign=True)),
        (0.10, log_range(1e3, 1e300, sign=True)),
    ])


def ground_steps(scale: float, p_flat: float = 0.7) -> Draw:
    """Next-ground heights [scale units]: mostly flat, else a step up or down."""
    return lambda rng, k: scale * mixture(rng, k, [
        (p_flat, const(0.0)),
        (1.0 - p_flat, log_range(1e-6, 1.0, sign=True)),
    ])


@dataclass(frozen=True)
class Units:
    """Natural units of a block: length l0 [m], speed sqrt(g l0) [m/s], rate sqrt(g/l0)
    [1/s] and time sqrt(l0/g) [s]."""

    l0: float
    g: float

    @property
    def speed(self) -> float:
        return math.sqrt(self.g * self.l0)

    @property
    def rate(self) -> float:
        return math.sqrt(self.g / self.l0)

    @property
    def time(self) -> float:
        return math.sqrt(self.l0 / self.g)


def random_units(rng: np.random.Generator) -> Units:
    """l0 log-uniform in [0.1, 10] m, g log-uniform in [0.5, 50] m/s^2."""
    return Units(l0=float(logu(rng, 0.1, 10.0)), g=float(logu(rng, 0.5, 50.0)))
