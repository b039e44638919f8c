"""The CAN path in simulated time: port contract, bus load, logs, and the fault matrix of the notes' table.

Faults are injected at t0 during FlatWalk's settling phase (the robot standing on four feet), and the reactions are
read after every host cycle. Host cycles: commands at 0.25 ms into each 2.5 ms cycle, joint states read at 2.25 ms;
drive ticks at whole milliseconds.
"""

import math
import socket

import can
import cantools
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.actuators.sea import MODE_FREEZE
from hosc.can import frames
from hosc.can.host_interface import (
    BUS_STATUS_ROWS,
    EMERGENCY_STOP,
    HEALTH_DEGRADED,
    HEALTH_FAULT,
    HEALTH_OK,
    HEALTH_STALE,
    NORMAL,
    SAFE_MODE,
)
from hosc.diagrams.simulation import MakeSimulation
from hosc.diagrams.station import MakeStarlethStation
from hosc.model.naming import JOINTS, LEGS
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow

PERIOD = 0.0025
T0 = 0.3  # s, the faults' start: FlatWalk settles on four feet until 0.5 s


class CanRun:
    """A FlatWalk simulation over CAN, stepped and probed from the outside."""

    def __init__(self, text: str = "{}", name: str = "FlatWalk"):
        self.scenario = load_scenario(scenario_name=name, scenario_text=text)
        self.simulation = MakeSimulation(self.scenario)
        self.simulator = Simulator(self.simulation.diagram)
        self.simulation.SetInitialState(self.simulator.get_mutable_context())
        self.sea = self.simulation.sea
        self.config = self.scenario.can

    def AdvanceTo(self, t: float) -> None:
        self.simulator.AdvanceTo(t)

    def host_context(self):
        return self.sea.host.GetMyContextFromRoot(self.simulator.get_context())

    def drives_context(self):
        return self.sea.drives.GetMyContextFromRoot(self.simulator.get_context())

    def Output(self, name: str) -> np.ndarray:
        return self.sea.host.GetOutputPort(name).Eval(self.host_context()).copy()

    def BusStatus(self, row: str) -> np.ndarray:
        return self.Output("bus_status").reshape(len(BUS_STATUS_ROWS), -1)[BUS_STATUS_ROWS.index(row)]

    def DriveStatus(self) -> np.ndarray:
        return self.sea.drives.GetOutputPort("drive_status").Eval(self.drives_context()).copy()

    def AfterReceive(self, k: int) -> float:
        """A time just after the k-th host receive event at or after T0 (k = 1, 2, ...)."""
        first = math.ceil((T0 - 0.00225) / PERIOD - 1e-9)
        return 0.00225 + (first + k - 1) * PERIOD + 1e-4

    def SampleAfterReceives(self, count: int, names=("joint_health", "safe_mode")) -> dict:
        samples = {name: [] for name in names}
        for k in range(1, count + 1):
            self.AdvanceTo(self.AfterReceive(k))
            for name in names:
                samples[name].append(self.Output(name))
        return {name: np.array(values) for name, values in samples.items()}

    def BasePosition(self) -> np.ndarray:
        plant = self.simulation.plant
        return plant.GetPositions(plant.GetMyContextFromRoot(self.simulator.get_context()))[4:7].copy()

    def AssertStandsFrozen(self, until: float) -> None:
        """All drives hold FREEZE commands, and the robot stands still on its springs until `until`."""
        self.AdvanceTo(until - 0.4)
        before = self.BasePosition()
        self.AdvanceTo(until)
        assert self.simulation.Metrics(self.simulator.get_context())["fell"] is False
        np.testing.assert_array_equal(self.sea.drives.HeldModes(self.drives_context()), MODE_FREEZE)
        assert np.linalg.norm(self.BasePosition() - before) < 2e-3
        assert self.BasePosition()[2] > self.simulation.q0[6] - 0.03

    def Close(self) -> None:
        self.sea.Close()


def _fault(kind: str, joint: str, duration: float, probability: float = 1.0) -> str:
    return (
        f"{{hardware: can_virtual, can: {{faults: [{{kind: {kind}, joint: {joint}, start: {T0}, "
        f"duration: {duration}, probability: {probability}}}]}}}}"
    )


def _joint(name: str) -> int:
    return JOINTS.index(name)


