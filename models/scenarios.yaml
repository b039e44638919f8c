# Named scenarios of hosc. Each entry overrides the defaults of hosc/scenario.py::Scenario;
# `hosc-run --scenario_text '{...}'` overrides an entry in turn.

# StarlETH stands on flat ground under the joint PD + gravity compensation baseline.
Stand:
  simulation_duration: 3.0
  terrain: {kind: flat, friction: 0.8}

# StarlETH stands astride a tree stem (feet on the flanks, about 40 degrees inclined) under the hybrid
# operational space controller; the feet squeeze the stem with internal forces along the true normals.
StemStand:
  simulation_duration: 3.0
  terrain: {kind: stem, friction: 0.7, stem_radius: 0.27}
  initial_state: {base_height: 0.345}
  controller: {kind: hybrid_osc, force_method: min_tangential, normals: terrain}
  plan: {kind: stand}

# The hybrid operational space controller on four and three feet (ideal torque actuators, ground-truth
# state): a 3 cm base circle, then the left-front and the diagonal right-hind leg each lifted and held.
Balance:
  simulation_duration: 17.0
  terrain: {kind: flat, friction: 0.8}
  controller: {kind: hybrid_osc, projection: qr}
  plan: {kind: balance, circle_radius: 0.03, lift_legs: [LF, RH], hold_duration: 2.0}

# On the tree stem at friction 0.7 (below the 0.84 that vertical forces would need on its 40-degree
# flanks): the base shifts to a point of the right-front/hind triangle where the surface-normal least
# squares (29) needs little friction, the left-front leg lifts and is put down again.
StemShift:
  simulation_duration: 5.0
  terrain: {kind: stem, friction: 0.7, stem_radius: 0.27}
  initial_state: {base_height: 0.27}
  controller: {kind: hybrid_osc, force_method: min_tangential, normals: terrain}
  plan: {kind: balance, circle_radius: 0.0, lift_legs: [LF], shift_targets: [[-0.075, 0.0]], hold_duration: 1.5}

# StarlETH stands on rough ground: each foot on a face of a box of the seeded field (tops within +-4 cm,
# tilted up to 15 degrees), the contact forces along the true surface normals (Eq. 29).
RoughStand:
  simulation_duration: 3.0
  terrain: {kind: rough, friction: 0.8, rough_seed: 3}
  initial_state: {base_xy: [1.2, 0.0], base_height: 0.345}
  controller: {kind: hybrid_osc, force_method: min_tangential, normals: terrain}
  plan: {kind: stand}

# The static walk of Sec. VII-A, 2 m on flat ground, with hybrid control (Sec. V): swing legs position
# controlled by the actuators' LQG loops with predicted swing-leg accelerations (Eq. 19), the rest by the
# operational space controller; base way-points in the shrunk support triangles; contact forces blended over
# each support change (Eq. 33).
FlatWalk:
  simulation_duration: 45.0
  terrain: {kind: flat, friction: 0.8}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential}
  plan: {kind: walk}
  gait: {speed: 0.05, distance: 2.0, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0}

# Turning in place on flat ground: 16 steps of the static walk with no forward speed, the base and the
# footholds' home offsets turning 90 degrees at 0.098 rad/s (pi / 2 over the 16 s of stepping).
TurnInPlace:
  simulation_duration: 19.0
  terrain: {kind: flat, friction: 0.8}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential}
  plan: {kind: walk}
  gait: {speed: 0.0, yaw_rate: 0.0982, steps: 16, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05,
         touchdown_depth: 0.0}

# Walking sideways, to the left, 0.3 m at 0.02 m/s on flat ground.
SideStep:
  simulation_duration: 18.0
  terrain: {kind: flat, friction: 0.8}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential}
  plan: {kind: walk}
  gait: {speed: 0.0, lateral_speed: 0.02, distance: 0.3, swing_duration: 0.5, shift_duration: 0.5,
         step_height: 0.05, touchdown_depth: 0.0}

# Driving the robot by hand: `hosc-run --scenario_name Teleop --meshcat` (and --realtime 1.0) puts sliders for
# the forward and lateral speed and the yaw rate in the Meshcat page; the walk takes them at each touchdown.
# Without --meshcat it steps in place (the command is the gait's: zero), or follows the diagram's
# velocity_command input port.
Teleop:
  simulation_duration: 600.0
  terrain: {kind: flat, friction: 0.8}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential}
  plan: {kind: walk}
  gait: {speed: 0.0, steps: 600, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0}

