"""Sec. VI's closed forms in numpy (Hutter 2012, Eqs. 20-29, 33): the contact frames, the required friction, the
motion forces F_sm and the internal force map A (Eqs. 21-23), the least total force (26) and the least tangential
force (29) with its geometric and load-adapted weights, a support foot unloaded (Eq. 33's three-leg distributions),
and the quasi-static friction a stance needs (for planning).

The allocator (hosc.forces.contact_forces) computes with these; the compiled tick computes the same in
hosc.forces.force_kernels, and the tests hold the two to each other (these are the references).
"""

import math

import numpy as np
import scipy.linalg

from hosc.forces import force_kernels
from hosc.forces.force_kernels import LOAD_WEIGHT_FLOOR
from hosc.linalg import complete_qr, solve_upper_triangular, svd


def ContactFrames(normals: np.ndarray) -> np.ndarray:
    """Rotations R_i (c x 3 x 3) whose columns are two tangents t_i and the unit normal n_i (the compiled tick's
    force_kernels.contact_frames, after a check that every normal is a direction)."""
    normals = np.ascontiguousarray(normals, dtype=float).reshape(-1, 3)
    for i, (nx, ny, nz) in enumerate(normals.tolist()):
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not math.isfinite(norm) or norm < 1e-9:
            raise ValueError(
                f"contact normal {[nx, ny, nz]} of support foot {i} is not a direction; "
                "every support foot needs a normal"
            )
    return force_kernels.contact_frames(normals)


def RequiredFriction(
    F_s: np.ndarray, normals: np.ndarray | None = None, *, frames=None, unloaded_below: float = 0.0
) -> np.ndarray:
    """|f_t| / f_n of each foot's reaction f = -F_s about its normal; inf where the foot pulls.

    Feet whose force is smaller than unloaded_below [N] (a foot being unloaded before lift-off, whose ratio
    is meaningless) get 0.
    """
    f = -np.asarray(F_s).reshape(-1, 3)
    frames = ContactFrames(normals) if frames is None else frames
    g = np.einsum("cji,cj->ci", frames, f).tolist()  # R_i^T f_i per foot
    ratio = np.empty(len(g))
    # Per-foot float arithmetic: numpy.where and errstate cost more than the four ratios themselves.
    for i, (gx, gy, gz) in enumerate(g):
        magnitude = math.sqrt(gx * gx + gy * gy + gz * gz)
        if unloaded_below > 0 and magnitude < unloaded_below:
            ratio[i] = 0.0
        elif gz > 1e-9:
            ratio[i] = math.sqrt(gx * gx + gy * gy) / gz
        else:
            ratio[i] = math.inf
    return ratio


def MotionForces(*, M, h, J_s, qdd, tau_m, N_P, support_qr=None):
    """(F_sm, A) of Eqs. (23) and (21): one application of (J_s^T)^+ to [S^T tau_m - (M qdd + h), S^T N_P].

    With support_qr = (Q, R) of J_s^T = Q [R; 0] and J_s of full row rank, (J_s^T)^+ = R^-1 Q_1^T.
    """
    n = M.shape[0]
    rhs = np.zeros((n, 1 + N_P.shape[1]))
    rhs[:, 0] = -(M @ qdd + h)
    rhs[6:, 0] += tau_m
    rhs[6:, 1:] = N_P
    m = J_s.shape[0]
    if support_qr is not None:
        Q, R = support_qr
        diagonal = np.abs(np.diag(R))
        if diagonal.min() > 1e-9 * max(diagonal.max(), 1.0):
            solution = solve_upper_triangular(R, Q[:, :m].T @ rhs)
            return solution[:, 0], solution[:, 1:]
    solution = np.linalg.lstsq(J_s.T, rhs, rcond=None)[0]
    return solution[:, 0], solution[:, 1:]


def _least_squares(matrix, target, rcond=1e-9):
    """argmin |matrix x - target|, by the normal equations when matrix has well-conditioned full column rank.

    A Cholesky solve of the small normal equations costs a few microseconds against about 30 for
    numpy.linalg.lstsq; when the Gram matrix is near singular, lstsq's minimum-norm solution is used.
    """
    gram = matrix.T @ matrix
    if gram.size:
        try:
            factor = scipy.linalg.cho_factor(gram, check_finite=False)
            diagonal = np.abs(np.diag(factor[0]))
            if diagonal.min() > np.sqrt(rcond) * max(diagonal.max(), 1e-12):
                return scipy.linalg.cho_solve(factor, matrix.T @ target, check_finite=False)
        except np.linalg.LinAlgError:
            pass
    return np.linalg.lstsq(matrix, target, rcond=rcond)[0]


