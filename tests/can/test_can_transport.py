"""The CAN transport on python-can's virtual bus, without the rest of the stack: delivery, logging, closing, and
the injected faults of a scenario's can.faults."""

import can
import pytest

from hosc.can import frames
from hosc.can.config import CanFaultConfig
from hosc.can.transport import CanLog, CanTransport, FaultInjectingTransport


def _pair(channel: str, log: CanLog | None = None) -> tuple[CanTransport, CanTransport]:
    host = CanTransport(interface="virtual", channel=channel, bitrate=1_000_000, bus=0, log=log)
    drive = CanTransport(interface="virtual", channel=channel, bitrate=1_000_000, bus=0)
    return host, drive


def test_a_frame_sent_on_one_end_arrives_once_at_the_other_in_order():
    host, drive = _pair("transport_order")
    try:
        for k in range(3):
            host.Send(frames.COMMAND_BASE_ID + 1, bytes([k] * 8), now=0.001 * k)
        received = drive.Receive(now=0.003)
        assert [bytes(m.data) for m in received] == [bytes([k] * 8) for k in range(3)]
        assert all(m.arbitration_id == frames.COMMAND_BASE_ID + 1 for m in received)
        assert drive.Receive(now=0.004) == [] and host.Receive(now=0.004) == []  # no echo to the sender
    finally:
        host.Close()
        drive.Close()


def test_a_closed_transport_refuses_to_send_and_receive_naming_its_channel():
    host, drive = _pair("transport_closed")
    drive.Close()
    host.Close()
    with pytest.raises(can.CanOperationError, match="bus transport_closed is closed"):
        host.Send(frames.COMMAND_BASE_ID + 1, bytes(8), now=0.0)
    with pytest.raises(can.CanOperationError, match="bus transport_closed is closed"):
        host.Receive(now=0.0)


def test_the_log_holds_every_frame_sent_and_received_with_its_simulated_time(tmp_path):
    path = str(tmp_path / "bus.asc")
    log = CanLog(path)
    host, drive = _pair("transport_log", log)
    try:
        host.Send(frames.COMMAND_BASE_ID + 2, bytes(range(8)), now=0.25)
        drive.Send(frames.STATE_BASE_ID + 2, bytes(range(8, 16)), now=0.2505)
        host.Receive(now=0.2525)
    finally:
        host.Close()
        drive.Close()
        log.Close()
    logged = list(can.LogReader(path))
    assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in logged] == [
        (frames.COMMAND_BASE_ID + 2, bytes(range(8)), False),
        (frames.STATE_BASE_ID + 2, bytes(range(8, 16)), True),
    ]
    # An .asc log counts time from its first frame.
    assert logged[1].timestamp - logged[0].timestamp == pytest.approx(0.0025)


def test_an_injected_loss_drops_only_the_joints_frames_inside_its_window():
    # LF_KFE is node 3 on bus 0; the window is [0.1, 0.2) s.
    fault = CanFaultConfig(kind="state_lost", joint="LF_KFE", start=0.1, duration=0.1)
    host, drive = _pair("transport_fault")
    faulty = FaultInjectingTransport(host, [fault], side="host", seed=0)
    try:
        arrived = {}
        for now in (0.05, 0.1, 0.15, 0.2):
            for node in (1, 3):
                drive.Send(frames.STATE_BASE_ID + node, bytes(8), now=now)
            arrived[now] = sorted(m.arbitration_id - frames.STATE_BASE_ID for m in faulty.Receive(now=now))
        assert arrived == {0.05: [1, 3], 0.1: [1], 0.15: [1], 0.2: [1, 3]}
    finally:
        host.Close()
        drive.Close()


def test_an_injected_bus_off_refuses_sends_and_reopening_until_its_window_ends():
    fault = CanFaultConfig(kind="bus_off", joint="LF_HAA", start=0.0, duration=0.05)
    host, drive = _pair("transport_bus_off")
    faulty = FaultInjectingTransport(host, [fault], side="host", seed=0)
    try:
        with pytest.raises(can.CanOperationError, match="is bus-off \\(injected\\)"):
            faulty.Send(frames.COMMAND_BASE_ID + 1, bytes(8), now=0.01)
        drive.Send(frames.STATE_BASE_ID + 1, bytes(8), now=0.01)
        assert faulty.Receive(now=0.02) == []
        with pytest.raises(can.CanOperationError, match="is still bus-off \\(injected\\)"):
            faulty.Reopen(now=0.03)
        faulty.Reopen(now=0.05)
        faulty.Send(frames.COMMAND_BASE_ID + 1, bytes(8), now=0.06)
        assert len(drive.Receive(now=0.06)) == 1
    finally:
        faulty.Close()
        drive.Close()
