"""Watches a run: posture extremes, foot slip during stance, and the fall condition that ends it."""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import EventStatus, LeafSystem

from hosc.model.naming import FEET, NUM_POSITIONS, NUM_VELOCITIES
from hosc.planning.references import BASE_REFERENCE_SIZE
from hosc.validation import check_range


@dc.dataclass
class FallConfig:
    # The run ends as a fall when the base drops this far below its initial height [m] ...
    max_base_drop: float = 0.15
    # ... or when the base tilts (roll or pitch) past this angle [deg].
    max_tilt_deg: float = 45.0

    def validate(self, prefix: str = "fall") -> None:
        check_range(f"{prefix}.max_base_drop", self.max_base_drop, 0.0, 1.0, low_open=True)
        check_range(f"{prefix}.max_tilt_deg", self.max_tilt_deg, 0.0, 180.0, low_open=True)


def RollPitchDegrees(w: float, x: float, y: float, z: float) -> tuple[float, float]:
    """Roll and pitch [deg] of the quaternion (w, x, y, z), not necessarily of unit norm, in Drake's RollPitchYaw
    convention (R = Rz(yaw) Ry(pitch) Rx(roll)): from the rotation matrix's last row and first column, as
    RollPitchYaw(Quaternion) (tested against it). In floats: at the monitor's 250 Hz, building the two pydrake
    objects cost about 26 us of its 88 us sample."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    r20, r21, r22 = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    r00, r10 = 1.0 - s * (y * y + z * z), s * (x * y + w * z)
    return math.degrees(math.atan2(r21, r22)), math.degrees(math.atan2(-r20, math.hypot(r00, r10)))


# Contacts pressing less than this [N] (a foot grazing the ground) are left out of friction_ratio_max.
MIN_NORMAL_FORCE_FOR_RATIO = 2.0
# Contacts pressing at least this [N] carry load the controller distributes, and friction_ratio_loaded_max reads
# only them: a position-controlled swing foot's touchdown presses with a few newtons (2-8 N on FlatWalk's, in the
# first 25 ms) before the controller loads it, and its friction ratio is the impact's (up to the contact's friction
# coefficient whatever the controller commands), not the force distribution's. 10 N is 4 % of the robot's weight.
LOADED_NORMAL_FORCE = 10.0


# The monitor's state vector: the sliding distance of each foot in its current stance phase [m], the figures of
# the metrics, the sum and count of squared base errors, and the fall: whether, why (_DROP or _TILT) and the base
# height [m], roll and pitch [deg] when it happened.
_SLIDE = slice(0, len(FEET))
(
    _HEIGHT_MIN,
    _ROLL_MAX,
    _PITCH_MAX,
    _SLIP_MAX,
    _RATIO_MAX,
    _ERROR_SQUARES,
    _ERROR_COUNT,
    _FELL,
    _FALL_KIND,
    _FALL_Z,
    _FALL_ROLL,
    _FALL_PITCH,
) = range(len(FEET), len(FEET) + 12)
_DROP, _TILT = 1.0, 2.0

# A foot that leaves the ground for less than this [s] bounced; it did not swing. hosc's swings last 0.19-0.32 s in
# the trot (gait.trot at 0.8-0.47 s cycles) and longer in the walk.
MIN_AIR_TIME = 0.03

# The gait's timing, after the figures: per foot, the time of its last sample in contact [s], the touchdown that
# began its current stance [s] (-1: none yet; the stance the run starts in is not counted), the distance it has slid
# in that stance [m], the plan's support at the last sample, whether a planned swing awaits its touchdowns, and the
# planned and the actual touchdown of that swing [s] (-1: not yet); then over the completed stances their total
# duration, the total of their cycles (touchdown to the next touchdown of the same foot) [s], their number and the
# total of their slides [m]; over the planned swings the sum of the touchdown timing errors, of their squares, the
# largest in magnitude [s] and their number; the contacts a foot regained in a stance of the plan.
_GAIT = len(FEET) + 12
(_LAST_CONTACT, _STANCE_START, _STANCE_SLIDE, _PLANNED, _OPEN, _T_PLANNED, _T_ACTUAL) = (
    slice(_GAIT + k * len(FEET), _GAIT + (k + 1) * len(FEET)) for k in range(7)
)
(
    _STANCE_SUM,
    _CYCLE_SUM,
    _STANCES,
    _SLIDE_SUM,
    _TIMING_SUM,
    _TIMING_SQUARES,
    _TIMING_MAX,
    _TIMINGS,
    _LOSSES,
) = range(_GAIT + 7 * len(FEET), _GAIT + 7 * len(FEET) + 9)
# Last, the largest friction ratio of a loaded contact (LOADED_NORMAL_FORCE).
_LOADED_RATIO_MAX = _GAIT + 7 * len(FEET) + 9
_STATE_SIZE = _LOADED_RATIO_MAX + 1


def InitialFigures() -> np.ndarray:
    """The monitor's state at the start of a run (the robot standing on its feet, as the plan has them)."""
    m = np.zeros(_STATE_SIZE)
    m[_HEIGHT_MIN] = np.inf
    m[_STANCE_START] = -1.0
    m[_PLANNED] = 1.0
    m[_T_PLANNED] = m[_T_ACTUAL] = -1.0
    return m


