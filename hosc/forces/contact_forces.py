"""Contact force allocation in the null space of the motion (Hutter 2012, Sec. VI, Eqs. 20-33).

With the motion torque tau_m of Eq. (8) and the basis N_P of the null space of P S^T, any

    tau = tau_m + N_P tau_0                                                    (Eq. 20)

produces the same generalized acceleration, and changes the contact forces by A tau_0 with
A = (J_s^T)^+ S^T N_P (Eq. 21): F_s = F_sm + A tau_0 (Eq. 22), where
F_sm = (J_s^T)^+ (S^T tau_m - (M q_dd + b + g)) (Eq. 23 with errata 2). F_s is the force the feet exert on the
ground (the sign of Eq. 1); the ground's reaction on foot i is f_i = -F_s,i, with normal component
f_i . n_i (positive when pressing) and tangential part t_i^T f_i.

Methods (the scenario's `controller.force_method`):

- ``none``: tau_0 = 0.
- ``min_force``: least total force, tau_0 = -A^+ F_sm (Eqs. 25-26).
- ``min_tangential``: least weighted tangential force about the surface normals,
  tau_0 = -(D^T A)^+ D^T F_sm with D^T = blockdiag(alpha_i t_i^T) (Eqs. 27-29).
- ``min_friction``: minimize mu_max = max_i |t_i^T f_i| / (n_i^T f_i) subject to the torque limits (Eq. 30).
- ``min_torque``: minimize (tau_m + N_P tau_0)^T W (tau_m + N_P tau_0) subject to mu_max <= mu_safety (Eq. 31).
- ``selective`` (Eq. 32): tau_0 = (S_leg A)^+ (F_des - S_leg F_sm) for chosen feet and forces.

The two optimizing methods are solved with Drake's MathematicalProgram by SNOPT (default) or IPOPT,
warm-started from the (29) solution; (31) also by Clarabel as the second-order cone program it is (solver
`clarabel`, _ConeTorqueProgram). Each program is built once per support size and only its coefficients change
from tick to tick. In the SQP programs the forces are written in each foot's contact frame (g_i = R_i^T f_i,
the last axis along n_i), so the friction constraint g_x^2 + g_y^2 <= s^2 g_z^2 is a fixed expression that Drake
evaluates in C++, and the changing geometry enters only the linear equality f = R g = -(F_sm + A tau_0). When a
solve fails, the (29) solution is used and the failure is counted and reported.
"""

import contextlib
import dataclasses as dc
import os
import sys
import threading

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    IpoptSolver,
    MathematicalProgram,
    OsqpSolver,
    SnoptSolver,
    SolverOptions,
)
from pydrake.symbolic import sqrt

from hosc.forces import force_kernels
from hosc.forces.closed_forms import (  # noqa: F401 (re-exported: the allocator's module keeps its names)
    ContactFrames,
    LoadWeights,
    MotionForces,
    ProjectedProgress,
    RequiredFriction,
    StaticTangentialFriction,
    SupportTransitionWeights,
    TangentialSelection,
    _least_squares,
    _min_tangential,
    _tangential_then_total,
    _unloaded_parametrization,
    _weighted_min_tangential,
)
from hosc.forces.force_kernels import LOAD_WEIGHT_FLOOR, NORMAL_FORCE_TOLERANCE
from hosc.forces.force_methods import FORCE_METHODS, Distribution, ForceMethod, ForceProblem, register
from hosc.forces.friction_start import LAWSON_ITERATIONS, lawson_start
from hosc.validation import check_choice, check_range

WEIGHTINGS = ("fixed", "load")
# Constraint tolerance for accepting an SQP iterate left by the iteration limit, in the program's units (FORCE_SCALE
# newtons, N m): 1 mN and 1e-5 N m.
ITERATE_TOLERANCE = 1e-5
# The SQP's friction cones are |f_t| = sqrt(f_x^2 + f_y^2 + CONE_SMOOTHING^2) <= mu f_n (in FORCE_SCALE N): far below
# a drive's torque resolution mapped to the foot, so the cone is the same; an unloaded foot (f = 0) misses it by this
# much, well inside the solvers' feasibility tolerance.
CONE_SMOOTHING = 1e-9
# Torque excess [N m] above which the torque-limited (29) reports that the limits could not be met, and the
# controller counts a tick as saturated: one bit of the drives' torque command (hosc.can.frames.TORQUE_SCALE).
TORQUE_EXCESS_TOLERANCE = 1e-3
SOLVERS = ("snopt", "ipopt", "clarabel")
# The SQP programs' unit of force [N], about a foot's share of StarlETH's weight: their forces are of order one
# beside the friction ratio, so that SNOPT's optimality test, relative to the variables' scale, is met where the
# ratio is optimal too. Compared stance by stance on 820 of hosc-bench's stances (one run each): in newtons, the
# program ended up to 4e-4 above the ratio it reaches in this unit in 52 of them, and never more than 1e-4 below it.
FORCE_SCALE = 100.0