def _bus(name: str) -> int:
    return LEGS.index(name.split("_")[0])


def test_the_can_stations_export_the_same_ports_as_the_direct_station():
    def ports(text):
        scenario = load_scenario(scenario_name="FlatWalk", scenario_text=text)
        station, _, _, _ = MakeStarlethStation(scenario)
        inputs = {
            station.get_input_port(i).get_name(): station.get_input_port(i).size()
            for i in range(station.num_input_ports())
        }
        outputs = {
            station.get_output_port(i).get_name(): station.get_output_port(i).size()
            for i in range(station.num_output_ports())
        }
        station.GetSubsystemByName("sea").Close() if scenario.hardware != "sim" else None
        return inputs, outputs

    direct = ports("{}")
    assert set(direct[0]) == {"tau_desired", "q_desired", "v_desired", "joint_mode"}
    assert {"state", "tau_measured", "gear_state", "foot_contact", "query_object"} <= set(direct[1])
    for hardware in ("can_virtual", "shadow"):
        assert ports(f"{{hardware: {hardware}}}") == direct, hardware
    real = "{hardware: can, can: {interface: virtual, channels: [port_a, port_b, port_c, port_d]}}"
    assert ports(real) == direct


def test_a_short_run_keeps_every_joint_healthy_with_the_bus_load_under_half():
    run = CanRun("{hardware: can_virtual}")
    run.AdvanceTo(0.5)
    assert (run.Output("joint_health") == HEALTH_OK).all()
    assert run.Output("safe_mode")[0] == NORMAL
    # The latency is measured from the counters: commands at 0.25 ms, their answers read at 2.25 ms of a cycle.
    np.testing.assert_allclose(run.Output("latency"), 0.002, atol=1e-9)
    load = run.BusStatus("load_max")
    # Per cycle at least 3 commands and 3 joint states of 135 bits on every bus, of 2500 bits at 1 Mbit/s.
    assert (load >= 6 * frames.FrameBits(8) / 2500 - 1e-12).all()
    assert (load <= 0.5).all()
    assert run.BusStatus("frames_lost").sum() == 0 and run.BusStatus("frames_rejected").sum() == 0
    metrics = run.sea.Metrics(run.sea.GetMyContextFromRoot(run.simulator.get_context()))
    assert metrics["can_bus_load_max"] == load.max()
    run.Close()


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_the_log_of_a_short_run_decodes_with_the_dbc_and_gives_the_reported_bus_load(tmp_path, suffix):
    log_file = tmp_path / f"run{suffix}"
    run = CanRun(f"{{hardware: can_virtual, can: {{log_file: '{log_file}'}}}}")
    run.AdvanceTo(0.2)
    reported = run.BusStatus("load_max").max()
    last_window = (round((0.2 - 0.00025) / PERIOD - 0.5)) * PERIOD + 0.00025
    run.Close()
    database = cantools.database.load_file(frames.DbcFile())
    messages = list(can.LogReader(str(log_file)))
    assert len(messages) > 0.19 / PERIOD * 24
    kinds = {}
    bits = {}
    for message in messages:
        decoded = database.decode_message(message.arbitration_id, bytes(message.data), decode_choices=False)
        # The crc signal is the frame's CRC-8 over its ID and payload.
        assert decoded["crc"] == frames.FrameCrc(message.arbitration_id, bytes(message.data)[1:])
        name = frames.FrameKind(message.arbitration_id)[0]
        kinds[name] = kinds.get(name, 0) + 1
        # The host's load windows start at its transmit events.
        window = math.floor((message.timestamp - 0.00025) / PERIOD + 1e-6)
        if message.timestamp < last_window:
            key = (message.channel, window)
            bits[key] = bits.get(key, 0) + frames.FrameBits(message.dlc)
    cycles = len({round(m.timestamp, 6) for m in messages if not m.is_rx})
    assert kinds["command"] == 12 * cycles
    assert kinds["state"] == 12 * cycles
    assert kinds["diagnostics"] > 0 and kinds["heartbeat"] > 0
    assert max(bits.values()) / 2500 == pytest.approx(reported)
    assert {m.channel for m in messages} == {0, 1, 2, 3}


