"""Fig. 5 (Sec. VIII-A): (a) the friction each force method of Sec. VI needs on the tree stem, (b) support changes
with and without Eq. (33)."""

import os

import numpy as np

from hosc.experiments.common import Claim, Pyplot, RobotWeight, SaveFigure, ScenarioText, Sweep, TrialLogs

# Fig. 5a: the force methods of Sec. VI. tau_0 = 0 is `none`; (26) `min_force`; (29) `min_tangential`; (30)
# `min_friction`. The stem is given more friction than the 0.7 of the walk so that no method slides and all of
# them go through the same motion; the figure is the friction each one would need.
FIG5_FORCE_METHODS = ("none", "min_force", "min_tangential", "min_friction")
FIG5A_FRICTION = 1.5
# (29) once more with the geometric weights alpha_i adapted to the feet's loads (controller.foot_weighting: load,
# as StemWalk ships): reported beside the claim, which takes the methods as StemShift configures them (alpha = 1).
FIG5A_LOAD_WEIGHTS_KEY = "a_min_tangential_load_weights"
# Fig. 5b: support changes blended by Eq. (33), against switching the support at once.
FIG5_SUPPORT_CHANGES = ("eq33", "abrupt")
FIG5B_MAX_JUMP_FRACTION = 0.02  # of m g: "smooth" (the acceptance's bound)
FIG5B_VISIBLE_JUMP_FRACTION = 0.05  # of m g: a jump one sees in the plot


def Fig5Trials() -> dict:
    """Fig. 5a: StemShift (base shift, left-front leg lifted and put down on the stem) and StemStand (four feet on
    the stem) once per force method;
    Fig. 5b: the same with and without the support-change blending of Eq. (33)."""
    trials = {}
    for method in FIG5_FORCE_METHODS:
        override = {"terrain": {"friction": FIG5A_FRICTION}, "controller": {"force_method": method}}
        trials[f"a_{method}"] = ScenarioText("StemShift", override)
        trials[f"stand_{method}"] = ScenarioText("StemStand", override)
    trials[FIG5A_LOAD_WEIGHTS_KEY] = ScenarioText(
        "StemShift",
        {
            "terrain": {"friction": FIG5A_FRICTION},
            "controller": {"force_method": "min_tangential", "foot_weighting": "load"},
        },
    )
    for support_change in FIG5_SUPPORT_CHANGES:
        trials[f"b_{support_change}"] = ScenarioText("StemShift", {"controller": {"support_change": support_change}})
    return trials