@dc.dataclass
class AllocatorConfig:
    """The contact force allocator's settings. The controller's config (controller.* in a scenario) extends this
    one, so these fields are also the scenario's controller.force_method, controller.solver, ..."""

    # Contact force distribution in the null space of the motion (Sec. VI): `none` (tau_0 = 0), `min_force`
    # (Eq. 26), `min_tangential` (Eq. 29), `min_friction` (Eq. 30), `min_torque` (Eq. 31); `selective`
    # (Eq. 32) needs desired forces and is for callers that have them.
    force_method: str = "min_tangential"
    # Solver of min_friction and min_torque: `snopt` or `ipopt` (the paper's nonlinear programs), or for
    # min_torque `clarabel`, which solves (31) as the second-order cone program it is at a fixed mu_safety.
    solver: str = "snopt"
    # mu_safety of Eq. (31): the friction ratio min_torque, and formulation hqp at every level, may use.
    mu_safety: float = 0.5
    # How (29) uses the geometric weights alpha_i of Eq. (28): `fixed` (as given) or `load` (each tick, scaled
    # by the inverse of the normal force the foot carries under the fixed weights, so (29) minimizes the sum of
    # squared friction ratios; see LoadWeights).
    foot_weighting: str = "fixed"
    # Keep (29) (and its Eq. 33 variants) within the joint torque limits: where the closed form asks more of a
    # joint than its limit, a QP finds the least tangential force within them, instead of the torques being
    # clamped (which changes the contact forces it chose). (30) and (31) always are.
    limit_torques: bool = False
    # Keep (29) (and its Eq. 33 variants) unilateral: where the closed form would have a support foot press with
    # less than min_normal_force along its normal, or pull on the ground (on mixed normals it can: one foot on a
    # ramp, the others level), a QP finds the least tangential force with every support foot pressing at least
    # that hard (and within the torque limits with limit_torques). (30) and (31) always are.
    unilateral: bool = False
    # Smallest normal force a stance foot must press with in the optimizing methods [N] (formulation hqp: its
    # distribution's target; the hard least force is hqp_min_normal_force).
    min_normal_force: float = 2.0
    # Iteration limit of the SQP of (30) and (31) (major iterations for SNOPT, iterations for IPOPT).
    max_iterations: int = 100

    def validate(self, prefix: str = "") -> None:
        """Raises ValueError naming the first field out of range (as `prefix.field`, e.g. controller.solver)."""

        def name(field: str) -> str:
            return f"{prefix}.{field}" if prefix else field

        check_choice(name("force_method"), self.force_method, tuple(FORCE_METHODS))
        check_choice(name("solver"), self.solver, SOLVERS)
        FORCE_METHODS[self.force_method].validate(self, name)
        check_range(name("mu_safety"), self.mu_safety, 0.0, 5.0, low_open=True)
        check_choice(name("foot_weighting"), self.foot_weighting, WEIGHTINGS)
        check_range(name("min_normal_force"), self.min_normal_force, 0.0, 100.0)
        check_range(name("max_iterations"), self.max_iterations, 1, 100_000)


@dc.dataclass
class AllocationResult:
    tau: np.ndarray  # tau_m + N_P tau_0 (n - 6)
    tau_0: np.ndarray  # (r)
    F_s: np.ndarray  # forces the feet exert on the ground (3c), Eq. (22)
    mu_required: np.ndarray | None  # |f_t| / f_n per foot about the given normals (inf if pulling)
    fallback: bool  # the optimizer failed and the (29) solution was used
    solver_status: str
    F_sm: np.ndarray  # motion forces, Eq. (23)
    A: np.ndarray  # internal force map, Eq. (21)
    # Whether (29) hit a torque limit and its QP gave the distribution (limit_torques), and whether no
    # distribution met every limit then (the least excess was used). The allocator keeps no counts: whoever
    # runs it (the controller, in its Context) adds these up.
    torque_limited: bool = False
    torque_infeasible: bool = False
    # Whether (29) would have pulled on the ground or pressed too lightly and its QP gave the distribution
    # (unilateral).
    normal_limited: bool = False


