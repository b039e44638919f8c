"""The sweep engine (hosc/experiments/sweep.py) and hosc-experiment: resume, failing and crashing trials, Dask,
strict JSON."""

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from hosc.experiments.fig9 import StanceSlips
from hosc.experiments.robustness import (
    NOISE_FIELDS,
    ROBUSTNESS_MASS_SCALE,
    ROBUSTNESS_NOISE_SCALE,
    ROBUSTNESS_PUSH_DURATION,
    ROBUSTNESS_PUSH_FORCE,
    RobustnessTrials,
)
from hosc.experiments.sweep import RunSweep, Strict, WilsonInterval, WriteJson
from hosc.scenario import dump_scenario, load_scenario, load_scenario_text


def _square_trial(text: str) -> dict:
    """A trial without a simulation: squares the number in the text, in whichever process runs it."""
    spec = json.loads(text)
    if spec.get("crash"):
        os._exit(3)  # the worker process dies, as on a segmentation fault
    if spec.get("raise"):
        raise RuntimeError("this trial is broken on purpose")
    return {"square": spec["x"] ** 2, "pid": os.getpid()}


def _stand(duration: float = 0.1, **override) -> str:
    return dump_scenario(
        load_scenario(scenario_name="Stand", scenario_text=json.dumps({"simulation_duration": duration, **override}))
    )


def _strict_load(path):
    def reject(constant):
        raise ValueError(f"{path} holds {constant}, which is not JSON")

    return json.loads(path.read_text(), parse_constant=reject)


def test_an_interrupted_sweep_resumes_without_rerunning_its_finished_trials(tmp_path, capsys):
    trials = {f"x{k}": json.dumps({"x": k}) for k in range(6)}
    # The state an interrupted sweep leaves behind: two finished trials and a half-written temporary file.
    (tmp_path / "trials").mkdir()
    for key in ("x1", "x4"):
        (tmp_path / "trials" / f"{key}.json").write_text(json.dumps({"square": -1, "pid": -1}))
    (tmp_path / "trials" / "x2.json.tmp123").write_text('{"squ')
    counts = {}
    results = RunSweep(trials, str(tmp_path), workers=2, function=_square_trial, counts=counts)
    assert list(results) == list(trials)
    assert counts == {"trials": 6, "resumed": 2}  # what an experiment's run records of its trials
    # It says so first.
    assert capsys.readouterr().err.startswith(
        "hosc-experiment: resuming: 2 of 6 trials already done (0 failed), 4 to run\n"
    )
    for k in range(6):
        expected = -1 if k in (1, 4) else k * k
        assert results[f"x{k}"]["square"] == expected
        assert _strict_load(tmp_path / "trials" / f"x{k}.json")["square"] == expected
    assert {results[f"x{k}"]["pid"] for k in (0, 2, 3, 5)}.isdisjoint({os.getpid(), -1})
    # A second run finds everything finished and runs nothing.
    assert RunSweep(trials, str(tmp_path), workers=2, function=_fail_if_called) == results


def _interrupting_trial(text: str) -> dict:
    """Squares the number; the trial marked `interrupt` stops the sweep as Ctrl-C would, the first time only."""
    spec = json.loads(text)
    if spec.get("interrupt") and not os.path.exists(spec["interrupt"]):
        open(spec["interrupt"], "w").close()
        raise KeyboardInterrupt
    return {"square": spec["x"] ** 2, "pid": os.getpid()}


def test_a_sweep_stopped_by_an_interrupt_keeps_what_finished_and_runs_only_the_rest(tmp_path):
    marker = str(tmp_path / "interrupted")
    trials = {f"x{k}": json.dumps({"x": k, **({"interrupt": marker} if k == 3 else {})}) for k in range(6)}
    with pytest.raises(KeyboardInterrupt):
        RunSweep(trials, str(tmp_path), workers=1, function=_interrupting_trial)
    finished = {path.stem for path in (tmp_path / "trials").glob("*.json")}
    assert {"x0", "x1", "x2"} <= finished and "x3" not in finished
    pids = {key: _strict_load(tmp_path / "trials" / f"{key}.json")["pid"] for key in finished}
    results = RunSweep(trials, str(tmp_path), workers=1, function=_interrupting_trial)
    assert [results[f"x{k}"]["square"] for k in range(6)] == [k * k for k in range(6)]
    assert all(results[key]["pid"] == pid for key, pid in pids.items())  # kept, not rerun
    assert results["x3"]["pid"] not in pids.values()


def _fail_if_called(text: str) -> dict:
    raise AssertionError("a finished trial was run again")


