"""Driving a walk: the Meshcat sliders feed the planner's velocity_command port."""

import asyncio
import json
import os
import pathlib
import shutil
import subprocess
import time
import urllib.request

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.diagrams.visualization import VELOCITY_SLIDERS
from hosc.scenario import load_scenario


def test_the_meshcat_sliders_drive_the_planners_velocity_command():
    meshcat = Meshcat()
    simulation = MakeSimulation(load_scenario(scenario_name="Teleop"), meshcat=meshcat, teleop=True)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    plan = simulation.plan
    port = plan.GetInputPort("velocity_command")
    # Before the sliders move: the scenario's command (stepping in place).
    simulator.AdvanceTo(0.01)
    np.testing.assert_array_equal(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), [0.0, 0.0, 0.0])
    command = [0.04, -0.01, 0.05]
    for (name, unit), value in zip(VELOCITY_SLIDERS, command, strict=True):
        meshcat.SetSliderValue(f"{name} [{unit}]", value)
    # Sampled at the sliders' period (0.05 s): held until then, taken after.
    simulator.AdvanceTo(0.04)
    np.testing.assert_array_equal(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), [0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.06)
    # On the sliders' grid (SLIDER_STEP from each minimum), to its float arithmetic.
    np.testing.assert_allclose(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), command, atol=1e-9)


def test_without_teleop_a_walk_takes_its_command_from_the_diagrams_input_port():
    simulation = MakeSimulation(load_scenario(scenario_name="FlatWalk"))
    context = simulation.diagram.CreateDefaultContext()
    plan_context = simulation.plan.GetMyContextFromRoot(context)
    assert not simulation.plan.GetInputPort("velocity_command").HasValue(plan_context)
    simulation.diagram.GetInputPort("velocity_command").FixValue(context, [0.02, 0.0, 0.0])
    np.testing.assert_array_equal(simulation.plan.GetInputPort("velocity_command").Eval(plan_context), [0.02, 0, 0])


def _trot_follows_a_slider(move):
    """TrotTeleop trots in place until a slider moves (move(meshcat, name, value) moves it, at 2 s); then its
    commanded speed ramps to the slider's and the base follows: over the last two cycles at that speed its mean
    velocity is the slider's within 0.05 m/s."""
    meshcat = Meshcat()
    simulation = MakeSimulation(load_scenario(scenario_name="TrotTeleop"), meshcat=meshcat, teleop=True)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(2.0)
    move(meshcat, f"{VELOCITY_SLIDERS[0][0]} [{VELOCITY_SLIDERS[0][1]}]", 0.3)
    simulator.AdvanceTo(5.0)
    plan_context = simulation.plan.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(
        simulation.plan.GetInputPort("velocity_command").Eval(plan_context), [0.3, 0, 0], atol=1e-9
    )
    log = simulation.state_log.FindLog(simulator.get_context())
    times, x = log.sample_times(), log.data()[4]
    window = times >= times[-1] - 2 * simulation.plan.trot_config.cycle_at(0.3)
    mean = (x[window][-1] - x[window][0]) / (times[window][-1] - times[window][0])
    assert mean == pytest.approx(0.3, abs=0.05)
    assert not simulation.Metrics(simulator.get_context())["fell"]


@pytest.mark.slow
def test_the_sliders_drive_a_trot_and_the_walked_speed_follows_them():
    _trot_follows_a_slider(lambda meshcat, name, value: meshcat.SetSliderValue(name, value))


def _wait(ready, what, timeout=60.0):
    """Waits for the browser, a process of its own, to get there (a synchronization, not a measurement of time)."""
    deadline = time.monotonic() + timeout
    while not ready():
        assert time.monotonic() < deadline, f"headless Chromium: no {what} after {timeout:g} s"
        time.sleep(0.05)


class _LivePage:
    """Meshcat's live page in headless Chromium, driven over Chromium's DevTools protocol (its websocket, with
    tornado's client, which the development install brings with dask's distributed)."""

    def __init__(self, chromium: str, url: str, profile: pathlib.Path):
        self._process = subprocess.Popen(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--enable-unsafe-swiftshader",
                "--no-first-run",
                "--disable-background-networking",
                "--remote-debugging-port=0",
                "--remote-allow-origins=*",
                f"--user-data-dir={profile}",
                url,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        # Chromium writes the port it listens on into the profile.
        port_file = profile / "DevToolsActivePort"
        _wait(lambda: port_file.exists() and port_file.read_text().strip(), "Chromium's DevTools port")
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as response:
            pages = json.load(response)
        self._socket = next(page["webSocketDebuggerUrl"] for page in pages if page["type"] == "page")

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        import tornado.websocket

        async def run():
            connection = await tornado.websocket.websocket_connect(self._socket)
            request = {
                "id": 1,
                "method": "Runtime.evaluate",
                "params": {"expression": expression, "returnByValue": True},
            }
            connection.write_message(json.dumps(request))
            while True:
                message = json.loads(await connection.read_message())
                if message.get("id") == 1:
                    connection.close()
                    return message["result"].get("result", {}).get("value")

        return asyncio.run(run())

    def close(self):
        self._process.terminate()
        self._process.wait(timeout=30)


@pytest.mark.slow
def test_a_slider_moved_in_the_live_page_in_headless_chromium_drives_the_trot(tmp_path):
    # The whole path a user's drag takes: the page's slider (its dat.gui controller, whose change handler Meshcat's
    # page binds) sends the value over the page's websocket to Meshcat's server, and the diagram's slider system
    # reads it from there.
    chromium = next((shutil.which(name) for name in ("chromium", "chromium-browser") if shutil.which(name)), None)
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI for the browser test")
        pytest.skip("Chromium is not installed: apt-get install chromium (Debian) runs this test")
    pages = []

    def move(meshcat, name, value):
        page = _LivePage(chromium, meshcat.web_url(), tmp_path / "profile")
        pages.append(page)
        _wait(
            lambda: (
                name
                in (page.evaluate("typeof viewer === 'undefined' ? [] : Object.keys(viewer.gui_controllers)") or [])
            ),
            f"slider {name!r} in the page",
        )
        page.evaluate(f"viewer.gui_controllers[{json.dumps(name)}].setValue({value}); 0")
        _wait(lambda: meshcat.GetSliderValue(name) == pytest.approx(value), f"value {value} at the server")

    try:
        _trot_follows_a_slider(move)
    finally:
        for page in pages:
            page.close()
