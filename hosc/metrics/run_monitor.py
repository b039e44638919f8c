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
_STATE_SIZE = len(FEET) + 12
_DROP, _TILT = 1.0, 2.0


class RunMonitor(LeafSystem):
    """Records the figures of hosc's metrics JSON from ground truth and stops the run on a fall.

    .. pydrake_system::

        name: RunMonitor
        input_ports:
        - state
        - contact_results
        - base_references (optional)

    At every sample (by default every 4 ms, 250 Hz): base height, roll and pitch extremes;
    for each foot in contact, the distance it has slid on the terrain since its contact began
    (`foot_slip_max_m`, the integral of the sliding speed in the simulator's contact results), and the largest
    tangential-to-normal force ratio of a foot contact (`friction_ratio_max`). A fall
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
        initial = np.zeros(_STATE_SIZE)
        initial[_HEIGHT_MIN] = np.inf
        self._figures = self.DeclareDiscreteState(initial)
        self._figures_int = int(self._figures)  # a plain int: Drake's typed index costs about 1.5 us per access
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Sample)
        self._foot_bodies = {int(plant.GetFrameByName(foot).body().index()): i for i, foot in enumerate(FEET)}
        self._period = period

    def _foot_contacts(self, contact_results) -> tuple[dict[int, float], float]:
        """Sliding speed at the contact of each foot that touches the terrain, and the largest friction ratio."""
        speeds, ratio_max = {}, 0.0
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
                ratio_max = max(ratio_max, math.sqrt(tx * tx + ty * ty + tz * tz) / f_n)
            for leg in (leg_a, leg_b):
                if leg is not None:
                    speeds[leg] = slip
        return speeds, ratio_max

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
        speeds, ratio_max = self._foot_contacts(self._contacts.Eval(context))
        m[_RATIO_MAX] = max(m[_RATIO_MAX], ratio_max)
        slide = m[_SLIDE]
        for i in range(len(FEET)):
            if i not in speeds:
                slide[i] = 0.0
                continue
            slide[i] += speeds[i] * self._period
            m[_SLIP_MAX] = max(m[_SLIP_MAX], slide[i])
        m[_SLIDE] = slide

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
            **({"fall_reason": self._fall_reason(m)} if fell else {}),
            **(
                {"base_pos_rms_error_m": float(np.sqrt(m[_ERROR_SQUARES] / m[_ERROR_COUNT]))}
                if m[_ERROR_COUNT] > 0
                else {}
            ),
        }
