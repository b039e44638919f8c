"""The closed-loop simulation: station, controller, run monitor, loggers and (optionally) Meshcat."""

import dataclasses as dc
import math
import time
from collections.abc import Callable

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, LogVectorOutput, VectorLogSink

from hosc.actuators.sea import MODE_TORQUE, SeaActuatorBank
from hosc.control.hybrid_osc import HybridOperationalSpaceController
from hosc.control.joint_pd import JointPdController
from hosc.control.tasks import MakeTasks, Task
from hosc.diagrams.station import MakeStarlethStation
from hosc.diagrams.visualization import FollowTheBase, MeshcatVelocitySliders
from hosc.estimation.sensors import SensorModel
from hosc.estimation.state_estimator import GroundTruthEstimator, StateEstimator
from hosc.metrics.estimator_metrics import EstimatorFigures
from hosc.metrics.run_monitor import RunMonitor
from hosc.metrics.trot_metrics import TrotFigures
from hosc.metrics.walk_metrics import SwingAccelerationFigures, WalkFigures
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.naming import NUM_JOINTS, NUM_VELOCITIES
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.planning.balance_plan import REFERENCE_PARTS, BalancePlan
from hosc.planning.base_motion import GRAVITY
from hosc.planning.footstep_planner import FootstepPlanner
from hosc.planning.gait import CommandLimits
from hosc.planning.trot import TrotPlanner
from hosc.scenario import Scenario

LOG_PERIOD = 0.01  # s, sampling of the logs behind the plots
# Simulation.WarmUp's run [s]: the controller (400 Hz), the actuators (1 kHz) and the estimator update several times.
WARM_UP_DURATION = 0.01
# The sensors are sampled and the estimator updated this long before each controller tick, as the robot's loop
# runs the estimator first [s].
ESTIMATOR_LEAD = 0.0005


