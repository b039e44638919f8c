"""hosc-run as a user runs it: every shipped scenario, its outputs, and its answers to bad input."""

import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

from hosc.metrics import METRICS
from hosc.scenario import default_scenario_file, load_scenario, scenario_names


def _run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "hosc.apps.run", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario_names(default_scenario_file()))
def test_every_shipped_scenario_runs_briefly(tmp_path, name):
    metrics_path = tmp_path / "m.json"
    result = _run(
        "--scenario_name",
        name,
        "--scenario_text",
        "{simulation_duration: 0.25}",
        "--metrics_out",
        str(metrics_path),
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads(metrics_path.read_text())
    assert metrics["scenario"] == name
    assert set(metrics) <= set(METRICS)  # every key is documented (docs/reference.md)
    assert metrics["fell"] is False
    assert metrics["sim_time_s"] == pytest.approx(0.25)
    assert metrics["realtime_factor"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["StemStand", "Balance", "StemShift"])
def test_the_controller_scenarios_run_briefly_on_series_elastic_actuators(tmp_path, name):
    metrics_path = tmp_path / "m.json"
    result = _run(
        "--scenario_name",
        name,
        "--scenario_text",
        "{simulation_duration: 0.25, actuators: sea}",
        "--metrics_out",
        str(metrics_path),
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(metrics_path.read_text())["fell"] is False


@pytest.mark.slow
def test_graphviz_names_the_plant_and_the_controller(tmp_path):
    dot = tmp_path / "d.dot"
    result = _run(
        "--scenario_name",
        "Stand",
        "--scenario_text",
        "{simulation_duration: 0.01}",
        "--graphviz",
        str(dot),
    )
    assert result.returncode == 0, result.stderr
    text = dot.read_text()
    assert text.startswith("digraph")
    assert "plant" in text and "controller" in text


@pytest.mark.slow
def test_metrics_plots_and_recording_are_written(tmp_path):
    result = _run(
        "--scenario_name",
        "Stand",
        "--scenario_text",
        "{simulation_duration: 0.3}",
        "--metrics_out",
        str(tmp_path / "m.json"),
        "--plots_out",
        str(tmp_path / "p"),
        "--html_out",
        str(tmp_path / "s.html"),
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "p" / "base_height.png").stat().st_size > 1000
    assert (tmp_path / "p" / "joint_torques.png").stat().st_size > 1000
    html = (tmp_path / "s.html").read_text()
    assert "<html" in html.lower() and len(html) > 100_000
    metrics = json.loads((tmp_path / "m.json").read_text())
    for key in (
        "base_height_min_m",
        "roll_max_deg",
        "pitch_max_deg",
        "foot_slip_max_m",
        "wall_time_s",
        "controller_tick_median_us",
        "controller_tick_p99_us",
    ):
        assert key in metrics


def test_unknown_scenario_name_exits_2_listing_the_known_ones():
    result = _run("--scenario_name", "Nope")
    assert result.returncode == 2
    assert "known scenarios: Stand, StemStand" in result.stderr


def test_negative_duration_exits_2_naming_the_field():
    result = _run("--scenario_name", "Stand", "--scenario_text", "{simulation_duration: -1}")
    assert result.returncode == 2
    assert "simulation_duration=-1.0 is out of range" in result.stderr


def test_unknown_key_exits_2_naming_it():
    result = _run("--scenario_name", "Stand", "--scenario_text", "{terrain: {slope: 3}}")
    assert result.returncode == 2
    assert "unknown scenario field 'terrain.slope'" in result.stderr


def test_missing_scenario_file_exits_2_naming_it(tmp_path):
    missing = tmp_path / "missing.yaml"
    result = _run("--scenario_file", str(missing), "--scenario_name", "Stand")
    assert result.returncode == 2
    assert f"scenario_file '{missing}' does not exist" in result.stderr


@pytest.mark.slow
def test_a_fall_exits_1_and_still_writes_the_metrics(tmp_path):
    # Without joint stiffness and with a controller model half as heavy as the robot, gravity
    # compensation carries too little weight: the robot sinks, and the run must end and say so.
    metrics_path = tmp_path / "m.json"
    result = _run(
        "--scenario_name",
        "Stand",
        "--scenario_text",
        "{simulation_duration: 3.0, controller: {joint_kp: 0.0, joint_kd: 0.5, "
        "model_mass_scale: 0.5}, fall: {max_base_drop: 0.05}}",
        "--metrics_out",
        str(metrics_path),
    )
    assert result.returncode == 1
    assert "fell" in result.stderr
    metrics = json.loads(metrics_path.read_text())
    assert set(metrics) <= set(METRICS)
    assert metrics["fell"] is True
    assert metrics["sim_time_s"] < 3.0
    assert "below its initial" in metrics["fall_reason"]


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _screenshot(chromium, html: pathlib.Path, png: pathlib.Path, time: float) -> np.ndarray:
    """The recording as headless Chromium shows it, paused at `time` [s]."""
    # Meshcat's page keeps its viewer in a global; its animator plays, pauses and seeks the recording. As soon as
    # the recording is loaded (its commands arrive asynchronously) it is paused at `time`: a playing animation
    # would make Chromium render every frame of the virtual time below in software.
    seek = (
        "<script>const hoscSeek = setInterval(() => { const a = viewer.animator; if (a.actions.length == 0) return; "
        f"clearInterval(hoscSeek); a.play(); a.pause(); a.seek({time}); viewer.set_dirty(); }}, 20);</script>"
    )
    page = html.read_text().replace("</body>", seek + "</body>")
    shown = png.with_suffix(".html")
    shown.write_text(page)
    subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={png.parent / 'profile'}",
            "--window-size=1280,800",
            "--enable-unsafe-swiftshader",
            "--virtual-time-budget=5000",
            f"--screenshot={png}",
            shown.as_uri(),
        ],
        capture_output=True,
        timeout=180,
        check=False,
    )
    assert png.exists(), "Chromium wrote no screenshot"
    import matplotlib.image

    return matplotlib.image.imread(str(png))[..., :3]


