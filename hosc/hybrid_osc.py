"""The hybrid operational space controller (Hutter 2012, Secs. III, V and VII-B).

One tick: the support feet's constraints and the tasks of the scenario's hierarchy give a generalized
acceleration by recursive prioritization (Algorithm 1); support-consistent inverse dynamics turns it into
joint torques (Eq. 8). This release drives every leg by torque (the `torque` mode of the paper's comparison):
swing feet are operational-space tasks.
"""

import dataclasses as dc
import time

import numpy as np
from pydrake.common.containers import namedview
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import LeafSystem

from hosc.inverse_dynamics import SolveInverseDynamics
from hosc.naming import FEET, JOINT_TYPES, LEGS, NUM_JOINTS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.references import (
    BASE_REFERENCE_SIZE,
    SUPPORT_STATE_SIZE,
    SWING_FOOT_REFERENCE_SIZE,
    foot_reference_slices,
    split_base_reference,
)
from hosc.robot_model import RobotModel
from hosc.scenario import ControllerConfig, TaskConfig, validate_tasks
from hosc.task_prioritization import OrientationError, PdAcceleration, PrioritizeTasks, Task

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
    names += [f"{task}_rank" for task in task_names]
    names += [f"{task}_residual" for task in task_names]
    names += [f"{task}_error" for task in task_names]
    names += [f"qdd_{i}" for i in range(NUM_VELOCITIES)]
    return namedview("Diagnostics", names)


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

    def __init__(self, *, model: RobotModel, config: ControllerConfig, q_joint_nominal: np.ndarray):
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
        self.Diagnostics = MakeDiagnosticsView([task.name for task in self._tasks])
        self._num_diagnostics = len(self.Diagnostics._fields)

        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._support = self.DeclareVectorInputPort("support_state", SUPPORT_STATE_SIZE)
        self._base_references = self.DeclareVectorInputPort("base_references", BASE_REFERENCE_SIZE)
        self._foot_references = self.DeclareVectorInputPort(
            "swing_foot_references", SWING_FOOT_REFERENCE_SIZE
        )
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
                p = model.CalcBasePose().translation()
            else:
                J, Jdv = model.CalcCenterOfMassJacobian(), model.CalcCenterOfMassJdotV()
                p = model.CalcCenterOfMass()
            error = p_des - p
            r_dd = PdAcceleration(
                kp=task.kp, kd=task.kd, error=error, error_rate=v_des - J @ v, feedforward=a_des
            )
            return Task(task.name, J, Jdv, r_dd), float(np.linalg.norm(error))
        if task.name == "base_orientation":
            *_, quaternion, w_des, alpha_des = split_base_reference(base_ref)
            R_des = RotationMatrix(Quaternion(quaternion / np.linalg.norm(quaternion)))
            error = OrientationError(R_des, model.CalcBasePose().rotation())
            J, Jdv = model.CalcBaseOrientationJacobian(), model.CalcBaseOrientationJdotV()
            r_dd = PdAcceleration(
                kp=task.kp, kd=task.kd, error=error, error_rate=w_des - J @ v, feedforward=alpha_des
            )
            return Task(task.name, J, Jdv, r_dd), float(np.linalg.norm(error))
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
                errors.append(np.linalg.norm(error))
            return Task("swing_foot", np.vstack(Js), np.concatenate(Jdvs), np.concatenate(r_dds)), float(
                max(errors)
            )
        if task.name == "joint_posture":
            error = self._q_joint_nominal - model.q()[7:]
            r_dd = PdAcceleration(
                kp=task.kp, kd=task.kd, error=error, error_rate=-v[6:], feedforward=np.zeros(NUM_JOINTS)
            )
            return Task("joint_posture", model.S, np.zeros(NUM_JOINTS), r_dd), float(np.linalg.norm(error))
        raise AssertionError(task.name)

    def CalcTorques(self, q, v, support, base_ref, foot_ref):
        """One controller tick without the framework: returns (tau, diagnostics vector)."""
        model = self._model
        diagnostics = self.Diagnostics(np.zeros(self._num_diagnostics))
        support = [bool(s > 0.5) for s in support]
        feet = [FEET[i] for i in range(len(LEGS)) if support[i]]
        diagnostics.num_support = len(feet)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return self._fallback(v, diagnostics, STATUS_NOT_FINITE)
        if not feet:
            return self._fallback(v, diagnostics, STATUS_NO_SUPPORT)
        model.SetState(q, v)
        try:
            return self._solve(q, v, support, feet, base_ref, foot_ref, diagnostics)
        except np.linalg.LinAlgError:
            return self._fallback(v, diagnostics, STATUS_NOT_FINITE)

    def _solve(self, q, v, support, feet, base_ref, foot_ref, diagnostics):
        model = self._model
        terms = _TickTerms(
            M=model.CalcMassMatrix(),
            h=model.CalcCoriolisTerm() + model.CalcGravityTerm(),
            J_s=model.CalcSupportJacobian(feet),
            Jdot_v_s=model.CalcSupportJdotV(feet),
        )
        tasks, errors, built = [], [], []
        for task_config in self._tasks:
            task, error = self._build_task(task_config, terms, support, base_ref, foot_ref, v)
            built.append(task is not None)
            errors.append(error)
            if task is not None:
                tasks.append(task)
        result = PrioritizeTasks(tasks, model.nv, self._config.singular_value_tolerance)
        ranks = iter(result.ranks)
        residuals = iter(result.residuals)
        for i, task_config in enumerate(self._tasks):
            rank = next(ranks) if built[i] else 0
            residual = next(residuals) if built[i] else 0.0
            setattr(diagnostics, f"{task_config.name}_rank", rank)
            setattr(diagnostics, f"{task_config.name}_residual", residual)
            setattr(diagnostics, f"{task_config.name}_error", errors[i])
        diagnostics[-NUM_VELOCITIES:] = result.qdd
        if result.ranks[0] < 3 * len(feet):
            return self._fallback(v, diagnostics, STATUS_RANK_DEFICIENT)
        solution = SolveInverseDynamics(
            M=terms.M,
            h=terms.h,
            J_s=terms.J_s,
            qdd=result.qdd,
            projection=self._config.projection,
            torque_weight=self._torque_weight,
            singular_value_tolerance=self._config.singular_value_tolerance,
        )
        diagnostics.torque_rank = solution.rank
        diagnostics.internal_force_dim = solution.N_P.shape[1]
        if not np.all(np.isfinite(solution.tau_m)):
            return self._fallback(v, diagnostics, STATUS_NOT_FINITE)
        limit = model.effort_limit
        diagnostics.status = STATUS_OK
        return np.clip(solution.tau_m, -limit, limit), diagnostics[:]

    def _fallback(self, v, diagnostics, status):
        diagnostics.status = status
        tau = -self._config.fallback_joint_damping * np.nan_to_num(v[6:])
        limit = self._model.effort_limit
        return np.clip(tau, -limit, limit), diagnostics[:]

    def _Update(self, context, discrete_state):
        start = time.perf_counter()
        x = self._state.Eval(context)
        tau, diagnostics = self.CalcTorques(
            x[:NUM_POSITIONS],
            x[NUM_POSITIONS:],
            self._support.Eval(context),
            self._base_references.Eval(context),
            self._foot_references.Eval(context),
        )
        elapsed = time.perf_counter() - start
        diagnostics[4] = elapsed * 1e6
        discrete_state.get_mutable_vector(self._tau_index).set_value(tau)
        discrete_state.get_mutable_vector(self._diagnostics_index).set_value(diagnostics)
        self.tick_durations_s.append(elapsed)
