"""`python -m pinddp ...`: the pinddp command."""
import sys

from .cli import main

sys.exit(main())
