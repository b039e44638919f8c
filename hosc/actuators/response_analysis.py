"""Step-response figures and sine-fit gains, for the actuator bench (Fig. 6) and its tests."""

import numpy as np


def SineGain(t: np.ndarray, y: np.ndarray, frequency: float, amplitude: float, settle_periods: int = 2) -> float:
    """|Y| / amplitude at `frequency`: least-squares fit of y to a sine and cosine after the first periods."""
    keep = t >= settle_periods / frequency
    w = 2 * np.pi * frequency * t[keep]
    basis = np.column_stack([np.sin(w), np.cos(w), np.ones_like(w)])
    coefficients = np.linalg.lstsq(basis, y[keep], rcond=None)[0]
    return float(np.hypot(coefficients[0], coefficients[1]) / amplitude)


def Bandwidth(frequencies: np.ndarray, gains: np.ndarray, level: float = 1 / np.sqrt(2)) -> float:
    """The first frequency where the gain falls below `level` (-3 dB), interpolated in log frequency."""
    for i in range(1, len(frequencies)):
        if gains[i] < level <= gains[i - 1]:
            a = (gains[i - 1] - level) / (gains[i - 1] - gains[i])
            return float(np.exp(np.log(frequencies[i - 1]) + a * (np.log(frequencies[i]) - np.log(frequencies[i - 1]))))
    return float("nan") if gains[0] < level else float(frequencies[-1])


def StepFigures(t: np.ndarray, y: np.ndarray, step: float, t_step: float = 0.0) -> dict:
    """Rise time (10-90 %), overshoot [fraction] and 5 % settling time of a step of size `step` at t_step."""
    after = t >= t_step
    t, y = t[after] - t_step, y[after]
    y = y / step
    rise_start = t[np.argmax(y >= 0.1)]
    rise_end = t[np.argmax(y >= 0.9)] if np.any(y >= 0.9) else np.inf
    outside = np.flatnonzero(np.abs(y - 1.0) > 0.05)
    settling = t[outside[-1] + 1] if len(outside) and outside[-1] + 1 < len(t) else (np.inf if len(outside) else 0.0)
    return {
        "rise_time_s": float(rise_end - rise_start),
        "overshoot": float(max(y.max() - 1.0, 0.0)),
        "settling_time_s": float(settling),
    }
