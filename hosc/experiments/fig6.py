"""Fig. 6 (Sec. VIII-B): the series elastic actuator's LQG position control against the cascaded PD of Fig. 2, step
responses and bandwidth over the amplitude, on the single-joint bench."""

import os

import numpy as np

from hosc.experiments.common import CALIBRATION, Claim, Pyplot, Sweep

FIG6_AMPLITUDES = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6)  # rad
FIG6_FREQUENCIES = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 14.0, 17.0, 20.0, 25.0])
BENCH_INERTIA = 0.05  # kg m^2: a leg about the hip, as on the ScarlETH bench


def RunFig6(out: str, sweep: Sweep | None = None) -> dict:
    """Fig. 6 (Sec. VIII-B): the SEA's LQG position controller against the cascade of Fig. 2 on one joint."""
    plt = Pyplot()

    from hosc.actuators.response_analysis import Bandwidth, StepFigures
    from hosc.actuators.sea import SeaParameters
    from hosc.diagrams.sea_bench import RunSeaBench, SineGainOnBench

    parameters = SeaParameters()
    os.makedirs(out, exist_ok=True)
    metrics: dict = {"parameters": {k: float(v) for k, v in vars(parameters).items()}}

    # Fig. 6a: a 0.1 rad step with the LQG position controller and with the cascade of Fig. 2.
    step = 0.1
    fig, ax = plt.subplots(figsize=(7, 3.8))
    steps = {}
    for mode, label in (("position", "LQG position control"), ("cascaded", "cascaded PD -> torque loop")):
        run = RunSeaBench(
            mode=mode,
            parameters=parameters,
            link_inertia=BENCH_INERTIA,
            duration=3.0,
            q_des=lambda t: step if t >= 0.1 else 0.0,
        )
        steps[mode] = StepFigures(run.t, run.q, step, 0.1)
        ax.plot(run.t - 0.1, run.q, label=label)
    ax.axhline(step, color="k", lw=0.8, ls="--")
    ax.set_xlim(-0.05, 1.0)
    ax.set_xlabel("time after the step [s]")
    ax.set_ylabel("joint angle [rad]")
    ax.set_title("Step response, one SEA driving a 0.05 kg m^2 link (cf. Fig. 6a)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig6a_step.png"), dpi=120)
    plt.close(fig)
    metrics["step"] = steps

    # Fig. 6b: gain against frequency for several amplitudes (stepped sines), and the -3 dB bandwidth.
    def gain(mode, frequency, amplitude):
        return SineGainOnBench(
            mode=mode, parameters=parameters, link_inertia=BENCH_INERTIA, frequency=frequency, amplitude=amplitude
        )

    gains = {a: [gain("position", f, a) for f in FIG6_FREQUENCIES] for a in FIG6_AMPLITUDES}
    bandwidths = {a: Bandwidth(FIG6_FREQUENCIES, np.array(row)) for a, row in gains.items()}
    torque_gains = [gain("torque", f, 2.0) for f in FIG6_FREQUENCIES]
    torque_bandwidth = Bandwidth(FIG6_FREQUENCIES, np.array(torque_gains))
    metrics["position_gain"] = {str(a): g for a, g in gains.items()}
    metrics["position_bandwidth_hz"] = {str(a): b for a, b in bandwidths.items()}
    metrics["torque_gain_locked"] = torque_gains
    metrics["torque_bandwidth_locked_hz"] = torque_bandwidth
    metrics["frequencies_hz"] = FIG6_FREQUENCIES.tolist()

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for amplitude, row in gains.items():
        ax1.semilogx(FIG6_FREQUENCIES, 20 * np.log10(row), marker="o", ms=3, label=f"{amplitude} rad")
    ax1.semilogx(FIG6_FREQUENCIES, 20 * np.log10(torque_gains), "k--", label="torque loop, output locked")
    ax1.axhline(-3.0, color="gray", lw=0.8)
    ax1.set_xlabel("frequency [Hz]")
    ax1.set_ylabel("gain [dB]")
    ax1.set_title("LQG position tracking by amplitude (cf. Fig. 6b)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3, which="both")
    ax2.plot(list(bandwidths), list(bandwidths.values()), marker="o")
    ax2.set_xlabel("amplitude [rad]")
    ax2.set_ylabel("-3 dB bandwidth [Hz]")
    ax2.set_title("Bandwidth falls with amplitude (saturation)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig6b_bandwidth.png"), dpi=120)
    plt.close(fig)

    return {"claims": Fig6Claims(steps, bandwidths, torque_bandwidth), "metrics": metrics}


