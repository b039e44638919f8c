"""The CAN path's configuration: buses, the host's health thresholds, the drives' watchdog, injected faults."""

import dataclasses as dc

from hosc.model.naming import JOINTS, LEGS
from hosc.validation import check_choice, check_range

CAN_HOST_FAULTS = ("state_lost", "state_bit_flip", "state_truncated", "state_out_of_range", "bus_off", "emergency_stop")
CAN_DRIVE_FAULTS = ("command_lost", "command_bit_flip", "emergency_stop")
CAN_FAULT_KINDS = tuple(dict.fromkeys(CAN_HOST_FAULTS + CAN_DRIVE_FAULTS))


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

    def validate(self, prefix: str) -> None:
        check_choice(f"{prefix}.kind", self.kind, CAN_FAULT_KINDS)
        if self.joint not in JOINTS:
            raise ValueError(f"{prefix}.joint={self.joint!r} is not a joint; allowed: {', '.join(JOINTS)}")
        check_range(f"{prefix}.start", self.start, 0.0, 1e6)
        check_range(f"{prefix}.duration", self.duration, 0.0, 1e6)
        check_range(f"{prefix}.probability", self.probability, 0.0, 1.0)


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

    def validate(self, prefix: str = "can", *, drive_period: float) -> None:
        """drive_period: the drive loop's period [s] (the scenario's sea.period), the shortest watchdog_freeze."""
        if len(self.channels) != len(LEGS):
            raise ValueError(
                f"{prefix}.channels={self.channels!r} must have 4 entries (one bus per leg: LF, RF, LH, RH)"
            )
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"{prefix}.channels={self.channels!r} must name 4 different channels")
        if not self.interface:
            raise ValueError(
                f"{prefix}.interface='' is not allowed; allowed: a python-can interface (socketcan, virtual, ...)"
            )
        check_range(f"{prefix}.bitrate", self.bitrate, 10_000, 1_000_000)
        check_range(f"{prefix}.degraded_after_missed", self.degraded_after_missed, 1, 100)
        check_range(
            f"{prefix}.stale_after_missed",
            self.stale_after_missed,
            self.degraded_after_missed,
            100,
            bounds_from=f"{prefix}.degraded_after_missed",
        )
        check_range(f"{prefix}.rejected_frames_per_second_fault", self.rejected_frames_per_second_fault, 1, 10_000)
        check_range(f"{prefix}.bus_off_backoff", self.bus_off_backoff, 0.0, 10.0, low_open=True)
        check_range(f"{prefix}.watchdog_freeze", self.watchdog_freeze, drive_period, 1.0, bounds_from="sea.period")
        check_range(
            f"{prefix}.watchdog_disable",
            self.watchdog_disable,
            self.watchdog_freeze,
            10.0,
            bounds_from=f"{prefix}.watchdog_freeze",
        )
        check_range(f"{prefix}.emergency_stop_repeats", self.emergency_stop_repeats, 1, 100)
        if self.log_file and not self.log_file.endswith((".asc", ".blf")):
            raise ValueError(f"{prefix}.log_file={self.log_file!r} must end in .asc or .blf (python-can's log formats)")
        for i, fault in enumerate(self.faults):
            fault.validate(f"{prefix}.faults[{i}]")
