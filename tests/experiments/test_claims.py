"""One rule for every experiment's claims (hosc.experiments.common.Claim): a trial that failed, fell or gave a
figure that is not finite makes the claims that read it fail, with the reason. Each experiment is fed trial
results (and logs) that make all its claims hold, then one bad trial at a time; no simulation runs."""

import json
import os

import numpy as np
import pytest

from hosc.experiments.common import MIN_TRIALS_OVER_SEEDS, Sweep

FALL = {"fell": True, "sim_time_s": 3.2, "fall_reason": "base tilted past 30 deg"}
FALL_TEXT = "fell at 3.20 s (base tilted past 30 deg)"


class FedSweep(Sweep):
    """A sweep that runs nothing: `results(key)` is each trial's result and, when the experiment saves logs,
    `logs(key)` its time series."""

    def __init__(self, results, logs=None, seeds: int = MIN_TRIALS_OVER_SEEDS):
        super().__init__(seeds=seeds)
        self.results, self.logs = results, logs

    def run(self, trials, out, save_logs=False, **kwargs):
        if save_logs:
            os.makedirs(os.path.join(out, "trials"), exist_ok=True)
            for key in trials:
                np.savez(os.path.join(out, "trials", f"{key}.npz"), **self.logs(key))
        return {key: self.results(key) for key in trials}


def _fed(base, **changes):
    """`base` (key -> result) with the results of some trials changed: key=dict of figures to merge over it."""
    return lambda key: {**base(key), **changes.get(key.replace(".", "_"), {})}


def _claims(results: dict) -> dict:
    return {claim["id"]: claim for claim in results["claims"]}


def _holding(claims: dict) -> set:
    return {name for name, claim in claims.items() if claim["holds"]}


@pytest.fixture
def quick_scenarios(monkeypatch):
    """The campaigns' scenario texts without building scenarios (their drawing is tested on its own)."""

    def text(name, override):
        return json.dumps([name, override])

    for module in ("robustness", "terrain", "scaling", "solvers", "trot"):
        monkeypatch.setattr(f"hosc.experiments.{module}.ScenarioText", text)


def test_a_claim_fails_on_a_fallen_failed_or_non_finite_trial_and_says_why():
    from hosc.experiments.common import Claim

    walked = {"fell": False, "slip_m": 0.01}
    cases = {
        "fallen": ({"a": walked, "b": FALL}, [f"b {FALL_TEXT}"]),
        "failed": (
            {"a": walked, "b": {"error": "RuntimeError: solver broke"}},
            ["b failed: RuntimeError: solver broke"],
        ),
        "nan figure": ({"a": walked, "b": {"fell": False, "slip_m": float("nan")}}, ["b: slip_m is nan"]),
        "missing figure": ({"a": walked, "b": {"fell": False}}, ["b has no figure slip_m"]),
        "no fall flag": ({"a": walked, "b": {"slip_m": 0.01}}, ["b has no figure fell"]),
    }
    assert Claim("c", "s", 0.1, "t", True, trials={"a": walked}, figures=("slip_m",))["holds"]
    for name, (trials, reasons) in cases.items():
        claim = Claim("c", "s", 0.1, "t", True, trials=trials, figures=("slip_m",))
        assert not claim["holds"] and claim["reasons"] == reasons, name
    # A figure that is not finite in what the claim measured fails it, wherever it sits (max and min skip a NaN
    # that does not come first).
    claim = Claim("c", "s", {"a": 1.0, "b": [2.0, float("nan")], "c": float("inf")}, "t", True)
    assert not claim["holds"] and claim["reasons"] == ["measured.b[1] is nan", "measured.c is inf"]
    # Where the falls are what the claim counts, a fall is no reason, and the fallen trial's figures are not read.
    assert Claim("c", "s", 0.5, "t", True, trials={"a": walked, "b": FALL}, figures=("slip_m",), may_fall=True)["holds"]
    claim = Claim("c", "s", 0.5, "t", True, trials={"b": {"error": "E"}}, may_fall=True)
    assert claim["reasons"] == ["b failed: E"]
    # A claim over seeds reads at least MIN_TRIALS_OVER_SEEDS of them.
    claim = Claim("c", "s", 0.5, "t", True, seeds=MIN_TRIALS_OVER_SEEDS - 1)
    assert not claim["holds"]
    assert claim["reasons"] == [f"{MIN_TRIALS_OVER_SEEDS - 1} trials; a claim over seeds needs at least 40"]
    assert Claim("c", "s", 0.5, "t", True, seeds=MIN_TRIALS_OVER_SEEDS)["holds"]
    # The reasons stand beside "does not hold" in the reports.
    from hosc.experiments.report import ClaimResult

    assert ClaimResult(Claim("c", "s", 0.1, "t", True, trials={"b": FALL})) == f"does not hold (b {FALL_TEXT})"
    assert ClaimResult(Claim("c", "s", 0.1, "t", False)) == "does not hold"


def _fig4_walk(key: str) -> dict:
    method, duration = key.rsplit("_", 1)
    # none grows for fast swings; every compensation is flat at 1 mm.
    error = (
        {"0.2": 0.010, "0.4": 0.006, "0.6": 0.003, "0.8": 0.002, "1.0": 0.0011}[duration] if method == "none" else 0.001
    )
    return {"fell": False, "base_pos_swing_mean_abs_error_m": error}