def test_a_raising_trial_and_a_dying_worker_are_recorded_and_the_sweep_goes_on(tmp_path):
    trials = {
        "good_a": json.dumps({"x": 2}),
        "raises": json.dumps({"x": 0, "raise": True}),
        "crashes": json.dumps({"x": 0, "crash": True}),
        "good_b": json.dumps({"x": 3}),
        "good_c": json.dumps({"x": 4}),
    }
    results = RunSweep(trials, str(tmp_path), workers=2, function=_square_trial)
    assert results["raises"]["error"] == "RuntimeError: this trial is broken on purpose"
    assert results["crashes"]["error"] == "the worker process running this trial died"
    assert [results[key]["square"] for key in ("good_a", "good_b", "good_c")] == [4, 9, 16]
    assert all((tmp_path / "trials" / f"{key}.json").exists() for key in trials)


@pytest.mark.slow
def test_a_simulation_trial_with_a_bad_scenario_is_recorded_with_the_field_that_is_wrong(tmp_path):
    bad = _stand().replace("friction: 0.8", "friction: -1.0")
    assert bad != _stand()
    results = RunSweep({"bad": bad, "good": _stand()}, str(tmp_path), workers=1, save_logs=True)
    assert "terrain.friction" in results["bad"]["error"]
    assert results["good"]["fell"] is False and results["good"]["sim_time_s"] == pytest.approx(0.1)
    with np.load(tmp_path / "trials" / "good.npz") as logs:
        assert logs["state"].shape[0] == 37 and logs["feet"].shape[1:] == (4, 3)
    assert not (tmp_path / "trials" / "bad.npz").exists()


@pytest.mark.slow
def test_a_walk_trial_logs_the_references_it_was_measured_against(tmp_path):
    from hosc.experiments.trial import RunTrial

    # Two swings of FlatWalk: the feet re-anchor the plan at the first touchdown, so the second swing's
    # references are shifted.
    text = dump_scenario(load_scenario(scenario_name="FlatWalk", scenario_text="{simulation_duration: 3.5}"))
    path = str(tmp_path / "walk.npz")
    metrics = RunTrial(text, log_path=path)
    from hosc.metrics import METRICS

    assert set(metrics) <= set(METRICS)  # every key is documented (docs/reference.md)
    with np.load(path) as logs:
        t, base, reference, swings = logs["t"], logs["state"][4:7], logs["base_reference"], logs["swings"]
    during = np.zeros(len(t), dtype=bool)
    for t0, t1, _ in swings:
        during |= (t >= t0) & (t <= t1)
    errors = np.linalg.norm(base[:, during].T - reference[during], axis=1)
    assert errors.mean() == pytest.approx(metrics["base_pos_swing_mean_abs_error_m"], rel=1e-9)
    assert errors.mean() < 1e-3


@pytest.mark.slow
def test_the_dask_backend_runs_a_sweep_on_a_local_cluster_and_resumes_it(tmp_path):
    pytest.importorskip("dask.distributed")
    from hosc.experiments.sweep import DaskClient

    bad = _stand(0.1).replace("kind: flat", "kind: moon", 1)
    trials = {"short": _stand(0.1), "longer": _stand(0.2), "bad": bad}
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / "longer.json").write_text(json.dumps({"fell": False, "sim_time_s": -1.0}))
    cluster_client = DaskClient(workers=2)
    try:
        assert len(cluster_client.scheduler_info()["workers"]) == 2
        address = cluster_client.scheduler.address
        assert address.startswith("tcp://127.0.0.1:")
        # The sweep reaches the cluster by its scheduler's address, as `--scheduler ADDRESS` does.
        client = DaskClient(scheduler=address)
        try:
            results = RunSweep(trials, str(tmp_path), client=client)
        finally:
            client.close()
    finally:
        cluster_client.close()
    assert results["short"]["sim_time_s"] == pytest.approx(0.1) and results["short"]["fell"] is False
    assert results["longer"]["sim_time_s"] == -1.0  # finished before: not run again
    assert "terrain.kind" in results["bad"]["error"]
    assert _strict_load(tmp_path / "trials" / "short.json")["sim_time_s"] == pytest.approx(0.1)


def test_without_dask_the_dask_backend_says_how_to_install_it(monkeypatch):
    from hosc.experiments.sweep import DaskClient, DaskMissingError

    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(DaskMissingError, match=r"install it with pip install 'dask\[distributed\]'"):
        DaskClient(workers=1)


def test_results_are_strict_json_with_nan_and_infinity_as_null(tmp_path):
    path = tmp_path / "r.json"
    WriteJson(str(path), {"a": float("nan"), "b": [np.float64(np.inf), np.int64(3)], "c": {1: np.array([0.5])}})
    assert _strict_load(path) == {"a": None, "b": [None, 3], "c": {"1": [0.5]}}
    assert Strict(-math.inf) is None


def test_the_wilson_interval_bounds_solve_its_defining_equation():
    z = 1.959964
    for successes, trials in ((38, 40), (40, 40), (0, 12), (7, 9)):
        low, high = WilsonInterval(successes, trials)
        p = successes / trials
        assert 0.0 <= low <= p <= high <= 1.0
        # The Wilson bounds are the rates b with (p - b)^2 = z^2 b (1 - b) / n.
        for b in (low, high):
            np.testing.assert_allclose((p - b) ** 2, z * z * b * (1 - b) / trials, atol=1e-12)
    assert WilsonInterval(40, 40)[0] == pytest.approx(0.9124, abs=1e-4)


