"""What a run is measured by: the run monitor, the walk's and the estimator's figures.

METRICS names every key a run's metrics (hosc-run's --metrics_out, a trial's JSON) may hold, with its meaning;
docs/reference.md lists the same keys, and the tests check that runs write no other.
"""

METRICS = {
    # What ran and how fast.
    "scenario": "the scenario's name (hosc-run)",
    "sim_time_s": "simulated time reached [s]",
    "wall_time_s": "wall time of the run [s]",
    "realtime_factor": "simulated time over wall time (hosc-run; timed after the compiled code is loaded)",
    "error": "what failed, when a component raised (the run's other figures are still written)",
    # The run monitor (ground truth, 250 Hz).
    "fell": "the base dropped more than fall.max_base_drop below its initial height or tilted past fall.max_tilt_deg",
    "fall_reason": "which of the two, with the values (only after a fall)",
    "base_height_min_m": "lowest base height [m]",
    "roll_max_deg": "largest absolute base roll [deg]",
    "pitch_max_deg": "largest absolute base pitch [deg]",
    "foot_slip_max_m": "largest distance a foot slid within one stance phase (the simulator's slip speed, integrated) "
    "[m]",
    "friction_ratio_max": "largest tangential-to-normal force ratio of a foot contact in the simulator",
    "friction_ratio_loaded_max": "the same over the contacts pressing at least 10 N (a loaded foot, not a touchdown's"
    " impact)",
    "stances_completed": "stances of a foot completed in the simulator: from a touchdown (the foot's first contact"
    " after at least 30 ms off the ground, and given a plan the first after the plan lifted it) to its next one;"
    " the stance the run starts in is not counted",
    "duty_factor": "over the completed stances: their total time in contact over the total of their cycles (the"
    " realized duty factor)",
    "gait_cycle_mean_s": "over the completed stances: the mean time from a foot's touchdown to its next (the"
    " realized cycle time) [s]",
    "foot_slip_mean_m": "over the completed stances: the mean distance a foot slid in one (the simulator's slip"
    " speed, integrated) [m]",
    "touchdowns_timed": "swings of the plan whose touchdown in the simulator was timed against the plan's",
    "touchdown_timing_mean_error_s": "over them: the mean of the actual touchdown's time less the plan's (the"
    " support state turning from swing to support), positive when late; resolution the monitor's 4 ms [s]",
    "touchdown_timing_rms_error_s": "... their RMS [s]",
    "touchdown_timing_max_error_s": "... and the largest in magnitude [s]",
    "stance_contacts_regained": "contacts a foot regained after at least 30 ms off the ground within one of the"
    " plan's stances (a bounce after touchdown, or a stance foot that lost the ground): each is part of that"
    " stance, not a step",
    "base_pos_rms_error_m": "RMS of the base position's distance from its reference [m]",
    # The controller (hybrid_osc), from its Context.
    "required_mu_max": "largest commanded tangential-to-normal force ratio of a stance foot, about the true normal",
    "allocator_fallbacks": "distributions in which a force optimizer failed and (29) was used",
    "allocator_torque_limited": "distributions that (29) gave within the torque limits by its QP (limit_torques)",
    "allocator_torque_infeasible": "of those, the ones in which no distribution met every limit",
    "allocator_normal_limited": "distributions that (29) gave with every support foot pressing by its QP (unilateral)",
    "hqp_bounded_ticks": "controller.formulation hqp: ticks on which a contact or torque limit bound a task's level",
    "hqp_relaxed_ticks": "hqp: ticks on which the limits could not all hold and were moved by their least violation",
    "hqp_qp_failures": "hqp: level QPs that did not end optimal (the level then took no step)",
    "early_touchdowns": "swing feet that touched the ground as they descended and supported from then on"
    " (controller.early_touchdown)",
    "lost_feet": "support feet that left where they stood with their switch open and were dropped from the support"
    " until they touched down again (controller.lost_feet)",
    "torque_saturated_ticks": "controller ticks on which the effort limits clipped a torque by more than 1e-3 N m"
    " (one bit of the drives' torque command)",
    "torque_saturation_max_nm": "the most the effort limits clipped a joint's torque on any tick [N m]",
    "controller_tick_median_us": "median wall time of a controller update inside the run [us]",
    "controller_tick_p99_us": "99th percentile of the same [us]",
    "controller_tick_inputs_median_us": (
        "median of the part of that update spent evaluating its input ports, which computes what upstream systems"
        " output (the planner's references, the contact switches) [us]"
    ),
    # Walks (plan.kind: walk).
    "distance_m": "base travel along x [m]",
    "lateral_distance_m": "base travel along y [m]",
    "heading_change_rad": "the base's turn about the vertical from start to end, positive to the left [rad]",
    "distance_planned_m": "the plan's distance (its footholds' centroid from first to last, in the plane) [m]",
    "mean_speed_mps": "the base's travel over the walking time, from the first step to the plan's end (or the run's"
    " end if it ends first) [m/s]",
    "distance_short_m": "how much less the base travelled along x than the plan as built takes its base from start"
    " to end, before any replanning or re-anchoring (negative: further) [m]",
    "steps": "swings completed",
    "replan_zmp_relaxed": "touchdown replans whose way-points could not keep the ZMP bounds (gait.zmp_margin)",
    "replan_infeasible": "touchdown replans that found no way-points in the measured support triangles and kept the"
    " last forecast",
    "replan_friction_relaxed": "touchdown replans whose way-points could not keep their three-foot stances within"
    " gait.stance_friction and gait.stance_torque_ratio (such a stance asks more friction or torque than the plan"
    " allows)",
    "replan_horizon_relaxed": "touchdown replans that kept those stance bounds for the step taken now but not for"
    " the later steps of their horizon",
    "replan_intersection_relaxed": "touchdown replans that kept them for the step taken now only by letting its"
    " way-point lie outside the next swing's support triangle (gait.waypoint_rule intersection)",
    "replan_torque_unmapped": "touchdown replans whose first stance was bounded without its joint torques, a foot"
    " being out of the legs' reach where its Jacobians were to be taken",
    "replan_command_not_finite": "touchdown replans whose velocity_command input held a NaN or an infinity (taken as"
    " zero: the walk steps in place)",
    "replan_command_limited": "touchdown replans whose velocity_command input was beyond the gait's limits (scaled"
    " onto them)",
    "trot_distance_m": "how far the trot's base moved in the plane from the first sample to the last [m]",
    "trot_distance_planned_m": "the trot's commanded distance, gait.distance (0: none) [m]",
    "trot_turned_rad": "how far the trot's base turned about the vertical from the first sample to the last [rad]",
    "trot_steady_s": "how long the trot's reference speed and yaw rate were constant, the speed not zero (steady"
    " trotting) [s]",
    "trot_velocity_rms_error_mps": "over the whole gait cycles of steady trotting: RMS of the base's mean velocity"
    " over each, along the reference's heading, less the commanded speed [m/s]",
    "trot_velocity_max_error_mps": "... and the largest of them in magnitude [m/s]",
    "trot_yaw_drift_rad_per_10m": "how far the heading turned from the commanded turn over steady trotting, per 10 m"
    " walked [rad]",
    "trot_cost_of_transport": "over steady trotting: the joints' positive mechanical power (commanded torques times"
    " joint velocities, at the logs' 10 ms samples) integrated, over the robot's weight times the distance walked",
    "trot_shortened_steps": "trot footholds the legs' workspace (gait.trot.max_step) shortened, counted on every"
    " update that moved one",
    "trot_command_not_finite": "trot planner updates (400 a second) whose velocity_command input held a NaN or an"
    " infinity (taken as zero: the trot slows to a trot in place)",
    "trot_command_limited": "trot planner updates whose velocity_command input was beyond the trot's limits"
    " (clipped onto them)",
    "planned_friction_max": "the most friction (29) needs standing still at any of the plan's way-points",
    "base_pos_swing_mean_abs_error_m": "mean distance of the base from its reference during swings (Fig. 4) [m]",
    "support_margin_min_m": "smallest distance of the CoG's ground projection inside the stance triangle during "
    "swings (negative: outside) [m]",
    "swing_foot_rms_error_m": "RMS distance of each swing foot from its reference during its swing (Fig. 7b) [m]",
    "swing_qdd_rms_radps2": "RMS acceleration of the swing legs' joints during their swings, each the mean over a"
    " log interval [rad/s^2]",
    "swing_qdd_error_rms_radps2": "RMS of the controller's accelerations for those joints (q_dd_k of Sec. V in hybrid"
    " mode, zero without compensation) minus theirs, over the same intervals [rad/s^2]",
    "touchdown_error_max_m": "largest horizontal distance between a planned and the actual foothold [m]",
    # The state estimator (estimator: ekf), against ground truth.
    "est_velocity_rmse_mps": "RMS of the base velocity error [m/s]",
    "est_horizontal_velocity_rmse_mps": "RMS of its horizontal part [m/s]",
    "est_horizontal_velocity_bias_mps": "magnitude of that part's mean over the run [m/s]",
    "est_xy_drift_m": "final horizontal position error [m]",
    "est_xy_drift_ratio": "the same over the horizontal path length",
    "est_z_drift_m": "largest vertical position error [m]",
    "est_roll_pitch_rmse_deg": "RMS of the tilt error [deg]",
    "est_yaw_drift_deg": "largest yaw error [deg]",
    "est_gated_updates": "stance legs' kinematic updates the slip gate dropped",
    "est_relinearized_footholds": "footholds whose estimate moved from the filter's linearization point by more than"
    " 4.2 times ekf.kinematic_noise (chi^2(3) at 99.95 %) and were re-linearized where they then were",
    # Trials of hosc-experiment.
    "torque_jump_max_nm": "largest tick-to-tick change of a commanded joint torque after 0.2 s [N m]",
    "contact_force_jump_max_n": "largest tick-to-tick change of a commanded contact force after 0.2 s [N]",
    # The CAN path (hardware other than sim).
    "can_bus_load_max": "largest share of a bus's bit rate one host cycle takes, at worst-case bit stuffing",
    "can_frames_lost": "frames lost on both ends",
    "can_frames_rejected": "frames rejected on both ends (the sum of the five below)",
    "can_frames_rejected_length": "of those, frames of another data length than theirs",
    "can_frames_rejected_crc": "frames that failed their CRC",
    "can_frames_rejected_range": "frames with a mode, status or command that no frame defines",
    "can_frames_rejected_id": "frames under an ID the receiver takes nothing under (at the host, a JointCommand too)",
    "can_frames_rejected_counter": "repeated commands, and late or second JointStates",
    "can_bus_reopened": "buses re-opened after a bus-off",
    "can_latency_s": "largest command-to-state latency [s]",
    "can_safe_mode": "the host's safe mode at the end of the run",
    "can_shadow_tau_spring_max_difference_Nm": "shadow: largest spring torque difference, direct against CAN [N m]",
    "can_shadow_q_max_difference_rad": "shadow: largest joint position difference, direct against CAN [rad]",
}
