"""M(q) and b(q, v) + g(q) of Eq. (1) as compiled code (numba), for the compiled controller tick.

Through Drake the tick's dynamics terms are four Python-level calls (SetPositionsAndVelocities, CalcMassMatrix,
CalcBiasTerm, CalcGravityGeneralizedForces): measured about 17 us a tick on an idle machine and about 47 us inside
FlatWalk, where the calls between the simulator's own work find cold caches; this kernel takes about 6 us. It
computes them from the robot's parameters as the controller's own MultibodyPlant context holds them (so a mass
mismatch set there is kept), for any floating-base tree of revolute and weld joints, with Drake's conventions:
generalized velocities v = [w_WB (world), v_WBo (world), joint rates], the actuators' reflected inertia on M's
diagonal, and h = b + g = CalcBiasTerm - CalcGravityGeneralizedForces. tests/model/test_dynamics_kernels.py compares
both with Drake's on sampled states.

The method: each body's spatial Jacobian J_i (6 x nv, about its centre of mass, in the world frame) and bias
acceleration Jdot_i v, with which M = sum_i J_i^T diag(I_i, m_i 1) J_i and h = sum_i J_i^T [I_i alpha_i +
w_i x I_i w_i; m_i (a_i - g)]. A body's Jacobian has at most 6 + 3 nonzero columns here (base and its leg's
joints), so each term is small.
"""

import collections
import dataclasses as dc
import math

import numpy as np
from numba import njit
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JointIndex

from hosc.compiled_linalg import rotation_from_wxyz


@dc.dataclass(frozen=True)
class TreeParameters:
    """The arrays the kernel takes, one row per moving body (the floating base first, then each body after its
    parent); welded bodies are merged into the body they are welded to."""

    parent: np.ndarray  # (L,) index of the parent row; -1 for the base
    q_index: np.ndarray  # (L,) the joint's position index in q; -1 for the base
    v_index: np.ndarray  # (L,) the joint's velocity index in v; -1 for the base
    R_PJ: np.ndarray  # (L, 3, 3) the joint's frame on the parent, in the parent body's frame
    p_PJ: np.ndarray  # (L, 3)
    axis: np.ndarray  # (L, 3) the joint's axis in that frame (and in its frame on the child)
    R_JC: np.ndarray  # (L, 3, 3) the child body's frame in the joint's frame on the child
    p_JC: np.ndarray  # (L, 3)
    mass: np.ndarray  # (L,) [kg]
    com: np.ndarray  # (L, 3) centre of mass in the body's frame [m]
    inertia: np.ndarray  # (L, 3, 3) rotational inertia about the centre of mass, in the body's frame [kg m^2]
    path: np.ndarray  # (L, D) the rows of the joints from the base to each body (the body's own last), -1 padded
    reflected_inertia: np.ndarray  # (nv,) added to M's diagonal
    gravity: np.ndarray  # (3,) [m/s^2]

    def arrays(self) -> "TreeArrays":
        """The kernel's parameter argument."""
        return TreeArrays(*(getattr(self, name) for name in TreeArrays._fields))


# The robot's parameters as mass_matrix_and_bias_into takes them: TreeParameters' fields, by name.
TreeArrays = collections.namedtuple("TreeArrays", [field.name for field in dc.fields(TreeParameters)])