def test_robustness_trials_draw_their_perturbations_reproducibly_within_the_ranges():
    trials, parameters = RobustnessTrials(3)
    names = ("FlatWalk", "RoughWalk", "StemWalk")
    assert sorted(trials) == [f"{name}_{k:03d}" for name in names for k in range(3)]
    assert RobustnessTrials(3) == (trials, parameters)
    assert len(set(trials.values())) == 9
    nominal = load_scenario(scenario_name="StemWalk")
    for key, text in trials.items():
        scenario = load_scenario_text(text)
        drawn = parameters[key]
        assert scenario.estimator == "ekf" and scenario.random_seed == drawn["random_seed"]
        assert ROBUSTNESS_MASS_SCALE[0] <= scenario.controller.model_mass_scale <= ROBUSTNESS_MASS_SCALE[1]
        assert ROBUSTNESS_NOISE_SCALE[0] <= drawn["sensor_noise_scale"] <= ROBUSTNESS_NOISE_SCALE[1]
        for field in NOISE_FIELDS:
            np.testing.assert_allclose(
                getattr(scenario.sensors, field), getattr(nominal.sensors, field) * drawn["sensor_noise_scale"]
            )
        if key.startswith("StemWalk"):
            assert 0.9 * 0.27 <= scenario.terrain.stem_radius <= 1.1 * 0.27
            assert 0.9 * 0.7 <= scenario.terrain.friction <= 1.1 * 0.7
        if key.startswith("RoughWalk"):
            # The scenario's field, under the same perturbations.
            assert scenario.terrain.kind == "rough" and scenario.terrain.rough_seed == 0
            assert 0.9 * 0.8 <= scenario.terrain.friction <= 1.1 * 0.8
        # A lateral push within its ranges, in the run's first 80 %.
        assert scenario.push.force[0] == scenario.push.force[2] == 0.0
        assert ROBUSTNESS_PUSH_FORCE[0] <= abs(scenario.push.force[1]) <= ROBUSTNESS_PUSH_FORCE[1]
        assert 1.0 <= scenario.push.start <= 0.8 * scenario.simulation_duration
        assert scenario.push.duration == ROBUSTNESS_PUSH_DURATION and scenario.push.active()


def test_stance_slip_is_measured_from_each_stance_start_and_skips_the_swings_up_to_a_time():
    times = np.arange(0.0, 4.0, 0.01)
    foot = np.zeros((len(times), 3))
    foot[(times > 1.0) & (times < 1.5), 2] = 0.05  # the swing lifts the foot
    foot[times >= 1.5, 0] = 0.1  # ... and puts it down 10 cm ahead
    foot[times >= 3.0, 0] += 0.02 * (times[times >= 3.0] - 3.0)  # then it slides 2 cm/s
    swings = np.array([[1.0, 1.5, 0.0], [1.2, 1.4, 2.0]])
    slips = StanceSlips(times, foot, swings, leg=0)
    assert len(slips) == 2
    assert slips[0] == pytest.approx(0.0)
    assert slips[1] == pytest.approx(0.02 * 0.99, rel=1e-6)
    # Up to a time: the stance that has begun by then, to then.
    slips = StanceSlips(times, foot, swings, leg=0, until=3.5)
    assert slips == [pytest.approx(0.0), pytest.approx(0.02 * 0.5, rel=1e-6)]
    assert StanceSlips(times, foot, swings, leg=0, until=1.2) == [pytest.approx(0.0)]


def _experiment(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "hosc.apps.experiment", *args], capture_output=True, text=True, timeout=timeout
    )


def test_bad_experiment_names_and_worker_counts_exit_2_naming_what_is_allowed(tmp_path):
    result = _experiment("fig8", "--out", str(tmp_path))
    assert result.returncode == 2
    assert (
        "unknown experiment 'fig8'; available: speed, fig4, fig5, fig6, fig7, fig9, robustness, terrain, solvers, "
        "trot, scaling, all" in result.stderr
    )
    result = _experiment("fig5", "--out", str(tmp_path), "--workers", "0")
    assert result.returncode == 2
    assert "--workers=0 is not allowed; allowed: an integer >= 1" in result.stderr
    result = _experiment("robustness", "--out", str(tmp_path), "--seeds", "-3")
    assert result.returncode == 2
    assert "--seeds=-3 is not allowed; allowed: an integer >= 1" in result.stderr
    result = _experiment("solvers", "--out", str(tmp_path), "--campaigns", "RoughWalk,Stand")
    assert result.returncode == 2
    assert (
        "--campaigns=RoughWalk,Stand is not allowed; allowed: distinct names among FlatWalk, StemWalk, RoughWalk, "
        "separated by commas" in result.stderr
    )
    result = _experiment("robustness", "--out", str(tmp_path), "--campaigns", "RoughWalk")
    assert result.returncode == 2
    assert "--campaigns needs the experiment 'solvers'" in result.stderr
    result = _experiment("fig9", "--out", str(tmp_path), "--docs", str(tmp_path / "docs"))
    assert result.returncode == 2
    assert (
        "--docs with fig9: an experiment part of all has its section written by hosc-experiment all --docs; "
        "allowed: all, or one not part of all (terrain, solvers, trot)" in result.stderr
    )
    result = _experiment("solvers", "--out", str(tmp_path), "--docs", str(tmp_path / "docs"))
    assert result.returncode == 2
    page = tmp_path / "docs" / "results.md"
    assert f"--docs={tmp_path / 'docs'}: {page} does not exist; write it first with hosc-experiment all --docs" in (
        result.stderr
    )
    assert not (tmp_path / "trials").exists()


