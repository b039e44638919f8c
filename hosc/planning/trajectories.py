"""The static walk's reference trajectories: the swing foot's, the base's attitude, and the planar geometry they are
laid out in.

- Swing trajectory (Sec. VII-A with errata 1): r(t) = r- + (r+ - r-)(1/2 - 1/2 cos(pi t / T)) horizontally, and
  a clearance h sin^2(pi t / T) vertically, ending `touchdown_depth` below the foothold so that the foot is
  pressed onto the ground when it becomes a support foot.
"""

import math

import numpy as np

from hosc.planning import reference_kernels


def PlanarRotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def StanceHeading(feet_xy: np.ndarray, offsets) -> float:
    """The heading [rad] of a four-foot stance: the rotation that best maps the home stance's offsets r_O,i onto
    the feet about their centre (least squares, as in Kabsch's method in the plane)."""
    d = feet_xy - feet_xy.mean(axis=0)
    o = np.asarray(offsets)
    return math.atan2(float(np.sum(o[:, 0] * d[:, 1] - o[:, 1] * d[:, 0])), float(np.sum(o * d)))


# A row's base pose: position, then yaw, pitch and roll (ROW_* layout), where a segment starts and where it ends.
_POSE_FROM = np.r_[
    reference_kernels.ROW_BASE_FROM : reference_kernels.ROW_BASE_FROM + 3,
    [reference_kernels.ROW_YAW_FROM, reference_kernels.ROW_PITCH_FROM, reference_kernels.ROW_ROLL_FROM],
]


_POSE_TO = np.r_[
    reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3,
    [reference_kernels.ROW_YAW_TO, reference_kernels.ROW_PITCH_TO, reference_kernels.ROW_ROLL_TO],
]


def JoinBasePoses(rows: np.ndarray, before: np.ndarray, kinds: list[str]) -> None:
    """Makes the base's reference continuous through `rows` (in place), the segment of `before` ending where they
    start: each starts where the one before it ended; a shift then moves on to its own end pose, a swing or hold
    stays there. (A forecast from an older replan, or the plan as built, was laid out from other way-points:
    taken as they are, the base reference jumped, by 6.5 cm on the steps.)"""
    pose = before[_POSE_TO]
    for row, kind in zip(rows, kinds, strict=True):
        row[_POSE_FROM] = pose
        if kind != "shift":
            row[_POSE_TO] = pose
        pose = row[_POSE_TO]


def SegmentAttitude(start: tuple, end: tuple | None = None) -> dict:
    """A segment's heading, pitch and roll from `start` to `end` (yaw, pitch, roll) [rad], as Segment's fields."""
    end = start if end is None else end
    return dict(
        yaw_from=start[0], yaw_to=end[0], pitch_from=start[1], pitch_to=end[1], roll_from=start[2], roll_to=end[2]
    )


def AttitudeReference(yaw: tuple, pitch: tuple, roll: tuple = (0.0, 0.0, 0.0)):
    """The quaternion (wxyz) of R = Rz(yaw) Ry(pitch) Rx(roll), and the angular velocity and acceleration in the
    world, for yaw, pitch and roll given as (angle, rate, acceleration) [rad, rad/s, rad/s^2]."""
    (psi, psi_dot, psi_ddot), (theta, theta_dot, theta_ddot), (phi, phi_dot, phi_ddot) = yaw, pitch, roll
    # The product of the three turns' quaternions, written out (Drake's RotationMatrix.ToQuaternion may return the
    # other sign): (cos psi/2, 0, 0, sin psi/2) (cos theta/2, 0, sin theta/2, 0) (cos phi/2, sin phi/2, 0, 0).
    cz, sz = math.cos(psi / 2), math.sin(psi / 2)
    cy, sy = math.cos(theta / 2), math.sin(theta / 2)
    cx, sx = math.cos(phi / 2), math.sin(phi / 2)
    w0, x0, y0, z0 = cz * cy, -sz * sy, cz * sy, sz * cy
    quaternion = np.array([w0 * cx - x0 * sx, w0 * sx + x0 * cx, y0 * cx + z0 * sx, z0 * cx - y0 * sx])
    # w = psi' z + theta' a + phi' b with a = Rz(psi) y and b = Rz(psi) Ry(theta) x, and its derivative.
    z = np.array([0.0, 0.0, 1.0])
    a = np.array([-math.sin(psi), math.cos(psi), 0.0])
    b = np.array([math.cos(psi) * math.cos(theta), math.sin(psi) * math.cos(theta), -math.sin(theta)])
    w_zy = psi_dot * z + theta_dot * a
    w = w_zy + phi_dot * b
    w_dot = psi_ddot * z + theta_ddot * a + phi_ddot * b + psi_dot * theta_dot * np.cross(z, a)
    w_dot += phi_dot * np.cross(w_zy, b)
    return quaternion, w, w_dot


def SwingBlend(t: float, T: float) -> tuple[float, float, float]:
    """s = 1/2 - 1/2 cos(pi t / T) of the swing's horizontal motion and its first two time derivatives."""
    # Scalar math: numpy's functions cost about a microsecond each on a float, and this runs every tick.
    t = min(max(t, 0.0), T)
    w = math.pi / T
    sin, cos = math.sin(w * t), math.cos(w * t)
    return 0.5 - 0.5 * cos, 0.5 * w * sin, 0.5 * w * w * cos


def SwingTrajectory(t: float, T: float, start: np.ndarray, end: np.ndarray, height: float, depth: float = 0.0):
    """Position, velocity, acceleration of the swing foot (Sec. VII-A with errata 1).

    Horizontal and height change: s = 1/2 - 1/2 cos(pi t / T); clearance h sin^2(pi t / T) = h/2 - h/2 cos(2 pi t / T);
    the foot ends `depth` below `end`.
    """
    s, ds, dds = SwingBlend(t, T)
    t = min(max(t, 0.0), T)
    w = math.pi / T
    h = height * math.sin(w * t) ** 2
    dh, ddh = height * w * math.sin(2 * w * t), 2 * height * w * w * math.cos(2 * w * t)
    delta = np.subtract(end, start)
    delta[2] -= depth
    p, v, a = start + s * delta, ds * delta, dds * delta
    p[2] += h
    v[2] += dh
    a[2] += ddh
    return p, v, a