def MakeTreeParameters(plant, context) -> TreeParameters:
    """The parameters of `plant` (finalized, one quaternion floating base, revolute and weld joints) as set in
    `context`. Raises ValueError for any other joint type."""
    joints = [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]
    floating = [j for j in joints if j.type_name() == "quaternion_floating"]
    if len(floating) != 1 or plant.num_velocities() != 6 + sum(j.num_velocities() for j in joints if j not in floating):
        raise ValueError("MakeTreeParameters needs exactly one quaternion floating base")
    for joint in joints:
        if joint.type_name() not in ("quaternion_floating", "revolute", "weld"):
            raise ValueError(f"joint {joint.name()!r} of type {joint.type_name()!r} is not supported")
    base = floating[0].child_body()
    if floating[0].velocity_start() != 0 or floating[0].position_start() != 0:
        raise ValueError("the floating base's coordinates must come first in q and v")
    children: dict = {}
    for joint in joints:
        if joint is not floating[0]:
            children.setdefault(joint.parent_body().index(), []).append(joint)

    def inertia_in(body):
        return body.CalcSpatialInertiaInBodyFrame(context)

    rows = []  # (body, joint or None, row of parent)
    merged = {}  # row -> SpatialInertia about the row body's origin, in its frame

    def visit(body, row, X_RB):
        """Adds `body` (welded into row `row` at pose X_RB, or its own row if X_RB is None) and its subtree."""
        if X_RB is None:
            merged[row] = inertia_in(body)
        else:
            merged[row] += inertia_in(body).ReExpress(X_RB.rotation()).Shift(-X_RB.translation())
        for joint in children.get(body.index(), []):
            child = joint.child_body()
            X_BF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
            if joint.type_name() == "weld":
                X_RC = (X_RB if X_RB is not None else RigidTransform()) @ X_BF @ joint.X_FM() @ X_CM.inverse()
                visit(child, row, X_RC)
            else:
                if X_RB is not None:
                    X_BF = X_RB @ X_BF
                rows.append((child, joint, row, X_BF, X_CM.inverse()))
                visit(child, len(rows) - 1, None)

    rows.append((base, None, -1, None, None))
    visit(base, 0, None)
    L = len(rows)
    parent = np.array([r[2] for r in rows], dtype=np.int64)
    q_index = np.array([-1 if r[1] is None else r[1].position_start() for r in rows], dtype=np.int64)
    v_index = np.array([-1 if r[1] is None else r[1].velocity_start() for r in rows], dtype=np.int64)
    R_PJ, p_PJ = np.tile(np.eye(3), (L, 1, 1)), np.zeros((L, 3))
    R_JC, p_JC = np.tile(np.eye(3), (L, 1, 1)), np.zeros((L, 3))
    axis = np.zeros((L, 3))
    for i, (_, joint, _, X_PJ, X_JC) in enumerate(rows):
        if joint is not None:
            R_PJ[i], p_PJ[i] = X_PJ.rotation().matrix(), X_PJ.translation()
            R_JC[i], p_JC[i] = X_JC.rotation().matrix(), X_JC.translation()
            axis[i] = joint.revolute_axis()
    mass, com, inertia = np.zeros(L), np.zeros((L, 3)), np.zeros((L, 3, 3))
    for i in range(L):
        spatial = merged[i]
        mass[i] = spatial.get_mass()
        com[i] = spatial.get_com()
        inertia[i] = spatial.Shift(com[i]).CalcRotationalInertia().CopyToFullMatrix3()
    depth = 1
    paths = []
    for i in range(L):
        path, k = [], i
        while k > 0:
            path.append(k)
            k = parent[k]
        paths.append(path[::-1])
        depth = max(depth, len(path))
    path = np.full((L, depth), -1, dtype=np.int64)
    for i, p in enumerate(paths):
        path[i, : len(p)] = p
    reflected = np.zeros(plant.num_velocities())
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        reflected[actuator.joint().velocity_start()] += actuator.calc_reflected_inertia(context)
    return TreeParameters(
        parent=parent,
        q_index=q_index,
        v_index=v_index,
        R_PJ=R_PJ,
        p_PJ=p_PJ,
        axis=axis,
        R_JC=R_JC,
        p_JC=p_JC,
        mass=mass,
        com=com,
        inertia=inertia,
        path=path,
        reflected_inertia=reflected,
        gravity=np.asarray(plant.gravity_field().gravity_vector(), dtype=float).copy(),
    )


# Small fixed-size arithmetic written out: numba's @ on 3 x 3 arrays goes through BLAS and allocates, which costs
# more than the arithmetic at this size.


