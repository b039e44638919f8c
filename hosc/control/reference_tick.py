"""The reference controller tick: numpy and Drake for the kinematics, the dynamics, Algorithm 1, Eq. (8) and the
force methods, the executable specification the compiled tick (hosc.control.kernels) is tested against. The
stages that are not themselves cross-checked (the late feet, the swing legs' inverse kinematics, V-B, the
fallback, the effort limits, the tasks' rows) are the compiled code's, called from here.

`ReferenceTick` is a part of hosc.control.hybrid_osc.ControllerTick (controller.implementation: reference);
it reads the tick's configuration and shares its force allocation stage (ControllerTick._allocate).
"""

import dataclasses as dc
import time

import numpy as np

from hosc.control import kernels
from hosc.control.hqp import BaseEquationRows, ContactInequalities, Equalities, Hierarchy, Torques
from hosc.control.inverse_dynamics import SolveInverseDynamics, SupportProjection
from hosc.control.kernels import (
    STATUS_NO_SUPPORT,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_RANK_DEFICIENT,
)
from hosc.control.task_prioritization import PrioritizeTasks, TaskTerms
from hosc.control.tasks import (
    SwingFootTask,
    TaskState,
    swing_rows,
)
from hosc.control.tick_data import (
    TickInputs,
    TickMemory,
    TickOutputs,
    TickWork,
    _all_finite,
    _weighted,
)
from hosc.forces import force_kernels
from hosc.forces.closed_forms import ContactFrames, TangentialSelection
from hosc.forces.contact_forces import (
    TORQUE_EXCESS_TOLERANCE,
)
from hosc.linalg import complete_qr
from hosc.model.naming import (
    FEET,
    LEGS,
    NUM_JOINTS,
    NUM_VELOCITIES,
)
from hosc.planning.references import (
    SUPPORT_STATE_SIZE,
)

_ALL_IN_CONTACT = np.ones(SUPPORT_STATE_SIZE)


