"""The box terrains' queries of hosc.model.terrain as compiled code (numba): the nearest box's signed distance,
closest point and normal, and the height at which a foot's sphere rests.

A walk asks them at every tick (the controller's and the estimator's normals under four feet) and at every
touchdown (the planner's search for a foothold clear of the edges, a few hundred resting heights). Over the rough
field's boxes, numpy's per-call overhead dominated them: the first 8 s of RoughWalk on the estimate took 20.5-21.0 s
of wall time with the numpy queries and 11.5-11.9 s with these (two alternated runs each, on a 2-core machine
running two other simulations). The boxes come as Terrain.kernel_parameters gives them: one row of 15 per box, its
centre, R_WB row by row and its half sizes. Terrain keeps the numpy forms of the nearest-box and face queries
(Terrain._box_distances, Terrain._faces_reference) as the references the tests hold these to.

hosc.control.kernels' compiled tick calls nearest_box_into, and numba's on-disk cache of a function does not
notice a change in another file's function it calls: after editing this file, remove the __pycache__
directories under hosc/ so that the tick is compiled again.
"""

import math

import numpy as np
from numba import njit

BOX_ROW = 15  # centre (3), R_WB row by row (9), half sizes (3)
_LARGEST = 1.7976931348623157e308
PARALLEL = 1e-15  # |R_WB^T e_z| component below which a vertical line is taken as parallel to a box's slab
TERNARY_STEPS = 50  # the closest approach of the vertical line: (2/3)^50 of the interval, below 1e-8 of it
BISECTION_STEPS = 50  # the top of the touching interval: 2^-50 of it, below 1e-15 m on a box of a metre


