"""Decompositions of the controller's small matrices (12 x 18 and smaller), called straight through LAPACK.

For matrices this small the cost of numpy.linalg's wrappers (type dispatch, workspace queries, forming
outputs) exceeds the arithmetic: on a 2-core Xeon, numpy.linalg.qr(mode="complete") of an 18 x 12 matrix
takes about 26 us against 11 us for dgeqrf + dorgqr here, and numpy.linalg.svd of a 6 x 12 matrix about
14 us against 9 us for dgesdd. The results are the same factorizations.
"""

import math

import numpy as np
from scipy.linalg import lapack


def complete_qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A = Q [R; 0] for a tall m x k matrix A (m >= k): Q is m x m orthogonal, R is k x k upper triangular."""
    m, k = A.shape
    qr, tau, _, info = lapack.dgeqrf(A)
    if info != 0:
        raise np.linalg.LinAlgError(f"dgeqrf failed (info={info})")
    square = np.zeros((m, m))
    square[:, :k] = qr
    Q, _, info = lapack.dorgqr(square, tau)
    if info != 0:
        raise np.linalg.LinAlgError(f"dorgqr failed (info={info})")
    R = qr[:k].copy()
    R[_strictly_lower(k)] = 0.0
    return Q, R


_LOWER_INDICES: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _strictly_lower(k: int):
    # numpy.triu builds a mask each call; the indices depend on k only.
    if k not in _LOWER_INDICES:
        _LOWER_INDICES[k] = np.tril_indices(k, -1)
    return _LOWER_INDICES[k]


def solve_upper_triangular(R: np.ndarray, B: np.ndarray, *, transpose: bool = False) -> np.ndarray:
    """R^-1 B (or R^-T B) for an upper-triangular R."""
    x, info = lapack.dtrtrs(R, B, lower=0, trans=1 if transpose else 0)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular triangular factor (info={info})")
    return x


def svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full SVD A = U diag(s) Vt (U m x m, Vt n x n), like numpy.linalg.svd(A, full_matrices=True)."""
    m, n = A.shape
    if m == 0 or n == 0:
        return np.eye(m), np.zeros(0), np.eye(n)
    U, s, Vt, info = lapack.dgesdd(A, full_matrices=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dgesdd did not converge (info={info})")
    return U, s, Vt


def rotation_from_wxyz(wxyz) -> np.ndarray:
    """R (3 x 3) of a quaternion (w, x, y, z), normalized first. Float arithmetic instead of pydrake's Quaternion
    and RotationMatrix (or numpy's per-call overhead), for the 400 Hz paths where building those costs more than
    the arithmetic."""
    w, x, y, z = (float(c) for c in wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
