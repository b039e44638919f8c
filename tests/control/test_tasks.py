"""Task objects: the hierarchy built from a scenario, errors for bad hierarchies, and a task of the user's own (the
example of docs/tasks.md) in a closed loop."""

import pathlib
import re

import numpy as np
import pytest
from conftest import recorded_ticks
from pydrake.systems.analysis import Simulator

import hosc
from hosc.control.hybrid_osc import ControllerTick
from hosc.control.tasks import (
    BaseOrientationTask,
    BasePositionTask,
    JointPostureTask,
    SupportTask,
    SwingFootTask,
    Task,
    TaskTerms,
)
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain

DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs" / "tasks.md"


def _docs_example() -> str:
    (block,) = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)
    return block


def test_the_scenario_hierarchy_is_the_papers_tasks_in_order():
    tasks = hosc.MakeScenarioTasks(hosc.load_scenario(scenario_name="FlatWalk"))
    assert [type(task) for task in tasks] == [
        SupportTask,
        BasePositionTask,
        SwingFootTask,
        BaseOrientationTask,
        JointPostureTask,
    ]
    assert [task.name for task in tasks] == [
        "support",
        "base_position",
        "swing_foot",
        "base_orientation",
        "joint_posture",
    ]


class _Constant(Task):
    def Evaluate(self, state):
        return TaskTerms(np.eye(1, 18, 5), np.zeros(1), np.zeros(1))


@pytest.mark.parametrize(
    "tasks, message",
    [
        ([], "tasks[0]=None: the support constraints (SupportTask) must be the first task"),
        ([_Constant("x")], "tasks[0]=_Constant(name='x', kp=0.0, kd=0.0): the support constraints (SupportTask) must"),
        ([SupportTask(), _Constant("x"), _Constant("x")], "tasks[2].name='x' appears twice"),
        ([SupportTask(), "base"], "tasks[1]='base' is not a hosc.control.tasks.Task"),
        ([SupportTask(), SupportTask()], "tasks[1]: the support constraints can only be the first task"),
    ],
)
def test_a_bad_hierarchy_is_named(tasks, message):
    scenario = hosc.load_scenario(scenario_name="Balance")
    with pytest.raises(ValueError) as error:
        ControllerTick(
            model=RobotModel(),
            config=scenario.controller,
            q_joint_nominal=np.zeros(12),
            terrain=Terrain(scenario.terrain),
            tasks=tasks,
        )
    assert str(error.value).startswith(message)


