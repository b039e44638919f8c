"""The static walk's foothold rule (Sec. VII-A) and the geometry of its steps: where the base stands and how high
a swing clears the terrain.

- Next foothold of the swing leg i: r_F,i+ = r_c- + r_s + r_O,i, with r_c- the centroid of the four feet before
  the step, r_s the step vector and r_O,i the leg's offset in the home stance; the heights come from the
  terrain (on the stem the foot lands on its surface). This converges to the staggered pattern, with the
  centroid advancing 0.4 r_s per step, so r_s = v T_cycle / 1.6 for a commanded speed v. A step that would take
  the foot out of the leg's reach is shortened (and counted in `shortened_steps`). On the box terrains a
  foothold keeps gait.edge_margin from the edges (moves counted in `edge_moved_footholds`, footholds left near an
  edge in `edge_footholds`), and a swing's clearance rises over what lies between its footholds (capped at
  MAX_SWING_HEIGHT, counted in `capped_swing_heights`).
"""

import math

import numpy as np

from hosc.model.leg_kinematics import hip_position_in_base
from hosc.model.naming import LEGS
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import BOX_KINDS, Terrain
from hosc.planning.gait import GaitConfig
from hosc.planning.trajectories import PlanarRotation

MAX_REACH = 0.38  # m, hip to foot centre; the segments are 2 x 0.2 m
# How far from its hip the base's height keeps a foot on the box terrains [m]: short of MAX_REACH, so that a leg
# keeps a bent knee (a straight one is singular for the swing's inverse kinematics) within its tracking errors.
BASE_REACH = 0.36
# A swing's clearance over a box terrain: checked at 63 instants of its path (every 1/64 of the swing; the foot
# moves at most 0.15 m / 64 * pi / 2 = 3.7 mm between them, a quarter of its radius), at most GaitConfig's largest
# step_height, to 0.2 m / 2^12 = 0.05 mm.
SWING_CLEARANCE_SAMPLES = np.linspace(0.0, 1.0, 65)[1:-1]
MAX_SWING_HEIGHT = 0.2
SWING_HEIGHT_BISECTIONS = 12
EDGE_SEARCH_RADIUS = 0.08  # m, how far a foothold may move off an edge (gait.edge_margin): about half a step


