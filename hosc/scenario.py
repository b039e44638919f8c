"""The Scenario: everything one run needs, loaded from YAML with Drake's typed loader.

A scenario is layered as in Drake's hardware_sim: the defaults below, then a named entry of a scenario
file (`models/scenarios.yaml` by default), then a `--scenario_text` YAML mapping. It round-trips through
`yaml_dump_typed`, so a worker process can rebuild any run from text.

Each subsystem owns its configuration and checks it (`validate`); this module composes them and checks the
rules that involve more than one.
"""

import dataclasses as dc
import math
import re
import typing
from importlib import resources

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from hosc.actuators.sea import SeaConfig
from hosc.can.config import CanConfig
from hosc.control.config import ControllerConfig
from hosc.diagrams.visualization import VisualizationConfig
from hosc.estimation.sensors import SensorParameters
from hosc.estimation.state_estimator import EkfParameters
from hosc.metrics.run_monitor import FallConfig
from hosc.model.initial_state import InitialStateConfig
from hosc.model.push import PushConfig
from hosc.model.terrain import TerrainConfig
from hosc.planning.balance_plan import PlanConfig
from hosc.planning.gait import GaitConfig
from hosc.validation import check_choice, check_range


@dc.dataclass
class Scenario:
    # Seed for every random element of the run (Drake's RandomGenerator: 0 to 2^32 - 1).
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
    # A push on the base during the run (a disturbance; none by default).
    push: PushConfig = dc.field(default_factory=PushConfig)
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)


HARDWARE_KINDS = ("sim", "can_virtual", "shadow", "can")
ACTUATOR_KINDS = ("ideal", "sea")
ESTIMATOR_KINDS = ("ground_truth", "ekf")
# The strings MultibodyPlantConfig documents for these fields.
DISCRETE_CONTACT_APPROXIMATIONS = ("tamsi", "sap", "similar", "lagged")
CONTACT_SURFACE_REPRESENTATIONS = ("triangle", "polygon")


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


def scenario_field_paths(schema=None, prefix: str = "") -> list[str]:
    """Every field of a scenario as written in YAML (`controller.tasks[].kp`), in declaration order.

    Fields of the same config type side by side (sea.HAA, sea.HFE, sea.KFE) are written once, as
    `sea.{HAA,HFE,KFE}.spring_stiffness`.
    """
    schema = Scenario if schema is None else schema
    fields = _fields_of(schema)
    paths = []
    done = set()
    for name, kind in fields.items():
        if name in done:
            continue
        siblings = [other for other, other_kind in fields.items() if other_kind is kind and _fields_of(kind)]
        if len(siblings) > 1:
            done.update(siblings)
            name = "{" + ",".join(siblings) + "}"
        where = f"{prefix}.{name}" if prefix else name
        item = typing.get_args(kind)[0] if typing.get_origin(kind) is list else None
        if _fields_of(kind) is not None:
            paths += scenario_field_paths(kind, where)
        elif item is not None and _fields_of(item) is not None:
            paths += scenario_field_paths(item, f"{where}[]")
        else:
            paths.append(where)
    return paths


_EXPECTED = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


_YAML12_EXPONENT_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+")


def _type_problem(kind, value) -> str | None:
    """What is wrong with the type of a YAML value for a field of type `kind` (None: nothing we check)."""
    if kind in _EXPECTED:
        if kind is float:
            # PyYAML reads YAML 1.1, where 1e-9 (no dot) is a string; Drake's loader (YAML 1.2) reads it as the
            # number it is.
            ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) or (
                isinstance(value, str) and _YAML12_EXPONENT_FLOAT.fullmatch(value) is not None
            )
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, kind)
        return None if ok else _EXPECTED[kind]
    if typing.get_origin(kind) is list:
        return None if isinstance(value, list) else "a list"
    if _fields_of(kind) is not None:
        return None if isinstance(value, dict) else "a mapping of its fields"
    return None


