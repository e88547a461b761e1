"""Oracles and benchmarks, apart from the library API: the same problems in Crocoddyl /
mim_solvers, dense Newton-step references, the arm and reaching benchmarks."""
