"""Scripted references for standing and for the Balance sequence: a base circle and leg lifts.

The Balance sequence exercises the controller of Sec. III on four and on fewer feet: after settling,
the base travels once around a horizontal circle; then, for each entry of `lift_legs` (a leg, or legs lifted
together such as the diagonal pair "LF+RH"), the base shifts over the centroid of the other feet (the support
triangle of Sec. VII-A; for a diagonal pair the line between the two that stay), the legs lift, are held, and
are put down where they were, and the base returns. Eq. (33)'s load transitions unload the lifting legs in the
shift before the lift and load them again in the one after, together. Feet lift off and land along the surface
normal. All references are smooth (minimum-jerk blends), with their velocity and acceleration given analytically
as the feedforward terms of the task PD laws.
"""

import bisect
import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from hosc.model.naming import LEGS
from hosc.planning.reference_kernels import BASE_START, FEET_START, REFERENCES_SIZE, SUPPORT_START, TRANSITION_START
from hosc.planning.references import (
    BASE_REFERENCE_SIZE,
    LOAD_TRANSITION_SIZE,
    SUPPORT_STATE_SIZE,
    SWING_FOOT_REFERENCE_SIZE,
    base_reference,
    foot_reference_slices,
    load_transition,
)
from hosc.validation import check_choice, check_range

PLAN_KINDS = ("stand", "balance", "walk")

# The planner's references in one vector, as its output ports slice it (references_at).
_SUPPORT = slice(SUPPORT_START, SUPPORT_START + SUPPORT_STATE_SIZE)
_BASE = slice(BASE_START, BASE_START + BASE_REFERENCE_SIZE)
_FEET = slice(FEET_START, FEET_START + SWING_FOOT_REFERENCE_SIZE)
_TRANSITION = slice(TRANSITION_START, TRANSITION_START + LOAD_TRANSITION_SIZE)
# The parts of the `references` output, in its order: (output port, size).
REFERENCE_PARTS = (
    ("support_state", SUPPORT_STATE_SIZE),
    ("base_references", BASE_REFERENCE_SIZE),
    ("swing_foot_references", SWING_FOOT_REFERENCE_SIZE),
    ("load_transition", LOAD_TRANSITION_SIZE),
)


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
    # Legs lifted one after the other ("LF"), or together ("LF+RH": the legs joined by "+"), their lift height
    # [m], the time to lift or lower [s], and the time held lifted [s].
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

    def validate(self, prefix: str = "plan") -> None:
        check_choice(f"{prefix}.kind", self.kind, PLAN_KINDS)
        for field in ("settle_duration", "circle_duration", "shift_duration", "lift_duration", "hold_duration"):
            check_range(f"{prefix}.{field}", getattr(self, field), 0.0, 1000.0, low_open=field != "settle_duration")
        check_range(f"{prefix}.circle_radius", self.circle_radius, 0.0, 0.1)
        check_range(f"{prefix}.lift_height", self.lift_height, 0.0, 0.2)
        check_range(f"{prefix}.touchdown_depth", self.touchdown_depth, 0.0, 0.05)
        for i, entry in enumerate(self.lift_legs):
            legs = str(entry).split("+")
            if len(legs) == 1:
                check_choice(f"{prefix}.lift_legs[{i}]", entry, LEGS)
            elif not all(leg in LEGS for leg in legs):
                raise ValueError(
                    f"{prefix}.lift_legs[{i}]={entry!r} is not allowed; allowed: {', '.join(LEGS)}, or two legs "
                    f"joined by '+' (e.g. LF+RH)"
                )
            if len(set(legs)) < len(legs) or len(legs) > len(LEGS) - 2:
                raise ValueError(
                    f"{prefix}.lift_legs[{i}]={entry!r} is out of range; allowed: one leg or two different legs "
                    f"joined by '+' (e.g. LF+RH), so that at least two feet stay on the ground"
                )
        if self.shift_targets and len(self.shift_targets) != len(self.lift_legs):
            raise ValueError(
                f"{prefix}.shift_targets has {len(self.shift_targets)} entries; it must be empty or have one (x, y) "
                f"per leg of {prefix}.lift_legs ({len(self.lift_legs)})"
            )
        for i, target in enumerate(self.shift_targets):
            if len(target) != 2:
                raise ValueError(f"{prefix}.shift_targets[{i}]={target!r} must be (x, y)")
            for k, value in enumerate(target):
                check_range(f"{prefix}.shift_targets[{i}][{k}]", value, -0.25, 0.25)