def test_fig4_claims_fail_on_a_fallen_failed_or_nan_trial_and_no_other(tmp_path):
    from hosc.experiments.fig4 import RunFig4

    def run(**changes):
        return _claims(RunFig4(str(tmp_path), FedSweep(_fed(_fig4_walk, **changes)), diagnosis=()))

    claims = run()
    assert _holding(claims) == set(claims) and len(claims) == 10
    # A fallen 0.4 s trial, between the slowest and the fastest swing, where max and min would skip its NaN.
    claims = run(measured_0_4=FALL)
    assert _holding(claims) == set(claims) - {"fig4_measured_flat"}
    assert f"measured_0.4 {FALL_TEXT}" in claims["fig4_measured_flat"]["reasons"]
    claims = run(estimated_1_0={"base_pos_swing_mean_abs_error_m": float("nan")})
    assert _holding(claims) == set(claims) - {"fig4_slow_equal", "fig4_estimated_flat"}
    for name in ("fig4_slow_equal", "fig4_estimated_flat"):
        assert "estimated_1.0: base_pos_swing_mean_abs_error_m is nan" in claims[name]["reasons"]
    claims = run(none_0_2={"error": "RuntimeError: no contact"})
    failing = {"fig4_none_grows"} | {
        f"fig4_{m}_beats_none" for m in ("measured", "measured_ideal", "estimated", "predicted")
    }
    assert _holding(claims) == set(claims) - failing
    assert all("none_0.2 failed: RuntimeError: no contact" in claims[name]["reasons"] for name in failing)


FIG5_FIGURES = {
    "none": 0.8,
    "min_force": 0.7,
    "min_tangential": 0.3,
    "min_friction": 0.25,
    "min_tangential_load_weights": 0.3,
}


def _fig5_trial(key: str) -> dict:
    if key.startswith("b_"):  # the support changes: smooth with Eq. (33), jumps when switched at once
        jumps = (1.0, 0.1) if key == "b_eq33" else (30.0, 1.0)
        return {"fell": False, "contact_force_jump_max_n": jumps[0], "torque_jump_max_nm": jumps[1]}
    return {"fell": False, "required_mu_max": FIG5_FIGURES[key.split("_", 1)[1]]}


def _fig5_logs(key: str) -> dict:
    t = np.linspace(0.0, 2.0, 21)
    return {
        "diagnostics_t": t,
        "num_support": np.full(len(t), 3.0),
        "mu_required": np.full(len(t), 0.3),
        "forces": np.ones((12, len(t))),
        "tau_t": t,
        "tau": np.ones((12, len(t))),
    }


def test_fig5_claims_fail_on_a_fallen_failed_or_nan_trial_and_no_other(tmp_path):
    from hosc.experiments.fig5 import RunFig5

    def run(**changes):
        return _claims(RunFig5(str(tmp_path), FedSweep(_fed(_fig5_trial, **changes), _fig5_logs)))

    claims = run()
    assert _holding(claims) == set(claims) and len(claims) == 5
    # Fig. 5a's figure of a walk that fell is no figure.
    claims = run(a_min_friction=FALL)
    failing = {"fig5a_min_friction_lowers_friction", "fig5a_min_tangential_as_good"}
    assert _holding(claims) == set(claims) - failing
    assert all(f"a_min_friction {FALL_TEXT}" in claims[name]["reasons"] for name in failing)
    # Nor are the abrupt support change's jumps, which a fall makes only larger.
    claims = run(b_abrupt=FALL)
    assert _holding(claims) == set(claims) - {"fig5b_abrupt_jumps"}
    assert claims["fig5b_abrupt_jumps"]["reasons"] == [f"b_abrupt {FALL_TEXT}"]
    claims = run(stand_none={"required_mu_max": float("nan")})
    assert _holding(claims) == set(claims) - {"fig5a_normals_halve_friction_on_four_feet"}
    assert "stand_none: required_mu_max is nan" in claims["fig5a_normals_halve_friction_on_four_feet"]["reasons"]
    claims = run(b_eq33={"error": "RuntimeError: no contact"})
    assert _holding(claims) == set(claims) - {"fig5b_eq33_smooth", "fig5b_abrupt_jumps"}
    assert claims["fig5b_eq33_smooth"]["reasons"] == ["b_eq33 failed: RuntimeError: no contact"]


def test_fig6_claims_fail_on_a_figure_that_is_not_finite_and_the_tuned_ones_are_calibrations():
    from hosc.experiments.fig6 import FIG6_AMPLITUDES, Fig6Claims

    steps = {
        "position": {"rise_time_s": 0.04, "overshoot": 0.02, "settling_time_s": 0.1},
        "cascaded": {"rise_time_s": 0.04, "overshoot": 0.3, "settling_time_s": 0.5},
    }
    bandwidths = dict.fromkeys(FIG6_AMPLITUDES, 9.0) | {FIG6_AMPLITUDES[-1]: 4.5}
    claims = {claim["id"]: claim for claim in Fig6Claims(steps, bandwidths, 11.0)}
    assert _holding(claims) == set(claims)
    # K_tau, the LQR weights, the gear speed limit and the cascade's gains were tuned to these figures.
    assert {name for name, claim in claims.items() if claim["label"] == "calibration"} == {
        "fig6a_rise",
        "fig6b_small_signal",
        "fig6b_large_signal",
        "torque_bandwidth",
    }
    assert {name for name, claim in claims.items() if claim["label"] == "outcome"} == {
        "fig6a_damping",
        "fig6a_settling",
    }
    # A cascade that never settles (StepFigures: inf), a bandwidth never reached (Bandwidth: nan).
    unsettled = {**steps, "cascaded": {**steps["cascaded"], "settling_time_s": float("inf")}}
    claims = {claim["id"]: claim for claim in Fig6Claims(unsettled, bandwidths, float("nan"))}
    assert _holding(claims) == set(claims) - {"fig6a_settling", "torque_bandwidth"}
    assert claims["fig6a_settling"]["reasons"] == ["measured.cascaded_s is inf"]
    assert claims["torque_bandwidth"]["reasons"] == ["measured is nan"]


def _fig7_logs(offset: float = 0.0):
    def logs(key):
        from hosc.model.naming import LEGS

        t = np.linspace(0.0, 10.0, 201)
        reference = np.stack([0.05 * t, 0.03 * np.sin(t), np.full(len(t), 0.345)], axis=1)  # lateral range 6 cm
        state = np.zeros((37, len(t)))
        state[4:7] = reference.T + (offset if key == "realistic" else 0.0)
        swings = np.array([[1.0 + k, 1.5 + k, LEGS.index(leg)] for k, leg in enumerate(("LH", "LF", "RH", "RF"))])
        return {
            "t": t,
            "state": state,
            "base_reference": reference,
            "feet": np.zeros((len(t), 4, 3)),
            "foot_reference": np.zeros((len(t), 36)),
            "swings": swings,
        }

    return logs


