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


# The sliders of MeshcatVelocitySliders: name, unit, and the command's entry (forward, lateral, yaw rate).
VELOCITY_SLIDERS = (("forward speed", "m/s"), ("lateral speed", "m/s"), ("yaw rate", "rad/s"))
SLIDER_STEP = 0.001  # the sliders' resolution [m/s, rad/s]; Meshcat rounds a value to it, counted from the minimum


class MeshcatVelocitySliders(LeafSystem):
    """Three sliders in the Meshcat page that command the walk: forward and lateral speed and yaw rate.

    The sliders are read every `period` into this system's state, which the `velocity_command` output holds
    (sample and hold, as a drive's command input is sampled): the run then depends on what the user does in the
    browser, and on nothing else. The planner takes a new command at each touchdown and keeps it within the
    gait's limits.

    .. pydrake_system::

        name: MeshcatVelocitySliders
        output_ports:
        - velocity_command
    """

    def __init__(self, meshcat, *, initial: np.ndarray, limits: np.ndarray, period: float = 0.05):
        """initial: the command before the sliders move (3); limits: each slider's largest magnitude (3)."""
        super().__init__()
        self._meshcat = meshcat
        self._names = [f"{name} [{unit}]" for name, unit in VELOCITY_SLIDERS]
        for name, value, limit in zip(self._names, initial, limits, strict=True):
            meshcat.AddSlider(name, -float(limit), float(limit), SLIDER_STEP, float(value))
        self._command = self.DeclareDiscreteState(np.asarray(initial, dtype=float))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Sample)
        self.DeclareStateOutputPort("velocity_command", self._command)

    def _Sample(self, context, discrete_state):
        discrete_state.set_value(self._command, [self._meshcat.GetSliderValue(name) for name in self._names])
