"""Small dense linear algebra for the compiled kernels (numba), where numba's numpy.linalg costs more than the
arithmetic at these sizes (a few rows) or raises where a kernel needs a flag: shared by the controller's tick
(hosc.control.kernels), the compiled dynamics (hosc.model.dynamics_kernels) and the state estimator
(hosc.estimation.ekf_kernels)."""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def cholesky_lower(A):
    """(L, ok): A = L L^T for a symmetric positive definite A, L lower triangular; ok is False (and L partial)
    where a pivot is not positive."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for p in range(j):
            d -= L[j, p] * L[j, p]
        if not d > 0.0:
            return L, False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            t = A[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / L[j, j]
    return L, True


@njit(cache=True)
def cholesky_solve_in_place(L, X):
    """X <- (L L^T)^-1 X, column by column (X is n x k)."""
    n = L.shape[0]
    for c in range(X.shape[1]):
        for i in range(n):  # L y = x
            t = X[i, c]
            for p in range(i):
                t -= L[i, p] * X[p, c]
            X[i, c] = t / L[i, i]
        for i in range(n - 1, -1, -1):  # L^T z = y
            t = X[i, c]
            for p in range(i + 1, n):
                t -= L[p, i] * X[p, c]
            X[i, c] = t / L[i, i]


@njit(cache=True)
def rotation_from_wxyz(q4):
    """The rotation matrix of the quaternion (w, x, y, z), normalized first."""
    w, x, y, z = q4[0], q4[1], q4[2], q4[3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R
