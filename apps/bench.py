"""Times the controller's stages on the shipped StarlETH model, in 4- and 3-foot support and in a walk.

Prints a table and, with --json, writes {stage: {median_us, p99_us, max_us, n}} (and, for the optimizing force
methods, solves_not_ok: the solves that ended in an iteration limit or an infeasible program). Every stage runs on
the same sampled states (standing and on three feet, with small random velocities), stage after stage in one
process; `tick_walk`, `tick_walk_snopt` and `tick_walk_hqp` run on states of a FlatWalk (swings, hybrid-mode legs
and Eq. 33's support changes). The table gives each stage's median relative to the joint PD baseline and to the
Drake dynamics bundle (`dynamics`: M, b, g and the support Jacobians) measured in the same run.
"""

import argparse
import dataclasses as dc
import json
import logging
import os
import sys
import time

import numpy as np

from hosc import LimitBlasThreads
from hosc.control.hybrid_osc import HybridOperationalSpaceController
from hosc.control.inverse_dynamics import PROJECTIONS, SolveInverseDynamics
from hosc.control.joint_pd import JointPdController
from hosc.control.task_prioritization import PrioritizeTasks, TaskTerms
from hosc.control.tasks import Task
from hosc.diagrams.simulation import MakeScenarioTasks
from hosc.forces.contact_forces import AllocationResult, AllocatorConfig, ContactForceAllocator, MotionForces
from hosc.model.initial_state import MakeInitialPositions, StancePositions
from hosc.model.naming import FEET
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.planning.balance_plan import BalancePlan
from hosc.planning.references import load_transition
from hosc.scenario import load_scenario


def _states(scenario, terrain, model, samples, rng):
    """(q, v, support, base_ref, foot_ref) samples: standing, and on three feet with LF held up."""
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    model.SetState(q0, np.zeros(model.nv))
    feet = model.CalcFootPositions()
    plan = BalancePlan(
        config=scenario.plan, base_position=q0[4:7], foot_positions=feet, foot_normals=terrain.normals_at(feet)
    )
    hold_lifted = next(segment for segment in plan.segments if segment.kind == "hold_lifted")
    t_three = 0.5 * (hold_lifted.t0 + hold_lifted.t1)
    # On three feet the base stands where the plan holds it with LF lifted (its CoG over the support triangle),
    # the legs reaching the plan's footholds and the lifted foot: a stance the forces can carry.
    q_three = StancePositions(
        plan.base_reference_at(t_three)[:3], plan.foot_references_at(t_three).reshape(4, 9)[:, :3]
    )
    out = []
    for k in range(samples):
        three = k % 2 == 1
        t = t_three if three else 0.0
        q = (q_three if three else q0).copy()
        q[7:] += rng.normal(scale=0.02, size=12)
        v = rng.normal(scale=0.05, size=model.nv)
        support = np.ones(4)
        if three:
            support[hold_lifted.leg] = 0.0
        out.append((q, v, support, plan.base_reference_at(t), plan.foot_references_at(t), load_transition()))
    return out


def _stats(samples_ns):
    us = np.asarray(samples_ns) / 1e3
    return {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "n": int(len(us)),
    }


def _allocation_inputs(x: dict) -> dict:
    """The arguments of ContactForceAllocator.Allocate() for one sampled state."""
    keys = ("M", "h", "J_s", "qdd", "normals")
    return {**{key: x[key] for key in keys}, "tau_m": x["solution"].tau_m, "N_P": x["solution"].N_P}


class _BaseHeightTask(Task):
    """docs/tasks.md's example: the base origin at `height` [m] (one row), evaluated in Python."""

    def __init__(self, height: float, *, kp: float = 150.0, kd: float = 25.0):
        super().__init__("base_height", kp=kp, kd=kd)
        self.height = height
        self.J = np.zeros((1, 18))
        self.J[0, 5] = 1.0

    def Evaluate(self, state):
        error = np.array([self.height - state.q[6]])
        return TaskTerms(self.J, np.zeros(1), self.Pd(error, -state.v[5:6], np.zeros(1)), abs(error[0]))


