"""valve2d: physics-engine simulation and mismatch diagnosis of the 2D digital servo valve.

The package's parts live in the repository's top-level folders:
`models/` (MJCF), `controllers/` (rate-limited microstepping), `sim/`
(parameters, physics laws, stepping, frequency response, rendering,
diagnosis, reports, CLI).

Python API (notebooks)::

    from valve2d import PAPER, Run, Sine, simulate
    result = simulate(Run(Sine(0.25 * PAPER.full_stroke, 150.0), duration=0.1))
    result.t, result.theta, result.x

    from valve2d import sweep, bandwidth, step_loss_map, run_audit, diagnose
    bode = sweep(PAPER, amplitudes=[0.25])          # sine-dwell frequency response
    outcome = diagnose("campaign/recordings")       # mismatch diagnosis of a recording set

The names below are imported on first use, so `import valve2d` (and the
`valve2d` command's start-up) stays fast.
"""
import os as _os
import sys as _sys

# Off-screen rendering on a headless Linux machine: MuJoCo picks its GL backend
# when first imported, so choose EGL before anything imports it.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

#: public name -> the module that defines it
_EXPORTS = {
    "Chirp": "valve2d.sim.commands", "Sampled": "valve2d.sim.commands", "Sine": "valve2d.sim.commands",
    "Step": "valve2d.sim.commands",
    "Effect": "valve2d.sim.effects", "VOCABULARY": "valve2d.sim.effects",
    "PAPER": "valve2d.sim.parameters", "PAPER_AS_PRINTED": "valve2d.sim.parameters",
    "ValveParameters": "valve2d.sim.parameters", "PARAMETER_SETS": "valve2d.sim.parameters",
    "Run": "valve2d.sim.simulate", "SimulationResult": "valve2d.sim.simulate", "simulate": "valve2d.sim.simulate",
    "simulate_batch": "valve2d.sim.simulate",
    "Recording": "valve2d.sim.recording", "read_recording": "valve2d.sim.recording",
    "read_recording_set": "valve2d.sim.recording", "write_recording": "valve2d.sim.recording",
    "sweep": "valve2d.sim.frequency", "bandwidth": "valve2d.sim.frequency", "SweepResult": "valve2d.sim.frequency",
    "step_loss_map": "valve2d.sim.step_loss", "StepLossMap": "valve2d.sim.step_loss",
    "run_audit": "valve2d.sim.audit", "compute_audit": "valve2d.sim.audit",
    "diagnose": "valve2d.sim.diagnosis",
    "Valve2dError": "valve2d.sim.errors", "NumericalInstability": "valve2d.sim.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name):
    if name == "__version__":
        from importlib.metadata import version

        return version("valve2d")
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'valve2d' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
