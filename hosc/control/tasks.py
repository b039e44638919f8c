"""The tasks of the controller's hierarchy (Hutter 2012, Secs. III-A, V and VII-B) as objects.

A task asks for a task-space acceleration r_dd = J q_dd + J_dot v (Eq. 10). Each tick the controller gives every
task of its hierarchy the same `TaskState` (the robot's state, the plan's references and the kinematics the
tick has computed) and each returns its `TaskTerms`: J, J_dot v, the desired r_dd and a tracking error for the
diagnostics, or None when it has nothing to do this tick (a swing-foot task with every foot on the ground).
Algorithm 1 then solves them in list order, each in the null space of those before it.

The paper's tasks are the classes below; `MakeTasks` builds the hierarchy of a scenario (controller.tasks).
A task of your own is a subclass of `Task` with an `Evaluate` method, passed in the list given to the
controller (`MakeSimulation(scenario, tasks=...)`); docs/tasks.md has an example. J must be a (rows x 18)
array with respect to the generalized velocities v (Drake's quaternion floating base: the base's angular then
linear velocity in world, then the joint rates in hosc.model.naming's order).
"""

import abc
import dataclasses as dc
import math

import numpy as np

from hosc.control import kernels, task_kernels
from hosc.control.task_prioritization import PdAcceleration, TaskTerms
from hosc.model.naming import LEGS, NUM_JOINTS, NUM_VELOCITIES
from hosc.planning.references import split_base_reference

# Constant Jacobians of the base: Drake's floating base has v = [w_WB; v_WB; joint rates] in world, so the base
# origin's Jacobians are selections and their J_dot v vanish.
_J_BASE_ORIENTATION = np.eye(3, NUM_VELOCITIES)
_J_BASE_POSITION = np.eye(3, NUM_VELOCITIES, 3)
_J_JOINTS = np.eye(NUM_JOINTS, NUM_VELOCITIES, 6)
for _J in (_J_BASE_ORIENTATION, _J_BASE_POSITION, _J_JOINTS):
    _J.flags.writeable = False
_ZEROS3 = np.zeros(3)
_ZEROS_JOINTS = np.zeros(NUM_JOINTS)


def _norm(x: np.ndarray) -> float:
    # numpy.linalg.norm costs several microseconds of Python overhead per call; this runs every tick.
    return math.sqrt(float(x @ x))


@dc.dataclass
class TaskState:
    """What a task may read at a tick. Arrays are shared with the tick: read them, do not modify them."""

    q: np.ndarray  # generalized positions (19): base quaternion (w, x, y, z) normalized, base position, joints
    v: np.ndarray  # generalized velocities (18)
    support: np.ndarray  # bool (4): which legs (LF, RF, LH, RH) are support legs this tick
    base_references: np.ndarray  # see hosc.planning.references.split_base_reference
    swing_foot_references: np.ndarray  # see hosc.planning.references.foot_reference_slices
    foot_positions: np.ndarray  # p_WF (4, 3) [m]
    foot_jacobians: np.ndarray  # J_WF (4, 3, 18)
    foot_jdot_v: np.ndarray  # J_dot v of the foot points (4, 3)
    M: np.ndarray  # mass matrix (18, 18) of the controller's model
    h: np.ndarray  # b + g (18), Eq. (1)
    model: object  # hosc.model.robot_model.RobotModel with this state set, for anything else (e.g. the CoM)


def _kinematics(state: TaskState):
    """The feet's positions, Jacobians and J_dot v and v as the compiled rows take them."""
    arrays = (state.foot_positions, state.foot_jacobians, state.foot_jdot_v, state.v)
    return tuple(np.ascontiguousarray(x, dtype=float) for x in arrays)


def _support(state: TaskState) -> np.ndarray:
    return np.asarray(state.support, dtype=float)


