# Named scenarios of hosc. Each entry overrides the defaults of hosc/scenario.py::Scenario;
# `hosc-run --scenario_text '{...}'` overrides an entry in turn.

# StarlETH stands on flat ground under the joint PD + gravity compensation baseline.
Stand:
  simulation_duration: 3.0
  terrain: {kind: flat, friction: 0.8}

# StarlETH stands astride a tree stem (feet on the flanks, about 40 degrees inclined).
StemStand:
  simulation_duration: 3.0
  terrain: {kind: stem, friction: 0.9, stem_radius: 0.27}
  initial_state: {base_height: 0.345}
