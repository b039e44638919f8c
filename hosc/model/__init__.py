"""The robot model: StarlETH's names, its MultibodyPlant, kinematics, terrain and initial pose."""
