"""The hybrid operational space controller (Hutter 2012, Secs. III, V and VII-B).

One tick: the support feet's constraints and the tasks of the scenario's hierarchy give a generalized
acceleration by recursive prioritization (Algorithm 1); support-consistent inverse dynamics turns it into
joint torques (Eq. 8). This release drives every leg by torque (the `torque` mode of the paper's comparison):
swing feet are operational-space tasks.
"""

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import LeafSystem

from hosc.contact_forces import (
    AllocatorConfig,
    ContactForceAllocator,
    ContactFrames,
    MinTangentialTau0,
    MotionForces,
    ProjectedProgress,
    RequiredFriction,
    SupportTransitionWeights,
)
from hosc.inverse_dynamics import SolveInverseDynamics
from hosc.linalg import complete_qr
from hosc.naming import FEET, JOINT_TYPES, LEGS, NUM_JOINTS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.references import (
    BASE_REFERENCE_SIZE,
    LOAD_TRANSITION_SIZE,
    SUPPORT_STATE_SIZE,
    SWING_FOOT_REFERENCE_SIZE,
    foot_reference_slices,
    split_base_reference,
)
from hosc.robot_model import RobotModel
from hosc.scenario import ControllerConfig, TaskConfig, validate_tasks
from hosc.task_prioritization import PdAcceleration, PrioritizeTasks, QuaternionOrientationError, Task
from hosc.terrain import Terrain

# A foot carrying less than this [N] counts as unloaded in the required-friction figures (Eq. 33 unloads a
# leg to zero before it lifts, where |f_t| / f_n is meaningless).
UNLOADED_FORCE = 2.0

_UP = np.tile([0.0, 0.0, 1.0], (len(LEGS), 1))

# Values of the diagnostics' `status` entry.
STATUS_OK = 0.0
STATUS_NO_SUPPORT = 1.0  # no foot in support: joint damping
STATUS_RANK_DEFICIENT = 2.0  # the support constraints or P S^T lost rank: joint damping
STATUS_NOT_FINITE = 3.0  # a NaN or infinity appeared in the solution: joint damping
STATUS_NAMES = {
    STATUS_OK: "ok",
    STATUS_NO_SUPPORT: "fallback_no_support",
    STATUS_RANK_DEFICIENT: "fallback_rank_deficient",
    STATUS_NOT_FINITE: "fallback_not_finite",
}


def MakeDiagnosticsView(task_names):
    """The named layout of the `diagnostics` output for a task list."""
    names = ["status", "num_support", "torque_rank", "internal_force_dim", "tick_us"]
    names += ["allocator_fallback", "allocator_fallbacks", "mu_required_max", "mu_required_true_max"]
    names += ["load_progress"]
    names += [f"F_{leg}_{axis}" for leg in LEGS for axis in "xyz"]
    names += [f"{task}_rank" for task in task_names]
    names += [f"{task}_residual" for task in task_names]
    names += [f"{task}_error" for task in task_names]
    names += [f"qdd_{i}" for i in range(NUM_VELOCITIES)]
    return namedview("Diagnostics", names)


def _norm(x: np.ndarray) -> float:
    # numpy.linalg.norm costs several microseconds of Python overhead per call; this is the tick's hot path.
    return math.sqrt(float(x @ x))


def _all_finite(x: np.ndarray) -> bool:
    # x @ x is NaN or inf exactly when some entry is: one dot product instead of isfinite and all.
    return math.isfinite(float(x @ x))


@dc.dataclass
class _TickTerms:
    M: np.ndarray
    h: np.ndarray
    J_s: np.ndarray
    Jdot_v_s: np.ndarray


