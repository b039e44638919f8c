"""The Scenario: everything one run needs, loaded from YAML with Drake's typed loader.

A scenario is layered as in Drake's hardware_sim: the defaults below, then a named entry of a scenario
file (`models/scenarios.yaml` by default), then a `--scenario_text` YAML mapping. It round-trips through
`yaml_dump_typed`, so a worker process can rebuild any run from text.
"""

import dataclasses as dc
import math
import typing
from importlib import resources

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig

from hosc.actuators.sea import SeaParameters
from hosc.control.inverse_dynamics import PROJECTIONS
from hosc.estimation.sensors import SensorParameters
from hosc.estimation.state_estimator import EkfParameters
from hosc.forces.contact_forces import FORCE_METHODS, SOLVERS, WEIGHTINGS
from hosc.model.naming import JOINTS, LEGS


@dc.dataclass
class TerrainConfig:
    # `flat`: level ground with its surface at z = 0. `stem`: a horizontal cylinder (a tree stem)
    # along the world x axis with its top line at z = 0 (Hutter 2012, Fig. 3 and Sec. VIII-C).
    kind: str = "flat"
    # Coulomb friction coefficient mu of the terrain; the feet carry the same value, so that Drake's
    # combination 2 mu_1 mu_2 / (mu_1 + mu_2) gives exactly this coefficient.
    friction: float = 0.8
    # Radius of the tree stem [m]. The default puts feet at the nominal lateral stance (0.185 m from
    # the axis plane) on a surface inclined about 40 degrees.
    stem_radius: float = 0.27


@dc.dataclass
class InitialStateConfig:
    # Base position in the horizontal plane [m].
    base_xy: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    # Height of the base origin above the mean foot contact point [m].
    base_height: float = 0.345
    # Base roll, pitch, yaw [deg].
    base_rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Distance between front and hind feet [m], and between left and right feet [m].
    stance_length: float = 0.50
    stance_width: float = 0.37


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


def _default_tasks() -> list[TaskConfig]:
    return [
        TaskConfig(name="support", kp=0.0, kd=0.0),
        TaskConfig(name="base_position", kp=150.0, kd=25.0),
        TaskConfig(name="swing_foot", kp=400.0, kd=40.0),
        TaskConfig(name="base_orientation", kp=150.0, kd=25.0),
        TaskConfig(name="joint_posture", kp=20.0, kd=5.0),
    ]


@dc.dataclass
class ControllerConfig:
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
    # Contact force distribution in the null space of the motion (Sec. VI): `none` (tau_0 = 0), `min_force`
    # (Eq. 26), `min_tangential` (Eq. 29), `min_friction` (Eq. 30), `min_torque` (Eq. 31).
    force_method: str = "min_tangential"
    # Surface normals for the force distribution: `terrain` (the true normals of the known terrain) or
    # `flat` (world z everywhere: the flat-ground assumption of the paper's Fig. 9).
    normals: str = "terrain"
    # Solver of min_friction and min_torque: `snopt` or `ipopt`.
    solver: str = "snopt"
    # mu_safety of Eq. (31).
    mu_safety: float = 0.5
    # Geometric weights alpha_i of Eq. (28) per leg LF, RF, LH, RH.
    foot_weights: list[float] = dc.field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0])
    # How (29) uses them: `fixed` (as given) or `load` (each tick, scaled by the inverse of the normal force
    # the foot carries under the fixed weights, so (29) minimizes the sum of squared friction ratios; see
    # contact_forces.LoadWeights).
    foot_weighting: str = "fixed"
    # Keep min_tangential (29) within the joint torque limits (a QP on the ticks where it would exceed one)
    # instead of clamping its torques, which changes the contact forces it chose.
    limit_torques: bool = False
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