class Task(abc.ABC):
    """A task of the hierarchy: a name (unique in the hierarchy; the diagnostics use it), PD gains
    (r_dd = kp (r_des - r) + kd (r_dot_des - r_dot) + r_dd_des, Sec. VII-B) and optional row weights.

    Args:
        weight: None, or one positive number per row (or one for all rows): Algorithm 1 then meets the task in
            the weighted least-squares sense where it cannot meet it exactly (its rows and r_dd are scaled by
            sqrt(weight)). The weights change nothing where the task can be met.
    """

    # The compiled tick's code for this class's math (kernels.TASK_*), or None: its rows come from Evaluate. A
    # subclass inherits it only as long as it keeps its base's Evaluate.
    kernel_kind: int | None = None

    def __init__(self, name: str, *, kp: float = 0.0, kd: float = 0.0, weight=None):
        if not name or not isinstance(name, str):
            raise ValueError(f"task name={name!r} must be a nonempty string")
        for field, value in (("kp", kp), ("kd", kd)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"task {name}: {field}={value!r} is out of range; allowed: >= 0")
        if weight is not None:
            weight = np.atleast_1d(np.asarray(weight, dtype=float))
            if not (np.all(np.isfinite(weight)) and np.all(weight > 0.0)):
                raise ValueError(f"task {name}: weight={weight.tolist()!r} must be positive numbers")
        self.name, self.kp, self.kd, self.weight = name, float(kp), float(kd), weight

    @abc.abstractmethod
    def Evaluate(self, state: TaskState) -> TaskTerms | None:
        """This tick's terms, or None when the task has nothing to do."""

    def Pd(self, error, error_rate, feedforward) -> np.ndarray:
        """The task's PD law (Sec. VII-B)."""
        return PdAcceleration(kp=self.kp, kd=self.kd, error=error, error_rate=error_rate, feedforward=feedforward)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, kp={self.kp}, kd={self.kd})"


class SupportTask(Task):
    """The support constraints J_s q_dd + J_s_dot v = -kd J_s v (Eq. 2, with the feet's velocity damped).

    Always the first task on a floating base; the controller uses its rows for Eqs. (4)-(8) and (21)-(23) too.
    """

    kernel_kind = kernels.TASK_SUPPORT

    def __init__(self, *, kd: float = 0.0):
        super().__init__("support", kd=kd)

    def Evaluate(self, state: TaskState) -> TaskTerms:
        m = 3 * int(np.count_nonzero(state.support))
        J, jdv, rdd = np.zeros((m, NUM_VELOCITIES)), np.zeros(m), np.zeros(m)
        _, jacobians, jdot_v, v = _kinematics(state)
        task_kernels.support_rows_into(jacobians, jdot_v, v, _support(state), self.kd, J, jdv, rdd)
        return TaskTerms(J, jdv, rdd)


class BasePositionTask(Task):
    """The base origin's position p_WB follows the plan's base reference (Sec. VII-B)."""

    kernel_kind = kernels.TASK_BASE_POSITION

    def __init__(self, *, kp: float, kd: float, name: str = "base_position", weight=None):
        super().__init__(name, kp=kp, kd=kd, weight=weight)

    def Evaluate(self, state: TaskState) -> TaskTerms:
        J, rdd = np.zeros((3, NUM_VELOCITIES)), np.zeros(3)
        q, v, base_ref = (np.asarray(x, dtype=float) for x in (state.q, state.v, state.base_references))
        error = task_kernels.base_position_rows_into(q, v, base_ref, self.kp, self.kd, J, rdd)
        return TaskTerms(J, np.zeros(3), rdd, error)


class CenterOfMassTask(Task):
    """The centre of gravity follows the plan's base reference instead of the base origin (Sec. VII-B)."""

    def __init__(self, *, kp: float, kd: float, name: str = "com_position", weight=None):
        super().__init__(name, kp=kp, kd=kd, weight=weight)

    def Evaluate(self, state: TaskState) -> TaskTerms:
        p_des, v_des, a_des, *_ = split_base_reference(state.base_references)
        model = state.model
        J = model.CalcCenterOfMassJacobian()
        error = p_des - model.CalcCenterOfMass()
        r_dd = self.Pd(error, v_des - J @ state.v, a_des)
        return TaskTerms(J, model.CalcCenterOfMassJdotV(), r_dd, _norm(error))


