"""Panda reaching with inverse dynamics: the controls are joint accelerations, and the
torques tau = RNEA(q, v, a) follow from the trajectory.

The same task as reach_forward.py (which builds the problem; only the dynamics model
changes: `pinddp.InverseDynamics` instead of `pinddp.ForwardDynamics`, and the control
cost penalizes accelerations instead of u - g(q)):

    python examples/reach_inverse.py --html reach_inverse.html --json reach_inverse.json

Exit status 0 when the solver converged.
"""
from __future__ import annotations

import importlib.util
import pathlib
import sys


def _reach_forward():
    """The sibling example module, found next to this file from any working directory."""
    path = pathlib.Path(__file__).resolve().with_name("reach_forward.py")
    spec = importlib.util.spec_from_file_location("reach_forward", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("reach_forward", module)
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    forward = _reach_forward()
    # the whole summary paragraph, not its first line
    args = forward.parser(" ".join(__doc__.split("\n\n")[0].split())).parse_args(argv)
    return forward.run(args, "inverse")


if __name__ == "__main__":
    sys.exit(main())