@dc.dataclass
class PlanConfig:
    # `stand`: hold the initial pose on four feet. `balance`: the Balance sequence (a base circle, then
    # for each leg of lift_legs a shift into the other three feet's triangle, lift, hold, put down).
    # `walk`: the static walk of Sec. VII-A with the settings of `gait`.
    kind: str = "stand"
    # Time on four feet before the sequence starts [s].
    settle_duration: float = 0.5
    # Radius [m] and duration [s] of the base circle in the horizontal plane (radius 0: no circle).
    circle_radius: float = 0.03
    circle_duration: float = 3.0
    # Duration of a base shift between stances [s].
    shift_duration: float = 1.0
    # Legs lifted one after the other, their lift height [m], the time to lift or lower [s], and the time
    # held on three legs [s].
    lift_legs: list[str] = dc.field(default_factory=lambda: ["LF", "RH"])
    # Base position [m] (x, y relative to the initial base position) held while each leg of lift_legs is
    # up; empty: the centroid of the other three feet. On the tree stem the friction a three-foot stance
    # needs depends strongly on this point (see models/starleth/README.md).
    shift_targets: list[list[float]] = dc.field(default_factory=list)
    lift_height: float = 0.06
    lift_duration: float = 0.5
    hold_duration: float = 2.0
    # The lowering foot aims this far below its old foothold [m], so that it is pressed onto the ground
    # when the plan counts it as a support foot again.
    touchdown_depth: float = 0.01


@dc.dataclass
class GaitConfig:
    # The static walk (plan.kind: walk; hosc/planning/footstep_planner.py). Time on four feet before the first step [s].
    settle_duration: float = 0.5
    # Duration of one leg's swing [s] (t_step of Sec. VII-A) and of the four-leg shift before it [s].
    swing_duration: float = 0.5
    shift_duration: float = 0.5
    # Commanded mean speed along the world x axis [m/s].
    speed: float = 0.05
    # The step vector r_s along x [m]; 0 derives it from the speed (r_s = v T_cycle / 1.6). Fixing it keeps
    # the footholds when the swing duration changes (the paper's Fig. 4 experiment).
    step_length: float = 0.0
    # Distance to walk [m].
    distance: float = 2.0
    # Swing clearance h [m], and how far below the new foothold the swing ends [m].
    step_height: float = 0.05
    touchdown_depth: float = 0.01
    # Safety margin by which the support triangles are shrunk for the base way-points [m].
    support_margin: float = 0.04
    # ... and the margin [m] by which the zero-moment point (cart-table model) stays inside them while a leg is
    # nearly unloaded, at the start and end of each shift (0 to leave it free). A shift that decelerates onto
    # its way-point moves the ZMP past it by z_CoG / g times the deceleration, towards the triangle's edge,
    # just as Eq. (33) unloads the next swing leg. Flat ground only. Measured on FlatWalk on the estimate, 10
    # perturbed trials of the robustness campaign: 8 walk without the bound, 10 with 0.02 and with 0.04; with
    # 0.04 (and 0.03) the open-loop plan over virtual CAN fell (at 25 s), with 0.02 it walks.
    zmp_margin: float = 0.02
    # Re-anchor the plan at each touchdown: shift every later reference by the mean offset of the measured
    # (estimated) feet from their planned footholds, so that the plan's geometry holds around the feet where
    # they are, also when the state estimate drifts (position is unobservable) or a foot lands off target.
    anchor_to_feet: bool = True
    # How long after a touchdown the feet are measured for the re-anchoring [s].
    anchor_delay: float = 0.05
    # Start each swing trajectory at the swing foot's measured position rather than at its planned foothold.
    # The re-anchoring shifts all feet by their mean offset, so a single foot can sit a few millimetres off its
    # reference at lift-off; pressed into the ground by its position loop, the swing leg then does not move
    # while its predicted acceleration (Eq. 19) tilts the stance forces.
    swing_from_measured: bool = True
    # Way-point of each swing: `intersection` (in the shrunk support triangles of this swing and, where they
    # intersect, the next one) or `own_triangle` (this swing's only, so the base can stay near the ridge).
    waypoint_rule: str = "intersection"
    # Weight of the base's lateral distance from the terrain's ridge line (y = 0) against the body motion in
    # the way-point QP. On the tree stem the friction a three-foot stance needs grows quickly as the CoG moves
    # off the stem's axis (models/starleth/README.md); 0 on flat ground.
    ridge_weight: float = 0.0


@dc.dataclass
class FallConfig:
    # The run ends as a fall when the base drops this far below its initial height [m] ...
    max_base_drop: float = 0.15
    # ... or when the base tilts (roll or pitch) past this angle [deg].
    max_tilt_deg: float = 45.0


@dc.dataclass
class VisualizationConfig:
    # Meshcat publish period [s] (also the frame period of an HTML recording).
    publish_period: float = 1.0 / 32.0
    # Draw contact forces as arrows.
    publish_contacts: bool = True


