"""Loading, overriding, round-tripping and validating scenarios."""

import pytest

from hosc.scenario import (
    default_scenario_file,
    dump_scenario,
    load_scenario,
    load_scenario_text,
    scenario_names,
)


def test_shipped_scenarios_include_the_interface_names():
    assert {"Stand", "StemStand"} <= set(scenario_names(default_scenario_file()))


@pytest.mark.parametrize("name", scenario_names(default_scenario_file()))
def test_every_shipped_scenario_round_trips_through_yaml(name):
    # Drake's config structs have no ==, so compare the YAML text of the scenario and of its copy.
    text = dump_scenario(load_scenario(scenario_name=name))
    assert dump_scenario(load_scenario_text(text)) == text
    assert "terrain:" in text and "plant_config:" in text


def test_scenario_text_overrides_the_named_entry():
    scenario = load_scenario(
        scenario_name="StemStand",
        scenario_text="{simulation_duration: 1.5, terrain: {friction: 0.5}}",
    )
    assert scenario.simulation_duration == 1.5
    assert scenario.terrain.friction == 0.5
    assert scenario.terrain.kind == "stem"  # kept from the named entry


def test_unknown_scenario_name_lists_the_known_ones():
    with pytest.raises(
        ValueError,
        match=r"scenario_name 'Nope' is not in .*scenarios\.yaml; "
        r"known scenarios: Stand, StemStand",
    ):
        load_scenario(scenario_name="Nope")


def test_negative_duration_is_rejected_naming_the_field():
    with pytest.raises(
        ValueError,
        match=r"^simulation_duration=-1\.0 is out of range; allowed: "
        r"0\.0 <= simulation_duration <= 1000000\.0$",
    ):
        load_scenario(scenario_name="Stand", scenario_text="{simulation_duration: -1}")


def test_unknown_nested_key_is_named_with_its_path():
    with pytest.raises(
        ValueError,
        match=r"unknown scenario field 'terrain\.fricton' in "
        r"scenario_text; allowed fields of terrain: kind, "
        r"friction, stem_radius",
    ):
        load_scenario(scenario_name="Stand", scenario_text="{terrain: {fricton: 0.5}}")


def test_unknown_key_in_a_drake_config_struct_is_named():
    with pytest.raises(ValueError, match=r"unknown scenario field 'plant_config\.timestep'"):
        load_scenario(scenario_name="Stand", scenario_text="{plant_config: {timestep: 0.001}}")


def test_bad_choice_lists_the_allowed_values():
    with pytest.raises(ValueError, match=r"terrain\.kind='ice' is not allowed; allowed: flat, stem"):
        load_scenario(scenario_name="Stand", scenario_text="{terrain: {kind: ice}}")
    with pytest.raises(ValueError, match=r"controller\.foot_weighting='area' is not allowed; allowed: fixed, load"):
        load_scenario(scenario_name="StemWalk", scenario_text="{controller: {foot_weighting: area}}")


def test_missing_scenario_file_is_named():
    with pytest.raises(ValueError, match=r"scenario_file '/no/such/file\.yaml' does not exist"):
        load_scenario(filename="/no/such/file.yaml", scenario_name="Stand")


@pytest.mark.parametrize(
    "text, message",
    [
        ("{simulation_duration: abc}", "simulation_duration: expected a number, got 'abc' (in scenario_text)"),
        ("{gait: {speed: fast}}", "gait.speed: expected a number, got 'fast' (in scenario_text)"),
        ("{random_seed: 1.5}", "random_seed: expected an integer, got 1.5 (in scenario_text)"),
        (
            "{controller: {limit_torques: 3}}",
            "controller.limit_torques: expected true or false, got 3 (in scenario_text)",
        ),
        ("{terrain: {kind: [flat]}}", "terrain.kind: expected a string, got ['flat'] (in scenario_text)"),
        ("{terrain: 5}", "terrain: expected a mapping of its fields, got 5 (in scenario_text)"),
        (
            "{controller: {tasks: [{name: support, kp: x}]}}",
            "controller.tasks[0].kp: expected a number, got 'x' (in scenario_text)",
        ),
        ("{initial_state: {base_xy: 0.1}}", "initial_state.base_xy: expected a list, got 0.1 (in scenario_text)"),
    ],
)
def test_a_value_of_the_wrong_type_is_named_with_its_field_path(text, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="Stand", scenario_text=text)
    assert str(error.value) == message


