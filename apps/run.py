"""Runs one hosc scenario: StarlETH in Drake, viewed live in Meshcat or saved as an HTML recording.

Exit status: 0 for a completed run, 1 for a run that ended in a fall or a failure, 2 for bad input.
"""

import argparse
import json
import logging
import math
import os
import sys
import time

import numpy as np

import hosc

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
# A run longer than twice this [s] keeps only its last LOG_WINDOW to 2 LOG_WINDOW seconds of logs, and its metrics
# as figures gathered on the way (Simulation.Run's log_window): a long drive's memory does not grow with it.
LOG_WINDOW = 120.0
PROGRESS_WALL_PERIOD = 2.0  # s of wall time between progress lines


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hosc-run", description=__doc__)
    parser.add_argument("--scenario_file", help="scenario YAML (default: the packaged scenarios)")
    parser.add_argument("--scenario_name", required=True, help="named scenario, e.g. Stand")
    parser.add_argument("--scenario_text", default="{}", help="YAML mapping merged over the named scenario")
    parser.add_argument("--meshcat", action="store_true", help="serve the live view on localhost")
    parser.add_argument("--realtime", type=float, metavar="RATE", help="target realtime rate (default: run free)")
    parser.add_argument("--html_out", metavar="FILE", help="write a self-contained HTML recording")
    parser.add_argument("--metrics_out", metavar="FILE", help="write the run's metrics as JSON")
    parser.add_argument(
        "--plots_out",
        metavar="DIR",
        help=f"write plots (PNG) to this folder (of the run's last {LOG_WINDOW:g} to {2 * LOG_WINDOW:g} s if longer)",
    )
    parser.add_argument("--graphviz", metavar="FILE", help="write the diagram as a graphviz dot file")
    parser.add_argument("--verbose", action="store_true", help="show Drake's and the solvers' informational messages")
    return parser


def _finite_or_none(value):
    # Strict JSON has no Infinity or NaN: an unbounded figure (a foot that would have to pull) is null.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write_json(path: str, data: dict) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump({k: _finite_or_none(v) for k, v in data.items()}, f, indent=2, sort_keys=True, allow_nan=False)
        f.write("\n")
    os.replace(tmp, path)