def test_lost_joint_states_are_held_then_degraded_then_stale_and_every_joint_freezes():
    run = CanRun(_fault("state_lost", "LF_KFE", 10.0))
    run.AdvanceTo(T0 - 0.001)
    held = run.Output("joint_state")[_joint("LF_KFE")]
    samples = run.SampleAfterReceives(6, names=("joint_health", "safe_mode", "joint_state"))
    health = samples["joint_health"][:, _joint("LF_KFE")]
    config = run.config
    expected = [
        HEALTH_STALE
        if k >= config.stale_after_missed
        else HEALTH_DEGRADED
        if k >= config.degraded_after_missed
        else HEALTH_OK
        for k in range(1, 7)
    ]
    np.testing.assert_array_equal(health, expected)
    others = np.delete(samples["joint_health"], _joint("LF_KFE"), axis=1)
    assert (others == HEALTH_OK).all()
    # The last value is held, and the safe mode starts with the stale joint (10 ms after the first loss).
    np.testing.assert_array_equal(samples["joint_state"][:, _joint("LF_KFE")], held)
    stale_at = config.stale_after_missed - 1
    np.testing.assert_array_equal(samples["safe_mode"][:stale_at, 0], NORMAL)
    np.testing.assert_array_equal(samples["safe_mode"][stale_at:, 0], SAFE_MODE)
    assert run.BusStatus("frames_lost")[_bus("LF_KFE")] == 6
    run.AssertStandsFrozen(1.2)
    run.Close()


def test_a_short_loss_degrades_the_joint_and_it_recovers_without_the_safe_mode():
    run = CanRun(_fault("state_lost", "RH_HFE", 2 * PERIOD))
    samples = run.SampleAfterReceives(5)
    health = samples["joint_health"][:, _joint("RH_HFE")]
    np.testing.assert_array_equal(health, [HEALTH_OK, HEALTH_DEGRADED, HEALTH_OK, HEALTH_OK, HEALTH_OK])
    assert (samples["safe_mode"] == NORMAL).all()
    assert run.BusStatus("frames_lost")[_bus("RH_HFE")] == 2
    run.AdvanceTo(0.6)
    assert (run.Output("joint_health") == HEALTH_OK).all()
    run.Close()


@pytest.mark.parametrize(
    "kind, reason", [("state_bit_flip", "crc"), ("state_truncated", "length"), ("state_out_of_range", "range")]
)
def test_corrupted_truncated_and_out_of_range_joint_states_are_dropped_and_counted(kind, reason):
    run = CanRun(_fault(kind, "LH_HAA", 3 * PERIOD))
    samples = run.SampleAfterReceives(5)
    health = samples["joint_health"][:, _joint("LH_HAA")]
    np.testing.assert_array_equal(health, [HEALTH_OK, HEALTH_DEGRADED, HEALTH_DEGRADED, HEALTH_OK, HEALTH_OK])
    bus = _bus("LH_HAA")
    assert run.BusStatus("frames_rejected")[bus] == 3
    assert run.BusStatus("frames_rejected").sum() == 3
    assert run.BusStatus(f"rejected_{reason}")[bus] == 3
    assert run.BusStatus("frames_lost").sum() == 0
    assert (samples["safe_mode"] == NORMAL).all()
    run.Close()


def test_a_bus_with_many_rejected_frames_becomes_faulty():
    run = CanRun(_fault("state_bit_flip", "RF_KFE", 1.0))
    limit = run.config.rejected_frames_per_second_fault
    # One rejected frame per cycle: the bus is faulty once more than the limit have come within a second.
    run.AdvanceTo(run.AfterReceive(limit))
    assert run.BusStatus("faulty")[_bus("RF_KFE")] == 0
    run.AdvanceTo(run.AfterReceive(limit + 1))
    assert run.BusStatus("faulty")[_bus("RF_KFE")] == 1
    health = run.Output("joint_health").reshape(4, 3)
    assert (health[_bus("RF_KFE")] == HEALTH_FAULT).all()
    assert run.Output("safe_mode")[0] == SAFE_MODE
    run.Close()


