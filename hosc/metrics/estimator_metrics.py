"""The state estimator's accuracy against ground truth (the `est_*` metrics of docs/reference.md)."""

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from hosc.model.naming import NUM_POSITIONS


def _rotations(states: np.ndarray) -> list[np.ndarray]:
    quaternions = states[0:4] / np.linalg.norm(states[0:4], axis=0)
    return [RotationMatrix(Quaternion(q)).matrix() for q in quaternions.T]


def EstimatorMetrics(true_states: np.ndarray, estimated_states: np.ndarray) -> dict:
    """Velocity RMSE, drift and attitude errors of an estimate, both as logged (columns [q; v] at equal times).

    est_velocity_rmse_mps: RMS of the base velocity error (3D); est_horizontal_velocity_rmse_mps: of its
    horizontal part; est_horizontal_velocity_bias_mps: the magnitude of its horizontal part's mean (what integrates
    into drift); est_xy_drift_ratio: the final horizontal position error over the horizontal path length;
    est_z_drift_m: the largest vertical position error; est_roll_pitch_rmse_deg: RMS of the tilt error (the
    attitude error's component about horizontal axes); est_yaw_drift_deg: the largest yaw error.
    """
    n = min(true_states.shape[1], estimated_states.shape[1])
    truth, estimate = true_states[:, :n], estimated_states[:, :n]
    velocity_error = estimate[NUM_POSITIONS + 3 : NUM_POSITIONS + 6] - truth[NUM_POSITIONS + 3 : NUM_POSITIONS + 6]
    position_error = estimate[4:7] - truth[4:7]
    path = float(np.sum(np.linalg.norm(np.diff(truth[4:6], axis=1), axis=0)))
    tilt, yaw = [], []
    for R_true, R_estimate in zip(_rotations(truth), _rotations(estimate), strict=True):
        # The error rotation in the world frame; its roll and pitch are the tilt error, its yaw the heading error.
        rpy = RollPitchYaw(RotationMatrix(R_estimate @ R_true.T)).vector()
        tilt.append(np.hypot(rpy[0], rpy[1]))
        yaw.append(abs(rpy[2]))
    return {
        "est_velocity_rmse_mps": float(np.sqrt(np.mean(np.sum(velocity_error**2, axis=0)))),
        "est_horizontal_velocity_rmse_mps": float(np.sqrt(np.mean(np.sum(velocity_error[:2] ** 2, axis=0)))),
        "est_horizontal_velocity_bias_mps": float(np.linalg.norm(np.mean(velocity_error[:2], axis=1))),
        "est_xy_drift_ratio": float(np.linalg.norm(position_error[:2, -1]) / path) if path > 1e-9 else None,
        "est_xy_drift_m": float(np.linalg.norm(position_error[:2, -1])),
        "est_z_drift_m": float(np.max(np.abs(position_error[2]))),
        "est_roll_pitch_rmse_deg": float(np.degrees(np.sqrt(np.mean(np.square(tilt))))),
        "est_yaw_drift_deg": float(np.degrees(np.max(yaw))),
    }
