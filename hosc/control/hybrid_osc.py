"""The hybrid operational space controller (Hutter 2012, Secs. III, V and VII-B).

One tick: the support feet's constraints and the tasks of the scenario's hierarchy give a generalized
acceleration by recursive prioritization (Algorithm 1); support-consistent inverse dynamics turns it into
joint torques (Eq. 8), and the contact force allocator shapes the internal forces (Sec. VI, Eq. 33).

In `torque` mode every leg is torque controlled and swing feet are operational-space tasks. In `hybrid` mode
(Sec. V) the swing legs are position controlled by the actuators' LQG loops, with joint references from the
swing feet's references by inverse kinematics, and their joint accelerations (Sec. V-A to V-D) are a task of
Algorithm 1 right after the support constraints.

ControllerTick runs the tick as compiled stages (hosc.control.kernels), with Python only for what it is given in
Python (a task of one's own, Eq. 18, a projection other than QR, the force allocator's programs and QP); its
reference path, the executable specification, is hosc.control.reference_tick; its data types are in
hosc.control.tick_data.
"""

import time

import numpy as np
from pydrake.systems.framework import LeafSystem

from hosc.control import hqp_kernels, kernels
from hosc.control.config import ControllerConfig
from hosc.control.hqp import Equalities, Hierarchy, Inequalities
from hosc.control.inverse_dynamics import InverseDynamicsResult, SupportProjection
from hosc.control.kernels import (  # noqa: F401 (the diagnostics' status codes, re-exported with STATUS_NAMES)
    STATUS_NO_SUPPORT,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_RANK_DEFICIENT,
)
from hosc.control.reference_tick import ReferenceTick
from hosc.control.tasks import (
    MakeTasks,
    SupportTask,
    SwingFootTask,
    Task,
    TaskState,
)
from hosc.control.tick_data import (  # noqa: F401 (the tick's public data types, re-exported here)
    STATUS_NAMES,
    UNLOADED_FORCE,
    MakeDiagnosticsView,
    TickInputs,
    TickMemory,
    TickOutputs,
    TickWork,
    _all_finite,
    _norm,
    _weighted,
)
from hosc.forces import force_kernels
from hosc.forces.contact_forces import (
    FORCE_METHODS,
    NORMAL_FORCE_TOLERANCE,
    TORQUE_EXCESS_TOLERANCE,
    ContactForceAllocator,
    ContactFrames,
    MotionForces,
    RequiredFriction,
)
from hosc.forces.force_methods import ForceProblem
from hosc.linalg import complete_qr
from hosc.model import dynamics_kernels
from hosc.model.naming import (
    JOINT_TYPES,
    JOINTS,
    LEGS,
    NUM_JOINTS,
    NUM_POSITIONS,
    NUM_VELOCITIES,
)
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.planning.references import (
    BASE_REFERENCE_SIZE,
    LOAD_TRANSITION_SIZE,
    SUPPORT_STATE_SIZE,
    SWING_FOOT_REFERENCE_SIZE,
    load_transition,
)

_UP = np.tile([0.0, 0.0, 1.0], (len(LEGS), 1))

_COMPENSATION_KINDS = {
    "none": kernels.COMPENSATION_NONE,
    "measured": kernels.COMPENSATION_MEASURED,
    "estimated": kernels.COMPENSATION_GIVEN,
    "predicted": kernels.COMPENSATION_PREDICTED,
}
_NO_ROWS = np.zeros((0, NUM_VELOCITIES))
_NO_VALUES = np.zeros(0)
_NO_TRANSITION = load_transition()
_ALL_IN_CONTACT = np.ones(SUPPORT_STATE_SIZE)
_NO_TORQUES = np.zeros(NUM_JOINTS)
_KERNEL_TERRAINS = {
    "flat": kernels.TERRAIN_FLAT,
    "stem": kernels.TERRAIN_STEM,
    "slope": kernels.TERRAIN_BOXES,
    "steps": kernels.TERRAIN_BOXES,
    "rough": kernels.TERRAIN_BOXES,
}
_JOINT_REFERENCE_OUTPUTS = (kernels.OUT_Q_DESIRED, kernels.OUT_V_DESIRED, kernels.OUT_JOINT_MODE)


def _kernel_kind(task) -> int:
    """The compiled tick's kind for a task: the kernel_kind its class registers (hosc.control.tasks), where the
    task is evaluated as that class evaluates it (a subclass that overrides Evaluate is evaluated by its own) and
    has no row weights; else TASK_GIVEN, its rows from its Evaluate."""
    owner = next(klass for klass in type(task).__mro__ if "kernel_kind" in vars(klass))
    if task.kernel_kind is None or task.weight is not None or type(task).Evaluate is not owner.Evaluate:
        return kernels.TASK_GIVEN
    return task.kernel_kind


class _ModelAtState:
    """A RobotModel whose state is set to (q, v) when it is first asked something."""

    def __init__(self, model: RobotModel, q: np.ndarray, v: np.ndarray):
        self._model, self._state = model, (q, v)

    def __getattr__(self, name):
        if self._state is not None:
            self._model.SetState(*self._state)
            self._state = None
        return getattr(self._model, name)


