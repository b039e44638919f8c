"""The controller tick's data: what it reads (TickInputs), the run state it carries in the Context (TickMemory),
what it outputs (TickOutputs), the values one tick hands its later stages (TickWork), and the diagnostics' layout."""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.containers import namedview

from hosc.control import kernels
from hosc.control.kernels import (
    STATUS_NO_SUPPORT,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_RANK_DEFICIENT,
)
from hosc.control.task_prioritization import TaskTerms
from hosc.model.naming import (
    JOINTS,
    LEGS,
    NUM_JOINTS,
    NUM_VELOCITIES,
)
from hosc.planning.references import (
    SUPPORT_STATE_SIZE,
)

# A foot carrying less than this [N] counts as unloaded in the required-friction figures (Eq. 33 unloads a
# leg to zero before it lifts, where |f_t| / f_n is meaningless).
UNLOADED_FORCE = 2.0


def _weighted(task, terms: TaskTerms) -> TaskTerms:
    """The task's rows scaled by the square roots of its row weights (weighted least squares in Algorithm 1)."""
    root = np.sqrt(np.broadcast_to(task.weight, terms.r_dd_desired.shape))
    return TaskTerms(root[:, None] * terms.J, root * terms.Jdot_v, root * terms.r_dd_desired, terms.error)


# Values of the diagnostics' `status` entry.
STATUS_NAMES = {
    STATUS_OK: "ok",
    STATUS_NO_SUPPORT: "fallback_no_support",
    STATUS_RANK_DEFICIENT: "fallback_rank_deficient",
    STATUS_NOT_FINITE: "fallback_not_finite",
}


def MakeDiagnosticsView(task_names):
    """The named layout of the `diagnostics` output for a task list."""
    names = ["status", "num_support", "torque_rank", "internal_force_dim", "tick_us", "tick_inputs_us"]
    names += ["allocator_fallback", "allocator_fallbacks", "mu_required_max", "mu_required_true_max"]
    names += ["load_progress"]
    # controller.formulation hqp: 1 where the limits could not all hold this tick and the torque limits were moved
    # by their least violation, 2 where the contacts' limits had to move too; and the limits active at the
    # solution (0 for the cascade).
    names += ["hqp_relaxed", "hqp_active_constraints"]
    # The torque limit's stage: per joint the torque it removed, tau_allocated - tau_applied [N m] (0: not
    # saturated).
    names += [f"saturation_{joint}" for joint in JOINTS]
    names += [f"F_{leg}_{axis}" for leg in LEGS for axis in "xyz"]
    names += [f"{task}_rank" for task in task_names]
    names += [f"{task}_residual" for task in task_names]
    names += [f"{task}_error" for task in task_names]
    names += [f"{task}_bounded" for task in task_names]  # hqp: 1 where the limits bound the task's level
    names += [f"qdd_{i}" for i in range(NUM_VELOCITIES)]
    return namedview("Diagnostics", names)


def _norm(x: np.ndarray) -> float:
    # numpy.linalg.norm costs several microseconds of Python overhead per call; this is the tick's hot path.
    return math.sqrt(float(x @ x))


def _all_finite(x: np.ndarray) -> bool:
    # x @ x is NaN or inf exactly when some entry is: one dot product instead of isfinite and all.
    return math.isfinite(float(x @ x))


@dc.dataclass(frozen=True)
class TickInputs:
    """What the controller reads at a tick: its input ports' values."""

    q: np.ndarray  # generalized positions (19): base quaternion (w, x, y, z), base position [m], joints [rad]
    v: np.ndarray  # generalized velocities (18): base angular [rad/s] and linear [m/s] (world), joints [rad/s]
    planned_support: np.ndarray  # the plan's support state per leg (4): 1 support, 0 swing
    base_references: np.ndarray  # (BASE_REFERENCE_SIZE), see hosc.planning.references
    swing_foot_references: np.ndarray  # (SWING_FOOT_REFERENCE_SIZE), see hosc.planning.references
    load_transition: np.ndarray | None = None  # (LOAD_TRANSITION_SIZE), Eq. (33); None: no transition
    tau_measured: np.ndarray | None = None  # the actuators' torque sensors (12) [N m]; None: zeros
    foot_contact: np.ndarray | None = None  # contact per foot (4), 1 in contact; None: all in contact


