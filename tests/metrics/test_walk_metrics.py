"""The walk's metrics on known motions."""

import types

import numpy as np
import pytest

from hosc.metrics.walk_metrics import SwingAccelerationMetrics
from hosc.model.naming import NUM_POSITIONS


def test_the_swing_acceleration_metrics_compare_each_tick_with_the_acceleration_it_commanded():
    # A known motion: the swing leg's joints accelerate as c t (a ramp), and each tick commands the mean
    # acceleration of its own period. Logged as Drake logs a held output: the sample at t holds the tick at t - P.
    period, log_period, c = 0.0025, 0.01, 3.0
    plan = types.SimpleNamespace(segments=[types.SimpleNamespace(kind="swing", t0=0.2, t1=0.8, leg=1)])
    times = np.arange(0.0, 1.0 + 1e-9, log_period)
    states = np.zeros((NUM_POSITIONS + 18, len(times)))
    rows = [NUM_POSITIONS + 6 + 3 + j for j in range(3)]
    states[rows] = 0.5 * c * times**2
    log_times = np.arange(0.0, 1.0 + 1e-9, period)
    ticks = log_times - period
    qdd = np.zeros((18, len(log_times)))
    qdd[[r - NUM_POSITIONS for r in rows]] = c * (ticks + period / 2)
    metrics = SwingAccelerationMetrics(plan, times, states, log_times, qdd, period)
    assert metrics["swing_qdd_error_rms_radps2"] == pytest.approx(0.0, abs=1e-9)
    # The RMS of the true accelerations over the swing's intervals, c (t_k + t_k+1) / 2.
    centres = times[20:80] + log_period / 2
    assert metrics["swing_qdd_rms_radps2"] == pytest.approx(c * np.sqrt(np.mean(centres**2)), rel=1e-9)
    # Read one tick off (as if the sample at t held the tick at t), the ramp shows as an error of c P.
    shifted = SwingAccelerationMetrics(plan, times, states, log_times - period, qdd, period)
    assert shifted["swing_qdd_error_rms_radps2"] == pytest.approx(c * period, rel=1e-6)


def test_the_estimator_metrics_of_a_constant_velocity_offset():
    from hosc.metrics.estimator_metrics import EstimatorMetrics

    n = 200
    truth = np.zeros((NUM_POSITIONS + 18, n))
    truth[0] = 1.0  # identity attitude
    truth[4] = np.linspace(0.0, 1.0, n)  # 1 m along x
    truth[NUM_POSITIONS + 3] = 0.05
    estimate = truth.copy()
    estimate[NUM_POSITIONS + 3] += 0.003  # +3 mm/s in x
    estimate[NUM_POSITIONS + 4] -= 0.004  # -4 mm/s in y
    estimate[5, -1] += 0.01  # 1 cm off in y at the end
    metrics = EstimatorMetrics(truth, estimate)
    assert metrics["est_horizontal_velocity_bias_mps"] == pytest.approx(0.005)
    assert metrics["est_horizontal_velocity_rmse_mps"] == pytest.approx(0.005)
    assert metrics["est_xy_drift_m"] == pytest.approx(0.01)
    assert metrics["est_xy_drift_ratio"] == pytest.approx(0.01)
    # A zero-mean error has no bias, whatever its RMS.
    estimate[NUM_POSITIONS + 3] = truth[NUM_POSITIONS + 3] + 0.003 * np.where(np.arange(n) % 2, 1.0, -1.0)
    estimate[NUM_POSITIONS + 4] = truth[NUM_POSITIONS + 4]
    metrics = EstimatorMetrics(truth, estimate)
    assert metrics["est_horizontal_velocity_bias_mps"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["est_horizontal_velocity_rmse_mps"] == pytest.approx(0.003)


def test_the_benchmarks_timer_counts_each_call_once_for_the_innermost_system():
    from hosc.apps.bench import ExclusiveTimer

    now = [0]

    def clock():  # a clock that the calls below advance by known amounts
        return now[0]

    def spend(ns):
        now[0] += ns

    timer = ExclusiveTimer(clock)
    planner = timer.wrap("planner", lambda: spend(30))

    def update():
        spend(100)
        planner()  # evaluated from inside the controller's update
        spend(20)

    controller = timer.wrap("controller", update)
    controller()
    planner()
    assert timer.exclusive_ns == {"controller": 120, "planner": 60}
