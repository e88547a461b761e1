"""Robot-agnostic optimal-control core: action models, costs, constraints, integrators,
the shooting problem and the Riccati step. Nothing here calls Pinocchio."""
