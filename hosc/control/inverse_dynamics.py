"""Support-consistent inverse dynamics (Hutter 2012, Sec. III, Eqs. 3-8).

The contact forces are eliminated from the equation of motion (Eq. 1) by a support null-space projection
P with P J_s^T = 0 (Eq. 4), leaving P (M q_dd + b + g) = P S^T tau (Eq. 3). Three projections are
implemented:

- ``osc``: P = S N_s with the dynamically consistent support null space
  N_s = M^-1 (I - J_s^T (J_s M^-1 J_s^T)^-1 J_s M^-1)  (Eq. 5);
- ``qr``: J_s^T = Q [R; 0], P = S_u Q^T with S_u = [0 I] keeping the last n - 3c rows (Eq. 6);
- ``direct``: P = I - J_s^T (J_s M^-1 J_s^T)^-1 J_s M^-1  (Eq. 7).

All three have the row space null(J_s) when J_s has full row rank, so for a dynamically consistent q_dd they
give the same minimum-norm torque (Eq. 8) and the same internal-force space N_P (Sec. III: "the following
sections will be independent of the choice of this null space projection").

The torque is tau_m = (P S^T)^W P (M q_dd + b + g) (Eq. 8) with the weighted pseudo-inverse
(P S^T)^W = W^-1 S P^T (P S^T W^-1 S P^T)^+, which minimizes tau^T W tau; W = I gives the plain
pseudo-inverse. One SVD of P S^T W^-1/2 yields both the pseudo-inverse and the null space N_P of P S^T
(Eq. 20), which the contact force allocator uses.
"""

import dataclasses as dc

import numpy as np
import scipy.linalg

from hosc.linalg import complete_qr, svd

PROJECTIONS = ("osc", "qr", "direct")


@dc.dataclass
class InverseDynamicsResult:
    tau_m: np.ndarray  # motion torque (n - 6), Eq. (8)
    N_P: np.ndarray  # orthonormal basis of the null space of P S^T, (n - 6) x r, Eq. (20)
    P: np.ndarray  # the support null-space projection used
    rank: int  # rank of P S^T


def _lambda_factor(M_cho, J_s):
    """(M^-1 J_s^T, (J_s M^-1 J_s^T)^-1) from a Cholesky factor of M."""
    Minv_JT = scipy.linalg.cho_solve(M_cho, J_s.T)
    Lambda = np.linalg.inv(J_s @ Minv_JT)
    return Minv_JT, Lambda


def SupportProjection(projection: str, M: np.ndarray, J_s: np.ndarray, support_qr=None) -> np.ndarray:
    """The support null-space projection P of Eq. (5), (6) or (7) for the stacked support Jacobian J_s."""
    n = M.shape[0]
    if projection not in PROJECTIONS:
        raise ValueError(f"projection={projection!r} is not allowed; allowed: {', '.join(PROJECTIONS)}")
    m = J_s.shape[0]
    if m == 0:
        # No support: nothing to eliminate.
        return np.eye(n)[6:] if projection == "osc" else np.eye(n)
    if projection == "qr":
        Q, _ = complete_qr(J_s.T) if support_qr is None else support_qr
        return Q[:, m:].T.copy()
    M_cho = scipy.linalg.cho_factor(M)
    Minv_JT, Lambda = _lambda_factor(M_cho, J_s)
    # I - J_s^T Lambda J_s M^-1, written with M^-1 J_s^T to avoid forming M^-1.
    P_dir = np.eye(n) - J_s.T @ Lambda @ Minv_JT.T
    if projection == "direct":
        return P_dir
    # S N_s with N_s = M^-1 P_dir^T ... = M^-1 - M^-1 J^T Lambda J M^-1 (symmetric).
    N_s = scipy.linalg.cho_solve(M_cho, np.eye(n)) - Minv_JT @ Lambda @ Minv_JT.T
    return N_s[6:]


def SolveInverseDynamics(
    *,
    M: np.ndarray,
    h: np.ndarray,
    J_s: np.ndarray,
    qdd: np.ndarray,
    projection: str = "qr",
    torque_weight: np.ndarray | None = None,
    singular_value_tolerance: float = 1e-9,
    support_qr=None,
) -> InverseDynamicsResult:
    """Motion torques tau_m of Eq. (8) and the internal-force null space N_P of Eq. (20).

    Args:
        M: mass matrix (n x n).
        h: b + g, the Coriolis and gravity terms of Eq. (1) (n).
        J_s: stacked support Jacobian (3c x n).
        qdd: desired generalized acceleration (n), consistent with the support (J_s qdd = -J_s_dot v).
        projection: ``osc``, ``qr`` or ``direct`` (Eqs. 5-7).
        torque_weight: diagonal of W (n - 6, positive) for the weighted pseudo-inverse; None for W = I.
        singular_value_tolerance: singular values of P S^T below this times the largest are zero.
        support_qr: (Q, R) of J_s^T = Q [R; 0] if already computed (hosc.linalg.complete_qr).
    """
    P = SupportProjection(projection, M, J_s, support_qr)
    A = P[:, 6:]  # P S^T
    b = P @ (M @ qdd + h)
    if torque_weight is None:
        w_inv_sqrt = None
        A_w = A
    else:
        torque_weight = np.asarray(torque_weight, dtype=float)
        if torque_weight.shape != (A.shape[1],) or np.any(torque_weight <= 0):
            raise ValueError(f"torque_weight must be {A.shape[1]} positive numbers; got {torque_weight!r}")
        w_inv_sqrt = 1.0 / np.sqrt(torque_weight)
        A_w = A * w_inv_sqrt
    U, sigma, Vt = svd(A_w)
    tolerance = singular_value_tolerance * max(sigma[0] if len(sigma) else 0.0, 1.0)
    rank = int(np.sum(sigma > tolerance))
    x = Vt[:rank].T @ ((U[:, :rank].T @ b) / sigma[:rank])
    tau_m = x if w_inv_sqrt is None else w_inv_sqrt * x
    if w_inv_sqrt is None:
        N_P = Vt[rank:].T
    else:
        # The null space of A itself (not of A W^-1/2): orthonormalize W^-1/2 null(A W^-1/2).
        N_P = np.linalg.qr(w_inv_sqrt[:, None] * Vt[rank:].T)[0] if rank < A.shape[1] else Vt[rank:].T
    return InverseDynamicsResult(tau_m=tau_m, N_P=N_P, P=P, rank=rank)