@dc.dataclass
class Simulation:
    """The built diagram and the handles a runner needs."""

    diagram: Diagram
    station: Diagram
    plant: object
    controller: JointPdController | HybridOperationalSpaceController
    plan: BalancePlan | None
    monitor: RunMonitor
    state_log: VectorLogSink
    tau_log: VectorLogSink
    diagnostics_log: VectorLogSink  # the controller's diagnostics at every tick (see its Diagnostics view)
    q0: np.ndarray
    random_seed: int
    sea: SeaActuatorBank | None = None
    estimator: StateEstimator | GroundTruthEstimator | None = None
    sensors: SensorModel | None = None
    estimate_log: VectorLogSink | None = None  # the estimator's state_estimated at LOG_PERIOD (ekf only)
    # The planner's base_references and swing_foot_references as the controller read them (replanned or
    # re-anchored), at LOG_PERIOD, at the state log's times.
    base_reference_log: VectorLogSink | None = None
    foot_reference_log: VectorLogSink | None = None
    hardware: str = "sim"  # the scenario's hardware: sim, or one of the CAN paths
    simulator_config: SimulatorConfig = dc.field(default_factory=SimulatorConfig)  # the scenario's
    simulation_duration: float = 0.0  # the scenario's [s]

    def Run(
        self,
        duration: float | None = None,
        *,
        realtime_rate: float | None = None,
        progress: Callable[[float, float], None] | None = None,
        before_start: Callable[[], None] | None = None,
        warm_up: bool = True,
        stop_after_plan: bool = False,
        log_window: float | None = None,
    ) -> "RunResult":
        """Simulates a run from its initial state (SetInitialState) with the scenario's simulator_config, to
        `duration` (default: the scenario's simulation_duration) or to a fall, at which the run monitor ends it.
        It never raises for what happens in the run: a failure is the result's `error`, and the metrics are those
        of the run up to it.

        Args:
            realtime_rate: the simulator's target realtime rate (None: as fast as it goes).
            progress: called as progress(simulated time, wall time since the start) at every step of the simulator.
            before_start: called after the warm-up, just before the clock starts (a recording starts there).
            warm_up: load the compiled code first (WarmUp; hardware: sim only), so the realtime factor measures the
                simulation.
            stop_after_plan: end a walk half a second after its plan ends, if that comes first.
            log_window: for a run longer than this [s], keep only about this much of the logs (the last piece of
                the run, between log_window and twice that) and the metrics' figures of the rest, so that the run's
                memory does not grow with its length; None: every log over the whole run.
        """
        duration = self.simulation_duration if duration is None else duration
        if stop_after_plan and self.plan is not None and self.plan.is_walk:
            duration = min(duration, self.plan.duration() + 0.5)
        simulator = Simulator(self.diagram)
        ApplySimulatorConfig(self.simulator_config, simulator)
        if realtime_rate is not None:
            simulator.set_target_realtime_rate(realtime_rate)
        self.SetInitialState(simulator.get_mutable_context())
        error = None
        if warm_up and self.hardware == "sim":
            try:
                self.WarmUp()
            except Exception as failure:  # noqa: BLE001  (reported as the run's failure)
                error = f"{type(failure).__name__}: {failure}"
        if before_start is not None:
            before_start()
        start = time.perf_counter()
        if progress is not None:

            def monitor(root_context):
                progress(root_context.get_time(), time.perf_counter() - start)
                return EventStatus.Succeeded()

            simulator.set_monitor(monitor)
        figures = RunFigures(self)
        if error is None:
            try:
                simulator.Initialize()
                context = simulator.get_context()
                # In pieces of log_window: after each, its figures are taken and its logs dropped.
                piece = duration if log_window is None else log_window
                while True:
                    target = duration if context.get_time() + 2 * piece > duration else context.get_time() + piece
                    simulator.AdvanceTo(target)
                    if target >= duration or context.get_time() < target:  # the end, or the run monitor's
                        break
                    figures.add(context)
                    figures.drop_logs(context)
            except Exception as failure:  # noqa: BLE001  (whatever failed, the run's results are still there)
                error = f"{type(failure).__name__}: {failure}"
        wall_time = time.perf_counter() - start
        context = simulator.get_context()
        metrics = self.Metrics(context, figures)
        metrics["wall_time_s"] = wall_time
        metrics["realtime_factor"] = context.get_time() / wall_time if wall_time > 0 else math.inf
        if error is not None:
            metrics["error"] = error
        return RunResult(simulator=simulator, context=context, metrics=metrics, error=error)

    def WarmUp(self) -> None:
        """Simulates a throwaway context of this diagram for WARM_UP_DURATION, so that the compiled parts (the
        controller's tick, the actuators' and the estimator's steps) are loaded from numba's cache, or on the
        first run after an install compiled, before a timed run starts. No other context changes. Only for
        hardware: sim: over CAN the throwaway run would send frames (to real drives, or into the bus log)."""
        if self.hardware != "sim":
            raise ValueError(f"WarmUp is for hardware: sim; this simulation has hardware: {self.hardware}")
        context = self.diagram.CreateDefaultContext()
        self.SetInitialState(context)
        Simulator(self.diagram, context).AdvanceTo(WARM_UP_DURATION)

    def SetInitialState(self, root_context, generator: RandomGenerator | None = None) -> None:
        """The run's initial state: the diagram's defaults (the robot standing at rest at q0, its springs loaded
        with the torques that carry it, the estimator starting there) with the random streams (sensor noise)
        drawn by Drake's SetRandomContext from `generator`, by default RandomGenerator(scenario.random_seed).

        This is diagram.SetRandomContext(root_context, generator): a tool that seeds contexts itself (Drake's
        MonteCarloSimulation) gets the same runs. Everything a run changes lives in the Context, so a context set
        up here and simulated gives the same run whichever diagram of the scenario it belongs to and whatever
        ran on that diagram before.
        """
        generator = RandomGenerator(self.random_seed) if generator is None else generator
        self.diagram.SetRandomContext(root_context, generator)

    def Metrics(self, root_context, figures: "RunFigures | None" = None) -> dict:
        """The run's metrics (docs/reference.md) from its context: the run monitor's figures, the walk's and the
        estimator's against ground truth, the controller's counts and its tick's cost. figures: those of the run's
        earlier pieces, whose logs were dropped (Run's log_window)."""
        metrics = self.monitor.Metrics(self.monitor.GetMyContextFromRoot(root_context))
        metrics["sim_time_s"] = root_context.get_time()
        if isinstance(self.controller, HybridOperationalSpaceController):
            metrics.update(self.controller.RunStatistics(self.controller.GetMyContextFromRoot(root_context)))
        figures = RunFigures(self) if figures is None else figures
        figures.add(root_context)
        ticks = np.concatenate(figures.ticks)
        metrics["controller_tick_median_us"] = float(np.median(ticks)) if len(ticks) else None
        metrics["controller_tick_p99_us"] = float(np.percentile(ticks, 99)) if len(ticks) else None
        if figures.tick_inputs:
            inputs = np.concatenate(figures.tick_inputs)
            metrics["controller_tick_inputs_median_us"] = float(np.median(inputs)) if len(inputs) else None
        if figures.walk is not None:
            metrics.update(figures.walk.result())
            if figures.swing_accelerations is not None:
                metrics.update(figures.swing_accelerations.result())
            metrics["distance_planned_m"] = self.plan.distance_planned()
            metrics.update(self.plan.ReplanStatistics(self.plan.GetMyContextFromRoot(root_context)))
        if figures.trot is not None:
            metrics.update(figures.trot.result())
            metrics.update(self.plan.TrotStatistics(self.plan.GetMyContextFromRoot(root_context)))
        if figures.estimator is not None:
            metrics.update(figures.estimator.result())
        if isinstance(self.estimator, StateEstimator):
            metrics.update(self.estimator.RunStatistics(self.estimator.GetMyContextFromRoot(root_context)))
        return metrics


