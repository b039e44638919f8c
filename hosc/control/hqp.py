"""A contact-constrained hierarchical solve beside Algorithm 1: the tick's tasks as priority levels of a
least-squares hierarchy over the accelerations and the contact forces, with the contacts' and the joints' limits
kept at every level.

The variables are x = [q_dd (n); F_s (3c)], F_s the forces the support feet exert on the ground (Eq. 1's sign:
M q_dd + h + J_s^T F_s = S^T tau, so the torques tau = S (M q_dd + h + J_s^T F_s) are affine in x). Every level
keeps

- as equalities (`Equalities`): the support constraints (Eq. 2, the support task's rows), the floating base's rows
  of Eq. (1), and in hybrid mode the position-controlled joints' accelerations (Sec. V, Eqs. 18/19);
- as inequalities (`ContactInequalities`): each support foot presses on the terrain with at least a least normal
  force, within the friction cone at mu (an inscribed polygon), and the torques within the joints' limits.

`Hierarchy` solves the levels one after the other, each in the null space of those above it, kept as an
orthonormal basis Z as hosc.control.task_prioritization keeps it. Where a level's least-squares step (Algorithm 1's
step, with its singular-value tolerance) keeps every inequality, the step is taken as it is: with no inequality
active the solve is Algorithm 1 to rounding. Otherwise a small QP over the null space (DAQP, a dual active-set
solver) finds the level's least-squares optimum within the inequalities. The next levels then keep what this
level reached (its rows' values), which is the hierarchy's meaning: a lower level never costs a higher one.

Where the inequalities cannot all hold together with the equalities, the least violation of them is found first
(in the least-squares sense) and the levels are solved within the limits moved that far; the result says so
(`relaxed`).
"""

import dataclasses as dc

import daqp
import numpy as np

from hosc.control.task_prioritization import LeastNormStep

# A step that misses an inequality by less than this keeps it [the rows' units: N, N m].
FEASIBILITY_TOLERANCE = 1e-9
# An inequality within this of its bound counts as active: DAQP's primal feasibility tolerance (its default).
ACTIVE_TOLERANCE = 1e-6
# The QPs' Hessian is B^T B + REGULARIZATION (1 + |B|^2) I over the null space's coordinates: DAQP needs it
# positive definite, and the level's freedom that its rows leave (null(B)) belongs to the levels below.
REGULARIZATION = 1e-8
# DAQP's exit flags (https://darnstrom.github.io/daqp/parameters): 1 optimal, 2 soft optimal, -1 infeasible,
# -2 cycling, -3 unbounded, -4 iteration limit, -5 nonconvex, -6 initial point infeasible.
_DAQP_OPTIMAL = (1, 2)
_DAQP_INFEASIBLE = -1
_NO_BOUND = -1e30
# The friction cone as the regular polygon inscribed in it, with this many faces: its vertices lie on the cone, so
# a force within it needs at most mu (a four-faced pyramid about the tangents would allow mu sqrt(2)).
FRICTION_FACETS = 8
_FACET_ANGLES = 2 * np.pi * (np.arange(FRICTION_FACETS) + 0.5) / FRICTION_FACETS
_FACET_DIRECTIONS = np.column_stack([np.cos(_FACET_ANGLES), np.sin(_FACET_ANGLES)])  # (faces, 2) about t1, t2
_FACET_DISTANCE = np.cos(np.pi / FRICTION_FACETS)


@dc.dataclass
class LevelReport:
    """What one level did: the rank its rows had in the null space left to it, whether the inequalities bounded
    it (a QP solved it), how many of them were active at its solution, and its rows' residual |A x - b|."""

    rank: int
    bounded: bool
    active: int
    residual: float


@dc.dataclass
class Equalities:
    """Rows that hold at every level: A x = b."""

    A: np.ndarray
    b: np.ndarray


@dc.dataclass
class Inequalities:
    """Rows that hold at every level: G x <= g."""

    G: np.ndarray
    g: np.ndarray