def _write_plots(directory: str, simulation, context, title: str) -> list[str]:
    """base_height.png and joint_torques.png; `title` names the scenario and its overrides."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hosc.model.naming import JOINTS

    os.makedirs(directory, exist_ok=True)
    written = []
    state = simulation.state_log.FindLog(context)
    tau = simulation.tau_log.FindLog(context)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(state.sample_times(), state.data()[6], label="base height")
    ax.axhline(simulation.q0[6], color="k", lw=0.8, ls="--", label="initial")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("base height above the world's z = 0 [m]", fontsize=8)
    ax.set_title(f"{title}: base height", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(os.path.join(directory, "base_height.png"))
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, name in enumerate(JOINTS):
        axes[j % 3].plot(tau.sample_times(), tau.data()[j], lw=0.8, label=name.split("_")[0])
    for ax, joint_type in zip(axes, ("HAA", "HFE", "KFE"), strict=True):
        ax.set_ylabel(f"{joint_type} torque command [N m]", fontsize=8)
        ax.grid(alpha=0.3)
    # One legend (the legs), beside the plots, where it covers no trace.
    axes[0].legend(title="leg", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: joint torque commands (tau_desired)", fontsize=10)
    fig.tight_layout()
    written.append(os.path.join(directory, "joint_torques.png"))
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    return written


def _check_outputs(args) -> str | None:
    """What is wrong with an output path, found before the simulation rather than after it; None if nothing."""
    for flag, path in (
        ("--metrics_out", args.metrics_out),
        ("--html_out", args.html_out),
        ("--graphviz", args.graphviz),
    ):
        if path is None:
            continue
        folder = os.path.dirname(os.path.abspath(path))
        if os.path.isdir(path):
            return f"{flag}={path} is a folder; give a file name"
        if not os.path.isdir(folder):
            return f"{flag}={path}: the folder {folder} does not exist"
        if not os.access(folder, os.W_OK):
            return f"{flag}={path}: the folder {folder} is not writable"
    if args.plots_out is not None:
        if os.path.exists(args.plots_out) and not os.path.isdir(args.plots_out):
            return f"--plots_out={args.plots_out} is a file; give a folder"
        try:
            os.makedirs(args.plots_out, exist_ok=True)
        except OSError as error:
            return f"--plots_out={args.plots_out}: cannot create the folder ({error.strerror})"
    return None


def run(args) -> int:
    problem = _check_outputs(args)
    if problem is not None:
        print(f"hosc-run: error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenario = hosc.load_scenario(
            filename=args.scenario_file,
            scenario_name=args.scenario_name,
            scenario_text=args.scenario_text,
        )
    except ValueError as error:
        print(f"hosc-run: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.realtime is not None and not args.realtime > 0:
        print(f"hosc-run: error: --realtime={args.realtime} must be > 0", file=sys.stderr)
        return EXIT_BAD_INPUT

    from pydrake.geometry import Meshcat, MeshcatParams

    from hosc.control import kernels

    metrics = {"scenario": args.scenario_name}
    if not args.verbose:
        # Drake logs through Python's logging (the "drake" logger): its informational lines, such as Meshcat's
        # "listening for connections" when only a recording was asked for, only with --verbose.
        logging.getLogger("drake").setLevel(logging.WARNING)
    meshcat = None
    if args.meshcat or args.html_out:
        meshcat = Meshcat(MeshcatParams(host="localhost"))
        if args.meshcat:
            print(f"hosc-run: Meshcat is at {meshcat.web_url()}", flush=True)
    # Live, a replanning walk follows the sliders in the Meshcat page (they start at the scenario's command); a
    # walk with a fixed step_length (Fig. 4's) keeps its step, and the continuous base and a walk that does not
    # replan (gait.anchor_to_feet: false) are planned once.
    gait = scenario.gait
    teleop = (
        args.meshcat
        and scenario.plan.kind == "walk"
        and gait.base_motion == "stop_and_go"
        and gait.anchor_to_feet
        and gait.step_length == 0
    )
    if teleop and gait.kind == "trot":
        print(
            "hosc-run: the sliders in the Meshcat page command the trot (followed at gait.trot.acceleration)",
            flush=True,
        )
    elif teleop:
        print("hosc-run: the sliders in the Meshcat page command the walk at each touchdown", flush=True)
    try:
        simulation = hosc.MakeSimulation(scenario, meshcat=meshcat, teleop=teleop)
    except (ValueError, RuntimeError) as error:
        print(f"hosc-run: error: {error}", file=sys.stderr)
        if args.metrics_out:
            _write_json(args.metrics_out, {**metrics, "error": str(error), "fell": False})
        return EXIT_BAD_INPUT
    if meshcat is not None:
        # Look at the robot from the front left, a little above it.
        target = simulation.q0[4:7]
        meshcat.SetCameraPose(target + np.array([1.1, 1.3, 0.55]), target)
    if args.graphviz:
        with open(args.graphviz, "w") as f:
            f.write(simulation.diagram.GetGraphvizString(max_depth=2))

    controller = scenario.controller
    if (
        controller.kind == "hybrid_osc"
        and controller.implementation == "compiled"
        and not kernels.CompiledCodeIsCached()
    ):
        print(
            "hosc-run: compiling the controller's numerical core (the first run after an install; about a minute on "
            "2 cores, then cached)",
            flush=True,
        )
    duration = scenario.simulation_duration
    last_print = [time.perf_counter()]

    def progress(t, wall_time):
        now = time.perf_counter()
        if now - last_print[0] >= PROGRESS_WALL_PERIOD:
            last_print[0] = now
            print(f"hosc-run: t = {t:.2f} / {duration:.2f} s, realtime factor {t / wall_time:.2f}", flush=True)

    def start_recording():
        if meshcat is not None and args.html_out:
            meshcat.StartRecording(frames_per_second=1.0 / scenario.visualization.publish_period)

    # Over CAN a warm-up would send frames, so there the first ticks load the compiled code.
    result = simulation.Run(
        duration, realtime_rate=args.realtime, progress=progress, before_start=start_recording, log_window=LOG_WINDOW
    )
    context, error = result.context, result.error
    sim_time = context.get_time()
    metrics.update(result.metrics)
    wall_time = metrics["wall_time_s"]
    if scenario.hardware != "sim":
        # The CAN path's figures; closing it writes out its log file.
        metrics.update(simulation.sea.Metrics(simulation.sea.GetMyContextFromRoot(context)))
        simulation.sea.Close()
    if error is not None:
        metrics["error"] = error
        print(f"hosc-run: the simulation failed at t = {sim_time:.3f} s: {error}", file=sys.stderr)

    # Everything below writes what the run has, also after a fall or a failure.
    if meshcat is not None and args.html_out:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        with open(args.html_out, "w") as f:
            f.write(meshcat.StaticHtml())
    if args.metrics_out:
        _write_json(args.metrics_out, metrics)
    if args.plots_out:
        title = args.scenario_name + (
            f" {args.scenario_text.strip()}"
            if args.scenario_text and args.scenario_text.strip() not in ("", "{}")
            else ""
        )
        _write_plots(args.plots_out, simulation, context, title)
    if metrics["fell"]:
        print(f"hosc-run: fell at t = {sim_time:.3f} s: {metrics['fall_reason']}", file=sys.stderr)
        return EXIT_FAILED
    if error is not None:
        return EXIT_FAILED
    print(
        f"hosc-run: {args.scenario_name} ran {sim_time:.2f} s in {wall_time:.2f} s "
        f"(realtime factor {metrics['realtime_factor']:.2f}); fell: false",
        flush=True,
    )
    short = metrics.get("distance_short_m")
    if short is not None and sim_time < simulation.plan.duration():
        # Asked for: the scenario's simulation_duration ends the run before the walk.
        print(
            f"hosc-run: the run ended at t = {sim_time:.2f} s, before the walk's end at "
            f"{simulation.plan.duration():.2f} s (simulation_duration); the base travelled "
            f"{metrics['distance_m']:.3f} m",
            file=sys.stderr,
        )
    elif short is not None and short > scenario.gait.support_margin and not teleop:
        # A walk whose base ends further behind the plan's than the plan's own margin inside the support
        # triangles did not walk what was asked (its feet landed short, and the replans followed them). Driven by
        # the sliders, the walk goes where the user takes it.
        print(
            f"hosc-run: the walk ended {short:.3f} m short: the base travelled {metrics['distance_m']:.3f} m of the "
            f"planned {metrics['distance_m'] + short:.3f} m",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return EXIT_OK


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    hosc.LimitBlasThreads()
    sys.exit(run(args))


if __name__ == "__main__":
    main()
