"""The static walk's base motion: the stop-and-go base's way-points (WaypointPlanner) and the continuous base's
trajectory (ContinuousBaseKnots).

- Base way-points: for the next three steps k, w_k lies in the support triangle of swing k shrunk by a safety
  margin, and also in that of swing k+1 where the two intersect, and the way-points minimize the body motion
  sum |w_k - w_k-1|^2 (a small QP in MathematicalProgram). In the LH, LF, RH, RF order the triangles of a
  front swing and the following diagonal hind swing only share an edge, so there the base crosses the
  diagonal in the four-leg shift between them (counted in `diagonal_shifts`). On the tree stem a further cost
  keeps the way-points near the stem's ridge line (gait.ridge_weight), where a three-foot stance needs less
  friction than off to the side: that is how the planner keeps the required friction low as well as the
  stability margin. `waypoint_friction` holds the friction Eq. (29) needs quasi-statically at each way-point
  (StaticTangentialFriction); on StemWalk's stem the ridge cost lowers its median from 0.49 to 0.46 and its
  largest value, at the first step from the symmetric stance, from 0.62 to 0.60. The points of least friction
  lie near each triangle's two-foot edge (0.41 on this stem), but they are 0.2-0.3 m apart from one stance to
  the next, and a planner that went there loaded the feet so unevenly on the stem that the 19 N m joints
  saturated in the first shift and the robot fell, so the plan stays near the ridge.
- ZMP bounds (gait.zmp_margin, flat ground): the base's minimum-jerk shift decelerates hardest near its end,
  and in the cart-table model its zero-moment point is w_k-1 + (b(s) - z b''(s) / g) (w_k - w_k-1), which
  overshoots the way-point by up to 60 % of the shift towards the triangle's edge just as Eq. (33) unloads the
  next swing leg. That left the opposite foot with a few newtons at lift-off, and a lightly loaded foot slips:
  on the state estimate, the slipping foot's kinematics kicked the velocity estimate by 4-5 cm/s, and the robot
  tipped over the diagonal. So the QP also keeps the ZMP zmp_margin inside the next swing's triangle over the
  last quarter of each shift and inside the previous swing's over the first quarter (where the landed leg is
  still nearly unloaded), sampled at ZMP_PHASES; these constraints are linear in consecutive way-points. If
  they cannot be met the way-points are planned without them (counted in `zmp_relaxed_steps`).
- Friction- and torque-aware way-points (gait.stance_friction, gait.stance_torque_ratio; any terrain): the QP
  also carries, for each three-foot stance, the feet's reactions f_i (per unit weight) as variables, which must
  hold the robot up with the CoG above w (sum f_i = e_z, sum p_i x f_i = w x e_z: linear in f and w), lie in
  friction pyramids of gait.stance_friction, press with gait.stance_min_normal_force and ask each stance joint
  at most gait.stance_torque_ratio of its torque limit quasi-statically (tau_i = -J_i^T f_i). So a way-point is
  kept only where some distribution, such as the controller's torque-limited one, can stand the stance. The
  torques are linearized at the leg's foot centre, not at its contact point a foot radius below it: the
  difference is the moment of the tangential reaction about the centre, at most FOOT_RADIUS |f_t| on any joint
  (StemWalk: 0.015 m x 0.5 x the 75 N a foot of a three-foot stance carries on average, 0.6 N m, 3 % of the
  19 N m limits, inside the 10 % that its stance_torque_ratio 0.9 keeps). Where the bounds cannot all be met the
  QP sheds them in a fixed order, each step counted (attributes, and the run's replan_* metrics): the later
  stances of the horizon (`horizon_relaxed_steps`: only the step taken now is bounded), then the intersection
  rule for that step (`intersection_relaxed_steps`: its way-point may lie outside the next swing's triangle,
  the four-foot shift after the swing crossing into it); where even the first stance cannot be bounded so on
  flat ground, the ZMP bounds go and the stance bounds stay (`zmp_relaxed_steps`, the same order tried again
  from all the horizon's stances); a stance that no way-point lets stand even so is planned without the stance
  bounds (`friction_relaxed_steps`, the metric replan_friction_relaxed). The torque maps are taken where the
  base is when the QP is set up (or, a foot being out of the legs' reach from there, above the stance feet's
  centroid), then again where the solution puts it (keeping the first where a foot is out of reach from
  there); a stance out of reach from both keeps its friction and normal-force bounds without the torques
  (`torque_unmapped_steps`, counted for the step taken now).
- Continuous base (gait.base_motion: continuous, flat ground): instead of standing still during each swing and
  shifting between way-points, the base follows one trajectory through the whole walk, a quintic per phase with
  position, velocity and acceleration continuous at the phase boundaries, from one QP (ContinuousBaseKnots): the
  CoG inside each swing's support triangle shrunk by support_margin, the cart-table ZMP inside the support
  polygon shrunk by zmp_margin (in the triangle of the loaded feet while Eq. 33 leaves a foot nearly unloaded),
  the squared acceleration least. A stop-and-go shift of 0.3 s across the diagonal accelerates the base at up to
  7.6 m/s^2 at 0.1 m/s; the continuous base at 1.5 m/s^2, and that walk holds its feet.
"""

