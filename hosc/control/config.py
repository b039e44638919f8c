"""The controllers' configuration: which controller, the task hierarchy and its gains (Sec. VII-B), the hybrid
mode's swing-leg compensation (Sec. V), and the contact force allocator's settings (Sec. VI) it inherits."""

import dataclasses as dc
import math

from hosc.control.inverse_dynamics import PROJECTIONS
from hosc.forces.contact_forces import FORCE_METHODS, AllocatorConfig
from hosc.model.naming import LEGS, NUM_JOINTS
from hosc.validation import check_choice, check_range

CONTROLLER_KINDS = ("joint_pd", "hybrid_osc")
TASK_NAMES = ("support", "base_position", "com_position", "swing_foot", "base_orientation", "joint_posture")
IMPLEMENTATIONS = ("compiled", "reference")
COMPENSATIONS = ("none", "measured", "estimated", "predicted")


def force_method_choices() -> tuple[str, ...]:
    """The force methods a scenario may name: every registered one but those that need desired forces."""
    return tuple(name for name, method in FORCE_METHODS.items() if method.scenario_choice)


@dc.dataclass
class TaskConfig:
    # One task of the hierarchy (Hutter 2012, Sec. VII-B), in priority order within the list:
    # `support` (the support constraints of Eq. 2, mandatory first on a floating base), `base_position`
    # or `com_position`, `swing_foot`, `base_orientation`, `joint_posture`.
    name: str = "support"
    # PD gains of the task's desired acceleration r_dd = kp (r_des - r) + kd (r_dot_des - r_dot) + r_dd_des
    # [1/s^2], [1/s]. For `support`, kd damps the feet's velocity (r_dd = -kd r_dot); kp is unused there.
    kp: float = 0.0
    kd: float = 0.0
    # Row weights: empty (none), one positive number for every row, or one per row (3 for the base tasks, 12 for
    # joint_posture). Algorithm 1 then meets the task in the weighted least-squares sense where it cannot meet it
    # exactly; where it can, the weights change nothing. Not for support and swing_foot (their rows come and go
    # with the feet).
    weight: list[float] = dc.field(default_factory=list)
    # joint_posture's nominal joint angles, 12 in hosc.model.naming's order [rad]; empty: the initial posture.
    target: list[float] = dc.field(default_factory=list)


# Rows of the tasks that accept row weights, by name.
_WEIGHTED_ROWS = {"base_position": 3, "com_position": 3, "base_orientation": 3, "joint_posture": 12}


FORMULATIONS = ("cascade", "hqp")


def _default_tasks() -> list[TaskConfig]:
    return [
        TaskConfig(name="support", kp=0.0, kd=0.0),
        TaskConfig(name="base_position", kp=150.0, kd=25.0),
        TaskConfig(name="swing_foot", kp=400.0, kd=40.0),
        TaskConfig(name="base_orientation", kp=150.0, kd=25.0),
        TaskConfig(name="joint_posture", kp=20.0, kd=5.0),
    ]


