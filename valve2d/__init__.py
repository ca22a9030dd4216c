"""valve2d: physics-engine simulation of the 2D digital servo valve.

The package's parts live in the repository's top-level folders:
`models/` (MJCF), `controllers/` (rate-limited microstepping), `sim/`
(parameters, physics laws, stepping, frequency response, rendering,
diagnosis, CLI).

Python API (notebooks)::

    from valve2d import PAPER, Run, Sine, simulate
    result = simulate(Run(Sine(0.25 * PAPER.full_stroke, 150.0), duration=0.1))
    result.t, result.theta, result.x
"""
__version__ = "0.1.0"

import os as _os
import sys as _sys

# Off-screen rendering on a headless Linux machine: MuJoCo picks its GL backend
# when first imported, so choose EGL before anything imports it.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from valve2d.sim.commands import Chirp, Sampled, Sine, Step  # noqa: E402
from valve2d.sim.effects import Effect  # noqa: E402
from valve2d.sim.parameters import PAPER, PAPER_AS_PRINTED, ValveParameters  # noqa: E402
from valve2d.sim.simulate import Run, SimulationResult, simulate, simulate_batch  # noqa: E402

__all__ = ["Chirp", "Sampled", "Sine", "Step", "Effect", "PAPER", "PAPER_AS_PRINTED",
           "ValveParameters", "Run", "SimulationResult", "simulate", "simulate_batch"]