class ControllerTick(ReferenceTick):
    """One controller tick as a function of (TickInputs, TickMemory), without the framework.

    It holds only what does not change during a run (the configuration, the task hierarchy, the model used as
    scratch space, the force programs built once per support size); `Step` returns the outputs and the next
    memory.

    Args:
        tasks: the hierarchy, highest priority first, as Task objects (hosc.control.tasks); None for the
            scenario's controller.tasks. The first must be the support constraints (SupportTask).
    """

    def __init__(
        self,
        *,
        model: RobotModel,
        config: ControllerConfig,
        q_joint_nominal: np.ndarray,
        terrain: Terrain,
        tasks: list[Task] | None = None,
    ):
        config.validate()
        self._model = model
        self._config = config
        self._q_joint_nominal = np.asarray(q_joint_nominal, dtype=float).copy()
        self.tasks: list[Task] = list(MakeTasks(config.tasks, self._q_joint_nominal) if tasks is None else tasks)
        CheckTasks(self.tasks)
        weight = np.asarray(config.torque_weight, dtype=float)
        self._torque_weight = None if np.all(weight == 1.0) else np.tile(weight, len(LEGS))
        self._w_inv_sqrt = np.ones(NUM_JOINTS) if self._torque_weight is None else 1.0 / np.sqrt(self._torque_weight)
        assert len(JOINT_TYPES) == len(weight)
        self._terrain = terrain
        # The controller's config extends the allocator's (force_method, solver, mu_safety, ...).
        self._allocator = ContactForceAllocator(
            config,
            torque_limit=model.effort_limit,
            torque_weight=self._torque_weight,
        )
        self._foot_weights = np.asarray(config.foot_weights, dtype=float)
        names = [task.name for task in self.tasks]
        self.Diagnostics = MakeDiagnosticsView(names)
        self.num_diagnostics = len(self.Diagnostics._fields)
        self._diagnostics_index_of = {name: i for i, name in enumerate(self.Diagnostics._fields)}
        self._task_rank_index = [self._diagnostics_index_of[f"{name}_rank"] for name in names]
        self._task_residual_index = [self._diagnostics_index_of[f"{name}_residual"] for name in names]
        self._task_error_index = [self._diagnostics_index_of[f"{name}_error"] for name in names]
        self._task_bounded_index = [self._diagnostics_index_of[f"{name}_bounded"] for name in names]
        start = self._diagnostics_index_of[f"saturation_{JOINTS[0]}"]
        self._saturation_index = slice(start, start + NUM_JOINTS)
        self._hybrid = config.mode == "hybrid"
        self.compiled = config.implementation == "compiled"
        # formulation hqp on the compiled path: the compiled stages (hosc.control.hqp_kernels) around the hierarchy.
        self._hqp = config.formulation == "hqp"
        # The force methods whose closed form the compiled tick computes itself; the others (and, with limit_torques
        # or unilateral, which may need a QP, the unguarded ones) go through the allocator, as in the reference.
        force_method = FORCE_METHODS[config.force_method]
        limited = config.limit_torques or config.unilateral
        self._closed_form = None
        if self.compiled and (not limited or force_method.guarded):
            self._closed_form = force_method.closed_form
        # With limit_torques or unilateral, a guarded closed form ((29)'s) is what the allocator uses wherever it
        # keeps the limits and every pressing foot's normal force, which on most ticks it does: the compiled tick
        # computes it, with Eq. (33)'s three-leg distributions, and checks each as the allocator would (the guard),
        # and only where one misses does the allocator take over with its QP.
        self._guard_limits, self._guard_min_normal = _NO_VALUES, -np.inf
        if self._closed_form is not None and limited:
            self._guard_limits = np.full(NUM_JOINTS, np.inf)
            if config.limit_torques:
                self._guard_limits = np.asarray(self._allocator.torque_limit, dtype=float).copy()
            if config.unilateral:
                self._guard_min_normal = config.min_normal_force - NORMAL_FORCE_TOLERANCE
        load = config.foot_weighting == "load"
        self._weighting = force_kernels.WEIGHTING_LOAD if load else force_kernels.WEIGHTING_FIXED
        # The programs (30) and (31) start from (29), which the compiled tick then computes for them (with
        # limit_torques the start is the torque-limited (29), which the allocator computes itself).
        self._program_start = self.compiled and force_method.program and not limited
        # The compiled tick evaluates the tasks whose math it has (by their class's kernel_kind); any other task (one
        # of your own, a subclass with its own Evaluate, the CoG task, a task with row weights) is evaluated by its
        # Evaluate and its rows handed over.
        kinds = [_kernel_kind(task) for task in self.tasks]
        self._kinds = np.array(kinds, dtype=np.int64)
        self._given_tasks = [t for t, kind in enumerate(kinds) if kind == kernels.TASK_GIVEN]
        self._kp = np.array([task.kp for task in self.tasks])
        self._kd = np.array([task.kd for task in self.tasks])
        q_nominal = np.zeros((len(self.tasks), NUM_JOINTS))
        for t, task in enumerate(self.tasks):
            if kinds[t] == kernels.TASK_JOINT_POSTURE:
                q_nominal[t] = task.q_joint_nominal
        self._compensation = _COMPENSATION_KINDS[config.compensation]
        start = self._diagnostics_index_of["F_LF_x"]
        self._force_index = np.arange(start, start + 3 * len(LEGS))
        self._terrain_kind = _KERNEL_TERRAINS[terrain.kind]
        self._terrain_parameters = terrain.kernel_parameters()
        # The compiled tick's output buffers (scratch, like the model's context).
        self._out = np.zeros(kernels.OUT_TASKS + 3 * len(self.tasks))
        self._motion = np.zeros(kernels.MOTION_SIZE)
        self._settings = self._step_settings(model, q_nominal)
        self._no_given = kernels.Given(
            J=_NO_ROWS,
            jdot_v=_NO_VALUES,
            r_dd=_NO_VALUES,
            offsets=np.zeros(len(self.tasks) + 1, dtype=np.int64),
            errors=np.zeros(len(self.tasks)),
            qdd_k=_NO_VALUES,
            P=_NO_ROWS,
        )
        # Where a stage needs Python: a task the kernel does not evaluate, Eq. (18)'s pseudo-inverse, a projection
        # other than the QR one (Eqs. 5, 7), between begin and solve; the allocator, after solve.
        self._python_rows = bool(self._given_tasks) or config.compensation == "estimated" or config.projection != "qr"
        # The Python stage's buffers, filled in place every tick: the TaskState over the work arrays, the given
        # tasks' row offsets and errors (the compiled stages read them within the tick only).
        self._state_of_tick = None
        self._given_offsets = np.zeros(len(self.tasks) + 1, dtype=np.int64)
        self._given_errors = np.zeros(len(self.tasks))
        if self.compiled:
            # The compiled tick's M and h come from the model's parameters as its context holds them now (a mass
            # mismatch included), read once; as a plain tuple, since numba checks a named tuple's type at each call
            # (about 0.5 us more), and the tick names it.
            self._tree = tuple(dynamics_kernels.MakeTreeParameters(model.plant, model.context).arrays())
            self._work = kernels.StepWork(
                q=np.zeros(NUM_POSITIONS),
                support=np.zeros(len(LEGS), dtype=np.int64),
                foot_ref=np.zeros(SWING_FOOT_REFERENCE_SIZE),
                M=np.zeros((NUM_VELOCITIES, NUM_VELOCITIES)),
                h=np.zeros(NUM_VELOCITIES),
                positions=np.zeros((len(LEGS), 3)),
                jacobians=np.zeros((len(LEGS), 3, NUM_VELOCITIES)),
                jdot_v=np.zeros((len(LEGS), 3)),
                true_normals=np.zeros((len(LEGS), 3)),
                normals=np.zeros((len(LEGS), 3)),
                measured_qdd=np.zeros(NUM_JOINTS),
                tau=np.zeros(NUM_JOINTS),
                d=np.zeros(self.num_diagnostics),
                memory_out=np.zeros(TickMemory.SIZE),
                out=self._out,
                motion=self._motion,
                began=np.zeros(1, dtype=np.int64),
            )
            # As the compiled entry points take them (kernels: plain tuples).
            self._raw_settings, self._raw_work = tuple(self._settings), tuple(self._work)
            self._raw_no_given = tuple(self._no_given)

    def _step_settings(self, model: RobotModel, q_nominal: np.ndarray) -> kernels.StepSettings:
        """The compiled tick's constants."""
        c, T, index = self._config, len(self.tasks), self._diagnostics_index_of
        layout = np.zeros(kernels.LAYOUT_SIZE, dtype=np.int64)
        for entry, name in (
            (kernels.D_STATUS, "status"),
            (kernels.D_NUM_SUPPORT, "num_support"),
            (kernels.D_TORQUE_RANK, "torque_rank"),
            (kernels.D_INTERNAL_DIM, "internal_force_dim"),
            (kernels.D_ALLOCATOR_FALLBACKS, "allocator_fallbacks"),
            (kernels.D_MU_USED, "mu_required_max"),
            (kernels.D_MU_TRUE, "mu_required_true_max"),
            (kernels.D_LOAD_PROGRESS, "load_progress"),
            (kernels.D_SATURATION, f"saturation_{JOINTS[0]}"),
            (kernels.D_FORCES, "F_LF_x"),
            (kernels.D_TASK_RANKS, f"{self.tasks[0].name}_rank"),
            (kernels.D_QDD, "qdd_0"),
        ):
            layout[entry] = index[name]
        # The blocks the kernel writes whole lie as it assumes (MakeDiagnosticsView's order).
        assert self._task_error_index == list(
            range(layout[kernels.D_TASK_RANKS] + 2 * T, layout[kernels.D_TASK_RANKS] + 3 * T)
        )
        return kernels.StepSettings(
            task_kinds=self._kinds,
            task_kp=self._kp,
            task_kd=self._kd,
            q_nominal=q_nominal,
            hybrid=self._hybrid,
            compensation=self._compensation,
            tolerance=c.singular_value_tolerance,
            w_inv_sqrt=self._w_inv_sqrt,
            weighted=self._torque_weight is not None,
            flat=c.normals == "flat",
            alphas=self._foot_weights,
            closed_form=self._closed_form is not None,
            method=force_kernels.METHOD_NONE if self._closed_form is None else self._closed_form,
            weighting=self._weighting,
            eq33=c.support_change == "eq33",
            unloaded_force=UNLOADED_FORCE,
            program_start=self._program_start,
            guard_limits=self._guard_limits,
            guard_min_normal=self._guard_min_normal,
            mu_safety=c.mu_safety,
            hqp_min_normal_force=c.hqp_min_normal_force,
            resolution=c.measured_encoder_resolution,
            period=c.period,
            cutoff=c.measured_acceleration_cutoff,
            effort_limit=np.asarray(model.effort_limit, dtype=float),
            velocity_limit=np.asarray(model.joint_velocity_limit, dtype=float),
            fallback_damping=c.fallback_joint_damping,
            excess_tolerance=TORQUE_EXCESS_TOLERANCE,
            terrain_kind=self._terrain_kind,
            terrain_parameters=self._terrain_parameters,
            early_touchdown=c.early_touchdown,
            lost_feet=c.lost_feet,
            layout=layout,
        )

    def NeedsFootContact(self, planned_support: np.ndarray, memory: np.ndarray) -> bool:
        """Whether the tick reads `foot_contact` with this plan and memory (TickMemory's vector): only for a swing
        foot or a foot the plan puts back in support, and always with controller.lost_feet. Where it does not,
        TickInputs.foot_contact may be None."""
        return kernels.needs_foot_contact(np.asarray(planned_support, dtype=float), memory, self._config.lost_feet)

    def StepVectors(self, inputs: TickInputs, memory: np.ndarray) -> tuple[TickOutputs, np.ndarray]:
        """Step with the memory as its vector (TickMemory.to_vector), as the controller keeps it in its Context."""
        if self.compiled:
            return self._compiled_step(inputs, np.asarray(memory, dtype=float))
        outputs, next_memory = self._reference_step(inputs, memory)
        return outputs, next_memory.to_vector()

    def Step(self, inputs: TickInputs, memory: TickMemory) -> tuple[TickOutputs, TickMemory]:
        """The outputs of this tick and the memory for the next."""
        outputs, next_memory = self.StepVectors(inputs, memory.to_vector())
        return outputs, TickMemory.from_vector(next_memory)

    def _compiled_step(self, inputs: TickInputs, memory: np.ndarray) -> tuple[TickOutputs, np.ndarray]:
        """The production tick: the stages of kernels.step, in one compiled call where no stage needs Python, else
        begin, the rows Python gives, solve, the allocator and finish one by one."""
        start = time.perf_counter()
        work = self._work
        arrays = kernels.StepInputs(
            q=np.asarray(inputs.q, dtype=float),
            v=np.asarray(inputs.v, dtype=float),
            planned=np.asarray(inputs.planned_support, dtype=float),
            contact=_ALL_IN_CONTACT if inputs.foot_contact is None else np.asarray(inputs.foot_contact, dtype=float),
            base_ref=np.asarray(inputs.base_references, dtype=float),
            foot_ref=np.asarray(inputs.swing_foot_references, dtype=float),
            transition=_NO_TRANSITION if inputs.load_transition is None else np.asarray(inputs.load_transition, float),
            tau_measured=_NO_TORQUES if inputs.tau_measured is None else np.asarray(inputs.tau_measured, dtype=float),
        )
        raw_inputs, settings, raw_work = tuple(arrays), self._raw_settings, self._raw_work
        try:
            if self._hqp:
                status = self._compiled_hqp(arrays, raw_inputs, memory, work)
            elif not self._python_rows:
                status = kernels.step(raw_inputs, memory, self._raw_no_given, settings, self._tree, raw_work)
            else:
                status = kernels.begin(raw_inputs, memory, settings, self._tree, raw_work)
                if status == STATUS_OK:
                    given = tuple(self._given(arrays, work))
                    status = kernels.solve(raw_inputs, memory, given, settings, raw_work)
                else:
                    kernels.finish(status, raw_inputs, memory, settings, raw_work)
            if status == kernels.STATUS_ALLOCATE:
                status = self._compiled_allocation(arrays, memory, work)
                kernels.finish(status, raw_inputs, memory, settings, raw_work)
        except np.linalg.LinAlgError:
            # As the reference handles it: joint damping, the swing legs' references computed anyway.
            if self._hybrid:
                self._swing_leg_references(arrays, work)
            kernels.finish(STATUS_NOT_FINITE, raw_inputs, memory, settings, raw_work)
        d = work.d.copy()
        d[self._diagnostics_index_of["tick_us"]] = (time.perf_counter() - start) * 1e6
        joints = [None, None, None]
        # The swing legs' references are this tick's wherever begin passed its checks (hybrid mode); elsewhere the
        # controller holds the last ones.
        if self._hybrid and work.began[0]:
            joints = [self._out[k : k + NUM_JOINTS].copy() for k in _JOINT_REFERENCE_OUTPUTS]
        return TickOutputs(work.tau.copy(), d, *joints), work.memory_out.copy()

    def _joint_references(self):
        return tuple(self._out[k : k + NUM_JOINTS] for k in _JOINT_REFERENCE_OUTPUTS)

    def _swing_leg_references(self, arrays, work) -> None:
        """The swing legs' joint references (inverse kinematics of their foot references) into the tick's
        outputs, every other joint at its angle, at rest, torque controlled: as the compiled solve stage makes them
        where a tick does not reach it."""
        q_desired, v_desired, joint_mode = self._joint_references()
        q_desired[:] = work.q[7:]
        v_desired[:] = 0.0
        joint_mode[:] = 0.0
        kernels.swing_joint_references_into(
            work.q,
            arrays.v,
            work.support,
            work.foot_ref,
            work.jacobians,
            self._settings.velocity_limit,
            q_desired,
            v_desired,
            joint_mode,
        )

    def _task_state(self, arrays, work) -> TaskState:
        """The tick's TaskState: one object over the work arrays, which begin() fills in place, with this tick's
        velocities, base references and support (a new TaskState per tick cost a Python task about 2 us)."""
        state = self._state_of_tick
        if state is None:
            state = self._state_of_tick = TaskState(
                q=work.q,
                v=arrays.v,
                support=np.zeros(len(LEGS), dtype=bool),
                base_references=arrays.base_ref,
                swing_foot_references=work.foot_ref,
                foot_positions=work.positions,
                foot_jacobians=work.jacobians,
                foot_jdot_v=work.jdot_v,
                M=work.M,
                h=work.h,
                model=self._model,
            )
        state.v, state.base_references, state.model = arrays.v, arrays.base_ref, self._model
        np.greater(work.support, 0, out=state.support)
        return state

    def _given(self, arrays, work) -> kernels.Given:
        """What Python gives the compiled tick between begin and solve: the rows of the tasks it does not evaluate,
        Eq. (18)'s swing-leg accelerations (compensation `estimated`), the projection P (Eqs. 5, 7)."""
        state = self._task_state(arrays, work)
        if self._given_tasks:
            # A task the kernel does not evaluate may ask the model anything: the model's state is set on its first
            # question (Drake's SetState costs more than a small task itself).
            state.model = _ModelAtState(self._model, work.q, arrays.v)
        # The given tasks' rows in priority order; a swing-foot task has none in hybrid mode (see SwingFootTask).
        offsets, errors = self._given_offsets, self._given_errors
        offsets[:] = 0
        errors[:] = 0.0
        chosen, count = [], 0
        for t in self._given_tasks:
            task = self.tasks[t]
            terms = task.Evaluate(state)
            if terms is None:
                continue
            errors[t] = terms.error
            if self._hybrid and isinstance(task, SwingFootTask):
                continue
            if task.weight is not None:
                terms = _weighted(task, terms)
            k = len(terms.r_dd_desired)
            if k:
                chosen.append(terms)
                count += k
            offsets[t + 1 :] = count
        qdd_k, P = _NO_VALUES, _NO_ROWS
        support = state.support
        if self._hybrid and not support.all() and self._config.compensation == "estimated":
            work_terms = self._stage_work(arrays, measured_qdd=work.measured_qdd)
            qdd_k = self._swing_joint_task(state, work_terms).r_dd_desired
        if self._config.projection != "qr":
            J_s = state.foot_jacobians[support].reshape(-1, NUM_VELOCITIES)
            P = np.ascontiguousarray(SupportProjection(self._config.projection, state.M, J_s))
        if len(chosen) == 1:
            (terms,) = chosen
            J, jdot_v, r_dd = terms.J, terms.Jdot_v, terms.r_dd_desired
        elif chosen:
            J = np.vstack([terms.J for terms in chosen])
            jdot_v = np.concatenate([terms.Jdot_v for terms in chosen])
            r_dd = np.concatenate([terms.r_dd_desired for terms in chosen])
        else:
            J, jdot_v, r_dd = _NO_ROWS, _NO_VALUES, _NO_VALUES
        as_float = np.ascontiguousarray
        return kernels.Given(
            J=as_float(J, dtype=float),
            jdot_v=as_float(jdot_v, dtype=float),
            r_dd=as_float(r_dd, dtype=float),
            offsets=offsets,
            errors=errors,
            qdd_k=as_float(qdd_k, dtype=float),
            P=P,
        )

    def _compiled_allocation(self, arrays, memory: np.ndarray, work) -> float:
        """The allocator's stage of the compiled tick (a force program, or the QP where the guard missed a limit):
        tau from F_sm, A and N_P in `motion`, its counts into the next memory. Returns the status."""
        motion, out = self._motion, self._out
        r = int(out[kernels.OUT_INTERNAL_DIM])
        rows = int(motion[kernels.MOTION_ROWS])
        F_sm = motion[kernels.MOTION_F_SM : kernels.MOTION_F_SM + rows].copy()
        N_P = motion[kernels.MOTION_N_P : kernels.MOTION_N_P + 144].reshape(12, 12)[:, :r].copy()
        A = motion[kernels.MOTION_A : kernels.MOTION_A + 12 * rows].reshape(rows, 12)[:, :r].copy()
        start = kernels.MOTION_TANGENTIAL_TAU_0
        tangential = motion[start : start + r].copy() if self._program_start else None
        tau_m = motion[kernels.MOTION_TAU_M : kernels.MOTION_TAU_M + NUM_JOINTS].copy()
        solution = InverseDynamicsResult(tau_m=tau_m, N_P=N_P, P=None, rank=int(out[kernels.OUT_TORQUE_RANK]))
        counts = self._stage_work(arrays)
        state = self._task_state(arrays, work)
        qdd = out[kernels.OUT_QDD : kernels.OUT_QDD + NUM_VELOCITIES].copy()
        motion_forces = (F_sm, A, tangential)
        tau, _ = self._allocate(state, qdd, solution, None, arrays.transition, work.d, counts, motion=motion_forces)
        self._count_into_memory(counts, memory, work.memory_out)
        if not _all_finite(tau):
            return STATUS_NOT_FINITE
        work.tau[:] = tau
        return STATUS_OK

    def _compiled_hqp(self, arrays, raw_inputs, memory: np.ndarray, work) -> float:
        """formulation hqp's tick: the hierarchy (hosc.control.hqp.Hierarchy, with the compiled level step) over the
        rows, limits and target distribution of the compiled stages (hosc.control.hqp_kernels, after kernels.begin
        and before kernels.finish), as ReferenceTick._solve_hqp computes them; Python only for what is given in
        Python (as on the cascade's compiled path: a task of one's own, Eq. 18, a projection other than QR) and for
        the force allocator where the configured closed form does not give the target. Returns the status."""
        settings, raw_work, index = self._raw_settings, self._raw_work, self._diagnostics_index_of
        given = self._raw_no_given
        if self._python_rows:
            status = kernels.begin(raw_inputs, memory, settings, self._tree, raw_work)
            if status == STATUS_OK:
                given = tuple(self._given(arrays, work))
                status, *rows = hqp_kernels.rows(raw_inputs, memory, given, settings, raw_work)
        else:
            status, *rows = hqp_kernels.begin_rows(raw_inputs, memory, given, settings, self._tree, raw_work)
        if status != STATUS_OK:
            kernels.finish(status, raw_inputs, memory, settings, raw_work)
            return status
        A_eq, b_eq, G, g, soft, A_levels, b_levels, level_offsets, level_tasks = rows
        hierarchy = Hierarchy(
            Equalities(A_eq, b_eq),
            Inequalities(G, g, soft),
            tolerance=self._config.singular_value_tolerance,
            step=hqp_kernels.level_step,
        )
        d = work.d
        offsets = level_offsets.tolist()
        for level, task in enumerate(level_tasks.tolist()):
            chosen = slice(offsets[level], offsets[level + 1])
            report = hierarchy.Level(A_levels[chosen], b_levels[chosen])
            if task >= 0:
                d[self._task_rank_index[task]] = report.rank
                d[self._task_residual_index[task]] = report.residual
                d[self._task_bounded_index[task]] = float(report.bounded)
        qdd = hierarchy.x[:NUM_VELOCITIES].copy()
        status, target, A_tangential, b_tangential, A_forces = hqp_kernels.target(
            qdd, raw_inputs, given, settings, raw_work
        )
        if status == kernels.STATUS_ALLOCATE:
            target = self._allocated_target(arrays, memory, work, qdd)
            b_tangential = A_tangential[:, NUM_VELOCITIES:] @ target
        hierarchy.Level(A_tangential, b_tangential)
        hierarchy.Level(A_forces, target)
        status = hqp_kernels.finish(hierarchy.x, raw_inputs, memory, settings, raw_work)
        d[index["hqp_relaxed"]] = float(hierarchy.relaxation)
        d[index["hqp_active_constraints"]] = float(hierarchy.ActiveCount())
        next_memory = work.memory_out
        next_memory[kernels.MEM_HQP_BOUNDED] += hierarchy.bounded
        next_memory[kernels.MEM_HQP_RELAXED] += hierarchy.relaxed
        next_memory[kernels.MEM_HQP_FAILURES] += hierarchy.qp_failures
        return status

    def _allocated_target(self, arrays, memory: np.ndarray, work, qdd: np.ndarray) -> np.ndarray:
        """formulation hqp's target distribution for q_dd by the allocator, where the compiled closed form does not
        give it (a force program, or the guard of limit_torques or unilateral missed a limit): Eq. (8) and the
        allocation as ReferenceTick._solve_hqp computes them (a program or QP over the internal forces reaches its
        optimum only to its solver's tolerance, so the same basis N_P as the reference's keeps the two paths equal
        to rounding). Its counts into the next memory."""
        state = self._task_state(arrays, work)
        J_s = state.foot_jacobians[state.support].reshape(-1, NUM_VELOCITIES)
        support_qr = complete_qr(J_s.T)
        solution = self._inverse_dynamics(state, J_s, qdd, support_qr)
        counts = self._stage_work(arrays)
        _, target = self._allocate(state, qdd, solution, support_qr, arrays.transition, work.d, counts)
        self._count_into_memory(counts, memory, work.memory_out)
        return target

    @staticmethod
    def _stage_work(arrays, measured_qdd=None, previous_qdd=None) -> TickWork:
        """The TickWork of a Python stage between the compiled ones: what it reads of the tick and what it counts."""
        return TickWork(
            foot_contact=arrays.contact,
            tau_measured=arrays.tau_measured,
            q_history=None,
            q_history_count=0,
            measured_qdd=measured_qdd,
            previous_qdd=previous_qdd,
        )

    @staticmethod
    def _count_into_memory(counts: TickWork, memory: np.ndarray, next_memory: np.ndarray) -> None:
        """The allocator's counts of a tick's Python stage, and the friction it required, into the next memory."""
        next_memory[kernels.MEM_FALLBACKS] += counts.fallbacks
        next_memory[kernels.MEM_TORQUE_LIMITED] += counts.torque_limited
        next_memory[kernels.MEM_TORQUE_INFEASIBLE] += counts.torque_infeasible
        next_memory[kernels.MEM_NORMAL_LIMITED] += counts.normal_limited
        if counts.required_mu is not None:
            next_memory[kernels.MEM_REQUIRED_MU_MAX] = max(memory[kernels.MEM_REQUIRED_MU_MAX], counts.required_mu)

    def CalcTorques(self, q, v, support, base_ref, foot_ref, transition=None, memory: TickMemory | None = None):
        """(tau, diagnostics) of one tick from a fresh memory (or the given one), with every planned support
        foot on the ground: for tests, benchmarks and scripts."""
        inputs = TickInputs(
            q=q,
            v=v,
            planned_support=support,
            base_references=base_ref,
            swing_foot_references=foot_ref,
            load_transition=transition,
        )
        outputs, _ = self.Step(inputs, memory or TickMemory(planned_before=np.asarray(support) > 0.5))
        return outputs.tau, outputs.diagnostics

    def _allocate(self, state: TaskState, qdd, solution, support_qr, transition, d, work: TickWork, motion=None):
        """Sec. VI: (tau = tau_m + N_P tau_0, the support feet's forces F_s) by the force method, blended across
        support changes (Eq. 33). motion: (F_sm, A, tau_0 of the closed form 29) if already computed."""
        index = self._diagnostics_index_of
        support = state.support
        legs = np.flatnonzero(support)
        num_feet = len(legs)
        J_s = state.foot_jacobians[legs].reshape(-1, NUM_VELOCITIES)
        true_normals = self._terrain.normals_at(state.foot_positions[legs])
        flat = self._config.normals == "flat"
        normals = _UP[:num_feet] if flat else true_normals
        alphas = self._foot_weights[legs]
        frames = ContactFrames(normals)
        tangential = None
        if motion is not None:
            F_sm, A, tangential = motion
        else:
            F_sm, A = MotionForces(
                M=state.M,
                h=state.h,
                J_s=J_s,
                qdd=qdd,
                tau_m=solution.tau_m,
                N_P=solution.N_P,
                support_qr=support_qr,
            )
        tau_0 = self._internal_forces(F_sm, A, solution, normals, alphas, frames, work, tangential=tangential)
        d[index["allocator_fallback"]] = float(work.fallback_this_tick)
        blends = False
        if transition is not None and self._config.support_change == "eq33" and A.shape[1] > 0:
            blends, x, w_4, w_i, w_j, landed, lifting = force_kernels.load_transition_blend(
                np.asarray(transition, dtype=float), legs.astype(np.int64), np.ascontiguousarray(state.q[4:7])
            )
        if blends:
            d[index["load_progress"]] = x
            # Eq. (33) blends three distributions F = F_sm + A tau_0 with weights that sum to one, so the
            # blend is reached exactly by blending tau_0: this is Eq. (32) with every foot selected. The
            # distributions without the legs that landed and without those that lift next come from the same
            # force method (with those feet unloaded), and only those with a nonzero weight are computed (at most
            # one of w_i, w_j is).

            def unloaded(feet):
                if len(feet) == 0:
                    return tau_0
                return self._internal_forces(
                    F_sm, A, solution, normals, alphas, frames, work, unloaded=tuple(int(k) for k in feet)
                )

            tau_0 = w_4 * tau_0 + sum(w * unloaded(feet) for w, feet in ((w_i, landed), (w_j, lifting)) if w > 0.0)
        F_s = F_sm + A @ tau_0
        self._record_forces(F_s, legs, frames, true_normals if flat else None, d, work)
        return solution.tau_m + solution.N_P @ tau_0, F_s

    def _record_forces(self, F_s, legs, frames, true_normals, d, work: TickWork) -> None:
        """The support feet's forces F_s and the friction they need (about the frames' normals, and the terrain's
        true normals where those differ) in the diagnostics; the latter for the run's largest too."""
        index = self._diagnostics_index_of
        mu_used = float(RequiredFriction(F_s, frames=frames, unloaded_below=UNLOADED_FORCE).max())
        mu_true = mu_used
        if true_normals is not None:
            mu_true = float(RequiredFriction(F_s, true_normals, unloaded_below=UNLOADED_FORCE).max())
        d[index["mu_required_max"]] = mu_used
        d[index["mu_required_true_max"]] = mu_true
        if len(legs) >= 2:
            work.required_mu = mu_true
        start = index["F_LF_x"]
        for k, leg in enumerate(legs):
            d[start + 3 * leg : start + 3 * leg + 3] = F_s[3 * k : 3 * k + 3]

    def _internal_forces(
        self, F_sm, A, solution, normals, alphas, frames, work: TickWork, unloaded=None, tangential=None
    ):
        """tau_0 of the configured force method; with `unloaded`, with that leg carrying nothing (Eq. 33's
        F^{i} or F^{j}); `tangential`: (29)'s tau_0 if known. The counts and the fallback flag go to `work` and
        the diagnostics."""
        problem = ForceProblem(
            F_sm=F_sm,
            A=A,
            tau_m=solution.tau_m,
            N_P=solution.N_P,
            frames=frames if frames is not None else ContactFrames(normals),
            alphas=alphas,
            unloaded=unloaded,
            tangential_tau_0=tangential,
        )
        allocation = self._allocator.AllocateInternalForces(problem, with_friction=False)
        work.fallbacks += int(allocation.fallback)
        work.fallback_this_tick = work.fallback_this_tick or (unloaded is None and allocation.fallback)
        work.torque_limited += int(allocation.torque_limited)
        work.torque_infeasible += int(allocation.torque_infeasible)
        work.normal_limited += int(allocation.normal_limited)
        return allocation.tau_0


