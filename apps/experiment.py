"""Reproduces one of the paper's results and writes results.json, plots (PNG) and a report.

Available: fig4 (swing-leg compensation, Sec. VII-C: base tracking error during swings against swing duration
for the compensation methods of Sec. V) and fig6 (the low-level position controller of Sec. VIII-B: LQG
against the cascaded structure of Fig. 2, step responses and bandwidth against amplitude). The other figures
come with the parts they need.
"""

import argparse
import html
import json
import os
import sys
import time

import numpy as np

from hosc import LimitBlasThreads

EXPERIMENTS = ("fig4", "fig6")
PLANNED = ("fig5", "fig7", "fig9", "robustness", "all")
FIG4_DURATIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # s
FIG4_METHODS = ("none", "measured", "estimated", "predicted")
FIG6_AMPLITUDES = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6)  # rad
FIG6_FREQUENCIES = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 14.0, 17.0, 20.0, 25.0])
BENCH_INERTIA = 0.05  # kg m^2: a leg about the hip, as on the ScarlETH bench


def _claim(claim_id, statement, measured, target, holds):
    return {"id": claim_id, "statement": statement, "measured": measured, "target": target, "holds": bool(holds)}


def _strict(value):
    """The value with NaN and infinities as None (null), recursively: results.json is strict JSON. A trial
    that fell or failed has no error figure (null), and its claim does not hold."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def RunFig6(out: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hosc.diagrams.sea_bench import RunSeaBench, SineGainOnBench
    from hosc.response_analysis import Bandwidth, StepFigures
    from hosc.sea_actuators import SeaParameters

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

    small, large = bandwidths[FIG6_AMPLITUDES[0]], bandwidths[FIG6_AMPLITUDES[-1]]
    lqg, cascade = steps["position"], steps["cascaded"]
    claims = [
        _claim(
            "fig6a_damping",
            "LQG overshoots far less than the cascaded controller of the same rise time",
            {"lqg": lqg["overshoot"], "cascaded": cascade["overshoot"]},
            "LQG < 0.10 and < half the cascaded one",
            lqg["overshoot"] < 0.10 and lqg["overshoot"] < 0.5 * cascade["overshoot"],
        ),
        _claim(
            "fig6a_settling",
            "LQG settles much sooner (5 % band) than the cascaded controller",
            {"lqg_s": lqg["settling_time_s"], "cascaded_s": cascade["settling_time_s"]},
            "ratio <= 0.5",
            lqg["settling_time_s"] <= 0.5 * cascade["settling_time_s"],
        ),
        _claim(
            "fig6a_rise",
            "both have about the same rise time (saturation)",
            {"lqg_s": lqg["rise_time_s"], "cascaded_s": cascade["rise_time_s"]},
            "within 30 %",
            abs(lqg["rise_time_s"] - cascade["rise_time_s"]) <= 0.3 * cascade["rise_time_s"],
        ),
        _claim(
            "fig6b_small_signal",
            "position bandwidth close to 10 Hz for small amplitudes",
            small,
            "8 to 12 Hz",
            8.0 <= small <= 12.0,
        ),
        _claim(
            "fig6b_large_signal", "bandwidth drops to about 4 Hz at 0.6 rad", large, "3 to 6 Hz", 3.0 <= large <= 6.0
        ),
        _claim(
            "torque_bandwidth",
            "torque bandwidth about 11 Hz (Sec. II)",
            torque_bandwidth,
            "9 to 13 Hz",
            9.0 <= torque_bandwidth <= 13.0,
        ),
    ]
    return {"claims": claims, "metrics": metrics}


def Fig4Trials(durations=FIG4_DURATIONS, methods=FIG4_METHODS, distance: float = 2.0) -> dict:
    """Scenario texts of the Fig. 4 sweep: FlatWalk with a fixed step and only the swing duration varied."""
    from hosc.scenario import dump_scenario, load_scenario

    trials = {}
    for duration in durations:
        for method in methods:
            override = {
                "gait": {"swing_duration": duration, "distance": distance, "step_length": 0.125},
                "controller": {"compensation": method},
                "simulation_duration": 200.0,
            }
            scenario = load_scenario(scenario_name="FlatWalk", scenario_text=json.dumps(override))
            trials[f"{method}_{duration:.1f}"] = dump_scenario(scenario)
    return trials


def RunTrials(trials: dict, out: str, workers: int) -> dict:
    """Runs each trial once, in `workers` processes; each result is written as it completes, and finished
    trials found in out/trials are not rerun (an interrupted sweep resumes)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from hosc.trial import RunTrial

    folder = os.path.join(out, "trials")
    os.makedirs(folder, exist_ok=True)
    results = {}
    todo = {}
    for key, text in trials.items():
        path = os.path.join(folder, f"{key}.json")
        if os.path.exists(path):
            with open(path) as f:
                results[key] = json.load(f)
        else:
            todo[key] = text
    done, start = len(results), time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(RunTrial, text): key for key, text in todo.items()}
        for future in as_completed(futures):
            key = futures[future]
            results[key] = future.result()
            _write_atomic(os.path.join(folder, f"{key}.json"), json.dumps(_strict(results[key]), indent=2) + "\n")
            done += 1
            failed = sum(1 for r in results.values() if "error" in r)
            elapsed = time.perf_counter() - start
            remaining = elapsed / max(done - (len(trials) - len(todo)), 1) * (len(trials) - done)
            print(
                f"hosc-experiment: {done}/{len(trials)} trials done, {failed} failed, about {remaining:.0f} s left",
                flush=True,
            )
    return results


