"""The StarlETH station: the simulated robot on its terrain, with the ports a controller talks to.

.. pydrake_system::

    name: station
    input_ports:
    - tau_desired
    output_ports:
    - state
    - contact_results
    - imu_linear_acceleration
    - imu_angular_velocity
    - foot_contact
    - query_object

`tau_desired` (12, joint order of hosc.model.naming.JOINTS) drives the joints; with `actuators: ideal` it is
applied as joint torque, clamped by Drake to the actuators' effort limits. With `actuators: sea` it goes to the
series elastic actuators (SeaActuatorBank), and the station has the further inputs `q_desired`, `v_desired`,
`joint_mode` (per joint, for position-controlled joints) and outputs `tau_measured` (the spring-deflection
torque sensors) and `gear_state`. `state` is the ground-truth
plant state [q (19); v (18)].

`hardware` other than `sim` puts the actuators behind the four CAN buses (diagrams/can_actuators.py, Sec. VIII-A)
with the same ports: with `can_virtual` (python-can's virtual bus) and `can` (the scenario's python-can interface)
the plant is driven by the simulated drive nodes, and the joints' positions and velocities in `state` and
`tau_measured` are those the host decoded from the drives' JointState frames (1.5-2 ms old, quantized by the
encoders and the frames), while the base's part of `state` stays the plant's ground truth (the state estimator,
`estimator: ekf`, sits outside the station). With `shadow` the station is the direct one, the commands mirrored
over CAN for comparison.

The IMU outputs come from Drake's Accelerometer (proper acceleration in the base frame) and Gyroscope (base
angular velocity in the base frame), mounted at the base origin.
"""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer
from pydrake.systems.sensors import Accelerometer, Gyroscope

from hosc.actuators.sea import SeaActuatorBank
from hosc.control.joint_pd import CalcStaticSupportTorques
from hosc.estimation.contact_sensor import FootContactSensor
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.naming import BASE_BODY, FEET, JOINTS, NUM_JOINTS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.push import BasePush
from hosc.model.robot_model import RobotModel
from hosc.model.starleth import AddStarleth, MakeParser
from hosc.model.terrain import ApplyFriction, Terrain
from hosc.scenario import Scenario


def _collision_geometries(plant, bodies):
    ids = []
    for body in bodies:
        ids.extend(plant.GetCollisionGeometriesForBody(body))
    return ids