@dc.dataclass(frozen=True)
class TickMemory:
    """The controller's run state, carried from one tick to the next in the Context (one discrete state vector).

    Everything the tick remembers is here; the tick itself is a function of (TickInputs, TickMemory).
    """

    # The last (up to) three quantized joint angles, oldest first [rad], for V-B's double difference.
    q_history: np.ndarray = dc.field(default_factory=lambda: np.zeros((3, NUM_JOINTS)))
    q_history_count: int = 0
    measured_qdd: np.ndarray = dc.field(default_factory=lambda: np.zeros(NUM_JOINTS))  # V-B, filtered [rad/s^2]
    previous_qdd: np.ndarray = dc.field(default_factory=lambda: np.zeros(NUM_VELOCITIES))  # last q_dd_d, Eq. (19)
    # Feet the plan put back in support that have not touched the ground yet, and for how long [s].
    awaiting_contact: np.ndarray = dc.field(default_factory=lambda: np.zeros(SUPPORT_STATE_SIZE, dtype=bool))
    late_time: np.ndarray = dc.field(default_factory=lambda: np.zeros(SUPPORT_STATE_SIZE))
    planned_before: np.ndarray = dc.field(default_factory=lambda: np.ones(SUPPORT_STATE_SIZE, dtype=bool))
    # Swing feet that touched down early (controller.early_touchdown), held at their references of then (4, 3) [m]
    # until the plan's touchdown.
    landed_early: np.ndarray = dc.field(default_factory=lambda: np.zeros(SUPPORT_STATE_SIZE, dtype=bool))
    landed_at: np.ndarray = dc.field(default_factory=lambda: np.zeros((SUPPORT_STATE_SIZE, 3)))
    # Where each support foot was on the first tick it supported (4, 3) [m], for controller.lost_feet.
    anchored: np.ndarray = dc.field(default_factory=lambda: np.zeros(SUPPORT_STATE_SIZE, dtype=bool))
    anchored_at: np.ndarray = dc.field(default_factory=lambda: np.zeros((SUPPORT_STATE_SIZE, 3)))
    # Run statistics: the largest mu_required_true_max of a tick with two or more support feet, the force
    # optimizer's fallbacks, and the torque-limited (29)'s QP distributions and infeasible ones (a tick blending
    # Eq. (33)'s distributions may count twice).
    required_mu_max: float = 0.0
    allocator_fallbacks: int = 0
    allocator_torque_limited: int = 0
    allocator_torque_infeasible: int = 0
    allocator_normal_limited: int = 0  # distributions (29) gave with every foot pressing by its QP (unilateral)
    # Ticks on which the effort limits clipped a torque by more than TORQUE_EXCESS_TOLERANCE (one bit of the drives'
    # torque command: a solution at an active limit overshoots it by rounding), and the most any tick clipped [N m].
    torque_saturated_ticks: int = 0
    torque_saturation_max: float = 0.0
    # controller.formulation hqp: ticks on which a limit bound a level, ticks on which the limits could not all
    # hold and were moved by their least violation, and QPs that did not end optimal (their level took no step).
    hqp_bounded_ticks: int = 0
    hqp_relaxed_ticks: int = 0
    hqp_qp_failures: int = 0
    early_touchdowns: int = 0  # swing feet that touched down early (controller.early_touchdown)
    lost_feet: int = 0  # support feet dropped from the support, having lost the ground (controller.lost_feet)

    SIZE = kernels.MEMORY.size  # the layout: kernels.MEMORY, block by block as these fields

    def to_vector(self) -> np.ndarray:
        x = np.empty(TickMemory.SIZE)
        for name, start, stop, kind in _MEMORY_BLOCKS:
            if kind is None or kind is bool:
                x[start:stop] = getattr(self, name).reshape(-1)
            else:
                x[start] = getattr(self, name)
        return x

    @staticmethod
    def from_vector(x: np.ndarray) -> "TickMemory":
        x = np.array(x, dtype=float)  # one copy, of which the fields are views: the context's vector stays apart
        fields = {}
        for name, start, stop, kind in _MEMORY_BLOCKS:
            if kind is None:
                fields[name] = x[start:stop].reshape(_MEMORY_SHAPES[name])
            elif kind is bool:
                fields[name] = x[start:stop] > 0.5
            else:
                fields[name] = kind(x[start])
        return TickMemory(**fields)


def _memory_blocks():
    """(field, start and stop of its block of kernels.MEMORY, its kind: None for a float array, bool for a bool
    array, else the scalar's type) for each of TickMemory's fields."""
    default = TickMemory()
    assert sorted(field.name for field in dc.fields(TickMemory)) == sorted(kernels.MEMORY.names)
    blocks = []
    for field in dc.fields(TickMemory):
        value = getattr(default, field.name)
        block = kernels.MEMORY.slice(field.name)
        kind = type(value) if not isinstance(value, np.ndarray) else (bool if value.dtype == bool else None)
        blocks.append((field.name, block.start, block.stop, kind))
    return tuple(blocks)


_MEMORY_SHAPES = {field.name: np.shape(getattr(TickMemory(), field.name)) for field in dc.fields(TickMemory)}
_MEMORY_BLOCKS = _memory_blocks()


@dc.dataclass(frozen=True)
class TickOutputs:
    """What the controller outputs after a tick (held until the next one)."""

    tau: np.ndarray  # joint torques (12) [N m], within the effort limits (the clipped part in the diagnostics)
    diagnostics: np.ndarray  # see MakeDiagnosticsView
    q_desired: np.ndarray  # joint position references (12) [rad] of the position-controlled swing legs
    v_desired: np.ndarray  # their joint rate references (12) [rad/s]
    joint_mode: np.ndarray  # per joint (12): MODE_POSITION for a position-controlled swing joint, else 0


@dc.dataclass
class TickWork:
    """Values one tick computes for its later stages; made fresh at every tick, never kept."""

    foot_contact: np.ndarray
    tau_measured: np.ndarray
    q_history: np.ndarray
    q_history_count: int
    measured_qdd: np.ndarray
    previous_qdd: np.ndarray
    # The swing joints' references; None where the tick did not compute them (a fallback), so that the held
    # outputs keep the last ones.
    q_desired: np.ndarray | None = None
    v_desired: np.ndarray | None = None
    joint_mode: np.ndarray | None = None
    extra_task_position: int | None = None
    required_mu: float | None = None  # mu_required_true_max of this tick if two or more feet support
    fallbacks: int = 0
    torque_limited: int = 0
    torque_infeasible: int = 0
    normal_limited: int = 0
    fallback_this_tick: bool = False  # the main allocation (not Eq. 33's three-leg ones) fell back
    hqp_bounded: bool = False  # formulation hqp: a limit bound a level
    hqp_relaxed: bool = False  # formulation hqp: the limits could not all hold and were moved by their least violation
    hqp_failures: int = 0  # formulation hqp: the QPs that did not end optimal (their level took no step)