def RunFig4(out: str, workers: int, durations=FIG4_DURATIONS, methods=FIG4_METHODS, distance: float = 2.0) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out, exist_ok=True)
    results = RunTrials(Fig4Trials(durations, methods, distance), out, workers)

    def error(method, duration):
        r = results[f"{method}_{duration:.1f}"]
        if "error" in r or r.get("fell", True):
            return float("nan")
        return r["base_pos_swing_mean_abs_error_m"]

    table = {m: {f"{d:.1f}": error(m, d) for d in durations} for m in methods}
    fig, ax = plt.subplots(figsize=(7, 4))
    for method in methods:
        ax.plot(
            durations,
            [1000 * error(method, d) for d in durations],
            marker="x" if method == "none" else "o",
            label=method,
        )
    ax.set_xlabel("swing duration [s]")
    ax.set_ylabel("mean |base position error| during swing [mm]")
    ax.set_title(f"Swing-leg compensation, {distance} m static walks on SEAs (cf. Fig. 4)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig4_compensation.png"), dpi=120)
    plt.close(fig)

    fast, slow = f"{min(durations):.1f}", f"{max(durations):.1f}"
    compensating = [m for m in methods if m != "none"]
    claims = []
    if "none" in methods:
        none_fast, none_slow = table["none"][fast], table["none"][slow]
        claims.append(
            _claim(
                "fig4_none_grows",
                "without compensation the error grows for fast swings",
                {"fast": none_fast, "slow": none_slow},
                "fast >= 2 x slow",
                none_fast >= 2 * none_slow,
            )
        )
        for m in compensating:
            claims.append(
                _claim(
                    f"fig4_{m}_beats_none",
                    f"{m} compensation beats none for fast swings",
                    {m: table[m][fast], "none": none_fast},
                    "none >= 1.5 x " + m,
                    none_fast >= 1.5 * table[m][fast],
                )
            )
        at_slow = [table[m][slow] for m in methods]
        claims.append(
            _claim(
                "fig4_slow_equal",
                "for slow swings all methods are about equal",
                {m: table[m][slow] for m in methods},
                "within 30 % of each other",
                max(at_slow) <= 1.3 * min(at_slow),
            )
        )
    for m in compensating:
        values = list(table[m].values())
        claims.append(
            _claim(
                f"fig4_{m}_flat",
                f"{m}: nearly independent of the swing duration",
                {"min": min(values), "max": max(values)},
                "varies by less than 50 %",
                max(values) <= 1.5 * min(values),
            )
        )
    return {"claims": claims, "metrics": {"base_pos_swing_mean_abs_error_m": table, "trials": results}}


def _report(name: str, out: str, results: dict) -> None:
    rows = "\n".join(
        f"| {c['id']} | {c['statement']} | {json.dumps(c['measured'])} | {c['target']} | "
        f"{'holds' if c['holds'] else 'does not hold'} |"
        for c in results["claims"]
    )
    images = sorted(f for f in os.listdir(out) if f.endswith(".png"))
    markdown = (
        f"# {name}\n\n| claim | statement | measured | target | result |\n|---|---|---|---|---|\n{rows}\n\n"
        + "\n".join(f"![{image}]({image})" for image in images)
        + "\n"
    )
    _write_atomic(os.path.join(out, "report.md"), markdown)
    table = "".join(
        f"<tr><td>{html.escape(c['id'])}</td><td>{html.escape(c['statement'])}</td>"
        f"<td>{html.escape(json.dumps(c['measured']))}</td><td>{html.escape(c['target'])}</td>"
        f"<td>{'holds' if c['holds'] else 'does not hold'}</td></tr>"
        for c in results["claims"]
    )
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{name}</title></head><body>"
        f"<h1>{name}</h1><table border='1' cellpadding='4'><tr><th>claim</th><th>statement</th>"
        f"<th>measured</th><th>target</th><th>result</th></tr>{table}</table>"
        + "".join(f"<p><img src='{image}'></p>" for image in images)
        + "</body></html>"
    )
    _write_atomic(os.path.join(out, "report.html"), page)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="hosc-experiment", description=__doc__)
    parser.add_argument("name", help=f"experiment: {', '.join(EXPERIMENTS)}")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (for sweeps)")
    parser.add_argument("--scheduler", help="Dask scheduler address (for sweeps)")
    parser.add_argument("--seeds", type=int, default=1, help="random seeds per configuration (for sweeps)")
    args = parser.parse_args(argv)
    if args.name not in EXPERIMENTS:
        later = f" ({args.name} is not available yet)" if args.name in PLANNED else ""
        print(
            f"hosc-experiment: error: unknown experiment {args.name!r}{later}; available: {', '.join(EXPERIMENTS)}",
            file=sys.stderr,
        )
        return 2
    if args.workers < 1 or args.seeds < 1:
        print("hosc-experiment: error: --workers and --seeds must be >= 1", file=sys.stderr)
        return 2
    LimitBlasThreads()
    start = time.perf_counter()
    results = RunFig4(args.out, args.workers) if args.name == "fig4" else RunFig6(args.out)
    results["wall_time_s"] = time.perf_counter() - start
    results = _strict(results)
    _write_atomic(os.path.join(args.out, "results.json"), json.dumps(results, indent=2, allow_nan=False) + "\n")
    _report(args.name, args.out, results)
    for claim in results["claims"]:
        print(
            f"{'holds' if claim['holds'] else 'FAILS'}  {claim['id']}: {claim['statement']} "
            f"(measured {json.dumps(claim['measured'])}, target {claim['target']})"
        )
    print(f"hosc-experiment: wrote {args.out}/results.json, report.md, report.html and plots")
    return 0 if all(c["holds"] for c in results["claims"]) else 1


if __name__ == "__main__":
    sys.exit(main())