def _sea(link_inertia: float) -> SeaParameters:
    return SeaParameters(design_link_inertia=link_inertia)


@dc.dataclass
class SeaConfig:
    # The drive loop period [s] (1 kHz); a multiple of plant_config.time_step.
    period: float = 0.001
    # Actuator parameters per joint type. The LQG design inertia is the joint's diagonal entry of the mass
    # matrix in the nominal stance (HAA 0.0225, HFE 0.0224, KFE 0.0033 kg m^2).
    HAA: SeaParameters = dc.field(default_factory=lambda: _sea(0.0225))
    HFE: SeaParameters = dc.field(default_factory=lambda: _sea(0.0224))
    KFE: SeaParameters = dc.field(default_factory=lambda: _sea(0.0033))


@dc.dataclass
class CanFaultConfig:
    # A fault injected into the CAN path at a known simulated time (hosc/can/transport.py), for tests and
    # experiments. On the joint's JointState frames before the host reads them: `state_lost`, `state_bit_flip`
    # (caught by the CRC), `state_truncated` (a data byte short), `state_out_of_range` (an undefined status with a
    # valid CRC). On its JointCommand frames before the drive reads them: `command_lost`, `command_bit_flip`.
    # `bus_off`: the joint's bus goes bus-off for the host (sends fail, nothing arrives, re-opening fails).
    # `emergency_stop`: an EmergencyStop frame appears on the joint's bus, as from an E-stop node.
    kind: str = "state_lost"
    joint: str = "LF_HAA"
    # First affected instant [s] and length of the window [s]; 0: only the first matching frame.
    start: float = 0.0
    duration: float = 0.0
    # Chance that a frame in the window is affected, drawn from random_seed.
    probability: float = 1.0


@dc.dataclass
class CanConfig:
    # The CAN path to the joint drives (hosc/can/host_interface.py): four buses, one leg each (Sec. VIII-A).
    # python-can interface and channels (legs LF, RF, LH, RH) of `hardware: can`, e.g. socketcan with can0..can3,
    # or pcan, kvaser, ...; `can_virtual` and `shadow` always use python-can's virtual bus, on channels of their own.
    interface: str = "socketcan"
    channels: list[str] = dc.field(default_factory=lambda: ["can0", "can1", "can2", "can3"])
    bitrate: int = 1_000_000  # [bit/s], for the bus load and real interfaces
    # A python-can log (.asc or .blf) of every frame the host sends and receives; empty: no log.
    log_file: str = ""
    # Host: a joint whose JointState has been missing this many cycles in a row is `degraded`, at stale_after_missed
    # it is `stale` (4 cycles: 10 ms at 400 Hz), and a stale or faulty joint puts all joints in FREEZE (safe mode).
    degraded_after_missed: int = 2
    stale_after_missed: int = 4
    # More rejected frames than this within one second make a bus faulty (its joints `fault`).
    rejected_frames_per_second_fault: int = 40
    # After a bus-off the host re-opens the bus after this back-off [s].
    bus_off_backoff: float = 0.05
    # Drive watchdog: no valid command for this long [s] freezes the drive, for this long [s] disables it.
    watchdog_freeze: float = 0.010
    watchdog_disable: float = 0.100
    # The host repeats an EmergencyStop frame (stop or reset) over this many cycles.
    emergency_stop_repeats: int = 3
    faults: list[CanFaultConfig] = dc.field(default_factory=list)


