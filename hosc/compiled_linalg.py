"""Small dense linear algebra for the compiled kernels (numba), where numba's numpy.linalg costs more than the
arithmetic at these sizes (a few rows) or raises where a kernel needs a flag: shared by the controller's tick
(hosc.control.kernels), the compiled dynamics (hosc.model.dynamics_kernels) and the state estimator
(hosc.estimation.ekf_kernels)."""

import math

import numpy as np
from numba import njit

_CACHE = True
# numpy.linalg.lstsq's rcond=None: machine epsilon times the larger dimension.
EPS = 2.220446049250313e-16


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


@njit(cache=_CACHE)
def complete_qr(A):
    """A = Q [R; 0] for a tall m x k A: Householder reflections, Q (m x m) accumulated, R (k x k)."""
    m, k = A.shape
    work = A.copy()
    Q = np.eye(m)
    u = np.empty(m)
    for j in range(k):
        norm = 0.0
        for i in range(j, m):
            norm += work[i, j] * work[i, j]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if work[j, j] >= 0.0 else norm
        for i in range(j, m):
            u[i] = work[i, j]
        u[j] -= alpha
        unorm2 = 0.0
        for i in range(j, m):
            unorm2 += u[i] * u[i]
        if unorm2 == 0.0:
            continue
        scale = 2.0 / unorm2
        # work <- (I - 2 u u^T / u^T u) work, Q <- Q (I - 2 u u^T / u^T u)
        for c in range(j, k):
            s = 0.0
            for i in range(j, m):
                s += u[i] * work[i, c]
            s *= scale
            for i in range(j, m):
                work[i, c] -= s * u[i]
        for r in range(m):
            s = 0.0
            for i in range(j, m):
                s += Q[r, i] * u[i]
            s *= scale
            for i in range(j, m):
                Q[r, i] -= s * u[i]
    R = np.zeros((k, k))
    for i in range(k):
        for c in range(i, k):
            R[i, c] = work[i, c]
    return Q, R


@njit(cache=_CACHE)
def certified_full_rank(R, tolerance):
    """Whether every singular value of R (upper triangular, k x k) exceeds tolerance * max(largest, 1), proved
    by bounds: sigma_min >= 1 / |R^-1|_F and sigma_max <= |R|_F. Where this says True, a decomposition by QR
    gives what the SVD with the same rank tolerance gives (the pseudo-inverse of a full-rank matrix is unique);
    where it says False, the caller uses the SVD."""
    k = R.shape[0]
    if k == 0:
        return False
    frobenius = 0.0
    for i in range(k):
        if R[i, i] == 0.0:
            return False
        for j in range(i, k):
            frobenius += R[i, j] * R[i, j]
    # R^-1 column by column (upper triangular), accumulating its Frobenius norm.
    inverse_frobenius = 0.0
    x = np.empty(k)
    for c in range(k):
        for i in range(k - 1, -1, -1):
            s = 1.0 if i == c else 0.0
            for j in range(i + 1, k):
                s -= R[i, j] * x[j]
            x[i] = s / R[i, i]
            inverse_frobenius += x[i] * x[i]
    return 1.0 / math.sqrt(inverse_frobenius) > tolerance * max(math.sqrt(frobenius), 1.0)


@njit(cache=_CACHE)
def jacobi_svd(B):
    """B V = W with V (n x n) orthogonal and W's columns orthogonal, for a tall m x n B (m >= n): one-sided
    Jacobi (Hestenes), to full relative accuracy. sigma_j = |W_j|, sorted in decreasing order (W and V with
    them). Returns (W, sigma, V): B = sum_j (W_j / sigma_j) sigma_j V_j^T.

    For the few columns here (at most 6) this is a few microseconds, several times less than LAPACK's dgesdd
    with its workspace, and gives the full V, so the null space too."""
    m, n = B.shape
    W = B.copy()
    V = np.eye(n)
    for _ in range(60):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for i in range(m):
                    alpha += W[i, p] * W[i, p]
                    beta += W[i, q] * W[i, q]
                    gamma += W[i, p] * W[i, q]
                if gamma == 0.0 or abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    wp, wq = W[i, p], W[i, q]
                    W[i, p] = c * wp - s * wq
                    W[i, q] = s * wp + c * wq
                for i in range(n):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p] = c * vp - s * vq
                    V[i, q] = s * vp + c * vq
        if not rotated:
            break
    sigma = np.empty(n)
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += W[i, j] * W[i, j]
        sigma[j] = math.sqrt(s)
    order = np.argsort(-sigma)
    return np.ascontiguousarray(W[:, order]), sigma[order], np.ascontiguousarray(V[:, order])


