"""`python -m pinddp.bench`: the side-by-side benchmark against Crocoddyl."""
import sys

from .arms import main

sys.exit(main())