class _FrictionProgram:
    """The SQP of Eq. (30) or (31) for one support size, built once; coefficients change per call. Its forces are
    in FORCE_SCALE newtons."""

    def __init__(self, *, method: str, num_feet: int, num_internal: int, num_joints: int, config: AllocatorConfig):
        self.method = method
        c, r = num_feet, num_internal
        prog = MathematicalProgram()
        self.tau_0 = prog.NewContinuousVariables(r, "tau_0")
        self.g = prog.NewContinuousVariables(3 * c, "g")  # reactions in the contact frames
        self.s = prog.NewContinuousVariables(1, "mu")[0]
        # R g + A tau_0 = -F_sm  (the reactions are f = -F_s = -(F_sm + A tau_0)).
        self.force_equation = prog.AddLinearEqualityConstraint(
            np.zeros((3 * c, 3 * c + r)), np.zeros(3 * c), np.concatenate([self.g, self.tau_0])
        )
        # tau_min - tau_m <= N_P tau_0 <= tau_max - tau_m.
        self.torque_limits = prog.AddLinearConstraint(
            np.zeros((num_joints, r)), -np.inf * np.ones(num_joints), np.inf * np.ones(num_joints), self.tau_0
        )
        # The friction cone |f_t| <= mu f_n of every foot, as written, one expression per foot with constant
        # coefficients (Drake evaluates it in C++), with g_z >= min_normal_force > 0. On hosc-bench's stances SNOPT
        # takes fewer iterations on this form than on its square g_x^2 + g_y^2 <= mu^2 g_z^2 (measured in one
        # run: tick_min_friction_snopt 1322 / 2594 us median / p99 against 1596 / 3339, tick_walk_snopt's p99
        # 3245 against 5638 us), with the same optimum to the solver's tolerance. CONE_SMOOTHING keeps its
        # gradient defined at f_t = 0.
        gx, gy, gz = self.g[0::3], self.g[1::3], self.g[2::3]
        smoothing = CONE_SMOOTHING**2
        for i in range(c):
            tangential = sqrt(gx[i] * gx[i] + gy[i] * gy[i] + smoothing)
            prog.AddConstraint(tangential - self.s * gz[i], -np.inf, 0.0)
        # Every stance foot presses with at least min_normal_force; an unloaded foot (Eq. 33's F^{i}, F^{j})
        # gets g = 0 instead, set per call.
        self.min_normal_force = config.min_normal_force
        self.g_lower = np.tile([-np.inf, -np.inf, config.min_normal_force / FORCE_SCALE], c)
        self.g_bounds = prog.AddBoundingBoxConstraint(self.g_lower, np.full(3 * c, np.inf), self.g)
        if method == "min_friction":
            prog.AddBoundingBoxConstraint(0.0, 10.0, self.s)
            prog.AddLinearCost([1.0], 0.0, [self.s])
            self.torque_cost = None
        else:
            prog.AddBoundingBoxConstraint(0.0, config.mu_safety, self.s)
            self.torque_cost = prog.AddQuadraticCost(np.eye(r), np.zeros(r), self.tau_0)
        self.prog = prog
        self.solver = SnoptSolver() if config.solver == "snopt" else IpoptSolver()
        self.options = SolverOptions()
        if config.solver == "snopt":
            self.options.SetOption(SnoptSolver.id(), "Major iterations limit", config.max_iterations)
            self.options.SetOption(SnoptSolver.id(), "Major feasibility tolerance", 1e-6)
            self.options.SetOption(SnoptSolver.id(), "Major optimality tolerance", 1e-5)
            # No iteration log: SNOPT formats its lines even with no print file open (a tenth of the solve's time
            # on hosc-bench's stances).
            self.options.SetOption(SnoptSolver.id(), "Major print level", 0)
            self.options.SetOption(SnoptSolver.id(), "Minor print level", 0)
        else:
            self.options.SetOption(IpoptSolver.id(), "max_iter", config.max_iterations)
            self.options.SetOption(IpoptSolver.id(), "print_level", 0)
            self.options.SetOption(IpoptSolver.id(), "tol", 1e-7)
        self.initial_guess = np.zeros(prog.num_vars())
        self.tau_0_index = np.array([prog.FindDecisionVariableIndex(x) for x in self.tau_0], dtype=int)
        self.g_index = np.array([prog.FindDecisionVariableIndex(x) for x in self.g], dtype=int)
        self.s_index = prog.FindDecisionVariableIndex(self.s)
        self.g_upper = np.full(3 * c, np.inf)
        self.force_matrix = np.zeros((3 * c, 3 * c + r))

    def solve(self, *, F_sm, A, frames, tau_m, N_P, tau_limit, W, warm_tau_0, unloaded=None):
        """tau_0 and "ok" (or a note on the iterate used), or None and the solver's status; `unloaded`: the feet
        held at zero force (a tuple, or None). warm_tau_0: (29)'s solution, the start (for (30) on a full support,
        the start is Lawson's from it, see hosc.forces.friction_start)."""
        c = len(frames)
        lower, upper = self.g_lower, self.g_upper
        if unloaded is not None:
            lower, upper = lower.copy(), upper.copy()
            for k in unloaded:
                lower[3 * k : 3 * k + 3] = 0.0
                upper[3 * k : 3 * k + 3] = 0.0
        self.g_bounds.evaluator().set_bounds(lower, upper)
        F_sm, A = F_sm / FORCE_SCALE, A / FORCE_SCALE
        # [R | A] with R = diag(R_i): only the frames' blocks and A change.
        equation = self.force_matrix
        for i, frame in enumerate(frames):
            equation[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = frame
        equation[:, 3 * c :] = A
        self.force_equation.evaluator().UpdateCoefficients(equation, -F_sm)
        self.torque_limits.evaluator().UpdateCoefficients(N_P, -tau_limit - tau_m, tau_limit - tau_m)
        if self.torque_cost is not None:
            # (tau_m + N_P tau_0)^T W (tau_m + N_P tau_0) = tau_0^T (N_P^T W N_P) tau_0 + 2 tau_m^T W N_P tau_0 + ...
            WN = W[:, None] * N_P
            self.torque_cost.evaluator().UpdateCoefficients(2 * N_P.T @ WN, 2 * WN.T @ tau_m, tau_m @ (W * tau_m))
        # The reactions in the contact frames, g_i = R_i^T f_i = C_i tau_0 + d_i, f = -(F_sm + A tau_0).
        frames = np.asarray(frames)
        C = -np.einsum("cji,cjk->cik", frames, A.reshape(c, 3, -1)).reshape(3 * c, -1)
        d = -np.einsum("cji,cj->ci", frames, F_sm.reshape(c, 3)).ravel()
        start = np.asarray(warm_tau_0, dtype=float)
        if self.method == "min_friction" and unloaded is None:
            start, _ = lawson_start(
                C, d, start, self.min_normal_force / FORCE_SCALE, LOAD_WEIGHT_FLOOR, LAWSON_ITERATIONS
            )
        g = (C @ start + d).reshape(c, 3)
        if unloaded is not None:
            g[list(unloaded)] = 0.0
        start_friction = float(np.max(np.hypot(g[:, 0], g[:, 1]) / np.maximum(g[:, 2], 1e-6 / FORCE_SCALE)))
        # The start in the program's own variable order (tau_0, g, mu), without a lookup per variable.
        guess = self.initial_guess
        guess[self.tau_0_index] = start
        guess[self.g_index] = g.ravel()
        guess[self.s_index] = min(start_friction + 1e-3, 10.0)
        result = self.solver.Solve(self.prog, guess, self.options)
        status = "ok"
        if not result.is_success():
            status = str(result.get_solution_result())
            # Out of iterations, the last iterate is still a valid distribution if it meets every constraint,
            # and for (30) worth taking if it needs no more friction than its start: use it, not more
            # iterations, so the worst-case solve time stays bounded.
            x = result.get_x_val()
            usable = (
                status == "SolutionResult.kIterationLimit"
                and np.all(np.isfinite(x))
                and self.prog.CheckSatisfied(self.prog.GetAllConstraints(), x, ITERATE_TOLERANCE)
                and (self.method != "min_friction" or result.GetSolution(self.s) <= start_friction)
            )
            if not usable:
                return None, status
            status = "iteration limit; a feasible iterate used"
        tau_0 = result.GetSolution(self.tau_0)
        if not np.all(np.isfinite(tau_0)):
            return None, "not finite"
        return tau_0, status


class _ConeTorqueProgram:
    """Eq. (31) as the second-order cone program it is at a fixed mu_safety, for Clarabel; built once per support
    size, its coefficients updated per call.

    In tau_0 alone: with the reactions in each foot's contact frame g_i = R_i^T f_i = C_i tau_0 + d_i (affine,
    f = -(F_sm + A tau_0)), minimize (tau_m + N_P tau_0)^T W (tau_m + N_P tau_0) subject to the cones
    mu_safety g_z,i >= |(g_x,i, g_y,i)|, g_z,i >= min_normal_force and the torque limits. The program is convex
    and its cost strictly convex in tau_0 (N_P has full column rank), so it has one solution, which is (31)'s;
    an interior-point method finds it in a bounded number of iterations. An unloaded foot (Eq. 33's F^{i}, F^{j})
    has its force held at zero by an equality instead of its cone.
    """

    def __init__(self, *, num_feet: int, num_internal: int, num_joints: int, config: AllocatorConfig):
        c, r = num_feet, num_internal
        self.mu, self.min_normal_force = config.mu_safety, config.min_normal_force
        prog = MathematicalProgram()
        self.tau_0 = prog.NewContinuousVariables(r, "tau_0")
        self.cost = prog.AddQuadraticCost(np.eye(r), np.zeros(r), self.tau_0)
        self.cones = [
            prog.AddLorentzConeConstraint(np.zeros((3, r)), np.array([1.0, 0, 0]), self.tau_0) for _ in range(c)
        ]
        self.normal = prog.AddLinearConstraint(np.zeros((c, r)), np.full(c, -np.inf), np.full(c, np.inf), self.tau_0)
        self.torque_limits = prog.AddLinearConstraint(
            np.zeros((num_joints, r)), np.full(num_joints, -np.inf), np.full(num_joints, np.inf), self.tau_0
        )
        self.unloaded_force = prog.AddLinearEqualityConstraint(np.zeros((3, r)), np.zeros(3), self.tau_0)
        self.prog = prog
        self.solver = ClarabelSolver()
        self.options = SolverOptions()
        self.options.SetOption(ClarabelSolver.id(), "max_iter", config.max_iterations)

    def solve(self, *, F_sm, A, frames, tau_m, N_P, tau_limit, W, warm_tau_0, unloaded=None):
        """tau_0 and "ok", or None and the solver's status (the start is not used: interior-point)."""
        del warm_tau_0
        c, r = len(frames), A.shape[1]
        normal_rows, normal_lower = np.zeros((c, r)), np.full(c, -np.inf)
        for i, frame in enumerate(frames):
            C = -frame.T @ A[3 * i : 3 * i + 3]
            d = -frame.T @ F_sm[3 * i : 3 * i + 3]
            if unloaded is not None and i in unloaded:
                self.cones[i].evaluator().UpdateCoefficients(np.zeros((3, r)), np.array([1.0, 0.0, 0.0]))
                continue
            self.cones[i].evaluator().UpdateCoefficients(
                np.vstack([self.mu * C[2], C[0], C[1]]), np.array([self.mu * d[2], d[0], d[1]])
            )
            normal_rows[i], normal_lower[i] = C[2], self.min_normal_force - d[2]
        self.normal.evaluator().UpdateCoefficients(normal_rows, normal_lower, np.full(c, np.inf))
        if unloaded is None:
            self.unloaded_force.evaluator().UpdateCoefficients(np.zeros((3, r)), np.zeros(3))
        else:
            rows = np.concatenate([np.arange(3 * k, 3 * k + 3) for k in unloaded])
            self.unloaded_force.evaluator().UpdateCoefficients(A[rows], -F_sm[rows])
        self.torque_limits.evaluator().UpdateCoefficients(N_P, -tau_limit - tau_m, tau_limit - tau_m)
        WN = W[:, None] * N_P
        self.cost.evaluator().UpdateCoefficients(2 * N_P.T @ WN, 2 * WN.T @ tau_m, tau_m @ (W * tau_m))
        result = self.solver.Solve(self.prog, None, self.options)
        if not result.is_success():
            return None, str(result.get_solution_result())
        tau_0 = result.GetSolution(self.tau_0)
        if not np.all(np.isfinite(tau_0)):
            return None, "not finite"
        return tau_0, "ok"


# One silenced block at a time: two overlapping ones, from two threads, could otherwise restore each other's
# descriptor and leave standard output closed.
_STDOUT_LOCK = threading.Lock()


@contextlib.contextmanager
def _c_stdout_silenced():
    """Standard output closed at the file-descriptor level for the block. OSQP 1.0's solution polish, when it
    finds no active constraint, prints "Polishing not needed - no active set detected at optimal point" with C's
    printf whatever its `verbose` setting, and contextlib.redirect_stdout reaches only Python's sys.stdout. Python's
    buffered output is flushed first; what the block writes, from C or from Python, is dropped. Where descriptor 1
    cannot be duplicated (closed, or no standard output at all), the block runs as is. Descriptor 1 is the whole
    process's: blocks in several threads take turns."""

    def flush():
        try:
            if sys.stdout is not None:
                sys.stdout.flush()
        except (OSError, ValueError):
            pass  # a closed or broken stdout: nothing to keep

    with _STDOUT_LOCK:
        flush()
        saved = devnull = None
        try:
            saved = os.dup(1)
            devnull = os.open(os.devnull, os.O_WRONLY)
        except OSError:
            if saved is not None:
                os.close(saved)
            yield
            return
        try:
            os.dup2(devnull, 1)
            yield
        finally:
            flush()
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)


