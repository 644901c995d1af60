"""The robot: constants, kinematics/dynamics model, state types and the robot interface."""