def _fig7_walk(key: str) -> dict:
    return {"fell": False, "sim_time_s": 12.0, "distance_m": 0.5, "swing_foot_rms_error_m": 0.002}


def test_fig7_claims_fail_on_a_fallen_failed_or_nan_walk_and_hold_their_bounds(tmp_path):
    from hosc.experiments.fig7 import RunFig7

    def run(offset=0.0, **changes):
        return _claims(RunFig7(str(tmp_path), FedSweep(_fed(_fig7_walk, **changes), _fig7_logs(offset))))

    claims = run(offset=0.001)
    assert _holding(claims) == set(claims) == {"fig7a_base_trajectories_agree", "fig7b_swing_foot_tracking"}
    assert claims["fig7a_base_trajectories_agree"]["measured"]["lateral_range_m"] == pytest.approx(0.06, rel=1e-3)
    claims = run(realistic=FALL)
    assert _holding(claims) == set()
    assert all(claim["reasons"] == [f"realistic {FALL_TEXT}"] for claim in claims.values())
    claims = run(idealized={"error": "RuntimeError: no contact"})
    assert _holding(claims) == set()
    assert all("idealized failed: RuntimeError: no contact" in claim["reasons"] for claim in claims.values())
    claims = run(realistic={"swing_foot_rms_error_m": float("nan")})
    assert _holding(claims) == {"fig7a_base_trajectories_agree"}
    assert "realistic: swing_foot_rms_error_m is nan" in claims["fig7b_swing_foot_tracking"]["reasons"]
    # The bounds: a tenth of the base reference's lateral range (6 mm here), a tenth of FlatWalk's 5 cm step height.
    assert "fig7a_base_trajectories_agree" not in _holding(run(offset=0.004))  # 6.9 mm RMS over x, y and z
    claims = run(realistic={"swing_foot_rms_error_m": 0.0051})
    assert _holding(claims) == {"fig7a_base_trajectories_agree"}
    assert claims["fig7b_swing_foot_tracking"]["reasons"] == []


def _fig9_logs(slide_from: float | None = None):
    """The stem walk's logs: twelve swings, LH LF RH RF, one a second (the eighth ends at 8.5 s); the left-front
    foot stands still, or slides 10 cm over the second after `slide_from` (within one of its stances)."""

    def logs(key):
        from hosc.model.naming import LEGS

        t = np.linspace(0.0, 14.0, 1401)
        order = ("LH", "LF", "RH", "RF")
        swings = np.array([[1.0 + k, 1.5 + k, LEGS.index(order[k % 4])] for k in range(12)])
        feet = np.zeros((len(t), 4, 3))
        if slide_from is not None:
            feet[:, LEGS.index("LF"), 1] = 0.1 * np.clip(t - slide_from, 0.0, 1.0)
        return {"t": t, "feet": feet, "swings": swings}

    return logs


def _fig9_walk(key: str) -> dict:
    walked = {"fell": False, "sim_time_s": 14.0, "distance_m": 1.25, "distance_planned_m": 1.225}
    return {**walked, **FALL, "sim_time_s": 5.0} if key == "flat" else walked


def test_fig9_claims_fail_on_a_fallen_failed_or_nan_walk_and_judge_the_flat_walk_within_two_gait_cycles(tmp_path):
    from hosc.experiments.fig9 import RunFig9

    def run(slide_from=None, **changes):
        return _claims(RunFig9(str(tmp_path), FedSweep(_fed(_fig9_walk, **changes), _fig9_logs(slide_from))))

    claims = run()
    assert _holding(claims) == set(claims) == {"fig9_flat_assumption_fails", "fig9_normals_walk_on"}
    claims = run(terrain=FALL)
    assert _holding(claims) == {"fig9_flat_assumption_fails"}
    assert claims["fig9_normals_walk_on"]["reasons"] == [f"terrain {FALL_TEXT}"]
    claims = run(terrain={"distance_m": float("nan")})
    assert _holding(claims) == {"fig9_flat_assumption_fails"}
    assert "terrain: distance_m is nan" in claims["fig9_normals_walk_on"]["reasons"]
    claims = run(flat={"error": "RuntimeError: no contact"})
    assert _holding(claims) == {"fig9_normals_walk_on"}
    assert claims["fig9_flat_assumption_fails"]["reasons"] == ["flat failed: RuntimeError: no contact"]
    # A flat-ground walk that does not fall: it fails the paper's way only if its left-front foot slips in the
    # first two gait cycles (to 8.5 s), not later; the walk on the normals may slip at no time.
    standing = {"fell": False, "sim_time_s": 14.0}
    for slide_from, flat_fails in ((7.0, True), (11.0, False)):
        claims = run(slide_from=slide_from, flat=standing)
        assert claims["fig9_flat_assumption_fails"]["holds"] is flat_fails, slide_from
        assert claims["fig9_flat_assumption_fails"]["reasons"] == []
        assert not claims["fig9_normals_walk_on"]["holds"]


def _campaign_walk(key: str) -> dict:
    return {"fell": False, "sim_time_s": 30.0, "distance_m": 2.0, "distance_planned_m": 2.0, "foot_slip_max_m": 0.003}


