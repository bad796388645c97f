"""Triangular solves without underflow with a sparse LU of an M-matrix (numba-compiled).

For an M-matrix factorised without pivoting, ``L`` (unit lower) and ``U`` have non-positive
off-diagonal entries and a positive diagonal, so forward and back substitution only ever
*add* positive terms:

    z_i = c_i + sum_{j<i} |L_ij| z_j,        y_i = (z_i + sum_{j>i} |U_ij| y_j) / U_ii.

No cancellation can occur, so every entry keeps its relative accuracy however small it gets,
provided its exponent does not underflow. Each value is therefore carried as a float64
mantissa in ``[0.5, 1)`` and an int64 power of two (``x = m * 2 ** e``): a row's sum is
accumulated at the largest exponent among its terms (smaller terms scaled by a table of
powers of two), then normalised once. That gives ``log x`` of ``A x = b`` for ``b >= 0`` in
one pass over the factors, from the one factorisation of the map (``envs.harmonic``), even
where ``x`` is 1e-1000 or smaller, with no ``exp`` or ``log`` per factor entry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import sparse
from scipy.sparse.linalg import SuperLU

_ZERO = -(2**40)
"""The exponent of an exact 0 (its mantissa is 0): below every exponent a solve produces."""

_POW2 = np.ldexp(1.0, -np.arange(1100))
"""``2 ** -d``: the scale of a term ``d`` binary orders below the row's largest (past the
table a term is far below the sum's last bit and is dropped)."""


def _scaled_substitute_rows(
    indptr: np.ndarray,
    indices: np.ndarray,
    coef: np.ndarray,
    mant: np.ndarray,
    expo: np.ndarray,
    order: np.ndarray,
    diag: np.ndarray,
    pow2: np.ndarray,
) -> None:
    """In place, rows taken in ``order``: ``x_i = (x_i + sum_k coef[k] x[indices[k]]) / diag[i]``
    with ``x = mant * 2 ** expo`` (``mant`` normalised to ``[0.5, 1)``, 0 for an exact 0)."""
    span = pow2.size
    for i in order:
        top = expo[i]
        total = mant[i]
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            m = mant[j]
            if m == 0.0:
                continue
            e = expo[j]
            v = coef[k] * m
            if e > top:  # a new largest exponent: rescale what is summed so far
                d = e - top
                total = (total * pow2[d] if d < span else 0.0) + v
                top = e
            else:
                d = top - e
                if d < span:
                    total += v * pow2[d]
        if total > 0.0:
            frac, shift = math.frexp(total / diag[i])
            mant[i] = frac
            expo[i] = top + shift
        else:
            mant[i] = 0.0
            expo[i] = _ZERO


#: Compiled once per machine (``cache=True``): a Python loop over every factor entry.
_scaled_substitute: Callable[..., None] = njit(cache=True)(_scaled_substitute_rows)


def _off_diagonal_rows(factor: sparse.spmatrix) -> tuple[np.ndarray, ...]:
    """CSR of the off-diagonal, non-zero entries of a triangular ``factor`` as ``|entry|``
    (entries must be <= 0); int32 indices halve the memory traffic."""
    rows = sparse.csr_matrix(factor)
    n = rows.shape[0]
    row_of = np.repeat(np.arange(n, dtype=np.int32), np.diff(rows.indptr))
    keep = (rows.indices != row_of) & (rows.data != 0)
    data = rows.data[keep]
    if data.size and data.max() > 0:
        raise ValueError("the factor has a positive off-diagonal entry: not an M-matrix LU")
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(row_of[keep], minlength=n), out=indptr[1:])
    return indptr, rows.indices[keep].astype(np.int32), -data


@dataclass(frozen=True)
class LogTriangularSolver:
    """``log x`` for ``A x = b``, ``b >= 0``, from ``A``'s SuperLU factors (``Pr A Pc = L U``)."""

    perm_r: np.ndarray
    perm_c: np.ndarray
    lower: tuple[np.ndarray, ...]
    upper: tuple[np.ndarray, ...]
    u_diag: np.ndarray

    @classmethod
    def from_lu(cls, lu: SuperLU) -> LogTriangularSolver:
        """Prepare the factors of a diagonally pivoted LU of an M-matrix (and compile the
        substitution, so that its one-time cost is counted here, not in the first solve)."""
        diag = lu.U.diagonal()
        if not np.all(diag > 0) or not np.allclose(lu.L.diagonal(), 1.0):
            raise ValueError("need a unit lower L and a positive diagonal of U")
        one = np.ones(1)
        _scaled_substitute(
            np.zeros(2, dtype=np.int64),
            np.zeros(0, dtype=np.int32),
            np.zeros(0),
            one.copy(),
            np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
            one,
            _POW2,
        )
        return cls(
            perm_r=np.asarray(lu.perm_r, dtype=np.int64),
            perm_c=np.asarray(lu.perm_c, dtype=np.int64),
            lower=_off_diagonal_rows(lu.L),
            upper=_off_diagonal_rows(lu.U),
            u_diag=np.ascontiguousarray(diag, dtype=np.float64),
        )

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``log x`` (``-inf`` where ``x = 0``) for a non-negative right-hand side ``b``."""
        if np.any(b < 0):
            raise ValueError("the log-space solve needs a non-negative right-hand side")
        n = self.perm_r.size
        mant, expo = np.zeros(n), np.full(n, _ZERO, dtype=np.int64)
        frac, shift = np.frexp(np.asarray(b, dtype=np.float64))
        mant[self.perm_r] = frac
        expo[self.perm_r] = np.where(frac > 0, shift.astype(np.int64), _ZERO)
        forward = np.arange(n, dtype=np.int64)
        _scaled_substitute(*self.lower, mant, expo, forward, np.ones(n), _POW2)
        _scaled_substitute(*self.upper, mant, expo, forward[::-1].copy(), self.u_diag, _POW2)
        with np.errstate(divide="ignore"):
            log_x = np.log(mant) + expo * math.log(2.0)
        log_x[mant == 0] = -np.inf
        return log_x[self.perm_c]