def test_an_empty_scenario_text_changes_nothing():
    assert dump_scenario(load_scenario(scenario_name="Stand", scenario_text="")) == dump_scenario(
        load_scenario(scenario_name="Stand")
    )


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{sea: {torque_sensor: strain_gauge}}",
            "sea.torque_sensor='strain_gauge' is not allowed; allowed: deflection, spring_and_damper, applied",
        ),
        (
            "{sea: {torque_sensor: applied}, hardware: can_virtual}",
            "sea.torque_sensor='applied' is an experiment's ideal sensor, for hardware: sim; this scenario has "
            "hardware: can_virtual",
        ),
    ],
)
def test_the_drives_torque_sensor_is_one_of_the_kinds_and_ideal_ones_only_in_simulation(text, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text=text)
    assert str(error.value) == message


def test_a_number_in_exponent_notation_without_a_dot_is_a_number():
    # YAML 1.1 (PyYAML) reads 1e-9 as a string; the scenario is YAML 1.2, as Drake's loader reads it.
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text="{sea: {KFE: {joint_encoder_resolution: 1e-9}}}")
    assert scenario.sea.KFE.joint_encoder_resolution == 1e-9
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text="{sea: {KFE: {joint_encoder_resolution: 1e-}}}")
    assert str(error.value) == "sea.KFE.joint_encoder_resolution: expected a number, got '1e-' (in scenario_text)"


def test_a_walk_faster_than_its_durations_allow_is_rejected_with_the_largest_speed():
    # 4 x (0.5 + 0.5) s per cycle, 1.6 steps of at most 0.15 m: 0.06 m/s.
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {speed: 0.1}}")
    assert str(error.value) == (
        "gait.speed=0.1 is out of range for gait.swing_duration=0.5 and gait.shift_duration=0.5; allowed: "
        "0 <= gait.speed <= 0.060 m/s (a cycle of 4 s advances 1.6 step lengths, and steps longer than 0.15 m "
        "saturate the joints); shorter swings and shifts allow more, e.g. 0.1 m/s with gait.swing_duration: 0.3, "
        "gait.shift_duration: 0.3 and gait.base_motion: continuous"
    )
    # Shorter durations allow more; a fixed step length is not derived from the speed.
    assert load_scenario(
        scenario_name="FlatWalk",
        scenario_text="{gait: {speed: 0.075, swing_duration: 0.4, shift_duration: 0.4, base_motion: continuous}}",
    )
    assert load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {speed: 0.1, step_length: 0.125}}")