@dc.dataclass
class ControllerConfig(AllocatorConfig):
    """controller.* of a scenario: which controller, its tasks and gains, and (inherited) the force allocator's
    settings."""

    # `joint_pd`: joint-space PD plus support-consistent gravity compensation (the baseline).
    # `hybrid_osc`: the hybrid operational space controller (Algorithm 1 and Eq. 8).
    kind: str = "joint_pd"
    # Controller update period [s] (400 Hz as on StarlETH, Sec. VIII-A).
    period: float = 0.0025
    # Body mass of the controller's model relative to the simulated robot (1.0: no mismatch).
    model_mass_scale: float = 1.0
    # Joint PD gains of the baseline controller [N m/rad], [N m s/rad].
    joint_kp: float = 150.0
    joint_kd: float = 1.5
    # How the tick computes: `compiled` (the numerical core as compiled code, hosc.control.kernels) or
    # `reference` (numpy and Drake throughout: the executable specification the compiled tick is tested against).
    implementation: str = "compiled"
    # Support null-space projection of the inverse dynamics: `osc` (Eq. 5), `qr` (Eq. 6), `direct` (Eq. 7).
    projection: str = "qr"
    # The task hierarchy, highest priority first.
    tasks: list[TaskConfig] = dc.field(default_factory=_default_tasks)
    # Diagonal torque weight W of the weighted pseudo-inverse in Eq. (8), per joint type HAA, HFE, KFE.
    torque_weight: list[float] = dc.field(default_factory=lambda: [1.0, 1.0, 1.0])
    # Singular values below this (relative to max(1, largest)) count as zero in the pseudo-inverses.
    singular_value_tolerance: float = 1e-6
    # Joint damping [N m s/rad] of the fallback used when the task stack cannot be solved.
    fallback_joint_damping: float = 1.0
    # Surface normals for the force distribution: `terrain` (the true normals of the known terrain) or
    # `flat` (world z everywhere: the flat-ground assumption of the paper's Fig. 9).
    normals: str = "terrain"
    # Geometric weights alpha_i of Eq. (28) per leg LF, RF, LH, RH.
    foot_weights: list[float] = dc.field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0])
    # `torque`: every leg torque controlled, swing feet as operational-space tasks. `hybrid` (Sec. V): swing
    # legs position controlled by the actuators' LQG loops (needs actuators: sea), their joint accelerations a
    # task of Algorithm 1 obtained by `compensation`.
    mode: str = "torque"
    # Swing-leg acceleration in hybrid mode: `none` (V-A, zero), `measured` (V-B, filtered double difference
    # of the joint encoders), `estimated` (V-C, Eq. 18 from the measured SEA torques), `predicted` (V-D, Eq. 19).
    compensation: str = "predicted"
    # Cut-off of the low-pass filter on the double-differenced encoder signal (measured) [Hz].
    measured_acceleration_cutoff: float = 30.0
    # Resolution of the encoders the measured compensation differentiates [rad]: StarlETH's 14-bit joint
    # encoders (as the SEA model's); 0 for ideal encoders.
    measured_encoder_resolution: float = 3.8e-4
    # Support changes: `eq33` blends the contact forces with the base's progress so that a leg is unloaded
    # before it lifts and loaded gradually after it lands (Eq. 33); `abrupt` switches them at once.
    support_change: str = "eq33"
    # true: a swing foot that touches the ground while its reference descends (after the swing's highest point) has
    # landed: it is held where it touched, position controlled, until the plan's touchdown (counted in
    # early_touchdowns). false: its position loop follows the reference on down to the plan's touchdown (the
    # paper's). Off by default: it rescues hqp on rough draws whose front touchdowns rocked the base, but the
    # cascade's RoughWalk slides more with it (docs/hqp.md).
    early_touchdown: bool = False
    # true: a support foot whose switch opens after its centre moved more than the foot's radius from where it
    # stood when it began to support has lost the ground (it bounced off as it touched down, or slid off): it is
    # dropped from the support, position controlled again and searching for the ground below its foothold as a
    # late foot, until its switch closes (counted in lost_feet). false: a foot the plan and its touchdown put in
    # support supports until the plan lifts it (the paper's). Off by default, as early_touchdown (docs/hqp.md).
    lost_feet: bool = False
    # How the tick solves the tasks and the forces: `cascade`, Algorithm 1 then the force distribution of Sec. VI
    # with the contact limits after the fact (the paper's); `hqp`, the tasks as priority levels of one hierarchy
    # over the accelerations and the contact forces with every support foot pressing at least hqp_min_normal_force
    # within its friction cone at mu_safety, and the torques within the effort limits, at every level
    # (hosc.control.hqp; docs/hqp.md).
    formulation: str = "cascade"
    # formulation hqp: the least normal force every support foot presses with at every level [N], a hard limit.
    # min_normal_force, the force programs' and the guard's bound, is the lowest level's target there (through the
    # distribution of Sec. VI): a hard bound above the forces the plan's stances give at equilibrium leaves an
    # unbalanced moment (a foot off the diagonal the base crosses carries next to nothing at the crossing).
    hqp_min_normal_force: float = 2.0

    def validate(self, prefix: str = "controller") -> None:
        check_choice(f"{prefix}.kind", self.kind, CONTROLLER_KINDS)
        check_range(f"{prefix}.period", self.period, 0.0, 0.1, low_open=True)
        check_range(f"{prefix}.model_mass_scale", self.model_mass_scale, 0.5, 2.0)
        check_range(f"{prefix}.joint_kp", self.joint_kp, 0.0, 1e4)
        check_range(f"{prefix}.joint_kd", self.joint_kd, 0.0, 1e3)
        check_choice(f"{prefix}.projection", self.projection, PROJECTIONS)
        validate_tasks(self.tasks, f"{prefix}.tasks")
        if len(self.torque_weight) != 3:
            raise ValueError(f"{prefix}.torque_weight={self.torque_weight!r} must have 3 entries (HAA, HFE, KFE)")
        for i, weight in enumerate(self.torque_weight):
            check_range(f"{prefix}.torque_weight[{i}]", weight, 0.0, 1e6, low_open=True)
        check_range(f"{prefix}.singular_value_tolerance", self.singular_value_tolerance, 0.0, 1e-1, low_open=True)
        # Not `selective` (Eq. 32): it needs desired forces, which no plan here gives.
        check_choice(f"{prefix}.force_method", self.force_method, force_method_choices())
        check_choice(f"{prefix}.normals", self.normals, ("terrain", "flat"))
        AllocatorConfig.validate(self, prefix)
        if len(self.foot_weights) != len(LEGS):
            raise ValueError(f"{prefix}.foot_weights={self.foot_weights!r} must have 4 entries (LF, RF, LH, RH)")
        for i, weight in enumerate(self.foot_weights):
            check_range(f"{prefix}.foot_weights[{i}]", weight, 0.0, 100.0, low_open=True)
        check_choice(f"{prefix}.mode", self.mode, ("torque", "hybrid"))
        check_choice(f"{prefix}.compensation", self.compensation, COMPENSATIONS)
        check_range(f"{prefix}.measured_encoder_resolution", self.measured_encoder_resolution, 0.0, 0.01)
        check_range(
            f"{prefix}.measured_acceleration_cutoff", self.measured_acceleration_cutoff, 0.0, 200.0, low_open=True
        )
        check_choice(f"{prefix}.implementation", self.implementation, IMPLEMENTATIONS)
        check_choice(f"{prefix}.support_change", self.support_change, ("eq33", "abrupt"))
        check_choice(f"{prefix}.formulation", self.formulation, FORMULATIONS)
        check_range(f"{prefix}.hqp_min_normal_force", self.hqp_min_normal_force, 0.0, 100.0)
        check_range(f"{prefix}.fallback_joint_damping", self.fallback_joint_damping, 0.0, 100.0)