class HybridOperationalSpaceController(LeafSystem):
    """Prioritized task-space control with support-consistent inverse dynamics.

    .. pydrake_system::

        name: HybridOperationalSpaceController
        input_ports:
        - state
        - support_state
        - base_references
        - swing_foot_references
        - load_transition
        output_ports:
        - tau_desired
        - diagnostics

    Every `period` it builds the tasks (Sec. VII-B: support constraints, base position or CoG, swing foot,
    base orientation, joint posture, in the scenario's order and gains), solves Algorithm 1 for q_dd and
    Eq. (8) for tau_m with the scenario's projection (Eq. 5, 6 or 7), and holds tau_desired = tau_m clamped
    to the effort limits until the next tick (the one-sample delay of the hardware). With no foot in
    support, a rank-deficient stack or a non-finite result it outputs joint damping instead, never NaN, and
    says so in `diagnostics.status`.
    """

    def __init__(self, *, model: RobotModel, config: ControllerConfig, q_joint_nominal: np.ndarray, terrain: Terrain):
        super().__init__()
        validate_tasks(config.tasks)
        if config.period <= 0:
            raise ValueError(f"period={config.period!r} is out of range; allowed: period > 0")
        self._model = model
        self._config = config
        self._tasks: list[TaskConfig] = list(config.tasks)
        self._q_joint_nominal = np.asarray(q_joint_nominal, dtype=float).copy()
        weight = np.asarray(config.torque_weight, dtype=float)
        self._torque_weight = None if np.all(weight == 1.0) else np.tile(weight, len(LEGS))
        assert len(JOINT_TYPES) == len(weight)
        self._terrain = terrain
        self._allocator = ContactForceAllocator(
            AllocatorConfig(method=config.force_method, solver=config.solver, mu_safety=config.mu_safety),
            torque_limit=model.effort_limit,
            torque_weight=self._torque_weight,
        )
        self._foot_weights = np.asarray(config.foot_weights, dtype=float)
        self.required_mu_max = 0.0  # largest mu_required_true_max of a tick with two or more support feet
        self.Diagnostics = MakeDiagnosticsView([task.name for task in self._tasks])
        self._num_diagnostics = len(self.Diagnostics._fields)
        self._diagnostics_index_of = {name: i for i, name in enumerate(self.Diagnostics._fields)}
        self._task_rank_index = [self._diagnostics_index_of[f"{t.name}_rank"] for t in self._tasks]
        self._task_residual_index = [self._diagnostics_index_of[f"{t.name}_residual"] for t in self._tasks]
        self._task_error_index = [self._diagnostics_index_of[f"{t.name}_error"] for t in self._tasks]

        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._support = self.DeclareVectorInputPort("support_state", SUPPORT_STATE_SIZE)
        self._base_references = self.DeclareVectorInputPort("base_references", BASE_REFERENCE_SIZE)
        self._foot_references = self.DeclareVectorInputPort("swing_foot_references", SWING_FOOT_REFERENCE_SIZE)
        self._load_transition = self.DeclareVectorInputPort("load_transition", LOAD_TRANSITION_SIZE)
        self._tau_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._diagnostics_index = self.DeclareDiscreteState(self._num_diagnostics)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._Update)
        self.DeclareStateOutputPort("tau_desired", self._tau_index)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics_index)
        self.tick_durations_s: list[float] = []

    # Task construction (Sec. VII-B).
    def _build_task(self, task: TaskConfig, terms: _TickTerms, support, base_ref, foot_ref, v):
        model = self._model
        if task.name == "support":
            r_dot = terms.J_s @ v
            return Task("support", terms.J_s, terms.Jdot_v_s, -task.kd * r_dot), 0.0
        if task.name in ("base_position", "com_position"):
            p_des, v_des, a_des, *_ = split_base_reference(base_ref)
            if task.name == "base_position":
                J, Jdv = model.CalcBasePositionJacobian(), model.CalcBasePositionJdotV()
                p = model.BasePosition()
            else:
                J, Jdv = model.CalcCenterOfMassJacobian(), model.CalcCenterOfMassJdotV()
                p = model.CalcCenterOfMass()
            error = p_des - p
            r_dd = PdAcceleration(kp=task.kp, kd=task.kd, error=error, error_rate=v_des - J @ v, feedforward=a_des)
            return Task(task.name, J, Jdv, r_dd), _norm(error)
        if task.name == "base_orientation":
            *_, quaternion, w_des, alpha_des = split_base_reference(base_ref)
            error = QuaternionOrientationError(quaternion / _norm(quaternion), model.BaseQuaternion())
            J, Jdv = model.CalcBaseOrientationJacobian(), model.CalcBaseOrientationJdotV()
            r_dd = PdAcceleration(kp=task.kp, kd=task.kd, error=error, error_rate=w_des - J @ v, feedforward=alpha_des)
            return Task(task.name, J, Jdv, r_dd), _norm(error)
        if task.name == "swing_foot":
            swing = [i for i in range(len(LEGS)) if not support[i]]
            if not swing:
                return None, 0.0
            Js, Jdvs, r_dds, errors = [], [], [], []
            for i in swing:
                p_slice, v_slice, a_slice = foot_reference_slices(i)
                J = model.CalcFootJacobian(FEET[i])
                error = foot_ref[p_slice] - model.CalcFootPosition(FEET[i])
                Js.append(J)
                Jdvs.append(model.CalcFootJdotV(FEET[i]))
                r_dds.append(
                    PdAcceleration(
                        kp=task.kp,
                        kd=task.kd,
                        error=error,
                        error_rate=foot_ref[v_slice] - J @ v,
                        feedforward=foot_ref[a_slice],
                    )
                )
                errors.append(_norm(error))
            return Task("swing_foot", np.vstack(Js), np.concatenate(Jdvs), np.concatenate(r_dds)), float(max(errors))
        if task.name == "joint_posture":
            error = self._q_joint_nominal - model.q()[7:]
            r_dd = PdAcceleration(
                kp=task.kp, kd=task.kd, error=error, error_rate=-v[6:], feedforward=np.zeros(NUM_JOINTS)
            )
            return Task("joint_posture", model.S, np.zeros(NUM_JOINTS), r_dd), _norm(error)
        raise AssertionError(task.name)

    def CalcTorques(self, q, v, support, base_ref, foot_ref, transition=None):
        """One controller tick without the framework: returns (tau, diagnostics vector)."""
        # Diagnostics are written by index: namedview attribute access costs about 2 us per field.
        d = np.zeros(self._num_diagnostics)
        index = self._diagnostics_index_of
        support = [bool(s > 0.5) for s in support]
        feet = [FEET[i] for i in range(len(LEGS)) if support[i]]
        d[index["num_support"]] = len(feet)
        if not (_all_finite(q) and _all_finite(v)):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        if not feet:
            return self._fallback(v, d, STATUS_NO_SUPPORT)
        self._model.SetState(q, v)
        try:
            return self._solve(v, support, feet, base_ref, foot_ref, transition, d)
        except np.linalg.LinAlgError:
            return self._fallback(v, d, STATUS_NOT_FINITE)

    def _solve(self, v, support, feet, base_ref, foot_ref, transition, d):
        model = self._model
        index = self._diagnostics_index_of
        J_s = model.CalcSupportJacobian(feet)
        terms = _TickTerms(
            M=model.CalcMassMatrix(),
            h=model.CalcCoriolisTerm() + model.CalcGravityTerm(),
            J_s=J_s,
            Jdot_v_s=model.CalcSupportJdotV(feet),
        )
        tasks = self._build_tasks(terms, support, base_ref, foot_ref, v, d)
        # One QR of J_s^T serves Algorithm 1's first task (the support constraints), the QR projection
        # (Eq. 6) and the pseudo-inverse (J_s^T)^+ of Eqs. (21) and (23).
        support_qr = complete_qr(J_s.T)
        result = PrioritizeTasks(
            [t for t in tasks if t is not None],
            model.nv,
            self._config.singular_value_tolerance,
            first_task_qr=support_qr if tasks[0] is not None and tasks[0].name == "support" else None,
        )
        built = 0
        for k, task in enumerate(tasks):
            if task is not None:
                d[self._task_rank_index[k]] = result.ranks[built]
                d[self._task_residual_index[k]] = result.residuals[built]
                built += 1
        d[-NUM_VELOCITIES:] = result.qdd
        if result.ranks[0] < 3 * len(feet):
            return self._fallback(v, d, STATUS_RANK_DEFICIENT)
        solution = SolveInverseDynamics(
            M=terms.M,
            h=terms.h,
            J_s=J_s,
            qdd=result.qdd,
            projection=self._config.projection,
            torque_weight=self._torque_weight,
            singular_value_tolerance=self._config.singular_value_tolerance,
            support_qr=support_qr,
        )
        d[index["torque_rank"]] = solution.rank
        d[index["internal_force_dim"]] = solution.N_P.shape[1]
        if not _all_finite(solution.tau_m):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        tau = self._allocate(terms, result.qdd, solution, support_qr, support, feet, transition, d)
        if not _all_finite(tau):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        limit = model.effort_limit
        d[index["status"]] = STATUS_OK
        return np.clip(tau, -limit, limit), d

    def _build_tasks(self, terms, support, base_ref, foot_ref, v, d):
        """The task list in priority order; None for a task with nothing to do (no swing foot)."""
        tasks = []
        for k, task_config in enumerate(self._tasks):
            task, error = self._build_task(task_config, terms, support, base_ref, foot_ref, v)
            d[self._task_error_index[k]] = error
            tasks.append(task)
        return tasks

    def BuildTasks(self, support, base_ref, foot_ref) -> list:
        """The tasks of the current model state (after SetState on the controller's model), for inspection."""
        model = self._model
        support = [bool(s > 0.5) for s in support]
        feet = [FEET[i] for i in range(len(LEGS)) if support[i]]
        terms = _TickTerms(
            M=model.CalcMassMatrix(),
            h=model.CalcCoriolisTerm() + model.CalcGravityTerm(),
            J_s=model.CalcSupportJacobian(feet),
            Jdot_v_s=model.CalcSupportJdotV(feet),
        )
        d = np.zeros(self._num_diagnostics)
        tasks = self._build_tasks(terms, support, base_ref, foot_ref, model.v(), d)
        return [task for task in tasks if task is not None]

    def _allocate(self, terms, qdd, solution, support_qr, support, feet, transition, d):
        """Sec. VI: tau = tau_m + N_P tau_0 by the force method, blended across support changes (Eq. 33)."""
        model = self._model
        index = self._diagnostics_index_of
        true_normals = self._terrain.normals_at(model.CalcFootPositions(feet))
        flat = self._config.normals == "flat"
        normals = _UP[: len(feet)] if flat else true_normals
        frames = ContactFrames(normals)
        legs = [i for i in range(len(LEGS)) if support[i]]
        alphas = self._foot_weights[legs]
        F_sm, A = MotionForces(
            M=terms.M,
            h=terms.h,
            J_s=terms.J_s,
            qdd=qdd,
            tau_m=solution.tau_m,
            N_P=solution.N_P,
            support_qr=support_qr,
        )
        allocation = self._allocator.AllocateInternalForces(
            F_sm=F_sm,
            A=A,
            tau_m=solution.tau_m,
            N_P=solution.N_P,
            normals=normals,
            alphas=alphas,
            frames=frames,
        )
        tau_0 = allocation.tau_0
        landed, next_leg = (-1, -1) if transition is None else (int(transition[6]), int(transition[7]))
        if (
            self._config.support_change == "eq33"
            and len(feet) == len(LEGS)
            and (landed >= 0 or next_leg >= 0)
            and A.shape[1] > 0
        ):
            x = ProjectedProgress(model.BasePosition(), transition[0:3], transition[3:6])
            d[index["load_progress"]] = x
            tau_0_i = tau_0 if landed < 0 else MinTangentialTau0(F_sm, A, frames, alphas, unloaded=landed)
            tau_0_j = tau_0 if next_leg < 0 else MinTangentialTau0(F_sm, A, frames, alphas, unloaded=next_leg)
            # Eq. (33) blends three distributions F = F_sm + A tau_0 with weights that sum to one, so the
            # blend is reached exactly by blending tau_0: this is Eq. (32) with every foot selected.
            w_4, w_i, w_j = SupportTransitionWeights(x)
            tau_0 = w_4 * tau_0 + w_i * tau_0_i + w_j * tau_0_j
        F_s = F_sm + A @ tau_0
        mu_used = float(RequiredFriction(F_s, frames=frames, unloaded_below=UNLOADED_FORCE).max())
        mu_true = float(RequiredFriction(F_s, true_normals, unloaded_below=UNLOADED_FORCE).max()) if flat else mu_used
        d[index["allocator_fallback"]] = float(allocation.fallback)
        d[index["allocator_fallbacks"]] = self._allocator.fallbacks
        d[index["mu_required_max"]] = mu_used
        d[index["mu_required_true_max"]] = mu_true
        if len(feet) >= 2:
            self.required_mu_max = max(self.required_mu_max, mu_true)
        start = index["F_LF_x"]
        for k, leg in enumerate(legs):
            d[start + 3 * leg : start + 3 * leg + 3] = F_s[3 * k : 3 * k + 3]
        return solution.tau_m + solution.N_P @ tau_0

    def allocator_fallbacks(self) -> int:
        """Ticks in which the force optimizer failed and the (29) solution was used."""
        return self._allocator.fallbacks

    def _fallback(self, v, d, status):
        d[self._diagnostics_index_of["status"]] = status
        tau = -self._config.fallback_joint_damping * np.nan_to_num(v[6:])
        limit = self._model.effort_limit
        return np.clip(tau, -limit, limit), d

    def _Update(self, context, discrete_state):
        start = time.perf_counter()
        x = self._state.Eval(context)
        tau, diagnostics = self.CalcTorques(
            x[:NUM_POSITIONS],
            x[NUM_POSITIONS:],
            self._support.Eval(context),
            self._base_references.Eval(context),
            self._foot_references.Eval(context),
            self._load_transition.Eval(context),
        )
        elapsed = time.perf_counter() - start
        diagnostics[self._diagnostics_index_of["tick_us"]] = elapsed * 1e6
        discrete_state.get_mutable_vector(self._tau_index).set_value(tau)
        discrete_state.get_mutable_vector(self._diagnostics_index).set_value(diagnostics)
        self.tick_durations_s.append(elapsed)