def MakeStarlethStation(scenario: Scenario, *, name: str = "station"):
    """Builds the station Diagram; returns (station, plant, scene_graph, terrain)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    plant.set_name("plant")
    parser = MakeParser(plant)
    AddStarleth(plant, parser)
    terrain = Terrain(scenario.terrain)
    (scene,) = parser.AddModelsFromString(terrain.scene_sdf(), "sdf")
    plant.Finalize()
    # The default state is the scenario's initial one: the robot standing on its four feet at rest, with the
    # actuators' springs holding the torques that carry it; a context made from the defaults is ready to run.
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    plant.SetDefaultPositions(q0)

    # One friction coefficient on both surfaces of every foot contact (see ApplyFriction).
    feet = [plant.GetFrameByName(foot).body() for foot in FEET]
    terrain_bodies = [plant.get_body(index) for index in plant.GetBodyIndices(scene)]
    ApplyFriction(
        plant,
        scene_graph,
        _collision_geometries(plant, feet + terrain_bodies),
        scenario.terrain.friction,
    )

    if scenario.actuators == "ideal":
        builder.ExportInput(plant.get_actuation_input_port(), "tau_desired")
    else:
        model = RobotModel()
        model.SetState(q0, np.zeros(model.nv))
        tau_static, _ = CalcStaticSupportTorques(model)
        initial = dict(initial_joints=q0[7:], initial_torques=tau_static)
        parameters = [getattr(scenario.sea, joint.split("_")[1]) for joint in JOINTS]
        if scenario.hardware == "sim":
            # The bank reads the joints' [q; v] where they are in the plant's state [q (19); v (18)].
            sea = builder.AddNamedSystem(
                "sea",
                SeaActuatorBank(
                    parameters,
                    period=scenario.sea.period,
                    torque_sensor=scenario.sea.torque_sensor,
                    state_layout=(NUM_POSITIONS + NUM_VELOCITIES, 7, NUM_POSITIONS + 6),
                    **initial,
                ),
            )
            builder.Connect(plant.get_state_output_port(), sea.GetInputPort("joint_state"))
        else:
            from hosc.diagrams.can_actuators import CanActuators

            sea = builder.AddSystem(CanActuators(scenario, parameters, **initial))
            # [q; v] of the joints out of the plant state [q (19); v (18)].
            selection = np.zeros((2 * NUM_JOINTS, NUM_POSITIONS + NUM_VELOCITIES))
            selection[:NUM_JOINTS, 7:NUM_POSITIONS] = np.eye(NUM_JOINTS)
            selection[NUM_JOINTS:, NUM_POSITIONS + 6 :] = np.eye(NUM_JOINTS)
            joint_state = builder.AddNamedSystem("joint_state", MatrixGain(selection))
            builder.Connect(plant.get_state_output_port(), joint_state.get_input_port())
            builder.Connect(joint_state.get_output_port(), sea.GetInputPort("joint_state"))
        builder.Connect(sea.GetOutputPort("tau_spring"), plant.get_actuation_input_port())
        for port in ("tau_desired", "q_desired", "v_desired", "joint_mode"):
            builder.ExportInput(sea.GetInputPort(port), port)
        builder.ExportOutput(sea.GetOutputPort("tau_measured"), "tau_measured")
        builder.ExportOutput(sea.GetOutputPort("gear_state"), "gear_state")
    if scenario.hardware in ("can_virtual", "can"):
        # The joints' part of `state` is what came over the buses; the base's stays the plant's.
        mux = builder.AddNamedSystem(
            "state_and_can_joints", Multiplexer([NUM_POSITIONS + NUM_VELOCITIES, 2 * NUM_JOINTS])
        )
        builder.Connect(plant.get_state_output_port(), mux.get_input_port(0))
        builder.Connect(sea.GetOutputPort("joint_state_measured"), mux.get_input_port(1))
        merge = np.zeros((NUM_POSITIONS + NUM_VELOCITIES, NUM_POSITIONS + NUM_VELOCITIES + 2 * NUM_JOINTS))
        base_positions = np.arange(7)
        base_velocities = NUM_POSITIONS + np.arange(6)
        merge[base_positions, base_positions] = 1.0
        merge[base_velocities, base_velocities] = 1.0
        measured = NUM_POSITIONS + NUM_VELOCITIES
        merge[7:NUM_POSITIONS, measured : measured + NUM_JOINTS] = np.eye(NUM_JOINTS)
        merge[NUM_POSITIONS + 6 :, measured + NUM_JOINTS :] = np.eye(NUM_JOINTS)
        state = builder.AddNamedSystem("state", MatrixGain(merge))
        builder.Connect(mux.get_output_port(), state.get_input_port())
        builder.ExportOutput(state.get_output_port(), "state")
    else:
        builder.ExportOutput(plant.get_state_output_port(), "state")
    if scenario.push.active():
        push = builder.AddNamedSystem("push", BasePush(plant.GetBodyByName(BASE_BODY).index(), scenario.push))
        builder.Connect(push.get_output_port(), plant.get_applied_spatial_force_input_port())
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    contact_sensor = builder.AddNamedSystem("foot_contact_sensor", FootContactSensor(plant))
    builder.Connect(plant.get_contact_results_output_port(), contact_sensor.GetInputPort("contact_results"))
    builder.ExportOutput(contact_sensor.GetOutputPort("foot_contact"), "foot_contact")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    base = plant.GetBodyByName(BASE_BODY)
    accelerometer = builder.AddNamedSystem(
        "accelerometer",
        Accelerometer(base, RigidTransform(), plant.gravity_field().gravity_vector()),
    )
    gyroscope = builder.AddNamedSystem("gyroscope", Gyroscope(base, RigidTransform()))
    for sensor in (accelerometer, gyroscope):
        builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(), sensor.get_body_velocities_input_port())
    builder.Connect(
        plant.get_body_spatial_accelerations_output_port(),
        accelerometer.get_body_accelerations_input_port(),
    )
    builder.ExportOutput(accelerometer.get_measurement_output_port(), "imu_linear_acceleration")
    builder.ExportOutput(gyroscope.get_measurement_output_port(), "imu_angular_velocity")

    station = builder.Build()
    station.set_name(name)
    return station, plant, scene_graph, terrain
