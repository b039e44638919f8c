"""The trot's figures of hosc's metrics (docs/reference.md), from a run's state log and the trot's base references.

Steady trotting is where the base's reference speed and yaw rate are constant (the command reached, before the ramp
down):
its velocity tracking is the distance the base covers in each whole gait cycle of it against the command, in the
reference's heading (a trot's base sways within a cycle, so its instantaneous velocity is no measure of it), and its
yaw drift is how far the heading turns from the commanded turn, per 10 m walked; its cost of transport is the joints'
positive mechanical power (the commanded torques times the joints' velocities, at the state log's samples, each
with the torques of the last controller tick before it) integrated over it, over the robot's weight times the
distance walked.
"""

import numpy as np

from hosc.model.naming import NUM_POSITIONS
from hosc.planning.trot import TrotConfig

# How constant the reference velocity is over steady trotting [m/s, rad/s]: a ramp's step is acceleration x 2.5 ms.
_STEADY = 1e-9


class TrotFigures:
    """TrotMetrics over a run whose logs arrive in consecutive pieces (add), each starting where the last one ended."""

    def __init__(self, trot: TrotConfig, weight: float):
        """weight: the robot's weight [N], for the cost of transport."""
        self._trot, self._weight = trot, weight
        self._until = -np.inf
        # Per-sample values, one array per piece: time, x, y, heading (unwrapped), reference vx, vy, yaw rate.
        self._pieces = []
        self._last_raw = self._last_heading = None

    def add(
        self,
        times: np.ndarray,
        states: np.ndarray,
        base_references: np.ndarray,
        tau_times: np.ndarray,
        taus: np.ndarray,
    ) -> None:
        """The next piece of the state log (samples x [q; v] columns), the base references logged with it (19 x
        samples) and the commanded joint torques with their times (12 x ticks)."""
        new = np.flatnonzero(times > self._until)
        if not len(new):
            return
        w, qx, qy, qz = states[0:4, new]
        raw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        if self._last_raw is None:
            heading = np.unwrap(raw)
        else:
            heading = np.unwrap(np.concatenate([[self._last_raw], raw]))[1:] - self._last_raw + self._last_heading
        self._last_raw, self._last_heading = raw[-1], heading[-1]
        # The joints' positive mechanical power at each sample, with the torques of the last tick at or before it.
        power = np.zeros(len(new))
        if len(tau_times):
            tick = np.clip(np.searchsorted(tau_times, times[new], side="right") - 1, 0, len(tau_times) - 1)
            power = np.sum(np.maximum(taus[:, tick] * states[NUM_POSITIONS + 6 :, new], 0.0), axis=0)
        self._pieces.append(
            np.vstack([times[new], states[4, new], states[5, new], heading, base_references[[3, 4, 15]][:, new], power])
        )
        self._until = float(times[new[-1]])

    def result(self) -> dict:
        data = np.hstack(self._pieces) if self._pieces else np.zeros((8, 0))
        t, x, y, heading, vx, vy, yaw_rate, power = data
        metrics = {
            "trot_distance_m": float(np.hypot(x[-1] - x[0], y[-1] - y[0])) if len(t) else 0.0,
            "trot_turned_rad": float(heading[-1] - heading[0]) if len(t) else 0.0,
            "trot_steady_s": 0.0,
            "trot_velocity_rms_error_mps": None,
            "trot_velocity_max_error_mps": None,
            "trot_yaw_drift_rad_per_10m": None,
            "trot_cost_of_transport": None,
        }
        # The longest stretch of samples with the same nonzero reference velocity.
        speeds = np.hypot(vx, vy)
        same = np.r_[False, (np.abs(np.diff(speeds)) < _STEADY) & (np.abs(np.diff(yaw_rate)) < _STEADY)]
        same &= speeds > 0.0
        best, start = (0, 0), None
        for k in range(len(t)):
            if same[k] and start is None:
                start = k - 1
            if (not same[k] or k == len(t) - 1) and start is not None:
                end = k if same[k] else k - 1
                if t[end] - t[start] > t[best[1]] - t[best[0]]:
                    best = (start, end)
                start = None
        a, b = best
        if b <= a:
            return metrics
        speed = float(np.hypot(vx[a], vy[a]))
        cycle = self._trot.cycle_at(speed)
        metrics["trot_steady_s"] = float(t[b] - t[a])
        cycles = int((t[b] - t[a]) // cycle)
        if cycles < 1:
            return metrics
        errors = []
        for k in range(cycles):
            i = a + int(np.searchsorted(t[a : b + 1], t[a] + k * cycle))
            j = a + int(np.searchsorted(t[a : b + 1], t[a] + (k + 1) * cycle))
            j = min(j, b)
            # The base's mean velocity over the cycle, against the reference's, along the reference's direction
            # half-way through it (a turning trot's chord over a cycle is within 0.2 % of its arc at 0.3 rad/s).
            mean = np.array([x[j] - x[i], y[j] - y[i]]) / (t[j] - t[i])
            middle = (i + j) // 2
            direction = np.array([vx[middle], vy[middle]]) / speed
            errors.append(float(direction @ mean - speed))
        errors = np.array(errors)
        metrics["trot_velocity_rms_error_mps"] = float(np.sqrt(np.mean(errors**2)))
        metrics["trot_velocity_max_error_mps"] = float(np.abs(errors).max())
        walked = float(np.hypot(x[b] - x[a], y[b] - y[a]))
        if walked > 0:
            # The power's integral over the samples (each held over the interval after it).
            energy = float(np.sum(power[a:b] * np.diff(t[a : b + 1])))
            metrics["trot_cost_of_transport"] = energy / (self._weight * walked)
            turned = heading[b] - heading[a] - float(yaw_rate[a]) * (t[b] - t[a])
            metrics["trot_yaw_drift_rad_per_10m"] = float(abs(turned) / walked * 10.0)
        return metrics