class ReferenceTick:
    """The reference path of ControllerTick (see the module docstring)."""

    def _reference_step(self, inputs: TickInputs, memory_vector: np.ndarray) -> tuple[TickOutputs, TickMemory]:
        """The reference tick: numpy and Drake for the kinematics, dynamics, Algorithm 1, Eq. (8) and the force
        methods (the specification the compiled tick is tested against), the compiled code's stages for the rest
        (the late and early feet, the swing legs' inverse kinematics, the effort limits and the fallback)."""
        start = time.perf_counter()
        planned = np.asarray(inputs.planned_support, dtype=float)
        contact = _ALL_IN_CONTACT if inputs.foot_contact is None else np.asarray(inputs.foot_contact, dtype=float)
        memory = TickMemory.from_vector(memory_vector)
        next_vector = np.array(memory_vector, dtype=float)
        support = np.zeros(len(LEGS), dtype=np.int64)
        foot_ref = np.array(inputs.swing_foot_references, dtype=float)
        kernels.support_into(planned, contact, memory_vector, self._settings, support, foot_ref, next_vector)
        q, v = np.asarray(inputs.q), np.asarray(inputs.v)
        if np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and support.any():  # as the compiled begin's checks
            self._model.SetState(q, v)
            positions = np.ascontiguousarray(self._model.CalcFootPositions())
            kernels.early_feet_into(planned, contact, positions, memory_vector, self._settings, foot_ref, next_vector)
            kernels.lost_feet_into(contact, positions, memory_vector, self._settings, support, foot_ref, next_vector)
        work = TickWork(
            foot_contact=contact,
            tau_measured=np.zeros(NUM_JOINTS) if inputs.tau_measured is None else np.asarray(inputs.tau_measured),
            q_history=memory.q_history,
            q_history_count=memory.q_history_count,
            measured_qdd=memory.measured_qdd,
            previous_qdd=memory.previous_qdd,
        )
        tau, diagnostics = self._torques(q, v, support, inputs.base_references, foot_ref, inputs.load_transition, work)
        tau = np.array(tau, dtype=float)
        saturation = kernels.effort_limits_into(tau, self._settings.effort_limit, diagnostics[self._saturation_index])
        diagnostics[self._diagnostics_index_of["allocator_fallbacks"]] = memory.allocator_fallbacks + work.fallbacks
        diagnostics[self._diagnostics_index_of["tick_us"]] = (time.perf_counter() - start) * 1e6
        required_mu_max = memory.required_mu_max
        if work.required_mu is not None:
            required_mu_max = max(required_mu_max, work.required_mu)
        # The support's entries as support_into wrote them; the rest as this tick leaves them.
        next_memory = dc.replace(
            TickMemory.from_vector(next_vector),
            q_history=work.q_history,
            q_history_count=work.q_history_count,
            measured_qdd=work.measured_qdd,
            previous_qdd=work.previous_qdd,
            required_mu_max=required_mu_max,
            allocator_fallbacks=memory.allocator_fallbacks + work.fallbacks,
            allocator_torque_limited=memory.allocator_torque_limited + work.torque_limited,
            allocator_torque_infeasible=memory.allocator_torque_infeasible + work.torque_infeasible,
            torque_saturated_ticks=memory.torque_saturated_ticks + (saturation > TORQUE_EXCESS_TOLERANCE),
            torque_saturation_max=max(memory.torque_saturation_max, saturation),
            allocator_normal_limited=memory.allocator_normal_limited + work.normal_limited,
            hqp_bounded_ticks=memory.hqp_bounded_ticks + work.hqp_bounded,
            hqp_relaxed_ticks=memory.hqp_relaxed_ticks + work.hqp_relaxed,
            hqp_qp_failures=memory.hqp_qp_failures + work.hqp_failures,
        )
        outputs = TickOutputs(
            tau=tau,
            diagnostics=diagnostics,
            q_desired=work.q_desired,
            v_desired=work.v_desired,
            joint_mode=work.joint_mode,
        )
        return outputs, next_memory

    def _kinematics(self, q, v):
        """Foot positions (4, 3), Jacobians (4, 3, 18) and J_dot v (4, 3) from Drake, after SetState on the model."""
        model = self._model
        return (
            model.CalcFootPositions(),
            np.array([model.CalcFootJacobian(foot) for foot in FEET]),
            np.array([model.CalcFootJdotV(foot) for foot in FEET]),
        )

    def _torques(self, q, v, support, base_ref, foot_ref, transition, work: TickWork):
        # Diagnostics are written by index: namedview attribute access costs about 2 us per field.
        d = np.zeros(self.num_diagnostics)
        index = self._diagnostics_index_of
        support = np.asarray(support) > 0.5
        d[index["num_support"]] = int(support.sum())
        if not (_all_finite(q) and _all_finite(v)):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        if not support.any():
            return self._fallback(v, d, STATUS_NO_SUPPORT)
        model = self._model
        model.SetState(q, v)
        q = model.q()  # with the quaternion normalized
        v = np.asarray(v, dtype=float)
        M, h = np.ascontiguousarray(model.CalcMassMatrix()), model.CalcCoriolisTerm() + model.CalcGravityTerm()
        positions, jacobians, jdot_v = self._kinematics(q, v)
        if self._hybrid:
            work.q_history, work.measured_qdd, work.q_history_count = kernels.measured_acceleration(
                np.asarray(q[7:], dtype=float),
                self._config.measured_encoder_resolution,
                np.ascontiguousarray(work.q_history, dtype=float),
                work.q_history_count,
                np.asarray(work.measured_qdd, dtype=float),
                self._config.period,
                self._config.measured_acceleration_cutoff,
            )
            self._swing_joint_references(q, v, support, foot_ref, jacobians, work)
        state = TaskState(
            q=q,
            v=v,
            support=support,
            base_references=base_ref,
            swing_foot_references=foot_ref,
            foot_positions=positions,
            foot_jacobians=jacobians,
            foot_jdot_v=jdot_v,
            M=M,
            h=h,
            model=model,
        )
        try:
            if self._config.formulation == "hqp":
                return self._solve_hqp(state, transition, d, work)
            return self._solve(state, transition, d, work)
        except np.linalg.LinAlgError:
            return self._fallback(v, d, STATUS_NOT_FINITE)

    def _solve(self, state: TaskState, transition, d, work: TickWork):
        index = self._diagnostics_index_of
        v = state.v
        terms = self._build_tasks(state, d, work)
        J_s = terms[0].J
        num_feet = J_s.shape[0] // 3
        built = [t for t in terms if t is not None]
        tolerance = self._config.singular_value_tolerance
        # One QR of J_s^T serves Algorithm 1's first task (the support constraints), the QR projection
        # (Eq. 6) and the pseudo-inverse (J_s^T)^+ of Eqs. (21) and (23).
        support_qr = complete_qr(J_s.T)
        result = PrioritizeTasks(built, NUM_VELOCITIES, tolerance, first_task_qr=support_qr)
        qdd, ranks, residuals = result.qdd, result.ranks, result.residuals
        k_built = 0
        configured = [t for k, t in enumerate(terms) if k != work.extra_task_position]
        for k, task_terms in enumerate(configured):
            if task_terms is not None:
                if k_built == work.extra_task_position:
                    k_built += 1  # the swing-joint task has no diagnostics entry of its own
                d[self._task_rank_index[k]] = ranks[k_built]
                d[self._task_residual_index[k]] = residuals[k_built]
                k_built += 1
        d[-NUM_VELOCITIES:] = qdd
        work.previous_qdd = qdd
        if ranks[0] < 3 * num_feet:
            return self._fallback(v, d, STATUS_RANK_DEFICIENT)
        solution = self._inverse_dynamics(state, J_s, qdd, support_qr)
        d[index["torque_rank"]] = solution.rank
        d[index["internal_force_dim"]] = solution.N_P.shape[1]
        if not _all_finite(solution.tau_m):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        tau, _ = self._allocate(state, qdd, solution, support_qr, transition, d, work)
        if not _all_finite(tau):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        d[index["status"]] = STATUS_OK
        return tau, d

    def _inverse_dynamics(self, state: TaskState, J_s, qdd, support_qr):
        """Eq. (8)'s motion torques and the internal forces' torques for q_dd, as configured."""
        return SolveInverseDynamics(
            M=state.M,
            h=state.h,
            J_s=J_s,
            qdd=qdd,
            projection=self._config.projection,
            torque_weight=self._torque_weight,
            singular_value_tolerance=self._config.singular_value_tolerance,
            support_qr=support_qr,
        )

    def _least_normal_forces(self, state: TaskState, transition, legs) -> np.ndarray:
        """The least normal force of each support foot: hqp_min_normal_force, scaled down for the legs Eq. (33) is
        unloading or loading by the weight of the distribution that has them carry nothing (the cascade's shaping
        unloads a leg before it lifts; a bound on it would hold it pressing to the end)."""
        forces = np.full(len(legs), self._config.hqp_min_normal_force)
        if transition is None or self._config.support_change != "eq33":
            return forces
        blends, _, _, w_i, w_j, landed, lifting = force_kernels.load_transition_blend(
            np.asarray(transition, dtype=float), legs.astype(np.int64), np.ascontiguousarray(state.q[4:7])
        )
        if blends:
            forces[landed] *= 1.0 - w_i
            forces[lifting] *= 1.0 - w_j
        return forces

    def _solve_hqp(self, state: TaskState, transition, d, work: TickWork):
        """controller.formulation: hqp (hosc.control.hqp): the tasks as levels over [q_dd; F_s] with the contacts'
        and the joints' limits at every level, then q_dd's least norm, then the force shaping of Sec. VI: the
        least weighted tangential difference (Eq. 28's D) from the distribution the cascade gives for that q_dd
        (Eqs. 29 and 33), then that distribution."""
        index = self._diagnostics_index_of
        config = self._config
        v, M, h = state.v, state.M, state.h
        terms = self._build_tasks(state, d, work)
        support_terms = terms[0]
        J_s = support_terms.J
        n, c = NUM_VELOCITIES, J_s.shape[0] // 3
        support_qr = complete_qr(J_s.T)
        diagonal = np.abs(np.diag(support_qr[1]))
        if c == 0 or diagonal.min() <= config.singular_value_tolerance * max(diagonal.max(), 1.0):
            return self._fallback(v, d, STATUS_RANK_DEFICIENT)
        legs = np.flatnonzero(state.support)
        frames = ContactFrames(self._terrain.normals_at(state.foot_positions[legs]))
        inequalities = ContactInequalities(
            M,
            h,
            J_s,
            frames,
            mu=config.mu_safety,
            min_normal_force=self._least_normal_forces(state, transition, legs),
            torque_limit=self._settings.effort_limit,
            # In hybrid mode only the support legs' joints are torque controlled.
            torque_joints=np.flatnonzero(np.repeat(state.support, 3)) if self._hybrid else None,
        )

        def over_x(J):  # rows over q_dd, as rows over x = [q_dd; F_s]
            return np.hstack([J, np.zeros((J.shape[0], 3 * c))])

        base = BaseEquationRows(M, h, J_s)
        equalities = [(over_x(J_s), support_terms.r_dd_desired - support_terms.Jdot_v), (base.A, base.b)]
        if work.extra_task_position is not None:  # hybrid mode: the position-controlled joints' accelerations
            given = terms[work.extra_task_position]
            equalities.append((over_x(given.J), given.r_dd_desired - given.Jdot_v))
        hierarchy = Hierarchy(
            Equalities(np.vstack([A for A, _ in equalities]), np.concatenate([b for _, b in equalities])),
            inequalities,
            tolerance=config.singular_value_tolerance,
        )
        configured = [t for k, t in enumerate(terms) if k != work.extra_task_position]
        for k, task_terms in enumerate(configured):
            if k == 0 or task_terms is None:
                continue
            report = hierarchy.Level(over_x(task_terms.J), task_terms.r_dd_desired - task_terms.Jdot_v)
            d[self._task_rank_index[k]] = report.rank
            d[self._task_residual_index[k]] = report.residual
            d[self._task_bounded_index[k]] = float(report.bounded)
        hierarchy.Level(np.eye(n, n + 3 * c), np.zeros(n))  # q_dd's least norm, as Algorithm 1 leaves it
        qdd = hierarchy.x[:n].copy()
        solution = self._inverse_dynamics(state, J_s, qdd, support_qr)
        _, target = self._allocate(state, qdd, solution, support_qr, transition, d, work)
        D_T = TangentialSelection(frames, self._foot_weights[legs])
        hierarchy.Level(np.hstack([np.zeros((2 * c, n)), D_T]), D_T @ target)
        hierarchy.Level(np.eye(3 * c, n + 3 * c, n), target)
        x = hierarchy.x
        tau = Torques(M, h, J_s, x)
        self._record_forces(x[n:], legs, frames, None, d, work)
        d[-NUM_VELOCITIES:] = x[:n]
        work.previous_qdd = x[:n].copy()
        work.hqp_bounded = hierarchy.bounded
        d[index["hqp_relaxed"]] = float(hierarchy.relaxation)
        d[index["hqp_active_constraints"]] = float(hierarchy.ActiveCount())
        work.hqp_relaxed = hierarchy.relaxed
        work.hqp_failures = hierarchy.qp_failures
        if not _all_finite(tau):
            return self._fallback(v, d, STATUS_NOT_FINITE)
        d[index["status"]] = STATUS_OK
        return tau, d

    def _build_tasks(self, state: TaskState, d, work: TickWork) -> list:
        """Each task's terms in priority order; None for a task with nothing to do (no swing foot).

        In hybrid mode the swing feet are not operational-space tasks: their legs are position controlled, and
        the joint accelerations those legs will have are a task right after the support constraints (Sec. V).
        """
        terms = []
        for k, task in enumerate(self.tasks):
            task_terms = task.Evaluate(state)
            d[self._task_error_index[k]] = 0.0 if task_terms is None else task_terms.error
            if self._hybrid and isinstance(task, SwingFootTask):
                task_terms = None
            elif task_terms is not None and task.weight is not None:
                task_terms = _weighted(task, task_terms)
            terms.append(task_terms)
        if self._hybrid and not state.support.all():
            terms.insert(1, self._swing_joint_task(state, work))
            work.extra_task_position = 1
        else:
            work.extra_task_position = None
        return terms

    def _swing_joint_task(self, state: TaskState, work: TickWork) -> TaskTerms:
        """The swing legs' joint accelerations q_dd_k as a task J = S_k (Sec. V-A to V-D)."""
        support = state.support
        rows = swing_rows(support)
        J = np.zeros((len(rows), NUM_VELOCITIES))
        J[np.arange(len(rows)), rows] = 1.0
        method = self._config.compensation
        M, h = state.M, state.h
        if method == "none":
            qdd_k = np.zeros(len(rows))  # V-A: neglected
        elif method == "measured":
            qdd_k = work.measured_qdd[[r - 6 for r in rows]]  # V-B
        elif method == "estimated":
            # V-C, Eq. (18): q_dd_k = S_k (P M)^+ P (S^T tau~ - b - g), with the measured SEA torques.
            J_s = state.foot_jacobians[support].reshape(-1, NUM_VELOCITIES)
            P = SupportProjection(self._config.projection, M, J_s)
            generalized = -h.copy()
            generalized[6:] += work.tau_measured
            qdd_k = (np.linalg.pinv(P @ M) @ (P @ generalized))[rows]
        else:
            # V-D, Eq. (19): q_dd_k = (S_k M S_k^T)^-1 (tau~_k - S_k M S_d^T q_dd_d - S_k (b + g)), with q_dd_d the
            # torque-controlled part of the last tick's desired acceleration.
            others = [r for r in range(NUM_VELOCITIES) if r not in rows]
            M_kk = M[np.ix_(rows, rows)]
            rhs = work.tau_measured[[r - 6 for r in rows]] - M[np.ix_(rows, others)] @ work.previous_qdd[others]
            qdd_k = np.linalg.solve(M_kk, rhs - h[rows])
        if method != "none":
            # A swing foot on the ground (just before lift-off clears it, or touching down early) does not
            # accelerate as a free leg would under its actuators' torques: Eqs. (18) and (19) would turn the
            # torque with which its position loop presses against the ground into a large acceleration, and
            # Algorithm 1 into reaction forces on the stance feet that can pull on them. Its legs' joints are
            # taken as at rest instead.
            k = 0
            for i in range(len(LEGS)):
                if not support[i]:
                    if work.foot_contact[i] > 0.5:
                        qdd_k[k : k + 3] = 0.0
                    k += 3
        return TaskTerms(J, np.zeros(len(rows)), qdd_k)

    def BuildTasks(self, support, base_ref, foot_ref) -> list[TaskTerms]:
        """The tasks' terms at the current model state (after SetState on the controller's model), for
        inspection and benchmarks."""
        model = self._model
        q, v = model.q(), model.v()
        positions, jacobians, jdot_v = self._kinematics(q, v)
        state = TaskState(
            q=q,
            v=v,
            support=np.asarray(support) > 0.5,
            base_references=base_ref,
            swing_foot_references=foot_ref,
            foot_positions=positions,
            foot_jacobians=jacobians,
            foot_jdot_v=jdot_v,
            M=np.ascontiguousarray(model.CalcMassMatrix()),
            h=model.CalcCoriolisTerm() + model.CalcGravityTerm(),
            model=model,
        )
        work = TickWork(
            foot_contact=np.ones(SUPPORT_STATE_SIZE),
            tau_measured=np.zeros(NUM_JOINTS),
            q_history=np.zeros((3, NUM_JOINTS)),
            q_history_count=0,
            measured_qdd=np.zeros(NUM_JOINTS),
            previous_qdd=np.zeros(NUM_VELOCITIES),
        )
        terms = self._build_tasks(state, np.zeros(self.num_diagnostics), work)
        return [t for t in terms if t is not None]

    def _swing_joint_references(self, q, v, support, foot_ref, jacobians, work: TickWork):
        """Joint references of the swing legs by inverse kinematics of their foot references (the compiled code's)."""
        work.q_desired = np.array(q[7:], dtype=float)
        work.v_desired = np.zeros(NUM_JOINTS)
        work.joint_mode = np.zeros(NUM_JOINTS)
        kernels.swing_joint_references_into(
            np.asarray(q, dtype=float),
            np.asarray(v, dtype=float),
            np.asarray(support, dtype=float),
            np.asarray(foot_ref, dtype=float),
            np.ascontiguousarray(jacobians, dtype=float),
            self._settings.velocity_limit,
            work.q_desired,
            work.v_desired,
            work.joint_mode,
        )

    def _fallback(self, v, d, status):
        d[self._diagnostics_index_of["status"]] = status
        tau = np.zeros(NUM_JOINTS)
        kernels.joint_damping_into(np.asarray(v, dtype=float), self._config.fallback_joint_damping, tau)
        return tau, d