def GaitTimingSample(m: np.ndarray, t: float, slide_speeds: dict, planned, period: float) -> None:
    """Updates the gait timing in the monitor's state m (in place) with a sample at time t: slide_speeds the sliding
    speed of each foot in contact (by index into FEET), planned the plan's support state (None: no plan).

    A touchdown is a foot's first sample in contact after at least MIN_AIR_TIME without; it completes the stance
    the foot's last touchdown began, whose duration runs to the foot's last sample in contact before it. Given the
    plan, only the first such contact after the plan lifted the foot is its touchdown: one after that (the foot
    bounced, or lost its ground in the stance) is a contact regained in the same stance, and counted. A
    touchdown's timing error is its time less the plan's touchdown of the same swing (the support state turning
    from swing to support after the swing began), positive when late; the monitor's sampling period is its
    resolution."""
    for i in range(len(FEET)):
        # The foot's entries (plain offsets: this runs at 250 Hz, and slicing costs more than the arithmetic).
        last, start, slide, was, open_, t_planned, t_actual = (
            part.start + i
            for part in (_LAST_CONTACT, _STANCE_START, _STANCE_SLIDE, _PLANNED, _OPEN, _T_PLANNED, _T_ACTUAL)
        )
        if planned is not None:
            support = float(planned[i]) > 0.5
            if m[was] > 0.5 and not support:  # the plan lifts the foot: a swing starts, its touchdowns to come
                m[open_], m[t_planned], m[t_actual] = 1.0, -1.0, -1.0
            elif support and m[was] <= 0.5 and m[open_] and m[t_planned] < 0:
                m[t_planned] = t
            m[was] = 1.0 if support else 0.0
        if i in slide_speeds:
            if t - m[last] >= MIN_AIR_TIME - 1e-9:
                if planned is None or (m[open_] and m[t_actual] < 0):  # a touchdown
                    if m[start] >= 0:
                        m[_STANCE_SUM] += m[last] - m[start]
                        m[_CYCLE_SUM] += t - m[start]
                        m[_STANCES] += 1
                        m[_SLIDE_SUM] += m[slide]
                    m[start], m[slide] = t, 0.0
                    if m[open_]:
                        m[t_actual] = t
                else:  # a contact regained in the plan's stance
                    m[_LOSSES] += 1
            m[last] = t
            m[slide] += slide_speeds[i] * period
        # The swing's timing, once both its touchdowns have come (in either order).
        if m[open_] and m[t_planned] >= 0 and m[t_actual] >= 0:
            error = m[t_actual] - m[t_planned]
            m[_TIMING_SUM] += error
            m[_TIMING_SQUARES] += error * error
            m[_TIMING_MAX] = max(m[_TIMING_MAX], abs(error))
            m[_TIMINGS] += 1
            m[open_] = 0.0