def DeclareReferenceOutputs(system: LeafSystem, calc):
    """Declares a planner's output ports: its four parts and `references`, all four end to end, each a slice of one
    cache entry computed by calc(context, value) once per time and state (the controller reads all four every tick,
    and each evaluation in Python costs several microseconds on its own). Returns the cache entry."""
    references = system.DeclareCacheEntry(
        description="references",
        value_producer=ValueProducer(allocate=AbstractValue.Make(np.zeros(REFERENCES_SIZE)).Clone, calc=calc),
        prerequisites_of_calc={system.time_ticket(), system.all_state_ticket()},
    )
    for name, size, part in (
        ("support_state", SUPPORT_STATE_SIZE, _SUPPORT),
        ("base_references", BASE_REFERENCE_SIZE, _BASE),
        ("load_transition", LOAD_TRANSITION_SIZE, _TRANSITION),
        ("swing_foot_references", SWING_FOOT_REFERENCE_SIZE, _FEET),
    ):
        system.DeclareVectorOutputPort(
            name,
            size,
            lambda context, output, part=part: output.SetFromVector(references.Eval(context)[part]),
            prerequisites_of_calc={references.ticket()},
        )
    system.DeclareVectorOutputPort(
        "references",
        REFERENCES_SIZE,
        lambda context, output: output.SetFromVector(references.Eval(context)),
        prerequisites_of_calc={references.ticket()},
    )
    return references


def lifted_legs(entry: str) -> tuple[int, ...]:
    """The leg indices (into LEGS, in order) of a lift_legs entry: a leg, or legs joined by "+"."""
    return tuple(sorted(LEGS.index(leg) for leg in str(entry).split("+")))


def MinimumJerkBlend(s: float, duration: float):
    """Minimum-jerk blend b(s) = 10 s^3 - 15 s^4 + 6 s^5 of phase s in [0, 1], and its time derivatives.

    Velocity and acceleration vanish at both ends, so consecutive segments join without a jump in the
    feedforward acceleration (a cosine blend would step the base's acceleration, and with it the contact
    forces, at every segment boundary).
    """
    b = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    db = 30.0 * s * s * (1.0 - s) ** 2 / duration
    ddb = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / duration**2
    return b, db, ddb


@dc.dataclass
class Segment:
    """A phase of a plan: its kind and time, the base's motion, and how the support changes (sets of legs, as
    indices into LEGS: one at a time in the static walk, a diagonal pair in a trot)."""

    kind: str  # "hold", "shift", "circle", "lift", "lower", "hold_lifted", "swing"
    t0: float
    t1: float
    base_from: np.ndarray
    base_to: np.ndarray
    legs: tuple[int, ...] = ()  # the legs out of support (lifted or swinging)
    landed_legs: tuple[int, ...] = ()  # in a shift: the legs that landed just before it
    next_legs: tuple[int, ...] = ()  # in a shift: the legs that lift right after it
    # The base's heading [rad] at the start and end (walks turn it in their shifts).
    yaw_from: float = 0.0
    yaw_to: float = 0.0
    # Its pitch and roll [rad], R = Rz(yaw) Ry(pitch) Rx(roll) (negative pitch: nose up; positive roll: left side
    # up), at the start and end (walks on sloped ground tilt the base to the plane of the feet in their shifts).
    pitch_from: float = 0.0
    pitch_to: float = 0.0
    roll_from: float = 0.0
    roll_to: float = 0.0
    # A swing's clearance [m] (the h of its trajectory); None: the gait's step_height.
    swing_height: float | None = None

    @property
    def leg(self) -> int | None:
        """The one leg out of support (None for none), for a plan that moves one leg at a time."""
        if len(self.legs) > 1:
            raise ValueError(f"this {self.kind} segment has legs {self.legs} out of support; read Segment.legs")
        return self.legs[0] if self.legs else None