def test_a_stop_and_go_shift_too_short_to_walk_is_rejected_with_the_alternative():
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {swing_duration: 0.4, shift_duration: 0.4}}")
    assert str(error.value) == (
        "gait.shift_duration=0.4 is out of range for gait.base_motion='stop_and_go'; allowed: "
        "gait.shift_duration >= 0.5 s, or gait.base_motion: continuous on flat ground (shorter stop-and-go shifts "
        "accelerate the base across the support's diagonal hard enough that the feet slip: every such walk tried "
        "fell)"
    )
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="StemWalk", scenario_text="{gait: {base_motion: continuous}}")
    assert str(error.value) == (
        "gait.base_motion='continuous' is for flat ground (its ZMP model); terrain.kind='stem' needs "
        "gait.base_motion='stop_and_go'"
    )
    # The bound itself is allowed, despite its rounding: 1.6 x 0.15 m per 4 x (0.2 + 0.4) s is 0.1 m/s.
    assert load_scenario(
        scenario_name="FlatWalk",
        scenario_text="{gait: {speed: 0.1, swing_duration: 0.2, shift_duration: 0.4, base_motion: continuous}}",
    )


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{simulator_config: {start_time: 5.0}}",
            "simulator_config.start_time=5.0 is not allowed; allowed: 0 (a run, its plan and its logs start at t = 0)",
        ),
        (
            "{simulator_config: {max_step_size: -1.0}}",
            "simulator_config.max_step_size=-1.0 is out of range; allowed: 0.0 < simulator_config.max_step_size < inf",
        ),
        (
            "{plant_config: {penetration_allowance: 0.0}}",
            "plant_config.penetration_allowance=0.0 is out of range; allowed: 0.0 < plant_config.penetration_allowance "
            "< inf",
        ),
        (
            "{plant_config: {stiction_tolerance: 0.0}}",
            "plant_config.stiction_tolerance=0.0 is out of range; allowed: 0.0 < plant_config.stiction_tolerance < inf",
        ),
        (
            "{plant_config: {sap_near_rigid_threshold: -1.0}}",
            "plant_config.sap_near_rigid_threshold=-1.0 is out of range; allowed: 0.0 <= "
            "plant_config.sap_near_rigid_threshold < inf",
        ),
        (
            "{plant_config: {discrete_contact_approximation: LF}}",
            "plant_config.discrete_contact_approximation='LF' is not allowed; allowed: tamsi, sap, similar, lagged",
        ),
        (
            "{plant_config: {contact_surface_representation: LF}}",
            "plant_config.contact_surface_representation='LF' is not allowed; allowed: triangle, polygon",
        ),
        (
            "{random_seed: 4294967296}",
            "random_seed=4294967296 is out of range; allowed: 0 <= random_seed <= 4294967295",
        ),
        ("{random_seed: -1}", "random_seed=-1 is out of range; allowed: 0 <= random_seed <= 4294967295"),
    ],
)
def test_drakes_configs_and_the_seed_are_checked_before_drake_meets_them(text, message):
    # Each was taken, and then refused by Drake when the simulation was built or started (an unknown integration
    # scheme, a seed beyond 32 bits: a traceback), with Drake's message or by aborting.
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="Stand", scenario_text=text)
    assert str(error.value) == message


def test_the_integration_scheme_is_one_of_drakes():
    from pydrake.systems.analysis import GetIntegrationSchemes

    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="Stand", scenario_text="{simulator_config: {integration_scheme: LF}}")
    assert str(error.value) == (
        f"simulator_config.integration_scheme='LF' is not allowed; allowed: {', '.join(GetIntegrationSchemes())}"
    )


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{can: {degraded_after_missed: 5}}",
            "can.stale_after_missed=4 is out of range; allowed: 5 <= can.stale_after_missed <= 100 (from "
            "can.degraded_after_missed)",
        ),
        (
            "{sea: {period: 0.002}, can: {watchdog_freeze: 0.001}}",
            "can.watchdog_freeze=0.001 is out of range; allowed: 0.002 <= can.watchdog_freeze <= 1.0 (from sea.period)",
        ),
        (
            "{gait: {shift_duration: 0.03125}}",
            "gait.anchor_delay=0.05 is out of range; allowed: 0.0 <= gait.anchor_delay <= 0.03125 (from "
            "gait.shift_duration)",
        ),
    ],
)
def test_a_range_that_other_fields_set_names_them(text, message):
    # Changing the other field takes this one out of its range: the message must name the field that was changed.
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text=text)
    assert str(error.value) == message


def test_a_task_named_twice_is_named_at_both_places():
    text = (
        "{controller: {tasks: [{name: support}, {name: joint_posture}, {name: base_position}, {name: joint_posture}]}}"
    )
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="Balance", scenario_text=text)
    assert str(error.value) == "controller.tasks[3].name='joint_posture' appears twice (also controller.tasks[1].name)"
