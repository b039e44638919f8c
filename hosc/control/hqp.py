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
(`relaxed`). The rows an Inequalities marks `soft` (the joints' torque limits, which the actuators' effort limits
enforce anyway) are moved first, with the others (the contacts') kept; only where those cannot hold by themselves
are all moved.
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
# Where DAQP fails on the regularized Hessian though the level's QP is feasible (its zero step is: a degenerate
# vertex, such as a foot at its least normal force on two faces of its friction polygon, with the regularization's
# condition number near 1 / REGULARIZATION), the QP is solved again on B^T B itself by DAQP's proximal-point
# iterations with this weight (https://darnstrom.github.io/daqp/parameters, eps_prox): on such QPs recorded from
# RoughWalk, 46 of 46 solve so, against 9 of 46 with the regularized Hessian and a cold start.
PROXIMAL_WEIGHT = 1e-3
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
    """Rows that hold at every level: G x <= g. soft: a bool per row, the rows moved first where they cannot all
    hold (None: none)."""

    G: np.ndarray
    g: np.ndarray
    soft: np.ndarray | None = None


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
    torque_joints: np.ndarray | None = None,
) -> Inequalities:
    """G x <= g for x = [q_dd; F_s]: per support foot (frames c x 3 x 3, columns two tangents and the normal) the
    ground's reaction -F_i presses at least min_normal_force (one number, or one per support foot) along the
    normal and stays within the friction cone at mu (the inscribed polygon of FRICTION_FACETS faces); then
    |tau| <= torque_limit for the torques of Eq. (1) of the joints `torque_joints` (indices; None: all), the soft
    rows. In hybrid mode those are the torque-controlled joints: a position-controlled swing joint's torque is its
    actuator's position loop's, its acceleration an equality."""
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
    joints = np.arange(n - 6) if torque_joints is None else np.asarray(torque_joints, dtype=np.int64)
    k = len(joints)
    G = np.zeros((c * rows + 2 * k, n + 3 * c))
    for i in range(c):
        G[i * rows : (i + 1) * rows, n + 3 * i : n + 3 * i + 3] = feet[i]
    G[c * rows : c * rows + k] = T[6 + joints]
    G[c * rows + k :] = -T[6 + joints]
    bounds = np.zeros((c, rows))
    bounds[:, 0] = -np.broadcast_to(np.asarray(min_normal_force, dtype=float), (c,))
    limit = np.asarray(torque_limit, dtype=float)[joints]
    g = np.concatenate([bounds.ravel(), limit - t[6 + joints], limit + t[6 + joints]])
    soft = np.zeros(len(g), dtype=bool)
    soft[c * rows :] = True
    return Inequalities(G, g, soft)


def BaseEquationRows(M: np.ndarray, h: np.ndarray, J_s: np.ndarray) -> Equalities:
    """The floating base's rows of Eq. (1), which no torque acts on: [M q_dd + h + J_s^T F_s]_base = 0."""
    T, t = EquationOfMotionRows(M, h, J_s)
    return Equalities(T[:6], -t[:6])


def LevelStep(A, b, x, Z, G, g, tolerance, active_tolerance):
    """Algorithm 1's step for the level A x = b in the coordinates of the null-space basis Z, and what the level's
    QPs need if it leaves the inequalities G x <= g: (z, null(B)'s basis, B's rank, B = A Z, e = b - A x, G Z,
    the room g - G x, the step's worst violation (0 if none), x + Z z, Z null(B), |A (x + Z z) - b|, the number of
    inequalities within active_tolerance of their bounds at x + Z z). hosc.control.hqp_kernels.level_step is the
    same, compiled."""
    B = A @ Z
    e = b - A @ x
    z, null_basis, rank = LeastNormStep(B, e, tolerance)
    GZ = G @ Z
    room = g - G @ x
    excess = GZ @ z - room
    x_next = x + Z @ z
    r = A @ x_next - b
    active = int(np.count_nonzero(excess >= -active_tolerance))
    return z, null_basis, rank, B, e, GZ, room, excess.max(initial=0.0), x_next, Z @ null_basis, np.sqrt(r @ r), active