@pytest.mark.slow
def test_the_html_recording_keeps_the_walking_robot_in_view(tmp_path):
    chromium = _chromium()
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI for the browser test")
        pytest.skip("Chromium is not installed: apt-get install chromium (Debian) runs this test")
    html = tmp_path / "flatwalk.html"
    result = _run("--scenario_name", "FlatWalk", "--html_out", str(html))
    assert result.returncode == 0, result.stderr
    duration = load_scenario(scenario_name="FlatWalk").simulation_duration
    images = []
    for k, time in enumerate((0.5, duration / 2, duration - 0.5)):  # start, middle, end: 2 m apart
        image = _screenshot(chromium, html, tmp_path / f"shot{k}.png", time)
        r, g, b = image[..., 0], image[..., 1], image[..., 2]
        # The trunk is blue (0.15, 0.35, 0.75) and the thighs orange; the background, grid and ground are grey.
        blue = (b > r + 0.3) & (b > g + 0.2)
        orange = (r > 0.7) & (r > b + 0.4) & (g > b + 0.1)
        height, width = blue.shape
        assert blue.mean() > 0.003, f"t = {time} s: only {blue.mean():.4f} of the pixels show the trunk"
        assert orange.sum() > 100, f"t = {time} s: only {orange.sum()} pixels show the thighs"
        # In view throughout: the trunk's centre in the middle third of the picture.
        rows, columns = np.nonzero(blue)
        assert height / 3 < rows.mean() < 2 * height / 3, f"t = {time} s: the trunk is at row {rows.mean():.0f}"
        assert width / 3 < columns.mean() < 2 * width / 3, f"t = {time} s: the trunk is at column {columns.mean():.0f}"
        images.append(image)
    # Three different moments were shown (the legs and the ground differ), not one frame three times.
    assert np.abs(images[0] - images[2]).mean() > 1e-4
    assert np.abs(images[1] - images[2]).mean() > 1e-4