class RunFigures:
    """What Simulation.Metrics reads from the logs, gathered piece by piece: a run taken in pieces (Run's
    log_window) adds each piece's logs, then drops them but for the samples the next piece's figures start from."""

    def __init__(self, simulation: Simulation):
        self._simulation = simulation
        fields = simulation.controller.Diagnostics._fields
        self._tick, self._inputs = (
            fields.index("tick_us"),
            fields.index("tick_inputs_us") if "tick_inputs_us" in fields else None,
        )
        self.ticks, self.tick_inputs = [], []
        self._diagnostics_until = -np.inf
        plan = simulation.plan
        self.walk = self.swing_accelerations = self.estimator = self.trot = None
        if isinstance(plan, TrotPlanner):
            self.trot = TrotFigures(plan.trot_config, GRAVITY * RobotModel().total_mass())
        if plan is not None and plan.is_walk:
            self.walk = WalkFigures(plan)
            if "qdd_0" in fields:
                self._qdd_rows = [fields.index(f"qdd_{i}") for i in range(NUM_VELOCITIES)]
                self.swing_accelerations = SwingAccelerationFigures(plan, simulation.controller.period)
        if simulation.estimate_log is not None:
            self.estimator = EstimatorFigures()

    def add(self, root_context) -> None:
        """The figures of the logs as the context has them (the samples already added skipped)."""
        simulation = self._simulation
        diagnostics = simulation.diagnostics_log.FindLog(root_context)
        times, data = diagnostics.sample_times(), diagnostics.data()
        new = times > self._diagnostics_until
        self.ticks.append(data[self._tick, new])
        if self._inputs is not None:
            self.tick_inputs.append(data[self._inputs, new])
        if len(times):
            self._diagnostics_until = float(times[-1])
        state = simulation.state_log.FindLog(root_context)
        state_times, states = state.sample_times(), state.data()
        if self.walk is not None:
            base = simulation.base_reference_log.FindLog(root_context).data()
            feet = simulation.foot_reference_log.FindLog(root_context).data()
            self.walk.add(state_times, states, base, feet)
            if self.swing_accelerations is not None:
                self.swing_accelerations.add(state_times, states, times, data[self._qdd_rows])
        if self.trot is not None:
            tau = simulation.tau_log.FindLog(root_context)
            self.trot.add(
                state_times,
                states,
                simulation.base_reference_log.FindLog(root_context).data(),
                tau.sample_times(),
                tau.data(),
            )
        if self.estimator is not None:
            self.estimator.add(state_times, states, simulation.estimate_log.FindLog(root_context).data())

    def drop_logs(self, root_context) -> None:
        """Empties every log but for its samples from the state log's last one on, where the next piece starts."""
        simulation = self._simulation
        since = simulation.state_log.FindLog(root_context).sample_times()[-1]
        sinks = (
            simulation.state_log,
            simulation.tau_log,
            simulation.diagnostics_log,
            simulation.estimate_log,
            simulation.base_reference_log,
            simulation.foot_reference_log,
        )
        for sink in (sink for sink in sinks if sink is not None):
            log = sink.FindMutableLog(root_context)
            times, data = log.sample_times().copy(), log.data().copy()
            log.Clear()
            for k in np.flatnonzero(times >= since):
                log.AddData(times[k], data[:, k])


