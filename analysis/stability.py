"""Floquet multipliers of a return map, and Jury's stability test for any order.

A fixed point x* of the return map P is a periodic gait; the eigenvalues of the
Jacobian J = dP/dx at x* are its Floquet multipliers, and the gait is
(asymptotically, orbitally) stable when every *nontrivial* multiplier lies strictly
inside the unit circle (docs/models.md, "Strides, sections and the return map").

*Trivial* multipliers belong to directions the map cannot contract. The energy of a
conservative model is one: if E(P(x)) = E(x) then grad E^T J = grad E^T, so grad E
is a left eigenvector of J with eigenvalue 1. J then maps the tangent space of the
level set, ker(grad E^T), into itself; the restriction of J to it carries the
nontrivial multipliers (:func:`restrict_to_invariants`).

Jury's test (notes §2.2.3, after Ogata, *Discrete-Time Control Systems*, §4-3)
decides whether all roots of the characteristic polynomial lie inside the unit
circle without computing them. :func:`characteristic_polynomial` gets the polynomial
from a matrix by the Faddeev-LeVerrier recursion (no eigenvalues involved), so
:func:`jury_stable` is an independent check of ``max|eig| < 1``.

Note on the notes' 2x2 form: for n = 2 the Jury table has no derived rows and the
test is exactly |a2| < a0, P(1) > 0, P(-1) > 0 (notes eqs. 12-14, with a0 = 1,
a1 = -tr J, a2 = det J). The notes' fourth condition (eq. 15) is the n = 3 row
condition misapplied; it is not part of the n = 2 test (z = 0.9 double root is
stable yet violates it), so it is not used here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

#: default distance from +1 [dimensionless] within which a multiplier is called
#: "trivial" when no invariant gradient is given
TRIVIAL_TOL = 1e-6


# --- multipliers --------------------------------------------------------------------
def floquet_multipliers(J: np.ndarray) -> np.ndarray:
    """Eigenvalues of the return-map Jacobian ``J`` (n x n), largest modulus first.

    Returns a complex array of length n (complex even when all are real, so callers
    can rely on the dtype).
    """
    J = _square(J, "J")
    if J.shape[0] == 0:
        return np.zeros(0, dtype=complex)
    lam = np.linalg.eigvals(J).astype(complex)
    order = np.lexsort((-lam.real, -np.abs(lam)))
    return lam[order]


def spectral_radius(J_or_multipliers: np.ndarray) -> float:
    """max |lambda| of a square matrix or of a 1-D array of multipliers (0 if empty)."""
    a = np.asarray(J_or_multipliers)
    lam = floquet_multipliers(a) if a.ndim == 2 else a
    return float(np.max(np.abs(lam))) if lam.size else 0.0


def restrict_to_invariants(J: np.ndarray, gradients: Sequence[np.ndarray] | np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Restrict J to the common tangent space of conserved quantities.

    ``gradients`` are the gradients (w.r.t. the section state) of quantities the map
    conserves, e.g. the energy. Returns ``(Jr, T)``: ``T`` (n x (n-r)) is an
    orthonormal basis of ker(G^T) and ``Jr = T^T J T`` is J on the level set. The
    eigenvalues of Jr are the nontrivial multipliers; the r others equal 1.
    """
    J = _square(J, "J")
    G = np.atleast_2d(np.asarray(gradients, dtype=np.float64))
    if G.size == 0:
        return J.copy(), np.eye(J.shape[0])
    if G.shape[1] != J.shape[0]:
        raise ValueError(f"invariant gradients must have length {J.shape[0]}, got shape {G.shape}")
    if not np.isfinite(G).all() or np.linalg.matrix_rank(G) < G.shape[0]:
        raise ValueError("invariant gradients must be finite and linearly independent")
    # orthonormal basis of the null space of G via a full QR of G^T
    q, _ = np.linalg.qr(G.T, mode="complete")
    T = q[:, G.shape[0]:]
    return T.T @ J @ T, T


@dataclass
class MultiplierReport:
    """Multipliers of a return map with the trivial ones labelled.

    Attributes:
        multipliers: all eigenvalues of J (complex), largest modulus first.
        trivial: boolean mask over ``multipliers``: True for the energy (or other
            invariant) directions.
        nontrivial: the remaining multipliers (complex), largest modulus first.
        max_abs: max |lambda| over the nontrivial ones (0 if none).
        stable: every nontrivial multiplier strictly inside the unit circle.
    """

    multipliers: np.ndarray
    trivial: np.ndarray
    nontrivial: np.ndarray
    max_abs: float
    stable: bool
    labels: list[str] = field(default_factory=list)


def classify_multipliers(J: np.ndarray, invariants: Sequence[np.ndarray] | np.ndarray | None = None,
                         n_trivial: int = 0) -> MultiplierReport:
    """Multipliers of ``J`` with the trivial ones labelled.

    Either give ``invariants`` (gradients of conserved quantities, e.g. grad E): the
    nontrivial multipliers are then the eigenvalues of J on the level set
    (:func:`restrict_to_invariants`), and from the full spectrum the r multipliers
    closest to those of the quotient (i.e. closest to +1 after removing the
    nontrivial ones) are labelled trivial. Or give ``n_trivial``: the ``n_trivial``
    multipliers closest to +1 are labelled trivial.
    """
    J = _square(J, "J")
    lam = floquet_multipliers(J)
    n = lam.size
    mask = np.zeros(n, dtype=bool)
    if invariants is not None and np.asarray(invariants).size:
        Jr, _ = restrict_to_invariants(J, invariants)
        nontrivial = floquet_multipliers(Jr)
        # match the nontrivial spectrum inside the full one; the rest is trivial
        free = list(range(n))
        for mu in nontrivial:
            j = min(free, key=lambda i: abs(lam[i] - mu))
            free.remove(j)
        mask[free] = True
    else:
        if not 0 <= n_trivial <= n:
            raise ValueError(f"n_trivial must be in [0, {n}], got {n_trivial}")
        if n_trivial:
            idx = np.argsort(np.abs(lam - 1.0), kind="stable")[:n_trivial]
            mask[idx] = True
        nontrivial = lam[~mask]
    max_abs = float(np.max(np.abs(nontrivial))) if nontrivial.size else 0.0
    labels = ["trivial" if m else ("stable" if abs(v) < 1.0 else "unstable")
              for v, m in zip(lam, mask)]
    return MultiplierReport(lam, mask, np.asarray(nontrivial, dtype=complex), max_abs,
                            bool(max_abs < 1.0), labels)