@pytest.mark.slow
def test_fig6_experiment_writes_results_with_claims_and_a_report(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "hosc.apps.experiment", "fig6", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    results = json.loads((tmp_path / "results.json").read_text())
    assert {claim["id"] for claim in results["claims"]} >= {
        "fig6a_damping",
        "fig6a_settling",
        "fig6b_small_signal",
        "fig6b_large_signal",
        "torque_bandwidth",
    }
    assert result.returncode == (0 if all(c["holds"] for c in results["claims"]) else 1), result.stderr
    for name in ("report.md", "report.html", "fig6a_step.png", "fig6b_bandwidth.png"):
        assert (tmp_path / name).stat().st_size > 200


def test_unknown_experiment_exits_2_listing_the_available_ones(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "hosc.apps.experiment", "fig99", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert (
        "unknown experiment 'fig99'; available: speed, fig4, fig5, fig6, fig7, fig9, robustness, terrain, solvers, "
        "trot, scaling, all" in result.stderr
    )


@pytest.mark.slow
def test_a_run_that_ends_before_its_walk_says_so(tmp_path):
    result = _run("--scenario_name", "FlatWalk", "--scenario_text", "{simulation_duration: 3.0}")
    assert result.returncode == 0, result.stderr
    assert "hosc-run: the run ended at t = 3.00 s, before the walk's end at " in result.stderr
    assert "(simulation_duration); the base travelled " in result.stderr


@pytest.mark.slow
def test_a_run_over_virtual_can_reports_the_can_metrics_and_writes_its_log(tmp_path):
    metrics_path, log_path = tmp_path / "m.json", tmp_path / "run.blf"
    result = _run(
        "--scenario_name",
        "FlatWalk",
        "--scenario_text",
        f"{{simulation_duration: 0.3, hardware: can_virtual, can: {{log_file: '{log_path}'}}}}",
        "--metrics_out",
        str(metrics_path),
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads(metrics_path.read_text())
    assert set(metrics) <= set(METRICS)
    assert metrics["fell"] is False
    assert 0.3 < metrics["can_bus_load_max"] <= 0.5
    assert metrics["can_frames_lost"] == 0 and metrics["can_frames_rejected"] == 0
    import can

    assert sum(1 for _ in can.LogReader(str(log_path))) > 0.29 / 0.0025 * 24


@pytest.mark.parametrize("flag", ["--metrics_out", "--html_out", "--graphviz"])
def test_an_output_in_a_missing_folder_exits_2_before_the_simulation_naming_the_flag(tmp_path, flag):
    path = tmp_path / "missing" / "out.file"
    # FlatWalk's full 45 s: the answer must come before the simulation, not after it.
    result = _run("--scenario_name", "FlatWalk", flag, str(path))
    assert result.returncode == 2
    assert result.stderr == f"hosc-run: error: {flag}={path}: the folder {path.parent} does not exist\n"
    assert "t = " not in result.stdout  # no progress line: nothing was simulated


def test_plots_out_on_a_file_exits_2_naming_the_flag(tmp_path):
    path = tmp_path / "a_file"
    path.write_text("")
    result = _run("--scenario_name", "Stand", "--plots_out", str(path))
    assert result.returncode == 2
    assert result.stderr == f"hosc-run: error: --plots_out={path} is a file; give a folder\n"


@pytest.mark.parametrize(
    "text, field",
    [
        ("{simulator_config: {integration_scheme: LF}}", "simulator_config.integration_scheme"),
        ("{random_seed: -1}", "random_seed"),
    ],
)
def test_a_scenario_drake_would_refuse_at_the_start_exits_2_naming_the_field_without_a_traceback(capsys, text, field):
    # Both were taken, and the run then ended in a traceback from Drake (ApplySimulatorConfig, RandomGenerator).
    # In this process: the answer comes before any simulation is built (tests/apps/test_run_input_fuzzing.py
    # generates the rest).
    from hosc.apps import run

    with pytest.raises(SystemExit) as exit_status:
        run.main(["--scenario_name", "Stand", f"--scenario_text={text}"])
    err = capsys.readouterr().err
    assert exit_status.value.code == 2
    assert err.startswith(f"hosc-run: error: {field}=") and err.count("\n") == 1, err


def test_a_recording_alone_starts_no_server_banner_unless_verbose(tmp_path):
    args = ("--scenario_name", "Stand", "--scenario_text", "{simulation_duration: 0.02}")
    quiet = _run(*args, "--html_out", str(tmp_path / "a.html"))
    assert quiet.returncode == 0, quiet.stderr
    assert "listening" not in quiet.stderr + quiet.stdout
    verbose = _run(*args, "--html_out", str(tmp_path / "b.html"), "--verbose")
    assert "Meshcat listening for connections" in verbose.stderr