class FootholdRule:
    """The foothold rule and the steps' geometry for a gait on a terrain, with the counts of what it adjusted.

    home_stance: (length, width) [m] of the home position that defines the offsets r_O,i; base_height: the walk's
    base height over the ground [m].
    """

    def __init__(self, gait: GaitConfig, terrain: Terrain, home_stance: tuple[float, float], base_height: float):
        self.gait, self.terrain, self.base_height = gait, terrain, base_height
        length, width = home_stance
        self.offsets = [
            np.array([length / 2 * (1 if leg[1] == "F" else -1), width / 2 * (1 if leg[0] == "L" else -1)])
            for leg in LEGS
        ]
        self.hips = [hip_position_in_base(leg)[:2] for leg in LEGS]
        self.shortened_steps = 0
        self.edge_moved_footholds = 0  # footholds moved off the terrain's edges (gait.edge_margin)
        self.capped_swing_heights = 0  # swings whose clearance over the terrain needs more than MAX_SWING_HEIGHT
        self.edge_footholds = 0  # footholds left near an edge, no clear one being within reach and the search

    def step_vector(self, heading: float = 0.0, command: tuple[float, float] | None = None) -> np.ndarray:
        """The step r_s in the world for a base heading `heading` [rad] and a command (forward, lateral) [m/s]
        (None: the gait's speed and lateral_speed, or its step_length)."""
        g = self.gait
        if command is None and g.step_length > 0:
            body = np.array([g.step_length, 0.0])
        else:
            cycle = len(LEGS) * (g.swing_duration + g.shift_duration)
            body = np.array([g.speed, g.lateral_speed] if command is None else command) * cycle / 1.6
        return PlanarRotation(heading) @ body

    def commanded_heading(self, step: int) -> float:
        """The heading [rad] the command has turned to by the touchdown of step `step` (0 first): yaw_rate times
        the time walked since the first step started."""
        g = self.gait
        return g.yaw_rate * (step + 1) * (g.swing_duration + g.shift_duration)

    def next_foothold(
        self,
        feet: np.ndarray,
        leg: int,
        base_z: float,
        heading: float = 0.0,
        command: tuple | None = None,
        *,
        count: bool = True,
    ) -> np.ndarray:
        """The foothold of `leg` after the stance `feet`, by the rule, for a base heading `heading` [rad] after
        the step: the step and the home offset turned to it. (The stance's own heading, StanceHeading, then lags
        the base's by about two steps' turn, its four footholds being one to four steps old; turning the offsets
        1.5 steps' turn ahead of the base instead tripled the slip of the feet as they landed, measured on
        TurnInPlace.)"""
        centroid = feet[:, :2].mean(axis=0)
        offset = PlanarRotation(heading) @ self.offsets[leg]
        # A stance foot travels 1.6 r_s backwards relative to its hip over a cycle: within the leg's
        # horizontal reach at this height on either side of the hip, |r_s| <= 2 reach / 1.6.
        height = base_z - np.mean(feet[:, 2])
        reach = np.sqrt(max(MAX_REACH**2 - height**2, 0.0))
        step = self.step_vector(heading, command)
        if np.linalg.norm(step) > 2.0 * reach / 1.6:
            step = step * (2.0 * reach / 1.6) / np.linalg.norm(step)
            self.shortened_steps += count
        target = centroid + step + offset
        # Reach: the base advances with the centroid, 0.4 r_s per step, turned to the heading; shorten the step
        # until the foot is within MAX_REACH of where its hip will be after this step.
        hip_xy = centroid + 0.4 * step + PlanarRotation(heading) @ self.hips[leg]
        hip = np.array([*hip_xy, base_z])
        for _ in range(20):
            centre, _, _ = self.terrain.sphere_resting_point(target[0], target[1], FOOT_RADIUS)
            if self.terrain.kind in BOX_KINDS:
                # Where the base will be as the foot lands: lowered for a landing below the stance (a step down),
                # which the base's present height would put out of reach and the rule then pull under the base.
                hip = self.swing_pose(feet, leg, centre, heading, centroid + 0.4 * step)[3][leg]
            if np.linalg.norm(centre - hip) <= MAX_REACH:
                break
            target = centroid + 0.8 * (target - centroid)
            self.shortened_steps += count
        others = np.delete(feet[:, :2], leg, axis=0).mean(axis=0)
        return self.clear_of_edges(centre, hip, count, away_from=others)

    def clear_of_edges(self, centre: np.ndarray, hip: np.ndarray, count: bool, away_from: np.ndarray) -> np.ndarray:
        """The foothold nearest to `centre` whose surface is clear of the terrain's edges by gait.edge_margin and
        within reach of the hip: searched on circles 1 cm apart out to EDGE_SEARCH_RADIUS (moves counted in
        edge_moved_footholds); `centre` itself where none is (counted in edge_footholds). Of the good spots on
        the nearest circle, the one furthest from `away_from` (the other feet's centroid), so that a moved
        foothold widens the support triangles it makes rather than narrows them."""
        margin = self.gait.edge_margin
        if self.terrain.clear_of_edges(centre[:2], margin)[0]:
            return centre
        for radius in np.arange(1, round(EDGE_SEARCH_RADIUS / 0.01) + 1) * 0.01:
            angles = np.linspace(0.0, 2 * np.pi, max(8, math.ceil(2 * np.pi * radius / 0.01)), endpoint=False)
            ring = centre[:2] + radius * np.column_stack([np.cos(angles), np.sin(angles)])
            good = []
            for candidate in ring[self.terrain.clear_of_edges(ring, margin)]:
                moved, _, _ = self.terrain.sphere_resting_point(candidate[0], candidate[1], FOOT_RADIUS)
                if np.linalg.norm(moved - hip) <= MAX_REACH:
                    good.append(moved)
            if good:
                self.edge_moved_footholds += count
                return max(good, key=lambda moved: float(np.sum((moved[:2] - away_from) ** 2)))
        self.edge_footholds += count
        return centre

    def stance_attitude(
        self, feet: np.ndarray, swing_leg: int, landing: np.ndarray, heading: float, base_xy: np.ndarray
    ) -> tuple[float, float, float]:
        """The base's pitch and roll [rad] and height [m] for the swing of `swing_leg` from the stance `feet` (foot
        centres, 4 x 3) to `landing`, for a base heading and way-point (see swing_pose)."""
        return self.swing_pose(feet, swing_leg, landing, heading, base_xy)[:3]

    def swing_pose(
        self, feet: np.ndarray, swing_leg: int, landing: np.ndarray, heading: float, base_xy: np.ndarray
    ) -> tuple[float, float, float, np.ndarray]:
        """The base's pitch and roll [rad], its height [m] and where its four hips are (4 x 3, world) for the swing
        of `swing_leg` from the stance `feet` (foot centres, 4 x 3) to `landing`, for a base heading and way-point.

        On flat ground and on the stem (level along its axis): level, at the walk's base height over the mean
        height of the ground under the three feet that carry the swing (their contact points). On the box
        terrains: parallel to the least-squares plane through the four feet's contact points (its slope along
        the heading gives the pitch, across it the roll), and at the height that gives the four hips on average
        the height over their feet they have standing level, lowered where that would put a foot, or the
        landing, further than BASE_REACH from its hip.
        """
        z = np.array([self.terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[1][2] for f in feet])
        if self.terrain.kind not in BOX_KINDS:
            height = float(np.mean(np.delete(z, swing_leg))) + self.base_height
            hips_xy = base_xy + np.array(self.hips) @ PlanarRotation(heading).T
            return 0.0, 0.0, height, np.column_stack([hips_xy, np.full(len(feet), height)])
        forward = np.array([math.cos(heading), math.sin(heading)])
        along = feet[:, :2] @ forward
        across = feet[:, :2] @ np.array([-forward[1], forward[0]])
        plane = np.column_stack([np.ones(len(feet)), along - along.mean(), across - across.mean()])
        _, slope, side_slope = np.linalg.lstsq(plane, z, rcond=None)[0]
        # Nose up on a rise (Ry(pitch) turns the base's x axis to -z for pitch > 0); the roll that then lays the
        # base's y axis in the plane (left side up for roll > 0).
        pitch = -math.atan(slope)
        roll = math.atan(side_slope * math.cos(pitch))
        # The hips (in the base's x-y plane) in the world relative to the base's origin: Ry(pitch) Rx(roll) p_B,
        # turned to the heading.
        hips_B = np.array(self.hips)
        ct, st, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
        rise = -st * hips_B[:, 0] + ct * sr * hips_B[:, 1]
        hips_xy = base_xy + np.column_stack([ct * hips_B[:, 0] + st * sr * hips_B[:, 1], cr * hips_B[:, 1]]) @ (
            PlanarRotation(heading).T
        )
        height = float(np.mean(z - rise)) + self.base_height
        for leg, target in [*enumerate(feet), (swing_leg, landing)]:
            horizontal = float(np.sum((target[:2] - hips_xy[leg]) ** 2))
            if horizontal < BASE_REACH**2:
                height = min(height, target[2] + math.sqrt(BASE_REACH**2 - horizontal) - rise[leg])
        return pitch, roll, height, np.column_stack([hips_xy, height + rise])

    def swing_height(self, start: np.ndarray, end: np.ndarray, count: bool) -> float:
        """The clearance h of a swing from `start` to `end` (foot centres): gait.step_height where that keeps the
        foot's sphere at least half of it, step_height sin^2(pi t / T) / 2, off the terrain along the whole path
        (always on flat ground and on the stem, where the line between footholds never dips into the ground), or
        the least h that does, found by bisection, where the ground rises above that line (a step's riser, a
        box's edge); at most MAX_SWING_HEIGHT (counted in capped_swing_heights). The swing's planned end below
        its foothold (gait.touchdown_depth) is allowed for as it is reached, and so is a foot that has sunk into the
        ground under its load, at the start and at the end."""
        h, depth = self.gait.step_height, self.gait.touchdown_depth
        if self.terrain.kind not in BOX_KINDS:
            return h
        s = 0.5 - 0.5 * np.cos(np.pi * SWING_CLEARANCE_SAMPLES)
        bump = np.sin(np.pi * SWING_CLEARANCE_SAMPLES) ** 2
        line = start + s[:, None] * (end - np.array([0.0, 0.0, depth]) - start)
        # A measured foot sinks a little into the ground under load (the replan's), and a planned one is lowered by
        # that: each end's own distance, if less than the radius, is the line's floor there.
        ends = np.minimum(self.terrain.signed_distances(np.vstack([start, end])), FOOT_RADIUS)
        allowed = (1 - s) * ends[0] + s * ends[1] - s * depth + 0.5 * h * bump - 1e-9

        def clears(height):
            points = line.copy()
            points[:, 2] += height * bump
            return bool(np.all(self.terrain.signed_distances(points) >= allowed))

        if clears(h):
            return h
        if not clears(MAX_SWING_HEIGHT):
            self.capped_swing_heights += count
            return MAX_SWING_HEIGHT
        low, high = h, MAX_SWING_HEIGHT
        for _ in range(SWING_HEIGHT_BISECTIONS):
            middle = 0.5 * (low + high)
            low, high = (low, middle) if clears(middle) else (middle, high)
        return high
