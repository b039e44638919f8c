"""The controller tick's numerical core as compiled, allocation-light code (numba, cached on disk).

These are the same algorithms as the reference implementation (hosc.control.task_prioritization,
hosc.control.inverse_dynamics, hosc.forces.contact_forces, hosc.model.leg_kinematics), written once more for
numba's nopython mode; tests compare the two on sampled stance, swing and transition states.

Why numba: at the controller's sizes (18 generalized velocities, at most 12 constraint rows) the arithmetic is
a few microseconds and the reference's time goes to Python and to numpy's and scipy's per-call overhead
(about 1-6 us per call, several hundred calls per tick). Compiled, the loops and small matrix products cost
what they compute. numba installs from wheels wherever Drake does, needs no compiler on the user's machine,
and with cache=True compiles once per installation (about a minute on 2 cores, on first use), not once per run. A C++
extension would need a build step in the install, and pydrake's Eigen is not reachable from Python for these
small products.

Factorizations are written out (Householder QR, one-sided Jacobi SVD, Cholesky, triangular solves) where
numba's numpy.linalg has no equivalent (the complete QR) or costs more than the operation at these sizes: wide
matrices of certified full row rank go through a QR of their transpose, tall ones through Jacobi, and only the
rest (rank-deficient wide matrices) and the least-squares fallbacks through numba's numpy.linalg (LAPACK's
dgesdd and dgelsd, as numpy's). Bases of null spaces may differ from the reference's by an orthogonal change of
basis; what the closed forms output is invariant to it, and the force programs, which take N_P's coordinates as
their variables, agree with the reference to their solvers' tolerances.
"""

import math

import numpy as np
from numba import njit

from hosc.compiled_linalg import cholesky_lower, cholesky_solve_in_place, rotation_from_wxyz
from hosc.model.dynamics_kernels import mass_matrix_and_bias_into
from hosc.model.leg_kernels import HIP_SIGN_X, HIP_SIGN_Y, leg_in_base_into
from hosc.model.leg_kinematics import HIP_X, HIP_Y, SHANK_LENGTH, THIGH_LENGTH
from hosc.model.terrain_kernels import nearest_box_into

_CACHE = True

# Force methods with a closed form, as codes for the kernels.
METHOD_NONE = 0
METHOD_MIN_FORCE = 1
METHOD_MIN_TANGENTIAL = 2
WEIGHTING_FIXED = 0
WEIGHTING_LOAD = 1
# numpy.linalg.lstsq's rcond=None: machine epsilon times the larger dimension.
_EPS = 2.220446049250313e-16
LOAD_WEIGHT_FLOOR = 0.1  # as hosc.forces.contact_forces.LOAD_WEIGHT_FLOOR (checked by a test)

_HIP_SIGN_X, _HIP_SIGN_Y = HIP_SIGN_X, HIP_SIGN_Y


# Leg kinematics ------------------------------------------------------------------------------------------------


@njit(cache=_CACHE)
def _cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=_CACHE)
def feet_kinematics_into(q, v, positions, jacobians, jdot_v):
    """World positions p_WF (4, 3), Jacobians J_WF with respect to v (4, 3, 18) and J_dot v (4, 3) of the feet.

    With Drake's quaternion floating base (v = [w_WB; v_WB; joint rates], the base twist in world), the foot
    point p_WF = p_WB + R_WB p_BF(q_leg) has the velocity v_WB + w x r + R_WB J_leg q_dot_leg with r = R_WB p_BF,
    so J = [-[r]x, I, R_WB J_leg], and at zero acceleration its derivative is
    w x (w x r) + 2 w x (R_WB J_leg q_dot_leg) + R_WB (dJ_leg/dt) q_dot_leg.
    p_BF and J_leg are the closed forms of hosc.model.leg_kinematics.
    """
    R = rotation_from_wxyz(q[0:4])
    w = v[0:3]
    jacobians[:] = 0.0
    l2 = SHANK_LENGTH
    for i in range(4):
        dhaa, dhfe, dkfe = v[6 + 3 * i], v[7 + 3 * i], v[8 + 3 * i]
        p_B = np.empty(3)
        J_leg = np.empty((3, 3))
        x, zp, sx, sz, s_a, c_a, s_hk, c_hk = leg_in_base_into(i, q[7 + 3 * i], q[8 + 3 * i], q[9 + 3 * i], p_B, J_leg)
        # Time derivatives of x and zp and of the knee terms, for dJ_leg/dt.
        dx = zp * dhfe + sx * dkfe
        dzp = -x * dhfe + sz * dkfe
        dsx = l2 * s_hk * (dhfe + dkfe)
        dsz = l2 * c_hk * (dhfe + dkfe)
        ds_a, dc_a = c_a * dhaa, -s_a * dhaa
        Jd = np.empty((3, 3))
        Jd[0, 0] = 0.0
        Jd[0, 1] = dzp
        Jd[0, 2] = dsx
        Jd[1, 0] = -(dc_a * zp + c_a * dzp)
        Jd[1, 1] = ds_a * x + s_a * dx
        Jd[1, 2] = -(ds_a * sz + s_a * dsz)
        Jd[2, 0] = -(ds_a * zp + s_a * dzp)
        Jd[2, 1] = -(dc_a * x + c_a * dx)
        Jd[2, 2] = dc_a * sz + c_a * dsz
        r = R @ p_B
        qd = v[6 + 3 * i : 9 + 3 * i]
        RJ = R @ J_leg
        u = RJ @ qd  # the foot's velocity relative to the base, in world
        for a in range(3):
            positions[i, a] = q[4 + a] + r[a]
            jacobians[i, a, 3 + a] = 1.0
            for b in range(3):
                jacobians[i, a, 6 + 3 * i + b] = RJ[a, b]
        # -[r]x: w x r = -r x w.
        jacobians[i, 0, 1] = r[2]
        jacobians[i, 0, 2] = -r[1]
        jacobians[i, 1, 0] = -r[2]
        jacobians[i, 1, 2] = r[0]
        jacobians[i, 2, 0] = r[1]
        jacobians[i, 2, 1] = -r[0]
        a1 = _cross(w, _cross(w, r))
        a2 = _cross(w, u)
        a3 = R @ (Jd @ qd)
        for a in range(3):
            jdot_v[i, a] = a1[a] + 2.0 * a2[a] + a3[a]


# Factorizations -----------------------------------------------------------------------------------------------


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
def _well_conditioned(R, tolerance, floor):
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


# Algorithm 1 and Eq. (8) ----------------------------------------------------------------------------------------