def run(samples: int, seed: int = 0) -> dict:
    scenario = load_scenario(scenario_name="Balance")
    terrain = Terrain(scenario.terrain)
    rng = np.random.default_rng(seed)
    model = RobotModel()
    states = _states(scenario, terrain, model, samples, rng)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)

    def controller(**overrides):
        config = load_scenario(scenario_name="Balance", scenario_text=json.dumps({"controller": overrides})).controller
        return HybridOperationalSpaceController(
            model=RobotModel(), config=config, q_joint_nominal=q0[7:], terrain=terrain
        )

    default_controller = controller()
    bare_controller = controller(force_method="none", support_change="abrupt")
    snopt_controller = controller(force_method="min_friction", solver="snopt")
    joint_pd = JointPdController(model=RobotModel(), q_desired=q0[7:], kp=150.0, kd=1.5, period=0.0025)
    allocators = {
        method: ContactForceAllocator(AllocatorConfig(force_method=method), torque_limit=model.effort_limit)
        for method in ("none", "min_force", "min_tangential", "min_friction", "min_torque")
    }
    allocators["min_friction_snopt"] = allocators["min_friction"]
    allocators["min_torque_clarabel"] = ContactForceAllocator(
        AllocatorConfig(force_method="min_torque", solver="clarabel"), torque_limit=model.effort_limit
    )
    allocators["min_friction_ipopt"] = ContactForceAllocator(
        AllocatorConfig(force_method="min_friction", solver="ipopt"), torque_limit=model.effort_limit
    )

    # Inputs of every stage, per sampled state, computed once.
    inputs = []
    for q, v, support, base_ref, foot_ref, transition in states:
        feet = [FEET[i] for i in range(4) if support[i] > 0.5]
        model.SetState(q, v)
        M, h = model.CalcMassMatrix(), model.CalcCoriolisTerm() + model.CalcGravityTerm()
        J_s = model.CalcSupportJacobian(feet)
        default_controller.tick._model.SetState(q, v)
        tasks = default_controller.tick.BuildTasks(support, base_ref, foot_ref)
        qdd = PrioritizeTasks(tasks, model.nv).qdd
        solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
        normals = terrain.normals_at(model.CalcFootPositions(feet))
        inputs.append(
            dict(
                q=q,
                v=v,
                feet=feet,
                M=M,
                h=h,
                J_s=J_s,
                tasks=tasks,
                qdd=qdd,
                solution=solution,
                normals=normals,
                args=(q, v, support, base_ref, foot_ref, transition),
            )
        )

    def dynamics(x):
        model.SetState(x["q"], x["v"])
        return (
            model.CalcMassMatrix(),
            model.CalcCoriolisTerm() + model.CalcGravityTerm(),
            model.CalcSupportJacobian(x["feet"]),
            model.CalcSupportJdotV(x["feet"]),
        )

    def forces(allocator):
        return lambda x: allocator.Allocate(**_allocation_inputs(x))

    stages = {"dynamics": dynamics, "task_prioritization": lambda x: PrioritizeTasks(x["tasks"], model.nv)}
    for projection in PROJECTIONS:
        stages[f"inverse_dynamics_{projection}"] = lambda x, p=projection: SolveInverseDynamics(
            M=x["M"], h=x["h"], J_s=x["J_s"], qdd=x["qdd"], projection=p
        )
    stages["forces_motion_terms"] = lambda x: MotionForces(
        M=x["M"], h=x["h"], J_s=x["J_s"], qdd=x["qdd"], tau_m=x["solution"].tau_m, N_P=x["solution"].N_P
    )
    for name, allocator in allocators.items():
        if name != "min_friction":
            stages[f"forces_{name}"] = forces(allocator)
    # (29) within the torque limits where a limit binds: each sample gets limits 5 % below its closed-form
    # distribution's torque peak, so each call solves the QP (and can meet them); and limits of 2 N m, which no
    # distribution meets, so each call also solves the program with the torque excess.
    config = AllocatorConfig(limit_torques=True)
    for x in inputs:
        x["torque_limit"] = 0.95 * np.abs(allocators["min_tangential"].Allocate(**_allocation_inputs(x)).tau).max()
    limited = ContactForceAllocator(config, torque_limit=np.full(12, np.inf))

    def torque_limited(x):
        limited.torque_limit = np.full(12, x["torque_limit"])
        return limited.Allocate(**_allocation_inputs(x))

    stages["forces_min_tangential_torque_limited"] = torque_limited
    stages["forces_min_tangential_torque_excess"] = forces(ContactForceAllocator(config, torque_limit=np.full(12, 2.0)))
    stages["tick"] = lambda x: default_controller.tick.CalcTorques(*x["args"])
    reference_controller = controller(implementation="reference")
    stages["tick_reference"] = lambda x: reference_controller.tick.CalcTorques(*x["args"])
    stages["tick_without_forces"] = lambda x: bare_controller.tick.CalcTorques(*x["args"])
    stages["tick_min_friction_snopt"] = lambda x: snopt_controller.tick.CalcTorques(*x["args"])
    stages["tick_joint_pd_baseline"] = lambda x: joint_pd.CalcTorques(x["q"], x["v"])
    # The default tick with a task of one's own in Python (docs/tasks.md's base height task, right after the support
    # constraints): what the compiled path costs with a Python task in the hierarchy.
    hierarchy = MakeScenarioTasks(scenario)
    hierarchy.insert(1, _BaseHeightTask(height=float(q0[6])))
    python_task_controller = HybridOperationalSpaceController(
        model=RobotModel(), config=scenario.controller, q_joint_nominal=q0[7:], terrain=terrain, tasks=hierarchy
    )
    stages["tick_with_python_task"] = lambda x: python_task_controller.tick.CalcTorques(*x["args"])
    # controller.formulation hqp: the contact-constrained hierarchy (on the numpy path).
    hqp_controller = controller(formulation="hqp")
    stages["tick_hqp"] = lambda x: hqp_controller.tick.CalcTorques(*x["args"])

    # Each stage runs over all sampled states in a row, as a controller thread runs tick after tick: the
    # figures are for warm caches. (Interleaving every stage per state roughly doubles the small ones.)
    times: dict[str, list[int]] = {}
    # The optimizing force methods' solves that ended other than "ok" (an iteration limit, an infeasible
    # program): counted for the JSON instead of Drake's warning per solve on the console.
    not_ok: dict[str, int] = {}
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(logging.ERROR)
    try:
        for name, stage in stages.items():
            for x in inputs[:5]:
                stage(x)
            samples_ns = []
            for x in inputs:
                start = time.perf_counter_ns()
                result = stage(x)
                samples_ns.append(time.perf_counter_ns() - start)
                if isinstance(result, AllocationResult) and result.solver_status != "ok":
                    not_ok[name] = not_ok.get(name, 0) + 1
            times[name] = samples_ns
    finally:
        drake_logger.setLevel(level)
    times.update(_walk_tick_times_ns(samples))
    times.update(_estimator_times_ns())
    times["can_cycle"], times["can_drive_sea_step"] = _can_cycle_ns(samples)
    # The series elastic actuators' cost: wall time of one simulated second of Balance, ideal against sea,
    # alternating so that both see the same machine load.
    for _ in range(3):
        for actuators in ("ideal", "sea"):
            times.setdefault(f"simulated_second_{actuators}", []).append(_simulated_second_ns(actuators))
    results = {name: _stats(samples_ns) for name, samples_ns in times.items()}
    results["simulated_second_breakdown"] = _simulated_second_breakdown()
    for name in results:
        if name.startswith("forces_min_friction") or name.startswith("forces_min_torque"):
            results[name]["solves_not_ok"] = not_ok.get(name, 0)
    return results