def CheckTasks(tasks) -> None:
    """Raises ValueError unless the hierarchy is Task objects with distinct names, the support constraints first."""
    if not tasks or type(tasks[0]) is not SupportTask:
        # Exactly SupportTask: the tick takes its rows as the support Jacobian of Eqs. (4)-(8) and (21)-(23).
        first = tasks[0] if tasks else None
        raise ValueError(f"tasks[0]={first!r}: the support constraints (SupportTask) must be the first task")
    seen = set()
    for i, task in enumerate(tasks):
        if not isinstance(task, Task):
            raise ValueError(f"tasks[{i}]={task!r} is not a hosc.control.tasks.Task")
        if isinstance(task, SupportTask) and i > 0:
            raise ValueError(f"tasks[{i}]: the support constraints can only be the first task")
        if task.name in seen:
            raise ValueError(f"tasks[{i}].name={task.name!r} appears twice")
        seen.add(task.name)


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
        - tau_measured
        - foot_contact
        output_ports:
        - tau_desired
        - diagnostics
        - q_desired
        - v_desired
        - joint_mode

    Every `period` it builds the tasks (Sec. VII-B: support constraints, base position or CoG, swing foot,
    base orientation, joint posture, in the scenario's order and gains), solves Algorithm 1 for q_dd and
    Eq. (8) for tau_m with the scenario's projection (Eq. 5, 6 or 7), and holds tau_desired = tau_m within
    the effort limits (what a limit clipped is in the diagnostics, saturation_<joint>, and counted in the
    metrics torque_saturated_ticks and torque_saturation_max_nm) until the next tick (the one-sample delay of
    the hardware). With no foot in support, a rank-deficient stack or a non-finite result it outputs joint
    damping instead, never NaN, and says so in `diagnostics.status`.

    The tick is `ControllerTick.Step`, a function of the inputs and of the memory this system keeps in its
    Context (TickMemory; the system calls StepVectors, the same with the memory as that vector);
    `RunStatistics(context)` reads the run's counters from there.
    """

    def __init__(
        self,
        *,
        model: RobotModel,
        config: ControllerConfig,
        q_joint_nominal: np.ndarray,
        terrain: Terrain,
        tasks: list[Task] | None = None,
    ):
        super().__init__()
        self.tick = ControllerTick(
            model=model, config=config, q_joint_nominal=q_joint_nominal, terrain=terrain, tasks=tasks
        )
        self.Diagnostics = self.tick.Diagnostics
        self._tick_us_index = self.Diagnostics._fields.index("tick_us")
        self._tick_inputs_us_index = self.Diagnostics._fields.index("tick_inputs_us")
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._support = self.DeclareVectorInputPort("support_state", SUPPORT_STATE_SIZE)
        self._base_references = self.DeclareVectorInputPort("base_references", BASE_REFERENCE_SIZE)
        self._foot_references = self.DeclareVectorInputPort("swing_foot_references", SWING_FOOT_REFERENCE_SIZE)
        self._load_transition = self.DeclareVectorInputPort("load_transition", LOAD_TRANSITION_SIZE)
        self._tau_measured = self.DeclareVectorInputPort("tau_measured", NUM_JOINTS)
        self._foot_contact = self.DeclareVectorInputPort("foot_contact", SUPPORT_STATE_SIZE)
        self._tau_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._diagnostics_index = self.DeclareDiscreteState(self.tick.num_diagnostics)
        self._q_desired_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._v_desired_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._joint_mode_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._memory_index = self.DeclareDiscreteState(TickMemory().to_vector())
        self.period = config.period
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._Update)
        self.DeclareStateOutputPort("tau_desired", self._tau_index)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics_index)
        self.DeclareStateOutputPort("q_desired", self._q_desired_index)
        self.DeclareStateOutputPort("v_desired", self._v_desired_index)
        self.DeclareStateOutputPort("joint_mode", self._joint_mode_index)

    def memory(self, context) -> TickMemory:
        """The controller's run state in this (the controller's own) context."""
        return TickMemory.from_vector(context.get_discrete_state(self._memory_index).value())

    def RunStatistics(self, context) -> dict:
        """The run's controller figures for the metrics: required_mu_max, the allocator's counts and the torque
        limit's."""
        memory = self.memory(context)
        return {
            "torque_saturated_ticks": memory.torque_saturated_ticks,
            "torque_saturation_max_nm": memory.torque_saturation_max,
            "required_mu_max": memory.required_mu_max,
            "allocator_fallbacks": memory.allocator_fallbacks,
            "allocator_torque_limited": memory.allocator_torque_limited,
            "allocator_torque_infeasible": memory.allocator_torque_infeasible,
            "allocator_normal_limited": memory.allocator_normal_limited,
            "hqp_bounded_ticks": memory.hqp_bounded_ticks,
            "hqp_relaxed_ticks": memory.hqp_relaxed_ticks,
            "hqp_qp_failures": memory.hqp_qp_failures,
            "early_touchdowns": memory.early_touchdowns,
            "lost_feet": memory.lost_feet,
        }

    def _Update(self, context, discrete_state):
        start = time.perf_counter()
        x = self._state.Eval(context)
        memory = context.get_discrete_state(self._memory_index).value()
        planned = self._support.Eval(context)
        inputs = TickInputs(
            q=x[:NUM_POSITIONS],
            v=x[NUM_POSITIONS:],
            planned_support=planned,
            base_references=self._base_references.Eval(context),
            swing_foot_references=self._foot_references.Eval(context),
            load_transition=self._load_transition.Eval(context),
            tau_measured=self._tau_measured.Eval(context),
            # Evaluated only where the tick reads it (it is the plant's contact results, pulled through Python).
            foot_contact=self._foot_contact.Eval(context) if self.tick.NeedsFootContact(planned, memory) else None,
        )
        inputs_done = time.perf_counter()
        outputs, next_memory = self.tick.StepVectors(inputs, memory)
        # The tick's cost as a walk sees it: with the input ports' evaluation (which computes what upstream
        # systems output at this time: the planner's references, the contact switches) and the state's copies;
        # tick_inputs_us is that evaluation's part.
        outputs.diagnostics[self._tick_us_index] = (time.perf_counter() - start) * 1e6
        outputs.diagnostics[self._tick_inputs_us_index] = (inputs_done - start) * 1e6
        discrete_state.set_value(self._tau_index, outputs.tau)
        discrete_state.set_value(self._diagnostics_index, outputs.diagnostics)
        # Where the tick fell back before computing the swing joints' references, the last ones are held.
        for index, value in (
            (self._q_desired_index, outputs.q_desired),
            (self._v_desired_index, outputs.v_desired),
            (self._joint_mode_index, outputs.joint_mode),
        ):
            if value is not None:
                discrete_state.set_value(index, value)
        discrete_state.set_value(self._memory_index, next_memory)
