"""What the Meshcat view shows and how often, and the view that follows the robot."""

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from hosc.model.naming import NUM_POSITIONS, NUM_VELOCITIES
from hosc.validation import check_range

# What is drawn in the world: the simulation's geometry (Drake's MeshcatVisualizer and ContactVisualizer draw
# under /drake) and Meshcat's own grid and world axes.
WORLD_PATHS = ("/drake", "/Grid", "/Axes")


@dc.dataclass
class VisualizationConfig:
    # Meshcat publish period [s] (also the frame period of an HTML recording).
    publish_period: float = 1.0 / 32.0
    # Draw contact forces as arrows.
    publish_contacts: bool = True
    # Keep the robot in view: the drawn world is shifted under the camera by the base's horizontal travel, so
    # the live view and the recording follow the walk while the camera can still be orbited and zoomed.
    follow_base: bool = True

    def validate(self, prefix: str = "visualization") -> None:
        check_range(f"{prefix}.publish_period", self.publish_period, 0.0, 1.0, low_open=True)


class FollowTheBase(LeafSystem):
    """Shifts the drawn world (WORLD_PATHS) by minus the base's horizontal travel from `base_xy_start`, at each
    publish and into a recording in progress.

    Meshcat's orbit controls keep looking at their target, so moving the camera would turn it back towards
    where the robot was; moving the world instead keeps the robot where the camera looks, the camera stays the
    user's, and the grid moving with the ground shows the walk.

    .. pydrake_system::

        name: FollowTheBase
        input_ports:
        - state
    """

    def __init__(self, meshcat, *, base_xy_start, publish_period: float):
        super().__init__()
        self._meshcat = meshcat
        self._start = np.asarray(base_xy_start, dtype=float).copy()
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._Publish)
        self.DeclareForcedPublishEvent(self._Publish)
        self.DeclareInitializationPublishEvent(self._Publish)

    def _Publish(self, context):
        travel = self._state.Eval(context)[4:6] - self._start
        shift = RigidTransform([-travel[0], -travel[1], 0.0])
        for path in WORLD_PATHS:
            self._meshcat.SetTransform(path, shift, context.get_time())