def _walk_tick_times_ns(samples: int, duration: float = 8.0) -> dict[str, list[int]]:
    """tick_walk, tick_walk_snopt, tick_walk_hqp: the tick (ControllerTick.StepVectors, without the framework; the
    default, with min_friction by SNOPT, with formulation hqp) on states of a FlatWalk: its inputs and memory
    recorded from a run of `duration` seconds, sampled with every swing and support-change tick weighed as often
    as they occur."""
    from pydrake.systems.analysis import Simulator

    from hosc.control.hybrid_osc import ControllerTick
    from hosc.diagrams.simulation import MakeSimulation

    scenario = load_scenario(scenario_name="FlatWalk", scenario_text=json.dumps({"simulation_duration": duration}))
    simulation = MakeSimulation(scenario)
    tick = simulation.controller.tick
    original = tick.StepVectors
    recorded = []

    def recording(inputs, memory):
        recorded.append((inputs, np.array(memory)))  # the context's vector, copied: it changes
        return original(inputs, memory)

    tick.StepVectors = recording
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(duration)
    del tick.StepVectors
    rng = np.random.default_rng(1)
    chosen = [recorded[k] for k in rng.choice(len(recorded), size=min(samples, len(recorded)), replace=False)]
    config = scenario.controller
    snopt = ControllerTick(
        model=RobotModel(),
        config=dc.replace(config, force_method="min_friction", solver="snopt"),
        q_joint_nominal=tick._q_joint_nominal,
        terrain=tick._terrain,
    )
    hqp = ControllerTick(
        model=RobotModel(),
        config=dc.replace(config, formulation="hqp"),
        q_joint_nominal=tick._q_joint_nominal,
        terrain=tick._terrain,
    )
    times = {}
    # Timed as the controller steps (StepVectors, the memory as its context's vector).
    steps = (
        ("tick_walk", tick.StepVectors),
        ("tick_walk_snopt", snopt.StepVectors),
        ("tick_walk_hqp", hqp.StepVectors),
    )
    for name, step in steps:
        for inputs, memory in chosen[:5]:
            step(inputs, memory)
        samples_ns = []
        for inputs, memory in chosen:
            start = time.perf_counter_ns()
            step(inputs, memory)
            samples_ns.append(time.perf_counter_ns() - start)
        times[name] = samples_ns
    return times