@pytest.mark.parametrize("duration", [0.03, 0.07])
def test_a_bus_off_is_reported_and_the_bus_reopened_after_the_backoff(duration):
    run = CanRun(_fault("bus_off", "RF_HFE", duration))
    bus = _bus("RF_HFE")
    backoff = run.config.bus_off_backoff
    first_send = math.ceil((T0 - 0.00025) / PERIOD - 1e-9) * PERIOD + 0.00025
    # Re-open attempts at the first transmit events after each back-off; the first after the window succeeds.
    attempt = first_send
    while True:
        attempt = math.ceil((attempt + backoff - 0.00025) / PERIOD - 1e-9) * PERIOD + 0.00025
        if attempt >= T0 + duration - 1e-9:
            break
    run.AdvanceTo(first_send + 1e-4)
    assert run.BusStatus("up")[bus] == 0
    run.AdvanceTo(attempt - 1e-4)
    assert run.BusStatus("up")[bus] == 0 and run.BusStatus("reopened")[bus] == 0
    health = run.Output("joint_health").reshape(4, 3)
    assert (health[bus] == HEALTH_STALE).all()
    assert run.Output("safe_mode")[0] == SAFE_MODE
    run.AdvanceTo(attempt + 1e-4)
    assert run.BusStatus("up")[bus] == 1 and run.BusStatus("reopened")[bus] == 1
    # The bus's joints answer again within the cycle; the safe mode stays latched.
    run.AdvanceTo(attempt + PERIOD)
    assert (run.Output("joint_health") == HEALTH_OK).all()
    assert run.Output("safe_mode")[0] == SAFE_MODE
    run.AssertStandsFrozen(1.2)
    run.Close()


def test_a_silent_host_freezes_then_disables_the_drive_and_valid_commands_revive_it():
    run = CanRun(_fault("command_lost", "LF_HAA", 0.12))
    config = run.config
    j = _joint("LF_HAA")

    def status_at(t):
        run.AdvanceTo(t)
        return run.DriveStatus()[j]

    # The last command arrives at the tick before T0; the watchdog counts from it (within one host cycle).
    assert status_at(T0 + config.watchdog_freeze - PERIOD) == frames.DRIVE_OPERATIONAL
    assert status_at(T0 + config.watchdog_freeze + 1e-4) == frames.DRIVE_WATCHDOG_FREEZE
    assert status_at(T0 + config.watchdog_disable - PERIOD) == frames.DRIVE_WATCHDOG_FREEZE
    assert status_at(T0 + config.watchdog_disable + 1e-4) == frames.DRIVE_WATCHDOG_DISABLE
    # The host saw the joint go stale long before and froze every joint; its commands revive the drive.
    assert run.Output("safe_mode")[0] == SAFE_MODE
    assert status_at(T0 + 0.12 + PERIOD + 1e-3) == frames.DRIVE_OPERATIONAL
    assert (run.DriveStatus() == frames.DRIVE_OPERATIONAL).all()
    # The drive counted the commands that did not come (one per host cycle of the window, within one).
    missed = run.sea.drives.Counters(run.drives_context())["frames_lost"][j]
    assert abs(missed - 0.12 / PERIOD) <= 1
    run.AssertStandsFrozen(1.2)
    run.Close()


def test_an_emergency_stop_latches_freeze_on_every_drive_until_reset():
    run = CanRun("{hardware: can_virtual}")
    run.AdvanceTo(T0)
    run.sea.host.RequestEmergencyStop(run.sea.host.GetMyMutableContextFromRoot(run.simulator.get_mutable_context()))
    run.AdvanceTo(T0 + PERIOD)
    assert (run.DriveStatus() == frames.DRIVE_EMERGENCY_STOP).all()
    # Released before the plan starts to move (0.5 s): the controller's commands resume as they are, and a
    # plan that moved on while the robot was stopped is not rewound.
    reset_at = 0.45
    run.AdvanceTo(reset_at)
    assert (run.DriveStatus() == frames.DRIVE_EMERGENCY_STOP).all()
    assert run.Output("safe_mode")[0] == EMERGENCY_STOP
    np.testing.assert_array_equal(run.sea.drives.HeldModes(run.drives_context()), MODE_FREEZE)
    run.sea.host.Reset(run.sea.host.GetMyMutableContextFromRoot(run.simulator.get_mutable_context()))
    run.AdvanceTo(reset_at + 2 * PERIOD)
    assert (run.DriveStatus() == frames.DRIVE_OPERATIONAL).all()
    assert run.Output("safe_mode")[0] == NORMAL
    assert (run.Output("joint_health") == HEALTH_OK).all()
    run.AdvanceTo(1.5)
    assert run.simulation.Metrics(run.simulator.get_context())["fell"] is False
    run.Close()