def test_robustness_claims_count_a_fall_and_fail_on_a_failed_or_nan_trial_or_too_few(tmp_path, quick_scenarios):
    from hosc.experiments.robustness import RunRobustness

    def run(seeds=MIN_TRIALS_OVER_SEEDS, **changes):
        return _claims(RunRobustness(str(tmp_path), FedSweep(_fed(_campaign_walk, **changes), seeds=seeds)))

    claims = run()
    assert _holding(claims) == set(claims) == {f"robustness_{n}" for n in ("FlatWalk", "StemWalk", "RoughWalk")}
    # A fall is a failed walk, counted: 39 of 40 is below FlatWalk's 99 %.
    claims = run(FlatWalk_007=FALL)
    assert _holding(claims) == {"robustness_StemWalk", "robustness_RoughWalk"}
    assert claims["robustness_FlatWalk"]["measured"]["successes"] == 39
    assert claims["robustness_FlatWalk"]["reasons"] == []
    claims = run(StemWalk_003={"distance_m": float("nan")}, RoughWalk_000={"error": "RuntimeError: worker died"})
    assert _holding(claims) == {"robustness_FlatWalk"}
    assert claims["robustness_StemWalk"]["reasons"] == ["StemWalk_003: distance_m is nan"]
    assert claims["robustness_RoughWalk"]["reasons"] == ["RoughWalk_000 failed: RuntimeError: worker died"]
    claims = run(seeds=10)
    assert _holding(claims) == set()
    assert all(claim["reasons"] == ["10 trials; a claim over seeds needs at least 40"] for claim in claims.values())


def test_the_terrain_claims_count_a_fall_and_fail_on_a_failed_or_nan_trial_or_too_few(tmp_path, quick_scenarios):
    from hosc.experiments.terrain import RunTerrain

    def slips(key):  # the true normals slip less than the flat-ground assumption on every course
        return {**_campaign_walk(key), "foot_slip_max_m": 0.004 if "flat_normals" in key else 0.002}

    def run(seeds=MIN_TRIALS_OVER_SEEDS, **changes):
        return _claims(RunTerrain(str(tmp_path), FedSweep(_fed(slips, **changes), seeds=seeds)))

    claims = run()
    assert _holding(claims) == set(claims) and len(claims) == 6
    # A fall is counted in the success rate (39 of 40 is above 90 %) and leaves its seed unpaired: 39 pairs.
    claims = run(slope_true_normals_004=FALL)
    assert _holding(claims) == set(claims) - {"terrain_slope_normals_slip_less"}
    assert claims["terrain_slope_walks"]["measured"]["successes"] == 39
    assert claims["terrain_slope_normals_slip_less"]["reasons"] == ["39 trials; a claim over seeds needs at least 40"]
    claims = run(steps_flat_normals_002={"foot_slip_max_m": float("nan")}, rough_true_normals_001={"error": "E"})
    assert _holding(claims) == {"terrain_slope_walks", "terrain_slope_normals_slip_less", "terrain_steps_walks"}
    assert claims["terrain_steps_normals_slip_less"]["reasons"] == ["steps_flat_normals_002: foot_slip_max_m is nan"]
    for name in ("terrain_rough_walks", "terrain_rough_normals_slip_less"):
        assert "rough_true_normals_001 failed: E" in claims[name]["reasons"]
    claims = run(seeds=5)
    assert _holding(claims) == set()
    assert all("5 trials; a claim over seeds needs at least 40" in claim["reasons"] for claim in claims.values())


def _trot_walk(key: str) -> dict:
    """A trot that walks its course (3 m of the sweep, 10 m of the campaign) within 1 cm/s of the command."""
    planned = 3.0 if key.startswith("speed") else 10.0
    return {
        "fell": False,
        "sim_time_s": 25.0,
        "trot_distance_m": planned,
        "trot_distance_planned_m": planned,
        "trot_velocity_rms_error_mps": 0.01,
        "foot_slip_max_m": 0.004,
    }


def test_the_trot_claims_count_a_campaign_fall_and_fail_on_a_fallen_failed_or_nan_trial_or_too_few(
    tmp_path, quick_scenarios
):
    from hosc.experiments.trot import RunTrot

    def run(seeds=100, **changes):
        return _claims(RunTrot(str(tmp_path), FedSweep(_fed(_trot_walk, **changes), seeds=seeds)))

    claims = run()
    walk_pushes = {"walk_push_cascade", "walk_push_hqp"}
    assert _holding(claims) == set(claims) == {"trot_speeds", "trot_push_recovered", "trot_campaign", *walk_pushes}
    assert claims["walk_push_hqp"]["measured"] == {"survived": 16, "pushes": 16}
    # One fall of the static walk's 16 pushes fails its formulation's claim, with the reason; the other holds.
    claims = run(walk_push_cascade_right_5=FALL)
    assert _holding(claims) == {"trot_speeds", "trot_push_recovered", "trot_campaign", "walk_push_hqp"}
    assert claims["walk_push_cascade"]["measured"] == {"survived": 15, "pushes": 16}
    assert claims["walk_push_cascade"]["reasons"] == [f"walk_push_cascade_right_5 {FALL_TEXT}"]
    # The campaign counts falls and short walks (95 of 100 hold, 94 do not).
    falls = {f"Trot_{k:03d}": FALL for k in range(4)}
    claims = run(**falls, Trot_004={"trot_distance_m": 8.9})
    assert claims["trot_campaign"]["holds"] and claims["trot_campaign"]["measured"]["successes"] == 95
    claims = run(**falls, Trot_004={"trot_distance_m": 8.9}, Trot_005=FALL)
    assert _holding(claims) == {"trot_speeds", "trot_push_recovered", *walk_pushes}
    assert claims["trot_campaign"]["measured"]["successes"] == 94
    # A fallen, failed or NaN trial fails the claim that reads it, with the reason.
    claims = run(speed_hybrid_0_3=FALL, push_040={"error": "E"})
    assert _holding(claims) == {"trot_campaign", *walk_pushes}
    assert claims["trot_speeds"]["reasons"] == [f"speed_hybrid_0.3 {FALL_TEXT}"]
    assert claims["trot_push_recovered"]["reasons"] == ["push_040 failed: E"]
    claims = run(speed_hybrid_0_7={"trot_velocity_rms_error_mps": float("nan")})
    assert claims["trot_speeds"]["reasons"] == [
        "speed_hybrid_0.7: trot_velocity_rms_error_mps is nan",
        "measured.velocity_rms_error_mps.speed_hybrid_0.7 is nan",
    ]
    # Too slow at one speed: the claim does not hold, for no other reason. The all-torque mode is not claimed.
    claims = run(speed_hybrid_0_5={"trot_velocity_rms_error_mps": 0.06}, speed_torque_0_5=FALL)
    assert _holding(claims) == {"trot_push_recovered", "trot_campaign", *walk_pushes}
    assert claims["trot_speeds"]["reasons"] == []
    claims = run(seeds=40)
    assert claims["trot_campaign"]["reasons"] == ["40 trials; a claim over seeds needs at least 100"]