@njit(cache=True)
def nearest_box_into(parameters, p, closest, normal):
    """The signed distance of p from the nearest box (negative inside: the depth below that box's nearest face),
    with its closest surface point into closest (3) and the outward normal there into normal (3). The first box of
    the least distance wins, as numpy's argmin. A point that is not finite has no nearest box: NaN throughout."""
    for j in range(3):
        closest[j], normal[j] = np.nan, np.nan
    if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
        return np.nan
    best = np.inf
    p_B = np.empty(3)
    for b in range(parameters.shape[0] // BOX_ROW):
        box = parameters[BOX_ROW * b : BOX_ROW * b + BOX_ROW]
        for i in range(3):
            value = 0.0
            for j in range(3):
                value += box[3 + 3 * j + i] * (p[j] - box[j])  # R_WB^T (p - centre)
            p_B[i] = value
        gap2, depth, axis = 0.0, _LARGEST, 0
        for i in range(3):
            excess = abs(p_B[i]) - box[12 + i]
            if excess > 0.0:
                gap2 += excess * excess
            if -excess < depth:
                depth, axis = -excess, i
        distance = math.sqrt(gap2) if gap2 > 0.0 else -depth
        if distance < best:
            best = distance
            sign = 1.0 if p_B[axis] >= 0.0 else -1.0
            for j in range(3):
                point, direction = box[j], 0.0
                for i in range(3):
                    half = box[12 + i]
                    if gap2 > 0.0:
                        # Outside: the clamped point, the normal along the gap.
                        c = min(max(p_B[i], -half), half)
                        direction += box[3 + 3 * j + i] * (p_B[i] - c)
                    else:
                        # Inside: p moved onto the nearest face, that face's normal.
                        c = sign * half if i == axis else p_B[i]
                        if i == axis:
                            direction += box[3 + 3 * j + i] * sign
                    point += box[3 + 3 * j + i] * c
                closest[j] = point
                normal[j] = direction / distance if gap2 > 0.0 else direction
    return best


@njit(cache=True)
def nearest_boxes_into(parameters, points, closest, normals, distances):
    """nearest_box_into for each row of points (k x 3), into the rows of closest and normals and into distances."""
    for k in range(points.shape[0]):
        distances[k] = nearest_box_into(parameters, points[k], closest[k], normals[k])


@njit(cache=True)
def _box_distance(box, x, y, z):
    """Unsigned distance of (x, y, z) from one box (zero inside)."""
    gap2 = 0.0
    for i in range(3):
        value = box[3 + i] * (x - box[0]) + box[6 + i] * (y - box[1]) + box[9 + i] * (z - box[2])
        excess = abs(value) - box[12 + i]
        if excess > 0.0:
            gap2 += excess * excess
    return math.sqrt(gap2)


@njit(cache=True)
def _vertical_interval(box, x, y, inflate):
    """Where the vertical line through (x, y) enters and leaves the box grown by `inflate` along each axis (the
    slab method), and the axis of the slab it leaves through (the first of equal ones): (enter, leave, axis),
    enter > leave when it misses."""
    enter, leave, axis = -np.inf, np.inf, 0
    for i in range(3):
        o = box[3 + i] * (x - box[0]) + box[6 + i] * (y - box[1]) + box[9 + i] * (0.0 - box[2])
        d = box[9 + i]  # (R_WB^T e_z)_i
        half = box[12 + i] + inflate
        if abs(d) < PARALLEL:
            if abs(o) > half:
                return np.inf, -np.inf, 0
            continue
        t1, t2 = (-half - o) / d, (half - o) / d
        enter = max(enter, min(t1, t2))
        if max(t1, t2) < leave:
            leave, axis = max(t1, t2), i
    return enter, leave, axis


@njit(cache=True)
def resting_height(parameters, x, y, r):
    """The highest z at which a sphere of radius r centred at (x, y, z) touches a box: per box, the top of the
    interval of the vertical line within r of it (an interval: the box grown by r is convex), by a ternary search
    for the line's closest approach and a bisection above it (the distance is convex along the line). Returns
    (height, code): code 0, or 1 when the line misses every grown box (or x, y is not finite), 2 when it meets
    some but touches none."""
    best = -np.inf
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r)):
        return best, 1
    any_hit = False
    for b in range(parameters.shape[0] // BOX_ROW):
        box = parameters[BOX_ROW * b : BOX_ROW * b + BOX_ROW]
        enter, leave, _ = _vertical_interval(box, x, y, r)
        if not enter <= leave:
            continue
        any_hit = True
        low, high = enter, leave
        for _ in range(TERNARY_STEPS):
            a, c = low + (high - low) / 3, high - (high - low) / 3
            if _box_distance(box, x, y, a) < _box_distance(box, x, y, c):
                high = c
            else:
                low = a
        closest = (low + high) / 2
        if not _box_distance(box, x, y, closest) < r:
            continue
        low, high = closest, leave
        for _ in range(BISECTION_STEPS):
            middle = (low + high) / 2
            if _box_distance(box, x, y, middle) < r:
                low = middle
            else:
                high = middle
        best = max(best, high)
    if not any_hit:
        return best, 1
    return best, 0 if best > -np.inf else 2


@njit(cache=True)
def faces_into(parameters, points_xy, out):
    """For each row (x, y) of points_xy, which box face the surface above it is (Terrain.faces_at): box index
    times 6 plus the face's axis times 2 plus 1 for its negative side, -1 off every box. The box whose top the
    vertical line leaves highest (the first of equal ones), and the axis of the slab it leaves through last (the
    first of equal ones). A point that is not finite is on no face."""
    count = parameters.shape[0] // BOX_ROW
    for k in range(points_xy.shape[0]):
        x, y = points_xy[k, 0], points_xy[k, 1]
        best, face = -np.inf, -1
        if not (math.isfinite(x) and math.isfinite(y)):
            out[k] = -1
            continue
        for b in range(count):
            box = parameters[BOX_ROW * b : BOX_ROW * b + BOX_ROW]
            enter, leave, axis = _vertical_interval(box, x, y, 0.0)
            if not enter <= leave:
                continue
            if leave > best:
                best = leave
                face = 6 * b + 2 * axis + (1 if box[9 + axis] < 0.0 else 0)
        out[k] = face if best > -np.inf else -1
