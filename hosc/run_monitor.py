"""Watches a run: posture extremes, foot slip during stance, and the fall condition that ends it."""

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import EventStatus, LeafSystem

from hosc.naming import FEET, NUM_POSITIONS, NUM_VELOCITIES
from hosc.references import BASE_REFERENCE_SIZE
from hosc.scenario import FallConfig

# Contacts pressing less than this [N] (a foot grazing the ground) are left out of friction_ratio_max.
MIN_NORMAL_FORCE_FOR_RATIO = 2.0


class RunMonitor(LeafSystem):
    """Records the figures of hosc's metrics JSON from ground truth and stops the run on a fall.

    .. pydrake_system::

        name: RunMonitor
        input_ports:
        - state
        - contact_results

    At every sample (by default every 4 ms, 250 Hz): base height, roll and pitch extremes;
    for each foot in contact, the distance it has slid on the terrain since its contact began
    (`foot_slip_max_m`, the integral of the sliding speed in the simulator's contact results), and the largest
    tangential-to-normal force ratio of a foot contact (`friction_ratio_max`). A fall
    (base below its initial height by more than fall.max_base_drop, or tilted past fall.max_tilt_deg)
    returns ReachedTermination, which ends the simulation.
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
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Sample)
        self._foot_bodies = {plant.GetFrameByName(foot).body().index(): i for i, foot in enumerate(FEET)}
        self._slide = [0.0] * len(FEET)  # sliding distance in the current stance phase [m]
        self._period = period
        self.base_height_min_m = np.inf
        self.roll_max_deg = 0.0
        self.pitch_max_deg = 0.0
        self.foot_slip_max_m = 0.0
        self.friction_ratio_max = 0.0
        self._base_error_squares = []
        self.fell = False
        self.fall_reason = ""
        self.last_time = 0.0

    def _foot_slip_speeds(self, contact_results) -> dict[int, float]:
        """Sliding speed at the contact of each foot that touches the terrain; updates friction_ratio_max."""
        speeds = {}
        for i in range(contact_results.num_point_pair_contacts()):
            info = contact_results.point_pair_contact_info(i)
            for body in (info.bodyA_index(), info.bodyB_index()):
                if body in self._foot_bodies:
                    speeds[self._foot_bodies[body]] = info.slip_speed()
                    f = info.contact_force()
                    n = info.point_pair().nhat_BA_W
                    f_n = abs(f @ n)
                    if f_n > MIN_NORMAL_FORCE_FOR_RATIO:
                        ratio = np.linalg.norm(f - (f @ n) * n) / f_n
                        self.friction_ratio_max = max(self.friction_ratio_max, float(ratio))
        return speeds

    def _Sample(self, context):
        x = self._state.Eval(context)
        q = x[:NUM_POSITIONS]
        self.last_time = context.get_time()
        quaternion = Quaternion(q[:4] / np.linalg.norm(q[:4]))
        rpy = np.rad2deg(RollPitchYaw(quaternion).vector())
        z = q[6]
        self.base_height_min_m = min(self.base_height_min_m, z)
        self.roll_max_deg = max(self.roll_max_deg, abs(rpy[0]))
        self.pitch_max_deg = max(self.pitch_max_deg, abs(rpy[1]))

        if self._base_references is not None:
            error = self._base_references.Eval(context)[:3] - q[4:7]
            self._base_error_squares.append(float(error @ error))

        # Slip is the distance a foot slides on the terrain within one stance phase: the integral of the
        # simulator's tangential sliding speed at its contact. A rolling foot sphere does not slide.
        speeds = self._foot_slip_speeds(self._contacts.Eval(context))
        for i in range(len(FEET)):
            if i not in speeds:
                self._slide[i] = 0.0
                continue
            self._slide[i] += speeds[i] * self._period
            self.foot_slip_max_m = max(self.foot_slip_max_m, self._slide[i])

        if z < self._initial_base_height - self._fall.max_base_drop:
            self.fell = True
            self.fall_reason = (
                f"base height {z:.3f} m is more than {self._fall.max_base_drop} m below its "
                f"initial {self._initial_base_height:.3f} m"
            )
        elif max(abs(rpy[0]), abs(rpy[1])) > self._fall.max_tilt_deg:
            self.fell = True
            self.fall_reason = f"base tilted past {self._fall.max_tilt_deg} deg (roll, pitch {rpy[:2]})"
        if self.fell:
            return EventStatus.ReachedTermination(self, f"fell: {self.fall_reason}")
        return EventStatus.Succeeded()

    def metrics(self) -> dict:
        return {
            "fell": self.fell,
            "base_height_min_m": float(self.base_height_min_m),
            "roll_max_deg": float(self.roll_max_deg),
            "pitch_max_deg": float(self.pitch_max_deg),
            "foot_slip_max_m": float(self.foot_slip_max_m),
            "friction_ratio_max": float(self.friction_ratio_max),
            **({"fall_reason": self.fall_reason} if self.fell else {}),
            **(
                {"base_pos_rms_error_m": float(np.sqrt(np.mean(self._base_error_squares)))}
                if self._base_error_squares
                else {}
            ),
        }