def _solvers_walk(key: str) -> dict:
    """A walk that meets every target set for hqp: within mu_safety 0.4 and 0.45 in the simulator, 1 mm of slip."""
    return {
        **_campaign_walk(key),
        "foot_slip_max_m": 0.001,
        "required_mu_max": 0.4,
        "friction_ratio_max": 0.44,
        "torque_saturated_ticks": 0,
        "controller_tick_median_us": 700.0,
        "controller_tick_p99_us": 1200.0,
        "hqp_bounded_ticks": 20,
        "hqp_relaxed_ticks": 0,
        "hqp_qp_failures": 0,
    }


SOLVERS_CLAIMS = {
    "solvers_hqp_RoughWalk_draw_044_walks",
    "solvers_hqp_RoughWalk_campaign",
    "solvers_hqp_FlatWalk_mu_safety_0.4_friction",
    "solvers_hqp_FlatWalk_friction_0.4_slip",
    "solvers_hqp_FlatWalk_friction_0.5_walks",
    "solvers_hqp_StemWalk_friction_0.5_walks",
}


def test_the_solvers_claims_hold_their_bounds_count_a_campaign_fall_and_fail_on_a_fallen_failed_or_nan_trial(
    quick_scenarios,
):
    from hosc.experiments.solvers import SolversClaims, SolversTrials

    # What RunSolvers gives SolversClaims, drawn once per number of seeds (RunSolvers itself is tested with the
    # report it writes).
    parameters = {seeds: SolversTrials(seeds)[1] for seeds in (100, MIN_TRIALS_OVER_SEEDS)}

    def run(seeds=100, **changes):
        results = _fed(_solvers_walk, **changes)
        return _claims({"claims": SolversClaims({key: results(key) for key in parameters[seeds]}, parameters[seeds])})

    claims = run()
    assert _holding(claims) == set(claims) == SOLVERS_CLAIMS
    # The cascade's walks are shown beside hqp's, not judged: its falls make no claim fail.
    cascade_falls = {f"{variant}_cascade": FALL for variant in ("FlatWalk_friction_0_5", "StemWalk_friction_0_5")}
    claims = run(RoughWalk_044_cascade=FALL, **cascade_falls)
    assert _holding(claims) == SOLVERS_CLAIMS
    assert claims["solvers_hqp_StemWalk_friction_0.5_walks"]["measured"]["cascade"]["fell"] is True
    # Draw 44 falls: its own claim fails and says why; in the campaign it is one failed walk of 100 (99 %).
    claims = run(RoughWalk_044_hqp=FALL)
    assert _holding(claims) == SOLVERS_CLAIMS - {"solvers_hqp_RoughWalk_draw_044_walks"}
    assert claims["solvers_hqp_RoughWalk_draw_044_walks"]["reasons"] == [f"RoughWalk_044_hqp {FALL_TEXT}"]
    assert claims["solvers_hqp_RoughWalk_campaign"]["measured"]["hqp"]["successes"] == 99
    # A second one is below 99 of 100, with no reason beyond the rate.
    claims = run(RoughWalk_044_hqp=FALL, RoughWalk_017_hqp={"distance_m": 1.0})
    assert not claims["solvers_hqp_RoughWalk_campaign"]["holds"]
    assert claims["solvers_hqp_RoughWalk_campaign"]["reasons"] == []
    # The bounds: the 0.4 commanded, 0.45 in the simulator, 2 mm of slip on friction 0.4.
    for changes, failing in (
        ({"FlatWalk_mu_safety_0_4_hqp": {"required_mu_max": 0.41}}, "solvers_hqp_FlatWalk_mu_safety_0.4_friction"),
        ({"FlatWalk_mu_safety_0_4_hqp": {"friction_ratio_max": 0.46}}, "solvers_hqp_FlatWalk_mu_safety_0.4_friction"),
        ({"FlatWalk_friction_0_4_hqp": {"foot_slip_max_m": 0.0021}}, "solvers_hqp_FlatWalk_friction_0.4_slip"),
        ({"FlatWalk_friction_0_4_hqp": {"distance_m": 1.7}}, "solvers_hqp_FlatWalk_friction_0.4_slip"),
    ):
        claims = run(**changes)
        assert _holding(claims) == SOLVERS_CLAIMS - {failing}, changes
        assert claims[failing]["reasons"] == [], changes
    claims = run(FlatWalk_mu_safety_0_4_hqp={"required_mu_max": float("nan")})
    assert _holding(claims) == SOLVERS_CLAIMS - {"solvers_hqp_FlatWalk_mu_safety_0.4_friction"}
    reasons = claims["solvers_hqp_FlatWalk_mu_safety_0.4_friction"]["reasons"]
    assert "FlatWalk_mu_safety_0.4_hqp: required_mu_max is nan" in reasons
    claims = run(FlatWalk_friction_0_4_hqp=FALL, StemWalk_friction_0_5_hqp={"error": "RuntimeError: no contact"})
    assert _holding(claims) == SOLVERS_CLAIMS - {
        "solvers_hqp_FlatWalk_friction_0.4_slip",
        "solvers_hqp_StemWalk_friction_0.5_walks",
    }
    assert claims["solvers_hqp_FlatWalk_friction_0.4_slip"]["reasons"] == [f"FlatWalk_friction_0.4_hqp {FALL_TEXT}"]
    assert claims["solvers_hqp_StemWalk_friction_0.5_walks"]["reasons"] == [
        "StemWalk_friction_0.5_hqp failed: RuntimeError: no contact"
    ]
    # The campaign's target is 99 of 100 draws: at the default 40 seeds it gives its figures and fails for too few;
    # draw 44 is walked whatever --seeds is.
    claims = run(seeds=MIN_TRIALS_OVER_SEEDS)
    assert _holding(claims) == SOLVERS_CLAIMS - {"solvers_hqp_RoughWalk_campaign"}
    assert claims["solvers_hqp_RoughWalk_campaign"]["reasons"] == ["40 trials; a claim over seeds needs at least 100"]
    assert claims["solvers_hqp_RoughWalk_campaign"]["measured"]["hqp"]["trials"] == MIN_TRIALS_OVER_SEEDS


