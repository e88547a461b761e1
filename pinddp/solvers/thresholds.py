"""The solvers' fixed thresholds, one home each (the tunable ones are fields of
`SolverOptions` and `ALOptions`)."""

# the regularization a zero one (reg_min = 0 is allowed) is raised to: from 0 a product
# with reg_incfactor would stay 0 forever
REG_FLOOR = 1e-9

# speculate on a full step (linearize its trial on the way, see ShootingSolver.try_step)
# only while the LQ model's expected improvement for it is below this fraction of the cost
SPECULATE_BELOW = 0.5

# central-difference step of DDP's second-order Hessians (SecondOrderModel), in tangent
# coordinates of x and in units of u
HESSIAN_FD_STEP = 1e-5

# AL: a round counts as stalled when the largest violation stays above this fraction of
# the previous round's (it fell by less than 1 %)
AL_STALL_FRACTION = 0.99

# AL: the fewest inner iterations one round may use, whatever ALOptions.round_fraction says
AL_MIN_ROUND_ITERATIONS = 10