def test_an_emergency_stop_frame_on_one_bus_stops_the_drives_of_every_bus():
    run = CanRun(_fault("emergency_stop", "LH_HFE", 0.0))
    run.AdvanceTo(T0 + 1e-4)
    assert run.Output("safe_mode")[0] == NORMAL
    run.AdvanceTo(T0 + 2 * PERIOD)
    assert run.Output("safe_mode")[0] == EMERGENCY_STOP
    assert (run.DriveStatus() == frames.DRIVE_EMERGENCY_STOP).all()
    run.AssertStandsFrozen(1.2)
    run.Close()


def test_random_losses_are_reproducible_from_the_seed():
    def lost(seed):
        run = CanRun(
            f"{{random_seed: {seed}, hardware: can_virtual, can: {{faults: [{{kind: state_lost, joint: RF_HAA, "
            f"start: {T0}, duration: 0.05, probability: 0.3}}]}}}}"
        )
        run.AdvanceTo(T0 + 0.06)
        count = run.BusStatus("frames_lost")[_bus("RF_HAA")]
        run.Close()
        return count

    first, again, other = lost(1), lost(1), lost(2)
    assert first == again
    assert 0 < first < 20 and first != other


def test_a_socketcan_bus_carries_the_walk_where_the_kernel_has_vcan():
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        can.Bus(interface="socketcan", channel="vcan0").shutdown()
    except (AttributeError, OSError, can.CanError) as error:
        pytest.skip(f"no SocketCAN vcan0 here: {error}")
    text = "{hardware: can, can: {interface: socketcan, channels: [vcan0, vcan1, vcan2, vcan3]}}"
    run = CanRun(text)
    run.AdvanceTo(0.3)
    assert run.simulation.Metrics(run.simulator.get_context())["fell"] is False
    run.Close()


@pytest.mark.parametrize(
    "text, message",
    [
        ("{hardware: canbus}", r"hardware='canbus' is not allowed; allowed: sim, can_virtual, shadow, can"),
        (
            "{hardware: can_virtual, actuators: ideal, controller: {mode: torque}}",
            r"hardware='can_virtual' runs the series elastic actuators .* it needs actuators: sea",
        ),
        ("{can: {channels: [a, b]}}", r"can\.channels=\['a', 'b'\] must have 4 entries"),
        ("{can: {faults: [{kind: flood}]}}", r"can\.faults\[0\]\.kind='flood' is not allowed; allowed: state_lost"),
        ("{can: {log_file: run.txt}}", r"can\.log_file='run\.txt' must end in \.asc or \.blf"),
    ],
)
def test_bad_can_settings_are_rejected_naming_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        load_scenario(scenario_name="FlatWalk", scenario_text=text)


def test_shadow_leaves_the_direct_simulation_unchanged_and_its_drives_follow_it():
    def states(text):
        run = CanRun(text)
        differences = []
        for k in range(1, 240):
            run.AdvanceTo(k * PERIOD)
            if run.scenario.hardware == "shadow":
                sea, root = run.sea, run.simulator.get_context()
                context = sea.GetMyContextFromRoot(root)
                direct = sea.bank.GetOutputPort("tau_spring").Eval(sea.GetSubsystemContext(sea.bank, context))
                shadow = sea.drives.GetOutputPort("tau_spring").Eval(sea.GetSubsystemContext(sea.drives, context))
                differences.append(np.abs(direct - shadow).max())
        log = run.simulation.state_log.FindLog(run.simulator.get_context()).data().copy()
        if run.scenario.hardware != "sim":
            run.Close()
        return log, np.array(differences)

    direct, _ = states("{}")
    shadowed, differences = states("{hardware: shadow}")
    np.testing.assert_array_equal(shadowed, direct)
    # After start-up (the shadow drives hold FREEZE until their first command, 1 ms in, where the direct bank
    # runs the controller's initial torque command) they follow the direct actuators' spring torques up to the
    # frames' quantization of the commands.
    assert differences[40:].max() < 0.005