def EquationOfMotionRows(M: np.ndarray, h: np.ndarray, J_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, t) with the generalized forces S^T tau = M q_dd + h + J_s^T F_s = T x + t, x = [q_dd; F_s]."""
    return np.hstack([M, J_s.T]), np.asarray(h, dtype=float)


def ContactInequalities(
    M: np.ndarray,
    h: np.ndarray,
    J_s: np.ndarray,
    frames: np.ndarray,
    *,
    mu: float,
    min_normal_force,
    torque_limit: np.ndarray,
) -> Inequalities:
    """G x <= g for x = [q_dd; F_s]: per support foot (frames c x 3 x 3, columns two tangents and the normal) the
    ground's reaction -F_i presses at least min_normal_force (one number, or one per support foot) along the
    normal and stays within the friction cone at mu (the inscribed polygon of FRICTION_FACETS faces); then
    |tau| <= torque_limit for the torques of Eq. (1)."""
    n = M.shape[0]
    c = frames.shape[0]
    rows = 1 + FRICTION_FACETS
    # Per foot: n . F_i <= -min_normal_force; then for each face, (cos t1 + sin t2) . F_i <= -mu cos(pi / faces)
    # n . F_i, a face of the polygon inscribed in the cone |F_t| <= -mu n . F_i, so the ratio stays within mu in
    # every direction.
    tangents, normals = frames[:, :, :2], frames[:, :, 2]  # (c, 3, 2), (c, 3)
    feet = np.empty((c, rows, 3))
    feet[:, 0] = normals
    feet[:, 1:] = np.einsum("fk,cjk->cfj", _FACET_DIRECTIONS, tangents) + (_FACET_DISTANCE * mu) * normals[:, None]
    T, t = EquationOfMotionRows(M, h, J_s)
    G = np.zeros((c * rows + 2 * (n - 6), n + 3 * c))
    for i in range(c):
        G[i * rows : (i + 1) * rows, n + 3 * i : n + 3 * i + 3] = feet[i]
    G[c * rows : c * rows + n - 6] = T[6:]
    G[c * rows + n - 6 :] = -T[6:]
    bounds = np.zeros((c, rows))
    bounds[:, 0] = -np.broadcast_to(np.asarray(min_normal_force, dtype=float), (c,))
    limit = np.asarray(torque_limit, dtype=float)
    g = np.concatenate([bounds.ravel(), limit - t[6:], limit + t[6:]])
    return Inequalities(G, g)


def BaseEquationRows(M: np.ndarray, h: np.ndarray, J_s: np.ndarray) -> Equalities:
    """The floating base's rows of Eq. (1), which no torque acts on: [M q_dd + h + J_s^T F_s]_base = 0."""
    T, t = EquationOfMotionRows(M, h, J_s)
    return Equalities(T[:6], -t[:6])