import dataclasses as dc

import numpy as np
import scipy.spatial
from pydrake.math import RollPitchYaw
from pydrake.solvers import ClarabelSolver, MathematicalProgram, Solve

from hosc.forces.contact_forces import ContactFrames
from hosc.model.leg_kinematics import feet_positions_and_jacobians_in_base, leg_inverse_kinematics
from hosc.model.naming import LEGS
from hosc.planning.balance_plan import MinimumJerkBlend

# gait.base_motion continuous: samples per phase at which the CoG and the ZMP are bounded, and the fractions of a
# shift's time at its start and end during which the leg that just landed, or lifts next, carries at most half
# its four-foot share (Eq. 33 blended by the elapsed time, x < 1/4 or x > 3/4), so that the ZMP is held in the
# three loaded feet's triangle.
CONTINUOUS_SAMPLES = 9


CONTINUOUS_UNLOADED_FRACTION = 0.25


GRAVITY = 9.81


# Phases of a shift at which its ZMP is bounded: early, while the leg that just landed still carries little
# (x < 1/8 of Eq. 33), in the previous swing's triangle; late, while the next swing leg does, in its own.
ZMP_PHASES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)


def ShrunkTriangle(vertices: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes A p <= b of the triangle (3 x 2 vertices) moved inwards by `margin`."""
    centroid = vertices.mean(axis=0)
    A, b = [], []
    for i in range(3):
        p, q = vertices[i], vertices[(i + 1) % 3]
        edge = q - p
        normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
        if normal @ (centroid - p) > 0:
            normal = -normal  # outward
        A.append(normal)
        b.append(normal @ p - margin)
    return np.array(A), np.array(b)


def TriangleIntersection(first, second):
    """The stacked half-planes of two shrunk triangles, or None if they do not intersect."""
    A, b = np.vstack([first[0], second[0]]), np.concatenate([first[1], second[1]])
    prog = MathematicalProgram()
    p = prog.NewContinuousVariables(2, "p")
    prog.AddLinearConstraint(A, -np.inf * np.ones(6), b, p)
    return (A, b) if Solve(prog).is_success() else None


# The quintic Hermite basis: row j is the j-th basis function (for p0, T v0, T^2 a0, p1, T v1, T^2 a1) in the
# monomials 1, s, ..., s^5.
QUINTIC_BASIS = np.array(
    [
        [1, 0, 0, -10, 15, -6],
        [0, 1, 0, -6, 8, -3],
        [0, 0, 0.5, -1.5, 1.5, -0.5],
        [0, 0, 0, 10, -15, 6],
        [0, 0, 0, -4, 7, -3],
        [0, 0, 0, 0.5, -1, 0.5],
    ]
)


def QuinticHermite(s: float, T: float) -> np.ndarray:
    """(3, 6): position, velocity and acceleration at phase s in [0, 1] of a quintic over a duration T, as linear
    maps of its end conditions (p0, v0, a0, p1, v1, a1): the rows apply to each coordinate alike."""
    powers = np.array([s**k for k in range(6)])
    d_powers = np.array([k * s ** (k - 1) if k >= 1 else 0.0 for k in range(6)])
    dd_powers = np.array([k * (k - 1) * s ** (k - 2) if k >= 2 else 0.0 for k in range(6)])
    basis = QUINTIC_BASIS
    scale = np.array([1.0, T, T * T, 1.0, T, T * T])
    return np.vstack([basis @ powers, basis @ d_powers / T, basis @ dd_powers / T**2]) * scale


def _HalfPlanes(points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """A p <= b of the convex hull of 2-D points moved inwards by `margin`."""
    hull = scipy.spatial.ConvexHull(points)
    return hull.equations[:, :2], -hull.equations[:, 2] - margin


def _PlanarMap(row: np.ndarray) -> np.ndarray:
    """(2, 12): a QuinticHermite row applied to x and y of [knot k; knot k + 1], each knot laid out as
    (p_x, p_y, v_x, v_y, a_x, a_y)."""
    P = np.zeros((2, 12))
    for axis in range(2):
        P[axis, axis::2] = row
    return P


def ContinuousBaseKnots(
    phases, start: np.ndarray, end: np.ndarray, height: float, *, support_margin: float, zmp_margin: float
):
    """The base's horizontal position, velocity and acceleration (each 2) at every phase boundary of the walk, one
    quintic per phase between them, from one QP (gait.base_motion: continuous).

    phases: (duration, kind, polygons) per phase in order, kind "swing" with polygons (triangle,) of the three
    support feet, or "shift" with (feet, early, late): the four feet (4 x 2), and the triangles (3 x 2 or None)
    of the loaded feet at its start and end. The walk starts at `start` at rest and ends at `end` at rest; at every
    sample the CoG (the base) lies in each swing's triangle shrunk by support_margin, the ZMP of the cart-table
    model p - (height / g) p_dd inside the support polygon shrunk by zmp_margin (in a shift's first and last
    CONTINUOUS_UNLOADED_FRACTION inside the loaded feet's triangle), and the squared acceleration integrated over
    the walk is least. Returns (K + 1, 3, 2) knots, or None if no such trajectory exists.
    """
    prog = MathematicalProgram()
    knots = prog.NewContinuousVariables(len(phases) + 1, 6, "knot")  # per knot (p, v, a), each (x, y)
    prog.AddBoundingBoxConstraint(np.concatenate([start, np.zeros(4)]), np.concatenate([start, np.zeros(4)]), knots[0])
    prog.AddBoundingBoxConstraint(np.concatenate([end, np.zeros(4)]), np.concatenate([end, np.zeros(4)]), knots[-1])
    zmp_scale = height / GRAVITY
    for k, (T, kind, polygons) in enumerate(phases):
        variables = np.concatenate([knots[k], knots[k + 1]])
        if kind == "swing":
            (triangle,) = polygons
            bounds = [("cog", ShrunkTriangle(triangle, support_margin), 0.0, 1.0)]
            bounds.append(("zmp", ShrunkTriangle(triangle, zmp_margin), 0.0, 1.0))
        else:
            feet, early, late = polygons
            bounds = [("zmp", _HalfPlanes(feet, zmp_margin), 0.0, 1.0)]
            if early is not None:
                bounds.append(("zmp", ShrunkTriangle(early, zmp_margin), 0.0, CONTINUOUS_UNLOADED_FRACTION))
            if late is not None:
                bounds.append(("zmp", ShrunkTriangle(late, zmp_margin), 1.0 - CONTINUOUS_UNLOADED_FRACTION, 1.0))
        hessian = np.zeros((12, 12))
        for phase in np.linspace(0.0, 1.0, CONTINUOUS_SAMPLES):
            H = QuinticHermite(phase, T)
            # Maps from [knot k; knot k + 1] to the 2-D CoG, ZMP and acceleration at this phase.
            cog, zmp, acceleration = (_PlanarMap(row) for row in (H[0], H[0] - zmp_scale * H[2], H[2]))
            for what, (A, b), lo, hi in bounds:
                if lo - 1e-9 <= phase <= hi + 1e-9:
                    P = cog if what == "cog" else zmp
                    prog.AddLinearConstraint(A @ P, np.full(len(b), -np.inf), b, variables)
            # The integral of |p_dd|^2 by the samples (trapezoid weights), one cost per phase.
            weight = T / (CONTINUOUS_SAMPLES - 1) * (0.5 if phase in (0.0, 1.0) else 1.0)
            hessian += 2.0 * weight * acceleration.T @ acceleration
        prog.AddQuadraticCost(hessian, np.zeros(12), variables, is_convex=True)
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        return None
    return result.GetSolution(knots).reshape(-1, 3, 2)


def SupportMargin(point: np.ndarray, vertices: np.ndarray) -> float:
    """Signed distance of a 2-D point inside the triangle (negative outside)."""
    A, b = ShrunkTriangle(vertices, 0.0)
    return float(np.min(b - A @ point))


# Faces of the friction pyramids of the way-point QP: inscribed in the cone, so a reaction inside one is inside
# the cone, and within cos(pi / 8) (8 %) of it.
PYRAMID_FACES = 8


@dc.dataclass
class StanceSupport:
    """A three-foot stance's bounds on its quasi-static reactions, for the way-point QP (see the module's
    docstring): the feet's contact points and normals (3 x 3), the friction coefficient mu (0: unbounded), the
    least normal force per unit weight, and (T, limit) for the joint torques or None."""

    contacts: np.ndarray
    normals: np.ndarray
    mu: float
    least: float
    torques: tuple | None

    def Rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(E, e, A, a): E [f; w] = e (force and moment balance about the origin, per unit weight), A f <= a."""
        c = len(self.contacts)
        E = np.zeros((6, 3 * c + 2))
        for i, p in enumerate(self.contacts):
            E[0:3, 3 * i : 3 * i + 3] = np.eye(3)
            E[3:6, 3 * i : 3 * i + 3] = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        # sum p_i x f_i = c x e_z = (w_y, -w_x, 0).
        E[3, 3 * c + 1], E[4, 3 * c] = -1.0, 1.0
        e = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        rows, bounds = [], []
        frames = ContactFrames(self.normals)
        angles = 2 * np.pi * np.arange(PYRAMID_FACES) / PYRAMID_FACES
        for i, R in enumerate(frames):
            t1, t2, n = R[:, 0], R[:, 1], R[:, 2]
            block = np.zeros((0, 3))
            if self.mu > 0:
                mu = self.mu * np.cos(np.pi / PYRAMID_FACES)
                block = np.array([np.cos(a) * t1 + np.sin(a) * t2 - mu * n for a in angles])
            block = np.vstack([block, -n])  # n . f_i >= least
            rows.append(np.hstack([np.zeros((len(block), 3 * i)), block, np.zeros((len(block), 3 * (c - i - 1)))]))
            bounds.append(np.concatenate([np.zeros(len(block) - 1), [-self.least]]))
        if self.torques is not None:
            T, limit = self.torques
            for i in range(c):
                block = np.zeros((3, 3 * c))
                block[:, 3 * i : 3 * i + 3] = T[i]
                rows.extend([block, -block])
                bounds.extend([limit[i], limit[i]])
        return E, e, np.vstack(rows), np.concatenate(bounds)

    def AddTo(self, prog: MathematicalProgram, w) -> None:
        """The reactions as new variables of `prog`, bound to the way-point w (2 variables)."""
        f = prog.NewContinuousVariables(3 * len(self.contacts), "f")
        E, e, A, a = self.Rows()
        prog.AddLinearEqualityConstraint(E, e, np.concatenate([f, w]))
        prog.AddLinearConstraint(A, np.full(len(a), -np.inf), a, f)


class WaypointPlanner:
    """The stop-and-go base's way-points: the receding QP over the next steps' shrunk support triangles, with the
    ZMP bounds (gait.zmp_margin), the stances' bounds on their reactions (gait.stance_friction, stance_torque_ratio)
    and the ridge cost, shedding bounds in a fixed order where they cannot all be met, each counted (see the
    module's docstring).

    robot_weight [N] and torque_limits (4 x 3, N m) are needed for the stances' normal-force and torque bounds;
    foothold_rule gives the stances' attitudes (where the torque maps are taken).
    """

    def __init__(self, gait, terrain, foothold_rule, robot_weight: float | None, torque_limits: np.ndarray | None):
        self.gait, self.terrain, self.foothold_rule = gait, terrain, foothold_rule
        self.robot_weight, self.torque_limits = robot_weight, torque_limits
        self.zmp_relaxed_steps = 0  # steps whose way-points could not keep the ZMP bounds (gait.zmp_margin)
        # steps whose way-points could not keep their stances within gait.stance_friction
        self.friction_relaxed_steps = 0
        self.horizon_relaxed_steps = 0  # the stance bounds kept for the step taken now only
        self.intersection_relaxed_steps = 0  # ... and only outside the next swing's triangle
        self.torque_unmapped_steps = 0  # the step's stance without its torque bounds (a foot out of reach)

    def zmp_constraints(self, prog, w, j, previous, triangles, previous_triangle, height):
        """The ZMP of shift j inside the shrunk support triangles while a leg carries little load (see the module's
        docstring)."""
        g = self.gait
        T = g.shift_duration
        end = ShrunkTriangle(triangles[j], g.zmp_margin)
        start = (
            ShrunkTriangle(triangles[j - 1] if j > 0 else previous_triangle, g.zmp_margin)
            if (j > 0 or previous_triangle is not None)
            else None
        )
        for phase in ZMP_PHASES:
            b, _, ddb = MinimumJerkBlend(phase, T)
            # ZMP = w_j-1 + c (w_j - w_j-1) with c = b - z ddb / g (the flat-ground cart-table model).
            c = b - height / GRAVITY * ddb
            triangle = end if phase > 0.5 else start
            if triangle is None:
                continue
            A, bound = triangle
            if j == 0:
                prog.AddLinearConstraint(c * A, -np.inf * np.ones(3), bound - (1 - c) * A @ previous, w[0])
            else:
                prog.AddLinearConstraint(
                    np.hstack([(1 - c) * A, c * A]), -np.inf * np.ones(3), bound, np.concatenate([w[j - 1], w[j]])
                )

    def stance_support(
        self, feet: np.ndarray, leg: int, landing: np.ndarray, heading: float, base_xy, *, centroid: bool = True
    ):
        """The bounds on the reactions of the three-foot stance of `feet` (4 x 3 centres) without `leg` (which
        swings to `landing` at `heading`) for the way-point QP, or None without gait.stance_friction and
        gait.stance_torque_ratio; the legs' Jacobians where the base stands above base_xy, or (centroid) above
        the stance feet's centroid where a foot is out of reach from there."""
        g = self.gait
        if g.stance_friction <= 0 and g.stance_torque_ratio <= 0:
            return None
        feet = np.asarray(feet, dtype=float)
        stance_legs = [i for i in range(len(LEGS)) if i != leg]
        contacts, normals = (
            np.array(v) for v in zip(*(self.terrain.closest_point(c) for c in feet[stance_legs]), strict=True)
        )
        least = g.stance_min_normal_force / self.robot_weight if self.robot_weight else 0.0
        torques = None
        if g.stance_torque_ratio > 0:
            torques = self.stance_torque_maps(feet, leg, landing, heading, stance_legs, np.asarray(base_xy))
            if torques is None and centroid:
                # A foot out of reach from base_xy: linearized where the base would stand above the stance's
                # feet' centroid (inside its support triangle, where the way-point lies).
                middle = feet[stance_legs, :2].mean(axis=0)
                torques = self.stance_torque_maps(feet, leg, landing, heading, stance_legs, middle)
        return StanceSupport(contacts, normals, g.stance_friction, least, torques)

    def stance_torque_maps(self, feet, leg, landing, heading, stance_legs, base_xy):
        """(T, limit): the stance legs' joint torques T_i f_i = -W J_i^T f_i for reactions f_i per unit weight
        (3 x 3 x 3), and their bounds stance_torque_ratio tau_max (3 x 3); the Jacobians where the base stands
        above base_xy. None where a foot is out of reach from there."""
        pitch, roll, height = self.foothold_rule.stance_attitude(feet, leg, landing, heading, base_xy)
        R = RollPitchYaw(roll, pitch, heading).ToRotationMatrix().matrix()
        base = np.array([*base_xy, height])
        q = np.zeros((len(LEGS), 3))
        for i in stance_legs:
            try:
                q[i] = leg_inverse_kinematics(LEGS[i], R.T @ (feet[i] - base))
            except ValueError:
                return None  # left to the reach checks
        _, jacobians = feet_positions_and_jacobians_in_base(q.ravel())
        T = np.array([-self.robot_weight * (R @ jacobians[i]).T for i in stance_legs])
        return T, self.gait.stance_torque_ratio * self.torque_limits[stance_legs]

    @property
    def zmp_bounded(self) -> bool:
        """Whether the way-point QP bounds the shifts' ZMP (gait.zmp_margin, flat ground only)."""
        return self.gait.zmp_margin > 0 and self.terrain.kind == "flat"

    def waypoints(
        self, previous, triangles, horizon, previous_triangle=None, height=0.0, *, all_steps=False, stances=None
    ):
        """w_k (2) from the QP over the next `horizon` steps (all_steps: w_k ... w_k+horizon-1, horizon x 2), and
        whether T_k and T_k+1 were disjoint. stances: per step, (feet, swing leg, landing, heading) for the bounds
        on its stance's reactions (gait.stance_friction, gait.stance_torque_ratio)."""
        bounded = stances is not None and (self.gait.stance_friction > 0 or self.gait.stance_torque_ratio > 0)

        def program(supports, zmp=True, intersection=True):
            w, disjoint = self._program(
                previous,
                triangles,
                horizon,
                previous_triangle,
                height,
                zmp=zmp,
                all_steps=True,
                supports=supports,
                intersection=intersection,
            )
            return w, disjoint

        def supports(steps, at, centroid=True):
            """The stance bounds of the first `steps` steps, the torques' Jacobians where the base stands at `at`
            (per step; see _stance_support for centroid)."""
            return [
                self.stance_support(*stances[j], at[j], centroid=centroid) if j < steps else None
                for j in range(horizon)
            ]

        def bounded_ladder(zmp):
            """The way-points with the stance bounds, shed in the docstring's order: (w, disjoint, the supports
            used, how many stances are bounded, whether with the intersection rule), or None."""
            ladder = [(horizon, True), (1, True)] if horizon > 1 else [(1, True)]
            if self.gait.waypoint_rule == "intersection" and len(triangles) > 1:
                # (With own_triangle, or no next triangle, the same program as the one before.)
                ladder.append((1, False))
            for steps, intersection in ladder:
                # The legs' Jacobians first where the base is now.
                first = supports(steps, at=[previous] * horizon)
                w, disjoint = program(first, zmp=zmp, intersection=intersection)
                if w is None:
                    continue
                used = first
                if self.gait.stance_torque_ratio > 0:
                    # Once more with the legs' Jacobians where the way-points put the base; a stance whose feet
                    # the inverse kinematics cannot reach from there keeps the first linearization.
                    second = [
                        one if again is not None and again.torques is None and one.torques is not None else again
                        for one, again in zip(first, supports(steps, at=w, centroid=False), strict=True)
                    ]
                    again, _ = program(second, zmp=zmp, intersection=intersection)
                    if again is not None:
                        w, used = again, second
                return w, disjoint, used, steps, intersection
            return None

        w = None
        if bounded:
            found = bounded_ladder(zmp=True)
            if found is None and self.zmp_bounded:
                # The ZMP bounds may be what no way-point meets (a long shift): the stance bounds kept without them,
                # the ladder from its top again (all the horizon's stances bounded where they can be).
                found = bounded_ladder(zmp=False)
                if found is not None:
                    self.zmp_relaxed_steps += 1
            if found is None:
                # The step's stance asks more friction than gait.stance_friction or more torque than
                # gait.stance_torque_ratio allows wherever its way-point may be: planned without those bounds,
                # counted.
                self.friction_relaxed_steps += 1
            else:
                w, disjoint, used, steps, intersection = found
                self.horizon_relaxed_steps += int(steps < horizon)
                self.intersection_relaxed_steps += int(not intersection)
                self.torque_unmapped_steps += int(self.gait.stance_torque_ratio > 0 and used[0].torques is None)
        if w is None:
            w, disjoint = program(None)
        if w is None and self.zmp_bounded:
            # The ZMP bounds cannot all be met (a long shift): the way-points alone, counted.
            self.zmp_relaxed_steps += 1
            w, disjoint = program(None, zmp=False)
        if w is not None and not all_steps:
            w = w[0]
        return w, disjoint

    def _program(
        self,
        previous,
        triangles,
        horizon,
        previous_triangle,
        height,
        *,
        zmp,
        all_steps=False,
        supports=None,
        intersection=True,
    ):
        margin = self.gait.support_margin
        prog = MathematicalProgram()
        w = prog.NewContinuousVariables(horizon, 2, "w")
        disjoint_first = False
        for j in range(horizon):
            own = ShrunkTriangle(triangles[j], margin)
            prog.AddLinearConstraint(own[0], -np.inf * np.ones(3), own[1], w[j])
            if supports is not None and supports[j] is not None:
                supports[j].AddTo(prog, w[j])
            if zmp and self.zmp_bounded:
                self.zmp_constraints(prog, w, j, previous, triangles, previous_triangle, height)
            if j + 1 < len(triangles) and self.gait.waypoint_rule == "intersection" and (intersection or j > 0):
                both = TriangleIntersection(own, ShrunkTriangle(triangles[j + 1], margin))
                if both is not None:
                    prog.AddLinearConstraint(both[0], -np.inf * np.ones(6), both[1], w[j])
                elif j == 0:
                    disjoint_first = True
            if self.gait.ridge_weight > 0:
                prog.AddQuadraticErrorCost(np.array([[self.gait.ridge_weight]]), [0.0], w[j, 1:2])
            if j == 0:
                prog.AddQuadraticErrorCost(np.eye(2), previous, w[0])
            else:
                # |w_j - w_j-1|^2 = 1/2 x^T Q x with x = [w_j-1; w_j].
                Q = 2.0 * np.block([[np.eye(2), -np.eye(2)], [-np.eye(2), np.eye(2)]])
                prog.AddQuadraticCost(Q, np.zeros(4), np.concatenate([w[j - 1], w[j]]))
        result = Solve(prog)
        if not result.is_success():
            return None, disjoint_first
        return result.GetSolution(w if all_steps else w[0]), disjoint_first