class _TorqueLimitedTangentialProgram:
    """Eq. (29) subject to the joint torque limits and, where asked, to unilateral contact: a QP, built once per
    number of internal-force variables and of pressing feet.

    minimize |D^T (F_sm + A tau_0)|^2 + TOTAL_FORCE_WEIGHT |F_sm + A tau_0|^2
    subject to -tau_max <= tau_m + N_P tau_0 <= tau_max and -n_i . (F_sm + A tau_0)_i >= min_normal_force for
    the pressing feet i. (For an unloaded foot the caller passes the problem in the coordinates w of
    tau_0 = particular + Z w, _unloaded_parametrization, so no equality is needed.)

    The small second term stands in for the least-total-force choice that (29)'s closed form makes in the
    directions the tangential cost leaves free (_tangential_then_total). OSQP (with solution polishing) solves
    it in roughly 0.1-0.25 ms on hosc-bench's states (the whole allocation, forces_min_tangential_torque_limited,
    about 0.64 ms median); it runs only on ticks where the closed form, and the QP's own unconstrained
    minimizer, exceed a limit. When no internal force brings every joint within its limit (the motion itself
    asks too much), a second program adds an excess e >= 0 to the limits with the exact penalty
    EXCESS_WEIGHT sum(e), and its solution, the least excess there is, is used. That program is kept apart
    because its penalty makes OSQP take ten times the iterations.
    """

    TOTAL_FORCE_WEIGHT = 1e-4
    EXCESS_WEIGHT = 1e4  # per N m of excess, against squared newtons of tangential force
    # Per newton a pressing foot falls short of min_normal_force, against squared newtons of tangential force:
    # raising a normal force by d through internal forces of k d newtons is taken while k^2 d < PRESS_WEIGHT / 2,
    # e.g. a foot pulling with 26 N fixed by tangential forces up to 4 times that, not by 30 times.
    PRESS_WEIGHT = 1e3

    def __init__(self, *, num_internal: int, num_joints: int, num_pressing: int = 0):
        self.num_joints, self.num_internal, self.num_pressing = num_joints, num_internal, num_pressing
        self.hard = self._program(with_excess=False)
        self.soft = self._program(with_excess=True)
        self.solver = OsqpSolver()
        self.options = SolverOptions()
        for name, value in (("eps_abs", 1e-5), ("eps_rel", 1e-5), ("polishing", 1), ("max_iter", 4000), ("verbose", 0)):
            self.options.SetOption(OsqpSolver.id(), name, value)
        if num_pressing:
            # With the feet's normal forces bounded, OSQP (first order, to 1e-5) left the directions the small
            # total-force weight alone penalizes far from the optimum: hundreds of newtons of internal force
            # between two feet, measured on a walk onto a ramp. Clarabel's interior point solves them exactly.
            self.solver = ClarabelSolver()
            self.options = SolverOptions()

    def _program(self, *, with_excess: bool) -> dict:
        nj, r = self.num_joints, self.num_internal
        prog = MathematicalProgram()
        tau_0 = prog.NewContinuousVariables(r, "tau_0")
        cost = prog.AddQuadraticCost(np.eye(r), np.zeros(r), tau_0)
        # lower <= N_P tau_0 (+ e) and N_P tau_0 (- e) <= upper: one row per joint each.
        if with_excess:
            excess = prog.NewContinuousVariables(nj, "e")
            prog.AddLinearCost(np.full(nj, self.EXCESS_WEIGHT), 0.0, excess)
            prog.AddBoundingBoxConstraint(0.0, np.inf, excess)
            variables = np.concatenate([tau_0, excess])
        else:
            variables = tau_0
        n = len(variables)
        upper = prog.AddLinearConstraint(np.zeros((nj, n)), np.full(nj, -np.inf), np.zeros(nj), variables)
        lower = prog.AddLinearConstraint(np.zeros((nj, n)), np.zeros(nj), np.full(nj, np.inf), variables)
        pressing = None
        if self.num_pressing:
            # N (F_sm + A tau_0) - s <= -min_normal_force with s >= 0 at the price PRESS_WEIGHT per newton: the
            # bound is soft, because in a three-foot support the normal forces are the statics' (the CoG's place
            # in the triangle) and tangential forces move them only through the feet's heights, so that lifting
            # a foot the statics leave at zero to min_normal_force can take kilonewtons of internal force.
            k = self.num_pressing
            short = prog.NewContinuousVariables(k, "s")
            prog.AddBoundingBoxConstraint(0.0, np.inf, short)
            prog.AddLinearCost(np.full(k, self.PRESS_WEIGHT), 0.0, short)
            pressing = prog.AddLinearConstraint(
                np.zeros((k, r + k)), np.full(k, -np.inf), np.zeros(k), np.concatenate([tau_0, short])
            )
        return dict(prog=prog, tau_0=tau_0, cost=cost, upper=upper, lower=lower, pressing=pressing, excess=with_excess)

    def _solve(self, program, *, Q, c, tau_m, N_P, tau_limit, warm_tau_0, pressing):
        nj = self.num_joints
        program["cost"].evaluator().UpdateCoefficients(Q, c)
        if pressing is not None:
            G, h = pressing
            k = len(h)
            program["pressing"].evaluator().UpdateCoefficients(np.hstack([G, -np.eye(k)]), np.full(k, -np.inf), h)
        if program["excess"]:
            upper_A, lower_A = np.hstack([N_P, -np.eye(nj)]), np.hstack([N_P, np.eye(nj)])
            guess = np.concatenate(
                [warm_tau_0, np.minimum(np.maximum(np.abs(tau_m + N_P @ warm_tau_0) - tau_limit, 0), 1e6)]
            )
        else:
            upper_A = lower_A = N_P
            guess = warm_tau_0
        program["upper"].evaluator().UpdateCoefficients(upper_A, np.full(nj, -np.inf), tau_limit - tau_m)
        program["lower"].evaluator().UpdateCoefficients(lower_A, -tau_limit - tau_m, np.full(nj, np.inf))
        if pressing is not None:
            guess = np.concatenate([guess, np.maximum(pressing[0] @ warm_tau_0 - pressing[1], 0.0)])
        if self.num_pressing:
            return self.solver.Solve(program["prog"], guess, self.options)  # Clarabel: quiet at its defaults
        with _c_stdout_silenced():
            return self.solver.Solve(program["prog"], guess, self.options)

    def solve(self, *, F_sm, A, D_T, tau_m, N_P, tau_limit, warm_tau_0, pressing=None):
        """tau_0, the largest torque excess [N m] (at most TORQUE_EXCESS_TOLERANCE where the limits hold) and
        "ok"; or None, inf and the solver's status. pressing: (N, min_normal_force) with N (k x 3c) the pressing
        feet's normals n_i^T in their blocks, or None."""
        B, b = D_T @ A, D_T @ F_sm
        w = self.TOTAL_FORCE_WEIGHT
        # N (F_sm + A tau_0) <= -min_normal_force: each pressing foot's force on the ground along its normal.
        rows = None if pressing is None else (pressing[0] @ A, -pressing[1] - pressing[0] @ F_sm)
        arguments = dict(
            Q=2 * (B.T @ B + w * A.T @ A),
            c=2 * (B.T @ b + w * A.T @ F_sm),
            tau_m=tau_m,
            N_P=N_P,
            tau_limit=tau_limit,
            warm_tau_0=warm_tau_0,
            pressing=rows,
        )
        # The closed form that brought us here least-squares the total force in (29)'s free directions, the QP
        # weighs it by TOTAL_FORCE_WEIGHT, so the QP's unconstrained minimizer can meet the limits where the
        # closed form did not. Then it is the solution, and OSQP is not called. "Meet" is to within
        # TORQUE_EXCESS_TOLERANCE, one bit of the drives' torque command: OSQP's solution (to eps 1e-5 on its
        # scaled problem) cannot tell such a miss from a hit either (on a stance of a perturbed StemWalk whose
        # minimizer missed by 1e-4 N m, OSQP returned a point 2e-4 N m inside, with no active constraint).
        free = np.linalg.lstsq(arguments["Q"], -arguments["c"], rcond=None)[0]
        free_excess = float(np.max(np.abs(tau_m + N_P @ free) - tau_limit, initial=0.0))
        if free_excess <= TORQUE_EXCESS_TOLERANCE and (rows is None or np.all(rows[0] @ free <= rows[1])):
            return free, free_excess, "ok"
        program = self.hard
        result = self._solve(program, **arguments)
        if not result.is_success():
            program = self.soft
            result = self._solve(program, **arguments)
        if not result.is_success():
            return None, np.inf, str(result.get_solution_result())
        tau_0 = result.GetSolution(program["tau_0"])
        excess = float(np.max(np.abs(tau_m + N_P @ tau_0) - tau_limit, initial=0.0))
        return tau_0, excess, "ok"