def RunFig5(out: str, sweep: Sweep | None = None) -> dict:
    """Fig. 5 (Sec. VIII-A): (a) the friction each force distribution of Sec. VI needs on the 40-degree stem,
    (b) contact forces and joint torques through support changes with the blending of Eq. (33) and without."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    results = sweep.run(Fig5Trials(), out, save_logs=True)
    weight = RobotWeight()

    required, mean_required, load_weights_required = _PlotFig5a(plt, results, out)
    jumps = _PlotFig5b(plt, results, out)
    standing = {
        method: results[f"stand_{method}"].get("required_mu_max", float("nan")) for method in FIG5_FORCE_METHODS
    }
    high = min(required["none"], required["min_force"])
    claims = _Fig5Claims(results, required, standing, jumps, weight)
    notes = [
        f"5a: StemShift with the stem's friction raised to {FIG5A_FRICTION} so that no method slides and all go "
        "through the same motion; the figure is the largest commanded tangential/normal force ratio about the true "
        "surface normals over the ticks with two or more support feet.",
        "StemStand (four feet, 3 s) with the same friction and methods gives the four-feet claim.",
        f"Outside the claims: (29) with the geometric weights alpha_i adapted to the feet's loads (StemWalk's "
        f"controller.foot_weighting: load) needs {load_weights_required:.3f} at most on StemShift, "
        f"{max(load_weights_required, required['min_friction']) / high:.3f} of min(none, min_force) with (30).",
        "5b: StemShift at the stem's friction 0.7 with controller.support_change eq33 and abrupt; jumps after "
        "the first 0.2 s.",
    ]
    return {
        "claims": claims,
        "metrics": {
            "required_mu_max": required,
            "required_mu_mean": mean_required,
            "required_mu_max_standing": standing,
            "ratio_of_maxima": max(required["min_tangential"], required["min_friction"]) / high,
            "required_mu_max_min_tangential_load_weights": load_weights_required,
            "ratio_of_maxima_min_tangential_load_weights": max(load_weights_required, required["min_friction"]) / high,
            "support_change": jumps,
            "m_g_n": weight,
            "trials": results,
        },
        "notes": notes,
    }


def _PlotFig5a(plt, results: dict, out: str) -> tuple[dict, dict, float]:
    """Fig. 5a's plot; returns (the largest required friction per method, its mean, that of (29) with
    load-adapted weights)."""
    labels = {
        "none": "tau_0 = 0",
        "min_force": "min force (26)",
        "min_tangential": "normal least squares (29)",
        "min_friction": "min friction (30)",
    }
    styles = {"none": "k:", "min_force": "r-.", "min_tangential": "b-", "min_friction": "g--"}
    required, mean_required = {}, {}
    fig, ax = plt.subplots(figsize=(11, 4))
    for method in FIG5_FORCE_METHODS:
        key = f"a_{method}"
        result = results[key]
        required[method] = float("nan") if "error" in result else result.get("required_mu_max", float("nan"))
        if "error" in result:
            continue
        logs = TrialLogs(out, key)
        mu = np.where(logs["num_support"] >= 2, logs["mu_required"], np.nan)
        mean_required[method] = float(np.nanmean(mu))
        ax.plot(logs["diagnostics_t"], mu, styles[method], label=f"{labels[method]}: max {required[method]:.2f}")
    load_weights = results[FIG5A_LOAD_WEIGHTS_KEY]
    load_weights_required = load_weights.get("required_mu_max", float("nan"))  # an error record has none
    if "error" not in load_weights:
        logs = TrialLogs(out, FIG5A_LOAD_WEIGHTS_KEY)
        mu = np.where(logs["num_support"] >= 2, logs["mu_required"], np.nan)
        label = f"(29), load-adapted alpha_i: max {load_weights_required:.2f}"
        ax.plot(logs["diagnostics_t"], mu, "c-", lw=0.8, label=label)
    ax.axhline(0.7, color="gray", lw=0.8, label="the walk's stem friction 0.7")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("required friction coefficient")
    ax.set_title(
        f"StemShift at friction {FIG5A_FRICTION}: required friction on the 40-degree stem, shift and left-front "
        "lift (cf. Fig. 5a)",
        fontsize=10,
    )
    # Beside the axes, where it covers no curve.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    SaveFigure(fig, out, "fig5a_required_friction.png")

    return required, mean_required, load_weights_required


def _PlotFig5b(plt, results: dict, out: str) -> dict:
    """Fig. 5b's plot; returns the largest force and torque jumps of each support change, and whether it fell."""
    from hosc.model.naming import JOINTS, LEGS

    jumps = {}
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for column, support_change in enumerate(FIG5_SUPPORT_CHANGES):
        key = f"b_{support_change}"
        result = results[key]
        jumps[support_change] = {
            "contact_force_jump_max_n": result.get("contact_force_jump_max_n", float("nan")),
            "torque_jump_max_nm": result.get("torque_jump_max_nm", float("nan")),
            "fell": result.get("fell"),
        }
        if "error" in result:
            continue
        logs = TrialLogs(out, key)
        # The first ticks start the held outputs from zero; the plots start after them.
        forces_shown, torques_shown = logs["diagnostics_t"] > 0.01, logs["tau_t"] > 0.01
        for i, leg in enumerate(LEGS):
            # The diagnostics carry F_s, the force each foot exerts on the ground (Eq. 1's sign); plotted is the
            # ground's reaction on the foot, -F_s, positive up.
            axes[0, column].plot(
                logs["diagnostics_t"][forces_shown], -logs["forces"][3 * i + 2, forces_shown], label=leg
            )
        for j in range(3):  # the left-front leg's joints, which unload and reload
            axes[1, column].plot(logs["tau_t"][torques_shown], logs["tau"][j, torques_shown], label=JOINTS[j])
        axes[0, column].set_title(
            f"{support_change}: largest tick-to-tick jump "
            f"{jumps[support_change]['contact_force_jump_max_n']:.1f} N, "
            f"{jumps[support_change]['torque_jump_max_nm']:.2f} N m"
        )
        axes[0, column].set_ylabel("ground reaction on the foot, z up [N]", fontsize=8)
        axes[1, column].set_ylabel("joint torque [N m]")
        axes[1, column].set_xlabel("time [s]")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
    for row in range(2):  # one legend per row, beside the right-hand plot
        axes[row, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle("StemShift at friction 0.7: support changes with Eq. (33) and switched at once (cf. Fig. 5b)")
    fig.tight_layout()
    SaveFigure(fig, out, "fig5b_support_change.png")

    return jumps


def _Fig5Claims(results: dict, required: dict, standing: dict, jumps: dict, weight: float) -> list:
    """Fig. 5's claims from the largest required friction per method (on the stem's walk and standing) and the
    support changes' jumps; each reads its trials of `results`."""

    def reads(figures, *keys):
        return {"trials": {key: results[key] for key in keys}, "figures": figures}

    friction = ("required_mu_max",)
    jump = ("contact_force_jump_max_n", "torque_jump_max_nm")
    # The paper's words (Sec. VIII-A): with the surface normals the required friction "can be significantly
    # lowered" by (30), and (29) "performs quite as good" "with significantly less computational effort". Read as:
    # (30) at most half of the better of tau_0 = 0 and (26); (29) at most 0.6 of it and 1.5 times (30)'s.
    high = min(required["none"], required["min_force"])
    eq33, abrupt = jumps["eq33"], jumps["abrupt"]
    return [
        Claim(
            "fig5a_min_friction_lowers_friction",
            "on the stem, the required friction can be significantly lowered: min_friction (30) needs at most half "
            "of what the better of tau_0 = 0 and min_force (26) needs",
            {
                "none": required["none"],
                "min_force": required["min_force"],
                "min_friction": required["min_friction"],
                "ratio": required["min_friction"] / high,
            },
            "min_friction <= 0.5 x min(none, min_force), largest over the run",
            required["min_friction"] <= 0.5 * high,
            **reads(friction, "a_none", "a_min_force", "a_min_friction"),
        ),
        Claim(
            "fig5a_min_tangential_as_good",
            "min_tangential (29) performs quite as good: at most 0.6 of the better of tau_0 = 0 and (26), and at "
            "most 1.5 times what (30) needs",
            {
                "min_tangential": required["min_tangential"],
                "min_friction": required["min_friction"],
                "ratio_to_better_of_none_and_min_force": required["min_tangential"] / high,
                "ratio_to_min_friction": required["min_tangential"] / required["min_friction"],
            },
            "min_tangential <= 0.6 x min(none, min_force) and <= 1.5 x min_friction, largest over the run",
            required["min_tangential"] <= 0.6 * high and required["min_tangential"] <= 1.5 * required["min_friction"],
            **reads(friction, "a_none", "a_min_force", "a_min_tangential", "a_min_friction"),
        ),
        Claim(
            "fig5a_normals_halve_friction_on_four_feet",
            "standing on four feet on the stem, min_tangential (29) and min_friction (30) need at most half the "
            "friction of tau_0 = 0 and of min_force (26)",
            standing,
            "max(min_tangential, min_friction) <= 0.5 x min(none, min_force)",
            max(standing["min_tangential"], standing["min_friction"])
            <= 0.5 * min(standing["none"], standing["min_force"]),
            **reads(friction, *(f"stand_{method}" for method in FIG5_FORCE_METHODS)),
        ),
        Claim(
            "fig5b_eq33_smooth",
            "with Eq. (33) no commanded contact force jumps by 2 % of m g or more from one tick to the next",
            {"jump_n": eq33["contact_force_jump_max_n"], "fraction_of_mg": eq33["contact_force_jump_max_n"] / weight},
            f"< {FIG5B_MAX_JUMP_FRACTION} m g ({FIG5B_MAX_JUMP_FRACTION * weight:.1f} N), without a fall",
            eq33["contact_force_jump_max_n"] < FIG5B_MAX_JUMP_FRACTION * weight,
            **reads(jump, "b_eq33"),
        ),
        Claim(
            "fig5b_abrupt_jumps",
            "switching the support at once makes visible force and torque jumps",
            {
                "jump_n": abrupt["contact_force_jump_max_n"],
                "fraction_of_mg": abrupt["contact_force_jump_max_n"] / weight,
                "torque_jump_nm": abrupt["torque_jump_max_nm"],
                "eq33_torque_jump_nm": eq33["torque_jump_max_nm"],
            },
            f">= {FIG5B_VISIBLE_JUMP_FRACTION} m g, and torque jump >= 2 x that with Eq. (33)",
            abrupt["contact_force_jump_max_n"] >= FIG5B_VISIBLE_JUMP_FRACTION * weight
            and abrupt["torque_jump_max_nm"] >= 2 * eq33["torque_jump_max_nm"],
            **reads(jump, "b_abrupt", "b_eq33"),
        ),
    ]