def TangentialSelection(frames: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    """D^T = blockdiag(alpha_i t_i^T) (2c x 3c), Eq. (28)."""
    c = len(frames)
    D_T = np.zeros((2 * c, 3 * c))
    for i, (R, alpha) in enumerate(zip(frames, alphas, strict=True)):
        D_T[2 * i : 2 * i + 2, 3 * i : 3 * i + 3] = alpha * R[:, :2].T
    return D_T


def _tangential_then_total(B, b, A, F, tolerance=1e-9):
    """argmin |B x + b| and, among the minimizers, the x of least total force |F + A x|.

    On flat ground with four feet the tangential forces alone do not fix the internal forces (one internal
    mode only redistributes normal forces), and Eq. (29)'s pseudo-inverse would pick that mode by the size of
    tau_0, which has no physical meaning and can ask a lightly loaded foot to pull. The second objective is
    Eq. (26)'s least total force, so (29) reduces to (26) in the directions that (29) leaves free.
    """
    U, sigma, Vt = svd(B)
    rank = int(np.count_nonzero(sigma > tolerance * max(sigma[0] if len(sigma) else 0.0, 1.0)))
    x = -(Vt[:rank].T @ ((U[:, :rank].T @ b) / sigma[:rank]))
    if rank < B.shape[1]:
        Z = Vt[rank:].T
        x = x - Z @ _least_squares(A @ Z, F + A @ x)
    return x


def LoadWeights(normal_forces: np.ndarray, alphas: np.ndarray, *, unloaded=None) -> np.ndarray:
    """Eq. (28)'s geometric weights adapted to the loads: alpha_i n_mean / max(n_i, LOAD_WEIGHT_FLOOR n_mean).

    With alpha_i = 1 / n_i the cost |D^T F|^2 of (29) becomes sum_i (|t_i^T f_i| / n_i)^2, the sum of the
    squared friction ratios at the given normal forces n_i, so a second (29) with these weights moves
    tangential force from lightly to heavily loaded feet: a closed-form step towards Eq. (30). The floor keeps
    the weights finite for a foot that carries little. The unloaded feet (a foot's index or several) keep their
    weights (they carry nothing either way); so does every foot when the support carries no net normal force.
    """
    n = np.asarray(normal_forces, dtype=float)
    loaded = np.ones(len(n), dtype=bool)
    if unloaded is not None:
        loaded[np.asarray(unloaded, dtype=int)] = False
    mean = float(n[loaded].mean()) if loaded.any() else 0.0
    weights = np.array(alphas, dtype=float)
    if not mean > 0.0:
        return weights
    weights[loaded] *= mean / np.maximum(n[loaded], LOAD_WEIGHT_FLOOR * mean)
    return weights


def _weighted_min_tangential(F_sm, A, frames, alphas, unloaded, weighting):
    """tau_0 of Eq. (29), and the weights alpha_i it used in the end; with `unloaded` (a tuple of support feet),
    subject to those feet carrying no force (Eq. 33's distributions F^{i} and F^{j} within the support).

    Directions that (29) leaves free are set by least total force (see _tangential_then_total).
    weighting: `fixed` uses `alphas` as given; `load` solves once with them, then again with the weights
    LoadWeights() derives from that solution's normal forces.
    """
    tau_0 = _min_tangential(F_sm, A, frames, alphas, unloaded)
    if weighting == "fixed":
        return tau_0, alphas
    F_s = F_sm + A @ tau_0
    normal_forces = -np.einsum("ci,ci->c", frames[:, :, 2], F_s.reshape(-1, 3))
    alphas = LoadWeights(normal_forces, alphas, unloaded=unloaded)
    return _min_tangential(F_sm, A, frames, alphas, unloaded), alphas


def _unloaded_parametrization(F_sm, A, unloaded):
    """tau_0 = particular + Z w: every tau_0 with which the feet `unloaded` (a tuple of support feet) carry no force
    (F_sm,k + A_k tau_0 = 0), the least-norm one and a basis Z of the rest (r x 0 when there is none)."""
    rows = np.concatenate([np.arange(3 * k, 3 * k + 3) for k in unloaded])
    C, d = A[rows], -F_sm[rows]
    if C.shape[1] <= C.shape[0]:
        # Not independent where the feet left can squeeze each other (two of three, a diagonal pair of four).
        U, sigma, Vt = np.linalg.svd(C)
        rank = int(np.sum(sigma > 1e-9 * max(sigma[0], 1.0)))
        return Vt[:rank].T @ ((U[:, :rank].T @ d) / sigma[:rank]), Vt[rank:].T
    # Both from one QR of C^T = Q [R; 0].
    Q, R = complete_qr(C.T)
    diagonal = np.abs(np.diag(R))
    if diagonal.min() <= 1e-9 * max(diagonal.max(), 1.0):
        _, sigma, Vt = np.linalg.svd(C)
        return np.linalg.lstsq(C, d, rcond=None)[0], Vt[int(np.sum(sigma > 1e-9 * max(sigma[0], 1.0))) :].T
    return Q[:, : C.shape[0]] @ solve_upper_triangular(R, d, transpose=True), Q[:, C.shape[0] :]


def _min_tangential(F_sm, A, frames, alphas, unloaded):
    D_T = TangentialSelection(frames, alphas)
    if unloaded is None:
        return _tangential_then_total(D_T @ A, D_T @ F_sm, A, F_sm)
    particular, Z = _unloaded_parametrization(F_sm, A, unloaded)
    if Z.shape[1] == 0:
        return particular
    F_particular = F_sm + A @ particular
    w = _tangential_then_total(D_T @ A @ Z, D_T @ F_particular, A @ Z, F_particular)
    return particular + Z @ w


def SupportTransitionWeights(x: float) -> tuple[float, float, float]:
    """Weights (w_4, w_i, w_j) of Eq. (33): F_desired = w_4 F^{4} + w_i F^{i} + w_j F^{j}; they sum to one
    (force_kernels.support_transition_weights, which the compiled tick uses too)."""
    return force_kernels.support_transition_weights(float(x))


def StaticTangentialFriction(
    contacts: np.ndarray, normals: np.ndarray, cog_xy: np.ndarray, alphas=None, weighting: str = "fixed"
) -> np.ndarray:
    """Friction that Eq. (29) needs when the robot stands still with its CoG above each of the points cog_xy.

    The quasi-static version of min_tangential, for planning: the ground's reactions f_i on the c feet at
    `contacts` (c x 3) carry the weight, sum f_i = W e_z and sum p_i x f_i = c x W e_z, and among those the
    internal forces (the null space N of that 6 x 3c map E) minimize the weighted tangential force
    |D^T f|^2 of Eq. (28): f = (I - N (D^T N)^+ D^T) E^+ [e_z; c x e_z] per unit weight. The moment does not
    depend on the CoG's height, so only its horizontal position enters. As the right-hand side is linear in
    the CoG, one matrix gives f for all k points at once; weighting `load` (LoadWeights, as the controller's
    controller.foot_weighting) takes a second solve per point. Joint torque limits are not modelled here.

    Returns the largest |t_i^T f_i| / (n_i^T f_i) over the feet for each of the k points (k); inf where a
    foot would have to pull. Eq. (30)'s optimum (without torque limits) is at most this figure.
    """
    contacts = np.asarray(contacts, dtype=float).reshape(-1, 3)
    c = len(contacts)
    frames = ContactFrames(normals)
    alphas = np.ones(c) if alphas is None else np.asarray(alphas, dtype=float)
    E = np.zeros((6, 3 * c))
    for i, p in enumerate(contacts):
        E[0:3, 3 * i : 3 * i + 3] = np.eye(3)
        E[3:6, 3 * i : 3 * i + 3] = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    E_pinv = np.linalg.pinv(E)
    N = scipy.linalg.null_space(E)

    def reactions(alphas):
        """The map from the right-hand side [e_z; c x e_z] to the reactions f (3c x 6)."""
        if not N.size:
            return E_pinv
        D_T = TangentialSelection(frames, alphas)
        return (np.eye(3 * c) - N @ np.linalg.pinv(D_T @ N) @ D_T) @ E_pinv

    cog_xy = np.asarray(cog_xy, dtype=float).reshape(-1, 2)
    b = np.zeros((len(cog_xy), 6))
    b[:, 2] = 1.0
    b[:, 3], b[:, 4] = cog_xy[:, 1], -cog_xy[:, 0]
    g = np.einsum("cji,kcj->kci", frames, (b @ reactions(alphas).T).reshape(-1, c, 3))  # R_i^T f_i per foot
    if weighting == "load":
        for k in range(len(b)):
            f = reactions(LoadWeights(g[k, :, 2], alphas)) @ b[k]
            g[k] = np.einsum("cji,cj->ci", frames, f.reshape(c, 3))
    normal = g[..., 2]
    tangential = np.hypot(g[..., 0], g[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(normal > 1e-9, tangential / normal, np.inf)
    return ratio.max(axis=1)


def ProjectedProgress(r_b: np.ndarray, r_0: np.ndarray, r_1: np.ndarray) -> float:
    """x = (r_b - r_0) . n_01 / ((r_1 - r_0) . n_01), the base's progress between way-points (Sec. VII-D2)
    (force_kernels.projected_progress, which the compiled tick uses too)."""
    return force_kernels.projected_progress(*(np.asarray(r, dtype=float) for r in (r_b, r_0, r_1)))