def _support_feet(name: str, feet, c: int) -> tuple[int, ...] | None:
    """feet (None, a support foot's index or several) as a sorted tuple of distinct indices, or None for none."""
    if feet is None:
        return None
    indices = (feet,) if np.ndim(feet) == 0 else tuple(feet)
    if not indices:
        return None
    if not all(isinstance(k, (int, np.integer)) and 0 <= k < c for k in indices) or len(set(indices)) < len(indices):
        raise ValueError(f"{name}={feet!r} is out of range; allowed: 0 to {c - 1} (the support feet), each once")
    if len(indices) == c:
        raise ValueError(f"{name}={feet!r} unloads every support foot; allowed: at most {c - 1} of the {c} feet")
    return tuple(sorted(int(k) for k in indices))


class ContactForceAllocator:
    """Chooses tau_0 of Eq. (20) by the configured method; a component of the controller tick.

    Args:
        config: method, solver and limits.
        torque_limit: |tau| bound per joint (n - 6) for Eq. (30) and the output clamp.
        torque_weight: diagonal of W for Eq. (31) (n - 6); None for W = I.
    """

    def __init__(self, config: AllocatorConfig, *, torque_limit: np.ndarray, torque_weight: np.ndarray | None = None):
        AllocatorConfig.validate(config)  # only the allocator's own fields, whatever config extends it
        self.config = config
        self.torque_limit = np.asarray(torque_limit, dtype=float)
        self.W = np.ones_like(self.torque_limit) if torque_weight is None else np.asarray(torque_weight)
        self._programs: dict[tuple[int, int], _FrictionProgram] = {}
        # By number of variables and of pressing feet.
        self._tangential_programs: dict[tuple[int, int], _TorqueLimitedTangentialProgram] = {}

    def _program(self, num_feet: int, num_internal: int):
        key = (num_feet, num_internal)
        if key not in self._programs and self.config.solver == "clarabel":
            self._programs[key] = _ConeTorqueProgram(
                num_feet=num_feet, num_internal=num_internal, num_joints=len(self.torque_limit), config=self.config
            )
        if key not in self._programs:
            self._programs[key] = _FrictionProgram(
                method=self.config.force_method,
                num_feet=num_feet,
                num_internal=num_internal,
                num_joints=len(self.torque_limit),
                config=self.config,
            )
        return self._programs[key]

    def _tangential(self, F_sm, A, frames, alphas, tau_m, N_P, unloaded, closed_form=None) -> Distribution:
        """tau_0 of (29), or with limit_torques of its torque-limited QP where the closed form exceeds a limit
        (if the QP fails, the closed form is used and `fallback` says so); closed_form: (29)'s tau_0 without
        `unloaded` if known."""
        limits, unilateral = self.config.limit_torques, self.config.unilateral
        if closed_form is not None and unloaded is None and not (limits or unilateral):
            return Distribution(np.asarray(closed_form, dtype=float))
        tau_0, alphas = _weighted_min_tangential(F_sm, A, frames, alphas, unloaded, self.config.foot_weighting)
        if not (limits or unilateral):
            return Distribution(tau_0)
        # Only the joints the internal forces act on: a swing leg's torque (rows of N_P that are zero) is the
        # same for every distribution, so its limit is the output clamp's business, not the allocation's.
        limit = np.full(len(self.torque_limit), np.inf)
        if limits:
            limit = np.where(np.abs(N_P).max(axis=1) > 1e-9, self.torque_limit, np.inf)
        # The guard's checks, as the compiled tick makes them (force_kernels).
        torques_hold = force_kernels.torques_within_limits(tau_m + N_P @ tau_0, np.ascontiguousarray(N_P), limit)
        pressing, presses = None, True
        if unilateral:
            # The pressing feet's normals n_i^T in their blocks: N F_s stacks n_i . F_s,i.
            feet = [i for i in range(len(frames)) if unloaded is None or i not in unloaded]
            N = np.zeros((len(feet), A.shape[0]))
            for row, i in enumerate(feet):
                N[row, 3 * i : 3 * i + 3] = frames[i][:, 2]
            pressing = (N, self.config.min_normal_force)
            # N's rows are the pressing feet's already (the unloaded one left out).
            presses = force_kernels.feet_press(
                -(N @ (F_sm + A @ tau_0)),
                force_kernels.no_feet(),
                self.config.min_normal_force - NORMAL_FORCE_TOLERANCE,
            )
        if torques_hold and presses:
            return Distribution(tau_0)
        particular, Z = np.zeros(A.shape[1]), np.eye(A.shape[1])
        if unloaded is not None:
            particular, Z = _unloaded_parametrization(F_sm, A, unloaded)
        if Z.shape[1] == 0:
            return Distribution(tau_0)  # the unloaded feet fix every internal force
        key = (Z.shape[1], 0 if pressing is None else len(pressing[0]))
        if key not in self._tangential_programs:
            self._tangential_programs[key] = _TorqueLimitedTangentialProgram(
                num_internal=key[0], num_joints=len(self.torque_limit), num_pressing=key[1]
            )
        w, excess, status = self._tangential_programs[key].solve(
            F_sm=F_sm + A @ particular,
            A=A @ Z,
            D_T=TangentialSelection(frames, alphas),
            tau_m=tau_m + N_P @ particular,
            N_P=N_P @ Z,
            tau_limit=limit,
            warm_tau_0=Z.T @ (tau_0 - particular),
            pressing=pressing,
        )
        limited = None if w is None else particular + Z @ w
        if limited is None or not np.all(np.isfinite(limited)):
            return Distribution(tau_0, fallback=True, status=status)
        flags = dict(torque_limited=not torques_hold, normal_limited=not presses)
        if excess > TORQUE_EXCESS_TOLERANCE:
            # No internal force keeps every joint within its limit: the least excess is used, and reported.
            status = f"torque limits exceeded by {excess:.2f} N m at least"
            return Distribution(limited, status=status, torque_infeasible=True, **flags)
        return Distribution(limited, **flags)

    def Allocate(
        self,
        *,
        M,
        h,
        J_s,
        qdd,
        tau_m,
        N_P,
        normals,
        alphas=None,
        F_desired=None,
        selected_feet=None,
        method=None,
    ) -> AllocationResult:
        """tau and F_s for the given motion; `method` overrides the configured one for this call.

        Args:
            normals: unit surface normal per support foot (c x 3), in the order of J_s's feet.
            alphas: geometric weights alpha_i of Eq. (28) per support foot; None for all 1.
            F_desired, selected_feet: for ``selective``: desired F_s of the selected feet (indices into the
                support feet), stacked (3 k).
        """
        c = J_s.shape[0] // 3
        if np.asarray(normals).reshape(-1, 3).shape[0] != c:
            raise ValueError(
                f"normals has {np.asarray(normals).reshape(-1, 3).shape[0]} rows; expected one per support foot ({c})"
            )
        F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=tau_m, N_P=N_P)
        problem = ForceProblem(
            F_sm=F_sm,
            A=A,
            tau_m=tau_m,
            N_P=N_P,
            frames=ContactFrames(normals),
            alphas=alphas,
            F_desired=F_desired,
            selected_feet=selected_feet,
        )
        return self.AllocateInternalForces(problem, method=method)

    def AllocateInternalForces(
        self, problem: ForceProblem, *, method: str | None = None, with_friction: bool = True
    ) -> AllocationResult:
        """Allocate() for a problem whose F_sm and A are known (Eqs. 21, 23), so a tick can allocate twice at the
        cost of once; `method` overrides the configured one for this call.

        with_friction=False leaves mu_required out (None) for callers that compute it themselves.
        problem.unloaded: a support foot's index, or several, that must carry no force, for Eq. (33)'s
        distributions F^{i} and F^{j} inside the support (the legs that landed or lift next, one at a time in the
        static walk, a pair in a trot). min_friction and min_torque then solve their own program with those feet's
        forces held at zero, so that the blend ends in the distribution the method will use once they lift; the
        other methods use the constrained (29). problem.alphas None weights every foot 1.
        """
        name = method or self.config.force_method
        if name not in FORCE_METHODS:
            raise ValueError(f"force_method={name!r} is not allowed; allowed: {', '.join(FORCE_METHODS)}")
        frames = problem.frames
        c = len(frames)
        alphas = np.ones(c) if problem.alphas is None else np.asarray(problem.alphas, dtype=float)
        problem = dc.replace(problem, alphas=alphas, unloaded=_support_feet("unloaded", problem.unloaded, c))
        F_sm, A, tau_m, N_P, unloaded = problem.F_sm, problem.A, problem.tau_m, problem.N_P, problem.unloaded
        force_method = FORCE_METHODS[name]
        if N_P.shape[1] == 0:
            distribution = Distribution(np.zeros(0))
        elif unloaded is not None:
            distribution = force_method.distribute_unloaded(self, problem)
        else:
            distribution = force_method.distribute(self, problem)
        tau_0, fallback, status = distribution.tau_0, distribution.fallback, distribution.status
        F_s = F_sm + A @ tau_0
        tau = tau_m + N_P @ tau_0
        return AllocationResult(
            tau=tau,
            tau_0=tau_0,
            F_s=F_s,
            mu_required=RequiredFriction(F_s, frames=frames) if with_friction else None,
            fallback=fallback,
            solver_status=status,
            F_sm=F_sm,
            A=A,
            torque_limited=distribution.torque_limited,
            torque_infeasible=distribution.torque_infeasible,
            normal_limited=distribution.normal_limited,
        )

    def Tangential(self, problem: ForceProblem, *, unloaded: tuple[int, ...] | None = None) -> Distribution:
        """(29) for the problem (with the feet `unloaded` held at zero), within the torque limits and pressing as the
        configuration asks (limit_torques, unilateral): what min_tangential distributes and the programs start
        from."""
        closed_form = problem.tangential_tau_0 if unloaded is None else None
        return self._tangential(
            problem.F_sm, problem.A, problem.frames, problem.alphas, problem.tau_m, problem.N_P, unloaded, closed_form
        )

    def Program(self, problem: ForceProblem, start: Distribution) -> Distribution:
        """The configured program of (30) or (31) (solver), from (29)'s `start`; where it fails, the start, flagged
        as a fallback. A failed torque-limited QP for the start counts as a fallback too, whatever the program does."""
        c, r = len(problem.frames), problem.N_P.shape[1]
        tau_0, status = self._program(c, r).solve(
            F_sm=problem.F_sm,
            A=problem.A,
            frames=problem.frames,
            tau_m=problem.tau_m,
            N_P=problem.N_P,
            tau_limit=self.torque_limit,
            W=self.W,
            warm_tau_0=start.tau_0,
            unloaded=problem.unloaded,
        )
        fallback = start.fallback
        if tau_0 is None:
            tau_0, fallback = start.tau_0, True
        return dc.replace(start, tau_0=tau_0, fallback=fallback, status=status)