def _estimator_times_ns(samples: int = 2000) -> dict[str, list[int]]:
    """estimator_update: one predict + update of the OC-EKF with four stance feet (the filter's arithmetic, compiled
    as the estimator runs it); estimator_update_reference: the same in numpy (LeggedEkf, the specification);
    estimator_tick: the StateEstimator system's whole update (state in and out of the Drake context)."""
    from hosc.estimation.state_estimator import CompiledLeggedEkf, LeggedEkf, StateEstimator

    rng = np.random.default_rng(0)
    model = RobotModel()
    scenario = load_scenario(scenario_name="Stand")
    q0 = MakeInitialPositions(scenario.initial_state, Terrain(scenario.terrain))
    model.SetState(q0, np.zeros(model.nv))
    f = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.04, (samples, 3))
    omega = rng.normal(0.0, 0.02, (samples, 3))
    q_joints = q0[7:] + rng.normal(0.0, 1e-4, (samples, 12))
    contact = np.ones(4)
    times = {}
    for name, ekf in (("estimator_update", CompiledLeggedEkf()), ("estimator_update_reference", LeggedEkf())):
        ekf.Reset(q0[4:7], np.zeros(3), np.eye(3), q0[7:], np.ones(4))
        update = []
        for k in range(samples):
            start = time.perf_counter_ns()
            ekf.Predict(f[k], omega[k], 0.0025)
            ekf.Update(q_joints[k], contact)
            update.append(time.perf_counter_ns() - start)
        times[name] = update[50:]
    estimator = StateEstimator()
    context = estimator.CreateDefaultContext()
    estimator.SetInitialEstimate(context, q0, np.zeros(model.nv))
    estimator.GetInputPort("v_joint_measured").FixValue(context, np.zeros(12))
    estimator.GetInputPort("foot_contact").FixValue(context, contact)
    tick = []
    for k in range(samples):
        estimator.GetInputPort("imu_specific_force").FixValue(context, f[k])
        estimator.GetInputPort("imu_angular_rate").FixValue(context, omega[k])
        estimator.GetInputPort("q_joint_measured").FixValue(context, q_joints[k])
        start = time.perf_counter_ns()
        context.SetDiscreteState(estimator.EvalUniquePeriodicDiscreteUpdate(context))
        tick.append(time.perf_counter_ns() - start)
    times["estimator_tick"] = tick[50:]
    return times