def test_the_scaling_claim_fails_on_a_fallen_or_failed_trial(tmp_path, monkeypatch, quick_scenarios):
    import time

    from hosc.experiments.scaling import RunScaling

    def sweep(changes):
        def run(trials, folder, workers, label):  # one worker four times as slow as two
            time.sleep(0.2 / workers**2)
            return {
                key: {"fell": False, "wall_time_s": 0.01, **changes.get(f"workers_{workers}/{key}", {})}
                for key in trials
            }

        return run

    def claim(**changes):
        monkeypatch.setattr("hosc.experiments.scaling.RunSweep", sweep(changes))
        return RunScaling(str(tmp_path), count=4)["claims"][0]

    assert claim()["holds"]
    fallen = claim(**{"workers_2/stand_01": FALL})
    assert not fallen["holds"] and fallen["reasons"] == [f"workers_2/stand_01 {FALL_TEXT}"]
    failed = claim(**{"workers_1/stand_03": {"error": "RuntimeError: worker died"}})
    assert not failed["holds"] and failed["reasons"] == ["workers_1/stand_03 failed: RuntimeError: worker died"]


# docs/results.md against the code: the page may name only the claims (with their labels, statements and targets)
# and the scenarios that the code has, and it says at which commit its results were run.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _code_claims(out: str, monkeypatch) -> dict:
    """Every experiment's claims as the code states them (id -> experiment, label, statement, target), each
    experiment fed the trials above (the figures they hold do not matter here), and the claims by experiment."""
    import time

    from hosc.experiments.fig4 import RunFig4
    from hosc.experiments.fig5 import RunFig5
    from hosc.experiments.fig6 import FIG6_AMPLITUDES, Fig6Claims
    from hosc.experiments.fig7 import RunFig7
    from hosc.experiments.fig9 import RunFig9
    from hosc.experiments.robustness import RunRobustness
    from hosc.experiments.scaling import RunScaling
    from hosc.experiments.solvers import SolversClaims, SolversTrials
    from hosc.experiments.terrain import RunTerrain
    from hosc.experiments.trot import RunTrot

    def folder(name):
        os.makedirs(os.path.join(out, name), exist_ok=True)
        return os.path.join(out, name)

    def scaling_sweep(trials, folder, workers, label):
        time.sleep(0.01)
        return {key: {"fell": False, "wall_time_s": 0.01} for key in trials}

    monkeypatch.setattr("hosc.experiments.scaling.RunSweep", scaling_sweep)
    steps = {kind: {"rise_time_s": 0.04, "overshoot": 0.1, "settling_time_s": 0.1} for kind in ("position", "cascaded")}
    parameters = SolversTrials(100)[1]
    claims = {
        "fig4": RunFig4(folder("fig4"), FedSweep(_fig4_walk), diagnosis=())["claims"],
        "fig5": RunFig5(folder("fig5"), FedSweep(_fig5_trial, _fig5_logs))["claims"],
        "fig6": Fig6Claims(steps, dict.fromkeys(FIG6_AMPLITUDES, 9.0), 11.0) if folder("fig6") else [],
        "fig7": RunFig7(folder("fig7"), FedSweep(_fig7_walk, _fig7_logs()))["claims"],
        "fig9": RunFig9(folder("fig9"), FedSweep(_fig9_walk, _fig9_logs()))["claims"],
        "robustness": RunRobustness(folder("robustness"), FedSweep(_campaign_walk, seeds=100))["claims"],
        "terrain": RunTerrain(folder("terrain"), FedSweep(_campaign_walk, seeds=100))["claims"],
        "solvers": SolversClaims({key: _solvers_walk(key) for key in parameters}, parameters),
        "trot": RunTrot(folder("trot"), FedSweep(_trot_walk, seeds=100))["claims"],
        "scaling": RunScaling(folder("scaling"))["claims"],
    }
    stated = {
        c["id"]: {"experiment": name, **{k: c[k].replace("|", "/") for k in ("label", "statement", "target")}}
        for name, group in claims.items()
        for c in group
    }
    return stated, {name: {"claims": group, "notes": []} for name, group in {"speed": [], **claims}.items()}


