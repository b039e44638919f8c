"""The terrain: flat ground, a tree stem, a slope, steps or rough ground, as simulation geometry and as the
controller's terrain model.

The paper assumes the surface normals at the feet are known (Sec. VI-B, VII-D1). `Terrain` answers the
height, surface normal and closest-point queries the controller and the planner need, from the same
parameters that shape the simulated geometry (models/scenes/*.sdf and the boxes below), so the two cannot
disagree.

`slope`, `steps` and `rough` are unions of boxes (Drake's Box, drawn by Meshcat): a hill of two ramps and a
level top; a staircase up and down built as nested boxes; a field of boxes of random height and tilt. Their
queries are exact for the union: the height is where a vertical line leaves its highest box, the closest
point is the nearest of the boxes' closest points (for a point outside them, as a foot's centre is), and a
sphere rests where it first touches any box from above.
"""

import dataclasses as dc
import math
import xml.etree.ElementTree as ElementTree
from importlib import resources

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import ProximityProperties, RoleAssign
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import CoulombFriction

from hosc.model import terrain_kernels
from hosc.validation import check_choice, check_range

TERRAIN_KINDS = ("flat", "stem", "slope", "steps", "rough")
BOX_KINDS = ("slope", "steps", "rough")


@dc.dataclass
class TerrainConfig:
    # `flat`: level ground with its surface at z = 0. `stem`: a horizontal cylinder (a tree stem)
    # along the world x axis with its top line at z = 0 (Hutter 2012, Fig. 3 and Sec. VIII-C).
    # `slope`: a hill across the walk, level ground before and after it. `steps`: a staircase up and
    # down. `rough`: a field of boxes of random height and tilt. The three start `start` m along
    # `direction_deg` from the origin, where the robot stands on level ground at z = 0.
    kind: str = "flat"
    # Coulomb friction coefficient mu of the terrain; the feet carry the same value, so that Drake's
    # combination 2 mu_1 mu_2 / (mu_1 + mu_2) gives exactly this coefficient.
    friction: float = 0.8
    # Radius of the tree stem [m]. The default puts feet at the nominal lateral stance (0.185 m from
    # the axis plane) on a surface inclined about 40 degrees.
    stem_radius: float = 0.27
    # Where the slope, the steps or the rough field start [m], along the direction direction_deg [deg]
    # from the world x axis (the walk's, for a walk straight ahead).
    start: float = 0.6
    direction_deg: float = 0.0
    # The slope: each ramp's inclination [deg] and horizontal length [m]; the level top's length [m]
    # (also the landing at the top of the steps).
    slope_deg: float = 15.0
    ramp_length: float = 0.5
    top_length: float = 0.5
    # The steps: each step's rise and tread [m], and how many steps go up, the last of them the landing
    # (top_length long), as many coming down.
    step_rise: float = 0.06
    step_tread: float = 0.3
    step_count: int = 2
    # The rough field: square boxes of side rough_cell [m] over rough_length x rough_width [m], the
    # tops' centres uniform in +-rough_height [m] about the ground, each top tilted by an angle
    # uniform in [0, rough_tilt_deg] [deg] about a horizontal axis of uniform direction, drawn
    # from rough_seed.
    rough_height: float = 0.04
    rough_tilt_deg: float = 15.0
    rough_cell: float = 0.15
    rough_length: float = 1.5
    rough_width: float = 1.2
    rough_seed: int = 0
    # Length of the level ground along x [m], from x = -2.5 m (the robot starts at the origin): 8 m by default (the
    # ground of models/scenes/flat_ground.sdf); longer for long walks and trots. Not for the stem.
    ground_length: float = 8.0

    def validate(self, prefix: str = "terrain") -> None:
        check_choice(f"{prefix}.kind", self.kind, TERRAIN_KINDS)
        check_range(f"{prefix}.friction", self.friction, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.stem_radius", self.stem_radius, 0.2, 5.0)
        # The terrain lies on the ground_length x 4 m ground (x in [-2.5, ground_length - 2.5]; 8 m by default).
        check_range(f"{prefix}.start", self.start, 0.4, 3.0)
        check_range(f"{prefix}.ground_length", self.ground_length, 8.0, 100.0)
        check_range(f"{prefix}.direction_deg", self.direction_deg, -180.0, 180.0)
        # The feet's friction cones must hold the robot standing on a ramp: tan(slope) < mu.
        check_range(f"{prefix}.slope_deg", self.slope_deg, 0.0, 30.0)
        if self.kind == "slope" and math.tan(math.radians(self.slope_deg)) >= self.friction:
            raise ValueError(
                f"{prefix}.slope_deg={self.slope_deg!r} needs friction above tan(slope) = "
                f"{math.tan(math.radians(self.slope_deg)):.3f}; {prefix}.friction={self.friction!r}"
            )
        check_range(f"{prefix}.ramp_length", self.ramp_length, 0.1, 2.0)
        check_range(f"{prefix}.top_length", self.top_length, 0.0, 2.0)
        # A step higher than the swing can clear (gait.step_height at most 0.2 m) or a tread shorter than
        # a foot with its edge margins cannot be walked.
        check_range(f"{prefix}.step_rise", self.step_rise, 0.0, 0.12)
        check_range(f"{prefix}.step_tread", self.step_tread, 0.1, 1.0)
        check_range(f"{prefix}.step_count", self.step_count, 1, 5)
        check_range(f"{prefix}.rough_height", self.rough_height, 0.0, 0.08)
        check_range(f"{prefix}.rough_tilt_deg", self.rough_tilt_deg, 0.0, 25.0)
        check_range(f"{prefix}.rough_cell", self.rough_cell, 0.08, 0.5)
        check_range(f"{prefix}.rough_length", self.rough_length, 0.3, 2.5)
        check_range(f"{prefix}.rough_width", self.rough_width, 0.6, 3.0)
        check_range(f"{prefix}.rough_seed", self.rough_seed, 0, 2**31 - 1)


_SCENE_FILES = {"flat": "flat_ground.sdf", "stem": "tree_stem.sdf"}
_UP = np.array([0.0, 0.0, 1.0])
_UPS = np.tile(_UP, (8, 1))
# The level ground of flat_ground.sdf, under every box terrain: where it starts along x, and its half width and
# thickness [m] (its length is terrain.ground_length).
_GROUND_START = -2.5
_GROUND_HALF_WIDTH, _GROUND_HALF_THICKNESS = 2.0, 0.1


def _ground(config: TerrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """The level ground's box: centre and half sizes [m]."""
    half = np.array([config.ground_length / 2, _GROUND_HALF_WIDTH, _GROUND_HALF_THICKNESS])
    return np.array([_GROUND_START + half[0], 0.0, -_GROUND_HALF_THICKNESS]), half


_DEPTH = 0.2  # how far the boxes reach below their tops [m], into the ground
# Points on a circle (and half-way to it) at which clear_of_edges looks for another face: 16 around a margin of 4 cm
# are 1.6 cm apart, about a foot's diameter (3 cm).
_EDGE_SAMPLES = 16
_COLOURS = ("0.62 0.66 0.60 1", "0.55 0.50 0.42 1", "0.47 0.43 0.36 1")


@dc.dataclass
class Box:
    """A box of the terrain: centre, orientation R_WB and half sizes."""

    centre: np.ndarray
    rotation: np.ndarray
    half: np.ndarray
    colour: int = 1


def _yaw_pitch(yaw: float, pitch: float) -> np.ndarray:
    return (RotationMatrix.MakeZRotation(yaw) @ RotationMatrix.MakeYRotation(pitch)).matrix()


def _boxes(config: TerrainConfig) -> list[Box]:
    """The boxes of a slope, steps or rough terrain, the level ground first."""
    centre, half = _ground(config)
    boxes = [Box(centre, np.eye(3), half, 0)]
    yaw = math.radians(config.direction_deg)
    along = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    s0, width = config.start, 2 * _GROUND_HALF_WIDTH
    if config.kind == "slope":
        theta, length, top = math.radians(config.slope_deg), config.ramp_length, config.top_length
        height = length * math.tan(theta)
        for middle, pitch in ((s0 + length / 2, -theta), (s0 + 1.5 * length + top, theta)):
            # A ramp: a box tilted up (then down) along the direction, its top face from the ground to the top.
            rotation = _yaw_pitch(yaw, pitch)
            top_centre = middle * along + np.array([0.0, 0.0, height / 2])
            half = np.array([length / math.cos(theta) / 2, width / 2, _DEPTH / 2])
            boxes.append(Box(top_centre - half[2] * rotation[:, 2], rotation, half))
        if top > 0:
            top_centre = (s0 + length + top / 2) * along + np.array([0.0, 0.0, height])
            half = np.array([top / 2, width / 2, (height + _DEPTH) / 2])
            boxes.append(Box(top_centre - half[2] * _UP, _yaw_pitch(yaw, 0.0), half))
    elif config.kind == "steps":
        n, rise, tread = config.step_count, config.step_rise, config.step_tread
        for i in range(1, n + 1):
            # Nested boxes: the i-th from the i-th step up to the i-th step down, its top i rises high; the n-th
            # is the landing.
            first, last = s0 + (i - 1) * tread, s0 + (2 * n - i - 1) * tread + config.top_length
            top_centre = (first + last) / 2 * along + np.array([0.0, 0.0, i * rise])
            half = np.array([(last - first) / 2, width / 2, (i * rise + _DEPTH) / 2])
            boxes.append(Box(top_centre - half[2] * _UP, _yaw_pitch(yaw, 0.0), half, 1 + i % 2))
    elif config.kind == "rough":
        rng = np.random.default_rng(config.rough_seed)
        cell, tilt_max = config.rough_cell, math.radians(config.rough_tilt_deg)
        rows = max(1, round(config.rough_length / cell))
        columns = max(1, round(config.rough_width / cell))
        end = s0 + rows * cell
        lateral = np.array([-along[1], along[0], 0.0])
        level = _yaw_pitch(yaw, 0.0)

        def slab(first, last, top):
            half = np.array([(last - first) / 2, width / 2, 0.1])
            return Box((first + last) / 2 * along + np.array([0.0, 0.0, top - 0.1]), level, half, 0)

        # Level ground before and after the field, and a floor under it so that tops below z = 0 show.
        boxes = [slab(-2.5, s0, 0.0), slab(end, end + 3.0, 0.0), slab(s0, end, -_DEPTH)]
        # Each box is larger than its cell by the tilt's foreshortening, so that the tops leave no gaps, and
        # reaches below the floor.
        half = np.array([cell / math.cos(tilt_max) / 2, cell / math.cos(tilt_max) / 2, _DEPTH])
        for r in range(rows):
            for c in range(columns):
                height = rng.uniform(-config.rough_height, config.rough_height)
                tilt = rng.uniform(0.0, tilt_max)
                axis_angle = rng.uniform(-math.pi, math.pi)
                axis = np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0])
                rotation = RotationMatrix(AngleAxis(tilt, axis)).matrix() @ level
                top_centre = (s0 + (r + 0.5) * cell) * along + (-config.rough_width / 2 + (c + 0.5) * cell) * lateral
                top_centre[2] = height
                boxes.append(Box(top_centre - half[2] * rotation[:, 2], rotation, half.copy(), 1 + (r + c) % 2))
    return boxes