@njit(cache=True, inline="always")
def _cross_into(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True, inline="always")
def _matvec_into(A, b, out):
    x = A[0, 0] * b[0] + A[0, 1] * b[1] + A[0, 2] * b[2]
    y = A[1, 0] * b[0] + A[1, 1] * b[1] + A[1, 2] * b[2]
    z = A[2, 0] * b[0] + A[2, 1] * b[1] + A[2, 2] * b[2]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True, inline="always")
def _matmul_into(A, B, out):
    for r in range(3):
        a0, a1, a2 = A[r, 0], A[r, 1], A[r, 2]
        for c in range(3):
            out[r, c] = a0 * B[0, c] + a1 * B[1, c] + a2 * B[2, c]


@njit(cache=True, inline="always")
def _axis_rotation_into(axis, angle, R):
    """Rodrigues' rotation matrix about the unit `axis` into R."""
    s, c = math.sin(angle), math.cos(angle)
    x, y, z = axis[0], axis[1], axis[2]
    t = 1.0 - c
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * t, x * y * t - z * s, x * z * t + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * t + z * s, c + y * y * t, y * z * t - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * t - y * s, z * y * t + x * s, c + z * z * t


@njit(cache=True)
def mass_matrix_and_bias_into(q, v, tree, M, h):
    """M (nv, nv) and h = b + g (nv) at (q, v) into M and h; q's quaternion need not be normalized (it is here,
    as RobotModel.SetState does); tree: the robot's TreeArrays."""
    parent, q_index, v_index, path = tree.parent, tree.q_index, tree.v_index, tree.path
    R_PJ, p_PJ, axis, R_JC, p_JC = tree.R_PJ, tree.p_PJ, tree.axis, tree.R_JC, tree.p_JC
    mass, com, inertia = tree.mass, tree.com, tree.inertia
    L = parent.shape[0]
    nv = v.shape[0]
    R = np.empty((L, 3, 3))
    p = np.empty((L, 3))
    R[0] = rotation_from_wxyz(q[0:4])
    p[0, 0], p[0, 1], p[0, 2] = q[4], q[5], q[6]
    omega = np.empty((L, 3))  # each body's angular velocity (world)
    v_origin = np.empty((L, 3))  # the velocity of each body's frame origin (world)
    joint_origin = np.zeros((L, 3))  # o_i, the joint's origin (world)
    joint_axis = np.zeros((L, 3))  # a_i (world)
    joint_origin_velocity = np.zeros((L, 3))
    for k in range(3):
        omega[0, k] = v[k]
        v_origin[0, k] = v[3 + k]
    R_WJ, R_J, R_WM = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    t1, t2 = np.empty(3), np.empty(3)
    for i in range(1, L):
        P = parent[i]
        _matmul_into(R[P], R_PJ[i], R_WJ)
        _matvec_into(R[P], p_PJ[i], t1)
        o = joint_origin[i]
        for k in range(3):
            o[k] = p[P, k] + t1[k]
        _matvec_into(R_WJ, axis[i], joint_axis[i])
        _axis_rotation_into(axis[i], q[q_index[i]], R_J)
        _matmul_into(R_WJ, R_J, R_WM)
        _matmul_into(R_WM, R_JC[i], R[i])
        _matvec_into(R_WM, p_JC[i], t1)
        for k in range(3):
            p[i, k] = o[k] + t1[k]
            t2[k] = o[k] - p[P, k]
        _cross_into(omega[P], t2, t1)
        rate = v[v_index[i]]
        for k in range(3):
            joint_origin_velocity[i, k] = v_origin[P, k] + t1[k]
            omega[i, k] = omega[P, k] + joint_axis[i, k] * rate
            t2[k] = p[i, k] - o[k]
        _cross_into(omega[i], t2, t1)
        for k in range(3):
            v_origin[i, k] = joint_origin_velocity[i, k] + t1[k]
    M[:, :] = 0.0
    h[:] = 0.0
    depth = path.shape[1]
    J = np.zeros((6, 6 + depth))
    columns = np.empty(6 + depth, dtype=np.int64)
    for k in range(6):
        columns[k] = k
    wrench = np.empty(6)
    c, v_c, r, alpha, a_c = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    lever, a_dot, t3, Iw = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    RI, I_W = np.empty((3, 3)), np.empty((3, 3))
    for i in range(L):
        _matvec_into(R[i], com[i], t1)
        for k in range(3):
            c[k] = p[i, k] + t1[k]
            t2[k] = c[k] - p[i, k]
        _cross_into(omega[i], t2, t1)
        for k in range(3):
            v_c[k] = v_origin[i, k] + t1[k]
            r[k] = c[k] - p[0, k]
            t2[k] = v_c[k] - v_origin[0, k]
        # Base columns: angular [1 | 0], linear [-(c - p_B)x | 1].
        J[:, :] = 0.0
        J[0, 0] = J[1, 1] = J[2, 2] = 1.0
        J[3, 3] = J[4, 4] = J[5, 5] = 1.0
        J[3, 1], J[3, 2] = r[2], -r[1]
        J[4, 0], J[4, 2] = -r[2], r[0]
        J[5, 0], J[5, 1] = r[1], -r[0]
        # The bias accelerations (Jdot v): alpha = sum_j qd_j (w_P(j) x a_j); at the centre of mass
        # w_B x (v_c - v_B) + sum_j qd_j [(w_P(j) x a_j) x (c - o_j) + a_j x (v_c - v_o_j)].
        _cross_into(omega[0], t2, a_c)
        alpha[:] = 0.0
        m_cols = 6
        for d in range(depth):
            j = path[i, d]
            if j < 0:
                break
            a = joint_axis[j]
            for k in range(3):
                lever[k] = c[k] - joint_origin[j, k]
                t2[k] = v_c[k] - joint_origin_velocity[j, k]
            _cross_into(a, lever, t1)
            J[0, m_cols], J[1, m_cols], J[2, m_cols] = a[0], a[1], a[2]
            J[3, m_cols], J[4, m_cols], J[5, m_cols] = t1[0], t1[1], t1[2]
            columns[m_cols] = v_index[j]
            m_cols += 1
            rate = v[v_index[j]]
            _cross_into(omega[parent[j]], a, a_dot)
            _cross_into(a_dot, lever, t1)
            _cross_into(a, t2, t3)
            for k in range(3):
                alpha[k] += rate * a_dot[k]
                a_c[k] += rate * (t1[k] + t3[k])
        # I_W = R I R^T
        _matmul_into(R[i], inertia[i], RI)
        for a_ in range(3):
            for b_ in range(3):
                I_W[a_, b_] = RI[a_, 0] * R[i, b_, 0] + RI[a_, 1] * R[i, b_, 1] + RI[a_, 2] * R[i, b_, 2]
        m = mass[i]
        _matvec_into(I_W, omega[i], Iw)
        _cross_into(omega[i], Iw, t1)
        _matvec_into(I_W, alpha, t2)
        for k in range(3):
            wrench[k] = t2[k] + t1[k]
            wrench[3 + k] = m * (a_c[k] - tree.gravity[k])
        # M += J^T diag(I_W, m 1) J and h += J^T wrench, over this body's columns only.
        for s in range(m_cols):
            cs = columns[s]
            acc = 0.0
            for k in range(6):
                acc += J[k, s] * wrench[k]
            h[cs] += acc
            for k in range(3):
                t3[k] = I_W[k, 0] * J[0, s] + I_W[k, 1] * J[1, s] + I_W[k, 2] * J[2, s]
            for t in range(s, m_cols):
                ct = columns[t]
                acc = 0.0
                for k in range(3):
                    acc += t3[k] * J[k, t] + m * J[3 + k, s] * J[3 + k, t]
                M[cs, ct] += acc
                if t != s:
                    M[ct, cs] += acc
    for k in range(nv):
        M[k, k] += tree.reflected_inertia[k]