class BaseOrientationTask(Task):
    """The base orientation follows the plan's quaternion; the error is the rotation vector of q_des q^-1."""

    kernel_kind = kernels.TASK_BASE_ORIENTATION

    def __init__(self, *, kp: float, kd: float, name: str = "base_orientation", weight=None):
        super().__init__(name, kp=kp, kd=kd, weight=weight)

    def Evaluate(self, state: TaskState) -> TaskTerms:
        J, rdd = np.zeros((3, NUM_VELOCITIES)), np.zeros(3)
        q, v, base_ref = (np.asarray(x, dtype=float) for x in (state.q, state.v, state.base_references))
        error = task_kernels.base_orientation_rows_into(q, v, base_ref, self.kp, self.kd, J, rdd)
        return TaskTerms(J, np.zeros(3), rdd, error)


class SwingFootTask(Task):
    """The swing feet follow their references (stacked, 3 rows per swing foot); error: the largest distance.

    In hybrid mode (Sec. V) the swing legs are position controlled by their actuators, so this task has no rows
    there: Algorithm 1 takes the swing legs' joint accelerations in their place (right after the support
    constraints), and the task reports its tracking error in the diagnostics only.
    """

    kernel_kind = kernels.TASK_SWING_FOOT

    def __init__(self, *, kp: float, kd: float, name: str = "swing_foot", weight=None):
        super().__init__(name, kp=kp, kd=kd, weight=weight)

    def Evaluate(self, state: TaskState) -> TaskTerms | None:
        m = 3 * int(np.count_nonzero(~np.asarray(state.support, dtype=bool)))
        if not m:
            return None
        positions, jacobians, jdot_v, v = _kinematics(state)
        support, foot_ref = _support(state), np.asarray(state.swing_foot_references, dtype=float)
        J, jdv, rdd = np.zeros((m, NUM_VELOCITIES)), np.zeros(m), np.zeros(m)
        gains = (self.kp, self.kd)
        task_kernels.swing_foot_rows_into(positions, jacobians, jdot_v, v, support, foot_ref, *gains, J, jdv, rdd)
        return TaskTerms(J, jdv, rdd, task_kernels.swing_foot_error(positions, support, foot_ref))


class JointPostureTask(Task):
    """The joints keep a nominal posture (the lowest priority in the paper's hierarchy)."""

    kernel_kind = kernels.TASK_JOINT_POSTURE

    def __init__(self, *, kp: float, kd: float, q_joint_nominal, name: str = "joint_posture", weight=None):
        super().__init__(name, kp=kp, kd=kd, weight=weight)
        self.q_joint_nominal = np.array(q_joint_nominal, dtype=float).reshape(NUM_JOINTS)

    def Evaluate(self, state: TaskState) -> TaskTerms:
        J, rdd = np.zeros((NUM_JOINTS, NUM_VELOCITIES)), np.zeros(NUM_JOINTS)
        q, v = np.asarray(state.q, dtype=float), np.asarray(state.v, dtype=float)
        error = task_kernels.joint_posture_rows_into(q, v, self.q_joint_nominal, self.kp, self.kd, J, rdd)
        return TaskTerms(J, np.zeros(NUM_JOINTS), rdd, error)


TASK_CLASSES = {
    "base_position": BasePositionTask,
    "com_position": CenterOfMassTask,
    "swing_foot": SwingFootTask,
    "base_orientation": BaseOrientationTask,
}


def MakeTasks(task_configs, q_joint_nominal) -> list[Task]:
    """The hierarchy of a scenario's controller.tasks (hosc.control.config.TaskConfig), highest priority first:
    gains, row weights and joint_posture's target as configured."""
    tasks = []
    for config in task_configs:
        weight = list(config.weight) or None
        if config.name == "support":
            tasks.append(SupportTask(kd=config.kd))
        elif config.name == "joint_posture":
            nominal = list(config.target) or q_joint_nominal
            tasks.append(JointPostureTask(kp=config.kp, kd=config.kd, q_joint_nominal=nominal, weight=weight))
        else:
            tasks.append(TASK_CLASSES[config.name](kp=config.kp, kd=config.kd, weight=weight))
    return tasks


def swing_rows(support) -> list[int]:
    """Indices into v of the swing legs' joints."""
    return [6 + 3 * i + j for i in range(len(LEGS)) if not support[i] for j in range(3)]