@njit(cache=_CACHE)
def _jacobi_pinv_apply(W, sigma, V, rank, b):
    """V_r diag(1 / sigma_r^2) W_r^T b: the pseudo-inverse of B = W V^T, truncated at `rank`, applied to b."""
    n = V.shape[0]
    x = np.zeros(n)
    for j in range(rank):
        s = 0.0
        for i in range(W.shape[0]):
            s += W[i, j] * b[i]
        s /= sigma[j] * sigma[j]
        for i in range(n):
            x[i] += V[i, j] * s
    return x


@njit(cache=_CACHE)
def pinv_and_null_space(A, b, tolerance):
    """(A^+ b, an orthonormal basis of null(A), rank) with singular values at or below
    tolerance * max(largest, 1) counted as zero, as the reference's SVD gives them. Wide matrices of full row
    rank by a QR of A^T (certified_full_rank), tall ones by one-sided Jacobi, the rest by LAPACK's SVD."""
    m, n = A.shape
    if m == 0 or n == 0:
        return np.zeros(n), np.eye(n), 0
    if m <= n:
        Q, R = complete_qr(np.ascontiguousarray(A.T))
        if certified_full_rank(R, tolerance):
            x = np.ascontiguousarray(Q[:, :m]) @ solve_upper_transposed(R, b)
            return x, np.ascontiguousarray(Q[:, m:]), m
        U, sigma, Vt = np.linalg.svd(np.ascontiguousarray(A), full_matrices=True)
        rank = _rank(sigma, tolerance)
        return _pinv_apply(U, sigma, Vt, rank, b), np.ascontiguousarray(Vt[rank:].T), rank
    W, sigma, V = jacobi_svd(A)
    rank = _rank(sigma, tolerance)
    return _jacobi_pinv_apply(W, sigma, V, rank, b), np.ascontiguousarray(V[:, rank:]), rank


@njit(cache=_CACHE)
def solve_upper(R, B):
    """R^-1 B for upper-triangular R (k x k) and B (k x p)."""
    k, p = B.shape
    X = B.copy()
    for c in range(p):
        for i in range(k - 1, -1, -1):
            s = X[i, c]
            for j in range(i + 1, k):
                s -= R[i, j] * X[j, c]
            X[i, c] = s / R[i, i]
    return X


@njit(cache=_CACHE)
def solve_upper_transposed(R, b):
    """R^-T b for upper-triangular R (k x k) and a vector b (k)."""
    k = b.shape[0]
    x = b.copy()
    for i in range(k):
        s = x[i]
        for j in range(i):
            s -= R[j, i] * x[j]
        x[i] = s / R[i, i]
    return x


@njit(cache=_CACHE)
def well_conditioned(R, tolerance, floor):
    """Whether |diag R| has no entry at or below tolerance * max(max |diag R|, floor) (and R is not empty)."""
    k = R.shape[0]
    if k == 0:
        return False
    smallest, largest = math.inf, 0.0
    for i in range(k):
        d = abs(R[i, i])
        smallest = min(smallest, d)
        largest = max(largest, d)
    return smallest > tolerance * max(largest, floor)


@njit(cache=_CACHE)
def svd(A):
    """Full SVD, as numpy.linalg.svd(A, full_matrices=True), also for empty matrices."""
    m, n = A.shape
    if m == 0 or n == 0:
        return np.eye(m), np.zeros(0), np.eye(n)
    return np.linalg.svd(np.ascontiguousarray(A), full_matrices=True)


@njit(cache=_CACHE)
def _rank(sigma, tolerance):
    top = sigma[0] if sigma.shape[0] else 0.0
    threshold = tolerance * max(top, 1.0)
    rank = 0
    for s in sigma:
        if s > threshold:
            rank += 1
    return rank


@njit(cache=_CACHE)
def _pinv_apply(U, sigma, Vt, rank, b):
    """Vt[:rank].T @ ((U[:, :rank].T @ b) / sigma[:rank])."""
    n = Vt.shape[1]
    x = np.zeros(n)
    for i in range(rank):
        s = 0.0
        for r in range(U.shape[0]):
            s += U[r, i] * b[r]
        s /= sigma[i]
        for j in range(n):
            x[j] += Vt[i, j] * s
    return x


@njit(cache=_CACHE)
def least_squares(matrix, target, rcond):
    """argmin |matrix x - target| by a Cholesky solve of the normal equations when they are well conditioned,
    else the minimum-norm least squares (as hosc.forces.contact_forces._least_squares)."""
    n = matrix.shape[1]
    if n == 0:
        return np.zeros(0)
    L, ok = cholesky_lower(matrix.T @ matrix)
    if ok:
        smallest, largest = math.inf, 0.0
        for i in range(n):
            smallest = min(smallest, L[i, i])
            largest = max(largest, L[i, i])
        if smallest > math.sqrt(rcond) * max(largest, 1e-12):
            y = (matrix.T @ target).reshape(n, 1)
            cholesky_solve_in_place(L, y)
            return y[:, 0].copy()
    return np.linalg.lstsq(np.ascontiguousarray(matrix), np.ascontiguousarray(target), rcond)[0]