def _can_cycle_ns(cycles: int) -> tuple[list[int], list[int]]:
    """Wall time of one 400 Hz cycle of the CAN path on all four buses (Sec. VIII-A), and of the drives' SEA step.

    One cycle is the host's transmit event (12 commands encoded and sent), the CAN work of one tick of the drive
    nodes (12 commands received and decoded, watchdog, 12 joint states encoded and sent, and the diagnostics and
    heartbeats that are due) and the host's receive event (12 joint states received and decoded, health and safe
    mode), on python-can's virtual buses, with the code the simulation runs. The drives' SEA step between their
    receiving and replying, which real drives run on their own processors, is timed apart (can_drive_sea_step).
    """
    from hosc.actuators.sea import MODE_POSITION, MODE_TORQUE
    from hosc.can.drive_nodes import CanDriveNodes
    from hosc.can.host_interface import CanInterface
    from hosc.can.transport import CanTransport
    from hosc.model.naming import JOINTS, LEGS

    scenario = load_scenario(scenario_name="FlatWalk", scenario_text="{hardware: can_virtual}")
    q0 = MakeInitialPositions(scenario.initial_state, Terrain(scenario.terrain))

    def transports():
        return [
            CanTransport(interface="virtual", channel=f"hosc-bench-{leg}", bitrate=scenario.can.bitrate, bus=bus)
            for bus, leg in enumerate(LEGS)
        ]

    host = CanInterface(scenario.can, transports(), period=scenario.controller.period)
    parameters = [getattr(scenario.sea, joint.split("_")[1]) for joint in JOINTS]
    drives = CanDriveNodes(parameters, scenario.can, transports(), period=scenario.sea.period)
    host_context, drive_context = host.CreateDefaultContext(), drives.CreateDefaultContext()
    # The drives' state is kept here: the bench calls the parts of their tick, without Drake's event.
    rng = np.random.default_rng(0)
    modes = np.where(np.arange(12) < 3, MODE_POSITION, MODE_TORQUE).astype(float)  # a leg in swing
    host.GetInputPort("joint_mode").FixValue(host_context, modes)
    host.GetInputPort("v_desired").FixValue(host_context, np.zeros(12))
    gear, estimate, _, _ = drives.loops.InitialState(q0[7:], q0[7:], np.full(12, 2.0))
    command = np.zeros((4, 12))
    book = drives.InitialBook()
    cycle_ns, step_ns = [], []
    for k in range(cycles + 20):
        t = k * host.period
        host.GetInputPort("tau_desired").FixValue(host_context, rng.normal(scale=3.0, size=12))
        host.GetInputPort("q_desired").FixValue(host_context, q0[7:] + rng.normal(scale=0.01, size=12))
        drives.GetInputPort("joint_state").FixValue(
            drive_context, np.concatenate([q0[7:] + rng.normal(scale=0.01, size=12), rng.normal(size=12)])
        )
        host_context.SetTime(t + host.transmit_offset)
        start = time.perf_counter_ns()
        host._Transmit(host_context, host_context.get_mutable_state())
        elapsed = time.perf_counter_ns() - start
        # The drive tick's CAN work (its parts as _Tick runs them), with its SEA step timed apart.
        tick = k * 5 // 2 + 1
        drive_time = tick * drives.period
        start = time.perf_counter_ns()
        reply = drives.ReceiveCommands(drive_time, tick, command, book)
        status, drive_modes = drives.Watchdog(tick, command, book)
        elapsed += time.perf_counter_ns() - start
        x = drives.GetInputPort("joint_state").Eval(drive_context)
        start = time.perf_counter_ns()
        gear, estimate, _, tau_measured = drives.loops.Step(
            x[:12], x[12:], command[3], command[1], command[2], drive_modes, gear, estimate
        )
        step = time.perf_counter_ns() - start
        start = time.perf_counter_ns()
        drives.SendReplies(drive_time, tick, reply, status, x[:12], x[12:], tau_measured, gear)
        host_context.SetTime(t + host.receive_offset)
        host._Receive(host_context, host_context.get_mutable_state())
        elapsed += time.perf_counter_ns() - start
        if k >= 20:
            cycle_ns.append(elapsed)
            step_ns.append(step)
    assert (host.GetOutputPort("joint_health").Eval(host_context) == 0).all(), "the benchmark's buses lost frames"
    host.Close()
    drives.Close()
    return cycle_ns, step_ns