# --- Jury's test ----------------------------------------------------------------------
def characteristic_polynomial(J: np.ndarray) -> np.ndarray:
    """Coefficients [a0=1, a1, ..., an] of det(zI - J), highest power first.

    Faddeev-LeVerrier recursion: M_1 = I, c_{k} = -tr(J M_k)/k, M_{k+1} = J M_k + c_k I.
    Uses no eigenvalues (so Jury's test on it is independent of ``eigvals``).
    """
    J = _square(J, "J")
    n = J.shape[0]
    coeffs = np.empty(n + 1)
    coeffs[0] = 1.0
    M = np.eye(n)
    for k in range(1, n + 1):
        JM = J @ M
        c = -np.trace(JM) / k
        coeffs[k] = c
        M = JM + c * np.eye(n)
    return coeffs


@dataclass(frozen=True)
class JuryCondition:
    """One Jury condition ``lhs > rhs``; ``margin = lhs - rhs`` (> 0 when it holds)."""

    name: str
    lhs: float
    rhs: float

    @property
    def holds(self) -> bool:
        return bool(self.lhs > self.rhs)

    @property
    def margin(self) -> float:
        return float(self.lhs - self.rhs)


def _as_coefficients(coeffs_or_matrix: np.ndarray | Iterable[float]) -> np.ndarray:
    a = np.asarray(coeffs_or_matrix, dtype=np.float64)
    if a.ndim == 2:
        a = characteristic_polynomial(a)
    elif a.ndim != 1 or a.size == 0:
        raise ValueError(
            f"expected polynomial coefficients (1-D, highest power first) or a square "
            f"matrix, got shape {a.shape}"
        )
    if not np.isfinite(a).all():
        raise ValueError(f"coefficients must be finite, got {a.tolist()}")
    if a[0] == 0.0:
        raise ValueError("leading coefficient a0 must be nonzero")
    if a[0] < 0.0:
        a = -a  # Jury's test assumes a0 > 0; -P(z) has the same roots
    return a


def jury_conditions(coeffs_or_matrix: np.ndarray | Iterable[float]) -> list[JuryCondition]:
    """Jury's stability conditions for P(z) = a0 z^n + a1 z^(n-1) + ... + an.

    Accepts the coefficients (highest power first) or a square matrix (its
    characteristic polynomial is used). With a0 > 0 (the sign is normalised), all
    roots lie strictly inside the unit circle iff every returned condition holds:

    1. |an| < a0;
    2. P(1) > 0;
    3. (-1)^n P(-1) > 0;
    4. for each derived row of the Jury table, from b (length n) down to q
       (length 3): |first| > |last|, i.e. |b_(n-1)| > |b_0|, |c_(n-2)| > |c_0|, ...

    Table rows (Ogata's layout): row 1 lists an ... a0, and each derived row is
    b_k = det[[an, a_(n-1-k)], [a0, a_(k+1)]], and likewise for c from b. For n = 2
    there are no derived rows (notes eqs. 12-14).
    """
    a = _as_coefficients(coeffs_or_matrix)
    n = a.size - 1
    if n == 0:
        return []
    p1 = float(np.polyval(a, 1.0))
    pm1 = float(np.polyval(a, -1.0))
    conds = [
        JuryCondition("|a_n| < a_0", float(a[0]), float(abs(a[-1]))),
        JuryCondition("P(1) > 0", p1, 0.0),
        JuryCondition("(-1)^n P(-1) > 0", float((-1) ** n * pm1), 0.0),
    ]
    row = a[::-1].copy()  # Ogata's row 1: an, a_(n-1), ..., a0
    level = 0
    letters = "bcdefghijklmnopq"
    while row.size > 3:
        m = row.size - 1
        new = np.array([row[0] * row[i] - row[m] * row[m - i] for i in range(m)])
        # listing of the new row: [x_(m-1), ..., x_0]; condition |x_(m-1)| > |x_0|
        letter = letters[level] if level < len(letters) else f"r{level}"
        conds.append(JuryCondition(f"|{letter}_{m - 1}| > |{letter}_0|",
                                   float(abs(new[0])), float(abs(new[-1]))))
        row = new
        level += 1
    return conds


def jury_stable(coeffs_or_matrix: np.ndarray | Iterable[float]) -> bool:
    """True iff every root of the polynomial (or eigenvalue of the matrix) has |z| < 1.

    Decided by :func:`jury_conditions`, without computing any root.
    """
    return all(c.holds for c in jury_conditions(coeffs_or_matrix))


# --- helpers ---------------------------------------------------------------------------
def _square(J: np.ndarray, what: str) -> np.ndarray:
    A = np.asarray(J, dtype=np.float64)
    if A.ndim == 0:
        A = A.reshape(1, 1)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{what} must be a square matrix, got shape {A.shape}")
    return A
