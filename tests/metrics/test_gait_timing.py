"""The run monitor's gait timing (realized duty factor and cycle, slide per stance, touchdown timing against the plan)
on contact sequences written by hand, sampled as the monitor samples (every 4 ms)."""

import numpy as np
import pytest

from hosc.metrics.run_monitor import MIN_AIR_TIME, GaitTimingMetrics, GaitTimingSample, InitialFigures

PERIOD = 0.004


def _run(contact, planned=None, slide_speed=0.0, duration=None):
    """Samples foot 0 (the others stand) over [0, duration): contact(t) and planned(t) say whether it touches the
    ground and whether the plan has it in support; it slides at slide_speed whenever it touches."""
    m = InitialFigures()
    for k in range(int(round(duration / PERIOD))):
        t = k * PERIOD
        speeds = {i: 0.0 for i in (1, 2, 3)}
        if contact(t):
            speeds[0] = slide_speed
        support = None if planned is None else np.array([1.0 if planned(t) else 0.0, 1.0, 1.0, 1.0])
        GaitTimingSample(m, t, speeds, support, PERIOD)
    return GaitTimingMetrics(m)


def _periodic(t, cycle, stance, offset=0.0):
    """A foot that stands until `offset`, then in every cycle swings for cycle - stance and stands for stance."""
    phase = (t - offset) % cycle
    return t < offset or phase >= cycle - stance - 1e-9


def test_a_regular_gait_gives_its_duty_factor_and_cycle():
    cycle, stance = 0.6, 0.36  # the trot's: duty factor 0.6
    figures = _run(lambda t: _periodic(t, cycle, stance, offset=0.2), duration=0.2 + 5 * cycle + 0.1)
    # Five touchdowns; the first stance after each of the first four is complete.
    assert figures["stances_completed"] == 4
    # A stance is counted from its first sample in contact to its last: one sample less than its duration.
    assert figures["duty_factor"] == pytest.approx((stance - PERIOD) / cycle, abs=1e-9)
    assert figures["gait_cycle_mean_s"] == pytest.approx(cycle, abs=1e-9)
    # With no plan nothing is timed.
    assert figures["touchdowns_timed"] == 0
    assert figures["touchdown_timing_mean_error_s"] is None


def test_a_bounce_shorter_than_the_least_air_time_is_no_step():
    cycle, stance = 0.6, 0.36

    def contact(t):
        # Each touchdown bounces: off the ground for 12 ms, 8 ms after it.
        phase = (t - 0.2) % cycle
        bounce = cycle - stance + 0.008 <= phase < cycle - stance + 0.02
        return _periodic(t, cycle, stance, offset=0.2) and not bounce

    assert 0.012 < MIN_AIR_TIME
    figures = _run(contact, duration=0.2 + 5 * cycle + 0.1)
    assert figures["stances_completed"] == 4
    assert figures["gait_cycle_mean_s"] == pytest.approx(cycle, abs=1e-9)


def test_the_slide_per_stance_is_its_slip_speed_integrated():
    cycle, stance = 0.6, 0.36
    figures = _run(lambda t: _periodic(t, cycle, stance, offset=0.2), slide_speed=0.01, duration=0.2 + 3 * cycle + 0.1)
    # Each stance has stance / PERIOD samples in contact, each sliding 0.01 m/s for 4 ms.
    assert figures["foot_slip_mean_m"] == pytest.approx(0.01 * stance, rel=1e-6)


@pytest.mark.parametrize("lead", [-0.032, 0.0, 0.02])
def test_touchdowns_are_timed_against_the_plans_early_or_late(lead):
    # The plan lifts the foot at 0.2 s and sets it down at 0.44 s, every 0.6 s; the foot lands `lead` s after the
    # plan's touchdown (negative: early) and lifts off with the plan.
    cycle, swing = 0.6, 0.24

    def planned(t):
        return t < 0.2 or (t - 0.2) % cycle >= swing - 1e-9

    def contact(t):
        return t < 0.2 or (t - 0.2) % cycle >= swing + lead - 1e-9

    figures = _run(contact, planned, duration=0.2 + 4 * cycle)
    assert figures["touchdowns_timed"] == 4
    assert figures["touchdown_timing_mean_error_s"] == pytest.approx(lead, abs=1e-9)
    assert figures["touchdown_timing_rms_error_s"] == pytest.approx(abs(lead), abs=1e-9)
    assert figures["touchdown_timing_max_error_s"] == pytest.approx(abs(lead), abs=1e-9)


def test_given_the_plan_a_bounce_or_a_lost_contact_in_its_stance_is_counted_and_is_no_step():
    cycle, swing = 0.6, 0.24

    def planned(t):
        return t < 0.2 or (t - 0.2) % cycle >= swing - 1e-9

    def contact(t):
        # Each touchdown bounces off the ground for 40 ms (longer than MIN_AIR_TIME), 20 ms after it.
        phase = (t - 0.2) % cycle
        return t < 0.2 or (phase >= swing - 1e-9 and not swing + 0.02 <= phase < swing + 0.06)

    assert 0.04 >= MIN_AIR_TIME
    figures = _run(contact, planned, duration=0.2 + 4 * cycle + 0.1)
    assert figures["stance_contacts_regained"] == 4
    assert figures["stances_completed"] == 3
    assert figures["gait_cycle_mean_s"] == pytest.approx(cycle, abs=1e-9)
    assert figures["touchdown_timing_mean_error_s"] == pytest.approx(0.0, abs=1e-9)
    # Without the plan the same contacts are steps of their own.
    assert _run(contact, duration=0.2 + 4 * cycle + 0.1)["stances_completed"] == 7