def Torques(M: np.ndarray, h: np.ndarray, J_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """tau = S (M q_dd + h + J_s^T F_s) for x = [q_dd; F_s]."""
    T, t = EquationOfMotionRows(M, h, J_s)
    return T[6:] @ x + t[6:]


class Hierarchy:
    """The levels of one solve, added in priority order (Level), over the equalities and inequalities that hold at
    every level. x is the solution so far: the whole solution once the last level is in.

    active: the inequalities' active set to start each QP from (a bool per row, from the last tick), or None.
    """

    def __init__(
        self,
        equalities: Equalities,
        inequalities: Inequalities,
        *,
        tolerance: float = 1e-6,
        active: np.ndarray | None = None,
    ):
        self.tolerance = tolerance
        self.G, self.g = inequalities.G, inequalities.g.copy()
        self.active = np.zeros(len(self.g), dtype=bool) if active is None else np.asarray(active, dtype=bool).copy()
        N = self.G.shape[1]
        self.reports: list[LevelReport] = []
        self.relaxed = False  # the inequalities could not all hold; they were moved by their least violation
        self.qp_failures = 0  # QPs that ended otherwise than optimal (the level's least-squares step was taken)
        self.x = np.zeros(N)
        self.Z = np.eye(N)
        if equalities.A.shape[0]:
            z, self.Z, _ = LeastNormStep(equalities.A, equalities.b, self.tolerance)
            self.x = z

    def ActiveCount(self) -> int:
        """The inequalities active at x: within ACTIVE_TOLERANCE of their bounds."""
        return int(np.count_nonzero(self._violation(self.x) >= -ACTIVE_TOLERANCE))

    def _violation(self, x: np.ndarray) -> np.ndarray:
        return self.G @ x - self.g

    def Level(self, A: np.ndarray, b: np.ndarray) -> LevelReport:
        """Adds the level A x = b (met as far as the levels above and the inequalities let it)."""
        Z = self.Z
        if Z.shape[1] == 0:
            r = A @ self.x - b
            report = LevelReport(0, False, self.ActiveCount(), float(np.sqrt(r @ r)))
            self.reports.append(report)
            return report
        B = A @ Z
        e = b - A @ self.x
        z, null_basis, rank = LeastNormStep(B, e, self.tolerance)
        bounded = False
        if self._violation(self.x + Z @ z).max(initial=0.0) > FEASIBILITY_TOLERANCE:
            # Algorithm 1's step leaves the inequalities. Its rows' values may still be reached at another point
            # of the freedom they leave (the levels below choose among those): the nearest such point, if any.
            GZ = self.G @ Z
            GZN = np.ascontiguousarray(GZ @ null_basis)
            room = self.g - self.G @ self.x - GZ @ z
            k = null_basis.shape[1]
            u, flag, multipliers = _solve_qp(np.eye(k), np.zeros(k), GZN, room, self.active)
            if flag in _DAQP_OPTIMAL:
                z = z + null_basis @ u
                self.active = multipliers > 0.0
            else:
                bounded = True
                z = self._bounded_step(B, e, GZ)
        self.x = self.x + Z @ z
        self.Z = Z @ null_basis
        r = A @ self.x - b
        report = LevelReport(rank, bounded, self.ActiveCount(), float(np.sqrt(r @ r)))
        self.reports.append(report)
        return report

    def _bounded_step(self, B: np.ndarray, e: np.ndarray, GZ: np.ndarray) -> np.ndarray:
        """The least-squares z of B z = e with G (x + Z z) <= g, by a QP; where the inequalities cannot hold in
        x's affine set, they are moved by their least violation first. The zero step if the QP fails."""
        m = B.shape[1]
        H = B.T @ B
        H[np.diag_indices(m)] += REGULARIZATION * (1.0 + np.trace(H))
        f = -B.T @ e
        GZ = np.ascontiguousarray(GZ)
        for _ in range(2):
            room = self.g - self.G @ self.x
            z, flag, multipliers = _solve_qp(H, f, GZ, room, self.active)
            if flag in _DAQP_OPTIMAL:
                self.active = multipliers > 0.0
                return z
            if flag != _DAQP_INFEASIBLE or self.relaxed:
                break
            self._relax(GZ, room)
        self.qp_failures += 1
        return np.zeros(m)

    def _relax(self, GZ: np.ndarray, room: np.ndarray) -> None:
        """Moves the inequalities' bounds by their least violation in x's affine set (least squares over (z, s)
        with GZ z - s <= room), and x to where it is reached."""
        m, k = GZ.shape[1], len(room)
        H = np.eye(m + k)
        H[:m, :m] *= REGULARIZATION
        zs, flag, _ = _solve_qp(H, np.zeros(m + k), np.hstack([GZ, -np.eye(k)]), room, np.zeros(k, dtype=bool))
        if flag not in _DAQP_OPTIMAL:
            self.qp_failures += 1
            zs = np.zeros(m + k)
        self.x = self.x + self.Z @ zs[:m]
        self.g = self.g + np.maximum(self._violation(self.x), 0.0)
        self.relaxed = True


def _solve_qp(H, f, A, upper, active):
    """DAQP on min 1/2 z^T H z + f^T z with A z <= upper, started from the active set `active`."""
    sense = np.where(active, 1, 0).astype(np.int32)
    lower = np.full(len(upper), _NO_BOUND)
    z, _, flag, info = daqp.solve(
        np.ascontiguousarray(H),
        np.ascontiguousarray(f),
        np.ascontiguousarray(A),
        np.ascontiguousarray(upper),
        lower,
        sense,
    )
    return np.asarray(z), flag, np.asarray(info["lam"])