# The static walk across the rough field of RoughStand's kind (seed 0: 15 cm boxes, tops within +-4 cm, tilted up
# to 15 degrees, from 0.6 m to 2.1 m ahead), 2.6 m: footholds kept clear of the boxes' edges (gait.edge_margin), the
# base tilted to the plane of the feet, swings raised over the boxes, the contact forces along the true normals (29)
# with load-adapted weights (an unloading foot's tangential force falls with its normal force), within the torque
# limits and every support foot pressing with at least 20 N, about a tenth of the robot's weight: at the default
# 2 N a foot that has just landed rested on its box with 0-2 N through the shift after (the base crossing the
# diagonal of the two others, which then carry it all) and slid 12 mm there; at 10 N, 8.4 mm; at 20 N, 2.4 mm.
RoughWalk:
  simulation_duration: 60.0
  terrain: {kind: rough, friction: 0.8, rough_seed: 0}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, normals: terrain,
               foot_weighting: load, unilateral: true, limit_torques: true,
               min_normal_force: 20.0}
  plan: {kind: walk}
  gait: {speed: 0.05, distance: 2.6, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0}

# FlatWalk's gait 15 degrees up a 0.45 m ramp (from 0.5 m ahead), over a 0.4 m level top and down again: the
# base pitched to the plane of the feet, the contact forces along the true normals (29) with load-adapted weights,
# every foot pressing and within the torque limits.
SlopeWalk:
  simulation_duration: 48.0
  terrain: {kind: slope, friction: 0.8, start: 0.5, slope_deg: 15.0, ramp_length: 0.45, top_length: 0.4}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, normals: terrain,
               foot_weighting: load, unilateral: true, limit_torques: true}
  plan: {kind: walk}
  gait: {speed: 0.05, distance: 2.1, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0}

# Two 6 cm steps up (treads 0.3 m, from 0.5 m ahead; the second is a 0.5 m landing) and two down, with SlopeWalk's
# controller: footholds clear of the edges, swings raised over them, the base lowered for each step down.
StepsWalk:
  simulation_duration: 45.0
  terrain: {kind: steps, friction: 0.8, start: 0.5, step_rise: 0.06, step_tread: 0.3, step_count: 2}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, normals: terrain,
               foot_weighting: load, unilateral: true, limit_torques: true}
  plan: {kind: walk}
  gait: {speed: 0.05, distance: 2.0, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0}

# The static walk along the tree stem (friction 0.7, flanks inclined 40 degrees): the feet land on the stem's
# surface and the contact forces follow the true surface normals (Eq. 29), with geometric weights adapted to
# the feet's loads and within the joints' torque limits. The base way-points stay near the stem's ridge line,
# where the three-foot stances need the least friction (gait.ridge_weight), and only where each three-foot
# stance can stand quasi-statically with friction 0.5 (80 % of the robustness campaign's lowest, 0.63; the rest
# left to the shifts' dynamics and the estimate's errors) within 90 % of the joints' torque limits (10 % for
# the linearized legs' Jacobians): on the thinnest and most slippery stems of that campaign's draws the walks
# that fell without these bounds walk.
StemWalk:
  simulation_duration: 30.0
  terrain: {kind: stem, friction: 0.7, stem_radius: 0.27}
  initial_state: {base_height: 0.27}
  actuators: sea
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, normals: terrain,
               foot_weighting: load, limit_torques: true}
  plan: {kind: walk}
  gait: {speed: 0.05, distance: 1.2, swing_duration: 0.5, shift_duration: 0.5, step_height: 0.05, touchdown_depth: 0.0,
         ridge_weight: 20.0, waypoint_rule: own_triangle, stance_friction: 0.5, stance_torque_ratio: 0.9}