def GaitTimingMetrics(m: np.ndarray) -> dict:
    """The gait's figures (docs/reference.md) from the monitor's state m: None where nothing was counted."""
    stances, timings = int(m[_STANCES]), int(m[_TIMINGS])
    return {
        "stances_completed": stances,
        "duty_factor": float(m[_STANCE_SUM] / m[_CYCLE_SUM]) if stances else None,
        "gait_cycle_mean_s": float(m[_CYCLE_SUM] / stances) if stances else None,
        "foot_slip_mean_m": float(m[_SLIDE_SUM] / stances) if stances else None,
        "touchdowns_timed": timings,
        "touchdown_timing_mean_error_s": float(m[_TIMING_SUM] / timings) if timings else None,
        "touchdown_timing_rms_error_s": float(math.sqrt(m[_TIMING_SQUARES] / timings)) if timings else None,
        "touchdown_timing_max_error_s": float(m[_TIMING_MAX]) if timings else None,
        "stance_contacts_regained": int(m[_LOSSES]),
    }


class RunMonitor(LeafSystem):
    """Records the figures of hosc's metrics JSON from ground truth and stops the run on a fall.

    .. pydrake_system::

        name: RunMonitor
        input_ports:
        - state
        - contact_results
        - base_references (optional)
        - support_state (optional)

    At every sample (by default every 4 ms, 250 Hz): base height, roll and pitch extremes;
    for each foot in contact, the distance it has slid on the terrain since its contact began
    (`foot_slip_max_m`, the integral of the sliding speed in the simulator's contact results), and the largest
    tangential-to-normal force ratio of a foot contact (`friction_ratio_max`, and `friction_ratio_loaded_max` over
    the contacts that carry load, LOADED_NORMAL_FORCE); the gait's timing (GaitTimingSample:
    the stances' duty factor and cycle, the slide per stance and, given the plan's support_state, the touchdowns'
    timing against it). A fall
    (base below its initial height by more than fall.max_base_drop, or tilted past fall.max_tilt_deg)
    returns ReachedTermination, which ends the simulation. The figures are discrete state of the Context;
    `Metrics(context)` reads them.
    """

    def __init__(
        self,
        *,
        plant,
        fall: FallConfig,
        initial_base_height: float,
        with_base_references: bool = False,
        with_support_state: bool = False,
        period: float = 0.004,
    ):
        super().__init__()
        self._fall = fall
        self._initial_base_height = initial_base_height
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._base_references = (
            self.DeclareVectorInputPort("base_references", BASE_REFERENCE_SIZE) if with_base_references else None
        )
        self._support_state = self.DeclareVectorInputPort("support_state", len(FEET)) if with_support_state else None
        self._figures = self.DeclareDiscreteState(InitialFigures())
        self._figures_int = int(self._figures)  # a plain int: Drake's typed index costs about 1.5 us per access
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Sample)
        self._foot_bodies = {int(plant.GetFrameByName(foot).body().index()): i for i, foot in enumerate(FEET)}
        self._period = period

    def _foot_contacts(self, contact_results) -> tuple[dict[int, float], float, float]:
        """Sliding speed at the contact of each foot that touches the terrain, the largest friction ratio of a
        contact pressing more than MIN_NORMAL_FORCE_FOR_RATIO and that of one pressing at least
        LOADED_NORMAL_FORCE."""
        speeds, ratio_max, loaded_max = {}, 0.0, 0.0
        feet = self._foot_bodies
        for i in range(contact_results.num_point_pair_contacts()):
            info = contact_results.point_pair_contact_info(i)
            # Keyed by ints: hashing Drake's BodyIndex costs microseconds.
            leg_a, leg_b = feet.get(int(info.bodyA_index())), feet.get(int(info.bodyB_index()))
            if leg_a is None and leg_b is None:
                continue
            slip = info.slip_speed()
            # Float arithmetic on the 3-vectors: numpy's per-call overhead would dominate (this runs at 250 Hz).
            fx, fy, fz = info.contact_force().tolist()
            nx, ny, nz = info.point_pair().nhat_BA_W.tolist()
            f_dot_n = fx * nx + fy * ny + fz * nz
            f_n = abs(f_dot_n)
            if f_n > MIN_NORMAL_FORCE_FOR_RATIO:
                tx, ty, tz = fx - f_dot_n * nx, fy - f_dot_n * ny, fz - f_dot_n * nz
                ratio = math.sqrt(tx * tx + ty * ty + tz * tz) / f_n
                ratio_max = max(ratio_max, ratio)
                if f_n >= LOADED_NORMAL_FORCE:
                    loaded_max = max(loaded_max, ratio)
            for leg in (leg_a, leg_b):
                if leg is not None:
                    speeds[leg] = slip
        return speeds, ratio_max, loaded_max

    def _Sample(self, context, discrete_state):
        m = context.get_discrete_state(self._figures_int).value().copy()
        if m[_FELL]:
            return EventStatus.ReachedTermination(self, f"fell: {self._fall_reason(m)}")
        x = self._state.Eval(context)
        q = x[:NUM_POSITIONS]
        w, qx, qy, qz, _, _, z = q[:7].tolist()
        roll, pitch = RollPitchDegrees(w, qx, qy, qz)
        m[_HEIGHT_MIN] = min(m[_HEIGHT_MIN], z)
        m[_ROLL_MAX] = max(m[_ROLL_MAX], abs(roll))
        m[_PITCH_MAX] = max(m[_PITCH_MAX], abs(pitch))

        if self._base_references is not None:
            ex, ey, ez = (self._base_references.Eval(context)[:3] - q[4:7]).tolist()
            m[_ERROR_SQUARES] += ex * ex + ey * ey + ez * ez
            m[_ERROR_COUNT] += 1

        # Slip is the distance a foot slides on the terrain within one stance phase: the integral of the
        # simulator's tangential sliding speed at its contact. A rolling foot sphere does not slide.
        speeds, ratio_max, loaded_max = self._foot_contacts(self._contacts.Eval(context))
        m[_RATIO_MAX] = max(m[_RATIO_MAX], ratio_max)
        m[_LOADED_RATIO_MAX] = max(m[_LOADED_RATIO_MAX], loaded_max)
        slide = m[_SLIDE]
        for i in range(len(FEET)):
            if i not in speeds:
                slide[i] = 0.0
                continue
            slide[i] += speeds[i] * self._period
            m[_SLIP_MAX] = max(m[_SLIP_MAX], slide[i])
        m[_SLIDE] = slide
        planned = self._support_state.Eval(context) if self._support_state is not None else None
        GaitTimingSample(m, context.get_time(), speeds, planned, self._period)

        if z < self._initial_base_height - self._fall.max_base_drop:
            m[_FELL], m[_FALL_KIND] = 1.0, _DROP
        elif max(abs(roll), abs(pitch)) > self._fall.max_tilt_deg:
            m[_FELL], m[_FALL_KIND] = 1.0, _TILT
        if m[_FELL]:
            m[_FALL_Z], m[_FALL_ROLL], m[_FALL_PITCH] = z, roll, pitch
        discrete_state.set_value(self._figures_int, m)
        if m[_FELL]:
            return EventStatus.ReachedTermination(self, f"fell: {self._fall_reason(m)}")
        return EventStatus.Succeeded()

    def _fall_reason(self, m: np.ndarray) -> str:
        if m[_FALL_KIND] == _DROP:
            return (
                f"base height {m[_FALL_Z]:.3f} m is more than {self._fall.max_base_drop} m below its "
                f"initial {self._initial_base_height:.3f} m"
            )
        rpy = np.array([m[_FALL_ROLL], m[_FALL_PITCH]])
        return f"base tilted past {self._fall.max_tilt_deg} deg (roll, pitch {rpy})"

    def Metrics(self, context) -> dict:
        """The run's figures in this (the monitor's own) context."""
        m = context.get_discrete_state(self._figures).value()
        fell = bool(m[_FELL])
        return {
            "fell": fell,
            "base_height_min_m": float(m[_HEIGHT_MIN]),
            "roll_max_deg": float(m[_ROLL_MAX]),
            "pitch_max_deg": float(m[_PITCH_MAX]),
            "foot_slip_max_m": float(m[_SLIP_MAX]),
            "friction_ratio_max": float(m[_RATIO_MAX]),
            "friction_ratio_loaded_max": float(m[_LOADED_RATIO_MAX]),
            **GaitTimingMetrics(m),
            **({"fall_reason": self._fall_reason(m)} if fell else {}),
            **(
                {"base_pos_rms_error_m": float(np.sqrt(m[_ERROR_SQUARES] / m[_ERROR_COUNT]))}
                if m[_ERROR_COUNT] > 0
                else {}
            ),
        }