@dc.dataclass
class RunResult:
    """What Simulation.Run gives back: the simulator (its context holds the run's state, logs and figures), its
    context, the run's metrics and what failed, if anything."""

    simulator: Simulator
    context: object
    metrics: dict
    error: str | None = None


def MakeScenarioTasks(scenario: Scenario) -> list[Task]:
    """The task hierarchy of the scenario's controller.tasks as Task objects (highest priority first), to change
    or extend and pass to MakeSimulation(scenario, tasks=...)."""
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    return MakeTasks(scenario.controller.tasks, q_joint_nominal=q0[7:])


def MakeSimulation(
    scenario: Scenario, *, meshcat: Meshcat | None = None, tasks: list[Task] | None = None, teleop: bool = False
) -> Simulation:
    """Wires the station to the scenario's controller; adds Meshcat visualization if given one.

    A walk's planner takes its velocity command from the diagram's `velocity_command` input port (forward and
    lateral speed [m/s], yaw rate [rad/s]; unconnected: the scenario's gait), or with teleop from sliders in the
    Meshcat page (MeshcatVelocitySliders).

    Args:
        tasks: the hybrid operational space controller's hierarchy as Task objects (hosc.control.tasks), e.g.
            MakeScenarioTasks(scenario) with a task of your own inserted; None for the scenario's.
        teleop: drive a walk from Meshcat sliders (needs meshcat).
    """
    if teleop and (meshcat is None or scenario.plan.kind != "walk"):
        raise ValueError(f"teleop needs meshcat and plan.kind=walk; this scenario has plan.kind={scenario.plan.kind!r}")
    if tasks is not None and scenario.controller.kind != "hybrid_osc":
        raise ValueError(f"tasks are for controller.kind=hybrid_osc; this scenario has {scenario.controller.kind!r}")
    builder = DiagramBuilder()
    station, plant, _, terrain = MakeStarlethStation(scenario)
    builder.AddSystem(station)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)

    model = RobotModel(mass_scale=scenario.controller.model_mass_scale)
    controller, plan, plan_output = _AddControllerAndPlan(builder, scenario, model, q0, terrain, tasks)
    estimator, sensors, estimate_log = _AddEstimator(builder, scenario, station, plan_output, q0, terrain)
    _ConnectTheLoop(builder, scenario, station, controller, plan, estimator, sensors, meshcat if teleop else None)
    monitor, logs = _AddMonitorAndLogs(builder, scenario, station, plant, controller, plan_output, q0)
    if meshcat is not None:
        _AddVisualization(builder, scenario, station, meshcat, q0)
    diagram = builder.Build()
    diagram.set_name("hosc_simulation")
    return Simulation(
        diagram=diagram,
        station=station,
        plant=plant,
        controller=controller,
        plan=plan,
        monitor=monitor,
        state_log=logs["state_log"],
        tau_log=logs["tau_log"],
        diagnostics_log=logs["diagnostics_log"],
        q0=q0,
        random_seed=scenario.random_seed,
        sea=station.GetSubsystemByName("sea") if scenario.actuators == "sea" else None,
        estimator=estimator,
        sensors=sensors,
        estimate_log=estimate_log,
        base_reference_log=logs["base_reference_log"],
        foot_reference_log=logs["foot_reference_log"],
        hardware=scenario.hardware,
        simulator_config=scenario.simulator_config,
        simulation_duration=scenario.simulation_duration,
    )


