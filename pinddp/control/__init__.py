"""Controllers built on the solvers: receding-horizon MPC and the one-step lookahead law."""