@dc.dataclass
class Scenario:
    # Seed for every random element of the run.
    random_seed: int = 0
    # Simulated time [s].
    simulation_duration: float = 3.0
    simulator_config: SimulatorConfig = dc.field(default_factory=SimulatorConfig)
    # Point contact with the lagged discrete approximation matches the Coulomb sliding acceleration
    # on an incline to three digits (see models/starleth/README.md).
    plant_config: MultibodyPlantConfig = dc.field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=0.001,
            contact_model="point",
            discrete_contact_approximation="lagged",
            stiction_tolerance=1e-4,
        )
    )
    terrain: TerrainConfig = dc.field(default_factory=TerrainConfig)
    initial_state: InitialStateConfig = dc.field(default_factory=InitialStateConfig)
    # `ideal`: the controller's joint torques act directly on the joints. `sea`: they are the references of
    # the series elastic actuators' torque loops (hosc/actuators/sea.py).
    actuators: str = "ideal"
    sea: SeaConfig = dc.field(default_factory=SeaConfig)
    # `ground_truth`: the controller reads the simulator's state. `ekf`: it reads the state estimator's
    # estimate (hosc/estimation/state_estimator.py), which fuses the noisy IMU and joint encoders of `sensors`.
    estimator: str = "ground_truth"
    sensors: SensorParameters = dc.field(default_factory=SensorParameters)
    ekf: EkfParameters = dc.field(default_factory=EkfParameters)
    # Where the actuators' commands go: `sim` (wired straight to the simulated SEAs), `can_virtual` (over four
    # CAN buses of python-can's virtual interface to simulated drive nodes that run the SEAs), `shadow` (the
    # direct simulation, with the commands mirrored over virtual CAN to drive nodes for comparison), `can` (over
    # the python-can interface and channels of `can`). Everything but `sim` needs actuators: sea.
    hardware: str = "sim"
    can: CanConfig = dc.field(default_factory=CanConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    plan: PlanConfig = dc.field(default_factory=PlanConfig)
    gait: GaitConfig = dc.field(default_factory=GaitConfig)
    fall: FallConfig = dc.field(default_factory=FallConfig)
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)


TERRAIN_KINDS = ("flat", "stem")
HARDWARE_KINDS = ("sim", "can_virtual", "shadow", "can")
CAN_HOST_FAULTS = ("state_lost", "state_bit_flip", "state_truncated", "state_out_of_range", "bus_off", "emergency_stop")
CAN_DRIVE_FAULTS = ("command_lost", "command_bit_flip", "emergency_stop")
CAN_FAULT_KINDS = tuple(dict.fromkeys(CAN_HOST_FAULTS + CAN_DRIVE_FAULTS))
ACTUATOR_KINDS = ("ideal", "sea")
ESTIMATOR_KINDS = ("ground_truth", "ekf")
CONTROLLER_KINDS = ("joint_pd", "hybrid_osc")
TASK_NAMES = ("support", "base_position", "com_position", "swing_foot", "base_orientation", "joint_posture")
PLAN_KINDS = ("stand", "balance", "walk")
COMPENSATIONS = ("none", "measured", "estimated", "predicted")
# `selective` (Eq. 32) needs desired forces from a planner; it is used by the support-change blending.
FORCE_METHOD_CHOICES = tuple(method for method in FORCE_METHODS if method != "selective")


def default_scenario_file() -> str:
    return str(resources.files("hosc.models").joinpath("scenarios.yaml"))


def _fields_of(schema) -> dict[str, type] | None:
    """Field names and types of a dataclass or a Drake config struct, None for other types."""
    if dc.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {field.name: hints[field.name] for field in dc.fields(schema)}
    if hasattr(schema, "__fields__"):
        return {field.name: field.type for field in schema.__fields__}
    return None


def _check_keys(schema, data, path: str, source: str) -> None:
    """Raises ValueError naming the full path of the first key the schema does not know.

    Drake's loader reports unknown keys without their path ("The fields ['x'] were unknown"); this
    check runs first so that the message says where the key is and which keys are allowed.
    """
    fields = _fields_of(schema)
    if fields is None or not isinstance(data, dict):
        return
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise ValueError(
                f"unknown scenario field '{where}' in {source}; allowed fields"
                f"{' of ' + path if path else ''}: {', '.join(fields)}"
            )
        _check_keys(fields[key], value, where, source)


def _parse_mapping(text: str, source: str) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f"{source} is not valid YAML: {error}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{source} must be a YAML mapping, got {type(data).__name__}")
    return data


def scenario_names(filename: str) -> list[str]:
    with open(filename) as f:
        return list(_parse_mapping(f.read(), filename))


def load_scenario(*, filename: str | None = None, scenario_name: str, scenario_text: str = "{}") -> Scenario:
    """Loads a named scenario from a file and merges scenario_text over it, then validates it."""
    filename = filename or default_scenario_file()
    try:
        with open(filename) as f:
            entries = _parse_mapping(f.read(), filename)
    except FileNotFoundError:
        raise ValueError(f"scenario_file '{filename}' does not exist") from None
    if scenario_name not in entries:
        raise ValueError(f"scenario_name '{scenario_name}' is not in {filename}; known scenarios: {', '.join(entries)}")
    _check_keys(Scenario, entries[scenario_name], "", f"scenario '{scenario_name}'")
    _check_keys(Scenario, _parse_mapping(scenario_text, "scenario_text"), "", "scenario_text")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=filename, child_name=scenario_name, defaults=Scenario())
        scenario = yaml_load_typed(schema=Scenario, data=scenario_text, defaults=scenario, retain_map_defaults=True)
    except (RuntimeError, TypeError, ValueError) as error:
        raise ValueError(f"scenario '{scenario_name}': {error}") from None
    validate_scenario(scenario)
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    return yaml_dump_typed(scenario)