def _AddControllerAndPlan(builder, scenario: Scenario, model: RobotModel, q0, terrain, tasks):
    """The scenario's controller and, for the operational space controller, its plan with the plan's parts wired
    to it: (controller, plan or None, the plan's output ports by name or None)."""
    plan, plan_output = None, None
    if scenario.controller.kind == "joint_pd":
        controller = builder.AddNamedSystem(
            "controller",
            JointPdController(
                model=model,
                q_desired=q0[7:],
                kp=scenario.controller.joint_kp,
                kd=scenario.controller.joint_kd,
                period=scenario.controller.period,
            ),
        )
    else:
        controller = builder.AddNamedSystem(
            "controller",
            HybridOperationalSpaceController(
                model=model, config=scenario.controller, q_joint_nominal=q0[7:], terrain=terrain, tasks=tasks
            ),
        )
        # The plan starts from the true initial pose (the controller's model may be mismatched).
        reference_model = RobotModel()
        reference_model.SetState(q0, np.zeros(reference_model.nv))
        feet = reference_model.CalcFootPositions()
        if scenario.plan.kind == "walk" and scenario.gait.kind == "trot":
            plan = TrotPlanner(config=scenario.gait, base_position=q0[4:7], foot_positions=feet, terrain=terrain)
        elif scenario.plan.kind == "walk":
            plan = FootstepPlanner(
                config=scenario.gait,
                base_position=q0[4:7],
                foot_positions=feet,
                terrain=terrain,
                foot_weighting=scenario.controller.foot_weighting,
                robot_weight=GRAVITY * model.total_mass(),
                torque_limits=model.effort_limit,
            )
        else:
            plan = BalancePlan(
                config=scenario.plan,
                base_position=q0[4:7],
                foot_positions=feet,
                foot_normals=terrain.normals_at(feet),
            )
        builder.AddNamedSystem("plan", plan)
        # The plan's four parts through one C++ Demultiplexer of its `references`: one Python output callback per
        # time for every reader (the controller's four inputs, the monitor, the sensors, the logs) instead of one
        # per part and reader (about 1800 a simulated second of FlatWalk, 5 % of its wall time).
        parts = builder.AddNamedSystem("plan_parts", Demultiplexer([size for _, size in REFERENCE_PARTS]))
        builder.Connect(plan.GetOutputPort("references"), parts.get_input_port())
        plan_output = {name: parts.get_output_port(i) for i, (name, _) in enumerate(REFERENCE_PARTS)}
        for name in ("support_state", "base_references", "swing_foot_references", "load_transition"):
            builder.Connect(plan_output[name], controller.GetInputPort(name))
    return controller, plan, plan_output


