"""Loading the StarlETH model (models/starleth/starleth.urdf) into a MultibodyPlant.

Both the simulated plant (diagrams/station.py) and the controller's own model (hosc/model/robot_model.py)
load the robot through AddStarleth, so they agree on names, frames and the foot points.
"""

from importlib import resources

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex

from hosc.model.naming import FEET, LEGS

STARLETH_URL = "package://hosc/starleth/starleth.urdf"
# Foot sphere centre in the shank frame [m]; the paper models StarlETH's feet as points, and the
# controller uses the sphere centre as that point (the 15 mm sphere rolls very little).
FOOT_IN_SHANK = np.array([0.0, 0.0, -0.20])
FOOT_RADIUS = 0.015  # m


def PackageXmlPath() -> str:
    return str(resources.files("hosc.models").joinpath("package.xml"))


def MakeParser(plant, scene_graph=None) -> Parser:
    """A Parser that resolves package://hosc/... to the installed models folder."""
    parser = Parser(plant, scene_graph) if scene_graph is not None else Parser(plant)
    parser.package_map().AddPackageXml(PackageXmlPath())
    return parser


def AddStarleth(plant, parser: Parser | None = None) -> ModelInstanceIndex:
    """Adds StarlETH and a frame `{leg}_FOOT` at each foot point; call before Finalize()."""
    parser = parser or MakeParser(plant)
    (model,) = parser.AddModels(url=STARLETH_URL)
    for leg, foot in zip(LEGS, FEET, strict=True):
        shank = plant.GetFrameByName(f"{leg}_SHANK", model)
        plant.AddFrame(FixedOffsetFrame(foot, shank, RigidTransform(FOOT_IN_SHANK), model))
    return model