class BalancePlan(LeafSystem):
    """Time-indexed support state, base and swing-foot references.

    .. pydrake_system::

        name: BalancePlan
        output_ports:
        - support_state
        - base_references
        - swing_foot_references
        - load_transition
        - references

    `references` is the four others end to end ([support_state; base_references; swing_foot_references;
    load_transition], REFERENCE_PARTS), for a diagram that splits it with one Demultiplexer.
    """

    # What the plan offers a diagram, which asks these rather than the plan's class: whether it is a walk (its
    # footholds, way-points and swings, for WalkMetrics and the trials' logs); its input ports, if any, are `state`
    # (the controller's [q; v], from which it measures the feet) and `velocity_command` (HasInputPort).
    is_walk: bool = False

    def __init__(
        self,
        *,
        config: PlanConfig,
        base_position: np.ndarray,
        foot_positions: np.ndarray,
        foot_normals: np.ndarray | None = None,
    ):
        super().__init__()
        self._config = config
        self._base0 = np.asarray(base_position, dtype=float).copy()
        self._feet0 = np.asarray(foot_positions, dtype=float).reshape(len(LEGS), 3).copy()
        # Feet lift off and land along the surface normal: pressing a foot onto an inclined surface
        # (the stem's flanks) straight down would push it tangentially.
        up = np.array([0.0, 0.0, 1.0])
        self._lift_directions = (
            np.tile(up, (len(LEGS), 1)) if foot_normals is None else np.asarray(foot_normals, dtype=float).copy()
        )
        self.segments = self._make_segments()
        # Segment end times for a binary search: the references are evaluated every controller tick, and a walk
        # has hundreds of segments.
        self._segment_ends = [segment.t1 for segment in self.segments]
        # The four outputs are slices of one cache entry, computed once per time and state: the controller reads
        # all four every tick, and each evaluation in Python costs several microseconds on its own.
        self._references = DeclareReferenceOutputs(self, self._CalcReferences)

    def _make_segments(self) -> list[Segment]:
        c = self._config
        base0 = self._base0
        segments = [Segment("hold", 0.0, c.settle_duration, base0, base0)]
        if c.kind == "stand":
            return segments
        t = c.settle_duration

        def add(kind, duration, base_from, base_to, legs=(), landed_legs=(), next_legs=()):
            nonlocal t
            segments.append(Segment(kind, t, t + duration, base_from, base_to, legs, landed_legs, next_legs))
            t += duration

        if c.circle_radius > 0:
            add("circle", c.circle_duration, base0, base0)
        for k, entry in enumerate(c.lift_legs):
            legs = lifted_legs(entry)
            others = [i for i in range(len(LEGS)) if i not in legs]
            target = base0.copy()
            if c.shift_targets:
                target[:2] = base0[:2] + np.asarray(c.shift_targets[k], dtype=float)
            else:
                target[:2] = self._feet0[others, :2].mean(axis=0)
            add("shift", c.shift_duration, base0, target, next_legs=legs)
            add("lift", c.lift_duration, target, target, legs)
            add("hold_lifted", c.hold_duration, target, target, legs)
            add("lower", c.lift_duration, target, target, legs)
            add("shift", c.shift_duration, target, base0, landed_legs=legs)
        segments.append(Segment("hold", t, np.inf, base0, base0))
        return segments

    def duration(self) -> float:
        """Time at which the sequence is over and the robot stands still again."""
        return self.segments[-1].t0

    def segment_at(self, t: float) -> Segment:
        """The first segment that ends after t (the last one after the end)."""
        return self.segments[min(bisect.bisect_right(self._segment_ends, t), len(self.segments) - 1)]

    def three_leg_intervals(self) -> list[tuple[float, float, str]]:
        """(start, end, legs) of every interval with legs out of support, the legs named as in lift_legs."""
        out = []
        for segment in self.segments:
            if segment.legs:
                name = "+".join(LEGS[leg] for leg in segment.legs)
                if out and out[-1][2] == name and out[-1][1] == segment.t0:
                    out[-1] = (out[-1][0], segment.t1, out[-1][2])
                else:
                    out.append((segment.t0, segment.t1, name))
        return out

    def support_at(self, t: float) -> np.ndarray:
        segment = self.segment_at(t)
        support = np.ones(SUPPORT_STATE_SIZE)
        support[list(segment.legs)] = 0.0
        return support

    def references_at(self, context) -> np.ndarray:
        """[support_state; base_references; swing_foot_references; load_transition] at the context's time."""
        t = context.get_time()
        return np.concatenate(
            [self.support_at(t), self.base_reference_at(t), self.foot_references_at(t), self.load_transition_at(t)]
        )

    def _CalcReferences(self, context, value):
        value.set_value(self.references_at(context))

    def base_reference_at(self, t: float) -> np.ndarray:
        segment = self.segment_at(t)
        if segment.kind == "shift":
            duration = segment.t1 - segment.t0
            b, db, ddb = MinimumJerkBlend((t - segment.t0) / duration, duration)
            delta = segment.base_to - segment.base_from
            return base_reference(segment.base_from + b * delta, db * delta, ddb * delta)
        if segment.kind == "circle":
            return self._circle(t - segment.t0, segment.t1 - segment.t0, segment.base_from)
        return base_reference(segment.base_from)

    def _circle(self, t: float, duration: float, centre_start: np.ndarray) -> np.ndarray:
        # One loop of radius r through the start point, with theta(s) = 2 pi (s - sin(2 pi s) / (2 pi)),
        # so the base starts and ends at rest.
        r = self._config.circle_radius
        s = t / duration
        theta = 2 * np.pi * s - np.sin(2 * np.pi * s)
        dtheta = 2 * np.pi * (1 - np.cos(2 * np.pi * s)) / duration
        ddtheta = (2 * np.pi) ** 2 * np.sin(2 * np.pi * s) / duration**2
        p = centre_start + r * np.array([np.sin(theta), 1 - np.cos(theta), 0.0])
        v = r * np.array([np.cos(theta), np.sin(theta), 0.0]) * dtheta
        a = r * (
            np.array([-np.sin(theta), np.cos(theta), 0.0]) * dtheta**2
            + np.array([np.cos(theta), np.sin(theta), 0.0]) * ddtheta
        )
        return base_reference(p, v, a)

    def foot_references_at(self, t: float) -> np.ndarray:
        references = np.zeros(SWING_FOOT_REFERENCE_SIZE)
        for i in range(len(LEGS)):
            references[foot_reference_slices(i)[0]] = self._feet0[i]
        segment = self.segment_at(t)
        if not segment.legs:
            return references
        height = self._config.lift_height
        duration = segment.t1 - segment.t0
        if segment.kind == "hold_lifted":
            offset, rate, acceleration = height, 0.0, 0.0
        else:
            b, db, ddb = MinimumJerkBlend((t - segment.t0) / duration, duration)
            if segment.kind == "lower":
                # From the lift height down to touchdown_depth below the old foothold.
                span = height + self._config.touchdown_depth
                offset, rate, acceleration = height - span * b, -span * db, -span * ddb
            else:
                offset, rate, acceleration = height * b, height * db, height * ddb
        for leg in segment.legs:
            p_slice, v_slice, a_slice = foot_reference_slices(leg)
            direction = self._lift_directions[leg]
            references[p_slice] = self._feet0[leg] + offset * direction
            if segment.kind != "hold_lifted":
                references[v_slice] = rate * direction
                references[a_slice] = acceleration * direction
        return references

    def load_transition_at(self, t: float) -> np.ndarray:
        segment = self.segment_at(t)
        if segment.kind != "shift":
            return load_transition()
        fraction = (t - segment.t0) / (segment.t1 - segment.t0)
        return load_transition(segment.base_from, segment.base_to, segment.landed_legs, segment.next_legs, fraction)
