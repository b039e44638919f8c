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
from hosc.terrain import Terrain


class RunMonitor(LeafSystem):
    """Records the figures of hosc's metrics JSON from ground truth and stops the run on a fall.

    .. pydrake_system::

        name: RunMonitor
        input_ports:
        - state
        - contact_results

    At every sample: base height, roll and pitch extremes; for each foot in contact, its tangential
    displacement (about the terrain normal) from where its contact began (`foot_slip_max_m`). A fall
    (base below its initial height by more than fall.max_base_drop, or tilted past fall.max_tilt_deg)
    returns ReachedTermination, which ends the simulation.
    """

    def __init__(
        self,
        *,
        plant,
        terrain: Terrain,
        fall: FallConfig,
        initial_base_height: float,
        with_base_references: bool = False,
        period: float = 0.005,
    ):
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._terrain = terrain
        self._fall = fall
        self._initial_base_height = initial_base_height
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        self._base_references = (
            self.DeclareVectorInputPort("base_references", BASE_REFERENCE_SIZE)
            if with_base_references
            else None
        )
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Sample)
        self._foot_frames = [plant.GetFrameByName(foot) for foot in FEET]
        self._foot_bodies = {frame.body().index(): i for i, frame in enumerate(self._foot_frames)}
        self._touchdown = [None] * len(FEET)
        self.base_height_min_m = np.inf
        self.roll_max_deg = 0.0
        self.pitch_max_deg = 0.0
        self.foot_slip_max_m = 0.0
        self._base_error_squares = []
        self.fell = False
        self.fall_reason = ""
        self.last_time = 0.0

    def _feet_in_contact(self, contact_results) -> set[int]:
        feet = set()
        for i in range(contact_results.num_point_pair_contacts()):
            info = contact_results.point_pair_contact_info(i)
            for body in (info.bodyA_index(), info.bodyB_index()):
                if body in self._foot_bodies:
                    feet.add(self._foot_bodies[body])
        return feet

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

        self._plant.SetPositions(self._plant_context, q)
        in_contact = self._feet_in_contact(self._contacts.Eval(context))
        world = self._plant.world_frame()
        for i, frame in enumerate(self._foot_frames):
            if i not in in_contact:
                self._touchdown[i] = None
                continue
            p = self._plant.CalcPointsPositions(self._plant_context, frame, np.zeros(3), world)
            p = p.ravel()
            if self._touchdown[i] is None:
                self._touchdown[i] = p
                continue
            _, n = self._terrain.closest_point(p)
            d = p - self._touchdown[i]
            self.foot_slip_max_m = max(self.foot_slip_max_m, np.linalg.norm(d - (d @ n) * n))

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
            **({"fall_reason": self.fall_reason} if self.fell else {}),
            **(
                {"base_pos_rms_error_m": float(np.sqrt(np.mean(self._base_error_squares)))}
                if self._base_error_squares
                else {}
            ),
        }