def _page_disagreements(page: str, readme: str, code: dict, scenarios: set, experiments: set) -> list[str]:
    """What docs/results.md (`page`) and the README's results table say that the code does not: a claim it
    lacks or states otherwise, a claim of a listed experiment that the page leaves out, a CamelCase word that is
    not a scenario, no commit in the header, a README table other than the page's own."""
    import re

    from hosc.experiments.common import ALL_EXPERIMENTS
    from hosc.experiments.report import README_TABLE_BEGIN, README_TABLE_END

    found = []
    header = re.search(r"at commit ([0-9a-f]{7,40})(?: with local changes)?, on (\d{4}-\d\d-\d\d)", page)
    if header is None:
        found.append("the header names no commit and date")
    elif "with local changes" in header.group(0):
        found.append(f"the results were run on commit {header.group(1)} with local changes")
    sections = re.split(r"^## .*\(`hosc-experiment (\w+)`\)$", page, flags=re.MULTILINE)
    listed = dict(zip(sections[1::2], sections[2::2], strict=True))
    for name in sorted(set(listed) - experiments):
        found.append(f"experiment {name} is not an experiment of the code")
    for name in ALL_EXPERIMENTS + ("terrain",):
        if name not in listed:
            found.append(f"experiment {name} has no section")
    for name, text in listed.items():
        rows = [line.split(" | ") for line in text.splitlines() if line.startswith("| ")]
        page_claims = {row[0][2:]: row for row in rows if len(row) == 6 and row[0] != "| claim"}
        for claim_id, row in page_claims.items():
            stated = code.get(claim_id)
            if stated is None or stated["experiment"] != name:
                found.append(f"claim {claim_id} is not a claim of experiment {name}")
                continue
            for column, field in ((1, "label"), (2, "statement"), (4, "target")):
                if row[column] != stated[field]:
                    found.append(f"claim {claim_id}: {field} {row[column]!r}; the code's: {stated[field]!r}")
        for claim_id in sorted(k for k, c in code.items() if c["experiment"] == name and k not in page_claims):
            found.append(f"claim {claim_id} of experiment {name} is not on the page")
    for word in sorted(set(re.findall(r"\b[A-Z][a-z]+(?:[A-Z][a-z0-9]+)+\b", page)) - scenarios):
        found.append(f"{word} is not a scenario")
    summary = [line.replace("](#", "](docs/results.md#") for line in page.split("\n\n")[2].splitlines()]
    begin, end = readme.find(README_TABLE_BEGIN), readme.find(README_TABLE_END)
    if begin < 0 or end < 0 or readme[begin + len(README_TABLE_BEGIN) : end].strip().splitlines() != summary:
        found.append("the README's results table is not the page's")
    return found


@pytest.fixture
def code(tmp_path, monkeypatch, quick_scenarios):
    from hosc.experiments.common import EXPERIMENTS
    from hosc.scenario import default_scenario_file, scenario_names

    claims, results = _code_claims(str(tmp_path / "fed"), monkeypatch)
    return claims, results, set(scenario_names(default_scenario_file())), set(EXPERIMENTS) - {"all"}


def test_the_results_page_check_passes_the_page_the_code_writes_and_fails_on_an_edited_claim_target_or_scenario(
    code, tmp_path
):
    from hosc.experiments.common import ALL_EXPERIMENTS
    from hosc.experiments.report import README_TABLE_BEGIN, README_TABLE_END, WriteResultsDoc
    from hosc.experiments.sweep import WriteJson

    claims, results, scenarios, experiments = code
    out, docs = tmp_path / "fed", tmp_path / "docs"
    for name, result in results.items():
        os.makedirs(out / name, exist_ok=True)
        WriteJson(str(out / name / "results.json"), result)
    index = {
        "claims": [{**c, "experiment": name} for name in ALL_EXPERIMENTS for c in results[name]["claims"]],
        "metrics": {name: {} for name in ALL_EXPERIMENTS},
        "run": {"commit": "0123456789ab", "date": "2026-12-25", "seeds": 100},
    }
    WriteJson(str(out / "results.json"), index)
    (tmp_path / "README.md").write_text(f"# hosc\n\n{README_TABLE_BEGIN}\n{README_TABLE_END}\n")
    WriteResultsDoc(str(out), str(docs), str(tmp_path / "README.md"))
    page, readme = (docs / "results.md").read_text(), (tmp_path / "README.md").read_text()
    assert _page_disagreements(page, readme, claims, scenarios, experiments) == []
    claim = "robustness_StemWalk"
    edits = {
        page.replace(f"| {claim} |", f"| {claim}_renamed |", 1): [
            f"claim {claim}_renamed is not a claim of experiment robustness",
            f"claim {claim} of experiment robustness is not on the page",
        ],
        page.replace(f" | {claims[claim]['target']} | ", " | a target of old | ", 1): [
            f"claim {claim}: target 'a target of old'; the code's: {claims[claim]['target']!r}"
        ],
        page + "\n- StemCrawl walks the course.\n": ["StemCrawl is not a scenario"],
        page.replace("at commit ", "at commit of ", 1): ["the header names no commit and date"],
        page.replace("0123456789ab", "0123456789ab with local changes", 1): [
            "the results were run on commit 0123456789ab with local changes"
        ],
    }
    for edited, expected in edits.items():
        assert edited != page
        assert _page_disagreements(edited, readme, claims, scenarios, experiments) == expected
    assert _page_disagreements(page, readme.replace("| [Fig. 4]", "| [Fig. 4a]"), claims, scenarios, experiments) == [
        "the README's results table is not the page's"
    ]