@njit(cache=_CACHE)
def prioritize(J, jdot_v, r_dd, offsets, n, tolerance, Q, R, use_qr):
    """Algorithm 1 over tasks stacked by rows (task t has rows offsets[t]:offsets[t + 1]); as
    hosc.control.task_prioritization.PrioritizeTasks, with (Q, R) of the first task's J^T when use_qr.

    Returns (qdd, ranks, null-space dimensions, residuals)."""
    num_tasks = offsets.shape[0] - 1
    qdd = np.zeros(n)
    ranks = np.zeros(num_tasks, dtype=np.int64)
    dims = np.zeros(num_tasks, dtype=np.int64)
    Z = np.eye(n)
    identity = True
    first = 0
    if use_qr and num_tasks > 0:
        m = R.shape[0]
        if _well_conditioned(R, tolerance, 1.0):
            rhs = r_dd[offsets[0] : offsets[1]] - jdot_v[offsets[0] : offsets[1]]
            qdd += np.ascontiguousarray(Q[:, :m]) @ solve_upper_transposed(R, rhs)
            Z = np.ascontiguousarray(Q[:, m:])
            identity = False
            ranks[0] = m
            dims[0] = Z.shape[1]
            first = 1
    for t in range(first, num_tasks):
        if not identity and Z.shape[1] == 0:
            continue
        J_t = np.ascontiguousarray(J[offsets[t] : offsets[t + 1]])
        JZ = J_t if identity else J_t @ Z
        error = r_dd[offsets[t] : offsets[t + 1]] - jdot_v[offsets[t] : offsets[t + 1]] - J_t @ qdd
        step, null_basis, rank = pinv_and_null_space(JZ, error, tolerance)
        if identity:
            qdd += step
            Z = null_basis
        else:
            qdd += Z @ step
            Z = Z @ null_basis
        identity = False
        ranks[t] = rank
        dims[t] = Z.shape[1]
    residuals = np.empty(num_tasks)
    for t in range(num_tasks):
        r = (
            np.ascontiguousarray(J[offsets[t] : offsets[t + 1]]) @ qdd
            + jdot_v[offsets[t] : offsets[t + 1]]
            - r_dd[offsets[t] : offsets[t + 1]]
        )
        residuals[t] = math.sqrt(r @ r)
    return qdd, ranks, dims, residuals


@njit(cache=_CACHE)
def inverse_dynamics(P, M, h, qdd, w_inv_sqrt, weighted, tolerance):
    """tau_m of Eq. (8) and the orthonormal basis N_P of null(P S^T) (Eq. 20), as
    hosc.control.inverse_dynamics.SolveInverseDynamics for a given projection P. Returns (tau_m, N_P, rank)."""
    A = np.ascontiguousarray(P[:, 6:])
    b = P @ (M @ qdd + h)
    nj = A.shape[1]
    A_w = A.copy()
    if weighted:
        for j in range(nj):
            A_w[:, j] *= w_inv_sqrt[j]
    x, null_basis, rank = pinv_and_null_space(A_w, b, tolerance)
    if not weighted:
        return x, null_basis, rank
    tau_m = w_inv_sqrt * x
    if rank < nj:
        scaled = null_basis.copy()
        for j in range(nj):
            scaled[j] *= w_inv_sqrt[j]
        null_basis = np.ascontiguousarray(np.linalg.qr(scaled)[0])
    return tau_m, null_basis, rank


@njit(cache=_CACHE)
def motion_forces(M, h, J_s, qdd, tau_m, N_P, Q, R):
    """(F_sm, A) of Eqs. (23) and (21), as hosc.forces.contact_forces.MotionForces with support_qr=(Q, R)."""
    n = M.shape[0]
    r = N_P.shape[1]
    m = J_s.shape[0]
    rhs = np.zeros((n, 1 + r))
    rhs[:, 0] = -(M @ qdd + h)
    for j in range(n - 6):
        rhs[6 + j, 0] += tau_m[j]
        for c in range(r):
            rhs[6 + j, 1 + c] = N_P[j, c]
    if _well_conditioned(R, 1e-9, 1.0):
        solution = solve_upper(R, np.ascontiguousarray(Q[:, :m].T) @ rhs)
    else:
        solution = np.linalg.lstsq(np.ascontiguousarray(J_s.T), rhs, _EPS * max(n, m))[0]
    return solution[:, 0].copy(), np.ascontiguousarray(solution[:, 1:])


# Sec. VI's closed forms ---------------------------------------------------------------------------------------


@njit(cache=_CACHE)
def contact_frames(normals):
    """As hosc.forces.contact_forces.ContactFrames (normals already checked to be directions)."""
    c = normals.shape[0]
    frames = np.empty((c, 3, 3))
    for i in range(c):
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        if abs(nx) < 0.9:
            ax, ay, az = 0.0, -nz, ny
        else:
            ax, ay, az = nz, 0.0, -nx
        a_norm = math.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax / a_norm, ay / a_norm, az / a_norm
        frames[i, 0, 0], frames[i, 0, 1], frames[i, 0, 2] = ax, ny * az - nz * ay, nx
        frames[i, 1, 0], frames[i, 1, 1], frames[i, 1, 2] = ay, nz * ax - nx * az, ny
        frames[i, 2, 0], frames[i, 2, 1], frames[i, 2, 2] = az, nx * ay - ny * ax, nz
    return frames


@njit(cache=_CACHE)
def required_friction(F_s, frames, unloaded_below):
    """As hosc.forces.contact_forces.RequiredFriction."""
    c = frames.shape[0]
    ratio = np.empty(c)
    for i in range(c):
        g = np.zeros(3)
        for a in range(3):
            for b in range(3):
                g[a] -= frames[i, b, a] * F_s[3 * i + b]
        magnitude = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        if unloaded_below > 0 and magnitude < unloaded_below:
            ratio[i] = 0.0
        elif g[2] > 1e-9:
            ratio[i] = math.sqrt(g[0] * g[0] + g[1] * g[1]) / g[2]
        else:
            ratio[i] = math.inf
    return ratio


@njit(cache=_CACHE)
def _tangential_selection(frames, alphas):
    c = frames.shape[0]
    D_T = np.zeros((2 * c, 3 * c))
    for i in range(c):
        for a in range(2):
            for b in range(3):
                D_T[2 * i + a, 3 * i + b] = alphas[i] * frames[i, b, a]
    return D_T


@njit(cache=_CACHE)
def _tangential_then_total(B, b, A, F):
    x, Z, rank = pinv_and_null_space(B, b, 1e-9)
    x = -x
    if rank < B.shape[1]:
        x = x - Z @ least_squares(A @ Z, F + A @ x, 1e-9)
    return x