def _simulated_second_ns(actuators: str) -> int:
    from pydrake.systems.analysis import Simulator

    from hosc.diagrams.simulation import MakeSimulation

    scenario = load_scenario(scenario_name="Balance", scenario_text=json.dumps({"actuators": actuators}))
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(0.2)
    start = time.perf_counter_ns()
    simulator.AdvanceTo(1.2)
    return time.perf_counter_ns() - start


class ExclusiveTimer:
    """Wall time spent inside wrapped callables, each call's own time only: a call made from inside another wrapped
    call (the controller's update evaluating the planner's outputs) counts for the inner one, not twice.

    Written here rather than taken from cProfile: cProfile attributes time per function, not per system, and
    its instrumentation of every call would weigh on a tick that is mostly small Python calls.
    """

    def __init__(self, clock=time.perf_counter_ns):
        self.exclusive_ns: dict[str, int] = {}
        self._clock = clock
        self._stack: list[list] = []  # [label, start, time of the calls inside]

    def wrap(self, label: str, function):
        def timed(*args, **kwargs):
            self._stack.append([label, self._clock(), 0])
            try:
                return function(*args, **kwargs)
            finally:
                _, start, inner = self._stack.pop()
                elapsed = self._clock() - start
                self.exclusive_ns[label] = self.exclusive_ns.get(label, 0) + elapsed - inner
                if self._stack:
                    self._stack[-1][2] += elapsed

        return timed


def ProfiledCallbacks() -> dict:
    """The simulated second's breakdown: per label, a system's class and the callbacks of it that are timed."""
    from hosc.actuators.sea import SeaActuatorBank
    from hosc.estimation.contact_sensor import FootContactSensor
    from hosc.metrics.run_monitor import RunMonitor
    from hosc.planning.footstep_planner import FootstepPlanner

    return {
        "controller": (HybridOperationalSpaceController, ("_Update",)),
        "actuators": (SeaActuatorBank, ("_Update",)),
        # The planner's output ports are slices of its references' cache entry (_CalcReferences).
        "planner": (FootstepPlanner, ("_Update", "_CalcAnchorOffset", "_CalcReferences")),
        "contact_sensor": (FootContactSensor, ("_Calc",)),
        "run_monitor": (RunMonitor, ("_Sample",)),
    }


