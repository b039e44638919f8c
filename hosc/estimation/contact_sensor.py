"""Foot contact flags from the simulator's contact forces (a force threshold, like a foot-pad switch)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

from hosc.model.naming import FEET


class FootContactSensor(LeafSystem):
    """1.0 for each foot (LEGS order) pressing on the terrain with more than `threshold` newtons.

    .. pydrake_system::

        name: FootContactSensor
        input_ports:
        - contact_results
        output_ports:
        - foot_contact
    """

    def __init__(self, plant, *, threshold: float = 0.5):
        super().__init__()
        if not threshold >= 0:
            raise ValueError(f"threshold={threshold!r} is out of range; allowed: threshold >= 0")
        self._threshold = threshold
        # Keyed by ints: hashing Drake's BodyIndex costs microseconds.
        self._foot_bodies = {int(plant.GetFrameByName(foot).body().index()): i for i, foot in enumerate(FEET)}
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("foot_contact", len(FEET), self._Calc)

    def _Calc(self, context, output):
        flags = np.zeros(len(FEET))
        results = self._contacts.Eval(context)
        feet = self._foot_bodies
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            # The force is only read for a foot not yet known to be in contact (each pybind call costs about a
            # microsecond, and this runs at every plant step).
            leg_a, leg_b = feet.get(int(info.bodyA_index()), -1), feet.get(int(info.bodyB_index()), -1)
            if (leg_a < 0 or flags[leg_a]) and (leg_b < 0 or flags[leg_b]):
                continue
            if abs(float(info.contact_force() @ info.point_pair().nhat_BA_W)) > self._threshold:
                for leg in (leg_a, leg_b):
                    if leg >= 0:
                        flags[leg] = 1.0
        output.SetFromVector(flags)