class Terrain:
    """Height, normal and closest-point queries of the scenario's terrain.

    Flat ground is the plane z = 0. The tree stem is a cylinder of radius R along the world x axis,
    with its axis at (y, z) = (0, -R), so its top line is at z = 0 like the flat ground. Slopes, steps
    and rough ground are unions of boxes (`boxes`), level at z = 0 where the robot starts.
    """

    def __init__(self, config: TerrainConfig):
        self.config = config
        self.kind = config.kind
        self.radius = config.stem_radius
        self.boxes = _boxes(config) if config.kind in BOX_KINDS else []
        if self.boxes:
            self._centres = np.array([b.centre for b in self.boxes])
            self._rotations = np.array([b.rotation for b in self.boxes])
            self._halves = np.array([b.half for b in self.boxes])
            self._parameters = np.ascontiguousarray(
                np.concatenate([np.concatenate([b.centre, b.rotation.ravel(), b.half]) for b in self.boxes]),
                dtype=float,
            )

    def kernel_parameters(self) -> np.ndarray:
        """The terrain for hosc.control.kernels.terrain_normal_into: [R] for the stem, one row of 15 per box
        (centre, R_WB row by row, half sizes) for the box terrains, empty for flat ground."""
        if self.kind == "stem":
            return np.array([self.radius])
        return self._parameters.copy() if self.boxes else np.zeros(0)

    def _slabs(self, points_xy: np.ndarray, inflate: float = 0.0):
        """Where the vertical lines through the rows (x, y) of points_xy enter and leave each box (grown by
        `inflate` along each axis), by the slab method: the heights (enter, leave), k x n, and each line's
        parameters of leaving the box's slabs, k x n x 3."""
        p = np.column_stack([points_xy, np.zeros(len(points_xy))])
        o = np.einsum("nji,knj->kni", self._rotations, p[:, None, :] - self._centres[None])
        d = self._rotations[:, 2, :][None]  # R_WB^T e_z
        half = self._halves[None] + inflate
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / d, (half - o) / d
        parallel = np.abs(d) < 1e-15
        low = np.where(parallel, np.where(np.abs(o) <= half, -np.inf, np.inf), np.minimum(t1, t2))
        high = np.where(parallel, np.where(np.abs(o) <= half, np.inf, -np.inf), np.maximum(t1, t2))
        return low.max(axis=2), high.min(axis=2), high

    def _vertical_exits(self, x: float, y: float, inflate: float = 0.0):
        """The vertical line through (x, y) and each box: heights (enter, leave, hit) and the axis and sign of
        the face it leaves through."""
        enter, leave, high = (a[0] for a in self._slabs(np.array([[x, y]]), inflate))
        axis = high.argmin(axis=1)
        sign = np.sign(self._rotations[np.arange(len(axis)), 2, axis])
        return enter, leave, enter <= leave, axis, sign

    def faces_at(self, points_xy: np.ndarray) -> np.ndarray:
        """For each row (x, y) of points_xy, which box face the surface above it is: box index times 6 plus the
        face's axis times 2 plus 1 for its negative side (-1 off every box). Box terrains only; compiled
        (hosc.model.terrain_kernels.faces_into), with _faces_reference its numpy form."""
        points = np.ascontiguousarray(np.asarray(points_xy, dtype=float).reshape(-1, 2))
        faces = np.empty(len(points), dtype=np.int64)
        terrain_kernels.faces_into(self._parameters, points, faces)
        return faces

    def _faces_reference(self, points_xy: np.ndarray) -> np.ndarray:
        """faces_at by numpy's slabs of every point and box at once: the reference of the compiled form."""
        points = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        enter, leave, high = self._slabs(points)
        leave = np.where(enter <= leave, leave, -np.inf)
        box = leave.argmax(axis=1)
        rows = np.arange(len(points))
        axis = high[rows, box].argmin(axis=1)
        negative = self._rotations[box, 2, axis] < 0
        faces = 6 * box + 2 * axis + negative
        return np.where(np.isfinite(leave[rows, box]), faces, -1)

    def clear_of_edges(self, points_xy: np.ndarray, margin: float) -> np.ndarray:
        """For each row (x, y) of points_xy, whether the surface within `margin` [m] of it (horizontally) is one
        face of one box: no edge, step or kink within the margin. Flat ground and the stem have no edges."""
        points = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        if not self.boxes or margin <= 0:
            return np.ones(len(points), dtype=bool)
        angles = np.linspace(0.0, 2 * np.pi, _EDGE_SAMPLES, endpoint=False)
        ring = margin * np.column_stack([np.cos(angles), np.sin(angles)])
        offsets = np.vstack([[0.0, 0.0], ring, ring / 2])
        faces = self.faces_at((points[:, None, :] + offsets[None]).reshape(-1, 2)).reshape(len(points), -1)
        return (faces[:, 0] >= 0) & np.all(faces == faces[:, :1], axis=1)

    def height(self, x: float, y: float) -> float:
        """Surface height [m] at (x, y); -inf beside the stem or off the boxes."""
        if self.kind == "flat":
            return 0.0
        if self.kind == "stem":
            if abs(y) >= self.radius:
                return -np.inf
            return -self.radius + np.sqrt(self.radius**2 - y * y)
        _, leave, hit, _, _ = self._vertical_exits(x, y)
        return float(leave[hit].max()) if hit.any() else -np.inf

    def normal(self, x: float, y: float) -> np.ndarray:
        """Outward unit surface normal at the surface point above (x, y)."""
        if self.kind == "flat":
            return _UP.copy()
        if self.kind == "stem":
            z = self.height(x, y)
            n = np.array([0.0, y, z + self.radius])
            return n / np.linalg.norm(n)
        _, leave, hit, axis, sign = self._vertical_exits(x, y)
        b = int(np.argmax(np.where(hit, leave, -np.inf)))
        return sign[b] * self._rotations[b][:, axis[b]]

    def _box_distances(self, p_W: np.ndarray):
        """Each box's signed distance from p_W, its closest surface point and the outward normal there: the numpy
        form of hosc.model.terrain_kernels.nearest_box_into, which the queries use, kept as its reference."""
        p_B = np.einsum("nji,nj->ni", self._rotations, p_W - self._centres)
        clamped = np.clip(p_B, -self._halves, self._halves)
        gap = p_B - clamped
        outside = np.linalg.norm(gap, axis=1)
        depth = self._halves - np.abs(p_B)
        axis = depth.argmin(axis=1)
        rows = np.arange(len(p_B))
        inside = outside == 0.0
        distance = np.where(inside, -depth[rows, axis], outside)
        face = p_B.copy()
        face[rows, axis] = np.where(p_B[rows, axis] >= 0, 1.0, -1.0) * self._halves[rows, axis]
        closest_B = np.where(inside[:, None], face, clamped)
        normal_B = np.zeros_like(p_B)
        normal_B[rows, axis] = np.where(p_B[rows, axis] >= 0, 1.0, -1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            normal_B = np.where(inside[:, None], normal_B, gap / outside[:, None])
        closest = self._centres + np.einsum("nij,nj->ni", self._rotations, closest_B)
        normals = np.einsum("nij,nj->ni", self._rotations, normal_B)
        return distance, closest, normals

    def closest_point(self, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The surface point closest to p_W and the outward normal there (for a point inside a box, the nearest
        point of that box's surface)."""
        p_W = np.asarray(p_W, dtype=float)
        if self.kind == "flat":
            return np.array([p_W[0], p_W[1], 0.0]), _UP.copy()
        if self.kind == "stem":
            radial = np.array([0.0, p_W[1], p_W[2] + self.radius])
            n = radial / np.linalg.norm(radial)
            return np.array([p_W[0], 0.0, -self.radius]) + self.radius * n, n
        closest, normal = np.empty(3), np.empty(3)
        terrain_kernels.nearest_box_into(self._parameters, np.ascontiguousarray(p_W.reshape(3)), closest, normal)
        return closest, normal

    def normals_at(self, points_W: np.ndarray) -> np.ndarray:
        """Outward normals at the surface points closest to each row of points_W (k x 3)."""
        points = np.asarray(points_W, dtype=float).reshape(-1, 3)
        if self.kind == "flat":
            return _UPS[: len(points)].copy() if len(points) <= len(_UPS) else np.tile(_UP, (len(points), 1))
        if self.kind in BOX_KINDS:
            points = np.ascontiguousarray(points)
            closest, normals, distances = np.empty_like(points), np.empty_like(points), np.empty(len(points))
            terrain_kernels.nearest_boxes_into(self._parameters, points, closest, normals, distances)
            return normals
        # Float arithmetic per point: numpy's per-call overhead dominates for a handful of feet.
        out = np.zeros((len(points), 3))
        for k, (_, y, z) in enumerate(points.tolist()):
            dz = z + self.radius
            norm = math.hypot(y, dz)
            out[k, 1], out[k, 2] = y / norm, dz / norm
        return out

    def signed_distance(self, p_W: np.ndarray) -> float:
        """Distance of p_W from the surface [m], negative inside the terrain (inside a box: the depth below
        that box's nearest face)."""
        p_W = np.asarray(p_W, dtype=float)
        if self.kind == "flat":
            return float(p_W[2])
        if self.kind == "stem":
            return float(np.hypot(p_W[1], p_W[2] + self.radius) - self.radius)
        closest, normal = np.empty(3), np.empty(3)
        point = np.ascontiguousarray(p_W.reshape(3))
        return float(terrain_kernels.nearest_box_into(self._parameters, point, closest, normal))

    def signed_distances(self, points_W: np.ndarray) -> np.ndarray:
        """signed_distance of each row of points_W (k x 3), at once."""
        points = np.asarray(points_W, dtype=float).reshape(-1, 3)
        if self.kind not in BOX_KINDS:
            return np.array([self.signed_distance(p) for p in points])
        p_B = np.einsum("nji,knj->kni", self._rotations, points[:, None, :] - self._centres)
        clamped = np.clip(p_B, -self._halves, self._halves)
        outside = np.linalg.norm(p_B - clamped, axis=2)
        depth = (self._halves - np.abs(p_B)).min(axis=2)
        return np.where(outside == 0.0, -depth, outside).min(axis=1)

    def sphere_resting_point(self, x: float, y: float, sphere_radius: float):
        """Centre of a sphere of the given radius resting on the surface with its centre at (x, y).

        Returns (centre, contact point, normal). On the stem the centre lies sphere_radius off the
        surface along the normal, so the contact point sits slightly closer to the top than y.
        """
        if self.kind == "flat":
            return np.array([x, y, sphere_radius]), np.array([x, y, 0.0]), _UP.copy()
        if self.kind == "stem":
            outer = self.radius + sphere_radius
            if abs(y) >= outer:
                raise ValueError(f"a foot at y={y:.3f} m cannot rest on a stem of radius {self.radius:.3f} m")
            centre = np.array([x, y, -self.radius + np.sqrt(outer**2 - y * y)])
            n = (centre - np.array([x, 0.0, -self.radius])) / outer
            return centre, centre - sphere_radius * n, n
        centre = np.array([x, y, self._resting_height(x, y, sphere_radius)])
        contact, normal = self.closest_point(centre)
        return centre, contact, normal

    def _resting_height(self, x: float, y: float, r: float) -> float:
        """The highest z at which a sphere of radius r centred at (x, y, z) touches a box
        (hosc.model.terrain_kernels.resting_height: per box, a ternary search for the vertical line's closest
        approach and a bisection above it). Closed forms exist (the grown box's faces, edges' cylinders and
        corners' spheres); the search is shorter, and within 1e-10 m of Drake's distance queries
        (tests/model/test_terrain.py)."""
        height, code = terrain_kernels.resting_height(self._parameters, float(x), float(y), float(r))
        if code != 0:
            raise ValueError(f"a foot at ({x:.3f}, {y:.3f}) m is off the terrain")
        return float(height)

    def scene_sdf(self) -> str:
        """The scene file's SDFormat text with this terrain's parameters applied."""
        path = resources.files("hosc.models").joinpath("scenes", _SCENE_FILES.get(self.kind, "flat_ground.sdf"))
        ElementTree.register_namespace("drake", "http://drake.mit.edu")
        root = ElementTree.fromstring(path.read_text())
        if self.kind == "stem":
            stem = root.find("./model/link[@name='stem']")
            stem.find("pose").text = f"1.5 0 {-self.radius!r} 0 1.5707963267948966 0"
            for radius in stem.iter("radius"):
                radius.text = repr(self.radius)
        elif self.kind == "flat":
            ground = root.find("./model/link[@name='ground']")
            centre, half = _ground(self.config)
            ground.find("pose").text = " ".join(repr(float(v)) for v in (*centre, 0.0, 0.0, 0.0))
            for element in (ground.find("visual"), ground.find("collision")):
                element.find("./geometry/box/size").text = " ".join(repr(float(2 * h)) for h in half)
        elif self.boxes:
            # The ground link is the template of every box's: its geometry, material and contact properties.
            model = root.find("./model")
            model.set("name", self.kind)
            template = model.find("./link[@name='ground']")
            model.remove(template)
            for k, box in enumerate(self.boxes):
                link = ElementTree.fromstring(ElementTree.tostring(template))
                name = "ground" if k == 0 else f"box_{k}"
                link.set("name", name)
                rpy = RollPitchYaw(RotationMatrix(box.rotation)).vector()
                link.find("pose").text = " ".join(repr(float(v)) for v in (*box.centre, *rpy))
                for element in (link.find("visual"), link.find("collision")):
                    element.set("name", name)
                    element.find("./geometry/box/size").text = " ".join(repr(float(2 * h)) for h in box.half)
                link.find("./visual/material/diffuse").text = _COLOURS[box.colour]
                model.append(link)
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