@njit(cache=_CACHE)
def _unloaded_parametrization(F_sm, A, unloaded):
    """(particular, Z): every tau_0 with which foot `unloaded` carries no force is particular + Z w."""
    C = np.ascontiguousarray(A[3 * unloaded : 3 * unloaded + 3])
    d = -F_sm[3 * unloaded : 3 * unloaded + 3]
    r = C.shape[1]
    if r <= 3:
        return np.linalg.lstsq(C, d, _EPS * max(3, r))[0], np.zeros((r, 0))
    Q, R = complete_qr(np.ascontiguousarray(C.T))
    if not _well_conditioned(R, 1e-9, 1.0):
        _, sigma, Vt = svd(C)
        top = max(sigma[0], 1.0)
        rank = 0
        for s in sigma:
            if s > 1e-9 * top:
                rank += 1
        return np.linalg.lstsq(C, d, _EPS * max(3, r))[0], np.ascontiguousarray(Vt[rank:].T)
    return np.ascontiguousarray(Q[:, :3]) @ solve_upper_transposed(R, d), np.ascontiguousarray(Q[:, 3:])


@njit(cache=_CACHE)
def _min_tangential(F_sm, A, frames, alphas, unloaded):
    D_T = _tangential_selection(frames, alphas)
    if unloaded < 0:
        return _tangential_then_total(D_T @ A, D_T @ F_sm, A, F_sm)
    particular, Z = _unloaded_parametrization(F_sm, A, unloaded)
    if Z.shape[1] == 0:
        return particular
    F_particular = F_sm + A @ particular
    AZ = A @ Z
    w = _tangential_then_total(D_T @ AZ, D_T @ F_particular, AZ, F_particular)
    return particular + Z @ w


@njit(cache=_CACHE)
def _load_weights(normal_forces, alphas, unloaded):
    c = normal_forces.shape[0]
    total, count = 0.0, 0
    for i in range(c):
        if i != unloaded:
            total += normal_forces[i]
            count += 1
    weights = alphas.copy()
    mean = total / count if count else 0.0
    if not mean > 0.0:
        return weights
    for i in range(c):
        if i != unloaded:
            weights[i] *= mean / max(normal_forces[i], LOAD_WEIGHT_FLOOR * mean)
    return weights


@njit(cache=_CACHE)
def internal_forces(F_sm, A, frames, alphas, method, weighting, unloaded):
    """tau_0 of a closed-form force method: none, (26) or (29) (with `weighting` fixed or load); with
    unloaded >= 0, (29) with that support foot carrying nothing (Eq. 33's three-leg distributions), as
    ContactForceAllocator.AllocateInternalForces without limit_torques."""
    r = A.shape[1]
    if r == 0:
        return np.zeros(0)
    if unloaded < 0 and method == METHOD_NONE:
        return np.zeros(r)
    if unloaded < 0 and method == METHOD_MIN_FORCE:
        return -least_squares(A, F_sm, 1e-9)
    tau_0 = _min_tangential(F_sm, A, frames, alphas, unloaded)
    if weighting == WEIGHTING_FIXED:
        return tau_0
    F_s = F_sm + A @ tau_0
    c = frames.shape[0]
    normal_forces = np.empty(c)
    for i in range(c):
        s = 0.0
        for a in range(3):
            s += frames[i, a, 2] * F_s[3 * i + a]
        normal_forces[i] = -s
    return _min_tangential(F_sm, A, frames, _load_weights(normal_forces, alphas, unloaded), unloaded)


def CompiledCodeIsCached() -> bool:
    """Whether numba's on-disk cache already holds the tick's compiled code: for a message before a slow first
    start. It reads numba's cache index, which numba does not document; where that fails it says True (no
    message rather than a wrong one)."""
    try:
        return len(tick._cache._cache_file._load_index()) > 0
    except Exception:  # noqa: BLE001
        return True


# The whole tick -------------------------------------------------------------------------------------------------

# Task kinds of tick(): the paper's tasks are evaluated in compiled code; GIVEN rows come from Task.Evaluate
# in Python (a task of the user's own, the CoG task, any task with row weights).
TASK_SUPPORT = 0
TASK_BASE_POSITION = 1
TASK_SWING_FOOT = 2
TASK_BASE_ORIENTATION = 3
TASK_JOINT_POSTURE = 4
TASK_GIVEN = 5
# Swing-leg compensation of the hybrid mode (Sec. V); ESTIMATED (V-C) is computed in Python and given.
COMPENSATION_NONE = 0
COMPENSATION_MEASURED = 1
COMPENSATION_GIVEN = 2
COMPENSATION_PREDICTED = 3
# tick()'s status codes (as the controller's diagnostics status values).
STATUS_OK = 0
STATUS_RANK_DEFICIENT = 2
STATUS_NOT_FINITE = 3
# Not a diagnostics status: the guarded closed form (tick()'s guard_limits) missed a limit, so the caller
# allocates from F_sm, A and N_P in `motion`, as without a closed form (the closed form's values in `out` are
# not the tick's).
STATUS_ALLOCATE = 4
MIN_SHIFT_FOR_PROGRESS = 0.02  # as hosc.control.hybrid_osc (checked by a test)
MODE_POSITION = 1.0  # as hosc.actuators.sea.MODE_POSITION (checked by a test)
# tick()'s `out` vector: fixed entries, then per task its rank, residual and error (3 x the number of tasks).
OUT_STATUS = 0
OUT_TAU = 1
OUT_QDD = 13
OUT_TORQUE_RANK = 31
OUT_INTERNAL_DIM = 32
OUT_MU_USED = 33
OUT_MU_TRUE = 34
OUT_LOAD_PROGRESS = 35
OUT_FORCES = 36
OUT_Q_DESIRED = 48
OUT_V_DESIRED = 60
OUT_JOINT_MODE = 72
OUT_TASKS = 84
# tick()'s `motion` vector (written when the caller allocates the forces): the number of force rows 3c, tau_m
# (12), F_sm (3c), N_P (12 x r, rows of 12), A (3c x r, rows of 12) and (29)'s tau_0 (r), the start of the
# caller's force program; r is out[OUT_INTERNAL_DIM].
MOTION_ROWS = 0
MOTION_TAU_M = 1
MOTION_F_SM = 13
MOTION_N_P = 25
MOTION_A = 25 + 144
MOTION_TANGENTIAL_TAU_0 = 25 + 2 * 144
MOTION_SIZE = MOTION_TANGENTIAL_TAU_0 + 12