def validate_tasks(tasks: list[TaskConfig], field: str = "controller.tasks") -> None:
    """Raises ValueError naming the first task with an unknown name, a repeat, or a negative gain."""
    if not tasks or tasks[0].name != "support":
        first = tasks[0].name if tasks else None
        raise ValueError(
            f"{field}[0].name={first!r}: the support constraints must be the first task on a floating base"
        )
    seen = {}
    for i, task in enumerate(tasks):
        check_choice(f"{field}[{i}].name", task.name, TASK_NAMES)
        if task.name in seen:
            raise ValueError(f"{field}[{i}].name={task.name!r} appears twice (also {field}[{seen[task.name]}].name)")
        seen[task.name] = i
        check_range(f"{field}[{i}].kp", task.kp, 0.0, 1e5)
        check_range(f"{field}[{i}].kd", task.kd, 0.0, 1e4)
        if task.weight:
            rows = _WEIGHTED_ROWS.get(task.name)
            if rows is None:
                raise ValueError(
                    f"{field}[{i}].weight: {task.name} takes no row weights; allowed for: {', '.join(_WEIGHTED_ROWS)}"
                )
            if len(task.weight) not in (1, rows):
                raise ValueError(
                    f"{field}[{i}].weight has {len(task.weight)} entries; allowed: 1 or {rows} (one per row)"
                )
            for k, weight in enumerate(task.weight):
                check_range(f"{field}[{i}].weight[{k}]", weight, 0.0, 1e6, low_open=True)
        if task.target:
            if task.name != "joint_posture":
                raise ValueError(f"{field}[{i}].target: only joint_posture takes a target; {task.name} has none")
            if len(task.target) != NUM_JOINTS:
                raise ValueError(
                    f"{field}[{i}].target has {len(task.target)} entries; allowed: {NUM_JOINTS} joint angles [rad]"
                )
            for k, angle in enumerate(task.target):
                check_range(f"{field}[{i}].target[{k}]", angle, -math.pi, math.pi)
    if "base_position" in seen and "com_position" in seen:
        raise ValueError(f"{field}: use base_position or com_position, not both")