# The paper's force methods (Sec. VI), in the order the scenario's choices list them. ----------------------------


@register
class NoInternalForces(ForceMethod):
    """tau_0 = 0: the motion's forces as they come."""

    name = "none"
    closed_form = force_kernels.METHOD_NONE

    def distribute(self, allocator, problem):
        return Distribution(np.zeros(problem.N_P.shape[1]))


@register
class LeastForce(ForceMethod):
    """The least total force, tau_0 = -A^+ F_sm (Eqs. 25-26)."""

    name = "min_force"
    closed_form = force_kernels.METHOD_MIN_FORCE

    def distribute(self, allocator, problem):
        return Distribution(-_least_squares(problem.A, problem.F_sm))


@register
class LeastTangentialForce(ForceMethod):
    """The least weighted tangential force about the surface normals (Eqs. 27-29), within the torque limits and
    pressing where limit_torques and unilateral ask (its QP where the closed form misses)."""

    name = "min_tangential"
    closed_form = force_kernels.METHOD_MIN_TANGENTIAL
    guarded = True

    def distribute(self, allocator, problem):
        return allocator.Tangential(problem)


@register
class LeastFriction(ForceMethod):
    """The least largest friction ratio subject to the torque limits (Eq. 30), by SNOPT or IPOPT from (29)."""

    name = "min_friction"
    program = True

    def validate(self, config, field):
        if config.solver == "clarabel":
            raise ValueError(
                f"{field('solver')}='clarabel' solves min_torque (Eq. 31, a second-order cone program); "
                "min_friction (Eq. 30) is not convex: use snopt or ipopt"
            )

    def distribute(self, allocator, problem):
        return allocator.Program(problem, allocator.Tangential(problem, unloaded=problem.unloaded))

    distribute_unloaded = distribute


@register
class LeastTorque(LeastFriction):
    """The least weighted torque subject to friction ratios within mu_safety (Eq. 31): SNOPT, IPOPT or Clarabel."""

    name = "min_torque"

    def validate(self, config, field):
        pass


@register
class SelectedForces(ForceMethod):
    """The chosen feet's forces as desired, tau_0 = (S_leg A)^+ (F_des - S_leg F_sm) (Eq. 32)."""

    name = "selective"
    scenario_choice = False

    def distribute(self, allocator, problem):
        if problem.F_desired is None or problem.selected_feet is None:
            raise ValueError("selective needs F_desired and selected_feet")
        rows = np.concatenate([np.arange(3 * k, 3 * k + 3) for k in problem.selected_feet])
        return Distribution(_least_squares(problem.A[rows], np.asarray(problem.F_desired) - problem.F_sm[rows]))
