"""`python -m valve2d.sim.cli ...` is the `valve2d` command."""
import sys

from . import main

sys.exit(main())