# A trot at 0.5 m/s, 10 m on flat ground, on the SEAs and the OC-EKF: the diagonal pairs swing in turn (cycle 0.8 s
# standing, shorter with the speed; duty factor 0.6), their footholds by the capture-point rule from the estimate,
# the swing legs position controlled (hybrid, Sec. V), the stance legs by the contact-constrained hierarchy (hqp).
# On two feet a rotation of the base about their diagonal and a motion of the CoG across it are one degree of
# freedom, which the feet cannot hold both of: the attitude comes before the position here (the paper's order puts
# the position first, and a trot in it falls within 1.3 s), and the CoG moves across the diagonal as an inverted
# pendulum that the next footholds catch. Algorithm 1 (formulation: cascade) walks the nominal run too; hosc-experiment
# solvers compares the two.
Trot:
  simulation_duration: 25.0
  terrain: {kind: flat, friction: 0.8, ground_length: 16.0}
  actuators: sea
  estimator: ekf
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, formulation: hqp,
               tasks: [{name: support}, {name: base_orientation, kp: 150.0, kd: 25.0},
                       {name: base_position, kp: 150.0, kd: 25.0}, {name: swing_foot, kp: 400.0, kd: 40.0},
                       {name: joint_posture, kp: 20.0, kd: 5.0}]}
  plan: {kind: walk}
  gait: {kind: trot, speed: 0.5, distance: 10.0}

# Trot's gait at 0.7 m/s (StarlETH's fastest trot), 10 m.
TrotFast:
  simulation_duration: 20.0
  terrain: {kind: flat, friction: 0.8, ground_length: 16.0}
  actuators: sea
  estimator: ekf
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, formulation: hqp,
               tasks: [{name: support}, {name: base_orientation, kp: 150.0, kd: 25.0},
                       {name: base_position, kp: 150.0, kd: 25.0}, {name: swing_foot, kp: 400.0, kd: 40.0},
                       {name: joint_posture, kp: 20.0, kd: 5.0}]}
  plan: {kind: walk}
  gait: {kind: trot, speed: 0.7, distance: 10.0}

# Trot's gait around a circle of 1 m radius: 0.3 m/s and 0.3 rad/s to the left, once round (6.3 m), from 1.2 m to
# the right of the ground's centre line.
TrotTurn:
  simulation_duration: 27.0
  terrain: {kind: flat, friction: 0.8}
  initial_state: {base_xy: [0.0, -1.2]}
  actuators: sea
  estimator: ekf
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, formulation: hqp,
               tasks: [{name: support}, {name: base_orientation, kp: 150.0, kd: 25.0},
                       {name: base_position, kp: 150.0, kd: 25.0}, {name: swing_foot, kp: 400.0, kd: 40.0},
                       {name: joint_posture, kp: 20.0, kd: 5.0}]}
  plan: {kind: walk}
  gait: {kind: trot, speed: 0.3, yaw_rate: 0.3, distance: 6.28}

# Trot's gait at 0.3 m/s over a 2.5 m field of boxes whose level tops lie within +-2 cm of the ground (a 4 cm step
# at most between neighbours), from 0.6 m ahead, then on flat ground to 5 m: footholds on the terrain model's
# heights, clear of the boxes' edges, the contact forces along its normals.
TrotRough:
  simulation_duration: 20.0
  terrain: {kind: rough, friction: 0.8, rough_height: 0.02, rough_tilt_deg: 0.0, rough_length: 2.5, ground_length: 16.0}
  actuators: sea
  estimator: ekf
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, formulation: hqp,
               normals: terrain,
               tasks: [{name: support}, {name: base_orientation, kp: 150.0, kd: 25.0},
                       {name: base_position, kp: 150.0, kd: 25.0}, {name: swing_foot, kp: 400.0, kd: 40.0},
                       {name: joint_posture, kp: 20.0, kd: 5.0}]}
  plan: {kind: walk}
  gait: {kind: trot, speed: 0.3, distance: 5.0}

# Trot driven from the browser: with `hosc-run --meshcat --realtime 1`, the sliders in the Meshcat page command its
# forward and lateral speed and yaw rate, followed at gait.trot.acceleration; it trots in place until they move,
# for 600 s, on a ground 100 m long.
TrotTeleop:
  simulation_duration: 600.0
  terrain: {kind: flat, friction: 0.8, ground_length: 100.0}
  actuators: sea
  estimator: ekf
  controller: {kind: hybrid_osc, mode: hybrid, compensation: predicted, force_method: min_tangential, formulation: hqp,
               tasks: [{name: support}, {name: base_orientation, kp: 150.0, kd: 25.0},
                       {name: base_position, kp: 150.0, kd: 25.0}, {name: swing_foot, kp: 400.0, kd: 40.0},
                       {name: joint_posture, kp: 20.0, kd: 5.0}]}
  plan: {kind: walk}
  gait: {kind: trot, speed: 0.0, distance: 0.0}