@njit(cache=_CACHE)
def quaternion_error(desired, actual):
    """As hosc.control.task_prioritization.QuaternionOrientationError, with `desired` normalized first."""
    n = math.sqrt(desired @ desired)
    w1, x1, y1, z1 = desired[0] / n, desired[1] / n, desired[2] / n, desired[3] / n
    w2, x2, y2, z2 = actual[0], actual[1], actual[2], actual[3]
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    x = -w1 * x2 + x1 * w2 - y1 * z2 + z1 * y2
    y = -w1 * y2 + x1 * z2 + y1 * w2 - z1 * x2
    z = -w1 * z2 - x1 * y2 + y1 * x2 + z1 * w2
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    out = np.empty(3)
    if s < 1e-12:
        out[0], out[1], out[2] = 2 * x, 2 * y, 2 * z
        return out
    angle = 2.0 * math.atan2(s, w)
    out[0], out[1], out[2] = x * (angle / s), y * (angle / s), z * (angle / s)
    return out


@njit(cache=_CACHE)
def leg_inverse_kinematics(i, p_BF):
    """As hosc.model.leg_kinematics.leg_inverse_kinematics for leg index i; (False, angles) when out of reach."""
    l1, l2 = THIGH_LENGTH, SHANK_LENGTH
    p0 = p_BF[0] - HIP_X * _HIP_SIGN_X[i]
    p1 = p_BF[1] - HIP_Y * _HIP_SIGN_Y[i]
    p2 = p_BF[2]
    angles = np.zeros(3)
    angles[0] = math.atan2(p1, -p2)
    depth = math.hypot(p1, p2)
    reach = math.hypot(p0, depth)
    cos_knee = (reach**2 - l1**2 - l2**2) / (2 * l1 * l2)
    if not -1.0 <= cos_knee <= 1.0:
        return False, angles
    kfe = math.acos(cos_knee) * _HIP_SIGN_X[i]  # front knees one way, hind knees the other
    angles[2] = kfe
    angles[1] = math.atan2(-p0, depth) - math.atan2(l2 * math.sin(kfe), l1 + l2 * math.cos(kfe))
    return True, angles


@njit(cache=_CACHE)
def _pd(kp, kd, error, error_rate, feedforward):
    return kp * error + kd * error_rate + feedforward


@njit(cache=_CACHE)
def _projected_progress(r_b, r_0, r_1):
    delta = r_1 - r_0
    length = math.sqrt(delta @ delta)
    if length < 1e-9:
        return 1.0
    n_01 = delta / length
    return min(max(((r_b - r_0) @ n_01) / (delta @ n_01), 0.0), 1.0)


@njit(cache=_CACHE)
def _closed_form_holds(F_sm, A, frames, tau_m, N_P, tau_0, unloaded, limits, min_normal):
    """Whether a closed-form distribution keeps the torque limits (on the joints the internal forces act on) and
    every pressing foot's least normal force (but `unloaded`'s), with the comparisons of
    ContactForceAllocator._tangential (a NaN fails them)."""
    r = N_P.shape[1]
    if r == 0:
        return True  # no internal force: nothing to choose, as the allocator takes it
    tau = tau_m + N_P @ tau_0
    for i in range(tau.shape[0]):
        acted = 0.0
        for j in range(r):
            acted = max(acted, abs(N_P[i, j]))
        limit = limits[i] if acted > 1e-9 else np.inf
        if not abs(tau[i]) <= limit:
            return False
    if min_normal > -np.inf:
        F_s = F_sm + A @ tau_0
        for k in range(frames.shape[0]):
            if k == unloaded:
                continue
            normal = 0.0
            for a in range(3):
                normal -= frames[k, a, 2] * F_s[3 * k + a]
            if not normal >= min_normal:
                return False
    return True