def _simulated_second_breakdown(duration: float = 1.0) -> dict:
    """Where the wall time of a simulated second of FlatWalk goes: each system's own callbacks (its updates and
    output calculations, without what they evaluate of other systems), the rest being the plant, the integrator
    and Drake's framework. Measured after 2 s of walking, so that the compiled code is loaded."""
    from pydrake.systems.analysis import Simulator

    from hosc.diagrams.simulation import MakeSimulation

    profiled = ProfiledCallbacks()
    timer = ExclusiveTimer()
    originals = []
    # The systems bind their callbacks when they are built: the class methods are wrapped before, restored after.
    for label, (cls, names) in profiled.items():
        for name in names:
            original = getattr(cls, name)
            originals.append((cls, name, cls.__dict__.get(name)))
            setattr(cls, name, timer.wrap(label, original))
    try:
        simulation = MakeSimulation(load_scenario(scenario_name="FlatWalk"))
    finally:
        for cls, name, own in originals:
            if own is None:
                delattr(cls, name)
            else:
                setattr(cls, name, own)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(2.0)
    timer.exclusive_ns.clear()
    start = time.perf_counter_ns()
    simulator.AdvanceTo(2.0 + duration)
    total = time.perf_counter_ns() - start
    shares = {label: timer.exclusive_ns.get(label, 0) / total for label in profiled}
    shares["plant_and_framework"] = 1.0 - sum(shares.values())
    return {"simulated_s": duration, "wall_ms": total / 1e6, "shares": shares}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hosc-bench", description=__doc__)
    parser.add_argument("--json", metavar="FILE", help="write the timings as JSON")
    parser.add_argument("--samples", type=int, default=400, help="sampled states (half on three feet)")
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    LimitBlasThreads()
    if args.samples < 10:
        print(f"hosc-bench: error: --samples={args.samples} must be >= 10", file=sys.stderr)
        return 2
    results = run(args.samples)
    baseline = results["tick_joint_pd_baseline"]["median_us"]
    dynamics = results["dynamics"]["median_us"]
    print(
        f"{'stage':36s} {'median us':>10s} {'p99 us':>10s} {'max us':>10s} {'n':>6s} {'x baseline':>11s}"
        f" {'x dynamics':>11s}"
    )
    stages = {name: row for name, row in results.items() if "median_us" in row}
    for name, row in stages.items():
        print(
            f"{name:36s} {row['median_us']:10.1f} {row['p99_us']:10.1f} {row['max_us']:10.1f} {row['n']:6d} "
            f"{row['median_us'] / baseline:11.2f} {row['median_us'] / dynamics:11.2f}"
        )
    print(
        "(baseline: the joint PD + gravity compensation tick; dynamics: Drake's M, b, g and the support "
        f"Jacobians; machine: {os.cpu_count()} cores)"
    )
    tick, reference = results["tick"]["median_us"], results["tick_reference"]["median_us"]
    print(f"the compiled tick takes {tick / reference:.2f} of the reference tick's median time")
    for name, row in stages.items():
        if row.get("solves_not_ok"):
            print(f"{name}: {row['solves_not_ok']} of {row['n']} solves did not end in 'ok' (see the JSON)")
    ideal, sea = results["simulated_second_ideal"]["median_us"], results["simulated_second_sea"]["median_us"]
    print(f"series elastic actuators add {100 * (sea / ideal - 1):.0f} % to the wall time of a simulated second")
    breakdown = results["simulated_second_breakdown"]
    print(
        f"one simulated second of FlatWalk took {breakdown['wall_ms']:.0f} ms: "
        + ", ".join(f"{label} {100 * share:.0f} %" for label, share in breakdown["shares"].items())
    )
    can_cycle = results["can_cycle"]
    print(
        f"CAN path, one 400 Hz cycle on four buses: median {can_cycle['median_us']:.0f} us, "
        f"p99 {can_cycle['p99_us']:.0f} us (target: at most 500 us)"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