@pytest.mark.parametrize(
    "arguments, message",
    [
        (dict(name=""), "task name='' must be a nonempty string"),
        (dict(name="t", kp=-1.0), "task t: kp=-1.0 is out of range; allowed: >= 0"),
        (dict(name="t", kd=float("nan")), "task t: kd=nan is out of range; allowed: >= 0"),
        (dict(name="t", weight=[1.0, 0.0]), "task t: weight=[1.0, 0.0] must be positive numbers"),
    ],
)
def test_a_bad_task_parameter_is_named(arguments, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        _Constant(**arguments)


def test_tasks_are_only_for_the_operational_space_controller():
    scenario = hosc.load_scenario(scenario_name="Stand")
    with pytest.raises(ValueError, match="tasks are for controller.kind=hybrid_osc; this scenario has 'joint_pd'"):
        hosc.MakeSimulation(scenario, tasks=[SupportTask()])


@pytest.mark.slow
@pytest.mark.parametrize("implementation", ["compiled", "reference"])
def test_a_task_of_the_users_own_enters_the_hierarchy_and_is_tracked(implementation):
    namespace = {}
    exec(compile(_docs_example(), str(DOCS), "exec"), namespace)
    scenario, simulation = namespace["scenario"], namespace["simulation"]
    scenario.controller.implementation = implementation
    simulation = hosc.MakeSimulation(scenario, tasks=namespace["tasks"])
    height = namespace["tasks"][1].height
    simulator = Simulator(simulation.diagram)
    context = simulator.get_mutable_context()
    simulation.SetInitialState(context)
    planned = simulation.plan.base_reference_at(0.0)[2]
    # The plan's base height differs from the task's by far more than the tolerance below, so the task moves it.
    assert abs(planned - height) > 0.01
    simulator.AdvanceTo(scenario.simulation_duration)
    controller = simulation.controller
    diagnostics = controller.GetOutputPort("diagnostics").Eval(controller.GetMyContextFromRoot(context))
    d = dict(zip(controller.Diagnostics._fields, diagnostics, strict=True))
    assert d["status"] == 0.0 and d["base_height_rank"] == 1
    z = simulation.plant.GetPositions(simulation.plant.GetMyContextFromRoot(context))[6]
    # Ideal actuators and an exact model: the task's PD law has no steady-state error, so after ten of its time
    # constants (2 / kd = 0.08 s) the base is at the task's height up to the ground contact's compliance,
    # well under a millimetre for StarlETH's weight; 1 mm is 7 % of the 1.5 cm the task asks for.
    assert abs(z - height) < 1e-3, z
    assert abs(d["base_height_error"] - abs(height - z)) < 1e-3


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{controller: {tasks: [{name: support, weight: [2.0]}]}}",
            "controller.tasks[0].weight: support takes no row weights; allowed for: base_position, com_position, "
            "base_orientation, joint_posture",
        ),
        (
            "{controller: {tasks: [{name: support}, {name: base_position, weight: [1.0, 2.0]}]}}",
            "controller.tasks[1].weight has 2 entries; allowed: 1 or 3 (one per row)",
        ),
        (
            "{controller: {tasks: [{name: support}, {name: base_orientation, weight: [0.0]}]}}",
            "controller.tasks[1].weight[0]=0.0 is out of range",
        ),
        (
            "{controller: {tasks: [{name: support}, {name: base_position, target: [0.0]}]}}",
            "controller.tasks[1].target: only joint_posture takes a target; base_position has none",
        ),
        (
            "{controller: {tasks: [{name: support}, {name: joint_posture, target: [0.0, 0.1]}]}}",
            "controller.tasks[1].target has 2 entries; allowed: 12 joint angles [rad]",
        ),
    ],
)
def test_bad_task_parameters_are_named_with_what_is_allowed(text, message):
    with pytest.raises(ValueError) as error:
        hosc.load_scenario(scenario_name="Balance", scenario_text=text)
    assert message in str(error.value)


def test_a_task_weight_and_a_posture_target_from_yaml_reach_the_hierarchy():
    target = [0.1, 0.6, -1.2] * 2 + [-0.1, -0.6, 1.2] * 2
    scenario = hosc.load_scenario(
        scenario_name="Balance",
        scenario_text="{controller: {tasks: [{name: support}, {name: base_position, kp: 150, kd: 25, weight: [2.0]},"
        f" {{name: joint_posture, kp: 20, kd: 5, target: {target}}}]}}}}",
    )
    support, base, posture = hosc.MakeScenarioTasks(scenario)
    np.testing.assert_array_equal(base.weight, [2.0])
    np.testing.assert_array_equal(posture.q_joint_nominal, target)
    assert posture.weight is None and support.weight is None


def test_a_uniform_task_weight_changes_no_torque_where_the_task_is_met():
    # Scaling all of a task's rows by sqrt(w) changes neither its pseudo-inverse solution nor its null space: the
    # weighted base orientation task (evaluated in Python, its rows handed to the compiled tick) gives the torques
    # of the unweighted one (evaluated in compiled code), on recorded FlatWalk stances and swings.
    import dataclasses as dc

    from hosc.control.tasks import MakeTasks
    from hosc.model.initial_state import MakeInitialPositions

    recorded, memories = recorded_ticks("FlatWalk")
    scenario = hosc.load_scenario(scenario_name="FlatWalk")
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    model = RobotModel()
    plain = MakeTasks(scenario.controller.tasks, q0[7:])
    weighted = [
        BaseOrientationTask(kp=task.kp, kd=task.kd, weight=[4.0]) if isinstance(task, BaseOrientationTask) else task
        for task in plain
    ]
    ticks = [
        ControllerTick(model=model, config=scenario.controller, q_joint_nominal=q0[7:], terrain=terrain, tasks=tasks)
        for tasks in (plain, weighted)
    ]
    assert ticks[1]._given_tasks and not ticks[0]._given_tasks
    from hosc.control.hybrid_osc import TickMemory

    for k in range(0, len(recorded), 8):
        inputs = recorded[k]
        memory = TickMemory.from_vector(memories[k])
        (expected, _), (outputs, _) = (tick.Step(dc.replace(inputs), memory) for tick in ticks)
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=1e-9, err_msg=f"state {k}")