@pytest.mark.slow
def test_fig5_writes_strict_results_with_its_claims_a_report_and_the_plots(tmp_path):
    result = _experiment("fig5", "--out", str(tmp_path), "--workers", "2")
    results = _strict_load(tmp_path / "results.json")
    claims = {claim["id"]: claim for claim in results["claims"]}
    assert set(claims) == {
        "fig5a_min_friction_lowers_friction",
        "fig5a_min_tangential_as_good",
        "fig5a_normals_halve_friction_on_four_feet",
        "fig5b_eq33_smooth",
        "fig5b_abrupt_jumps",
    }
    fields = {"id", "statement", "measured", "target", "holds", "label", "reasons"}
    assert all(set(c) == fields for c in claims.values())
    assert all(c["label"] == "outcome" for c in claims.values())
    assert result.returncode == (0 if all(c["holds"] for c in claims.values()) else 1), result.stderr
    # Judged by the paper's words, every claim of the figure holds.
    assert [name for name, claim in claims.items() if not claim["holds"]] == []
    assert "11/11 trials done, 0 failed" in result.stderr
    # The figures behind the claims are the trials' own metrics.
    required = results["metrics"]["required_mu_max"]
    for method, value in required.items():
        assert value == _strict_load(tmp_path / "trials" / f"a_{method}.json")["required_mu_max"]
    assert required["min_friction"] < required["none"]
    # (29) with load-adapted weights, reported beside the claim.
    load_weights = _strict_load(tmp_path / "trials" / "a_min_tangential_load_weights.json")["required_mu_max"]
    assert results["metrics"]["required_mu_max_min_tangential_load_weights"] == load_weights
    assert required["min_friction"] - 0.01 < load_weights < required["none"]
    jumps = results["metrics"]["support_change"]
    assert jumps["eq33"]["contact_force_jump_max_n"] < jumps["abrupt"]["contact_force_jump_max_n"]
    for name in ("report.md", "report.html", "fig5a_required_friction.png", "fig5b_support_change.png"):
        assert (tmp_path / name).stat().st_size > 500
    assert "fig5b_eq33_smooth" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_an_experiment_runs_on_a_dask_cluster_of_separate_processes_given_its_scheduler_address(tmp_path):
    pytest.importorskip("dask.distributed")
    # As on a cluster of machines: a scheduler and a worker started by Dask's own command line, hosc-experiment
    # reaching them only by address, the output folder shared.
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    processes = [
        subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
            + ["--scheduler-file", str(scheduler_file)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = 60  # polls of 0.5 s; the scheduler writes its address once it listens
        while not scheduler_file.exists() and deadline:
            time.sleep(0.5)
            deadline -= 1
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        processes.append(
            subprocess.Popen(
                [*dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        result = _experiment("fig5", "--out", str(tmp_path / "fig5"), "--scheduler", address)
        from dask.distributed import Client

        with Client(address) as client:  # the trials went through this scheduler: 3 transitions or more each
            transitions = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.transition_counter)
    finally:
        for process in processes[::-1]:
            process.terminate()
            process.wait(timeout=30)
    assert "11/11 trials done, 0 failed" in result.stderr, result.stderr
    assert transitions >= 3 * 11
    results = _strict_load(tmp_path / "fig5" / "results.json")
    assert result.returncode == (0 if all(c["holds"] for c in results["claims"]) else 1)
    assert len(list((tmp_path / "fig5" / "trials").glob("*.npz"))) == 11
    # A scheduler that is not there is named, after dask's connect timeout.
    result = subprocess.run(
        [sys.executable, "-m", "hosc.apps.experiment", "fig5", "--out", str(tmp_path / "none")]
        + ["--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"},
    )
    assert result.returncode == 2
    assert "--scheduler=tcp://127.0.0.1:9: cannot connect (Timed out trying to connect" in result.stderr


def test_all_writes_an_index_of_every_claim_and_keeps_going_past_a_broken_experiment(tmp_path, monkeypatch):
    import hosc.experiments.runner as experiments
    from hosc.experiments.common import CALIBRATION, Claim

    def holds(out, sweep):
        return {
            "claims": [
                Claim("a_holds", "a holds", {"x": np.float64(1.0)}, "x >= 1", True),
                Claim("c_reached", "c is reached", 2.0, "x >= 2", True, label=CALIBRATION),
            ]
        }

    def fails(out, sweep):
        return {"claims": [Claim("b_fails", "b fails", float("nan"), "x >= 1", False)]}

    def breaks(out, sweep):
        raise RuntimeError("no such robot")

    # One of the paper's figures, one that breaks, and one beyond the paper, whose claims are counted apart.
    monkeypatch.setattr(experiments, "ALL_EXPERIMENTS", ("fig4", "second", "robustness"))
    monkeypatch.setattr(experiments, "RUNNERS", {"fig4": holds, "second": breaks, "robustness": fails})
    results = experiments.RunAll(str(tmp_path), experiments.Sweep())
    assert [(c["experiment"], c["id"], c["label"], c["holds"]) for c in results["claims"]] == [
        ("fig4", "a_holds", "outcome", True),
        ("fig4", "c_reached", "calibration", True),
        ("robustness", "b_fails", "outcome", False),
    ]
    assert results["notes"] == ["second: RuntimeError: no such robot"]
    index = _strict_load(tmp_path / "results.json")
    assert index["claims"][2]["measured"] is None
    assert index["claims"][2]["reasons"] == ["measured is nan"]
    markdown = (tmp_path / "index.md").read_text()
    totals = (
        "1 of 1 outcomes of the paper's figures hold. Counted apart: 1 of 1 calibrations reached (figures the "
        "parameters were tuned to reach); robustness: 0 of 1 hold."
    )
    assert totals in markdown
    assert '| fig4 | a_holds | outcome | a holds | {"x": 1.0} | x >= 1 | holds |' in markdown
    assert "| fig4 | c_reached | calibration | c is reached | 2.0 | x >= 2 | holds |" in markdown
    assert "| robustness | b_fails | outcome | b fails | null | x >= 1 | does not hold (measured is nan) |" in markdown
    assert "does not hold (measured is nan)" in (tmp_path / "index.html").read_text()
    assert _strict_load(tmp_path / "fig4" / "results.json")["experiment"] == "fig4"
    assert "Counted apart: robustness: 0 of 1 hold." in (tmp_path / "robustness" / "report.md").read_text()
    # docs/results.md and the README's table come from these results, not from anyone's hand.
    from hosc.experiments.report import README_TABLE_BEGIN, README_TABLE_END, WriteResultsDoc

    monkeypatch.setattr("hosc.experiments.report._topic", lambda name: f"what {name} measures.")
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{README_TABLE_BEGIN}\nold table\n{README_TABLE_END}\n\nmore\n")
    WriteResultsDoc(str(tmp_path), str(tmp_path / "docs"), str(readme))
    doc = (tmp_path / "docs" / "results.md").read_text()
    assert totals in doc.split("\n")[2]
    assert "| [Fig. 4](#fig4) | what fig4 measures. | 1 of 1 | 1 of 1 |" in doc
    section = doc.split("## Fig. 4 (`hosc-experiment fig4`)")[1]
    assert '| a_holds | outcome | a holds | {"x": 1.0} | x >= 1 | holds |' in section
    assert "| c_reached | calibration | c is reached | 2.0 | x >= 2 | holds |" in section
    assert (
        "## Robustness (`hosc-experiment robustness`)" in doc
        and "| b_fails | outcome | b fails | null | x >= 1 | does not hold (measured is nan) |" in doc
    )
    text = readme.read_text()
    assert "old table" not in text and text.endswith(f"{README_TABLE_END}\n\nmore\n")
    assert "| [Fig. 4](docs/results.md#fig4) | what fig4 measures. | 1 of 1 | 1 of 1 |" in text
    assert "| [Robustness](docs/results.md#robustness) | what robustness measures. | 0 of 1 | none |" in text


def test_a_claim_with_a_label_it_does_not_know_is_refused_naming_the_field():
    from hosc.experiments.common import Claim

    with pytest.raises(ValueError) as error:
        Claim("x_holds", "x holds", 1.0, "x >= 1", True, label="tuned")
    assert str(error.value) == "claim x_holds: label='tuned' is not allowed; allowed: outcome, calibration"


def test_terrain_trials_walk_each_course_with_each_force_method_on_the_same_ground_per_seed():
    from hosc.experiments.terrain import TERRAIN_COURSES, TERRAIN_METHODS, TerrainTrials

    trials, parameters = TerrainTrials(2)
    assert len(trials) == len(TERRAIN_COURSES) * len(TERRAIN_METHODS) * 2
    assert TerrainTrials(2) == (trials, parameters)
    for key, text in trials.items():
        scenario = load_scenario_text(text)
        drawn = parameters[key]
        assert key == f"{drawn['kind']}_{drawn['method']}_{drawn['seed']:03d}"
        assert scenario.terrain.kind == drawn["kind"] and scenario.plan.kind == "walk"
        assert 0.9 * 0.8 <= scenario.terrain.friction == drawn["friction"] <= 1.1 * 0.8
        assert scenario.controller.force_method == TERRAIN_METHODS[drawn["method"]]["force_method"]
        assert scenario.controller.normals == TERRAIN_METHODS[drawn["method"]]["normals"]
        # Every method of a seed walks the same ground: the same friction and (rough) the same field.
        first = load_scenario_text(trials[f"{drawn['kind']}_true_normals_{drawn['seed']:03d}"])
        assert scenario.terrain == first.terrain
        if drawn["kind"] == "rough":
            assert scenario.terrain.rough_seed == drawn["seed"]
    assert parameters["slope_true_normals_000"]["friction"] != parameters["slope_true_normals_001"]["friction"]


def _terrain_parameters(seeds: int) -> dict:
    """TerrainTrials' drawn parameters without its scenario texts: what SummarizeTerrain reads."""
    from hosc.experiments.terrain import TERRAIN_COURSES, TERRAIN_METHODS

    return {
        f"{kind}_{method}_{k:03d}": {"kind": kind, "method": method, "seed": k, "friction": 0.8}
        for kind in TERRAIN_COURSES
        for method in TERRAIN_METHODS
        for k in range(seeds)
    }


def test_terrain_summary_counts_successes_and_pairs_the_slips_by_seed():
    from hosc.experiments.common import MIN_TRIALS_OVER_SEEDS
    from hosc.experiments.terrain import SummarizeTerrain

    seeds = MIN_TRIALS_OVER_SEEDS
    parameters = _terrain_parameters(seeds)
    results = {}
    for key, p in parameters.items():
        walked = {"fell": False, "distance_m": 2.0, "distance_planned_m": 2.0, "required_mu_max": 0.3}
        slip = {"true_normals": 0.002, "flat_normals": 0.004, "min_friction": 0.001}[p["method"]]
        results[key] = {**walked, "foot_slip_max_m": slip}
    # On the slope one true-normal walk falls, four stop short; on the steps the flat assumption slips less.
    results["slope_true_normals_000"] = {"fell": True, "distance_m": 0.5, "distance_planned_m": 2.0}
    for k in range(1, 5):
        results[f"slope_true_normals_{k:03d}"]["distance_m"] = 1.7
    results["slope_true_normals_005"]["required_mu_max"] = None  # pulled on the ground once: inf, null in JSON
    for k in range(seeds):
        results[f"steps_flat_normals_{k:03d}"]["foot_slip_max_m"] = 0.001
    summary, claims = SummarizeTerrain(results, parameters)
    claims = {claim["id"]: claim for claim in claims}
    assert summary["slope"]["true_normals"]["successes"] == 35 and summary["slope"]["true_normals"]["falls"] == 1
    assert summary["rough"]["true_normals"]["success_rate"] == 1.0
    assert summary["slope"]["flat_normals"]["slip_median_m"] == 0.004
    assert summary["slope"]["true_normals"]["required_mu_unbounded"] == 1
    assert summary["slope"]["true_normals"]["required_mu_median"] == 0.3
    # 35 of 40 is below the 90 % the walks must reach.
    assert not claims["terrain_slope_walks"]["holds"] and claims["terrain_slope_walks"]["reasons"] == []
    assert claims["terrain_rough_walks"]["holds"]
    # The fallen seed pairs with nothing: 39 pairs on the slope, one fewer than a claim over seeds needs.
    assert claims["terrain_slope_normals_slip_less"]["measured"] == {"pairs": 39, "true_normals_smaller": 39}
    assert claims["terrain_slope_normals_slip_less"]["reasons"] == ["39 trials; a claim over seeds needs at least 40"]
    assert claims["terrain_rough_normals_slip_less"]["measured"] == {"pairs": 40, "true_normals_smaller": 40}
    assert claims["terrain_rough_normals_slip_less"]["holds"]
    assert not claims["terrain_steps_normals_slip_less"]["holds"]


def test_the_terrain_experiment_writes_its_results_report_and_plot(tmp_path, monkeypatch):
    # The walks themselves take minutes each; here the sweep returns a metric set per trial, so that what
    # RunTerrain makes of them (claims, strict JSON, report, plot) is what is tested. Their scenario texts are
    # tested above; here they are only names.
    from hosc.experiments.common import MIN_TRIALS_OVER_SEEDS, Sweep
    from hosc.experiments.runner import RunExperiment

    monkeypatch.setattr("hosc.experiments.terrain.ScenarioText", lambda name, override: name)

    class RecordedSweep(Sweep):
        def run(self, trials, out, **kwargs):
            self.keys = sorted(trials)
            return {
                key: {"fell": "rough" in key, "distance_m": 2.0, "distance_planned_m": 2.0, "foot_slip_max_m": 0.003}
                for key in trials
            }

    sweep = RecordedSweep(seeds=MIN_TRIALS_OVER_SEEDS)
    results = RunExperiment("terrain", str(tmp_path), sweep)
    assert len(sweep.keys) == 9 * MIN_TRIALS_OVER_SEEDS
    written = _strict_load(tmp_path / "results.json")
    claims = {claim["id"]: claim["holds"] for claim in written["claims"]}
    assert claims["terrain_slope_walks"] and claims["terrain_steps_walks"] and not claims["terrain_rough_walks"]
    assert written["metrics"]["summary"]["rough"]["min_friction"]["falls"] == MIN_TRIALS_OVER_SEEDS
    assert results["experiment"] == "terrain"
    for name in ("report.md", "report.html", "terrain.png"):
        assert (tmp_path / name).stat().st_size > 500


def test_a_trot_walks_its_course_by_its_own_distance_and_a_walk_by_its_travel_along_x():
    from hosc.experiments.common import TrialsSummary, WalkedTheCourse

    # A trot reports the distance its reference travelled along its path (a turning trot's travel along x is
    # not its course); a static walk its base's travel along x.
    trot = {"fell": False, "trot_distance_m": 9.98, "trot_distance_planned_m": 10.0}
    walk = {"fell": False, "distance_m": 1.95, "distance_planned_m": 2.0}
    assert WalkedTheCourse(trot) and WalkedTheCourse(walk)
    assert not WalkedTheCourse({**trot, "trot_distance_m": 8.9}) and not WalkedTheCourse({**walk, "distance_m": 1.7})
    assert not WalkedTheCourse({**trot, "fell": True}) and not WalkedTheCourse({"error": "crashed"})
    summary = TrialsSummary({"a": trot, "b": walk, "c": {**trot, "trot_distance_m": 3.0}}, ["a", "b", "c"])
    assert summary["successes"] == 2
    assert summary["distance_median_m"] == pytest.approx(3.0)


def test_a_claim_over_seeds_may_need_more_trials_than_the_rule_never_fewer():
    from hosc.experiments.common import MIN_TRIALS_OVER_SEEDS, Claim

    claim = Claim("c", "s", 0.5, "t", True, seeds=99, min_trials=100)
    assert not claim["holds"] and claim["reasons"] == ["99 trials; a claim over seeds needs at least 100"]
    assert Claim("c", "s", 0.5, "t", True, seeds=100, min_trials=100)["holds"]
    with pytest.raises(ValueError) as error:
        Claim("c", "s", 0.5, "t", True, seeds=10, min_trials=MIN_TRIALS_OVER_SEEDS - 1)
    assert str(error.value) == "claim c: min_trials=39 is not allowed; allowed: an integer >= 40"


def test_the_solvers_trials_walk_every_walking_scenario_and_the_campaigns_draws_with_each_formulation():
    from hosc.experiments.solvers import SOLVERS_LEFT_OUT, SOLVERS_VARIANTS, SolversTrials, WalkingScenarios
    from hosc.scenario import default_scenario_file, scenario_names

    walks = [
        name
        for name in scenario_names(default_scenario_file())
        if load_scenario(scenario_name=name).plan.kind == "walk"
    ]
    assert list(WalkingScenarios()) == [name for name in walks if name not in SOLVERS_LEFT_OUT]
    assert set(SOLVERS_LEFT_OUT) == {"Teleop", "TrotTeleop"}
    trials, parameters = SolversTrials(1)
    campaign, _ = RobustnessTrials(1)
    for formulation in ("cascade", "hqp"):
        expected = [f"{name}_{formulation}" for name in WalkingScenarios()]
        expected += [f"{variant}_{formulation}" for variant in SOLVERS_VARIANTS]
        expected += [f"{draw}_{formulation}" for draw in campaign] + [f"RoughWalk_044_{formulation}"]
        assert [key for key in trials if parameters[key]["formulation"] == formulation] == expected
        for key in expected:
            assert load_scenario_text(trials[key]).controller.formulation == formulation, key
        for name in WalkingScenarios():
            scenario = load_scenario_text(trials[f"{name}_{formulation}"])
            nominal = load_scenario(scenario_name=name)
            assert scenario.terrain == nominal.terrain and scenario.estimator == nominal.estimator, name
        # The campaign's draws as the robustness campaign draws them, the formulation all that differs.
        for draw, text in campaign.items():
            scenario = load_scenario_text(trials[f"{draw}_{formulation}"])
            scenario.controller.formulation = "cascade"
            assert dump_scenario(scenario) == text, draw
    low = load_scenario_text(trials["FlatWalk_friction_0.4_hqp"])
    assert low.terrain.friction == 0.4 and low.controller.mu_safety == 0.4
    bound = load_scenario_text(trials["FlatWalk_mu_safety_0.4_hqp"])
    assert bound.terrain.friction == 0.8 and bound.controller.mu_safety == 0.4
    for name in ("FlatWalk", "StemWalk"):
        assert load_scenario_text(trials[f"{name}_friction_0.5_hqp"]).terrain.friction == 0.5
    # Draw 44 is RoughWalk's 45th draw of the campaign: alone with fewer seeds, one of the campaign's with more.
    assert parameters["RoughWalk_044_hqp"]["set"] == "draw"
    more, drawn = RobustnessTrials(45, {"formulation": "hqp"})
    assert trials["RoughWalk_044_hqp"] == more["RoughWalk_044"]
    assert parameters["RoughWalk_044_hqp"]["friction"] == drawn["RoughWalk_044"]["friction"]
    # --campaigns: the draws of the scenarios named only, the rest unchanged; draw 44 alone when RoughWalk is not.
    rough, rough_parameters = SolversTrials(1, ("RoughWalk",))
    assert {p["scenario"] for p in rough_parameters.values() if p["set"] == "campaign"} == {"RoughWalk"}
    assert {k: t for k, t in trials.items() if not k.startswith(("FlatWalk_0", "StemWalk_0"))} == rough
    stem, stem_parameters = SolversTrials(50, ("StemWalk",))
    assert (
        stem_parameters["RoughWalk_044_hqp"]["set"] == "draw"
        and stem["RoughWalk_044_hqp"] == trials["RoughWalk_044_hqp"]
    )
    assert {p["scenario"] for p in stem_parameters.values() if p["set"] == "campaign"} == {"StemWalk"}


def test_the_solvers_experiment_writes_its_table_and_plot_and_results_md_adds_its_section(tmp_path, monkeypatch):
    # The walks take minutes each; here the sweep returns a metric set per trial (the cascade's RoughWalk draws
    # fall), so that what RunSolvers makes of them is what is tested; their scenario texts are tested above.
    from hosc.experiments.common import MIN_TRIALS_OVER_SEEDS, Sweep
    from hosc.experiments.report import WriteResultsDoc
    from hosc.experiments.runner import RunExperiment
    from hosc.experiments.solvers import WalkingScenarios

    for module in ("robustness", "solvers"):
        monkeypatch.setattr(f"hosc.experiments.{module}.ScenarioText", lambda name, override: name)

    class RecordedSweep(Sweep):
        def run(self, trials, out, **kwargs):
            self.keys = list(trials)
            walk = {"fell": False, "distance_m": 2.0, "distance_planned_m": 2.0, "foot_slip_max_m": 0.003}
            fallen = {**walk, "fell": True, "sim_time_s": 12.0, "fall_reason": "base tilted past 30 deg"}
            return {key: fallen if key.startswith("RoughWalk_0") and "cascade" in key else walk for key in trials}

    sweep = RecordedSweep(seeds=2)
    RunExperiment("solvers", str(tmp_path / "solvers"), sweep)
    assert len(sweep.keys) == 2 * (len(WalkingScenarios()) + 4 + 3 * 2 + 1)
    written = _strict_load(tmp_path / "solvers" / "results.json")
    assert written["experiment"] == "solvers"
    campaign = written["metrics"]["summary"]["campaign_RoughWalk"]
    assert campaign["cascade"]["falls"] == 2 and campaign["hqp"]["successes"] == 2
    assert campaign["hqp"]["slip_max_m"] == 0.003 and campaign["cascade"]["slip_max_m"] is None
    rows = {(row[0], row[1]): row for row in written["tables"][0]["rows"]}
    assert rows[("campaign_RoughWalk", "cascade")][3:5] == ["2", "0"]
    assert rows[("RoughWalk_draw_044", "hqp")][5] == "3.0 / 3.0"
    report = (tmp_path / "solvers" / "report.md").read_text()
    assert "**Figures per group of trials and formulation**" in report
    assert "| campaign_RoughWalk | cascade | 2 | 2 | 0 | - / - |" in report
    assert (tmp_path / "solvers" / "solvers.png").stat().st_size > 500
    # Run into the folder of `all`, its section is in docs/results.md and its claims in the totals.
    WriteJson(str(tmp_path / "results.json"), {"claims": [], "metrics": {}, "run": {}})
    WriteResultsDoc(str(tmp_path), str(tmp_path / "docs"))
    doc = (tmp_path / "docs" / "results.md").read_text()
    holding = sum(claim["holds"] for claim in written["claims"])
    assert f"Counted apart: solvers: {holding} of {len(written['claims'])} hold." in doc.split("\n")[2]
    assert (
        "solvers (not part of all) from their own runs, each section naming its commit where it is not all's"
        in doc.split("\n")[2]
    )
    section = doc.split("## Solvers (`hosc-experiment solvers`)")[1]
    assert "| solvers_hqp_RoughWalk_campaign | outcome |" in section
    assert "| campaign_RoughWalk | cascade | 2 | 2 | 0 | - / - |" in section
    assert (tmp_path / "docs" / "solvers.png").exists()
    assert MIN_TRIALS_OVER_SEEDS > 2 and "2 trials; a claim over seeds needs at least 100" in section