@njit(cache=_CACHE)
def tick(
    q,
    v,
    support,
    foot_contact,
    base_ref,
    foot_ref,
    transition,
    M,
    h,
    positions,
    jacobians,
    jdot_v,
    task_kinds,
    task_kp,
    task_kd,
    q_nominal,
    given_J,
    given_jdot_v,
    given_r_dd,
    given_offsets,
    given_errors,
    hybrid,
    compensation,
    tau_measured,
    measured_qdd,
    previous_qdd,
    given_qdd_k,
    tolerance,
    use_qr_projection,
    P_given,
    w_inv_sqrt,
    weighted,
    normals,
    true_normals,
    flat,
    alphas,
    closed_form,
    method,
    weighting,
    eq33,
    unloaded_force,
    program_start,
    guard_limits,
    guard_min_normal,
    out,
    motion,
):
    """One tick's numerical core (Algorithm 1, Eqs. 8, 19-23, 26, 29, 33 and the swing legs' inverse kinematics),
    as hosc.control.hybrid_osc.ControllerTick's reference path computes it.

    support: 0/1 per leg (the feet that support this tick); task_kinds etc.: the hierarchy in order (given
    tasks' rows in given_*, task t's rows at given_offsets[t]:given_offsets[t + 1]); normals, true_normals
    (4, 3): at every foot; closed_form: whether `method` (METHOD_*) is computed here; else the outputs stop at
    F_sm and A and the caller allocates; program_start: whether to compute (29) for the caller as the start of
    its force program. guard_limits (12; empty: no guard): with a closed form, the torque limits of
    limit_torques (inf for none) and guard_min_normal the least normal force of unilateral (-inf for none), less
    its tolerance: each distribution the tick uses (Eq. 33's three-leg ones too) must keep them, as the
    allocator checks (29) before its QP; where one does not, the status is STATUS_ALLOCATE and the outputs stop at
    F_sm and A.

    Writes its results into `out` (layout: the OUT_* offsets), tau_m into `motion` and, when the caller allocates
    the forces, F_sm, N_P, A and (29)'s tau_0 too (layout: the MOTION_* offsets), so that no array is returned;
    returns the status.
    """
    n = 18
    num_tasks = task_kinds.shape[0]
    legs = np.flatnonzero(support)
    swing = np.flatnonzero(support == 0)
    c = legs.shape[0]
    ns = swing.shape[0]
    R_WB = rotation_from_wxyz(q[0:4])
    task_errors = np.zeros(num_tasks)
    task_ranks = np.zeros(num_tasks)
    task_residuals = np.zeros(num_tasks)
    # The swing legs' joint references (hybrid mode): inverse kinematics of their foot references.
    q_desired = q[7:].copy()
    v_desired = np.zeros(12)
    joint_mode = np.zeros(12)
    if hybrid:
        p_WB, w_W, v_WB = q[4:7], v[0:3], v[3:6]
        for i in swing:
            p_W = foot_ref[9 * i : 9 * i + 3]
            ok, q_leg = leg_inverse_kinematics(i, R_WB.T @ (p_W - p_WB))
            if not ok:
                continue  # out of reach: the leg stays torque controlled this tick
            J_leg = np.ascontiguousarray(jacobians[i, :, 6 + 3 * i : 9 + 3 * i])
            relative = foot_ref[9 * i + 3 : 9 * i + 6] - v_WB - _cross(w_W, p_W - p_WB)
            try:
                rates = np.linalg.solve(J_leg, relative)
            except Exception:  # a straight knee: the least-squares rates
                rates = np.linalg.lstsq(J_leg, relative, _EPS * 3)[0]
            for j in range(3):
                q_desired[3 * i + j] = q_leg[j]
                v_desired[3 * i + j] = rates[j]
                joint_mode[3 * i + j] = MODE_POSITION
    # Rows of each task this tick, in the order Algorithm 1 solves them.
    extra = hybrid and ns > 0  # the swing joints' accelerations, right after the support constraints
    rows = np.zeros(num_tasks, dtype=np.int64)
    for t in range(num_tasks):
        kind = task_kinds[t]
        if kind == TASK_SUPPORT:
            rows[t] = 3 * c
        elif kind == TASK_BASE_POSITION or kind == TASK_BASE_ORIENTATION:
            rows[t] = 3
        elif kind == TASK_SWING_FOOT:
            rows[t] = 0 if hybrid else 3 * ns
        elif kind == TASK_JOINT_POSTURE:
            rows[t] = 12
        else:
            rows[t] = given_offsets[t + 1] - given_offsets[t]
    total = rows.sum() + (3 * ns if extra else 0)
    J = np.zeros((total, n))
    jdv = np.zeros(total)
    rdd = np.zeros(total)
    # Algorithm 1's order: task t at built position (skipping empty tasks), the extra one at 1.
    built_of_task = np.full(num_tasks, -1, dtype=np.int64)
    offsets = np.zeros(num_tasks + 2, dtype=np.int64)
    num_built = 0
    row = 0
    for t in range(num_tasks):
        kind = task_kinds[t]
        kp, kd = task_kp[t], task_kd[t]
        if kind == TASK_SWING_FOOT:
            worst = 0.0
            for i in swing:
                error = foot_ref[9 * i : 9 * i + 3] - positions[i]
                worst = max(worst, math.sqrt(error @ error))
            task_errors[t] = worst
        if kind == TASK_GIVEN:
            task_errors[t] = given_errors[t]
        if rows[t] == 0:
            continue
        offsets[num_built] = row
        built_of_task[t] = num_built
        num_built += 1
        if kind == TASK_SUPPORT:
            for k in range(c):
                i = legs[k]
                J[row + 3 * k : row + 3 * k + 3] = jacobians[i]
                jdv[row + 3 * k : row + 3 * k + 3] = jdot_v[i]
            rdd[row : row + 3 * c] = -kd * (J[row : row + 3 * c] @ v)
        elif kind == TASK_BASE_POSITION:
            error = base_ref[0:3] - q[4:7]
            for a in range(3):
                J[row + a, 3 + a] = 1.0
            rdd[row : row + 3] = _pd(kp, kd, error, base_ref[3:6] - v[3:6], base_ref[6:9])
            task_errors[t] = math.sqrt(error @ error)
        elif kind == TASK_BASE_ORIENTATION:
            error = quaternion_error(base_ref[9:13], q[0:4])
            for a in range(3):
                J[row + a, a] = 1.0
            rdd[row : row + 3] = _pd(kp, kd, error, base_ref[13:16] - v[0:3], base_ref[16:19])
            task_errors[t] = math.sqrt(error @ error)
        elif kind == TASK_SWING_FOOT:
            for k in range(ns):
                i = swing[k]
                J[row + 3 * k : row + 3 * k + 3] = jacobians[i]
                jdv[row + 3 * k : row + 3 * k + 3] = jdot_v[i]
                error = foot_ref[9 * i : 9 * i + 3] - positions[i]
                rate = foot_ref[9 * i + 3 : 9 * i + 6] - jacobians[i] @ v
                rdd[row + 3 * k : row + 3 * k + 3] = _pd(kp, kd, error, rate, foot_ref[9 * i + 6 : 9 * i + 9])
        elif kind == TASK_JOINT_POSTURE:
            error = q_nominal - q[7:]
            for a in range(12):
                J[row + a, 6 + a] = 1.0
            rdd[row : row + 12] = _pd(kp, kd, error, -v[6:], np.zeros(12))
            task_errors[t] = math.sqrt(error @ error)
        else:
            g0 = given_offsets[t]
            J[row : row + rows[t]] = given_J[g0 : g0 + rows[t]]
            jdv[row : row + rows[t]] = given_jdot_v[g0 : g0 + rows[t]]
            rdd[row : row + rows[t]] = given_r_dd[g0 : g0 + rows[t]]
        row += rows[t]
    if extra:
        # Sec. V: the swing legs' joint accelerations q_dd_k, a task J = S_k right after the support constraints.
        swing_rows = np.empty(3 * ns, dtype=np.int64)
        for k in range(ns):
            for j in range(3):
                swing_rows[3 * k + j] = 6 + 3 * swing[k] + j
        if compensation == COMPENSATION_NONE:
            qdd_k = np.zeros(3 * ns)  # V-A: neglected
        elif compensation == COMPENSATION_MEASURED:
            qdd_k = np.empty(3 * ns)  # V-B
            for a in range(3 * ns):
                qdd_k[a] = measured_qdd[swing_rows[a] - 6]
        elif compensation == COMPENSATION_GIVEN:
            qdd_k = given_qdd_k.copy()  # V-C, Eq. (18), from Python
        else:
            # V-D, Eq. (19): q_dd_k = (S_k M S_k^T)^-1 (tau~_k - S_k M S_d^T q_dd_d - S_k (b + g)).
            is_swing = np.zeros(n, dtype=np.bool_)
            for a in range(3 * ns):
                is_swing[swing_rows[a]] = True
            M_kk = np.empty((3 * ns, 3 * ns))
            rhs = np.empty(3 * ns)
            for a in range(3 * ns):
                ra = swing_rows[a]
                s = 0.0
                for b in range(n):
                    if not is_swing[b]:
                        s += M[ra, b] * previous_qdd[b]
                rhs[a] = tau_measured[ra - 6] - s - h[ra]
                for b in range(3 * ns):
                    M_kk[a, b] = M[ra, swing_rows[b]]
            qdd_k = np.linalg.solve(M_kk, rhs)
        if compensation != COMPENSATION_NONE:
            # A swing foot on the ground is taken as at rest (see the reference's _swing_joint_task).
            for k in range(ns):
                if foot_contact[swing[k]] > 0.5:
                    qdd_k[3 * k : 3 * k + 3] = 0.0
        # Insert its rows after the support task's (built position 0): shift the rest down.
        support_rows = 3 * c
        extra_rows = 3 * ns
        J[support_rows + extra_rows :] = J[support_rows : total - extra_rows].copy()
        jdv[support_rows + extra_rows :] = jdv[support_rows : total - extra_rows].copy()
        rdd[support_rows + extra_rows :] = rdd[support_rows : total - extra_rows].copy()
        J[support_rows : support_rows + extra_rows] = 0.0
        jdv[support_rows : support_rows + extra_rows] = 0.0
        for a in range(extra_rows):
            J[support_rows + a, swing_rows[a]] = 1.0
        rdd[support_rows : support_rows + extra_rows] = qdd_k
        for b in range(num_built, 1, -1):
            offsets[b] = offsets[b - 1] + extra_rows
        offsets[1] = support_rows
        for t in range(num_tasks):
            if built_of_task[t] >= 1:
                built_of_task[t] += 1
        num_built += 1
    offsets[num_built] = total
    # Algorithm 1, with the support constraints' QR shared by Eqs. (6), (21) and (23).
    J_s = np.ascontiguousarray(J[0 : 3 * c])
    Q, R = complete_qr(np.ascontiguousarray(J_s.T))
    qdd, ranks, _, residuals = prioritize(J, jdv, rdd, offsets[: num_built + 1], n, tolerance, Q, R, True)
    for t in range(num_tasks):
        if built_of_task[t] >= 0:
            task_ranks[t] = ranks[built_of_task[t]]
            task_residuals[t] = residuals[built_of_task[t]]
    status = STATUS_OK
    tau = np.zeros(12)
    tau_m = np.zeros(12)
    N_P = np.zeros((12, 0))
    torque_rank = 0
    F_sm = np.zeros(3 * c)
    A = np.zeros((3 * c, 0))
    F_legs = np.zeros(12)
    mu_used, mu_true, load_progress = 0.0, 0.0, 0.0
    if ranks[0] < 3 * c:
        status = STATUS_RANK_DEFICIENT
    else:
        m = 3 * c
        P = np.ascontiguousarray(Q[:, m:].T) if use_qr_projection else P_given
        tau_m, N_P, torque_rank = inverse_dynamics(P, M, h, qdd, w_inv_sqrt, weighted, tolerance)
        if not math.isfinite(tau_m @ tau_m):
            status = STATUS_NOT_FINITE
        else:
            F_sm, A = motion_forces(M, h, J_s, qdd, tau_m, N_P, Q, R)
            if closed_form:
                used = np.ascontiguousarray(normals[legs])
                frames = contact_frames(used)
                foot_alphas = alphas[legs].copy()
                tau_0 = internal_forces(F_sm, A, frames, foot_alphas, method, weighting, -1)
                guarded = guard_limits.shape[0] > 0
                holds = not guarded or _closed_form_holds(
                    F_sm, A, frames, tau_m, N_P, tau_0, -1, guard_limits, guard_min_normal
                )
                landed, next_leg = int(transition[6]), int(transition[7])
                if eq33 and c == 4 and (landed >= 0 or next_leg >= 0) and A.shape[1] > 0:
                    shift = transition[3:6] - transition[0:3]
                    if math.sqrt(shift @ shift) >= MIN_SHIFT_FOR_PROGRESS:
                        x = _projected_progress(q[4:7], transition[0:3], transition[3:6])
                    else:
                        x = transition[8]
                    load_progress = x
                    x = min(max(x, 0.0), 1.0)
                    if x <= 0.5:
                        w_4, w_i, w_j = 2 * x, 1 - 2 * x, 0.0
                    else:
                        w_4, w_i, w_j = 2 * (1 - x), 0.0, 2 * x - 1
                    blend = np.zeros(tau_0.shape[0])
                    for w, leg in ((w_i, landed), (w_j, next_leg)):
                        if w > 0.0:
                            if leg < 0:
                                blend += w * tau_0
                            else:
                                three = internal_forces(F_sm, A, frames, foot_alphas, method, weighting, leg)
                                if guarded and holds:
                                    holds = _closed_form_holds(
                                        F_sm, A, frames, tau_m, N_P, three, leg, guard_limits, guard_min_normal
                                    )
                                    if not holds and _unloaded_parametrization(F_sm, A, leg)[1].shape[1] == 0:
                                        # The unloaded foot fixes every internal force: the allocator keeps the
                                        # closed form, unflagged, and so does the tick.
                                        holds = True
                                blend += w * three
                    tau_0 = w_4 * tau_0 + blend
                F_s = F_sm + A @ tau_0
                mu_used = required_friction(F_s, frames, unloaded_force).max()
                if flat:
                    true_frames = contact_frames(np.ascontiguousarray(true_normals[legs]))
                    mu_true = required_friction(F_s, true_frames, unloaded_force).max()
                else:
                    mu_true = mu_used
                for k in range(c):
                    F_legs[3 * legs[k] : 3 * legs[k] + 3] = F_s[3 * k : 3 * k + 3]
                tau = tau_m + N_P @ tau_0  # the caller applies the effort limits, as a stage it reports
                if not math.isfinite(tau @ tau):
                    status = STATUS_NOT_FINITE
                if not holds:
                    status = STATUS_ALLOCATE  # the caller allocates, non-finite forces or not, as the reference
            elif program_start and A.shape[1] > 0:
                # (29) in this tick's basis of the internal forces: the start of the caller's force program, as
                # the allocator would compute it.
                frames = contact_frames(np.ascontiguousarray(normals[legs]))
                start = internal_forces(F_sm, A, frames, alphas[legs].copy(), METHOD_MIN_TANGENTIAL, weighting, -1)
                motion[MOTION_TANGENTIAL_TAU_0 : MOTION_TANGENTIAL_TAU_0 + start.shape[0]] = start
    out[OUT_STATUS] = status
    out[OUT_TAU : OUT_TAU + 12] = tau
    out[OUT_QDD : OUT_QDD + 18] = qdd
    out[OUT_TORQUE_RANK] = torque_rank
    out[OUT_INTERNAL_DIM] = N_P.shape[1]
    out[OUT_MU_USED] = mu_used
    out[OUT_MU_TRUE] = mu_true
    out[OUT_LOAD_PROGRESS] = load_progress
    out[OUT_FORCES : OUT_FORCES + 12] = F_legs
    out[OUT_Q_DESIRED : OUT_Q_DESIRED + 12] = q_desired
    out[OUT_V_DESIRED : OUT_V_DESIRED + 12] = v_desired
    out[OUT_JOINT_MODE : OUT_JOINT_MODE + 12] = joint_mode
    out[OUT_TASKS : OUT_TASKS + num_tasks] = task_ranks
    out[OUT_TASKS + num_tasks : OUT_TASKS + 2 * num_tasks] = task_residuals
    out[OUT_TASKS + 2 * num_tasks : OUT_TASKS + 3 * num_tasks] = task_errors
    motion[MOTION_TAU_M : MOTION_TAU_M + 12] = tau_m
    if not closed_form or status == STATUS_ALLOCATE:
        rows, r = F_sm.shape[0], N_P.shape[1]
        motion[MOTION_ROWS] = rows
        motion[MOTION_F_SM : MOTION_F_SM + rows] = F_sm
        for i in range(12):
            for j in range(r):
                motion[MOTION_N_P + 12 * i + j] = N_P[i, j]
        for i in range(rows):
            for j in range(r):
                motion[MOTION_A + 12 * i + j] = A[i, j]
    return status