def test_a_section_written_apart_gives_the_page_the_whole_page_writer_gives_and_keeps_the_rest(code, tmp_path):
    from hosc.experiments.common import ALL_EXPERIMENTS
    from hosc.experiments.report import README_TABLE_BEGIN, README_TABLE_END, WriteResultsDoc, WriteResultsSection
    from hosc.experiments.sweep import WriteJson

    claims, results, scenarios, experiments = code
    index = {
        "claims": [{**c, "experiment": name} for name in ALL_EXPERIMENTS for c in results[name]["claims"]],
        "metrics": {name: {} for name in ALL_EXPERIMENTS},
        "run": {"commit": "0123456789ab", "date": "2026-12-25", "seeds": 100},
    }
    # The whole page with solvers' results in the folder, and one written without them, then given them apart.
    whole, part = tmp_path / "whole", tmp_path / "part"
    for out, names in ((whole, results), (part, [name for name in results if name not in ("solvers", "trot")])):
        for name in names:
            os.makedirs(out / name, exist_ok=True)
            WriteJson(str(out / name / "results.json"), results[name])
        WriteJson(str(out / "results.json"), index)
        (out / "README.md").write_text(f"# hosc\n\n{README_TABLE_BEGIN}\n{README_TABLE_END}\n")
        WriteResultsDoc(str(out), str(out / "docs"), str(out / "README.md"))
    page = (part / "docs" / "results.md").read_text()
    assert "(`hosc-experiment solvers`)" not in page and "(`hosc-experiment trot`)" not in page
    # trot goes after the last section, solvers before it.
    for name in ("trot", "solvers"):
        os.makedirs(tmp_path / name)
        WriteJson(str(tmp_path / name / "results.json"), results[name])
        WriteResultsSection(name, str(tmp_path / name), str(part / "docs"), str(part / "README.md"))
    for written in ("docs/results.md", "README.md"):
        assert (part / written).read_text() == (whole / written).read_text(), written
    page, readme = (part / "docs" / "results.md").read_text(), (part / "README.md").read_text()
    assert _page_disagreements(page, readme, claims, scenarios, experiments) == []
    held = sum(c["holds"] for c in results["solvers"]["claims"])
    assert f"solvers: {held} of {len(results['solvers']['claims'])} hold" in page.split("\n")[2]
    # A section run again replaces its own and nothing else: the totals and both tables follow its claims.
    rerun = {**results["trot"], "claims": [{**c, "holds": False, "reasons": []} for c in results["trot"]["claims"]]}
    rerun["run"] = {"commit": "ba9876543210", "date": "2026-12-26", "workers": 2, "seeds": 100}
    os.makedirs(tmp_path / "trot_again")
    WriteJson(str(tmp_path / "trot_again" / "results.json"), rerun)
    WriteResultsSection("trot", str(tmp_path / "trot_again"), str(part / "docs"), str(part / "README.md"))
    after = (part / "docs" / "results.md").read_text()
    trot = after[after.index('<a id="trot">') :]
    assert "Run on its own at commit ba9876543210, on 2026-12-26, with 2 worker(s) and 100 seeds." in trot
    assert f"trot: 0 of {len(rerun['claims'])} hold" in after.split("\n")[2]
    assert f"| 0 of {len(rerun['claims'])} | none |" in (part / "README.md").read_text()
    before_sections = page[page.index('<a id="speed">') : page.index('<a id="trot">')]
    assert before_sections in after  # every other section as it was
    with pytest.raises(ValueError, match="fig4 is part of all: its section is written by hosc-experiment all --docs"):
        WriteResultsSection("fig4", str(tmp_path / "solvers"), str(part / "docs"))
    with pytest.raises(ValueError, match="does not exist: write it first with hosc-experiment all --docs"):
        WriteResultsSection("solvers", str(tmp_path / "solvers"), str(tmp_path / "nowhere"))


def test_the_run_names_the_commit_of_the_source_it_ran():
    import subprocess

    from hosc.experiments.runner import SourceCommit

    commit = SourceCommit()
    if not os.path.isdir(os.path.join(ROOT, ".git")):
        assert commit.endswith("(not a git checkout)")
        return
    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True)
    assert commit in (head.stdout.strip(), f"{head.stdout.strip()} with local changes")


def test_an_experiment_run_apart_at_another_commit_says_so_on_the_page(tmp_path):
    from hosc.experiments.report import WriteResultsDoc
    from hosc.experiments.sweep import WriteJson

    out, docs = tmp_path / "out", tmp_path / "docs"
    os.makedirs(out)
    all_run = {"commit": "0123456789ab", "date": "2026-12-24", "seeds": 100}
    WriteJson(str(out / "results.json"), {"claims": [], "metrics": {}, "run": all_run})
    apart = (("terrain", "0123456789ab", 0), ("solvers", "ab0123456789", 0), ("trot", "ba9876543210", 150))
    for name, commit, resumed in apart:
        os.makedirs(out / name)
        run = {**all_run, "commit": commit, "date": "2026-12-25", "workers": 2, "trials": 153, "resumed": resumed}
        if name == "solvers":
            run["campaigns"] = ["RoughWalk"]
        results = {"claims": [], "metrics": {}, "notes": [], "run": run, "wall_time_s": 11.2}
        WriteJson(str(out / name / "results.json"), results)
    WriteResultsDoc(str(out), str(docs))
    page = (docs / "results.md").read_text()
    trot = page[page.index("(`hosc-experiment trot`)") :]
    terrain = page[page.index("(`hosc-experiment terrain`)") : page.index("(`hosc-experiment solvers`)")]
    assert "Run on its own at commit ba9876543210, on 2026-12-25, with 2 worker(s) and 100 seeds." in trot
    assert "Run on its own" not in terrain  # all's commit: the header's says it
    solvers = page[page.index("(`hosc-experiment solvers`)") : page.index("(`hosc-experiment trot`)")]
    assert (
        "Run on its own at commit ab0123456789, on 2026-12-25, with 2 worker(s) and 100 seeds (the robustness "
        "campaign's draws of RoughWalk only)." in solvers
    )
    # A run that resumed trials finished by an earlier one times only its own part, and says so.
    assert "Wall time: 11 s, of a run that took 150 of its 153 trials finished from an earlier run" in trot
    assert "Wall time: 11 s.\n" in terrain


def test_the_results_page_names_only_the_claims_targets_and_scenarios_of_the_code(code):
    import re
    import subprocess

    claims, _, scenarios, experiments = code
    with open(os.path.join(ROOT, "docs", "results.md")) as f:
        page = f.read()
    with open(os.path.join(ROOT, "README.md")) as f:
        readme = f.read()
    assert _page_disagreements(page, readme, claims, scenarios, experiments) == []
    commits = re.findall(r"at commit ([0-9a-f]{7,40})", page)
    if not os.path.isdir(os.path.join(ROOT, ".git")):
        return
    shallow = subprocess.run(
        ["git", "-C", ROOT, "rev-parse", "--is-shallow-repository"], capture_output=True, text=True
    )
    if shallow.stdout.strip() == "true":  # a shallow clone lacks the history the page's commits are in
        return
    for commit in commits:  # all's and those of the experiments run apart
        known = subprocess.run(["git", "-C", ROOT, "cat-file", "-e", f"{commit}^{{commit}}"], capture_output=True)
        assert known.returncode == 0, f"docs/results.md names commit {commit}, which is not in this repository"