def load_scenario_text(text: str) -> Scenario:
    """Rebuilds a scenario written by dump_scenario (for worker processes)."""
    scenario = yaml_load_typed(schema=Scenario, data=text, defaults=Scenario())
    validate_scenario(scenario)
    return scenario


def _check_range(field: str, value: float, low: float, high: float, *, low_open=False) -> None:
    ok = (value > low if low_open else value >= low) and value <= high and not math.isnan(value)
    if not ok:
        low_sign = "<" if low_open else "<="
        raise ValueError(f"{field}={value!r} is out of range; allowed: {low} {low_sign} {field} <= {high}")


def _check_choice(field: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{field}={value!r} is not allowed; allowed: {', '.join(allowed)}")


def validate_scenario(scenario: Scenario) -> None:
    """Raises ValueError naming the first field whose value is outside its allowed range."""
    _check_range("simulation_duration", scenario.simulation_duration, 0.0, 1e6)
    _check_range("plant_config.time_step", scenario.plant_config.time_step, 0.0, 0.01, low_open=True)
    if scenario.plant_config.contact_model != "point":
        raise ValueError(
            f"plant_config.contact_model={scenario.plant_config.contact_model!r} is not allowed;"
            " allowed: point (StarlETH has point feet)"
        )
    terrain = scenario.terrain
    _check_choice("terrain.kind", terrain.kind, TERRAIN_KINDS)
    _check_range("terrain.friction", terrain.friction, 0.0, 5.0, low_open=True)
    _check_range("terrain.stem_radius", terrain.stem_radius, 0.2, 5.0)
    init = scenario.initial_state
    if len(init.base_xy) != 2:
        raise ValueError(f"initial_state.base_xy={init.base_xy!r} must have 2 entries")
    if len(init.base_rpy_deg) != 3:
        raise ValueError(f"initial_state.base_rpy_deg={init.base_rpy_deg!r} must have 3 entries")
    _check_range("initial_state.base_height", init.base_height, 0.15, 0.41)
    _check_range("initial_state.stance_length", init.stance_length, 0.2, 0.9)
    _check_range("initial_state.stance_width", init.stance_width, 0.2, 0.6)
    _check_choice("actuators", scenario.actuators, ACTUATOR_KINDS)
    _check_range("sea.period", scenario.sea.period, 0.0, 0.01, low_open=True)
    steps = scenario.sea.period / scenario.plant_config.time_step
    if scenario.actuators == "sea" and abs(steps - round(steps)) > 1e-9:
        raise ValueError(
            f"sea.period={scenario.sea.period!r} must be a multiple of plant_config.time_step="
            f"{scenario.plant_config.time_step!r}: the spring torque is held over whole plant steps"
        )
    for joint_type in ("HAA", "HFE", "KFE"):
        getattr(scenario.sea, joint_type).validate(f"sea.{joint_type}")
    _check_choice("estimator", scenario.estimator, ESTIMATOR_KINDS)
    scenario.sensors.validate("sensors")
    scenario.ekf.validate("ekf")
    if scenario.sensors.contact_source == "plan" and scenario.controller.kind != "hybrid_osc":
        raise ValueError(
            "sensors.contact_source='plan' needs the plan of controller.kind='hybrid_osc'; allowed here: force"
        )
    validate_can(scenario)
    controller = scenario.controller
    _check_choice("controller.kind", controller.kind, CONTROLLER_KINDS)
    _check_range("controller.period", controller.period, 0.0, 0.1, low_open=True)
    _check_range("controller.model_mass_scale", controller.model_mass_scale, 0.5, 2.0)
    _check_range("controller.joint_kp", controller.joint_kp, 0.0, 1e4)
    _check_range("controller.joint_kd", controller.joint_kd, 0.0, 1e3)
    _check_choice("controller.projection", controller.projection, PROJECTIONS)
    validate_tasks(controller.tasks)
    if len(controller.torque_weight) != 3:
        raise ValueError(f"controller.torque_weight={controller.torque_weight!r} must have 3 entries (HAA, HFE, KFE)")
    for i, weight in enumerate(controller.torque_weight):
        _check_range(f"controller.torque_weight[{i}]", weight, 0.0, 1e6, low_open=True)
    _check_range("controller.singular_value_tolerance", controller.singular_value_tolerance, 0.0, 1e-1, low_open=True)
    _check_choice("controller.force_method", controller.force_method, FORCE_METHOD_CHOICES)
    _check_choice("controller.normals", controller.normals, ("terrain", "flat"))
    _check_choice("controller.solver", controller.solver, SOLVERS)
    _check_range("controller.mu_safety", controller.mu_safety, 0.0, 5.0, low_open=True)
    if len(controller.foot_weights) != len(LEGS):
        raise ValueError(f"controller.foot_weights={controller.foot_weights!r} must have 4 entries (LF, RF, LH, RH)")
    for i, weight in enumerate(controller.foot_weights):
        _check_range(f"controller.foot_weights[{i}]", weight, 0.0, 100.0, low_open=True)
    _check_choice("controller.foot_weighting", controller.foot_weighting, WEIGHTINGS)
    _check_choice("controller.mode", controller.mode, ("torque", "hybrid"))
    _check_choice("controller.compensation", controller.compensation, COMPENSATIONS)
    _check_range("controller.measured_encoder_resolution", controller.measured_encoder_resolution, 0.0, 0.01)
    _check_range(
        "controller.measured_acceleration_cutoff", controller.measured_acceleration_cutoff, 0.0, 200.0, low_open=True
    )
    if controller.mode == "hybrid" and scenario.actuators != "sea":
        raise ValueError(
            "controller.mode='hybrid' position-controls the swing legs through the actuators' LQG "
            "loops; it needs actuators: sea"
        )
    _check_choice("controller.support_change", controller.support_change, ("eq33", "abrupt"))
    _check_range("controller.fallback_joint_damping", controller.fallback_joint_damping, 0.0, 100.0)
    plan = scenario.plan
    _check_choice("plan.kind", plan.kind, PLAN_KINDS)
    if plan.kind != "stand" and controller.kind != "hybrid_osc":
        raise ValueError(f"plan.kind={plan.kind!r} needs controller.kind='hybrid_osc'")
    for field in ("settle_duration", "circle_duration", "shift_duration", "lift_duration", "hold_duration"):
        _check_range(f"plan.{field}", getattr(plan, field), 0.0, 1000.0, low_open=field != "settle_duration")
    _check_range("plan.circle_radius", plan.circle_radius, 0.0, 0.1)
    _check_range("plan.lift_height", plan.lift_height, 0.0, 0.2)
    _check_range("plan.touchdown_depth", plan.touchdown_depth, 0.0, 0.05)
    for i, leg in enumerate(plan.lift_legs):
        _check_choice(f"plan.lift_legs[{i}]", leg, LEGS)
    if plan.shift_targets and len(plan.shift_targets) != len(plan.lift_legs):
        raise ValueError(
            f"plan.shift_targets has {len(plan.shift_targets)} entries; it must be empty or have one (x, y) "
            f"per leg of plan.lift_legs ({len(plan.lift_legs)})"
        )
    for i, target in enumerate(plan.shift_targets):
        if len(target) != 2:
            raise ValueError(f"plan.shift_targets[{i}]={target!r} must be (x, y)")
        for k, value in enumerate(target):
            _check_range(f"plan.shift_targets[{i}][{k}]", value, -0.25, 0.25)
    gait = scenario.gait
    _check_range("gait.swing_duration", gait.swing_duration, 0.0, 5.0, low_open=True)
    _check_range("gait.shift_duration", gait.shift_duration, 0.0, 5.0, low_open=True)
    _check_range("gait.settle_duration", gait.settle_duration, 0.0, 100.0)
    _check_range("gait.speed", gait.speed, 0.0, 0.5)
    _check_range("gait.distance", gait.distance, 0.0, 100.0)
    _check_range("gait.step_length", gait.step_length, 0.0, 0.3)
    _check_range("gait.step_height", gait.step_height, 0.0, 0.2)
    _check_range("gait.touchdown_depth", gait.touchdown_depth, 0.0, 0.05)
    _check_range("gait.support_margin", gait.support_margin, 0.0, 0.15)
    _check_range("gait.zmp_margin", gait.zmp_margin, 0.0, 0.15)
    _check_range("gait.anchor_delay", gait.anchor_delay, 0.0, gait.shift_duration)
    _check_range("gait.ridge_weight", gait.ridge_weight, 0.0, 1e4)
    _check_choice("gait.waypoint_rule", gait.waypoint_rule, ("intersection", "own_triangle"))
    _check_range("fall.max_base_drop", scenario.fall.max_base_drop, 0.0, 1.0, low_open=True)
    _check_range("fall.max_tilt_deg", scenario.fall.max_tilt_deg, 0.0, 180.0, low_open=True)
    _check_range(
        "visualization.publish_period",
        scenario.visualization.publish_period,
        0.0,
        1.0,
        low_open=True,
    )


def validate_can(scenario: Scenario) -> None:
    """Raises ValueError naming the first field of `hardware` and `can` outside its allowed range."""
    _check_choice("hardware", scenario.hardware, HARDWARE_KINDS)
    if scenario.hardware != "sim" and scenario.actuators != "sea":
        raise ValueError(
            f"hardware={scenario.hardware!r} runs the series elastic actuators in drive nodes behind the CAN "
            f"buses; it needs actuators: sea (actuators={scenario.actuators!r})"
        )
    can = scenario.can
    if len(can.channels) != len(LEGS):
        raise ValueError(f"can.channels={can.channels!r} must have 4 entries (one bus per leg: LF, RF, LH, RH)")
    if len(set(can.channels)) != len(can.channels):
        raise ValueError(f"can.channels={can.channels!r} must name 4 different channels")
    if not can.interface:
        raise ValueError("can.interface='' is not allowed; allowed: a python-can interface (socketcan, virtual, ...)")
    _check_range("can.bitrate", can.bitrate, 10_000, 1_000_000)
    _check_range("can.degraded_after_missed", can.degraded_after_missed, 1, 100)
    _check_range("can.stale_after_missed", can.stale_after_missed, can.degraded_after_missed, 100)
    _check_range("can.rejected_frames_per_second_fault", can.rejected_frames_per_second_fault, 1, 10_000)
    _check_range("can.bus_off_backoff", can.bus_off_backoff, 0.0, 10.0, low_open=True)
    _check_range("can.watchdog_freeze", can.watchdog_freeze, scenario.sea.period, 1.0)
    _check_range("can.watchdog_disable", can.watchdog_disable, can.watchdog_freeze, 10.0)
    _check_range("can.emergency_stop_repeats", can.emergency_stop_repeats, 1, 100)
    if can.log_file and not can.log_file.endswith((".asc", ".blf")):
        raise ValueError(f"can.log_file={can.log_file!r} must end in .asc or .blf (python-can's log formats)")
    for i, fault in enumerate(can.faults):
        field = f"can.faults[{i}]"
        _check_choice(f"{field}.kind", fault.kind, CAN_FAULT_KINDS)
        if fault.joint not in JOINTS:
            raise ValueError(f"{field}.joint={fault.joint!r} is not a joint; allowed: {', '.join(JOINTS)}")
        _check_range(f"{field}.start", fault.start, 0.0, 1e6)
        _check_range(f"{field}.duration", fault.duration, 0.0, 1e6)
        _check_range(f"{field}.probability", fault.probability, 0.0, 1.0)


def validate_tasks(tasks: list[TaskConfig], field: str = "controller.tasks") -> None:
    """Raises ValueError naming the first task with an unknown name, a repeat, or a negative gain."""
    if not tasks or tasks[0].name != "support":
        first = tasks[0].name if tasks else None
        raise ValueError(
            f"{field}[0].name={first!r}: the support constraints must be the first task on a floating base"
        )
    seen = set()
    for i, task in enumerate(tasks):
        _check_choice(f"{field}[{i}].name", task.name, TASK_NAMES)
        if task.name in seen:
            raise ValueError(f"{field}[{i}].name={task.name!r} appears twice")
        seen.add(task.name)
        _check_range(f"{field}[{i}].kp", task.kp, 0.0, 1e5)
        _check_range(f"{field}[{i}].kd", task.kd, 0.0, 1e4)
    if "base_position" in seen and "com_position" in seen:
        raise ValueError(f"{field}: use base_position or com_position, not both")