def Fig6Claims(steps: dict, bandwidths: dict, torque_bandwidth: float) -> list:
    """Fig. 6's claims from the step figures of each controller (response_analysis.StepFigures), the position
    bandwidth per amplitude and the locked-output torque bandwidth. The actuator's parameters were tuned to the
    paper's figures (models/starleth/README.md): K_tau to the torque bandwidth, the LQR weights to the small-signal
    bandwidth, the gear speed limit to the large-signal one and the cascade's PD gains to the LQG's rise time, so
    those claims are calibrations; only the damping and the settling are outcomes."""
    small, large = bandwidths[FIG6_AMPLITUDES[0]], bandwidths[FIG6_AMPLITUDES[-1]]
    lqg, cascade = steps["position"], steps["cascaded"]
    return [
        Claim(
            "fig6a_damping",
            "LQG overshoots far less than the cascaded controller of the same rise time",
            {"lqg": lqg["overshoot"], "cascaded": cascade["overshoot"]},
            "LQG < 0.10 and < half the cascaded one",
            lqg["overshoot"] < 0.10 and lqg["overshoot"] < 0.5 * cascade["overshoot"],
        ),
        Claim(
            "fig6a_settling",
            "LQG settles much sooner (5 % band) than the cascaded controller",
            {"lqg_s": lqg["settling_time_s"], "cascaded_s": cascade["settling_time_s"]},
            "ratio <= 0.5",
            lqg["settling_time_s"] <= 0.5 * cascade["settling_time_s"],
        ),
        Claim(
            "fig6a_rise",
            "both have about the same rise time (saturation)",
            {"lqg_s": lqg["rise_time_s"], "cascaded_s": cascade["rise_time_s"]},
            "within 30 %",
            abs(lqg["rise_time_s"] - cascade["rise_time_s"]) <= 0.3 * cascade["rise_time_s"],
            label=CALIBRATION,
        ),
        Claim(
            "fig6b_small_signal",
            "position bandwidth close to 10 Hz for small amplitudes",
            small,
            "8 to 12 Hz",
            8.0 <= small <= 12.0,
            label=CALIBRATION,
        ),
        Claim(
            "fig6b_large_signal",
            "bandwidth drops to about 4 Hz at 0.6 rad",
            large,
            "3 to 6 Hz",
            3.0 <= large <= 6.0,
            label=CALIBRATION,
        ),
        Claim(
            "torque_bandwidth",
            "torque bandwidth about 11 Hz (Sec. II)",
            torque_bandwidth,
            "9 to 13 Hz",
            9.0 <= torque_bandwidth <= 13.0,
            label=CALIBRATION,
        ),
    ]


# The compensations of Sec. V-A to V-D; `measured` differentiates StarlETH's 14-bit encoders, as the SEA model
# quantizes them, and `measured_ideal` ideal ones (the paper finds double differentiation "inapplicable in
# practice due to sensor noise" (Sec. V-B), while its simulated Fig. 4 shows it working).
FIG4_CONTROLLERS = {
    "none": {"compensation": "none"},
    "measured": {"compensation": "measured"},
    "measured_ideal": {"compensation": "measured", "measured_encoder_resolution": 0.0},
    "estimated": {"compensation": "estimated"},
    "predicted": {"compensation": "predicted"},
}
