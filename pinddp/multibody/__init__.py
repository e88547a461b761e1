"""Everything that calls Pinocchio: the multibody state, kinematics and SE(3) maps,
actuation and dynamics, residuals, limits, obstacles and collision, robot loading."""
