"""The terrain: flat ground or a tree stem, as simulation geometry and as the controller's terrain model.

The paper assumes the surface normals at the feet are known (Sec. VI-B, VII-D1). `Terrain` answers the
height, surface normal and closest-point queries the controller and the planner need, from the same
parameters that shape the simulated geometry (models/scenes/*.sdf), so the two cannot disagree.
"""

import dataclasses as dc
import math
import xml.etree.ElementTree as ElementTree
from importlib import resources

import numpy as np
from pydrake.geometry import ProximityProperties, RoleAssign
from pydrake.multibody.plant import CoulombFriction

from hosc.validation import check_choice, check_range

TERRAIN_KINDS = ("flat", "stem")


@dc.dataclass
class TerrainConfig:
    # `flat`: level ground with its surface at z = 0. `stem`: a horizontal cylinder (a tree stem)
    # along the world x axis with its top line at z = 0 (Hutter 2012, Fig. 3 and Sec. VIII-C).
    kind: str = "flat"
    # Coulomb friction coefficient mu of the terrain; the feet carry the same value, so that Drake's
    # combination 2 mu_1 mu_2 / (mu_1 + mu_2) gives exactly this coefficient.
    friction: float = 0.8
    # Radius of the tree stem [m]. The default puts feet at the nominal lateral stance (0.185 m from
    # the axis plane) on a surface inclined about 40 degrees.
    stem_radius: float = 0.27

    def validate(self, prefix: str = "terrain") -> None:
        check_choice(f"{prefix}.kind", self.kind, TERRAIN_KINDS)
        check_range(f"{prefix}.friction", self.friction, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.stem_radius", self.stem_radius, 0.2, 5.0)


_SCENE_FILES = {"flat": "flat_ground.sdf", "stem": "tree_stem.sdf"}
_UP = np.array([0.0, 0.0, 1.0])
_UPS = np.tile(_UP, (8, 1))


class Terrain:
    """Height, normal and closest-point queries of the scenario's terrain.

    Flat ground is the plane z = 0. The tree stem is a cylinder of radius R along the world x axis,
    with its axis at (y, z) = (0, -R), so its top line is at z = 0 like the flat ground.
    """

    def __init__(self, config: TerrainConfig):
        self.config = config
        self.kind = config.kind
        self.radius = config.stem_radius

    def height(self, x: float, y: float) -> float:
        """Surface height [m] at (x, y); -inf beside the stem."""
        if self.kind == "flat":
            return 0.0
        if abs(y) >= self.radius:
            return -np.inf
        return -self.radius + np.sqrt(self.radius**2 - y * y)

    def normal(self, x: float, y: float) -> np.ndarray:
        """Outward unit surface normal at the surface point above (x, y)."""
        if self.kind == "flat":
            return _UP.copy()
        z = self.height(x, y)
        n = np.array([0.0, y, z + self.radius])
        return n / np.linalg.norm(n)

    def closest_point(self, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The surface point closest to p_W and the outward normal there."""
        p_W = np.asarray(p_W, dtype=float)
        if self.kind == "flat":
            return np.array([p_W[0], p_W[1], 0.0]), _UP.copy()
        radial = np.array([0.0, p_W[1], p_W[2] + self.radius])
        n = radial / np.linalg.norm(radial)
        return np.array([p_W[0], 0.0, -self.radius]) + self.radius * n, n

    def normals_at(self, points_W: np.ndarray) -> np.ndarray:
        """Outward normals at the surface points closest to each row of points_W (k x 3)."""
        points = np.asarray(points_W, dtype=float).reshape(-1, 3)
        if self.kind == "flat":
            return _UPS[: len(points)].copy() if len(points) <= len(_UPS) else np.tile(_UP, (len(points), 1))
        # Float arithmetic per point: numpy's per-call overhead dominates for a handful of feet.
        out = np.zeros((len(points), 3))
        for k, (_, y, z) in enumerate(points.tolist()):
            dz = z + self.radius
            norm = math.hypot(y, dz)
            out[k, 1], out[k, 2] = y / norm, dz / norm
        return out

    def signed_distance(self, p_W: np.ndarray) -> float:
        """Distance of p_W from the surface [m], negative inside the terrain."""
        p_W = np.asarray(p_W, dtype=float)
        if self.kind == "flat":
            return float(p_W[2])
        return float(np.hypot(p_W[1], p_W[2] + self.radius) - self.radius)

    def sphere_resting_point(self, x: float, y: float, sphere_radius: float):
        """Centre of a sphere of the given radius resting on the surface with its centre at (x, y).

        Returns (centre, contact point, normal). On the stem the centre lies sphere_radius off the
        surface along the normal, so the contact point sits slightly closer to the top than y.
        """
        if self.kind == "flat":
            return np.array([x, y, sphere_radius]), np.array([x, y, 0.0]), _UP.copy()
        outer = self.radius + sphere_radius
        if abs(y) >= outer:
            raise ValueError(f"a foot at y={y:.3f} m cannot rest on a stem of radius {self.radius:.3f} m")
        centre = np.array([x, y, -self.radius + np.sqrt(outer**2 - y * y)])
        n = (centre - np.array([x, 0.0, -self.radius])) / outer
        return centre, centre - sphere_radius * n, n

    def scene_sdf(self) -> str:
        """The scene file's SDFormat text with this terrain's parameters applied."""
        path = resources.files("hosc.models").joinpath("scenes", _SCENE_FILES[self.kind])
        ElementTree.register_namespace("drake", "http://drake.mit.edu")
        root = ElementTree.fromstring(path.read_text())
        if self.kind == "stem":
            stem = root.find("./model/link[@name='stem']")
            stem.find("pose").text = f"1.5 0 {-self.radius!r} 0 1.5707963267948966 0"
            for radius in stem.iter("radius"):
                radius.text = repr(self.radius)
        return ElementTree.tostring(root, encoding="unicode")


def ApplyFriction(plant, scene_graph, geometry_ids, friction: float) -> None:
    """Sets mu_static = mu_dynamic = friction on the given collision geometries.

    Drake's discrete solvers behave with the dynamic coefficient (stiction above it does not hold), so
    both are set equal. Call before the Diagram's Context is created.
    """
    inspector = scene_graph.model_inspector()
    for geometry_id in geometry_ids:
        old = inspector.GetProximityProperties(geometry_id)
        props = ProximityProperties(old) if old is not None else ProximityProperties()
        props.UpdateProperty("material", "coulomb_friction", CoulombFriction(friction, friction))
        scene_graph.AssignRole(plant.get_source_id(), geometry_id, props, RoleAssign.kReplace)