def _AddEstimator(builder, scenario: Scenario, station, plan_output, q0, terrain):
    """The state estimator (the OC-EKF on the sensor models, or the ground truth): (estimator, sensors or None,
    the estimate's log or None)."""
    sensors, estimate_log = None, None
    if scenario.estimator == "ekf":
        period = scenario.controller.period
        offset = (period - ESTIMATOR_LEAD) % period
        sensors = builder.AddNamedSystem("sensors", SensorModel(scenario.sensors, period=period, offset=offset))
        for name in ("state", "imu_linear_acceleration", "imu_angular_velocity"):
            builder.Connect(station.GetOutputPort(name), sensors.GetInputPort(name))
        builder.Connect(station.GetOutputPort("foot_contact"), sensors.GetInputPort("foot_contact"))
        if plan_output is not None:
            builder.Connect(plan_output["support_state"], sensors.GetInputPort("planned_support"))
        else:
            always = builder.AddNamedSystem("planned_support_source", ConstantVectorSource(np.ones(4)))
            builder.Connect(always.get_output_port(), sensors.GetInputPort("planned_support"))
        # The robot starts at a known pose, standing on its four feet.
        estimator = builder.AddNamedSystem(
            "state_estimator", StateEstimator(scenario.ekf, period=period, offset=offset, initial_q=q0, terrain=terrain)
        )
        for source, target in (
            ("imu_specific_force", "imu_specific_force"),
            ("imu_angular_rate", "imu_angular_rate"),
            ("q_joint_measured", "q_joint_measured"),
            ("v_joint_measured", "v_joint_measured"),
            ("foot_contact_measured", "foot_contact"),
        ):
            builder.Connect(sensors.GetOutputPort(source), estimator.GetInputPort(target))
        estimate_log = LogVectorOutput(estimator.GetOutputPort("state_estimated"), builder, LOG_PERIOD)
        estimate_log.set_name("estimate_log")
    else:
        estimator = builder.AddNamedSystem("state_estimator", GroundTruthEstimator())
        builder.Connect(station.GetOutputPort("state"), estimator.GetInputPort("state"))
    return estimator, sensors, estimate_log


def _ConnectTheLoop(builder, scenario: Scenario, station, controller, plan, estimator, sensors, sliders_meshcat):
    """The controller's and the plan's inputs from the estimator, the sensors and the station, the velocity
    command (Meshcat sliders where sliders_meshcat is given), and the actuators' inputs from the controller."""
    builder.Connect(estimator.GetOutputPort("state_estimated"), controller.GetInputPort("state"))
    if plan is not None:
        # On the estimate the controller reads the foot switches as the sensors sampled them (ahead of its tick,
        # with the estimator's inputs), never the simulator's contact state: docs/signals.md.
        contact = station if sensors is None else sensors
        builder.Connect(
            contact.GetOutputPort("foot_contact" if sensors is None else "foot_switches"),
            controller.GetInputPort("foot_contact"),
        )
    if plan is not None and plan.HasInputPort("state"):
        builder.Connect(estimator.GetOutputPort("state_estimated"), plan.GetInputPort("state"))
    if plan is not None and plan.HasInputPort("velocity_command"):
        if sliders_meshcat is not None:
            gait = scenario.gait
            sliders = builder.AddNamedSystem(
                "velocity_sliders",
                MeshcatVelocitySliders(
                    sliders_meshcat,
                    initial=np.array([gait.speed, gait.lateral_speed, gait.yaw_rate]),
                    limits=CommandLimits(gait),
                ),
            )
            builder.Connect(sliders.get_output_port(), plan.GetInputPort("velocity_command"))
        else:
            builder.ExportInput(plan.GetInputPort("velocity_command"), "velocity_command")
    builder.Connect(controller.GetOutputPort("tau_desired"), station.GetInputPort("tau_desired"))
    if scenario.actuators == "sea" and plan is not None:
        # The controller sets each joint's mode (position-controlled swing legs in hybrid mode) and references,
        # and reads the actuators' torque sensors.
        for name in ("joint_mode", "q_desired", "v_desired"):
            builder.Connect(controller.GetOutputPort(name), station.GetInputPort(name))
        builder.Connect(station.GetOutputPort("tau_measured"), controller.GetInputPort("tau_measured"))
    elif scenario.actuators == "sea":
        # The baseline controller: every joint torque controlled.
        for name, value in (("joint_mode", float(MODE_TORQUE)), ("q_desired", 0.0), ("v_desired", 0.0)):
            source = builder.AddNamedSystem(f"{name}_source", ConstantVectorSource(np.full(NUM_JOINTS, value)))
            builder.Connect(source.get_output_port(), station.GetInputPort(name))
    elif plan is not None:
        # Ideal actuators have no torque sensors; the controller's torque-mode tick does not read them.
        zeros = builder.AddNamedSystem("tau_measured_source", ConstantVectorSource(np.zeros(NUM_JOINTS)))
        builder.Connect(zeros.get_output_port(), controller.GetInputPort("tau_measured"))


