"""The state estimator's accuracy against ground truth (the `est_*` metrics of docs/reference.md)."""

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from hosc.model.naming import NUM_POSITIONS


def _rotations(states: np.ndarray) -> list[np.ndarray]:
    quaternions = states[0:4] / np.linalg.norm(states[0:4], axis=0)
    return [RotationMatrix(Quaternion(q)).matrix() for q in quaternions.T]


class EstimatorFigures:
    """EstimatorMetrics over a run whose logs arrive in consecutive pieces (add), each starting where the last one
    ended (its first sample may repeat the last one's): a long run keeps the figures' per-sample values."""

    def __init__(self):
        self._until = -np.inf
        self._velocity_errors, self._z_errors, self._steps, self._tilt, self._yaw = [], [], [], [], []
        self._last_position_error = None

    def add(self, times: np.ndarray, true_states: np.ndarray, estimated_states: np.ndarray) -> None:
        """The next piece of both logs (columns [q; v] at the same times)."""
        n = min(true_states.shape[1], estimated_states.shape[1], len(times))
        truth, estimate, times = true_states[:, :n], estimated_states[:, :n], times[:n]
        new = times > self._until
        if not new.any():
            return
        velocity_error = estimate[NUM_POSITIONS + 3 : NUM_POSITIONS + 6] - truth[NUM_POSITIONS + 3 : NUM_POSITIONS + 6]
        position_error = estimate[4:7] - truth[4:7]
        self._velocity_errors.append(velocity_error[:, new])
        self._z_errors.append(np.abs(position_error[2, new]))
        self._steps.append(np.linalg.norm(np.diff(truth[4:6], axis=1), axis=0)[new[1:]])
        self._last_position_error = position_error[:, -1]
        tilt, yaw = [], []
        for R_true, R_estimate in zip(_rotations(truth[:, new]), _rotations(estimate[:, new]), strict=True):
            # The error rotation in the world frame; its roll and pitch are the tilt error, its yaw the heading
            # error.
            rpy = RollPitchYaw(RotationMatrix(R_estimate @ R_true.T)).vector()
            tilt.append(np.hypot(rpy[0], rpy[1]))
            yaw.append(abs(rpy[2]))
        self._tilt.append(np.asarray(tilt, dtype=float))
        self._yaw.append(np.asarray(yaw, dtype=float))
        self._until = float(times[-1])

    def result(self) -> dict:
        velocity_error = np.concatenate(self._velocity_errors, axis=1)
        path = float(np.sum(np.concatenate(self._steps)))
        drift = self._last_position_error[:2]
        return {
            "est_velocity_rmse_mps": float(np.sqrt(np.mean(np.sum(velocity_error**2, axis=0)))),
            "est_horizontal_velocity_rmse_mps": float(np.sqrt(np.mean(np.sum(velocity_error[:2] ** 2, axis=0)))),
            "est_horizontal_velocity_bias_mps": float(np.linalg.norm(np.mean(velocity_error[:2], axis=1))),
            "est_xy_drift_ratio": float(np.linalg.norm(drift) / path) if path > 1e-9 else None,
            "est_xy_drift_m": float(np.linalg.norm(drift)),
            "est_z_drift_m": float(np.max(np.concatenate(self._z_errors))),
            "est_roll_pitch_rmse_deg": float(np.degrees(np.sqrt(np.mean(np.square(np.concatenate(self._tilt)))))),
            "est_yaw_drift_deg": float(np.degrees(np.max(np.concatenate(self._yaw)))),
        }


def EstimatorMetrics(true_states: np.ndarray, estimated_states: np.ndarray) -> dict:
    """Velocity RMSE, drift and attitude errors of an estimate, both as logged (columns [q; v] at equal times).

    est_velocity_rmse_mps: RMS of the base velocity error (3D); est_horizontal_velocity_rmse_mps: of its
    horizontal part; est_horizontal_velocity_bias_mps: the magnitude of its horizontal part's mean (what integrates
    into drift); est_xy_drift_ratio: the final horizontal position error over the horizontal path length;
    est_z_drift_m: the largest vertical position error; est_roll_pitch_rmse_deg: RMS of the tilt error (the
    attitude error's component about horizontal axes); est_yaw_drift_deg: the largest yaw error.
    """
    figures = EstimatorFigures()
    n = min(true_states.shape[1], estimated_states.shape[1])
    figures.add(np.arange(n, dtype=float), true_states, estimated_states)
    return figures.result()