def _check_keys(schema, data, path: str, source: str) -> None:
    """Raises ValueError naming the full path of the first key the schema does not know, or of the first value
    of the wrong type.

    Drake's loader reports unknown keys without their path ("The fields ['x'] were unknown") and wrong types
    without the field ("could not convert string to float"); this check runs first so that the message says
    where the key is and what is allowed there.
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
        kind = fields[key]
        expected = _type_problem(kind, value)
        if expected is not None:
            raise ValueError(f"{where}: expected {expected}, got {value!r} (in {source})")
        if typing.get_origin(kind) is list:
            item = typing.get_args(kind)[0]
            for i, entry in enumerate(value):
                expected = _type_problem(item, entry)
                if expected is not None:
                    raise ValueError(f"{where}[{i}]: expected {expected}, got {entry!r} (in {source})")
                _check_keys(item, entry, f"{where}[{i}]", source)
        else:
            _check_keys(kind, value, where, source)


def _parse_mapping(text: str, source: str) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f"{source} is not valid YAML: {' '.join(str(error).split())}") from None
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
    if scenario_text is None or not scenario_text.strip():
        scenario_text = "{}"  # an empty override changes nothing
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


def _validate_drake_configs(scenario: Scenario) -> None:
    """The fields of Drake's structs and the seed, checked before Drake meets them: Drake refuses them only when the
    simulation is built or started, with messages that do not name the scenario's field (or, for some, by
    aborting)."""
    check_range("random_seed", scenario.random_seed, 0, 2**32 - 1)
    simulator = scenario.simulator_config
    check_choice("simulator_config.integration_scheme", simulator.integration_scheme, tuple(GetIntegrationSchemes()))
    positive = {"low_open": True, "high_open": True}
    check_range("simulator_config.max_step_size", simulator.max_step_size, 0.0, math.inf, **positive)
    # Relative: an accuracy of 1 allows errors as large as the state.
    check_range("simulator_config.accuracy", simulator.accuracy, 0.0, 1.0, low_open=True)
    check_range("simulator_config.target_realtime_rate", simulator.target_realtime_rate, 0.0, math.inf, high_open=True)
    if simulator.start_time != 0.0:
        raise ValueError(
            f"simulator_config.start_time={simulator.start_time!r} is not allowed; allowed: 0 (a run, its plan and "
            "its logs start at t = 0)"
        )
    plant = scenario.plant_config
    check_range("plant_config.time_step", plant.time_step, 0.0, 0.01, low_open=True)
    check_range("plant_config.penetration_allowance", plant.penetration_allowance, 0.0, math.inf, **positive)
    check_range("plant_config.stiction_tolerance", plant.stiction_tolerance, 0.0, math.inf, **positive)
    check_range("plant_config.sap_near_rigid_threshold", plant.sap_near_rigid_threshold, 0.0, math.inf, high_open=True)
    if plant.contact_model != "point":
        raise ValueError(
            f"plant_config.contact_model={plant.contact_model!r} is not allowed;"
            " allowed: point (StarlETH has point feet)"
        )
    check_choice(
        "plant_config.discrete_contact_approximation",
        plant.discrete_contact_approximation,
        DISCRETE_CONTACT_APPROXIMATIONS,
    )
    check_choice(
        "plant_config.contact_surface_representation",
        plant.contact_surface_representation,
        CONTACT_SURFACE_REPRESENTATIONS,
    )


def validate_scenario(scenario: Scenario) -> None:
    """Raises ValueError naming the first field whose value is outside its allowed range."""
    check_range("simulation_duration", scenario.simulation_duration, 0.0, 1e6)
    _validate_drake_configs(scenario)
    scenario.terrain.validate("terrain")
    scenario.initial_state.validate("initial_state")
    check_choice("actuators", scenario.actuators, ACTUATOR_KINDS)
    scenario.sea.validate("sea")
    if scenario.sea.torque_sensor != "deflection" and scenario.hardware != "sim":
        raise ValueError(
            f"sea.torque_sensor={scenario.sea.torque_sensor!r} is an experiment's ideal sensor, for hardware: sim; "
            f"this scenario has hardware: {scenario.hardware}"
        )
    steps = scenario.sea.period / scenario.plant_config.time_step
    if scenario.actuators == "sea" and abs(steps - round(steps)) > 1e-9:
        raise ValueError(
            f"sea.period={scenario.sea.period!r} must be a multiple of plant_config.time_step="
            f"{scenario.plant_config.time_step!r}: the spring torque is held over whole plant steps"
        )
    check_choice("estimator", scenario.estimator, ESTIMATOR_KINDS)
    scenario.sensors.validate("sensors")
    scenario.ekf.validate("ekf")
    if scenario.sensors.contact_source == "plan" and scenario.controller.kind != "hybrid_osc":
        raise ValueError(
            "sensors.contact_source='plan' needs the plan of controller.kind='hybrid_osc'; allowed here: force"
        )
    check_choice("hardware", scenario.hardware, HARDWARE_KINDS)
    if scenario.hardware != "sim" and scenario.actuators != "sea":
        raise ValueError(
            f"hardware={scenario.hardware!r} runs the series elastic actuators in drive nodes behind the CAN "
            f"buses; it needs actuators: sea (actuators={scenario.actuators!r})"
        )
    scenario.can.validate("can", drive_period=scenario.sea.period)
    controller = scenario.controller
    controller.validate("controller")
    if controller.mode == "hybrid" and scenario.actuators != "sea":
        raise ValueError(
            "controller.mode='hybrid' position-controls the swing legs through the actuators' LQG "
            "loops; it needs actuators: sea"
        )
    scenario.plan.validate("plan")
    if scenario.plan.kind != "stand" and controller.kind != "hybrid_osc":
        raise ValueError(f"plan.kind={scenario.plan.kind!r} needs controller.kind='hybrid_osc'")
    scenario.gait.validate("gait")
    if scenario.gait.base_motion == "continuous" and scenario.terrain.kind != "flat":
        raise ValueError(
            f"gait.base_motion='continuous' is for flat ground (its ZMP model); terrain.kind="
            f"{scenario.terrain.kind!r} needs gait.base_motion='stop_and_go'"
        )
    scenario.fall.validate("fall")
    scenario.push.validate("push")
    scenario.visualization.validate("visualization")