@njit(cache=_CACHE)
def measured_acceleration(q_joints, resolution, history, count, measured, period, cutoff):
    """Sec. V-B's measured joint accelerations, as ControllerTick._update_measured_acceleration: the encoder
    angles quantized to their resolution, double differenced over the last three ticks, low-pass filtered.
    Returns (history (3, n), filtered accelerations (n), number of samples in the history)."""
    n = q_joints.shape[0]
    new_history = np.empty((3, n))
    new_history[0:2] = history[1:3]
    for j in range(n):
        new_history[2, j] = np.rint(q_joints[j] / resolution) * resolution if resolution > 0 else q_joints[j]
    count = min(count + 1, 3)
    new_measured = measured.copy()
    if count == 3:
        alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * period)
        for j in range(n):
            raw = (new_history[2, j] - 2 * new_history[1, j] + new_history[0, j]) / (period * period)
            new_measured[j] = measured[j] + alpha * (raw - measured[j])
    return new_history, new_measured, count


# A whole tick for the closed-form force methods ------------------------------------------------------------------

# TickMemory's vector (hosc.control.hybrid_osc.TickMemory.to_vector lays it out).
MEM_Q_HISTORY = 0  # (3, 12), oldest first
MEM_Q_HISTORY_COUNT = 36
MEM_MEASURED_QDD = 37
MEM_PREVIOUS_QDD = 49
MEM_AWAITING = 67
MEM_LATE_TIME = 71
MEM_PLANNED_BEFORE = 75
MEM_REQUIRED_MU_MAX = 79
MEM_FALLBACKS = 80
MEM_TORQUE_LIMITED = 81
MEM_TORQUE_INFEASIBLE = 82
MEM_SATURATED_TICKS = 83
MEM_SATURATION_MAX = 84
MEM_NORMAL_LIMITED = 85
MEMORY_SIZE = 86
# step()'s `layout` argument: where the diagnostics' entries are (MakeDiagnosticsView's order).
D_STATUS = 0
D_NUM_SUPPORT = 1
D_TORQUE_RANK = 2
D_INTERNAL_DIM = 3
D_ALLOCATOR_FALLBACKS = 4
D_MU_USED = 5
D_MU_TRUE = 6
D_LOAD_PROGRESS = 7
D_SATURATION = 8  # the first of 12
D_FORCES = 9  # the first of 12
D_TASK_RANKS = 10  # the first of one per task; residuals and errors follow in blocks of as many
D_QDD = 11  # the first of 18
# Terrains whose normals step() computes.
TERRAIN_FLAT = 0
TERRAIN_STEM = 1
TERRAIN_BOXES = 2
STATUS_NO_SUPPORT = 1
_LARGEST = 1.7976931348623157e308
LATE_FOOT_SEARCH = np.array([0.005, 0.1, 0.03])  # as hosc.control.hybrid_osc's LATE_FOOT_* (checked by a test)