def _AddMonitorAndLogs(builder, scenario: Scenario, station, plant, controller, plan_output, q0):
    """The run monitor and the logs: (monitor, the logs by Simulation's field names)."""
    monitor = builder.AddNamedSystem(
        "run_monitor",
        RunMonitor(
            plant=plant,
            fall=scenario.fall,
            initial_base_height=q0[6],
            with_base_references=plan_output is not None,
            with_support_state=plan_output is not None,
        ),
    )
    if plan_output is not None:
        builder.Connect(plan_output["base_references"], monitor.GetInputPort("base_references"))
        builder.Connect(plan_output["support_state"], monitor.GetInputPort("support_state"))
    builder.Connect(station.GetOutputPort("state"), monitor.GetInputPort("state"))
    builder.Connect(station.GetOutputPort("contact_results"), monitor.GetInputPort("contact_results"))
    state_log = LogVectorOutput(station.GetOutputPort("state"), builder, LOG_PERIOD)
    state_log.set_name("state_log")
    # Torques are logged at every controller tick, so that their continuity can be checked tick by tick.
    tau_log = LogVectorOutput(controller.GetOutputPort("tau_desired"), builder, scenario.controller.period)
    tau_log.set_name("tau_log")
    diagnostics_log = LogVectorOutput(controller.GetOutputPort("diagnostics"), builder, scenario.controller.period)
    diagnostics_log.set_name("diagnostics_log")
    base_reference_log = foot_reference_log = None
    if plan_output is not None:
        base_reference_log = LogVectorOutput(plan_output["base_references"], builder, LOG_PERIOD)
        base_reference_log.set_name("base_reference_log")
        foot_reference_log = LogVectorOutput(plan_output["swing_foot_references"], builder, LOG_PERIOD)
        foot_reference_log.set_name("foot_reference_log")
    logs = dict(
        state_log=state_log,
        tau_log=tau_log,
        diagnostics_log=diagnostics_log,
        base_reference_log=base_reference_log,
        foot_reference_log=foot_reference_log,
    )
    return monitor, logs


def _AddVisualization(builder, scenario: Scenario, station, meshcat: Meshcat, q0) -> None:
    """Meshcat's view of the run: the robot, the camera following the base, the contact forces."""
    MeshcatVisualizer.AddToBuilder(
        builder,
        station.GetOutputPort("query_object"),
        meshcat,
        MeshcatVisualizerParams(role=Role.kIllustration, publish_period=scenario.visualization.publish_period),
    )
    if scenario.visualization.follow_base:
        follower = builder.AddNamedSystem(
            "follow_the_base",
            FollowTheBase(meshcat, base_xy_start=q0[4:6], publish_period=scenario.visualization.publish_period),
        )
        builder.Connect(station.GetOutputPort("state"), follower.GetInputPort("state"))
    if scenario.visualization.publish_contacts:
        ContactVisualizer.AddToBuilder(
            builder,
            station.GetOutputPort("contact_results"),
            station.GetOutputPort("query_object"),
            meshcat,
            ContactVisualizerParams(publish_period=scenario.visualization.publish_period, newtons_per_meter=400.0),
        )