def Torques(M: np.ndarray, h: np.ndarray, J_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """tau = S (M q_dd + h + J_s^T F_s) for x = [q_dd; F_s]."""
    T, t = EquationOfMotionRows(M, h, J_s)
    return T[6:] @ x + t[6:]


class Hierarchy:
    """The levels of one solve, added in priority order (Level), over the equalities and inequalities that hold at
    every level. x is the solution so far: the whole solution once the last level is in.

    active: the inequalities' active set to start each QP from (a bool per row, from the last tick), or None.
    step: LevelStep, or its compiled equal (hosc.control.hqp_kernels.level_step).
    """

    def __init__(
        self,
        equalities: Equalities,
        inequalities: Inequalities,
        *,
        tolerance: float = 1e-6,
        active: np.ndarray | None = None,
        step=LevelStep,
    ):
        self.tolerance = tolerance
        self._step = step
        self.G, self.g = inequalities.G, inequalities.g.copy()
        soft = inequalities.soft
        self.soft = np.zeros(len(self.g), dtype=bool) if soft is None else np.asarray(soft, dtype=bool)
        self.active = np.zeros(len(self.g), dtype=bool) if active is None else np.asarray(active, dtype=bool).copy()
        N = self.G.shape[1]
        self.reports: list[LevelReport] = []
        self.relaxed = False  # the inequalities could not all hold; they were moved by their least violation
        self.relaxed_hard = False  # ... and the soft rows' alone was not enough: every row was moved
        self.qp_failures = 0  # QPs that ended otherwise than optimal (the level's least-squares step was taken)
        self.x = np.zeros(N)
        self.Z = np.eye(N)
        if equalities.A.shape[0]:
            self.x, self.Z = self._step(
                equalities.A, equalities.b, self.x, self.Z, self.G, self.g, tolerance, ACTIVE_TOLERANCE
            )[8:10]

    @property
    def relaxation(self) -> int:
        """What the limits did this solve: 0 held, 1 the soft rows were moved, 2 every row was (the diagnostics'
        hqp_relaxed)."""
        return 2 if self.relaxed_hard else int(self.relaxed)

    @property
    def bounded(self) -> bool:
        """Whether a QP bounded some level."""
        return any(report.bounded for report in self.reports)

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
        step = self._step(A, b, self.x, Z, self.G, self.g, self.tolerance, ACTIVE_TOLERANCE)
        z, null_basis, rank, B, e, GZ, room, worst, x, Z_next, residual, active = step
        bounded = False
        if worst > FEASIBILITY_TOLERANCE:
            # Algorithm 1's step leaves the inequalities. Its rows' values may still be reached at another point
            # of the freedom they leave (the levels below choose among those): the nearest such point, if any.
            k = null_basis.shape[1]
            flag = _DAQP_INFEASIBLE  # with no freedom left (k = 0), the step is the only point
            if k:
                GZN = np.ascontiguousarray(GZ @ null_basis)
                u, flag, multipliers = _solve_qp(np.eye(k), np.zeros(k), GZN, room - GZ @ z, self.active)
            if flag in _DAQP_OPTIMAL:
                z = z + null_basis @ u
                self.active = multipliers > 0.0
            else:
                bounded = True
                z = self._bounded_step(B, e, GZ)
            x = self.x + Z @ z
            r = A @ x - b
            residual = np.sqrt(r @ r)
            active = int(np.count_nonzero(self._violation(x) >= -ACTIVE_TOLERANCE))
        self.x, self.Z = x, Z_next
        report = LevelReport(rank, bounded, active, float(residual))
        self.reports.append(report)
        return report

    def _bounded_step(self, B: np.ndarray, e: np.ndarray, GZ: np.ndarray) -> np.ndarray:
        """The least-squares z of B z = e with G (x + Z z) <= g, by a QP; where the inequalities cannot hold in
        x's affine set, they are moved by their least violation first. The zero step if the QP fails."""
        m = B.shape[1]
        H = B.T @ B
        f = -B.T @ e
        GZ = np.ascontiguousarray(GZ)
        for _ in range(2):
            room = self.g - self.G @ self.x
            z, flag, multipliers = _solve_semidefinite_qp(H, f, GZ, room, self.active, 1.0 + np.trace(H))
            if flag in _DAQP_OPTIMAL:
                self.active = multipliers > 0.0
                return z
            # Infeasible where x itself keeps the inequalities is DAQP's failure, not the limits'.
            if flag != _DAQP_INFEASIBLE or self.relaxed or room.min(initial=0.0) >= -ACTIVE_TOLERANCE:
                break
            # x moves by Z dz to where the moved limits hold, and the level's rows ask e - B dz from there.
            f = -B.T @ (e - B @ self._relax(GZ, room))
        self.qp_failures += 1
        return np.zeros(m)

    def _relax(self, GZ: np.ndarray, room: np.ndarray) -> np.ndarray:
        """Moves the inequalities' bounds by their least violation in x's affine set (least squares over (z, s)
        with GZ z - s <= room), and x to where it is reached, by Z dz: the soft rows' alone with the others kept
        where that can be met, else every row's. Returns dz."""
        m = GZ.shape[1]
        zs = None
        for rows in (self.soft, np.ones(len(room), dtype=bool)):
            k = int(np.count_nonzero(rows))
            if k == 0:
                continue
            slack = np.zeros((len(room), k))
            slack[np.flatnonzero(rows), np.arange(k)] = -1.0
            H = np.zeros((m + k, m + k))
            H[m:, m:] = np.eye(k)
            solution, flag, _ = _solve_semidefinite_qp(
                H, np.zeros(m + k), np.hstack([GZ, slack]), room, np.zeros(len(room), dtype=bool), 1.0
            )
            if flag in _DAQP_OPTIMAL:
                zs = solution
                self.relaxed_hard = bool(rows.all() and not self.soft.all())
                break
        if zs is None:
            self.qp_failures += 1
            zs = np.zeros(m)
        self.x = self.x + self.Z @ zs[:m]
        self.g = self.g + np.maximum(self._violation(self.x), 0.0)
        self.relaxed = True
        return zs[:m]


def _solve_semidefinite_qp(H, f, A, upper, active, scale):
    """min 1/2 z^T H z + f^T z with A z <= upper for H positive semidefinite: DAQP on H + REGULARIZATION scale I
    from the active set `active`, and where that does not end optimal, on H by proximal-point iterations
    (PROXIMAL_WEIGHT) from a cold start."""
    regularized = H.copy()
    regularized[np.diag_indices(len(f))] += REGULARIZATION * scale
    z, flag, multipliers = _solve_qp(regularized, f, A, upper, active)
    if flag not in _DAQP_OPTIMAL:
        z, flag, multipliers = _solve_qp(H, f, A, upper, np.zeros(len(upper), dtype=bool), PROXIMAL_WEIGHT)
    return z, flag, multipliers


def _solve_qp(H, f, A, upper, active, proximal_weight=None):
    """DAQP on min 1/2 z^T H z + f^T z with A z <= upper, started from the active set `active` (with
    proximal_weight: by its proximal-point iterations, for a semidefinite H)."""
    sense = np.where(active, 1, 0).astype(np.int32)
    lower = np.full(len(upper), _NO_BOUND)
    z, _, flag, info = daqp.solve(
        np.ascontiguousarray(H),
        np.ascontiguousarray(f),
        np.ascontiguousarray(A),
        np.ascontiguousarray(upper),
        lower,
        sense,
        **({} if proximal_weight is None else {"eps_prox": proximal_weight}),
    )
    return np.asarray(z), flag, np.asarray(info["lam"])