@njit(cache=_CACHE)
def terrain_normal_into(kind, parameters, p, out):
    """The outward normal at the terrain point closest to p (as hosc.model.terrain.Terrain.normals_at); parameters
    as Terrain.kernel_parameters gives them."""
    if kind == TERRAIN_FLAT:
        out[0], out[1], out[2] = 0.0, 0.0, 1.0
    elif kind == TERRAIN_STEM:
        dz = p[2] + parameters[0]
        norm = math.hypot(p[1], dz)
        out[0], out[1], out[2] = 0.0, p[1] / norm, dz / norm
    else:
        # The nearest box: its closest point's direction outside it, its nearest face's normal inside.
        nearest_box_into(parameters, p, np.empty(3), out)


@njit(cache=_CACHE)
def needs_foot_contact(planned, memory):
    """Whether a tick with this plan and memory reads the feet's contact: for a swing foot (its compensation) or
    a foot the plan puts back in support (whether it has touched down)."""
    for i in range(4):
        if planned[i] <= 0.5:
            return True
        if memory[MEM_AWAITING + i] > 0.5 or memory[MEM_PLANNED_BEFORE + i] <= 0.5:
            return True
    return False


@njit(cache=_CACHE)
def step(q_in, v_in, planned, contact, base_ref, foot_ref_in, transition, tau_measured, memory, settings, tree, work):
    """ControllerTick.Step for the closed-form force methods, with no task given by Python: the late feet's search
    for the ground, the kinematics and dynamics, tick(), the effort limits and the next memory, in one call.

    settings: the tick's constants (ControllerTick builds the tuple); tree: the dynamics' parameters
    (hosc.model.dynamics_kernels); work: (out, motion, M, h, positions, jacobians, jdot_v, tau, d, memory_out),
    written. Returns whether the swing legs' joint references in out (OUT_Q_DESIRED...) are this tick's (False:
    a fallback before they were computed, or torque mode).
    """
    (
        task_kinds,
        task_kp,
        task_kd,
        q_nominal,
        hybrid,
        compensation,
        tolerance,
        w_inv_sqrt,
        weighted,
        flat,
        alphas,
        method,
        weighting,
        eq33,
        unloaded_force,
        resolution,
        period,
        cutoff,
        effort_limit,
        fallback_damping,
        excess_tolerance,
        terrain_kind,
        terrain_parameters,
        layout,
    ) = settings
    out, motion, M, h, positions, jacobians, jdot_v, tau, d, memory_out = work
    num_tasks = task_kinds.shape[0]
    memory_out[:] = memory
    d[:] = 0.0
    # A foot the plan puts back in support only counts once it has touched the ground (see ControllerTick.Step).
    support = np.zeros(4, dtype=np.int64)
    foot_ref = foot_ref_in.copy()
    normal = np.empty(3)
    for i in range(4):
        planned_support = planned[i] > 0.5
        awaiting = memory[MEM_AWAITING + i] > 0.5 or (planned_support and memory[MEM_PLANNED_BEFORE + i] <= 0.5)
        awaiting = awaiting and planned_support and contact[i] < 0.5
        late = memory[MEM_LATE_TIME + i] + period if awaiting else 0.0
        memory_out[MEM_AWAITING + i] = 1.0 if awaiting else 0.0
        memory_out[MEM_LATE_TIME + i] = late
        memory_out[MEM_PLANNED_BEFORE + i] = 1.0 if planned_support else 0.0
        support[i] = 1 if planned_support and not awaiting else 0
        if awaiting:
            # Search for the ground: reach further down the longer the foot is late.
            terrain_normal_into(terrain_kind, terrain_parameters, foot_ref[9 * i : 9 * i + 3], normal)
            reach = min(LATE_FOOT_SEARCH[0] + LATE_FOOT_SEARCH[1] * late, LATE_FOOT_SEARCH[2])
            for c in range(3):
                foot_ref[9 * i + c] -= reach * normal[c]
                foot_ref[9 * i + 3 + c] = 0.0
                foot_ref[9 * i + 6 + c] = 0.0
    num_support = support.sum()
    d[layout[D_NUM_SUPPORT]] = num_support
    d[layout[D_ALLOCATOR_FALLBACKS]] = memory[MEM_FALLBACKS]
    references = False
    status = STATUS_OK
    if not (math.isfinite(q_in @ q_in) and math.isfinite(v_in @ v_in)):
        status = STATUS_NOT_FINITE
    elif num_support == 0:
        status = STATUS_NO_SUPPORT
    else:
        q = q_in.copy()
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        for c in range(4):
            q[c] /= norm  # as RobotModel.SetState normalizes it
        mass_matrix_and_bias_into(q, v_in, *tree, M, h)
        feet_kinematics_into(q, v_in, positions, jacobians, jdot_v)
        measured_qdd = memory[MEM_MEASURED_QDD : MEM_MEASURED_QDD + 12].copy()
        if hybrid:
            history, measured_qdd, count = measured_acceleration(
                q[7:],
                resolution,
                memory[MEM_Q_HISTORY : MEM_Q_HISTORY + 36].copy().reshape(3, 12),
                int(memory[MEM_Q_HISTORY_COUNT]),
                measured_qdd,
                period,
                cutoff,
            )
            memory_out[MEM_Q_HISTORY : MEM_Q_HISTORY + 36] = history.ravel()
            memory_out[MEM_Q_HISTORY_COUNT] = count
            memory_out[MEM_MEASURED_QDD : MEM_MEASURED_QDD + 12] = measured_qdd
        true_normals = np.empty((4, 3))
        for i in range(4):
            terrain_normal_into(terrain_kind, terrain_parameters, positions[i], true_normals[i])
        normals = true_normals
        if flat:
            normals = np.zeros((4, 3))
            normals[:, 2] = 1.0
        status = tick(
            q,
            v_in,
            support,
            contact,
            base_ref,
            foot_ref,
            transition,
            M,
            h,
            positions,
            jacobians,
            jdot_v,
            task_kinds,
            task_kp,
            task_kd,
            q_nominal,
            np.zeros((0, 18)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(num_tasks + 1, dtype=np.int64),
            np.zeros(num_tasks),
            hybrid,
            compensation,
            tau_measured,
            measured_qdd,
            memory[MEM_PREVIOUS_QDD : MEM_PREVIOUS_QDD + 18].copy(),
            np.zeros(0),
            tolerance,
            True,
            np.zeros((0, 18)),
            w_inv_sqrt,
            weighted,
            normals,
            true_normals,
            flat,
            alphas,
            True,
            method,
            weighting,
            eq33,
            unloaded_force,
            False,
            np.zeros(0),
            -np.inf,
            out,
            motion,
        )
        references = hybrid
        tasks = layout[D_TASK_RANKS]
        d[tasks : tasks + 3 * num_tasks] = out[OUT_TASKS : OUT_TASKS + 3 * num_tasks]
        d[layout[D_QDD] : layout[D_QDD] + 18] = out[OUT_QDD : OUT_QDD + 18]
        memory_out[MEM_PREVIOUS_QDD : MEM_PREVIOUS_QDD + 18] = out[OUT_QDD : OUT_QDD + 18]
        if status != STATUS_RANK_DEFICIENT:
            d[layout[D_TORQUE_RANK]] = out[OUT_TORQUE_RANK]
            d[layout[D_INTERNAL_DIM]] = out[OUT_INTERNAL_DIM]
            tau_m = motion[MOTION_TAU_M : MOTION_TAU_M + 12]
            if not math.isfinite(tau_m @ tau_m):
                status = STATUS_NOT_FINITE
            else:
                d[layout[D_LOAD_PROGRESS]] = out[OUT_LOAD_PROGRESS]
                d[layout[D_MU_USED]] = out[OUT_MU_USED]
                d[layout[D_MU_TRUE]] = out[OUT_MU_TRUE]
                if num_support >= 2:
                    memory_out[MEM_REQUIRED_MU_MAX] = max(memory[MEM_REQUIRED_MU_MAX], out[OUT_MU_TRUE])
                d[layout[D_FORCES] : layout[D_FORCES] + 12] = out[OUT_FORCES : OUT_FORCES + 12]
    d[layout[D_STATUS]] = status
    if status == STATUS_OK:
        tau[:] = out[OUT_TAU : OUT_TAU + 12]
    else:
        # Joint damping instead, never NaN (numpy.nan_to_num's rates: NaN as 0, infinities as the largest floats).
        for j in range(12):
            rate = v_in[6 + j]
            if math.isnan(rate):
                rate = 0.0
            elif math.isinf(rate):
                rate = _LARGEST if rate > 0 else -_LARGEST
            tau[j] = -fallback_damping * rate
    # The effort limits, as a stage of their own (see ControllerTick.Step).
    saturation = 0.0
    for j in range(12):
        applied = min(max(tau[j], -effort_limit[j]), effort_limit[j])
        clipped = tau[j] - applied
        d[layout[D_SATURATION] + j] = clipped
        saturation = max(saturation, abs(clipped))
        tau[j] = applied
    if saturation > excess_tolerance:
        memory_out[MEM_SATURATED_TICKS] += 1.0
    memory_out[MEM_SATURATION_MAX] = max(memory[MEM_SATURATION_MAX], saturation)
    return references
