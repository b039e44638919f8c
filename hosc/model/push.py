"""A push on the robot's base: a constant force in the world for a while, as a disturbance of a run."""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from hosc.validation import check_range

MAX_PUSH_FORCE = 200.0  # N, about the robot's weight: beyond it a push is a throw


@dc.dataclass
class PushConfig:
    # Force on the base's origin, in the world frame [N] (all zero: no push), from `start` [s] for `duration` [s].
    force: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    start: float = 1.0
    duration: float = 0.2

    def validate(self, prefix: str = "push") -> None:
        if len(self.force) != 3:
            raise ValueError(f"{prefix}.force={self.force!r} must be (x, y, z) [N]")
        magnitude = float(np.linalg.norm(self.force))
        if not magnitude <= MAX_PUSH_FORCE:
            raise ValueError(
                f"{prefix}.force={self.force!r} is out of range; allowed: |{prefix}.force| <= {MAX_PUSH_FORCE} N"
            )
        check_range(f"{prefix}.start", self.start, 0.0, 1e6)
        check_range(f"{prefix}.duration", self.duration, 0.0, 10.0)

    def active(self) -> bool:
        return any(value != 0.0 for value in self.force) and self.duration > 0.0


class BasePush(LeafSystem):
    """The push as the plant's externally applied spatial force on the base body: `force` at the body origin
    while start <= t < start + duration, nothing otherwise (a function of the context's time only).

    .. pydrake_system::

        name: BasePush
        output_ports:
        - spatial_forces
    """

    def __init__(self, body_index, config: PushConfig):
        super().__init__()
        self._config = config
        self._push = ExternallyAppliedSpatialForce()
        self._push.body_index = body_index
        self._push.p_BoBq_B = np.zeros(3)
        self._push.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(config.force, dtype=float))
        self._none = ExternallyAppliedSpatialForce()
        self._none.body_index = body_index
        self._none.F_Bq_W = SpatialForce(np.zeros(3), np.zeros(3))
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._Calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _Calc(self, context, output):
        t, c = context.get_time(), self._config
        output.set_value([self._push if c.start <= t < c.start + c.duration else self._none])
